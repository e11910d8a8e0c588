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


# --- the block-sparse grid -----------------------------------------------------------------


def reference_csr(mask: np.ndarray, spacing: float, upper: bool):
    """The adjacency of a dense mask by the index arithmetic of the dense build (the lattice's
    construction before the block-sparse grid): the reference for exact comparisons."""
    import itertools

    import scipy.sparse as sp

    padded = tuple(n + 2 for n in mask.shape)
    grid = np.full(padded, -1, dtype=np.int64)
    nodes = int(mask.sum())
    grid[1:-1, 1:-1, 1:-1][mask] = np.arange(nodes)
    where = np.flatnonzero(grid.ravel() >= 0)
    offsets = np.array([o for o in itertools.product((-1, 0, 1), repeat=3) if o != (0, 0, 0)])
    jumps = offsets @ np.array([padded[1] * padded[2], padded[2], 1])
    lengths = spacing * np.sqrt((offsets**2).sum(axis=1))
    keep = jumps > 0 if upper else np.ones(26, dtype=bool)
    order = np.argsort(jumps[keep])
    jumps, lengths = jumps[keep][order], lengths[keep][order]
    nb = grid.ravel()[where[:, None] + jumps[None, :]]
    valid = nb >= 0
    indptr = np.concatenate([[0], np.cumsum(valid.sum(axis=1))])
    return sp.csr_matrix((np.broadcast_to(lengths, nb.shape)[valid], nb[valid], indptr),
                         shape=(nodes, nodes))


SCENES = [
    {"vessel": {"kind": "straight", "radius": 9, "length": 36},
     "rbc": {"volume_fraction": 0.1, "seed": 4}},
    {"vessel": {"kind": "curved", "length": 60, "k1": 0.05, "k2": 0.02, "r0": 10, "r1": 15,
                "r_avg": 25}},
    {"vessel": {"kind": "straight", "radius": 5.5, "length": 23}},
]


@pytest.mark.parametrize("scene", SCENES)
@pytest.mark.parametrize("spacing", [1.0, 0.7])
def test_block_sparse_lattice_numbers_and_joins_nodes_exactly_as_the_dense_grid(scene, spacing):
    world = World.from_scene(parse_scene(scene))
    for upper in (True, False):
        lat = build_lattice(world, spacing, upper=upper)
        mask = world.feasible_grid(lat.lo, spacing, lat.shape)  # the dense mask
        assert np.array_equal(lat.flat, np.flatnonzero(mask.ravel()))
        expected_index = np.full(mask.shape, -1, dtype=np.int32)
        expected_index[mask] = np.arange(lat.nodes)
        assert np.array_equal(lat.index, expected_index)
        ref = reference_csr(mask, spacing, upper)
        got = lat.graph
        assert np.array_equal(got.indptr, ref.indptr)
        assert np.array_equal(got.indices, ref.indices)
        assert np.array_equal(got.data, ref.data)  # bit for bit
        assert lat.edges == (ref.nnz if upper else ref.nnz // 2)
    # The edge count comes from the grid without building the graph.
    fresh = build_lattice(world, spacing)
    assert fresh.edges == lat.edges and "graph" not in fresh.__dict__


def test_lookup_matches_the_dense_index_everywhere_and_is_minus_one_outside():
    world = World.from_scene(parse_scene(SCENES[0]))
    lat = build_lattice(world, 1.0)
    grid = np.stack(np.meshgrid(*[np.arange(-2, n + 2) for n in lat.shape], indexing="ij"), -1)
    got = lat.lookup(grid)
    inside = np.all((grid >= 0) & (grid < np.asarray(lat.shape)), axis=-1)
    assert np.all(got[~inside] == -1)
    assert np.array_equal(got[inside].reshape(lat.shape), lat.index)


class _PartVessel:
    """A straight vessel that declares only some boxes as its parts."""

    def __init__(self, vessel, boxes):
        self._vessel, self._boxes = vessel, np.asarray(boxes, dtype=float)

    def __getattr__(self, name):
        return getattr(self._vessel, name)

    def part_boxes(self):
        return self._boxes


class _PartWorld:
    def __init__(self, world, boxes):
        self._world, self.vessel = world, _PartVessel(world.vessel, boxes)

    def kernel_args(self):
        return self._world.kernel_args()


def test_only_blocks_meeting_a_part_box_are_evaluated_and_stored():
    world = World.from_scene(parse_scene({"vessel": {"kind": "straight", "radius": 6,
                                                     "length": 200}}))
    # Two separate parts of the lumen: the feasible points in them, nothing between.
    boxes = [[[-6, -6, 0], [6, 6, 30]], [[-6, -6, 150], [6, 6, 200]]]
    lat = build_lattice(_PartWorld(world, boxes), 1.0)
    full = build_lattice(world, 1.0)
    pos = full.positions(np.arange(full.nodes))
    near = (pos[:, 2] <= 30 + 8) | (pos[:, 2] >= 150 - 8)  # boxes widen to whole blocks
    got = lat.positions(np.arange(lat.nodes))
    assert {tuple(p) for p in got} <= {tuple(p) for p in pos[near]}
    assert {tuple(p) for p in pos[(pos[:, 2] <= 30) | (pos[:, 2] >= 150)]} <= {
        tuple(p) for p in got}
    assert lat.blocks.coords.shape[0] < full.blocks.coords.shape[0] / 2
    # Node ids stay in C order of the grid index.
    assert np.all(np.diff(lat.flat) > 0)


def test_dense_index_of_a_huge_grid_is_refused(monkeypatch):
    import planner.global_planner.lattice as lattice_module

    lat = build_lattice(free_world(), 1.0, box=(np.zeros(3), (4, 4, 4)))
    monkeypatch.setattr(lattice_module, "DENSE_INDEX_MAX_POINTS", 63)
    with pytest.raises(PlanningError, match="dense index .* use Lattice.lookup"):
        lat.index


def test_lazy_graph_is_refused_beyond_its_memory_budget():
    world = World.from_scene(parse_scene(SCENES[2]))
    lat = build_lattice(world, 1.0, memory_budget=10**9)
    small = Lattice(lat.lo, lat.spacing, lat.shape, lat.flat, lat.blocks, lat.directed,
                    memory_budget=1000)
    with pytest.raises(PlanningError, match="lattice graph .* would need"):
        small.graph
    assert lat.graph.nnz > 0
