"""`microbot evaluate`: the evaluation suites of docs/method.md §8, policy against greedy."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from microbot.common import (EXECUTOR_HELP, GLOBAL_MAP_OPTION, JSON_HELP, LOCAL_DETOUR_OPTION,
                             MODEL_OPTION, PROXY_OPTION, RAY_ADDRESS_OPTION, REPLAN_EVERY_OPTION,
                             WORKERS_OPTION, check_executor, check_writable_dir, command, emit,
                             fail, loop_config, out, print_whole, progress)

#: ``--controller`` choices and the controllers each one flies.
CONTROLLER_SETS = {
    "policy": ("policy",),
    "greedy": ("greedy",),
    "potential": ("potential",),
    "both": ("policy", "greedy"),
    "all": ("policy", "greedy", "potential"),
}


@command
def evaluate(
    suite: Optional[List[str]] = typer.Option(
        None, "--suite", help="Suite to run (repeatable): free-8, free-flow, free-ratio, "
        "straight, curved, vessel-flow, the sensing suites occluded, blind, lookahead, and "
        "moving (cells carried by the flow), network (branching vessels). Default: all."),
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
        None, "--study", help="Run a study of the paper instead of the suites: fig6 (arrival "
        "time against shortest-path distance in a crowded vessel), s4 (free space, r_vw = 1, "
        "2, 4) or s5 (free space, uniform flow 0, 0.5, 0.8 v_sp)."),
    pairs: int = typer.Option(40, "--pairs", help="fig6: random start/target pairs "
                              "(straight-line distance 10–90 a)."),
    vessel: Optional[Path] = typer.Option(None, "--vessel", help="fig6: the crowded vessel "
                                          "(default data/train-r50-f10.yaml: R 50, L 100, "
                                          "10 % cells)."),
    seed: int = typer.Option(0, "--seed", help="--study: seeds the pairs, flows and runs."),
    max_steps: Optional[int] = typer.Option(None, "--max-steps", help="--study: step budget "
                                            "per run (default fig6 500, s4 200, s5 500)."),
    proxy: str = typer.Option("sight", "--proxy", help=PROXY_OPTION.help + " The suite "
                              "lookahead always flies lookahead."),
    global_map: str = typer.Option("cells", "--global-map", help=GLOBAL_MAP_OPTION.help +
                                   " The suites occluded and blind always plan on the vessel."),
    replan_every: Optional[int] = REPLAN_EVERY_OPTION,
    local_detour: Optional[str] = LOCAL_DETOUR_OPTION,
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
    """
    from planner.evaluation.runner import evaluate_cases, summarise, write_rows
    from planner.evaluation.suites import SUITES

    if controller not in CONTROLLER_SETS:
        fail(f"--controller: expected policy, greedy, potential, both or all "
             f"(got {controller!r})")
    if study is not None or vessel is not None:
        if proxy != "sight":
            fail("--proxy: the studies fly the default proxy rule (sight); drop --proxy")
        if global_map != "cells":
            fail("--global-map: the studies plan around the cells (cells); drop --global-map")
        if replan_every is not None:
            fail("--replan-every: the studies re-plan only when the robot stalls or strays; "
                 "drop --replan-every")
        if local_detour is not None:
            fail("--local-detour: the studies fly each controller as it is; drop --local-detour")
        if backend != "serial" or workers is not None or ray_address is not None:
            fail("--backend/--workers/--ray-address: the studies run serially; drop them")
        return _study(study, suite, seeds, controller, model, spacing, out_dir, pairs, vessel,
                      seed, max_steps, as_json)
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
                       replan_every=replan_every, local_detour=local_detour)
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


DEFAULT_FIG6_VESSEL = "train-r50-f10"  # a bundled scene: found from any folder


