"""Controllers: the SI 3.5 mapping on hand-computed cases, greedy steering, the policy wrapper."""

from __future__ import annotations

import numpy as np
import pytest

from planner.config import FlowSpec, RobotSpec, VesselSpec
from planner.geometry.world import World
from planner.local.controllers import (GreedyController, PolicyController, effective_direction,
                                       map_actions)
from planner.local.networks import Actor
from planner.local.policy_io import Policy
from planner.sim.dynamics import RobotState, Simulator


def test_speed_ratio_mapping_hand_computed():
    a_star = np.array([[0.5, -0.2], [1.0, -1.0]])
    v = np.array([100.0, 100.0])
    # Trained at v* = 100, w* = 100; robot r_vw = 2 (w_max = 50) at the same speed: the same
    # curvature needs ω = a* · 100, clipped to ±50, i.e. a = 2 a* clipped to ±1.
    assert np.allclose(map_actions(a_star, v, 100, 100, 50), [[1.0, -0.4], [1.0, -1.0]])
    # r_vw = 0.5 (w_max = 200): rotational decisions shrink, a = a*/2.
    assert np.allclose(map_actions(a_star, v, 100, 100, 200), a_star / 2)
    # Same robot: identity.
    assert np.allclose(map_actions(a_star, v, 100, 100, 100), a_star)
    # Flow doubling the effective speed: twice the turn rate for the same curvature.
    assert np.allclose(map_actions(np.array([[0.3, 0.1]]), np.array([200.0]), 100, 100, 100),
                       [[0.6, 0.2]])


def test_effective_direction_under_flow():
    p = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    u = np.array([[0.0, 50.0, 0.0], [0.0, 0.0, -100.0]])
    p_f, v_f = effective_direction(p, u, 100.0)
    assert np.allclose(p_f[0], np.array([100, 50, 0]) / np.hypot(100, 50))
    assert v_f[0] == pytest.approx(np.hypot(100, 50))
    assert np.allclose(p_f[1], p[1]) and v_f[1] == 0  # cancelled: fall back on p


def test_greedy_turns_toward_the_target_and_reaches_it():
    world = World.build(VesselSpec("free"))
    sim = Simulator(world, RobotSpec())
    g = GreedyController(sim)
    pos = np.zeros((4, 3))
    ori = np.tile([1.0, 0.0, 0.0], (4, 1))
    targets = np.array([[0, 10.0, 0], [0, -10.0, 0], [0, 0, 10.0], [10.0, 0, 0]])
    a = g.act(pos, ori, targets)
    # A quarter turn is asked for in one step: (π/2) / (w_max · control_dt) = π/4.
    quarter = np.pi / 4
    assert np.allclose(a[:3], [[quarter, 0], [-quarter, 0], [0, quarter]])  # +e1 left, +e2 up
    assert np.allclose(a[3], 0)
    behind = g.act(np.zeros((1, 3)), np.array([[1.0, 0, 0]]), np.array([[-10.0, 1e-3, 0]]))
    assert behind[0, 0] == pytest.approx(1.0)  # saturates
    state = RobotState.create([[0.0, 0, 0]], [[-1.0, 0, 0]])
    rng = np.random.default_rng(0)
    target = np.array([[20.0, 15.0, -10.0]])
    for _ in range(60):
        sim.step(state, g.act(state.positions, state.orientations, target), rng)
        if np.linalg.norm(state.positions - target) <= 2:
            break
    assert np.linalg.norm(state.positions - target) <= 2


def test_policy_controller_applies_the_mapping():
    world = World.build(VesselSpec("free"))
    torch_actor = Actor().eval()
    policy = Policy(torch_actor, sensor_pixel=2.5, v_sp=100.0, w_max=100.0, success_radius=1.0)
    pos = np.zeros((3, 3))
    ori = np.tile([0.0, 0.0, 1.0], (3, 1))
    targets = np.array([[5.0, 0, 0], [0, 5.0, 3], [0, 0, 9.0]])
    base = PolicyController(policy, Simulator(world, RobotSpec())).act(pos, ori, targets)
    slow_turner = PolicyController(policy, Simulator(world, RobotSpec(r_vw=4.0)))
    assert np.allclose(slow_turner.act(pos, ori, targets), np.clip(4 * base, -1, 1))
    flowing = PolicyController(policy, Simulator(world, RobotSpec(),
                                                 FlowSpec("uniform", (0.0, 0.0, 100.0))))
    # Flow along p: p_f = p and v_f = 2 v*, so the same observation with twice the action.
    assert np.allclose(flowing.act(pos, ori, targets), np.clip(2 * base, -1, 1), atol=1e-6)
    passive = PolicyController(policy, Simulator(world, RobotSpec(v_sp=0.0)))
    assert np.allclose(passive.act(pos, ori, targets), 0)
