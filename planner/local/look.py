"""Stage (a) of the local layer: from one sensor image, the sub-goal and whether the way to the
proxy is blocked (docs/method.md §4).

The global layer hands the local layer a proxy target it believes is in sight. Where the
global layer does not know the cells (``--global-map vessel``), or they have moved, a cell may
stand on the straight way, and a steering law that only bends its turn away from what it sees
can settle in a pocket between a cell and the wall from which every nearby way forward is
shut.

:class:`Look` reads nothing but the image (W³ voxels of edge U, in the robot's frame) and the
goal input (the proxy's offset in that frame, clipped to the sensor's reach W U / 2 and divided
by it), so it is a function of the policy's observation alone: training relabels a goal and
looks again, with no world at hand. For every robot it

1. tests the straight segment to the proxy: the way is **blocked** where the image's
   occupancy, trilinear between voxel centres, exceeds one half at a point of it (sampled at a
   quarter voxel; along an image axis that is voxel by voxel). This is the only blocked test of the
   local layer: the steering stage (:mod:`planner.local.stages`) flies greedy's turn where the
   way is clear, and the base law and the learned correction only where it is blocked;
2. with the detour on (``local_detour: sensor``), where the way is blocked, finds by Dijkstra
   over the free voxels (26 neighbours, edge lengths U, √2 U, √3 U) the shortest way from the
   robot's voxel to every free voxel v it can reach, and picks, among those on the image's
   faces or within U of the proxy, the one that minimises (way to v) + |proxy − v|: the route
   whose rest, beyond the image, is assumed open;
3. hands on, as the **sub-goal**, the last voxel along that route that the robot sees in a
   straight line (the same test as step 1; the route's first voxel at least, a step of the
   graph), so the robot flies the route's first leg as straight as the image allows. Without the detour the sub-goal is the proxy.

Both the segment test and the Dijkstra run compiled (:mod:`planner.local.look_kernels`), with
the answers of the numpy and scipy code they replaced (kept in the tests as references).

"Sees" is at the image's resolution: a segment whose voxels are all free may still graze an
inflated cell between voxel centres; the steering law bends round that. Segments are sampled
at a quarter voxel up to the reach (the way to the proxy); those to the image's corners, up to
√3 times longer, at proportionally coarser steps. With the detour on, a robot for which the
image shows no way at all — no free voxel beside it (a moving cell pressing it against an
end), its own voxel occupied, or no face of the image reachable — counts as clear and turns
plainly toward the proxy; without the detour it stays blocked. Where the proxy lies beyond
the reach, the rest |proxy − v| is taken to the clipped proxy, which the goal input holds.
"""

from __future__ import annotations

import numpy as np
from planner.geometry.neighbours import neighbour_offsets, offset_lengths
from planner.local.look_kernels import segments_seen, voxel_dijkstra, walk_back
from planner.local.repulsion import voxel_offsets


