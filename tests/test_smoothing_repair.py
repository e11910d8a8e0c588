"""Smoothing that never keeps a segment through an obstacle and never costs more than it must:
lattice edges that clip a cell are rerouted round it, or kept, counted and warned of; the
wall of a straight vessel or a network segment is certified from a chord's ends; the pattern
search keeps to its evaluation budget."""

from __future__ import annotations

import json
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from microbot.main import app
from planner.config import parse_scene
from planner.geometry.world import World
from planner.global_planner import smoothing
from planner.global_planner.planner import GlobalPlanner
from planner.global_planner.smoothing import polyline_length, smooth_path
from planner.global_planner.visibility import (ETA, MAX_STEPS, Visibility, segment_clear,
                                               segment_trace)
from planner.global_planner.waypoints import densify

runner = CliRunner()

#: At spacing 5 a the lattice of a straight vessel of length 40 has node planes z = 5, 10, …,
#: 35; a cell of scale 1.5 lying flat (axis z) half way between two planes fills z 15…20 near
#: its axis (its inflated disc is 3.5 a thick there), so the lattice edge along the axis
#: between them crosses it while both of its nodes stay feasible.
SPACING = 5.0
FLAT_CELL = {"center": [0.0, 0.0, 17.5], "axis": [0.0, 0.0, 1.0], "scale": 1.5}


def scene_with_flat_cell(radius: float) -> dict:
    return {"vessel": {"kind": "straight", "radius": radius, "length": 40},
            "rbc": {"cells": [FLAT_CELL]}, "start": [0, 0, 1], "target": [0, 0, 39]}


def assert_feasible_everywhere(world: World, points: np.ndarray) -> None:
    dense, _ = densify(points, 0.01)
    assert world.feasible(dense).all()


def lattice_points(planner: GlobalPlanner, start, target) -> np.ndarray:
    f = planner.field(planner.snap(start, "start").node)
    nodes = f.path_from_source(planner.snap(target).node)
    return np.concatenate([np.asarray(start, float)[None], planner.lattice.positions(nodes),
                           np.asarray(target, float)[None]])


def single_waypoint_failures(planner: GlobalPlanner, points: np.ndarray) -> int:
    vis = planner.vis
    return smoothing._repair(vis.wargs, vis.cargs, np.ascontiguousarray(points),
                             planner.lattice.spacing, MAX_STEPS)[2]


def test_an_edge_through_a_cell_is_rerouted_round_it():
    # R 9: room to pass the cell's rim (4s + 1 = 7 a from its axis) beside the wall.
    world = World.from_scene(parse_scene(scene_with_flat_cell(9.0)))
    planner = GlobalPlanner.build(world, SPACING)
    pts = lattice_points(planner, [0, 0, 1], [0, 0, 39])
    assert single_waypoint_failures(planner, pts) >= 1  # the fine-grid reroute is exercised
    plan = planner.plan([0, 0, 1], [0, 0, 39])
    assert plan.unverified_segments == 0 and plan.notes == []
    assert_feasible_everywhere(world, plan.path)
    assert_feasible_everywhere(world, plan.guide)
    # Round the rim, not through the cell: longer than the straight line by the detour.
    assert plan.length > 38.0 + 2.0


def test_an_edge_that_cannot_be_rerouted_is_counted_noted_and_warned(tmp_path):
    # R 6: the cell's inflated rim (7 a) seals the vessel; only the lattice's long edges
    # jump it, and no way round exists. The plan keeps the edge (stopping would also fail
    # runs the robot flies, where the lattice leaks through a pinch) and says so.
    world = World.from_scene(parse_scene(scene_with_flat_cell(6.0)))
    planner = GlobalPlanner.build(world, SPACING)
    plan = planner.plan([0, 0, 1], [0, 0, 39], guide=False)
    assert plan.unverified_segments >= 1 and "no way round" in plan.notes[-1]
    path = tmp_path / "sealed.yaml"
    path.write_text(yaml.safe_dump(scene_with_flat_cell(6.0)))
    res = runner.invoke(app, ["shortest-path", "--vessel", str(path), "--spacing", "5",
                              "--json"])
    assert res.exit_code == 0
    assert json.loads(res.stdout)["unverified_segments"] >= 1
    assert res.stderr.startswith("warning:") and "--spacing" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_a_segment_no_single_waypoint_repairs_gets_several():
    # Beside a lone cell in free space: the way round its rim is more than 2 h from the
    # segment's midpoint.
    cell = {"center": [0.0, 0.0, 0.0], "axis": [0.0, 0.0, 1.0], "scale": 2.0}
    world = World.from_scene(parse_scene({"vessel": {"kind": "free"}, "rbc": {"cells": [cell]}}))
    vis = Visibility(world)
    path = np.array([[7.0, 0.0, -8.0], [7.0, 0.0, -3.5], [7.0, 0.0, 3.5], [7.0, 0.0, 8.0]])
    assert world.feasible(path).all() and not vis.visible(path[1], path[2])
    assert smoothing._repair(vis.wargs, vis.cargs, path, 1.0, MAX_STEPS)[2] == 1
    sm = smooth_path(vis, path)
    assert sm.unverified == 0
    assert np.allclose(sm.points[[0, -1]], path[[0, -1]])
    assert all(vis.visible(a, b) for a, b in zip(sm.points[:-1], sm.points[1:]))
    assert_feasible_everywhere(world, sm.points)


