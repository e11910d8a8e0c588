"""The local layer's three stages (planner/local/look.py, stages.py, controllers.py): the
blocked test and sub-goal from one image, the base laws and the bounded correction, the SI 3.5
mapping, one image and one blocked test per step, and policy files old and new."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save_file
from typer.testing import CliRunner

from microbot.main import app
from planner.config import CellSpec, FlowSpec, RbcSpec, RobotSpec, SceneSpec, VesselSpec
from planner.errors import ModelError
from planner.geometry.world import World
from planner.hierarchy import LoopConfig, run_hierarchical
from planner.local import observe
from planner.local.controllers import CONTROLLERS, make_controller
from planner.local.look import Look
from planner.local.networks import Actor
from planner.local.policy_io import Policy, convert_legacy, load_policy, save_policy
from planner.local.stages import Stages, base_actions
from planner.local.steering import effective_direction, speed_ratio, turn_toward
from planner.sim.dynamics import RobotState, Simulator
from planner.sim.frame import goal_aligned_frame
from planner.sim.framed_sensor import framed_goal_vector, framed_images
from planner.util.resources import default_policy_path


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _one_cell_world():
    # The occluded suite's cell: scale 2 (16 a across), face-on to +z, 12 a ahead of the origin.
    rbc = RbcSpec(cells=(CellSpec(center=(0.0, 0.0, 12.0), axis=(0.0, 0.0, 1.0), scale=2.0),))
    return World.from_specs(VesselSpec(kind="free"), rbc)


def _observe(world, pos, p, targets):
    """Image and goal input in the goal-aligned frame, as the controllers take them."""
    e1, e2 = goal_aligned_frame(p, targets - pos, None)
    return (framed_images(world, pos, p, e1, e2, 11, 2.5, "feasible"),
            framed_goal_vector(pos, p, e1, e2, targets, 13.75), e1, e2)


# --- steering arithmetic ---------------------------------------------------------------------

def test_speed_ratio_hand_computed():
    v = np.array([100.0, 200.0])
    # Trained at v* = 100, w* = 100; r_vw = 2 (w_max = 50): the same curvature needs twice the
    # action; r_vw 0.5 half; a flow doubling the speed twice the turn rate.
    assert np.allclose(speed_ratio(v, 100, 100, 50), [2.0, 4.0])
    assert np.allclose(speed_ratio(v, 100, 100, 200), [0.5, 1.0])
    assert np.allclose(speed_ratio(v, 100, 100, 100), [1.0, 2.0])


def test_effective_direction_under_flow():
    p = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    u = np.array([[0.0, 50.0, 0.0], [0.0, 0.0, -100.0]])
    p_f, v_f = effective_direction(p, u, 100.0)
    assert np.allclose(p_f[0], np.array([100, 50, 0]) / np.hypot(100, 50))
    assert v_f[0] == pytest.approx(np.hypot(100, 50))
    assert np.allclose(p_f[1], p[1]) and v_f[1] == 0  # cancelled: fall back on p


def test_turn_toward_is_the_whole_angle_on_the_unit_disk():
    local = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [-1.0, 1.0, 1.0]])
    w = turn_toward(local, 2.0)
    quarter = np.pi / 4  # (π/2) / 2 rad per step
    assert np.allclose(w[:3], [[quarter, 0], [0, -quarter], [0, 0]])
    assert np.linalg.norm(w[3]) == pytest.approx(1.0)  # saturates along its own direction
    assert np.allclose(w[3, 0], w[3, 1])
    assert np.allclose(turn_toward(local, 0.0), 0)


# --- stage (a): the look --------------------------------------------------------------------

def test_a_clear_way_hands_the_proxy_on_unchanged():
    world = World.from_specs(VesselSpec(kind="free"), RbcSpec())
    pos = np.array([[0.0, 0.0, 0.0], [5.0, -3.0, 2.0]])
    img, goals, _, _ = _observe(world, pos, _unit([[0, 0, 1.0], [1.0, 1.0, 0]]),
                                pos + np.array([[0.0, 0.0, 40.0], [3.0, 4.0, 0.0]]))
    sub, blocked = Look()(img, goals)
    assert not blocked.any()
    np.testing.assert_array_equal(sub, goals)


def test_a_cell_on_the_way_gives_a_seen_subgoal_round_its_rim():
    world = _one_cell_world()
    pos, p, goal = np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, 24.0]])
    img, goals, e1, e2 = _observe(world, pos, p, goal)
    sub, blocked = Look()(img, goals)
    assert blocked[0]
    local = sub[0, :3].astype(float) * 13.75
    world_sub = local[0] * p[0] + local[1] * e1[0] + local[2] * e2[0]
    # Beyond the cell's rim (8 a off the axis), ahead, and a place a robot centre may be.
    assert np.hypot(world_sub[0], world_sub[1]) > 7.0 and world_sub[2] > 0.0
    assert world.feasible(world_sub[None])[0]
    # Without the detour: the same blocked test, the proxy kept.
    sub2, blocked2 = Look(detour=False)(img, goals)
    assert blocked2[0] and np.array_equal(sub2, goals)


def test_robots_at_once_get_what_each_gets_alone():
    world = _one_cell_world()
    rng = np.random.default_rng(3)
    pos = rng.uniform(-4.0, 4.0, (6, 3)) * np.array([1.0, 1.0, 0.5])
    goal = pos + np.array([0.0, 0.0, 24.0]) + rng.uniform(-3.0, 3.0, (6, 3))
    img, goals, _, _ = _observe(world, pos, _unit(goal - pos + rng.normal(size=(6, 3))), goal)
    look = Look()
    together, flags = look(img, goals)
    alone = [look(img[i:i + 1], goals[i:i + 1]) for i in range(len(pos))]
    np.testing.assert_array_equal(together, np.concatenate([a[0] for a in alone]))
    np.testing.assert_array_equal(flags, np.concatenate([a[1] for a in alone]))
    assert flags.any()


def test_the_look_along_an_image_axis_is_voxel_by_voxel():
    look = Look(detour=False)
    img = np.zeros((2, 11, 11, 11), np.uint8)
    img[0, 8, 5, 5] = 1  # on the axis, 7.5 a ahead
    img[1, 8, 6, 5] = 1  # one voxel beside it
    goals = np.zeros((2, 6), np.float32)
    goals[:, 0] = 1.0
    assert list(look(img, goals)[1]) == [True, False]


# --- stage (b): laws and the correction ------------------------------------------------------

def test_potential_with_nothing_in_sight_is_greedy_and_bends_away_from_a_cell(rng):
    goals = np.zeros((5, 6), np.float32)
    goals[:, :3] = rng.normal(size=(5, 3))
    empty = np.zeros((5, 11, 11, 11), np.uint8)
    st = Stages("potential", 2.0)
    assert np.allclose(base_actions("potential", empty, goals, 2.0, st.push),
                       base_actions("greedy", None, goals, 2.0), atol=1e-12)
    # A cell 4 a ahead, 5 a to the +e1 side: the field turns toward −e1, never back.
    world = World.from_specs(VesselSpec("free"), RbcSpec(cells=(
        CellSpec((0.0, 5.0, 4.0), (0.0, 0.0, 1.0), 2.0),)))
    img, g, e1, e2 = _observe(world, np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]),
                              np.array([[0.0, 0.0, 30.0]]))
    w = base_actions("potential", img, g, 2.0, st.push)
    side = w[0, 0] * e1[0] + w[0, 1] * e2[0]  # the turn in the world frame
    assert np.linalg.norm(w) > 5e-3 and side[1] < -5e-3 and abs(side[0]) < 1e-9


def test_an_untrained_correction_is_its_base_where_blocked_and_greedy_where_clear(rng):
    torch.manual_seed(0)
    actor = Actor()
    torch.nn.init.zeros_(actor.out.weight)
    torch.nn.init.zeros_(actor.out.bias)
    world = _one_cell_world()
    pos = rng.uniform(-3.0, 3.0, (40, 3)) + np.array([0.0, 0.0, 2.0])
    p = _unit(np.array([0.0, 0.0, 1.0]) + 0.4 * rng.normal(size=(40, 3)))
    goal = np.tile([0.0, 0.0, 24.0], (40, 1)) + rng.normal(size=(40, 3))
    goal[::2] = pos[::2] + np.array([0.0, 0.0, -10.0])  # away from the cell: a clear way
    img, goals, _, _ = _observe(world, pos, p, goal)
    for law in ("greedy", "potential"):
        learned = Stages(law, 2.0, detour=True, actor=actor, bound=1.0)
        classical = Stages(law, 2.0, detour=True)
        s = learned.inputs(img, goals)
        assert s.blocked.any() and not s.blocked.all()
        np.testing.assert_allclose(learned.actions(img, goals), classical.actions(img, goals),
                                   atol=1e-6)
        clear = ~s.blocked
        np.testing.assert_allclose(learned.actions(img, goals)[clear], s.plain[clear], atol=1e-7)


def test_the_correction_is_bounded_and_on_the_disk(rng):
    torch.manual_seed(1)
    actor = Actor()
    with torch.no_grad():
        actor.out.bias.fill_(5.0)  # a saturated correction
    img = (rng.random((30, 11, 11, 11)) < 0.3).astype(np.uint8)
    goals = np.zeros((30, 6), np.float32)
    goals[:, :3] = _unit(rng.normal(size=(30, 3))) * 0.9
    st = Stages("greedy", 2.0, actor=actor, bound=0.3)
    s = st.inputs(img, goals)
    w = st.actions(img, goals)
    assert np.all(np.linalg.norm(w, axis=1) <= 1 + 1e-6)  # float32 round-off
    moved = np.linalg.norm(w - s.base, axis=1)
    assert np.all(moved[s.blocked] <= 0.3 * np.sqrt(2) + 1e-6)


# --- the controllers ---------------------------------------------------------------------------

def test_greedy_turns_toward_the_target_and_reaches_it():
    sim = Simulator(World.build(VesselSpec("free")), RobotSpec())
    g = make_controller("greedy", sim)
    t = g.turns(np.zeros((2, 3)), np.tile([1.0, 0, 0], (2, 1)),
                np.array([[0, 10.0, 0], [10.0, 0, 0]]))
    assert np.allclose(t, [[0, np.pi / 4, 0], [0, 0, 0]])  # a quarter turn asked in one step
    state = RobotState.create([[0.0, 0, 0]], [[-1.0, 0, 0]])
    rng = np.random.default_rng(0)
    target = np.array([[20.0, 15.0, -10.0]])
    for _ in range(60):
        sim.step_turns(state, g.turns(state.positions, state.orientations, target), rng)
        if np.linalg.norm(state.positions - target) <= 2:
            break
    assert np.linalg.norm(state.positions - target) <= 2
    assert CONTROLLERS == ("policy", "greedy", "potential")


def test_a_policy_turn_gets_the_si_mapping():
    torch.manual_seed(0)
    policy = Policy(Actor().eval(), 2.5, 100.0, 100.0, 2.0, frame="goal-aligned",
                    sensor_rule="feasible")
    world = World.build(VesselSpec("free"))
    pos = np.zeros((3, 3))
    ori = np.tile([0.0, 0.0, 1.0], (3, 1))
    targets = np.array([[5.0, 0, 0], [0, 5.0, 3], [0, 0, 9.0]])

    def turns(robot, flow=None):
        sim = Simulator(world, robot, flow) if flow else Simulator(world, robot)
        return make_controller("policy", sim, policy).turns(pos, ori, targets)

    base = turns(RobotSpec())
    limit = lambda t: t / np.maximum(1.0, np.linalg.norm(t, axis=1))[:, None]  # noqa: E731
    assert np.allclose(turns(RobotSpec(r_vw=4.0)), limit(4 * base), atol=1e-6)
    # Flow along p: p_f = p and v_f = 2 v*: the same observation, twice the turn.
    assert np.allclose(turns(RobotSpec(), FlowSpec("uniform", (0.0, 0.0, 100.0))),
                       limit(2 * base), atol=1e-6)
    assert np.allclose(turns(RobotSpec(v_sp=0.0)), 0)


@pytest.mark.parametrize("kind, detour, images", [("policy", None, 1), ("policy", "none", 1),
                                                  ("greedy", None, 0), ("greedy", "sensor", 1),
                                                  ("potential", None, 1)])
def test_one_step_takes_one_image_at_most(monkeypatch, kind, detour, images):
    calls = []
    real = observe.framed_images
    monkeypatch.setattr(observe, "framed_images",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    sim = Simulator(_one_cell_world(), RobotSpec())
    ctrl = make_controller(kind, sim, None, detour)
    pos = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    ctrl.turns(pos, np.tile([0.0, 0.0, 1.0], (2, 1)), np.tile([0.0, 0.0, 24.0], (2, 1)))
    assert len(calls) == images


def test_a_cell_on_the_line_pins_greedy_and_the_potential_field_goes_round():
    """Free space, --global-map vessel: the guide runs straight through a listed cell (tilted,
    4 a off the line, still covering it). Greedy is pinned against it for the whole budget; the
    potential field turns off the line and arrives."""
    axis = tuple(_unit([0.3, 0.0, 1.0]))
    scene = SceneSpec(VesselSpec("free"), rbc=RbcSpec(cells=(CellSpec((4.0, 0.0, 12.0), axis,
                                                                      2.0),)),
                      start=(0.0, 0.0, 0.0), target=(0.0, 0.0, 24.0))
    world = World.from_scene(scene)
    loop = LoopConfig(max_steps=100, global_map="vessel")
    for seed in range(3):
        greedy = run_hierarchical(world, scene, "greedy", seed=seed, loop=loop)
        assert not greedy.reached and greedy.collisions > 1000
        pot = run_hierarchical(world, scene, "potential", seed=seed, loop=loop)
        assert pot.reached and pot.steps < 60 and pot.collisions < greedy.collisions / 5


def test_each_leg_starts_with_a_fresh_frame():
    sim = Simulator(_one_cell_world(), RobotSpec())
    ctrl = make_controller("policy", sim)
    ctrl.turns(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, 24.0]]))
    assert ctrl.previous_e1 is not None
    ctrl.reset()
    assert ctrl.previous_e1 is None


def test_evaluate_local_detour_makes_greedy_get_round_the_occluded_cell():
    runner = CliRunner()
    rates = {}
    for detour in ("none", "sensor"):
        res = runner.invoke(app, ["evaluate", "--suite", "occluded", "--seeds", "1",
                                  "--controller", "greedy", "--local-detour", detour, "--json"])
        assert res.exit_code == 0, res.output
        (row,) = json.loads(res.stdout)["suites"]
        rates[detour] = row["success_rate"]
    # Blind, the face-on cell pins it; with the detour it sees the rim and flies round it.
    assert rates["none"] <= 0.25 and rates["sensor"] >= 0.75, rates
    res = runner.invoke(app, ["evaluate", "--suite", "occluded", "--json", "--local-detour",
                              "maybe"])
    assert res.exit_code == 2 and "--local-detour: expected none or sensor" in res.stderr


def test_plan_reports_the_steps_the_detour_flew(tmp_path):
    scene = tmp_path / "one-cell.yaml"
    scene.write_text("vessel: {kind: free}\n"
                     "rbc: {cells: [{center: [0, 0, 12], axis: [0, 0, 1], scale: 2.0}]}\n"
                     "start: [0, 0, 0]\ntarget: [0, 0, 24]\n")
    runner = CliRunner()
    steps = {}
    for detour in ("sensor", "none"):
        res = runner.invoke(app, ["plan", "--vessel", str(scene), "--global-map", "vessel",
                                  "--local-detour", detour, "--json"])
        assert res.exit_code == 0, res.output
        out = json.loads(res.stdout)
        assert out["reached"]
        steps[detour] = (out["detour_steps"], out["steps"])
    # The cell stands on the line for the first steps; without the detour nothing counts.
    assert 0 < steps["sensor"][0] < steps["sensor"][1] and steps["none"][0] == 0


# --- policy files ------------------------------------------------------------------------------

def test_a_policy_file_round_trips_every_stage_field(tmp_path):
    shipped = load_policy()
    out = tmp_path / "p.safetensors"
    for law, bound, detour in (("potential", 1.0, "sensor"), ("greedy", 0.4, "none")):
        policy = Policy(shipped.actor, 2.5, 100.0, 100.0, 2.0, {"note": "x"}, "goal-aligned",
                        "feasible", detour, law, bound, 2.0, shipped.gains)
        save_policy(out, policy)
        back = load_policy(out)
        assert (back.base_law, back.correction_bound, back.local_detour, back.frame,
                back.sensor_rule, back.greedy_turn, back.info) == (
            law, bound, detour, "goal-aligned", "feasible", 2.0, {"note": "x"})
        for a, b in zip(back.actor.state_dict().values(), shipped.actor.state_dict().values()):
            assert torch.equal(a, b)


def test_older_files_load_through_the_one_conversion(tmp_path):
    r3 = load_policy(default_policy_path().parent / "history" / "policy-r3.safetensors")
    assert (r3.base_law, r3.correction_bound, r3.local_detour) == ("potential", 1.0, "none")
    r1 = load_policy(default_policy_path().parent / "history" / "policy-r1.safetensors")
    assert (r1.base_law, r1.frame, r1.sensor_rule) == ("none", "authors", "cells")
    assert convert_legacy({"action": "residual", "residual_scale": "0.5",
                           "residual_gate": "ahead"}) == {"base_law": "greedy",
                                                          "correction_bound": "0.5"}
    assert convert_legacy({"base_law": "greedy"}) == {"base_law": "greedy"}


@pytest.mark.parametrize("key, value, words", [("local_detour", "teleport", "local_detour"),
                                               ("base_law", "magic", "base_law 'magic'"),
                                               ("correction_bound", "7", "correction_bound")])
def test_bad_stage_metadata_is_a_model_error(tmp_path, key, value, words):
    with safe_open(str(default_policy_path()), "pt") as fh:
        meta = dict(fh.metadata())
        tensors = {k: fh.get_tensor(k) for k in fh.keys()}
    meta = convert_legacy(meta)
    meta[key] = value
    bad = tmp_path / "bad.safetensors"
    save_file(tensors, str(bad), metadata={k: str(v) for k, v in meta.items()})
    with pytest.raises(ModelError, match=words):
        load_policy(bad)


def test_training_and_flight_compose_the_same_action(rng):
    """The agent's μ(s) (training) and the policy controller's turn (flight) from the same
    observation: the same stages, so the same (w1, w2) for the training robot."""
    from planner.train.agent import Agent
    from planner.train.checkpoint import policy_of
    from planner.train.config import TrainConfig
    from planner.train.rollout import train_robot

    cfg = TrainConfig.from_dict({"frame": "goal-aligned", "sensor_rule": "feasible",
                                 "action": "residual", "residual_base": "potential",
                                 "residual_scale": 1.0, "local_detour": "sensor"})
    torch.manual_seed(3)
    agent = Agent.for_config(cfg)
    with torch.no_grad():
        agent.actor.out.weight.normal_(0.0, 0.05)  # a correction that is not zero
    sim = Simulator(_one_cell_world(), train_robot(cfg))
    ctrl = make_controller("policy", sim, policy_of(cfg, agent.actor, sim.robot))
    pos = rng.uniform(-3.0, 3.0, (12, 3)) + np.array([0.0, 0.0, 2.0])
    p = _unit(np.array([0.0, 0.0, 1.0]) + 0.3 * rng.normal(size=(12, 3)))
    goal = np.tile([0.0, 0.0, 24.0], (12, 1))
    img, goals, e1, e2 = _observe(sim.world, pos, p, goal)
    w = agent.act(img, goals)
    assert agent.stages.inputs(img, goals).blocked.any()
    turn = ctrl.turns(pos, p, goal)
    np.testing.assert_allclose(turn, w[:, :1] * e1 + w[:, 1:] * e2, atol=1e-6)


def test_every_leg_of_a_flight_starts_with_a_fresh_frame(monkeypatch):
    from planner.local.controllers import LocalController

    resets = []
    real = LocalController.reset
    monkeypatch.setattr(LocalController, "reset", lambda self: resets.append(1) or real(self))
    scene = SceneSpec(VesselSpec("free"), start=(0.0, 0.0, 0.0), target=(0.0, 0.0, 10.0))
    run_hierarchical(World.from_scene(scene), scene, "policy", seed=0,
                     loop=LoopConfig(max_steps=20))
    assert resets == [1]
