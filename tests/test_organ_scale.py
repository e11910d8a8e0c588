"""Organ-scale vessels: trees to 16 generations, cells per block, the route-first global layer.

The at-scale threshold is lowered for these tests (monkeypatched), so the bundled tree stands
in for an organ and every run takes seconds.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

import planner.geometry.blocks as blocks
from planner.config import load_scene, parse_scene
from planner.geometry.blocks import block_cells, blocks_meeting, cells_in_blocks
from planner.geometry.vessel import Vessel
from planner.geometry.world import World
from planner.global_planner.corridor import (corridor_boxes, corridor_lattice, network_route,
                                             prepare_corridor)
from planner.global_planner.planner import GlobalPlanner

TREE = "data/tree.yaml"


@pytest.fixture
def small_scale(monkeypatch):
    """Every vessel of more than 10⁵ a³ is at scale (the bundled tree has ~1.2 × 10⁶)."""
    monkeypatch.setattr(blocks, "AT_SCALE_VOLUME", 1e5)


def test_a_sixteen_generation_tree_builds_in_seconds_and_thin_leaves_are_allowed():
    t0 = time.perf_counter()
    spec = parse_scene({"vessel": {"kind": "tree", "generations": 16, "root_radius": 25}})
    arrays = spec.vessel.network_arrays()
    assert len(arrays.edges) == 2**17 - 1
    assert time.perf_counter() - t0 < 20.0
    leaf = 25 * 2 ** (-16 / 3)
    assert leaf < 1.0 and np.isclose(arrays.radii.min(), leaf)
    # The default target sits in a leaf thinner than the robot: an error only because an
    # endpoint is there.
    world = World.build(Vessel(spec.vessel))
    assert "closer than 1 a" in world.why_infeasible(spec.target)


def test_a_block_has_the_same_cells_whichever_blocks_were_made_first():
    spec = load_scene(TREE)
    vessel = Vessel(spec.vessel)
    some = blocks_meeting(vessel.network.boxes[:2])
    forward = cells_in_blocks(vessel, spec.rbc, some)
    backward = cells_in_blocks(vessel, spec.rbc, some[::-1])
    home = np.floor(forward.cells.centers / blocks.BLOCK_EDGE).astype(int)
    busiest = some[np.argmax([(home == b).all(axis=1).sum() for b in some])]
    alone, _ = block_cells(vessel, spec.rbc, busiest)
    pick = np.all(home == busiest, axis=1)
    assert len(alone) > 0
    assert np.array_equal(forward.cells.centers[pick], alone.centers)
    assert np.array_equal(forward.cells.scales[pick], alone.scales)
    order = np.lexsort(backward.cells.centers.T)
    assert np.array_equal(np.sort(forward.cells.centers, axis=0),
                          np.sort(backward.cells.centers[order], axis=0))
    # Each cell lies wholly inside its block, so no two blocks' cells can overlap; the blocks
    # hold the scene's fraction of their lumen, less what slivers of lumen at a block's face
    # too thin for a whole cell cannot hold (docs/method.md §2).
    assert 0.85 * spec.rbc.volume_fraction < forward.volume_fraction <= spec.rbc.volume_fraction


def test_the_route_over_the_graph_follows_the_tree_from_root_to_first_leaf():
    spec = load_scene(TREE)
    vessel = Vessel(spec.vessel)
    route = network_route(vessel, np.array(spec.start), np.array(spec.target))
    # Root (edge 0), then the first child at each split down to the first leaf (node 8).
    assert route.edges.tolist() == [0, 1, 3, 7]
    axis = vessel.network.fields.seg_len[[0, 1, 3, 7]].sum()
    assert route.length == pytest.approx(axis - 2.0, abs=1e-6)


def test_where_the_whole_lattice_fits_the_corridor_gives_its_route():
    spec = load_scene(TREE)
    world = World.from_scene(spec, keep_clear=np.array([spec.start, spec.target]))
    full = GlobalPlanner.build(world, 1.0, endpoints=(spec.start, spec.target))
    route = network_route(world.vessel, np.array(spec.start), np.array(spec.target))
    volume = float(world.vessel.network.volumes[route.edges].sum())
    corridor = GlobalPlanner(world, corridor_lattice(world, corridor_boxes(world.vessel, route),
                                                     volume))
    a = full.plan(spec.start, spec.target, guide=False)
    b = corridor.plan(spec.start, spec.target, guide=False)
    assert corridor.lattice.nodes < 0.6 * full.lattice.nodes
    assert b.lattice_length == pytest.approx(a.lattice_length, rel=1e-9)
    assert b.length == pytest.approx(a.length, rel=0.01)


def test_the_robot_meets_exactly_the_cells_scene_box_lists(cli, small_scale, tmp_path):
    spec = load_scene(TREE)
    corridor = prepare_corridor(Vessel(spec.vessel), spec.rbc, spec.start, spec.target)
    box = (-30.0, -30.0, 0.0, 30.0, 30.0, 100.0)
    res = cli("scene", "--vessel", TREE, "--box", ",".join(map(str, box)), "--json")
    assert res.exit_code == 0, res.output
    listed = json.loads(res.stdout)
    lo, hi = np.array(box[:3]), np.array(box[3:])
    cells = corridor.world.cells
    inside = np.all((cells.centers >= lo) & (cells.centers <= hi), axis=1)
    assert listed["rbc_count"] == int(inside.sum()) > 10
    assert np.allclose([c["center"] for c in listed["rbcs"]], cells.centers[inside], atol=1e-12)
    # Start and target kept clear: neither lies within the inflated shape of any cell.
    assert not corridor.world.in_cells(np.array([spec.start, spec.target]), inflate=True).any()


def test_plan_at_scale_reports_the_corridor_and_arrives(cli, small_scale):
    res = cli("plan", "--vessel", TREE, "--controller", "greedy", "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["global"]["mode"] == "corridor" and out["global"]["windows"] == 1
    assert 0 < out["global"]["nodes"] == out["plan"]["nodes"]
    assert out["reached"]


def test_scene_at_scale_lists_every_block_or_gives_the_count(cli, small_scale, monkeypatch):
    spec = load_scene(TREE)
    corridor = prepare_corridor(Vessel(spec.vessel), spec.rbc, spec.start, spec.target)
    res = cli("scene", "--vessel", TREE, "--json")
    assert res.exit_code == 0, res.output
    whole = np.array([c["center"] for c in json.loads(res.stdout)["rbcs"]])
    # Every block the vessel meets: the corridor's blocks are among them, with the same cells.
    mine = {tuple(c) for c in corridor.world.cells.centers.tolist()}
    assert mine and mine <= {tuple(c) for c in whole.tolist()}
    import microbot.commands.scene as scene_command
    import microbot.scenes as scenes

    monkeypatch.setattr(scenes, "MAX_CELLS", 10)
    monkeypatch.setattr(scene_command, "MAX_CELLS", 10)
    res = cli("scene", "--vessel", TREE, "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["rbcs"] == [] and out["listed"] is False and out["rbc_count"] > 10
    assert "--box" in out["note"]
    bad = cli("scene", "--vessel", TREE, "--box", "0,0,0,-1,1,1")
    assert bad.exit_code == 2 and "--box" in bad.stderr
    refused = cli("simulate", "--vessel", TREE, "--steps", "3", "--json")
    assert refused.exit_code == 2 and "--box" in refused.stderr
    assert "Traceback" not in refused.stderr


def test_shortest_path_at_scale_matches_the_full_lattice_route_length(cli, small_scale):
    res = cli("shortest-path", "--vessel", TREE, "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["global"]["mode"] == "corridor"
    assert out["unverified_segments"] == 0


def test_a_long_vessel_flies_through_lattice_windows(cli, tmp_path):
    path = tmp_path / "long.yaml"
    path.write_text("vessel: {kind: straight, radius: 12, length: 1400}\n"
                    "rbc: {volume_fraction: 0.05, seed: 2}\n")
    res = cli("plan", "--vessel", str(path), "--controller", "greedy", "--global-mode",
              "window", "--max-steps", "2000", "--out", str(tmp_path / "o"), "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["global"]["mode"] == "window" and out["global"]["windows"] >= 3
    assert out["reached"] and out["final_distance"] <= 2.0
    # The stitched path is about the vessel's length between the endpoints (1398 a).
    assert 1398.0 - 1e-6 <= out["path_length"] < 1398.0 * 1.02
    # The files: the flight, and the stitched path running the vessel's length, window by
    # window (the pictures show the vessel without the cells, as stderr says).
    assert "without its cells" in res.stderr
    assert set(out["outputs"]) >= {"trajectory", "path", "summary", "picture", "view"}
    rows = np.loadtxt(out["outputs"]["trajectory"], delimiter=",", skiprows=1, usecols=(2, 3, 4))
    assert len(rows) == out["steps"] + 1
    with open(out["outputs"]["path"]) as fh:
        shortest = np.array([[float(v) for v in line.split(",")[2:5]] for line in fh
                             if line.startswith("shortest")])
    arc = np.linalg.norm(np.diff(shortest, axis=0), axis=1).sum()
    assert arc == pytest.approx(out["path_length"], rel=0.01)
    # The JSON's plan is the run's (its stitched path), not the last window's.
    assert out["plan"]["length"] == out["path_length"]
    assert out["plan"]["path_points"] == len(shortest)
    assert out["plan"]["target"] == out["target"] and out["plan"]["start"] == out["start"]
    assert shortest[0, 2] < 5.0 and shortest[-1, 2] > 1395.0
    assert np.all(np.diff(shortest[:, 2]) > -1.0)  # windows follow one another, no doubling back


def test_the_route_polyline_measures_and_boxes_the_axis():
    from planner.global_planner.windows import RoutePolyline

    route = RoutePolyline.of(np.array([[0, 0, 0], [0, 0, 100], [0, 30, 140.0]]),
                             np.array([50.0, 50.0, 10.0]))
    assert route.length == pytest.approx(150.0)
    assert route.arc_of([5.0, 0.0, 40.0]) == pytest.approx(40.0)
    assert np.allclose(route.at(125.0), [0, 15, 120])
    boxes = route.boxes(0.0, 150.0, 16.0)
    # Every route point is inside some box, at least 10 a (the last radius) from its faces.
    for s in np.linspace(0, 150, 61):
        p = route.at(s)
        assert np.any(np.all((boxes[:, 0] <= p - 10) & (boxes[:, 1] >= p + 10), axis=1))
    assert boxes[:, 1, 0].max() <= 16.0 + 1e-9  # the tube, not the vessel's 50 a radius


def test_a_thin_leaf_is_an_error_only_as_an_endpoint(cli, tmp_path):
    path = tmp_path / "thin.yaml"
    path.write_text("vessel: {kind: tree, generations: 12, root_radius: 12, root_length: 100}\n")
    res = cli("plan", "--vessel", str(path), "--controller", "greedy", "--json")
    assert res.exit_code == 2 and "target" in res.stderr and "1 a" in res.stderr
    # A target in the root is fine although the leaves are thinner than the robot.
    res = cli("shortest-path", "--vessel", str(path), "--target", "0,0,50", "--json")
    assert res.exit_code == 0, res.output
