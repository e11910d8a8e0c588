"""Compiled point tests shared by the simulator, the sensor and the lattice.

These are the hot paths: a control step tests 100 substep positions per robot, a sensor frame
1 331 voxel centres and a lattice millions of grid points. Each test looks only at the cells
registered in the point's bin of a uniform grid (:mod:`planner.geometry.spatial`).

The world reaches every kernel as one :class:`WorldArrays` (see :meth:`World.kernel_args`), a
flat named tuple that numba compiles like a plain one: its fields are read by name at no cost
(calling a kernel from Python costs ~1.5 µs more than with a plain tuple). Networks and meshes
have struct types of their own (:data:`VESSEL_FAMILIES`); the vessel tests that differ between
them are chosen per type when a kernel compiles (``numba.extending.overload``). The
cell shape is that of :mod:`planner.geometry.rbc`, whose constants numba freezes into the
compiled code (so a change to them needs the cache cleared: numba only watches this file).
"""

from __future__ import annotations

import contextlib
import math
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, prange
from numba.extending import overload

from planner.config import VESSEL_KINDS, VesselKind
from planner.geometry.bins import grid_bin
from planner.geometry.clearance_grid import trilinear, two_level_value
from planner.geometry.network_kernels import deepest_segment, inside_network
from planner.geometry.rbc import (
    HALF_THICKNESS_PER_SCALE,
    RADIUS_PER_SCALE,
    RIM_HALF_THICKNESS_PER_SCALE,
    ROBOT_CLEARANCE,
    THICKNESS_SLOPE,
)

#: The kernels' integer code of each vessel kind: its position in :data:`VESSEL_KINDS`.
KIND_CODES = {kind: code for code, kind in enumerate(VESSEL_KINDS)}
KIND_FREE = KIND_CODES[VesselKind.FREE]
KIND_STRAIGHT = KIND_CODES[VesselKind.STRAIGHT]
KIND_CURVED = KIND_CODES[VesselKind.CURVED]
#: Networks and trees (a tree is expanded to a network when its vessel is built).
KIND_NETWORK = KIND_CODES[VesselKind.NETWORK]
KIND_MESH = KIND_CODES[VesselKind.MESH]


class SegmentArrays(NamedTuple):
    """A network vessel's E segments as the kernels read them (:mod:`planner.geometry.network`);
    lengths in a. Each segment is the round cone between the sphere (``seg_a``, ``seg_ra``) and
    the sphere (``seg_b``, ``seg_rb``), cut flat at an open end (``seg_open_a``/``_b``).

    ``seg_u`` is the unit axis a → b, ``seg_len`` its length, ``seg_slope`` = sin θ =
    (r_a − r_b) / length and ``seg_cos`` = cos θ (θ the cone's half-angle); ``seg_flux`` is
    the segment's Hagen–Poiseuille flux relative to the inlet's, signed along ``seg_u``, and
    ``inlet_r2`` the squared radius of the inlet (docs/method.md §2, network flow). The bins
    are a uniform grid in CSR form like :class:`CellBins`: bin b holds the segments
    ``seg_bin_items[seg_bin_start[b]:seg_bin_start[b + 1]]`` that come near it.
    Other kinds carry empty arrays (E = 0).
    """

    seg_a: np.ndarray  # (E, 3) float64
    seg_b: np.ndarray  # (E, 3) float64
    seg_u: np.ndarray  # (E, 3) float64, unit
    seg_len: np.ndarray  # (E,) float64
    seg_ra: np.ndarray  # (E,) float64
    seg_rb: np.ndarray  # (E,) float64
    seg_slope: np.ndarray  # (E,) float64
    seg_cos: np.ndarray  # (E,) float64
    seg_open_a: np.ndarray  # (E,) bool
    seg_open_b: np.ndarray  # (E,) bool
    seg_flux: np.ndarray  # (E,) float64
    inlet_r2: float  # a²
    seg_bin_lo: np.ndarray  # (3,) float64, a
    seg_inv_bin: float  # 1/a
    seg_bin_dims: np.ndarray  # (3,) int64
    seg_bin_start: np.ndarray  # (n_bins + 1,) int64
    seg_bin_items: np.ndarray  # int64 segment indices


