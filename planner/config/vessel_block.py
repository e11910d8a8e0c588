"""The ``vessel`` block of a scene file (docs/method.md §2, §9): each kind's keys checked and
resolved into a :class:`~planner.config.specs.VesselSpec` — a network's lists or its
centreline file, a tree's parameters, a mesh's or a volume's file (read and validated here, so
a bad file fails when the scene is read)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Optional

from planner.config.centreline_file import read_centreline_file
from planner.config.mesh_file import read_vessel_mesh
from planner.config.network_graph import (check_network, check_network_arrays, parse_edges,
                                          parse_nodes)
from planner.config.specs import ROBOT_RADIUS, VESSEL_KEYS, VesselKind, VesselSpec
from planner.config.tree import MAX_GENERATIONS, MURRAY_RATIO
from planner.config.volume_file import read_volume
from planner.errors import SceneError

#: Largest Gaussian σ of a volume's ``smooth``, voxels (a wider one blurs away vessels of a few
#: voxels and takes minutes on a big image: more likely a typo than a wish).
MAX_SMOOTH = 10.0


def positive(name: str, value: Optional[float]) -> None:
    if value is not None and value <= 0:
        raise SceneError(f"{name}: must be > 0 (got {value:g})")


def resolve_vessel(block: Any, base: Optional[Path] = None) -> VesselSpec:
    """The validated ``vessel`` block (``block`` its parsed YAML model) as a
    :class:`~planner.config.specs.VesselSpec`; ``base`` is the folder a relative file is
    read from."""
    allowed = VESSEL_KEYS[block.kind]
    given = {k: v for k, v in block.model_dump().items() if k != "kind" and v is not None}
    for key in given:
        if key not in allowed:
            keys = ", ".join(("kind",) + allowed)
            raise SceneError(
                f"vessel.{key}: not a key of a {block.kind} vessel (its keys: {keys})"
            )
    if block.kind == VesselKind.NETWORK:
        return _resolve_network(given, base)
    if block.kind == VesselKind.TREE:
        return _resolve_tree(VesselSpec(kind=block.kind, **given))
    if block.kind == VesselKind.MESH:
        return _resolve_mesh(given, base)
    if block.kind == VesselKind.VOLUME:
        return _resolve_volume(given, base)
    spec = VesselSpec(kind=block.kind, **given)  # the keys not given keep their defaults
    clearance = ROBOT_RADIUS
    if block.kind == VesselKind.STRAIGHT:
        positive("vessel.radius", spec.radius)
        if spec.radius <= clearance:
            raise SceneError(
                f"vessel.radius: must exceed the robot's {clearance:g} a clearance "
                f"(got {spec.radius:g})"
            )
    if block.kind in (VesselKind.STRAIGHT, VesselKind.CURVED):
        positive("vessel.length", spec.length)
        if spec.length <= 2 * clearance:
            raise SceneError(
                f"vessel.length: must exceed {2 * clearance:g} a (got {spec.length:g})"
            )
    if block.kind == VesselKind.CURVED:
        positive("vessel.r_avg", spec.r_avg)
        for key in ("k1", "k2", "r0", "r1"):
            if getattr(spec, key) < 0:
                raise SceneError(f"vessel.{key}: must be >= 0 (got {getattr(spec, key):g})")
        if spec.r_avg - spec.r0 <= clearance:
            raise SceneError(
                f"vessel.r0: the section radius r0 cos(k2 z) + r_avg can fall to "
                f"{spec.r_avg - spec.r0:g}, inside the robot's {clearance:g} a clearance; "
                f"keep r0 < r_avg - {clearance:g} (r_avg is {spec.r_avg:g})"
            )
    return spec


def _resolve_network(given: dict, base: Optional[Path]) -> VesselSpec:
    if "file" in given:
        return _network_from_file(given, base)
    if "scale" in given:
        raise SceneError("vessel.scale: only a network read from a centreline file (file:) "
                         "takes a scale")
    for key, example in (("nodes", "[[x, y, z, radius], ...]"), ("edges", "[[i, j], ...]")):
        if key not in given:
            raise SceneError(f"vessel.{key}: a network vessel needs {key}: {example}")
    nodes = parse_nodes(given["nodes"])
    edges = parse_edges(given["edges"], nodes)
    check_network(nodes, edges)
    return VesselSpec(kind=VesselKind.NETWORK.value, nodes=nodes, edges=edges)


def _resolve_tree(spec: VesselSpec) -> VesselSpec:
    clearance = ROBOT_RADIUS
    g = spec.generations
    if not 0 <= g <= MAX_GENERATIONS:
        raise SceneError(f"vessel.generations: must lie in 0..{MAX_GENERATIONS} (got {g})")
    positive("vessel.root_radius", spec.root_radius)
    if spec.root_radius <= clearance:
        raise SceneError(f"vessel.root_radius: must exceed the robot's {clearance:g} a "
                         f"clearance (got {spec.root_radius:g})")
    # Leaves thinner than the robot are allowed (Murray radii of capillaries): no robot centre
    # fits there, which is an error only for an endpoint put there (the global layer says so).
    positive("vessel.root_length", spec.root_length)
    if spec.root_length <= 2 * clearance:
        raise SceneError(
            f"vessel.root_length: must exceed {2 * clearance:g} a (got {spec.root_length:g})"
        )
    if not 0 < spec.length_ratio <= 2:
        raise SceneError(f"vessel.length_ratio: must lie in (0, 2] (got {spec.length_ratio:g})")
    if not 0 < spec.angle < 90:
        raise SceneError(f"vessel.angle: must lie strictly between 0 and 90 degrees "
                         f"(got {spec.angle:g})")
    if spec.seed < 0:
        raise SceneError(f"vessel.seed: must be >= 0 (got {spec.seed})")
    for level in range(1, g + 1):
        child = spec.root_length * spec.length_ratio**level
        parent_radius = spec.root_radius * MURRAY_RATIO ** (level - 1)
        if child <= parent_radius + clearance:
            raise SceneError(
                f"vessel.length_ratio: generation {level}'s segments ({child:g} a long) end "
                f"inside their parent's junction sphere (radius {parent_radius:g} a); raise "
                "length_ratio or root_length"
            )
    try:  # the spec's own arrays (cached): the tree is grown once for the check and the vessel
        check_network_arrays(spec.network_arrays(), key="tree", thin_ok=True)
    except SceneError as exc:  # an invalid network grown from these keys: say which made it
        raise SceneError(f"vessel.generations: the tree these keys grow is not a valid vessel "
                         f"({str(exc).partition(': ')[2]})") from None
    return spec


def _vessel_path(given: dict, base: Optional[Path]) -> Path:
    """``vessel.file`` as an absolute path, relative to the scene file's folder."""
    if "\x00" in str(given["file"]):  # the OS takes no such name (Python raises ValueError)
        raise SceneError("vessel.file: a file name cannot contain a NUL character")
    path = Path(given["file"])
    try:
        path = path.expanduser()
    except RuntimeError:  # "~user" for no such user, or no home folder: the name as written
        pass
    if not path.is_absolute() and base is not None:
        path = base / path
    return Path(os.path.abspath(path))


