"""Reading a mesh vessel's surface file (docs/method.md §2, mesh vessels).

:func:`read_vessel_mesh` turns any surface trimesh reads (STL, OBJ, PLY, OFF, GLB, ...) into a
closed, outward-oriented triangle mesh in a (the robot radius):

1. load, multiply the vertices by ``scale`` (a per file unit);
2. merge coincident vertices, drop degenerate and duplicate faces;
3. make the winding consistent (only when it is not already);
4. cap every open boundary loop flat: a fan of triangles from the loop's area centroid (the cut
   ends of a segmented vessel are such loops; a fan is valid for loops of any length);
5. check that the result is watertight, and turn it the right way round when its signed
   volume is negative (an inside-out file).

Every problem the user can fix is a :class:`~planner.errors.SceneError` whose message starts
with ``vessel.file:``. Reads are cached in-process per (absolute path, mtime, size, scale), so
a scene that is validated, then built, reads its file once.
"""

from __future__ import annotations

import functools
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.config.source_file import FileCache, read_source
from planner.errors import SceneError

#: A mesh whose |volume| is below this fraction of its bounding box's volume holds no volume.
MIN_VOLUME_FRACTION = 1e-9
#: Meshes kept by the in-process cache (the most recently read ones).
CACHE_SIZE = 8


@dataclass(frozen=True)
class MeshEnd:
    """One capped boundary loop of a mesh vessel (an open end), lengths in a.

    Attributes
    ----------
    center : np.ndarray, shape (3,)
        Area centroid of the cap, a.
    normal : np.ndarray, shape (3,)
        Unit normal of the cap pointing into the vessel.
    radius : float
        Mean distance of the loop's vertices from ``center``, a.
    """

    center: np.ndarray
    normal: np.ndarray
    radius: float

    def __iter__(self):
        # ``center, normal, radius = end`` works like the network kinds' (centre, normal, r).
        return iter((self.center, self.normal, self.radius))