class FieldArrays(NamedTuple):
    """A mesh vessel's clearance field (:class:`~planner.geometry.clearance_field.ClearanceField`):
    signed distance to the surface (a, positive inside) at the grid nodes
    ``field_lo + (i, j, k) / field_inv_h`` (a two-level field's coarse grid, whose fine blocks
    are the :class:`FineFieldArrays`)."""

    field_lo: np.ndarray  # (3,) float64, a
    field_inv_h: float  # 1/a
    field_dims: np.ndarray  # (3,) int64
    field_values: np.ndarray  # (nx, ny, nz) float32, a


class FineFieldArrays(NamedTuple):
    """A two-level clearance field's fine blocks near the surface
    (:func:`~planner.geometry.clearance_grid.two_level_value`)."""

    fine_lo: np.ndarray  # (3,) float64, a
    fine_inv_h: float  # 1/a
    fine_index: np.ndarray  # (nbx, nby, nbz) int32, -1: no block
    fine_values: np.ndarray  # (K, 8, 8, 8) float32, a
    fine_reach: float  # a


class CellBins(NamedTuple):
    """A uniform bin grid over cells in CSR form (:class:`~planner.geometry.spatial.CellGrid`).

    Bin (i, j, k) covers ``bin_lo + (i, j, k) / inv_bin`` onward and holds the cells
    ``bin_items[bin_start[b]:bin_start[b + 1]]``, ``b = (i dims[1] + j) dims[2] + k``.
    """

    bin_lo: np.ndarray  # (3,) float64, a
    inv_bin: float  # 1 / bin edge, 1/a
    bin_dims: np.ndarray  # (3,) int64
    bin_start: np.ndarray  # (n_bins + 1,) int64
    bin_items: np.ndarray  # int64 cell indices


def flat_struct(name: str, module: str, doc: str, *parts) -> type:
    """A NamedTuple whose fields are those of ``parts`` in order.

    Each part is a NamedTuple class (all its fields) or a ``(field, type)`` pair. The result is
    flat because numba's parallel loops cannot read a tuple nested in a tuple; the kernels
    then take any such struct that has the fields they read (e.g. :func:`section` only the
    :class:`VesselParams` ones). Build one with ``Struct(**part._asdict(), field=value, ...)``.
    """
    fields: list[tuple[str, type]] = []
    for part in parts:
        fields += list(part.__annotations__.items()) if isinstance(part, type) else [part]
    struct = NamedTuple(name, fields)
    struct.__module__ = module  # numba's cache and pickle find the class by its module
    struct.__doc__ = doc
    return struct


VesselParams = flat_struct(
    "VesselParams", __name__,
    """A free, straight or curved vessel as the kernels read it (:meth:`Vessel.kernel_params`);
    lengths in a. Straight uses ``radius`` and ``length``, curved ``length``, ``k1``, ``k2``,
    ``r0``, ``r1`` and ``r_avg``; free space none.""",
    ("kind", int),  # KIND_FREE, KIND_STRAIGHT or KIND_CURVED (KIND_NETWORK, KIND_MESH below)
    ("radius", float),
    ("length", float),
    ("k1", float),
    ("k2", float),
    ("r0", float),
    ("r1", float),
    ("r_avg", float),
)
NetworkVesselParams = flat_struct(
    "NetworkVesselParams", __name__,
    """A network or tree vessel as the kernels read it: the :class:`VesselParams` fields (kind
    ``KIND_NETWORK``) and the :class:`SegmentArrays`.""",
    VesselParams, SegmentArrays,
)
MeshVesselParams = flat_struct(
    "MeshVesselParams", __name__,
    """A mesh vessel as the kernels read it: the :class:`VesselParams` fields (kind
    ``KIND_MESH``) and the :class:`FieldArrays`.""",
    VesselParams, FieldArrays,
)
FineMeshVesselParams = flat_struct(
    "FineMeshVesselParams", __name__,
    """A mesh or volume vessel with a two-level clearance field: the :class:`MeshVesselParams`
    fields, then the :class:`FineFieldArrays`.""",
    VesselParams, FieldArrays, FineFieldArrays,
)
#: The vessel struct families. Each is its own numba type, so every kernel is compiled once per
#: family (only for the families a run uses) and a straight or curved vessel's kernels hold no
#: network or mesh code: numba copies (increfs) every array of a struct at each inlined call,
#: ~25 ns per array per point, so carrying the network's 13 arrays in every world made every
#: point test ~3× slower (measured: 200 k feasibility tests on data/curved.yaml, 40 ms →
#: 122 ms). For the same reason a two-level field's blocks are a family of their own: in every
#: mesh they cost 150 ns a point test (200 k tests on data/bifurcation-mesh.yaml 58 → 88 ms).
VESSEL_FAMILIES = (VesselParams, NetworkVesselParams, MeshVesselParams, FineMeshVesselParams)


