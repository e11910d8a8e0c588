"""Proxy waypoints (docs/method.md §6): the moving target the local layer steers toward.

Asked once per control step with the robot's position, :class:`ProxyWaypoints` returns the
*proxy target*: the first point of the remaining path at least ``lookahead`` ℓ (default 12 a,
inside the sensor's 13.75 a reach) from the robot, or the final target when that is nearer.

The path is densified to points at most ``resolution`` (default 0.5 a) apart so the proxy moves
smoothly. Progress along the path is tracked monotonically: each step the progress index moves
to the dense point closest to the robot among those at or ahead of it, within ``window`` a of
arc length. The proxy index is monotone too: it never moves back along the path, so the proxy
targets advance monotonically (a robot pushed backward by noise keeps steering at the same
proxy, which is then even farther than ℓ).

For the hierarchical loop: :attr:`distance_to_path` says how far the robot strays,
:meth:`stalled` whether it stopped making progress, and :meth:`replace_path` installs a
re-planned path (from :meth:`GlobalPlan.replan`). Lengths in a.
"""

from __future__ import annotations

from collections import deque
from typing import Callable, Optional

import numpy as np


def densify(points: np.ndarray, resolution: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Points along a polyline at most ``resolution`` a apart, and their arc lengths.

    Parameters
    ----------
    points : ndarray, shape (K, 3)
        Polyline vertices, a.
    resolution : float
        Largest gap between consecutive output points, a.

    Returns
    -------
    dense : ndarray, shape (M, 3)
        Includes every input vertex.
    arc : ndarray, shape (M,)
        Arc length from the first point, a (non-decreasing).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) < 2:
        return pts.copy(), np.zeros(len(pts))
    seg = np.diff(pts, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    pieces = np.maximum(np.ceil(seg_len / resolution).astype(np.int64), 1)
    owner = np.repeat(np.arange(len(seg)), pieces)
    frac = (np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces)) / pieces[owner]
    dense = np.concatenate([pts[owner] + frac[:, None] * seg[owner], pts[-1:]])
    start_arc = np.concatenate([[0.0], np.cumsum(seg_len)])
    arc = np.concatenate([start_arc[owner] + frac * seg_len[owner], start_arc[-1:]])
    return dense, arc


