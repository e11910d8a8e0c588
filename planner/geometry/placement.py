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

import math
from typing import Callable, Optional

import numpy as np

from planner.config import CellSpec, RbcSpec
from planner.errors import PlacementError, SceneError
from planner.geometry.rbc import (
    COLLISION_LIPSCHITZ,
    HALF_THICKNESS_PER_SCALE,
    RADIUS_PER_SCALE,
    RIM_HALF_THICKNESS_PER_SCALE,
    ROBOT_CLEARANCE,
    SHAPE_VOLUME,
    THICKNESS_SLOPE,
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

TEMPLATE = surface_template(n_angle=64, n_radial=12, n_height=5)
#: Farthest template point from the cell's centre per unit scale (4.2: the rim's edge).
_TEMPLATE_REACH = float(np.linalg.norm(TEMPLATE, axis=1).max())
#: The template's two rim edges (rings at h = ±1.3 s): a candidate that pokes out of the
#: vessel nearly always does so there, so these are tested before the other ~1 000 points.
RIM_PROBE = np.flatnonzero(
    (np.abs(np.abs(TEMPLATE[:, 2]) - RIM_HALF_THICKNESS_PER_SCALE) < 1e-12)
    & (np.hypot(TEMPLATE[:, 0], TEMPLATE[:, 1]) > RADIUS_PER_SCALE - 1e-9))
#: Every template point, the rim edges first (compiled tests that stop at the first point out).
_RIM_FIRST = np.concatenate([RIM_PROBE, np.setdiff1d(np.arange(len(TEMPLATE)), RIM_PROBE)])
#: Slack of the geometric certificates below, a: far above the rounding of the tests they
#: stand in for (~1e-13 a), far below any distance that matters.
_CERTAIN = 1e-6


def mean_cell_volume(scale: tuple) -> float:
    """Mean volume of a cell whose scale is uniform in ``scale`` (lo, hi), a³."""
    return float(cell_volume(np.linspace(scale[0], scale[1], 101)).mean())


def random_unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    """n directions uniform on the sphere, shape (n, 3)."""
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def cell_surfaces(centers, axes, scales) -> np.ndarray:
    """Template surface points placed on each cell, shape (M, K, 3)."""
    u, v = orthonormal_basis(axes)
    rot = np.stack([u, v, axes], axis=2)  # (M, 3, 3), columns are the cell frame
    # A batched matmul, not einsum: the same (M, K, 3) products, ~5x faster (einsum runs its
    # own unoptimised loop here; it was a third of a placement's time).
    out = np.matmul(TEMPLATE, rot.transpose(0, 2, 1))
    out *= scales[:, None, None]  # in place: a second ~1 MB array costs its page faults
    # + centers[:, None], one coordinate at a time: the same sums, but numpy broadcasts a
    # (M, 1, 3) operand over (M, K, 3) in inner loops three elements long (1.6 ms a batch,
    # most of this function; 0.1 ms so).
    for d in range(3):
        out[..., d] += centers[:, d, None]
    return out


def inside_cell(points, center, axis, scale, margin) -> np.ndarray:
    """Points (..., 3) strictly inside one cell's approximate shape grown by ``margin`` (a)."""
    rel = points - center
    h = rel @ axis
    rho = np.sqrt(np.maximum(_squared_norms(rel) - h * h, 0.0))
    return inside_shape(rho, h, scale, margin, strict=True)


def _squared_norms(v) -> np.ndarray:
    """``(v * v).sum(axis=-1)`` for vectors (..., 3), the same numbers: ``(x² + y²) + z²``,
    numpy's order. numpy reduces a last axis of three in inner loops three elements long,
    ~20 µs per 1 000 vectors (half of a point test); this takes ~3 µs."""
    return (v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1]) + v[..., 2] * v[..., 2]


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

    mean_volume = mean_cell_volume(rbc.scale)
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
        surf = cell_surfaces(c[ok], n[ok], s[ok])
        row = np.cumsum(ok) - 1  # candidate q's row of surf
        inside = np.zeros(batch, dtype=bool)
        inside[ok] = _surface_inside(vessel, surf, c[ok], s[ok])
        for q in range(batch):
            if not inside[q] or placed + v[q] > target + tol:
                misses += 1
                continue
            if clear is not None and inside_cell(
                clear, c[q], n[q], s[q], ROBOT_CLEARANCE + KEEP_CLEAR_MARGIN
            ).any():
                misses += 1
                continue
            b = bounding_radius(s[q], inflate=0.0)
            if count:
                # np.linalg.norm(centers[:count] - c[q], axis=1), the same numbers, faster.
                d = np.sqrt(_squared_norms(centers[:count] - c[q]))
                near = np.nonzero(d < bound[:count] + b + CELL_GAP)[0]
            else:
                near = np.zeros(0, dtype=int)
            if near.size and _overlaps_near(surf[row[q]], c[q], n[q], s[q], surfaces, near,
                                            d[near], centers, axes, scales):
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


