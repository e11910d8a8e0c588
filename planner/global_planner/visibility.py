"""Certified segment visibility against the real geometry (vessel wall, ends and cells).

A lattice path is built from feasible *nodes*; nothing checks the straight pieces between them,
and a shortcut found by sampling a segment every few tenths of an a can still clip a cell's
sharp rim between two samples — string pulling pushes every shortcut right up to that limit,
so such clips are the rule, not the exception. Instead of fixed sampling we use a *clearance
bound* ``F(p)`` (in a) with two properties:

* ``F(p) >= 0`` exactly when a robot centre may sit at ``p`` (docs/method.md §2), and
* ``F(p)`` never exceeds the distance from ``p`` to the infeasible set,

so a segment is clear when it is *sphere-traced*: from a point with bound ``F`` the next
``F - margin`` a of the segment cannot come closer than ``margin`` to the infeasible set (the
true distance is 1-Lipschitz even where the bound, assembled bin by bin, is not). Near a
boundary the steps shrink; they never go below ``eta`` (default 1e-4 a), which is therefore the
largest possible intrusion. The bound is built from

* the wall: for networks and meshes ``(depth - 1) / L_wall`` with ``depth`` the signed clearance
  of :func:`planner.geometry.kernels.vessel_depth` (``L_wall`` 1 for a network, 1.8 for a
  mesh's trilinear field); otherwise ``(R_c(z) - 1 - d) / L_wall`` with ``L_wall = sqrt(1 + (r1 k1 + r0 k2)^2)`` the
  Lipschitz constant of ``R_c(z) - d`` for the curved vessel (1 for a cylinder), and the ends
  ``z - 1`` and ``L - 1 - z``;
* each cell: ``max(rho - 4s - 1, |h| - 0.5s - 0.2 rho - 1) / 1.2`` (the collision test of
  docs/method.md §2 written as one 1.2-Lipschitz function, negative inside, so divided by 1.2
  it bounds the distance; the shape constants are those of :mod:`planner.geometry.rbc`) or
  the distance to the cell's inflated bounding sphere, whichever is larger;
* ``cap`` (default 4 a): cells are indexed in a private bin grid in which every cell is
  registered wherever it comes within ``cap`` of a bin, so one bin lookup suffices.

A trace along a wall at (near) zero clearance would creep at ``eta`` the whole way (10⁴ steps
per a). Where both ends of a segment lie in one convex piece of the vessel (a straight vessel;
one segment of a network), the wall is certified for the whole chord from the ends' depths
(:func:`convex_wall_clear`), and only the cells are traced.

All lengths are in a (robot radius).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numba.extending import overload

from planner.geometry import kernels
from planner.geometry.kernels import CellBins, VesselParams
from planner.geometry.network_kernels import deepest_segment, segment_inside
from planner.geometry.rbc import (
    COLLISION_LIPSCHITZ,
    HALF_THICKNESS_PER_SCALE,
    RADIUS_PER_SCALE,
    ROBOT_CLEARANCE,
    THICKNESS_SLOPE,
)
from planner.geometry.spatial import CellGrid

#: Largest intrusion tolerated at the end of a shrinking trace step, a.
ETA = 1e-4
#: Evaluations after which a segment counts as not visible (a trace along a boundary).
MAX_STEPS = 200_000
#: Smallest trace step for guide margins, a: the guide's margin is a preference, so a 0.01 a
#: shortfall is harmless and the traces along it are 100× cheaper.
GUIDE_ETA = 1e-2
#: Clearance bounds are capped here, a; margins must stay below it.
DEFAULT_CAP = 4.0


_CLEARANCE_STRUCTS = kernels.family_structs(
    "ClearanceArrays", __name__,
    """What the clearance kernels read (:func:`clearance_args`): the vessel family's fields
    (:data:`~planner.geometry.kernels.VESSEL_FAMILIES`), ``wall_lipschitz`` (see
    :func:`wall_lipschitz`), the bound's ``cap`` (a), the M cells (``centers`` (M, 3) a, unit
    ``axes`` (M, 3), ``scales`` (M,) a, ``bound_radius`` (M,): radius of each inflated bounding
    sphere, a), then the :class:`~planner.geometry.kernels.CellBins` fields of a grid in which
    each cell is registered wherever it comes within ``cap`` of a bin.""",
    ("wall_lipschitz", float),
    ("cap", float),
    ("centers", np.ndarray),
    ("axes", np.ndarray),
    ("scales", np.ndarray),
    ("bound_radius", np.ndarray),
    CellBins,
)
ClearanceArrays = _CLEARANCE_STRUCTS[VesselParams]
NetworkClearanceArrays = _CLEARANCE_STRUCTS[kernels.NetworkVesselParams]
MeshClearanceArrays = _CLEARANCE_STRUCTS[kernels.MeshVesselParams]
FineMeshClearanceArrays = _CLEARANCE_STRUCTS[kernels.FineMeshVesselParams]


#: Lipschitz bound of a mesh vessel's trilinear clearance field: √3 for the interpolant of a
#: 1-Lipschitz function on a cubic grid, with room for the field's sampling error.
MESH_FIELD_LIPSCHITZ = 1.8


def wall_lipschitz(vessel) -> float:
    """Lipschitz constant of the wall term: ``R_c(z) - d(x, y, z)`` for a curved vessel, the
    network depth (1: a max of mins of distances), the mesh clearance field
    (:data:`MESH_FIELD_LIPSCHITZ`); 1 for straight and free."""
    if vessel.is_mesh:  # a mesh or a volume: both are tested through the clearance field
        return MESH_FIELD_LIPSCHITZ
    return vessel.section_lipschitz()


def clearance_args(world, cap: float = DEFAULT_CAP) -> ClearanceArrays:
    """The structure the clearance kernels take, built once per world.

    Parameters
    ----------
    world : World
    cap : float
        Bound at which cell distances are capped, a.
    """
    cells = world.cells
    grid = CellGrid.build(cells, margin=cap)  # a cell matters to every bin within ``cap``
    return kernels.build_struct(
        _CLEARANCE_STRUCTS, world.vessel.kernel_params(),
        wall_lipschitz=wall_lipschitz(world.vessel),
        cap=float(cap),
        centers=np.ascontiguousarray(cells.centers, dtype=np.float64),
        axes=np.ascontiguousarray(cells.axes, dtype=np.float64),
        scales=np.ascontiguousarray(cells.scales, dtype=np.float64),
        bound_radius=np.ascontiguousarray(grid.bound_radius, dtype=np.float64),
        **grid.kernel_bins()._asdict(),
    )


@njit(cache=True, inline="always")
def cells_bound(c, x, y, z, best):
    """``min(best, lower bound on the distance from (x, y, z) to every cell's infeasible
    shell)``, a; < 0 inside a cell's shell. The cell part of :func:`clearance_bound`."""
    centers, axes, scales, bound = c.centers, c.axes, c.scales, c.bound_radius
    if scales.shape[0] == 0:
        return best
    b = kernels.bin_of(c, x, y, z)
    if b < 0:
        return best  # no cell comes within ``cap`` of this point
    start, items = c.bin_start, c.bin_items
    for q in range(start[b], start[b + 1]):
        cc = items[q]
        rx = x - centers[cc, 0]
        ry = y - centers[cc, 1]
        rz = z - centers[cc, 2]
        d2 = rx * rx + ry * ry + rz * rz
        sphere = math.sqrt(d2) - bound[cc]
        if sphere >= best:
            continue
        h = rx * axes[cc, 0] + ry * axes[cc, 1] + rz * axes[cc, 2]
        rho = math.sqrt(max(d2 - h * h, 0.0))
        s = scales[cc]
        f = max(rho - RADIUS_PER_SCALE * s - ROBOT_CLEARANCE,
                abs(h) - HALF_THICKNESS_PER_SCALE * s - THICKNESS_SLOPE * rho
                - ROBOT_CLEARANCE) / COLLISION_LIPSCHITZ
        lb = max(f, sphere)
        if lb < best:
            best = lb
    return best