class ProxyWaypoints:
    """Proxy targets along a path, one query per control step.

    Parameters
    ----------
    path : ndarray, shape (K, 3)
        The path to follow, start to final target, a (usually ``GlobalPlan.guide``).
    lookahead : float
        ℓ, a: the proxy is the first remaining path point at least this far from the robot.
    resolution : float
        Densification step, a.
    window : float, optional
        Arc length ahead of the current progress searched for the closest path point, a;
        default ``max(2 ℓ, 10)``. A robot that leaps farther along the path in one step than
        this is tracked over several steps.
    history : int
        Progress values remembered for :meth:`stalled`.
    clear : callable, optional
        ``clear(points (P, 3)) -> bool (P,)``, e.g. ``World.feasible``. When given, a proxy
        the robot cannot reach in a straight line (a cell between them) is replaced by the
        farthest path point between the robot's progress and that proxy that it can: a blind
        controller then slides around the cell instead of pushing into it (a target within ℓ
        behind a cell would otherwise hold it there for good). Off by default: the
        docs/method.md §6 proxy.

    Attributes
    ----------
    lookahead, resolution, window : float
    """

    #: Sampling step of the straight-line test toward the proxy, a (an inflated cell is at
    #: least 3 a thick, so no cell slips between two samples).
    SIGHT_STEP = 0.5
    #: Segments tested together when searching back for the farthest one in sight.
    SIGHT_BATCH = 8

    def __init__(self, path: np.ndarray, lookahead: float = 12.0, resolution: float = 0.5,
                 window: Optional[float] = None, history: int = 1000,
                 clear: Optional[Callable[[np.ndarray], np.ndarray]] = None):
        self.clear = clear
        if lookahead <= 0:
            raise ValueError(f"lookahead must be > 0 a (got {lookahead})")
        if resolution <= 0:
            raise ValueError(f"resolution must be > 0 a (got {resolution})")
        self.lookahead = float(lookahead)
        self.resolution = float(resolution)
        self.window = float(window) if window is not None else max(2.0 * self.lookahead, 10.0)
        self._history_len = int(history)
        self.replace_path(path)

    # --- path ---------------------------------------------------------------------------------

    def replace_path(self, path: np.ndarray) -> None:
        """Follow a new path (e.g. after a re-plan) from its start; progress history resets.

        Parameters
        ----------
        path : ndarray, shape (K, 3), K >= 1
            New path, a; its first point should be (near) the robot.
        """
        pts = np.asarray(path, dtype=float).reshape(-1, 3)
        if len(pts) == 0:
            raise ValueError("a path needs at least one point")
        self._dense, self._arc = densify(pts, self.resolution)
        self._progress = 0
        self._proxy = 0
        self._distance = float("nan")
        self._history: deque = deque(maxlen=self._history_len)
        self.replans = getattr(self, "replans", -1) + 1

    @property
    def path(self) -> np.ndarray:
        """The densified path, shape (M, 3), a."""
        return self._dense

    @property
    def arc(self) -> np.ndarray:
        """Arc length of each dense point from the path's start, shape (M,), a."""
        return self._arc

    @property
    def target(self) -> np.ndarray:
        """The final target (last path point), shape (3,), a."""
        return self._dense[-1]

    @property
    def length(self) -> float:
        """Total path length, a."""
        return float(self._arc[-1])

    # --- per-step query -----------------------------------------------------------------------

    def update(self, position: np.ndarray) -> np.ndarray:
        """Advance the progress to the robot's position and return the proxy target.

        Parameters
        ----------
        position : ndarray, shape (3,)
            Robot centre, a.

        Returns
        -------
        ndarray, shape (3,)
            The proxy target, a (a copy).
        """
        r = np.asarray(position, dtype=float).reshape(3)
        dense, arc = self._dense, self._arc
        last = len(dense) - 1
        i0 = self._progress
        i1 = int(np.searchsorted(arc, arc[i0] + self.window, side="right"))
        ahead = dense[i0:max(i1, i0 + 1)]
        d = np.linalg.norm(ahead - r, axis=1)
        k = int(np.argmin(d))
        self._progress = i0 + k
        self._distance = float(d[k])
        self._history.append(float(arc[self._progress]))

        ell = self.lookahead
        if np.linalg.norm(dense[last] - r) < ell:
            self._proxy = last
            return self._in_sight(r, last)
        # Points closer along the path than ℓ - distance are closer than ℓ in space (triangle
        # inequality), so the search can start past them.
        skip = int(np.searchsorted(arc, arc[self._progress] + ell - self._distance, side="left"))
        s = max(self._progress, self._proxy, min(skip, last))
        chunk = 256
        while s <= last:
            e = min(s + chunk, last + 1)
            far = np.nonzero(np.linalg.norm(dense[s:e] - r, axis=1) >= ell)[0]
            if far.size:
                self._proxy = s + int(far[0])
                return self._in_sight(r, self._proxy)
            s = e
            chunk *= 2
        self._proxy = last
        return self._in_sight(r, last)

    def _in_sight(self, r: np.ndarray, index: int) -> np.ndarray:
        """``path[index]``, or with :attr:`clear` the farthest path point up to it that the
        robot at ``r`` reaches in a straight line (the proxy index itself stays monotone)."""
        dense = self._dense
        if self.clear is None or self._segments_clear(r, dense[index:index + 1])[0]:
            return dense[index].copy()
        lo = self._progress
        # Every candidate segment is sampled as finely as the longest one, as one batch would
        # be; searching back from the proxy in small batches then finds the same farthest
        # clear point without testing the (usually many) nearer ones.
        samples = self._samples(np.linalg.norm(dense[lo:index] - r, axis=1).max(initial=0.0))
        hi = index
        while hi > lo:
            a = max(lo, hi - self.SIGHT_BATCH)
            good = self._segments_clear(r, dense[a:hi], samples)
            if good.any():
                return dense[a + int(np.flatnonzero(good)[-1])].copy()
            hi = a
        return dense[index].copy()  # wedged: nothing in sight, keep pushing for the proxy

    def _samples(self, span: float) -> int:
        return max(int(np.ceil(span / self.SIGHT_STEP)), 1)

    def _segments_clear(self, r: np.ndarray, ends: np.ndarray,
                        samples: Optional[int] = None) -> np.ndarray:
        """Whether each straight segment r → ends[m] is clear, bool (M,): one batch test of
        ``samples`` points per segment (default: at most SIGHT_STEP apart on the longest)."""
        if len(ends) == 0:
            return np.zeros(0, dtype=bool)
        n = samples or self._samples(float(np.linalg.norm(ends - r, axis=1).max()))
        t = np.arange(1, n + 1) / n
        pts = r + t[None, :, None] * (ends - r)[:, None, :]
        ok = np.asarray(self.clear(pts.reshape(-1, 3)), dtype=bool).reshape(len(ends), n)
        return ok.all(axis=1)

    # --- state for the hierarchical loop -----------------------------------------------------

    @property
    def proxy(self) -> np.ndarray:
        """The last proxy target returned, shape (3,), a."""
        return self._dense[self._proxy].copy()

    @property
    def proxy_index(self) -> int:
        """Index of the last proxy in :attr:`path` (non-decreasing between re-plans)."""
        return self._proxy

    @property
    def progress_index(self) -> int:
        """Index of the dense point the robot was last matched to (non-decreasing)."""
        return self._progress

    @property
    def progress(self) -> float:
        """Arc length reached along the path, a (non-decreasing between re-plans)."""
        return float(self._arc[self._progress])

    @property
    def remaining(self) -> float:
        """Arc length from the progress point to the final target, a."""
        return float(self._arc[-1] - self._arc[self._progress])

    @property
    def distance_to_path(self) -> float:
        """Distance from the last position to its matched path point, a (nan before update)."""
        return self._distance

    @property
    def finished(self) -> bool:
        """Whether the proxy is the final target."""
        return self._proxy == len(self._dense) - 1

    def advance(self, steps: int) -> float:
        """Progress gained over the last ``steps`` updates, a (less history: since the start)."""
        h = self._history
        if not h:
            return 0.0
        steps = max(int(steps), 1)
        back = h[-steps - 1] if len(h) > steps else h[0]
        return float(h[-1] - back)

    def stalled(self, steps: int = 50, min_advance: float = 2.0) -> bool:
        """Whether the robot gained less than ``min_advance`` a along the path in ``steps``
        updates (False until that many updates have been seen since the last re-plan)."""
        if len(self._history) <= steps:
            return False
        return self.advance(steps) < min_advance

    def strayed(self, tolerance: float = 6.0) -> bool:
        """Whether the robot is farther than ``tolerance`` a from the path."""
        return bool(self._distance > tolerance)
