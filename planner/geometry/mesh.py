"""Triangle meshes of a world for export and pictures: the vessel wall and exact-shape cells."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planner.errors import MicrobotError
from planner.geometry.rbc import cells_mesh
from planner.geometry.vessel import Vessel

EXPORT_FORMATS = (".glb", ".stl", ".ply")


def vessel_mesh(vessel: Vessel, n_theta: int = 48, dz: float = 2.0):
    """The vessel wall as an open tube: circles of radius R_c(z) about the axis in each z-slice."""
    import trimesh

    if vessel.is_free:
        return trimesh.Trimesh()
    n_z = max(2, int(np.ceil(vessel.length / dz)) + 1)
    z = np.linspace(0.0, vessel.length, n_z)
    theta = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    radius = vessel.section_radius(z)[:, None]
    offset = vessel.axis_offset(z)
    x = offset[:, 0:1] + radius * np.cos(theta)[None]
    y = offset[:, 1:2] + radius * np.sin(theta)[None]
    verts = np.stack([x, y, np.repeat(z[:, None], n_theta, axis=1)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_z - 1), np.arange(n_theta), indexing="ij")
    a = i * n_theta + j
    b = i * n_theta + (j + 1) % n_theta
    c, d = a + n_theta, b + n_theta
    faces = np.concatenate([np.stack([a, b, c], -1), np.stack([b, d, c], -1)]).reshape(-1, 3)
    return trimesh.Trimesh(vertices=verts, faces=faces, process=False)


def polyline_mesh(points: np.ndarray, radius: float = 0.4, sides: int = 8):
    """A thin tube along a polyline (for paths and trajectories in 3D viewers)."""
    import trimesh

    points = np.asarray(points, dtype=float)
    if len(points) < 2:
        return trimesh.Trimesh()
    seg = np.diff(points, axis=0)
    keep = np.linalg.norm(seg, axis=1) > 1e-9
    points = np.concatenate([points[:1], points[1:][keep]])
    if len(points) < 2:
        return trimesh.Trimesh()
    tangent = np.gradient(points, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    ref = np.where(np.abs(tangent[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = np.cross(tangent, ref)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(tangent, u)
    ang = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = radius * (np.cos(ang)[None, :, None] * u[:, None] + np.sin(ang)[None, :, None] * v[:, None])
    verts = (points[:, None] + ring).reshape(-1, 3)
    n = len(points)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(sides), indexing="ij")
    a = i * sides + j
    b = i * sides + (j + 1) % sides
    faces = np.concatenate([np.stack([a, b, a + sides], -1),
                            np.stack([b, b + sides, a + sides], -1)]).reshape(-1, 3)
    return trimesh.Trimesh(vertices=verts, faces=faces, process=False)


def _colored(mesh, rgba):
    mesh.visual.face_colors = np.tile(np.asarray(rgba, dtype=np.uint8), (len(mesh.faces), 1))
    return mesh


def export_meshes(parts: dict, path: str | Path) -> None:
    """Write named meshes to .glb (one node per part), .stl or .ply (merged), atomically.

    ``parts`` maps a name to ``(mesh, rgba)``; empty meshes are skipped.
    """
    import trimesh

    from planner.util.atomic import atomic_path

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in EXPORT_FORMATS:
        raise MicrobotError(
            f"--export {path}: unknown format {suffix or '(none)'}; use .glb, .stl or .ply"
        )
    meshes = {k: _colored(m.copy(), c) for k, (m, c) in parts.items() if len(m.faces)}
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


VESSEL_RGBA = (200, 60, 60, 70)
CELL_RGBA = (180, 20, 30, 255)
PATH_RGBA = (30, 120, 220, 255)
TRAJECTORY_RGBA = (250, 180, 20, 255)


def world_parts(world) -> dict:
    """The vessel wall and the cells of a world, ready for :func:`export_meshes`."""
    return {
        "vessel": (vessel_mesh(world.vessel), VESSEL_RGBA),
        "cells": (cells_mesh(world.cells), CELL_RGBA),
    }
