"""One DDPG update (SI 3.3), with TD3's target smoothing and policy delay as options.

On a minibatch of transitions (s, a, r, s', done) — goals already relabelled by the replay
memory — :func:`ddpg_update` does, in order:

1. **targets**, without gradients, from the target networks::

       a'  = clip(μ'(s') + clip(ε, -2.5σ, 2.5σ), -1, 1),   ε ~ N(0, σ²)   (σ = target_noise;
                                                                          σ = 0: a' = μ'(s'))
       y   = clip(r + γ (1 - done) Q'(s', a'), 0, 1)

   Rewards are 0/1 and reaching the goal ends the episode, so every true Q lies in [0, 1];
2. **critic loss** ``L_Q = mean (Q(s, a) - y)²``;
3. **actor loss**, on every ``policy_delay``-th update only (1: every update)::

       L_μ = -mean Q(s, μ(s)) + λ_a mean μ(s)² + λ_p mean u(s)²      (u: f_θ before its tanh)

   with μ(s) the stages' action (:mod:`planner.local.stages`: the network sees the sub-goal of
   stage (a), its output composed with the base law where the way is blocked), the same
   composition the robot flies;

   taken against the critic as it is *before* this update's step, so both losses see one
   critic; the critic's image features of s serve both (the actor's gradient needs only the
   critic's head, the features are held fixed);
4. **gradient steps**: Adam on the critic, and on the actor when it has a loss;
5. **soft update** of both target networks, with the actor: ``θ' ← β θ + (1 - β) θ'``
   (β = tau), batch-norm running statistics included.

Speed: the trunks use the exact binary-image fast path of :mod:`planner.local.networks`, the
shared critic features save one trunk pass, and target networks run under ``inference_mode``;
stage (a) runs on the CPU for s and s' of every batch (benchmarks/README.md has the rates).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from planner.train.agent import Agent
from planner.train.config import TrainConfig
from planner.train.replay import Batch

#: Target-smoothing noise is clipped to this many standard deviations (TD3 uses 0.5/0.2).
TARGET_NOISE_CLIP = 2.5


def ddpg_update(agent: Agent, batch: Batch, cfg: TrainConfig) -> dict[str, float]:
    """Take one DDPG update of ``agent`` on ``batch``.

    Parameters
    ----------
    agent : Agent
        Changed in place: critic (every call), actor and both targets (every
        ``cfg.policy_delay``-th call), optimiser states and ``agent.critic_updates``.
    batch : Batch
        B transitions: images (B, W, W, W) uint8, goal inputs (B, 6), actions (B, 2),
        rewards and terminal flags (B,).
    cfg : TrainConfig
        Reads ``gamma``, ``tau``, ``target_noise``, ``policy_delay``, ``action_l2`` and
        ``preactivation_l2``. With ``target_noise > 0`` the torch generator is drawn from.

    Returns
    -------
    dict
        ``critic_loss`` (L_Q), ``actor_loss`` (L_μ; NaN on an update that skips the actor)
        and ``q_mean`` (mean Q(s, a) before the step).
    """
    img0 = agent.tensor(batch.img0, torch.uint8)
    img1 = agent.tensor(batch.img1, torch.uint8)
    goal0, goal1 = agent.tensor(batch.goal0), agent.tensor(batch.goal1)
    # Stage (a) and the base law for the batch's goals (relabelled ones included): what the
    # actor's action at s and the target actor's at s' are composed of, as in flight.
    stage0 = agent.stages.inputs(batch.img0, batch.goal0).tensors(agent.device)
    stage1 = agent.stages.inputs(batch.img1, batch.goal1).tensors(agent.device)
    action = agent.tensor(batch.action)
    reward, done = agent.tensor(batch.reward), agent.tensor(batch.done)

    # 1. targets
    y = td_target(agent, img1, goal1, stage1, reward, done, cfg)

    # 2. critic loss
    agent.actor.train()
    agent.critic.train()
    features = agent.critic.trunk(img0)
    q = agent.critic.head(features, goal0, action)
    critic_loss = F.mse_loss(q, y)
    agent.critic_updates += 1
    update_actor = (agent.critic_updates % cfg.policy_delay == 0
                    and agent.critic_updates > cfg.actor_warmup)

    # 3. actor loss, against the critic before its step
    if update_actor:
        demo = None
        if cfg.demo_bc and batch.demo is not None and batch.demo.any():
            demo = (agent.tensor(batch.demo), action, q.detach())
        actor_loss = policy_loss(agent, img0, goal0, stage0, features.detach(), cfg, demo)
        if cfg.caps_temporal and batch.frame0 is not None:
            actor_loss = actor_loss + cfg.caps_temporal * caps_temporal(
                agent, batch, img0, stage0, img1, stage1)

    # 4. gradient steps (both gradients first: the actor's runs through the critic's head)
    agent.critic_opt.zero_grad(set_to_none=True)
    critic_loss.backward(inputs=agent.critic_params)
    if update_actor:
        agent.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward(inputs=agent.actor_params)
    agent.critic_opt.step()
    if update_actor:
        agent.actor_opt.step()

        # 5. soft update of the targets
        soft_update(agent.actor, agent.actor_target, cfg.tau)
        soft_update(agent.critic, agent.critic_target, cfg.tau)

    return {
        "critic_loss": float(critic_loss.detach()),
        "actor_loss": float(actor_loss.detach()) if update_actor else math.nan,
        "q_mean": float(q.detach().mean()),
    }


def target_action(agent: Agent, img1: torch.Tensor, stage1: tuple[torch.Tensor, ...],
                  cfg: TrainConfig) -> torch.Tensor:
    """a' = μ'(s'), smoothed with clipped Gaussian noise when ``cfg.target_noise > 0``.

    Parameters
    ----------
    img1 : Tensor of uint8, shape (B, W, W, W)
    stage1 : tuple of Tensor
        :meth:`~planner.local.stages.StageInputs.tensors` of s' for the batch's goals.

    Returns
    -------
    Tensor, shape (B, 2), in [-1, 1] (an inference tensor: call under ``inference_mode``)
    """
    a_next = agent.stages.total(agent.actor_target, img1, stage1)
    sigma = cfg.target_noise
    if sigma:
        noise = (torch.randn_like(a_next) * sigma).clamp_(-TARGET_NOISE_CLIP * sigma,
                                                          TARGET_NOISE_CLIP * sigma)
        a_next = (a_next + noise).clamp_(-1.0, 1.0)
    return a_next


def td_target(agent: Agent, img1: torch.Tensor, goal1: torch.Tensor,
              stage1: tuple[torch.Tensor, ...], reward: torch.Tensor, done: torch.Tensor,
              cfg: TrainConfig) -> torch.Tensor:
    """y = clip(r + γ (1 - done) Q'(s', a'), Q_min, 1), shape (B,), without gradients.

    Q_min = 0 with 0/1 rewards; with a collision cost c, −c / (1 − γ)."""
    low = -cfg.collision_cost / (1.0 - cfg.gamma) if cfg.collision_cost else 0.0
    with torch.inference_mode():
        q_next = agent.critic_target(img1, goal1, target_action(agent, img1, stage1, cfg))
        y = (reward + cfg.gamma * (1.0 - done) * q_next).clamp_(low, 1.0)
    return y.clone()  # an ordinary tensor again, usable in the autograd graph


def policy_loss(agent: Agent, img0: torch.Tensor, goal0: torch.Tensor,
                stage0: tuple[torch.Tensor, ...], critic_features: torch.Tensor, cfg: TrainConfig,
                demo: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
                ) -> torch.Tensor:
    """L_μ = -mean Q(s, μ(s)) + action_l2 · mean μ(s)² + preactivation_l2 · mean u(s)²
    [+ demo_bc · mean m(s) |μ(s) − a|²].

    ``critic_features`` are the critic's (detached) image features of s: the gradient
    reaches only the actor's parameters. ``demo`` = (is-demonstration mask (B,), stored
    actions a (B, 2), Q(s, a) (B,)) adds the behaviour-cloning term, where m(s) keeps only
    demonstrations the critic rates above the actor's own action (the Q-filter; with
    ``demo_q_filter`` off, every demonstration).
    """
    # The actor sees the sub-goal (stage (a)); the critic the goal the reward is for.
    pre = agent.actor.preactivation(agent.actor.trunk(img0), stage0[0])
    pi = agent.stages.total(agent.actor, img0, stage0, pre)
    q_pi = agent.critic.head(critic_features, goal0, pi)
    loss = -q_pi.mean()
    if demo is not None:
        is_demo, action, q_demo = demo
        keep = is_demo
        if cfg.demo_q_filter:
            keep = keep * (q_demo > q_pi.detach()).to(is_demo.dtype)
        loss = loss + cfg.demo_bc * (keep * (pi - action).square().sum(dim=1)).mean()
    if cfg.action_l2:
        loss = loss + cfg.action_l2 * pi.square().mean()
    if cfg.preactivation_l2:
        loss = loss + cfg.preactivation_l2 * pre.square().mean()
    return loss


def caps_temporal(agent: Agent, batch: Batch, img0: torch.Tensor,
                  stage0: tuple[torch.Tensor, ...], img1: torch.Tensor,
                  stage1: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """CAPS's temporal term (Mysore et al. 2021) on world-frame turn vectors:
    ``mean |t(s') − t(s)|²``, t = w1 e1 + w2 e2 with each state's own frame, so a frame that
    rolls between s and s' is not mistaken for a change of steering. Goal-aligned frames only
    (the batch carries them)."""
    def turn(img, stage, frame):
        e1, e2 = (agent.tensor(v) for v in frame)
        a = agent.stages.total(agent.actor, img, stage)
        return a[:, :1] * e1 + a[:, 1:] * e2

    t0 = turn(img0, stage0, batch.frame0)
    t1 = turn(img1, stage1, batch.frame1)
    return (t1 - t0).square().sum(dim=1).mean()


@torch.no_grad()
def soft_update(online: torch.nn.Module, target: torch.nn.Module, beta: float) -> None:
    """θ' ← β θ + (1 - β) θ' for every floating-point tensor of the state (weights and
    batch-norm running statistics; the integer batch counters stay)."""
    src = [t for t in online.state_dict().values() if t.is_floating_point()]
    dst = [t for t in target.state_dict().values() if t.is_floating_point()]
    torch._foreach_lerp_(dst, src, beta)
