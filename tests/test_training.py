"""The local-layer learning machinery: curriculum, HER, the DDPG update and its options,
checkpoints, the config's refusals, progress and run files, a tiny run. (The gymnasium env is
tested in test_env.py.)"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import yaml
from typer.testing import CliRunner

from planner.config import VesselSpec
from planner.errors import MicrobotError
from planner.geometry.world import World
from planner.local.networks import NetworkConfig
from planner.train.config import TrainConfig, curriculum_distance
from planner.train.replay import Batch, HindsightReplay

TINY_NETWORK = NetworkConfig(sensor_width=3, conv1_filters=4, conv2_filters=4, goal_units=16,
                             merge_units=32)
TINY = dict(
    environments=("free",), n_robots=16, max_steps=10, success_radius=2.0, min_distance=3.0,
    curriculum_scale=6.0, curriculum_start=1.0, curriculum_end=1.0, batch_size=64,
    actor_lr=1e-3, critic_lr=1e-3, learning_starts=300, network=TINY_NETWORK, log_every=100,
    eval_every=0, checkpoint_every=1e9, replay_size=20_000, gamma=0.9, threads=1,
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
    for key in ("updates", "episodes", "env_steps", "rng", "recent", "world_episodes",
                "critic_updates", "network"):
        assert a[key] == b[key]
    assert torch.equal(a["torch_rng"], b["torch_rng"])
    assert a["actor_opt"]["state"][0]["exp_avg"].equal(b["actor_opt"]["state"][0]["exp_avg"])
    assert len(again.replay) == len(first.replay)
    n = len(first.replay)
    assert np.array_equal(again.replay.img0[:n], first.replay.img0[:n])
    # Resuming continues the counters and the curriculum rather than restarting them.
    cfg2 = TrainConfig(**TINY, total_updates=40, seed=3)
    more = Trainer(cfg2, tmp_path / "a", resume=tmp_path / "a")
    assert more.updates == 30
    result = more.run()
    assert result["updates"] == 40 and more.episodes > first.episodes


def test_a_few_seconds_of_training_measurably_improves_a_tiny_task(tmp_path):
    from planner.sim.dynamics import RobotState
    from planner.sim.sensor import Sensor, goal_vector
    from planner.train.ddpg import Trainer
    from planner.train.tasks import sample_tasks

    torch.manual_seed(0)
    trainer = Trainer(TrainConfig(**TINY, total_updates=500, seed=1), tmp_path / "run")
    world = trainer.worlds[0]

    def success() -> float:
        rng = np.random.default_rng(5)
        start, heading, goal = sample_tasks(world.world, 200, 6.0, 3.0, rng)
        state = RobotState.create(start, heading)
        done = np.zeros(200, bool)
        for _ in range(10):
            img = Sensor(world.world, trainer.cfg.network.sensor_width,
                         trainer.cfg.sensor_pixel).images(state.positions, state.orientations)
            g = goal_vector(state.positions, state.orientations, goal, trainer.reach)
            world.sim.step(state, trainer.agent.act(img, g), rng)
            done |= np.linalg.norm(state.positions - goal, axis=1) <= 2.0
        return float(done.mean())

    before = success()
    trainer.run()
    after = success()
    assert after >= before + 0.1 and after >= 2 * before, (before, after)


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


# --- the DDPG update and its options (planner.train.update) ----------------------------------


def _agent(seed: int = 0):
    from planner.train.agent import Agent

    torch.manual_seed(seed)
    return Agent(TINY_NETWORK, actor_lr=1e-3, critic_lr=1e-3)


def _batch(n: int = 32, seed: int = 0) -> Batch:
    rng = np.random.default_rng(seed)
    w = TINY_NETWORK.sensor_width
    reward = (rng.random(n) < 0.3).astype(np.float32)
    return Batch(
        img0=(rng.random((n, w, w, w)) < 0.2).astype(np.uint8),
        goal0=rng.uniform(-1, 1, (n, 6)).astype(np.float32),
        action=rng.uniform(-1, 1, (n, 2)).astype(np.float32),
        reward=reward, done=reward.copy(),
        img1=(rng.random((n, w, w, w)) < 0.2).astype(np.uint8),
        goal1=rng.uniform(-1, 1, (n, 6)).astype(np.float32),
    )


def _params(net: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in net.parameters()]


def _moved(before: list[torch.Tensor], net: torch.nn.Module) -> bool:
    return any(not torch.equal(a, b) for a, b in zip(before, net.parameters()))


@pytest.mark.parametrize("delay", [1, 3])
def test_policy_delay_moves_actor_and_targets_every_kth_critic_step(delay):
    from planner.train.update import ddpg_update

    cfg = TrainConfig(policy_delay=delay)
    agent = _agent()
    for k in range(1, 7):
        nets = (agent.critic, agent.actor, agent.actor_target, agent.critic_target)
        before = [_params(n) for n in nets]
        metrics = ddpg_update(agent, _batch(seed=k), cfg)
        critic, actor, actor_t, critic_t = (_moved(b, n) for b, n in zip(before, nets))
        due = k % delay == 0
        assert critic, k  # the critic steps on every update
        assert actor == actor_t == critic_t == due, (k, actor, actor_t, critic_t)
        assert math.isnan(metrics["actor_loss"]) != due
        assert math.isfinite(metrics["critic_loss"]) and math.isfinite(metrics["q_mean"])
    assert agent.critic_updates == 6
    first = agent.actor_params[0]
    assert int(agent.actor_opt.state[first]["step"]) == 6 // delay
    assert int(agent.critic_opt.state[agent.critic_params[0]]["step"]) == 6


def test_target_smoothing_adds_clipped_gaussian_noise_to_the_target_action():
    from planner.train.update import TARGET_NOISE_CLIP, target_action, td_target

    agent = _agent()
    b = _batch(n=4000, seed=1)
    img1, goal1 = agent.tensor(b.img1, torch.uint8), agent.tensor(b.goal1)
    reward, done = agent.tensor(b.reward), agent.tensor(b.done)
    stage1 = agent.stages.inputs(b.img1, b.goal1).tensors(agent.device)
    with torch.inference_mode():
        clean = agent.actor_target(img1, goal1)
        state = torch.get_rng_state()
        assert torch.equal(target_action(agent, img1, stage1, TrainConfig(target_noise=0.0)),
                           clean)
        assert torch.equal(torch.get_rng_state(), state)  # plain DDPG draws nothing
        sigma = 0.1
        noisy = target_action(agent, img1, stage1, TrainConfig(target_noise=sigma))
    assert noisy.abs().max() <= 1.0
    inside = clean.abs() < 1 - TARGET_NOISE_CLIP * sigma  # where [-1, 1] does not clip
    assert inside.float().mean() > 0.9
    offset = (noisy - clean)[inside]
    assert offset.abs().max() <= TARGET_NOISE_CLIP * sigma + 1e-6
    assert offset.abs().max() > 2 * sigma  # real Gaussian tails, clipped only at 2.5 σ
    assert float(offset.std()) == pytest.approx(sigma, rel=0.05)
    assert abs(float(offset.mean())) < 0.01
    # The TD target is y = clip(r + γ (1 - done) Q'(s', a'), 0, 1) with that smoothed a'.
    cfg = TrainConfig(target_noise=sigma, gamma=0.9)
    torch.manual_seed(7)
    y = td_target(agent, img1, goal1, stage1, reward, done, cfg)
    torch.manual_seed(7)
    with torch.inference_mode():
        a_next = target_action(agent, img1, stage1, cfg)
        expected = (reward + 0.9 * (1 - done) * agent.critic_target(img1, goal1, a_next))
    assert torch.equal(y, expected.clamp(0.0, 1.0))
    with torch.inference_mode():
        plain = agent.critic_target(img1, goal1, clean)
    assert not torch.equal(y, (reward + 0.9 * (1 - done) * plain).clamp(0.0, 1.0))


def test_soft_update_is_beta_theta_plus_one_minus_beta_theta_prime():
    from planner.train.update import soft_update

    # Exact in binary arithmetic: dyadic values and β = 1/4.
    online, target = torch.nn.Linear(3, 4), torch.nn.Linear(3, 4)
    with torch.no_grad():
        for p, q in zip(online.parameters(), target.parameters()):
            p.copy_(torch.randint(-64, 64, p.shape) / 8)
            q.copy_(torch.randint(-64, 64, q.shape) / 8)
    before = [q.detach().clone() for q in target.parameters()]
    soft_update(online, target, 0.25)
    for p, q, q0 in zip(online.parameters(), target.parameters(), before):
        assert torch.equal(q, 0.25 * p + 0.75 * q0)


def test_one_update_soft_updates_both_targets_with_tau_after_the_step():
    from planner.train.update import ddpg_update

    beta = 0.3
    agent = _agent()
    targets = {"actor": (agent.actor, agent.actor_target),
               "critic": (agent.critic, agent.critic_target)}
    before = {k: {n: t.clone() for n, t in tgt.state_dict().items()}
              for k, (_, tgt) in targets.items()}
    ddpg_update(agent, _batch(), TrainConfig(tau=beta))
    for key, (online, target) in targets.items():
        theta = online.state_dict()  # θ after this update's gradient step
        for name, new in target.state_dict().items():
            old = before[key][name]
            if not new.is_floating_point():  # batch-norm counters are not averaged
                assert torch.equal(new, old), (key, name)
                continue
            expected = beta * theta[name] + (1 - beta) * old
            assert torch.allclose(new, expected, rtol=1e-6, atol=1e-7), (key, name)
            assert not torch.equal(new, old) or torch.equal(theta[name], old), (key, name)


# --- the config refuses settings that make no sense -------------------------------------------

REFUSED = [
    (dict(updates_per_step=0), "updates_per_step"),
    (dict(updates_per_step=-0.5), "updates_per_step"),
    (dict(learning_starts=30_000, replay_size=20_000), "learning_starts"),
    (dict(eval_every=150, log_every=100), "eval_every"),
    (dict(batch_size=64, replay_size=32, learning_starts=0), "batch_size"),
    (dict(network=NetworkConfig(sensor_width=4)), "network.sensor_width"),
    (dict(tau=float("nan")), "tau"),
]


@pytest.mark.parametrize("change,key", REFUSED, ids=[k for _, k in REFUSED])
def test_validate_refuses_settings_that_never_end_or_make_no_sense(change, key):
    with pytest.raises(MicrobotError, match=rf"^config: {key}: "):
        TrainConfig(**change).validate()


@pytest.mark.parametrize("text,key", [
    ("updates_per_step: 0\n", "updates_per_step"),
    ("learning_starts: 600000\n", "learning_starts"),
    ("eval_every: 750\nlog_every: 500\n", "eval_every"),
    ("network: {sensor_width: 10}\n", "network.sensor_width"),
    ("network: {conv1_filtres: 8}\n", "network.conv1_filtres"),
])
def test_train_refuses_a_bad_config_with_one_line_and_exit_2(tmp_path, text, key):
    from microbot.main import app

    path = tmp_path / "bad.yaml"
    path.write_text(text)
    res = CliRunner().invoke(app, ["train", "--config", str(path), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, (res.output, res.exception)
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert f"{key}: " in res.stderr and str(path) in res.stderr
    assert res.stdout == "" and not (tmp_path / "o").exists()


def test_network_sizes_nest_and_the_old_flat_keys_still_read():
    nested = TrainConfig.from_dict({"network": {"sensor_width": 5, "merge_units": 16}})
    flat = TrainConfig.from_dict({"sensor_width": 5, "merge_units": 16})
    assert nested == flat
    assert nested.network == NetworkConfig(sensor_width=5, merge_units=16)
    assert nested.network.conv1_filters == NetworkConfig().conv1_filters  # one default
    again = TrainConfig.from_dict(nested.as_dict())
    assert again == nested and again.as_dict()["network"]["sensor_width"] == 5
    with pytest.raises(MicrobotError, match="sensor_width: given both"):
        TrainConfig.from_dict({"sensor_width": 5, "network": {"sensor_width": 5}})
    with pytest.raises(MicrobotError, match="network.goal_units: expected a whole number"):
        TrainConfig.from_dict({"network": {"goal_units": 2.5}})
    shipped = TrainConfig.load("models/train-config.yaml")
    assert shipped.network == NetworkConfig() and shipped.eval_every % shipped.log_every == 0


def test_an_old_flat_checkpoint_resumes_and_loads_as_a_policy(tmp_path):
    """Checkpoints written before the network was nested (flat config keys, no network
    entry, no critic-step count) still resume and still load as policies."""
    from planner.local.policy_io import load_policy
    from planner.train.ddpg import Trainer

    cfg = TrainConfig(**TINY, total_updates=20, seed=2)
    first = Trainer(cfg, tmp_path / "a")
    first.run()
    old = first.checkpoint_state()
    flat = {k: v for k, v in old["config"].items() if k != "network"}
    flat.update(old["config"]["network"])
    old["config"] = flat
    del old["network"], old["critic_updates"]
    torch.save(old, tmp_path / "a" / "checkpoint.pt")
    policy = load_policy(tmp_path / "a" / "checkpoint.pt", expect=TINY_NETWORK)
    assert policy.network == TINY_NETWORK and policy.sensor_pixel == cfg.sensor_pixel
    more = Trainer(TrainConfig(**{**TINY, "total_updates": 25, "seed": 2}), tmp_path / "a",
                   resume=tmp_path / "a")
    assert more.updates == 20 and more.agent.critic_updates == 20
    assert more.run()["updates"] == 25
    wider = TrainConfig(**{**TINY, "network": NetworkConfig(sensor_width=5)})
    with pytest.raises(MicrobotError, match="network.sensor_width 3, the config 5"):
        Trainer(wider, tmp_path / "c", resume=tmp_path / "a")


# --- progress and the files a run leaves ------------------------------------------------------


def test_progress_moves_with_every_update_and_a_short_run_still_logs(tmp_path):
    from planner.train.ddpg import Trainer

    calls: list[int] = []
    trainer = Trainer(TrainConfig(**TINY, total_updates=30), tmp_path / "run")
    result = trainer.run(progress=lambda updates, info: calls.append(updates))
    assert set(range(1, 31)) <= set(calls) and calls == sorted(calls)
    rows = (tmp_path / "run" / "log.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].startswith("30,")  # fewer updates than log_every
    assert set(result["outputs"]) == {"checkpoint", "replay", "policy", "log"}


def test_train_cli_lists_only_the_files_it_wrote_and_draws_no_bar_off_a_terminal(tmp_path):
    from microbot.main import app

    cfg = tmp_path / "tiny.yaml"
    data = {**TINY, "environments": ["free"], "network": TINY_NETWORK.as_dict()}
    cfg.write_text(yaml.safe_dump(data))
    run = tmp_path / "run"
    res = CliRunner().invoke(app, ["train", "--config", str(cfg), "--steps", "7", "--out",
                                   str(run)])
    assert res.exit_code == 0, (res.output, res.exception)
    assert res.stderr == ""  # stderr is not a terminal: no progress bar
    listed = [line.split()[-1] for line in res.stdout.splitlines()[1:]]
    assert {p.rsplit("/", 1)[-1] for p in listed} == {
        "checkpoint.pt", "replay.npz", "policy.safetensors", "log.csv", "learning_curve.png"}
    assert all((run / name).exists() for name in ("log.csv", "learning_curve.png"))
    res = CliRunner().invoke(app, ["train", "--config", str(cfg), "--steps", "9", "--out",
                                   str(run), "--resume", str(run), "--json"])
    assert res.exit_code == 0 and res.stderr == ""
    import json

    assert json.loads(res.stdout)["updates"] == 9
