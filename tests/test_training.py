"""The local-layer learning machinery: curriculum, HER, checkpoints, the gym env, a tiny run."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from planner.config import VesselSpec
from planner.geometry.world import World
from planner.train.config import TrainConfig, curriculum_distance
from planner.train.replay import HindsightReplay

TINY = dict(
    environments=("free",), n_robots=16, max_steps=10, success_radius=2.0, min_distance=3.0,
    curriculum_scale=6.0, curriculum_start=1.0, curriculum_end=1.0, batch_size=64,
    actor_lr=1e-3, critic_lr=1e-3, learning_starts=300, sensor_width=3, conv1_filters=4,
    conv2_filters=4, goal_units=16, merge_units=32, log_every=100, eval_every=0,
    checkpoint_every=1e9, replay_size=20_000, gamma=0.9, threads=1,
)


def test_curriculum_widens_from_start_to_end():
    cfg = TrainConfig(curriculum_scale=20, curriculum_start=0.3, curriculum_end=1.0,
                      curriculum_decay=10_000)
    d = [curriculum_distance(cfg, k) for k in (0, 5_000, 10_000, 50_000, 1e9)]
    assert d[0] == pytest.approx(6.0)
    assert d[2] == pytest.approx(20 * (1 - 0.7 * math.exp(-1)))
    assert all(a < b for a, b in zip(d, d[1:]))
    assert d[-1] == pytest.approx(20.0)


def _episode(t=6, start=(0.0, 0.0, 0.0)):
    pos = np.array(start) + np.arange(t + 1)[:, None] * np.array([2.0, 0.0, 0.0])
    ori = np.tile([1.0, 0.0, 0.0], (t + 1, 1))
    img = np.zeros((t + 1, 5, 5, 5), np.uint8)
    img[:, 2, 2, 2] = 1
    return dict(img0=img[:-1], pos0=pos[:-1], ori0=ori[:-1], action=np.zeros((t, 2)),
                img1=img[1:], pos1=pos[1:], ori1=ori[1:], goal=np.array([100.0, 0, 0]))


def test_her_relabelling_rewards_the_achieved_goal_in_the_robot_frame():
    replay = HindsightReplay(1000, 5, reach=6.25, success_radius=1.0)
    replay.add_episode(**_episode())
    rng = np.random.default_rng(0)
    real = replay.sample(256, 0.0, rng)
    assert (real.reward == 0).all()  # the real goal, 100 a away, is never reached
    assert np.allclose(real.goal0[:, :3], [1, 0, 0])  # clipped to the reach, straight ahead
    her = replay.sample(512, 1.0, rng)
    assert her.img0[:, 2, 2, 2].all() and her.img0.sum() == 512  # images unpacked intact
    # Every relabelled goal is a position reached later (x = 2, 4, ... 12) on the +x axis,
    # seen in the robot's frame: straight ahead, (d·p, 0, 0) with d·p in (0, reach].
    ahead = her.goal0[:, 0] * 6.25
    assert (ahead > 0).all() and np.allclose(her.goal0[:, 1:3], 0)
    near = ahead < 6.25 - 1e-4  # beyond the reach the offset is clipped to it
    assert np.allclose(np.round(ahead[near] / 2), ahead[near] / 2, atol=1e-5)
    assert np.allclose(ahead[~near], 6.25) and near.any() and (~near).any()
    # Reward 1 exactly when the goal is the very next position (goal input of s' is 0).
    hit = np.abs(her.goal1[:, 0]) < 1e-6
    assert np.array_equal(her.reward == 1, hit) and hit.any() and (~hit).any()
    assert np.array_equal(her.done, her.reward)


def test_relabelling_never_crosses_into_an_overwritten_episode():
    replay = HindsightReplay(10, 5, reach=6.25, success_radius=1.0)
    replay.add_episode(**_episode(6))
    replay.add_episode(**_episode(6, start=(500.0, 0, 0)))  # overwrites 2 of the first
    her = replay.sample(2000, 1.0, np.random.default_rng(1))
    assert (np.abs(her.goal0[:, :3]) <= 1 + 1e-6).all()
    assert np.allclose(her.goal0[:, 1:3], 0)
    assert (her.goal0[:, 0] > 0).all()  # a goal from the other episode would lie behind


def test_checkpoint_round_trips_bit_for_bit(tmp_path):
    from planner.train.ddpg import Trainer

    cfg = TrainConfig(**TINY, total_updates=30, seed=3)
    first = Trainer(cfg, tmp_path / "a")
    first.run()
    again = Trainer(cfg, tmp_path / "b", resume=tmp_path / "a")
    a, b = first.checkpoint_state(), again.checkpoint_state()
    for key in ("actor", "critic", "actor_target", "critic_target"):
        for name, tensor in a[key].items():
            assert torch.equal(tensor, b[key][name]), (key, name)
    for key in ("updates", "episodes", "env_steps", "rng", "recent", "world_episodes"):
        assert a[key] == b[key]
    assert torch.equal(a["torch_rng"], b["torch_rng"])
    assert a["actor_opt"]["state"][0]["exp_avg"].equal(b["actor_opt"]["state"][0]["exp_avg"])
    assert len(again.replay) == len(first.replay)
    assert np.array_equal(again.replay.img0[: len(first.replay)], first.replay.img0[: len(first.replay)])
    # Resuming continues the counters and the curriculum rather than restarting them.
    cfg2 = TrainConfig(**TINY, total_updates=40, seed=3)
    more = Trainer(cfg2, tmp_path / "a", resume=tmp_path / "a")
    assert more.updates == 30
    result = more.run()
    assert result["updates"] == 40 and more.episodes > first.episodes


def test_a_few_seconds_of_training_measurably_improves_a_tiny_task():
    from planner.sim.dynamics import RobotState
    from planner.sim.sensor import goal_vector
    from planner.train.ddpg import Trainer
    from planner.train.tasks import sample_tasks

    torch.manual_seed(0)
    trainer = Trainer(TrainConfig(**TINY, total_updates=500, seed=1), "/tmp/microbot-tiny-run")
    world = trainer.worlds[0]

    def success() -> float:
        rng = np.random.default_rng(5)
        start, heading, goal = sample_tasks(world.world, 200, 6.0, 3.0, rng)
        state = RobotState.create(start, heading)
        done = np.zeros(200, bool)
        for _ in range(10):
            img = world.sensor.images(state.positions, state.orientations)
            g = goal_vector(state.positions, state.orientations, goal, trainer.reach)
            world.sim.step(state, trainer.agent.act(img, g), rng)
            done |= np.linalg.norm(state.positions - goal, axis=1) <= 2.0
        return float(done.mean())

    before = success()
    trainer.run()
    after = success()
    assert after >= before + 0.1 and after >= 2 * before, (before, after)


def test_gym_env_passes_the_checker():
    from gymnasium.utils.env_checker import check_env

    from planner.train.env import MicrorobotGoalEnv

    env = MicrorobotGoalEnv(World.build(VesselSpec("straight", radius=12, length=60)),
                            max_distance=10)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert obs["observation"]["image"].shape == (11, 11, 11)
    achieved = np.stack([obs["desired_goal"], obs["desired_goal"] + 5])
    desired = np.stack([obs["desired_goal"]] * 2)
    assert env.compute_reward(achieved, desired, {}).tolist() == [1.0, 0.0]


def test_config_file_errors(tmp_path):
    from planner.errors import MicrobotError

    bad = tmp_path / "c.yaml"
    bad.write_text("batch_sise: 64\n")
    with pytest.raises(MicrobotError, match="batch_sise: unknown training option"):
        TrainConfig.load(bad)
    bad.write_text("gamma: 1.5\n")
    with pytest.raises(MicrobotError, match="gamma"):
        TrainConfig.load(bad)
    bad.write_text("batch_size: sixty\n")
    with pytest.raises(MicrobotError, match="batch_size"):
        TrainConfig.load(bad)


@pytest.mark.parametrize("plane", ["vertical", "horizontal"])
def test_mirrored_transitions_are_true_transitions_of_the_mirrored_world(plane, rng):
    """Reflect a world, a robot, its goal and action; its transition must equal the
    original's transition passed through mirror_batch."""
    from planner.config import RobotSpec
    from planner.geometry.rbc import Cells
    from planner.sim.dynamics import RobotState, Simulator
    from planner.sim.frame import local_frame
    from planner.sim.sensor import Sensor, goal_vector
    from planner.train.replay import Batch, mirror_batch

    r0 = np.array([1.0, -2.0, 3.0])
    p0 = np.array([0.5, 0.3, 0.4])
    p0 /= np.linalg.norm(p0)
    centers = r0 + rng.uniform(-12, 12, (12, 3))
    axes = rng.standard_normal((12, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    scales = rng.uniform(1.5, 2.0, 12)
    goal = r0 + np.array([6.0, -4.0, 5.0])
    action = np.array([[0.7, -0.4]])
    if plane == "vertical":
        n = local_frame(p0)[0]
        reflect = lambda v: v - 2 * (v @ n)[..., None] * n  # noqa: E731
    else:
        reflect = lambda v: v * np.array([1.0, 1.0, -1.0])  # noqa: E731
    point = lambda x: r0 + reflect(x - r0)  # noqa: E731

    def transition(cells, r, p, g, a):
        world = World.build(VesselSpec("free"), cells)
        sim = Simulator(world, RobotSpec(noise=False))
        sensor = Sensor(world)
        state = RobotState.create(r[None], p[None])
        img0 = sensor.images(state.positions, state.orientations)
        g0 = goal_vector(state.positions, state.orientations, g[None], sensor.reach)
        o0 = state.orientations.copy()
        sim.step(state, a, np.random.default_rng(0))
        img1 = sensor.images(state.positions, state.orientations)
        g1 = goal_vector(state.positions, state.orientations, g[None], sensor.reach)
        return Batch(img0, g0, a.astype(np.float32).copy(), np.zeros(1, np.float32),
                     np.zeros(1, np.float32), img1, g1), o0, state.orientations.copy()

    original, o0, o1 = transition(Cells(centers, axes, scales), r0, p0, goal, action)
    assert original.img0.sum() > 0 and original.img1.sum() > 0  # cells really are in view
    mirrored_action = action * ([-1, 1] if plane == "vertical" else [1, -1])
    expected, _, _ = transition(Cells(point(centers), reflect(axes), scales), r0,
                                reflect(p0), point(goal), mirrored_action)

    class Draws:
        """A stand-in generator: the first draw picks the vertical plane, the second the
        horizontal one (a draw below 1/2 reflects)."""

        def __init__(self, vertical: bool, horizontal: bool):
            self.answers = [vertical, horizontal]

        def random(self, n):
            return np.full(n, 0.0 if self.answers.pop(0) else 1.0)

    draws = Draws(plane == "vertical", plane == "horizontal")
    mirror_batch(original, o0, o1, draws)
    assert np.array_equal(original.img0, expected.img0)
    assert np.array_equal(original.img1, expected.img1)
    assert np.allclose(original.goal0, expected.goal0, atol=1e-5)
    assert np.allclose(original.goal1, expected.goal1, atol=1e-5)
    assert np.allclose(original.action, expected.action)


def test_a_policy_trained_at_a_wider_turn_records_its_robot(tmp_path):
    from planner.local.policy_io import load_policy
    from planner.train.ddpg import Trainer

    trainer = Trainer(TrainConfig(**TINY, total_updates=5, robot_r_vw=4.0), tmp_path / "r4")
    assert trainer.worlds[0].sim.robot.w_max == pytest.approx(25.0)  # v_sp / r_vw, rad/τ
    trainer.run()
    policy = load_policy(tmp_path / "r4" / "policy.safetensors", expect=None)  # tiny networks
    # The SI 3.5 mapping reads it: on an r_vw = 1 robot this policy turns at most 25 rad/τ.
    assert policy.w_max == pytest.approx(25.0) and policy.v_sp == pytest.approx(100.0)
