"""Fuzzing scene files and CLI arguments: every generated case ends in success or a clean
exit 2 — never a traceback, never another exit code.

The default run uses the fast profile; the long one is run by hand:

    HYPOTHESIS_PROFILE=long FUZZ_CLI_EXAMPLES=400 FUZZ_MOVING_EXAMPLES=300 \
        .venv/bin/pytest tests/test_fuzz.py -q
"""

from __future__ import annotations

import json
import os

import numpy as np
import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from microbot.main import app
from planner.config import SceneSpec, parse_scene
from planner.errors import SceneError

# The default profile keeps no example database (conftest.py puts Hypothesis's other files
# under pytest's temporary folder); the long profile, run by hand, keeps one.
settings.register_profile("fast", max_examples=150, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("long", max_examples=4000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fast"))

runner = CliRunner()

junk = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
    st.lists(st.integers(-5, 5), max_size=4),
)
number = st.one_of(st.integers(-100, 1000), st.floats(-100, 1000), junk)
vec = st.one_of(st.lists(st.floats(-100, 600, allow_nan=False), min_size=3, max_size=3),
                junk)

# Listed cells (docs/method.md §2 "Explicit cells"): records near-valid or broken, inline or in
# a file that exists, is missing, is corrupt or wraps them as `scene --json` prints them.
cell_record = st.fixed_dictionaries(
    {}, optional={"center": vec, "axis": st.one_of(vec, st.just([0, 0, 0])),
                  "scale": st.one_of(st.floats(-1, 3), junk), "colour": junk})
cell_list = st.one_of(st.lists(cell_record, max_size=4), junk)
CELL_FILES = {
    "cells.json": json.dumps([{"center": [0, 0, 10], "axis": [0, 0, 1], "scale": 1.5}]),
    "wrapped.json": json.dumps({"kind": "free", "rbcs": [
        {"center": [0, 0, 10], "axis": [1, 0, 0], "scale": 2.0},
        {"center": [1, 0, 10], "axis": [0, 0, 2], "scale": 1.5}]}),
    "corrupt.json": "[{\"center\": [0, 0",
    "bad-record.json": json.dumps([{"center": [0, 0, 10], "axis": [0, 0, 0], "scale": 1}]),
    "not-a-list.json": json.dumps({"cells": 3}),
}
cell_file = st.one_of(st.sampled_from(sorted(CELL_FILES) + ["missing.json", "."]), junk)
# Moving cells (docs/method.md §2): rbc.motion with its kinds, diffusion of either sign, junk.
motion = st.one_of(st.fixed_dictionaries({}, optional={
    "kind": st.one_of(st.sampled_from(["static", "flow", "brownian"]), junk),
    "d_t": st.one_of(st.floats(-1, 5), junk), "d_r": st.one_of(st.floats(-1, 5), junk),
    "speed": junk}), junk)


def write_cell_files(folder) -> None:
    """The cell files, and the mesh files the vessel strategies name."""
    for name, text in CELL_FILES.items():
        (folder / name).write_text(text)
    import trimesh

    for name, text in MESH_FILES.items():
        if text == "tube":  # closed
            trimesh.creation.cylinder(radius=6.0, height=30.0, sections=24).export(folder / name)
        elif text == "open":  # a tube with both ends open: capping closes it
            tube = trimesh.creation.cylinder(radius=6.0, height=30.0, sections=24)
            keep = np.abs(tube.face_normals[:, 2]) < 0.5
            trimesh.Trimesh(tube.vertices, tube.faces[keep]).export(folder / name)
        else:
            (folder / name).write_text(text)
    write_image_files(folder)


# Volumes and centreline files (docs/method.md §2): good ones, and each way a reader can fail.
CENTRELINE_FILES = {
    "tree.swc": "1 0 0 0 0 8 -1\n2 0 0 0 30 8 1\n3 0 12 0 55 6 2\n4 0 -12 0 55 6 2\n",
    "nan.swc": "1 0 0 0 0 8 -1\n2 0 0 0 30 nan 1\n",
    "orphan.swc": "1 0 0 0 0 8 -1\n2 0 0 0 30 8 5\n",
    "tube.tre": "ObjectType = Tube\nID = 0\nNPoints = 2\nPoints =\n0 0 0 8\n0 0 40 8\n",
    "orphan.tre": "ObjectType = Tube\nID = 0\nNPoints = 2\nPoints =\n0 0 0 8\n0 0 40 8\n"
                  "ObjectType = Tube\nID = 1\nParentID = 4\nNPoints = 2\nPoints =\n"
                  "0 0 40 5\n20 0 60 5\n",
    "short.tre": "ObjectType = Tube\nNPoints = 9\nPoints =\n0 0 0 8\n",
    "broken.vtp": "<VTKFile type='PolyData'><PolyData><Piece",
    "garbage.vtk": "# vtk DataFile Version 4.2\nx\nASCII\nDATASET POLYDATA\nPOINTS 2 flo",
}


def write_image_files(folder) -> None:
    """Volume files, good and bad, and the centreline files."""
    for name, text in CENTRELINE_FILES.items():
        (folder / name).write_text(text)
    x = np.arange(-9, 10)
    X, Y, _ = np.meshgrid(x, x, np.arange(40), indexing="ij")
    tube = (X ** 2 + Y ** 2 <= 64).astype(np.uint8)
    np.save(folder / "tube.npy", tube)
    np.save(folder / "flat.npy", tube[:, :, 0])
    np.save(folder / "empty.npy", np.zeros_like(tube))
    np.save(folder / "nan.npy", np.where(tube > 0, np.nan, 0.0))
    (folder / "cut.npy").write_bytes((folder / "tube.npy").read_bytes()[:2000])
    import io

    import nibabel

    buf = io.BytesIO()
    image = nibabel.Nifti1Image(tube, np.eye(4))
    image.to_file_map(nibabel.Nifti1Image.make_file_map({"image": buf, "header": buf}))
    (folder / "tube.nii").write_bytes(buf.getvalue())
    (folder / "cut.nii").write_bytes(buf.getvalue()[:4000])  # header promises more voxels
    (folder / "corrupt.nii").write_bytes(b"\x01" * 348 + buf.getvalue()[348:1000])
    huge = io.BytesIO()
    np.lib.format.write_array_header_1_0(huge, {"descr": "|u1", "fortran_order": False,
                                                "shape": (600, 600, 600)})
    (folder / "huge.npy").write_bytes(huge.getvalue())


IMAGE_FILES = ("tube.npy", "flat.npy", "empty.npy", "nan.npy", "cut.npy", "tube.nii", "cut.nii",
               "corrupt.nii", "huge.npy", "missing.nii.gz")
image_file = st.one_of(st.sampled_from(IMAGE_FILES + tuple(CENTRELINE_FILES)), junk)


# Networks, trees, meshes and volumes (docs/method.md §2): node and edge lists near-valid or
# broken, tree parameters in and out of range, mesh, volume and centreline files good, open,
# empty, truncated, garbage or missing.
node = st.one_of(st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-50, 300),
                           st.floats(-2, 30)).map(list), junk)
