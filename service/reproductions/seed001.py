"""Reproductions of seed 001 (Davliakos & Papadopoulos): its Stewart platform (Table 2,
dynamics/robots/davliakos_stewart.toml) and the published outcomes of its simulated cases (Figs
10-13) in the closed-loop simulation (dynamics.simulate, 2 ms control period, 4 substeps).

The seed's outcomes are sentences about its figures ("settles", "a significant steady-state
error remains", "remains unaffected"); each is read as a measurable ratio whose bound is stated
with the case (ASSUMPTION where the seed gives no number).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from service.reproductions.case import Case, Detail, Outcome, Tolerance
from service.reproductions.plots import figure, png

T = 0.002  # s: the control period


@lru_cache(maxsize=1)
def _rob():
    from dynamics.stewart_robot import load_stewart_robot
    return load_stewart_robot("davliakos")


def _settings():
    from dynamics.simulate import SimSettings
    return SimSettings(period=T, substeps=4, chunk=500)


def _reference(model, z_of_t, dur: float):
    """Leg references (positions, rates, accelerations by central differences) of a pure z motion."""
    from dynamics.simulate import reference_from_legs
    rob = _rob()
    t = np.arange(0.0, dur, T)
    L = np.array([rob.legs_at([0.0, 0.0, zz]) for zz in z_of_t(t)])
    ld = np.gradient(L, T, axis=0)
    return reference_from_legs(model, t, L, ld, np.gradient(ld, T, axis=0), rob.gravity)


def ramp(t: np.ndarray) -> np.ndarray:
    """The "ramp response" of Figs 11-13: z 0.20 -> 0.30 m between 0.5 s and 2.5 s [m]."""
    return np.interp(t, [0.0, 0.5, 2.5, 4.0], [0.20, 0.20, 0.30, 0.30])


def _time_plot(curves, ylabel: str, title: str) -> bytes:
    """PNG of curves (t [s], y, label, line style) against time."""
    fig, ax = figure(figsize=(8, 4))
    for t, y, label, style in curves:
        ax.plot(t, y, style, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    return png(fig)


def _table2(plot: bool) -> Outcome:
    rob = _rob()
    m = rob.model()
    ra = np.linalg.norm(m.a[:, :2], axis=1)
    rb = np.linalg.norm(m.b[:, :2], axis=1)
    inertia = np.diag(m.body.inertia)
    details = (Detail("platform inertia diag [kg m^2]", "25, 25, 50", ", ".join(f"{v:g}" for v in inertia),
                      bool(np.allclose(np.diag(m.body.inertia), [25.0, 25.0, 50.0]))),
               Detail("base / platform joint radii [m]", "1.0 / 0.5", f"{ra.min():.6g}..{ra.max():.6g} / "
                      f"{rb.min():.6g}..{rb.max():.6g}", bool(np.allclose(ra, 1.0) and np.allclose(rb, 0.5))),
               Detail("base joint pair spacing [m]", "0.3", f"{np.linalg.norm(m.a[0, :2] - m.a[1, :2]):.6g}",
                      bool(abs(np.linalg.norm(m.a[0, :2] - m.a[1, :2]) - 0.3) <= 1e-12)),
               Detail("supply / tank pressure [bar]", "110 / 1", f"{rob.supply.pressure_pa / 1e5:g} / "
                      f"{rob.supply.tank_pressure_pa / 1e5:g}",
                      bool(rob.supply.pressure_pa == 110e5 and rob.supply.tank_pressure_pa == 1e5)),
               Detail("leg length spread at z = 0.25 m (the seed's 'same trajectories') [m]", "0",
                      f"{np.ptp(rob.legs_at([0, 0, 0.25])):.1e}", bool(np.ptp(rob.legs_at([0, 0, 0.25])) < 1e-12)))
    return Outcome(float(m.body.mass), 300.0, details)


def _bounces(force: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(time, peak force) of each contact interval (force > 0)."""
    on = force > 0
    edges = np.flatnonzero(np.diff(on.astype(int)))
    starts = list(edges[~on[edges]] + 1) if len(edges) else []
    out = []
    for a in starts:
        b = a
        while b < len(on) and on[b]:
            b += 1
        k = a + int(np.argmax(force[a:b]))
        out.append((t[k], force[k]))
    return np.array(out).reshape(-1, 2)


