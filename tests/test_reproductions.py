"""The validation suite's cases (service.reproductions) as tests, and ``stiffplan validate``'s report.

Every reproduction of a seed's number is defined once, as a case of the registry; this module
runs each (the same definition ``stiffplan validate`` reports), so the thesis's tables, seed 001's
figures and the hydraulic closed forms are checked here and nowhere else.
"""
from __future__ import annotations

import json
import math

import pytest
from typer.testing import CliRunner

from service.cli import app
from service.reproductions import all_cases, run_case, select
from service.reproductions.case import Case, Outcome, Tolerance
from service.reproductions.report import CaseRecord, ValidationReport


@pytest.mark.parametrize("case", all_cases(), ids=lambda c: c.name)
def test_case_reproduces_its_seed(case):
    r = run_case(case)
    assert r.passed, r.summary()


def test_registry_covers_the_issue_sources():
    sources = " | ".join(c.source for c in all_cases())
    for s in ("thesis Table 2", "thesis Table 3", "thesis Table 4", "thesis Table 5", "thesis Table 6",
              "thesis Eq. 36", "thesis Fig. 18", "thesis Fig. 22", "thesis Fig. 23", "thesis Fig. 24",
              "Fig. 21", "seed 001 Fig. 10", "seed 001 Fig. 11", "seed 001 Fig. 12", "seed 001 Fig. 13",
              "seed 000", "seed 001 Table 3"):
        assert s in sources, s
    for c in all_cases():
        assert c.source.startswith(("thesis", "seed 000", "seed 001", "identification", "servovalve")), c.source
        assert c.unit and c.quantity and c.reference_note


def test_tolerance_kinds():
    assert Tolerance("rel", 0.1).admits(1.05, 1.0) and not Tolerance("rel", 0.1).admits(1.2, 1.0)
    assert Tolerance("abs", 0.5, "mm").admits(-0.4, 0.0) and not Tolerance("abs", 0.5).admits(0.6, 0.0)
    assert Tolerance("at_most", 0.0).admits(0.7, 0.7) and not Tolerance("at_most", 0.0).admits(0.71, 0.7)
    assert Tolerance("at_least", 1e-6, relative=True).admits(0.9999995, 1.0)
    assert not Tolerance("at_least", 1e-6, relative=True).admits(0.999998, 1.0)
    assert not Tolerance("rel", 1.0).admits(math.nan, 1.0)
    assert Tolerance("abs", 0.5, "mm").text() == "within +/- 0.5 mm"


def test_select_patterns():
    names = [c.name for c in select("thesis-table*")]
    assert names == ["thesis-table2-msa", "thesis-table3-vjm", "thesis-table4-msa-vs-vjm",
                     "thesis-table5-bearing-house", "thesis-table6-ujoint"]
    assert [c.name for c in select("fig13")] == ["seed001-fig13-noise"]


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def test_validate_writes_a_report_a_reviewer_can_read(tmp_path):
    out = tmp_path / "rep"
    r = run("validate", "--only", "thesis-t*", "--out", out, "--json")
    assert r.exit_code == 0, r.output
    printed = json.loads(r.stdout)  # the list of cases (issue 20 item 1), each as in report.json
    written = ValidationReport.model_validate_json((out / "report.json").read_text())
    assert isinstance(printed, list)
    assert [CaseRecord.model_validate(c) for c in printed] == written.cases
    assert [c.name for c in written.cases] == [c.name for c in select("thesis-t*")]
    assert written.success and written.passed == len(written.cases) and written.only == "thesis-t*"
    page = (out / "report.html").read_text()
    for c in written.cases:
        assert f'id="{c.name}"' in page and c.source in page
        assert c.reference is not None and c.value is not None
        assert set(printed[0]) >= {"name", "source", "quantity", "reference", "value", "tolerance", "passed"}
    assert "Table 2" in page and "9.751958551684694e+08" in page  # a printed entry beside its computed value
    assert written.versions["numpy"]


def test_validate_plot_beside_its_figure(tmp_path):
    r = run("validate", "--only", "identification-sine", "--out", tmp_path)
    assert r.exit_code == 0, r.output
    rep = ValidationReport.model_validate_json((tmp_path / "report.json").read_text())
    case, outside = rep.cases  # the substring matches both sine cases; only the first has a figure
    assert case.figure == "Figs 39-41" and case.plot == "identification-sine.png" and outside.plot is None
    assert (tmp_path / case.plot).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["identification-sine.png", "report.html", "report.json"]
    page = (tmp_path / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 1 and "Figs 39-41" in page
    assert rep.cases[0].source.startswith("identification")


def test_validate_no_matching_case_is_a_users_mistake(tmp_path):
    r = run("validate", "--only", "table99", "--out", tmp_path / "x")
    assert r.exit_code == 2
    assert "--only 'table99': no case matches" in r.output and "thesis-table2-msa" in r.output
    assert not (tmp_path / "x").exists()


def test_a_failing_case_gives_exit_3_and_the_report(tmp_path, monkeypatch):
    bad = Case("demo-fails", "seed 001 (test)", "a number", "m", "closed form", "one", Tolerance("abs", 0.1, "m"),
               lambda plot: Outcome(2.0, 1.0))
    boom = Case("demo-raises", "seed 001 (test)", "a number", "m", "closed form", "one", Tolerance("abs", 0.1, "m"),
                lambda plot: 1 / 0)
    monkeypatch.setattr("service.reproductions.all_cases", lambda: (bad, boom))
    r = run("validate", "--out", tmp_path, "--json")
    assert r.exit_code == 3, r.output
    rep = ValidationReport.model_validate_json((tmp_path / "report.json").read_text())
    assert not rep.success and rep.failed == 2
    assert [(c["name"], c["passed"]) for c in json.loads(r.stdout)] == [("demo-fails", False), ("demo-raises", False)]
    assert rep.cases[1].error.startswith("ZeroDivisionError") and rep.cases[1].value is None
    assert "FAIL" in (tmp_path / "report.html").read_text()
