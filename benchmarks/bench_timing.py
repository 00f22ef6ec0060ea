"""Benchmark: what jerk limiting costs, and how fast the library's own limit check is.

For joint paths q(s) that the planner builds for the IWR (smoothing on, seed 3): the thesis line
(200 mm along x through point A at 1 mm spacing), the arc example (examples/paths/arc_example.json),
an orientation-changing path (40 mm along x while roll +8 deg, pitch +5 deg) and a 1 m line along
x through A (5 mm spacing, carriage l1 free: with it locked the legs cannot reach the ends), it
times each path twice with planner.timing: time_optimal_path, acceleration-only (toppra), and
jerk_limited_path (the description's jerk limits), at the thesis feed 2 mm/s
and at 20 mm/s, where the joint limits bind. Prints both durations, the cost of jerk limiting,
the solve times, and the peak jerk ratio of the toppra timing (third differences, planner.verify).
Then times planner.verify.verify_trajectory on 100 s at 2 ms with 10 joints.

Reading the table: toppra's profile has constant path acceleration per grid interval, so from
rest it needs a whole interval (1 mm, 5 mm on the 1 m line) to reach the feed, about 0.5 s (2.5 s)
at each end at 2 mm/s; the jerk-limited S-curve ramps in tens of ms. There jerk limiting is
faster (negative cost). Where the joint limits bind (20 mm/s) it costs a few per cent: zero path
acceleration at the piece junctions and the fixed split of the acceleration and jerk budgets
(planner.timing.scurve_path).

    python benchmarks/bench_timing.py
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from dynamics.description import load_robot  # noqa: E402
from dynamics.trajectory import MotionLimits, Trajectory  # noqa: E402
from planner.paths import ToolPath, discretise, load_path, thesis_line  # noqa: E402
from planner.plan import PlanSettings, path_parameter, plan_path  # noqa: E402
from planner.timing import jerk_limited_path, time_optimal_path  # noqa: E402
from planner.verify import verify_trajectory  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
A_POS = np.array([1.5, 1.0, 0.0])
A_RPY = np.radians([150.0, 0.0, -150.0])


def paths():
    turn = discretise(ToolPath.from_poses(np.stack([A_POS - [0.02, 0, 0], A_POS + [0.02, 0, 0]]),
                                          np.stack([A_RPY, A_RPY + np.radians([8.0, 5.0, 0.0])]), 0.002,
                                          source="turn"))
    metre = discretise(ToolPath.from_poses(np.stack([A_POS - [0.5, 0, 0], A_POS + [0.5, 0, 0]]),
                                           np.stack([A_RPY, A_RPY]), 0.002, source="1 m line"), spacing=5e-3)
    return [("thesis line 200 mm", discretise(thesis_line()), PlanSettings(seed=3)),
            ("arc example", load_path(ROOT / "examples/paths/arc_example.json"), PlanSettings(seed=3)),
            ("orientation change", turn, PlanSettings(seed=3)),
            ("1 m line (l1 free)", metre, PlanSettings(seed=3, locked=(), spacing=5e-3))]


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main() -> None:
    robot = load_robot("iwr")
    lim = robot.limits()
    time_optimal_path(np.linspace(0, 1, 3), np.zeros((3, 1)), [1.0], [1.0], 1.0)  # import toppra once
    print(f"{'path':22s} {'N':>5s} {'feed':>7s} | {'toppra [s]':>11s} {'solve':>7s} {'jerk':>9s} | "
          f"{'jerk-lim. [s]':>13s} {'solve':>7s} {'pieces':>6s} {'tries':>5s} | {'cost':>8s}")
    for name, path, settings in paths():
        res, t_plan = timed(lambda: plan_path(path, robot, settings))
        if not res.success:
            print(f"{name:22s} planning failed: {res.message}")
            continue
        s = path_parameter(res.path, settings.angle_length)
        Q = np.hstack([res.q, res.legs])
        for feed in (0.002, 0.02):
            r0, t0 = timed(lambda: time_optimal_path(s, Q, lim.velocity, lim.acceleration, feed))
            r1, t1 = timed(lambda: jerk_limited_path(s, Q, lim.velocity, lim.acceleration, lim.jerk, feed))
            nan = np.full(r0.t.size, np.nan)
            tr = Trajectory(dt=r0.dt, duration=r0.duration, t=r0.t, q=r0.q, qd=r0.qd, qdd=r0.qdd,
                            segment=np.zeros(r0.t.size, int), s=nan, sd=nan, sdd=nan,
                            segment_durations=np.array([r0.duration]))
            jerk0 = float(np.max(verify_trajectory(tr, lim, kinds=("jerk",)).peak_jerk))
            ok = "" if (r0.success and r1.success) else f"  (toppra {r0.success}, jerk {r1.success}: {r1.message})"
            print(f"{name:22s} {len(s):5d} {feed * 1e3:4.0f}mm/s | {r0.duration:11.3f} {t0:7.3f} {jerk0:8.1f}x | "
                  f"{r1.duration:13.3f} {t1:7.3f} {r1.n_pieces:6d} {r1.n_tries:5d} | "
                  f"{100 * (r1.duration / r0.duration - 1):+7.2f}%{ok}")
        print(f"{'':22s} (planning {t_plan:.1f} s)")

    # the limit check: 100 s at 2 ms, 10 joints, a rest-to-rest motion inside all limits
    dt, n = 0.002, lim.n
    t = np.arange(round(100.0 / dt) + 1) * dt
    w = 2 * np.pi / 100.0
    shape = (1 - np.cos(w * t)) ** 3 / 8  # at rest with zero acceleration and jerk at both ends
    q = lim.lower + 0.5 * (lim.upper - lim.lower) * (0.2 + 0.6 * shape[:, None])
    nan = np.full(t.size, np.nan)
    tr = Trajectory(dt=dt, duration=float(t[-1]), t=t, q=q, qd=np.zeros_like(q), qdd=np.zeros_like(q),
                    segment=np.zeros(t.size, int), s=nan, sd=nan, sdd=nan, segment_durations=np.array([t[-1]]))
    big = MotionLimits(lim.names, lim.lower, lim.upper, lim.velocity * 10, lim.acceleration * 10, lim.jerk * 10)
    res = verify_trajectory(tr, big)
    times = []
    for _ in range(20):
        _, dt_run = timed(lambda: verify_trajectory(tr, big))
        times.append(dt_run)
    print(f"\nverify_trajectory: {t.size} samples x {n} joints: success {res.success}, "
          f"median {1e3 * np.median(times):.1f} ms, min {1e3 * np.min(times):.1f} ms (20 runs)")


if __name__ == "__main__":
    main()