def _fig10(plot: bool) -> Outcome:
    """Raised along z towards z_d = 0.30 m against a wall at z_env = 0.27 m, Eq. 19 as printed
    (a pure spring, K_env,j = 5e4 N/m on each leg), seen along z as K_z = sum_j K_env,j s_z,j^2,
    with the impedance filter of Eq. 18 (M_des = 100 kg, B_des = 20 N s/m, K_des = 1e3 N/m). With
    the printed parameters Eq. 18 is a mass-spring-damper whose oscillation decays as exp(-B_des t
    / (2 M_des)) in and out of contact: the platform bounces off the wall for tens of seconds (the
    seed's "the force, after a short transient, settles" does NOT hold); the bounces' decay rate
    is that closed form."""
    from dynamics.control.model_based import ModelBasedController
    from dynamics.simulate import Wall, simulate
    rob = _rob()
    z_env, z_d, k_env = 0.27, 0.30, 5.0e4
    Md, Bd, Kd = 100.0, 20.0, 1.0e3
    a, b = rob.joints()
    r = np.array([0.0, 0.0, z_env]) + b - a
    k_z = k_env * float(np.sum((r[:, 2] / np.linalg.norm(r, axis=1)) ** 2))
    plant = rob.plant(wall=Wall((0.0, 0.0, 1.0), z_env, k_z))

    def z_of_t(t):
        s = np.clip(t / 1.0, 0, 1)
        return 0.20 + (z_d - 0.20) * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)

    ref = _reference(plant.model, z_of_t, 7.0)
    res = simulate(plant, ModelBasedController(impedance=(Md, Bd, Kd)), ref, settings=_settings())
    if not res.success:
        raise RuntimeError(res.message)
    hits = _bounces(res.wall_force, res.t)
    late = hits[hits[:, 0] > 1.5]
    rate = -np.polyfit(late[:, 0], np.log(late[:, 1]), 1)[0] if len(late) >= 2 else float("nan")
    fmax = float(np.max(res.wall_force))
    details = (
        Detail("contact with the wall", "force > 0", f"peak {fmax:.4g} N", bool(fmax > 0)),
        Detail("stopped short of z_d (the seed's steady-state error) [m]", f"< {z_d - 0.01:g}",
               f"max z {np.max(res.p[:, 2]):.4f}", bool(np.max(res.p[:, 2]) < z_d - 0.01)),
        Detail("mean leg error over the last 2 s [m]", "> 0.01", f"{np.mean(res.leg_error[-1000:, 0]):.4f}",
               bool(np.mean(res.leg_error[-1000:, 0]) > 0.01)),
        Detail("a low contact force [N]", f"< 0.7 K_z (z_d - z_env) = {0.7 * k_z * (z_d - z_env):.4g}", f"{fmax:.4g}",
               bool(fmax < 0.7 * k_z * (z_d - z_env))),
        Detail("bounces after 1.5 s, the last after 5 s (not settled)", ">= 4, > 5 s",
               f"{len(late)}, {late[-1, 0] if len(late) else float('nan'):.2f} s",
               bool(len(late) >= 4 and late[-1, 0] > 5.0)),
    )
    img = None
    if plot:
        fig, (ax1, ax2) = figure(2, 1, figsize=(8, 5.5), sharex=True)
        ax1.plot(res.t, res.p[:, 2] * 1e3, label="platform z")
        ax1.axhline(z_env * 1e3, color="0.3", ls="--", lw=1, label="wall z_env")
        ax1.axhline(z_d * 1e3, color="0.3", ls=":", lw=1, label="desired z_d")
        ax1.set_ylabel("z [mm]")
        ax1.legend(fontsize=8)
        ax2.plot(res.t, res.wall_force)
        ax2.set_ylabel("wall force [N]")
        ax2.set_xlabel("time [s]")
        ax1.set_title("Wall contact with the impedance filter, Eq. 18-19 as printed (cf. seed 001 Fig. 10)", fontsize=9)
        img = png(fig)
    return Outcome(float(rate), Bd / (2 * Md), details, img)


