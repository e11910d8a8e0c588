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
