"""``stiffplan identify CASE [--json] [--plots DIR]``: the thesis's chapter 4 identification case
studies (sec. 4.3.3 A ``sine``, B ``second-order``, C ``capaman``): a BP network for the unknown part trained on
the whole system's data by the modified Levenberg-Marquardt method (dynamics.identification); and
``iwr-friction``, the IWR legs' seal friction identified the same way and used as the load
feedforward's unknown-dynamics term (the ``+nn`` controllers) on a short leg path."""
from __future__ import annotations

from pathlib import Path

import typer

CASES = ("sine", "second-order", "capaman", "iwr-friction")


def register(app: typer.Typer) -> None:
    """Add the identify command to the CLI."""

    from service.cli_base import JsonCommand

    @app.command("identify", cls=JsonCommand)
    def identify(
        case: str = typer.Argument(..., metavar="CASE", help="The case study: sine (thesis sec. 4.3.3 A), "
                                                              "second-order (B), capaman (C) or iwr-friction (the "
                                                              "IWR legs' friction, fed forward by phase-lag+nn)."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object: the training and the validation."),
        plots: Path = typer.Option(None, "--plots", metavar="DIR", help="Write the training and validation plot "
                                                                         "DIR/<case>.png."),
    ) -> None:
        """Identify the unknown part of one of the thesis's chapter 4 systems and report the training
        (RMS per iteration, the damping's stop) and the validation inside and outside the training domain."""
        from service.cli_base import run
        run(lambda: _go(case, as_json, plots), as_json=as_json)


def identify_report(case: str) -> tuple[dict, bytes]:
    """(the JSON object, the PNG) of a case (SI units: the sine case's output is dimensionless,
    the second-order case's errors are in N)."""
    from dynamics.errors import InputError
    from service.reproductions import identification as idn
    if case not in CASES:
        raise InputError(f"CASE {case!r}: unknown case study; allowed: {', '.join(CASES)}", field="CASE")
    if case == "sine":
        a = idn.sine()
        r = a.training
        obj = {"rms_validation": a.rms_valid, "validation_inputs": len(a.t_valid),
               "rms_outside_domain": a.rms_outside, "outside_domain": [float(a.t_outside[0]), float(a.t_outside[-1])]}
        png = idn.sine_plot(a)
        seed, restarts = a.seed, a.restart_rms
    elif case == "iwr-friction":
        f = idn.feedforward_comparison()
        i = f.identification
        r = i.training
        obj = {"domain_m_s": i.domain_m_s, "samples": int(i.data.v.size), "rms_model_n": i.rms_model,
               "rms_without_friction_n": i.rms_rigid, "rms_true_inside_n": i.rms_true_inside,
               "rms_true_outside_n": i.rms_true_outside,
               "short_path": {name: {"controller": rep.controller, "passed": bool(rep.passed),
                                     "max_leg_error_m": rep.max_leg_error_m, "max_tool_error_m": rep.max_tool_error_m}
                              for name, rep in (("without", f.without), ("with", f.with_nn))}}
        png = idn.feedforward_plot(f)
        seed, restarts = i.seed, i.restart_rms
    elif case == "capaman":
        c = idn.capaman()
        r = c.training
        obj = {"rms_model_n_m": c.rms_model, "rms_without_friction_n_m": c.rms_rigid, "rms_true_n_m": c.rms_true,
               "rms_noise_n_m": c.rms_noise, "rms_outside_n_m": c.rms_outside,
               "rms_outside_without_friction_n_m": c.rms_outside_rigid}
        png = idn.capaman_plot(c)
        seed, restarts = c.seed, c.restart_rms
    else:
        b = idn.second_order()
        r = b.training
        obj = {"c_estimate_n_s_m": b.c_estimate, "k_estimate_n_m": b.k_estimate, "rms_train_n": b.rms_train,
               "validation": [{"excitation": n, "rms_n": v} for n, _, v in b.validation]}
        png = idn.second_order_plot(b)
        seed, restarts = b.seed, b.restart_rms
    head = {"case": case, "success": bool(r.success), "message": r.message, "iterations": r.nit, "seed": seed,
            "restart_final_rms": list(restarts), "network": {"inputs": r.network.shape.n_in,
                                                             "hidden": r.network.shape.n_hidden,
                                                             "outputs": r.network.shape.n_out},
            "rms_per_iteration": r.rms.tolist(), "mu_per_iteration": r.mu.tolist()}
    return {**head, **obj}, png


def _go(case: str, as_json: bool, plots: Path | None) -> None:
    import json

    from rich.console import Console
    from rich.text import Text

    from service.writers import check_directory_target, write_all
    if plots is not None:
        check_directory_target("--plots", plots)
    obj, png = identify_report(case)
    written = [str(p) for p in write_all({plots / f"{case}.png": png})] if plots is not None else []
    if as_json:
        print(json.dumps({**obj, "written": written}))
        return
    out = Console(highlight=False, soft_wrap=True)
    rms = obj["rms_per_iteration"]
    out.print(Text(f"{case}: {obj['message']}; {obj['iterations']} iterations (seed {obj['seed']}), batch RMS "
                   f"{rms[0]:.3g} -> {rms[-1]:.3g}"))
    for k, v in obj.items():
        if k.startswith(("rms_validation", "rms_outside", "c_estimate", "k_estimate", "rms_train", "rms_model",
                         "rms_without", "rms_true", "rms_noise", "domain")):
            out.print(Text(f"  {k}: {v:.6g}"))
    for v in obj.get("validation", []):
        out.print(Text(f"  validation {v['excitation']}: RMS {v['rms_n']:.3g} N"))
    for sp in obj.get("short_path", {}).values():
        out.print(Text(f"  short leg path, {sp['controller']}: max leg error {sp['max_leg_error_m'] * 1e6:.3g} um, "
                       f"max tool error {sp['max_tool_error_m'] * 1e6:.3g} um"))
    for p in written:
        out.print(Text(f"  wrote {p}"))
