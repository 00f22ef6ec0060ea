"""One error hierarchy for every layer of stiffplan.

Every error a user can cause or meet derives from :class:`StiffplanError`. The command line maps
an error to a message and an exit status in one place (``service.errors``), the HTTP layer maps it
to a status code the same way, through the ``code`` attribute of each class:

- :class:`InputError` (code ``invalid_input``): a mistake in what the user gave (a flag, a field of
  a robot description, a line of a path file). It carries where: the source file, the field path
  and/or the file line.
- :class:`UnreachableError` (``unreachable``): a pose or state that the robot cannot take.
- :class:`LimitViolation` (``limit_violation``): a planned or given trajectory that breaks a
  joint, leg, speed, acceleration or jerk limit (found by the library's own check).
- :class:`SolverError` (``solver_failure``): a numerical method that did not converge.
- :class:`Cancelled` (``cancelled``): the caller asked the work to stop.

All are also ``ValueError`` subclasses where a caller of the numerical API would expect one
(bad argument values), so ``except ValueError`` in user code keeps working.
"""
from __future__ import annotations


class StiffplanError(Exception):
    """Base of every stiffplan error; ``code`` names the kind for the CLI and HTTP layers."""

    code = "error"


class InputError(StiffplanError, ValueError):
    """A mistake in the user's input.

    ``source`` is the file (or ``"--flag"``) it came from, ``field`` the field path inside it
    (``"stewart.leg.bore"``, ``"waypoints[3].x"``), ``line`` the 1-based file line; each may be
    None. The message already names them; the attributes are for programs (HTTP 422 bodies).
    """

    code = "invalid_input"

    def __init__(self, message: str, *, source: str | None = None, field: str | None = None,
                 line: int | None = None):
        super().__init__(message)
        self.source = source
        self.field = field
        self.line = line


class UnreachableError(StiffplanError, ValueError):
    """A pose or joint state the robot cannot take (names the joint, leg or waypoint)."""

    code = "unreachable"

    def __init__(self, message: str, *, waypoint: int | None = None):
        super().__init__(message)
        self.waypoint = waypoint


class LimitViolation(StiffplanError, ValueError):
    """A trajectory that breaks a limit; the message says which limit, where and by how much."""

    code = "limit_violation"


class SolverError(StiffplanError):
    """A numerical method (NLP, QP, time parameterisation, integrator) that failed."""

    code = "solver_failure"


class Cancelled(StiffplanError):
    """The work was cancelled by its caller (Ctrl-C, an HTTP DELETE)."""

    code = "cancelled"


def num(x: object) -> str:
    """A number as the messages print it: the shortest text that reads back as the same float
    ("1.0", "0.1", "nan"), never numpy's repr of a scalar ("np.float64(1.0)")."""
    return repr(float(x))
