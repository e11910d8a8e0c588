"""Red blood cells: the approximate shape used for physics and the exact one used for pictures.

**Approximate shape** (SI Fig. S2, [impl]). In a cell's own frame — unit axis ``n``, ``rho``
the distance from that axis, ``h`` the signed height along it — a cell of scale ``s`` is

    rho <= 4 s   and   |h| <= 0.5 s + 0.2 rho

a disc 8 s across, 1 s thick at the centre and 2.6 s at the rim (two truncated cones glued at
their tops). Its volume is ``2π s³ (8 + 25.6/3) ≈ 103.9 s³``. A robot of radius 1 a collides
with it when its centre has ``rho < 4 s + 1`` and ``|h| < 0.5 s + 0.2 rho + 1``.

**Exact shape**: the Evans–Fung biconcave profile, half-thickness

    z(r) = 0.5 sqrt(1 - x²) (C0 + C2 x² + C4 x⁴),   x = r / R0,

with R0 = 3.91, C0 = 0.81, C2 = 7.83, C4 = -4.39 (µm), scaled so that its diameter is 8 s.

The shape constants below are the only place these numbers are written: the compiled kernels
(:mod:`planner.geometry.kernels`, the clearance bound of
:mod:`planner.global_planner.visibility`), placement and the reference test here all read them.

Lengths are in a.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.config import ROBOT_RADIUS

#: Rim radius of the approximate shape per unit scale: a cell of scale s is 8 s across.
RADIUS_PER_SCALE = 4.0
#: Half-thickness on the axis per unit scale (the cell is 1 s thick at its centre).
HALF_THICKNESS_PER_SCALE = 0.5
#: Growth of the half-thickness per a of distance from the axis: the cones' slope.
THICKNESS_SLOPE = 0.2
#: Half-thickness at the rim per unit scale: 0.5 + 0.2 × 4 = 1.3.
RIM_HALF_THICKNESS_PER_SCALE = HALF_THICKNESS_PER_SCALE + THICKNESS_SLOPE * RADIUS_PER_SCALE
#: Clearance a robot centre keeps from every cell: the robot radius, 1 a.
ROBOT_CLEARANCE = ROBOT_RADIUS
#: Lipschitz constant of the collision function max(rho - 4s - 1, |h| - 0.5s - 0.2rho - 1).
COLLISION_LIPSCHITZ = 1.0 + THICKNESS_SLOPE

#: Volume of the approximate shape per s³, a³: ∫₀^{4} 2π rho · 2 (0.5 + 0.2 rho) drho
#: = 2π (8 + 25.6 / 3) ≈ 103.9.
SHAPE_VOLUME = 2.0 * np.pi * (
    HALF_THICKNESS_PER_SCALE * RADIUS_PER_SCALE**2
    + 2.0 * THICKNESS_SLOPE * RADIUS_PER_SCALE**3 / 3.0
)

# Evans–Fung constants in µm (diameter 2 R0 = 7.82 µm).
_EF_R0, _EF_C0, _EF_C2, _EF_C4 = 3.91, 0.81, 7.83, -4.39


def inside_shape(rho, h, scale, margin: float = 0.0, strict: bool = False):
    """Whether points at distance ``rho`` from a cell's axis and height ``h`` along it lie in
    the approximate shape of scale ``scale`` grown by ``margin`` (a).

    ``strict`` uses < instead of <= (the collision test of a robot centre, ``margin`` 1 a,
    treats touching as free). Arguments broadcast; returns bool of their broadcast shape.
    """
    r_max = RADIUS_PER_SCALE * scale + margin
    h_max = HALF_THICKNESS_PER_SCALE * scale + THICKNESS_SLOPE * rho + margin
    if strict:
        return (rho < r_max) & (np.abs(h) < h_max)
    return (rho <= r_max) & (np.abs(h) <= h_max)


def bounding_radius(scale: np.ndarray, inflate: float = ROBOT_CLEARANCE) -> np.ndarray:
    """Radius of a sphere about the centre that holds the (inflated) approximate shape, a."""
    scale = np.asarray(scale, dtype=float)
    rho = RADIUS_PER_SCALE * scale + inflate
    h = HALF_THICKNESS_PER_SCALE * scale + THICKNESS_SLOPE * rho + inflate
    return np.sqrt(rho**2 + h**2)


def cell_volume(scale: np.ndarray) -> np.ndarray:
    """Volume of the approximate shape, a³."""
    return SHAPE_VOLUME * np.asarray(scale, dtype=float) ** 3


def orthonormal_basis(axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (u, v) completing each unit axis n to a right-handed frame (u, v, n).

    Parameters
    ----------
    axes : ndarray, shape (M, 3)
        Unit axes.

    Returns
    -------
    u, v : ndarray, shape (M, 3)
    """
    axes = np.asarray(axes, dtype=float)
    ref = np.where(np.abs(axes[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(axes, ref)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(axes, u)
    return u, v


@dataclass(frozen=True)
class Cells:
    """A population of cells.

    Attributes
    ----------
    centers : ndarray, shape (M, 3)
        Cell centres, a.
    axes : ndarray, shape (M, 3)
        Unit symmetry axes.
    scales : ndarray, shape (M,)
        Scale s of each cell (diameter 8 s), a.
    """

    centers: np.ndarray
    axes: np.ndarray
    scales: np.ndarray

    @staticmethod
    def empty() -> "Cells":
        return Cells(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))

    def __len__(self) -> int:
        return int(self.scales.shape[0])

    @property
    def volumes(self) -> np.ndarray:
        """Volume of each cell, a³, shape (M,)."""
        return cell_volume(self.scales)

    def in_box(self, lo, hi) -> "Cells":
        """The cells whose centres lie in the box ``[lo, hi]`` (two (3,) corners, a)."""
        keep = np.all((self.centers >= np.asarray(lo)) & (self.centers <= np.asarray(hi)), axis=1)
        return Cells(self.centers[keep], self.axes[keep], self.scales[keep])

    def contains(self, points: np.ndarray, inflate: bool = False) -> np.ndarray:
        """Reference (brute-force) test: which points lie in any cell.

        ``inflate=True`` tests robot centres against the collision shape. This is the slow,
        obviously-correct version the compiled kernels are tested against.

        Parameters
        ----------
        points : ndarray, shape (P, 3)

        Returns
        -------
        ndarray of bool, shape (P,)
        """
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        hit = np.zeros(len(points), dtype=bool)
        for c, n, s in zip(self.centers, self.axes, self.scales):
            rel = points - c
            h = rel @ n
            rho = np.sqrt(np.maximum((rel**2).sum(axis=1) - h**2, 0.0))
            if inflate:
                hit |= inside_shape(rho, h, s, ROBOT_CLEARANCE, strict=True)
            else:
                hit |= inside_shape(rho, h, s)
        return hit

    def as_records(self) -> list[dict]:
        """The cells as JSON-ready dicts with ``center``, ``axis`` and ``scale``."""
        return [
            {"center": [float(x) for x in c], "axis": [float(x) for x in n], "scale": float(s)}
            for c, n, s in zip(self.centers, self.axes, self.scales)
        ]


def surface_template(n_angle: int = 48, n_radial: int = 10, n_height: int = 4) -> np.ndarray:
    """Points on the surface of the approximate shape for s = 1, in the cell frame (u, v, n).

    Used by placement to test cell-cell overlap. Shape (K, 3).
    """
    theta = np.linspace(0.0, 2 * np.pi, n_angle, endpoint=False)
    rim_h = np.linspace(-RIM_HALF_THICKNESS_PER_SCALE, RIM_HALF_THICKNESS_PER_SCALE, n_height)
    ring = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    rim = np.concatenate(
        [np.column_stack([RADIUS_PER_SCALE * ring, np.full(n_angle, h)]) for h in rim_h]
    )
    faces = []
    for rho in np.linspace(0.0, RADIUS_PER_SCALE, n_radial):
        count = max(1, int(round(n_angle * rho / RADIUS_PER_SCALE)))
        t = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
        disc = np.column_stack([rho * np.cos(t), rho * np.sin(t)])
        h = HALF_THICKNESS_PER_SCALE + THICKNESS_SLOPE * rho
        faces.append(np.column_stack([disc, np.full(count, h)]))
        faces.append(np.column_stack([disc, np.full(count, -h)]))
    return np.concatenate([rim] + faces)


def evans_fung_half_thickness(r: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Half-thickness of the exact biconcave shape at distance r from its axis, a."""
    stretch = RADIUS_PER_SCALE * scale / _EF_R0  # a per µm of the reference cell
    x2 = np.clip((np.asarray(r, dtype=float) / (RADIUS_PER_SCALE * scale)) ** 2, 0.0, 1.0)
    return 0.5 * stretch * np.sqrt(1.0 - x2) * (_EF_C0 + _EF_C2 * x2 + _EF_C4 * x2**2)


def evans_fung_mesh(scale: float = 1.0, n_radial: int = 16, n_angle: int = 32):
    """Watertight trimesh of the exact biconcave cell, axis along +z, centred at the origin.

    The profile is sampled more densely near the rim, where it turns fastest.
    """
    import trimesh

    radius = RADIUS_PER_SCALE * scale
    # Radii from the axis to the rim, clustered toward the rim (sin spacing).
    r = radius * np.sin(np.linspace(0.0, np.pi / 2, n_radial + 1))
    z = evans_fung_half_thickness(r, scale)
    theta = np.linspace(0.0, 2 * np.pi, n_angle, endpoint=False)
    # Vertices: top pole, top rings (r[1..n-1]), rim ring (r[n], z=0), bottom rings, bottom pole.
    verts = [[0.0, 0.0, z[0]]]
    for k in range(1, n_radial):
        verts += [[r[k] * np.cos(t), r[k] * np.sin(t), z[k]] for t in theta]
    verts += [[radius * np.cos(t), radius * np.sin(t), 0.0] for t in theta]
    for k in range(n_radial - 1, 0, -1):
        verts += [[r[k] * np.cos(t), r[k] * np.sin(t), -z[k]] for t in theta]
    verts.append([0.0, 0.0, -z[0]])
    verts = np.asarray(verts)
    n_rings = 2 * (n_radial - 1) + 1
    faces = []
    ring = lambda i: 1 + i * n_angle  # noqa: E731 - first vertex of ring i
    for j in range(n_angle):
        faces.append([0, ring(0) + j, ring(0) + (j + 1) % n_angle])
    for i in range(n_rings - 1):
        for j in range(n_angle):
            a, b = ring(i) + j, ring(i) + (j + 1) % n_angle
            c, d = ring(i + 1) + j, ring(i + 1) + (j + 1) % n_angle
            faces += [[a, c, b], [b, c, d]]
    bottom = len(verts) - 1
    last = ring(n_rings - 1)
    for j in range(n_angle):
        faces.append([bottom, last + (j + 1) % n_angle, last + j])
    mesh = trimesh.Trimesh(vertices=verts, faces=np.asarray(faces), process=True)
    mesh.fix_normals()
    return mesh


def cells_mesh(cells: Cells, n_radial: int = 10, n_angle: int = 24):
    """All cells as one trimesh of exact biconcave shapes, placed and oriented."""
    import trimesh

    if len(cells) == 0:
        return trimesh.Trimesh()
    template = evans_fung_mesh(1.0, n_radial, n_angle)
    u, v = orthonormal_basis(cells.axes)
    rot = np.stack([u, v, cells.axes], axis=2)  # columns: local x, y, z in world coordinates
    local = template.vertices  # (V, 3)
    world = (
        np.einsum("mij,vj->mvi", rot, local) * cells.scales[:, None, None]
        + cells.centers[:, None, :]
    )
    faces = template.faces[None, :, :] + (np.arange(len(cells)) * len(local))[:, None, None]
    return trimesh.Trimesh(
        vertices=world.reshape(-1, 3), faces=faces.reshape(-1, 3), process=False
    )
