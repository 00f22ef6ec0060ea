"""Cooperative cancellation (issue 18 item 3): a job cancelled during any long stage stops IN that
stage, at one of the checks every solver call makes (dynamics.interrupt), not at the stage's end.

The facts, reached through the task a worker runs (service.tasks.run_task): the cancel test turns
True only once it is consulted from inside the named stage's function (so a stage that never
checks would run to its end and the job would finish: the test fails); the Cancelled raised must
come from inside that function (its frame is in the traceback) and no later stage may report
progress. The thread-local cancel test itself: set for a block, only in its thread.
"""
from __future__ import annotations

import sys
import threading
import traceback

import pytest

from dynamics import interrupt
from dynamics.errors import Cancelled
from tests.service_support import LINE20, line


def _inside(name: str):
    """A cancel test that says stop once it is called from within function ``name``."""
    def test() -> bool:
        f = sys._getframe(1)
        while f is not None:
            if f.f_code.co_name == name:
                return True
            f = f.f_back
        return False
    return test


def _cancel_in(stage_fn: str, path: dict, options: dict, kind: str = "plan") -> list[str]:
    """Run a plan (or render) task whose cancel test fires inside ``stage_fn``; the stages reported before."""
    from service import tasks
    stages: list[str] = []
    with pytest.raises(Cancelled) as ei:
        tasks.run_task(kind, {"robot": "iwr", "path": {"document": path}, "options": options},
                       progress=lambda s, f: stages.append(s), cancel=_inside(stage_fn))
    frames = [f.name for f in traceback.extract_tb(ei.value.__traceback__)]
    assert stage_fn in frames, f"Cancelled raised outside {stage_fn}: {frames}"
    return stages


ORDER = ["anchor", "waypoints", "smoothing", "timing", "verify", "writing", "rendering"]  # as plan jobs report them


@pytest.mark.parametrize("stage_fn, last_stage", [
    ("resolve_anchor", "anchor"), ("sweep", "waypoints"), ("smooth", "smoothing"), ("time_law", "timing"),
    ("render_plots", "rendering")])
def test_cancelled_inside_each_stage(stage_fn, last_stage):
    # the plots and the report are a plan job's render task, after the job succeeded
    stages = _cancel_in(stage_fn, LINE20, {"seed": 1}, "render" if last_stage == "rendering" else "plan")
    later = ORDER[ORDER.index(last_stage) + 1:]
    assert stages and not set(stages) & set(later), stages


# a 1 m line along the track at 10 mm spacing: longer than the platform's reach, so the carriage's
# reach is solved and the cut planned in two pieces with a relocation between them (test_relocation)
RELOCATING = {**line(1000.0), "waypoints": [dict(w, feed=20.0) for w in line(1000.0)["waypoints"]]}


def test_cancelled_inside_the_relocation_after_checks_in_reach_and_pieces():
    """One relocating plan (the reach, the pieces and the relocation take most of its time):
    cancelled inside relocation_path, after the cancel test was consulted inside carriage_reach
    and inside plan_pieces (their solver calls check it, so a cancel there stops there too)."""
    from service import tasks
    consulted: set[str] = set()
    fire = _inside("relocation_path")

    def cancel() -> bool:
        f = sys._getframe(1)
        while f is not None:
            if f.f_code.co_name in ("carriage_reach", "plan_pieces"):
                consulted.add(f.f_code.co_name)
            f = f.f_back
        return fire()

    stages: list[str] = []
    with pytest.raises(Cancelled) as ei:
        tasks.run_task("plan", {"robot": "iwr", "path": {"document": RELOCATING}, "options": {"spacing": 10.0, "seed": 1}},
                       progress=lambda s, f: stages.append(s), cancel=cancel)
    frames = [f.name for f in traceback.extract_tb(ei.value.__traceback__)]
    assert "relocation_path" in frames and "plan_pieces" in frames, frames
    assert consulted == {"carriage_reach", "plan_pieces"}
    assert "reach" in stages and "smoothing" not in stages and "rendering" not in stages, stages


def test_cancel_test_is_per_thread_and_per_block():
    assert not interrupt.requested()
    interrupt.check()  # nothing set: no exception
    seen = {}

    def other():
        seen["requested"] = interrupt.requested()

    with interrupt.cancellable(lambda: True):
        assert interrupt.requested()
        with pytest.raises(Cancelled):
            interrupt.check()
        t = threading.Thread(target=other)
        t.start()
        t.join()
        with interrupt.cancellable(lambda: False):  # the innermost block's test counts
            interrupt.check()
        with pytest.raises(Cancelled):
            interrupt.check()
    assert seen == {"requested": False}
    assert not interrupt.requested() and interrupt.cancel_test() is None
    with interrupt.cancellable(None):
        assert interrupt.cancel_test() is None
