"""Residual actors: a classical steering law plus a learned, bounded correction
(docs/method.md §5).

    μ(s) = clip_disk( a_base(s) + gate(s) · ρ · tanh(f_θ(s)) )

f_θ is the SI 3.1 actor (same layers, same state dict) with its output layer started at zero,
so an untrained residual actor *is* its base. Two bases:

- ``greedy``: the deadbeat turn toward the goal read off the goal input (:func:`greedy_action`);
- ``potential``: the same turn toward the potential field's direction ĝ + push, the push read
  off the image with the table of :mod:`planner.local.repulsion` (the ``potential`` controller's
  law, computed in torch so the critic's gradient reaches f_θ through the total action).

Three gates: ``always`` (1); ``ahead``: 1 when any voxel ahead of the robot within the
sensor's half-width is occupied, else 0; ``clear``: 1 when an occupied voxel lies on the way to
the goal (its centre within :func:`~planner.local.repulsion.corridor_radius` of the straight
line from the robot to the goal, clipped at the sensor's reach), else 0 — and where it is 0
the action is greedy's, base or not. With the ``ahead`` gate an empty view is flown by the
base alone (which with nothing ahead is greedy), exactly: the learned part cannot make the
robot weave in the open. The ``clear`` gate goes further: wherever the way to the goal is free
(the global layer's proxies in plain sight) the robot flies greedy's turn, exactly, so the
base's repulsion from cells beside the way costs no time either.

The total action is limited to the unit disk (scaled along its own direction, not clipped
per component), which does not depend on the frame's roll. Both bases saturate on the disk
too (the numpy controllers saturate on the square |w_i| ≤ 1; the two differ only for turns of
more than one step's 2 rad).
"""

from __future__ import annotations

import torch
from torch import nn

from planner.local.networks import Actor, NetworkConfig
from planner.local.repulsion import (PotentialGains, ahead_mask, corridor_radius, push_table,
                                     voxel_offsets)

#: The kinds of actor a policy file may hold: :class:`Actor` and :class:`ResidualActor`.
ACTION_KINDS = ("plain", "residual")
#: What a residual actor corrects.
RESIDUAL_BASES = ("greedy", "potential")
#: When its correction acts.
RESIDUAL_GATES = ("always", "ahead", "clear")


def turn_action(direction: torch.Tensor, turn: float) -> torch.Tensor:
    """The deadbeat turn toward ``direction`` (B, 3) given in the frame (p, e1, e2), (B, 2).

    Greedy asks for the whole remaining angle ``atan2(|(d1, d2)|, d0)`` in one step, i.e.
    ``angle / turn`` along (d1, d2), saturated at length 1. ``turn`` is the angle one step
    turns at |w| = 1 for the training robot, rad (``w*_max · control_dt``).
    """
    side = direction[:, 1:3]
    perp = torch.linalg.vector_norm(side, dim=1, keepdim=True)
    angle = torch.atan2(perp, direction[:, 0:1])
    size = torch.clamp(angle / turn, max=1.0)
    return side / torch.clamp(perp, min=1e-12) * size


def greedy_action(goal: torch.Tensor, turn: float) -> torch.Tensor:
    """Greedy's deadbeat turn read off the goal input (docs/method.md §3), shape (B, 2).

    The goal input's first three entries are the target offset in the frame, scaled by a
    positive factor, so greedy is :func:`turn_action` toward them (in the goal-aligned frame:
    ``(min(1, angle / turn), 0)``).
    """
    return turn_action(goal[:, 0:3], turn)


