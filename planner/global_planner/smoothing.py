"""Near-exact path lengths: line-of-sight shortcutting of a lattice path against the geometry.

A 26-neighbour lattice path is up to 12.81 % longer than the geodesic (docs/method.md §10). Four
passes turn it into a polyline whose every segment is certified clear by
:mod:`planner.global_planner.visibility` (no point of it closer than the robot radius to a cell,
the wall or an end, up to 1e-4 a):

1. **repair** — a lattice edge joins two feasible nodes but may clip a cell's rim between
   them; such an edge gets one detour waypoint, the shortest one found on a fine grid
   (h/4) around its midpoint, or else the shortest way round on a fine grid (h/4 within 3 h
   of the edge, then h/2 within 8 h: a few waypoints). An edge that neither reroutes (the
   lattice leaking through a pinch) is kept and counted in ``Smoothed.unverified``; the plan
   notes it and the command line warns.
2. **string pulling** — from each anchor, the furthest later point that is visible (scanning
   ahead until ``patience`` consecutive points are not) becomes the next vertex.
3. **refinement** — sweeps that drop a vertex whose neighbours see each other, else slide it
   toward the chord of its neighbours as far as visibility allows (bisection), until a sweep
   gains less than ``tol`` a;
4. **polish** (shortest paths) — a pattern search: each vertex tries 26 moves, best first,
   halving the move from h/2 to 0.01 a, so vertices can slide *along* an obstacle (around a
   rim, along the inside of a bend) where step 3 stops. On the training vessels this takes
   another 1–2.5 % off step 3's length. Its traces may take at most
   :data:`POLISH_EVALS_PER_POINT` bound evaluations per point of the lattice path, so its
   cost grows with the path, as the search's does, whatever the scene: the bundled scenes
   need 450–1 400 per point, the crowded curved evaluation vessel (r1 15) 3 000, which the
   budget holds to 2 000 for 0.002 % of length.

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

import heapq
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from numba import njit

from planner.global_planner.visibility import (ETA, GUIDE_ETA, MAX_STEPS, Visibility,
                                               clearance_bound, segment_clear, segment_trace)


#: Pattern search: smallest vertex move, a.
POLISH_MIN_STEP = 0.01
#: Pattern search: bound evaluations its traces may take per point of the lattice path (a
#: sweep costs up to ~50 traces per vertex; the bundled scenes need 450–3 000 per point in all).
POLISH_EVALS_PER_POINT = 2_000
#: Pattern search: a sweep that gains less than this (a) ends the current move length.
POLISH_TOL = 1e-6
#: Fine-grid rerouting of an edge no single waypoint repairs: (reach, grid step) in units of
#: the lattice spacing h, tried in turn. The grid holds up to ~50 000 points.
REROUTE_GRIDS = ((3.0, 0.25), (8.0, 0.5))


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

    Returns (points (M, 3), bad (M,) bool: the segment starting there is still not clear,
    count of such segments).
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


@njit(cache=True)
def _reroute(w, c, a, b, reach, step, max_steps):
    """Shortest way from a to b through the points of a grid of ``step`` (a) covering the box
    of a and b grown by ``reach`` (a), every piece certified clear (A*, pieces traced as
    they are met). Returns (the waypoints strictly between a and b (K, 3), found).

    For an edge that no single waypoint repairs: a cell's rim wedged against another cell or
    the wall, where the way round takes several turns.
    """
    lo = np.minimum(a, b) - reach
    hi = np.maximum(a, b) + reach
    nx = int(math.ceil((hi[0] - lo[0]) / step)) + 1
    ny = int(math.ceil((hi[1] - lo[1]) / step)) + 1
    nz = int(math.ceil((hi[2] - lo[2]) / step)) + 1
    n = nx * ny * nz
    g = np.full(n, np.inf)
    pred = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    # A grid point is tested once: 0 unknown, 1 feasible, 2 not.
    state = np.zeros(n, dtype=np.int8)
    near = 2.0 * step  # a and b connect to the grid points this close to them
    reach_near = int(math.ceil(near / step))
    goal = -2
    pred_goal = -1
    heap = [(_norm(a, b), -1)]  # (priority, grid index; -1 is a, -2 is b)
    best_goal = np.inf
    x = np.empty(3)
    while len(heap) > 0:
        f, u = heapq.heappop(heap)
        if u == goal:
            break
        if u == -1:
            gu = 0.0
            pu = a
            ci = int(round((a[0] - lo[0]) / step))
            cj = int(round((a[1] - lo[1]) / step))
            ck = int(round((a[2] - lo[2]) / step))
            span = reach_near
        else:
            if closed[u]:
                continue
            closed[u] = True
            gu = g[u]
            ci = u // (ny * nz)
            cj = (u // nz) % ny
            ck = u % nz
            pu = lo + step * np.array([ci, cj, ck], dtype=np.float64)
            span = 1
            # The goal is pushed like a node, so it leaves the queue only when nothing
            # nearer to it remains.
            if _norm(pu, b) <= near and gu + _norm(pu, b) < best_goal and \
                    segment_clear(w, c, pu, b, 0.0, 0.0, ETA, max_steps):
                best_goal = gu + _norm(pu, b)
                pred_goal = u
                heapq.heappush(heap, (best_goal, goal))
        for di in range(-span, span + 1):
            for dj in range(-span, span + 1):
                for dk in range(-span, span + 1):
                    i, j, k = ci + di, cj + dj, ck + dk
                    if i < 0 or j < 0 or k < 0 or i >= nx or j >= ny or k >= nz:
                        continue
                    v = (i * ny + j) * nz + k
                    if v == u or closed[v]:
                        continue
                    x[0] = lo[0] + step * i
                    x[1] = lo[1] + step * j
                    x[2] = lo[2] + step * k
                    d = _norm(pu, x)
                    if u == -1 and d > near:
                        continue
                    if gu + d >= g[v]:
                        continue
                    if state[v] == 0:
                        state[v] = 1 if clearance_bound(c, x[0], x[1], x[2]) >= 0.0 else 2
                    if state[v] == 2:
                        continue
                    if not segment_clear(w, c, pu, x, 0.0, 0.0, ETA, max_steps):
                        continue
                    g[v] = gu + d
                    pred[v] = u
                    heapq.heappush(heap, (g[v] + _norm(x, b), v))
    if best_goal == np.inf:
        return np.empty((0, 3)), False
    last = pred_goal
    count = 0
    v = last
    while v >= 0:
        count += 1
        v = pred[v]
    out = np.empty((count, 3))
    v = last
    for r in range(count - 1, -1, -1):
        out[r, 0] = lo[0] + step * (v // (ny * nz))
        out[r, 1] = lo[1] + step * ((v // nz) % ny)
        out[r, 2] = lo[2] + step * (v % nz)
        v = pred[v]
    return out, True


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
            if not (j == a + 1 and bad[a]):  # an unrepaired edge is kept only if nothing
                # certified jumps it (then smooth_path keeps and counts it)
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
def _polish(w, c, V, start_step, min_step, budget, tol, eta, max_steps):
    """Pattern search on the interior vertices of a shortest path (margin 0).

    Sliding a vertex toward its neighbours' chord stops as soon as an obstacle is in the way,
    but the taut string often needs the vertex to slide *along* the obstacle (around a
    cell's rim, along the inside of a bend). Each vertex tries the 26 moves of length ``step``
    that shorten its two segments, best first, and takes the first whose segments stay clear;
    a vertex is revisited only after it or a neighbour moved, and ``step`` halves when a sweep
    gains less than ``tol`` (a), down to ``min_step`` (a). Vertices whose neighbours see each
    other are dropped. The search stops once its traces have taken ``budget`` bound
    evaluations: every accepted move is certified, so stopping early only leaves the path a
    little longer. Returns (vertices, evaluations spent).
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
    spent = 0
    while step >= min_step and spent < budget:
        gain = 0.0
        k = nxt[0] if m > 1 else m
        while k < m - 1 and spent < budget:
            p = prv[k]
            q = nxt[k]
            if not dirty[k]:
                k = q
                continue
            dirty[k] = False
            A = V[p]
            B = V[k]
            C = V[q]
            here = _norm(A, B) + _norm(B, C)
            r = segment_trace(w, c, A, C, 0.0, 0.0, eta, max_steps)
            spent += abs(r)
            if r > 0:
                nxt[p] = q
                prv[q] = p
                alive[k] = False
                dirty[p] = True
                dirty[q] = True
                gain += here - _norm(A, C)
                k = q
                continue
            for d in range(26):
                X = B + step * dirs[d]
                cost[d] = _norm(A, X) + _norm(X, C)
            for d in np.argsort(cost):
                if cost[d] >= here - 1e-12:
                    break
                X = B + step * dirs[d]
                # Traced from the moved vertex out: a move that fails mostly fails on the
                # obstacle the vertex rests against, which the trace then meets first.
                r = segment_trace(w, c, X, A, 0.0, 0.0, eta, max_steps)
                spent += abs(r)
                if r <= 0:
                    continue
                r = segment_trace(w, c, X, C, 0.0, 0.0, eta, max_steps)
                spent += abs(r)
                if r > 0:
                    V[k] = X
                    dirty[p] = True
                    dirty[k] = True
                    dirty[q] = True
                    gain += here - cost[d]
                    break
            k = q
        if gain <= tol:
            # Nothing worth it moves at this step: try the finer moves everywhere.
            step *= 0.5
            dirty[:] = True
    return V[alive].copy(), spent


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
        Segments that could not be certified clear: lattice edges through a pinch that no
        fine-grid reroute gets round, kept and counted (the plan's notes and a warning say
        so).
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
        1–2.5 % of length in crowded scenes; ~0.2 s on the Fig. 4I vessel), within its
        evaluation budget.

    Returns
    -------
    Smoothed
        ``unverified`` counts the segments that cross an obstacle because neither a detour
        waypoint nor a fine-grid way round (:data:`REROUTE_GRIDS`) nor a shortcut past them
        was found.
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
    n_points = len(pts)
    pts, bad, nbad = _repair(w, c, pts, float(spacing), MAX_STEPS)
    if nbad:
        pts, bad = _reroute_bad(w, c, pts, bad, float(spacing))
    clr = vis.clearance(pts)
    keep, interior = _pull(w, c, pts, clr, bad, float(cap_margin), float(slope), int(patience),
                           float(eta), MAX_STEPS)
    V = np.ascontiguousarray(pts[keep])
    # Refinement and polish only ever accept certified segments, so an unrepaired edge
    # survives only where nothing certified replaces it.
    V, _ = _refine(w, c, V, interior, float(cap_margin), float(slope), int(sweeps), int(iters),
                   float(tol), float(eta), MAX_STEPS)
    if polish and cap_margin <= 0 and len(V) > 2:
        V, _ = _polish(w, c, np.ascontiguousarray(V), 0.5 * float(spacing), POLISH_MIN_STEP,
                       POLISH_EVALS_PER_POINT * n_points, POLISH_TOL, ETA, MAX_STEPS)
    # An edge no grid got round is kept and counted: the lattice leaks through a pinch there
    # (two feasible nodes, a cell's rim between). Stopping the plan failed runs that the robot
    # flies (eval-straight-r12-f10, layout 1000); the count, the plan's note and the command
    # line's warning say so instead.
    unverified = 0 if not bad.any() else sum(
        not vis.visible(V[i], V[i + 1]) for i in range(len(V) - 1))
    return Smoothed(V, polyline_length(V), int(unverified))


