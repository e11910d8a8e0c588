"""Compiled halves of stage (a) (:class:`planner.local.look.Look`): the segment test and the
Dijkstra over an image's free voxels, one robot after another.

Both give the answers of the numpy and scipy code they replaced bit for bit (tested):

- :func:`segments_seen` is the trilinear occupancy of the image at each sample point of a
  segment compared with one half, the same products and sums in the same order as the numpy
  definition (``tests/test_fast_paths.py``), but it stops
  at a segment's first point above one half and never builds the (N, M, F, 3) point array;
- :func:`voxel_dijkstra` settles voxels in the order of scipy.sparse.csgraph's ``dijkstra``
  on the graph of free voxels (26 neighbours, an edge where both ends are free): nearest
  first, the larger voxel id first at equal distance, a voxel's predecessor the last settled
  voxel that strictly shortened its distance (the lattice's Dijkstra's heap,
  :mod:`planner.util.indexed_heap`). So the routes, and the sub-goals, are those of
  the sparse-matrix search it replaces, without building a graph of k · 26 W³ edges per step;
- :func:`walk_back` reads each route off the predecessors, as the lockstep walk over all
  robots it replaces did.

Lengths in a; voxel ids are flat ``(i W + j) W + k``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.util.indexed_heap import NO_PREDECESSOR, SETTLED, UNSEEN, sift_down, sift_up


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
    hkey = np.empty(n_vox)
    hid = np.empty(n_vox, dtype=np.int32)
    pos = np.empty(n_vox, dtype=np.int32)
    for r in range(free.shape[0]):
        for v in range(n_vox):
            way[r, v] = np.inf
            pred[r, v] = NO_PREDECESSOR
            pos[v] = UNSEEN
        way[r, source] = 0.0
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
            if not free[r, v]:
                continue  # no edge leaves an occupied voxel
            vi, vj, vk = v // (width * width), (v // width) % width, v % width
            for o in range(offsets.shape[0]):
                i, j, k = vi + offsets[o, 0], vj + offsets[o, 1], vk + offsets[o, 2]
                if not (0 <= i < width and 0 <= j < width and 0 <= k < width):
                    continue
                u = (i * width + j) * width + k
                if not free[r, u] or pos[u] == SETTLED:
                    continue
                nv = way[r, v] + lengths[o]
                if way[r, u] > nv:
                    way[r, u] = nv
                    pred[r, u] = v
                    if pos[u] == UNSEEN:
                        size += 1
                        sift_up(hkey, hid, pos, size - 1, nv, u)
                    else:
                        sift_up(hkey, hid, pos, pos[u], nv, u)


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
