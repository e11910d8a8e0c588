"""The centreline graph of a volume or closed mesh vessel (docs/method.md §2): the skeleton of
its lumen mask, each skeleton voxel a node with the lumen's radius there, joined to its 26
neighbours.

* skeleton: :func:`skimage.morphology.skeletonize` (Lee's 3-D thinning) of the mask — a
  volume's own mask (:mod:`planner.config.volume_file`), or a closed mesh voxelised at a pitch
  that puts about :data:`MESH_VOXELS` voxels in its box (trimesh's surface voxels, filled and
  eroded by one voxel);
* radius: the Euclidean distance transform of the mask at each node, a (the distance from the
  voxel centre to the nearest voxel centre outside, so within one voxel of the lumen's true
  radius; the image box does not count as outside);
* ends: nodes with one neighbour. Where the lumen runs out of the image (two or more capped
  ends), the default start and target lie :data:`~planner.config.surface.END_INSET` inside
  the two capped ends farthest apart along the graph (:meth:`CentrelineGraph.farthest_pair`),
  the start at the wider of the two (a trunk, where a flow would enter);
  otherwise they are the two skeleton ends farthest apart along the graph (geodesic,
  Dijkstra), the start the one first in voxel order, each moved along the graph from its end
  to the first node that is at least the inset plus one voxel's half-diagonal from the wall.

The graph is cached beside the file (``.microbot-cache/``), like a clearance field. Lengths in
a.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from planner.config.surface import END_INSET, vessel_surface
from planner.errors import SceneError
from planner.util.atomic import atomic_path
from planner.util.cache import cache_dirs

#: Voxels in the box of a closed mesh when it is voxelised for its skeleton.
MESH_VOXELS = 2_000_000
#: The ends compared for the farthest pair (the first this many in voxel order).
MAX_ENDS = 256
#: Default endpoints closer than this are refused (a ball's skeleton is a stub), a.
MIN_APART = 4.0


@dataclass(frozen=True)
class CentrelineGraph:
    """A skeleton as a graph.

    Attributes
    ----------
    points : np.ndarray, shape (N, 3)
        Node positions (skeleton voxel centres), a, in voxel order.
    radius : np.ndarray, shape (N,)
        Lumen radius at each node (distance transform), a.
    edges : np.ndarray, shape (E, 2) int64
        Node pairs that are 26-neighbours, i < j.
    inset_ok : np.ndarray, shape (N,) bool
        Whether a robot centre at the node keeps the default endpoints' inset from the wall
        and from any cut end.
    """

    points: np.ndarray
    radius: np.ndarray
    edges: np.ndarray
    inset_ok: np.ndarray

    @functools.cached_property
    def degree(self) -> np.ndarray:
        return np.bincount(self.edges.ravel(), minlength=len(self.points))

    def ends(self) -> np.ndarray:
        """Nodes of degree 1, in voxel order, int64."""
        return np.flatnonzero(self.degree == 1)

    def _matrix(self):
        from scipy.sparse import coo_matrix

        n = len(self.points)
        w = np.linalg.norm(self.points[self.edges[:, 1]] - self.points[self.edges[:, 0]], axis=1)
        m = coo_matrix((w, (self.edges[:, 0], self.edges[:, 1])), shape=(n, n))
        return (m + m.T).tocsr()

    def farthest_pair(self, places: np.ndarray) -> tuple[int, int]:
        """The two of ``places`` (K, 3), a, farthest apart along the lumen: each goes to its
        nearest node, and the pair's distance is the graph's between those nodes (plus the two
        straight steps to them). Returns their indices, the smaller first."""
        from scipy.sparse.csgraph import dijkstra
        from scipy.spatial import cKDTree

        step, node = cKDTree(self.points).query(np.asarray(places, dtype=float))
        dist = dijkstra(self._matrix(), indices=np.unique(node))
        row = {n: k for k, n in enumerate(np.unique(node))}
        k = len(places)
        total = np.full((k, k), -1.0)
        for a in range(k):
            along = dist[row[node[a]], node] + step[a] + step
            total[a] = np.where(np.isfinite(along), along, -1.0)
        np.fill_diagonal(total, -1.0)
        a, b = np.unravel_index(int(np.argmax(total)), total.shape)
        if total[a, b] <= 0.0:
            raise SceneError("start: no two of the vessel's cut ends are joined by its lumen "
                             "(component: all keeps parts that do not meet?); give start and "
                             "target")
        return (int(a), int(b)) if a < b else (int(b), int(a))

    def default_endpoints(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Start and target: the two ends farthest apart along the graph, each moved inward to
        the first node that keeps the inset (see the module docstring).

        Raises
        ------
        SceneError
            When the skeleton has fewer than two ends, or no node keeps the inset.
        """
        from scipy.sparse.csgraph import dijkstra

        ends = self.ends()[:MAX_ENDS]
        if len(ends) < 2:
            raise SceneError(f"start: the vessel's centreline has {len(ends)} end(s), so it has "
                             "no default start and target; give start and target")
        graph = self._matrix()
        dist = dijkstra(graph, indices=ends)
        among = dist[:, ends]
        among[~np.isfinite(among)] = -1.0
        a, b = np.unravel_index(int(np.argmax(among)), among.shape)
        if among[a, b] <= 0.0:
            raise SceneError("start: the vessel's centreline ends are not connected; give "
                             "start and target")
        first, second = sorted((int(ends[a]), int(ends[b])))
        _, pred = dijkstra(graph, indices=first, return_predecessors=True)
        path = [second]
        while path[-1] != first:
            path.append(int(pred[path[-1]]))
        path = np.asarray(path[::-1])
        ok = np.flatnonzero(self.inset_ok[path])
        if ok.size == 0:
            raise SceneError("start: no point of the vessel's centreline keeps a robot clear "
                             "of its wall (the lumen is too thin); give start and target")
        start, target = self.points[path[ok[0]]], self.points[path[ok[-1]]]
        apart = float(np.linalg.norm(target - start))
        if apart < MIN_APART:  # a ball or a blob: its skeleton is a point or a stub
            raise SceneError(f"start: the vessel's centreline is too short for default "
                             f"endpoints (its ends are {apart:.3g} a apart); give start and "
                             "target")
        return _point(start), _point(target)


