"""Point tests per vessel family (issue 13): the compiled feasibility test on a straight/curved
world, a 255-segment tree and a mesh, and the simulator's control steps, in one run.

Straight and curved worlds keep the plain kernel struct; networks and meshes carry their
arrays in their own struct types (planner/geometry/kernels.py, VESSEL_FAMILIES). This prints
what each costs per point, so a change that makes every world pay for the network shows here.

    .venv/bin/python benchmarks/bench_point_tests.py
"""

from __future__ import annotations

import os
import time

import numpy as np

from planner.config import RbcSpec, load_scene, parse_scene
from planner.geometry import kernels
from planner.geometry.world import World
from planner.sim.dynamics import RobotState, Simulator, spawn_generators


def best_of(fn, repeats: int = 5) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def feasibility(world: World, n: int, rng) -> float:
    """Seconds for n serial feasibility tests at points uniform in the lumen's box."""
    lo, hi = world.vessel.bounds()
    pts = np.ascontiguousarray(lo + (hi - lo) * rng.random((n, 3)))
    out = np.empty(n, dtype=bool)
    args = world.kernel_args()
    return best_of(lambda: kernels._feasible_points_serial(args, pts, out))


def control_steps(scene: str, robots: int = 256, steps: int = 20) -> float:
    """Robot control steps per second (100 substeps each) of ``robots`` batched robots."""
    sc = load_scene(scene)
    world = World.from_scene(sc)
    sim = Simulator(world, sc.robot, sc.flow)
    rng = np.random.default_rng(0)
    pos = np.column_stack([rng.uniform(-20, 20, robots), rng.uniform(-20, 20, robots),
                           rng.uniform(100, 400, robots)])
    pos = pos[world.feasible(pos)]
    state = RobotState.create(pos, np.tile([0.0, 0.0, 1.0], (len(pos), 1)))
    rngs = spawn_generators(0, len(pos))
    act = np.zeros((len(pos), 2))
    sim.step(state, act, rngs)
    t = time.perf_counter()
    for _ in range(steps):
        sim.step(state, act, rngs)
    return len(pos) * steps / (time.perf_counter() - t)


def main() -> None:
    rng = np.random.default_rng(0)
    print(f"load {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    curved = World.from_specs(load_scene("data/curved.yaml").vessel, RbcSpec())
    tree = World.build(parse_scene({"vessel": {"kind": "tree", "generations": 7}}).vessel)
    mesh = World.build(load_scene("data/bifurcation-mesh.yaml").vessel)
    for name, world, n in [("curved (no cells), 200 k", curved, 200_000),
                           ("tree gen 7 (255 segments), 200 k", tree, 200_000),
                           ("bifurcation mesh, 200 k", mesh, 200_000)]:
        s = feasibility(world, n, rng)
        print(f"feasibility {name}: {1e3 * s:.1f} ms ({1e9 * s / n:.0f} ns per point, "
              f"struct {type(world.kernel_args()).__name__})")
    print(f"simulator, 256 robots, data/eval-straight-r50-f10.yaml: "
          f"{control_steps('data/eval-straight-r50-f10.yaml'):.0f} robot control steps/s")


if __name__ == "__main__":
    main()
