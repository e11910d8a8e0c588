"""The global layer (docs/method.md §6) as one call: lattice, Dijkstra, smoothing, guide,
proxy targets.

:func:`plan_global` builds the lattice of a world (or reuses a :class:`GlobalPlanner`), snaps
the start and the target to their nearest nodes and returns a :class:`GlobalPlan` with

* ``lattice_length`` — the pure lattice Dijkstra length between the snapped nodes (the SI's
  figure, up to 12.8 % above the geodesic);
* ``length`` / ``path`` — the shortest path smoothed against the real geometry
  (:mod:`planner.global_planner.smoothing`), from the actual start to the actual target:
  exact where the chord is clear, near-exact around cells;
* ``guide`` — the path handed to the local layer. A shortest path grazes cells at the 1 a
  clearance, which a noisy robot cannot follow without bumping, so the guide comes from a
  Dijkstra whose edge lengths are multiplied by ``1 + penalty · ((g - c) / g)²`` for a
  clearance bound ``c < g`` beyond the robot's radius at the edge's ends, ``g = guide_clearance
  - 1`` (default: aim for 3 a from the robot's centre to any obstacle), then smoothed without
  cutting back below the clearance it had. That Dijkstra runs once, from the target, so
  :meth:`GlobalPlan.replan` from any position costs a path walk and a smoothing — no new
  Dijkstra.

A :class:`GlobalPlanner` keeps the lattice and the last few distance fields, for the many
queries of the hierarchical loop and the survey. Lengths in a, times in seconds of wall time.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from numba import njit

from planner.config import ROBOT_RADIUS
from planner.errors import PlanningError
from planner.global_planner.lattice import Lattice, build_lattice
from planner.global_planner.shortest_path import (BACKENDS, DEFAULT_BACKEND, DistanceField,
                                                  distance_field, networkx_graph)
from planner.global_planner.smoothing import smooth_path
from planner.global_planner.visibility import Visibility, clearance_nodes
from planner.global_planner.waypoints import ProxyWaypoints

#: An infeasible start or robot position snaps to a node at most this far away, a.
START_SNAP_RADIUS = 3.0
#: Default guide clearance: robot centre to obstacle surface, a.
GUIDE_CLEARANCE = 3.0
#: Default guide penalty: an edge at zero clearance costs 1 + this times its length.
GUIDE_PENALTY = 10.0
#: Distance fields kept per planner (each 12 bytes per node).
FIELD_CACHE = 4


@njit(cache=True)
def _weighted_costs(indptr, indices, lengths, penalty):
    """Edge costs ``length (1 + mean penalty of the ends)``, row by row: the vectorised form
    would hold three edge-sized temporaries (~200 MB on the Fig. 4I lattice)."""
    cost = np.empty(lengths.shape[0])
    for row in range(indptr.shape[0] - 1):
        pr = penalty[row]
        for e in range(indptr[row], indptr[row + 1]):
            cost[e] = lengths[e] * (1.0 + 0.5 * (pr + penalty[indices[e]]))
    return cost


def _fmt(point) -> str:
    return "(" + ", ".join(f"{v:g}" for v in np.asarray(point, dtype=float).reshape(3)) + ")"


@dataclass(frozen=True)
class Snap:
    """A point snapped to the lattice.

    Attributes
    ----------
    point : ndarray, shape (3,)
        The point asked for, a.
    node : int
        Nearest suitable node.
    distance : float
        Distance from ``point`` to the node, a.
    feasible : bool
        Whether ``point`` itself is a feasible robot centre (if not, paths start at the node).
    reason : str or None
        Why ``point`` is infeasible.
    """

    point: np.ndarray
    node: int
    distance: float
    feasible: bool
    reason: Optional[str] = None


class GlobalPlanner:
    """A world's lattice with its distance fields, reusable across many queries.

    Parameters
    ----------
    world : World
    lattice : Lattice
    backend : {'grid', 'scipy', 'networkx'}
        Dijkstra backend for the pure shortest path; the guide uses grid (node penalties, no
        graph) when it is grid, else scipy (a weighted copy of the CSR graph). Same results.
    guide_clearance : float
        Clearance the guide aims for, robot centre to obstacle surface, a (> 1, < 5).
    guide_penalty : float
        Cost multiplier growth toward zero clearance (>= 0; 0 makes the guide the shortest path).
    build_seconds : float
        Time the lattice took, s (recorded by :meth:`build`).
    """

    def __init__(self, world, lattice: Lattice, backend: str = DEFAULT_BACKEND,
                 guide_clearance: float = GUIDE_CLEARANCE, guide_penalty: float = GUIDE_PENALTY,
                 build_seconds: float = 0.0, memory_budget: Optional[int] = None):
        if backend not in BACKENDS:
            raise PlanningError(f"backend: expected one of {', '.join(BACKENDS)} "
                                f"(got {backend!r})")
        if not 1.0 < guide_clearance < 5.0:
            raise PlanningError(f"guide clearance must lie in (1, 5) a (got {guide_clearance:g})")
        self.world = world
        self.lattice = lattice
        self.backend = backend
        self.guide_clearance = float(guide_clearance)
        self.guide_penalty = float(guide_penalty)
        self.build_seconds = float(build_seconds)
        self.memory_budget = memory_budget
        self.vis = Visibility(world)
        self._fields: OrderedDict = OrderedDict()
        self._stopped: Optional[DistanceField] = None  # plan's last search stopped at a target
        self._guide_fields: OrderedDict = OrderedDict()
        self._guide_weights = None
        self._guide_penalty: Optional[np.ndarray] = None
        self._nx = None

    @classmethod
    def build(cls, world, spacing: float = 1.0, endpoints=None, margin: float = 10.0,
              backend: str = DEFAULT_BACKEND, memory_budget: Optional[int] = None,
              upper: bool = True, **kwargs) -> "GlobalPlanner":
        """Build the lattice (timed) and wrap it; see :func:`build_lattice` for the arguments
        (``upper=False`` stores both edge directions: faster queries, more memory)."""
        t0 = time.perf_counter()
        lattice = build_lattice(world, spacing, endpoints=endpoints, margin=margin,
                                memory_budget=memory_budget, upper=upper)
        planner = cls(world, lattice, backend, memory_budget=memory_budget, **kwargs)
        if backend == "networkx":
            planner._nx = networkx_graph(lattice, memory_budget)
        planner.build_seconds = time.perf_counter() - t0
        return planner

    # --- snapping -----------------------------------------------------------------------------

    def snap(self, point, role: str = "target") -> Snap:
        """Snap a point to the nearest node (preferring one it sees in a straight line).

        Parameters
        ----------
        point : array_like, shape (3,)
            a.
        role : str
            'target' (must be feasible), 'start' or 'position' (may be infeasible within
            ``START_SNAP_RADIUS`` a of a node); used in messages.

        Raises
        ------
        PlanningError
            Infeasible target; infeasible start/position with no node within 3 a; a point
            farther than h√3 from every node.
        """
        p = np.asarray(point, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)):
            raise PlanningError(f"{role} {_fmt(p)}: coordinates must be finite")
        reason = None if self.vis.feasible(p[None])[0] else self.world.why_infeasible(p)
        h = self.lattice.spacing
        if reason is not None:
            if role == "target":
                raise PlanningError(f"target {_fmt(p)} is {reason}")
            ids, dist = self.lattice.candidates(p, START_SNAP_RADIUS)
            if ids.size == 0:
                raise PlanningError(f"{role} {_fmt(p)} is {reason}, and no lattice node lies "
                                    f"within {START_SNAP_RADIUS:g} a of it")
            return Snap(p, int(ids[0]), float(dist[0]), False, reason)
        radius = h * math.sqrt(3.0) * (1 + 1e-9)
        ids, dist = self.lattice.candidates(p, radius)
        if ids.size == 0:
            raise PlanningError(
                f"{role} {_fmt(p)} is farther than h√3 = {h * math.sqrt(3):.3g} a from every "
                "lattice node (a pocket the lattice misses, or outside its box); try a finer "
                "--spacing")
        pos = self.lattice.positions(ids)
        for n, d, q in zip(ids, dist, pos):
            if self.vis.visible(p, q):
                return Snap(p, int(n), float(d), True)
        return Snap(p, int(ids[0]), float(dist[0]), True)

    # --- distance fields ----------------------------------------------------------------------

    def field(self, source: int) -> DistanceField:
        """Pure-length distance field from node ``source`` (cached)."""
        return self._cached(self._fields, int(source), lambda: distance_field(
            self.lattice, source, self.backend, nx_graph=self._nx))

    def guide_field(self, target: int, limit: Optional[float] = None) -> DistanceField:
        """Clearance-weighted distance field from node ``target`` (cached).

        ``limit`` (cost units, about a) stops the search there; a cached field searched at
        least as far (or in full) is reused.
        """
        key = int(target)
        have = self._guide_fields.get(key)
        if have is not None and have.limit is not None and (limit is None or have.limit < limit):
            del self._guide_fields[key]  # searched too short for this request
        if self.backend == "grid":
            penalty = self.node_penalty()
            return self._cached(self._guide_fields, key, lambda: distance_field(
                self.lattice, target, "grid", limit=limit,
                penalty=penalty if np.any(penalty > 0) else None))
        return self._cached(self._guide_fields, key, lambda: distance_field(
            self.lattice, target, "scipy", weights=self.guide_weights(), limit=limit))

    def _start_field(self, source: int, target: int) -> DistanceField:
        """A field from ``source`` in which ``target`` is settled, for :meth:`plan`.

        Only the path to the target is needed: a grid search that stops once the target is
        settled gives that path to the bit. It is kept apart from the whole fields (the
        survey and the re-planner need those) and serves later targets it settled; a target
        beyond it gets the whole field, cached as usual.
        """
        if source in self._fields or self.backend != "grid":
            return self.field(source)
        stopped = self._stopped
        if stopped is not None and stopped.source == source:
            return stopped if stopped.reachable(target) else self.field(source)
        self._stopped = distance_field(self.lattice, source, "grid", target=target)
        return self._stopped

    @staticmethod
    def _cached(cache: OrderedDict, key: int, make) -> DistanceField:
        if key in cache:
            cache.move_to_end(key)
            return cache[key]
        value = make()
        cache[key] = value
        while len(cache) > FIELD_CACHE:
            cache.popitem(last=False)
        return value

    def node_clearance(self) -> np.ndarray:
        """Clearance bound beyond the robot's 1 a at every node, shape (N,), a (float32)."""
        lat = self.lattice
        return clearance_nodes(self.vis.cargs, lat.lo, lat.spacing,
                               np.asarray(lat.shape, dtype=np.int64), lat.flat)

    def node_penalty(self) -> np.ndarray:
        """Per-node guide penalty ``guide_penalty ((g - c) / g)²`` (c the node clearance
        clipped at g = guide clearance - 1 a), shape (N,), float64; built once."""
        if self._guide_penalty is None:
            g = self.guide_clearance - ROBOT_RADIUS
            shortfall = (g - np.minimum(self.node_clearance(), g)) / g
            self._guide_penalty = (self.guide_penalty * shortfall * shortfall).astype(
                np.float64)
        return self._guide_penalty

    def guide_weights(self):
        """The lattice with clearance-weighted edge costs (a ``scipy.sparse.csr_matrix`` of
        the graph's sparsity), built once."""
        if self._guide_weights is None:
            import scipy.sparse as sp

            penalty = self.node_penalty()
            graph = self.lattice.graph
            if not np.any(penalty > 0):
                self._guide_weights = graph
            else:
                cost = _weighted_costs(graph.indptr, graph.indices, graph.data, penalty)
                # Shares the lattice's index arrays: only the costs are new.
                self._guide_weights = sp.csr_matrix((cost, graph.indices, graph.indptr),
                                                    shape=graph.shape)
        return self._guide_weights

    # --- queries ------------------------------------------------------------------------------

    def guide_path(self, position, target: Snap, limit: Optional[float] = None) -> np.ndarray:
        """Clearance-aware guide from ``position`` to the target, (K, 3), a (no new Dijkstra
        once the target's guide field exists).

        ``limit`` bounds the target's guide search (cost units, about a; see
        :meth:`guide_field`); a position beyond it falls back to a full search.
        """
        p = np.asarray(position, dtype=float).reshape(3)
        if self.world.vessel.is_free and len(self.world.cells) == 0:
            return np.stack([p, target.point])  # nothing to go around
        gf = self.guide_field(target.node, limit)
        s = self.snap(p, "position")
        if gf.limit is not None and not gf.reachable(s.node):
            gf = self.guide_field(target.node)
        if not gf.reachable(s.node):
            raise PlanningError(f"the target {_fmt(target.point)} cannot be reached from "
                                f"{_fmt(p)}: they lie in parts of the free space that cells "
                                "or the wall seal off from each other")
        nodes = gf.path_to_source(s.node)
        pts = self.lattice.positions(nodes)
        parts = ([p[None]] if s.feasible else []) + [pts, target.point[None]]
        # The guide needs to be clear and smooth, not minimal: a few cheap refinement sweeps.
        sm = smooth_path(self.vis, np.concatenate(parts), self.lattice.spacing,
                         cap_margin=self.guide_clearance - ROBOT_RADIUS, sweeps=2, iters=8, tol=1e-3)
        return sm.points

    def plan(self, start, target, guide: bool = True, lookahead: float = 12.0) -> "GlobalPlan":
        """Shortest path (lattice and smoothed) and guide from ``start`` to ``target``.

        Parameters
        ----------
        start, target : array_like, shape (3,)
            a.
        guide : bool
            Also compute the clearance-aware guide (one weighted Dijkstra from the target).
        lookahead : float
            ℓ for :meth:`GlobalPlan.waypoints`, a.

        Raises
        ------
        PlanningError
            Infeasible target, start too far from the lattice, or unreachable target.
        """
        t_snap = self.snap(target, "target")
        s_snap = self.snap(start, "start")
        t0 = time.perf_counter()
        f = self._start_field(s_snap.node, t_snap.node)
        if not f.reachable(t_snap.node):
            raise PlanningError(
                f"target {_fmt(t_snap.point)} cannot be reached from start "
                f"{_fmt(s_snap.point)}: they lie in parts of the free space that cells or the "
                "wall seal off from each other")
        lattice_length = f.distance(t_snap.node)
        nodes = f.path_from_source(t_snap.node)
        query_seconds = time.perf_counter() - t0

        t1 = time.perf_counter()
        lattice_pts = self.lattice.positions(nodes)
        parts = ([s_snap.point[None]] if s_snap.feasible else []) + [lattice_pts,
                                                                     t_snap.point[None]]
        sm = smooth_path(self.vis, np.concatenate(parts), self.lattice.spacing)
        smooth_seconds = time.perf_counter() - t1

        notes = []
        if not s_snap.feasible:
            notes.append(f"start {_fmt(s_snap.point)} is {s_snap.reason}; the path starts at "
                         f"the nearest lattice node, {s_snap.distance:.3g} a away")
        if sm.unverified:
            notes.append(f"{sm.unverified} lattice edge(s) of the path clip a cell or the wall "
                         "and no way round them was found on a fine grid (the lattice leaks "
                         "through a pinch there); try a finer --spacing")
        guide_pts, guide_seconds = None, 0.0
        if guide:
            t2 = time.perf_counter()
            guide_pts = self.guide_path(s_snap.point if s_snap.feasible
                                        else lattice_pts[0], t_snap)
            guide_seconds = time.perf_counter() - t2
        return GlobalPlan(
            start=s_snap.point, target=t_snap.point, start_snap=s_snap, target_snap=t_snap,
            lattice_length=float(lattice_length), length=sm.length, path=sm.points,
            lattice_path=lattice_pts, guide=guide_pts, nodes=self.lattice.nodes,
            edges=self.lattice.edges, spacing=self.lattice.spacing, backend=self.backend,
            build_seconds=self.build_seconds, query_seconds=query_seconds,
            dijkstra_seconds=f.seconds, smooth_seconds=smooth_seconds,
            guide_seconds=guide_seconds, unverified_segments=sm.unverified, notes=notes,
            lookahead=float(lookahead), planner=self,
        )


