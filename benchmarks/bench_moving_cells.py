"""Robots among moving cells (issue 12): what a control step costs, and a soak.

**Cost.** One control step (100 substeps) of 256 robots among the ~720 cells of the L 500,
R 50, 10 % vessel (``data/eval-straight-r50-f10.yaml``), the cells carried by Poiseuille flow
of ``max_speed`` 50 a/τ, against the same step with the cells standing still — alternating in
one run, best and median of several repeats, so the shared machine's noise hits both alike.

**Soak** (``--soak``). 10⁶ robot control steps (``--robots`` × ``--steps``) among the moving
cells, checking after every step that no robot centre is infeasible against a world built
afresh from the cells of that step, that nothing is NaN, and that the process's memory stays
flat (resident set size after each tenth).

    .venv/bin/python benchmarks/bench_moving_cells.py
    .venv/bin/python benchmarks/bench_moving_cells.py --soak --robots 256 --steps 3907
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import time

import numpy as np

from planner.config import FlowKind, FlowSpec, load_scene
from planner.config.specs import MotionKind, MotionSpec
from planner.geometry.world import World
from planner.sim.cell_motion import CellMotion
from planner.sim.dynamics import RobotState, Simulator, spawn_generators
from planner.sim.moving_cells import MovingCells

SCENE = "data/eval-straight-r50-f10.yaml"


def moving_scene(max_speed: float = 50.0, d_t: float = 0.0):
    sc = load_scene(SCENE)
    return dataclasses.replace(
        sc, flow=FlowSpec(kind=FlowKind.POISEUILLE, max_speed=max_speed),
        rbc=dataclasses.replace(sc.rbc, motion=MotionSpec(kind=MotionKind.FLOW, d_t=d_t)))


def robots_in(world: World, n: int, rng) -> np.ndarray:
    pts = world.vessel.sample_lumen(rng, 20 * n)
    pts = pts[world.feasible(pts)]
    return pts[:n]


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def cost(robots: int = 256, repeats: int = 7, steps: int = 10) -> None:
    sc = moving_scene()
    world = World.from_scene(sc)
    rng = np.random.default_rng(0)
    start = robots_in(world, robots, rng)
    heading = rng.normal(size=(len(start), 3))
    sims = {
        "static": Simulator(world, sc.robot, sc.flow),
        "moving": Simulator(world, sc.robot, sc.flow, cells=MovingCells(
            CellMotion.from_scene(sc, world), sc.robot.control_dt, np.random.default_rng(1))),
    }
    states = {k: RobotState.create(start, heading) for k in sims}
    gens = {k: spawn_generators(2, len(start)) for k in sims}
    times = {k: [] for k in sims}
    act = np.zeros((len(start), 2))
    for k, sim in sims.items():  # compile
        sim.step(states[k], act, gens[k])
    for _ in range(repeats):
        for k, sim in sims.items():
            a = rng.uniform(-1, 1, (len(start), 2))
            t = time.perf_counter()
            for _ in range(steps):
                sim.step(states[k], a, gens[k])
            times[k].append((time.perf_counter() - t) / steps)
    print(f"load {' '.join(f'{v:.2f}' for v in os.getloadavg())}; {len(start)} robots, "
          f"{len(world.cells)} cells, Poiseuille max_speed 50 a/τ")
    for k in sims:
        print(f"  {k:6s} control step: best {1e3 * min(times[k]):.2f} ms, "
              f"median {1e3 * np.median(times[k]):.2f} ms")
    ratio = np.array(times["moving"]) / np.array(times["static"])
    print(f"  moving / static, per repeat: median {np.median(ratio):.2f}, "
          f"best-to-best {min(times['moving']) / min(times['static']):.2f}")
    moving = states["moving"]
    print(f"  pushes {int(moving.pushes.sum())}, collisions {int(moving.collisions.sum())} "
          f"(static: {int(states['static'].collisions.sum())})")


def soak(robots: int, steps: int, d_t: float) -> None:
    sc = moving_scene(d_t=d_t)
    world = World.from_scene(sc)
    rng = np.random.default_rng(3)
    start = robots_in(world, robots, rng)
    cells = MovingCells(CellMotion.from_scene(sc, world), sc.robot.control_dt,
                        np.random.default_rng(4))
    sim = Simulator(world, sc.robot, sc.flow, cells=cells)
    state = RobotState.create(start, rng.normal(size=(len(start), 3)))
    gens = spawn_generators(5, len(start))
    bad = nan = 0
    rss = []
    t = time.perf_counter()
    for step in range(steps):
        act = rng.uniform(-1, 1, (len(start), 2))
        sim.step(state, act, gens)
        fresh = World.build(world.vessel, cells.cells())
        bad += int((~fresh.feasible(state.positions)).sum())
        nan += int((~np.isfinite(state.positions)).sum() + (~np.isfinite(cells.centers)).sum())
        if (step + 1) % max(steps // 10, 1) == 0:
            rss.append(rss_mb())
    wall = time.perf_counter() - t
    print(f"soak: {len(start)} robots × {steps} control steps = {len(start) * steps} robot "
          f"control steps among {len(cells.scales)} moving cells (d_t {d_t:g}) in {wall:.0f} s")
    print(f"  infeasible robot centres (against the cells of the same step): {bad}; NaN: {nan}")
    print(f"  pushes {int(state.pushes.sum())}, collisions {int(state.collisions.sum())}")
    print(f"  resident memory at each tenth: {', '.join(f'{v:.1f}' for v in rss)} MB "
          f"(peak {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.1f} MB)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--soak", action="store_true")
    ap.add_argument("--robots", type=int, default=256)
    ap.add_argument("--steps", type=int, default=3907)
    ap.add_argument("--d-t", type=float, default=0.5, help="cells' diffusion in the soak")
    args = ap.parse_args()
    if args.soak:
        soak(args.robots, args.steps, args.d_t)
    else:
        cost(args.robots)


if __name__ == "__main__":
    main()
