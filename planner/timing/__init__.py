"""Time parameterisation: a geometric joint path q(s) or a joint-space move becomes a trajectory
sampled at the servo period (SI units: m, rad, s; joint vectors mix prismatic [m] and revolute
[rad] coordinates, so their limits are in m/s or rad/s, m/s^2 or rad/s^2, m/s^3 or rad/s^3).

The parts, as toppra keeps interpolator, constraint and algorithm apart:

- :mod:`.inputs` -- validation of the arrays and limits handed in;
- :mod:`.interpolation` -- the path interpolation: the cubic spline q(s) (scipy ``CubicSpline``),
  its derivatives along the samples and their bounds per grid interval, the grid;
- :mod:`.constraints` -- the joint limits as limits of the path coordinate (jerk-limited method)
  and the checks of a sampled output against the limits (tolerances, peak ratios);
- :mod:`.toppra_path` -- :func:`time_optimal_path`, TOPP-RA (velocity and acceleration limits);
- :mod:`.scurve_path` -- :func:`jerk_limited_path`, S-curves of the path coordinate (jerk too);
- :mod:`.moves` -- :func:`point_to_point` Ruckig moves between joint states, :func:`with_dwell`;
- :mod:`.scurve` -- the 1-D time-optimal jerk-limited S-curve (closed form) of the path pieces;
- :mod:`.sampling` -- whole-period sample times and the sampling of Ruckig trajectories through
  ruckig's public ``Trajectory.at_time``;
- :mod:`.concatenation` -- :func:`concatenate` joins [approach, path, ..., retreat] into one
  :class:`dynamics.trajectory.Trajectory`;
- :mod:`.results` -- the result objects :class:`PathTiming`, :class:`P2PTiming`.

The caller chooses the path algorithm: :func:`time_optimal_path` or :func:`jerk_limited_path`
(the plan's ``PlanSettings.jerk_limit``). toppra and ruckig are imported where they are used
(``import toppra`` takes about 1 s).
"""
from planner.timing.concatenation import concatenate
from planner.timing.moves import point_to_point, with_dwell
from planner.timing.results import P2PTiming, PathTiming
from planner.timing.scurve_path import jerk_limited_path
from planner.timing.toppra_path import time_optimal_path

__all__ = ["P2PTiming", "PathTiming", "concatenate", "jerk_limited_path", "point_to_point", "time_optimal_path",
           "with_dwell"]
