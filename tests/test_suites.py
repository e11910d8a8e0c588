"""The suite statistics of `microbot evaluate`: exact values from known run records, the
grouping of runs into reported suites, and the CLI's summary recomputed from its own rows."""

from __future__ import annotations

import csv
import json
import math

import pytest
from typer.testing import CliRunner

from microbot.main import app
from planner.evaluation.runner import summarise
from planner.evaluation.suites import SUITES, group_of, summary_stats


def row(reached, steps, time_ratio, collisions=0, replans=0, group="g", controller="greedy"):
    return {"reached": reached, "steps": steps, "time_ratio": time_ratio,
            "collisions": collisions, "replans": replans, "group": group,
            "controller": controller}


RECORDS = [
    row(True, 10, 1.5, collisions=2, replans=1),
    row(True, 30, 1.0),
    # A failed run: counts for the success rate, collisions and re-plans, never for the
    # steps or the time ratio (even if one were recorded).
    row(False, 100, 9.0, collisions=8, replans=3),
    row(True, 20, 1.25),
]


def test_summary_stats_exact_values():
    s = summary_stats(RECORDS)
    assert s == {
        "runs": 4,
        "success_rate": 0.75,
        "median_steps": 20.0,           # of the successful runs 10, 30, 20 (all four: 25)
        "time_ratio": 1.25,             # mean of 1.5, 1.0, 1.25
        "collisions_per_step": 10 / 160,  # all collisions over all steps
        "replans": 1.0,                 # per run: 4 / 4
    }


def test_summary_stats_even_count_median_and_missing_ratio():
    s = summary_stats([row(True, 10, None), row(True, 13, 2.0), row(False, 50, None)])
    assert s["median_steps"] == 11.5
    assert s["time_ratio"] == 2.0  # a reached run without a ratio (L_sp = 0) is left out
    assert s["success_rate"] == pytest.approx(2 / 3)


def test_summary_stats_of_no_success_and_of_nothing():
    s = summary_stats([row(False, 40, None, collisions=4)])
    assert s["success_rate"] == 0.0 and s["collisions_per_step"] == 0.1
    assert math.isnan(s["median_steps"]) and math.isnan(s["time_ratio"])
    empty = summary_stats([])
    assert empty["runs"] == 0
    assert all(math.isnan(empty[k]) for k in empty if k != "runs")


def test_summarise_groups_by_suite_and_controller_in_first_seen_order():
    rows = [row(True, 10, 1.0, group="b", controller="policy"),
            row(False, 90, None, group="a", controller="policy"),
            row(True, 30, 1.2, group="b", controller="greedy"),
            row(True, 20, 1.4, group="b", controller="policy")]
    out = summarise(rows)
    assert [(s["name"], s["controller"], s["runs"]) for s in out] == [
        ("b", "policy", 2), ("a", "policy", 1), ("b", "greedy", 1)]
    assert out[0]["median_steps"] == 15.0 and out[0]["time_ratio"] == pytest.approx(1.2)
    assert out[1]["success_rate"] == 0.0


def test_groups_of_the_protocol():
    cases = {c.suite: c for s in SUITES.values() for c in s.cases(runs=1)}
    assert group_of(cases["free-8"]) == "free-8"  # all eight targets report together
    flow = next(SUITES["free-flow"].cases(runs=1))
    assert group_of(flow) == f"free-flow/{flow.config.rstrip('+-')}"
    straight = next(SUITES["straight"].cases(runs=1))
    assert group_of(straight) == "straight/R50-f00"


def test_evaluate_summary_is_the_statistics_of_its_rows(tmp_path):
    out = tmp_path / "eval"
    res = CliRunner().invoke(app, ["evaluate", "--suite", "free-8", "--seeds", "1",
                                   "--controller", "greedy", "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    result = json.loads(res.stdout)
    with open(out / "runs.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8
    records = [{"reached": r["reached"] == "True", "steps": int(r["steps"]),
                "time_ratio": float(r["time_ratio"]) if r["time_ratio"] else None,
                "collisions": int(r["collisions"]), "replans": int(r["replans"])}
               for r in rows]
    (suite,) = result["suites"]
    expected = summary_stats(records)
    for key, value in expected.items():
        assert suite[key] == pytest.approx(value, rel=1e-12, nan_ok=True), key


def test_evaluate_help_names_every_suite():
    out = CliRunner().invoke(app, ["evaluate", "--help"], env={"COLUMNS": "400"},
                             terminal_width=400).output
    listed = " ".join(out.split())  # the option's help, whatever the wrapping
    assert all(name in listed for name in SUITES), [n for n in SUITES if n not in listed]
