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

:func:`register_when_imported` is what ``import microbot`` calls: gymnasium's own import takes
~0.1–0.2 s, which every command-line run would otherwise pay for an id that only ``gym.make``
reads (and ``gym.make`` needs gymnasium imported anyway).
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys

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


def register_when_imported() -> None:
    """Register :data:`ENV_ID` now if gymnasium is loaded, else right after it is imported.

    Either way ``gym.make("microbot/GoalNav-v0")`` finds the id, but a process that never
    imports gymnasium (a command-line run) does not pay for importing it.
    """
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(f, _AfterImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterImport("gymnasium", register_envs))


class _AfterImport(importlib.abc.MetaPathFinder):
    """Runs ``then()`` once the top-level module ``name`` has executed; finds nothing itself.

    It stays on ``sys.meta_path`` until the module really runs: a mere probe
    (``importlib.util.find_spec("gymnasium")``) must not use it up.
    """

    def __init__(self, name: str, then) -> None:
        self.name = name
        self.then = then
        self.busy = False

    def find_spec(self, fullname, path=None, target=None):
        if fullname != self.name or self.busy:
            return None
        self.busy = True  # the real finders below locate the module
        try:
            spec = importlib.util.find_spec(fullname)
        finally:
            self.busy = False
        loader = getattr(spec, "loader", None)
        if loader is None or not hasattr(loader, "exec_module"):
            return spec
        run = loader.exec_module

        def exec_module(module) -> None:
            run(module)
            if self in sys.meta_path:
                sys.meta_path.remove(self)
            self.then()

        # The loader itself is kept (its resource readers and the module's __loader__ stay
        # gymnasium's own); only this spec's loader runs the callback after the module.
        loader.exec_module = exec_module
        return spec
