"""Sensor images and goal inputs in a frame the caller gives (docs/method.md §1, §3).

:class:`planner.sim.sensor.Sensor` builds its image in the authors' atan2 frame of the
direction it is handed. A policy trained in another frame (the goal-aligned roll of
:func:`planner.sim.frame.goal_aligned_frame`) needs the same W³ image with axes 1 and 2 along
*its* e1 and e2: voxel (i, j, k) centred at ``r + U (i p + j e1 + k e2)``, index
``[i+h, j+h, k+h]``, 1 where the sensor's rule says so (``"cells"``: inside a non-inflated
cell or outside the vessel; ``"feasible"``: not a feasible robot centre).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from planner.geometry.kernels import PARALLEL_MIN_ROBOTS, threads_for
from planner.geometry.world import World
from planner.sim.frame import frame_components
from planner.sim.sensor import fill_image


@njit(cache=True, parallel=True)
def _framed_images(world, pos, ori, e1, e2, width, pixel, out, blocked_rule):
    for n in prange(pos.shape[0]):
        fill_image(world, pos[n, 0], pos[n, 1], pos[n, 2], ori[n, 0], ori[n, 1], ori[n, 2],
                   e1[n, 0], e1[n, 1], e1[n, 2], e2[n, 0], e2[n, 1], e2[n, 2], width, pixel,
                   out, n, blocked_rule)


def framed_images(world: World, positions: np.ndarray, p: np.ndarray, e1: np.ndarray,
                  e2: np.ndarray, width: int = 11, pixel: float = 2.5,
                  rule: str = "feasible") -> np.ndarray:
    """Sensor images of N robots in the frames (p, e1, e2) given.

    Parameters
    ----------
    world : World
    positions, p, e1, e2 : ndarray, shape (N, 3)
        Centres (a) and the orthonormal frame of each robot.
    width : int
        W, odd.
    pixel : float
        Voxel edge U, a.
    rule : {'cells', 'feasible'}
        Which voxels are 1 (module docstring).

    Returns
    -------
    ndarray of uint8, shape (N, W, W, W)
    """
    def c(x):
        return np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(-1, 3))

    pos = c(positions)
    out = np.empty((len(pos), width, width, width), dtype=np.uint8)
    with threads_for(len(pos), PARALLEL_MIN_ROBOTS):
        _framed_images(world.kernel_args(), pos, c(p), c(e1), c(e2), int(width), float(pixel),
                       out, rule == "feasible")
    return out


def framed_goal_vector(positions: np.ndarray, p: np.ndarray, e1: np.ndarray, e2: np.ndarray,
                       targets: np.ndarray, reach: float) -> np.ndarray:
    """The goal input of docs/method.md §3 in the frames given, shape (N, 6), float32:
    the target offset's components (d·p, d·e1, d·e2) shrunk to at most ``reach`` (a) and
    divided by it, then p (world)."""
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    d = (np.asarray(targets, dtype=np.float64).reshape(-1, 3)
         - np.asarray(positions, dtype=np.float64).reshape(-1, 3))
    local = frame_components(d, p, e1, e2)
    norm = np.linalg.norm(local, axis=1, keepdims=True)
    local *= np.minimum(1.0, reach / np.maximum(norm, 1e-12)) / reach
    return np.concatenate([local, p], axis=1).astype(np.float32)
