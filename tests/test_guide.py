"""The detour guide and its demonstrations (issue 11): the guide gets round the occluding cell,
its episodes are stored as demonstrations, and the Q-filtered behaviour cloning term pulls the
actor toward them only where the critic prefers them."""

from __future__ import annotations

import numpy as np
import torch

from planner.config import RobotSpec
from planner.sim.dynamics import RobotState, Simulator
from planner.sim.frame import goal_aligned_frame
from planner.train.env import scene_world
from planner.local.steering import turn_toward
from planner.sim.frame import frame_components
from planner.train.guide import PathGuide, detour_directions
from planner.train.replay import HindsightReplay
from planner.train.tasks import occluded_world, sample_blocked, sample_occluded, segment_blocked


def test_guide_flies_round_the_occluding_cell():
    rng = np.random.default_rng(0)
    n = 60
    anchors = np.stack([1000.0 * np.arange(n), np.zeros(n), np.zeros(n)], axis=1)
    start, heading, goal, cells = sample_occluded(anchors, rng)
    sim = Simulator(occluded_world(cells), RobotSpec())  # noise on
    state = RobotState.create(start, heading)
    centres = np.array([c.center for c in cells])
    scales = np.array([c.scale for c in cells])
    arrived = np.zeros(n, dtype=bool)
    e1 = None
    for _ in range(60):
        p = state.orientations
        e1, e2 = goal_aligned_frame(p, goal - state.positions, e1)
        toward = detour_directions(state.positions, goal, centres, scales)
        a = turn_toward(frame_components(toward, p, e1, e2), 2.0)
        a[arrived] = 0.0
        sim.step_turns(state, a[:, :1] * e1 + a[:, 1:] * e2, rng)
        arrived |= np.linalg.norm(state.positions - goal, axis=1) < 2.0
    assert arrived.mean() >= 0.95


def test_path_guide_flies_blocked_vessel_tasks_round_the_cells():
    # The narrowest training vessel (R 12, 10 % cells), goals 12-30 a away behind its cells:
    # the global layer's path, flown toward its sight proxies with noise on, gets there.
    world, robot, _ = scene_world("data/train-r12-f10.yaml")
    rng = np.random.default_rng(3)
    n = 24
    start, heading, goal = sample_blocked(world, n, 30.0, 12.0, rng)
    assert segment_blocked(world, start, goal).all()
    guide = PathGuide(world)
    planned = np.array([guide.start(i, start[i], goal[i]) for i in range(n)])
    assert planned.mean() >= 0.9
    sim = Simulator(world, robot)
    state = RobotState.create(start[planned], heading[planned])
    slots, target = np.nonzero(planned)[0], goal[planned]
    arrived = np.zeros(len(slots), dtype=bool)
    e1 = None
    for _ in range(100):
        p = state.orientations
        e1, e2 = goal_aligned_frame(p, target - state.positions, e1)
        toward = guide.directions(slots, state.positions)
        a = turn_toward(frame_components(toward, p, e1, e2), 2.0)
        a[arrived] = 0.0
        sim.step_turns(state, a[:, :1] * e1 + a[:, 1:] * e2, rng)
        arrived |= np.linalg.norm(state.positions - target, axis=1) < 2.0
    assert arrived.mean() >= 0.9


def test_guide_aims_at_the_rim_then_at_the_goal():
    c, g = np.zeros((1, 3)), np.array([[0.0, 0.0, 10.0]])
    before = detour_directions([[0.5, 0.0, -10.0]], g, c, [1.5])  # radius 4·1.5 + 1 + 4 = 11
    assert np.allclose(before, [[10.5, 0.0, 15.5]])  # rim point (11, 0, 5.5) on its own side
    past = detour_directions([[12.0, 0.0, 6.0]], g, c, [1.5])
    assert np.allclose(past, g - [[12.0, 0.0, 6.0]])
    # the deadbeat turn: half a turn's worth (1 rad of 2) toward a direction 1 rad off p
    p, e1, e2 = np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]])
    a = turn_toward(frame_components([[np.sin(1.0), 0.0, np.cos(1.0)]], p, e1, e2), 2.0)
    assert np.allclose(a, [[0.5, 0.0]])


