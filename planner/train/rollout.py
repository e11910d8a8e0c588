"""Rollout: the training worlds and the batch of robots that explores them.

``n_robots`` robots are spread evenly over the training worlds and stepped together, each
running its own episode:

1. every robot observes (sensor image, goal input) and acts: ``a = sat(μ(s) + η_OU)``,
   μ the stages of :mod:`planner.local.stages` it will fly with (detour included), ``sat``
   flight's saturation (:func:`planner.local.steering.saturate`)
   (with probability ``random_action_prob`` a uniformly random action instead); a robot of an
   ``occluded`` or ``blocked:`` world whose episode a guide flies (``guide_prob``) takes the
   guide's turn plus the same noise instead of μ(s) (:mod:`planner.train.guide`);
2. the simulator advances all robots one control step (Eq. 1, noise on);
3. a robot within ``success_radius`` of its goal, or out of steps, ends its episode: the
   episode goes to the replay memory whole, and the robot gets a new task whose start–goal
   distance is at most D(k), k the number of episodes begun so far. A vessel's cells are
   placed afresh every ``reseed_every`` episodes in it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from planner.config import RbcSpec, RobotSpec, VesselSpec, load_scene
from planner.geometry.world import World
from planner.sim.dynamics import RobotState, Simulator
from planner.train.config import TrainConfig, curriculum_distance
from planner.local.observe import Observer
from planner.local.steering import saturate, turn_toward
from planner.sim.frame import frame_components
from planner.train.guide import PathGuide, detour_directions
from planner.train.replay import HindsightReplay
from planner.train.tasks import (ANCHOR_SPACING, OrnsteinUhlenbeck, occluded_world,
                                 sample_blocked, sample_occluded, sample_tasks)

#: The robot the policy is trained for (docs/method.md §1 defaults): v* = 100 a/τ,
#: w*_max = 100 rad/τ.
TRAIN_ROBOT = RobotSpec()

#: Offset between the cell seeds of successive generations of one training vessel.
RESEED_STRIDE = 7919

#: Finished episodes remembered for the success rate and mean episode length.
RECENT_EPISODES = 400

#: Prefix of an environment whose tasks hide the goal behind the vessel's cells.
BLOCKED_PREFIX = "blocked:"


def train_robot(cfg: TrainConfig) -> RobotSpec:
    """The training robot of a config: docs/method.md §1's, with the config's turn radius."""
    return dataclasses.replace(TRAIN_ROBOT, r_vw=cfg.robot_r_vw)


@dataclass
class TrainingWorld:
    """One training environment and the robots assigned to it."""

    name: str
    vessel: VesselSpec
    rbc: RbcSpec
    world: World
    sim: Simulator
    slots: np.ndarray
    """Indices (into the robot batch) of the robots in this world."""
    episodes: int = 0
    """Episodes begun in this world."""
    generation: int = 0
    """How many times its cells were placed afresh."""
    occluded: bool = False
    """An ``occluded`` world: free space, one listed cell per robot hiding its goal."""
    cells: list | None = None
    """The occluded world's cells (CellSpec), one per slot, in slot order."""
    blocked: bool = False
    """A ``blocked:`` vessel: its tasks' straight lines cross a cell or the wall
    (:func:`~planner.train.tasks.sample_blocked`)."""
    guide: PathGuide | None = None
    """A blocked vessel's path guide (when episodes are guided), planned on its cells."""

    def anchors(self, slots: np.ndarray) -> np.ndarray:
        """Where the robots ``slots`` of an occluded world start, shape (n, 3), a."""
        where = np.searchsorted(self.slots, slots)
        return np.stack([ANCHOR_SPACING * where, 0.0 * where, 0.0 * where], axis=1)

    def place_occluders(self, slots: np.ndarray, cells: list, cfg: TrainConfig) -> None:
        """Replace the cells of the robots ``slots`` (occluded world) and rebuild it."""
        for s, cell in zip(np.searchsorted(self.slots, slots), cells):
            self.cells[s] = cell
        self.world = occluded_world(self.cells)
        self.sim = Simulator(self.world, train_robot(cfg))

    def regenerate(self, generation: int, cfg: TrainConfig) -> None:
        """Place the cells of generation ``generation`` (seed rbc.seed + 7919 · generation)."""
        self.generation = generation
        rbc = RbcSpec(self.rbc.volume_fraction, self.rbc.scale,
                      self.rbc.seed + RESEED_STRIDE * generation)
        self.world, self.sim = make_world(self.vessel, rbc, cfg)
        if self.guide is not None:
            self.guide = PathGuide(self.world)


