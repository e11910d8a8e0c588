"""Training tasks: a feasible start, a random heading and a feasible goal at most D(k) away."""

from __future__ import annotations

import numpy as np

from planner.geometry.placement import random_unit_vectors
from planner.geometry.world import World

#: Half-width of the box that free-space starts are drawn in, a.
FREE_BOX = 50.0


def sample_feasible(world: World, n: int, rng: np.random.Generator) -> np.ndarray:
    """n feasible robot centres drawn uniformly over the world's free volume, shape (n, 3)."""
    if world.vessel.is_free:
        return rng.uniform(-FREE_BOX, FREE_BOX, (n, 3))
    lo, hi = world.vessel.bounds()
    out = np.empty((0, 3))
    for _ in range(1000):
        cand = rng.uniform(lo, hi, (max(4 * n, 64), 3))
        out = np.concatenate([out, cand[world.feasible(cand)]])
        if len(out) >= n:
            return out[:n]
    raise RuntimeError("could not find feasible positions: is the world full of cells?")


def sample_tasks(
    world: World, n: int, max_distance: float, min_distance: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Starts (n, 3), unit headings (n, 3) and goals (n, 3) with ``|goal - start|`` uniform in
    [min_distance, max_distance] and both ends feasible."""
    max_distance = max(max_distance, min_distance)
    starts = sample_feasible(world, n, rng)
    goals = np.empty_like(starts)
    todo = np.arange(n)
    for _ in range(1000):
        d = rng.uniform(min_distance, max_distance, len(todo))
        cand = starts[todo] + d[:, None] * random_unit_vectors(rng, len(todo))
        ok = world.feasible(cand)
        goals[todo[ok]] = cand[ok]
        todo = todo[~ok]
        if not len(todo):
            break
    if len(todo):  # starts boxed in by cells: draw them again
        s, h, g = sample_tasks(world, len(todo), max_distance, min_distance, rng)
        starts[todo], goals[todo] = s, g
    return starts, random_unit_vectors(rng, n), goals


class OrnsteinUhlenbeck:
    """Per-robot OU exploration noise, one step per control step:
    η ← η + α (m - η) + σ N(0, 1)."""

    def __init__(self, n: int, dims: int, mean: float, sigma: float, theta: float):
        self.mean, self.sigma, self.theta = mean, sigma, theta
        self.state = np.full((n, dims), mean, dtype=np.float64)

    def reset(self, which: np.ndarray) -> None:
        self.state[which] = self.mean

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        self.state += self.theta * (self.mean - self.state) + self.sigma * rng.standard_normal(
            self.state.shape
        )
        return self.state.copy()