edge = st.one_of(st.tuples(st.integers(-1, 4), st.integers(-1, 4)).map(list),
                 st.tuples(st.integers(0, 3), st.integers(0, 3), st.floats(-1, 25),
                           st.floats(-1, 25)).map(list), junk)
MESH_FILES = {
    "tube.stl": "tube", "open.stl": "open", "empty.stl": "", "garbage.stl": "solid x\nfoo bar",
    "notes.txt": "not a mesh",
}
mesh_file = st.one_of(st.sampled_from(sorted(MESH_FILES) + ["missing.stl", "."]), junk)
vessel = st.fixed_dictionaries(
    {"kind": st.one_of(st.sampled_from(["free", "straight", "curved", "network", "tree",
                                        "mesh", "volume"]), junk)},
    optional={**{k: number for k in ("radius", "length", "k1", "k2", "r0", "r1", "r_avg",
                                     "radus", "width", "root_radius", "root_length",
                                     "length_ratio", "angle", "scale")},
              "generations": st.one_of(st.integers(-2, 12), junk),
              "seed": st.one_of(st.integers(-2, 5), junk),
              "nodes": st.one_of(st.lists(node, max_size=5), junk),
              "edges": st.one_of(st.lists(edge, max_size=5), junk),
              "file": st.one_of(mesh_file, image_file),
              "label": number, "threshold": number, "smooth": number,
              "spacing": st.one_of(st.lists(st.floats(-1, 3), min_size=3, max_size=3), junk),
              "component": st.one_of(st.sampled_from(["largest", "all", 1, 2]), junk)},
)
scene_dict = st.fixed_dictionaries(
    {"vessel": st.one_of(vessel, junk)},
    optional={
        "rbc": st.one_of(st.fixed_dictionaries({}, optional={
            "volume_fraction": st.one_of(st.floats(-0.5, 1.5), junk),
            "scale": st.one_of(st.lists(st.floats(0, 3), min_size=2, max_size=2), junk),
            "seed": number, "colour": junk, "cells": cell_list, "file": cell_file,
            "motion": motion}), junk),
        "flow": st.one_of(st.fixed_dictionaries({}, optional={
            "kind": st.one_of(st.sampled_from(["none", "uniform", "poiseuille"]), junk),
            "velocity": vec, "max_speed": number}), junk),
        "robot": st.one_of(st.fixed_dictionaries({}, optional={
            k: number for k in ("v_sp", "r_vw", "d_t", "d_r", "control_dt", "substeps",
                                "noise", "speed")}), junk),
        "start": vec, "target": vec, "extra": junk,
    },
)


