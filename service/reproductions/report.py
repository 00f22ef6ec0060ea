"""The validation report: report.json (its schema: :class:`ValidationReport`) and report.html,
the page an engineer sends a reviewer (issue 20 item 4): every case's source, quantity,
reference with its unit and origin, computed value, tolerance and verdict, the secondary checks,
and the plots under the seed's figure numbers (embedded, so the page stands alone; the same
PNGs are written beside it)."""
from __future__ import annotations

import base64
import html
import json
import math
import platform
from pathlib import Path

from pydantic import BaseModel, ConfigDict

from service.reproductions.case import CaseResult


class DetailRecord(BaseModel):
    """A secondary check (``passed`` null: shown for information)."""

    model_config = ConfigDict(extra="forbid")
    item: str
    reference: str
    value: str
    passed: bool | None


class CaseRecord(BaseModel):
    """One case of report.json; ``value`` and ``reference`` in ``unit`` (null if not computed)."""

    model_config = ConfigDict(extra="forbid")
    name: str
    source: str
    quantity: str
    unit: str
    reference: float | None
    reference_origin: str
    reference_note: str
    value: float | None
    tolerance: str
    tolerance_kind: str
    tolerance_amount: float
    passed: bool
    seconds: float
    figure: str | None
    plot: str | None
    note: str
    error: str | None
    details: list[DetailRecord]


class ValidationReport(BaseModel):
    """report.json: the counts, the package versions and every case (``stiffplan validate --json``
    prints only its ``cases``, :func:`cases_json`)."""

    model_config = ConfigDict(extra="forbid")
    success: bool
    passed: int
    failed: int
    seconds: float
    only: str | None
    versions: dict[str, str | None]
    python: str
    cases: list[CaseRecord]


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def plot_name(r: CaseResult) -> str | None:
    """File name of a case's PNG beside the report (None: no plot)."""
    return f"{r.case.name}.png" if r.outcome is not None and r.outcome.plot is not None else None


def build_report(results: tuple[CaseResult, ...], seconds: float, only: str | None) -> ValidationReport:
    """The report's model from the case results."""
    from dynamics.versions import package_versions
    cases = []
    for r in results:
        c, o = r.case, r.outcome
        cases.append(CaseRecord(
            name=c.name, source=c.source, quantity=c.quantity, unit=c.unit,
            reference=_num(r.reference), reference_origin=c.origin, reference_note=c.reference_note,
            value=_num(r.value), tolerance=c.tolerance.text(), tolerance_kind=c.tolerance.kind,
            tolerance_amount=c.tolerance.amount, passed=r.passed, seconds=round(r.seconds, 3), figure=c.figure,
            plot=plot_name(r), note=o.note if o else "", error=r.error,
            details=[DetailRecord(item=d.item, reference=d.reference, value=d.value, passed=d.passed)
                     for d in (o.details if o else ())]))
    n_pass = sum(r.passed for r in results)
    return ValidationReport(success=n_pass == len(results), passed=n_pass, failed=len(results) - n_pass,
                            seconds=round(seconds, 2), only=only, versions=package_versions(),
                            python=platform.python_version(), cases=cases)


def report_json(rep: ValidationReport) -> str:
    """report.json's text: the whole report."""
    return json.dumps(rep.model_dump(), indent=1) + "\n"


def cases_json(rep: ValidationReport) -> str:
    """What ``stiffplan validate --json`` prints (issue 20 item 1): the JSON array of the case
    objects, each as in report.json's ``cases``."""
    return json.dumps([c.model_dump() for c in rep.cases], indent=1) + "\n"


def _fmt(x: float | None, unit: str) -> str:
    if x is None:
        return "-"
    u = "" if unit in ("", "-") else f" {unit}"
    return f"{x:.6g}{u}"


_CSS = """
body { font-family: sans-serif; margin: 2em; max-width: 1400px; color: #111; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em 0; }
th, td { border: 1px solid #bbb; padding: 4px 8px; vertical-align: top; font-size: 13px; }
th { background: #eee; text-align: left; }
td.num { font-family: monospace; white-space: nowrap; }
.pass { color: #176317; font-weight: bold; }
.fail { color: #b00000; font-weight: bold; }
.info { color: #555; }
section { border-top: 1px solid #ccc; padding-top: 0.5em; margin-top: 1.5em; }
img { max-width: 100%; border: 1px solid #ddd; }
"""


def _verdict(p: bool | None) -> str:
    if p is None:
        return '<span class="info">info</span>'
    return '<span class="pass">pass</span>' if p else '<span class="fail">FAIL</span>'


