"""DDPG update speed: the shipped fast update against the plain PyTorch update (issue 4).

Both updates train the SI 3.1 networks on the same minibatches (64 transitions drawn from a
replay memory filled by robots in the SI's training vessels), alternating in one process so
they see the same machine load.

- plain: the layer stack as written (Conv3d, BatchNorm3d, ReLU, MaxPool3d ×2), the textbook
  DDPG step: target networks in training mode, critic step, then the actor through a full
  critic forward and backward.
- fast: planner.train.update.ddpg_update — the exact binary-image fast path of
  planner.local.networks, the critic's image features shared by both losses, target networks
  evaluated without autograd (they too normalise with their batch's statistics).

    .venv/bin/python benchmarks/bench_update.py [--threads 2] [--rounds 5]
"""

from __future__ import annotations

import argparse
import copy
import tempfile
import time

import numpy as np
import torch
import torch.nn.functional as F

from planner.train.agent import Agent
from planner.train.config import TrainConfig
from planner.train.ddpg import Trainer
from planner.train.update import ddpg_update


class PlainAgent:
    """The textbook update on the same networks, through the reference layer stack."""

    def __init__(self, agent: Agent, cfg: TrainConfig):
        self.cfg = cfg
        self.actor = copy.deepcopy(agent.actor)
        self.critic = copy.deepcopy(agent.critic)
        self.actor_t = copy.deepcopy(self.actor)
        self.critic_t = copy.deepcopy(self.critic)
        self.a_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.c_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr)

    @staticmethod
    def _pi(actor, img, goal):
        return actor.head(actor.trunk.forward_reference(img), goal)

    @staticmethod
    def _q(critic, img, goal, action):
        return critic.head(critic.trunk.forward_reference(img), goal, action)

    def update(self, b) -> None:
        img0, img1 = torch.as_tensor(b.img0), torch.as_tensor(b.img1)
        g0, g1 = torch.as_tensor(b.goal0), torch.as_tensor(b.goal1)
        a, r, d = torch.as_tensor(b.action), torch.as_tensor(b.reward), torch.as_tensor(b.done)
        with torch.no_grad():
            y = r + self.cfg.gamma * (1 - d) * self._q(self.critic_t, img1, g1,
                                                       self._pi(self.actor_t, img1, g1))
        loss = F.mse_loss(self._q(self.critic, img0, g0, a), y)
        self.c_opt.zero_grad()
        loss.backward()
        self.c_opt.step()
        actor_loss = -self._q(self.critic, img0, g0, self._pi(self.actor, img0, g0)).mean()
        self.a_opt.zero_grad()
        actor_loss.backward()
        self.a_opt.step()
        with torch.no_grad():
            for net, tgt in ((self.actor, self.actor_t), (self.critic, self.critic_t)):
                for p, q in zip(net.parameters(), tgt.parameters()):
                    q.lerp_(p, self.cfg.tau)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--updates", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = TrainConfig(replay_size=20_000, threads=args.threads)
    trainer = Trainer(cfg, tempfile.mkdtemp(prefix="microbot-bench-update-"))
    while len(trainer.replay) < 5_000:  # realistic sensor frames from the training vessels
        trainer.rollout.step(trainer.agent.act)
    rng = np.random.default_rng(0)
    batches = [trainer.replay.sample(64, cfg.her_ratio, rng) for _ in range(args.updates)]
    fast, plain = trainer.agent, PlainAgent(trainer.agent, cfg)
    updates = {"plain": plain.update, "fast": lambda b: ddpg_update(fast, b, cfg)}
    for b in batches[:2]:  # warm up both
        for update in updates.values():
            update(b)
    times = {"plain": [], "fast": []}
    for _ in range(args.rounds):
        for name, update in updates.items():
            t = time.perf_counter()
            for b in batches:
                update(b)
            times[name].append((time.perf_counter() - t) / len(batches))
    p, f = np.median(times["plain"]), np.median(times["fast"])
    print(f"threads {args.threads}, batch 64, {args.rounds} alternating rounds of "
          f"{args.updates} updates")
    print(f"plain update: {p * 1e3:7.1f} ms  ({1 / p:5.1f} updates/s)")
    print(f"fast update : {f * 1e3:7.1f} ms  ({1 / f:5.1f} updates/s)")
    print(f"speed-up    : {p / f:7.2f}x (goal >= 4x)")


if __name__ == "__main__":
    main()
