"""Network and tree vessels: the one-edge network is the straight vessel, the kernels agree with
an independent numpy model of cut round cones, the volume with Monte Carlo, the tree with its
definition, and cells fit inside."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from planner.config import RbcSpec, VesselSpec, load_scene, parse_scene
from planner.config.tree import MURRAY_RATIO
from planner.errors import SceneError
from planner.geometry import kernels
from planner.geometry.network import union_volume
from planner.geometry.placement import place_cells
from planner.geometry.rbc import orthonormal_basis, surface_template
from planner.geometry.vessel import Vessel
from planner.geometry.world import World

R, L = 25.0, 500.0
BIFURCATION = {"kind": "network",
               "nodes": [[0, 0, 0, 20], [0, 0, 150, 20], [40, 0, 280, 16], [-40, 0, 280, 16]],
               "edges": [[0, 1], [1, 2, 16, 16], [1, 3, 16, 16]]}
#: A tapering, asymmetric network: a cone trunk, a thin and a thick branch, one closed end.
TAPERED = {"kind": "network",
           "nodes": [[0, 0, 0, 18], [5, 0, 120, 14], [60, 10, 200, 6], [-30, -5, 230, 12],
                     [-40, -5, 300, 9]],
           "edges": [[0, 1], [1, 2, 9, 5], [1, 3], [3, 4]]}


def vessel_of(block) -> Vessel:
    return Vessel(parse_scene({"vessel": block}).vessel)


def one_edge(radius=R, length=L) -> Vessel:
    return vessel_of({"kind": "network", "nodes": [[0, 0, 0, radius], [0, 0, length, radius]],
                      "edges": [[0, 1]]})


# --- an independent model: plain numpy, brute force over every segment ------------------------

def reference_depth(vessel: Vessel, points: np.ndarray) -> np.ndarray:
    """Depth (a) of each point in the lumen: max over edges of min(round-cone depth, open-end
    planes), computed from the scene's nodes and edges alone (no kernel arrays)."""
    graph = vessel.spec.network_arrays()
    xyz, radii = graph.nodes[:, :3], graph.radii
    degree = np.bincount(graph.edges.ravel(), minlength=len(xyz))
    best = np.full(len(points), -np.inf)
    for (i, j), (ra, rb) in zip(graph.edges, radii):
        a, b = xyz[i], xyz[j]
        length = np.linalg.norm(b - a)
        u = (b - a) / length
        rel = points - a
        h = rel @ u
        rho = np.linalg.norm(rel - h[:, None] * u, axis=1)
        # The hull of two circles in the (h, rho) half-plane is disc a ∪ disc b ∪ the
        # trapezoid of the tangent points t1, t2 and their mirror images; its boundary is
        # arc a (angles up to 90° + θ from -h), the tangent segment, arc b.
        sin = (ra - rb) / length
        cos = math.sqrt(1 - sin * sin)
        t1 = np.array([ra * sin, ra * cos])
        t2 = np.array([length + rb * sin, rb * cos])
        d = t2 - t1
        s = np.clip(((h - t1[0]) * d[0] + (rho - t1[1]) * d[1]) / (d @ d), 0, 1)
        on_line = np.hypot(h - (t1[0] + s * d[0]), rho - (t1[1] + s * d[1]))
        above = (h - t1[0]) * (-d[1]) + (rho - t1[1]) * d[0]  # > 0: beyond the tangent line
        inside = ((np.hypot(h, rho) <= ra) | (np.hypot(h - length, rho) <= rb)
                  | ((h >= t1[0]) & (h <= t2[0]) & (above <= 0)))
        arc_a = np.where(np.arctan2(rho, -h) <= math.pi / 2 + math.asin(sin),
                         np.abs(np.hypot(h, rho) - ra), np.inf)
        arc_b = np.where(np.arctan2(rho, h - length) <= math.pi / 2 - math.asin(sin),
                         np.abs(np.hypot(h - length, rho) - rb), np.inf)
        dist = np.minimum.reduce([on_line, arc_a, arc_b])
        depth = np.where(inside, dist, -dist)
        if degree[i] == 1:
            depth = np.minimum(depth, h)
        if degree[j] == 1:
            depth = np.minimum(depth, length - h)
        best = np.maximum(best, depth)
    return best


# --- the one-edge network is the straight vessel ------------------------------------------

