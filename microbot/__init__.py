"""microbot's command line (the Typer app in :mod:`microbot.main`).

Importing the package also registers the Gymnasium environment ``microbot/GoalNav-v0``, so
``gym.make("microbot:microbot/GoalNav-v0")`` works in a fresh interpreter with gymnasium 1.x
(which no longer reads entry points); registering imports nothing heavy.
"""

from planner.train.registration import register_envs

register_envs()
