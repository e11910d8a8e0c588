"""The receding horizon of the global layer at scale (docs/method.md §6): lattice windows
along a route, one ahead of the robot at a time.

A single vessel at scale (a centimetre of arteriole) is one segment: its corridor is the
whole vessel, and a lattice of it would not fit. So the route is the vessel's axis (or, for a
network whose corridor does not fit, its route's segment axes) as a polyline, and the lattice
is built in a **window**: the route from the robot's arc position ``s`` back
:data:`WINDOW_BACK` and ahead :data:`WINDOW_LENGTH`, in a tube of half-width
``min(local radius, TUBE_HALF_WIDTH)`` about it (the robot's own position boxed in too). The
window's goal is a feasible node near the route point at its far end (the target itself in
the last window); the robot hands over to the next window, built from where it is, once it
comes within :data:`HANDOFF` of that goal. Memory is one window's, whatever the vessel's
length. Lengths in a.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.errors import PlanningError
from planner.geometry.blocks import (at_scale, block_cells, blocks_meeting, cells_in_blocks,
                                     join_cells)
from planner.geometry.rbc import Cells
from planner.geometry.world import World
from planner.global_planner.corridor import (CELL_REACH, LATTICE_BUDGET, corridor_fits,
                                             corridor_lattice, network_route)
from planner.global_planner.lattice import Lattice
from planner.global_planner.planner import GlobalPlanner

#: Route length a window's lattice covers ahead of the robot, a.
WINDOW_LENGTH = 600.0
#: Route length it covers behind the robot, a (room to re-plan after a step back).
WINDOW_BACK = 24.0
#: Half-width of the lattice's tube about the route, a: room to go round cells (about two cell
#: diameters each side), not the vessel's whole width.
TUBE_HALF_WIDTH = 16.0
#: Distance to a window's goal at which the next window takes over, a.
HANDOFF = 60.0
#: Longest piece of the route boxed on its own, a (the corridor's PIECE_LENGTH is the
#: shortest piece of a segment, which its radius may lengthen).
PIECE = 16.0


@dataclass(frozen=True)
class RoutePolyline:
    """A route as a polyline with the vessel's radius along it.

    Attributes
    ----------
    points : ndarray, shape (M, 3)
        From the start to the target, a.
    radius : ndarray, shape (M,)
        Lumen radius at each point, a.
    arc : ndarray, shape (M,)
        Arc length from the start, a.
    """

    points: np.ndarray
    radius: np.ndarray
    arc: np.ndarray

    @staticmethod
    def of(points: np.ndarray, radius: np.ndarray) -> "RoutePolyline":
        points = np.asarray(points, dtype=float)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
        return RoutePolyline(points, np.asarray(radius, dtype=float), arc)

    @property
    def length(self) -> float:
        return float(self.arc[-1])

    def at(self, s: float) -> np.ndarray:
        """The route point at arc length ``s`` (clipped to the route), (3,) a."""
        s = float(np.clip(s, 0.0, self.length))
        return np.array([np.interp(s, self.arc, self.points[:, d]) for d in range(3)])

    def _nearest(self, point) -> tuple[int, float, np.ndarray]:
        """(segment k, fraction t along it, the point (3,)) of the route nearest ``point``
        (a route of one point: that point, k = 0, t = 0)."""
        p = np.asarray(point, dtype=float)
        if len(self.points) == 1:
            return 0, 0.0, self.points[0].copy()
        a, b = self.points[:-1], self.points[1:]
        d = b - a
        t = np.clip(((p - a) * d).sum(axis=1) / np.maximum((d * d).sum(axis=1), 1e-300), 0, 1)
        foot = a + t[:, None] * d
        k = int(np.argmin(np.linalg.norm(foot - p, axis=1)))
        return k, float(t[k]), foot[k]

    def arc_of(self, point) -> float:
        """Arc length of the route point nearest ``point`` (3,), a."""
        k, t, _ = self._nearest(point)
        if len(self.points) == 1:
            return 0.0
        return float(self.arc[k] + t * (self.arc[k + 1] - self.arc[k]))

    def until(self, point) -> np.ndarray:
        """The route's points from its start to its point nearest ``point`` (3,), that point
        last, (K, 3), a."""
        k, _, foot = self._nearest(point)
        return np.concatenate([self.points[:k + 1], foot[None]])

    def boxes(self, s0: float, s1: float, half_width: float) -> np.ndarray:
        """Boxes (K, 2, 3), a, holding the tube of half-width ``min(radius, half_width)`` about
        the route between arc lengths ``s0`` and ``s1``, in pieces of at most :data:`PIECE`."""
        s0, s1 = max(0.0, s0), min(self.length, s1)
        n = max(1, int(math.ceil((s1 - s0) / PIECE)))
        s = np.linspace(s0, s1, n + 1)
        pts = np.stack([self.at(x) for x in s])
        r = np.minimum(np.interp(s, self.arc, self.radius), half_width)
        r = np.maximum(r[:-1], r[1:])[:, None]
        lo = np.minimum(pts[:-1], pts[1:]) - r
        hi = np.maximum(pts[:-1], pts[1:]) + r
        return np.stack([lo, hi], axis=1)


def axis_route(vessel, start, target, step: float = 8.0) -> RoutePolyline:
    """A single vessel's route: the start, its axis between the start's and the target's
    heights (every ``step`` a), the target."""
    z0, z1 = float(start[2]), float(target[2])
    n = max(1, int(math.ceil(abs(z1 - z0) / step)))
    z = np.linspace(z0, z1, n + 1)[1:-1]
    points = np.concatenate([np.asarray(start, dtype=float)[None], vessel.axis_point(z),
                             np.asarray(target, dtype=float)[None]])
    radius = np.concatenate([[vessel.section_radius(np.array(z0))],
                             vessel.section_radius(z), [vessel.section_radius(np.array(z1))]])
    return RoutePolyline.of(points, radius)


def network_polyline(vessel, edges: np.ndarray, start, target) -> RoutePolyline:
    """A network route's polyline: the start, the nodes the route's segments pass, the
    target, with each segment's larger end radius."""
    graph = vessel.network.graph
    pairs = graph.edges[edges]
    nodes = []
    for k in range(1, len(pairs)):  # the node each consecutive pair of segments shares
        shared = set(pairs[k - 1].tolist()) & set(pairs[k].tolist())
        nodes.append(shared.pop())
    r = graph.radii[edges].max(axis=1)
    points = np.concatenate([np.asarray(start, dtype=float)[None], graph.nodes[nodes, :3],
                             np.asarray(target, dtype=float)[None]])
    radius = np.concatenate([[r[0]], np.maximum(r[:-1], r[1:]), [r[-1]]])
    return RoutePolyline.of(points, radius)


