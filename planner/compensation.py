"""Quasi-static deflection compensation (issue 16 item 4): command each tool pose offset by the
deflection the stiffness model predicts under the process load, so that the deflected tool lies
on the path.

The deflection of the tool under a slowly varying wrench w (6,) [N, N m], force at the TCP and
moment, global axes, is d = C(q, pose) w (thesis Eq. 36-38: the system-wide stiffness relates the
tool wrench to the small tool displacement, d = K^-1 w). The compensated command solves the
fixed point
    pose_cmd = pose_path - C(q, pose_cmd) w
with the serial joints q kept (the redundancy planned on the path stays: the stiffness-optimal
choice of the planner is not redone for offsets of some micrometres), position
p_cmd = p_path - d[:3], rotation R_cmd = exp(-[d[3:]]) R_path (d[3:] a small rotation vector in
global axes: the deflected tool R = exp([d[3:]]) R_cmd is R_path). It is iterated by
substitution until the residual of the deflected command, evaluated afresh at the result,
    r = (p_cmd + d[:3] - p_path, rotvec(exp([d[3:]]) R_cmd R_path^T)),  d = C(q, pose_cmd) w
is below the tolerances; C varies by a relative 1e-5 over a micrometre offset, so two or three
substitutions converge (contraction factor |dC/dpose w|, a few 1e-5).

Which compliance: the STRUCTURAL one, the feet (bearing house + universal joint, thesis Eq.
44-46) and the serial joints (thesis Eq. 51-55), C = R (J_x^T diag(1/c_ft) J_x)^-1 R^T +
J_s D^-1 J_s^T (planner.validate.structural_compliance_function). The legs' hydraulic
compliance 1/k_hy is left out: the legs are position-controlled, their length is measured and
the hydraulic loop (with the tool-force feedforward, thesis ch. 4 Eq. 74-80) holds it against the
load, so offsetting it in the command as well would compensate it twice. The feet and the
serial joints deflect beyond every measurement and no loop sees them. Measured on the thesis line
under the mean milling force: structural deflection 19.5 um, the legs' hydraulic part 39 um more
(full model K^-1 w), of which the closed loop (phase-lag+ff) leaves about 3 um.

Which load: ``milling``, the mean over a tooth period of publication I's cutting force (Eq. 4,
dynamics.disturbances.milling_force_mean; the tooth-frequency ripple around it is not
quasi-static and is left to the closed loop), given in the cutter (tool) frame and turned into
global axes by the path's tool rotation; or a constant ``wrench`` given in GLOBAL axes (force
[N] at the TCP, moment [N m]).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from dynamics.disturbances import MillingForce, milling_force_mean
from dynamics.errors import InputError
from dynamics.spatial import rot_cols

COMPLIANCE = "structural: feet (thesis Eq. 44-46) + serial joints (Eq. 51-55), legs' hydraulic part excluded"
FRAME = "global axes; force at the TCP [N], moment [N m]"


@dataclass(frozen=True)
class CompensationSpec:
    """What to compensate. kind: "milling" (the mean cutting force of ``milling``, cutter frame)
    or "wrench" (``wrench`` (6,) [N, N m] in global axes, moment about the TCP).
    compliance_scale: factor on the model's compliance (1: the stiffness model as it is; other
    values for sensitivity studies); force_scale: factor on the load. tolerance_m / tolerance_rad:
    the fixed point's residual bound; max_iter: substitutions at most."""

    kind: str = "milling"
    milling: MillingForce = field(default_factory=MillingForce)
    wrench: tuple[float, float, float, float, float, float] = (0.0,) * 6
    compliance_scale: float = 1.0
    force_scale: float = 1.0
    tolerance_m: float = 1e-10
    tolerance_rad: float = 1e-10
    max_iter: int = 10

    def __post_init__(self) -> None:
        if self.kind not in ("milling", "wrench"):
            raise ValueError(f"CompensationSpec.kind must be 'milling' or 'wrench', got {self.kind!r}")
        if len(self.wrench) != 6 or not all(math.isfinite(v) for v in self.wrench):
            raise ValueError("CompensationSpec.wrench must be 6 finite numbers")

    @classmethod
    def parse(cls, text: str, flag: str = "--compensate") -> CompensationSpec:
        """``milling`` or ``wrench:FX,FY,FZ,MX,MY,MZ`` (N and N m, global axes); InputError names the flag."""
        t = text.strip()
        if t == "milling":
            return cls(kind="milling")
        if t.startswith("wrench:"):
            parts = t[len("wrench:"):].split(",")
            try:
                vals = tuple(float(p) for p in parts)
            except ValueError:
                vals = ()
            if len(vals) == 6 and all(math.isfinite(v) for v in vals):
                return cls(kind="wrench", wrench=vals)
        raise InputError(f"{flag}: {text!r} is not a compensation; allowed: 'milling' or "
                         "'wrench:FX,FY,FZ,MX,MY,MZ' (six numbers, N and N m, global axes)", field=flag)

    def label(self) -> str:
        return "milling" if self.kind == "milling" else "wrench:" + ",".join(f"{v:g}" for v in self.wrench)

    def wrenches(self, rotations: np.ndarray) -> np.ndarray:
        """(N, 6) wrench in global axes at each tool rotation (N, 3, 3) of the path."""
        R = np.asarray(rotations, float).reshape(-1, 3, 3)
        if self.kind == "milling":
            f = R @ milling_force_mean(self.milling)
            w = np.hstack([f, np.zeros_like(f)])
        else:
            w = np.tile(np.asarray(self.wrench, float), (len(R), 1))
        return self.force_scale * w

    def to_dict(self) -> dict:
        d = {"kind": self.kind, "compliance": COMPLIANCE, "compliance_scale": self.compliance_scale,
             "force_scale": self.force_scale, "tolerance_m": self.tolerance_m, "tolerance_rad": self.tolerance_rad}
        if self.kind == "milling":
            m = self.milling
            d["milling"] = {"radius_m": m.radius_m, "teeth": m.teeth, "feed_m_s": m.feed_m_s, "depth_m": m.depth_m,
                            "spindle_rpm": m.spindle_rpm, "k_c_pa": m.k_c_pa, "radial_ratio": m.radial_ratio,
                            "radial_depth_m": m.radial_depth_m,
                            "mean_force_tool_frame_n": milling_force_mean(m).tolist(),
                            "model": "publication I Eq. 4, mean over a tooth period, cutter frame"}
        else:
            d["wrench"] = list(self.wrench)
            d["frame"] = FRAME
        return d


