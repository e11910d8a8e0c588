"""Triangle meshes of a world's geometry: the vessel wall as a tube, and thin tubes along
polylines (paths, trajectories). The cells' exact-shape meshes are
:func:`planner.geometry.rbc.cells_mesh`; writing any of them to a file is
:mod:`planner.io.scene_export`. Lengths in a (the robot radius)."""

from __future__ import annotations

import numpy as np

from planner.geometry.vessel import Vessel


def vessel_mesh(vessel: Vessel, n_theta: int = 48, dz: float = 2.0):
    """The vessel wall as an open tube: circles of radius R_c(z) about the axis in each z-slice.

    Parameters
    ----------
    vessel : Vessel
    n_theta : int
        Vertices per circle.
    dz : float
        Largest spacing of the circles along z, a.

    Returns
    -------
    trimesh.Trimesh
        ``n_z * n_theta`` vertices (a); empty for free space.
    """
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
    """A thin tube along a polyline (for paths and trajectories in 3D viewers).

    Parameters
    ----------
    points : array_like, shape (n, 3)
        The polyline, a; repeated points are dropped.
    radius : float
        Tube radius, a.
    sides : int
        Vertices per ring.

    Returns
    -------
    trimesh.Trimesh
        Empty when fewer than two distinct points remain.
    """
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