def window_goal(lattice: Lattice, route: RoutePolyline, s: float,
                search: float = 6.0) -> np.ndarray:
    """A lattice node near the route point at arc length ``s``: the window's goal, (3,) a.

    The nearest node within ``search`` a (a cell may sit on the route there); walking back
    along the route until one is found.

    Raises
    ------
    PlanningError
        When no node lies near the route within the window.
    """
    for back in np.arange(0.0, 120.0, 4.0):
        ids, _ = lattice.candidates(route.at(s - back), search)
        if ids.size:
            return lattice.positions(ids[:1])[0]
    raise PlanningError(f"no lattice node near the route around {s:.0f} a along it: the tube "
                        "there is blocked")


@dataclass(frozen=True)
class Window:
    """One window of the receding horizon.

    Attributes
    ----------
    world : World
        The vessel with the cells of the blocks this window needs.
    planner : GlobalPlanner
        On the window's lattice over the world the global layer knows.
    goal : ndarray, shape (3,)
        The window's goal, a (the target in the last window).
    final : bool
        Whether the window reaches the target.
    """

    world: World
    planner: GlobalPlanner
    goal: np.ndarray
    final: bool


class WindowBuilder:
    """Builds the window ahead of a position, making the cells of the blocks it needs and
    forgetting those it no longer does (memory stays that of one window).

    Parameters
    ----------
    vessel : Vessel
    rbc : RbcSpec
    route : RoutePolyline
    target : array_like, shape (3,)
        a.
    spacing : float
        Lattice spacing, a.
    keep_clear : ndarray, shape (K, 3)
        Robot positions no cell may cover (the start and the target), a.
    known : callable
        ``known(world) -> World``: the world the global layer plans on (the cells, or the
        vessel alone).
    """

    def __init__(self, vessel, rbc, route: RoutePolyline, target, spacing: float,
                 keep_clear: np.ndarray, known):
        self.vessel, self.rbc, self.route = vessel, rbc, route
        self.target = np.asarray(target, dtype=float)
        self.spacing = float(spacing)
        self.keep_clear = keep_clear
        self.known = known
        self._cells: dict = {}
        self._counted: set = set()
        self.windows = 0
        self.max_nodes = 0
        self.cell_volume = 0.0
        self.lumen_volume = 0.0

    def _world(self, boxes: np.ndarray) -> World:
        need = [tuple(b) for b in blocks_meeting(boxes, CELL_REACH).tolist()]
        for block in need:
            if block not in self._cells:
                cells, volume = ((Cells.empty(), 0.0) if self.rbc.volume_fraction <= 0 else
                                 block_cells(self.vessel, self.rbc, block, self.keep_clear))
                self._cells[block] = cells
                if block not in self._counted:  # a block made again is the same block
                    self._counted.add(block)
                    self.cell_volume += float(cells.volumes.sum()) if len(cells) else 0.0
                    self.lumen_volume += volume
        keep = set(need)
        for block in [b for b in self._cells if b not in keep]:
            del self._cells[block]
        return World.build(self.vessel, join_cells([self._cells[b] for b in need]))

    def build(self, position, half_width: float = TUBE_HALF_WIDTH) -> Window:
        """The window ahead of ``position`` (3,) a, its tube ``half_width`` a about the route
        (where the vessel is narrower, the vessel's width)."""
        p = np.asarray(position, dtype=float)
        s0 = self.route.arc_of(p)
        s1 = s0 + WINDOW_LENGTH
        final = s1 >= self.route.length - HANDOFF
        boxes = self.route.boxes(s0 - WINDOW_BACK, s1, half_width)
        # The robot and (last window) the target boxed in too: either may lie off the tube.
        ends = [p] + ([self.target] if final else [])
        boxes = np.concatenate([boxes] + [np.stack([e - 4.0, e + 4.0])[None] for e in ends])
        world = self._world(boxes)
        known = self.known(world)
        volume = float(np.prod(boxes[:, 1] - boxes[:, 0], axis=1).sum())
        planner = GlobalPlanner(known, corridor_lattice(known, boxes, volume, self.spacing),
                                memory_budget=LATTICE_BUDGET)
        goal = self.target if final else window_goal(planner.lattice, self.route, s1)
        self.windows += 1
        self.max_nodes = max(self.max_nodes, planner.lattice.nodes)
        return Window(world, planner, goal, final)

    @property
    def volume_fraction(self) -> float:
        """Σ V_cell / lumen volume over every block made so far."""
        return self.cell_volume / self.lumen_volume if self.lumen_volume > 0 else 0.0


