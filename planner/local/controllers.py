"""Local controllers: the trained policy (with the SI 3.5 mapping), the greedy baseline and the
potential-field baseline (:mod:`planner.local.potential`).

A controller maps the robots' state and their (proxy) targets to actions ``(w1, w2)``; the
hierarchical loop asks it once per control step. :func:`make_controller` wraps it in the
local detour (:mod:`planner.local.detour`) where the policy file or ``local_detour`` asks.

**Policy mapping** (SI 3.5, docs/method.md §7). A policy trained for a robot with speed ``v*``
and turn rate ``w*_max`` drives another robot ``(v_sp, w_max)`` in a flow ``u`` as follows:

- flow: ``v_eff = v_sp p + u(r)``, ``v_f = |v_eff|``, ``p_f = v_eff / v_f``; the policy sees
  the sensor frame and goal input built from ``p_f`` instead of p;
- speed ratio: the policy's action ``a*`` asks for the turn rate ``a* w*_max`` at speed ``v*``,
  i.e. the curvature ``a* w*_max / v*``; at speed ``v_f`` the same curvature needs
  ``ω = a* w*_max v_f / v*``, clipped to ``±w_max``, so the action sent is ``ω / w_max``.

With no flow and the training robot, the mapping is the identity.
"""

from __future__ import annotations

import numpy as np
import torch

from planner.config import RobotSpec
from planner.local.detour import DetouredController
from planner.local.policy_io import LOCAL_DETOURS, Policy
from planner.local.potential import PotentialController
from planner.sim.dynamics import Simulator
from planner.sim.frame import to_local
from planner.sim.sensor import DEFAULT_RULE, Sensor, goal_vector
# The shared steering arithmetic lives in planner.local.steering; these names stay importable
# from here for the modules that use them with the controllers.
from planner.local.steering import effective_direction, map_actions, turn_toward

__all__ = ["CONTROLLERS", "GreedyController", "PolicyController", "PotentialController",
           "effective_direction", "make_controller", "map_actions"]


class GreedyController:
    """Turn the direction of motion straight toward the target; the sensor is ignored.

    The baseline every suite runs against. It steers the effective direction ``p_f``
    (propulsion plus flow), asking in one control step for the whole turn the target needs
    (saturating at the robot's w_max).
    """

    name = "greedy"

    def __init__(self, sim: Simulator):
        self.sim = sim
        self.robot: RobotSpec = sim.robot

    def act(self, positions: np.ndarray, orientations: np.ndarray,
            targets: np.ndarray, plain: np.ndarray | None = None) -> np.ndarray:
        """Actions (N, 2); ``plain`` (the local detour's mask) changes nothing: greedy is
        its own plain turn."""
        turn = self.robot.w_max * self.robot.control_dt  # rad per step at |w| = 1
        if turn <= 0:
            return np.zeros((len(positions), 2))
        flow = self.sim.flow_velocity(positions)
        p_f, _ = effective_direction(orientations, flow, self.robot.v_sp)
        return turn_toward(to_local(targets - positions, p_f), turn)


class PolicyController:
    """The trained actor, with the sensor and the SI 3.5 mapping.

    Parameters
    ----------
    policy : Policy
    sim : Simulator
        The world, robot and flow the policy drives.
    """

    name = "policy"

    def __init__(self, policy: Policy, sim: Simulator):
        self.policy = policy
        self.sim = sim
        self.robot = sim.robot
        cfg = policy.network
        # The voxel rule the actor was trained on (docs/method.md §3); policies that do not
        # record one were trained on the first rule.
        rule = getattr(policy, "sensor_rule", DEFAULT_RULE)
        self.sensor = Sensor(sim.world, cfg.sensor_width, policy.sensor_pixel, rule=rule)
        self.actor = policy.actor.eval()

    def observe(self, positions, orientations, targets):
        """Sensor frames (N, W, W, W) and goal inputs (N, 6), built from ``p_f``."""
        flow = self.sim.flow_velocity(positions)
        p_f, v_f = effective_direction(orientations, flow, self.robot.v_sp)
        images = self.sensor.images(positions, p_f, self.sim.world)
        goals = goal_vector(positions, p_f, targets, self.sensor.reach)
        return images, goals, v_f

    @torch.inference_mode()
    def act(self, positions: np.ndarray, orientations: np.ndarray,
            targets: np.ndarray, plain: np.ndarray | None = None) -> np.ndarray:
        """Actions (N, 2). ``plain`` (the local detour's mask) is ignored: a plain SI actor
        has no greedy turn of its own, so it flies the proxies as they come."""
        if self.robot.w_max <= 0:  # a passive particle cannot steer
            return np.zeros((len(positions), 2))
        images, goals, v_f = self.observe(positions, orientations, targets)
        raw = self.actor(torch.from_numpy(images), torch.from_numpy(goals)).numpy()
        return map_actions(raw.astype(np.float64), v_f, self.policy.v_sp, self.policy.w_max,
                           self.robot.w_max)


#: The controllers :func:`make_controller` builds.
CONTROLLERS = ("policy", "greedy", "potential")


def make_controller(kind: str, sim: Simulator, policy: Policy | None = None,
                    local_detour: str | None = None):
    """The local controller ``kind`` (one of :data:`CONTROLLERS`) driving ``sim``'s robot.

    ``policy`` is used by ``policy`` only (default: the shipped one). ``local_detour``
    (``none`` | ``sensor``, :mod:`planner.local.detour`) overrides the controller's own: the
    policy file's ``local_detour``, ``none`` for ``greedy`` and ``potential``.
    """
    if local_detour is not None and local_detour not in LOCAL_DETOURS:
        raise ValueError(f"unknown local detour {local_detour!r}; expected one of "
                         f"{', '.join(LOCAL_DETOURS)}")
    view = {}  # the detour's field of view: the controller's sensor (greedy: the default)
    if kind == "greedy":
        ctrl, own = GreedyController(sim), "none"
    elif kind == "potential":
        ctrl, own = PotentialController(sim), "none"
        view = {"width": ctrl.sensor.width, "pixel": ctrl.sensor.pixel}
    elif kind == "policy":
        if policy is None:
            from planner.local.policy_io import load_policy

            policy = load_policy()
        from planner.local.policy_controller import FramedPolicyController, needs_framed_controller

        if needs_framed_controller(policy):  # goal-aligned frame or residual action
            ctrl = FramedPolicyController(policy, sim)
        else:
            ctrl = PolicyController(policy, sim)
        own = policy.local_detour
        view = {"width": policy.network.sensor_width, "pixel": float(policy.sensor_pixel)}
    else:
        raise ValueError(f"unknown controller {kind!r}; expected one of {', '.join(CONTROLLERS)}")
    if (local_detour or own) == "sensor":
        return DetouredController(ctrl, sim, **view)
    return ctrl
