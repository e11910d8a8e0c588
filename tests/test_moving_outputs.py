"""The outputs of a run among moving cells: ``cells.csv`` (exact header, one row per cell per
control step, the steps of trajectory.csv, the centres to the printed precision, written fast),
the picture, the movie and the HTML view; a static run writes no ``cells.csv``."""

from __future__ import annotations

import csv
import json
import time

import numpy as np
import pytest
from PIL import Image

from planner.config import parse_scene
from planner.geometry.world import World
from planner.global_planner.planner import plan_global
from planner.hierarchy import RunRecord, RunResult
from planner.io.html_view import build_view
from planner.io.moving_cells import (CELLS_COLUMNS, record_cells, track_segments,
                                     write_cells)
from planner.io.outputs import write_run_outputs
from planner.io.pictures import movie_run
from planner.sim.cell_motion import CellMotion

CONTROL_DT, SUBSTEPS, ROWS = 0.02, 20, 31


@pytest.fixture(scope="module")
def run():
    """A short straight vessel with cells in Poiseuille flow, a plan along its axis and a
    faked record: the robot slides along the path while the cells move, step by step."""
    scene = parse_scene({"vessel": {"kind": "straight", "radius": 15, "length": 80},
                         "rbc": {"volume_fraction": 0.10, "seed": 3, "motion": {"kind": "flow"}},
                         "flow": {"kind": "poiseuille", "max_speed": 30},
                         "start": [0, 0, 5], "target": [0, 0, 75]})
    world = World.from_scene(scene, keep_clear=np.array([[0, 0, 5.0], [0, 0, 75.0]]))
    assert len(world.cells) > 5
    plan = plan_global(world, scene.start, scene.target)
    motion = CellMotion.from_scene(scene, world)
    c, n = motion.initial()
    rng = np.random.default_rng(0)
    moving, static = RunRecord(), RunRecord()
    s = np.linspace(0.0, 1.0, ROWS)
    for k in range(ROWS):
        if k:
            motion.step(c, n, CONTROL_DT / SUBSTEPS, rng, SUBSTEPS)
        p = np.asarray(scene.start) + s[k] * (np.asarray(scene.target) - np.asarray(scene.start))
        for rec in (moving, static):
            rec.t.append(k * CONTROL_DT)
            rec.position.append(p)
            rec.orientation.append(np.array([0.0, 0.0, 1.0]))
            rec.action.append(np.array([0.0, 0.0]))
            rec.proxy.append(np.asarray(scene.target, dtype=float))
            rec.distance.append(float(np.linalg.norm(np.asarray(scene.target) - p)))
            rec.collisions.append(0)
            rec.replans.append(0)
        moving.cell_centers.append(c.copy())
        moving.cell_axes.append(n.copy())
    assert not np.allclose(moving.cell_centers[-1], moving.cell_centers[0])

    def result(record):
        return RunResult(reached=True, steps=ROWS - 1, time=(ROWS - 1) * CONTROL_DT,
                         final_distance=0.0, path_length=plan.length,
                         lattice_length=plan.lattice_length, time_ratio=1.2, collisions=0,
                         replans=0, trajectory_length=50.0, controller="expert", plan=plan,
                         record=record)

    return world, result(moving), result(static)


def _read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def test_moving_run_writes_cells_csv_picture_and_view(tmp_path, run):
    world, moving, static = run
    out = tmp_path / "out"
    outputs = write_run_outputs(out, world, moving, moving.summary(), v_sp=30.0)
    assert outputs["cells"] == str(out / "cells.csv")
    header, rows = _read_csv(out / "cells.csv")
    assert header == CELLS_COLUMNS == ["step", "cell", "x", "y", "z", "nx", "ny", "nz", "scale"]
    m = len(world.cells)
    assert len(rows) == ROWS * m
    data = np.array(rows, dtype=float)
    _, traj_rows = _read_csv(out / "trajectory.csv")
    traj_steps = np.array([int(r[0]) for r in traj_rows])
    np.testing.assert_array_equal(data[:, 0], np.repeat(traj_steps, m))
    np.testing.assert_array_equal(data[:, 1], np.tile(np.arange(m), ROWS))
    centers = np.asarray(moving.record.cell_centers).reshape(-1, 3)
    axes = np.asarray(moving.record.cell_axes).reshape(-1, 3)
    np.testing.assert_allclose(data[:, 2:5], centers, rtol=0, atol=5.01e-7)
    np.testing.assert_allclose(data[:, 5:8], axes, rtol=0, atol=5.01e-7)
    np.testing.assert_allclose(data[:, 8], np.tile(world.cells.scales, ROWS), rtol=1e-5)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outputs"]["cells"] == outputs["cells"]
    with Image.open(out / "plan.png") as im:
        assert im.size[0] > 1000
    page = (out / "view.html").read_text()
    static_out = tmp_path / "static"
    write_run_outputs(static_out, world, static, static.summary(), v_sp=30.0)
    # Every slider frame of the moving run carries the cells' mesh; a static run's none.
    assert page.count('"type":"mesh3d"') > (static_out / "view.html").read_text().count(
        '"type":"mesh3d"') + 2


