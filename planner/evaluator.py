"""Batched numerical index with feasibility: the planner's hot path over the stiffness model."""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike

from dynamics.description import RobotDescription
from stiffness.indices import DEFAULT_TOOL_LOAD, StiffnessIndex, get_index, tool_wrench
from stiffness.model import StiffnessModel


@dataclass(frozen=True)
class ResolutionSettings:
    """Settings of the redundancy resolution (SI). ``index`` is a name or a StiffnessIndex."""

    index: str | StiffnessIndex = "min-eig"
    tool_load: float = DEFAULT_TOOL_LOAD  # N along the tool axis (indices that use the load)
    stroke_margin: float | None = None  # m; None: the description's stewart.stroke_margin
    singularity_margin: float = 0.2  # fraction of |det J_x| at the nominal pose that must remain
    de_popsize: int = 10  # scipy multiplier: 10 x 4 variables = NP 40 (thesis)
    de_mutation: float = 0.8  # F
    de_recombination: float = 0.7  # CR
    de_tol: float = 1e-5
    de_maxiter: int = 1000
    nlp_tol: float = 1e-8
    nlp_max_iter: int = 200

    def __post_init__(self) -> None:
        object.__setattr__(self, "index", get_index(self.index))

    def cache_token(self) -> str:
        """Every field as text, the index by its class's full name and its attributes: the
        settings' part of the compiled-function cache keys (dynamics.function_keys.model_key)."""
        parts = []
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, StiffnessIndex):
                v = f"{type(v).__module__}.{type(v).__qualname__}{sorted(vars(v).items())!r}"
            parts.append(f"{f.name}={v!r}")
        return ";".join(parts)


class IndexEvaluator:
    """Batched numerical index with feasibility (legs within strokes, singularity margin).

    Not thread-safe (the model's batch maps and the evaluation counter): one per thread.
    """

    def __init__(self, robot: RobotDescription, settings: ResolutionSettings, model: StiffnessModel | None = None):
        self.robot = robot
        self.settings = settings
        self.index: StiffnessIndex = settings.index
        self.model = model or StiffnessModel(robot)
        self.margin = robot.stewart.stroke_margin if settings.stroke_margin is None else settings.stroke_margin
        leg = robot.stewart.leg
        self.leg_lo = leg.length_min + self.margin
        self.leg_hi = leg.length_max - self.margin
        self.nfev = 0

    def __call__(self, q: ArrayLike, p_tool: ArrayLike,
                 R_tool: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(index (N,), legs (N,6), violation (N,) [m], K (N,6,6)); violation 0 when feasible."""
        q = np.atleast_2d(q)
        K, L = self.model.stiffness(q, p_tool, R_tool)
        self.nfev += len(q)
        viol = (np.maximum(self.leg_lo - L, 0) + np.maximum(L - self.leg_hi, 0)).sum(axis=1)
        viol = np.where(np.isfinite(viol), viol, 1.0)
        w = None
        if self.index.uses_load:
            w = tool_wrench(np.broadcast_to(np.asarray(R_tool, float).reshape(-1, 3, 3), (len(q), 3, 3)),
                            self.settings.tool_load)
        with np.errstate(all="ignore"):
            try:
                idx = self.index.value(K, w)
            except np.linalg.LinAlgError:
                ws = [None] * len(K) if w is None else w
                idx = np.array([self._safe_index(Kk, wk) for Kk, wk in zip(K, ws)])
        idx = np.where(np.isfinite(idx), idx, -np.inf)
        return idx, L, viol, K

    def _safe_index(self, K: np.ndarray, w: np.ndarray | None) -> float:
        try:
            return float(self.index.value(K[None], None if w is None else w[None])[0])
        except np.linalg.LinAlgError:
            return -np.inf
