"""Compiled construction of a mesh vessel's clearance field (:mod:`.clearance_field`).

Three passes over a node grid ``lo + (i, j, k) h`` (lengths in a):

* :func:`parity_inside` — inside/outside of every node by a z-ray parity scan: each triangle
  adds, to every grid column (x_i, y_j) its xy-projection covers, the z where the column
  crosses it; a node is inside when an odd number of its column's crossings lie below it.
  Columns that pass exactly through a projected edge or vertex are decided by simulation of
  simplicity (the column is moved by (ε, ε²)): each edge's side test is exactly antisymmetric
  in its two vertices, so the two triangles sharing an edge never both count, nor both miss, a
  crossing. A column whose crossing count still comes out odd (rounding at a
  near-tangent vertex) takes each node's majority of its four neighbour columns.
* :func:`band_distances` — exact point–triangle distance from every node within ``band`` of
  the surface: each triangle visits the nodes of its bounding box grown by ``band`` that lie in
  the slab within ``band`` of its plane, keeping the nearest triangle per node. Parallel over
  slices of x (each thread owns its nodes, so the result does not depend on the thread count).
* :func:`propagate_nearest` — beyond the band, a node takes the distance to the nearest
  triangle of its nearest band node (found by an exact Euclidean distance transform of the
  band), measured exactly: a distance to a real surface point, so an upper bound on the
  distance, close to it where the surface is smooth.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange


#: Nodes along each side of a block of a fine field (:mod:`.clearance_fine`), a power of 2.
BLOCK_SHIFT = 3
BLOCK = 1 << BLOCK_SHIFT
BLOCK_MASK = BLOCK - 1

#: Nearest features of a triangle abc (:func:`point_triangle_feature`): its interior, a
#: vertex, or an edge (ab, bc, ca: the face's edge slots 0, 1, 2).
FEATURE_FACE, FEATURE_A, FEATURE_B, FEATURE_C, FEATURE_AB, FEATURE_BC, FEATURE_CA = range(7)


@njit(cache=True)
def point_triangle_feature(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Squared distance from p to triangle abc and the feature holding the nearest point
    (``FEATURE_*``); Ericson, Real-Time Collision Detection §5.1.5."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz, feature = ax, ay, az, FEATURE_A
    else:
        bpx, bpy, bpz = px - bx, py - by, pz - bz
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx, cpy, cpz = px - cx, py - cy, pz - cz
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz, feature = bx, by, bz, FEATURE_B
        elif d6 >= 0.0 and d5 <= d6:
            qx, qy, qz, feature = cx, cy, cz, FEATURE_C
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            v = d1 / (d1 - d3)
            qx, qy, qz, feature = ax + v * abx, ay + v * aby, az + v * abz, FEATURE_AB
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            w = d2 / (d2 - d6)
            qx, qy, qz, feature = ax + w * acx, ay + w * acy, az + w * acz, FEATURE_CA
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            qx, qy, qz = bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
            feature = FEATURE_BC
        else:
            denom = va + vb + vc
            if denom == 0.0:  # degenerate triangle: its vertex a is as near as rounding allows
                qx, qy, qz, feature = ax, ay, az, FEATURE_A
            else:
                v = vb / denom
                w = vc / denom
                qx = ax + abx * v + acx * w
                qy = ay + aby * v + acy * w
                qz = az + abz * v + acz * w
                feature = FEATURE_FACE
    dx, dy, dz = px - qx, py - qy, pz - qz
    return dx * dx + dy * dy + dz * dz, feature


@njit(cache=True)
def point_triangle_d2(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Squared distance from p to triangle abc, a²."""
    return point_triangle_feature(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz)[0]


@njit(cache=True)
def face_d2(V, F, t, px, py, pz):
    """:func:`point_triangle_feature` for face ``t`` of the mesh (V, F)."""
    a, b, c = F[t, 0], F[t, 1], F[t, 2]
    return point_triangle_feature(px, py, pz, V[a, 0], V[a, 1], V[a, 2],
                                  V[b, 0], V[b, 1], V[b, 2], V[c, 0], V[c, 1], V[c, 2])


@njit(cache=True)
def _edge_side(ax, ay, bx, by, px, py):
    """Side (+1/−1) of p moved by (ε, ε²) relative to the directed edge a→b in the xy-plane.

    ``cross(a − p, b − p)`` is exactly antisymmetric in a and b in floating point, so the two
    triangles sharing an edge get opposite answers, and it is accurate when p is near a vertex
    (the fan apex of a cap right on a grid column). 0 only for a zero-length edge.
    """
    o = (ax - px) * (by - py) - (ay - py) * (bx - px)
    if o == 0.0:
        # First-order terms of the perturbation: -(by - ay) ε, then (bx - ax) ε².
        o = -(by - ay) if by != ay else (bx - ax)
    return 1 if o > 0.0 else (-1 if o < 0.0 else 0)


