"""plan_global: snapping and its errors, the guide, re-plans without a new Dijkstra."""

from __future__ import annotations

import numpy as np
import pytest

import planner.global_planner.planner as planner_module
from planner.config import parse_scene
from planner.errors import MicrobotError, PlanningError
from planner.geometry.rbc import Cells
from planner.geometry.world import World
from planner.global_planner.lattice import build_lattice
from planner.global_planner.planner import GlobalPlan, GlobalPlanner, plan_global
from planner.global_planner.waypoints import ProxyWaypoints, densify


def crowded() -> World:
    return World.from_scene(parse_scene({"vessel": {"kind": "straight", "radius": 12,
                                                    "length": 60},
                                         "rbc": {"volume_fraction": 0.10, "seed": 3}}))


def sealed() -> World:
    """A straight vessel whose cross-section one cell seals at z = 20 (placed by hand)."""
    spec = parse_scene({"vessel": {"kind": "straight", "radius": 6, "length": 40}})
    cell = Cells(np.array([[0.0, 0.0, 20.0]]), np.array([[0.0, 0.0, 1.0]]), np.array([1.5]))
    return World.build(spec.vessel, cell)


def test_plan_fields_and_summary():
    world = crowded()
    plan = plan_global(world, [0, 0, 1], [0, 0, 59])
    assert isinstance(plan, GlobalPlan)
    assert plan.nodes == plan.lattice.nodes and plan.edges == plan.lattice.edges
    assert plan.straight_line == pytest.approx(58.0)
    assert 58.0 <= plan.length < plan.lattice_length
    assert plan.path.shape[1] == 3 and plan.guide.shape[1] == 3
    assert plan.build_seconds > 0 and plan.query_seconds > 0
    s = plan.summary()
    for key in ("length", "lattice_length", "nodes", "edges", "backend", "build_seconds",
                "query_seconds"):
        assert key in s
    assert s["backend"] == "grid"
    assert np.allclose(plan.lattice.positions(plan.start_node), plan.lattice_path[0])
    assert np.allclose(plan.lattice.positions(plan.target_node), plan.lattice_path[-1])


def test_plan_search_stops_at_the_target_with_the_whole_search_path(monkeypatch):
    plan = plan_global(crowded(), [0, 0, 1], [0, 0, 30], guide=False)
    planner = plan.planner
    calls = []
    real = planner_module.distance_field
    monkeypatch.setattr(planner_module, "distance_field",
                        lambda *a, **k: calls.append(k.get("target")) or real(*a, **k))
    nearer = planner.plan([0, 0, 1], [0, 0, 20], guide=False)  # settled by the first search
    assert calls == []
    farther = planner.plan([0, 0, 1], [0, 0, 55], guide=False)  # beyond it: a whole field
    assert calls == [None]
    whole = planner.field(plan.start_node)  # cached by that plan
    assert whole.target is None and whole.limit is None and calls == [None]
    for p in (plan, nearer, farther):
        nodes = whole.path_from_source(p.target_node)
        assert np.array_equal(p.lattice.positions(nodes), p.lattice_path)
        assert p.lattice_length == whole.distance(p.target_node)


def test_networkx_backend_gives_the_same_plan():
    world = crowded()
    a = plan_global(world, [0, 0, 1], [0, 0, 59], guide=False)
    b = plan_global(world, [0, 0, 1], [0, 0, 59], backend="networkx", guide=False)
    assert b.backend == "networkx"
    assert b.lattice_length == pytest.approx(a.lattice_length, rel=1e-9)
    assert b.length == pytest.approx(a.length, rel=0.01)


def test_target_in_a_cell_is_an_error_naming_the_point():
    world = crowded()
    inside = world.cells.centers[0]
    with pytest.raises(PlanningError, match="inside a red blood cell") as err:
        plan_global(world, [0, 0, 1], inside)
    assert "target (" in str(err.value)


