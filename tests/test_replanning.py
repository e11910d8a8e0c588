"""Re-planning among moving cells (planner.global_planner.replanning): the cover counts are the
snapshot's feasibility exactly, the full search is the snapshot lattice's Dijkstra, the
windowed search with an exact terminal field is the full shortest distance, and the errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.config import CellSpec, RbcSpec, VesselSpec, parse_scene
from planner.errors import PlanningError
from planner.geometry.rbc import Cells
from planner.geometry.world import World
from planner.global_planner.lattice import build_lattice
from planner.global_planner.planner import START_SNAP_RADIUS
from planner.global_planner.replanning import Replanner
from planner.global_planner.shortest_path import distance_field
from planner.sim.cell_motion import CellMotion

CONTROL_DT, SUBSTEPS, STEPS = 0.02, 100, 10
TARGET = np.array([-6.0, -6.0, 92.0])  # free of cells over the first 120 control steps


@pytest.fixture(scope="module")
def moving():
    """A straight R 12, L 100 vessel at 10 % cells in Poiseuille flow (max speed 30 a/τ),
    its re-planner and the cells' motion."""
    spec = parse_scene({"vessel": {"kind": "straight", "radius": 12, "length": 100},
                        "rbc": {"volume_fraction": 0.1, "seed": 3, "motion": {"kind": "flow"}},
                        "flow": {"kind": "poiseuille", "max_speed": 30}})
    world = World.from_scene(spec)
    motion = CellMotion.from_scene(spec, world)
    return world, motion, Replanner(world, TARGET, window=20.0, full_every=4)


def advance(motion, centers, axes, rng, steps=STEPS):
    for _ in range(steps):
        motion.step(centers, axes, CONTROL_DT / SUBSTEPS, rng, SUBSTEPS)


def free_points(rp, snap, zs, rng):
    """Feasible robot positions in the snapshot near the axis at heights ``zs``."""
    out = []
    for z in zs:
        for _ in range(200):
            p = np.array([*rng.uniform(-6, 6, 2), z])
            if snap.feasible(p[None])[0]:
                out.append(p)
                break
    return out


def test_blocked_nodes_are_the_snapshot_infeasibility_exactly(moving):
    world, motion, _ = moving
    rp = Replanner(world, TARGET, window=20.0)
    nodes = rp.lattice.positions(np.arange(rp.lattice.nodes))
    assert np.array_equal(rp.blocked, ~world.feasible(nodes))
    centers, axes = motion.initial()
    rng = np.random.default_rng(0)
    before = rp.blocked.copy()
    for _ in range(4):
        advance(motion, centers, axes, rng)
        changed = rp.update_cells(motion.cells_at(centers, axes))
        snap = motion.with_cells(centers, axes)
        assert np.array_equal(rp.blocked, ~snap.feasible(nodes))
        assert np.array_equal(rp.cover > 0, rp.blocked)
        assert changed == np.count_nonzero(before != rp.blocked) > 0
        assert np.array_equal(np.sort(rp.changed_nodes), np.flatnonzero(before != rp.blocked))
        before = rp.blocked.copy()
    # Cells that did not move change nothing; another population is swapped whole.
    assert rp.update_cells(motion.cells_at(centers, axes)) == 0
    half = Cells(centers[::2], axes[::2], motion.scales[::2])
    rp.update_cells(half)
    assert np.array_equal(rp.blocked, ~World.build(world.vessel, half).feasible(nodes))
    rp.update_cells(Cells.empty())
    assert not rp.blocked.any() and not rp.cover.any()


def test_full_replan_is_the_snapshot_lattice_dijkstra(moving):
    world, motion, _ = moving
    rp = Replanner(world, TARGET, window=20.0)
    centers, axes = motion.initial()
    advance(motion, centers, axes, np.random.default_rng(1), 2 * STEPS)
    cells = motion.cells_at(centers, axes)
    snap = motion.with_cells(centers, axes)
    rp.full_replan([0.0, 0.0, 10.0], cells)
    field = rp.terminal_field
    lat = build_lattice(snap, 1.0)
    free = np.flatnonzero(~rp.blocked)
    assert np.array_equal(lat.flat, rp.lattice.flat[free])  # same nodes, same order
    target = int(np.searchsorted(lat.flat, rp.lattice.flat[rp.target_node]))
    ref = distance_field(lat, target, "scipy")
    assert np.array_equal(field[free], ref.distances)  # bit for bit
    assert np.all(np.isinf(field[rp.blocked]))


def test_windowed_search_with_the_exact_field_is_the_full_shortest_distance(moving):
    world, motion, _ = moving
    rp = Replanner(world, TARGET, window=20.0, full_every=1000)
    centers, axes = motion.initial()
    rng = np.random.default_rng(2)
    for _ in range(2):
        advance(motion, centers, axes, rng)
        cells = motion.cells_at(centers, axes)
        snap = motion.with_cells(centers, axes)
        for p in free_points(rp, snap, (4.0, 30.0, 60.0, 85.0), rng):
            rp.full_replan(p, cells)
            full = rp.stats["lattice_length"]
            path = rp.replan(p, world=snap)
            st = rp.stats
            assert st["kind"] == "windowed"
            assert math.isclose(st["lattice_length"], full, rel_tol=0, abs_tol=1e-9)
            assert st["expanded"] < rp.lattice.nodes // 4
            assert np.array_equal(path[0], p) and np.array_equal(path[-1], rp.target)


