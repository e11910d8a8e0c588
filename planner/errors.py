"""User-facing errors.

Anything the user can fix (a scene file, an option, a model path) raises :class:`MicrobotError`;
the CLI turns it into a one-line message on stderr and exit code 2. Every other exception is a
bug in microbot.
"""


class MicrobotError(Exception):
    """A problem with the user's input, stated so that the user can fix it."""


class SceneError(MicrobotError):
    """A scene file or scene option is malformed or impossible."""


class PlacementError(MicrobotError):
    """Red blood cells could not be placed to the requested volume fraction."""


class PlanningError(MicrobotError):
    """A start or target is infeasible, unreachable or outside the lattice."""


class ModelError(MicrobotError):
    """A policy file is missing, corrupt, unsafe or built for another network."""


class LoopConfigError(MicrobotError, ValueError):
    """A knob of the hierarchical loop (:class:`planner.hierarchy.LoopConfig`) is out of range;
    the message starts with the knob as the command line spells the option, e.g.
    ``replan-every: must be >= 0 (got -1)``."""
