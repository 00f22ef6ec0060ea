"""Hydraulic components against hand calculations and closed forms (issue 8, item 1)."""
import math

import numpy as np
import pytest

from dynamics.description import load_robot
from dynamics.hydraulics import (Friction, HydraulicCylinder, ServoValve, Supply, cavitation, chamber_compliances, edge_openings,
                                 chamber_volumes, effective_bulk_moduli, fluid_volumes, piston_force, pressure_rates, signed_sqrt, valve_flows)
from stiffness.limb import cylinder_stiffness

from service.reproductions.hydraulics import DPN, PS, PT, QN  # seed 000's valve rating and supply: one definition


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
