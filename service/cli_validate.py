"""``stiffplan validate [--only PATTERN] [--out DIR] [--json]``: run the validation suite (issue 20
item 1), every reproduction of a seed's table, figure or equation (service.reproductions), and
write DIR/report.html, DIR/report.json and the plots (DIR/<case>.png) all or none. Exit status 0
when every case passes, 3 when one fails (the report is written), 2 for a user's mistake."""
from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add the validate command to the CLI."""

    from service.cli_base import JsonCommand

    @app.command("validate", cls=JsonCommand)
    def validate(
        only: str = typer.Option(None, "--only", metavar="PATTERN",
                                 help="Run only the cases whose name matches: a shell pattern (thesis-table*) "
                                      "or a part of the name (fig1)."),
        out_dir: Path = typer.Option(None, "--out", metavar="DIR",
                                     help="Write DIR/report.html, DIR/report.json and the plots DIR/<case>.png."),
        as_json: bool = typer.Option(False, "--json",
                                     help="Print the cases as a JSON array of objects (name, source, quantity, "
                                          "reference, value, tolerance, passed, ...); the counts and package "
                                          "versions are in DIR/report.json."),
    ) -> None:
        """Run every reproduction of the seeds' numbers (thesis Tables 2-6, Eq. 36, Figs 18 and
        22-24, the planner against the thesis's DE, the hydraulic closed forms, seed 001's Table 2
        and Figs 10-13) and report each against its reference and tolerance."""
        from service.cli_base import run
        passed = run(lambda: _go(only, out_dir, as_json), as_json=as_json)
        if not passed:
            from service.errors import EXIT_VALIDATION
            raise typer.Exit(EXIT_VALIDATION)


def _go(only: str | None, out_dir: Path | None, as_json: bool) -> bool:
    import time

    from rich.console import Console
    from rich.text import Text

    from service.reproductions import CaseResult, run_cases, select
    from service.reproductions.report import build_report, cases_json, report_files
    from service.writers import check_directory_target, check_targets, write_all
    if out_dir is not None:
        check_directory_target("--out", out_dir)
        check_targets({"--out (report.json)": out_dir / "report.json", "--out (report.html)": out_dir / "report.html"})
    cases = select(only)
    out = Console(stderr=as_json, highlight=False, soft_wrap=True)

    def progress(i: int, n: int, r: CaseResult) -> None:
        mark = "pass" if r.passed else "FAIL"
        out.print(Text(f"[{i}/{n}] {mark} {r.summary()} ({r.seconds:.1f} s)"))

    t0 = time.perf_counter()
    results = run_cases(cases, plots=out_dir is not None, progress=progress)
    rep = build_report(results, time.perf_counter() - t0, only)
    if out_dir is not None:
        write_all(report_files(out_dir, results, rep))
    if as_json:
        print(cases_json(rep), end="")
    else:
        where = f"; report in {out_dir / 'report.html'}" if out_dir is not None else ""
        out.print(Text(f"{rep.passed} of {len(results)} cases passed in {rep.seconds:.1f} s{where}"))
    return rep.success
