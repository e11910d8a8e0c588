"""Survey figures on the SI's R 50, L 100 vessels (0, 5, 10 % cells): coverage, time, lower
bound and their ratio, for the tour and the helix, over a few seeds.

    .venv/bin/python benchmarks/bench_survey.py [--seeds 3] [--controller greedy]

Each vessel's world and lattice are built once and shared by its runs (the same figures as
``microbot survey --vessel FILE --seed N --pattern P --json``, which builds them itself).
Prints a markdown table; "tour plan" is the waypoints, distance matrix and legs
(``SurveyResult.seconds['tour']``); wall times are of this busy 2-core machine.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from planner.config import load_scene
from planner.geometry.world import World
from planner.global_planner.planner import GlobalPlanner
from planner.survey import SurveyConfig, run_survey

VESSELS = ["data/train-r50-f00.yaml", "data/train-r50-f05.yaml", "data/train-r50-f10.yaml"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--controller", default="greedy")
    ap.add_argument("--patterns", nargs="+", default=["tour", "helix"])
    args = ap.parse_args()
    print("| vessel | pattern | seed | waypoints (visited) | coverage | time (τ) | "
          "lower bound (τ) | time / bound | 95 % seen at (τ) | collisions/step | tour plan (s) | "
          "wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for path in VESSELS:
        spec = load_scene(path)
        world = World.from_scene(spec)
        planner = GlobalPlanner.build(world, 1.0, upper=False)
        for pattern in args.patterns:
            ratios, covs = [], []
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                r = run_survey(world, spec, args.controller, seed=seed, planner=planner,
                               config=SurveyConfig(pattern=pattern))
                wall = time.perf_counter() - t0
                t95 = r.time_to(0.95)
                ratios.append(r.time_ratio)
                covs.append(r.coverage)
                print(f"| {path.split('/')[-1]} | {pattern} | {seed} | {len(r.waypoints)} "
                      f"({r.visited}) | {100 * r.coverage:.2f} % | {r.time:.2f} | "
                      f"{r.lower_bound_time:.2f} | {r.time_ratio:.3f} | "
                      f"{t95 if t95 is None else format(t95, '.2f')} | "
                      f"{r.collisions / max(r.steps, 1):.2f} | {r.seconds['tour']:.1f} | "
                      f"{wall:.1f} |", flush=True)
            print(f"| {path.split('/')[-1]} | {pattern} | mean | | {100 * np.mean(covs):.2f} % "
                  f"| | | {np.mean(ratios):.3f} (max {np.max(ratios):.3f}) | | | | |", flush=True)


if __name__ == "__main__":
    main()
