"""Steering arithmetic of the local layer (docs/method.md §7, §8).

- :func:`effective_direction`: the direction and speed of ``v_sp p + u`` (the flow mapping of
  SI 3.5), which every controller steers instead of p;
- :func:`speed_ratio`: the SI 3.5 speed-ratio mapping of a policy's actions;
- :func:`turn_toward`: greedy's step, the action that turns the direction of motion the whole
  way toward a desired direction in one control step, saturated on the unit disk (the one
  saturation of the local layer: it does not depend on the frame's roll about p);
- :func:`crab_heading` and :func:`turn_to_heading`: how the classical laws steer in flow —
  the heading p whose motion ``v_sp p + u`` points where the law wants to go, then the
  deadbeat turn of p itself toward it.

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


def speed_ratio(v_f: np.ndarray, v_star: float, w_star: float, w_max: float) -> np.ndarray:
    """SI 3.5's factor ``w*_max v_f / (v* w_max)`` that carries a policy's action to another
    robot and flow (the same curvature at speed ``v_f``), shape (N,).

    Parameters
    ----------
    v_f : ndarray, shape (N,)
        Effective speeds, a/τ.
    v_star, w_star : float
        Speed (a/τ) and largest turn rate (rad/τ) the policy was trained for.
    w_max : float
        This robot's largest turn rate, rad/τ.
    """
    return w_star * np.asarray(v_f, dtype=np.float64) / (v_star * w_max)


def limit_disk(w: np.ndarray) -> np.ndarray:
    """Actions (N, 2) scaled along their own direction to length at most 1."""
    return w / np.maximum(1.0, np.linalg.norm(w, axis=1))[:, None]


def saturate(w: np.ndarray, square: bool) -> np.ndarray:
    """The one limit of an action (N, 2) that is flown, in training as in flight:
    each component to [-1, 1] (``square``: the SI's plain actor, whose tanh outputs fill the
    square) or :func:`limit_disk` (every stage-composed turn, which does not depend on the
    frame's roll)."""
    w = np.asarray(w, dtype=np.float64)
    return np.clip(w, -1.0, 1.0) if square else limit_disk(w)


def turn_toward(local: np.ndarray, turn: float) -> np.ndarray:
    """Actions that turn toward ``local`` directions, the whole angle in one step if they can.

    Parameters
    ----------
    local : ndarray, shape (N, 3)
        Desired directions (any length) in the frame (p, e1, e2) of the direction being
        steered.
    turn : float
        Angle one control step turns at |w| = 1, rad (``w_max × control_dt``).

    Returns
    -------
    ndarray, shape (N, 2)
        ``(w1, w2)``: along the perpendicular part of ``local``, of size
        ``min(1, angle / turn)``. Zeros when ``turn <= 0`` (a robot that cannot steer).
    """
    local = np.asarray(local, dtype=np.float64).reshape(-1, 3)
    if turn <= 0:
        return np.zeros((len(local), 2))
    perp = np.linalg.norm(local[:, 1:], axis=1)
    angle = np.arctan2(perp, local[:, 0])  # turn still needed, rad
    size = np.minimum(1.0, angle / turn)
    return local[:, 1:] / np.maximum(perp, 1e-12)[:, None] * size[:, None]


def crab_heading(directions: np.ndarray, flow: np.ndarray, v_sp: float) -> np.ndarray:
    """The heading p (N, 3) whose motion ``v_sp p + u`` points along ``directions``.

    Where ``|u| < v_sp``: ``p = (λ d − u) / v_sp`` with
    ``λ = d·u + sqrt((d·u)² − |u|² + v_sp²)`` (the crab angle: the positive root of
    ``|λ d − u| = v_sp``). Where the flow is as fast as the robot or faster, no heading makes
    the motion point along d, and ``p = d`` gives the most progress along d,
    ``d·(v_sp p + u)``. Without flow ``p = d``.

    Steering p toward ``d`` directly while measuring the turn in the frame of ``v_sp p + u``
    over-turns by up to ``v_sp / (v_sp − |u|)`` and weaves (docs/method.md §7).

    Parameters
    ----------
    directions : ndarray, shape (N, 3)
        Where the motion should point (any non-zero length).
    flow : ndarray, shape (N, 3)
        The flow the controller knows at each robot, a/τ.
    v_sp : float
        Propulsion speed, a/τ.
    """
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    u = np.asarray(flow, dtype=np.float64).reshape(-1, 3)
    if v_sp <= 0:
        return d
    du = (d * u).sum(axis=1)
    uu = (u * u).sum(axis=1)
    slower = uu < v_sp * v_sp
    lam = du + np.sqrt(np.maximum(du * du - uu + v_sp * v_sp, 0.0))
    p = (lam[:, None] * d - u) / v_sp
    p /= np.maximum(np.linalg.norm(p, axis=1, keepdims=True), 1e-12)
    return np.where(slower[:, None], p, d)


def turn_to_heading(orientations: np.ndarray, headings: np.ndarray, turn: float) -> np.ndarray:
    """World-frame turn vectors (N, 3), ⊥ p and of length ≤ 1, that turn p toward
    ``headings`` the whole angle in one control step if they can (:func:`turn_toward` in
    p's own frame, which needs no frame: along the part of the heading ⊥ p, of size
    ``min(1, angle / turn)``).

    Parameters
    ----------
    orientations : ndarray, shape (N, 3)
        Unit headings p now.
    headings : ndarray, shape (N, 3)
        Unit headings wanted.
    turn : float
        Angle one control step turns at |w| = 1, rad.
    """
    p = np.asarray(orientations, dtype=np.float64).reshape(-1, 3)
    h = np.asarray(headings, dtype=np.float64).reshape(-1, 3)
    if turn <= 0:
        return np.zeros_like(p)
    along = (h * p).sum(axis=1)
    perp = h - along[:, None] * p
    size = np.linalg.norm(perp, axis=1)
    angle = np.arctan2(size, along)
    scale = np.minimum(1.0, angle / turn) / np.maximum(size, 1e-12)
    return perp * scale[:, None]
