"""The world a robot lives in: a vessel, its cells and the spatial index over them."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from planner.config import RbcSpec, SceneSpec, VesselSpec
from planner.geometry import kernels
from planner.geometry.placement import place_cells
from planner.geometry.rbc import ROBOT_CLEARANCE, Cells
from planner.geometry.spatial import CellGrid
from planner.geometry.vessel import Vessel, lumen_reason


@dataclass(frozen=True)
class World:
    """Vessel + cells, with vectorised point tests.

    Attributes
    ----------
    vessel : Vessel
    cells : Cells
    grid : CellGrid
    """

    vessel: Vessel
    cells: Cells
    grid: CellGrid = field(repr=False)

    @staticmethod
    def build(vessel: Vessel | VesselSpec, cells: Cells | None = None) -> "World":
        if isinstance(vessel, VesselSpec):
            vessel = Vessel(vessel)
        cells = Cells.empty() if cells is None else cells
        return World(vessel, cells, CellGrid.build(cells))

    @staticmethod
    def from_scene(
        scene: SceneSpec, keep_clear: np.ndarray | None = None, progress=None
    ) -> "World":
        """Build the vessel and place its cells as the scene's ``rbc`` block asks.

        ``keep_clear`` (K, 3) lists robot positions that no inflated cell may cover.
        """
        vessel = Vessel(scene.vessel)
        cells = place_cells(vessel, scene.rbc, keep_clear=keep_clear, progress=progress)
        return World.build(vessel, cells)

    @staticmethod
    def from_specs(
        vessel: VesselSpec, rbc: RbcSpec, keep_clear: np.ndarray | None = None
    ) -> "World":
        v = Vessel(vessel)
        return World.build(v, place_cells(v, rbc, keep_clear=keep_clear))

    @functools.cached_property
    def vessel_only(self) -> "World":
        """The same vessel without its cells: the world a global layer that never imaged the
        cells knows (``--global-map vessel``, docs/method.md §6). Built once."""
        if len(self.cells) == 0:
            return self
        return World.build(self.vessel)

    @property
    def volume_fraction(self) -> float:
        """Σ V_cell / V_vessel (0 in free space)."""
        if self.vessel.is_free or len(self.cells) == 0:
            return 0.0
        return float(self.cells.volumes.sum() / self.vessel.volume)

    def kernel_args(self) -> kernels.WorldArrays:
        """The world as the compiled kernels read it (built once)."""
        return self._args

    def __post_init__(self) -> None:
        args = kernels.world_arrays(
            self.vessel.kernel_params(),
            centers=np.ascontiguousarray(self.cells.centers, dtype=np.float64),
            axes=np.ascontiguousarray(self.cells.axes, dtype=np.float64),
            scales=np.ascontiguousarray(self.cells.scales, dtype=np.float64),
            bound_r2=np.ascontiguousarray(self.grid.bound_r2, dtype=np.float64),
            **self.grid.kernel_bins()._asdict(),
        )
        object.__setattr__(self, "_args", args)

    # --- vectorised tests ---------------------------------------------------------------------

    def feasible(self, points: np.ndarray) -> np.ndarray:
        """Whether robot centres are feasible (1 a from wall, ends and every cell).

        Parameters
        ----------
        points : ndarray, shape (..., 3), a

        Returns
        -------
        ndarray of bool, shape (...)
        """
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        return kernels.feasible_points(self._args, pts).reshape(np.shape(points)[:-1])

    def occupied(self, points: np.ndarray) -> np.ndarray:
        """Whether points are inside a cell or outside the vessel (what the sensor sees)."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        return kernels.occupied_points(self._args, pts).reshape(np.shape(points)[:-1])

    def in_cells(self, points: np.ndarray, inflate: bool = False) -> np.ndarray:
        """Whether points are inside a cell (``inflate``: a robot centre colliding with one)."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        return kernels.in_cells_points(self._args, pts, inflate).reshape(np.shape(points)[:-1])

    def feasible_grid(self, lo: np.ndarray, spacing: float, shape: tuple[int, int, int]):
        """Feasibility of the grid nodes ``lo + spacing * (i, j, k)``, bool array ``shape``."""
        return kernels.feasible_grid(
            self._args, np.asarray(lo, dtype=np.float64), float(spacing),
            np.asarray(shape, dtype=np.int64),
        )

    def why_infeasible(self, point) -> str | None:
        """None when a robot centre may sit at ``point``, else a short reason."""
        p = np.asarray(point, dtype=float).reshape(1, 3)
        if self.feasible(p)[0]:
            return None
        v = self.vessel
        if v.is_network or v.is_mesh:
            reason = lumen_reason(v, p[0])
            if reason is not None:
                return reason
        elif not v.is_free:
            z = float(p[0, 2])
            if z < 0 or z > v.length:
                return f"outside the vessel (z must lie in [1, {v.length - 1:g}])"
            if not v.inside(p, clearance=0.0)[0]:
                return "outside the vessel wall"
            if not v.inside(p, clearance=ROBOT_CLEARANCE)[0]:
                return "closer than 1 a (the robot radius) to the wall or an end"
        if self.in_cells(p, inflate=False)[0]:
            return "inside a red blood cell"
        return "within 1 a (the robot radius) of a red blood cell"
