"""The fine part of a two-level clearance field (:mod:`.clearance_field`): exact signed
distances at h = 0.3 a kept only in blocks near the surface, for surfaces whose box is too big
for one fine grid (an organ's vessels, a 256³ image).

A grid of h over the surface's box is split into blocks of :data:`BLOCK` ³ nodes; a block is
kept when its box comes within ``reach`` of a triangle's box, so every point within ``reach``
of the surface lies in kept blocks (only the nodes of those blocks exist: a few per cent of the
box for a branching vessel). Each kept node gets

* ``|d|``: the exact point–triangle distance when the node is within the band
  ``1.1 + √3 h`` of the surface (:func:`~planner.geometry.clearance_build.band_distances` over
  the kept blocks), as a one-level field's band nodes;
* its sign from the nearest triangle's nearest feature: the side of the face's plane, or of
  the angle-weighted pseudo-normal at a vertex, or the two faces' summed normal at an edge
  (Bærentzen & Aanæs 2005: exact for a closed, consistently wound surface);
* beyond the band: the coarse field's value, pushed out to ±band (such a node is at least
  that far from the surface).

Lengths in a.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from planner.geometry.clearance_build import (BLOCK, BLOCK_SHIFT, FEATURE_A, FEATURE_AB,
                                              FEATURE_B, FEATURE_BC, FEATURE_C, FEATURE_FACE,
                                              band_distances, point_triangle_feature)
from planner.geometry.clearance_far import edge_neighbours
from planner.geometry.clearance_grid import default_band, trilinear


def pseudo_normals(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Face unit normals (F, 3), angle-weighted vertex normals (V, 3) and per face edge-slot
    (ab, bc, ca) normals (F, 3, 3): the sum of the two faces' unit normals at the edge."""
    tri = V[F]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    vertex = np.zeros_like(V)
    for corner in range(3):
        e1 = tri[:, (corner + 1) % 3] - tri[:, corner]
        e2 = tri[:, (corner + 2) % 3] - tri[:, corner]
        cos = np.einsum("ij,ij->i", e1, e2) / np.maximum(
            np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1), 1e-300)
        angle = np.arccos(np.clip(cos, -1.0, 1.0))
        np.add.at(vertex, F[:, corner], angle[:, None] * n)
    adj = edge_neighbours(F, V.shape[0])
    edge = n[:, None, :] + np.where(adj[..., None] >= 0, n[np.maximum(adj, 0)], n[:, None, :])
    return n, vertex, edge


@njit(cache=True)
def _mark(V, F, lo, h, reach, marks):
    """marks[bi, bj, bk] = True for every block whose box meets a triangle's box grown by
    ``reach``."""
    nb = marks.shape
    for t in range(F.shape[0]):
        lo_b = np.empty(3, dtype=np.int64)
        hi_b = np.empty(3, dtype=np.int64)
        for q in range(3):
            vmin = min(V[F[t, 0], q], V[F[t, 1], q], V[F[t, 2], q]) - reach
            vmax = max(V[F[t, 0], q], V[F[t, 1], q], V[F[t, 2], q]) + reach
            # Nodes i with lo + i h in [vmin, vmax], one to spare each side, as blocks.
            i0 = max(int(math.floor((vmin - lo[q]) / h)) - 1, 0)
            i1 = min(int(math.ceil((vmax - lo[q]) / h)) + 1, nb[q] * (1 << BLOCK_SHIFT) - 1)
            lo_b[q] = i0 >> BLOCK_SHIFT
            hi_b[q] = i1 >> BLOCK_SHIFT
        for bi in range(lo_b[0], hi_b[0] + 1):
            for bj in range(lo_b[1], hi_b[1] + 1):
                for bk in range(lo_b[2], hi_b[2] + 1):
                    marks[bi, bj, bk] = True


