"""What a run leaves in its output folder: trajectory and path CSVs, a summary JSON, a
picture, a GLB scene and (optionally) a movie. Written into a staging folder and moved into
place only when all succeeded, so a failed run leaves nothing half-written."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from planner.util.atomic import staged_directory

TRAJECTORY_COLUMNS = ["step", "t", "x", "y", "z", "px", "py", "pz", "w1", "w2", "proxy_x",
                      "proxy_y", "proxy_z", "distance", "collisions", "replanned"]
PATH_COLUMNS = ["kind", "index", "x", "y", "z"]


def write_trajectory(path: Path, record) -> None:
    r = record.arrays()
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRAJECTORY_COLUMNS)
        for k in range(len(r["t"])):
            w.writerow([k, r["t"][k], *r["position"][k], *r["orientation"][k], *r["action"][k],
                        *r["proxy"][k], r["distance"][k], r["collisions"][k],
                        int(r["replans"][k])])


def write_paths(path: Path, plan) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(PATH_COLUMNS)
        parts = [("shortest", plan.path), ("lattice", plan.lattice_path)]
        if plan.guide is not None:
            parts.append(("guide", plan.guide))
        for kind, pts in parts:
            for i, p in enumerate(np.asarray(pts)):
                w.writerow([kind, i, *p])


def write_glb(path: Path, world, plan, trajectory: np.ndarray) -> None:
    from planner.geometry.mesh import (PATH_RGBA, TRAJECTORY_RGBA, export_meshes,
                                       polyline_mesh, world_parts)

    parts = world_parts(world)
    parts["path"] = (polyline_mesh(plan.path, radius=0.35), PATH_RGBA)
    parts["trajectory"] = (polyline_mesh(trajectory, radius=0.5), TRAJECTORY_RGBA)
    export_meshes(parts, path)


def write_run_outputs(out_dir: Path, world, result, summary: dict, v_sp: float,
                      movie: bool = False, picture: bool = True) -> dict[str, str]:
    """Write every output of a run into ``out_dir``; returns name → final path."""
    from planner.io.pictures import movie_run, plot_run

    out_dir = Path(out_dir)
    names = {"trajectory": "trajectory.csv", "path": "path.csv", "summary": "summary.json",
             "scene": "scene.glb"}
    if picture:
        names["picture"] = "plan.png"
    if movie:
        names["movie"] = "movie.gif"
    outputs = {k: str(out_dir / v) for k, v in names.items()}
    with staged_directory(out_dir) as stage:
        write_trajectory(stage / names["trajectory"], result.record)
        write_paths(stage / names["path"], result.plan)
        write_glb(stage / names["scene"], world, result.plan, result.record.arrays()["position"])
        if picture:
            plot_run(world, result, stage / names["picture"], v_sp)
        if movie:
            movie_run(world, result, stage / names["movie"])
        (stage / names["summary"]).write_text(
            json.dumps({**summary, "outputs": outputs}, indent=2, allow_nan=False, default=float)
        )
    return outputs
