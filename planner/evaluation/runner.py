"""Running evaluation cases: each case rebuilds its world from its spec, plans once (on what the
global layer knows: the case's own global map, else the caller's) and flies every requested
controller through the same plan."""

from __future__ import annotations

import csv
import functools
import hashlib
from dataclasses import replace
from pathlib import Path
from typing import Callable, Iterable, Optional

from planner.evaluation.compare import BASELINE, paired_with_baseline
from planner.evaluation.suites import Case, group_of, keep_clear, motion_stats, summary_stats
from planner.geometry.world import World
from planner.global_planner.planner import GlobalPlanner
from planner.hierarchy import LoopConfig, RunResult, run_hierarchical
from planner.util.threads import one_torch_thread

#: The documented columns of runs.csv, in their order (docs/method.md §9): the case and the
#: controller, the run's results, and what it flew with (global map to flow knowledge). New
#: ones go at the end, so a reader by position keeps reading the old ones; :func:`write_rows`
#: adds any other key a row carries after these.
ROW_COLUMNS = ["suite", "config", "group", "seed", "controller", "reached", "steps", "time",
               "final_distance", "path_length", "lattice_length", "time_ratio", "collisions",
               "replans", "trajectory_length", "turn_per_step", "pushes", "global_map", "proxy",
               "model", "model_hash", "local_detour", "replan_every", "flow_knowledge",
               "detour_steps", "tracking_noise", "tracking_latency", "tracking_every",
               "pulse_period", "pulse_amplitude"]

@functools.lru_cache(maxsize=4)
def cached_policy(path: Optional[str]):
    """The policy at ``path`` (None: the shipped one), loaded once per process."""
    from planner.local.policy_io import load_policy

    return load_policy(path)


@functools.lru_cache(maxsize=4)
def model_identity(path: Optional[str]) -> tuple[str, str]:
    """The policy file at ``path`` (None: the shipped one) and the first 12 hex digits of the
    sha256 of its bytes: the name can stay while the weights change, the hash cannot."""
    from planner.util.resources import default_policy_path

    file = Path(path) if path else default_policy_path()
    return str(file), hashlib.sha256(file.read_bytes()).hexdigest()[:12]


def flown_with(case: Case, controller: str, loop: LoopConfig,
               model: Optional[str] = None) -> dict:
    """What a row records of how its run flew, every setting as it took effect.

    ``model`` and ``model_hash`` (:func:`model_identity`; empty for greedy and potential),
    ``local_detour`` (the override, else the policy file's own, ``none`` for greedy and
    potential), ``global_map``, ``proxy``, ``replan_every`` (the interval the loop used: its
    default depends on whether the cells move), ``flow_knowledge``, the scene's tracking (σ,
    k, m: 0, 0, 1 for the truth) and its pulse (period and amplitude, empty for a steady
    flow). ``loop`` is the case's (:func:`case_loop`).
    """
    path, digest, own_detour = "", "", "none"
    if controller == "policy":
        path, digest = model_identity(model)
        own_detour = cached_policy(model).local_detour
    return {"model": path, "model_hash": digest,
            "local_detour": loop.local_detour or own_detour, "global_map": loop.global_map,
            "proxy": loop.proxy,
            "replan_every": loop.replan_period(moving=case.scene.rbc.motion.moving),
            "flow_knowledge": loop.flow_knowledge,
            **_conditions(case.scene)}


def _conditions(scene) -> dict:
    """The lab conditions a scene flies under: its tracking and its pulse."""
    tracking, pulse = scene.robot.tracking, scene.flow.pulsatile
    return {"tracking_noise": tracking.noise, "tracking_latency": tracking.latency,
            "tracking_every": tracking.every,
            "pulse_period": "" if pulse is None else pulse.period,
            "pulse_amplitude": "" if pulse is None else pulse.amplitude}


def case_loop(case: Case, loop: Optional[LoopConfig] = None) -> LoopConfig:
    """The loop a case flies: ``loop`` (default: ``LoopConfig()``) with the case's step
    budget, and the case's own proxy rule, global map (the sensing suites') or flow knowledge
    (``estimated-flow``'s) where it has one."""
    loop = loop or LoopConfig()
    return replace(loop, max_steps=case.max_steps, proxy=case.proxy or loop.proxy,
                   global_map=case.global_map or loop.global_map,
                   flow_knowledge=case.flow_knowledge or loop.flow_knowledge)


