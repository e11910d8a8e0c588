"""What a lab's tracker sends, checked: one frame per line of ``microbot serve``.

A frame is a JSON object ``{"t": τ, "position": [x, y, z], "orientation": [px, py, pz]}``
with, optionally, ``"target"`` (a new target: re-plan to it), ``"cells"`` (cell records as
``microbot scene --json`` prints them: cells the tracker sees, added to the known map) and
``"flow"`` (the flow measured at the robot, a/τ). Lengths a, times τ.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from planner.config import CellSpec
from planner.config.scene_file import parse_cell_records
from planner.errors import SceneError

#: The keys a frame may carry.
FRAME_KEYS = ("t", "position", "orientation", "target", "cells", "flow")


class FrameError(ValueError):
    """A frame that cannot be used; the message names the key (``position: expected 3
    finite numbers``)."""


@dataclass(frozen=True)
class Frame:
    """One checked frame (module docstring)."""

    t: float
    position: np.ndarray
    """(3,), a."""
    orientation: np.ndarray
    """(3,), unit."""
    target: Optional[np.ndarray] = None
    """(3,), a, or None (keep the target)."""
    cells: tuple[CellSpec, ...] = ()
    flow: Optional[np.ndarray] = None
    """(3,), a/τ, or None (as ``--flow-knowledge`` says)."""


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or \
            not math.isfinite(float(value)):
        raise FrameError(f"{key}: expected a finite number (got {value!r})")
    return float(value)


def _vector(value: Any, key: str) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise FrameError(f"{key}: expected [x, y, z], 3 finite numbers (got {value!r})")
    return np.array([_number(v, f"{key}[{i}]") for i, v in enumerate(value)])


def parse_frame(data: Any) -> Frame:
    """A :class:`Frame` from a decoded JSON value.

    Raises
    ------
    FrameError
        Not an object, an unknown key, a missing ``t``/``position``/``orientation``, a value
        that is not finite or of the wrong length, a zero orientation, bad cell records.
    """
    if not isinstance(data, dict):
        raise FrameError(f"a frame is a JSON object {{\"t\", \"position\", \"orientation\"}} "
                         f"(got {type(data).__name__})")
    unknown = [k for k in data if k not in FRAME_KEYS]
    if unknown:
        raise FrameError(f"{unknown[0]}: unknown key; a frame has {', '.join(FRAME_KEYS)}")
    for key in ("t", "position", "orientation"):
        if key not in data:
            raise FrameError(f"{key}: missing")
    t = _number(data["t"], "t")
    position = _vector(data["position"], "position")
    p = _vector(data["orientation"], "orientation")
    p = p / max(float(np.abs(p).max()), 1e-300)  # so that huge components cannot overflow
    norm = float(np.linalg.norm(p))
    if not np.isfinite(norm) or norm < 1e-9:
        raise FrameError("orientation: must be a non-zero vector")
    target = _vector(data["target"], "target") if data.get("target") is not None else None
    flow = _vector(data["flow"], "flow") if data.get("flow") is not None else None
    cells: tuple[CellSpec, ...] = ()
    if data.get("cells") is not None:
        try:
            cells = parse_cell_records(data["cells"], "cells")
        except SceneError as exc:
            raise FrameError(str(exc)) from None
    return Frame(t, position, p / norm, target, cells, flow)
