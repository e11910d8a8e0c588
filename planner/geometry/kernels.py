"""Compiled point tests shared by the simulator, the sensor and the lattice.

These are the hot paths: a control step tests 100 substep positions per robot, a sensor frame
1 331 voxel centres and a lattice millions of grid points. Each test looks only at the cells
registered in the point's bin of a uniform grid (:mod:`planner.geometry.spatial`).

The world is passed to every kernel as one tuple (see :meth:`World.kernel_args`):

    (vessel_params, centers, axes, scales, bound_r2, grid_lo, grid_inv_bin, grid_dims,
     bin_start, bin_items)

with ``vessel_params = [kind, R, L, k1, k2, r0, r1, r_avg]`` (kind 0 free, 1 straight,
2 curved).
"""

from __future__ import annotations

import contextlib
import math

import numba
import numpy as np
from numba import njit, prange

KIND_FREE, KIND_STRAIGHT, KIND_CURVED = 0, 1, 2


@njit(cache=True, inline="always")
def section(vp, z):
    """Axis offset y_c(z) and section radius R_c(z) (x_c is always 0)."""
    kind = int(vp[0])
    if kind == KIND_CURVED:
        return vp[6] * math.cos(vp[3] * z), vp[5] * math.cos(vp[4] * z) + vp[7]
    return 0.0, vp[1]


@njit(cache=True, inline="always")
def inside_vessel(vp, x, y, z, clearance):
    """True when (x, y, z) is inside the vessel with ``clearance`` from the wall and ends."""
    if int(vp[0]) == KIND_FREE:
        return True
    if z < clearance or z > vp[2] - clearance:
        return False
    yc, radius = section(vp, z)
    limit = radius - clearance
    if limit < 0.0:
        return False
    dy = y - yc
    return x * x + dy * dy <= limit * limit


@njit(cache=True, inline="always")
def in_cells(world, x, y, z, inflate):
    """True when (x, y, z) lies in a cell; ``inflate`` tests a robot centre (collision)."""
    centers, axes, scales, bound_r2 = world[1], world[2], world[3], world[4]
    lo, inv_bin, dims, start, items = world[5], world[6], world[7], world[8], world[9]
    if scales.shape[0] == 0:
        return False
    i = int(math.floor((x - lo[0]) * inv_bin))
    j = int(math.floor((y - lo[1]) * inv_bin))
    k = int(math.floor((z - lo[2]) * inv_bin))
    if i < 0 or j < 0 or k < 0 or i >= dims[0] or j >= dims[1] or k >= dims[2]:
        return False
    b = (i * dims[1] + j) * dims[2] + k
    for q in range(start[b], start[b + 1]):
        c = items[q]
        rx = x - centers[c, 0]
        ry = y - centers[c, 1]
        rz = z - centers[c, 2]
        d2 = rx * rx + ry * ry + rz * rz
        if d2 > bound_r2[c]:
            continue
        h = rx * axes[c, 0] + ry * axes[c, 1] + rz * axes[c, 2]
        s = scales[c]
        rho2 = max(d2 - h * h, 0.0)
        # Cheap rejects before the square root: too far from the axis or above the rim.
        if inflate:
            r_max = 4.0 * s + 1.0
            if rho2 >= r_max * r_max or abs(h) >= 0.5 * s + 0.2 * r_max + 1.0:
                continue
            if abs(h) < 0.5 * s + 0.2 * math.sqrt(rho2) + 1.0:
                return True
        else:
            r_max = 4.0 * s
            if rho2 > r_max * r_max or abs(h) > 1.3 * s:
                continue
            if abs(h) <= 0.5 * s + 0.2 * math.sqrt(rho2):
                return True
    return False


@njit(cache=True, inline="always")
def feasible(world, x, y, z):
    """True when a robot centre at (x, y, z) keeps 1 a from the wall, the ends and every cell."""
    return inside_vessel(world[0], x, y, z, 1.0) and not in_cells(world, x, y, z, True)


@njit(cache=True, inline="always")
def occupied(world, x, y, z):
    """What the sensor sees: True inside a cell (exact approximate shape) or outside the vessel."""
    return (not inside_vessel(world[0], x, y, z, 0.0)) or in_cells(world, x, y, z, False)


#: Below this many points a kernel runs on the calling thread alone: waking the pool costs
#: more than it saves, and far more when other processes hold the cores.
PARALLEL_MIN_POINTS = 20_000
#: The same threshold for per-robot kernels (a control step or a sensor frame per robot).
PARALLEL_MIN_ROBOTS = 16


@contextlib.contextmanager
def threads_for(work: int, threshold: int = PARALLEL_MIN_POINTS):
    """Run the parallel kernels inside on one thread when ``work`` is small.

    The kernels are all compiled with ``parallel=True``: numba's parallel loops run faster
    than its plain ones even on one thread (measured ~3x here), so small calls keep that code
    and only drop the thread pool.
    """
    if work >= threshold:
        yield
        return
    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(previous)


@njit(cache=True, parallel=True)
def _feasible_points(world, points, out):
    for p in prange(points.shape[0]):
        out[p] = feasible(world, points[p, 0], points[p, 1], points[p, 2])


@njit(cache=True, parallel=True)
def _occupied_points(world, points, out):
    for p in prange(points.shape[0]):
        out[p] = occupied(world, points[p, 0], points[p, 1], points[p, 2])


@njit(cache=True, parallel=True)
def _in_cells_points(world, points, inflate, out):
    for p in prange(points.shape[0]):
        out[p] = in_cells(world, points[p, 0], points[p, 1], points[p, 2], inflate)


def feasible_points(world, points):
    """Feasibility of many robot centres. points (P, 3) -> bool (P,)."""
    out = np.empty(points.shape[0], dtype=np.bool_)
    with threads_for(len(points)):
        _feasible_points(world, points, out)
    return out


def occupied_points(world, points):
    """Sensor occupancy of many points. points (P, 3) -> bool (P,)."""
    out = np.empty(points.shape[0], dtype=np.bool_)
    with threads_for(len(points)):
        _occupied_points(world, points, out)
    return out


def in_cells_points(world, points, inflate):
    """Cell membership of many points (cells only, vessel ignored). (P, 3) -> bool (P,)."""
    out = np.empty(points.shape[0], dtype=np.bool_)
    with threads_for(len(points)):
        _in_cells_points(world, points, inflate, out)
    return out


@njit(cache=True, parallel=True)
def feasible_grid(world, lo, spacing, shape):
    """Feasibility of every node of a regular grid, as a bool array of ``shape``.

    Node (i, j, k) sits at ``lo + spacing * (i, j, k)``; evaluating in place avoids
    materialising millions of coordinates.
    """
    out = np.empty((shape[0], shape[1], shape[2]), dtype=np.bool_)
    for i in prange(shape[0]):
        x = lo[0] + spacing * i
        for j in range(shape[1]):
            y = lo[1] + spacing * j
            for k in range(shape[2]):
                out[i, j, k] = feasible(world, x, y, lo[2] + spacing * k)
    return out