def test_windowed_path_is_clear_to_its_exit_and_follows_the_lattice(moving):
    world, motion, rp = moving
    centers, axes = motion.initial()
    rng = np.random.default_rng(3)
    vis_world = None
    kinds = set()
    for _ in range(5):
        advance(motion, centers, axes, rng)
        snap = motion.with_cells(centers, axes)
        p = free_points(rp, snap, (20.0,), rng)[0]
        try:
            path = rp.replan(p, motion.cells_at(centers, axes))  # no world: lattice path
        except PlanningError:
            continue  # a cell on the target with no field yet
        kinds.add(rp.stats["kind"])
        steps = np.linalg.norm(np.diff(path[1:-1], axis=0), axis=1)
        assert np.all(steps <= math.sqrt(3) + 1e-12) and np.all(steps > 0.99)
        # Up to the window's exit the path is free in this snapshot (beyond it, it follows
        # the last full search's tree, which the cells may have crossed since).
        arc = np.concatenate([[0.0], np.cumsum(steps)])
        head = path[1:-1][arc <= rp.stats["window_length"] + 1e-9]
        assert len(head) > 5 and snap.feasible(head).all()
        if rp.stats["kind"] == "windowed":
            assert np.sum((head - path[1]) ** 2, axis=1).max() <= rp.window**2
        vis_world = snap
    assert kinds == {"full", "windowed"} and vis_world is not None
    assert rp.stats["replans"] == rp.stats["full"] + rp.stats["windowed"]


def test_a_position_inside_a_moved_cell_snaps_to_a_free_node(moving):
    world, motion, _ = moving
    rp = Replanner(world, TARGET, window=20.0)
    k = int(np.argmin(np.abs(world.cells.centers[:, 2] - 40)))
    # 0.3 a inside the collision shape's face, along the cell's axis.
    p = world.cells.centers[k] + world.cells.axes[k] * (0.5 * world.cells.scales[k] + 0.7)
    assert not rp.feasible(p)
    path = rp.replan(p)
    assert np.linalg.norm(path[0] - p) <= START_SNAP_RADIUS
    assert world.feasible(path[:1])[0]


def sealed_world(radius: float = 5.0) -> World:
    """An R 5 vessel with one large cell across it at z = 50: the two halves are sealed."""
    cells = (CellSpec((0.0, 0.0, 50.0), (0.0, 0.0, 1.0), 2.0),)
    return World.from_specs(VesselSpec("straight", radius=radius, length=100),
                            RbcSpec(cells=cells))


def test_an_unreachable_target_raises():
    world = sealed_world()
    rp = Replanner(world, [0.0, 0.0, 90.0], window=15.0)
    with pytest.raises(PlanningError, match="cannot be reached"):
        rp.replan([0.0, 0.0, 10.0])
    with pytest.raises(PlanningError, match="cannot be reached"):
        rp.full_replan([0.0, 0.0, 10.0])
    # Turning the cell to lie along the axis opens the way.
    turned = Cells(np.array([[0.0, 0.0, 50.0]]), np.array([[1.0, 0.0, 0.0]]), np.array([2.0]))
    assert rp.update_cells(turned) > 0
    assert np.allclose(rp.replan([0.0, 0.0, 10.0])[-1], [0.0, 0.0, 90.0])
    with pytest.raises(PlanningError, match="covered"):
        rp.full_replan([0.0, 0.0, 10.0], Cells(np.array([[0.0, 0.0, 90.0]]),
                                               np.array([[0.0, 0.0, 1.0]]), np.array([1.5])))


def test_a_covered_target_far_away_keeps_the_last_field():
    world = World.build(VesselSpec("straight", radius=8, length=100))
    rp = Replanner(world, [0.0, 0.0, 90.0], window=15.0, full_every=1000)
    rp.replan([0.0, 0.0, 10.0])
    on_target = Cells(np.array([[0.0, 0.0, 90.0]]), np.array([[0.0, 0.0, 1.0]]),
                      np.array([1.5]))
    path = rp.replan([0.0, 0.0, 10.0], on_target)
    assert rp.stats["kind"] == "windowed" and rp.stats["target_covered"]
    assert np.allclose(path[-1], [0.0, 0.0, 90.0])
    with pytest.raises(PlanningError, match="covered"):
        rp.replan([0.0, 0.0, 80.0])  # the target lies in the window


def test_bad_arguments():
    world = World.build(VesselSpec("straight", radius=8, length=40))
    with pytest.raises(PlanningError, match="window"):
        Replanner(world, [0.0, 0.0, 30.0], window=2.0)
    with pytest.raises(PlanningError, match="full_every"):
        Replanner(world, [0.0, 0.0, 30.0], full_every=0)
    with pytest.raises(PlanningError, match="vessel alone"):
        from planner.global_planner.planner import GlobalPlanner

        Replanner(sealed_world(), [0.0, 0.0, 30.0],
                  planner=GlobalPlanner.build(sealed_world(), 1.0))
