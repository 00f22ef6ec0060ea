"""Controllers by name (the ``--controller`` of ``stiffplan simulate``).

A name may end in ``+ff``: the base controller plus the feedforward rejection of the tool load
through the inverse dynamics (dynamics.control.force_rejection), e.g. ``phase-lag+ff``.
``+nn`` (before ``+ff`` when both: ``phase-lag+nn+ff``; for the linear leg controllers ``p``,
``phase-lag``, ``acc-fb``): the load feedforward's unknown-dynamics term, the legs' seal friction,
by a network identified on the plant (thesis ch. 4, dynamics.identification.leg_friction; the
caller identifies it and passes ``unknown_force``, planner.validate does so for ``+nn``).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from dynamics.control.base import ControlContext, Controller
from dynamics.control.decoupled import decoupled_controller
from dynamics.control.force_rejection import ForceRejection
from dynamics.control.linear import LinearLegController, p_controller, phase_lag_controller
from dynamics.control.model_based import model_based_controller, pd_controller
from dynamics.disturbances import ToolLoad
from dynamics.errors import InputError

if TYPE_CHECKING:
    from dynamics.expr import Expr

CONTROLLERS = {
    "p": "P + velocity feedforward, KP by the rule of thumb 2 delta omega / (3 K_qa) (seed 000)",
    "phase-lag": "phase-lag P + velocity feedforward, seed 000 Eq. 14",
    "acc-fb": "phase-lag P + velocity feedforward + modal acceleration feedback, seed 000 Eq. 19 per oil-column mode",
    "decoupled": "modal decoupling: phase-lag P per oil-column mode, seed 000 Eq. 10-18 generalised",
    "model-based": "model-based feedforward + PD, seed 001 Eq. 20-29 (K_p for a 1 s settling time on the plant)",
    "pd": "PD of seed 001 Fig. 11 (K_p = 100 pi^2, K_v = 20 pi mA/m), no feedforward: a comparison, it lags on a path",
}


NN_BASES = ("p", "phase-lag", "acc-fb")  # the controllers with the load feedforward F_d (control.linear)


def controller_names() -> list[str]:
    return (list(CONTROLLERS) + [f"{n}+ff" for n in CONTROLLERS] + [f"{n}+nn" for n in NN_BASES]
            + [f"{n}+nn+ff" for n in NN_BASES])


def uses_identified_model(name: str) -> bool:
    """Whether the controller ``name`` needs the identified unknown-dynamics term (``+nn``)."""
    return "+nn" in name


class UnknownControllerError(InputError):
    """A controller name that is not registered."""


def make_controller(name: str, ctx: ControlContext, ref0: np.ndarray, load_model: ToolLoad | None = None,
                    ff_source: str = "model", ff_gain: float = 1.0,
                    unknown_force: Callable[[Expr], Expr] | None = None) -> Controller:
    """Build the controller ``name`` for the plant context and the first reference sample
    (gain rules use the start pose). ``+ff`` adds the tool-load feedforward with the controller's
    load model ``load_model`` (``ff_source`` "model" or "measured", ``ff_gain`` its scale);
    ``+nn`` the unknown-dynamics term ``unknown_force`` (leg speeds (6,) -> leg forces (6,) [N])
    to the load feedforward (module doc)."""
    if name not in controller_names():
        raise UnknownControllerError(f"--controller: {name!r} is not a controller; allowed: "
                                     f"{', '.join(controller_names())}", source="--controller")
    base, _, suffix = name.partition("+")
    if uses_identified_model(name) and unknown_force is None:
        raise ValueError(f"controller {name!r} needs the identified unknown-dynamics term (unknown_force)")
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
    if uses_identified_model(name) and isinstance(c, LinearLegController):
        c.unknown_force = unknown_force
        c.name = f"{c.name}+nn"
    if suffix.endswith("ff"):
        if ff_source == "model" and (load_model is None or load_model.is_zero):
            ff_source = "measured"
        c = ForceRejection(c, load_model, source=ff_source, gain=ff_gain)
    return c
