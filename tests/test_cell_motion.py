"""Moving cells (docs/method.md §2, moving cells): the cells' own motion — advection and the
half-vorticity turn in Poiseuille flow, Brownian statistics, periodic re-entry (straight,
curved, network), the wall rule, reproducibility and cost."""

from __future__ import annotations

import math
import time

import numba
import numpy as np
import pytest
import trimesh

from planner.config import CellSpec, FlowSpec, RbcSpec, VesselSpec, parse_scene
from planner.config.specs import MotionSpec
from planner.geometry.rbc import Cells
from planner.geometry.world import World
from planner.sim.cell_motion import (PARALLEL_MIN_CELLS, CellMotion, flow_vorticity_points,
                                     rotation_between, wall_depth_points)
from planner.sim.flow import flow_params, flow_points

FLOW = MotionSpec("flow")
CONTROL_DT, SUBSTEPS = 0.02, 100
DT = CONTROL_DT / SUBSTEPS


def listed_world(vessel: VesselSpec, centers, axes, scale: float = 1.5) -> World:
    cells = tuple(CellSpec(tuple(map(float, c)), tuple(map(float, a / np.linalg.norm(a))), scale)
                  for c, a in zip(np.asarray(centers, float), np.asarray(axes, float)))
    return World.from_specs(vessel, RbcSpec(cells=cells))


