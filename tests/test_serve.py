"""`microbot serve` and the Navigator it wraps: good frames, bad frames, end of input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from planner.live import FrameError, Navigator, parse_frame
from planner.sim.frame import local_frame

from conftest import scene

SMALL = "vessel: {kind: straight, radius: 10, length: 80}\nstart: [0, 0, 2]\ntarget: [0, 0, 70]\n"


@pytest.fixture
def small(tmp_path):
    path = tmp_path / "small.yaml"
    path.write_text(SMALL)
    return path


def _frames(*frames) -> str:
    return "".join((f if isinstance(f, str) else json.dumps(f)) + "\n" for f in frames)


def test_serve_answers_every_line_and_ends_with_the_input(cli, small):
    good = {"t": 0.0, "position": [0, 0, 2], "orientation": [1, 0, 0]}
    lines = _frames(
        good,
        {"t": 0.02, "position": [0.5, 0, 3], "orientation": [0.8, 0, 0.6], "flow": [0, 0, 5]},
        "{not json",
        "",
        {"t": 0.04, "position": [0, 0, float("nan")], "orientation": [0, 0, 1]},
        {"t": 0.04, "position": [0, 50, 4], "orientation": [0, 0, 1]},
        {"t": 0.04, "position": [0, 0, 4], "orientation": [0, 0]},
        {"t": 0.04, "position": [0, 0, 4], "orientation": [0, 0, 0]},
        {"t": 0.01, "position": [0, 0, 4], "orientation": [0, 0, 1]},
        {"t": 0.04, "position": [0, 0, 4], "orientation": [0, 0, 1], "speed": 3},
        [1, 2, 3],
        {"t": 0.06, "position": [0, 0, 5], "orientation": [0, 0, 1], "target": [0, 0, 40]},
        {"t": 0.08, "position": [0, 0, 6], "orientation": [0, 0, 1],
         "cells": [{"center": [0, 0, 20], "axis": [0, 0, 1], "scale": 2.0}]},
        {"t": 0.1, "position": [0, 0, 39.5], "orientation": [0, 0, 1]},
    )
    result = cli("serve", "--vessel", str(small), "--controller", "greedy", input=lines)
    assert result.exit_code == 0, result.output
    answers = [json.loads(line) for line in result.stdout.splitlines()]
    assert len(answers) == 14
    errors = [i for i, a in enumerate(answers) if "error" in a]
    assert errors == list(range(2, 11))
    assert "position" in answers[4]["error"] and "outside the vessel" in answers[5]["error"]
    assert "go back" in answers[8]["error"] and "speed" in answers[9]["error"]
    first = answers[0]
    assert set(first) == {"t", "action", "turn", "proxy", "reached", "replanned", "compute_ms"}
    assert first["replanned"] and not answers[1]["replanned"]
    assert answers[11]["replanned"] and answers[12]["replanned"]
    assert answers[13]["reached"] and not answers[12]["reached"]  # the new target, 40
    for a in (answers[0], answers[1], answers[11], answers[12], answers[13]):
        assert np.linalg.norm(a["turn"]) <= 1 + 1e-12 and a["compute_ms"] >= 0


def test_serve_refuses_a_bad_start_up_with_exit_2(cli, small):
    result = cli("serve", "--vessel", str(small), "--target", "0,0,500", input="")
    assert result.exit_code == 2 and "target" in result.output
    result = cli("serve", "--vessel", str(small), "--flow-knowledge", "psychic", input="")
    assert result.exit_code == 2 and "--flow-knowledge" in result.output


def test_navigator_turns_are_perpendicular_and_the_action_is_the_authors_frame():
    s = scene(vessel={"kind": "straight", "radius": 10, "length": 80},
              flow={"kind": "uniform", "velocity": [0, 20, 0]}, start=[0, 0, 2],
              target=[0, 0, 70])
    nav = Navigator(s, "greedy")
    rng = np.random.default_rng(1)
    for k in range(20):
        p = rng.normal(size=3)
        p /= np.linalg.norm(p)
        a = nav.step({"t": 0.02 * k, "position": [0, 0, 2 + k], "orientation": list(p)})
        turn = np.array(a["turn"])
        assert abs(turn @ p) < 1e-12 and np.linalg.norm(turn) <= 1 + 1e-12
        a1, a2 = local_frame(p[None])
        assert np.allclose(turn, a["action"][0] * a1[0] + a["action"][1] * a2[0])


def test_frames_are_checked_key_by_key():
    ok = parse_frame({"t": 1, "position": [0, 0, 1], "orientation": [0, 0, 2]})
    assert np.allclose(ok.orientation, [0, 0, 1]) and ok.target is None and ok.cells == ()
    for bad, key in [({"position": [0, 0, 1], "orientation": [0, 0, 1]}, "t"),
                     ({"t": True, "position": [0, 0, 1], "orientation": [0, 0, 1]}, "t"),
                     ({"t": 0, "position": [0, 0, "1"], "orientation": [0, 0, 1]}, "position"),
                     ({"t": 0, "position": [0, 0, 1], "orientation": [0, 0, 1],
                       "cells": [{"center": [0, 0], "axis": [0, 0, 1], "scale": 1}]}, "cells[0]"),
                     ({"t": 0, "position": [0, 0, 1], "orientation": [0, 0, 1],
                       "flow": [1e400, 0, 0]}, "flow")]:
        with pytest.raises(FrameError, match=key.replace("[", r"\[")):
            parse_frame(bad)


def test_serve_answers_a_line_that_is_not_utf8_and_goes_on(small):
    """Bytes that are not UTF-8 get their error line; the next frame is answered."""
    from typer.testing import CliRunner

    from microbot.main import app

    good = json.dumps({"t": 0.0, "position": [0, 0, 2], "orientation": [0, 0, 1]}).encode()
    result = CliRunner().invoke(app, ["serve", "--vessel", str(small), "--controller",
                                      "greedy", "--json"], input=b"\xff\xfe\n" + good + b"\n")
    assert result.exit_code == 0, result.output
    answers = [json.loads(line) for line in result.stdout.splitlines()]
    assert "UTF-8" in answers[0]["error"] and "turn" in answers[1]


def _nav(global_map="cells"):
    from planner.hierarchy import LoopConfig

    s = scene(vessel={"kind": "straight", "radius": 10, "length": 80}, start=[0, 0, 2],
              target=[0, 0, 70])
    return Navigator(s, "potential", loop=LoopConfig(global_map=global_map))


CELL = {"center": [0, 0, 20], "axis": [0, 0, 1], "scale": 2.0}


def test_cells_seen_again_are_not_added_again_and_the_sensor_sees_them_on_either_map():
    for global_map in ("cells", "vessel"):
        nav = _nav(global_map)
        first = nav.step({"t": 0.0, "position": [0, 0, 2], "orientation": [0, 0, 1],
                          "cells": [CELL]})
        again = nav.step({"t": 0.02, "position": [0, 0, 4], "orientation": [0, 0, 1],
                          "cells": [CELL]})
        assert first["replanned"] and not again["replanned"]
        assert len(nav.world.cells) == 1 and len(nav.sim.world.cells) == 1  # what it senses


def test_a_refused_frame_leaves_nothing_behind():
    nav = _nav()
    nav.step({"t": 0.0, "position": [0, 0, 2], "orientation": [0, 0, 1]})
    with pytest.raises(FrameError, match="target"):
        nav.step({"t": 0.02, "position": [0, 0, 4], "orientation": [0, 0, 1],
                  "cells": [CELL], "target": [0, 0, 20]})  # the target inside that cell
    assert len(nav.world.cells) == 0 and np.array_equal(nav.target, [0, 0, 70])
    assert nav.frames == 1
    big = parse_frame({"t": 0, "position": [0, 0, 1], "orientation": [1e200, 1e200, 0]})
    assert np.allclose(big.orientation, [2 ** -0.5, 2 ** -0.5, 0])
