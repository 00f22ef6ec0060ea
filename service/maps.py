"""Stiffness-map jobs: the request model and the assembly of the grid results (thesis Fig. 22)."""
from __future__ import annotations

import io
import json
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field


class StiffnessMapRequest(BaseModel):
    """POST /v1/stiffness-maps. Defaults: the thesis's Fig. 22 (200 x 200 mm around point A,
    orientation of A held, l1 locked at the 10-DOF optimum at A)."""

    model_config = ConfigDict(extra="forbid")
    robot: str | dict = "iwr"
    center_mm: list[float] = Field(default=[1500.0, 1000.0, 0.0], min_length=3, max_length=3,
                                   description="Centre of the grid (point A), global frame, mm.")
    rpy_deg: list[float] = Field(default=[150.0, 0.0, -150.0], min_length=3, max_length=3,
                                 description="Tool orientation (roll, pitch, yaw about fixed axes), deg.")
    size_mm: float = Field(default=200.0, gt=0, le=2000, description="Side of the square grid, mm.")
    points_per_side: int = Field(default=21, ge=1, le=101)
    index: Literal["min-eig", "translational", "deflection"] = "min-eig"
    load: float = Field(default=5000.0, gt=0, description="Tool load for the deflection index, N.")
    seed: int = Field(default=0, ge=0, le=2**32 - 1)
    lock: list[str] = Field(default=["l1"], description="Joints locked at the centre's optimum.")
    chunk_size: int = Field(default=8, ge=1, le=10000, description="Grid points per task.")


def assemble_map(payload: dict, anchor: dict, chunks: list[dict]) -> tuple[dict, list[tuple[str, str, bytes]]]:
    """Join chunk results into the map; (summary, [map.json, map.png])."""
    n = payload["points_per_side"]
    idx = [v for c in chunks for v in c["index"]]
    q = [row for c in chunks for row in c["q"]]
    off = np.linspace(-payload["size_mm"] / 2, payload["size_mm"] / 2, n) if n > 1 else np.zeros(1)
    x = (payload["center_mm"][0] + off).tolist()
    y = (payload["center_mm"][1] + off).tolist()
    grid = [idx[i * n:(i + 1) * n] for i in range(n)]
    vals = np.array([np.nan if v is None else v for v in idx])
    fin = vals[np.isfinite(vals)]
    doc = {"x_mm": x, "y_mm": y, "z_mm": payload["center_mm"][2], "rpy_deg": payload["rpy_deg"],
           "index_name": payload["index"], "index": grid, "joints_si": q,
           "anchor": {"q_si": anchor["q"], "index": anchor["index"], "locked": anchor["locked"]},
           "seed": payload["seed"], "layout": "index[i_y][i_x]"}
    summary = {"points": n * n, "reachable": int(fin.size), "index_min": float(fin.min()) if fin.size else None,
               "index_max": float(fin.max()) if fin.size else None, "anchor_index": anchor["index"],
               "anchor_joints": anchor["q"], "index_name": payload["index"]}
    return summary, [("map.json", "application/json", json.dumps(doc).encode()),
                     ("map.png", "image/png", _plot(x, y, vals.reshape(n, n), payload["index"]))]


def _plot(x, y, V, name) -> bytes:
    from matplotlib.figure import Figure
    fig = Figure(figsize=(6, 5), dpi=100)
    ax = fig.add_subplot(111)
    if len(x) > 1:
        m = ax.pcolormesh(x, y, np.ma.masked_invalid(V), shading="nearest", cmap="viridis")
        fig.colorbar(m, ax=ax, label=f"best index ({name})")
    else:
        ax.plot(x, y, "o")
    ax.set_xlabel("x [mm] (along the track)")
    ax.set_ylabel("y [mm]")
    ax.set_title("Optimum stiffness over the grid (l1 locked)")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
