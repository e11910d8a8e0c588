"""The paper's studies beyond the suites: Fig. 6 and the SI's free-space Figs. S4 and S5.

* **fig6** — arrival time against shortest-path distance in a crowded vessel (default the SI's
  R 50, L 100, 10 % cells): ``pairs`` random start/target pairs, both feasible robot centres
  in the start's connected component, their straight-line distance drawn uniformly in
  ``distance_range`` (10–90 a) so the scatter spreads evenly; each pair flown with the
  hierarchical loop (:func:`planner.hierarchy.run_hierarchical`, the same plan for every
  controller). The reached runs give a least-squares line ``time = slope × distance +
  intercept``; the physical limit is ``time = distance / v_sp``.
* **s4** — free space, from the origin to the eight targets (±30, ±30, ±30) and several runs
  to (-30, -30, -30), for r_vw = 1, 2, 4 (the policy is trained at 1: SI 3.5's mapping), 200
  steps each.
* **s5** — the same for uniform flows of 0, 0.5 and 0.8 v_sp in a random direction (one per
  setting, drawn from the study's seed), 500 steps each.

The free-space runs are the SI's "navigation and localization": the robot keeps steering at
the target for the whole budget after arriving, so the pictures show how well it holds
station. They go through the same loop (:class:`planner.hierarchy.Flight` on a
:class:`GlobalPlanner` plan; in free space the guide is the straight line).

Lengths in a, times in τ. Every run is seeded (noise, heading), so a study is reproducible.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable, Optional

import numpy as np

from planner.config import FlowKind, FlowSpec, RobotSpec, SceneSpec, VesselSpec
from planner.errors import MicrobotError, PlanningError
from planner.evaluation.suites import FREE_TARGETS, random_direction

STUDIES = ("fig6", "s4", "s5")
#: Step budgets of the SI's free-space figures.
FREE_BUDGETS = {"s4": 200, "s5": 500}
FIG6_BUDGET = 500
#: The target whose runs rows 2 and 3 of Figs. S4/S5 zoom on.
LOCALISE_TARGET = (-30.0, -30.0, -30.0)

FIG6_COLUMNS = ["pair", "controller", "start_x", "start_y", "start_z", "target_x", "target_y",
                "target_z", "straight_line", "lattice_length", "path_length", "reached",
                "steps", "time", "time_ratio", "collisions", "replans", "final_distance"]
FREE_COLUMNS = ["setting", "controller", "kind", "run", "seed", "target_x", "target_y",
                "target_z", "reached", "arrival_step", "arrival_time", "final_distance",
                "hold_distance", "steps", "collisions", "replans"]
FREE_TRACK_COLUMNS = ["setting", "controller", "kind", "run", "step", "t", "x", "y", "z",
                      "distance"]


class StudyError(MicrobotError):
    """A study asked for with impossible options."""


# --- fig6 -------------------------------------------------------------------------------------


def random_pairs(planner, count: int, rng: np.random.Generator,
                 distance_range: tuple[float, float] = (10.0, 90.0),
                 max_rounds: int = 400) -> np.ndarray:
    """``count`` start/target pairs, shape (count, 2, 3), a.

    Starts are uniform feasible robot centres of the lattice box; each target is the start
    plus a uniform random direction times a distance uniform in ``distance_range``, kept when
    it is feasible and on the start's connected component (so every pair can be flown).

    Raises
    ------
    StudyError
        When the scene cannot supply them (a vessel too small for the distances asked).
    """
    from scipy.sparse.csgraph import connected_components

    from planner.geometry.placement import random_unit_vectors
    from planner.global_planner.pairs import random_feasible_points

    lat = planner.lattice
    lo = lat.lo
    hi = lat.lo + lat.spacing * (np.asarray(lat.shape) - 1)
    _, labels = connected_components(lat.graph, directed=False)
    d_lo, d_hi = distance_range
    out = []
    tries = 32
    for _ in range(max_rounds):
        if len(out) == count:
            break
        s = random_feasible_points(planner.world, lo, hi, 1, rng)[0]
        d = rng.uniform(d_lo, d_hi, tries)
        cand = s + d[:, None] * random_unit_vectors(rng, tries)
        ok = np.flatnonzero(planner.world.feasible(cand))
        s_ids, _ = lat.candidates(s, lat.spacing * math.sqrt(3.0))
        if ok.size == 0 or s_ids.size == 0:
            continue
        for k in ok:
            t_ids, _ = lat.candidates(cand[k], lat.spacing * math.sqrt(3.0))
            if t_ids.size and labels[t_ids[0]] == labels[s_ids[0]]:
                out.append(np.stack([s, cand[k]]))
                break
    if len(out) < count:
        raise StudyError(f"could draw only {len(out)} of {count} start/target pairs "
                         f"{d_lo:g}–{d_hi:g} a apart in this vessel; ask for fewer --pairs or a "
                         "larger vessel")
    return np.asarray(out)


def fit_line(x: np.ndarray, y: np.ndarray) -> dict:
    """Least squares ``y = slope x + intercept`` and through the origin; r² of the first."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = len(x)
    if n == 0:
        return {"n": 0, "slope": math.nan, "intercept": math.nan,
                "slope_through_origin": math.nan, "r2": math.nan}
    origin = float((x * y).sum() / (x * x).sum()) if (x * x).sum() > 0 else math.nan
    if n < 2 or np.ptp(x) == 0:
        return {"n": n, "slope": origin, "intercept": 0.0, "slope_through_origin": origin,
                "r2": math.nan}
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (slope * x + intercept)
    tot = ((y - y.mean()) ** 2).sum()
    return {"n": n, "slope": float(slope), "intercept": float(intercept),
            "slope_through_origin": origin,
            "r2": float(1 - (resid ** 2).sum() / tot) if tot > 0 else math.nan}


