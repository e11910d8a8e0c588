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

Units: lengths a, times τ, speeds a/τ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np
from numba import njit, prange

from planner.config import FlowSpec, RobotSpec
from planner.geometry.kernels import PARALLEL_MIN_ROBOTS, feasible, threads_for
from planner.geometry.world import World
from planner.sim.flow import flow_at, flow_params, flow_points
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
    """

    positions: np.ndarray
    orientations: np.ndarray
    collisions: np.ndarray
    time: float = 0.0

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
        return RobotState(
            self.positions.copy(), self.orientations.copy(), self.collisions.copy(), self.time
        )

    def __len__(self) -> int:
        return int(self.positions.shape[0])


@njit(cache=True, inline="always")
def _integrate(world, fp, pos, ori, xi, eta, v_sp, dt, st, sr, collisions, n, cx, cy, cz):
    """Robot n's substeps with the fixed steering increment (cx, cy, cz), in place."""
    n_sub = xi.shape[1]
    x, y, z = pos[n, 0], pos[n, 1], pos[n, 2]
    px, py, pz = ori[n, 0], ori[n, 1], ori[n, 2]
    hits = 0
    for s in range(n_sub):
        ux, uy, uz = flow_at(fp, world, x, y, z)
        nx = x + (v_sp * px + ux) * dt + st * xi[n, s, 0]
        ny = y + (v_sp * py + uy) * dt + st * xi[n, s, 1]
        nz = z + (v_sp * pz + uz) * dt + st * xi[n, s, 2]
        if feasible(world, nx, ny, nz):
            x, y, z = nx, ny, nz
        else:
            hits += 1
        # Rotational noise in the plane perpendicular to the current p.
        ex, ey, ez = eta[n, s, 0], eta[n, s, 1], eta[n, s, 2]
        dot = ex * px + ey * py + ez * pz
        qx = px + cx + sr * (ex - dot * px)
        qy = py + cy + sr * (ey - dot * py)
        qz = pz + cz + sr * (ez - dot * pz)
        inv = 1.0 / math.sqrt(qx * qx + qy * qy + qz * qz)
        px, py, pz = qx * inv, qy * inv, qz * inv
    pos[n, 0], pos[n, 1], pos[n, 2] = x, y, z
    ori[n, 0], ori[n, 1], ori[n, 2] = px, py, pz
    collisions[n] = hits


@njit(cache=True, parallel=True)
def _advance(world, fp, pos, ori, actions, xi, eta, v_sp, w_max, dt, st, sr, collisions):
    """One control step for every robot, in place. xi, eta: (N, substeps, 3) standard normals.

    Robots are independent and their noise is drawn beforehand, so the result does not depend
    on how the loop is split over threads."""
    for n in prange(pos.shape[0]):
        e1x, e1y, e2x, e2y, e2z = frame_scalar(ori[n, 0], ori[n, 1], ori[n, 2])
        w1, w2 = actions[n, 0], actions[n, 1]
        # The steering increment is fixed for the whole control step (frame held) [impl].
        cx = w_max * dt * (w1 * e1x + w2 * e2x)
        cy = w_max * dt * (w1 * e1y + w2 * e2y)
        cz = w_max * dt * (w2 * e2z)
        _integrate(world, fp, pos, ori, xi, eta, v_sp, dt, st, sr, collisions, n, cx, cy, cz)


@njit(cache=True, parallel=True)
def _advance_turns(world, fp, pos, ori, turns, xi, eta, v_sp, w_max, dt, st, sr, collisions):
    """As :func:`_advance`, the steering given as world-frame turn vectors w1 e1 + w2 e2."""
    for n in prange(pos.shape[0]):
        cx = w_max * dt * turns[n, 0]
        cy = w_max * dt * turns[n, 1]
        cz = w_max * dt * turns[n, 2]
        _integrate(world, fp, pos, ori, xi, eta, v_sp, dt, st, sr, collisions, n, cx, cy, cz)


class Simulator:
    """Steps N robots in one world, all with the same robot parameters and flow.

    Parameters
    ----------
    world : World
    robot : RobotSpec
    flow : FlowSpec
    """

    def __init__(self, world: World, robot: RobotSpec, flow: FlowSpec | None = None):
        self.world = world
        self.robot = robot
        self.flow = flow if flow is not None else FlowSpec()
        self._fp = flow_params(self.flow)
        self.dt = robot.control_dt / robot.substeps
        self._st = math.sqrt(2.0 * robot.d_t * self.dt)
        self._sr = math.sqrt(2.0 * robot.d_r * self.dt)

    def flow_velocity(self, points: np.ndarray) -> np.ndarray:
        """u(r) at points (N, 3), a/τ."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        return flow_points(self._fp, self.world.kernel_args(), pts)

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
        return self._run(_advance, state, act, rng)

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
        return self._run(_advance_turns, state, t, rng)

    def _run(self, kernel, state: RobotState, steer: np.ndarray, rng: RandomSource):
        n = len(state)
        xi, eta = self.draw_noise(n, rng)
        hits = np.zeros(n, dtype=np.int64)
        with threads_for(n, PARALLEL_MIN_ROBOTS):
            kernel(
                self.world.kernel_args(), self._fp, state.positions, state.orientations,
                np.ascontiguousarray(steer), np.ascontiguousarray(xi), np.ascontiguousarray(eta),
                self.robot.v_sp, self.robot.w_max, self.dt, self._st, self._sr, hits,
            )
        state.collisions += hits
        state.time += self.robot.control_dt
        return hits


def spawn_generators(seed: int, n: int) -> list[np.random.Generator]:
    """n independent per-robot streams from one seed (robot i always gets the same stream)."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]
