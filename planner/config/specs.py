"""What a scene is: the vessel, flow and robot kinds, and the resolved spec dataclasses with
every default (docs/method.md §2, §9). Lengths in a, speeds in a/τ, times in τ.

Each default is written once, here; the YAML blocks of :mod:`planner.config.scene_file` are
generated from these dataclasses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any, Optional

# ---------------------------------------------------------------------------------------------
# The one list of each kind.


class _Kind(str, Enum):
    """A kind spelled as in the YAML; ``str()`` and f-strings give that spelling."""

    def __str__(self) -> str:
        return self.value


class VesselKind(_Kind):
    """The vessel kinds (docs/method.md §2); their order is the compiled kernels' code."""

    FREE = "free"
    STRAIGHT = "straight"
    CURVED = "curved"


class FlowKind(_Kind):
    """The background-flow kinds (docs/method.md §1), in the order of the kernels' codes."""

    NONE = "none"
    UNIFORM = "uniform"
    POISEUILLE = "poiseuille"


#: The vessel kinds as the YAML spells them, in kernel-code order.
VESSEL_KINDS: tuple[str, ...] = tuple(k.value for k in VesselKind)
#: The flow kinds as the YAML spells them, in kernel-code order.
FLOW_KINDS: tuple[str, ...] = tuple(k.value for k in FlowKind)

#: The robot radius a: the unit of every length, and the clearance a robot centre keeps from
#: the vessel wall, its ends and every cell.
ROBOT_RADIUS = 1.0


# ---------------------------------------------------------------------------------------------
# Resolved specs: plain frozen dataclasses with every value filled in. Their defaults are the
# scene defaults.

#: The geometry keys each vessel kind takes (besides ``kind``).
VESSEL_KEYS: dict[str, tuple[str, ...]] = {
    VesselKind.FREE: (),
    VesselKind.STRAIGHT: ("radius", "length"),
    VesselKind.CURVED: ("length", "k1", "k2", "r0", "r1", "r_avg"),
}


@dataclass(frozen=True)
class VesselSpec:
    """Vessel geometry (docs/method.md §2). Unused fields keep their defaults and are ignored.

    ``kind`` is one of :data:`VESSEL_KINDS`.
    """

    kind: str
    radius: float = 50.0
    length: float = 500.0
    k1: float = 0.05
    k2: float = 0.02
    r0: float = 10.0
    r1: float = 15.0
    r_avg: float = 25.0

    def as_yaml(self) -> dict:
        out: dict[str, Any] = {"kind": self.kind}
        for key in VESSEL_KEYS[self.kind]:
            out[key] = getattr(self, key)
        return out


@dataclass(frozen=True)
class CellSpec:
    """One listed cell (docs/method.md §2), the record ``scene --json`` prints: ``center`` (a),
    a unit ``axis`` (normalised when the scene is read), ``scale`` s > 0 (8 s across)."""

    center: tuple[float, float, float]
    axis: tuple[float, float, float]
    scale: float

    def as_record(self) -> dict:
        return {"center": list(self.center), "axis": list(self.axis), "scale": self.scale}


@dataclass(frozen=True)
class RbcSpec:
    """Red-blood-cell population: placed (volume fraction, scale range, placement seed) or,
    when ``cells`` is not None, listed (the YAML's ``cells`` or ``file``; nothing is placed)."""

    volume_fraction: float = 0.0
    scale: tuple[float, float] = (1.5, 2.0)
    seed: int = 0
    cells: Optional[tuple[CellSpec, ...]] = None


@dataclass(frozen=True)
class FlowSpec:
    """Background flow u(r): none, uniform (``velocity``, a/τ) or Poiseuille (``max_speed``).

    ``kind`` is one of :data:`FLOW_KINDS`. ``max_speed`` is the signed centreline speed along
    the axis tangent (+z): a negative value flows toward z = 0.
    """

    kind: str = FlowKind.NONE.value
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_speed: float = 0.0


@dataclass(frozen=True)
class RobotSpec:
    """Robot and integration parameters of Eq. 1 (docs/method.md §1)."""

    v_sp: float = 100.0
    r_vw: float = 1.0
    d_t: float = 4.0 / 3.0
    d_r: float = 1.0
    control_dt: float = 0.02
    substeps: int = 100
    noise: bool = True

    @property
    def w_max(self) -> float:
        """Largest turn rate, rad/τ: the tightest turn has radius r_vw."""
        return self.v_sp / self.r_vw


@dataclass(frozen=True)
class SceneSpec:
    """A whole scene: everything needed to rebuild the world and the run, as plain values.

    ``start`` and ``target`` (a) default to :func:`default_endpoints` of the vessel.
    """

    vessel: VesselSpec
    rbc: RbcSpec = field(default_factory=RbcSpec)
    flow: FlowSpec = field(default_factory=FlowSpec)
    robot: RobotSpec = field(default_factory=RobotSpec)
    start: Optional[tuple[float, float, float]] = None
    target: Optional[tuple[float, float, float]] = None

    def __post_init__(self) -> None:
        start, target = default_endpoints(self.vessel)
        if self.start is None:
            object.__setattr__(self, "start", start)
        if self.target is None:
            object.__setattr__(self, "target", target)

    def with_overrides(self, **changes: Any) -> "SceneSpec":
        """A copy with top-level fields replaced (``start``, ``target``, ``robot``...)."""
        return replace(self, **changes)

    def as_yaml(self) -> dict:
        """The scene as a YAML-ready dict that :func:`parse_scene` reads back to an equal spec."""
        out: dict[str, Any] = {"vessel": self.vessel.as_yaml()}
        if self.vessel.kind != VesselKind.FREE or self.rbc.cells is not None:
            out["rbc"] = {
                "volume_fraction": self.rbc.volume_fraction,
                "scale": list(self.rbc.scale),
                "seed": self.rbc.seed,
            }
            if self.rbc.cells is not None:  # written out in full: the copy needs no cell file
                out["rbc"]["cells"] = [c.as_record() for c in self.rbc.cells]
        flow: dict[str, Any] = {"kind": self.flow.kind}
        if self.flow.kind == FlowKind.UNIFORM:
            flow["velocity"] = list(self.flow.velocity)
        elif self.flow.kind == FlowKind.POISEUILLE:
            flow["max_speed"] = self.flow.max_speed
        out["flow"] = flow
        out["robot"] = dict(vars(self.robot))
        out["start"] = list(self.start)
        out["target"] = list(self.target)
        return out


def default_endpoints(vessel: VesselSpec) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Default start and target: the vessel axis one robot radius inside each end; free space:
    origin to (30, 30, 30), one of the eight free-space targets of docs/method.md §8."""
    if vessel.kind == VesselKind.FREE:
        return (0.0, 0.0, 0.0), (30.0, 30.0, 30.0)
    z0, z1 = ROBOT_RADIUS, vessel.length - ROBOT_RADIUS
    if vessel.kind == VesselKind.STRAIGHT:
        return (0.0, 0.0, z0), (0.0, 0.0, z1)
    return (
        (0.0, vessel.r1 * math.cos(vessel.k1 * z0), z0),
        (0.0, vessel.r1 * math.cos(vessel.k1 * z1), z1),
    )
