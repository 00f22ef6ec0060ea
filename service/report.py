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
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from dynamics.description import RobotDescription
    from planner.result import PlanResult
    from planner.verify import VerificationResult
    from service.artefacts import PlanArtefacts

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


def verification(result: PlanResult, robot: RobotDescription) -> VerificationResult | None:
    """The library's own limit check of the plan (planner.verify): the plan's when it carries
    one, else checked here against the description's limits."""
    v = getattr(result, "verification", None)
    if v is None and result.trajectory is not None:
        from planner.verify import verify_trajectory
        v = verify_trajectory(result.trajectory, robot.limits())
    return v


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return html.escape(str(v))


def _img(data: bytes, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(data).decode()}">'


def render_report(artefacts: PlanArtefacts, plots: Mapping[str, bytes] | None = None, title: str | None = None) -> str:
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
    parts.append("<h2>Stiffness index along the path</h2>")
    parts.append(f"<p>index <b>{e(str(summary.get('index', '')))}</b>: min {res.index_min:.6g}, "
                 f"mean {res.index_mean:.6g} over {res.path.n} waypoints (anchor waypoint {res.anchor_index}); "
                 f"seed {res.seed}.</p>")
    order = [n for n in PLOT_TITLES if n in plots] + [n for n in plots if n not in PLOT_TITLES]
    for name in order:
        parts.append(f"<figure class='plot' id='plot-{e(name)}'>{_img(plots[name], name)}"
                     f"<figcaption>{e(PLOT_TITLES.get(name, name))}</figcaption></figure>")
    v = verification(res, robot)
    if v is not None:
        parts.append(f"<h2>Limit check</h2><p id='limit-message' class='{'ok' if v.success else 'bad'}'>"
                     f"{e(str(v.message))}</p><p>Peak of every sample against the robot description's limits "
                     f"({v.n_samples} samples at {v.dt * 1e3:g} ms; 100 % = the limit; planner.verify).</p>"
                     "<table id='limits'><tr><th>joint</th>" + "".join(f"<th>{e(k)}</th>" for k in v.checked
                                                                       if k != "feed") + "</tr>")
        for n, name in enumerate(v.names):
            cells = []
            for k in v.checked:
                if k == "feed":
                    continue
                r = float(v.peak(k)[n])
                cls = "ok" if not np.isfinite(r) or r <= 1.0 + 1e-3 else "bad"
                cells.append(f"<td class='{cls}'>{r * 100:.1f} %</td>" if np.isfinite(r) else "<td>-</td>")
            parts.append(f"<tr><td class='k'>{e(name)}</td>{''.join(cells)}</tr>")
        parts.append("</table>")
        if "feed" in v.checked and np.isfinite(v.peak_feed):
            parts.append(f"<p>tool speed against the feed: peak {v.peak_feed * 100:.1f} %</p>")
        if v.violations:
            parts.append("<ul id='violations'>" + "".join(f"<li>{e(x.describe())}</li>" for x in v.violations)
                         + "</ul>")
    validation = getattr(artefacts, "validation", None)
    if validation is not None:
        parts.append("<h2>Validation (simulation)</h2><pre id='validation'>")
        v = validation.to_dict() if hasattr(validation, "to_dict") else validation
        parts.append(e(json.dumps(v, indent=1, default=str)))
        parts.append("</pre>")
    parts.append("</body></html>")
    return "\n".join(parts)
