"""Training tasks: a feasible start, a random heading and a feasible goal at most D(k) away."""

from __future__ import annotations

import numpy as np

from planner.config import CellSpec, RbcSpec, VesselSpec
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


#: Spacing of the points at which a start–goal segment is tested for a blocked view, a.
SEGMENT_STEP = 0.5


def segment_blocked(world: World, starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Whether the straight segment from each start to its goal leaves the feasible set
    (a cell or the wall in the way), tested every :data:`SEGMENT_STEP` a; shape (n,) bool."""
    starts = np.asarray(starts, dtype=np.float64).reshape(-1, 3)
    goals = np.asarray(goals, dtype=np.float64).reshape(-1, 3)
    if not len(starts):
        return np.zeros(0, dtype=bool)
    length = np.linalg.norm(goals - starts, axis=1)
    k = max(2, int(np.ceil(length.max() / SEGMENT_STEP)) + 1)
    # The same points along a segment whatever else is in the batch: every SEGMENT_STEP, then
    # the goal (repeated to fill the row).
    along = np.minimum(SEGMENT_STEP * np.arange(k)[None, :], length[:, None])
    t = (along / np.maximum(length, 1e-12)[:, None])[:, :, None]
    points = starts[:, None, :] + t * (goals - starts)[:, None, :]
    return ~world.feasible(points.reshape(-1, 3)).reshape(len(starts), k).all(axis=1)


def sample_blocked(
    world: World, n: int, max_distance: float, min_distance: float, rng: np.random.Generator,
    tries: int = 50,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tasks as :func:`sample_tasks` whose straight start–goal segment is blocked by the cells
    or the wall, so the goal is out of sight as a global layer that plans on the vessel alone
    would hand it over. Where ``tries`` batches find none for some robots, they keep a task
    in plain sight (a world without cells has none blocked).

    Returns
    -------
    starts, headings, goals : ndarray, shape (n, 3)
    """
    starts, headings, goals = sample_tasks(world, n, max_distance, min_distance, rng)
    todo = np.nonzero(~segment_blocked(world, starts, goals))[0]
    for _ in range(tries):
        if not len(todo):
            break
        # Short tasks are seldom blocked: draw several candidates per robot still to serve.
        s, h, g = sample_tasks(world, 8 * len(todo), max_distance, min_distance, rng)
        found = np.nonzero(segment_blocked(world, s, g))[0][:len(todo)]
        served, todo = todo[:len(found)], todo[len(found):]
        starts[served], headings[served], goals[served] = s[found], h[found], g[found]
    return starts, headings, goals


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


# --- goals hidden behind a cell (the "occluded" training world) ----------------------------------

#: Start–goal distance of an occluded task, a (uniform).
OCCLUDED_DISTANCE = (12.0, 30.0)
#: Scale of the occluding cell (8 s a across), uniform.
OCCLUDER_SCALE = (1.5, 2.0)
#: Where the cell's centre sits on the start–goal segment, as a fraction of it, uniform.
OCCLUDER_FRACTION = (0.35, 0.65)
#: Largest tilt of the cell's axis away from the start–goal line, rad (≈ 25°: roughly face-on).
OCCLUDER_TILT = 0.45
#: Robot j of an occluded world flies around (j · spacing, 0, 0): far enough that no robot
#: meets another's cell in a 100-step episode (at most 200 a of travel).
ANCHOR_SPACING = 1000.0


def tilted(axis: np.ndarray, max_angle: float, rng: np.random.Generator) -> np.ndarray:
    """Unit vectors (n, 3) within ``max_angle`` (rad) of the unit ``axis`` rows, uniform in
    the tilt's direction and in its angle."""
    n = len(axis)
    side = random_unit_vectors(rng, n)
    side -= (side * axis).sum(axis=1, keepdims=True) * axis
    side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-12)
    angle = rng.uniform(0.0, max_angle, n)[:, None]
    return np.cos(angle) * axis + np.sin(angle) * side


def sample_occluded(anchors: np.ndarray, rng: np.random.Generator, tries: int = 50):
    """Occluded tasks in free space: the goal hidden behind one cell on the straight line.

    For each anchor: the start at the anchor, a random heading, the goal at a distance
    uniform in :data:`OCCLUDED_DISTANCE` in a random direction u, and a cell of scale
    uniform in :data:`OCCLUDER_SCALE` centred on the segment (fraction uniform in
    :data:`OCCLUDER_FRACTION`), its axis within :data:`OCCLUDER_TILT` of u (face-on to the
    robot). A draw whose start or goal is not a feasible centre is drawn again.

    Parameters
    ----------
    anchors : ndarray, shape (n, 3)
        Each task's start, a.
    rng : Generator

    Returns
    -------
    starts, headings, goals : ndarray, shape (n, 3)
    cells : list of CellSpec, length n
    """
    n = len(anchors)
    starts = np.asarray(anchors, dtype=np.float64).reshape(n, 3).copy()
    goals = np.empty((n, 3))
    centres = np.empty((n, 3))
    axes = np.empty((n, 3))
    scales = np.empty(n)
    todo = np.arange(n)
    for _ in range(tries):
        k = len(todo)
        u = random_unit_vectors(rng, k)
        dist = rng.uniform(*OCCLUDED_DISTANCE, k)
        goals[todo] = starts[todo] + dist[:, None] * u
        centres[todo] = starts[todo] + (rng.uniform(*OCCLUDER_FRACTION, k) * dist)[:, None] * u
        axes[todo] = tilted(u, OCCLUDER_TILT, rng)
        scales[todo] = rng.uniform(*OCCLUDER_SCALE, k)
        ok = np.empty(k, dtype=bool)
        for m, i in enumerate(todo):  # one cell at a time: tasks are far apart anyway
            cell = CellSpec(tuple(centres[i]), tuple(axes[i]), float(scales[i]))
            world = World.from_specs(VesselSpec("free"), RbcSpec(cells=(cell,)))
            ok[m] = bool(world.feasible(np.stack([starts[i], goals[i]])).all())
        todo = todo[~ok]
        if not len(todo):
            break
    if len(todo):
        raise RuntimeError("could not draw occluded tasks with feasible ends")
    cells = [CellSpec(tuple(map(float, centres[i])), tuple(map(float, axes[i])),
                      float(scales[i])) for i in range(n)]
    return starts, random_unit_vectors(rng, n), goals, cells


def occluded_world(cells) -> World:
    """Free space with the listed cells (CellSpec), as the occluded training world."""
    return World.from_specs(VesselSpec("free"), RbcSpec(cells=tuple(cells)))
