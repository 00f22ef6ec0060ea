"""Wall time of seed 000's CMM experiments (dynamics.cmm.simulate): one cold and three warm runs
of each, printed as figures (no assertion). Run: PYTHONPATH=. STIFFPLAN_CACHE_DIR=off python
benchmarks/bench_cmm.py"""
from __future__ import annotations

import statistics
import time


def main() -> None:
    from dynamics.cmm.description import load_cmm
    from dynamics.cmm.simulate import _loop, coupled_tracking, step_response
    d = load_cmm()
    runs = {
        "tilt step, 5 s simulated": lambda: step_response(d, "lift-tilt", "tilt", ("table2", "table2")),
        "coupled tracking, 9 s": lambda: coupled_tracking(d, decouple=True),
        "CRO step acc-fb, 8 s": lambda: step_response(d, "cro-hro", "cro", ("acc-fb", "table2"), 0.5, 8.0),
    }
    for name, fn in runs.items():
        _loop.cache_clear()
        t0 = time.perf_counter()
        fn()
        cold = time.perf_counter() - t0
        warm = []
        for _ in range(3):
            t0 = time.perf_counter()
            fn()
            warm.append(time.perf_counter() - t0)
        print(f"{name}: cold {cold:.2f} s, warm median {statistics.median(warm):.2f} s (best {min(warm):.2f} s)")


if __name__ == "__main__":
    main()
