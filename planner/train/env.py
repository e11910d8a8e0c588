"""A gymnasium goal-conditioned environment over the simulator, for other RL libraries.

The trainer in :mod:`planner.train.ddpg` steps many robots at once without this wrapper, but
the two share the task sampler, the simulator, the sensor and the reward, so a policy trained
either way sees the same problem.

- ``observation``: a dict of ``image`` (W³ uint8 sensor frame, axis 0 forward) and
  ``orientation`` (p, unit 3-vector);
- ``achieved_goal``: the robot centre r (a); ``desired_goal``: the goal (a);
- action ``(w1, w2) ∈ [-1, 1]²``; reward 1 within ``success_radius`` of the goal, else 0; the
  episode terminates on success and truncates after ``max_steps``.

The policy's 6-vector goal input is :func:`planner.sim.sensor.goal_vector` of (r, p, goal).
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from planner.config import RobotSpec, VesselSpec
from planner.geometry.world import World
from planner.sim.dynamics import RobotState, Simulator
from planner.sim.sensor import Sensor
from planner.train.tasks import sample_tasks


class MicrorobotGoalEnv(gym.Env):
    """One robot in one world, reaching goals at most ``max_distance`` away.

    Parameters
    ----------
    world : World, optional
        Defaults to free space.
    robot : RobotSpec, optional
    max_distance, min_distance : float
        Range of start–goal distances, a.
    success_radius : float
        a.
    max_steps : int
    sensor_width : int
    sensor_pixel : float
        a.
    """

    metadata = {"render_modes": []}

    def __init__(self, world: Optional[World] = None, robot: Optional[RobotSpec] = None,
                 max_distance: float = 20.0, min_distance: float = 2.0,
                 success_radius: float = 1.0, max_steps: int = 100, sensor_width: int = 11,
                 sensor_pixel: float = 2.5):
        super().__init__()
        self.world = world if world is not None else World.build(VesselSpec("free"))
        self.robot = robot if robot is not None else RobotSpec()
        self.sim = Simulator(self.world, self.robot)
        self.sensor = Sensor(self.world, sensor_width, sensor_pixel)
        self.max_distance, self.min_distance = max_distance, min_distance
        self.success_radius, self.max_steps = success_radius, max_steps
        w = sensor_width
        big = np.finfo(np.float64).max
        self.observation_space = spaces.Dict({
            "observation": spaces.Dict({
                "image": spaces.Box(0, 1, (w, w, w), np.uint8),
                "orientation": spaces.Box(-1.0, 1.0, (3,), np.float64),
            }),
            "achieved_goal": spaces.Box(-big, big, (3,), np.float64),
            "desired_goal": spaces.Box(-big, big, (3,), np.float64),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._state: Optional[RobotState] = None
        self._goal = np.zeros(3)
        self._steps = 0

    def _obs(self) -> dict[str, Any]:
        s = self._state
        return {
            "observation": {
                "image": self.sensor.images(s.positions, s.orientations)[0],
                "orientation": np.clip(s.orientations[0].copy(), -1.0, 1.0),
            },
            "achieved_goal": s.positions[0].copy(),
            "desired_goal": self._goal.copy(),
        }

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        start, heading, goal = sample_tasks(
            self.world, 1, self.max_distance, self.min_distance, self.np_random
        )
        self._state = RobotState.create(start, heading)
        self._goal = goal[0]
        self._steps = 0
        return self._obs(), {}

    def step(self, action):
        self.sim.step(self._state, np.asarray(action, dtype=np.float64).reshape(1, 2),
                      self.np_random)
        self._steps += 1
        obs = self._obs()
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], {}))
        terminated = reward > 0
        truncated = self._steps >= self.max_steps and not terminated
        return obs, reward, terminated, truncated, {"is_success": terminated}

    def compute_reward(self, achieved_goal, desired_goal, info):
        """1 within the success radius, else 0; vectorised over leading axes."""
        d = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        return (d <= self.success_radius).astype(np.float64)
