"""What the shipped policy does (issue 11), tested on the file in models/: it turns away from a
cell between it and its goal and arrives where greedy is pinned, flies straight with an empty
view and the goal ahead, and its frame stays continuous along ±z."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.config import CellSpec, RbcSpec, RobotSpec, VesselSpec
from planner.geometry.world import World
from planner.local.controllers import make_controller
from planner.local.policy_io import load_policy
from planner.sim.dynamics import RobotState, Simulator


@pytest.fixture(scope="module")
def shipped():
    return load_policy()


def _fly(kind, policy, world, start, heading, target, steps=60):
    """Fly one robot, noise off; returns (arrived step or None, positions (k, 3), collisions)."""
    sim = Simulator(world, RobotSpec(noise=False))
    ctrl = make_controller(kind, sim, policy)
    state = RobotState.create([start], [heading])
    target = np.asarray([target], dtype=float)
    track, hits = [], 0
    for k in range(steps):
        hit = sim.step_turns(state, ctrl.turns(state.positions, state.orientations, target), None)
        hits += int(np.count_nonzero(hit))
        track.append(state.positions[0].copy())
        if np.linalg.norm(state.positions[0] - target[0]) < 2.0:
            return k + 1, np.array(track), hits
    return None, np.array(track), hits


def _fly_batch(kind, policy, world, n, target, steps, seed, look_at=6):
    """n robots from the origin heading +z toward ``target``, noise on (seeded): the step each
    arrived (0: never) and each one's distance from the z axis after ``look_at`` steps."""
    sim = Simulator(world, RobotSpec())
    ctrl = make_controller(kind, sim, policy)
    state = RobotState.create(np.zeros((n, 3)), np.tile([0.0, 0.0, 1.0], (n, 1)))
    goal = np.tile(target, (n, 1))
    rng = np.random.default_rng(seed)
    arrived = np.zeros(n, dtype=int)
    side = None
    for k in range(1, steps + 1):
        sim.step_turns(state, ctrl.turns(state.positions, state.orientations, goal), rng)
        if k == look_at:
            side = np.hypot(state.positions[:, 0], state.positions[:, 1])
        new = (np.linalg.norm(state.positions - goal, axis=1) < 2.0) & (arrived == 0)
        arrived[new] = k
    return arrived, side


def test_a_cell_between_robot_and_goal_makes_the_shipped_policy_turn_away_and_arrive(shipped):
    # The occluded suite's scene: a face-on cell (16 a across) halfway to a goal 24 a ahead.
    # Greedy flies into the cell and is pinned there; so is the potential field, whose push
    # has no sideways part dead ahead of a face-on cell.
    world = World.from_specs(VesselSpec("free"),
                             RbcSpec(cells=(CellSpec((0.0, 0.0, 12.0), (0.0, 0.0, 1.0), 2.0),)))
    target = (0.0, 0.0, 24.0)
    arrived, side = _fly_batch("policy", shipped, world, 20, target, 100, seed=0)
    assert (arrived > 0).sum() >= 18
    assert np.median(side) > 2.0  # it has turned away within six steps
    for kind in ("greedy", "potential"):
        pinned, side = _fly_batch(kind, shipped, world, 20, target, 100, seed=0)
        assert (pinned > 0).sum() <= 2, kind
    assert np.median(side) < 1.5


def test_empty_view_goal_ahead_gives_no_turn(shipped):
    world = World.from_specs(VesselSpec("free"), RbcSpec())
    arrived, track, _ = _fly("policy", shipped, world, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0),
                             (0.0, 0.0, 80.0))
    assert arrived is not None  # within 2 a of z = 80 after 39 steps of 2 a, never off the line
    assert np.allclose(track[:, 2], 2.0 * np.arange(1, len(track) + 1))
    assert np.abs(track[:, :2]).max() < 1e-6


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_shipped_policy_flies_straight_along_the_poles(shipped, sign):
    # Along ±z the authors' atan2 frame is singular; the shipped frame is not, so an off-axis
    # goal is reached as greedy reaches it (no roll jumps, no weave).
    world = World.from_specs(VesselSpec("free"), RbcSpec())
    target = (6.0, -4.0, sign * 60.0)
    arrived, track, _ = _fly("policy", shipped, world, (0.0, 0.0, 0.0), (0.0, 0.0, sign),
                             target)
    greedy, _, _ = _fly("greedy", shipped, world, (0.0, 0.0, 0.0), (0.0, 0.0, sign), target)
    assert arrived is not None and arrived <= greedy + 1
    heading = np.diff(track, axis=0)
    heading /= np.linalg.norm(heading, axis=1, keepdims=True)
    turns = np.arccos(np.clip((heading[1:] * heading[:-1]).sum(axis=1), -1, 1))
    assert turns.max() < math.radians(2.0)
