"""Stable-Baselines3 DDPG + HER against microbot's trainer on one free-space task (issue 15).

Both learn the task of ``benchmarks/sb3_free_space.yaml`` — free space, goals 2–12 a away,
success within 2 a in 30 control steps — with the SI 3.1 networks, 32 robots (SB3: 32 envs)
stepped together and one gradient update per control step:

- **microbot**: :class:`planner.train.ddpg.Trainer` (what ``microbot train --config`` runs)
  with that file as it stands: the shipped policy's recipe (``models/train-config.yaml``);
- **SB3**: ``DDPG("MultiInputPolicy", ...)`` on 32 ``gym.make("microbot/GoalNav-v0", ...)``
  envs with ``HerReplayBuffer`` ('future', k = 4) and
  :func:`planner.train.sb3.sensor_policy_kwargs`, given the file's batch size, γ, τ, replay
  size, learning starts and OU noise, and one learning rate for both networks (SB3 has one:
  the critic's). microbot's pre-activation penalty, mirrored transitions, ε-random actions,
  and its target networks that normalise with their own batch (SB3's use running averages)
  have no SB3 counterpart.

Every ``--eval-every`` updates each deterministic actor drives the same 200 fixed tasks (same
starts, headings, goals and Brownian noise seed; success = within the radius at any of the 30
steps) twice: with batch norm in inference mode (running averages, as both libraries deploy an
actor) and normalising with the batch of evaluation frames (as microbot's target networks do;
in free space every frame is empty, so that is each frame's own statistics). The success of
recent training episodes (noisy actor; microbot: last 200, SB3: last 100) is logged too.
Seconds per update = training wall time (environment steps included, evaluations
excluded) divided by updates. The two run side by side as two processes, one torch and one
numba thread each, so that they share the machine's load alike.

    .venv/bin/python benchmarks/bench_sb3.py [--updates 3000] [--eval-every 500]
                                             [--sb3-batch-statistics]

Writes ``benchmarks/sb3_vs_microbot.png`` and ``benchmarks/sb3_vs_microbot.json`` (with
``--sb3-batch-statistics``, SB3's extractor normalising with batch statistics:
``sb3_vs_microbot_batch_statistics.*``) and prints the table (markdown).
"""

from __future__ import annotations

import os

# numba's OpenMP threads spin after each parallel kernel and starve torch on a small machine
# (a 30x slower update measured on 2 cores): one numba thread, set before numba loads.
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
CONFIG = HERE / "sb3_free_space.yaml"
EVAL_TASKS, EVAL_SEED = 200, 2022


def load_config(path: Path):
    from planner.train.config import TrainConfig

    return TrainConfig.load(path)


def task_kwargs(cfg) -> dict:
    """GoalNav keyword arguments of the config's task (free space, fixed D)."""
    return dict(scene="free", max_distance=cfg.curriculum_scale * cfg.curriculum_end,
                min_distance=cfg.min_distance, success_radius=cfg.success_radius,
                max_steps=cfg.max_steps, sensor_width=cfg.network.sensor_width,
                sensor_pixel=cfg.sensor_pixel)


class Evaluator:
    """Success rate of a deterministic policy on fixed free-space tasks."""

    def __init__(self, cfg):
        from planner.config import RobotSpec, VesselSpec
        from planner.geometry.world import World
        from planner.sim.dynamics import Simulator
        from planner.sim.sensor import Sensor
        from planner.train.tasks import sample_tasks

        kw = task_kwargs(cfg)
        world = World.build(VesselSpec("free"))
        self.sim = Simulator(world, RobotSpec())
        self.sensor = Sensor(world, kw["sensor_width"], kw["sensor_pixel"])
        self.tasks = sample_tasks(world, EVAL_TASKS, kw["max_distance"], kw["min_distance"],
                                  np.random.default_rng(EVAL_SEED))
        self.radius, self.max_steps = kw["success_radius"], kw["max_steps"]

    def __call__(self, act) -> float:
        """``act(images (N, W, W, W) uint8, positions, orientations, goals) -> (N, 2)``."""
        from planner.sim.dynamics import RobotState

        start, heading, goal = self.tasks
        state = RobotState.create(start.copy(), heading.copy())
        rng = np.random.default_rng(EVAL_SEED + 1)
        done = np.zeros(len(start), bool)
        for _ in range(self.max_steps):
            images = self.sensor.images(state.positions, state.orientations)
            actions = act(images, state.positions, state.orientations, goal)
            self.sim.step(state, np.asarray(actions, np.float64), rng)
            done |= np.linalg.norm(state.positions - goal, axis=1) <= self.radius
            if done.all():
                break
        return float(done.mean())


