"""What a scene is: the vessel, flow and robot kinds, and the resolved spec dataclasses with
every default (docs/method.md §2, §9). Lengths in a, speeds in a/τ, times in τ.

Each default is written once, here; the YAML blocks of :mod:`planner.config.scene_file` are
generated from these dataclasses.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path
from typing import Any, Optional

import numpy as np

from planner.config.network_graph import INSIDE_EXCESS, NetworkArrays, network_arrays
from planner.config.surface import END_INSET
from planner.config.tree import tree_network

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
    NETWORK = "network"
    TREE = "tree"
    MESH = "mesh"
    VOLUME = "volume"


class FlowKind(_Kind):
    """The background-flow kinds (docs/method.md §1), in the order of the kernels' codes."""

    NONE = "none"
    UNIFORM = "uniform"
    POISEUILLE = "poiseuille"


class MotionKind(_Kind):
    """How red blood cells move (docs/method.md §2, moving cells)."""

    STATIC = "static"
    FLOW = "flow"
    BROWNIAN = "brownian"


#: The vessel kinds as the YAML spells them, in kernel-code order.
VESSEL_KINDS: tuple[str, ...] = tuple(k.value for k in VesselKind)
#: The flow kinds as the YAML spells them, in kernel-code order.
FLOW_KINDS: tuple[str, ...] = tuple(k.value for k in FlowKind)
#: The cell-motion kinds as the YAML spells them.
MOTION_KINDS: tuple[str, ...] = tuple(k.value for k in MotionKind)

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
    VesselKind.NETWORK: ("nodes", "edges", "file", "scale"),
    VesselKind.TREE: ("generations", "root_radius", "root_length", "length_ratio", "angle",
                      "seed"),
    VesselKind.MESH: ("file", "scale"),
    VesselKind.VOLUME: ("file", "scale", "label", "threshold", "spacing", "component", "smooth"),
}

#: The kinds whose lumen is a network of round cones (a tree is expanded to one).
NETWORK_KINDS: tuple[str, ...] = (VesselKind.NETWORK, VesselKind.TREE)
#: The kinds whose lumen is a closed triangle surface tested through a clearance field (a
#: volume's surface is the iso-surface of its mask, :mod:`planner.config.volume_file`).
SURFACE_KINDS: tuple[str, ...] = (VesselKind.MESH, VesselKind.VOLUME)


