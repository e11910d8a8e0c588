"""The sensing suites of docs/method.md §8 (occluded, blind, lookahead) as data, the controller
sets of `microbot evaluate`, and the turn-per-step and pushes keys of every suite row."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from microbot.main import app
from planner.evaluation.runner import summarise
from planner.evaluation.suites import SUITES, group_of, motion_stats
from planner.geometry.world import World

runner = CliRunner()


def test_occluded_is_one_face_on_cell_halfway_to_each_free_8_direction():
    suite = SUITES["occluded"]
    assert (suite.budget, suite.default_runs, suite.global_map, suite.proxy) == \
        (100, 5, "vessel", None)
    cases = list(suite.cases())
    assert len(cases) == 8 * 5
    directions = set()
    for case in cases:
        scene = case.scene
        assert scene.vessel.kind == "free" and case.max_steps == 100
        assert case.global_map == "vessel" and group_of(case) == "occluded"
        start, target = np.array(scene.start), np.array(scene.target)
        assert np.allclose(start, 0) and np.linalg.norm(target) == pytest.approx(24.0)
        (cell,) = scene.rbc.cells
        assert cell.scale == 2.0
        assert np.allclose(cell.center, target / 2)  # the midpoint
        assert np.allclose(cell.axis, target / 24.0)  # face-on to the line
        directions.add(tuple(np.sign(target)))
        world = World.from_scene(scene)
        assert not world.feasible(target / 2)  # the straight line is blocked
        assert world.feasible(start) and world.feasible(target)
    assert len(directions) == 8


def test_blind_and_lookahead_suites():
    blind, look = SUITES["blind"], SUITES["lookahead"]
    assert blind.global_map == "vessel" and blind.proxy is None and blind.default_runs == 10
    assert look.proxy == "lookahead" and look.global_map is None and look.default_runs == 10
    budgets = {c.config: c.max_steps for c in blind.cases(runs=1)}
    assert budgets == {"R50-f10": 500, "R25-f10": 500, "R12-f10": 500, "r1-15-f10": 800}
    assert {c.config: c.max_steps for c in look.cases(runs=1)} == {
        "R50-f10": 500, "R25-f10": 500, "R12-f10": 500}
    # Run i flies the very scene of the straight/curved suites' run i.
    same = {c.name.split("/")[1]: c.scene for s in ("straight", "curved")
            for c in SUITES[s].cases(runs=2) if c.seed == 1}
    for case in list(blind.cases(runs=2)) + list(look.cases(runs=2)):
        if case.seed == 1:
            assert case.scene == same[case.config]
            assert case.scene.rbc.volume_fraction == 0.10
    # The old suites carry nothing of their own: the caller's options apply.
    for name in ("free-8", "free-flow", "free-ratio", "straight", "curved", "vessel-flow"):
        assert SUITES[name].global_map is None and SUITES[name].proxy is None


def test_motion_stats_weight_each_step():
    rows = [{"steps": 10, "turn_per_step": 0.5, "pushes": 0},
            {"steps": 30, "turn_per_step": 0.1, "pushes": 2},
            {"steps": 0, "turn_per_step": None, "pushes": 0}]
    s = motion_stats(rows)
    assert s["turn_per_step"] == pytest.approx((5 + 3) / 40)
    assert s["pushes"] == pytest.approx(2 / 3)
    assert all(math.isnan(v) for v in motion_stats([]).values())
    for r in rows:
        r.update(group="g", controller="greedy", reached=False, time_ratio=None,
                 collisions=0, replans=0, global_map="vessel", proxy="sight")
    (entry,) = summarise(rows)
    assert entry["turn_per_step"] == s["turn_per_step"] and entry["global_map"] == "vessel"


def test_evaluate_occluded_with_every_controller_set(tmp_path):
    res = runner.invoke(app, ["evaluate", "--suite", "occluded", "--seeds", "1",
                              "--controller", "potential", "--json"])
    assert res.exit_code == 0, res.output
    (row,) = json.loads(res.stdout)["suites"]
    assert row["name"] == "occluded" and row["controller"] == "potential" and row["runs"] == 8
    assert row["global_map"] == "vessel" and row["pushes"] == 0
    assert 0 < row["turn_per_step"] < math.pi
    # A suite's own global map wins over the option; the option reaches the others.
    res = runner.invoke(app, ["evaluate", "--suite", "occluded", "--suite", "free-8", "--seeds",
                              "1", "--controller", "greedy", "--global-map", "cells",
                              "--replan-every", "5", "--json"])
    assert res.exit_code == 0, res.output
    rows = {r["name"]: r for r in json.loads(res.stdout)["suites"]}
    assert rows["occluded"]["global_map"] == "vessel" and rows["free-8"]["global_map"] == "cells"
    for args, words in [(["--controller", "every"], "--controller: expected policy, greedy, "
                                                    "potential, both or all"),
                        (["--global-map", "x"], "--global-map: expected cells or vessel"),
                        (["--replan-every", "-2"], "--replan-every: must be >= 0")]:
        res = runner.invoke(app, ["evaluate", "--suite", "occluded", "--json"] + args)
        assert res.exit_code == 2 and words in res.stderr and res.stdout == "", res.output


def test_controller_sets():
    from microbot.common import CONTROLLER_SETS

    assert CONTROLLER_SETS["all"] == ("policy", "greedy", "potential")
    assert CONTROLLER_SETS["both"] == ("policy", "greedy")
