"""Stable-Baselines3 on ``microbot/GoalNav-v0``: the SI 3.1 sensor network as a features extractor.

Needs the optional extra (``pip install 'microbot[sb3]'``); nothing else in microbot imports
this module, so microbot works without Stable-Baselines3. Importing it also registers
``microbot/GoalNav-v0`` (through :mod:`planner.train.env`)::

    import gymnasium as gym
    from stable_baselines3 import DDPG, HerReplayBuffer
    from planner.train.sb3 import sensor_policy_kwargs

    env = gym.make("microbot/GoalNav-v0", scene="free", max_distance=10)
    model = DDPG("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                 policy_kwargs=sensor_policy_kwargs(env))

What SB3 builds from :func:`sensor_policy_kwargs` (one extractor per network: DDPG and TD3
do not share them, like the SI's separate trunks)::

    features = Trunk(image) ⧺ ReLU(Linear(6 → 32)(goal))            SensorExtractor
    actor    = tanh(Linear(64 → 2)(ReLU(Linear(→ 64)(features))))   SI 3.1's actor exactly
    critic   = Linear(64 → 1)(ReLU(Linear(→ 64)(features ⧺ a)))

The critic differs from the SI's in one place only: SB3 concatenates the action to the
features, where the SI feeds it through the goal embedding with the goal (``Linear(8 → 32)``).
The goal input is computed from the observation dict, so that hindsight relabelling of
``desired_goal`` changes it: the local-frame offset to the goal clipped to the sensor reach
U W / 2 and divided by it, then p — :func:`planner.sim.sensor.goal_vector`, in torch.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from planner.local.networks import NetworkConfig, Trunk
from planner.train.env import ENV_ID  # noqa: F401  (importing the env registers the id)

try:
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
except ImportError:  # pragma: no cover - depends on the installation
    raise ImportError(
        "planner.train.sb3 needs Stable-Baselines3: pip install 'microbot[sb3]'"
    ) from None

__all__ = ["SensorExtractor", "goal_input", "sensor_policy_kwargs"]


def goal_input(positions: torch.Tensor, orientations: torch.Tensor, goals: torch.Tensor,
               reach: float) -> torch.Tensor:
    """The policy's 6-vector goal input, in torch (:func:`planner.sim.sensor.goal_vector`).

    Parameters
    ----------
    positions, orientations, goals : Tensor, shape (B, 3)
        Robot centres r (a), unit propulsion directions p and goals (a).
    reach : float
        Sensor reach U W / 2, a.

    Returns
    -------
    Tensor, shape (B, 6)
        ``(d·p, d·e1, d·e2) · min(1, reach/|d|) / reach`` for d = goal - r, then p.
    """
    p = orientations
    d = goals - positions
    phi = torch.atan2(p[:, 1], p[:, 0])
    e1 = torch.stack([-torch.sin(phi), torch.cos(phi), torch.zeros_like(phi)], dim=1)
    e2 = torch.linalg.cross(p, e1, dim=1)
    local = torch.stack([(d * p).sum(1), (d * e1).sum(1), (d * e2).sum(1)], dim=1)
    norm = local.norm(dim=1, keepdim=True)
    local = local * torch.clamp(reach / norm.clamp(min=1e-12), max=1.0) / reach
    return torch.cat([local, p], dim=1)


class SensorExtractor(BaseFeaturesExtractor):
    """SI 3.1's image trunk and goal embedding, for SB3's ``MultiInputPolicy``.

    Parameters
    ----------
    observation_space : gymnasium.spaces.Dict
        GoalNav's: ``observation`` (W³ + 3,), ``achieved_goal`` and ``desired_goal`` (3,).
    sensor_pixel : float
        Voxel size U of the env's sensor, a (sets the goal input's reach U W / 2).
    conv1_filters, conv2_filters, goal_units : int
        Network sizes (defaults: SI 3.1).
    batch_statistics : bool
        Normalise with the statistics of the batch at hand, in training and in inference
        alike, and keep no running averages (off: PyTorch's usual running averages in
        inference). Where every frame is alike — free space, where all are empty — the
        running variances are ~0 and a lagging running mean, amplified by 1/√ε, saturates
        the networks SB3 runs in inference mode: the target networks and the acting actor.
        microbot's trainer has its targets normalise with their own batch for that reason.

    The output, shape (B, 64 ⌈⌈W/2⌉/2⌉³ + goal_units), is the trunk's image features followed
    by the ReLU'd goal embedding — the input of SI 3.1's merge layer.
    """

    def __init__(self, observation_space, sensor_pixel: float = 2.5, conv1_filters: int = 32,
                 conv2_filters: int = 64, goal_units: int = 32, batch_statistics: bool = False):
        n = int(observation_space["observation"].shape[0])
        width = round((n - 3) ** (1 / 3))
        if width**3 + 3 != n:
            raise ValueError(f"observation of {n} values is not a W³ sensor image plus p")
        cfg = NetworkConfig(sensor_width=width, conv1_filters=conv1_filters,
                            conv2_filters=conv2_filters, goal_units=goal_units)
        super().__init__(observation_space, cfg.trunk_features() + goal_units)
        self.cfg = cfg
        self.reach = 0.5 * width * float(sensor_pixel)
        self.trunk = Trunk(cfg)
        self.goal = nn.Linear(6, goal_units)
        self.batch_statistics = bool(batch_statistics)
        if self.batch_statistics:
            for module in self.trunk.modules():
                if isinstance(module, nn.BatchNorm3d):
                    module.momentum = 0.0  # batch statistics leave the running ones alone

    def train(self, mode: bool = True):
        """As :meth:`torch.nn.Module.train`; with ``batch_statistics`` the trunk stays in
        training mode (its batch norm then always uses the batch's statistics)."""
        super().train(mode)
        if self.batch_statistics:
            self.trunk.train(True)
        return self

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        obs = observations["observation"]
        w = self.cfg.sensor_width
        # The fast path reads binary images; SB3 hands the 0/1 voxels over as floats.
        images = obs[:, : w**3].reshape(-1, w, w, w).round().to(torch.uint8)
        goal = goal_input(observations["achieved_goal"].to(obs.dtype), obs[:, w**3 :],
                          observations["desired_goal"].to(obs.dtype), self.reach)
        return torch.cat([self.trunk(images), F.relu(self.goal(goal))], dim=1)


def sensor_policy_kwargs(env: Any = None, *, sensor_pixel: float | None = None,
                         network: NetworkConfig = NetworkConfig(),
                         batch_statistics: bool = False) -> dict[str, Any]:
    """``policy_kwargs`` for SB3's DDPG/TD3/SAC ``MultiInputPolicy``: SI 3.1's networks.

    Parameters
    ----------
    env : gymnasium.Env, optional
        A GoalNav env (wrapped or not); its sensor gives ``sensor_pixel``.
    sensor_pixel : float, optional
        Voxel size U, a, when no env is given (default 2.5).
    network : NetworkConfig
        Filter and layer sizes (``sensor_width`` is read from the env's observation).
    batch_statistics : bool
        See :class:`SensorExtractor`.
    """
    if sensor_pixel is None:
        sensor = getattr(getattr(env, "unwrapped", env), "sensor", None)
        sensor_pixel = sensor.pixel if sensor is not None else 2.5
    return {
        "features_extractor_class": SensorExtractor,
        "features_extractor_kwargs": {
            "sensor_pixel": float(sensor_pixel),
            "conv1_filters": network.conv1_filters,
            "conv2_filters": network.conv2_filters,
            "goal_units": network.goal_units,
            "batch_statistics": bool(batch_statistics),
        },
        "net_arch": [network.merge_units],
    }
