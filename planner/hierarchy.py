"""The hierarchical loop (SPEC §6, §8): plan globally once, then steer locally every step.

    plan = global shortest path start → target, and the clearance-aware guide
    repeat up to max_steps control steps:
        proxy  = the guide point one look-ahead ahead of the robot       (global layer)
        action = controller(sensor, proxy)                               (local layer)
        step the robot (Eq. 1, noise, collisions)
        stop when within success_radius (2 a) of the target
        re-plan from the robot's position when it stalls or strays from the guide

The re-plan walks the guide's distance field from the robot's node: no new Dijkstra. The
robot starts with a random heading drawn from the run's seed, as in the evaluation protocol.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from planner.config import SceneSpec
from planner.errors import PlanningError
from planner.geometry.placement import random_unit_vectors
from planner.geometry.world import World
from planner.global_planner.planner import GlobalPlan, GlobalPlanner
from planner.local.controllers import make_controller
from planner.local.policy_io import Policy
from planner.sim.dynamics import RobotState, Simulator

#: Success: within this distance of the final target, a (SPEC §8).
SUCCESS_RADIUS = 2.0


@dataclass
class LoopConfig:
    """Knobs of the hierarchical loop."""

    max_steps: int = 500
    """Control-step budget."""
    lookahead: float = 12.0
    """ℓ, a: how far ahead along the guide the proxy target sits."""
    spacing: float = 1.0
    """Lattice spacing h, a."""
    stall_steps: int = 25
    """Re-plan when the robot gained less than ``stall_advance`` along the guide in this many
    steps (it moves 2 a per step when unobstructed)."""
    stall_advance: float = 4.0
    """a."""
    stray_distance: float = 6.0
    """Re-plan when the robot is farther than this from the guide, a."""
    success_radius: float = SUCCESS_RADIUS
    """a."""


@dataclass
class RunRecord:
    """What one run did, step by step (row k is after control step k; row 0 the start)."""

    t: list = field(default_factory=list)
    position: list = field(default_factory=list)
    orientation: list = field(default_factory=list)
    action: list = field(default_factory=list)
    proxy: list = field(default_factory=list)
    distance: list = field(default_factory=list)
    collisions: list = field(default_factory=list)
    replans: list = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in vars(self).items()}


@dataclass
class RunResult:
    """The outcome of one hierarchical run (SPEC §9 ``plan`` keys and more)."""

    reached: bool
    steps: int
    time: float
    final_distance: float
    path_length: float
    lattice_length: float
    time_ratio: Optional[float]
    collisions: int
    replans: int
    trajectory_length: float
    controller: str
    plan: GlobalPlan = field(repr=False)
    record: Optional[RunRecord] = field(default=None, repr=False)

    def summary(self) -> dict:
        return {
            "reached": self.reached,
            "steps": self.steps,
            "time": self.time,
            "final_distance": self.final_distance,
            "path_length": self.path_length,
            "lattice_length": self.lattice_length,
            "time_ratio": self.time_ratio,
            "collisions": self.collisions,
            "replans": self.replans,
            "trajectory_length": self.trajectory_length,
            "controller": self.controller,
        }


def time_ratio(steps: int, control_dt: float, v_sp: float, length: float) -> Optional[float]:
    """``steps × control_dt × v_sp / L_sp``: 1 is a robot that never turns, bumps or drifts."""
    if v_sp <= 0 or length <= 0:
        return None
    return steps * control_dt * v_sp / length


def run_hierarchical(
    world: World,
    scene: SceneSpec,
    controller: str = "policy",
    policy: Optional[Policy] = None,
    seed: int = 0,
    loop: Optional[LoopConfig] = None,
    planner: Optional[GlobalPlanner] = None,
    plan: Optional[GlobalPlan] = None,
    record: bool = True,
    on_step: Optional[Callable[[int], None]] = None,
) -> RunResult:
    """Fly one robot from ``scene.start`` to ``scene.target``.

    Parameters
    ----------
    world : World
    scene : SceneSpec
        Robot, flow, start and target.
    controller : {'policy', 'greedy'}
    policy : Policy, optional
        Defaults to the shipped policy.
    seed : int
        Seeds the initial heading and the Brownian noise: same seed, same trajectory.
    loop : LoopConfig, optional
    planner : GlobalPlanner, optional
        Reuse a lattice built for this world (evaluation runs both controllers on one).
    plan : GlobalPlan, optional
        Reuse a plan for exactly this start and target.
    record : bool
        Keep the per-step record (for files and pictures).
    on_step : callable, optional
        Called with the step number after every control step (progress bars).

    Raises
    ------
    PlanningError
        Infeasible or unreachable target, start far from the lattice, lattice too large.
    """
    loop = loop or LoopConfig()
    if plan is None:
        if planner is None:
            planner = GlobalPlanner.build(world, loop.spacing,
                                          endpoints=(scene.start, scene.target))
        plan = planner.plan(scene.start, scene.target, guide=True, lookahead=loop.lookahead)
    sim = Simulator(world, scene.robot, scene.flow)
    ctrl = make_controller(controller, sim, policy)
    rng = np.random.default_rng(seed)
    target = np.asarray(scene.target, dtype=float)
    start = plan.start_snap.point if plan.start_snap.feasible else plan.lattice_path[0]
    state = RobotState.create(np.asarray(start)[None], random_unit_vectors(rng, 1))
    waypoints = plan.waypoints(loop.lookahead)
    rec = RunRecord() if record else None

    def log(action, proxy, replanned: bool) -> None:
        if rec is None:
            return
        rec.t.append(state.time)
        rec.position.append(state.positions[0].copy())
        rec.orientation.append(state.orientations[0].copy())
        rec.action.append(np.asarray(action, dtype=float).copy())
        rec.proxy.append(np.asarray(proxy, dtype=float).copy())
        rec.distance.append(float(np.linalg.norm(state.positions[0] - target)))
        rec.collisions.append(int(state.collisions[0]))
        rec.replans.append(bool(replanned))

    proxy = waypoints.update(state.positions[0])
    log(np.zeros(2), proxy, False)
    reached = float(np.linalg.norm(state.positions[0] - target)) <= loop.success_radius
    replans = 0
    steps = 0
    travelled = 0.0
    while not reached and steps < loop.max_steps:
        before = state.positions[0].copy()
        action = ctrl.act(state.positions, state.orientations, proxy[None])
        sim.step(state, action, rng)
        steps += 1
        travelled += float(np.linalg.norm(state.positions[0] - before))
        reached = float(np.linalg.norm(state.positions[0] - target)) <= loop.success_radius
        replanned = False
        if not reached:
            proxy = waypoints.update(state.positions[0])
            if waypoints.stalled(loop.stall_steps, loop.stall_advance) or waypoints.strayed(
                loop.stray_distance
            ):
                try:
                    waypoints.replace_path(plan.replan(state.positions[0]))
                    proxy = waypoints.update(state.positions[0])
                    replans += 1
                    replanned = True
                except PlanningError:  # a position the lattice cannot place: keep the guide
                    pass
        log(action[0], proxy, replanned)
        if on_step is not None:
            on_step(steps)

    dt = scene.robot.control_dt
    return RunResult(
        reached=bool(reached),
        steps=steps,
        time=steps * dt,
        final_distance=float(np.linalg.norm(state.positions[0] - target)),
        path_length=float(plan.length),
        lattice_length=float(plan.lattice_length),
        time_ratio=time_ratio(steps, dt, scene.robot.v_sp, plan.length) if reached else None,
        collisions=int(state.collisions[0]),
        replans=replans,
        trajectory_length=travelled,
        controller=controller,
        plan=plan,
        record=rec,
    )

