"""Random sequential placement of non-overlapping cells to a volume fraction.

The method is docs/method.md §2. Candidates (scale ``s ~ U[lo, hi]``, a uniformly random axis,
a centre uniform in the vessel's box for straight and curved vessels, in the lumen itself for
networks and meshes, :meth:`Vessel.sample_lumen`) are drawn in batches (near the target,
scales are capped so a cell cannot overshoot it); a candidate is kept when its whole surface
lies inside the vessel, it keeps a small gap from every cell kept so far, it leaves the
``keep_clear`` robot positions free, and it does not push the volume fraction past the
target's upper tolerance. Placement
stops once ``Σ V_cell / V_vessel`` is within ±0.5 percentage points of the target.

The result depends only on the vessel and the ``rbc`` block (seed included), so the same
scene file always yields the same cells.

A scene that lists its cells (``rbc.cells`` / ``rbc.file``, docs/method.md §2 "Explicit
cells") places nothing: :func:`listed_cells` takes them as given, in any vessel kind, after
checking that each centre lies inside the vessel. Listed cells may touch or overlap and may
cover the start or the target (the user placed them).
"""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from planner.config import CellSpec, RbcSpec
from planner.errors import PlacementError, SceneError
from planner.geometry.rbc import (
    ROBOT_CLEARANCE,
    SHAPE_VOLUME,
    Cells,
    bounding_radius,
    cell_volume,
    inside_shape,
    orthonormal_basis,
    surface_template,
)
from planner.geometry.vessel import Vessel

#: Minimum surface gap between two cells, a: keeps cells from touching.
CELL_GAP = 0.3
#: Half-width of the accepted volume-fraction window (0.5 percentage points).
FRACTION_TOLERANCE = 0.005
#: Most cells a scene may ask for: beyond this placement would take minutes and the lattice
#: of such a vessel would not fit in memory anyway.
MAX_CELLS = 50_000
#: Extra margin around each keep-clear robot position beyond the inflated shape, a.
KEEP_CLEAR_MARGIN = 1.0

_TEMPLATE = surface_template(n_angle=64, n_radial=12, n_height=5)


def random_unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    """n directions uniform on the sphere, shape (n, 3)."""
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _surface_points(centers, axes, scales) -> np.ndarray:
    """Template surface points placed on each cell, shape (M, K, 3)."""
    u, v = orthonormal_basis(axes)
    rot = np.stack([u, v, axes], axis=2)  # (M, 3, 3), columns are the cell frame
    # A batched matmul, not einsum: the same (M, K, 3) products, ~5x faster (einsum runs its
    # own unoptimised loop here; it was a third of a placement's time).
    return np.matmul(_TEMPLATE, rot.transpose(0, 2, 1)) * scales[:, None, None] + centers[:, None]


def _inside_shape(points, center, axis, scale, margin) -> np.ndarray:
    """Points (..., 3) strictly inside one cell's approximate shape grown by ``margin`` (a)."""
    rel = points - center
    h = rel @ axis
    rho = np.sqrt(np.maximum((rel * rel).sum(axis=-1) - h * h, 0.0))
    return inside_shape(rho, h, scale, margin, strict=True)