@njit(cache=True)
def _crossing_z(V, a, b, c, px, py):
    """z of the plane through triangle abc above (px, py) (barycentric in the projection)."""
    ax, ay = V[a, 0], V[a, 1]
    e1x, e1y = V[b, 0] - ax, V[b, 1] - ay
    e2x, e2y = V[c, 0] - ax, V[c, 1] - ay
    det = e1x * e2y - e1y * e2x
    if det == 0.0:
        return (V[a, 2] + V[b, 2] + V[c, 2]) / 3.0
    qx, qy = px - ax, py - ay
    u = (qx * e2y - qy * e2x) / det
    v = (e1x * qy - e1y * qx) / det
    return V[a, 2] + u * (V[b, 2] - V[a, 2]) + v * (V[c, 2] - V[a, 2])


@njit(cache=True)
def _covers(V, a, b, c, px, py):
    s0 = _edge_side(V[a, 0], V[a, 1], V[b, 0], V[b, 1], px, py)
    s1 = _edge_side(V[b, 0], V[b, 1], V[c, 0], V[c, 1], px, py)
    s2 = _edge_side(V[c, 0], V[c, 1], V[a, 0], V[a, 1], px, py)
    return s0 != 0 and s0 == s1 and s1 == s2


@njit(cache=True)
def _index_range(vmin, vmax, lo, h, n):
    """Node indices i with lo + i h possibly in [vmin, vmax] (one extra each side), clipped."""
    i0 = int(math.floor((vmin - lo) / h)) - 1
    i1 = int(math.ceil((vmax - lo) / h)) + 1
    return max(i0, 0), min(i1, n - 1)


@njit(cache=True, parallel=True)
def _column_crossings(V, F, lo, h, nx, ny, n_chunks, counts, starts, zs, fill):
    """Count (``fill`` False) or store (``fill`` True) each column's crossings."""
    for chunk in prange(n_chunks):
        c0 = chunk * nx // n_chunks
        c1 = (chunk + 1) * nx // n_chunks - 1
        for t in range(F.shape[0]):
            a, b, c = F[t, 0], F[t, 1], F[t, 2]
            xmin = min(V[a, 0], V[b, 0], V[c, 0])
            xmax = max(V[a, 0], V[b, 0], V[c, 0])
            i0, i1 = _index_range(xmin, xmax, lo[0], h, nx)
            i0, i1 = max(i0, c0), min(i1, c1)
            if i0 > i1:
                continue
            ymin = min(V[a, 1], V[b, 1], V[c, 1])
            ymax = max(V[a, 1], V[b, 1], V[c, 1])
            j0, j1 = _index_range(ymin, ymax, lo[1], h, ny)
            for i in range(i0, i1 + 1):
                px = lo[0] + i * h
                for j in range(j0, j1 + 1):
                    py = lo[1] + j * h
                    if not _covers(V, a, b, c, px, py):
                        continue
                    col = i * ny + j
                    if fill:
                        zs[starts[col] + counts[col]] = _crossing_z(V, a, b, c, px, py)
                    counts[col] += 1


@njit(cache=True, parallel=True)
def _column_parity(starts, zs, lo_z, h, ny, nz, inside, odd):
    n_cols = starts.shape[0] - 1
    for col in prange(n_cols):
        s, e = starts[col], starts[col + 1]
        i, j = col // ny, col % ny
        if (e - s) % 2 == 1:
            odd[i, j] = True
        if e == s:
            continue
        z = np.sort(zs[s:e])
        q = 0
        for k in range(nz):
            zk = lo_z + k * h
            while q < e - s and z[q] < zk:
                q += 1
            inside[i, j, k] = q % 2 == 1


@njit(cache=True)
def _mend_odd_columns(inside, odd):
    """Nodes of odd-count columns take the majority of their even-count neighbour columns."""
    nx, ny, nz = inside.shape
    for i in range(nx):
        for j in range(ny):
            if not odd[i, j]:
                continue
            for k in range(nz):
                votes = 0
                voters = 0
                for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                    ii, jj = i + di, j + dj
                    if 0 <= ii < nx and 0 <= jj < ny and not odd[ii, jj]:
                        voters += 1
                        votes += 1 if inside[ii, jj, k] else 0
                inside[i, j, k] = voters > 0 and 2 * votes > voters