def run_fig6(world, scene: SceneSpec, controllers: tuple[str, ...], policy=None,
             pairs: int = 40, seed: int = 0, max_steps: int = FIG6_BUDGET,
             spacing: float = 1.0, distance_range: tuple[float, float] = (10.0, 90.0),
             on_result: Optional[Callable[[int], None]] = None) -> dict:
    """Fly ``pairs`` random pairs with each controller (see the module docstring).

    Parameters
    ----------
    world : World
        A vessel with cells.
    scene : SceneSpec
        Robot and flow (its start and target are not used).
    controllers : tuple of {'policy', 'greedy'}
    policy : Policy, optional
    pairs : int
    seed : int
        Seeds the pairs (generator ``seed``) and the runs (pair i flies with seed
        ``seed * 1000 + i``).
    max_steps : int
        Budget per run.
    spacing : float
        Lattice spacing h, a.
    distance_range : (float, float)
        Straight-line distances of the pairs, a.
    on_result : callable, optional
        Called with the number of pairs done.

    Returns
    -------
    dict
        ``rows`` (one per pair and controller, :data:`FIG6_COLUMNS`), ``fits`` (one per
        controller: slope τ/a, intercept τ, slope_through_origin, r2, n reached, speed =
        1/slope a/τ, median_time_ratio = median of time v_sp / distance over the reached
        runs), ``lower_bound_slope`` (1 / v_sp, τ/a).
    """
    from planner.global_planner.planner import GlobalPlanner
    from planner.hierarchy import LoopConfig, run_hierarchical

    if world.vessel.is_free:
        raise StudyError("fig6 needs a vessel with cells; free space has no obstacles")
    if pairs < 1:
        raise StudyError(f"pairs: need at least 1 (got {pairs})")
    rng = np.random.default_rng(seed)
    planner = GlobalPlanner.build(world, spacing)
    pts = random_pairs(planner, pairs, rng, distance_range)
    loop = LoopConfig(max_steps=max_steps, spacing=spacing)
    rows = []
    for i, (s, t) in enumerate(pts):
        spec = replace(scene, start=tuple(map(float, s)), target=tuple(map(float, t)))
        try:
            plan = planner.plan(s, t, guide=True, lookahead=loop.lookahead)
        except PlanningError:  # pragma: no cover - the pairs are drawn connected
            continue
        for name in controllers:
            r = run_hierarchical(world, spec, name, policy if name == "policy" else None,
                                 seed=seed * 1000 + i, loop=loop, plan=plan, record=False)
            rows.append({"pair": i, "controller": name, "start_x": s[0], "start_y": s[1],
                         "start_z": s[2], "target_x": t[0], "target_y": t[1],
                         "target_z": t[2], "straight_line": float(np.linalg.norm(t - s)),
                         "lattice_length": r.lattice_length, "path_length": r.path_length,
                         "reached": r.reached, "steps": r.steps, "time": r.time,
                         "time_ratio": r.time_ratio, "collisions": r.collisions,
                         "replans": r.replans, "final_distance": r.final_distance})
        if on_result is not None:
            on_result(i + 1)
    fits = []
    for name in controllers:
        ok = [r for r in rows if r["controller"] == name and r["reached"]]
        fit = fit_line([r["path_length"] for r in ok], [r["time"] for r in ok])
        # A trapped run or two pull the least-squares line; the median time ratio does not.
        ratios = [r["time_ratio"] for r in ok if r["time_ratio"] is not None]
        fit.update(controller=name, runs=sum(r["controller"] == name for r in rows),
                   speed=1.0 / fit["slope"] if fit["slope"] and fit["slope"] > 0 else math.nan,
                   median_time_ratio=float(np.median(ratios)) if ratios else math.nan)
        fits.append(fit)
    v_sp = scene.robot.v_sp
    return {"rows": rows, "fits": fits,
            "lower_bound_slope": 1.0 / v_sp if v_sp > 0 else math.nan,
            "v_sp": v_sp, "max_steps": max_steps, "control_dt": scene.robot.control_dt,
            "seed": seed, "pairs": pairs,
            "distance_range": list(distance_range), "nodes": planner.lattice.nodes,
            "cells": len(world.cells)}


