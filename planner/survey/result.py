"""What a survey did: :class:`SurveyResult` and its JSON summary.

Units: lengths a, times τ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from planner.hierarchy import RunRecord
from planner.survey.config import SurveyConfig


@dataclass
class SurveyResult:
    """What a survey did.

    Attributes
    ----------
    coverage : float
        Fraction of all feasible lattice nodes seen by at least one sensor frame.
    coverage_reachable : float
        The same over the start's connected component.
    waypoints : ndarray, shape (K, 3)
        The survey waypoints in tour order, a.
    visit_step : ndarray of int64, shape (K,)
        Step at which each waypoint was first visited, -1 if never.
    leg_lengths, leg_lattice_lengths : ndarray, shape (K,)
        Smoothed and lattice shortest-path lengths of the leg ending at each waypoint, a.
    tour_path : ndarray, shape (M, 3)
        The tour's smoothed shortest path, start to last waypoint, a.
    coverage_curve : ndarray, shape (steps + 1,)
        Coverage after each recorded frame (row 0: the start).
    row_waypoint : ndarray of int64, shape (steps + 1,)
        Tour index of the waypoint the robot was flying to at each record row.
    record : RunRecord
        The flight, step by step.
    steps, time, collisions, replans
        Control steps, τ, collisions, re-plans.
    tour_length : float
        Σ leg_lengths, a.
    lower_bound_time : float
        tour_length / v_sp, τ.
    trajectory_length : float
        Length of the robot's trajectory, a.
    nodes, reachable_nodes, covered_nodes : int
        Feasible lattice nodes: all, in the start's component, seen by a frame.
    pattern, controller, seed, config
        What was asked.
    start : ndarray, shape (3,)
        Where the robot started, a.
    seconds : dict
        Wall time of each stage, s (not in :meth:`summary`: the same scene, seed and options
        give the same JSON).
    """

    coverage: float
    coverage_reachable: float
    waypoints: np.ndarray
    visit_step: np.ndarray
    leg_lengths: np.ndarray
    leg_lattice_lengths: np.ndarray
    tour_path: np.ndarray
    coverage_curve: np.ndarray
    row_waypoint: np.ndarray
    record: RunRecord = field(repr=False)
    steps: int = 0
    time: float = 0.0
    collisions: int = 0
    replans: int = 0
    tour_length: float = 0.0
    lower_bound_time: float = math.inf
    trajectory_length: float = 0.0
    nodes: int = 0
    reachable_nodes: int = 0
    covered_nodes: int = 0
    pattern: str = "tour"
    controller: str = "greedy"
    seed: int = 0
    config: SurveyConfig = field(default_factory=SurveyConfig)
    start: np.ndarray = field(default_factory=lambda: np.zeros(3))
    seconds: dict = field(default_factory=dict)

    @property
    def visited(self) -> int:
        return int(np.count_nonzero(self.visit_step >= 0))

    @property
    def time_ratio(self) -> Optional[float]:
        """time / lower_bound_time (None without a tour)."""
        if not (self.lower_bound_time > 0 and math.isfinite(self.lower_bound_time)):
            return None
        return self.time / self.lower_bound_time

    def time_to(self, fraction: float) -> Optional[float]:
        """When the coverage first reached ``fraction``, τ (None if it never did)."""
        hit = np.flatnonzero(self.coverage_curve >= fraction)
        return float(self.record.t[hit[0]]) if hit.size else None

    def summary(self) -> dict:
        """JSON-ready figures: the docs/method.md §9 ``survey`` keys and more."""
        cfg = self.config
        return {
            "coverage": self.coverage,
            "waypoints": int(len(self.waypoints)),
            "visited": self.visited,
            "steps": self.steps,
            "time": self.time,
            "lower_bound_time": self.lower_bound_time,
            "time_ratio": self.time_ratio,
            "coverage_reachable": self.coverage_reachable,
            "time_to_95": self.time_to(0.95),
            "tour_length": self.tour_length,
            "tour_lattice_length": float(np.sum(self.leg_lattice_lengths)),
            "trajectory_length": self.trajectory_length,
            "collisions": self.collisions,
            "replans": self.replans,
            "nodes": self.nodes,
            "reachable_nodes": self.reachable_nodes,
            "covered_nodes": self.covered_nodes,
            "pattern": self.pattern,
            "controller": self.controller,
            "seed": self.seed,
            "start": [float(v) for v in self.start],
            "waypoint_spacing": cfg.cell,
            "visit_radius": cfg.visit_radius,
            "sensor_reach": cfg.reach,
            "max_steps": cfg.max_steps,
        }