def parity_inside(V: np.ndarray, F: np.ndarray, lo: np.ndarray, h: float, dims) -> tuple:
    """Inside/outside of every grid node by z-ray parity.

    Parameters
    ----------
    V : np.ndarray, shape (n_vertices, 3) float64
        Vertices, a.
    F : np.ndarray, shape (n_faces, 3) int64
        Triangles (any consistent winding; only crossings are counted).
    lo : np.ndarray, shape (3,)
        First node, a.
    h : float
        Node spacing, a.
    dims : tuple of int
        (nx, ny, nz).

    Returns
    -------
    inside : np.ndarray, shape (nx, ny, nz) bool
    n_odd : int
        Columns whose crossing count was odd (mended from their neighbours).
    """
    nx, ny, nz = (int(d) for d in dims)
    n_chunks = max(1, min(nx, 64))
    counts = np.zeros(nx * ny, dtype=np.int64)
    starts = np.zeros(nx * ny + 1, dtype=np.int64)
    dummy = np.empty(0, dtype=np.float64)
    _column_crossings(V, F, lo, h, nx, ny, n_chunks, counts, starts, dummy, False)
    np.cumsum(counts, out=starts[1:])
    zs = np.empty(int(starts[-1]), dtype=np.float64)
    counts[:] = 0
    _column_crossings(V, F, lo, h, nx, ny, n_chunks, counts, starts, zs, True)
    inside = np.zeros((nx, ny, nz), dtype=np.bool_)
    odd = np.zeros((nx, ny), dtype=np.bool_)
    _column_parity(starts, zs, float(lo[2]), h, ny, nz, inside, odd)
    n_odd = int(odd.sum())
    if n_odd:
        _mend_odd_columns(inside, odd)
    return inside, n_odd


@njit(cache=True, inline="always")
def _slot(block_index, base, iu, iv, iw, u_ax, v_ax, m, stride_m):
    """Where node (iu, iv, iw) (along axes u_ax, v_ax, m) is stored: ``base + iw * stride_m``
    on a dense grid (``block_index`` empty), else its place in the blocks of :data:`BLOCK` ³
    nodes (block ``block_index[i >> 3, j >> 3, k >> 3]``), or −1 where that block is not
    kept."""
    if block_index.shape[0] == 0:
        return base + iw * stride_m
    i = iu if u_ax == 0 else (iw if m == 0 else iv)
    j = iu if u_ax == 1 else (iw if m == 1 else iv)
    k = iv if v_ax == 2 else (iw if m == 2 else iu)
    b = block_index[i >> BLOCK_SHIFT, j >> BLOCK_SHIFT, k >> BLOCK_SHIFT]
    if b < 0:
        return -1
    return (((b << BLOCK_SHIFT) + (i & BLOCK_MASK)) << (2 * BLOCK_SHIFT)) + \
        ((j & BLOCK_MASK) << BLOCK_SHIFT) + (k & BLOCK_MASK)


