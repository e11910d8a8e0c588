"""The local detour (planner/local/detour.py): the proxy is handed on where the image shows the
way clear, swapped for a seen sub-goal on the way round where it does not, and a policy that
flies it gets out of a pocket between a cell and the wall that pins the same policy without."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from safetensors import safe_open
from safetensors.torch import save_file
from typer.testing import CliRunner

from microbot.main import app
from planner.config import CellSpec, RbcSpec, RobotSpec, VesselSpec
from planner.errors import ModelError
from planner.evaluation.runner import keep_clear
from planner.evaluation.suites import SUITES
from planner.geometry.world import World
from planner.local.controllers import GreedyController, make_controller
from planner.local.detour import DetouredController, LocalDetour
from planner.local.policy_controller import FramedPolicyController
from planner.local.policy_io import load_policy, save_policy
from planner.local.potential import PotentialController
from planner.sim.dynamics import RobotState, Simulator
from planner.util.resources import default_policy_path


def _one_cell_world():
    # The occluded suite's cell: scale 2 (16 a across), face-on to +z, 12 a ahead of the origin.
    spec = VesselSpec(kind="free")
    rbc = RbcSpec(cells=(CellSpec(center=(0.0, 0.0, 12.0), axis=(0.0, 0.0, 1.0), scale=2.0),))
    return World.from_specs(spec, rbc)


def test_a_clear_way_hands_the_proxy_on_unchanged():
    world = World.from_specs(VesselSpec(kind="free"), RbcSpec())
    det = LocalDetour(world)
    pos = np.array([[0.0, 0.0, 0.0], [5.0, -3.0, 2.0]])
    goal = pos + np.array([[0.0, 0.0, 40.0], [3.0, 4.0, 0.0]])
    sub, detoured = det.subgoals(pos, goal)
    assert not detoured.any()
    np.testing.assert_array_equal(sub, goal)


def test_a_cell_on_the_way_gives_a_seen_subgoal_round_its_rim():
    world = _one_cell_world()
    det = LocalDetour(world)
    pos = np.zeros((1, 3))
    goal = np.array([[0.0, 0.0, 24.0]])
    sub, detoured = det.subgoals(pos, goal)
    assert detoured[0]
    # Beyond the cell's rim (8 a off the axis), ahead, and a place a robot centre may be.
    # The segment to it is free voxel by voxel, which is all the image can say: at 2.5 a a
    # voxel, it may graze the inflated cell between voxel centres.
    assert np.hypot(sub[0, 0], sub[0, 1]) > 8.0
    assert sub[0, 2] > 0.0
    assert world.feasible(sub).all()


def test_robots_at_once_get_what_each_gets_alone():
    world = _one_cell_world()
    det = LocalDetour(world)
    rng = np.random.default_rng(3)
    pos = rng.uniform(-4.0, 4.0, (6, 3)) * np.array([1.0, 1.0, 0.5])
    goal = pos + np.array([0.0, 0.0, 24.0]) + rng.uniform(-3.0, 3.0, (6, 3))
    together, flags = det.subgoals(pos, goal)
    alone = [det.subgoals(pos[i:i + 1], goal[i:i + 1]) for i in range(len(pos))]
    np.testing.assert_allclose(together, np.concatenate([a[0] for a in alone]), atol=1e-12)
    np.testing.assert_array_equal(flags, np.concatenate([a[1] for a in alone]))
    assert flags.any()


def test_local_detour_round_trips_through_the_policy_file(tmp_path):
    shipped = load_policy()
    out = tmp_path / "p.safetensors"
    for detour in ("none", "sensor"):
        save_policy(out, shipped.actor, shipped.sensor_pixel, shipped.v_sp, shipped.w_max,
                    shipped.success_radius, frame=shipped.frame, sensor_rule=shipped.sensor_rule,
                    local_detour=detour)
        assert load_policy(out).local_detour == detour


def test_an_unknown_local_detour_is_refused(tmp_path):
    with safe_open(str(default_policy_path()), "pt") as fh:
        meta = dict(fh.metadata())
        tensors = {k: fh.get_tensor(k) for k in fh.keys()}
    meta["local_detour"] = "teleport"
    bad = tmp_path / "bad.safetensors"
    save_file(tensors, str(bad), metadata=meta)
    with pytest.raises(ModelError, match="local_detour 'teleport'"):
        load_policy(bad)


@pytest.fixture(scope="module")
def pocket():
    """The blind suite's R 12 vessel, layout of seed 3, where the shipped weights without the
    detour were pinned from step ~200 to the end of the budget: the position and heading of
    step 200 of that run (between a cell and the wall at z ≈ 62, 10 a off the axis)."""
    case = next(c for c in SUITES["blind"].cases() if c.config == "R12-f10" and c.seed == 3)
    world = World.from_scene(case.scene, keep_clear=keep_clear(case))
    start = np.array([7.794, -6.275, 61.558])
    heading = np.array([-0.048, -0.357, 0.933])
    return world, start, heading / np.linalg.norm(heading)


def _fly(policy, world, start, heading, target, steps):
    sim = Simulator(world, RobotSpec(noise=False))
    ctrl = make_controller("policy", sim, policy)
    state = RobotState.create([start], [heading])
    goal = np.asarray([target], dtype=float)
    for k in range(steps):
        sim.step(state, ctrl.act(state.positions, state.orientations, goal), None)
        if np.linalg.norm(state.positions[0] - goal[0]) < 2.0:
            return k + 1
    return None


def test_the_detour_gets_the_shipped_policy_out_of_a_pocket_that_pins_it_without(pocket,
                                                                                  tmp_path):
    world, start, heading = pocket
    shipped = load_policy()
    assert shipped.local_detour == "sensor"
    target = np.array([0.0, 0.0, 100.0])
    assert _fly(shipped, world, start, heading, target, 150) is not None
    save_policy(tmp_path / "no-detour.safetensors", shipped.actor, shipped.sensor_pixel,
                shipped.v_sp, shipped.w_max, shipped.success_radius, frame=shipped.frame,
                sensor_rule=shipped.sensor_rule, local_detour="none")
    assert _fly(load_policy(tmp_path / "no-detour.safetensors"), world, start, heading,
                target, 150) is None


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
    for args, words in [(["--local-detour", "maybe"], "--local-detour: expected none or sensor"),
                        (["--study", "s4", "--local-detour", "none"], "--local-detour: the "
                                                                      "studies")]:
        res = runner.invoke(app, ["evaluate", "--suite", "occluded", "--json"] + args)
        assert res.exit_code == 2 and words in res.stderr and res.stdout == "", res.output


def test_make_controller_wraps_where_the_file_or_the_override_says():
    sim = Simulator(_one_cell_world(), RobotSpec())
    shipped = load_policy()
    assert isinstance(make_controller("policy", sim, shipped), DetouredController)
    assert isinstance(make_controller("policy", sim, shipped, "none"), FramedPolicyController)
    assert not isinstance(make_controller("potential", sim), DetouredController)
    assert isinstance(make_controller("greedy", sim, None, "sensor"), DetouredController)
    # The previous shipped file: the same weights and gate, no detour.
    r3 = load_policy(Path(__file__).parents[1] / "models" / "history" / "policy-r3.safetensors")
    assert r3.local_detour == "none"
    for a, b in zip(r3.actor.state_dict().values(), shipped.actor.state_dict().values()):
        assert (a == b).all()
    with pytest.raises(ValueError, match="unknown local detour"):
        make_controller("greedy", sim, None, "always")


def test_plain_robots_fly_greedys_turn_whatever_their_image_shows():
    rng = np.random.default_rng(5)
    # Within the field's 6.5 a range of the cell's face, heading at it.
    pos = rng.uniform(-3.0, 3.0, (8, 3)) + np.array([0.0, 0.0, 4.0])
    heading = np.array([0.0, 0.0, 1.0]) + 0.3 * rng.normal(size=(8, 3))
    heading /= np.linalg.norm(heading, axis=1, keepdims=True)
    goal = np.tile([0.0, 0.0, 24.0], (8, 1))
    plain = np.arange(8) % 2 == 0
    crowded = Simulator(_one_cell_world(), RobotSpec())
    empty = Simulator(World.from_specs(VesselSpec(kind="free"), RbcSpec()), RobotSpec())
    # potential without its push is greedy
    pot = PotentialController(crowded).act(pos, heading, goal, plain=plain)
    greedy = GreedyController(crowded).act(pos, heading, goal)
    np.testing.assert_allclose(pot[plain], greedy[plain], atol=1e-12)
    assert not np.allclose(pot[~plain], greedy[~plain])
    # the residual policy's plain turn is its `clear` gate's action with nothing on the way
    shipped = load_policy()
    with_cell = FramedPolicyController(shipped, crowded).act(pos, heading, goal, plain=plain)
    no_cell = FramedPolicyController(shipped, empty).act(pos, heading, goal)
    np.testing.assert_allclose(with_cell[plain], no_cell[plain], atol=1e-6)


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
    res = runner.invoke(app, ["plan", "--vessel", str(scene), "--local-detour", "x"])
    assert res.exit_code == 2 and "--local-detour: expected none or sensor" in res.stderr
