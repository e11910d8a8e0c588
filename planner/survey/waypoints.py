"""Waypoints: where the robot must go so that its sensor frames sweep the free volume.

``pattern='tour'``: the start's connected component of the lattice (docs/method.md §6) is
tiled by a box grid of cells with sides at most ``s`` (default ``2 × reach``, the sensor's full
width; reach = U W / 2 = 13.75 a), and each occupied cell's waypoint is its node nearest the
cell's node centroid. A cell whose nodes all lie within ``reach - visit_radius`` of another
waypoint (a sliver at a curved wall) gets none. So every node lies within ``s / 2`` of its
cell's centre along each axis, and either shares its cell with a waypoint (within one cell
side ``<= s`` of it along each axis) or lies within ``reach - visit_radius`` of one.
``pattern='helix'`` instead puts waypoints on concentric helices about the axis, like the SI's
movie: one helix per annulus of width ``<= s`` (default ``√2 × reach`` for the helix: at the
sensor's width it leaves gaps, ~93 % coverage), pitch ``s``, alternately up and down, snapped
to the nearest node.

Units: lengths a.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from planner.config import ROBOT_RADIUS
from planner.survey.config import SurveyConfig, SurveyError


def component_mask(lattice, node: int) -> np.ndarray:
    """Nodes connected to ``node``, bool shape (N,)."""
    _, labels = connected_components(lattice.graph, directed=False)
    return labels == labels[int(node)]


def cell_grid(extent: np.ndarray, cell: float) -> np.ndarray:
    """Fewest cells per axis whose sides, tiling ``extent`` (3,) a exactly, stay <= ``cell``
    (no sliver cells at the ends of the box). int64 (3,)."""
    extent = np.maximum(np.asarray(extent, dtype=float), 1e-9)
    return np.maximum(np.ceil(extent / cell - 1e-9), 1).astype(np.int64)


def grid_waypoints(lattice, members: np.ndarray, cell: float, cover_radius: float) -> np.ndarray:
    """One waypoint node per occupied cell of a box grid with sides close to ``cell``.

    The grid tiles the members' bounding box exactly with sides <= ``cell`` (:func:`cell_grid`);
    each occupied cell's waypoint is its member node nearest the cell's member centroid. Cells
    left with a sliver of nodes (at a curved wall) are dropped, smallest first, while every
    node of the cells dropped so far stays within ``cover_radius`` of a kept waypoint. So each
    member node either shares its cell with a waypoint (within one cell side ``<= cell`` of it
    along each axis) or lies within ``cover_radius`` of one.

    Parameters
    ----------
    lattice : Lattice
    members : ndarray of bool, shape (N,)
        The nodes to cover (the start's component).
    cell : float
        Largest cell side s, a.
    cover_radius : float
        A cell whose every node lies within this distance of another kept waypoint gets no
        waypoint of its own, a.

    Returns
    -------
    ndarray of int64, shape (K,)
        Waypoint node ids, ordered by cell.
    """
    nodes = np.flatnonzero(members)
    if nodes.size == 0:
        return nodes
    pos = lattice.positions(nodes)
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    n = cell_grid(hi - lo, cell)
    side = np.maximum(hi - lo, 1e-9) / n
    ijk = np.minimum(np.floor((pos - lo) / side).astype(np.int64), n - 1)
    key = np.ravel_multi_index(ijk.T, tuple(n))
    cells, owner, counts = np.unique(key, return_inverse=True, return_counts=True)
    centroid = np.stack([np.bincount(owner, pos[:, a], len(cells)) for a in range(3)], 1)
    centroid /= counts[:, None]
    d2 = ((pos - centroid[owner]) ** 2).sum(axis=1)
    order = np.lexsort((d2, owner))  # by cell, nearest-to-centroid first
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rep = order[first]
    wp_pos = pos[rep]
    # Drop slivers, smallest first, while someone else's waypoint still covers them.
    by_cell = np.split(order, np.cumsum(counts)[:-1])
    keep = np.ones(len(cells), dtype=bool)
    tree = cKDTree(wp_pos)
    k = min(len(cells), 8)
    dropped = np.zeros(0, dtype=np.int64)  # nodes of the cells dropped so far
    for c in np.argsort(counts, kind="stable"):
        if keep.sum() <= 1:
            break
        # The cells dropped before may lean on c: they must stay covered without it.
        test = np.concatenate([by_cell[c], dropped])
        _, idx = tree.query(pos[test], k=k, distance_upper_bound=cover_radius)
        idx = idx.reshape(len(test), -1)
        ok = (idx < len(cells)) & (idx != c)
        ok[ok] = keep[idx[ok]]
        if ok.any(axis=1).all():
            keep[c] = False
            dropped = test
    return nodes[rep[keep]]


def helix_points(vessel, cell: float, step: float, margin: float) -> np.ndarray:
    """Points on concentric helices about the vessel's axis, in flying order, shape (M, 3).

    One helix per annulus of width <= ``cell`` (radii at the annuli's middles, scaled with the
    local section radius), pitch ``cell``, from ``margin`` to ``L - margin``; the innermost
    goes up, the next down, and so on. Points are ``step`` apart along each helix (a).
    """
    length = vessel.length
    r_max = vessel.max_radius() - ROBOT_RADIUS
    rings = max(1, int(math.ceil(r_max / cell)))
    z0, z1 = min(margin, 0.5 * length), max(length - margin, 0.5 * length)
    out = []
    for k in range(rings):
        frac = (2 * k + 1) / (2 * rings)
        # Dense samples, then every ``step`` of arc length.
        turns = max((z1 - z0) / cell, 1e-9)
        n = int(max(64, 64 * turns * max(1.0, frac * r_max / cell)))
        z = np.linspace(z0, z1, n)
        theta = 2 * np.pi * (z - z0) / cell + k * np.pi / rings
        rho = frac * (vessel.section_radius(z) - ROBOT_RADIUS)
        off = vessel.axis_offset(z)
        pts = np.stack([off[:, 0] + rho * np.cos(theta), off[:, 1] + rho * np.sin(theta), z], 1)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        picks = np.searchsorted(arc, np.arange(0.0, arc[-1] + 1e-9, step))
        picks = np.unique(np.append(picks[picks < n], n - 1))
        pts = pts[picks]
        out.append(pts if k % 2 == 0 else pts[::-1])
    return np.concatenate(out)


def snap_points(lattice, members: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    """Nearest member node within ``radius`` of each point (points with none are dropped),
    consecutive repeats removed; int64 (K,)."""
    picked = []
    for p in np.asarray(points, dtype=float):
        ids, _ = lattice.candidates(p, radius)
        ids = ids[members[ids]]
        if ids.size and (not picked or picked[-1] != ids[0]):
            picked.append(int(ids[0]))
    return np.asarray(picked, dtype=np.int64)


def place_stops(lattice, members: np.ndarray, start_node: int, cfg: SurveyConfig,
                vessel) -> np.ndarray:
    """The start node followed by the pattern's waypoint nodes, int64 (K + 1,).

    Parameters
    ----------
    lattice : Lattice
    members : ndarray of bool, shape (N,)
        The start's connected component (the nodes to cover).
    start_node : int
        The start's lattice node (never a waypoint of its own).
    cfg : SurveyConfig
    vessel : Vessel
        Axis and section radius, for the helix.

    Raises
    ------
    SurveyError
        When no waypoint fits in the start's component.
    """
    s = cfg.cell
    if cfg.pattern == "tour":
        wp = grid_waypoints(lattice, members, s, cfg.reach - cfg.visit_radius)
    else:
        if not vessel.has_axis:
            raise SurveyError(f"--pattern helix: a {vessel.kind} vessel has no single axis to "
                              "wind a helix about; use --pattern tour")
        step = cfg.helix_step if cfg.helix_step is not None else 0.75 * cfg.reach
        pts = helix_points(vessel, s, step, margin=min(0.5 * cfg.reach, 0.25 * vessel.length))
        wp = snap_points(lattice, members, pts, radius=max(3.0, 2.0 * lattice.spacing))
    wp = wp[wp != start_node]
    if wp.size == 0:
        raise SurveyError("survey: no waypoint could be placed in the start's part of the "
                          "vessel; use a smaller --waypoint-spacing")
    return np.concatenate([[start_node], wp])
