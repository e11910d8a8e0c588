"""Eq. 1: Brownian statistics, exact noise-free motion, turning, collisions, reproducibility."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.config import FlowSpec, RbcSpec, RobotSpec, VesselSpec
from planner.geometry.placement import random_unit_vectors
from planner.geometry.world import World
from planner.sim.dynamics import RobotState, Simulator, spawn_generators
from planner.sim.frame import local_frame


def _free(robot: RobotSpec, flow: FlowSpec | None = None) -> Simulator:
    return Simulator(World.build(VesselSpec("free")), robot, flow)


def test_local_frame_is_right_handed_and_orthonormal(rng):
    p = random_unit_vectors(rng, 1000)
    p = np.concatenate([p, [[0, 0, 1.0], [0, 0, -1.0]]])  # the documented pole fallback
    e1, e2 = local_frame(p)
    for a, b in [(p, e1), (p, e2), (e1, e2)]:
        assert np.allclose((a * b).sum(1), 0, atol=1e-12)
    assert np.allclose(np.linalg.norm(e1, axis=1), 1) and np.allclose(np.linalg.norm(e2, axis=1), 1)
    assert np.allclose(np.cross(p, e1), e2)
    assert np.allclose(e1[:, 2], 0)  # e1 is horizontal
    assert np.allclose(e1[-2], [0, 1, 0]) and np.allclose(e2[-2], [-1, 0, 0])


def test_mean_square_displacement_is_6_dt_t():
    robot = RobotSpec(v_sp=0.0, d_t=4 / 3, d_r=1.0)
    sim = _free(robot)
    n, steps = 4000, 50
    state = RobotState.create(np.zeros((n, 3)), np.tile([1.0, 0, 0], (n, 1)))
    rng = np.random.default_rng(1)
    for _ in range(steps):
        sim.step(state, np.zeros((n, 2)), rng)
    t = steps * robot.control_dt
    msd = (state.positions**2).sum(axis=1).mean()
    # |Δr|² = 2 D_t t χ²₃: relative standard error sqrt(6 / n) / 3 = 1.3 %.
    assert msd == pytest.approx(6 * robot.d_t * t, rel=0.06)
    assert np.abs(state.positions.mean(axis=0)).max() < 0.1


@pytest.mark.parametrize("t", [0.1, 0.5, 1.0])
def test_orientation_decorrelates_as_exp_minus_2_dr_t(t):
    robot = RobotSpec(v_sp=0.0, d_r=1.0)
    sim = _free(robot)
    n = 4000
    p0 = random_unit_vectors(np.random.default_rng(2), n)
    state = RobotState.create(np.zeros((n, 3)), p0)
    rng = np.random.default_rng(3)
    for _ in range(round(t / robot.control_dt)):
        sim.step(state, np.zeros((n, 2)), rng)
    corr = (state.orientations * p0).sum(axis=1).mean()
    assert corr == pytest.approx(math.exp(-2 * robot.d_r * t), abs=0.03)


def test_noise_free_drift_is_exact():
    robot = RobotSpec(v_sp=100.0, noise=False)
    flow = FlowSpec("uniform", velocity=(3.0, -4.0, 12.5))
    sim = _free(robot, flow)
    p = np.array([0.6, 0.0, 0.8])
    state = RobotState.create([[1.0, 2.0, 3.0]], [p])
    for _ in range(25):
        sim.step(state, np.zeros((1, 2)), np.random.default_rng(0))
    t = 25 * robot.control_dt
    expected = np.array([1.0, 2.0, 3.0]) + (100 * p + np.array(flow.velocity)) * t
    assert np.allclose(state.positions[0], expected, atol=1e-9)
    assert np.allclose(state.orientations[0], p, atol=1e-12)
    assert state.time == pytest.approx(t)


def test_pure_w1_turn_stays_horizontal_with_radius_r_vw():
    # r_vw = 10: the turn per control step (0.2 rad) is small enough that holding the frame
    # through the step shrinks the turn rate by only ~0.3 %.
    robot = RobotSpec(v_sp=100.0, r_vw=10.0, noise=False)
    sim = _free(robot)
    state = RobotState.create([[0.0, 0.0, 5.0]], [[1.0, 0.0, 0.0]])
    pts = []
    for _ in range(40):
        sim.step(state, np.array([[1.0, 0.0]]), np.random.default_rng(0))
        pts.append(state.positions[0].copy())
    pts = np.array(pts)
    assert np.allclose(pts[:, 2], 5.0, atol=1e-12)
    # Fit a circle x² + y² + D x + E y + F = 0.
    x, y = pts[:, 0], pts[:, 1]
    A = np.column_stack([x, y, np.ones_like(x)])
    D, E, F = np.linalg.lstsq(A, -(x**2 + y**2), rcond=None)[0]
    radius = math.sqrt(D**2 / 4 + E**2 / 4 - F)
    assert radius == pytest.approx(robot.r_vw, rel=0.01)
    assert E / -2 > 0  # turns left, toward e1 = +y


def test_w2_tilts_out_of_the_horizontal_plane():
    sim = _free(RobotSpec(noise=False))
    state = RobotState.create([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]])
    sim.step(state, np.array([[0.0, 1.0]]), np.random.default_rng(0))
    assert state.orientations[0, 2] > 0.5 and abs(state.orientations[0, 1]) < 1e-12


def test_robots_never_enter_cells_or_leave_the_vessel():
    world = World.from_specs(VesselSpec("straight", radius=12, length=80), RbcSpec(0.1, (1.5, 2), 4))
    sim = Simulator(world, RobotSpec())
    rng = np.random.default_rng(5)
    lo, hi = world.vessel.bounds()
    pos = rng.uniform(lo, hi, (2000, 3))
    pos = pos[world.feasible(pos)][:300]
    state = RobotState.create(pos, random_unit_vectors(rng, len(pos)))
    for _ in range(300):
        sim.step(state, rng.uniform(-1, 1, (len(pos), 2)), rng)
        assert world.feasible(state.positions).all()
        assert np.isfinite(state.positions).all()
    assert state.collisions.sum() > 0  # the test really exercised the revert


def test_collision_reverts_position_but_turns():
    world = World.build(VesselSpec("straight", radius=5, length=50))
    sim = Simulator(world, RobotSpec(noise=False))
    state = RobotState.create([[3.9, 0.0, 25.0]], [[1.0, 0.0, 0.0]])  # facing the wall
    hits = sim.step(state, np.array([[1.0, 0.0]]), np.random.default_rng(0))
    assert hits[0] > 0
    assert state.positions[0, 0] <= 4.0
    assert state.orientations[0, 1] > 0.5  # p kept turning


def test_poiseuille_profile():
    world = World.build(VesselSpec("straight", radius=10, length=100))
    sim = Simulator(world, RobotSpec(), FlowSpec("poiseuille", max_speed=20.0))
    u = sim.flow_velocity(np.array([[0, 0, 50.0], [5, 0, 50.0], [0, 10, 50.0]]))
    assert np.allclose(u[:, 2], [20.0, 15.0, 0.0]) and np.allclose(u[:, :2], 0)
    curved = World.build(VesselSpec("curved", r1=15))
    sim = Simulator(curved, RobotSpec(), FlowSpec("poiseuille", max_speed=20.0))
    z = 30.0
    on_axis = curved.vessel.axis_point(np.array([z]))
    u = sim.flow_velocity(on_axis)[0]
    assert np.linalg.norm(u) == pytest.approx(20.0)
    assert np.allclose(u / 20.0, curved.vessel.tangent(np.array(z)))


def test_same_seed_same_trajectory_and_batch_size_independence():
    world = World.from_specs(VesselSpec("straight", radius=12, length=60), RbcSpec(0.1, (1.5, 2), 4))
    sim = Simulator(world, RobotSpec())
    grid = np.stack(np.meshgrid(np.arange(-6, 7.0), np.arange(-6, 7.0), [20.0]), -1).reshape(-1, 3)
    start = grid[world.feasible(grid)][0]

    def run(n: int, seed: int) -> np.ndarray:
        state = RobotState.create(np.tile(start, (n, 1)), np.tile([0, 0, 1.0], (n, 1)))
        rngs = spawn_generators(seed, n)
        for _ in range(30):
            sim.step(state, np.full((n, 2), 0.3), rngs)
        return state.positions

    a, b = run(5, 7), run(5, 7)
    assert np.array_equal(a, b)
    assert np.array_equal(run(1, 7)[0], a[0])
    assert not np.array_equal(run(5, 8), a)
