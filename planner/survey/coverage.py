"""Coverage: which lattice nodes came inside the sensor frames the robot took.

Every recorded control step's sensor frame (robot centre r, frame of the direction p — of p_f
under flow, as the policy sees it) is the oriented cube ``|(x - r)·p|, |(x - r)·e1|,
|(x - r)·e2| <= reach``. A compiled kernel marks, per frame, only the nodes of the cube's
bounding box, solving each grid line's overlap with the cube analytically.

Units: lengths a.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
from numba import njit

from planner.local.controllers import effective_direction
from planner.sim.frame import local_frame


@njit(cache=True)
def _mark_frames(index, lo, h, pos, axes, half, seen, new):
    """Mark the nodes inside each oriented cube; ``new[s]`` counts the first-time marks.

    index : (nx, ny, nz) int32 node id per grid point (-1: none); lo : (3,) grid origin, a;
    h : grid spacing, a; pos : (S, 3) frame centres, a; axes : (S, 3, 3) rows p, e1, e2;
    half : the cube's half side, a; seen : (N,) bool, updated in place; new : (S,) int64.
    """
    nx, ny, nz = index.shape
    eps = 1e-9
    for s in range(pos.shape[0]):
        r0, r1, r2 = pos[s, 0], pos[s, 1], pos[s, 2]
        ext = np.zeros(3)
        for a in range(3):
            for b in range(3):
                ext[b] += half * abs(axes[s, a, b])
        i0 = max(0, int(math.ceil((r0 - ext[0] - lo[0]) / h - eps)))
        i1 = min(nx - 1, int(math.floor((r0 + ext[0] - lo[0]) / h + eps)))
        j0 = max(0, int(math.ceil((r1 - ext[1] - lo[1]) / h - eps)))
        j1 = min(ny - 1, int(math.floor((r1 + ext[1] - lo[1]) / h + eps)))
        count = 0
        for i in range(i0, i1 + 1):
            x = lo[0] + h * i - r0
            for j in range(j0, j1 + 1):
                y = lo[1] + h * j - r1
                # Along this grid line the offset is (x, y, t): each slab |offset·a| <= half
                # bounds t to an interval (or excludes the line when a has no z part).
                tlo, thi = -1e300, 1e300
                empty = False
                for a in range(3):
                    c = x * axes[s, a, 0] + y * axes[s, a, 1]
                    az = axes[s, a, 2]
                    if abs(az) < 1e-12:
                        if abs(c) > half + eps:
                            empty = True
                            break
                        continue
                    u = (-half - c) / az
                    v = (half - c) / az
                    if u > v:
                        u, v = v, u
                    tlo = max(tlo, u)
                    thi = min(thi, v)
                if empty or tlo > thi + eps:
                    continue
                k0 = max(0, int(math.ceil((tlo + r2 - lo[2]) / h - eps)))
                k1 = min(nz - 1, int(math.floor((thi + r2 - lo[2]) / h + eps)))
                for k in range(k0, k1 + 1):
                    n = index[i, j, k]
                    if n >= 0 and not seen[n]:
                        seen[n] = True
                        count += 1
        new[s] = count


def frame_axes(directions: np.ndarray) -> np.ndarray:
    """Rows (p, e1, e2) of the sensor frame of each direction, shape (S, 3, 3).

    ``directions`` (S, 3) need not be unit vectors.
    """
    p = np.asarray(directions, dtype=float).reshape(-1, 3)
    p = p / np.linalg.norm(p, axis=1, keepdims=True)
    e1, e2 = local_frame(p)
    return np.ascontiguousarray(np.stack([p, e1, e2], axis=1))


def sensor_coverage(lattice, positions: np.ndarray, directions: np.ndarray,
                    reach: float = 13.75, seen: Optional[np.ndarray] = None):
    """Which lattice nodes fell inside the sensor frames taken at ``positions``.

    Parameters
    ----------
    lattice : Lattice
    positions : ndarray, shape (S, 3)
        Robot centres at the frames, a.
    directions : ndarray, shape (S, 3)
        The directions that define each frame (p, or p_f under flow).
    reach : float
        Half extent of the frame's cube, a (U W / 2).
    seen : ndarray of bool, shape (N,), optional
        Marks to extend (in place); default none.

    Returns
    -------
    seen : ndarray of bool, shape (N,)
        Node n came inside at least one frame.
    new : ndarray of int64, shape (S,)
        Nodes each frame saw for the first time (its cumulative sum over ``lattice.nodes`` is
        the coverage against time).
    """
    pos = np.ascontiguousarray(np.asarray(positions, dtype=np.float64).reshape(-1, 3))
    axes = frame_axes(directions) if len(pos) else np.zeros((0, 3, 3))
    if seen is None:
        seen = np.zeros(lattice.nodes, dtype=np.bool_)
    new = np.zeros(len(pos), dtype=np.int64)
    _mark_frames(lattice.index, np.asarray(lattice.lo, dtype=np.float64),
                 float(lattice.spacing), pos, axes, float(reach), seen, new)
    return seen, new


def frame_directions(orientations: np.ndarray, flow_velocities: Optional[np.ndarray] = None,
                     v_sp: float = 1.0) -> np.ndarray:
    """The directions that define the sensor frames, shape (S, 3).

    Parameters
    ----------
    orientations : ndarray, shape (S, 3)
        The robot's heading p at each frame.
    flow_velocities : ndarray, shape (S, 3), optional
        The flow at the robot's centre, a/τ; under flow the frame follows p_f, the direction
        the policy sees (:func:`~planner.local.controllers.effective_direction`).
    v_sp : float
        Self-propulsion speed, a/τ (only with ``flow_velocities``).
    """
    if flow_velocities is None:
        return orientations
    directions, _ = effective_direction(orientations, flow_velocities, v_sp)
    return directions
