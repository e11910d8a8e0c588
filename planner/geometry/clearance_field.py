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

A mesh whose grid would exceed :data:`MAX_NODES` (an organ's vessels, a 256³ image) gets a
*two-level* field instead (:mod:`.clearance_fine`): a coarse grid of at most
:data:`COARSE_NODES` nodes, refined by blocks of 8³ nodes at the default h kept only where
they come within :data:`FINE_REACH` (2.5 a) of the surface. There every node within the reach
is exact, its sign from the nearest feature's pseudo-normal, so the bounds above hold
unchanged near the 1 a decision; farther (kept nodes beyond the band, points off the kept
blocks) the coarse value is used, pushed out to ±band or ±2.5 a. The coarse grid's sign is
right there because its spacing is kept below 1.8 a: its nodes near the surface are exact, and
a 1-Lipschitz function interpolated over a cell of diagonal √3 h errs by less than
√3 h / 2 < 1.62 a.

Cache: :func:`load_or_build` keeps the field in ``<mesh dir>/.microbot-cache/`` (else
``$XDG_CACHE_HOME/microbot`` or ``~/.cache/microbot``) under the file's content hash, so a
second run loads it in well under a second. Lengths in a throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from dataclasses import field as dataclass_field
from pathlib import Path

import numpy as np
from numba import njit, prange

from planner.errors import SceneError
from planner.geometry import clearance_build as build
from planner.geometry.clearance_far import far_distances
from planner.geometry.clearance_fine import build_fine
from planner.geometry.clearance_grid import OUTSIDE, default_band, field_value, trilinear
from planner.util.atomic import atomic_path
from planner.util.cache import cache_dirs

#: Default node spacing, a.
DEFAULT_SPACING = 0.3
#: Largest one-level grid built (nodes); a bigger mesh gets a two-level field.
MAX_NODES = 1 << 25
#: Nodes of a two-level field's coarse grid, as a rule (its fine blocks hold the 1 a decision).
COARSE_NODES = 1 << 23
#: Coarsest spacing of that grid, a: beyond the fine band (1.62 a) its sign must be right, and
#: a 1-Lipschitz function interpolated over a cell errs by less than √3 h / 2 (< 1.62 for
#: h < 1.87). A box that needs a coarser grid gets this one, up to COARSE_NODES_LIMIT nodes.
COARSE_MAX_SPACING = 1.8
#: Most coarse nodes built (~13 bytes a node while building: ~1.7 GB at the limit); a bigger box
#: is refused.
COARSE_NODES_LIMIT = 1 << 27
#: A two-level field keeps fine blocks over every point within this distance of the surface, a.
FINE_REACH = 2.5
#: Bumped whenever the construction changes, so old cache files are rebuilt.
FORMAT_VERSION = 2

__all__ = ["OUTSIDE", "default_band", "trilinear", "ClearanceField", "build_clearance_field",
           "load_or_build"]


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
    fine_lo, fine_spacing, fine_index, fine_values, fine_reach
        A two-level field's fine part (:mod:`.clearance_fine`): node (i, j, k) at
        ``fine_lo + (i, j, k) fine_spacing``, stored in block ``fine_index[i // 8, j // 8,
        k // 8]`` (−1: not kept) of ``fine_values`` (K, 8, 8, 8) float32; every point within
        ``fine_reach`` of the surface lies in kept blocks. A one-level field has no blocks.
    """

    lo: np.ndarray
    spacing: float
    values: np.ndarray
    band: float
    fine_lo: np.ndarray = dataclass_field(default_factory=lambda: np.zeros(3))
    fine_spacing: float = 1.0
    fine_index: np.ndarray = dataclass_field(default_factory=lambda: np.zeros((0, 0, 0), np.int32))
    fine_values: np.ndarray = dataclass_field(default_factory=lambda: np.zeros(
        (0, build.BLOCK, build.BLOCK, build.BLOCK), np.float32))
    fine_reach: float = 0.0

    @property
    def two_level(self) -> bool:
        """Whether fine blocks near the surface refine a coarse grid."""
        return self.fine_index.shape[0] > 0

    @property
    def dims(self) -> np.ndarray:
        """(nx, ny, nz), int64."""
        return np.asarray(self.values.shape, dtype=np.int64)

    @property
    def inv_spacing(self) -> float:
        """1 / h, 1/a."""
        return 1.0 / self.spacing

    def kernel_fields(self) -> dict:
        """The kernel fields, ready for ``WorldArrays(**..., **field.kernel_fields())``:
        ``field_lo`` (3,) f8, ``field_inv_h`` float, ``field_dims`` (3,) i8, ``field_values``,
        and for a two-level field the fine part's ``fine_lo``, ``fine_inv_h``, ``fine_index``,
        ``fine_values`` and ``fine_reach`` (its own struct family, see
        :data:`planner.geometry.kernels.VESSEL_FAMILIES`)."""
        fields = {"field_lo": np.ascontiguousarray(self.lo, dtype=np.float64),
                  "field_inv_h": float(self.inv_spacing),
                  "field_dims": self.dims,
                  "field_values": np.ascontiguousarray(self.values, dtype=np.float32)}
        if self.two_level:
            fields.update(self._fine_fields())
        return fields

    def _fine_fields(self) -> dict:
        return {"fine_lo": np.ascontiguousarray(self.fine_lo, dtype=np.float64),
                "fine_inv_h": float(1.0 / self.fine_spacing),
                "fine_index": np.ascontiguousarray(self.fine_index, dtype=np.int32),
                "fine_values": np.ascontiguousarray(self.fine_values, dtype=np.float32),
                "fine_reach": float(self.fine_reach)}

    def at(self, points) -> np.ndarray:
        """Interpolated clearance at points (P, 3) a → (P,) float64 a (:data:`OUTSIDE` off the
        grid)."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        args = {**self.kernel_fields(), **self._fine_fields()}  # empty blocks: one grid
        return clearance_points(*args.values(), pts)


def empty_kernel_fields() -> dict:
    """The kernel fields of a vessel that has no field (every other kind): a 0×0×0 grid, on
    which :func:`trilinear` returns :data:`OUTSIDE`."""
    return ClearanceField(lo=np.zeros(3), spacing=1.0, values=np.zeros((0, 0, 0), np.float32),
                          band=0.0).kernel_fields()


@njit(cache=True, parallel=True)
def clearance_points(field_lo, field_inv_h, field_dims, field_values, fine_lo, fine_inv_h,
                     fine_index, fine_values, fine_reach, points):
    """:func:`.field_value` at points (P, 3) a → (P,) float64 a."""
    out = np.empty(points.shape[0])
    for p in prange(points.shape[0]):
        out[p] = field_value(field_lo, field_inv_h, field_dims, field_values, fine_lo,
                             fine_inv_h, fine_index, fine_values, fine_reach,
                             points[p, 0], points[p, 1], points[p, 2])
    return out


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

def refine(coarse: ClearanceField, mesh, spacing: float = DEFAULT_SPACING) -> ClearanceField:
    """``coarse`` with fine blocks of ``spacing`` near the surface of ``mesh``: a two-level
    field (:mod:`.clearance_fine`)."""
    V = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    F = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    lo, dims = _grid(np.stack([V.min(axis=0), V.max(axis=0)]), float(spacing))
    index, values = build_fine(V, F, lo, float(spacing), dims, FINE_REACH, coarse)
    return replace(coarse, fine_lo=lo, fine_spacing=float(spacing), fine_index=index,
                   fine_values=values, fine_reach=FINE_REACH)


def plan_field(bounds, spacing: float = DEFAULT_SPACING) -> tuple[float, bool]:
    """(grid spacing, two-level) of the field over ``bounds`` (2, 3): one grid of ``spacing``
    while it holds at most :data:`MAX_NODES` nodes; beyond, a coarse grid of about
    :data:`COARSE_NODES` nodes (finer where :data:`COARSE_MAX_SPACING` requires it, up to
    :data:`COARSE_NODES_LIMIT`) refined by fine blocks of ``spacing`` near the surface.

    Raises
    ------
    SceneError
        For a box that needs more than :data:`COARSE_NODES_LIMIT` coarse nodes.
    """
    bounds = np.asarray(bounds, dtype=np.float64)
    if int(np.prod(_grid(bounds, float(spacing))[1])) <= MAX_NODES:
        return float(spacing), False
    h = min(field_spacing(bounds, spacing, COARSE_NODES), COARSE_MAX_SPACING)
    nodes = int(np.prod(_grid(bounds, h)[1]))
    if nodes > COARSE_NODES_LIMIT:
        size = " x ".join(f"{v:.4g}" for v in bounds[1] - bounds[0])
        raise SceneError(f"vessel.file: the surface's box ({size} a) is too large for its "
                         f"clearance field ({nodes:,} coarse nodes at {h:g} a, more than "
                         f"{COARSE_NODES_LIMIT:,}); crop the vessel or lower vessel.scale")
    return h, True


# --- cache -----------------------------------------------------------------------------------

def cache_name(vessel_mesh, spacing: float, two_level: bool = False) -> str:
    """``<stem>-<sha256[:16]>-h<h>.npz`` (``-s<scale>`` added for a scale other than 1,
    ``-fine`` for a two-level field)."""
    scale = "" if vessel_mesh.scale == 1.0 else f"-s{float(vessel_mesh.scale)!r}"
    fine = "-fine" if two_level else ""
    return (f"{vessel_mesh.path.stem}-{vessel_mesh.sha256[:16]}-h{float(spacing)!r}{scale}"
            f"{fine}.npz")


def _meta(vessel_mesh, spacing: float, band: float, fine_spacing: float) -> np.ndarray:
    return np.array([f"v{FORMAT_VERSION}", vessel_mesh.sha256, repr(float(vessel_mesh.scale)),
                     repr(float(spacing)), repr(float(band)), repr(float(fine_spacing)),
                     repr(FINE_REACH)])


def load_or_build(vessel_mesh, spacing: float = DEFAULT_SPACING) -> ClearanceField:
    """The clearance field of a :class:`~planner.config.mesh_file.VesselMesh`, from the cache
    when a valid one exists, else built and cached (atomically).

    A mesh whose grid of ``spacing`` would exceed :data:`MAX_NODES` gets a two-level field
    (:func:`plan_field`). A cache file that cannot be read, or whose metadata or arrays do
    not match this mesh and spacing, is rebuilt and replaced. When no cache folder is writable
    the field is built and returned without being stored.
    """
    h, two_level = plan_field(vessel_mesh.bounds, spacing)
    band = default_band(h)
    name = cache_name(vessel_mesh, h, two_level)
    meta = _meta(vessel_mesh, h, band, spacing if two_level else 0.0)
    dims = _grid(vessel_mesh.bounds, h)[1]
    for folder in cache_dirs(vessel_mesh.path):
        cached = _read_cached(folder / name, meta, dims, two_level)
        if cached is not None:
            return cached
    built = build_clearance_field(vessel_mesh, h, band)
    if two_level:
        built = refine(built, vessel_mesh, spacing)
    for folder in cache_dirs(vessel_mesh.path):
        if _write_cached(folder / name, built, meta):
            break
    return built


def _read_cached(path: Path, meta: np.ndarray, dims, two_level: bool) -> "ClearanceField | None":
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            stored_meta = data["meta"]
            lo = np.asarray(data["lo"], dtype=np.float64)
            values = data["values"]
            fine = {k: data[k] for k in ("fine_lo", "fine_index", "fine_values")} \
                if two_level else {}
    except Exception:  # truncated, not a zip, CRC mismatch, missing key: rebuild
        return None
    ok = (stored_meta.shape == meta.shape and bool((stored_meta == meta).all())
          and lo.shape == (3,) and bool(np.isfinite(lo).all())
          and values.dtype == np.float32 and values.shape == tuple(dims)
          and bool(np.isfinite(values).all()))
    if ok and two_level:
        index, blocks = fine["fine_index"], fine["fine_values"]
        ok = (fine["fine_lo"].shape == (3,) and bool(np.isfinite(fine["fine_lo"]).all())
              and index.dtype == np.int32 and index.ndim == 3
              and blocks.dtype == np.float32 and blocks.shape[1:] == (build.BLOCK,) * 3
              and int(index.min(initial=-1)) >= -1
              and int(index.max(initial=-1)) < blocks.shape[0]
              and bool(np.isfinite(blocks).all()))
    if not ok:
        return None
    field = ClearanceField(lo=lo, spacing=float(meta[3]), values=np.ascontiguousarray(values),
                           band=float(meta[4]))
    if two_level:
        field = replace(field, fine_lo=np.asarray(fine["fine_lo"], dtype=np.float64),
                        fine_spacing=float(meta[5]),
                        fine_index=np.ascontiguousarray(fine["fine_index"]),
                        fine_values=np.ascontiguousarray(fine["fine_values"]),
                        fine_reach=float(meta[6]))
    return field


def _write_cached(path: Path, field: ClearanceField, meta: np.ndarray) -> bool:
    fine = ({"fine_lo": field.fine_lo, "fine_index": field.fine_index,
             "fine_values": field.fine_values} if field.two_level else {})
    # A two-level field's blocks (~250 MB for a 256³ image) are stored as they are: zlib took
    # 6 s of a 20 s first run there, and a cache is for reading back fast.
    save = np.savez if field.two_level else np.savez_compressed
    try:
        with atomic_path(path, suffix=".npz") as tmp:
            save(tmp, meta=meta, lo=field.lo, values=field.values, **fine)
    except OSError:
        return False
    return True
