"""The robot among moving cells (docs/method.md §2, §6): pushes, waits, the feasibility of every
robot centre at every step, re-planning, the outputs and the ``moving`` suite."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from planner.config import CellSpec, FlowSpec, RbcSpec, RobotSpec, SceneSpec, VesselSpec
from planner.config.specs import MotionSpec
from planner.evaluation.suites import SUITES
from planner.geometry.world import World
from planner.hierarchy import MOVING_REPLAN_EVERY, LoopConfig, run_hierarchical
from planner.sim.cell_motion import CellMotion
from planner.sim.dynamics import RobotState, Simulator, spawn_generators
from planner.sim.moving_cells import MovingCells

FLOW = MotionSpec("flow")


def one_cell_scene(center, flow: FlowSpec, robot: RobotSpec, length: float = 100.0,
                   radius: float = 20.0) -> SceneSpec:
    cell = CellSpec(tuple(map(float, center)), (0.0, 0.0, 1.0), 2.0)  # face-on to the flow
    return SceneSpec(vessel=VesselSpec("straight", radius=radius, length=length),
                     rbc=RbcSpec(cells=(cell,), motion=FLOW), flow=flow, robot=robot)


def simulator(scene: SceneSpec, seed: int = 0):
    world = World.from_scene(scene)
    cells = MovingCells(CellMotion.from_scene(scene, world), scene.robot.control_dt,
                        np.random.default_rng(seed))
    return world, cells, Simulator(world, scene.robot, scene.flow, cells=cells)


def test_a_cell_that_reaches_a_robot_holding_station_carries_it_along():
    # Uniform flow of 50 a/τ along +z; the robot swims at 50 against it, so on its own it stays
    # put; a face-on cell comes down the flow, reaches it and carries it at the cell's speed.
    robot = RobotSpec(v_sp=50.0, noise=False)
    scene = one_cell_scene((0, 0, 20), FlowSpec(kind="uniform", velocity=(0, 0, 50)), robot)
    world, cells, sim = simulator(scene)
    state = RobotState.create([[0.0, 0.0, 40.0]], [[0.0, 0.0, -1.0]])
    z = [40.0]
    for _ in range(40):
        sim.step(state, np.zeros((1, 2)), np.random.default_rng(0))
        z.append(state.positions[0, 2])
        assert sim.world.feasible(state.positions).all()
    z = np.array(z)
    # The cell (half thickness 1 at its centre + 1 a) meets the robot after ~ (20 - 2) / 50 τ.
    first = int(np.argmax(z > 40.0 + 1e-9))
    assert 15 <= first <= 20
    assert state.pushes[0] > 0
    # Once in contact the robot moves as the cell does: 50 a/τ × 0.02 τ = 1 a per step.
    np.testing.assert_allclose(np.diff(z[first + 2:]), 1.0, atol=1e-9)
    assert np.all(cells.centers[0, 2] < z[-1])  # behind the robot, never through it


def test_a_cell_that_cannot_push_the_robot_waits():
    # The robot sits at the vessel's end (z = L - 1, the last feasible plane): the cell cannot
    # carry it any farther, so it waits there, and the robot stays feasible.
    robot = RobotSpec(v_sp=0.0, noise=False)
    scene = one_cell_scene((0, 0, 80), FlowSpec(kind="uniform", velocity=(0, 0, 50)), robot)
    world, cells, sim = simulator(scene)
    # v_sp 0: the flow carries the robot too; start it at the end so it cannot drift farther.
    state = RobotState.create([[0.0, 0.0, 99.0]], [[0.0, 0.0, 1.0]])
    waits = 0
    for _ in range(40):
        sim.step(state, np.zeros((1, 2)), np.random.default_rng(0))
        waits += int(sim.last_counts.waits.sum())
        assert World.build(world.vessel, cells.cells()).feasible(state.positions).all()
    assert waits > 0
    assert cells.centers[0, 2] < 99.0 - 2.0  # held back short of the robot


@pytest.mark.parametrize("d_t", [0.0, 2.0])
def test_no_robot_centre_is_ever_inside_a_cell_of_its_step(d_t):
    # 32 random robots among ~90 cells in Poiseuille flow (and diffusing cells): every robot
    # centre is feasible against a world built afresh from the cells of the same step.
    scene = SceneSpec(vessel=VesselSpec("straight", radius=15, length=120),
                      rbc=RbcSpec(0.10, (1.5, 2.0), 5, motion=MotionSpec("flow", d_t=d_t)),
                      flow=FlowSpec(kind="poiseuille", max_speed=60.0))
    world, cells, sim = simulator(scene, seed=1)
    rng = np.random.default_rng(2)
    pts = world.vessel.sample_lumen(rng, 2000)
    pts = pts[world.feasible(pts)][:32]
    state = RobotState.create(pts, rng.standard_normal((len(pts), 3)))
    gens = spawn_generators(3, len(pts))
    m = len(cells.scales)
    for _ in range(60):
        sim.step(state, rng.uniform(-1, 1, (len(pts), 2)), gens)
        fresh = World.build(world.vessel, cells.cells())
        assert fresh.feasible(state.positions).all()
        assert np.isfinite(state.positions).all() and np.isfinite(cells.centers).all()
        assert len(cells.scales) == m
    assert state.pushes.sum() > 0


def flight_scene(length: float, seed: int, max_speed: float):
    """R 12, 10 % cells riding Poiseuille flow, axis end to end; the world keeps both clear."""
    scene = SceneSpec(vessel=VesselSpec("straight", radius=12, length=length),
                      rbc=RbcSpec(0.10, (1.5, 2.0), seed, motion=FLOW),
                      flow=FlowSpec(kind="poiseuille", max_speed=max_speed),
                      start=(0, 0, 1), target=(0, 0, length - 1))
    return scene, World.from_scene(scene, keep_clear=np.array([scene.start, scene.target]))


def test_same_seed_same_flight_among_moving_cells():
    scene, world = flight_scene(80.0, 3, 40.0)
    runs = [run_hierarchical(world, scene, "greedy", seed=4, loop=LoopConfig(max_steps=120))
            for _ in range(2)]
    a, b = (r.record.arrays() for r in runs)
    np.testing.assert_array_equal(a["position"], b["position"])
    np.testing.assert_array_equal(a["cell_centers"], b["cell_centers"])
    assert runs[0].pushes == runs[1].pushes


def test_the_loop_replans_round_the_cells_where_they_are_now():
    scene, world = flight_scene(100.0, 8, 50.0)
    assert LoopConfig().replan_period(moving=True) == MOVING_REPLAN_EVERY
    assert LoopConfig(global_map="vessel").replan_period(moving=True) == 0
    assert LoopConfig().replan_period(moving=False) == 0
    result = run_hierarchical(world, scene, "greedy", seed=0, loop=LoopConfig(max_steps=300))
    assert result.reached
    # Every 10 steps, but for a re-plan that finds no way (a cell drifting over the target
    # near the end): the loop keeps its guide then.
    assert result.replans >= result.steps // MOVING_REPLAN_EVERY - 1
    rec = result.record.arrays()
    assert rec["cell_centers"].shape == (result.steps + 1, len(world.cells), 3)
    assert not np.array_equal(rec["cell_centers"][0], rec["cell_centers"][-1])
    for k in range(0, result.steps + 1, 7):  # every robot centre against its step's cells
        cells = world.cells.__class__(rec["cell_centers"][k], rec["cell_axes"][k],
                                      world.cells.scales)
        assert World.build(world.vessel, cells).feasible(rec["position"][k][None])[0]
    # With the vessel's map nothing re-plans for the cells.
    blind = run_hierarchical(world, scene, "greedy", seed=0,
                             loop=LoopConfig(max_steps=300, global_map="vessel"))
    assert blind.replans < blind.steps // MOVING_REPLAN_EVERY


def test_plan_out_writes_cells_csv_with_the_trajectory_steps(tmp_path):
    from microbot.main import app

    scene = tmp_path / "moving.yaml"
    scene.write_text("vessel: {kind: straight, radius: 12, length: 60}\n"
                     "rbc: {volume_fraction: 0.05, seed: 2, motion: {kind: flow}}\n"
                     "flow: {kind: poiseuille, max_speed: 30}\n")
    out = tmp_path / "run"
    res = CliRunner().invoke(app, ["plan", "--vessel", str(scene), "--controller", "greedy",
                                   "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["replans"] >= summary["steps"] // MOVING_REPLAN_EVERY - 1
    assert "pushes" in summary and "cells" in summary["outputs"]
    with open(out / "cells.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["step", "cell", "x", "y", "z", "nx", "ny", "nz", "scale"]
    data = np.array(rows[1:], dtype=float)
    with open(out / "trajectory.csv") as fh:
        traj = list(csv.DictReader(fh))
    steps = sorted({int(r["step"]) for r in traj})
    assert sorted(set(data[:, 0].astype(int))) == steps
    m = len(data) // len(steps)
    assert len(data) == m * len(steps)
    world = World.build(VesselSpec("straight", radius=12, length=60))
    for r in traj:  # every robot position is feasible among the cells of its step
        k = int(r["step"])
        block = data[data[:, 0] == k]
        cells = World.build(world.vessel, type(world.cells)(block[:, 2:5], block[:, 5:8],
                                                            block[:, 8]))
        # cells.csv rounds to 1e-6 a: allow that much at the collision surface.
        p = np.array([[float(r["x"]), float(r["y"]), float(r["z"])]])
        assert cells.feasible(p)[0] or cells.feasible(p + 1e-5)[0] or cells.feasible(
            p - 1e-5)[0]


def test_the_moving_suite_runs_both_maps_and_both_directions():
    suite = SUITES["moving"]
    cases = list(suite.cases())
    names = sorted({c.config for c in cases})
    assert len(names) == 6 and len(cases) == 60
    assert {c.global_map for c in cases} == {"cells", "vessel"}
    speeds = {c.scene.flow.max_speed for c in cases}
    assert speeds == {50.0, -30.0, 30.0}
    assert all(c.scene.rbc.motion.kind == "flow" and c.max_steps == 600 for c in cases)


def test_simulate_moves_the_cells_with_the_robots_and_counts_pushes(tmp_path):
    from microbot.main import app

    scene = tmp_path / "moving.yaml"
    scene.write_text("vessel: {kind: straight, radius: 12, length: 60}\n"
                     "rbc: {volume_fraction: 0.10, seed: 2, motion: {kind: flow}}\n"
                     "flow: {kind: poiseuille, max_speed: 60}\n")
    res = CliRunner().invoke(app, ["simulate", "--vessel", str(scene), "--steps", "40",
                                   "--robots", "8", "--start", "0,0,30", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["pushes"] == sum(r["pushes"] for r in out["final"])
    assert out["pushes"] > 0
