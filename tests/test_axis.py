"""One hydraulic servo axis against textbook closed forms (issue 8, items 2 and 11).

- open-loop valve step: oscillation at w_h^2 = (beta / m)(A1^2 / V1 + A2^2 / V2) (within 2 %);
- steady speed = orifice flow / area (within 0.5 %);
- the volume balance of each chamber closes over a run;
- P control: mean step response first order with tau = 1 / (K_p K_q) (within 5 %);
- the linear stability limit K_p K_q = B / m of a critically centred valve (within 10 %);
- the hold linearisation (friction slope, K_c, leakage) against the model's own Jacobian, and the
  printed small-signal limit against a Kp sweep of the nonlinear simulation (issue 16 item 5);
- failed runs (cavitation, unstable loop) exit 3 and still write their outputs; the output
  guards of plan/simulate (issue 15 item 5);
- the CLI: exact CSV columns, JSON keys, errors without traceback, nothing written on a mistake.
"""
import copy
import json
import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq, curve_fit
from typer.testing import CliRunner

from dynamics.axis import AxisSpecError, axis_design, axis_rhs, load_axis, parse_axis, simulate_axis
from dynamics.hydraulics import chamber_compliances

A1, A2 = 1.963495e-3, 9.456194e-4  # 50/36 mm
KV = 1.15e-4 / math.sqrt(3.5e6)  # Moog 30-417, per edge
PS = 14e6
M = 300.0
BASE = {
    "supply": {"pressure_pa": PS, "tank_pressure_pa": 0.0},  # p_t = 0: the closed forms below
    "valve": {"rated_flow_m3_s": 1.15e-4, "rated_pressure_drop_pa": 3.5e6},
    "cylinder": {"piston_area_m2": A1, "rod_side_area_m2": A2, "stroke_m": 0.3,
                 "dead_volume_piston_m3": 2e-5, "dead_volume_rod_m3": 2e-5, "bulk_modulus_pa": 2.2e9,
                 "viscous_friction_n_s_m": 0.0, "coulomb_friction_n": 0.0, "static_friction_n": 0.0},
    "load": {"mass_kg": M, "force_n": 2000.0},
    "initial": {"position_m": 0.1},
    "control": {"mode": "open-loop", "opening": 0.05},
}


def spec_with(**sections):
    d = copy.deepcopy(BASE)
    for sec, upd in sections.items():
        if upd is None:
            d.pop(sec, None)
        else:
            d.setdefault(sec, {}).update(upd)
    return d


def kq_small_signal(force):
    """Velocity gain [m/s per unit opening] of a critically centred valve, no friction:
    v = K_v u sqrt((p_s A1 - p_t A2 - F) / (A1^3 + A2^3)) (flow continuity + force balance)."""
    return KV * math.sqrt((PS * A1 - force) / (A1**3 + A2**3))


def test_open_loop_step_oscillates_at_the_hydraulic_natural_frequency():
    res = simulate_axis(parse_axis(spec_with()), 0.3)
    x = float(np.mean(res.position[res.t > 0.05]))
    V1, V2 = A1 * x + 2e-5, A2 * (0.3 - x) + 2e-5
    wh = math.sqrt(2.2e9 / M * (A1**2 / V1 + A2**2 / V2))
    f = res.metrics.oscillation_hz
    assert f is not None
    print(f"oscillation {f:.3f} Hz, textbook w_h/2pi {wh / 2 / math.pi:.3f} Hz, zeta {res.metrics.damping_ratio:.4f}")
    assert f == pytest.approx(wh / (2 * math.pi), rel=0.02)
    assert 0 < res.metrics.damping_ratio < 0.05  # critically centred, no friction: lightly damped


@pytest.mark.parametrize("opening, force, b, fc", [(0.5, 2000.0, 3000.0, 71.0), (-0.4, -1500.0, 3000.0, 71.0)])
def test_steady_speed_is_the_orifice_flow_over_the_area(opening, force, b, fc):
    d = spec_with(cylinder={"viscous_friction_n_s_m": b, "coulomb_friction_n": fc, "static_friction_n": fc},
                  load={"force_n": force}, initial={"position_m": 0.15})
    u = abs(opening)
    d["control"]["opening"] = opening
    res = simulate_axis(parse_axis(d), 1.2)
    if opening > 0:  # extension: A1 v = K_v u sqrt(p_s - p1), A2 v = K_v u sqrt(p2)
        def balance(v):
            p1 = PS - (A1 * v / (KV * u)) ** 2
            p2 = (A2 * v / (KV * u)) ** 2
            return p1 * A1 - p2 * A2 - force - b * v - fc
        v_exp = brentq(balance, 0.0, 1.0)
    else:  # retraction: A1 |v| = K_v u sqrt(p1), A2 |v| = K_v u sqrt(p_s - p2)
        def balance(w):
            p1 = (A1 * w / (KV * u)) ** 2
            p2 = PS - (A2 * w / (KV * u)) ** 2
            return p1 * A1 - p2 * A2 - force + b * w + fc
        v_exp = -brentq(balance, 0.0, 1.0)
    print(f"steady velocity {res.metrics.steady_velocity_m_s:.6f} m/s, orifice law {v_exp:.6f} m/s")
    assert res.metrics.steady_velocity_m_s == pytest.approx(v_exp, rel=0.005)


