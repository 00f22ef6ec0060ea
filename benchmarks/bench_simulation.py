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
- iwr-line / iwr-line-milling: the IWR closed loop (six legs with spool dynamics on the rigid
                      platform, phase-lag controller at 2 ms, the default integration: implicit
                      trapezoid 16 x 0.125 ms, Newton matrix per period, CasADi VM, no jit; --former:
                      the one before issue 16, 4 x 0.5 ms with the matrix held over chunks of 250
                      periods) on the path segment (101 s) of examples/paths/thesis_line.csv as
                      planned by ``stiffplan plan`` (planned here once, or --traj CSV), without and
                      with the 51 Hz milling force. cold = reading the CSV, building the reference
                      and the loop, and the run; warm = the run alone (built loop reused), best of n.
                      --duration does not apply (the whole path segment is simulated).
- --convergence: the convergence table instead (``convergence_table``): the example validated
                      with the former default, the trapezoid at 8/16/32/64 substeps and CVODES
                      (reltol 1e-8, abstol 1e-10) over --window START,END of the trajectory
                      (default 0,4: the approach's first 4 s, where the legs stick-slip; 'all';
                      --no-approach: the path planned from rest): max leg / tool error, pressure
                      extremes, the stick-slip ripple, wall time and real-time factor (one run each).

