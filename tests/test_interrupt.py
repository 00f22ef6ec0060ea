"""Interrupts that no solver swallows, and solver statuses that are never taken as success
(issue 15, item 3), in this process: dynamics.interrupt, dynamics.solver_status, the solver call
sites of the planner and the simulation, the all-or-nothing writer.

A signal is sent to this process by a timer thread while the main thread is inside a native
solver that runs for seconds unless stopped (so the signal lands inside it); "swallowed" is the
state a native solver leaves when it caught the exception the handler raised: the flag is set,
the exception is gone. The signal tests install the handlers with ``interrupt.handlers()``, as the
command line's entry does, and restore the previous ones.
"""
from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from dynamics import interrupt
from dynamics.errors import SolverError
from dynamics.interrupt import Interrupted
from dynamics.solver_status import ipopt_outcome
from service.writers import write_all


@contextmanager
def signal_soon(sig: int, delay: float = 0.15) -> Iterator[None]:
    """Send ``sig`` to this process ``delay`` s into the block (from a timer thread); a timer that
    has not fired when the block ends is cancelled, so no signal outlives the block."""
    t = threading.Timer(delay, os.kill, (os.getpid(), sig))
    t.start()
    try:
        yield
    finally:
        t.cancel()
        t.join()


def swallowed(sig: int) -> None:
    """The state a native solver leaves when it caught the handler's exception: the flag is set."""
    with pytest.raises(Interrupted):
        signal.raise_signal(sig)
    assert interrupt.received() == sig


def slow_ipopt() -> ca.Function:
    """An NLP that IPOPT takes about 7 s for (1797 iterations to Search_Direction_Becomes_Too_Small)."""
    x = ca.SX.sym("x", 400)
    g = ca.vertcat(*[ca.sin(x[i]) * ca.cos(x[i + 1]) for i in range(399)])
    return ca.nlpsol("slow", "ipopt", {"x": x, "f": ca.sumsqr(ca.sin(x) - 0.3) + ca.sum1(x ** 4), "g": g},
                     {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-30,
                      "ipopt.max_iter": 3000})


