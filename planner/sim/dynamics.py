"""Eq. 1: an active Brownian robot that steers its propulsion direction (docs/method.md §1).

Motion model, integrated for ``substeps`` Euler–Maruyama steps of ``dt = control_dt /
substeps`` per control step, the action ``(w1, w2) ∈ [-1, 1]²`` held throughout:

    r ← r + (v_sp p + u(r)) dt + sqrt(2 D_t dt) ξ                         ξ ~ N(0, I3)
    p ← normalise(p + w_max (w1 e1 + w2 e2) dt + sqrt(2 D_r dt) (I - p pᵀ) η)   η ~ N(0, I3)

- ``(e1, e2)`` is the local frame (:mod:`planner.sim.frame`) of p *at the start of the control
  step*, held through it [impl] (:meth:`Simulator.step`, the authors' frame, as ``simulate
  --actions`` types it); a controller with its own frame passes the world-frame turn vector
  ``w1 e1 + w2 e2`` instead (:meth:`Simulator.step_turns`); the rotational noise is projected on the plane perpendicular
  to the *current* p at every substep, so ``<p(t)·p(0)> = exp(-2 D_r t)``.
- ``w_max = v_sp / r_vw``: the tightest turn has radius r_vw.
- Collisions (SI 3.2): a substep that would put the centre where it is not feasible (closer
  than 1 a to the wall, an end or any cell) leaves r where it was and counts one collision;
  p still turns.
- A pulsatile flow (``flow.pulsatile``) is held through each control step at the pulse's mean
  over that step (:meth:`Simulator.flow_factor`), for the robots and the moving cells alike.
- Among moving cells (:mod:`planner.sim.moving_cells`, ``Simulator(..., cells=)``) the cells
  take their substeps with the robots, and a cell that sweeps over a robot carries it (a push)
  or waits, so the robot centre stays feasible after every substep.

Units: lengths a, times τ, speeds a/τ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence, Union

import numpy as np
from numba import njit, prange

from planner.config import FlowSpec, RobotSpec
from planner.geometry.kernels import PARALLEL_MIN_ROBOTS, feasible_inline, threads_for
from planner.geometry.world import World
from planner.sim.flow import flow_at, flow_params, flow_points, scaled_flow
from planner.sim.frame import frame_scalar

RandomSource = Union[np.random.Generator, Sequence[np.random.Generator]]


@dataclass
class RobotState:
    """State of N robots.

    Attributes
    ----------
    positions : ndarray, shape (N, 3)
        Centres r, a.
    orientations : ndarray, shape (N, 3)
        Unit propulsion directions p.
    collisions : ndarray of int64, shape (N,)
        Collisions counted so far (one per reverted substep).
    time : float
        Simulated time, τ.
    pushes : ndarray of int64, shape (N,)
        Substeps in which a moving cell carried the robot (:mod:`planner.sim.moving_cells`).
    """

    positions: np.ndarray
    orientations: np.ndarray
    collisions: np.ndarray
    time: float = 0.0
    pushes: Optional[np.ndarray] = None

    def __post_init__(self) -> None:
        if self.pushes is None:
            self.pushes = np.zeros(len(self.positions), dtype=np.int64)

    @staticmethod
    def create(positions, orientations) -> "RobotState":
        pos = np.array(positions, dtype=np.float64, ndmin=2, copy=True)
        ori = np.array(orientations, dtype=np.float64, ndmin=2, copy=True)
        ori = np.broadcast_to(ori, pos.shape).copy()
        norm = np.linalg.norm(ori, axis=1, keepdims=True)
        if np.any(norm == 0) or not np.all(np.isfinite(norm)):
            raise ValueError("orientations must be non-zero finite vectors")
        return RobotState(pos, ori / norm, np.zeros(len(pos), dtype=np.int64))

    def copy(self) -> "RobotState":
        return RobotState(self.positions.copy(), self.orientations.copy(),
                          self.collisions.copy(), self.time, self.pushes.copy())

    def __len__(self) -> int:
        return int(self.positions.shape[0])


@njit(cache=True, inline="always")
def propose_move(world, fp, x, y, z, px, py, pz, xi0, xi1, xi2, v_sp, dt, st):
    """Where one substep of Eq. 1 takes a robot centre (before any collision test)."""
    ux, uy, uz = flow_at(fp, world, x, y, z)
    return (x + (v_sp * px + ux) * dt + st * xi0,
            y + (v_sp * py + uy) * dt + st * xi1,
            z + (v_sp * pz + uz) * dt + st * xi2)


@njit(cache=True, inline="always")
def turn_heading(px, py, pz, eta0, eta1, eta2, sr, cx, cy, cz):
    """One substep of p: the steering increment (cx, cy, cz), then rotational noise in the
    plane perpendicular to the current p, renormalised."""
    dot = eta0 * px + eta1 * py + eta2 * pz
    qx = px + cx + sr * (eta0 - dot * px)
    qy = py + cy + sr * (eta1 - dot * py)
    qz = pz + cz + sr * (eta2 - dot * pz)
    inv = 1.0 / math.sqrt(qx * qx + qy * qy + qz * qz)
    return qx * inv, qy * inv, qz * inv


@njit(cache=True, inline="always")
def robot_substep(world, fp, x, y, z, px, py, pz, xi0, xi1, xi2, eta0, eta1, eta2, v_sp, dt, st,
                  sr, cx, cy, cz):
    """One Euler–Maruyama substep of one robot (the module docstring's update) with the fixed
    steering increment (cx, cy, cz) and the standard normals ξ, η of this substep.

    Returns the new centre and p, and whether the move was reverted (a collision).
    """
    nx, ny, nz = propose_move(world, fp, x, y, z, px, py, pz, xi0, xi1, xi2, v_sp, dt, st)
    hit = not feasible_inline(world, nx, ny, nz)
    if not hit:
        x, y, z = nx, ny, nz
    px, py, pz = turn_heading(px, py, pz, eta0, eta1, eta2, sr, cx, cy, cz)
    return x, y, z, px, py, pz, hit


@njit(cache=True, inline="always")
def _integrate(world, fp, pos, ori, xi, eta, v_sp, dt, st, sr, collisions, n, cx, cy, cz):
    """Robot n's substeps with the fixed steering increment (cx, cy, cz), in place."""
    n_sub = xi.shape[1]
    x, y, z = pos[n, 0], pos[n, 1], pos[n, 2]
    px, py, pz = ori[n, 0], ori[n, 1], ori[n, 2]
    hits = 0
    for s in range(n_sub):
        x, y, z, px, py, pz, hit = robot_substep(
            world, fp, x, y, z, px, py, pz, xi[n, s, 0], xi[n, s, 1], xi[n, s, 2],
            eta[n, s, 0], eta[n, s, 1], eta[n, s, 2], v_sp, dt, st, sr, cx, cy, cz)
        hits += hit
    pos[n, 0], pos[n, 1], pos[n, 2] = x, y, z
    ori[n, 0], ori[n, 1], ori[n, 2] = px, py, pz
    collisions[n] = hits


@njit(cache=True, parallel=True)
def _advance_turns(world, fp, pos, ori, turns, xi, eta, v_sp, w_max, dt, st, sr, collisions):
    """One control step for every robot, in place, each steered by its world-frame turn vector
    w1 e1 + w2 e2 (N, 3), held for the step [impl]. xi, eta: (N, substeps, 3) standard normals.

    Robots are independent and their noise is drawn beforehand, so the result does not depend
    on how the loop is split over threads."""
    for n in prange(pos.shape[0]):
        cx = w_max * dt * turns[n, 0]
        cy = w_max * dt * turns[n, 1]
        cz = w_max * dt * turns[n, 2]
        _integrate(world, fp, pos, ori, xi, eta, v_sp, dt, st, sr, collisions, n, cx, cy, cz)


@njit(cache=True)
def turns_from_actions(ori, actions):
    """World-frame turn vectors w1 e1 + w2 e2 (N, 3) of actions (N, 2) in the authors' frame of
    each p (N, 3), taken at the start of the control step: how :meth:`Simulator.step` steers."""
    out = np.empty((ori.shape[0], 3))
    for n in range(ori.shape[0]):
        e1x, e1y, e2x, e2y, e2z = frame_scalar(ori[n, 0], ori[n, 1], ori[n, 2])
        w1, w2 = actions[n, 0], actions[n, 1]
        out[n, 0] = w1 * e1x + w2 * e2x
        out[n, 1] = w1 * e1y + w2 * e2y
        out[n, 2] = w2 * e2z
    return out


class Simulator:
    """Steps N robots in one world, all with the same robot parameters and flow.

    Parameters
    ----------
    world : World
    robot : RobotSpec
    flow : FlowSpec
    cells : MovingCells, optional
        Cells that move (:mod:`planner.sim.moving_cells`): every step then moves them with
        the robots, substep by substep, and :attr:`world` becomes the snapshot of the cells
        after it. Without, the world's cells stand still.

    Attributes
    ----------
    world : World
        The world now (with moving cells, a new snapshot after every step).
    """

    def __init__(self, world: World, robot: RobotSpec, flow: FlowSpec | None = None,
                 cells=None):
        self.cells = cells
        self.world = cells.world if cells is not None else world
        self.last_counts = None
        """What the last step among moving cells did (:class:`MovingCounts`), else None."""
        self.robot = robot
        self.flow = flow if flow is not None else FlowSpec()
        self._fp = flow_params(self.flow, self.world.vessel)
        self.dt = robot.control_dt / robot.substeps
        self._st = math.sqrt(2.0 * robot.d_t * self.dt)
        self._sr = math.sqrt(2.0 * robot.d_r * self.dt)

    def flow_velocity(self, points: np.ndarray, time: float | None = None) -> np.ndarray:
        """u(r) at points (N, 3), a/τ: the steady flow, or with ``time`` (τ) a pulsatile flow
        as the control step from ``time`` flies it (:meth:`flow_factor`)."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        fp = self._fp if time is None else scaled_flow(self._fp, self.flow_factor(time))
        return flow_points(fp, self.world.kernel_args(), pts)

    def flow_factor(self, time: float) -> float:
        """The pulse's scale of the flow over the control step that starts at ``time`` (τ):
        the mean of ``1 + A sin(2π t / T)`` over it (1 for a steady flow). Held through the
        step's substeps, so a uniform flow's displacement over the step is exact."""
        return self.flow.factor(time, self.robot.control_dt)

    def draw_noise(self, n_robots: int, rng: RandomSource) -> tuple[np.ndarray, np.ndarray]:
        """Standard normals (ξ, η), each (N, substeps, 3), for one control step.

        With one Generator the batch draws together; with one Generator per robot each robot
        draws from its own stream, so a robot's trajectory does not depend on the batch size.
        """
        k = self.robot.substeps
        if not self.robot.noise:
            z = np.zeros((n_robots, k, 3))
            return z, z
        if isinstance(rng, np.random.Generator):
            draws = rng.standard_normal((n_robots, k, 6))
        else:
            if len(rng) != n_robots:
                raise ValueError(f"need {n_robots} generators, got {len(rng)}")
            draws = np.stack([g.standard_normal((k, 6)) for g in rng])
        return draws[:, :, :3], draws[:, :, 3:]

    def step(self, state: RobotState, actions: np.ndarray, rng: RandomSource) -> np.ndarray:
        """Advance every robot one control step in place.

        Parameters
        ----------
        state : RobotState
        actions : ndarray, shape (N, 2)
            ``(w1, w2)`` in the authors' frame of p (docs/method.md §1), clipped to [-1, 1].
        rng : Generator or sequence of Generator

        Returns
        -------
        ndarray of int64, shape (N,)
            Collisions during this control step.
        """
        n = len(state)
        act = np.clip(np.asarray(actions, dtype=np.float64).reshape(n, 2), -1.0, 1.0)
        turns = turns_from_actions(state.orientations, act)
        if self.cells is not None:
            return self._run_among_cells(turns, state, rng)
        return self._run(_advance_turns, state, turns, rng)

    def step_turns(self, state: RobotState, turns: np.ndarray, rng: RandomSource) -> np.ndarray:
        """Advance every robot one control step, steering by world-frame turn vectors.

        The way a controller with its own frame (the goal-aligned one, docs/method.md §1)
        steers: ``turns = w1 e1 + w2 e2`` in its frame (e1, e2 ⊥ p), held for the step.

        Parameters
        ----------
        state : RobotState
        turns : ndarray, shape (N, 3)
            World-frame turn vectors, perpendicular to each p; their length is the action's
            |w| (1: a turn rate of w_max). Used as given (no clipping).
        rng : Generator or sequence of Generator

        Returns
        -------
        ndarray of int64, shape (N,)
            Collisions during this control step.
        """
        n = len(state)
        t = np.asarray(turns, dtype=np.float64).reshape(n, 3)
        if self.cells is not None:
            return self._run_among_cells(t, state, rng)
        return self._run(_advance_turns, state, t, rng)

    def _run_among_cells(self, turns: np.ndarray, state: RobotState, rng: RandomSource):
        xi, eta = self.draw_noise(len(state), rng)
        factor = self.flow_factor(state.time)
        counts = self.cells.advance(
            scaled_flow(self._fp, factor), state.positions, state.orientations, turns,
            np.ascontiguousarray(xi), np.ascontiguousarray(eta), self.robot.v_sp,
            self.robot.w_max, self.dt, self._st, self._sr, flow_scale=factor)
        self.world = self.cells.world
        state.collisions += counts.collisions
        state.pushes += counts.pushes
        state.time += self.robot.control_dt
        self.last_counts = counts
        return counts.collisions

    def _run(self, kernel, state: RobotState, steer: np.ndarray, rng: RandomSource):
        n = len(state)
        xi, eta = self.draw_noise(n, rng)
        hits = np.zeros(n, dtype=np.int64)
        with threads_for(n, PARALLEL_MIN_ROBOTS):
            kernel(
                self.world.kernel_args(), scaled_flow(self._fp, self.flow_factor(state.time)),
                state.positions, state.orientations,
                np.ascontiguousarray(steer), np.ascontiguousarray(xi), np.ascontiguousarray(eta),
                self.robot.v_sp, self.robot.w_max, self.dt, self._st, self._sr, hits,
            )
        state.collisions += hits
        state.time += self.robot.control_dt
        return hits


def spawn_generators(seed: int, n: int) -> list[np.random.Generator]:
    """n independent per-robot streams from one seed (robot i always gets the same stream)."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]
