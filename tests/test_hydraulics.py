"""Hydraulic components against hand calculations and closed forms (issue 8, item 1)."""
import math

import casadi as ca
import numpy as np
import pytest

from dynamics.description import load_robot
from dynamics.hydraulics import (Friction, HydraulicCylinder, ServoValve, Supply, cavitation, chamber_compliances, edge_openings,
                                 chamber_volumes, effective_bulk_moduli, fluid_volumes, friction_force,
                                 piston_force, pressure_rates, signed_sqrt, spool_rhs, valve_flows)
from stiffness.limb import cylinder_stiffness

QN, DPN = 6.9e-3 / 60, 35e5  # seed 000: Moog 30-417, 6.9 l/min at 35 bar per control notch
PS, PT = 140e5, 0.0


def test_valve_reproduces_its_rating_on_every_edge():
    v = ServoValve(QN, DPN)
    assert v.kv == pytest.approx(QN / math.sqrt(DPN), rel=1e-15)
    # spool +1: P->A sees 35 bar, B->T sees 35 bar
    qa, qb = valve_flows(v, 1.0, PS, PT, PS - DPN, PT + DPN)
    assert qa == pytest.approx(QN, rel=1e-5) and qb == pytest.approx(-QN, rel=1e-5)
    # spool -1: A->T and P->B at 35 bar; half opening at a quarter of the drop: a quarter of Q_N
    qa, qb = valve_flows(v, -1.0, PS, PT, PT + DPN, PS - DPN)
    assert qa == pytest.approx(-QN, rel=1e-5) and qb == pytest.approx(QN, rel=1e-5)
    qa, _ = valve_flows(v, 0.5, PS, PT, PS - DPN / 4, PT)
    assert qa == pytest.approx(QN / 4, rel=5e-5)  # regularisation error (1e4)^2 / (4 dp^2) = 3.3e-5


def test_signed_sqrt_is_odd_and_within_its_error_bound():
    r = 1e4
    dp = np.array([1e5, 1e6, 35e5, 1e7])
    y = signed_sqrt(dp, r)
    assert np.allclose(signed_sqrt(-dp, r), -y, rtol=0, atol=0)
    assert np.all(np.abs(y / np.sqrt(dp) - 1) <= r**2 / (4 * dp**2))
    assert signed_sqrt(0.0, r) == 0.0


def test_critically_centred_valve_is_closed_at_null_and_laps_shift_the_edges():
    ps, pa = PS, 0.3 * PS
    v0 = ServoValve(QN, DPN)
    assert valve_flows(v0, 0.0, ps, PT, pa, pa) == (0.0, 0.0)
    # overlap 0.1: closed for |s| <= 0.1, then the opening is s - 0.1
    vo = ServoValve(QN, DPN, overlap=0.1)
    assert valve_flows(vo, 0.08, ps, PT, pa, pa) == (0.0, 0.0)
    assert valve_flows(vo, 0.3, ps, PT, pa, pa)[0] == pytest.approx(valve_flows(v0, 0.2, ps, PT, pa, pa)[0], rel=1e-14)
    # underlap 0.05: at null both edges of a port are open 0.05; the port flow vanishes at (ps+pt)/2
    vu = ServoValve(QN, DPN, underlap=0.05)
    qa, qb = valve_flows(vu, 0.0, ps, PT, (ps + PT) / 2, (ps + PT) / 2)
    assert abs(qa) < 1e-20 and abs(qb) < 1e-20
    qa, _ = valve_flows(vu, 0.0, ps, PT, 0.25 * ps, 0.25 * ps)
    assert qa == pytest.approx(v0.kv * 0.05 * (math.sqrt(0.75 * ps) - math.sqrt(0.25 * ps)), rel=1e-5)


def test_null_leakage_is_the_stated_fraction_of_the_rated_flow():
    """Blocked ports at null with p_s - p_t = 2 dp_N: supply flow = null_leakage * Q_N."""
    v = ServoValve(QN, DPN, leakage=0.04)
    ps, pt = 2 * DPN, 0.0
    pm = (ps + pt) / 2  # symmetric bridge: blocked port pressure
    a_pa, _, a_pb, _ = edge_openings(v, 0.0)
    q_supply = v.kv * (a_pa * signed_sqrt(ps - pm, 0.0) + a_pb * signed_sqrt(ps - pm, 0.0))
    assert q_supply == pytest.approx(0.04 * QN, rel=1e-12)
    qa, qb = valve_flows(v, 0.0, ps, pt, pm, pm)
    assert abs(qa) < 1e-20 and abs(qb) < 1e-20  # ports blocked: in = out


