"""The 26-neighbour lattice of docs/method.md §6: the feasible robot centres as a CSR graph.

Grid node ``(i, j, k)`` sits at ``lo + h (i, j, k)`` (h the spacing, default 1 a). Over a
vessel the grid covers the vessel's bounding box; in free space it covers the box around the
start and the target plus a margin (default 10 a). The nodes are the grid points that are
feasible robot centres (``World.feasible_grid``), numbered in C order of their grid index;
edges join each node to its 26 neighbours with the Euclidean length (h, h√2, h√3) as weight.

Storage: a ``scipy.sparse.csr_matrix`` with int32 indices and float64 weights (csgraph works
in float64 and would copy anything else on every call). By default only the upper triangle
(column > row) of the symmetric adjacency is kept and searched with ``directed=False``;
``upper=False`` stores both directions for ``directed=True`` searches. Measured on the
Fig. 4I vessel (727 k nodes, 8.5 M edges; benchmarks/README.md): the upper triangle builds in
0.17 s against 0.96 s and peaks at 225 against 321 MiB (build + one query), but csgraph
transposes it on every undirected call, so each query takes ~0.29 s against ~0.23 s. One or
two queries per lattice (the CLI, the hierarchical loop) favour the upper triangle; thousands
(the survey) may pass ``upper=False``. Because the nodes are numbered in grid order and the
neighbour offsets are sorted, each row's columns come out sorted without any sort: the build
is pure index arithmetic.

Before allocating, the build estimates its memory and raises :class:`PlanningError` when it
would not fit in the memory available (``MemAvailable`` of ``/proc/meminfo``) or in an explicit
``memory_budget``. Lengths are in a.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import scipy.sparse as sp

from planner.errors import PlanningError

#: Bytes per grid point while building (feasibility mask, node-index grid, padded copy).
BYTES_PER_GRID_POINT = 7
#: Bytes per node: grid index (8), neighbour table + validity while building (13 × 5, or
#: 26 × 5 with ``upper=False``), row pointer (4), distance/predecessor arrays of a query and of
#: the guide's (24), bookkeeping.
BYTES_PER_NODE = 180
#: Bytes per undirected edge: CSR index + weight (12) and either the transpose csgraph makes
#: for an undirected query or the stored second direction (12), the clearance-weighted guide
#: costs (8 or 16).
BYTES_PER_EDGE = 40
#: Fraction of MemAvailable the lattice may take: the rest is the robot's, the OS's, ...
MEMORY_HEADROOM = 0.8

#: Largest node index a CSR with int32 indices can hold.
_INT32_MAX = 2**31 - 1


def neighbour_offsets() -> np.ndarray:
    """The 26 neighbour offsets (di, dj, dk), shape (26, 3), int, in C order."""
    return np.array([o for o in itertools.product((-1, 0, 1), repeat=3) if o != (0, 0, 0)])


def available_memory() -> int:
    """Bytes the kernel reports as available (``MemAvailable``), or 4 GiB if unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 4 * 1024**3


def estimate_memory(grid_points: int, nodes: int, edges: int) -> int:
    """Bytes a lattice build plus one query needs (see the ``BYTES_PER_*`` constants)."""
    return (BYTES_PER_GRID_POINT * int(grid_points) + BYTES_PER_NODE * int(nodes)
            + BYTES_PER_EDGE * int(edges))


def check_memory(what: str, nodes: int, edges: int, need: int,
                 memory_budget: Optional[int], hint: str) -> None:
    """Raise PlanningError when ``need`` bytes exceed the budget (default: 80 % MemAvailable)."""
    if memory_budget is None:
        available = available_memory()
        budget = int(MEMORY_HEADROOM * available)
        where = f"{available / 1e9:.1f} GB available"
    else:
        budget = int(memory_budget)
        where = f"budget {budget / 1e9:.3g} GB"
    if need > budget:
        raise PlanningError(
            f"{what} of ~{nodes:,} nodes / {edges:,} edges would need {need / 1e9:.2f} GB; "
            f"{where}; {hint}"
        )


