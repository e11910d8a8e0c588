"""Policy files: the network's weights as safetensors plus what the local layer's stages need.

Safetensors holds only tensors and a JSON header, so reading a policy can never run code.
Training checkpoints (``.pt``) are read with ``torch.load(weights_only=True)``, which refuses
anything but tensors and plain containers. Both carry their network sizes, so a policy is
rebuilt from the file alone, without the trainer's configuration code.

Metadata (all strings): ``format = microbot-policy``, ``network`` (JSON of
:class:`~planner.local.networks.NetworkConfig`), ``sensor_pixel`` (a), ``v_sp`` and
``w_max`` (the robot the policy was trained for, a/τ and rad/τ), ``success_radius`` (a),
``info`` (free-form training facts), and what the stages of :mod:`planner.local.stages` need:

- ``frame`` (``authors`` | ``goal-aligned``) and ``sensor_rule`` (``cells`` | ``feasible``):
  the observation (:mod:`planner.local.observe`);
- ``base_law`` (``none`` | ``greedy`` | ``potential``) and ``correction_bound`` (ρ), with
  ``greedy_turn`` (rad per step at |w| = 1 for the training robot) and, for ``potential``,
  ``potential_k_rep`` (a) and ``potential_range`` (a): stage (b);
- ``local_detour`` (``none`` | ``sensor``): whether stage (a) moves the sub-goal.

**Older files** (written before the stages; they have ``action`` instead of ``base_law``) load
through :func:`convert_legacy`, the one conversion: ``action: plain`` (or no ``action``: the
first format, the authors' frame and ``cells`` rule) is base law ``none``; ``action:
residual`` is its ``residual_base`` (default ``greedy``) with ρ = ``residual_scale``. Their
``residual_gate`` (``always`` | ``ahead`` | ``clear``) is dropped: the only blocked test is
now stage (a)'s, so such a file flies its correction where the straight way is blocked.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from planner.errors import MicrobotError, ModelError
from planner.util.resources import default_policy_path
from planner.local.network_config import NetworkConfig
from planner.local.repulsion import PotentialGains
from planner.local.stages import BASE_LAWS, Stages

FORMAT = "microbot-policy"
DEFAULT_MODEL = default_policy_path()


if TYPE_CHECKING:  # torch and the network load with a policy file, not with this module
    from planner.local.networks import Actor


@dataclass
class Policy:
    """A loaded network and what the stages need to fly it."""

    actor: Actor
    """f_θ, the SI 3.1 actor network (the learned correction, or the whole action)."""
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
    """``sensor``: stage (a) moves the sub-goal onto the way round what blocks; ``none``: the
    sub-goal is the proxy."""
    base_law: str = "none"
    """Stage (b)'s base law (:data:`~planner.local.stages.BASE_LAWS`)."""
    correction_bound: float = 0.0
    """ρ: the learned correction moves an action by at most this (with a base law)."""
    greedy_turn: float = 2.0
    """Rad per control step at |w| = 1 for the training robot (w*_max Δt)."""
    gains: PotentialGains = field(default_factory=PotentialGains)
    """The potential law's field (``base_law: potential``)."""

    @property
    def network(self) -> NetworkConfig:
        return self.actor.cfg

    def stages(self, local_detour: str | None = None) -> Stages:
        """Stages (a) and (b) of this policy (``local_detour`` overrides the file's)."""
        detour = (local_detour or self.local_detour) == "sensor"
        return Stages(self.base_law, self.greedy_turn, self.network.sensor_width,
                      self.sensor_pixel, detour, self.gains, self.actor,
                      self.correction_bound)


FRAMES = ("authors", "goal-aligned")
SENSOR_RULES = ("cells", "feasible")
LOCAL_DETOURS = ("none", "sensor")