@njit(cache=True, parallel=True)
def _scatter(V, F, lo, h, nx, ny, nz, band, n_chunks, d2g, trig, block_index):
    strides = (ny * nz, nz, 1)
    dims = (nx, ny, nz)
    for chunk in prange(n_chunks):
        c0 = chunk * nx // n_chunks
        c1 = (chunk + 1) * nx // n_chunks - 1
        rlo = np.empty(3, dtype=np.int64)
        rhi = np.empty(3, dtype=np.int64)
        for t in range(F.shape[0]):
            a, b, c = F[t, 0], F[t, 1], F[t, 2]
            empty = False
            for q in range(3):
                vmin = min(V[a, q], V[b, q], V[c, q]) - band
                vmax = max(V[a, q], V[b, q], V[c, q]) + band
                r0, r1 = _index_range(vmin, vmax, lo[q], h, dims[q])
                if q == 0:
                    r0, r1 = max(r0, c0), min(r1, c1)
                rlo[q], rhi[q] = r0, r1
                if r0 > r1:
                    empty = True
            if empty:
                continue
            ax, ay, az = V[a, 0], V[a, 1], V[a, 2]
            bx, by, bz = V[b, 0], V[b, 1], V[b, 2]
            cx, cy, cz = V[c, 0], V[c, 1], V[c, 2]
            n0 = (by - ay) * (cz - az) - (bz - az) * (cy - ay)
            n1 = (bz - az) * (cx - ax) - (bx - ax) * (cz - az)
            n2 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
            nn = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
            # Innermost axis: the normal's dominant one, restricted to the slab |n.(p-a)| <= band.
            m = 0
            if abs(n1) > abs(n0):
                m = 1
            if abs(n2) > max(abs(n0), abs(n1)):
                m = 2
            u_ax = 1 if m == 0 else 0
            v_ax = 1 if m == 2 else 2
            nm = (n0, n1, n2)[m]
            nu = (n0, n1, n2)[u_ax]
            nv = (n0, n1, n2)[v_ax]
            am = (ax, ay, az)[m]
            au = (ax, ay, az)[u_ax]
            av = (ax, ay, az)[v_ax]
            slab = nn > 0.0 and abs(nm) > 1e-12 * nn
            half = band * nn / abs(nm) if slab else 0.0
            inv_nn2 = 1.0 / (nn * nn) if nn > 0.0 else 0.0
            # Bounding sphere of the nodes that can lie within ``band``: centroid, radius
            # (farthest vertex) + band.
            gx, gy, gz = (ax + bx + cx) / 3.0, (ay + by + cy) / 3.0, (az + bz + cz) / 3.0
            rho2 = max((ax - gx) ** 2 + (ay - gy) ** 2 + (az - gz) ** 2,
                       (bx - gx) ** 2 + (by - gy) ** 2 + (bz - gz) ** 2,
                       (cx - gx) ** 2 + (cy - gy) ** 2 + (cz - gz) ** 2)
            reach = math.sqrt(rho2) + band
            reach2 = reach * reach
            gm = (gx, gy, gz)[m]
            gu = (gx, gy, gz)[u_ax]
            gv = (gx, gy, gz)[v_ax]
            for iu in range(rlo[u_ax], rhi[u_ax] + 1):
                xu = lo[u_ax] + iu * h
                du2 = (xu - gu) ** 2
                if du2 > reach2:
                    continue
                for iv in range(rlo[v_ax], rhi[v_ax] + 1):
                    xv = lo[v_ax] + iv * h
                    rest = reach2 - du2 - (xv - gv) ** 2
                    if rest < 0.0:
                        continue
                    chord = math.sqrt(rest)
                    k0, k1 = _index_range(gm - chord, gm + chord, lo[m], h, dims[m])
                    w0, w1 = max(rlo[m], k0), min(rhi[m], k1)
                    if slab:
                        wc = am - (nu * (xu - au) + nv * (xv - av)) / nm
                        k0, k1 = _index_range(wc - half, wc + half, lo[m], h, dims[m])
                        w0, w1 = max(w0, k0), min(w1, k1)
                    base = iu * strides[u_ax] + iv * strides[v_ax]
                    for iw in range(w0, w1 + 1):
                        flat = _slot(block_index, base, iu, iv, iw, u_ax, v_ax, m, strides[m])
                        if flat < 0:
                            continue
                        xw = lo[m] + iw * h
                        best = d2g[flat]
                        # The distance to the plane bounds the distance to the triangle.
                        plane = nu * (xu - au) + nv * (xv - av) + nm * (xw - am)
                        if plane * plane * inv_nn2 >= best:
                            continue
                        if m == 0:
                            px, py, pz = xw, xu, xv
                        elif m == 1:
                            px, py, pz = xu, xw, xv
                        else:
                            px, py, pz = xu, xv, xw
                        d2 = point_triangle_d2(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz)
                        if d2 < best:
                            d2g[flat] = d2
                            trig[flat] = t


def band_distances(V: np.ndarray, F: np.ndarray, lo: np.ndarray, h: float, dims,
                   band: float, block_index=None) -> tuple:
    """Exact squared distance to the surface and nearest triangle at nodes near the surface.

    Every node within ``band`` (a) of the surface gets its exact squared distance (a²) and the
    index of a nearest triangle; some farther nodes get an upper bound, the rest ``inf``/−1.
    With ``block_index`` (nbx, nby, nbz) int32, only the nodes of the blocks it keeps
    (:data:`BLOCK` ³ nodes each, block ``b`` stored at ``b * BLOCK³``) are computed and
    stored.

    Returns
    -------
    d2 : np.ndarray, shape (nx * ny * nz,) or (K * BLOCK³,) float32
    tri : np.ndarray, same shape, int32
    """
    nx, ny, nz = (int(d) for d in dims)
    if block_index is None:
        size = nx * ny * nz
        block_index = np.zeros((0, 0, 0), dtype=np.int32)
    else:
        size = (int(block_index.max()) + 1) * BLOCK ** 3 if block_index.size else 0
    d2 = np.full(size, np.inf, dtype=np.float32)
    tri = np.full(size, -1, dtype=np.int32)
    _scatter(V, F, lo, h, nx, ny, nz, float(band), max(1, min(nx, 64)), d2, tri,
             np.ascontiguousarray(block_index, dtype=np.int32))
    return d2, tri


@njit(cache=True, parallel=True)
def signed_values(d2, inside_flat, out):
    """out = ±sqrt(d2) (+ inside), float32; nodes with no distance get −3.4e38."""
    for q in prange(d2.shape[0]):
        d = math.sqrt(d2[q]) if d2[q] < np.inf else 3.4e38
        out[q] = d if inside_flat[q] else -d
