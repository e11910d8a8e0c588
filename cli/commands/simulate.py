"""`microbot simulate`: open-loop robots under Eq. 1, written as a CSV."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Optional

import numpy as np
import typer

from microbot.common import (JSON_HELP, VESSEL_HELP, check_writable_file, command, emit, fail, out,
                        parse_vector, progress)
from microbot.scenes import build_world, scene_with_overrides

CSV_COLUMNS = ["robot", "step", "t", "x", "y", "z", "px", "py", "pz", "collisions"]


@command
def simulate(
    vessel: Path = typer.Option(..., "--vessel", help=VESSEL_HELP),
    steps: int = typer.Option(..., "--steps", help="Control steps to simulate (each lasts "
                              "robot.control_dt τ, default 0.02 τ)."),
    robots: int = typer.Option(1, "--robots", help="Independent robots, all from the start."),
    start: Optional[str] = typer.Option(None, "--start", help="X,Y,Z start in a (default: the "
                                        "scene's start)."),
    orientation: Optional[str] = typer.Option(
        None, "--orientation", help="PX,PY,PZ initial propulsion direction (normalised; default: "
        "along the vessel axis (a network: the start's segment; a mesh: inward from the nearest "
        "capped end), +x in free space)."),
    actions: str = typer.Option("0,0", "--actions", help="W1,W2 in [-1, 1], held every step: "
                                "w1 turns in the horizontal plane, w2 tilts out of it."),
    seed: int = typer.Option(0, "--seed", help="Noise seed. Robot i draws from its own stream, "
                             "so its trajectory does not depend on --robots."),
    csv_path: Optional[Path] = typer.Option(None, "--out", help="CSV file: one row per robot "
                                            "per control step, step 0 the start."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Simulate robots that hold fixed actions (no planner), with Brownian noise and collisions.

    Units: lengths in a (robot radius, 0.5 µm), time in τ = 1/D_r ≈ 2.04 s, speeds in a/τ.
    The CSV columns are robot, step, t, x, y, z, px, py, pz, collisions (collisions so far).
    """
    from planner.sim.dynamics import RobotState, Simulator, spawn_generators
    from planner.sim.moving_cells import moving_cells_for

    if steps < 0:
        fail(f"--steps: must be >= 0 (got {steps})")
    if robots < 1:
        fail(f"--robots: must be >= 1 (got {robots})")
    if seed < 0:
        fail(f"--seed: must be >= 0 (got {seed})")
    w = parse_vector(actions, "--actions", 2)
    if any(abs(a) > 1 for a in w):
        fail(f"--actions: w1 and w2 must lie in [-1, 1] (got {actions})")
    check_writable_file(csv_path, "--out")
    spec = scene_with_overrides(vessel, start=parse_vector(start, "--start"))
    p0 = parse_vector(orientation, "--orientation")
    if p0 is not None and np.linalg.norm(p0) == 0:
        fail("--orientation: must be a non-zero vector")
    world = build_world(spec, as_json)
    reason = world.why_infeasible(spec.start)
    if reason:
        fail(f"start {tuple(spec.start)} is {reason}")
    if p0 is None:
        p0 = world.vessel.default_heading(spec.start)
    # Moving cells (rbc.motion) move with the robots, from the run's own cell stream.
    sim = Simulator(world, spec.robot, spec.flow, cells=moving_cells_for(spec, world, seed))
    state = RobotState.create(np.tile(spec.start, (robots, 1)), np.tile(p0, (robots, 1)))
    rngs = spawn_generators(seed, robots)
    act = np.tile(w, (robots, 1))
    ids = np.arange(robots)

    def rows(step: int):
        t = np.full(robots, step * spec.robot.control_dt)
        return zip(ids, np.full(robots, step), t, *state.positions.T, *state.orientations.T,
                   state.collisions)

    from planner.util.atomic import atomic_path

    def run(writer) -> None:
        if writer:
            writer.writerows(rows(0))
        with progress(as_json) as bar:
            task = bar.add_task("simulating", total=steps)
            for k in range(1, steps + 1):
                sim.step(state, act, rngs)
                if writer:
                    writer.writerows(rows(k))
                bar.advance(task)

    start_pos = state.positions.copy()
    if csv_path is not None:
        with atomic_path(csv_path) as tmp:
            with open(tmp, "w", newline="") as fh:
                writer = csv.writer(fh)
                writer.writerow(CSV_COLUMNS)
                run(writer)
    else:
        run(None)
    disp = state.positions - start_pos
    result = {
        "robots": robots,
        "steps": steps,
        "time": steps * spec.robot.control_dt,
        "mean_displacement": disp.mean(axis=0).tolist(),
        "mean_square_displacement": float((disp**2).sum(axis=1).mean()),
        "collisions": int(state.collisions.sum()),
        # Substeps in which a moving cell carried a robot (0 while the cells stand still).
        "pushes": int(state.pushes.sum()),
        "final": [
            {"robot": int(i), "position": state.positions[i].tolist(),
             "orientation": state.orientations[i].tolist(),
             "collisions": int(state.collisions[i]), "pushes": int(state.pushes[i])}
            for i in range(robots)
        ],
        "outputs": {"csv": str(csv_path)} if csv_path else {},
    }
    emit(result, as_json, _render)


def _render(r: dict) -> None:
    out.print(f"simulated {r['robots']} robot(s) for {r['steps']} steps ({r['time']:.4g} τ)")
    out.print(f"mean displacement {np.round(r['mean_displacement'], 3).tolist()} a, "
              f"mean square displacement {r['mean_square_displacement']:.4g} a², "
              f"collisions {r['collisions']}, pushes {r['pushes']}")
    if r["outputs"]:
        out.print(f"wrote {r['outputs']['csv']}")
