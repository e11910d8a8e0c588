"""Background flow u(r) (docs/method.md §1).

- ``none``: u = 0.
- ``uniform``: a constant vector (the authors' only kind [impl]).
- ``poiseuille``: ``u = U (1 - (d / R_c)²) t̂``, d the distance to the axis in the z-slice, R_c
  the local section radius and t̂ the unit tangent of the axis; U is the centreline speed. In
  a network, the Hagen–Poiseuille flow of its segment graph (:mod:`planner.sim.network_flow`);
  a mesh has no axis, so the scene reader refuses Poiseuille flow there.

Speeds are in a/τ.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.extending import overload

from planner.config import FLOW_KINDS, FlowKind, FlowSpec
from planner.geometry.kernels import KIND_CURVED, inline_for_branching, section, struct_family
from planner.sim.network_flow import network_poiseuille

#: The kernels' integer code of each flow kind: its position in :data:`FLOW_KINDS`.
FLOW_CODES = {kind: code for code, kind in enumerate(FLOW_KINDS)}
FLOW_NONE = FLOW_CODES[FlowKind.NONE]
FLOW_UNIFORM = FLOW_CODES[FlowKind.UNIFORM]
FLOW_POISEUILLE = FLOW_CODES[FlowKind.POISEUILLE]


class FlowParams(NamedTuple):
    """A flow as the kernels read it: its kind code, the uniform velocity and the Poiseuille
    centreline speed, a/τ (the fields the kind does not use are ignored)."""

    kind: int  # FLOW_NONE, FLOW_UNIFORM or FLOW_POISEUILLE
    ux: float
    uy: float
    uz: float
    max_speed: float


def flow_params(spec: FlowSpec) -> FlowParams:
    """The flow as the kernels read it."""
    ux, uy, uz = (float(u) for u in spec.velocity)
    return FlowParams(FLOW_CODES[spec.kind], ux, uy, uz, float(spec.max_speed))


def poiseuille_at(max_speed, vessel, x, y, z):
    """Poiseuille velocity (ux, uy, uz) at one point, a/τ, for ``max_speed`` on the (inlet's)
    centreline: compiled code only, chosen per vessel family (a network's Hagen–Poiseuille
    split, the z-slice profile of a straight or curved vessel; none in a mesh)."""
    raise TypeError("poiseuille_at runs in compiled code")


@overload(poiseuille_at, inline=inline_for_branching)
def _poiseuille_family(max_speed, vessel, x, y, z):
    family = struct_family(vessel)
    if family == "network":
        def network(max_speed, vessel, x, y, z):
            return network_poiseuille(max_speed, vessel, x, y, z)
        return network
    if family == "mesh":  # refused when the scene is read: no axis is defined in a mesh
        def mesh(max_speed, vessel, x, y, z):
            return 0.0, 0.0, 0.0
        return mesh

    def axis(max_speed, vessel, x, y, z):
        yc, radius = section(vessel, z)
        dy = y - yc
        shape = 1.0 - (x * x + dy * dy) / (radius * radius)
        if shape <= 0.0:
            return 0.0, 0.0, 0.0
        # Axis (0, r1 cos(k1 z), z) has tangent (0, -r1 k1 sin(k1 z), 1); straight: (0, 0, 1).
        if vessel.kind == KIND_CURVED:
            ty = -vessel.r1 * vessel.k1 * math.sin(vessel.k1 * z)
        else:
            ty = 0.0
        scale = max_speed * shape / math.sqrt(1.0 + ty * ty)
        return 0.0, ty * scale, scale
    return axis


@njit(cache=True, inline="always")
def flow_at(flow, vessel, x, y, z):
    """Flow velocity (ux, uy, uz) at one point; ``vessel`` is any struct with a vessel
    family's fields (a ``WorldArrays``)."""
    if flow.kind == FLOW_UNIFORM:
        return flow.ux, flow.uy, flow.uz
    if flow.kind == FLOW_POISEUILLE:
        return poiseuille_at(flow.max_speed, vessel, x, y, z)
    return 0.0, 0.0, 0.0


@njit(cache=True)
def flow_points(flow, vessel, points):
    """Flow velocity at many points, (P, 3) -> (P, 3), a/τ."""
    out = np.empty_like(points)
    for i in range(points.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = flow_at(flow, vessel, points[i, 0], points[i, 1],
                                                  points[i, 2])
    return out
