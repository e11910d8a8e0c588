"""A global layer whose cost follows the route, not the vessel (docs/method.md §6, at scale).

For a vessel at scale (:func:`planner.geometry.blocks.at_scale`) the whole lattice would
cost memory in proportion to the vessel; the route a robot flies touches a small part of it.
So the global layer goes in two stages:

1. **Route over the vessel's graph**: the segments of a network (or tree), weighted by
   their length, searched by Dijkstra from the segment that holds the start to the one that
   holds the target (each entered where the point projects on its axis).
2. **Corridor**: the 26-neighbour lattice only in the blocks that meet the route's segment
   boxes, on the same grid as the whole vessel's lattice (same origin and spacing), so its
   nodes are the full lattice's nodes there, and a path inside the corridor is one the full
   lattice has. The cells are made (:mod:`planner.geometry.blocks`) in the blocks within
   :data:`CELL_REACH` of those boxes: everything the lattice tests and the robot senses.

The mode rule (:func:`planner.global_planner.windows.choose_mode`): ``full`` for a vessel not
at scale (the whole vessel's lattice on the whole vessel's cells, as before); ``corridor`` for
a network or tree at scale whose corridor fits :data:`LATTICE_BUDGET`; ``window`` (the
receding horizon of :mod:`planner.global_planner.windows`) for a single vessel at scale or a
route whose corridor does not fit. Lengths in a.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from planner.errors import PlanningError
from planner.geometry.blocks import BlockCells, blocks_meeting, cells_in_blocks
from planner.geometry.vessel import Vessel
from planner.geometry.world import World
from planner.global_planner.lattice import BYTES_PER_NODE, Lattice, build_lattice
from planner.global_planner.planner import GlobalPlanner
from planner.global_planner.shortest_path import DEFAULT_BACKEND

#: Bytes a corridor lattice may take (nodes, their searches and the guide's): a fixed figure,
#: not the machine's free memory, so the same scene gives the same mode everywhere.
LATTICE_BUDGET = 1_000_000_000
#: How far beyond the corridor's boxes cells are made, a: a lattice block reaches 8 a past a
#: box, the sensor 12.5 a past the robot on each axis (22 a to a corner), a cell 8.4 a.
CELL_REACH = 40.0
#: Shortest piece a route segment is cut into for its corridor boxes, a.
PIECE_LENGTH = 16.0
#: The modes, as ``plan --json`` reports them under ``global.mode``.
MODES = ("full", "corridor", "window")


@dataclass(frozen=True)
class Route:
    """A route over a network's segment graph.

    Attributes
    ----------
    edges : ndarray of int64, shape (R,)
        The segments from the start's to the target's, in order.
    length : float
        Along the segment axes from the start's projection to the target's, a.
    """

    edges: np.ndarray
    length: float


def _segment_of(vessel: Vessel, point: np.ndarray) -> tuple[int, float]:
    """The segment holding ``point`` most deeply, and how far along its axis it lies, a."""
    network = vessel.network
    wall, plane_a, plane_b = network.point_parts(point)
    depth = np.minimum(wall, np.minimum(plane_a, plane_b))
    e = int(np.argmax(depth))
    f = network.fields
    h = float(np.clip((np.asarray(point) - f.seg_a[e]) @ f.seg_u[e], 0.0, f.seg_len[e]))
    return e, h


def network_route(vessel: Vessel, start, target) -> Route:
    """The shortest route over the segment graph from ``start`` to ``target`` (a, (3,)).

    Raises
    ------
    PlanningError
        When the two points lie in parts of the network that no chain of segments joins.
    """
    network = vessel.network
    edges = network.graph.edges
    length = network.fields.seg_len
    n = len(network.graph.nodes)
    (e0, h0), (e1, h1) = _segment_of(vessel, start), _segment_of(vessel, target)
    if e0 == e1:
        return Route(np.array([e0], dtype=np.int64), abs(h1 - h0))
    # Two virtual nodes, s = n and t = n + 1, joined to the ends of their segments.
    rows = np.concatenate([edges[:, 0], [n, n, edges[e1, 0], edges[e1, 1]]])
    cols = np.concatenate([edges[:, 1], [edges[e0, 0], edges[e0, 1], n + 1, n + 1]])
    weights = np.concatenate([length, [h0, length[e0] - h0, h1, length[e1] - h1]])
    graph = coo_matrix((np.maximum(weights, 1e-12), (rows, cols)), shape=(n + 2, n + 2)).tocsr()
    dist, pred = dijkstra(graph, directed=False, indices=n, return_predecessors=True)
    if not math.isfinite(dist[n + 1]):
        raise PlanningError("the start and the target lie in parts of the network that no "
                            "chain of segments joins")
    nodes = [n + 1]
    while nodes[-1] != n:
        nodes.append(int(pred[nodes[-1]]))
    inner = nodes[::-1][1:-1]  # the network nodes passed, start side first
    keys = np.sort(edges, axis=1) @ np.array([n, 1], dtype=np.int64)
    order = np.argsort(keys)
    pairs = np.sort(np.stack([inner[:-1], inner[1:]], axis=1), axis=1) @ np.array(
        [n, 1], dtype=np.int64) if len(inner) > 1 else np.zeros(0, dtype=np.int64)
    middle = order[np.searchsorted(keys[order], pairs)]
    route = np.concatenate([[e0], middle, [e1]]).astype(np.int64)
    return Route(route, float(dist[n + 1]))


def route_volume(vessel: Vessel, route: Route) -> float:
    """Lumen volume of the route's segments, a³ (what a corridor's node count follows)."""
    return float(vessel.network.volumes[route.edges].sum())


def corridor_fits(vessel: Vessel, route: Route, spacing: float = 1.0) -> bool:
    """Whether the route's corridor fits :data:`LATTICE_BUDGET` (else: windows)."""
    return corridor_bytes(route_volume(vessel, route), spacing) <= LATTICE_BUDGET


