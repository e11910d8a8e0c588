"""Policy files: the actor's weights as safetensors plus the metadata needed to use them.

Safetensors holds only tensors and a JSON header, so reading a policy can never run code.
Training checkpoints (``.pt``) are read with ``torch.load(weights_only=True)``, which refuses
anything but tensors and plain containers. Both carry their network sizes, so a policy is
rebuilt from the file alone, without the trainer's configuration code.

Metadata (all strings): ``format = microbot-policy``, ``network`` (JSON of
:class:`~planner.local.networks.NetworkConfig`), ``sensor_pixel`` (a), ``v_sp`` and
``w_max`` (the robot the policy was trained for, a/τ and rad/τ), ``success_radius`` (a),
plus free-form training facts. Since the goal-aligned frame (docs/method.md §1, §3, §5) also
``frame`` (``authors`` | ``goal-aligned``), ``sensor_rule`` (``cells`` | ``feasible``),
``action`` (``plain`` | ``residual``) and ``residual_scale`` (ρ) with ``greedy_turn`` (rad per
step at |w| = 1 for the training robot); a file without them is the first kind: the authors'
frame, the ``cells`` rule, a plain actor. A residual actor over another base or with a gate
(:mod:`planner.local.residual`) also has ``residual_base`` (``greedy`` | ``potential``),
``residual_gate`` (``always`` | ``ahead`` | ``clear``), ``potential_k_rep`` (a) and
``potential_range`` (a); absent, they are ``greedy``, ``always`` and the tuned gains.
``local_detour`` (``none`` | ``sensor``): whether the controller flies greedy's plain turn
where its own image shows the way to the proxy clear and a sub-goal on the way round where it
shows it blocked (:mod:`planner.local.detour`); absent, ``none``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from planner.errors import MicrobotError, ModelError
from planner.util.resources import default_policy_path
from planner.local.networks import Actor, NetworkConfig
from planner.local.repulsion import PotentialGains
from planner.local.residual import (ACTION_KINDS, RESIDUAL_BASES, RESIDUAL_GATES,
                                    ResidualActor)

FORMAT = "microbot-policy"
DEFAULT_MODEL = default_policy_path()


@dataclass
class Policy:
    """A loaded actor and what it was trained for."""

    actor: Actor
    sensor_pixel: float
    v_sp: float
    w_max: float
    success_radius: float
    info: dict[str, Any] = field(default_factory=dict)
    frame: str = "authors"
    """The frame of its image, goal input and action: ``authors`` or ``goal-aligned``."""
    sensor_rule: str = "cells"
    """The voxel rule it was trained with: ``cells`` or ``feasible``."""
    local_detour: str = "none"
    """``sensor``: greedy's plain turn where the image shows the way to the proxy clear, else
    fly toward :class:`planner.local.detour.LocalDetour`'s sub-goal
    (:func:`planner.local.controllers.make_controller` wraps the controller); ``none``: the
    proxies as handed on."""

    @property
    def network(self) -> NetworkConfig:
        return self.actor.cfg

    @property
    def action(self) -> str:
        """``plain`` or ``residual`` (greedy plus a learned correction)."""
        return "residual" if isinstance(self.actor, ResidualActor) else "plain"

    @property
    def residual_scale(self) -> float:
        """ρ of a residual actor (0 for a plain one)."""
        return float(getattr(self.actor, "rho", 0.0))

    @property
    def first_kind(self) -> bool:
        """The first kind of policy (authors' frame, ``cells`` rule, plain actor), which
        :class:`planner.local.controllers.PolicyController` drives."""
        return self.frame == "authors" and self.action == "plain" and self.sensor_rule == "cells"


FRAMES = ("authors", "goal-aligned")
SENSOR_RULES = ("cells", "feasible")
LOCAL_DETOURS = ("none", "sensor")


def save_policy(path: str | Path, actor: Actor, sensor_pixel: float, v_sp: float,
                w_max: float, success_radius: float, info: dict[str, Any] | None = None,
                frame: str = "authors", sensor_rule: str = "cells",
                local_detour: str = "none") -> None:
    """Write an actor as a policy file, atomically. A first-kind policy (authors' frame,
    ``cells`` rule, plain actor) is written with the first format's metadata only (and
    ``local_detour`` when it is not ``none``)."""
    from safetensors.torch import save_file

    from planner.util.atomic import atomic_path

    meta = {
        "format": FORMAT,
        "network": json.dumps(actor.cfg.as_dict()),
        "sensor_pixel": repr(float(sensor_pixel)),
        "v_sp": repr(float(v_sp)),
        "w_max": repr(float(w_max)),
        "success_radius": repr(float(success_radius)),
        "info": json.dumps(info or {}),
    }
    residual = isinstance(actor, ResidualActor)
    if residual or frame != "authors" or sensor_rule != "cells":
        meta.update({
            "frame": frame,
            "sensor_rule": sensor_rule,
            "action": "residual" if residual else "plain",
            "residual_scale": repr(float(getattr(actor, "rho", 0.0))),
            "greedy_turn": repr(float(getattr(actor, "turn", 0.0))),
        })
    if residual and (actor.base != "greedy" or actor.gate != "always"):
        meta.update({
            "residual_base": actor.base,
            "residual_gate": actor.gate,
            "potential_k_rep": repr(float(actor.gains.k_rep)),
            "potential_range": repr(float(actor.gains.range_a)),
        })
    if local_detour != "none":
        meta["local_detour"] = local_detour
    tensors = {k: v.detach().cpu().contiguous() for k, v in actor.state_dict().items()}
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata=meta)


#: The networks the planner's sensor and controllers are built for (SI 3.1).
SI_NETWORK = NetworkConfig()


def load_policy(path: str | Path | None = None,
                expect: NetworkConfig | None = SI_NETWORK) -> Policy:
    """Read a policy file (safetensors) or a training checkpoint (``.pt``).

    Parameters
    ----------
    path : path, optional
        Defaults to the shipped ``models/policy.safetensors``.
    expect : NetworkConfig or None
        Refuse a policy built for other sizes (e.g. another sensor width); default the SI's
        networks. None accepts any size.

    Raises
    ------
    ModelError
        Missing, corrupt, unsafe or mismatched files, with a message that says which.
    """
    path = Path(path) if path is not None else DEFAULT_MODEL
    if not path.exists():
        hint = " (the shipped policy is models/policy.safetensors)" if path == DEFAULT_MODEL else ""
        raise ModelError(f"{path}: no such model file{hint}")
    if path.is_dir():
        raise ModelError(f"{path}: is a folder, not a model file")
    with open(path, "rb") as fh:
        head = fh.read(8)
    if head[:2] == b"\x80\x02" or head[:1] == b"\x80" or head[:2] == b"PK":
        return _load_checkpoint(path, expect)
    return _load_safetensors(path, expect)


def _load_safetensors(path: Path, expect: NetworkConfig | None) -> Policy:
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), framework="pt") as fh:
            meta = fh.metadata() or {}
            tensors = {k: fh.get_tensor(k) for k in fh.keys()}
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise ModelError(
            f"{path}: not a readable policy file (safetensors expected): {str(exc)[:80]}"
        ) from None
    if meta.get("format") != FORMAT:
        raise ModelError(f"{path}: a safetensors file, but not a microbot policy (no metadata)")
    try:
        cfg = NetworkConfig(**json.loads(meta["network"]))
        pixel = float(meta["sensor_pixel"])
        v_sp, w_max = float(meta["v_sp"]), float(meta["w_max"])
        radius = float(meta["success_radius"])
        info = json.loads(meta.get("info", "{}"))
        kind = _kind(meta, str(path))
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"{path}: policy metadata is incomplete or corrupt ({exc})") from None
    actor = _build_actor(path, cfg, tensors, expect, kind, pixel)
    return Policy(actor, pixel, v_sp, w_max, radius, info, kind["frame"], kind["sensor_rule"],
                  kind["local_detour"])


def _kind(meta: dict[str, Any], source: str) -> dict[str, Any]:
    """Frame, sensor rule, action kind, ρ and greedy turn from metadata (a policy file's or
    a checkpoint's config); absent keys mean the first kind."""
    kind = {
        "frame": str(meta.get("frame", "authors")),
        "sensor_rule": str(meta.get("sensor_rule", "cells")),
        "action": str(meta.get("action", "plain")),
        "residual_scale": float(meta.get("residual_scale", 0.0)),
        "greedy_turn": float(meta.get("greedy_turn", 2.0)),
        "residual_base": str(meta.get("residual_base", "greedy")),
        "residual_gate": str(meta.get("residual_gate", "always")),
        "local_detour": str(meta.get("local_detour", "none")),
        "gains": PotentialGains(float(meta.get("potential_k_rep", PotentialGains.k_rep)),
                                float(meta.get("potential_range", PotentialGains.range_a))),
    }
    for key, allowed in (("frame", FRAMES), ("sensor_rule", SENSOR_RULES),
                         ("action", ACTION_KINDS), ("residual_base", RESIDUAL_BASES),
                         ("residual_gate", RESIDUAL_GATES), ("local_detour", LOCAL_DETOURS)):
        if kind[key] not in allowed:
            raise ModelError(f"{source}: policy {key} {kind[key]!r} is not one of "
                             f"{', '.join(allowed)}")
    return kind


def _load_checkpoint(path: Path, expect: NetworkConfig | None) -> Policy:
    import pickle

    import warnings

    try:
        with warnings.catch_warnings():  # a refused payload is our message, not torch's
            warnings.simplefilter("ignore")
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, OSError) as exc:
        first = str(exc).strip().splitlines()[0][:100] if str(exc).strip() else type(exc).__name__
        raise ModelError(
            f"{path}: refused: not a plain-weights checkpoint ({first})"
        ) from None
    if not isinstance(ckpt, dict) or "actor" not in ckpt or "config" not in ckpt:
        raise ModelError(f"{path}: not a microbot training checkpoint (no actor weights)")
    try:
        network = checkpoint_network(ckpt, str(path))
        pixel = float(ckpt["config"]["sensor_pixel"])
        radius = float(ckpt["config"]["success_radius"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"{path}: checkpoint metadata is incomplete or corrupt ({exc})") from None
    except MicrobotError as exc:  # sizes that build no network
        raise ModelError(str(exc)) from None
    robot = ckpt.get("robot", {"v_sp": 100.0, "w_max": 100.0})
    config = ckpt["config"]
    if "greedy_turn" not in config:  # the training robot's turn per step: w*_max Δt
        config = {**config, "greedy_turn": float(robot["w_max"]) * float(
            ckpt.get("control_dt", 0.02))}
    kind = _kind(config, str(path))
    actor = _build_actor(path, network, ckpt["actor"], expect, kind, pixel)
    return Policy(
        actor, pixel, float(robot["v_sp"]), float(robot["w_max"]), radius,
        {"updates": int(ckpt.get("updates", 0))}, kind["frame"], kind["sensor_rule"],
        kind["local_detour"],
    )


def checkpoint_network(ckpt: dict[str, Any], source: str = "checkpoint") -> NetworkConfig:
    """The network sizes a training checkpoint was written for.

    A checkpoint carries them as ``network``; older ones only inside their training config,
    nested (``config.network``) or as the flat keys of the first format (``config.sensor_width``
    …). Sizes absent from an old config were at their defaults when it was written.

    Raises
    ------
    MicrobotError
        Sizes that are not whole numbers > 0, naming the key.
    """
    if isinstance(ckpt.get("network"), dict):
        return NetworkConfig.from_dict(ckpt["network"], source, prefix="network.")
    config = ckpt.get("config") or {}
    if isinstance(config.get("network"), dict):
        return NetworkConfig.from_dict(config["network"], source, prefix="network.")
    flat = {k: config[k] for k in NetworkConfig.names() if k in config}
    return NetworkConfig.from_dict(flat, source)


def _build_actor(path: Path, cfg: NetworkConfig, tensors: dict, expect: NetworkConfig | None,
                 kind: dict[str, Any] | None = None, pixel: float = 2.5):
    if expect is not None and cfg != expect:
        diffs = [
            f"{k} {getattr(cfg, k)} (expected {getattr(expect, k)})"
            for k in cfg.as_dict() if getattr(cfg, k) != getattr(expect, k)
        ]
        raise ModelError(f"{path}: policy was built for another network: {', '.join(diffs)}")
    if kind is not None and kind["action"] == "residual":
        actor = ResidualActor(cfg, kind["residual_scale"], kind["greedy_turn"], zero_init=False,
                              base=kind["residual_base"], gate=kind["residual_gate"],
                              gains=kind["gains"], pixel=pixel)
    else:
        actor = Actor(cfg)
    try:
        actor.load_state_dict(tensors, strict=True)
    except (RuntimeError, KeyError) as exc:
        raise ModelError(
            f"{path}: weights do not fit the network their metadata describes "
            f"({str(exc).splitlines()[0][:100]})"
        ) from None
    actor.eval()
    return actor
