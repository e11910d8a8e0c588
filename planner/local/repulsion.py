"""The repulsive field of the potential law, per voxel of the sensor image.

The potential law of :mod:`planner.local.stages` (the ``potential`` controller's, and the base
of the shipped policy) reads this table: for every voxel of a W³ image, the push it gives when
occupied (docs/method.md §8),

    push_v = −(1/ρ_v − 1/ρ_0) / ρ_v² · v̂      (ρ_v = |v| < ρ_0, v ahead: v·p ≥ 0)

with its component along p dropped, so the image times the table is the field's sideways
push. The table depends only on |v| and v·p, so it is the same in any frame that rolls about p.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PotentialGains:
    """Parameters of the repulsive field (tuned once on the training vessels, docs/method.md §8:
    ``benchmarks/tune_potential.py``)."""

    k_rep: float = 16.0
    """Repulsion gain, a (the field's strength relative to the unit attraction)."""
    range_a: float = 6.5
    """ρ_0: occupied voxels farther than this from the robot centre do not repel, a."""

    def __post_init__(self):
        if not (self.k_rep >= 0 and self.range_a > 0):
            raise ValueError(f"potential gains: need k_rep >= 0 and range_a > 0 (got "
                             f"k_rep={self.k_rep}, range_a={self.range_a})")


def voxel_offsets(width: int, pixel: float) -> np.ndarray:
    """Offsets v of the voxel centres from the robot, (W, W, W, 3), a, in the image's frame
    (axis 0 along p)."""
    half = (width - 1) // 2
    idx = pixel * (np.arange(width) - half)
    return np.stack(np.meshgrid(idx, idx, idx, indexing="ij"), axis=-1)


def push_table(width: int, pixel: float, gains: PotentialGains) -> np.ndarray:
    """The sideways push of each voxel when occupied, k_rep included, shape (W³, 3).

    Parameters
    ----------
    width : int
        W, odd.
    pixel : float
        Voxel edge, a.
    gains : PotentialGains
    """
    grid = voxel_offsets(width, pixel)
    rho = np.linalg.norm(grid, axis=-1)
    live = (grid[..., 0] >= 0) & (rho > 0) & (rho < gains.range_a)
    weight = np.zeros_like(rho)
    weight[live] = (1.0 / rho[live] - 1.0 / gains.range_a) / rho[live] ** 2
    unit = grid / np.maximum(rho, 1e-12)[..., None]
    push = -(weight[..., None] * unit)
    push[..., 0] = 0.0  # a robot that cannot slow down gains nothing from a push back
    return gains.k_rep * push.reshape(-1, 3)
