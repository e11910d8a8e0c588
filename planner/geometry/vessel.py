"""Vessel geometry (docs/method.md §2): free space, a straight cylinder and the curved vessel.

Every vessel runs along z from 0 to L. Its cross-section in each z-slice is a disc of radius
``R_c(z)`` centred on the axis point ``(x_c(z), y_c(z))``; distances to the axis are measured
in that slice, which is how the authors defined the curved vessel [impl].

    straight:  x_c = 0, y_c = 0,                R_c = R
    curved:    x_c = 0, y_c = r1 cos(k1 z),     R_c = r0 cos(k2 z) + r_avg

A robot centre is feasible when it keeps 1 a from the wall and the ends:
``d <= R_c - 1`` and ``1 <= z <= L - 1``. Lengths are in a.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.config import VesselKind, VesselSpec
from planner.geometry.kernels import KIND_CODES, VesselParams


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
    def length(self) -> float:
        """Length L along z, a (infinite for free space)."""
        return math.inf if self.is_free else self.spec.length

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

    def inside(self, points: np.ndarray, clearance: float = 0.0) -> np.ndarray:
        """Whether points lie inside the vessel keeping ``clearance`` from wall and ends.

        ``clearance=1`` gives the feasible robot centres (cells aside).
        """
        points = np.asarray(points, dtype=float)
        if self.is_free:
            return np.ones(points.shape[:-1], dtype=bool)
        z = points[..., 2]
        d = self.axis_distance(points)
        return (
            (d <= self.section_radius(z) - clearance)
            & (z >= clearance)
            & (z <= self.spec.length - clearance)
        )

    # --- sizes --------------------------------------------------------------------------------

    @property
    def volume(self) -> float:
        """Vessel volume, a³: ∫ π R_c(z)² dz over [0, L] (inf in free space)."""
        s = self.spec
        if self.kind == VesselKind.FREE:
            return math.inf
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
        """Largest section radius over [0, L], a."""
        if self.kind == VesselKind.STRAIGHT:
            return self.spec.radius
        if self.kind == VesselKind.CURVED:
            z = np.linspace(0.0, self.spec.length, 4097)
            return float(self.section_radius(z).max())
        return math.inf

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box (lo, hi), each shape (3,), a. Free space has none."""
        if self.is_free:
            raise ValueError("free space is unbounded")
        z = np.linspace(0.0, self.spec.length, 4097)
        radius = self.section_radius(z)
        offset = self.axis_offset(z)
        lo = np.array([(offset[:, 0] - radius).min(), (offset[:, 1] - radius).min(), 0.0])
        hi = np.array(
            [(offset[:, 0] + radius).max(), (offset[:, 1] + radius).max(), self.spec.length]
        )
        return lo, hi

    def kernel_params(self) -> VesselParams:
        """The vessel as the compiled kernels read it (every length a float, in a)."""
        s = self.spec
        return VesselParams(
            KIND_CODES[s.kind], float(s.radius), float(s.length), float(s.k1), float(s.k2),
            float(s.r0), float(s.r1), float(s.r_avg),
        )
