"""Poiseuille flow in a vessel network (docs/method.md §2, flow in networks).

The steady Hagen–Poiseuille flow of the segment graph: a segment of mean radius r̄ and length
L conducts ∝ r̄⁴ / L; the flow is fed at the first open end (node order) with ``max_speed`` on
its centreline and leaves through every other open end, all at one common pressure; flux is
conserved at every junction. The split is solved once per vessel
(:func:`planner.geometry.network` builds ``seg_flux``, each segment's flux relative to the
inlet's, signed along its axis i → j).

Inside segment e the profile is parabolic about its axis, with the local section radius R(h)
of its round cone::

    u = U_e(h) (1 − ρ² / R(h)²) û_e,      U_e(h) = max_speed · flux_e · R_in² / R(h)²

so the flux through every section, π R² U / 2, is the segment's. A point belongs to the
segment it lies deepest in (:func:`~planner.geometry.network_kernels.deepest_segment`): at a junction
the field switches between the segments' profiles (discontinuous there, as any per-segment
model is); outside the lumen it is zero. A network of one edge gives the straight vessel's
Poiseuille flow, bit for bit.

Speeds in a/τ, lengths in a.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.geometry.network_kernels import (deepest_segment, segment_coords,
                                              segment_section_radius)


@njit(cache=True, inline="always")
def network_poiseuille(max_speed, vessel, x, y, z):
    """Flow velocity (ux, uy, uz) at one point of a network vessel, a/τ; ``vessel`` is any
    struct with the :class:`~planner.geometry.kernels.SegmentArrays` fields."""
    e, depth = deepest_segment(vessel, x, y, z)
    if e < 0:
        return 0.0, 0.0, 0.0
    return segment_velocity(max_speed, vessel, e, x, y, z)


@njit(cache=True, inline="always")
def segment_velocity(max_speed, vessel, e, x, y, z):
    """The velocity (ux, uy, uz), a/τ, that segment ``e``'s own parabolic profile gives at
    (x, y, z), whichever segment the point lies deepest in; zero beyond its wall."""
    h, rho2 = segment_coords(vessel, e, x, y, z)
    radius = segment_section_radius(vessel, e, h)
    r2 = radius * radius
    if r2 <= 0.0:
        return 0.0, 0.0, 0.0
    shape = 1.0 - rho2 / r2
    if shape <= 0.0:
        return 0.0, 0.0, 0.0
    speed = max_speed * vessel.seg_flux[e] * (vessel.inlet_r2 / r2) * shape
    return speed * vessel.seg_u[e, 0], speed * vessel.seg_u[e, 1], speed * vessel.seg_u[e, 2]


def segment_fluxes(vessel, max_speed: float) -> np.ndarray:
    """Volume flux of every segment, a³/τ, signed along its axis i → j, shape (E,): π R² U / 2
    of the inlet times each segment's share."""
    f = vessel.network.fields
    return 0.5 * math.pi * f.inlet_r2 * max_speed * f.seg_flux


def centreline_speeds(vessel, max_speed: float, h: np.ndarray | None = None) -> np.ndarray:
    """Centreline speed of every segment, a/τ, signed along its axis i → j, shape (E,):
    at the section ``h`` (E,) a along each axis (default: the middle of each segment)."""
    geometry = vessel.network
    f = geometry.fields
    e = np.arange(len(geometry))
    h = 0.5 * f.seg_len if h is None else np.asarray(h, dtype=float)
    radius = geometry.section_radius(e, h)
    return max_speed * f.seg_flux * (f.inlet_r2 / (radius * radius))
