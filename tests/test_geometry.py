"""Vessels, cells, placement and the compiled point tests."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from planner.config import VESSEL_KINDS, RbcSpec, VesselSpec
from planner.errors import PlacementError
from planner.geometry import kernels, rbc
from planner.geometry.placement import place_cells, random_unit_vectors
from planner.geometry.rbc import (SHAPE_VOLUME, Cells, cell_volume, evans_fung_mesh,
                                  orthonormal_basis)
from planner.geometry.vessel import Vessel
from planner.geometry.world import World


def test_curved_vessel_formulas():
    spec = VesselSpec("curved", length=500, k1=0.05, k2=0.02, r0=10, r1=15, r_avg=25)
    v = Vessel(spec)
    z = np.linspace(0, 500, 101)
    assert np.allclose(v.section_radius(z), 10 * np.cos(0.02 * z) + 25)
    assert np.allclose(v.axis_offset(z)[:, 1], 15 * np.cos(0.05 * z))
    assert np.allclose(v.axis_offset(z)[:, 0], 0)
    t = v.tangent(z)
    assert np.allclose(np.linalg.norm(t, axis=1), 1)
    dy = -15 * 0.05 * np.sin(0.05 * z)
    assert np.allclose(t[:, 1] / t[:, 2], dy)
    exact, _ = quad(lambda s: math.pi * (10 * math.cos(0.02 * s) + 25) ** 2, 0, 500, limit=200)
    assert v.volume == pytest.approx(exact, rel=1e-9)
    # Feasibility at the wall in each z-slice: 1 a clearance, measured in the slice.
    zs = np.array([3.0, 100.0, 250.0])
    r = v.section_radius(zs)
    axis = v.axis_offset(zs)
    inside = np.column_stack([axis[:, 0] + r - 1.01, axis[:, 1], zs])
    outside = np.column_stack([axis[:, 0], axis[:, 1] + r - 0.99, zs])
    w = World.build(v)
    assert w.feasible(inside).all() and not w.feasible(outside).any()
    assert not w.feasible(np.array([[0, 15, 0.5], [0, 15 * math.cos(25), 499.5]])).any()


def test_straight_volume_and_bounds():
    v = Vessel(VesselSpec("straight", radius=12, length=100))
    assert v.volume == pytest.approx(math.pi * 144 * 100)
    lo, hi = v.bounds()
    assert np.allclose(lo, [-12, -12, 0]) and np.allclose(hi, [12, 12, 100])


def test_shape_volume_matches_formula_and_monte_carlo(rng):
    assert SHAPE_VOLUME == pytest.approx(2 * math.pi * (8 + 25.6 / 3))
    assert cell_volume(1.0) == pytest.approx(103.9, abs=0.05)
    cells = Cells(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), np.array([1.7]))
    box = 4 * 1.7
    pts = rng.uniform(-box, box, (400_000, 3))
    frac = cells.contains(pts).mean()
    assert frac * (2 * box) ** 3 == pytest.approx(cell_volume(1.7), rel=0.02)


def test_shape_dimensions():
    s = 2.0
    cells = Cells(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), np.array([s]))
    # Thin (1 s) at the centre, thick (2.6 s) at the rim, 8 s across.
    assert cells.contains(np.array([[0, 0, 0.49 * s]]))[0]
    assert not cells.contains(np.array([[0, 0, 0.51 * s]]))[0]
    assert cells.contains(np.array([[3.99 * s, 0, 1.29 * s]]))[0]
    assert not cells.contains(np.array([[4.01 * s, 0, 0]]))[0]
    # The collision shape is the cell grown by the robot radius.
    assert cells.contains(np.array([[4 * s + 0.99, 0, 0]]), inflate=True)[0]
    assert not cells.contains(np.array([[4 * s + 1.01, 0, 0]]), inflate=True)[0]
    assert cells.contains(np.array([[0, 0, 0.5 * s + 0.99]]), inflate=True)[0]


def test_shape_constants_are_the_documented_shape():
    shape = (rbc.RADIUS_PER_SCALE, rbc.HALF_THICKNESS_PER_SCALE, rbc.THICKNESS_SLOPE)
    assert shape == (4.0, 0.5, 0.2)
    assert rbc.RIM_HALF_THICKNESS_PER_SCALE == 1.3 and rbc.COLLISION_LIPSCHITZ == 1.2
    assert rbc.ROBOT_CLEARANCE == 1.0
    assert SHAPE_VOLUME == 2.0 * math.pi * (8.0 + 25.6 / 3.0)


def test_kernel_struct_is_named_and_built_from_its_parts(crowded_world):
    w = crowded_world.kernel_args()
    cells = ("centers", "axes", "scales", "bound_r2")
    assert w._fields == kernels.VesselParams._fields + cells + kernels.CellBins._fields
    assert kernels.KIND_CODES == {kind: code for code, kind in enumerate(VESSEL_KINDS)}
    assert w.kind == kernels.KIND_STRAIGHT and (w.radius, w.length) == (25.0, 60.0)
    assert isinstance(w.radius, float) and w.scales.shape == (len(crowded_world.cells),)


def test_small_and_large_point_batches_agree(crowded_world, rng):
    # Up to SERIAL_MAX_POINTS points run a plain loop, more the parallel one: same answers.
    lo, hi = crowded_world.vessel.bounds()
    pts = rng.uniform(lo, hi, (3000, 3))
    chunks = np.array_split(np.arange(len(pts)), 60)
    assert max(map(len, chunks)) <= kernels.SERIAL_MAX_POINTS < len(pts)
    for test in (crowded_world.feasible, crowded_world.occupied, crowded_world.in_cells):
        whole = test(pts)
        assert np.array_equal(np.concatenate([test(pts[c]) for c in chunks]), whole)


def test_kernels_agree_with_reference(crowded_world, rng):
    lo, hi = crowded_world.vessel.bounds()
    pts = rng.uniform(lo, hi, (60_000, 3))
    cells = crowded_world.cells
    assert np.array_equal(crowded_world.in_cells(pts, inflate=True), cells.contains(pts, True))
    assert np.array_equal(crowded_world.in_cells(pts, inflate=False), cells.contains(pts, False))
    feasible = crowded_world.vessel.inside(pts, 1.0) & ~cells.contains(pts, True)
    assert np.array_equal(crowded_world.feasible(pts), feasible)
    occupied = ~crowded_world.vessel.inside(pts, 0.0) | cells.contains(pts, False)
    assert np.array_equal(crowded_world.occupied(pts), occupied)


def test_feasible_grid_matches_points(crowded_world):
    lo = np.array([-25.0, -25.0, 0.0])
    shape = (51, 51, 61)
    grid = crowded_world.feasible_grid(lo, 1.0, shape)
    i, j, k = np.meshgrid(*[np.arange(n) for n in shape], indexing="ij")
    pts = lo + np.stack([i, j, k], -1).reshape(-1, 3) * 1.0
    assert np.array_equal(grid.reshape(-1), crowded_world.feasible(pts))


@pytest.mark.parametrize("radius,length,fraction", [(50, 100, 0.05), (25, 100, 0.10),
                                                     (12, 100, 0.10), (50, 100, 0.10)])
def test_placement_hits_fraction_and_keeps_cells_apart_and_inside(radius, length, fraction, rng):
    vessel = Vessel(VesselSpec("straight", radius=radius, length=length))
    cells = place_cells(vessel, RbcSpec(fraction, (1.5, 2.0), 11))
    world = World.build(vessel, cells)
    assert abs(world.volume_fraction - fraction) <= 0.005
    assert len(cells) > 0
    # Inside: every cell's rim and faces lie in the vessel.
    u, v = orthonormal_basis(cells.axes)
    theta = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    for sign in (-1, 1):
        rim = (cells.centers[:, None]
               + 4 * cells.scales[:, None, None] * (np.cos(theta)[None, :, None] * u[:, None]
                                                    + np.sin(theta)[None, :, None] * v[:, None])
               + sign * 1.3 * cells.scales[:, None, None] * cells.axes[:, None])
        assert vessel.inside(rim.reshape(-1, 3)).all()
    # Apart: points sampled in each cell's volume lie in no other cell.
    for c in range(len(cells)):
        local = rng.uniform(-1, 1, (3000, 3)) * cells.scales[c] * np.array([4, 4, 1.3])
        rot = np.stack([u[c], v[c], cells.axes[c]], axis=1)
        pts = cells.centers[c] + local @ rot.T
        mine = Cells(cells.centers[c:c + 1], cells.axes[c:c + 1], cells.scales[c:c + 1])
        pts = pts[mine.contains(pts)]
        others = np.delete(np.arange(len(cells)), c)
        rest = Cells(cells.centers[others], cells.axes[others], cells.scales[others])
        assert not rest.contains(pts).any()


def test_placement_is_reproducible_and_seeded():
    vessel = Vessel(VesselSpec("straight", radius=25, length=100))
    a = place_cells(vessel, RbcSpec(0.1, (1.5, 2.0), 5))
    b = place_cells(vessel, RbcSpec(0.1, (1.5, 2.0), 5))
    c = place_cells(vessel, RbcSpec(0.1, (1.5, 2.0), 6))
    assert np.array_equal(a.centers, b.centers) and np.array_equal(a.scales, b.scales)
    assert not np.array_equal(a.centers[:3], c.centers[:3])


def test_placement_keeps_given_points_clear():
    vessel = Vessel(VesselSpec("straight", radius=12, length=100))
    keep = np.array([[0, 0, 1.0], [0, 0, 99.0], [0, 0, 50.0]])
    cells = place_cells(vessel, RbcSpec(0.1, (1.5, 2.0), 3), keep_clear=keep)
    world = World.build(vessel, cells)
    assert world.feasible(keep).all()


def test_placement_fails_clearly_when_impossible():
    vessel = Vessel(VesselSpec("straight", radius=5, length=50))
    with pytest.raises(PlacementError, match="could place only 0 cells"):
        place_cells(vessel, RbcSpec(0.1, (1.5, 2.0), 0))
    vessel = Vessel(VesselSpec("straight", radius=12, length=40))
    with pytest.raises(PlacementError, match="reaching"):
        place_cells(vessel, RbcSpec(0.6, (1.5, 2.0), 0))


def test_evans_fung_mesh_is_a_closed_biconcave_disc():
    s = 2 * 7.82 / 8  # the 7.82 µm reference cell: 8 s a = 15.64 a
    mesh = evans_fung_mesh(s, n_radial=24, n_angle=48)
    assert mesh.is_watertight
    ext = mesh.bounds[1] - mesh.bounds[0]
    assert ext[0] == pytest.approx(8 * s, rel=0.01)
    # Evans & Fung: about 94 µm³ = 752 a³ (1 µm = 2 a); the approximate shape is 3 % larger.
    assert mesh.volume == pytest.approx(752, rel=0.03)
    assert mesh.volume == pytest.approx(cell_volume(s), rel=0.06)
    # Biconcave: thinner at the centre than near the rim.
    centre = mesh.vertices[np.argmin(np.linalg.norm(mesh.vertices[:, :2], axis=1))]
    assert 2 * abs(centre[2]) < 0.6 * ext[2]


def test_random_unit_vectors_are_isotropic(rng):
    v = random_unit_vectors(rng, 20000)
    assert np.allclose(np.linalg.norm(v, axis=1), 1)
    assert np.abs(v.mean(axis=0)).max() < 0.03
