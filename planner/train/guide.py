"""Privileged guides for the training tasks whose goal is hidden: demonstrations of the detour.

Two guides, each knowing what the actor sees only in its image:

- :func:`detour_directions`, for the occluded tasks (free space, one cell);
- :class:`PathGuide`, for the blocked tasks of a vessel (its cells): it flies the global
  layer's clearance-aware guide path round the cells, planned on the cells the training world
  holds, toward its ``sight`` proxies (docs/method.md §6) — what the robot would do if the
  global layer had imaged the cells, while the actor is trained for a global layer that did
  not.

An occluded task (:func:`planner.train.tasks.sample_occluded`) hides the goal behind one
roughly face-on cell. The actor sees the cell only in its image; the guide *knows* the cell
(centre c, scale s) and flies round its rim:

    l = (g − c) / |g − c|            the side of the cell the goal is on
    v = r − c,  v⊥ = v − (v·l) l     where the robot is, across that line
    R = 4 s + 1 + margin             the inflated cell's radius and a margin, a

- while the robot is short of the cell's far side, ``v·l < R / 2``, and within ``R`` of the
  line through c along l, it turns toward the rim point ``c + R v̂⊥ + (R / 2) l`` on its own
  side (v̂⊥ any unit vector ⊥ l when it is on the line);
- otherwise it turns toward the goal.

Each turn is greedy's deadbeat turn (:func:`planner.local.steering.turn_toward`), in the
robot's own frame (p, e1, e2). Episodes flown by the guide (with the rollout's exploration
noise) go to the replay memory marked as demonstrations: DDPG learns from them off-policy, and
the actor loss may add a Q-filtered behaviour-cloning term on them (Nair et al. 2018,
:func:`planner.train.update.policy_loss`). The guide only trains; it never flies in use.
"""

from __future__ import annotations

import numpy as np

from planner.errors import PlanningError
from planner.global_planner.planner import GlobalPlanner
from planner.global_planner.waypoints import ProxyWaypoints

#: Clearance kept beyond the inflated cell's rim, a (chosen on noisy occluded tasks:
#: docs/method.md §5).
GUIDE_MARGIN = 4.0


def detour_directions(positions: np.ndarray, goals: np.ndarray, centres: np.ndarray,
                      scales: np.ndarray, margin: float = GUIDE_MARGIN) -> np.ndarray:
    """Where the guide wants to fly, world frame, shape (N, 3) (module docstring).

    Parameters
    ----------
    positions, goals, centres : ndarray, shape (N, 3)
        Robot centres, goals and occluding cell centres, a.
    scales : ndarray, shape (N,)
        Cell scales s (8 s a across).
    margin : float
        Clearance beyond the inflated rim, a.
    """
    r = np.asarray(positions, dtype=np.float64)
    g = np.asarray(goals, dtype=np.float64)
    c = np.asarray(centres, dtype=np.float64)
    radius = 4.0 * np.asarray(scales, dtype=np.float64) + 1.0 + margin
    line = g - c
    line /= np.maximum(np.linalg.norm(line, axis=1, keepdims=True), 1e-12)
    v = r - c
    along = (v * line).sum(axis=1)
    across = v - along[:, None] * line
    size = np.linalg.norm(across, axis=1)
    # On the line itself any side will do: a fixed one, perpendicular to l.
    fallback = np.cross(line, np.where(np.abs(line[:, :1]) < 0.9, [[1.0, 0.0, 0.0]],
                                       [[0.0, 1.0, 0.0]]))
    side = np.where((size > 1e-6)[:, None], across / np.maximum(size, 1e-12)[:, None],
                    fallback / np.linalg.norm(fallback, axis=1, keepdims=True))
    blocked = (along < 0.5 * radius) & (size < radius)
    rim = c + radius[:, None] * side + 0.5 * radius[:, None] * line
    return np.where(blocked[:, None], rim - r, g - r)


#: The proxy rule's look-ahead ℓ the path guide flies with, a (docs/method.md §6's default).
GUIDE_LOOKAHEAD = 12.0
#: The path guide's Dijkstra stops this many times the task's straight-line length (plus
#: 10 a) from the goal: a detour round a few cells is far shorter.
GUIDE_SEARCH = 2.5


class PathGuide:
    """The global layer's guide for the robots of one training vessel, one path per robot.

    Parameters
    ----------
    world : World
        The training world with its cells (rebuild the guide when they are placed afresh).
    lookahead : float
        ℓ of the proxies, a.
    """

    def __init__(self, world, lookahead: float = GUIDE_LOOKAHEAD):
        self.world = world
        self.lookahead = float(lookahead)
        self.planner = GlobalPlanner.build(world, 1.0)
        self.proxies: dict[int, ProxyWaypoints] = {}

    def start(self, slot: int, start: np.ndarray, goal: np.ndarray) -> bool:
        """Plan robot ``slot``'s path from ``start`` to ``goal`` (a); False (and no guide for
        it) where the lattice has no path, e.g. a goal sealed off by cells."""
        self.proxies.pop(slot, None)
        try:
            target = self.planner.snap(goal, "target")
            limit = GUIDE_SEARCH * float(np.linalg.norm(np.subtract(goal, start))) + 10.0
            path = self.planner.guide_path(start, target, limit=limit)
        except PlanningError:
            return False
        self.proxies[slot] = ProxyWaypoints(path, self.lookahead, clear=self.world.feasible)
        return True

    def directions(self, slots: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Where robots ``slots`` (each with a path) want to fly, world frame, (n, 3): toward
        their proxy target from ``positions`` (n, 3), a."""
        return np.stack([self.proxies[int(s)].update(r) - r for s, r in zip(slots, positions)])