class Look:
    """Stage (a): the blocked test and the sub-goal, from the image and the goal input.

    Parameters
    ----------
    width : int
        W, voxels along each axis of the image, odd (the shipped policy's 11).
    pixel : float
        U, voxel edge, a (2.5).
    detour : bool
        Move the sub-goal onto the way round what blocks the straight way (module docstring,
        steps 2–3); False: the sub-goal is the proxy.
    """

    def __init__(self, width: int = 11, pixel: float = 2.5, detour: bool = True):
        self.width = int(width)
        self.pixel = float(pixel)
        self.detour = bool(detour)
        self.reach = 0.5 * self.width * self.pixel
        half = (self.width - 1) // 2
        self.centre_voxel = (half * self.width + half) * self.width + half
        # Voxel centre offsets in the image frame (p, e1, e2), a, shape (W³, 3).
        self.offsets = voxel_offsets(self.width, self.pixel).reshape(-1, 3)
        self.neighbours = np.ascontiguousarray(neighbour_offsets(), dtype=np.int64)
        self.neighbour_lengths = offset_lengths(self.neighbours, self.pixel)
        ijk = np.abs(np.arange(self.width) - half)
        i, j, k = np.meshgrid(ijk, ijk, ijk, indexing="ij")
        self.boundary = (np.maximum(np.maximum(i, j), k) == half).reshape(-1)
        # Points along a segment, as fractions of it: ≥ 4 per voxel edge of the longest one.
        self.fractions = np.linspace(0.0, 1.0, int(np.ceil(4 * self.reach / self.pixel)) + 1)

    def seen(self, free: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Whether the straight segments from the robot to image-frame points are free.

        Parameters
        ----------
        free : ndarray of bool, shape (N, W³)
        ends : ndarray, shape (N, M, 3)
            Segment ends in the image frame, a.

        Returns
        -------
        ndarray of bool, shape (N, M)
            No point of a segment (sampled at a quarter voxel) has an occupancy above one
            half: the image's occupancy trilinear between voxel centres, outside the image
            the voxels counted free. At a voxel centre it is the voxel itself, so a segment
            along an image axis is judged voxel by voxel; an oblique one by the voxels round
            each of its points, not by the nearest alone (a voxel whose centre lies up to
            half a diagonal off the segment).
        """
        ends = np.ascontiguousarray(ends, dtype=np.float64)
        out = np.empty(ends.shape[:2], dtype=np.bool_)
        segments_seen(np.ascontiguousarray(~free), ends, self.fractions, self.pixel,
                      self.width, out)
        return out

    def __call__(self, images: np.ndarray, goals: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """The sub-goals and the blocked mask.

        Parameters
        ----------
        images : ndarray of uint8 {0, 1}, shape (N, W, W, W)
            Sensor images (1: a voxel the robot centre cannot be in, the ``feasible`` rule).
        goals : ndarray, shape (N, 6)
            Goal inputs (docs/method.md §3): the proxy's offset in the image frame, clipped to
            the reach and divided by it, then p.

        Returns
        -------
        subgoals : ndarray of float32, shape (N, 6)
            Goal inputs of the sub-goals, in the same frame (``goals`` where the way is clear
            or the detour is off).
        blocked : ndarray of bool, shape (N,)
            Whether the straight way to the proxy is blocked in the image (and, with the
            detour, the image shows a way round it).
        """
        goals = np.asarray(goals, dtype=np.float32).reshape(-1, 6)
        n = len(goals)
        free = np.asarray(images).reshape(n, -1) == 0
        goal_local = goals[:, :3].astype(np.float64) * self.reach
        blocked = ~self.seen(free, goal_local[:, None, :])[:, 0]
        subgoals = goals.copy()
        rows = np.flatnonzero(blocked)
        if not self.detour or len(rows) == 0:
            return subgoals, blocked
        local, stay = self.route_ends(free[rows], goal_local[rows])
        blocked[rows[stay]] = False
        go = rows[~stay]
        size = np.linalg.norm(local[~stay], axis=1, keepdims=True)
        # Voxel centres lie within the reach's cube, not its sphere: clip as the goal input is.
        local = local[~stay] * np.minimum(1.0, self.reach / np.maximum(size, 1e-12))
        subgoals[go, :3] = (local / self.reach).astype(np.float32)
        return subgoals, blocked

    def route_ends(self, free: np.ndarray, goal_local: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Steps 2–3 for robots whose way is blocked.

        Parameters
        ----------
        free : ndarray of bool, shape (k, W³)
        goal_local : ndarray, shape (k, 3)
            Proxies in the image frame, a.

        Returns
        -------
        local : ndarray, shape (k, 3)
            The sub-goal in the image frame, a.
        stay : ndarray of bool, shape (k,)
            No way at all (no free voxel beside the robot): keep the proxy, way clear.
        """
        k = len(free)
        n_vox = self.width ** 3
        way = np.empty((k, n_vox))
        pred = np.empty((k, n_vox), dtype=np.int64)
        voxel_dijkstra(np.ascontiguousarray(free), self.centre_voxel, self.width,
                       self.neighbours, self.neighbour_lengths, way, pred)
        rest = np.linalg.norm(goal_local[:, None, :] - self.offsets[None], axis=-1)
        # Candidates: where the image ends (the rest beyond it is unknown, taken as open) and
        # beside the proxy; a voxel short of a cell on the straight line would tie with the
        # robot's own voxel otherwise.
        cost = np.where(self.boundary[None] | (rest < self.pixel), way + rest, np.inf)
        best = np.argmin(cost, axis=1)
        unreachable = ~np.isfinite(cost[np.arange(k), best])
        route = walk_back(pred, best)  # (k, L) flat voxels, best first
        ends = self.offsets[route]  # (k, L, 3)
        seen = self.seen(free, ends)
        # The route's first step is an edge of the free-voxel graph: taken even where the
        # straight segment to it skirts occupied voxels (a diagonal step past two walls).
        moved = route != self.centre_voxel
        first = np.where(moved.any(axis=1), moved.shape[1] - 1 - np.argmax(moved[:, ::-1], axis=1),
                         moved.shape[1] - 1)
        seen[np.arange(k), first] = True
        # First along the list (farthest along the route) that is seen; the robot's own voxel
        # (last) always is.
        pick = np.argmax(seen, axis=1)
        local = ends[np.arange(k), pick]
        stay = (np.linalg.norm(local, axis=1) < 1e-9) | unreachable
        return local, stay
