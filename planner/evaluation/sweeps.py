"""Sweeps of `survey` over seeds and of `shortest-path --pairs` on any executor.

Each job is a pure function of a small spec (the scene, a seed, options) and rebuilds its
world and lattice inside the worker, so the serial run, worker processes and a Ray cluster
return the same numbers (wall-clock fields such as ``build_seconds`` aside).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from planner.config import SceneSpec
from planner.evaluation.executors import run_jobs
from planner.util.threads import one_torch_thread


# =============================================================================================
# shortest-path --pairs


@dataclass(frozen=True)
class PairsChunk:
    """Pairs ``first`` … ``stop - 1`` of the ``count`` pairs that ``seed`` draws in a scene."""

    scene: SceneSpec
    spacing: float
    dijkstra: str
    count: int
    seed: int
    first: int
    stop: int


def _scene_planner(scene: SceneSpec, spacing: float, dijkstra: str = "scipy"):
    from planner.geometry.world import World
    from planner.global_planner.planner import GlobalPlanner

    world = World.from_scene(scene)
    endpoints = np.array([scene.start, scene.target], dtype=float)
    return GlobalPlanner.build(world, spacing, endpoints=endpoints, backend=dijkstra)


def pairs_chunk(job: PairsChunk) -> dict:
    """Rows of one chunk of pairs, with the lattice figures of the worker's rebuild."""
    from planner.global_planner.pairs import pair_row, sample_pairs

    planner = _scene_planner(job.scene, job.spacing, job.dijkstra)
    points = sample_pairs(planner, job.count, job.seed)
    rows = [pair_row(planner, i, *points[i]) for i in range(job.first, job.stop)]
    lat = planner.lattice
    return {"rows": rows, "nodes": lat.nodes, "edges": lat.edges, "spacing": lat.spacing,
            "build_seconds": planner.build_seconds}


def pairs_sweep(scene: SceneSpec, count: int, seed: int = 0, spacing: float = 1.0,
                dijkstra: str = "scipy", executor: str = "process",
                workers: Optional[int] = None, ray_address: Optional[str] = None,
                chunks: Optional[int] = None,
                progress: Optional[Callable[[int], None]] = None) -> dict:
    """:func:`planner.global_planner.pairs.random_pairs` split into chunks over an executor.

    Every chunk rebuilds the scene's lattice (seconds for the largest vessels), so the pairs
    go out in a few chunks, two per worker by default, not one job per pair.

    Returns
    -------
    dict
        ``{"pairs": rows, "summary": {...}}`` as ``random_pairs``; ``summary.build_seconds``
        is the slowest worker's lattice build.
    """
    from planner.global_planner.pairs import summarise_pairs

    n_chunks = chunks or 2 * (workers or os.cpu_count() or 1)
    n_chunks = max(1, min(count, n_chunks))
    bounds = np.linspace(0, count, n_chunks + 1).round().astype(int)
    jobs = [PairsChunk(scene, spacing, dijkstra, count, seed, int(a), int(b))
            for a, b in zip(bounds[:-1], bounds[1:])]
    done = [0]

    def arrived(result: dict) -> None:
        done[0] += len(result["rows"])
        if progress is not None:
            progress(done[0])

    results = run_jobs(pairs_chunk, jobs, executor, workers, ray_address,
                       name=lambda j: f"pairs {j.first}-{j.stop - 1} (seed {j.seed})",
                       on_result=arrived)
    rows = [row for r in results for row in r["rows"]]
    first = results[0]
    summary = summarise_pairs(rows, seed, first["nodes"], first["edges"], first["spacing"])
    summary["build_seconds"] = max(r["build_seconds"] for r in results)
    return {"pairs": rows, "summary": summary}


# =============================================================================================
# survey over seeds


@dataclass(frozen=True)
class SurveyJob:
    """One survey of a scene with one seed (initial heading and Brownian noise)."""

    scene: SceneSpec
    seed: int
    controller: str
    model: Optional[str]
    config: object  # planner.survey.SurveyConfig


def survey_job(job: SurveyJob) -> dict:
    """The survey summary (``SurveyResult.summary()``) of one seed."""
    from planner.evaluation.runner import cached_policy
    from planner.geometry.world import World
    from planner.survey import run_survey

    one_torch_thread()
    world = World.from_scene(job.scene)
    policy = cached_policy(job.model) if job.controller == "policy" else None
    result = run_survey(world, job.scene, job.controller, policy, seed=job.seed,
                        config=job.config)
    return result.summary()


SURVEY_COLUMNS = ["seed", "coverage", "waypoints", "visited", "steps", "time",
                  "lower_bound_time", "time_ratio", "time_to_95", "collisions", "replans",
                  "trajectory_length"]


def survey_sweep(scene: SceneSpec, seeds: list[int], controller: str = "policy",
                 model: Optional[str] = None, config=None, executor: str = "serial",
                 workers: Optional[int] = None, ray_address: Optional[str] = None,
                 on_result: Optional[Callable[[dict], None]] = None) -> dict:
    """Survey one scene once per seed and aggregate.

    Returns
    -------
    dict
        The docs/method.md §9 ``survey`` keys as means over the seeds (``waypoints`` and
        ``lower_bound_time`` are the same for every seed: the tour does not depend on it),
        the worst coverage and time ratio, and ``runs``: every seed's full summary.
    """
    from planner.survey import SurveyConfig

    config = config or SurveyConfig()
    jobs = [SurveyJob(scene, int(s), controller, model, config) for s in seeds]
    runs = run_jobs(survey_job, jobs, executor, workers, ray_address,
                    name=lambda j: f"survey seed {j.seed}", on_result=on_result)
    return aggregate_surveys(runs)


def aggregate_surveys(runs: list[dict]) -> dict:
    """Means over seeds of the per-seed survey summaries (None where any seed has None)."""

    def mean(key: str):
        vals = [r[key] for r in runs]
        if any(v is None for v in vals):
            return None
        return float(np.mean(vals))

    def worst(key: str, fn):
        vals = [r[key] for r in runs if r[key] is not None and math.isfinite(r[key])]
        return float(fn(vals)) if vals else None

    first = runs[0]
    return {
        "coverage": mean("coverage"),
        "waypoints": first["waypoints"],
        "visited": mean("visited"),
        "steps": mean("steps"),
        "time": mean("time"),
        "lower_bound_time": first["lower_bound_time"],
        "time_ratio": mean("time_ratio"),
        "min_coverage": worst("coverage", min),
        "max_time_ratio": worst("time_ratio", max),
        "seeds": [r["seed"] for r in runs],
        "pattern": first["pattern"],
        "controller": first["controller"],
        "runs": runs,
    }