@dataclass(frozen=True)
class VesselSpec:
    """Vessel geometry (docs/method.md §2). Unused fields keep their defaults and are ignored.

    ``kind`` is one of :data:`VESSEL_KINDS`. A network's ``nodes`` are ``(x, y, z, radius)``
    and its ``edges`` ``(i, j)`` or ``(i, j, r_i, r_j)`` (node indices, then the edge's own end
    radii); a tree's fields are those of :mod:`planner.config.tree` (``angle`` in degrees); a
    mesh's, a volume's or a centreline network's ``file`` is an absolute path once the scene is
    read and ``scale`` is a per file unit (a network read from a file also holds the nodes and
    edges read). A volume's ``label`` or ``threshold`` picks the lumen voxels, ``spacing``
    (header units) overrides the voxel size, ``component`` is ``largest``, ``all`` or the rank
    (1 = largest) of the 26-connected part kept, ``smooth`` a Gaussian σ in voxels
    (:mod:`planner.config.volume_file`).
    """

    kind: str
    radius: float = 50.0
    length: float = 500.0
    k1: float = 0.05
    k2: float = 0.02
    r0: float = 10.0
    r1: float = 15.0
    r_avg: float = 25.0
    nodes: Optional[tuple[tuple[float, float, float, float], ...]] = None
    edges: Optional[tuple[tuple[float, ...], ...]] = None
    generations: int = 3
    root_radius: float = 25.0
    root_length: float = 150.0
    length_ratio: float = 0.8
    angle: float = 35.0
    seed: int = 0
    file: Optional[str] = None
    scale: float = 1.0
    label: Optional[float] = None
    threshold: Optional[float] = None
    spacing: Optional[tuple[float, float, float]] = None
    component: str = "largest"
    smooth: float = 0.0

    def __post_init__(self) -> None:
        # Lists given in code become the tuples a scene file gives (hashable, comparable).
        try:
            if self.nodes is not None:
                object.__setattr__(self, "nodes", tuple(tuple(float(v) for v in n)
                                                        for n in self.nodes))
            if self.edges is not None:
                object.__setattr__(self, "edges", tuple(
                    (int(e[0]), int(e[1])) + tuple(float(r) for r in e[2:]) for e in self.edges))
            if self.spacing is not None:
                object.__setattr__(self, "spacing", tuple(float(v) for v in self.spacing))
            if not isinstance(self.component, str):
                object.__setattr__(self, "component", str(self.component))
        except (TypeError, ValueError, IndexError):
            pass  # left as given: the scene reader's checks say what is wrong

    def as_yaml(self) -> dict:
        out: dict[str, Any] = {"kind": self.kind}
        for key in VESSEL_KEYS[self.kind]:
            value = getattr(self, key)
            if self.kind == VesselKind.NETWORK and (key in ("nodes", "edges")) == \
                    (self.file is not None):
                continue  # a network is written as its file or as its lists, not both
            if value is None:
                continue  # an optional key not given (a volume's label, threshold, spacing)
            if key == "spacing":
                value = list(value)
            elif key == "nodes":
                value = [list(n) for n in value]
            elif key == "edges":  # indices as ints, radii as floats
                value = [[int(e[0]), int(e[1])] + [float(r) for r in e[2:]] for e in value]
            out[key] = value
        return out

    def describe(self) -> str:
        """The vessel in a few words, for every picture and table: its kind and size
        (``straight, R 50, L 500``; ``volume vessel.nii.gz``; ``tree of 3 generations, 15
        segments``). Lengths in a."""
        name = Path(self.file).name if self.file else ""
        if self.kind == VesselKind.FREE:
            return "free space"
        if self.kind == VesselKind.STRAIGHT:
            return f"straight, R {self.radius:g}, L {self.length:g}"
        if self.kind == VesselKind.CURVED:
            return (f"curved, r1 {self.r1:g}, R {self.r_avg:g} ± {self.r0:g}, "
                    f"L {self.length:g}")
        if self.kind == VesselKind.TREE:
            return (f"tree of {self.generations} generations, {2 ** (self.generations + 1) - 1} "
                    f"segments, root R {self.root_radius:g}")
        if self.kind == VesselKind.NETWORK:
            segments = f"{len(self.edges or ())} segment{'s' if len(self.edges or ()) != 1 else ''}"
            return f"network {name}, {segments}" if name else f"network of {segments}"
        return f"{self.kind} {name}"

    def network_arrays(self) -> NetworkArrays:
        """The network of a network or tree vessel (a tree expanded by
        :func:`~planner.config.tree.tree_network`), every edge radius resolved. Built once per
        spec."""
        if self.kind not in NETWORK_KINDS:
            raise ValueError(f"a {self.kind} vessel is not a network")
        return _network_of(self)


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
class MotionSpec:
    """How the cells move (docs/method.md §2, moving cells), the YAML's ``rbc.motion``.

    ``kind`` is one of :data:`MOTION_KINDS`: ``static`` (frozen, the default), ``flow``
    (carried by the scene's flow and turned by half its vorticity) or ``brownian``. ``d_t``
    (a²/τ) and ``d_r`` (1/τ) add translational and rotational diffusion to either moving kind;
    a static cell takes neither.
    """

    kind: str = MotionKind.STATIC.value
    d_t: float = 0.0
    d_r: float = 0.0

    @property
    def moving(self) -> bool:
        """False for static cells (nothing to advance)."""
        return self.kind != MotionKind.STATIC

    def as_yaml(self) -> dict:
        return {"kind": self.kind, "d_t": self.d_t, "d_r": self.d_r}


