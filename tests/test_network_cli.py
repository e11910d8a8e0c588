"""Branching vessels end to end: plans that choose the branch, the pictures' and export's lumen,
the `network` suite, and the pieces of the global and local layers that used to assume a
vessel along z (visibility bounds, default heading, the helix survey)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from microbot.main import app
from planner.config import VesselSpec, load_scene, parse_scene
from planner.evaluation.suites import SUITES
from planner.geometry.mesh import vessel_mesh
from planner.geometry.vessel import Vessel
from planner.geometry.world import World
from planner.global_planner.visibility import Visibility

runner = CliRunner()

#: 1 a inside the two branch ends of data/bifurcation.yaml (node order: +x, then -x).
BRANCH_TARGETS = {"+x": "39.70591415086839,0,279.0442209903223",
                  "-x": "-39.70591415086839,0,279.0442209903223"}


def plan(*args: str) -> dict:
    res = runner.invoke(app, ["plan", *args, "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["policy", "greedy"])
@pytest.mark.parametrize("branch", sorted(BRANCH_TARGETS))
def test_plan_reaches_each_branch_of_the_bifurcation(controller, branch):
    out = plan("--vessel", "bifurcation", "--target", BRANCH_TARGETS[branch],
               "--controller", controller, "--seed", "0")
    assert out["reached"], out
    # The path goes up the trunk and into the asked branch: its length is the branch's, not
    # the straight line's through the wall.
    assert 280 < out["path_length"] < 300 and out["time_ratio"] < 1.6


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["policy", "greedy"])
def test_plan_reaches_the_first_leaf_of_the_default_tree(controller):
    out = plan("--vessel", "tree", "--controller", controller, "--seed", "0")
    assert out["reached"], out


def test_the_network_suite_flies_root_to_every_leaf():
    cases = list(SUITES["network"].cases(1))
    names = [c.config for c in cases]
    assert names == ["bifurcation-end1", "bifurcation-end2"] + [f"tree-end{k}" for k in range(1, 9)]
    for case in cases:
        assert case.max_steps == 800 and case.scene.rbc.volume_fraction == 0.10
        world = World.build(case.scene.vessel)
        assert world.feasible(np.array([case.scene.start, case.scene.target])).all()
    # Every leaf's target is 1 a inside a different open end.
    tree = [c.scene.target for c in cases if c.config.startswith("tree")]
    assert len({tuple(np.round(t, 6)) for t in tree}) == 8


def test_the_lumen_mesh_is_one_closed_surface_of_the_vessel_volume():
    vessel = Vessel(load_scene("bifurcation").vessel)
    mesh = vessel_mesh(vessel)
    assert mesh.is_watertight
    # A polygonal tube of 12 sides per half-turn sits a little inside the true lumen.
    assert 0.97 * vessel.volume < mesh.volume <= vessel.volume


def test_scene_export_writes_the_branching_lumen(tmp_path):
    path = tmp_path / "bif.glb"
    res = runner.invoke(app, ["scene", "--vessel", "bifurcation", "--export", str(path), "--json"])
    assert res.exit_code == 0, res.output
    import trimesh

    scene = trimesh.load(path)
    assert {"vessel", "cells"} <= set(scene.geometry)
    lo, hi = scene.geometry["vessel"].bounds
    assert lo[0] < -50 and hi[0] > 50 and hi[2] > 280  # both branches are there


def test_one_edge_network_visibility_bound_is_the_straight_vessels(rng):
    straight = World.build(VesselSpec("straight", radius=12.0, length=60.0))
    network = World.build(parse_scene({"vessel": {
        "kind": "network", "nodes": [[0, 0, 0, 12], [0, 0, 60, 12]], "edges": [[0, 1]]}}).vessel)
    pts = np.column_stack([rng.uniform(-13, 13, 20_000), rng.uniform(-13, 13, 20_000),
                           rng.uniform(-2, 62, 20_000)])
    a = Visibility(straight).clearance(pts)
    b = Visibility(network).clearance(pts)
    inside = a > -1.0  # beyond the wall the two bounds are both negative, by other formulas
    np.testing.assert_allclose(b[inside], a[inside], atol=1e-12)
    assert ((a < 0) == (b < 0)).all()


def test_network_visibility_never_crosses_the_wall():
    world = World.build(load_scene("bifurcation").vessel)
    vis = Visibility(world)
    branch_a = np.array([30.0, 0.0, 255.0])
    branch_b = np.array([-30.0, 0.0, 255.0])
    trunk = np.array([0.0, 0.0, 60.0])
    assert vis.visible(trunk, branch_a) and vis.visible(trunk, branch_b)
    assert not vis.visible(branch_a, branch_b)  # the crotch between the branches is wall


def test_default_heading_follows_the_branch():
    vessel = Vessel(load_scene("bifurcation").vessel)
    u = np.array(vessel.default_heading((-30.0, 0.0, 255.0)))
    np.testing.assert_allclose(u, np.array([-40.0, 0.0, 130.0]) / np.hypot(40, 130), atol=1e-12)
    assert vessel.default_heading((0.0, 0.0, 10.0)) == (0.0, 0.0, 1.0)
    assert Vessel(VesselSpec("free")).default_heading((0, 0, 0)) == (1.0, 0.0, 0.0)


def test_helix_survey_needs_an_axis():
    res = runner.invoke(app, ["survey", "--vessel", "bifurcation", "--pattern", "helix", "--json"])
    assert res.exit_code == 2 and "no single axis" in res.stderr and res.stdout == ""


@pytest.mark.parametrize("content, message", [
    ("", "empty"),
    ("solid junk\nfacet normal 0 0\n", "vessel.file"),
])
def test_a_broken_mesh_exits_2_with_one_line(tmp_path, content, message):
    (tmp_path / "bad.stl").write_text(content)
    (tmp_path / "scene.yaml").write_text("vessel: {kind: mesh, file: bad.stl}\n")
    res = runner.invoke(app, ["plan", "--vessel", str(tmp_path / "scene.yaml"), "--json"])
    assert res.exit_code == 2 and res.stdout == ""
    assert len(res.stderr.strip().splitlines()) == 1 and message in res.stderr


def test_a_mesh_with_one_open_end_takes_its_centreline_ends(tmp_path):
    import trimesh

    box = trimesh.creation.box(extents=(20, 20, 60))
    corner = np.flatnonzero((box.faces == 0).any(axis=1))  # the faces at one corner: one hole
    keep = np.setdiff1d(np.arange(len(box.faces)), corner)
    trimesh.Trimesh(box.vertices, box.faces[keep], process=False).export(tmp_path / "open.stl")
    (tmp_path / "scene.yaml").write_text("vessel: {kind: mesh, file: open.stl}\n")
    res = runner.invoke(app, ["scene", "--vessel", str(tmp_path / "scene.yaml"), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)  # the box's skeleton runs along its long axis, z
    assert abs(out["target"][2] - out["start"][2]) > 30
    (tmp_path / "scene.yaml").write_text("vessel: {kind: mesh, file: open.stl}\n"
                                         "start: [0, 0, -20]\ntarget: [0, 0, 20]\n")
    res = runner.invoke(app, ["scene", "--vessel", str(tmp_path / "scene.yaml"), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["kind"] == "mesh" and out["start"] == [0.0, 0.0, -20.0]
