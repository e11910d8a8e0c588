"""The 26-neighbour lattice of docs/method.md §6: the feasible robot centres on a grid.

Grid node ``(i, j, k)`` sits at ``lo + h (i, j, k)`` (h the spacing, default 1 a). Over a
vessel the grid covers the vessel's bounding box; in free space it covers the box around the
start and the target plus a margin (default 10 a). The nodes are the grid points that are
feasible robot centres (``planner.geometry.kernels.feasible``), numbered in C order of their
grid index; edges join each node to its 26 neighbours with the Euclidean length (h, h√2, h√3)
as weight.

Storage is implicit: a block-sparse occupancy grid (:mod:`planner.global_planner.sparse_grid`)
over the blocks that meet the vessel's part boxes, so a branching tree whose bounding box is
mostly empty never costs a dense per-grid-point array, and the edges are never stored for the
default ``grid`` Dijkstra, which finds the neighbours on the fly. Callers that need an explicit
graph get it lazily, built once on first use:

* :attr:`Lattice.graph`: a ``scipy.sparse.csr_matrix`` with int32 indices and float64 weights
  (csgraph works in float64 and would copy anything else on every call). By default only the
  upper triangle (column > row) is kept, searched with ``directed=False``; ``upper=False``
  stores both directions for ``directed=True`` searches. Measured on the Fig. 4I vessel (727 k
  nodes, 8.5 M edges; benchmarks/README.md): the upper triangle builds faster and peaks lower,
  but csgraph transposes it on every undirected call; thousands of queries (the survey) may
  pass ``upper=False``. Nodes are numbered in grid order and the neighbour offsets are sorted,
  so each row's columns come out sorted without any sort.
* :attr:`Lattice.index`: the dense node-id grid, only for grids of at most
  :data:`DENSE_INDEX_MAX_POINTS` points (:meth:`Lattice.lookup` works at any size).

Before allocating, the build estimates its memory and raises :class:`PlanningError` when it
would not fit in the memory available (``MemAvailable`` of ``/proc/meminfo``) or in an explicit
``memory_budget``; so does the lazy graph. Lengths are in a.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from planner.errors import PlanningError
from planner.geometry.kernels import threads_for
from planner.geometry.neighbours import neighbour_offsets, offset_lengths
from planner.global_planner import sparse_grid
from planner.global_planner.grid_dijkstra import SEARCH_BYTES_PER_NODE
from planner.global_planner.sparse_grid import BLOCK_POINTS, BlockGrid

__all__ = ["Lattice", "build_lattice", "assemble_lattice", "lattice_box", "neighbour_offsets",
           "estimate_memory", "check_memory", "available_memory"]

#: Bytes per candidate grid point (the points of the blocks that meet a part box) while
#: building: feasibility mask (1), its compacted copy (1), padded node ids (4 × 10³ / 8³).
BYTES_PER_GRID_POINT = 10
#: Bytes per node: C-order grid index and cell (8 + 8), the searches of one query and of the
#: guide (2 × :data:`~planner.global_planner.grid_dijkstra.SEARCH_BYTES_PER_NODE`, of which
#: the distances and predecessors stay), bookkeeping.
BYTES_PER_NODE = 16 + 2 * SEARCH_BYTES_PER_NODE + 8
#: Bytes per undirected edge of an explicit CSR graph (:attr:`Lattice.graph`): index + weight
#: (12) and either the transpose csgraph makes for an undirected query or the stored second
#: direction (12), the clearance-weighted guide costs (8 or 16).
BYTES_PER_EDGE = 40
#: Bytes per node of the CSR graph beyond its edges: row pointer (4), the build's per-row
#: neighbour counts (8).
CSR_BYTES_PER_NODE = 12
#: Fraction of MemAvailable the lattice may take: the rest is the robot's, the OS's, ...
MEMORY_HEADROOM = 0.8
#: Largest grid whose dense node-id array (4 bytes per point) :attr:`Lattice.index` makes.
DENSE_INDEX_MAX_POINTS = 2**27

#: Largest node index a CSR with int32 indices can hold.
_INT32_MAX = 2**31 - 1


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
    """Bytes a lattice build plus one query needs (see the ``BYTES_PER_*`` constants):
    ``grid_points`` candidate points, ``nodes`` nodes and ``edges`` explicitly stored edges."""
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
    blocks : BlockGrid
        The node ids, block by block.
    directed : bool
        Whether :attr:`graph` holds both directions (search with csgraph's ``directed=True``);
        also the order in which the ``grid`` search relaxes neighbours (scipy's, see
        :mod:`planner.global_planner.grid_dijkstra`).
    memory_budget : int or None
        Bytes the lazy :attr:`graph` may take (default 80 % of MemAvailable).
    """

    lo: np.ndarray
    spacing: float
    shape: tuple
    flat: np.ndarray = field(repr=False)
    blocks: BlockGrid = field(repr=False)
    directed: bool = True
    memory_budget: Optional[int] = None

    @property
    def nodes(self) -> int:
        """Number of nodes N."""
        return int(self.flat.shape[0])

    @property
    def grid_points(self) -> int:
        """Points of the whole grid (most of them never stored)."""
        return int(math.prod(self.shape))

    @functools.cached_property
    def edges(self) -> int:
        """Number of undirected edges (counted on the grid; no graph is built)."""
        if "graph" in self.__dict__:
            g = self.graph
            return int(g.nnz // 2 if self.directed else g.nnz)
        counts = np.empty(self.nodes, dtype=np.int64)
        self._neighbour_counts(sparse_grid.upper_offsets(), counts)
        return int(counts.sum())

    @property
    def nbytes(self) -> int:
        """Bytes held by the lattice arrays (the lazy graph and index once built)."""
        total = self.flat.nbytes + self.blocks.nbytes
        if "graph" in self.__dict__:
            g = self.graph
            total += g.data.nbytes + g.indices.nbytes + g.indptr.nbytes
        if "index" in self.__dict__:
            total += self.index.nbytes
        return int(total)

    def _neighbour_counts(self, offsets: np.ndarray, out: np.ndarray) -> None:
        b = self.blocks
        with threads_for(self.nodes):
            sparse_grid.neighbour_counts(b.cells, b.ids.reshape(-1), b.jumps(offsets), out)

    @functools.cached_property
    def graph(self):
        """Adjacency as ``scipy.sparse.csr_matrix`` (N, N), weights = edge lengths in a
        (float64, int32 indices): symmetric, or its upper triangle when ``directed`` is False.
        Built on first use, after a memory check.

        Raises
        ------
        PlanningError
            When it would not fit in memory or in int32 indices.
        """
        import scipy.sparse as sp

        n = self.nodes
        hint = f"use a coarser --spacing (now {self.spacing:g} a)"
        if 26 * n > _INT32_MAX:
            raise PlanningError(f"lattice of ~{n:,} nodes is too large for int32 indices; "
                                f"{hint}")
        guess = 13 * n
        check_memory("lattice graph", n, guess, BYTES_PER_EDGE * guess + CSR_BYTES_PER_NODE * n,
                     self.memory_budget, hint)
        offsets = neighbour_offsets() if self.directed else sparse_grid.upper_offsets()
        counts = np.empty(n, dtype=np.int64)
        self._neighbour_counts(offsets, counts)
        indptr = np.zeros(n + 1, dtype=np.int32)
        np.cumsum(counts, out=indptr[1:])
        del counts
        nnz = int(indptr[-1])
        indices = np.empty(nnz, dtype=np.int32)
        data = np.empty(nnz, dtype=np.float64)
        b = self.blocks
        with threads_for(n):
            sparse_grid.fill_csr(b.cells, b.ids.reshape(-1), b.jumps(offsets),
                                 offset_lengths(offsets, self.spacing), indptr,
                                 indices, data)
        graph = sp.csr_matrix((data, indices, indptr), shape=(n, n))
        graph.has_sorted_indices = True
        return graph

    @functools.cached_property
    def index(self) -> np.ndarray:
        """Node id of each grid point, int32 of ``shape``, -1 where not feasible (built on
        first use; only for grids of at most :data:`DENSE_INDEX_MAX_POINTS` points).

        Raises
        ------
        PlanningError
            For a larger grid: use :meth:`lookup`.
        """
        if self.grid_points > DENSE_INDEX_MAX_POINTS:
            raise PlanningError(
                f"a dense index of the {self.shape[0]}×{self.shape[1]}×{self.shape[2]} "
                f"lattice grid would take {4 * self.grid_points / 1e9:.2f} GB; "
                "use Lattice.lookup")
        return self.blocks.dense()

    def lookup(self, ijk) -> np.ndarray:
        """Node ids of grid indices ``ijk`` (..., 3), -1 outside the grid or where no node;
        shape ``ijk.shape[:-1]``, int64."""
        return self.blocks.lookup(ijk)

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
        ids = self.lookup(ijk)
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


def part_boxes(world, lo: np.ndarray, spacing: float, shape, whole: bool) -> np.ndarray:
    """Boxes (K, 2, 3), a, that hold every feasible point: the vessel's part boxes
    (``Vessel.part_boxes()``, or its bounding box), or the whole grid when ``whole``."""
    if whole or world.vessel.is_free:
        hi = lo + spacing * (np.asarray(shape) - 1)
        return np.stack([lo, hi])[None]
    parts = getattr(world.vessel, "part_boxes", None)
    if parts is None:
        return np.stack(world.vessel.bounds())[None]
    return np.asarray(parts(), dtype=float).reshape(-1, 2, 3)


def _box_points(boxes: np.ndarray, spacing: float, shape) -> int:
    """Upper bound on the grid points of the blocks meeting ``boxes`` (no allocation)."""
    total = 0
    for box in boxes:
        n = np.ceil((box[1] - box[0]) / spacing) + 3 + 2 * sparse_grid.BLOCK
        total += int(np.prod(np.minimum(n, np.asarray(shape) + sparse_grid.BLOCK)))
    return min(total, int(math.prod(sparse_grid.block_shape_of(shape))) * BLOCK_POINTS)


def build_lattice(world, spacing: float = 1.0, endpoints=None, margin: float = 10.0,
                  memory_budget: Optional[int] = None, box=None, upper: bool = True,
                  parts: Optional[np.ndarray] = None,
                  lumen_volume: Optional[float] = None) -> Lattice:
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
        Bytes the build (and later the lazy graph) may use; default 80 % of MemAvailable.
    box : tuple (lo, shape), optional
        An explicit grid (origin (3,) in a, shape of 3 ints), overriding the automatic box.
    upper : bool
        A lazy graph stores only the upper triangle (default; see the module docstring).
    parts : ndarray, shape (K, 2, 3), optional
        Only the blocks meeting these boxes (a) hold nodes (a corridor,
        :mod:`planner.global_planner.corridor`); default the vessel's part boxes, or the
        whole explicit ``box``.
    lumen_volume : float, optional
        Bound on the lumen volume the ``parts`` hold, a³, for the first memory check
        (default the vessel's).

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
    spacing = float(spacing)
    hint = f"use a coarser --spacing (now {spacing:g} a)"
    if parts is not None:
        boxes = np.asarray(parts, dtype=float).reshape(-1, 2, 3)
    else:
        boxes = part_boxes(world, lo, spacing, shape, whole=box is not None)
    table = sparse_grid.block_table_bytes(shape)

    def check(points: int, nodes: int) -> None:
        check_memory("lattice", nodes, 13 * nodes,
                     estimate_memory(points, nodes, 0) + table, memory_budget, hint)

    # First check, before anything is allocated: the part boxes bound the candidate points,
    # the vessel volume the node count.
    points = _box_points(boxes, spacing, shape)
    volume = math.inf if world.vessel.is_free else world.vessel.volume
    if lumen_volume is not None:
        volume = min(volume, float(lumen_volume))
    check(points, int(min(points, volume / spacing**3)))
    coords = sparse_grid.candidate_blocks(lo, spacing, shape, boxes)
    points = coords.shape[0] * BLOCK_POINTS
    check(points, int(min(points, volume / spacing**3)))
    with threads_for(points):
        mask = sparse_grid.feasible_blocks(world.kernel_args(), lo, spacing,
                                           np.asarray(shape, dtype=np.int64), coords)
    nodes = int(np.count_nonzero(mask))
    if nodes == 0:
        raise PlanningError(f"the lattice at spacing {spacing:g} a has no feasible node; "
                            "use a finer --spacing")
    check(points, nodes)
    blocks, flat = sparse_grid.from_mask_blocks(shape, coords, mask)
    return Lattice(lo, spacing, tuple(shape), flat, blocks, directed=not upper,
                   memory_budget=memory_budget)


def assemble_lattice(mask: np.ndarray, lo: np.ndarray, spacing: float,
                     upper: bool = True) -> Lattice:
    """The lattice of a dense feasibility mask (bool, shape (nx, ny, nz)) at origin ``lo``."""
    blocks, flat = sparse_grid.from_dense_mask(np.asarray(mask, dtype=np.bool_))
    return Lattice(np.asarray(lo, dtype=float), float(spacing), tuple(mask.shape), flat,
                   blocks, directed=not upper)


def lattice_from_blocks(shape, lo, spacing: float, coords: np.ndarray, mask: np.ndarray,
                        upper: bool = True) -> Lattice:
    """The lattice of per-block feasibility ``mask`` (S, B, B, B) over block coordinates
    ``coords`` (S, 3) in C order (what :func:`build_lattice` evaluates)."""
    blocks, flat = sparse_grid.from_mask_blocks(shape, coords, mask)
    return Lattice(np.asarray(lo, dtype=float), float(spacing), tuple(int(n) for n in shape),
                   flat, blocks, directed=not upper)
