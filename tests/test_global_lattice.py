"""The 26-neighbour lattice: nodes, CSR edges and weights, memory refusal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.config import parse_scene
from planner.errors import PlanningError
from planner.geometry.world import World
from planner.global_planner.lattice import Lattice, build_lattice, estimate_memory


def free_world() -> World:
    return World.from_scene(parse_scene({"vessel": {"kind": "free"}}))


def brute_force_adjacency(positions: np.ndarray, spacing: float) -> np.ndarray:
    """Dense weights of every pair of nodes that are 26-neighbours (Chebyshev distance h)."""
    delta = positions[:, None, :] - positions[None, :, :]
    cheb = np.abs(delta).max(axis=2)
    neighbours = np.isclose(cheb, spacing)
    return np.where(neighbours, np.linalg.norm(delta, axis=2), 0.0)


def test_cube_of_eight_nodes_has_every_pair_with_its_length():
    lat = build_lattice(free_world(), 1.0, box=(np.zeros(3), (2, 2, 2)), upper=False)
    assert lat.nodes == 8
    assert lat.edges == 28  # every pair of a 2×2×2 cube is a 26-neighbour pair
    g = lat.graph.toarray()
    assert np.array_equal(g, g.T)
    u, v, w = lat.edge_list()
    assert np.all(u < v)
    counts = {1.0: 12, math.sqrt(2): 12, math.sqrt(3): 4}  # edges, face and body diagonals
    for length, n in counts.items():
        assert np.sum(np.isclose(w, length, rtol=0, atol=1e-15)) == n
    # The weight is exactly the Euclidean distance of the node positions.
    pos = lat.positions(np.arange(8))
    assert np.allclose(w, np.linalg.norm(pos[u] - pos[v], axis=1), rtol=0, atol=1e-15)


@pytest.mark.parametrize("spacing", [0.5, 1.0, 2.0])
def test_small_box_matches_brute_force(spacing):
    lat = build_lattice(free_world(), spacing, box=(np.array([0.3, -1.0, 2.0]), (3, 4, 3)),
                        upper=False)
    assert lat.nodes == 36
    pos = lat.positions(np.arange(lat.nodes))
    expected = brute_force_adjacency(pos, spacing)
    got = lat.graph.toarray()
    assert np.allclose(got, expected, rtol=0, atol=1e-12)
    assert lat.graph.indices.dtype == np.int32 and lat.graph.data.dtype == np.float64
    assert lat.graph.has_sorted_indices


def test_vessel_nodes_are_exactly_the_feasible_grid_points_and_edges_join_neighbours():
    spec = parse_scene({"vessel": {"kind": "straight", "radius": 4, "length": 9}})
    world = World.from_scene(spec)
    lat = build_lattice(world, 1.0, upper=False)
    grid = np.stack(np.meshgrid(*[np.arange(n) for n in lat.shape], indexing="ij"), -1)
    points = lat.lo + lat.spacing * grid.reshape(-1, 3)
    feasible = world.feasible(points)
    assert lat.nodes == feasible.sum()
    assert np.allclose(lat.positions(np.arange(lat.nodes)), points[feasible])
    expected = brute_force_adjacency(points[feasible], 1.0)
    assert np.allclose(lat.graph.toarray(), expected, rtol=0, atol=1e-12)


def test_upper_triangle_storage_is_the_upper_half_of_the_full_matrix():
    spec = parse_scene({"vessel": {"kind": "straight", "radius": 9, "length": 36},
                        "rbc": {"volume_fraction": 0.1, "seed": 4}})
    world = World.from_scene(spec)
    full = build_lattice(world, 1.0, upper=False)
    upper = build_lattice(world, 1.0)  # the default
    assert full.directed and not upper.directed
    assert full.edges == upper.edges == full.graph.nnz // 2
    import scipy.sparse as sp

    assert (sp.triu(full.graph, k=1) != upper.graph).nnz == 0


def test_candidates_are_nearest_first_and_within_radius():
    lat = build_lattice(free_world(), 1.0, box=(np.zeros(3), (5, 5, 5)))
    p = np.array([2.2, 1.9, 3.1])
    ids, dist = lat.candidates(p, math.sqrt(3))
    assert np.all(np.diff(dist) >= 0) and dist.max() <= math.sqrt(3)
    assert np.allclose(np.linalg.norm(lat.positions(ids) - p, axis=1), dist)
    assert np.allclose(lat.positions(ids[0]), [2, 2, 3])


def test_too_large_lattice_is_refused_before_allocating():
    world = World.from_scene(parse_scene({"vessel": {"kind": "straight", "radius": 10,
                                                     "length": 40}}))
    with pytest.raises(PlanningError) as err:
        build_lattice(world, 1.0, memory_budget=100_000)
    msg = str(err.value)
    assert "nodes" in msg and "edges" in msg and "GB" in msg and "coarser --spacing" in msg
    # A spacing fine enough to need terabytes is refused from the estimate alone, instantly.
    with pytest.raises(PlanningError, match="would need"):
        build_lattice(world, 0.001)


def test_memory_estimate_grows_with_the_lattice():
    assert estimate_memory(10, 10, 100) < estimate_memory(10, 20, 200)


@pytest.mark.parametrize("spacing", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_spacing_is_a_planning_error(spacing):
    with pytest.raises(PlanningError, match="spacing"):
        build_lattice(free_world(), spacing, endpoints=[[0, 0, 0], [1, 1, 1]])


def test_free_space_box_puts_the_start_on_a_node():
    lat = build_lattice(free_world(), 0.7, endpoints=[[0.25, -3.1, 2.0], [5.0, 4.0, -6.0]])
    assert isinstance(lat, Lattice)
    ids, dist = lat.candidates([0.25, -3.1, 2.0], 1e-9)
    assert ids.size == 1 and dist[0] < 1e-9
