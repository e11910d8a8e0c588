"""Dijkstra backends: scipy and networkx agree; the lattice's known bias; distance fields."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.config import parse_scene
from planner.errors import PlanningError
from planner.geometry.world import World
from planner.global_planner.lattice import build_lattice
from planner.global_planner.shortest_path import (distance_field, lattice_shortest_path,
                                                  networkx_graph)

#: The worst ratio of a 26-neighbour lattice path to the straight line (docs/method.md §10).
WORST_RATIO = 1.1281


def crowded_world(seed: int, radius: float = 9.0, length: float = 36.0) -> World:
    spec = parse_scene({"vessel": {"kind": "straight", "radius": radius, "length": length},
                        "rbc": {"volume_fraction": 0.10, "seed": seed}})
    return World.from_scene(spec)


@pytest.mark.parametrize("seed", [1, 4, 5])
def test_scipy_and_networkx_agree_on_every_distance(seed):
    world = crowded_world(seed)
    lat = build_lattice(world, 1.0)
    rng = np.random.default_rng(seed)
    graph = networkx_graph(lat)
    for source in rng.choice(lat.nodes, 2, replace=False):
        a = distance_field(lat, source, "scipy")
        b = distance_field(lat, source, "networkx", nx_graph=graph)
        assert np.array_equal(np.isfinite(a.distances), np.isfinite(b.distances))
        fin = np.isfinite(a.distances)
        assert np.allclose(a.distances[fin], b.distances[fin], rtol=1e-12, atol=0)
        for target in rng.choice(np.nonzero(fin)[0], 5):
            la, lb = a.distance(target), b.distance(target)
            assert abs(la - lb) <= 1e-9 * max(la, 1.0)
            # Both predecessor trees give paths of that length.
            for f in (a, b):
                nodes = f.path_from_source(target)
                pos = lat.positions(nodes)
                steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
                assert np.all(steps <= math.sqrt(3) * lat.spacing + 1e-12)
                assert math.isclose(steps.sum(), la, rel_tol=1e-9, abs_tol=1e-12)


def test_both_storages_give_the_same_distances():
    world = crowded_world(8)
    full = build_lattice(world, 1.0, upper=False)
    upper = build_lattice(world, 1.0)
    a = distance_field(full, 17, "scipy")
    b = distance_field(upper, 17, "scipy")
    fin = np.isfinite(a.distances)
    assert np.array_equal(fin, np.isfinite(b.distances))
    assert np.allclose(a.distances[fin], b.distances[fin], rtol=1e-12, atol=0)


def test_lattice_length_lies_between_the_chord_and_the_worst_lattice_ratio():
    world = World.from_scene(parse_scene({"vessel": {"kind": "free"}}))
    n = 31
    lat = build_lattice(world, 1.0, box=(np.zeros(3), (n, n, n)))
    centre = lat.index[n // 2, n // 2, n // 2]
    field = distance_field(lat, centre)
    chord = np.linalg.norm(lat.positions(np.arange(lat.nodes)) - lat.positions(centre), axis=1)
    far = chord >= 5.0  # every direction the lattice resolves, out to the box's faces
    ratio = field.distances[far] / chord[far]
    assert ratio.min() >= 1.0 - 1e-12
    assert ratio.max() <= WORST_RATIO
    assert ratio.max() > 1.12  # the bias is real: near the worst direction (1, 0.414, 0.319)
    # Along the worst direction itself.
    worst = np.array([1.0, 0.414, 0.319])
    node = lat.index[tuple(np.rint(n // 2 + 14 * worst / worst.max()).astype(int))]
    assert field.distance(node) / chord[node] > 1.12


def test_unreachable_node_and_bad_backend_raise():
    world = World.from_scene(parse_scene({"vessel": {"kind": "free"}}))
    lat = build_lattice(world, 1.0, box=(np.zeros(3), (3, 3, 3)))
    f = distance_field(lat, 0)
    assert f.reachable(26) and f.distance(26) == pytest.approx(2 * math.sqrt(3))
    with pytest.raises(PlanningError, match="backend"):
        distance_field(lat, 0, "igraph")
    # Two separate blobs: a lattice over a mask with a gap.
    from planner.global_planner.lattice import assemble_lattice

    mask = np.zeros((5, 1, 1), dtype=bool)
    mask[[0, 1, 3, 4]] = True
    split = assemble_lattice(mask, np.zeros(3), 1.0, upper=False)
    f = distance_field(split, 0)
    assert not f.reachable(3)
    with pytest.raises(PlanningError, match="not connected"):
        f.path_to_source(3)
    with pytest.raises(PlanningError, match="cannot be reached"):
        lattice_shortest_path(split, 0, 3)


def test_networkx_refuses_a_graph_that_would_not_fit():
    lat = build_lattice(crowded_world(1), 1.0)
    with pytest.raises(PlanningError, match="networkx graph .* would need .* GB"):
        networkx_graph(lat, memory_budget=1_000_000)


# --- the grid backend ----------------------------------------------------------------------


@pytest.mark.parametrize("seed", [1, 4, 5, 8])
@pytest.mark.parametrize("upper", [True, False])
def test_grid_backend_returns_scipys_distances_and_predecessors_bit_for_bit(seed, upper):
    world = crowded_world(seed)
    lat = build_lattice(world, 1.0, upper=upper)
    rng = np.random.default_rng(seed)
    for source in rng.choice(lat.nodes, 3, replace=False):
        g = distance_field(lat, source, "grid")
        s = distance_field(lat, source, "scipy")
        assert np.array_equal(g.distances, s.distances)
        assert np.array_equal(g.predecessors, s.predecessors)
        assert g.predecessors.dtype == s.predecessors.dtype == np.int32
        # A distance limit cuts both the same way.
        gl = distance_field(lat, source, "grid", limit=7.5)
        sl = distance_field(lat, source, "scipy", limit=7.5)
        assert np.array_equal(gl.distances, sl.distances)
        assert np.array_equal(gl.predecessors, sl.predecessors)


def test_grid_backend_matches_scipy_on_the_curved_vessel_at_two_spacings():
    world = World.from_scene(parse_scene({"vessel": {"kind": "curved", "length": 80, "k1": 0.05,
                                                     "k2": 0.02, "r0": 10, "r1": 15,
                                                     "r_avg": 25},
                                          "rbc": {"volume_fraction": 0.1, "seed": 8}}))
    for spacing in (1.0, 1.3):
        lat = build_lattice(world, spacing)
        g = distance_field(lat, lat.nodes // 2, "grid")
        s = distance_field(lat, lat.nodes // 2, "scipy")
        assert np.array_equal(g.distances, s.distances)
        assert np.array_equal(g.predecessors, s.predecessors)


def test_grid_backend_agrees_with_the_networkx_reference():
    world = crowded_world(5)
    lat = build_lattice(world, 1.0)
    graph = networkx_graph(lat)
    for source in (0, lat.nodes // 2):
        g = distance_field(lat, source, "grid")
        n = distance_field(lat, source, "networkx", nx_graph=graph)
        fin = np.isfinite(n.distances)
        assert np.array_equal(np.isfinite(g.distances), fin)
        assert np.allclose(g.distances[fin], n.distances[fin], rtol=1e-12, atol=0)


def test_grid_penalty_gives_the_weighted_csr_search_bit_for_bit():
    import scipy.sparse as sp

    world = crowded_world(4)
    lat = build_lattice(world, 1.0)
    rng = np.random.default_rng(0)
    penalty = np.where(rng.random(lat.nodes) < 0.5, 0.0, 10 * rng.random(lat.nodes))
    g = lat.graph
    rows = np.repeat(np.arange(lat.nodes), np.diff(g.indptr))
    cost = g.data * (1.0 + 0.5 * (penalty[rows] + penalty[g.indices]))  # the guide's costs
    weights = sp.csr_matrix((cost, g.indices, g.indptr), shape=g.shape)
    a = distance_field(lat, 11, "grid", penalty=penalty)
    b = distance_field(lat, 11, "scipy", weights=weights)
    assert np.array_equal(a.distances, b.distances)
    assert np.array_equal(a.predecessors, b.predecessors)
    with pytest.raises(PlanningError, match="penalty"):
        distance_field(lat, 11, "scipy", penalty=penalty)
    with pytest.raises(PlanningError, match="edge-weight matrix"):
        distance_field(lat, 11, "grid", weights=weights)
    with pytest.raises(PlanningError, match="penalty: expected shape"):
        distance_field(lat, 11, "grid", penalty=penalty[:-1])
    with pytest.raises(PlanningError, match="penalty: must be finite and >= 0"):
        distance_field(lat, 11, "grid", penalty=-penalty)
    with pytest.raises(PlanningError, match="source: node .* is not one of"):
        distance_field(lat, lat.nodes, "grid")
    with pytest.raises(PlanningError, match="target: node -1 is not one of"):
        distance_field(lat, 0, "grid", target=-1)


def test_grid_search_stops_at_its_target_with_the_full_searchs_path():
    world = crowded_world(1)
    lat = build_lattice(world, 1.0)
    full = distance_field(lat, 0, "grid")
    reached = np.flatnonzero(np.isfinite(full.distances))
    target = int(reached[np.argsort(full.distances[reached], kind="stable")[reached.size // 2]])
    part = distance_field(lat, 0, "grid", target=target)
    assert part.target == target and full.target is None
    assert part.distance(target) == full.distance(target)
    assert np.array_equal(part.path_from_source(target), full.path_from_source(target))
    settled = np.isfinite(part.distances)
    assert settled.sum() < np.isfinite(full.distances).sum()
    assert np.array_equal(part.distances[settled], full.distances[settled])
    assert np.all(full.distances[~settled] >= full.distance(target))


def test_default_backend_is_grid():
    from planner.global_planner.shortest_path import BACKENDS, DEFAULT_BACKEND

    lat = build_lattice(World.from_scene(parse_scene({"vessel": {"kind": "free"}})), 1.0,
                        box=(np.zeros(3), (3, 3, 3)))
    assert DEFAULT_BACKEND == "grid" == BACKENDS[0]
    assert distance_field(lat, 0).backend == "grid"
    assert "graph" not in lat.__dict__  # the grid search never builds the CSR matrix
