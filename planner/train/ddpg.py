"""DDPG with hindsight experience replay and a distance curriculum (SI 3.3), read top to bottom.

One training iteration:

1. **rollout** (:mod:`planner.train.rollout`): every robot of the batch acts with the noisy
   actor and the simulator advances them all one control step; a finished episode goes to the
   replay memory whole and its robot gets a new task at most D(k) away;
2. once the memory holds ``max(learning_starts, batch_size)`` transitions,
   ``updates_per_step`` **updates** (:func:`planner.train.update.ddpg_update`), each on a
   minibatch where a fraction ``her_ratio`` of goals are replaced by positions reached later
   in the same episode (:mod:`planner.train.replay`);
3. every ``log_every`` updates a **log row** (and every ``eval_every`` an evaluation of the
   deterministic actor; :mod:`planner.train.logbook`); every ``checkpoint_every`` seconds,
   at the end, on Ctrl-C and on SIGTERM a **checkpoint** (:mod:`planner.train.checkpoint`).

Four numpy streams spawned from the seed (tasks, exploration, Brownian noise, replay
sampling) and torch's generator (initial weights, target smoothing) make a run repeatable bit
for bit, across a checkpoint and ``--resume`` too.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
import torch

from planner.errors import MicrobotError
from planner.train.agent import Agent
from planner.train.checkpoint import (FORMAT, OUTPUTS, check_network, clear_temporaries,
                                      load_replay, read_checkpoint, restore_rngs, rng_states,
                                      write_run)
from planner.train.config import TrainConfig
from planner.train.logbook import (LOG_COLUMNS, TrainingLog, evaluate, slope_at_zero,
                                   success_rate, turn_at_zero)
from planner.train.replay import HindsightReplay
from planner.train.rollout import Rollout, build_worlds, train_robot
from planner.train.update import ddpg_update

__all__ = ["Trainer", "Agent", "LOG_COLUMNS"]

#: ``progress(updates, info)``: called after every update (and while the memory fills).
Progress = Callable[[int, str], None]


class Trainer:
    """Runs DDPG + HER + curriculum, with checkpoints in ``out_dir``.

    Parameters
    ----------
    cfg : TrainConfig
    out_dir : Path
        The run folder: ``checkpoint.pt``, ``replay.npz``, ``policy.safetensors`` and
        ``log.csv``, each written atomically.
    resume : Path, optional
        A checkpoint or run folder to continue from.
    after_save : callable, optional
        ``after_save(out_dir)`` after every checkpoint, e.g. to draw the learning curve.
    """

    def __init__(self, cfg: TrainConfig, out_dir: Path, resume: Optional[Path] = None,
                 after_save: Optional[Callable[[Path], None]] = None):
        cfg.validate()
        if cfg.device == "cuda" and not torch.cuda.is_available():
            raise MicrobotError("--device cuda: no CUDA device is available here")
        torch.set_num_threads(cfg.threads)
        self.cfg = cfg
        self.robot = train_robot(cfg)  # the robot the policy learns to steer
        self.out = Path(out_dir)
        self.after_save = after_save
        seeds = np.random.SeedSequence(cfg.seed).spawn(4)
        self.rngs = dict(zip(("task_rng", "noise_rng", "sim_rng", "replay_rng"),
                             (np.random.default_rng(s) for s in seeds)))
        torch.manual_seed(cfg.seed)
        self.agent = Agent.for_config(cfg)
        self.worlds = build_worlds(cfg)
        self.reach = 0.5 * cfg.network.sensor_width * cfg.sensor_pixel
        self.replay = HindsightReplay(cfg.replay_size, cfg.network.sensor_width, self.reach,
                                      cfg.success_radius, frame=cfg.frame,
                                      collision_cost=cfg.collision_cost)
        self.rollout = Rollout(cfg, self.worlds, self.replay, self.rngs["task_rng"],
                               self.rngs["noise_rng"], self.rngs["sim_rng"])
        self.log = TrainingLog(self.out / OUTPUTS["log"], cfg)
        self.updates = 0
        self.wall_seconds = 0.0
        self._logged_at = -1  # updates at the last log row
        if resume is not None:
            self.resume(resume)

    # --- counters of the rollout, for reading ---------------------------------------------------

    @property
    def episodes(self) -> int:
        return self.rollout.episodes

    @property
    def env_steps(self) -> int:
        return self.rollout.env_steps

    @property
    def recent(self) -> list[tuple[bool, int]]:
        return self.rollout.recent

    # --- the loop -----------------------------------------------------------------------------

    def run(self, progress: Optional[Progress] = None) -> dict[str, Any]:
        """Train until ``total_updates``, the time budget, Ctrl-C or SIGTERM; checkpoint.

        Parameters
        ----------
        progress : callable, optional
            ``progress(updates, info)`` after every update, ``info`` a one-line summary of
            the last log row (or of the replay memory filling up).

        Returns
        -------
        dict
            Counters, wall time (s), recent success rate, whether interrupted, and the
            files of the run folder that exist.
        """
        cfg = self.cfg
        report = progress or (lambda updates, info: None)
        self.out.mkdir(parents=True, exist_ok=True)
        clear_temporaries(self.out)
        started = time.perf_counter()
        wall0 = self.wall_seconds
        last_ckpt = started
        window = (started, self.updates)  # start of the current log interval
        need = max(cfg.learning_starts, cfg.batch_size)
        credit = 0.0
        info = ""
        interrupted = False
        previous = signal.getsignal(signal.SIGTERM)
        signal.signal(signal.SIGTERM, _raise_interrupt)
        report(self.updates, info)
        try:
            while self.updates < cfg.total_updates:
                self.rollout.step(self.agent.act)
                if len(self.replay) >= need:
                    credit += cfg.updates_per_step
                    while credit >= 1.0 and self.updates < cfg.total_updates:
                        credit -= 1.0
                        batch = self.replay.sample(cfg.batch_size, cfg.her_ratio,
                                                   self.rngs["replay_rng"], mirror=cfg.mirror)
                        self.log.record(ddpg_update(self.agent, batch, cfg))
                        self.updates += 1
                        if self.updates % cfg.log_every == 0:
                            now = time.perf_counter()
                            self.wall_seconds = wall0 + now - started
                            info = _summary(self._log_row(window, now))
                            window = (now, self.updates)
                        report(self.updates, info)
                else:
                    report(self.updates, f"filling the replay memory {len(self.replay)}/{need}")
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
            now = time.perf_counter()
            self.wall_seconds = wall0 + now - started
            if self._logged_at != self.updates:  # a run always leaves a log of where it ended
                report(self.updates, _summary(self._log_row(window, now)))
            self.save()
        return {
            "updates": self.updates,
            "episodes": self.episodes,
            "env_steps": self.env_steps,
            "wall_seconds": round(self.wall_seconds, 1),
            "success_rate": success_rate(self.recent),
            "interrupted": interrupted,
            "outputs": {k: str(self.out / v) for k, v in OUTPUTS.items()
                        if (self.out / v).exists()},
        }

    def _log_row(self, window: tuple[float, int], now: float) -> dict[str, float]:
        """Write the log row of the interval that began at ``window`` (time, updates)."""
        rate = (self.updates - window[1]) / max(now - window[0], 1e-9)
        eval_success = eval_turn = np.nan
        if self.cfg.eval_every and self.updates and self.updates % self.cfg.eval_every == 0:
            scores = evaluate(self.agent, self.worlds, self.cfg, self.reach)
            eval_success = round(scores["success"], 4)
            eval_turn = round(scores["turn_per_step"], 4)
        slope = round(slope_at_zero(self.agent, self.cfg, self.reach), 4)
        turn_zero = round(turn_at_zero(self.agent, self.cfg, self.reach), 4)
        self._logged_at = self.updates
        return self.log.row(self.updates, self.rollout, self.wall_seconds, rate, eval_success,
                            eval_turn, slope, turn_zero)

    # --- checkpoints --------------------------------------------------------------------------

    def checkpoint_state(self) -> dict[str, Any]:
        """Everything a resumed run needs to continue bit for bit (in-flight episodes and
        the loss window of the current log row excepted)."""
        return {
            "format": FORMAT,
            "config": self.cfg.as_dict(),
            "network": self.cfg.network.as_dict(),
            "robot": {"v_sp": self.robot.v_sp, "w_max": self.robot.w_max},
            "updates": self.updates,
            "wall_seconds": self.wall_seconds,
            **self.rollout.state_dict(),
            "rng": rng_states(self.rngs),
            "torch_rng": torch.get_rng_state(),
            **self.agent.state_dict(),
        }

    def save(self) -> None:
        """Write the run folder (atomically), then call ``after_save``."""
        write_run(self.out, self.checkpoint_state(), self.replay, self.agent.actor, self.cfg,
                  self.robot, info={"updates": self.updates, "episodes": self.episodes,
                                    "wall_seconds": round(self.wall_seconds, 1)})
        if self.after_save is not None:
            self.after_save(self.out)

    def resume(self, path: Path) -> None:
        """Continue from a checkpoint (or run folder): networks, optimisers, counters,
        curriculum, cell generations, RNG streams and the replay memory."""
        ckpt, path = read_checkpoint(path, self.agent.device)
        check_network(ckpt, self.cfg.network, path)
        self.updates = int(ckpt["updates"])
        self.agent.load_state_dict(ckpt, updates=self.updates)
        self.wall_seconds = float(ckpt["wall_seconds"])
        self.rollout.load_state_dict(ckpt)
        restore_rngs(self.rngs, ckpt["rng"])
        torch.set_rng_state(ckpt["torch_rng"])
        load_replay(self.replay, path)
        if self.log.path.exists():  # its last row is (at most) where the checkpoint stopped
            self._logged_at = self.updates


def _summary(row: dict[str, float]) -> str:
    return (f"success {row['success_rate']:.2f}  D {row['curriculum_distance']:.1f} a  "
            f"slope {row['slope_at_zero']:.2f}/rad  turn@0 {row['turn_at_zero']:.2f}  "
            f"{row['updates_per_second']:.1f} upd/s")


def _raise_interrupt(signum, frame):  # SIGTERM behaves like Ctrl-C: checkpoint, then stop
    raise KeyboardInterrupt
