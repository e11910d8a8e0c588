"""The residual actor over the potential field, and its gate (issue 11): untrained it is the
potential controller's law, the gate keeps an empty view to the base alone, and its kind
survives a policy file."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from planner.config import RobotSpec, RbcSpec, VesselSpec
from planner.errors import ModelError
from planner.geometry.world import World
from planner.local.policy_io import load_policy, save_policy
from planner.local.potential import PotentialController
from planner.local.repulsion import PotentialGains, ahead_mask
from planner.local.residual import ResidualActor
from planner.local.steering import turn_toward
from planner.sim.dynamics import Simulator


def _goals(rng, n):
    """Goal inputs (n, 6) with the offset inside the first three (any positive scale)."""
    g = rng.normal(size=(n, 3))
    g[:, 0] = np.abs(g[:, 0]) + 0.3  # mostly ahead: unsaturated turns
    goal = np.zeros((n, 6), np.float32)
    goal[:, :3] = 0.7 * g / np.linalg.norm(g, axis=1, keepdims=True)
    goal[:, 3:] = [0.0, 0.0, 1.0]
    return goal


def test_untrained_potential_residual_is_the_potential_law():
    rng = np.random.default_rng(0)
    n = 256
    images = (rng.random((n, 11, 11, 11)) < 0.02).astype(np.uint8)
    goal = _goals(rng, n)
    torch.manual_seed(0)
    actor = ResidualActor(rho=0.5, turn=2.0, base="potential").eval()
    out = actor(torch.from_numpy(images), torch.from_numpy(goal)).detach().numpy()

    sim = Simulator(World.from_specs(VesselSpec("free"), RbcSpec()), RobotSpec())
    law = PotentialController(sim)
    want = turn_toward(law.desired_local(images, goal[:, :3].astype(np.float64)), 2.0)
    unsaturated = np.abs(want).max(axis=1) < 0.99
    assert unsaturated.sum() > 100
    assert np.allclose(out[unsaturated], want[unsaturated], atol=2e-5)
    # and the images matter: the field bends the turn away from greedy's on most rows
    greedy = ResidualActor(rho=0.5, turn=2.0).eval()
    plain = greedy(torch.from_numpy(images), torch.from_numpy(goal)).detach().numpy()
    assert (np.abs(out - plain).max(axis=1) > 1e-3).mean() > 0.5


def test_ahead_gate_keeps_an_empty_view_to_the_base():
    torch.manual_seed(1)
    actor = ResidualActor(rho=0.5, turn=2.0, base="potential", gate="ahead")
    torch.nn.init.constant_(actor.out.bias, 3.0)  # a large correction, wherever it acts
    actor.eval()
    goal = torch.tensor([[1.0, 0.0, 0.0, 0.0, 0.0, 1.0]] * 3)
    images = torch.zeros((3, 11, 11, 11), dtype=torch.uint8)
    images[1, 5, 9, 5] = 1  # ahead-ish (forward offset 0), 10 a to the side: inside the gate
    images[2, 0, 5, 5] = 1  # 12.5 a behind: outside the gate
    out = actor(images, goal).detach().numpy()
    assert np.allclose(out[0], 0, atol=1e-7)  # empty view, goal ahead: no turn at all
    assert np.allclose(out[2], 0, atol=1e-7)
    assert np.linalg.norm(out[1]) > 0.4
    mask = ahead_mask(11, 2.5).reshape(11, 11, 11)
    assert mask[5:].any() and not mask[:5].any()


def test_clear_gate_flies_greedy_wherever_the_way_to_the_goal_is_free():
    torch.manual_seed(2)
    actor = ResidualActor(rho=0.5, turn=2.0, base="potential", gate="clear")
    torch.nn.init.constant_(actor.out.bias, 3.0)  # a large correction, wherever it acts
    actor.eval()
    ahead = ResidualActor(rho=0.5, turn=2.0, base="potential", gate="ahead")
    ahead.load_state_dict(actor.state_dict())
    ahead.eval()
    # goal 10 a dead ahead (the input is the offset over the reach 13.75 a), and a goal 10 a
    # away 60° off to the side (e1)
    side = [math.cos(math.pi / 3), math.sin(math.pi / 3), 0.0]
    rows = [[1, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0], side]
    goal = torch.tensor([[*(10.0 / 13.75 * np.array(r)), 0.0, 0.0, 1.0] for r in rows],
                        dtype=torch.float32)
    images = torch.zeros((5, 11, 11, 11), dtype=torch.uint8)
    images[1, 7, 7, 5] = 1  # 5 a ahead, 5 a aside: repels, but off the way (corridor 2.17 a)
    images[2, 8, 5, 5] = 1  # 7.5 a ahead on the way
    images[3, 10, 5, 5] = 1  # on the line but 12.5 a ahead, past the goal
    images[4, 7, 5, 5] = 1  # dead ahead, but the goal is off to the side: not in the way
    out = actor(images, goal).detach().numpy()
    greedy = ResidualActor(rho=0.5, turn=2.0).eval()(images, goal).detach().numpy()
    assert np.array_equal(out[[0, 1, 3, 4]], greedy[[0, 1, 3, 4]])
    assert np.abs(out[2] - greedy[2]).max() > 0.3
    # the ahead gate acts on every row with a voxel ahead
    out_ahead = ahead(images, goal).detach().numpy()
    assert all(np.abs(out_ahead[i] - greedy[i]).max() > 0.3 for i in (1, 2, 3, 4))
    assert np.array_equal(actor.gate_of(images, goal).flatten().numpy(), [0, 0, 1, 0, 0])


def test_potential_residual_metadata_round_trip(tmp_path):
    path = tmp_path / "p.safetensors"
    gains = PotentialGains(12.0, 8.0)
    for gate in ("ahead", "clear"):
        save_policy(path, ResidualActor(rho=0.3, base="potential", gate=gate, gains=gains),
                    2.5, 100.0, 100.0, 2.0, frame="goal-aligned", sensor_rule="feasible")
        actor = load_policy(path).actor
        assert (actor.base, actor.gate, actor.gains, actor.rho) == ("potential", gate, gains,
                                                                     0.3)
    # an old residual file (no base/gate keys) is still greedy, always
    save_policy(path, ResidualActor(rho=0.3), 2.5, 100.0, 100.0, 2.0,
                frame="goal-aligned", sensor_rule="feasible")
    actor = load_policy(path).actor
    assert (actor.base, actor.gate) == ("greedy", "always")


def _potential_policy_with(path, **metadata):
    """A potential-residual policy file with some metadata entries replaced."""
    from safetensors.torch import load_file, safe_open, save_file

    save_policy(path, ResidualActor(base="potential"), 2.5, 100.0, 100.0, 2.0,
                frame="goal-aligned", sensor_rule="feasible")
    with safe_open(str(path), "pt") as f:
        meta = dict(f.metadata())
    save_file(load_file(str(path)), str(path), metadata={**meta, **metadata})


def test_unknown_residual_base_is_a_model_error(tmp_path):
    path = tmp_path / "p.safetensors"
    _potential_policy_with(path, residual_base="magic")
    with pytest.raises(ModelError, match="residual_base"):
        load_policy(path)


def test_potential_residual_training_smoke(tmp_path):
    from planner.train.config import TrainConfig
    from planner.train.ddpg import Trainer

    cfg = TrainConfig.from_dict({
        "frame": "goal-aligned", "sensor_rule": "feasible", "action": "residual",
        "residual_base": "potential", "residual_gate": "ahead", "residual_scale": 0.5,
        "environments": ["occluded"], "n_robots": 4, "batch_size": 16, "learning_starts": 16,
        "total_updates": 4, "log_every": 2, "eval_every": 4, "max_steps": 20, "threads": 1,
    })
    Trainer(cfg, tmp_path / "run").run()
    for name in ("policy.safetensors", "checkpoint.pt"):
        actor = load_policy(tmp_path / "run" / name).actor
        assert (actor.base, actor.gate) == ("potential", "ahead")
    assert math.isfinite(float(actor.out.weight.detach().abs().sum()))


def test_negative_potential_gain_is_a_model_error(tmp_path):
    path = tmp_path / "p.safetensors"
    _potential_policy_with(path, potential_k_rep="-1")
    with pytest.raises(ModelError, match="k_rep"):
        load_policy(path)
    with pytest.raises(ValueError, match="k_rep"):
        PotentialGains(-1.0, 6.5)