def save_policy(path: str | Path, policy: Policy) -> None:
    """Write ``policy`` as a policy file, atomically (module docstring: the metadata)."""
    from safetensors.torch import save_file

    from planner.util.atomic import atomic_path

    meta = {
        "format": FORMAT,
        "network": json.dumps(policy.actor.cfg.as_dict()),
        "sensor_pixel": repr(float(policy.sensor_pixel)),
        "v_sp": repr(float(policy.v_sp)),
        "w_max": repr(float(policy.w_max)),
        "success_radius": repr(float(policy.success_radius)),
        "info": json.dumps(policy.info or {}),
        "frame": policy.frame,
        "sensor_rule": policy.sensor_rule,
        "base_law": policy.base_law,
        "correction_bound": repr(float(policy.correction_bound)),
        "greedy_turn": repr(float(policy.greedy_turn)),
        "local_detour": policy.local_detour,
    }
    if policy.base_law == "potential":
        meta["potential_k_rep"] = repr(float(policy.gains.k_rep))
        meta["potential_range"] = repr(float(policy.gains.range_a))
    tensors = {k: v.detach().cpu().contiguous() for k, v in policy.actor.state_dict().items()}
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
        kind = stage_kind(meta, str(path))
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"{path}: policy metadata is incomplete or corrupt ({exc})") from None
    actor = _build_actor(path, cfg, tensors, expect)
    return Policy(actor, pixel, v_sp, w_max, radius, info, **kind)


def convert_legacy(meta: dict[str, Any]) -> dict[str, Any]:
    """Metadata of a file (or training config) written before the stages, as today's keys
    (module docstring); metadata that has ``base_law`` is returned as it is."""
    if "base_law" in meta:
        return dict(meta)
    out = {k: v for k, v in meta.items()
           if k not in ("action", "residual_scale", "residual_base", "residual_gate")}
    if str(meta.get("action", "plain")) == "residual":
        out["base_law"] = str(meta.get("residual_base", "greedy"))
        out["correction_bound"] = meta.get("residual_scale", 0.5)
    else:
        out["base_law"] = "none"
        out["correction_bound"] = 0.0
    return out


def stage_kind(meta: dict[str, Any], source: str) -> dict[str, Any]:
    """The :class:`Policy` fields the stages need, from metadata (a policy file's or a
    checkpoint's config; older ones through :func:`convert_legacy`), checked."""
    meta = convert_legacy(meta)
    kind = {
        "frame": str(meta.get("frame", "authors")),
        "sensor_rule": str(meta.get("sensor_rule", "cells")),
        "local_detour": str(meta.get("local_detour", "none")),
        "base_law": str(meta["base_law"]),
        "correction_bound": float(meta.get("correction_bound", 0.0)),
        "greedy_turn": float(meta.get("greedy_turn", 2.0)),
        "gains": PotentialGains(float(meta.get("potential_k_rep", PotentialGains.k_rep)),
                                float(meta.get("potential_range", PotentialGains.range_a))),
    }
    for key, allowed in (("frame", FRAMES), ("sensor_rule", SENSOR_RULES),
                         ("base_law", BASE_LAWS), ("local_detour", LOCAL_DETOURS)):
        if kind[key] not in allowed:
            raise ModelError(f"{source}: policy {key} {kind[key]!r} is not one of "
                             f"{', '.join(allowed)}")
    if not 0.0 <= kind["correction_bound"] <= 2.0:
        raise ModelError(f"{source}: policy correction_bound {kind['correction_bound']} is not "
                         "in [0, 2]")
    return kind


def _load_checkpoint(path: Path, expect: NetworkConfig | None) -> Policy:
    import pickle

    import warnings

    try:
        with warnings.catch_warnings():  # a refused payload is our message, not torch's
            warnings.simplefilter("ignore")
            ckpt = torch_load(path)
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
    kind = stage_kind(config, str(path))
    actor = _build_actor(path, network, ckpt["actor"], expect)
    return Policy(actor, pixel, float(robot["v_sp"]), float(robot["w_max"]), radius,
                  {"updates": int(ckpt.get("updates", 0))}, **kind)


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


def torch_load(path: Path) -> dict:
    """``torch.load`` of plain weights only (``weights_only=True``: a file that would run code
    is refused), onto the CPU."""
    import torch  # only here and for a network: classical controllers never import torch

    return torch.load(path, map_location="cpu", weights_only=True)


def _build_actor(path: Path, cfg: NetworkConfig, tensors: dict,
                 expect: NetworkConfig | None) -> Actor:
    from planner.local.networks import Actor

    if expect is not None and cfg != expect:
        diffs = [
            f"{k} {getattr(cfg, k)} (expected {getattr(expect, k)})"
            for k in cfg.as_dict() if getattr(cfg, k) != getattr(expect, k)
        ]
        raise ModelError(f"{path}: policy was built for another network: {', '.join(diffs)}")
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
