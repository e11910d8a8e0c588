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

from planner.sim.framed_sensor import framed_goal_vector
from planner.sim.sensor import goal_vector
from planner.local.observe import rebuild_frame

_FIELDS = (
    "img0", "img1", "pos0", "ori0", "pos1", "ori1", "action", "goal", "step", "length", "serial",
)
#: Fields written since the goal-aligned frame, the collision cost and the guide; a memory
#: saved before them reads back with e1 = 0 (unused in the authors' frame), no collisions and
#: no demonstrations.
_OPTIONAL_FIELDS = ("e10", "e11", "hits", "demo")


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
    frame0: tuple[np.ndarray, np.ndarray] | None = None
    """(e1, e2) of s, each (B, 3), when the memory keeps frames (goal-aligned frame)."""
    frame1: tuple[np.ndarray, np.ndarray] | None = None
    """(e1, e2) of s'."""
    demo: np.ndarray | None = None
    """(B,) float32: 1 where the action is a demonstration (the guide's) for this very goal
    (not relabelled), else 0."""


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
    frame : {'authors', 'goal-aligned'}
        The frame of the stored images. In the goal-aligned frame the frame vector e1 of
        each image is stored, and goal inputs for any (relabelled) goal are built in it.
    collision_cost : float
        Subtracted from the reward of a transition with at least one collision.
    """

    def __init__(self, capacity: int, sensor_width: int, reach: float, success_radius: float,
                 frame: str = "authors", collision_cost: float = 0.0):
        self.capacity = int(capacity)
        self.width = int(sensor_width)
        self.voxels = self.width**3
        self.reach = float(reach)
        self.radius = float(success_radius)
        self.frame = frame
        self.collision_cost = float(collision_cost)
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
        self.e10 = np.zeros((c, 3), np.float32)
        self.e11 = np.zeros((c, 3), np.float32)
        self.hits = np.zeros(c, np.int32)
        self.demo = np.zeros(c, np.uint8)
        self.inserted = 0

    def __len__(self) -> int:
        return min(self.inserted, self.capacity)

    def add_episode(self, img0, pos0, ori0, action, img1, pos1, ori1, goal,
                    e10=None, e11=None, hits=None, demo=None) -> None:
        """Store one finished episode of T transitions (arrays with leading axis T);
        ``e10``/``e11`` are the frames' e1 at s and s' (goal-aligned frame), ``hits`` the
        collisions of each step, ``demo`` whether each action was the guide's."""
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
        self.e10[idx] = 0.0 if e10 is None else e10
        self.e11[idx] = 0.0 if e11 is None else e11
        self.hits[idx] = 0 if hits is None else hits
        self.demo[idx] = 0 if demo is None else demo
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
            relabel[np.nonzero(relabel)[0][~valid]] = False  # kept its own goal
        demo = (self.demo[idx] > 0) & ~relabel
        dist = np.linalg.norm(self.pos1[idx] - goal, axis=1)
        reward = (dist <= self.radius).astype(np.float32)
        done = reward.copy()  # reaching the goal ends the episode
        if self.collision_cost:
            reward = reward - np.float32(self.collision_cost) * (self.hits[idx] > 0)
        if self.frame == "goal-aligned":
            batch = self._sample_framed(idx, goal, reward, done, rng, mirror)
            batch.demo = demo.astype(np.float32)
            return batch
        batch = Batch(
            img0=self._unpack(self.img0[idx]),
            goal0=goal_vector(self.pos0[idx], self.ori0[idx], goal, self.reach),
            action=self.action[idx].copy(),
            reward=reward,
            done=done,
            img1=self._unpack(self.img1[idx]),
            goal1=goal_vector(self.pos1[idx], self.ori1[idx], goal, self.reach),
        )
        batch.demo = demo.astype(np.float32)
        if mirror:
            mirror_batch(batch, self.ori0[idx], self.ori1[idx], rng)
        return batch

    def _sample_framed(self, idx, goal, reward, done, rng, mirror) -> Batch:
        """A batch in the stored frames: each image's own e1, so a relabelled goal reads as
        it would have from where the image was taken (with an e2 part, in general)."""
        p0 = self.ori0[idx].astype(np.float64)
        p1 = self.ori1[idx].astype(np.float64)
        f0 = rebuild_frame(p0, self.e10[idx])
        f1 = rebuild_frame(p1, self.e11[idx])
        batch = Batch(
            img0=self._unpack(self.img0[idx]),
            goal0=framed_goal_vector(self.pos0[idx], p0, *f0, goal, self.reach),
            action=self.action[idx].copy(),
            reward=reward,
            done=done,
            img1=self._unpack(self.img1[idx]),
            goal1=framed_goal_vector(self.pos1[idx], p1, *f1, goal, self.reach),
            frame0=f0,
            frame1=f1,
        )
        if mirror:
            mirror_framed(batch, rng)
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
                       for k in _FIELDS + _OPTIONAL_FIELDS},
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
            for k in _OPTIONAL_FIELDS:
                getattr(self, k)[:n] = data[k][:n] if k in data.files else 0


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


def mirror_framed(batch: Batch, rng: np.random.Generator) -> None:
    """The reflections of :func:`mirror_batch` for images in a stored frame (goal-aligned).

    Each with probability 1/2:

    - through the plane of p and e2 at s (normal n = e1): the reflected robot's frame is
      (p, e1, e2) at s and (Rp', −Re1', Re2') at s' (right-handed: Rp' × −Re1' = Re2'), so
      image axis 1, the goal's e1 entry and w1 change sign and p' is reflected — the
      authors' "side" mirror. The reflected goal lies on the −e1 side, which the frame never
      produces; it teaches the critic that Q is even in w1 where the scene is, so the actor
      learns no constant w1 bias (a bias in this frame always turns toward the goal, and
      overshoots: the weave);
    - through the horizontal plane (z → −z): frames (Rp, Re1, −Re2) at both states, so image
      axis 2, the goal's e2 entry, w2 and p_z change sign.
    """
    n = len(batch.action)
    side = rng.random(n) < 0.5
    if side.any():
        normal = batch.frame0[0][side].copy()
        batch.img0[side] = batch.img0[side][:, :, ::-1, :]
        batch.img1[side] = batch.img1[side][:, :, ::-1, :]
        batch.goal0[side, 1] *= -1
        batch.goal1[side, 1] *= -1
        q = batch.goal1[side, 3:].astype(np.float64)
        batch.goal1[side, 3:] = q - 2 * (q * normal).sum(axis=1, keepdims=True) * normal
        batch.action[side, 0] *= -1
        e1, e2 = batch.frame1
        for v, sign in ((e1, -1.0), (e2, 1.0)):
            q = v[side]
            v[side] = sign * (q - 2 * (q * normal).sum(axis=1, keepdims=True) * normal)
    flat = rng.random(n) < 0.5
    if flat.any():
        batch.img0[flat] = batch.img0[flat][:, :, :, ::-1]
        batch.img1[flat] = batch.img1[flat][:, :, :, ::-1]
        for g in (batch.goal0, batch.goal1):
            g[flat, 2] *= -1
            g[flat, 5] *= -1
        batch.action[flat, 1] *= -1
        for frame in (batch.frame0, batch.frame1):
            for v, sign in ((frame[0], 1.0), (frame[1], -1.0)):
                v[flat, 2] *= -1
                v[flat] *= sign
