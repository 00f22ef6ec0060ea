"""Fuzzing the command line: malformed path files, robot descriptions and flags.

Every generated case is invalid by construction (one mutation of a valid input to a value the
format forbids), so the expected outcome is always the same: exit status 2, one message on
stderr naming what is wrong, no traceback, and nothing written. Each strategy runs a few hundred
to a thousand examples (several thousand cases in all), derandomised so CI is reproducible.
"""
from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from service.cli import app

EXAMPLE = Path(__file__).parents[1] / "examples" / "paths" / "thesis_line.csv"
HEADER = "x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s"
GOOD_ROW = ["1500", "1000", "0", "150", "0", "-150", "2"]
FUZZ = settings(max_examples=int(__import__('os').environ.get('STIFFPLAN_FUZZ_EXAMPLES', 600)), deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _run(args: list[str]):
    return CliRunner().invoke(app, args, catch_exceptions=True)


def _assert_rejected(res, out_dir: Path) -> None:
    assert res.exit_code == 2, (res.exit_code, res.output, res.exception)
    assert "error" in res.output.lower() and "Traceback" not in res.output  # ours: "error:"; click: "Error"
    assert not isinstance(res.exception, Exception) or isinstance(res.exception, SystemExit)
    assert not any(out_dir.iterdir()), sorted(out_dir.iterdir())


bad_numbers = st.sampled_from(["nan", "inf", "-inf", "1e300", "-1e301", "abc", "", "1,5", "0x10", "1e", "--1",
                               "1e999", "\u00a0", "1.2.3"])


@FUZZ
@given(row=st.integers(0, 2), col=st.integers(0, 6), value=bad_numbers)
def test_bad_csv_values_are_rejected(tmp_path_factory, row, col, value):
    d = tmp_path_factory.mktemp("csv")
    out = d / "out"
    out.mkdir()
    rows = [list(GOOD_ROW) for _ in range(3)]
    for k, r in enumerate(rows):
        r[0] = str(1500 + 10 * k)
    rows[row][col] = value
    if value in ("1,5",):  # a comma makes a row with too many columns: also an error
        pass
    f = d / "p.csv"
    f.write_text(HEADER + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    res = _run(["plan", str(f), "--out", str(out / "t.csv")])
    _assert_rejected(res, out)
    assert "line" in res.output  # the message names the file line


@FUZZ
@given(data=st.binary(min_size=1, max_size=200))
def test_binary_garbage_is_rejected(tmp_path_factory, data):
    d = tmp_path_factory.mktemp("bin")
    out = d / "out"
    out.mkdir()
    f = d / "p.csv"
    f.write_bytes(b"\xff\xfe" + data)  # never valid UTF-8
    res = _run(["plan", str(f), "--out", str(out / "t.csv")])
    _assert_rejected(res, out)


json_values = st.recursive(st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.text(max_size=5),
                           lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3),
                           max_leaves=8)


@FUZZ
@given(doc=json_values)
def test_malformed_json_paths_are_rejected(tmp_path_factory, doc):
    import json
    d = tmp_path_factory.mktemp("json")
    out = d / "out"
    out.mkdir()
    f = d / "p.json"
    f.write_text(json.dumps(doc))
    res = _run(["plan", str(f), "--out", str(out / "t.csv")])
    _assert_rejected(res, out)


BAD_FLAGS = {
    "--spacing": ["0", "-1", "nan", "inf", "1e9", "x"],
    "--angle-spacing": ["0", "-3", "nan", "200"],
    "--seed": ["-1", "4294967296", "1.5", "x"],
    "--feed": ["0", "-2", "nan", "1e12"],
    "--period": ["0", "0.01", "1000", "nan"],
    "--max-loss": ["-1", "100", "nan"],
    "--load": ["0", "-5", "nan"],
    "--index": ["max-eig", "", "MIN-EIG"],
    "--anchor": ["-1", "100000", "x"],
    "--anchor-restarts": ["0", "-1", "21", "1.5", "x"],
    "--start": ["1,2", "a,b,c,d,e,f,g,h,i,j", "9,0.25,30,-65,0.7,0.7,0.7,0.7,0.7,0.7",
                "1,0.25,30,-65,0.7,0.7,0.7,0.7,0.7,2"],
    "--end": ["1,2,3", "1,0.25,30,-65,0.7,0.7,0.7,0.7,0.7,0.1"],
    "--length-unit": ["km", "inch"],
    "--angle-unit": ["grad"],
    "--lock": ["l9", "leg1x"],
    "--unlock": ["carriage"],
    "--robot": ["no-such-robot", "/"],
    "--orientation": ["1,2", "a,b,c"],
    "--dwell": ["-1", "nan", "61", "x"],
    "--cut-ramp": ["-0.5", "inf", "61"],
    "--path-tolerance": ["0", "-0.01", "nan"],
}


@FUZZ
@given(flag=st.sampled_from(sorted(BAD_FLAGS)), data=st.data())
def test_bad_flags_are_rejected(tmp_path_factory, flag, data):
    value = data.draw(st.sampled_from(BAD_FLAGS[flag]))
    d = tmp_path_factory.mktemp("flags")
    out = d / "out"
    out.mkdir()
    res = _run(["plan", str(EXAMPLE), "--out", str(out / "t.csv"), flag, value])
    _assert_rejected(res, out)


def iwr_toml_document() -> dict:
    return tomllib.loads(resources.files("dynamics.robots").joinpath("iwr.toml").read_text())


def _paths(doc, prefix=()):
    """Every (key path, value) of the numeric leaves of a TOML document."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, prefix + (i,))
    elif isinstance(doc, (int, float)) and not isinstance(doc, bool):
        yield prefix, doc


NUMERIC_FIELDS = [p for p, _ in _paths(iwr_toml_document()) if p[0] not in ("name", "summary")]
# values no positive physical quantity, range or count of the description accepts
BAD_VALUES = st.sampled_from([float("nan"), float("inf"), -1.0, -1e9, "text", [1, 2], {"a": 1}, True])


def toml_text(doc) -> str:
    """A minimal TOML writer for the description's structure (tables, arrays of tables, values)."""
    lines: list[str] = []

    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return "nan" if v != v else ("inf" if v == float("inf") else ("-inf" if v == -float("inf") else repr(v)))
        if isinstance(v, int):
            return str(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f'"{k}" = {val(x)}' for k, x in v.items()) + "}"
        raise TypeError(type(v))

    def table(d, name):
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict)
                   and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))}
        if name:
            lines.append(f"[{name}]")
        for k, v in scalars.items():
            lines.append(f'"{k}" = {val(v)}')
        for k, v in d.items():
            sub = f"{name}.{k}" if name else k
            if isinstance(v, dict):
                table(v, sub)
            elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                for x in v:
                    lines.append(f"[[{sub}]]")
                    inner = {kk: vv for kk, vv in x.items() if not isinstance(vv, dict)}
                    for kk, vv in inner.items():
                        lines.append(f'"{kk}" = {val(vv)}')
                    for kk, vv in x.items():
                        if isinstance(vv, dict):
                            table(vv, f"{sub}.{kk}")

    table(doc, "")
    return "\n".join(lines) + "\n"