def test_spool_dynamics_poles_are_the_rated_second_order():
    v = ServoValve(QN, DPN, spool_frequency_hz=120.0, spool_damping=0.6)
    s, sd, c = ca.SX.sym("s"), ca.SX.sym("sd"), ca.SX.sym("c")
    f = ca.vertcat(*spool_rhs(v, s, sd, c))
    J = np.array(ca.evalf(ca.substitute(ca.jacobian(f, ca.vertcat(s, sd)), ca.vertcat(s, sd, c), ca.DM.zeros(3))))
    lam = np.linalg.eigvals(J)
    w = 2 * math.pi * 120.0
    assert np.allclose(np.abs(lam), w, rtol=1e-12)
    assert np.allclose(-lam.real / np.abs(lam), 0.6, rtol=1e-12)
    assert spool_rhs(v, 0.3, 0.0, 0.3) == (0.0, 0.0)  # at rest at the command


@pytest.fixture()
def leg():
    return load_robot("iwr").stewart.leg


def test_from_description_and_chamber_volumes(leg):
    c = HydraulicCylinder.from_description(leg)
    assert c.piston_area_m2 == pytest.approx(math.pi * 0.05**2 / 4, rel=1e-15)
    assert c.rod_side_area_m2 == pytest.approx(math.pi * (0.05**2 - 0.028**2) / 4, rel=1e-15)
    v1, v2 = chamber_volumes(c, 0.0)
    assert (v1, v2) == pytest.approx((2e-5, c.rod_side_area_m2 * 0.33 + 2e-5), rel=1e-15)
    v1, v2 = chamber_volumes(c, 0.33)
    assert (v1, v2) == pytest.approx((c.piston_area_m2 * 0.33 + 2e-5, 2e-5), rel=1e-15)
    assert fluid_volumes(c, 0.33)[1] == pytest.approx(2e-5 + 8e-5, rel=1e-15)


def test_effective_bulk_modulus_is_the_series_of_fluid_wall_and_hose(leg):
    c = HydraulicCylinder.from_description(leg)
    x = 0.1
    V1 = c.piston_area_m2 * x + 2e-5
    Vh = 8e-5
    # 1/beta = sum of volume fractions over each modulus (springs in series)
    inv = 1 / 2.2e9 + (V1 / (V1 + Vh)) / 4e10 + (Vh / (V1 + Vh)) / 1e9
    assert effective_bulk_moduli(c, x)[0] == pytest.approx(1 / inv, rel=1e-13)
    rigid = HydraulicCylinder(1e-3, 5e-4, 0.2, 1e-5, 1e-5)
    assert effective_bulk_moduli(rigid, 0.07) == pytest.approx((2.2e9, 2.2e9), rel=1e-15)
    # the stiffness model's Eq. 36 uses the same volumes and moduli: k = sum A^2 beta / V
    b1, b2 = effective_bulk_moduli(c, x)
    f1, f2 = fluid_volumes(c, x)
    k = c.piston_area_m2**2 * b1 / f1 + c.rod_side_area_m2**2 * b2 / f2
    assert cylinder_stiffness(leg, x) == pytest.approx(k, rel=1e-13)


def test_pressure_rates_conserve_volume_and_leak_from_high_to_low():
    c = HydraulicCylinder(1e-3, 5e-4, 0.2, 1e-5, 1e-5, leakage_m3_s_pa=1e-12)
    x, v = 0.05, 0.02
    C1, C2 = chamber_compliances(c, x)
    # flows matching the piston motion, equal pressures: no pressure change
    assert pressure_rates(c, x, v, 5e6, 5e6, 1e-3 * v, -5e-4 * v) == pytest.approx((0.0, 0.0), abs=1e-9)
    d1, d2 = pressure_rates(c, x, 0.0, 6e6, 2e6, 0.0, 0.0)
    assert d1 == pytest.approx(-1e-12 * 4e6 / C1, rel=1e-13) and d2 == pytest.approx(1e-12 * 4e6 / C2, rel=1e-13)
    # total compressed volume change balances: C1 p1' + C2 p2' = 0 when the ports are blocked
    assert C1 * d1 + C2 * d2 == pytest.approx(0.0, abs=1e-18)


def test_friction_reaches_table3_values():
    """Seed 001 Table 3 (expansion): b = 760 N s/m, F_c0 = 71 N, F_s0 = 245 N."""
    f = Friction()
    assert friction_force(f, 0.0) == 0.0
    assert friction_force(f, 1.0) == pytest.approx(760.0 + 71.0, rel=1e-9)  # sliding: b v + F_c
    assert friction_force(f, -0.5) == pytest.approx(-(380.0 + 71.0), rel=1e-9)
    vs = np.linspace(1e-5, 0.01, 20001)
    peak = max(friction_force(f, v) for v in vs)
    assert 0.95 * 245.0 < peak < 1.02 * 245.0  # break-away peak ~ the static force near v = 0
    # smooth: the slope at 0 is finite and the force continuous
    h = 1e-9
    assert abs(friction_force(f, h) - friction_force(f, -h)) < 1e-3