@dataclass(eq=False)
class GlobalPlan:
    """The result of :func:`plan_global`.

    Attributes
    ----------
    start, target : ndarray, shape (3,)
        The points asked for, a.
    start_snap, target_snap : Snap
        Their lattice nodes.
    lattice_length : float
        Pure lattice Dijkstra length between the snapped nodes, a.
    length : float
        Smoothed shortest-path length from the start (its node if the start is infeasible) to
        the target, a.
    path : ndarray, shape (K, 3)
        Smoothed shortest path, a; every segment certified clear.
    lattice_path : ndarray, shape (n, 3)
        The lattice nodes of the Dijkstra path, a.
    guide : ndarray, shape (K', 3) or None
        Clearance-aware guide for the local layer, start to target, a.
    nodes, edges : int
        Lattice size.
    spacing : float
        h, a.
    backend : str
    build_seconds : float
        Lattice build, s.
    query_seconds : float
        Dijkstra (or a cached field) and path extraction of this query, s.
    dijkstra_seconds : float
        The one-source Dijkstra itself, s (when the field came from the cache: when it ran).
    smooth_seconds, guide_seconds : float
        Smoothing of the shortest path; guide (weighted Dijkstra + smoothing), s.
    unverified_segments : int
        Path segments that could not be certified clear (0 normally).
    notes : list of str
        Things a user should know (a snapped infeasible start...).
    lookahead : float
        ℓ for :meth:`waypoints`, a.
    """

    start: np.ndarray
    target: np.ndarray
    start_snap: Snap
    target_snap: Snap
    lattice_length: float
    length: float
    path: np.ndarray
    lattice_path: np.ndarray
    guide: Optional[np.ndarray]
    nodes: int
    edges: int
    spacing: float
    backend: str
    build_seconds: float
    query_seconds: float
    dijkstra_seconds: float
    smooth_seconds: float
    guide_seconds: float
    unverified_segments: int
    notes: list
    lookahead: float
    planner: GlobalPlanner = field(repr=False)

    @property
    def lattice(self) -> Lattice:
        return self.planner.lattice

    @property
    def start_node(self) -> int:
        return self.start_snap.node

    @property
    def target_node(self) -> int:
        return self.target_snap.node

    @property
    def straight_line(self) -> float:
        """Euclidean distance start → target, a."""
        return float(np.linalg.norm(self.target - self.start))

    def replan(self, position) -> np.ndarray:
        """Guide from ``position`` to the target, shape (K, 3), a — no new Dijkstra.

        Parameters
        ----------
        position : array_like, shape (3,)
            The robot's centre, a. An infeasible position (possible only within 3 a of a node)
            starts the guide at its nearest node.

        Raises
        ------
        PlanningError
            When the position is far from every node or cut off from the target.
        """
        return self.planner.guide_path(position, self.target_snap)

    def waypoints(self, lookahead: Optional[float] = None, **kwargs) -> ProxyWaypoints:
        """Proxy targets along the guide (the shortest path if no guide was computed)."""
        path = self.guide if self.guide is not None else self.path
        return ProxyWaypoints(path, self.lookahead if lookahead is None else lookahead,
                              **kwargs)

    def summary(self) -> dict:
        """JSON-ready figures (the ``microbot shortest-path`` keys and more)."""
        return {
            "length": self.length,
            "lattice_length": self.lattice_length,
            "straight_line": self.straight_line,
            "nodes": self.nodes,
            "edges": self.edges,
            "backend": self.backend,
            "spacing": self.spacing,
            "build_seconds": self.build_seconds,
            "query_seconds": self.query_seconds,
            "smooth_seconds": self.smooth_seconds,
            "start": self.start.tolist(),
            "target": self.target.tolist(),
            "start_snap_distance": self.start_snap.distance,
            "target_snap_distance": self.target_snap.distance,
            "path_points": int(len(self.path)),
            "unverified_segments": self.unverified_segments,
            "notes": list(self.notes),
        }