def test_one_edge_network_is_the_straight_vessel_at_random_points(rng):
    net, straight = World.build(one_edge()), World.build(VesselSpec("straight", radius=R, length=L))
    pts = rng.uniform([-R - 3, -R - 3, -4], [R + 3, R + 3, L + 4], (100_000, 3))
    assert np.array_equal(net.feasible(pts), straight.feasible(pts))
    assert np.array_equal(net.occupied(pts), straight.occupied(pts))
    for c in (0.0, 1.0, 2.5):
        assert np.array_equal(net.vessel.inside(pts, c), straight.vessel.inside(pts, c))
    assert net.vessel.volume == pytest.approx(straight.vessel.volume, rel=1e-14)
    for mine, theirs in zip(net.vessel.bounds(), straight.vessel.bounds()):
        assert np.array_equal(mine, theirs)
    assert net.vessel.length == L


def test_one_edge_network_is_the_straight_vessel_on_its_boundary():
    net, straight = World.build(one_edge()), World.build(VesselSpec("straight", radius=R, length=L))
    theta = np.linspace(0, 2 * math.pi, 97)
    z = np.array([0.0, 1.0, 1.0 + 1e-12, 37.3, 250.0, L - 1, L - 1 - 1e-12, L])
    pts = []
    for r in (R - 1, R - 1 - 1e-12, R - 1 + 1e-12, R, R - 1e-12):
        for zz in z:
            pts += [[r * math.cos(t), r * math.sin(t), zz] for t in theta]
    # The end planes on and off the axis, and just beyond an open end's cut (inside the end
    # sphere that the cut removes).
    for zz in (1.0, L - 1, 1 - 1e-12, L - 1 + 1e-12, -1e-9, L + 1e-9, -0.5, -5.0, L + 5.0):
        pts += [[0, 0, zz], [R - 1, 0, zz], [0, -(R - 1), zz], [3.0, 4.0, zz]]
    pts = np.array(pts)
    assert np.array_equal(net.feasible(pts), straight.feasible(pts))
    assert np.array_equal(net.occupied(pts), straight.occupied(pts))
    assert not net.feasible(np.array([[0, 0, -1e-9], [0, 0, -5.0], [0, 0, L + 1e-9]])).any()


def test_one_edge_network_gives_the_straight_lattice_path():
    from planner.global_planner.planner import plan_global

    radius, length = 8.0, 60.0
    start, target = (0.0, 0.0, 1.0), (0.0, 2.0, length - 1.0)
    lengths = []
    for spec in (one_edge(radius, length).spec, VesselSpec("straight", radius=radius,
                                                           length=length)):
        world = World.build(spec)
        plan = plan_global(world, start, target, spacing=1.0, guide=False)
        lengths.append(plan.lattice_length)
    assert lengths[0] == lengths[1]


# --- feasibility kernels against the numpy model -------------------------------------------

@pytest.mark.parametrize("block", [BIFURCATION, TAPERED, {"kind": "tree"}],
                         ids=["bifurcation", "tapered", "tree"])
def test_feasibility_matches_the_reference(block, rng):
    v = vessel_of(block)
    world = World.build(v)
    lo, hi = v.bounds()
    pts = np.concatenate([rng.uniform(lo - 3, hi + 3, (60_000, 3)), v.sample_lumen(rng, 40_000)])
    depth = reference_depth(v, pts)
    sure = np.abs(depth - 1.0) > 1e-7
    assert np.array_equal(world.feasible(pts)[sure], (depth >= 1.0)[sure])
    sure = np.abs(depth) > 1e-7
    assert np.array_equal(v.inside(pts, 0.0)[sure], (depth >= 0.0)[sure])
    # The compiled depth is the reference's wherever one segment decides (no crease).
    e, kdepth = np.empty(len(pts), dtype=np.int64), np.empty(len(pts))
    from planner.geometry.vessel import _deepest_points
    _deepest_points(v.kernel_params(), np.ascontiguousarray(pts), e, kdepth)
    inside = depth > 0
    assert np.allclose(kdepth[inside], depth[inside], atol=1e-9)


def test_junction_and_cone_boundary_points():
    v = vessel_of(TAPERED)
    world = World.build(v)
    f = v.network.fields
    # On each segment's cone line, 1 a inside and 1 a + 1e-6 outside that line (mid-segment).
    e = np.arange(len(f.seg_len))
    h = 0.5 * f.seg_len
    rad = v.network.section_radius(e, h)
    basis = np.cross(f.seg_u, [0.3, 0.5, 0.81])
    basis /= np.linalg.norm(basis, axis=1, keepdims=True)
    axis = f.seg_a + h[:, None] * f.seg_u
    # Inward normal distance 1 a from the cone line = 1/cos θ along the section's radius.
    inner = axis + (rad - (1 + 1e-6) / f.seg_cos)[:, None] * basis
    outer = axis + (rad - (1 - 1e-6) / f.seg_cos)[:, None] * basis
    assert world.feasible(inner).all() and not world.feasible(outer).any()
    # A closed end (node 4 has degree 1: it is open; node 3 is a junction of two edges).
    assert world.feasible(np.array([[-30, -5, 230]])).all()


