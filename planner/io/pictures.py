"""Pictures of runs: a 3D view of the vessel, the cells near the route and the trajectory
coloured by time, beside the distance to the target against time; and an animated GIF.
Where cells move, the picture shows them at the last step with faded tracks of their centres,
and the GIF moves them frame by frame.

Axes are in a (the robot radius, 0.5 µm), time in τ.
"""

from __future__ import annotations

from pathlib import Path
import numpy as np

from planner.io.moving_cells import cells_near, record_cells, sample_rows, track_segments
from planner.io.plots import plt, save_figure

#: Cells whose centre lies within this distance of the route are drawn, a.
CELL_RADIUS = 14.0
#: Most sampled steps of a moving cell's track in the run picture.
TRACK_SAMPLES = 200
_CELL_RGB = (0.75, 0.1, 0.15)


def view_points(points: np.ndarray) -> np.ndarray:
    """World (x, y, z) → display (z, x, y): the vessel axis runs along the wide plot axis."""
    p = np.asarray(points, dtype=float)
    return p[..., [2, 0, 1]]


def draw_world(ax, world, route: np.ndarray, cell_radius: float = CELL_RADIUS,
                cell_alpha: float = 0.55, cells=None) -> None:
    """The vessel wall and the cells near ``route`` (P, 3), a.

    ``cells`` (a :class:`~planner.geometry.rbc.Cells`) replaces the world's cells, e.g. the
    moving cells at one step; ``Cells.empty()`` draws the wall alone.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    v = world.vessel
    if v.is_network or v.is_mesh:
        # No z-slice axis: the lumen's surface itself, faint, shows every branch.
        from planner.geometry.mesh import vessel_mesh

        wall = vessel_mesh(v, n_theta=24)
        if len(wall.faces) > 20_000:  # a big imported mesh: every n-th face still reads
            wall = wall.submesh([np.arange(0, len(wall.faces), len(wall.faces) // 20_000 + 1)],
                                append=True)
        ax.add_collection3d(Poly3DCollection(view_points(wall.vertices)[wall.faces],
                                             facecolor=(0.84, 0.15, 0.16, 0.05),
                                             edgecolor=(0.84, 0.15, 0.16, 0.06), linewidth=0.2))
    elif not v.is_free:
        z = np.linspace(0, v.length, 80)
        theta = np.linspace(0, 2 * np.pi, 40)
        r = v.section_radius(z)[:, None]
        off = v.axis_offset(z)
        x = off[:, :1] + r * np.cos(theta)[None]
        y = off[:, 1:2] + r * np.sin(theta)[None]
        ax.plot_surface(np.repeat(z[:, None], len(theta), 1), x, y, color="tab:red",
                        alpha=0.06, linewidth=0, shade=False)
        for k in range(0, len(z), 8):  # a few rings make the wall's shape readable
            ax.plot(np.full(len(theta), z[k]), x[k], y[k], color="tab:red", alpha=0.25, lw=0.6)
    draw_cells(ax, world.cells if cells is None else cells, route, cell_radius, cell_alpha)


def draw_cells(ax, cells, route: np.ndarray, cell_radius: float = CELL_RADIUS,
               cell_alpha: float = 0.55):
    """The cells (a ``Cells``) whose centre lies within ``cell_radius`` (a) of ``route``
    (P, 3), as one collection of triangles; returns it, or None where no cell is near."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from planner.geometry.rbc import Cells, cells_mesh

    near = cells_near(cells.centers, route, cell_radius)
    if not len(near):
        return None
    sub = Cells(cells.centers[near], cells.axes[near], cells.scales[near])
    mesh = cells_mesh(sub, n_radial=6, n_angle=14)
    tris = view_points(mesh.vertices)[mesh.faces]
    coll = Poly3DCollection(tris, facecolor=(*_CELL_RGB, cell_alpha), edgecolor="none")
    ax.add_collection3d(coll)
    return coll


