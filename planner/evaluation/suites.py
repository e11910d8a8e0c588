"""The evaluation protocol of docs/method.md §8, as data.

Each suite expands into *cases*: one scene layout, start, target and seed per run. A case is a
pure function of (suite, configuration, seed), so any runner (serial or parallel) rebuilds the
same world from its spec and gets the same result.

Seeds: run i of a configuration uses noise/heading seed i and, in vessels with cells, cell
layout seed ``1000 + i``; the placement keeps the start and the target clear of cells (the
protocol asks where the robot can go, not whether a cell happens to sit on the target). So
``blind/R50-f10`` seed i flies the cells of ``straight/R50-f10`` seed i.

A suite may carry its own global map and proxy rule (docs/method.md §6): the sensing suites
``occluded`` and ``blind`` plan on the vessel alone, ``lookahead`` hands over the SI's
proxies; the others take what the caller asks for.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Iterator, Optional

import numpy as np

from planner.config import (CellSpec, FlowKind, FlowSpec, PulsatileSpec, RbcSpec, RobotSpec,
                            SceneSpec, TrackingSpec, VesselSpec, default_endpoints, load_scene)
from planner.config.specs import MotionKind, MotionSpec
from planner.evaluation.compare import standard_error

FREE_TARGETS = [tuple(30.0 * np.array(s)) for s in itertools.product((1, -1), repeat=3)]
#: occluded: start-to-target distance and the blocking cell's scale (docs/method.md §8).
OCCLUDED_DISTANCE = 24.0
OCCLUDED_SCALE = 2.0


@dataclass(frozen=True)
class Case:
    """One run: the scene, the seed, the step budget, and the keep-clear points."""

    suite: str
    config: str
    seed: int
    scene: SceneSpec
    max_steps: int
    global_map: Optional[str] = None
    """The suite's own global map (None: the caller's)."""
    proxy: Optional[str] = None
    """The suite's own proxy rule (None: the caller's)."""
    flow_knowledge: Optional[str] = None
    """What the suite tells the controllers of the flow (None: the caller's)."""

    @property
    def name(self) -> str:
        return f"{self.suite}/{self.config}"


@dataclass(frozen=True)
class Suite:
    """A named family of configurations, each run ``runs`` times by default.

    ``configs`` holds ``(name, make)`` pairs, ``make(i)`` the scene of run i, or
    ``(name, make, budget)`` where one configuration has its own step budget, or
    ``(name, make, budget, global_map)`` where it has its own global map too, or
    ``(name, make, budget, global_map, flow_knowledge[, runs])`` (``runs``: this
    configuration's own default number of runs).
    ``global_map`` and ``proxy`` are the suite's own settings (None: the caller's).
    """

    name: str
    description: str
    budget: int
    default_runs: int
    configs: tuple = field(default_factory=tuple)
    global_map: Optional[str] = None
    proxy: Optional[str] = None

    def cases(self, runs: Optional[int] = None) -> Iterator[Case]:
        n = self.default_runs if runs is None else runs
        for config_name, make, *more in self.configs:
            budget = more[0] if more else self.budget
            global_map = more[1] if len(more) > 1 and more[1] else self.global_map
            knowledge = more[2] if len(more) > 2 else None
            count = more[3] if len(more) > 3 and runs is None else n
            for i in range(count):
                yield Case(self.name, config_name, i, make(i), budget, global_map, self.proxy,
                           knowledge)


def _robot(**kw) -> RobotSpec:
    return replace(RobotSpec(), **kw)


def random_direction(seed: int) -> np.ndarray:
    """A unit vector drawn from ``seed`` (flow directions of the free-space suites and S5)."""
    v = np.random.default_rng(10_000 + seed).standard_normal(3)
    return v / np.linalg.norm(v)


def _free_configs(robot=None, flow_speed=None, label="", extra=()):
    """One configuration per free-8 target (its signs end the name); ``extra`` follows the
    make in each tuple (budget, global map, flow knowledge)."""
    configs = []
    for t, target in enumerate(FREE_TARGETS):
        def make(i: int, t=t):
            flow = FlowSpec()
            if flow_speed is not None:
                flow = FlowSpec(FlowKind.UNIFORM, tuple(flow_speed * random_direction(8 * i + t)))
            return SceneSpec(vessel=VesselSpec("free"), robot=robot or RobotSpec(), flow=flow,
                             start=(0.0, 0.0, 0.0), target=target)
        sign = "".join("+" if c > 0 else "-" for c in target)
        configs.append((f"{label}{sign}", make, *extra))
    return tuple(configs)


def _vessel_config(vessel: VesselSpec, fraction: float, flow: Optional[FlowSpec] = None,
                   motion: Optional[MotionSpec] = None):
    start, target = default_endpoints(vessel)

    def make(i: int) -> SceneSpec:
        rbc = RbcSpec(fraction, RbcSpec().scale, 1000 + i) if fraction > 0 else RbcSpec()
        if motion is not None:
            rbc = replace(rbc, motion=motion)
        return SceneSpec(vessel=vessel, rbc=rbc, flow=flow or FlowSpec(), start=start,
                         target=target)
    return make


#: Step budgets of the straight and curved suites (docs/method.md §8).
STRAIGHT_BUDGET = 500
CURVED_BUDGET = 800


def _straight(cases=((50, 0.0), (50, 0.05), (50, 0.10), (25, 0.10), (12, 0.10)), budget=None):
    out = []
    for radius, fraction in cases:
        vessel = VesselSpec("straight", radius=radius, length=500)
        config = (f"R{radius}-f{round(100 * fraction):02d}", _vessel_config(vessel, fraction))
        out.append(config if budget is None else config + (budget,))
    return tuple(out)


def _curved(cases=((5, 0.0), (5, 0.10), (15, 0.0), (15, 0.10)), budget=None):
    out = []
    for r1, fraction in cases:
        vessel = VesselSpec("curved", length=500, r1=r1)
        config = (f"r1-{r1}-f{round(100 * fraction):02d}", _vessel_config(vessel, fraction))
        out.append(config if budget is None else config + (budget,))
    return tuple(out)


def _occluded():
    """Free space, one face-on cell of scale 2 halfway to each free-8 direction, 24 a away."""
    configs = []
    for t, corner in enumerate(FREE_TARGETS):
        u = np.asarray(corner) / np.linalg.norm(corner)
        target = tuple(float(v) for v in OCCLUDED_DISTANCE * u)
        cell = CellSpec(tuple(float(v) for v in 0.5 * OCCLUDED_DISTANCE * u),
                        tuple(float(v) for v in u), OCCLUDED_SCALE)

        def make(i: int, target=target, cell=cell) -> SceneSpec:
            return SceneSpec(vessel=VesselSpec("free"), rbc=RbcSpec(cells=(cell,)),
                             start=(0.0, 0.0, 0.0), target=target)
        sign = "".join("+" if c > 0 else "-" for c in corner)
        configs.append((sign, make))
    return tuple(configs)


_SENSED = ((50, 0.10), (25, 0.10), (12, 0.10))


#: vessel-flow's budget: twice the straight-line time at the net speed against the flow (500
#: was that time itself, which no Brownian robot meets: every controller scored 0 %).
VESSEL_FLOW_BUDGET = 1000


def _vessel_flow(knowledge: Optional[str] = None):
    vessel = VesselSpec("straight", radius=50, length=500)
    out = []
    for label, sign in [("with", 1.0), ("against", -1.0)]:
        flow = FlowSpec(FlowKind.UNIFORM, (0.0, 0.0, sign * 0.5 * RobotSpec().v_sp))
        name = f"R50-f05-{label}" + (f"-{knowledge}" if knowledge else "")
        out.append((name, _vessel_config(vessel, 0.05, flow), VESSEL_FLOW_BUDGET, None,
                    knowledge, 20))
    return tuple(out)


#: moving: cells carried by Poiseuille flow (docs/method.md §8), (vessel, max_speed a/τ) pairs.
MOVING_BUDGET = 600
MOVING_FRACTION = 0.10


def _moving():
    """Straight R 25 L 300 with the flow along +z (max_speed 50, with the robot) and against
    it (−30), curved r1 15 with 30; each under both global maps (``cells`` re-plans round the
    cells where they are now, ``vessel`` never sees them)."""
    cases = ((VesselSpec("straight", radius=25, length=300), "R25", 50.0),
             (VesselSpec("straight", radius=25, length=300), "R25", -30.0),
             (VesselSpec("curved", length=500, r1=15), "r1-15", 30.0))
    configs = []
    for vessel, label, speed in cases:
        flow = FlowSpec(kind=FlowKind.POISEUILLE, max_speed=speed)
        make = _vessel_config(vessel, MOVING_FRACTION, flow, MotionSpec(kind=MotionKind.FLOW))
        for global_map in ("cells", "vessel"):
            configs.append((f"{label}-u{speed:+g}-{global_map}", make, MOVING_BUDGET,
                            global_map))
    return tuple(configs)


#: network: the bundled scenes flown from the root's open end to every leaf (docs/method.md §8).
NETWORK_SCENES = ("bifurcation", "tree")
NETWORK_BUDGET = 800
NETWORK_FRACTION = 0.10


def _network():
    """One configuration per leaf (open end after the first) of each bundled network scene:
    its vessel with 10 % cells, from 1 a inside the first open end to 1 a inside the leaf."""
    configs = []
    for name in NETWORK_SCENES:
        vessel = load_scene(name).vessel
        arrays = vessel.network_arrays()
        start = arrays.inside_point(0)
        for k in range(1, len(arrays.open_nodes)):
            target = arrays.inside_point(k)

            def make(i: int, vessel=vessel, start=start, target=target) -> SceneSpec:
                rbc = RbcSpec(NETWORK_FRACTION, RbcSpec().scale, 1000 + i)
                return SceneSpec(vessel=vessel, rbc=rbc, start=start, target=target)
            configs.append((f"{name}-end{k}", make))
    return tuple(configs)


#: pulsatile (docs/method.md §8): moving cells in a Poiseuille flow of this centreline speed that
#: pulses with amplitude A and these periods (τ).
PULSE_SPEED = 40.0
PULSE_AMPLITUDE = 0.5
PULSE_PERIODS = (0.25, 0.5)


def _pulsatile():
    """Straight R 25 L 300 (as ``moving``) and the bundled bifurcation's root to each leaf (as
    ``network``), 10 % cells riding the pulsing flow."""
    motion = MotionSpec(kind=MotionKind.FLOW)
    configs = []
    for period in PULSE_PERIODS:
        flow = FlowSpec(kind=FlowKind.POISEUILLE, max_speed=PULSE_SPEED,
                        pulsatile=PulsatileSpec(period, PULSE_AMPLITUDE))
        vessel = VesselSpec("straight", radius=25, length=300)
        configs.append((f"R25-T{period:g}", _vessel_config(vessel, MOVING_FRACTION, flow, motion),
                        MOVING_BUDGET))
        vessel = load_scene("bifurcation").vessel
        arrays = vessel.network_arrays()
        for k in range(1, len(arrays.open_nodes)):
            def make(i: int, vessel=vessel, target=arrays.inside_point(k), flow=flow):
                rbc = RbcSpec(NETWORK_FRACTION, RbcSpec().scale, 1000 + i, motion=motion)
                return SceneSpec(vessel=vessel, rbc=rbc, flow=flow, start=arrays.inside_point(0),
                                 target=target)
            configs.append((f"bifurcation-end{k}-T{period:g}", make, NETWORK_BUDGET))
    return tuple(configs)


#: tracking (docs/method.md §8): the camera's noise (a) and the latencies (control steps).
TRACKING_NOISE = 0.5
TRACKING_LATENCIES = (0, 3, 8)


def _tracking():
    """Straight R 25 f 10 % and free space in a uniform flow of 0.5 v_sp (run i: free-8 target
    i mod 8), the robot tracked with noise σ and each latency."""
    vessel = VesselSpec("straight", radius=25, length=500)
    straight = _vessel_config(vessel, 0.10)
    configs = []
    for k in TRACKING_LATENCIES:
        robot = replace(RobotSpec(), tracking=TrackingSpec(TRACKING_NOISE, k, 1))

        def tracked(i: int, robot=robot) -> SceneSpec:
            return replace(straight(i), robot=robot)

        def free(i: int, robot=robot) -> SceneSpec:
            t = i % len(FREE_TARGETS)
            flow = FlowSpec(FlowKind.UNIFORM, tuple(50.0 * random_direction(8 * i + t)))
            return SceneSpec(vessel=VesselSpec("free"), robot=robot, flow=flow,
                             start=(0.0, 0.0, 0.0), target=FREE_TARGETS[t])
        configs.append((f"R25-f10-lat{k}", tracked, STRAIGHT_BUDGET))
        configs.append((f"free-u0.5-lat{k}", free, 500))
    return tuple(configs)


def _estimated_flow():
    """free-flow and vessel-flow with the flow estimated from the tracked motion, and with no
    flow known at all."""
    configs = ()
    for knowledge in ("estimated", "none"):
        for speed in (0.5, 0.8):
            configs += _free_configs(flow_speed=speed * 100, label=f"u{speed:g}-{knowledge}",
                                     extra=(500, None, knowledge))
        configs += _vessel_flow(knowledge)
    return configs


SUITES: dict[str, Suite] = {
    s.name: s
    for s in [
        Suite("free-8", "free space, origin → (±30, ±30, ±30)", 200, 5, _free_configs()),
        Suite("free-flow", "free space, uniform flow of 0.5 and 0.8 v_sp, random direction",
              500, 5,
              _free_configs(flow_speed=0.5 * 100, label="u0.5") +
              _free_configs(flow_speed=0.8 * 100, label="u0.8")),
        Suite("free-ratio", "free space, r_vw = 2 and 4 (policy trained at 1)", 200, 5,
              _free_configs(_robot(r_vw=2.0), label="rvw2") +
              _free_configs(_robot(r_vw=4.0), label="rvw4")),
        Suite("straight", "straight vessels L 500: (R, f) = (50, 0), (50, 5 %), (50, 10 %), "
              "(25, 10 %), (12, 10 %)", 500, 20, _straight()),
        Suite("curved", "curved vessels r1 = 5, 15 with f = 0, 10 %", 800, 10, _curved()),
        Suite("vessel-flow", "R 50, f 5 %, axial uniform flow 0.5 v_sp with and against",
              VESSEL_FLOW_BUDGET, 20, _vessel_flow()),
        # The sensing suites (docs/method.md §8): the global layer does not see the cells, or
        # hands over proxies that may hide behind them.
        Suite("occluded", "free space, one face-on cell (scale 2) halfway to a target 24 a "
              "away, random heading; the global layer plans on the vessel alone", 100, 5,
              _occluded(), global_map="vessel"),
        Suite("blind", "straight (R, f) = (50, 10 %), (25, 10 %), (12, 10 %) and curved r1 15 "
              "f 10 %; the global layer plans on the vessel alone", STRAIGHT_BUDGET, 10,
              _straight(_SENSED, STRAIGHT_BUDGET) + _curved(((15, 0.10),), CURVED_BUDGET),
              global_map="vessel"),
        Suite("lookahead", "straight (R, f) = (50, 10 %), (25, 10 %), (12, 10 %) with the SI's "
              "proxy rule (the guide point ℓ ahead, even behind a cell)", STRAIGHT_BUDGET, 10,
              _straight(_SENSED), proxy="lookahead"),
        Suite("moving", "cells carried by Poiseuille flow: straight R 25 L 300, 10 %, "
              "max_speed 50 (with the robot) and -30 (against), curved r1 15, 10 %, 30; "
              "each with the global map of the cells (re-planned as they move) and of the "
              "vessel alone", MOVING_BUDGET, 10, _moving()),
        Suite("network", "data/bifurcation.yaml (a trunk, two branches) and the default tree "
              "(data/tree.yaml, 8 leaves), 10 % cells: the root's open end to every leaf",
              NETWORK_BUDGET, 5, _network()),
        # The suites of lab conditions (docs/method.md §8): the controllers no longer know
        # everything, or the flow changes in time.
        Suite("pulsatile", "moving cells in Poiseuille flow (max_speed 40) pulsing with A 0.5, "
              "T 0.25 and 0.5 τ: straight R 25 L 300, and the bundled bifurcation root → "
              "each leaf", MOVING_BUDGET, 10, _pulsatile()),
        Suite("tracking", "the robot tracked with noise 0.5 a and latency 0, 3, 8 steps: "
              "straight R 25 f 10 %, and free space in uniform flow 0.5 v_sp", STRAIGHT_BUDGET,
              10, _tracking()),
        Suite("estimated-flow", "free-flow (0.5, 0.8 v_sp) and vessel-flow with the flow "
              "estimated from the tracked motion, and with none known", 500, 5,
              _estimated_flow()),
    ]
}


def group_of(case: Case) -> str:
    """The reported group: free-8 and occluded as one; other free-space configurations per
    flow, ratio or condition (the target's signs that end their names dropped); vessels per
    configuration."""
    if case.suite in ("free-8", "occluded"):
        return case.suite
    if case.scene.vessel.kind == "free":
        return f"{case.suite}/{case.config.rstrip('+-')}"
    return case.name


def keep_clear(case: Case) -> np.ndarray:
    return np.array([case.scene.start, case.scene.target], dtype=float)


def summary_stats(rows: list[dict]) -> dict:
    """Success rate, median steps of successful runs, mean time ratio (and its standard error)
    over them, collisions per step, re-plans per run."""
    n = len(rows)
    ok = [r for r in rows if r["reached"]]
    steps = sum(r["steps"] for r in rows)
    ratios = [r["time_ratio"] for r in ok if r["time_ratio"] is not None]
    return {
        "runs": n,
        "success_rate": len(ok) / n if n else math.nan,
        "median_steps": float(np.median([r["steps"] for r in ok])) if ok else math.nan,
        "time_ratio": float(np.mean(ratios)) if ratios else math.nan,
        "time_ratio_se": standard_error(ratios),
        "collisions_per_step": sum(r["collisions"] for r in rows) / steps if steps else math.nan,
        "replans": sum(r["replans"] for r in rows) / n if n else math.nan,
    }


def motion_stats(rows: list[dict]) -> dict:
    """How the robots moved: ``turn_per_step``, the mean angle between consecutive headings
    over every control step of every run (rad), and ``pushes`` per run (0 with static cells).

    Rows need ``steps`` and ``turn_per_step`` (None for a run of no steps) and ``pushes``.
    """
    n = len(rows)
    steps = sum(r["steps"] for r in rows if r.get("turn_per_step") is not None)
    turned = sum(r["turn_per_step"] * r["steps"] for r in rows
                 if r.get("turn_per_step") is not None)
    return {
        "turn_per_step": turned / steps if steps else math.nan,
        "pushes": sum(r.get("pushes", 0) for r in rows) / n if n else math.nan,
    }
