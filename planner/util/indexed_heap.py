"""An indexed 4-ary heap of (distance, node) entries in scipy.sparse.csgraph's order, for the
compiled Dijkstras (the lattice's, :mod:`planner.global_planner.grid_dijkstra`, and stage (a)'s
over an image's voxels, :mod:`planner.local.look_kernels`).

Three arrays: ``hkey`` (float64) and ``hid`` (int32) hold the entries in heap order, ``pos``
(int32, one per node) a node's slot in them, or :data:`UNSEEN` / :data:`SETTLED`. Entries
leave nearest first and, at equal distance, the larger id first: scipy's ``dijkstra`` keeps a
max-heap of ``(-distance, node)`` pairs, so a search that relaxes only on a strict decrease
settles nodes in its order and finds its predecessors, whatever the kind of heap.
"""

from __future__ import annotations

from numba import njit

#: What scipy writes in the predecessor array for "no predecessor".
NO_PREDECESSOR = -9999

#: Heap positions of nodes not in the heap / already settled.
UNSEEN = -1
SETTLED = -2

#: Children per heap node: a 4-ary heap is shallower than a binary one (fewer cache misses
#: on the way down) and its four children sit side by side.
ARITY = 4


@njit(cache=True, inline="always")
def before(key_a, id_a, key_b, id_b):
    """Whether entry a leaves the queue before entry b: nearer first, and at equal distance
    the larger id first (scipy's order: a max-heap of (-distance, id) pairs)."""
    return key_a < key_b or (key_a == key_b and id_a > id_b)


@njit(cache=True, inline="always")
def sift_up(hkey, hid, pos, at, key, node):
    """Put the entry (``key``, ``node``) at slot ``at`` or above: a push (``at`` = the new
    last slot) or a decrease-key (``at`` = ``pos[node]``)."""
    while at > 0:
        up = (at - 1) // ARITY
        if not before(key, node, hkey[up], hid[up]):
            break
        hkey[at] = hkey[up]
        hid[at] = hid[up]
        pos[hid[at]] = at
        at = up
    hkey[at] = key
    hid[at] = node
    pos[node] = at


@njit(cache=True, inline="always")
def sift_down(hkey, hid, pos, size, at, key, node):
    """Put the entry (``key``, ``node``) at slot ``at`` or below, in a heap of ``size``
    entries: a pop moves the last entry down from the root."""
    while True:
        first = ARITY * at + 1
        if first >= size:
            break
        best = first
        last = min(first + ARITY, size)
        for c in range(first + 1, last):
            if before(hkey[c], hid[c], hkey[best], hid[best]):
                best = c
        if not before(hkey[best], hid[best], key, node):
            break
        hkey[at] = hkey[best]
        hid[at] = hid[best]
        pos[hid[at]] = at
        at = best
    hkey[at] = key
    hid[at] = node
    pos[node] = at
