"""Background flow u(r) (docs/method.md §1).

- ``none``: u = 0.
- ``uniform``: a constant vector (the authors' only kind [impl]).
- ``poiseuille``: ``u = U (1 - (d / R_c)²) t̂``, d the distance to the axis in the z-slice, R_c
  the local section radius and t̂ the unit tangent of the axis; U is the centreline speed. In
  a network, the Hagen–Poiseuille flow of its segment graph (:mod:`planner.sim.network_flow`);
  in a volume, that of its centreline graph, sampled on a grid (:mod:`planner.sim.volume_flow`);
  a mesh has no axis, so the scene reader refuses Poiseuille flow there.
- ``pulsatile`` (any kind): the speeds times ``1 + A sin(2π t / T)``, quasi-steady
  (:func:`scaled_flow`); each control step flies the pulse's mean over that step.

Speeds are in a/τ.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.extending import overload

from planner.config import FLOW_KINDS, FlowKind, FlowSpec, VesselKind
from planner.geometry.clearance_grid import lerp_cell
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


class GridFlowParams(NamedTuple):
    """A Poiseuille flow sampled on a grid (a volume vessel's, :mod:`planner.sim.volume_flow`):
    the :class:`FlowParams` fields, then the velocity per unit ``max_speed`` at the nodes
    ``grid_lo + (i, j, k) / grid_inv_h``. Its own numba type, so only a run that uses it
    compiles it."""

    kind: int
    ux: float
    uy: float
    uz: float
    max_speed: float
    grid_lo: np.ndarray  # (3,) float64, a
    grid_inv_h: float  # 1/a
    grid_dims: np.ndarray  # (3,) int64
    grid_values: np.ndarray  # (nx, ny, nz, 3) float32


#: Flow grids of the volume vessels met so far, by surface hash (built once per process).
_GRIDS: dict = {}


def flow_grid(vessel):
    """The :class:`~planner.sim.volume_flow.FlowGrid` of a volume vessel (built once)."""
    from planner.sim.volume_flow import volume_flow_grid

    key = (vessel.mesh.sha256, float(vessel.spec.scale))  # an edited file is a new surface
    grid = _GRIDS.pop(key, None)
    if grid is None:
        grid = volume_flow_grid(vessel)
    _GRIDS[key] = grid  # last used, last out
    while len(_GRIDS) > 4:
        _GRIDS.pop(next(iter(_GRIDS)))
    return grid


def flow_params(spec: FlowSpec, vessel):
    """The flow as the kernels read it in ``vessel`` (a :class:`~planner.geometry.vessel.Vessel`:
    required, so that no caller can forget a volume's Poiseuille flow): a :class:`FlowParams`,
    or for Poiseuille flow in a volume a :class:`GridFlowParams`."""
    ux, uy, uz = (float(u) for u in spec.velocity)
    base = FlowParams(FLOW_CODES[spec.kind], ux, uy, uz, float(spec.max_speed))
    if spec.kind != FlowKind.POISEUILLE or vessel.kind != VesselKind.VOLUME:
        return base
    grid = flow_grid(vessel)
    return GridFlowParams(*base, grid_lo=np.ascontiguousarray(grid.lo, dtype=np.float64),
                          grid_inv_h=float(1.0 / grid.spacing),
                          grid_dims=np.asarray(grid.values.shape[:3], dtype=np.int64),
                          grid_values=np.ascontiguousarray(grid.values, dtype=np.float32))


def scaled_flow(fp, factor: float):
    """``fp`` (a :class:`FlowParams` or :class:`GridFlowParams`) with every speed times
    ``factor``: a pulsatile flow at one moment (quasi-steady, the profile unchanged). The same
    numba type, so nothing compiles again."""
    if factor == 1.0:
        return fp
    f = float(factor)
    return fp._replace(ux=fp.ux * f, uy=fp.uy * f, uz=fp.uz * f, max_speed=fp.max_speed * f)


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
def grid_velocity(flow, x, y, z):
    """A :class:`GridFlowParams`' velocity per unit ``max_speed`` at (x, y, z), trilinear;
    zero off the grid."""
    f = (x - flow.grid_lo[0]) * flow.grid_inv_h
    g = (y - flow.grid_lo[1]) * flow.grid_inv_h
    h = (z - flow.grid_lo[2]) * flow.grid_inv_h
    d = flow.grid_dims
    if not (f >= 0.0 and g >= 0.0 and h >= 0.0 and f <= d[0] - 1 and g <= d[1] - 1
            and h <= d[2] - 1):
        return 0.0, 0.0, 0.0
    i, j, k = min(int(f), d[0] - 2), min(int(g), d[1] - 2), min(int(h), d[2] - 2)
    tx, ty, tz = f - i, g - j, h - k
    v = flow.grid_values
    return (_lerp3(v, i, j, k, 0, tx, ty, tz), _lerp3(v, i, j, k, 1, tx, ty, tz),
            _lerp3(v, i, j, k, 2, tx, ty, tz))


@njit(cache=True, inline="always")
def _lerp3(v, i, j, k, c, tx, ty, tz):
    """Component c of the (nx, ny, nz, 3) grid v interpolated in the cell (i, j, k)."""
    return lerp_cell(v[i, j, k, c], v[i, j, k + 1, c], v[i, j + 1, k, c],
                     v[i, j + 1, k + 1, c], v[i + 1, j, k, c], v[i + 1, j, k + 1, c],
                     v[i + 1, j + 1, k, c], v[i + 1, j + 1, k + 1, c], tx, ty, tz)


def flow_at(flow, vessel, x, y, z):
    """Flow velocity (ux, uy, uz) at one point, a/τ; ``vessel`` is any struct with a vessel
    family's fields (a ``WorldArrays``), ``flow`` a :class:`FlowParams` or
    :class:`GridFlowParams`. Compiled code only."""
    raise TypeError("flow_at runs in compiled code")


@overload(flow_at, inline="always")
def _flow_at_struct(flow, vessel, x, y, z):
    if "grid_values" in getattr(flow, "fields", ()):
        def sampled(flow, vessel, x, y, z):
            ux, uy, uz = grid_velocity(flow, x, y, z)
            return flow.max_speed * ux, flow.max_speed * uy, flow.max_speed * uz
        return sampled

    def params(flow, vessel, x, y, z):
        if flow.kind == FLOW_UNIFORM:
            return flow.ux, flow.uy, flow.uz
        if flow.kind == FLOW_POISEUILLE:
            return poiseuille_at(flow.max_speed, vessel, x, y, z)
        return 0.0, 0.0, 0.0
    return params


@njit(cache=True)
def flow_points(flow, vessel, points):
    """Flow velocity at many points, (P, 3) -> (P, 3), a/τ."""
    out = np.empty_like(points)
    for i in range(points.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = flow_at(flow, vessel, points[i, 0], points[i, 1],
                                                  points[i, 2])
    return out
