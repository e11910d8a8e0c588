"""Scene files: defaults, round trips and errors that name the key."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from planner.config import (FLOW_KINDS, VESSEL_KEYS, VESSEL_KINDS, FlowKind, FlowSpec, RbcSpec,
                            RobotSpec, SceneSpec, VesselKind, VesselSpec, load_scene, parse_scene)
from planner.errors import SceneError


def test_defaults_fill_in():
    s = parse_scene({"vessel": {"kind": "curved"}})
    assert s.vessel.r1 == 15 and s.vessel.r_avg == 25 and s.vessel.length == 500
    assert s.robot == RobotSpec()
    assert s.robot.w_max == 100
    assert s.rbc.volume_fraction == 0
    assert s.flow.kind == "none"
    assert s.start == (0.0, 15 * math.cos(0.05), 1.0)
    assert s.target[2] == 499.0


def test_round_trip(tmp_path):
    s = load_scene("data/curved.yaml")
    path = tmp_path / "again.yaml"
    path.write_text(yaml.safe_dump(s.as_yaml()))
    assert load_scene(path) == s


def test_yaml_defaults_are_the_spec_defaults():
    # Empty blocks and blocks that spell out every default both give the dataclass defaults:
    # the YAML model is generated from the dataclasses, so the two cannot drift apart.
    empty = parse_scene({"vessel": {"kind": "straight"}, "rbc": {}, "flow": {}, "robot": {}})
    assert (empty.rbc, empty.flow, empty.robot) == (RbcSpec(), FlowSpec(), RobotSpec())
    spec = VesselSpec("straight")
    assert (empty.vessel.radius, empty.vessel.length) == (spec.radius, spec.length)
    robot = {**vars(RobotSpec()), "tracking": RobotSpec().tracking.as_yaml()}
    full = parse_scene({"vessel": {"kind": "straight"}, "robot": robot,
                        "rbc": {"volume_fraction": 0.0, "scale": [1.5, 2.0], "seed": 0}})
    assert full.robot == RobotSpec() and full.rbc == RbcSpec()


def test_default_endpoints_follow_the_vessel():
    s = SceneSpec(VesselSpec("straight", radius=10, length=80))
    assert s.start == (0.0, 0.0, 1.0) and s.target == (0.0, 0.0, 79.0)
    assert SceneSpec(VesselSpec("free")).start == (0.0, 0.0, 0.0)
    assert SceneSpec(VesselSpec("free"), start=(1.0, 2.0, 3.0)).start == (1.0, 2.0, 3.0)


def test_kinds_are_one_enumeration():
    assert VESSEL_KINDS == ("free", "straight", "curved", "network", "tree", "mesh", "volume") \
        == tuple(VESSEL_KEYS)
    assert FLOW_KINDS == ("none", "uniform", "poiseuille")
    assert str(VesselKind.CURVED) == f"{VesselKind.CURVED}" == "curved" == VesselKind.CURVED
    assert f"{FlowKind.UNIFORM}" == "uniform"
    with pytest.raises(SceneError) as info:
        parse_scene({"vessel": {"kind": "bent"}}, source="s.yaml")
    assert all(f"'{kind}'" in str(info.value) for kind in VESSEL_KINDS)
    with pytest.raises(SceneError) as info:
        parse_scene({"vessel": {"kind": "free"}, "flow": {"kind": "swirl"}}, source="s.yaml")
    assert all(f"'{kind}'" in str(info.value) for kind in FLOW_KINDS)


def test_v_sp_zero_and_noise_off_are_valid():
    s = parse_scene({"vessel": {"kind": "free"}, "robot": {"v_sp": 0, "noise": False}})
    assert s.robot.v_sp == 0 and s.robot.noise is False


BAD = [
    ({"vessel": {"kind": "straight", "radius": -3}}, "vessel.radius"),
    ({"vessel": {"kind": "straight", "radius": 0}}, "vessel.radius"),
    ({"vessel": {"kind": "straight", "radius": "5"}}, "vessel.radius"),
    ({"vessel": {"kind": "straight", "radius": True}}, "vessel.radius"),
    ({"vessel": {"kind": "straight", "radus": 5}}, "vessel.radus"),
    ({"vessel": {"kind": "curved", "radius": 5}}, "vessel.radius"),
    ({"vessel": {"kind": "tube"}}, "vessel.kind"),
    ({"vessel": {"kind": "curved", "r0": 30}}, "vessel.r0"),
    ({"vessel": {"kind": "straight", "length": -1}}, "vessel.length"),
    ({"vessel": {"kind": "straight"}, "rbc": {"volume_fraction": 1.5}}, "rbc.volume_fraction"),
    ({"vessel": {"kind": "straight"}, "rbc": {"volume_fraction": -0.1}}, "rbc.volume_fraction"),
    ({"vessel": {"kind": "straight"}, "rbc": {"scale": [2, 1]}}, "rbc.scale"),
    ({"vessel": {"kind": "straight"}, "rbc": {"scale": 2}}, "rbc.scale"),
    ({"vessel": {"kind": "straight"}, "rbc": {"seed": 1.5}}, "rbc.seed"),
    ({"vessel": {"kind": "free"}, "rbc": {"volume_fraction": 0.1}}, "rbc.volume_fraction"),
    ({"vessel": {"kind": "straight"}, "flow": {"kind": "uniform"}}, "flow.velocity"),
    ({"vessel": {"kind": "straight"}, "flow": {"kind": "uniform", "velocity": [1, 2]}},
     "flow.velocity"),
    ({"vessel": {"kind": "straight"}, "flow": {"kind": "none", "velocity": [1, 2, 3]}},
     "flow.velocity"),
    ({"vessel": {"kind": "free"}, "flow": {"kind": "poiseuille", "max_speed": 5}}, "flow.kind"),
    ({"vessel": {"kind": "straight"}, "flow": {"kind": "poiseuille"}}, "flow.max_speed"),
    ({"vessel": {"kind": "straight"}, "robot": {"r_vw": 0}}, "robot.r_vw"),
    ({"vessel": {"kind": "straight"}, "robot": {"v_sp": -1}}, "robot.v_sp"),
    ({"vessel": {"kind": "straight"}, "robot": {"d_t": -1}}, "robot.d_t"),
    ({"vessel": {"kind": "straight"}, "robot": {"substeps": 0}}, "robot.substeps"),
    ({"vessel": {"kind": "straight"}, "robot": {"substeps": 2.5}}, "robot.substeps"),
    ({"vessel": {"kind": "straight"}, "robot": {"control_dt": 0}}, "robot.control_dt"),
    ({"vessel": {"kind": "straight"}, "robot": {"noise": "yes"}}, "robot.noise"),
    ({"vessel": {"kind": "straight"}, "robot": {"speed": 3}}, "robot.speed"),
    ({"vessel": {"kind": "straight"}, "start": [0, 0]}, "start"),
    ({"vessel": {"kind": "straight"}, "target": [0, 0, float("nan")]}, "target"),
    ({"vessel": {"kind": "straight"}, "colour": "red"}, "colour"),
    ({"rbc": {}}, "vessel"),
    ({"vessel": "straight"}, "vessel"),
]


@pytest.mark.parametrize("data,key", BAD, ids=[k for _, k in BAD])
def test_errors_name_the_key(data, key):
    with pytest.raises(SceneError) as info:
        parse_scene(data, source="s.yaml")
    message = str(info.value)
    assert message.startswith(f"s.yaml: {key}"), message
    assert "\n" not in message


@pytest.mark.parametrize("text,words", [
    ("", "empty"),
    ("vessel: [unclosed", "not valid YAML"),
    ("- just\n- a list\n", "mapping"),
])
def test_file_level_errors(tmp_path, text, words):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(SceneError, match=words):
        load_scene(path)


def test_missing_file(tmp_path):
    with pytest.raises(SceneError, match="no such scene file"):
        load_scene(tmp_path / "nope.yaml")


# --- network, tree and mesh vessels -----------------------------------------------------------

NET = {"kind": "network",
       "nodes": [[0, 0, 0, 20], [0, 0, 150, 20], [40, 0, 280, 16], [-40, 0, 280, 16]],
       "edges": [[0, 1], [1, 2, 16, 16], [1, 3, 16, 16]]}


def _net(**changes):
    return {"vessel": {**NET, **changes}}


def test_network_and_tree_round_trip(tmp_path):
    for data in (_net(), {"vessel": {"kind": "tree", "generations": 4, "angle": 28.5,
                                     "seed": 3}, "flow": {"kind": "poiseuille", "max_speed": 9}}):
        s = parse_scene(data)
        assert parse_scene(s.as_yaml()) == s
        path = tmp_path / "again.yaml"
        path.write_text(yaml.safe_dump(s.as_yaml()))
        assert load_scene(path) == s
    text = yaml.safe_dump(parse_scene(_net()).as_yaml())
    assert "- 1\n    - 2\n    - 16.0" in text  # indices stay whole numbers


def test_network_keys_and_defaults():
    s = parse_scene(_net())
    assert s.vessel.edges == ((0, 1), (1, 2, 16.0, 16.0), (1, 3, 16.0, 16.0))
    assert s.start == (0.0, 0.0, 1.000000001)
    along = np.array([40.0, 0, 130]) / math.hypot(40, 130)
    assert np.allclose(s.target, np.array([40, 0, 280]) - (1 + 1e-9) * along, atol=1e-12)
    tree = parse_scene({"vessel": {"kind": "tree"}}).vessel
    assert (tree.generations, tree.root_radius, tree.root_length, tree.length_ratio,
            tree.angle, tree.seed) == (3, 25.0, 150.0, 0.8, 35.0, 0)
    assert VESSEL_KEYS["network"] == ("nodes", "edges", "file", "scale")
    assert VESSEL_KEYS["mesh"] == ("file", "scale")


BAD_NETWORKS = [
    (_net(edges=[[0, 1], [1, 7]]), "vessel.edges[1]", "node 7 does not exist"),
    (_net(edges=[[0, 1], [1, 1]]), "vessel.edges[1]", "zero-length"),
    (_net(nodes=[[0, 0, 0, 20], [0, 0, 0, 20], [4, 0, 9, 5], [-4, 0, 9, 5]]), "vessel.edges[0]",
     "same place"),
    (_net(nodes=[[0, 0, 0, 20], [0, 0, 150, -2], [40, 0, 280, 16], [-40, 0, 280, 16]]),
     "vessel.nodes[1]", "radius must be > 0"),
    (_net(edges=[[0, 1], [1, 2, 16, 0], [1, 3]]), "vessel.edges[1]", "radii must be > 0"),
    (_net(edges=[[0, 1], [1, 2, 16, 0.5], [1, 3]]), "vessel.edges[1]", "clearance"),
    (_net(edges=[[0, 1], [2, 3]]), "vessel.edges", "disconnected"),
    (_net(edges=[[0, 1], [1, 2], [2, 0], [1, 3], [3, 2]]), "vessel.edges",
     "at least two open ends"),
    (_net(edges=[[0, 1], [1, 2], [2, 1], [1, 3]]), "vessel.edges[2]", "repeats"),
    (_net(nodes=[[0, 0, 0, 20], [0, 0, 10, 2], [40, 0, 280, 16], [-40, 0, 280, 16]]),
     "vessel.edges[0]", "one end sphere would contain the other"),
    (_net(nodes=[[0, 0, 0, 2], [0, 0, 1.5, 2], [40, 0, 280, 16], [-40, 0, 280, 16]],
          edges=[[0, 1], [1, 2, 2, 2], [1, 3, 2, 2]]), "vessel.edges[0]", "only 1.5 a long"),
    (_net(nodes=[[0, 0, 0]]), "vessel.nodes", "at least two"),
    (_net(nodes=[[0, 0, 0, 20], [0, 0, 150], [40, 0, 280, 16], [-40, 0, 280, 16]]),
     "vessel.nodes[1]", "[x, y, z, radius]"),
    (_net(nodes=[[0, 0, 0, 20], [0, "a", 150, 20], [40, 0, 280, 16], [-40, 0, 280, 16]]),
     "vessel.nodes[1]", "number"),
    (_net(nodes=[[0, 0, 0, 20], [0, True, 150, 20], [40, 0, 280, 16], [-40, 0, 280, 16]]),
     "vessel.nodes[1]", "number"),
    (_net(nodes=[[0, 0, 0, 20], [0, 1e300, 150, 20], [40, 0, 280, 16], [-40, 0, 280, 16]]),
     "vessel.nodes[1]", "within"),
    (_net(edges=[[0, 1.5]]), "vessel.edges[0]", "whole number"),
    (_net(edges=[[0, 1, 3]]), "vessel.edges[0]", "[i, j, r_i, r_j]"),
    (_net(edges=[]), "vessel.edges", "expected a list"),
    (_net(edges="0-1"), "vessel.edges", "expected a list"),
    ({"vessel": {"kind": "network", "nodes": NET["nodes"]}}, "vessel.edges", "needs edges"),
    ({"vessel": {"kind": "network", "edges": NET["edges"]}}, "vessel.nodes", "needs nodes"),
    (_net(radius=5), "vessel.radius", "not a key of a network vessel"),
    ({"vessel": {"kind": "tree", "nodes": NET["nodes"]}}, "vessel.nodes", "not a key"),
    ({"vessel": {"kind": "tree", "generations": 17}}, "vessel.generations", "0..16"),
    ({"vessel": {"kind": "tree", "generations": -1}}, "vessel.generations", "0..16"),
    ({"vessel": {"kind": "tree", "generations": 2.5}}, "vessel.generations", "whole number"),
    ({"vessel": {"kind": "tree", "root_radius": 0}}, "vessel.root_radius", "> 0"),
    ({"vessel": {"kind": "tree", "root_radius": 0.9}}, "vessel.root_radius", "clearance"),
    ({"vessel": {"kind": "tree", "root_length": 2}}, "vessel.root_length", "exceed"),
    ({"vessel": {"kind": "tree", "length_ratio": 0}}, "vessel.length_ratio", "(0, 2]"),
    ({"vessel": {"kind": "tree", "length_ratio": 0.1}}, "vessel.length_ratio",
     "junction sphere"),
    ({"vessel": {"kind": "tree", "angle": 90}}, "vessel.angle", "between 0 and 90"),
    ({"vessel": {"kind": "tree", "angle": 0}}, "vessel.angle", "between 0 and 90"),
    ({"vessel": {"kind": "tree", "seed": -1}}, "vessel.seed", ">= 0"),
    ({"vessel": {"kind": "mesh"}}, "vessel.file", "needs file"),
    ({"vessel": {"kind": "mesh", "file": ""}}, "vessel.file", "file name"),
    ({"vessel": {"kind": "mesh", "file": "x.stl", "scale": 0}}, "vessel.scale", "> 0"),
    ({"vessel": {"kind": "mesh", "file": "no-such-mesh.stl"}}, "vessel.file", "does not exist"),
    ({"vessel": {"kind": "mesh", "file": "x.stl", "radius": 3}}, "vessel.radius", "not a key"),
]


@pytest.mark.parametrize("data,key,words", BAD_NETWORKS,
                         ids=[f"{k}-{i}" for i, (_, k, _) in enumerate(BAD_NETWORKS)])
def test_network_tree_and_mesh_errors_name_the_key(data, key, words):
    with pytest.raises(SceneError) as info:
        parse_scene(data, source="s.yaml")
    message = str(info.value)
    assert message.startswith(f"s.yaml: {key}:"), message
    assert words in message and "\n" not in message


def _open_tube(path, radius=8.0, height=40.0):
    trimesh = pytest.importorskip("trimesh")
    tube = trimesh.creation.cylinder(radius=radius, height=height, sections=64)
    tube.update_faces(np.abs(tube.face_normals[:, 2]) < 0.5)  # drop the caps: two open ends
    tube.apply_translation([0, 0, height / 2])
    tube.export(path)


def test_mesh_file_is_relative_to_the_scene_and_round_trips(tmp_path):
    (tmp_path / "shapes").mkdir()
    _open_tube(tmp_path / "shapes" / "tube.stl")
    path = tmp_path / "scene.yaml"
    path.write_text("vessel: {kind: mesh, file: shapes/tube.stl, scale: 2.0}\n"
                    "flow: {kind: uniform, velocity: [0, 0, 5]}\n")
    s = load_scene(path)
    assert s.vessel.file == str(tmp_path / "shapes" / "tube.stl") and s.vessel.scale == 2.0
    # Defaults: 1.25 a inside the capped ends (here at z = 0 and z = 80 after scaling).
    assert s.start[2] == pytest.approx(1.25) and s.target[2] == pytest.approx(80 - 1.25)
    assert parse_scene(s.as_yaml()) == s
    again = tmp_path / "elsewhere.yaml"
    again.write_text(yaml.safe_dump(s.as_yaml()))
    assert load_scene(again) == s


def test_a_ball_has_no_default_endpoints(tmp_path):
    # A closed mesh takes its defaults from its centreline graph; a ball's has fewer than two
    # ends.
    trimesh = pytest.importorskip("trimesh")
    trimesh.creation.icosphere(radius=10).export(tmp_path / "ball.stl")
    with pytest.raises(SceneError, match=r"^s\.yaml: start: .*centreline .*give start and target"):
        parse_scene({"vessel": {"kind": "mesh", "file": "ball.stl"}}, source="s.yaml",
                    base=tmp_path)
    s = parse_scene({"vessel": {"kind": "mesh", "file": "ball.stl"}, "start": [0, 0, 0],
                     "target": [0, 0, 5]}, base=tmp_path)
    assert s.start == (0.0, 0.0, 0.0)


# --- moving cells (rbc.motion) ----------------------------------------------------------------


def test_motion_defaults_to_static_and_static_writes_nothing():
    from planner.config.specs import MOTION_KINDS, MotionSpec

    assert MOTION_KINDS == ("static", "flow", "brownian")
    s = load_scene("data/curved.yaml")
    assert s.rbc.motion == MotionSpec() and not s.rbc.motion.moving
    assert (s.rbc.motion.d_t, s.rbc.motion.d_r) == (0.0, 0.0)
    assert "motion" not in s.as_yaml()["rbc"]
    assert "rbc" not in SceneSpec(VesselSpec("free")).as_yaml()
    spelled = parse_scene({"vessel": {"kind": "straight"},
                           "rbc": {"motion": {"kind": "static", "d_t": 0, "d_r": 0}}})
    assert spelled.rbc == RbcSpec() and parse_scene({"vessel": {"kind": "straight"},
                                                     "rbc": {"motion": {}}}).rbc == RbcSpec()


def _moving_scenes(tmp_path):
    cell = {"center": [0, 0, 12], "axis": [0, 0, 1], "scale": 2.0}
    poiseuille = {"kind": "poiseuille", "max_speed": 20}
    uniform = {"kind": "uniform", "velocity": [0, 0, 10]}
    _open_tube(tmp_path / "tube.stl")
    return [
        {"vessel": {"kind": "straight", "radius": 20, "length": 80}, "flow": poiseuille,
         "rbc": {"volume_fraction": 0.05, "motion": {"kind": "flow", "d_r": 0.25}}},
        {"vessel": {"kind": "curved"}, "rbc": {"cells": [cell], "motion": {"kind": "brownian",
                                                                           "d_t": 0.17}}},
        {**_net(), "flow": poiseuille, "rbc": {"volume_fraction": 0.1, "motion": {"kind": "flow"}}},
        {"vessel": {"kind": "tree", "generations": 2},
         "rbc": {"motion": {"kind": "brownian", "d_t": 1, "d_r": 2}}},
        {"vessel": {"kind": "free"}, "flow": uniform,
         "rbc": {"cells": [cell], "motion": {"kind": "flow", "d_t": 0.5}}},
        {"vessel": {"kind": "free"}, "rbc": {"motion": {"kind": "brownian", "d_t": 3}}},
        {"vessel": {"kind": "mesh", "file": "tube.stl"}, "flow": uniform,
         "rbc": {"cells": [cell], "motion": {"kind": "flow", "d_t": 0.1, "d_r": 0.1}}},
    ]


def test_motion_round_trips_in_every_vessel_kind(tmp_path):
    for data in _moving_scenes(tmp_path):
        s = parse_scene(data, base=tmp_path)
        given = data["rbc"]["motion"]
        assert s.rbc.motion.kind == given["kind"] and s.rbc.motion.moving
        assert s.rbc.motion.d_t == given.get("d_t", 0.0)
        assert s.rbc.motion.d_r == given.get("d_r", 0.0)
        assert s.as_yaml()["rbc"]["motion"] == {"kind": given["kind"], "d_t": s.rbc.motion.d_t,
                                                "d_r": s.rbc.motion.d_r}
        assert parse_scene(s.as_yaml()) == s
        path = tmp_path / "again.yaml"
        path.write_text(yaml.safe_dump(s.as_yaml()))
        assert load_scene(path) == s


def test_motion_applies_to_cells_from_a_file(tmp_path):
    (tmp_path / "cells.json").write_text('[{"center": [0, 0, 10], "axis": [1, 0, 0], '
                                         '"scale": 1.5}]')
    s = parse_scene({"vessel": {"kind": "straight"}, "rbc": {"file": "cells.json", "motion": {
        "kind": "brownian", "d_t": 0.2}}}, base=tmp_path)
    assert len(s.rbc.cells) == 1 and s.rbc.motion.kind == "brownian"


BAD_MOTION = [
    ({"kind": "wobble"}, {}, "rbc.motion.kind", "'brownian'"),
    ({"kind": "flow"}, {}, "rbc.motion.kind", "flow needs a flow"),
    ({"kind": "flow"}, {"kind": "none"}, "rbc.motion.kind", "flow needs a flow"),
    ({"kind": "brownian", "d_t": -1}, {}, "rbc.motion.d_t", ">= 0"),
    ({"kind": "flow", "d_r": -0.5}, {"kind": "uniform", "velocity": [0, 0, 1]},
     "rbc.motion.d_r", ">= 0"),
    ({"kind": "brownian", "d_t": "fast"}, {}, "rbc.motion.d_t", "number"),
    ({"kind": "brownian", "d_r": True}, {}, "rbc.motion.d_r", "number"),
    ({"kind": "brownian", "speed": 3}, {}, "rbc.motion.speed", "unknown key"),
    ({"d_t": 1.0}, {}, "rbc.motion.d_t", "static cells do not diffuse"),
    ({"kind": "static", "d_r": 1.0}, {}, "rbc.motion.d_r", "static cells do not diffuse"),
    ("flow", {}, "rbc.motion", "mapping"),
]


@pytest.mark.parametrize("motion,flow,key,words", BAD_MOTION,
                         ids=[f"{k}-{i}" for i, (_, _, k, _) in enumerate(BAD_MOTION)])
def test_motion_errors_name_the_key(motion, flow, key, words):
    for vessel in ({"kind": "straight"}, {"kind": "tree"}):
        data = {"vessel": vessel, "rbc": {"volume_fraction": 0.05, "motion": motion}}
        if flow:
            data["flow"] = flow
        with pytest.raises(SceneError) as info:
            parse_scene(data, source="s.yaml")
        message = str(info.value)
        assert message.startswith(f"s.yaml: {key}:"), message
        assert words in message and "\n" not in message