def test_volume_balance_closes():
    """Flow into chamber i = A_i x' + C_i p_i' + leakage: integrated over a run (trapezoid sums of
    the sampled signals) the flow into each port equals the swept plus compressed plus leaked
    volume."""
    G = 2e-12
    d = spec_with(cylinder={"leakage_m3_s_pa": G, "viscous_friction_n_s_m": 760.0, "coulomb_friction_n": 71.0,
                            "static_friction_n": 245.0}, control={"opening": 0.3, "step_time_s": 0.01})
    spec = parse_axis(d)
    res = simulate_axis(spec, 0.4)
    cyl = spec.cylinder_object()
    C1, C2 = chamber_compliances(cyl, res.position)
    tz = np.trapezoid
    leak = tz(G * (res.p_piston - res.p_rod), res.t)
    vin1 = tz(res.q_piston, res.t)
    rhs1 = A1 * (res.position[-1] - res.position[0]) + tz(C1 * np.gradient(res.p_piston, res.t), res.t) + leak
    vin2 = tz(res.q_rod, res.t)
    rhs2 = -A2 * (res.position[-1] - res.position[0]) + tz(C2 * np.gradient(res.p_rod, res.t), res.t) - leak
    print(f"chamber 1: in {vin1:.6e} m^3, swept+compressed+leak {rhs1:.6e}; chamber 2: {vin2:.6e}, {rhs2:.6e}")
    assert abs(leak) > 1e-3 * abs(vin1)  # the leakage is not negligible in this balance
    assert vin1 == pytest.approx(rhs1, rel=2e-3)
    assert vin2 == pytest.approx(rhs2, rel=2e-3)


def test_p_control_step_is_first_order_with_tau_one_over_kp_kq():
    kp, force, step = 50.0, 2000.0, 0.002
    d = spec_with(cylinder={"viscous_friction_n_s_m": 20000.0},
                  control={"mode": "position-p", "opening": None, "kp_per_m": kp, "step_to_m": 0.1 + step,
                           "step_time_s": 0.01})
    d["control"].pop("opening")
    res = simulate_axis(parse_axis(d), 1.0)
    kq = kq_small_signal(force)
    tau = 1 / (kp * kq)
    sel = res.t >= 0.01
    t, x = res.t[sel] - 0.01, res.position[sel]

    def first_order(t, tau_fit, delay):
        return 0.1 + step * (1 - np.exp(-np.clip(t - delay, 0, None) / tau_fit))

    (tau_fit, delay), _ = curve_fit(first_order, t, x, p0=(tau, 0.0))
    print(f"tau fitted {tau_fit:.5f} s (delay {delay * 1e3:.2f} ms), 1/(Kp Kq) = {tau:.5f} s")
    assert tau_fit == pytest.approx(tau, rel=0.05)
    assert axis_design(parse_axis(d)).velocity_gain_m_s == pytest.approx(kq, rel=1e-5)
    assert res.metrics.overshoot < 0.01


def _linearised_limit(b, spool_hz=2000.0, u0=0.002, force=2000.0):
    """K_p at which the linearised closed loop (P control about a slow steady extension at
    opening u0) gets an eigenvalue on the imaginary axis (bisection on the eigenvalues)."""
    d = spec_with(cylinder={"viscous_friction_n_s_m": b}, valve={"spool_frequency_hz": spool_hz},
                  initial={"position_m": 0.15})
    f = axis_rhs(parse_axis(d))
    v0 = brentq(lambda v: (PS - (A1 * v / (KV * u0)) ** 2) * A1 - (A2 * v / (KV * u0)) ** 2 * A2 - force - b * v, 0, 1)
    p1, p2 = PS - (A1 * v0 / (KV * u0)) ** 2, (A2 * v0 / (KV * u0)) ** 2
    xop = np.array([0.15, v0, p1, p2, u0, 0.0])
    xs, us = ca.SX.sym("x", 6), ca.SX.sym("u")
    fx = f(xs, us, ca.SX(0, 1))
    jac = ca.Function("lin", [xs, us], [ca.jacobian(fx, xs), ca.jacobian(fx, us), fx])
    A, B, f0 = (np.array(m) for m in jac(xop, u0))
    # a steady motion (pressure rates of a few Pa/s: the regularised orifice's 1e-6 flow error)
    assert abs(f0[1, 0]) < 1e-6 and np.all(np.abs(f0[2:4, 0]) < 100.0) and f0[0, 0] == pytest.approx(v0)
    growth = lambda kp: np.linalg.eigvals(A - kp * B @ np.eye(6)[:1]).real.max()
    hi = 1.0
    while growth(hi) < 0:
        hi *= 2
    kp_lim = brentq(growth, hi / 2 if growth(hi / 2) < 0 else 1e-6, hi, xtol=1e-6)
    # small-signal velocity gain dv/du of the steady motion at u0 (same balance, finite difference)
    vof = lambda u: brentq(lambda v: (PS - (A1 * v / (KV * u)) ** 2) * A1 - (A2 * v / (KV * u)) ** 2 * A2
                           - force - b * v, 0, 1)
    kq = (vof(u0 * 1.001) - vof(u0 * 0.999)) / (0.002 * u0)
    return kp_lim, kq


