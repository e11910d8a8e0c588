"""``run_survey``: the survey, top to bottom (see :mod:`planner.survey` for each step).

Units: lengths a, times τ.
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import replace
from typing import Callable, Optional

import numpy as np

from planner.config import FlowKind
from planner.global_planner.planner import GlobalPlanner
from planner.local.policy_io import load_policy
from planner.survey.config import SurveyConfig, SurveyError
from planner.survey.coverage import frame_directions, sensor_coverage
from planner.survey.flight import fly_tour
from planner.survey.legs import build_legs
from planner.survey.result import SurveyResult
from planner.survey.tour import plan_order
from planner.survey.waypoints import component_mask, place_stops


def run_survey(world, scene, controller: str = "greedy", policy=None, seed: int = 0,
               config: Optional[SurveyConfig] = None, planner: Optional[GlobalPlanner] = None,
               on_step: Optional[Callable[[int], None]] = None,
               on_stage: Optional[Callable[[str], None]] = None) -> SurveyResult:
    """Survey a vessel from ``scene.start``.

    Parameters
    ----------
    world : World
        A vessel (free space has no volume to survey).
    scene : SceneSpec
        Robot, flow and start (the scene's target is not used).
    controller : {'greedy', 'policy'}
    policy : Policy, optional
        For 'policy'; default the shipped model. Its sensor (width, pixel) sizes the frames
        that count for the coverage; the greedy controller counts the sensor of
        docs/method.md §3.
    seed : int
        Initial heading and Brownian noise.
    config : SurveyConfig, optional
    planner : GlobalPlanner, optional
        A lattice of this world to reuse (built with ``upper=False`` when absent: a survey
        runs many searches).
    on_step : callable, optional
        Called with the step count after each control step.
    on_stage : callable, optional
        Called with a short description as each stage starts (progress displays).

    Raises
    ------
    SurveyError, PlanningError
        Free space, bad options, a start the lattice cannot place.
    """
    cfg = config or SurveyConfig()
    if controller == "policy":
        policy = policy if policy is not None else load_policy()
        # The frames that count are the ones the policy sees.
        cfg = replace(cfg, sensor_width=policy.network.sensor_width,
                      sensor_pixel=policy.sensor_pixel)
    cfg.validate()
    if world.vessel.is_free:
        raise SurveyError("survey: free space is unbounded; give a vessel (straight or curved)")
    stage = _Stages(on_stage)

    with stage("lattice", "building the lattice"):
        if planner is None:
            # With --global-map vessel the tour is planned on the vessel alone; the robot
            # still meets every cell (coverage then counts the cells' insides as volume too).
            planner = GlobalPlanner.build(cfg.loop.known_world(world), cfg.loop.spacing,
                                          upper=False)
        lat = planner.lattice
        start = planner.snap(scene.start, "start")
        members = component_mask(lat, start.node)  # the part of the vessel the robot can reach

    with stage("tour", "planning the tour"):
        stops = place_stops(lat, members, start.node, cfg, world.vessel)  # start first
        order, searched = plan_order(lat, stops, cfg.pattern, cfg.search_limit)
        legs = build_legs(planner, stops, order, searched, cfg.search_limit, cfg.loop.lookahead,
                          start)
    start_point = start.point if start.feasible else lat.positions(start.node)

    with stage("flight", "flying the tour"):
        flown = fly_tour(world, scene, planner, legs.nodes, legs.lengths, start_point, cfg,
                         controller, policy, seed, on_step)
    flight = flown.flight

    with stage("coverage", "measuring coverage"):
        rec = flight.record.arrays()
        flow = None
        if scene.flow.kind != FlowKind.NONE:  # a pulsing flow as each step flew it
            flow = flight.sim.flow_velocity(rec["position"]) * np.asarray(
                scene.flow.factor(rec["t"], scene.robot.control_dt)).reshape(-1, 1)
        directions = frame_directions(rec["orientation"], flow, scene.robot.v_sp)
        seen, new = sensor_coverage(lat, rec["position"], directions, cfg.reach)

    covered = int(seen.sum())
    reachable = int(members.sum())
    robot = scene.robot
    return SurveyResult(
        coverage=covered / lat.nodes,
        coverage_reachable=int(np.count_nonzero(seen & members)) / reachable,
        waypoints=lat.positions(legs.nodes),
        visit_step=flown.visit_step,
        leg_lengths=legs.lengths,
        leg_lattice_lengths=legs.lattice_lengths,
        tour_path=legs.path,
        coverage_curve=np.cumsum(new) / lat.nodes,
        row_waypoint=flown.row_waypoint,
        record=flight.record,
        steps=flight.steps,
        time=flight.steps * robot.control_dt,
        collisions=int(flight.state.collisions[0]),
        replans=flight.replans,
        tour_length=legs.length,
        lower_bound_time=legs.length / robot.v_sp if robot.v_sp > 0 else math.inf,
        trajectory_length=flight.travelled,
        nodes=lat.nodes,
        reachable_nodes=reachable,
        covered_nodes=covered,
        pattern=cfg.pattern,
        controller=controller,
        seed=seed,
        config=cfg,
        start=np.asarray(start_point, dtype=float),
        seconds=stage.seconds,
    )


class _Stages:
    """Announces each stage to ``on_stage`` as it starts and keeps its wall time, s."""

    def __init__(self, on_stage: Optional[Callable[[str], None]]):
        self.on_stage = on_stage or (lambda _: None)
        self.seconds: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str, description: str):
        self.on_stage(description)
        t0 = time.perf_counter()
        yield
        self.seconds[name] = time.perf_counter() - t0