@given(data=scene_dict)
def test_parse_scene_accepts_or_names_the_key(tmp_path_factory, data):
    folder = tmp_path_factory.getbasetemp() / "fuzz-cells"
    if not folder.exists():
        folder.mkdir()
        write_cell_files(folder)
    try:
        spec = parse_scene(data, source="fuzz.yaml", base=folder)
    except SceneError as exc:
        event("rejected")
        message = str(exc)
        assert message.startswith("fuzz.yaml: ") and "\n" not in message
        return
    event("accepted" + (" with listed cells" if spec.rbc.cells else ""))
    assert isinstance(spec, SceneSpec)
    assert spec.robot.substeps > 0 and spec.robot.control_dt > 0 and spec.robot.r_vw > 0
    for cell in spec.rbc.cells or ():
        assert cell.scale > 0 and abs(sum(v * v for v in cell.axis) - 1) < 1e-9
    assert spec.rbc.cells is None or spec.rbc.volume_fraction == 0


def mostly(valid, invalid):
    """Valid values three times in four: the success paths need exercising too."""
    return st.one_of(valid, valid, valid, invalid)


small_vessel = st.one_of(
    st.fixed_dictionaries({
        "kind": st.sampled_from(["straight", "curved", "free"]),
    }, optional={
        "radius": mostly(st.floats(8, 16), st.one_of(st.floats(-5, 8), junk)),
        "length": mostly(st.floats(20, 60), st.one_of(st.floats(-5, 20), junk)),
        "r_avg": st.floats(0, 14), "r0": st.floats(-2, 8), "r1": st.floats(0, 10),
    }),
    # A small bifurcation (one node may move, one radius may break) and small trees.
    st.fixed_dictionaries({
        "kind": st.just("network"),
        "nodes": st.tuples(st.floats(-3, 3), st.floats(-12, 12), st.floats(-2, 12)).map(
            lambda d: [[0, 0, 0, 8], [0, 0, 30 + d[2], 8], [d[1], 0, 55, 6], [-12, 0, 55, d[0]]]),
        "edges": st.just([[0, 1], [1, 2], [1, 3]]),
    }),
    st.fixed_dictionaries({"kind": st.just("tree")}, optional={
        "generations": st.integers(-1, 2), "root_radius": mostly(st.floats(6, 12), st.floats(-2, 6)),
        "root_length": st.floats(10, 40), "seed": st.integers(0, 3)}),
    st.fixed_dictionaries({"kind": st.just("mesh"),
                           "file": mostly(st.just("open.stl"), mesh_file)},
                          optional={"scale": mostly(st.floats(0.5, 1.5), st.floats(-1, 0.5))}),
    st.fixed_dictionaries({"kind": st.just("volume"),
                           "file": mostly(st.sampled_from(["tube.npy", "tube.nii"]), image_file),
                           "spacing": mostly(st.just([1, 1, 1]), junk)},
                          optional={"smooth": mostly(st.floats(0, 1.5), junk),
                                    "threshold": st.floats(-1, 2)}),
    st.fixed_dictionaries({"kind": st.just("network"),
                           "file": mostly(st.sampled_from(["tree.swc", "tube.tre"]),
                                          image_file)},
                          optional={"scale": mostly(st.floats(0.5, 1.5), st.floats(-1, 0.5))}),
)
small_cell = st.fixed_dictionaries({
    "center": mostly(st.tuples(st.floats(-6, 6), st.floats(-6, 6), st.floats(0, 60)).map(list),
                     st.lists(st.floats(-40, 100), min_size=3, max_size=3)),
    "axis": mostly(st.lists(st.floats(-1, 1), min_size=3, max_size=3), st.just([0, 0, 0])),
    "scale": mostly(st.floats(0.5, 2.5), st.floats(-1, 0)),
})
small_motion = mostly(st.fixed_dictionaries(
    {"kind": st.sampled_from(["static", "flow", "brownian"])},
    optional={"d_t": mostly(st.floats(0, 2), st.floats(-1, 0)), "d_r": st.floats(0, 2)}),
    motion)