@njit(cache=True, parallel=True)
def _signed(V, F, lo, h, band, blocks, d2, tri, n_face, n_vertex, n_edge, c_lo, c_inv_h,
            c_dims, c_values, out):
    """Signed values of the kept nodes (see the module notes); ``blocks`` (K, 3) holds each
    kept block's (bi, bj, bk), ``c_*`` the coarse field (:func:`.trilinear`'s arguments)."""
    per = BLOCK * BLOCK * BLOCK
    band2 = band * band
    for b in prange(blocks.shape[0]):
        for li in range(BLOCK):
            for lj in range(BLOCK):
                for lk in range(BLOCK):
                    s = b * per + (li * BLOCK + lj) * BLOCK + lk
                    x = lo[0] + ((blocks[b, 0] << BLOCK_SHIFT) + li) * h
                    y = lo[1] + ((blocks[b, 1] << BLOCK_SHIFT) + lj) * h
                    z = lo[2] + ((blocks[b, 2] << BLOCK_SHIFT) + lk) * h
                    t = tri[s]
                    if t < 0 or d2[s] > band2:
                        c = trilinear(c_lo, c_inv_h, c_dims, c_values, x, y, z)
                        out[s] = max(c, band) if c > 0.0 else min(c, -band)
                        continue
                    a, bb, cc = F[t, 0], F[t, 1], F[t, 2]
                    _, feature = point_triangle_feature(
                        x, y, z, V[a, 0], V[a, 1], V[a, 2], V[bb, 0], V[bb, 1], V[bb, 2],
                        V[cc, 0], V[cc, 1], V[cc, 2])
                    # A point of the feature (its first vertex) and its pseudo-normal.
                    if feature == FEATURE_FACE:
                        p, nx, ny, nz = a, n_face[t, 0], n_face[t, 1], n_face[t, 2]
                    elif feature == FEATURE_A or feature == FEATURE_B or feature == FEATURE_C:
                        p = a if feature == FEATURE_A else (bb if feature == FEATURE_B else cc)
                        nx, ny, nz = n_vertex[p, 0], n_vertex[p, 1], n_vertex[p, 2]
                    else:
                        slot = 0 if feature == FEATURE_AB else (1 if feature == FEATURE_BC
                                                                else 2)
                        p = a if slot == 0 else (bb if slot == 1 else cc)
                        nx, ny, nz = n_edge[t, slot, 0], n_edge[t, slot, 1], n_edge[t, slot, 2]
                    side = (x - V[p, 0]) * nx + (y - V[p, 1]) * ny + (z - V[p, 2]) * nz
                    d = math.sqrt(d2[s])
                    out[s] = -d if side > 0.0 else d  # outward normals: positive inside


def build_fine(V: np.ndarray, F: np.ndarray, lo: np.ndarray, h: float, dims, reach: float,
               coarse) -> tuple[np.ndarray, np.ndarray]:
    """The fine blocks of a surface (see the module notes).

    Parameters
    ----------
    V, F : np.ndarray
        Vertices (V, 3) float64 a and faces (F, 3) int64 of a closed, outward-wound surface.
    lo, h, dims
        The fine grid: node (i, j, k) at ``lo + (i, j, k) h``, ``dims`` nodes along each axis.
    reach : float
        Every point within this distance of the surface lies in kept blocks, a.
    coarse : ClearanceField
        The coarse field (one grid), for the kept nodes beyond ``reach``.

    Returns
    -------
    index : np.ndarray, shape (ceil(nx / BLOCK), ...) int32
        Block number of each block, −1 where none is kept.
    values : np.ndarray, shape (K, BLOCK, BLOCK, BLOCK) float32
        Signed clearance at the kept nodes, a.
    """
    nb = tuple(-(-int(n) // BLOCK) for n in dims)
    marks = np.zeros(nb, dtype=np.bool_)
    _mark(V, F, lo, float(h), float(reach), marks)
    index = np.full(nb, -1, dtype=np.int32)
    blocks = np.argwhere(marks).astype(np.int64)
    index[tuple(blocks.T)] = np.arange(len(blocks), dtype=np.int32)
    band = default_band(h)
    d2, tri = band_distances(V, F, lo, h, dims, band, block_index=index)
    n_face, n_vertex, n_edge = pseudo_normals(V, F)
    values = np.empty(len(blocks) * BLOCK ** 3, dtype=np.float32)
    _signed(V, F, lo, float(h), float(band), blocks, d2, tri, n_face, n_vertex, n_edge,
            np.ascontiguousarray(coarse.lo, dtype=np.float64), float(1.0 / coarse.spacing),
            np.asarray(coarse.values.shape, dtype=np.int64), coarse.values, values)
    return index, values.reshape(len(blocks), BLOCK, BLOCK, BLOCK)
