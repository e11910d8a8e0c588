"""Volume vessels (docs/method.md §2): segmentation masks read from NIfTI, NRRD, TIFF and .npy,
their lumen (the 0.5 iso-surface), centreline defaults and the readers' errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from planner.config import load_scene, parse_scene
from planner.config.volume_file import MAX_VOXELS, read_volume
from planner.errors import SceneError
from planner.geometry.vessel import Vessel

ROOT = Path(__file__).resolve().parents[1]
R, L = 12, 100


def cylinder_mask() -> np.ndarray:
    """Voxel centres within R of the axis, the axis through voxel (16, 16, ·), L slices along
    z (axes x, y, z)."""
    x = np.arange(-16, 17)
    X, Y, _ = np.meshgrid(x, x, np.arange(L), indexing="ij")
    return (X ** 2 + Y ** 2 <= R ** 2).astype(np.uint8)


def write(folder: Path, fmt: str, mask: np.ndarray, spacing=(1.0, 1.0, 1.0)) -> Path:
    if fmt == "npy":
        path = folder / "v.npy"
        np.save(path, mask)
    elif fmt == "nii.gz":
        import nibabel

        path = folder / "v.nii.gz"
        affine = np.diag(list(spacing) + [1.0])
        nibabel.save(nibabel.Nifti1Image(mask, affine), path)
    elif fmt == "nrrd":
        import nrrd

        path = folder / "v.nrrd"
        nrrd.write(str(path), mask, {"space": "left-posterior-superior",
                                     "space directions": np.diag(spacing),
                                     "space origin": np.zeros(3)})
    else:
        import tifffile

        path = folder / "v.tif"  # pages are z: (z, y, x)
        tifffile.imwrite(path, np.ascontiguousarray(mask.transpose(2, 1, 0)), imagej=True,
                         resolution=(1.0 / spacing[0], 1.0 / spacing[1]),
                         metadata={"spacing": spacing[2], "unit": "um"})
    return path


def volume_spec(path: Path, endpoints=None, **keys):
    vessel = {"kind": "volume", "file": str(path), **keys}
    if path.suffix == ".npy" and "spacing" not in keys:
        vessel["spacing"] = [1, 1, 1]
    ends = {} if endpoints is None else {"start": endpoints[0], "target": endpoints[1]}
    return parse_scene({"vessel": vessel, **ends})


@pytest.mark.parametrize("fmt", ["npy", "nii.gz", "nrrd", "tif"])
def test_a_voxelised_cylinder_has_the_straight_vessels_lumen(tmp_path, fmt):
    mask = cylinder_mask()
    scene = volume_spec(write(tmp_path, fmt, mask))
    lumen = read_volume(scene.vessel)
    # The iso-surface holds the mask's own voxels (-0.11 % here)...
    assert lumen.mesh.volume == pytest.approx(mask.sum(), rel=2e-3)
    # ...which, for voxel centres within R, are 2.5 % fewer than pi R^2 L (Gauss's circle
    # problem: 441 centres in a disc of area 452.4).
    assert lumen.mesh.volume == pytest.approx(math.pi * R * R * L, rel=0.03)
    # The lumen runs out of the image at both ends: two capped ends on the image box.
    assert sorted(round(float(e.center[2]), 6) for e in lumen.mesh.ends) == [-0.5, 99.5]
    assert scene.start == pytest.approx((16.0, 16.0, 0.75)) and \
        scene.target == pytest.approx((16.0, 16.0, 98.25))
    v = Vessel(scene.vessel)
    axis = np.column_stack([np.full(5, 16.0), np.full(5, 16.0), np.linspace(1, 98, 5)])
    assert v.inside(axis, 1.0).all()
    assert not v.inside(np.array([[16.0 + 12.6, 16.0, 50.0], [16.0, 16.0, -0.6]]), 0.0).any()


def test_the_route_equals_the_straight_vessels(cli, tmp_path):
    path = write(tmp_path, "nii.gz", cylinder_mask())
    scene = tmp_path / "v.yaml"
    scene.write_text(f"vessel: {{kind: volume, file: {path.name}}}\n")
    straight = tmp_path / "s.yaml"
    straight.write_text("vessel: {kind: straight, radius: 12, length: 100}\n")
    volume = cli("shortest-path", "--vessel", str(scene), "--json")
    assert volume.exit_code == 0, volume.output
    out = json.loads(volume.stdout)
    ref = cli("shortest-path", "--vessel", str(straight), "--start", "0,0,0.75",
              "--target", "0,0,98.25", "--json")
    assert ref.exit_code == 0, ref.output
    assert out["length"] == pytest.approx(json.loads(ref.stdout)["length"], rel=0.01)


@pytest.mark.parametrize("fmt", ["nii.gz", "nrrd", "tif"])
def test_each_axis_takes_its_own_voxel_size(tmp_path, fmt):
    # An asymmetric box of lumen (4 x 6 x 10 voxels, zeros round it) with voxels of
    # 0.5 x 1 x 2: each header's placement must land each axis where it belongs.
    mask = np.zeros((12, 14, 18), dtype=np.uint8)
    mask[4:8, 4:10, 4:14] = 1
    scene = volume_spec(write(tmp_path, fmt, mask, spacing=(0.5, 1.0, 2.0)),
                        ([3.0, 7.0, 17.0], [3.0, 7.0, 19.0]))
    lo, hi = read_volume(scene.vessel).mesh.bounds
    # The iso-surface passes half a voxel beyond the outermost lumen voxel centres.
    assert lo == pytest.approx([3.5 * 0.5, 3.5, 3.5 * 2.0]) and \
        hi == pytest.approx([7.5 * 0.5, 9.5, 13.5 * 2.0])


def test_a_tiff_without_imagej_metadata_has_unit_voxels(tmp_path):
    import tifffile

    mask = cylinder_mask()
    path = tmp_path / "plain.tif"  # 72 dpi: a print resolution, not a voxel size
    tifffile.imwrite(path, np.ascontiguousarray(mask.transpose(2, 1, 0)), resolution=(72, 72))
    lumen = read_volume(volume_spec(path).vessel)
    assert lumen.mesh.volume == pytest.approx(mask.sum(), rel=2e-3)


def test_header_spacing_scale_and_the_spacing_key(tmp_path):
    mask = cylinder_mask()
    path = write(tmp_path, "nii.gz", mask, spacing=(0.5, 0.5, 2.0))
    lumen = read_volume(volume_spec(path, scale=2.0).vessel)  # voxels of 1 x 1 x 4 a
    assert lumen.mesh.volume == pytest.approx(4 * mask.sum(), rel=2e-3)
    lumen = read_volume(volume_spec(path, spacing=[1, 1, 1], scale=3.0).vessel)
    assert lumen.mesh.volume == pytest.approx(27 * mask.sum(), rel=2e-3)


def test_label_threshold_and_component(tmp_path):
    image = np.zeros((40, 20, 20), dtype=np.int16)
    image[2:12, 5:15, 5:15] = 1  # 1000 voxels
    image[20:38, 5:15, 5:15] = 2  # 1800 voxels
    path = tmp_path / "labels.npy"
    np.save(path, image)
    voxels = {}
    blobs = ([7, 10, 10], [29, 10, 10])  # closed blobs have no centreline defaults: give them
    for keys in ({}, {"label": 1}, {"label": 2}, {"threshold": 1.5}, {"component": 2},
                 {"component": "all"}):
        voxels[json.dumps(keys)] = read_volume(volume_spec(path, blobs, **keys).vessel).voxels
    assert voxels == {"{}": 1800, '{"label": 1}': 1000, '{"label": 2}': 1800,
                      '{"threshold": 1.5}': 1800, '{"component": 2}': 1000,
                      '{"component": "all"}': 2800}
    with pytest.raises(SceneError, match="vessel.component: the mask has 2 26-connected"):
        volume_spec(path, blobs, component=3)
    ranked = volume_spec(path, blobs, component=2)
    assert parse_scene(ranked.as_yaml()) == ranked  # a rank reads back as it was written
    with pytest.raises(SceneError, match=r"vessel.smooth: must lie in 0..10 voxels"):
        volume_spec(path, blobs, smooth=50)
    with pytest.raises(SceneError, match="vessel.threshold: give label"):
        volume_spec(path, blobs, label=1, threshold=1)


def test_smoothing_keeps_the_lumen_and_rounds_it(tmp_path):
    path = write(tmp_path, "npy", cylinder_mask())
    plain = read_volume(volume_spec(path).vessel).mesh
    smooth = read_volume(volume_spec(path, smooth=1.0).vessel).mesh
    assert smooth.volume == pytest.approx(plain.volume, rel=0.02)
    assert len(smooth.faces) != len(plain.faces)


def test_a_closed_volume_defaults_to_its_centreline_ends(tmp_path):
    mask = np.pad(cylinder_mask(), ((4, 4), (4, 4), (4, 4)))  # zeros all round: closed ends
    scene = volume_spec(write(tmp_path, "npy", mask))
    lumen = read_volume(scene.vessel)
    assert lumen.mesh.ends == ()
    v = Vessel(scene.vessel)
    start, target = np.array(scene.start), np.array(scene.target)
    assert v.inside(np.stack([start, target]), 1.0).all()
    assert abs(target[2] - start[2]) > 60  # the skeleton's two ends, near either rounded end
    assert np.allclose(start[:2], 20.0, atol=1.5) and np.allclose(target[:2], 20.0, atol=1.5)


def test_cut_ends_that_no_lumen_joins_are_refused_as_defaults(tmp_path):
    tube = cylinder_mask()[:, :, :40]
    mask = np.zeros((33, 80, 40), dtype=np.uint8)  # two tubes, each leaving one side of the box
    mask[:, :33, :36] = tube[:, :, :36]
    mask[:, 47:, 4:] = tube[:, :, 4:]
    path = tmp_path / "apart.npy"
    np.save(path, mask)
    with pytest.raises(SceneError, match="no two of the vessel's cut ends are joined"):
        volume_spec(path, component="all")


def test_the_bundled_volume_is_the_bifurcation():
    scene = load_scene("bifurcation-volume")
    lumen = read_volume(scene.vessel)
    assert len(lumen.mesh.ends) == 3
    assert lumen.mesh.volume == pytest.approx(lumen.voxels, rel=2e-3)
    assert scene.start == pytest.approx((0.0, 0.0, 1.25), abs=1e-5)  # the trunk, the widest
    network = Vessel(load_scene("bifurcation").vessel)
    pts = np.array([[0, 0, 75], [20, 0, 215], [-20, 0, 215], [0, 0, 150]], dtype=float)
    assert network.inside(pts, 1.0).all() and Vessel(scene.vessel).inside(pts, 1.0).all()


def _nifti_bytes(mask) -> bytes:
    import io

    import nibabel

    img = nibabel.Nifti1Image(mask, np.eye(4))
    buf = io.BytesIO()
    file_map = nibabel.Nifti1Image.make_file_map({"image": buf, "header": buf})
    img.to_file_map(file_map)
    return buf.getvalue()


BAD_VOLUMES = {
    "flat.npy": (lambda p: np.save(p, np.ones((20, 20), np.uint8)), "is not a 3-D image"),
    "empty.npy": (lambda p: np.save(p, np.zeros((8, 8, 8), np.uint8)), "the mask is empty"),
    "huge.npy": (lambda p: p.write_bytes(_huge_npy_header()), "crop or downsample"),
    "corrupt.nii": (lambda p: p.write_bytes(b"\x00" * 100 + b"garbage" * 50), "cannot be read"),
    "cut.nii": (lambda p: p.write_bytes(_nifti_bytes(np.ones((30, 30, 30), np.uint8))[:5000]),
                "cannot be read as nii"),
    "text.nrrd": (lambda p: p.write_text("NRRD0004\ntype: what\n\n"), "cannot be read as nrrd"),
    "strings.npy": (lambda p: np.save(p, np.full((4, 4, 4), "x")), "a mask holds numbers"),
    "notiff.tif": (lambda p: p.write_bytes(b"II*\x00garbage"), "cannot be read as tif"),
    "bad.mha": (lambda p: p.write_text("x"), "is not a volume this reader knows"),
}


def _huge_npy_header() -> bytes:
    import io

    buf = io.BytesIO()
    side = int(round(MAX_VOXELS ** (1 / 3))) + 2
    np.lib.format.write_array_header_1_0(buf, {"descr": "|u1", "fortran_order": False,
                                               "shape": (side, side, side)})
    return buf.getvalue() + b"\x00" * 64  # and nowhere near that many voxels


@pytest.mark.parametrize("name", sorted(BAD_VOLUMES))
def test_bad_volumes_are_clear_errors(tmp_path, name):
    make, expected = BAD_VOLUMES[name]
    path = tmp_path / name
    make(path)
    with pytest.raises(SceneError) as info:
        volume_spec(path, ([1, 1, 1], [2, 2, 2]), spacing=[1, 1, 1])
    assert expected in str(info.value) and "vessel." in str(info.value)


def test_npy_needs_spacing(tmp_path):
    path = write(tmp_path, "npy", cylinder_mask())
    with pytest.raises(SceneError, match="vessel.spacing: a .npy volume needs spacing"):
        parse_scene({"vessel": {"kind": "volume", "file": str(path)}})


def test_a_bad_volume_exits_2_and_writes_nothing(cli, tmp_path):
    path = tmp_path / "empty.npy"
    np.save(path, np.zeros((8, 8, 8), np.uint8))
    scene = tmp_path / "v.yaml"
    scene.write_text("vessel: {kind: volume, file: empty.npy, spacing: [1, 1, 1]}\n")
    out = tmp_path / "out"
    res = cli("plan", "--vessel", str(scene), "--out", str(out))
    assert res.exit_code == 2
    assert "the mask is empty" in res.stderr and "Traceback" not in res.output
    assert not out.exists()


def test_a_closed_mesh_takes_its_endpoints_from_the_command_line(cli, tmp_path):
    import trimesh

    tube = trimesh.creation.cylinder(radius=10.0, height=80.0, sections=48)
    tube.apply_translation([0.0, 0.0, 40.0])
    tube.export(tmp_path / "tube.stl")
    scene = tmp_path / "tube.yaml"
    scene.write_text("vessel: {kind: mesh, file: tube.stl}\n")
    res = cli("shortest-path", "--vessel", str(scene), "--start", "0,0,2", "--target",
              "3,-2,78", "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["target"] == [3.0, -2.0, 78.0]
    for command in ("shortest-path", "scene"):  # no endpoints at all: the centreline's ends
        res = cli(command, "--vessel", str(scene), "--json")
        assert res.exit_code == 0, res.output
        out = json.loads(res.stdout)
        assert abs(out["target"][2] - out["start"][2]) > 50


def test_poiseuille_flow_in_a_voxelised_cylinder_is_the_parabola(tmp_path):
    from planner.geometry.world import World
    from planner.sim.dynamics import Simulator

    path = write(tmp_path, "npy", cylinder_mask())
    scene = parse_scene({"vessel": {"kind": "volume", "file": str(path), "spacing": [1, 1, 1]},
                         "flow": {"kind": "poiseuille", "max_speed": 40}})
    sim = Simulator(World.from_scene(scene), scene.robot, scene.flow)
    radius = 11.84  # the iso-surface's (the mask's area is π 11.84²)
    for z in (3.0, 50.0, 97.0):
        rho = np.array([0.0, 3.0, 6.0, 9.0])
        pts = np.column_stack([16 + rho, np.full(4, 16.0), np.full(4, z)])
        u = sim.flow_velocity(pts)
        assert np.abs(u[:, :2]).max() < 1e-6
        np.testing.assert_allclose(u[:, 2], 40 * (1 - (rho / radius) ** 2), atol=1.5)
    assert np.abs(sim.flow_velocity(np.array([[40.0, 40.0, 50.0]]))).max() == 0.0  # outside


def test_poiseuille_flux_is_conserved_through_the_bifurcation():
    from planner.geometry.world import World
    from planner.sim.dynamics import Simulator

    scene = parse_scene({**load_scene("bifurcation-volume").as_yaml(),
                         "flow": {"kind": "poiseuille", "max_speed": 40},
                         "rbc": {"volume_fraction": 0.0}})
    sim = Simulator(World.from_scene(scene), scene.robot, scene.flow)
    step = 0.5
    x, y = np.meshgrid(np.arange(-60, 60, step), np.arange(-22, 22, step), indexing="ij")
    flux = []
    for z in (50.0, 120.0, 220.0, 260.0):  # the trunk, then both branches
        pts = np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], axis=1)
        flux.append(sim.flow_velocity(pts)[:, 2].sum() * step * step)
    assert max(flux) / min(flux) < 1.03
    trunk = sim.flow_velocity(np.array([[0.0, 0.0, 50.0], [30.0, 0.0, 240.0]]))
    assert trunk[0, 2] == pytest.approx(40.0, rel=0.02)
    # Each branch takes half the flux through 16² against the trunk's 20²: 40 · 400 / 512.
    assert np.linalg.norm(trunk[1]) == pytest.approx(31.25, rel=0.05)


def test_a_mesh_still_refuses_poiseuille_flow():
    with pytest.raises(SceneError, match="flow.kind: a poiseuille flow needs a vessel axis"):
        parse_scene({"vessel": {"kind": "mesh", "file": str(ROOT / "data" / "bifurcation.stl")},
                     "flow": {"kind": "poiseuille", "max_speed": 20}})


def test_simulate_rides_a_volumes_poiseuille_flow(cli, tmp_path):
    path = write(tmp_path, "npy", cylinder_mask())
    scene = tmp_path / "flow.yaml"
    scene.write_text(f"vessel: {{kind: volume, file: {path.name}, spacing: [1, 1, 1]}}\n"
                     "flow: {kind: poiseuille, max_speed: 40}\n"
                     "robot: {v_sp: 0, noise: false}\n")
    out = tmp_path / "sim.csv"
    res = cli("simulate", "--vessel", str(scene), "--steps", "5", "--start", "16,16,30",
              "--out", str(out), "--json")
    assert res.exit_code == 0, res.output
    z = np.loadtxt(out, delimiter=",", skiprows=1, usecols=5)
    # A passive particle on the axis drifts at the centreline speed: 40 a/τ × 0.02 τ a step.
    assert z[-1] - z[0] == pytest.approx(5 * 0.02 * 40.0, rel=0.02)


def test_edge_fluxes_split_by_conductance_and_ignore_the_disconnected():
    from planner.sim.volume_flow import edge_fluxes

    # A trunk 0-1 splitting at 1 into a branch to 2 (radius 2) and one to 3 (radius 1), both
    # of length 1; node 4-5 a separate piece with an outlet of its own.
    points = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 1], [-1, 0, 1], [5, 5, 5], [5, 5, 6.0]])
    radius = np.array([2.0, 2.0, 2.0, 1.0, 1.0, 1.0])
    edges = np.array([[0, 1], [1, 2], [1, 3], [4, 5]])
    flux = edge_fluxes(points, radius, edges, inlet=0, outlets=np.array([2, 3, 5]))
    # conductances r̄⁴/L: to 2: 16, to 3: 1.5⁴ = 5.0625 — the split is in that ratio
    assert flux[0] == pytest.approx(1.0) and flux[1] + flux[2] == pytest.approx(1.0)
    assert flux[1] / flux[2] == pytest.approx(16 / 1.5 ** 4)
    assert flux[3] == 0.0
    with pytest.raises(SceneError, match="no outlet joined to its inlet"):
        edge_fluxes(points, radius, edges, inlet=0, outlets=np.array([5]))
