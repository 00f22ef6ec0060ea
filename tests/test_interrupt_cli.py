"""Ctrl-C (SIGINT) and SIGTERM sent to ``python -m service.cli`` at several moments of a command
(issue 15, item 3): exit status 130 / 143, the one line "interrupted; nothing written", no file
created or changed (an existing output stays byte for byte), no ``.stiffplan-*`` directory left.

The moments are events of the process, not delays: a log line of ``--verbose`` (the plan job
starting, the planner being built, the plan finished and about to be written), or the writer's
temporary directory appearing beside the output (the trajectory CSV being written into it).
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
LINE = ROOT / "examples" / "paths" / "thesis_line.csv"  # 200 mm at 2 mm/s: a 35 MB trajectory CSV
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "STIFFPLAN_CACHE_DIR": "off", "MPLBACKEND": "Agg"}


def _tree(d: Path) -> dict[str, bytes | None]:
    """Every entry under d (hidden ones too), files with their bytes."""
    return {str(p.relative_to(d)): (p.read_bytes() if p.is_file() else None) for p in sorted(d.rglob("*"))}


def interrupt_at(args: list[str], sig: int, when: Callable[[list[str]], bool], timeout: float = 90.0):
    """Run the command, send ``sig`` once ``when(stderr lines so far)`` holds; (sent, rc, out, err)."""
    proc = subprocess.Popen([sys.executable, "-m", "service.cli", *args], cwd=str(ROOT), env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    out: list[str] = []
    readers = [threading.Thread(target=lambda: lines.extend(iter(proc.stderr.readline, "")), daemon=True),
               threading.Thread(target=lambda: out.append(proc.stdout.read()), daemon=True)]
    for r in readers:
        r.start()
    sent = False
    t_end = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < t_end:
        if when(lines):
            proc.send_signal(sig)
            sent = True
            break
        time.sleep(0.002)
    try:
        proc.wait(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
    for r in readers:
        r.join(5)
    return sent, proc.returncode, "".join(out), "".join(lines)


def logged(text: str, delay: float = 0.0) -> Callable[[list[str]], bool]:
    seen: list[float] = []

    def when(lines: list[str]) -> bool:
        if not seen and any(text in ln for ln in lines):
            seen.append(time.monotonic())
        return bool(seen) and time.monotonic() - seen[0] >= delay
    return when


def temp_dir_in(d: Path) -> Callable[[list[str]], bool]:
    return lambda lines: any(p.name.startswith(".stiffplan-") for p in d.iterdir())


@pytest.fixture
def out_dir(tmp_path) -> Path:
    """An output directory holding the previous run's outputs (they must survive byte for byte)."""
    (tmp_path / "t.csv").write_text("t_s,segment\n0,0\n")
    (tmp_path / "t.json").write_text('{"previous": true}\n')
    return tmp_path


# What CasADi's native code prints itself when the signal lands inside it (C++ std::cerr, not
# stiffplan's): IPOPT's warning, and CVODES's right-hand side "failed" with SUNDIALS' report and the
# integrator's inputs. Whether the signal lands there depends on timing, so these lines may or may
# not precede the command's own line (docs/cli.md: Ctrl-C).
CASADI_LINES = ('WARNING("KeyboardInterruptException")', "At t = ", "Function ", "Input ", "CasADi - ")
CASADI_FAILED = re.compile(r"^[a-zA-Z_]+ failed: KeyboardInterrupt$")  # CVODES' rhs, psetup, jtimes ...


def _own_lines(err: str) -> list[str]:
    """stderr without CasADi's own lines (and the indented continuations of its reports)."""
    lines, in_casadi = [], False
    for ln in err.splitlines():
        if ln.startswith(CASADI_LINES) or CASADI_FAILED.match(ln):
            in_casadi = True
            continue
        if in_casadi and ln[:1] in (" ", "\t", "["):  # the report's arrays run over several lines
            continue
        in_casadi = False
        lines.append(ln)
    return lines


def _check(out_dir: Path, before: dict, sent: bool, rc: int, out: str, err: str, sig: int) -> None:
    assert sent, f"the command ended before the signal (rc {rc}): {err[-2000:]}"
    assert rc == 128 + sig, err[-3000:]
    assert err.splitlines()[-1] == "interrupted; nothing written", err[-3000:]
    own = "\n".join(_own_lines(err))
    assert "Traceback" not in err and "KeyboardInterrupt" not in own and out == "", err[-3000:]
    assert _tree(out_dir) == before  # nothing created or changed, no .stiffplan-* directory


