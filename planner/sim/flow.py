"""Background flow u(r) (SPEC §1).

- ``none``: u = 0.
- ``uniform``: a constant vector (the authors' only kind [impl]).
- ``poiseuille``: ``u = U (1 - (d / R_c)²) t̂``, d the distance to the axis in the z-slice, R_c
  the local section radius and t̂ the unit tangent of the axis; U is the centreline speed.

Speeds are in a/τ.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.config import FlowSpec
from planner.geometry.kernels import section

FLOW_NONE, FLOW_UNIFORM, FLOW_POISEUILLE = 0, 1, 2
_CODES = {"none": FLOW_NONE, "uniform": FLOW_UNIFORM, "poiseuille": FLOW_POISEUILLE}


def flow_params(spec: FlowSpec) -> np.ndarray:
    """The flow as the array the kernels take: [kind, ux, uy, uz, U]."""
    return np.array([_CODES[spec.kind], *spec.velocity, spec.max_speed], dtype=np.float64)


@njit(cache=True, inline="always")
def flow_at(fp, vp, x, y, z):
    """Flow velocity (ux, uy, uz) at one point."""
    kind = int(fp[0])
    if kind == FLOW_UNIFORM:
        return fp[1], fp[2], fp[3]
    if kind == FLOW_POISEUILLE:
        yc, radius = section(vp, z)
        dy = y - yc
        shape = 1.0 - (x * x + dy * dy) / (radius * radius)
        if shape <= 0.0:
            return 0.0, 0.0, 0.0
        # Axis (0, r1 cos(k1 z), z) has tangent (0, -r1 k1 sin(k1 z), 1); straight: (0, 0, 1).
        ty = -vp[6] * vp[3] * math.sin(vp[3] * z) if int(vp[0]) == 2 else 0.0
        scale = fp[4] * shape / math.sqrt(1.0 + ty * ty)
        return 0.0, ty * scale, scale
    return 0.0, 0.0, 0.0


@njit(cache=True)
def flow_points(fp, vp, points):
    """Flow velocity at many points, (P, 3) -> (P, 3)."""
    out = np.empty_like(points)
    for i in range(points.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = flow_at(fp, vp, points[i, 0], points[i, 1], points[i, 2])
    return out
