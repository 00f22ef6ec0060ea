"""The base of every pydantic model of a robot description file (dynamics.description,
dynamics.structures): unknown keys, infinities and NaN rejected, frozen, and no booleans where
numbers belong (TOML's ``true`` would otherwise be read as 1.0)."""
from __future__ import annotations

from pydantic import BaseModel, ConfigDict, model_validator


class DescriptionModel(BaseModel):
    """Strict, frozen model of a part of a description file."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _no_booleans(cls, data: object) -> object:
        """No field of a robot description is a boolean: reject true/false anywhere in the values."""
        def has_bool(v: object) -> bool:
            return isinstance(v, bool) or (isinstance(v, (list, tuple)) and any(map(has_bool, v)))

        if isinstance(data, dict):
            for key, v in data.items():
                if has_bool(v):
                    raise ValueError(f"field '{key}': {v!r} holds a boolean; a number is expected")
        return data
