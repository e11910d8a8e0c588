"""A mesh vessel's clearance field: signed distance to the surface on a grid, a (positive inside).

:func:`build_clearance_field` samples the signed distance ``d`` from the (closed,
outward-oriented) surface at the nodes ``lo + (i, j, k) h`` of a grid that covers the mesh with
two nodes to spare on every side (:mod:`.clearance_build` and :mod:`.clearance_far` do the
work, compiled):

* the sign by a z-ray parity scan over the triangles;
* ``|d|`` exactly (point–triangle distance) at every node within ``band = 1.1 + √3 h`` of the
  surface, so every node of every grid cell that holds a point with ``d ≤ 1.1`` is exact;
* beyond the band, inside: the distance to the triangle reached by a walk over the surface
  from the nearest band node's triangle (a local minimum of the distance; the global one for a
  smooth wall): a distance to a real surface point, so never below the true distance;
* beyond the band, outside: ``−band`` (only the sign matters there).

:func:`trilinear` interpolates it; robot centres are feasible where it is ≥ 1 a (cells aside).

Error bound (near the 1 a decision: |field − d| ≤ 0.1 a at the default h = 0.3 a)
--------------------------------------------------------------------------------
The node values there are exact (float32 rounding aside, 1e-7 relative), so the error is that
of trilinear interpolation, at most ``h²/8 · Σ_i max|∂²d/∂x_i²|`` over the cell:

* smooth wall with principal curvature radii ≥ ρ (ρ ≥ a few a): ``|∂²d| ≤ 1/(ρ − d)`` in the
  two curved directions, so ``|field − d| ≤ h²/4 / (ρ − 1.1 − √3 h)`` — 0.016 a for
  h = 0.3, ρ = 3 (ρ = 10: 0.003 a). On a convex wall (seen from inside) ``d`` is concave and
  the field errs low (safe); on a concave one it errs high by at most the same.
* sharp concave crease (a junction's crotch): ``d`` near it is the distance to a line,
  ``|field − d| ≤ h²/8 / (d − √3 h/2)`` = 0.015 a at d = 1, h = 0.3 (measured on
  data/bifurcation.stl: +0.013 a); high (unsafe) side.
* convex crease (the rim where a flat cap meets the wall) and the medial surface: ``d`` is the
  minimum of two smooth functions there, and interpolation only errs *low*, by up to ~0.28 h
  (measured on a capped cylinder: 0.083 a at h = 0.3, 0.14 a at h = 0.5 — hence the default).

So the clearance is overestimated by ≤ 0.02 a and underestimated by ≤ 0.1 a near d = 1 a for
walls whose curvature radius is ≥ 3 a; ``tests/test_mesh_vessel.py`` checks |field − d| ≤ 0.1
a at 10⁴ random points near the surface of a capped cylinder against the analytic straight
vessel. A faceted mesh's own geometry (a polygon sits inside its circle by the sagitta) is the
mesh's business, not the field's. Beyond the band (inside) values stay within ~0.04 a of the
true distance on smooth walls. Each axis derivative of the interpolant is a mean of node
differences of a 1-Lipschitz function, so the field is √3-Lipschitz at most.

A mesh whose grid would exceed :data:`MAX_NODES` gets a coarser spacing
(:func:`field_spacing`); the bounds above grow with it (the crease terms as h², the rim as h).

Cache: :func:`load_or_build` keeps the field in ``<mesh dir>/.microbot-cache/`` (else
``$XDG_CACHE_HOME/microbot`` or ``~/.cache/microbot``) under the file's content hash, so a
second run loads it in well under a second. Lengths in a throughout.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit, prange

from planner.geometry import clearance_build as build
from planner.geometry.clearance_far import far_distances
from planner.util.atomic import atomic_path

#: Default node spacing, a.
DEFAULT_SPACING = 0.3
#: Largest grid built (nodes); a bigger mesh gets a coarser spacing, and larger error bounds.
MAX_NODES = 1 << 25
#: :func:`trilinear` outside the grid (the grid has two nodes of outside on every side).
OUTSIDE = -1.0e30
#: Bumped whenever the construction changes, so old cache files are rebuilt.
FORMAT_VERSION = 1


@dataclass(frozen=True)
class ClearanceField:
    """Signed clearance to a vessel surface on a grid, a (positive inside).

    Attributes
    ----------
    lo : np.ndarray, shape (3,) float64
        Node (0, 0, 0), a.
    spacing : float
        Node spacing h, a.
    values : np.ndarray, shape (nx, ny, nz) float32
        Signed distance to the surface at node ``lo + (i, j, k) h``, a; C-contiguous.
    band : float
        Nodes within this distance of the surface are exact, a.
    """

    lo: np.ndarray
    spacing: float
    values: np.ndarray
    band: float

    @property
    def dims(self) -> np.ndarray:
        """(nx, ny, nz), int64."""
        return np.asarray(self.values.shape, dtype=np.int64)

    @property
    def inv_spacing(self) -> float:
        """1 / h, 1/a."""
        return 1.0 / self.spacing

    def kernel_fields(self) -> dict:
        """The four kernel fields, ready for ``WorldArrays(**..., **field.kernel_fields())``:
        ``field_lo`` (3,) f8, ``field_inv_h`` float, ``field_dims`` (3,) i8, ``field_values``."""
        return {"field_lo": np.ascontiguousarray(self.lo, dtype=np.float64),
                "field_inv_h": float(self.inv_spacing),
                "field_dims": self.dims,
                "field_values": np.ascontiguousarray(self.values, dtype=np.float32)}

    def at(self, points) -> np.ndarray:
        """Interpolated clearance at points (P, 3) a → (P,) float64 a (:data:`OUTSIDE` off the
        grid)."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        f = self.kernel_fields()
        return clearance_points(f["field_lo"], f["field_inv_h"], f["field_dims"],
                                f["field_values"], pts)