def overlaps_any(mine, center, axis, scale, theirs, centers, axes, scales) -> bool:
    """Whether a candidate cell comes within CELL_GAP of any of the given cells; ``mine``
    (K, 3) and ``theirs`` (J, K, 3) are their :func:`cell_surfaces` (the same numbers
    whether computed for one cell or many)."""
    for j in range(len(scales)):
        if inside_cell(mine, centers[j], axes[j], scales[j], CELL_GAP).any():
            return True
    return bool(inside_cell(theirs, center, axis, scale, CELL_GAP).any())


def _overlaps_near(mine, center, axis, scale, surfaces, near, dist, centers, axes,
                   scales) -> bool:
    """:func:`overlaps_any` of a candidate against the kept cells ``near`` (indices into
    ``centers``, ``axes``, ``scales`` and the list ``surfaces`` of their
    :func:`cell_surfaces`, at centre distances ``dist``), the same answer at less cost.

    Each point test gives the same numbers one cell at a time as for a stack, and any hit
    decides, so the cells are taken nearest first (the likeliest to hit) and the search ends
    at the first hit; a pair is skipped only when :func:`_apart` proves that neither cell's
    points can lie in the other.
    """
    reach = _TEMPLATE_REACH * scale
    for k in np.argsort(dist, kind="stable"):
        j = near[k]
        if (_apart(centers[j], axes[j], scales[j], center, reach)
                and _apart(center, axis, scale, centers[j], _TEMPLATE_REACH * scales[j])):
            continue
        if _hits(mine, centers[j], axes[j], scales[j]):
            return True
        if _hits(surfaces[j], center, axis, scale):
            return True
    return False


def _hits(surface, center, axis, scale) -> bool:
    """``inside_cell(surface, center, axis, scale, CELL_GAP).any()`` for a cell's template
    points ``surface`` (K, 3): its rim edges first, where 98 % of the hits of a placement show
    (data/curved.yaml), then all of them (the same per-point answers either way)."""
    return bool(inside_cell(surface[RIM_PROBE], center, axis, scale, CELL_GAP).any()
                or inside_cell(surface, center, axis, scale, CELL_GAP).any())


def _apart(center, axis, scale, other, reach) -> bool:
    """True when no point within ``reach`` (a) of ``other`` can lie in the cell (``center``,
    ``axis``, ``scale``) grown by CELL_GAP.

    The grown shape is where ``max(rho - 4s - g, |h| - 0.5s - 0.2 rho - g) < 0``, a
    COLLISION_LIPSCHITZ-Lipschitz function of the point: where it exceeds that constant times
    ``reach`` at ``other`` (plus a slack far above rounding), it is positive on the whole ball.
    """
    rel = other - center
    h = float(rel @ axis)
    rho = math.sqrt(max(float(rel @ rel) - h * h, 0.0))
    outside = max(rho - RADIUS_PER_SCALE * scale - CELL_GAP,
                  abs(h) - HALF_THICKNESS_PER_SCALE * scale - THICKNESS_SLOPE * rho - CELL_GAP)
    return outside > COLLISION_LIPSCHITZ * reach + _CERTAIN


def _surface_inside(vessel: Vessel, surf, centers, scales) -> np.ndarray:
    """``vessel.inside(surf).all(axis=1)`` for candidates' surface points ``surf`` (M, K, 3),
    bit for bit, at a fraction of the cost.

    A network, tree, mesh or volume runs one compiled test per candidate that stops at its
    first point outside, rim edges first (:meth:`Vessel.rows_inside`). In a straight or curved
    vessel a candidate whose centre lies deeper than its surface can reach
    (:func:`_deep_inside`) needs no point test; the others test their rim edges first
    (:data:`RIM_PROBE`), and only those with all of these inside test every point. Each point's
    answer is the same whatever is tested with it (the tests go point by point).
    """
    if not vessel.has_axis:
        return vessel.rows_inside(surf, _RIM_FIRST)
    out = _deep_inside(vessel, centers, _TEMPLATE_REACH * scales)
    rest = np.flatnonzero(~out)
    if rest.size:
        rest = rest[vessel.inside(surf[rest][:, RIM_PROBE]).all(axis=1)]
    if rest.size:
        out[rest] = vessel.inside(surf[rest]).all(axis=1)
    return out


def _deep_inside(vessel: Vessel, centers, reach) -> np.ndarray:
    """True where every point within ``reach`` (M,) of ``centers`` (M, 3) lies inside a
    straight or curved vessel.

    ``R_c(z) - d`` is :meth:`Vessel.section_lipschitz`-Lipschitz, so where it exceeds that
    constant times the reach at the centre (and both ends are farther than the reach) it is
    positive on the whole ball.
    """
    z = centers[:, 2]
    wall = vessel.section_radius(z) - vessel.axis_distance(centers)
    return ((wall > vessel.section_lipschitz() * reach + _CERTAIN)
            & (z > reach + _CERTAIN) & (vessel.spec.length - z > reach + _CERTAIN))
