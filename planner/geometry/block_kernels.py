"""The compiled acceptance loop of the per-block placement (:mod:`planner.geometry.blocks`).

Random sequential addition is sequential: whether a candidate is kept depends on the cells
kept before it, so the loop over a batch's candidates cannot be vectorised; in Python it cost
~0.3 ms a candidate near others (a dozen numpy calls on ~1 000 template points). Here it runs
compiled, with an early exit at the first point that decides.

The tests are those of :mod:`planner.geometry.placement`: a candidate comes within ``gap`` of
a kept cell when a surface point of either lies strictly inside the other's approximate shape
grown by ``gap`` (:func:`planner.geometry.rbc.inside_shape`); pairs farther apart than their
bounding spheres plus ``gap`` are never tested, and a pair whose centre lies within
``0.5 s + gap`` of the other's shape (a cell holds the ball of half its central thickness) is
rejected without the point tests. Lengths in a.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.geometry.rbc import (HALF_THICKNESS_PER_SCALE, RADIUS_PER_SCALE, SHAPE_VOLUME,
                                  THICKNESS_SLOPE)


@njit(cache=True)
def _inside_grown(px, py, pz, c, n, s, margin):
    """Whether point p lies strictly inside the cell (centre c, unit axis n, scale s) grown
    by ``margin``."""
    rx, ry, rz = px - c[0], py - c[1], pz - c[2]
    h = rx * n[0] + ry * n[1] + rz * n[2]
    rho = math.sqrt(max(rx * rx + ry * ry + rz * rz - h * h, 0.0))
    return (rho < RADIUS_PER_SCALE * s + margin) and \
        (abs(h) < HALF_THICKNESS_PER_SCALE * s + THICKNESS_SLOPE * rho + margin)


@njit(cache=True)
def _points_in(template, c, u, v, n, s, other_c, other_n, other_s, gap):
    """Whether a surface point of cell (c, frame u v n, s) lies in the other cell grown by
    ``gap``."""
    for k in range(template.shape[0]):
        t0, t1, t2 = template[k, 0] * s, template[k, 1] * s, template[k, 2] * s
        px = c[0] + t0 * u[0] + t1 * v[0] + t2 * n[0]
        py = c[1] + t0 * u[1] + t1 * v[1] + t2 * n[1]
        pz = c[2] + t0 * u[2] + t1 * v[2] + t2 * n[2]
        if _inside_grown(px, py, pz, other_c, other_n, other_s, gap):
            return True
    return False


@njit(cache=True)
def accept_candidates(template, cand_c, cand_u, cand_v, cand_n, cand_s, cand_ok, kept_c,
                      kept_u, kept_v, kept_n, kept_s, kept_b, state, target_hi, enough,
                      max_misses, gap):
    """Offer a batch of candidates to a block, in order; kept ones are appended.

    Parameters
    ----------
    template : ndarray, shape (K, 3)
        Surface points of the shape at scale 1 in the cell frame (u, v, n).
    cand_c, cand_u, cand_v, cand_n : ndarray, shape (B, 3)
        Candidate centres (a) and frames.
    cand_s : ndarray, shape (B,)
        Candidate scales.
    cand_ok : ndarray of bool, shape (B,)
        Candidates that passed the tests that do not depend on the kept cells (in the block,
        in the vessel, clear of the keep-clear positions).
    kept_c, kept_u, kept_v, kept_n : ndarray, shape (C, 3)
        The block's kept cells (the first ``state[0]`` rows), appended to in place.
    kept_s, kept_b : ndarray, shape (C,)
        Their scales and bounding radii (a).
    state : ndarray of float64, shape (3,)
        ``[count, placed volume (a³), misses in a row]``, updated in place.
    target_hi, enough : float
        A cell that would take the placed volume past ``target_hi`` is refused; the block is
        full once it reaches ``enough`` (a³).
    max_misses : int
    gap : float
        Least surface gap between two cells, a.
    """
    count = int(state[0])
    placed = state[1]
    misses = int(state[2])
    capacity = kept_s.shape[0]
    for q in range(cand_s.shape[0]):
        if placed >= enough or misses >= max_misses or count >= capacity:
            break
        s = cand_s[q]
        volume = SHAPE_VOLUME * s * s * s
        if not cand_ok[q] or placed + volume > target_hi:
            misses += 1
            continue
        rho_b = RADIUS_PER_SCALE * s
        h_b = HALF_THICKNESS_PER_SCALE * s + THICKNESS_SLOPE * rho_b
        b = math.sqrt(rho_b * rho_b + h_b * h_b)
        c = cand_c[q]
        refused = False
        for j in range(count):
            dx, dy, dz = c[0] - kept_c[j, 0], c[1] - kept_c[j, 1], c[2] - kept_c[j, 2]
            if math.sqrt(dx * dx + dy * dy + dz * dz) >= kept_b[j] + b + gap:
                continue
            if _inside_grown(c[0], c[1], c[2], kept_c[j], kept_n[j], kept_s[j],
                             0.5 * s + gap) or \
                    _inside_grown(kept_c[j, 0], kept_c[j, 1], kept_c[j, 2], c, cand_n[q], s,
                                  0.5 * kept_s[j] + gap):
                refused = True
                break
            if _points_in(template, c, cand_u[q], cand_v[q], cand_n[q], s, kept_c[j],
                          kept_n[j], kept_s[j], gap) or \
                    _points_in(template, kept_c[j], kept_u[j], kept_v[j], kept_n[j],
                               kept_s[j], c, cand_n[q], s, gap):
                refused = True
                break
        if refused:
            misses += 1
            continue
        kept_c[count] = c
        kept_u[count] = cand_u[q]
        kept_v[count] = cand_v[q]
        kept_n[count] = cand_n[q]
        kept_s[count] = s
        kept_b[count] = b
        count += 1
        placed += volume
        misses = 0
    state[0] = count
    state[1] = placed
    state[2] = misses


def empty_kept(capacity: int) -> tuple[np.ndarray, ...]:
    """Arrays for :func:`accept_candidates`' kept cells: c, u, v, n (capacity, 3), s, b."""
    return (np.empty((capacity, 3)), np.empty((capacity, 3)), np.empty((capacity, 3)),
            np.empty((capacity, 3)), np.empty(capacity), np.empty(capacity))
