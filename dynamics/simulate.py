"""Closed-loop simulation of a hydraulic Stewart platform: six valve + cylinder legs driving the
rigid platform, the controller sampled at the control period with zero-order hold.

Plant state (``StatePacking``): platform pose p (3) and unit quaternion (4) of X5 in X4, twist
xd (6: origin velocity and angular velocity, X4 axes), chamber pressures p1 (6), p2 (6), valve
spools and spool rates (6 + 6, if the spool dynamics are on) and the time t (1).

Plant equations (all written once with CasADi operations):
- legs: l = |p + R b - a|, stroke x = l - l_min, l' = J xd (dynamics.mechanics, thesis Eq. 37-40);
- valves: flows Q_A, Q_B of the spool opening (dynamics.hydraulics.valve_flows, seed 001 Eq. 10),
  spool dynamics (spool_rhs) or, without them, the spool equal to the held command;
- cylinders: pressure rates (seed 001 Eq. 9a-b / 15a-b) and piston forces with friction and end
  stops (Eq. 9c-d) (dynamics.hydraulics);
- platform: M xdd + h = J^T F + w_g + w_tool + w_wall (seed 001 Eq. 1-2, dynamics.mechanics).
The serial carriage of a hybrid robot only enters through the gravity vector in X4 of each
sample (the carriage follows its commanded trajectory; ASSUMPTION: the inertial forces of the
carriage's slow motion on the platform are neglected, they are below 1 % of gravity for the
IWR's joint limits).

Integration (``SimSettings.integrator``):
- "trapezoid" (default): the implicit trapezoid (A-stable, 2nd order) with a fixed number of
  substeps per control period, each solved by simplified Newton iterations whose matrix
  W = I - h/2 df/dx is evaluated and factorised once per period (``jacobian="period"``, at the
  period's start, by LAPACK inside the graph; ``trapezoid_period``) or once per chunk of periods
  and held (``jacobian="chunk"``, ``trapezoid_period_frozen``: the whole period one SX function).
  The controller and the measurement run in the same CasADi graph; periods run with
  ``Function.mapaccum`` in chunks (one Python call per chunk: the progress callback).
- "cvodes": SUNDIALS CVODES (BDF, error-controlled, reltol 1e-8, abstol 1e-10 in SI units)
  over each period inside the same mapaccum graph (``_period_function_cvodes``): the reference.

Why the default is 16 substeps (h = 0.125 ms), 2 iterations, the matrix per period: the smooth
friction (dynamics.hydraulics.cylinder: tanh width v_t = 1 mm/s, Stribeck velocity 10 mm/s)
has a slope b + F_s/v_t of about 3e5 N s/m near zero leg speed, and its falling branch drives a
stick-slip ripple; a Newton matrix held over a chunk (the former default, 4 substeps, 0.5 ms)
does not follow the slope as a leg crosses zero speed, and the unconverged iterations shifted
the ripple from 128 to 96 Hz and the example's maximum leg error from 21.1 to 26.3 um. Against
CVODES on the approach of examples/paths/thesis_line.csv (first 4 s): max leg and tool error
and the pressure extremes within 0.5 %, the ripple at 127 Hz (CVODES 128 Hz); 8 substeps with
2 iterations give the same maxima but miss a single leg's energy balance by 1.3 % on a slow
10 mm move (16: 0.04 %; tests/test_convergence.py). The convergence table (8/16/32/64
substeps, CVODES, wall time and real-time factor): benchmarks/bench_simulation.py
--convergence; on the whole planned example (131.4 s) the default is within 1.8 % (leg) and 3.5 %
(tool) of CVODES, and those maxima, set by the phase of a sustained stick-slip, are the figures
most sensitive to any perturbation (docs/validation.md says why and how much).

Compiled code, through the function seam (dynamics.function_source; compiled by ``stiffplan cache
build``, planner.validate.simulation_functions, gcc -O2; loaded from the cache directory when
there, else CasADi's virtual machine; the same values from both, to the bit):
- a controller that offers its trajectory-dependent numbers as a vector
  (``Controller.gain_vector``: the linear leg controllers p, phase-lag, acc-fb) runs with the plant
  as one Function over a block of ``SimSettings.chunk`` periods (``closed_loop_block``, named
  ``sim_block``: the controller with those numbers an input, then the plant step, by
  ``Function.mapaccum``), so its key does not depend on the trajectory and Python calls it once
  per block;
- any other controller runs on the virtual machine beside the plant's period step
  (``plant_step``, ``sim_step``: everything but the controller).
The chamber pressures' minimum over every step of each period is returned for
the cavitation check (``SimResult.p_step_min``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from collections.abc import Callable
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from dynamics.control.base import (REF_N, REF_INDEX, ControlContext, Controller)
from dynamics.disturbances import MeasurementNoise, ToolLoad, tool_wrench_x4
from dynamics import interrupt
from dynamics.errors import SolverError
from dynamics.hydraulics import (HydraulicCylinder, ServoValve, Supply, piston_force, pressure_rates, spool_rhs,
                                 valve_flows)
from dynamics.mechanics.stewart_dynamics import (StewartModel, forward_dynamics, inverse_dynamics_legs,
                                                 leg_acceleration_bias, leg_kinematics, matrix_to_quat, quat_rate,
                                                 quat_to_matrix)
from dynamics.batch import Batched
from dynamics.stewart import forward_kinematics, kinematic_jacobian
from dynamics.stewart import forward_kinematics_batch as _fk_batch

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from dynamics.expr import Expr


@dataclass(frozen=True)
class Wall:
    """A stiff environment (seed 001 Fig. 10, Eq. 19): the plane n . c = offset, c the platform
    centre of mass in X4; beyond it (penetration d = n . c - offset > 0) it pushes back along -n
    with K_env d, never pulling. A pure spring, as Eq. 19 (F_env = K_env (l_env - l)): the seed's
    environment model has no damping, and none is added here (the validation case
    seed001-fig10-wall, service/reproductions/seed001.py, shows what the seed's impedance does
    against it, Fig. 10)."""

    normal: tuple[float, float, float]
    offset_m: float
    stiffness_n_m: float


@dataclass(frozen=True, eq=False)
class StewartPlant:
    """The simulated machine: platform model (geometry, body incl. payload, tool point), tool frame
    rotation in X5, the six identical legs' cylinder and valve, the supply, the leg length at zero
    stroke, whether the spool dynamics are simulated, and an optional wall."""

    model: StewartModel
    cylinder: HydraulicCylinder
    valve: ServoValve
    supply: Supply
    length_min: float
    tool_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    spool_dynamics: bool = True
    wall: Wall | None = None

    def context(self, period: float, model: StewartModel | None = None) -> ControlContext:
        """The controller's view of this plant (its model may differ: a model error)."""
        return ControlContext(model=self.model if model is None else model, cylinder=self.cylinder,
                              valve=self.valve, supply=self.supply, length_min=self.length_min, period=period,
                              tool_rotation=self.tool_rotation)


