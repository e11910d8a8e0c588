"""A uniform bin grid over the cells, so that a point test only looks at nearby cells.

Each cell is registered in every bin that its inflated bounding sphere's box (grown by an
optional ``margin``) touches; the registrations are stored in CSR form (``bin_start``,
``bin_items``). With bins of 4 a and cells ~16 a across, a point in a 10 % suspension is tested
against two or three cells. The world's point tests use ``margin = 0``; the clearance bound of
:mod:`planner.global_planner.visibility` registers each cell wherever it comes within its cap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from planner.geometry.kernels import CellBins
from planner.geometry.rbc import ROBOT_CLEARANCE, Cells, bounding_radius

#: Edge of a cubic bin, a.
BIN_SIZE = 4.0


@dataclass(frozen=True)
class CellGrid:
    """CSR bin grid over cells.

    Attributes
    ----------
    lo : ndarray, shape (3,)
        Corner of bin (0, 0, 0), a.
    bin_size : float
        Edge of a cubic bin, a.
    dims : ndarray of int64, shape (3,)
        Bins along x, y, z.
    bin_start : ndarray of int64, shape (nbins + 1,)
        Bin b holds ``bin_items[bin_start[b]:bin_start[b + 1]]``.
    bin_items : ndarray of int64
        Cell indices.
    bound_radius : ndarray, shape (M,)
        Radius of each cell's inflated bounding sphere (robot centres), a.
    """

    lo: np.ndarray
    bin_size: float
    dims: np.ndarray
    bin_start: np.ndarray
    bin_items: np.ndarray
    bound_radius: np.ndarray

    @property
    def bound_r2(self) -> np.ndarray:
        """Squared :attr:`bound_radius`, a², shape (M,)."""
        return self.bound_radius**2

    def kernel_bins(self) -> CellBins:
        """The grid as the compiled kernels read it."""
        return CellBins(
            bin_lo=np.ascontiguousarray(self.lo, dtype=np.float64),
            inv_bin=float(1.0 / self.bin_size),
            bin_dims=np.ascontiguousarray(self.dims, dtype=np.int64),
            bin_start=self.bin_start,
            bin_items=self.bin_items,
        )

    @staticmethod
    def build(cells: Cells, bin_size: float = BIN_SIZE, margin: float = 0.0) -> "CellGrid":
        """Register each cell in every bin within ``margin`` (a) of its inflated bounding
        sphere's box."""
        if len(cells) == 0:
            return CellGrid(
                np.zeros(3), bin_size, np.ones(3, dtype=np.int64),
                np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0),
            )
        radius = bounding_radius(cells.scales, inflate=ROBOT_CLEARANCE)
        reach = radius + margin
        box_lo = cells.centers - reach[:, None]
        box_hi = cells.centers + reach[:, None]
        lo = box_lo.min(axis=0) - 1e-6
        dims = np.floor((box_hi.max(axis=0) - lo) / bin_size).astype(np.int64) + 1
        first = np.floor((box_lo - lo) / bin_size).astype(np.int64)
        last = np.floor((box_hi - lo) / bin_size).astype(np.int64)
        bin_start, bin_items = _register(first, last, dims)
        return CellGrid(lo, float(bin_size), dims, bin_start, bin_items, radius)


@njit(cache=True)
def _register(first, last, dims):
    """CSR of the bins: cell i in every bin of the box first[i] … last[i] (M, 3), by a
    counting sort (cells in increasing order within a bin). Moving cells rebuild this every
    control step: ~0.8 ms for 720 cells, against ~7.7 ms by argsort."""
    n_bins = dims[0] * dims[1] * dims[2]
    bin_start = np.zeros(n_bins + 1, dtype=np.int64)
    for i in range(first.shape[0]):
        for gi in range(first[i, 0], last[i, 0] + 1):
            for gj in range(first[i, 1], last[i, 1] + 1):
                row = (gi * dims[1] + gj) * dims[2]
                for gk in range(first[i, 2], last[i, 2] + 1):
                    bin_start[row + gk + 1] += 1
    for b in range(n_bins):
        bin_start[b + 1] += bin_start[b]
    fill = bin_start[:-1].copy()
    items = np.empty(bin_start[n_bins], dtype=np.int64)
    for i in range(first.shape[0]):
        for gi in range(first[i, 0], last[i, 0] + 1):
            for gj in range(first[i, 1], last[i, 1] + 1):
                row = (gi * dims[1] + gj) * dims[2]
                for gk in range(first[i, 2], last[i, 2] + 1):
                    items[fill[row + gk]] = i
                    fill[row + gk] += 1
    return bin_start, items
