"""What a run leaves in its output folder: trajectory and path CSVs, a summary JSON, a
picture, a GLB scene, (optionally) a movie and, where cells move, their centres and axes at
every step (``cells.csv``). Written into a staging folder and moved into place only when all
succeeded, so a failed run leaves nothing half-written."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Optional

import numpy as np

from planner.io.moving_cells import record_cells, write_cells
from planner.util.atomic import staged_directory

#: x, y, z are the truth; observed_* where the controllers believed the robot to be (the same
#: unless ``robot.tracking`` is set).
TRAJECTORY_COLUMNS = ["step", "t", "x", "y", "z", "px", "py", "pz", "w1", "w2", "proxy_x",
                      "proxy_y", "proxy_z", "distance", "collisions", "replanned", "observed_x",
                      "observed_y", "observed_z"]
PATH_COLUMNS = ["kind", "index", "x", "y", "z"]


def write_trajectory(path: Path, record, extra: Optional[dict[str, np.ndarray]] = None) -> None:
    """One row per record row (row 0 the start): :data:`TRAJECTORY_COLUMNS`, then ``extra``.

    Parameters
    ----------
    path : Path
    record : RunRecord
    extra : dict, optional
        More columns, name → values, shape (rows,), written after the run's own (integer
        arrays as integers).
    """
    r = record.arrays()
    # A record without beliefs (written by hand, or from before tracking) believed the truth.
    observed = r["observed"] if len(r["observed"]) == len(r["t"]) else r["position"]
    extra = extra or {}
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRAJECTORY_COLUMNS + list(extra))
        for k in range(len(r["t"])):
            w.writerow([k, r["t"][k], *r["position"][k], *r["orientation"][k], *r["action"][k],
                        *r["proxy"][k], r["distance"][k], r["collisions"][k],
                        int(r["replans"][k]), *observed[k],
                        *(values[k] for values in extra.values())])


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


def scene_parts(world, route: np.ndarray, trajectory: np.ndarray, route_name: str = "path",
                markers: Optional[dict] = None) -> dict:
    """The named parts of a run's scene file, in order: vessel, cells, the route (a tube,
    ``route_name``), ``markers`` and the trajectory (a thicker tube).

    Parameters
    ----------
    world : World
    route : ndarray, shape (P, 3)
        The planned route, a.
    trajectory : ndarray, shape (T, 3)
        The robot's centres, a.
    route_name : str
    markers : dict, optional
        More parts, name → ``(trimesh.Trimesh, rgba)``.
    """
    from planner.geometry.mesh import polyline_mesh
    from planner.io.scene_export import PATH_RGBA, TRAJECTORY_RGBA, world_parts

    parts = world_parts(world)
    parts[route_name] = (polyline_mesh(route, radius=0.35), PATH_RGBA)
    parts.update(markers or {})
    parts["trajectory"] = (polyline_mesh(trajectory, radius=0.5), TRAJECTORY_RGBA)
    return parts


def write_glb(path: Path, world, plan, trajectory: np.ndarray) -> None:
    """The run's scene file: vessel, cells, path, trajectory."""
    from planner.io.scene_export import export_meshes

    export_meshes(scene_parts(world, plan.path, trajectory), path)


def write_run_outputs(out_dir: Path, world, result, summary: dict, v_sp: float,
                      movie: bool = False, picture: bool = True,
                      caption: str = "") -> dict[str, str]:
    """Write every output of a run into ``out_dir``; returns name → final path.

    ``caption``, if given, is added to the titles of ``plan.png`` and ``view.html``.

    ``world`` is the world at the start. Where cells move (the record carries their centres
    and axes per row), ``cells.csv`` (key ``"cells"``) holds them at every control step, the
    steps of ``trajectory.csv``, and the pictures and the view show them moving.
    """
    from planner.io.html_view import write_run_view
    from planner.io.pictures import movie_run, plot_run

    out_dir = Path(out_dir)
    names = {"trajectory": "trajectory.csv", "path": "path.csv", "summary": "summary.json",
             "scene": "scene.glb"}
    if picture:
        names["picture"] = "plan.png"
        names["view"] = "view.html"
    if movie:
        names["movie"] = "movie.gif"
    moving = record_cells(result.record, len(world.cells))
    if moving is not None:
        names["cells"] = "cells.csv"
    outputs = {k: str(out_dir / v) for k, v in names.items()}
    with staged_directory(out_dir) as stage:
        write_trajectory(stage / names["trajectory"], result.record)
        write_paths(stage / names["path"], result.plan)
        if moving is not None:
            write_cells(stage / names["cells"], *moving, world.cells.scales)
        write_glb(stage / names["scene"], world, result.plan, result.record.arrays()["position"])
        if picture:
            plot_run(world, result, stage / names["picture"], v_sp, caption=caption)
            write_run_view(stage / names["view"], world, result, caption=caption)
        if movie:
            movie_run(world, result, stage / names["movie"])
        (stage / names["summary"]).write_text(
            json.dumps({**summary, "outputs": outputs}, indent=2, allow_nan=False, default=float)
        )
    return outputs