@pytest.mark.parametrize("sig,status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ipopt_swallows_a_signal_and_the_status_check_raises_it(sig, status):
    solver = slow_ipopt()
    before = signal.getsignal(sig)
    with interrupt.handlers():
        assert signal.getsignal(sig) is not before  # the handlers' own
        t0 = time.perf_counter()
        with signal_soon(sig):
            solver(x0=1, lbg=-0.1, ubg=0.1)  # returns: CasADi caught the handler's exception
        took = time.perf_counter() - t0
        stats = solver.stats()
        assert stats["return_status"] == "NonIpopt_Exception_Thrown" and not stats["success"]
        with pytest.raises(Interrupted) as e:
            ipopt_outcome(stats, "the test NLP")
    assert e.value.signum == sig and e.value.exit_status == status
    assert took < 2.0  # stopped at the signal, not after the solve's ~7 s
    assert signal.getsignal(sig) is before  # restored


def test_an_aborted_ipopt_is_a_solver_error_without_the_handlers():
    """A library user's Ctrl-C (Python's own handler) inside IPOPT: the solve aborts, and its
    point is not taken as an ordinary failure to fall back from."""
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # tests/conftest.py sees to it
    solver = slow_ipopt()
    try:
        with signal_soon(signal.SIGINT):
            solver(x0=1, lbg=-0.1, ubg=0.1)
    except KeyboardInterrupt:  # the signal came outside IPOPT (a very busy machine): not the case tested
        pytest.fail("SIGINT arrived outside the solve")
    with pytest.raises(SolverError, match="NonIpopt_Exception_Thrown"):
        ipopt_outcome(solver.stats(), "the test NLP")


@pytest.fixture(scope="module")
def planners(robot):
    """The IWR's planner and one whose IPOPT may take no iteration (one symbolic model)."""
    from planner.evaluator import ResolutionSettings
    from planner.warm import Planner
    p = Planner(robot)
    return p, Planner(robot, ResolutionSettings(nlp_max_iter=0), symbolic=p.symbolic)


@pytest.fixture(scope="module")
def problem(robot):
    """A 10 mm line through point A at the thesis orientation (3 waypoints)."""
    from planner.paths import discretise, parse_path_text
    from planner.settings import PlanSettings
    from planner.stages.problem import make_problem
    text = "x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s\n1495,1000,0,150,0,-150,10\n1505,1000,0,150,0,-150,10\n"
    s = PlanSettings(spacing=5e-3)
    return make_problem(discretise(parse_path_text(text, "line.csv", ".csv"), s.spacing, s.angle_spacing), robot, s)


def test_a_refinement_that_fails_is_not_success_and_the_anchor_says_so(planners, problem):
    """IPOPT stopped at its iteration limit is a failed refinement: the anchor records that it
    kept the global search's point (before: "anchor resolved" whatever IPOPT said)."""
    from planner.stages.anchor import resolve_anchor
    good, capped = planners
    an = resolve_anchor(capped, problem)
    assert an.success and not an.nlp.success and an.nlp.status == "Maximum_Iterations_Exceeded"
    assert not an.refined and an.best is an.de
    assert "anchor not refined: IPOPT ended with Maximum_Iterations_Exceeded" in an.message
    ok = resolve_anchor(good, problem)
    assert ok.refined and ok.nlp.success and ok.best.index >= ok.de.index
    assert ok.best.index > an.best.index  # the refined optimum is stiffer than the DE point kept


def test_a_swallowed_interrupt_stops_every_solver_call_after_it(planners, problem, tmp_path):
    """Once a signal came, no later solver result is taken and nothing is written."""
    from planner.carriage import reach_solver
    from planner.global_search import global_search
    good, _ = planners
    k = problem.anchor
    p, R, lo, hi = problem.positions[k], problem.rotations[k], problem.lower, problem.upper
    q0 = np.array([1.7525, 0.3549, np.radians(28.597), np.radians(-76.715)])  # the line's anchor optimum
    reach = reach_solver(good, 0)
    assert good.nlp.solve(q0, p, R, lo, hi) is not None  # without a signal: a result
    with interrupt.handlers():
        swallowed(signal.SIGINT)
        with pytest.raises(Interrupted):
            good.nlp.solve(q0, p, R, lo, hi)
        t0 = time.perf_counter()
        with pytest.raises(Interrupted):
            global_search(good.ev, p, R, lo, hi, seed=0)
        assert time.perf_counter() - t0 < 0.5  # the callback stopped it after one generation
        with pytest.raises(Interrupted):
            reach.extreme(q0, p, R, lo, hi, 1.0)
        with pytest.raises(Interrupted):
            write_all({tmp_path / "a.csv": b"1"})
    assert not any(tmp_path.iterdir())
    assert interrupt.received() is None  # the flag ends with the handlers


def test_osqp_reports_the_sigint_it_caught(monkeypatch):
    """OSQP installs its own SIGINT handler during a solve (our flag is not set): its status
    "interrupted" is raised (a QP that runs about 3 s to its iteration limit otherwise)."""
    import scipy.sparse as sp
    from planner.smoothing import solve_qp
    n = 1000
    B = sp.random(n, n, density=1e-3, random_state=1)
    P = (B @ B.T + 1e-3 * sp.eye(n)).tocsc()
    A = sp.random(2 * n, n, density=2e-3, random_state=2).tocsc()
    q = np.random.default_rng(0).normal(size=n)
    t0 = time.perf_counter()
    with interrupt.handlers(), signal_soon(signal.SIGINT):
        with pytest.raises(Interrupted) as e:
            solve_qp(P, q, A, np.full(2 * n, -0.01), np.full(2 * n, 0.01), eps=1e-12)
    assert e.value.exit_status == 130 and time.perf_counter() - t0 < 1.5


def test_cvodes_interrupt_is_an_interrupt_not_a_solver_error():
    """CVODES ends with CV_RHSFUNC_FAIL when a signal arrives in its right-hand side (a
    RuntimeError, which run_segments turned into SolverError before)."""
    from dynamics.integrate import Cvodes, run_segments
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 1), ca.SX.sym("p", 0)
    rhs = ca.Function("rhs", [x, u, p], [ca.vertcat(x[1], -1e6 * x[0] - 1e-3 * x[1] + u)])
    t0 = time.perf_counter()
    with interrupt.handlers(), signal_soon(signal.SIGTERM):
        with pytest.raises(Interrupted) as e:  # ~6 s to CV_TOO_MUCH_WORK otherwise
            run_segments(rhs, [1.0, 0.0], [(1, [0.0])], 1e4, Cvodes(abstol=1e-12, reltol=1e-12, max_num_steps=500_000))
    assert e.value.exit_status == 143 and time.perf_counter() - t0 < 1.5


