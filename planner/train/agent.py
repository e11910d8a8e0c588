"""The DDPG agent: actor μ, critic Q, their target networks μ', Q' and the two optimisers.

What changes them is :func:`planner.train.update.ddpg_update`; this module only builds,
runs and (de)serialises them.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch

from planner.errors import MicrobotError
from planner.local.networks import Actor, Critic, NetworkConfig
from planner.local.policy_io import load_policy
from planner.local.stages import Stages
from planner.train.checkpoint import policy_of
from planner.train.rollout import train_robot


class Agent:
    """Actor, critic, their targets and Adam optimisers, on one torch device.

    Parameters
    ----------
    network : NetworkConfig
        Sizes of both networks (SI 3.1).
    actor : Actor, optional
        A ready network f_θ; default a fresh :class:`Actor`.
    actor_lr, critic_lr : float
        Adam learning rates.
    device : str
        ``cpu`` or ``cuda``.

    Attributes
    ----------
    critic_updates : int
        Critic steps taken so far; with TD3's policy delay the actor and the targets move on
        every ``policy_delay``-th one. Saved with the agent, so a resumed run keeps the phase.
    """

    def __init__(self, network: NetworkConfig, actor_lr: float, critic_lr: float,
                 device: str = "cpu", actor: Actor | None = None):
        self.network = network
        self.device = torch.device(device)
        # The actor is built before the critic, so a plain run draws the same initial weights.
        self.actor = (actor if actor is not None else Actor(network)).to(self.device)
        self.critic = Critic(network).to(self.device)
        # Target networks normalise with the statistics of their own batch (training mode),
        # never with running averages: in a world whose frames are all alike (free space has
        # empty frames) a batch-norm variance is ~0 and a lagging running mean, amplified by
        # 1/sqrt(eps), made the target critic answer > 1 everywhere and Q collapse to 1.
        # Momentum 0 keeps their forward passes from touching the running statistics, which
        # the soft update carries over from the online networks.
        self.actor_target = copy.deepcopy(self.actor).train()
        self.critic_target = copy.deepcopy(self.critic).train()
        for net in (self.actor_target, self.critic_target):
            for p in net.parameters():
                p.requires_grad_(False)
            for m in net.modules():
                if isinstance(m, torch.nn.BatchNorm3d):
                    m.momentum = 0.0
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=critic_lr)
        # Gradients are taken with respect to these lists only (``backward(inputs=...)``):
        # the actor's loss runs through the critic's head without touching its gradients.
        self.actor_params = list(self.actor.parameters())
        self.critic_params = list(self.critic.parameters())
        self.critic_updates = 0
        # A plain actor everywhere unless for_config gives the config's stages.
        self.stages = Stages("none", 2.0, network.sensor_width, actor=self.actor)

    @classmethod
    def for_config(cls, cfg) -> "Agent":
        """The agent a :class:`~planner.train.config.TrainConfig` describes, with the stages
        its actor flies in (:attr:`stages`): with ``action: residual`` the network's output
        layer starts at zero, so an untrained actor is its base law; ``init_policy`` starts it
        from a policy file's network instead."""
        actor = Actor(cfg.network)
        if cfg.action == "residual":
            torch.nn.init.zeros_(actor.out.weight)
            torch.nn.init.zeros_(actor.out.bias)
        if cfg.init_policy:
            source = load_policy(cfg.init_policy, expect=cfg.network)
            try:
                actor.load_state_dict(source.actor.state_dict())
            except RuntimeError as exc:
                raise MicrobotError(f"init_policy {cfg.init_policy}: {exc}") from None
        agent = cls(cfg.network, cfg.actor_lr, cfg.critic_lr, cfg.device, actor=actor)
        # The stages of the policy file this run writes: one mapping of a config to them.
        agent.stages = policy_of(cfg, agent.actor, train_robot(cfg)).stages()
        return agent

    def tensor(self, x: np.ndarray, dtype=torch.float32) -> torch.Tensor:
        """A numpy array on the agent's device."""
        return torch.as_tensor(x, dtype=dtype, device=self.device)

    def act(self, images: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Deterministic actions μ(s): stages (a) and (b) with the actor (:attr:`stages`).

        Parameters
        ----------
        images : ndarray of uint8 {0, 1}, shape (N, W, W, W)
        goals : ndarray, shape (N, 6)
            Goal inputs in the robots' frames (:class:`planner.local.observe.Observer`).

        Returns
        -------
        ndarray of float64, shape (N, 2), length ≤ 1 (a plain actor: each component ≤ 1)
        """
        return self.stages.actions(np.asarray(images), np.asarray(goals, dtype=np.float32))

    def state_dict(self) -> dict[str, Any]:
        """Weights, target weights, optimiser states and the critic-step count."""
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "critic_updates": self.critic_updates,
        }

    def load_state_dict(self, state: dict[str, Any], updates: int = 0) -> None:
        """Restore :meth:`state_dict`; ``updates`` stands in for the critic-step count of
        checkpoints written before it was saved (one critic step per update)."""
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.actor_target.load_state_dict(state["actor_target"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.critic_updates = int(state.get("critic_updates", updates))
