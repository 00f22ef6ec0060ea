"""The plan of the example path equals a stored reference plan (a regression guard).

tests/data/thesis_line_reference.npz holds the plan of examples/paths/thesis_line.csv (seed 0,
default settings but the acceleration-only path timing of that time) made before the pipeline
refactor (issue 6): the waypoint joints, legs and
index, and every 100th sample of the trajectory (t, q, qd, qdd, segment). The refactored
pipeline must reproduce it within 1e-9. When the model changes on purpose (a physics fix), the
reference is regenerated with the command in its docstring and the change is stated in the commit.

Regenerate: python -c "from tests.test_plan_regression import write_reference; write_reference()"
"""
from pathlib import Path

import numpy as np
import pytest

from planner import PlanSettings, plan_path
from planner.paths import load_path

REFERENCE = Path(__file__).parent / "data" / "thesis_line_reference.npz"
EXAMPLE = Path(__file__).parents[1] / "examples" / "paths" / "thesis_line.csv"
STRIDE = 100


def _plan(robot):
    res = plan_path(load_path(EXAMPLE), robot, PlanSettings(seed=0, jerk_limit=False, verify=False))
    assert res.success, res.message
    return res


def write_reference() -> None:  # pragma: no cover - a maintenance command, not a test
    from dynamics.description import load_robot
    res = _plan(load_robot("iwr"))
    tr = res.trajectory
    sel = np.arange(0, len(tr.t), STRIDE)
    np.savez_compressed(REFERENCE, q=res.q, legs=res.legs, index=res.index, index_resolved=res.index_resolved,
                        t=tr.t[sel], tq=tr.q[sel], tqd=tr.qd[sel], tqdd=tr.qdd[sel], seg=tr.segment[sel],
                        n_samples=len(tr.t), stride=STRIDE)


@pytest.fixture(scope="module")
def reference():
    return np.load(REFERENCE)


def test_plan_equals_the_reference_plan(robot, reference):
    res = _plan(robot)
    ref = reference
    np.testing.assert_allclose(res.q, ref["q"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.legs, ref["legs"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.index, ref["index"], rtol=1e-9)
    np.testing.assert_allclose(res.index_resolved, ref["index_resolved"], rtol=1e-9)
    tr = res.trajectory
    assert len(tr.t) == int(ref["n_samples"])
    st = int(ref["stride"])
    np.testing.assert_allclose(tr.t[::st], ref["t"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.q[::st], ref["tq"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.qd[::st], ref["tqd"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.qdd[::st], ref["tqdd"], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(tr.segment[::st], ref["seg"])
