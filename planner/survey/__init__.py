"""Exhaustive spatial survey (the SI's Movie S4): fly a tour that brings every part of a
vessel's free volume into the robot's sensor field of view.

The algorithm, one module per step (:func:`run_survey` in :mod:`~planner.survey.run` calls
them in this order):

1. **Waypoints** (:mod:`~planner.survey.waypoints`). ``pattern='tour'``: one waypoint per
   occupied cell of a box grid of side ``<= s`` (default the sensor's width 2 × reach, reach =
   U W / 2 = 13.75 a) over the start's connected component; ``pattern='helix'``: points on
   concentric helices about the axis, snapped to the lattice.
2. **Tour ordering** (:mod:`~planner.survey.tour`). The waypoints in a short open order from
   the start, on lattice shortest-path distances searched up to ``matrix_limit``: nearest
   neighbour, then 2-opt and Or-opt (the helix is flown as laid out).
3. **Distance legs** (:mod:`~planner.survey.legs`). Only the consecutive legs of that order are
   walked on the lattice and smoothed (chord when clear); their total is ``tour_length`` and
   ``lower_bound_time = tour_length / v_sp``.
4. **Flight** (:mod:`~planner.survey.flight`). The tour flown leg by leg through the
   hierarchical loop; a waypoint is visited within ``visit_radius`` (3 a).
5. **Coverage** (:mod:`~planner.survey.coverage`). The fraction of the feasible lattice nodes
   that fell inside at least one recorded sensor frame (an oriented cube of half side reach),
   marked by a compiled kernel.

Knobs in :class:`~planner.survey.config.SurveyConfig` (the loop's own in its nested
:class:`~planner.hierarchy.LoopConfig`); the outcome in
:class:`~planner.survey.result.SurveyResult`.

Units: lengths a, times τ.
"""

from planner.survey.config import PATTERNS, SurveyConfig, SurveyError
from planner.survey.coverage import frame_axes, frame_directions, sensor_coverage
from planner.survey.flight import FlownTour, fly_tour, leg_budget, leg_guide
from planner.survey.legs import TourLegs, build_legs, lattice_legs, leg_path
from planner.survey.result import SurveyResult
from planner.survey.run import run_survey
from planner.survey.tour import (MATRIX_CHUNK, distance_matrix, order_tour, plan_order,
                                 tour_costs)
from planner.survey.waypoints import (cell_grid, component_mask, grid_waypoints, helix_points,
                                      place_stops, snap_points)

__all__ = [
    "PATTERNS", "SurveyConfig", "SurveyError", "SurveyResult", "run_survey",
    "frame_axes", "frame_directions", "sensor_coverage",
    "FlownTour", "fly_tour", "leg_budget", "leg_guide",
    "TourLegs", "build_legs", "lattice_legs", "leg_path",
    "MATRIX_CHUNK", "distance_matrix", "order_tour", "plan_order", "tour_costs",
    "cell_grid", "component_mask", "grid_waypoints", "helix_points", "place_stops",
    "snap_points",
]
