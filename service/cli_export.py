"""``stiffplan export urdf --robot NAME --out FILE``: the robot as a URDF (dynamics.urdf)."""
from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.text import Text

out = Console(width=150)


def register(app: typer.Typer) -> None:
    """Add the export command group (``export urdf``) to the CLI."""
    export_app = typer.Typer(no_args_is_help=True, help="Export the robot for other tools (URDF for ROS, RViz, "
                             "pinocchio).")
    app.add_typer(export_app, name="export")

    @export_app.command("urdf")
    def urdf(
        robot: str = typer.Option("iwr", "--robot", help="Robot description: built-in name or TOML file."),
        out_file: Path = typer.Option(..., "--out", help="URDF file to write (XML)."),
    ) -> None:
        """Write the robot as a URDF: the serial joints with their axes, origins and limits, the
        Stewart base frame, the platform as six virtual joints platform_x/y/z (prismatic) and
        platform_roll/pitch/yaw (revolute, the path files' roll-pitch-yaw) ending in the link 'tool'
        at the TCP; plates and anchors as simple shapes (the legs close loops: not in the tree)."""
        from service.cli_base import run

        def go() -> None:
            from dynamics.urdf import urdf_text
            from service.usecases import resolve_robot
            from service.writers import check_targets, write_all
            rb = resolve_robot(robot)
            inputs = [Path(robot)] if Path(robot).is_file() else []
            check_targets({"--out": out_file}, inputs=inputs)
            written = write_all({out_file: urdf_text(rb).encode()})
            out.print(Text(f"wrote {', '.join(str(p) for p in written)} ({rb.name}: "
                           f"{rb.n_serial} serial joints, 6 virtual platform joints, frame 'tool' at the TCP)"))

        run(go)
