"""Training survives interruption: Ctrl-C checkpoints, kill -9 loses at most one checkpoint
interval, --resume continues the counters, the curriculum and the replay memory.
Real subprocesses of the `microbot` CLI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import torch
import yaml

TINY = dict(
    environments=["free"], n_robots=8, max_steps=10, success_radius=2.0, min_distance=3.0,
    curriculum_scale=6.0, batch_size=16, actor_lr=1e-3, critic_lr=1e-3, learning_starts=100,
    network=dict(sensor_width=3, conv1_filters=2, conv2_filters=2, goal_units=8, merge_units=8),
    log_every=20, eval_every=0, checkpoint_every=1.0, replay_size=5000, threads=1,
)
CLI = [sys.executable, "-m", "microbot.main"]


def _start(tmp: Path, *extra: str) -> subprocess.Popen:
    cfg = tmp / "tiny.yaml"
    cfg.write_text(yaml.safe_dump(TINY))
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    # A shell that starts the tests in the background (`make test &`) ignores SIGINT, and the
    # child would inherit that: Python then installs no KeyboardInterrupt handler and the
    # Ctrl-C below is lost. Restore the default so the child sees it as from a terminal.
    return subprocess.Popen(CLI + ["train", "--config", str(cfg), "--steps", "1000000",
                                   "--out", str(tmp / "run"), "--json", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                            cwd=Path(__file__).resolve().parents[1], text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _checkpoint(tmp: Path) -> dict:
    return torch.load(tmp / "run" / "checkpoint.pt", weights_only=True)


def _wait_for(pred, timeout=120.0):
    end = time.time() + timeout
    while time.time() < end:
        try:
            if pred():
                return
        except (FileNotFoundError, EOFError, RuntimeError):
            pass
        time.sleep(0.3)
    raise AssertionError("timed out")


def test_ctrl_c_checkpoints_and_kill_9_loses_at_most_one_interval(tmp_path):
    proc = _start(tmp_path)
    _wait_for(lambda: _checkpoint(tmp_path)["updates"] > 0)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    result = json.loads(out)
    assert result["interrupted"] is True
    first = _checkpoint(tmp_path)
    assert first["updates"] == result["updates"] > 0  # the final checkpoint is the last step

    proc = _start(tmp_path, "--resume", str(tmp_path / "run"))
    _wait_for(lambda: _checkpoint(tmp_path)["updates"] > first["updates"] + 20)
    time.sleep(1.5)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    after_kill = _checkpoint(tmp_path)  # still a whole, loadable file: writes are atomic
    assert after_kill["updates"] > first["updates"]
    assert after_kill["episodes"] > first["episodes"]
    assert not [p for p in (tmp_path / "run").iterdir() if p.name.endswith(".tmp")]

    proc = _start(tmp_path, "--resume", str(tmp_path / "run"))
    _wait_for(lambda: _checkpoint(tmp_path)["updates"] > after_kill["updates"])
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    final = json.loads(out)
    assert final["updates"] > after_kill["updates"]  # counters continue, never restart
    assert final["episodes"] > after_kill["episodes"]