def report_html(rep: ValidationReport, plots: dict[str, bytes]) -> str:
    """The self-contained HTML page (plots embedded as PNG data)."""
    e = html.escape
    rows = []
    for k, c in enumerate(rep.cases, 1):
        fig = f'<a href="#{e(c.name)}">{e(c.figure or "")}</a>' if c.plot else e(c.figure or "")
        rows.append(
            f"<tr><td>{k}</td><td><a href=\"#{e(c.name)}\">{e(c.name)}</a></td><td>{e(c.source)}</td>"
            f"<td>{e(c.quantity)}</td><td class=num>{e(_fmt(c.reference, c.unit))}</td>"
            f"<td>{e(c.reference_origin)}: {e(c.reference_note)}</td><td class=num>{e(_fmt(c.value, c.unit))}</td>"
            f"<td>{e(c.tolerance)}</td><td>{_verdict(c.passed)}</td><td>{fig}</td></tr>")
    sections = []
    for c in rep.cases:
        parts = [f'<section id="{e(c.name)}"><h3>{e(c.source)}: {e(c.name)} {_verdict(c.passed)}</h3>',
                 f"<p>{e(c.quantity)}: computed <b>{e(_fmt(c.value, c.unit))}</b>, reference "
                 f"<b>{e(_fmt(c.reference, c.unit))}</b> ({e(c.reference_origin)}: {e(c.reference_note)}), "
                 f"tolerance {e(c.tolerance)}; {c.seconds:.2f} s.</p>"]
        if c.note:
            parts.append(f"<p>{e(c.note)}</p>")
        if c.error:
            parts.append(f'<p class="fail">not computed: {e(c.error)}</p>')
        if c.details:
            parts.append("<table><tr><th>check</th><th>reference</th><th>computed</th><th>verdict</th></tr>")
            parts += [f"<tr><td>{e(d.item)}</td><td class=num>{e(d.reference)}</td><td class=num>{e(d.value)}</td>"
                      f"<td>{_verdict(d.passed)}</td></tr>" for d in c.details]
            parts.append("</table>")
        if c.plot and c.plot in plots:
            data = base64.b64encode(plots[c.plot]).decode("ascii")
            parts.append(f"<figure><img alt=\"{e(c.name)}\" src=\"data:image/png;base64,{data}\">"
                         f"<figcaption>Beside the seed's {e(c.figure or '')} (file {e(c.plot)})</figcaption></figure>")
        parts.append("</section>")
        sections.append("\n".join(parts))
    versions = ", ".join(f"{k} {v}" for k, v in rep.versions.items() if v)
    verdict = ("all cases passed" if rep.success else f"{rep.failed} of {len(rep.cases)} cases FAILED")
    head = (f"<h1>stiffplan validation report</h1><p><b>{len(rep.cases)} cases, {rep.passed} passed, "
            f"{rep.failed} failed</b> ({e(verdict)}); run time {rep.seconds:.1f} s"
            + (f"; cases matching --only {e(rep.only)}" if rep.only else "") + ".</p>"
            f"<p>Each row reproduces one number of a design document: the thesis (M. Li, Lappeenranta 2014), "
            f"seed 000 (Zhai et al., ITER divertor water hydraulics), seed 001 (Davliakos &amp; Papadopoulos, "
            f"electrohydraulic Stewart platform). The reference is printed in the seed, a closed form, or an "
            f"independent model, as its row says. SI units unless a row says otherwise.</p>"
            f"<p>Python {e(rep.python)}; {e(versions)}.</p>")
    table = ("<table><tr><th>#</th><th>case</th><th>source</th><th>quantity</th><th>reference</th>"
             "<th>origin of the reference</th><th>computed</th><th>tolerance</th><th>verdict</th><th>plot</th></tr>"
             + "\n".join(rows) + "</table>")
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>stiffplan validation report"
            f"</title><style>{_CSS}</style></head><body>\n{head}\n{table}\n" + "\n".join(sections)
            + "\n</body></html>\n")


def report_files(out_dir: Path, results: tuple[CaseResult, ...], rep: ValidationReport) -> dict[Path, bytes]:
    """Every file of the report (for service.writers.write_all): report.json, report.html and the PNGs."""
    plots: dict[str, bytes] = {}
    for r in results:
        name = plot_name(r)
        if name is not None and r.outcome is not None and r.outcome.plot is not None:
            plots[name] = r.outcome.plot
    files: dict[Path, bytes] = {out_dir / "report.json": report_json(rep).encode(),
                                out_dir / "report.html": report_html(rep, plots).encode()}
    files.update({out_dir / name: data for name, data in plots.items()})
    return files
