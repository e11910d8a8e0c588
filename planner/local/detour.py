"""A local detour: the sub-goal that the sensor's own image says to fly toward.

The global layer hands the local layer a proxy target it believes is in sight. Where the
global layer does not know the cells (``--global-map vessel``), or they have moved, a cell may
stand on the straight way, and a controller that only bends its turn away from what it sees
(the potential field, the residual actor) can settle in a pocket between a cell and the wall
from which every nearby way forward is shut (docs/method.md §4).

The detour looks at the same field of view as the sensor (W³ voxels of edge U, the
``feasible`` rule: a voxel is free where a robot centre may be) in a frame whose first axis
points at the proxy, and:

1. if every voxel the straight segment to the proxy (clipped to the sensor's reach W U / 2)
   passes through is free, hands the proxy on unchanged (and :class:`DetouredController` asks
   for the controller's plain, greedy turn toward it);
2. otherwise finds, by Dijkstra over the free voxels (26 neighbours, edge lengths U, √2 U,
   √3 U), the shortest way from the robot's voxel to every free voxel v it can reach, and picks,
   among those on the image's faces or within U of the proxy, the one that minimises (way to
   v) + |proxy − v|: the route whose rest, beyond the image, is assumed open;
3. hands on, as the sub-goal, the last voxel along that route that the robot sees in a
   straight line (the same voxel test as step 1), so the robot flies the route's first leg as
   straight as the image allows.

"Sees" is at the image's resolution: a segment whose voxels are all free may still graze an
inflated cell between voxel centres; the controller flying it bends round that as before.
It knows nothing the sensor does not: no cell outside the W U cube, nothing of the global
layer's map. It is memoryless, like the controllers it serves.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from planner.geometry.neighbours import neighbour_offsets, offset_lengths
from planner.geometry.world import World
from planner.local.repulsion import voxel_offsets
from planner.sim.frame import local_frame
from planner.sim.sensor import Sensor


def _neighbour_template(width: int, pixel: float):
    """Edges of the W³ voxel lattice, 26 neighbours: (src, dst, length a), each (E,)."""
    idx = np.arange(width ** 3).reshape(width, width, width)
    offsets = neighbour_offsets()
    src, dst = [], []
    for di, dj, dk in offsets:  # 26 slices, once per detour
        a = idx[max(0, -di):width - max(0, di), max(0, -dj):width - max(0, dj),
                max(0, -dk):width - max(0, dk)]
        b = idx[max(0, di):width + min(0, di), max(0, dj):width + min(0, dj),
                max(0, dk):width + min(0, dk)]
        src.append(a.ravel())
        dst.append(b.ravel())
    length = np.repeat(offset_lengths(offsets, pixel), [len(s) for s in src])
    return np.concatenate(src), np.concatenate(dst), length


class LocalDetour:
    """Sub-goals on the shortest way through the free voxels of the sensor's field of view.

    Parameters
    ----------
    world : World
        The world the sensor looks at (moving cells: pass each step's snapshot to
        :meth:`subgoals`).
    width : int
        W, voxels along each axis, odd (the shipped policy's 11).
    pixel : float
        U, voxel edge, a (2.5).
    """

    def __init__(self, world: World, width: int = 11, pixel: float = 2.5):
        self.sensor = Sensor(world, width, pixel, rule="feasible")
        self.width = int(width)
        self.pixel = float(pixel)
        self.reach = 0.5 * self.width * self.pixel
        half = (self.width - 1) // 2
        self._centre = (half * self.width + half) * self.width + half
        # Voxel centre offsets in the image frame (p, e1, e2), a, shape (W³, 3).
        self._offsets = voxel_offsets(self.width, self.pixel).reshape(-1, 3)
        self._src, self._dst, self._length = _neighbour_template(self.width, self.pixel)
        ijk = np.abs(np.arange(self.width) - half)
        i, j, k = np.meshgrid(ijk, ijk, ijk, indexing="ij")
        self._boundary = (np.maximum(np.maximum(i, j), k) == half).reshape(-1)
        # Points along a segment, as fractions of it: ≥ 4 per voxel edge of the longest one.
        self._fractions = np.linspace(0.0, 1.0, int(np.ceil(4 * self.reach / self.pixel)) + 1)

    def _voxel_of(self, local: np.ndarray) -> np.ndarray:
        """Flat voxel index of image-frame points (..., 3) a, -1 outside the image."""
        half = (self.width - 1) // 2
        ijk = np.rint(local / self.pixel).astype(np.int64) + half
        inside = np.all((ijk >= 0) & (ijk < self.width), axis=-1)
        flat = (ijk[..., 0] * self.width + ijk[..., 1]) * self.width + ijk[..., 2]
        return np.where(inside, flat, -1)

    def _seen(self, free: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Whether the straight segments from the robot to image-frame points are free.

        free : (N, W³) bool; ends : (N, M, 3) a. Returns (N, M) bool: every voxel a segment
        passes through (sampled at a quarter voxel) is free; points outside the image count
        as free (the image says nothing there).
        """
        pts = ends[:, :, None, :] * self._fractions[None, None, :, None]
        vox = self._voxel_of(pts)
        rows = np.arange(len(free))[:, None, None]
        ok = np.where(vox >= 0, free[rows, np.maximum(vox, 0)], True)
        return ok.all(axis=-1)

    def subgoals(self, positions: np.ndarray, targets: np.ndarray,
                 world: World | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The targets to fly toward now.

        Parameters
        ----------
        positions : ndarray, shape (N, 3)
            Robot centres, a.
        targets : ndarray, shape (N, 3)
            The proxies the global layer hands on, a.
        world : World, optional
            The world now, when it is not the one given at construction.

        Returns
        -------
        subgoals : ndarray, shape (N, 3)
            World positions, a: ``targets`` where the way is clear, else a voxel centre on
            the detour.
        blocked : ndarray of bool, shape (N,)
            Whether the image shows the straight way to the target blocked and a way round
            it (the sub-goal is then on that way).
        """
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        targets = np.broadcast_to(np.asarray(targets, dtype=np.float64).reshape(-1, 3),
                                  positions.shape)
        offset = targets - positions
        dist = np.linalg.norm(offset, axis=1)
        p = np.where(dist[:, None] > 1e-9, offset / np.maximum(dist, 1e-12)[:, None],
                     np.array([0.0, 0.0, 1.0]))
        images = self.sensor.images(positions, p, world)
        free = images.reshape(len(positions), -1) == 0
        # The proxy in the image frame is (|offset|, 0, 0); clipped to the reach.
        along = np.minimum(dist, self.reach)
        clipped = np.zeros((len(positions), 1, 3))
        clipped[:, 0, 0] = along
        blocked = ~self._seen(free, clipped)[:, 0]
        out = np.array(targets, dtype=np.float64)
        rows = np.flatnonzero(blocked)
        if len(rows) == 0:
            return out, blocked
        goal_local = np.zeros((len(rows), 3))
        goal_local[:, 0] = dist[rows]
        n_vox = self.width ** 3
        live = free[rows]
        keep = live[:, self._src] & live[:, self._dst]
        base = (np.arange(len(rows)) * n_vox)[:, None]
        src = (base + self._src[None])[keep]
        dst = (base + self._dst[None])[keep]
        weight = np.broadcast_to(self._length, keep.shape)[keep]
        graph = csr_matrix((weight, (src, dst)), shape=(len(rows) * n_vox,) * 2)
        way, pred = dijkstra(graph, directed=True, indices=base[:, 0] + self._centre,
                             min_only=True, return_predecessors=True)[:2]
        way = way.reshape(len(rows), n_vox)
        rest = np.linalg.norm(goal_local[:, None, :] - self._offsets[None], axis=-1)
        # Candidates: where the image ends (the rest beyond it is unknown, taken as open) and
        # beside the proxy; a voxel short of a cell on the straight line would tie with the
        # robot's own voxel otherwise.
        cost = np.where(self._boundary[None] | (rest < self.pixel), way + rest, np.inf)
        best = np.argmin(cost, axis=1)
        unreachable = ~np.isfinite(cost[np.arange(len(rows)), best])
        # Walk each route back from its best voxel to the robot, all robots in lockstep.
        routes = [best + base[:, 0]]
        node = routes[0]
        for _ in range(n_vox):
            prev = pred[node]
            node = np.where(prev >= 0, prev, node)
            if np.all(prev < 0):
                break
            routes.append(node)
        route = np.stack(routes, axis=1) - base  # (k, L) flat voxels, best first
        ends = self._offsets[route]  # (k, L, 3)
        seen = self._seen(free[rows], ends)
        # First along the list (farthest along the route) that is seen; the robot's own voxel
        # (last) always is.
        pick = np.argmax(seen, axis=1)
        local = ends[np.arange(len(rows)), pick]
        e1, e2 = local_frame(p[rows])
        out[rows] = (positions[rows] + local[:, :1] * p[rows] + local[:, 1:2] * e1
                     + local[:, 2:] * e2)
        # A route that starts and ends at the robot (no free voxel beside it, e.g. a moving
        # cell pressing it against an end): the image shows no way at all; keep the proxy and
        # count the way as clear, so the controller turns plainly toward it.
        stay = (np.linalg.norm(local, axis=1) < 1e-9) | unreachable
        out[rows[stay]] = targets[rows[stay]]
        blocked[rows[stay]] = False
        return out, blocked


class DetouredController:
    """Any controller, flown toward :class:`LocalDetour`'s sub-goals where the image shows
    the way to its target blocked, and on greedy's plain turn toward the target where not.

    Where the straight way is free there is nothing to sense: the wrapped controller is asked
    for its *plain* action (``plain`` mask: greedy's turn; for a residual policy the action its
    ``clear`` gate gives with nothing on the way, through the SI 3.5 mapping), so the field's
    repulsion and the learned correction act only on the way round what blocks it.

    Parameters
    ----------
    inner : controller
        Anything with ``act(positions, orientations, targets, plain=None) -> actions (N, 2)``
        (the controllers of :mod:`planner.local.controllers`).
    sim : Simulator
        Its simulator: the detour looks at ``sim.world``, the cells where they are now.
    width, pixel : int, float
        The field of view (the policy's sensor, or the shipped 11 voxels of 2.5 a).

    Attributes
    ----------
    detour_steps : int
        Robot-steps so far in which a sub-goal on the way round was flown.
    """

    def __init__(self, inner, sim, width: int = 11, pixel: float = 2.5):
        self.inner = inner
        self.sim = sim
        self.detour = LocalDetour(sim.world, width, pixel)
        self.name = inner.name
        self.detour_steps = 0

    def act(self, positions: np.ndarray, orientations: np.ndarray,
            targets: np.ndarray) -> np.ndarray:
        """The inner controller's actions (N, 2) toward this step's sub-goals."""
        subgoals, blocked = self.detour.subgoals(positions, targets, self.sim.world)
        self.detour_steps += int(np.count_nonzero(blocked))
        return self.inner.act(positions, orientations, subgoals, plain=~blocked)