@dataclass(frozen=True)
class RbcSpec:
    """Red-blood-cell population: placed (volume fraction, scale range, placement seed) or,
    when ``cells`` is not None, listed (the YAML's ``cells`` or ``file``; nothing is placed);
    ``motion`` says how they move once placed (static by default)."""

    volume_fraction: float = 0.0
    scale: tuple[float, float] = (1.5, 2.0)
    seed: int = 0
    cells: Optional[tuple[CellSpec, ...]] = None
    motion: MotionSpec = MotionSpec()


@dataclass(frozen=True)
class PulsatileSpec:
    """A flow that pulses with the heart (docs/method.md §1), the YAML's ``flow.pulsatile``:
    every flow kind is scaled by ``1 + amplitude sin(2π t / period)``, t from the start of the
    run (τ). Quasi-steady: the profile keeps its shape."""

    period: float = 0.5
    """T, τ (> 0)."""
    amplitude: float = 0.0
    """A, 0 ≤ A < 1 (0: steady)."""

    def factor(self, time_tau, span_tau: float = 0.0):
        """The flow's scale at ``time_tau`` (τ; a float or an array of times); with
        ``span_tau`` > 0 its mean over [time_tau, time_tau + span_tau] (what a control step of
        that length feels)."""
        w = 2.0 * math.pi / self.period
        t = np.asarray(time_tau, dtype=np.float64)
        if span_tau <= 0:
            out = 1.0 + self.amplitude * np.sin(w * t)
        else:
            out = 1.0 + self.amplitude * (np.cos(w * t) - np.cos(w * (t + span_tau))) / (
                w * span_tau)
        return float(out) if out.ndim == 0 else out

    def as_yaml(self) -> dict:
        return {"period": self.period, "amplitude": self.amplitude}


@dataclass(frozen=True)
class FlowSpec:
    """Background flow u(r): none, uniform (``velocity``, a/τ) or Poiseuille (``max_speed``).

    ``kind`` is one of :data:`FLOW_KINDS`. ``max_speed`` is the signed centreline speed along
    the axis tangent (+z): a negative value flows toward z = 0. ``pulsatile``, when given,
    scales the flow in time (:class:`PulsatileSpec`).
    """

    kind: str = FlowKind.NONE.value
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_speed: float = 0.0
    pulsatile: Optional[PulsatileSpec] = None

    def factor(self, time_tau, span_tau: float = 0.0):
        """The pulse's scale of the flow at ``time_tau`` (1 for a steady flow); see
        :meth:`PulsatileSpec.factor`."""
        if self.pulsatile is None:
            return 1.0 if np.ndim(time_tau) == 0 else np.ones(np.shape(time_tau))
        return self.pulsatile.factor(time_tau, span_tau)


@dataclass(frozen=True)
class TrackingSpec:
    """How the robot's position is known (docs/method.md §1), the YAML's ``robot.tracking``:
    what a camera gives the controllers and the re-planner. The simulation's truth is not
    changed by it."""

    noise: float = 0.0
    """σ, a: Gaussian noise on each coordinate of every position measured."""
    latency: int = 0
    """k, control steps: a measurement reaches the controller this many steps late."""
    every: int = 1
    """m, control steps: a new measurement every this many steps (held in between)."""

    @property
    def perfect(self) -> bool:
        """True positions, at once, every step (the paper's setting)."""
        return self.noise == 0 and self.latency == 0 and self.every == 1

    def as_yaml(self) -> dict:
        return {"noise": self.noise, "latency": self.latency, "every": self.every}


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
    tracking: TrackingSpec = TrackingSpec()
    """What the controllers see of the robot's position (default: the truth, at once)."""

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
        if self.start is not None and self.target is not None:
            return  # a mesh's defaults read its file: only look them up when needed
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
        moving = self.rbc.motion.moving
        if self.vessel.kind != VesselKind.FREE or self.rbc.cells is not None or moving:
            out["rbc"] = {
                "volume_fraction": self.rbc.volume_fraction,
                "scale": list(self.rbc.scale),
                "seed": self.rbc.seed,
            }
            if self.rbc.cells is not None:  # written out in full: the copy needs no cell file
                out["rbc"]["cells"] = [c.as_record() for c in self.rbc.cells]
            if moving:  # static cells write nothing: scene files from before stay as they were
                out["rbc"]["motion"] = self.rbc.motion.as_yaml()
        flow: dict[str, Any] = {"kind": self.flow.kind}
        if self.flow.kind == FlowKind.UNIFORM:
            flow["velocity"] = list(self.flow.velocity)
        elif self.flow.kind == FlowKind.POISEUILLE:
            flow["max_speed"] = self.flow.max_speed
        if self.flow.pulsatile is not None:
            flow["pulsatile"] = self.flow.pulsatile.as_yaml()
        out["flow"] = flow
        robot = dict(vars(self.robot))
        robot.pop("tracking")
        if not self.robot.tracking.perfect:  # scene files from before stay as they were
            robot["tracking"] = self.robot.tracking.as_yaml()
        out["robot"] = robot
        out["start"] = list(self.start)
        out["target"] = list(self.target)
        return out