def _reroute_bad(w, c, pts: np.ndarray, bad: np.ndarray, spacing: float):
    """``pts`` with every segment flagged in ``bad`` replaced by a fine-grid way round
    (:func:`_reroute`, the grids of :data:`REROUTE_GRIDS` in turn).

    Returns
    -------
    points : ndarray, shape (M, 3)
    bad : ndarray, shape (M,), bool
        The segments starting there that no grid rerouted (left to string pulling, which
        may still jump them).
    """
    # flags[k]: the segment from point k on is still not clear.
    parts, flags = [pts[:1]], []
    for i in range(len(pts) - 1):
        a, b = pts[i], pts[i + 1]
        way = np.empty((0, 3))
        stuck = bool(bad[i])
        if stuck:
            for reach, step in REROUTE_GRIDS:
                way, found = _reroute(w, c, a, b, reach * spacing, step * spacing, MAX_STEPS)
                if found:
                    # A lattice edge's ends are grid points themselves: no repeated points.
                    way = way[np.any(way != a, axis=1) & np.any(way != b, axis=1)]
                    stuck = False
                    break
        flags.append(np.array([stuck]))
        parts.append(way)
        flags.append(np.zeros(len(way), dtype=bool))
        parts.append(b[None])
    flags.append(np.zeros(1, dtype=bool))
    return np.ascontiguousarray(np.concatenate(parts)), np.concatenate(flags)
