"""`microbot evaluate`: the evaluation suites of docs/method.md §8, policy against greedy.

``evaluate --study NAME`` is an alias of ``microbot study NAME`` (:mod:`microbot.commands.study`),
kept so that the commands written before that command existed still run."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from microbot.commands.study import (PAIRS_HELP, STUDY_HELP, STUDY_MAX_STEPS_HELP,
                                     STUDY_SEED_HELP, STUDY_VESSEL_HELP, run_study)
from microbot.common import (CONTROLLER_SETS, EXECUTOR_HELP, FLOW_KNOWLEDGE_OPTION,
                             GLOBAL_MAP_OPTION, JSON_HELP, LOCAL_DETOUR_OPTION, MODEL_OPTION,
                             PROXY_OPTION, RAY_ADDRESS_OPTION, REPLAN_EVERY_OPTION, WORKERS_OPTION,
                             check_executor, check_writable_dir, command, emit, fail, loop_config,
                             out, print_whole, progress)


@command
def evaluate(
    suite: Optional[List[str]] = typer.Option(
        None, "--suite", help="Suite to run (repeatable): free-8, free-flow, free-ratio, "
        "straight, curved, vessel-flow, the sensing suites occluded, blind, lookahead, and "
        "moving (cells carried by the flow), network (branching vessels), and the suites of "
        "lab conditions pulsatile (a pulsing flow), tracking (a robot seen late and noisily), "
        "estimated-flow (a flow the controllers estimate, or do not know). Default: all."),
    seeds: Optional[int] = typer.Option(None, "--seeds", help="Runs per configuration "
                                        "(default: the protocol's 5, 10 or 20)."),
    controller: str = typer.Option("both", "--controller", help="policy, greedy, potential, "
                                   "both (policy and greedy) or all (the three)."),
    model: Optional[Path] = MODEL_OPTION,
    spacing: float = typer.Option(1.0, "--spacing", help="Lattice spacing h of the global "
                                  "layer, a."),
    out_dir: Optional[Path] = typer.Option(None, "--out", help="Folder for runs.csv (one row "
                                           "per run) and summary.json; with --study, the "
                                           "study's pictures and tables."),
    study: Optional[str] = typer.Option(
        None, "--study", help="Alias of `microbot study NAME` (prefer that): run a study of "
        "the paper instead of the suites, with the options marked --study. " + STUDY_HELP),
    pairs: int = typer.Option(40, "--pairs", help="--study: " + PAIRS_HELP),
    vessel: Optional[Path] = typer.Option(None, "--vessel", help="--study: " + STUDY_VESSEL_HELP),
    seed: int = typer.Option(0, "--seed", help="--study: " + STUDY_SEED_HELP),
    max_steps: Optional[int] = typer.Option(None, "--max-steps",
                                            help="--study: " + STUDY_MAX_STEPS_HELP),
    proxy: str = typer.Option("sight", "--proxy", help=PROXY_OPTION.help + " The suite "
                              "lookahead always flies lookahead."),
    global_map: str = typer.Option("cells", "--global-map", help=GLOBAL_MAP_OPTION.help +
                                   " The suites occluded and blind always plan on the vessel."),
    replan_every: Optional[int] = REPLAN_EVERY_OPTION,
    local_detour: Optional[str] = LOCAL_DETOUR_OPTION,
    flow_knowledge: str = FLOW_KNOWLEDGE_OPTION,
    backend: str = typer.Option("serial", "--backend", help=EXECUTOR_HELP),
    workers: Optional[int] = WORKERS_OPTION,
    ray_address: Optional[str] = RAY_ADDRESS_OPTION,
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Run the evaluation protocol: success rate (within 2 a of the target in the step
    budget, noise on), median steps, mean time ratio and collisions per step, per suite and
    controller.

    Every case rebuilds its scene from its seed (cell layout seed 1000 + i, noise seed i), so
    runs are reproducible; every controller flies the same scenes and plans. Each row also
    gives turn_per_step (mean angle between consecutive headings, rad) and pushes per run.

    --study NAME runs a study of the paper instead: an alias of `microbot study NAME`, which
    is the command to prefer.
    """
    from planner.evaluation.runner import evaluate_cases, summarise, write_rows
    from planner.evaluation.suites import SUITES

    if controller not in CONTROLLER_SETS:
        fail(f"--controller: expected policy, greedy, potential, both or all "
             f"(got {controller!r})")
    if study is not None or vessel is not None:
        return _study_alias(study, suite, seeds, controller, model, spacing, out_dir, pairs,
                            vessel, seed, max_steps, as_json,
                            suite_options={"--proxy": proxy != "sight",
                                           "--global-map": global_map != "cells",
                                           "--replan-every": replan_every is not None,
                                           "--local-detour": local_detour is not None,
                                           "--flow-knowledge": flow_knowledge != "exact",
                                           "--backend": backend != "serial",
                                           "--workers": workers is not None,
                                           "--ray-address": ray_address is not None})
    if max_steps is not None:
        fail("--max-steps: sets a study's budget; the suites keep the protocol's budgets")
    names = list(suite) if suite else list(SUITES)
    for name in names:
        if name not in SUITES:
            fail(f"--suite: unknown suite {name!r}; choose from {', '.join(SUITES)}")
    if seeds is not None and seeds < 1:
        fail(f"--seeds: must be >= 1 (got {seeds})")
    check_executor(backend, workers)
    loop = loop_config(spacing=spacing, proxy=proxy, global_map=global_map,
                       replan_every=replan_every, local_detour=local_detour,
                       flow_knowledge=flow_knowledge)
    check_writable_dir(out_dir)
    controllers = CONTROLLER_SETS[controller]
    if "policy" in controllers:
        from planner.local.policy_io import load_policy

        load_policy(model)  # a missing or corrupt model fails now, not an hour in
    cases = [c for name in names for c in SUITES[name].cases(seeds)]
    with progress(as_json) as bar:
        task = bar.add_task("evaluating", total=len(cases))
        rows = evaluate_cases(cases, controllers, str(model) if model else None, loop,
                              on_result=lambda _: bar.advance(task), backend=backend,
                              workers=workers, ray_address=ray_address)
    result = {"suites": summarise(rows)}
    if out_dir is not None:
        import json

        from planner.util.atomic import staged_directory

        with staged_directory(out_dir) as stage:
            write_rows(rows, stage / "runs.csv")
            (stage / "summary.json").write_text(json.dumps(result, indent=2, default=float))
        result["outputs"] = {"runs": str(out_dir / "runs.csv"),
                             "summary": str(out_dir / "summary.json")}
    emit(result, as_json, _render)


