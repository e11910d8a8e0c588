"""Scene files: defaults, round trips and errors that name the key."""

from __future__ import annotations

import math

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
    full = parse_scene({"vessel": {"kind": "straight"}, "robot": dict(vars(RobotSpec())),
                        "rbc": {"volume_fraction": 0.0, "scale": [1.5, 2.0], "seed": 0}})
    assert full.robot == RobotSpec() and full.rbc == RbcSpec()


def test_default_endpoints_follow_the_vessel():
    s = SceneSpec(VesselSpec("straight", radius=10, length=80))
    assert s.start == (0.0, 0.0, 1.0) and s.target == (0.0, 0.0, 79.0)
    assert SceneSpec(VesselSpec("free")).start == (0.0, 0.0, 0.0)
    assert SceneSpec(VesselSpec("free"), start=(1.0, 2.0, 3.0)).start == (1.0, 2.0, 3.0)


def test_kinds_are_one_enumeration():
    assert VESSEL_KINDS == ("free", "straight", "curved") == tuple(VESSEL_KEYS)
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