def _fig11(plot: bool) -> Outcome:
    """The ramp with the payload 30 % heavier than the controllers' model: the PD (K_p = 100
    pi^2, K_v = 20 pi) "results in undesirable oscillations while a significant steady-state
    position error remains"; the model-based controller gives "a very good system tracking"."""
    from dynamics.control.model_based import ModelBasedController, pd_controller
    from dynamics.simulate import simulate
    rob = _rob()
    plant_true = rob.plant(body=rob.body().scaled(1.3))
    model = rob.model()
    ref = _reference(model, ramp, 4.0)
    mb = simulate(plant_true, ModelBasedController(), ref, settings=_settings(), controller_model=model)
    pd = simulate(plant_true, pd_controller(), ref, settings=_settings(), controller_model=model)
    if not (mb.success and pd.success):
        raise RuntimeError(mb.message if not mb.success else pd.message)
    e_mb, e_pd = np.abs(mb.leg_error).max(), np.abs(pd.leg_error).max()
    ss_pd, ss_mb = np.abs(pd.leg_error[-250:]).mean(), np.abs(mb.leg_error[-250:]).max()
    details = (
        Detail("PD steady-state error (last 0.5 s) over the model-based one's", "> 3", f"{ss_pd / ss_mb:.3g}",
               bool(ss_pd > 3 * ss_mb)),
        Detail("PD steady-state error remains [m]", "> 1e-4", f"{np.abs(pd.leg_error[-250:]).min():.3g}",
               bool(np.abs(pd.leg_error[-250:]).min() > 1e-4)),
        Detail("PD leg rate still oscillating at rest (range, last 1 s) [m/s]", "> 0.05",
               f"{np.ptp(pd.leg_rates[-500:, 0]):.3g}", bool(np.ptp(pd.leg_rates[-500:, 0]) > 0.05)),
        Detail("model-based leg rate at rest (range, last 1 s) [m/s]", "< 0.005",
               f"{np.ptp(mb.leg_rates[-500:, 0]):.3g}", bool(np.ptp(mb.leg_rates[-500:, 0]) < 0.005)),
    )
    img = _time_plot([(pd.t, pd.leg_error[:, 0] * 1e3, "PD", "-"),
                      (mb.t, mb.leg_error[:, 0] * 1e3, "model-based", "-")], "leg 1 error [mm]",
                     "Ramp with a 30 % heavier payload (cf. seed 001 Fig. 11)") if plot else None
    return Outcome(float(e_mb / e_pd), 0.7, details, img)


def _fig12(plot: bool) -> Outcome:
    """All joint locations of the base and the platform 15 % off (radially) in the controllers'
    model: the model-based transient in leg space (against each controller's own commands) stays
    within 2x of the exact case's and settles; in the platform's pose both controllers end at the
    kinematic error of the wrong inverse kinematics (the seed's robustness claim holds in leg
    space only)."""
    from dynamics.control.model_based import ModelBasedController, pd_controller
    from dynamics.mechanics.stewart_dynamics import StewartModel
    from dynamics.simulate import initial_state, reference_from_legs, simulate
    from dynamics.stewart import forward_kinematics, inverse_kinematics
    rob = _rob()
    plant = rob.plant()
    m = plant.model
    a, b = m.a.copy(), m.b.copy()
    a[:, :2] *= 1.15
    b[:, :2] *= 1.15
    wrong = StewartModel(a=a, b=b, body=m.body, tool=m.tool)
    ref = _reference(m, ramp, 4.0)
    L0 = inverse_kinematics(a, b, ref.R[:1], ref.p[:1])[0]
    x0 = initial_state(plant, reference_from_legs(m, ref.t[:1], L0, 0 * L0, 0 * L0, rob.gravity))
    out = {}
    for name, ctrl in (("mb", ModelBasedController()), ("pd", pd_controller())):
        for case, cm, xx in (("exact", m, None), ("wrong", wrong, x0)):
            res = simulate(plant, ctrl, ref, settings=_settings(), controller_model=cm, x0=xx)
            if not res.success:
                raise RuntimeError(res.message)
            L_cmd = inverse_kinematics(cm.a, cm.b, ref.R, ref.p)[0]
            out[name, case] = (L_cmd[1:] - res.legs[:-1], ref.p[1:, 2] - res.p[:-1, 2])
    e_exact, e_wrong = out["mb", "exact"][0], out["mb", "wrong"][0]
    fk = forward_kinematics(m.a, m.b, inverse_kinematics(a, b, ref.R[-1], ref.p[-1])[0])
    z_kin = ref.p[-1, 2] - fk.p[2]
    pd_w, pd_e = out["pd", "wrong"][1], out["pd", "exact"][1]
    details = (
        Detail("model-based leg error at the end (last 0.2 s) [m]", "< 1e-4", f"{np.abs(e_wrong[-100:]).max():.3g}",
               bool(np.abs(e_wrong[-100:]).max() < 1e-4)),
        Detail("kinematic error of the wrong IK along z [m]", "> 0.05", f"{z_kin:.4f}", bool(abs(z_kin) > 0.05)),
        Detail("model-based z error at the end = the kinematic error [m]", f"{z_kin:.4f} +- 1e-3",
               f"{out['mb', 'wrong'][1][-1]:.4f}", bool(abs(out["mb", "wrong"][1][-1] - z_kin) <= 1e-3)),
        Detail("PD pose error, wrong over exact locations", "> 10", f"{np.abs(pd_w).max() / np.abs(pd_e).max():.3g}",
               bool(np.abs(pd_w).max() > 10 * np.abs(pd_e).max())),
        Detail("PD z error at the end over the kinematic error", "> 0.9", f"{abs(pd_w[-1]) / abs(z_kin):.3g}",
               bool(abs(pd_w[-1]) > 0.9 * abs(z_kin))),
    )
    img = _time_plot([(ref.t[1:], e_leg[:, 0] * 1e3, f"{'model-based' if name == 'mb' else 'PD'}, {case} locations",
                       "-") for (name, case), (e_leg, _) in out.items()], "leg 1 error against its command [mm]",
                     "Joint locations 15 % off in the controllers' model (cf. seed 001 Fig. 12)") if plot else None
    return Outcome(float(np.abs(e_wrong).max() / np.abs(e_exact).max()), 2.0, details, img)


