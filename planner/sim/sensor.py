"""The local voxel sensor and the goal input (docs/method.md §3, SI 3.4).

**Image.** A W × W × W binary image (W = 11) of pixel size U (2.5 a), aligned with the robot's
local frame. Voxel (i, j, k), with i, j, k ∈ {-(W-1)/2 … (W-1)/2}, is centred at

    r + U (i p + j e1 + k e2)

and stored at index ``[i + h, j + h, k + h]`` (h = (W-1)/2): array axis 0 points forward along
p, axis 1 along e1, axis 2 along e2. Which voxels are 1 is the sensor's *rule*:

- ``"cells"`` (the first version, what the shipped policy was trained on): the voxel centre
  lies inside a cell (approximate shape, not inflated) or outside the vessel (wall or beyond
  an end). A face-on cell is only 1.5–2 a thick at its centre against a 2.5 a pixel, so it can
  fall between voxel centres.
- ``"feasible"`` (docs/method.md §3): a robot centred at the voxel centre would not be
  feasible — inside an inflated cell, within 1 a of the wall or beyond it, or within 1 a of
  an end or beyond it. The image shows what blocks the robot's centre.

**Goal input.** A 6-vector: the target offset d = target - r in the local frame,
``(d·p, d·e1, d·e2)``, clipped to the sensor's reach ``U W / 2`` (13.75 a) by shrinking the
vector along its own direction and divided by that reach, so that it lies in the unit ball and
a far target reads as a direction; followed by p itself (world frame), which tells the policy
how its frame is tilted.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from planner.geometry.kernels import PARALLEL_MIN_ROBOTS, feasible, occupied, threads_for
from planner.geometry.world import World
from planner.sim.frame import frame_scalar, to_local


#: The voxel rules of :class:`Sensor` (see the module docstring).
SENSOR_RULES = ("cells", "feasible")
#: The rule the shipped policy was trained with.
DEFAULT_RULE = "cells"


@njit(cache=True, inline="always")
def fill_image(world, ox, oy, oz, px, py, pz, e1x, e1y, e1z, e2x, e2y, e2z, width, pixel,
               out, n, blocked_rule):
    """Voxel image n into out[n]: voxel (i, j, k) centred at o + U((i-h) p + (j-h) e1 +
    (k-h) e2), h = (W-1)/2, in the frame (p, e1, e2) given; ``blocked_rule`` selects the
    "feasible" rule (module docstring). Shared by every frame a policy may use."""
    half = (width - 1) // 2
    for i in range(width):
        a = pixel * (i - half)
        for j in range(width):
            b = pixel * (j - half)
            for k in range(width):
                c = pixel * (k - half)
                x = ox + a * px + b * e1x + c * e2x
                y = oy + a * py + b * e1y + c * e2y
                z = oz + a * pz + b * e1z + c * e2z
                if blocked_rule:
                    out[n, i, j, k] = 0 if feasible(world, x, y, z) else 1
                else:
                    out[n, i, j, k] = 1 if occupied(world, x, y, z) else 0


@njit(cache=True, inline="always")
def _frame(world, pos, ori, width, pixel, out, n, blocked_rule):
    """Sensor image of robot n into out[n], in the authors' frame of its p (e1 horizontal)."""
    px, py, pz = ori[n, 0], ori[n, 1], ori[n, 2]
    e1x, e1y, e2x, e2y, e2z = frame_scalar(px, py, pz)
    fill_image(world, pos[n, 0], pos[n, 1], pos[n, 2], px, py, pz, e1x, e1y, 0.0, e2x, e2y,
               e2z, width, pixel, out, n, blocked_rule)


@njit(cache=True, parallel=True)
def _images(world, pos, ori, width, pixel, out, blocked_rule):
    for n in prange(pos.shape[0]):
        _frame(world, pos, ori, width, pixel, out, n, blocked_rule)


class Sensor:
    """Voxel sensor of width W (odd) and pixel size U (a).

    Parameters
    ----------
    world : World
    width : int
        Voxels along each axis, odd (default 11).
    pixel : float
        Voxel edge, a (default 2.5).
    rule : {'cells', 'feasible'}
        Which voxels are 1 (module docstring); default ``"cells"``, the shipped policy's.
    """

    def __init__(self, world: World, width: int = 11, pixel: float = 2.5,
                 rule: str = DEFAULT_RULE):
        if width < 1 or width % 2 == 0:
            raise ValueError(f"sensor width must be a positive odd number, got {width}")
        if pixel <= 0:
            raise ValueError(f"sensor pixel size must be > 0, got {pixel}")
        if rule not in SENSOR_RULES:
            raise ValueError(f"sensor rule must be one of {', '.join(SENSOR_RULES)}, "
                             f"got {rule!r}")
        self.world = world
        self.width = int(width)
        self.pixel = float(pixel)
        self.rule = rule

    @property
    def reach(self) -> float:
        """Half the sensor's extent, U W / 2, a: the distance the goal input saturates at."""
        return 0.5 * self.width * self.pixel

    def images(self, positions: np.ndarray, directions: np.ndarray,
               world: World | None = None) -> np.ndarray:
        """Sensor frames of N robots.

        Parameters
        ----------
        positions : ndarray, shape (N, 3)
        directions : ndarray, shape (N, 3)
            Unit vectors that define each frame (p, or p_f under flow mapping).
        world : World, optional
            The world to look at, when it is not the one given at construction (moving
            cells: the simulator's snapshot of this step).

        Returns
        -------
        ndarray of uint8, shape (N, W, W, W)
        """
        pos = np.ascontiguousarray(np.asarray(positions, dtype=np.float64).reshape(-1, 3))
        ori = np.ascontiguousarray(np.asarray(directions, dtype=np.float64).reshape(-1, 3))
        out = np.empty((len(pos), self.width, self.width, self.width), dtype=np.uint8)
        with threads_for(len(pos), PARALLEL_MIN_ROBOTS):
            _images((world or self.world).kernel_args(), pos, ori, self.width, self.pixel, out,
                    self.rule == "feasible")
        return out

    def blocked(self, points: np.ndarray) -> np.ndarray:
        """The rule applied to world points (..., 3): what a voxel centred there shows."""
        if self.rule == "feasible":
            return ~self.world.feasible(points)
        return self.world.occupied(points)

    def voxel_centers(self, position: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """World coordinates of one robot's voxel centres, shape (W, W, W, 3)."""
        from planner.sim.frame import local_frame

        p = np.asarray(direction, dtype=float)
        e1, e2 = local_frame(p)
        idx = self.pixel * (np.arange(self.width) - (self.width - 1) // 2)
        i, j, k = np.meshgrid(idx, idx, idx, indexing="ij")
        return position + i[..., None] * p + j[..., None] * e1 + k[..., None] * e2

    def goal_vector(
        self, positions: np.ndarray, directions: np.ndarray, targets: np.ndarray
    ) -> np.ndarray:
        """Goal inputs of N robots, shape (N, 6), float32 (see module docstring)."""
        return goal_vector(positions, directions, targets, self.reach)


def goal_vector(positions, directions, targets, reach: float) -> np.ndarray:
    """The 6-vector goal input: clipped, scaled local target offset, then p. Shape (N, 6)."""
    p = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(targets, dtype=np.float64).reshape(-1, 3) - np.asarray(
        positions, dtype=np.float64
    ).reshape(-1, 3)
    local = to_local(d, p)
    norm = np.linalg.norm(local, axis=1, keepdims=True)
    local *= np.minimum(1.0, reach / np.maximum(norm, 1e-12)) / reach
    return np.concatenate([local, p], axis=1).astype(np.float32)
