"""Scene files: the YAML contract of docs/method.md §9, validated, with every default filled in.

A scene file has the blocks ``vessel`` (required), ``rbc``, ``flow``, ``robot``, ``start`` and
``target``. Unknown keys, values of the wrong type or sign and impossible combinations are
rejected with a :class:`~planner.errors.SceneError` whose message starts with the key, e.g.
``vessel.radius: must be > 0 (got -3)``.

The YAML blocks that pydantic validates are generated from the spec dataclasses of
:mod:`planner.config.specs` (:func:`_yaml_block`), so a key, its type and its default cannot
drift apart.
"""

from __future__ import annotations

import dataclasses
import math
import re
import typing
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal, Optional

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, create_model
from pydantic.functional_validators import BeforeValidator
from typing_extensions import Annotated

from planner.config.specs import (FLOW_KINDS, MOTION_KINDS, VESSEL_KINDS, CellSpec, FlowKind,
                                  FlowSpec, MotionKind, MotionSpec, PulsatileSpec, RbcSpec,
                                  RobotSpec, SceneSpec, TrackingSpec, VesselKind, VesselSpec)
from planner.config.vessel_block import positive, resolve_vessel
from planner.errors import SceneError
from planner.util.resources import bundled_scene_names, resolve_scene_path
from planner.util.textfile import read_json, read_text

# ---------------------------------------------------------------------------------------------
# Strict scalar types: YAML happily turns `radius: yes` into True and `radius: "5"` into a
# string; a scene file with either is a mistake, not something to coerce.


def _real(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"expected a finite number, got {value!r}")
    return value


def _integer(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"expected a whole number, got {value!r}")
    if isinstance(value, float) and not value.is_integer():
        raise ValueError(f"expected a whole number, got {value!r}")
    return int(value)


def _boolean(value: Any) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"expected true or false, got {value!r}")
    return value


def _vector3(value: Any) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ValueError(f"expected a list of three numbers [x, y, z], got {value!r}")
    return tuple(_real(v) for v in value)  # type: ignore[return-value]


def _text(value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ValueError(f"expected a file name, got {value!r}")
    return value


def _cell_list(value: Any) -> Any:
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"expected a list of cells, each {{center, axis, scale}}, got {value!r}")
    return value


def _list(value: Any) -> Any:
    # The entries are checked by planner.config.network_graph, whose errors name the index.
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"expected a list, got {value!r}")
    return value


def _component(value: Any) -> str:
    # A rank is kept as its digits (the spec's field is a str), and read back from them.
    if isinstance(value, str) and (value in ("largest", "all") or
                                   (value.isdigit() and int(value) >= 1)):
        return value
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"expected largest, all or a rank 1, 2, ... (1 = the largest part), "
                         f"got {value!r}")
    return str(value)


def _pair(value: Any) -> Any:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ValueError(f"expected [min, max], got {value!r}")
    return value


Real = Annotated[float, BeforeValidator(_real)]
Integer = Annotated[int, BeforeValidator(_integer)]
Boolean = Annotated[bool, BeforeValidator(_boolean)]
Vector3 = Annotated[tuple[float, float, float], BeforeValidator(_vector3)]
Pair = Annotated[tuple[Real, Real], BeforeValidator(_pair)]
Text = Annotated[str, BeforeValidator(_text)]
AnyList = Annotated[Any, BeforeValidator(_list)]

#: The strict YAML type of each annotation the spec dataclasses use.
_STRICT_TYPES: dict[Any, Any] = {
    float: Real,
    int: Integer,
    bool: Boolean,
    tuple[float, float, float]: Vector3,
    tuple[float, float]: Pair,
}


# ---------------------------------------------------------------------------------------------
# The YAML blocks, generated from the specs.


