"""DDPG with hindsight experience replay and a distance curriculum (SI 3.3), read top to bottom.

One training iteration:

1. every robot observes (sensor image, goal input) and acts: ``a = clip(μ(s) + η_OU)``;
2. the simulator advances all robots one control step (Eq. 1, noise on);
3. a robot within ``success_radius`` of its goal, or out of steps, ends its episode; the
   episode goes to the replay memory whole, and the robot gets a new task whose start–goal
   distance is at most D(k), k the number of episodes begun so far;
4. ``updates_per_step`` gradient updates, each on a minibatch where a fraction ``her_ratio``
   of goals are replaced by positions reached later in the same episode:

       y      = r + γ (1 - done) Q'(s', μ'(s'))            target networks, no gradient
       L_Q    = mean (Q(s, a) - y)²                          critic
       L_μ    = -mean Q(s, μ(s))                             actor (critic held fixed)
       θ'     ← β θ + (1 - β) θ'                             both target networks

Speed (SPEC §10 measured ~5 updates/s for the plain layers): the trunks use the exact
binary-image fast path of :mod:`planner.local.networks`; the critic's image features of s
are computed once and serve both losses (the actor's gradient only needs the critic's head);
target networks run without gradients, normalising with their own batch's statistics.
"""

from __future__ import annotations

import copy
import dataclasses
import csv
import math
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch
import torch.nn.functional as F

from planner.config import RbcSpec, RobotSpec, VesselSpec, load_scene
from planner.errors import MicrobotError
from planner.geometry.world import World
from planner.local.networks import Actor, Critic
from planner.local.policy_io import save_policy
from planner.sim.dynamics import RobotState, Simulator
from planner.sim.sensor import Sensor, goal_vector
from planner.train.config import TrainConfig, curriculum_distance, network_config
from planner.train.replay import Batch, HindsightReplay
from planner.train.tasks import OrnsteinUhlenbeck, sample_tasks

#: The robot the policy is trained for (SPEC §1 defaults): v* = 100 a/τ, w*_max = 100 rad/τ.
TRAIN_ROBOT = RobotSpec()


def train_robot(cfg: TrainConfig) -> RobotSpec:
    """The training robot of a config: SPEC §1's, with the config's turn radius."""
    return dataclasses.replace(TRAIN_ROBOT, r_vw=cfg.robot_r_vw)


# =============================================================================================
# The agent: networks, optimisers and one update.


