"""The gymnasium env ``microbot/GoalNav-v0``: registration, flat goal spaces, the checker."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces

from planner.config import VesselSpec
from planner.errors import MicrobotError, SceneError
from planner.geometry.world import World
from planner.train.env import ENV_ID, MicrorobotGoalEnv, split_observation

ROOT = Path(__file__).resolve().parents[1]


def _fresh_python(code: str, cwd: Path) -> str:
    """Run ``code`` in a new interpreter outside the checkout; returns its stdout."""
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    env.pop("PYTHONPATH", None)
    done = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, text=True,
                          capture_output=True, timeout=240)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_gym_make_through_the_entry_point_passes_the_checker(tmp_path):
    """What gymnasium 0.29 does at ``import gymnasium`` (1.x reads no entry points): load the
    package's ``gymnasium.envs`` entry point and call it; then ``gym.make`` by id alone."""
    out = _fresh_python(
        "import json, sys\n"
        "from importlib.metadata import entry_points\n"
        "import gymnasium as gym\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "eps = [e for e in entry_points(group='gymnasium.envs') if e.name == 'microbot']\n"
        "assert eps, 'no gymnasium.envs entry point: reinstall with pip install -e .'\n"
        "eps[0].load()()\n"
        "light = 'planner.train.env' not in sys.modules\n"
        "env = gym.make('microbot/GoalNav-v0', scene='free', max_distance=8, max_steps=20)\n"
        "check_env(env.unwrapped, skip_render_check=True)\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(json.dumps({'light': light, 'value': eps[0].value,\n"
        "                  'shape': list(obs['observation'].shape)}))\n",
        tmp_path,
    )
    got = json.loads(out.strip().splitlines()[-1])
    assert got == {"light": True, "value": "planner.train.registration:register_envs",
                   "shape": [11**3 + 3]}


def test_module_prefixed_id_registers_on_the_fly(tmp_path):
    out = _fresh_python(
        "import gymnasium as gym\n"
        "env = gym.make('planner.train.env:microbot/GoalNav-v0', sensor_width=5)\n"
        "print(env.observation_space['observation'].shape)\n",
        tmp_path,
    )
    assert out.strip() == "(128,)"


def test_spaces_are_flat_goal_spaces_and_the_checker_passes():
    from gymnasium.utils.env_checker import check_env

    env = MicrorobotGoalEnv(World.build(VesselSpec("straight", radius=12, length=60)),
                            max_distance=10)
    check_env(env, skip_render_check=True)
    space = env.observation_space
    assert set(space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    assert all(isinstance(s, spaces.Box) for s in space.spaces.values())  # SB3: no nesting
    assert space["observation"].shape == (11**3 + 3,)
    assert space["observation"].dtype == np.float32
    obs, _ = env.reset(seed=3)
    assert space.contains(obs)


def test_observation_is_the_sensor_image_then_the_orientation():
    env = MicrorobotGoalEnv(World.build(VesselSpec("straight", radius=12, length=60)),
                            max_distance=10)
    obs, _ = env.reset(seed=4)
    obs, *_ = env.step(np.array([0.3, -0.5], np.float32))
    state = env._state  # noqa: SLF001 - the test reads the env's own state to compare
    images, orientation = split_observation(obs["observation"], 11)
    expected = env.sensor.images(state.positions, state.orientations)[0]
    assert images.any() and np.array_equal(images, expected)  # the vessel wall is in view
    np.testing.assert_allclose(orientation, state.orientations[0], atol=1e-7)
    np.testing.assert_array_equal(obs["achieved_goal"], state.positions[0])
    batch = np.stack([obs["observation"]] * 4)
    assert split_observation(batch, 11)[0].shape == (4, 11, 11, 11)


def test_compute_reward_is_vectorised_as_her_needs():
    env = MicrorobotGoalEnv(success_radius=1.0)
    desired = np.zeros((5, 3))
    achieved = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.01, 0], [3, 0, 0], [0, 0, -0.5]])
    reward = env.compute_reward(achieved, desired, [{}] * 5)
    assert reward.shape == (5,) and reward.tolist() == [1.0, 1.0, 0.0, 0.0, 1.0]
    assert float(env.compute_reward(achieved[1], desired[1], {})) == 1.0


def test_an_episode_ends_on_success_or_after_max_steps():
    env = MicrorobotGoalEnv(max_steps=3, max_distance=30, min_distance=25)
    env.reset(seed=0)
    flags = [env.step(np.zeros(2, np.float32))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]
    env = MicrorobotGoalEnv(success_radius=1e6)  # every step reaches the goal
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert (reward, terminated, truncated, info["is_success"]) == (1.0, True, False, True)


def test_the_same_seed_gives_the_same_episode():
    def episode():
        env = MicrorobotGoalEnv(max_steps=5)
        obs, _ = env.reset(seed=11)
        out = [obs["desired_goal"], obs["achieved_goal"]]
        for _ in range(5):
            out.append(env.step(np.array([0.5, 0.5], np.float32))[0]["achieved_goal"])
        return np.stack(out)

    np.testing.assert_array_equal(episode(), episode())


def test_the_scene_keyword_picks_world_robot_and_flow(tmp_path):
    scene = tmp_path / "narrow.yaml"
    scene.write_text(
        "vessel: {kind: straight, radius: 8, length: 60}\n"
        "flow: {kind: uniform, velocity: [0, 0, 5]}\n"
        "robot: {r_vw: 2}\n"
    )
    env = MicrorobotGoalEnv(scene=scene, max_distance=6)
    assert env.world.vessel.spec.radius == 8 and env.robot.r_vw == 2
    assert env.flow.kind == "uniform"
    obs, _ = env.reset(seed=1)
    assert split_observation(obs["observation"], 11)[0].any()  # walls within the sensor
    free = MicrorobotGoalEnv(scene="free")
    assert free.world.vessel.is_free
    in_checkout = MicrorobotGoalEnv(scene="data/train-r12-f10.yaml", max_distance=6)
    assert len(in_checkout.world.cells) > 0
    bundled = MicrorobotGoalEnv(scene="train-r12-f10", max_distance=6)  # by name, any folder
    assert bundled.world.vessel.spec == in_checkout.world.vessel.spec
    np.testing.assert_array_equal(bundled.world.cells.centers, in_checkout.world.cells.centers)


@pytest.mark.parametrize("kwargs, message", [
    (dict(sensor_width=4), "sensor_width: must be a positive odd number"),
    (dict(success_radius=0), "success_radius: must be > 0"),
    (dict(max_steps=0), "max_steps"),
    (dict(min_distance=-1), "min_distance"),
    (dict(sensor_pixel=0), "sensor_pixel"),
])
def test_bad_options_are_microbot_errors(kwargs, message):
    with pytest.raises(MicrobotError, match=message):
        MicrorobotGoalEnv(**kwargs)


def test_bad_scenes_are_scene_errors(tmp_path):
    with pytest.raises(SceneError, match="no such scene file"):
        MicrorobotGoalEnv(scene=tmp_path / "missing[1].yaml")
    with pytest.raises(SceneError, match="not both"):
        MicrorobotGoalEnv(World.build(VesselSpec("free")), scene="free")


def test_the_id_is_registered_on_import():
    import gymnasium as gym

    assert ENV_ID == "microbot/GoalNav-v0" and ENV_ID in gym.registry
