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
        span = last - first + 1  # bins per axis for each cell
        counts = span.prod(axis=1)
        owner = np.repeat(np.arange(len(cells)), counts)
        # Enumerate each cell's box of bins: a local offset within its span, then global index.
        local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        sy, sz = span[owner, 1], span[owner, 2]
        oi, oj, ok = local // (sy * sz), (local // sz) % sy, local % sz
        gi, gj, gk = first[owner, 0] + oi, first[owner, 1] + oj, first[owner, 2] + ok
        bins = (gi * dims[1] + gj) * dims[2] + gk
        order = np.argsort(bins, kind="stable")
        n_bins = int(dims.prod())
        bin_start = np.zeros(n_bins + 1, dtype=np.int64)
        np.cumsum(np.bincount(bins, minlength=n_bins), out=bin_start[1:])
        return CellGrid(
            lo, float(bin_size), dims, bin_start, owner[order].astype(np.int64), radius
        )
