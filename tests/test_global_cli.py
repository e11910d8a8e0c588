"""`microbot shortest-path`: the JSON contract, --benchmark, --pairs and the exit-2 rule."""

from __future__ import annotations

import csv
import json

import pytest
import yaml
from typer.testing import CliRunner

from microbot.main import app

runner = CliRunner()

CROWDED = {"vessel": {"kind": "straight", "radius": 12, "length": 60},
           "rbc": {"volume_fraction": 0.10, "seed": 3}}
# Placement seed 7 of this narrow vessel puts a cell across it: start and target are cut off.
SEALED = {"vessel": {"kind": "straight", "radius": 8, "length": 40},
          "rbc": {"volume_fraction": 0.10, "seed": 7}}


@pytest.fixture()
def scene(tmp_path):
    def write(data: dict, name: str = "scene.yaml"):
        path = tmp_path / name
        path.write_text(yaml.safe_dump(data))
        return str(path)
    return write


def run(*args):
    return runner.invoke(app, ["shortest-path", *args])


def test_json_contract(scene):
    res = run("--vessel", scene(CROWDED), "--json")
    assert res.exit_code == 0, res.stderr
    r = json.loads(res.stdout)
    for key in ("length", "lattice_length", "nodes", "edges", "backend", "build_seconds",
                "query_seconds"):
        assert key in r
    assert r["backend"] == "grid" and r["nodes"] > 0 and r["edges"] > 0
    assert 58.0 <= r["length"] < r["lattice_length"]
    assert r["start"] == [0.0, 0.0, 1.0] and r["target"] == [0.0, 0.0, 59.0]


def test_options_override_the_scene_and_table_output(scene, tmp_path):
    res = run("--vessel", scene({"vessel": {"kind": "free"}}), "--start", "0,0,0",
              "--target", "10,-5,3", "--spacing", "1.5", "--backend", "networkx",
              "--out", str(tmp_path / "out"))
    assert res.exit_code == 0, res.stderr
    assert "shortest path" in res.stdout and "networkx" in res.stdout
    rows = list(csv.reader(open(tmp_path / "out" / "path.csv")))
    assert rows[0] == ["x", "y", "z"] and len(rows) == 3  # free space: one straight segment
    saved = json.loads((tmp_path / "out" / "result.json").read_text())
    assert saved["length"] == pytest.approx((10**2 + 5**2 + 3**2) ** 0.5)
    assert saved["spacing"] == 1.5


def test_benchmark_runs_every_backend_on_the_same_lattice(scene):
    res = run("--vessel", scene(CROWDED), "--benchmark", "--json")
    assert res.exit_code == 0, res.stderr
    r = json.loads(res.stdout)
    names = [b["backend"] for b in r["backends"]]
    assert names == ["grid", "scipy", "networkx"]
    for b in r["backends"]:
        for key in ("backend", "lattice_length", "build_seconds", "query_seconds",
                    "peak_memory_mb"):
            assert key in b
        assert b["peak_memory_mb"] > 0
    # Same lattice: every backend reports its size and the plain query's lattice length.
    plain = json.loads(run("--vessel", scene(CROWDED), "--json").stdout)
    for b in r["backends"]:
        assert (b["nodes"], b["edges"]) == (r["nodes"], r["edges"]) == (plain["nodes"],
                                                                         plain["edges"])
        assert b["lattice_length"] == pytest.approx(plain["lattice_length"], rel=1e-12)
        assert b["path_nodes"] >= 2
    lengths = [b["lattice_length"] for b in r["backends"]]
    assert r["length_spread"] == max(lengths) - min(lengths) <= 1e-9 * max(lengths)


def test_every_backend_gives_the_same_result_bit_for_bit(scene):
    """grid (the default) repeats scipy's search: same lattice path, so the same smoothed
    path and length, to the last bit; networkx (the reference) the same lattice length."""
    path = scene(CROWDED)
    results = {b: json.loads(run("--vessel", path, "--backend", b, "--json").stdout)
               for b in ("grid", "scipy", "networkx")}
    for key in ("length", "lattice_length", "nodes", "edges", "path_points"):
        assert results["grid"][key] == results["scipy"][key]
    assert results["networkx"]["lattice_length"] == pytest.approx(
        results["grid"]["lattice_length"], rel=1e-12)


