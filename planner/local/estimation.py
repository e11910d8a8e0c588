"""What the controller believes of where the robot is and of the flow it swims in
(docs/method.md §1, ``--flow-knowledge``).

The orientation p is known at every step: it is what the actuation sets. Positions arrive from
a tracker (:mod:`planner.sim.tracking`): noisy, k steps late, every m steps. From them:

- **position now**: the last measurement r_j (taken at step j) carried forward over the steps
  since by what the robot was told to do, dead reckoning with the flow it knows::

      r̂_n = r_j + Σ_{s=j}^{n-1} (v_sp p̄_s + û) Δt        p̄_s = (p_s + p_{s+1}) / 2

  (a Smith predictor: with latency k the controller steers from where the robot is now, not
  from where it was k steps ago; wall contacts in those k steps are not known to it);
- **flow** ``estimated``: the mean over the last :data:`FLOW_WINDOW` steps of measurements of
  the observed velocity minus the propulsion::

      û = (r_j − r_i) / ((j − i) Δt) − v_sp mean_{s ∈ [i, j)} p̄_s

  with i the oldest measurement at most :data:`FLOW_WINDOW` steps before the newest j. Its
  lag is about half the window plus the tracker's latency (0.1 τ + k Δt at the defaults); its
  noise about √2 σ / (W Δt) from the tracker and √(2 D_t / (W Δt)) from the Brownian motion
  per axis (≈ 5 a/τ at σ 0.5 a, W 10: a few per cent of v_sp). Where the robot presses on a
  wall or a cell, the missing motion reads as flow against it. Before two measurements it is
  zero (still fluid assumed); until the window fills it spans what there is.
- ``exact``: the true flow at the believed position (handed in by the caller, which owns the
  flow model); ``none``: zero.

Lengths a, times τ, speeds a/τ.
"""

from __future__ import annotations

from collections import deque

import numpy as np

#: What the controllers may be told of the flow (``--flow-knowledge``).
FLOW_KNOWLEDGE = ("exact", "estimated", "none")

#: Control steps of measurements the flow estimate spans (0.2 τ at Δt = 0.02 τ).
FLOW_WINDOW = 10


class Estimator:
    """Believed positions and estimated flow of N robots (module docstring), in time: the same
    for the simulated loop (a measurement per control step) and for a lab's frames at any rate
    (:mod:`planner.live`).

    Parameters
    ----------
    v_sp : float
        Propulsion speed, a/τ.
    window_tau : float
        Time the flow estimate spans, τ (:data:`FLOW_WINDOW` control steps).
    """

    def __init__(self, v_sp: float, window_tau: float):
        self.v_sp = float(v_sp)
        self.window = float(window_tau)
        self._measured: deque[tuple[float, np.ndarray]] = deque()
        # Headings flown: (t0, t1, p̄ (N, 3)), oldest first, since the oldest measurement kept.
        self._flown: deque[tuple[float, float, np.ndarray]] = deque()

    def reset(self) -> None:
        """Forget every measurement and heading (a new run)."""
        self._measured.clear()
        self._flown.clear()

    @property
    def measured(self) -> bool:
        """Whether any measurement has come."""
        return bool(self._measured)

    def measure(self, time: float, positions: np.ndarray) -> None:
        """A measurement taken at ``time`` (τ): positions (N, 3), a. One not newer than the
        last is ignored (a held measurement delivered again)."""
        time = float(time)
        if self._measured and time <= self._measured[-1][0]:
            return
        self._measured.append((time, np.asarray(positions, dtype=np.float64).reshape(-1, 3)))
        # Keep the newest measurement at least a window old (a tolerance, so that measurements
        # a whole number of steps apart span exactly the window, not one step more).
        edge = time - self.window + 1e-9 * max(1.0, self.window)
        while len(self._measured) > 1 and self._measured[1][0] <= edge:
            self._measured.popleft()
        oldest = self._measured[0][0]
        while self._flown and self._flown[0][1] <= oldest:
            self._flown.popleft()

    def flew(self, t0: float, t1: float, before: np.ndarray, after: np.ndarray) -> None:
        """From ``t0`` to ``t1`` (τ) the headings turned from ``before`` to ``after`` (N, 3)."""
        if t1 <= t0:
            return
        p = np.asarray(before, dtype=np.float64) + np.asarray(after, dtype=np.float64)
        p = p / np.maximum(np.linalg.norm(p, axis=1, keepdims=True), 1e-12)
        self._flown.append((float(t0), float(t1), p.reshape(-1, 3)))

    def _propulsion(self, ta: float, tb: float, n: int) -> np.ndarray:
        """∫ v_sp p̄ dt over [ta, tb] (N, 3), a, from the headings flown (none where no
        heading was recorded)."""
        total = np.zeros((n, 3))
        for t0, t1, p in self._flown:
            overlap = min(t1, tb) - max(t0, ta)
            if overlap > 0:
                total += overlap * p
        return self.v_sp * total

    def flow(self) -> np.ndarray:
        """û (N, 3), a/τ: the ``estimated`` flow, zero before two measurements.

        Until the window fills, the estimate spans what there is: a one-step difference is
        noisy (~12 a/τ per axis from the Brownian motion alone), but on ``estimated-flow``
        waiting for half a window instead, still fluid assumed meanwhile, cost 9 % more
        steps at 0.8 v_sp (75.5 median against 69.5)."""
        n = self._measured[-1][1].shape[0] if self._measured else 1
        if len(self._measured) < 2:
            return np.zeros((n, 3))
        (ti, r_i), (tj, r_j) = self._measured[0], self._measured[-1]
        return (r_j - r_i - self._propulsion(ti, tj, len(r_j))) / (tj - ti)

    def position(self, time: float, flow: np.ndarray) -> np.ndarray:
        """r̂ (N, 3), a: where the robots are believed to be at ``time`` (τ), the last
        measurement carried forward with the headings flown since and the flow ``flow``
        (N, 3)."""
        tj, r_j = self._measured[-1]
        if time <= tj:
            return r_j.copy()
        u = np.broadcast_to(np.asarray(flow, dtype=np.float64).reshape(-1, 3), r_j.shape)
        return r_j + self._propulsion(tj, time, len(r_j)) + u * (time - tj)