@pytest.mark.parametrize("b", [5000.0, 20000.0])
def test_linear_stability_limit_is_b_over_m(b):
    """Routh on m s^3 + B s^2 + k s + K_p K_q k = 0 (valve flow-pressure coefficient ~ 0 at a
    critically centred null): stable iff K_p K_q < B / m. The eigenvalues of the model's own
    Jacobian (spool at 2 kHz, i.e. nearly ideal) must give the same limit: Merritt's closed form
    (BASE has no Coulomb friction, so the slope at rest is b), and the full small-signal limit
    with a 2 kHz spool and continuous control."""
    kp_lim, kq = _linearised_limit(b)
    print(f"B = {b:g}: K_p K_q at the limit {kp_lim * kq:.3f} 1/s, B/m = {b / M:.3f} 1/s")
    assert kp_lim * kq == pytest.approx(b / M, rel=0.10)
    d = spec_with(cylinder={"viscous_friction_n_s_m": b})
    assert axis_design(parse_axis(d)).kp_stability_limit_merritt_per_m == pytest.approx(kp_lim, rel=0.10)
    # with the 2 kHz spool and continuous control the full small-signal limit tends to it too
    d = spec_with(cylinder={"viscous_friction_n_s_m": b}, valve={"spool_frequency_hz": 2000.0})
    assert axis_design(parse_axis(d)).kp_stability_limit_per_m == pytest.approx(kp_lim, rel=0.10)


def test_stability_limit_in_the_nonlinear_simulation():
    """Below the limit a P-controlled ramp-free step settles, above it the oscillation grows."""
    b = 20000.0
    kq = kq_small_signal(2000.0)
    amps = {}
    for factor in (0.7, 1.4):
        kp = factor * b / (M * kq)
        d = spec_with(cylinder={"viscous_friction_n_s_m": b}, valve={"spool_frequency_hz": 2000.0},
                      control={"mode": "position-p", "kp_per_m": kp, "step_to_m": 0.1005, "step_time_s": 0.0})
        d["control"].pop("opening")
        res = simulate_axis(parse_axis(d), 0.4)
        e = res.position - 0.1005
        late, early = np.ptp(e[res.t > 0.3]), np.ptp(e[(res.t > 0.1) & (res.t < 0.2)])
        amps[factor] = late / early
    print("late/early oscillation amplitude:", amps)
    assert amps[0.7] < 0.5 and amps[1.4] > 1.0


# ---- files and CLI -----------------------------------------------------------------------------
EXAMPLE = "examples/axis/moog_30_417.toml"


def test_example_file_loads_and_names_the_seed_values():
    spec = load_axis(EXAMPLE)
    assert spec.valve.rated_flow_m3_s == pytest.approx(6.9e-3 / 60)
    assert spec.valve.rated_pressure_drop_pa == 35e5
    assert spec.supply.pressure_pa - spec.supply.tank_pressure_pa == pytest.approx(140e5)
    assert spec.load.mass_kg == 300.0
    assert spec.cylinder.piston_area_m2 == pytest.approx(math.pi * 0.05**2 / 4, rel=1e-6)
    assert spec.cylinder.rod_side_area_m2 == pytest.approx(math.pi * (0.05**2 - 0.036**2) / 4, rel=1e-6)


@pytest.mark.parametrize("section, key, value, needle", [
    ("valve", "rated_flow", 1.0, "valve.rated_flow"),
    ("cylinder", "stroke_m", -0.3, "cylinder.stroke_m"),
    ("control", "mode", "pid", "control.mode"),
    ("initial", "position_m", 0.5, "outside the stroke"),
    ("valve", "lap", "underlap", "lap_fraction"),
    ("load", "force_n", 1e6, "cannot hold this load"),
    ("cylinder", "static_friction_n", -1.0, "cylinder.static_friction_n"),
    ("control", "period_s", -0.002, "control.period_s"),
])
def test_file_errors_name_field_and_value(section, key, value, needle):
    d = spec_with(**{section: {key: value}})
    with pytest.raises(AxisSpecError) as ei:
        parse_axis(d, "axis.toml")
    assert needle in str(ei.value) and "axis.toml" in str(ei.value)


