"""Re-planning among moving red blood cells (docs/method.md §6 with moving cells).

When the cells move (:mod:`planner.sim.cell_motion`) the lattice of one snapshot goes stale;
rebuilding it and running Dijkstra again costs ~0.5 s on the Fig. 4I vessel. A
:class:`Replanner` instead keeps one lattice, that of the **vessel alone** (its node numbering
never changes), and per node the number of inflated cells covering it (``cover``); a node is
blocked while ``cover > 0``. A moved cell is taken off the nodes its old pose covered and put
on those its new pose covers (:func:`~planner.global_planner.replan_kernels.move_cells`; only
the nodes of that cell's bounding sphere inside its slab are tested, with the world's own
collision test), so the blocked mask is exactly the infeasibility of the nodes in
``World.build(vessel, cells)`` after every update. Cells move up to ~6 a between two re-plans
10 control steps apart in the Fig. 4I flow, so ~150–200 k of its 943 k nodes change state
each time: the update, ~15 ms there, is most of a windowed re-plan (benchmarks/README.md).

Two searches over the unblocked nodes, both to the fixed target node:

* **full** — ``grid_dijkstra`` from the target, on block ids where every slot of a blocked
  node reads as no node (so the distances and predecessors are those scipy finds on the
  snapshot's own lattice). Its distance field ``F`` and predecessor tree are kept as the
  *terminal field* of the windowed searches, refreshed every ``full_every`` re-plans and
  whenever a windowed search finds no way out.
* **windowed** — an A* from the robot's node over the unblocked nodes within ``window`` a of
  it, toward a virtual goal reached from every *exit* (a window node farther than
  ``window - h√3``, which holds every node with a neighbour outside the ball; or the target)
  at cost ``F(exit)``. It returns ``min_b d_window(robot, b) + F(b)`` exactly. With the exact
  field of the same snapshot that *is* the full shortest distance (the shortest path's last
  node in the ball before it first leaves it is an exit, and every exit's sum is the length of
  a real path); in use ``F`` is stale beyond the window, which is the difference the benchmark
  measures. The heuristic is ``F0 + c``: ``F0`` the distance to the target on the vessel alone
  (computed once; a shortest-distance field on a supergraph with the same edge lengths, hence
  consistent on the current graph) and ``c = min (F - F0)`` over the exits, which keeps it
  consistent across the goal edges (``F0(b) + c <= F(b)``) while absorbing the cells' detour
  cost beyond the window, common to every exit. A consistent heuristic makes the first
  settled goal optimal, so the A* is exact and expands only the nodes whose ``g + F0 + c``
  is below the answer.

The returned path runs from the robot's position (or its node, when the position collides
with a cell) along the window's lattice path to its exit, then along the terminal field's
predecessor tree to the target node and the target: stale past the exit (it may cross cells
that have moved since the last full search, even before it leaves the ball; the loop
re-plans before it gets there). A cell covering the target makes a full search impossible:
the last field is then kept while the target lies outside the window.
Given the snapshot :class:`~planner.geometry.world.World`, the part inside the window is
smoothed against it (:func:`~planner.global_planner.smoothing.smooth_path`, the cheap
settings of the guide), so the path can go to ``ProxyWaypoints.replace_path`` as
:meth:`GlobalPlan.replan`'s does. Lengths in a, times in seconds of wall time.
"""

from __future__ import annotations

import math
import time
from typing import Optional

import numpy as np

from planner.errors import PlanningError
from planner.geometry.rbc import ROBOT_CLEARANCE, Cells, bounding_radius
from planner.global_planner.grid_dijkstra import NO_PREDECESSOR, grid_dijkstra
from planner.global_planner.planner import START_SNAP_RADIUS, GlobalPlanner
from planner.global_planner.replan_kernels import (UNSEEN, move_cells, point_covered,
                                                   shell_offset, window_search)
from planner.global_planner.shortest_path import scan_offsets, walk_predecessors
from planner.global_planner.smoothing import smooth_path
from planner.geometry.neighbours import offset_lengths
from planner.global_planner.visibility import Visibility

__all__ = ["Replanner"]

