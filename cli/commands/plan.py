"""`microbot plan`: the hierarchical planner end to end."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import typer

from microbot.common import (CONTROLLER_OPTION, FLOW_KNOWLEDGE_OPTION, GLOBAL_MAP_OPTION,
                             GLOBAL_MODE_OPTION, JSON_HELP, LOCAL_DETOUR_OPTION,
                             LOOKAHEAD_OPTION, MODEL_OPTION, MOVIE_OPTION,
                             PROXY_OPTION, REPLAN_EVERY_OPTION, SEED_OPTION, SPACING_OPTION,
                             VESSEL_HELP, check_flight, check_writable_dir, command, emit, fail,
                             loop_config, out, parse_vector, progress, report_error)
from microbot.scenes import (build_for_route, global_summary, layout_endpoints, route_planner,
                             scene_with_overrides, warn_unverified)


@command
def plan(
    vessel: Path = typer.Option(..., "--vessel", help=VESSEL_HELP),
    start: Optional[str] = typer.Option(None, "--start", help="X,Y,Z in a (default: the "
                                        "scene's start)."),
    target: Optional[str] = typer.Option(None, "--target", help="X,Y,Z in a (default: the "
                                         "scene's target)."),
    seed: int = SEED_OPTION,
    max_steps: int = typer.Option(800, "--max-steps", help="Control-step budget (each step "
                                  "lasts robot.control_dt τ)."),
    controller: str = CONTROLLER_OPTION,
    model: Optional[Path] = MODEL_OPTION,
    out_dir: Optional[Path] = typer.Option(
        None, "--out", help="Folder for trajectory.csv, path.csv, summary.json, plan.png, "
        "scene.glb and view.html (interactive 3D)."),
    movie: bool = MOVIE_OPTION,
    spacing: float = SPACING_OPTION,
    lookahead: float = LOOKAHEAD_OPTION,
    proxy: str = PROXY_OPTION,
    global_map: str = GLOBAL_MAP_OPTION,
    replan_every: Optional[int] = REPLAN_EVERY_OPTION,
    local_detour: Optional[str] = LOCAL_DETOUR_OPTION,
    flow_knowledge: str = FLOW_KNOWLEDGE_OPTION,
    global_mode: str = GLOBAL_MODE_OPTION,
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Plan a route with the global lattice, then fly it with the local controller.

    The global layer finds the shortest path on a 26-neighbour lattice of feasible robot
    positions and a clearance-aware guide; every control step the local controller steers
    toward the guide point ℓ ahead; the robot re-plans when it stalls or strays. Success is
    coming within 2 a of the target. Lengths in a, times in τ; time_ratio is
    steps × control_dt × v_sp / path_length (1 = the physical limit); turn_per_step is the
    mean angle between consecutive headings, rad; detour_steps counts the steps in which the
    local detour flew a sub-goal round what the sensor showed on the way. With --global-map
    vessel the lattice and its path ignore the cells (path_length is then the length through
    them).
    """
    from planner.hierarchy import run_hierarchical

    check_flight(controller, max_steps, seed, movie, out_dir)
    loop = loop_config(max_steps=max_steps, lookahead=lookahead, spacing=spacing, proxy=proxy,
                       global_map=global_map, replan_every=replan_every,
                       local_detour=local_detour,
                       flow_knowledge=flow_knowledge)
    check_writable_dir(out_dir)
    spec = scene_with_overrides(vessel, parse_vector(start, "--start"),
                                parse_vector(target, "--target"))
    policy = None
    if controller == "policy":
        from planner.local.policy_io import load_policy

        policy = load_policy(model)  # before any slow work: a bad model fails fast
    setup = build_for_route(spec, as_json, global_mode, spacing)
    world = setup.world
    if world is None:  # windows: check the target among its own blocks' cells, before flying
        from planner.global_planner.windows import target_world

        world = target_world(setup.vessel, spec.rbc, spec.target, layout_endpoints(spec))
    reason = world.why_infeasible(spec.target)
    if reason:
        fail(f"target {tuple(spec.target)} is {reason}")
    with progress(as_json) as bar:
        # The lattice and Dijkstra come first (seconds on big vessels), then the flight.
        task = bar.add_task("planning the global path", total=max_steps)
        flying = dict(on_step=lambda k: bar.update(task, completed=k, description="flying"))
        if setup.mode == "window":
            from planner.horizon.flight import run_windowed, stitched_result

            result, facts = run_windowed(
                setup.vessel, spec, setup.route, controller, policy, seed=seed,
                loop=loop, keep_clear=layout_endpoints(spec), on_window=lambda k: bar.update(
                    task, description=f"flying (lattice window {k})"), **flying)
            where = global_summary("window", facts["nodes"], facts["windows"])
            result = stitched_result(result, facts, spec.start, spec.target)
        else:
            planner = route_planner(loop.known_world(world), setup.corridor, spacing,
                                    np.array([spec.start, spec.target], dtype=float))
            result = run_hierarchical(world, spec, controller, policy, seed=seed, loop=loop,
                                      planner=planner, **flying)
            where = global_summary(setup.mode, planner.lattice.nodes)
    warn_unverified(result.plan)
    # No wall-clock times here: the same scene, seed and options give the same JSON.
    plan_facts = {k: v for k, v in result.plan.summary().items() if not k.endswith("seconds")}
    summary = {**result.summary(), "seed": seed, "scene": str(vessel),
               "vessel_description": spec.vessel.describe(),
               "start": list(spec.start), "target": list(spec.target),
               "flow_knowledge": loop.flow_knowledge, "plan": plan_facts,
               "global": where}
    outputs = {}
    if out_dir is not None:
        from planner.io.outputs import write_run_outputs

        caption = ""
        if setup.mode == "window":
            # Cells were made window by window and let go behind the robot: the files hold
            # the stitched paths and the flight, the pictures the vessel without its cells.
            from planner.geometry.world import World

            world = World.build(setup.vessel)
            caption = "cells not drawn: made and let go window by window"
            report_error("--out: a run through lattice windows: path.csv holds the stitched "
                         "paths (no guide), and the pictures show the vessel without its "
                         "cells", label="note")
        outputs = write_run_outputs(out_dir, world, result, summary, spec.robot.v_sp,
                                    movie=movie, caption=caption)
    emit({**summary, "outputs": outputs}, as_json, _render)


def _render(r: dict) -> None:
    from rich.table import Table

    t = Table(title=f"microbot plan ({r['controller']} controller)", show_header=False)
    t.add_row("vessel", r["vessel_description"])
    t.add_row("reached", "yes" if r["reached"] else "no")
    t.add_row("steps / time", f"{r['steps']} / {r['time']:.3g} τ")
    t.add_row("final distance", f"{r['final_distance']:.3g} a")
    t.add_row("shortest path", f"{r['path_length']:.4g} a (lattice {r['lattice_length']:.4g} a)")
    t.add_row("time ratio", "—" if r["time_ratio"] is None else f"{r['time_ratio']:.3f}")
    t.add_row("collisions / re-plans", f"{r['collisions']} / {r['replans']}")
    t.add_row("turn per step", "—" if r["turn_per_step"] is None
              else f"{r['turn_per_step']:.3f} rad")
    t.add_row("detour steps", str(r["detour_steps"]))
    for name, path in r["outputs"].items():
        t.add_row(name, path)
    out.print(t)