def _app():
    import typer
    from service.cli_axis import register
    app = typer.Typer()

    @app.callback()
    def _g():
        """group"""
    register(app)
    return app


def test_cli_csv_json_and_plots(tmp_path):
    out = tmp_path / "axis.csv"
    r = CliRunner().invoke(_app(), ["axis", EXAMPLE, "--duration", "0.2", "--out", str(out), "--plots",
                                    str(tmp_path / "pl"), "--json"])
    assert r.exit_code == 0, r.output
    js = json.loads(r.stdout)
    for k in ("steady_velocity_m_s", "oscillation_hz", "damping_ratio", "rise_time_s", "overshoot", "p_min_pa",
              "p_max_pa", "real_time_factor", "design_natural_frequency_hz", "design_kp_stability_limit_per_m"):
        assert k in js
    header = out.read_text().splitlines()[0].split(",")
    assert header[:7] == ["time_s", "position_m", "velocity_m_s", "p_piston_pa", "p_rod_pa", "spool", "command"]
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape[0] == 2001 and np.allclose(np.diff(data[:, 0]), 1e-4)
    assert sorted(p.name for p in (tmp_path / "pl").iterdir()) == ["position.png", "pressures.png", "spool.png",
                                                                   "velocity.png"]


def test_cli_user_mistakes_exit_2_and_write_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(open(EXAMPLE).read().replace("[load]", "[load]\nmass = 3.0"))
    out = tmp_path / "o.csv"
    for args in (["axis", str(bad), "--out", str(out)], ["axis", EXAMPLE, "--duration", "0", "--out", str(out)],
                 ["axis", str(tmp_path / "missing.toml"), "--out", str(out)]):
        r = CliRunner().invoke(_app(), args)
        assert r.exit_code == 2, r.output
        assert "Traceback" not in r.output and "error" in r.output
    assert "load.mass" in CliRunner().invoke(_app(), ["axis", str(bad)]).output
    assert list(tmp_path.iterdir()) == [bad]


def test_cavitation_is_flagged_when_a_heavy_mass_is_braked_hard():
    """A 3 t mass driven into a step with a saturating gain: braking it, the meter-in chamber is
    sucked below the vapour pressure (the liquid model goes on to negative pressure, so the run
    says so). The gentle P-control case above stays well above it."""
    d = spec_with(load={"mass_kg": 3000.0, "force_n": 0.0},
                  control={"mode": "position-p", "kp_per_m": 100.0, "step_to_m": 0.25})
    d["control"].pop("opening")
    res = simulate_axis(parse_axis(d), 0.5)
    assert res.cavitation.occurred and res.cavitation.p_min_pa < 2.3e3 and "cavitation" in res.message
    d = spec_with(cylinder={"viscous_friction_n_s_m": 20000.0},
                  control={"mode": "position-p", "kp_per_m": 50.0, "step_to_m": 0.102})
    d["control"].pop("opening")
    res = simulate_axis(parse_axis(d), 0.3)
    assert not res.cavitation.occurred and res.metrics.p_min_pa > 1e6


def test_example_cylinder_with_hoses_oscillates_at_the_stiffness_models_frequency():
    """With hose volumes and wall/hose moduli the natural frequency is sqrt(k / m) with k the
    stiffness model's cylinder stiffness (thesis Eq. 36, stiffness.limb): one source for both."""
    from dynamics.description import Cylinder
    from stiffness.limb import cylinder_stiffness
    spec = load_axis(EXAMPLE)
    d = spec.model_dump()
    d["cylinder"].update(viscous_friction_n_s_m=0.0, coulomb_friction_n=0.0, static_friction_n=0.0)
    d["control"] = {"mode": "open-loop", "opening": 0.05}
    d["load"]["force_n"] = 1000.0
    d["initial"] = {"position_m": 0.2}
    res = simulate_axis(parse_axis(d), 0.4)
    x = float(np.mean(res.position[res.t > 0.05]))
    desc = Cylinder(bore=0.05, rod=0.036, stroke=0.3, length_min=0.5, dead_volume=(2e-5, 2e-5),
                    hose_volume=(8e-5, 8e-5), bulk_modulus_fluid=2.2e9, bulk_modulus_cylinder=4e10,
                    bulk_modulus_hose=1e9)
    f_eq36 = math.sqrt(cylinder_stiffness(desc, x) / M) / (2 * math.pi)
    print(f"oscillation {res.metrics.oscillation_hz:.3f} Hz, sqrt(k_Eq36 / m) / 2pi = {f_eq36:.3f} Hz")
    assert res.metrics.oscillation_hz == pytest.approx(f_eq36, rel=0.02)
    d["initial"] = {"position_m": x}
    assert axis_design(parse_axis(d)).natural_frequency_hz == pytest.approx(f_eq36, rel=1e-5)  # areas to 7 digits