def fly_case(case: Case, controllers: tuple[str, ...], loop: LoopConfig,
             model: Optional[str] = None,
             record: bool = False) -> tuple[World, list[RunResult]]:
    """The case's world and one :class:`~planner.hierarchy.RunResult` per controller flown
    under ``loop`` (:func:`case_loop`; its ``spacing`` is the lattice's), with its
    step-by-step record when ``record``."""
    one_torch_thread()
    spacing = loop.spacing
    world = World.from_scene(case.scene, keep_clear=keep_clear(case))
    planner = GlobalPlanner.build(loop.known_world(world), spacing,
                                  endpoints=(case.scene.start, case.scene.target))
    plan = planner.plan(case.scene.start, case.scene.target, guide=True)
    # Among moving cells the re-planner's lattice is the vessel's alone: one for all controllers.
    vessel_planner = None
    if case.scene.rbc.motion.moving and loop.global_map == "cells":
        vessel_planner = GlobalPlanner.build(world.vessel_only, spacing,
                                             endpoints=(case.scene.start, case.scene.target))
    results = []
    for name in controllers:
        policy = cached_policy(model) if name == "policy" else None
        results.append(run_hierarchical(world, case.scene, name, policy, seed=case.seed,
                                        loop=loop, plan=plan, record=record,
                                        vessel_planner=vessel_planner))
    return world, results


def run_case(case: Case, controllers: tuple[str, ...], model: Optional[str] = None,
             loop: Optional[LoopConfig] = None) -> list[dict]:
    """Rows (one per controller) of one case. A pure function of its arguments.

    Parameters
    ----------
    case : Case
    controllers : tuple of str
    model : str, optional
        The policy file (None: the shipped one), for the ``policy`` controller.
    loop : LoopConfig, optional
        The loop every case flies (lattice spacing, proxy rule, global map, re-plan interval,
        local detour; default ``LoopConfig()``); :func:`case_loop` sets the case's budget, and
        a case's own proxy rule or global map (the sensing suites') wins.
    """
    loop = case_loop(case, loop)
    _, results = fly_case(case, controllers, loop, model)
    return [{"suite": case.suite, "config": case.config, "group": group_of(case),
             "seed": case.seed, **result.summary(),
             **flown_with(case, result.controller, loop, model)} for result in results]


def evaluate_cases(cases: Iterable[Case], controllers: tuple[str, ...],
                   model: Optional[str] = None, loop: Optional[LoopConfig] = None,
                   on_result: Optional[Callable[[list[dict]], None]] = None,
                   backend: str = "serial", workers: Optional[int] = None,
                   ray_address: Optional[str] = None) -> list[dict]:
    """All rows of all cases, in case order, whichever backend runs them (``model`` and
    ``loop`` as :func:`run_case`)."""
    from planner.evaluation.executors import run_jobs

    job = functools.partial(run_case, controllers=controllers, model=model, loop=loop)
    results = run_jobs(job, list(cases), backend, workers, ray_address,
                       name=lambda c: f"{c.name} seed {c.seed}", on_result=on_result)
    return [row for case_rows in results for row in case_rows]


def summarise(rows: list[dict]) -> list[dict]:
    """One entry per (group, controller), in first-seen order (docs/method.md §9 ``evaluate``
    keys), with the global map and proxy rule the group flew when the rows record them, and,
    for a controller other than greedy where greedy flew the same cases, ``vs_greedy``: the
    case-by-case comparison of :func:`~planner.evaluation.compare.paired_with_baseline`."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["group"], r["controller"]), []).append(r)
    out = []
    for (g, c), rs in groups.items():
        entry = {"name": g, "controller": c, **summary_stats(rs)}
        if all("turn_per_step" in r for r in rs):
            entry.update(motion_stats(rs))
        for key in ("global_map", "proxy"):
            if key in rs[0]:
                entry[key] = rs[0][key]
        base = groups.get((g, BASELINE))
        if c != BASELINE and base and all("seed" in r and "config" in r for r in rs + base):
            entry["vs_greedy"] = paired_with_baseline(rs + base, c)
        out.append(entry)
    return out


def write_rows(rows: list[dict], path: Path) -> None:
    """runs.csv: one row per run, the :data:`ROW_COLUMNS` the rows carry, then any other key
    of theirs (nothing a row records is dropped)."""
    from planner.util.atomic import atomic_path
    from planner.util.table_columns import columns_of

    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=columns_of(rows, ROW_COLUMNS))
            w.writeheader()
            w.writerows(rows)
