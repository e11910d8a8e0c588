"""Evaluation results as a Markdown table (model cards, issue notes)."""

from __future__ import annotations

import math


def _fmt(x, spec: str) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def markdown_table(suites: list[dict]) -> str:
    """The ``suites`` list of ``microbot evaluate --json``, policy and greedy side by side."""
    by_name: dict[str, dict[str, dict]] = {}
    for s in suites:
        by_name.setdefault(s["name"], {})[s["controller"]] = s
    lines = [
        "| suite | runs | success policy / greedy | median steps | time ratio | "
        "collisions per step | re-plans per run |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, ctl in by_name.items():
        p, g = ctl.get("policy", {}), ctl.get("greedy", {})
        pair = lambda key, spec: f"{_fmt(p.get(key), spec)} / {_fmt(g.get(key), spec)}"  # noqa: E731
        runs = (p or g).get("runs", 0)
        lines.append(f"| {name} | {runs} | {pair('success_rate', '.0%')} | "
                     f"{pair('median_steps', '.0f')} | {pair('time_ratio', '.3f')} | "
                     f"{pair('collisions_per_step', '.2f')} | {pair('replans', '.2f')} |")
    return "\n".join(lines)
