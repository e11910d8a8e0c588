"""Training configuration: one dataclass, SI 3.3's values as defaults (docs/method.md §5).

A YAML file passed to ``microbot train --config`` overrides any field by name; unknown names
are an error. The network sizes nest under ``network:`` (their defaults are written once, in
:class:`~planner.local.networks.NetworkConfig`). The shipped policy's own config lives beside
it in ``models/``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from planner.errors import MicrobotError
from planner.local.networks import NetworkConfig
from planner.util.textfile import read_text

#: The SI's training environments: five cylinders of height 100 and free space.
SI_ENVIRONMENTS = (
    "data/train-r50-f05.yaml",
    "data/train-r50-f10.yaml",
    "data/train-r25-f10.yaml",
    "data/train-r12-f10.yaml",
    "data/train-r50-f00.yaml",
    "free",
)


#: A key of configs written before the stages (:attr:`TrainConfig.local_detour`).
LEGACY_GATE = "residual_gate"


@dataclass
class TrainConfig:
    """DDPG + hindsight experience replay + distance curriculum (SI 3.3)."""

    # --- run -----------------------------------------------------------------------------------
    seed: int = 0
    """Seeds the task sampler, the exploration noise, the replay sampling and torch."""
    total_updates: int = 200_000
    """Gradient updates to run (each one critic step and one actor step)."""
    time_budget: float = 0.0
    """Wall-clock limit in seconds; 0 means none. Checked between updates."""
    device: str = "cpu"
    """Torch device for the networks: cpu or cuda."""
    threads: int = 2
    """Torch intra-op threads."""

    # --- environments and tasks ----------------------------------------------------------------
    environments: tuple[str, ...] = SI_ENVIRONMENTS
    """Scene files (or ``free``, or ``occluded``: free space where each robot's goal, 12–30 a
    away, hides behind a cell of its own on the straight line; planner.train.tasks; or
    ``blocked:`` and a scene file: that vessel with tasks whose straight line its cells or
    wall block) to train in; robots are spread evenly over them."""
    reseed_every: int = 2000
    """Re-place a vessel's cells with a fresh seed every this many episodes in it (0: never),
    so the policy sees new cell layouts rather than memorising a few."""
    n_robots: int = 32
    """Robots stepped together; each runs its own episode."""
    max_steps: int = 100
    """Control steps before an episode times out (SI: maxStep)."""
    success_radius: float = 1.0
    """Reward 1 once the robot centre is within this distance of the goal, a (SI: 1)."""
    min_distance: float = 2.0
    """Shortest start–goal distance a task is drawn with, a."""

    # --- curriculum D(k) = S_m (T_e + (T_s - T_e) exp(-k / T_d)) ----------------------------------
    curriculum_scale: float = 20.0
    """S_m, a. The SI uses 20 a in free space. The policy only ever serves proxy targets about
    one look-ahead (12 a) away, so 20 a is used in the vessels too."""
    curriculum_start: float = 0.3
    """T_s: the curriculum starts at S_m T_s."""
    curriculum_end: float = 1.0
    """T_e: the curriculum ends at S_m T_e."""
    curriculum_decay: float = 10_000.0
    """T_d, in episodes."""

    # --- DDPG ------------------------------------------------------------------------------------
    batch_size: int = 64
    """Minibatch size B."""
    replay_size: int = 500_000
    """Replay memory N_M, transitions."""
    gamma: float = 0.99
    """Discount γ."""
    actor_lr: float = 1e-5
    """Actor Adam learning rate (SI: 1e-5)."""
    critic_lr: float = 1e-5
    """Critic Adam learning rate (SI: 1e-5)."""
    tau: float = 0.01
    """Soft target update β: θ' ← β θ + (1 - β) θ'."""
    action_l2: float = 0.0
    """Weight of the mean squared action in the actor loss (0: the SI's plain DDPG loss)."""
    preactivation_l2: float = 0.0
    """Weight of the mean squared pre-tanh output in the actor loss: keeps the actor out of
    tanh saturation, where the critic's gradient vanishes and the policy freezes at ±1."""
    target_noise: float = 0.0
    """Standard deviation of Gaussian noise (clipped to ±2.5σ) added to the target actor's
    action in the critic target (TD3's target smoothing; 0: plain DDPG)."""
    policy_delay: int = 1
    """Update the actor (and the targets) once every this many critic updates (TD3 uses 2;
    1: plain DDPG)."""
    learning_starts: int = 2_000
    """Transitions in replay before the first update."""
    updates_per_step: float = 1.0
    """Gradient updates per control step of the robot batch."""

    # --- exploration: Ornstein–Uhlenbeck noise dη = α (m - η) + σ dB per control step ------------
    ou_mean: float = 0.0
    """m."""
    ou_sigma: float = 0.5
    """σ."""
    ou_theta: float = 0.15
    """α, the reversion rate."""

    random_action_prob: float = 0.0
    """Probability that a robot takes a uniformly random action instead of the noisy actor's
    (ε-exploration of Plappert et al. 2018; 0 keeps the SI's OU noise alone)."""

    # --- hindsight experience replay -------------------------------------------------------------
    her_ratio: float = 0.8
    """Fraction of sampled transitions whose goal is replaced by a position the robot reached
    later in the same episode ('future' strategy; 0.8 is k = 4 relabels per real goal)."""

    mirror: bool = False
    """Reflect sampled transitions at random through a vertical plane containing p and
    through the horizontal plane: exact symmetries of Eq. 1 and the sensor, which stop the
    critic from preferring one turn direction everywhere (a failure seen without them)."""

    # --- robot ----------------------------------------------------------------------------------
    robot_r_vw: float = 1.0
    """Tightest turn radius of the robot trained, a (SI: 1, so w*_max = v_sp / r_vw = 100
    rad/τ). The policy file records it, and the SI 3.5 mapping lets a policy trained at a
    larger radius drive a robot that can turn tighter: it then turns at most w*_max."""

    # --- frame, sensor, action (docs/method.md §1, §3) ----------------------------------------------
    frame: str = "authors"
    """The policy's frame: ``authors`` (atan2 of p, singular at ±z; the shipped policy's) or
    ``goal-aligned`` (e1 along the target offset ⊥ p, carried over near the axis)."""
    sensor_rule: str = "cells"
    """Which voxels are 1: ``cells`` (inside a non-inflated cell or outside the vessel; the
    shipped policy's) or ``feasible`` (where a robot centre would not be feasible)."""
    action: str = "plain"
    """``plain`` (the SI's tanh actor: its network is the whole action) or ``residual``: a base
    law plus ``residual_scale · tanh(f_θ)`` where the way is blocked, greedy's turn where it is
    clear, the output layer started at zero (:mod:`planner.local.stages`)."""
    residual_scale: float = 0.5
    """ρ, the correction's bound (``action: residual`` only)."""
    residual_base: str = "greedy"
    """The base law the correction adds to: ``greedy`` (the deadbeat turn toward the sub-goal)
    or ``potential`` (the same turn toward the potential field's direction, its tuned gains)."""
    local_detour: str = "none"
    """``sensor``: stage (a) moves the sub-goal onto the way round what blocks the straight way
    (:mod:`planner.local.look`), in training as in flight; ``none``: the sub-goal is the goal.
    (Configs written before the stages may carry ``residual_gate``: it is read and ignored, the
    blocked test being stage (a)'s.)"""
    init_policy: str = ""
    """A policy file whose network the actor starts from (fine-tuning; its sizes must match);
    empty: a fresh network."""
    actor_warmup: int = 0
    """Critic updates before the first actor step: a residual actor starts at greedy and
    should not move on a critic that has not yet learnt anything."""
    collision_cost: float = 0.0
    """Reward subtracted on a control step with at least one collision (0: the SI's 0/1)."""
    caps_temporal: float = 0.0
    """Weight of CAPS's temporal smoothness term in the actor loss: the mean squared change
    of the world-frame turn vector w1 e1 + w2 e2 from s to s' (0: off)."""
    guide_prob: float = 0.0
    """Probability that an episode in an ``occluded`` or ``blocked:`` world is flown by a
    guide (:mod:`planner.train.guide`: the detour round the known cell, or the global layer's
    path round the vessel's cells) instead of the actor, exploration noise added: its
    transitions are stored as demonstrations (0: never)."""
    demo_bc: float = 0.0
    """Weight of the Q-filtered behaviour-cloning term of the actor loss on demonstrations that
    kept their goal, ``mean [Q(s, a_demo) > Q(s, μ(s))] |μ(s) − a_demo|²`` (Nair et al. 2018;
    0: off)."""
    demo_q_filter: bool = True
    """Keep the Q-filter ``[Q(s, a_demo) > Q(s, μ(s))]`` of the cloning term (off: clone every
    demonstration, an anchor that does not depend on the critic being right yet)."""

    # --- sensor and networks ---------------------------------------------------------------------
    sensor_pixel: float = 2.5
    """Voxel size U, a."""
    network: NetworkConfig = field(default_factory=NetworkConfig)
    """Sizes of the actor and critic, the sensor width W among them (SI 3.1;
    :class:`~planner.local.networks.NetworkConfig`). In YAML a mapping under ``network:``;
    the flat keys of older configs and checkpoints (``sensor_width: 11`` at the top level)
    are read too."""

    # --- output ----------------------------------------------------------------------------------
    checkpoint_every: float = 600.0
    """Seconds between checkpoints (also written at the end and on Ctrl-C)."""
    snapshots: bool = False
    """Also keep the policy of every checkpoint as ``snapshots/policy-UPDATES.safetensors``
    in the run folder: the candidates ``microbot train --export`` picks the shipped file from."""
    log_every: int = 500
    """Updates between rows of the CSV log."""
    eval_every: int = 5000
    """Updates between evaluations of the deterministic actor on fixed 12 a tasks in every
    training world, logged to the CSV as eval_success (0: never; a multiple of log_every)."""

    def as_dict(self) -> dict[str, Any]:
        """Plain data (the network as a nested mapping), as YAML and checkpoints hold it."""
        out = dataclasses.asdict(self)
        out["environments"] = list(self.environments)
        return out

    @staticmethod
    def from_dict(data: dict[str, Any], source: str = "config") -> "TrainConfig":
        """A validated config from plain data; missing fields keep their defaults.

        The network sizes may come nested (``network: {sensor_width: 11}``) or, as older
        configs and checkpoints wrote them, as top-level keys; one key given both ways is an
        error.

        Raises
        ------
        MicrobotError
            An unknown name, a value of the wrong type, or a setting :meth:`validate` refuses,
            naming the key.
        """
        defaults = TrainConfig()
        names = {f.name for f in dataclasses.fields(TrainConfig)}
        kwargs: dict[str, Any] = {}
        network: dict[str, Any] = {}
        if "network" in data:
            nested = data["network"]
            if not isinstance(nested, dict):
                raise MicrobotError(f"{source}: network: expected a mapping of "
                                    f"{', '.join(NetworkConfig.names())}")
            network.update(nested)
        for key, value in data.items():
            if key == "network":
                continue
            if key in NetworkConfig.names():  # the flat form of older files
                if key in network:
                    raise MicrobotError(f"{source}: {key}: given both at the top level and "
                                        f"under network:")
                network[key] = value
            elif key == LEGACY_GATE:  # superseded by stage (a)'s blocked test
                continue
            elif key not in names:
                raise MicrobotError(f"{source}: {key}: unknown training option")
            else:
                kwargs[key] = _coerce(key, value, getattr(defaults, key), source)
        kwargs["network"] = NetworkConfig.from_dict(network, source, prefix="network.")
        cfg = TrainConfig(**kwargs)
        cfg.validate(source)
        return cfg

    @staticmethod
    def load(path: str | Path) -> "TrainConfig":
        path = Path(path)
        text = read_text(path, "config file", MicrobotError)  # a folder or bad bytes: one line
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError:
            raise MicrobotError(f"{path}: not valid YAML") from None
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise MicrobotError(f"{path}: a training config is a mapping of option: value")
        return TrainConfig.from_dict(data, str(path))

    @property
    def base_law(self) -> str:
        """Stage (b)'s base law of this config: ``none`` for a plain actor."""
        return self.residual_base if self.action == "residual" else "none"

    def validate(self, source: str = "config") -> None:
        """Refuse settings that make no sense or would never end.

        Raises
        ------
        MicrobotError
            Naming the first offending key, e.g. ``updates_per_step <= 0`` (the loop would
            only ever step robots), ``learning_starts > replay_size`` (updates would wait for
            a memory that cannot fill), ``eval_every`` not a multiple of ``log_every``
            (evaluations happen on log rows, so it would never run).
        """
        def refuse(key: str, rule: str) -> None:
            raise MicrobotError(f"{source}: {key}: {rule} (got {getattr(self, key)!r})")

        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and math.isnan(value):
                refuse(f.name, "must be a number")
        positive = [
            "total_updates", "n_robots", "max_steps", "success_radius", "batch_size",
            "replay_size", "actor_lr", "critic_lr", "tau", "sensor_pixel", "curriculum_scale",
            "robot_r_vw", "policy_delay", "updates_per_step", "curriculum_decay",
            "checkpoint_every", "log_every", "threads",
        ]
        for key in positive:
            if getattr(self, key) <= 0:
                refuse(key, "must be > 0")
        for key in ("learning_starts", "eval_every", "reseed_every", "min_distance",
                    "target_noise", "action_l2", "preactivation_l2", "time_budget"):
            if getattr(self, key) < 0:
                refuse(key, "must be >= 0")
        self.network.validate(source, prefix="network.")
        if not 0 <= self.gamma < 1:
            refuse("gamma", "must be in [0, 1)")
        if not 0 < self.tau <= 1:
            refuse("tau", "must be in (0, 1]")
        for key in ("random_action_prob", "her_ratio", "guide_prob"):
            if not 0 <= getattr(self, key) <= 1:
                refuse(key, "must be in [0, 1]")
        if self.device not in ("cpu", "cuda"):
            refuse("device", "must be cpu or cuda")
        choices = {"frame": ("authors", "goal-aligned"), "sensor_rule": ("cells", "feasible"),
                   "action": ("plain", "residual"), "residual_base": ("greedy", "potential"),
                   "local_detour": ("none", "sensor")}
        for key, allowed in choices.items():
            if getattr(self, key) not in allowed:
                refuse(key, f"must be one of {', '.join(allowed)}")
        if not 0 < self.residual_scale <= 2:
            refuse("residual_scale", "must be in (0, 2]")
        for key in ("actor_warmup", "collision_cost", "caps_temporal", "demo_bc"):
            if getattr(self, key) < 0:
                refuse(key, "must be >= 0")
        # The loop waits for max(learning_starts, batch_size) transitions before updating and
        # stores whole episodes: a memory too small for either never lets it start.
        if self.learning_starts > self.replay_size:
            raise MicrobotError(f"{source}: learning_starts: must be <= replay_size "
                                f"(got {self.learning_starts} > {self.replay_size})")
        if self.batch_size > self.replay_size:
            raise MicrobotError(f"{source}: batch_size: must be <= replay_size "
                                f"(got {self.batch_size} > {self.replay_size})")
        if self.max_steps > self.replay_size:
            raise MicrobotError(f"{source}: max_steps: must be <= replay_size, an episode is "
                                f"stored whole (got {self.max_steps} > {self.replay_size})")
        if self.eval_every % self.log_every:
            raise MicrobotError(f"{source}: eval_every: must be a multiple of log_every "
                                f"(got {self.eval_every} and {self.log_every})")


def _coerce(key: str, value: Any, default: Any, source: str) -> Any:
    """A YAML value as the type of the field's default, or a MicrobotError naming the key."""
    if key == "environments":
        if not isinstance(value, (list, tuple)) or not value:
            raise MicrobotError(f"{source}: environments: expected a list of scene files")
        return tuple(str(v) for v in value)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise MicrobotError(f"{source}: {key}: expected true or false, got {value!r}")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise MicrobotError(f"{source}: {key}: expected text, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MicrobotError(f"{source}: {key}: expected a number, got {value!r}")
    if isinstance(default, int):
        if not math.isfinite(value) or float(value) != int(value):
            raise MicrobotError(f"{source}: {key}: expected a whole number, got {value!r}")
        return int(value)
    if math.isnan(value):
        raise MicrobotError(f"{source}: {key}: expected a number, got {value!r}")
    return float(value)


def curriculum_distance(cfg: TrainConfig, episode: float) -> float:
    """D(k) = S_m (T_e + (T_s - T_e) exp(-k / T_d)), a: the largest start–goal distance of
    episode k. It starts at S_m T_s and grows to S_m T_e (docs/method.md §5)."""
    return cfg.curriculum_scale * (
        cfg.curriculum_end
        + (cfg.curriculum_start - cfg.curriculum_end) * math.exp(-episode / cfg.curriculum_decay)
    )