@dataclass(frozen=True)
class VesselMesh:
    """A vessel surface ready for the clearance field: closed, outward-oriented, in a.

    Shared by every reader of the in-process cache: its arrays are read-only.

    Attributes
    ----------
    vertices : np.ndarray, shape (V, 3) float64
        Vertices, a (the file's, scaled and merged, then one apex per cap).
    faces : np.ndarray, shape (F, 3) int64
        Triangles as vertex indices, wound outward (counter-clockwise seen from outside).
    volume : float
        Enclosed volume, a³ (> 0).
    sha256 : str
        Hex SHA-256 of the file's bytes (the clearance field's cache key, with ``scale``).
    ends : tuple of MeshEnd
        One per capped boundary loop, ordered by the loop's smallest vertex index (vertices are
        numbered in order of first appearance in the file), so a file always gives the same
        order; empty for a closed file.
    path : pathlib.Path
        Absolute path of the file.
    scale : float
        The factor the file's coordinates were multiplied by.
    """

    vertices: np.ndarray
    faces: np.ndarray
    volume: float
    sha256: str
    ends: tuple
    path: Path
    scale: float

    @property
    def bounds(self) -> np.ndarray:
        """Axis-aligned bounding box, shape (2, 3): (lo, hi), a."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    @functools.cached_property
    def mesh(self):
        """The capped surface as a ``trimesh.Trimesh`` (built on first use; do not modify)."""
        import trimesh

        return trimesh.Trimesh(vertices=self.vertices, faces=self.faces, process=False,
                               validate=False)


_CACHE = FileCache(CACHE_SIZE)


def _fail(path, what: str) -> SceneError:
    return SceneError(f"vessel.file: {path} {what}")


def read_vessel_mesh(path, scale: float = 1.0) -> VesselMesh:
    """Read, scale, cap and orient a vessel surface file.

    Parameters
    ----------
    path : str or os.PathLike
        The surface file (any format trimesh reads, picked by its suffix).
    scale : float
        a per file unit (> 0, finite).

    Returns
    -------
    VesselMesh

    Raises
    ------
    SceneError
        ``vessel.file: ...`` when the file is missing or unreadable, holds no triangles, is
        still not closed after its boundary loops are capped, or encloses no volume.
    """
    scale = float(scale)
    if not np.isfinite(scale) or scale <= 0.0:
        raise SceneError(f"vessel.scale: must be a positive number (got {scale!r})")
    p = Path(os.path.abspath(os.fspath(path)))
    key = _CACHE.key(p, _fail, scale)
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    data = read_source(p, _fail)
    vertices, faces = _binary_stl(data) if p.suffix.lower() == ".stl" else (None, None)
    if vertices is None:
        vertices, faces = _load_triangles(p)
    if not np.isfinite(vertices).all():
        raise _fail(p, "has vertices that are not finite numbers")
    result = close_surface(p, vertices * scale, faces, hashlib.sha256(data).hexdigest(), scale)
    _CACHE.put(key, result)
    return result


#: One triangle of a binary STL file.
_STL_TRIANGLE = np.dtype([("normal", "<f4", 3), ("corners", "<f4", (3, 3)), ("attr", "<u2")])


def _binary_stl(data: bytes):
    """(vertices (3F, 3), faces (F, 3)) of a binary STL file's bytes, or (None, None) when the
    bytes are not one (ASCII STL, or a size that does not match the triangle count)."""
    if len(data) < 84:
        return None, None
    n = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
    if n == 0 or len(data) != 84 + 50 * n:
        return None, None
    tri = np.frombuffer(data, dtype=_STL_TRIANGLE, count=n, offset=84)
    vertices = tri["corners"].reshape(-1, 3).astype(np.float64)
    return vertices, np.arange(3 * n, dtype=np.int64).reshape(n, 3)


def _load_triangles(p: Path) -> tuple[np.ndarray, np.ndarray]:
    """The file's triangles as (vertices (V, 3) float64, faces (F, 3) int64), unprocessed."""
    import trimesh

    suffix = p.suffix.lower().lstrip(".")
    if not suffix:
        raise _fail(p, "has no suffix, so its format is unknown (use .stl, .obj, .ply, .off, .glb)")
    try:
        loaded = trimesh.load(str(p), force="mesh", process=False)
    except Exception as exc:  # trimesh raises anything from ValueError to struct.error
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise _fail(p, f"is not a mesh trimesh can read ({reason[:200]})") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise _fail(p, "holds no triangles")
    vertices = np.asarray(loaded.vertices, dtype=np.float64)
    faces = np.asarray(loaded.faces, dtype=np.int64)
    if faces.ndim != 2 or faces.shape[0] == 0 or vertices.shape[0] == 0:
        raise _fail(p, "holds no triangles")
    return vertices, faces