def test_supply_and_return_lines_take_their_laminar_drop():
    """Long thin supply and return lines (seed 001 Eq. 14 lumped): in steady motion the P-port
    pressure is p_s - R_s Q_s and the T-port pressure p_t + R_t Q_t, and the speed follows the
    orifice law with those port pressures (the drop moves it by ~2 %, the check is 0.5 %)."""
    from dynamics.hydraulics import Hose
    line = {"length_m": 10.0, "diameter_m": 0.003}
    u, force, b = 0.5, 2000.0, 3000.0
    d = spec_with(supply_line=line, return_line=line, load={"force_n": force},
                  cylinder={"viscous_friction_n_s_m": b}, control={"opening": u}, initial={"position_m": 0.05})
    res = simulate_axis(parse_axis(d), 1.5)
    R = Hose.from_geometry(10.0, 0.003).resistance_pa_s_m3

    def balance(v, with_lines=True):
        ps = PS - R * A1 * v if with_lines else PS
        pt = R * A2 * v if with_lines else 0.0
        p1 = ps - (A1 * v / (KV * u)) ** 2
        p2 = pt + (A2 * v / (KV * u)) ** 2
        return p1 * A1 - p2 * A2 - force - b * v

    v_exp = brentq(balance, 0.0, 1.0)
    v_nolines = brentq(lambda v: balance(v, False), 0.0, 1.0)
    tail = res.t > 1.2
    p_port = float(np.mean(res.lines["p_supply_port_pa"][tail]))
    t_port = float(np.mean(res.lines["p_tank_port_pa"][tail]))
    print(f"speed {res.metrics.steady_velocity_m_s:.6f} m/s, with line drops {v_exp:.6f}, without {v_nolines:.6f}; "
          f"P port {p_port:.6e} Pa, T port {t_port:.6e} Pa")
    assert abs(v_nolines / v_exp - 1) > 0.01
    assert res.metrics.steady_velocity_m_s == pytest.approx(v_exp, rel=0.005)
    assert PS - p_port == pytest.approx(R * A1 * v_exp, rel=0.01)
    assert t_port == pytest.approx(R * A2 * v_exp, rel=0.01)


def test_sampled_control_period_must_fit_the_sample_grid():
    d = spec_with(control={"period_s": 0.00025})
    with pytest.raises(AxisSpecError, match="control.period_s"):
        simulate_axis(parse_axis(d, "a.toml"), 0.01)


def test_sampled_p_control_holds_the_command_over_each_period():
    d = spec_with(control={"mode": "position-p", "kp_per_m": 50.0, "step_to_m": 0.102, "period_s": 0.002})
    d["control"].pop("opening")
    res = simulate_axis(parse_axis(d), 0.1)
    cmd = res.command[:-1].reshape(-1, 20)
    assert np.all(cmd == cmd[:, :1])  # constant within each 2 ms period
    k = np.arange(cmd.shape[0]) * 20  # the command is K_p (ref - x) on the state at the period start
    assert np.allclose(cmd[:, 0], np.clip(50.0 * (0.102 - res.position[k]), -1, 1), rtol=1e-12, atol=1e-15)


def test_oscillation_estimator_on_a_known_damped_sine():
    from dynamics.axis import oscillation
    t = np.arange(0, 0.5, 1e-4)
    zeta, fn = 0.03, 40.0
    wn = 2 * math.pi * fn
    wd = wn * math.sqrt(1 - zeta**2)
    e = np.exp(-zeta * wn * t) * np.sin(wd * t + 0.3)
    f, z = oscillation(t, e)
    assert f == pytest.approx(wd / (2 * math.pi), rel=1e-3) and z == pytest.approx(zeta, rel=0.02)
    assert oscillation(t, np.exp(-t / 0.1)) == (None, None)  # no oscillation: no figure


def test_trapezoid_keeps_its_step_when_the_output_is_sampled_coarsely():
    """--sample-period 5e-4 with the trapezoid: at least 5 steps of 1e-4 s per sample, so it still
    agrees with CVODES (one 5e-4 s step per sample would drift in phase on a 64 Hz mode)."""
    d = spec_with(control={"opening": 0.2})
    a = simulate_axis(parse_axis(d), 0.2, 5e-4)
    d["solver"] = {"method": "trapezoid"}
    b = simulate_axis(parse_axis(d), 0.2, 5e-4)
    assert parse_axis(d).solver.method_object(5e-4).substeps == 5
    # 1e-4 s steps: 0.9e-3 of the peak velocity after 0.2 s; one 5e-4 s step per sample: 2.3e-2
    assert np.max(np.abs(a.velocity - b.velocity)) < 3e-3 * np.max(np.abs(a.velocity))


