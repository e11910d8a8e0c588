"""The uniform bin grids the compiled point tests look things up in (cells, network
segments): which bin holds a point. Lengths in a."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def grid_bin(lo, inv_bin, dims, x, y, z):
    """Index of the bin holding (x, y, z), or -1 outside the grid.

    Bin (i, j, k) covers ``lo + (i, j, k) / inv_bin`` onward; its index is
    ``(i dims[1] + j) dims[2] + k``. ``lo`` (3,) a, ``inv_bin`` 1/a, ``dims`` (3,) int64.
    """
    i = int(math.floor((x - lo[0]) * inv_bin))
    j = int(math.floor((y - lo[1]) * inv_bin))
    k = int(math.floor((z - lo[2]) * inv_bin))
    if i < 0 or j < 0 or k < 0 or i >= dims[0] or j >= dims[1] or k >= dims[2]:
        return -1
    return (i * dims[1] + j) * dims[2] + k
