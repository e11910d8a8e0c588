"""DDPG update speed: the shipped fast update against two plain PyTorch updates (issues 4, 11).

All three updates train the SI 3.1 networks on the same minibatches (64 transitions drawn from
a replay memory filled by robots in the SI's training vessels), alternating in one process so
they see the same machine load.

- plain: the layer stack as written (Conv3d, BatchNorm3d, ReLU, MaxPool3d ×2), the textbook
  DDPG step: target networks in training mode under ``no_grad``, critic step, then the actor
  through a full critic forward and backward (the critic after its step).
- competent: the same layer stack and targets, written the way a careful PyTorch user would:
  networks and images in ``torch.channels_last_3d`` (the format oneDNN's 3-D convolutions
  want), and the critic's image features of s computed once and shared by both losses — the
  actor's loss runs through the critic's head only, on the detached features, against the
  critic before its step, both gradients taken with ``backward(inputs=...)`` before either
  step (as :func:`planner.train.update.ddpg_update` does).
- fast: planner.train.update.ddpg_update — the exact binary-image fast path of
  planner.local.networks, the critic's image features shared by both losses, target networks
  evaluated without autograd (they too normalise with their batch's statistics).

Before timing, one update from identical weights checks that competent computes plain's
update: that channels_last_3d survives every layer, and both float32 updates' gradients
against the same update in float64 (plain here taking its actor loss before the critic
step, as competent must to share the features; textbook plain's actor update differs).
All networks train in training mode (BatchNorm on batch statistics), targets included.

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

from planner.local.networks import Trunk
from planner.train.agent import Agent
from planner.train.config import TrainConfig
from planner.train.ddpg import Trainer
from planner.train.update import ddpg_update

CL = torch.channels_last_3d

#: Parameters after one identical update must agree to this, absolute (Adam's first step
#: moves each by ~lr = 1e-5 whatever the gradient's size, so only a few ulps of slack).
PARAM_TOL = 1e-7

#: Largest accepted max |g − g64| / max |g64| of the competent update's gradients.
GRAD_GUARD = 0.25


@torch.no_grad()
def soft_update(pairs, tau: float) -> None:
    """Polyak-average each (network, target) pair's target toward its network by ``tau``."""
    for net, tgt in pairs:
        for p, q in zip(net.parameters(), tgt.parameters()):
            q.lerp_(p, tau)


class PlainAgent:
    """The textbook update on the same networks, through the reference layer stack.

    ``actor_after_critic_step=False`` (for the agreement check only) takes the actor's loss
    and gradient against the critic before its step, as the competent and fast updates do.
    """

    def __init__(self, agent: Agent, cfg: TrainConfig, actor_after_critic_step: bool = True):
        self.cfg = cfg
        self.after = actor_after_critic_step
        # Training mode throughout, as ddpg_update has it (the agent's actor comes back from
        # the rollouts in eval mode, where BatchNorm would use its running statistics).
        self.actor = copy.deepcopy(agent.actor).train()
        self.critic = copy.deepcopy(agent.critic).train()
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
        if self.after:
            self.c_opt.zero_grad()
            loss.backward()
            self.c_opt.step()
        actor_loss = -self._q(self.critic, img0, g0, self._pi(self.actor, img0, g0)).mean()
        self.a_opt.zero_grad()
        actor_loss.backward()
        if not self.after:  # the actor's backward also filled the critic's gradients
            self.c_opt.zero_grad()
            loss.backward()
            self.c_opt.step()
        self.a_opt.step()
        soft_update(((self.actor, self.actor_t), (self.critic, self.critic_t)), self.cfg.tau)


def features(trunk: Trunk, images: torch.Tensor, memory_format=CL, dtype=torch.float32,
             formats: list | None = None) -> torch.Tensor:
    """``Trunk.forward_reference`` with the image in ``memory_format`` and ``dtype``.

    ``formats``, when given, collects (layer, is channels-last) for each activation, so the
    caller can check that torch keeps the format through every op.
    """
    x = images.to(dtype).unsqueeze(1).contiguous(memory_format=memory_format)
    for i, (conv, bn) in enumerate(((trunk.conv1, trunk.bn1), (trunk.conv2, trunk.bn2)), 1):
        for name, op in ((f"conv{i}", conv), (f"bn{i}", bn), (f"relu{i}", F.relu),
                         (f"pool{i}", lambda t: F.max_pool3d(t, 2))):
            x = op(x)
            if formats is not None:
                formats.append((name, x.is_contiguous(memory_format=CL)))
    return x.flatten(1)  # (B, C·D·H·W) in the reference's order: the heads' weights expect it