@dataclass(frozen=True, eq=False)
class CompensationResult:
    """The compensated tool poses (scipy.optimize style). positions (N, 3) [m], rotations (N, 3, 3):
    the commanded poses; offsets (N, 6): path minus command, [m] and rotation vector [rad] in global
    axes (= the predicted deflection C w at the command); wrenches (N, 6) the load used; residual_m /
    residual_rad: the largest fixed-point residual at the result; nit: substitutions made."""

    success: bool
    message: str
    spec: CompensationSpec
    positions: np.ndarray
    rotations: np.ndarray
    offsets: np.ndarray
    wrenches: np.ndarray
    residual_m: float
    residual_rad: float
    nit: int
    legs: np.ndarray | None = None  # (N, 6) the commanded legs (set by the plan stage)
    time_s: float = 0.0

    @property
    def offset_max_um(self) -> float:
        return float(np.max(np.linalg.norm(self.offsets[:, :3], axis=1))) * 1e6 if len(self.offsets) else 0.0

    @property
    def offset_mean_um(self) -> float:
        return float(np.mean(np.linalg.norm(self.offsets[:, :3], axis=1))) * 1e6 if len(self.offsets) else 0.0

    @property
    def offset_max_urad(self) -> float:
        return float(np.max(np.linalg.norm(self.offsets[:, 3:], axis=1))) * 1e6 if len(self.offsets) else 0.0

    @property
    def offset_mean_urad(self) -> float:
        return float(np.mean(np.linalg.norm(self.offsets[:, 3:], axis=1))) * 1e6 if len(self.offsets) else 0.0

    def to_dict(self) -> dict:
        return {"success": self.success, "message": self.message, "model": self.spec.to_dict(),
                "iterations": self.nit, "residual_m": self.residual_m, "residual_rad": self.residual_rad,
                "offset_max_um": self.offset_max_um, "offset_mean_um": self.offset_mean_um,
                "offset_max_urad": self.offset_max_urad, "offset_mean_urad": self.offset_mean_urad,
                "wrench_global_first": self.wrenches[0].tolist() if len(self.wrenches) else None,
                "time_s": self.time_s}


ComplianceFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def deflection(compliance: ComplianceFn, q: np.ndarray, P: np.ndarray, R: np.ndarray, W: np.ndarray,
               scale: float = 1.0) -> np.ndarray:
    """(N, 6) quasi-static deflection d = scale C(q, p, R) w (thesis Eq. 36-38 with the structural C)
    at serial joints q (N, n) and tool poses P (N, 3), R (N, 3, 3) under wrenches W (N, 6)."""
    C = np.asarray(compliance(q, P, rot_cols(R)), float).reshape(-1, 6, 6)
    return scale * np.einsum("kij,kj->ki", C, W)


def fixed_point_residual(P_cmd: np.ndarray, R_cmd: np.ndarray, d: np.ndarray, P_path: np.ndarray,
                         R_path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((N,) position [m], (N,) rotation [rad]) residual of the deflected command against the path:
    |p_cmd + d[:3] - p_path| and |rotvec(exp([d[3:]]) R_cmd R_path^T)|."""
    rp = np.linalg.norm(P_cmd + d[:, :3] - P_path, axis=1)
    Rdef = Rotation.from_rotvec(d[:, 3:]).as_matrix() @ R_cmd
    rr = np.linalg.norm(Rotation.from_matrix(Rdef @ np.swapaxes(R_path, 1, 2)).as_rotvec(), axis=1)
    return rp, rr


def compensate_poses(compliance: ComplianceFn, q: np.ndarray, P_path: np.ndarray, R_path: np.ndarray,
                     spec: CompensationSpec) -> CompensationResult:
    """Solve pose_cmd = pose_path - C(q, pose_cmd) w by substitution (module doc), the serial joints
    q (N, n) kept; P_path (N, 3) [m], R_path (N, 3, 3) the path's tool poses."""
    q = np.atleast_2d(np.asarray(q, float))
    P_path = np.asarray(P_path, float).reshape(-1, 3)
    R_path = np.asarray(R_path, float).reshape(-1, 3, 3)
    W = spec.wrenches(R_path)
    P, R = P_path.copy(), R_path.copy()
    d = deflection(compliance, q, P, R, W, spec.compliance_scale)
    rp, rr = fixed_point_residual(P, R, d, P_path, R_path)
    nit = 0
    while (rp.max(initial=0.0) > spec.tolerance_m or rr.max(initial=0.0) > spec.tolerance_rad) and nit < spec.max_iter:
        P = P_path - d[:, :3]
        R = Rotation.from_rotvec(-d[:, 3:]).as_matrix() @ R_path
        d = deflection(compliance, q, P, R, W, spec.compliance_scale)
        rp, rr = fixed_point_residual(P, R, d, P_path, R_path)
        nit += 1
    res_m, res_rad = float(rp.max(initial=0.0)), float(rr.max(initial=0.0))
    ok = bool(res_m <= spec.tolerance_m and res_rad <= spec.tolerance_rad)
    offsets = np.hstack([P_path - P, Rotation.from_matrix(R_path @ np.swapaxes(R, 1, 2)).as_rotvec()])
    msg = (f"converged in {nit} substitution(s): residual {res_m:.3g} m, {res_rad:.3g} rad" if ok else
           f"the fixed point did not converge in {nit} substitutions: residual {res_m:.3g} m, {res_rad:.3g} rad "
           f"(tolerances {spec.tolerance_m:g} m, {spec.tolerance_rad:g} rad)")
    return CompensationResult(ok, msg, spec, P, R, offsets, W, res_m, res_rad, nit)


def sample_offsets(result: CompensationResult, sigma_waypoints: np.ndarray, s_samples: np.ndarray) -> np.ndarray:
    """(K, 6) the compensation offset at each trajectory sample: the waypoints' offsets interpolated
    in the path parameter s (NaN off the path: zero there, the cutter is out of the work). The
    intended tool pose of a sample is its commanded pose (FK) plus this offset."""
    s = np.asarray(s_samples, float)
    out = np.zeros((len(s), 6))
    on = np.isfinite(s)
    for a in range(6):
        out[on, a] = np.interp(s[on], sigma_waypoints, result.offsets[:, a])
    return out