@contextlib.contextmanager
def batch_statistics(*nets):
    """Batch-norm layers normalise with the batch's own statistics and leave their running
    averages alone (training mode, momentum 0), as microbot's target networks do. The whole
    network goes to training mode: the trunk's fast path reads its own flag."""
    import torch

    modules = [m for net in nets for m in net.modules()]
    saved = [(m, m.training, getattr(m, "momentum", None)) for m in modules]
    for m in modules:
        m.training = True
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.momentum = 0.0
    try:
        with torch.no_grad():
            yield
    finally:
        for m, training, momentum in saved:
            m.training = training
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                m.momentum = momentum


def run_microbot(config: Path, updates: int, eval_every: int) -> dict:
    import torch

    from planner.sim.sensor import goal_vector
    from planner.train.ddpg import Trainer

    cfg = load_config(config)
    cfg.total_updates = updates
    evaluate = Evaluator(cfg)
    curve: list[tuple[int, float]] = []
    batch_curve: list[tuple[int, float]] = []
    eval_seconds = 0.0
    with tempfile.TemporaryDirectory() as out:
        trainer = Trainer(cfg, Path(out))
        torch.set_num_threads(1)

        def act(images, positions, orientations, goals):
            return trainer.agent.act(images, goal_vector(positions, orientations, goals,
                                                         trainer.reach))

        def act_batch(images, positions, orientations, goals):
            actor = trainer.agent.actor
            goal_in = goal_vector(positions, orientations, goals, trainer.reach)
            with batch_statistics(actor):
                return actor(torch.from_numpy(images), torch.from_numpy(goal_in)).numpy()

        def progress(done: int, info: str) -> None:
            nonlocal eval_seconds
            if done % eval_every == 0 and (not curve or curve[-1][0] != done):
                t0 = time.perf_counter()
                curve.append((done, evaluate(act)))
                batch_curve.append((done, evaluate(act_batch)))
                eval_seconds += time.perf_counter() - t0
                print(f"microbot {done:6d} updates: success {curve[-1][1]:.3f} "
                      f"(batch statistics {batch_curve[-1][1]:.3f})", flush=True)

        result = trainer.run(progress=progress)
        with open(Path(out) / "log.csv") as fh:
            rows = list(csv.DictReader(fh))
    wall = result["wall_seconds"] - eval_seconds
    success = [(int(r["updates"]), float(r["success_rate"])) for r in rows
               if int(r["updates"]) % eval_every == 0]
    return {"name": "microbot", "updates": result["updates"], "env_steps":
            result["env_steps"] * cfg.n_robots, "train_seconds": wall,
            "seconds_per_update": wall / max(result["updates"], 1), "curve": curve,
            "batch_curve": batch_curve, "train_success": success}


