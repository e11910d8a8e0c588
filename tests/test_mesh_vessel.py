"""Mesh vessels: reading, capping and orienting a surface file, and its clearance field.

The field is checked against an independent computation: a cylinder mesh of radius 10 a and
length 60 a against the straight vessel's analytic distance to its wall and ends (docs/method.md
§2), at 10⁴ random points near the surface, to the documented bound of 0.1 a.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from planner.config import mesh_file
from planner.config.mesh_file import read_vessel_mesh
from planner.errors import SceneError
from planner.geometry import clearance_field as cf
from planner.geometry.clearance_field import (OUTSIDE, build_clearance_field, empty_kernel_fields,
                                              load_or_build, trilinear)

ROOT = Path(__file__).resolve().parents[1]
RADIUS, LENGTH = 10.0, 60.0
BOUND = 0.1  # a: the documented error bound of the clearance near the 1 a decision


def cylinder(open_ends: bool, sections: int = 256) -> trimesh.Trimesh:
    """A cylinder mesh of radius 10, z from 0 to 60; ``open_ends`` drops its two end discs."""
    mesh = trimesh.creation.cylinder(radius=RADIUS, height=LENGTH, sections=sections)
    mesh.apply_translation([0.0, 0.0, LENGTH / 2])
    if open_ends:
        side = np.abs(mesh.face_normals[:, 2]) < 0.5
        mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[side], process=False)
    return mesh


def write(mesh: trimesh.Trimesh, path: Path) -> Path:
    mesh.export(path)
    return path


def straight_clearance(points: np.ndarray) -> np.ndarray:
    """Signed distance to the closed straight vessel (wall and end planes), positive inside."""
    r = np.hypot(points[:, 0], points[:, 1])
    radial = RADIUS - r
    axial = np.minimum(points[:, 2], LENGTH - points[:, 2])
    inside = (radial >= 0) & (axial >= 0)
    outside = np.hypot(np.minimum(radial, 0.0), np.minimum(axial, 0.0))
    return np.where(inside, np.minimum(radial, axial), -outside)


def near_surface_points(n: int, seed: int = 0) -> np.ndarray:
    """``n`` random points whose straight-vessel clearance lies in [-0.5, 3] a."""
    rng = np.random.default_rng(seed)
    out = []
    while sum(len(p) for p in out) < n:
        p = rng.uniform([-11, -11, -1], [11, 11, LENGTH + 1], (4 * n, 3))
        d = straight_clearance(p)
        out.append(p[(d >= -0.5) & (d <= 3.0)])
    return np.concatenate(out)[:n]


@pytest.fixture(autouse=True)
def _fresh_cache():
    mesh_file.clear_cache()
    yield
    mesh_file.clear_cache()


@pytest.fixture(scope="module")
def fields(tmp_path_factory):
    """The open (capped on import) and closed cylinders, read and with their fields."""
    folder = tmp_path_factory.mktemp("cylinders")
    out = {}
    for name, open_ends in (("open", True), ("closed", False)):
        vm = read_vessel_mesh(write(cylinder(open_ends), folder / f"{name}.stl"))
        out[name] = (vm, build_clearance_field(vm))
    return out


@pytest.mark.parametrize("name", ["open", "closed"])
def test_cylinder_field_matches_straight_vessel(fields, name):
    vm, field = fields[name]
    assert vm.mesh.is_watertight and vm.volume > 0
    points = near_surface_points(10_000)
    exact = straight_clearance(points)
    got = field.at(points)
    # The polygon of 256 sides sits inside the circle by its sagitta (7.5e-4 a).
    assert np.abs(got - exact).max() <= BOUND
    # The 1 a decision is never made unsafely, and rarely made conservatively.
    feasible = exact >= 1.0
    assert not (~feasible & (got >= 1.0 + 1e-3)).any()
    assert np.mean(feasible != (got >= 1.0)) < 0.01


@pytest.mark.parametrize("name", ["open", "closed"])
def test_a_two_level_field_keeps_the_bound(fields, name):
    # A coarse grid of 1.8 a (the coarsest allowed) refined by fine blocks of 0.3 a near the
    # wall: the field of an organ-sized surface, whose one grid would not fit.
    vm, one = fields[name]
    two = cf.refine(build_clearance_field(vm, cf.COARSE_MAX_SPACING), vm)
    assert two.two_level and two.fine_values.shape[1:] == (8, 8, 8)
    points = near_surface_points(10_000, seed=1)
    exact = straight_clearance(points)
    got = two.at(points)
    near = exact <= 1.5  # the bound is for the 1 a decision; farther, the coarse grid's value
    assert np.abs(got - exact)[near].max() <= BOUND
    assert (got[~near] >= 1.1).all()  # pushed out to the band at least: feasible stays so
    assert not ((exact < 1.0) & (got >= 1.0 + 1e-3)).any()
    # Deep inside, off the kept blocks: the coarse value, never below the reach.
    deep = np.array([[0.0, 0.0, 30.0], [3.0, 2.0, 20.0]])
    assert (two.at(deep) >= cf.FINE_REACH).all()
    assert two.at(np.array([[30.0, 0.0, 30.0]]))[0] < 0  # outside, off the blocks


def test_a_big_surface_gets_a_two_level_field_and_caches_it(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setattr(cf, "MAX_NODES", 20_000)  # so the small cylinder counts as big
    monkeypatch.setattr(cf, "COARSE_NODES", 4_000)
    vm = read_vessel_mesh(write(cylinder(True, sections=64), tmp_path / "big.stl"))
    built = load_or_build(vm)
    assert built.two_level and built.spacing > 1.0
    name = cf.cache_name(vm, built.spacing, True)
    assert (tmp_path / ".microbot-cache" / name).is_file() and name.endswith("-fine.npz")
    again = load_or_build(vm)
    np.testing.assert_array_equal(again.fine_values, built.fine_values)
    np.testing.assert_array_equal(again.fine_index, built.fine_index)
    points = near_surface_points(2_000, seed=2)
    np.testing.assert_array_equal(again.at(points), built.at(points))


def test_cylinder_far_values_are_close_upper_bounds(fields):
    _, field = fields["open"]
    rng = np.random.default_rng(1)
    points = rng.uniform([-9, -9, 3], [9, 9, LENGTH - 3], (5_000, 3))
    points = points[np.hypot(points[:, 0], points[:, 1]) < 7.0]
    err = field.at(points) - straight_clearance(points)
    assert err.max() <= 0.02  # interpolation of a concave function errs low; nodes are exact
    assert err.min() >= -0.2  # the medial kink on the axis and at the ends: on the safe side


def test_open_ends_are_capped_with_inward_normals(fields):
    vm, _ = fields["open"]
    assert len(vm.ends) == 2
    (c0, n0, r0), (c1, n1, r1) = vm.ends
    np.testing.assert_allclose(c0, [0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(c1, [0, 0, LENGTH], atol=1e-9)
    np.testing.assert_allclose(n0, [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(n1, [0, 0, -1], atol=1e-9)
    assert r0 == pytest.approx(RADIUS, rel=1e-6) and r1 == pytest.approx(RADIUS, rel=1e-6)
    assert fields["closed"][0].ends == ()
    assert vm.volume == pytest.approx(fields["closed"][0].volume, rel=1e-9)


def test_inside_out_mesh_is_turned_round(tmp_path, fields):
    mesh = cylinder(True)
    flipped = trimesh.Trimesh(mesh.vertices, mesh.faces[:, ::-1], process=False)
    vm = read_vessel_mesh(write(flipped, tmp_path / "inside-out.obj"))
    right, right_field = fields["open"]
    # OBJ keeps fewer digits than the STL the right way round was written to.
    assert vm.volume == pytest.approx(right.volume, rel=1e-6)
    np.testing.assert_allclose(vm.ends[0].normal, [0, 0, 1], atol=1e-9)
    # Far from the wall a faceted tube has many near-equal local minima: 1e-3 a apart.
    np.testing.assert_allclose(build_clearance_field(vm).values, right_field.values, atol=2e-3)


def test_inconsistent_winding_is_fixed(tmp_path):
    mesh = cylinder(False, sections=32)
    faces = mesh.faces.copy()
    faces[::7] = faces[::7, ::-1]
    vm = read_vessel_mesh(write(trimesh.Trimesh(mesh.vertices, faces, process=False),
                                tmp_path / "mixed.ply"))
    assert vm.volume == pytest.approx(mesh.volume, rel=1e-6)  # PLY keeps float32


def test_scale_multiplies_lengths(tmp_path):
    path = write(cylinder(True, sections=32), tmp_path / "c.stl")
    one, two = read_vessel_mesh(path), read_vessel_mesh(path, scale=2.0)
    assert two.volume == pytest.approx(8 * one.volume, rel=1e-9)
    assert two.ends[0].radius == pytest.approx(2 * one.ends[0].radius)
    assert cf.cache_name(one, 0.3) != cf.cache_name(two, 0.3)
    with pytest.raises(SceneError, match="vessel.scale"):
        read_vessel_mesh(path, scale=0.0)


def _error(path) -> str:
    with pytest.raises(SceneError) as info:
        read_vessel_mesh(path)
    message = str(info.value)
    assert message.startswith("vessel.file:"), message
    return message


def test_hole_that_capping_cannot_close(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    faces = sphere.faces
    # Two faces that share exactly one vertex: removing both leaves two holes touching there.
    v = faces[0, 0]
    ring = np.flatnonzero((faces == v).any(axis=1))
    other = next(f for f in ring if len(set(faces[f]) & set(faces[0])) == 1)
    keep = np.setdiff1d(np.arange(len(faces)), [0, other])
    touching = trimesh.Trimesh(sphere.vertices, faces[keep], process=False)
    assert "holes touch" in _error(write(touching, tmp_path / "touching.stl"))
    # A fin on an edge: that edge joins three faces.
    a, b = faces[0, 0], faces[0, 1]
    fin_vertices = np.vstack([sphere.vertices, [[30.0, 0.0, 0.0]]])
    fin = trimesh.Trimesh(fin_vertices, np.vstack([faces, [[a, b, len(sphere.vertices)]]]),
                          process=False)
    assert "not closed" in _error(write(fin, tmp_path / "fin.stl"))


def test_flat_mesh_has_no_volume(tmp_path):
    square = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]],
                             process=False)
    assert "no volume" in _error(write(square, tmp_path / "square.stl"))


def test_unreadable_files(tmp_path):
    assert "does not exist" in _error(tmp_path / "missing.stl")
    (tmp_path / "empty.stl").write_bytes(b"")
    assert "empty" in _error(tmp_path / "empty.stl")
    (tmp_path / "garbage.stl").write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 999,
                                                                                   dtype=np.uint8)))
    _error(tmp_path / "garbage.stl")
    (tmp_path / "words.obj").write_text("this is not a mesh\n")
    _error(tmp_path / "words.obj")
    (tmp_path / "folder.stl").mkdir()
    assert "not a file" in _error(tmp_path / "folder.stl")
    (tmp_path / "nosuffix").write_text("solid x\nendsolid x\n")
    assert "suffix" in _error(tmp_path / "nosuffix")


def test_reads_are_cached_in_process(tmp_path):
    path = write(cylinder(True, sections=32), tmp_path / "c.stl")
    first = read_vessel_mesh(path)
    assert read_vessel_mesh(str(path)) is first
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000_000))
    assert read_vessel_mesh(path) is not first


def test_field_cache_round_trip_and_corrupt_file(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    path = write(cylinder(True, sections=64), tmp_path / "vessel.stl")
    vm = read_vessel_mesh(path)
    t0 = time.perf_counter()
    built = load_or_build(vm, 0.5)
    t_build = time.perf_counter() - t0
    cached = tmp_path / ".microbot-cache" / cf.cache_name(vm, 0.5)
    assert cached.is_file() and cached.name.startswith(f"vessel-{vm.sha256[:16]}-h0.5")
    t0 = time.perf_counter()
    again = load_or_build(vm, 0.5)
    t_load = time.perf_counter() - t0
    np.testing.assert_array_equal(again.values, built.values)
    np.testing.assert_array_equal(again.lo, built.lo)
    assert t_load < max(0.5, t_build)
    # A truncated file, a file of garbage and a valid file for another mesh are all rebuilt.
    good = cached.read_bytes()
    for bad in (good[: len(good) // 2], b"not an npz", None):
        if bad is None:
            with open(cached, "wb") as fh:
                np.savez(fh, meta=np.array(["v0", "x", "1", "0.5", "1"]), lo=built.lo,
                         values=built.values + 1)
        else:
            cached.write_bytes(bad)
        field = load_or_build(vm, 0.5)
        np.testing.assert_array_equal(field.values, built.values)
        assert cf._read_cached(cached, cf._meta(vm, 0.5, field.band, 0.0), built.values.shape,
                               False) is not None  # rewritten valid


def test_field_cache_falls_back_to_user_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    folder = tmp_path / "mesh"
    folder.mkdir()
    (folder / ".microbot-cache").write_text("a file where the cache folder would go")
    vm = read_vessel_mesh(write(cylinder(True, sections=32), folder / "v.stl"))
    load_or_build(vm, 0.5)
    assert (tmp_path / "xdg" / "microbot" / cf.cache_name(vm, 0.5)).is_file()


def test_trilinear_outside_grid_and_empty_field(fields):
    _, field = fields["closed"]
    f = field.kernel_fields()
    args = (f["field_lo"], f["field_inv_h"], f["field_dims"], f["field_values"])
    assert trilinear(*args, 5.0, 0.0, 30.0) == pytest.approx(RADIUS - 5.0, abs=0.01)
    assert trilinear(*args, 0.0, 0.0, -50.0) == OUTSIDE
    assert trilinear(*args, np.nan, 0.0, 30.0) == OUTSIDE
    e = empty_kernel_fields()
    assert trilinear(e["field_lo"], e["field_inv_h"], e["field_dims"], e["field_values"],
                     0.0, 0.0, 0.0) == OUTSIDE


def test_bundled_bifurcation_mesh():
    vm = read_vessel_mesh(ROOT / "data" / "bifurcation.stl")
    assert (ROOT / "data" / "bifurcation.stl").stat().st_size < 1_000_000
    assert len(vm.ends) == 3  # trunk first, then the -x branch, then the +x branch
    np.testing.assert_allclose(vm.ends[0].center, [0, 0, 0], atol=1e-5)
    np.testing.assert_allclose(vm.ends[0].normal, [0, 0, 1], atol=1e-6)
    assert vm.ends[1].center[0] < 0 < vm.ends[2].center[0]
    for end in vm.ends[1:]:
        assert end.radius == pytest.approx(9.0, rel=1e-3)
        assert end.normal[2] < -0.9  # into the branch, back toward the junction
    # The trunk (radius 12, length 100) and the branches (radius 9, ~96.6 long) minus overlap.
    assert 88_000 < vm.volume < 96_000


def test_bifurcation_script_reproduces_the_bundled_file(tmp_path):
    pytest.importorskip("manifold3d")
    import subprocess
    import sys

    out = tmp_path / "b.stl"
    subprocess.run([sys.executable, str(ROOT / "scripts" / "make_bifurcation_mesh.py"),
                    "--out", str(out)], check=True, capture_output=True)
    assert out.read_bytes() == (ROOT / "data" / "bifurcation.stl").read_bytes()


def test_field_does_not_depend_on_thread_count(tmp_path):
    import numba

    vm = read_vessel_mesh(write(cylinder(True, sections=48), tmp_path / "c.stl"))
    previous = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = build_clearance_field(vm, 0.5)
    finally:
        numba.set_num_threads(previous)
    np.testing.assert_array_equal(build_clearance_field(vm, 0.5).values, one.values)


def test_a_world_on_a_two_level_field_tests_points_as_on_one_grid(tmp_path, monkeypatch):
    from planner.config import parse_scene
    from planner.geometry.kernels import FineMeshVesselParams, MeshVesselParams
    from planner.geometry.world import World

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    path = write(cylinder(True, sections=64), tmp_path / "tube.stl")
    spec = parse_scene({"vessel": {"kind": "mesh", "file": str(path)}}).vessel
    one = World.build(spec)
    assert isinstance(one.vessel.kernel_params(), MeshVesselParams)
    mesh_file.clear_cache()
    monkeypatch.setattr(cf, "MAX_NODES", 20_000)
    two = World.build(spec)
    assert isinstance(two.vessel.kernel_params(), FineMeshVesselParams)
    points = near_surface_points(5_000, seed=3)
    exact = straight_clearance(points)
    clear = np.abs(exact - 1.0) > 0.05  # away from the decision, both must agree exactly
    np.testing.assert_array_equal(one.feasible(points)[clear], two.feasible(points)[clear])


def test_a_box_too_big_for_any_coarse_grid_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(cf, "MAX_NODES", 20_000)
    monkeypatch.setattr(cf, "COARSE_NODES_LIMIT", 1_000)
    vm = read_vessel_mesh(write(cylinder(True, sections=32), tmp_path / "v.stl"))
    with pytest.raises(SceneError, match="vessel.file: the surface's box .* is too large"):
        load_or_build(vm)