@njit(cache=True)  # called, not inlined: see planner.geometry.kernels.feasible
def clearance_bound(c, x, y, z):
    """Lower bound on the distance from (x, y, z) to the infeasible set, a; < 0 when infeasible."""
    best = c.cap
    if c.kind == kernels.KIND_NETWORK or c.kind == kernels.KIND_MESH:
        best = min(best, (kernels.vessel_depth(c, x, y, z) - ROBOT_CLEARANCE) / c.wall_lipschitz)
    elif c.kind != kernels.KIND_FREE:
        ends = min(z - ROBOT_CLEARANCE, c.length - ROBOT_CLEARANCE - z)
        yc, radius = kernels.section(c, z)
        dy = y - yc
        wall = (radius - ROBOT_CLEARANCE - math.sqrt(x * x + dy * dy)) / c.wall_lipschitz
        best = min(best, ends, wall)
    return cells_bound(c, x, y, z, best)


def convex_wall_clear(c, a, b, clearance):
    """Whether the wall and ends keep at least ``clearance`` (a, from the robot's centre) from
    every point of the segment a→b, certified from its two ends alone; False when the ends do
    not share a convex piece of the vessel (which says nothing about the segment).

    A straight vessel (a cylinder cut by its end planes) and each segment of a network (a
    round cone cut at its open ends) are convex, and so is the part of one that lies at least
    ``clearance`` deep: a chord between two of its points stays in it. That certifies the
    wall over the whole chord at once, so a trace need not creep along a wall it runs beside
    (the lattice nodes of a cylinder of integer radius lie on the feasible boundary, and a
    trace along them otherwise takes 10⁴ steps per a). The ends are tested as
    :func:`planner.geometry.kernels.feasible` tests points, to the bit. Curved vessels and
    meshes have no such pieces (False); free space has no wall (True). Compiled code only
    (the implementation is chosen per vessel family).
    """
    raise TypeError("convex_wall_clear runs in compiled code")


