"""`microbot study fig6|s4|s5`: the paper's Fig. 6 and the SI's Figs. S4/S5, pictures and
tables (docs/method.md §8). ``evaluate --study NAME`` is an alias of this command."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from microbot.common import (CONTROLLER_SETS, JSON_HELP, MODEL_OPTION, check_writable_dir,
                             command, emit, fail, out, print_whole, progress)

STUDY_HELP = ("fig6 (arrival time against shortest-path distance in a crowded vessel), s4 "
              "(free space, r_vw = 1, 2, 4) or s5 (free space, uniform flow 0, 0.5, 0.8 v_sp).")
PAIRS_HELP = "fig6: random start/target pairs (straight-line distance 10–90 a)."
STUDY_VESSEL_HELP = ("fig6: the crowded vessel (default data/train-r50-f10.yaml: R 50, L 100, "
                     "10 % cells).")
STUDY_SEED_HELP = "Seeds the pairs, flows and runs."
STUDY_MAX_STEPS_HELP = "Step budget per run (default fig6 500, s4 200, s5 500)."
STUDY_SEEDS_HELP = "s4, s5: runs to the localisation target per setting (default 5)."
STUDY_OUT_HELP = "Folder for the study's pictures and tables, and summary.json."

DEFAULT_FIG6_VESSEL = "train-r50-f10"  # a bundled scene: found from any folder


@command
def study(
    name: str = typer.Argument(..., metavar="NAME", help=STUDY_HELP),
    seeds: Optional[int] = typer.Option(None, "--seeds", help=STUDY_SEEDS_HELP),
    controller: str = typer.Option("both", "--controller", help="policy, greedy, potential, "
                                   "both (policy and greedy) or all (the three)."),
    model: Optional[Path] = MODEL_OPTION,
    spacing: float = typer.Option(1.0, "--spacing", help="Lattice spacing h of the global "
                                  "layer, a."),
    out_dir: Optional[Path] = typer.Option(None, "--out", help=STUDY_OUT_HELP),
    pairs: int = typer.Option(40, "--pairs", help=PAIRS_HELP),
    vessel: Optional[Path] = typer.Option(None, "--vessel", help=STUDY_VESSEL_HELP),
    seed: int = typer.Option(0, "--seed", help=STUDY_SEED_HELP),
    max_steps: Optional[int] = typer.Option(None, "--max-steps", help=STUDY_MAX_STEPS_HELP),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Run one of the paper's studies, fig6, s4 or s5: its runs, pictures and tables.

    fig6 is the paper's Fig. 6, s4 and s5 the SI's Figs. S4 and S5 (docs/method.md §8).
    Every controller flies the same pairs or runs, each with the loop as it stands (the sight
    proxy rule, a plan around the cells, re-plans only when the robot stalls or strays, each
    controller's own local detour), serially. With --out: the pictures, the tables (fig6.csv;
    s4.csv and s4-tracks.csv, s5 likewise) and summary.json.
    """
    run_study(name, seeds=seeds, controller=controller, model=model, spacing=spacing,
              out_dir=out_dir, pairs=pairs, vessel=vessel, seed=seed, max_steps=max_steps,
              as_json=as_json)


def run_study(name: Optional[str], *, seeds: Optional[int], controller: str,
              model: Optional[Path], spacing: float, out_dir: Optional[Path], pairs: int,
              vessel: Optional[Path], seed: int, max_steps: Optional[int], as_json: bool,
              name_option: str = "NAME") -> None:
    """Check the options, run the study ``name`` and print (and with ``out_dir`` write) it.

    ``name_option`` is how the command that called names the study in its messages (``NAME``
    for ``study``, ``--study`` for the ``evaluate --study`` alias).
    """
    from planner.evaluation.studies import STUDIES

    if name not in STUDIES:
        fail(f"{name_option}: unknown study {name!r}; choose from {', '.join(STUDIES)}")
    if controller not in CONTROLLER_SETS:
        fail(f"--controller: expected policy, greedy, potential, both or all "
             f"(got {controller!r})")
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
    if vessel is not None and name != "fig6":
        fail(f"--vessel: {name} runs in free space; only fig6 takes a vessel")
    check_writable_dir(out_dir)
    controllers = CONTROLLER_SETS[controller]
    policy = None
    if "policy" in controllers:
        from planner.local.policy_io import load_policy

        policy = load_policy(model)  # a missing or corrupt model fails now, not an hour in
    with progress(as_json) as bar:
        if name == "fig6":
            from microbot.scenes import build_world, refuse_moving_cells
            from planner.config import load_scene
            from planner.evaluation.studies import FIG6_BUDGET, run_fig6

            spec = load_scene(vessel or DEFAULT_FIG6_VESSEL)
            refuse_moving_cells(spec, "study fig6")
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
            task = bar.add_task(f"{name} runs", total=3 * len(controllers) * (8 + runs))
            result = run_free_study(name, controllers, policy, runs=runs, seed=seed,
                                    max_steps=max_steps,
                                    on_result=lambda k: bar.update(task, completed=k))
    outputs = {}
    if out_dir is not None:
        outputs = _write_study(name, result, controllers, out_dir)
    report = {k: v for k, v in result.items() if k != "tracks"}
    report.update(study=name, controllers=list(controllers), outputs=outputs)
    if name == "fig6":
        report["slope"] = result["fits"][0]["slope"]
        report["pairs"] = result["rows"]
    emit(report, as_json, _render)


def _write_study(name: str, result: dict, controllers, out_dir: Path) -> dict:
    import json

    from planner.util.jsonsafe import json_safe
    from planner.util.atomic import staged_directory
    from planner.io.study_pictures import (plot_fig6, plot_free_grid, write_fig6_csv,
                                           write_free_csvs)

    names = {}
    with staged_directory(out_dir) as stage:
        if name == "fig6":
            names = {"picture": "fig6.png", "table": "fig6.csv"}
            plot_fig6(result, stage / names["picture"])
            write_fig6_csv(stage / names["table"], result)
        else:
            names = {"table": f"{name}.csv", "tracks": f"{name}-tracks.csv"}
            write_free_csvs(stage / names["table"], stage / names["tracks"], result)
            for controller in controllers:
                names[f"picture_{controller}"] = f"{name}-{controller}.png"
                plot_free_grid(result, controller, stage / names[f"picture_{controller}"])
        names["summary"] = "summary.json"
        report = {k: v for k, v in result.items() if k != "tracks"}
        (stage / names["summary"]).write_text(json.dumps(json_safe(report), indent=1,
                                                         allow_nan=False, default=float))
    return {k: str(Path(out_dir) / v) for k, v in names.items()}


def _render(r: dict) -> None:
    from rich.table import Table

    fmt = lambda x, f: "—" if x is None or x != x else format(x, f)  # noqa: E731
    if r["study"] == "fig6":
        t = Table(title=f"microbot study fig6 ({r['vessel']})")
        for col in ("controller", "runs", "reached", "slope (τ/a)", "intercept (τ)", "R²",
                    "speed (a/τ)"):
            t.add_column(col, justify="left" if col == "controller" else "right")
        for f in r["fits"]:
            t.add_row(f["controller"], str(f["runs"]), str(f["n"]), fmt(f["slope"], ".5f"),
                      fmt(f["intercept"], ".3f"), fmt(f["r2"], ".3f"), fmt(f["speed"], ".1f"))
        t.caption = f"lower bound: 1 / v_sp = {r['lower_bound_slope']:.5f} τ/a"
    else:
        t = Table(title=f"microbot study {r['study']} ({r['max_steps']} steps a run)")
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
