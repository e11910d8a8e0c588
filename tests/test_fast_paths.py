"""The shortcuts that make ``shortest-path`` start and finish fast give the answers of the plain
code they stand in for (issue 24: Fig. 4I end to end ≤ 1.5 s).

Each shortcut decides from a bound where it can and otherwise runs the same tests, so its
answers must be those of the full tests bit for bit: the cells placed, the lattice built and
every path downstream stay the same.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planner.config import VesselSpec, parse_scene
from planner.geometry import placement
from planner.geometry.vessel import Vessel
from planner.geometry.world import World
from planner.global_planner import sparse_grid
from planner.global_planner.lattice import lattice_box, part_boxes

DATA = Path(__file__).resolve().parents[1] / "data"
CURVED = VesselSpec("curved", length=300, k1=0.05, k2=0.02, r0=10, r1=15, r_avg=25)


def test_importing_the_package_registers_the_env_without_importing_gymnasium(tmp_path):
    code = ("import sys, microbot\n"
            "assert 'gymnasium' not in sys.modules\n"
            "import gymnasium as gym\n"
            "print('microbot/GoalNav-v0' in gym.registry)\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, text=True,
                          capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "True"


def test_a_classical_flight_never_imports_torch(tmp_path):
    """greedy and potential fly without torch (its import is ~1.5 s); the policy loads it."""
    scene = tmp_path / "short.yaml"
    scene.write_text("vessel: {kind: straight, radius: 12, length: 40}\n"
                     "rbc: {volume_fraction: 0.05, seed: 1}\n")
    code = ("import sys\n"
            "from microbot.main import main\n"
            f"sys.argv = ['microbot', 'plan', '--vessel', {str(scene)!r}, '--controller', "
            "sys.argv[1], '--local-detour', 'sensor', '--json']\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "sys.stderr.write(str('torch' in sys.modules))\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    for controller, loaded in (("greedy", "False"), ("potential", "False"), ("policy", "True")):
        done = subprocess.run([sys.executable, "-c", code, controller], cwd=tmp_path, env=env,
                              text=True, capture_output=True, timeout=300)
        assert done.returncode == 0, done.stderr
        assert '"reached": true' in done.stdout
        assert done.stderr.strip().endswith(loaded), (controller, done.stderr)


def test_curved_part_boxes_hold_the_lumen_and_less_than_its_box(rng):
    v = Vessel(CURVED)
    lo, hi = v.bounds()
    boxes = v.part_boxes()
    pts = rng.uniform(lo - 1, hi + 1, (400_000, 3))
    pts = pts[v.inside(pts)]
    within = np.zeros(len(pts), dtype=bool)
    for box in boxes:
        within |= np.all((pts >= box[0]) & (pts <= box[1]), axis=1)
    assert within.all()
    volume = np.prod(boxes[:, 1] - boxes[:, 0], axis=1).sum()
    assert volume < 0.75 * np.prod(hi - lo)


@pytest.mark.parametrize("scene", [
    {"vessel": {"kind": "curved", "length": 120}, "rbc": {"volume_fraction": 0.1, "seed": 3}},
    {"vessel": {"kind": "tree", "generations": 2}, "rbc": {"volume_fraction": 0.05}},
])
def test_the_lattice_test_inlined_and_called_agree(scene):
    world = World.from_scene(parse_scene(scene))
    lo, shape = lattice_box(world, 1.0)
    coords = sparse_grid.candidate_blocks(lo, 1.0, shape, part_boxes(world, lo, 1.0, shape,
                                                                     False))
    args = (world.kernel_args(), lo, 1.0, np.asarray(shape, dtype=np.int64), coords)
    inlined = sparse_grid._blocks_inlined(*args)
    assert inlined.any()
    assert np.array_equal(inlined, sparse_grid._blocks_called(*args))


@pytest.mark.parametrize("spec", [
    CURVED, VesselSpec("straight", radius=12, length=80),
    # the compiled test that stops at a row's first point outside (networks, meshes, volumes)
    parse_scene({"vessel": {"kind": "tree", "generations": 3, "root_radius": 20}}).vessel,
    parse_scene({"vessel": {"kind": "mesh", "file": "bifurcation.stl"}},
                base=DATA).vessel,
])
def test_surface_inside_is_the_full_test(spec, rng):
    v = Vessel(spec)
    lo, hi = v.bounds()
    c = rng.uniform(lo, hi, (3000, 3))
    c = c[v.inside(c)]
    n = placement.random_unit_vectors(rng, len(c))
    s = rng.uniform(1.0, 2.5, len(c))
    surf = placement.cell_surfaces(c, n, s)
    full = v.inside(surf).all(axis=1)
    assert 0 < full.sum() < len(full)  # both answers occur
    assert np.array_equal(placement._surface_inside(v, surf, c, s), full)


def test_overlaps_near_is_overlaps_any(rng):
    # Kept cells on a loose grid, candidates anywhere among them: touching, overlapping, apart.
    g = np.stack(np.meshgrid(*[np.arange(4) * 16.0] * 3, indexing="ij"), -1).reshape(-1, 3)
    axes = placement.random_unit_vectors(rng, len(g))
    scales = rng.uniform(1.0, 1.6, len(g))
    surfaces = list(placement.cell_surfaces(g, axes, scales))
    bound = placement.bounding_radius(scales, inflate=0.0)
    answers = []
    for _ in range(400):
        c = rng.uniform(-3, 51, 3)
        n = placement.random_unit_vectors(rng, 1)[0]
        s = float(rng.uniform(1.0, 1.6))
        mine = placement.cell_surfaces(c[None], n[None], np.array([s]))[0]
        d = np.linalg.norm(g - c, axis=1)
        near = np.nonzero(d < bound + placement.bounding_radius(s, 0.0) + placement.CELL_GAP)[0]
        if not near.size:
            continue
        want = placement.overlaps_any(mine, c, n, s, np.stack([surfaces[j] for j in near]),
                                      g[near], axes[near], scales[near])
        got = placement._overlaps_near(mine, c, n, s, surfaces, near, d[near], g, axes, scales)
        assert got == want
        answers.append(want)
    assert 0 < sum(answers) < len(answers)


def _reference_occupancy(look, occupied, local):
    """The image's occupancy at image-frame points (N, ..., 3), trilinear between voxel
    centres, voxels outside the image free: stage (a)'s definition, in numpy."""
    w = look.width
    g = local / look.pixel + (w - 1) // 2
    base = np.floor(g).astype(np.int64)
    frac = g - base
    rows = np.arange(len(occupied)).reshape((-1,) + (1,) * (local.ndim - 2))
    occ = np.zeros(local.shape[:-1])
    for corner in np.ndindex(2, 2, 2):
        ijk = base + np.array(corner)
        inside = np.all((ijk >= 0) & (ijk < w), axis=-1)
        flat = (ijk[..., 0] * w + ijk[..., 1]) * w + ijk[..., 2]
        weight = np.prod(np.where(np.array(corner, dtype=bool), frac, 1.0 - frac), axis=-1)
        occ += weight * (inside & occupied[rows, np.where(inside, flat, 0)])
    return occ