# --- s4 / s5 ----------------------------------------------------------------------------------


def free_settings(study: str, seed: int = 0) -> list[tuple[str, RobotSpec, FlowSpec]]:
    """The three columns of Fig. S4 (r_vw) or S5 (flow), as (label, robot, flow)."""
    base = RobotSpec()
    if study == "s4":
        return [(f"r_vw = {r:g}", replace(base, r_vw=float(r)), FlowSpec()) for r in (1, 2, 4)]
    if study == "s5":
        v = random_direction(seed)
        out = [("no flow", base, FlowSpec())]
        for f in (0.5, 0.8):
            out.append((f"|u| = {f:g} v_sp", base,
                        FlowSpec(FlowKind.UNIFORM, tuple(float(c) for c in f * base.v_sp * v))))
        return out
    raise StudyError(f"study: expected one of {', '.join(STUDIES)} (got {study!r})")


def _hold_run(world, plan, scene: SceneSpec, target, controller: str, policy, seed: int,
              max_steps: int):
    """One navigation-and-localisation run: fly to ``target`` along ``plan`` and hold it for
    the budget."""
    from planner.hierarchy import Flight, LoopConfig

    loop = LoopConfig(max_steps=max_steps)
    flight = Flight(world, scene, scene.start, controller, policy, seed=seed, loop=loop)
    arrived = flight.follow(loop.proxies(world, plan), target, plan.replan,
                            loop.success_radius, max_steps, hold=True)
    return flight, arrived


