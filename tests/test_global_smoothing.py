"""Smoothed lengths: within 1 % of the geodesic where it is known; never through an obstacle."""

from __future__ import annotations

import numpy as np
import pytest

from planner.config import parse_scene
from planner.geometry.world import World
from planner.global_planner.planner import GlobalPlanner, plan_global
from planner.global_planner.smoothing import polyline_length, smooth_path
from planner.global_planner.visibility import Visibility
from planner.global_planner.waypoints import densify

WORST = np.array([1.0, 0.414, 0.319]) / np.linalg.norm([1.0, 0.414, 0.319])


def world_of(scene: dict) -> World:
    return World.from_scene(parse_scene(scene))


def assert_feasible_everywhere(world: World, points: np.ndarray, step: float = 0.01) -> None:
    """Every point of the polyline, sampled every ``step`` a, is a feasible robot centre."""
    dense, _ = densify(points, step)
    ok = world.feasible(dense)
    assert ok.all(), f"{(~ok).sum()} infeasible samples, first at {dense[~ok][0]}"


def random_directions(n: int, seed: int) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return np.concatenate([WORST[None], v / np.linalg.norm(v, axis=1, keepdims=True)])


def test_free_space_length_is_the_chord_in_every_direction():
    world = world_of({"vessel": {"kind": "free"}})
    reach = 20.0
    planner = GlobalPlanner.build(world, 1.0, endpoints=[[0, 0, 0], [-reach] * 3, [reach] * 3],
                                  margin=2.0)
    for u in random_directions(40, seed=3):
        target = reach * u + np.array([0.13, -0.27, 0.31])  # off the lattice
        plan = planner.plan([0.0, 0.0, 0.0], target, guide=False)
        chord = np.linalg.norm(target)
        assert plan.length <= 1.01 * chord and plan.length >= chord - 1e-9
        node_chord = np.linalg.norm(plan.lattice_path[-1] - plan.lattice_path[0])
        assert node_chord - 1e-9 <= plan.lattice_length <= 1.1281 * node_chord
    # The worst lattice direction is biased by ~12.8 % on the lattice, not after smoothing.
    plan = planner.plan([0.0, 0.0, 0.0], reach * WORST, guide=False)
    assert plan.lattice_length / reach > 1.11
    assert plan.length == pytest.approx(reach, rel=1e-9)


def test_plan_global_in_free_space_sizes_its_own_box():
    world = world_of({"vessel": {"kind": "free"}})
    plan = plan_global(world, [1.0, 2.0, 3.0], [-20.0, 15.0, 31.0])
    chord = np.linalg.norm([-21.0, 13.0, 28.0])
    assert plan.length == pytest.approx(chord, rel=1e-9)
    assert np.allclose(plan.guide, [[1.0, 2.0, 3.0], [-20.0, 15.0, 31.0]])


def test_empty_straight_vessel_chords_are_exact():
    world = world_of({"vessel": {"kind": "straight", "radius": 10, "length": 60}})
    planner = GlobalPlanner.build(world, 1.0)
    rng = np.random.default_rng(5)
    for _ in range(8):
        # Feasible points anywhere in the cylinder: every chord between them is feasible.
        r = 9.0 * np.sqrt(rng.uniform(0, 1, 2))
        phi = rng.uniform(0, 2 * np.pi, 2)
        z = rng.uniform(1, 59, 2)
        a, b = (np.array([r[i] * np.cos(phi[i]), r[i] * np.sin(phi[i]), z[i]]) for i in range(2))
        plan = planner.plan(a, b, guide=False)
        chord = np.linalg.norm(b - a)
        assert chord - 1e-9 <= plan.length <= 1.01 * chord
        assert plan.lattice_length >= plan.length - 2.0  # nodes are within h√3/2 of the ends


