"""``stiffplan axis``: simulate one valve-controlled hydraulic servo axis (issue 8, item 2).

    stiffplan axis AXIS.toml [--duration S] [--sample-period S] [--out axis.csv] [--plots DIR] [--json]

The axis file format is documented in ``dynamics/axis.py`` (SI units; unknown keys rejected).
The CSV starts with the columns time_s, position_m, velocity_m_s, p_piston_pa, p_rod_pa, spool,
command (positive position/velocity = extension; spool and command as fractions of the full
opening), then reference_m, flow_piston_m3_s, flow_rod_m3_s (and the line states with supply or
return lines). ``--json`` prints one object with the response metrics (``dynamics.axis.AxisMetrics``)
and the textbook sizing figures, keys ``design_*`` (``dynamics.axis.AxisDesign``).

A user's mistake (bad file, field, flag) prints one message without a traceback and exits with
status 2, writing nothing; outputs are written to temporary files and renamed when all are done.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import typer
from rich.console import Console

_err = Console(stderr=True, soft_wrap=True)
_out = Console(width=120)


def _atomic(path: Path, write) -> Path:
    """Write to a temporary file next to ``path`` (renamed later by the caller); returns its path."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.chmod(tmp, 0o644)
    except BaseException:
        os.unlink(tmp)
        raise
    return Path(tmp)


def _csv_bytes(res) -> bytes:
    import numpy as np
    cols = res.columns()
    data = np.column_stack(list(cols.values()))
    lines = [",".join(cols)]
    lines += [",".join("nan" if not math.isfinite(v) else repr(float(v)) for v in row) for row in data]
    return ("\n".join(lines) + "\n").encode()


