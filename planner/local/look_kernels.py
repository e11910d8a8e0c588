"""Compiled halves of stage (a) (:class:`planner.local.look.Look`): the segment test and the
Dijkstra over an image's free voxels, one robot after another.

Both give :class:`~planner.local.look.Look`'s numpy definitions bit for bit (tested):

- :func:`segments_seen` is ``(Look.occupancy(~free, points) <= 0.5).all(axis=-1)`` over the
  sample points of each segment, the same products and sums in the same order, but it stops
  at a segment's first point above one half and never builds the (N, M, F, 3) point array;
- :func:`voxel_dijkstra` settles voxels in the order of scipy.sparse.csgraph's ``dijkstra``
  on the graph of free voxels (26 neighbours, an edge where both ends are free): nearest
  first, the larger voxel id first at equal distance, a voxel's predecessor the last settled
  voxel that strictly shortened its distance (the rule of
  :mod:`planner.global_planner.grid_dijkstra`). So the routes, and the sub-goals, are those of
  the sparse-matrix search it replaces, without building a graph of k · 26 W³ edges per step;
- :func:`walk_back` reads each route off the predecessors, as the lockstep walk over all
  robots it replaces did.

Lengths in a; voxel ids are flat ``(i W + j) W + k``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Predecessor of the source and of voxels not reached (scipy's value).
NO_PREDECESSOR = -9999


@njit(cache=True)
def segments_seen(occupied, ends, fractions, pixel, width, out):
    """out[n, m]: no sample point ``ends[n, m] · fractions[f]`` of the segment from the robot
    has a trilinear occupancy above one half.

    Parameters
    ----------
    occupied : ndarray of bool, shape (N, W³)
    ends : ndarray, shape (N, M, 3)
        Segment ends in each robot's image frame, a.
    fractions : ndarray, shape (F,)
        Sample points as fractions of the segment.
    pixel : float
        Voxel edge U, a.
    width : int
        W.
    out : ndarray of bool, shape (N, M)
    """
    half = (width - 1) // 2
    for n in range(ends.shape[0]):
        for m in range(ends.shape[1]):
            seen = True
            for f in range(fractions.shape[0]):
                gx = ends[n, m, 0] * fractions[f] / pixel + half
                gy = ends[n, m, 1] * fractions[f] / pixel + half
                gz = ends[n, m, 2] * fractions[f] / pixel + half
                bx, by, bz = math.floor(gx), math.floor(gy), math.floor(gz)
                fx, fy, fz = gx - bx, gy - by, gz - bz
                occ = 0.0
                for c in range(8):  # np.ndindex(2, 2, 2) order
                    cx, cy, cz = c >> 2, (c >> 1) & 1, c & 1
                    i, j, k = int(bx) + cx, int(by) + cy, int(bz) + cz
                    wx = fx if cx else 1.0 - fx
                    wy = fy if cy else 1.0 - fy
                    wz = fz if cz else 1.0 - fz
                    weight = wx * wy * wz
                    hit = (0 <= i < width and 0 <= j < width and 0 <= k < width
                           and occupied[n, (i * width + j) * width + k])
                    occ += weight * (1.0 if hit else 0.0)
                if not occ <= 0.5:  # a NaN point is not seen, as in numpy's test
                    seen = False
                    break
            out[n, m] = seen


@njit(cache=True, inline="always")
def _before(key_a, id_a, key_b, id_b):
    """Entry a leaves the queue before entry b: nearer first, the larger id at equal keys."""
    return key_a < key_b or (key_a == key_b and id_a > id_b)


@njit(cache=True)
def voxel_dijkstra(free, source, width, offsets, lengths, way, pred):
    """Shortest ways from voxel ``source`` over each image's free voxels.

    Parameters
    ----------
    free : ndarray of bool, shape (k, W³)
    source : int
        The robot's voxel (the image's centre).
    width : int
    offsets : ndarray of int64, shape (26, 3)
        Neighbour offsets (:func:`planner.geometry.neighbours.neighbour_offsets`).
    lengths : ndarray, shape (26,)
        Their edge lengths, a.
    way : ndarray, shape (k, W³)
        Out: distance from the source, a (inf where not reached).
    pred : ndarray of int64, shape (k, W³)
        Out: predecessor voxel, :data:`NO_PREDECESSOR` at the source and where not reached.
    """
    n_vox = width * width * width
    # A binary heap with lazy deletion: (key, id) entries, stale ones skipped when popped.
    hkey = np.empty(27 * n_vox)
    hid = np.empty(27 * n_vox, dtype=np.int64)
    done = np.empty(n_vox, dtype=np.bool_)
    for r in range(free.shape[0]):
        for v in range(n_vox):
            way[r, v] = np.inf
            pred[r, v] = NO_PREDECESSOR
            done[v] = False
        way[r, source] = 0.0
        hkey[0] = 0.0
        hid[0] = source
        size = 1
        while size > 0:
            key, v = hkey[0], hid[0]
            size -= 1
            if size > 0:  # the last entry sifts down from the root
                lk, li = hkey[size], hid[size]
                at = 0
                while True:
                    child = 2 * at + 1
                    if child >= size:
                        break
                    if child + 1 < size and _before(hkey[child + 1], hid[child + 1],
                                                    hkey[child], hid[child]):
                        child += 1
                    if not _before(hkey[child], hid[child], lk, li):
                        break
                    hkey[at], hid[at] = hkey[child], hid[child]
                    at = child
                hkey[at], hid[at] = lk, li
            if done[v] or key > way[r, v]:
                continue
            done[v] = True
            if not free[r, v]:
                continue  # no edge leaves an occupied voxel
            vi, vj, vk = v // (width * width), (v // width) % width, v % width
            for o in range(offsets.shape[0]):
                i, j, k = vi + offsets[o, 0], vj + offsets[o, 1], vk + offsets[o, 2]
                if not (0 <= i < width and 0 <= j < width and 0 <= k < width):
                    continue
                u = (i * width + j) * width + k
                if not free[r, u] or done[u]:
                    continue
                nv = key + lengths[o]
                if way[r, u] > nv:
                    way[r, u] = nv
                    pred[r, u] = v
                    at = size
                    size += 1
                    while at > 0:  # sift the new entry up
                        up = (at - 1) // 2
                        if not _before(nv, u, hkey[up], hid[up]):
                            break
                        hkey[at], hid[at] = hkey[up], hid[up]
                        at = up
                    hkey[at], hid[at] = nv, u


@njit(cache=True)
def walk_back(pred, best):
    """Each robot's route from voxel ``best[r]`` back to the source along ``pred`` (k, W³):
    (k, L) voxels, best first, the source repeated to the longest route's length L."""
    k = best.shape[0]
    hops = np.zeros(k, dtype=np.int64)
    for r in range(k):
        v = best[r]
        while pred[r, v] >= 0:
            v = pred[r, v]
            hops[r] += 1
    length = 1 + (hops.max() if k else 0)
    route = np.empty((k, length), dtype=np.int64)
    for r in range(k):
        v = best[r]
        for step in range(length):
            route[r, step] = v
            if pred[r, v] >= 0:
                v = pred[r, v]
    return route
