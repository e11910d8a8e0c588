"""The clearance-aware guide against the shortest path: length, clearance, re-plan cost.

    .venv/bin/python benchmarks/bench_global_guide.py

For each scene (start → target of the file, h = 1 a) both polylines are sampled every 0.05 a,
away from the first and last 5 a (the end caps force zero clearance there), and the clearance
bound of planner/global_planner/visibility.py is reported: the room beyond the robot's own
1 a, a lower bound on the true distance (so "≥ 2" means ≥ 3 a from the robot's centre to any
obstacle surface). Every sample is also checked with World.feasible.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planner.config import load_scene  # noqa: E402
from planner.geometry.world import World  # noqa: E402
from planner.global_planner.planner import GlobalPlanner  # noqa: E402
from planner.global_planner.waypoints import densify  # noqa: E402

SCENES = ["train-r12-f10.yaml", "train-r25-f10.yaml", "train-r50-f10.yaml", "curved.yaml"]


def main() -> None:
    print(f"{'scene':<20} {'what':<6} {'length':>8} {'p5':>6} {'p50':>6} {'<1 a':>6} "
          f"{'infeasible':>10}")
    for name in SCENES:
        spec = load_scene(ROOT / "data" / name)
        world = World.from_scene(spec)
        planner = GlobalPlanner.build(world, 1.0)
        plan = planner.plan(spec.start, spec.target)
        for what, pts in (("path", plan.path), ("guide", plan.guide)):
            dense, arc = densify(pts, 0.05)
            inner = (arc > 5) & (arc < arc[-1] - 5)
            clr = planner.vis.clearance(dense[inner])
            bad = int((~world.feasible(dense)).sum())
            print(f"{name:<20} {what:<6} {arc[-1]:8.2f} {np.percentile(clr, 5):6.2f} "
                  f"{np.median(clr):6.2f} {100 * np.mean(clr < 1):5.1f}% {bad:>10}")
        mids = plan.path[1:-1] if len(plan.path) > 2 else plan.path[:1]
        t0 = time.perf_counter()
        for p in mids:
            plan.replan(p)
        print(f"{'':<20} guide {plan.guide_seconds:.2f} s (first), replan "
              f"{1000 * (time.perf_counter() - t0) / len(mids):.1f} ms")


if __name__ == "__main__":
    main()