def target_world(vessel, rbc, target, keep_clear: np.ndarray) -> World:
    """The vessel with the cells of the blocks around ``target`` (3,) a, made as the last
    window makes them: enough to tell whether the target is feasible before any flight (a cell
    that covers it has its centre within its 8.4 a reach)."""
    p = np.asarray(target, dtype=float)
    blocks = blocks_meeting(np.stack([p, p])[None], 10.0)
    return World.build(vessel, cells_in_blocks(vessel, rbc, blocks, keep_clear).cells)


def choose_mode(vessel, rbc, start, target, spacing: float = 1.0):
    """The global layer's mode for one route and what it needs (docs/method.md §6).

    Returns
    -------
    mode : {'full', 'corridor', 'window'}
        ``full``: the vessel is not at scale (or is a mesh or a volume, which have no segment
        graph here). ``corridor``: a network or tree at scale whose route's corridor fits
        :data:`~planner.global_planner.corridor.LATTICE_BUDGET`. ``window``: a single vessel
        at scale, or a network route whose corridor does not fit.
    route : Route, RoutePolyline or None
        The network route (corridor), the polyline (window), or None (full).
    """
    if not at_scale(vessel, rbc) or not (vessel.is_network or vessel.has_axis):
        return "full", None
    start, target = np.asarray(start, dtype=float), np.asarray(target, dtype=float)
    if vessel.has_axis:
        return "window", axis_route(vessel, start, target)
    route = network_route(vessel, start, target)
    if corridor_fits(vessel, route, spacing):
        return "corridor", route
    return "window", network_polyline(vessel, route.edges, start, target)