# ---- issue 16 item 5: the stability limit with the friction slope and K_c ------------------------
def _example(viscous_only=False, **valve):
    d = load_axis(EXAMPLE).model_dump()
    if viscous_only:  # friction reduced to the viscous coefficient (760 N s/m)
        d["cylinder"].update(coulomb_friction_n=0.0, static_friction_n=0.0)
    d["valve"].update(valve)
    return d


def _hold_jacobian(spec, direction):
    """Jacobian (A, b) of the full nonlinear model (axis_rhs, by CasADi AD) at the hold, the
    spool a hair beyond spool0 in ``direction`` (a zero-lap edge opens exactly there)."""
    from dynamics.axis import hold_operating_point
    x, s0, p1, p2 = hold_operating_point(spec)
    if spec.valve.lap == "overlap":
        s0 = direction * spec.valve.lap_fraction
    xs, us = ca.SX.sym("x", 6), ca.SX.sym("u")
    fx = axis_rhs(spec)(xs, us, ca.SX(0, 1))
    jac = ca.Function("j", [xs, us], [ca.jacobian(fx, xs), ca.jacobian(fx, us)])
    A, b = (np.array(m) for m in jac([x, 0.0, p1, p2, s0 + direction * 1e-12, 0.0], s0))
    return A, b.ravel()


@pytest.mark.parametrize("variant", [
    {}, {"viscous_only": True}, {"null_leakage": 0.04}, {"lap": "underlap", "lap_fraction": 0.01},
    {"lap": "overlap", "lap_fraction": 0.01}])
def test_hold_linearisation_is_the_models_jacobian(variant):
    """The closed-form coefficients of ``linearise_hold`` (friction slope b + F_s/v_t, valve flow
    gains and flow-pressure coefficients from the orifice law, compliances) are the derivatives of
    the simulated model's own right-hand side; the reduced third-order loop's limit equals the
    6-state Jacobian's limit (exact for K_c = 0, a common-mode approximation otherwise), and
    with an ideal valve and continuous control it is Merritt's closed form."""
    from scipy.linalg import expm

    from dynamics.axis import kp_stability_limit, linearise_hold
    spec = parse_axis(_example(**variant))
    T = spec.control.period_s
    for direction in (1.0, -1.0):
        lin = linearise_hold(spec, direction)
        A, b = _hold_jacobian(spec, direction)
        m = spec.load.mass_kg
        assert -A[1, 1] * m == pytest.approx(lin.friction_slope_n_s_m, rel=1e-9)
        G = lin.leakage
        assert A[2, 4] * lin.c1 == pytest.approx(lin.kq1, rel=1e-9, abs=1e-15)
        assert A[3, 4] * lin.c2 == pytest.approx(lin.kq2, rel=1e-9, abs=1e-15)
        assert -A[2, 2] * lin.c1 - G == pytest.approx(lin.kc1, rel=1e-6, abs=1e-18)
        assert -A[3, 3] * lin.c2 - G == pytest.approx(lin.kc2, rel=1e-6, abs=1e-18)
        assert -(lin.a1 * A[2, 1] - lin.a2 * A[3, 1]) == pytest.approx(lin.stiffness_n_m, rel=1e-9)
        # the full 6-state linear loop with the zero-order hold, bisection on the spectral radius
        # (the common-mode pressure of a closed valve, eigenvalue 1 for every K_p, left out)
        E = expm(np.block([[A, b[:, None]], [np.zeros((1, 7))]]) * T)
        Ad, bd = E[:6, :6], E[:6, 6]

        def growth(kp):
            ev = np.linalg.eigvals(Ad - kp * np.outer(bd, np.eye(6)[0]))
            return np.abs(ev[np.abs(ev - 1) > 1e-7]).max() - 1

        lim = kp_stability_limit(lin, spool_omega=2 * math.pi * spec.valve.spool_frequency_hz,
                                 spool_zeta=spec.valve.spool_damping, period_s=T)
        if lin.velocity_gain_m_s <= 0:
            assert lim is None
            continue
        lo, hi = lim / 1.5, lim * 1.5
        assert growth(lo) < 0 < growth(hi)
        full = brentq(growth, lo, hi, xtol=1e-6 * lim)
        print(f"{variant} side {direction:+.0f}: reduced {lim:.5g} /m, full Jacobian {full:.5g} /m, "
              f"Merritt {lin.kp_limit_merritt_per_m:.5g} /m, kc {lin.kc1:.3g} {lin.kc2:.3g}")
        tol = 1e-4 if lin.kc1 == lin.kc2 == G == 0 else 0.02
        assert lim == pytest.approx(full, rel=tol)
        ideal = kp_stability_limit(lin, spool_omega=1e6, spool_zeta=0.7, period_s=0.0)
        assert ideal == pytest.approx(lin.kp_limit_merritt_per_m, rel=2e-3)