def close_surface(p: Path, vertices, faces, sha: str, scale: float) -> VesselMesh:
    """Steps 2-5 of the module docstring on triangles already scaled to a: merge, clean, wind,
    cap and orient.

    Parameters
    ----------
    p : pathlib.Path
        The file the triangles came from (named in errors, and where the field is cached).
    vertices : np.ndarray, shape (V, 3) float64
        Vertices, a.
    faces : np.ndarray, shape (F, 3) int64
        Triangles as vertex indices.
    sha : str
        The content hash that keys the clearance field's cache.
    scale : float
        The factor the file's coordinates were multiplied by (recorded, not applied).
    """
    if faces.min() < 0 or faces.max() >= vertices.shape[0]:
        raise _fail(p, "has faces that name vertices it does not have")
    V, F = _merge_vertices(vertices, faces)
    F = _drop_bad_faces(V, F)
    if F.shape[0] == 0:
        raise _fail(p, "holds no triangles of non-zero area")
    V, F = _drop_unreferenced(V, F)
    edges = _Edges(F, V.shape[0])
    if not edges.winding_consistent():
        import trimesh

        mesh = trimesh.Trimesh(vertices=V, faces=F, process=False, validate=False)
        trimesh.repair.fix_winding(mesh)
        F = np.asarray(mesh.faces, dtype=np.int64)
        edges = _Edges(F, V.shape[0])
    loops = _boundary_loops(p, edges)
    caps = []
    if loops:
        V, F, caps = _cap_loops(V, F, loops)
        edges = _Edges(F, V.shape[0])
    open_edges = edges.open_count()
    if open_edges or not edges.winding_consistent():
        raise _fail(p, f"is not closed: {open_edges} edges do not join exactly two faces even "
                       "after its boundary loops are capped (holes that touch, or non-manifold "
                       "edges)")
    extent = np.ptp(V, axis=0)
    tri = V[F]
    volume = float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()) / 6.0
    if not abs(volume) > MIN_VOLUME_FRACTION * float(np.prod(extent)) or extent.min() <= 0.0:
        raise _fail(p, "encloses no volume")
    if volume < 0.0:
        F = np.ascontiguousarray(F[:, ::-1])  # an inside-out file: turn every face round
    V.flags.writeable = False
    F.flags.writeable = False
    return VesselMesh(vertices=V, faces=F, volume=abs(volume), sha256=sha,
                      ends=_cap_ends(V, F, caps), path=p, scale=scale)


def _merge_vertices(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices equal to 1e-10 of the mesh's extent; the merged vertices keep the order
    of their first appearance, so a file always gives the same numbering."""
    span = float(np.ptp(V, axis=0).max())
    tol = span * 1e-10 if span > 0.0 else 1.0
    q = np.round((V - V.min(axis=0)) / tol).astype(np.int64)
    order = np.lexsort((q[:, 2], q[:, 1], q[:, 0]))  # stable: equal keys keep file order
    qs = q[order]
    starts = np.ones(len(V), dtype=bool)
    starts[1:] = (qs[1:] != qs[:-1]).any(axis=1)
    group_sorted = np.cumsum(starts) - 1
    first = order[starts]  # smallest original index of each group
    rank = np.empty(first.shape[0], dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(first.shape[0])
    ids = np.empty(len(V), dtype=np.int64)
    ids[order] = rank[group_sorted]
    merged = np.empty((first.shape[0], 3), dtype=np.float64)
    merged[rank] = V[first]
    return merged, ids[F]


def _drop_bad_faces(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Faces with a repeated vertex, of zero area, or repeating an earlier face, removed."""
    keep = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])
    tri = V[F]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    keep &= area2 > 0.0
    F = F[keep]
    canon = np.sort(F, axis=1)
    _, first = np.unique(canon, axis=0, return_index=True) if len(V) >= 1 << 21 else \
        np.unique((canon[:, 0] << 42) | (canon[:, 1] << 21) | canon[:, 2], return_index=True)
    return F[np.sort(first)]


