"""Centreline files as networks (docs/method.md §2): SWC, TubeTK .tre and VTK PolyData.

The fixtures in tests/data were written by VTK 9.7 itself (vtkXMLPolyDataWriter in every data
mode and vtkPolyDataWriter in file versions 4.2 and 5.1, ASCII and binary), so the reader is
checked against the format's own writer, not against a writer of ours. Each holds the bundled
bifurcation as three polylines whose branches start with a point of their own radius at the
junction, and a second point array besides the radius."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from planner.config import load_scene, parse_scene
from planner.config.centreline_file import read_centreline_file
from planner.errors import SceneError

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
VTK_FILES = sorted(p.name for p in DATA.glob("bifurcation*.vt?"))
YAML = load_scene(ROOT / "data" / "bifurcation.yaml").vessel


def _network(path) -> tuple:
    return read_centreline_file(path)


def test_the_vtk_fixtures_are_all_there():
    # XML: ascii, binary (raw, zlib), appended (raw, base64, each raw or zlib); legacy: 4.2 and
    # 5.1, ascii and binary, and one with VTK 9's METADATA blocks inside FIELD.
    assert len(VTK_FILES) == 12


@pytest.mark.parametrize("name", VTK_FILES + ["bifurcation.tre"])
def test_each_format_reads_the_bundled_bifurcation(name):
    nodes, edges = _network(DATA / name)
    assert nodes == YAML.nodes
    assert edges == ((0, 1, 20.0, 20.0), (1, 2, 16.0, 16.0), (1, 3, 16.0, 16.0))
    spec = parse_scene({"vessel": {"kind": "network", "file": str(DATA / name)}}).vessel
    assert spec.network_arrays().radii.tolist() == YAML.network_arrays().radii.tolist()


def test_the_bundled_swc_scene_is_the_yaml_network():
    swc = load_scene("bifurcation-swc")
    yaml = load_scene("bifurcation")
    assert swc.vessel.nodes == yaml.vessel.nodes
    assert swc.vessel.network_arrays().radii.tolist() == yaml.vessel.network_arrays().radii.tolist()
    assert swc.start == yaml.start and swc.target == yaml.target
    again = parse_scene(swc.as_yaml())  # the spec writes its file, not its lists
    assert again == swc and swc.as_yaml()["vessel"]["file"].endswith("bifurcation.swc")


def test_scale_multiplies_positions_and_radii(tmp_path):
    nodes, edges = read_centreline_file(ROOT / "data" / "bifurcation.swc", scale=2.0)
    assert nodes[1] == (0.0, 0.0, 300.0, 40.0) and edges[1][2:] == (32.0, 32.0)


def test_tre_spacing_transform_and_offset_place_the_points(tmp_path):
    text = (DATA / "bifurcation.tre").read_text().replace(
        "ID = 0\n", "ID = 0\nElementSpacing = 2 2 2\nOffset = 10 0 0\n"
        "TransformMatrix = 0 -1 0 1 0 0 0 0 1\n", 1)
    f = tmp_path / "moved.tre"
    f.write_text(text)
    nodes, _ = read_centreline_file(f)
    assert nodes[0] == (10.0, 0.0, 0.0, 40.0) and nodes[1] == (10.0, 0.0, 300.0, 40.0)


def test_a_child_tube_joins_its_parent_at_the_nearest_point(tmp_path):
    # A branch whose last point (not its first) lies next to the trunk's middle.
    f = tmp_path / "side.tre"
    f.write_text("ObjectType = Tube\nID = 0\nNPoints = 3\nPoints =\n0 0 0 5\n0 0 50 5\n0 0 100 5\n"
                 "ObjectType = Tube\nID = 1\nParentID = 0\nNPoints = 2\nPoints =\n"
                 "60 0 48 3\n8 0 49 3\n")
    nodes, edges = read_centreline_file(f)
    assert len(nodes) == 5
    assert (1, 4, 5.0, 3.0) in edges  # the trunk's nearest point to the branch's nearer end
    spec = parse_scene({"vessel": {"kind": "network", "file": str(f)}}).vessel
    assert sorted(spec.network_arrays().open_nodes.tolist()) == [0, 2, 3]


BAD = {
    "nan.swc": ("1 0 0 0 0 5 -1\n2 0 0 0 50 nan 1\n", "line 2"),
    "orphan.swc": ("1 0 0 0 0 5 -1\n2 0 0 0 50 5 7\n", "line 2: point 2's parent 7"),
    "short.swc": ("1 0 0 0 0 5 -1\n2 0 0 0 50 5\n", "line 2: expected 'id type x y z"),
    "text.swc": ("1 0 zero 0 0 5 -1\n2 0 0 0 50 5 1\n", "line 1: expected numbers"),
    "twice.swc": ("1 0 0 0 0 5 -1\n1 0 0 0 50 5 1\n", "line 2: point id 1 was already given"),
    "orphan.tre": ("ObjectType = Tube\nID = 0\nNPoints = 2\nPoints =\n0 0 0 5\n0 0 50 5\n"
                   "ObjectType = Tube\nID = 1\nParentID = 9\nNPoints = 2\nPoints =\n"
                   "0 0 50 3\n30 0 80 3\n", "ParentID 9 names no tube"),
    "few.tre": ("ObjectType = Tube\nID = 0\nNPoints = 5\nPoints =\n0 0 0 5\n0 0 50 5\n",
                "promises 5 points (NPoints) but the file ends after 2"),
    "garbage.tre": ("this is not metaio\n", "line 1: expected 'Key = value'"),
    "nodim.tre": ("ObjectType = Tube\nPointDim = a b c\nNPoints = 1\nPoints =\n0 0 0\n",
                  "PointDim must name the columns"),
    "apart.swc": ("1 0 0 0 0 5 -1\n2 0 0 0 50 5 1\n3 0 100 0 0 5 -1\n4 0 100 0 50 5 3\n",
                  "disconnected"),
    "empty.vtp": ("<VTKFile type='PolyData'><PolyData></PolyData></VTKFile>", "holds 0 pieces"),
    "broken.vtp": ("<VTKFile type='PolyData'><PolyData>", "is not valid XML"),
    "noradius.vtk": ("# vtk DataFile Version 4.2\nx\nASCII\nDATASET POLYDATA\nPOINTS 2 float\n"
                     "0 0 0 0 0 50\nLINES 1 3\n2 0 1\n", "has no radius point array"),
    "unknown.obj": ("v 0 0 0\n", "must be a centreline file"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_centreline_files_name_the_file_and_line(tmp_path, name):
    text, expected = BAD[name]
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(SceneError) as info:
        parse_scene({"vessel": {"kind": "network", "file": str(f)}})
    message = str(info.value)
    assert message.startswith("scene: vessel.file: ") and str(f) in message
    assert expected in message


@pytest.mark.parametrize("name", ["bifurcation-appended-raw.vtp",
                                  "bifurcation-appended-raw-zlib.vtp",
                                  "bifurcation-appended-base64-zlib.vtp"])
def test_truncated_binary_vtp_is_a_clear_error(tmp_path, name):
    data = (DATA / name).read_bytes()
    start = data.find(b"_", data.find(b"<AppendedData")) + 1
    end = data.rfind(b"</AppendedData>")
    half = start + (end - start) // 2
    f = tmp_path / "cut.vtp"
    for cut in (data[:half] + data[end:], data[:len(data) - 200]):  # the payload; the tag
        f.write_bytes(cut)
        with pytest.raises(SceneError,
                           match=r"vessel.file: .*cut.vtp: .*(cannot be decoded|is malformed)"):
            read_centreline_file(f)


def test_offsets_that_do_not_start_at_zero_are_refused(tmp_path):
    text = (DATA / "bifurcation-ascii.vtk").read_text().replace("0 2 4 6", "1 2 4 6", 1)
    f = tmp_path / "shifted.vtk"
    f.write_text(text)
    with pytest.raises(SceneError, match="OFFSETS must start at 0"):
        read_centreline_file(f)


def test_tre_headers_without_ids_or_dims_are_read_or_refused_cleanly(tmp_path):
    f = tmp_path / "ids.tre"  # the second tube has no ID: it is nobody's parent, and no clash
    f.write_text("ObjectType = Tube\nID = -2\nNPoints = 2\nPoints =\n0 0 0 5\n0 0 50 5\n"
                 "ObjectType = Tube\nParentID = -2\nNPoints = 2\nPoints =\n0 0 50 4\n20 0 80 4\n")
    nodes, edges = read_centreline_file(f)
    assert len(nodes) == 3 and len(edges) == 2
    f = tmp_path / "dims.tre"
    f.write_text("ObjectType = Tube\nNDims =\nNPoints = 2\nPoints =\n0 0 0 5\n0 0 50 5\n")
    with pytest.raises(SceneError, match=r"line 2: only 3-D tubes are read \(NDims = ''\)"):
        read_centreline_file(f)


def test_file_and_lists_exclude_each_other():
    with pytest.raises(SceneError, match="vessel.nodes: a network is read from its file"):
        parse_scene({"vessel": {"kind": "network", "file": "x.swc", "nodes": [[0, 0, 0, 5]]}})
    with pytest.raises(SceneError, match="vessel.scale: only a network read from a centreline"):
        parse_scene({"vessel": {"kind": "network", "nodes": [[0, 0, 0, 5], [0, 0, 9, 5]],
                                "edges": [[0, 1]], "scale": 2}})


def test_shortest_path_equals_the_yaml_network(cli, tmp_path):
    yaml_run = cli("shortest-path", "--vessel", "bifurcation", "--json")
    assert yaml_run.exit_code == 0, yaml_run.output
    expected = json.loads(yaml_run.stdout)
    for name in ("bifurcation-appended-base64.vtp", "bifurcation.tre"):
        scene = tmp_path / f"{name}.yaml"
        scene.write_text(f"vessel: {{kind: network, file: {DATA / name}}}\n"
                         "rbc: {volume_fraction: 0.10, seed: 0}\n")
        run = cli("shortest-path", "--vessel", str(scene), "--json")
        assert run.exit_code == 0, run.output
        got = json.loads(run.stdout)
        assert math.isclose(got["length"], expected["length"], rel_tol=1e-9)
        assert got["nodes"] == expected["nodes"]
