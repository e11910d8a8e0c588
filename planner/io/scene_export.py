"""Scene files for 3D viewers: named, coloured meshes written to .glb, .stl or .ply.

The meshes themselves are built by the geometry layer (:mod:`planner.geometry.mesh`,
:func:`planner.geometry.rbc.cells_mesh`); this module only colours them and writes the file.
Lengths in a (the robot radius).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planner.errors import MicrobotError
from planner.geometry.mesh import vessel_mesh
from planner.geometry.rbc import cells_mesh
from planner.util.atomic import atomic_path

EXPORT_FORMATS = (".glb", ".stl", ".ply")

#: Face colours (RGBA, 0–255) of the parts every scene file shares.
VESSEL_RGBA = (200, 60, 60, 70)
CELL_RGBA = (180, 20, 30, 255)
PATH_RGBA = (30, 120, 220, 255)
TRAJECTORY_RGBA = (250, 180, 20, 255)


def colored(mesh, rgba):
    """``mesh`` with every face painted ``rgba`` (4 ints, 0–255); returns the same mesh."""
    mesh.visual.face_colors = np.tile(np.asarray(rgba, dtype=np.uint8), (len(mesh.faces), 1))
    return mesh


def export_meshes(parts: dict, path: str | Path) -> None:
    """Write named meshes to .glb (one node per part), .stl or .ply (merged), atomically.

    Parameters
    ----------
    parts : dict
        Name → ``(trimesh.Trimesh, rgba)``; empty meshes are skipped.
    path : str or Path
        The file; its suffix chooses the format.

    Raises
    ------
    MicrobotError
        An unknown suffix, or nothing to write (free space without cells).
    """
    import trimesh

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in EXPORT_FORMATS:
        raise MicrobotError(
            f"--export {path}: unknown format {suffix or '(none)'}; use .glb, .stl or .ply"
        )
    meshes = {k: colored(m.copy(), c) for k, (m, c) in parts.items() if len(m.faces)}
    if not meshes:
        raise MicrobotError(f"--export {path}: nothing to export (free space without cells)")
    with atomic_path(path) as tmp:
        if suffix == ".glb":
            scene = trimesh.Scene()
            for name, mesh in meshes.items():
                scene.add_geometry(mesh, node_name=name, geom_name=name)
            data = scene.export(file_type="glb")
        else:
            merged = trimesh.util.concatenate(list(meshes.values()))
            data = merged.export(file_type=suffix.lstrip("."))
        tmp.write_bytes(data if isinstance(data, bytes) else data.encode())


def world_parts(world) -> dict:
    """The vessel wall and the cells of a :class:`~planner.geometry.world.World`, coloured,
    ready for :func:`export_meshes` (``{"vessel": (mesh, rgba), "cells": (mesh, rgba)}``)."""
    return {
        "vessel": (vessel_mesh(world.vessel), VESSEL_RGBA),
        "cells": (cells_mesh(world.cells), CELL_RGBA),
    }
