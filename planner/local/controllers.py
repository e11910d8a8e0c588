"""The local layer as it flies: greedy, potential and the trained policy, each the same three
stages (docs/method.md §4–5, §7–8).

One control step of :class:`LocalController`, for every robot at once:

1. **flow mapping** (SI 3.5): the direction steered is ``p_f``, that of ``v_sp p + u``;
2. **observation** (:class:`~planner.local.observe.Observer`): the frame on ``p_f`` (the
   policy's; the goal-aligned one for greedy and potential), *one* sensor image in it (none
   for greedy without the detour) and the proxy's goal input;
3. **stages (a) and (b)** (:class:`~planner.local.stages.Stages`): the blocked test and the
   sub-goal, then the turn — greedy's where the way is clear, the base law plus the learned,
   bounded correction where it is blocked;
4. a policy's turn is scaled by the **speed ratio** ``w*_max v_f / (v* w_max)`` (SI 3.5: the
   same curvature at speed v_f for another robot) and saturated as in training
   (:func:`~planner.local.steering.saturate`: the unit disk, the square for the SI's plain
   actor);
5. **stage (c)**: the world-frame turn ``w1 e1 + w2 e2``, its part along p dropped (under flow
   p_f ≠ p, and that part cannot steer p), for :meth:`Simulator.step_turns`. Where the turn
   is a law's (greedy's toward the proxy, or the classical controllers' law where blocked:
   :meth:`~planner.local.stages.Stages.law_directions`), p is instead turned, the whole angle
   in one step if it can, to the **crab angle**: the heading whose motion ``v_sp p + u``
   points where the law wants to go (:func:`~planner.local.steering.crab_heading`), with the
   flow the controller is given. In still fluid both are the same turn.

The three controllers differ only in their stages: ``greedy`` is the greedy law with no
correction (blind unless the detour is on), ``potential`` the potential law with no correction,
``policy`` the policy file's law, correction, frame and sensor rule.
"""

from __future__ import annotations

import numpy as np

from planner.local.observe import Observer, turn_vectors
from planner.local.policy_io import LOCAL_DETOURS, Policy, load_policy
from planner.local.stages import Stages
from planner.local.steering import (crab_heading, effective_direction, saturate,
                                    speed_ratio, turn_to_heading)
from planner.sim.dynamics import Simulator

__all__ = ["CONTROLLERS", "LocalController", "make_controller"]

#: The controllers :func:`make_controller` builds.
CONTROLLERS = ("policy", "greedy", "potential")

#: The classical controllers' field of view (the shipped policy's sensor): W voxels of U a.
CLASSICAL_VIEW = (11, 2.5)


