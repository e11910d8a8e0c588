"""Dijkstra on the block-sparse grid, neighbours computed on the fly (backend ``grid``).

No graph is stored: a node's 26 neighbours sit at fixed jumps from its cell in the padded
block ids of :class:`~planner.global_planner.sparse_grid.BlockGrid` (one array read each),
with the edge lengths h, h√2, h√3 of the offsets. Per node the search holds its distance (8
bytes), predecessor (4), heap entry (8 + 4) and heap position (4): 28 bytes, against ~26 × 12
bytes of CSR indices and weights (and the transpose scipy makes for an undirected search).

The result is scipy.sparse.csgraph's, bit for bit. scipy's ``dijkstra`` (recent releases; the
tests check the installed one) keeps a C++ max-heap of ``(-distance, node)`` pairs with lazy
deletion and relaxes an edge only when it strictly shortens a distance, so the order in which
nodes are settled is fully determined:
nearest first and, at equal distance, the larger node id first; a node's predecessor is the
last settled node that strictly shortened its distance. That does not depend on the order of
a node's neighbours or on the kind of heap, only on this total order, which the indexed 4-ary
heap here keeps. Equal-length paths are everywhere on a lattice, so matching it matters:
switching backends changes no path, no smoothing and no simulation downstream. Tests compare
both on many lattices.

Distances in a (or cost units with a node penalty, see :func:`grid_dijkstra`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# The indexed 4-ary heap and scipy's order live in planner.util.indexed_heap (stage (a)'s voxel
# Dijkstra uses them too); the names are re-exported for this package's other kernels.
from planner.util.indexed_heap import (ARITY, NO_PREDECESSOR, SETTLED,  # noqa: F401
                                       UNSEEN, sift_down, sift_up)

#: Bytes per node a search allocates: distance (8), predecessor (4), heap entry (8 + 4) and
#: the node's position in the heap (4).
SEARCH_BYTES_PER_NODE = 28


@njit(cache=True)
def grid_dijkstra(cells, ids_flat, jumps, lengths, source, limit, target, penalty):
    """One-source Dijkstra over the grid's nodes.

    Parameters
    ----------
    cells : ndarray of int64, shape (N,)
        Each node's cell in ``ids_flat`` (``BlockGrid.cells``).
    ids_flat : ndarray of int32
        The slots' padded node ids, flattened (``BlockGrid.ids.reshape(-1)``).
    jumps : ndarray of int64, shape (M,)
        Cell jumps of the neighbour offsets (``BlockGrid.jumps``), in the order they are
        relaxed (the order does not change the result).
    lengths : ndarray, shape (M,)
        Their edge lengths, a.
    source : int
    limit : float
        Nodes farther than this are not reached (inf: none).
    target : int
        Stop once this node is settled (-1: search everything).
    penalty : ndarray, shape (N,) or (0,)
        With N entries, an edge (u, v) of length l costs ``l (1 + (p_u + p_v) / 2)``
        (the clearance-weighted guide; p >= 0); empty: pure lengths.

    Returns
    -------
    dist : ndarray, shape (N,)
        Distance from the source (inf where not settled).
    pred : ndarray of int32, shape (N,)
        Predecessor, :data:`NO_PREDECESSOR` at the source and at nodes not settled.
    """
    n = cells.shape[0]
    dist = np.full(n, np.inf)
    pred = np.full(n, NO_PREDECESSOR, dtype=np.int32)
    # The queue: an indexed 4-ary heap of (distance, node) entries, keys stored inline.
    hkey = np.empty(n)
    hid = np.empty(n, dtype=np.int32)
    pos = np.full(n, UNSEEN, dtype=np.int32)
    weighted = penalty.shape[0] == n
    n_off = jumps.shape[0]

    dist[source] = 0.0
    hkey[0] = 0.0
    hid[0] = source
    pos[source] = 0
    size = 1
    while size > 0:
        v = hid[0]
        size -= 1
        if size > 0:
            sift_down(hkey, hid, pos, size, 0, hkey[size], hid[size])
        pos[v] = SETTLED
        if v == target:
            break
        base = dist[v]
        pv = penalty[v] if weighted else 0.0
        here = cells[v]
        for o in range(n_off):
            u = ids_flat[here + jumps[o]]
            if u < 0:
                continue  # a settled u is skipped by the test below: dist[u] <= base < nv
            if weighted:
                nv = base + lengths[o] * (1.0 + 0.5 * (pv + penalty[u]))
            else:
                nv = base + lengths[o]
            if nv <= limit and dist[u] > nv:
                dist[u] = nv
                pred[u] = v
                if pos[u] == UNSEEN:
                    size += 1
                    sift_up(hkey, hid, pos, size - 1, nv, u)
                else:
                    sift_up(hkey, hid, pos, pos[u], nv, u)
    if target >= 0:
        # Stopped at the target: nodes not settled have no final distance yet.
        for u in range(n):
            if pos[u] != SETTLED:
                dist[u] = np.inf
                pred[u] = NO_PREDECESSOR
    return dist, pred
