"""What a camera reports of the robots' positions (docs/method.md §1, ``robot.tracking``).

A lab does not know where its robot is; it tracks it. With ``noise`` σ, ``latency`` k and
``every`` m the camera measures the true centres every m control steps with Gaussian noise σ
(a, per axis), and each measurement reaches the controller k control steps after it was taken;
between measurements the last one is held. The simulation's truth is not touched: the
controllers and the re-planner read :meth:`Tracker.report`, the simulator steps the truth.

The noise comes from its own stream of the run's seed (:data:`TRACKING_STREAM`), so tracking
noise does not shift the robot's Brownian noise.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from planner.config.specs import TrackingSpec

#: Second word of the tracking noise's seed, ``[seed, TRACKING_STREAM]``.
TRACKING_STREAM = 0x7EAC


class Tracker:
    """The camera of N robots (module docstring).

    Parameters
    ----------
    spec : TrackingSpec
    seed : int
        The run's seed (the noise takes its own stream of it).

    Attributes
    ----------
    latest_step : int
        Control step at which the measurement :meth:`report` gave last was taken (-1 before any).
    """

    def __init__(self, spec: TrackingSpec, seed: int = 0):
        self.spec = spec
        self.rng = np.random.default_rng([int(seed), TRACKING_STREAM])
        # Measurements not yet delivered plus the one being held: (step taken, positions).
        self._queue: deque[tuple[int, np.ndarray]] = deque()
        self._held: tuple[int, np.ndarray] | None = None
        self.latest_step = -1

    def report(self, step: int, true_positions: np.ndarray) -> tuple[np.ndarray, int]:
        """What the controller sees at control step ``step`` (0: the start) of robots whose
        true centres are ``true_positions`` (N, 3), a: ``(positions (N, 3), step taken)``.

        Call once per control step, in order. The measurement of step 0 (the start, with its
        noise) is delivered at once: until the next one arrives, k steps later, it is what
        there is.
        """
        spec = self.spec
        truth = np.asarray(true_positions, dtype=np.float64).reshape(-1, 3)
        if step % spec.every == 0:
            seen = truth.copy()
            if spec.noise > 0:
                seen += spec.noise * self.rng.standard_normal(truth.shape)
            self._queue.append((int(step), seen))
        while self._queue and (self._queue[0][0] <= step - spec.latency or self._held is None):
            self._held = self._queue.popleft()
        taken, positions = self._held
        self.latest_step = taken
        return positions.copy(), taken
