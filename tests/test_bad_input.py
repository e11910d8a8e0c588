"""The bad-input rule, table-driven across commands: exit 2, one clear line on stderr that
names what is wrong, no traceback, nothing written."""

from __future__ import annotations

import pickle

import pytest
import yaml
from typer.testing import CliRunner

from microbot.main import app

runner = CliRunner()

GOOD = {"vessel": {"kind": "straight", "radius": 12, "length": 50},
        "rbc": {"volume_fraction": 0.05, "seed": 2}}
# Placement seed 7 of this narrow vessel puts a cell across it (see test_global_cli.py).
SEALED = {"vessel": {"kind": "straight", "radius": 8, "length": 40},
          "rbc": {"volume_fraction": 0.10, "seed": 7}}


def _cell_centre():
    from planner.config import parse_scene
    from planner.geometry.world import World

    c = World.from_scene(parse_scene(GOOD)).cells.centers[0]
    return ",".join(f"{v:.6f}" for v in c)


@pytest.fixture
def files(tmp_path):
    paths = {}

    def scene(name, data):
        p = tmp_path / name
        p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
        paths[name.removesuffix('.yaml')] = p
        return p

    scene("good.yaml", GOOD)
    scene("sealed.yaml", SEALED)
    scene("misspelt.yaml", {"vessel": {"kind": "straight", "radus": 10}})
    scene("wrongtype.yaml", {"vessel": {"kind": "straight", "radius": "wide"}})
    scene("negative.yaml", {"vessel": {"kind": "straight", "radius": -10}})
    scene("zero.yaml", {"vessel": {"kind": "straight", "length": 0}})
    scene("fraction.yaml", {"vessel": {"kind": "straight", "radius": 10, "length": 40},
                            "rbc": {"volume_fraction": 1.2}})
    scene("toofull.yaml", {"vessel": {"kind": "straight", "radius": 10, "length": 40},
                           "rbc": {"volume_fraction": 0.6}})
    scene("empty.yaml", "")
    scene("broken.yaml", "vessel: {kind: straight\n")
    corrupt = tmp_path / "corrupt.safetensors"
    corrupt.write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00garbage!" + bytes(100))
    paths["corrupt"] = corrupt
    evil = tmp_path / "evil.pt"
    evil.write_bytes(pickle.dumps({"actor": _Evil()}))
    paths["evil"] = evil
    from planner.local.networks import Actor, NetworkConfig
    from planner.local.policy_io import Policy, save_policy

    other = tmp_path / "w9.safetensors"
    save_policy(other, Policy(Actor(NetworkConfig(sensor_width=9, merge_units=16)), 2.5, 100, 100, 1))
    paths["mismatched"] = other
    blocker = tmp_path / "blocker"
    blocker.write_text("a file where a folder should go")
    paths["unwritable"] = blocker / "out"
    paths["missing"] = tmp_path / "nope.yaml"
    return paths


class _Evil:
    def __reduce__(self):
        return (print, ("this must never run",))


# (command and arguments with {placeholders}, words the message must contain)
CASES = [
    ("scene --vessel {misspelt}", "vessel.radus: unknown key"),
    ("scene --vessel {wrongtype}", "vessel.radius"),
    ("scene --vessel {negative}", "vessel.radius: must be > 0"),
    ("scene --vessel {zero}", "vessel.length"),
    ("scene --vessel {fraction}", "rbc.volume_fraction"),
    ("scene --vessel {toofull}", "could place only"),
    ("scene --vessel {empty}", "empty"),
    ("scene --vessel {broken}", "not valid YAML"),
    ("scene --vessel {missing}", "no such scene file"),
    ("simulate --vessel {good} --steps -1", "--steps"),
    ("simulate --vessel {good} --steps 3 --start 1,2", "--start"),
    ("simulate --vessel {good} --steps 3 --start 0,0,inf", "--start"),
    ("simulate --vessel {good} --steps 3 --start x,y,z", "--start"),
    ("simulate --vessel {good} --steps 3 --out {unwritable}/t.csv", "cannot write"),
    ("plan --vessel {good} --controller greedy --target 0,0,100", "outside the vessel"),
    ("plan --vessel {good} --controller greedy --target 0,0,49.5", "closer than 1 a"),
    ("plan --vessel {good} --controller greedy --target 30,0,20", "outside the vessel"),
    ("plan --vessel {good} --controller greedy --target {cell}", "inside a red blood cell"),
    ("plan --vessel {sealed} --controller greedy", "cannot be reached"),
    ("plan --vessel {good} --controller greedy --max-steps -5", "--max-steps"),
    ("plan --vessel {good} --controller greedy --out {unwritable}", "cannot write"),
    ("plan --vessel {good} --controller wizard", "--controller"),
    ("plan --vessel {good} --model {corrupt}", "not a readable policy"),
    ("plan --vessel {good} --model {evil}", "refused"),
    ("plan --vessel {good} --model {mismatched}", "another network"),
    ("plan --vessel {good} --model {missing}", "no such model file"),
    ("plan --vessel {good} --controller greedy --spacing 0.02", "would need"),
    ("shortest-path --vessel {good} --spacing -1", "--spacing"),
    ("evaluate --suite nonsense", "--suite"),
    ("evaluate --suite free-8 --seeds 0", "--seeds"),
    ("evaluate --suite free-8 --model {corrupt}", "not a readable policy"),
    ("study fig7", "NAME: unknown study"),
    ("study s4 --seeds 0", "--seeds"),
    ("study fig6 --vessel {broken}", "broken"),
    ("study s5 --model {corrupt}", "not a readable policy"),
    ("train --steps -3", "--steps"),
    ("train --resume {missing}", "no such checkpoint"),
    ("train --config {good}", "unknown training option"),
]


@pytest.mark.parametrize("template,words", CASES, ids=[c[0].split(" --")[0] + ":" + c[1]
                                                       for c in CASES])
def test_bad_input_exits_2(files, template, words, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # `train` defaults to --out runs/train: keep it in tmp_path
    args = template.format(**{k: str(v) for k, v in files.items()}, cell=_cell_centre())
    res = runner.invoke(app, args.split())
    assert res.exit_code == 2, (args, res.output, res.exception)
    assert words in res.stderr, res.stderr
    assert "Traceback" not in res.stderr + res.stdout
    assert "this must never run" not in res.stdout + res.stderr
    assert res.stdout == ""
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert not files["unwritable"].parent.is_dir()


@pytest.mark.parametrize("scene,key", [
    ({"vessel": {"kind": "mesh", "file": "\x00"}}, "vessel.file"),
    ({"vessel": {"kind": "straight"}, "rbc": {"file": "a\x00b"}}, "rbc.file"),
])
def test_a_file_name_with_a_nul_is_a_clear_error(scene, key, tmp_path):
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(scene))
    res = CliRunner().invoke(app, ["scene", "--vessel", str(path), "--json"])
    assert res.exit_code == 2 and f"{key}: a file name cannot contain a NUL" in res.stderr
