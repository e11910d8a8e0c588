"""Distance legs: the tour's consecutive legs as lattice paths and as the smoothed polylines
whose total is the tour length.

Only the legs the tour flies are built: one lattice path per consecutive pair of stops, walked
from a search out of the leg's first stop. A leg the distance matrix reached is walked from a
search of the matrix's own limit — the same search, so the same path it measured; a leg the
tour had to jump (or a helix leg) from a search just long enough for it, or a full one when a
detour is longer. Each leg is then the straight chord when that is clear, else its lattice
path smoothed against the real geometry; their total is ``tour_length`` and
``lower_bound_time = tour_length / v_sp`` (a robot that only has to come within
``visit_radius`` of each waypoint may cut a corner and beat it by a hair).

Units: lengths a.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from planner.global_planner.planner import GlobalPlanner, Snap
from planner.global_planner.shortest_path import distance_field
from planner.global_planner.smoothing import polyline_length, smooth_path


@dataclass
class TourLegs:
    """The tour, leg by leg (leg k ends at waypoint k; leg 0 starts at the start).

    Attributes
    ----------
    nodes : ndarray of int64, shape (K,)
        Waypoint node ids in flying order.
    lattice_paths : list of ndarray of int64
        ``lattice_paths[k]``: node ids from the previous stop to ``nodes[k]``.
    lengths : ndarray, shape (K,)
        Smoothed length of each leg, a.
    lattice_lengths : ndarray, shape (K,)
        Lattice shortest-path length of each leg, a.
    path : ndarray, shape (M, 3)
        The smoothed legs joined, start to last waypoint, a.
    """

    nodes: np.ndarray
    lattice_paths: list
    lengths: np.ndarray
    lattice_lengths: np.ndarray
    path: np.ndarray

    @property
    def length(self) -> float:
        """Σ lengths, a."""
        return float(self.lengths.sum())


def leg_path(planner: GlobalPlanner, source: int, target: int, limit: float) -> np.ndarray:
    """Lattice node path ``source → target``, int64 (P,): from a search stopped at ``limit``
    a when it gets there, else from the planner's full distance field of ``source``."""
    field = distance_field(planner.lattice, source, limit=float(limit))
    if field.reachable(target):
        return field.path_from_source(target)
    return planner.field(source).path_from_source(target)


def lattice_legs(planner: GlobalPlanner, stops: np.ndarray, order: np.ndarray,
                 searched: Optional[np.ndarray], limit: float,
                 lookahead: float) -> list[np.ndarray]:
    """The lattice path of each consecutive pair of ``stops[order]``, K - 1 of them.

    Parameters
    ----------
    planner : GlobalPlanner
    stops : ndarray of int64, shape (K,)
        Node ids.
    order : ndarray of int64, shape (K,)
        Flying order, indices into ``stops``.
    searched : ndarray, shape (K, K), optional
        The tour's distance matrix: a finite ``searched[a, b]`` is a pair the search of
        ``limit`` from ``stops[a]`` reached.
    limit : float
        That search's limit, a.
    lookahead : float
        ℓ, a: the slack of the short search of a leg the matrix did not reach.
    """
    pos = planner.lattice.positions(stops)
    paths = []
    for a, b in zip(order[:-1], order[1:]):
        if searched is not None and np.isfinite(searched[a, b]):
            reach = limit
        else:
            # Consecutive stops are close (helix) or the tour had to jump: search just far
            # enough for this leg first, in full only when a detour is longer.
            reach = 2.0 * float(np.linalg.norm(pos[b] - pos[a])) + lookahead
        paths.append(leg_path(planner, int(stops[a]), int(stops[b]), reach))
    return paths


def build_legs(planner: GlobalPlanner, stops: np.ndarray, order: np.ndarray,
               searched: Optional[np.ndarray], limit: float, lookahead: float,
               start: Snap) -> TourLegs:
    """Walk and smooth the tour's legs (see the module docstring).

    Parameters
    ----------
    planner : GlobalPlanner
    stops, order, searched, limit, lookahead
        As for :func:`lattice_legs`; ``stops[order[0]]`` is the start's node.
    start : Snap
        The start; a feasible start point begins the first leg (else its node does).
    """
    lat = planner.lattice
    paths = lattice_legs(planner, stops, order, searched, limit, lookahead)
    lengths = np.empty(len(paths))
    lattice_lengths = np.empty(len(paths))
    parts = []
    for k, path in enumerate(paths):
        pts = lat.positions(path)
        lattice_lengths[k] = polyline_length(pts)
        if k == 0 and start.feasible:
            pts = np.concatenate([start.point[None], pts])
        if planner.vis.visible(pts[0], pts[-1]):  # most legs: the chord is clear and exact
            pts = pts[[0, -1]]
        else:
            pts = smooth_path(planner.vis, pts, lat.spacing).points
        lengths[k] = polyline_length(pts)
        parts.append(pts if k == 0 else pts[1:])
    return TourLegs(stops[order[1:]], paths, lengths, lattice_lengths, np.concatenate(parts))