def _reference_seen(look, free, ends):
    """Look's segment test as numpy defines it (its occupancy at every sample point)."""
    pts = ends[:, :, None, :] * look.fractions[None, None, :, None]
    with np.errstate(invalid="ignore"):  # a NaN point cast to a voxel index
        return (_reference_occupancy(look, ~free, pts) <= 0.5).all(axis=-1)


def _reference_way(look, free):
    """The sparse-matrix Dijkstra the compiled one replaced: ways and predecessors (local)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    from planner.geometry.neighbours import neighbour_offsets

    w = look.width
    idx = np.arange(w ** 3).reshape(w, w, w)
    src, dst, length = [], [], []
    for (di, dj, dk), l in zip(neighbour_offsets(), look.neighbour_lengths):
        a = idx[max(0, -di):w - max(0, di), max(0, -dj):w - max(0, dj),
                max(0, -dk):w - max(0, dk)].ravel()
        b = idx[max(0, di):w + min(0, di), max(0, dj):w + min(0, dj),
                max(0, dk):w + min(0, dk)].ravel()
        src.append(a), dst.append(b), length.append(np.full(a.size, l))
    src, dst, length = map(np.concatenate, (src, dst, length))
    k, n = len(free), w ** 3
    keep = free[:, src] & free[:, dst]
    base = (np.arange(k) * n)[:, None]
    graph = csr_matrix((np.broadcast_to(length, keep.shape)[keep],
                        ((base + src)[keep], (base + dst)[keep])), shape=(k * n,) * 2)
    way, pred = dijkstra(graph, directed=True, indices=base[:, 0] + look.centre_voxel,
                         min_only=True, return_predecessors=True)[:2]
    pred = np.where(pred >= 0, pred - np.repeat(base[:, 0], n), pred)
    return way.reshape(k, n), pred.reshape(k, n)


def test_stage_a_kernels_are_the_numpy_and_sparse_definitions(rng):
    from planner.local.look import Look
    from planner.local.look_kernels import voxel_dijkstra

    look = Look(11, 2.5, detour=True)
    # Images of a few cells' worth of occupied voxels, some dense enough to seal the robot in.
    free = rng.random((400, 11 ** 3)) > rng.uniform(0.05, 0.5, (400, 1))
    free[:40, look.centre_voxel] = False  # the robot's own voxel occupied
    ends = rng.uniform(-14, 14, (400, 7, 3))
    ends[0, 0] = np.nan  # not seen, as numpy's comparison has it
    got = look.seen(free, ends)
    assert not got[0, 0]
    assert 0 < got.mean() < 1
    assert np.array_equal(got, _reference_seen(look, free, ends))
    way = np.empty(free.shape)
    pred = np.empty(free.shape, dtype=np.int64)
    voxel_dijkstra(free, look.centre_voxel, 11, look.neighbours, look.neighbour_lengths,
                   way, pred)
    want_way, want_pred = _reference_way(look, free)
    assert np.array_equal(way, want_way) and np.array_equal(pred, want_pred)


def test_stage_a_sub_goals_are_those_of_the_numpy_definitions(rng):
    from planner.local.look import Look

    look = Look(11, 2.5, detour=True)
    k = 300
    free = rng.random((k, 11 ** 3)) > rng.uniform(0.05, 0.45, (k, 1))
    goal = rng.uniform(-13, 13, (k, 3))
    way, pred = _reference_way(look, free)
    rest = np.linalg.norm(goal[:, None, :] - look.offsets[None], axis=-1)
    cost = np.where(look.boundary[None] | (rest < look.pixel), way + rest, np.inf)
    best = np.argmin(cost, axis=1)
    routes, node = [best], best
    for _ in range(11 ** 3):  # the lockstep walk the compiled one replaced
        prev = pred[np.arange(k), node]
        node = np.where(prev >= 0, prev, node)
        if np.all(prev < 0):
            break
        routes.append(node)
    route = np.stack(routes, axis=1)
    ends = look.offsets[route]
    seen = _reference_seen(look, free, ends)
    moved = route != look.centre_voxel
    first = np.where(moved.any(axis=1), moved.shape[1] - 1 - np.argmax(moved[:, ::-1], axis=1),
                     moved.shape[1] - 1)
    seen[np.arange(k), first] = True
    want = ends[np.arange(k), np.argmax(seen, axis=1)]
    got, stay = look.route_ends(free, goal)
    assert np.array_equal(got, want)
    assert np.array_equal(stay, (np.linalg.norm(want, axis=1) < 1e-9)
                          | ~np.isfinite(cost[np.arange(k), best]))
    assert 0 < stay.mean() < 0.5