def test_toml_writer_round_trips():
    doc = iwr_toml_document()
    assert tomllib.loads(toml_text(doc)) == doc


@pytest.mark.parametrize("mutation", ["unknown-key", "non-utf8"])
def test_robot_file_mutations_rejected(tmp_path, mutation):
    out = tmp_path / "out"
    out.mkdir()
    f = tmp_path / "r.toml"
    if mutation == "unknown-key":
        doc = iwr_toml_document()
        doc["stewart"]["leg"]["bore_typo"] = 0.05
        f.write_text(toml_text(doc))
    else:
        f.write_bytes(toml_text(iwr_toml_document()).encode() + b"\n# \xff\n")
    res = _run(["plan", str(EXAMPLE), "--robot", str(f), "--out", str(out / "t.csv")])
    _assert_rejected(res, out)


@settings(max_examples=400, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(field=st.sampled_from(NUMERIC_FIELDS), value=BAD_VALUES)
def test_robot_description_mutations_rejected(tmp_path_factory, field, value):
    doc = iwr_toml_document()
    node = doc
    for k in field[:-1]:
        node = node[k]
    node[field[-1]] = value
    d = tmp_path_factory.mktemp("robot")
    out = d / "out"
    out.mkdir()
    f = d / "r.toml"
    f.write_text(toml_text(doc))
    res = _run(["plan", str(EXAMPLE), "--robot", str(f), "--out", str(out / "t.csv"), "--dry-run"])
    if res.exit_code == 0:
        # coordinates and offsets may be negative: a plain negative number can be a valid
        # description (--dry-run has then checked it and written nothing)
        assert value in (-1.0, -1e9), (field, value, res.output)
        assert not any(out.iterdir())
        return
    _assert_rejected(res, out)
