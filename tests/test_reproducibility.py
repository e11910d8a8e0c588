"""Same scene, seed and options: the same trajectory and the same JSON, bit for bit."""

from __future__ import annotations

import json

import yaml
from typer.testing import CliRunner

from microbot.main import app

runner = CliRunner()
SCENE = {"vessel": {"kind": "straight", "radius": 12, "length": 60},
         "rbc": {"volume_fraction": 0.08, "seed": 4}}


def test_plan_json_and_trajectory_are_identical_across_runs(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(SCENE))
    outs = []
    for k in range(2):
        res = runner.invoke(app, ["plan", "--vessel", str(path), "--controller", "greedy",
                                  "--seed", "3", "--max-steps", "120", "--json",
                                  "--out", str(tmp_path / f"run{k}")])
        assert res.exit_code == 0, res.output
        outs.append(res.stdout)
    a, b = (json.loads(o) for o in outs)
    a.pop("outputs"), b.pop("outputs")
    assert a == b
    assert ((tmp_path / "run0" / "trajectory.csv").read_bytes()
            == (tmp_path / "run1" / "trajectory.csv").read_bytes())
    other = runner.invoke(app, ["plan", "--vessel", str(path), "--controller", "greedy",
                                "--seed", "4", "--max-steps", "120", "--json"])
    assert json.loads(other.stdout)["trajectory_length"] != a["trajectory_length"]