def empty_kernel_fields() -> dict:
    """The kernel fields of a vessel that has no field (every other kind): a 0×0×0 grid, on
    which :func:`trilinear` returns :data:`OUTSIDE`."""
    return {"field_lo": np.zeros(3), "field_inv_h": 1.0,
            "field_dims": np.zeros(3, dtype=np.int64),
            "field_values": np.zeros((0, 0, 0), dtype=np.float32)}


@njit(cache=True, inline="always")
def trilinear(field_lo, field_inv_h, field_dims, field_values, x, y, z):
    """Interpolated signed clearance at (x, y, z), a; :data:`OUTSIDE` off the grid (or NaN in).

    ``field_values`` is (nx, ny, nz) float32, ``field_dims`` its shape (int64), the node
    (i, j, k) at ``field_lo + (i, j, k) / field_inv_h``.
    """
    fx = (x - field_lo[0]) * field_inv_h
    fy = (y - field_lo[1]) * field_inv_h
    fz = (z - field_lo[2]) * field_inv_h
    nx, ny, nz = field_dims[0], field_dims[1], field_dims[2]
    if not (fx >= 0.0 and fy >= 0.0 and fz >= 0.0
            and fx <= nx - 1 and fy <= ny - 1 and fz <= nz - 1):
        return OUTSIDE
    i = min(int(fx), nx - 2)
    j = min(int(fy), ny - 2)
    k = min(int(fz), nz - 2)
    tx, ty, tz = fx - i, fy - j, fz - k
    v = field_values
    c00 = v[i, j, k] + (v[i, j, k + 1] - v[i, j, k]) * tz
    c01 = v[i, j + 1, k] + (v[i, j + 1, k + 1] - v[i, j + 1, k]) * tz
    c10 = v[i + 1, j, k] + (v[i + 1, j, k + 1] - v[i + 1, j, k]) * tz
    c11 = v[i + 1, j + 1, k] + (v[i + 1, j + 1, k + 1] - v[i + 1, j + 1, k]) * tz
    c0 = c00 + (c01 - c00) * ty
    c1 = c10 + (c11 - c10) * ty
    return c0 + (c1 - c0) * tx


@njit(cache=True, parallel=True)
def clearance_points(field_lo, field_inv_h, field_dims, field_values, points):
    """:func:`trilinear` at points (P, 3) a → (P,) float64 a."""
    out = np.empty(points.shape[0])
    for p in prange(points.shape[0]):
        out[p] = trilinear(field_lo, field_inv_h, field_dims, field_values,
                           points[p, 0], points[p, 1], points[p, 2])
    return out


def default_band(spacing: float) -> float:
    """Exact-distance band, a: every node of every grid cell that holds a point of clearance
    ≤ 1.1 a is within ``1.1 + √3 h`` of the surface."""
    return 1.1 + math.sqrt(3.0) * spacing


def field_spacing(bounds, spacing: float = DEFAULT_SPACING, max_nodes: int = MAX_NODES) -> float:
    """``spacing``, or the smallest coarser one whose grid over ``bounds`` (2, 3) has at most
    ``max_nodes`` nodes, a."""
    bounds = np.asarray(bounds, dtype=np.float64)
    h = float(spacing)
    while int(np.prod(_grid(bounds, h)[1])) > max_nodes:
        h *= 1.25
    return h


def _grid(bounds: np.ndarray, h: float) -> tuple[np.ndarray, tuple]:
    lo = bounds[0] - 2.0 * h
    dims = tuple(int(math.ceil((bounds[1, q] + 2.0 * h - lo[q]) / h)) + 1 for q in range(3))
    return lo, dims


