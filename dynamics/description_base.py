"""The base of every pydantic model of a robot description file (dynamics.description,
dynamics.structures): unknown keys, infinities and NaN rejected, frozen, and no booleans where
numbers belong (TOML's ``true`` would otherwise be read as 1.0; fields typed ``bool`` take them)."""
from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

Positive = Annotated[float, Field(gt=0)]  # a number > 0
NonNeg = Annotated[float, Field(ge=0)]  # a number >= 0


class DescriptionModel(BaseModel):
    """Strict, frozen model of a part of a description file."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _no_booleans(cls, data: object) -> object:
        """Reject true/false anywhere in the values of a field that is not a boolean."""
        def has_bool(v: object) -> bool:
            return isinstance(v, bool) or (isinstance(v, (list, tuple)) and any(map(has_bool, v)))

        if isinstance(data, dict):
            for key, v in data.items():
                field = cls.model_fields.get(key)
                if field is not None and field.annotation is bool:
                    continue
                if has_bool(v):
                    raise ValueError(f"field '{key}': {v!r} holds a boolean; a number is expected")
        return data
