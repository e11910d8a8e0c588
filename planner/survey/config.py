"""The knobs of a survey: which waypoints, how close counts as a visit, the sensor whose frames
count, and the loop (:class:`~planner.hierarchy.LoopConfig`) that flies each leg.

Units: lengths a.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Optional

from planner.errors import MicrobotError
from planner.hierarchy import LoopConfig

#: Waypoint patterns: a box grid ordered into a short tour, or concentric helices.
PATTERNS = ("tour", "helix")


class SurveyError(MicrobotError):
    """A survey that cannot run as asked (free space, bad option, no waypoint)."""


@dataclass
class SurveyConfig:
    """Knobs of a survey.

    Attributes
    ----------
    pattern : {'tour', 'helix'}
    max_steps : int
        Control-step budget of the whole survey (all legs together).
    waypoint_spacing : float, optional
        Largest cell side s (tour) or annulus width and pitch (helix), a; default 2 × reach
        (the sensor's full width) for the tour, √2 × reach for the helix.
    visit_radius : float
        A waypoint is visited when the robot comes this close, a (each leg's arrival radius).
    sensor_width : int
        W, voxels per axis of the sensor whose frames count for the coverage.
    sensor_pixel : float
        U, a.
    matrix_limit : float, optional
        Search radius of the tour's distance matrix, a; default 1.6 s.
    helix_step : float, optional
        Arc length between helix waypoints, a; default 0.75 × reach.
    loop : LoopConfig
        How each leg is flown: look-ahead ℓ, lattice spacing h, proxy rule and re-plan
        triggers. Its ``max_steps`` and ``success_radius`` are per-leg values the survey sets
        itself (from ``max_steps`` and ``visit_radius``, see :meth:`flight_loop`).
    """

    pattern: str = "tour"
    max_steps: int = 3000
    waypoint_spacing: Optional[float] = None
    visit_radius: float = 3.0
    sensor_width: int = 11
    sensor_pixel: float = 2.5
    matrix_limit: Optional[float] = None
    helix_step: Optional[float] = None
    loop: LoopConfig = field(default_factory=LoopConfig)

    @property
    def reach(self) -> float:
        """Sensor half extent U W / 2, a."""
        return 0.5 * self.sensor_width * self.sensor_pixel

    @property
    def cell(self) -> float:
        """Waypoint spacing s, a."""
        if self.waypoint_spacing is not None:
            return float(self.waypoint_spacing)
        return (2.0 if self.pattern == "tour" else math.sqrt(2.0)) * self.reach

    @property
    def search_limit(self) -> float:
        """Radius of each search of the tour's distance matrix, a (``matrix_limit`` or 1.6 s)."""
        return self.matrix_limit if self.matrix_limit is not None else 1.6 * self.cell

    def flight_loop(self) -> LoopConfig:
        """The loop the survey flies: ``loop`` with the survey's budget and visit radius."""
        return replace(self.loop, max_steps=self.max_steps, success_radius=self.visit_radius)

    def validate(self) -> None:
        """Raise :class:`SurveyError` naming the first bad value."""
        if self.pattern not in PATTERNS:
            raise SurveyError(f"pattern: expected one of {', '.join(PATTERNS)} "
                              f"(got {self.pattern!r})")
        if int(self.max_steps) != self.max_steps or self.max_steps < 0:
            raise SurveyError(f"max-steps: must be a whole number >= 0 (got {self.max_steps})")
        # The loop's own knobs (lookahead, spacing, …) were checked when it was made.
        for name, value in (("visit_radius", self.visit_radius),
                            ("sensor_pixel", self.sensor_pixel)):
            if not (math.isfinite(value) and value > 0):
                raise SurveyError(f"{name.replace('_', '-')}: must be > 0 (got {value:g})")
        for name in ("waypoint_spacing", "matrix_limit", "helix_step"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise SurveyError(f"{name.replace('_', '-')}: must be > 0 (got {value:g})")
        if self.sensor_width < 1 or self.sensor_width % 2 == 0:
            raise SurveyError(f"sensor width: must be a positive odd number "
                              f"(got {self.sensor_width})")
        if self.visit_radius >= self.reach:
            raise SurveyError(f"visit-radius: must be below the sensor reach {self.reach:g} a "
                              f"(got {self.visit_radius:g})")
