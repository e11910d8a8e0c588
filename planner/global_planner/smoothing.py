"""Near-exact path lengths: line-of-sight shortcutting of a lattice path against the geometry.

A 26-neighbour lattice path is up to 12.81 % longer than the geodesic (docs/method.md §10). Three passes
turn it into a polyline whose every segment is certified clear by
:mod:`planner.global_planner.visibility` (no point of it closer than the robot radius to a cell,
the wall or an end, up to 1e-4 a):

1. **repair** — a lattice edge joins two feasible nodes but may clip a cell's rim between
   them; such an edge gets one detour waypoint, the shortest one found on a fine grid
   (h/4) around its midpoint. An edge that cannot be repaired is kept and counted as
   *unverified* (none was found in the crowded test scenes).
2. **string pulling** — from each anchor, the furthest later point that is visible (scanning
   ahead until ``patience`` consecutive points are not) becomes the next vertex.
3. **refinement** — sweeps that drop a vertex whose neighbours see each other, else slide it
   toward the chord of its neighbours as far as visibility allows (bisection), until a sweep
   gains less than ``tol`` a;
4. **polish** (shortest paths) — a pattern search: each vertex tries 26 moves, best first,
   halving the move from h/2 to 0.01 a, so vertices can slide *along* an obstacle (around a
   rim, along the inside of a bend) where step 3 stops. On the training vessels this takes
   another 1–2.5 % off step 3's length.

A chord that is clear (empty vessels, free space) therefore comes out exact. Around cells the
result is a locally shortest (taut) path in the lattice path's homotopy class; across spacings
h = 1, 0.75, 0.5 a the results agree within ~0.7 % on crowded training vessels and 0.01 % on
the Fig. 4I vessel (benchmarks/README.md) — the lattice's bias can make it pick a slightly
longer way around a cell. For a guide path (``cap_margin > 0``) a shortcut
must keep at least ``min(cap_margin, lowest clearance of the points it replaces)`` beyond the
robot's 1 a, so smoothing never cuts back into the low-clearance regions the clearance-weighted
search went around. Lengths in a.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from numba import njit

from planner.global_planner.visibility import (ETA, GUIDE_ETA, MAX_STEPS, Visibility,
                                               clearance_bound, segment_clear)


#: Pattern search: smallest vertex move, a, and the most sweeps.
POLISH_MIN_STEP = 0.01
POLISH_MAX_SWEEPS = 10_000


@njit(cache=True)
def _norm(a, b):
    return math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)


@njit(cache=True)
def _detour(w, c, a, b, reach, step, max_steps):
    """Shortest single waypoint x (on a grid of ``step`` within ``reach`` of the midpoint of
    a→b) with a→x and x→b feasible. Returns (x, found)."""
    n = int(math.ceil(reach / step))
    side = 2 * n + 1
    mid = 0.5 * (a + b)
    cand = np.empty((side * side * side, 3))
    cost = np.empty(side * side * side)
    q = 0
    for i in range(-n, n + 1):
        for j in range(-n, n + 1):
            for k in range(-n, n + 1):
                x = mid + step * np.array([i, j, k], dtype=np.float64)
                cand[q] = x
                cost[q] = _norm(a, x) + _norm(x, b)
                q += 1
    order = np.argsort(cost)
    for r in order:
        x = cand[r]
        if clearance_bound(c, x[0], x[1], x[2]) < 0.0:
            continue
        if segment_clear(w, c, a, x, 0.0, 0.0, ETA, max_steps) and \
                segment_clear(w, c, x, b, 0.0, 0.0, ETA, max_steps):
            return x, True
    return mid, False


@njit(cache=True)
def _repair(w, c, pts, spacing, max_steps):
    """Insert a detour waypoint into every segment of ``pts`` that is not feasible.

    Returns (points (M, 3), unverified (M,) bool: the segment starting there is not clear,
    count of unverified segments).
    """
    n = pts.shape[0]
    out = np.empty((2 * n, 3))
    bad = np.zeros(2 * n, dtype=np.bool_)
    out[0] = pts[0]
    m = 1
    nbad = 0
    for i in range(n - 1):
        a = pts[i]
        b = pts[i + 1]
        if not segment_clear(w, c, a, b, 0.0, 0.0, ETA, max_steps):
            x, ok = _detour(w, c, a, b, spacing, 0.25 * spacing, max_steps)
            if not ok:
                x, ok = _detour(w, c, a, b, 2.0 * spacing, 0.25 * spacing, max_steps)
            if ok:
                out[m] = x
                m += 1
            else:
                bad[m - 1] = True
                nbad += 1
        out[m] = b
        m += 1
    return out[:m].copy(), bad[:m].copy(), nbad


@njit(cache=True, inline="always")
def _margin(cap, interior):
    """Margin a segment must keep: the lowest clearance of the points it replaces (capped);
    0 for a segment that replaces none (a lattice edge is kept as the search chose it)."""
    if interior == np.inf:
        return 0.0
    return max(0.0, min(cap, interior))


@njit(cache=True)
def _pull(w, c, pts, clr, bad, cap, slope, patience, eta, max_steps):
    """Greedy furthest-visible string pulling.

    Returns (vertex indices, interior minimum clearance of each segment: inf if none).
    """
    n = pts.shape[0]
    keep = np.empty(n, dtype=np.int64)
    interior = np.full(n, np.inf)
    keep[0] = 0
    m = 1
    a = 0
    while a < n - 1:
        best = a + 1
        best_interior = np.inf
        run = np.inf
        misses = 0
        for j in range(a + 1, n):
            if not (j == a + 1 and bad[a]):  # an uncertifiable lattice edge is kept as is
                if segment_clear(w, c, pts[a], pts[j], _margin(cap, run), slope, eta,
                                 max_steps):
                    best = j
                    best_interior = run
                    misses = 0
                else:
                    misses += 1
                    if misses > patience:
                        break
            run = min(run, clr[j])
        interior[m - 1] = best_interior
        keep[m] = best
        m += 1
        a = best
    return keep[:m].copy(), interior[:m].copy()


@njit(cache=True)
def _refine(w, c, V, I, cap, slope, sweeps, iters, tol, eta, max_steps):
    """Drop or slide vertices toward their neighbours' chord while segments stay clear.

    ``I[i]`` is the lowest clearance of the points the segment from vertex i replaces (inf if
    none); see :func:`_margin`. A vertex slides only to where its clearance stays at least
    ``min(cap, its clearance before)``, so a guide does not drift toward obstacles.
    """
    m = V.shape[0]
    alive = np.ones(m, dtype=np.bool_)
    nxt = np.arange(1, m + 1)
    prv = np.arange(-1, m - 1)
    for _ in range(sweeps):
        gain = 0.0
        k = nxt[0] if m > 1 else m
        while k < m - 1:
            p = prv[k]
            q = nxt[k]
            A = V[p]
            B = V[k]
            C = V[q]
            old = _norm(A, B) + _norm(B, C)
            fb = clearance_bound(c, B[0], B[1], B[2])
            merged = min(I[p], I[k], fb)
            if segment_clear(w, c, A, C, _margin(cap, merged), slope, eta, max_steps):
                nxt[p] = q
                prv[q] = p
                I[p] = merged
                alive[k] = False
                gain += old - _norm(A, C)
                k = q
                continue
            keep_clear = min(cap, fb)
            ac = C - A
            l2 = ac[0] ** 2 + ac[1] ** 2 + ac[2] ** 2
            t = 0.0
            if l2 > 0.0:
                t = ((B - A) * ac).sum() / l2
                t = min(max(t, 0.0), 1.0)
            Q = A + t * ac
            lo = 0.0
            hi = 1.0
            for _it in range(iters):
                mid = 0.5 * (lo + hi)
                X = B + mid * (Q - B)
                if clearance_bound(c, X[0], X[1], X[2]) >= keep_clear and \
                        segment_clear(w, c, A, X, _margin(cap, I[p]), slope, eta, max_steps) \
                        and segment_clear(w, c, X, C, _margin(cap, I[k]), slope, eta,
                                          max_steps):
                    lo = mid
                else:
                    hi = mid
            if lo > 0.0:
                X = B + lo * (Q - B)
                new = _norm(A, X) + _norm(X, C)
                if new < old:
                    V[k] = X
                    gain += old - new
            k = q
        if gain < tol:
            break
    return V[alive].copy(), I[alive].copy()


@njit(cache=True)
def _polish(w, c, V, start_step, min_step, max_sweeps, eta, max_steps):
    """Pattern search on the interior vertices of a shortest path (margin 0).

    Sliding a vertex toward its neighbours' chord stops as soon as an obstacle is in the way,
    but the taut string often needs the vertex to slide *along* the obstacle (around a
    cell's rim, along the inside of a bend). Each vertex tries the 26 moves of length ``step``
    that shorten its two segments, best first, and takes the first whose segments stay clear;
    a vertex is revisited only after it or a neighbour moved, and ``step`` halves when nothing
    moves, down to ``min_step`` (a). Vertices whose neighbours see each other are dropped.
    """
    m = V.shape[0]
    dirs = np.empty((26, 3))
    q = 0
    for i in range(-1, 2):
        for j in range(-1, 2):
            for k in range(-1, 2):
                if i == 0 and j == 0 and k == 0:
                    continue
                n = math.sqrt(i * i + j * j + k * k)
                dirs[q, 0] = i / n
                dirs[q, 1] = j / n
                dirs[q, 2] = k / n
                q += 1
    alive = np.ones(m, dtype=np.bool_)
    dirty = np.ones(m, dtype=np.bool_)
    nxt = np.arange(1, m + 1)
    prv = np.arange(-1, m - 1)
    cost = np.empty(26)
    step = start_step
    sweeps = 0
    while step >= min_step and sweeps < max_sweeps:
        sweeps += 1
        moved = False
        k = nxt[0] if m > 1 else m
        while k < m - 1:
            p = prv[k]
            q = nxt[k]
            if not dirty[k]:
                k = q
                continue
            dirty[k] = False
            A = V[p]
            C = V[q]
            if segment_clear(w, c, A, C, 0.0, 0.0, eta, max_steps):
                nxt[p] = q
                prv[q] = p
                alive[k] = False
                dirty[p] = True
                dirty[q] = True
                moved = True
                k = q
                continue
            B = V[k]
            here = _norm(A, B) + _norm(B, C)
            for d in range(26):
                X = B + step * dirs[d]
                cost[d] = _norm(A, X) + _norm(X, C)
            for d in np.argsort(cost):
                if cost[d] >= here - 1e-12:
                    break
                X = B + step * dirs[d]
                if segment_clear(w, c, A, X, 0.0, 0.0, eta, max_steps) and \
                        segment_clear(w, c, X, C, 0.0, 0.0, eta, max_steps):
                    V[k] = X
                    dirty[p] = True
                    dirty[k] = True
                    dirty[q] = True
                    moved = True
                    break
            k = q
        if not moved:
            step *= 0.5
            dirty[:] = True
    return V[alive].copy()


def polyline_length(points: np.ndarray) -> float:
    """Length of a polyline (K, 3), a."""
    points = np.asarray(points, dtype=float)
    if len(points) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


@dataclass(frozen=True)
class Smoothed:
    """A smoothed path.

    Attributes
    ----------
    points : ndarray, shape (K, 3)
        Vertices, a; the first and last are those of the input.
    length : float
        Polyline length, a.
    unverified : int
        Segments that could not be certified clear (kept lattice edges); 0 normally.
    """

    points: np.ndarray
    length: float
    unverified: int


def smooth_path(vis: Visibility, points: np.ndarray, spacing: float = 1.0,
                cap_margin: float = 0.0, patience: int = 8, sweeps: int = 30,
                iters: int = 10, tol: float = 1e-6, eta: Optional[float] = None,
                slope: float = 0.25, polish: bool = True) -> Smoothed:
    """Shortcut a path against the real geometry (see the module docstring).

    Parameters
    ----------
    vis : Visibility
        The world's visibility queries.
    points : ndarray, shape (K, 3)
        The path to smooth (usually start, lattice nodes, target), a. Every point must be
        feasible.
    spacing : float
        Lattice spacing h, a: sizes the repair's search.
    cap_margin : float
        0 for the shortest path; > 0 for a guide: the clearance (a, beyond the robot's 1 a)
        a shortcut must keep, lowered to the clearance of the points it replaces.
    patience : int
        Invisible points scanned past before string pulling gives up on an anchor.
    sweeps, iters, tol
        Refinement: at most ``sweeps`` sweeps of ``iters`` bisection steps, stopping when a
        sweep gains less than ``tol`` a.
    eta : float, optional
        Smallest trace step, a, for the margin tests (feasibility is always traced with the
        1e-4 a of :data:`ETA`); default ETA, or GUIDE_ETA when ``cap_margin > 0``.
    slope : float
        Guide only: near its ends a shortcut's required clearance ramps down to the ends' own
        at this rate (a per a), so it can leave a low-clearance start.
    polish : bool
        Shortest paths only: finish with the pattern search of :func:`_polish` (the last
        1–2.5 % of length in crowded scenes; ~0.2 s on the Fig. 4I vessel).

    Returns
    -------
    Smoothed
    """
    pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    if len(pts) > 1:
        # Consecutive duplicates (a start exactly on its node) make zero-length segments.
        keep = np.ones(len(pts), dtype=bool)
        keep[1:] = np.any(np.diff(pts, axis=0) != 0.0, axis=1)
        keep[-1] = True
        pts = np.ascontiguousarray(pts[keep])
    if len(pts) < 2:
        return Smoothed(pts.copy(), 0.0, 0)
    if cap_margin >= vis.cap:
        raise ValueError(f"cap_margin {cap_margin} must stay below the clearance cap {vis.cap}")
    if eta is None:
        eta = GUIDE_ETA if cap_margin > 0 else ETA
    w, c = vis.wargs, vis.cargs
    pts, bad, nbad = _repair(w, c, pts, float(spacing), MAX_STEPS)
    clr = vis.clearance(pts)
    keep, interior = _pull(w, c, pts, clr, bad, float(cap_margin), float(slope), int(patience),
                           float(eta), MAX_STEPS)
    V = np.ascontiguousarray(pts[keep])
    # Refinement only ever accepts certified segments, so an unverified edge survives only
    # where nothing certified replaces it; the final count below is the honest one.
    V, _ = _refine(w, c, V, interior, float(cap_margin), float(slope), int(sweeps), int(iters),
                   float(tol), float(eta), MAX_STEPS)
    if polish and cap_margin <= 0 and len(V) > 2:
        V = _polish(w, c, np.ascontiguousarray(V), 0.5 * float(spacing), POLISH_MIN_STEP,
                    POLISH_MAX_SWEEPS, ETA, MAX_STEPS)
    unverified = 0 if nbad == 0 else sum(
        not vis.visible(V[i], V[i + 1]) for i in range(len(V) - 1))
    return Smoothed(V, polyline_length(V), int(unverified))