def _study(study, suite, seeds, controller, model, spacing, out_dir, pairs, vessel, seed,
           max_steps, as_json) -> None:
    """``--study``: Fig. 6 or the SI's Figs. S4/S5, pictures and tables into --out."""
    from planner.evaluation.studies import STUDIES

    if study is None:
        fail("--vessel: only --study fig6 takes a vessel; add --study fig6")
    if study not in STUDIES:
        fail(f"--study: unknown study {study!r}; choose from {', '.join(STUDIES)}")
    if suite:
        fail("--study and --suite: run either a study or suites, not both")
    if pairs < 1:
        fail(f"--pairs: must be >= 1 (got {pairs})")
    if seed < 0:
        fail(f"--seed: must be >= 0 (got {seed})")
    if seeds is not None and seeds < 1:
        fail(f"--seeds: must be >= 1 (got {seeds})")
    if max_steps is not None and max_steps < 1:
        fail(f"--max-steps: must be >= 1 (got {max_steps})")
    if spacing <= 0:
        fail(f"--spacing: must be > 0 (got {spacing})")
    if vessel is not None and study != "fig6":
        fail(f"--vessel: --study {study} runs in free space; only fig6 takes a vessel")
    check_writable_dir(out_dir)
    controllers = CONTROLLER_SETS[controller]
    policy = None
    if "policy" in controllers:
        from planner.local.policy_io import load_policy

        policy = load_policy(model)  # a missing or corrupt model fails now, not an hour in
    with progress(as_json) as bar:
        if study == "fig6":
            from microbot.scenes import build_world, refuse_moving_cells
            from planner.config import load_scene
            from planner.evaluation.studies import FIG6_BUDGET, run_fig6

            spec = load_scene(vessel or DEFAULT_FIG6_VESSEL)
            refuse_moving_cells(spec, "evaluate --study fig6")
            if spec.vessel.kind == "free":
                fail(f"--vessel {vessel}: fig6 needs a vessel with cells, not free space")
            world = build_world(spec, as_json)
            task = bar.add_task("fig6 pairs", total=pairs)
            result = run_fig6(world, spec, controllers, policy, pairs=pairs, seed=seed,
                              max_steps=max_steps or FIG6_BUDGET, spacing=spacing,
                              on_result=lambda k: bar.update(task, completed=k))
            result["vessel"] = str(vessel or DEFAULT_FIG6_VESSEL)
        else:
            from planner.evaluation.studies import run_free_study

            runs = seeds or 5
            task = bar.add_task(f"{study} runs", total=3 * len(controllers) * (8 + runs))
            result = run_free_study(study, controllers, policy, runs=runs, seed=seed,
                                    max_steps=max_steps,
                                    on_result=lambda k: bar.update(task, completed=k))
    outputs = {}
    if out_dir is not None:
        outputs = _write_study(study, result, controllers, out_dir)
    report = {k: v for k, v in result.items() if k != "tracks"}
    report.update(study=study, controllers=list(controllers), outputs=outputs)
    if study == "fig6":
        report["slope"] = result["fits"][0]["slope"]
        report["pairs"] = result["rows"]
    emit(report, as_json, _render_study)


def _write_study(study: str, result: dict, controllers, out_dir: Path) -> dict:
    import json

    from planner.util.jsonsafe import json_safe
    from planner.util.atomic import staged_directory
    from planner.io.study_pictures import (plot_fig6, plot_free_grid, write_fig6_csv,
                                           write_free_csvs)

    names = {}
    with staged_directory(out_dir) as stage:
        if study == "fig6":
            names = {"picture": "fig6.png", "table": "fig6.csv"}
            plot_fig6(result, stage / names["picture"])
            write_fig6_csv(stage / names["table"], result)
        else:
            names = {"table": f"{study}.csv", "tracks": f"{study}-tracks.csv"}
            write_free_csvs(stage / names["table"], stage / names["tracks"], result)
            for name in controllers:
                names[f"picture_{name}"] = f"{study}-{name}.png"
                plot_free_grid(result, name, stage / names[f"picture_{name}"])
        names["summary"] = "summary.json"
        report = {k: v for k, v in result.items() if k != "tracks"}
        (stage / names["summary"]).write_text(json.dumps(json_safe(report), indent=1,
                                                         allow_nan=False, default=float))
    return {k: str(Path(out_dir) / v) for k, v in names.items()}


def _render_study(r: dict) -> None:
    from rich.table import Table

    fmt = lambda x, f: "—" if x is None or x != x else format(x, f)  # noqa: E731
    if r["study"] == "fig6":
        t = Table(title=f"microbot evaluate --study fig6 ({r['vessel']})")
        for col in ("controller", "runs", "reached", "slope (τ/a)", "intercept (τ)", "R²",
                    "speed (a/τ)"):
            t.add_column(col, justify="left" if col == "controller" else "right")
        for f in r["fits"]:
            t.add_row(f["controller"], str(f["runs"]), str(f["n"]), fmt(f["slope"], ".5f"),
                      fmt(f["intercept"], ".3f"), fmt(f["r2"], ".3f"), fmt(f["speed"], ".1f"))
        t.caption = f"lower bound: 1 / v_sp = {r['lower_bound_slope']:.5f} τ/a"
    else:
        t = Table(title=f"microbot evaluate --study {r['study']} ({r['max_steps']} steps a run)")
        for col in ("setting", "controller", "runs", "success", "median arrival (τ)",
                    "mean distance held (a)"):
            t.add_column(col, justify="left" if col in ("setting", "controller") else "right")
        for s in r["summary"]:
            t.add_row(s["setting"], s["controller"], str(s["runs"]),
                      fmt(s["success_rate"], ".0%"), fmt(s["median_arrival_time"], ".3f"),
                      fmt(s["mean_hold_distance"], ".2f"))
    print_whole(t)
    for name, path in r["outputs"].items():
        out.print(f"{name}: {path}")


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
