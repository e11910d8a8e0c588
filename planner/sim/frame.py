"""The robot's local frame (docs/method.md §1).

From the propulsion direction p (unit):

    φ  = atan2(p_y, p_x)
    e1 = (-sin φ, cos φ, 0)          horizontal, a quarter turn left of p's heading
    e2 = p × e1                      completes the right-handed frame (p, e1, e2)

The frame is singular at p = ±z, where p has no heading. There atan2(0, 0) = 0 is used, so
e1 = (0, 1, 0) and e2 = p × e1 = (∓1, 0, 0): the frame stays orthonormal and right-handed and
is the limit of approaching the pole along the x-z plane from +x.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def local_frame(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frame vectors e1, e2 for unit directions p.

    Parameters
    ----------
    p : ndarray, shape (..., 3)
        Unit propulsion directions.

    Returns
    -------
    e1, e2 : ndarray, shape (..., 3)
    """
    p = np.asarray(p, dtype=float)
    phi = np.arctan2(p[..., 1], p[..., 0])
    e1 = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], axis=-1)
    e2 = np.cross(p, e1)
    return e1, e2


def to_local(vectors: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Components (v·p, v·e1, v·e2) of world vectors in the local frame of p, shape (..., 3)."""
    e1, e2 = local_frame(p)
    v = np.asarray(vectors, dtype=float)
    return np.stack(
        [(v * p).sum(axis=-1), (v * e1).sum(axis=-1), (v * e2).sum(axis=-1)], axis=-1
    )


@njit(cache=True, inline="always")
def frame_scalar(px, py, pz):
    """Compiled twin of :func:`local_frame` for one direction: (e1x, e1y, e2x, e2y, e2z)."""
    phi = math.atan2(py, px)
    e1x, e1y = -math.sin(phi), math.cos(phi)
    # e2 = p × e1 with e1z = 0
    return e1x, e1y, -pz * e1y, pz * e1x, px * e1y - py * e1x
