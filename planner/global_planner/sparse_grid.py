"""A block-sparse occupancy grid: the lattice's nodes without a dense index over its box.

The grid point ``(i, j, k)`` sits at ``lo + h (i, j, k)`` (h the spacing, a). The grid is cut
into blocks of ``BLOCK³`` points; only the blocks that meet one of the vessel's part boxes
(``Vessel.part_boxes()``, axis-aligned boxes that hold the lumen) are ever looked at, and of
those only the blocks holding at least one feasible point are kept. Each kept block (a *slot*)
stores the node ids of its points and of a one-point halo around it, ``(BLOCK + 2)³`` int32
(-1 where a point is not a node): every node then finds its 26 neighbours in its own slot at
fixed jumps from its *cell* (its position in the slots' flattened ids), one array read each,
with no bounds test — what makes the ``grid`` Dijkstra and the lazy CSR build fast. A dense
table over the (much smaller) block grid maps a block to its slot. A 10 M-node tree whose
bounding box holds 1.6 G grid points needs ~0.2 GB here instead of 6.4 GB for a dense int32
index.

Nodes are numbered in C order of their grid index ``(i ny + j) nz + k`` — the numbering of a
dense mask's ``flatnonzero`` — whatever the blocks, so a lattice over a straight or curved
vessel (one part box: the whole grid) numbers its nodes exactly as a dense build does.

Feasibility is :func:`planner.geometry.kernels.feasible` at each point of the candidate blocks
(inlined for plain and network worlds: :func:`feasible_blocks`), evaluated at
``lo[d] + h * index`` exactly as ``World.feasible_grid`` does, so the masks agree bit for bit.
Lengths in a.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from planner.geometry.kernels import feasible, feasible_inline
from planner.geometry.neighbours import neighbour_offsets

#: Points per block edge (a power of two: block and local index are a shift and a mask).
BLOCK = 8
BLOCK_SHIFT = 3
BLOCK_MASK = BLOCK - 1
#: Points per block.
BLOCK_POINTS = BLOCK**3
#: Stored points per block edge: the block and a one-point halo on each side.
PADDED = BLOCK + 2
#: Stored ids per slot.
PADDED_POINTS = PADDED**3


@dataclass(frozen=True, eq=False)
class BlockGrid:
    """Node ids of a grid, stored per occupied block with a halo.

    Attributes
    ----------
    shape : tuple of int
        Grid points along x, y, z.
    block_shape : tuple of int
        Blocks along x, y, z (``ceil(shape / BLOCK)``).
    slot_of : ndarray of int32, shape ``block_shape``
        Slot of each block, -1 for a block without nodes.
    coords : ndarray of int64, shape (S, 3)
        Block coordinates of each slot, in C order.
    ids : ndarray of int32, shape (S, PADDED, PADDED, PADDED)
        Node id at each point of each slot and its halo (point ``(a, b, c)`` of block
        ``(bx, by, bz)`` at ``[s, a + 1, b + 1, c + 1]``), -1 where the point is not a node.
    cells : ndarray of int64, shape (N,)
        Each node's index into ``ids.reshape(-1)``.
    """

    shape: tuple
    block_shape: tuple
    slot_of: np.ndarray
    coords: np.ndarray
    ids: np.ndarray
    cells: np.ndarray

    @property
    def nodes(self) -> int:
        return int(self.cells.shape[0])

    @property
    def nbytes(self) -> int:
        return int(self.slot_of.nbytes + self.coords.nbytes + self.ids.nbytes
                   + self.cells.nbytes)

    def lookup(self, ijk) -> np.ndarray:
        """Node ids of grid indices ``ijk`` (..., 3) (any ints, in or out of the grid), -1
        where there is no node; shape ``ijk.shape[:-1]``, int64."""
        ijk = np.asarray(ijk, dtype=np.int64)
        flat = np.ascontiguousarray(ijk.reshape(-1, 3))
        out = np.empty(flat.shape[0], dtype=np.int64)
        lookup_many(np.asarray(self.shape, dtype=np.int64), self.slot_of, self.ids, flat, out)
        return out.reshape(ijk.shape[:-1])

    def dense(self) -> np.ndarray:
        """The dense node-id grid, int32 of ``shape`` (-1 where no node)."""
        out = np.full(self.shape, -1, dtype=np.int32)
        scatter_dense(self.coords, self.ids, out)
        return out

    def jumps(self, offsets: np.ndarray) -> np.ndarray:
        """Cell jumps of neighbour ``offsets`` (M, 3): int64 (M,)."""
        return (offsets[:, 0] * PADDED * PADDED + offsets[:, 1] * PADDED
                + offsets[:, 2]).astype(np.int64)


def block_shape_of(shape) -> tuple:
    """Blocks along each axis for a grid of ``shape`` points."""
    return tuple(int(-(-int(n) // BLOCK)) for n in shape)


def block_table_bytes(shape) -> int:
    """Bytes of the block table of a grid of ``shape`` points (4 per block)."""
    return 4 * int(math.prod(block_shape_of(shape)))


def candidate_blocks(lo, spacing: float, shape, boxes) -> np.ndarray:
    """Blocks that meet any of ``boxes``, in C order: int64 (S, 3) block coordinates.

    Parameters
    ----------
    lo : array_like, shape (3,)
        Position of grid point (0, 0, 0), a.
    spacing : float
        h, a.
    shape : tuple of 3 ints
        Grid points per axis.
    boxes : array_like, shape (K, 2, 3)
        Axis-aligned boxes (lo, hi), a. A box's index range is widened by one point on each
        side, so rounding can never drop a grid point that lies in a box.
    """
    lo = np.asarray(lo, dtype=float)
    dims = np.asarray(shape, dtype=np.int64)
    mark = np.zeros(block_shape_of(shape), dtype=np.bool_)
    for box in np.asarray(boxes, dtype=float).reshape(-1, 2, 3):
        first = np.maximum(np.floor((box[0] - lo) / spacing).astype(np.int64) - 1, 0)
        last = np.minimum(np.ceil((box[1] - lo) / spacing).astype(np.int64) + 1, dims - 1)
        if np.any(last < first):
            continue
        b0 = first >> BLOCK_SHIFT
        b1 = (last >> BLOCK_SHIFT) + 1
        mark[b0[0]:b1[0], b0[1]:b1[1], b0[2]:b1[2]] = True
    return np.argwhere(mark).astype(np.int64)


def feasible_blocks(world, lo, spacing, shape, coords):
    """Feasibility of every point of the blocks ``coords`` (S, 3): bool (S, B, B, B).

    Points beyond the grid read as not feasible. The point coordinates are computed as
    ``lo[d] + spacing * index``, the expression of ``kernels.feasible_grid``, and the test is
    :func:`~planner.geometry.kernels.feasible`: inlined for plain and network worlds, called
    for meshes.

    A call passes every array of the world struct at every point; over the millions of points
    of a lattice that cost more than the test itself: data/curved.yaml (2.2 M candidate
    points) 0.30 CPU-s called, 0.08 inlined; data/tree.yaml (6.8 M, the network's larger
    struct) 8.8 against 0.11. Inlining types the test again inside the kernel, 2–6 s more on a
    first run (an empty kernel cache); a mesh's clearance-field lookup would add ~5 s there
    (issue 25's first-run goal is measured on a mesh) for a 2× faster test, so meshes call it.
    """
    kernel = _blocks_called if hasattr(world, "field_values") else _blocks_inlined
    return kernel(world, lo, spacing, shape, coords)


@njit(cache=True, parallel=True)
def _blocks_inlined(world, lo, spacing, shape, coords):
    """:func:`feasible_blocks` with :func:`~planner.geometry.kernels.feasible_inline`."""
    n = coords.shape[0]
    out = np.zeros((n, BLOCK, BLOCK, BLOCK), dtype=np.bool_)
    for s in prange(n):
        i0 = coords[s, 0] * BLOCK
        j0 = coords[s, 1] * BLOCK
        k0 = coords[s, 2] * BLOCK
        for a in range(min(BLOCK, shape[0] - i0)):
            i = i0 + a
            x = lo[0] + spacing * i
            for b in range(min(BLOCK, shape[1] - j0)):
                j = j0 + b
                y = lo[1] + spacing * j
                for c in range(min(BLOCK, shape[2] - k0)):
                    k = k0 + c
                    out[s, a, b, c] = feasible_inline(world, x, y, lo[2] + spacing * k)
    return out


@njit(cache=True, parallel=True)
def _blocks_called(world, lo, spacing, shape, coords):
    """:func:`feasible_blocks` calling :func:`~planner.geometry.kernels.feasible` (the same
    loop as :func:`_blocks_inlined`)."""
    n = coords.shape[0]
    out = np.zeros((n, BLOCK, BLOCK, BLOCK), dtype=np.bool_)
    for s in prange(n):
        i0 = coords[s, 0] * BLOCK
        j0 = coords[s, 1] * BLOCK
        k0 = coords[s, 2] * BLOCK
        for a in range(min(BLOCK, shape[0] - i0)):
            i = i0 + a
            x = lo[0] + spacing * i
            for b in range(min(BLOCK, shape[1] - j0)):
                j = j0 + b
                y = lo[1] + spacing * j
                for c in range(min(BLOCK, shape[2] - k0)):
                    k = k0 + c
                    out[s, a, b, c] = feasible(world, x, y, lo[2] + spacing * k)
    return out


@njit(cache=True)
def number_nodes(shape, block_shape, coords, mask, ids, flat, cells):
    """Node ids in C order of the grid index: fills the slots of ``ids`` (S, P, P, P), the
    grid index ``flat`` (N,) and the ``cells`` (N,) of the nodes.

    Slots are in C order of their block, so the slots of one block column (bx, by) are
    contiguous and sorted along z: walking x, y, then the column's slots, then the points
    of each slot along z visits the nodes in C order.
    """
    nby = block_shape[1]
    ncol = block_shape[0] * nby
    col_start = np.zeros(ncol + 1, dtype=np.int64)
    for s in range(coords.shape[0]):
        col_start[coords[s, 0] * nby + coords[s, 1] + 1] += 1
    for c in range(ncol):
        col_start[c + 1] += col_start[c]
    ny, nz = shape[1], shape[2]
    n = 0
    for i in range(shape[0]):
        bi = i >> BLOCK_SHIFT
        a = i & BLOCK_MASK
        for j in range(ny):
            col = bi * nby + (j >> BLOCK_SHIFT)
            b = j & BLOCK_MASK
            row = (i * ny + j) * nz
            for s in range(col_start[col], col_start[col + 1]):
                k0 = coords[s, 2] * BLOCK
                cell0 = ((s * PADDED + a + 1) * PADDED + b + 1) * PADDED + 1
                for c in range(BLOCK):
                    if mask[s, a, b, c]:
                        ids[s, a + 1, b + 1, c + 1] = n
                        flat[n] = row + k0 + c
                        cells[n] = cell0 + c
                        n += 1
    return n


@njit(cache=True)
def fill_halos(block_shape, coords, slot_of, ids):
    """Copy into each slot's halo the ids of the neighbouring blocks' bordering points."""
    for s in range(coords.shape[0]):
        for da in range(-1, 2):
            bx = coords[s, 0] + da
            if bx < 0 or bx >= block_shape[0]:
                continue
            for db in range(-1, 2):
                by = coords[s, 1] + db
                if by < 0 or by >= block_shape[1]:
                    continue
                for dc in range(-1, 2):
                    bz = coords[s, 2] + dc
                    if (da == 0 and db == 0 and dc == 0) or bz < 0 or bz >= block_shape[2]:
                        continue
                    t = slot_of[bx, by, bz]
                    if t < 0:
                        continue
                    # Along each axis: the whole block (d = 0), or the one bordering plane.
                    a0, a1, sa = _halo_range(da)
                    b0, b1, sb = _halo_range(db)
                    c0, c1, sc = _halo_range(dc)
                    for a in range(a0, a1):
                        for b in range(b0, b1):
                            for c in range(c0, c1):
                                ids[s, a, b, c] = ids[t, a + sa, b + sb, c + sc]


@njit(cache=True, inline="always")
def _halo_range(d):
    """Padded index range [lo, hi) that a neighbour at block offset d fills, and the shift to
    the same point in that neighbour's padded ids."""
    if d < 0:
        return 0, 1, BLOCK
    if d > 0:
        return PADDED - 1, PADDED, -BLOCK
    return 1, PADDED - 1, 0


@njit(cache=True, inline="always")
def node_at(shape, slot_of, ids, i, j, k):
    """Node id at grid index (i, j, k), -1 when outside the grid or not a node."""
    if i < 0 or j < 0 or k < 0 or i >= shape[0] or j >= shape[1] or k >= shape[2]:
        return -1
    s = slot_of[i >> BLOCK_SHIFT, j >> BLOCK_SHIFT, k >> BLOCK_SHIFT]
    if s < 0:
        return -1
    return ids[s, (i & BLOCK_MASK) + 1, (j & BLOCK_MASK) + 1, (k & BLOCK_MASK) + 1]


@njit(cache=True)
def lookup_many(shape, slot_of, ids, ijk, out):
    """``out[p]`` = node id at ``ijk[p]`` (P, 3), -1 where none."""
    for p in range(ijk.shape[0]):
        out[p] = node_at(shape, slot_of, ids, ijk[p, 0], ijk[p, 1], ijk[p, 2])


@njit(cache=True)
def scatter_dense(coords, ids, out):
    """Copy each slot's ids into the dense grid ``out`` (clipped at the grid's far faces)."""
    nx, ny, nz = out.shape
    for s in range(coords.shape[0]):
        i0 = coords[s, 0] * BLOCK
        j0 = coords[s, 1] * BLOCK
        k0 = coords[s, 2] * BLOCK
        for a in range(min(BLOCK, nx - i0)):
            for b in range(min(BLOCK, ny - j0)):
                for c in range(min(BLOCK, nz - k0)):
                    out[i0 + a, j0 + b, k0 + c] = ids[s, a + 1, b + 1, c + 1]


def from_mask_blocks(shape, coords: np.ndarray,
                     mask: np.ndarray) -> tuple[BlockGrid, np.ndarray]:
    """The :class:`BlockGrid` of per-block feasibility ``mask`` (S, B, B, B) over blocks
    ``coords`` (S, 3) in C order (blocks without a feasible point are dropped), and the C-order
    grid index of each node, int64 (N,) ascending."""
    shape = tuple(int(n) for n in shape)
    bshape = block_shape_of(shape)
    keep = mask.reshape(mask.shape[0], -1).any(axis=1)
    if not keep.all():
        coords, mask = coords[keep], mask[keep]
    coords = np.ascontiguousarray(coords, dtype=np.int64)
    slot_of = np.full(bshape, -1, dtype=np.int32)
    if coords.shape[0]:
        slot_of[coords[:, 0], coords[:, 1], coords[:, 2]] = np.arange(coords.shape[0],
                                                                       dtype=np.int32)
    nodes = int(np.count_nonzero(mask))
    ids = np.full((coords.shape[0], PADDED, PADDED, PADDED), -1, dtype=np.int32)
    flat = np.empty(nodes, dtype=np.int64)
    cells = np.empty(nodes, dtype=np.int64)
    bshape_arr = np.asarray(bshape, dtype=np.int64)
    number_nodes(np.asarray(shape, dtype=np.int64), bshape_arr, coords,
                 np.ascontiguousarray(mask), ids, flat, cells)
    fill_halos(bshape_arr, coords, slot_of, ids)
    return BlockGrid(shape, bshape, slot_of, coords, ids, cells), flat


def from_dense_mask(mask: np.ndarray) -> tuple[BlockGrid, np.ndarray]:
    """The :class:`BlockGrid` and C-order grid indices (N,) of a dense bool mask."""
    shape = mask.shape
    bshape = block_shape_of(shape)
    padded = np.zeros(tuple(b * BLOCK for b in bshape), dtype=np.bool_)
    padded[:shape[0], :shape[1], :shape[2]] = mask
    blocks = padded.reshape(bshape[0], BLOCK, bshape[1], BLOCK, bshape[2], BLOCK)
    blocks = blocks.transpose(0, 2, 4, 1, 3, 5).reshape(-1, BLOCK, BLOCK, BLOCK)
    coords = np.stack(np.unravel_index(np.arange(blocks.shape[0]), bshape), axis=1)
    return from_mask_blocks(shape, coords.astype(np.int64), blocks)


def upper_offsets() -> np.ndarray:
    """The 13 offsets toward larger node ids, int64 (13, 3), ascending (the last 13 of
    :func:`~planner.geometry.neighbours.neighbour_offsets`)."""
    return np.ascontiguousarray(neighbour_offsets()[13:])


@njit(cache=True, parallel=True)
def neighbour_counts(cells, ids_flat, jumps, out):
    """``out[v]`` = number of the cell ``jumps`` (M,) that lead from node v to a node."""
    for v in prange(cells.shape[0]):
        here = cells[v]
        count = 0
        for o in range(jumps.shape[0]):
            if ids_flat[here + jumps[o]] >= 0:
                count += 1
        out[v] = count


@njit(cache=True, parallel=True)
def fill_csr(cells, ids_flat, jumps, lengths, indptr, indices, data):
    """CSR columns and weights; row v in the order of ``jumps`` (ascending columns when the
    jumps are in lexicographic offset order)."""
    for v in prange(cells.shape[0]):
        here = cells[v]
        e = indptr[v]
        for o in range(jumps.shape[0]):
            u = ids_flat[here + jumps[o]]
            if u >= 0:
                indices[e] = u
                data[e] = lengths[o]
                e += 1
