"""The HTML report of a plan (served at /v1/plans/{id}/report; ``stiffplan plan --report``).

One self-contained page (plots embedded as PNG data URIs, no scripts, no external resources):
the summary (the keys of ``stiffplan plan --json``), the stiffness index along the path (thesis
Fig. 23), the joint trajectories (Fig. 24) and the leg lengths against their strokes, the limit
check of the sampled trajectory (position, speed and acceleration of every joint against the
robot description's limits), and the dynamic validation when the plan carries one.
"""
from __future__ import annotations

import base64
import html
import json
from typing import Mapping, Optional

import numpy as np

PLOT_TITLES = {
    "index_along_path": "Stiffness index along the path (cf. thesis Fig. 23)",
    "joint_trajectories": "Joint trajectories (cf. thesis Fig. 24)",
    "leg_lengths": "Leg lengths against their strokes",
    "joint_speeds": "Joint speeds against their limits",
}

_CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f3f3f3}td.k{text-align:left;font-family:monospace}.ok{color:#060}.bad{color:#b00;font-weight:bold}
img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}figure{margin:1em 0}h2{border-bottom:1px solid #ccc}"""


def limit_check(result, robot) -> list[dict]:
    """Per joint of the full vector: the range used, the peak |speed| and |acceleration| of the
    sampled trajectory as a fraction of the description's limits (``robot.limits()``)."""
    lim = robot.limits()
    tr = result.trajectory
    rows = []
    for k, name in enumerate(lim.names):
        q = tr.q[:, k]
        pos_ok = bool(q.min() >= lim.lower[k] - 1e-9 and q.max() <= lim.upper[k] + 1e-9)
        v = float(np.max(np.abs(tr.qd[:, k])) / lim.velocity[k]) if np.isfinite(lim.velocity[k]) else 0.0
        a = float(np.max(np.abs(tr.qdd[:, k])) / lim.acceleration[k]) if np.isfinite(lim.acceleration[k]) else 0.0
        rows.append({"joint": name, "min": float(q.min()), "max": float(q.max()), "lower": float(lim.lower[k]),
                     "upper": float(lim.upper[k]), "position_ok": pos_ok, "speed_fraction": v,
                     "acceleration_fraction": a})
    return rows


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return html.escape(str(v))


def _img(data: bytes, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(data).decode()}">'


def render_report(artefacts, plots: Optional[Mapping[str, bytes]] = None, title: str | None = None) -> str:
    """HTML page of one plan from its PlanArtefacts (``plots``: already rendered PNGs, name ->
    bytes; rendered here when None)."""
    plots = dict(artefacts.render_plots() if plots is None else plots)
    res, robot = artefacts.result, artefacts.robot
    summary = artefacts.summary.model_dump(mode="json")
    e = html.escape
    title = title or f"stiffplan plan: {res.path.source or 'path'} on {res.robot}"
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{e(title)}</title>"
             f"<style>{_CSS}</style></head><body>", f"<h1>{e(title)}</h1>",
             f"<p id='message'>{e(str(res.message))}</p>", "<h2>Summary</h2><table id='summary'>"]
    for k, v in summary.items():
        parts.append(f"<tr><td class='k'>{e(k)}</td><td>{_fmt(v)}</td></tr>")
    parts.append("</table>")
    s = res.settings
    parts.append("<h2>Stiffness index along the path</h2>")
    parts.append(f"<p>index <b>{e(s.index)}</b>: min {res.index_min:.6g}, mean {res.index_mean:.6g} over "
                 f"{res.path.n} waypoints (anchor waypoint {res.anchor_index}); seed {res.seed}.</p>")
    order = [n for n in PLOT_TITLES if n in plots] + [n for n in plots if n not in PLOT_TITLES]
    for name in order:
        parts.append(f"<figure class='plot' id='plot-{e(name)}'>{_img(plots[name], name)}"
                     f"<figcaption>{e(PLOT_TITLES.get(name, name))}</figcaption></figure>")
    if res.trajectory is not None:
        parts.append("<h2>Limit check</h2><p>Sampled trajectory against the robot description's limits "
                     f"(period {s.dt * 1e3:g} ms; 100 % = the limit).</p><table id='limits'><tr><th>joint</th>"
                     "<th>min</th><th>max</th><th>lower</th><th>upper</th><th>position</th><th>peak speed</th>"
                     "<th>peak acceleration</th></tr>")
        for r in limit_check(res, robot):
            ok = r["position_ok"]
            cls = lambda f: "ok" if f <= 1.0 + 1e-6 else "bad"  # noqa: E731
            parts.append(
                f"<tr><td class='k'>{e(r['joint'])}</td><td>{r['min']:.6g}</td><td>{r['max']:.6g}</td>"
                f"<td>{r['lower']:.6g}</td><td>{r['upper']:.6g}</td>"
                f"<td class='{'ok' if ok else 'bad'}'>{'within' if ok else 'OUTSIDE'}</td>"
                f"<td class='{cls(r['speed_fraction'])}'>{r['speed_fraction'] * 100:.1f} %</td>"
                f"<td class='{cls(r['acceleration_fraction'])}'>{r['acceleration_fraction'] * 100:.1f} %</td></tr>")
        parts.append("</table>")
    validation = getattr(artefacts, "validation", None)
    if validation is not None:
        parts.append("<h2>Validation (simulation)</h2><pre id='validation'>")
        v = validation.model_dump(mode="json") if hasattr(validation, "model_dump") else validation
        parts.append(e(json.dumps(v, indent=1, default=str)))
        parts.append("</pre>")
    parts.append("</body></html>")
    return "\n".join(parts)
