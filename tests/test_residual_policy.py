"""The second kind of policy (issue 11): the goal-aligned frame, the residual actor over greedy,
policy-file metadata, the framed controller, and a training smoke run with all of them."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from planner.config import CellSpec, RbcSpec, RobotSpec, VesselSpec
from planner.geometry.world import World
from planner.local.controllers import GreedyController
from planner.local.networks import Actor
from planner.local.residual import ResidualActor, greedy_action
from planner.local.policy_controller import FramedPolicyController, needs_framed_controller
from planner.local.policy_io import load_policy, save_policy
from planner.sim.dynamics import RobotState, Simulator
from planner.sim.frame import goal_aligned_frame, local_frame
from planner.sim.framed_sensor import framed_images


def _residual_policy(tmp_path, rho=0.5):
    torch.manual_seed(0)
    path = tmp_path / "residual.safetensors"
    save_policy(path, ResidualActor(rho=rho, turn=2.0), 2.5, 100.0, 100.0, 2.0,
                frame="goal-aligned", sensor_rule="feasible")
    return load_policy(path)


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# --- the goal-aligned frame ------------------------------------------------------------------

def test_goal_aligned_frame_puts_the_goal_in_the_e1_half_plane():
    rng = np.random.default_rng(1)
    p = _unit(rng.normal(size=(200, 3)))
    d = 20 * rng.normal(size=(200, 3))
    e1, e2 = goal_aligned_frame(p, d, None)
    for v in (e1, e2):
        assert np.allclose(np.linalg.norm(v, axis=1), 1)
        assert np.allclose((v * p).sum(axis=1), 0, atol=1e-12)
    assert np.allclose((e1 * e2).sum(axis=1), 0, atol=1e-12)
    assert np.allclose(np.cross(p, e1), e2)
    off_axis = np.abs(_unit(d) * p).sum(axis=1) < math.cos(math.radians(2.0))
    assert off_axis.sum() > 190
    assert np.allclose((d * e2).sum(axis=1)[off_axis], 0, atol=1e-9)  # no e2 component
    assert ((d * e1).sum(axis=1)[off_axis] > 0).all()


def test_goal_aligned_frame_carries_e1_over_near_the_axis():
    p = np.array([[0.0, 0.0, 1.0]])
    prev = _unit([[1.0, 1.0, 0.0]])
    e1, _ = goal_aligned_frame(p, [[0.0, 0.0, 30.0]], prev)  # dead ahead: carried over
    assert np.allclose(e1, prev)
    e1, _ = goal_aligned_frame(p, [[0.0, 0.0, 30.0]], None)  # first step: fixed, finite
    assert np.isfinite(e1).all() and np.isclose(np.linalg.norm(e1), 1)


def test_frame_is_continuous_along_plus_z():
    """A robot flying along +z (heading wobbling by 1 mrad a step) through a still scene of
    cells: the goal-aligned frame and the image change a little from step to step, where the
    authors' atan2 frame rolls at random."""
    cells = (CellSpec((4.0, 0.0, 12.0), (0.0, 0.0, 1.0), 1.5),
             CellSpec((-3.0, 5.0, 20.0), (1.0, 0.0, 1.0), 2.0))
    world = World.from_specs(VesselSpec("free"), RbcSpec(cells=cells))
    rng = np.random.default_rng(3)
    p = np.array([[0.0, 0.0, 1.0]])
    r = np.zeros((1, 3))
    target = np.array([[0.0, 0.0, 200.0]])
    e1 = None
    rolls, authors_rolls, changed = [], [], []
    image = authors_e1 = None
    for _ in range(12):
        new_e1, e2 = goal_aligned_frame(p, target - r, e1)
        img = framed_images(world, r, p, new_e1, e2, rule="feasible")
        a1, _ = local_frame(p)
        if e1 is not None:
            rolls.append(math.acos(min(1.0, float((new_e1 * e1).sum()))))
            authors_rolls.append(math.acos(np.clip(float((a1 * authors_e1).sum()), -1, 1)))
            changed.append(int((img != image).sum()))
        e1, image, authors_e1 = new_e1, img, a1
        r = r + 0.5 * p
        p = _unit(p + 1e-3 * rng.normal(size=(1, 3)))
    assert max(rolls) < 0.01  # rad
    assert max(authors_rolls) > 0.5  # the atan2 frame jumps at the pole
    assert image.any() and max(changed) <= 0.05 * image.size


# --- the residual actor ----------------------------------------------------------------------

def test_untrained_residual_actor_is_greedy():
    torch.manual_seed(0)
    actor = ResidualActor(rho=0.8, turn=2.0).eval()
    rng = np.random.default_rng(0)
    img = torch.from_numpy((rng.random((64, 11, 11, 11)) < 0.2).astype(np.uint8))
    angle = rng.uniform(0, math.pi, 64)
    goal = np.zeros((64, 6), np.float32)
    goal[:, 0], goal[:, 1] = np.cos(angle), np.sin(angle)
    goal[:, 3:] = _unit(rng.normal(size=(64, 3)))
    out = actor(img, torch.from_numpy(goal)).detach().numpy()
    assert np.allclose(out[:, 0], np.minimum(1.0, angle / 2.0), atol=1e-6)
    assert np.allclose(out[:, 1], 0, atol=1e-7)
    assert torch.allclose(greedy_action(torch.from_numpy(goal), 2.0), torch.from_numpy(out))
    # The same layers as the plain actor: one state dict for both.
    assert ResidualActor().state_dict().keys() == Actor().state_dict().keys()