def _simulated_limit(d, lo, hi, bisections=5, step=1e-6, duration=0.3, h=2e-4):
    """The smallest K_p at which the simulated loop is unstable (``AxisResult.failures`` has
    "unstable": a growing or sustained oscillation after the step), by geometric bisection in
    [lo, hi]. A step of 1 um from rest keeps the velocity (about 1.4e-4 m/s at the limit) below
    a fifth of the friction's tanh width (1e-3 m/s) in the stable runs: the small-signal regime
    the limit is for (an unstable run grows out of it).
    Coarse on purpose (0.3 s, 2e-4 s samples, 5 bisections: the bracket ends within 4 %)."""
    def unstable(kp):
        dd = copy.deepcopy(d)
        dd["control"].update(kp_per_m=kp, step_to_m=dd["initial"]["position_m"] + step, step_time_s=0.0)
        res = simulate_axis(parse_axis(dd), duration, h)
        bad = any(f.reason == "unstable" for f in res.failures)
        if not bad:  # a stable run stayed in the small-signal range of the friction
            assert np.abs(res.velocity).max() < 0.2 * dd["cylinder"]["friction_smoothing_m_s"]
        return bad

    assert not unstable(lo) and unstable(hi)
    for _ in range(bisections):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return lo, hi


@pytest.mark.parametrize("viscous_only", [False, True])
def test_printed_stability_limit_matches_a_kp_sweep_of_the_simulation(viscous_only):
    """issue 16 item 5: the printed limit (``axis --json`` design_kp_stability_limit_per_m) is
    within 20 % of the simulated one for the example (friction slope b + F_s/v_t = 245760 N s/m
    at rest) and for its viscous-only variant (b = 760 N s/m). The old formula B/(m K_q) with the
    viscous b alone gave 22.8 /m for both; the simulated limits are about 2480 /m and 35 /m.
    The simulated limit lies between the two one-sided (extension, retraction) limits."""
    d = _example(viscous_only=viscous_only)
    dz = axis_design(parse_axis(d))
    lim = dz.kp_stability_limit_per_m
    lo, hi = _simulated_limit(d, lim / 2, lim * 2)
    sim = math.sqrt(lo * hi)
    ext, ret = dz.kp_stability_limit_sides_per_m
    print(f"viscous_only={viscous_only}: printed {lim:.4g} /m (Merritt {dz.kp_stability_limit_merritt_per_m:.4g}, "
          f"sides {ext:.4g} / {ret:.4g}), simulated in [{lo:.4g}, {hi:.4g}] /m")
    assert sim == pytest.approx(lim, rel=0.20)
    assert min(ext, ret) / 1.05 < sim < max(ext, ret) * 1.05
    assert lim <= hi  # the printed limit (the lower side) is not above the simulated one
    if viscous_only:
        assert dz.friction_slope_n_s_m == 760.0
        assert dz.kp_stability_limit_sliding_per_m == pytest.approx(lim, rel=1e-9)
    else:
        assert dz.friction_slope_n_s_m == pytest.approx(760.0 + 245.0 / 1e-3)
        assert lim > 50 * dz.kp_stability_limit_sliding_per_m


def test_leakage_gives_a_flow_pressure_coefficient_and_raises_the_limit():
    """Seed 000's null leakage (4 % of Q_N) keeps every edge open at null: K_c > 0, more damping
    (c_F adds to B/m in 2 delta_h w_h), a higher viscous-only limit than the leak-free valve's."""
    tight = axis_design(parse_axis(_example(viscous_only=True)))
    leaky = axis_design(parse_axis(_example(viscous_only=True, null_leakage=0.04)))
    assert tight.flow_pressure_coefficients_m3_s_pa == (0.0, 0.0)
    assert min(leaky.flow_pressure_coefficients_m3_s_pa) > 0
    assert leaky.hold_damping_ratio > 1.5 * tight.hold_damping_ratio
    assert leaky.kp_stability_limit_merritt_per_m > 1.5 * tight.kp_stability_limit_merritt_per_m


# ---- issue 15 item 5: failed runs and the output guards --------------------------------------
def _kp_file(tmp_path, kp, name="k.toml"):
    f = tmp_path / name
    f.write_text(open(EXAMPLE).read().replace("kp_per_m = 10.0", f"kp_per_m = {kp}"))
    return f


