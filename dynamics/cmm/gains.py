"""The gain rules of seed 000 section 5 on the CMM model (the table of ``stiffplan tune cmm``).

Per joint, at its system's open-loop test pose:
- omega_n [rad/s]: the natural frequency of Eq. 12 of the mode that dominates the joint (section
  4.2: tilt and CRO the first, lift and HRO the second; cmm.toml [identified] dominant_mode);
- K_qa [rad/s per unit command]: the mean of the extending and retracting joint velocity gains
  (dynamics.cmm.mechanics.velocity_gains; ASSUMPTION: the seed's identified K_qa is one number
  from steps both ways);
- delta_n: cmm.toml [identified] (ASSUMPTION, chosen to reproduce the seed's rule-of-thumb gains);
- the rule of thumb KP = 2 delta_n omega_n / (3 K_qa) (section 5.1, dynamics.control.gains.
  kp_rule_of_thumb), beside the seed's 13, 18, 1.6, 15 mA/deg;
- the phase-lag design of Eq. 14 (tau = 2 / omega_n,min, KP = 1 / (5 K_qa tau)) extending and
  retracting at the seed's design frequencies (3.5 Hz lift/tilt, 3 Hz HRO), beside Table 2;
- Eq. 19's effective damping with Table 2's K_a, and the K_a that gives the seed's 0.5.
KP_des of Eq. 13 (dynamics.control.gains.kp_desired) is one number for all joints (3 mA/deg).

Commands are fractions of the rated current in the model; the table converts to the seed's
mA/deg, deg/s/mA and mA s^2/deg with u_max = 10 mA.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dynamics.cmm.description import JOINTS, CmmDescription
from dynamics.cmm.mechanics import joint_pair, velocity_gains, vibration_modes
from dynamics.control.gains import acceleration_gain, kp_desired, kp_rule_of_thumb, phase_lag_design

DEG = math.pi / 180.0


@dataclass(frozen=True)
class JointGains:
    """One row of the table (the seed's units: Hz, deg/s/mA, mA/deg, mA s^2/deg); ``seed_*`` the
    seed's printed values (section 5.1, Table 2)."""

    joint: str
    omega_n_hz: float
    damping: float
    k_qa_deg_s_ma: float
    kp_rule_ma_deg: float
    seed_kp_rule_ma_deg: float
    kp_p_eq14_ma_deg: float
    kp_n_eq14_ma_deg: float
    seed_kp_p_ma_deg: float
    seed_kp_n_ma_deg: float
    tau_s: float
    ka_eq19_ma_s2_deg: float
    seed_ka_ma_s2_deg: float
    damping_with_seed_ka: float


@dataclass(frozen=True)
class GainTable:
    """The rows in the order lift, tilt, CRO, HRO, Eq. 13's KP_des [mA/deg] beside the seed's 3, the
    valve's rated current [mA] and its pressure gain K_pg [bar/mA] (section 4.1)."""

    robot: str
    rows: tuple[JointGains, ...]
    kp_des_ma_deg: float
    rated_current_ma: float
    pressure_gain_bar_ma: float
    seed_kp_des_ma_deg: float = 3.0

    def row(self, joint: str) -> JointGains:
        return next(r for r in self.rows if r.joint == joint)


def joint_plant(desc: CmmDescription, joint: str) -> tuple[float, float, float, float]:
    """(omega_n [rad/s], delta_n, K_qa [rad/s per unit command] mean, omega_n,min [rad/s]) of a
    joint at its system's test pose (module doc)."""
    pair = joint_pair(desc, "lift-tilt" if joint in ("lift", "tilt") else "cro-hro")
    k = pair.joints.index(joint)
    modes = vibration_modes(pair, pair.pose)
    vg = velocity_gains(pair, pair.pose)
    w = float(modes.omega[int(desc.identified.dominant_mode[joint]) - 1])
    return w, desc.identified.damping[joint], 0.5 * float(vg.joint_out[k] + vg.joint_in[k]), float(modes.omega[0])


def gain_table(desc: CmmDescription) -> GainTable:
    """The gain rules for the four joints (module doc)."""
    u_max = desc.valve.rated_current_ma
    c = desc.control
    rows = []
    for j in JOINTS:
        pair = joint_pair(desc, "lift-tilt" if j in ("lift", "tilt") else "cro-hro")
        k = pair.joints.index(j)
        vg = velocity_gains(pair, pair.pose)
        w, dn, kqa, _ = joint_plant(desc, j)
        kp = float(kp_rule_of_thumb(dn, w, kqa))  # [1/rad] of the unit command
        w_design = 2 * math.pi * c.phase_lag_design_hz[j]
        kp_p, tau = phase_lag_design(w_design, float(vg.joint_out[k]))
        kp_n, _ = phase_lag_design(w_design, float(vg.joint_in[k]))
        ka = acceleration_gain(c.effective_damping, dn, kqa, w)  # [s^2/rad] of the unit command
        ka_seed = c.ka_ma_s2_deg[j] / u_max / DEG
        rows.append(JointGains(j, w / (2 * math.pi), dn, kqa / DEG / u_max, kp * DEG * u_max, c.kp_rule_ma_deg[j],
                               kp_p * DEG * u_max, kp_n * DEG * u_max, c.kp_p_ma_deg[j], c.kp_n_ma_deg[j], tau,
                               ka * DEG * u_max, c.ka_ma_s2_deg[j], dn + kqa * ka_seed * w / 2))
    return GainTable(desc.name, tuple(rows), kp_des_ma_deg(desc), u_max, pressure_gain_bar_ma(desc))


def kp_des_ma_deg(desc: CmmDescription, load_force: float = 0.0) -> float:
    """Seed 000 Eq. 13 [mA/deg] with cmm.toml's H and dy (ASSUMPTION: H the half-width of the band,
    see cmm.toml) on a CRO cylinder (F_L = 0: the horizontal CRO-HRO plane, Eq. 32)."""
    v = desc.valve
    dy = v.kp_des_accuracy_deg * DEG
    kp = kp_desired(v.kp_des_hysteresis_percent, dy, load_force, desc.hydraulic_cylinder("cro"),
                    desc.hydraulic_supply(), v.rated_current_ma)
    return float(kp * DEG)


def pressure_gain_bar_ma(desc: CmmDescription) -> float:
    """Seed 000 section 4.1: K_pg = (0.4 p_s) / (1.2 % u_max) [bar/mA] (467 bar/mA at 140 bar, 10 mA).
    The valve model reproduces it with a null leakage of 4.55 % (validate case seed000-pressure-gain);
    the CMM's simulated valve is critically centred without leakage (ASSUMPTION, cmm.toml)."""
    return 0.4 * desc.supply.pressure_pa / 1e5 / (0.012 * desc.valve.rated_current_ma)


def table_rows_json(table: GainTable) -> list[dict[str, float | str]]:
    """The rows as plain objects (``stiffplan tune --json``)."""
    from dataclasses import asdict
    return [{k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in asdict(r).items()}
            for r in table.rows]
