"""Plan, validate, export and plot from Python: the library behind ``stiffplan plan``.

Run:  PYTHONPATH=$PWD python examples/python_api.py [PATH] [--out DIR]
(default: the thesis line, 100 s of path; the closed-loop validation takes about a minute).
Writes DIR/iwr.urdf, DIR/trajectory.yaml (ROS 2 JointTrajectory) and the plots, all or nothing.
"""
import argparse
from pathlib import Path

from dynamics.description import load_robot
from dynamics.urdf import urdf_text
from planner import PlanSettings, plan_path
from planner.output import render_plots, trajectory_frame
from planner.paths import load_path
from planner.ros2 import joint_trajectory, joint_trajectory_yaml
from planner.validate import render_validation_plots, validate_trajectory
from service.writers import write_all

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("path", nargs="?", default="examples/paths/thesis_line.csv")
ap.add_argument("--out", type=Path, default=Path("out/python_api"))
args = ap.parse_args()

robot = load_robot("iwr")
res = plan_path(load_path(args.path), robot, PlanSettings(seed=0, approach=False))  # the cut alone
print(f"plan: {res.message}; {res.trajectory.duration:.2f} s; {res.verification.message}")
rep = validate_trajectory(robot, res.trajectory, planned_tool=res.tool)  # closed loop, no cutting force
verdict = "passed" if rep.passed else f"FAILED: {rep.message}"
print(f"validation {verdict}; max tool error {rep.max_tool_error_m * 1e6:.2f} um")
ros2 = joint_trajectory_yaml(joint_trajectory(trajectory_frame(res, robot), robot))
plots = {**render_plots(res, robot), **render_validation_plots(rep)}
files = {args.out / "iwr.urdf": urdf_text(robot).encode(), args.out / "trajectory.yaml": ros2.encode(),
         **{args.out / f"{name}.png": png for name, png in plots.items()}}
print(f"wrote {len(write_all(files))} files to {args.out}")
