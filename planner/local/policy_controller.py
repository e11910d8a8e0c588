"""The controller of policies of the second kind: a goal-aligned frame, feasibility voxels or
a residual actor (docs/method.md §1, §3, §5, §7).

:class:`planner.local.controllers.PolicyController` drives the first kind (the authors'
frame, the ``cells`` rule, a plain actor) exactly as before. :class:`FramedPolicyController`
drives every policy file whose metadata says otherwise:

1. flow mapping (SI 3.5): the frame, image and goal input are built on ``p_f``, the direction
   of ``v_sp p + u``;
2. the frame: the authors' one, or the goal-aligned one, keeping each robot's previous e1
   between steps (:func:`planner.sim.frame.goal_aligned_frame`);
3. image and goal input in that frame (:mod:`planner.sim.framed_sensor`), with the policy's
   sensor rule;
4. the actor's action (w1, w2) ∈ unit disk, scaled by the speed ratio ``w*_max v_f / (v*
   w_max)`` and limited to length 1 (SI 3.5; along its own direction, not per component);
5. the world-frame turn vector ``w1 e1 + w2 e2``, projected ⊥ p and handed to the simulator
   as its components in the authors' frame of p (the frame :meth:`Simulator.step` applies):
   an exact change of basis within the plane ⊥ p, and with |w| ≤ 1 never clipped.

With ``local_detour: sensor`` :func:`planner.local.controllers.make_controller` wraps it in
:class:`planner.local.detour.DetouredController`, which hands it the sub-goals and a ``plain``
mask: robots whose way is clear fly step 4 with greedy's turn in place of the actor's.
"""

from __future__ import annotations

import numpy as np
import torch

from planner.local.policy_io import Policy
from planner.local.residual import greedy_action
from planner.local.steering import effective_direction
from planner.sim.dynamics import Simulator
from planner.sim.frame import goal_aligned_frame, local_frame
from planner.sim.framed_sensor import framed_goal_vector, framed_images


def needs_framed_controller(policy: Policy) -> bool:
    """Whether ``policy`` is of the second kind (any of frame, rule, action not the first's)."""
    return not getattr(policy, "first_kind", True)


class FramedPolicyController:
    """A second-kind policy with its frame, sensor rule and the SI 3.5 mapping.

    Parameters
    ----------
    policy : Policy
    sim : Simulator
        The world, robot and flow the policy drives.

    Attributes
    ----------
    previous_e1 : ndarray, shape (N, 3) or None
        Each robot's e1 of the last step (goal-aligned frame); reset when the number of
        robots changes.
    """

    name = "policy"

    def __init__(self, policy: Policy, sim: Simulator):
        self.policy = policy
        self.sim = sim
        self.robot = sim.robot
        self.width = policy.network.sensor_width
        self.pixel = float(policy.sensor_pixel)
        self.reach = 0.5 * self.width * self.pixel
        self.actor = policy.actor.eval()
        self.previous_e1: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the robots' previous frames (a new flight)."""
        self.previous_e1 = None

    def frames(self, positions, p_f, targets):
        """(e1, e2), each (N, 3), of the policy's frame on ``p_f``; remembers e1."""
        if self.policy.frame == "goal-aligned":
            prev = self.previous_e1
            if prev is not None and len(prev) != len(positions):
                prev = None
            e1, e2 = goal_aligned_frame(p_f, np.asarray(targets) - np.asarray(positions), prev)
        else:
            e1, e2 = local_frame(p_f)
        self.previous_e1 = e1
        return e1, e2

    def observe(self, positions, orientations, targets, sensed: np.ndarray | None = None):
        """Images (S, W, W, W) of the ``sensed`` robots (N,) bool, default all, in their
        order; goal inputs (N, 6), frames (e1, e2) and speeds v_f (N,) of every robot."""
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        targets = np.broadcast_to(np.asarray(targets, dtype=np.float64).reshape(-1, 3),
                                  positions.shape)
        flow = self.sim.flow_velocity(positions)
        p_f, v_f = effective_direction(orientations, flow, self.robot.v_sp)
        e1, e2 = self.frames(positions, p_f, targets)
        s = slice(None) if sensed is None else np.asarray(sensed, dtype=bool)
        images = framed_images(self.sim.world, positions[s], p_f[s], e1[s], e2[s], self.width,
                               self.pixel, self.policy.sensor_rule)
        goals = framed_goal_vector(positions, p_f, e1, e2, targets, self.reach)
        return images, goals, (e1, e2), v_f

    @torch.inference_mode()
    def turns(self, positions, orientations, targets,
              plain: np.ndarray | None = None) -> np.ndarray:
        """World-frame turn vectors (N, 3), ⊥ p_f, length ≤ 1 (1: a turn rate of w_max).

        ``plain`` (N,) bool, optional: robots that fly greedy's turn read off their goal
        input, the action a residual actor's ``clear`` gate gives where nothing is on the way
        (the local detour's choice where the image shows the way clear).
        """
        n = len(np.asarray(positions).reshape(-1, 3))
        plain = np.zeros(n, dtype=bool) if plain is None else np.asarray(plain, dtype=bool)
        # Plain robots need neither an image nor a forward pass: most steps of a flight.
        images, goals, (e1, e2), v_f = self.observe(positions, orientations, targets, ~plain)
        raw = np.empty((n, 2), dtype=np.float32)
        if plain.any():
            turn = float(getattr(self.actor, "turn", 2.0))
            raw[plain] = greedy_action(torch.from_numpy(goals[plain]), turn).numpy()
        if not plain.all():
            raw[~plain] = self.actor(torch.from_numpy(images),
                                     torch.from_numpy(goals[~plain])).numpy()
        w = raw.astype(np.float64) * (self.policy.w_max * v_f / self.policy.v_sp
                                      / self.robot.w_max)[:, None]
        w /= np.maximum(1.0, np.linalg.norm(w, axis=1))[:, None]
        return w[:, :1] * e1 + w[:, 1:] * e2

    def act(self, positions: np.ndarray, orientations: np.ndarray,
            targets: np.ndarray, plain: np.ndarray | None = None) -> np.ndarray:
        """Actions (N, 2) in the authors' frame of p, for :meth:`Simulator.step`
        (``plain``: as :meth:`turns`)."""
        if self.robot.w_max <= 0:  # a passive particle cannot steer
            return np.zeros((len(positions), 2))
        t = self.turns(positions, orientations, targets, plain)
        p = np.asarray(orientations, dtype=np.float64).reshape(-1, 3)
        # Under flow p_f ≠ p: the part of the turn along p cannot steer p; drop it.
        t = t - (t * p).sum(axis=1, keepdims=True) * p
        a1, a2 = local_frame(p)
        return np.stack([(t * a1).sum(axis=1), (t * a2).sum(axis=1)], axis=1)
