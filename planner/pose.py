"""Results at one tool pose: the redundancy resolution's unit of work."""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np


class Method(str, Enum):
    """How the joints at a waypoint were found (the value reaches the JSON metadata)."""

    DE = "de"  # differential evolution (global search)
    NLP = "nlp"  # IPOPT or the verified Newton continuation step
    DE_NLP = "de+nlp"  # DE, then the NLP from its result
    FIXED = "fixed"  # the frozen anchor joints (never worse than not moving)


@dataclass(frozen=True, eq=False)
class WarmStart:
    """An NLP primal-dual point that warm-starts a neighbouring waypoint's solve.

    x: decision variables [q, t, L] (or q for a smooth index); lam_g, lam_x: constraint and bound
    multipliers; kref: the index scale the NLP was built with (the parameter k_ref).
    """

    x: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    kref: float
    # the multipliers with those of constraints / bounds away from their bound zeroed (None: lam_g,
    # lam_x as they are, e.g. a Newton point whose inactive multipliers are exactly zero): the
    # continuation reads its active set from these (planner.nlp.active_multipliers)
    act_g: np.ndarray | None = None
    act_x: np.ndarray | None = None

    @property
    def active_g(self) -> np.ndarray:
        """Constraint multipliers that decide the active set (nonzero only at a bound)."""
        return self.lam_g if self.act_g is None else self.act_g

    @property
    def active_x(self) -> np.ndarray:
        """Bound multipliers that decide the active set (nonzero only at a bound)."""
        return self.lam_x if self.act_x is None else self.act_x


@dataclass(frozen=True, eq=False)
class PoseResult:
    """Result at one tool pose (scipy.optimize style)."""

    success: bool
    message: str
    q: np.ndarray  # serial joints [m, rad]
    index: float  # index value (larger is stiffer) in its SI unit
    legs: np.ndarray  # (6,) m
    method: Method
    nit: int = 0
    nfev: int = 0
    status: str = ""  # the solver's own return status (IPOPT's text, "Newton_Converged", DE's message)
    warm: WarmStart | None = field(default=None, repr=False)
