"""`microbot scene` and `microbot simulate` through the CLI, and the bad-input rule."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from microbot.main import app

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def write(tmp_path, text, name="s.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


SMALL = "vessel: {kind: straight, radius: 12, length: 60}\nrbc: {volume_fraction: 0.1, seed: 2}\n"


def test_scene_json_contract(tmp_path):
    res = invoke("scene", "--vessel", write(tmp_path, SMALL), "--json")
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    for key in ("kind", "vessel_volume", "volume_fraction", "rbc_count", "rbcs"):
        assert key in data
    assert data["kind"] == "straight" and data["rbc_count"] == len(data["rbcs"]) > 0
    assert abs(data["volume_fraction"] - 0.1) <= 0.005
    assert data["vessel_volume"] == pytest.approx(np.pi * 144 * 60)
    cell = data["rbcs"][0]
    assert set(cell) == {"center", "axis", "scale"} and len(cell["center"]) == 3
    assert 1.5 <= cell["scale"] <= 2.0 and np.linalg.norm(cell["axis"]) == pytest.approx(1)


@pytest.mark.parametrize("suffix", [".glb", ".stl", ".ply"])
def test_scene_export_loads_back(tmp_path, suffix):
    out = tmp_path / f"scene{suffix}"
    res = invoke("scene", "--vessel", write(tmp_path, SMALL), "--export", out, "--json")
    assert res.exit_code == 0, res.output
    loaded = trimesh.load(out)
    if suffix == ".glb":
        assert set(loaded.geometry) == {"vessel", "cells"}
        assert len(loaded.geometry["cells"].faces) > 1000
    else:
        assert len(loaded.faces) > 1000


def test_simulate_csv_contract(tmp_path):
    out = tmp_path / "traj.csv"
    res = invoke("simulate", "--vessel", write(tmp_path, SMALL), "--steps", 20, "--robots", 3,
                 "--start", "0,0,30", "--orientation", "0,0,1", "--actions", "0.5,-0.2",
                 "--seed", 4, "--out", out, "--json")
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    with open(out) as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["robot", "step", "t", "x", "y", "z", "px", "py", "pz", "collisions"]
    assert len(rows) == 3 * 21
    first = [r for r in rows if r["step"] == "0"]
    assert all(float(r["z"]) == 30 for r in first)
    last = [r for r in rows if r["step"] == "20"]
    assert float(last[2]["t"]) == pytest.approx(0.4)
    assert np.allclose([float(last[2][k]) for k in "xyz"], data["final"][2]["position"])


def test_simulate_is_reproducible_across_batch_sizes(tmp_path):
    scene = write(tmp_path, SMALL)
    one = json.loads(invoke("simulate", "--vessel", scene, "--steps", 15, "--start", "0,0,30",
                            "--seed", 9, "--json").stdout)
    three = json.loads(invoke("simulate", "--vessel", scene, "--steps", 15, "--robots", 3,
                              "--start", "0,0,30", "--seed", 9, "--json").stdout)
    again = json.loads(invoke("simulate", "--vessel", scene, "--steps", 15, "--robots", 3,
                              "--start", "0,0,30", "--seed", 9, "--json").stdout)
    assert one["final"][0] == three["final"][0]
    assert three == again


BAD_INPUT = [
    ("vessel: {kind: straight, radius: -5}\n", [], "vessel.radius"),
    ("vessel: {kind: straight, radus: 5}\n", [], "vessel.radus"),
    ("vessel: [broken\n", [], "not valid YAML"),
    ("", [], "empty"),
    (SMALL, ["--steps", "-1"], "--steps"),
    (SMALL, ["--start", "1,2"], "--start"),
    (SMALL, ["--start", "a,b,c"], "--start"),
    (SMALL, ["--start", "0,0,nan"], "--start"),
    (SMALL, ["--start", "100,0,30"], "outside the vessel"),
    (SMALL, ["--actions", "2,0"], "--actions"),
    (SMALL, ["--orientation", "0,0,0"], "--orientation"),
    (SMALL, ["--robots", "0"], "--robots"),
]


@pytest.mark.parametrize("text,extra,words", BAD_INPUT)
def test_simulate_bad_input_exits_2_cleanly(tmp_path, text, extra, words):
    out = tmp_path / "never.csv"
    res = invoke("simulate", "--vessel", write(tmp_path, text), "--steps", "5", *extra,
                 "--out", out)
    assert res.exit_code == 2, res.output
    assert words in res.stderr
    assert "Traceback" not in res.output + res.stderr
    assert not out.exists()


def test_missing_scene_file_and_unknown_export(tmp_path):
    res = invoke("scene", "--vessel", tmp_path / "nope.yaml")
    assert res.exit_code == 2 and "no such scene file" in res.stderr
    res = invoke("scene", "--vessel", write(tmp_path, SMALL), "--export", tmp_path / "x.obj")
    assert res.exit_code == 2 and ".glb, .stl or .ply" in res.stderr
    assert not (tmp_path / "x.obj").exists()


def test_output_folder_that_cannot_be_written(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = invoke("simulate", "--vessel", write(tmp_path, SMALL), "--steps", 2,
                 "--out", blocker / "sub" / "t.csv")
    assert res.exit_code == 2 and "cannot write" in res.stderr
