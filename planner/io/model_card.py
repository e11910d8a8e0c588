"""The model card that ``microbot train --export`` writes beside the policy file.

Everything in it is read off the export (:func:`planner.io.policy_export.export_policy`): the
file, its stages, the network, the robot, the training run (its config's fields that differ
from the defaults, updates, episodes, wall time) and the training-world evaluation; then, when
given, the suite tables of ``microbot evaluate --json`` runs (each under a label, side by side)
and free-form notes appended as they are.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import yaml

from planner.evaluation.report import format_value
from planner.train.config import TrainConfig


def config_changes(cfg: TrainConfig) -> dict[str, Any]:
    """The fields of ``cfg`` that differ from :class:`TrainConfig`'s defaults, as plain data."""
    default = TrainConfig().as_dict()
    mine = cfg.as_dict()
    return {k: v for k, v in mine.items() if v != default.get(k)}


def evaluation_table(runs: dict[str, list[dict]]) -> str:
    """Suite rows of several ``evaluate --json`` runs side by side (Markdown).

    ``runs`` maps a label (``policy``, ``greedy``, ``potential+detour`` …) to the ``suites``
    list of one run; a suite a run lacks shows ``·``.
    """
    labels = list(runs)
    by_suite: dict[str, dict[str, dict]] = {}
    for label, suites in runs.items():
        for s in suites:
            by_suite.setdefault(s["name"], {})[label] = s
    head = " / ".join(labels)
    lines = [f"| suite | runs | success {head} | median steps | time ratio ± SE | "
             "collisions per step | turn per step (rad) |", "|---|---|---|---|---|---|---|"]

    def cell(rows, key, spec, se=None):
        out = []
        for r in rows:
            if r is None:
                out.append("·")
                continue
            text = format_value(r.get(key), spec)
            if se and r.get(se) is not None and not math.isnan(r.get(se, math.nan)):
                text += f" ± {r[se]:.3f}"
            out.append(text)
        return " / ".join(out)

    for name, by_label in by_suite.items():
        rows = [by_label.get(label) for label in labels]
        n = next(r["runs"] for r in rows if r is not None)
        lines.append(f"| {name} | {n} | {cell(rows, 'success_rate', '.0%')} | "
                     f"{cell(rows, 'median_steps', '.0f')} | "
                     f"{cell(rows, 'time_ratio', '.3f', 'time_ratio_se')} | "
                     f"{cell(rows, 'collisions_per_step', '.2f')} | "
                     f"{cell(rows, 'turn_per_step', '.2f')} |")
    return "\n".join(lines)


def read_evaluation(path: Path) -> list[dict]:
    """The ``suites`` list of a saved ``microbot evaluate --json`` output (or its
    ``summary.json``), each row checked for the keys the card reads.

    Raises
    ------
    ValueError
        Not such a file, naming it and what is wrong.
    """
    try:
        data = json.loads(Path(path).read_text())
        suites = data["suites"]
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not the JSON of `microbot evaluate --json` "
                         f"({exc.__class__.__name__}: {exc})") from None
    if not isinstance(suites, list):
        raise ValueError(f"{path}: \"suites\" is not a list")
    for i, row in enumerate(suites):
        if not isinstance(row, dict) or not isinstance(row.get("name"), str):
            raise ValueError(f"{path}: suite {i} has no name")
        if not isinstance(row.get("runs"), int):
            raise ValueError(f"{path}: suite {row['name']}: \"runs\" is not a whole number")
        for key in ("success_rate", "median_steps", "time_ratio", "time_ratio_se",
                    "collisions_per_step", "turn_per_step"):
            value = row.get(key)
            if value is not None and (isinstance(value, bool)
                                      or not isinstance(value, (int, float))):
                raise ValueError(f"{path}: suite {row['name']}: {key} is not a number")
    return suites


def model_card(facts: dict[str, Any], evaluations: dict[str, list[dict]] | None = None,
               notes: str = "") -> str:
    """The card's Markdown (module docstring) from :func:`export_policy`'s ``facts``."""
    p = facts["policy"]
    cfg: TrainConfig = facts["config"]
    info = p.info
    net = p.network
    wall = info.get("wall_seconds")
    params = f"{facts['parameters']:,}".replace(",", " ")
    law = {"none": "none (the network is the whole action, the SI's plain actor)",
           "greedy": "greedy's deadbeat turn", "potential":
           f"the potential law (k_rep {p.gains.k_rep:g}, ρ₀ {p.gains.range_a:g} a)"}[p.base_law]
    lines = [
        f"# Model card: `{facts['name']}`", "",
        "Written by `microbot train --export` from the run's snapshot "
        f"`{facts['source']}`; the tables below come from the export itself.", "",
        "## What it computes", "",
        "The local layer's three stages (docs/method.md §4–5), one sensor image per control "
        "step: (a) the blocked test and the sub-goal; (b) greedy's turn where the way to the "
        "proxy is clear, else the base law toward the sub-goal plus the network's correction, "
        "bounded by ρ; (c) the world-frame turn, mapped for other robots and flows (SI 3.5).", "",
        "| | |", "|---|---|",
        f"| file | `{facts['name']}`, {facts['bytes'] / 1000:.0f} kB, sha256 "
        f"`{facts['sha256'][:16]}…`, safetensors (loading it never runs code) |",
        f"| frame, sensor rule | {p.frame}, {p.sensor_rule} |",
        f"| base law | {law} |",
        f"| correction bound ρ | {p.correction_bound:g} |",
        f"| local detour | {p.local_detour} |",
        f"| network | sensor {net.sensor_width}³ at {p.sensor_pixel:g} a per voxel; conv "
        f"{net.conv1_filters} → {net.conv2_filters} filters, goal {net.goal_units}, merge "
        f"{net.merge_units}; {params} parameters |",
        f"| robot trained for | v_sp {p.v_sp:g} a/τ, w_max {p.w_max:g} rad/τ, "
        f"{p.greedy_turn:g} rad per step at full turn |",
        f"| success | within {p.success_radius:g} a of the target |",
        f"| training | {info.get('updates', '?')} updates, {info.get('episodes', '?')} episodes, "
        f"{format_value(wall, '.0f')} s wall time |", "",
        "## Training config", "",
        "The fields that differ from `TrainConfig`'s defaults (`planner/train/config.py`):", "",
        "```yaml", yaml.safe_dump(config_changes(cfg), sort_keys=False).rstrip(), "```", "",
        f"## Training worlds ({facts['training_worlds'][0]['tasks']} fixed tasks of 12 a per "
        "world, noise on)", "",
        "| world | success | steps per task | turn per step (rad) | collisions per step |",
        "|---|---|---|---|---|",
    ]
    for row in facts["training_worlds"]:
        lines.append(f"| {row['world']} | {row['success']:.0%} | {row['steps_per_task']:.2f} | "
                     f"{row['turn_per_step']:.2f} | {row['collisions_per_step']:.2f} |")
    if evaluations:
        lines += ["", "## Evaluation (`microbot evaluate --json`)", "",
                  "Side by side: " + ", ".join(f"**{k}**" for k in evaluations) + ".", "",
                  evaluation_table(evaluations)]
    if notes.strip():
        lines += ["", notes.rstrip()]
    return "\n".join(lines) + "\n"