def corridor_bytes(lumen_volume: float, spacing: float = 1.0) -> float:
    """Bytes a corridor over ``lumen_volume`` a³ of lumen needs, estimated before building:
    its blocks hold up to ~1.2 × the lumen's nodes (the other segments' near junctions)."""
    return BYTES_PER_NODE * 1.2 * lumen_volume / spacing**3


def corridor_boxes(vessel: Vessel, route: Route) -> np.ndarray:
    """Boxes (K, 2, 3), a, whose union holds the route's segments: each segment cut into
    pieces about its radius long (at least :data:`PIECE_LENGTH`), each piece boxed with the
    spheres of the segment's larger radius at its ends, so a slanted segment is not charged
    its whole axis-aligned box."""
    f = vessel.network.fields
    out = []
    for e in route.edges.tolist():
        r = max(float(f.seg_ra[e]), float(f.seg_rb[e]))
        pieces = max(1, int(math.ceil(float(f.seg_len[e]) / max(PIECE_LENGTH, r))))
        t = np.linspace(0.0, 1.0, pieces + 1)[:, None]
        ends = f.seg_a[e] + t * (f.seg_b[e] - f.seg_a[e])
        lo = np.minimum(ends[:-1], ends[1:]) - r
        hi = np.maximum(ends[:-1], ends[1:]) + r
        out.append(np.stack([lo, hi], axis=1))
    return np.concatenate(out)


def corridor_lattice(world: World, boxes: np.ndarray, lumen_volume: float,
                     spacing: float = 1.0, upper: bool = True) -> Lattice:
    """The lattice in the blocks meeting ``boxes`` (K, 2, 3), on the full lattice's grid;
    ``lumen_volume`` (a³) of the route sizes the memory check made before anything is built
    (the build checks again on the blocks it meets).

    Raises
    ------
    PlanningError
        When the corridor would need more than :data:`LATTICE_BUDGET` bytes.
    """
    full_lo, _ = world.vessel.bounds()
    lo = full_lo + spacing * np.floor((boxes[:, 0].min(axis=0) - full_lo) / spacing)
    hi = boxes[:, 1].max(axis=0)
    shape = tuple(int(k) for k in np.floor((hi - lo) / spacing + 1e-9).astype(np.int64) + 1)
    volume = float(lumen_volume)
    need = corridor_bytes(volume, spacing)
    if need > LATTICE_BUDGET:
        raise PlanningError(
            f"the route's corridor (~{volume / spacing**3:,.0f} lattice nodes) would need "
            f"{need / 1e9:.2f} GB, more than the {LATTICE_BUDGET / 1e9:g} GB a corridor may "
            f"take; use a coarser --spacing (now {spacing:g} a) or nearer endpoints")
    return build_lattice(world, spacing, box=(lo, shape), parts=boxes,
                         memory_budget=LATTICE_BUDGET, upper=upper,
                         lumen_volume=1.2 * volume)


@dataclass(frozen=True)
class Corridor:
    """What the at-scale global layer prepared for one start and target.

    Attributes
    ----------
    world : World
        The vessel with the cells of the blocks made.
    route : Route
    boxes : ndarray, shape (R, 2, 3)
        The corridor's boxes, a.
    made : BlockCells or None
        The blocks whose cells were made, and their lumen volume (None: the world has the
        whole vessel's cells, a corridor asked for on a vessel not at scale).
    """

    world: World
    route: Route
    boxes: np.ndarray
    made: Optional[BlockCells]


def prepare_corridor(vessel: Vessel, rbc, start, target,
                     progress: Optional[Callable[[str, float], None]] = None,
                     route: Optional[Route] = None,
                     keep_clear: Optional[np.ndarray] = None) -> Corridor:
    """Route (unless given), corridor and the cells it needs, keeping ``keep_clear`` (K, 3)
    clear of cells (default: the start and the target).

    ``progress(stage, fraction)`` reports the stages ("routing", "placing cells").
    """
    if route is None:
        if progress is not None:
            progress("routing over the vessel graph", 0.0)
        route = network_route(vessel, np.asarray(start, dtype=float),
                              np.asarray(target, dtype=float))
    boxes = corridor_boxes(vessel, route)
    blocks = blocks_meeting(boxes, CELL_REACH)
    clear = (np.stack([np.asarray(start, dtype=float), np.asarray(target, dtype=float)])
             if keep_clear is None else keep_clear)
    made = cells_in_blocks(vessel, rbc, blocks, keep_clear=clear,
                           progress=None if progress is None
                           else (lambda f: progress("placing cells (per block)", f)))
    return Corridor(World.build(vessel, made.cells), route, boxes, made)


def corridor_planner(corridor: Corridor, world: World, spacing: float = 1.0,
                     backend: str = DEFAULT_BACKEND, upper: bool = True) -> GlobalPlanner:
    """A :class:`GlobalPlanner` on the corridor's lattice over ``world`` (the corridor's own
    world, or the vessel alone for ``--global-map vessel``), timed like
    :meth:`GlobalPlanner.build`."""
    t0 = time.perf_counter()
    lattice = corridor_lattice(world, corridor.boxes,
                               route_volume(corridor.world.vessel, corridor.route), spacing,
                               upper=upper)
    planner = GlobalPlanner(world, lattice, backend, memory_budget=LATTICE_BUDGET)
    planner.build_seconds = time.perf_counter() - t0
    return planner
