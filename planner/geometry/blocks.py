"""Cells made where they are needed: placement per spatial block (docs/method.md §2).

Space is cut into cubic blocks of :data:`BLOCK_EDGE` a, block ``(i, j, k)`` spanning
``BLOCK_EDGE * [i, i+1) × [j, j+1) × [k, k+1)`` from the world origin. A block's cells are
drawn from their own random stream, seeded by ``(rbc.seed, i, j, k)``, and lie wholly inside
the block (every surface point of the approximate shape), so no cell of one block can overlap
a cell of another: a block's cells are the same whichever other blocks were made, or in which
order. Each block is filled to the scene's volume fraction of *its* lumen (the lumen volume
measured on a grid of :data:`VOLUME_STEP` a inside the block), so a corridor of blocks holds
the fraction the scene asks for, and the robot meets exactly the cells that
``microbot scene --box`` reports for the same region.

A vessel at scale (lumen volume above :data:`AT_SCALE_VOLUME`) is placed this way, only in the
blocks the global layer's corridor or window needs (or in every block, for a command that needs
the whole vessel's cells and when they number at most ``MAX_CELLS``); a smaller one keeps the
whole-vessel placement of :mod:`planner.geometry.placement` (its cells, and every figure
measured on them, unchanged).

What the block rule costs: no cell centre lies within a cell's reach (at most 8.4 a at scale
2) of a block face on the block's inside unless the cell is thin across the face, so cells
thin out slightly in a shell along the faces; the fraction per block is still the scene's.
Cells of two blocks never overlap, but may come closer than ``CELL_GAP`` across a face.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from planner.config import RbcSpec
from planner.geometry.block_kernels import accept_candidates, empty_kept
from planner.geometry.placement import (CELL_GAP, KEEP_CLEAR_MARGIN, RIM_PROBE, TEMPLATE,
                                        cell_surfaces, inside_cell, mean_cell_volume,
                                        random_unit_vectors)
from planner.geometry.rbc import (RADIUS_PER_SCALE, RIM_HALF_THICKNESS_PER_SCALE, ROBOT_CLEARANCE,
                                  Cells, bounding_radius, cell_volume, orthonormal_basis)
from planner.geometry.vessel import Vessel

#: Edge of a placement block, a (about eight cell diameters).
BLOCK_EDGE = 64.0
#: Grid step of a block's lumen-volume measure and of its candidate centres, a.
VOLUME_STEP = 2.0
#: Lumen volume above which a vessel is "at scale", a³: cells are made per block where the
#: global layer needs them, and the lattice follows the route (about the 10 M lattice nodes
#: the full lattice handled in seconds and under a gigabyte at h = 1 a).
AT_SCALE_VOLUME = 1.0e7
#: Candidates drawn per batch, and the misses in a row after which a block stops short.
BATCH = 64
MAX_MISSES = 600


def expected_cells(vessel: Vessel, rbc: RbcSpec) -> int:
    """The number of cells the scene's fraction asks for in the whole vessel."""
    return int(round(rbc.volume_fraction * vessel.volume / mean_cell_volume(rbc.scale)))


def whole_vessel_blocks(vessel: Vessel) -> np.ndarray:
    """Every block that meets the vessel's part boxes, (B, 3) int64."""
    return blocks_meeting(np.asarray(vessel.part_boxes(), dtype=float).reshape(-1, 2, 3))


def at_scale(vessel: Vessel, rbc: RbcSpec) -> bool:
    """Whether cells are placed per block (a vessel above :data:`AT_SCALE_VOLUME` whose cells
    are drawn, not listed)."""
    if vessel.is_free or rbc.cells is not None:
        return False
    return bool(vessel.volume > AT_SCALE_VOLUME)


def blocks_meeting(boxes: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """The blocks that meet any of ``boxes`` (K, 2, 3) grown by ``margin`` a: int64 (B, 3),
    unique, in C order."""
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 2, 3)
    first = np.floor((boxes[:, 0] - margin) / BLOCK_EDGE).astype(np.int64)
    last = np.floor((boxes[:, 1] + margin) / BLOCK_EDGE).astype(np.int64)
    out = []
    for f, l in zip(first, last):
        axes = [np.arange(f[d], l[d] + 1) for d in range(3)]
        out.append(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3))
    if not out:
        return np.zeros((0, 3), dtype=np.int64)
    return np.unique(np.concatenate(out), axis=0)


def block_seed(seed: int, block) -> np.random.SeedSequence:
    """The random stream of one block: (rbc.seed, i, j, k), the signed indices folded onto
    the non-negative integers a SeedSequence takes (0, -1, 1, -2, 2 … → 0, 1, 2, 3, 4 …)."""
    folded = [2 * int(b) if b >= 0 else -2 * int(b) - 1 for b in block]
    return np.random.SeedSequence([int(seed), *folded])


@dataclass(frozen=True)
class BlockCells:
    """The cells of some blocks.

    Attributes
    ----------
    cells : Cells
    blocks : ndarray of int64, shape (B, 3)
        The blocks made.
    lumen_volume : float
        Lumen volume of those blocks, a³ (the fraction's denominator).
    """

    cells: Cells
    blocks: np.ndarray
    lumen_volume: float

    @property
    def volume_fraction(self) -> float:
        """Σ V_cell / lumen volume of the blocks made."""
        if self.lumen_volume <= 0 or len(self.cells) == 0:
            return 0.0
        return float(self.cells.volumes.sum() / self.lumen_volume)


