"""Reading a clearance field in compiled code (:mod:`.clearance_field`): trilinear
interpolation on its grid, and on the kept blocks of a two-level field
(:mod:`.clearance_fine`). Lengths in a."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.geometry.clearance_build import BLOCK_MASK, BLOCK_SHIFT

def default_band(spacing: float) -> float:
    """Exact-distance band, a: every node of every grid cell that holds a point of clearance
    ≤ 1.1 a is within ``1.1 + √3 h`` of the surface."""
    return 1.1 + math.sqrt(3.0) * spacing


#: :func:`trilinear` outside the grid (the grid has two nodes of outside on every side).
OUTSIDE = -1.0e30


@njit(cache=True, inline="always")
def trilinear(field_lo, field_inv_h, field_dims, field_values, x, y, z):
    """Interpolated signed clearance at (x, y, z), a; :data:`OUTSIDE` off the grid (or NaN in).

    ``field_values`` is (nx, ny, nz) float32, ``field_dims`` its shape (int64), the node
    (i, j, k) at ``field_lo + (i, j, k) / field_inv_h``.
    """
    fx = (x - field_lo[0]) * field_inv_h
    fy = (y - field_lo[1]) * field_inv_h
    fz = (z - field_lo[2]) * field_inv_h
    nx, ny, nz = field_dims[0], field_dims[1], field_dims[2]
    if not (fx >= 0.0 and fy >= 0.0 and fz >= 0.0
            and fx <= nx - 1 and fy <= ny - 1 and fz <= nz - 1):
        return OUTSIDE
    i = min(int(fx), nx - 2)
    j = min(int(fy), ny - 2)
    k = min(int(fz), nz - 2)
    v = field_values
    return lerp_cell(v[i, j, k], v[i, j, k + 1], v[i, j + 1, k], v[i, j + 1, k + 1],
                     v[i + 1, j, k], v[i + 1, j, k + 1], v[i + 1, j + 1, k],
                     v[i + 1, j + 1, k + 1], fx - i, fy - j, fz - k)


@njit(cache=True, inline="always")
def lerp_cell(c000, c001, c010, c011, c100, c101, c110, c111, tx, ty, tz):
    """Trilinear blend of a grid cell's eight corner values (``cijk`` at offsets i, j, k along
    x, y, z) at the fractions (tx, ty, tz) of the cell: along z, then y, then x."""
    c00 = c000 + (c001 - c000) * tz
    c01 = c010 + (c011 - c010) * tz
    c10 = c100 + (c101 - c100) * tz
    c11 = c110 + (c111 - c110) * tz
    c0 = c00 + (c01 - c00) * ty
    c1 = c10 + (c11 - c10) * ty
    return c0 + (c1 - c0) * tx


@njit(cache=True, inline="always")
def _node(index, values, i, j, k):
    """A kept node's value, or NaN where its block is not kept."""
    b = index[i >> BLOCK_SHIFT, j >> BLOCK_SHIFT, k >> BLOCK_SHIFT]
    if b < 0:
        return np.nan
    return values[b, i & BLOCK_MASK, j & BLOCK_MASK, k & BLOCK_MASK]


@njit(cache=True, inline="always")
def _fine_trilinear(fine_lo, fine_inv_h, fine_index, fine_values, x, y, z):
    """Trilinear interpolation on the kept blocks of a two-level field, a; NaN where the
    point's grid cell has a corner in a block that is not kept (or lies off the grid)."""
    fx = (x - fine_lo[0]) * fine_inv_h
    fy = (y - fine_lo[1]) * fine_inv_h
    fz = (z - fine_lo[2]) * fine_inv_h
    nb = fine_index.shape
    if not (fx >= 0.0 and fy >= 0.0 and fz >= 0.0):
        return np.nan
    i, j, k = int(fx), int(fy), int(fz)
    if (i + 1 >= nb[0] << BLOCK_SHIFT or j + 1 >= nb[1] << BLOCK_SHIFT
            or k + 1 >= nb[2] << BLOCK_SHIFT):
        return np.nan
    tx, ty, tz = fx - i, fy - j, fz - k
    b = fine_index[i >> BLOCK_SHIFT, j >> BLOCK_SHIFT, k >> BLOCK_SHIFT]
    if b < 0:
        return np.nan
    li, lj, lk = i & BLOCK_MASK, j & BLOCK_MASK, k & BLOCK_MASK
    if li < BLOCK_MASK and lj < BLOCK_MASK and lk < BLOCK_MASK:  # the cell in one block
        v = fine_values[b]
        return lerp_cell(v[li, lj, lk], v[li, lj, lk + 1], v[li, lj + 1, lk],
                         v[li, lj + 1, lk + 1], v[li + 1, lj, lk], v[li + 1, lj, lk + 1],
                         v[li + 1, lj + 1, lk], v[li + 1, lj + 1, lk + 1], tx, ty, tz)
    ix, iv = fine_index, fine_values
    return lerp_cell(_node(ix, iv, i, j, k), _node(ix, iv, i, j, k + 1),
                     _node(ix, iv, i, j + 1, k), _node(ix, iv, i, j + 1, k + 1),
                     _node(ix, iv, i + 1, j, k), _node(ix, iv, i + 1, j, k + 1),
                     _node(ix, iv, i + 1, j + 1, k), _node(ix, iv, i + 1, j + 1, k + 1),
                     tx, ty, tz)


@njit(cache=True, inline="always")
def field_value(field_lo, field_inv_h, field_dims, field_values, fine_lo, fine_inv_h,
                fine_index, fine_values, fine_reach, x, y, z):
    """The clearance at (x, y, z), a: a one-level field's :func:`trilinear`; a two-level
    field's fine blocks where they hold the point's cell, else its coarse grid pushed out to
    ±``fine_reach`` (every point off the kept blocks is at least that far from the surface)."""
    if fine_index.shape[0] == 0:
        return trilinear(field_lo, field_inv_h, field_dims, field_values, x, y, z)
    return two_level_value(field_lo, field_inv_h, field_dims, field_values, fine_lo,
                           fine_inv_h, fine_index, fine_values, fine_reach, x, y, z)


@njit(cache=True)
def two_level_value(field_lo, field_inv_h, field_dims, field_values, fine_lo, fine_inv_h,
                    fine_index, fine_values, fine_reach, x, y, z):
    """:func:`field_value` of a two-level field. Called, not inlined: every kernel that tests
    points holds :func:`field_value`, and numba types an inlined body again at each site
    (inlined, this one doubled the first run's compile of a mesh vessel's plan)."""
    v = _fine_trilinear(fine_lo, fine_inv_h, fine_index, fine_values, x, y, z)
    if v == v:  # not NaN
        return v
    c = trilinear(field_lo, field_inv_h, field_dims, field_values, x, y, z)
    if c == OUTSIDE:
        return c
    return max(c, fine_reach) if c > 0.0 else min(c, -fine_reach)