def family_structs(name: str, module: str, doc: str, *parts) -> dict:
    """One :func:`flat_struct` per vessel family: the family's fields, then ``parts``.

    Returns ``{VesselParams: name, NetworkVesselParams: "Network" + name, MeshVesselParams:
    "Mesh" + name, FineMeshVesselParams: "FineMesh" + name}`` (the classes); the caller binds
    each at module level under its name so that numba's cache and pickle find it. Build an
    instance with :func:`build_struct`.
    """
    prefixes = {VesselParams: "", NetworkVesselParams: "Network", MeshVesselParams: "Mesh",
                FineMeshVesselParams: "FineMesh"}
    return {family: flat_struct(prefixes[family] + name, module, doc, family, *parts)
            for family in VESSEL_FAMILIES}


def build_struct(classes: dict, vessel, **fields):
    """The struct of ``classes`` (:func:`family_structs`) for the family of ``vessel`` (a
    vessel params struct), holding its fields and ``fields``."""
    return classes[type(vessel)](**vessel._asdict(), **fields)


def inline_for_branching(expr, caller_info, callee_info) -> bool:
    """numba inline cost model of the per-family overloads below: inline a network's or mesh's
    implementation into its caller (a call boundary there passes every array of the big struct,
    measured 2.6× slower), keep a plain vessel's as a call (LLVM does better with it: 200 k
    feasibility tests 23–29 ms against 45–53 ms inlined)."""
    return struct_family(callee_info.signature.args[0]) != "axis"


def struct_family(struct_type) -> str:
    """``'network'``, ``'mesh'`` or ``'axis'``: the family of a numba struct type (at compile
    time, from its field names)."""
    names = getattr(struct_type, "fields", ())
    if "seg_a" in names:
        return "network"
    if "field_values" in names:
        return "mesh"
    return "axis"


_WORLD_PARTS = (("centers", np.ndarray), ("axes", np.ndarray), ("scales", np.ndarray),
                ("bound_r2", np.ndarray), CellBins)
_WORLD_STRUCTS = family_structs(
    "WorldArrays", __name__,
    """A world as the kernels read it (:meth:`World.kernel_args`): its vessel family's fields,
    then the M cells (``centers`` (M, 3) a, unit ``axes`` (M, 3), ``scales`` (M,) a,
    ``bound_r2`` (M,): squared radius of each inflated bounding sphere, a²), then the
    :class:`CellBins` fields.""",
    *_WORLD_PARTS,
)
WorldArrays = _WORLD_STRUCTS[VesselParams]
NetworkWorldArrays = _WORLD_STRUCTS[NetworkVesselParams]
MeshWorldArrays = _WORLD_STRUCTS[MeshVesselParams]
FineMeshWorldArrays = _WORLD_STRUCTS[FineMeshVesselParams]


def world_arrays(vessel, **cells):
    """The :data:`WorldArrays` of ``vessel``'s family (``vessel`` a vessel params struct),
    with the cell fields ``cells``."""
    return build_struct(_WORLD_STRUCTS, vessel, **cells)


@njit(cache=True, inline="always")
def section(vessel, z):
    """Axis offset y_c(z) and section radius R_c(z) (x_c is always 0); ``vessel`` is any struct
    with the :class:`VesselParams` fields."""
    if vessel.kind == KIND_CURVED:
        return (vessel.r1 * math.cos(vessel.k1 * z),
                vessel.r0 * math.cos(vessel.k2 * z) + vessel.r_avg)
    return 0.0, vessel.radius


# --- network segments: planner.geometry.network_kernels -------------------------------------


# --- mesh clearance field -----------------------------------------------------------------