def place_cells(
    vessel: Vessel,
    rbc: RbcSpec,
    keep_clear: Optional[np.ndarray] = None,
    progress: Optional[Callable[[float], None]] = None,
    batch: int = 128,
) -> Cells:
    """Place cells in ``vessel`` to ``rbc.volume_fraction`` (reproducible from ``rbc.seed``).

    Parameters
    ----------
    vessel : Vessel
    rbc : RbcSpec
    keep_clear : ndarray, shape (K, 3), optional
        Robot positions no inflated cell may cover (with a further 1 a margin).
    progress : callable, optional
        Called with the fraction of the target volume placed so far, in [0, 1].

    Raises
    ------
    PlacementError
        When the fraction cannot be reached; the message says what was reached.
    SceneError
        When a listed cell's centre lies outside the vessel.
    """
    if rbc.cells is not None:
        return listed_cells(vessel, rbc.cells)
    if vessel.is_free or rbc.volume_fraction <= 0:
        return Cells.empty()
    rng = np.random.default_rng(rbc.seed)
    volume = vessel.volume
    target = rbc.volume_fraction * volume
    tol = FRACTION_TOLERANCE * volume
    lo_s, hi_s = rbc.scale
    box_lo, box_hi = vessel.bounds()
    clear = None if keep_clear is None else np.asarray(keep_clear, dtype=float).reshape(-1, 3)

    mean_volume = float(cell_volume(np.linspace(lo_s, hi_s, 101)).mean())
    if target / mean_volume > MAX_CELLS:
        raise PlacementError(
            f"rbc.volume_fraction: this vessel would need ~{target / mean_volume:,.0f} cells, "
            f"more than the {MAX_CELLS:,} microbot places; use a smaller vessel or fraction"
        )
    capacity = int(target / cell_volume(lo_s) + 16)
    centers = np.empty((capacity, 3))
    axes = np.empty((capacity, 3))
    scales = np.empty(capacity)
    bound = np.empty(capacity)
    count = 0
    placed = 0.0
    misses = 0
    max_misses = 4000 + int(20 * target / mean_volume)
    # Aim at the target itself, not the bottom of the window: stop within half the smallest
    # cell's volume of it (never looser than the tolerance).
    enough = target - min(tol, 0.5 * float(cell_volume(lo_s)))

    backtracks = 0
    # Each kept cell's surface points (K, 3), for the overlap tests of later candidates:
    # computed once (26 KB a cell) instead of again for every neighbouring candidate.
    surfaces: list = []
    while placed < enough:
        # Near the end, a full-size cell would overshoot the window: draw smaller ones, and if
        # even the smallest would, take the last cell back (small vessels, where one cell is
        # a percent or two of the volume, otherwise get stuck just below the window).
        s_cap = ((target + tol - placed) / SHAPE_VOLUME) ** (1.0 / 3.0)
        if s_cap < lo_s:
            if count == 0 or backtracks > 100 + 50 * count:
                break
            count -= 1
            placed -= float(cell_volume(scales[count]))
            backtracks += 1
            continue
        s = rng.uniform(lo_s, min(hi_s, s_cap), batch)
        n = random_unit_vectors(rng, batch)
        if vessel.has_axis:
            c = rng.uniform(box_lo, box_hi, (batch, 3))
        else:  # a network or mesh can fill a small part of its box: draw in the lumen
            c = vessel.sample_lumen(rng, batch)
        v = cell_volume(s)
        ok = vessel.inside(c)
        surf = _surface_points(c[ok], n[ok], s[ok])
        row = np.cumsum(ok) - 1  # candidate q's row of surf
        inside = np.zeros(batch, dtype=bool)
        inside[ok] = vessel.inside(surf).all(axis=1)
        for q in range(batch):
            if not inside[q] or placed + v[q] > target + tol:
                misses += 1
                continue
            if clear is not None and _inside_shape(
                clear, c[q], n[q], s[q], ROBOT_CLEARANCE + KEEP_CLEAR_MARGIN
            ).any():
                misses += 1
                continue
            b = bounding_radius(s[q], inflate=0.0)
            if count:
                d = np.linalg.norm(centers[:count] - c[q], axis=1)
                near = np.nonzero(d < bound[:count] + b + CELL_GAP)[0]
            else:
                near = np.zeros(0, dtype=int)
            if near.size and _overlaps(surf[row[q]], c[q], n[q], s[q],
                                       np.stack([surfaces[j] for j in near]), centers[near],
                                       axes[near], scales[near]):
                misses += 1
                continue
            centers[count], axes[count], scales[count], bound[count] = c[q], n[q], s[q], b
            del surfaces[count:]  # cells taken back
            surfaces.append(surf[row[q]].copy())
            count += 1
            placed += v[q]
            misses = 0
            if progress is not None:
                progress(min(1.0, placed / target))
            if placed >= enough or count == capacity:
                break
        if misses > max_misses or backtracks > 100 + 50 * count:
            reached = placed / volume
            raise PlacementError(
                f"rbc.volume_fraction: could place only {count} cells, reaching "
                f"{100 * reached:.2f} % of the vessel volume instead of "
                f"{100 * rbc.volume_fraction:.2f} % ± 0.5; lower the fraction or the cell scale"
            )
    if placed < enough:
        raise PlacementError(
            f"rbc.volume_fraction: no combination of cells with scale in [{lo_s:g}, {hi_s:g}] "
            f"lands within ± 0.5 points of {100 * rbc.volume_fraction:.2f} % in this vessel; "
            f"reached {100 * placed / volume:.2f} %"
        )
    return Cells(centers[:count].copy(), axes[:count].copy(), scales[:count].copy())


def listed_cells(vessel: Vessel, cells: tuple[CellSpec, ...]) -> Cells:
    """The cells a scene lists, as :class:`Cells` (axes already unit, see planner.config).

    Raises
    ------
    SceneError
        Naming the first cell whose centre lies outside the vessel, e.g.
        ``rbc.cells[3].center: (0, 0, 600) lies outside the vessel``.
    """
    if not cells:
        return Cells.empty()
    centers = np.array([c.center for c in cells], dtype=float).reshape(-1, 3)
    axes = np.array([c.axis for c in cells], dtype=float).reshape(-1, 3)
    scales = np.array([c.scale for c in cells], dtype=float)
    outside = np.flatnonzero(~vessel.inside(centers))
    if outside.size:
        i = int(outside[0])
        where = ", ".join(f"{v:g}" for v in centers[i])
        raise SceneError(f"rbc.cells[{i}].center: ({where}) lies outside the vessel")
    return Cells(centers, axes, scales)


def _overlaps(mine, center, axis, scale, theirs, centers, axes, scales) -> bool:
    """Whether a candidate cell comes within CELL_GAP of any of the given cells; ``mine``
    (K, 3) and ``theirs`` (J, K, 3) are their :func:`_surface_points` (the same numbers
    whether computed for one cell or many)."""
    for j in range(len(scales)):
        if _inside_shape(mine, centers[j], axes[j], scales[j], CELL_GAP).any():
            return True
    return bool(_inside_shape(theirs, center, axis, scale, CELL_GAP).any())