def test_static_run_writes_no_cells_csv(tmp_path, run):
    world, _, static = run
    assert record_cells(static.record) is None
    outputs = write_run_outputs(tmp_path / "out", world, static, static.summary(), v_sp=30.0,
                                picture=False)
    assert "cells" not in outputs
    assert not (tmp_path / "out" / "cells.csv").exists()
    assert "cells" not in json.loads((tmp_path / "out" / "summary.json").read_text())["outputs"]


def test_view_frames_move_the_cells(run):
    world, moving, _ = run
    rec = moving.record.arrays()
    centers, axes = record_cells(moving.record, len(world.cells))
    fig = build_view(world, moving.plan.path, rec["position"], rec["t"], rec["position"][0],
                     moving.plan.target, cells_over_time=centers, cell_axes_over_time=axes,
                     max_frames=8)
    assert len(fig.frames) == 8 and all(len(f.data) == 2 for f in fig.frames)
    first, last = np.asarray(fig.frames[0].data[1].x), np.asarray(fig.frames[-1].data[1].x)
    assert first.shape == last.shape and np.abs(last - first).max() > 0.1  # display x: world z


def test_movie_moves_the_cells(tmp_path, run):
    world, moving, _ = run
    movie_run(world, moving, tmp_path / "movie.gif", frames=5, fps=5)
    with Image.open(tmp_path / "movie.gif") as im:
        assert im.n_frames >= 2
        im.seek(0)
        a = np.asarray(im.convert("RGB"), dtype=int)
        im.seek(im.n_frames - 1)
        b = np.asarray(im.convert("RGB"), dtype=int)
    assert np.abs(a - b).sum() > 0


def test_bad_record_cells_are_refused(run):
    world, moving, _ = run
    bad = RunRecord(position=moving.record.position, cell_centers=moving.record.cell_centers[:-1],
                    cell_axes=moving.record.cell_axes[:-1])
    with pytest.raises(ValueError, match="record rows"):
        record_cells(bad, len(world.cells))
    with pytest.raises(ValueError, match="record rows"):
        record_cells(moving.record, len(world.cells) + 1)


def test_track_segments_leave_out_reentry_jumps():
    z = np.array([40.0, 45.0, 50.0, 55.0, 2.0, 7.0])  # leaves at 60 a, re-enters at 0
    tracks = np.zeros((6, 1, 3))
    tracks[:, 0, 2] = z
    seg = track_segments(tracks, span=60.0)
    assert len(seg) == 4 and np.all(np.abs(seg[:, 1, 2] - seg[:, 0, 2]) == 5.0)


def test_cells_csv_of_700_cells_and_600_steps_is_written_in_seconds(tmp_path):
    rng = np.random.default_rng(0)
    steps, m = 601, 700
    centers = rng.uniform(-50, 500, (steps, m, 3))
    axes = rng.standard_normal((steps, m, 3))
    axes /= np.linalg.norm(axes, axis=2, keepdims=True)
    scales = rng.uniform(1.0, 2.0, m)
    t0 = time.perf_counter()
    write_cells(tmp_path / "cells.csv", centers, axes, scales)
    seconds = time.perf_counter() - t0
    print(f"\ncells.csv, {m} cells × {steps} steps: {seconds:.2f} s")
    assert seconds < 10.0  # ~1 s on the 2-core machine; loose for a loaded one
    back = np.loadtxt(tmp_path / "cells.csv", delimiter=",", skiprows=1, max_rows=2 * m)
    np.testing.assert_allclose(back[:, 2:5], centers[:2].reshape(-1, 3), rtol=0, atol=5.01e-7)
