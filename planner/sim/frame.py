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


#: The frames a policy may be trained in (docs/method.md §1): the authors' atan2 frame, or the
#: goal-aligned roll.
FRAMES = ("authors", "goal-aligned")

#: Within this angle of p (rad, 2°) the target offset no longer fixes the roll: the previous
#: step's e1 is carried over instead.
ALIGN_CONE = math.radians(2.0)

#: The first step's fallback when no previous e1 exists: x, or y where p is too close to x.
_FALLBACK = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _perpendicular(v: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The part of v perpendicular to p and its length, shapes (N, 3) and (N,)."""
    perp = v - (v * p).sum(axis=1, keepdims=True) * p
    return perp, np.linalg.norm(perp, axis=1)


def goal_aligned_frame(p: np.ndarray, offset: np.ndarray,
                       previous_e1: np.ndarray | None = None,
                       cone: float = ALIGN_CONE) -> tuple[np.ndarray, np.ndarray]:
    """The goal-aligned frame (docs/method.md §1): defined for every p, continuous in time.

    e1 points along the part of the target offset perpendicular to p, so the goal has no e2
    component. When the target lies within ``cone`` of p (or behind it, within ``cone`` of
    -p) that part is too short to fix the roll, and the previous step's e1, re-orthogonalised
    to the new p, is used instead; on a robot's first step (no previous e1, or one parallel
    to p) the fixed choice x ⊥ p (y ⊥ p when p is within 45° of ±x) is used. e2 = p × e1.

    Parameters
    ----------
    p : ndarray, shape (N, 3)
        Unit directions the frame is built on (p, or p_f under the flow mapping).
    offset : ndarray, shape (N, 3)
        Target − position, a.
    previous_e1 : ndarray, shape (N, 3), optional
        Each robot's e1 of the previous control step; rows of zeros (or None) mean none.
    cone : float
        Half-angle around ±p within which the roll is carried over, rad.

    Returns
    -------
    e1, e2 : ndarray, shape (N, 3)
        Unit vectors, (p, e1, e2) right-handed and orthonormal.
    """
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(offset, dtype=np.float64).reshape(-1, 3)
    perp, size = _perpendicular(d, p)
    along = np.abs((d * p).sum(axis=1))
    aligned = size > np.tan(cone) * along  # the offset fixes the roll (also |d| = 0 → False)
    aligned &= size > 1e-12
    e1 = np.empty_like(p)
    e1[aligned] = perp[aligned] / size[aligned, None]
    rest = ~aligned
    if rest.any():
        pr = p[rest]
        prev = (np.zeros_like(pr) if previous_e1 is None
                else np.asarray(previous_e1, dtype=np.float64).reshape(-1, 3)[rest])
        carried, csize = _perpendicular(prev, pr)
        # Fixed first-step choice: x ⊥ p, or y ⊥ p where p is near ±x (never singular).
        near_x = np.abs(pr[:, 0]) > math.sqrt(0.5)
        fixed, fsize = _perpendicular(_FALLBACK[near_x.astype(int)], pr)
        use = csize > 1e-6
        e1[rest] = np.where(use[:, None], carried / np.where(use, csize, 1.0)[:, None],
                            fixed / fsize[:, None])
    return e1, np.cross(p, e1)


def frame_components(vectors: np.ndarray, p: np.ndarray, e1: np.ndarray,
                     e2: np.ndarray) -> np.ndarray:
    """Components (v·p, v·e1, v·e2) of world vectors (N, 3) in a given frame, shape (N, 3)."""
    v = np.asarray(vectors, dtype=float).reshape(-1, 3)
    return np.stack([(v * p).sum(axis=1), (v * e1).sum(axis=1), (v * e2).sum(axis=1)], axis=1)
