"""Tour ordering: the waypoints in a short open flying order from the start.

The order is found on shortest-path distances of the lattice: a multi-source Dijkstra from
every stop, stopped at the search limit (1.6 s by default), gives the distance matrix; pairs
beyond it get a pessimistic estimate so the tour avoids them. Then nearest neighbour, then
2-opt and Or-opt moves until neither gains. Only distances are kept here: the lattice paths
are walked afterwards for the consecutive legs of the chosen order alone
(:mod:`planner.survey.legs`).

Units: lengths a.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from numba import njit
from scipy.sparse.csgraph import dijkstra

#: Sources per multi-source Dijkstra call (bounds the distance rows held at once).
MATRIX_CHUNK = 16


def distance_matrix(lattice, nodes: np.ndarray, limit: float) -> np.ndarray:
    """Shortest lattice distances between nodes, searched up to ``limit``.

    Parameters
    ----------
    lattice : Lattice
    nodes : ndarray of int64, shape (K,)
        Node ids.
    limit : float
        Each search from ``nodes[i]`` stops at this distance, a.

    Returns
    -------
    ndarray, shape (K, K)
        ``D[i, j]``: the distance from ``nodes[i]`` to ``nodes[j]`` found by the search from
        ``nodes[i]``, a; inf beyond the limit (or unreachable). Not symmetrised: row i tells
        which nodes that one search reached.
    """
    nodes = np.asarray(nodes, dtype=np.int64)
    K = len(nodes)
    D = np.full((K, K), np.inf)
    for c0 in range(0, K, MATRIX_CHUNK):
        src = nodes[c0:c0 + MATRIX_CHUNK]
        dist = dijkstra(lattice.graph, directed=lattice.directed, indices=src,
                        limit=float(limit))
        D[c0:c0 + len(src)] = dist[:, nodes]
    return D


def tour_costs(D: np.ndarray, positions: np.ndarray, limit: float) -> np.ndarray:
    """Finite, symmetric costs for :func:`order_tour`, shape (K, K), a.

    ``min(D, D.T)`` where a search reached the pair; beyond the search a pessimistic
    ``1.5 × max(euclidean, limit)``, so the tour jumps only when it must.

    Parameters
    ----------
    D : ndarray, shape (K, K)
        From :func:`distance_matrix`, a.
    positions : ndarray, shape (K, 3)
        The nodes' positions, a.
    limit : float
        The search limit the matrix was built with, a.
    """
    D = np.minimum(D, D.T)
    euclid = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
    return np.where(np.isfinite(D), D, 1.5 * np.maximum(euclid, limit))


@njit(cache=True)
def _nearest_neighbour(D):
    """Open tour from row 0, always on to the nearest row not yet used; int64 (K,)."""
    K = D.shape[0]
    tour = np.empty(K, dtype=np.int64)
    used = np.zeros(K, dtype=np.bool_)
    tour[0] = 0
    used[0] = True
    for k in range(1, K):
        last = tour[k - 1]
        best, best_d = -1, np.inf
        for j in range(K):
            if not used[j] and (best < 0 or D[last, j] < best_d):
                best, best_d = j, D[last, j]
        tour[k] = best
        used[best] = True
    return tour


@njit(cache=True)
def _two_opt(D, tour):
    """Open-path 2-opt with the first node fixed: reverse tour[i..j] while it shortens."""
    K = len(tour)
    improved = True
    gained = False
    while improved:
        improved = False
        for i in range(1, K - 1):
            a, b = tour[i - 1], tour[i]
            for j in range(i + 1, K):
                c = tour[j]
                delta = D[a, c] - D[a, b]
                if j + 1 < K:
                    d = tour[j + 1]
                    delta += D[b, d] - D[c, d]
                if delta < -1e-9:
                    tour[i:j + 1] = tour[i:j + 1][::-1].copy()
                    improved = True
                    gained = True
                    b = tour[i]
    return gained


@njit(cache=True)
def _or_opt(D, tour, max_len):
    """Move a segment of up to ``max_len`` nodes (either way round) to a better gap."""
    K = len(tour)
    gained = False
    improved = True
    while improved:
        improved = False
        for seg in range(1, max_len + 1):
            for i in range(1, K - seg + 1):
                j = i + seg - 1  # segment tour[i..j]
                p = tour[i - 1]
                n = tour[j + 1] if j + 1 < K else -1
                s0, s1 = tour[i], tour[j]
                remove = D[p, s0] - (D[p, n] if n >= 0 else 0.0)
                if n >= 0:
                    remove += D[s1, n]
                best, best_k, best_rev = 1e-9, -1, False
                for k in range(0, K):
                    if k >= i - 1 and k <= j:
                        continue  # gap (tour[k], tour[k+1]) must lie outside the segment
                    u = tour[k]
                    v = tour[k + 1] if k + 1 < K else -1
                    base = D[u, v] if v >= 0 else 0.0
                    fwd = D[u, s0] + (D[s1, v] if v >= 0 else 0.0) - base
                    rev = D[u, s1] + (D[s0, v] if v >= 0 else 0.0) - base
                    if remove - fwd > best:
                        best, best_k, best_rev = remove - fwd, k, False
                    if remove - rev > best:
                        best, best_k, best_rev = remove - rev, k, True
                if best_k >= 0:
                    segment = tour[i:j + 1].copy()
                    if best_rev:
                        segment = segment[::-1].copy()
                    rest = np.concatenate((tour[:i], tour[j + 1:]))
                    k = best_k if best_k < i else best_k - seg
                    tour[:] = np.concatenate((rest[:k + 1], segment, rest[k + 1:]))
                    improved = True
                    gained = True
                    break
            if improved:
                break
    return gained


def order_tour(D: np.ndarray, max_rounds: int = 50) -> np.ndarray:
    """A short open tour over the rows of ``D`` starting at row 0, shape (K,), int64.

    Nearest neighbour, then 2-opt and Or-opt (segments of 1–3) until neither shortens it.
    ``D`` must be finite (estimate the pairs a limited search did not reach).
    """
    D = np.ascontiguousarray(D, dtype=np.float64)
    if len(D) <= 2:
        return np.arange(len(D), dtype=np.int64)
    tour = _nearest_neighbour(D)
    for _ in range(max_rounds):
        a = _two_opt(D, tour)
        b = _or_opt(D, tour, 3)
        if not (a or b):
            break
    return tour


def plan_order(lattice, stops: np.ndarray, pattern: str,
               limit: float) -> tuple[np.ndarray, Optional[np.ndarray]]:
    """The flying order of the stops (the start, row 0, first).

    Parameters
    ----------
    lattice : Lattice
    stops : ndarray of int64, shape (K,)
        The start node, then the waypoint nodes.
    pattern : {'tour', 'helix'}
        A tour is ordered on the distance matrix; a helix is flown as it was laid out.
    limit : float
        Search limit of the distance matrix, a.

    Returns
    -------
    order : ndarray of int64, shape (K,)
        Indices into ``stops``, ``order[0] == 0``.
    searched : ndarray, shape (K, K), or None
        The distance matrix (:func:`distance_matrix`) for a tour: its finite entries are the
        pairs a search of ``limit`` connects. None for a helix.
    """
    if pattern != "tour":
        return np.arange(len(stops)), None
    D = distance_matrix(lattice, stops, limit)
    return order_tour(tour_costs(D, lattice.positions(stops), limit)), D
