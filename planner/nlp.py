"""IPOPT refinement of the redundant joints at one tool pose, and its Newton continuation step.

Why an epigraph: the least eigenvalue of K(q) is not differentiable where two eigenvalues
cross, and at a stiffness optimum they typically do cross (the optimum balances two weakest
directions), so a gradient method on lambda_min itself zig-zags or stalls there. Instead an
:class:`~stiffness.indices.EigenvalueIndex` (the index is the least eigenvalue of M(K)) is
maximised as t subject to M(K(q))/k_ref - t I = L L^T with L lower-triangular decision
variables: the constraint is smooth (polynomial in L), feasible exactly when M/k_ref - t I is
positive semidefinite, and at the solution t = lambda_min / k_ref (../shared/TOOLCHAIN.md). A
:class:`~stiffness.indices.SmoothIndex` is minimised directly through its ``nlp_objective``.

Along a path (waypoints 1 mm apart) the solution moves smoothly: :meth:`NLPRefiner.continuation_step`
corrects a linear extrapolation of the neighbours' primal-dual solutions with one Newton step on
the KKT conditions of the neighbour's active set (verified: residuals, inactive constraints,
multiplier signs), and IPOPT, warm-started, takes over whenever that step does not verify.
The NLP's expressions come from the robot's one symbolic model (stiffness.symbolic). Its graph is
built only when needed: the compiled libraries (the solvers' NLP, the Newton step's functions)
are found in the on-disk cache by :func:`nlp_key`, which needs no graph, and an IPOPT solver
loaded from a compiled library needs nothing but the library and its options.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from dynamics.batch import MappedNonzeros
from dynamics.function_keys import model_key
from dynamics.function_source import function_source
from dynamics.fastcall import BufferedFunction
from dynamics.solver_status import ipopt_outcome
from dynamics.spatial import rot_cols
from planner.evaluator import IndexEvaluator, ResolutionSettings
from planner.pose import Method, PoseResult, WarmStart
from stiffness.indices import EigenvalueIndex, SmoothIndex, StiffnessIndex, tool_wrench, tool_wrench_casadi

if TYPE_CHECKING:
    from stiffness.symbolic import SymbolicModel

log = logging.getLogger(__name__)
# the packages whose code builds the NLP's graphs (its cache key fingerprints their source)
SOURCE_PACKAGES = ("dynamics", "stiffness", "planner")
ACTIVE = 1e-5  # |multiplier| above which a constraint or bound counts as active in the Newton step
# A constraint counts as active only where its multiplier dominates its slack: slack <= COMPLEMENTARITY
# |multiplier|. An interior-point solution leaves mu / slack on every inactive constraint (1e-4 at a
# leg 1 cm from its stroke end with IPOPT's warm barrier 1e-6), above ACTIVE; taken as active, the
# Newton system is overdetermined (more active constraints than free joints) and the step diverges.
COMPLEMENTARITY = 1e-2
_SLACK = 1e-9  # feasibility slack of the Newton step's verification (NLPRefiner._verified)


def active_multipliers(lam: np.ndarray, value: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The multipliers ``lam`` (CasADi's sign convention: > 0 at the upper bound, < 0 at the lower)
    with those of constraints or bounds away from the bound they point at zeroed: kept where the
    slack to that bound is at most COMPLEMENTARITY |lam| (strict complementarity at an
    interior-point solution, where slack x multiplier = mu). An equality (lower = upper) keeps its
    multiplier."""
    lam = np.asarray(lam, float)
    slack = np.where(lam > 0, upper - value, value - lower)
    keep = (lower == upper) | (np.nan_to_num(slack, nan=np.inf, posinf=np.inf) <= COMPLEMENTARITY * np.abs(lam))
    return np.where(keep, lam, 0.0)


