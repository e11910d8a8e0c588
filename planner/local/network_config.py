"""The sizes of the actor and critic (docs/method.md §4), without torch: what a policy file's
metadata and a training config carry, readable by commands that never build a network."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping

from planner.errors import MicrobotError


@dataclass(frozen=True)
class NetworkConfig:
    """Sizes of the actor and critic (defaults: SI 3.1).

    The one place these sizes and their defaults are written: the training config nests one
    (``TrainConfig.network``), and policy files and training checkpoints carry one, so a
    policy is rebuilt from its file alone.
    """

    sensor_width: int = 11
    """Voxels per side W of the sensor image."""
    conv1_filters: int = 32
    """Filters of the first Conv3d."""
    conv2_filters: int = 64
    """Filters of the second Conv3d."""
    goal_units: int = 32
    """Units of the layer that embeds the goal 6-vector (critic: goal and action)."""
    merge_units: int = 64
    """Units of the layer after the image and goal features merge."""

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The field names, in declaration order."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "network",
                  prefix: str = "") -> "NetworkConfig":
        """Sizes from a mapping of field: whole number; missing fields keep their default.

        Raises
        ------
        MicrobotError
            An unknown name, a value that is not a whole number, or a size that makes no
            network, naming the key as ``{source}: {prefix}{key}``.
        """
        if not isinstance(data, Mapping):
            raise MicrobotError(f"{source}: {prefix.rstrip('.') or 'network'}: expected a "
                                f"mapping of {', '.join(cls.names())}")
        known = cls.names()
        kwargs = {}
        for key, value in data.items():
            if key not in known:
                raise MicrobotError(f"{source}: {prefix}{key}: unknown network option "
                                    f"(expected one of {', '.join(known)})")
            whole = (isinstance(value, (int, float)) and not isinstance(value, bool)
                     and math.isfinite(value) and float(value) == int(value))
            if not whole:
                raise MicrobotError(f"{source}: {prefix}{key}: expected a whole number, "
                                    f"got {value!r}")
            kwargs[key] = int(value)
        cfg = cls(**kwargs)
        cfg.validate(source, prefix)
        return cfg

    def validate(self, source: str = "network", prefix: str = "") -> None:
        """Refuse sizes that build no network: every size > 0, the sensor width odd (the
        robot sits in the centre voxel)."""
        for key in self.names():
            if getattr(self, key) <= 0:
                raise MicrobotError(f"{source}: {prefix}{key}: must be > 0 "
                                    f"(got {getattr(self, key)})")
        if self.sensor_width % 2 == 0:
            raise MicrobotError(f"{source}: {prefix}sensor_width: must be odd "
                                f"(got {self.sensor_width})")

    def trunk_features(self) -> int:
        side = ((self.sensor_width + 1) // 2 + 1) // 2
        return self.conv2_filters * side**3