def _point(p: np.ndarray) -> tuple[float, float, float]:
    return float(p[0]), float(p[1]), float(p[2])


def centreline_graph(mask: np.ndarray, affine: np.ndarray, at_border: np.ndarray,
                     inset: float) -> CentrelineGraph:
    """The centreline graph of a lumen mask.

    Parameters
    ----------
    mask : np.ndarray, shape (nx, ny, nz) bool
        Lumen voxels.
    affine : np.ndarray, shape (4, 4)
        Voxel index → position, a.
    at_border : np.ndarray, shape (3, 2) bool
        Sides of the mask where the lumen is cut (it runs out of the image there).
    inset : float
        The clearance a default endpoint keeps from the wall and a cut, a.
    """
    from scipy import ndimage
    from skimage.morphology import skeletonize

    from scipy.spatial import cKDTree

    voxel = np.linalg.norm(affine[:3, :3], axis=0)
    skeleton = skeletonize(mask)
    if skeleton.dtype != bool:
        skeleton = skeleton > 0
    ijk = np.argwhere(skeleton)
    if len(ijk) == 0:
        raise SceneError("start: the vessel's lumen has no centreline (too thin for its "
                         "voxels); give start and target")
    # The distance transform at the skeleton alone: the nearest background voxel is one of the
    # shell round the lumen (a whole-image transform costs ~10x more on a 256^3 mask).
    shell = np.argwhere(ndimage.binary_dilation(mask, structure=np.ones((3, 3, 3), bool))
                        & ~mask)
    if len(shell):
        radius, _ = cKDTree(shell * voxel).query(ijk * voxel)
    else:
        radius = np.full(len(ijk), np.inf)
    half_diagonal = 0.5 * float(np.linalg.norm(voxel))
    keep = radius - half_diagonal >= inset
    shape = np.asarray(mask.shape)
    for axis in range(3):  # the cut planes lie half a voxel past the outermost voxel centres
        # (measured from the centres: half a voxel to spare)
        for side, plane in ((0, 0), (1, shape[axis] - 1)):
            if at_border[axis, side]:
                keep &= np.abs(ijk[:, axis] - plane) * voxel[axis] >= inset + half_diagonal
    edges = _neighbour_pairs(ijk, shape)
    points = ijk.astype(float) @ affine[:3, :3].T + affine[:3, 3]
    return CentrelineGraph(points=points, radius=radius, edges=edges, inset_ok=keep)


