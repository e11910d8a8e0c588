"""A classical sensing baseline: greedy's turn plus an artificial potential field on the image.

The robot wants the direction (docs/method.md §8)

    push = Σ_v  (1/ρ_v − 1/ρ_0) / ρ_v² · (−v̂)     over occupied voxels with ρ_v < ρ_0
    d    = ĝ + k_rep · (push − (push·p̂) p̂)

where ĝ is the unit direction to the proxy target, v the offset of an occupied voxel centre
from the robot (a, in the local frame (p, e1, e2) of the sensor), ρ_v = |v|, ρ_0 the range of
the repulsion and p̂ the direction being steered (Khatib's potential; the 1/ρ² makes near
voxels dominate). It then turns toward d exactly as the greedy controller turns toward ĝ
(:func:`planner.local.steering.turn_toward`): the whole remaining angle in one control step,
saturated along the turn's own direction. With an empty image it *is* greedy.

The image is the sensor's ``feasible`` rule (docs/method.md §3): a voxel is occupied where a
robot centre would not be feasible (inflated cells, the wall with its 1 a clearance, beyond an
end), so the field is built from exactly what blocks the robot.

Two choices make the textbook field work for a robot that always moves at v_sp and can turn
by up to w_max·control_dt (2 rad) in one step:

- Voxels behind the robot (negative forward offset) are left out: it cannot run into them and
  pushing away from them only slows the turn toward the target.
- Only the part of the push across the heading steers (the component along p̂ is dropped).
  A robot that cannot slow down gains nothing from being pushed back, and with the full push
  a deadbeat turn reverses in front of a face-on cell, flies off, turns back and reverses
  again. On the 36 training runs below, the full push arrived 28 times at the draft's gains
  (12, 6 a) and 31 times at the chosen ones, weaving 0.80 and 0.90 rad per step, with mean
  time ratios 1.84 and 2.31; across the heading only: 31 arrivals, 0.66 rad, 1.94.

Gains (:class:`PotentialGains`) were tuned once, on the training vessels only (R 50, 25, 12,
L 100, 10 % cells, cell layouts 1–4, noise seeds 0–2, ``--global-map vessel``, budget 300
steps), never on the evaluation suites; the choice is the most arrivals, then the lowest mean
time ratio, over k_rep ∈ {4, 8, 12, 16, 24} × ρ_0 ∈ {5, 6.5, 8, 10, 12} a::

    .venv/bin/python benchmarks/tune_potential.py

chose k_rep = 16, ρ_0 = 6.5 a: 31 of 36 arrivals (R 50: 12/12, R 25: 11/12, R 12: 8/12), mean
time ratio 1.94 (1.44, 1.55, 2.83), 0.66 rad per step; k_rep = 12, ρ_0 = 10 a tied on
arrivals at 1.95. The greedy controller (k_rep = 0, blind) arrives in 10 of the 36 (7, 3, 0).
"""

from __future__ import annotations

import numpy as np

from planner.local.repulsion import PotentialGains, push_table
from planner.local.steering import effective_direction, turn_toward
from planner.sim.dynamics import Simulator
from planner.sim.frame import to_local
from planner.sim.sensor import Sensor


class PotentialController:
    """Greedy's turn toward the proxy, bent away from the occupied voxels of the sensor image.

    Parameters
    ----------
    sim : Simulator
        The world, robot and flow.
    width, pixel : int, float
        The sensor (the shipped policy's: 11 voxels of 2.5 a).
    gains : PotentialGains
    """

    name = "potential"

    def __init__(self, sim: Simulator, width: int = 11, pixel: float = 2.5,
                 gains: PotentialGains = PotentialGains()):
        self.sim = sim
        self.robot = sim.robot
        self.sensor = Sensor(sim.world, width, pixel, rule="feasible")
        self.gains = gains
        # Per voxel: the push it gives when occupied, k_rep included, shape (W³, 3).
        self._push = push_table(width, pixel, gains)

    def desired_local(self, images: np.ndarray, goal_local: np.ndarray) -> np.ndarray:
        """Desired directions d in the local frame, (N, 3).

        Parameters
        ----------
        images : ndarray, shape (N, W, W, W)
            Sensor images (``feasible`` rule).
        goal_local : ndarray, shape (N, 3)
            Target offsets in the local frame, a.
        """
        g = goal_local / np.maximum(np.linalg.norm(goal_local, axis=1, keepdims=True), 1e-12)
        push = images.reshape(len(images), -1).astype(np.float64) @ self._push
        return g + push

    def act(self, positions: np.ndarray, orientations: np.ndarray,
            targets: np.ndarray, plain: np.ndarray | None = None) -> np.ndarray:
        """Actions (N, 2) for robots at ``positions`` (N, 3) heading ``orientations`` (N, 3)
        toward ``targets`` (N, 3); robots in ``plain`` (N,) bool, optional (the local
        detour's mask), get no push: greedy's turn."""
        turn = self.robot.w_max * self.robot.control_dt  # rad per step at |w| = 1
        if turn <= 0:
            return np.zeros((len(positions), 2))
        flow = self.sim.flow_velocity(positions)
        p_f, _ = effective_direction(orientations, flow, self.robot.v_sp)
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        sensed = (np.ones(len(positions), dtype=bool) if plain is None
                  else ~np.asarray(plain, dtype=bool))
        # A plain robot's image would be zeroed anyway (no push): it is not taken.
        images = np.zeros((len(positions),) + (self.sensor.width,) * 3, dtype=np.uint8)
        images[sensed] = self.sensor.images(positions[sensed], p_f[sensed], self.sim.world)
        return turn_toward(self.desired_local(images, to_local(targets - positions, p_f)), turn)