def field_clearance(vessel, x, y, z):
    """A mesh vessel's clearance at (x, y, z): the interpolated signed distance to its surface,
    a, positive inside (a large negative number outside the field's grid): the one grid's
    :func:`~planner.geometry.clearance_grid.trilinear`, or a two-level field's
    :func:`~planner.geometry.clearance_grid.two_level_value`. Compiled code only."""
    raise TypeError("field_clearance runs in compiled code")


@overload(field_clearance, inline="always")
def _field_clearance_levels(vessel, x, y, z):
    if "fine_index" in getattr(vessel, "fields", ()):
        def two_level(vessel, x, y, z):
            return two_level_value(vessel.field_lo, vessel.field_inv_h, vessel.field_dims,
                                   vessel.field_values, vessel.fine_lo, vessel.fine_inv_h,
                                   vessel.fine_index, vessel.fine_values, vessel.fine_reach,
                                   x, y, z)
        return two_level

    def one_grid(vessel, x, y, z):
        return trilinear(vessel.field_lo, vessel.field_inv_h, vessel.field_dims,
                         vessel.field_values, x, y, z)
    return one_grid


def vessel_depth(vessel, x, y, z):
    """Signed clearance of (x, y, z) from the vessel's wall and ends, a, positive inside:
    network, the deepest segment's depth (1-Lipschitz); mesh, the clearance field; straight
    and curved, the least of the distances to the ends and to the wall in the z-slice; free
    space, +inf. ``inside_vessel(v, x, y, z, c)`` is ``vessel_depth >= c`` (up to rounding).

    Compiled code only (the implementation is chosen per vessel family, see
    :data:`VESSEL_FAMILIES`); :func:`vessel_depth_points` serves Python.
    """
    raise TypeError("vessel_depth runs in compiled code; use vessel_depth_points")


@overload(vessel_depth, inline=inline_for_branching)
def _vessel_depth_family(vessel, x, y, z):
    family = struct_family(vessel)
    if family == "network":
        def network(vessel, x, y, z):
            return deepest_segment(vessel, x, y, z)[1]
        return network
    if family == "mesh":
        def mesh(vessel, x, y, z):
            return field_clearance(vessel, x, y, z)
        return mesh

    def axis(vessel, x, y, z):
        if vessel.kind == KIND_FREE:
            return math.inf
        yc, radius = section(vessel, z)
        dy = y - yc
        return min(z, vessel.length - z, radius - math.sqrt(x * x + dy * dy))
    return axis


@njit(cache=True)
def vessel_depth_points(vessel, points):
    """:func:`vessel_depth` at many points, (P, 3) -> (P,), a."""
    out = np.empty(points.shape[0])
    for p in range(points.shape[0]):
        out[p] = vessel_depth(vessel, points[p, 0], points[p, 1], points[p, 2])
    return out


def inside_vessel(vessel, x, y, z, clearance):
    """True when (x, y, z) is inside the vessel with ``clearance`` from the wall and ends.

    Compiled code only; the implementation is chosen per vessel family.
    """
    raise TypeError("inside_vessel runs in compiled code")


@overload(inside_vessel, inline=inline_for_branching)
def _inside_vessel_family(vessel, x, y, z, clearance):
    family = struct_family(vessel)
    if family == "network":
        def network(vessel, x, y, z, clearance):
            return inside_network(vessel, x, y, z, clearance)
        return network
    if family == "mesh":
        def mesh(vessel, x, y, z, clearance):
            return field_clearance(vessel, x, y, z) >= clearance
        return mesh

    def axis(vessel, x, y, z, clearance):
        if vessel.kind == KIND_FREE:
            return True
        if z < clearance or z > vessel.length - clearance:
            return False
        yc, radius = section(vessel, z)
        limit = radius - clearance
        if limit < 0.0:
            return False
        dy = y - yc
        return x * x + dy * dy <= limit * limit
    return axis


@njit(cache=True, inline="always")
def bin_of(bins, x, y, z):
    """Index of the bin holding (x, y, z), or -1 outside the grid; ``bins`` is any struct with
    the :class:`CellBins` fields."""
    return grid_bin(bins.bin_lo, bins.inv_bin, bins.bin_dims, x, y, z)


