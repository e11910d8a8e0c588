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
from planner.config import load_scene
from planner.geometry.world import World

runner = CliRunner()

STRAIGHT = {"vessel": {"kind": "straight", "radius": 12, "length": 500}}
# The paper's bend (r1 = 15, k1 = 0.05) with a slimmer section, so the lattice stays small.
CURVED = {"vessel": {"kind": "curved", "length": 500, "r1": 15, "r_avg": 14, "r0": 4}}


@pytest.mark.parametrize("proxy", ["lookahead", "sight"])
@pytest.mark.parametrize("scene", [STRAIGHT, CURVED], ids=["straight", "curved"])
def test_greedy_reaches_the_far_end_with_advancing_proxies(tmp_path, scene, proxy):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(scene))
    res = runner.invoke(app, ["plan", "--vessel", str(path), "--controller", "greedy",
                              "--seed", "2", "--max-steps", "800", "--out", str(tmp_path / "o"),
                              "--proxy", proxy, "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["reached"] and out["final_distance"] <= 2.0
    assert out["time_ratio"] < 1.3
    assert out["path_length"] <= out["lattice_length"]
    with open(tmp_path / "o" / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == out["steps"] + 1
    proxy_z = np.array([float(r["proxy_z"]) for r in rows])
    robot = np.array([[float(r[k]) for k in "xyz"] for r in rows])
    targets = np.array([[float(r[f"proxy_{k}"]) for k in "xyz"] for r in rows])
    ahead = np.linalg.norm(targets - robot, axis=1)
    far = np.linalg.norm(robot - robot[-1], axis=1) > 20  # before the final approach
    assert np.median(ahead[far]) >= 11.9  # one look-ahead (12 a) ahead
    if proxy == "lookahead":  # SPEC §6: the proxy only moves ahead along the vessel
        assert np.all(np.diff(proxy_z) >= -1e-9)
        assert ahead[far].min() >= 12.0 - 1e-6
    else:  # the wall of a bend may hide the point ℓ ahead: a nearer one, never far back
        assert np.all(np.diff(proxy_z) >= -3.0)
        world = World.from_scene(load_scene(path))
        s = np.linspace(0.0, 1.0, 41)[None, :, None]
        segments = robot[:, None] + s * (targets - robot)[:, None]  # robot → proxy, (T, 41, 3)
        seen = world.feasible(segments.reshape(-1, 3)).reshape(len(rows), -1)
        assert seen[1:].all()  # every proxy handed over lay in a straight line of sight
