"""Running evaluation cases: each case rebuilds its world from its spec, plans once and flies
every requested controller through the same plan."""

from __future__ import annotations

import csv
import functools
from pathlib import Path
from typing import Callable, Iterable, Optional

from planner.evaluation.suites import Case, group_of, keep_clear, summary_stats
from planner.geometry.world import World
from planner.global_planner.planner import GlobalPlanner
from planner.hierarchy import LoopConfig, run_hierarchical

ROW_COLUMNS = ["suite", "config", "group", "seed", "controller", "reached", "steps", "time",
               "final_distance", "path_length", "lattice_length", "time_ratio", "collisions",
               "replans", "trajectory_length"]


@functools.lru_cache(maxsize=4)
def cached_policy(path: Optional[str]):
    """The policy at ``path`` (None: the shipped one), loaded once per process."""
    from planner.local.policy_io import load_policy

    return load_policy(path)


def run_case(case: Case, controllers: tuple[str, ...], model: Optional[str] = None,
             spacing: float = 1.0, proxy: str = "sight") -> list[dict]:
    """Rows (one per controller) of one case. A pure function of its arguments.

    ``proxy`` is :attr:`planner.hierarchy.LoopConfig.proxy`.
    """
    import torch

    torch.set_num_threads(1)
    world = World.from_scene(case.scene, keep_clear=keep_clear(case))
    planner = GlobalPlanner.build(world, spacing, endpoints=(case.scene.start, case.scene.target))
    plan = planner.plan(case.scene.start, case.scene.target, guide=True)
    rows = []
    for name in controllers:
        policy = cached_policy(model) if name == "policy" else None
        result = run_hierarchical(world, case.scene, name, policy, seed=case.seed,
                                  loop=LoopConfig(max_steps=case.max_steps, proxy=proxy),
                                  plan=plan, record=False)
        rows.append({"suite": case.suite, "config": case.config, "group": group_of(case),
                     "seed": case.seed, **result.summary()})
    return rows


def evaluate_cases(cases: Iterable[Case], controllers: tuple[str, ...],
                   model: Optional[str] = None, spacing: float = 1.0,
                   on_result: Optional[Callable[[list[dict]], None]] = None,
                   backend: str = "serial", workers: Optional[int] = None,
                   ray_address: Optional[str] = None, proxy: str = "sight") -> list[dict]:
    """All rows of all cases, in case order, whichever backend runs them."""
    from planner.evaluation.executors import run_jobs

    job = functools.partial(run_case, controllers=controllers, model=model, spacing=spacing,
                            proxy=proxy)
    results = run_jobs(job, list(cases), backend, workers, ray_address,
                       name=lambda c: f"{c.name} seed {c.seed}", on_result=on_result)
    return [row for case_rows in results for row in case_rows]


def summarise(rows: list[dict]) -> list[dict]:
    """One entry per (group, controller), in first-seen order (SPEC §9 ``evaluate`` keys)."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["group"], r["controller"]), []).append(r)
    return [{"name": g, "controller": c, **summary_stats(rs)} for (g, c), rs in groups.items()]


def write_rows(rows: list[dict], path: Path) -> None:
    from planner.util.atomic import atomic_path

    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=ROW_COLUMNS, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
