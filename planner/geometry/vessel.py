"""Vessel geometry (docs/method.md §2): free space, a straight cylinder, the curved vessel,
networks (and trees, expanded to networks) and meshes.

A straight or curved vessel runs along z from 0 to L. Its cross-section in each z-slice is a
disc of radius ``R_c(z)`` centred on the axis point ``(x_c(z), y_c(z))``; distances to the axis
are measured in that slice, which is how the authors defined the curved vessel [impl].

    straight:  x_c = 0, y_c = 0,                R_c = R
    curved:    x_c = 0, y_c = r1 cos(k1 z),     R_c = r0 cos(k2 z) + r_avg

A robot centre is feasible when it keeps 1 a from the wall and the ends:
``d <= R_c - 1`` and ``1 <= z <= L - 1``. The z-slice methods (``section_radius``,
``axis_offset``, ``tangent``...) belong to these two kinds only; :meth:`Vessel.direction_at`
gives a local direction in every kind.

A network's lumen is a union of cut round cones (:mod:`planner.geometry.network`); a mesh's is
the inside of a closed surface, tested through its clearance field
(:mod:`planner.geometry.clearance_field`). Lengths are in a.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from numba import njit, prange

from planner.config import NETWORK_KINDS, ROBOT_RADIUS, VesselKind, VesselSpec
from planner.config.specs import SURFACE_KINDS
from planner.config.surface import vessel_surface
from planner.geometry import kernels, network_kernels
from planner.geometry.clearance_field import load_or_build
from planner.geometry.kernels import (KIND_CODES, KIND_MESH, KIND_NETWORK, FineMeshVesselParams,
                                      MeshVesselParams, NetworkVesselParams, VesselParams)
from planner.geometry.network import NetworkGeometry, sample_lumen

#: The clearance a robot centre keeps from the wall and the ends, a.
ROBOT_CLEARANCE = ROBOT_RADIUS


@dataclass(frozen=True)
class Vessel:
    """A vessel built from a :class:`~planner.config.VesselSpec`; all methods are vectorised.

    Attributes
    ----------
    spec : VesselSpec
        The validated parameters.
    """

    spec: VesselSpec

    @property
    def kind(self) -> str:
        return self.spec.kind

    @property
    def is_free(self) -> bool:
        return self.spec.kind == VesselKind.FREE

    @property
    def is_network(self) -> bool:
        """A network or a tree (whose lumen is a union of round cones)."""
        return self.spec.kind in NETWORK_KINDS

    @property
    def is_mesh(self) -> bool:
        """A mesh or a volume vessel: a closed surface tested through its clearance field (a
        volume's is the iso-surface of its mask)."""
        return self.spec.kind in SURFACE_KINDS

    @property
    def has_axis(self) -> bool:
        """Straight or curved: a vessel along z with the z-slice methods below."""
        return self.spec.kind in (VesselKind.STRAIGHT, VesselKind.CURVED)

    @property
    def length(self) -> float:
        """Length L along z, a (infinite for free space); a network's: the sum of its segment
        lengths; a mesh's: the distance between its first two open ends (else the diagonal of
        its bounding box)."""
        if self.is_free:
            return math.inf
        if self.is_network:
            return self.network.length
        if self.is_mesh:
            ends = self.mesh.ends
            if len(ends) >= 2:
                return float(np.linalg.norm(ends[1].center - ends[0].center))
            lo, hi = self.bounds()
            return float(np.linalg.norm(hi - lo))
        return self.spec.length

    # --- networks and meshes ------------------------------------------------------------------

    @functools.cached_property
    def network(self) -> NetworkGeometry:
        """The segments of a network or tree vessel (built on first use)."""
        if not self.is_network:
            raise ValueError(f"a {self.kind} vessel has no segments")
        return NetworkGeometry.build(self.spec.network_arrays())

    @functools.cached_property
    def mesh(self):
        """The capped, oriented surface of a mesh or volume vessel
        (:class:`~planner.config.mesh_file.VesselMesh`)."""
        if not self.is_mesh:
            raise ValueError(f"a {self.kind} vessel has no mesh")
        return vessel_surface(self.spec)

    @functools.cached_property
    def clearance_field(self):
        """A mesh vessel's :class:`~planner.geometry.clearance_field.ClearanceField` (from its
        cache when one exists)."""
        return load_or_build(self.mesh)

    def open_ends(self) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """(centre (3,), inward unit normal (3,), radius) per open end, a: a network's in node
        order, a mesh's capped ends in file order, a straight or curved vessel's two ends."""
        if self.is_network:
            return self.network.open_ends()
        if self.is_mesh:
            return [(np.array(c), np.array(n), float(r)) for c, n, r in self.mesh.ends]
        if self.is_free:
            return []
        z = np.array([0.0, self.spec.length])
        points = self.axis_point(z)
        tangent = self.tangent(z)
        radius = self.section_radius(z)
        return [(points[0], tangent[0], float(radius[0])),
                (points[1], -tangent[1], float(radius[1]))]

    def part_boxes(self) -> np.ndarray:
        """Boxes whose union covers the lumen, shape (K, 2, 3): (lo, hi) per box, a; a network's
        are its segments' exact boxes, a volume's the blocks of its mask that hold lumen, a
        curved vessel's its slabs along z (:meth:`_slab_boxes`), every other bounded kind has
        one box, :meth:`bounds`."""
        if self.is_network:
            return self.network.boxes.copy()
        if self.kind == VesselKind.VOLUME:  # a mask knows where its lumen is
            from planner.config.volume_file import read_volume

            return read_volume(self.spec).part_boxes()
        if self.kind == VesselKind.CURVED:
            return self._slab_boxes()
        lo, hi = self.bounds()
        return np.stack([lo, hi])[None]

    def _slab_boxes(self, thickness: float = 8.0, samples: int = 16) -> np.ndarray:
        """A curved vessel's lumen covered slab by slab: each z-slab of ``thickness`` a (one
        lattice block at the default 1 a spacing; at most 1024 slabs) gets the box of its
        sections. The bounding box of a winding vessel is mostly wall and outside (Fig. 4I:
        3.8 M candidate points for 0.73 M nodes), and every candidate point costs the lattice a
        feasibility test; the slabs' boxes hold ~40 % fewer.

        Each slab's extremes of ``R_c`` and ``y_c`` come from ``samples`` + 1 sections, widened
        by the most either can change between two of them, so the boxes hold the lumen whole.
        """
        s = self.spec
        n = int(min(1024, max(1, math.ceil(s.length / thickness))))
        z = np.linspace(0.0, s.length, n * samples + 1)
        step = s.length / (n * samples)
        radius = self.section_radius(z)
        yc = self.axis_offset(z)[:, 1]
        # Between two samples R_c and y_c change by at most |R_c'| and |y_c'| times the step.
        slack = (abs(s.r0 * s.k2) + abs(s.r1 * s.k1)) * step
        # Slab i spans the samples i*samples … (i+1)*samples; its sections' extremes:
        rows = np.arange(n)[:, None] * samples + np.arange(samples + 1)
        r = radius[rows].max(axis=1) + slack
        boxes = np.empty((n, 2, 3))
        boxes[:, 0, 0], boxes[:, 1, 0] = -r, r
        boxes[:, 0, 1] = yc[rows].min(axis=1) - r
        boxes[:, 1, 1] = yc[rows].max(axis=1) + r
        boxes[:, 0, 2], boxes[:, 1, 2] = z[rows[:, 0]], z[rows[:, -1]]
        return boxes

    def direction_at(self, points: np.ndarray) -> Optional[np.ndarray]:
        """A unit local direction of the vessel at each point, shape ``points.shape``: straight
        and curved, the axis tangent of the z-slice (toward +z); network, the axis of the
        segment the point lies deepest in, from its edge's first node to its second (zeros
        outside the lumen); mesh and free space: None (no axis is defined)."""
        points = np.asarray(points, dtype=float)
        if self.has_axis:
            return self.tangent(points[..., 2])
        if not self.is_network:
            return None
        pts = np.ascontiguousarray(points.reshape(-1, 3))
        e = np.empty(len(pts), dtype=np.int64)
        depth = np.empty(len(pts))
        _deepest_points(self.kernel_params(), pts, e, depth)
        u = np.zeros((len(pts), 3))
        inside = e >= 0
        u[inside] = self.network.fields.seg_u[e[inside]]
        return u.reshape(points.shape)

    def default_heading(self, point) -> tuple[float, float, float]:
        """The heading a robot starts with at ``point`` (3,) when none is given: the local
        direction of the vessel (:meth:`direction_at`); in a mesh the inward normal of the
        nearest capped end; +x in free space or where no direction is defined."""
        p = np.asarray(point, dtype=float).reshape(3)
        u = self.direction_at(p[None]) if not self.is_free else None
        if u is not None and np.linalg.norm(u[0]) > 0:
            return tuple(float(v) for v in u[0])
        if self.is_mesh and self.open_ends():
            ends = self.open_ends()
            nearest = min(ends, key=lambda end: float(np.linalg.norm(end[0] - p)))
            return tuple(float(v) for v in nearest[1])
        return (1.0, 0.0, 0.0)

    def sample_lumen(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """n points uniform in the lumen, (n, 3) a: a network draws per segment (in proportion
        to its volume), any other bounded kind by rejection in :meth:`bounds`."""
        if self.is_network:
            return sample_lumen(self.network, rng, n)
        lo, hi = self.bounds()
        out, have = [], 0
        while have < n:
            c = rng.uniform(lo, hi, (max(2 * (n - have), 64), 3))
            c = c[self.inside(c)]
            out.append(c)
            have += len(c)
        return np.concatenate(out)[:n]

    # --- axis and section --------------------------------------------------------------------

    def axis_offset(self, z: np.ndarray) -> np.ndarray:
        """Axis point in the z-slice, shape ``z.shape + (2,)``: columns (x_c, y_c), a."""
        z = np.asarray(z, dtype=float)
        out = np.zeros(z.shape + (2,))
        if self.kind == VesselKind.CURVED:
            out[..., 1] = self.spec.r1 * np.cos(self.spec.k1 * z)
        return out

    def section_radius(self, z: np.ndarray) -> np.ndarray:
        """Section radius R_c(z), a, same shape as ``z`` (inf in free space)."""
        z = np.asarray(z, dtype=float)
        if self.kind == VesselKind.FREE:
            return np.full(z.shape, np.inf)
        if self.kind == VesselKind.STRAIGHT:
            return np.full(z.shape, self.spec.radius)
        return self.spec.r0 * np.cos(self.spec.k2 * z) + self.spec.r_avg

    def axis_point(self, z: np.ndarray) -> np.ndarray:
        """Points on the axis, shape ``z.shape + (3,)``, a."""
        z = np.asarray(z, dtype=float)
        return np.concatenate([self.axis_offset(z), z[..., None]], axis=-1)

    def tangent(self, z: np.ndarray) -> np.ndarray:
        """Unit tangent of the axis (pointing to +z), shape ``z.shape + (3,)``."""
        z = np.asarray(z, dtype=float)
        t = np.zeros(z.shape + (3,))
        t[..., 2] = 1.0
        if self.kind == VesselKind.CURVED:
            t[..., 1] = -self.spec.r1 * self.spec.k1 * np.sin(self.spec.k1 * z)
        return t / np.linalg.norm(t, axis=-1, keepdims=True)

    def axis_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance d from the axis within each point's z-slice, shape ``points.shape[:-1]``."""
        points = np.asarray(points, dtype=float)
        offset = self.axis_offset(points[..., 2])
        return np.hypot(points[..., 0] - offset[..., 0], points[..., 1] - offset[..., 1])

    def section_lipschitz(self) -> float:
        """Lipschitz constant of ``R_c(z) - d`` over space (d as in :meth:`axis_distance`):
        ``sqrt(1 + (|r1 k1| + |r0 k2|)²)`` for a curved vessel, 1 for a straight one (and
        for the other kinds, which have no z-slices)."""
        s = self.spec
        if self.kind == VesselKind.CURVED:
            return math.sqrt(1.0 + (abs(s.r1 * s.k1) + abs(s.r0 * s.k2)) ** 2)
        return 1.0

    def inside(self, points: np.ndarray, clearance: float = 0.0) -> np.ndarray:
        """Whether points lie inside the vessel keeping ``clearance`` from wall and ends.

        ``clearance=1`` gives the feasible robot centres (cells aside).
        """
        points = np.asarray(points, dtype=float)
        if self.is_free:
            return np.ones(points.shape[:-1], dtype=bool)
        if not self.has_axis:
            # Rows of one point: the same compiled test as rows_inside (one kernel to compile).
            pts = np.ascontiguousarray(points.reshape(-1, 1, 3))
            out = np.empty(len(pts), dtype=np.bool_)
            with kernels.threads_for(len(pts)):
                _rows_inside(self.kernel_params(), pts, _ONE_POINT, float(clearance), out)
            return out.reshape(points.shape[:-1])
        z = points[..., 2]
        d = self.axis_distance(points)
        return (
            (d <= self.section_radius(z) - clearance)
            & (z >= clearance)
            & (z <= self.spec.length - clearance)
        )

    def rows_inside(self, points: np.ndarray, order: np.ndarray) -> np.ndarray:
        """Whether every point of each row of ``points`` (M, K, 3) lies inside the vessel
        (clearance 0), shape (M,): ``inside(points).all(axis=1)`` to the bit, for a network,
        tree, mesh or volume. Each row stops at its first point outside, testing the points
        in ``order`` (K,), every index 0..K-1 once (likeliest outside first).

        Raises
        ------
        ValueError
            When ``order`` is not an ordering of the K points.
        """
        pts = np.ascontiguousarray(points, dtype=float)
        order = np.asarray(order, dtype=np.int64)
        if pts.ndim != 3 or not np.array_equal(np.sort(order), np.arange(pts.shape[1])):
            raise ValueError("rows_inside: points must be (M, K, 3) and order an ordering "
                             "of their K points")
        out = np.empty(len(pts), dtype=np.bool_)
        if not len(pts):
            return out
        if self.has_axis or self.is_free:
            return self.inside(pts).all(axis=1)
        # Rows that pass test every point, rows that fail stop early: ~16 points a row.
        with kernels.threads_for(pts.shape[0] * 16):
            _rows_inside(self.kernel_params(), pts, order, 0.0, out)
        return out

    # --- sizes --------------------------------------------------------------------------------

    @functools.cached_property
    def volume(self) -> float:
        """Vessel volume, a³: ∫ π R_c(z)² dz over [0, L] (inf in free space); a network's: the
        union of its segments (:func:`planner.geometry.network.union_volume`); a mesh's: the
        volume its surface encloses."""
        s = self.spec
        if self.kind == VesselKind.FREE:
            return math.inf
        if self.is_network:
            return self.network.volume
        if self.is_mesh:
            return self.mesh.volume
        if self.kind == VesselKind.STRAIGHT:
            return math.pi * s.radius**2 * s.length
        length, k2 = s.length, s.k2
        if k2 == 0:
            return math.pi * (s.r0 + s.r_avg) ** 2 * length
        # ∫ (r0 cos k2z + r_avg)² dz, term by term.
        cos2 = length / 2 + math.sin(2 * k2 * length) / (4 * k2)
        cos1 = math.sin(k2 * length) / k2
        return math.pi * (s.r0**2 * cos2 + 2 * s.r0 * s.r_avg * cos1 + s.r_avg**2 * length)

    def max_radius(self) -> float:
        """Largest section radius over [0, L], a (a network's: its largest segment radius;
        a mesh's: its largest open end's radius, else half its box's smallest side)."""
        if self.kind == VesselKind.STRAIGHT:
            return self.spec.radius
        if self.kind == VesselKind.CURVED:
            z = np.linspace(0.0, self.spec.length, 4097)
            return float(self.section_radius(z).max())
        if self.is_network:
            f = self.network.fields
            return float(max(f.seg_ra.max(), f.seg_rb.max()))
        if self.is_mesh:
            if self.mesh.ends:
                return float(max(end.radius for end in self.mesh.ends))
            lo, hi = self.bounds()
            return float(0.5 * (hi - lo).min())
        return math.inf

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box (lo, hi), each shape (3,), a. Free space has none."""
        if self.is_free:
            raise ValueError("free space is unbounded")
        if self.is_network:
            lo, hi = self.network.bounds()
            return lo + 0.0, hi + 0.0  # + 0.0: no -0.0 in printed boxes
        if self.is_mesh:
            box = self.mesh.bounds
            return box[0].copy(), box[1].copy()
        z = np.linspace(0.0, self.spec.length, 4097)
        radius = self.section_radius(z)
        offset = self.axis_offset(z)
        lo = np.array([(offset[:, 0] - radius).min(), (offset[:, 1] - radius).min(), 0.0])
        hi = np.array(
            [(offset[:, 0] + radius).max(), (offset[:, 1] + radius).max(), self.spec.length]
        )
        return lo, hi

    def kernel_params(self) -> VesselParams:
        """The vessel as the compiled kernels read it (every length a float, in a; built once):
        a :class:`VesselParams`, or for a network a ``NetworkVesselParams`` (with its segments)
        and for a mesh or volume a ``MeshVesselParams`` (with its clearance field), or a
        ``FineMeshVesselParams`` when that field is two-level."""
        return self._kernel_params

    @functools.cached_property
    def _kernel_params(self):
        s = self.spec
        scalars = dict(radius=float(s.radius), length=float(s.length), k1=float(s.k1),
                       k2=float(s.k2), r0=float(s.r0), r1=float(s.r1), r_avg=float(s.r_avg))
        if self.is_network:
            return NetworkVesselParams(kind=KIND_NETWORK, **scalars,
                                       **self.network.fields._asdict())
        if self.is_mesh:
            field = self.clearance_field
            family = FineMeshVesselParams if field.two_level else MeshVesselParams
            return family(kind=KIND_MESH, **scalars, **field.kernel_fields())
        return VesselParams(kind=KIND_CODES[s.kind], **scalars)


def lumen_reason(vessel: Vessel, point) -> Optional[str]:
    """Why a robot centre at ``point`` (3,) does not fit in a network or mesh vessel (outside
    the lumen, beyond an open end, too close to the wall or an end), or None when it does
    (cells aside)."""
    p = np.asarray(point, dtype=float).reshape(1, 3)
    if vessel.inside(p, ROBOT_CLEARANCE)[0]:
        return None
    if vessel.is_network:
        return vessel.network.reason(p[0], ROBOT_CLEARANCE)
    if not vessel.inside(p, 0.0)[0]:
        return "outside the vessel (its mesh surface)"
    return f"closer than {ROBOT_CLEARANCE:g} a (the robot radius) to the vessel wall"


#: The order of a one-point row (:meth:`Vessel.inside` through :func:`_rows_inside`).
_ONE_POINT = np.zeros(1, dtype=np.int64)


@njit(cache=True, parallel=True)
def _rows_inside(vessel, points, order, clearance, out):
    """out[m]: every point of row m of ``points`` (M, K, 3) at least ``clearance`` inside,
    tested in ``order`` up to the first that is not."""
    for m in prange(points.shape[0]):
        ok = True
        for k in order:
            if not kernels.inside_vessel(vessel, points[m, k, 0], points[m, k, 1],
                                         points[m, k, 2], clearance):
                ok = False
                break
        out[m] = ok


@njit(cache=True, parallel=True)
def _deepest_points(vessel, points, e, depth):
    for p in prange(points.shape[0]):
        e[p], depth[p] = network_kernels.deepest_segment(vessel, points[p, 0], points[p, 1], points[p, 2])
