"""Soak run (issue 6): at least 10⁶ robot control steps in a crowded vessel, checking every
step that no robot is infeasible or NaN, and that memory does not grow.

    .venv/bin/python benchmarks/soak.py [--robots 256] [--steps 4000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from planner.config import load_scene
from planner.geometry.world import World
from planner.sim.dynamics import RobotState, Simulator, spawn_generators
from planner.sim.sensor import Sensor


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", type=int, default=256)
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--scene", default="data/eval-straight-r50-f10.yaml")
    args = ap.parse_args()
    scene = load_scene(args.scene)
    world = World.from_scene(scene)
    sim, sensor = Simulator(world, scene.robot), Sensor(world)
    rng = np.random.default_rng(1)
    lo, hi = world.vessel.bounds()
    cand = rng.uniform(lo, hi, (20 * args.robots, 3))
    start = cand[world.feasible(cand)][: args.robots]
    state = RobotState.create(start, rng.standard_normal((len(start), 3)))
    streams = spawn_generators(7, len(start))
    rss, bad, t0 = [], 0, time.perf_counter()
    for k in range(args.steps):
        actions = rng.uniform(-1, 1, (len(start), 2))
        sim.step(state, actions, streams)
        img = sensor.images(state.positions, state.orientations)
        ok = world.feasible(state.positions) & np.isfinite(state.positions).all(axis=1)
        ok &= np.isfinite(state.orientations).all(axis=1)
        ok &= np.abs(np.linalg.norm(state.orientations, axis=1) - 1) < 1e-9
        bad += int((~ok).sum()) + int(img.max() > 1)
        if k % 500 == 0 or k == args.steps - 1:
            rss.append(rss_mb())
    wall = time.perf_counter() - t0
    total = len(start) * args.steps
    print(f"{total:,} robot control steps ({len(start)} robots × {args.steps}) in {wall:.0f} s "
          f"({total / wall:,.0f}/s), {int(state.collisions.sum()):,} collisions")
    print(f"infeasible, NaN or non-unit states: {bad}")
    print(f"RSS MB at every 500 steps: {', '.join(f'{m:.0f}' for m in rss)} "
          f"(growth after the first 500 steps: {rss[-1] - rss[1]:+.1f} MB)")


if __name__ == "__main__":
    main()
