"""What ``microbot survey --out DIR`` leaves: the flight, the tour, a summary, a picture, a 3D
scene and (optionally) a movie — written into a staging folder and moved into place only when
all succeeded.

Files
-----
trajectory.csv
    One row per recorded control step (row 0 the start): the run columns of
    :data:`planner.io.outputs.TRAJECTORY_COLUMNS` (``distance`` is to the waypoint being flown
    to) plus ``waypoint`` (its tour index) and ``coverage`` (fraction seen so far).
waypoints.csv
    The tour in flying order: ``order, x, y, z, visited, visit_step, visit_time, leg_length,
    leg_lattice_length`` (the leg ends at the waypoint; lengths a, time τ).
tour.csv
    The tour's shortest path as a polyline, ``index, x, y, z``.
summary.json, survey.png, scene.glb (parts vessel, cells, tour, waypoints, trajectory),
movie.gif.

Lengths in a, times in τ.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from planner.evaluation.sweeps import SURVEY_COLUMNS
from planner.io.outputs import TRAJECTORY_COLUMNS, scene_parts, write_trajectory
from planner.io.plots import plt, save_figure
from planner.util.atomic import staged_directory
from planner.util.jsonsafe import json_safe

SURVEY_TRAJECTORY_COLUMNS = TRAJECTORY_COLUMNS + ["waypoint", "coverage"]
WAYPOINT_COLUMNS = ["order", "x", "y", "z", "visited", "visit_step", "visit_time",
                    "leg_length", "leg_lattice_length"]
TOUR_COLUMNS = ["index", "x", "y", "z"]
WAYPOINT_RGBA = (40, 160, 60, 255)


def write_survey_trajectory(path: Path, result) -> None:
    """The run's trajectory columns, then each row's waypoint (tour index) and coverage."""
    write_trajectory(path, result.record, {"waypoint": result.row_waypoint,
                                           "coverage": result.coverage_curve})


def write_waypoints(path: Path, result, control_dt: float) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(WAYPOINT_COLUMNS)
        for k, p in enumerate(result.waypoints):
            step = int(result.visit_step[k])
            w.writerow([k, *map(float, p), int(step >= 0), step,
                        step * control_dt if step >= 0 else "", float(result.leg_lengths[k]),
                        float(result.leg_lattice_lengths[k])])


def write_tour(path: Path, result) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TOUR_COLUMNS)
        for i, p in enumerate(result.tour_path):
            w.writerow([i, *map(float, p)])


def write_survey_glb(path: Path, world, result) -> None:
    """Named parts: vessel, cells, tour, waypoints, trajectory."""
    import trimesh

    from planner.io.scene_export import export_meshes

    ball = trimesh.creation.icosphere(subdivisions=1, radius=1.2)
    balls = [ball.copy().apply_translation(p) for p in result.waypoints]
    markers = {"waypoints": (trimesh.util.concatenate(balls), WAYPOINT_RGBA)}
    export_meshes(scene_parts(world, result.tour_path, result.record.arrays()["position"],
                              route_name="tour", markers=markers), path)


def plot_survey(world, result, path, title: str = "") -> None:
    """The survey picture: the vessel with the tour and the trajectory (3D), beside the
    coverage against time with the lower bound marked."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    from planner.io.pictures import (RUN_COLORBAR, draw_world, equal_box, label_axes, literal,
                                     route_figure, side_view, view_points)

    rec = result.record.arrays()
    traj, t = rec["position"], rec["t"]

    bounds = np.array(world.vessel.bounds())
    lo, hi = bounds
    # A long vessel gets the run picture's layout (the 3D view across the figure, the
    # coverage below it); a stubby one sits beside its coverage.
    long = (hi[2] - lo[2]) > 2.0 * max(hi[0] - lo[0], hi[1] - lo[1])
    if long:
        fig, ax, ax2 = route_figure(bounds)
        cax = RUN_COLORBAR
    else:
        fig = plt.figure(figsize=(14, 7.2))
        ax = fig.add_axes((-0.04, 0.02, 0.64, 0.9), projection="3d")
        ax2 = fig.add_axes((0.68, 0.12, 0.3, 0.74))
        cax = (0.55, 0.25, 0.01, 0.5)
    # Faint cells: in a survey they fill the picture, and the route is what it is about, so
    # the route is drawn over them (no depth sorting) in its true colours.
    ax.computed_zorder = False
    draw_world(ax, world, np.concatenate([traj, result.tour_path]), cell_radius=20.0,
                cell_alpha=0.12)
    ax.plot(*view_points(result.tour_path).T, color="tab:blue", lw=1.2, ls="--", alpha=0.9,
            label="tour (shortest path)", zorder=3)
    norm = Normalize(0.0, max(float(t[-1]) if len(t) else 1.0, 1e-9))
    shown = view_points(traj)
    if len(shown) > 1:
        segs = np.stack([shown[:-1], shown[1:]], axis=1)
        ax.add_collection3d(Line3DCollection(segs, colors=plt.cm.viridis(norm(t[1:])),
                                             linewidths=1.6, zorder=4))
    sc = ScalarMappable(norm=norm, cmap="viridis")
    ax.plot([], [], color=plt.cm.viridis(0.6), lw=1.6, label="trajectory (colour: time)")
    seen = result.visit_step >= 0
    if seen.any():
        ax.scatter(*view_points(result.waypoints[seen]).T, color="tab:green", s=28, marker="o",
                   edgecolor="black", linewidth=0.4, depthshade=False, label="waypoint, visited",
                   zorder=5)
    if (~seen).any():
        ax.scatter(*view_points(result.waypoints[~seen]).T, color="tab:red", s=40, marker="X",
                   depthshade=False, label="waypoint, missed", zorder=5)
    ax.scatter(*view_points(result.start), color="black", s=50, marker="o", label="start", zorder=6)
    equal_box(ax, view_points(np.concatenate([traj, result.tour_path, bounds])), pad=3.0)
    label_axes(ax)
    if long:
        side_view(ax, world)
        # The 3D panel overhangs the figure: the legend goes on the figure, as in plot_run.
        handles, labels = ax.get_legend_handles_labels()
        fig.legend(handles, labels, loc="upper left", fontsize=10, bbox_to_anchor=(0.05, 0.95))
    else:
        ax.view_init(elev=18, azim=-70)
        ax.legend(loc="upper left", fontsize=10, bbox_to_anchor=(0.06, 1.0))
    cb = fig.colorbar(sc, cax=fig.add_axes(cax))
    cb.set_label("time (τ)", fontsize=11)

    ax2.plot(t, 100 * result.coverage_curve, color="tab:green", lw=2)
    lb = result.lower_bound_time
    if np.isfinite(lb) and lb > 0:
        ax2.axvline(lb, color="gray", ls=":", lw=1.5, label=f"lower bound {lb:.1f} τ")
        ax2.axvline(1.5 * lb, color="tab:orange", ls="--", lw=1.2,
                    label=f"1.5 × lower bound {1.5 * lb:.1f} τ")
    ax2.axhline(95, color="tab:red", ls="--", lw=1, label="95 % coverage")
    ax2.set_xlabel("time (τ)", fontsize=12)
    ax2.set_ylabel("feasible volume seen by the sensor (%)", fontsize=12)
    ax2.set_ylim(0, 101)
    ax2.set_xlim(0, max(float(t[-1]) if len(t) else 0.0, 1.5 * lb if np.isfinite(lb) else 0.0)
                 * 1.02 + 1e-9)
    ax2.grid(alpha=0.3)
    ax2.tick_params(labelsize=11)
    ax2.legend(fontsize=10, loc="lower right")
    ratio = result.time_ratio
    ax2.set_title(f"coverage {100 * result.coverage:.1f} % in {result.time:.1f} τ"
                  + (f" ({ratio:.2f} × lower bound)" if ratio is not None else ""), fontsize=12)
    vessel = literal(world.vessel.spec.describe())
    fig.suptitle(title or f"Survey ({result.pattern}, {result.controller} controller): {vessel}, "
                 f"{len(world.cells)} cells, {result.visited}/{len(result.waypoints)} waypoints "
                 f"visited, {result.steps} steps", fontsize=13, x=0.5, y=0.985)
    save_figure(fig, path, dpi=130, tight=not long)  # a long layout keeps its own size


