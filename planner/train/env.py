"""A gymnasium goal-conditioned environment over the simulator, for other RL libraries.

The trainer in :mod:`planner.train.ddpg` steps many robots at once without this wrapper, but
the two share the task sampler, the simulator, the sensor and the reward, so a policy trained
either way sees the same problem.

Registered as ``microbot/GoalNav-v0`` (see :mod:`planner.train.registration`)::

    import gymnasium as gym
    import planner.train.env  # registers the id (gymnasium 1.x reads no entry points)

    env = gym.make("microbot/GoalNav-v0", scene="data/curved.yaml", max_distance=12)

Spaces (W = ``sensor_width``, flat so that Stable-Baselines3's HER accepts them):

- ``observation``: one float32 Box of W³ + 3 values in [-1, 1]: the W³ binary sensor image
  flattened in C order (axis 0 forward along p, see :mod:`planner.sim.sensor`), then the
  orientation p (unit 3-vector, world frame). :func:`split_observation` undoes it.
- ``achieved_goal``: the robot centre r (a); ``desired_goal``: the goal (a). The policy's
  6-vector goal input, :func:`planner.sim.sensor.goal_vector` of (r, p, goal), is left out of
  ``observation`` on purpose: it depends on the goal, which hindsight relabelling replaces,
  so a learner builds it from the three entries (``planner.train.sb3`` does).
- action ``(w1, w2) ∈ [-1, 1]²``; reward 1 within ``success_radius`` of the goal, else 0
  (:meth:`MicrorobotGoalEnv.compute_reward`, vectorised); the episode terminates on success
  and truncates after ``max_steps``; ``info["is_success"]`` says which.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from planner.config import FlowSpec, RobotSpec, VesselSpec, load_scene
from planner.errors import MicrobotError, SceneError
from planner.geometry.world import World
from planner.sim.dynamics import RobotState, Simulator
from planner.sim.sensor import Sensor
from planner.train.registration import ENV_ID, register_envs
from planner.train.tasks import sample_tasks

__all__ = ["ENV_ID", "MicrorobotGoalEnv", "split_observation", "scene_world"]


def split_observation(observation: np.ndarray, sensor_width: int) -> tuple[np.ndarray, np.ndarray]:
    """Images and orientations from flat ``observation`` vectors.

    Parameters
    ----------
    observation : ndarray, shape (..., W³ + 3)
    sensor_width : int
        W.

    Returns
    -------
    images : ndarray of uint8, shape (..., W, W, W)
    orientations : ndarray of float32, shape (..., 3)
    """
    obs = np.asarray(observation)
    w = int(sensor_width)
    lead = obs.shape[:-1]
    images = obs[..., : w**3].reshape(lead + (w, w, w)).astype(np.uint8)
    return images, obs[..., w**3 :].astype(np.float32)


def scene_world(scene: str | Path) -> tuple[World, RobotSpec, FlowSpec]:
    """World, robot and flow of a scene: ``"free"`` (free space), a scene YAML file, or the
    name of a bundled scene (``"curved"``, ``"train-r12-f10.yaml"``; an existing path wins).

    ``"data/NAME.yaml"`` is the bundled scene where no such file lies under the working
    folder (:func:`planner.config.scene_file.load_scene`), so the repository's own scene names
    work from any folder and from an installed wheel.

    Raises
    ------
    SceneError
        The file is missing or malformed.
    """
    if str(scene) == "free":
        return World.build(VesselSpec("free")), RobotSpec(), FlowSpec()
    spec = load_scene(scene)
    return World.from_scene(spec), spec.robot, spec.flow


class MicrorobotGoalEnv(gym.Env):
    """One robot in one world, reaching goals ``min_distance`` to ``max_distance`` away.

    Parameters
    ----------
    world : World, optional
        Defaults to free space, or to ``scene``'s world.
    robot : RobotSpec, optional
        Defaults to the scene's robot (the default :class:`RobotSpec` without a scene).
    max_distance, min_distance : float
        Range of start–goal distances, a.
    success_radius : float
        a.
    max_steps : int
        Control steps before the episode truncates.
    sensor_width : int
        Voxels W per side of the sensor image (odd).
    sensor_pixel : float
        Voxel size U, a.
    scene : str or Path, optional
        ``"free"``, a scene YAML file or a bundled scene's name (see :func:`scene_world`);
        gives the world, the robot and the background flow. Not together with ``world``.
    flow : FlowSpec, optional
        Background flow; defaults to the scene's (none without a scene).
    """

    metadata = {"render_modes": []}

    def __init__(self, world: Optional[World] = None, robot: Optional[RobotSpec] = None,
                 max_distance: float = 20.0, min_distance: float = 2.0,
                 success_radius: float = 1.0, max_steps: int = 100, sensor_width: int = 11,
                 sensor_pixel: float = 2.5, *, scene: Optional[str | Path] = None,
                 flow: Optional[FlowSpec] = None):
        super().__init__()
        _check_options(max_distance, min_distance, success_radius, max_steps, sensor_width,
                       sensor_pixel)
        scene_robot, scene_flow = RobotSpec(), FlowSpec()
        if scene is not None:
            if world is not None:
                raise SceneError("GoalNav: give a world or a scene, not both")
            world, scene_robot, scene_flow = scene_world(scene)
        self.world = world if world is not None else World.build(VesselSpec("free"))
        self.robot = robot if robot is not None else scene_robot
        self.flow = flow if flow is not None else scene_flow
        self.sim = Simulator(self.world, self.robot, self.flow)
        self.sensor = Sensor(self.world, sensor_width, sensor_pixel)
        self.max_distance, self.min_distance = float(max_distance), float(min_distance)
        self.success_radius, self.max_steps = float(success_radius), int(max_steps)
        self.sensor_width = int(sensor_width)
        voxels = self.sensor_width**3
        low = np.concatenate([np.zeros(voxels), -np.ones(3)]).astype(np.float32)
        big = np.finfo(np.float64).max
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(low, np.ones(voxels + 3, np.float32), dtype=np.float32),
            "achieved_goal": spaces.Box(-big, big, (3,), np.float64),
            "desired_goal": spaces.Box(-big, big, (3,), np.float64),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._state: Optional[RobotState] = None
        self._goal = np.zeros(3)
        self._steps = 0

    def _obs(self) -> dict[str, Any]:
        s = self._state
        voxels = self.sensor_width**3
        flat = np.empty(voxels + 3, np.float32)
        flat[:voxels] = self.sensor.images(s.positions, s.orientations)[0].reshape(-1)
        flat[voxels:] = np.clip(s.orientations[0], -1.0, 1.0)
        return {
            "observation": flat,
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
        """1 within the success radius, else 0.

        Parameters
        ----------
        achieved_goal, desired_goal : array_like, shape (..., 3)
            Robot centres and goals, a.
        info : dict or sequence of dicts
            Unused (Stable-Baselines3's HER passes one per transition).

        Returns
        -------
        ndarray of float64, shape (...)
        """
        d = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        return (d <= self.success_radius).astype(np.float64)


def _check_options(max_distance, min_distance, success_radius, max_steps, sensor_width,
                   sensor_pixel) -> None:
    if not min_distance >= 0:
        raise MicrobotError(f"GoalNav: min_distance: must be >= 0 (got {min_distance})")
    if not max_distance > 0:  # below min_distance reads as min_distance, as in training
        raise MicrobotError(f"GoalNav: max_distance: must be > 0 (got {max_distance})")
    if not success_radius > 0:
        raise MicrobotError(f"GoalNav: success_radius: must be > 0 (got {success_radius})")
    if int(max_steps) != max_steps or max_steps < 1:
        raise MicrobotError(f"GoalNav: max_steps: must be a whole number >= 1 (got {max_steps})")
    if int(sensor_width) != sensor_width or sensor_width < 1 or sensor_width % 2 == 0:
        raise MicrobotError(
            f"GoalNav: sensor_width: must be a positive odd number (got {sensor_width})"
        )
    if not sensor_pixel > 0:
        raise MicrobotError(f"GoalNav: sensor_pixel: must be > 0 (got {sensor_pixel})")


register_envs()
