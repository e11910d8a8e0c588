"""The one observer of the local layer: what a robot sees and how its action steers, in the
policy's frame. Training (:mod:`planner.train.rollout`) and flight
(:mod:`planner.local.controllers`) both build their frames, images and goal inputs here.

- ``frame: authors`` (the SI's): the sensor's own atan2 frame of p, the goal input of
  :func:`planner.sim.sensor.goal_vector`, actions sent to :meth:`Simulator.step` in training —
  the first version's arithmetic, bit for bit;
- ``frame: goal-aligned`` (docs/method.md §1): e1 along the target offset ⊥ p, the previous
  e1 carried over near the axis (:func:`planner.sim.frame.goal_aligned_frame`); images and
  goal inputs in that frame (:mod:`planner.sim.framed_sensor`), and the action steers as the
  world-frame turn vector ``w1 e1 + w2 e2`` (:meth:`Simulator.step_turns`).

Either way each robot's frame vector e1 is returned, so the replay memory can rebuild goal
inputs for relabelled goals in the very frame its image was taken in.
"""

from __future__ import annotations

import numpy as np

from planner.geometry.world import World
from planner.sim.dynamics import RobotState, Simulator
from planner.sim.frame import goal_aligned_frame, local_frame
from planner.sim.framed_sensor import framed_goal_vector, framed_images
from planner.sim.sensor import Sensor, goal_vector


class Observer:
    """Frames, images and goal inputs of robots, and their steering, for one config.

    Parameters
    ----------
    frame : {'authors', 'goal-aligned'}
    rule : {'cells', 'feasible'}
        The sensor's voxel rule.
    width : int
        Sensor width W.
    pixel : float
        Voxel edge U, a.
    """

    def __init__(self, frame: str, rule: str, width: int, pixel: float):
        self.frame = frame
        self.rule = rule
        self.width = int(width)
        self.pixel = float(pixel)
        self.reach = 0.5 * self.width * self.pixel

    @classmethod
    def for_config(cls, cfg) -> "Observer":
        return cls(cfg.frame, cfg.sensor_rule, cfg.network.sensor_width, cfg.sensor_pixel)

    @property
    def aligned(self) -> bool:
        return self.frame == "goal-aligned"

    def frames(self, positions: np.ndarray, p: np.ndarray, goals: np.ndarray,
               previous_e1: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(e1, e2), each (N, 3): the config's frame for robots at ``positions`` heading
        ``p`` toward ``goals``; ``previous_e1`` (zero rows: none) is carried over near the
        axis in the goal-aligned frame."""
        if self.aligned:
            return goal_aligned_frame(p, np.asarray(goals) - np.asarray(positions), previous_e1)
        return local_frame(p)

    def images(self, world: World, positions: np.ndarray, p: np.ndarray,
               e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
        """Sensor images (N, W, W, W) uint8 of ``world`` in the frames given."""
        if not self.aligned:
            return Sensor(world, self.width, self.pixel, self.rule).images(positions, p)
        return framed_images(world, positions, p, e1, e2, self.width, self.pixel, self.rule)

    def goal_inputs(self, positions: np.ndarray, p: np.ndarray, e1: np.ndarray,
                    e2: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Goal inputs (N, 6) float32 in the frames given."""
        if not self.aligned:
            return goal_vector(positions, p, goals, self.reach)
        return framed_goal_vector(positions, p, e1, e2, goals, self.reach)

    def step(self, sim: Simulator, state: RobotState, actions: np.ndarray, e1: np.ndarray,
             e2: np.ndarray, rng) -> np.ndarray:
        """One control step with ``actions`` (N, 2) in the robots' frames, already saturated
        (:func:`~planner.local.steering.saturate`); collisions (N,)."""
        if not self.aligned:
            return sim.step(state, actions, rng)
        return sim.step_turns(state, turn_vectors(actions, e1, e2), rng)


def turn_vectors(actions: np.ndarray, e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """Stage (c): the world-frame turn ``w1 e1 + w2 e2`` (N, 3) of actions (N, 2) given in the
    frames (p, e1, e2), what :meth:`Simulator.step_turns` takes."""
    a = np.asarray(actions, dtype=np.float64).reshape(-1, 2)
    return a[:, :1] * e1 + a[:, 1:] * e2


def rebuild_frame(p: np.ndarray, e1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A stored (float32) e1 made orthonormal to p again, and e2 = p × e1; shapes (N, 3)."""
    p = np.asarray(p, dtype=np.float64)
    e1 = np.asarray(e1, dtype=np.float64)
    e1 = e1 - (e1 * p).sum(axis=1, keepdims=True) * p
    e1 /= np.maximum(np.linalg.norm(e1, axis=1, keepdims=True), 1e-12)
    return e1, np.cross(p, e1)