def cells_at(world, moving, row: int):
    """The world's cells at record row ``row`` of ``moving`` = (centres, axes), each
    (T, M, 3); the scales stay the world's."""
    from planner.geometry.rbc import Cells

    centers, axes = moving
    return Cells(centers[row], axes[row], world.cells.scales)


def draw_tracks(ax, world, centers: np.ndarray, route: np.ndarray,
                cell_radius: float = CELL_RADIUS, box: np.ndarray | None = None) -> int:
    """Faded tracks of the moving cells that come within ``cell_radius`` (a) of ``route``.

    Parameters
    ----------
    centers : ndarray, shape (T, M, 3)
        Cell centres at every record row, a; at most :data:`TRACK_SAMPLES` rows are drawn.
    route : ndarray, shape (P, 3)
        a.
    box : ndarray, shape (2, 3), optional
        Display-order (z, x, y) corners outside which no segment is drawn (3D axes do not
        clip), a.

    Returns
    -------
    int
        How many cells' tracks were drawn.
    """
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    rows = sample_rows(len(centers), TRACK_SAMPLES)
    near = cells_near(centers[rows], route, cell_radius)
    if not len(near):
        return 0
    lo, hi = world.vessel.bounds() if not world.vessel.is_free else (None, None)
    span = 0.0 if lo is None else float(np.max(np.asarray(hi) - np.asarray(lo)))
    seg = view_points(track_segments(centers[rows][:, near], span))
    if box is not None:
        inside = ((seg >= box[0]) & (seg <= box[1])).all(axis=(1, 2))
        seg = seg[inside]
    if len(seg):
        ax.add_collection3d(Line3DCollection(seg, colors=[(*_CELL_RGB, 0.3)], linewidths=0.6,
                                             label="cell tracks (centres)"))
    return len(near)


def equal_box(ax, points: np.ndarray, pad: float = 5.0) -> np.ndarray:
    """Equal scales on the three axes, around the given (display-order) points; returns the
    box's corners (2, 3)."""
    lo, hi = points.min(axis=0) - pad, points.max(axis=0) + pad
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-6)))
    return np.array([lo, hi])


#: The run picture's layout (figure inches; rectangles in figure fractions): a wide 3D panel
#: (:func:`panel_3d`) above a panel against time, the colour bar at the right.
RUN_FIGSIZE = (13, 8.5)
RUN_TIME_PANEL = (0.07, 0.07, 0.86, 0.27)
RUN_COLORBAR = (0.94, 0.5, 0.012, 0.35)


def panel_3d(points: np.ndarray) -> tuple[float, float, float, float]:
    """Figure rectangle of the 3D panel, wider than the figure for a long vessel.

    matplotlib fits the whole rotatable box inside a square in its axes, so a vessel ten
    times longer than wide would fill a thin strip in the middle; the axes may overhang the
    figure (in both directions: the square follows the shorter side) since nothing is drawn
    outside the box.
    """
    extent = np.sort(np.ptp(points, axis=0))[::-1]
    elongation = extent[0] / max(extent[1], 1e-6)
    grow = float(np.clip(elongation / 2.5, 1.0, 3.0))
    width, height = 1.08 * grow, 0.62 * grow
    return (0.46 - width / 2, 0.67 - height / 2, width, height)


def route_figure(extent: np.ndarray):
    """A figure in the run picture's layout: ``(fig, ax3d, ax_time)``.

    ``extent`` (P, 3), a: the world points the 3D panel must show (its rectangle comes from
    :func:`panel_3d`); the colour bar goes at :data:`RUN_COLORBAR`.
    """
    fig = plt.figure(figsize=RUN_FIGSIZE)
    ax = fig.add_axes(panel_3d(extent), projection="3d")
    ax.patch.set_alpha(0)  # the panel may overhang the one below
    return fig, ax, fig.add_axes(RUN_TIME_PANEL)


