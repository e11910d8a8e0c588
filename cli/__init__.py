"""microbot's command line (the Typer app in :mod:`microbot.main`).

Importing the package also registers the Gymnasium environment ``microbot/GoalNav-v0``, so
``gym.make("microbot:microbot/GoalNav-v0")`` works in a fresh interpreter with gymnasium 1.x
(which no longer reads entry points); registering imports nothing heavy. Other packages'
warnings are hidden from the command line's users (:mod:`microbot.quiet`).
"""

from microbot.quiet import hide_library_warnings

hide_library_warnings()

from planner.train.registration import register_envs  # noqa: E402

register_envs()
