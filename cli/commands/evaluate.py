"""`microbot evaluate`: the evaluation suites of SPEC §8, policy against greedy."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from cli.common import JSON_HELP, check_writable_dir, command, emit, fail, out, progress


@command
def evaluate(
    suite: Optional[List[str]] = typer.Option(
        None, "--suite", help="Suite to run (repeatable): free-8, free-flow, free-ratio, "
        "straight, curved, vessel-flow. Default: all."),
    seeds: Optional[int] = typer.Option(None, "--seeds", help="Runs per configuration "
                                        "(default: the protocol's 5, 10 or 20)."),
    controller: str = typer.Option("both", "--controller", help="policy, greedy or both."),
    model: Optional[Path] = typer.Option(None, "--model", help="Policy file (default: the "
                                         "shipped models/policy.safetensors)."),
    spacing: float = typer.Option(1.0, "--spacing", help="Lattice spacing h of the global "
                                  "layer, a."),
    out_dir: Optional[Path] = typer.Option(None, "--out", help="Folder for runs.csv (one row "
                                           "per run) and summary.json."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Run the evaluation protocol: success rate (within 2 a of the target in the step
    budget, noise on), median steps, mean time ratio and collisions per step, per suite and
    controller.

    Every case rebuilds its scene from its seed (cell layout seed 1000 + i, noise seed i), so
    runs are reproducible; both controllers fly the same scenes and plans.
    """
    from planner.evaluation.runner import evaluate_cases, summarise, write_rows
    from planner.evaluation.suites import SUITES

    names = list(suite) if suite else list(SUITES)
    for name in names:
        if name not in SUITES:
            fail(f"--suite: unknown suite {name!r}; choose from {', '.join(SUITES)}")
    if seeds is not None and seeds < 1:
        fail(f"--seeds: must be >= 1 (got {seeds})")
    if controller not in ("policy", "greedy", "both"):
        fail(f"--controller: expected policy, greedy or both (got {controller!r})")
    if spacing <= 0:
        fail(f"--spacing: must be > 0 (got {spacing})")
    check_writable_dir(out_dir)
    controllers = ("policy", "greedy") if controller == "both" else (controller,)
    if "policy" in controllers:
        from planner.local.policy_io import load_policy

        load_policy(model)  # a missing or corrupt model fails now, not an hour in
    cases = [c for name in names for c in SUITES[name].cases(seeds)]
    with progress() as bar:
        task = bar.add_task("evaluating", total=len(cases))
        rows = evaluate_cases(cases, controllers, str(model) if model else None, spacing,
                              on_result=lambda _: bar.advance(task))
    result = {"suites": summarise(rows)}
    if out_dir is not None:
        import json

        from planner.io.atomic import staged_directory

        with staged_directory(out_dir) as stage:
            write_rows(rows, stage / "runs.csv")
            (stage / "summary.json").write_text(json.dumps(result, indent=2, default=float))
        result["outputs"] = {"runs": str(out_dir / "runs.csv"),
                             "summary": str(out_dir / "summary.json")}
    emit(result, as_json, _render)


def _render(r: dict) -> None:
    from rich.table import Table

    t = Table(title="microbot evaluate")
    for col in ("suite", "controller", "runs", "success", "median steps", "time ratio",
                "collisions/step", "re-plans/run"):
        t.add_column(col, justify="left" if col in ("suite", "controller") else "right")
    fmt = lambda x, f: "—" if x is None or x != x else format(x, f)  # noqa: E731
    for s in r["suites"]:
        t.add_row(s["name"], s["controller"], str(s["runs"]), fmt(s["success_rate"], ".0%"),
                  fmt(s["median_steps"], ".0f"), fmt(s["time_ratio"], ".3f"),
                  fmt(s["collisions_per_step"], ".3f"), fmt(s["replans"], ".2f"))
    out.print(t)