def _neighbour_pairs(ijk: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """(i, j) pairs, i < j, of the points (N, 3) that are 26-neighbours."""
    code = np.ravel_multi_index(tuple(ijk.T), tuple(shape))
    order = np.argsort(code)
    sorted_code = code[order]
    pairs = []
    for d in np.argwhere(np.ones((3, 3, 3), dtype=bool)) - 1:
        if tuple(d) <= (0, 0, 0):  # each pair once: only the offsets after (0, 0, 0)
            continue
        other = ijk + d
        valid = ((other >= 0) & (other < shape)).all(axis=1)
        c = np.ravel_multi_index(tuple(other[valid].T), tuple(shape))
        at = np.searchsorted(sorted_code, c)
        at = np.minimum(at, len(sorted_code) - 1)
        hit = sorted_code[at] == c
        src = np.flatnonzero(valid)[hit]
        dst = order[at[hit]]
        pairs.append(np.stack([np.minimum(src, dst), np.maximum(src, dst)], axis=1))
    if not pairs:
        return np.zeros((0, 2), dtype=np.int64)
    return np.concatenate(pairs).astype(np.int64)


def surface_centreline(vessel) -> CentrelineGraph:
    """The centreline graph of a volume vessel (its mask) or a mesh vessel (voxelised), from
    the cache beside the file when one is there (:mod:`planner.util.cache`, keyed by the
    surface's content hash, as the in-process cache is: an edited file is a new surface)."""
    surface = vessel_surface(vessel)
    key = (surface.sha256, float(surface.scale), str(vessel.kind))
    graph = _GRAPHS.get(key)
    if graph is None:
        graph = _build_or_load(vessel, surface)
        _GRAPHS[key] = graph
        while len(_GRAPHS) > 8:
            _GRAPHS.pop(next(iter(_GRAPHS)))
    return graph


_GRAPHS: dict = {}


#: Bumped whenever the graph's construction changes, so old cache files are rebuilt.
FORMAT_VERSION = 1
_ARRAYS = ("points", "radius", "edges", "inset_ok")


def _build_or_load(vessel, surface) -> CentrelineGraph:
    name = f"{surface.path.stem}-{surface.sha256[:16]}-centreline.npz"
    meta = np.array([f"v{FORMAT_VERSION}", surface.sha256, repr(float(surface.scale)),
                     repr(float(END_INSET))])
    for folder in cache_dirs(surface.path):
        graph = _read_cached(folder / name, meta)
        if graph is not None:
            return graph
    if vessel.kind == "volume":
        from planner.config.volume_file import read_volume

        lumen = read_volume(vessel)
        graph = centreline_graph(lumen.mask, lumen.affine, lumen.at_border, END_INSET)
    else:
        mask, affine = _voxelise(surface)
        graph = centreline_graph(mask, affine, np.zeros((3, 2), dtype=bool), END_INSET)
    for folder in cache_dirs(surface.path):
        try:
            with atomic_path(folder / name, suffix=".npz") as tmp:
                np.savez_compressed(tmp, meta=meta,
                                    **{k: getattr(graph, k) for k in _ARRAYS})
            break
        except OSError:
            continue
    return graph


def _read_cached(path, meta: np.ndarray) -> "CentrelineGraph | None":
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            stored = data["meta"]
            arrays = {k: np.asarray(data[k]) for k in _ARRAYS}
    except Exception:  # truncated, not a zip, a key missing: build it again
        return None
    n = len(arrays["points"])
    ok = (stored.shape == meta.shape and bool((stored == meta).all())
          and arrays["points"].shape == (n, 3) and arrays["radius"].shape == (n,)
          and arrays["inset_ok"].shape == (n,) and arrays["edges"].ndim == 2
          and arrays["edges"].shape[1] == 2
          and (arrays["edges"].size == 0 or (0 <= arrays["edges"].min()
                                              and arrays["edges"].max() < n)))
    return CentrelineGraph(**arrays) if ok else None


def _voxelise(surface) -> tuple[np.ndarray, np.ndarray]:
    """A closed surface's inside as a mask and its affine: trimesh's surface voxels, filled,
    then eroded by one voxel (the surface layer reaches up to a voxel outside)."""
    from scipy import ndimage

    lo, hi = surface.bounds
    pitch = float((np.prod(hi - lo) / MESH_VOXELS) ** (1.0 / 3.0))
    grid = surface.mesh.voxelized(pitch).fill()
    mask = ndimage.binary_erosion(np.asarray(grid.matrix, dtype=bool))
    affine = np.asarray(grid.transform, dtype=float)
    return mask, affine
