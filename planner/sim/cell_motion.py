"""Moving red blood cells (docs/method.md §2, moving cells): the cells' own motion.

The scene's ``rbc.motion`` (:class:`~planner.config.specs.MotionSpec`) says how the M cells of
a world move; :class:`CellMotion` advances their centres c (M, 3) and unit axes n (M, 3) by
substeps of ``dt`` (τ), in place, all cells in one compiled loop (noise drawn beforehand from a
seeded Generator, so the result does not depend on how the loop is split over threads).

**flow** — carried by the scene's flow at the centre and turned by half its vorticity, with
optional diffusion, one Euler–Maruyama substep at a time (the robot's integrator)::

    c ← c + u(c) dt + sqrt(2 d_t dt) ξ
    n ← normalise(n + ½ ω(c) × n dt + sqrt(2 d_r dt) (I − n nᵀ) η)        ξ, η ~ N(0, I3)

u is :func:`planner.sim.flow.flow_at`. Euler is exact in a straight vessel's Poiseuille flow
(u is constant along its straight streamlines, so a cell moves ``U (1 − (ρ/R)²) dt`` along
the axis and nothing across it); elsewhere its drift across curved streamlines is of order
(|u| dt)² / ℓ per substep, ℓ ≳ the vessel radius the scale on which u turns: ≲ 1e-5 a for
|u| ≤ 100 a/τ and the default dt = 2e-4 τ. ω = ∇ × u by central differences of step
:data:`VORTICITY_STEP` (exact to rounding for the parabolic profiles; zero in uniform flow). In
a network the differences are those of the profile of the segment the centre lies deepest in
(:func:`~planner.sim.network_flow.segment_velocity`), so the switch between two segments'
profiles at a junction does not read as a vortex sheet.

**brownian** — ``c ← c + sqrt(2 d_t dt) ξ`` and the same rotational update with ω = 0, so
``⟨|c(t) − c(0)|²⟩ = 6 d_t t`` and ``⟨n(t)·n(0)⟩ = exp(−2 d_r t)`` (the robot's orientation
noise of :mod:`planner.sim.dynamics`, drawn in the plane perpendicular to the current n).

**Ends (periodic re-entry).** Straight and curved vessels: a centre that leaves through
z < 0 or z > L re-enters at the other end (z ∓ L) with its offset from the axis in the z-slice
scaled by the ratio of the section radii there (1 in a straight vessel: the same offset, to
the bit), its axis unchanged. Networks with two or more open ends: a centre that leaves the
lumen through an open end's disc re-enters at the inlet (the first open end) — one that leaves
through the inlet itself re-enters at the second open end, so that a one-edge network behaves
as the straight vessel — at the same depth past the plane, its offset from the end's centre
scaled by the ratio of the two ends' radii and turned, with its axis, by the rotation that
takes the exit's outward normal to the entry's inward one. Meshes, free space and networks
with fewer than two open ends: nothing re-enters (a cell that would leave a mesh waits).

**Wall.** A substep is not made (the cell waits; its axis still turns, as the robot's p does)
when it would take the centre within ``HALF_THICKNESS_PER_SCALE · s`` (the cell's half
thickness at its centre, 0.5 s) of the wall — unless it does not bring the centre nearer the
wall than it was (a listed cell may start closer); a re-entered centre must land in the lumen,
at least that depth times the ratio of the radii (≤ 1) inside, since its offset was scaled. So
a centre never leaves the lumen. The wall distance is that of
:func:`~planner.sim.cell_kernels.wall_depth` (the ends of straight, curved and network vessels
do not count: those are crossed, not walls). Cells may overlap one another, and their rims the
wall (real cells deform; a documented simplification); nothing here looks at robots.

Lengths in a, times in τ, speeds in a/τ.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Optional

import numpy as np

from planner.config import FlowKind, FlowSpec, SceneSpec, VesselKind
from planner.config.specs import MotionKind, MotionSpec
from planner.geometry.kernels import threads_for
from planner.geometry.rbc import HALF_THICKNESS_PER_SCALE, Cells
from planner.geometry.world import World
from planner.sim.cell_kernels import (REENTRY_ENDS, REENTRY_NONE, REENTRY_Z, VORTICITY_STEP,
                                      advance_cells, vorticity_points, wall_depth_points_kernel)
from planner.sim.flow import flow_grid, flow_params, scaled_flow
from planner.sim.network_flow import centreline_speeds

__all__ = ["PARALLEL_MIN_CELLS", "VORTICITY_STEP", "CellMotion", "CellStepArgs", "MotionCounts",
           "max_flow_speed",
           "flow_vorticity_points", "rotation_between", "wall_depth_points"]

#: Below this many cells a step runs on the calling thread alone: 700 cells' 100 substeps take
#: ~2 ms there, and on the shared 2-core machine the pool cost more than it saved (measured
#: 2.4 ms on one thread, 4.9 ms on two).
PARALLEL_MIN_CELLS = 4096


class CellStepArgs(NamedTuple):
    """The arguments of :func:`~planner.sim.cell_kernels.cell_substep` that one
    :meth:`CellMotion.step` holds fixed (see there for their meaning): the vessel's and the
    flow's kernel structs, whether cells are advected, the re-entry rule, each cell's wall
    clearance (M,) a, the noise (M, substeps, W) with the columns of ξ and η, the substep dt
    (τ), the noise scales and the network ends' arrays."""

    vessel: object
    flow: object
    advect: bool
    reentry: int
    clearance: np.ndarray
    noise: np.ndarray
    xi_at: int
    eta_at: int
    dt: float
    st: float
    sr: float
    ends_p: np.ndarray
    ends_n: np.ndarray
    ends_r: np.ndarray
    entry_p: np.ndarray
    entry_n: np.ndarray
    entry_ratio: np.ndarray
    rot: np.ndarray