def build_clearance_field(mesh, spacing: float = DEFAULT_SPACING, band=None) -> ClearanceField:
    """Sample the signed distance to a closed surface on a grid (see the module notes).

    Parameters
    ----------
    mesh : VesselMesh or trimesh.Trimesh
        Closed surface, vertices in a (anything with ``vertices`` (V, 3) and ``faces`` (F, 3)).
    spacing : float
        Node spacing h, a (> 0).
    band : float, optional
        Distance from the surface within which node values are exact, a
        (default :func:`default_band`).

    Returns
    -------
    ClearanceField
    """
    h = float(spacing)
    if not h > 0.0:
        raise ValueError(f"spacing must be positive (got {spacing!r})")
    band = default_band(h) if band is None else float(band)
    V = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    F = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    bounds = np.stack([V.min(axis=0), V.max(axis=0)])
    lo, dims = _grid(bounds, h)
    inside, _ = build.parity_inside(V, F, lo, h, dims)
    d2, tri = build.band_distances(V, F, lo, h, dims, band)
    inside = inside.reshape(-1)
    far_distances(V, F, lo, h, dims, band, d2, tri, inside)
    del tri
    values = np.empty(d2.shape[0], dtype=np.float32)
    build.signed_values(d2, inside, values)
    return ClearanceField(lo=lo, spacing=h, values=values.reshape(dims), band=band)


# --- cache -----------------------------------------------------------------------------------

def cache_dirs(mesh_path) -> list[Path]:
    """Where the field of ``mesh_path`` is cached, in order of preference."""
    dirs = [Path(mesh_path).parent / ".microbot-cache"]
    xdg = os.environ.get("XDG_CACHE_HOME")
    try:
        dirs.append(Path(xdg) / "microbot" if xdg else Path.home() / ".cache" / "microbot")
    except RuntimeError:  # no home folder: the mesh's own folder only
        pass
    return dirs


def cache_name(vessel_mesh, spacing: float) -> str:
    """``<stem>-<sha256[:16]>-h<h>.npz`` (``-s<scale>`` added for a scale other than 1)."""
    scale = "" if vessel_mesh.scale == 1.0 else f"-s{float(vessel_mesh.scale)!r}"
    return f"{vessel_mesh.path.stem}-{vessel_mesh.sha256[:16]}-h{float(spacing)!r}{scale}.npz"


def _meta(vessel_mesh, spacing: float, band: float) -> np.ndarray:
    return np.array([f"v{FORMAT_VERSION}", vessel_mesh.sha256, repr(float(vessel_mesh.scale)),
                     repr(float(spacing)), repr(float(band))])


def load_or_build(vessel_mesh, spacing: float = DEFAULT_SPACING) -> ClearanceField:
    """The clearance field of a :class:`~planner.config.mesh_file.VesselMesh`, from the cache
    when a valid one exists, else built and cached (atomically).

    ``spacing`` is coarsened only for a mesh whose grid would exceed :data:`MAX_NODES`
    (:func:`field_spacing`). A cache file that cannot be read, or whose metadata or arrays do
    not match this mesh and spacing, is rebuilt and replaced. When no cache folder is writable
    the field is built and returned without being stored.
    """
    h = field_spacing(vessel_mesh.bounds, spacing)
    band = default_band(h)
    name = cache_name(vessel_mesh, h)
    meta = _meta(vessel_mesh, h, band)
    dims = _grid(vessel_mesh.bounds, h)[1]
    for folder in cache_dirs(vessel_mesh.path):
        field = _read_cached(folder / name, meta, dims)
        if field is not None:
            return field
    field = build_clearance_field(vessel_mesh, h, band)
    for folder in cache_dirs(vessel_mesh.path):
        if _write_cached(folder / name, field, meta):
            break
    return field


def _read_cached(path: Path, meta: np.ndarray, dims) -> "ClearanceField | None":
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            stored_meta = data["meta"]
            lo = np.asarray(data["lo"], dtype=np.float64)
            values = data["values"]
    except Exception:  # truncated, not a zip, CRC mismatch, missing key: rebuild
        return None
    ok = (stored_meta.shape == meta.shape and bool((stored_meta == meta).all())
          and lo.shape == (3,) and bool(np.isfinite(lo).all())
          and values.dtype == np.float32 and values.shape == tuple(dims)
          and bool(np.isfinite(values).all()))
    if not ok:
        return None
    return ClearanceField(lo=lo, spacing=float(meta[3]), values=np.ascontiguousarray(values),
                          band=float(meta[4]))


def _write_cached(path: Path, field: ClearanceField, meta: np.ndarray) -> bool:
    try:
        with atomic_path(path, suffix=".npz") as tmp:
            np.savez_compressed(tmp, meta=meta, lo=field.lo, values=field.values)
    except OSError:
        return False
    return True
