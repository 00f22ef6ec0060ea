"""Redundancy resolution: choose the serial joints that make the robot stiffest at a tool pose.

Two solvers over the same model (thesis section 3.3, Eq. 56-60; publication IV):
- :func:`global_search`: scipy's differential_evolution at the thesis's settings
  (NP = 40 for 4 variables, F = 0.8, CR = 0.7, tolerance 1e-5), vectorised objective, seeded.
- :class:`NLPRefiner`: CasADi + IPOPT with exact derivatives through the symbolic stiffness
  model, under joint limits, leg-stroke limits with a margin and a singularity margin.

Why an epigraph: the least eigenvalue of K(q) is not differentiable where two eigenvalues
cross, and at a stiffness optimum they typically do cross (the optimum balances two weakest
directions), so a gradient method on lambda_min itself zig-zags or stalls there. Instead we
maximise t subject to K(q)/k_ref - t I = L L^T with L lower-triangular decision variables:
the constraint is smooth (polynomial in L), feasible exactly when K/k_ref - t I is positive
semidefinite, and at the solution t = lambda_min / k_ref (../shared/TOOLCHAIN.md).
The translational index uses the same construction on its 3x3 Schur complement; the
deflection index is smooth already and is minimised directly (as |d|^2).

Along a path (waypoints 1 mm apart) the solution moves smoothly: :meth:`NLPRefiner.continuation_step`
corrects a linear extrapolation of the neighbours' primal-dual solutions with one Newton step on
the KKT conditions of the neighbour's active set (verified: residuals, inactive constraints,
multiplier signs), and IPOPT, warm-started, takes over whenever that step does not verify.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.optimize import differential_evolution

from dynamics.description import RobotDescription
from dynamics.hybrid import stewart_singularity_measure_casadi
from dynamics.spatial import rot_cols
from dynamics.stewart import length_scale, nominal_pose, singularity_measure
from stiffness.indices import DEFAULT_TOOL_LOAD, INDEX_NAMES, index_value, tool_wrench, translational_stiffness
from stiffness.model import StiffnessModel, stiffness_expressions


@dataclass(frozen=True)
class ResolutionSettings:
    """Settings of the redundancy resolution (SI)."""

    index: str = "min-eig"
    tool_load: float = DEFAULT_TOOL_LOAD  # N along the tool axis (deflection index)
    stroke_margin: float | None = None  # m; None: the description's stewart.stroke_margin
    singularity_margin: float = 0.2  # fraction of |det J_x| at the nominal pose that must remain
    de_popsize: int = 10  # scipy multiplier: 10 x 4 variables = NP 40 (thesis)
    de_mutation: float = 0.8  # F
    de_recombination: float = 0.7  # CR
    de_tol: float = 1e-5
    de_maxiter: int = 1000
    nlp_tol: float = 1e-8
    nlp_max_iter: int = 200

    def __post_init__(self):
        if self.index not in INDEX_NAMES:
            raise ValueError(f"index {self.index!r} unknown; allowed: {', '.join(INDEX_NAMES)}")


@dataclass(frozen=True)
class PoseResult:
    """Result at one tool pose (scipy.optimize style)."""

    success: bool
    message: str
    q: np.ndarray  # serial joints [m, rad]
    index: float  # index value (larger is stiffer) in its SI unit
    legs: np.ndarray  # (6,) m
    method: str  # "de", "nlp", "de+nlp", "fixed"
    nit: int = 0
    nfev: int = 0
    status: str = ""
    warm: dict | None = field(default=None, repr=False)  # NLP primal/dual point to warm-start a neighbour


class IndexEvaluator:
    """Batched numerical index with feasibility (legs within strokes, singularity margin)."""

    def __init__(self, robot: RobotDescription, settings: ResolutionSettings, model: StiffnessModel | None = None):
        self.robot = robot
        self.settings = settings
        self.model = model or StiffnessModel(robot)
        self.margin = robot.stewart.stroke_margin if settings.stroke_margin is None else settings.stroke_margin
        leg = robot.stewart.leg
        self.leg_lo = leg.length_min + self.margin
        self.leg_hi = leg.length_max - self.margin
        self.nfev = 0

    def __call__(self, q, p_tool, R_tool):
        """(index (N,), legs (N,6), violation (N,) [m], K (N,6,6)); violation 0 when feasible."""
        q = np.atleast_2d(q)
        K, L = self.model.stiffness(q, p_tool, R_tool)
        self.nfev += len(q)
        viol = (np.maximum(self.leg_lo - L, 0) + np.maximum(L - self.leg_hi, 0)).sum(axis=1)
        viol = np.where(np.isfinite(viol), viol, 1.0)
        w = None
        if self.settings.index == "deflection":  # the only index that needs the tool load
            w = tool_wrench(np.broadcast_to(np.asarray(R_tool, float).reshape(-1, 3, 3), (len(q), 3, 3)),
                            self.settings.tool_load)
        with np.errstate(all="ignore"):
            try:
                idx = index_value(self.settings.index, K, w)
            except np.linalg.LinAlgError:
                ws = [None] * len(K) if w is None else w
                idx = np.array([_safe_index(self.settings.index, Kk, wk) for Kk, wk in zip(K, ws)])
        idx = np.where(np.isfinite(idx), idx, -np.inf)
        return idx, L, viol, K


def _safe_index(name, K, w):
    try:
        return float(index_value(name, K[None], None if w is None else w[None])[0])
    except np.linalg.LinAlgError:
        return -np.inf


def global_search(ev: IndexEvaluator, p_tool, R_tool, lower, upper, seed: int, popsize: int | None = None,
                  fixed: dict | None = None) -> PoseResult:
    """Differential evolution over the free serial joints (thesis Eq. 59-60).

    ``fixed`` maps joint index -> value for locked joints (the carriage l1 after the anchor).
    Infeasible candidates score 1 + violation [m], worse than any feasible one (-index/scale).
    """
    s = ev.settings
    n = ev.robot.n_serial
    fixed = fixed or {}
    free = [k for k in range(n) if k not in fixed]
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    scale = [None]

    def full(xf):
        X = np.empty((xf.shape[1], n))
        for k, v in fixed.items():
            X[:, k] = v
        X[:, free] = xf.T
        return X

    def objective(xf):
        X = full(np.atleast_2d(xf) if xf.ndim == 2 else xf[:, None])
        idx, _, viol, _ = ev(X, p_tool, R_tool)
        if scale[0] is None:
            good = idx[(viol == 0) & np.isfinite(idx) & (idx > 0)]
            scale[0] = float(np.median(good)) if good.size else 1.0
        return np.where((viol == 0) & np.isfinite(idx), -idx / scale[0], 1.0 + viol)

    nfev0 = ev.nfev
    res = differential_evolution(
        objective, bounds=list(zip(lo[free], hi[free])), strategy="rand1bin",
        popsize=s.de_popsize if popsize is None else popsize, mutation=s.de_mutation,
        recombination=s.de_recombination, tol=s.de_tol, maxiter=s.de_maxiter, seed=seed,
        polish=False, init="latinhypercube", vectorized=True, updating="deferred")
    q = full(res.x[:, None])[0]
    idx, L, viol, _ = ev(q[None], p_tool, R_tool)
    ok = bool(viol[0] == 0 and np.isfinite(idx[0]))
    msg = res.message if ok else f"no feasible configuration found (leg stroke violation {viol[0]:.4g} m)"
    return PoseResult(ok, msg, q, float(idx[0]), L[0], "de", nit=int(res.nit), nfev=ev.nfev - nfev0)


class NLPRefiner:
    """IPOPT refinement of the serial joints at a tool pose with exact derivatives.

    Decision variables: q (n), the epigraph variable t and the Cholesky-like factor L (see the
    module docstring). Parameters: tool pose, the index scale k_ref, and the joint bounds
    (passed as variable bounds, so a locked joint simply has lbx = ubx).
    """

    def __init__(self, ev: IndexEvaluator):
        self.ev = ev
        robot, s = ev.robot, ev.settings
        st = robot.stewart
        scale = length_scale(st.b)
        nominal_det = float(singularity_measure(
            st.a, st.b, np.eye(3), nominal_pose(st.a, st.b, st.leg.length_min + st.leg.stroke / 2)))
        n = robot.n_serial
        q = ca.SX.sym("q", n)
        pt = ca.SX.sym("p", 3)
        Rv = ca.SX.sym("R", 9)
        kref = ca.SX.sym("kref")
        R = ca.reshape(Rv, 3, 3)
        ex = stiffness_expressions(robot, ev.model.foot, q, pt, R)
        K = ex["K"]
        det = stewart_singularity_measure_casadi(ex, scale)
        g_extra = [ex["L"], det / nominal_det]
        lbg_extra = [np.full(6, ev.leg_lo), [s.singularity_margin]]
        ubg_extra = [np.full(6, ev.leg_hi), [np.inf]]
        if s.index in ("min-eig", "translational"):
            M = K if s.index == "min-eig" else (K[:3, :3] - K[:3, 3:] @ ca.solve(K[3:, 3:], K[3:, :3]))
            m = M.shape[0]
            nl = m * (m + 1) // 2
            t = ca.SX.sym("t")
            Lv = ca.SX.sym("L", nl)
            Lm = ca.SX.zeros(m, m)
            k = 0
            for i in range(m):
                for j in range(i + 1):
                    Lm[i, j] = Lv[k]
                    k += 1
            E = M / kref - t * ca.SX.eye(m) - Lm @ Lm.T
            eqs = [E[i, j] for i in range(m) for j in range(i + 1)]
            x = ca.vertcat(q, t, Lv)
            f = -t
            g = ca.vertcat(*eqs, *g_extra)
            self._lbg = np.concatenate([np.zeros(nl)] + [np.ravel(v) for v in lbg_extra])
            self._ubg = np.concatenate([np.zeros(nl)] + [np.ravel(v) for v in ubg_extra])
            self.m, self.nl = m, nl
        else:
            w = ca.vertcat(-s.tool_load * R[:, 2], ca.DM.zeros(3, 1))  # as indices.tool_wrench
            u = ca.solve(K, w)
            d2 = ca.sumsqr(u[:3])
            x = q
            # kref holds the reference deflection^2 so the objective is O(1)
            f = d2 / kref
            g = ca.vertcat(*g_extra)
            self._lbg = np.concatenate([np.ravel(v) for v in lbg_extra])
            self._ubg = np.concatenate([np.ravel(v) for v in ubg_extra])
            self.m, self.nl = 0, 0
        self.n = n
        self._lbg_arr = np.asarray(self._lbg, float)
        self._ubg_arr = np.asarray(self._ubg, float)
        self._eq = self._lbg_arr == self._ubg_arr
        self.K_fun = ca.Function("K", [q, pt, Rv], [K])
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.tol": s.nlp_tol, "ipopt.max_iter": s.nlp_max_iter,
                "ipopt.mu_strategy": "monotone", "ipopt.mu_init": 1e-4}
        self._prob = {"x": x, "p": ca.vertcat(pt, Rv, kref), "f": f, "g": g}
        lam = ca.SX.sym("lam", g.shape[0])
        self._kkt1 = ca.Function("kkt1", [x, self._prob["p"]], [ca.gradient(f, x), g, ca.jacobian(g, x)])
        # The Lagrangian Hessian is block-diagonal: q-q (through K(q), the legs and det J_x:
        # expensive) and the epigraph block (t, L: cheap, linear in the multipliers).
        lag = f + ca.dot(lam, g)
        self._lag_sym = (lag, x, q, lam)
        self._hqq_free: dict = {}  # Hessian over a subset of the joints (the unlocked ones), built on demand
        rest = x[n:] if x.shape[0] > n else None
        self._hrest = None if rest is None else ca.Function("hrest", [x, self._prob["p"], lam], [ca.hessian(lag, rest)[0]])
        self.solver = ca.nlpsol("refine", "ipopt", self._prob, opts)
        # Neighbouring waypoints: start from the neighbour's primal and dual solution with a
        # small barrier parameter; with the KKT tolerance at 1e-5 this takes 2 IPOPT iterations
        # instead of 5-6, and the index is within ~1e-6 (relative) of the fully converged value.
        wopts = dict(opts)
        wopts.update({"ipopt.mu_init": 1e-6, "ipopt.tol": min(1e-5, 1e3 * s.nlp_tol), "ipopt.warm_start_init_point": "yes",
                      "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9,
                      "ipopt.warm_start_slack_bound_push": 1e-9})
        self.warm_solver = ca.nlpsol("refine_warm", "ipopt", self._prob, wopts)

    def _initial_factor(self, K, kref):
        if self.m == 0:
            return np.zeros(0), 0.0
        M = K if self.m == 6 else translational_stiffness(K)
        M = M / kref
        lam = np.linalg.eigvalsh(M)[0]
        t0 = lam - 1e-3 * abs(lam) - 1e-9 if lam > 0 else lam - 1e-3
        Lc = np.linalg.cholesky(M - t0 * np.eye(self.m))
        return Lc[np.tril_indices(self.m)], t0

    def solve(self, q0, p_tool, R_tool, lower, upper, warm: dict | None = None, exact: bool = True) -> PoseResult:
        """Refine from q0 within [lower, upper] (set lower = upper to lock a joint).

        ``warm`` (a neighbour's ``PoseResult.warm``) warm-starts the multipliers and the
        epigraph variables; on failure the solve is repeated cold from q0.
        """
        ev = self.ev
        q0 = np.clip(np.asarray(q0, float), lower, upper)
        Rv = rot_cols(R_tool)[0]
        if self.m:
            lbx = np.concatenate([lower, [-np.inf], np.full(self.nl, -np.inf)])
            ubx = np.concatenate([upper, [np.inf], np.full(self.nl, np.inf)])
        else:
            lbx, ubx = np.asarray(lower, float), np.asarray(upper, float)
        res = None
        if warm is not None:
            x0 = warm["x"].copy()
            x0[: self.n] = q0
            p = np.concatenate([p_tool, Rv, [warm["kref"]]])
            res = self._run(self.warm_solver, x0, p, lbx, ubx, warm["kref"], p_tool, R_tool, exact=exact,
                            lam_g0=warm["lam_g"], lam_x0=warm["lam_x"])
            if res.success:
                return res
        K0 = np.asarray(self.K_fun(q0, p_tool, Rv))
        if self.m:
            M0 = K0 if self.m == 6 else translational_stiffness(K0)
            lam0 = float(np.linalg.eigvalsh(M0)[0])
            kref = abs(lam0) if lam0 > 0 else float(np.trace(M0) / self.m)
            Lv0, t0 = self._initial_factor(K0, kref)
            x0 = np.concatenate([q0, [t0], Lv0])
        else:
            w = tool_wrench(np.asarray(R_tool, float), ev.settings.tool_load)
            d0 = np.linalg.norm(np.linalg.solve(K0, w)[:3])
            kref = float(d0**2) if d0 > 0 else 1.0
            x0 = q0
        p = np.concatenate([p_tool, Rv, [kref]])
        cold = self._run(self.solver, x0, p, lbx, ubx, kref, p_tool, R_tool, exact=exact)
        if res is not None:
            cold = PoseResult(cold.success, cold.message, cold.q, cold.index, cold.legs, cold.method,
                              nit=cold.nit + res.nit, status=cold.status, warm=cold.warm)
        return cold

    def continuation_step(self, warm: dict, prev_warm: dict | None, p_tool, R_tool, lower, upper,
                          max_iter: int = 3, tol: float = 1e-8, tol_c: float = 1e-6):
        """Newton corrector on the KKT conditions with the neighbour's active set.

        Between neighbouring waypoints the solution moves smoothly and the active set rarely
        changes, so a Newton step on the KKT system of the active constraints, from a linear
        extrapolation of the last two solutions (primal and dual), converges in one step; no
        barrier is needed. Returns (x, lam_g, lam_x, nit, g) or None when the step does not
        verify (residuals, feasibility of the inactive constraints, multiplier signs), in which
        case the caller solves with IPOPT.
        """
        x = warm["x"].copy()
        lam = warm["lam_g"].copy()
        if prev_warm is not None and prev_warm["kref"] == warm["kref"]:
            x = 2.0 * x - prev_warm["x"]
            lam = 2.0 * lam - prev_warm["lam_g"]
        n, nx = self.n, len(x)
        lbx = np.concatenate([lower, np.full(nx - n, -np.inf)])
        ubx = np.concatenate([upper, np.full(nx - n, np.inf)])
        lbg, ubg = self._lbg_arr, self._ubg_arr
        thr = 1e-5
        act_lo = ~self._eq & (warm["lam_g"] < -thr)
        act_hi = ~self._eq & (warm["lam_g"] > thr)
        A = self._eq | act_lo | act_hi
        ia = np.flatnonzero(A)
        target = np.where(act_hi, ubg, lbg)[ia]
        lamx = warm["lam_x"]
        fixed = (lbx == ubx) | ((lamx < -thr) & np.isfinite(lbx)) | ((lamx > thr) & np.isfinite(ubx))
        xb = np.where(lamx > thr, ubx, lbx)
        x[fixed] = xb[fixed]
        fq = np.flatnonzero(~fixed[:n])  # free joints
        fr = n + np.flatnonzero(~fixed[n:])  # free epigraph variables
        fidx = np.concatenate([fq, fr])
        nq, nf, na = len(fq), len(fidx), len(ia)
        p = np.concatenate([p_tool, rot_cols(R_tool)[0], [warm["kref"]]])
        lam[~A] = 0.0
        Kkt = np.zeros((nf + na, nf + na))
        gf, g, J = (v.full() for v in self._kkt1(x, p))
        gf, g = gf.ravel(), g.ravel()
        for it in range(max_iter + 1):
            JA = J[np.ix_(ia, fidx)]
            c = g[ia] - target
            stat = gf[fidx] + JA.T @ lam[ia]
            # KKT residual of the scaled problem: stationarity to 1e-8, constraints (entries of
            # K/k_ref, O(1..100)) to 1e-6, i.e. the index to ~1e-7 relative
            if np.abs(stat).max(initial=0) < tol and np.abs(c).max(initial=0) < tol_c:
                break
            if it == max_iter:
                return None
            Kkt[:nq, :nq] = self._hessian_free(tuple(fq))(x, p, lam).full()
            Kkt[:nq, nq:nf] = 0.0
            Kkt[nq:nf, :nq] = 0.0
            if self._hrest is not None and len(fr):
                Kkt[nq:nf, nq:nf] = self._hrest(x, p, lam).full()[np.ix_(fr - n, fr - n)]
            Kkt[:nf, nf:] = JA.T
            Kkt[nf:, :nf] = JA
            Kkt[nf:, nf:] = 0.0
            try:
                sol = np.linalg.solve(Kkt, -np.concatenate([gf[fidx], c]))
            except np.linalg.LinAlgError:
                return None
            x[fidx] += sol[:nf]
            lam[ia] = sol[nf:]
            gf, g, J = (v.full() for v in self._kkt1(x, p))
            gf, g = gf.ravel(), g.ravel()
        # verify: inactive constraints and bounds hold, multipliers have the right signs
        slack = 1e-9
        inact = ~A
        if np.any(g[inact] < lbg[inact] - slack) or np.any(g[inact] > ubg[inact] + slack):
            return None
        if np.any(x < lbx - slack) or np.any(x > ubx + slack):
            return None
        if np.any(lam[act_lo] > 0) or np.any(lam[act_hi] < 0):
            return None
        mu = -(gf + J.T @ lam)  # bound multipliers of the fixed variables
        lam_x = np.where(fixed, mu, 0.0)
        at_lo = fixed & (lbx != ubx) & (xb == lbx)
        at_hi = fixed & (lbx != ubx) & (xb == ubx)
        if np.any(lam_x[at_lo] > 0) or np.any(lam_x[at_hi] < 0):
            return None
        return x, lam, lam_x, it, g

    def _hessian_free(self, fq: tuple) -> ca.Function:
        """Lagrangian Hessian over the joints ``fq`` only (the locked carriage drops out)."""
        if fq not in self._hqq_free:
            lag, x, q, lam = self._lag_sym
            qs = ca.vertcat(*[q[i] for i in fq])
            self._hqq_free[fq] = ca.Function("hqq_free", [x, self._prob["p"], lam], [ca.hessian(lag, qs)[0]])
        return self._hqq_free[fq]

    def solve_continuation(self, warm, prev_warm, p_tool, R_tool, lower, upper) -> PoseResult | None:
        """:meth:`continuation_step` wrapped as a PoseResult (index from the epigraph variable)."""
        out = self.continuation_step(warm, prev_warm, p_tool, R_tool, lower, upper)
        if out is None:
            return None
        x, lam_g, lam_x, it, g = out
        q = np.clip(x[: self.n], lower, upper)
        kref = warm["kref"]
        legs = g[self.nl:self.nl + 6]
        # the epigraph value t k_ref is the index to the KKT tolerance (~1e-7 relative); the
        # deflection objective gives no index here (NaN: the caller evaluates it exactly)
        idx = x[self.n] * kref if self.m else float("nan")
        return PoseResult(True, "newton", q, float(idx), legs, "nlp", nit=it, status="Newton_Converged",
                          warm={"x": x, "lam_g": lam_g, "lam_x": lam_x, "kref": kref})

    def _run(self, solver, x0, p, lbx, ubx, kref, p_tool, R_tool, exact=True, **duals) -> PoseResult:
        sol = solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=self._lbg, ubg=self._ubg, **duals)
        st = solver.stats()
        x = np.asarray(sol["x"]).ravel()
        q = np.clip(x[: self.n], lbx[: self.n], ubx[: self.n])
        if exact:
            idx, L, viol, _ = self.ev(q[None], p_tool, R_tool)
        else:
            # the NLP's own values: the epigraph t (or the deflection objective) and the legs in g;
            # accurate to the KKT tolerance, the caller re-evaluates exactly in a batch
            g = np.asarray(sol["g"]).ravel()
            L = g[self.nl:self.nl + 6][None]
            viol = np.array([float(np.sum(np.maximum(self.ev.leg_lo - L, 0) + np.maximum(L - self.ev.leg_hi, 0)))])
            if self.m:
                idx = np.array([x[self.n] * kref])
            else:
                f = float(sol["f"])
                idx = np.array([self.ev.settings.tool_load / np.sqrt(max(f * kref, 1e-300))])
        ok = bool(st["success"]) and viol[0] <= 1e-6 and np.isfinite(idx[0])
        warm = {"x": x, "lam_g": np.asarray(sol["lam_g"]).ravel(), "lam_x": np.asarray(sol["lam_x"]).ravel(),
                "kref": kref}
        return PoseResult(ok, st["return_status"], q, float(idx[0]), L[0], "nlp",
                          nit=int(st.get("iter_count", 0)), status=st["return_status"], warm=warm)