def max_flow_speed(flow: FlowSpec, vessel) -> float:
    """The fastest the scene's flow runs anywhere in ``vessel`` (a :class:`Vessel`), a/τ."""
    if flow.kind == FlowKind.UNIFORM:
        return float(np.linalg.norm(flow.velocity))
    if flow.kind != FlowKind.POISEUILLE:
        return 0.0
    if vessel.is_network:  # the narrowest section of each segment carries its fastest flow
        length = vessel.network.fields.seg_len
        ends = [centreline_speeds(vessel, flow.max_speed, h)
                for h in (np.zeros_like(length), length)]
        return float(np.abs(np.concatenate(ends)).max(initial=0.0))
    if vessel.kind == VesselKind.VOLUME:  # sampled: its fastest node (above 1 where it narrows)
        return flow_grid(vessel).max_speed * abs(float(flow.max_speed))
    return abs(float(flow.max_speed))


class MotionCounts(NamedTuple):
    """What one :meth:`CellMotion.step` did to each of the M cells.

    Attributes
    ----------
    waits : ndarray of int64, shape (M,)
        Substeps in which the cell's centre stayed where it was (the wall rule).
    reentries : ndarray of int64, shape (M,)
        Times the cell left through an end and came back in.
    """

    waits: np.ndarray
    reentries: np.ndarray


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation (3, 3) that takes the unit vector ``a`` to the unit vector ``b`` about
    their common normal (the identity, exactly, when they are equal; a half turn about an
    axis perpendicular to ``a`` when they are opposite)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c = float(a @ b)
    if c > -1.0 + 1e-12:
        v = np.cross(a, b)
        vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
        return np.eye(3) + vx + vx @ vx / (1.0 + c)
    u = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
    u /= np.linalg.norm(u)
    return 2.0 * np.outer(u, u) - np.eye(3)


class _Ends(NamedTuple):
    """A network's open ends as the kernel reads them, K of them (see the module docstring):
    each end's centre, inward normal and radius, the centre and inward normal of the end its
    cells re-enter at, the ratio of the two radii (entry / exit) and the rotation (K, 3, 3)
    that takes the exit's outward normal to the entry's inward normal."""

    p: np.ndarray
    n: np.ndarray
    r: np.ndarray
    entry_p: np.ndarray
    entry_n: np.ndarray
    entry_ratio: np.ndarray
    rot: np.ndarray


def _no_ends() -> _Ends:
    z3 = np.zeros((0, 3))
    return _Ends(z3, z3, np.zeros(0), z3, z3, np.zeros(0), np.zeros((0, 3, 3)))


