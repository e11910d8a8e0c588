"""Triangle meshes of a world's geometry: the vessel wall as a tube, and thin tubes along
polylines (paths, trajectories). The cells' exact-shape meshes are
:func:`planner.geometry.rbc.cells_mesh`; writing any of them to a file is
:mod:`planner.io.scene_export`. Lengths in a (the robot radius)."""

from __future__ import annotations

import math

import numpy as np

from planner.geometry.vessel import Vessel


def vessel_mesh(vessel: Vessel, n_theta: int = 48, dz: float = 2.0):
    """The vessel wall: for a straight or curved vessel an open tube of circles of radius
    R_c(z) about the axis in each z-slice; for a network or tree the closed lumen
    (:func:`network_mesh`); for a mesh vessel its capped surface.

    Parameters
    ----------
    vessel : Vessel
    n_theta : int
        Vertices per circle.
    dz : float
        Largest spacing of the circles along z, a (straight and curved).

    Returns
    -------
    trimesh.Trimesh
        Vertices in a; empty for free space.
    """
    import trimesh

    if vessel.is_free:
        return trimesh.Trimesh()
    if vessel.is_network:
        return network_mesh(vessel, n_theta=max(8, n_theta // 2))
    if vessel.is_mesh:
        m = vessel.mesh
        return trimesh.Trimesh(vertices=np.array(m.vertices), faces=np.array(m.faces),
                               process=False)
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


def round_cone_profile(length: float, radius_a: float, radius_b: float, cut_a: bool,
                       cut_b: bool, n_arc: int = 10, n_line: int = 6) -> np.ndarray:
    """The outline of one network segment's lumen in its axial half-plane.

    The round cone is the convex hull of a sphere of radius ``radius_a`` at t = 0 and one of
    ``radius_b`` at t = ``length`` (docs/method.md §2): a sphere arc, the tangent cone line
    and the other sphere's arc. An open end (``cut_a``, ``cut_b``) is cut flat by the plane
    through its node, so the outline runs down that plane to the axis instead.

    Returns
    -------
    ndarray, shape (K, 2)
        ``(t, rho)`` points (a), axial coordinate from end a and distance from the axis,
        from the axis at the a end to the axis at the b end.
    """
    sin_half = (radius_a - radius_b) / length  # sine of the cone's half-angle
    cos_half = math.sqrt(max(1.0 - sin_half * sin_half, 0.0))
    half = math.asin(sin_half)
    alpha = np.linspace(0.0, 0.5 * math.pi + half, n_arc)
    beta = np.linspace(0.5 * math.pi - half, 0.0, n_arc)
    arc_a = np.stack([-radius_a * np.cos(alpha), radius_a * np.sin(alpha)], 1)
    arc_b = np.stack([length + radius_b * np.cos(beta), radius_b * np.sin(beta)], 1)
    t_line = np.linspace(arc_a[-1, 0], arc_b[0, 0], n_line)[1:-1]
    line = np.stack([t_line, (radius_a - t_line * sin_half) / cos_half], 1)
    outline = np.concatenate([arc_a, line, arc_b])
    # A cut lies on the end sphere when that end is the wider one, else on the cone line.
    if cut_a:
        rho = radius_a if sin_half >= 0 else radius_a / cos_half
        outline = np.concatenate([[[0.0, 0.0], [0.0, rho]], outline[outline[:, 0] > 1e-9]])
    if cut_b:
        rho = radius_b if sin_half <= 0 else radius_b / cos_half
        outline = np.concatenate([outline[outline[:, 0] < length - 1e-9],
                                  [[length, rho], [length, 0.0]]])
    return outline


def round_cone_mesh(end_a, end_b, radius_a: float, radius_b: float, cut_a: bool = False,
                    cut_b: bool = False, n_theta: int = 32):
    """A closed triangle mesh of one network segment's lumen (:func:`round_cone_profile`
    turned about the segment's axis).

    Parameters
    ----------
    end_a, end_b : array_like, shape (3,)
        The segment's end nodes, a.
    radius_a, radius_b : float
        Lumen radius at each end, a.
    cut_a, cut_b : bool
        Whether that end is open (cut flat by the plane through its node).
    n_theta : int
        Vertices per ring.

    Returns
    -------
    trimesh.Trimesh
        Watertight, outward normals.
    """
    import trimesh

    a = np.asarray(end_a, dtype=float)
    b = np.asarray(end_b, dtype=float)
    axis = b - a
    length = float(np.linalg.norm(axis))
    axis /= length
    ref = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(axis, ref)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    outline = round_cone_profile(length, radius_a, radius_b, cut_a, cut_b)
    rings = outline[1:-1]
    ang = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    around = np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v  # (n_theta, 3)
    ring_pts = (a + rings[:, :1, None] * axis + rings[:, 1:, None] * around[None]).reshape(-1, 3)
    verts = np.concatenate([[a + outline[0, 0] * axis], ring_pts, [a + outline[-1, 0] * axis]])
    n_r = len(rings)
    j = np.arange(n_theta)
    jn = (j + 1) % n_theta
    first, last = 1, 1 + (n_r - 1) * n_theta
    faces = [np.stack([np.zeros(n_theta, int), first + jn, first + j], 1)]
    for r in range(n_r - 1):
        lo_ring, hi_ring = 1 + r * n_theta, 1 + (r + 1) * n_theta
        faces.append(np.stack([lo_ring + j, lo_ring + jn, hi_ring + j], 1))
        faces.append(np.stack([lo_ring + jn, hi_ring + jn, hi_ring + j], 1))
    faces.append(np.stack([np.full(n_theta, len(verts) - 1), last + j, last + jn], 1))
    mesh = trimesh.Trimesh(vertices=verts, faces=np.concatenate(faces), process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def union_mesh(parts: list):
    """The union of closed meshes (manifold3d, as trimesh's boolean engine), or the parts
    merged as they are when the boolean fails (a picture then shows the overlaps)."""
    import trimesh

    parts = [p for p in parts if len(p.faces)]
    if not parts:
        return trimesh.Trimesh()
    if len(parts) == 1:
        return parts[0]
    try:
        return trimesh.boolean.union(parts, engine="manifold")
    except Exception:  # no engine, or a degenerate part: the plain merge still draws
        return trimesh.util.concatenate(parts)


def network_mesh(vessel: Vessel, n_theta: int = 24):
    """The lumen of a network or tree vessel as one closed surface: the union
    (:func:`union_mesh`) of every segment's :func:`round_cone_mesh`, open ends cut flat."""
    f = vessel.network.fields
    parts = [round_cone_mesh(f.seg_a[e], f.seg_b[e], f.seg_ra[e], f.seg_rb[e],
                             bool(f.seg_open_a[e]), bool(f.seg_open_b[e]), n_theta)
             for e in range(len(f.seg_len))]
    return union_mesh(parts)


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