@njit(cache=True, inline="always")
def rbc_hit(rx, ry, rz, ax, ay, az, s, bound_r2, inflate):
    """True when the point at (rx, ry, rz) from a cell's centre lies in the cell, a.

    The cell: unit axis (ax, ay, az), scale s (a), squared bounding radius ``bound_r2`` (a²,
    the inflated one: it bounds both shapes). ``inflate`` tests a robot centre (collision:
    the shape grown by ``ROBOT_CLEARANCE``). The one shape test of every caller (:func:`cell_hit`,
    planner.global_planner.replan_kernels), so all agree bit for bit.
    """
    d2 = rx * rx + ry * ry + rz * rz
    if d2 > bound_r2:
        return False
    h = rx * ax + ry * ay + rz * az
    rho2 = max(d2 - h * h, 0.0)
    # Cheap rejects before the square root: too far from the axis or above the rim.
    if inflate:
        r_max = RADIUS_PER_SCALE * s + ROBOT_CLEARANCE
        if rho2 >= r_max * r_max or abs(h) >= (HALF_THICKNESS_PER_SCALE * s
                                               + THICKNESS_SLOPE * r_max + ROBOT_CLEARANCE):
            return False
        return abs(h) < (HALF_THICKNESS_PER_SCALE * s + THICKNESS_SLOPE * math.sqrt(rho2)
                         + ROBOT_CLEARANCE)
    r_max = RADIUS_PER_SCALE * s
    if rho2 > r_max * r_max or abs(h) > RIM_HALF_THICKNESS_PER_SCALE * s:
        return False
    return abs(h) <= HALF_THICKNESS_PER_SCALE * s + THICKNESS_SLOPE * math.sqrt(rho2)


@njit(cache=True, inline="always")
def cell_hit(world, c, x, y, z, inflate):
    """True when (x, y, z) lies in cell c of ``world``; ``inflate`` tests a robot centre
    (collision)."""
    centers, axes = world.centers, world.axes
    return rbc_hit(x - centers[c, 0], y - centers[c, 1], z - centers[c, 2], axes[c, 0],
                   axes[c, 1], axes[c, 2], world.scales[c], world.bound_r2[c], inflate)


@njit(cache=True, inline="always")
def in_cells(world, x, y, z, inflate):
    """True when (x, y, z) lies in a cell; ``inflate`` tests a robot centre (collision)."""
    if world.scales.shape[0] == 0:
        return False
    b = bin_of(world, x, y, z)
    if b < 0:
        return False
    start, items = world.bin_start, world.bin_items
    for q in range(start[b], start[b + 1]):
        if cell_hit(world, items[q], x, y, z, inflate):
            return True
    return False


@njit(cache=True)
def feasible(world, x, y, z):
    """True when a robot centre at (x, y, z) keeps 1 a from the wall, the ends and every cell.

    Called, not inlined: compiled once per world family and linked into every kernel that
    tests points (the sensor, the smoothing, the lattice of a mesh) instead of being typed
    again inside each, for ~15 % more time per test (docs/method.md §10 has the compile
    times). The hottest loops inline :func:`feasible_inline` (the same test): the simulator's
    substeps and the lattice's blocks of plain and network worlds.
    """
    return (inside_vessel(world, x, y, z, ROBOT_CLEARANCE)
            and not in_cells(world, x, y, z, True))


@njit(cache=True, inline="always")
def feasible_inline(world, x, y, z):
    """:func:`feasible`, inlined into its caller: the simulator's substep loop and
    :func:`planner.global_planner.sparse_grid.feasible_blocks`."""
    return (inside_vessel(world, x, y, z, ROBOT_CLEARANCE)
            and not in_cells(world, x, y, z, True))


@njit(cache=True)  # called, not inlined, as feasible is
def feasible_listed(world, x, y, z, listed, n_listed):
    """:func:`feasible`, also testing the cells ``listed[:n_listed]`` one by one: moving cells
    that have left the reach of the bins they were registered in (planner.sim.moving_cells)."""
    if not feasible(world, x, y, z):
        return False
    for q in range(n_listed):
        if cell_hit(world, listed[q], x, y, z, True):
            return False
    return True


@njit(cache=True)  # called, not inlined, as feasible is
def occupied(world, x, y, z):
    """What the sensor sees: True inside a cell (exact approximate shape) or outside the vessel."""
    return (not inside_vessel(world, x, y, z, 0.0)) or in_cells(world, x, y, z, False)