def side_view(ax, world=None) -> None:
    """Look across the vessel's axis, without perspective: the axis ticks line up with it.

    A network or mesh vessel whose branches spread more along x than along y is seen from
    above (along y) instead, so that its branches lie side by side, not one behind another.
    """
    elev = 16
    v = None if world is None else world.vessel
    if v is not None and (v.is_network or v.is_mesh):
        lo, hi = v.bounds()
        if hi[0] - lo[0] > hi[1] - lo[1]:
            elev = 75
    ax.view_init(elev=elev, azim=-86)
    ax.set_proj_type("ortho")


def label_axes(ax) -> None:
    from matplotlib.ticker import MaxNLocator

    ax.set_xlabel("z (a)", labelpad=10)
    ax.set_ylabel("x (a)")
    ax.set_zlabel("y (a)")
    for axis in (ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(3))


def plot_run(world, result, path: str | Path, v_sp: float, title: str = "",
             caption: str = "") -> None:
    """The run picture (PNG): 3D route through the vessel, and distance to target vs time.

    ``caption`` (text printed as it is) follows the default title, in brackets.

    ``v_sp`` (a/τ) marks the time the shortest path takes at full speed, the lower bound.
    Where cells move, those near the route are drawn at the last step, with faded tracks.
    """
    rec = result.record.arrays()
    traj, t, dist = rec["position"], rec["t"], rec["distance"]
    route = np.concatenate([traj, result.plan.path])
    moving = record_cells(result.record, len(world.cells))
    fig, ax, ax2 = route_figure(route if world.vessel.is_free
                                else np.array(world.vessel.bounds()))
    draw_world(ax, world, route, cells=None if moving is None else cells_at(world, moving, -1))
    ax.plot(*view_points(result.plan.path).T, color="tab:blue", lw=1.2, ls="--", label="shortest path")
    sc = ax.scatter(*view_points(traj).T, c=t, cmap="viridis", s=3, depthshade=False)
    ax.scatter(*view_points(traj[0]), color="black", s=30, marker="o", label="start")
    ax.scatter(*view_points(result.plan.target), color="tab:orange", s=80, marker="*", label="target")
    box = route if world.vessel.is_free else np.concatenate([route, np.array(world.vessel.bounds())])
    corners = equal_box(ax, view_points(box))
    if moving is not None:
        draw_tracks(ax, world, moving[0], route, box=corners)
    label_axes(ax)
    side_view(ax, world)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper left", fontsize=9, bbox_to_anchor=(0.05, 0.95))
    cb = fig.colorbar(sc, cax=fig.add_axes(RUN_COLORBAR))
    cb.set_label("time (τ)")
    # A figure title: the 3D axes may overhang the figure, and their own title with them.
    vessel = literal(world.vessel.spec.describe())
    fig.suptitle(title or f"{vessel}: {result.controller} controller "
                 f"{'reached' if result.reached else 'did not reach'} the target"
                 + (cells_caption(len(world.cells), moving is not None))
                 + (f" ({literal(caption)})" if caption else ""),
                 y=0.98)
    ax2.plot(t, dist, color="tab:green", lw=1.5)
    if result.plan.length > 0 and v_sp > 0:
        t_min = result.plan.length / v_sp
        ax2.axvline(t_min, color="gray", ls=":", lw=1,
                    label=f"shortest path at v_sp: {t_min:.2f} τ")
    ax2.axhline(2.0, color="tab:orange", ls="--", lw=1, label="success radius (2 a)")
    ax2.set_xlabel("time (τ)")
    ax2.set_ylabel("distance to target (a)")
    ax2.set_ylim(bottom=0)
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=9)
    ratio = "—" if result.time_ratio is None else f"{result.time_ratio:.2f}"
    ax2.set_title(f"{result.steps} steps, time ratio {ratio}, {result.collisions} collisions, "
                  f"{result.replans} re-plans", fontsize=10)
    save_figure(fig, path, tight=False)


def literal(text: str) -> str:
    """``text`` as matplotlib prints it literally: a ``$`` in a file name would otherwise open
    mathtext (and an unbalanced one fail the whole picture)."""
    return text.replace("$", r"\$")


