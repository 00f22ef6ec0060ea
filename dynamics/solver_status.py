"""What a solver call's status means, read after every call (issue 15, item 3).

A native solver may swallow an interrupt (dynamics.interrupt) or stop for a reason that says
nothing about the problem (an exception inside its callbacks, an internal error). Such a status
must never be read as an ordinary failure that a caller falls back from (a worse point reported
as success): these functions check the interrupt flag first, then raise SolverError for an
aborted solve, and return the solver's verdict otherwise.
"""
from __future__ import annotations

import signal

from dynamics import interrupt
from dynamics.errors import SolverError

# IPOPT's return statuses that end a solve without an answer about the problem: an exception in a
# callback (how CasADi reports an interrupt it caught: ../shared/TOOLCHAIN.md), a stop requested by
# a callback, an internal or memory error, a bad option or problem (a bug). The other non-success
# statuses (iteration limit, infeasibility, restoration failure, ...) are the problem's: callers
# handle them (the planner's DE fallback).
IPOPT_ABORTED = frozenset({"NonIpopt_Exception_Thrown", "Unrecoverable_Exception", "User_Requested_Stop",
                           "Insufficient_Memory", "Internal_Error", "Invalid_Option",
                           "Invalid_Problem_Definition"})


def ipopt_outcome(stats: dict, what: str) -> tuple[bool, str]:
    """(success, return status) of an IPOPT call from ``solver.stats()`` (CasADi nlpsol).

    Raises :class:`dynamics.interrupt.Interrupted` if a signal arrived during the call and
    SolverError (naming ``what`` and the status) if IPOPT aborted (:data:`IPOPT_ABORTED`)."""
    interrupt.check()
    status = str(stats.get("return_status", "unknown"))
    if status in IPOPT_ABORTED:
        raise SolverError(f"{what}: IPOPT aborted with {status} (an exception inside the solver, e.g. an "
                          "interrupt, or an internal error); no result is taken from it")
    return bool(stats.get("success", False)), status


def osqp_outcome(status: str, what: str) -> str:
    """OSQP's status text after a solve; raises on an interrupt (OSQP's own SIGINT handler caught
    the signal, so the flag is not set: the status says it) and if the flag is set."""
    interrupt.check()
    if status == "interrupted":
        raise interrupt.interrupted(signal.SIGINT)
    return status


def integrator_failed(exc: BaseException, what: str) -> SolverError:
    """The error for an integrator call that raised ``exc`` (a CasADi RuntimeError: CVODES ends
    with CV_RHSFUNC_FAIL when an interrupt arrives in its right-hand side): raises
    :class:`~dynamics.interrupt.Interrupted` if the flag is set, else returns the SolverError to
    raise."""
    interrupt.check()
    return SolverError(f"{what}: {exc}")