def run_sb3(config: Path, updates: int, eval_every: int, batch_stats: bool = False) -> dict:
    import gymnasium as gym
    import torch
    from stable_baselines3 import DDPG, HerReplayBuffer
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.noise import (OrnsteinUhlenbeckActionNoise,
                                                VectorizedActionNoise)

    from planner.train.sb3 import sensor_policy_kwargs

    cfg = load_config(config)
    torch.set_num_threads(1)
    evaluate = Evaluator(cfg)
    n, g = cfg.n_robots, int(cfg.updates_per_step)
    assert g == cfg.updates_per_step >= 1, "SB3 takes whole gradient steps per env step"
    env = make_vec_env(gym.make, n_envs=n, seed=cfg.seed,
                       env_kwargs=dict(id="microbot/GoalNav-v0", **task_kwargs(cfg)))
    k = round(cfg.her_ratio / (1.0 - cfg.her_ratio))  # HER ratio 0.8 = 4 relabels per goal
    noise = OrnsteinUhlenbeckActionNoise(np.full(2, cfg.ou_mean), np.full(2, cfg.ou_sigma),
                                         theta=cfg.ou_theta)
    model = DDPG(
        "MultiInputPolicy", env, learning_rate=cfg.critic_lr, buffer_size=cfg.replay_size,
        learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, tau=cfg.tau,
        gamma=cfg.gamma, train_freq=1, gradient_steps=g,
        action_noise=VectorizedActionNoise(noise, n),
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=k, goal_selection_strategy="future"),
        policy_kwargs=sensor_policy_kwargs(env.envs[0], batch_statistics=batch_stats),
        seed=cfg.seed, verbose=0,
    )
    w = cfg.network.sensor_width

    def act(images, positions, orientations, goals):
        obs = {"observation": np.concatenate(
            [images.reshape(len(images), w**3), orientations], axis=1).astype(np.float32),
            "achieved_goal": positions, "desired_goal": goals}
        return model.predict(obs, deterministic=True)[0]

    def act_batch(images, positions, orientations, goals):
        obs = {"observation": np.concatenate(
            [images.reshape(len(images), w**3), orientations], axis=1).astype(np.float32),
            "achieved_goal": positions, "desired_goal": goals}
        tensors, _ = model.policy.obs_to_tensor(obs)
        with batch_statistics(model.actor):
            return model.actor(tensors).cpu().numpy()  # tanh output: the [-1, 1]² action

    # SB3 trains after every vector step once it has seen more than learning_starts
    # transitions: the first update comes at vector step s0, then g per step.
    s0 = cfg.learning_starts // n + 1

    def timesteps_for(target: int) -> int:
        return n * (s0 - 1 + -(-target // g))

    curve, batch_curve = [(0, evaluate(act))], [(0, evaluate(act_batch))]
    print(f"sb3      {0:6d} updates: success {curve[-1][1]:.3f}", flush=True)
    train_seconds = 0.0
    success: list[tuple[int, float]] = []
    while model._n_updates < updates:
        target = min(model._n_updates + eval_every, updates)
        t0 = time.perf_counter()
        model.learn(timesteps_for(target) - model.num_timesteps,
                    reset_num_timesteps=not model.num_timesteps)
        train_seconds += time.perf_counter() - t0
        curve.append((int(model._n_updates), evaluate(act)))
        batch_curve.append((int(model._n_updates), evaluate(act_batch)))
        if model.ep_success_buffer:
            success.append((int(model._n_updates), float(np.mean(model.ep_success_buffer))))
        print(f"sb3      {curve[-1][0]:6d} updates: success {curve[-1][1]:.3f} "
              f"(batch statistics {batch_curve[-1][1]:.3f})", flush=True)
    return {"name": "sb3", "batch_statistics": batch_stats,
            "updates": int(model._n_updates), "env_steps": int(model.num_timesteps),
            "train_seconds": train_seconds,
            "seconds_per_update": train_seconds / max(model._n_updates, 1), "curve": curve,
            "batch_curve": batch_curve, "train_success": success}


def plot(results: list[dict], path: Path, updates: int, config: Path) -> None:
    """Success against updates (left) and against training seconds (right), both trainers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (by_update, by_time) = plt.subplots(1, 2, figsize=(11, 4.6), sharey=True)
    style = {"microbot": ("tab:blue", "microbot trainer"), "sb3": ("tab:orange", "SB3 DDPG + HER")}
    for r in results:
        colour, name = style[r["name"]]
        if r.get("batch_statistics"):
            name += ", extractor with batch statistics"
        u, s = (np.array(v, float) for v in zip(*r["batch_curve"]))
        by_update.plot(u, s, "o-", color=colour, label=f"{name}: batch statistics")
        by_time.plot(u * r["seconds_per_update"], s, "o-", color=colour,
                     label=f"{name} ({r['seconds_per_update']:.3f} s/update)")
        u, s = zip(*r["curve"])
        by_update.plot(u, s, "s:", color=colour, label=f"{name}: running averages (eval mode)")
        if r["train_success"]:
            u, s = zip(*r["train_success"])
            by_update.plot(u, s, "--", color=colour, alpha=0.6,
                           label=f"{name}: training episodes (noisy actor)")
    by_update.set_xlabel("gradient updates")
    by_update.set_xlim(0, updates)
    by_time.set_xlabel("training wall time, s (evaluations excluded)")
    by_update.set_ylabel(f"success, deterministic actor, {EVAL_TASKS} fixed tasks")
    by_update.set_ylim(-0.02, 1.02)
    for ax in (by_update, by_time):
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=7)
    kw = task_kwargs(load_config(config))
    fig.suptitle(f"Free space, goals {kw['min_distance']:g}–{kw['max_distance']:g} a away, "
                 f"success within {kw['success_radius']:g} a in {kw['max_steps']} steps; "
                 "SI 3.1 networks; batch norm with the batch's statistics or running averages",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def table(results: list[dict]) -> str:
    rows = ["| trainer | updates | transitions | success, batch statistics | "
            "success, running averages (eval mode) | training episodes (noisy) | "
            "s per update |", "|---|---|---|---|---|---|---|"]
    for r in results:
        batch, deployed = r["batch_curve"][-1][1], r["curve"][-1][1]
        train = f"{r['train_success'][-1][1]:.3f}" if r["train_success"] else "—"
        name = r["name"] + (" (batch_statistics=True)" if r.get("batch_statistics") else "")
        rows.append(f"| {name} | {r['updates']} | {r['env_steps']} | {batch:.3f} | "
                    f"{deployed:.3f} | {train} | {r['seconds_per_update']:.3f} |")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=3000)
    ap.add_argument("--eval-every", type=int, default=500)
    ap.add_argument("--config", type=Path, default=CONFIG, help="the task and hyperparameters")
    ap.add_argument("--sb3-batch-statistics", action="store_true",
                    help="SB3's extractor normalises with batch statistics (SensorExtractor "
                    "batch_statistics=True) instead of running averages")
    ap.add_argument("--only", choices=["microbot", "sb3"], help=argparse.SUPPRESS)
    ap.add_argument("--json", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=HERE)
    args = ap.parse_args()
    if args.only:  # one side, in a child process
        if args.only == "microbot":
            result = run_microbot(args.config, args.updates, args.eval_every)
        else:
            result = run_sb3(args.config, args.updates, args.eval_every,
                             args.sb3_batch_statistics)
        args.json.write_text(json.dumps(result))
        return
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        children = []
        for name in ("microbot", "sb3"):
            path = Path(tmp) / f"{name}.json"
            cmd = [sys.executable, __file__, "--only", name, "--json", str(path),
                   "--updates", str(args.updates), "--eval-every", str(args.eval_every),
                   "--config", str(args.config)]
            if args.sb3_batch_statistics:
                cmd.append("--sb3-batch-statistics")
            children.append((subprocess.Popen(cmd), path))
        for proc, _ in children:
            if proc.wait():
                raise SystemExit(f"a benchmark process failed (exit {proc.returncode})")
        results = [json.loads(path.read_text()) for _, path in children]
    args.out.mkdir(parents=True, exist_ok=True)
    stem = "sb3_vs_microbot" + ("_batch_statistics" if args.sb3_batch_statistics else "")
    plot(results, args.out / f"{stem}.png", args.updates, args.config)
    (args.out / f"{stem}.json").write_text(json.dumps(
        {"config": args.config.name, "updates": args.updates, "eval_every": args.eval_every,
         "eval_tasks": EVAL_TASKS, "wall_seconds": round(time.perf_counter() - started, 1),
         "results": results}, indent=1))
    print(table(results))


if __name__ == "__main__":
    main()