- --command: the whole `stiffplan simulate TRAJ.csv --json` of the planned example (131.4 s with
                      approach and retreat; the example planned here once, or --traj) as a user runs it,
                      in new processes (``command_table``): with the compiled-function cache off (every
                      Function on CasADi's virtual machine: the state before issue 19) and with a cache
                      directory (a temporary one) holding the simulation's Functions compiled by
                      planner.validate.simulation_functions + FunctionSource.build (what `stiffplan cache
                      build` does: the closed-loop block of the phase-lag controller and the plant step,
                      gcc -O2; its gcc time printed). Per row: wall and CPU time of the process
                      (getrusage of the child), the real-time factor on each, and the integration's own
                      wall time from the JSON (``wall_time_s``); --repeat runs each, best printed.

Run:  python benchmarks/bench_simulation.py [--duration 3] [--repeat 5] [--case axis-cvodes ...] [--former]
      python benchmarks/bench_simulation.py --convergence [--window 0,4 | --window all] [--no-approach]
      python benchmarks/bench_simulation.py --command [--repeat 1] [--traj CSV]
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


_IWR = {}


def _iwr_setup(traj_csv: str | None):
    """Plan the example line once (or read --traj) and cut out its path segment."""
    if "traj" not in _IWR:
        import tempfile
        from dynamics.description import load_robot
        robot = load_robot("iwr")
        if traj_csv is None:
            from planner.output import trajectory_csv_text
            from planner.paths import discretise, load_path
            from planner.plan import PlanSettings, plan_path
            ex = Path(__file__).resolve().parents[1] / "examples" / "paths" / "thesis_line.csv"
            st = PlanSettings()
            res = plan_path(discretise(load_path(ex, spacing=st.spacing, angle_spacing=st.angle_spacing),
                                       st.spacing, st.angle_spacing), robot, st, discretised=True)
            traj_csv = str(Path(tempfile.mkdtemp()) / "thesis_line_traj.csv")
            Path(traj_csv).write_text(trajectory_csv_text(res, robot))
        _IWR["csv"] = traj_csv
        _IWR["robot"] = robot
    return _IWR["robot"], _IWR["csv"]


def _iwr(case: str, milling: bool, repeat: int, traj_csv: str | None) -> BenchResult:
    import numpy as np
    from dynamics.control.registry import make_controller
    from dynamics.disturbances import MillingForce, ToolLoad
    from dynamics.hybrid_plant import hybrid_reference, iwr_plant, load_platform_dynamics
    from dynamics.simulate import Reference, SimSettings, simulate
    from dynamics.trajectory import SegmentKind
    from dynamics.trajectory_io import read_trajectory_csv
    robot, csv = _iwr_setup(traj_csv)
    t0 = time.perf_counter()
    types = [j.type for j in robot.serial.joints] + ["prismatic"] * 6
    tr = read_trajectory_csv(csv, robot.full_joint_names, types)
    plant = iwr_plant(robot, load_platform_dynamics("iwr"))
    ref, _, _ = hybrid_reference(robot, plant.model, tr)
    on = tr.is_kind(SegmentKind.PATH)
    k = np.flatnonzero(on)
    sl = slice(int(k[0]), int(k[-1]) + 1)
    ref = Reference(*(getattr(ref, f)[sl] for f in ("t", "l", "ld", "ldd", "R", "p", "xd", "xdd", "g")))
    load = ToolLoad(milling=MillingForce() if milling else None)
    ctrl = make_controller("phase-lag", plant.context(0.002), ref.packed()[:, 0], load_model=load)
    settings = SimSettings(**_IWR_SETTINGS)
    first = simulate(plant, ctrl, ref, load=load, settings=settings)
    cold = time.perf_counter() - t0
    warm, cpu = float("inf"), float("inf")
    for _ in range(max(1, repeat - 1)):
        c0 = time.process_time()
        warm = min(warm, simulate(plant, ctrl, ref, load=load, settings=settings).wall_time_s)
        cpu = min(cpu, time.process_time() - c0)
    dur = float(ref.t[-1] - ref.t[0])
    note = (f"{'milling' if milling else 'no disturbance'}, {ref.n} periods, warm CPU time {cpu:.2f} s = RTF "
            f"{dur / cpu:.1f} on CPU time, max leg error {np.abs(first.leg_error).max() * 1e6:.2f} um, "
            f"{first.message}, build {first.build_time_s:.2f} s")
    return BenchResult(case, dur, cold, warm, repeat, note)


_IWR_SETTINGS: dict = {}  # the default integration (--former: the one before issue 16)


def bench_iwr_line(duration: float, repeat: int, traj_csv: str | None = None) -> BenchResult:
    return _iwr("iwr-line", False, repeat, traj_csv)


def bench_iwr_line_milling(duration: float, repeat: int, traj_csv: str | None = None) -> BenchResult:
    return _iwr("iwr-line-milling", True, repeat, traj_csv)


CONVERGENCE = (  # (label, settings): the former default, the trapezoid at 8..64 substeps, CVODES
    ("former: 4, matrix/chunk", dict(substeps=4, jacobian="chunk")),
    ("trapezoid 8", dict(substeps=8)),
    ("trapezoid 16 (default)", dict()),
    ("trapezoid 32", dict(substeps=32)),
    ("trapezoid 64", dict(substeps=64)),
    ("cvodes 1e-8", dict(integrator="cvodes")),
)


def convergence_table(traj_csv: str | None, window: tuple[float, float] | None, no_approach: bool = False) -> None:
    """The convergence table: the example line (planned as ``stiffplan plan`` does, or --traj)
    validated (phase-lag, no disturbance) with each integration of CONVERGENCE over ``window``
    [s] of the trajectory (None = all of it; the plant starts at rest at the window's first
    reference sample). Columns: max leg error, max tool error, chamber pressure extremes (the
    sampled ones and the minimum over every step), the stick-slip ripple of the leg errors
    (frequency, amplitude), wall time of the run (build excluded) and of the whole call (cold:
    the loop is built, as a user's first run), real-time factors. One run per row."""
    import dataclasses
    from dynamics.simulate import SimSettings
    from dynamics.trajectory_io import read_trajectory_csv
    from planner.validate import ValidationSettings, validate_trajectory
    if no_approach and traj_csv is None:
        robot, traj_csv = _iwr_setup_no_approach()
    robot, csv = _iwr_setup(traj_csv)
    types = [j.type for j in robot.serial.joints] + ["prismatic"] * 6
    tr = read_trajectory_csv(csv, robot.full_joint_names, types)
    if window is not None:
        k0, k1 = int(round(window[0] / tr.dt)), min(tr.n_samples, int(round(window[1] / tr.dt)) + 1)
        sl = slice(k0, k1)
        tr = dataclasses.replace(tr, t=tr.t[sl] - tr.t[k0], q=tr.q[sl], qd=tr.qd[sl], qdd=tr.qdd[sl],
                                 segment=tr.segment[sl], s=tr.s[sl], sd=tr.sd[sl], sdd=tr.sdd[sl],
                                 duration=float(tr.t[k1 - 1] - tr.t[k0]))
    where = "all" if window is None else f"{window[0]:g}..{window[1]:g} s"
    print(f"convergence: {csv} ({where}, {tr.duration:.2f} s simulated), phase-lag, no disturbance; one run per row, "
          f"cold = the whole call incl. building the loop, run = the integration alone; load average "
          f"{os.getloadavg()[0]:.1f} at the start")
    print(f"{'integration':24s} {'leg err um':>10s} {'tool err um':>11s} {'p min bar':>9s} {'p max bar':>9s} "
          f"{'p step min':>10s} {'ripple Hz':>9s} {'rip. um':>7s} {'run [s]':>8s} {'RTF run':>8s} {'cold [s]':>8s} "
          f"{'RTF cold':>8s}")
    for label, kw in CONVERGENCE:
        t0 = time.perf_counter()
        rep = validate_trajectory(robot, tr, ValidationSettings(sim=SimSettings(**kw)))
        cold = time.perf_counter() - t0
        r = rep.sim
        run = r.wall_time_s - r.build_time_s
        osc = rep.stick_slip
        print(f"{label:24s} {rep.max_leg_error_m * 1e6:10.3f} {rep.max_tool_error_m * 1e6:11.3f} "
              f"{rep.p_min_pa / 1e5:9.3f} {rep.p_max_pa / 1e5:9.3f} {r.p_step_min.min() / 1e5:10.3f} "
              f"{osc.frequency_hz if osc.occurred else float('nan'):9.1f} "
              f"{osc.amplitude * 1e6 if osc.occurred else float('nan'):7.2f} {run:8.2f} {tr.duration / run:8.2f} "
              f"{cold:8.2f} {tr.duration / cold:8.2f}" + ("" if r.success else f"  {r.message}"), flush=True)


def _iwr_setup_no_approach():
    """The example line planned with --no-approach (the path segment from rest)."""
    import tempfile
    from dynamics.description import load_robot
    from planner.output import trajectory_csv_text
    from planner.paths import discretise, load_path
    from planner.plan import PlanSettings, plan_path
    robot = load_robot("iwr")
    ex = Path(__file__).resolve().parents[1] / "examples" / "paths" / "thesis_line.csv"
    st = PlanSettings(approach=False)
    res = plan_path(discretise(load_path(ex, spacing=st.spacing, angle_spacing=st.angle_spacing), st.spacing,
                               st.angle_spacing), robot, st, discretised=True)
    csv = str(Path(tempfile.mkdtemp()) / "thesis_line_no_approach.csv")
    Path(csv).write_text(trajectory_csv_text(res, robot))
    return robot, csv


def command_table(traj_csv: str | None, repeat: int) -> None:
    """The whole ``stiffplan simulate`` command in new processes, without and with the compiled
    plant step (see the module doc)."""
    import json
    import resource
    import subprocess
    import sys
    import tempfile
    robot, csv = _iwr_setup(traj_csv)
    root = Path(__file__).resolve().parents[1]
    cache = Path(tempfile.mkdtemp(prefix="stiffplan-bench-cache-"))
    env = dict(os.environ, PYTHONPATH=str(root), STIFFPLAN_CACHE_DIR=str(cache))
    t0 = time.perf_counter()
    build = ("from dynamics.description import load_robot; from planner.validate import simulation_functions; "
             "from dynamics.function_source import function_source; simulation_functions(load_robot('iwr')); "
             "print(function_source().build().message)")
    msg = subprocess.run([sys.executable, "-c", build], env=env, capture_output=True, text=True, check=True).stdout
    print(f"compiled the simulation's functions in {time.perf_counter() - t0:.1f} s (gcc {' '.join(_cflags())}): "
          f"{msg.strip()}")
    print(f"{'cache':10s} {'wall [s]':>9s} {'RTF wall':>9s} {'CPU [s]':>8s} {'RTF CPU':>8s} {'integration [s]':>16s} "
          f"{'max leg um':>10s} {'max tool um':>11s}   (load average at the start)")
    for label, cache_env in (("off (VM)", "off"), ("compiled", str(cache))):
        best = None
        for _ in range(max(1, repeat)):
            load = os.getloadavg()[0]
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            w0 = time.perf_counter()
            p = subprocess.run([sys.executable, "-m", "service.cli", "simulate", csv, "--json"],
                               env=dict(env, STIFFPLAN_CACHE_DIR=cache_env), capture_output=True, text=True)
            wall = time.perf_counter() - w0
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
            d = json.loads(p.stdout)
            if best is None or wall < best[0]:
                best = (wall, cpu, d, load)
        wall, cpu, d, load = best
        sim_s = d["simulated_s"]
        print(f"{label:10s} {wall:9.2f} {sim_s / wall:9.2f} {cpu:8.2f} {sim_s / cpu:8.2f} {d['wall_time_s']:16.2f} "
              f"{d['max_leg_error_m'] * 1e6:10.3f} {d['max_tool_error_m'] * 1e6:11.3f}   ({load:.1f})", flush=True)
    import shutil
    shutil.rmtree(cache, ignore_errors=True)


def _cflags() -> tuple[str, ...]:
    from dynamics.function_keys import CFLAGS_FAST
    return CFLAGS_FAST


CASES = {
    "iwr-line": bench_iwr_line,
    "iwr-line-milling": bench_iwr_line_milling,
    "axis-cvodes": bench_axis_cvodes,
    "axis-trapezoid": bench_axis_trapezoid,
    "axis-trapezoid-jit": bench_axis_trapezoid_jit,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3.0, help="simulated time per run [s]")
    ap.add_argument("--repeat", type=int, default=None, help="runs per case (warm = best of them; default 5, --command 1)")
    ap.add_argument("--case", action="append", choices=sorted(CASES), help="cases to run (default: all)")
    ap.add_argument("--traj", default=None, help="IWR cases: trajectory CSV (default: plan the example line)")
    ap.add_argument("--former", action="store_true", help="iwr cases: the integration before issue 16 (4 substeps, "
                    "Newton matrix held per chunk) instead of the default")
    ap.add_argument("--convergence", action="store_true", help="print the convergence table (CONVERGENCE) instead")
    ap.add_argument("--window", default="0,4", help="convergence: START,END [s] of the trajectory, or 'all'")
    ap.add_argument("--no-approach", action="store_true", help="convergence: the line planned with --no-approach")
    ap.add_argument("--command", action="store_true", help="the whole `stiffplan simulate` of the example, without "
                    "and with the compiled plant step (new processes)")
    a = ap.parse_args()
    print(f"python {platform.python_version()}, casadi {casadi.__version__}, {platform.processor() or platform.machine()}")
    if a.former:
        _IWR_SETTINGS.update(substeps=4, jacobian="chunk")
    if a.command:
        command_table(a.traj, a.repeat or 1)
        return
    if a.convergence:
        win = None if a.window == "all" else tuple(float(v) for v in a.window.split(","))
        convergence_table(a.traj, win, a.no_approach)
        return
    print(f"{'case':22s} {'sim [s]':>8s} {'cold [s]':>9s} {'RTF cold':>9s} {'warm [s]':>9s} {'RTF warm':>9s}")
    for name in a.case or list(CASES):
        r = (CASES[name](a.duration, max(1, a.repeat or 5), a.traj) if name.startswith("iwr")
             else CASES[name](a.duration, max(1, a.repeat or 5)))
        print(f"{r.case:22s} {r.simulated_s:8.2f} {r.cold_s:9.4f} {r.rtf_cold:9.1f} {r.warm_s:9.4f} {r.rtf_warm:9.1f}"
              f"   ({r.note}; warm = best of {r.repeats})")


if __name__ == "__main__":
    main()
