"""Controllers by name (the ``--controller`` of ``stiffplan simulate``).

A name may end in ``+ff``: the base controller plus the feedforward rejection of the tool load
through the inverse dynamics (dynamics.control.force_rejection), e.g. ``phase-lag+ff``.
"""
from __future__ import annotations

import numpy as np

from dynamics.control.base import ControlContext, Controller
from dynamics.control.decoupled import decoupled_controller
from dynamics.control.force_rejection import ForceRejection
from dynamics.control.linear import p_controller, phase_lag_controller
from dynamics.control.model_based import model_based_controller, pd_controller
from dynamics.disturbances import ToolLoad
from dynamics.errors import InputError

CONTROLLERS = {
    "p": "P + velocity feedforward, KP by the rule of thumb 2 delta omega / (3 K_qa) (seed 000)",
    "phase-lag": "phase-lag P + velocity feedforward, seed 000 Eq. 14",
    "acc-fb": "phase-lag P + velocity feedforward + modal acceleration feedback, seed 000 Eq. 19 per oil-column mode",
    "decoupled": "modal decoupling: phase-lag P per oil-column mode, seed 000 Eq. 10-18 generalised",
    "model-based": "model-based feedforward + PD, seed 001 Eq. 20-29 (K_p for a 1 s settling time on the plant)",
    "pd": "PD of seed 001 Fig. 11 (K_p = 100 pi^2, K_v = 20 pi mA/m), no feedforward: a comparison, it lags on a path",
}


def controller_names() -> list[str]:
    return list(CONTROLLERS) + [f"{n}+ff" for n in CONTROLLERS]


class UnknownControllerError(InputError):
    """A controller name that is not registered."""


def make_controller(name: str, ctx: ControlContext, ref0: np.ndarray, load_model: ToolLoad | None = None,
                    ff_source: str = "model", ff_gain: float = 1.0) -> Controller:
    """Build the controller ``name`` for the plant context and the first reference sample
    (gain rules use the start pose). ``+ff`` adds the tool-load feedforward with the controller's
    load model ``load_model`` (``ff_source`` "model" or "measured", ``ff_gain`` its scale)."""
    base, _, suffix = name.partition("+")
    if base not in CONTROLLERS or suffix not in ("", "ff"):
        raise UnknownControllerError(f"--controller: {name!r} is not a controller; allowed: "
                                     f"{', '.join(controller_names())}", source="--controller")
    if base == "p":
        c = p_controller(ctx, ref0)
    elif base == "phase-lag":
        c = phase_lag_controller(ctx, ref0)
    elif base == "acc-fb":
        c = phase_lag_controller(ctx, ref0, acc_feedback=True)
    elif base == "decoupled":
        c = decoupled_controller(ctx, ref0)
    elif base == "model-based":
        c = model_based_controller(ctx, ref0)
    else:
        c = pd_controller()
    if suffix == "ff":
        if ff_source == "model" and (load_model is None or load_model.is_zero):
            ff_source = "measured"
        c = ForceRejection(c, load_model, source=ff_source, gain=ff_gain)
    return c
