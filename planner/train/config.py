"""Training configuration: one dataclass, SI 3.3's values as defaults (SPEC §5).

A YAML file passed to ``microbot train --config`` overrides any field by name; unknown names
are an error. The shipped policy's own config lives beside it in ``models/``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from planner.errors import MicrobotError

#: The SI's training environments: five cylinders of height 100 and free space.
SI_ENVIRONMENTS = (
    "data/train-r50-f05.yaml",
    "data/train-r50-f10.yaml",
    "data/train-r25-f10.yaml",
    "data/train-r12-f10.yaml",
    "data/train-r50-f00.yaml",
    "free",
)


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
    """Scene files (or ``free``) to train in; robots are spread evenly over them."""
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

    # --- sensor and networks ---------------------------------------------------------------------
    sensor_width: int = 11
    """Voxels W per side of the sensor image."""
    sensor_pixel: float = 2.5
    """Voxel size U, a."""
    conv1_filters: int = 32
    """Filters of the first convolution."""
    conv2_filters: int = 64
    """Filters of the second convolution."""
    goal_units: int = 32
    """Width of the goal embedding layer."""
    merge_units: int = 64
    """Width of the layer after the merge."""

    # --- output ----------------------------------------------------------------------------------
    checkpoint_every: float = 600.0
    """Seconds between checkpoints (also written at the end and on Ctrl-C)."""
    log_every: int = 500
    """Updates between rows of the CSV log."""
    eval_every: int = 5000
    """Updates between evaluations of the deterministic actor on fixed 12 a tasks in every
    training world, logged to the CSV as eval_success (0: never; a multiple of log_every)."""

    def as_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["environments"] = list(self.environments)
        return out

    @staticmethod
    def from_dict(data: dict[str, Any], source: str = "config") -> "TrainConfig":
        names = {f.name: f for f in dataclasses.fields(TrainConfig)}
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            if key not in names:
                raise MicrobotError(f"{source}: {key}: unknown training option")
            default = getattr(TrainConfig(), key)
            if key == "environments":
                if not isinstance(value, (list, tuple)) or not value:
                    raise MicrobotError(f"{source}: environments: expected a list of scene files")
                value = tuple(str(v) for v in value)
            elif isinstance(default, bool):
                if not isinstance(value, bool):
                    raise MicrobotError(f"{source}: {key}: expected true or false, got {value!r}")
            elif isinstance(value, bool):
                raise MicrobotError(f"{source}: {key}: expected a number, got {value!r}")
            elif isinstance(default, int) and not isinstance(default, bool):
                if not isinstance(value, (int, float)) or float(value) != int(value):
                    raise MicrobotError(f"{source}: {key}: expected a whole number, got {value!r}")
                value = int(value)
            elif isinstance(default, float):
                if not isinstance(value, (int, float)):
                    raise MicrobotError(f"{source}: {key}: expected a number, got {value!r}")
                value = float(value)
            elif isinstance(default, str) and not isinstance(value, str):
                raise MicrobotError(f"{source}: {key}: expected text, got {value!r}")
            kwargs[key] = value
        cfg = TrainConfig(**kwargs)
        cfg.validate(source)
        return cfg

    @staticmethod
    def load(path: str | Path) -> "TrainConfig":
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text())
        except FileNotFoundError:
            raise MicrobotError(f"{path}: no such config file") from None
        except yaml.YAMLError:
            raise MicrobotError(f"{path}: not valid YAML") from None
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise MicrobotError(f"{path}: a training config is a mapping of option: value")
        return TrainConfig.from_dict(data, str(path))

    def validate(self, source: str = "config") -> None:
        positive = [
            "total_updates", "n_robots", "max_steps", "success_radius", "batch_size",
            "replay_size", "actor_lr", "critic_lr", "tau", "sensor_width", "sensor_pixel",
            "conv1_filters", "conv2_filters", "goal_units", "merge_units", "curriculum_scale",
            "robot_r_vw",
            "policy_delay",
            "curriculum_decay", "checkpoint_every", "log_every", "threads",
        ]
        for key in positive:
            if getattr(self, key) <= 0:
                raise MicrobotError(f"{source}: {key}: must be > 0 (got {getattr(self, key)})")
        if self.sensor_width % 2 == 0:
            raise MicrobotError(f"{source}: sensor_width: must be odd (got {self.sensor_width})")
        if self.target_noise < 0:
            raise MicrobotError(f"{source}: target_noise: must be >= 0 (got {self.target_noise})")
        if not 0 <= self.gamma < 1:
            raise MicrobotError(f"{source}: gamma: must be in [0, 1) (got {self.gamma})")
        if not 0 <= self.random_action_prob <= 1:
            raise MicrobotError(
                f"{source}: random_action_prob: must be in [0, 1] (got {self.random_action_prob})"
            )
        if not 0 <= self.her_ratio <= 1:
            raise MicrobotError(f"{source}: her_ratio: must be in [0, 1] (got {self.her_ratio})")
        if self.device not in ("cpu", "cuda"):
            raise MicrobotError(f"{source}: device: must be cpu or cuda (got {self.device!r})")
        if self.time_budget < 0:
            raise MicrobotError(f"{source}: time_budget: must be >= 0 (got {self.time_budget})")


def curriculum_distance(cfg: TrainConfig, episode: float) -> float:
    """D(k) = S_m (T_e + (T_s - T_e) exp(-k / T_d)), a: the largest start–goal distance of
    episode k. It starts at S_m T_s and grows to S_m T_e (SPEC §5)."""
    import math

    return cfg.curriculum_scale * (
        cfg.curriculum_end
        + (cfg.curriculum_start - cfg.curriculum_end) * math.exp(-episode / cfg.curriculum_decay)
    )


def network_config(cfg: TrainConfig):
    from planner.local.networks import NetworkConfig

    return NetworkConfig(
        sensor_width=cfg.sensor_width,
        conv1_filters=cfg.conv1_filters,
        conv2_filters=cfg.conv2_filters,
        goal_units=cfg.goal_units,
        merge_units=cfg.merge_units,
    )

