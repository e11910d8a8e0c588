"""The hierarchical loop (docs/method.md §6, §8): plan globally once, then steer locally every
step.

    plan = global shortest path start → target, and the clearance-aware guide
    repeat up to max_steps control steps:
        proxy  = the guide point one look-ahead ahead of the robot       (global layer)
        action = controller(sensor, proxy)                               (local layer)
        step the robot (Eq. 1, noise, collisions)
        stop when within success_radius (2 a) of the target
        re-plan from the robot's position when it stalls or strays from the guide

The re-plan walks the guide's distance field from the robot's node: no new Dijkstra. The
robot starts with a random heading drawn from the run's seed, as in the evaluation protocol.

What the global layer knows (docs/method.md §6, ``LoopConfig.global_map``): ``cells`` builds
the lattice, the guide and the ``sight`` test around every cell; ``vessel`` builds them on the
vessel alone (:attr:`World.vessel_only`), so the local layer meets each cell only through its
sensor. The simulator always collides with every cell.

:class:`Flight` is the loop itself, one leg at a time (a guide, a target, an arrival radius);
:func:`run_hierarchical` flies one leg to the scene's target, the survey
(:mod:`planner.survey`) one leg per tour waypoint, the free-space studies one leg that holds
the target for the whole budget.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from planner.config import SceneSpec
from planner.errors import LoopConfigError, PlanningError
from planner.geometry.placement import random_unit_vectors
from planner.geometry.world import World
from planner.global_planner.planner import GlobalPlan, GlobalPlanner
from planner.global_planner.replanning import Replanner
from planner.global_planner.waypoints import ProxyWaypoints
from planner.local.controllers import make_controller
from planner.local.estimation import FLOW_KNOWLEDGE, FLOW_WINDOW, Estimator
from planner.local.policy_io import LOCAL_DETOURS, Policy
from planner.sim.dynamics import RobotState, Simulator
from planner.sim.frame import local_frame
from planner.sim.moving_cells import moving_cells_for
from planner.sim.tracking import Tracker

#: Success: within this distance of the final target, a (docs/method.md §8).
SUCCESS_RADIUS = 2.0


@dataclass
class LoopConfig:
    """Knobs of the hierarchical loop, checked once when it is made.

    Raises
    ------
    LoopConfigError
        A knob out of range or not one of its choices; the message starts with the knob's
        name as the command line spells the option (``replan-every: must be >= 0 (got -1)``).
    """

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
    proxy: str = "sight"
    """How the proxy target is chosen along the guide. ``lookahead``: docs/method.md §6 / the
    SI, the first remaining path point at least ℓ from the robot. ``sight`` (default): the
    same, but when a cell or the wall stands between the robot and that point, the farthest
    path point before it that the robot reaches in a straight line, judged by what the global
    layer knows (:attr:`global_map`). A proxy hidden behind a cell pins a robot against it
    (greedy and policy alike); docs/method.md §6 gives what ``sight`` measured on the suites."""
    global_map: str = "cells"
    """What the global layer knows (docs/method.md §6): ``cells`` (the paper's setting) plans
    around every cell; ``vessel`` plans on the vessel alone, as if the cells were never
    imaged. The ``sight`` test is judged by the same map."""
    replan_every: Optional[int] = None
    """Also re-plan from the robot's position every this many control steps (0: only when it
    stalls or strays; None, the default: 10 when cells move and the global layer knows them,
    else 0). With static cells and ``global_map: cells`` a periodic re-plan walks the same
    distance field, so it mostly re-draws the same guide; among moving cells it re-plans
    around the cells where they are now (:class:`~planner.global_planner.replanning.Replanner`)."""
    replan_window: float = 40.0
    """Among moving cells: radius of the re-planner's windowed search about the robot, a."""
    full_replan_every: int = 10
    """Among moving cells: a full search every this many re-plans (the windowed ones between
    use its distance field beyond the window)."""
    local_detour: Optional[str] = None
    """Override the local controller's detour (``none`` | ``sensor``,
    :mod:`planner.local.look`); None, the default: the controller's own (the policy file's,
    ``none`` for greedy and potential)."""
    flow_knowledge: str = "exact"
    """What the controllers are told of the flow (:mod:`planner.local.estimation`): ``exact``
    the true u at the believed position, ``estimated`` the estimate from the tracked
    displacements, ``none`` still fluid."""

    def __post_init__(self) -> None:
        # One check here, so the loop, the evaluation and the command line need none of their
        # own (and cannot drift apart).
        def name(knob: str) -> str:
            return knob.replace("_", "-")

        def whole(knob: str, low: int) -> None:
            value = getattr(self, knob)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise LoopConfigError(f"{name(knob)}: must be a whole number (got {value!r})")
            if value < low:
                raise LoopConfigError(f"{name(knob)}: must be >= {low} (got {value})")
            setattr(self, knob, int(value))

        def positive(knob: str, allow_zero: bool = False) -> None:
            value = getattr(self, knob)
            ok = (isinstance(value, numbers.Real) and not isinstance(value, bool)
                  and math.isfinite(value) and (value >= 0 if allow_zero else value > 0))
            if not ok:
                raise LoopConfigError(f"{name(knob)}: must be {'>= 0' if allow_zero else '> 0'} "
                                      f"(got {value!r})")

        def one_of(knob: str, choices: tuple, optional: bool = False) -> None:
            value = getattr(self, knob)
            if not (value in choices or (optional and value is None)):
                raise LoopConfigError(f"{name(knob)}: expected {', '.join(choices[:-1])} or "
                                      f"{choices[-1]} (got {value!r})")

        whole("max_steps", 0)
        whole("stall_steps", 1)
        whole("full_replan_every", 1)
        if self.replan_every is not None:
            whole("replan_every", 0)
        for knob in ("lookahead", "spacing", "stray_distance", "success_radius",
                     "replan_window"):
            positive(knob)
        positive("stall_advance", allow_zero=True)
        one_of("proxy", PROXY_RULES)
        one_of("global_map", GLOBAL_MAPS)
        one_of("local_detour", LOCAL_DETOURS, optional=True)
        one_of("flow_knowledge", FLOW_KNOWLEDGE)

    def replan_due(self, waypoints: ProxyWaypoints, step: int, every: int) -> bool:
        """Whether to re-plan now, at control step (or frame) ``step``: periodically every
        ``every`` steps (0: never), or because the robot stalled or strayed from the guide."""
        return ((every > 0 and step % every == 0)
                or waypoints.stalled(self.stall_steps, self.stall_advance)
                or waypoints.strayed(self.stray_distance))

    def replan_period(self, moving: bool) -> int:
        """Control steps between periodic re-plans (0: none)."""
        if self.replan_every is not None:
            return self.replan_every
        return MOVING_REPLAN_EVERY if moving and self.global_map == "cells" else 0

    def known_world(self, world: World) -> World:
        """The world the global layer plans in: ``world`` itself, or its vessel alone."""
        return world if self.global_map == "cells" else world.vessel_only

    def proxies(self, world: World, guide, sight=None) -> ProxyWaypoints:
        """The proxy-target generator along ``guide`` under this configuration.

        ``world`` is the real world (the ``sight`` test looks at :meth:`known_world` of it);
        ``guide`` is a :class:`GlobalPlan` (its guide is followed) or a path, shape (K, 3), a;
        ``sight`` replaces the ``sight`` test (points (..., 3) -> clear), e.g. one that looks
        at the cells where they are now.
        """
        clear = None
        if self.proxy == "sight":
            clear = self.known_world(world).feasible if sight is None else sight
        if isinstance(guide, GlobalPlan):
            return guide.waypoints(self.lookahead, clear=clear)
        return ProxyWaypoints(guide, self.lookahead, clear=clear)