class LocalController:
    """Stages (a)–(c) driving ``sim``'s robots (module docstring).

    Parameters
    ----------
    name : str
    sim : Simulator
        The world, robot and flow.
    stages : Stages
    observer : Observer
        Frame, image rule and goal input of the stages.
    trained_for : (float, float), optional
        (v*, w*_max) of a learned policy, a/τ and rad/τ: its turns get the speed ratio. None:
        the stages' turn is the robot's own.

    Attributes
    ----------
    detour_steps : int
        Robot-steps so far in which stage (a) moved the sub-goal onto a way round.
    previous_e1 : ndarray, shape (N, 3) or None
        Each robot's e1 of the last step (carried by the goal-aligned frame near the axis);
        :meth:`reset` forgets it.
    """

    def __init__(self, name: str, sim: Simulator, stages: Stages, observer: Observer,
                 trained_for: tuple[float, float] | None = None):
        self.name = name
        self.sim = sim
        self.robot = sim.robot
        self.stages = stages
        self.observer = observer
        self.trained_for = trained_for
        self.detour_steps = 0
        self.previous_e1: np.ndarray | None = None

    def reset(self) -> None:
        """A new flight or leg: forget the robots' previous frames."""
        self.previous_e1 = None

    def turns(self, positions: np.ndarray, orientations: np.ndarray,
              targets: np.ndarray, flow: np.ndarray | None = None) -> np.ndarray:
        """World-frame turn vectors (N, 3), ⊥ p, length ≤ 1 (1: a turn rate of w_max).

        Parameters
        ----------
        positions, orientations : ndarray, shape (N, 3)
            Robot centres (a) as the controller knows them, and unit propulsion directions p.
        targets : ndarray, shape (N, 3) or (3,)
            The proxies the global layer hands on, a.
        flow : ndarray, shape (N, 3) or (3,), optional
            The flow u the controller knows at each robot, a/τ (``--flow-knowledge``);
            default: the simulator's steady flow at ``positions``.
        """
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        p = np.asarray(orientations, dtype=np.float64).reshape(-1, 3)
        targets = np.broadcast_to(np.asarray(targets, dtype=np.float64).reshape(-1, 3),
                                  positions.shape)
        if self.robot.w_max <= 0:  # a passive particle cannot steer
            return np.zeros_like(positions)
        u = (self.sim.flow_velocity(positions) if flow is None else
             np.broadcast_to(np.asarray(flow, dtype=np.float64).reshape(-1, 3), positions.shape))
        p_f, v_f = effective_direction(p, u, self.robot.v_sp)
        prev = self.previous_e1
        if prev is not None and len(prev) != len(positions):
            prev = None
        obs = self.observer
        e1, e2 = obs.frames(positions, p_f, targets, prev)
        self.previous_e1 = e1
        images = (obs.images(self.sim.world, positions, p_f, e1, e2) if self.stages.senses
                  else None)
        goals = obs.goal_inputs(positions, p_f, e1, e2, targets)
        inputs = self.stages.inputs(images, goals)
        if self.stages.look.detour:
            self.detour_steps += int(np.count_nonzero(inputs.blocked))
        w = self.stages.actions(images, goals, inputs)
        if self.trained_for is not None:
            v_star, w_star = self.trained_for
            w = saturate(w * speed_ratio(v_f, v_star, w_star, self.robot.w_max)[:, None],
                         square=self.stages.square)
        t = turn_vectors(w, e1, e2)
        t -= (t * p).sum(axis=1, keepdims=True) * p
        # A law's turn steers p by the crab angle: the heading whose motion v_sp p + u points
        # where the law wants to go. In still fluid that is the stages' own turn, kept as it
        # is so that runs without flow fly exactly as before.
        in_flow = np.any(u != 0, axis=1)
        if not in_flow.any():
            return t
        rows, local = self.stages.law_directions(images, goals, inputs)
        if (rows & in_flow).any():
            local = local[in_flow[rows]]
            rows = rows & in_flow
            moving = local[:, :1] * p_f[rows] + local[:, 1:2] * e1[rows] + local[:, 2:] * e2[rows]
            heading = crab_heading(moving, u[rows], self.robot.v_sp)
            t[rows] = turn_to_heading(p[rows], heading,
                                      self.robot.w_max * self.robot.control_dt)
        return t


def make_controller(kind: str, sim: Simulator, policy: Policy | None = None,
                    local_detour: str | None = None) -> LocalController:
    """The local controller ``kind`` (one of :data:`CONTROLLERS`) driving ``sim``'s robot.

    ``policy`` is used by ``policy`` only (default: the shipped one). ``local_detour``
    (``none`` | ``sensor``) overrides the controller's own: the policy file's, ``none`` for
    ``greedy`` and ``potential``.
    """
    if local_detour is not None and local_detour not in LOCAL_DETOURS:
        raise ValueError(f"unknown local detour {local_detour!r}; expected one of "
                         f"{', '.join(LOCAL_DETOURS)}")
    if kind in ("greedy", "potential"):
        width, pixel = CLASSICAL_VIEW
        turn = sim.robot.w_max * sim.robot.control_dt  # rad per step at |w| = 1
        stages = Stages(kind, turn, width, pixel, detour=local_detour == "sensor")
        return LocalController(kind, sim, stages,
                               Observer("goal-aligned", "feasible", width, pixel))
    if kind == "policy":
        if policy is None:
            policy = load_policy()
        observer = Observer(policy.frame, policy.sensor_rule, policy.network.sensor_width,
                            policy.sensor_pixel)
        return LocalController("policy", sim, policy.stages(local_detour), observer,
                               (policy.v_sp, policy.w_max))
    raise ValueError(f"unknown controller {kind!r}; expected one of {', '.join(CONTROLLERS)}")
