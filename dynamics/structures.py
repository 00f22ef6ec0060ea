"""Pydantic models of a beam frame (MSA model) described in a robot-description TOML file.

Used for the Stewart foot (thesis Fig. 11: the bearing house and the U-shape joint), see
stiffness.foot and stiffness/foot_iwr_snippet.toml. Units: SI (m, Pa).

A frame table looks like::

    materials.steel = { E = 210e9, G = 80e9 }            # Pa
    sections.arm = { shape = "rect", b = 0.030, h = 0.020 }   # m; b along local y, h along z
    nodes = [[0, 0, 0], [0.05, 0, 0]]                    # m, indexed 0, 1, ...
    ground = [[-0.05, 0, 0]]                              # m, clamped points "g0", "g1", ...
    elements = [{ i = "g0", j = 0, section = "arm", material = "steel", ref = [0, 1, 0] },
                { i = 0, j = 1, section = "arm", material = "steel", ref = [0, 1, 0] }]

Section shapes: rect {b, h}, circle {d}, tube {d_out, d_in}, generic {A, Iy, Iz, J}; rect,
circle and tube take an optional explicit torsion constant J [m^4] overriding the computed one.
An element's ``ref`` is a vector in its local x-y plane (fixes the local y axis, i.e. the
direction of the rectangle side b); it must not be parallel to the element.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, StrictInt, StrictStr, ValidationInfo, field_validator, model_validator

from dynamics.description_base import DescriptionModel

Vec3 = tuple[float, float, float]
Pos = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


_Model = DescriptionModel  # the base of every model of a description file


class Material(_Model):
    """Isotropic material: Young's modulus E and shear modulus G [Pa]."""

    E: Pos
    G: Pos


class RectSection(_Model):
    """Solid rectangle: b [m] along the element's local y, h [m] along local z."""

    shape: Literal["rect"]
    b: Pos
    h: Pos
    J: Pos | None = None


class CircleSection(_Model):
    """Solid circle of diameter d [m]."""

    shape: Literal["circle"]
    d: Pos
    J: Pos | None = None


class TubeSection(_Model):
    """Circular tube, outer and inner diameters [m]."""

    shape: Literal["tube"]
    d_out: Pos
    d_in: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
    J: Pos | None = None

    @model_validator(mode="after")
    def _inner_smaller(self) -> TubeSection:
        if not self.d_in < self.d_out:
            raise ValueError(f"tube: d_in = {self.d_in} must be < d_out = {self.d_out}")
        return self


class GenericSection(_Model):
    """Section with given area A [m^2], second moments Iy, Iz and torsion constant J [m^4]."""

    shape: Literal["generic"]
    A: Pos
    Iy: Pos
    Iz: Pos
    J: Pos


Section = Annotated[
    RectSection | CircleSection | TubeSection | GenericSection, Field(discriminator="shape")
]

End = StrictInt | StrictStr


def _finite3(v: Sequence[float], what: str) -> Sequence[float]:
    if not all(math.isfinite(x) for x in v):
        raise ValueError(f"{what} = {list(v)} must be finite")
    return v


class ElementSpec(_Model):
    """Beam element from end i to end j: node index (0-based int) or ground name "g<k>"."""

    i: End
    j: End
    section: str
    material: str
    ref: Vec3

    @field_validator("i", "j")
    @classmethod
    def _end_form(cls, v: int | str, info: ValidationInfo) -> int | str:
        if isinstance(v, int):
            if v < 0:
                raise ValueError(f"{info.field_name} = {v}: node indices are 0-based and >= 0")
            return v
        if not (len(v) > 1 and v[0] == "g" and v[1:].isdigit()):
            raise ValueError(
                f"{info.field_name} = {v!r}: expected an integer node index or a ground name "
                "'g0', 'g1', ..."
            )
        return v

    @field_validator("ref")
    @classmethod
    def _ref_ok(cls, v: Vec3) -> Vec3:
        _finite3(v, "ref")
        if not any(x != 0.0 for x in v):
            raise ValueError(f"ref = {list(v)} must be a non-zero vector")
        return v


class BeamFrameSpec(_Model):
    """A frame structure for matrix structural analysis (stiffness.msa.assemble_spec)."""

    materials: dict[str, Material]
    sections: dict[str, Section]
    nodes: list[Vec3] = Field(min_length=1)
    ground: list[Vec3] = Field(default_factory=list)
    elements: list[ElementSpec] = Field(min_length=1)

    @field_validator("nodes", "ground")
    @classmethod
    def _points_finite(cls, v: list[Vec3], info: ValidationInfo) -> list[Vec3]:
        for k, p in enumerate(v):
            _finite3(p, f"{info.field_name}[{k}]")
        return v

    def end_point(self, end: int | str) -> np.ndarray:
        """Coordinates [m] of an element end (node index or ground name)."""
        if isinstance(end, int):
            return np.asarray(self.nodes[end], dtype=float)
        return np.asarray(self.ground[int(end[1:])], dtype=float)

    @model_validator(mode="after")
    def _check_elements(self) -> BeamFrameSpec:
        n, g = len(self.nodes), len(self.ground)
        allowed = f"node indices 0..{n - 1}" + (
            f" or ground names 'g0'..'g{g - 1}'" if g else " (no ground points are defined)"
        )
        for k, e in enumerate(self.elements):
            where = f"elements[{k}]"
            if e.section not in self.sections:
                raise ValueError(
                    f"{where}.section = {e.section!r}: unknown section; defined sections: "
                    f"{sorted(self.sections)}"
                )
            if e.material not in self.materials:
                raise ValueError(
                    f"{where}.material = {e.material!r}: unknown material; defined materials: "
                    f"{sorted(self.materials)}"
                )
            for name in ("i", "j"):
                v = getattr(e, name)
                bad = (not 0 <= v < n) if isinstance(v, int) else (not int(v[1:]) < g)
                if bad:
                    raise ValueError(f"{where}.{name} = {v!r} is out of range; allowed: {allowed}")
            if isinstance(e.i, str) and isinstance(e.j, str):
                raise ValueError(f"{where}: i = {e.i!r} and j = {e.j!r} are both ground points")
            if e.i == e.j:
                raise ValueError(f"{where}: i = j = {e.i!r}, an element needs two distinct ends")
            d = self.end_point(e.j) - self.end_point(e.i)
            L = float(np.linalg.norm(d))
            if not L > 0.0:
                raise ValueError(
                    f"{where}: zero-length element, ends i = {e.i!r} and j = {e.j!r} are both at "
                    f"{self.end_point(e.i).tolist()}"
                )
            ref = np.asarray(e.ref, dtype=float)
            if np.linalg.norm(np.cross(d / L, ref)) <= 1e-9 * np.linalg.norm(ref):
                raise ValueError(
                    f"{where}.ref = {list(e.ref)} is parallel to the element axis "
                    f"{(d / L).round(6).tolist()}; give a vector in the local x-y plane"
                )
        return self