class _Block(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _yaml_block(spec: type, unset: tuple[str, ...] = (), yaml_only: Optional[dict] = None,
                **types: Any) -> type[_Block]:
    """The pydantic model of one YAML block: a key per field of the dataclass ``spec``.

    Each key has the strict type of its field's annotation (or the one given in ``types``) and
    the field's default, except the keys in ``unset``: those default to None, "not given",
    because their meaning depends on other keys (the resolver fills them in). ``yaml_only``
    adds keys that the resolver turns into fields (``rbc.file`` becomes ``cells``), each
    ``name: (type, default)``.
    """
    hints = typing.get_type_hints(spec)
    keys: dict[str, Any] = {}
    for f in dataclasses.fields(spec):
        kind = types.get(f.name, _STRICT_TYPES.get(hints[f.name]))
        if kind is None:
            raise TypeError(f"{spec.__name__}.{f.name}: no strict YAML type for {hints[f.name]}")
        if f.name in unset:
            keys[f.name] = (Optional[kind], None)
        elif f.default is dataclasses.MISSING:
            keys[f.name] = (kind, ...)
        else:
            keys[f.name] = (kind, f.default)
    keys.update(yaml_only or {})
    return create_model(f"_{spec.__name__}Block", __base__=_Block, **keys)


_VesselBlock = _yaml_block(
    VesselSpec,
    unset=tuple(f.name for f in dataclasses.fields(VesselSpec) if f.name != "kind"),
    kind=Literal[VESSEL_KINDS],
    nodes=AnyList,
    edges=AnyList,
    file=Text,
    label=Real,
    threshold=Real,
    spacing=Vector3,
    component=Annotated[Any, BeforeValidator(_component)],
    smooth=Real,
)
_CellBlock = _yaml_block(CellSpec)
_MotionBlock = _yaml_block(MotionSpec, kind=Literal[MOTION_KINDS])
_RbcBlock = _yaml_block(
    RbcSpec,
    unset=("motion",),
    motion=_MotionBlock,
    cells=Optional[Annotated[list[_CellBlock], BeforeValidator(_cell_list)]],  # type: ignore
    yaml_only={"file": (Optional[Text], None)},
)
_PulsatileBlock = _yaml_block(PulsatileSpec)
_FlowBlock = _yaml_block(FlowSpec, unset=("velocity", "max_speed", "pulsatile"),
                         kind=Literal[FLOW_KINDS], pulsatile=_PulsatileBlock)
_TrackingBlock = _yaml_block(TrackingSpec)
_RobotBlock = _yaml_block(RobotSpec, unset=("tracking",), tracking=_TrackingBlock)


class _SceneFile(_Block):
    vessel: _VesselBlock  # type: ignore[valid-type]
    rbc: Optional[_RbcBlock] = None  # type: ignore[valid-type]
    flow: Optional[_FlowBlock] = None  # type: ignore[valid-type]
    robot: Optional[_RobotBlock] = None  # type: ignore[valid-type]
    start: Optional[Vector3] = None
    target: Optional[Vector3] = None


def _resolve_rbc(block: Any, vessel: VesselSpec, base: Optional[Path] = None) -> RbcSpec:
    if block is None:
        return RbcSpec()
    given = block.model_dump(exclude={"cells", "file", "motion"})
    spec = RbcSpec(**given, motion=_resolve_motion(block.motion))
    if not 0.0 <= spec.volume_fraction < 1.0:
        raise SceneError(
            f"rbc.volume_fraction: must be in [0, 1) (got {spec.volume_fraction:g}); "
            "0.10 means 10 % of the vessel volume"
        )
    lo, hi = spec.scale
    if lo <= 0 or hi < lo:
        raise SceneError(f"rbc.scale: expected 0 < min <= max (got [{lo:g}, {hi:g}])")
    if spec.seed < 0:
        raise SceneError(f"rbc.seed: must be >= 0 (got {spec.seed})")
    if block.cells is not None and block.file is not None:
        raise SceneError("rbc.file: give the cells either inline (cells) or in a file, not both")
    listed = block.cells is not None or block.file is not None
    if listed and spec.volume_fraction > 0:
        key = "cells" if block.cells is not None else "file"
        raise SceneError(
            f"rbc.{key}: listed cells exclude a volume_fraction (got {spec.volume_fraction:g}); "
            "drop one of the two"
        )
    if vessel.kind == VesselKind.FREE and spec.volume_fraction > 0:
        raise SceneError(
            "rbc.volume_fraction: free space holds no placed cells; use a straight or curved "
            "vessel, or list the cells (rbc.cells)"
        )
    if block.cells is not None:
        records = [c.model_dump() for c in block.cells]
        return replace(spec, cells=_listed_cells(records, "rbc.cells"))
    if block.file is not None:
        return replace(spec, cells=_cells_from_file(block.file, base))
    return spec


def _resolve_motion(block: Any) -> MotionSpec:
    if block is None:
        return MotionSpec()
    spec = MotionSpec(**block.model_dump())
    for key in ("d_t", "d_r"):
        value = getattr(spec, key)
        if value < 0:
            raise SceneError(f"rbc.motion.{key}: must be >= 0 (got {value:g})")
        if value > 0 and not spec.moving:
            raise SceneError(f"rbc.motion.{key}: static cells do not diffuse (got {value:g}); "
                             "use kind: brownian or kind: flow")
    return spec


def _check_motion(motion: MotionSpec, flow: FlowSpec) -> None:
    """The combinations of ``rbc.motion`` and ``flow`` that cannot be run."""
    if motion.kind == MotionKind.FLOW and flow.kind == FlowKind.NONE:
        raise SceneError("rbc.motion.kind: flow needs a flow to ride (flow.kind is none); give "
                         "the scene a uniform or poiseuille flow, or use kind: brownian")


def _listed_cells(records: list, key: str) -> tuple[CellSpec, ...]:
    """Check and normalise listed cell records (dicts of center, axis, scale)."""
    cells = []
    for i, rec in enumerate(records):
        where = f"{key}[{i}]"
        scale = rec["scale"]
        if scale <= 0:
            raise SceneError(f"{where}.scale: must be > 0 (got {scale:g})")
        axis = tuple(float(v) for v in rec["axis"])
        norm = math.sqrt(sum(v * v for v in axis))
        if norm == 0 or not math.isfinite(norm):
            raise SceneError(f"{where}.axis: must be a non-zero vector (got {list(axis)})")
        # A unit axis (as scene --json prints it) is kept bit for bit, so that the printed
        # cells read back as the same cells.
        if abs(norm - 1.0) > 1e-12:
            axis = tuple(v / norm for v in axis)
        cells.append(CellSpec(tuple(float(v) for v in rec["center"]), axis,  # type: ignore
                              float(scale)))
    return tuple(cells)


def _cells_from_file(name: str, base: Optional[Path]) -> tuple[CellSpec, ...]:
    """The cells of ``rbc.file``: a JSON list of records, or an object with an ``rbcs`` list
    (the output of ``microbot scene --json``). A relative name is relative to ``base``."""
    if "\x00" in str(name):  # the OS takes no such name (Python raises ValueError)
        raise SceneError("rbc.file: a file name cannot contain a NUL character")
    path = Path(name)
    if not path.is_absolute() and base is not None:
        path = base / path
    try:
        data = read_json(path, "cell file", SceneError)
    except SceneError as exc:
        raise SceneError(f"rbc.file: {exc}") from None
    if isinstance(data, dict) and "rbcs" in data:
        data = data["rbcs"]
    if not isinstance(data, list):
        raise SceneError(f"rbc.file: {path} must hold a list of cells "
                         "({center, axis, scale} records) or an object with an 'rbcs' list")
    try:
        return parse_cell_records(data, "rbc.file")
    except SceneError as exc:
        raise SceneError(f"{exc} (in {path})") from None


def parse_cell_records(data: list, key: str = "cells") -> tuple[CellSpec, ...]:
    """Cell records (``{center, axis, scale}`` dicts, as ``microbot scene --json`` prints
    them) checked as a scene's listed cells are; errors name ``key[i].field``."""
    if not isinstance(data, list):
        raise SceneError(f"{key}: expected a list of {{center, axis, scale}} records")
    records = []
    for i, item in enumerate(data):
        try:
            records.append(_CellBlock.model_validate(item).model_dump())
        except ValidationError as exc:
            first = exc.errors()[0]
            raise SceneError(_describe(first, prefix=f"{key}[{i}]")) from None
    return _listed_cells(records, key)


def _resolve_flow(block: Any, vessel: VesselSpec) -> FlowSpec:
    if block is None:
        return FlowSpec()
    steady = _resolve_flow_kind(block, vessel)
    if block.pulsatile is None:
        return steady
    pulse = PulsatileSpec(**block.pulsatile.model_dump())
    if block.kind == FlowKind.NONE:
        raise SceneError("flow.pulsatile: a still fluid has nothing to pulse (flow.kind is "
                         "none); give a uniform or poiseuille flow")
    positive("flow.pulsatile.period", pulse.period)
    if not 0.0 <= pulse.amplitude < 1.0:
        raise SceneError(f"flow.pulsatile.amplitude: must be in [0, 1) (got {pulse.amplitude:g})")
    return replace(steady, pulsatile=pulse)


def _resolve_flow_kind(block: Any, vessel: VesselSpec) -> FlowSpec:
    if block.kind != FlowKind.UNIFORM and block.velocity is not None:
        raise SceneError(
            f"flow.velocity: only a uniform flow takes a velocity (kind is {block.kind})"
        )
    if block.kind != FlowKind.POISEUILLE and block.max_speed is not None:
        raise SceneError(
            f"flow.max_speed: only a poiseuille flow takes max_speed (kind is {block.kind})"
        )
    if block.kind == FlowKind.UNIFORM:
        if block.velocity is None:
            raise SceneError("flow.velocity: a uniform flow needs velocity: [ux, uy, uz]")
        return FlowSpec(block.kind, tuple(block.velocity))
    if block.kind == FlowKind.POISEUILLE:
        if vessel.kind == VesselKind.FREE:
            raise SceneError("flow.kind: a poiseuille flow needs a vessel; free space has none")
        if vessel.kind == VesselKind.MESH:  # a volume's runs along its centreline graph
            raise SceneError("flow.kind: a poiseuille flow needs a vessel axis, and a mesh "
                             "vessel has none; use a uniform flow (or a network or volume "
                             "vessel)")
        if block.max_speed is None:
            raise SceneError("flow.max_speed: a poiseuille flow needs max_speed (a/τ)")
        return FlowSpec(block.kind, max_speed=block.max_speed)
    return FlowSpec()


def _resolve_robot(block: Any) -> RobotSpec:
    if block is None:
        return RobotSpec()
    given = block.model_dump(exclude={"tracking"})
    spec = RobotSpec(**given, tracking=_resolve_tracking(block.tracking))
    if spec.v_sp < 0:
        raise SceneError(f"robot.v_sp: must be >= 0 (got {spec.v_sp:g})")
    for key in ("r_vw", "control_dt"):
        positive(f"robot.{key}", getattr(spec, key))
    if spec.substeps <= 0:
        raise SceneError(f"robot.substeps: must be a whole number > 0 (got {spec.substeps})")
    for key in ("d_t", "d_r"):
        if getattr(spec, key) < 0:
            raise SceneError(f"robot.{key}: must be >= 0 (got {getattr(spec, key):g})")
    return spec


def _resolve_tracking(block: Any) -> TrackingSpec:
    if block is None:
        return TrackingSpec()
    spec = TrackingSpec(**block.model_dump())
    if not (math.isfinite(spec.noise) and spec.noise >= 0):
        raise SceneError(f"robot.tracking.noise: must be >= 0 (got {spec.noise:g})")
    if spec.latency < 0:
        raise SceneError(f"robot.tracking.latency: must be a whole number >= 0 "
                         f"(got {spec.latency})")
    if spec.every < 1:
        raise SceneError(f"robot.tracking.every: must be a whole number >= 1 (got {spec.every})")
    return spec


def _location(parts: tuple) -> str:
    """``('rbc', 'cells', 3, 'scale')`` → ``rbc.cells[3].scale`` (other indices keep the dot)."""
    loc = ".".join(str(p) for p in parts if not str(p).startswith("function-"))
    return re.sub(r"(^|\.)cells\.(\d+)", r"\1cells[\2]", loc)


def _describe(error: dict, prefix: str = "") -> str:
    loc = _location(error["loc"])
    loc = f"{prefix}.{loc}" if prefix and loc else (prefix or loc)
    kind = error["type"]
    if kind == "extra_forbidden":
        return f"{loc}: unknown key"
    if kind == "missing":
        return f"{loc}: required key is missing"
    message = error["msg"]
    if message.startswith("Value error, "):
        message = message[len("Value error, ") :]
    if kind == "literal_error":
        message = f"{message} (got {error['input']!r})"
    if kind in ("model_type", "dict_type"):
        message = f"expected a mapping of keys, got {error['input']!r}"
    return f"{loc}: {message}"


def parse_scene(data: Any, source: str = "scene", base: Optional[str | Path] = None,
                start: Optional[tuple] = None, target: Optional[tuple] = None) -> SceneSpec:
    """Validate a scene dict (as loaded from YAML) and fill in every default.

    Parameters
    ----------
    data : Any
        The parsed YAML document.
    source : str
        Name used in error messages (usually the file path).
    base : str or Path, optional
        Folder that a relative ``rbc.file`` or ``vessel.file`` is read from (the scene file's;
        default the working folder).
    start, target : tuple of 3 floats, optional
        Endpoints that win over the file's (a command's ``--start`` and ``--target``): given
        here, no default is looked up for them, so a vessel without default endpoints (a
        closed mesh whose centreline has fewer than two ends) still loads.

    Raises
    ------
    SceneError
        With a one-line message that starts with the offending key.
    """
    if not isinstance(data, dict):
        raise SceneError(f"{source}: a scene file is a mapping with at least a 'vessel' block")
    try:
        raw = _SceneFile.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        raise SceneError(f"{source}: {_describe(first)}") from None
    folder = None if base is None else Path(base)
    try:
        vessel = resolve_vessel(raw.vessel, folder)
        rbc = _resolve_rbc(raw.rbc, vessel, folder)
        flow = _resolve_flow(raw.flow, vessel)
        _check_motion(rbc.motion, flow)
        robot = _resolve_robot(raw.robot)
        # Inside the try: a mesh's default endpoints read its ends, which may be missing.
        return SceneSpec(
            vessel=vessel,
            rbc=rbc,
            flow=flow,
            robot=robot,
            start=_endpoint(start, raw.start),
            target=_endpoint(target, raw.target),
        )
    except SceneError as exc:
        raise SceneError(f"{source}: {exc}") from None


def _endpoint(given: Optional[tuple], written: Optional[tuple]) -> Optional[tuple]:
    chosen = given if given is not None else written
    return None if chosen is None else tuple(float(v) for v in chosen)  # type: ignore


def load_scene(path: str | Path, start: Optional[tuple] = None,
               target: Optional[tuple] = None) -> SceneSpec:
    """Read and validate a scene YAML file (docs/method.md §9).

    ``path`` may also name a bundled scene (``curved``, ``curved.yaml``, ``train-r50-f10``, …):
    a path that exists wins, then the bundled scene of that name. ``start`` and ``target``
    win over the file's (:func:`parse_scene`).
    """
    path = resolve_scene_path(path) or Path(path)
    if not path.exists():
        names = ", ".join(bundled_scene_names())
        raise SceneError(f"{path}: no such scene file, nor a bundled scene (bundled: {names})")
    text = read_text(path, "scene file", SceneError)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "malformed YAML"
        raise SceneError(f"{path}: not valid YAML{where}: {problem}") from None
    if data is None:
        raise SceneError(f"{path}: the file is empty; a scene needs at least a 'vessel' block")
    return parse_scene(data, source=str(path), base=path.parent, start=start, target=target)
