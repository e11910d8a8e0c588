"""Registers ``microbot/GoalNav-v0`` with gymnasium, importing nothing heavy.

Two routes lead here:

- gymnasium 0.29 reads the ``gymnasium.envs`` entry point of the installed package at
  ``import gymnasium`` and calls :func:`register_envs` inside the ``microbot`` namespace, so
  ``gym.make("microbot/GoalNav-v0")`` needs no other import;
- gymnasium 1.x no longer reads entry points: importing :mod:`planner.train.env` (or
  :mod:`planner.train.sb3`, which imports it) registers the id, and so does the
  module-prefixed id ``gym.make("planner.train.env:microbot/GoalNav-v0")``.

This module is kept free of the simulator's imports (numba, the geometry) because gymnasium
0.29 imports it while gymnasium itself is still initialising.
"""

from __future__ import annotations

#: The gymnasium id of :class:`planner.train.env.MicrorobotGoalEnv`.
ENV_ID = "microbot/GoalNav-v0"

#: Where gymnasium finds the class (imported on the first ``gym.make``).
ENTRY_POINT = "planner.train.env:MicrorobotGoalEnv"


def register_envs() -> None:
    """Register :data:`ENV_ID` once (a second call is a no-op, without gymnasium's warning)."""
    # The registration module, not ``gymnasium.register``: under 0.29's plugin loader the
    # top-level names are not bound yet when this runs.
    from gymnasium.envs.registration import register, registry

    if ENV_ID not in registry:
        register(id=ENV_ID, entry_point=ENTRY_POINT)
