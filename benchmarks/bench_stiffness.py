"""Throughput of the system-wide stiffness model (thesis Eq. 36-55) on one core.

Configurations: tool poses near point A (position within +-50 mm, roll/pitch/yaw within +-5 deg
of [1.5 m, 1.0 m, 0 m, 150, 0, -150 deg]; a few different poses) and serial joints sampled by
rejection from q_A + noise (+-0.1 m, +-0.05 m, +-5 deg, +-5 deg), keeping only configurations with
every serial joint within its limits and every leg within its stroke (HybridKinematics.inverse).

Rates reported (evaluations per second, each evaluation = one 6x6 K at the TCP):
- one at a time:  sm.stiffness with one row, over --single calls;
- batched:        sm.stiffness with --batch rows, best of --repeat;
- K + min-eig:    batched K followed by indices.min_eig (thesis Eq. 57), what the planner needs;
- full evaluate:  sm.evaluate (K, K_stewart, legs, k_hy, k_joint), batched, for reference.
Target: >= 20,000 evaluations/s batched on one core.

Run:  python benchmarks/bench_stiffness.py [--batch 20000] [--single 2000] [--repeat 3]
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # single-threaded BLAS; must precede the numpy import

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import casadi  # noqa: E402
import numpy as np  # noqa: E402

from dynamics.description import load_robot  # noqa: E402
from dynamics.hybrid import HybridKinematics  # noqa: E402
from dynamics.spatial import rpy_to_matrix  # noqa: E402
from stiffness import indices  # noqa: E402
from stiffness.model import StiffnessModel  # noqa: E402

TARGET = 20_000.0  # evaluations/s, batched, one core
POINT_A = np.array([1.5, 1.0, 0.0, np.radians(150.0), 0.0, np.radians(-150.0)])  # [m, rad]
Q_A = np.array([1.74933, 0.35600, np.radians(28.8187), np.radians(-77.1055)])  # [m, m, rad, rad]
POSE_NOISE = np.array([0.05, 0.05, 0.05, np.radians(5), np.radians(5), np.radians(5)])
Q_NOISE = np.array([0.1, 0.05, np.radians(5), np.radians(5)])


def sample_configurations(kin, n: int, n_poses: int, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n valid configurations (q (n,4), p_tool (n,3), R_tool (n,3,3)) over n_poses tool poses.

    Pose 0 is point A itself; the others are point A + uniform noise. For each pose, serial joints
    are drawn from q_A + uniform noise and kept when kin.inverse says reachable (joint limits and
    leg strokes).
    """
    per = -(-n // n_poses)
    qs, ps, Rs = [], [], []
    for k in range(n_poses):
        pose = POINT_A if k == 0 else POINT_A + rng.uniform(-1, 1, 6) * POSE_NOISE
        p, R = pose[:3], rpy_to_matrix(pose[3:])
        kept = np.empty((0, 4))
        while len(kept) < per:
            q = Q_A + rng.uniform(-1, 1, (4 * per, 4)) * Q_NOISE
            ok = kin.inverse(q, p, R).reachable
            kept = np.concatenate([kept, q[ok]])
        qs.append(kept[:per])
        ps.append(np.broadcast_to(p, (per, 3)))
        Rs.append(np.broadcast_to(R, (per, 3, 3)))
    perm = rng.permutation(per * n_poses)[:n]
    return np.concatenate(qs)[perm], np.concatenate(ps)[perm], np.concatenate(Rs)[perm]


def rate_single(sm, q, p, R, calls: int) -> float:
    """Evaluations/s of sm.stiffness with one row per call (cycling through the samples)."""
    n = len(q)
    sm.stiffness(q[:1], p[0], R[0])  # warm-up (builds the size-1 map)
    t0 = time.perf_counter()
    for k in range(calls):
        j = k % n
        sm.stiffness(q[j:j + 1], p[j], R[j])
    return calls / (time.perf_counter() - t0)


def rate_batched(fn, n: int, repeat: int) -> float:
    """Evaluations/s of fn() over n rows, best of ``repeat`` (after one warm-up call)."""
    fn()
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n / best


def print_table(rows: list[tuple[str, int, float]]) -> None:
    """Table: case, rows per call, evaluations/s, us per evaluation, target check."""
    print(f"{'case':<34}{'rows/call':>10}{'eval/s':>12}{'us/eval':>10}  target >= {TARGET:,.0f}/s")
    print("-" * 88)
    for name, rows_per_call, rate in rows:
        check = "" if rows_per_call == 1 else ("PASS" if rate >= TARGET else "FAIL")
        print(f"{name:<34}{rows_per_call:>10}{rate:>12,.0f}{1e6 / rate:>10.2f}  {check}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=20_000, help="rows per batched call")
    ap.add_argument("--single", type=int, default=2_000, help="one-row calls to time")
    ap.add_argument("--repeat", type=int, default=3, help="batched repetitions (best is kept)")
    ap.add_argument("--poses", type=int, default=5, help="different tool poses near point A")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)

    robot = load_robot("iwr")
    kin = HybridKinematics(robot)
    t0 = time.perf_counter()
    sm = StiffnessModel(robot)
    t_build = time.perf_counter() - t0
    rng = np.random.default_rng(args.seed)
    q, p, R = sample_configurations(kin, args.batch, args.poses, rng)
    legs = sm.stiffness(q, p, R)[1]
    lo, hi = kin.leg_range
    assert np.all((legs >= lo) & (legs <= hi)), "sampled configuration outside the strokes"

    print("stiffplan stiffness benchmark (IWR, system-wide K at the TCP, thesis Eq. 55)")
    print(f"  python {platform.python_version()}, numpy {np.__version__}, casadi {casadi.__version__}, "
          f"{platform.machine()}; OMP/OPENBLAS/MKL_NUM_THREADS = 1")
    print(f"  model build {t_build * 1e3:.0f} ms; {len(q)} valid configurations over {args.poses} tool poses "
          f"near point A (legs {legs.min():.3f}..{legs.max():.3f} m)")
    print()
    rows = [
        ("sm.stiffness, one at a time", 1, rate_single(sm, q, p, R, args.single)),
        ("sm.stiffness, batched", len(q), rate_batched(lambda: sm.stiffness(q, p, R), len(q), args.repeat)),
        ("K + min-eig (planner), batched", len(q),
         rate_batched(lambda: indices.min_eig(sm.stiffness(q, p, R)[0]), len(q), args.repeat)),
        ("sm.evaluate (all outputs), batched", len(q), rate_batched(lambda: sm.evaluate(q, p, R), len(q), args.repeat)),
    ]
    print_table(rows)


if __name__ == "__main__":
    main()
