"""``stiffplan axis``: simulate one valve-controlled hydraulic servo axis (issue 8, item 2).

    stiffplan axis AXIS.toml [--duration S] [--sample-period S] [--out axis.csv] [--plots DIR] [--json]

The axis file format is documented in ``dynamics/axis.py`` (SI units; unknown keys rejected).
The CSV starts with the columns time_s, position_m, velocity_m_s, p_piston_pa, p_rod_pa, spool,
command (positive position/velocity = extension; spool and command as fractions of the full
opening), then reference_m, flow_piston_m3_s, flow_rod_m3_s (and the line states with supply or
return lines). ``--json`` prints one object with the response metrics (``dynamics.axis.AxisMetrics``)
and the textbook sizing figures, keys ``design_*`` (``dynamics.axis.AxisDesign``).

Exit status: 0 the run passed; 3 it failed (a chamber below the vapour pressure, an unstable
position loop, a non-finite state: "FAILED: ..." with the reason and the time, and ``failures``
in the JSON); the outputs asked for are written in both cases, so a failed response can be
looked at. 2 a user's mistake (bad file, field, flag, an output that is the input, a FIFO, a
device or a symbolic link): one message without a traceback, nothing written. 1 the integrator
failed. Outputs are written all or nothing through ``service.writers`` (temporary directory
beside each target, then renamed; a missing parent directory is created, as ``plan`` does).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import typer
from rich.console import Console

_err = Console(stderr=True, soft_wrap=True)
_out = Console(width=120)


def _csv_bytes(res) -> bytes:
    import numpy as np
    cols = res.columns()
    data = np.column_stack(list(cols.values()))
    lines = [",".join(cols)]
    lines += [",".join("nan" if not math.isfinite(v) else repr(float(v)) for v in row) for row in data]
    return ("\n".join(lines) + "\n").encode()


def _plots(res) -> dict[str, bytes]:
    """Four PNGs (position, velocity, pressures, spool/command): file name -> PNG bytes."""
    import io

    out = {}
    specs = [("position.png", "position [mm]", [(res.position * 1e3, "position"), (res.reference * 1e3, "reference")]),
             ("velocity.png", "velocity [mm/s]", [(res.velocity * 1e3, "velocity")]),
             ("pressures.png", "pressure [bar]", [(res.p_piston / 1e5, "piston side"), (res.p_rod / 1e5, "rod side")]),
             ("spool.png", "fraction of full opening", [(res.spool, "spool"), (res.command, "command")])]
    for name, ylabel, series in specs:
        fig, ax = _subplots(figsize=(8, 4))
        for y, label in series:
            ax.plot(res.t, y, label=label)
        for f in res.failures:
            ax.axvline(f.time_s, color="red", lw=0.8, ls="--")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend()
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
        out[name] = buf.getvalue()
    return out


PLOT_NAMES = ("position.png", "velocity.png", "pressures.png", "spool.png")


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
        "cavitation_check_period_s": float(res.t[1] - res.t[0]) if res.n_samples > 1 else None,
        "wall_time_s": res.wall_time_s, "build_time_s": res.build_time_s,
        "design_natural_frequency_hz": dz.natural_frequency_hz,
        "design_hydraulic_stiffness_n_m": dz.hydraulic_stiffness_n_m,
        "design_velocity_gain_m_s": dz.velocity_gain_m_s, "design_max_velocity_m_s": dz.max_velocity_m_s,
        "design_friction_slope_n_s_m": dz.friction_slope_n_s_m,
        "design_flow_pressure_coefficients_m3_s_pa": list(dz.flow_pressure_coefficients_m3_s_pa),
        "design_hold_natural_frequency_hz": dz.hold_natural_frequency_hz,
        "design_hold_damping_ratio": dz.hold_damping_ratio,
        "design_kp_stability_limit_per_m": dz.kp_stability_limit_per_m,
        "design_kp_stability_limit_merritt_per_m": dz.kp_stability_limit_merritt_per_m,
        "design_kp_stability_limit_sliding_per_m": dz.kp_stability_limit_sliding_per_m,
        "design_kp_stability_limit_sides_per_m": list(dz.kp_stability_limit_sides_per_m),
        "design_stability_side": dz.stability_side,
        "design_kp_rule_of_thumb_per_m": dz.kp_rule_of_thumb_per_m,
        "design_kp_phase_lag_eq14_per_m": dz.kp_phase_lag_eq14_per_m,
        "failures": [{"reason": f.reason, "time_s": f.time_s, "message": f.message} for f in res.failures],
    }


def register(app: typer.Typer) -> None:
    """Add the ``axis`` command to ``app``."""

    from service.cli_base import JsonCommand

    @app.command("axis", cls=JsonCommand)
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
        from service.writers import check_directory_target, check_targets, write_all

        try:
            for flag, v in (("--duration", duration), ("--sample-period", sample_period)):
                if not (math.isfinite(v) and v > 0):
                    raise InputError(f"{flag}: {v!r} must be a finite positive time in s", source=flag)
            if duration / sample_period > 5e7:
                raise InputError(f"--duration {duration:g} s / --sample-period {sample_period:g} s gives more "
                                 f"than 5e7 samples", source="--duration")
            targets = {}
            if out_csv is not None:
                if str(out_csv) in ("", "."):
                    raise InputError("--out: an empty name or '.' is not a file name (give the CSV's path)",
                                     source="--out")
                targets["--out"] = out_csv
            if plots is not None:
                check_directory_target("--plots", plots)
                targets.update({f"--plots ({n})": plots / n for n in PLOT_NAMES})
            check_targets(targets, inputs=[axis_file])
            spec = load_axis(axis_file)
            res = simulate_axis(spec, duration, sample_period, source=str(axis_file))
        except InputError as e:
            _json_error(e, as_json)
            _err.print(f"[bold red]error:[/] {e}", highlight=False)
            raise typer.Exit(2) from None
        except OSError as e:
            _json_error(e, as_json)
            _err.print(f"[bold red]error:[/] {e.filename or ''}: {e.strerror or e}", highlight=False)
            raise typer.Exit(2) from None
        except SolverError as e:
            _json_error(e, as_json)
            _err.print(f"[bold red]solver failure:[/] {e}", highlight=False)
            raise typer.Exit(1) from None

        files: dict[Path, bytes] = {}  # every output together or none (service.writers)
        if out_csv is not None:
            files[out_csv] = _csv_bytes(res)
        if plots is not None:
            files.update({plots / name: png for name, png in _plots(res).items()})
        try:
            written = [str(p) for p in write_all(files)] if files else []
        except OSError as e:
            _json_error(e, as_json)
            _err.print(f"[bold red]error:[/] {e.filename or ''}: {e.strerror or e}; nothing written", highlight=False)
            raise typer.Exit(2) from None

        summ = _summary(res, spec, str(axis_file), duration)
        summ["written"] = written
        if as_json:
            print(json.dumps(_nan_to_none(summ), allow_nan=False))
        else:
            for k, v in summ.items():
                if k in ("failures", "written", "message"):
                    continue
                _out.print(f"{k:42s} {v if not isinstance(v, float) else f'{v:.6g}'}", highlight=False)
            if written:
                _out.print("wrote " + ", ".join(written), highlight=False)
            if res.success:
                _out.print("[bold green]PASSED[/] " + res.message, highlight=False)
        if not res.success:
            for f in res.failures:
                _err.print(f"[bold red]FAILED:[/] {f.message}", highlight=False)
            if written:
                _err.print("(the outputs of the failed run are written: " + ", ".join(written) + ")", highlight=False)
            raise typer.Exit(3) from None


def _json_error(e: BaseException, as_json: bool) -> None:
    """With --json, the failure as the one JSON object every command prints (service.errors.error_json)."""
    if as_json:
        from service.errors import error_json
        print(json.dumps(error_json(e)), flush=True)


def _nan_to_none(v):
    """NaN and inf (e.g. an undefined figure) as JSON null, in nested lists and dicts too."""
    if isinstance(v, dict):
        return {k: _nan_to_none(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_nan_to_none(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _subplots(*args, figsize: tuple[float, float], **kw):
    """A figure and its axes made without pyplot: no backend is chosen and no figure registered
    process-wide (savefig renders PNG with matplotlib's Agg canvas)."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*args, **kw)
