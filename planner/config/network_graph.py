"""Vessel networks as a graph: nodes with radii, edges with end radii (docs/method.md §2).

A network's lumen is the union over edges of the round cone between the edge's two end
spheres; at a node of degree 1 (an *open end*) the edge's round cone is cut by the plane
through the node perpendicular to the edge. This module holds the graph only (checked, with
every default resolved); the lumen's geometry lives in :mod:`planner.geometry.network`.

:func:`check_network` reads the YAML lists and raises a :class:`~planner.errors.SceneError`
that names the key and index (``vessel.edges[2]: ...``). It imports nothing from the rest of
:mod:`planner.config` (the specs call it), so a tree (:mod:`planner.config.tree`) and a typed
network share it.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from planner.errors import SceneError

#: The robot radius a: every edge end radius must exceed it (else no robot centre fits).
CLEARANCE = 1.0
#: Coordinates and radii are kept within ±this many a (sizes beyond overflow nothing, and no
#: vessel of a microrobot is a metre long).
MAX_COORDINATE = 1e6
#: Most edges a network may have (a tree of 16 generations has 131 071).
MAX_EDGES = 200_000
#: The tiny excess that keeps a default endpoint "1 a inside" feasible under rounding.
INSIDE_EXCESS = 1e-9
#: Most bins of a network's spatial index (:mod:`planner.geometry.network`; 8 bytes each).
MAX_BINS = 2_000_000


def index_bin_size(box_volume: float, r_min: float) -> float:
    """Edge of the network index's cubic bins, a: half the thinnest radius ``r_min``, or the
    edge that keeps a box of ``box_volume`` (a³) within :data:`MAX_BINS` bins."""
    return max(0.5 * r_min, (box_volume / MAX_BINS) ** (1.0 / 3.0))


class NetworkArrays(NamedTuple):
    """A checked network, every edge radius resolved; lengths in a.

    Attributes
    ----------
    nodes : ndarray, shape (N, 4) float64
        ``x, y, z, radius`` per node.
    edges : ndarray, shape (E, 2) int64
        Node indices ``i, j`` per edge (the edge's axis runs from i to j).
    radii : ndarray, shape (E, 2) float64
        The edge's radius at node i and at node j.
    """

    nodes: np.ndarray
    edges: np.ndarray
    radii: np.ndarray

    @property
    def degree(self) -> np.ndarray:
        """Edges at each node, int64 (N,)."""
        return np.bincount(self.edges.ravel(), minlength=len(self.nodes)).astype(np.int64)

    @property
    def open_nodes(self) -> np.ndarray:
        """The open ends (nodes of degree 1) in node order, int64 (K,)."""
        return np.flatnonzero(self.degree == 1).astype(np.int64)

    def open_ends(self) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """Per open end, in node order: (centre (3,), inward unit normal (3,), radius).

        The centre is the node, the normal runs along its edge into the lumen and the radius
        is that of the cut disc (the end sphere's when this end is the wider one, else the
        cone's section at the node, see :func:`end_radius`).
        """
        table = self.first_edges()
        return [self.open_end(int(node), table) for node in self.open_nodes]

    def open_end(self, node: int, table=None) -> tuple[np.ndarray, np.ndarray, float]:
        """:meth:`open_ends`' entry of one node (an open end); ``table`` is
        :meth:`first_edges` if the caller has it."""
        first, sides = self.first_edges() if table is None else table
        e, side = int(first[node]), int(sides[node])
        here, there = self.edges[e, side], self.edges[e, 1 - side]
        p, q = self.nodes[here, :3], self.nodes[there, :3]
        length = float(np.linalg.norm(q - p))
        r_here, r_there = self.radii[e, side], self.radii[e, 1 - side]
        return p.copy(), (q - p) / length, end_radius(float(r_here), float(r_there), length)

    def edge_at(self, node: int) -> tuple[int, int]:
        """(edge, side) of the first edge at ``node``: side 0 when the node is the edge's i."""
        e, side = self.first_edges()
        return int(e[node]), int(side[node])

    def first_edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Per node, the first edge at it and its side (0: the node is the edge's i), int64
        (N,) each; -1 for a node on no edge. One pass over the edges (a tree of 16
        generations has 65 536 open ends: a search per end took minutes)."""
        flat = self.edges.ravel()
        nodes, first = np.unique(flat, return_index=True)
        edge = np.full(len(self.nodes), -1, dtype=np.int64)
        side = np.full(len(self.nodes), -1, dtype=np.int64)
        edge[nodes], side[nodes] = first // 2, first % 2
        return edge, side

    def inside_point(self, k: int, depth: float = CLEARANCE) -> tuple[float, float, float]:
        """The point ``depth`` (a, times 1 + 1e-9) inside open end ``k`` (node order), on its
        axis: the default start (k = 0) and target (k = 1)."""
        centre, normal, _ = self.open_end(int(self.open_nodes[k]))
        p = centre + depth * (1.0 + INSIDE_EXCESS) * normal
        return (float(p[0]), float(p[1]), float(p[2]))


def end_radius(r_here: float, r_there: float, length: float) -> float:
    """Radius of the disc that cuts a round cone at one end, a.

    The round cone of radii ``r_here`` and ``r_there`` a distance ``length`` apart meets the
    plane through its ``r_here`` end in the end sphere's great circle when that end is the
    wider one; when it is the narrower one, the cone's side reaches past the sphere there and
    the disc's radius is ``r_here / cos θ``, ``sin θ = (r_there - r_here) / length``.
    """
    if r_here >= r_there:
        return r_here
    s = (r_there - r_here) / length
    return r_here / math.sqrt(1.0 - s * s)


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(f"{where}: expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise SceneError(f"{where}: expected a finite number, got {value!r}")
    if abs(value) > MAX_COORDINATE:
        raise SceneError(f"{where}: must lie within ±{MAX_COORDINATE:g} a (got {value:g})")
    return value


def _index(value: Any, where: str, n_nodes: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (
            isinstance(value, float) and not value.is_integer()):
        raise SceneError(f"{where}: expected a node index (a whole number), got {value!r}")
    i = int(value)
    if not 0 <= i < n_nodes:
        raise SceneError(f"{where}: node {i} does not exist (the nodes are 0..{n_nodes - 1})")
    return i


def parse_nodes(raw: Any, key: str = "vessel.nodes") -> tuple[tuple[float, ...], ...]:
    """The ``nodes`` list as a tuple of ``(x, y, z, radius)`` floats, each radius > 0."""
    if not isinstance(raw, (list, tuple)) or len(raw) < 2:
        raise SceneError(f"{key}: expected a list of at least two [x, y, z, radius] nodes, "
                         f"got {raw!r}")
    nodes = []
    for i, node in enumerate(raw):
        where = f"{key}[{i}]"
        if not isinstance(node, (list, tuple)) or len(node) != 4:
            raise SceneError(f"{where}: expected [x, y, z, radius], got {node!r}")
        x, y, z, r = (_number(v, where) for v in node)
        if r <= 0:
            raise SceneError(f"{where}: the radius must be > 0 (got {r:g})")
        nodes.append((x, y, z, r))
    return tuple(nodes)


def parse_edges(raw: Any, nodes: tuple, key: str = "vessel.edges") -> tuple[tuple, ...]:
    """The ``edges`` list as tuples ``(i, j)`` or ``(i, j, r_i, r_j)`` (ints, then floats)."""
    if not isinstance(raw, (list, tuple)) or len(raw) == 0:
        raise SceneError(f"{key}: expected a list of edges [i, j] or [i, j, r_i, r_j], "
                         f"got {raw!r}")
    if len(raw) > MAX_EDGES:
        raise SceneError(f"{key}: at most {MAX_EDGES:,} edges (got {len(raw):,})")
    edges = []
    for k, edge in enumerate(raw):
        where = f"{key}[{k}]"
        if not isinstance(edge, (list, tuple)) or len(edge) not in (2, 4):
            raise SceneError(f"{where}: expected [i, j] or [i, j, r_i, r_j], got {edge!r}")
        i, j = (_index(v, where, len(nodes)) for v in edge[:2])
        if len(edge) == 4:
            ri, rj = (_number(v, where) for v in edge[2:])
            if ri <= 0 or rj <= 0:
                raise SceneError(f"{where}: the radii must be > 0 (got {ri:g}, {rj:g})")
            edges.append((i, j, ri, rj))
        else:
            edges.append((i, j))
    return tuple(edges)


def check_network(nodes: tuple, edges: tuple, key: str = "vessel",
                  thin_ok: bool = False) -> NetworkArrays:
    """Check a parsed network and resolve its edge radii: :func:`check_network_arrays` of
    :func:`network_arrays`."""
    return check_network_arrays(network_arrays(nodes, edges), key, thin_ok)


def check_network_arrays(arrays: NetworkArrays, key: str = "vessel",
                         thin_ok: bool = False) -> NetworkArrays:
    """Check a network's arrays (read only); returns them.

    ``thin_ok`` lets edges be as thin as the robot or thinner (a Murray tree's last
    generations: no robot centre fits there, which matters only for an endpoint placed there).

    Raises
    ------
    SceneError
        Naming the key and index: a zero-length or repeated edge, an end radius within the
        robot's 1 a clearance, radii that differ by the edge's length or more (one end sphere
        would contain the other), an open end too short for a robot, a network that is not
        connected or has fewer than two open ends. Edges may overlap anywhere (the lumen is
        their union), even over an open end (see :func:`covered_open_ends`).
    """
    pts, radii = arrays.nodes[:, :3], arrays.radii
    i, j = arrays.edges[:, 0], arrays.edges[:, 1]
    length = np.sqrt(((pts[j] - pts[i]) ** 2).sum(axis=1))
    # The checks run on all edges at once (a 16-generation tree has 131 071); the first
    # failing edge is reported, in the order a loop over the edges would meet it.
    pair = np.sort(arrays.edges, axis=1)
    _, first_of = np.unique(pair, axis=0, return_index=True)
    repeat = np.ones(len(pair), dtype=bool)
    repeat[first_of] = False
    thin = np.zeros(len(pair), dtype=bool) if thin_ok else radii.min(axis=1) <= CLEARANCE
    nested = np.abs(radii[:, 0] - radii[:, 1]) >= length
    bad = (i == j) | repeat | (length == 0.0) | thin | nested
    if bad.any():
        k = int(np.argmax(bad))
        where = f"{key}.edges[{k}]"
        a, b = int(i[k]), int(j[k])
        if a == b:
            raise SceneError(f"{where}: joins node {a} to itself (a zero-length edge)")
        if repeat[k]:
            same = np.flatnonzero((pair == pair[k]).all(axis=1))[0]
            raise SceneError(f"{where}: repeats {key}.edges[{same}] (nodes {a} and {b})")
        if length[k] == 0.0:
            raise SceneError(f"{where}: nodes {a} and {b} are at the same place "
                             "(a zero-length edge)")
        ri, rj = float(radii[k, 0]), float(radii[k, 1])
        if thin[k]:
            raise SceneError(f"{where}: its radius ({ri:g} at node {a}, {rj:g} at node {b}) must "
                             f"exceed the robot's {CLEARANCE:g} a clearance")
        raise SceneError(f"{where}: its radii {ri:g} and {rj:g} differ by the edge's length "
                         f"{length[k]:g} or more, so one end sphere would contain the other")
    component = _component_of_first(arrays.edges, len(pts))
    if not component.all():
        lost = np.flatnonzero(~component)
        shown = ", ".join(str(n) for n in lost[:8]) + (", ..." if lost.size > 8 else "")
        raise SceneError(f"{key}.edges: the network is disconnected: node(s) {shown} cannot be "
                         "reached from node 0")
    opens = arrays.open_nodes
    if opens.size < 2:
        raise SceneError(f"{key}.edges: a network needs at least two open ends (nodes on one "
                         f"edge only), for the default start and target and a flow's inlet "
                         f"and outlet; this one has {opens.size}")
    first, _ = arrays.first_edges()
    e_open = first[opens]
    short = length[e_open] <= 2 * CLEARANCE
    if short.any():
        k = int(np.argmax(short))
        e, node = int(e_open[k]), int(opens[k])
        raise SceneError(f"{key}.edges[{e}]: ends open at node {node} but is only "
                         f"{length[e]:g} a long; a robot needs more than {2 * CLEARANCE:g} a")
    return arrays


def network_arrays(nodes: tuple, edges: tuple) -> NetworkArrays:
    """Arrays of a parsed network (no checks): an edge without radii takes its nodes'."""
    node_arr = np.asarray(nodes, dtype=np.float64).reshape(-1, 4)
    index = np.array([[int(e[0]), int(e[1])] for e in edges], dtype=np.int64).reshape(-1, 2)
    radii = np.array([[float(e[2]), float(e[3])] if len(e) == 4
                      else [node_arr[int(e[0]), 3], node_arr[int(e[1]), 3]] for e in edges],
                     dtype=np.float64).reshape(-1, 2)
    return NetworkArrays(node_arr, index, radii)


def _component_of_first(edges: np.ndarray, n_nodes: int) -> np.ndarray:
    """Bool (N,): the nodes connected to node 0."""
    neighbours: list[list[int]] = [[] for _ in range(n_nodes)]
    for i, j in edges.tolist():
        neighbours[i].append(j)
        neighbours[j].append(i)
    seen = np.zeros(n_nodes, dtype=bool)
    seen[0] = True
    stack = [0]
    while stack:
        for m in neighbours[stack.pop()]:
            if not seen[m]:
                seen[m] = True
                stack.append(m)
    return seen


def round_cone_depth(points: np.ndarray, a: np.ndarray, b: np.ndarray, ra: float,
                     rb: float) -> np.ndarray:
    """Signed depth inside the (uncut) round cone of spheres (a, ra) and (b, rb), a.

    Positive inside: the distance to the surface. points (P, 3) -> (P,). A plain numpy
    version of the compiled kernel (:func:`planner.geometry.network_kernels.segment_depth`), for the
    checks here, where only a handful of points are tested.
    """
    axis = b - a
    length = float(np.linalg.norm(axis))
    u = axis / length
    rel = points - a
    h = rel @ u
    rho = np.sqrt(np.maximum((rel * rel).sum(axis=1) - h * h, 0.0))
    slope = (ra - rb) / length
    cos = math.sqrt(1.0 - slope * slope)
    k = -slope * rho + cos * h
    side = ra - (cos * rho + slope * h)
    cap_a = ra - np.hypot(rho, h)
    cap_b = rb - np.hypot(rho, h - length)
    return np.where(k < 0, cap_a, np.where(k > cos * length, cap_b, side))


def covered_open_ends(arrays: NetworkArrays) -> list[tuple[int, int]]:
    """(node, edge) for each open end whose node lies strictly inside another edge's lumen
    (so the cut there opens onto more lumen, not out of the vessel). Allowed — a deep tree's
    branches may cross — but worth a warning where a tool shows the ends."""
    pts, edges, radii = arrays.nodes[:, :3], arrays.edges, arrays.radii
    opens = arrays.open_nodes
    if opens.size == 0:
        return []
    found = []
    q = pts[opens]
    for e in range(len(edges)):
        i, j = edges[e]
        depth = round_cone_depth(q, pts[i], pts[j], float(radii[e, 0]), float(radii[e, 1]))
        for n in np.flatnonzero(depth > 1e-9 * max(1.0, float(radii[e].max()))):
            node = int(opens[n])
            if node not in (i, j):
                found.append((node, e))
    found.sort()
    return found