INTEGRATORS = ("trapezoid", "cvodes")


@dataclass(frozen=True)
class SimSettings:
    """How the closed loop is integrated.

    period [s] control period; integrator: "trapezoid" (the fixed-step implicit trapezoid of
    ``trapezoid_period``, the default) or "cvodes" (SUNDIALS CVODES, variable-order BDF with
    error control, restarted every period: the reference); substeps per period (trapezoid: its
    steps; cvodes: the output points per period at which the chamber pressures are sampled for
    the cavitation check, the state itself is error-controlled); Newton iterations (trapezoid);
    reltol, abstol: CVODES tolerances (abstol acts on every state in SI units: m, m/s, Pa);
    jit (compile the trapezoid with gcc); chunk [periods per compiled call]; jacobian: where the
    trapezoid's simplified Newton matrix is refreshed ("period": every period inside the graph;
    "chunk": once per chunk, computed numerically and held, the whole period then one SX
    function)."""

    period: float = 0.002
    substeps: int = 16
    newton_iterations: int = 2
    jit: bool = False
    chunk: int = 250
    jacobian: str = "period"  # "period": Newton matrix per period (in the graph); "chunk": per chunk (held)
    integrator: str = "trapezoid"
    reltol: float = 1e-8
    abstol: float = 1e-10

    def __post_init__(self):
        if self.jacobian not in ("chunk", "period"):
            raise ValueError(f"SimSettings.jacobian must be 'chunk' or 'period', got {self.jacobian!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"SimSettings.integrator must be one of {', '.join(INTEGRATORS)}, got {self.integrator!r}")
        if self.substeps < 1 or self.newton_iterations < 1 or self.chunk < 1 or not self.period > 0:
            raise ValueError("SimSettings needs period > 0 and substeps, newton_iterations, chunk >= 1")
        if not (0 < self.reltol < 1 and 0 < self.abstol < 1):
            raise ValueError(f"SimSettings needs 0 < reltol, abstol < 1, got {self.reltol!r}, {self.abstol!r}")

    @property
    def step_s(self) -> float:
        """The trapezoid's fixed step h = period / substeps [s]."""
        return self.period / self.substeps

    def to_dict(self) -> dict:
        """The settings that determine the result (for the report / JSON)."""
        d = {"integrator": self.integrator, "period_s": self.period, "substeps": self.substeps}
        if self.integrator == "cvodes":
            d.update(reltol=self.reltol, abstol=self.abstol)
        else:
            d.update(step_s=self.step_s, newton_iterations=self.newton_iterations, newton_matrix=self.jacobian,
                     jit=self.jit)
        return d


MAX_SUBSTEPS = 1024


def sim_settings(integrator: str = "trapezoid", substeps: int | None = None, prefix: str = "--") -> SimSettings:
    """The settings of a named integrator as the front ends offer it (``--integrator``,
    ``--substeps``: None = the default, 16 for both). InputError naming the option (``prefix`` +
    name) and the allowed values for a bad one."""
    from dynamics.errors import InputError
    if integrator not in INTEGRATORS:
        raise InputError(f"{prefix}integrator: {integrator!r} is not an integrator; allowed: {', '.join(INTEGRATORS)}",
                         field=f"{prefix}integrator")
    if substeps is not None and not (isinstance(substeps, int) and 1 <= substeps <= MAX_SUBSTEPS):
        raise InputError(f"{prefix}substeps: {substeps!r} must be an integer in 1..{MAX_SUBSTEPS}",
                         field=f"{prefix}substeps")
    return SimSettings(integrator=integrator, **({} if substeps is None else {"substeps": substeps}))


@dataclass(frozen=True, eq=False)
class Reference:
    """Sampled reference at the control period: t (K,), legs l, ld, ldd (K, 6), platform pose
    R (K, 3, 3), p (K, 3), twist xd, xdd (K, 6), gravity in X4 g (K, 3)."""

    t: np.ndarray
    l: np.ndarray  # noqa: E741 (the seeds' symbol; ``Reference.l`` is read throughout)
    ld: np.ndarray
    ldd: np.ndarray
    R: np.ndarray
    p: np.ndarray
    xd: np.ndarray
    xdd: np.ndarray
    g: np.ndarray

    @property
    def n(self) -> int:
        return len(self.t)

    def packed(self) -> np.ndarray:
        """(REF_N, K) columns in the layout of dynamics.control.base.REF_SIZES."""
        Rc = self.R.transpose(0, 2, 1).reshape(-1, 9)  # column-major, as ca.reshape(., 3, 3)
        return np.column_stack([self.l, self.ld, self.ldd, Rc, self.p, self.xd, self.xdd, self.g,
                                self.t[:, None]]).T


def forward_kinematics_batch(a: ArrayLike, b: ArrayLike, legs: ArrayLike, R0: ArrayLike | None = None,
                             p0: ArrayLike | None = None, tol: float = 1e-12,
                             maxiter: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """Stewart forward kinematics for (K, 6) leg lengths, all samples at once (Newton on Eq. 37
    with the Jacobian of Eq. 40, dynamics.stewart.forward_kinematics_batch, every sample started
    from the first sample's pose). Returns R (K, 3, 3), p (K, 3); raises SolverError if it fails."""
    legs = np.atleast_2d(np.asarray(legs, float))
    K = len(legs)
    first = forward_kinematics(a, b, legs[0], R0, p0)
    if not first.success:
        raise SolverError(f"forward kinematics failed at the first sample: {first.message}")
    R, p, res = _fk_batch(a, b, legs, np.repeat(first.R[None], K, axis=0), np.repeat(first.p[None], K, axis=0),
                          tol=tol, maxiter=maxiter)
    if not np.max(res) < tol:
        raise SolverError(f"forward kinematics did not converge (max leg residual {np.max(res):.3g} m)")
    return R, p


_MODEL_BATCHES: dict = {}  # (id(model), kind) -> (model, Batched)


def _model_batch(model: StewartModel, kind: str) -> Batched:
    """The platform's CasADi expressions evaluated over numpy rows (dynamics.batch.Batched), one
    model for the simulation and its post-processing: "samples": (q [w,x,y,z], p, xd) -> (R
    (column-major 9), legs L (6), leg rates J xd (6)) by quat_to_matrix and leg_kinematics (Eq.
    37-40); "bias": (R (column-major 9), p, xd) -> J' xd (leg_acceleration_bias, seed 001 Eq. A2b)."""
    hit = _MODEL_BATCHES.get((id(model), kind))
    if hit is not None and hit[0] is model:
        return hit[1]
    p, xd = ca.SX.sym("p", 3), ca.SX.sym("xd", 6)
    if kind == "samples":
        q = ca.SX.sym("q", 4)
        R = quat_to_matrix(q)
        L, _, _, J = leg_kinematics(model, R, p)
        f = ca.Function("sim_samples", [q, p, xd], [ca.reshape(R, 9, 1), L, J @ xd])
    else:
        r9 = ca.SX.sym("R", 9)
        f = ca.Function("leg_bias", [r9, p, xd], [leg_acceleration_bias(model, ca.reshape(r9, 3, 3), p, xd)])
    if len(_MODEL_BATCHES) > 32:
        _MODEL_BATCHES.clear()
    b = Batched(f, chunk=4096)
    _MODEL_BATCHES[(id(model), kind)] = (model, b)
    return b


def reference_from_legs(model: StewartModel, t: ArrayLike, legs: ArrayLike, ld: ArrayLike, ldd: ArrayLike,
                        g: ArrayLike) -> Reference:
    """Reference of a leg trajectory: platform poses by forward kinematics, twists from the legs
    (xd = J^-1 l', xdd = J^-1 (l'' - J' xd), seed 001 Eq. A2a-b)."""
    t = np.asarray(t, float)
    legs, ld, ldd = (np.atleast_2d(np.asarray(v, float)) for v in (legs, ld, ldd))
    g = np.broadcast_to(np.asarray(g, float), (len(t), 3)).copy()
    R, p = forward_kinematics_batch(model.a, model.b, legs)
    J = kinematic_jacobian(model.a, model.b, R, p)
    xd = np.linalg.solve(J, ld[..., None])[..., 0]
    bias = _model_batch(model, "bias")(R.transpose(0, 2, 1).reshape(-1, 9), p, xd)[0]  # J' xd
    xdd = np.linalg.solve(J, (ldd - bias)[..., None])[..., 0]
    return Reference(t=t, l=legs, ld=ld, ldd=ldd, R=R, p=p, xd=xd, xdd=xdd, g=g)


# ---------------------------------------------------------------------------------------------
# Plant equations
# ---------------------------------------------------------------------------------------------
class StatePacking:
    """Slices of the plant state vector: the core (pose, twist, pressures, time), integrated by the
    implicit trapezoid, then the spools (linear, integrated exactly, see ``spool_transition``)."""

    def __init__(self, plant: StewartPlant):
        self.spool = plant.spool_dynamics
        self.p, self.q, self.xd, self.p1, self.p2 = slice(0, 3), slice(3, 7), slice(7, 13), slice(13, 19), slice(19, 25)
        self.t = slice(25, 26)
        self.n_core = 26
        if self.spool:
            self.s, self.sd = slice(26, 32), slice(32, 38)
        self.n = 38 if self.spool else 26


def spool_transition(valve: ServoValve, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of one spool (dynamics.hydraulics.spool_rhs, linear):
    [s, s']_{k+1} = Phi [s, s']_k + Gam c over a step h. Returns Phi (2, 2), Gam (2,)."""
    from scipy.linalg import expm
    w, z = valve.omega, valve.spool_damping
    A = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
    B = np.array([0.0, w * w])
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2] = A * h, B * h
    E = expm(M)
    return E[:2, :2], E[:2, 2]


def _tool_wrench_x4(plant: StewartPlant, load: ToolLoad, R, t):
    return tool_wrench_x4(load, R, plant.model.tool, plant.tool_rotation, t)


def _wall_wrench(plant: StewartPlant, R, p, xd):
    if plant.wall is None:
        return ca.DM.zeros(6)
    w = plant.wall
    n = ca.DM(np.asarray(w.normal, float) / np.linalg.norm(w.normal))
    c_body = ca.DM(plant.model.body.com)
    rc = R @ c_body
    d = ca.dot(n, p + rc) - w.offset_m
    mag = ca.if_else(d > 0, w.stiffness_n_m * d, 0.0)
    f = -mag * n
    return ca.vertcat(f, ca.cross(rc, f))


def plant_rhs(plant: StewartPlant, load: ToolLoad) -> ca.Function:
    """Core rhs(x_core, u, p) -> xdot_core with u = [spool openings (6); gravity in X4 (3)]."""
    sp = StatePacking(plant)
    x = ca.SX.sym("x", sp.n_core)
    u = ca.SX.sym("u", 9)
    par = ca.SX.sym("p", 0)
    spool, g = u[0:6], u[6:9]
    pp, q, xd, p1, p2 = x[sp.p], x[sp.q], x[sp.xd], x[sp.p1], x[sp.p2]
    t = x[sp.t][0]
    R = quat_to_matrix(q)
    L, s, RB, J = leg_kinematics(plant.model, R, pp)
    v = J @ xd
    xs = L - plant.length_min
    cyl, valve, sup = plant.cylinder, plant.valve, plant.supply
    dp1, dp2, F = [], [], []
    for i in range(6):
        qa, qb = valve_flows(valve, spool[i], sup.pressure_pa, sup.tank_pressure_pa, p1[i], p2[i])
        a_, b_ = pressure_rates(cyl, xs[i], v[i], p1[i], p2[i], qa, qb)
        dp1.append(a_)
        dp2.append(b_)
        F.append(piston_force(cyl, xs[i], v[i], p1[i], p2[i]))
    F = ca.vertcat(*F)
    w_ext = _wall_wrench(plant, R, pp, xd)
    if not load.is_zero:
        w_ext = w_ext + _tool_wrench_x4(plant, load, R, t)
    xdd = forward_dynamics(plant.model, R, pp, xd, F, g, w_ext)
    parts = [xd[0:3], quat_rate(q, xd[3:6]), xdd, ca.vertcat(*dp1), ca.vertcat(*dp2), ca.DM.ones(1)]
    return ca.Function("stewart_rhs", [x, u, par], [ca.vertcat(*parts)])


def measurement_expr(plant: StewartPlant, load: ToolLoad, x: Expr, noise_l: Expr, noise_p: Expr) -> Expr:
    """Packed sampled measurement (dynamics.control.base.MEAS_SIZES) of the plant state x."""
    sp = StatePacking(plant)
    R = quat_to_matrix(x[sp.q])
    pp = x[sp.p]
    L, _, _, J = leg_kinematics(plant.model, R, pp)
    ld = J @ x[sp.xd]
    w_tool = ca.DM.zeros(6) if load.is_zero else _tool_wrench_x4(plant, load, R, x[sp.t][0])
    return ca.vertcat(L + noise_l, ld, x[sp.p1] + noise_p[0:6], x[sp.p2] + noise_p[6:12],
                      _wall_wrench(plant, R, pp, x[sp.xd]), w_tool)


def null_pressures(plant: StewartPlant, F: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Chamber pressures holding the leg forces F (6,) at rest with equal drops over the supply
    and the tank edge (ps - p1 = p2 - pt, the limit of seed 001 Eq. 22 at zero speed)."""
    cyl, sup = plant.cylinder, plant.supply
    A1, A2 = cyl.piston_area_m2, cyl.rod_side_area_m2
    d = (A1 * sup.pressure_pa - A2 * sup.tank_pressure_pa - np.asarray(F, float)) / (A1 + A2)
    return sup.pressure_pa - d, sup.tank_pressure_pa + d


def initial_state(plant: StewartPlant, ref: Reference, k: int = 0) -> np.ndarray:
    """Plant at rest at the reference pose of sample k with the static leg forces (true model)."""
    sp = StatePacking(plant)
    x = np.zeros(sp.n)
    R, p = ref.R[k], ref.p[k]
    x[sp.p] = p
    x[sp.q] = matrix_to_quat(R)
    F = np.asarray(inverse_dynamics_legs(plant.model, ca.DM(R), ca.DM(p), ca.DM.zeros(6), ca.DM.zeros(6),
                                         ca.DM(ref.g[k]), ca.DM.zeros(6))).ravel()
    x[sp.p1], x[sp.p2] = null_pressures(plant, F)
    x[sp.t] = ref.t[k]
    return x


# ---------------------------------------------------------------------------------------------
# Closed loop
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class SimResult:
    """Closed-loop result at the control samples (after each period; t[k] = ref.t[k] + T).

    t (K,); x (K, nx) plant states; u (K, 6) the saturated, held valve commands of each period;
    u_raw (K, 6) before saturation; legs (K, 6) [m], leg_rates (K, 6); p1, p2 (K, 6) [Pa];
    R (K, 3, 3), p (K, 3) platform poses; ref the reference; wall_force (K,) [N] magnitude of
    the wall force; success/message; wall_time_s [s] of the run; real_time_factor = simulated /
    wall time; p_step_min (K, 12) [Pa] the lowest p1 (6), p2 (6) over every integration step of
    each period (trapezoid: its substeps; cvodes: ``substeps`` output points), for the
    cavitation check between the samples; settings: how it was integrated.
    """

    success: bool
    message: str
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    u_raw: np.ndarray
    legs: np.ndarray
    leg_rates: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    R: np.ndarray
    p: np.ndarray
    wall_force: np.ndarray
    ref: Reference
    wall_time_s: float
    controller: str
    build_time_s: float = 0.0  # of wall_time_s: building (and jit-compiling) the loop
    p_step_min: np.ndarray | None = None  # (K, 12) [Pa] min of p1 (6), p2 (6) over each period's steps
    settings: SimSettings | None = None

    @property
    def real_time_factor(self) -> float:
        dur = self.t[-1] - self.ref.t[0] if len(self.t) else 0.0
        return dur / self.wall_time_s if self.wall_time_s > 0 else float("inf")

    @property
    def run_time_factor(self) -> float:
        """Simulated time / wall time of the run alone (without building the loop)."""
        dur = self.t[-1] - self.ref.t[0] if len(self.t) else 0.0
        run = self.wall_time_s - self.build_time_s
        return dur / run if run > 0 else float("inf")

    @property
    def leg_error(self) -> np.ndarray:
        """(K, 6) reference minus simulated leg length [m], both at the end of each period."""
        lref = np.vstack([self.ref.l[1:], self.ref.l[-1:]])
        return lref - self.legs


_JIT_OPTS = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"], "verbose": False}}  # gcc -O1


def _rhs_and_jacobian(rhs: ca.Function, opts: dict | None = None) -> tuple[ca.Function, ca.Function]:
    """The plant's right-hand side without parameters as SX functions f(x, u) and df/dx(x, u)
    (``opts``: CasADi function options, e.g. jit)."""
    xs = ca.SX.sym("x", rhs.size1_in(0))
    us = ca.SX.sym("u", rhs.size1_in(1))
    fx = rhs(xs, us, ca.DM.zeros(0))
    opts = opts or {}
    return ca.Function("f", [xs, us], [fx], opts), ca.Function("dfdx", [xs, us], [ca.jacobian(fx, xs)], opts)


def trapezoid_period(rhs: ca.Function, period: float, substeps: int, iterations: int, jit: bool = False,
                     spool: tuple[np.ndarray, np.ndarray] | None = None, track: slice | None = None) -> ca.Function:
    """One period of the implicit trapezoid x_{k+1} = x_k + h/2 (f(x_k, u_k) + f(x_{k+1}, u_{k+1})),
    h = period / substeps: ``step(x, y, c, g) -> (x_next, y_next)`` with x the core state, y the
    six spools' [s (6); s' (6)] (empty without spool dynamics), c the held valve command (6) and
    g the held gravity (3); a third output, the minimum of x[track] over the substeps (see
    ``_trapezoid_substeps``; empty without ``track``). The spools follow the exact discretisation
    ``spool`` = (Phi, Gam) of their linear dynamics (without: the opening equals c), so
    u_k = [s(t_k); g] is known at every substep and the implicit part keeps only the 26 core
    states.

    Newton is simplified: its matrix W = I - h/2 df/dx(x_0, u_0) is taken at the period's start
    and inverted once inside the graph by CasADi's own sparse QR ("qr": no BLAS, so the result does not
    depend on OpenBLAS's thread count, as LAPACK's LU did by a few ulp that a stick-slip phase amplifies
    at a 10 ms period); the first iterate is x_k + W^-1 h f(x_k, u_k) (a linearly implicit step),
    further iterations x <- x - W^-1 (x - x_k - h/2 (f_k + f(x))).
    ``jit`` compiles f and df/dx with gcc."""
    f, jac = _rhs_and_jacobian(rhs, _JIT_OPTS if jit else {})
    nx = rhs.size1_in(0)
    h = period / substeps
    x0 = ca.MX.sym("x0", nx)
    ny = 12 if spool is not None else 0
    y0 = ca.MX.sym("y0", ny)
    c = ca.MX.sym("c", 6)
    g = ca.MX.sym("g", 3)
    ys, openings = _spool_openings(spool, y0, c, substeps)
    W = ca.MX.eye(nx) - 0.5 * h * jac(x0, ca.vertcat(openings[0], g))
    Winv = ca.solve(W, ca.MX.eye(nx), "qr")
    xk, low = _trapezoid_substeps(f, x0, openings, g, Winv, h, iterations, track)
    yf = ys[-1] if spool is not None else ca.MX.zeros(0)
    return ca.Function("trapezoid_period", [x0, y0, c, g], [xk, yf, low])


def _spool_openings(spool: tuple[np.ndarray, np.ndarray] | None, y0: Expr, c: Expr,
                    substeps: int) -> tuple[list, list]:
    """Spool states [s (6); s' (6)] at the substeps by the exact discretisation (Phi, Gam) of
    their linear dynamics under the held command c, and the openings s; without spool dynamics
    the opening is c throughout. Returns (states, openings), substeps + 1 entries each."""
    if spool is None:
        return [y0], [c] * (substeps + 1)
    Phi, Gam = spool
    P = ca.DM(np.kron(Phi, np.eye(6)))  # acts on [s (6); s' (6)]
    G = ca.DM(np.kron(Gam.reshape(2, 1), np.eye(6)))
    ys = [y0]
    for _ in range(substeps):
        ys.append(P @ ys[-1] + G @ c)
    return ys, [y[0:6] for y in ys]


def _trapezoid_substeps(f: ca.Function, x0: Expr, openings: list, g: Expr, Winv: Expr, h: float,
                        iterations: int, track: slice | None = None) -> tuple[Expr, Expr]:
    """The implicit trapezoid over the substeps with the simplified Newton matrix inverse Winv:
    first iterate x_k + Winv h f(x_k, u_k), then x <- x - Winv (x - x_k - h/2 (f_k + f(x))).
    Returns (x at the period's end, the elementwise minimum of x[track] over the substeps' end
    points: the chamber pressures for the cavitation check on every step; empty without track)."""
    xk = x0
    fk = f(xk, ca.vertcat(openings[0], g))
    low = None
    for k in range(len(openings) - 1):
        un = ca.vertcat(openings[k + 1], g)
        xn = xk + Winv @ (h * fk)
        fn = f(xn, un)
        for _ in range(iterations - 1):
            xn = xn - Winv @ (xn - xk - 0.5 * h * (fk + fn))
            fn = f(xn, un)
        xk, fk = xn, fn
        if track is not None:
            low = xk[track] if low is None else ca.fmin(low, xk[track])
    return xk, (low if low is not None else ca.DM.zeros(0))


def trapezoid_period_frozen(rhs: ca.Function, period: float, substeps: int, iterations: int,
                            spool: tuple[np.ndarray, np.ndarray] | None = None,
                            track: slice | None = None) -> tuple[ca.Function, ca.Function]:
    """As ``trapezoid_period`` but with the Newton matrix's inverse given from outside, Winv
    (nx x nx) = (I - h/2 df/dx)^-1 evaluated at the start of a chunk of periods and held over it;
    all in SX (one compilable function). Returns (SX function step(x, y, c, g, Winv) -> (x, y,
    min of x[track] over the substeps), SX function dfdx(x, u))."""
    f, jac = _rhs_and_jacobian(rhs)
    nx = rhs.size1_in(0)
    h = period / substeps
    x0 = ca.SX.sym("x0", nx)
    ny = 12 if spool is not None else 0
    y0 = ca.SX.sym("y0", ny)
    c = ca.SX.sym("c", 6)
    g = ca.SX.sym("g", 3)
    Wi = ca.SX.sym("Winv", nx, nx)
    ys, openings = _spool_openings(spool, y0, c, substeps)
    xk, low = _trapezoid_substeps(f, x0, openings, g, Wi, h, iterations, track)
    yf = ys[-1] if spool is not None else ca.SX.zeros(0)
    return ca.Function("trapezoid_period_frozen", [x0, y0, c, g, Wi], [xk, yf, low]), jac


def _period_function_frozen(plant: StewartPlant, ctx: ControlContext, controller: Controller, load: ToolLoad,
                            settings: SimSettings):
    """One control period in SX (measurement, controller, saturation, plant step), the Newton
    matrix inverse an input: period(xz, r, nl, np, Winv) -> (xz_next, [u; u_raw])."""
    sp = StatePacking(plant)
    nz = controller.n_state()
    rhs = plant_rhs(plant, load)
    spool = spool_transition(plant.valve, settings.period / settings.substeps) if sp.spool else None
    step, jac = trapezoid_period_frozen(rhs, settings.period, settings.substeps, settings.newton_iterations, spool,
                                        slice(sp.p1.start, sp.p2.stop))
    x = ca.SX.sym("x", sp.n)
    z = ca.SX.sym("z", nz)
    r = ca.SX.sym("r", REF_N)
    nl = ca.SX.sym("nl", 6)
    npr = ca.SX.sym("np", 12)
    Wi = ca.SX.sym("Winv", sp.n_core, sp.n_core)
    meas = measurement_expr(plant, load, x, nl, npr)
    u_raw, z_next = controller.law(ctx, z, meas, r)
    u = ca.fmin(ca.fmax(u_raw, -1.0), 1.0)
    g = r[REF_INDEX["g"][0]:REF_INDEX["g"][1]]
    xc, yn, low = step(x[0:sp.n_core], x[sp.n_core:sp.n], u, g, Wi)
    opts = _JIT_OPTS if settings.jit else {}
    zn = z_next if nz else ca.SX.zeros(0)
    one = ca.Function("period", [ca.vertcat(x, z), r, nl, npr, Wi],
                      [ca.vertcat(xc, yn, zn), ca.vertcat(u, u_raw, low)], opts)
    return one, jac


def plant_step(plant: StewartPlant, load: ToolLoad, settings: SimSettings) -> ca.Function:
    """The plant's default integration over one control period, ``trapezoid_period`` of the plant
    (everything but the controller: it depends on the plant, the tool load and the settings, not
    on the trajectory), named ``sim_step``: step(x, y, c, g) -> (x_next, y_next, min pressures)."""
    sp = StatePacking(plant)
    rhs = plant_rhs(plant, load)
    spool = spool_transition(plant.valve, settings.period / settings.substeps) if sp.spool else None
    step = trapezoid_period(rhs, settings.period, settings.substeps, settings.newton_iterations, settings.jit, spool,
                            slice(sp.p1.start, sp.p2.stop))
    ins = step.mx_in()
    return ca.Function("sim_step", ins, step(*ins), ["x", "y", "c", "g"], ["xf", "yf", "low"])


def compiled_plant_step(plant: StewartPlant, load: ToolLoad, settings: SimSettings) -> ca.Function:
    """:func:`plant_step` through the function seam (dynamics.function_source): the library
    compiled by ``stiffplan cache build`` when the cache holds it (about 2.5x faster, the same
    values: generated from this very Function, gcc -O2), else the plain Function (recorded as wanted).
    With ``settings.jit`` CasADi's own jit serves instead (nothing is looked up)."""
    step = plant_step(plant, load, settings)
    if settings.jit:
        return step
    from dynamics.function_source import function_source
    return function_source().function(step, fast=True)


def _period_function(plant: StewartPlant, ctx: ControlContext, controller: Controller, load: ToolLoad,
                     settings: SimSettings):
    sp = StatePacking(plant)
    nz = controller.n_state()
    step = compiled_plant_step(plant, load, settings)
    X, Z, Rr, NL, NP, U, Uraw, Zn = _controlled_period(plant, ctx, controller, load, sp.n, nz)
    Xc, Yn, low = step(X[0:sp.n_core], X[sp.n_core:sp.n], U, Rr[REF_INDEX["g"][0]:REF_INDEX["g"][1]])
    Xn = ca.vertcat(Xc, Yn)
    one = ca.Function("period", [ca.vertcat(X, Z), Rr, NL, NP], [ca.vertcat(Xn, Zn), ca.vertcat(U, Uraw, low)])
    return one


def _controlled_period(plant: StewartPlant, ctx: ControlContext, controller: Controller, load: ToolLoad,
                       nx: int, nz: int) -> tuple:
    """The MX inputs of one control period (state x, controller state z, reference r, leg and
    pressure noise) and the controller's outputs on them (u saturated, u_raw, z_next)."""
    X = ca.MX.sym("x", nx)
    Z = ca.MX.sym("z", nz)
    Rr = ca.MX.sym("r", REF_N)
    NL = ca.MX.sym("nl", 6)
    NP = ca.MX.sym("np", 12)
    U, Uraw, Zn = controller_function(plant, ctx, controller, load)(X, Z, Rr, NL, NP)
    return X, Z, Rr, NL, NP, U, Uraw, Zn


def controller_function(plant: StewartPlant, ctx: ControlContext, controller: Controller, load: ToolLoad,
                         gains: bool = False) -> ca.Function:
    """The sampled controller ctrl(x, z, r, nl, np) -> (u saturated, u_raw, z_next) (SX); with
    ``gains`` a sixth input, the vector of ``controller.gain_vector(ctx)`` (its law from
    ``controller.with_gain_vector``: the constants that depend on the trajectory are then an input)."""
    sp = StatePacking(plant)
    nz = controller.n_state()
    x = ca.SX.sym("x", sp.n)
    z = ca.SX.sym("z", nz)
    r = ca.SX.sym("r", REF_N)
    nl = ca.SX.sym("nl", 6)
    npr = ca.SX.sym("np", 12)
    ins = [x, z, r, nl, npr]
    law = controller
    if gains:
        values = controller.gain_vector(ctx)
        if values is None:
            raise ValueError(f"controller {controller.name!r} offers no gains vector")
        gs = ca.SX.sym("gains", len(values))
        law, ins = controller.with_gain_vector(gs), ins + [gs]
    meas = measurement_expr(plant, load, x, nl, npr)
    u_raw, z_next = law.law(ctx, z, meas, r)
    u = ca.fmin(ca.fmax(u_raw, -1.0), 1.0)
    return ca.Function("ctrl", ins, [u, u_raw, ca.vertcat(z_next) if nz else ca.DM.zeros(0)])


def closed_loop_block(plant: StewartPlant, ctx: ControlContext, controller: Controller, load: ToolLoad,
                      settings: SimSettings, chunk: int) -> ca.Function:
    """``chunk`` control periods of the default closed loop (the controller with its gains an
    input, ``controller_function``, then :func:`plant_step`) run by ``Function.mapaccum`` as one
    Function, named ``sim_block``: block(xz, r (REF_N x chunk), nl (6 x chunk), np (12 x chunk),
    gains) -> (xz after each period (nx + nz, chunk), [u; u_raw; min pressures] (24, chunk)).
    It depends on the plant, the tool load, the settings, the chunk and the controller's law, not
    on the trajectory (its gains are an input), so one compiled library (``stiffplan cache
    build``) serves every trajectory; its values are those of ``_period_function``'s loop (the
    same operations)."""
    sp = StatePacking(plant)
    nz = controller.n_state()
    ctrl = controller_function(plant, ctx, controller, load, gains=True)
    step = plant_step(plant, load, settings)
    ng = ctrl.size1_in(5)
    X, Z, Rr = ca.MX.sym("x", sp.n), ca.MX.sym("z", nz), ca.MX.sym("r", REF_N)
    NL, NP, G = ca.MX.sym("nl", 6), ca.MX.sym("np", 12), ca.MX.sym("gains", ng)
    U, Uraw, Zn = ctrl(X, Z, Rr, NL, NP, G)
    Xc, Yn, low = step(X[0:sp.n_core], X[sp.n_core:sp.n], U, Rr[REF_INDEX["g"][0]:REF_INDEX["g"][1]])
    one = ca.Function("period", [ca.vertcat(X, Z), Rr, NL, NP, G], [ca.vertcat(Xc, Yn, Zn), ca.vertcat(U, Uraw, low)])
    acc = one.mapaccum("periods", chunk, [0], [0])
    XZ0, Rb = ca.MX.sym("xz", sp.n + nz), ca.MX.sym("r", REF_N, chunk)
    NLb, NPb, Gb = ca.MX.sym("nl", 6, chunk), ca.MX.sym("np", 12, chunk), ca.MX.sym("gains", ng)
    XZ, Us = acc(XZ0, Rb, NLb, NPb, ca.repmat(Gb, 1, chunk))
    return ca.Function("sim_block", [XZ0, Rb, NLb, NPb, Gb], [XZ, Us], ["xz", "r", "nl", "np", "gains"],
                       ["xz_next", "u"])


def compiled_closed_loop(plant: StewartPlant, ctx: ControlContext, controller: Controller, load: ToolLoad,
                         settings: SimSettings, chunk: int) -> ca.Function:
    """:func:`closed_loop_block` through the function seam (dynamics.function_source): the
    library ``stiffplan cache build`` compiled when the cache holds it, else the plain Function
    (recorded as wanted)."""
    from dynamics.function_source import function_source
    return function_source().function(closed_loop_block(plant, ctx, controller, load, settings, chunk), fast=True)


def full_rhs(plant: StewartPlant, load: ToolLoad) -> ca.Function:
    """The whole plant as one ODE for CVODES: rhs(x, [c (6); g (3)], []) -> xdot with x the full
    state (core, then the spools' s, s' with their dynamics dynamics.hydraulics.spool_rhs under
    the held command c; without spool dynamics the opening is c)."""
    sp = StatePacking(plant)
    core = plant_rhs(plant, load)
    x = ca.SX.sym("x", sp.n)
    u = ca.SX.sym("u", 9)
    c, g = u[0:6], u[6:9]
    if sp.spool:
        ds, dsd = spool_rhs(plant.valve, x[sp.s], x[sp.sd], c)
        xdot = ca.vertcat(core(x[0:sp.n_core], ca.vertcat(x[sp.s], g), ca.DM.zeros(0)), ds, dsd)
    else:
        xdot = core(x, u, ca.DM.zeros(0))
    return ca.Function("stewart_full_rhs", [x, u, ca.SX.sym("p", 0)], [xdot])


def _period_function_cvodes(plant: StewartPlant, ctx: ControlContext, controller: Controller, load: ToolLoad,
                            settings: SimSettings) -> ca.Function:
    """One control period with CVODES (tolerances ``settings.reltol``/``abstol``, the exact
    Jacobian CasADi derives): period(xz, r, nl, np) -> (xz_next, [u; u_raw; min chamber pressures
    over the ``settings.substeps`` output points of the period])."""
    sp = StatePacking(plant)
    nz = controller.n_state()
    rhs = full_rhs(plant, load)
    xs = ca.SX.sym("x", sp.n)
    us = ca.SX.sym("u", 9)
    grid = [settings.period * (k + 1) / settings.substeps for k in range(settings.substeps)]
    integ = ca.integrator("cvodes_period", "cvodes", {"x": xs, "p": us, "ode": rhs(xs, us, ca.DM.zeros(0))}, 0.0,
                          grid, {"abstol": settings.abstol, "reltol": settings.reltol, "max_num_steps": 200000,
                                 "show_eval_warnings": False})
    X, Z, Rr, NL, NP, U, Uraw, Zn = _controlled_period(plant, ctx, controller, load, sp.n, nz)
    XG = integ(x0=X, p=ca.vertcat(U, Rr[REF_INDEX["g"][0]:REF_INDEX["g"][1]]))["xf"]
    pr = slice(sp.p1.start, sp.p2.stop)
    low = XG[pr, 0]
    for k in range(1, settings.substeps):
        low = ca.fmin(low, XG[pr, k])
    return ca.Function("period", [ca.vertcat(X, Z), Rr, NL, NP], [ca.vertcat(XG[:, -1], Zn), ca.vertcat(U, Uraw, low)])


def simulate(plant: StewartPlant, controller: Controller, ref: Reference, load: ToolLoad = ToolLoad(),
             noise: MeasurementNoise = MeasurementNoise(), settings: SimSettings = SimSettings(),
             controller_model: StewartModel | None = None, x0: np.ndarray | None = None,
             progress: Callable[[int, int], None] | None = None) -> SimResult:
    """Run the closed loop over the reference samples (one control period per sample).

    ``controller_model``: the platform model the controller uses (default: the plant's own).
    ``progress(done, total)`` is called after every chunk of periods.
    """
    if abs(float(np.median(np.diff(ref.t))) - settings.period) > 1e-9 * max(1.0, settings.period) and ref.n > 1:
        raise ValueError(f"reference sampled at {np.median(np.diff(ref.t))} s, control period {settings.period} s")
    ctx = plant.context(settings.period, controller_model)
    sp = StatePacking(plant)
    t_start = time.perf_counter()
    frozen = settings.jacobian == "chunk" and settings.integrator == "trapezoid"
    K = ref.n
    gains = (controller.gain_vector(ctx) if settings.integrator == "trapezoid" and not frozen and not settings.jit
             else None)
    # the block of a gains vector always has settings.chunk periods (the last one padded): one key
    chunk = settings.chunk if gains is not None else max(1, min(settings.chunk, K))
    key = (id(plant), id(controller), id(controller_model), load, settings, chunk)
    hit = _BUILT.get(key)
    if hit is not None and hit[0] is plant and hit[1] is controller and hit[2] is controller_model:
        acc, jac = hit[3], hit[4]
    else:
        if gains is not None:  # one Function over the chunk, its library trajectory-independent
            one, jac = None, None
            acc = compiled_closed_loop(plant, ctx, controller, load, settings, chunk)
        elif settings.integrator == "cvodes":
            one, jac = _period_function_cvodes(plant, ctx, controller, load, settings), None
        elif frozen:
            one, jac = _period_function_frozen(plant, ctx, controller, load, settings)
        else:
            one, jac = _period_function(plant, ctx, controller, load, settings), None
        if one is not None:
            acc = one.mapaccum("chunk", chunk, [0], [0])
        if len(_BUILT) > 16:
            _BUILT.clear()
        _BUILT[key] = (plant, controller, controller_model, acc, jac)
    build_time = time.perf_counter() - t_start
    h = settings.period / settings.substeps
    Rp = ref.packed()
    x0 = initial_state(plant, ref) if x0 is None else np.asarray(x0, float)
    if noise.is_zero:
        nlz, npz = np.zeros((K, 6)), np.zeros((K, 12))
    else:
        nlz, npz = noise.sample(K, x0[sp.p1.start:sp.p2.stop])
    meas0 = np.asarray(ca.Function("m0", [], [measurement_expr(plant, load, ca.DM(x0), ca.DM.zeros(6),
                                                                ca.DM.zeros(12))])()["o0"]).ravel()
    z0 = controller.initial_state(ctx, Rp[:, 0], meas0)
    y = np.concatenate([x0, z0])
    XS, US = [], []
    done = 0
    ok, msg = True, "completed"
    while done < K:
        n = min(chunk, K - done)
        cols = slice(done, done + n)
        pad = chunk - n

        def padded(a: np.ndarray, pad: int = pad) -> np.ndarray:
            return a if pad == 0 else np.hstack([a, np.repeat(a[:, -1:], pad, axis=1)])

        args = [y, padded(Rp[:, cols]), padded(nlz[cols].T), padded(npz[cols].T)]
        if gains is not None:
            args.append(gains)
        if frozen:
            opening = y[sp.s] if sp.spool else np.zeros(6)
            A = np.asarray(jac(y[:sp.n_core], np.concatenate([opening, Rp[REF_INDEX["g"][0]:REF_INDEX["g"][1], done]])))
            Winv = np.linalg.inv(np.eye(sp.n_core) - 0.5 * h * A)
            args.append(np.tile(Winv, (1, chunk)))
        try:
            Ys, Us = acc(*args)
        except RuntimeError as e:  # CVODES gave up (step budget, convergence), or a signal came in it
            interrupt.check()  # an interrupt is not a failed integration (dynamics.interrupt)
            ok, msg = False, f"the integration failed in the periods from t = {ref.t[done]:.4f} s: {e}"
            break
        Ys = np.asarray(Ys)[:, :n]
        Us = np.asarray(Us)[:, :n]
        if not np.all(np.isfinite(Ys)):
            bad = int(np.argmax(~np.all(np.isfinite(Ys), axis=0)))
            ok, msg = False, f"the integration diverged at t = {ref.t[done + bad]:.4f} s"
            good = Ys[:, :bad]
            XS.append(good)
            US.append(Us[:, :bad])
            break
        XS.append(Ys)
        US.append(Us)
        y = Ys[:, -1]
        done += n
        if progress is not None:
            progress(done, K)
    wall = time.perf_counter() - t_start
    Y = np.hstack(XS).T if XS else np.zeros((0, sp.n + len(z0)))
    Uall = np.hstack(US).T if US else np.zeros((0, 24))
    X = Y[:, :sp.n]
    return _result(plant, X, Uall, ref, wall, ok, msg, controller.name, build_time, settings)


_BUILT: dict = {}  # compiled closed loops, reused when the same plant/controller/settings run again


def _result(plant, X, U, ref, wall, ok, msg, name, build_time=0.0, settings=None) -> SimResult:
    sp = StatePacking(plant)
    k = len(X)
    p = X[:, sp.p]
    m = plant.model
    if k:  # the plant's own expressions (quat_to_matrix, leg_kinematics) over the samples
        R9, L, ld = _model_batch(m, "samples")(X[:, sp.q], p, X[:, sp.xd])
        R = R9.reshape(-1, 3, 3).transpose(0, 2, 1)
    else:
        R, L, ld = np.zeros((0, 3, 3)), np.zeros((0, 6)), np.zeros((0, 6))
    wf = np.zeros(k)
    if plant.wall is not None and k:
        wl = plant.wall
        n = np.asarray(wl.normal, float) / np.linalg.norm(wl.normal)
        rc = np.einsum("kij,j->ki", R, m.body.com)
        d = (p + rc) @ n - wl.offset_m
        wf = np.where(d > 0, wl.stiffness_n_m * d, 0.0)
    t = ref.t[:k] + (ref.t[1] - ref.t[0] if ref.n > 1 else 0.0)
    return SimResult(success=ok, message=msg, t=t, x=X, u=U[:, :6], u_raw=U[:, 6:12], legs=L, leg_rates=ld,
                     p1=X[:, sp.p1], p2=X[:, sp.p2], R=R, p=p, wall_force=wf, ref=ref, wall_time_s=wall,
                     controller=name, build_time_s=build_time, p_step_min=U[:, 12:24], settings=settings)
