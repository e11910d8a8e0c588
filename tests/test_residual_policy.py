"""The goal-aligned frame (issue 11), its mirror, and a training smoke run with a residual
actor in it (the stages themselves: tests/test_local_layer.py)."""

from __future__ import annotations

import math

import numpy as np

from planner.config import CellSpec, RbcSpec, VesselSpec
from planner.geometry.world import World
from planner.local.policy_io import load_policy
from planner.sim.frame import goal_aligned_frame, local_frame
from planner.sim.framed_sensor import framed_images


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# --- the goal-aligned frame ------------------------------------------------------------------

def test_goal_aligned_frame_puts_the_goal_in_the_e1_half_plane():
    rng = np.random.default_rng(1)
    p = _unit(rng.normal(size=(200, 3)))
    d = 20 * rng.normal(size=(200, 3))
    e1, e2 = goal_aligned_frame(p, d, None)
    for v in (e1, e2):
        assert np.allclose(np.linalg.norm(v, axis=1), 1)
        assert np.allclose((v * p).sum(axis=1), 0, atol=1e-12)
    assert np.allclose((e1 * e2).sum(axis=1), 0, atol=1e-12)
    assert np.allclose(np.cross(p, e1), e2)
    off_axis = np.abs(_unit(d) * p).sum(axis=1) < math.cos(math.radians(2.0))
    assert off_axis.sum() > 190
    assert np.allclose((d * e2).sum(axis=1)[off_axis], 0, atol=1e-9)  # no e2 component
    assert ((d * e1).sum(axis=1)[off_axis] > 0).all()


def test_goal_aligned_frame_carries_e1_over_near_the_axis():
    p = np.array([[0.0, 0.0, 1.0]])
    prev = _unit([[1.0, 1.0, 0.0]])
    e1, _ = goal_aligned_frame(p, [[0.0, 0.0, 30.0]], prev)  # dead ahead: carried over
    assert np.allclose(e1, prev)
    e1, _ = goal_aligned_frame(p, [[0.0, 0.0, 30.0]], None)  # first step: fixed, finite
    assert np.isfinite(e1).all() and np.isclose(np.linalg.norm(e1), 1)


def test_frame_is_continuous_along_plus_z():
    """A robot flying along +z (heading wobbling by 1 mrad a step) through a still scene of
    cells: the goal-aligned frame and the image change a little from step to step, where the
    authors' atan2 frame rolls at random."""
    cells = (CellSpec((4.0, 0.0, 12.0), (0.0, 0.0, 1.0), 1.5),
             CellSpec((-3.0, 5.0, 20.0), (1.0, 0.0, 1.0), 2.0))
    world = World.from_specs(VesselSpec("free"), RbcSpec(cells=cells))
    rng = np.random.default_rng(3)
    p = np.array([[0.0, 0.0, 1.0]])
    r = np.zeros((1, 3))
    target = np.array([[0.0, 0.0, 200.0]])
    e1 = None
    rolls, authors_rolls, changed = [], [], []
    image = authors_e1 = None
    for _ in range(12):
        new_e1, e2 = goal_aligned_frame(p, target - r, e1)
        img = framed_images(world, r, p, new_e1, e2, rule="feasible")
        a1, _ = local_frame(p)
        if e1 is not None:
            rolls.append(math.acos(min(1.0, float((new_e1 * e1).sum()))))
            authors_rolls.append(math.acos(np.clip(float((a1 * authors_e1).sum()), -1, 1)))
            changed.append(int((img != image).sum()))
        e1, image, authors_e1 = new_e1, img, a1
        r = r + 0.5 * p
        p = _unit(p + 1e-3 * rng.normal(size=(1, 3)))
    assert max(rolls) < 0.01  # rad
    assert max(authors_rolls) > 0.5  # the atan2 frame jumps at the pole
    assert image.any() and max(changed) <= 0.05 * image.size


# --- training with every new option ----------------------------------------------------------

def test_residual_training_smoke(tmp_path):
    from planner.train.config import TrainConfig
    from planner.train.ddpg import Trainer

    cfg = TrainConfig.from_dict({
        "frame": "goal-aligned", "sensor_rule": "feasible", "action": "residual",
        "residual_scale": 0.5, "collision_cost": 0.02, "caps_temporal": 0.01,
        "actor_warmup": 2, "mirror": True, "environments": ["free", "occluded"],
        "n_robots": 4, "batch_size": 16, "learning_starts": 16, "total_updates": 6,
        "log_every": 3, "eval_every": 6, "max_steps": 20, "threads": 1,
    })
    trainer = Trainer(cfg, tmp_path / "run")
    out = trainer.run()
    assert out["updates"] == 6
    policy = load_policy(tmp_path / "run" / "policy.safetensors")
    assert (policy.frame, policy.sensor_rule, policy.base_law, policy.correction_bound) == (
        "goal-aligned", "feasible", "greedy", 0.5)
    ckpt_policy = load_policy(tmp_path / "run" / "checkpoint.pt")
    assert ckpt_policy.base_law == "greedy" and ckpt_policy.frame == "goal-aligned"
    row = trainer.log.last
    assert math.isfinite(row["slope_at_zero"]) and math.isfinite(row["eval_turn_per_step"])
    assert math.isfinite(row["turn_at_zero"])