class Agent:
    """Actor, critic, their targets and optimisers."""

    def __init__(self, cfg: TrainConfig, device: str = "cpu"):
        self.cfg = cfg
        self.device = torch.device(device)
        net = network_config(cfg)
        self.actor = Actor(net).to(self.device)
        self.critic = Critic(net).to(self.device)
        # Target networks normalise with the statistics of their own batch (training mode),
        # never with running averages: in a world whose frames are all alike (free space has
        # empty frames) a batch-norm variance is ~0 and a lagging running mean, amplified by
        # 1/sqrt(eps), made the target critic answer > 1 everywhere and Q collapse to 1.
        # Momentum 0 keeps their forward passes from touching the running statistics, which
        # the soft update carries over from the online networks.
        self.actor_target = copy.deepcopy(self.actor).train()
        self.critic_target = copy.deepcopy(self.critic).train()
        for net in (self.actor_target, self.critic_target):
            for p in net.parameters():
                p.requires_grad_(False)
            for m in net.modules():
                if isinstance(m, torch.nn.BatchNorm3d):
                    m.momentum = 0.0
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr)
        self._actor_params = list(self.actor.parameters())
        self._critic_params = list(self.critic.parameters())
        self._critic_updates = 0

    def _tensor(self, x: np.ndarray, dtype=torch.float32) -> torch.Tensor:
        return torch.as_tensor(x, dtype=dtype, device=self.device)

    @torch.inference_mode()
    def act(self, images: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Deterministic actions μ(s) for a batch, (N, 2) in [-1, 1]."""
        self.actor.eval()
        a = self.actor(self._tensor(images, torch.uint8), self._tensor(goals))
        return a.cpu().numpy().astype(np.float64)

    def update(self, batch: Batch) -> dict[str, float]:
        cfg = self.cfg
        img0 = self._tensor(batch.img0, torch.uint8)
        img1 = self._tensor(batch.img1, torch.uint8)
        g0, g1 = self._tensor(batch.goal0), self._tensor(batch.goal1)
        action = self._tensor(batch.action)
        reward, done = self._tensor(batch.reward), self._tensor(batch.done)

        with torch.inference_mode():
            a_next = self.actor_target(img1, g1)
            if cfg.target_noise:
                noise = (torch.randn_like(a_next) * cfg.target_noise).clamp_(
                    -2.5 * cfg.target_noise, 2.5 * cfg.target_noise)
                a_next = (a_next + noise).clamp_(-1.0, 1.0)
            q_next = self.critic_target(img1, g1, a_next)
            # Rewards are 0/1 and reaching the goal ends the episode, so Q lies in [0, 1].
            target = (reward + cfg.gamma * (1.0 - done) * q_next).clamp_(0.0, 1.0)
        target = target.clone()

        self.actor.train()
        self.critic.train()
        features = self.critic.trunk(img0)
        q = self.critic.head(features, g0, action)
        critic_loss = F.mse_loss(q, target)
        self._critic_updates += 1
        if self._critic_updates % cfg.policy_delay:
            self.critic_opt.zero_grad(set_to_none=True)
            critic_loss.backward(inputs=self._critic_params)
            self.critic_opt.step()
            return {"critic_loss": float(critic_loss.detach()), "actor_loss": math.nan,
                    "q_mean": float(q.detach().mean())}
        pre = self.actor.preactivation(self.actor.trunk(img0), g0)
        pi = torch.tanh(pre)
        actor_loss = -self.critic.head(features.detach(), g0, pi).mean()
        if cfg.action_l2:
            actor_loss = actor_loss + cfg.action_l2 * pi.square().mean()
        if cfg.preactivation_l2:
            actor_loss = actor_loss + cfg.preactivation_l2 * pre.square().mean()

        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward(inputs=self._critic_params)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward(inputs=self._actor_params)
        self.critic_opt.step()
        self.actor_opt.step()
        self._soft_update(self.actor, self.actor_target)
        self._soft_update(self.critic, self.critic_target)
        return {
            "critic_loss": float(critic_loss.detach()),
            "actor_loss": float(actor_loss.detach()),
            "q_mean": float(q.detach().mean()),
        }

    @torch.no_grad()
    def _soft_update(self, online: torch.nn.Module, target: torch.nn.Module) -> None:
        beta = self.cfg.tau
        src = [t for t in online.state_dict().values() if t.is_floating_point()]
        dst = [t for t in target.state_dict().values() if t.is_floating_point()]
        torch._foreach_lerp_(dst, src, beta)

    def state_dict(self) -> dict[str, Any]:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.actor_target.load_state_dict(state["actor_target"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])


# =============================================================================================
# Training environments.


@dataclass
class TrainingWorld:
    """One training environment and the robots assigned to it."""

    name: str
    vessel: VesselSpec
    rbc: RbcSpec
    world: World
    sim: Simulator
    sensor: Sensor
    slots: np.ndarray  # robot indices
    episodes: int = 0
    generation: int = 0


def _make_world(name: str, vessel: VesselSpec, rbc: RbcSpec, cfg: TrainConfig) -> tuple:
    world = World.from_specs(vessel, rbc)
    return (world, Simulator(world, train_robot(cfg)),
            Sensor(world, cfg.sensor_width, cfg.sensor_pixel))


def build_worlds(cfg: TrainConfig) -> list[TrainingWorld]:
    worlds = []
    for i, name in enumerate(cfg.environments):
        if name == "free":
            vessel, rbc = VesselSpec("free"), RbcSpec()
        else:
            path = Path(name)
            if not path.exists():  # relative to the checkout, whatever the working folder
                path = Path(__file__).resolve().parents[2] / name
            scene = load_scene(path)
            vessel, rbc = scene.vessel, scene.rbc
        world, sim, sensor = _make_world(name, vessel, rbc, cfg)
        slots = np.arange(i, cfg.n_robots, len(cfg.environments))
        worlds.append(TrainingWorld(name, vessel, rbc, world, sim, sensor, slots))
    return worlds


# =============================================================================================
# The training loop.


LOG_COLUMNS = [
    "updates", "episodes", "env_steps", "wall_seconds", "curriculum_distance", "success_rate",
    "mean_steps", "critic_loss", "actor_loss", "q_mean", "updates_per_second", "eval_success",
]


class Trainer:
    """Runs DDPG + HER + curriculum, with checkpoints in ``out_dir``.

    Files written (atomically): ``checkpoint.pt`` (networks, optimisers, counters, RNG
    states), ``replay.npz`` (the replay memory), ``policy.safetensors`` (the current actor),
    ``log.csv`` and ``learning_curve.png``.
    """

    def __init__(self, cfg: TrainConfig, out_dir: Path, resume: Optional[Path] = None,
                 console=None):
        cfg.validate()
        if cfg.device == "cuda" and not torch.cuda.is_available():
            raise MicrobotError("--device cuda: no CUDA device is available here")
        torch.set_num_threads(cfg.threads)
        self.cfg = cfg
        self.robot = train_robot(cfg)  # the robot the policy learns to steer
        self.out = Path(out_dir)
        self.console = console
        seeds = np.random.SeedSequence(cfg.seed).spawn(4)
        self.task_rng, self.noise_rng, self.sim_rng, self.replay_rng = (
            np.random.default_rng(s) for s in seeds
        )
        torch.manual_seed(cfg.seed)
        self.agent = Agent(cfg, cfg.device)
        self.worlds = build_worlds(cfg)
        reach = 0.5 * cfg.sensor_width * cfg.sensor_pixel
        self.reach = reach
        self.replay = HindsightReplay(cfg.replay_size, cfg.sensor_width, reach, cfg.success_radius)
        self.updates = 0
        self.episodes = 0
        self.env_steps = 0
        self.wall_seconds = 0.0
        self.recent: list[tuple[bool, int]] = []  # (success, steps) of recent episodes
        self.losses: list[dict[str, float]] = []
        if resume is not None:
            self._load(resume)
        n = cfg.n_robots
        self.state = RobotState.create(np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0], (n, 1)))
        self.goals = np.zeros((n, 3))
        self.steps = np.zeros(n, dtype=np.int64)
        self.ou = OrnsteinUhlenbeck(n, 2, cfg.ou_mean, cfg.ou_sigma, cfg.ou_theta)
        self.buffers: list[dict[str, list]] = [self._empty_buffer() for _ in range(n)]
        self.images = np.zeros((n,) + (cfg.sensor_width,) * 3, dtype=np.uint8)
        # Robots get their first tasks when stepping starts, so that a freshly loaded
        # checkpoint is exactly the saved state (in-flight episodes are not saved).
        self._started = False

    # --- tasks --------------------------------------------------------------------------------

    @staticmethod
    def _empty_buffer() -> dict[str, list]:
        return {k: [] for k in ("img0", "pos0", "ori0", "action", "img1", "pos1", "ori1")}

    def _reset(self, w: TrainingWorld, slots: np.ndarray) -> None:
        if not len(slots):
            return
        cfg = self.cfg
        if cfg.reseed_every and w.rbc.volume_fraction > 0 and w.episodes >= cfg.reseed_every * (
            w.generation + 1
        ):
            w.generation += 1
            rbc = RbcSpec(w.rbc.volume_fraction, w.rbc.scale, w.rbc.seed + 7919 * w.generation)
            w.world, w.sim, w.sensor = _make_world(w.name, w.vessel, rbc, cfg)
            slots = w.slots  # a new world: every robot in it starts afresh
            for s in slots:
                self.buffers[s] = self._empty_buffer()
        distance = curriculum_distance(cfg, self.episodes)
        start, heading, goal = sample_tasks(
            w.world, len(slots), distance, cfg.min_distance, self.task_rng
        )
        self.state.positions[slots] = start
        self.state.orientations[slots] = heading
        self.goals[slots] = goal
        self.steps[slots] = 0
        self.ou.reset(slots)
        self.images[slots] = w.sensor.images(start, heading)
        self.episodes += len(slots)
        w.episodes += len(slots)

    # --- one control step of every robot -------------------------------------------------------

    def _env_step(self) -> None:
        cfg = self.cfg
        if not self._started:
            for w in self.worlds:
                self._reset(w, w.slots)
            self._started = True
        pos0 = self.state.positions.copy()
        ori0 = self.state.orientations.copy()
        img0 = self.images.copy()
        goal_in = goal_vector(pos0, ori0, self.goals, self.reach)
        action = np.clip(self.agent.act(img0, goal_in) + self.ou.sample(self.noise_rng), -1, 1)
        if cfg.random_action_prob:
            explore = self.noise_rng.random(cfg.n_robots) < cfg.random_action_prob
            action[explore] = self.noise_rng.uniform(-1, 1, (int(explore.sum()), 2))
        for w in self.worlds:
            sub = RobotState(
                self.state.positions[w.slots], self.state.orientations[w.slots],
                np.zeros(len(w.slots), dtype=np.int64),
            )
            w.sim.step(sub, action[w.slots], self.sim_rng)
            self.state.positions[w.slots] = sub.positions
            self.state.orientations[w.slots] = sub.orientations
            self.images[w.slots] = w.sensor.images(sub.positions, sub.orientations)
        self.steps += 1
        self.env_steps += 1
        for i in range(cfg.n_robots):
            b = self.buffers[i]
            b["img0"].append(img0[i]); b["pos0"].append(pos0[i]); b["ori0"].append(ori0[i])
            b["action"].append(action[i]); b["img1"].append(self.images[i].copy())
            b["pos1"].append(self.state.positions[i].copy())
            b["ori1"].append(self.state.orientations[i].copy())
        dist = np.linalg.norm(self.state.positions - self.goals, axis=1)
        success = dist <= cfg.success_radius
        ended = success | (self.steps >= cfg.max_steps)
        for w in self.worlds:
            finished = w.slots[ended[w.slots]]
            for i in finished:
                b = self.buffers[i]
                self.replay.add_episode(
                    np.stack(b["img0"]), np.stack(b["pos0"]), np.stack(b["ori0"]),
                    np.stack(b["action"]), np.stack(b["img1"]), np.stack(b["pos1"]),
                    np.stack(b["ori1"]), self.goals[i],
                )
                self.recent.append((bool(success[i]), int(self.steps[i])))
                self.buffers[i] = self._empty_buffer()
            self._reset(w, finished)
        del self.recent[:-400]

    # --- the loop -----------------------------------------------------------------------------

    def run(self) -> dict[str, Any]:
        cfg = self.cfg
        self.out.mkdir(parents=True, exist_ok=True)
        started = time.perf_counter()
        wall0 = self.wall_seconds
        last_ckpt = started
        credit = 0.0
        interrupted = False
        previous = signal.getsignal(signal.SIGTERM)
        signal.signal(signal.SIGTERM, _raise_interrupt)
        progress = _progress(self.console, cfg.total_updates, self.updates)
        window_t, window_u = started, self.updates
        try:
            with progress as bar:
                task = bar.add_task("training", total=cfg.total_updates, completed=self.updates,
                                    info="")
                while self.updates < cfg.total_updates:
                    self._env_step()
                    if len(self.replay) < max(cfg.learning_starts, cfg.batch_size):
                        continue
                    credit += cfg.updates_per_step
                    while credit >= 1.0 and self.updates < cfg.total_updates:
                        credit -= 1.0
                        batch = self.replay.sample(cfg.batch_size, cfg.her_ratio, self.replay_rng,
                                                   mirror=cfg.mirror)
                        self.losses.append(self.agent.update(batch))
                        self.updates += 1
                        if self.updates % cfg.log_every == 0:
                            now = time.perf_counter()
                            rate = (self.updates - window_u) / max(now - window_t, 1e-9)
                            window_t, window_u = now, self.updates
                            self.wall_seconds = wall0 + now - started
                            row = self._log_row(rate)
                            bar.update(task, completed=self.updates, info=(
                                f"success {row['success_rate']:.2f}  "
                                f"D {row['curriculum_distance']:.1f} a  {rate:.1f} upd/s"))
                    now = time.perf_counter()
                    self.wall_seconds = wall0 + now - started
                    if now - last_ckpt >= cfg.checkpoint_every:
                        self.save()
                        last_ckpt = now
                    if cfg.time_budget and now - started >= cfg.time_budget:
                        break
        except KeyboardInterrupt:
            interrupted = True
        finally:
            signal.signal(signal.SIGTERM, previous)
            self.wall_seconds = wall0 + time.perf_counter() - started
            self.save()
        return {
            "updates": self.updates,
            "episodes": self.episodes,
            "env_steps": self.env_steps,
            "wall_seconds": round(self.wall_seconds, 1),
            "success_rate": self._success_rate(),
            "interrupted": interrupted,
            "outputs": {k: str(self.out / v) for k, v in _OUTPUTS.items()},
        }

    def evaluate(self, per_world: int = 16, distance: float = 12.0) -> float:
        """Success rate of the deterministic actor (no exploration noise, Brownian noise on)
        on fixed tasks ``distance`` away in every training world: the same tasks each call,
        so successive evaluations compare."""
        rng = np.random.default_rng(2022)
        reached, total = 0, 0
        for w in self.worlds:
            start, heading, goal = sample_tasks(w.world, per_world, distance, distance, rng)
            state = RobotState.create(start, heading)
            done = np.zeros(per_world, dtype=bool)
            for _ in range(self.cfg.max_steps):
                img = w.sensor.images(state.positions, state.orientations)
                g = goal_vector(state.positions, state.orientations, goal, self.reach)
                w.sim.step(state, self.agent.act(img, g), rng)
                done |= np.linalg.norm(state.positions - goal, axis=1) <= self.cfg.success_radius
                if done.all():
                    break
            reached += int(done.sum())
            total += per_world
        return reached / total

    def _success_rate(self) -> float:
        recent = self.recent[-200:]
        return float(np.mean([s for s, _ in recent])) if recent else 0.0

    def _log_row(self, rate: float) -> dict[str, float]:
        recent = self.recent[-200:]
        losses = self.losses[-self.cfg.log_every:]
        self.losses = []
        steps = [n for s, n in recent if s]
        row = {
            "updates": self.updates,
            "episodes": self.episodes,
            "env_steps": self.env_steps,
            "wall_seconds": round(self.wall_seconds, 1),
            "curriculum_distance": round(curriculum_distance(self.cfg, self.episodes), 3),
            "success_rate": round(self._success_rate(), 4),
            "mean_steps": round(float(np.mean(steps)), 2) if steps else math.nan,
            "critic_loss": float(np.mean([x["critic_loss"] for x in losses])),
            "actor_loss": float(np.nanmean([x["actor_loss"] for x in losses])),
            "q_mean": float(np.mean([x["q_mean"] for x in losses])),
            "updates_per_second": round(rate, 2),
            "eval_success": math.nan,
        }
        if self.cfg.eval_every and self.updates % self.cfg.eval_every == 0:
            row["eval_success"] = round(self.evaluate(), 4)
        path = self.out / "log.csv"
        new = not path.exists()
        with open(path, "a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=LOG_COLUMNS)
            if new:
                writer.writeheader()
            writer.writerow(row)
        return row

    # --- checkpoints --------------------------------------------------------------------------

    def checkpoint_state(self) -> dict[str, Any]:
        return {
            "format": "microbot-checkpoint",
            "config": self.cfg.as_dict(),
            "robot": {"v_sp": self.robot.v_sp, "w_max": self.robot.w_max},
            "updates": self.updates,
            "episodes": self.episodes,
            "env_steps": self.env_steps,
            "wall_seconds": self.wall_seconds,
            "recent": [[int(s), int(n)] for s, n in self.recent],
            "world_episodes": [[w.episodes, w.generation] for w in self.worlds],
            "rng": {
                name: _rng_state(getattr(self, name))
                for name in ("task_rng", "noise_rng", "sim_rng", "replay_rng")
            },
            "torch_rng": torch.get_rng_state(),
            **self.agent.state_dict(),
        }

    def save(self) -> None:
        from planner.util.atomic import atomic_path

        self.out.mkdir(parents=True, exist_ok=True)
        # Replay first: a checkpoint on disk never points past the memory saved with it.
        self.replay.save(self.out / "replay.npz")
        with atomic_path(self.out / "checkpoint.pt") as tmp:
            torch.save(self.checkpoint_state(), tmp)
        save_policy(
            self.out / "policy.safetensors", self.agent.actor, self.cfg.sensor_pixel,
            self.robot.v_sp, self.robot.w_max, self.cfg.success_radius,
            info={"updates": self.updates, "episodes": self.episodes,
                  "wall_seconds": round(self.wall_seconds, 1)},
        )
        try:
            from planner.io.plots import plot_learning_curve

            if (self.out / "log.csv").exists():
                plot_learning_curve(self.out / "log.csv", self.out / "learning_curve.png")
        except Exception:  # a picture must never cost a checkpoint
            pass

    def _load(self, path: Path) -> None:
        import pickle

        path = Path(path)
        if path.is_dir():
            path = path / "checkpoint.pt"
        try:
            ckpt = torch.load(path, map_location=self.agent.device, weights_only=True)
        except FileNotFoundError:
            raise MicrobotError(f"--resume {path}: no such checkpoint") from None
        except (pickle.UnpicklingError, RuntimeError, EOFError, OSError) as exc:
            raise MicrobotError(f"--resume {path}: not a readable checkpoint ({exc})") from None
        if not isinstance(ckpt, dict) or ckpt.get("format") != "microbot-checkpoint":
            raise MicrobotError(f"--resume {path}: not a microbot training checkpoint")
        saved = ckpt["config"]
        for key in ("sensor_width", "conv1_filters", "conv2_filters", "goal_units",
                    "merge_units"):
            if saved.get(key) != getattr(self.cfg, key):
                raise MicrobotError(
                    f"--resume {path}: checkpoint has {key} {saved.get(key)}, the config "
                    f"{getattr(self.cfg, key)}"
                )
        self.agent.load_state_dict(ckpt)
        self.updates = int(ckpt["updates"])
        self.episodes = int(ckpt["episodes"])
        self.env_steps = int(ckpt["env_steps"])
        self.wall_seconds = float(ckpt["wall_seconds"])
        self.recent = [(bool(s), int(n)) for s, n in ckpt["recent"]]
        for w, (episodes, generation) in zip(self.worlds, ckpt["world_episodes"]):
            w.episodes, w.generation = int(episodes), int(generation)
            if generation:
                rbc = RbcSpec(w.rbc.volume_fraction, w.rbc.scale, w.rbc.seed + 7919 * generation)
                w.world, w.sim, w.sensor = _make_world(w.name, w.vessel, rbc, self.cfg)
        for name, state in ckpt["rng"].items():
            getattr(self, name).bit_generator.state = state
        torch.set_rng_state(ckpt["torch_rng"])
        replay = path.parent / "replay.npz"
        if replay.exists():
            try:
                self.replay.load(replay)
            except ValueError as exc:
                raise MicrobotError(f"--resume {replay}: {exc}") from None


_OUTPUTS = {
    "checkpoint": "checkpoint.pt", "replay": "replay.npz", "policy": "policy.safetensors",
    "log": "log.csv", "learning_curve": "learning_curve.png",
}


def _rng_state(rng: np.random.Generator) -> dict:
    return rng.bit_generator.state


def _raise_interrupt(signum, frame):  # SIGTERM behaves like Ctrl-C: checkpoint, then stop
    raise KeyboardInterrupt


def _progress(console, total: int, done: int):
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    return Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TimeElapsedColumn(), TimeRemainingColumn(), TextColumn("{task.fields[info]}"),
        console=console, transient=False, disable=console is None,
    )
