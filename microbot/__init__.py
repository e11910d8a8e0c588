"""microbot's command line (the Typer app in :mod:`microbot.main`).

Importing the package also registers the Gymnasium environment ``microbot/GoalNav-v0``, so
``gym.make("microbot:microbot/GoalNav-v0")`` works in a fresh interpreter with gymnasium 1.x
(which no longer reads entry points); registering imports nothing heavy.
"""

from microbot.quiet import install as _install_quiet

_install_quiet()  # before anything below can compile a kernel

from planner.train.registration import register_envs  # noqa: E402

register_envs()