def movie_survey(world, result, path, frames: int = 90, fps: int = 12) -> None:
    """An animated GIF of the survey: the track growing, with the coverage so far."""
    from planner.io.pictures import draw_world, equal_box, label_axes, view_points, animate_track

    rec = result.record.arrays()
    traj = rec["position"]
    fig = plt.figure(figsize=(7, 6.4))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    ax.computed_zorder = False  # the track over the (faint) cells, as in the picture
    draw_world(ax, world, np.concatenate([traj, result.tour_path]), cell_radius=20.0,
                cell_alpha=0.12)
    ax.scatter(*view_points(result.waypoints).T, color="tab:green", s=12, depthshade=False,
               zorder=3)
    equal_box(ax, view_points(np.concatenate([traj, np.array(world.vessel.bounds())])))
    label_axes(ax)
    ax.view_init(elev=18, azim=-70)
    animate_track(
        fig, ax, traj,
        lambda i: f"t = {rec['t'][i]:.1f} τ, coverage {100 * result.coverage_curve[i]:.0f} %",
        path, frames, fps, color="tab:blue", zorder=4)


def write_survey_outputs(out_dir: Path, world, result, summary: dict, control_dt: float,
                         movie: bool = False) -> dict[str, str]:
    """Write every survey output into ``out_dir`` (atomically, all or nothing); returns
    name → final path."""
    from planner.io.html_view import write_survey_view

    out_dir = Path(out_dir)
    names = {"trajectory": "trajectory.csv", "waypoints": "waypoints.csv", "tour": "tour.csv",
             "summary": "summary.json", "picture": "survey.png", "scene": "scene.glb",
             "view": "view.html"}
    if movie:
        names["movie"] = "movie.gif"
    outputs = {k: str(out_dir / v) for k, v in names.items()}
    with staged_directory(out_dir) as stage:
        write_survey_trajectory(stage / names["trajectory"], result)
        write_waypoints(stage / names["waypoints"], result, control_dt)
        write_tour(stage / names["tour"], result)
        write_survey_glb(stage / names["scene"], world, result)
        plot_survey(world, result, stage / names["picture"])
        write_survey_view(stage / names["view"], world, result)
        if movie:
            movie_survey(world, result, stage / names["movie"])
        (stage / names["summary"]).write_text(json.dumps(
            json_safe({**summary, "outputs": outputs}), indent=2, allow_nan=False,
            default=float))
    return outputs


def write_survey_sweep(out_dir: Path, result: dict) -> dict[str, str]:
    """``survey --seeds``: ``runs.csv`` (one row per seed) and ``summary.json``, atomically."""
    out_dir = Path(out_dir)
    outputs = {"runs": str(out_dir / "runs.csv"), "summary": str(out_dir / "summary.json")}
    with staged_directory(out_dir) as stage:
        with open(stage / "runs.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=SURVEY_COLUMNS, extrasaction="ignore")
            w.writeheader()
            w.writerows(result["runs"])
        (stage / "summary.json").write_text(json.dumps(
            json_safe({**result, "outputs": outputs}), indent=2, allow_nan=False,
            default=float))
    return outputs
