"""What the local detour costs per control step, beside the policy's own step, in one run.

Robots at random feasible positions of a crowded vessel (R 12 and R 25, 10 % cells, L 100),
each with a proxy 12 a ahead along the axis: many of those proxies are behind a cell, so both
branches of the detour (the clear-line test alone, and Dijkstra over the field of view) run.
For N robots at once it times, interleaved and best of ``--repeat``:

- ``policy``: the shipped controller without the detour (image, actor, mapping);
- ``detour``: :meth:`planner.local.detour.LocalDetour.subgoals` alone;

and prints the share of robots detoured and the ratio detour / policy.

    .venv/bin/python benchmarks/bench_detour.py
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from planner.config import RobotSpec, load_scene
from planner.geometry.world import World
from planner.local.controllers import make_controller
from planner.local.detour import LocalDetour
from planner.local.policy_io import load_policy
from planner.sim.dynamics import Simulator
from planner.util.resources import bundled_scene


def _robots(world: World, n: int, rng: np.random.Generator, radius: float):
    """n feasible robot centres inside the middle of the vessel, headings along +z."""
    out = np.empty((0, 3))
    while len(out) < n:
        r = radius * np.sqrt(rng.uniform(0, 1, 4 * n))
        phi = rng.uniform(0, 2 * np.pi, 4 * n)
        pts = np.stack([r * np.cos(phi), r * np.sin(phi), rng.uniform(20, 70, 4 * n)], axis=1)
        out = np.concatenate([out, pts[world.feasible(pts)]])
    return out[:n]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(1)  # as the evaluation's workers run
    policy = load_policy()
    rng = np.random.default_rng(0)
    print(f"{'vessel':<14}{'robots':>7}{'detoured':>10}{'policy ms':>11}{'detour ms':>11}"
          f"{'ratio':>8}")
    for name, radius in (("train-r25-f10", 25.0), ("train-r12-f10", 12.0)):
        scene = load_scene(bundled_scene(name))
        world = World.from_scene(scene)
        sim = Simulator(world, RobotSpec())
        ctrl = make_controller("policy", sim, policy, local_detour="none")
        detour = LocalDetour(world)
        for n in (1, 32, 256):
            pos = _robots(world, n, rng, radius - 1.5)
            heading = np.tile([0.0, 0.0, 1.0], (n, 1))
            goal = pos + np.array([0.0, 0.0, 12.0])
            best = {"policy": np.inf, "detour": np.inf}
            ctrl.act(pos, heading, goal)  # compile and warm up first
            detour.subgoals(pos, goal)
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                ctrl.act(pos, heading, goal)
                t1 = time.perf_counter()
                _, detoured = detour.subgoals(pos, goal)
                t2 = time.perf_counter()
                best["policy"] = min(best["policy"], t1 - t0)
                best["detour"] = min(best["detour"], t2 - t1)
            print(f"{name:<14}{n:>7}{detoured.mean():>10.2f}{1e3 * best['policy']:>11.2f}"
                  f"{1e3 * best['detour']:>11.2f}{best['detour'] / best['policy']:>8.2f}")


if __name__ == "__main__":
    main()
