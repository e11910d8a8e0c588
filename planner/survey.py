"""Exhaustive spatial survey (the SI's Movie S4): fly a tour that brings every part of a
vessel's free volume into the robot's sensor field of view.

Steps
-----
1. **Waypoints.** ``pattern='tour'``: the start's connected component of the lattice
   (SPEC §6) is tiled by a box grid of cells with sides at most ``s`` (default ``2 × reach``,
   the sensor's full width; reach = U W / 2 = 13.75 a), and each occupied cell's waypoint is
   its node nearest the cell's node centroid — so every node lies within ``s / 2`` of its
   waypoint along each axis. A cell whose nodes all lie within ``reach - visit_radius`` of
   another waypoint (a sliver at a curved wall) gets none. ``pattern='helix'`` instead puts
   waypoints on concentric helices about the axis, like the SI's movie: one helix per annulus
   of width ``<= s`` (default ``√2 × reach`` for the helix: at the sensor's width it leaves
   gaps, ~93 % coverage), pitch ``s``, alternately up and down, snapped to the nearest node.
2. **Tour.** The tour waypoints are ordered into a short open tour from the start on
   shortest-path distances of the lattice (multi-source Dijkstra stopped at
   ``matrix_limit``; farther pairs get a pessimistic estimate so the tour avoids them):
   nearest neighbour, then 2-opt and Or-opt moves until neither gains. Each leg is the
   straight chord when that is clear, else its lattice path smoothed against the real
   geometry; their total is ``tour_length`` and ``lower_bound_time = tour_length / v_sp``
   (a robot that only has to come within ``visit_radius`` of each waypoint may cut a corner
   and beat it by a hair).
3. **Flight.** The tour is flown through the hierarchical loop (:class:`~planner.hierarchy.
   Flight`), leg by leg: the guide to the next waypoint is the chord when it keeps 2 a of
   clearance, else the planner's clearance-aware guide from a search stopped a little beyond
   the leg; proxy targets ℓ ahead along it, kept in the robot's line of sight (so a blind
   controller slides around a cell instead of pushing into it); re-plans when it stalls or
   strays. A waypoint is visited when the robot comes within ``visit_radius`` (3 a) of it, on
   its own leg or before. A leg not done within its own budget (three times its length at
   full speed plus 100 steps) is abandoned.
4. **Coverage.** Every recorded control step's sensor frame (position r, frame of the
   direction p — of p_f under flow, as the policy sees it) is the oriented cube
   ``|(x - r)·p|, |(x - r)·e1|, |(x - r)·e2| <= reach``; ``coverage`` is the fraction of all
   feasible lattice nodes that fell inside at least one of them (``coverage_reachable``: of the
   start's component). A compiled kernel marks, per frame, only the nodes of the cube's
   bounding box, solving each grid line's overlap with the cube analytically.

Units: lengths a, times τ.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
from numba import njit

from planner.errors import MicrobotError, PlanningError
from planner.global_planner.planner import GlobalPlanner, Snap
from planner.global_planner.shortest_path import walk_predecessors, distance_field
from planner.global_planner.smoothing import polyline_length, smooth_path
from planner.hierarchy import Flight, LoopConfig, RunRecord

PATTERNS = ("tour", "helix")
#: Sources per multi-source Dijkstra call (bounds the distance/predecessor rows held at once).
MATRIX_CHUNK = 16


class SurveyError(MicrobotError):
    """A survey that cannot run as asked (free space, bad option, no waypoint)."""


@dataclass
class SurveyConfig:
    """Knobs of a survey.

    Attributes
    ----------
    pattern : {'tour', 'helix'}
    max_steps : int
        Control-step budget of the whole survey.
    waypoint_spacing : float, optional
        Largest cell side s (tour) or annulus width and pitch (helix), a; default 2 × reach
        (the sensor's full width) for the tour, √2 × reach for the helix.
    visit_radius : float
        A waypoint is visited when the robot comes this close, a.
    lookahead : float
        ℓ of the proxy targets, a.
    spacing : float
        Lattice spacing h, a.
    sensor_width : int
        W, voxels per axis.
    sensor_pixel : float
        U, a.
    matrix_limit : float, optional
        Search radius of the tour's distance matrix, a; default 1.6 s.
    helix_step : float, optional
        Arc length between helix waypoints, a; default 0.75 × reach.
    stall_steps, stall_advance, stray_distance
        Re-plan triggers (see :class:`~planner.hierarchy.LoopConfig`).
    """

    pattern: str = "tour"
    max_steps: int = 3000
    waypoint_spacing: Optional[float] = None
    visit_radius: float = 3.0
    lookahead: float = 12.0
    spacing: float = 1.0
    sensor_width: int = 11
    sensor_pixel: float = 2.5
    matrix_limit: Optional[float] = None
    helix_step: Optional[float] = None
    stall_steps: int = 25
    stall_advance: float = 4.0
    stray_distance: float = 6.0

    @property
    def reach(self) -> float:
        """Sensor half extent U W / 2, a."""
        return 0.5 * self.sensor_width * self.sensor_pixel

    @property
    def cell(self) -> float:
        """Waypoint spacing s, a."""
        if self.waypoint_spacing is not None:
            return float(self.waypoint_spacing)
        return (2.0 if self.pattern == "tour" else math.sqrt(2.0)) * self.reach

    def validate(self) -> None:
        """Raise :class:`SurveyError` naming the first bad value."""
        if self.pattern not in PATTERNS:
            raise SurveyError(f"pattern: expected one of {', '.join(PATTERNS)} "
                              f"(got {self.pattern!r})")
        if int(self.max_steps) != self.max_steps or self.max_steps < 0:
            raise SurveyError(f"max-steps: must be a whole number >= 0 (got {self.max_steps})")
        for name in ("visit_radius", "lookahead", "spacing", "sensor_pixel"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SurveyError(f"{name.replace('_', '-')}: must be > 0 (got {value:g})")
        for name in ("waypoint_spacing", "matrix_limit", "helix_step"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise SurveyError(f"{name.replace('_', '-')}: must be > 0 (got {value:g})")
        if self.sensor_width < 1 or self.sensor_width % 2 == 0:
            raise SurveyError(f"sensor width: must be a positive odd number "
                              f"(got {self.sensor_width})")
        if self.visit_radius >= self.reach:
            raise SurveyError(f"visit-radius: must be below the sensor reach {self.reach:g} a "
                              f"(got {self.visit_radius:g})")


# --- coverage ---------------------------------------------------------------------------------


@njit(cache=True)
def _mark_frames(index, lo, h, pos, axes, half, seen, new):
    """Mark the nodes inside each oriented cube; ``new[s]`` counts the first-time marks.

    index : (nx, ny, nz) int32 node id per grid point (-1: none); pos : (S, 3);
    axes : (S, 3, 3) rows p, e1, e2; seen : (N,) bool, updated in place.
    """
    nx, ny, nz = index.shape
    eps = 1e-9
    for s in range(pos.shape[0]):
        r0, r1, r2 = pos[s, 0], pos[s, 1], pos[s, 2]
        ext = np.zeros(3)
        for a in range(3):
            for b in range(3):
                ext[b] += half * abs(axes[s, a, b])
        i0 = max(0, int(math.ceil((r0 - ext[0] - lo[0]) / h - eps)))
        i1 = min(nx - 1, int(math.floor((r0 + ext[0] - lo[0]) / h + eps)))
        j0 = max(0, int(math.ceil((r1 - ext[1] - lo[1]) / h - eps)))
        j1 = min(ny - 1, int(math.floor((r1 + ext[1] - lo[1]) / h + eps)))
        count = 0
        for i in range(i0, i1 + 1):
            x = lo[0] + h * i - r0
            for j in range(j0, j1 + 1):
                y = lo[1] + h * j - r1
                # Along this grid line the offset is (x, y, t): each slab |offset·a| <= half
                # bounds t to an interval (or excludes the line when a has no z part).
                tlo, thi = -1e300, 1e300
                empty = False
                for a in range(3):
                    c = x * axes[s, a, 0] + y * axes[s, a, 1]
                    az = axes[s, a, 2]
                    if abs(az) < 1e-12:
                        if abs(c) > half + eps:
                            empty = True
                            break
                        continue
                    u = (-half - c) / az
                    v = (half - c) / az
                    if u > v:
                        u, v = v, u
                    tlo = max(tlo, u)
                    thi = min(thi, v)
                if empty or tlo > thi + eps:
                    continue
                k0 = max(0, int(math.ceil((tlo + r2 - lo[2]) / h - eps)))
                k1 = min(nz - 1, int(math.floor((thi + r2 - lo[2]) / h + eps)))
                for k in range(k0, k1 + 1):
                    n = index[i, j, k]
                    if n >= 0 and not seen[n]:
                        seen[n] = True
                        count += 1
        new[s] = count


def frame_axes(directions: np.ndarray) -> np.ndarray:
    """Rows (p, e1, e2) of the sensor frame of each direction, shape (S, 3, 3)."""
    from planner.sim.frame import local_frame

    p = np.asarray(directions, dtype=float).reshape(-1, 3)
    p = p / np.linalg.norm(p, axis=1, keepdims=True)
    e1, e2 = local_frame(p)
    return np.ascontiguousarray(np.stack([p, e1, e2], axis=1))


def sensor_coverage(lattice, positions: np.ndarray, directions: np.ndarray,
                    reach: float = 13.75, seen: Optional[np.ndarray] = None):
    """Which lattice nodes fell inside the sensor frames taken at ``positions``.

    Parameters
    ----------
    lattice : Lattice
    positions : ndarray, shape (S, 3)
        Robot centres at the frames, a.
    directions : ndarray, shape (S, 3)
        The directions that define each frame (p, or p_f under flow).
    reach : float
        Half extent of the frame's cube, a (U W / 2).
    seen : ndarray of bool, shape (N,), optional
        Marks to extend (in place); default none.

    Returns
    -------
    seen : ndarray of bool, shape (N,)
        Node n came inside at least one frame.
    new : ndarray of int64, shape (S,)
        Nodes each frame saw for the first time (its cumulative sum over ``lattice.nodes`` is
        the coverage against time).
    """
    pos = np.ascontiguousarray(np.asarray(positions, dtype=np.float64).reshape(-1, 3))
    axes = frame_axes(directions) if len(pos) else np.zeros((0, 3, 3))
    if seen is None:
        seen = np.zeros(lattice.nodes, dtype=np.bool_)
    new = np.zeros(len(pos), dtype=np.int64)
    _mark_frames(lattice.index, np.asarray(lattice.lo, dtype=np.float64),
                 float(lattice.spacing), pos, axes, float(reach), seen, new)
    return seen, new


# --- waypoints --------------------------------------------------------------------------------


def component_mask(lattice, node: int) -> np.ndarray:
    """Nodes connected to ``node``, bool shape (N,)."""
    from scipy.sparse.csgraph import connected_components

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
    each occupied cell's
    waypoint is its member node nearest the cell's member centroid. Cells left with a sliver
    of nodes (at a curved wall) are dropped, smallest first, when another waypoint covers
    them.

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
    from scipy.spatial import cKDTree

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
    r_max = vessel.max_radius() - 1.0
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
        rho = frac * (vessel.section_radius(z) - 1.0)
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


# --- tour -------------------------------------------------------------------------------------


def distance_matrix(lattice, nodes: np.ndarray, limit: float):
    """Shortest lattice distances between nodes, searched up to ``limit``.

    Returns
    -------
    D : ndarray, shape (K, K)
        a; inf beyond the limit (or unreachable).
    paths : dict
        ``(i, j) -> node ids from nodes[i] to nodes[j]`` for every finite pair, i != j.
    """
    from scipy.sparse.csgraph import dijkstra

    nodes = np.asarray(nodes, dtype=np.int64)
    K = len(nodes)
    D = np.full((K, K), np.inf)
    paths: dict = {}
    for c0 in range(0, K, MATRIX_CHUNK):
        src = nodes[c0:c0 + MATRIX_CHUNK]
        dist, pred = dijkstra(lattice.graph, directed=lattice.directed, indices=src,
                              return_predecessors=True, limit=float(limit))
        D[c0:c0 + len(src)] = dist[:, nodes]
        pred = pred.astype(np.int32, copy=False)
        for r in range(len(src)):
            i = c0 + r
            for j in np.flatnonzero(np.isfinite(D[i])):
                if j != i:
                    paths[(i, int(j))] = walk_predecessors(pred[r], nodes[j])[::-1].copy()
    return np.minimum(D, D.T), paths


@njit(cache=True)
def _nearest_neighbour(D):
    K = D.shape[0]
    tour = np.empty(K, dtype=np.int64)
    used = np.zeros(K, dtype=np.bool_)
    tour[0] = 0
    used[0] = True
    for k in range(1, K):
        last = tour[k - 1]
        best, best_d = -1, np.inf
        for j in range(K):
            if not used[j] and (best < 0 or D[last, j] < best_d):
                best, best_d = j, D[last, j]
        tour[k] = best
        used[best] = True
    return tour


@njit(cache=True)
def _two_opt(D, tour):
    """Open-path 2-opt with the first node fixed: reverse tour[i..j] while it shortens."""
    K = len(tour)
    improved = True
    gained = False
    while improved:
        improved = False
        for i in range(1, K - 1):
            a, b = tour[i - 1], tour[i]
            for j in range(i + 1, K):
                c = tour[j]
                delta = D[a, c] - D[a, b]
                if j + 1 < K:
                    d = tour[j + 1]
                    delta += D[b, d] - D[c, d]
                if delta < -1e-9:
                    tour[i:j + 1] = tour[i:j + 1][::-1].copy()
                    improved = True
                    gained = True
                    b = tour[i]
    return gained


@njit(cache=True)
def _or_opt(D, tour, max_len):
    """Move a segment of up to ``max_len`` nodes (either way round) to a better gap."""
    K = len(tour)
    gained = False
    improved = True
    while improved:
        improved = False
        for seg in range(1, max_len + 1):
            for i in range(1, K - seg + 1):
                j = i + seg - 1  # segment tour[i..j]
                p = tour[i - 1]
                n = tour[j + 1] if j + 1 < K else -1
                s0, s1 = tour[i], tour[j]
                remove = D[p, s0] - (D[p, n] if n >= 0 else 0.0)
                if n >= 0:
                    remove += D[s1, n]
                best, best_k, best_rev = 1e-9, -1, False
                for k in range(0, K):
                    if k >= i - 1 and k <= j:
                        continue  # gap (tour[k], tour[k+1]) must lie outside the segment
                    u = tour[k]
                    v = tour[k + 1] if k + 1 < K else -1
                    base = D[u, v] if v >= 0 else 0.0
                    fwd = D[u, s0] + (D[s1, v] if v >= 0 else 0.0) - base
                    rev = D[u, s1] + (D[s0, v] if v >= 0 else 0.0) - base
                    if remove - fwd > best:
                        best, best_k, best_rev = remove - fwd, k, False
                    if remove - rev > best:
                        best, best_k, best_rev = remove - rev, k, True
                if best_k >= 0:
                    segment = tour[i:j + 1].copy()
                    if best_rev:
                        segment = segment[::-1].copy()
                    rest = np.concatenate((tour[:i], tour[j + 1:]))
                    k = best_k if best_k < i else best_k - seg
                    tour[:] = np.concatenate((rest[:k + 1], segment, rest[k + 1:]))
                    improved = True
                    gained = True
                    break
            if improved:
                break
    return gained


def order_tour(D: np.ndarray, max_rounds: int = 50) -> np.ndarray:
    """A short open tour over the rows of ``D`` starting at row 0, shape (K,), int64.

    Nearest neighbour, then 2-opt and Or-opt (segments of 1–3) until neither shortens it.
    ``D`` must be finite (estimate the pairs a limited search did not reach).
    """
    D = np.ascontiguousarray(D, dtype=np.float64)
    if len(D) <= 2:
        return np.arange(len(D), dtype=np.int64)
    tour = _nearest_neighbour(D)
    for _ in range(max_rounds):
        a = _two_opt(D, tour)
        b = _or_opt(D, tour, 3)
        if not (a or b):
            break
    return tour


# --- the survey -------------------------------------------------------------------------------


@dataclass
class SurveyResult:
    """What a survey did.

    Attributes
    ----------
    coverage : float
        Fraction of all feasible lattice nodes seen by at least one sensor frame.
    coverage_reachable : float
        The same over the start's connected component.
    waypoints : ndarray, shape (K, 3)
        The survey waypoints in tour order, a.
    visit_step : ndarray of int64, shape (K,)
        Step at which each waypoint was first visited, -1 if never.
    leg_lengths, leg_lattice_lengths : ndarray, shape (K,)
        Smoothed and lattice shortest-path lengths of the leg ending at each waypoint, a.
    tour_path : ndarray, shape (M, 3)
        The tour's smoothed shortest path, start to last waypoint, a.
    coverage_curve : ndarray, shape (steps + 1,)
        Coverage after each recorded frame (row 0: the start).
    row_waypoint : ndarray of int64, shape (steps + 1,)
        Tour index of the waypoint the robot was flying to at each record row.
    record : RunRecord
        The flight, step by step.
    steps, time, collisions, replans
        Control steps, τ, collisions, re-plans.
    tour_length : float
        Σ leg_lengths, a.
    lower_bound_time : float
        tour_length / v_sp, τ.
    seconds : dict
        Wall time of each stage, s (not in :meth:`summary`: the same scene, seed and options
        give the same JSON).
    """

    coverage: float
    coverage_reachable: float
    waypoints: np.ndarray
    visit_step: np.ndarray
    leg_lengths: np.ndarray
    leg_lattice_lengths: np.ndarray
    tour_path: np.ndarray
    coverage_curve: np.ndarray
    row_waypoint: np.ndarray
    record: RunRecord = field(repr=False)
    steps: int = 0
    time: float = 0.0
    collisions: int = 0
    replans: int = 0
    tour_length: float = 0.0
    lower_bound_time: float = math.inf
    trajectory_length: float = 0.0
    nodes: int = 0
    reachable_nodes: int = 0
    covered_nodes: int = 0
    pattern: str = "tour"
    controller: str = "greedy"
    seed: int = 0
    config: SurveyConfig = field(default_factory=SurveyConfig)
    start: np.ndarray = field(default_factory=lambda: np.zeros(3))
    seconds: dict = field(default_factory=dict)

    @property
    def visited(self) -> int:
        return int(np.count_nonzero(self.visit_step >= 0))

    @property
    def time_ratio(self) -> Optional[float]:
        """time / lower_bound_time (None without a tour)."""
        if not (self.lower_bound_time > 0 and math.isfinite(self.lower_bound_time)):
            return None
        return self.time / self.lower_bound_time

    def time_to(self, fraction: float) -> Optional[float]:
        """When the coverage first reached ``fraction``, τ (None if it never did)."""
        hit = np.flatnonzero(self.coverage_curve >= fraction)
        return float(self.record.t[hit[0]]) if hit.size else None

    def summary(self) -> dict:
        """JSON-ready figures: the SPEC §9 ``survey`` keys and more."""
        cfg = self.config
        return {
            "coverage": self.coverage,
            "waypoints": int(len(self.waypoints)),
            "visited": self.visited,
            "steps": self.steps,
            "time": self.time,
            "lower_bound_time": self.lower_bound_time,
            "time_ratio": self.time_ratio,
            "coverage_reachable": self.coverage_reachable,
            "time_to_95": self.time_to(0.95),
            "tour_length": self.tour_length,
            "tour_lattice_length": float(np.sum(self.leg_lattice_lengths)),
            "trajectory_length": self.trajectory_length,
            "collisions": self.collisions,
            "replans": self.replans,
            "nodes": self.nodes,
            "reachable_nodes": self.reachable_nodes,
            "covered_nodes": self.covered_nodes,
            "pattern": self.pattern,
            "controller": self.controller,
            "seed": self.seed,
            "start": [float(v) for v in self.start],
            "waypoint_spacing": cfg.cell,
            "visit_radius": cfg.visit_radius,
            "sensor_reach": cfg.reach,
            "max_steps": cfg.max_steps,
        }


def _leg_guide(planner: GlobalPlanner, position: np.ndarray, target: Snap,
               limit: float) -> np.ndarray:
    """Guide of one survey leg, shape (K, 3), a: the straight chord when it keeps the guide's
    clearance (most legs of a survey: no search at all), else the planner's clearance-aware
    guide from a limited search."""
    p = np.asarray(position, dtype=float).reshape(3)
    if planner.vis.feasible(p[None])[0] and planner.vis.visible(
            p, target.point, margin=0.5 * (planner.guide_clearance - 1.0)):
        return np.stack([p, target.point])
    return planner.guide_path(p, target, limit)


def _leg_budget(length: float, step: float) -> int:
    """Steps a leg may take before it is abandoned: 3× its length at full speed + 100."""
    return int(math.ceil(3.0 * length / max(step, 1e-9))) + 100


def plan_tour(planner: GlobalPlanner, start_snap: Snap, members: np.ndarray,
              cfg: SurveyConfig, vessel) -> tuple[np.ndarray, list]:
    """Waypoint nodes in flying order and each leg's lattice path (start first).

    Returns
    -------
    nodes : ndarray of int64, shape (K,)
    legs : list of ndarray
        ``legs[k]``: node ids from the previous stop (the start for k = 0) to ``nodes[k]``.
    """
    lat = planner.lattice
    s = cfg.cell
    if cfg.pattern == "tour":
        wp = grid_waypoints(lat, members, s, cfg.reach - cfg.visit_radius)
    else:
        step = cfg.helix_step if cfg.helix_step is not None else 0.75 * cfg.reach
        pts = helix_points(vessel, s, step, margin=min(0.5 * cfg.reach, 0.25 * vessel.length))
        wp = snap_points(lat, members, pts, radius=max(3.0, 2.0 * lat.spacing))
    wp = wp[wp != start_snap.node]
    if wp.size == 0:
        raise SurveyError("survey: no waypoint could be placed in the start's part of the "
                          "vessel; use a smaller --waypoint-spacing")
    stops = np.concatenate([[start_snap.node], wp])
    limit = cfg.matrix_limit if cfg.matrix_limit is not None else 1.6 * s
    if cfg.pattern == "tour":
        D, paths = distance_matrix(lat, stops, limit)
        # Pairs beyond the search get a pessimistic estimate: the tour avoids them.
        pos = lat.positions(stops)
        euclid = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
        est = np.where(np.isfinite(D), D, 1.5 * np.maximum(euclid, limit))
        order = order_tour(est)
    else:
        order = np.arange(len(stops))
        paths = {}
    legs = []
    pos = lat.positions(stops)
    for a, b in zip(order[:-1], order[1:]):
        path = paths.get((int(a), int(b)))
        if path is None:
            # Consecutive stops are close (helix) or the tour had to jump: search just far
            # enough for this leg first, in full only when a detour is longer.
            path = _leg_path(lat, int(stops[a]), int(stops[b]),
                             2.0 * float(np.linalg.norm(pos[b] - pos[a])) + cfg.lookahead)
            if path is None:
                path = planner.field(int(stops[a])).path_from_source(int(stops[b]))
        legs.append(path)
    return stops[order[1:]], legs


def _leg_path(lattice, a: int, b: int, limit: float) -> Optional[np.ndarray]:
    """Lattice node path a → b from a search stopped at ``limit`` a; None beyond it."""
    field = distance_field(lattice, a, limit=float(limit))
    return field.path_from_source(b) if field.reachable(b) else None


def run_survey(world, scene, controller: str = "greedy", policy=None, seed: int = 0,
               config: Optional[SurveyConfig] = None, planner: Optional[GlobalPlanner] = None,
               on_step: Optional[Callable[[int], None]] = None,
               on_stage: Optional[Callable[[str], None]] = None) -> SurveyResult:
    """Survey a vessel from ``scene.start`` (see the module docstring).

    Parameters
    ----------
    world : World
        A vessel (free space has no volume to survey).
    scene : SceneSpec
        Robot, flow and start (the scene's target is not used).
    controller : {'greedy', 'policy'}
    policy : Policy, optional
        For 'policy'; default the shipped model. Its sensor (width, pixel) sizes the frames
        that count for the coverage; the greedy controller counts the SPEC §3 sensor.
    seed : int
        Initial heading and Brownian noise.
    config : SurveyConfig, optional
    planner : GlobalPlanner, optional
        A lattice of this world to reuse (built with ``upper=False`` when absent: a survey
        runs many searches).
    on_step : callable, optional
        Called with the step count after each control step.
    on_stage : callable, optional
        Called with a short description as each stage starts (progress displays).

    Raises
    ------
    SurveyError, PlanningError
        Free space, bad options, a start the lattice cannot place.
    """
    cfg = config or SurveyConfig()
    if controller == "policy":
        from dataclasses import replace

        from planner.local.policy_io import load_policy

        policy = policy if policy is not None else load_policy()
        # The frames that count are the ones the policy sees.
        cfg = replace(cfg, sensor_width=policy.network.sensor_width,
                      sensor_pixel=policy.sensor_pixel)
    cfg.validate()
    if world.vessel.is_free:
        raise SurveyError("survey: free space is unbounded; give a vessel (straight or curved)")
    stage = on_stage or (lambda _: None)
    seconds = {}
    t0 = time.perf_counter()
    stage("building the lattice")
    if planner is None:
        planner = GlobalPlanner.build(world, cfg.spacing, upper=False)
    lat = planner.lattice
    start_snap = planner.snap(scene.start, "start")
    members = component_mask(lat, start_snap.node)
    seconds["lattice"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    stage("planning the tour")
    nodes, legs = plan_tour(planner, start_snap, members, cfg, world.vessel)
    start_point = start_snap.point if start_snap.feasible else lat.positions(start_snap.node)
    wp_pos = lat.positions(nodes)
    leg_lengths = np.empty(len(nodes))
    leg_lattice = np.empty(len(nodes))
    tour_parts = []
    for k, path in enumerate(legs):
        pts = lat.positions(path)
        leg_lattice[k] = polyline_length(pts)
        if k == 0 and start_snap.feasible:
            pts = np.concatenate([start_point[None], pts])
        if planner.vis.visible(pts[0], pts[-1]):  # most legs: the chord is clear and exact
            pts = pts[[0, -1]]
        else:
            pts = smooth_path(planner.vis, pts, lat.spacing).points
        leg_lengths[k] = polyline_length(pts)
        tour_parts.append(pts if k == 0 else pts[1:])
    tour_path = np.concatenate(tour_parts)
    tour_length = float(leg_lengths.sum())
    seconds["tour"] = time.perf_counter() - t1

    t2 = time.perf_counter()
    stage("flying the tour")
    robot = scene.robot
    loop = LoopConfig(max_steps=cfg.max_steps, lookahead=cfg.lookahead, spacing=cfg.spacing,
                      stall_steps=cfg.stall_steps, stall_advance=cfg.stall_advance,
                      stray_distance=cfg.stray_distance, success_radius=cfg.visit_radius)
    flight = Flight(world, scene, start_point, controller, policy, seed=seed, loop=loop,
                    record=True, on_step=on_step)
    step_length = robot.v_sp * robot.control_dt
    visit = np.full(len(nodes), -1, dtype=np.int64)
    row_leg: list = []  # tour index of the waypoint each record row was flying to
    for k in range(len(nodes)):
        if visit[k] >= 0:
            continue
        remaining = cfg.max_steps - flight.steps
        if remaining <= 0:
            break
        target = Snap(wp_pos[k], int(nodes[k]), 0.0, True)
        # Enough search for the leg and a detour; a robot pushed beyond it gets a full one.
        limit = 2.0 * float(np.linalg.norm(wp_pos[k] - flight.position)) + cfg.lookahead
        replan = (lambda p, t=target, lim=limit: _leg_guide(planner, p, t, lim))
        try:
            guide = replan(flight.position.copy())
        except PlanningError:  # the robot sits somewhere the lattice cannot place: skip
            continue
        first_row = len(flight.record.t)
        row_leg.extend([k] * (first_row - len(row_leg)))
        arrived = flight.follow(loop.proxies(world, guide), wp_pos[k], replan,
                                cfg.visit_radius,
                                min(remaining, _leg_budget(leg_lengths[k], step_length)))
        if arrived is not None:
            visit[k] = arrived
        row_leg.extend([k] * (len(flight.record.t) - len(row_leg)))
        # Waypoints passed on the way count as visited too.
        flown = np.asarray(flight.record.position[max(first_row - 1, 0):])
        todo = np.flatnonzero(visit < 0)
        if todo.size and len(flown):
            d = np.linalg.norm(flown[:, None, :] - wp_pos[todo][None], axis=-1)
            hit = d <= cfg.visit_radius
            rows = np.argmax(hit, axis=0)
            got = hit.any(axis=0)
            visit[todo[got]] = max(first_row - 1, 0) + rows[got]
    seconds["flight"] = time.perf_counter() - t2
    flight.start_record(wp_pos[0])  # no leg flown (no budget): the start is the one frame
    row_leg.extend([len(nodes) - 1] * (len(flight.record.t) - len(row_leg)))

    t3 = time.perf_counter()
    stage("measuring coverage")
    rec = flight.record.arrays()
    directions = rec["orientation"]
    if scene.flow.kind != "none":
        from planner.local.controllers import effective_direction

        directions, _ = effective_direction(rec["orientation"],
                                            flight.sim.flow_velocity(rec["position"]),
                                            robot.v_sp)
    seen, new = sensor_coverage(lat, rec["position"], directions, cfg.reach)
    seconds["coverage"] = time.perf_counter() - t3
    covered = int(seen.sum())
    reachable = int(members.sum())
    steps = flight.steps
    return SurveyResult(
        coverage=covered / lat.nodes,
        coverage_reachable=int(np.count_nonzero(seen & members)) / reachable,
        waypoints=wp_pos,
        visit_step=visit,
        leg_lengths=leg_lengths,
        leg_lattice_lengths=leg_lattice,
        tour_path=tour_path,
        coverage_curve=np.cumsum(new) / lat.nodes,
        row_waypoint=np.asarray(row_leg, dtype=np.int64),
        record=flight.record,
        steps=steps,
        time=steps * robot.control_dt,
        collisions=int(flight.state.collisions[0]),
        replans=flight.replans,
        tour_length=tour_length,
        lower_bound_time=tour_length / robot.v_sp if robot.v_sp > 0 else math.inf,
        trajectory_length=flight.travelled,
        nodes=lat.nodes,
        reachable_nodes=reachable,
        covered_nodes=covered,
        pattern=cfg.pattern,
        controller=controller,
        seed=seed,
        config=cfg,
        start=np.asarray(start_point, dtype=float),
        seconds=seconds,
    )
