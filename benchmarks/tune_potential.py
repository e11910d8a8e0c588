"""Tune the potential-field controller's two gains, once, on the training vessels (issue 11).

    .venv/bin/python benchmarks/tune_potential.py [--layouts 4] [--noise 3] [--budget 300]

Scenes: data/train-r50-f10.yaml, train-r25-f10.yaml, train-r12-f10.yaml (R 50, 25, 12, L 100,
10 % cells) with cell layouts rbc.seed = 1 … layouts (start and target kept clear, as the
suites do), noise seeds 0 … noise − 1, the global layer planning on the vessel alone
(``--global-map vessel``) with the default ``sight`` proxies, so the cells are met only
through the sensor. Never the evaluation suites. Every (k_rep, range_a) of the grid flies the
same runs; the choice is the most arrivals, then the lowest mean time ratio (the mean over
the three vessels of each vessel's mean over its reached runs).
"""

from __future__ import annotations

import argparse
import itertools
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from planner.config import load_scene
from planner.geometry.world import World
from planner.global_planner.planner import GlobalPlanner
from planner.hierarchy import Flight, LoopConfig, time_ratio
from planner.local.controllers import CLASSICAL_VIEW, LocalController
from planner.local.observe import Observer
from planner.local.repulsion import PotentialGains
from planner.local.stages import Stages

ROOT = Path(__file__).resolve().parents[1]
TRAINING = ["train-r50-f10.yaml", "train-r25-f10.yaml", "train-r12-f10.yaml"]
K_REP = (4.0, 8.0, 12.0, 16.0, 24.0)
RANGE_A = (5.0, 6.5, 8.0, 10.0, 12.0)


def cases(layouts: int, noise: int, loop: LoopConfig):
    """(vessel name, world, scene, plan, seed) of every training run."""
    out = []
    for name in TRAINING:
        base = load_scene(ROOT / "data" / name)
        for layout in range(1, layouts + 1):
            scene = replace(base, rbc=replace(base.rbc, seed=layout))
            world = World.from_scene(scene, keep_clear=np.array([scene.start, scene.target]))
            planner = GlobalPlanner.build(loop.known_world(world), loop.spacing,
                                          endpoints=(scene.start, scene.target))
            plan = planner.plan(scene.start, scene.target, guide=True)
            out += [(name, world, scene, plan, seed) for seed in range(noise)]
    return out


def fly(world, scene, plan, seed: int, loop: LoopConfig, gains: PotentialGains):
    """One run of the potential controller with ``gains``: (reached, time ratio, turn/step)."""
    start = plan.start_snap.point if plan.start_snap.feasible else plan.lattice_path[0]
    flight = Flight(world, scene, start, "greedy", seed=seed, loop=loop, record=False)
    robot = flight.sim.robot
    width, pixel = CLASSICAL_VIEW
    stages = Stages("potential", robot.w_max * robot.control_dt, width, pixel, gains=gains)
    flight.ctrl = LocalController("potential", flight.sim, stages,  # builds nothing from the rng
                                  Observer("goal-aligned", "feasible", width, pixel))
    arrived = flight.follow(loop.proxies(world, plan), np.asarray(scene.target), plan.replan,
                            loop.success_radius, loop.max_steps)
    ratio = (time_ratio(flight.steps, scene.robot.control_dt, scene.robot.v_sp, plan.length)
             if arrived is not None else None)
    return arrived is not None, ratio, flight.turn_per_step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layouts", type=int, default=4)
    ap.add_argument("--noise", type=int, default=3)
    ap.add_argument("--budget", type=int, default=300)
    args = ap.parse_args()
    loop = LoopConfig(max_steps=args.budget, global_map="vessel")
    runs = cases(args.layouts, args.noise, loop)
    print(f"{len(runs)} runs per setting ({args.layouts} layouts × {args.noise} seeds × "
          f"{len(TRAINING)} vessels), budget {args.budget}")
    print("k_rep range_a | arrivals | time ratio per vessel (R50 R25 R12) | mean | turn/step")
    scored = []
    for k_rep, range_a in itertools.product(K_REP, RANGE_A):
        gains = PotentialGains(k_rep, range_a)
        t0 = time.perf_counter()
        by_vessel: dict[str, list] = {}
        for name, world, scene, plan, seed in runs:
            by_vessel.setdefault(name, []).append(fly(world, scene, plan, seed, loop, gains))
        arrivals = sum(r[0] for rs in by_vessel.values() for r in rs)
        ratios = [float(np.mean([r[1] for r in rs if r[0]])) if any(r[0] for r in rs)
                  else float("inf") for rs in by_vessel.values()]
        mean_ratio = float(np.mean(ratios))
        turn = float(np.mean([r[2] for rs in by_vessel.values() for r in rs]))
        scored.append((-arrivals, mean_ratio, k_rep, range_a))
        print(f"{k_rep:5g} {range_a:7g} | {arrivals:3d}/{len(runs)} | "
              + " ".join(f"{x:.3f}" for x in ratios)
              + f" | {mean_ratio:.3f} | {turn:.2f}  ({time.perf_counter() - t0:.0f} s)",
              flush=True)
    best = min(scored)
    print(f"chosen: k_rep {best[2]:g}, range_a {best[3]:g} ({-best[0]}/{len(runs)} arrivals, "
          f"mean time ratio {best[1]:.3f})")


if __name__ == "__main__":
    main()