#: Smoothing of the window part: a few cheap sweeps (the guide's settings), no polish.
SMOOTH_SWEEPS = 2
SMOOTH_ITERS = 8
SMOOTH_TOL = 1e-3
#: The full search's node penalties: none (pure lengths).
_NO_PENALTY = np.zeros(0)


def _fmt(point) -> str:
    return "(" + ", ".join(f"{v:g}" for v in np.asarray(point, dtype=float).reshape(3)) + ")"


def _cell_arrays(cells: Cells) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    centers = np.array(cells.centers, dtype=np.float64, order="C", copy=True).reshape(-1, 3)
    axes = np.array(cells.axes, dtype=np.float64, order="C", copy=True).reshape(-1, 3)
    scales = np.array(cells.scales, dtype=np.float64, order="C", copy=True).reshape(-1)
    return centers, axes, scales


class Replanner:
    """Re-plans among moving cells on the vessel-alone lattice (module docstring).

    Parameters
    ----------
    world : World
        The world at the start: the vessel and the cells at step 0.
    target : array_like, shape (3,)
        The target, a (snapped once to a node of the vessel's lattice).
    spacing : float
        Lattice spacing h, a (ignored when ``planner`` is given).
    window : float
        Radius of the windowed search's ball about the robot's node, a (> 2 h√3).
    full_every : int
        A full search every this many re-plans (1: every re-plan is full).
    endpoints : array_like, shape (K, 3), optional
        Points the lattice box must hold (free space only).
    planner : GlobalPlanner, optional
        A planner on the vessel alone (``world.vessel_only``) to reuse.
    smooth : bool
        Smooth the window part of each path when a snapshot world is given.

    Raises
    ------
    PlanningError
        Bad window or ``full_every``, a planner that knows cells, an infeasible target.
    """

    def __init__(self, world, target, spacing: float = 1.0, window: float = 40.0,
                 full_every: int = 10, endpoints=None, planner: Optional[GlobalPlanner] = None,
                 smooth: bool = True):
        if planner is None:
            planner = GlobalPlanner.build(world.vessel_only, spacing, endpoints=endpoints)
        elif len(planner.world.cells):
            raise PlanningError("the re-planner needs the lattice of the vessel alone "
                                "(GlobalPlanner.build(world.vessel_only, ...))")
        lat = planner.lattice
        h = lat.spacing
        if not (math.isfinite(window) and window > 2.0 * math.sqrt(3.0) * h):
            raise PlanningError(f"window: must exceed 2 h√3 = {2 * math.sqrt(3) * h:.3g} a "
                                f"(got {window:g})")
        if int(full_every) < 1:
            raise PlanningError(f"full_every: must be >= 1 (got {full_every})")
        self.planner = planner
        self.lattice = lat
        self.window = float(window)
        self.full_every = int(full_every)
        self.smooth = bool(smooth)
        n = lat.nodes
        b = lat.blocks
        offsets = scan_offsets(lat.directed)
        self._grid = (b.cells, b.ids.reshape(-1), b.jumps(offsets), offset_lengths(offsets, h))
        self._box = (np.asarray(lat.shape, dtype=np.int64), b.slot_of, b.ids.reshape(-1),
                     np.ascontiguousarray(lat.lo, dtype=np.float64), float(h))
        self._positions = np.ascontiguousarray(lat.positions(np.arange(n)), dtype=np.float64)
        self._target_snap = planner.snap(target, "target")
        self.target = self._target_snap.point
        self.target_node = int(self._target_snap.node)
        self._lower = np.ascontiguousarray(planner.field(self.target_node).distances)
        # Cover counts and the scratch of the updates and of the windowed search.
        self.cover = np.zeros(n, dtype=np.int32)
        # One entry more than nodes, always False: ``_blocked_at[ids]`` reads "no node" (-1)
        # as open.
        self._blocked_at = np.zeros(n + 1, dtype=np.bool_)
        self.blocked = self._blocked_at[:n]
        self._mark = np.zeros(n, dtype=np.uint8)
        self._flips = np.empty(n, dtype=np.int64)
        self._changed = np.empty(n, dtype=np.int64)
        self._g = np.full(n, np.inf)
        self._pred = np.full(n, NO_PREDECESSOR, dtype=np.int32)
        self._hpos = np.full(n, UNSEEN, dtype=np.int32)
        self._hkey = np.empty(n)
        self._hg = np.empty(n)
        self._hid = np.empty(n, dtype=np.int32)
        self._touched = np.empty(n, dtype=np.int64)
        self._centers = np.zeros((0, 3))
        self._axes = np.zeros((0, 3))
        self._scales = np.zeros(0)
        self._bound_r2 = np.zeros(0)
        self._field: Optional[np.ndarray] = None
        self._field_pred: Optional[np.ndarray] = None
        self._since_full = 0
        self._stats = {"replans": 0, "windowed": 0, "full": 0, "fallbacks": 0, "updates": 0,
                       "kind": None, "seconds": 0.0, "update_seconds": 0.0,
                       "search_seconds": 0.0, "smooth_seconds": 0.0, "changed": 0,
                       "tested": 0, "expanded": 0, "reached": 0, "exits": 0,
                       "lattice_length": math.nan, "exit_node": -1,
                       "window_length": math.nan, "target_covered": False,
                       "node": -1}
        self.update_cells(world.cells)

    # --- cells --------------------------------------------------------------------------------

    @property
    def changed_nodes(self) -> np.ndarray:
        """Nodes whose blocked state the last :meth:`update_cells` changed, int64 (K,)."""
        return self._changed[:self._stats["changed"]].copy()

    def update_cells(self, cells: Cells) -> int:
        """Move the cover counts to these cells (same cells in the same order, moved; any
        other population is taken off and put on whole). Cells whose centre and axis did not
        change are skipped.

        Returns
        -------
        int
            Nodes whose blocked state changed.
        """
        t0 = time.perf_counter()
        centers, axes, scales = _cell_arrays(cells)
        shape, slot_of, ids, lo, h = self._box
        same = scales.shape == self._scales.shape and np.array_equal(scales, self._scales)
        if same:
            moved = np.flatnonzero(np.any(centers != self._centers, axis=1)
                                   | np.any(axes != self._axes, axis=1)).astype(np.int64)
            count, tested = move_cells(shape, slot_of, ids, lo, h, moved, self._centers,
                                       self._axes, centers, axes, scales, self._bound_r2, True,
                                       True, self.cover, self.blocked, self._mark, self._flips,
                                       self._changed)
        else:
            before = self.blocked.copy()
            bound_r2 = bounding_radius(scales, inflate=ROBOT_CLEARANCE) ** 2
            old = np.arange(len(self._scales), dtype=np.int64)
            _, t_off = move_cells(shape, slot_of, ids, lo, h, old, self._centers, self._axes,
                                  self._centers, self._axes, self._scales, self._bound_r2,
                                  True, False, self.cover, self.blocked, self._mark,
                                  self._flips, self._changed)
            new = np.arange(len(scales), dtype=np.int64)
            _, t_on = move_cells(shape, slot_of, ids, lo, h, new, centers, axes, centers, axes,
                                 scales, bound_r2, False, True, self.cover, self.blocked,
                                 self._mark, self._flips, self._changed)
            diff = np.flatnonzero(before != self.blocked)
            count, tested = len(diff), t_off + t_on
            self._changed[:count] = diff
            self._bound_r2 = bound_r2
        self._centers, self._axes, self._scales = centers, axes, scales
        st = self._stats
        st["updates"] += 1
        st["changed"] = int(count)
        st["tested"] = int(tested)
        st["update_seconds"] = time.perf_counter() - t0
        return int(count)

    def feasible(self, point) -> bool:
        """Whether a robot centre may sit at ``point`` (3,) among the current cells."""
        p = np.asarray(point, dtype=np.float64).reshape(3)
        return bool(self.planner.vis.feasible(p[None])[0]) and not point_covered(
            p[0], p[1], p[2], self._centers, self._axes, self._scales, self._bound_r2)

    # --- re-planning --------------------------------------------------------------------------

    @property
    def terminal_field(self) -> Optional[np.ndarray]:
        """Distance to the target node over the unblocked nodes of the last full search,
        shape (N,), a (inf where cut off); read-only; None before the first."""
        if self._field is None:
            return None
        view = self._field.view()
        view.flags.writeable = False
        return view

    @property
    def stats(self) -> dict:
        """Counts (re-plans, windowed, full, fallbacks: windowed searches that found no exit
        and ran a full one) and figures of the last re-plan and update: ``kind``
        ('windowed' or 'full'), ``seconds`` (whole re-plan, s, without the cell update),
        ``search_seconds``, ``smooth_seconds``, ``update_seconds``, ``changed`` (nodes),
        ``tested`` (nodes tested against a cell), ``expanded`` / ``reached`` (nodes settled /
        touched by the search), ``node`` (the robot's node), ``exits`` (window exits with a
        field value), ``lattice_length`` (a: the lattice path's length from the robot's node
        to the target node, its part beyond the window read from the terminal field),
        ``exit_node`` and ``window_length`` (the window's exit and the path's length up to
        it, a; the target node and the whole length for a full search), ``target_covered``
        (the last re-plan kept a stale field because a cell covers the target)."""
        return dict(self._stats)

    def replan(self, position, cells: Optional[Cells] = None, world=None) -> np.ndarray:
        """Path from ``position`` to the target among the current cells, shape (K, 3), a.

        Parameters
        ----------
        position : array_like, shape (3,)
            The robot's centre, a.
        cells : Cells, optional
            The cells now (:meth:`update_cells` first); default: as last updated.
        world : World, optional
            The snapshot (same vessel, these cells), to smooth the window part against.

        A target covered by a cell now only raises when no terminal field exists yet or
        the target lies in the window: farther away the last field is kept (no search from
        the target can run while it is covered), and the cell will have moved on by the time
        the robot arrives.

        Raises
        ------
        PlanningError
            The target is covered by a cell (as above) or cut off from the robot now, or the
            position is far from every unblocked node.
        """
        return self._replan(position, cells, world, force_full=False)

    def full_replan(self, position, cells: Optional[Cells] = None, world=None) -> np.ndarray:
        """:meth:`replan` with a full search (which refreshes the terminal field); raises
        :class:`PlanningError` whenever a cell covers the target."""
        return self._replan(position, cells, world, force_full=True)

    def _replan(self, position, cells, world, force_full: bool) -> np.ndarray:
        if cells is not None:
            self.update_cells(cells)
        t0 = time.perf_counter()
        st = self._stats
        vis = Visibility(world) if world is not None else None
        p, node, p_feasible = self._snap(position, vis)
        st["node"] = node
        covered = bool(self.blocked[self.target_node]) or not self.feasible(self.target)
        if covered and (force_full or self._field is None or self._near_target(node)):
            raise PlanningError(f"the target {_fmt(self.target)} is covered by a red blood "
                                "cell now")
        # A covered target far from the robot: keep the last field (no search from the
        # target can run now, and the cell will have moved on when the robot gets there).
        full = not covered and (force_full or self._field is None
                                or self._since_full >= self.full_every)
        st["target_covered"] = covered
        nodes, head = None, 0
        if not full:
            nodes, head = self._windowed(node)
            if nodes is None:
                if covered:
                    raise PlanningError(f"the target {_fmt(self.target)} is covered by a red "
                                        "blood cell now, and no exit of the window around "
                                        f"{_fmt(p)} leads to it")
                st["fallbacks"] += 1
                full = True
        if full:
            nodes, head = self._full(node)
        st["search_seconds"] = time.perf_counter() - t0
        st["replans"] += 1
        st[st["kind"]] += 1
        t1 = time.perf_counter()
        path = self._assemble(p, p_feasible, nodes, head, vis)
        st["smooth_seconds"] = time.perf_counter() - t1
        st["seconds"] = time.perf_counter() - t0
        return path

    def _snap(self, position, vis) -> tuple[np.ndarray, int, bool]:
        """The position, its nearest unblocked node (preferring one in sight when the snapshot
        is known) and whether the position itself is feasible now."""
        p = np.asarray(position, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(p)):
            raise PlanningError(f"position {_fmt(p)}: coordinates must be finite")
        feasible = self.feasible(p)
        h = self.lattice.spacing
        radii = ([h * math.sqrt(3.0) * (1 + 1e-9)] if feasible else []) + [START_SNAP_RADIUS]
        for radius in radii:
            ids, _ = self.lattice.candidates(p, radius)
            ids = ids[~self.blocked[ids]]
            if ids.size:
                break
        else:
            raise PlanningError(f"position {_fmt(p)}: no unblocked lattice node lies within "
                                f"{START_SNAP_RADIUS:g} a of it")
        if feasible and vis is not None:
            for v in ids[:8]:
                if vis.visible(p, self._positions[v]):
                    return p, int(v), True
        return p, int(ids[0]), feasible

    def _near_target(self, node: int) -> bool:
        """Whether the target node lies in the window around ``node``."""
        d = self._positions[self.target_node] - self._positions[node]
        return bool(d @ d <= self.window * self.window)

    def _full(self, node: int) -> tuple[np.ndarray, int]:
        cells, ids_flat, jumps, lengths = self._grid
        # grid_dijkstra itself over the unblocked nodes: every slot of a blocked node (its own
        # and its copies in the halos of the neighbouring blocks) reads as "no node".
        open_ids = np.where(self._blocked_at[ids_flat], np.int32(-1), ids_flat)
        dist, pred = grid_dijkstra(cells, open_ids, jumps, lengths, self.target_node, np.inf,
                                   -1, _NO_PENALTY)
        settled = np.count_nonzero(dist < np.inf)
        self._field, self._field_pred = dist, pred
        self._since_full = 1
        st = self._stats
        st.update(kind="full", expanded=int(settled), reached=int(settled), exits=0,
                  lattice_length=float(dist[node]), exit_node=self.target_node,
                  window_length=float(dist[node]))
        if not np.isfinite(dist[node]):
            raise PlanningError(f"the target {_fmt(self.target)} cannot be reached from "
                                f"{_fmt(self._positions[node])} now: cells or the wall seal "
                                "them off from each other")
        nodes = walk_predecessors(pred, node)
        c = self._positions[node]
        outside = np.sum((self._positions[nodes] - c) ** 2, axis=1) > self.window**2
        head = int(np.argmax(outside)) if outside.any() else len(nodes)
        return nodes, head

    def _windowed(self, node: int) -> tuple[Optional[np.ndarray], int]:
        shape, slot_of, ids, lo, h = self._box
        centre = self._positions[node]
        outer = self.window
        inner = outer - math.sqrt(3.0) * h
        offset, exits = shell_offset(shape, slot_of, ids, lo, h, centre, inner, outer,
                                     self.blocked, self._field, self._lower)
        if self._near_target(node):
            offset = min(offset, 0.0)  # the target's goal edge costs 0 (= F0 there)
        st = self._stats
        st["exits"] = int(exits)
        if not np.isfinite(offset):
            return None, 0
        cells, ids_flat, jumps, lengths = self._grid
        path, cost, expanded, reached = window_search(
            cells, ids_flat, jumps, lengths, self.blocked, self._positions, centre, outer,
            inner, node, self.target_node, self._field, self._lower, float(offset), self._g,
            self._pred, self._hpos, self._hkey, self._hg, self._hid, self._touched)
        st.update(expanded=int(expanded), reached=int(reached))
        if path.size == 0:
            return None, 0
        self._since_full += 1
        exit_node = int(path[-1])
        st.update(kind="windowed", lattice_length=float(cost), exit_node=exit_node,
                  window_length=float(cost - self._field[exit_node]))
        tail = walk_predecessors(self._field_pred, path[-1])
        return np.concatenate([path, tail[1:]]), int(path.size)

    def _assemble(self, p, p_feasible: bool, nodes: np.ndarray, head: int, vis) -> np.ndarray:
        """Position (when feasible), lattice nodes, target; the first ``head`` nodes (those
        in the window) smoothed against the snapshot when it is known."""
        pts = self._positions[nodes]
        start = [p[None]] if p_feasible else []
        if vis is None or not self.smooth or head < 2:
            return np.concatenate(start + [pts, self.target[None]])
        whole = head >= len(nodes)
        first = np.concatenate(start + [pts[:head]] + ([self.target[None]] if whole else []))
        sm = smooth_path(vis, first, self.lattice.spacing, sweeps=SMOOTH_SWEEPS,
                         iters=SMOOTH_ITERS, tol=SMOOTH_TOL, polish=False)
        if whole:
            return sm.points
        return np.concatenate([sm.points, pts[head:], self.target[None]])
