"""Robot control steps per second: 256 robots batched vs a plain per-robot loop (issue 2).

Scene: straight R 50, L 500, 10 % cells (data/eval-straight-r50-f10.yaml). A control step is
100 Euler–Maruyama substeps with collision checks plus one 11³ sensor frame.

The per-robot loop is the same physics written plainly: numpy per robot and per substep,
nearby cells found with a scipy cKDTree, the sensor as numpy over the 1 331 voxel centres.
Both run in this process, side by side, so the ratio is measured under the same load.

    .venv/bin/python benchmarks/bench_sim.py
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.spatial import cKDTree

from planner.config import load_scene
from planner.geometry.rbc import (HALF_THICKNESS_PER_SCALE, RADIUS_PER_SCALE, ROBOT_CLEARANCE,
                                  THICKNESS_SLOPE, bounding_radius)
from planner.geometry.world import World
from planner.sim.dynamics import RobotState, Simulator
from planner.sim.frame import local_frame
from planner.sim.sensor import Sensor


class PlainRobot:
    """Eq. 1 and the sensor for one robot, in plain numpy (the baseline)."""

    def __init__(self, world: World, robot):
        self.v = world.vessel
        self.cells = world.cells
        self.tree = cKDTree(world.cells.centers)
        self.reach = float(bounding_radius(world.cells.scales.max(), ROBOT_CLEARANCE))
        self.robot = robot
        self.dt = robot.control_dt / robot.substeps

    def _in_cells(self, pts: np.ndarray, inflate: bool) -> np.ndarray:
        hit = np.zeros(len(pts), dtype=bool)
        for i, near in enumerate(self.tree.query_ball_point(pts, self.reach)):
            for c in near:
                rel = pts[i] - self.cells.centers[c]
                h = rel @ self.cells.axes[c]
                rho = math.sqrt(max(rel @ rel - h * h, 0.0))
                s = self.cells.scales[c]
                m = ROBOT_CLEARANCE if inflate else 0.0
                if (rho < RADIUS_PER_SCALE * s + m
                        and abs(h) < HALF_THICKNESS_PER_SCALE * s + THICKNESS_SLOPE * rho + m):
                    hit[i] = True
                    break
        return hit

    def feasible(self, p: np.ndarray) -> bool:
        return bool(self.v.inside(p[None], ROBOT_CLEARANCE)[0]
                    and not self._in_cells(p[None], True)[0])

    def step(self, r, p, action, rng):
        e1, e2 = local_frame(p)
        steer = self.robot.w_max * self.dt * (action[0] * e1 + action[1] * e2)
        st = math.sqrt(2 * self.robot.d_t * self.dt)
        sr = math.sqrt(2 * self.robot.d_r * self.dt)
        for _ in range(self.robot.substeps):
            new = r + self.robot.v_sp * p * self.dt + st * rng.standard_normal(3)
            if self.feasible(new):
                r = new
            eta = rng.standard_normal(3)
            q = p + steer + sr * (eta - (eta @ p) * p)
            p = q / np.linalg.norm(q)
        return r, p

    def sensor(self, r, p, width=11, pixel=2.5):
        e1, e2 = local_frame(p)
        idx = pixel * (np.arange(width) - width // 2)
        i, j, k = np.meshgrid(idx, idx, idx, indexing="ij")
        pts = r + i[..., None] * p + j[..., None] * e1 + k[..., None] * e2
        flat = pts.reshape(-1, 3)
        return (~self.v.inside(flat, 0.0) | self._in_cells(flat, False)).reshape(i.shape)


def main() -> None:
    scene = load_scene("data/eval-straight-r50-f10.yaml")
    world = World.from_scene(scene)
    sim, sensor = Simulator(world, scene.robot), Sensor(world)
    rng = np.random.default_rng(0)
    lo, hi = world.vessel.bounds()
    cand = rng.uniform(lo, hi, (4000, 3))
    start = cand[world.feasible(cand)][:256]
    heading = rng.standard_normal((256, 3))
    actions = rng.uniform(-1, 1, (256, 2))

    state = RobotState.create(start, heading)
    sim.step(state, actions, rng)  # compile
    sensor.images(state.positions, state.orientations)
    plain = PlainRobot(world, scene.robot)

    def batched(n_steps: int) -> float:
        t = time.perf_counter()
        for _ in range(n_steps):
            sim.step(state, actions, rng)
            sensor.images(state.positions, state.orientations)
        return (time.perf_counter() - t) / n_steps

    def per_robot(n_robots: int) -> float:
        t = time.perf_counter()
        for i in range(n_robots):
            r, p = plain.step(start[i].copy(), heading[i] / np.linalg.norm(heading[i]),
                              actions[i], rng)
            plain.sensor(r, p)
        return (time.perf_counter() - t) / n_robots

    single = RobotState.create(start[:1], heading[:1])

    def one_robot(n_steps: int) -> float:
        t = time.perf_counter()
        for _ in range(n_steps):
            sim.step(single, actions[:1], rng)
            sensor.images(single.positions, single.orientations)
        return (time.perf_counter() - t) / n_steps

    rows = []
    for _ in range(3):  # interleaved rounds: both see the same machine load
        b = batched(20)
        p = per_robot(8)
        o = one_robot(500)
        rows.append((b, p, o))
    b, p, o = np.median(np.array(rows), axis=0)
    print(f"batched, 256 robots : {b * 1e3:8.2f} ms per control step "
          f"= {256 / b:9.0f} robot-steps/s")
    print(f"plain per-robot loop: {p * 1e3:8.2f} ms per robot-step "
          f"= {1 / p:9.1f} robot-steps/s")
    print(f"speed-up            : {p * 256 / b:8.0f}x (goal >= 50x)")
    print(f"one robot, compiled : {o * 1e3:8.3f} ms per control step incl. sensor (goal < 1 ms)")


if __name__ == "__main__":
    main()
