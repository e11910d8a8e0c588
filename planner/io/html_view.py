"""An interactive 3D view of a run as one self-contained HTML page (plotly).

The page shows the vessel wall (a decimated open tube), the cells near the route, the
global path, the robot trajectory coloured by time, the start and the target (and, for a
survey, the waypoints), with a time slider that moves the robot along its track. Cells that
move — given per step through ``cells_over_time`` — are animated with it. plotly.js is
inlined and nothing is fetched from elsewhere, so the page works offline.

Coordinates are shown as in the PNG pictures (:func:`planner.io.pictures.view_points`):
display (z, x, y), so the vessel axis runs along the first axis. Lengths in a (the robot
radius, 0.5 µm), times in τ.
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from planner.io.moving_cells import cells_near, record_cells
from planner.io.pictures import view_points

#: Cells whose centre lies within this distance of the route (path or trajectory) are drawn, a.
CELL_RADIUS = 14.0
#: Most frames of the time slider.
MAX_FRAMES = 60
#: Byte budget for the per-frame cell vertices when cells move: fewer frames beyond it.
MOVING_CELLS_BUDGET_BYTES = 10_000_000
#: How much larger than plotly's fit a long vessel is drawn (orthographic view).
ORTHO_ZOOM = 2.6
#: Stable id of the plot's element, so the same run writes the same page byte for byte.
DIV_ID = "microbot-view"

_VESSEL_COLOR = "rgb(200,60,60)"
_CELL_COLOR = "rgb(180,20,30)"
_PATH_COLOR = "rgb(30,120,220)"


def _f32(a) -> np.ndarray:
    """float32 copies: plotly sends numpy arrays as base64 typed arrays, half the bytes."""
    return np.ascontiguousarray(np.asarray(a, dtype=np.float32))


def _xyz(points: np.ndarray) -> dict:
    """Display-order (z, x, y) columns of world points (N, 3) as plotly x, y, z."""
    p = _f32(view_points(np.asarray(points, dtype=float).reshape(-1, 3)))
    return {"x": p[:, 0], "y": p[:, 1], "z": p[:, 2]}


def _vessel_traces(vessel) -> list:
    """The wall as a faint decimated tube plus a few rings that make its shape readable."""
    import plotly.graph_objects as go

    from planner.geometry.mesh import vessel_mesh

    if vessel.is_free:
        return []
    if vessel.is_network or vessel.is_mesh:
        # No z-slice axis gives rings there: the lumen's surface alone shows the branches.
        return [_wall_trace(vessel_mesh(vessel, n_theta=24))]
    # ~120 slices along the axis and 32 around whatever the length: a few thousand triangles.
    wall = _wall_trace(vessel_mesh(vessel, n_theta=32, dz=max(2.0, vessel.length / 120.0)))
    z = np.linspace(0.0, vessel.length, 13)
    theta = np.linspace(0.0, 2 * np.pi, 41)
    r = vessel.section_radius(z)[:, None]
    off = vessel.axis_offset(z)
    ring = np.stack([off[:, :1] + r * np.cos(theta), off[:, 1:2] + r * np.sin(theta),
                     np.repeat(z[:, None], len(theta), axis=1)], axis=-1)
    # One trace for all rings, a NaN row between rings breaks the line.
    pts = np.concatenate([ring, np.full((len(z), 1, 3), np.nan)], axis=1).reshape(-1, 3)
    rings = go.Scatter3d(**_xyz(pts), mode="lines", line={"color": _VESSEL_COLOR, "width": 2},
                         opacity=0.35, name="wall rings", hoverinfo="skip", showlegend=False,
                         connectgaps=False)
    return [wall, rings]


def _wall_trace(mesh):
    """The vessel wall ``mesh`` (trimesh) as a faint surface."""
    import plotly.graph_objects as go

    faces = np.asarray(mesh.faces, dtype=np.uint32)
    return go.Mesh3d(**_xyz(mesh.vertices), i=faces[:, 0], j=faces[:, 1], k=faces[:, 2],
                     color=_VESSEL_COLOR, opacity=0.12, name="vessel wall", hoverinfo="skip",
                     flatshading=False, lighting={"ambient": 0.8, "diffuse": 0.3,
                                                  "specular": 0.0},
                     showlegend=True)


def _cells_vertices(cells) -> tuple[np.ndarray, np.ndarray]:
    """World vertices (V, 3) and faces (F, 3) of a coarse exact-shape mesh of ``cells``."""
    from planner.geometry.rbc import cells_mesh

    # A coarse mesh: hundreds of cells stay a few MB, and a 4-8 a cell needs few facets.
    mesh = cells_mesh(cells, n_radial=5, n_angle=12)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.uint32)


def _cells_trace(vertices: np.ndarray, faces: np.ndarray, count: int):
    import plotly.graph_objects as go

    return go.Mesh3d(**_xyz(vertices), i=faces[:, 0], j=faces[:, 1], k=faces[:, 2],
                     color=_CELL_COLOR, opacity=1.0, name=f"cells near the route ({count})",
                     hoverinfo="skip", flatshading=False, showlegend=True,
                     lighting={"ambient": 0.6, "diffuse": 0.7, "specular": 0.15,
                               "roughness": 0.6})


def _subset(cells, index: np.ndarray, centers=None, axes=None):
    from planner.geometry.rbc import Cells

    return Cells(cells.centers[index] if centers is None else centers[index],
                 cells.axes[index] if axes is None else axes[index], cells.scales[index])


def _frame_rows(n_rows: int, n_frames: int) -> np.ndarray:
    """Up to ``n_frames`` trajectory rows spread evenly over 0 … n_rows − 1, both ends kept."""
    return np.unique(np.linspace(0, n_rows - 1, max(2, min(n_frames, n_rows))).round().astype(int))


def build_view(world, path_points, trajectory, times, start, target=None, *,
               waypoints=None, visited=None, cells_over_time=None, cell_axes_over_time=None,
               title: str = "", path_label: str = "shortest path",
               cell_radius: float = CELL_RADIUS, max_frames: int = MAX_FRAMES):
    """The interactive view as a plotly ``Figure`` (see :func:`write_html_view`)."""
    import plotly.graph_objects as go

    traj = np.asarray(trajectory, dtype=float).reshape(-1, 3)
    t = np.asarray(times, dtype=float).reshape(-1)
    if len(t) != len(traj):
        raise ValueError(f"times has {len(t)} rows, trajectory {len(traj)}")
    path_points = np.asarray(path_points, dtype=float).reshape(-1, 3)
    route = np.concatenate([traj, path_points])
    cells = world.cells
    moving = None
    if cells_over_time is not None:
        moving = np.asarray(cells_over_time, dtype=float)
        if moving.shape != (len(traj), len(cells), 3):
            raise ValueError(f"cells_over_time has shape {moving.shape}, expected "
                             f"{(len(traj), len(cells), 3)} (trajectory rows, cells, 3)")
        moving_axes = (None if cell_axes_over_time is None
                       else np.asarray(cell_axes_over_time, dtype=float).reshape(moving.shape))
        # Cells that never move are drawn once, like static ones.
        if np.array_equal(moving, np.broadcast_to(moving[:1], moving.shape)) and (
                moving_axes is None
                or np.array_equal(moving_axes, np.broadcast_to(moving_axes[:1], moving.shape))):
            moving = None

    traces = _vessel_traces(world.vessel)
    cell_trace = None
    rows = _frame_rows(len(traj), max_frames) if len(traj) else np.zeros(0, dtype=int)
    if moving is None:
        near = cells_near(cells.centers, route, cell_radius)
    else:
        near = cells_near(moving[rows], route, cell_radius)
    if len(near):
        if moving is None:
            verts, faces = _cells_vertices(_subset(cells, near))
        else:
            last = rows[-1]
            verts, faces = _cells_vertices(_subset(
                cells, near, moving[last], None if moving_axes is None else moving_axes[last]))
            # Every frame carries its own vertices: cap the frames to a byte budget.
            per_frame = verts.size * 4
            keep = int(np.clip(MOVING_CELLS_BUDGET_BYTES // max(per_frame, 1), 2, max_frames))
            rows = _frame_rows(len(traj), keep)
        cell_trace = len(traces)
        traces.append(_cells_trace(verts, faces, len(near)))

    traces.append(go.Scatter3d(**_xyz(path_points), mode="lines", name=path_label,
                               line={"color": _PATH_COLOR, "width": 4, "dash": "dash"},
                               hoverinfo="skip"))
    t_end = float(t[-1]) if len(t) else 1.0
    # plotly.js cannot draw a legend swatch for a line coloured by an array (it warns on
    # the console), so the legend entry is a one-colour stand-in grouped with the line.
    traces.append(go.Scatter3d(x=[np.nan], y=[np.nan], z=[np.nan], mode="lines",
                               name="trajectory (colour: time)", legendgroup="trajectory",
                               line={"color": "rgb(33,145,140)", "width": 6},
                               hoverinfo="skip"))
    traces.append(go.Scatter3d(
        **_xyz(traj), mode="lines", name="trajectory", legendgroup="trajectory",
        showlegend=False,
        line={"color": t.tolist(), "colorscale": "Viridis", "width": 6, "cmin": 0.0,
              "cmax": max(t_end, 1e-9),
              "colorbar": {"title": {"text": "time (τ)"}, "len": 0.6, "thickness": 14}},
        customdata=_f32(t), hovertemplate="t = %{customdata:.3f} τ<extra>trajectory</extra>"))
    if waypoints is not None and len(waypoints):
        wp = np.asarray(waypoints, dtype=float).reshape(-1, 3)
        seen = (np.ones(len(wp), dtype=bool) if visited is None
                else np.asarray(visited, dtype=bool).reshape(-1))
        for mask, name, style in ((seen, "waypoint, visited",
                                   {"color": "rgb(40,160,60)", "size": 4, "symbol": "circle"}),
                                  (~seen, "waypoint, missed",
                                   {"color": "rgb(214,39,40)", "size": 5, "symbol": "x"})):
            if mask.any():
                traces.append(go.Scatter3d(**_xyz(wp[mask]), mode="markers", name=name,
                                           marker=style, hoverinfo="skip"))
    traces.append(go.Scatter3d(**_xyz(np.asarray(start, dtype=float)), mode="markers",
                               name="start", marker={"color": "black", "size": 6},
                               hoverinfo="name"))
    if target is not None:
        traces.append(go.Scatter3d(**_xyz(np.asarray(target, dtype=float)), mode="markers",
                                   name="target", hoverinfo="name",
                                   marker={"color": "rgb(255,127,14)", "size": 8,
                                           "symbol": "diamond"}))
    robot = len(traces)
    traces.append(go.Scatter3d(**_xyz(traj[-1:] if len(traj) else np.asarray(start)),
                               mode="markers", name="robot",
                               marker={"color": "rgb(250,180,20)", "size": 7,
                                       "line": {"color": "black", "width": 1}},
                               hoverinfo="name"))

    fig = go.Figure(data=traces)
    frames, steps = [], []
    for k, row in enumerate(rows):
        data, which = [go.Scatter3d(**_xyz(traj[row:row + 1]))], [robot]
        if moving is not None and cell_trace is not None:
            v, _ = _cells_vertices(_subset(cells, near, moving[row],
                                           None if moving_axes is None else moving_axes[row]))
            data.append(go.Mesh3d(**_xyz(v)))
            which.append(cell_trace)
        name = f"{k}"
        frames.append(go.Frame(data=data, traces=which, name=name))
        steps.append({"method": "animate", "label": f"{t[row]:.2f}",
                      "args": [[name], {"mode": "immediate", "frame": {"duration": 0,
                                                                        "redraw": True},
                                        "transition": {"duration": 0}}]})
    fig.frames = frames
    layout = _layout(world, route, title)
    if steps:
        layout["sliders"] = [{"active": len(steps) - 1, "steps": steps, "x": 0.08, "len": 0.9,
                              "y": 0.0, "currentvalue": {"prefix": "t (τ) = "},
                              "pad": {"t": 10}}]
        play = {"frame": {"duration": 80, "redraw": True}, "fromcurrent": False,
                "transition": {"duration": 0}}
        layout["updatemenus"] = [{"type": "buttons", "direction": "left", "x": 0.0, "y": 0.0,
                                  "xanchor": "left", "yanchor": "top", "pad": {"t": 10},
                                  "showactive": False,
                                  "buttons": [{"label": "▶", "method": "animate",
                                               "args": [None, play]},
                                              {"label": "❚❚", "method": "animate",
                                               "args": [[None], {"mode": "immediate",
                                                                 "frame": {"duration": 0,
                                                                           "redraw": False}}]}]}]
    fig.update_layout(**layout)
    return fig


def _layout(world, route: np.ndarray, title: str) -> dict:
    """Equal scales on the three axes, a camera from the side for a long vessel."""
    box = route if world.vessel.is_free else np.concatenate([route, np.array(world.vessel.bounds())])
    shown = view_points(box)
    lo, hi = shown.min(axis=0) - 3.0, shown.max(axis=0) + 3.0
    extent = np.maximum(hi - lo, 1e-6)
    aspect = extent / extent.max()
    elongated = extent[0] > 2.5 * max(extent[1], extent[2])
    if elongated:
        # A long tube is seen from its side and a little above, without perspective; an
        # orthographic view's zoom is the size of its box, which plotly otherwise fits for
        # any rotation (leaving the tube a third of the page's width).
        aspect = aspect * ORTHO_ZOOM
        eye = {"x": 0.05, "y": -1.0, "z": 0.45}
    else:
        eye = {"x": 1.3, "y": -1.3, "z": 0.8}

    def axis(label: str, i: int) -> dict:
        # Few ticks on the short axes of a long vessel: seen edge-on they would overlap.
        return {"title": {"text": label}, "range": [float(lo[i]), float(hi[i])],
                "nticks": 3 if elongated and i else 8, "backgroundcolor": "rgb(248,248,250)",
                "showspikes": False}

    return {
        "title": {"text": html.escape(title), "x": 0.5, "y": 0.985, "yanchor": "top",
                  "font": {"size": 15}},
        "scene": {"xaxis": axis("z (a)", 0), "yaxis": axis("x (a)", 1),
                  "zaxis": axis("y (a)", 2), "aspectmode": "manual",
                  "aspectratio": {"x": float(aspect[0]), "y": float(aspect[1]),
                                  "z": float(aspect[2])},
                  "camera": {"eye": eye, "up": {"x": 0, "y": 0, "z": 1},
                             "projection": {"type": "orthographic" if elongated
                                            else "perspective"}}},
        "legend": {"orientation": "h", "x": 0.5, "xanchor": "center", "y": 1.0,
                   "yanchor": "bottom", "bgcolor": "rgba(255,255,255,0.7)"},
        "margin": {"l": 0, "r": 0, "t": 70, "b": 0},
        "paper_bgcolor": "white",
    }


def write_html_view(path: str | Path, world, path_points, trajectory, times, start,
                    target=None, *, waypoints=None, visited=None, cells_over_time=None,
                    cell_axes_over_time=None, title: str = "",
                    path_label: str = "shortest path", cell_radius: float = CELL_RADIUS,
                    max_frames: int = MAX_FRAMES) -> None:
    """Write the interactive 3D view of a run as one offline HTML page, atomically.

    Parameters
    ----------
    path : str or Path
        The page to write (``.html``).
    world : World
        The vessel and its cells; only cells within ``cell_radius`` of the route are drawn.
    path_points : ndarray, shape (K, 3)
        The global path (a plan's shortest path, a survey's tour), a.
    trajectory : ndarray, shape (T, 3)
        Robot positions, row 0 the start, a.
    times : ndarray, shape (T,)
        Time of each trajectory row, τ (the trajectory's colour and the slider).
    start, target : array_like, shape (3,)
        Marked positions, a; ``target`` may be None (a survey has none).
    waypoints : ndarray, shape (W, 3), optional
        A survey's waypoints, a; ``visited`` (W,) bool splits them into visited and missed.
    cells_over_time : ndarray, shape (T, M, 3), optional
        Centres of the world's M cells at each trajectory row, a, for cells that move; the
        slider then moves them too (at most ``max_frames`` frames, fewer when the cell
        meshes would pass a few MB). ``cell_axes_over_time`` (T, M, 3) gives their unit axes
        (default: the world's, unchanged). Cells that never move are drawn once.
    title : str
        Shown literally above the view.
    path_label : str
        Legend entry of ``path_points``.
    cell_radius : float
        Cells whose centre is farther than this from every route point are left out, a.
    max_frames : int
        Most positions of the time slider.
    """
    from planner.util.atomic import write_bytes

    fig = build_view(world, path_points, trajectory, times, start, target,
                     waypoints=waypoints, visited=visited, cells_over_time=cells_over_time,
                     cell_axes_over_time=cell_axes_over_time, title=title,
                     path_label=path_label, cell_radius=cell_radius, max_frames=max_frames)
    page = fig.to_html(include_plotlyjs=True, full_html=True, auto_play=False,
                       div_id=DIV_ID, default_width="100%", default_height="100vh",
                       config={"displaylogo": False, "responsive": True,
                               "toImageButtonOptions": {"filename": Path(path).stem}})
    # UTF-8 whatever the locale: the page says so in its <meta charset> (τ, ▶ in the text).
    write_bytes(path, page.encode("utf-8"))


def write_run_view(path: str | Path, world, result, title: str = "", caption: str = "") -> None:
    """:func:`write_html_view` for a :class:`~planner.hierarchy.RunResult` (``plan --out``);
    ``caption`` follows the default title, in brackets.

    ``world`` is the world at the start; where cells move, the record's cells at every row
    move with the slider.
    """
    rec = result.record.arrays()
    moving = record_cells(result.record, len(world.cells))
    centers, axes = (None, None) if moving is None else moving
    write_html_view(path, world, result.plan.path, rec["position"], rec["t"],
                    rec["position"][0], result.plan.target,
                    cells_over_time=centers, cell_axes_over_time=axes,
                    title=title or f"{world.vessel.spec.describe()}: {result.controller} "
                    f"controller {'reached' if result.reached else 'did not reach'} the target in "
                    f"{result.steps} steps" + (f" ({caption})" if caption else ""))


def write_survey_view(path: str | Path, world, result, title: str = "") -> None:
    """:func:`write_html_view` for a survey result (``survey --out``): the trajectory, the
    tour's shortest path and the waypoints (visited or missed)."""
    rec = result.record.arrays()
    write_html_view(path, world, result.tour_path, rec["position"], rec["t"], result.start,
                    None, waypoints=result.waypoints, visited=result.visit_step >= 0,
                    path_label="tour (shortest path)",
                    title=title or f"Survey ({result.pattern}, {result.controller} controller)"
                    f" of the {world.vessel.spec.describe()}: {result.visited}/{len(result.waypoints)} waypoints visited, "
                    f"coverage {100 * result.coverage:.1f} %")
