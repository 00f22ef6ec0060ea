"""``stiffplan tune ROBOT``: the gain rules of seed 000 section 5 on a joint-controlled robot,
beside the seed's values (issue 20 item 2).

    stiffplan tune cmm [--json]

For each joint of the CMM (lift, tilt, CRO, HRO): the model's omega_n (Eq. 12, the dominant mode)
and K_qa, the damping delta_n (ASSUMPTION, cmm.toml), the rule of thumb KP = 2 delta_n omega_n /
(3 K_qa) beside the seed's 13, 18, 1.6, 15 mA/deg, Eq. 14's phase-lag KP_p / KP_n beside Table 2,
Eq. 19's K_a for the effective damping 0.5 and the damping Table 2's K_a gives; Eq. 13's KP_des.
``--json`` prints one object: ``robot``, ``kp_des_ma_deg``, ``seed_kp_des_ma_deg``,
``rated_current_ma``, ``pressure_gain_bar_ma`` (section 4.1's K_pg) and ``joints``
(one object per joint with the fields of dynamics.cmm.gains.JointGains). Exit 2 for a robot
that is not a CMM description (the message says which robots are).
"""
from __future__ import annotations

import json

import typer

ROBOT_HELP = "The robot: the built-in 'cmm' (seed 000's CMM/SCEE) or a TOML file in its format."
JSON_HELP = "Print the table as one JSON object instead of the text table."


def _table_text(t) -> str:
    head = (f"{'joint':<6}{'omega_n':>9}{'delta_n':>9}{'K_qa':>9}{'KP rule':>9}{'seed':>7}"
            f"{'Eq.14 KP_p/KP_n':>18}{'Table 2':>12}{'Eq.19 K_a':>11}{'Table 2':>9}")
    units = (f"{'':<6}{'[Hz]':>9}{'(ASSUM.)':>9}{'deg/s/mA':>9}{'mA/deg':>9}{'':>7}{'mA/deg':>18}"
             f"{'mA/deg':>12}{'mA s2/deg':>11}{'':>9}")
    lines = [f"gain rules of seed 000 section 5 for robot '{t.robot}' (at the open-loop test poses)", head, units]
    for r in t.rows:
        lines.append(f"{r.joint:<6}{r.omega_n_hz:>9.3g}{r.damping:>9.3g}{r.k_qa_deg_s_ma:>9.3g}"
                     f"{r.kp_rule_ma_deg:>9.3g}{r.seed_kp_rule_ma_deg:>7.3g}"
                     f"{f'{r.kp_p_eq14_ma_deg:.3g} / {r.kp_n_eq14_ma_deg:.3g}':>18}"
                     f"{f'{r.seed_kp_p_ma_deg:.3g} / {r.seed_kp_n_ma_deg:.3g}':>12}"
                     f"{r.ka_eq19_ma_s2_deg:>11.3g}{r.seed_ka_ma_s2_deg:>9.3g}")
    lines.append(f"KP_des (Eq. 13): {t.kp_des_ma_deg:.3g} mA/deg (seed: {t.seed_kp_des_ma_deg:g} mA/deg)")
    lines.append(f"servo valve: rated current {t.rated_current_ma:g} mA, pressure gain K_pg = 0.4 p_s / (1.2 % u_max) "
                 f"= {t.pressure_gain_bar_ma:.4g} bar/mA")
    lines.append("delta_n is an ASSUMPTION chosen to reproduce the seed's rule-of-thumb gains; omega_n and K_qa "
                 "come from the model (docs/validation.md)")
    return "\n".join(lines)


def register(app: typer.Typer) -> None:
    from service.cli_base import run

    @app.command()
    def tune(robot: str = typer.Argument(..., help=ROBOT_HELP),
             as_json: bool = typer.Option(False, "--json", help=JSON_HELP)) -> None:
        """Print seed 000's gain rules for a joint-controlled robot beside the seed's values."""
        def body() -> None:
            from dynamics.cmm.description import load_cmm
            from dynamics.cmm.gains import gain_table, table_rows_json
            from dynamics.description import BUILTIN, STEWART_BUILTIN, RobotDescriptionError
            if robot in BUILTIN or robot in STEWART_BUILTIN:
                raise RobotDescriptionError(f"robot '{robot}': not a joint-controlled CMM description; tune knows the "
                                            f"built-in 'cmm' (seed 000) or a TOML file in its format", source=robot)
            t = gain_table(load_cmm(robot))
            if as_json:
                print(json.dumps({"robot": t.robot, "kp_des_ma_deg": t.kp_des_ma_deg,
                                  "seed_kp_des_ma_deg": t.seed_kp_des_ma_deg, "rated_current_ma": t.rated_current_ma,
                                  "pressure_gain_bar_ma": t.pressure_gain_bar_ma, "joints": table_rows_json(t)}))
            else:
                print(_table_text(t))
        run(body, as_json=as_json)