def test_cavitation_and_an_unstable_loop_fail_with_exit_3_and_write_the_outputs(tmp_path):
    """kp 400 /m on the example's 20 mm step: the start at full opening pulls the piston side
    below the vapour pressure (absolute) and the motion, fast against the friction's tanh width,
    ends in a growing 38 Hz oscillation (above the sliding limit 33.6 /m; the small-signal limit
    at rest is 2100 /m). Exit 3, the reasons and times printed and in the JSON, outputs written."""
    f = _kp_file(tmp_path, 400)
    out = tmp_path / "o.csv"
    r = CliRunner().invoke(_app(), ["axis", str(f), "--duration", "0.5", "--out", str(out), "--json"])
    assert r.exit_code == 3, r.output
    js = json.loads(r.stdout)
    assert js["success"] is False and js["message"].startswith("FAILED:")
    reasons = {x["reason"]: x for x in js["failures"]}
    assert set(reasons) == {"cavitation", "unstable"}
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    p = data[:, 3:5]
    k = int(np.argmax(np.any(p < 2.3e3, axis=1)))  # first sample below the vapour pressure
    assert reasons["cavitation"]["time_s"] == pytest.approx(data[k, 0], abs=1e-12)
    assert "absolute" in reasons["cavitation"]["message"] and "0.0001 s" in reasons["cavitation"]["message"]
    assert 0.1 < reasons["unstable"]["time_s"] < 0.5
    assert js["written"] == [str(out)]
    assert "FAILED" in r.stderr and "written" in r.stderr
    assert js["cavitation_check_period_s"] == pytest.approx(1e-4)
    r = CliRunner().invoke(_app(), ["axis", str(f), "--duration", "0.1"])  # text: same verdict
    assert r.exit_code == 3 and "FAILED: cavitation" in r.stderr and "PASSED" not in r.output


def test_an_unstable_loop_without_cavitation_fails(tmp_path):
    """The viscous-only example at 1.5 x its limit with a 0.1 mm step: no cavitation, the loop
    alone fails; at 0.7 x it passes."""
    for factor, code in ((1.5, 3), (0.7, 0)):
        d = _example(viscous_only=True)
        lim = axis_design(parse_axis(d)).kp_stability_limit_per_m
        d["control"].update(kp_per_m=factor * lim, step_to_m=0.1501)
        res = simulate_axis(parse_axis(d), 0.4, 2e-4)
        assert not res.cavitation.occurred
        assert [f.reason for f in res.failures] == (["unstable"] if code else []), res.message
        assert res.success == (code == 0)


def test_the_example_passes():
    res = simulate_axis(load_axis(EXAMPLE), 1.0)
    assert res.success and res.failures == () and res.message == "ok"


def test_cli_output_guards(tmp_path):
    """--out may not be the input, a FIFO or a symlink (exit 2, nothing changed); a missing
    parent directory is created; --plots naming a file is refused."""
    import os
    f = _kp_file(tmp_path, 10.0, "a.toml")
    before = f.read_bytes()
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    link = tmp_path / "link.csv"
    link.symlink_to(tmp_path / "target.csv")
    for out, needle in ((f, "input"), (fifo, "regular file"), (link, "symbolic link")):
        r = CliRunner().invoke(_app(), ["axis", str(f), "--duration", "0.05", "--out", str(out)])
        assert r.exit_code == 2 and needle in r.output and "Traceback" not in r.output, r.output
    r = CliRunner().invoke(_app(), ["axis", str(f), "--duration", "0.05", "--plots", str(f)])
    assert r.exit_code == 2 and "not a directory" in r.output
    assert f.read_bytes() == before and not (tmp_path / "target.csv").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.toml", "fifo", "link.csv"]
    out = tmp_path / "new" / "dir" / "x.csv"
    r = CliRunner().invoke(_app(), ["axis", str(f), "--duration", "0.05", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert out.read_text().startswith("time_s,position_m") and list(out.parent.iterdir()) == [out]


def test_default_tank_is_the_atmosphere():
    """The file's pressures are absolute: a tank left out is at 101325 Pa, not a vacuum (which
    would put a meter-out chamber near the 2.3 kPa vapour pressure). In a steady extension the
    rod side drains through its edge to that tank: p2 = p_t + (A2 v / (K_v u))^2."""
    d = spec_with(control={"opening": 0.3}, initial={"position_m": 0.05})
    d["supply"].pop("tank_pressure_pa")
    spec = parse_axis(d)
    assert spec.supply.tank_pressure_pa == 101325.0
    res = simulate_axis(spec, 0.6)
    tail = res.t > 0.4
    v, p2 = float(np.mean(res.velocity[tail])), float(np.mean(res.p_rod[tail]))
    assert p2 == pytest.approx(101325.0 + (A2 * v / (KV * 0.3)) ** 2, rel=2e-3)
    assert res.success