def test_empty_curved_vessel_chord_is_exact_where_it_is_clear():
    scene = {"vessel": {"kind": "curved", "length": 120, "r1": 12, "r0": 3, "r_avg": 8}}
    world = world_of(scene)
    planner = GlobalPlanner.build(world, 1.0)
    vessel = world.vessel
    clear = {True: 0, False: 0}
    for z0, z1 in [(2.0, 25.0), (40.0, 55.0), (5.0, 60.0), (2.0, 118.0), (30.0, 100.0)]:
        a, b = vessel.axis_point(np.array(z0)), vessel.axis_point(np.array(z1))
        plan = planner.plan(a, b, guide=False)
        chord = np.linalg.norm(b - a)
        samples = a + np.linspace(0, 1, 4001)[:, None] * (b - a)
        visible = bool(world.feasible(samples).all())
        clear[visible] += 1
        if visible:
            assert plan.length <= 1.01 * chord
        else:  # the vessel bends: the geodesic hugs the inner wall
            assert plan.length > chord
        assert plan.length < plan.lattice_length
        assert_feasible_everywhere(world, plan.path)
    assert clear[True] >= 2 and clear[False] >= 1  # both kinds of pair were exercised


CROWDED = [({"radius": 12, "length": 60}, 0.10, s) for s in (1, 2, 3, 5)] + \
    [({"radius": 12, "length": 50}, 0.15, s) for s in (1, 4)]


@pytest.mark.parametrize("vessel,fraction,seed", CROWDED)
def test_crowded_paths_and_guides_never_touch_a_cell_or_the_wall(vessel, fraction, seed):
    world = world_of({"vessel": {"kind": "straight", **vessel},
                      "rbc": {"volume_fraction": fraction, "seed": seed}})
    planner = GlobalPlanner.build(world, 1.0)
    rng = np.random.default_rng(seed)
    length = vessel["length"]
    starts = [np.array([0.0, 0.0, 1.0])]
    targets = [np.array([0.0, 0.0, length - 1.0])]
    from planner.global_planner.pairs import random_feasible_points

    pts = random_feasible_points(world, np.array([-11, -11, 1.0]), np.array([11, 11, length - 1]),
                                 4, rng)
    starts += [pts[0], pts[1]]
    targets += [pts[2], pts[3]]
    for s, t in zip(starts, targets):
        plan = planner.plan(s, t)
        assert plan.unverified_segments == 0
        assert np.allclose(plan.path[0], s) and np.allclose(plan.path[-1], t)
        assert np.allclose(plan.guide[0], s) and np.allclose(plan.guide[-1], t)
        assert_feasible_everywhere(world, plan.path)
        assert_feasible_everywhere(world, plan.guide)
        chord = np.linalg.norm(t - s)
        assert chord - 1e-9 <= plan.length <= plan.lattice_length + 2.0
        assert plan.length == pytest.approx(polyline_length(plan.path))


def test_lattice_paths_clip_cells_but_smoothing_repairs_them():
    # The raw lattice polyline of a crowded scene cuts the cells' rims between nodes; the
    # smoothed path must not (this is why smoothing certifies segments, not nodes).
    world = world_of({"vessel": {"kind": "straight", "radius": 12, "length": 60},
                      "rbc": {"volume_fraction": 0.10, "seed": 1}})
    plan = plan_global(world, [0, 0, 1], [0, 0, 59], guide=False)
    dense, _ = densify(plan.lattice_path, 0.01)
    assert not world.feasible(dense).all()
    assert_feasible_everywhere(world, plan.path)


def test_smooth_path_keeps_the_guide_margin():
    world = world_of({"vessel": {"kind": "straight", "radius": 12, "length": 60},
                      "rbc": {"volume_fraction": 0.10, "seed": 2}})
    plan = plan_global(world, [0, 0, 1], [0, 0, 59])
    vis = Visibility(world)
    dense_path, arc = densify(plan.path, 0.05)
    dense_guide, garc = densify(plan.guide, 0.05)
    inner = lambda c, a: c[(a > 3) & (a < a[-1] - 3)]  # noqa: E731 - away from the end caps
    path_clear = inner(vis.clearance(dense_path), arc)
    guide_clear = inner(vis.clearance(dense_guide), garc)
    assert np.median(guide_clear) > np.median(path_clear) + 0.5
    assert np.percentile(guide_clear, 10) > np.percentile(path_clear, 10)


def test_smooth_path_of_a_zigzag_in_free_space_is_the_chord():
    world = world_of({"vessel": {"kind": "free"}})
    vis = Visibility(world)
    zigzag = np.array([[0, 0, 0], [1, 1, 0], [2, 0, 0], [3, 1, 0], [4, 0, 0.0]])
    sm = smooth_path(vis, zigzag)
    assert np.allclose(sm.points, [[0, 0, 0], [4, 0, 0]])
    assert sm.length == pytest.approx(4.0)