def plan_global(world, start, target, spacing: float = 1.0, lookahead: float = 12.0,
                backend: str = DEFAULT_BACKEND, guide: bool = True, margin: float = 10.0,
                memory_budget: Optional[int] = None,
                planner: Optional[GlobalPlanner] = None, **kwargs) -> GlobalPlan:
    """Plan globally from ``start`` to ``target`` (docs/method.md §6).

    Parameters
    ----------
    world : World
    start, target : array_like, shape (3,)
        a.
    spacing : float
        Lattice spacing h, a.
    lookahead : float
        Proxy-target look-ahead ℓ, a.
    backend : {'grid', 'scipy', 'networkx'}
    guide : bool
        Compute the clearance-aware guide too (needed by the local layer; the CLI's
        ``shortest-path`` skips it).
    margin : float
        Free space: room around start and target in the lattice box, a.
    memory_budget : int, optional
        Bytes the lattice may take (default: 80 % of MemAvailable).
    planner : GlobalPlanner, optional
        Reuse this planner (its lattice, fields and backend) instead of building one.
    **kwargs
        ``guide_clearance``, ``guide_penalty``, ``upper`` for a new :class:`GlobalPlanner`.

    Returns
    -------
    GlobalPlan

    Raises
    ------
    PlanningError
        Bad spacing or backend, a lattice too large for memory, an infeasible target, a start
        or target the lattice cannot reach, or start and target in different components.
    """
    if planner is None:
        planner = GlobalPlanner.build(world, spacing, endpoints=np.stack(
            [np.asarray(start, dtype=float), np.asarray(target, dtype=float)]), margin=margin,
            backend=backend, memory_budget=memory_budget, **kwargs)
    return planner.plan(start, target, guide=guide, lookahead=lookahead)