class ResidualActor(Actor):
    """μ(s) = clip_disk(a_base(s) + gate(s) · ρ · tanh(f_θ(s))) (module docstring).

    Parameters
    ----------
    cfg : NetworkConfig
    rho : float
        Authority ρ of the residual (0–2; the residual alone moves an action by at most ρ).
    turn : float
        Angle one control step turns at |w| = 1 for the training robot, rad (default
        w*_max Δt = 100 rad/τ × 0.02 τ = 2).
    zero_init : bool
        Start the output layer at zero (a fresh actor); a loaded one gets its weights.
    base : {'greedy', 'potential'}
    gate : {'always', 'ahead', 'clear'}
    gains : PotentialGains
        The potential base's field (default: the ``potential`` controller's tuned gains).
    pixel : float
        Voxel edge of the images, a (the potential table and the gate depend on it).
    """

    def __init__(self, cfg: NetworkConfig = NetworkConfig(), rho: float = 0.5,
                 turn: float = 2.0, zero_init: bool = True, base: str = "greedy",
                 gate: str = "always", gains: PotentialGains = PotentialGains(),
                 pixel: float = 2.5):
        super().__init__(cfg)
        if base not in RESIDUAL_BASES or gate not in RESIDUAL_GATES:
            raise ValueError(f"residual actor: base {base!r} / gate {gate!r} unknown")
        self.rho = float(rho)
        self.turn = float(turn)
        self.base = base
        self.gate = gate
        self.gains = gains
        self.pixel = float(pixel)
        width = cfg.sensor_width
        # Fixed tables, not weights: non-persistent, so the state dict is the plain actor's.
        if base == "potential":
            self.register_buffer("push", torch.tensor(push_table(width, pixel, gains),
                                                      dtype=torch.float32), persistent=False)
        if gate == "ahead":
            self.register_buffer("ahead", torch.tensor(ahead_mask(width, pixel),
                                                       dtype=torch.float32), persistent=False)
        if gate == "clear":
            offsets = torch.tensor(voxel_offsets(width, pixel).reshape(-1, 3),
                                   dtype=torch.float32)
            self.register_buffer("offsets", offsets, persistent=False)
            self.register_buffer("offsets_norm2", (offsets ** 2).sum(dim=1, keepdim=True),
                                 persistent=False)
            self.reach = 0.5 * width * self.pixel
            self.corridor = corridor_radius(self.pixel)
        if zero_init:
            nn.init.zeros_(self.out.weight)
            nn.init.zeros_(self.out.bias)

    def base_action(self, goal: torch.Tensor, images: torch.Tensor | None) -> torch.Tensor:
        """a_base (B, 2): greedy's turn, or the same turn toward the potential's direction."""
        if self.base == "greedy":
            return greedy_action(goal, self.turn)
        g = goal[:, 0:3]
        g = g / torch.clamp(torch.linalg.vector_norm(g, dim=1, keepdim=True), min=1e-12)
        flat = images.reshape(len(images), -1).to(self.push.dtype)
        return turn_action(g + flat @ self.push, self.turn)

    def gate_of(self, images: torch.Tensor | None,
                goal: torch.Tensor | None = None) -> torch.Tensor | float:
        """gate(s): 1, or (B, 1) of 0/1 (an occupied voxel ahead, or on the way to the goal)."""
        if self.gate == "always":
            return 1.0
        if self.gate == "ahead":
            flat = images.reshape(len(images), -1).to(self.ahead.dtype)
            return (flat @ self.ahead > 0).to(flat.dtype)[:, None]
        occupied = images.reshape(len(images), -1) > 0
        g = goal[:, 0:3].to(self.offsets.dtype)
        # The goal input is the frame offset clipped to the reach and divided by it.
        length = torch.linalg.vector_norm(g, dim=1, keepdim=True)
        along = self.offsets @ (g / torch.clamp(length, min=1e-12)).T      # (W³, B)
        across2 = self.offsets_norm2 - along ** 2
        way = ((along >= 0) & (along <= (length * self.reach).T)
               & (across2 <= self.corridor ** 2)).T                       # (B, W³)
        return (occupied & way).any(dim=1, keepdim=True).to(g.dtype)

    def finish(self, pre: torch.Tensor, goal: torch.Tensor,
               images: torch.Tensor | None = None) -> torch.Tensor:
        if images is None and (self.base != "greedy" or self.gate != "always"):
            raise ValueError("this residual actor reads its base or gate off the images")
        gate = self.gate_of(images, goal)
        total = self.base_action(goal, images) + gate * self.rho * torch.tanh(pre)
        size = torch.linalg.vector_norm(total, dim=1, keepdim=True)
        total = total / torch.clamp(size, min=1.0)
        if self.gate == "clear":
            return torch.where(gate > 0, total, greedy_action(goal, self.turn))
        return total
