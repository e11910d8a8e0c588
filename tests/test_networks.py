"""SI 3.1 networks: shapes, size, the exact fast path, and safe policy files."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
import torch

from planner.errors import ModelError
from planner.local.networks import Actor, Critic, NetworkConfig, binary_patterns, parameter_count
from planner.local.policy_io import Policy, load_policy, save_policy


def test_shapes_and_parameter_count():
    actor, critic = Actor(), Critic()
    img = torch.zeros(4, 11, 11, 11, dtype=torch.uint8)
    goal = torch.zeros(4, 6)
    a = actor(img, goal)
    assert a.shape == (4, 2) and a.abs().max() <= 1
    assert critic(img, goal, a).shape == (4,)
    assert NetworkConfig().trunk_features() == 64 * 27
    # conv 1→32 (k2): 288; BN 64; conv 32→64: 16 448; BN 128; goal 6→32: 224;
    # merge 1760→64: 112 704; out 64→2: 130.
    assert parameter_count(actor) == 288 + 64 + 16448 + 128 + 224 + 112704 + 130
    assert parameter_count(critic) == 288 + 64 + 16448 + 128 + 288 + 112704 + 65


def test_binary_patterns_follow_the_conv_weight_order():
    img = torch.zeros(1, 3, 3, 3, dtype=torch.uint8)
    img[0, 0, 0, 0] = 1  # padded index (1, 1, 1): offset (1, 1, 1) of output (0, 0, 0)
    pat = binary_patterns(img)
    assert pat[0, 0, 0, 0] == 1 << 7
    assert pat[0, 1, 1, 1] == 1  # offset (0, 0, 0) of output (1, 1, 1)
    assert pat[0, 1, 0, 0] == 1 << 3  # offset (0, 1, 1)


@pytest.mark.parametrize("training", [True, False])
@pytest.mark.parametrize("density", [0.0, 0.1, 0.5])
def test_fast_trunk_equals_the_plain_layers(training, density):
    torch.manual_seed(0)
    actor = Actor()
    for bn in (actor.trunk.bn1, actor.trunk.bn2):  # negative scales exercise the min-pool
        bn.weight.data.uniform_(-1.5, 1.5)
        bn.bias.data.uniform_(-0.5, 0.5)
        bn.running_mean.uniform_(-0.2, 0.2)
        bn.running_var.uniform_(0.5, 2.0)
    ref = copy.deepcopy(actor)
    actor.train(training)
    ref.train(training)
    img = (torch.rand(32, 11, 11, 11) < density).to(torch.uint8)
    img[:3] = 0
    fast = actor.trunk(img)
    slow = ref.trunk.forward_reference(img)
    assert torch.allclose(fast, slow, atol=2e-5, rtol=1e-5)
    w = torch.randn_like(fast)
    (fast * w).sum().backward()
    (slow * w).sum().backward()
    for (name, p), (_, q) in zip(actor.trunk.named_parameters(), ref.trunk.named_parameters()):
        if name.endswith("bias") and name.startswith("conv") and training:
            continue  # zero in exact arithmetic under batch statistics: both sides are noise
        scale = max(q.grad.abs().max().item(), 1.0)
        assert (p.grad - q.grad).abs().max().item() <= 2e-3 * scale, name
    for a, b in [(actor.trunk.bn1, ref.trunk.bn1), (actor.trunk.bn2, ref.trunk.bn2)]:
        assert torch.allclose(a.running_mean, b.running_mean, atol=1e-6)
        assert torch.allclose(a.running_var, b.running_var, atol=1e-5)


def test_policy_round_trip(tmp_path):
    actor = Actor()
    path = tmp_path / "p.safetensors"
    save_policy(path, Policy(actor, 2.5, 100.0, 100.0, 1.0, info={"updates": 7}))
    policy = load_policy(path)
    for k, v in actor.state_dict().items():
        assert torch.equal(v, policy.actor.state_dict()[k])
    assert policy.v_sp == 100 and policy.w_max == 100 and policy.sensor_pixel == 2.5
    assert policy.info == {"updates": 7}
    assert path.stat().st_size < 5 * 2**20


class _Payload:
    def __reduce__(self):
        return (open, ("/tmp/microbot-pwned", "w"))


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_crafted_pickle_is_refused(tmp_path):
    path = tmp_path / "evil.pt"
    with open(path, "wb") as fh:
        pickle.dump({"actor": _Payload(), "config": {}}, fh)
    with pytest.raises(ModelError, match="refused"):
        load_policy(path)
    import os

    assert not os.path.exists("/tmp/microbot-pwned")
    path = tmp_path / "evil2.pt"
    torch.save({"actor": _Payload()}, path)
    with pytest.raises(ModelError, match="refused"):
        load_policy(path)


def test_corrupt_missing_and_mismatched_models(tmp_path):
    with pytest.raises(ModelError, match="no such model file"):
        load_policy(tmp_path / "none.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json}" + bytes(40))
    with pytest.raises(ModelError, match="not a readable policy"):
        load_policy(junk)
    small = Actor(NetworkConfig(sensor_width=7))
    path = tmp_path / "w7.safetensors"
    save_policy(path, Policy(small, 2.5, 100, 100, 1))
    with pytest.raises(ModelError, match="sensor_width 7 \\(expected 11\\)"):
        load_policy(path, expect=NetworkConfig())
    truncated = tmp_path / "cut.safetensors"
    truncated.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ModelError):
        load_policy(truncated)


def test_network_config_from_plain_data_names_the_bad_key():
    from planner.errors import MicrobotError

    assert NetworkConfig.from_dict({}) == NetworkConfig()
    assert NetworkConfig.from_dict({"sensor_width": 7.0}).sensor_width == 7
    for data, words in [({"sensor_width": 8}, "sensor_width: must be odd"),
                        ({"goal_units": 0}, "goal_units: must be > 0"),
                        ({"merge_units": True}, "merge_units: expected a whole number"),
                        ({"merge_units": float("inf")}, "merge_units: expected a whole number"),
                        ({"conv3_filters": 8}, "conv3_filters: unknown network option")]:
        with pytest.raises(MicrobotError, match=words):
            NetworkConfig.from_dict(data, "f.yaml", prefix="network.")


@pytest.mark.parametrize("layout", ["network", "nested config", "flat config"])
def test_a_checkpoint_carries_its_network(tmp_path, layout):
    """A training checkpoint is read as a policy from its own records: the network entry of
    today's checkpoints, or the config of older ones (nested, or the first flat keys)."""
    net = NetworkConfig(sensor_width=5, conv1_filters=4, conv2_filters=4, goal_units=8,
                        merge_units=16)
    actor = Actor(net)
    config = {"sensor_pixel": 2.0, "success_radius": 1.5}
    ckpt = {"format": "microbot-checkpoint", "actor": actor.state_dict(),
            "robot": {"v_sp": 100.0, "w_max": 50.0}, "updates": 3}
    if layout == "network":
        ckpt["network"] = net.as_dict()
        ckpt["config"] = {**config, "network": NetworkConfig().as_dict()}  # the entry wins
    elif layout == "nested config":
        ckpt["config"] = {**config, "network": net.as_dict()}
    else:
        ckpt["config"] = {**config, **net.as_dict()}
    path = tmp_path / "checkpoint.pt"
    torch.save(ckpt, path)
    policy = load_policy(path, expect=net)
    assert policy.network == net and policy.sensor_pixel == 2.0 and policy.w_max == 50.0
    for k, v in actor.state_dict().items():
        assert torch.equal(v, policy.actor.state_dict()[k])
    with pytest.raises(ModelError, match="another network"):
        load_policy(path)  # the SI's sizes are expected by default


def test_policy_io_needs_nothing_from_the_trainer():
    import subprocess
    import sys

    code = ("import sys, planner.local.policy_io; "
            "print(sorted(m for m in sys.modules if m.startswith('planner.train')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"
