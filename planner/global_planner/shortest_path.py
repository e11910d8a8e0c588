"""Dijkstra on the lattice: one-source distance fields and path extraction.

Three backends run on exactly the same edges:

* ``grid`` (default): the compiled search of :mod:`planner.global_planner.grid_dijkstra`,
  neighbours found on the fly in the block-sparse grid, no graph stored. It repeats scipy's
  Fibonacci-heap search step for step, so it returns scipy's distances and predecessors bit
  for bit; it also stops early at a target and takes per-node guide penalties.
* ``scipy``: ``scipy.sparse.csgraph.dijkstra`` on the lattice's CSR matrix (built on first
  use: the upper triangle with ``directed=False``, or both directions with ``directed=True``).
* ``networkx``: the reference. ``networkx.Graph`` holds about 372 bytes per edge (docs/method.md §10), so
  its graph is only built after a memory check; it is 30–100× slower.

A :class:`DistanceField` is the result of one Dijkstra from one source node to every node, with
the predecessor tree: distance to and path from any node cost nothing more, which is what the
hierarchical loop (a re-plan from the robot's position at any control step) and the survey
(thousands of queries) need. Distances are in a for the pure lattice, in a-weighted cost units
for a clearance-weighted graph.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from numba import njit

from planner.errors import PlanningError
from planner.global_planner.grid_dijkstra import NO_PREDECESSOR, grid_dijkstra
from planner.global_planner.lattice import Lattice, check_memory
from planner.geometry.neighbours import neighbour_offsets, offset_lengths

BACKENDS = ("grid", "scipy", "networkx")
#: The backend used when none is named.
DEFAULT_BACKEND = "grid"

#: networkx memory per undirected edge (docs/method.md §10) and per node (adjacency dicts), bytes.
NETWORKX_BYTES_PER_EDGE = 372
NETWORKX_BYTES_PER_NODE = 400


def scan_offsets(directed: bool) -> np.ndarray:
    """Neighbour offsets (26, 3) in the order scipy relaxes them: ascending node ids for a
    directed search of both stored directions; for an undirected search of the upper
    triangle, the larger ids ascending (the stored row), then the smaller (the transpose)."""
    offsets = neighbour_offsets()
    if directed:
        return offsets
    return np.ascontiguousarray(np.concatenate([offsets[13:], offsets[:13]]))


@njit(cache=True)
def walk_predecessors(predecessors, node):
    """Nodes from ``node`` back to the source along the predecessor tree (loop over path only)."""
    count = 1
    n = node
    while predecessors[n] >= 0:
        n = predecessors[n]
        count += 1
    out = np.empty(count, dtype=np.int64)
    n = node
    for i in range(count):
        out[i] = n
        n = predecessors[n]
    return out


@dataclass(eq=False)
class DistanceField:
    """Shortest distances from one source node to every node, with the predecessor tree.

    Attributes
    ----------
    source : int
        Source node.
    distances : ndarray, shape (N,)
        Distance from the source, a (or cost units on a weighted graph); inf when unreachable.
    predecessors : ndarray of int32, shape (N,)
        Predecessor on a shortest path toward the source; negative at the source and at
        unreachable nodes.
    backend : str
    seconds : float
        Wall time of the Dijkstra, s.
    limit : float or None
        The search stopped at this distance (nodes beyond read as unreachable); None: none.
    target : int or None
        The search stopped once this node was settled: only nodes nearer than it (and it)
        are reachable; None: a full search.
    """

    source: int
    distances: np.ndarray = field(repr=False)
    predecessors: np.ndarray = field(repr=False)
    backend: str = DEFAULT_BACKEND
    seconds: float = 0.0
    limit: Optional[float] = None
    target: Optional[int] = None

    def reachable(self, node: int) -> bool:
        """Whether ``node`` is connected to the source."""
        return bool(np.isfinite(self.distances[node]))

    def distance(self, node: int) -> float:
        """Shortest distance from the source to ``node`` (inf when unreachable)."""
        return float(self.distances[node])

    def path_to_source(self, node: int) -> np.ndarray:
        """Node ids from ``node`` to the source, shape (K,), int64.

        Raises
        ------
        PlanningError
            When ``node`` is not connected to the source.
        """
        node = int(node)
        if not self.reachable(node):
            raise PlanningError(f"lattice node {node} is not connected to node {self.source}")
        return walk_predecessors(self.predecessors, node)

    def path_from_source(self, node: int) -> np.ndarray:
        """Node ids from the source to ``node``, shape (K,), int64."""
        return self.path_to_source(node)[::-1].copy()


def distance_field(lattice: Lattice, source: int, backend: str = DEFAULT_BACKEND,
                   weights=None, nx_graph=None, limit: Optional[float] = None,
                   penalty: Optional[np.ndarray] = None,
                   target: Optional[int] = None) -> DistanceField:
    """One Dijkstra from ``source`` over the lattice.

    Parameters
    ----------
    lattice : Lattice
    source : int
        Source node id.
    backend : {'grid', 'scipy', 'networkx'}
    weights : scipy.sparse.csr_matrix, optional
        Same sparsity as ``lattice.graph`` with other (positive) weights; scipy only.
    nx_graph : networkx.Graph, optional
        A graph from :func:`networkx_graph` to reuse (networkx only).
    limit : float, optional
        Stop the search at this distance (grid and scipy): distances and paths within it are
        exact, nodes beyond are unreachable. A short leg then costs a fraction of a full
        Dijkstra (the survey flies dozens of them).
    penalty : ndarray, shape (N,), optional
        Grid only: edge (u, v) of length l costs ``l (1 + (penalty[u] + penalty[v]) / 2)``,
        the same costs as a ``weights`` matrix made that way (the planner's guide).
    target : int, optional
        Grid only: stop once this node is settled (its distance and path are exact; nodes
        farther than it read as unreachable). The other backends ignore it.
    """
    import time

    if backend not in BACKENDS:
        raise PlanningError(f"backend: expected one of {', '.join(BACKENDS)} (got {backend!r})")
    source = int(source)
    for name, node in (("source", source), ("target", target)):
        if node is not None and not 0 <= int(node) < lattice.nodes:
            raise PlanningError(f"{name}: node {int(node)} is not one of the lattice's "
                                f"{lattice.nodes:,} nodes")
    t0 = time.perf_counter()
    stop = None
    if backend == "grid":
        if weights is not None:
            raise PlanningError("the grid backend takes node penalties, not an edge-weight "
                                "matrix")
        if penalty is None:
            pen = np.zeros(0)
        else:
            pen = np.ascontiguousarray(penalty, dtype=np.float64)
            if pen.shape != (lattice.nodes,):
                raise PlanningError(f"penalty: expected shape ({lattice.nodes},) "
                                    f"(got {pen.shape})")
            if pen.size and not (np.all(np.isfinite(pen)) and pen.min() >= 0):
                raise PlanningError("penalty: must be finite and >= 0 (Dijkstra needs "
                                    "positive edge costs)")
        stop = None if target is None else int(target)
        b = lattice.blocks
        offsets = scan_offsets(lattice.directed)
        dist, pred = grid_dijkstra(b.cells, b.ids.reshape(-1), b.jumps(offsets),
                                   offset_lengths(offsets, lattice.spacing), source,
                                   np.inf if limit is None else float(limit),
                                   -1 if stop is None else stop, pen)
    elif penalty is not None:
        raise PlanningError(f"penalty: the {backend} backend takes an edge-weight matrix")
    elif backend == "scipy":
        from scipy.sparse.csgraph import dijkstra

        graph = lattice.graph if weights is None else weights
        dist, pred = dijkstra(graph, directed=lattice.directed, indices=source,
                              return_predecessors=True,
                              limit=np.inf if limit is None else float(limit))
        pred = pred.astype(np.int32, copy=False)
    else:
        if weights is not None or limit is not None:
            raise PlanningError("the networkx backend runs full searches on the pure lattice "
                                "lengths only")
        graph = nx_graph if nx_graph is not None else networkx_graph(lattice)
        dist, pred = _networkx_field(graph, lattice.nodes, source)
    return DistanceField(source, dist, pred, backend, time.perf_counter() - t0,
                         None if limit is None else float(limit), stop)


def networkx_graph(lattice: Lattice, memory_budget: Optional[int] = None):
    """The lattice as a ``networkx.Graph`` (nodes 0..N-1, edge attribute ``weight`` in a).

    Raises
    ------
    PlanningError
        Before allocating, when the graph would not fit in memory.
    """
    import networkx as nx

    need = (NETWORKX_BYTES_PER_EDGE * lattice.edges + NETWORKX_BYTES_PER_NODE * lattice.nodes)
    check_memory("networkx graph", lattice.nodes, lattice.edges, need, memory_budget,
                 "use the grid backend or a coarser --spacing")
    u, v, w = lattice.edge_list()
    graph = nx.Graph()
    graph.add_nodes_from(range(lattice.nodes))
    graph.add_weighted_edges_from(zip(u.tolist(), v.tolist(), w.tolist()))
    return graph


def _networkx_field(graph, nodes: int, source: int) -> tuple[np.ndarray, np.ndarray]:
    import networkx as nx

    pred_lists, dist_map = nx.dijkstra_predecessor_and_distance(graph, source)
    dist = np.full(nodes, np.inf)
    pred = np.full(nodes, NO_PREDECESSOR, dtype=np.int32)
    keys = np.fromiter(dist_map.keys(), dtype=np.int64, count=len(dist_map))
    dist[keys] = np.fromiter(dist_map.values(), dtype=np.float64, count=len(dist_map))
    firsts = [(n, p[0]) for n, p in pred_lists.items() if p]
    if firsts:
        arr = np.asarray(firsts, dtype=np.int64)
        pred[arr[:, 0]] = arr[:, 1]
    return dist, pred


def lattice_shortest_path(lattice: Lattice, source: int, target: int,
                          backend: str = DEFAULT_BACKEND
                          ) -> tuple[float, np.ndarray, DistanceField]:
    """Lattice length and node path between two nodes.

    Returns
    -------
    length : float
        Shortest lattice distance, a.
    nodes : ndarray of int64, shape (K,)
        Node ids from ``source`` to ``target``.
    field : DistanceField
        The one-source field, for reuse.

    Raises
    ------
    PlanningError
        When the target node is not connected to the source node.
    """
    f = distance_field(lattice, source, backend)
    if not f.reachable(target):
        raise PlanningError(f"lattice node {target} cannot be reached from node {source}")
    return f.distance(target), f.path_from_source(target), f