def cells_caption(n_cells: int, moving: bool) -> str:
    """What the title says of the cells shown (nothing in a vessel without cells)."""
    if not n_cells:
        return ""
    if moving:
        return (f" (moving cells within {CELL_RADIUS:g} a of the route: at the last step, "
                "faded tracks of their centres)")
    return f" (cells within {CELL_RADIUS:g} a of the route shown)"


def movie_run(world, result, path: str | Path, frames: int = 80, fps: int = 12) -> None:
    """An animated GIF of the run: the robot's track growing along the route; moving cells
    are drawn at each frame's step (those near the route then)."""
    from planner.geometry.rbc import Cells

    rec = result.record.arrays()
    traj = rec["position"]
    route = np.concatenate([traj, result.plan.path])
    moving = record_cells(result.record, len(world.cells))
    fig = plt.figure(figsize=(6.4, 6.4))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    draw_world(ax, world, route, cells=None if moving is None else Cells.empty())
    ax.plot(*view_points(result.plan.path).T, color="tab:blue", lw=1, ls="--")
    ax.scatter(*view_points(result.plan.target), color="tab:orange", s=60, marker="*")
    box = route if world.vessel.is_free else np.concatenate([route, np.array(world.vessel.bounds())])
    equal_box(ax, view_points(box))
    label_axes(ax)
    animate_track(fig, ax, traj, lambda i: f"t = {rec['t'][i]:.2f} τ", path, frames, fps,
                  color="tab:green",
                  on_frame=None if moving is None else cells_redrawer(ax, world, moving, route))


def cells_redrawer(ax, world, moving, route: np.ndarray):
    """A frame hook for :func:`animate_track`: at record row i, the moving cells near
    ``route`` (P, 3, a) at that row replace those of the frame before.

    ``moving`` = (centres, axes), each (T, M, 3), as :func:`record_cells` gives them.
    """
    shown = [None]

    def redraw(i: int) -> None:
        if shown[0] is not None:
            shown[0].remove()
        shown[0] = draw_cells(ax, cells_at(world, moving, i), route)

    return redraw


def animate_track(fig, ax, traj: np.ndarray, caption, path: str | Path, frames: int, fps: int,
                  color: str = "tab:green", zorder: float = 2, on_frame=None) -> None:
    """Animate a trajectory (T, 3) growing over a drawn 3D scene and save it as a GIF.

    ``caption(i)`` gives the title at trajectory row i; ``on_frame(i)``, when given, is
    called first at each frame (to redraw what moves with the robot, e.g. cells).
    """
    from matplotlib.animation import FuncAnimation

    (line,) = ax.plot([], [], [], color=color, lw=1.5, zorder=zorder)
    (dot,) = ax.plot([], [], [], "o", color="black", ms=4, zorder=zorder + 1)
    title = ax.set_title("")
    idx = np.unique(np.linspace(0, len(traj) - 1, frames).astype(int))
    shown = view_points(traj)

    def draw(k: int):
        i = idx[k]
        if on_frame is not None:
            on_frame(i)
        line.set_data_3d(shown[: i + 1, 0], shown[: i + 1, 1], shown[: i + 1, 2])
        dot.set_data_3d(shown[i : i + 1, 0], shown[i : i + 1, 1], shown[i : i + 1, 2])
        title.set_text(caption(i))
        return line, dot, title

    anim = FuncAnimation(fig, draw, frames=len(idx), blit=False)
    save_animation(anim, path, fps)
    plt.close(fig)


def save_animation(anim, path: str | Path, fps: int = 12, dpi: int = 80) -> None:
    """Write an animation as a GIF, atomically.

    Pillow picks the format from the file name and matplotlib (3.8+) refuses a ``format``
    argument per frame, so the temporary file keeps the ``.gif`` suffix.
    """
    from matplotlib.animation import PillowWriter

    from planner.util.atomic import atomic_path

    path = Path(path)
    with atomic_path(path, suffix=path.suffix or ".gif") as tmp:
        anim.save(str(tmp), writer=PillowWriter(fps=fps), dpi=dpi)