def _fig13(plot: bool) -> Outcome:
    """Noise of amplitude 15 % of the initial chamber pressures on the pressure measurements the
    feedforward uses (``load_force="measured"``): "the position response remains unaffected"."""
    from dynamics.control.model_based import ModelBasedController
    from dynamics.disturbances import MeasurementNoise
    from dynamics.simulate import initial_state, simulate
    rob = _rob()
    plant = rob.plant()
    ref = _reference(plant.model, ramp, 4.0)
    c = ModelBasedController(load_force="measured")
    clean = simulate(plant, c, ref, settings=_settings())
    noise = MeasurementNoise(pressure_fraction=0.15, seed=5, kind="uniform")
    noisy = simulate(plant, c, ref, settings=_settings(), noise=noise)
    if not (clean.success and noisy.success):
        raise RuntimeError(clean.message if not clean.success else noisy.message)
    p0 = initial_state(plant, ref)[13:25]  # [p1; p2] at the start, the noise's reference
    _, n_p = noise.sample(ref.n, p0)
    amp = np.abs(n_p).max(axis=0) / p0
    diff = np.abs(noisy.legs - clean.legs).max()
    e_clean = np.abs(clean.leg_error).max()
    details = (
        Detail("noise amplitude over the initial chamber pressures", "0.15 +- 2 %", f"{amp.min():.4f}..{amp.max():.4f}",
               bool(np.allclose(amp, 0.15, rtol=0.02))),
        Detail("at least 1 bar of noise on every chamber [bar]", ">= 1", f"{(0.15 * p0).min() / 1e5:.3g}",
               bool(np.all(0.15 * p0 > 1e5))),
        Detail("noisy tracking error over the clean one", "< 1.2", f"{np.abs(noisy.leg_error).max() / e_clean:.3g}",
               bool(np.abs(noisy.leg_error).max() < 1.2 * e_clean)),
    )
    img = _time_plot([(clean.t, clean.legs[:, 0] * 1e3, "noise-free", "-"),
                      (noisy.t, noisy.legs[:, 0] * 1e3, "15 % pressure noise", "--")], "leg 1 length [mm]",
                     "Ramp with pressure-sensor noise (cf. seed 001 Fig. 13)") if plot else None
    return Outcome(float(diff / e_clean), 0.3, details, img)


CASES = (
    Case("seed001-table2-platform", "seed 001 Table 2", "platform mass", "kg", "printed in the seed",
         "Table 2: 300 kg, inertia 25/25/50 kg m^2, joint radii 1.0 m / 0.5 m, 110 bar supply",
         Tolerance("abs", 0.0, "kg"), _table2),
    Case("seed001-fig10-wall", "seed 001 Fig. 10 (Eq. 18-19)", "decay rate of the wall bounces", "1/s",
         "closed form", "B_des / (2 M_des) of the impedance filter Eq. 18 with the printed parameters",
         Tolerance("rel", 0.5, "1/s"), _fig10, figure="Fig. 10", slow=True),
    Case("seed001-fig11-payload", "seed 001 Fig. 11", "largest leg error, model-based over PD", "-",
         "printed in the seed", "the seed's text: the model-based controller tracks 'very good', the PD oscillates "
         "(read as at most 0.7: ASSUMPTION)", Tolerance("at_most", 0.0), _fig11, figure="Fig. 11", slow=True),
    Case("seed001-fig12-joint-error", "seed 001 Fig. 12",
         "model-based largest leg error, locations 15 % off over exact", "-",
         "printed in the seed", "the seed's text: 'a well-behaved transient ... similar to ... all parameters known' "
         "(read as within 2x: ASSUMPTION)", Tolerance("at_most", 0.0), _fig12, figure="Fig. 12", slow=True),
    Case("seed001-fig13-noise", "seed 001 Fig. 13",
         "largest leg difference noisy vs noise-free over the noise-free tracking error", "-",
         "printed in the seed", "the seed's text: the position 'remains unaffected' (read as below 0.3: ASSUMPTION)",
         Tolerance("at_most", 0.0), _fig13, figure="Fig. 13", slow=True),
)
