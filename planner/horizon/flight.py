"""Flying a vessel at scale through the receding horizon (docs/method.md §6, windows).

:func:`run_windowed` is :func:`planner.hierarchy.run_hierarchical` for a route too long or
wide for one lattice: a :class:`~planner.global_planner.windows.WindowBuilder` builds the
window ahead of the robot (lattice, cells, goal); the same :class:`~planner.hierarchy.Flight`
follows each window's guide with the proxies and re-planning of any other run, hands over
within :data:`~planner.global_planner.windows.HANDOFF` of the window's goal, and the next
window is built from where the robot is. The simulator's world is swapped for the new
window's (static cells only: the blocks it keeps are the same cells).

The path length of the time ratio is the stitched path: each window's smoothed shortest path
from where the robot entered it to the point of it nearest where the robot left it (the last
window's to the target; a run that stops short counts its last window's whole path). Lengths
in a.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Optional

import numpy as np

from planner.errors import PlanningError
from planner.global_planner.windows import HANDOFF, TUBE_HALF_WIDTH, RoutePolyline, WindowBuilder
from planner.hierarchy import Flight, LoopConfig, RunResult, time_ratio


def run_windowed(vessel, scene, route: RoutePolyline, controller: str = "policy",
                 policy=None, seed: int = 0, loop: Optional[LoopConfig] = None,
                 record: bool = True, on_step: Optional[Callable[[int], None]] = None,
                 on_window: Optional[Callable[[int], None]] = None,
                 keep_clear: Optional[np.ndarray] = None) -> tuple[RunResult, dict]:
    """Fly ``scene.start`` → ``scene.target`` window by window along ``route``; the cells
    keep ``keep_clear`` (K, 3) clear (default: the start and the target).

    Returns
    -------
    result : RunResult
        As :func:`~planner.hierarchy.run_hierarchical` gives it; ``plan`` is the last
        window's plan, ``path_length`` the stitched path's.
    facts : dict
        ``windows``, ``nodes`` (the largest window's), ``volume_fraction`` (of the blocks
        made), ``path`` and ``lattice_path`` (K, 3), a: the stitched smoothed and lattice
        paths, each window's up to its point nearest the handover.

    Raises
    ------
    PlanningError
        A window whose lattice cannot reach its goal, or an infeasible target.
    """
    loop = loop or LoopConfig()
    target = np.asarray(scene.target, dtype=float)
    clear = (np.stack([np.asarray(scene.start, dtype=float), target]) if keep_clear is None
             else keep_clear)
    builder = WindowBuilder(vessel, scene.rbc, route, target, loop.spacing, clear,
                            loop.known_world)
    flight = None
    position = np.asarray(scene.start, dtype=float)
    length = lattice_length = 0.0
    arrived = None
    pieces, lattice_pieces = [], []  # the stitched paths, window by window
    while True:
        window = builder.build(position)
        if on_window is not None:
            on_window(builder.windows)
        try:
            plan = window.planner.plan(position, window.goal, guide=True,
                                       lookahead=loop.lookahead)
        except PlanningError:  # cells seal the tube here: once more, twice as wide
            window = builder.build(position, half_width=2.0 * TUBE_HALF_WIDTH)
            plan = window.planner.plan(position, window.goal, guide=True,
                                       lookahead=loop.lookahead)
        if flight is None:
            start = plan.start_snap.point if plan.start_snap.feasible else plan.lattice_path[0]
            flight = Flight(window.world, scene, start, controller, policy, seed=seed,
                            loop=loop, record=record, on_step=on_step)
        else:
            flight.sim.world = window.world
        remaining = loop.max_steps - flight.steps
        radius = loop.success_radius if window.final else HANDOFF
        arrived = flight.follow(loop.proxies(window.world, plan), window.goal, plan.replan,
                                radius, remaining)
        if window.final or arrived is None:
            length += float(plan.length)
            lattice_length += float(plan.lattice_length)
            pieces.append(plan.path)
            lattice_pieces.append(plan.lattice_path)
            break
        # The window's path up to its point nearest where the robot hands over.
        own = RoutePolyline.of(plan.path, np.zeros(len(plan.path)))
        part = own.arc_of(flight.position)
        pieces.append(own.until(flight.position))
        lattice_pieces.append(RoutePolyline.of(plan.lattice_path, np.zeros(
            len(plan.lattice_path))).until(flight.position))
        length += part
        lattice_length += part * float(plan.lattice_length) / max(float(plan.length), 1e-12)
        position = flight.believed.copy()
    reached = bool(window.final and arrived is not None)
    steps = flight.steps
    dt = scene.robot.control_dt
    result = RunResult(
        reached=reached, steps=steps, time=steps * dt, final_distance=flight.distance(target),
        path_length=length, lattice_length=lattice_length,
        time_ratio=time_ratio(steps, dt, scene.robot.v_sp, length) if reached else None,
        collisions=int(flight.state.collisions[0]), replans=flight.replans,
        trajectory_length=flight.travelled, controller=controller, plan=plan,
        record=flight.record, turn_per_step=flight.turn_per_step, pushes=flight.pushes,
        detour_steps=flight.detour_steps)
    return result, {"windows": builder.windows, "nodes": builder.max_nodes,
                    "volume_fraction": builder.volume_fraction,
                    "path": np.concatenate(pieces), "lattice_path": np.concatenate(lattice_pieces)}


def stitched_result(result: RunResult, facts: dict, start, target) -> RunResult:
    """``result`` of :func:`run_windowed` as one run from ``start`` to ``target`` (3,) a: its
    plan's start, target, shortest and lattice paths and lengths the run's (the stitched paths
    of ``facts``; the lattice length is the windows' lattice lengths prorated to the parts
    flown, not the arc of the stitched lattice path), no guide (each window had its own), and
    the record's distances to ``target`` rather than to each window's goal. Lattice size, snaps
    and notes stay the last window's. What ``plan`` reports, writes and draws for a run
    through windows; where the run stopped short, the paths end at its last window's goal."""
    plan = dataclasses.replace(result.plan, path=facts["path"],
                               lattice_path=facts["lattice_path"], guide=None,
                               length=result.path_length, lattice_length=result.lattice_length,
                               start=np.asarray(start, dtype=float).reshape(3),
                               target=np.asarray(target, dtype=float).reshape(3))
    record = result.record
    if record is not None:
        positions = np.asarray(record.position, dtype=float).reshape(-1, 3)
        far = np.linalg.norm(positions - plan.target, axis=1)
        record = dataclasses.replace(record, distance=[float(d) for d in far])
    return dataclasses.replace(result, plan=plan, record=record)
