"""Cells that move during a run: reading them from the run's record, writing them as
``cells.csv``, picking the ones near the route and turning their centres into tracks.

Lengths in a (the robot radius, 0.5 µm).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

#: Columns of ``cells.csv``: one row per cell per control step (step 0 the start).
CELLS_COLUMNS = ["step", "cell", "x", "y", "z", "nx", "ny", "nz", "scale"]
#: Decimals of the centres and axes in ``cells.csv``: 1e-6 a (0.5 pm), far below any contact
#: tolerance, so a robot position can be checked against the cells of its step.
CELLS_DECIMALS = 6


def record_cells(record, n_cells: Optional[int] = None
                 ) -> Optional[tuple[np.ndarray, np.ndarray]]:
    """The moving cells of a run record, or None when its cells were static.

    Parameters
    ----------
    record : RunRecord
        Its ``cell_centers`` and ``cell_axes`` hold one (M, 3) array per record row when
        cells move, and are empty otherwise.
    n_cells : int, optional
        The world's cell count M, checked when given.

    Returns
    -------
    (centers, axes) : tuple of ndarray, each shape (T, M, 3), or None
        T the record's rows (the rows of ``record.position``); centres in a, unit axes.

    Raises
    ------
    ValueError
        Where the per-row cells do not match the record's rows or the world's cells.
    """
    centers_rows = getattr(record, "cell_centers", None)
    if centers_rows is None or len(centers_rows) == 0:
        return None
    rows = len(record.position)
    centers = np.asarray(centers_rows, dtype=float)
    axes = np.asarray(record.cell_axes, dtype=float)
    m = centers.shape[1] if centers.ndim == 3 else -1
    if centers.shape != (rows, m, 3) or axes.shape != centers.shape or (
            n_cells is not None and m != n_cells):
        raise ValueError(f"the record's moving cells have shapes {centers.shape} (centres) and "
                         f"{axes.shape} (axes), expected ({rows}, "
                         f"{'M' if n_cells is None else n_cells}, 3) each (record rows, cells, 3)")
    return centers, axes


def write_cells(path: str | Path, centers: np.ndarray, axes: np.ndarray,
                scales: np.ndarray) -> None:
    """Write ``cells.csv``: :data:`CELLS_COLUMNS`, rows step by step, cell by cell.

    Parameters
    ----------
    path : str or Path
    centers, axes : ndarray, shape (T, M, 3)
        Cell centres (a) and unit axes at each control step, row 0 the start.
    scales : ndarray, shape (M,)
        The cells' scales s (diameter 8 s), a; the same at every step.
    """
    centers = np.asarray(centers, dtype=float)
    axes = np.asarray(axes, dtype=float)
    scales = np.asarray(scales, dtype=float).reshape(-1)
    n_steps, m = centers.shape[:2]
    f = f"%.{CELLS_DECIMALS}f"
    # One format string per step with the cell index and scale baked in (the step number
    # replaces a NUL placeholder): one C-level % call formats a whole step, ~1 µs a row.
    template = "".join(f"\0,{i},{f},{f},{f},{f},{f},{f},{s:.6g}\n"
                       for i, s in enumerate(scales.tolist()))
    values = np.concatenate([centers, axes], axis=2)  # (T, M, 6)
    with open(path, "w", newline="", encoding="ascii") as fh:
        fh.write(",".join(CELLS_COLUMNS) + "\n")
        if m == 0:
            return
        for k in range(n_steps):
            fh.write(template.replace("\0", str(k)) % tuple(values[k].ravel().tolist()))


def cells_near(centers: np.ndarray, route: np.ndarray, radius: float = 14.0) -> np.ndarray:
    """Indices of the cells whose centre comes within ``radius`` (a) of any route point.

    Parameters
    ----------
    centers : ndarray, shape (M, 3) or (F, M, 3)
        Cell centres, a; with a leading frame axis, a cell is kept if it is near the route
        in any frame.
    route : ndarray, shape (N, 3)
        Points of the route (path and trajectory), a.

    Returns
    -------
    ndarray of int, shape (K,)
    """
    from scipy.spatial import cKDTree

    centers = np.asarray(centers, dtype=float)
    route = np.asarray(route, dtype=float).reshape(-1, 3)
    n_cells = centers.shape[-2] if centers.ndim >= 2 else 0
    if n_cells == 0 or len(route) == 0:
        return np.zeros(0, dtype=int)
    d, _ = cKDTree(route).query(centers.reshape(-1, 3), k=1)
    near = (d.reshape(-1, n_cells) <= radius).any(axis=0)
    return np.nonzero(near)[0]


def sample_rows(n_rows: int, n_samples: int) -> np.ndarray:
    """Up to ``n_samples`` rows spread evenly over 0 … n_rows − 1, both ends kept."""
    if n_rows <= 0:
        return np.zeros(0, dtype=int)
    return np.unique(np.linspace(0, n_rows - 1, max(2, min(n_samples, n_rows)))
                     .round().astype(int))


def track_segments(tracks: np.ndarray, span: float) -> np.ndarray:
    """The line segments of cell tracks, without the jumps of periodic re-entry.

    A cell that leaves the vessel's end and comes back at its start would draw a line along
    the whole vessel; a step longer than half of ``span`` or eight times the median step
    (at least 1 a) is such a jump and is left out.

    Parameters
    ----------
    tracks : ndarray, shape (F, K, 3)
        Centres of K cells at F sampled steps, a.
    span : float
        The vessel's largest extent, a.

    Returns
    -------
    ndarray, shape (S, 2, 3)
        Segments, start and end point, a.
    """
    tracks = np.asarray(tracks, dtype=float)
    if tracks.ndim != 3 or tracks.shape[0] < 2 or tracks.shape[1] == 0:
        return np.zeros((0, 2, 3))
    a, b = tracks[:-1].reshape(-1, 3), tracks[1:].reshape(-1, 3)
    step = np.linalg.norm(b - a, axis=1)
    moved = step[step > 0]
    typical = 8.0 * float(np.median(moved)) if len(moved) else 0.0
    jump = min(0.5 * span, max(typical, 1.0)) if span > 0 else max(typical, 1.0)
    keep = (step > 0) & (step <= jump)
    return np.stack([a[keep], b[keep]], axis=1)
