"""The suite statistics of `microbot evaluate`: exact values from known run records, the
grouping of runs into reported suites, and the CLI's summary recomputed from its own rows."""

from __future__ import annotations

import csv
import json
import math

import pytest
from typer.testing import CliRunner

from microbot.main import app
from planner.evaluation.runner import case_loop, fly_case, run_case, summarise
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
        "time_ratio_se": pytest.approx(0.25 / math.sqrt(3)),  # their SD 0.25 over √3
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
    assert math.isnan(s["time_ratio_se"])  # no spread from fewer than two successes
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


def case_row(controller, config, seed, reached, time_ratio):
    return {**row(reached, 10, time_ratio, group="g", controller=controller),
            "config": config, "seed": seed}


def test_vs_greedy_pairs_the_same_cases_and_counts_arrivals():
    rows = [case_row("greedy", "a", 0, True, 1.10), case_row("greedy", "a", 1, True, 1.30),
            case_row("greedy", "b", 0, False, None), case_row("greedy", "b", 1, True, 1.00),
            # the policy: sooner on a/0 by 0.10 and on a/1 by 0.20, arrives where greedy did
            # not (b/0), fails b/1; a/2 has no greedy run and is not compared
            case_row("policy", "a", 0, True, 1.00), case_row("policy", "a", 1, True, 1.10),
            case_row("policy", "b", 0, True, 1.50), case_row("policy", "b", 1, False, None),
            case_row("policy", "a", 2, True, 9.00)]
    greedy, policy = summarise(rows)
    assert "vs_greedy" not in greedy
    v = policy["vs_greedy"]
    assert v["baseline"] == "greedy" and v["more_arrivals"] == 0 and v["pairs"] == 2
    assert v["time_ratio_diff"] == pytest.approx(-0.15)
    assert v["time_ratio_diff_se"] == pytest.approx(0.05)  # SD of (-0.1, -0.2) is 0.0707 / √2
    # Rows that do not name their case (no config/seed) are not paired.
    plain = summarise([row(True, 10, 1.0, controller="policy"), row(True, 10, 1.1)])
    assert "vs_greedy" not in plain[0]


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
                                   "--controller", "all", "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    result = json.loads(res.stdout)
    with open(out / "runs.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * 8
    records = [{"reached": r["reached"] == "True", "steps": int(r["steps"]),
                "time_ratio": float(r["time_ratio"]) if r["time_ratio"] else None,
                "collisions": int(r["collisions"]), "replans": int(r["replans"]),
                "controller": r["controller"], "config": r["config"], "seed": int(r["seed"])}
               for r in rows]
    by_controller = {s["controller"]: s for s in result["suites"]}
    assert sorted(by_controller) == ["greedy", "policy", "potential"]
    # Each row names what flew: the shipped policy by file and content hash, its own detour.
    import hashlib

    from planner.local.policy_io import load_policy
    from planner.util.resources import default_policy_path

    shipped = default_policy_path()
    flown = {r["controller"]: (r["model"], r["model_hash"], r["local_detour"]) for r in rows}
    digest = hashlib.sha256(shipped.read_bytes()).hexdigest()[:12]
    assert flown["policy"] == (str(shipped), digest, load_policy(None).local_detour)
    assert flown["greedy"] == flown["potential"] == ("", "", "none")
    for controller, suite in by_controller.items():
        mine = [r for r in records if r["controller"] == controller]
        for key, value in summary_stats(mine).items():
            assert suite[key] == pytest.approx(value, rel=1e-12, nan_ok=True), key
        if controller == "greedy":
            assert "vs_greedy" not in suite
            continue
        pairs = {(r["config"], r["seed"]): r["time_ratio"] for r in records
                 if r["controller"] == "greedy"}
        diffs = [r["time_ratio"] - pairs[(r["config"], r["seed"])] for r in mine]
        assert suite["vs_greedy"]["pairs"] == 8
        assert suite["vs_greedy"]["time_ratio_diff"] == pytest.approx(sum(diffs) / 8, abs=1e-12)


def test_evaluate_help_names_every_suite():
    out = CliRunner().invoke(app, ["evaluate", "--help"], env={"COLUMNS": "400"},
                             terminal_width=400).output
    listed = " ".join(out.split())  # the option's help, whatever the wrapping
    assert all(name in listed for name in SUITES), [n for n in SUITES if n not in listed]


def test_fly_case_is_run_case_with_the_run_record():
    case = next(SUITES["occluded"].cases(runs=1))
    (row,) = run_case(case, ("greedy",))
    world, (result,) = fly_case(case, ("greedy",), case_loop(case), record=True)
    assert result.summary() == {k: row[k] for k in result.summary()}
    assert len(result.record.arrays()["position"]) == result.steps + 1
    assert world.feasible(result.record.arrays()["position"]).all()


def test_evaluate_table_off_a_terminal_is_printed_whole():
    # CliRunner is no terminal: the table must not be cut to 80 columns ("fr…", "1.…").
    res = CliRunner().invoke(app, ["evaluate", "--suite", "free-8", "--seeds", "1",
                                   "--controller", "both"])
    assert res.exit_code == 0, res.output
    rows = [line.split() for line in res.stdout.splitlines() if line.strip().startswith("free-8")]
    assert [r[1] for r in rows] == ["policy", "greedy"]
    assert "…" not in res.stdout
    assert rows[0][-3:] == ["+0.000", "±", "0.000"]  # policy flies greedy's turn in the open


def test_compare_runs_script_pairs_two_evaluations(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]

    def write(name, controller, ratios):
        path = tmp_path / name
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["group", "config", "seed", "controller", "reached", "time_ratio"])
            for seed, ratio in enumerate(ratios):
                w.writerow(["g", "c", seed, controller, ratio is not None,
                            "" if ratio is None else ratio])
        return path

    a = write("a.csv", "policy", [1.0, 1.1, 1.2])
    b = write("b.csv", "potential", [1.1, 1.3, None])
    res = subprocess.run([sys.executable, str(root / "scripts" / "compare_runs.py"), str(a),
                          str(b)], capture_output=True, text=True, check=True)
    assert res.stdout.splitlines()[1].split() == ["g", "+1", "2", "-0.1500", "0.0500"]
    bad = subprocess.run([sys.executable, str(root / "scripts" / "compare_runs.py"), str(a),
                          str(tmp_path / "missing.csv")], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.startswith("error:")


def test_runs_csv_records_what_flew_and_every_result(tmp_path):
    from planner.evaluation.runner import ROW_COLUMNS

    out = tmp_path / "eval"
    res = CliRunner().invoke(app, ["evaluate", "--suite", "free-8", "--seeds", "1",
                                   "--controller", "greedy", "--proxy", "lookahead", "--out",
                                   str(out), "--json"])
    assert res.exit_code == 0, res.output
    with open(out / "runs.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        header, rows = reader.fieldnames, list(reader)
    assert header == ROW_COLUMNS  # the old columns first, in their old order, then the new
    assert header[:19] == ["suite", "config", "group", "seed", "controller", "reached", "steps",
                           "time", "final_distance", "path_length", "lattice_length",
                           "time_ratio", "collisions", "replans", "trajectory_length",
                           "turn_per_step", "pushes", "global_map", "proxy"]
    assert len(rows) == 8
    for r in rows:
        assert (r["suite"], r["seed"], r["controller"]) == ("free-8", "0", "greedy")
        assert (r["model"], r["model_hash"], r["local_detour"]) == ("", "", "none")
        assert (r["global_map"], r["proxy"], r["replan_every"], r["flow_knowledge"]) == (
            "cells", "lookahead", "0", "exact")
        assert r["reached"] == "True" and int(r["steps"]) > 0 and float(r["time_ratio"]) > 0
        assert int(r["collisions"]) >= 0 and int(r["pushes"]) >= 0
        assert r["detour_steps"] == "0" and float(r["turn_per_step"]) >= 0
    # scripts/compare_runs.py reads the new file, and one written with the old columns only.
    import subprocess
    import sys
    from pathlib import Path

    old = tmp_path / "old.csv"
    with open(old, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=header[:19], extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    script = Path(__file__).resolve().parents[1] / "scripts" / "compare_runs.py"
    res = subprocess.run([sys.executable, str(script), str(out / "runs.csv"), str(old)],
                         capture_output=True, text=True, check=True)
    assert res.stdout.splitlines()[1].split() == ["free-8", "+0", "8", "+0.0000", "0.0000"]


def test_rows_record_the_effective_detour_and_replan_interval():
    from planner.evaluation.runner import flown_with
    from planner.hierarchy import MOVING_REPLAN_EVERY, LoopConfig

    case = next(SUITES["free-8"].cases(runs=1))
    (row,) = run_case(case, ("greedy",),
                      loop=LoopConfig(local_detour="sensor", replan_every=7))
    assert (row["local_detour"], row["replan_every"]) == ("sensor", 7)
    # Among moving cells the default interval depends on the map the case plans on.
    interval = {c.global_map: flown_with(c, "greedy", case_loop(c))["replan_every"]
                for c in SUITES["moving"].cases(runs=1)}
    assert interval == {"cells": MOVING_REPLAN_EVERY, "vessel": 0}


def test_table_columns_come_from_the_rows():
    from planner.util.table_columns import columns_of

    rows = [{"b": 1, "extra": 2, "a": 3}, {"a": 4, "later": 5}]
    assert columns_of(rows, ["a", "b", "c"]) == ["a", "b", "extra", "later"]
    assert columns_of([], ["a", "b"]) == ["a", "b"]