#: Below this many points a kernel runs as a plain serial loop: even on one thread a parallel
#: launch costs a few µs, more than the work (measured: 1 point 2 µs serial, 6 µs parallel).
SERIAL_MAX_POINTS = 64
#: Below this many points a kernel runs on the calling thread alone: waking the pool costs
#: more than it saves, and far more when other processes hold the cores.
PARALLEL_MIN_POINTS = 20_000
#: The same threshold for per-robot kernels (a control step or a sensor frame per robot).
PARALLEL_MIN_ROBOTS = 16


@contextlib.contextmanager
def threads_for(work: int, threshold: int = PARALLEL_MIN_POINTS):
    """Run the parallel kernels inside on one thread when ``work`` is small.

    The kernels are all compiled with ``parallel=True``: numba's parallel loops run faster
    than its plain ones even on one thread (measured ~2-3x from a few hundred points on), so
    small calls keep that code and only drop the thread pool.
    """
    if work >= threshold:
        yield
        return
    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(previous)


def map_points(parallel, serial, n_points: int, *args):
    """Run a per-point kernel over ``n_points`` points: ``serial`` (its plain-loop twin) up to
    :data:`SERIAL_MAX_POINTS`, else ``parallel``, on one thread below
    :data:`PARALLEL_MIN_POINTS`. Both must compute the same thing point by point."""
    if n_points <= SERIAL_MAX_POINTS:
        return serial(*args)
    with threads_for(n_points):
        return parallel(*args)


@njit(cache=True, parallel=True)
def _feasible_points(world, points, out):
    for p in prange(points.shape[0]):
        out[p] = feasible(world, points[p, 0], points[p, 1], points[p, 2])


@njit(cache=True)
def _feasible_points_serial(world, points, out):
    for p in range(points.shape[0]):
        out[p] = feasible(world, points[p, 0], points[p, 1], points[p, 2])


@njit(cache=True, parallel=True)
def _occupied_points(world, points, out):
    for p in prange(points.shape[0]):
        out[p] = occupied(world, points[p, 0], points[p, 1], points[p, 2])


@njit(cache=True)
def _occupied_points_serial(world, points, out):
    for p in range(points.shape[0]):
        out[p] = occupied(world, points[p, 0], points[p, 1], points[p, 2])


@njit(cache=True, parallel=True)
def _in_cells_points(world, points, inflate, out):
    for p in prange(points.shape[0]):
        out[p] = in_cells(world, points[p, 0], points[p, 1], points[p, 2], inflate)


@njit(cache=True)
def _in_cells_points_serial(world, points, inflate, out):
    for p in range(points.shape[0]):
        out[p] = in_cells(world, points[p, 0], points[p, 1], points[p, 2], inflate)


def feasible_points(world: WorldArrays, points: np.ndarray) -> np.ndarray:
    """Feasibility of many robot centres. points (P, 3) float64 C-contiguous -> bool (P,)."""
    out = np.empty(points.shape[0], dtype=np.bool_)
    map_points(_feasible_points, _feasible_points_serial, len(points), world, points, out)
    return out


def occupied_points(world: WorldArrays, points: np.ndarray) -> np.ndarray:
    """Sensor occupancy of many points. points (P, 3) -> bool (P,)."""
    out = np.empty(points.shape[0], dtype=np.bool_)
    map_points(_occupied_points, _occupied_points_serial, len(points), world, points, out)
    return out


def in_cells_points(world: WorldArrays, points: np.ndarray, inflate: bool) -> np.ndarray:
    """Cell membership of many points (cells only, vessel ignored). (P, 3) -> bool (P,)."""
    out = np.empty(points.shape[0], dtype=np.bool_)
    map_points(_in_cells_points, _in_cells_points_serial, len(points), world, points, inflate,
               out)
    return out


@njit(cache=True, parallel=True)
def feasible_grid(world, lo, spacing, shape):
    """Feasibility of every node of a regular grid, as a bool array of ``shape``.

    Node (i, j, k) sits at ``lo + spacing * (i, j, k)``; evaluating in place avoids
    materialising millions of coordinates.
    """
    out = np.empty((shape[0], shape[1], shape[2]), dtype=np.bool_)
    for i in prange(shape[0]):
        x = lo[0] + spacing * i
        for j in range(shape[1]):
            y = lo[1] + spacing * j
            for k in range(shape[2]):
                out[i, j, k] = feasible(world, x, y, lo[2] + spacing * k)
    return out
