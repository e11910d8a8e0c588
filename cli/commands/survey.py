"""`microbot survey`: fly a tour that brings the whole vessel into the sensor's view."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from microbot.common import (CONTROLLER_OPTION, EXECUTOR_HELP, FLOW_KNOWLEDGE_OPTION,
                             GLOBAL_MAP_OPTION, JSON_HELP, LOCAL_DETOUR_OPTION, LOOKAHEAD_OPTION,
                             MODEL_OPTION, MOVIE_OPTION, PROXY_OPTION, RAY_ADDRESS_OPTION,
                             REPLAN_EVERY_OPTION, SEED_OPTION, SPACING_OPTION, VESSEL_HELP,
                             WORKERS_OPTION, check_choice, check_executor, check_flight,
                             check_positive, check_writable_dir, command, emit, fail, loop_config,
                             out, parse_vector, progress)
from microbot.scenes import build_world, refuse_moving_cells, scene_with_overrides


@command
def survey(
    vessel: Path = typer.Option(..., "--vessel", help=VESSEL_HELP),
    seed: int = SEED_OPTION,
    max_steps: int = typer.Option(3000, "--max-steps", help="Control-step budget of the "
                                  "whole survey (each step lasts robot.control_dt τ)."),
    pattern: str = typer.Option("tour", "--pattern", help="tour (lattice waypoints a sensor "
                                "width apart, ordered into a short tour) or helix (concentric "
                                "helices about the axis, like the SI's Movie S4)."),
    controller: str = CONTROLLER_OPTION,
    model: Optional[Path] = MODEL_OPTION,
    start: Optional[str] = typer.Option(None, "--start", help="X,Y,Z in a (default: the "
                                        "scene's start)."),
    waypoint_spacing: Optional[float] = typer.Option(
        None, "--waypoint-spacing", help="Largest distance between neighbouring waypoints, a "
        "(default: the sensor's width 27.5 a for the tour, 19.4 a for the helix)."),
    visit_radius: float = typer.Option(3.0, "--visit-radius", help="A waypoint is visited "
                                       "when the robot comes this close, a."),
    spacing: float = SPACING_OPTION,
    lookahead: float = LOOKAHEAD_OPTION,
    proxy: str = PROXY_OPTION,
    global_map: str = GLOBAL_MAP_OPTION,
    replan_every: Optional[int] = REPLAN_EVERY_OPTION,
    local_detour: Optional[str] = LOCAL_DETOUR_OPTION,
    flow_knowledge: str = FLOW_KNOWLEDGE_OPTION,
    out_dir: Optional[Path] = typer.Option(None, "--out", help="Folder for trajectory.csv, "
                                           "waypoints.csv, tour.csv, summary.json, survey.png, "
                                           "scene.glb and view.html (interactive 3D)."),
    movie: bool = MOVIE_OPTION,
    seeds: Optional[int] = typer.Option(None, "--seeds", help="Survey once per seed, seeds "
                                        "--seed … --seed + N − 1, and report the means (the "
                                        "survey keys), the worst coverage and time ratio, and "
                                        "every run; with --out: runs.csv and summary.json."),
    backend: str = typer.Option("serial", "--backend", help="--seeds: " + EXECUTOR_HELP),
    workers: Optional[int] = WORKERS_OPTION,
    ray_address: Optional[str] = RAY_ADDRESS_OPTION,
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Survey a vessel: visit waypoints chosen so that every part of its free volume comes
    inside the robot's 27.5 a sensor cube, in a short tour planned on lattice shortest
    paths, flown with the hierarchical loop.

    coverage is the fraction of the feasible lattice nodes that fell inside at least one
    sensor frame the robot took; lower_bound_time is the tour's shortest-path length over
    v_sp, the time a robot that never turns, bumps or drifts would need. Lengths in a, times
    in τ.
    """
    from planner.survey import PATTERNS, SurveyConfig, SurveyError, run_survey

    check_choice(pattern, PATTERNS, "--pattern")
    check_flight(controller, max_steps, seed, movie, out_dir)
    loop = loop_config(lookahead=lookahead, spacing=spacing, proxy=proxy, global_map=global_map,
                       replan_every=replan_every, local_detour=local_detour,
                       flow_knowledge=flow_knowledge)
    for value, name in ((waypoint_spacing, "--waypoint-spacing"),
                        (visit_radius, "--visit-radius")):
        check_positive(value, name)
    check_executor(backend, workers)
    if seeds is not None and seeds < 1:
        fail(f"--seeds: must be >= 1 (got {seeds})")
    if seeds is None and (backend != "serial" or workers is not None):
        fail("--backend/--workers: spread a sweep over seeds; add --seeds N")
    if seeds is not None and movie:
        fail("--movie: films one survey; drop --seeds (or run the seed you want alone)")
    check_writable_dir(out_dir)
    config = SurveyConfig(pattern=pattern, max_steps=max_steps,
                          waypoint_spacing=waypoint_spacing, visit_radius=visit_radius, loop=loop)
    try:
        config.validate()
    except SurveyError as exc:  # name the option as the user typed it
        fail(f"--{exc}")
    spec = scene_with_overrides(vessel, parse_vector(start, "--start"))
    refuse_moving_cells(spec, "survey")
    if spec.vessel.kind == "free":
        fail(f"--vessel {vessel}: free space is unbounded, there is no volume to survey; "
             "give a vessel (straight, curved, network, tree or mesh)")
    policy = None
    if controller == "policy":
        from planner.local.policy_io import load_policy

        policy = load_policy(model)  # before any slow work: a missing model fails fast
    if seeds is not None:
        return _sweep(spec, vessel, list(range(seed, seed + seeds)), controller, model, config,
                      out_dir, backend, workers, ray_address, as_json)
    world = build_world(spec, as_json)
    with progress(as_json) as bar:
        task = bar.add_task("planning the survey", total=max_steps)
        result = run_survey(world, spec, controller, policy, seed=seed, config=config,
                            on_step=lambda k: bar.update(task, completed=k),
                            on_stage=lambda s: bar.update(task, description=s))
    summary = {**result.summary(), "scene": str(vessel)}
    outputs = {}
    if out_dir is not None:
        from planner.io.survey_outputs import write_survey_outputs

        outputs = write_survey_outputs(out_dir, world, result, summary, spec.robot.control_dt,
                                       movie=movie)
    emit({**summary, "outputs": outputs}, as_json, _render)