def test_demonstrations_keep_their_flag_only_with_their_own_goal():
    rng = np.random.default_rng(1)
    replay = HindsightReplay(100, 3, 3.75, 2.0, frame="goal-aligned")
    t = 10
    pos = np.cumsum(np.full((t + 1, 3), [0.0, 0.0, 3.0]), axis=0)  # steps beyond the radius
    ori = np.tile([0.0, 0.0, 1.0], (t, 1))
    e1 = np.tile([1.0, 0.0, 0.0], (t, 1))
    img = np.zeros((t, 3, 3, 3), np.uint8)
    for demo in (True, False):
        replay.add_episode(img, pos[:-1], ori, np.zeros((t, 2)), img, pos[1:], ori,
                           pos[-1], e10=e1, e11=e1, demo=np.full(t, demo))
    own = replay.sample(400, 0.0, rng)
    assert set(np.unique(own.demo)) == {0.0, 1.0} and 0.3 < own.demo.mean() < 0.7
    relabelled = replay.sample(400, 1.0, rng)
    # a relabelled goal is another task: its action demonstrates nothing
    assert not relabelled.demo.any()


def test_behaviour_cloning_is_q_filtered():
    from planner.train.agent import Agent
    from planner.train.config import TrainConfig
    from planner.train.update import policy_loss

    torch.manual_seed(0)
    cfg = TrainConfig.from_dict({"demo_bc": 1.0, "preactivation_l2": 0.0})
    agent = Agent.for_config(cfg)
    img = torch.zeros((4, 11, 11, 11), dtype=torch.uint8)
    goal = torch.tensor([[1.0, 0.0, 0.0, 0.0, 0.0, 1.0]] * 4)
    feats = agent.critic.trunk(img).detach()
    with torch.no_grad():
        pi = agent.actor(img, goal)
        q_pi = agent.critic.head(feats, goal, pi)
    action = pi + 0.5
    stage = agent.stages.inputs(img.numpy(), goal.numpy()).tensors(agent.device)
    base = policy_loss(agent, img, goal, stage, feats, cfg)
    mask = torch.tensor([1.0, 1.0, 0.0, 0.0])
    rated_below = policy_loss(agent, img, goal, stage, feats, cfg, (mask, action, q_pi - 1.0))
    rated_above = policy_loss(agent, img, goal, stage, feats, cfg, (mask, action, q_pi + 1.0))
    assert torch.isclose(rated_below, base)  # the critic prefers the actor: no cloning
    assert torch.isclose(rated_above - base, torch.tensor(2 * (2 * 0.5**2) / 4))  # two of four, 0.5 off on both axes


def test_blocked_world_tasks_are_hidden_and_flown_as_demonstrations():
    from planner.train.config import TrainConfig
    from planner.train.rollout import Rollout, build_worlds

    cfg = TrainConfig.from_dict({
        "environments": ["blocked:data/train-r12-f10.yaml", "data/train-r12-f10.yaml"],
        "n_robots": 6, "guide_prob": 1.0, "random_action_prob": 0.0, "max_steps": 40,
        "frame": "goal-aligned", "sensor_rule": "feasible"})
    worlds = build_worlds(cfg)
    assert [w.blocked for w in worlds] == [True, False] and worlds[1].guide is None
    replay = HindsightReplay(5000, 11, 13.75, 2.0, frame="goal-aligned")
    rollout = Rollout(cfg, worlds, replay, *(np.random.default_rng(s) for s in (0, 1, 2)))
    rollout.step(lambda images, goals: np.zeros((len(images), 2)))
    blocked, plain = worlds[0].slots, worlds[1].slots
    starts = np.array([rollout.buffers[i]["pos0"][0] for i in blocked])
    assert segment_blocked(worlds[0].world, starts, rollout.goals[blocked]).all()
    assert rollout.guided[blocked].all() and not rollout.guided[plain].any()
    for _ in range(60):
        rollout.step(lambda images, goals: np.zeros((len(images), 2)))
    n = len(replay)
    assert n > 0
    # the guided robots' transitions are demonstrations, the actor's own are not
    assert 0 < replay.demo[:n].mean() < 1
