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

from planner.local.observe import Observer
from planner.sim.dynamics import RobotState, Simulator
from planner.train.agent import Agent
from planner.train.config import TrainConfig, curriculum_distance
from planner.train.rollout import Rollout, TrainingWorld, train_robot
from planner.train.tasks import (ANCHOR_SPACING, occluded_world, sample_blocked,
                                 sample_occluded, sample_tasks)

LOG_COLUMNS = [
    "updates", "episodes", "env_steps", "wall_seconds", "curriculum_distance", "success_rate",
    "mean_steps", "critic_loss", "actor_loss", "q_mean", "updates_per_second", "eval_success",
    "eval_turn_per_step", "slope_at_zero", "turn_at_zero",
]

#: Angle of the goal off p for the slope at zero, rad.
SLOPE_ANGLE = 0.05

#: Finished episodes the success rate and mean episode length are taken over.
SUCCESS_WINDOW = 200

#: Seed of the evaluation tasks: the same tasks every time, so evaluations compare.
EVAL_SEED = 2022


def success_rate(recent: Sequence[tuple[bool, int]]) -> float:
    """Fraction of the last 200 finished episodes that reached their goal (0 when none)."""
    window = recent[-SUCCESS_WINDOW:]
    return float(np.mean([s for s, _ in window])) if window else 0.0


def evaluate(agent: Agent, worlds: Sequence[TrainingWorld], cfg: TrainConfig, reach: float,
             per_world: int = 16, distance: float = 12.0) -> dict[str, float]:
    """The deterministic actor (no exploration noise, Brownian noise on) on fixed tasks.

    Parameters
    ----------
    agent : Agent
    worlds : sequence of TrainingWorld
        Each gets ``per_world`` tasks exactly ``distance`` (a) long, drawn with a fixed seed
        (an occluded world: ``per_world`` occluded tasks of its own distribution; a blocked
        vessel: tasks whose straight line a cell or the wall blocks).
    cfg : TrainConfig
        ``max_steps``, ``success_radius`` (a), and the frame and sensor rule.
    reach : float
        Sensor reach for the goal input, a.

    Returns
    -------
    dict
        ``success``: fraction of tasks whose robot came within the success radius;
        ``turn_per_step``: mean angle between consecutive headings (rad) while flying;
        ``collisions_per_step``: collisions per control step while flying (a policy that
        scrapes along a cell arrives as often as one that flies round it);
        ``steps_per_task``: mean control steps a task took (``max_steps`` where it failed).
    """
    rng = np.random.default_rng(EVAL_SEED)
    obs = Observer.for_config(cfg)
    reached, total = 0, 0
    turned, flown, hits = 0.0, 0, 0
    for w in worlds:
        world, sim = w.world, w.sim
        if w.occluded:
            anchors = ANCHOR_SPACING * np.stack([np.arange(per_world), np.zeros(per_world),
                                                 np.zeros(per_world)], axis=1)
            start, heading, goal, cells = sample_occluded(anchors, rng)
            world = occluded_world(cells)
            sim = Simulator(world, train_robot(cfg))
        else:
            sample = sample_blocked if w.blocked else sample_tasks
            start, heading, goal = sample(w.world, per_world, distance, distance, rng)
        state = RobotState.create(start, heading)
        done = np.zeros(per_world, dtype=bool)
        e1 = None
        for _ in range(cfg.max_steps):
            e1, e2 = obs.frames(state.positions, state.orientations, goal, e1)
            img = obs.images(world, state.positions, state.orientations, e1, e2)
            g = obs.goal_inputs(state.positions, state.orientations, e1, e2, goal)
            before = state.orientations.copy()
            hit = obs.step(sim, state, agent.act(img, g), e1, e2, rng)
            hits += int(np.asarray(hit)[~done].sum())
            cos = np.clip((before * state.orientations).sum(axis=1), -1.0, 1.0)
            turned += float(np.arccos(cos)[~done].sum())
            flown += int((~done).sum())
            done |= np.linalg.norm(state.positions - goal, axis=1) <= cfg.success_radius
            if done.all():
                break
        reached += int(done.sum())
        total += per_world
    return {"success": reached / total, "turn_per_step": turned / max(flown, 1),
            "collisions_per_step": hits / max(flown, 1), "steps_per_task": flown / max(total, 1)}


def turn_at_zero(agent: Agent, cfg: TrainConfig, reach: float) -> float:
    """|w| of the deterministic actor with an empty image and the goal 12 a dead ahead, p
    horizontal: greedy's is 0. In the goal-aligned frame, where e1 always points at the goal,
    a w1 bias here overshoots every step and makes the heading weave however small the slope
    at zero is."""
    w = cfg.network.sensor_width
    img = np.zeros((1, w, w, w), dtype=np.uint8)
    goal = np.array([[min(12.0, reach) / reach, 0.0, 0.0, 1.0, 0.0, 0.0]], dtype=np.float32)
    return float(np.linalg.norm(agent.act(img, goal)[0]))


def slope_at_zero(agent: Agent, cfg: TrainConfig, reach: float,
                  angle: float = SLOPE_ANGLE) -> float:
    """dw1/dθ of the deterministic actor at θ = 0, per rad: empty image, the goal 12 a away
    at ±``angle`` off p toward ±e1, p horizontal. Greedy's deadbeat slope is 1 / (w*_max Δt)
    = 0.5; a slope above 1 makes the heading overshoot and weave (issue 11)."""
    w = cfg.network.sensor_width
    img = np.zeros((2, w, w, w), dtype=np.uint8)
    r = min(12.0, reach) / reach
    goals = np.array([[r * np.cos(a), r * np.sin(a), 0.0, 1.0, 0.0, 0.0]
                      for a in (angle, -angle)], dtype=np.float32)
    w1 = agent.act(img, goals)[:, 0]
    return float((w1[0] - w1[1]) / (2 * angle))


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
            eval_success: float = math.nan, eval_turn: float = math.nan,
            slope: float = math.nan, turn_zero: float = math.nan) -> dict[str, float]:
        """Append a row summarising the updates since the previous one, and return it.

        ``rate`` is the interval's updates per second; ``eval_turn`` the evaluation's turn
        per step (rad) and ``slope`` the actor's slope at zero (per rad).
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
            "eval_turn_per_step": eval_turn,
            "slope_at_zero": slope,
            "turn_at_zero": turn_zero,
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