# --- sizes ---------------------------------------------------------------------------------

@pytest.mark.parametrize("block", [BIFURCATION, TAPERED], ids=["bifurcation", "tapered"])
def test_volume_matches_monte_carlo(block):
    v = vessel_of(block)
    lo, hi = v.bounds()
    gen = np.random.default_rng(99)
    n = 3_000_000
    hits = 0
    for _ in range(6):
        pts = gen.uniform(lo, hi, (n // 6, 3))
        hits += int((reference_depth(v, pts) >= 0).sum())
    frac = hits / n
    box = float(np.prod(hi - lo))
    sigma = box * math.sqrt(frac * (1 - frac) / n)
    assert abs(v.volume - frac * box) < 4 * sigma
    # And the quadrature has converged: finer sub-cells change it by < 1e-4.
    assert union_volume(v.network, 40) == pytest.approx(v.volume, rel=1e-4)


def test_segment_volumes_are_exact():
    # One cone segment with open ends: ∫ π R(h)² dh, R from the hull of its spheres.
    v = vessel_of({"kind": "network", "nodes": [[0, 0, 0, 10], [0, 0, 30, 4]],
                   "edges": [[0, 1]]})
    h = np.linspace(0, 30, 200_001)
    r = v.network.section_radius(np.zeros_like(h, dtype=int), h)
    assert v.volume == pytest.approx(np.trapezoid(math.pi * r * r, h), rel=1e-8)
    # A closed segment (both ends junctions) keeps both end spheres whole.
    chain = vessel_of({"kind": "network", "nodes": [[0, 0, 0, 6], [0, 0, 20, 6], [0, 0, 50, 3],
                                                    [0, 0, 70, 3]],
                       "edges": [[0, 1], [1, 2], [2, 3]]})
    g = chain.network
    h = np.linspace(-6, 36, 400_001)
    r = g.section_radius(np.ones_like(h, dtype=int), h)
    assert g.volumes[1] == pytest.approx(np.trapezoid(math.pi * r * r, h), rel=1e-8)


def test_bounds_and_part_boxes_cover_the_lumen_tightly(rng):
    for block in (BIFURCATION, TAPERED, {"kind": "tree"}):
        v = vessel_of(block)
        pts = v.sample_lumen(rng, 200_000)
        lo, hi = v.bounds()
        assert (pts >= lo - 1e-9).all() and (pts <= hi + 1e-9).all()
        assert np.all(pts.min(axis=0) - lo < 1.5) and np.all(hi - pts.max(axis=0) < 1.5)
        boxes = v.part_boxes()
        assert boxes.shape == (len(v.network), 2, 3)
        within = ((pts[:, None] >= boxes[None, :, 0] - 1e-9)
                  & (pts[:, None] <= boxes[None, :, 1] + 1e-9)).all(axis=2).any(axis=1)
        assert within.all()


def test_samples_are_uniform_in_the_lumen(rng):
    # Half of the bifurcation's volume lies on each side of a plane through its symmetry axis.
    v = vessel_of(BIFURCATION)
    pts = v.sample_lumen(rng, 400_000)
    assert v.inside(pts).all()
    assert (pts[:, 0] > 0).mean() == pytest.approx(0.5, abs=0.004)
    # The fraction below z = 150 (the trunk's cylinder) is its share of the volume.
    trunk = math.pi * 20**2 * 150
    assert (pts[:, 2] < 150).mean() == pytest.approx(trunk / v.volume, abs=0.004)


# --- the tree --------------------------------------------------------------------------------

def test_tree_follows_its_definition():
    spec = parse_scene({"vessel": {"kind": "tree", "generations": 3, "angle": 30,
                                   "seed": 4}}).vessel
    graph = spec.network_arrays()
    assert len(graph.edges) == 15 and len(graph.nodes) == 16
    xyz = graph.nodes[:, :3]
    assert np.array_equal(xyz[0], [0, 0, 0]) and np.array_equal(xyz[1], [0, 0, 150])
    assert list(graph.open_nodes) == [0] + list(range(8, 16))
    parent_of = {int(j): int(i) for i, j in graph.edges}
    edge_of = {int(j): k for k, (i, j) in enumerate(graph.edges)}
    for child in range(2, 16):
        p = parent_of[child]
        gp = parent_of[p]
        level = int(math.log2(child))  # nodes 2-3: level 1, 4-7: level 2, 8-15: level 3
        d_child, d_parent = xyz[child] - xyz[p], xyz[p] - xyz[gp]
        assert np.linalg.norm(d_child) == pytest.approx(150 * 0.8**level)
        cos = d_child @ d_parent / np.linalg.norm(d_child) / np.linalg.norm(d_parent)
        assert math.degrees(math.acos(min(cos, 1.0))) == pytest.approx(30)
        assert graph.radii[edge_of[child]] == pytest.approx([25 * MURRAY_RATIO**level] * 2)
    # Siblings lie in one plane with their parent's axis, on either side of it.
    for p in range(1, 8):
        a, b = [c for c in range(2, 16) if parent_of[c] == p]
        axis = xyz[p] - xyz[parent_of[p]]
        normal = np.cross(xyz[a] - xyz[p], xyz[b] - xyz[p])
        assert abs(normal @ axis) < 1e-9 * np.linalg.norm(normal) * np.linalg.norm(axis)
    # Murray's law at every junction: r³ is conserved.
    assert (25 * MURRAY_RATIO) ** 3 * 2 == pytest.approx(25**3)


def test_tree_seed_turns_the_planes():
    a = parse_scene({"vessel": {"kind": "tree", "seed": 0}}).vessel.network_arrays()
    b = parse_scene({"vessel": {"kind": "tree", "seed": 0}}).vessel.network_arrays()
    c = parse_scene({"vessel": {"kind": "tree", "seed": 1}}).vessel.network_arrays()
    assert np.array_equal(a.nodes, b.nodes) and not np.allclose(a.nodes, c.nodes)
    g0 = parse_scene({"vessel": {"kind": "tree", "generations": 0}}).vessel
    assert g0.network_arrays().edges.tolist() == [[0, 1]]


def test_default_endpoints_are_feasible_and_one_a_inside():
    for block in (BIFURCATION, TAPERED, {"kind": "tree"}, {"kind": "tree", "generations": 6}):
        scene = parse_scene({"vessel": block})
        world = World.build(scene.vessel)
        assert world.feasible(np.array([scene.start, scene.target])).all()
        ends = world.vessel.open_ends()
        for point, (centre, normal, _) in zip((scene.start, scene.target), ends):
            offset = np.asarray(point) - centre
            assert offset @ normal == pytest.approx(1.0, abs=1e-8)
            assert np.linalg.norm(offset - (offset @ normal) * normal) < 1e-9
    tree = parse_scene({"vessel": {"kind": "tree"}})
    graph = tree.vessel.network_arrays()
    assert tree.target == graph.inside_point(1) and graph.open_nodes[1] == 8  # the first leaf


def test_open_ends_directions_and_lengths():
    v = vessel_of(TAPERED)
    ends = v.open_ends()
    assert [tuple(np.round(c, 6)) for c, _, _ in ends] == [(0, 0, 0), (60, 10, 200),
                                                           (-40, -5, 300)]
    centre, normal, radius = ends[1]  # the thin branch, narrowing toward its open end
    assert radius == pytest.approx(5 / math.sqrt(1 - (4 / np.linalg.norm([55, 10, 80])) ** 2))
    lengths = [np.linalg.norm(np.subtract(b, a)) for a, b in
               [((0, 0, 0), (5, 0, 120)), ((5, 0, 120), (60, 10, 200)),
                ((5, 0, 120), (-30, -5, 230)), ((-30, -5, 230), (-40, -5, 300))]]
    assert v.length == pytest.approx(sum(lengths))
    d = v.direction_at(np.array([[0, 0, 60.0], [32, 5, 160], [500, 0, 0]]))
    assert np.allclose(d[0], np.array([5, 0, 120]) / np.linalg.norm([5, 0, 120]))
    assert np.allclose(d[1], np.array([55, 10, 80]) / np.linalg.norm([55, 10, 80]))
    assert np.array_equal(d[2], [0, 0, 0])
    straight = Vessel(VesselSpec("straight", radius=5, length=30))
    assert np.allclose(straight.direction_at(np.array([[0, 0, 3.0]])), [[0, 0, 1]])


def test_why_infeasible_names_the_part():
    world = World.build(vessel_of(BIFURCATION))
    assert world.why_infeasible([0, 0, 75]) is None
    assert "open end at node 0" in world.why_infeasible([0, 0, 0.5])
    assert "beyond the open end at node 0" in world.why_infeasible([0, 0, -3])
    assert "wall" in world.why_infeasible([0, 19.5, 75])
    assert "outside the vessel lumen" in world.why_infeasible([0, 40, 75])


# --- cells ---------------------------------------------------------------------------------

def test_cells_placed_in_a_tree_lie_inside_and_reach_the_fraction():
    scene = load_scene("data/tree.yaml")
    t = time.perf_counter()
    world = World.from_scene(scene)
    elapsed = time.perf_counter() - t
    assert abs(world.volume_fraction - 0.10) <= 0.005
    cells, v = world.cells, world.vessel
    u, w = orthonormal_basis(cells.axes)
    frame = np.stack([u, w, cells.axes], axis=2)
    surface = (np.einsum("mij,kj->mki", frame, surface_template())
               * cells.scales[:, None, None] + cells.centers[:, None])
    assert v.inside(cells.centers).all() and v.inside(surface.reshape(-1, 3)).all()
    assert elapsed < 60


def test_placement_is_reproducible_in_a_network():
    v = vessel_of(BIFURCATION)
    a = place_cells(v, RbcSpec(0.05, (1.5, 2.0), 3))
    b = place_cells(v, RbcSpec(0.05, (1.5, 2.0), 3))
    assert np.array_equal(a.centers, b.centers) and len(a) > 10


def test_listed_cells_inside_a_network():
    block = {"vessel": BIFURCATION, "rbc": {"cells": [
        {"center": [0, 0, 80], "axis": [0, 0, 1], "scale": 2.0},
        {"center": [30, 0, 250], "axis": [1, 0, 0], "scale": 1.5}]}}
    world = World.from_scene(parse_scene(block))
    assert len(world.cells) == 2 and world.in_cells(np.array([[0, 0, 80]]))[0]
    block["rbc"]["cells"].append({"center": [0, 60, 80], "axis": [0, 0, 1], "scale": 2.0})
    with pytest.raises(SceneError, match=r"rbc\.cells\[2\]\.center"):
        World.from_scene(parse_scene(block))


# --- cost ------------------------------------------------------------------------------------

def test_a_deep_tree_costs_about_a_small_network_per_point(rng):
    # The segment bins make a point's test independent of the network's size: 255 segments
    # cost about what 3 do. (A straight vessel is cheaper still: its struct carries no
    # segment arrays, see kernels.VESSEL_FAMILIES.)
    tree = World.build(parse_scene({"vessel": {"kind": "tree", "generations": 7}}).vessel)
    assert len(tree.vessel.network) == 255
    small = World.build(parse_scene({"vessel": {"kind": "tree", "generations": 1}}).vessel)
    assert len(small.vessel.network) == 3
    pts_tree = tree.vessel.sample_lumen(rng, 400_000)
    pts_small = small.vessel.sample_lumen(rng, 400_000)
    tree.feasible(pts_tree[:100])
    small.feasible(pts_small[:100])

    def best(world, pts):
        times = []
        for _ in range(3):
            t = time.perf_counter()
            world.feasible(pts)
            times.append(time.perf_counter() - t)
        return min(times)

    assert best(tree, pts_tree) < 3 * best(small, pts_small)
    # Each point looks at a few segments only.
    per_bin = np.diff(tree.vessel.network.fields.seg_bin_start)
    assert per_bin.max() <= 12


def test_kernel_struct_carries_the_network():
    w = World.build(vessel_of(BIFURCATION)).kernel_args()
    assert w.kind == kernels.KIND_NETWORK and w.seg_a.shape == (3, 3)
    tree = World.build(vessel_of({"kind": "tree"})).kernel_args()
    assert tree.kind == kernels.KIND_NETWORK and tree.seg_len.shape == (15,)
    # Straight and curved worlds keep the plain struct: no network arrays for numba to carry
    # through every inlined point test (see kernels.VESSEL_FAMILIES).
    straight = World.build(VesselSpec("straight", radius=5, length=30)).kernel_args()
    assert type(straight) is kernels.WorldArrays and straight.kind == kernels.KIND_STRAIGHT
    assert not hasattr(straight, "seg_a") and not hasattr(straight, "field_values")
    assert type(w) is kernels.NetworkWorldArrays
