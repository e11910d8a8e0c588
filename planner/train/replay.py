"""Replay memory with hindsight relabelling ('future' strategy, Andrychowicz et al. 2017).

Episodes are written whole when they end, so each one occupies consecutive slots of a ring
buffer; a transition knows its step ``t`` within the episode and the episode's length, which
is all 'future' relabelling needs: the new goal is the position reached at a uniformly chosen
later step of the same episode. Sensor images are stored bit-packed (1 331 voxels → 167
bytes). Positions and orientations are kept so the goal input can be rebuilt, in the robot's
frame, for any relabelled goal.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.sim.sensor import goal_vector

_FIELDS = (
    "img0", "img1", "pos0", "ori0", "pos1", "ori1", "action", "goal", "step", "length", "serial",
)


@dataclass
class Batch:
    """A training minibatch (numpy). Images (B, W, W, W) uint8, goal inputs (B, 6) float32,
    actions (B, 2), rewards and terminal flags (B,) float32."""

    img0: np.ndarray
    goal0: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    done: np.ndarray
    img1: np.ndarray
    goal1: np.ndarray


class HindsightReplay:
    """Ring buffer of transitions with 'future' goal relabelling at sampling time.

    Parameters
    ----------
    capacity : int
        Transitions held.
    sensor_width : int
        W of the W³ sensor images.
    reach : float
        Sensor reach used to build goal inputs, a.
    success_radius : float
        Reward radius, a.
    """

    def __init__(self, capacity: int, sensor_width: int, reach: float, success_radius: float):
        self.capacity = int(capacity)
        self.width = int(sensor_width)
        self.voxels = self.width**3
        self.reach = float(reach)
        self.radius = float(success_radius)
        packed = (self.voxels + 7) // 8
        c = self.capacity
        self.img0 = np.zeros((c, packed), np.uint8)
        self.img1 = np.zeros((c, packed), np.uint8)
        self.pos0 = np.zeros((c, 3), np.float32)
        self.ori0 = np.zeros((c, 3), np.float32)
        self.pos1 = np.zeros((c, 3), np.float32)
        self.ori1 = np.zeros((c, 3), np.float32)
        self.action = np.zeros((c, 2), np.float32)
        self.goal = np.zeros((c, 3), np.float32)
        self.step = np.zeros(c, np.int32)
        self.length = np.zeros(c, np.int32)
        self.serial = np.full(c, -1, np.int64)  # insertion number; -1 = empty
        self.inserted = 0

    def __len__(self) -> int:
        return min(self.inserted, self.capacity)

    def add_episode(self, img0, pos0, ori0, action, img1, pos1, ori1, goal) -> None:
        """Store one finished episode of T transitions (arrays with leading axis T)."""
        t = len(action)
        if t == 0:
            return
        if t > self.capacity:
            raise ValueError("episode longer than the replay memory")
        idx = (self.inserted + np.arange(t)) % self.capacity
        self.img0[idx] = np.packbits(np.asarray(img0, np.uint8).reshape(t, -1), axis=1)
        self.img1[idx] = np.packbits(np.asarray(img1, np.uint8).reshape(t, -1), axis=1)
        self.pos0[idx], self.ori0[idx] = pos0, ori0
        self.pos1[idx], self.ori1[idx] = pos1, ori1
        self.action[idx] = action
        self.goal[idx] = np.broadcast_to(goal, (t, 3))
        self.step[idx] = np.arange(t)
        self.length[idx] = t
        self.serial[idx] = self.inserted + np.arange(t)
        self.inserted += t

    def _unpack(self, packed: np.ndarray) -> np.ndarray:
        flat = np.unpackbits(packed, axis=1, count=self.voxels)
        return flat.reshape(-1, self.width, self.width, self.width)

    def sample(self, batch_size: int, her_ratio: float, rng: np.random.Generator,
               mirror: bool = False) -> Batch:
        """Draw a minibatch; a fraction ``her_ratio`` gets a hindsight goal.

        ``mirror`` reflects transitions, each with probability 1/2, through two world planes
        that Eq. 1 and the sensor are symmetric under (see :func:`mirror_batch`), so that the
        critic cannot learn a spurious preference for turning one way.
        """
        n = len(self)
        idx = rng.integers(0, n, batch_size)
        goal = self.goal[idx].astype(np.float64)
        relabel = rng.random(batch_size) < her_ratio
        if relabel.any():
            r = idx[relabel]
            step, length = self.step[r], self.length[r]
            future = step + np.floor(rng.random(len(r)) * (length - step)).astype(np.int64)
            j = (r - step + future) % self.capacity
            valid = self.serial[j] == self.serial[r] - step + future  # not yet overwritten
            # A goal already within reach at s would have ended the episode before this
            # transition: not a transition of that task. (Without this, a robot circling on
            # the spot reaches every relabelled goal and the critic learns Q = 1 everywhere.)
            new = self.pos1[j]
            valid &= np.linalg.norm(new - self.pos0[r], axis=1) > self.radius
            goal[np.nonzero(relabel)[0][valid]] = new[valid]
        dist = np.linalg.norm(self.pos1[idx] - goal, axis=1)
        reward = (dist <= self.radius).astype(np.float32)
        batch = Batch(
            img0=self._unpack(self.img0[idx]),
            goal0=goal_vector(self.pos0[idx], self.ori0[idx], goal, self.reach),
            action=self.action[idx].copy(),
            reward=reward,
            done=reward.copy(),  # reaching the goal ends the episode
            img1=self._unpack(self.img1[idx]),
            goal1=goal_vector(self.pos1[idx], self.ori1[idx], goal, self.reach),
        )
        if mirror:
            mirror_batch(batch, self.ori0[idx], self.ori1[idx], rng)
        return batch

    # --- persistence ----------------------------------------------------------------------------

    def save(self, path: Path) -> None:
        """Write the memory to an .npz (no pickles), atomically."""
        from planner.util.atomic import atomic_path

        n = len(self)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(
                    fh,
                    inserted=np.int64(self.inserted),
                    capacity=np.int64(self.capacity),
                    width=np.int64(self.width),
                    **{k: getattr(self, k)[:n] if self.inserted <= self.capacity else getattr(self, k)
                       for k in _FIELDS},
                )

    def load(self, path: Path) -> None:
        with np.load(path, allow_pickle=False) as data:
            if int(data["width"]) != self.width:
                raise ValueError("replay memory was written for another sensor width")
            if int(data["capacity"]) != self.capacity:
                raise ValueError("replay memory was written with another capacity")
            self.inserted = int(data["inserted"])
            n = len(self)
            for k in _FIELDS:
                getattr(self, k)[:n] = data[k][:n]


def mirror_batch(batch: Batch, ori0: np.ndarray, ori1: np.ndarray,
                 rng: np.random.Generator) -> None:
    """Reflect transitions in place, each plane with probability 1/2.

    Both reflections fix the vertical, so the frame (p, e1, e2) of a reflected robot is the
    reflected frame up to signs, and the reflected transition is an exact transition of the
    reflected world:

    - through the vertical plane that contains p at s (normal n = e1(p)): sensor axis j and
      the e1 goal component change sign, as does w1; p at s stays, p at s' becomes its
      reflection ``p - 2 (p·n) n``;
    - through the horizontal plane (z → -z): sensor axis k, the e2 goal component, p_z and
      w2 change sign.
    """
    from planner.sim.frame import local_frame

    n = len(batch.action)
    side = rng.random(n) < 0.5
    if side.any():
        normal, _ = local_frame(ori0[side].astype(np.float64))
        p1 = ori1[side].astype(np.float64)
        batch.img0[side] = batch.img0[side][:, :, ::-1, :]
        batch.img1[side] = batch.img1[side][:, :, ::-1, :]
        batch.goal0[side, 1] *= -1
        batch.goal1[side, 1] *= -1
        batch.goal1[side, 3:] = p1 - 2 * (p1 * normal).sum(axis=1, keepdims=True) * normal
        batch.action[side, 0] *= -1
    flat = rng.random(n) < 0.5
    if flat.any():
        batch.img0[flat] = batch.img0[flat][:, :, :, ::-1]
        batch.img1[flat] = batch.img1[flat][:, :, :, ::-1]
        for g in (batch.goal0, batch.goal1):
            g[flat, 2] *= -1
            g[flat, 5] *= -1
        batch.action[flat, 1] *= -1