def make_world(vessel: VesselSpec, rbc: RbcSpec, cfg: TrainConfig) -> tuple[World, Simulator]:
    """A world with its cells placed and the training robot's simulator."""
    world = World.from_specs(vessel, rbc)
    return world, Simulator(world, train_robot(cfg))


def build_worlds(cfg: TrainConfig) -> list[TrainingWorld]:
    """The config's environments (scene files or ``free``), robots dealt round-robin."""
    worlds = []
    for i, name in enumerate(cfg.environments):
        slots = np.arange(i, cfg.n_robots, len(cfg.environments))
        if name == "occluded":
            vessel = VesselSpec("free")
            world, sim = make_world(vessel, RbcSpec(), cfg)
            worlds.append(TrainingWorld(name, vessel, RbcSpec(), world, sim, slots,
                                        occluded=True, cells=[None] * len(slots)))
            continue
        blocked = name.startswith(BLOCKED_PREFIX)
        if name == "free":
            vessel, rbc = VesselSpec("free"), RbcSpec()
        else:
            # load_scene reads "data/NAME.yaml" as the bundled scene where no such file lies
            # under the working folder, so a config trains from any folder or an installed wheel
            scene = load_scene(name.removeprefix(BLOCKED_PREFIX))
            vessel, rbc = scene.vessel, scene.rbc
        world, sim = make_world(vessel, rbc, cfg)
        guide = PathGuide(world) if blocked and cfg.guide_prob else None
        worlds.append(TrainingWorld(name, vessel, rbc, world, sim, slots,
                                    blocked=blocked, guide=guide))
    return worlds


def _empty_episode() -> dict[str, list]:
    return {k: [] for k in ("img0", "pos0", "ori0", "action", "img1", "pos1", "ori1",
                            "e10", "e11", "hits", "demo")}