def _plots(res, tmpdir: Path) -> list[tuple[Path, str]]:
    """Four PNGs (position, velocity, pressures, spool/command) in ``tmpdir``: (temp path, name)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out = []
    specs = [("position.png", "position [mm]", [(res.position * 1e3, "position"), (res.reference * 1e3, "reference")]),
             ("velocity.png", "velocity [mm/s]", [(res.velocity * 1e3, "velocity")]),
             ("pressures.png", "pressure [bar]", [(res.p_piston / 1e5, "piston side"), (res.p_rod / 1e5, "rod side")]),
             ("spool.png", "fraction of full opening", [(res.spool, "spool"), (res.command, "command")])]
    for name, ylabel, series in specs:
        fig, ax = plt.subplots(figsize=(8, 4))
        for y, label in series:
            ax.plot(res.t, y, label=label)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend()
        fig.tight_layout()
        p = tmpdir / name
        fig.savefig(p, dpi=100)
        plt.close(fig)
        out.append((p, name))
    return out


def _summary(res, spec, spec_path: str, duration: float) -> dict:
    from dynamics.axis import axis_design
    m = res.metrics
    dz = axis_design(spec)
    return {
        "axis": spec_path, "success": res.success, "message": res.message, "method": res.method,
        "duration_s": duration, "n_samples": res.n_samples,
        "steady_velocity_m_s": m.steady_velocity_m_s, "oscillation_hz": m.oscillation_hz,
        "damping_ratio": m.damping_ratio, "rise_time_s": m.rise_time_s, "overshoot": m.overshoot,
        "p_min_pa": m.p_min_pa, "p_max_pa": m.p_max_pa, "real_time_factor": m.real_time_factor,
        "tracking_error_rms_m": m.tracking_error_rms_m, "final_position_m": float(res.position[-1]),
        "initial_p_piston_pa": float(res.p_piston[0]), "initial_p_rod_pa": float(res.p_rod[0]),
        "cavitation": res.cavitation.occurred, "cavitation_first_time_s": res.cavitation.first_time_s,
        "wall_time_s": res.wall_time_s, "build_time_s": res.build_time_s,
        "design_natural_frequency_hz": dz.natural_frequency_hz,
        "design_hydraulic_stiffness_n_m": dz.hydraulic_stiffness_n_m,
        "design_velocity_gain_m_s": dz.velocity_gain_m_s, "design_max_velocity_m_s": dz.max_velocity_m_s,
        "design_kp_stability_limit_per_m": dz.kp_stability_limit_per_m,
    }


def register(app: typer.Typer) -> None:
    """Add the ``axis`` command to ``app``."""

    @app.command("axis")
    def axis(
        axis_file: Path = typer.Argument(..., help="Axis description (TOML, SI units; keys: see dynamics/axis.py)."),
        duration: float = typer.Option(1.0, "--duration", help="Simulated time in s."),
        sample_period: float = typer.Option(1e-4, "--sample-period", help="Output sample period in s."),
        out_csv: Path | None = typer.Option(None, "--out", help="CSV of the sampled signals (SI units)."),
        plots: Path | None = typer.Option(None, "--plots", help="Directory for the PNG plots (created if needed)."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object with the response metrics."),
    ):
        """Simulate one hydraulic servo axis (servovalve + cylinder + mass) and report its response."""
        from dynamics.axis import load_axis, simulate_axis
        from dynamics.errors import InputError, SolverError

        try:
            for flag, v in (("--duration", duration), ("--sample-period", sample_period)):
                if not (math.isfinite(v) and v > 0):
                    raise InputError(f"{flag}: {v!r} must be a positive time in s", source=flag)
            if duration / sample_period > 5e7:
                raise InputError(f"--duration {duration:g} s / --sample-period {sample_period:g} s gives more "
                                 f"than 5e7 samples", source="--duration")
            if out_csv is not None and not out_csv.parent.resolve().is_dir():
                raise InputError(f"--out: directory {out_csv.parent} does not exist", source="--out")
            if out_csv is not None and out_csv.is_dir():
                raise InputError(f"--out: {out_csv} is a directory", source="--out")
            if plots is not None and plots.exists() and not plots.is_dir():
                raise InputError(f"--plots: {plots} exists and is not a directory", source="--plots")
            spec = load_axis(axis_file)
            res = simulate_axis(spec, duration, sample_period, source=str(axis_file))
        except InputError as e:
            _err.print(f"[bold red]error:[/] {e}", highlight=False)
            raise typer.Exit(2) from None
        except OSError as e:
            _err.print(f"[bold red]error:[/] {e.filename or ''}: {e.strerror or e}", highlight=False)
            raise typer.Exit(2) from None
        except SolverError as e:
            _err.print(f"[bold red]solver failure:[/] {e}", highlight=False)
            raise typer.Exit(1) from None

        pending: list[tuple[Path, Path]] = []
        tmpdir = None
        try:
            if out_csv is not None:
                pending.append((_atomic(out_csv, lambda fh: fh.write(_csv_bytes(res))), out_csv))
            if plots is not None:
                plots.mkdir(parents=True, exist_ok=True)
                tmpdir = Path(tempfile.mkdtemp(prefix=".axis-plots.", dir=plots))
                pending += [(p, plots / name) for p, name in _plots(res, tmpdir)]
            for tmp, final in pending:
                os.replace(tmp, final)
            pending = []
        except OSError as e:
            _err.print(f"[bold red]error:[/] {e.filename or ''}: {e.strerror or e}", highlight=False)
            raise typer.Exit(2) from None
        finally:
            for tmp, _ in pending:
                if tmp.exists():
                    tmp.unlink()
            if tmpdir is not None and tmpdir.exists():
                for f in tmpdir.iterdir():
                    f.unlink()
                tmpdir.rmdir()

        summ = _summary(res, spec, str(axis_file), duration)
        if as_json:
            print(json.dumps(summ, allow_nan=False, default=lambda o: None) if _all_finite(summ) else
                  json.dumps(_nan_to_none(summ)))
        else:
            for k, v in summ.items():
                _out.print(f"{k:26s} {v if not isinstance(v, float) else f'{v:.6g}'}", highlight=False)
        if not res.success:
            raise typer.Exit(1) from None


def _all_finite(d: dict) -> bool:
    return all(not (isinstance(v, float) and not math.isfinite(v)) for v in d.values())


def _nan_to_none(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}
