"""The evaluation protocol of SPEC §8, as data.

Each suite expands into *cases*: one scene layout, start, target and seed per run. A case is a
pure function of (suite, configuration, seed), so any runner (serial or parallel) rebuilds the
same world from its spec and gets the same result.

Seeds: run i of a configuration uses noise/heading seed i and, in vessels with cells, cell
layout seed ``1000 + i``; the placement keeps the start and the target clear of cells (the
protocol asks where the robot can go, not whether a cell happens to sit on the target).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Iterator, Optional

import numpy as np

from planner.config import FlowSpec, RbcSpec, RobotSpec, SceneSpec, VesselSpec, default_endpoints

FREE_TARGETS = [tuple(30.0 * np.array(s)) for s in itertools.product((1, -1), repeat=3)]


@dataclass(frozen=True)
class Case:
    """One run: the scene, the seed, the step budget, and the keep-clear points."""

    suite: str
    config: str
    seed: int
    scene: SceneSpec
    max_steps: int

    @property
    def name(self) -> str:
        return f"{self.suite}/{self.config}"


@dataclass(frozen=True)
class Suite:
    """A named family of configurations, each run ``runs`` times by default."""

    name: str
    description: str
    budget: int
    default_runs: int
    configs: tuple = field(default_factory=tuple)

    def cases(self, runs: Optional[int] = None) -> Iterator[Case]:
        n = self.default_runs if runs is None else runs
        for config_name, make in self.configs:
            for i in range(n):
                yield Case(self.name, config_name, i, make(i), self.budget)


def _robot(**kw) -> RobotSpec:
    return replace(RobotSpec(), **kw)


def random_direction(seed: int) -> np.ndarray:
    """A unit vector drawn from ``seed`` (flow directions of the free-space suites and S5)."""
    v = np.random.default_rng(10_000 + seed).standard_normal(3)
    return v / np.linalg.norm(v)


def _free_configs(robot=None, flow_speed=None, label=""):
    configs = []
    for t, target in enumerate(FREE_TARGETS):
        def make(i: int, t=t):
            flow = FlowSpec()
            if flow_speed is not None:
                flow = FlowSpec("uniform", tuple(flow_speed * random_direction(8 * i + t)))
            return SceneSpec(vessel=VesselSpec("free"), robot=robot or RobotSpec(), flow=flow,
                             start=(0.0, 0.0, 0.0), target=target)
        sign = "".join("+" if c > 0 else "-" for c in target)
        configs.append((f"{label}{sign}", make))
    return tuple(configs)


def _vessel_config(vessel: VesselSpec, fraction: float, flow: Optional[FlowSpec] = None):
    start, target = default_endpoints(vessel)

    def make(i: int) -> SceneSpec:
        rbc = RbcSpec(fraction, (1.5, 2.0), 1000 + i) if fraction > 0 else RbcSpec()
        return SceneSpec(vessel=vessel, rbc=rbc, flow=flow or FlowSpec(), start=start,
                         target=target)
    return make


def _straight():
    out = []
    for radius, fraction in [(50, 0.0), (50, 0.05), (50, 0.10), (25, 0.10), (12, 0.10)]:
        vessel = VesselSpec("straight", radius=radius, length=500)
        out.append((f"R{radius}-f{round(100 * fraction):02d}", _vessel_config(vessel, fraction)))
    return tuple(out)


def _curved():
    out = []
    for r1, fraction in [(5, 0.0), (5, 0.10), (15, 0.0), (15, 0.10)]:
        vessel = VesselSpec("curved", length=500, r1=r1)
        out.append((f"r1-{r1}-f{round(100 * fraction):02d}", _vessel_config(vessel, fraction)))
    return tuple(out)


def _vessel_flow():
    vessel = VesselSpec("straight", radius=50, length=500)
    out = []
    for label, sign in [("with", 1.0), ("against", -1.0)]:
        flow = FlowSpec("uniform", (0.0, 0.0, sign * 0.5 * RobotSpec().v_sp))
        out.append((f"R50-f05-{label}", _vessel_config(vessel, 0.05, flow)))
    return tuple(out)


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
              500, 20, _vessel_flow()),
    ]
}


def group_of(case: Case) -> str:
    """The reported group: free suites report per flow/ratio value, vessels per config."""
    if case.suite == "free-8":
        return "free-8"
    if case.suite in ("free-flow", "free-ratio"):
        return f"{case.suite}/{case.config.rstrip('+-')}"
    return case.name


def keep_clear(case: Case) -> np.ndarray:
    return np.array([case.scene.start, case.scene.target], dtype=float)


def summary_stats(rows: list[dict]) -> dict:
    """Success rate, median steps of successful runs, mean time ratio, collisions per step."""
    n = len(rows)
    ok = [r for r in rows if r["reached"]]
    steps = sum(r["steps"] for r in rows)
    ratios = [r["time_ratio"] for r in ok if r["time_ratio"] is not None]
    return {
        "runs": n,
        "success_rate": len(ok) / n if n else math.nan,
        "median_steps": float(np.median([r["steps"] for r in ok])) if ok else math.nan,
        "time_ratio": float(np.mean(ratios)) if ratios else math.nan,
        "collisions_per_step": sum(r["collisions"] for r in rows) / steps if steps else math.nan,
        "replans": sum(r["replans"] for r in rows) / n if n else math.nan,
    }
