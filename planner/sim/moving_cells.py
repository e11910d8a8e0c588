"""Robots among moving cells (docs/method.md §2, moving cells): one control step of the cells
and the robots together, substep by substep.

Each substep of ``dt = control_dt / substeps``:

1. every cell takes its own substep (:mod:`planner.sim.cell_motion`: carried by the flow,
   diffusing, re-entering through the ends, kept off the wall);
2. every robot tries its own move (Eq. 1, :func:`planner.sim.dynamics.propose_move`) against
   the moved cells, and keeps it where it is feasible;
3. robot after robot, those whose move failed. If a cell now overlaps the robot, it carries
   the robot along by its displacement over the substep (its translation: the rotation of a
   cell's axis in one substep moves its rim by ≲ 0.01 a) when that puts the robot where it is
   feasible, which counts one *push*, and the robot's move is tried again from there;
   otherwise every cell overlapping the robot waits (its substep is undone). A cell that has
   just re-entered at the other end does not push (its displacement is the vessel's length).
   A move still infeasible is reverted and counted as a collision, as in a static world.

So after every substep every robot centre is feasible against the cells of that substep. With
several robots, a cell undone for one robot may land back on another robot that has moved
since; that robot is then put back where the substep began and the cells on it wait, until
nothing overlaps (each round puts back a robot or a cell, so it ends).

**Index.** The cells' bins are built once per control step, each cell registered within a
margin of how far cells go in one step (:meth:`CellMotion.reach`); a cell that goes farther
than the margin from where it was registered (a diffusion tail, a re-entry at the other end)
is listed and tested one by one until the next step. So the point tests are exact whatever
the margin; the margin only keeps the list short.

Lengths in a, times in τ.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from planner.geometry import kernels
from planner.geometry.kernels import bin_of, cell_hit, feasible_listed, threads_for
from planner.geometry.rbc import Cells
from planner.geometry.spatial import CellGrid
from planner.geometry.world import World
from planner.sim.cell_kernels import cell_substep, wall_depth
from planner.sim.cell_motion import CellMotion, CellStepArgs
from planner.sim.dynamics import propose_move, turn_heading

__all__ = ["CELL_STREAM", "MovingCells", "MovingCounts", "moving_cells_for"]

#: The moving cells' noise stream of a run's seed: ``default_rng([seed, CELL_STREAM])``, apart
#: from the robots' so that the same seed moves the cells alike under every controller.
CELL_STREAM = 0xCE11

#: Cells that may overlap one robot at once and be looked at for a push (4 a bins, cells at
#: most ~16 a across, 10 % volume fraction: two or three in practice).
MAX_CONTACTS = 64


class MovingCounts(NamedTuple):
    """What one control step among moving cells did.

    Attributes
    ----------
    collisions : ndarray of int64, shape (N,)
        Reverted robot substeps (the robot's own motion).
    pushes : ndarray of int64, shape (N,)
        Substeps in which a cell carried the robot.
    waits : ndarray of int64, shape (M,)
        Substeps in which each cell did not move (the wall, an end of a mesh, or a robot).
    reentries : ndarray of int64, shape (M,)
        Times each cell came back in through an end.
    """

    collisions: np.ndarray
    pushes: np.ndarray
    waits: np.ndarray
    reentries: np.ndarray


@njit(cache=True, inline="always")
def _contacts(world, x, y, z, listed, n_listed, found):
    """The cells overlapping a robot centre at (x, y, z), into ``found``; their count."""
    count = 0
    b = bin_of(world, x, y, z)
    if b >= 0:
        for q in range(world.bin_start[b], world.bin_start[b + 1]):
            c = world.bin_items[q]
            if count < found.shape[0] and cell_hit(world, c, x, y, z, True):
                found[count] = c
                count += 1
    for q in range(n_listed):
        c = listed[q]
        if count < found.shape[0] and cell_hit(world, c, x, y, z, True):
            found[count] = c
            count += 1
    return count


@njit(cache=True, inline="always")
def _undo(world, old, depth, moved, wrapped, c):
    """Cell c waits this substep: back to its centre, axis and depth before it."""
    world.centers[c, 0], world.centers[c, 1], world.centers[c, 2] = old[c, 0], old[c, 1], old[c, 2]
    world.axes[c, 0], world.axes[c, 1], world.axes[c, 2] = old[c, 3], old[c, 4], old[c, 5]
    depth[c] = old[c, 6]
    moved[c] = False
    wrapped[c] = False


@njit(cache=True, inline="always")
def _push_or_wait(world, old, depth, moved, wrapped, listed, n_listed, found, x, y, z):
    """A robot at (x, y, z) that cells now overlap: carried by the first of them whose
    displacement puts it where it is feasible, else all of them wait. Returns the robot's
    centre and whether it was pushed, and whether any cell waited."""
    count = _contacts(world, x, y, z, listed, n_listed, found)
    for q in range(count):
        c = found[q]
        if wrapped[c]:
            continue
        nx = x + world.centers[c, 0] - old[c, 0]
        ny = y + world.centers[c, 1] - old[c, 1]
        nz = z + world.centers[c, 2] - old[c, 2]
        if feasible_listed(world, nx, ny, nz, listed, n_listed):
            return nx, ny, nz, True, False
    for q in range(count):
        _undo(world, old, depth, moved, wrapped, found[q])
    return x, y, z, False, count > 0


@njit(cache=True, inline="always")
def _settle_stuck(world, pos, start, target, stuck, old, depth, moved, wrapped, listed,
                  n_listed, found, pushes, collisions):
    """Step 3 of a substep (the module docstring), robot after robot: each robot whose own move
    (start → target) failed either collided, or has a cell on it that pushes it or waits; then
    the rounds that put back robots a waiting cell has landed on. Inlined into the step's
    parallel region on purpose: as a call of its own (a plain compiled function, cheaper to
    compile: 32 s against 43 s cold) it made the step ~1.8× slower, 14 ms against 7.7 ms for
    256 robots among 720 cells, as plain loops are here (see :func:`advance_among_cells`)."""
    waited = False
    for k in range(pos.shape[0]):
        if not stuck[k]:
            continue
        x, y, z = start[k, 0], start[k, 1], start[k, 2]
        nx, ny, nz = target[k, 0], target[k, 1], target[k, 2]
        if not feasible_listed(world, x, y, z, listed, n_listed):
            x, y, z, carried, undone = _push_or_wait(world, old, depth, moved, wrapped, listed,
                                                     n_listed, found, x, y, z)
            pushes[k] += carried
            waited = waited or undone
            if carried:  # the same move, from where the cell left the robot
                nx, ny, nz = x + nx - start[k, 0], y + ny - start[k, 1], z + nz - start[k, 2]
        if feasible_listed(world, nx, ny, nz, listed, n_listed):
            x, y, z = nx, ny, nz
        else:
            collisions[k] += 1
        pos[k, 0], pos[k, 1], pos[k, 2] = x, y, z
    # A cell that waited went back to where it was, maybe onto a robot that had moved since:
    # put such robots back at the substep's start and the cells on them wait.
    while waited:
        waited = False
        for k in range(pos.shape[0]):
            if feasible_listed(world, pos[k, 0], pos[k, 1], pos[k, 2], listed, n_listed):
                continue
            pos[k, 0], pos[k, 1], pos[k, 2] = start[k, 0], start[k, 1], start[k, 2]
            count = _contacts(world, start[k, 0], start[k, 1], start[k, 2], listed, n_listed,
                              found)
            for q in range(count):
                _undo(world, old, depth, moved, wrapped, found[q])
            waited = True


@njit(cache=True, parallel=True)
def advance_among_cells(world, fp, pos, ori, turns, xi, eta, v_sp, w_max, dt, st, sr, cv, cfp,
                        advect, reentry, clearance, cnoise, xi_at, eta_at, c_st, c_sr, ends_p,
                        ends_n, ends_r, entry_p, entry_n, entry_ratio, rot, binned, margin2,
                        listed, n_listed_io, collisions, pushes, waits, reentries):
    """One control step of robots and cells together, in place (the module docstring).

    ``world`` holds the live cell arrays (advanced here) and bins built at ``binned`` (M, 3)
    with a margin of sqrt(margin2) a; ``listed[:n_listed_io[0]]`` are the cells tested one by
    one (grown here, its count written back). Robot noise ξ, η (N, substeps, 3); the cells'
    arguments are those of :class:`~planner.sim.cell_motion.CellStepArgs`.

    Each substep: the cells in parallel; then every robot's own move in parallel, kept where
    it is feasible; then, one robot after another, those whose move failed: a collision, or
    contact (a push, or the cells wait). So an unobstructed robot costs one point test a
    substep, as among static cells.
    """
    centers, axes = world.centers, world.axes
    m = centers.shape[0]
    n_rob = pos.shape[0]
    n_sub = xi.shape[1]
    old = np.empty((m, 7))
    depth = np.empty(m)
    moved = np.zeros(m, dtype=np.bool_)
    wrapped = np.zeros(m, dtype=np.bool_)
    is_listed = np.zeros(m, dtype=np.bool_)
    n_listed = n_listed_io[0]
    for q in range(n_listed):
        is_listed[listed[q]] = True
    for i in prange(m):
        depth[i] = wall_depth(cv, centers[i, 0], centers[i, 1], centers[i, 2])
    start = np.empty((n_rob, 3))
    target = np.empty((n_rob, 3))
    stuck = np.zeros(n_rob, dtype=np.bool_)
    found = np.empty(MAX_CONTACTS, dtype=np.int64)
    for s in range(n_sub):
        # 1. The cells, each on its own.
        for i in prange(m):
            old[i, 0], old[i, 1], old[i, 2] = centers[i, 0], centers[i, 1], centers[i, 2]
            old[i, 3], old[i, 4], old[i, 5] = axes[i, 0], axes[i, 1], axes[i, 2]
            old[i, 6] = depth[i]
            x, y, z, ax, ay, az, d, mv, wr = cell_substep(
                cv, cfp, advect, reentry, centers[i, 0], centers[i, 1], centers[i, 2],
                axes[i, 0], axes[i, 1], axes[i, 2], depth[i], clearance[i], cnoise, i, s, xi_at,
                eta_at, dt, c_st, c_sr, ends_p, ends_n, ends_r, entry_p, entry_n, entry_ratio,
                rot)
            centers[i, 0], centers[i, 1], centers[i, 2] = x, y, z
            axes[i, 0], axes[i, 1], axes[i, 2] = ax, ay, az
            depth[i] = d
            moved[i] = mv
            wrapped[i] = wr
        for i in range(m):  # beyond its bins' reach: tested one by one from now on
            if not is_listed[i]:
                dx = centers[i, 0] - binned[i, 0]
                dy = centers[i, 1] - binned[i, 1]
                dz = centers[i, 2] - binned[i, 2]
                if dx * dx + dy * dy + dz * dz > margin2:
                    listed[n_listed] = i
                    n_listed += 1
                    is_listed[i] = True
        # 2. Every robot's own move where it is feasible among the moved cells.
        for k in prange(n_rob):
            x, y, z = pos[k, 0], pos[k, 1], pos[k, 2]
            px, py, pz = ori[k, 0], ori[k, 1], ori[k, 2]
            start[k, 0], start[k, 1], start[k, 2] = x, y, z
            nx, ny, nz = propose_move(world, fp, x, y, z, px, py, pz, xi[k, s, 0], xi[k, s, 1],
                                      xi[k, s, 2], v_sp, dt, st)
            target[k, 0], target[k, 1], target[k, 2] = nx, ny, nz
            stuck[k] = not feasible_listed(world, nx, ny, nz, listed, n_listed)
            if not stuck[k]:
                pos[k, 0], pos[k, 1], pos[k, 2] = nx, ny, nz
            ori[k, 0], ori[k, 1], ori[k, 2] = turn_heading(
                px, py, pz, eta[k, s, 0], eta[k, s, 1], eta[k, s, 2], sr,
                w_max * dt * turns[k, 0], w_max * dt * turns[k, 1], w_max * dt * turns[k, 2])
        # 3. One by one, the robots whose move failed: a collision, or a cell on the robot.
        _settle_stuck(world, pos, start, target, stuck, old, depth, moved, wrapped, listed,
                      n_listed, found, pushes, collisions)
        for i in range(m):
            waits[i] += not moved[i]
            reentries[i] += wrapped[i]
    n_listed_io[0] = n_listed


class MovingCells:
    """The cells of a world as they move, and the control step that moves them with robots.

    Parameters
    ----------
    motion : CellMotion
        How the cells move (a moving kind, at least one cell).
    control_dt : float
        Control step, τ (sets the bins' margin).
    rng : Generator
        The cells' own noise (kept apart from the robots', so that the same seed moves the
        cells alike whichever controller flies).

    Attributes
    ----------
    centers, axes : ndarray, shape (M, 3)
        The cells now (advanced in place by :meth:`advance`).
    world : World
        A snapshot of the vessel with the cells now (copies, its own index): what the sensor,
        the global layer and the pictures look at. Rebuilt after every step.
    margin : float
        Bins' margin, a.
    """

    def __init__(self, motion: CellMotion, control_dt: float, rng: np.random.Generator):
        self.motion = motion
        self.rng = rng
        self.centers, self.axes = motion.initial()
        self.scales = motion.scales
        self.margin = max(motion.reach(control_dt), 0.5)
        self.world = self._snapshot()

    @classmethod
    def for_seed(cls, motion: CellMotion, control_dt: float, seed: int) -> "MovingCells":
        """The cells of a run of ``seed``, their noise from its own stream
        (:data:`CELL_STREAM`)."""
        return cls(motion, control_dt, np.random.default_rng([seed, CELL_STREAM]))

    def _snapshot(self) -> World:
        cells = Cells(self.centers.copy(), self.axes.copy(), self.scales.copy())
        return World(self.motion.world.vessel, cells, CellGrid.build(cells, margin=self.margin))

    def cells(self) -> Cells:
        """The cells now (copies)."""
        return self.motion.cells_at(self.centers, self.axes)

    def advance(self, fp, pos, ori, turns, xi, eta, v_sp: float, w_max: float, dt: float,
                st: float, sr: float, flow_scale: float = 1.0) -> MovingCounts:
        """One control step of the robots (pos, ori (N, 3), in place; world-frame ``turns``
        (N, 3); noise ξ, η (N, substeps, 3)) among the cells, which advance too. ``fp`` is the
        flow the robots feel this step; the cells feel theirs times ``flow_scale`` (a pulse)."""
        n_rob, n_sub = xi.shape[0], xi.shape[1]
        a: CellStepArgs = self.motion.step_args(dt, n_sub, self.rng, flow_scale)
        grid = self.world.grid
        live = kernels.world_arrays(
            self.motion.world.vessel.kernel_params(), centers=self.centers, axes=self.axes,
            scales=self.scales, bound_r2=np.ascontiguousarray(grid.bound_r2),
            **grid.kernel_bins()._asdict())
        binned = self.world.cells.centers
        m = len(self.scales)
        counts = MovingCounts(np.zeros(n_rob, np.int64), np.zeros(n_rob, np.int64),
                              np.zeros(m, np.int64), np.zeros(m, np.int64))
        listed = np.zeros(m, dtype=np.int64)
        n_listed = np.zeros(1, dtype=np.int64)
        # One thread: on the shared 2-core machine, waking a second thread for each of the
        # step's 300 parallel regions cost far more than it saved (256 robots, 720 cells:
        # ~100 ms a control step on two threads, ~12 on one). The parallel regions stay:
        # numba compiles their bodies better than plain loops (~48 ms as a plain function).
        with threads_for(0):
            advance_among_cells(
                live, fp, pos, ori, np.ascontiguousarray(turns, dtype=np.float64), xi, eta,
                v_sp, w_max, dt, st, sr, a.vessel, a.flow, a.advect, a.reentry, a.clearance,
                a.noise, a.xi_at, a.eta_at, a.st, a.sr, a.ends_p, a.ends_n, a.ends_r,
                a.entry_p, a.entry_n, a.entry_ratio, a.rot, binned, self.margin ** 2, listed,
                n_listed, *counts)
        self.world = self._snapshot()
        return counts


def moving_cells_for(scene, world: World, seed: int) -> "MovingCells | None":
    """The moving cells of ``world`` under ``scene``'s flow and ``rbc.motion`` for a run of
    ``seed``, or None when they stand still (a static kind, or no cells)."""
    motion = CellMotion.from_scene(scene, world)
    if not motion.moving:
        return None
    return MovingCells.for_seed(motion, scene.robot.control_dt, seed)