def test_a_straight_wall_is_certified_from_the_chord_ends():
    # Lattice nodes of an integer-radius cylinder lie on its feasible boundary (x = R - 1):
    # a trace along that line used to creep 1e-4 a at a time and give up after 20 a.
    world = World.from_scene(parse_scene({"vessel": {"kind": "straight", "radius": 12,
                                                     "length": 200}}))
    vis = Visibility(world)
    a, b = np.array([11.0, 0.0, 2.0]), np.array([11.0, 0.0, 198.0])
    steps = segment_trace(vis.wargs, vis.cargs, a, b, 0.0, 0.0, ETA, MAX_STEPS)
    assert 0 < steps < 100
    # A chord that leaves the cylinder is still refused.
    assert not vis.visible(a, np.array([-11.0, 0.0, 198.0]) + [0.0, 0.5, 0.0])
    assert not vis.visible(a, [11.0, 0.1, 100.0])


@pytest.mark.parametrize("seed", [0, 1])
def test_certified_chords_are_feasible_at_every_sample(seed):
    # The convex-piece certificate (straight vessel, each network segment) must never pass a
    # chord that leaves the vessel: check against dense sampling, in a network whose chords
    # cross the junction's crotch too.
    scene = {"vessel": {"kind": "network",
                        "nodes": [[0, 0, 0, 8], [0, 0, 40, 8], [20, 0, 70, 6], [-20, 0, 70, 6]],
                        "edges": [[0, 1], [1, 2, 6, 6], [1, 3, 6, 6]]}}
    world = World.from_scene(parse_scene(scene))
    vis = Visibility(world)
    rng = np.random.default_rng(seed)
    cand = rng.uniform([-26, -8, 0], [26, 8, 76], size=(4000, 3))
    pts = cand[world.feasible(cand)][:120]
    passed = 0
    for a, b in zip(pts[:60], pts[60:]):
        if segment_clear(vis.wargs, vis.cargs, a, b, 0.0, 0.0, ETA, MAX_STEPS):
            passed += 1
            assert_feasible_everywhere(world, np.stack([a, b]))
    assert 0 < passed < 60  # both kinds of chord were met


def test_polish_keeps_to_its_budget(crowded_world):
    vis = Visibility(crowded_world)
    planner = GlobalPlanner.build(crowded_world, 1.0)
    plan = planner.plan([0, 0, 1], [0, 0, 59], guide=False)
    taut = smooth_path(vis, plan.lattice_path, polish=False).points
    w, c = vis.wargs, vis.cargs

    def polish(budget):
        return smoothing._polish(w, c, taut.copy(), 0.5, smoothing.POLISH_MIN_STEP, budget,
                                 smoothing.POLISH_TOL, ETA, MAX_STEPS)

    out, spent = polish(0)
    assert spent == 0 and np.array_equal(out, taut)
    full, full_spent = polish(10**12)
    assert full_spent > 20_000  # so that the budget below does stop the search
    out, spent = polish(20_000)
    # It stops at the first trace past the budget; what it kept is certified and shorter.
    assert 20_000 <= spent <= 20_000 + 2 * MAX_STEPS
    assert polyline_length(full) <= polyline_length(out) <= polyline_length(taut)
    assert all(vis.visible(a, b) for a, b in zip(out[:-1], out[1:]))
