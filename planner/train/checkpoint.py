"""Checkpoints: a run folder written atomically, and read back for ``--resume``.

A run folder holds

- ``replay.npz``: the replay memory (written first, so a checkpoint on disk never points past
  the memory saved with it);
- ``checkpoint.pt``: format tag, training config, network sizes, robot, counters, RNG states,
  networks and optimisers — tensors and plain containers only, read with
  ``torch.load(weights_only=True)``;
- ``policy.safetensors``: the current actor as a policy file
  (:func:`planner.local.policy_io.save_policy`);
- ``log.csv`` (:mod:`planner.train.logbook`) and whatever picture the caller draws from it.

Each file is replaced atomically, so a run killed at any moment (even ``kill -9``) leaves
the previous checkpoint whole.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch

from planner.config import RobotSpec
from planner.errors import MicrobotError
from planner.local.networks import Actor, NetworkConfig
from planner.local.policy_io import Policy, checkpoint_network, save_policy
from planner.train.config import TrainConfig
from planner.train.replay import HindsightReplay
from planner.util.atomic import atomic_path

FORMAT = "microbot-checkpoint"

#: The files of a run folder, by the name a run's result lists them under.
OUTPUTS = {
    "checkpoint": "checkpoint.pt", "replay": "replay.npz", "policy": "policy.safetensors",
    "log": "log.csv", "learning_curve": "learning_curve.png",
}
#: The folder of a run's policy snapshots (``snapshots: true``).
SNAPSHOTS = "snapshots"


def rng_states(rngs: dict[str, np.random.Generator]) -> dict[str, dict]:
    """The bit-generator state of each named numpy generator (plain data)."""
    return {name: rng.bit_generator.state for name, rng in rngs.items()}


def restore_rngs(rngs: dict[str, np.random.Generator], states: dict[str, dict]) -> None:
    for name, state in states.items():
        rngs[name].bit_generator.state = state


def write_run(out: Path, state: dict[str, Any], replay: HindsightReplay, actor: Actor,
              cfg: TrainConfig, robot: RobotSpec, info: dict[str, Any]) -> None:
    """Write replay memory, checkpoint and policy file into ``out``, each atomically.

    Parameters
    ----------
    out : Path
        The run folder (created if missing).
    state : dict
        The checkpoint (tensors and plain containers).
    replay : HindsightReplay
    actor : Actor
        Saved as the policy, for the robot ``robot`` (v_sp a/τ, w_max rad/τ), with the
        config's sensor voxel size and success radius, a.
    info : dict
        Free-form training facts for the policy file (JSON-able).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    replay.save(out / OUTPUTS["replay"])
    with atomic_path(out / OUTPUTS["checkpoint"]) as tmp:
        torch.save(state, tmp)
    policy = policy_of(cfg, actor, robot, info)
    save_policy(out / OUTPUTS["policy"], policy)
    if cfg.snapshots:  # candidates to choose the shipped file from, by their update count
        (out / SNAPSHOTS).mkdir(exist_ok=True)
        save_policy(out / SNAPSHOTS / f"policy-{int(info.get('updates', 0)):06d}.safetensors",
                    policy)


def policy_of(cfg: TrainConfig, actor: Actor, robot: RobotSpec,
              info: dict[str, Any] | None = None) -> Policy:
    """The policy a run of ``cfg`` flies: ``actor`` in the config's frame, sensor rule and
    stages, for the training robot ``robot``."""
    return Policy(actor, cfg.sensor_pixel, robot.v_sp, robot.w_max, cfg.success_radius,
                  dict(info or {}), cfg.frame, cfg.sensor_rule, cfg.local_detour, cfg.base_law,
                  cfg.residual_scale if cfg.action == "residual" else 0.0,
                  robot.w_max * robot.control_dt)


def clear_temporaries(out: Path) -> None:
    """Remove the temporary files a killed run left beside its outputs (``.NAME.*.tmp``)."""
    out = Path(out)
    for name in OUTPUTS.values():
        for tmp in out.glob(f".{name}.*.tmp"):
            tmp.unlink(missing_ok=True)


def read_checkpoint(path: Path, device: torch.device | str = "cpu") -> tuple[dict, Path]:
    """A checkpoint for ``--resume``: a ``checkpoint.pt`` or the run folder holding one.

    Returns
    -------
    (dict, Path)
        The checkpoint and the file it was read from.

    Raises
    ------
    MicrobotError
        Missing, unreadable, unsafe or not a microbot checkpoint.
    """
    path = Path(path)
    if path.is_dir():
        path = path / OUTPUTS["checkpoint"]
    try:
        ckpt = torch.load(path, map_location=device, weights_only=True)
    except FileNotFoundError:
        raise MicrobotError(f"--resume {path}: no such checkpoint") from None
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError) as exc:
        raise MicrobotError(f"--resume {path}: not a readable checkpoint ({exc})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise MicrobotError(f"--resume {path}: not a microbot training checkpoint")
    return ckpt, path


def check_network(ckpt: dict[str, Any], network: NetworkConfig, path: Path) -> None:
    """Refuse to resume a checkpoint into networks of other sizes, naming the first."""
    saved = checkpoint_network(ckpt, f"--resume {path}")
    for key in NetworkConfig.names():
        if getattr(saved, key) != getattr(network, key):
            raise MicrobotError(
                f"--resume {path}: checkpoint has network.{key} {getattr(saved, key)}, the "
                f"config {getattr(network, key)}"
            )


def load_replay(replay: HindsightReplay, checkpoint: Path) -> None:
    """Fill ``replay`` from the ``replay.npz`` beside ``checkpoint``, if there is one."""
    path = Path(checkpoint).parent / OUTPUTS["replay"]
    if path.exists():
        try:
            replay.load(path)
        except ValueError as exc:
            raise MicrobotError(f"--resume {path}: {exc}") from None