class Rollout:
    """The robot batch: tasks, exploration noise, one control step at a time.

    Parameters
    ----------
    cfg : TrainConfig
    worlds : list of TrainingWorld
    replay : HindsightReplay
        Finished episodes are added to it.
    task_rng, noise_rng, sim_rng : numpy Generator
        Task sampling; exploration (OU and ε-random actions); Brownian noise of Eq. 1.

    Attributes
    ----------
    episodes : int
        Episodes begun, over all worlds (the curriculum's k).
    env_steps : int
        Control steps of the whole batch.
    recent : list of (bool, int)
        (success, steps) of the last finished episodes, oldest first.
    """

    def __init__(self, cfg: TrainConfig, worlds: list[TrainingWorld], replay: HindsightReplay,
                 task_rng: np.random.Generator, noise_rng: np.random.Generator,
                 sim_rng: np.random.Generator):
        self.cfg = cfg
        self.worlds = worlds
        self.replay = replay
        self.task_rng, self.noise_rng, self.sim_rng = task_rng, noise_rng, sim_rng
        self.reach = 0.5 * cfg.network.sensor_width * cfg.sensor_pixel
        self.observer = Observer.for_config(cfg)
        self.episodes = 0
        self.env_steps = 0
        self.recent: list[tuple[bool, int]] = []
        n = cfg.n_robots
        self.state = RobotState.create(np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0], (n, 1)))
        self.goals = np.zeros((n, 3))
        self.steps = np.zeros(n, dtype=np.int64)
        self.guided = np.zeros(n, dtype=bool)  # this episode flown by the guide
        robot = train_robot(cfg)
        self.turn = robot.w_max * robot.control_dt  # rad per step at |w| = 1
        self.ou = OrnsteinUhlenbeck(n, 2, cfg.ou_mean, cfg.ou_sigma, cfg.ou_theta)
        self.buffers: list[dict[str, list]] = [_empty_episode() for _ in range(n)]
        self.images = np.zeros((n,) + (cfg.network.sensor_width,) * 3, dtype=np.uint8)
        # Each robot's frame vectors for its current image (the goal-aligned frame carries
        # e1 from step to step; zero rows: a fresh task, no previous e1).
        self.e1 = np.zeros((n, 3))
        self.e2 = np.zeros((n, 3))
        # Robots get their first tasks when stepping starts, so that a freshly loaded
        # checkpoint is exactly the saved state (in-flight episodes are not saved).
        self._started = False

    # --- tasks --------------------------------------------------------------------------------

    def reset(self, w: TrainingWorld, slots: np.ndarray) -> None:
        """New tasks for the robots ``slots`` of world ``w`` (all of its robots when its
        cells are placed afresh)."""
        if not len(slots):
            return
        cfg = self.cfg
        if cfg.reseed_every and w.rbc.volume_fraction > 0 and w.episodes >= cfg.reseed_every * (
            w.generation + 1
        ):
            w.regenerate(w.generation + 1, cfg)
            slots = w.slots  # a new world: every robot in it starts afresh
            for s in slots:
                self.buffers[s] = _empty_episode()
        if w.occluded:
            start, heading, goal, cells = sample_occluded(w.anchors(slots), self.task_rng)
            w.place_occluders(slots, cells, cfg)
        else:
            distance = curriculum_distance(cfg, self.episodes)
            sample = sample_blocked if w.blocked else sample_tasks
            start, heading, goal = sample(w.world, len(slots), distance, cfg.min_distance,
                                          self.task_rng)
        self.state.positions[slots] = start
        self.state.orientations[slots] = heading
        self.goals[slots] = goal
        self.steps[slots] = 0
        self.guided[slots] = False
        # Drawn only when asked, so that runs without a guide stay bit for bit as they were.
        if (w.occluded or w.blocked) and cfg.guide_prob:
            self.guided[slots] = self.noise_rng.random(len(slots)) < cfg.guide_prob
            if w.guide is not None:  # a task the lattice cannot plan is flown by the actor
                for m, i in enumerate(slots):
                    if self.guided[i]:
                        self.guided[i] = w.guide.start(int(i), start[m], goal[m])
        self.ou.reset(slots)
        obs = self.observer
        e1, e2 = obs.frames(start, heading, goal, None)
        self.e1[slots], self.e2[slots] = e1, e2
        self.images[slots] = obs.images(w.world, start, heading, e1, e2)
        self.episodes += len(slots)
        w.episodes += len(slots)

    # --- one control step of every robot -------------------------------------------------------

    def step(self, act: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> None:
        """One control step of every robot; finished episodes go to the replay memory.

        Parameters
        ----------
        act : callable
            ``act(images (N, W, W, W), goal inputs (N, 6)) -> actions (N, 2)``: the
            deterministic actor, to which the exploration noise is added here.
        """
        cfg = self.cfg
        if not self._started:
            for w in self.worlds:
                self.reset(w, w.slots)
            self._started = True
        obs = self.observer
        pos0 = self.state.positions.copy()
        ori0 = self.state.orientations.copy()
        img0 = self.images.copy()
        e10, e20 = self.e1.copy(), self.e2.copy()
        goal_in = obs.goal_inputs(pos0, ori0, e10, e20, self.goals)
        noise = self.ou.sample(self.noise_rng)
        # The one saturation of flight too, so the stored action is the one flown.
        square = cfg.base_law == "none"
        action = saturate(act(img0, goal_in) + noise, square)
        if self.guided.any():
            for w in self.worlds:
                s = w.slots[self.guided[w.slots]]
                if not len(s):
                    continue
                if w.guide is not None:
                    toward = w.guide.directions(s, pos0[s])
                else:
                    cells = [w.cells[i] for i in np.searchsorted(w.slots, s)]
                    toward = detour_directions(pos0[s], self.goals[s],
                                               np.array([c.center for c in cells]),
                                               np.array([c.scale for c in cells]))
                guide = turn_toward(frame_components(toward, ori0[s], e10[s], e20[s]),
                                    self.turn)
                action[s] = saturate(guide + noise[s], square)
        demo = self.guided.copy()
        if cfg.random_action_prob:
            explore = self.noise_rng.random(cfg.n_robots) < cfg.random_action_prob
            action[explore] = saturate(self.noise_rng.uniform(-1, 1, (int(explore.sum()), 2)),
                                       square)
            demo[explore] = False  # a random action demonstrates nothing
        hits = np.zeros(cfg.n_robots, dtype=np.int64)
        for w in self.worlds:
            s = w.slots
            sub = RobotState(
                self.state.positions[s], self.state.orientations[s],
                np.zeros(len(s), dtype=np.int64),
            )
            hits[s] = obs.step(w.sim, sub, action[s], e10[s], e20[s], self.sim_rng)
            self.state.positions[s] = sub.positions
            self.state.orientations[s] = sub.orientations
            e1, e2 = obs.frames(sub.positions, sub.orientations, self.goals[s], e10[s])
            self.e1[s], self.e2[s] = e1, e2
            self.images[s] = obs.images(w.world, sub.positions, sub.orientations, e1, e2)
        self.steps += 1
        self.env_steps += 1
        for i in range(cfg.n_robots):
            b = self.buffers[i]
            b["img0"].append(img0[i]); b["pos0"].append(pos0[i]); b["ori0"].append(ori0[i])
            b["action"].append(action[i]); b["img1"].append(self.images[i].copy())
            b["pos1"].append(self.state.positions[i].copy())
            b["ori1"].append(self.state.orientations[i].copy())
            b["e10"].append(e10[i]); b["e11"].append(self.e1[i].copy()); b["hits"].append(hits[i])
            b["demo"].append(demo[i])
        dist = np.linalg.norm(self.state.positions - self.goals, axis=1)
        success = dist <= cfg.success_radius
        ended = success | (self.steps >= cfg.max_steps)
        for w in self.worlds:
            finished = w.slots[ended[w.slots]]
            for i in finished:
                b = self.buffers[i]
                self.replay.add_episode(
                    np.stack(b["img0"]), np.stack(b["pos0"]), np.stack(b["ori0"]),
                    np.stack(b["action"]), np.stack(b["img1"]), np.stack(b["pos1"]),
                    np.stack(b["ori1"]), self.goals[i],
                    e10=np.stack(b["e10"]), e11=np.stack(b["e11"]), hits=np.array(b["hits"]),
                    demo=np.array(b["demo"]),
                )
                if not self.guided[i]:  # the success rate is the actor's own
                    self.recent.append((bool(success[i]), int(self.steps[i])))
                self.buffers[i] = _empty_episode()
            self.reset(w, finished)
        del self.recent[:-RECENT_EPISODES]

    # --- persistence (the counters; in-flight episodes are dropped) ----------------------------

    def state_dict(self) -> dict[str, Any]:
        return {
            "episodes": self.episodes,
            "env_steps": self.env_steps,
            "recent": [[int(s), int(n)] for s, n in self.recent],
            "world_episodes": [[w.episodes, w.generation] for w in self.worlds],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore the counters and re-place the cells of every world at its generation."""
        self.episodes = int(state["episodes"])
        self.env_steps = int(state["env_steps"])
        self.recent = [(bool(s), int(n)) for s, n in state["recent"]]
        for w, (episodes, generation) in zip(self.worlds, state["world_episodes"]):
            w.episodes, w.generation = int(episodes), int(generation)
            if generation:
                w.regenerate(int(generation), self.cfg)