def _sweep(spec, vessel, seed_list, controller, model, config, out_dir, backend, workers,
           ray_address, as_json) -> None:
    """``--seeds N``: one survey per seed on any executor, means and every run."""
    from planner.evaluation.sweeps import survey_sweep

    with progress(as_json) as bar:
        task = bar.add_task(f"surveying ({len(seed_list)} seeds)", total=len(seed_list))
        result = survey_sweep(spec, seed_list, controller, str(model) if model else None,
                              config, backend, workers, ray_address,
                              on_result=lambda _: bar.advance(task))
    result["scene"] = str(vessel)
    outputs = {}
    if out_dir is not None:
        from planner.io.survey_outputs import write_survey_sweep

        outputs = write_survey_sweep(out_dir, result)
    emit({**result, "outputs": outputs}, as_json, _render_sweep)


def _render_sweep(r: dict) -> None:
    from rich.table import Table

    t = Table(title=f"survey ({r['pattern']}, {r['controller']}), {len(r['runs'])} seeds; "
                    f"lower bound LB {_num(r['lower_bound_time'])} τ")
    for col in ("seed", "coverage", "visited", "steps", "time τ", "time/LB", "collisions",
                "re-plans"):
        t.add_column(col, justify="right")
    for run in r["runs"]:
        t.add_row(str(run["seed"]), f"{100 * run['coverage']:.2f} %",
                  f"{run['visited']} / {run['waypoints']}", str(run["steps"]),
                  f"{run['time']:.3g}", _num(run["time_ratio"], ".3f"), str(run["collisions"]),
                  str(run["replans"]))
    t.add_row("mean", f"{100 * r['coverage']:.2f} %", f"{r['visited']:.1f}", f"{r['steps']:.0f}",
              f"{r['time']:.3g}", _num(r["time_ratio"], ".3f"), "", "", style="bold")
    out.print(t)
    out.print(f"worst coverage {100 * r['min_coverage']:.2f} %, worst time ratio "
              f"{_num(r['max_time_ratio'], '.3f')}")
    for name, path in r["outputs"].items():
        out.print(f"wrote {path}")


def _num(x, spec: str = ".3g") -> str:
    return "—" if x is None else format(x, spec)


def _render(r: dict) -> None:
    from rich.table import Table

    t = Table(title=f"microbot survey ({r['pattern']}, {r['controller']} controller)",
              show_header=False)
    t.add_row("coverage", f"{100 * r['coverage']:.2f} % of the feasible volume "
              f"({r['covered_nodes']:,} of {r['nodes']:,} lattice nodes)")
    t.add_row("waypoints visited", f"{r['visited']} / {r['waypoints']}")
    t.add_row("steps / time", f"{r['steps']} / {r['time']:.3g} τ")
    lb = r["lower_bound_time"]
    t.add_row("lower bound", "—" if lb is None else
              f"{lb:.3g} τ (tour of {r['tour_length']:.4g} a at v_sp)")
    t.add_row("time / lower bound", "—" if r["time_ratio"] is None else f"{r['time_ratio']:.3f}")
    t.add_row("collisions / re-plans", f"{r['collisions']} / {r['replans']}")
    for name, path in r["outputs"].items():
        t.add_row(name, path)
    out.print(t)
