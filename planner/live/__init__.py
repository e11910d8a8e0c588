"""The planner in a lab's loop (docs/method.md §9, ``microbot serve``): tracked frames in,
steering commands out, one robot at a time (:class:`~planner.live.navigator.Navigator`)."""

from planner.live.frames import Frame, FrameError, parse_frame
from planner.live.navigator import Navigator

__all__ = ["Frame", "FrameError", "Navigator", "parse_frame"]