#: Periodic re-plan among moving cells when ``--replan-every`` is not given (docs/method.md §6).
MOVING_REPLAN_EVERY = 10

#: Proxy-target rules of :class:`LoopConfig`.
PROXY_RULES = ("sight", "lookahead")
#: What the global layer may know (:attr:`LoopConfig.global_map`).
GLOBAL_MAPS = ("cells", "vessel")


@dataclass
class RunRecord:
    """What one run did, step by step (row k is after control step k; row 0 the start)."""

    t: list = field(default_factory=list)
    position: list = field(default_factory=list)
    observed: list = field(default_factory=list)
    """Row k: where the controller believed the robot to be after control step k (the truth
    unless ``robot.tracking`` is set, :mod:`planner.local.estimation`)."""
    orientation: list = field(default_factory=list)
    action: list = field(default_factory=list)
    proxy: list = field(default_factory=list)
    distance: list = field(default_factory=list)
    collisions: list = field(default_factory=list)
    replans: list = field(default_factory=list)
    cell_centers: list = field(default_factory=list)
    """Row k: the cell centres (M, 3), a, after control step k — only when cells move (empty
    otherwise); the scales are those of the world's cells."""
    cell_axes: list = field(default_factory=list)
    """Row k: the unit cell axes (M, 3) after control step k, only when cells move."""

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in vars(self).items()}