def _drop_unreferenced(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    used = np.zeros(len(V), dtype=bool)
    used[F] = True
    if used.all():
        return V, F
    new = np.cumsum(used) - 1
    return V[used], new[F]


class _Edges:
    """The directed edges (u -> v, in each face's winding) of a face list and their counts."""

    def __init__(self, F: np.ndarray, n_vertices: int):
        self.directed = np.stack([F.reshape(-1), F[:, [1, 2, 0]].reshape(-1)], axis=1)
        u, v = self.directed[:, 0], self.directed[:, 1]
        keys = np.minimum(u, v) * np.int64(n_vertices) + np.maximum(u, v)
        _, self.inverse, self.counts = np.unique(keys, return_inverse=True, return_counts=True)
        self.inverse = self.inverse.ravel()
        self.forward = u < v

    def open_count(self) -> int:
        """Edges not shared by exactly two faces."""
        return int(np.count_nonzero(self.counts != 2))

    def winding_consistent(self) -> bool:
        """Whether every edge of two faces runs opposite ways in them."""
        forward = np.bincount(self.inverse, weights=self.forward, minlength=self.counts.size)
        pair = self.counts == 2
        return bool((forward[pair] == 1).all())

    def boundary(self) -> np.ndarray:
        """The directed edges of one face only, (B, 2)."""
        return self.directed[self.counts[self.inverse] == 1]


def _boundary_loops(p: Path, edges: _Edges) -> list[np.ndarray]:
    """The mesh's open boundary loops, each as vertex indices in the faces' winding order.

    Each loop starts at its smallest vertex index; loops are sorted by that index. A boundary
    that is not a set of disjoint simple loops (two holes sharing a vertex) cannot be capped by a
    fan: that is an error.
    """
    directed = edges.boundary()  # each boundary edge as its one face winds it (u -> v)
    if directed.shape[0] == 0:
        return []
    starts, start_counts = np.unique(directed[:, 0], return_counts=True)
    if (start_counts > 1).any() or not np.array_equal(np.sort(directed[:, 1]), starts):
        raise _fail(p, "is not closed: its boundary has vertices where holes touch, so it "
                       "cannot be capped")
    nxt = dict(zip(directed[:, 0].tolist(), directed[:, 1].tolist()))
    loops = []
    for first in starts.tolist():  # ascending: each loop is found from its smallest vertex
        if first not in nxt:
            continue
        loop = [first]
        v = nxt.pop(first)
        while v != first:
            loop.append(v)
            v = nxt.pop(v)
        loops.append(np.asarray(loop, dtype=np.int64))
    return loops


def _cap_loops(V: np.ndarray, F: np.ndarray, loops):
    """Add a flat fan over every loop.

    Returns the new vertices and faces and, per loop, (its cap's face indices, the apex vertex
    index, the loop's vertex indices).
    """
    apexes, new_faces, caps = [], [], []
    n_vert, n_face = V.shape[0], F.shape[0]
    for loop in loops:
        k = n_vert + len(apexes)
        apexes.append(_area_centroid(V[loop]))
        u, v = loop, np.roll(loop, -1)
        # The loop runs u -> v in its face's winding, so the cap must run v -> u.
        new_faces.append(np.stack([v, u, np.full_like(u, k)], axis=1))
        caps.append((np.arange(n_face, n_face + loop.size), k, loop))
        n_face += loop.size
    return np.vstack([V, np.asarray(apexes)]), np.vstack([F] + new_faces), caps


def _area_centroid(ring: np.ndarray) -> np.ndarray:
    """Area centroid of the fan over a closed polygon, shape (3,) (the vertex mean if flat)."""
    mean = ring.mean(axis=0)
    nxt = np.roll(ring, -1, axis=0)
    area = 0.5 * np.linalg.norm(np.cross(ring - mean, nxt - mean), axis=1)
    total = area.sum()
    if not total > 0.0:
        return mean
    return ((ring + nxt + mean) / 3.0 * area[:, None]).sum(axis=0) / total


def _cap_ends(V: np.ndarray, F: np.ndarray, caps) -> tuple:
    """A :class:`MeshEnd` per cap, its normal pointing into the (outward-oriented) mesh."""
    ends = []
    for cap_faces, apex, loop in caps:
        tri = V[F[cap_faces]]
        area_vec = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).sum(axis=0)
        norm = float(np.linalg.norm(area_vec))
        normal = -area_vec / norm if norm > 0.0 else np.zeros(3)
        center = V[apex].copy()
        radius = float(np.linalg.norm(V[loop] - center, axis=1).mean())
        center.flags.writeable = False
        normal.flags.writeable = False
        ends.append(MeshEnd(center=center, normal=normal, radius=radius))
    return tuple(ends)


def clear_cache() -> None:
    """Forget every cached read (tests; a long-lived process that edits files in place)."""
    _CACHE.clear()
