"""Loading a scene for a command: the file, the option overrides, then the world."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple, Optional

import numpy as np

from planner.config import SceneSpec, load_scene
from planner.geometry.blocks import (AT_SCALE_VOLUME, at_scale, cells_in_blocks, expected_cells,
                                     whole_vessel_blocks)
from planner.geometry.placement import MAX_CELLS
from planner.geometry.world import World


def scene_with_overrides(
    vessel: Path,
    start: Optional[tuple] = None,
    target: Optional[tuple] = None,
) -> SceneSpec:
    # Given to the reader, not replaced afterwards: a vessel without default endpoints (a
    # closed mesh) loads when both are on the command line.
    spec = load_scene(vessel, start=start, target=target)
    layout = (spec.start, spec.target)
    if start is not None or target is not None:
        from planner.errors import SceneError

        try:  # the file's own endpoints (given there, or its defaults)
            plain = load_scene(vessel)
            layout = (plain.start, plain.target)
        except SceneError:  # a closed mesh: only the command line gives endpoints
            pass
    _LAYOUT[id(spec)] = (spec, layout)
    return spec


#: The endpoints the cells keep clear, per scene loaded by this process: the scene file's own
#: start and target (given there, or default), not --start/--target, so that every command
#: of one scene meets the same cells (and a --target put in a cell is refused as such).
_LAYOUT: dict = {}


def layout_endpoints(spec: SceneSpec) -> np.ndarray:
    """The points (2, 3) the cells of ``spec`` keep clear, a."""
    entry = _LAYOUT.get(id(spec))
    start, target = entry[1] if entry is not None and entry[0] is spec else (spec.start,
                                                                            spec.target)
    return np.array([start, target], dtype=float)


def refuse_moving_cells(spec: SceneSpec, command: str) -> None:
    """``plan`` and ``simulate`` fly among moving cells (``rbc.motion``); the survey's tour and
    the Fig. 6 study assume a map that stands still, so a run that would quietly freeze the
    cells is refused instead."""
    from microbot.common import fail

    if spec.rbc.motion.kind != "static":
        fail(f"rbc.motion.kind: {command} needs cells that stand still (it plans once, on a "
             f"map that does not change); use kind: static, or `microbot plan` and "
             f"`simulate`, which move the cells with the robot")


def build_world(spec: SceneSpec, as_json: bool = False, vessel=None) -> World:
    """Place the whole vessel's cells, keeping the scene file's start and target clear (with a
    progress bar on long placements), and index them; ``vessel`` is the scene's, if the caller
    built it. A vessel at scale gets every block's cells (the ones a route through them
    meets), refused beyond ``MAX_CELLS``: its routes make them along the way
    (:func:`build_for_route`), ``scene --box`` in a region."""
    from microbot.common import fail, progress
    from planner.geometry.placement import place_cells
    from planner.geometry.vessel import Vessel

    vessel = Vessel(spec.vessel) if vessel is None else vessel
    if spec.rbc.volume_fraction <= 0 or vessel.is_free or spec.rbc.cells is not None:
        return World.build(vessel, place_cells(vessel, spec.rbc))
    clear = layout_endpoints(spec)
    if at_scale(vessel, spec.rbc):  # every block: the same cells a route through them meets
        count = expected_cells(vessel, spec.rbc)
        if count > MAX_CELLS:
            fail(f"rbc.volume_fraction: this vessel at scale would need ~{count:,} cells at "
                 f"once, more than the {MAX_CELLS:,} microbot makes at once; `microbot plan` "
                 "and `shortest-path` make them along the route, `scene --box` in a region")
        with progress(as_json) as bar:
            task = bar.add_task("placing cells (per block)", total=100)
            made = cells_in_blocks(vessel, spec.rbc, whole_vessel_blocks(vessel), clear,
                                   progress=lambda f: bar.update(task, completed=round(100 * f)))
        return World.build(vessel, made.cells)
    with progress(as_json) as bar:
        task = bar.add_task("placing cells", total=100)
        cells = place_cells(vessel, spec.rbc, keep_clear=clear,
                            progress=lambda f: bar.update(task, completed=round(100 * f)))
    return World.build(vessel, cells)


class RouteSetup(NamedTuple):
    """What one route's global layer needs: ``mode`` (full, corridor or window), the vessel,
    the world (None in window mode: each window makes its own), the corridor (corridor mode)
    and the route polyline (window mode)."""

    mode: str
    vessel: object
    world: Optional[World]
    corridor: object = None
    route: object = None


def build_for_route(spec: SceneSpec, as_json: bool = False, mode: str = "auto",
                    spacing: float = 1.0) -> RouteSetup:
    """Set up the global layer for a flight or a shortest path from ``spec.start`` to
    ``spec.target`` (docs/method.md §6).

    ``mode`` is ``--global-mode``: ``auto`` chooses by the library's rule
    (:func:`planner.global_planner.windows.choose_mode`); ``full``, ``corridor`` and
    ``window`` force one, so the modes can be compared on a vessel that fits whole (a forced
    corridor keeps the whole vessel's cells; a window always makes its cells per block).
    Moving cells are refused at scale. ``spacing`` is the lattice's h, a: whether a route's
    corridor fits the memory budget depends on it.
    """
    from microbot.common import fail, progress
    from planner.geometry.vessel import Vessel
    from planner.global_planner.corridor import (MODES, Corridor, corridor_boxes,
                                                 network_route, prepare_corridor)
    from planner.global_planner.windows import axis_route, choose_mode, network_polyline

    if mode not in ("auto", *MODES):
        fail(f"--global-mode: expected auto, full, corridor or window (got {mode!r})")
    vessel = Vessel(spec.vessel)
    start = np.asarray(spec.start, dtype=float)
    target = np.asarray(spec.target, dtype=float)
    if mode in ("corridor", "window") and not (vessel.is_network or
                                               (mode == "window" and vessel.has_axis)):
        kinds = "a network or tree" if mode == "corridor" else "a network, tree or single"
        fail(f"--global-mode {mode}: needs {kinds} vessel (a route over its graph or axis); "
             f"this one is {spec.vessel.kind}")
    chosen, route = choose_mode(vessel, spec.rbc, start, target, spacing)
    if mode == "full" or (mode == "auto" and chosen == "full"):
        return RouteSetup("full", vessel, build_world(spec, as_json, vessel))
    if spec.rbc.motion.kind != "static" and (chosen != "full" or mode == "window"):
        fail("rbc.motion.kind: moving cells are simulated only on a vessel's whole lattice "
             f"(vessels up to {AT_SCALE_VOLUME:.0e} a³ of lumen, this one has "
             f"{vessel.volume:.3g}; and not with --global-mode window); use kind: static here")
    if mode == "window" and spec.rbc.cells is not None:
        fail("--global-mode window: a window makes its cells per block from rbc.volume_fraction; "
             "this scene lists its cells (rbc.cells or rbc.file)")
    if mode == "window" or (mode == "auto" and chosen == "window"):
        if chosen != "window":
            if vessel.has_axis:
                route = axis_route(vessel, start, target)
            else:  # the network's route: choose_mode's where it chose a corridor
                graph = route if chosen == "corridor" else network_route(vessel, start, target)
                route = network_polyline(vessel, graph.edges, start, target)
        return RouteSetup("window", vessel, None, route=route)
    if chosen == "full":  # a corridor asked for on a vessel that fits whole
        world = build_world(spec, as_json, vessel)
        route = network_route(vessel, start, target)
        return RouteSetup("corridor", vessel, world,
                          Corridor(world, route, corridor_boxes(vessel, route), None))
    if chosen == "window":
        route = network_route(vessel, start, target)
    with progress(as_json) as bar:
        tasks: dict = {}

        def report(stage: str, fraction: float) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=100)
            bar.update(tasks[stage], completed=round(100 * fraction))

        corridor = prepare_corridor(vessel, spec.rbc, start, target, progress=report,
                                    route=route, keep_clear=layout_endpoints(spec))
    return RouteSetup("corridor", vessel, corridor.world, corridor)


def route_planner(world: World, corridor, spacing: float, endpoints, backend: str = "grid"):
    """The global planner for one route: the corridor's lattice at scale, else the whole
    vessel's (``GlobalPlanner.build``)."""
    from planner.global_planner.corridor import corridor_planner
    from planner.global_planner.planner import GlobalPlanner

    if corridor is None:
        return GlobalPlanner.build(world, spacing, endpoints=endpoints, backend=backend)
    return corridor_planner(corridor, world, spacing, backend=backend)


def global_summary(mode: str, nodes: int, windows: int = 1) -> dict:
    """``{"mode", "nodes", "windows"}`` of ``plan --json`` and ``shortest-path --json``: the
    global layer's mode (docs/method.md §6), the lattice nodes it built (the largest window's
    in window mode), and the lattices (windows) it took."""
    return {"mode": mode, "nodes": int(nodes), "windows": int(windows)}


def at_scale_summary(spec: SceneSpec, vessel, box, as_json: bool) -> dict:
    """``scene``'s facts for a vessel at scale: the expected count and fraction, or with
    ``box`` (6 floats, a) the cells of the blocks the box meets whose centres lie in it —
    made exactly as a flight there makes them (start and target kept clear)."""
    from microbot.common import fail, progress
    from planner.geometry.blocks import BLOCK_EDGE, blocks_meeting
    from planner.geometry.rbc import cell_volume

    out = {"vessel_volume": vessel.volume, "vessel": spec.vessel.as_yaml(),
           "start": list(spec.start), "target": list(spec.target)}
    if box is None:
        return {**out, "volume_fraction": spec.rbc.volume_fraction,
                "rbc_count": expected_cells(vessel, spec.rbc), "rbcs": [], "listed": False,
                "note": f"too many cells to list at once (more than {MAX_CELLS:,}): a vessel "
                        "at scale makes its cells block by block where they are needed; the "
                        "count is the expected one; list a region's cells with "
                        "--box X0,Y0,Z0,X1,Y1,Z1"}
    lo, hi = np.asarray(box[:3]), np.asarray(box[3:])
    blocks = blocks_meeting(np.stack([lo, hi])[None])
    most = len(blocks) * spec.rbc.volume_fraction * BLOCK_EDGE**3 / float(
        cell_volume(spec.rbc.scale[0]))
    if most > 4 * MAX_CELLS:  # full blocks of the smallest cells: an upper bound
        fail(f"--box: {len(blocks):,} blocks of {BLOCK_EDGE:g} a could hold ~{most:,.0f} "
             f"cells, far more than the {MAX_CELLS:,} listed at once; use a smaller box")
    with progress(as_json) as bar:
        task = bar.add_task("placing cells (per block)", total=100)
        made = cells_in_blocks(vessel, spec.rbc, blocks, keep_clear=layout_endpoints(spec),
                               progress=lambda f: bar.update(task, completed=round(100 * f)))
    cells = made.cells.in_box(lo, hi)
    return {**out, "volume_fraction": made.volume_fraction, "rbc_count": len(cells),
            "rbcs": cells.as_records(), "box": list(box), "blocks": int(len(made.blocks))}


def warn_unverified(plan) -> None:
    """One warning line on stderr when the plan kept lattice edges through an obstacle (the
    JSON's ``unverified_segments`` and ``notes`` say it too)."""
    if plan.unverified_segments:
        from microbot.common import report_error

        report_error(plan.notes[-1], label="warning")