def _study_alias(study, suite, seeds, controller, model, spacing, out_dir, pairs, vessel, seed,
                 max_steps, as_json, suite_options: dict) -> None:
    """``evaluate --study NAME``: ``microbot study NAME``, once no option of the suites alone
    was given (``suite_options``: option → whether it was given); those are refused, not
    dropped, because ``study`` has none of them."""
    for option, given in suite_options.items():
        if given:
            fail(f"{option}: the studies do not take it (it sets how the suites fly); drop it, "
                 f"or run `microbot study {study or 'NAME'}`, which has only the studies' "
                 f"options")
    if study is None:
        fail("--vessel: only the study fig6 takes a vessel; add --study fig6 (or run "
             "`microbot study fig6 --vessel F`)")
    if suite:
        fail("--study and --suite: run either a study or suites, not both")
    run_study(study, seeds=seeds, controller=controller, model=model, spacing=spacing,
              out_dir=out_dir, pairs=pairs, vessel=vessel, seed=seed, max_steps=max_steps,
              as_json=as_json, name_option="--study")


def _render(r: dict) -> None:
    from rich.table import Table

    from rich import box

    t = Table(title="microbot evaluate", box=box.SIMPLE_HEAD, padding=(0, 1))
    t.add_column("suite", no_wrap=True)
    t.add_column("ctrl", no_wrap=True)
    paired = any("vs_greedy" in s for s in r["suites"])
    columns = ("runs", "success", "steps", "t ratio", "coll/step", "replans", "turn/step")
    for col in columns + (("vs greedy",) if paired else ()):
        t.add_column(col, justify="right", no_wrap=True)
    fmt = lambda x, f: "—" if x is None or x != x else format(x, f)  # noqa: E731
    for s in r["suites"]:
        cells = [s["name"], s["controller"], str(s["runs"]), fmt(s["success_rate"], ".0%"),
                 fmt(s["median_steps"], ".0f"), fmt(s["time_ratio"], ".3f"),
                 fmt(s["collisions_per_step"], ".3f"), fmt(s["replans"], ".2f"),
                 fmt(s.get("turn_per_step"), ".3f")]
        if paired:
            cells.append(_versus(s.get("vs_greedy"), fmt))
        t.add_row(*cells)
    print_whole(t)
    out.print("steps: median of successful runs; t ratio: steps × control_dt × v_sp / shortest "
              "path (1 = ideal); coll/step: reverted substeps per control step; turn/step: "
              "mean angle between consecutive headings, rad"
              + ("; vs greedy: arrivals gained over the same cases, and Δ t ratio, the mean "
                 "of (this − greedy) over the cases both reached ± its standard error "
                 "(negative: sooner)" if paired else ""))


def _versus(v: dict | None, fmt) -> str:
    """``+3 arrivals, -0.030 ± 0.010``: the paired comparison with greedy, for the table."""
    if v is None:
        return ""
    parts = [f"{v['more_arrivals']:+d} arrivals"] if v["more_arrivals"] else []
    if v["pairs"]:
        parts.append(f"{fmt(v['time_ratio_diff'], '+.3f')} ± "
                     f"{fmt(v['time_ratio_diff_se'], '.3f')}")
    return ", ".join(parts)