class CompetentAgent(PlainAgent):
    """The reference layer stack in channels_last_3d, critic features shared by both losses."""

    def __init__(self, agent: Agent, cfg: TrainConfig, memory_format=CL):
        super().__init__(agent, cfg)
        self.memory_format = memory_format
        for net in (self.actor, self.critic, self.actor_t, self.critic_t):
            net.to(memory_format=memory_format)  # 5-D conv weights; the rest unchanged
        self.a_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.c_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr)
        self.a_params = list(self.actor.parameters())
        self.c_params = list(self.critic.parameters())

    def update(self, b) -> None:
        img0, img1 = torch.as_tensor(b.img0), torch.as_tensor(b.img1)
        g0, g1 = torch.as_tensor(b.goal0), torch.as_tensor(b.goal1)
        a, r, d = torch.as_tensor(b.action), torch.as_tensor(b.reward), torch.as_tensor(b.done)
        with torch.no_grad():
            a1 = self.actor_t.head(features(self.actor_t.trunk, img1, self.memory_format), g1)
            y = r + self.cfg.gamma * (1 - d) * self.critic_t.head(
                features(self.critic_t.trunk, img1, self.memory_format), g1, a1)
        feats = features(self.critic.trunk, img0, self.memory_format)
        loss = F.mse_loss(self.critic.head(feats, g0, a), y)
        pi = self.actor.head(features(self.actor.trunk, img0, self.memory_format), g0)
        actor_loss = -self.critic.head(feats.detach(), g0, pi).mean()
        self.c_opt.zero_grad(set_to_none=True)
        loss.backward(inputs=self.c_params)
        self.a_opt.zero_grad(set_to_none=True)
        actor_loss.backward(inputs=self.a_params)
        self.c_opt.step()
        self.a_opt.step()
        soft_update(((self.actor, self.actor_t), (self.critic, self.critic_t)), self.cfg.tau)


#: Conv biases that feed a BatchNorm: their true gradient is 0, what is computed is round-off.
NULL_GRADIENTS = ("trunk.conv1.bias", "trunk.conv2.bias")


def reference_gradients(agent: Agent, cfg: TrainConfig, b) -> dict[str, dict]:
    """Both gradients of the update (actor loss against the critic before its step), in
    float64 through the reference layers: {"critic": {name: grad}, "actor": {...}}."""
    actor, critic = (copy.deepcopy(n).double().train() for n in (agent.actor, agent.critic))
    t = {k: torch.as_tensor(getattr(b, k), dtype=torch.float64)
         for k in ("goal0", "goal1", "action", "reward", "done")}
    img0, img1 = torch.as_tensor(b.img0), torch.as_tensor(b.img1)

    def feat(net, img):
        return features(net.trunk, img, torch.contiguous_format, torch.float64)

    with torch.no_grad():  # the targets are copies of these networks: same weights
        a1 = actor.head(feat(actor, img1), t["goal1"])
        y = t["reward"] + cfg.gamma * (1 - t["done"]) * critic.head(feat(critic, img1),
                                                                    t["goal1"], a1)
    f0 = feat(critic, img0)
    loss = F.mse_loss(critic.head(f0, t["goal0"], t["action"]), y)
    actor_loss = -critic.head(f0.detach(), t["goal0"],
                              actor.head(feat(actor, img0), t["goal0"])).mean()
    out = {}
    for name, net, lo in (("critic", critic, loss), ("actor", actor, actor_loss)):
        names, params = zip(*net.named_parameters())
        out[name] = dict(zip(names, torch.autograd.grad(lo, params)))
    return out


def gradient_error(x: PlainAgent, net: str, ref: dict) -> float:
    """Largest max |g − g64| / max |g64| over the parameter tensors of ``x.<net>``."""
    return max(float((p.grad.double() - ref[net][n]).abs().max() / ref[net][n].abs().max())
               for n, p in getattr(x, net).named_parameters() if n not in NULL_GRADIENTS)


