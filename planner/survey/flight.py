"""Flight: the tour flown through the hierarchical loop (:class:`~planner.hierarchy.Flight`),
leg by leg.

The guide to the next waypoint is the chord when it keeps 2 a of clearance, else the planner's
clearance-aware guide from a search stopped a little beyond the leg; proxy targets ℓ ahead
along it, kept in the robot's line of sight (so a blind controller slides around a cell
instead of pushing into it); re-plans when it stalls or strays. A waypoint is visited when the
robot comes within ``visit_radius`` (3 a) of it, on its own leg or before. A leg not done
within its own budget (three times its length at full speed plus 100 steps) is abandoned.

Units: lengths a, times τ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from planner.errors import PlanningError
from planner.global_planner.planner import GlobalPlanner, Snap
from planner.hierarchy import Flight
from planner.survey.config import SurveyConfig


@dataclass
class FlownTour:
    """What flying the tour did.

    Attributes
    ----------
    flight : Flight
        The robot's flight: record (row 0 the start), steps, collisions, re-plans.
    visit_step : ndarray of int64, shape (K,)
        Step at which each waypoint was first visited, -1 if never.
    row_waypoint : ndarray of int64, shape (rows,)
        Tour index of the waypoint the robot was flying to at each record row.
    """

    flight: Flight
    visit_step: np.ndarray
    row_waypoint: np.ndarray


def leg_guide(planner: GlobalPlanner, position: np.ndarray, target: Snap,
              limit: float) -> np.ndarray:
    """Guide of one survey leg, shape (K, 3), a: the straight chord when it keeps the guide's
    clearance (most legs of a survey: no search at all), else the planner's clearance-aware
    guide from a search stopped at ``limit`` a."""
    p = np.asarray(position, dtype=float).reshape(3)
    if planner.vis.feasible(p[None])[0] and planner.vis.visible(
            p, target.point, margin=0.5 * (planner.guide_clearance - 1.0)):
        return np.stack([p, target.point])
    return planner.guide_path(p, target, limit)


def leg_budget(length: float, step: float) -> int:
    """Steps a leg of ``length`` a may take before it is abandoned, at ``step`` a per control
    step: 3× its length at full speed + 100."""
    return int(math.ceil(3.0 * length / max(step, 1e-9))) + 100


def mark_passed(visit: np.ndarray, flown: np.ndarray, first_row: int, waypoints: np.ndarray,
                radius: float) -> None:
    """Mark, in place, the waypoints not yet visited that the rows ``flown`` came within
    ``radius`` a of.

    ``visit`` (K,) int64 holds each waypoint's first visit step (-1: none); ``flown`` (R, 3)
    are the record rows from ``first_row`` on; ``waypoints`` (K, 3), a.
    """
    todo = np.flatnonzero(visit < 0)
    if todo.size and len(flown):
        d = np.linalg.norm(flown[:, None, :] - waypoints[todo][None], axis=-1)
        hit = d <= radius
        rows = np.argmax(hit, axis=0)
        got = hit.any(axis=0)
        visit[todo[got]] = first_row + rows[got]


def fly_tour(world, scene, planner: GlobalPlanner, nodes: np.ndarray, leg_lengths: np.ndarray,
             start_point: np.ndarray, cfg: SurveyConfig, controller: str = "greedy",
             policy=None, seed: int = 0,
             on_step: Optional[Callable[[int], None]] = None) -> FlownTour:
    """Fly to each waypoint in turn, within the survey's step budget.

    Parameters
    ----------
    world : World
    scene : SceneSpec
        Robot and flow.
    planner : GlobalPlanner
    nodes : ndarray of int64, shape (K,)
        Waypoint nodes in flying order.
    leg_lengths : ndarray, shape (K,)
        Smoothed length of the leg to each, a (sizes its budget).
    start_point : ndarray, shape (3,)
        Where the robot starts, a.
    cfg : SurveyConfig
    controller : {'greedy', 'policy'}
    policy : Policy, optional
    seed : int
        Initial heading and Brownian noise.
    on_step : callable, optional
        Called with the step count after each control step.
    """
    loop = cfg.flight_loop()
    wp_pos = planner.lattice.positions(nodes)
    flight = Flight(world, scene, start_point, controller, policy, seed=seed, loop=loop,
                    record=True, on_step=on_step)
    step_length = scene.robot.v_sp * scene.robot.control_dt
    visit = np.full(len(nodes), -1, dtype=np.int64)
    row_leg: list = []  # tour index of the waypoint each record row was flying to
    for k in range(len(nodes)):
        if visit[k] >= 0:
            continue
        remaining = cfg.max_steps - flight.steps
        if remaining <= 0:
            break
        target = Snap(wp_pos[k], int(nodes[k]), 0.0, True)
        # Enough search for the leg and a detour; a robot pushed beyond it gets a full one.
        limit = 2.0 * float(np.linalg.norm(wp_pos[k] - flight.position)) + loop.lookahead
        replan = (lambda p, t=target, lim=limit: leg_guide(planner, p, t, lim))
        try:
            guide = replan(flight.position.copy())
        except PlanningError:  # the robot sits somewhere the lattice cannot place: skip
            continue
        first_row = len(flight.record.t)
        row_leg.extend([k] * (first_row - len(row_leg)))
        arrived = flight.follow(loop.proxies(world, guide), wp_pos[k], replan,
                                cfg.visit_radius,
                                min(remaining, leg_budget(leg_lengths[k], step_length)))
        if arrived is not None:
            visit[k] = arrived
        row_leg.extend([k] * (len(flight.record.t) - len(row_leg)))
        # Waypoints passed on the way count as visited too.
        since = max(first_row - 1, 0)
        mark_passed(visit, np.asarray(flight.record.position[since:]), since, wp_pos,
                    cfg.visit_radius)
    flight.start_record(wp_pos[0])  # no leg flown (no budget): the start is the one frame
    row_leg.extend([len(nodes) - 1] * (len(flight.record.t) - len(row_leg)))
    return FlownTour(flight, visit, np.asarray(row_leg, dtype=np.int64))