def block_cells(vessel: Vessel, rbc: RbcSpec, block,
                keep_clear: Optional[np.ndarray] = None) -> tuple[Cells, float]:
    """Place one block's cells; returns them and the block's lumen volume (a³).

    Candidates are grid points of the block's lumen (step :data:`VOLUME_STEP`) jittered
    within their grid cell, with the scale and axis of :func:`~planner.geometry.placement.
    place_cells`; one is kept when its rim's cylinder lies in the block and its whole surface
    in the vessel, it
    keeps :data:`~planner.geometry.placement.CELL_GAP` from the block's cells so far, and it
    leaves the ``keep_clear`` robot positions (K, 3) free. The block stops within half the
    smallest cell of its target, or after :data:`MAX_MISSES` misses in a row (a sliver of
    lumen too thin for a cell).
    """
    rng = np.random.default_rng(block_seed(rbc.seed, block))
    lo = np.asarray(block, dtype=float) * BLOCK_EDGE
    hi = lo + BLOCK_EDGE
    n = int(BLOCK_EDGE / VOLUME_STEP)
    ticks = (np.arange(n) + 0.5) * VOLUME_STEP
    grid = np.stack(np.meshgrid(ticks, ticks, ticks, indexing="ij"), axis=-1).reshape(-1, 3) + lo
    lumen = grid[vessel.inside(grid)]
    volume = float(len(lumen)) * VOLUME_STEP**3
    lo_s, hi_s = rbc.scale
    target = rbc.volume_fraction * volume
    if len(lumen) == 0 or target < 0.5 * float(cell_volume(lo_s)):
        return Cells.empty(), volume
    clear = None if keep_clear is None else np.asarray(keep_clear, dtype=float).reshape(-1, 3)
    if clear is not None:
        near = np.all((clear > lo - 20.0) & (clear < hi + 20.0), axis=1)
        clear = clear[near] if near.any() else None
    small = 0.5 * float(cell_volume(lo_s))
    # A centre this deep holds the whole cell inside the vessel: the clearance is measured in
    # the z-slice of a curved vessel, whose wall term is section_lipschitz()-Lipschitz.
    deep = float(bounding_radius(hi_s, inflate=0.0)) * (
        vessel.section_lipschitz() if vessel.has_axis else 1.0)
    capacity = int(target / float(cell_volume(lo_s))) + 2
    kept = empty_kept(capacity)
    state = np.zeros(3)  # count, placed volume, misses in a row
    while state[1] < target - small and state[2] < MAX_MISSES and state[0] < capacity:
        s = rng.uniform(lo_s, hi_s, BATCH)
        axis = random_unit_vectors(rng, BATCH)
        c = lumen[rng.integers(0, len(lumen), BATCH)] + rng.uniform(
            -0.5 * VOLUME_STEP, 0.5 * VOLUME_STEP, (BATCH, 3))
        # In the block: the cell lies in the cylinder of its rim (radius 4 s, half-height
        # 1.3 s), whose box along each world axis d reaches 4 s √(1 - n_d²) + 1.3 s |n_d|.
        extent = s[:, None] * (RADIUS_PER_SCALE * np.sqrt(np.maximum(1.0 - axis**2, 0.0))
                               + RIM_HALF_THICKNESS_PER_SCALE * np.abs(axis))
        ok = np.all(c - extent > lo, axis=1) & np.all(c + extent < hi, axis=1)
        # In the vessel: only a centre near the wall needs its surface points tested.
        shallow = np.flatnonzero(ok)
        shallow = shallow[~vessel.inside(c[shallow], clearance=deep)]
        if shallow.size:
            surf = cell_surfaces(c[shallow], axis[shallow], s[shallow])
            # The rim's edges first: a cell that pokes out of the vessel nearly always does
            # so there, and they are an eighth of the points.
            inside = vessel.inside(surf[:, RIM_PROBE]).all(axis=1)
            full = np.flatnonzero(inside)
            inside[full] = vessel.inside(surf[full]).all(axis=1)
            ok[shallow] = inside
        if clear is not None:
            for q in np.flatnonzero(ok):
                ok[q] = not inside_cell(clear, c[q], axis[q], s[q],
                                        ROBOT_CLEARANCE + KEEP_CLEAR_MARGIN).any()
        u, v = orthonormal_basis(axis)
        accept_candidates(TEMPLATE, c, u, v, axis, s, ok, *kept, state, target + small,
                          target - small, MAX_MISSES, CELL_GAP)
    count = int(state[0])
    if count == 0:
        return Cells.empty(), volume
    centers, _, _, axes, scales, _ = kept
    return Cells(centers[:count].copy(), axes[:count].copy(), scales[:count].copy()), volume


def cells_in_blocks(vessel: Vessel, rbc: RbcSpec, blocks: np.ndarray,
                    keep_clear: Optional[np.ndarray] = None,
                    progress: Optional[Callable[[float], None]] = None) -> BlockCells:
    """The cells of every block in ``blocks`` (B, 3), in block order.

    ``progress`` is called with the fraction of blocks made, in [0, 1].
    """
    blocks = np.asarray(blocks, dtype=np.int64).reshape(-1, 3)
    if rbc.volume_fraction <= 0:
        return BlockCells(Cells.empty(), blocks, 0.0)
    parts, volume = [], 0.0
    for b, block in enumerate(blocks):
        cells, v = block_cells(vessel, rbc, block, keep_clear)
        volume += v
        if len(cells):
            parts.append(cells)
        if progress is not None:
            progress((b + 1) / len(blocks))
    return BlockCells(join_cells(parts), blocks, volume)


def join_cells(parts: list) -> Cells:
    """One :class:`Cells` of several, in order (empty for none)."""
    parts = [p for p in parts if len(p)]
    if not parts:
        return Cells.empty()
    return Cells(np.concatenate([p.centers for p in parts]),
                 np.concatenate([p.axes for p in parts]),
                 np.concatenate([p.scales for p in parts]))