# --- the all-or-nothing writer -------------------------------------------------------------------

def _tree(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_a_file_is_written_leaves_the_targets_as_they_were(tmp_path, sig):
    (tmp_path / "t.csv").write_bytes(b"old csv\n")
    before = _tree(tmp_path)

    def slow_csv(path: Path) -> None:
        path.write_bytes(b"new csv\n" * 1000)
        signal.raise_signal(sig)  # arrives while the bytes are written
        path.write_bytes(b"more")

    files = {tmp_path / "t.csv": slow_csv, tmp_path / "t.json": b"{}", tmp_path / "new" / "x.png": b"png"}
    with interrupt.handlers():
        with pytest.raises(Interrupted) as e:
            write_all(files)
    assert e.value.exit_status == 128 + sig and e.value.written == ()
    assert _tree(tmp_path) == before  # no new file, no .stiffplan-* directory, t.csv unchanged
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]


def test_a_signal_during_the_renames_puts_the_previous_files_back(tmp_path, monkeypatch):
    """The renames run with the signals held; one that came meanwhile undoes them (the old t.csv
    comes back from its hard link, the new t.json is removed) and is delivered after."""
    import service.writers as writers
    (tmp_path / "t.csv").write_bytes(b"old csv\n")
    before = _tree(tmp_path)
    real_replace = os.replace
    calls = []

    def replace_then_signal(src, dst):  # the signal lands between the two renames
        real_replace(src, dst)
        calls.append(dst)
        if len(calls) == 1:
            signal.raise_signal(signal.SIGINT)

    monkeypatch.setattr(writers.os, "replace", replace_then_signal)
    with interrupt.handlers():
        with pytest.raises(Interrupted) as e:
            write_all({tmp_path / "t.csv": b"new csv\n", tmp_path / "t.json": b"{}"})
    assert len(calls) >= 2  # both renames ran (held), then the first was undone
    assert e.value.exit_status == 130
    assert _tree(tmp_path) == before


def test_a_signal_after_the_outputs_are_in_place_says_so(tmp_path):
    with interrupt.handlers():
        written = write_all({tmp_path / "t.csv": b"1", tmp_path / "t.json": b"2"})
        with pytest.raises(Interrupted) as e:
            signal.raise_signal(signal.SIGTERM)
    from service.errors import exit_code, message
    assert [p.name for p in written] == ["t.csv", "t.json"]
    assert exit_code(e.value) == 143 and message(e.value).startswith(f"interrupted after writing {tmp_path / 't.csv'}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv", "t.json"]


def test_without_the_handlers_ctrl_c_in_a_write_is_a_keyboard_interrupt(tmp_path):
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # tests/conftest.py sees to it

    def interrupted(path: Path) -> None:
        path.write_bytes(b"x")
        signal.raise_signal(signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        write_all({tmp_path / "t.csv": interrupted})
    assert not any(tmp_path.iterdir())


def test_handlers_restore_the_previous_ones_and_keep_an_ignored_signal_ignored():
    old = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        before = signal.getsignal(signal.SIGINT)
        with interrupt.handlers():
            assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGINT) is not before  # the handlers' own
        assert signal.getsignal(signal.SIGINT) is before and signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGTERM, old)