@overload(convex_wall_clear, inline="always")
def _convex_wall_clear_family(c, a, b, clearance):
    family = kernels.struct_family(c)
    if family == "network":
        def network(c, a, b, clearance):
            # The deepest segment of either end is the piece most likely to hold both.
            ea = deepest_segment(c, a[0], a[1], a[2])[0]
            if ea >= 0 and segment_inside(c, ea, a[0], a[1], a[2], clearance) and \
                    segment_inside(c, ea, b[0], b[1], b[2], clearance):
                return True
            eb = deepest_segment(c, b[0], b[1], b[2])[0]
            return eb >= 0 and eb != ea and \
                segment_inside(c, eb, a[0], a[1], a[2], clearance) and \
                segment_inside(c, eb, b[0], b[1], b[2], clearance)
        return network
    if family == "mesh":
        def mesh(c, a, b, clearance):
            return False
        return mesh

    def axis(c, a, b, clearance):
        if c.kind == kernels.KIND_FREE:
            return True
        if c.kind != kernels.KIND_STRAIGHT:
            return False  # a curved vessel's lumen is not convex
        return kernels.inside_vessel(c, a[0], a[1], a[2], clearance) and \
            kernels.inside_vessel(c, b[0], b[1], b[2], clearance)
    return axis


@njit(cache=True)
def segment_trace(w, c, a, b, margin, slope, eta, max_steps):
    """:func:`segment_clear` that also says what it cost: the number of bound evaluations the
    trace took, positive when the segment is clear, negative (or 0) when it is not.

    Callers that must bound their work (the smoothing's pattern search) count these."""
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    fa = clearance_bound(c, a[0], a[1], a[2])
    fb = clearance_bound(c, b[0], b[1], b[2])
    if fa < 0.0 or fb < 0.0:
        return 0
    # Where the wall is certified for the whole chord, only the cells are traced.
    wall_done = convex_wall_clear(c, a, b, ROBOT_CLEARANCE + margin)
    t = 0.0
    for n in range(1, max_steps + 1):
        if t >= length:
            t = length
        u = t / length if length > 0.0 else 0.0
        x, y, z = a[0] + dx * u, a[1] + dy * u, a[2] + dz * u
        if wall_done:
            # The wall is certified: the exact test of the cells is all that is left.
            f = cells_bound(c, x, y, z, c.cap)
            if f < 0.0 or kernels.in_cells(w, x, y, z, True):
                return -n
        else:
            f = clearance_bound(c, x, y, z)
            if f < 0.0 or not kernels.feasible(w, x, y, z):
                return -n
        if margin > 0.0:
            need = min(margin, fa + slope * t, fb + slope * (length - t))
            if f < need:
                return -n
            # The requirement grows by at most ``slope`` per a, F falls by at most 1 per a.
            step = (f - need) / (1.0 + slope)
        else:
            step = f
        if t >= length:
            return n
        if step < eta:
            # Below the margin tolerance: creep, but never farther than keeps F >= 0 (up to
            # the feasibility tolerance ETA).
            step = min(eta, max(f, ETA))
        t += step
    return -max_steps


