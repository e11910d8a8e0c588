"""Clearance-field values beyond the exact band (:mod:`.clearance_field`), compiled.

Nodes farther than ``band`` from the surface do not need the exact distance for the 1 a
decision, but the clearance bounds that sphere-trace segments read the field up to ~5 a from
the wall, so inside ones should still be close (outside ones only need their sign: they get
``−band``). Each far inside node gets a triangle and its exact distance to it, found in three
steps:

1. seed: the nearest triangle of the node's nearest band node (scipy's exact Euclidean distance
   transform of the band gives that node);
2. walk: from that triangle over the surface, across the edge or around the vertex that holds
   the nearest point, while the distance falls — ending at a triangle whose nearest point is a
   local minimum of the distance over the surface (for a smooth convex wall, the global one);
3. relax: the node tries its six grid neighbours' triangles (near the medial surface the seed
   may lie on the farther of two sheets).

The value is the distance to a real surface point, so it never falls below the true distance;
it equals it unless the walk ends in a local minimum that is not the global one and no
neighbour knows better.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from planner.geometry.clearance_build import (FEATURE_A, FEATURE_AB, FEATURE_B, FEATURE_BC,
                                              FEATURE_CA, FEATURE_FACE, face_d2)

#: Walk steps per node before it stops (a walk rarely takes more than a few).
MAX_WALK_STEPS = 256


def edge_neighbours(F: np.ndarray, n_vertices: int) -> np.ndarray:
    """The face across each edge slot (ab, bc, ca) of every face, (F, 3) int64; −1 where the
    edge is not shared by exactly two faces."""
    n = F.shape[0]
    u = F.reshape(-1)
    v = F[:, [1, 2, 0]].reshape(-1)
    keys = np.minimum(u, v) * np.int64(n_vertices) + np.maximum(u, v)
    order = np.argsort(keys, kind="stable")
    k = keys[order]
    adj = np.full(3 * n, -1, dtype=np.int64)
    same = np.flatnonzero(k[1:] == k[:-1])
    # A pair (order[s], order[s + 1]) is an edge of exactly two faces when no third shares it.
    lone = np.ones(same.shape[0], dtype=bool)
    lone[1:] &= same[1:] != same[:-1] + 1
    lone[:-1] &= same[:-1] + 1 != same[1:]
    s = same[lone]
    first, second = order[s], order[s + 1]
    adj[first] = second // 3
    adj[second] = first // 3
    return adj.reshape(n, 3)


def vertex_rings(F: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Faces around each vertex in CSR form: (start (V + 1,) int64, faces int64)."""
    corners = F.reshape(-1)
    order = np.argsort(corners, kind="stable")
    start = np.zeros(n_vertices + 1, dtype=np.int64)
    np.cumsum(np.bincount(corners, minlength=n_vertices), out=start[1:])
    return start, (order // 3).astype(np.int64)


@njit(cache=True, parallel=True)
def _seed(V, F, lo, h, ny, nz, far, src0, src1, src2, d2g, trig):
    for q in prange(far.shape[0]):
        if not far[q]:
            continue
        src = (src0[q] * ny + src1[q]) * nz + src2[q]
        t = trig[src]  # a band node's: this loop never writes those
        if t < 0:
            continue
        i, rest = q // (ny * nz), q % (ny * nz)
        j, k = rest // nz, rest % nz
        d2, _ = face_d2(V, F, t, lo[0] + i * h, lo[1] + j * h, lo[2] + k * h)
        if d2 < d2g[q]:
            d2g[q] = d2
            trig[q] = t


@njit(cache=True, parallel=True)
def _walk(V, F, lo, h, ny, nz, far, adj, ring_start, ring_faces, max_steps, d2g, trig):
    for q in prange(far.shape[0]):
        if not far[q] or trig[q] < 0:
            continue
        i, rest = q // (ny * nz), q % (ny * nz)
        j, k = rest // nz, rest % nz
        px, py, pz = lo[0] + i * h, lo[1] + j * h, lo[2] + k * h
        cur = trig[q]
        best, feature = face_d2(V, F, cur, px, py, pz)
        for _ in range(max_steps):
            if feature == FEATURE_FACE:
                break  # the nearest point is inside the face: a local minimum
            nxt, nxt_feature = cur, feature
            if feature == FEATURE_AB or feature == FEATURE_BC or feature == FEATURE_CA:
                slot = 0 if feature == FEATURE_AB else (1 if feature == FEATURE_BC else 2)
                t = adj[cur, slot]
                if t >= 0:
                    d2, f = face_d2(V, F, t, px, py, pz)
                    if d2 < best:
                        best, nxt, nxt_feature = d2, t, f
            else:
                corner = 0 if feature == FEATURE_A else (1 if feature == FEATURE_B else 2)
                v = F[cur, corner]
                for r in range(ring_start[v], ring_start[v + 1]):
                    t = ring_faces[r]
                    if t == cur:
                        continue
                    d2, f = face_d2(V, F, t, px, py, pz)
                    if d2 < best:
                        best, nxt, nxt_feature = d2, t, f
            if nxt == cur:
                break
            cur, feature = nxt, nxt_feature
        if best < d2g[q]:
            d2g[q] = best
            trig[q] = cur


@njit(cache=True, parallel=True)
def _relax(V, F, lo, h, nx, ny, nz, far, tri_in, d2g, trig):
    for q in prange(far.shape[0]):
        if not far[q]:
            continue
        i, rest = q // (ny * nz), q % (ny * nz)
        j, k = rest // nz, rest % nz
        px, py, pz = lo[0] + i * h, lo[1] + j * h, lo[2] + k * h
        for n in range(6):
            ii = i + (1 if n == 0 else (-1 if n == 1 else 0))
            jj = j + (1 if n == 2 else (-1 if n == 3 else 0))
            kk = k + (1 if n == 4 else (-1 if n == 5 else 0))
            if ii < 0 or jj < 0 or kk < 0 or ii >= nx or jj >= ny or kk >= nz:
                continue
            t = tri_in[(ii * ny + jj) * nz + kk]
            if t < 0 or t == trig[q]:
                continue
            d2, _ = face_d2(V, F, t, px, py, pz)
            if d2 < d2g[q]:
                d2g[q] = d2
                trig[q] = t


def far_distances(V: np.ndarray, F: np.ndarray, lo: np.ndarray, h: float, dims, band: float,
                  d2: np.ndarray, tri: np.ndarray, inside: np.ndarray,
                  relax_sweeps: int = 1) -> None:
    """Fill in the nodes beyond ``band`` (in place; see the module notes): inside ones as
    described there, outside ones with ``band²`` (their sign is all a decision needs).

    Parameters
    ----------
    V, F : np.ndarray
        Vertices (V, 3) float64 a and faces (F, 3) int64 of a closed mesh.
    lo, h, dims
        The grid (first node a, spacing a, (nx, ny, nz)).
    band : float
        Nodes with ``d2 <= band²`` are exact and left alone, a.
    d2, tri : np.ndarray
        Flat squared distances (float32, a²) and nearest triangles (int32) from
        :func:`~planner.geometry.clearance_build.band_distances`.
    inside : np.ndarray, shape (nx * ny * nz,) bool
        Which nodes are inside the surface.
    relax_sweeps : int
        Rounds of the neighbour step.
    """
    from scipy import ndimage

    nx, ny, nz = (int(x) for x in dims)
    band2 = np.float32(band) ** 2
    beyond = ~(d2 <= band2)
    d2[beyond & ~inside] = band2
    far = beyond & inside
    if not far.any() or not (~beyond).any():
        return
    # The nearest node that is not an inside far node is always a band node: any outside node
    # beyond the band is farther, across the surface.
    src = ndimage.distance_transform_edt(far.reshape(nx, ny, nz), return_distances=False,
                                         return_indices=True)
    _seed(V, F, lo, h, ny, nz, far, src[0].reshape(-1), src[1].reshape(-1),
          src[2].reshape(-1), d2, tri)
    del src
    adj = edge_neighbours(F, V.shape[0])
    start, faces = vertex_rings(F, V.shape[0])
    _walk(V, F, lo, h, ny, nz, far, adj, start, faces, MAX_WALK_STEPS, d2, tri)
    for _ in range(relax_sweeps):
        _relax(V, F, lo, h, nx, ny, nz, far, tri.copy(), d2, tri)
