"""Loading a scene for a command: the file, the option overrides, then the world."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

from planner.config import SceneSpec, load_scene
from planner.geometry.world import World


def scene_with_overrides(
    vessel: Path,
    start: Optional[tuple] = None,
    target: Optional[tuple] = None,
) -> SceneSpec:
    # Given to the reader, not replaced afterwards: a vessel without default endpoints (a
    # closed mesh) loads when both are on the command line.
    return load_scene(vessel, start=start, target=target)


def refuse_moving_cells(spec: SceneSpec, command: str) -> None:
    """``plan`` and ``simulate`` fly among moving cells (``rbc.motion``); the survey's tour and
    the Fig. 6 study assume a map that stands still, so a run that would quietly freeze the
    cells is refused instead."""
    from microbot.common import fail

    if spec.rbc.motion.kind != "static":
        fail(f"rbc.motion.kind: {command} needs cells that stand still (it plans once, on a "
             f"map that does not change); use kind: static, or `microbot plan` and "
             f"`simulate`, which move the cells with the robot")


def build_world(spec: SceneSpec, as_json: bool = False) -> World:
    """Place the cells (with a progress bar on long placements) and index them."""
    from microbot.common import progress

    if spec.rbc.volume_fraction <= 0 or spec.vessel.kind == "free":
        return World.from_scene(spec)
    with progress(as_json) as bar:
        task = bar.add_task("placing cells", total=100)
        world = World.from_scene(
            spec, progress=lambda f: bar.update(task, completed=round(100 * f))
        )
    return world