def test_untrained_residual_controller_flies_like_greedy(tmp_path):
    policy = _residual_policy(tmp_path)
    assert needs_framed_controller(policy) and policy.action == "residual"
    cells = (CellSpec((0.0, 0.0, 15.0), (0.0, 0.0, 1.0), 2.0),)
    world = World.from_specs(VesselSpec("free"), RbcSpec(cells=cells))
    sim = Simulator(world, RobotSpec())
    ctrl, greedy = FramedPolicyController(policy, sim), GreedyController(sim)
    rng = np.random.default_rng(2)
    pos = rng.normal(size=(30, 3))
    ori = _unit(rng.normal(size=(30, 3)))
    tgt = pos + 2 * ori + rng.normal(size=(30, 3))  # within greedy's unsaturated range
    keep = np.einsum("ij,ij->i", _unit(tgt - pos), ori) > math.cos(1.9)
    a, b = ctrl.act(pos, ori, tgt)[keep], greedy.act(pos, ori, tgt)[keep]
    assert keep.sum() > 10 and np.allclose(a, b, atol=1e-9)


def test_empty_sensor_goal_ahead_gives_no_turn(tmp_path):
    policy = _residual_policy(tmp_path)
    sim = Simulator(World.from_specs(VesselSpec("free"), RbcSpec()), RobotSpec(noise=False))
    ctrl = FramedPolicyController(policy, sim)
    state = RobotState.create([[0.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    turns = []
    for _ in range(20):
        act = ctrl.act(state.positions, state.orientations, np.array([[0.0, 0.0, 80.0]]))
        turns.append(float(np.linalg.norm(act)))
        sim.step(state, act, None)
    assert max(turns) < 1e-6
    assert state.positions[0, 2] == pytest.approx(40.0)


def test_shipped_first_kind_policy_loads_as_before():
    policy = load_policy()
    assert (policy.frame, policy.sensor_rule, policy.action) in {
        ("authors", "cells", "plain"), ("goal-aligned", "feasible", "residual")}
    if policy.first_kind:
        assert not needs_framed_controller(policy) and type(policy.actor) is Actor


def test_residual_metadata_round_trip(tmp_path):
    policy = _residual_policy(tmp_path, rho=0.7)
    assert (policy.frame, policy.sensor_rule, policy.residual_scale) == (
        "goal-aligned", "feasible", 0.7)
    assert isinstance(policy.actor, ResidualActor) and policy.actor.turn == 2.0


# --- training with every new option ----------------------------------------------------------

def test_residual_training_smoke(tmp_path):
    from planner.train.config import TrainConfig
    from planner.train.ddpg import Trainer

    cfg = TrainConfig.from_dict({
        "frame": "goal-aligned", "sensor_rule": "feasible", "action": "residual",
        "residual_scale": 0.5, "collision_cost": 0.02, "caps_temporal": 0.01,
        "actor_warmup": 2, "mirror": True, "environments": ["free", "occluded"],
        "n_robots": 4, "batch_size": 16, "learning_starts": 16, "total_updates": 6,
        "log_every": 3, "eval_every": 6, "max_steps": 20, "threads": 1,
    })
    trainer = Trainer(cfg, tmp_path / "run")
    out = trainer.run()
    assert out["updates"] == 6
    policy = load_policy(tmp_path / "run" / "policy.safetensors")
    assert (policy.frame, policy.sensor_rule, policy.action) == (
        "goal-aligned", "feasible", "residual")
    ckpt_policy = load_policy(tmp_path / "run" / "checkpoint.pt")
    assert ckpt_policy.action == "residual" and ckpt_policy.frame == "goal-aligned"
    row = trainer.log.last
    assert math.isfinite(row["slope_at_zero"]) and math.isfinite(row["eval_turn_per_step"])
    assert math.isfinite(row["turn_at_zero"])


def test_framed_mirror_flips_w1_and_keeps_frames_orthonormal():
    """The goal-aligned mirror reflects through the plane of p and e2 (w1, image axis 1, the
    goal's e1 entry change sign) and through z = 0 (w2, axis 2, the e2 entry, p_z)."""
    from planner.train.replay import Batch, mirror_framed

    rng = np.random.default_rng(5)
    n = 400
    p0, p1 = _unit(rng.normal(size=(n, 3))), _unit(rng.normal(size=(n, 3)))
    f0 = goal_aligned_frame(p0, rng.normal(size=(n, 3)), None)
    f1 = goal_aligned_frame(p1, rng.normal(size=(n, 3)), None)
    img = (rng.random((n, 5, 5, 5)) < 0.3).astype(np.uint8)
    goal = rng.normal(size=(n, 6)).astype(np.float32)
    goal[:, 3:], act = p0, rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    goal1 = goal.copy()
    goal1[:, 3:] = p1
    batch = Batch(img.copy(), goal.copy(), act.copy(), np.zeros(n, np.float32),
                  np.zeros(n, np.float32), img.copy(), goal1,
                  tuple(v.copy() for v in f0), tuple(v.copy() for v in f1))
    mirror_framed(batch, rng)
    flipped1 = batch.action[:, 0] == -act[:, 0]
    flipped2 = batch.action[:, 1] == -act[:, 1]
    assert 0.3 < flipped1.mean() < 0.7 and 0.3 < flipped2.mean() < 0.7
    assert np.array_equal(batch.img0[flipped1 & ~flipped2], img[flipped1 & ~flipped2][:, :, ::-1])
    assert np.array_equal(np.sign(batch.goal0[:, 1]), np.where(flipped1, -1, 1) * np.sign(goal[:, 1]))
    for e1, e2 in (batch.frame0, batch.frame1):
        assert np.allclose(np.linalg.norm(e1, axis=1), 1) and np.allclose((e1 * e2).sum(1), 0)
    e1, e2 = batch.frame1
    assert np.allclose(np.cross(batch.goal1[:, 3:].astype(float), e1), e2, atol=1e-6)