def param_diff(x: PlainAgent, y: PlainAgent, net: str) -> tuple[float, int, int]:
    """Largest |parameter difference|, how many entries differ by more than PARAM_TOL, of
    how many."""
    with torch.no_grad():
        d = [(p - q).abs() for p, q in zip(getattr(x, net).parameters(),
                                           getattr(y, net).parameters())]
    return (max(float(t.max()) for t in d), sum(int((t > PARAM_TOL).sum()) for t in d),
            sum(t.numel() for t in d))


def check_agreement(agent: Agent, cfg: TrainConfig, batch) -> None:
    """One update from identical weights: competent computes plain's update.

    Adam's first step moves every parameter by ~lr·sign(g), so an entry whose gradient is
    round-off-sized (the conv biases ahead of a BatchNorm, exactly 0 in exact arithmetic)
    can move either way; the gradients themselves are therefore compared, both float32
    variants against the same update evaluated in float64.
    """
    formats: list = []
    features(copy.deepcopy(agent.critic).to(memory_format=CL).trunk,
             torch.as_tensor(batch.img0), formats=formats)
    lost = [name for name, kept in formats if not kept]
    print("channels_last_3d kept through " + ", ".join(name for name, _ in formats)
          + ("" if not lost else f"; LOST at {', '.join(lost)}"))
    assert not lost, f"channels_last_3d not kept at {lost}"
    plain, before, comp = (PlainAgent(agent, cfg), PlainAgent(agent, cfg, False),
                           CompetentAgent(agent, cfg))
    for a in (plain, before, comp):
        a.update(batch)
    ref = reference_gradients(agent, cfg, batch)
    for net in ("critic", "actor"):
        dp, n, total = param_diff(before, comp, net)
        e_plain, e_comp = gradient_error(before, net, ref), gradient_error(comp, net, ref)
        print(f"one update, {net}: competent vs plain (actor loss before the critic step) "
              f"params max |diff| {dp:.1e}, {n} of {total} entries > {PARAM_TOL:.0e}; "
              f"gradient error vs float64: plain {e_plain:.1e}, competent {e_comp:.1e}")
        # A guard against a different update (a network left in eval mode, the losses in
        # another order: errors ~1), not a round-off bound: CPU BatchNorm3d in channels_last_3d
        # sums its statistics less accurately (errors 1e-2 here, where plain has 1e-4).
        assert e_comp < GRAD_GUARD, f"competent's {net} gradient is not plain's"
    dp, n, total = param_diff(plain, comp, "actor")
    print(f"textbook plain (actor loss after the critic step) vs competent, actor params: "
          f"max |diff| {dp:.1e}, {n} of {total} entries > {PARAM_TOL:.0e} (a different update)")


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
    check_agreement(trainer.agent, cfg, batches[0])
    fast = trainer.agent
    plain, competent = PlainAgent(fast, cfg), CompetentAgent(fast, cfg)
    updates = {"plain": plain.update, "competent": competent.update,
               "fast": lambda b: ddpg_update(fast, b, cfg)}
    for b in batches[:2]:  # warm up all three
        for update in updates.values():
            update(b)
    times: dict[str, list[float]] = {name: [] for name in updates}
    print(f"threads {args.threads}, batch 64, {args.rounds} alternating rounds of "
          f"{args.updates} updates; ms per update")
    print(f"{'round':>6} {'plain':>8} {'competent':>10} {'fast':>8} {'plain/fast':>11} "
          f"{'comp./fast':>11}")
    for k in range(args.rounds):
        for name, update in updates.items():
            t = time.perf_counter()
            for b in batches:
                update(b)
            times[name].append((time.perf_counter() - t) / len(batches))
        p, c, f = (times[name][-1] for name in updates)
        print(f"{k + 1:>6} {p * 1e3:8.1f} {c * 1e3:10.1f} {f * 1e3:8.1f} {p / f:10.2f}x "
              f"{c / f:10.2f}x")
    # The median is the figure to quote; the best round (least disturbed by other work on a
    # shared machine) is printed beside it as a check on the median.
    for label, stat in (("median", np.median), ("best", np.min)):
        p, c, f = (float(stat(times[name])) for name in updates)
        print(f"{label:>6} {p * 1e3:8.1f} {c * 1e3:10.1f} {f * 1e3:8.1f} {p / f:10.2f}x "
              f"{c / f:10.2f}x   competent/plain {p / c:.2f}x")
    print("(ratios of the per-variant medians / best rounds; issue-4 goal: plain/fast >= 4x)")


if __name__ == "__main__":
    main()
