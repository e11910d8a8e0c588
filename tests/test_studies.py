"""`microbot study fig6 | s4 | s5` (and its alias `evaluate --study`): the pairs, the fit, the
free-space grids, the files and the bad-input rule. Small budgets and a small vessel keep it
quick."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from microbot.main import app
from planner.config import parse_scene
from planner.evaluation.studies import (FREE_TARGETS, fit_line, free_settings, random_pairs,
                                        run_fig6, run_free_study)
from planner.geometry.world import World
from planner.global_planner.planner import GlobalPlanner

runner = CliRunner()
CROWDED = {"vessel": {"kind": "straight", "radius": 12, "length": 60},
           "rbc": {"volume_fraction": 0.10, "seed": 3}}


@pytest.fixture(scope="module")
def crowded():
    spec = parse_scene(CROWDED)
    return spec, World.from_scene(spec)


@pytest.fixture()
def scene_file(tmp_path):
    p = tmp_path / "crowded.yaml"
    p.write_text(yaml.safe_dump(CROWDED))
    return str(p)


def test_random_pairs_are_feasible_connected_and_spread(crowded):
    _, world = crowded
    planner = GlobalPlanner.build(world, 1.0)
    pts = random_pairs(planner, 12, np.random.default_rng(5), (10.0, 40.0))
    assert pts.shape == (12, 2, 3)
    assert world.feasible(pts.reshape(-1, 3)).all()
    d = np.linalg.norm(pts[:, 1] - pts[:, 0], axis=1)
    assert np.all((d >= 10) & (d <= 40)) and np.ptp(d) > 10
    for s, t in pts:  # both ends on one component: every pair can be planned
        planner.plan(s, t, guide=False)
    again = random_pairs(planner, 12, np.random.default_rng(5), (10.0, 40.0))
    assert np.array_equal(pts, again)


def test_fit_line_recovers_a_known_line():
    x = np.array([10.0, 20, 40, 80])
    fit = fit_line(x, 0.012 * x + 0.05)
    assert fit["slope"] == pytest.approx(0.012) and fit["intercept"] == pytest.approx(0.05)
    assert fit["r2"] == pytest.approx(1.0) and fit["n"] == 4


def test_fig6_rows_and_fit(crowded):
    spec, world = crowded
    r = run_fig6(world, spec, ("greedy",), pairs=4, seed=1, max_steps=150,
                 distance_range=(10.0, 40.0))
    assert len(r["rows"]) == 4 and all(row["controller"] == "greedy" for row in r["rows"])
    for row in r["rows"]:
        assert row["path_length"] >= row["straight_line"] - 1e-6
        if row["reached"]:
            assert row["time"] >= row["path_length"] / spec.robot.v_sp * 0.95
    fit = r["fits"][0]
    assert fit["n"] == sum(row["reached"] for row in r["rows"])
    assert r["lower_bound_slope"] == pytest.approx(1 / spec.robot.v_sp)


def test_fig6_cli_writes_picture_and_table(scene_file, tmp_path):
    from PIL import Image

    out = tmp_path / "fig6"
    res = runner.invoke(app, ["study", "fig6", "--vessel", scene_file,
                              "--pairs", "3", "--controller", "greedy", "--max-steps", "150",
                              "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    r = json.loads(res.stdout)
    for key in ("slope", "pairs", "outputs", "fits", "lower_bound_slope"):
        assert key in r
    assert len(r["pairs"]) == 3
    rows = list(csv.DictReader(open(out / "fig6.csv")))
    assert len(rows) == 3 and float(rows[0]["path_length"]) > 0
    width, _ = Image.open(out / "fig6.png").size
    assert 1200 <= width <= 1900


def test_free_settings_match_the_si():
    s4 = free_settings("s4")
    assert [robot.r_vw for _, robot, _ in s4] == [1, 2, 4]
    s5 = free_settings("s5", seed=3)
    speeds = [np.linalg.norm(flow.velocity) for _, _, flow in s5]
    assert speeds == pytest.approx([0.0, 50.0, 80.0])
    d1, d2 = (np.asarray(f.velocity) / np.linalg.norm(f.velocity) for _, _, f in s5[1:])
    assert np.allclose(d1, d2)  # one random direction per figure


def test_free_study_holds_the_target_for_the_whole_budget():
    r = run_free_study("s5", ("greedy",), runs=1, seed=0, max_steps=60)
    assert len(r["rows"]) == 3 * (len(FREE_TARGETS) + 1)
    assert all(row["steps"] == 60 for row in r["rows"])  # localisation: no early stop
    assert all(row["reached"] for row in r["rows"] if row["setting"] == "no flow")
    for tr in r["tracks"]:
        assert len(tr["positions"]) == 61 and len(tr["distance"]) == 61


def test_s4_cli_writes_the_grid(tmp_path):
    from PIL import Image

    out = tmp_path / "s4"
    res = runner.invoke(app, ["study", "s4", "--controller", "greedy", "--seeds", "2",
                              "--max-steps", "40", "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    r = json.loads(res.stdout)
    assert r["study"] == "s4" and len(r["summary"]) == 3 and "tracks" not in r
    rows = list(csv.DictReader(open(out / "s4.csv")))
    assert len(rows) == 3 * (8 + 2)
    tracks = list(csv.DictReader(open(out / "s4-tracks.csv")))
    assert len(tracks) == 3 * (8 + 2) * 41
    width, height = Image.open(out / "s4-greedy.png").size
    assert 1200 <= width <= 1900 and height >= 1200


@pytest.mark.parametrize("args, words", [
    (["study", "fig7"], "NAME: unknown study 'fig7'; choose from fig6, s4, s5"),
    (["study", "fig6", "--pairs", "0"], "--pairs"),
    (["study", "s4", "--vessel", "data/train-r50-f10.yaml"], "--vessel"),
    (["study", "s5", "--max-steps", "-1"], "--max-steps"),
    (["study", "s4", "--controller", "policy", "--model", "/nonexistent/p.safetensors"],
     "no such model"),
    (["study", "s4", "--controller", "every"], "--controller"),
    # The alias: the same checks, the study named as the option, and the suites' own
    # options refused rather than dropped.
    (["evaluate", "--study", "fig7"], "--study: unknown study 'fig7'"),
    (["evaluate", "--study", "s5", "--max-steps", "-1"], "--max-steps"),
    (["evaluate", "--study", "s4", "--suite", "free-8"], "--suite"),
    (["evaluate", "--study", "s4", "--proxy", "lookahead"], "--proxy: the studies do not"),
    (["evaluate", "--study", "s4", "--backend", "process"], "--backend: the studies do not"),
    (["evaluate", "--vessel", "data/train-r50-f10.yaml"], "--vessel: only the study fig6"),
])
def test_bad_study_input_exits_2_and_writes_nothing(tmp_path, args, words):
    out = tmp_path / "never"
    res = runner.invoke(app, [*args, "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert words in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_evaluate_study_is_an_alias_of_study():
    args = ["s5", "--controller", "greedy", "--seeds", "1", "--max-steps", "20", "--json"]
    study = runner.invoke(app, ["study", *args])
    alias = runner.invoke(app, ["evaluate", "--study", *args])
    assert study.exit_code == alias.exit_code == 0, study.output + alias.output
    assert json.loads(alias.stdout) == json.loads(study.stdout)
    listed = " ".join(runner.invoke(app, ["evaluate", "--help"]).output.split())
    assert "Alias of `microbot study NAME` (prefer that)" in listed
