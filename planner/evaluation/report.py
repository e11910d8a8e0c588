"""Evaluation results as a Markdown table (model cards, issue notes)."""

from __future__ import annotations

import math


def format_value(x, spec: str) -> str:
    """``x`` formatted with ``spec``; a dash for a missing or NaN value."""
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def markdown_table(suites: list[dict]) -> str:
    """The ``suites`` list of ``microbot evaluate --json``, the controllers side by side.

    Each cell reads ``policy / greedy``, or ``policy / greedy / potential`` when any suite ran
    the potential-field baseline; a controller that did not run a suite shows a dash. A
    turn-per-step column (rad) is added when the rows carry ``turn_per_step``.
    """
    by_name: dict[str, dict[str, dict]] = {}
    for s in suites:
        by_name.setdefault(s["name"], {})[s["controller"]] = s
    names = ["policy", "greedy"]
    if any(s["controller"] == "potential" for s in suites):
        names.append("potential")
    turns = any("turn_per_step" in s for s in suites)
    heading = " / ".join(names)
    columns = ["success", "median steps", "time ratio", "collisions per step",
               "re-plans per run"] + (["turn per step"] if turns else [])
    lines = [
        "| suite | runs | " + " | ".join(
            f"{c} {heading}" if i == 0 else c for i, c in enumerate(columns)) + " |",
        "|---|---|" + "---|" * len(columns),
    ]
    keys = [("success_rate", ".0%"), ("median_steps", ".0f"), ("time_ratio", ".3f"),
            ("collisions_per_step", ".2f"), ("replans", ".2f")]
    if turns:
        keys.append(("turn_per_step", ".3f"))
    for name, ctl in by_name.items():
        rows = [ctl.get(n, {}) for n in names]
        runs = next((r["runs"] for r in rows if r), 0)
        cells = [" / ".join(format_value(r.get(key), spec) for r in rows) for key, spec in keys]
        lines.append(f"| {name} | {runs} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