def test_piston_force_and_end_stops():
    c = HydraulicCylinder(1e-3, 5e-4, 0.2, 1e-5, 1e-5, friction=Friction(0, 0, 0))
    assert piston_force(c, 0.1, 0.0, 10e6, 4e6) == pytest.approx(10e6 * 1e-3 - 4e6 * 5e-4, rel=1e-15)
    assert piston_force(c, -1e-4, 0.0, 0.0, 0.0) == pytest.approx(1e9 * 1e-4, rel=1e-12)
    assert piston_force(c, 0.2 + 1e-4, 0.0, 0.0, 0.0) == pytest.approx(-1e9 * 1e-4, rel=1e-12)
    # damping only while in contact, opposing the motion
    assert piston_force(c, 0.2 + 1e-3, 0.1, 0.0, 0.0) < -1e9 * 1e-3


def test_cavitation_flag():
    s = Supply(140e5)
    t = np.arange(5) * 0.1
    p = np.array([[1e6, 2e6], [5e5, 1e5], [1e5, 1e3], [1e5, -1e4], [2e6, 2e6]])
    rep = cavitation(s, t, p)
    assert rep.occurred and rep.first_time_s == pytest.approx(0.2) and rep.fraction == pytest.approx(0.4)
    assert not cavitation(s, t, np.full((5, 2), 1e5)).occurred
    with pytest.raises(ValueError):
        Supply(1e5, 2e5)


def test_hose_from_geometry_and_its_lc_mode():
    """2 m of 10 mm water line: R = 128 mu L / (pi d^4), I = rho L / A, C = A L / beta by hand; a
    closed-end line (no valve draw) rings at 1/(2 pi sqrt(I C)) damped by R/(2 I)."""
    from dynamics.hydraulics import Hose, supply_line_rhs
    h = Hose.from_geometry(2.0, 0.01, 1e9)
    A = math.pi * 0.01**2 / 4
    assert h.resistance_pa_s_m3 == pytest.approx(128 * 1e-3 * 2.0 / (math.pi * 1e-8), rel=1e-14)
    assert h.inertance_pa_s2_m3 == pytest.approx(998 * 2.0 / A, rel=1e-14)
    assert h.capacitance_m3_pa == pytest.approx(A * 2.0 / 1e9, rel=1e-14)
    p, q = ca.SX.sym("p"), ca.SX.sym("q")
    f = ca.vertcat(*supply_line_rhs(h, 1e7, p, q, 0.0))
    J = np.array(ca.evalf(ca.substitute(ca.jacobian(f, ca.vertcat(p, q)), ca.vertcat(p, q), ca.DM([1e7, 0]))))
    lam = np.linalg.eigvals(J)
    w0 = 2 * math.pi * h.natural_frequency_hz
    assert np.abs(lam[0]) == pytest.approx(w0, rel=1e-12)
    assert -lam[0].real == pytest.approx(h.resistance_pa_s_m3 / (2 * h.inertance_pa_s2_m3), rel=1e-12)
    assert supply_line_rhs(h, 1e7, 1e7, 0.0, 0.0) == (0.0, 0.0)  # at rest at the source pressure


def test_null_leakage_gives_seed_000s_pressure_gain():
    """Seed 000 rates the Moog 30-417 at a pressure gain of 0.4 p_s per 1.2 % of rated current and a
    null leakage < 4 %. Blocked ports, p_t = 0, leak opening l per edge: Q_A = 0 gives
    p_A = p_s (l+s)^2 / ((l+s)^2 + l^2), p_B = p_s l^2 / ((l+s)^2 + l^2), so p_A - p_B = 0.4 p_s
    at s = 0.012 needs (l+s)/l = sqrt(1.4/0.6): leakage = 2 l = 4.55 %, consistent with the
    seed's two figures. The model's own blocked-port pressures (root of Q = 0) must agree."""
    from scipy.optimize import brentq
    l = 0.012 / (math.sqrt(1.4 / 0.6) - 1)
    v = ServoValve(QN, DPN, leakage=2 * l)
    pa = brentq(lambda p: valve_flows(v, 0.012, PS, 0.0, p, 0.0)[0], 0, PS, xtol=1e-6)
    pb = brentq(lambda p: valve_flows(v, 0.012, PS, 0.0, 0.0, p)[1], 0, PS, xtol=1e-6)
    assert 2 * l == pytest.approx(0.0455, abs=5e-4)
    assert (pa - pb) / PS == pytest.approx(0.4, rel=1e-4)


def test_underlap_doubles_the_flow_gain_at_null():
    """Near null both edges of a port meter (one opening, one closing): dQ_A/ds = K_v (sqrt(p_s - p_A)
    + sqrt(p_A - p_t)), twice a critically centred valve's one-edge gain at p_A = p_s / 2."""
    pa = PS / 2
    vu, v0 = ServoValve(QN, DPN, underlap=0.05), ServoValve(QN, DPN)
    h = 1e-6
    g_u = (valve_flows(vu, h, PS, PT, pa, pa)[0] - valve_flows(vu, -h, PS, PT, pa, pa)[0]) / (2 * h)
    g_0 = (valve_flows(v0, 2 * h, PS, PT, pa, pa)[0] - valve_flows(v0, h, PS, PT, pa, pa)[0]) / h
    assert g_u == pytest.approx(vu.kv * 2 * math.sqrt(PS / 2), rel=1e-6)
    assert g_u == pytest.approx(2 * g_0, rel=1e-6)