small_rbc = st.one_of(
    st.fixed_dictionaries({"volume_fraction": mostly(st.floats(0, 0.12), junk)},
                          optional={"seed": st.integers(0, 5), "motion": small_motion}),
    st.fixed_dictionaries({"cells": st.lists(small_cell, max_size=3)},
                          optional={"motion": small_motion}),
    st.fixed_dictionaries({"file": cell_file}, optional={"motion": small_motion}),
)
small_scene = st.fixed_dictionaries({"vessel": small_vessel}, optional={
    "rbc": small_rbc,
    "robot": st.fixed_dictionaries({}, optional={"v_sp": mostly(st.floats(0, 200),
                                                                st.floats(-10, 0)),
                                                 "substeps": mostly(st.integers(1, 50),
                                                                    st.integers(-2, 0)),
                                                 "noise": mostly(st.booleans(), junk)}),
})
coordinate = mostly(
    st.lists(st.floats(-3, 3), min_size=2, max_size=2).map(
        lambda v: f"{v[0]},{v[1]},{10.0}"),
    st.one_of(
        st.lists(st.one_of(st.floats(-60, 60), st.sampled_from([float("nan"), float("inf")])),
                 min_size=3, max_size=3).map(lambda v: ",".join(str(x) for x in v)),
        st.text(alphabet="0123456789,.-eanif ", max_size=12)),
)


@settings(max_examples=int(os.environ.get("FUZZ_CLI_EXAMPLES", "40")))
@given(small_scene, st.integers(-3, 6), coordinate, st.sampled_from(["scene", "simulate"]))
def test_cli_succeeds_or_exits_2(tmp_path_factory, data, steps, start, command):
    # tmp_path_factory, not tmp_path: one folder per example, all under pytest's base temp.
    folder = tmp_path_factory.mktemp("fuzz")
    write_cell_files(folder)
    path = folder / "scene.yaml"
    path.write_text(yaml.safe_dump(data))
    args = [command, "--vessel", str(path), "--json"]
    if command == "simulate":
        args += ["--steps", str(steps), "--start", start]
    res = runner.invoke(app, args)
    assert res.exit_code in (0, 2), (args, data, res.output, res.exception)
    listed = isinstance(data.get("rbc"), dict) and set(data["rbc"]) & {"cells", "file"}
    event(f"{command} {data['vessel']['kind']}: exit {res.exit_code}"
          + (" (listed cells)" if listed else ""))
    assert "Traceback" not in res.stderr
    if res.exit_code == 2:
        assert res.stdout == "" and len(res.stderr.strip().splitlines()) == 1


