"""Steering arithmetic the local controllers share (docs/method.md §7, §8).

- :func:`effective_direction`: the direction and speed of ``v_sp p + u`` (the flow mapping of
  SI 3.5), which every controller steers instead of p;
- :func:`map_actions`: the SI 3.5 speed-ratio mapping of a policy's actions;
- :func:`turn_toward`: greedy's step, the action that turns the direction of motion the whole
  way toward a desired direction in one control step, saturated along the turn's own
  direction. The greedy controller aims it at the proxy target, the potential-field
  controller at the proxy bent away from what the sensor sees.

Angles in rad, speeds in a/τ.
"""

from __future__ import annotations

import numpy as np


def effective_direction(orientations: np.ndarray, flow: np.ndarray, v_sp: float):
    """``p_f`` and ``v_f`` (docs/method.md §7): direction and speed of ``v_sp p + u``.

    Where ``v_f`` vanishes (a passive particle in still fluid) p itself is returned.

    Parameters
    ----------
    orientations : ndarray, shape (N, 3)
        Unit propulsion directions p.
    flow : ndarray, shape (N, 3)
        Background flow u at each robot, a/τ.
    v_sp : float
        Propulsion speed, a/τ.

    Returns
    -------
    p_f : ndarray, shape (N, 3)
    v_f : ndarray, shape (N,)
    """
    v_eff = v_sp * orientations + flow
    v_f = np.linalg.norm(v_eff, axis=1)
    safe = v_f > 1e-9
    p_f = np.where(safe[:, None], v_eff / np.where(safe, v_f, 1.0)[:, None], orientations)
    return p_f, v_f


def map_actions(actions: np.ndarray, v_f: np.ndarray, v_star: float, w_star: float,
                w_max: float) -> np.ndarray:
    """SI 3.5 speed-ratio mapping: ``clip(a* w*_max v_f / v*, ±w_max) / w_max``.

    Parameters
    ----------
    actions : ndarray, shape (N, 2)
        The policy's actions a*.
    v_f : ndarray, shape (N,)
        Effective speeds, a/τ.
    v_star, w_star : float
        Speed (a/τ) and largest turn rate (rad/τ) the policy was trained for.
    w_max : float
        This robot's largest turn rate, rad/τ.

    Returns
    -------
    ndarray, shape (N, 2)
    """
    omega = np.clip(actions * w_star * (v_f / v_star)[:, None], -w_max, w_max)
    return omega / w_max


def turn_toward(local: np.ndarray, turn: float) -> np.ndarray:
    """Actions that turn toward ``local`` directions, the whole angle in one step if they can.

    Parameters
    ----------
    local : ndarray, shape (N, 3)
        Desired directions (any length) in the local frame (p, e1, e2) of the direction being
        steered.
    turn : float
        Angle one control step turns at |w| = 1, rad (``w_max × control_dt``).

    Returns
    -------
    ndarray, shape (N, 2)
        ``(w1, w2)``: along the perpendicular part of ``local``, of size angle / turn, scaled
        down together (not clipped component by component) so the larger is at most 1. Zeros
        when ``turn <= 0`` (a robot that cannot steer).
    """
    if turn <= 0:
        return np.zeros((len(local), 2))
    perp = np.linalg.norm(local[:, 1:], axis=1)
    angle = np.arctan2(perp, local[:, 0])  # turn still needed, rad
    w = local[:, 1:] / np.maximum(perp, 1e-12)[:, None] * (angle / turn)[:, None]
    # Saturate along the same direction rather than clipping each component apart.
    return w / np.maximum(1.0, np.abs(w).max(axis=1))[:, None]