def free_cells(m: int, seed: int = 0, scale: float = 1.5) -> World:
    rng = np.random.default_rng(seed)
    axes = rng.standard_normal((m, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return World.build(VesselSpec("free"), Cells(rng.uniform(-50, 50, (m, 3)), axes,
                                                 np.full(m, scale)))


# --- flow: advection and the half-vorticity turn ----------------------------------------------

R, U = 20.0, 30.0
STRAIGHT = VesselSpec("straight", radius=R, length=200)
POISEUILLE = FlowSpec("poiseuille", max_speed=U)


def test_poiseuille_cells_move_along_the_axis_at_the_local_speed():
    # Cells at ρ = 0 … 18 a, at several angles; axes that are all unchanged by the flow:
    # on the axis ω = 0, elsewhere each axis is parallel to the local ω ∝ (−y, x, 0).
    rho = np.array([0.0, 5.0, 10.0, 15.0, 18.0, 12.0])
    phi = np.array([0.0, 0.3, 1.9, 4.0, 2.5, 5.5])
    centers = np.column_stack([rho * np.cos(phi), rho * np.sin(phi), np.full(6, 50.0)])
    axes = np.column_stack([-np.sin(phi), np.cos(phi), np.zeros(6)])
    axes[0] = (0.3, -0.2, 0.9)  # any axis: no vorticity on the centreline
    axes[0] /= np.linalg.norm(axes[0])
    world = listed_world(STRAIGHT, centers, axes)
    motion = CellMotion(world, POISEUILLE, FLOW)
    c, n = motion.initial()
    counts = motion.step(c, n, DT, np.random.default_rng(0), SUBSTEPS)
    expected = U * (1 - (rho / R) ** 2) * CONTROL_DT
    np.testing.assert_allclose(c[:, 2] - 50.0, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c[:, :2], centers[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(n, world.cells.axes, rtol=0, atol=1e-12)
    assert counts.waits.sum() == 0 and counts.reentries.sum() == 0


def test_vorticity_is_the_curl_of_poiseuille_flow():
    world = World.build(STRAIGHT)
    rng = np.random.default_rng(1)
    p = np.column_stack([rng.uniform(-14, 14, (50, 2)), rng.uniform(5, 195, 50)])
    omega = flow_vorticity_points(POISEUILLE, world, p)
    exact = np.column_stack([-2 * U * p[:, 1] / R**2, 2 * U * p[:, 0] / R**2, np.zeros(50)])
    np.testing.assert_allclose(omega, exact, rtol=0, atol=1e-8)
    assert np.all(flow_vorticity_points(FlowSpec("uniform", (3.0, -1.0, 40.0)), world, p) == 0)


def test_an_axis_across_the_vorticity_turns_at_half_its_rate():
    # At (ρ, 0): ω = (0, 2Uρ/R², 0). An axis along x turns about y toward −z: each Euler
    # substep turns it by atan(½|ω| dt) exactly (ω × n ⊥ n, then normalised).
    rho = np.array([4.0, 9.0, 16.0])
    centers = np.column_stack([rho, np.zeros(3), np.full(3, 40.0)])
    world = listed_world(STRAIGHT, centers, np.tile([1.0, 0.0, 0.0], (3, 1)))
    motion = CellMotion(world, POISEUILLE, FLOW)
    c, n = motion.initial()
    motion.step(c, n, DT, np.random.default_rng(0), SUBSTEPS)
    angle = SUBSTEPS * np.arctan(0.5 * (2 * U * rho / R**2) * DT)
    np.testing.assert_allclose(n, np.column_stack([np.cos(angle), np.zeros(3), -np.sin(angle)]),
                               rtol=0, atol=1e-9)


def test_uniform_flow_carries_without_turning():
    world = listed_world(STRAIGHT, [[1, 2, 30], [-5, 3, 60]], [[1, 1, 0], [0, 0.2, 1]])
    motion = CellMotion(world, FlowSpec("uniform", (0.5, -0.25, 20.0)), FLOW)
    c, n = motion.initial()
    motion.step(c, n, DT, np.random.default_rng(0), SUBSTEPS)
    np.testing.assert_allclose(c - world.cells.centers,
                               np.tile([0.5, -0.25, 20.0], (2, 1)) * CONTROL_DT, atol=1e-12)
    assert np.array_equal(n, world.cells.axes)  # no vorticity, no noise: the axes untouched


# --- Brownian statistics ----------------------------------------------------------------------


def test_brownian_mean_squared_displacement_and_axis_correlation():
    m, d_t, d_r, dt, steps = 4000, 1.0, 0.5, 1e-3, 500
    world = free_cells(m, seed=2)
    motion = CellMotion(world, None, MotionSpec("brownian", d_t, d_r))
    c, n = motion.initial()
    c0, n0 = c.copy(), n.copy()
    rng = np.random.default_rng(3)
    for _ in range(steps // 100):
        motion.step(c, n, dt, rng, 100)
    t = steps * dt
    sq = ((c - c0) ** 2).sum(axis=1)
    msd, msd_sigma = sq.mean(), sq.std() / math.sqrt(m)
    assert abs(msd - 6 * d_t * t) < 4 * msd_sigma, (msd, 6 * d_t * t, msd_sigma)
    dot = (n * n0).sum(axis=1)
    corr, corr_sigma = dot.mean(), dot.std() / math.sqrt(m)
    assert abs(corr - math.exp(-2 * d_r * t)) < 4 * corr_sigma + 2e-3, (corr, corr_sigma)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)


def test_static_cells_stay_put_and_draw_nothing():
    world = free_cells(20)
    rng = np.random.default_rng(5)
    before = rng.bit_generator.state
    for motion in (CellMotion(world), CellMotion(world, FlowSpec("uniform", (1.0, 0, 0)))):
        assert not motion.moving
        c, n = motion.initial()
        motion.step(c, n, DT, rng, SUBSTEPS)
        assert np.array_equal(c, world.cells.centers) and np.array_equal(n, world.cells.axes)
    assert rng.bit_generator.state == before


def test_same_seed_same_trajectory_and_any_thread_count():
    world = free_cells(PARALLEL_MIN_CELLS + 10, seed=4)
    motion = CellMotion(world, FlowSpec("uniform", (0, 0, 5.0)), MotionSpec("flow", 0.7, 0.4))

    def run(seed, threads=None):
        c, n = motion.initial()
        previous = numba.get_num_threads()
        if threads:
            numba.set_num_threads(threads)
        try:
            motion.step(c, n, DT, np.random.default_rng(seed), 10)
        finally:
            numba.set_num_threads(previous)
        return c, n

    a, b, one = run(7), run(7), run(7, threads=1)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert all(np.array_equal(x, y) for x, y in zip(a, one))
    assert not np.array_equal(a[0], run(8)[0])


# --- periodic re-entry ------------------------------------------------------------------------


@pytest.mark.parametrize("uz", [40.0, -40.0])
def test_straight_reentry_keeps_the_cells_and_their_offsets(uz):
    vessel = VesselSpec("straight", radius=10, length=40)
    centers = np.array([[0, 0, 2.0], [3, -4, 20.0], [-6, 1, 39.0], [2, 7, 0.5]])
    world = listed_world(vessel, centers, np.tile([0, 0, 1.0], (4, 1)))
    motion = CellMotion(world, FlowSpec("uniform", (0, 0, uz)), FLOW)
    c, n = motion.initial()
    total = 0
    for _ in range(55):  # 0.8 a per control step: 44 a, more than the vessel's length
        total += motion.step(c, n, DT, np.random.default_rng(0), SUBSTEPS).reentries.sum()
    assert len(c) == 4 and total >= 4
    assert np.array_equal(c[:, :2], centers[:, :2])  # the same place in the cross-section
    travelled = uz * 55 * CONTROL_DT
    np.testing.assert_allclose(c[:, 2], np.mod(centers[:, 2] + travelled, 40.0), atol=1e-9)
    assert np.all((c[:, 2] >= 0) & (c[:, 2] <= 40))


def test_curved_reentry_scales_the_offset_by_the_section_radii():
    vessel = VesselSpec("curved", length=100, r1=5, r0=8, r_avg=20, k2=0.02)
    z = 99.995
    yc = 5 * math.cos(0.05 * z)
    centers = np.array([[2.0, yc + 3.0, z], [-4.0, yc - 1.0, z]])
    world = listed_world(vessel, centers, np.tile([1.0, 0, 0], (2, 1)), scale=1.5)
    motion = CellMotion(world, FlowSpec("uniform", (0, 0, 50.0)), FLOW)
    c, n = motion.initial()
    counts = motion.step(c, n, DT, np.random.default_rng(0), 1)
    out_z = z + 50.0 * DT
    in_z = out_z - 100.0
    r_out = 8 * math.cos(0.02 * out_z) + 20
    r_in = 8 * math.cos(0.02 * in_z) + 20
    k = r_in / r_out
    yc_out, yc_in = 5 * math.cos(0.05 * out_z), 5 * math.cos(0.05 * in_z)
    expected = np.column_stack([centers[:, 0] * k, yc_in + (centers[:, 1] - yc_out) * k,
                                np.full(2, in_z)])
    assert counts.reentries.tolist() == [1, 1]
    np.testing.assert_allclose(c, expected, atol=1e-12)
    assert np.array_equal(n, world.cells.axes)


BIFURCATION = VesselSpec("network", nodes=((0, 0, 0, 20), (0, 0, 150, 20), (40, 0, 280, 16),
                                           (-40, 0, 280, 16)),
                         edges=((0, 1), (1, 2, 16, 16), (1, 3, 16, 16)))


def test_network_reentry_at_the_inlet_scaled_and_turned():
    world0 = World.build(BIFURCATION)
    ends = world0.vessel.open_ends()
    (p0, n0, r0), (p2, n2, r2) = ends[0], ends[1]
    lateral = np.cross(n2, [0.0, 1.0, 0.0])
    lateral /= np.linalg.norm(lateral)
    start = p2 + 0.01 * n2 + 5.0 * lateral + 2.0 * np.array([0, 1.0, 0])
    axis = np.array([0.2, 0.9, 0.1])
    world = listed_world(BIFURCATION, [start], [axis])
    flow = FlowSpec("poiseuille", max_speed=50)
    motion = CellMotion(world, flow, FLOW)
    c, n = motion.initial()
    u = flow_points(flow_params(flow, world.vessel), world.kernel_args(), c.copy())[0]
    out = start + u * 1e-3
    counts = motion.step(c, n, 1e-3, np.random.default_rng(0), 1)
    assert counts.reentries[0] == 1 and counts.waits[0] == 0
    s = (out - p2) @ n2
    assert s < 0  # it did leave through end 2's plane
    rot = rotation_between(-n2, n0)
    expected = p0 + (r0 / r2) * rot @ (out - p2 - s * n2) - s * n0
    np.testing.assert_allclose(c[0], expected, atol=1e-9)
    assert world.vessel.inside(c, 0.0)[0]
    # The axis turns by half the vorticity, then with the cell.
    a = axis / np.linalg.norm(axis)
    omega = flow_vorticity_points(flow, world, start[None])[0]
    q = a + 0.5 * 1e-3 * np.cross(omega, a)
    np.testing.assert_allclose(n[0], rot @ (q / np.linalg.norm(q)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm((c[0] - p0) - ((c[0] - p0) @ n0) * n0),
                               (r0 / r2) * np.linalg.norm(out - p2 - s * n2), atol=1e-9)


def test_one_edge_network_moves_cells_as_the_straight_vessel():
    straight = VesselSpec("straight", radius=10, length=40)
    network = VesselSpec("network", nodes=((0, 0, 0, 10), (0, 0, 40, 10)), edges=((0, 1),))
    rng = np.random.default_rng(9)
    centers = np.column_stack([rng.uniform(-5, 5, (30, 2)), rng.uniform(0.5, 39.5, 30)])
    axes = rng.standard_normal((30, 3))
    for flow, motion_spec in ((FlowSpec("uniform", (0, 0, 60.0)), FLOW),
                              (FlowSpec("uniform", (0, 0, -60.0)), MotionSpec("flow", 3.0, 1.0)),
                              (FlowSpec(), MotionSpec("brownian", 20.0, 1.0))):
        runs = []
        for vessel in (straight, network):
            motion = CellMotion(listed_world(vessel, centers, axes), flow, motion_spec)
            c, n = motion.initial()
            g = np.random.default_rng(1)
            came_in = sum(motion.step(c, n, DT, g, SUBSTEPS).reentries.sum() for _ in range(20))
            runs.append((c, n, came_in))
        assert runs[0][2] > 0
        np.testing.assert_allclose(runs[0][0], runs[1][0], atol=1e-9)
        np.testing.assert_allclose(runs[0][1], runs[1][1], atol=1e-12)
        assert runs[0][2] == runs[1][2]


# --- the wall -----------------------------------------------------------------------------------


def soak(world: World, flow: FlowSpec, spec: MotionSpec, steps: int, dt: float = DT):
    """Advance and check after every control step that every centre lies in the lumen (where
    the radii of the two ends are equal, also at least 0.5 s from the wall)."""
    motion = CellMotion(world, flow, spec)
    keep = 0.5 * motion.scales if world.vessel.kind == "straight" else 0.0
    c, n = motion.initial()
    rng = np.random.default_rng(11)
    waits = reentries = 0
    for _ in range(steps):
        counts = motion.step(c, n, dt, rng, SUBSTEPS)
        waits += counts.waits.sum()
        reentries += counts.reentries.sum()
        assert world.vessel.inside(c, 0.0).all()
        assert np.all(wall_depth_points(world, c) >= keep - 1e-12)
    assert np.isfinite(c).all() and len(c) == len(world.cells)
    return waits, reentries


@pytest.mark.parametrize("vessel", [
    VesselSpec("straight", radius=12, length=80),
    VesselSpec("curved", length=120, r1=5, r0=4, r_avg=15),
    BIFURCATION,
], ids=["straight", "curved", "network"])
def test_brownian_centres_never_leave_the_lumen(vessel):
    world = World.from_specs(vessel, RbcSpec(0.10, (1.5, 2.0), 1))
    assert len(world.cells) > 3
    # d_t = 200 a²/τ: ~15 a in 30 control steps, to the walls and through the ends.
    waits, reentries = soak(world, FlowSpec(), MotionSpec("brownian", 200.0, 2.0), 30)
    assert waits > 0 and reentries > 0


def test_network_poiseuille_soak_keeps_cells_in_the_lumen():
    world = World.from_specs(BIFURCATION, RbcSpec(0.05, (1.5, 2.0), 2))
    waits, reentries = soak(world, FlowSpec("poiseuille", max_speed=80),
                            MotionSpec("flow", 2.0, 0.5), 60, dt=2.5e-3)
    assert reentries > 0


def test_a_mesh_keeps_its_cells(tmp_path):
    tube = trimesh.creation.cylinder(radius=6.0, height=30.0, sections=32)
    tube.apply_translation([0, 0, 15.0])
    tube.export(tmp_path / "tube.stl")
    scene = parse_scene({"vessel": {"kind": "mesh", "file": "tube.stl"},
                         "flow": {"kind": "uniform", "velocity": [0, 0, 60]},
                         "rbc": {"cells": [{"center": [1, 1, 20], "axis": [0, 0, 1], "scale": 1.5},
                                           {"center": [-2, 0, 10], "axis": [1, 0, 0],
                                            "scale": 2.0}],
                                 "motion": {"kind": "flow", "d_t": 1.0}},
                         "start": [0, 0, 5], "target": [0, 0, 25]},
                        base=tmp_path)
    world = World.from_scene(scene)
    waits, reentries = soak(world, scene.flow, scene.rbc.motion, 25)
    assert reentries == 0 and waits > 0  # they reach the cap and wait there


def test_listed_cells_near_the_wall_may_move_but_not_outward():
    world = listed_world(STRAIGHT, [[R - 0.2, 0, 50]], [[0, 0, 1.0]], scale=2.0)
    motion = CellMotion(world, POISEUILLE, MotionSpec("flow", 5.0, 0.0))
    c, n = motion.initial()
    rng = np.random.default_rng(0)
    for _ in range(20):
        motion.step(c, n, DT, rng, SUBSTEPS)
        assert wall_depth_points(world, c)[0] >= 0.2 - 1e-12
    assert np.linalg.norm(c[0, :2]) < R - 0.2


# --- the API ------------------------------------------------------------------------------------


def test_snapshot_world_and_argument_checks():
    world = listed_world(STRAIGHT, [[0, 0, 30], [5, 0, 60]], [[0, 0, 1.0], [1, 0, 0]])
    motion = CellMotion(world, POISEUILLE, FLOW)
    c, n = motion.initial()
    motion.step(c, n, DT, np.random.default_rng(0), 10 * SUBSTEPS)  # 6 a on the axis
    snap = motion.with_cells(c, n)
    assert snap.vessel is world.vessel and np.array_equal(snap.cells.centers, c)
    assert np.array_equal(snap.cells.scales, world.cells.scales)
    assert snap.in_cells(c).all() and not snap.in_cells(world.cells.centers[:1]).any()
    c[0, 0] = 1.0  # the snapshot holds copies
    assert snap.cells.centers[0, 0] == 0.0
    with pytest.raises(ValueError, match="needs a flow"):
        CellMotion(world, FlowSpec(), FLOW)
    with pytest.raises(ValueError):
        motion.step(c[:1], n[:1], DT, np.random.default_rng(0))
    with pytest.raises(ValueError):
        motion.step(np.asfortranarray(c), n, DT, np.random.default_rng(0))


def test_rotation_between():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = rng.standard_normal((2, 3))
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        for target in (b, a, -a):
            rot = rotation_between(a, target)
            np.testing.assert_allclose(rot @ a, target, atol=1e-12)
            np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
            assert abs(np.linalg.det(rot) - 1) < 1e-12
    assert np.array_equal(rotation_between(np.array([0, 0, 1.0]), np.array([0, 0, 1.0])),
                          np.eye(3))


def test_from_scene_and_the_cost_of_700_cells():
    scene = parse_scene({"vessel": {"kind": "straight", "radius": 50, "length": 500},
                         "rbc": {"volume_fraction": 0.10, "seed": 1, "motion": {"kind": "flow"}},
                         "flow": {"kind": "poiseuille", "max_speed": 30}})
    world = World.from_scene(scene)
    motion = CellMotion.from_scene(scene, world)
    assert motion.moving and 650 <= len(motion) <= 800
    c, n = motion.initial()
    rng = np.random.default_rng(0)
    motion.step(c, n, DT, rng, SUBSTEPS)  # compiled
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        motion.step(c, n, DT, rng, SUBSTEPS)
        times.append(time.perf_counter() - t0)
    print(f"\n{len(motion)} cells, {SUBSTEPS} substeps of Poiseuille flow: "
          f"{1e3 * min(times):.2f} ms (best of 5)")
    assert min(times) < 0.05  # a few ms on the 2-core machine; loose for a loaded one


def test_survey_refuses_moving_cells_and_scene_shows_the_snapshot(tmp_path):
    # The survey (a tour of a still map) says it does not move the cells, instead of quietly
    # freezing them; scene shows the snapshot. plan and simulate among moving cells:
    # tests/test_moving_robot.py.
    import json as _json

    from typer.testing import CliRunner

    from microbot.main import app

    path = tmp_path / "moving.yaml"
    path.write_text("vessel: {kind: straight, radius: 12, length: 60}\n"
                    "rbc: {volume_fraction: 0.05, motion: {kind: flow}}\n"
                    "flow: {kind: poiseuille, max_speed: 30}\n")
    runner = CliRunner()
    for args in (["survey"],):
        res = runner.invoke(app, [*args, "--vessel", str(path), "--json"])
        assert res.exit_code == 2 and res.stdout == "", (args, res.output)
        assert "rbc.motion.kind" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    res = runner.invoke(app, ["scene", "--vessel", str(path), "--json"])
    assert res.exit_code == 0 and _json.loads(res.stdout)["rbc_count"] > 0