def _network_ends(ends: list) -> _Ends:
    """Re-entry through the inlet (end 0); the inlet's own leavers come back at end 1."""
    k = len(ends)
    p = np.array([e[0] for e in ends], dtype=float).reshape(k, 3)
    n = np.array([e[1] for e in ends], dtype=float).reshape(k, 3)
    r = np.array([e[2] for e in ends], dtype=float)
    target = np.where(np.arange(k) == 0, 1, 0)
    rot = np.stack([rotation_between(-n[j], n[target[j]]) for j in range(k)])
    return _Ends(np.ascontiguousarray(p), np.ascontiguousarray(n), r,
                 np.ascontiguousarray(p[target]), np.ascontiguousarray(n[target]),
                 r[target] / r, np.ascontiguousarray(rot))


class CellMotion:
    """Advances the cells of one world as its scene's ``rbc.motion`` says (module docstring).

    Parameters
    ----------
    world : World
        The vessel and the cells at the start (their scales are kept; centres and axes are
        the caller's arrays, advanced in place by :meth:`step`).
    flow : FlowSpec, optional
        The scene's flow (default none); ``flow`` motion needs one.
    motion : MotionSpec, optional
        Default static: :meth:`step` then changes nothing and draws nothing.

    Raises
    ------
    ValueError
        ``flow`` motion without a flow, or a negative diffusion coefficient (the scene reader
        refuses both first, naming the key).
    """

    def __init__(self, world: World, flow: Optional[FlowSpec] = None,
                 motion: Optional[MotionSpec] = None):
        self.world = world
        self.flow = flow if flow is not None else FlowSpec()
        self.motion = motion if motion is not None else MotionSpec()
        if self.motion.kind == MotionKind.FLOW and self.flow.kind == FlowKind.NONE:
            raise ValueError("flow motion needs a flow (the flow's kind is none)")
        if self.motion.d_t < 0 or self.motion.d_r < 0:
            raise ValueError("the cells' d_t and d_r must be >= 0")
        self.scales = np.ascontiguousarray(world.cells.scales, dtype=np.float64).copy()
        self._clearance = HALF_THICKNESS_PER_SCALE * self.scales
        self._vessel = world.vessel.kernel_params()
        self._fp = flow_params(self.flow, world.vessel)
        vessel = world.vessel
        self._ends = _no_ends()
        if vessel.has_axis:
            self.reentry = REENTRY_Z
        elif vessel.is_network and len(vessel.open_ends()) >= 2:
            self.reentry = REENTRY_ENDS
            self._ends = _network_ends(vessel.open_ends())
        else:
            self.reentry = REENTRY_NONE

    @staticmethod
    def from_scene(scene: SceneSpec, world: World) -> "CellMotion":
        """The motion of ``world``'s cells under ``scene``'s flow and ``rbc.motion``."""
        return CellMotion(world, scene.flow, scene.rbc.motion)

    @property
    def moving(self) -> bool:
        """Whether :meth:`step` moves anything (a moving kind and at least one cell)."""
        return self.motion.moving and len(self.scales) > 0

    def __len__(self) -> int:
        return int(self.scales.shape[0])

    def initial(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the world's cell centres (M, 3), a, and unit axes (M, 3): the arrays
        :meth:`step` advances."""
        cells = self.world.cells
        return (np.array(cells.centers, dtype=np.float64, order="C", copy=True).reshape(-1, 3),
                np.array(cells.axes, dtype=np.float64, order="C", copy=True).reshape(-1, 3))

    def step(self, centers: np.ndarray, axes: np.ndarray, dt: float, rng: np.random.Generator,
             substeps: int = 1) -> MotionCounts:
        """Advance every cell ``substeps`` substeps of ``dt`` (τ), in place.

        Parameters
        ----------
        centers : ndarray, shape (M, 3), float64, C-contiguous
            Cell centres, a.
        axes : ndarray, shape (M, 3), float64, C-contiguous
            Unit cell axes.
        dt : float
            Substep, τ.
        rng : Generator
            Draws ``(M, substeps, W)`` standard normals when the cells diffuse (W = 3 for one
            of d_t, d_r, 6 for both), nothing otherwise.
        substeps : int

        Returns
        -------
        MotionCounts
        """
        m = len(self)
        if centers.shape != (m, 3) or axes.shape != (m, 3):
            raise ValueError(f"centers and axes must be ({m}, 3) arrays")
        for a in (centers, axes):
            if a.dtype != np.float64 or not a.flags.c_contiguous or not a.flags.writeable:
                raise ValueError("centers and axes must be writeable C-contiguous float64")
        waits = np.zeros(m, dtype=np.int64)
        reentries = np.zeros(m, dtype=np.int64)
        if not self.moving or substeps <= 0:
            return MotionCounts(waits, reentries)
        a = self.step_args(dt, substeps, rng)
        with threads_for(m, PARALLEL_MIN_CELLS):
            advance_cells(a.vessel, a.flow, a.advect, a.reentry, centers, axes, a.clearance,
                          int(substeps), a.noise, a.xi_at, a.eta_at, a.dt, a.st, a.sr,
                          a.ends_p, a.ends_n, a.ends_r, a.entry_p, a.entry_n, a.entry_ratio,
                          a.rot, waits, reentries)
        return MotionCounts(waits, reentries)

    def step_args(self, dt: float, substeps: int, rng: np.random.Generator,
                  flow_scale: float = 1.0) -> "CellStepArgs":
        """Everything the compiled cell substep (:func:`~planner.sim.cell_kernels.cell_substep`)
        reads for ``substeps`` substeps of ``dt`` (τ), the noise drawn from ``rng`` as
        :meth:`step` draws it; the flow's speeds times ``flow_scale`` (a pulse's moment)."""
        m = len(self)
        st = math.sqrt(2.0 * self.motion.d_t * dt)
        sr = math.sqrt(2.0 * self.motion.d_r * dt)
        width = 3 * (st > 0) + 3 * (sr > 0)
        if width and m:
            noise = rng.standard_normal((m, substeps, width))
        else:
            noise = np.zeros((0, 0, 0))
        e = self._ends
        return CellStepArgs(self._vessel, scaled_flow(self._fp, flow_scale),
                            self.motion.kind == MotionKind.FLOW,
                            self.reentry, self._clearance, noise, 0, 3 if st > 0 else 0,
                            float(dt), st, sr, e.p, e.n, e.r, e.entry_p, e.entry_n,
                            e.entry_ratio, e.rot)

    def reach(self, time_tau: float, sigmas: float = 7.0) -> float:
        """How far (a) a cell's centre goes in ``time_tau`` at most: the fastest flow times the
        time, plus ``sigmas`` standard deviations of the diffusion's displacement (a bound
        the index may rely on for speed, not for correctness: see planner.sim.moving_cells).
        """
        speed = max_flow_speed(self.flow, self.world.vessel) if self.motion.kind == \
            MotionKind.FLOW else 0.0
        if self.flow.pulsatile is not None:  # the pulse's peak
            speed *= 1.0 + self.flow.pulsatile.amplitude
        return speed * time_tau + sigmas * math.sqrt(2.0 * self.motion.d_t * time_tau)

    def cells_at(self, centers: np.ndarray, axes: np.ndarray) -> Cells:
        """The cells with these centres (M, 3) and axes (M, 3) and their own scales (copies)."""
        return Cells(np.array(centers, dtype=np.float64, copy=True),
                     np.array(axes, dtype=np.float64, copy=True), self.scales.copy())

    def with_cells(self, centers: np.ndarray, axes: np.ndarray) -> World:
        """A snapshot: a new :class:`World` of the same vessel with the cells at these centres
        and axes (its spatial index built afresh)."""
        return World.build(self.world.vessel, self.cells_at(centers, axes))


def flow_vorticity_points(flow: FlowSpec, world: World, points: np.ndarray) -> np.ndarray:
    """ω = ∇ × u (1/τ) at points (P, 3) -> (P, 3), as the cells feel it (for checks)."""
    pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    return vorticity_points(flow_params(flow, world.vessel), world.vessel.kernel_params(), pts)


def wall_depth_points(world: World, points: np.ndarray) -> np.ndarray:
    """:func:`~planner.sim.cell_kernels.wall_depth` at points (P, 3) -> (P,), a."""
    pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    return wall_depth_points_kernel(world.vessel.kernel_params(), pts)