def _network_from_file(given: dict, base: Optional[Path]) -> VesselSpec:
    for key in ("nodes", "edges"):
        if key in given:
            raise SceneError(f"vessel.{key}: a network is read from its file or listed in "
                             "nodes and edges, not both")
    scale = given.get("scale", VesselSpec.scale)
    positive("vessel.scale", scale)
    path = _vessel_path(given, base)
    nodes, edges = read_centreline_file(path, scale)
    try:
        check_network(nodes, edges)
    except SceneError as exc:  # name the file: the indices are its points' order
        raise SceneError(f"vessel.file: {path}: read as a network, {exc}") from None
    return VesselSpec(kind=VesselKind.NETWORK.value, nodes=nodes, edges=edges, file=str(path),
                      scale=float(scale))


def _resolve_mesh(given: dict, base: Optional[Path]) -> VesselSpec:
    if "file" not in given:
        raise SceneError("vessel.file: a mesh vessel needs file: NAME (a surface mesh, relative "
                         "to the scene file)")
    scale = given.get("scale", VesselSpec.scale)
    positive("vessel.scale", scale)
    path = _vessel_path(given, base)
    read_vessel_mesh(path, scale)  # validates (SceneError "vessel.file: ..."); cached
    return VesselSpec(kind=VesselKind.MESH.value, file=str(path), scale=float(scale))


def _resolve_volume(given: dict, base: Optional[Path]) -> VesselSpec:
    if "file" not in given:
        raise SceneError("vessel.file: a volume vessel needs file: NAME (.nii, .nii.gz, .nrrd, "
                         ".tif or .npy, relative to the scene file)")
    if "label" in given and "threshold" in given:
        raise SceneError("vessel.threshold: give label (the lumen's voxel value) or threshold "
                         "(voxels at or above it), not both")
    scale = given.get("scale", VesselSpec.scale)
    positive("vessel.scale", scale)
    if "spacing" in given:
        for axis, value in zip("xyz", given["spacing"]):
            positive(f"vessel.spacing ({axis})", value)
    smooth = given.get("smooth", VesselSpec.smooth)
    if not 0 <= smooth <= MAX_SMOOTH:
        raise SceneError(f"vessel.smooth: must lie in 0..{MAX_SMOOTH:g} voxels (got {smooth:g})")
    fields = {k: given[k] for k in ("label", "threshold", "spacing", "component", "smooth")
              if k in given}
    spec = VesselSpec(kind=VesselKind.VOLUME.value, file=str(_vessel_path(given, base)),
                      scale=float(scale), **fields)
    read_volume(spec)  # validates (SceneError "vessel.file: ..."); cached
    return spec
