"""Real-time factor of the closed-loop hydraulic simulations (issue 8, item 12), on one core.

real-time factor = simulated time / wall-clock time. Two figures per case:
- cold: the first run in a fresh process, everything included (building the CasADi model,
  the integrator, the mapaccum closed loop and, for jit cases, compiling it with gcc);
- warm: the integration call alone (``AxisResult.wall_time_s``: the built Function evaluated on
  the initial state, outputs converted to numpy), best of --repeat runs.

Cases (one function each; add new ones to CASES):
- axis-cvodes:        examples/axis/moog_30_417.toml as given (CVODES, abstol = reltol = 1e-8,
                      2 ms sampled P control, samples every 1e-4 s);
- axis-trapezoid:     the same with the fixed-step implicit trapezoid (1e-4 s steps, 2 Newton
                      iterations), interpreted by CasADi's virtual machine;
- axis-trapezoid-jit: the same compiled with gcc.

Run:  python benchmarks/bench_simulation.py [--duration 3] [--repeat 5] [--case axis-cvodes ...]
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # single-threaded BLAS; must precede the numpy import

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import casadi  # noqa: E402

from dynamics.axis import load_axis, simulate_axis  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "axis" / "moog_30_417.toml"


@dataclass(frozen=True)
class BenchResult:
    """One case: simulated time [s], cold wall time [s] (first run, all included), warm wall time
    [s] (integration only, best of n), and a one-line check of the result."""

    case: str
    simulated_s: float
    cold_s: float
    warm_s: float
    repeats: int
    note: str

    @property
    def rtf_cold(self) -> float:
        return self.simulated_s / self.cold_s

    @property
    def rtf_warm(self) -> float:
        return self.simulated_s / self.warm_s


def _axis(case: str, duration: float, repeat: int, **solver) -> BenchResult:
    spec = load_axis(EXAMPLE)
    spec = spec.model_copy(update={"solver": spec.solver.model_copy(update=solver)})
    t0 = time.perf_counter()
    first = simulate_axis(spec, duration)
    cold = time.perf_counter() - t0
    warm = min([first.wall_time_s] + [simulate_axis(spec, duration).wall_time_s for _ in range(repeat - 1)])
    note = (f"final position {first.position[-1]:.6f} m, tracking error rms {first.metrics.tracking_error_rms_m:.4e} m,"
            f" build {first.build_time_s:.3f} s")
    return BenchResult(case, duration, cold, warm, repeat, note)


def bench_axis_cvodes(duration: float, repeat: int) -> BenchResult:
    return _axis("axis-cvodes", duration, repeat, method="cvodes")


def bench_axis_trapezoid(duration: float, repeat: int) -> BenchResult:
    return _axis("axis-trapezoid", duration, repeat, method="trapezoid", jit=False)


def bench_axis_trapezoid_jit(duration: float, repeat: int) -> BenchResult:
    return _axis("axis-trapezoid-jit", duration, repeat, method="trapezoid", jit=True)


CASES = {
    "axis-cvodes": bench_axis_cvodes,
    "axis-trapezoid": bench_axis_trapezoid,
    "axis-trapezoid-jit": bench_axis_trapezoid_jit,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3.0, help="simulated time per run [s]")
    ap.add_argument("--repeat", type=int, default=5, help="runs per case (warm = best of them)")
    ap.add_argument("--case", action="append", choices=sorted(CASES), help="cases to run (default: all)")
    a = ap.parse_args()
    print(f"python {platform.python_version()}, casadi {casadi.__version__}, {platform.processor() or platform.machine()}")
    print(f"{'case':22s} {'sim [s]':>8s} {'cold [s]':>9s} {'RTF cold':>9s} {'warm [s]':>9s} {'RTF warm':>9s}")
    for name in a.case or list(CASES):
        r = CASES[name](a.duration, max(1, a.repeat))
        print(f"{r.case:22s} {r.simulated_s:8.2f} {r.cold_s:9.4f} {r.rtf_cold:9.1f} {r.warm_s:9.4f} {r.rtf_warm:9.1f}"
              f"   ({r.note}; warm = best of {r.repeats})")


if __name__ == "__main__":
    main()