# The robot among moving cells (docs/method.md §2): `simulate` with a motion always drawn, in
# the straight, curved and free vessels by default; the long profile adds networks, trees and
# meshes (each its own compiled step, ~30 s to build cold, so not in the default run).
LONG = os.environ.get("HYPOTHESIS_PROFILE") == "long"
axis_vessel = st.one_of(
    # Big enough that a fraction of 2-8 % is a few dozen cells (placement lands within its
    # ±0.5 points), small enough to place in well under a second.
    st.fixed_dictionaries({"kind": st.just("straight"), "radius": st.floats(14, 16),
                           "length": st.floats(140, 180)}),
    st.fixed_dictionaries({"kind": st.just("curved"), "length": st.floats(80, 120)}))
moving_vessel = st.one_of(axis_vessel, small_vessel) if LONG else axis_vessel
moving_motion = mostly(st.fixed_dictionaries(
    {"kind": st.sampled_from(["flow", "brownian"])},
    optional={"d_t": st.floats(0, 2), "d_r": st.floats(0, 2)}), small_motion)
moving_rbc = st.one_of(
    st.fixed_dictionaries({"volume_fraction": mostly(st.floats(0.02, 0.08), junk),
                           "motion": moving_motion}, optional={"seed": st.integers(0, 5)}),
    st.fixed_dictionaries({"cells": st.lists(small_cell, min_size=1, max_size=4),
                           "motion": moving_motion}),
)
moving_flow = mostly(st.one_of(
    st.fixed_dictionaries({"kind": st.just("poiseuille"), "max_speed": st.floats(-60, 60)}),
    st.fixed_dictionaries({"kind": st.just("uniform"),
                           "velocity": st.lists(st.floats(-40, 40), min_size=3, max_size=3)})),
    st.fixed_dictionaries({"kind": st.just("none")}, optional={"max_speed": junk}))
moving_scene = st.fixed_dictionaries({"vessel": moving_vessel, "rbc": moving_rbc,
                                      "flow": moving_flow})


@settings(max_examples=int(os.environ.get("FUZZ_MOVING_EXAMPLES", "12")))
@given(moving_scene, st.integers(0, 8), coordinate, st.integers(1, 6))
def test_simulate_among_moving_cells_succeeds_or_exits_2(tmp_path_factory, data, steps, start,
                                                         robots):
    folder = tmp_path_factory.mktemp("fuzz-moving")
    path = folder / "scene.yaml"
    path.write_text(yaml.safe_dump(data))
    args = ["simulate", "--vessel", str(path), "--json", "--steps", str(steps), "--start",
            start, "--robots", str(robots)]
    res = runner.invoke(app, args)
    assert res.exit_code in (0, 2), (args, data, res.output, res.exception)
    assert "Traceback" not in res.stderr
    event(f"moving {data['vessel'].get('kind')} {data['rbc']['motion']}: exit {res.exit_code}"
          if isinstance(data["rbc"].get("motion"), dict) else f"exit {res.exit_code}")
    if res.exit_code == 2:
        assert res.stdout == "" and len(res.stderr.strip().splitlines()) == 1
    else:
        out = json.loads(res.stdout)
        assert out["pushes"] == sum(r["pushes"] for r in out["final"])
        assert all(np.isfinite(r["position"]).all() for r in out["final"])


box_text = mostly(
    st.tuples(st.lists(st.floats(-40, 40), min_size=3, max_size=3),
              st.lists(st.floats(1, 80), min_size=3, max_size=3)).map(
        lambda v: ",".join(str(x) for x in v[0] + [a + b for a, b in zip(v[0], v[1])])),
    st.text(alphabet="0123456789,.-eanif ", max_size=20))