@njit(cache=True)
def segment_clear(w, c, a, b, margin, slope, eta, max_steps):
    """Whether segment a→b is feasible and keeps a clearance bound of ``margin`` (a).

    ``margin = 0`` asks for feasibility only. A positive margin is required in full away from
    the ends and ramps down to the ends' own clearance bounds at ``slope`` a per a, so a
    segment may leave a low-clearance point as long as it gains clearance at that rate:
    ``required(t) = min(margin, F(a) + slope t, F(b) + slope (L - t))``. ``eta`` (a) is the
    shortfall tolerated on the margin; feasibility itself is always traced to :data:`ETA`.
    Both ends must be feasible. A trace that has not reached ``b`` after ``max_steps``
    evaluations counts as not clear.
    """
    return segment_trace(w, c, a, b, margin, slope, eta, max_steps) > 0


@njit(cache=True, parallel=True)
def clearance_points(c, points):
    """Clearance bound of many points. points (P, 3) -> float64 (P,), a."""
    out = np.empty(points.shape[0])
    for p in prange(points.shape[0]):
        out[p] = clearance_bound(c, points[p, 0], points[p, 1], points[p, 2])
    return out


@njit(cache=True)
def clearance_points_serial(c, points):
    """Plain-loop twin of :func:`clearance_points`, for a few points."""
    out = np.empty(points.shape[0])
    for p in range(points.shape[0]):
        out[p] = clearance_bound(c, points[p, 0], points[p, 1], points[p, 2])
    return out


@njit(cache=True, parallel=True)
def clearance_nodes(c, lo, spacing, shape, flat):
    """Clearance bound at lattice nodes given by flat (C-order) grid indices, a, float32."""
    out = np.empty(flat.shape[0], dtype=np.float32)
    syz = shape[1] * shape[2]
    for n in prange(flat.shape[0]):
        g = flat[n]
        i = g // syz
        j = (g // shape[2]) % shape[1]
        k = g % shape[2]
        out[n] = clearance_bound(c, lo[0] + spacing * i, lo[1] + spacing * j,
                                 lo[2] + spacing * k)
    return out


class Visibility:
    """Visibility and clearance queries against one world.

    Parameters
    ----------
    world : World
    cap : float
        Cap of the clearance bound, a (margins must stay below it).
    eta : float
        Smallest trace step, a: the largest intrusion a visible segment can make.
    """

    def __init__(self, world, cap: float = DEFAULT_CAP, eta: float = ETA):
        self.world = world
        self.cap = float(cap)
        self.eta = float(eta)
        self.wargs = world.kernel_args()
        self.cargs = clearance_args(world, cap)

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Clearance bound beyond the robot's 1 a, a; (..., 3) -> (...); < 0 if infeasible."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        out = kernels.map_points(clearance_points, clearance_points_serial, len(pts),
                                 self.cargs, pts)
        return out.reshape(np.shape(points)[:-1])

    def feasible(self, points: np.ndarray) -> np.ndarray:
        """Whether robot centres are feasible (``World.feasible``); (..., 3) -> (...)."""
        return self.world.feasible(points)

    def visible(self, a, b, margin: float = 0.0, slope: float = 0.25) -> bool:
        """Whether the segment a→b (each (3,), a) is feasible and keeps clearance bound
        ``margin`` a, ramped down to its ends' clearance at ``slope`` (see
        :func:`segment_clear`)."""
        return bool(segment_clear(self.wargs, self.cargs, np.asarray(a, dtype=np.float64),
                                  np.asarray(b, dtype=np.float64), float(margin), float(slope),
                                  self.eta, MAX_STEPS))