@dataclass(frozen=True, eq=False)
class Lattice:
    """A 26-neighbour lattice over the feasible robot centres.

    Attributes
    ----------
    lo : ndarray, shape (3,)
        Position of grid point (0, 0, 0), a.
    spacing : float
        Grid spacing h, a.
    shape : tuple of int
        Grid points along x, y, z.
    flat : ndarray of int64, shape (N,)
        C-order grid index of each node (ascending).
    index : ndarray of int32, shape ``shape``
        Node id of each grid point, -1 where the point is not feasible.
    graph : scipy.sparse.csr_matrix, shape (N, N)
        Adjacency, weights = edge lengths in a (float64, int32 indices): symmetric, or only its
        upper triangle when ``directed`` is False.
    directed : bool
        Whether ``graph`` holds both directions (search with csgraph's ``directed=True``).
    """

    lo: np.ndarray
    spacing: float
    shape: tuple
    flat: np.ndarray = field(repr=False)
    index: np.ndarray = field(repr=False)
    graph: sp.csr_matrix = field(repr=False)
    directed: bool = True

    @property
    def nodes(self) -> int:
        """Number of nodes N."""
        return int(self.flat.shape[0])

    @property
    def edges(self) -> int:
        """Number of undirected edges."""
        return int(self.graph.nnz // 2 if self.directed else self.graph.nnz)

    @property
    def nbytes(self) -> int:
        """Bytes held by the lattice arrays."""
        g = self.graph
        return int(self.flat.nbytes + self.index.nbytes + g.data.nbytes + g.indices.nbytes
                   + g.indptr.nbytes)

    def grid_indices(self, nodes) -> np.ndarray:
        """Grid indices (i, j, k) of nodes, shape (..., 3), int64."""
        return np.stack(np.unravel_index(self.flat[np.asarray(nodes)], self.shape), axis=-1)

    def positions(self, nodes) -> np.ndarray:
        """Positions of nodes, shape (..., 3), a."""
        return self.lo + self.spacing * self.grid_indices(nodes)

    def edge_list(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The undirected edges as (u, v, length) arrays with u < v, shape (E,) each."""
        g = self.graph
        rows = np.repeat(np.arange(self.nodes, dtype=np.int32), np.diff(g.indptr))
        if not self.directed:
            return rows, g.indices, g.data
        upper = g.indices > rows
        return rows[upper], g.indices[upper], g.data[upper]

    def candidates(self, point, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Nodes within ``radius`` (a) of ``point``, nearest first.

        Returns
        -------
        nodes : ndarray of int64, shape (K,)
        distances : ndarray, shape (K,), a
        """
        p = np.asarray(point, dtype=float).reshape(3)
        reach = int(math.ceil(radius / self.spacing))
        centre = np.rint((p - self.lo) / self.spacing).astype(np.int64)
        span = np.arange(-reach, reach + 1)
        cube = np.stack(np.meshgrid(span, span, span, indexing="ij"), axis=-1).reshape(-1, 3)
        ijk = centre + cube
        inside = np.all((ijk >= 0) & (ijk < np.asarray(self.shape)), axis=1)
        ijk = ijk[inside]
        ids = self.index[ijk[:, 0], ijk[:, 1], ijk[:, 2]].astype(np.int64)
        keep = ids >= 0
        ids, ijk = ids[keep], ijk[keep]
        dist = np.linalg.norm(self.lo + self.spacing * ijk - p, axis=1)
        near = dist <= radius
        order = np.argsort(dist[near], kind="stable")
        return ids[near][order], dist[near][order]

    def summary(self) -> dict:
        """JSON-ready description."""
        return {"nodes": self.nodes, "edges": self.edges, "spacing": self.spacing,
                "shape": list(self.shape), "lo": self.lo.tolist(),
                "memory_mb": self.nbytes / 2**20}


def lattice_box(world, spacing: float, endpoints=None, margin: float = 10.0):
    """Grid origin and shape covering the vessel, or the endpoints ± ``margin`` in free space.

    Returns
    -------
    lo : ndarray, shape (3,), a
    shape : tuple of int
    """
    if spacing <= 0 or not math.isfinite(spacing):
        raise PlanningError(f"spacing: must be a finite number > 0 a (got {spacing:g})")
    if world.vessel.is_free:
        if endpoints is None:
            raise PlanningError("free space is unbounded: a lattice there needs the start and "
                                "target to size its box")
        pts = np.asarray(endpoints, dtype=float).reshape(-1, 3)
        lo = pts.min(axis=0) - margin
        hi = pts.max(axis=0) + margin
        # Keep the first endpoint on a node: a free-space lattice query then starts exactly.
        lo = pts[0] - spacing * np.ceil((pts[0] - lo) / spacing - 1e-9)
    else:
        lo, hi = world.vessel.bounds()
    extent = np.maximum(hi - lo, 0.0)
    shape = tuple(int(n) for n in np.floor(extent / spacing + 1e-9).astype(np.int64) + 1)
    return np.asarray(lo, dtype=float), shape


def build_lattice(world, spacing: float = 1.0, endpoints=None, margin: float = 10.0,
                  memory_budget: Optional[int] = None, box=None, upper: bool = True) -> Lattice:
    """Build the lattice of a world.

    Parameters
    ----------
    world : World
    spacing : float
        Grid spacing h, a (> 0).
    endpoints : array_like, shape (K, 3), optional
        Points the free-space box must hold (the start and the target), a.
    margin : float
        Free space: room around the endpoints, a.
    memory_budget : int, optional
        Bytes the build may use; default 80 % of MemAvailable.
    box : tuple (lo, shape), optional
        An explicit grid (origin (3,) in a, shape of 3 ints), overriding the automatic box.
    upper : bool
        Store only the upper triangle (default; see the module docstring).

    Raises
    ------
    PlanningError
        Bad spacing, no feasible node, or a lattice that would not fit in memory.
    """
    if box is None:
        lo, shape = lattice_box(world, spacing, endpoints, margin)
    else:
        if spacing <= 0 or not math.isfinite(spacing):
            raise PlanningError(f"spacing: must be a finite number > 0 a (got {spacing:g})")
        lo, shape = np.asarray(box[0], dtype=float), tuple(int(n) for n in box[1])
    grid_points = int(np.prod(shape, dtype=np.int64))
    hint = f"use a coarser --spacing (now {spacing:g} a)"
    # First check, before the mask exists: the vessel volume bounds the node count.
    if world.vessel.is_free:
        nodes_guess = grid_points
    else:
        nodes_guess = min(grid_points, int(world.vessel.volume / spacing**3))
    check_memory("lattice", nodes_guess, 13 * nodes_guess,
                 estimate_memory(grid_points, nodes_guess, 13 * nodes_guess), memory_budget, hint)

    mask = world.feasible_grid(lo, spacing, shape)
    nodes = int(np.count_nonzero(mask))
    if nodes == 0:
        raise PlanningError(f"the lattice at spacing {spacing:g} a has no feasible node; "
                            "use a finer --spacing")
    check_memory("lattice", nodes, 13 * nodes, estimate_memory(grid_points, nodes, 13 * nodes),
                 memory_budget, hint)
    if 26 * nodes > _INT32_MAX:
        raise PlanningError(f"lattice of ~{nodes:,} nodes is too large for int32 indices; {hint}")
    return assemble_lattice(mask, lo, float(spacing), upper)


def assemble_lattice(mask: np.ndarray, lo: np.ndarray, spacing: float,
                     upper: bool = True) -> Lattice:
    """CSR adjacency from the feasibility mask, by index arithmetic on a padded grid."""
    shape = mask.shape
    padded = tuple(n + 2 for n in shape)
    # A one-point pad of non-nodes lets every node look up all 26 neighbours without a bounds
    # test: the pad reads as -1.
    node_grid = np.full(padded, -1, dtype=np.int32)
    inner = node_grid[1:-1, 1:-1, 1:-1]
    nodes = int(np.count_nonzero(mask))
    inner[mask] = np.arange(nodes, dtype=np.int32)
    flat = np.flatnonzero(mask.ravel()).astype(np.int64)
    index = np.ascontiguousarray(inner)
    padded_flat = np.flatnonzero(node_grid.ravel() >= 0)
    node_grid = node_grid.ravel()

    offsets = neighbour_offsets()
    stride = np.array([padded[1] * padded[2], padded[2], 1])
    jumps = offsets @ stride
    lengths = spacing * np.sqrt((offsets**2).sum(axis=1))
    # C-order jumps > 0 are exactly the neighbours with a larger node id.
    keep = jumps > 0 if upper else np.ones(len(jumps), dtype=bool)
    order = np.argsort(jumps[keep])
    jumps, lengths = jumps[keep][order], lengths[keep][order]

    neighbours = np.empty((nodes, jumps.size), dtype=np.int32)
    for col, jump in enumerate(jumps):  # 26 (13) vectorised gathers, not a loop over nodes
        np.take(node_grid, padded_flat + jump, out=neighbours[:, col])
    del padded_flat, node_grid
    valid = neighbours >= 0
    indptr = np.zeros(nodes + 1, dtype=np.int32)
    np.cumsum(np.count_nonzero(valid, axis=1), out=indptr[1:])
    indices = neighbours[valid]
    data = np.broadcast_to(lengths, neighbours.shape)[valid]
    del neighbours, valid
    graph = sp.csr_matrix((data, indices, indptr), shape=(nodes, nodes))
    graph.has_sorted_indices = True
    return Lattice(np.asarray(lo, dtype=float), spacing, tuple(shape), flat, index, graph,
                   directed=not upper)