@functools.lru_cache(maxsize=16)
def _network_of(spec: VesselSpec) -> NetworkArrays:
    if spec.kind == VesselKind.TREE:
        nodes, edges = tree_network(spec)
    else:
        nodes, edges = spec.nodes, spec.edges
    arrays = network_arrays(nodes, edges)
    for a in arrays:
        a.flags.writeable = False  # shared by every caller of the cache
    return arrays


def default_endpoints(vessel: VesselSpec) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Default start and target: the vessel axis one robot radius inside each end; free space:
    origin to (30, 30, 30), one of the eight free-space targets of docs/method.md §8.

    Networks and trees: 1 a (plus 1e-9 of it) inside the first and second open ends in node
    order (a tree's root and first leaf). Meshes: :data:`~planner.config.surface.END_INSET`
    inside the first two capped ends, along their inward normals. A volume whose lumen leaves the image: the same
    inset inside the two capped ends farthest apart along the lumen, the start at the wider
    (a trunk). A closed mesh (fewer than two capped ends) or volume: the two ends of its
    centreline graph farthest apart along it (:mod:`planner.config.centreline_graph`).
    """
    if vessel.kind == VesselKind.FREE:
        return (0.0, 0.0, 0.0), (30.0, 30.0, 30.0)
    if vessel.kind in NETWORK_KINDS:
        arrays = vessel.network_arrays()
        return arrays.inside_point(0), arrays.inside_point(1)
    if vessel.kind in SURFACE_KINDS:
        return _surface_endpoints(vessel)
    z0, z1 = ROBOT_RADIUS, vessel.length - ROBOT_RADIUS
    if vessel.kind == VesselKind.STRAIGHT:
        return (0.0, 0.0, z0), (0.0, 0.0, z1)
    return (
        (0.0, vessel.r1 * math.cos(vessel.k1 * z0), z0),
        (0.0, vessel.r1 * math.cos(vessel.k1 * z1), z1),
    )


def _surface_endpoints(vessel: VesselSpec) -> tuple[tuple[float, ...], tuple[float, ...]]:
    from planner.config.centreline_graph import surface_centreline
    from planner.config.surface import vessel_surface

    ends = vessel_surface(vessel).ends
    if len(ends) < 2:
        return surface_centreline(vessel).default_endpoints()
    pair = (0, 1)
    if vessel.kind == VesselKind.VOLUME:  # a mesh's file order is the user's; a mask has none
        a, b = surface_centreline(vessel).farthest_pair(np.stack([e.center for e in ends]))
        pair = (a, b) if ends[a].radius >= ends[b].radius else (b, a)  # start at the wider
    points = []
    for k in pair:
        p = np.asarray(ends[k].center, dtype=float) + END_INSET * (1.0 + INSIDE_EXCESS) * \
            np.asarray(ends[k].normal, dtype=float)
        points.append((float(p[0]), float(p[1]), float(p[2])))
    return points[0], points[1]
