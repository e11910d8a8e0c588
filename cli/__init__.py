"""microbot's command line (the Typer app in :mod:`microbot.main`).

Importing the package also registers the Gymnasium environment ``microbot/GoalNav-v0``, so
``gym.make("microbot:microbot/GoalNav-v0")`` works in a fresh interpreter with gymnasium 1.x
(which no longer reads entry points); registering imports nothing heavy: where gymnasium is not
loaded yet the id is registered right after its import
(:func:`planner.train.registration.register_when_imported`), so a command-line run that never
touches gymnasium does not import it. Other packages'
warnings are hidden from the command line's users (:mod:`microbot.quiet`).

``microbot.Navigator`` is :class:`planner.live.Navigator`, the planner in a lab's loop that
``microbot serve`` wraps (loaded on first use: the command line does not pay for it).
"""

from microbot.quiet import hide_library_warnings

hide_library_warnings()

from planner.train.registration import register_when_imported  # noqa: E402

register_when_imported()


def __getattr__(name: str):
    if name == "Navigator":
        from planner.live import Navigator

        return Navigator
    raise AttributeError(f"module 'microbot' has no attribute {name!r}")