def _solve_or_nan(K: np.ndarray, r: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.solve(K, r)
    except np.linalg.LinAlgError:
        return np.full(r.shape, np.nan)


def _eigen(index: StiffnessIndex) -> EigenvalueIndex:
    """The index of an NLP in the epigraph form (m > 0: the least eigenvalue of M(K))."""
    if not isinstance(index, EigenvalueIndex):
        raise TypeError(f"{index!r} is not an eigenvalue index")
    return index


def _smooth(index: StiffnessIndex) -> SmoothIndex:
    """The index of an NLP that minimises a smooth objective (m == 0)."""
    if not isinstance(index, SmoothIndex):
        raise TypeError(f"{index!r} is not a smooth index")
    return index


@dataclass(frozen=True, eq=False)
class _StepStructure:
    """The Newton step's index arrays for one active set (NLPRefiner.continuation_step)."""

    act_lo: np.ndarray  # (ng,) inequality active at its lower bound
    act_hi: np.ndarray
    inactive: np.ndarray  # (ng,) not in the Newton system
    ia: np.ndarray  # active constraint indices
    fidx: np.ndarray  # free variables: joints, then epigraph variables
    nq: int
    nf: int
    target: np.ndarray  # values of the active constraints
    lbg_in: np.ndarray  # lower/upper bounds of the inactive constraints, widened by the verification slack
    ubg_in: np.ndarray
    rows: np.ndarray  # ia[:, None] and fidx[None, :]: J[rows, cols] is the active Jacobian
    cols: np.ndarray
    kkt: np.ndarray  # zero KKT matrix of the right size (copied per step)
    hqq: BufferedFunction  # Lagrangian Hessian over the free joints
    hrest_src: np.ndarray | None  # the epigraph Hessian's nonzeros in the free epigraph block ...
    hrest_dst: tuple | None  # ... and their (row, column) in the KKT matrix


def nlp_key(sym: SymbolicModel, settings: ResolutionSettings) -> str | None:
    """Key of the refinement NLP's compiled library, computed without its graph
    (dynamics.function_keys.model_key): the symbolic model's key (the description's digest, the
    dynamics and stiffness source), every resolution setting and the planner's source. The
    Newton step's derived Functions are keyed by it. None: nothing is cached."""
    if sym.key is None:
        return None
    return model_key("nlpsol", "nlp", [sym.key, settings.cache_token()], SOURCE_PACKAGES)


@dataclass(frozen=True, eq=False)
class _NLPGraph:
    """The SX graph of the refinement NLP (see :class:`NLPRefiner`): x, p = (p_tool, R_tool,
    k_ref), objective f, constraints g, multipliers lam and the Lagrangian f + lam^T g."""

    x: ca.SX
    p: ca.SX
    f: ca.SX
    g: ca.SX
    q: ca.SX
    lam: ca.SX
    lag: ca.SX

    @staticmethod
    def build(ev: IndexEvaluator, sym: SymbolicModel, m: int) -> _NLPGraph:
        s, index = ev.settings, ev.index
        q, pt, Rv = sym.q, sym.p_tool, sym.R_tool
        kref = ca.SX.sym("kref")
        K = sym.expr.K
        g_extra = [sym.expr.L, sym.det_ratio]
        if m:
            M = _eigen(index).matrix(K)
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
        else:
            w = tool_wrench_casadi(sym.R, s.tool_load)
            x = q
            # kref holds the reference objective (e.g. deflection^2) so the objective is O(1)
            f = _smooth(index).nlp_objective(K, w) / kref
            g = ca.vertcat(*g_extra)
        lam = ca.SX.sym("lam", g.shape[0])
        return _NLPGraph(x=x, p=ca.vertcat(pt, Rv, kref), f=f, g=g, q=q, lam=lam, lag=f + ca.dot(lam, g))

    @cached_property
    def problem(self) -> ca.Function:
        """The NLP as one Function (x, p) -> (f, g): the solvers and the compiled cache take it
        (created once: the cold and the warm solver share it)."""
        return ca.Function("nlp", [self.x, self.p], [self.f, self.g], ["x", "p"], ["f", "g"])

    def kkt1(self) -> ca.Function:
        """(x, p) -> (grad f, g, dg/dx): the Newton step's first-order terms."""
        return ca.Function("kkt1", [self.x, self.p], [ca.gradient(self.f, self.x), self.g,
                                                      ca.jacobian(self.g, self.x)])

    def hrest(self) -> ca.Function:
        """(x, p, lam) -> the Lagrangian Hessian over the epigraph variables (t, L)."""
        n = self.q.shape[0]
        return ca.Function("hrest", [self.x, self.p, self.lam], [ca.hessian(self.lag, self.x[n:])[0]])

    def hqq(self, name: str, fq: tuple) -> ca.Function:
        """(x, p, lam) -> the Lagrangian Hessian over the joints ``fq``."""
        qs = ca.vertcat(*[self.q[i] for i in fq])
        return ca.Function(name, [self.x, self.p, self.lam], [ca.hessian(self.lag, qs)[0]])


class NLPRefiner:
    """IPOPT refinement of the serial joints at a tool pose with exact derivatives.

    Decision variables: q (n), the epigraph variable t and the Cholesky-like factor L (see the
    module docstring). Parameters: tool pose, the index scale k_ref, and the joint bounds
    (passed as variable bounds, so a locked joint simply has lbx = ubx).
    """

    def __init__(self, ev: IndexEvaluator):
        self.ev = ev
        robot, s = ev.robot, ev.settings
        self._sym = sym = ev.model.symbolic  # the robot's one symbolic model: its symbols and expressions
        index = ev.index
        n = robot.n_serial
        if isinstance(index, EigenvalueIndex):
            # the size of M(K) from a numerical K: the sizes are known without the graph
            m = int(np.shape(index.matrix(np.eye(6)))[-1])
            nl = m * (m + 1) // 2
        else:
            m, nl = 0, 0
        self.n, self.m, self.nl = n, m, nl
        self._nx = n + (1 + nl if m else 0)  # x = (q, t, L) for an eigenvalue index, else q
        self._lbg = np.concatenate([np.zeros(nl), np.full(6, ev.leg_lo), [s.singularity_margin]])
        self._ubg = np.concatenate([np.zeros(nl), np.full(6, ev.leg_hi), [np.inf]])
        self._eq = self._lbg == self._ubg
        self.K_fun = sym.compiled("stiffness_K")
        self._opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                      "ipopt.tol": s.nlp_tol, "ipopt.max_iter": s.nlp_max_iter,
                      "ipopt.mu_strategy": "monotone", "ipopt.mu_init": 1e-4}
        self._cache = function_source()
        self._key = nlp_key(sym, s) if self._cache.enabled else None
        self._graph_built: _NLPGraph | None = None
        self._kkt1 = self._cache.derived("kkt1", self._key, lambda: self._graph.kkt1())
        # The Lagrangian Hessian is block-diagonal: q-q (through K(q), the legs and det J_x:
        # expensive) and the epigraph block (t, L: cheap, linear in the multipliers).
        self._hqq_free: dict = {}  # Hessian over a subset of the joints (the unlocked ones), built on demand
        self._hrest = None if self._nx == n else self._cache.derived("hrest", self._key, lambda: self._graph.hrest())
        self._solvers: dict = {}
        # the continuation's evaluations on numpy buffers (a plain call costs ~75 us of conversions)
        self._kkt1_b = BufferedFunction(self._kkt1)
        self._hrest_b = None if self._hrest is None else BufferedFunction(self._hrest)
        self._hqq_b: dict = {}
        # kkt1's outputs on the buffers: a dense output is read in place, a sparse one is scattered
        # into a dense array of its own whose structural zeros stay zero (continuation_step)
        self._kkt1_dense = [None if self._kkt1.sparsity_out(i).is_dense() else
                            (np.zeros(self._kkt1.sparsity_out(i).shape),
                             tuple(np.asarray(t, np.intp) for t in self._kkt1.sparsity_out(i).get_triplet()))
                            for i in range(3)]
        self._kkt1_shapes = [self._kkt1.sparsity_out(i).shape for i in range(3)]
        # the epigraph Hessian's nonzeros (row, column) for the Newton system's epigraph block
        self._hrest_nz = None if self._hrest is None else tuple(
            np.asarray(t, np.intp) for t in self._hrest.sparsity_out(0).get_triplet())
        self._structures: dict = {}
        self._batches: dict = {}
        self._free_lo, self._free_hi = np.full(self._nx - n, -np.inf), np.full(self._nx - n, np.inf)

    @property
    def _graph(self) -> _NLPGraph:
        """The NLP's SX graph, built on first need (a cache miss, or the cache disabled)."""
        if self._graph_built is None:
            self._graph_built = _NLPGraph.build(self.ev, self._sym, self.m)
            if self._graph_built.x.shape[0] != self._nx or self._graph_built.g.shape[0] != len(self._lbg):
                raise AssertionError("the NLP's sizes differ from those computed without its graph")
        return self._graph_built

    @property
    def solver(self) -> ca.Function:
        """Cold-start IPOPT (created on first use: ~0.2 s)."""
        if "cold" not in self._solvers:
            self._solvers["cold"] = self._cache.nlpsol_keyed("refine", "nlp", self._key, lambda: self._graph.problem,
                                                             self._opts)
        return self._solvers["cold"]

    @property
    def warm_solver(self) -> ca.Function:
        """Warm-start IPOPT for neighbouring waypoints (created on first use).

        Starts from the neighbour's primal and dual solution with a small barrier parameter; with
        the KKT tolerance at 1e-5 this takes 2 IPOPT iterations instead of 5-6, and the index is
        within ~1e-6 (relative) of the fully converged value.
        """
        if "warm" not in self._solvers:
            wopts = dict(self._opts)
            wopts.update({"ipopt.mu_init": 1e-6, "ipopt.tol": min(1e-5, 1e3 * self.ev.settings.nlp_tol),
                          "ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-9,
                          "ipopt.warm_start_mult_bound_push": 1e-9, "ipopt.warm_start_slack_bound_push": 1e-9})
            self._solvers["warm"] = self._cache.nlpsol_keyed("refine_warm", "nlp", self._key,
                                                             lambda: self._graph.problem, wopts)
        return self._solvers["warm"]

    def _initial_factor(self, K: np.ndarray, kref: float) -> tuple[np.ndarray, float]:
        if self.m == 0:
            return np.zeros(0), 0.0
        M = _eigen(self.ev.index).matrix(K) / kref
        lam = np.linalg.eigvalsh(M)[0]
        t0 = lam - 1e-3 * abs(lam) - 1e-9 if lam > 0 else lam - 1e-3
        Lc = np.linalg.cholesky(M - t0 * np.eye(self.m))
        return Lc[np.tril_indices(self.m)], t0

    def solve(self, q0: ArrayLike, p_tool: ArrayLike, R_tool: ArrayLike, lower: ArrayLike, upper: ArrayLike,
              warm: WarmStart | None = None, exact: bool = True, retry_cold: bool = True) -> PoseResult:
        """Refine from q0 within [lower, upper] (set lower = upper to lock a joint).

        ``warm`` (a neighbour's ``PoseResult.warm``) warm-starts the multipliers and the
        epigraph variables; on failure the solve is repeated cold from q0 (unless ``retry_cold``
        is False: the warm solve's result is returned).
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
            x0 = warm.x.copy()
            x0[: self.n] = q0
            p = np.concatenate([p_tool, Rv, [warm.kref]])
            res = self._run(self.warm_solver, x0, p, lbx, ubx, warm.kref, p_tool, R_tool, exact=exact,
                            lam_g0=warm.lam_g, lam_x0=warm.lam_x)
            if res.success or not retry_cold:
                return res
            log.info("warm-started IPOPT ended with %s; solving cold", res.status)
        K0 = np.asarray(self.K_fun(q0, p_tool, Rv)[0])
        if self.m:
            M0 = _eigen(self.ev.index).matrix(K0)
            lam0 = float(np.linalg.eigvalsh(M0)[0])
            kref = abs(lam0) if lam0 > 0 else float(np.trace(M0) / self.m)
            Lv0, t0 = self._initial_factor(K0, kref)
            x0 = np.concatenate([q0, [t0], Lv0])
        else:
            w = tool_wrench(np.asarray(R_tool, float), ev.settings.tool_load)
            f0 = float(_smooth(ev.index).nlp_objective(ca.DM(K0), ca.DM(w)))
            kref = f0 if f0 > 0 else 1.0
            x0 = q0
        p = np.concatenate([p_tool, Rv, [kref]])
        cold = self._run(self.solver, x0, p, lbx, ubx, kref, p_tool, R_tool, exact=exact)
        if res is not None:
            cold = PoseResult(cold.success, cold.message, cold.q, cold.index, cold.legs, cold.method,
                              nit=cold.nit + res.nit, status=cold.status, warm=cold.warm)
        return cold

    def continuation_step(self, warm: WarmStart, prev_warm: WarmStart | None, p_tool: ArrayLike, R_tool: ArrayLike,
                          lower: np.ndarray, upper: np.ndarray, max_iter: int = 3, tol: float = 1e-8,
                          tol_c: float = 1e-6, prev2_warm: WarmStart | None = None
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, np.ndarray] | None:
        """Newton corrector on the KKT conditions with the neighbour's active set.

        Between neighbouring waypoints the solution moves smoothly and the active set rarely
        changes, so a Newton step on the KKT system of the active constraints, from a linear
        extrapolation of the last two solutions (primal and dual), converges in one step; no
        barrier is needed. Returns (x, lam_g, lam_x, nit, g) or None when the step does not
        verify (residuals, feasibility of the inactive constraints, multiplier signs), in which
        case the caller solves with IPOPT. With ``prev2_warm`` too (three equally spaced
        solutions) the extrapolation is quadratic.
        """
        if (prev_warm is not None and prev2_warm is not None
                and prev_warm.kref == warm.kref == prev2_warm.kref):
            x = 3.0 * (warm.x - prev_warm.x) + prev2_warm.x
            lam = 3.0 * (warm.lam_g - prev_warm.lam_g) + prev2_warm.lam_g
        elif prev_warm is not None and prev_warm.kref == warm.kref:
            x = 2.0 * warm.x - prev_warm.x
            lam = 2.0 * warm.lam_g - prev_warm.lam_g
        else:
            x, lam = warm.x.copy(), warm.lam_g.copy()
        lbx = np.concatenate([lower, self._free_lo])
        ubx = np.concatenate([upper, self._free_hi])
        thr = ACTIVE
        lamx = warm.active_x
        fixed = (lbx == ubx) | ((lamx < -thr) & np.isfinite(lbx)) | ((lamx > thr) & np.isfinite(ubx))
        st = self._structure(warm.active_g > thr, warm.active_g < -thr, fixed)
        ia, fidx, nq, nf = st.ia, st.fidx, st.nq, st.nf
        xb = np.where(lamx > thr, ubx, lbx)
        x[fixed] = xb[fixed]
        p = np.concatenate([p_tool, rot_cols(R_tool)[0], [warm.kref]])
        lam[st.inactive] = 0.0
        Kkt = st.kkt.copy()
        gf, g, J = self._kkt1_eval(x, p)
        for it in range(max_iter + 1):
            JA = J[st.rows, st.cols]
            c = g[ia] - st.target
            stat = gf[fidx] + JA.T @ lam[ia]
            # KKT residual of the scaled problem: stationarity to 1e-8, constraints (entries of
            # K/k_ref, O(1..100)) to 1e-6, i.e. the index to ~1e-7 relative
            if np.abs(stat).max(initial=0) < tol and np.abs(c).max(initial=0) < tol_c:
                break
            if it == max_iter:
                return None
            if st.hqq.dense_outputs:
                # column-major nonzeros of the dense (nq x nq) Hessian
                Kkt[:nq, :nq] = st.hqq.raw(x, p, lam)[0].reshape(nq, nq).T
            else:
                Kkt[:nq, :nq] = st.hqq(x, p, lam)[0]
            if st.hrest_dst is not None:
                # the epigraph Hessian's nonzeros that fall in the free epigraph block (the
                # others of that block are structural zeros: Kkt holds zeros there)
                Kkt[st.hrest_dst] = self._hrest_b.raw(x, p, lam)[0][st.hrest_src]
            Kkt[:nf, nf:] = JA.T
            Kkt[nf:, :nf] = JA
            try:
                sol = np.linalg.solve(Kkt, -np.concatenate([gf[fidx], c]))
            except np.linalg.LinAlgError:
                return None
            x[fidx] += sol[:nf]
            lam[ia] = sol[nf:]
            gf, g, J = self._kkt1_eval(x, p)
        lam_x = self._verified1(st, x, lam, gf, g, J, lbx, ubx, fixed, xb)
        if lam_x is None:
            return None
        return x, lam, lam_x, it, g

    def _kkt1_eval(self, x: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(grad f (nx,), g (ng,), dg/dx (ng, nx)) at x: g is a new array, grad f and dg/dx may
        be buffers that the next call overwrites."""
        out = []
        for i, (o, d, (r, c)) in enumerate(zip(self._kkt1_b.raw(x, p), self._kkt1_dense, self._kkt1_shapes)):
            if d is None:
                # a dense matrix: its column-major nonzeros, as BufferedFunction.__call__
                v = o.reshape(c, r).T.copy() if c > 1 else o
            else:
                d[0][d[1]] = o
                v = d[0] if c > 1 else d[0][:, 0]
            out.append(v.copy() if i == 1 else v)
        return out[0], out[1], out[2]

    def continuation_batch(self, x0: np.ndarray, lam0: np.ndarray, like: WarmStart, p_tool: np.ndarray,
                           R_tool: np.ndarray, lower: np.ndarray, upper: np.ndarray, max_iter: int = 3,
                           tol: float = 1e-8, tol_c: float = 1e-6) -> tuple[np.ndarray, list[PoseResult | None]]:
        """:meth:`continuation_step` at m waypoints at once, all with the active set of ``like``.

        x0 (m, nx), lam0 (m, ng): the starting primal-dual points (e.g. interpolated between two
        solved neighbours that share ``like``'s active set); p_tool (m, 3), R_tool (m, 3, 3);
        lower, upper (m, n) joint bounds. The KKT functions run mapped over the waypoints and the
        m Newton systems are solved together; each waypoint is verified as in the single step.
        Returns (ok (m,) bool, [PoseResult or None]); None where the step did not verify.
        """
        m, n = len(x0), self.n
        thr = ACTIVE
        lbx = np.concatenate([lower, np.broadcast_to(self._free_lo, (m, self._free_lo.size))], axis=1)
        ubx = np.concatenate([upper, np.broadcast_to(self._free_hi, (m, self._free_hi.size))], axis=1)
        lamx = like.active_x
        fixed = (lbx == ubx) | ((lamx < -thr) & np.isfinite(lbx)) | ((lamx > thr) & np.isfinite(ubx))
        fixed_any = fixed[0]
        if not np.all(fixed == fixed_any):
            return np.zeros(m, bool), [None] * m
        st = self._structure(like.active_g > thr, like.active_g < -thr, fixed_any)
        ia, fidx, nq, nf = st.ia, st.fidx, st.nq, st.nf
        na = len(ia)
        x, lam = np.array(x0, float), np.array(lam0, float)
        xb = np.where(lamx > thr, ubx, lbx)
        x[:, fixed_any] = xb[:, fixed_any]
        lam[:, st.inactive] = 0.0
        P = np.concatenate([p_tool, rot_cols(R_tool), np.full((m, 1), like.kref)], axis=1)
        kkt1 = self._mapped("kkt1", self._kkt1)
        hqq = self._mapped(("hqq",) + tuple(fidx[:nq]), st.hqq.function)
        hq_r, hq_c = hqq.triplets[0]
        hrest = None if st.hrest_dst is None else self._mapped("hrest", self._hrest)
        nx, ng = self._nx, len(self._lbg)
        (gf_r, _), (g_r, _), (j_r, j_c) = kkt1.triplets

        def kkt1_dense(xs: np.ndarray, Ps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            # (grad f (k, nx), g (k, ng), dg/dx (k, ng, nx)) from the nonzeros
            a, b, c = kkt1(xs, Ps)
            if a.shape[1] != nx:  # a sparse gradient (not the IWR's)
                a_nz, a = a, np.zeros((len(xs), nx))
                a[:, gf_r] = a_nz
            if b.shape[1] != ng:
                b_nz, b = b, np.zeros((len(xs), ng))
                b[:, g_r] = b_nz
            Jd = np.zeros((len(xs), ng, nx))
            Jd[:, j_r, j_c] = c
            return a, b, Jd

        gf, g, J = kkt1_dense(x, P)  # (m, nx), (m, ng), (m, ng, nx)
        done = np.zeros(m, bool)
        nit = np.zeros(m, int)
        for it in range(max_iter + 1):
            JA = J[:, st.rows, st.cols]  # (m, na, nf)
            c = g[:, ia] - st.target
            stat = gf[:, fidx] + np.einsum("kij,ki->kj", JA, lam[:, ia])
            conv = (np.abs(stat).max(axis=1, initial=0) < tol) & (np.abs(c).max(axis=1, initial=0) < tol_c)
            done |= conv
            todo = np.flatnonzero(~done)
            if todo.size == 0 or it == max_iter:
                break
            # every waypoint still to do (the usual first iteration): whole arrays, no row gathers
            full = todo.size == m
            sel = slice(None) if full else todo
            nit[sel] += 1
            xs, Ps, ls = x[sel], P[sel], lam[sel]
            K = np.zeros((todo.size, nf + na, nf + na))
            K[:, hq_r, hq_c] = hqq(xs, Ps, ls)[0]
            if hrest is not None:
                # the nonzeros in the free epigraph block (the block's other entries are zero)
                K[:, st.hrest_dst[0], st.hrest_dst[1]] = hrest(xs, Ps, ls)[0][:, st.hrest_src]
            JAt = JA[sel]
            K[:, :nf, nf:] = JAt.transpose(0, 2, 1)
            K[:, nf:, :nf] = JAt
            rhs = -np.concatenate([gf[sel][:, fidx], c[sel]], axis=1)
            try:
                sol = np.linalg.solve(K, rhs[..., None])[..., 0]
            except np.linalg.LinAlgError:
                sol = np.stack([_solve_or_nan(Kk, r) for Kk, r in zip(K, rhs)])
            if full:
                x[:, fidx] += sol[:, :nf]
                lam[:, ia] = sol[:, nf:]
                gf, g, J = kkt1_dense(x, P)
            else:
                x[np.ix_(todo, fidx)] += sol[:, :nf]
                lam[np.ix_(todo, ia)] = sol[:, nf:]
                gf[todo], g[todo], J[todo] = kkt1_dense(x[todo], P[todo])
        ok, lam_x = self._verified(st, x, lam, gf, g, J, lbx, ubx, fixed, xb)
        ok &= done & np.all(np.isfinite(x), axis=1)
        # the rows of fresh arrays owned by the results (x, lam, lam_x are this call's own)
        Q = np.clip(x[:, :n], lower, upper)
        legs = g[:, self.nl:self.nl + 6].copy()
        idx = (x[:, n] * like.kref).tolist() if self.m else [float("nan")] * m
        kref, nits = like.kref, nit.tolist()
        out: list[PoseResult | None] = [
            PoseResult(True, "newton", Q[k], idx[k], legs[k], Method.NLP, nit=nits[k], status="Newton_Converged",
                       warm=WarmStart(x=x[k], lam_g=lam[k], lam_x=lam_x[k], kref=kref)) if good else None
            for k, good in enumerate(ok.tolist())]
        return ok, out

    def _verified(self, st: _StepStructure, x: np.ndarray, lam: np.ndarray, gf: np.ndarray, g: np.ndarray,
                  J: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, fixed: np.ndarray,
                  xb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ok (m,), lam_x (m, nx)) of m Newton points (rows): the inactive constraints and the
        bounds hold (to 1e-9), the active constraints' multipliers and the fixed variables' bound
        multipliers -(grad f + J^T lam) have the signs of their bounds."""
        slack = _SLACK
        lbg, ubg, inact = self._lbg, self._ubg, st.inactive
        ok = ~np.any((g[:, inact] < lbg[inact] - slack) | (g[:, inact] > ubg[inact] + slack), axis=1)
        ok &= ~np.any((x < lbx - slack) | (x > ubx + slack), axis=1)
        ok &= ~np.any(lam[:, st.act_lo] > 0, axis=1) & ~np.any(lam[:, st.act_hi] < 0, axis=1)
        lam_x = np.where(fixed, -(gf + np.einsum("kij,ki->kj", J, lam)), 0.0)
        at_lo = fixed & (lbx != ubx) & (xb == lbx)
        at_hi = fixed & (lbx != ubx) & (xb == ubx)
        ok &= ~np.any(at_lo & (lam_x > 0), axis=1) & ~np.any(at_hi & (lam_x < 0), axis=1)
        return ok, lam_x

    @staticmethod
    def _verified1(st: _StepStructure, x: np.ndarray, lam: np.ndarray, gf: np.ndarray, g: np.ndarray,
                   J: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, fixed: np.ndarray,
                   xb: np.ndarray) -> np.ndarray | None:
        """:meth:`_verified` of one Newton point (1-D arrays), stopping at the first failed test:
        its bound multipliers lam_x (nx,), or None when the point does not verify. The same tests
        and the same arithmetic for lam_x (its einsum over a batch of one), in fewer numpy calls."""
        gi = g[st.inactive]
        if (gi < st.lbg_in).any() or (gi > st.ubg_in).any():
            return None
        if (x < lbx - _SLACK).any() or (x > ubx + _SLACK).any():
            return None
        if (lam[st.act_lo] > 0).any() or (lam[st.act_hi] < 0).any():
            return None
        lam_x = np.where(fixed, -(gf + np.einsum("kij,ki->kj", J[None], lam[None])[0]), 0.0)
        bounded = fixed & (lbx != ubx)
        if (lam_x[bounded & (xb == lbx)] > 0).any() or (lam_x[bounded & (xb == ubx)] < 0).any():
            return None
        return lam_x

    @staticmethod
    def active_set(warm: WarmStart) -> tuple:
        """Hashable active set of a solution: the signs of its active multipliers and its k_ref
        (solutions with equal active sets share one :meth:`continuation_batch`)."""
        ag, ax = warm.active_g, warm.active_x
        return ((ag > ACTIVE).tobytes(), (ag < -ACTIVE).tobytes(), (ax > ACTIVE).tobytes(), (ax < -ACTIVE).tobytes(),
                warm.kref)

    def _mapped(self, key: object, f: ca.Function) -> MappedNonzeros:
        b = self._batches.get(key)
        if b is None:
            b = self._batches[key] = MappedNonzeros(f)
        return b

    def _structure(self, up: np.ndarray, down: np.ndarray, fixed: np.ndarray) -> _StepStructure:
        """Index arrays of the Newton step for an active set (cached: it rarely changes)."""
        key = (up.tobytes(), down.tobytes(), fixed.tobytes())
        st = self._structures.get(key)
        if st is None:
            act_lo, act_hi = ~self._eq & down, ~self._eq & up
            A = self._eq | act_lo | act_hi
            ia = np.flatnonzero(A)
            n = self.n
            fq = np.flatnonzero(~fixed[:n])  # free joints
            fr = n + np.flatnonzero(~fixed[n:])  # free epigraph variables
            fidx = np.concatenate([fq, fr])
            nq, nf, na = len(fq), len(fidx), len(ia)
            hqq = self._hqq_b.get(tuple(fq))
            if hqq is None:
                hqq = self._hqq_b[tuple(fq)] = BufferedFunction(self.hessian_free(tuple(fq)))
            has_rest = self._hrest_b is not None and len(fr) > 0
            src = dst = None
            if has_rest:
                # position in the free epigraph block of each epigraph variable (-1: fixed)
                pos = np.full(self._nx - n, -1)
                pos[fr - n] = np.arange(len(fr))
                hr, hc = self._hrest_nz
                src = np.flatnonzero((pos[hr] >= 0) & (pos[hc] >= 0))
                dst = (nq + pos[hr[src]], nq + pos[hc[src]])
            st = _StepStructure(
                act_lo=act_lo, act_hi=act_hi, inactive=~A, ia=ia, fidx=fidx, nq=nq, nf=nf,
                target=np.where(act_hi, self._ubg, self._lbg)[ia],
                lbg_in=self._lbg[~A] - _SLACK, ubg_in=self._ubg[~A] + _SLACK,
                rows=ia[:, None], cols=fidx[None, :],
                kkt=np.zeros((nf + na, nf + na)), hqq=hqq,
                hrest_src=src, hrest_dst=dst)
            if len(self._structures) > 64:
                self._structures.clear()
            self._structures[key] = st
        return st

    def hessian_free(self, fq: tuple) -> ca.Function:
        """Lagrangian Hessian over the joints ``fq`` only (the locked carriage drops out)."""
        if fq not in self._hqq_free:
            name = "hqq_free_" + "_".join(map(str, fq))
            self._hqq_free[fq] = self._cache.derived(name, self._key, lambda: self._graph.hqq(name, fq))
        return self._hqq_free[fq]

    def solve_continuation(self, warm: WarmStart, prev_warm: WarmStart | None, p_tool: ArrayLike, R_tool: ArrayLike,
                           lower: np.ndarray, upper: np.ndarray,
                           prev2_warm: WarmStart | None = None) -> PoseResult | None:
        """:meth:`continuation_step` wrapped as a PoseResult (index from the epigraph variable)."""
        out = self.continuation_step(warm, prev_warm, p_tool, R_tool, lower, upper, prev2_warm=prev2_warm)
        if out is None:
            return None
        x, lam_g, lam_x, it, g = out
        q = np.clip(x[: self.n], lower, upper)
        kref = warm.kref
        legs = g[self.nl:self.nl + 6]
        # the epigraph value t k_ref is the index to the KKT tolerance (~1e-7 relative); the
        # deflection objective gives no index here (NaN: the caller evaluates it exactly)
        idx = x[self.n] * kref if self.m else float("nan")
        return PoseResult(True, "newton", q, float(idx), legs, Method.NLP, nit=it, status="Newton_Converged",
                          warm=WarmStart(x=x, lam_g=lam_g, lam_x=lam_x, kref=kref))

    def _run(self, solver: ca.Function, x0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, kref: float,
             p_tool: ArrayLike, R_tool: ArrayLike, exact: bool = True, **duals: np.ndarray) -> PoseResult:
        sol = solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=self._lbg, ubg=self._ubg, **duals)
        st = solver.stats()
        # raises on an interrupt IPOPT swallowed and on an aborted solve (dynamics.solver_status)
        converged, status = ipopt_outcome(st, "the refinement NLP")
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
                idx = np.array([_smooth(self.ev.index).index_from_objective(f * kref, self.ev.settings.tool_load)])
        ok = converged and viol[0] <= 1e-6 and np.isfinite(idx[0])
        lam_g, lam_x = np.asarray(sol["lam_g"]).ravel(), np.asarray(sol["lam_x"]).ravel()
        act_g = active_multipliers(lam_g, np.asarray(sol["g"]).ravel(), self._lbg, self._ubg)
        act_x = active_multipliers(lam_x, x, lbx, ubx)
        warm = WarmStart(x=x, lam_g=lam_g, lam_x=lam_x, kref=kref, act_g=act_g, act_x=act_x)
        return PoseResult(ok, status, q, float(idx[0]), L[0], Method.NLP,
                          nit=int(st.get("iter_count", 0)), status=status, warm=warm)
