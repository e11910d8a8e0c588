"""`microbot survey`: the tour, the coverage of the frames actually taken, the outputs and the
bad-input rule. Small scenes (R 10–14, L 40–100) keep it quick."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from microbot.main import app
from planner.config import parse_scene
from planner.geometry.world import World
from planner.global_planner.planner import GlobalPlanner
from planner.global_planner.waypoints import ProxyWaypoints
from planner.sim.frame import local_frame
from planner.errors import LoopConfigError
from planner.hierarchy import LoopConfig
from planner.survey import (SurveyConfig, build_legs, cell_grid, component_mask, grid_waypoints,
                            order_tour, place_stops, plan_order, run_survey, sensor_coverage)

runner = CliRunner()

EMPTY = {"vessel": {"kind": "straight", "radius": 20, "length": 60}}
CROWDED = {"vessel": {"kind": "straight", "radius": 12, "length": 50},
           "rbc": {"volume_fraction": 0.05, "seed": 2}}


def _world(blocks):
    spec = parse_scene(blocks)
    return spec, World.from_scene(spec)


@pytest.fixture(scope="module")
def empty_survey():
    spec, world = _world(EMPTY)
    planner = GlobalPlanner.build(world, 1.0, upper=False)
    return spec, world, planner, run_survey(world, spec, "greedy", seed=1, planner=planner)


def _brute_force(lattice, r, p, half):
    """Nodes inside the oriented cube of frame (r, p), by testing every node."""
    e1, e2 = local_frame(np.asarray(p, float))
    d = lattice.positions(np.arange(lattice.nodes)) - r
    return ((np.abs(d @ p) <= half) & (np.abs(d @ e1) <= half) & (np.abs(d @ e2) <= half))


# --- the tour ---------------------------------------------------------------------------------


def test_tour_visits_every_waypoint_it_chose(empty_survey):
    spec, world, planner, r = empty_survey
    assert len(r.waypoints) >= 4
    assert r.visited == len(r.waypoints)
    assert np.all(r.visit_step >= 0) and np.all(r.visit_step <= r.steps)
    # The robot did come within the visit radius of each waypoint, at the recorded step.
    pos = r.record.arrays()["position"]
    d = np.linalg.norm(pos[r.visit_step] - r.waypoints, axis=1)
    assert np.all(d <= r.config.visit_radius + 1e-9)
    assert r.coverage >= 0.99
    assert r.time <= 1.5 * r.lower_bound_time
    assert r.lower_bound_time == pytest.approx(r.tour_length / spec.robot.v_sp)
    # The tour's legs end at the waypoints, in order.
    assert np.allclose(r.tour_path[-1], r.waypoints[-1])


@pytest.mark.parametrize("s", [27.5, 12.0])  # 12 a: slivers at the round wall get dropped
def test_waypoints_keep_the_grid_promise(empty_survey, s):
    # grid_waypoints: the fewest cells of side <= s tile the box; one waypoint per kept cell,
    # its node nearest the cell's centroid; every node shares its cell with a waypoint (then
    # within one side of it along each axis) or lies within the cover radius of one.
    _, world, planner, _ = empty_survey
    lat = planner.lattice
    cover = 13.75 - 3.0
    wp = grid_waypoints(lat, np.ones(lat.nodes, dtype=bool), s, cover)
    pos = lat.positions(wp)
    assert world.feasible(pos).all()
    nodes = lat.positions(np.arange(lat.nodes))
    lo, hi = nodes.min(axis=0), nodes.max(axis=0)
    n = cell_grid(hi - lo, s)
    side = (hi - lo) / n
    assert np.all(side <= s) and np.all((n == 1) | ((hi - lo) / np.maximum(n - 1, 1) > s))

    def cell_of(p):
        ijk = np.minimum(np.floor((p - lo) / side).astype(np.int64), n - 1)
        return np.ravel_multi_index(ijk.T, tuple(n))

    node_cell, wp_cell = cell_of(nodes), cell_of(pos)
    assert len(set(wp_cell)) == len(wp)
    for c, w in zip(wp_cell, pos):
        inside = nodes[node_cell == c]
        centroid = inside.mean(axis=0)
        assert np.linalg.norm(w - centroid) == pytest.approx(
            np.linalg.norm(inside - centroid, axis=1).min())
    owner = {c: k for k, c in enumerate(wp_cell)}
    kept = np.isin(node_cell, wp_cell)
    mine = pos[[owner[c] for c in node_cell[kept]]]
    assert np.all(np.abs(nodes[kept] - mine) <= side + 1e-9)
    rest = nodes[~kept]
    if s == 12.0:
        assert len(np.unique(node_cell)) > len(wp) and len(rest)  # the drop rule did act
    d = np.linalg.norm(rest[:, None, :] - pos[None], axis=-1).min(axis=1) if len(rest) else []
    assert np.all(np.asarray(d) <= cover)


def test_only_the_tours_legs_are_walked(empty_survey, monkeypatch):
    import planner.global_planner.shortest_path as shortest_path

    spec, world, planner, _ = empty_survey
    lat, cfg = planner.lattice, SurveyConfig()
    start = planner.snap(spec.start, "start")
    stops = place_stops(lat, component_mask(lat, start.node), start.node, cfg, world.vessel)
    walked = []
    walk = shortest_path.walk_predecessors
    monkeypatch.setattr(shortest_path, "walk_predecessors",
                        lambda pred, node: walked.append(int(node)) or walk(pred, node))
    order, searched = plan_order(lat, stops, "tour", cfg.search_limit)
    assert walked == [] and len(stops) >= 5  # the distance matrix walks no path
    legs = build_legs(planner, stops, order, searched, cfg.search_limit, cfg.loop.lookahead,
                      start)
    assert walked == stops[order[1:]].tolist()  # one walk per leg, K - 1 of the K (K - 1) pairs
    assert legs.nodes.tolist() == walked
    for a, b, path in zip(stops[order[:-1]], stops[order[1:]], legs.lattice_paths):
        assert path[0] == a and path[-1] == b
    # Each leg is the shortest path the matrix measured.
    measured = searched[order[:-1], order[1:]]
    assert np.all(np.isfinite(measured))
    assert np.allclose(legs.lattice_lengths, measured)
    # Smoothing only shortens a leg (the first may begin off the lattice, at the start).
    assert np.all(legs.lengths[1:] <= measured[1:] + 1e-9)
    assert legs.lengths[0] <= measured[0] + start.distance + 1e-9


def test_the_survey_flies_the_loops_knobs_with_its_own_budget_and_radius():
    cfg = SurveyConfig(max_steps=77, visit_radius=4.0,
                       loop=LoopConfig(lookahead=9.0, stall_steps=5, stray_distance=7.0))
    loop = cfg.flight_loop()
    assert (loop.max_steps, loop.success_radius) == (77, 4.0)
    assert (loop.lookahead, loop.stall_steps, loop.stray_distance) == (9.0, 5, 7.0)
    assert SurveyConfig().flight_loop().lookahead == LoopConfig().lookahead
    with pytest.raises(LoopConfigError, match="lookahead: must be > 0"):
        SurveyConfig(loop=LoopConfig(lookahead=0.0))  # the loop checks its own knobs


def test_order_tour_finds_the_short_way_along_a_line():
    rng = np.random.default_rng(0)
    x = np.concatenate([[0.0], rng.permutation(np.arange(1.0, 12.0))])
    D = np.abs(x[:, None] - x[None])
    tour = order_tour(D)
    assert tour[0] == 0 and sorted(tour) == list(range(12))
    assert D[tour[:-1], tour[1:]].sum() == pytest.approx(11.0)


def test_order_tour_untangles_a_nearest_neighbour_detour():
    # Points on a 4 × 4 grid: the tour may not be worse than a snake (15 unit steps).
    g = np.stack(np.meshgrid(np.arange(4.0), np.arange(4.0), indexing="ij"), -1).reshape(-1, 2)
    D = np.linalg.norm(g[:, None] - g[None], axis=-1)
    tour = order_tour(D)
    assert D[tour[:-1], tour[1:]].sum() <= 15.0 + 1e-9


def test_helix_pattern_flies_its_waypoints():
    spec, world = _world({"vessel": {"kind": "straight", "radius": 12, "length": 40}})
    r = run_survey(world, spec, "greedy", seed=0, config=SurveyConfig(pattern="helix"))
    assert r.pattern == "helix" and r.visited == len(r.waypoints) >= 5
    rho = np.hypot(r.waypoints[:, 0], r.waypoints[:, 1])
    assert np.all(rho < 11.0) and np.ptp(np.arctan2(r.waypoints[:, 1], r.waypoints[:, 0])) > 3


# --- coverage ---------------------------------------------------------------------------------


def test_a_robot_that_never_moves_covers_only_its_own_cube():
    spec, world = _world(EMPTY)
    planner = GlobalPlanner.build(world, 1.0)
    r = run_survey(world, spec, "greedy", seed=3, planner=planner,
                   config=SurveyConfig(max_steps=0))
    assert r.steps == 0 and len(r.record.t) == 1
    rec = r.record.arrays()
    cube = _brute_force(planner.lattice, rec["position"][0], rec["orientation"][0], 13.75)
    assert r.covered_nodes == cube.sum() > 0
    assert r.coverage == pytest.approx(cube.sum() / planner.lattice.nodes)


def test_coverage_kernel_matches_the_oriented_cube_test():
    _, world = _world(EMPTY)
    lat = GlobalPlanner.build(world, 1.0).lattice
    rng = np.random.default_rng(7)
    for _ in range(6):
        r = np.array([0, 0, 30.0]) + rng.uniform(-8, 8, 3)
        p = rng.standard_normal(3)
        p /= np.linalg.norm(p)
        seen, new = sensor_coverage(lat, r[None], p[None], 13.75)
        want = _brute_force(lat, r, p, 13.75)
        assert np.array_equal(seen, want) and new[0] == want.sum()
    # The frame singular at p = ±z and repeated frames (nothing new the second time).
    r = np.array([0.0, 0.0, 30.0])
    seen, new = sensor_coverage(lat, np.stack([r, r]), np.array([[0, 0, 1.0], [0, 0, 1.0]]))
    assert np.array_equal(seen, _brute_force(lat, r, np.array([0, 0, 1.0]), 13.75))
    assert new[1] == 0


def test_a_hand_built_trajectory_has_hand_computable_coverage():
    # R 10: the cube's 27.5 a side spans the section, so a frame facing +x sees exactly the
    # slices |z - z0| <= 13.75: 27 of the 99 node slices z = 1..99 at z0 = 20, and 27 at 60.
    _, world = _world({"vessel": {"kind": "straight", "radius": 10, "length": 100}})
    lat = GlobalPlanner.build(world, 1.0).lattice
    pos = np.array([[0, 0, 20.0], [0, 0, 60.0]])
    seen, new = sensor_coverage(lat, pos, np.array([[1.0, 0, 0], [1.0, 0, 0]]))
    assert seen.sum() / lat.nodes == pytest.approx(54 / 99)
    assert new[0] == new[1] == lat.nodes * 27 // 99


def test_survey_coverage_comes_from_the_frames_it_took(empty_survey):
    _, _, planner, r = empty_survey
    rec = r.record.arrays()
    seen, _ = sensor_coverage(planner.lattice, rec["position"], rec["orientation"])
    assert seen.sum() == r.covered_nodes
    curve = r.coverage_curve
    assert len(curve) == r.steps + 1 and np.all(np.diff(curve) >= 0)
    assert curve[-1] == pytest.approx(r.coverage)
    # Dropping the second half of the frames cannot see more.
    half, _ = sensor_coverage(planner.lattice, rec["position"][: r.steps // 2],
                              rec["orientation"][: r.steps // 2])
    assert half.sum() < seen.sum()


def test_proxy_keeps_line_of_sight_around_an_obstacle():
    path = np.array([[0, 0, 0], [0, 8, 0], [30, 8, 0.0]])

    def clear(points):  # a wall x ∈ [4, 6], y ∈ [-5, 6]
        x, y = points[:, 0], points[:, 1]
        return ~((x >= 4) & (x <= 6) & (y >= -5) & (y <= 6))

    r = np.zeros(3)
    plain = ProxyWaypoints(path, 12.0)
    assert np.allclose(plain.update(r), [9, 8, 0])  # docs/method.md §6: first point >= ℓ away
    sighted = ProxyWaypoints(path, 12.0, clear=clear)
    assert np.allclose(sighted.update(r), [5, 8, 0])  # farthest one in a straight line
    assert sighted.proxy_index == plain.proxy_index  # the ℓ-proxy itself still advances


# --- the command ------------------------------------------------------------------------------


@pytest.fixture()
def scene_file(tmp_path):
    def write(data, name="scene.yaml"):
        p = tmp_path / name
        p.write_text(yaml.safe_dump(data))
        return str(p)
    return write


def test_cli_contract_and_outputs_round_trip(scene_file, tmp_path):
    from PIL import Image
    import trimesh

    out = tmp_path / "survey"
    res = runner.invoke(app, ["survey", "--vessel", scene_file(CROWDED), "--seed", "2",
                              "--controller", "greedy", "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    r = json.loads(res.stdout)
    for key in ("coverage", "waypoints", "visited", "steps", "time", "lower_bound_time"):
        assert key in r
    assert 0.9 <= r["coverage"] <= 1.0 and r["visited"] == r["waypoints"]
    assert r["time"] == pytest.approx(r["steps"] * 0.02)
    rows = list(csv.DictReader(open(out / "trajectory.csv")))
    assert len(rows) == r["steps"] + 1 and int(rows[-1]["step"]) == r["steps"]
    assert float(rows[-1]["coverage"]) == pytest.approx(r["coverage"])
    wps = list(csv.DictReader(open(out / "waypoints.csv")))
    assert len(wps) == r["waypoints"] and all(w["visited"] == "1" for w in wps)
    assert sum(float(w["leg_length"]) for w in wps) == pytest.approx(r["tour_length"])
    saved = json.loads((out / "summary.json").read_text())
    assert {k: saved[k] for k in r} == r
    scene = trimesh.load(out / "scene.glb")
    assert {"vessel", "cells", "tour", "waypoints", "trajectory"} <= set(scene.geometry)
    width, height = Image.open(out / "survey.png").size
    assert 1200 <= width <= 1900 and height >= 700


def test_same_seed_same_json(scene_file):
    path = scene_file(CROWDED)
    a, b = (runner.invoke(app, ["survey", "--vessel", path, "--max-steps", "40", "--json"])
            for _ in range(2))
    assert a.exit_code == b.exit_code == 0
    assert json.loads(a.stdout) == json.loads(b.stdout)


def test_movie(scene_file, tmp_path):
    from PIL import Image

    out = tmp_path / "m"
    res = runner.invoke(app, ["survey", "--vessel", scene_file(EMPTY), "--max-steps", "12",
                              "--out", str(out), "--movie", "--json"])
    assert res.exit_code == 0, res.output
    assert Image.open(out / "movie.gif").n_frames > 5


@pytest.mark.parametrize("args, words", [
    (["--pattern", "spiral"], "--pattern"),
    (["--max-steps", "-1"], "--max-steps"),
    (["--waypoint-spacing", "0"], "--waypoint-spacing"),
    (["--visit-radius", "20"], "visit-radius"),
    (["--controller", "smart"], "--controller"),
    (["--controller", "policy", "--model", "/nonexistent/policy.safetensors"], "no such model"),
    (["--start", "0,0"], "--start"),
])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(scene_file, tmp_path, args, words):
    out = tmp_path / "never"
    res = runner.invoke(app, ["survey", "--vessel", scene_file(EMPTY), "--out", str(out),
                              *args])
    assert res.exit_code == 2, res.output
    assert words in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert "Traceback" not in res.output and not out.exists()


def test_unwritable_out_and_free_space_exit_2(scene_file, tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    res = runner.invoke(app, ["survey", "--vessel", scene_file(EMPTY), "--out",
                              str(blocker / "sub")])
    assert res.exit_code == 2 and "--out" in res.stderr
    res = runner.invoke(app, ["survey", "--vessel", scene_file({"vessel": {"kind": "free"}})])
    assert res.exit_code == 2 and "free space" in res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt", "scene.yaml"]


def test_policy_controller_flies_with_a_policy_file(scene_file, tmp_path):
    import torch

    from planner.local.networks import Actor
    from planner.local.policy_io import Policy, save_policy

    torch.manual_seed(0)
    model = tmp_path / "untrained.safetensors"
    save_policy(model, Policy(Actor().eval(), 2.5, 100.0, 100.0, 1.0))
    res = runner.invoke(app, ["survey", "--vessel", scene_file(CROWDED), "--controller",
                              "policy", "--model", str(model), "--max-steps", "8", "--json"])
    assert res.exit_code == 0, res.output
    r = json.loads(res.stdout)
    assert r["controller"] == "policy" and r["steps"] == 8 and 0 < r["coverage"] < 1


def test_limited_guide_search_is_reused_and_falls_back_to_a_full_one():
    spec, world = _world(CROWDED)
    planner = GlobalPlanner.build(world, 1.0)
    target = planner.snap((0.0, 0.0, 45.0), "target")
    f10 = planner.guide_field(target.node, limit=10.0)
    assert f10.limit == 10.0 and planner.guide_field(target.node, limit=5.0) is f10
    assert planner.guide_field(target.node, limit=20.0).limit == 20.0
    far = np.array([0.0, 0.0, 3.0])
    path = planner.guide_path(far, target, limit=5.0)  # 42 a away: beyond the search
    assert np.allclose(path[0], far) and np.allclose(path[-1], target.point)
    assert planner.guide_field(target.node).limit is None  # the full field now cached
