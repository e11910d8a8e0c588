"""The hierarchical loop: end to end through `microbot plan` the greedy controller reaches the
far end of empty vessels with proxy targets advancing along the path; and the re-plan path —
a robot that stalls or strays gets a fresh guide from where it is and still arrives, and a
re-plan that fails keeps the old guide."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from microbot.main import app
from planner.config import load_scene
from planner.geometry.world import World

runner = CliRunner()

STRAIGHT = {"vessel": {"kind": "straight", "radius": 12, "length": 500}}
# The paper's bend (r1 = 15, k1 = 0.05) with a slimmer section, so the lattice stays small.
CURVED = {"vessel": {"kind": "curved", "length": 500, "r1": 15, "r_avg": 14, "r0": 4}}


@pytest.mark.parametrize("proxy", ["lookahead", "sight"])
@pytest.mark.parametrize("scene", [STRAIGHT, CURVED], ids=["straight", "curved"])
def test_greedy_reaches_the_far_end_with_advancing_proxies(tmp_path, scene, proxy):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(scene))
    res = runner.invoke(app, ["plan", "--vessel", str(path), "--controller", "greedy",
                              "--seed", "2", "--max-steps", "800", "--out", str(tmp_path / "o"),
                              "--proxy", proxy, "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["reached"] and out["final_distance"] <= 2.0
    assert out["time_ratio"] < 1.3
    assert out["path_length"] <= out["lattice_length"]
    with open(tmp_path / "o" / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == out["steps"] + 1
    proxy_z = np.array([float(r["proxy_z"]) for r in rows])
    robot = np.array([[float(r[k]) for k in "xyz"] for r in rows])
    targets = np.array([[float(r[f"proxy_{k}"]) for k in "xyz"] for r in rows])
    ahead = np.linalg.norm(targets - robot, axis=1)
    far = np.linalg.norm(robot - robot[-1], axis=1) > 20  # before the final approach
    assert np.median(ahead[far]) >= 11.9  # one look-ahead (12 a) ahead
    if proxy == "lookahead":  # docs/method.md §6: the proxy only moves ahead along the vessel
        assert np.all(np.diff(proxy_z) >= -1e-9)
        assert ahead[far].min() >= 12.0 - 1e-6
    else:  # the wall of a bend may hide the point ℓ ahead: a nearer one, never far back
        assert np.all(np.diff(proxy_z) >= -3.0)
        world = World.from_scene(load_scene(path))
        s = np.linspace(0.0, 1.0, 41)[None, :, None]
        segments = robot[:, None] + s * (targets - robot)[:, None]  # robot → proxy, (T, 41, 3)
        seen = world.feasible(segments.reshape(-1, 3)).reshape(len(rows), -1)
        assert seen[1:].all()  # every proxy handed over lay in a straight line of sight


EMPTY = {"vessel": {"kind": "straight", "radius": 10, "length": 80}}


@pytest.fixture(scope="module")
def empty_vessel():
    from planner.config import parse_scene

    spec = parse_scene(EMPTY)
    return spec, World.from_scene(spec)


def test_a_stalled_robot_replans_and_still_arrives(empty_vessel):
    """The stall trigger: a robot moves at most v_sp·Δt = 2 a per step, so with stall_advance
    11 a it gains less than that in any 5 steps and the loop re-plans every 5 steps."""
    from planner.hierarchy import LoopConfig, run_hierarchical

    spec, world = empty_vessel
    loop = LoopConfig(max_steps=300, stall_steps=5, stall_advance=11.0)
    assert spec.robot.v_sp * spec.robot.control_dt * loop.stall_steps < loop.stall_advance
    result = run_hierarchical(world, spec, "greedy", seed=1, loop=loop)
    assert result.reached and result.final_distance <= loop.success_radius
    assert result.replans > 0
    replanned = np.flatnonzero(result.record.replans)
    assert len(replanned) == result.replans
    assert np.array_equal(replanned, np.arange(1, len(replanned) + 1) * loop.stall_steps)
    # The default triggers never fire in an empty straight vessel.
    calm = run_hierarchical(world, spec, "greedy", seed=1, loop=LoopConfig(max_steps=300))
    assert calm.reached and calm.replans == 0 and not any(calm.record.replans)


def test_a_robot_off_its_guide_replans_from_where_it_is(empty_vessel):
    """The stray trigger: a robot 12 a from its guide (stray_distance 6 a) re-plans on the
    first step, and the new guide starts at the robot."""
    from planner.global_planner.planner import GlobalPlanner
    from planner.hierarchy import Flight, LoopConfig

    spec, world = empty_vessel
    loop = LoopConfig()
    planner = GlobalPlanner.build(world, loop.spacing, endpoints=(spec.start, spec.target))
    plan = planner.plan((6.0, 0.0, 5.0), spec.target, guide=True)
    waypoints = loop.proxies(world, plan)
    start = np.array([-6.0, 0.0, 5.0])
    waypoints.update(start)
    assert waypoints.distance_to_path > loop.stray_distance
    asked = []

    def replan(position):
        asked.append((position.copy(), plan.replan(position)))
        return asked[-1][1]

    flight = Flight(world, spec, start, "greedy", seed=3, loop=loop)
    arrived = flight.follow(waypoints, spec.target, replan, loop.success_radius, 300)
    assert arrived is not None and flight.distance(spec.target) <= loop.success_radius
    assert flight.replans == len(asked) >= 1 and flight.record.replans[1]  # row 1: step 1
    position, guide = asked[0]
    assert np.allclose(position, flight.record.position[1])  # asked from where the robot was
    assert np.allclose(guide[0], position) and np.allclose(guide[-1], spec.target)
    assert waypoints.replans == flight.replans


def test_a_replan_that_fails_keeps_the_old_guide(empty_vessel):
    from planner.errors import PlanningError
    from planner.global_planner.planner import GlobalPlanner
    from planner.hierarchy import Flight, LoopConfig

    spec, world = empty_vessel
    loop = LoopConfig(stall_steps=5, stall_advance=11.0)  # asks for a re-plan every 5 steps
    plan = GlobalPlanner.build(world, 1.0, endpoints=(spec.start, spec.target)).plan(
        spec.start, spec.target, guide=True)
    asked = []

    def refuse(position):
        asked.append(position)
        raise PlanningError("no lattice node lies within 3 a")

    waypoints = loop.proxies(world, plan)
    guide = waypoints.path.copy()
    flight = Flight(world, spec, plan.start_snap.point, "greedy", seed=1, loop=loop)
    arrived = flight.follow(waypoints, spec.target, refuse, loop.success_radius, 300)
    assert arrived is not None and asked  # asked, refused, and the robot flew on
    assert flight.replans == 0 and not any(flight.record.replans)
    assert np.array_equal(waypoints.path, guide)


# --- what the global layer knows, periodic re-plans, turn per step (issue 11) ----------------

BLOCKED = {"vessel": {"kind": "straight", "radius": 10, "length": 60},
           "rbc": {"cells": [{"center": [0.0, 0.0, 30.0], "axis": [0.0, 0.0, 1.0],
                              "scale": 1.5}]}}


@pytest.fixture(scope="module")
def blocked_vessel():
    from planner.config import parse_scene

    spec = parse_scene(BLOCKED)
    return spec, World.from_scene(spec)


def test_the_vessel_map_plans_through_the_cells_and_the_robot_still_meets_them(blocked_vessel):
    """--global-map vessel: the lattice, the guide and the sight test ignore the cell on the
    axis (the path is the straight axis), while the simulator still collides with it."""
    from planner.hierarchy import LoopConfig, run_hierarchical

    spec, world = blocked_vessel
    known = LoopConfig(global_map="vessel").known_world(world)
    assert len(known.cells) == 0 and known.vessel is world.vessel
    assert LoopConfig().known_world(world) is world
    assert world.vessel_only is known  # built once
    through = run_hierarchical(world, spec, "greedy", seed=0,
                               loop=LoopConfig(max_steps=60, global_map="vessel"))
    around = run_hierarchical(world, spec, "greedy", seed=0, loop=LoopConfig(max_steps=60))
    assert through.path_length == pytest.approx(58.0)
    assert around.path_length > 58.5
    # The guide points handed over lie on the axis (re-plans start from the robot, a little
    # off it), behind the cell too, where no sight line from the robot's side runs.
    proxies = np.asarray(through.record.proxy)
    assert np.abs(proxies[:, :2]).max() < 0.5 and proxies[:, 2].max() > 33.0
    assert not world.feasible(np.array([[0.0, 0.0, 30.0]]))[0]
    assert through.collisions > around.collisions  # it ran into what it was not told of
    with pytest.raises(ValueError, match="global-map: expected cells or vessel"):
        LoopConfig(global_map="none")  # refused when made, before any world is planned


def test_sight_proxies_are_judged_by_the_map_the_global_layer_has(blocked_vessel):
    from planner.global_planner.planner import GlobalPlanner
    from planner.hierarchy import LoopConfig

    spec, world = blocked_vessel
    loop = LoopConfig(global_map="vessel")
    plan = GlobalPlanner.build(loop.known_world(world), 1.0).plan((0, 0, 20.0), spec.target)
    robot = np.array([0.0, 0.0, 20.0])
    seen_by_vessel = loop.proxies(world, plan).update(robot)
    seen_by_cells = LoopConfig().proxies(world, plan).update(robot)
    assert seen_by_vessel[2] == pytest.approx(32.0)  # ℓ = 12 ahead, through the cell
    assert seen_by_cells[2] < 28.3  # the cell (its robot-sized face at z = 28.25) hides it


def test_replan_every_n_steps(empty_vessel):
    from planner.hierarchy import LoopConfig, run_hierarchical

    spec, world = empty_vessel
    result = run_hierarchical(world, spec, "greedy", seed=1,
                              loop=LoopConfig(max_steps=300, replan_every=7))
    assert result.reached
    replanned = np.flatnonzero(result.record.replans)
    assert np.array_equal(replanned, np.arange(7, result.steps, 7))
    assert result.replans == len(replanned)
    # Re-planning from where the robot is in an empty vessel changes where it is sent little.
    calm = run_hierarchical(world, spec, "greedy", seed=1, loop=LoopConfig(max_steps=300))
    assert calm.replans == 0 and abs(calm.steps - result.steps) <= 3


def test_turn_per_step_is_the_mean_angle_between_consecutive_headings(empty_vessel):
    from planner.hierarchy import LoopConfig, run_hierarchical

    spec, world = empty_vessel
    result = run_hierarchical(world, spec, "greedy", seed=4, loop=LoopConfig(max_steps=300))
    p = np.asarray(result.record.orientation)
    angles = np.arccos(np.clip((p[1:] * p[:-1]).sum(axis=1), -1, 1))
    assert result.turn_per_step == pytest.approx(angles.mean(), rel=1e-12)
    assert result.summary()["turn_per_step"] == result.turn_per_step
    assert result.summary()["pushes"] == result.pushes == 0


def test_plan_cli_takes_the_global_map_and_reports_turns(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(BLOCKED))
    outs = {}
    for gm in ("cells", "vessel"):
        res = runner.invoke(app, ["plan", "--vessel", str(path), "--controller", "greedy",
                                  "--global-map", gm, "--replan-every", "0", "--max-steps",
                                  "80", "--json"])
        assert res.exit_code == 0, res.output
        outs[gm] = json.loads(res.stdout)
        assert outs[gm]["turn_per_step"] > 0 and outs[gm]["pushes"] == 0
    assert outs["vessel"]["path_length"] == pytest.approx(58.0)
    assert outs["cells"]["path_length"] > outs["vessel"]["path_length"]
    for args, words in [(["--global-map", "map"], "--global-map: expected cells or vessel"),
                        (["--replan-every", "-1"], "--replan-every: must be >= 0"),
                        (["--controller", "blind"], "--controller: expected policy, greedy or "
                                                    "potential")]:
        res = runner.invoke(app, ["plan", "--vessel", str(path), "--json"] + args)
        assert res.exit_code == 2 and words in res.stderr and res.stdout == "", res.output


@pytest.mark.parametrize("knobs, words", [
    ({"proxy": "ahead"}, "proxy: expected sight or lookahead (got 'ahead')"),
    ({"global_map": "none"}, "global-map: expected cells or vessel (got 'none')"),
    ({"local_detour": "maybe"}, "local-detour: expected none or sensor (got 'maybe')"),
    ({"replan_every": -1}, "replan-every: must be >= 0 (got -1)"),
    ({"replan_every": 2.5}, "replan-every: must be a whole number (got 2.5)"),
    ({"max_steps": -1}, "max-steps: must be >= 0 (got -1)"),
    ({"lookahead": 0.0}, "lookahead: must be > 0 (got 0.0)"),
    ({"spacing": float("nan")}, "spacing: must be > 0 (got nan)"),
    ({"stall_steps": 0}, "stall-steps: must be >= 1 (got 0)"),
])
def test_loop_config_checks_its_own_knobs(knobs, words):
    # One check, when the config is made, for the loop, the evaluation and every command;
    # the error is a user's error (exit 2 on the command line) and a ValueError.
    from planner.errors import LoopConfigError, MicrobotError
    from planner.hierarchy import LoopConfig

    with pytest.raises(LoopConfigError) as caught:
        LoopConfig(**knobs)
    assert str(caught.value) == words
    assert isinstance(caught.value, (MicrobotError, ValueError))
    assert LoopConfig(replan_every=3, local_detour="none").replan_period(moving=False) == 3


@pytest.mark.parametrize("command", [
    ["plan", "--vessel", "curved"], ["survey", "--vessel", "curved"], ["evaluate"]])
def test_every_command_words_a_bad_loop_option_alike(command):
    for args, words in [(["--proxy", "x"], "--proxy: expected sight or lookahead (got 'x')"),
                        (["--lookahead", "0"] if command[0] != "evaluate" else
                         ["--spacing", "0"], "must be > 0 (got 0.0)"),
                        (["--replan-every", "-3"], "--replan-every: must be >= 0 (got -3)")]:
        res = runner.invoke(app, command + args + ["--json"])
        assert res.exit_code == 2 and words in res.stderr and res.stdout == "", res.output