@dataclass
class RunResult:
    """The outcome of one hierarchical run (docs/method.md §9 ``plan`` keys and more)."""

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
    turn_per_step: Optional[float] = None
    """Mean angle between consecutive headings p, rad (None before the first step)."""
    pushes: int = 0
    """Times a moving cell carried the robot along (0 while cells are static)."""
    detour_steps: int = 0
    """Control steps in which the local detour flew a sub-goal round what the sensor showed
    on the way (0 without the detour)."""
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
            "turn_per_step": self.turn_per_step,
            "pushes": self.pushes,
            "detour_steps": self.detour_steps,
        }


def time_ratio(steps: int, control_dt: float, v_sp: float, length: float) -> Optional[float]:
    """``steps × control_dt × v_sp / L_sp``: 1 is a robot that never turns, bumps or drifts."""
    if v_sp <= 0 or length <= 0:
        return None
    return steps * control_dt * v_sp / length


class Flight:
    """One robot flown through the hierarchical loop, leg after leg.

    The piece of :func:`run_hierarchical` that the survey and the studies reuse: it owns the
    simulator, the controller, the seeded generator, the robot's state and the per-step
    record, and :meth:`follow` steers the robot along one guide toward one target. A survey
    calls :meth:`follow` once per tour waypoint; the record, step count and collisions run on
    across legs.

    Parameters
    ----------
    world : World
    scene : SceneSpec
        Robot, flow and how the cells move (``rbc.motion``: moving cells draw their noise from
        their own stream of ``seed``, so the same seed moves them alike under every controller
        until a robot holds one back); start and target are not used: every leg names its own.
    start : array_like, shape (3,)
        Initial robot centre, a (a feasible point or a lattice node).
    controller : {'policy', 'greedy', 'potential'}
    policy : Policy, optional
        Defaults to the shipped policy.
    seed : int
        Seeds the initial heading (drawn first) and then the Brownian noise.
    loop : LoopConfig, optional
        Look-ahead and re-plan triggers.
    record : bool
        Keep the per-step :class:`RunRecord`.
    on_step : callable, optional
        Called with the total step count after every control step.

    Attributes
    ----------
    state : RobotState
    believed : ndarray, shape (3,)
        Where the controllers and the re-planner believe the robot is, a: the truth, or with
        ``robot.tracking`` the tracker's report carried forward
        (:class:`~planner.local.estimation.Estimator`).
    known_flow : ndarray, shape (3,)
        The flow they are told of there, a/τ (``loop.flow_knowledge``).
    steps : int
        Control steps flown so far, all legs.
    replans : int
    travelled : float
        Length of the trajectory, a.
    turned : float
        Sum over control steps of the angle between the headings before and after, rad.
    pushes : int
        Substeps in which a moving cell carried the robot.
    moving : bool
        Whether the cells move.
    record : RunRecord or None
        Row k is after control step k; row 0 the start (written by the first :meth:`follow`).
    """

    def __init__(self, world: World, scene: SceneSpec, start, controller: str = "policy",
                 policy: Optional[Policy] = None, seed: int = 0,
                 loop: Optional[LoopConfig] = None, record: bool = True,
                 on_step: Optional[Callable[[int], None]] = None):
        self.loop = loop or LoopConfig()
        self.controller = controller
        cells = moving_cells_for(scene, world, seed)
        self.moving = cells is not None
        self.sim = Simulator(world, scene.robot, scene.flow, cells=cells)
        self.ctrl = make_controller(controller, self.sim, policy, self.loop.local_detour)
        self.rng = np.random.default_rng(seed)
        self.state = RobotState.create(np.asarray(start, dtype=float).reshape(3)[None],
                                       random_unit_vectors(self.rng, 1))
        self.record = RunRecord() if record else None
        self.on_step = on_step
        self.steps = 0
        tracking = scene.robot.tracking
        self.tracker = None if tracking.perfect else Tracker(tracking, seed)
        self.dt = scene.robot.control_dt
        self.estimator = Estimator(scene.robot.v_sp, FLOW_WINDOW * self.dt)
        self._believed_at = -1
        self._believe()
        self.replans = 0
        self.travelled = 0.0
        self.turned = 0.0
        self.pushes = 0
        self.proxy = self.position.copy()

    @property
    def world(self) -> World:
        """The world now: with moving cells, the snapshot after the last step."""
        return self.sim.world

    def sight(self, points: np.ndarray) -> np.ndarray:
        """Whether robot centres would be feasible among the cells where they are now."""
        return self.sim.world.feasible(points)

    @property
    def detour_steps(self) -> int:
        """Control steps in which the local detour flew a sub-goal (0 without the detour)."""
        return self.ctrl.detour_steps

    @property
    def turn_per_step(self) -> Optional[float]:
        """Mean angle between consecutive headings, rad: how much the robot weaves."""
        return self.turned / self.steps if self.steps else None

    @property
    def position(self) -> np.ndarray:
        """The robot's centre, shape (3,), a (a view)."""
        return self.state.positions[0]

    def _believe(self) -> None:
        """What the controllers know at the step count now: :attr:`believed` and
        :attr:`known_flow` (once per step)."""
        if self._believed_at == self.steps:
            return
        self._believed_at = self.steps
        truth = self.state.positions
        seen, taken = ((truth.copy(), self.steps) if self.tracker is None
                       else self.tracker.report(self.steps, truth))
        self.estimator.measure(taken * self.dt, seen)
        knowledge, time = self.loop.flow_knowledge, self.state.time
        if knowledge == "estimated":
            flow = self.estimator.flow()
        elif knowledge == "none":
            flow = np.zeros_like(seen)
        else:  # over the steps since the measurement: the pulse's mean over them
            since = (self.steps - taken) * self.dt
            flow = (self.sim.flow_velocity(seen) * self.sim.flow.factor(taken * self.dt, since)
                    if since > 0 else self.sim.flow_velocity(seen, time))
        believed = self.estimator.position(self.steps * self.dt, flow)
        if knowledge == "exact" and taken != self.steps:
            flow = self.sim.flow_velocity(believed, time)
        self.believed, self.known_flow = believed[0], flow[0]

    def distance(self, target) -> float:
        """Euclidean distance from the robot to ``target``, a."""
        return float(np.linalg.norm(self.position - np.asarray(target, dtype=float)))

    def _log(self, action, target, replanned: bool) -> None:
        rec = self.record
        if rec is None:
            return
        rec.t.append(self.state.time)
        rec.position.append(self.position.copy())
        rec.observed.append(self.believed.copy())
        rec.orientation.append(self.state.orientations[0].copy())
        rec.action.append(np.asarray(action, dtype=float).copy())
        rec.proxy.append(np.asarray(self.proxy, dtype=float).copy())
        rec.distance.append(self.distance(target))
        rec.collisions.append(int(self.state.collisions[0]))
        rec.replans.append(bool(replanned))
        if self.moving:
            rec.cell_centers.append(self.sim.cells.centers.copy())
            rec.cell_axes.append(self.sim.cells.axes.copy())

    def start_record(self, target) -> None:
        """Write row 0 (the start, zero action, distance to ``target``) if nothing is
        recorded yet."""
        if self.record is not None and not self.record.t:
            self._log(np.zeros(2), np.asarray(target, dtype=float).reshape(3), False)

    def follow(self, waypoints: ProxyWaypoints, target, replan: Callable[[np.ndarray], np.ndarray],
               radius: float, max_steps: int, hold: bool = False) -> Optional[int]:
        """Steer along ``waypoints`` until within ``radius`` of ``target`` or out of steps.

        Parameters
        ----------
        waypoints : ProxyWaypoints
            Proxy targets along the leg's guide (its last point is ``target``).
        target : array_like, shape (3,)
            The leg's target, a.
        replan : callable
            ``replan(position (3,)) -> path (K, 3)``: a fresh guide from the robot's position
            when it stalls or strays; a :class:`PlanningError` keeps the old guide.
        radius : float
            Arrival radius, a.
        max_steps : int
            Control steps this leg may take.
        hold : bool
            Keep flying toward the target for the whole budget after arriving (the SI's
            "navigation and localization" runs); no re-plans once it has arrived.

        Returns
        -------
        int or None
            The total step count at the first arrival (0 if the robot started there), or None.
        """
        target = np.asarray(target, dtype=float).reshape(3)
        loop = self.loop
        every = loop.replan_period(self.moving)
        self._believe()
        self.proxy = waypoints.update(self.believed)
        self.ctrl.reset()  # a new leg: no frame carried over from the last one
        self.start_record(target)
        arrived = self.steps if self.distance(target) <= radius else None
        budget = self.steps + max(int(max_steps), 0)
        while (arrived is None or hold) and self.steps < budget:
            before = self.position.copy()
            heading = self.state.orientations[0].copy()
            turn = self.ctrl.turns(self.believed[None], self.state.orientations,
                                   self.proxy[None], flow=self.known_flow[None])
            self.sim.step_turns(self.state, turn, self.rng)
            self.estimator.flew(self.steps * self.dt, (self.steps + 1) * self.dt, heading[None],
                                self.state.orientations)
            self.pushes = int(self.state.pushes[0])
            self.steps += 1
            self._believe()
            self.travelled += float(np.linalg.norm(self.position - before))
            cos = float(np.dot(heading, self.state.orientations[0]))
            self.turned += math.acos(min(1.0, max(-1.0, cos)))
            inside = self.distance(target) <= radius
            if inside and arrived is None:
                arrived = self.steps
            replanned = False
            if not inside or hold:
                self.proxy = waypoints.update(self.believed)
                if arrived is None and loop.replan_due(waypoints, self.steps, every):
                    try:
                        waypoints.replace_path(replan(self.believed.copy()))
                        self.proxy = waypoints.update(self.believed)
                        self.replans += 1
                        replanned = True
                    except PlanningError:  # a position the lattice cannot place: keep the guide
                        pass
            # The record keeps (w1, w2) in the authors' frame of p at the step's start, the
            # frame `simulate --actions` takes, so a trajectory replays open loop.
            a1, a2 = local_frame(heading[None])
            self._log([float(turn[0] @ a1[0]), float(turn[0] @ a2[0])], target, replanned)
            if self.on_step is not None:
                self.on_step(self.steps)
        return arrived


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
    vessel_planner: Optional[GlobalPlanner] = None,
) -> RunResult:
    """Fly one robot from ``scene.start`` to ``scene.target``.

    When the scene's cells move (``rbc.motion``) they move with the robot, and with
    ``global_map: cells`` the loop re-plans around them where they are now (every
    :meth:`LoopConfig.replan_period` steps and when the robot stalls or strays) on a
    :class:`~planner.global_planner.replanning.Replanner`; the ``sight`` test looks at them
    where they are now. The plan's lengths are those of the cells at the start.

    Parameters
    ----------
    world : World
    scene : SceneSpec
        Robot, flow, start and target.
    controller : {'policy', 'greedy', 'potential'}
    policy : Policy, optional
        Defaults to the shipped policy.
    seed : int
        Seeds the initial heading and the Brownian noise: same seed, same trajectory.
    loop : LoopConfig, optional
    planner : GlobalPlanner, optional
        Reuse a lattice built for ``loop.known_world(world)`` (evaluation runs every
        controller on one).
    plan : GlobalPlan, optional
        Reuse a plan for exactly this start and target, made on ``loop.known_world(world)``.
    record : bool
        Keep the per-step record (for files and pictures).
    on_step : callable, optional
        Called with the step number after every control step (progress bars).
    vessel_planner : GlobalPlanner, optional
        Among moving cells: a planner on the vessel alone (``world.vessel_only``) for the
        re-planner to reuse (evaluation runs every seed on one).

    Raises
    ------
    PlanningError
        Infeasible or unreachable target, start far from the lattice, lattice too large.
    """
    loop = loop or LoopConfig()
    if plan is None:
        if planner is None:
            planner = GlobalPlanner.build(loop.known_world(world), loop.spacing,
                                          endpoints=(scene.start, scene.target))
        plan = planner.plan(scene.start, scene.target, guide=True, lookahead=loop.lookahead)
    target = np.asarray(scene.target, dtype=float)
    start = plan.start_snap.point if plan.start_snap.feasible else plan.lattice_path[0]
    flight = Flight(world, scene, start, controller, policy, seed=seed, loop=loop,
                    record=record, on_step=on_step)
    replan, sight = plan.replan, None
    if flight.moving and loop.global_map == "cells":
        replanner = Replanner(world, scene.target, loop.spacing, window=loop.replan_window,
                              full_every=loop.full_replan_every,
                              endpoints=(scene.start, scene.target), planner=vessel_planner)

        def replan(position: np.ndarray) -> np.ndarray:
            now = flight.world
            return replanner.replan(position, cells=now.cells, world=now)

        sight = flight.sight
    arrived = flight.follow(loop.proxies(world, plan, sight=sight), target, replan,
                            loop.success_radius, loop.max_steps)
    reached = arrived is not None
    steps = flight.steps
    dt = scene.robot.control_dt
    return RunResult(
        reached=bool(reached),
        steps=steps,
        time=steps * dt,
        final_distance=flight.distance(target),
        path_length=float(plan.length),
        lattice_length=float(plan.lattice_length),
        time_ratio=time_ratio(steps, dt, scene.robot.v_sp, plan.length) if reached else None,
        collisions=int(flight.state.collisions[0]),
        replans=flight.replans,
        trajectory_length=flight.travelled,
        controller=controller,
        plan=plan,
        record=flight.record,
        turn_per_step=flight.turn_per_step,
        pushes=flight.pushes,
        detour_steps=flight.detour_steps,
    )