@settings(max_examples=int(os.environ.get("FUZZ_CLI_EXAMPLES", "40")))
@given(small_scene, box_text, st.booleans())
def test_scene_box_lists_the_cells_in_the_box_or_exits_2(tmp_path_factory, data, box, blocks):
    """`scene --box` on any small scene, with the whole-vessel placement or (``blocks``) the
    at-scale block placement, the threshold lowered so these vessels count as organs."""
    from unittest import mock

    import planner.geometry.blocks as placement_blocks

    folder = tmp_path_factory.mktemp("fuzz")
    write_cell_files(folder)
    path = folder / "scene.yaml"
    path.write_text(yaml.safe_dump(data))
    args = ["scene", "--vessel", str(path), "--box", box, "--json"]
    with mock.patch.object(placement_blocks, "AT_SCALE_VOLUME", 1e3 if blocks else 1e12):
        res = runner.invoke(app, args)
    assert res.exit_code in (0, 2), (args, data, res.output, res.exception)
    event(f"scene --box {data['vessel']['kind']} ({'blocks' if blocks else 'whole'}): "
          f"exit {res.exit_code}")
    assert "Traceback" not in res.stderr
    if res.exit_code == 2:
        assert res.stdout == "" and len(res.stderr.strip().splitlines()) == 1
        return
    out = json.loads(res.stdout)
    lo, hi = np.array(out["box"][:3]), np.array(out["box"][3:])
    centers = np.array([c["center"] for c in out["rbcs"]]).reshape(-1, 3)
    assert np.all((centers >= lo) & (centers <= hi)) and out["rbc_count"] == len(centers)


valid_organ = st.fixed_dictionaries({
    "vessel": st.one_of(
        st.fixed_dictionaries({"kind": st.sampled_from(["straight", "curved"]),
                               "radius": st.floats(12, 30), "length": st.floats(60, 160)}),
        st.fixed_dictionaries({"kind": st.just("tree"), "generations": st.integers(0, 3),
                               "root_radius": st.floats(10, 25),
                               "root_length": st.floats(60, 150)})),
    "rbc": st.fixed_dictionaries({"volume_fraction": st.floats(0.02, 0.12),
                                  "seed": st.integers(0, 1000)}),
})


@settings(max_examples=int(os.environ.get("FUZZ_CLI_EXAMPLES", "40")) // 4 + 5)
@given(valid_organ, st.tuples(st.floats(-40, 0), st.floats(-40, 0), st.floats(-10, 60)),
       st.lists(st.floats(10, 90), min_size=3, max_size=3), st.floats(0.1, 0.9))
def test_block_placement_lists_the_same_cells_for_a_box_and_its_part(tmp_path_factory, data,
                                                                     corner, size, cut):
    """Block placement on valid scenes: `scene --box` exits 0, and the cells it lists for a
    part of a box are exactly the box's cells whose centres lie in the part (the blocks do not
    depend on which others were made)."""
    from unittest import mock

    import planner.geometry.blocks as placement_blocks

    if data["vessel"]["kind"] == "curved":  # keep its section radius positive
        data["vessel"] = {"kind": "curved", "length": data["vessel"]["length"],
                          "r_avg": data["vessel"]["radius"], "r0": 4, "r1": 6}
    path = tmp_path_factory.mktemp("fuzz") / "scene.yaml"
    path.write_text(yaml.safe_dump(data))
    lo = np.array(corner)
    hi = lo + np.array(size)
    mid = lo + cut * (hi - lo)

    def listed(a, b):
        box = ",".join(f"{v:.6f}" for v in list(a) + list(b))
        res = runner.invoke(app, ["scene", "--vessel", str(path), "--box", box, "--json"])
        assert res.exit_code == 0, (data, box, res.output, res.exception)
        return np.array([c["center"] for c in json.loads(res.stdout)["rbcs"]]).reshape(-1, 3)

    with mock.patch.object(placement_blocks, "AT_SCALE_VOLUME", 1e3):
        whole = listed(np.round(lo, 6), np.round(hi, 6))
        part = listed(np.round(lo, 6), np.round(mid, 6))
    inside = np.all((whole >= np.round(lo, 6)) & (whole <= np.round(mid, 6)), axis=1)
    event(f"block placement {data['vessel']['kind']}: {len(whole)} cells, {len(part)} in part")
    assert np.array_equal(np.sort(whole[inside], axis=0), np.sort(part, axis=0))