def run_free_study(study: str, controllers: tuple[str, ...], policy=None, runs: int = 5,
                   seed: int = 0, max_steps: Optional[int] = None,
                   on_result: Optional[Callable[[int], None]] = None) -> dict:
    """Figs. S4/S5: per setting and controller, one run to each of the eight targets and
    ``runs`` runs to (-30, -30, -30), all holding the target for the whole budget.

    Returns
    -------
    dict
        ``settings`` (label, r_vw, flow velocity), ``rows`` (:data:`FREE_COLUMNS`; hold_distance
        is the mean distance to the target after arrival, a), ``tracks`` (per run: setting,
        controller, kind 'targets'/'localise', run, target, positions (S+1, 3), t, distance),
        ``summary`` (per setting and controller: success rate, median arrival time,
        mean hold distance).
    """
    from planner.geometry.world import World
    from planner.global_planner.planner import GlobalPlanner

    if runs < 1:
        raise StudyError(f"seeds: need at least 1 run (got {runs})")
    budget = FREE_BUDGETS[study] if max_steps is None else int(max_steps)
    settings = free_settings(study, seed)
    free = SceneSpec(vessel=VesselSpec("free"), start=(0.0, 0.0, 0.0), target=LOCALISE_TARGET)
    world = World.build(free.vessel)
    # One lattice for every run: free space has nothing to go around, the lattice only snaps
    # the endpoints (a coarse 2 a spacing is plenty).
    planner = GlobalPlanner.build(world, 2.0, endpoints=np.array([free.start, *FREE_TARGETS]))
    jobs = [("targets", t, k) for k, t in enumerate(FREE_TARGETS)]
    jobs += [("localise", LOCALISE_TARGET, k) for k in range(runs)]
    # A plan depends on the start and the target only, not on the robot or the flow.
    from planner.hierarchy import LoopConfig

    lookahead = LoopConfig().lookahead
    plans = {tuple(t): planner.plan(free.start, np.asarray(t, float), guide=True,
                                    lookahead=lookahead)
             for t in (*FREE_TARGETS, LOCALISE_TARGET)}
    rows, tracks = [], []
    done = 0
    for label, robot, flow in settings:
        scene = replace(free, robot=robot, flow=flow)
        for name in controllers:
            for kind, target, k in jobs:
                run_seed = seed * 1000 + (k if kind == "targets" else 100 + k)
                flight, arrived = _hold_run(world, plans[tuple(target)], scene,
                                            np.asarray(target, float),
                                            name, policy if name == "policy" else None,
                                            run_seed, budget)
                rec = flight.record.arrays()
                dist = rec["distance"]
                hold = float(dist[arrived:].mean()) if arrived is not None else math.nan
                rows.append({"setting": label, "controller": name, "kind": kind, "run": k,
                             "seed": run_seed, "target_x": target[0], "target_y": target[1],
                             "target_z": target[2], "reached": arrived is not None,
                             "arrival_step": arrived if arrived is not None else -1,
                             "arrival_time": (arrived * robot.control_dt
                                              if arrived is not None else math.nan),
                             "final_distance": float(dist[-1]), "hold_distance": hold,
                             "steps": flight.steps,
                             "collisions": int(flight.state.collisions[0]),
                             "replans": flight.replans})
                tracks.append({"setting": label, "controller": name, "kind": kind, "run": k,
                               "target": np.asarray(target, float), "positions": rec["position"],
                               "t": rec["t"], "distance": dist})
                done += 1
                if on_result is not None:
                    on_result(done)
    summary = []
    for label, _, _ in settings:
        for name in controllers:
            rs = [r for r in rows if r["setting"] == label and r["controller"] == name]
            ok = [r for r in rs if r["reached"]]
            summary.append({
                "setting": label, "controller": name, "runs": len(rs),
                "success_rate": len(ok) / len(rs),
                "median_arrival_time": (float(np.median([r["arrival_time"] for r in ok]))
                                        if ok else math.nan),
                "mean_hold_distance": (float(np.mean([r["hold_distance"] for r in ok]))
                                       if ok else math.nan)})
    return {"study": study, "max_steps": budget, "seed": seed, "runs": runs,
            "settings": [{"label": label, "r_vw": robot.r_vw,
                          "flow": list(flow.velocity) if flow.kind == FlowKind.UNIFORM else None}
                         for label, robot, flow in settings],
            "rows": rows, "tracks": tracks, "summary": summary,
            "control_dt": RobotSpec().control_dt}
