"""Scenes that list their cells (docs/method.md §2 "Explicit cells", §9): `rbc.cells` inline or
`rbc.file` beside the scene, in every vessel kind; errors that name the cell's index; and the
round trip `scene --json` → cell file → the same cells."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from microbot.main import app
from planner.config import CellSpec, load_scene, parse_scene
from planner.errors import SceneError
from planner.geometry.world import World

runner = CliRunner()

CELL = {"center": [0.0, 0.0, 12.0], "axis": [0.0, 0.0, 1.0], "scale": 2.0}
VESSELS = [{"kind": "free"}, {"kind": "straight", "radius": 20, "length": 60},
           {"kind": "curved", "length": 60}]


def cell_at(center, **changes):
    return {**CELL, "center": list(center), **changes}


@pytest.mark.parametrize("vessel", VESSELS, ids=lambda v: v["kind"])
def test_listed_cells_in_every_vessel_kind(vessel):
    center = [0.0, 15.0 * np.cos(0.05 * 30.0), 30.0] if vessel["kind"] == "curved" \
        else [0.0, 0.0, 30.0]
    spec = parse_scene({"vessel": vessel, "rbc": {"cells": [cell_at(center, axis=[0, 3, 4])]}})
    world = World.from_scene(spec)
    assert len(world.cells) == 1
    assert np.allclose(world.cells.axes[0], [0, 0.6, 0.8])  # normalised
    assert np.allclose(world.cells.centers[0], center) and world.cells.scales[0] == 2.0
    # The robot collides with it: its centre is no feasible robot position.
    assert not world.feasible(np.array(center))
    assert World.from_scene(parse_scene({"vessel": vessel})).feasible(np.array(center))


def test_listed_cells_may_overlap_and_cover_the_start():
    cells = [cell_at([0, 0, 0]), cell_at([1, 0, 0], scale=1.5)]
    spec = parse_scene({"vessel": {"kind": "free"}, "rbc": {"cells": cells}})
    world = World.from_scene(spec)
    assert len(world.cells) == 2
    assert world.why_infeasible(spec.start) is not None  # placed by the user, kept as given


def test_an_empty_list_lists_no_cells():
    spec = parse_scene({"vessel": {"kind": "straight"}, "rbc": {"cells": []}})
    assert spec.rbc.cells == () and len(World.from_scene(spec).cells) == 0


BAD = [
    ({"cells": [CELL, cell_at([0, 0, 5], scale=0)]}, "rbc.cells[1].scale: must be > 0"),
    ({"cells": [CELL, CELL, CELL, cell_at([0, 0, 5], scale=-1)]},
     "rbc.cells[3].scale: must be > 0"),
    ({"cells": [cell_at([0, 0, 5], axis=[0, 0, 0])]}, "rbc.cells[0].axis: must be a non-zero"),
    ({"cells": [{**CELL, "colour": "red"}]}, "rbc.cells[0].colour: unknown key"),
    ({"cells": [{"center": [0, 0, 1], "axis": [0, 0, 1]}]}, "rbc.cells[0].scale: required"),
    ({"cells": [cell_at([0, 0])]}, "rbc.cells[0].center: expected a list of three numbers"),
    ({"cells": [5]}, "rbc.cells[0]: expected a mapping"),
    ({"cells": 5}, "rbc.cells: expected a list of cells"),
    ({"cells": [CELL], "volume_fraction": 0.1}, "rbc.cells: listed cells exclude"),
    ({"file": "c.json", "volume_fraction": 0.1}, "rbc.file: listed cells exclude"),
    ({"file": "c.json", "cells": [CELL]}, "rbc.file: give the cells either"),
    ({"file": 3}, "rbc.file: expected a file name"),
]


@pytest.mark.parametrize("rbc,message", BAD, ids=[m for _, m in BAD])
def test_bad_cells_name_the_key_and_index(rbc, message):
    with pytest.raises(SceneError) as info:
        parse_scene({"vessel": {"kind": "straight"}, "rbc": rbc}, source="s.yaml")
    assert str(info.value).startswith(f"s.yaml: {message}"), str(info.value)
    assert "\n" not in str(info.value)


def test_a_centre_outside_the_vessel_names_the_cell():
    spec = parse_scene({"vessel": {"kind": "straight", "radius": 10, "length": 50},
                        "rbc": {"cells": [cell_at([0, 0, 20]), cell_at([0, 0, 60])]}})
    with pytest.raises(SceneError, match=r"rbc\.cells\[1\]\.center: \(0, 0, 60\) lies outside"):
        World.from_scene(spec)


def write_scene(folder, rbc, vessel=None):
    path = folder / "scene.yaml"
    path.write_text(yaml.safe_dump({"vessel": vessel or {"kind": "straight", "radius": 20,
                                                         "length": 60}, "rbc": rbc}))
    return path


@pytest.mark.parametrize("wrap", [False, True], ids=["list", "scene-json"])
def test_cell_file_relative_to_the_scene(tmp_path, monkeypatch, wrap):
    cells = [cell_at([0, 0, 20]), cell_at([3, 0, 40], axis=[1, 0, 0])]
    folder = tmp_path / "scenes"
    folder.mkdir()
    (folder / "cells.json").write_text(json.dumps({"kind": "straight", "rbcs": cells}
                                                  if wrap else cells))
    path = write_scene(folder, {"file": "cells.json"})
    monkeypatch.chdir(tmp_path)  # not the scene's folder: the file is found beside the scene
    spec = load_scene(path)
    assert spec.rbc.cells == tuple(CellSpec(tuple(c["center"]), tuple(c["axis"]), c["scale"])
                                   for c in cells)
    # The resolved scene writes its cells out in full: it reads back without the file.
    again = tmp_path / "again.yaml"
    again.write_text(yaml.safe_dump(spec.as_yaml()))
    (folder / "cells.json").unlink()
    assert load_scene(again) == spec


@pytest.mark.parametrize("content,words", [
    (None, "no such cell file"),
    ("{not json", "not valid JSON at line 1"),
    ('{"cells": []}', "must hold a list of cells"),
    ('[{"center": [0, 0, 5], "axis": [0, 0, 1], "scale": -2}]', "rbc.file[0].scale: must be > 0"),
    ('[{"center": [0, 0, 5], "axis": [0, 0, 1], "scale": 2, "x": 1}]',
     "rbc.file[0].x: unknown key"),
    ('[5]', "rbc.file[0]: expected a mapping"),
])
def test_a_bad_cell_file_is_a_one_line_error(tmp_path, content, words):
    if content is not None:
        (tmp_path / "cells.json").write_text(content)
    path = write_scene(tmp_path, {"file": "cells.json"})
    res = runner.invoke(app, ["scene", "--vessel", str(path), "--json"])
    assert res.exit_code == 2 and res.stdout == ""
    assert words in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_a_centre_outside_is_a_one_line_cli_error(tmp_path):
    path = write_scene(tmp_path, {"cells": [cell_at([0, 0, 20]), cell_at([30, 0, 20])]})
    res = runner.invoke(app, ["scene", "--vessel", str(path), "--json"])
    assert res.exit_code == 2 and res.stdout == ""
    assert "rbc.cells[1].center" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_scene_json_cells_read_back_as_the_same_cells(tmp_path):
    placed = write_scene(tmp_path, {"volume_fraction": 0.08, "seed": 4},
                         {"kind": "straight", "radius": 12, "length": 60})
    first = runner.invoke(app, ["scene", "--vessel", str(placed), "--json"])
    assert first.exit_code == 0, first.output
    printed = json.loads(first.stdout)
    assert printed["rbc_count"] > 3
    listing = tmp_path / "listed"
    listing.mkdir()
    (listing / "cells.json").write_text(json.dumps(printed["rbcs"]))
    (listing / "saved.json").write_text(first.stdout)  # the whole scene --json output
    for name in ("cells.json", "saved.json"):
        path = write_scene(listing, {"file": name}, {"kind": "straight", "radius": 12,
                                                     "length": 60})
        again = runner.invoke(app, ["scene", "--vessel", str(path), "--json"])
        assert again.exit_code == 0, again.output
        out = json.loads(again.stdout)
        assert out["rbcs"] == printed["rbcs"]  # bit for bit
        assert out["volume_fraction"] == printed["volume_fraction"]
    inline = write_scene(listing, {"cells": printed["rbcs"]},
                         {"kind": "straight", "radius": 12, "length": 60})
    assert json.loads(runner.invoke(app, ["scene", "--vessel", str(inline), "--json"]).stdout
                      )["rbcs"] == printed["rbcs"]


def test_free_space_with_a_listed_cell_plans_around_it(tmp_path):
    """With the default global map the lattice knows the listed cell: the path bends round it
    (longer than the straight line); with --global-map vessel it runs straight through."""
    path = write_scene(tmp_path, {"cells": [cell_at([0, 0, 12])]}, {"kind": "free"})
    lengths = {}
    for global_map in ("cells", "vessel"):
        res = runner.invoke(app, ["shortest-path", "--vessel", str(path), "--start", "0,0,0",
                                  "--target", "0,0,24", "--json"] if global_map == "cells" else
                            ["plan", "--vessel", str(path), "--start", "0,0,0", "--target",
                             "0,0,24", "--controller", "greedy", "--max-steps", "3",
                             "--global-map", "vessel", "--json"])
        assert res.exit_code == 0, res.output
        out = json.loads(res.stdout)
        lengths[global_map] = out["length"] if global_map == "cells" else out["path_length"]
    assert lengths["vessel"] == pytest.approx(24.0)
    assert lengths["cells"] > 24.0 + 2.0
