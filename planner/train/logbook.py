"""What a training run reports: the CSV log, its rows, and the evaluation of the actor.

A row is written every ``log_every`` updates and once more when the run stops between two
of them, so a run always leaves a log. Every ``eval_every`` updates (a multiple of
``log_every``) the row also carries ``eval_success``: the deterministic actor's success on
fixed tasks in every training world.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from planner.sim.dynamics import RobotState
from planner.sim.sensor import goal_vector
from planner.train.agent import Agent
from planner.train.config import TrainConfig, curriculum_distance
from planner.train.rollout import Rollout, TrainingWorld
from planner.train.tasks import sample_tasks

LOG_COLUMNS = [
    "updates", "episodes", "env_steps", "wall_seconds", "curriculum_distance", "success_rate",
    "mean_steps", "critic_loss", "actor_loss", "q_mean", "updates_per_second", "eval_success",
]

#: Finished episodes the success rate and mean episode length are taken over.
SUCCESS_WINDOW = 200

#: Seed of the evaluation tasks: the same tasks every time, so evaluations compare.
EVAL_SEED = 2022


def success_rate(recent: Sequence[tuple[bool, int]]) -> float:
    """Fraction of the last 200 finished episodes that reached their goal (0 when none)."""
    window = recent[-SUCCESS_WINDOW:]
    return float(np.mean([s for s, _ in window])) if window else 0.0


def evaluate(agent: Agent, worlds: Sequence[TrainingWorld], cfg: TrainConfig, reach: float,
             per_world: int = 16, distance: float = 12.0) -> float:
    """Success rate of the deterministic actor (no exploration noise, Brownian noise on).

    Parameters
    ----------
    agent : Agent
    worlds : sequence of TrainingWorld
        Each gets ``per_world`` tasks exactly ``distance`` (a) long, drawn with a fixed seed.
    cfg : TrainConfig
        ``max_steps`` and ``success_radius`` (a).
    reach : float
        Sensor reach for the goal input, a.

    Returns
    -------
    float
        Fraction of tasks whose robot came within the success radius.
    """
    rng = np.random.default_rng(EVAL_SEED)
    reached, total = 0, 0
    for w in worlds:
        start, heading, goal = sample_tasks(w.world, per_world, distance, distance, rng)
        state = RobotState.create(start, heading)
        done = np.zeros(per_world, dtype=bool)
        for _ in range(cfg.max_steps):
            img = w.sensor.images(state.positions, state.orientations)
            g = goal_vector(state.positions, state.orientations, goal, reach)
            w.sim.step(state, agent.act(img, g), rng)
            done |= np.linalg.norm(state.positions - goal, axis=1) <= cfg.success_radius
            if done.all():
                break
        reached += int(done.sum())
        total += per_world
    return reached / total


def _mean(values: list[float], skip_nan: bool = False) -> float:
    """Mean of one interval's metric; NaN when no update ran. ``skip_nan`` leaves out the
    NaN of updates without an actor step (all NaN: NaN, without numpy's warning)."""
    if skip_nan:
        values = values if any(not math.isnan(v) for v in values) else []
    if not values:
        return math.nan
    return float(np.nanmean(values) if skip_nan else np.mean(values))


class TrainingLog:
    """The run's ``log.csv``: the update metrics of one interval, summarised per row.

    Parameters
    ----------
    path : Path
        The CSV file; rows are appended (a resumed run continues its log).
    cfg : TrainConfig
    """

    def __init__(self, path: Path, cfg: TrainConfig):
        self.path = Path(path)
        self.cfg = cfg
        self.metrics: list[dict[str, float]] = []  # of the updates since the last row
        self.last: dict[str, float] | None = None  # the last row written

    def record(self, metrics: dict[str, float]) -> None:
        """Keep one update's metrics for the next row."""
        self.metrics.append(metrics)

    def row(self, updates: int, rollout: Rollout, wall_seconds: float, rate: float,
            eval_success: float = math.nan) -> dict[str, float]:
        """Append a row summarising the updates since the previous one, and return it.

        ``rate`` is the interval's updates per second.
        """
        recent = rollout.recent[-SUCCESS_WINDOW:]
        steps = [n for s, n in recent if s]
        m, self.metrics = self.metrics, []
        row = {
            "updates": updates,
            "episodes": rollout.episodes,
            "env_steps": rollout.env_steps,
            "wall_seconds": round(wall_seconds, 1),
            "curriculum_distance": round(curriculum_distance(self.cfg, rollout.episodes), 3),
            "success_rate": round(success_rate(recent), 4),
            "mean_steps": round(float(np.mean(steps)), 2) if steps else math.nan,
            "critic_loss": _mean([x["critic_loss"] for x in m]),
            "actor_loss": _mean([x["actor_loss"] for x in m], skip_nan=True),
            "q_mean": _mean([x["q_mean"] for x in m]),
            "updates_per_second": round(rate, 2),
            "eval_success": eval_success,
        }
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = not self.path.exists()
        with open(self.path, "a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=LOG_COLUMNS)
            if new:
                writer.writeheader()
            writer.writerow(row)
        self.last = row
        return row
