"""The export step of ``microbot train``: a run's snapshot as the policy file a user flies, with
what its model card says about the training (:mod:`planner.io.model_card` writes the card).

A snapshot (``snapshots/policy-UPDATES.safetensors`` of a run folder, the run's
``policy.safetensors`` or its ``checkpoint.pt``) already holds the network and the stages'
metadata. Exporting it:

1. reads the run's config from the ``checkpoint.pt`` beside it (or in its parent folder);
2. flies the snapshot's stages on every training world of that config, ``per_world`` fixed
   tasks each (the training log's evaluation, :func:`planner.train.logbook.evaluate`, world by
   world): arrivals and turn per step;
3. gives the policy file's bytes, its ``info`` extended with where it came from, for the
   caller to write beside the card.

Nothing about the policy changes in the export: the file flies exactly as the snapshot did.
"""

from __future__ import annotations

import hashlib
import pickle
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from planner.errors import MicrobotError
from planner.local.policy_io import Policy, load_policy, save_policy
from planner.local.networks import parameter_count
from planner.train.agent import Agent
from planner.train.checkpoint import OUTPUTS, SNAPSHOTS
from planner.train.config import TrainConfig
from planner.train.logbook import evaluate
from planner.train.rollout import build_worlds

#: Fixed tasks per training world in the export's evaluation (the model cards' 32).
EXPORT_TASKS = 32
#: Their start–goal distance, a (the training log's evaluation distance).
EXPORT_DISTANCE = 12.0


def run_checkpoint(snapshot: Path) -> Path:
    """The ``checkpoint.pt`` of the run a snapshot belongs to."""
    snapshot = Path(snapshot)
    if snapshot.name == OUTPUTS["checkpoint"]:
        return snapshot
    here = snapshot.parent
    run = here.parent if here.name == SNAPSHOTS else here
    path = run / OUTPUTS["checkpoint"]
    if not path.is_file():
        raise MicrobotError(f"--export {snapshot}: no {OUTPUTS['checkpoint']} of its run in "
                            f"{run} (the run's config is read from it)")
    return path


def run_config(checkpoint: Path) -> TrainConfig:
    """The training config a run's checkpoint was written with."""
    try:
        ckpt = torch.load(checkpoint, map_location="cpu", weights_only=True)
        data = dict(ckpt["config"])
    except (OSError, RuntimeError, KeyError, TypeError, EOFError, pickle.UnpicklingError) as exc:
        raise MicrobotError(f"{checkpoint}: not a readable training checkpoint ({exc})") from None
    data["network"] = ckpt.get("network", data.get("network", {}))
    data.pop("init_policy", None)  # the export flies the snapshot's network, not the start
    data["device"] = "cpu"  # a run trained on a GPU exports on any machine
    return TrainConfig.from_dict(data, str(checkpoint))


def training_world_table(policy: Policy, cfg: TrainConfig,
                         per_world: int = EXPORT_TASKS) -> list[dict[str, Any]]:
    """Arrivals and turn per step of ``policy``'s stages on every training world of ``cfg``.

    Returns
    -------
    list of dict
        ``world`` (its name in the config), ``tasks``, ``success`` (fraction),
        ``turn_per_step`` (rad), ``collisions_per_step`` and ``steps_per_task``, one per
        distinct environment of
        the config, in its order.
    """
    agent = Agent.for_config(replace(cfg, threads=1))
    agent.stages = policy.stages()  # the file's own stages, whatever the config says
    reach = 0.5 * cfg.network.sensor_width * cfg.sensor_pixel
    rows = []
    for world in build_worlds(cfg):
        if any(r["world"] == world.name for r in rows):  # repeated worlds draw the same tasks
            continue
        result = evaluate(agent, [world], cfg, reach, per_world, EXPORT_DISTANCE)
        rows.append({"world": world.name, "tasks": per_world, "success": result["success"],
                     "turn_per_step": result["turn_per_step"],
                     "collisions_per_step": result["collisions_per_step"],
                     "steps_per_task": result["steps_per_task"]})
    return rows


def export_policy(snapshot: Path, per_world: int = EXPORT_TASKS) -> dict[str, Any]:
    """Read ``snapshot``, evaluate it on its run's training worlds, and return the policy
    file's bytes with the card's facts; nothing is written (the caller writes both at once).

    Returns
    -------
    dict
        ``policy`` (the :class:`Policy`, its ``info`` naming the snapshot), ``data`` (the
        policy file's bytes), ``sha256``, ``bytes``, ``parameters``, ``config`` (the run's
        :class:`TrainConfig`), ``source`` (the snapshot path), ``training_worlds``
        (:func:`training_world_table`).
    """
    snapshot = Path(snapshot)
    policy = load_policy(snapshot)
    cfg = run_config(run_checkpoint(snapshot))
    table = training_world_table(policy, cfg, per_world)
    policy.info = {**policy.info, "exported_from": snapshot.name}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / OUTPUTS["policy"]
        save_policy(path, policy)
        data = path.read_bytes()
    return {"policy": policy, "data": data, "sha256": hashlib.sha256(data).hexdigest(),
            "bytes": len(data), "parameters": parameter_count(policy.actor), "config": cfg,
            "source": snapshot, "training_worlds": table}