@pytest.mark.parametrize("sig,event,delay", [
    (signal.SIGINT, "plan job:", 0.0),  # the request checked, planning starts (the planner is built)
    (signal.SIGTERM, "planner cache miss", 0.6),  # inside the planning (graph, anchor DE and IPOPT, sweep)
])
def test_plan_interrupted_while_planning(out_dir, sig, event, delay):
    before = _tree(out_dir)
    sent, rc, out, err = interrupt_at(["plan", str(LINE), "--out", str(out_dir / "t.csv"), "--verbose"], sig,
                                      logged(event, delay))
    _check(out_dir, before, sent, rc, out, err, sig)


def test_plan_interrupted_while_writing(out_dir, sig=signal.SIGINT):
    """The signal as soon as the writer's temporary directory appears beside t.csv (the trajectory
    CSV is being written into it): before the fix 3 of 10 such runs left it behind. (SIGTERM in a
    write: tests/test_interrupt.py, in this process.)"""
    before = _tree(out_dir)
    sent, rc, out, err = interrupt_at(["plan", str(LINE), "--out", str(out_dir / "t.csv"), "--spacing", "20"], sig,
                                      temp_dir_in(out_dir))
    _check(out_dir, before, sent, rc, out, err, sig)
    assert err == "interrupted; nothing written\n"  # the one line, nothing else (no blank line)


@pytest.fixture(scope="module")
def trajectory(tmp_path_factory) -> Path:
    """The IWR held at home for 120 s (segments approach, path, retreat): its closed-loop
    simulation with CVODES takes over 2 minutes, so a signal 4.5 s after the start lands in it."""
    from dynamics.description import load_robot
    rb = load_robot("iwr")
    names = rb.full_joint_names
    units = ["m" if j.type == "prismatic" else "rad" for j in rb.serial.joints] + ["m"] * 6
    K = 60_000
    k = np.arange(K)
    seg = np.where(k < 1000, 0, np.where(k < K - 1000, 1, 2))
    s = np.where(seg == 1, 1e-7 * (k - 1000), np.nan)
    data = np.column_stack([k * 0.002, seg, s, np.tile(rb.home, (K, 1)), np.zeros((K, len(names)))])
    p = tmp_path_factory.mktemp("traj") / "hold.csv"
    header = ["t_s", "segment", "s_m"] + [f"{n}_{u}" for n, u in zip(names, units)] + \
        [f"{n}_{u}_s" for n, u in zip(names, units)]
    with open(p, "w") as fh:
        fh.write("# stiffplan trajectory: robot iwr; segment 0 approach, 1 path, 2 retreat; SI units\n")
        fh.write(",".join(header) + "\n")
        np.savetxt(fh, data, fmt="%.10g", delimiter=",")
    return p


def test_simulate_interrupted(out_dir, trajectory):
    """With CVODES the signal lands in the integrator (the run takes minutes), which turned it into
    a failed integration reported as a FAILED validation (exit 3) before; a blank line before the
    message came from the progress bar off a terminal; SIGTERM killed the process outright."""
    before = _tree(out_dir)
    start = time.monotonic()
    sent, rc, out, err = interrupt_at(["simulate", str(trajectory), "--integrator", "cvodes", "--out",
                                       str(out_dir / "t.csv")], signal.SIGTERM,
                                      lambda lines: time.monotonic() - start > 4.5)
    _check(out_dir, before, sent, rc, out, err, signal.SIGTERM)
    assert _own_lines(err) == ["interrupted; nothing written"]  # no blank line


def test_axis_interrupted(out_dir):
    before = _tree(out_dir)
    start = time.monotonic()
    # 10 s of the axis take about 5 s of CVODES (the signal arrives inside its right-hand side)
    sent, rc, out, err = interrupt_at(["axis", str(ROOT / "examples" / "axis" / "moog_30_417.toml"), "--duration",
                                       "10", "--out", str(out_dir / "t.csv")], signal.SIGINT,
                                      lambda lines: time.monotonic() - start > 1.5)
    _check(out_dir, before, sent, rc, out, err, signal.SIGINT)


def test_interrupted_while_the_command_line_starts(out_dir):
    """0.3 s after the start the command line is still importing its modules (numpy, typer, rich,
    the robot model): before, a KeyboardInterrupt traceback (the handlers came after the imports).
    A plan, not a quick command: on an idle machine check-robot had ended by 0.8 s and the signal hit
    the exiting interpreter instead."""
    before = _tree(out_dir)
    start = time.monotonic()
    sent, rc, out, err = interrupt_at(["plan", str(LINE), "--out", str(out_dir / "t.csv")], signal.SIGINT,
                                      lambda lines: time.monotonic() - start > 0.3)
    _check(out_dir, before, sent, rc, out, err, signal.SIGINT)
    assert err == "interrupted; nothing written\n"
