"""The HTML report of a plan (served at /v1/plans/{id}/report; ``stiffplan plan --report``).

One self-contained page (plots embedded as PNG data URIs, no scripts, no external resources):
links to the plan's files, the summary (the keys of ``stiffplan plan --json`` shown at the display's
units: mm, mm/s, deg, s, bar, the index's unit; yes / no / — for true / false / none), the
stiffness index along the path (thesis
Fig. 23), the joint trajectories (Fig. 24) and the leg lengths against their strokes, the limit
check of the sampled trajectory (position, speed and acceleration of every joint against the
robot description's limits), and the dynamic validation when the plan carries one.
"""
from __future__ import annotations

import base64
import html
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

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
img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}figure{margin:1em 0}h2{border-bottom:1px solid #ccc}
#downloads a{margin-right:1em}"""

# the favicon of the service's pages (an inline SVG: no request, no external resource)
FAVICON = ("<link rel='icon' href=\"data:image/svg+xml,%3Csvg xmlns='http://www.w3.org/2000/svg' viewBox='0 0 16 16'%3E"
           "%3Crect width='16' height='16' rx='3' fill='%23246'/%3E%3Cpath d='M3 12 L8 4 L13 12' stroke='%23fff' "
           "stroke-width='2' fill='none'/%3E%3C/svg%3E\">")

# SI field-name suffix -> (display unit, factor from SI): the summary's fields at the display's units
_UNITS: tuple[tuple[str, str, float], ...] = (
    ("_m3_s", "L/min", 6e4), ("_m_s", "mm/s", 1e3), ("_m", "mm", 1e3), ("_rad", "deg", 180.0 / math.pi),
    ("_pa", "bar", 1e-5), ("_s", "s", 1.0), ("_fraction", "%", 100.0))
_JOINT_UNIT = {"prismatic": (1e3, "mm"), "revolute": (180.0 / math.pi, "deg")}  # (factor from SI, unit)


def verification(result: PlanResult, robot: RobotDescription) -> VerificationResult | None:
    """The library's own limit check of the plan (planner.verify): the plan's when it carries
    one, else checked here against the description's limits."""
    v = getattr(result, "verification", None)
    if v is None and result.trajectory is not None:
        from planner.verify import verify_trajectory
        v = verify_trajectory(result.trajectory, robot.limits())
    return v


def plain(v: Any, factor: float = 1.0, unit: str = "") -> str:
    """A value as words for the page (HTML-escaped): yes / no for booleans, — for none (and NaN),
    numbers to 6 significant digits times ``factor`` with ``unit``, lists comma-separated
    ("none" when empty), a mapping as ``key: value`` pairs."""
    u = f" {unit}" if unit else ""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return f"{v * factor:.6g}{u}" if factor != 1.0 or isinstance(v, float) else f"{v}{u}"
    if isinstance(v, (list, tuple)):
        return ", ".join(plain(x, factor, unit) for x in v) if v else "none"
    if isinstance(v, Mapping):
        return "; ".join(f"{html.escape(str(k))}: {plain(x)}" for k, x in v.items()) if v else "none"
    return html.escape(str(v))


def display_field(key: str, value: Any) -> tuple[str, str]:
    """(label, value as shown) of a field named by its SI unit suffix (``duration_s`` ->
    ("duration", "12.5 s"), ``feed_m_s`` -> mm/s, ``*_m`` -> mm, ``*_rad`` -> deg, ``*_pa`` -> bar)."""
    for suffix, unit, factor in _UNITS:
        if key.endswith(suffix) and len(key) > len(suffix):
            return key[: -len(suffix)].replace("_", " "), plain(value, factor, unit)
    return key.replace("_", " "), plain(value)


def summary_rows(summary: Mapping[str, Any], robot: RobotDescription) -> list[tuple[str, str]]:
    """The summary's fields as (label, value) at the display's units: the anchor's joints in mm
    (prismatic) or deg (revolute) by the robot's joint types, the index in its own unit, the
    validation's figures one row each."""
    rows = []
    for k, v in summary.items():
        if k == "anchor_joints" and isinstance(v, Sequence):
            rows.append(("anchor joints", ", ".join(
                f"{html.escape(jt.name)} {plain(q, *_JOINT_UNIT[jt.type])}" for jt, q in zip(robot.serial.joints, v))))
        elif k in ("index_min", "index_mean"):
            rows.append((k.replace("_", " "), plain(v, 1.0, str(summary.get("index_unit", "")))))
        elif k == "validation" and isinstance(v, Mapping):
            rows += [(f"validation: {lab}", val) for lab, val in (display_field(kk, vv) for kk, vv in v.items())]
        else:
            rows.append(display_field(k, v))
    return rows


def _downloads(links: Mapping[str, str]) -> str:
    return ("<p id='downloads'>Download: " + " ".join(
        f"<a href='{html.escape(href)}' data-artefact='{html.escape(href)}' download>{html.escape(label)}</a>"
        for label, href in links.items()) + "</p>") if links else ""


def _img(data: bytes, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(data).decode()}">'


def service_links(plot_names: Sequence[str]) -> dict[str, str]:
    """The report's download links in the service, relative to ``/v1/plans/{id}/report``."""
    return {"trajectory CSV": "trajectory", "metadata JSON": "metadata",
            **{f"{n} (PNG)": f"plots/{n}.png" for n in plot_names}}


def render_report(artefacts: PlanArtefacts, plots: Mapping[str, bytes] | None = None, title: str | None = None,
                  links: Mapping[str, str] | None = None) -> str:
    """HTML page of one plan from its PlanArtefacts (``plots``: already rendered PNGs, name ->
    bytes; rendered here when None). ``links``: label -> href of the plan's files (relative to the
    report); None: the service's (:func:`service_links`)."""
    plots = dict(artefacts.render_plots() if plots is None else plots)
    links = service_links(list(plots)) if links is None else links
    res, robot = artefacts.result, artefacts.robot
    summary = artefacts.summary.model_dump(mode="json")
    e = html.escape
    title = title or f"stiffplan plan: {res.path.source or 'path'} on {res.robot}"
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{e(title)}</title>"
             f"{FAVICON}<style>{_CSS}</style></head><body>", f"<h1>{e(title)}</h1>",
             f"<p id='message'>{e(str(res.message))}</p>", _downloads(links), "<h2>Summary</h2><table id='summary'>"]
    for label, shown in summary_rows(summary, robot):
        parts.append(f"<tr><td class='k'>{e(label)}</td><td>{shown}</td></tr>")
    parts.append("</table>")
    parts.append("<h2>Stiffness index along the path</h2>")
    iu = e(str(summary.get("index_unit", "")))
    parts.append(f"<p>index <b>{e(str(summary.get('index', '')))}</b>: min {res.index_min:.6g} {iu}, "
                 f"mean {res.index_mean:.6g} {iu} over {res.path.n} waypoints (anchor waypoint {res.anchor_index}); "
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
        d = validation.to_dict() if hasattr(validation, "to_dict") else validation
        parts.append("<h2>Validation (simulation)</h2><table id='validation'>" + "".join(
            f"<tr><td class='k'>{e(lab)}</td><td>{val}</td></tr>"
            for lab, val in (display_field(k, x) for k, x in dict(d).items())) + "</table>")
    parts.append("</body></html>")
    return "\n".join(parts)
