"""`microbot serve`: the planner in a lab's loop, one JSON frame per line in, one answer out."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

from microbot.common import (CONTROLLER_OPTION, FLOW_KNOWLEDGE_OPTION, GLOBAL_MAP_OPTION,
                             LOCAL_DETOUR_OPTION, LOOKAHEAD_OPTION, MODEL_OPTION, PROXY_OPTION,
                             REPLAN_EVERY_OPTION, SPACING_OPTION, VESSEL_HELP, check_choice,
                             command, err, fail, loop_config, parse_vector)
from microbot.scenes import build_world, scene_with_overrides


@command
def serve(
    vessel: Path = typer.Option(..., "--vessel", help=VESSEL_HELP),
    target: Optional[str] = typer.Option(None, "--target", help="X,Y,Z in a (default: the "
                                         "scene's target); a frame's \"target\" replaces it."),
    controller: str = CONTROLLER_OPTION,
    model: Optional[Path] = MODEL_OPTION,
    flow_knowledge: str = FLOW_KNOWLEDGE_OPTION,
    spacing: float = SPACING_OPTION,
    lookahead: float = LOOKAHEAD_OPTION,
    proxy: str = PROXY_OPTION,
    global_map: str = GLOBAL_MAP_OPTION,
    replan_every: Optional[int] = REPLAN_EVERY_OPTION,
    local_detour: Optional[str] = LOCAL_DETOUR_OPTION,
    as_json: bool = typer.Option(False, "--json", help="Accepted for uniformity with the other "
                                 "commands: serve always answers in JSON lines."),
):
    """Steer a real robot: read tracked frames on stdin, write steering commands on stdout.

    One JSON object per line in: {"t": τ, "position": [x, y, z], "orientation": [px, py, pz]},
    optionally "target" (re-plan to it), "cells" (records as `microbot scene --json` prints
    them, added to the known map) and "flow" (u at the robot, a/τ: else as --flow-knowledge
    says). One JSON object per line out, flushed: {"t", "action": [w1, w2] (the authors' frame
    of p), "turn": [x, y, z] (the world-frame turn w1 e1 + w2 e2 ⊥ p, length ≤ 1), "proxy",
    "reached", "replanned", "compute_ms"}. A frame that cannot be used is answered
    {"error": "..."} and the server goes on; end of input ends it (exit 0). The global path is
    planned once at start (seconds on big vessels; a status line on a terminal says so).
    """
    from planner.errors import PlanningError
    from planner.live import Navigator
    from planner.local.controllers import CONTROLLERS

    check_choice(controller, CONTROLLERS, "--controller")
    loop = loop_config(lookahead=lookahead, spacing=spacing, proxy=proxy, global_map=global_map,
                       replan_every=replan_every, local_detour=local_detour,
                       flow_knowledge=flow_knowledge)
    spec = scene_with_overrides(vessel, None, parse_vector(target, "--target"))
    policy = None
    if controller == "policy":
        from planner.local.policy_io import load_policy

        policy = load_policy(model)
    world = build_world(spec, as_json=False)
    reason = world.why_infeasible(spec.target)
    if reason:
        fail(f"target {tuple(spec.target)} is {reason}")
    status = err.status("planning the global path") if err.is_terminal else None
    try:
        if status is not None:
            status.start()
        nav = Navigator(spec, controller, policy, loop, world=world)
    except PlanningError as exc:
        fail(str(exc))
    finally:
        if status is not None:
            status.stop()
    if err.is_terminal:
        err.print("ready: one JSON frame per line on stdin (Ctrl-D ends)", markup=False,
                  highlight=False)
    # Bytes, decoded line by line: one line that is not UTF-8 gets its error answer instead
    # of ending the loop.
    for raw in sys.stdin.buffer:
        try:
            line = raw.decode("utf-8")
        except UnicodeDecodeError:
            answer = {"error": "not UTF-8 text: expected a JSON frame"}
        else:
            answer = _answer(nav, line)
        try:
            text = json.dumps(answer, allow_nan=False)
        except ValueError:
            text = json.dumps({"error": "the answer was not finite"})
        sys.stdout.write(text + "\n")
        sys.stdout.flush()


def _answer(nav, line: str) -> dict:
    """The answer to one input line: the navigator's, or ``{"error": ...}``."""
    from planner.live import FrameError

    text = line.strip()
    if not text:
        return {"error": "empty line: expected a JSON frame"}
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as exc:
        return {"error": f"not JSON: {exc}"[:300]}
    try:
        return nav.step(data)
    except FrameError as exc:
        return {"error": str(exc)[:300]}
    except (ValueError, OverflowError, TypeError) as exc:
        return {"error": f"frame: {exc}"[:300]}
    except Exception as exc:  # never take the lab's loop down for one frame
        return {"error": f"internal error: {type(exc).__name__}: {exc}"[:300]}