def _fake_measure(lengths: dict):
    """A stand-in for the subprocess: each backend reports the given lattice length."""
    def measure(npz_path, backend, memory_budget):
        return {"backend": backend, "lattice_length": lengths[backend], "build_seconds": 0.0,
                "query_seconds": 0.0, "peak_memory_mb": 0.0, "memory_method": "VmHWM"}
    return measure


def test_benchmark_refuses_backends_that_disagree():
    from planner.config import parse_scene
    from planner.errors import PlanningError
    from planner.geometry.world import World
    from planner.global_planner.backend_comparison import AGREEMENT_TOLERANCE, compare_backends
    from planner.global_planner.planner import GlobalPlanner

    spec = parse_scene(CROWDED)
    planner = GlobalPlanner.build(World.from_scene(spec), 1.0)
    length = 60.0
    within = length * (1 + AGREEMENT_TOLERANCE / 2)
    ok = compare_backends(planner, spec.start, spec.target, ("scipy", "networkx"),
                          measure=_fake_measure({"scipy": length, "networkx": within}))
    assert ok["lengths_agree"] is True and ok["length_spread"] == within - length
    beyond = length * (1 + 10 * AGREEMENT_TOLERANCE)
    with pytest.raises(PlanningError, match="backends disagree on the lattice length: "
                                            "scipy 60.0, networkx"):
        compare_backends(planner, spec.start, spec.target, ("scipy", "networkx"),
                         measure=_fake_measure({"scipy": length, "networkx": beyond}))
    with pytest.raises(PlanningError, match="cannot be reached"):
        compare_backends(planner, spec.start, spec.target, ("scipy",),
                         measure=_fake_measure({"scipy": float("inf")}))


def test_pairs_writes_csv_and_json(scene, tmp_path):
    out = tmp_path / "pairs"
    res = run("--vessel", scene(CROWDED), "--pairs", "4", "--seed", "3", "--out", str(out),
              "--json")
    assert res.exit_code == 0, res.stderr
    r = json.loads(res.stdout)
    assert len(r["pairs"]) == 4 and r["summary"]["pairs"] == 4
    rows = list(csv.DictReader(open(out / "pairs.csv")))
    assert len(rows) == 4
    for row in rows:
        if row["reachable"] == "True":
            straight, lat, smooth = (float(row[k]) for k in ("straight_line", "lattice_length",
                                                              "length"))
            assert straight - 1e-9 <= smooth <= lat + 2.0
    assert json.loads((out / "pairs.json").read_text())["summary"]["pairs"] == 4
    again = run("--vessel", scene(CROWDED), "--pairs", "4", "--seed", "3", "--json")
    assert json.loads(again.stdout)["pairs"] == r["pairs"]  # seeded
    table = run("--vessel", scene(CROWDED), "--pairs", "2")
    assert table.exit_code == 0 and "random pairs" in table.stdout


@pytest.mark.parametrize("args,message", [
    (["--spacing", "0"], "--spacing"),
    (["--spacing", "-1"], "--spacing"),
    (["--target", "1,2"], "--target"),
    (["--start", "a,b,c"], "--start"),
    (["--target", "30,0,20"], "outside the vessel wall"),
    (["--backend", "boost"], "--backend"),
    (["--spacing", "0.01"], "would need"),
    (["--pairs", "0"], "--pairs"),
    (["--pairs", "2", "--benchmark"], "choose one"),
])
def test_bad_input_exits_2_with_one_line(scene, args, message):
    res = run("--vessel", scene(CROWDED), *args)
    assert res.exit_code == 2
    assert message in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert res.stdout == ""


def test_target_in_a_cell_and_unreachable_exit_2(scene):
    from planner.config import parse_scene
    from planner.geometry.world import World

    centre = World.from_scene(parse_scene(CROWDED)).cells.centers[0]
    res = run("--vessel", scene(CROWDED), "--target", ",".join(f"{v:.6f}" for v in centre))
    assert res.exit_code == 2 and "inside a red blood cell" in res.stderr
    res = run("--vessel", scene(SEALED, "sealed.yaml"), "--json")
    assert res.exit_code == 2 and "cannot be reached" in res.stderr
    assert res.stdout == ""


def test_failed_run_leaves_no_output_folder(scene, tmp_path):
    out = tmp_path / "never"
    res = run("--vessel", scene(CROWDED), "--target", "30,0,20", "--out", str(out))
    assert res.exit_code == 2 and not out.exists()


def test_help_explains_units():
    res = runner.invoke(app, ["shortest-path", "--help"])
    assert res.exit_code == 0
    text = res.stdout
    assert "spacing" in text and " a " in text and "peak" in text