def test_framed_mirror_flips_w1_and_keeps_frames_orthonormal():
    """The goal-aligned mirror reflects through the plane of p and e2 (w1, image axis 1, the
    goal's e1 entry change sign) and through z = 0 (w2, axis 2, the e2 entry, p_z)."""
    from planner.train.replay import Batch, mirror_framed

    rng = np.random.default_rng(5)
    n = 400
    p0, p1 = _unit(rng.normal(size=(n, 3))), _unit(rng.normal(size=(n, 3)))
    f0 = goal_aligned_frame(p0, rng.normal(size=(n, 3)), None)
    f1 = goal_aligned_frame(p1, rng.normal(size=(n, 3)), None)
    img = (rng.random((n, 5, 5, 5)) < 0.3).astype(np.uint8)
    goal = rng.normal(size=(n, 6)).astype(np.float32)
    goal[:, 3:], act = p0, rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    goal1 = goal.copy()
    goal1[:, 3:] = p1
    batch = Batch(img.copy(), goal.copy(), act.copy(), np.zeros(n, np.float32),
                  np.zeros(n, np.float32), img.copy(), goal1,
                  tuple(v.copy() for v in f0), tuple(v.copy() for v in f1))
    mirror_framed(batch, rng)
    flipped1 = batch.action[:, 0] == -act[:, 0]
    flipped2 = batch.action[:, 1] == -act[:, 1]
    assert 0.3 < flipped1.mean() < 0.7 and 0.3 < flipped2.mean() < 0.7
    assert np.array_equal(batch.img0[flipped1 & ~flipped2], img[flipped1 & ~flipped2][:, :, ::-1])
    assert np.array_equal(np.sign(batch.goal0[:, 1]), np.where(flipped1, -1, 1) * np.sign(goal[:, 1]))
    for e1, e2 in (batch.frame0, batch.frame1):
        assert np.allclose(np.linalg.norm(e1, axis=1), 1) and np.allclose((e1 * e2).sum(1), 0)
    e1, e2 = batch.frame1
    assert np.allclose(np.cross(batch.goal1[:, 3:].astype(float), e1), e2, atol=1e-6)


def test_train_exports_a_snapshot_with_its_card(tmp_path):
    """`microbot train --export`: the snapshot's network and stages as the policy file, the
    card beside it with the run's config, the training worlds and an evaluation table."""
    import json

    from typer.testing import CliRunner

    from microbot.main import app
    from planner.train.config import TrainConfig
    from planner.train.ddpg import Trainer

    cfg = TrainConfig.from_dict({
        "frame": "goal-aligned", "sensor_rule": "feasible", "action": "residual",
        "residual_base": "potential", "residual_scale": 0.8, "local_detour": "sensor",
        "environments": ["free", "occluded"], "n_robots": 4, "batch_size": 16,
        "learning_starts": 16, "total_updates": 4, "log_every": 2, "eval_every": 0,
        "max_steps": 20, "threads": 1, "snapshots": True})
    Trainer(cfg, tmp_path / "run").run()
    (snapshot,) = sorted((tmp_path / "run" / "snapshots").iterdir())
    evaluation = tmp_path / "eval.json"
    evaluation.write_text(json.dumps({"suites": [{"name": "free-8", "controller": "policy",
                                                  "runs": 40, "success_rate": 1.0,
                                                  "median_steps": 28, "time_ratio": 1.07}]}))
    runner = CliRunner()
    res = runner.invoke(app, ["train", "--export", str(snapshot), "--out", str(tmp_path / "m"),
                              "--evaluation", f"policy={evaluation}", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert [r["world"] for r in out["training_worlds"]] == ["free", "occluded"]
    exported, source = load_policy(out["policy"]), load_policy(snapshot)
    assert (exported.base_law, exported.correction_bound, exported.local_detour) == (
        "potential", 0.8, "sensor")
    for a, b in zip(exported.actor.state_dict().values(), source.actor.state_dict().values()):
        assert (a == b).all()
    card = (tmp_path / "m" / "MODEL_CARD.md").read_text()
    assert "local_detour: sensor" in card and "| free-8 | 40 | 100% |" in card
    # Fine-tuning starts from a policy file's network.
    start_cfg = TrainConfig.from_dict({**cfg.as_dict(), "init_policy": str(out["policy"]),
                                       "snapshots": False})
    from planner.train.agent import Agent

    agent = Agent.for_config(start_cfg)
    for a, b in zip(agent.actor.state_dict().values(), exported.actor.state_dict().values()):
        assert (a == b).all()
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps({"suites": [{"name": "free-8", "runs": "many"}]}))
    for args, words in [(["--export", str(tmp_path / "none.safetensors")], "no such snapshot"),
                        (["--export", str(snapshot), "--evaluation", f"x={broken}"],
                         "is not a whole number"),
                        (["--export", str(snapshot), "--evaluation", "nolabel"],
                         "expected LABEL=FILE")]:
        bad = runner.invoke(app, ["train", *args, "--out", str(tmp_path / "m2")])
        assert bad.exit_code == 2 and words in bad.stderr, bad.output
        assert not (tmp_path / "m2").exists()
    bad = runner.invoke(app, ["train", "--export", str(snapshot)])
    assert bad.exit_code == 2 and "give --out" in bad.stderr