@pytest.mark.parametrize("target,reason", [
    ([30.0, 0.0, 20.0], "outside the vessel wall"),
    ([0.0, 0.0, 80.0], "outside the vessel"),
    ([11.5, 0.0, 20.0], "closer than 1 a"),
])
def test_target_outside_or_at_the_wall_is_an_error(target, reason):
    world = World.from_scene(parse_scene({"vessel": {"kind": "straight", "radius": 12,
                                                     "length": 60}}))
    with pytest.raises(PlanningError, match=reason):
        plan_global(world, [0, 0, 1], target)


def test_sealed_off_target_is_unreachable():
    world = sealed()
    assert world.why_infeasible([0, 0, 5]) is None and world.why_infeasible([0, 0, 35]) is None
    with pytest.raises(PlanningError, match="cannot be reached from start"):
        plan_global(world, [0, 0, 5], [0, 0, 35])
    # Same side of the cell: fine.
    plan = plan_global(world, [0, 0, 5], [3, 0, 12])
    assert plan.length == pytest.approx(np.linalg.norm([3, 0, 7]), rel=1e-9)


def test_target_far_from_every_node_is_an_error():
    world = World.from_scene(parse_scene({"vessel": {"kind": "straight", "radius": 8,
                                                     "length": 60}}))
    lo, _ = world.vessel.bounds()
    lattice = build_lattice(world, 1.0, box=(lo, (17, 17, 21)))  # covers z in [0, 20] only
    planner = GlobalPlanner(world, lattice)
    with pytest.raises(PlanningError, match="farther than h√3"):
        planner.plan([0, 0, 5], [0, 0, 50])


def test_infeasible_start_near_a_node_snaps_with_a_note_far_one_is_an_error():
    world = World.from_scene(parse_scene({"vessel": {"kind": "straight", "radius": 8,
                                                     "length": 40}}))
    plan = plan_global(world, [0.2, 0.1, 0.4], [0, 0, 30])
    assert plan.notes and "closer than 1 a" in plan.notes[0]
    assert not plan.start_snap.feasible and plan.start_snap.distance <= 3.0
    assert np.allclose(plan.path[0], plan.lattice_path[0])
    with pytest.raises(PlanningError, match="no lattice node lies within 3 a"):
        plan_global(world, [0, 0, -10], [0, 0, 30])


def test_errors_are_microbot_errors_for_the_cli():
    assert issubclass(PlanningError, MicrobotError)


def test_too_large_lattice_and_bad_backend():
    world = crowded()
    with pytest.raises(PlanningError, match="would need"):
        plan_global(world, [0, 0, 1], [0, 0, 59], memory_budget=1_000_000)
    with pytest.raises(PlanningError, match="backend"):
        plan_global(world, [0, 0, 1], [0, 0, 59], backend="boost")


def test_replan_uses_the_guide_field_without_a_new_dijkstra(monkeypatch):
    world = crowded()
    plan = plan_global(world, [0, 0, 1], [0, 0, 59])
    calls = []
    real = planner_module.distance_field
    monkeypatch.setattr(planner_module, "distance_field",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    rng = np.random.default_rng(0)
    from planner.global_planner.pairs import random_feasible_points

    for p in random_feasible_points(world, np.array([-11, -11, 2.0]), np.array([11, 11, 58.0]),
                                    6, rng):
        guide = plan.replan(p)
        assert np.allclose(guide[0], p) and np.allclose(guide[-1], plan.target)
        dense, _ = densify(guide, 0.01)
        assert world.feasible(dense).all()
    assert calls == []


def test_waypoints_follow_the_guide():
    plan = plan_global(crowded(), [0, 0, 1], [0, 0, 59], lookahead=10.0)
    wp = plan.waypoints()
    assert isinstance(wp, ProxyWaypoints) and wp.lookahead == 10.0
    assert np.allclose(wp.target, plan.target)
    proxy = wp.update(plan.start)
    assert np.linalg.norm(proxy - plan.start) >= 10.0 - 1e-9
