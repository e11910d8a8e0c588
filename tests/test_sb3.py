"""Stable-Baselines3 on GoalNav-v0: the features extractor is the SI 3.1 network, and the
example of the README (its section "Training with Stable-Baselines3") runs as written (with fewer steps)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "README.md"
SECTION = "## Training with Stable-Baselines3"


def _require_sb3():
    return pytest.importorskip(
        "stable_baselines3", reason="Stable-Baselines3 is not installed (pip install '.[sb3]')"
    )


def test_microbot_imports_no_sb3_and_says_what_to_install_without_it():
    code = (
        "import importlib, pkgutil, sys\n"
        "import planner.train\n"
        "for m in pkgutil.iter_modules(planner.train.__path__):\n"
        "    if m.name != 'sb3':\n"
        "        importlib.import_module('planner.train.' + m.name)\n"
        "assert 'stable_baselines3' not in sys.modules, 'planner.train imports SB3'\n"
        "sys.modules['stable_baselines3'] = None  # as if it were not installed\n"
        "try:\n"
        "    import planner.train.sb3\n"
        "except ImportError as exc:\n"
        "    print(exc)\n"
    )
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, text=True,
                          capture_output=True, timeout=240)
    assert done.returncode == 0, done.stderr
    assert "pip install 'microbot[sb3]'" in done.stdout


def test_goal_input_is_the_sensor_goal_vector():
    _require_sb3()
    from planner.sim.sensor import goal_vector
    from planner.train.sb3 import goal_input

    rng = np.random.default_rng(0)
    pos, goal = rng.normal(0, 10, (64, 3)), rng.normal(0, 10, (64, 3))
    p = rng.normal(size=(64, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    p[0] = [0.0, 0.0, 1.0]  # the frame's pole
    goal[1] = pos[1]  # zero offset
    got = goal_input(*(torch.tensor(x, dtype=torch.float32) for x in (pos, p, goal)), 13.75)
    np.testing.assert_allclose(got.numpy(), goal_vector(pos, p, goal, 13.75), atol=1e-6)


def test_the_actor_sb3_builds_is_the_si_actor():
    """Copy an SI 3.1 actor's weights into SB3's and compare outputs on GoalNav observations."""
    _require_sb3()
    import gymnasium as gym
    from stable_baselines3 import DDPG, HerReplayBuffer

    from planner.local.networks import Actor, NetworkConfig
    from planner.sim.sensor import goal_vector
    from planner.train.env import split_observation
    from planner.train.sb3 import sensor_policy_kwargs

    env = gym.make("microbot/GoalNav-v0", scene="data/train-r12-f10.yaml", max_distance=10)
    model = DDPG("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                 buffer_size=1000, policy_kwargs=sensor_policy_kwargs(env), seed=0)
    sb3_actor = model.actor
    si = Actor(NetworkConfig())
    for module in si.modules():  # non-trivial normalisation statistics
        if isinstance(module, torch.nn.BatchNorm3d):
            module.running_mean.uniform_(-0.2, 0.2)
            module.running_var.uniform_(0.5, 2.0)
    extractor, mu = sb3_actor.features_extractor, sb3_actor.mu
    extractor.trunk.load_state_dict(si.trunk.state_dict())
    extractor.goal.load_state_dict(si.goal.state_dict())
    mu[0].load_state_dict(si.merge.state_dict())
    mu[2].load_state_dict(si.out.state_dict())
    obs = [env.reset(seed=s)[0] for s in range(6)]
    batch = {k: np.stack([o[k] for o in obs]) for k in obs[0]}
    images, p = split_observation(batch["observation"], 11)
    assert images.any()
    goals = goal_vector(batch["achieved_goal"], p, batch["desired_goal"], env.unwrapped.sensor.reach)
    si.eval()
    sb3_actor.set_training_mode(False)
    with torch.no_grad():
        want = si(torch.from_numpy(images), torch.from_numpy(goals)).numpy()
        got, _ = model.predict(batch, deterministic=True)
    np.testing.assert_allclose(got, want, atol=1e-5)


def _example_code() -> str:
    text = EXAMPLE.read_text().split(SECTION, 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1, "the README's SB3 section should hold one python block"
    assert "pip install '.[sb3]'" in text
    return blocks[0]


def test_the_documented_example_runs(tmp_path, monkeypatch):
    """The example as written, with 300 env steps and 40 updates instead of 20 000 steps."""
    _require_sb3()
    code = _example_code()
    for old, new in (("total_timesteps=20_000", "total_timesteps=300"),
                     ("learning_starts=1_000", "learning_starts=260")):
        assert old in code, old
        code = code.replace(old, new)
    monkeypatch.chdir(tmp_path)
    torch.set_num_threads(1)
    scope: dict = {}
    exec(compile(code, str(EXAMPLE), "exec"), scope)
    model = scope["model"]
    assert model.num_timesteps == 300 and model._n_updates == 40
    assert (tmp_path / "goalnav-ddpg.zip").exists()
    assert isinstance(scope["info"]["is_success"], bool)
    from stable_baselines3 import DDPG

    loaded = DDPG.load(tmp_path / "goalnav-ddpg.zip", env=scope["env"])
    obs, _ = scope["env"].reset(seed=2)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0],
                                  model.predict(obs, deterministic=True)[0])


def test_batch_statistics_normalise_with_the_batch_even_in_inference():
    _require_sb3()
    import gymnasium as gym
    from stable_baselines3 import DDPG, HerReplayBuffer

    from planner.train.sb3 import sensor_policy_kwargs

    env = gym.make("microbot/GoalNav-v0", scene="data/train-r12-f10.yaml", max_distance=10)
    model = DDPG("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, buffer_size=1000,
                 policy_kwargs=sensor_policy_kwargs(env, batch_statistics=True), seed=0)
    model.policy.set_training_mode(False)
    for net in (model.actor, model.actor_target, model.critic_target):
        extractor = net.features_extractor
        assert extractor.trunk.training and not net.training
    bn = model.actor.features_extractor.trunk.bn2
    bn.running_mean.fill_(5.0)  # would wreck an inference-mode forward
    obs = [env.reset(seed=s)[0] for s in range(4)]
    batch = {k: np.stack([o[k] for o in obs]) for k in obs[0]}
    first, _ = model.predict(batch, deterministic=True)
    model.policy.set_training_mode(True)
    with torch.no_grad():
        tensors, _ = model.policy.obs_to_tensor(batch)
        again = model.actor(tensors).numpy()
    np.testing.assert_allclose(first, again, atol=1e-6)
    assert float(bn.running_mean.mean()) == 5.0  # batch statistics leave the running ones alone
