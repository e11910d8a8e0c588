"""The hierarchical loop end to end through `microbot plan`: the greedy controller reaches the
far end of empty vessels, and its proxy targets advance along the path."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from cli.main import app

runner = CliRunner()

STRAIGHT = {"vessel": {"kind": "straight", "radius": 12, "length": 500}}
# The paper's bend (r1 = 15, k1 = 0.05) with a slimmer section, so the lattice stays small.
CURVED = {"vessel": {"kind": "curved", "length": 500, "r1": 15, "r_avg": 14, "r0": 4}}


@pytest.mark.parametrize("scene", [STRAIGHT, CURVED], ids=["straight", "curved"])
def test_greedy_reaches_the_far_end_with_advancing_proxies(tmp_path, scene):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(scene))
    res = runner.invoke(app, ["plan", "--vessel", str(path), "--controller", "greedy",
                              "--seed", "2", "--max-steps", "800", "--out", str(tmp_path / "o"),
                              "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["reached"] and out["final_distance"] <= 2.0
    assert out["time_ratio"] < 1.3
    assert out["path_length"] <= out["lattice_length"]
    with open(tmp_path / "o" / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == out["steps"] + 1
    proxy_z = np.array([float(r["proxy_z"]) for r in rows])
    assert np.all(np.diff(proxy_z) >= -1e-9)  # the proxy only moves ahead along the vessel
    robot = np.array([[float(r[k]) for k in "xyz"] for r in rows])
    proxy = np.array([[float(r[f"proxy_{k}"]) for k in "xyz"] for r in rows])
    ahead = np.linalg.norm(proxy - robot, axis=1)
    far = np.linalg.norm(robot - robot[-1], axis=1) > 20  # before the final approach
    assert np.median(ahead[far]) >= 11.9  # one look-ahead (12 a) ahead
