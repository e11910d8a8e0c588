"""Stages (a) and (b) of the local layer, written once for training, evaluation and flight
(docs/method.md §4–5).

From one sensor image and one goal input per robot (both in the robot's frame):

(a) :class:`~planner.local.look.Look`: the sub-goal and whether the straight way to the proxy
    is blocked (the only blocked test);
(b) the turn, in the frame, for a robot whose turn per step at |w| = 1 is ``turn`` rad::

        way clear:    w = greedy(proxy)
        way blocked:  w = clip_disk( base(image, sub-goal) + ρ · tanh f_θ(image, sub-goal) )

    with ``base`` the steering law (:data:`BASE_LAWS`: greedy's deadbeat turn, or the same turn
    toward the potential field's direction ĝ + push, :mod:`planner.local.repulsion`) and f_θ
    the learned correction of bound ρ (none for the classical controllers: ρ = 0). A policy
    without a base law (``none``: the SI's plain actor) is its network everywhere,
    ``tanh f_θ(image, sub-goal)``.

Stage (c), the world-frame turn ``w1 e1 + w2 e2`` handed to :meth:`Simulator.step_turns`, is
:func:`planner.local.observe.turn_vectors` in flight (:mod:`planner.local.controllers`) and in
training alike, after the one saturation :func:`planner.local.steering.saturate`.

Greedy's turn and the potential law are numpy (:func:`base_actions`); the composition with the
network is torch (:func:`compose`), so the critic's gradient reaches f_θ through the total
action, and numpy callers use it through :meth:`Stages.actions`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from planner.local.look import Look
from planner.local.repulsion import PotentialGains, push_table
from planner.local.steering import turn_toward

if TYPE_CHECKING:  # torch is imported where a network runs (classical runs never need it)
    import torch

#: Steering laws a stage (b) may use as its base: ``none`` only for a learned policy (the SI's
#: plain actor, its network everywhere).
BASE_LAWS = ("none", "greedy", "potential")


def base_directions(law: str, images: np.ndarray | None, goals: np.ndarray,
                    push: np.ndarray | None = None) -> np.ndarray:
    """Where the base law wants the robot to move (N, 3), in the frame, for the goal inputs
    ``goals`` (N, 6): ``greedy`` the goal offset (their first three entries), ``potential``
    ĝ + images · push (``push``: the table of :func:`~planner.local.repulsion.push_table`,
    (W³, 3); ``images`` (N, W, W, W)). Not for ``none``, which has no direction of its own."""
    goals = np.asarray(goals, dtype=np.float64).reshape(-1, 6)
    g = goals[:, :3]
    if law == "potential":
        g = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)
        g = g + np.asarray(images).reshape(len(g), -1).astype(np.float64) @ push
    return g


def base_actions(law: str, images: np.ndarray | None, goals: np.ndarray, turn: float,
                 push: np.ndarray | None = None) -> np.ndarray:
    """The base law's turn (N, 2) in the frame, toward the goal inputs ``goals`` (N, 6):
    :func:`~planner.local.steering.turn_toward` :func:`base_directions`; ``none``: zeros."""
    goals = np.asarray(goals, dtype=np.float64).reshape(-1, 6)
    if law == "none":
        return np.zeros((len(goals), 2))
    return turn_toward(base_directions(law, images, goals, push), turn)


def compose(pre: torch.Tensor, base: torch.Tensor, plain: torch.Tensor,
            blocked: torch.Tensor, bound: float, has_base: bool) -> torch.Tensor:
    """Stage (b)'s total action (B, 2) from the network's pre-tanh outputs ``pre`` (B, 2).

    ``base`` (B, 2) is the base law toward the sub-goal, ``plain`` (B, 2) greedy's turn toward
    the proxy, ``blocked`` (B,) bool. With a base law: ``clip_disk(base + bound · tanh(pre))``
    where blocked, ``plain`` elsewhere; without (the SI's plain actor): ``tanh(pre)``.
    """
    import torch  # torch only where a network runs: the classical controllers never import it

    if not has_base:
        return torch.tanh(pre)
    total = base + bound * torch.tanh(pre)
    size = torch.linalg.vector_norm(total, dim=1, keepdim=True)
    total = total / torch.clamp(size, min=1.0)
    return torch.where(blocked[:, None], total, plain)


@dataclass
class StageInputs:
    """What stage (b) needs besides the network, for a batch of N robots (numpy)."""

    subgoals: np.ndarray
    """(N, 6) float32: goal inputs of the sub-goals (the network's goal input)."""
    base: np.ndarray
    """(N, 2) float32: the base law toward the sub-goal."""
    plain: np.ndarray
    """(N, 2) float32: greedy's turn toward the proxy (the action where the way is clear)."""
    blocked: np.ndarray
    """(N,) bool: the way to the proxy is blocked in the image."""

    def tensors(self, device) -> tuple[torch.Tensor, ...]:
        """(subgoals, base, plain, blocked) as tensors on ``device``."""
        import torch

        return (torch.as_tensor(self.subgoals, device=device),
                torch.as_tensor(self.base, device=device),
                torch.as_tensor(self.plain, device=device),
                torch.as_tensor(self.blocked, device=device))


class Stages:
    """Stages (a) and (b) for one controller or policy (module docstring).

    Parameters
    ----------
    law : {'none', 'greedy', 'potential'}
        The base law.
    turn : float
        Angle one control step turns at |w| = 1, rad: the training robot's for a learned
        policy (its actions are mapped afterwards, SI 3.5), the robot's own otherwise.
    width, pixel : int, float
        The sensor's field of view: W voxels of edge U (a).
    detour : bool
        Stage (a) moves the sub-goal onto the way round what blocks (``local_detour: sensor``).
    gains : PotentialGains
        The potential law's field.
    actor : torch.nn.Module, optional
        The network f_θ (:class:`~planner.local.networks.Actor`); None: a classical controller.
    bound : float
        ρ, the correction's bound (a learned policy with a base law).
    """

    def __init__(self, law: str, turn: float, width: int = 11, pixel: float = 2.5,
                 detour: bool = False, gains: PotentialGains = PotentialGains(),
                 actor: torch.nn.Module | None = None, bound: float = 0.0):
        if law not in BASE_LAWS or (law == "none" and actor is None):
            raise ValueError(f"stages: base law {law!r} is not one of {', '.join(BASE_LAWS)} "
                             "(none only for a learned policy)")
        self.law = law
        self.turn = float(turn)
        self.look = Look(width, pixel, detour)
        self.gains = gains
        self.push = push_table(width, pixel, gains) if law == "potential" else None
        self.actor = actor
        self.bound = float(bound)

    @property
    def square(self) -> bool:
        """Whether the actions fill the square [-1, 1]² (the SI's plain actor, ``none``) rather
        than the unit disk (:func:`~planner.local.steering.saturate`)."""
        return self.law == "none"

    @property
    def looks(self) -> bool:
        """Whether stage (a) changes anything: the detour moves the sub-goal, or the turn where
        the way is blocked differs from greedy's (the potential law, or a correction over a base
        law; the SI's plain actor is its network everywhere)."""
        return self.look.detour or self.law == "potential" or (
            self.law == "greedy" and self.actor is not None)

    @property
    def senses(self) -> bool:
        """Whether the stages read the image at all (greedy alone, without the detour, does
        not: its turn is the same whether the way is blocked or not)."""
        return self.looks or self.actor is not None

    def inputs(self, images: np.ndarray | None, goals: np.ndarray) -> StageInputs:
        """Stage (a) and the numpy half of stage (b) for images (N, W, W, W) and goal inputs
        (N, 6); ``images`` may be None where :attr:`senses` is False."""
        goals = np.asarray(goals, dtype=np.float32).reshape(-1, 6)
        plain = base_actions("greedy", None, goals, self.turn)
        if not self.looks:
            base = np.zeros_like(plain) if self.law == "none" else plain
            return StageInputs(goals, base.astype(np.float32), plain.astype(np.float32),
                               np.zeros(len(goals), dtype=bool))
        subgoals, blocked = self.look(images, goals)
        base = base_actions(self.law, images, subgoals, self.turn, self.push)
        return StageInputs(subgoals, base.astype(np.float32), plain.astype(np.float32),
                           blocked)

    def actions(self, images: np.ndarray | None, goals: np.ndarray,
                inputs: StageInputs | None = None) -> np.ndarray:
        """Stage (b): the turn (N, 2) in the frame, float64, length ≤ 1 (module docstring)."""
        s = self.inputs(images, goals) if inputs is None else inputs
        if self.actor is None:
            return np.where(s.blocked[:, None], s.base, s.plain).astype(np.float64)
        has_base = self.law != "none"
        out = s.plain.astype(np.float64)
        rows = np.ones(len(out), dtype=bool) if not has_base else s.blocked
        if rows.any():  # the network runs only where its output is used
            import torch

            with torch.inference_mode():
                net = self.actor.eval()
                device = next(net.parameters()).device
                img = torch.as_tensor(np.ascontiguousarray(images[rows]), device=device)
                t = StageInputs(s.subgoals[rows], s.base[rows], s.plain[rows],
                                s.blocked[rows]).tensors(device)
                out[rows] = self.total(net, img, t).cpu().numpy()
        return out

    def law_directions(self, images: np.ndarray | None, goals: np.ndarray,
                       inputs: StageInputs) -> tuple[np.ndarray, np.ndarray]:
        """The robots whose turn is a law's deadbeat turn, and where that law wants them to
        move, in the frame: ``(rows (N,) bool, directions (R, 3))``.

        Greedy's direction toward the proxy where the way is clear; for a classical
        controller, its law's toward the sub-goal where it is blocked. The learned correction's
        rows (and every row of the SI's plain actor) are not among them. In flow the controller
        steers these rows by the crab angle (:func:`~planner.local.steering.crab_heading`);
        without flow that is the turn of :meth:`actions`.
        """
        goals = np.asarray(goals, dtype=np.float64).reshape(-1, 6)
        if self.law == "none":
            return np.zeros(len(goals), dtype=bool), np.zeros((0, 3))
        if self.actor is not None:
            rows = ~inputs.blocked
            return rows, goals[rows, :3]
        out = goals[:, :3].copy()
        b = inputs.blocked
        if b.any():
            out[b] = base_directions(self.law, None if images is None else images[b],
                                     inputs.subgoals[b], self.push)
        return np.ones(len(goals), dtype=bool), out

    def total(self, net: torch.nn.Module, images: torch.Tensor,
              inputs: tuple[torch.Tensor, ...], pre: torch.Tensor | None = None
              ) -> torch.Tensor:
        """Stage (b)'s action (B, 2) in torch, with network ``net`` (the actor or its target):
        ``inputs`` are :meth:`StageInputs.tensors`; ``pre``, if given, the network's pre-tanh
        outputs already computed on (images, sub-goals)."""
        subgoals, base, plain, blocked = inputs
        if pre is None:
            pre = net.preactivation(net.trunk(images), subgoals)
        return compose(pre, base, plain, blocked, self.bound, self.law != "none")
