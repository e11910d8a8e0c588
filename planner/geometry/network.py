"""The lumen of a vessel network (docs/method.md §2): segments, their bins, volume and flow split.

A network's lumen is the union over its edges of round cones (the convex hull of the sphere of
radius r_i at node i and the sphere of radius r_j at node j), each cut flat by the plane through
an open end (a node of degree 1) perpendicular to its edge. A robot centre is feasible when
some segment holds it 1 a deep (:func:`planner.geometry.network_kernels.inside_network`).

In a segment's axial half-plane (h along the axis from end a, rho from the axis) the round
cone of length L and half-angle θ (sin θ = (r_a − r_b) / L) is sphere a up to
h = r_a sin θ, the cone line ``rho = (r_a − h sin θ) / cos θ`` up to h = L + r_b sin θ, then
sphere b. Everything below (section radius, bounding box, volume) is exact for one segment;
only the union's volume is a quadrature (:func:`union_volume`).

- **Bins**: a uniform grid of cubic bins (edge half the smallest radius, or coarser so that
  the box holds at most ``MAX_BINS`` bins, :func:`planner.config.network_graph.index_bin_size`);
  a segment is registered in every bin whose centre lies within half the bin's diagonal of it
  (its depth there ≥ −half diagonal, a 1-Lipschitz test), so a point only looks at the one to
  three segments near it, whatever the network's size.
- **Volume**: Σ of the exact cut round-cone volumes, less the overlaps Σ (n(p) − 1) over the
  points p covered by n ≥ 2 segments. Overlaps can only occur in bins that hold two or more
  segments; each such bin is integrated by the midpoint rule on :data:`OVERLAP_SUBDIVISIONS`³
  sub-cells (or more, for sub-cells ≤ 1/6 of the thinnest radius). Measured against 96³
  sub-cells (data/bifurcation.yaml, data/tree.yaml): relative error of the total 5e-5 and
  7e-6 (tests/test_network_vessel.py also checks it against an independent Monte Carlo
  estimate).
- **Flow split** (docs/method.md §2, network flow): Hagen–Poiseuille on the segment graph,
  conductance r̄⁴ / L per segment (r̄ its mean radius), a unit flux fed at the first open end,
  every other open end at pressure 0; each segment's flux is stored relative to the inlet's.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from planner.config import NetworkArrays
from planner.config.network_graph import MAX_BINS, end_radius, index_bin_size
from planner.errors import SceneError
from planner.geometry import kernels, network_kernels

#: Most (segment, bin) candidates the bin build may test: beyond, the network is too large.
MAX_CANDIDATES = 100_000_000
#: Sub-cells per bin edge in the overlap quadrature of :func:`union_volume` (at least; more
#: where the bins are wider than 8/3 of the thinnest radius, so a sub-cell stays ≤ r/6).
OVERLAP_SUBDIVISIONS = 16
#: Most quadrature points of :func:`union_volume`: beyond, fewer sub-cells per bin (never < 8).
MAX_OVERLAP_POINTS = 16_000_000


@dataclass(frozen=True)
class NetworkGeometry:
    """The E segments of a network vessel and their bins, built once per vessel.

    Attributes
    ----------
    graph : NetworkArrays
        The checked network (nodes, edges, resolved radii).
    fields : kernels.SegmentArrays
        The segments as the kernels read them.
    y_lo, y_hi : ndarray, shape (E,)
        Axial extent of each cut segment, a (0 and L at open ends, −r_a and L + r_b else).
    """

    graph: NetworkArrays
    fields: kernels.SegmentArrays
    y_lo: np.ndarray
    y_hi: np.ndarray

    @staticmethod
    def build(graph: NetworkArrays) -> "NetworkGeometry":
        nodes, edges, radii = graph.nodes, graph.edges, graph.radii
        a = np.array(nodes[edges[:, 0], :3], dtype=np.float64)
        b = np.array(nodes[edges[:, 1], :3], dtype=np.float64)
        length = np.sqrt(((b - a) ** 2).sum(axis=1))
        u = (b - a) / length[:, None]
        ra = np.array(radii[:, 0], dtype=np.float64)
        rb = np.array(radii[:, 1], dtype=np.float64)
        slope = (ra - rb) / length
        cos = np.sqrt(1.0 - slope * slope)
        degree = graph.degree
        open_a = degree[edges[:, 0]] == 1
        open_b = degree[edges[:, 1]] == 1
        y_lo = np.where(open_a, 0.0, -ra)
        y_hi = np.where(open_b, length, length + rb)
        flux, inlet_r2 = _flux_split(graph, length, ra, rb)
        empty_bins = dict(seg_bin_lo=np.zeros(3), seg_inv_bin=1.0,
                          seg_bin_dims=np.ones(3, dtype=np.int64),
                          seg_bin_start=np.zeros(2, dtype=np.int64),
                          seg_bin_items=np.zeros(0, dtype=np.int64))
        fields = kernels.SegmentArrays(
            seg_a=a, seg_b=b, seg_u=np.ascontiguousarray(u), seg_len=length, seg_ra=ra,
            seg_rb=rb, seg_slope=slope, seg_cos=cos, seg_open_a=np.array(open_a),
            seg_open_b=np.array(open_b), seg_flux=flux, inlet_r2=float(inlet_r2), **empty_bins,
        )
        geometry = NetworkGeometry(graph, fields, y_lo, y_hi)
        bins = geometry._bins()
        return NetworkGeometry(graph, fields._replace(**bins), y_lo, y_hi)

    # --- per segment ----------------------------------------------------------------------

    def __len__(self) -> int:
        return int(self.fields.seg_len.shape[0])

    def section_radius(self, e: np.ndarray, h: np.ndarray) -> np.ndarray:
        """Radius of segment e's round cone in the section at h along its axis, a (0 beyond
        its end spheres); ``e`` and ``h`` broadcast."""
        f = self.fields
        e = np.asarray(e)
        h = np.asarray(h, dtype=float)
        ra, rb, length = f.seg_ra[e], f.seg_rb[e], f.seg_len[e]
        slope, cos = f.seg_slope[e], f.seg_cos[e]
        cap_a = np.sqrt(np.maximum(ra * ra - h * h, 0.0))
        cap_b = np.sqrt(np.maximum(rb * rb - (h - length) ** 2, 0.0))
        side = (ra - slope * h) / cos
        return np.where(h < ra * slope, cap_a, np.where(h > length + rb * slope, cap_b, side))

    def support(self, direction: np.ndarray) -> np.ndarray:
        """Support function of every cut segment: max over segment e of direction · p, a.

        The section radius R(h) is concave, so max over h of ``(a + h u) · d + R(h) |d⊥|`` is
        at an end of the cut extent, at a tangent circle, or at a sphere's own support point.
        """
        f = self.fields
        d = np.asarray(direction, dtype=float)
        c = f.seg_u @ d
        s = np.sqrt(np.maximum(1.0 - c * c, 0.0))
        base = f.seg_a @ d
        e = np.arange(len(self))
        y1 = f.seg_ra * f.seg_slope
        y2 = f.seg_len + f.seg_rb * f.seg_slope
        candidates = []
        for h in (self.y_lo, self.y_hi, np.clip(y1, self.y_lo, self.y_hi),
                  np.clip(y2, self.y_lo, self.y_hi)):
            candidates.append(base + h * c + s * self.section_radius(e, h))
        star_a = f.seg_ra * c  # sphere a's support point
        ok_a = (star_a >= self.y_lo) & (star_a <= np.minimum(y1, self.y_hi))
        candidates.append(np.where(ok_a, base + f.seg_ra, -np.inf))
        star_b = f.seg_len + f.seg_rb * c
        ok_b = (star_b >= np.maximum(y2, self.y_lo)) & (star_b <= self.y_hi)
        candidates.append(np.where(ok_b, base + f.seg_len * c + f.seg_rb, -np.inf))
        return np.max(np.stack(candidates), axis=0)

    @functools.cached_property
    def boxes(self) -> np.ndarray:
        """Exact axis-aligned box of every cut segment, shape (E, 2, 3): (lo, hi), a."""
        out = np.empty((len(self), 2, 3))
        for k in range(3):
            d = np.zeros(3)
            d[k] = 1.0
            out[:, 1, k] = self.support(d)
            out[:, 0, k] = -self.support(-d)
        return out

    @functools.cached_property
    def volumes(self) -> np.ndarray:
        """Exact volume of every cut segment, (E,) a³: ∫ π R(h)² dh over its extent."""
        f = self.fields
        ra, rb, length, slope = f.seg_ra, f.seg_rb, f.seg_len, f.seg_slope
        y1, y2 = ra * slope, length + rb * slope
        lo, hi = self.y_lo, self.y_hi

        def span(t0, t1):
            return np.maximum(t0, lo), np.minimum(t1, hi)

        def cube(t):
            return t * t * t

        # Sphere a's part, then the cone, then sphere b's (each clipped to the cut extent).
        t0, t1 = span(-ra, y1)
        t1 = np.maximum(t1, t0)
        cap_a = ra * ra * (t1 - t0) - (cube(t1) - cube(t0)) / 3.0
        t0, t1 = span(y1, y2)
        t1 = np.maximum(t1, t0)
        cone = (ra * ra * (t1 - t0) - ra * slope * (t1 * t1 - t0 * t0)
                + slope * slope * (cube(t1) - cube(t0)) / 3.0) / (1.0 - slope * slope)
        t0, t1 = span(y2, length + rb)
        t1 = np.maximum(t1, t0)
        cap_b = rb * rb * (t1 - t0) - (cube(t1 - length) - cube(t0 - length)) / 3.0
        return math.pi * (cap_a + cone + cap_b)

    # --- the whole lumen ------------------------------------------------------------------

    @property
    def r_min(self) -> float:
        """The thinnest end radius of any segment, a."""
        return float(min(self.fields.seg_ra.min(), self.fields.seg_rb.min()))

    @property
    def length(self) -> float:
        """Sum of the segment lengths (node to node), a."""
        return float(self.fields.seg_len.sum())

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned box of the lumen (lo, hi), each (3,), a."""
        return self.boxes[:, 0].min(axis=0), self.boxes[:, 1].max(axis=0)

    @functools.cached_property
    def volume(self) -> float:
        """Volume of the union of the cut segments, a³ (see :func:`union_volume`)."""
        return union_volume(self)

    def open_ends(self) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """(centre (3,), inward unit normal (3,), radius) per open end, in node order."""
        return self.graph.open_ends()

    def point_parts(self, point: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One point against every segment, each (E,) a: the depth in the uncut round cone
        (positive inside) and the distances inside the planes of end a and end b (+inf where
        that end is not open). For messages; the kernels test only nearby segments."""
        f = self.fields
        rel = np.asarray(point, dtype=float) - f.seg_a
        h = (rel * f.seg_u).sum(axis=1)
        rho = np.sqrt(np.maximum((rel * rel).sum(axis=1) - h * h, 0.0))
        k = f.seg_cos * h - f.seg_slope * rho
        wall = np.where(k < 0, f.seg_ra - np.hypot(rho, h),
                        np.where(k > f.seg_cos * f.seg_len, f.seg_rb - np.hypot(rho, h - f.seg_len),
                                 f.seg_ra - (f.seg_cos * rho + f.seg_slope * h)))
        plane_a = np.where(f.seg_open_a, h, np.inf)
        plane_b = np.where(f.seg_open_b, f.seg_len - h, np.inf)
        return wall, plane_a, plane_b

    def reason(self, point: np.ndarray, clearance: float) -> str:
        """Why ``point`` is not ``clearance`` deep in the lumen (call only when it is not)."""
        wall, plane_a, plane_b = self.point_parts(point)
        plane = np.minimum(plane_a, plane_b)
        depth = np.minimum(wall, plane)
        edges = self.graph.edges

        def end_node(e: int) -> int:
            return int(edges[e, 0] if plane_a[e] <= plane_b[e] else edges[e, 1])

        if depth.max() < 0.0:
            cut = np.flatnonzero((wall >= 0.0) & (plane < 0.0))
            if cut.size:
                return (f"beyond the open end at node {end_node(int(cut[0]))} (the lumen is cut "
                        "flat there)")
            return "outside the vessel lumen"
        e = int(np.argmax(depth))
        if plane[e] < wall[e]:
            return (f"closer than {clearance:g} a (the robot radius) to the open end at node "
                    f"{end_node(e)}")
        return f"closer than {clearance:g} a (the robot radius) to the vessel wall"

    def _bins(self) -> dict:
        lo, hi = self.bounds()
        extent = hi - lo
        bin_size = index_bin_size(float(np.prod(extent)), self.r_min)
        dims = np.floor(extent / bin_size).astype(np.int64) + 1
        while int(dims.prod()) > MAX_BINS:  # rounding up each axis can overshoot
            bin_size *= 1.05
            dims = np.floor(extent / bin_size).astype(np.int64) + 1
        lo = lo - 1e-6
        boxes = self.boxes
        first = np.floor((boxes[:, 0] - lo) / bin_size).astype(np.int64)
        last = np.minimum(np.floor((boxes[:, 1] - lo) / bin_size).astype(np.int64), dims - 1)
        candidates = int((last - first + 1).prod(axis=1).sum())
        if candidates > MAX_CANDIDATES:
            raise SceneError(f"vessel.edges: the network is too large to index ({candidates:,} "
                             "segment-bin pairs); use fewer or shorter edges")
        struct = self.fields._replace(seg_bin_lo=lo, seg_inv_bin=1.0 / bin_size,
                                      seg_bin_dims=dims)
        counts = np.zeros(int(dims.prod()), dtype=np.int64)
        _register(struct, first, last, bin_size, counts, counts[:0], counts[:0], False)
        start = np.zeros(counts.size + 1, dtype=np.int64)
        np.cumsum(counts, out=start[1:])
        items = np.empty(int(start[-1]), dtype=np.int64)
        _register(struct, first, last, bin_size, counts, start, items, True)
        return dict(seg_bin_lo=lo, seg_inv_bin=float(1.0 / bin_size), seg_bin_dims=dims,
                    seg_bin_start=start, seg_bin_items=items)


@njit(cache=True)
def _register(v, first, last, bin_size, counts, start, items, fill):
    """Count (``fill`` False) or list (True) the segments of each bin: segment e goes into
    every bin of its box whose centre it comes within half a bin diagonal of."""
    dims = v.seg_bin_dims
    lo = v.seg_bin_lo
    reach = 0.5 * math.sqrt(3.0) * bin_size * (1.0 + 1e-9) + 1e-9
    cursor = start[:-1].copy() if fill else counts[:0]
    for e in range(v.seg_len.shape[0]):
        for i in range(first[e, 0], last[e, 0] + 1):
            x = lo[0] + (i + 0.5) * bin_size
            for j in range(first[e, 1], last[e, 1] + 1):
                y = lo[1] + (j + 0.5) * bin_size
                for k in range(first[e, 2], last[e, 2] + 1):
                    z = lo[2] + (k + 0.5) * bin_size
                    if network_kernels.segment_depth(v, e, x, y, z) < -reach:
                        continue
                    b = (i * dims[1] + j) * dims[2] + k
                    if fill:
                        items[cursor[b]] = e
                        cursor[b] += 1
                    else:
                        counts[b] += 1


@njit(cache=True, parallel=True)
def _overlap_integral(v, shared, bin_size, m):
    """Σ over the listed bins of ∫ (n(p) − 1)⁺ dp, n(p) the segments holding p, by the
    midpoint rule on m³ sub-cells per bin, a³."""
    dims, lo = v.seg_bin_dims, v.seg_bin_lo
    start, items = v.seg_bin_start, v.seg_bin_items
    h = bin_size / m
    out = np.zeros(shared.shape[0])
    for q in prange(shared.shape[0]):
        b = shared[q]
        i = b // (dims[1] * dims[2])
        j = (b // dims[2]) % dims[1]
        k = b % dims[2]
        total = 0
        for a in range(m):
            x = lo[0] + i * bin_size + (a + 0.5) * h
            for c in range(m):
                y = lo[1] + j * bin_size + (c + 0.5) * h
                for d in range(m):
                    z = lo[2] + k * bin_size + (d + 0.5) * h
                    n = 0
                    for t in range(start[b], start[b + 1]):
                        if network_kernels.segment_depth(v, items[t], x, y, z) >= 0.0:
                            n += 1
                    if n > 1:
                        total += n - 1
        out[q] = total * h * h * h
    return out


def union_volume(geometry: NetworkGeometry, subdivisions: int = OVERLAP_SUBDIVISIONS) -> float:
    """Volume of the lumen, a³: the exact segment volumes less their overlaps.

    Overlaps lie only in bins listing two or more segments; each is integrated by the midpoint
    rule with ``subdivisions``³ sub-cells or more, so that a sub-cell is at most 1/6 of the
    thinnest radius (fewer, down to 8³, when that would exceed :data:`MAX_OVERLAP_POINTS`
    points). The error is that of counting lattice points in a
    smooth region: measured against 96³ sub-cells, 5e-5 of the total for
    data/bifurcation.yaml and 7e-6 for data/tree.yaml at 16³, 1.3e-4 and 4e-5 at 8³.
    """
    f = geometry.fields
    per_bin = np.diff(f.seg_bin_start)
    shared = np.flatnonzero(per_bin > 1).astype(np.int64)
    total = float(geometry.volumes.sum())
    if shared.size == 0:
        return total
    bin_size = 1.0 / f.seg_inv_bin
    m = max(int(subdivisions), math.ceil(6.0 * bin_size / geometry.r_min))
    while m > 8 and shared.size * m**3 > MAX_OVERLAP_POINTS:
        m -= 1
    with kernels.threads_for(shared.size * m**3):
        overlap = _overlap_integral(f, shared, bin_size, m)
    return total - float(overlap.sum())


@njit(cache=True)
def _sample_weights(v, owner, points, keep):
    """For each candidate point of segment ``owner[p]``: keep it when that segment holds it,
    with probability 1 / (segments holding it) (``keep`` holds uniform draws, replaced by the
    verdict)."""
    start, items = v.seg_bin_start, v.seg_bin_items
    for p in range(points.shape[0]):
        x, y, z = points[p, 0], points[p, 1], points[p, 2]
        if network_kernels.segment_depth(v, owner[p], x, y, z) < 0.0:
            keep[p] = 0.0
            continue
        b = network_kernels.segment_bin(v, x, y, z)
        n = 0
        if b >= 0:
            for t in range(start[b], start[b + 1]):
                if network_kernels.segment_depth(v, items[t], x, y, z) >= 0.0:
                    n += 1
        keep[p] = 1.0 if keep[p] * max(n, 1) < 1.0 else 0.0


def sample_lumen(geometry: NetworkGeometry, rng: np.random.Generator, n: int) -> np.ndarray:
    """n points uniform in the lumen, (n, 3) a.

    A segment is drawn in proportion to its volume, a point uniform in the cylinder around it
    (radius max(r_a, r_b), its cut extent), kept when the segment holds it, and then with
    probability 1 / (segments holding it) so that overlaps are not counted twice. About half
    the draws are kept, however little of the bounding box the lumen fills.
    """
    f = geometry.fields
    weights = geometry.volumes / geometry.volumes.sum()
    r_max = np.maximum(f.seg_ra, f.seg_rb)
    basis_1, basis_2 = _segment_bases(f.seg_u)
    out: list[np.ndarray] = []
    have = 0
    while have < n:
        m = max(2 * (n - have), 16)
        e = rng.choice(len(weights), size=m, p=weights)
        h = rng.uniform(geometry.y_lo[e], geometry.y_hi[e])
        rho = r_max[e] * np.sqrt(rng.uniform(0.0, 1.0, m))
        phi = rng.uniform(0.0, 2.0 * math.pi, m)
        pts = (f.seg_a[e] + h[:, None] * f.seg_u[e]
               + (rho * np.cos(phi))[:, None] * basis_1[e]
               + (rho * np.sin(phi))[:, None] * basis_2[e])
        keep = rng.uniform(0.0, 1.0, m)
        _sample_weights(f, e.astype(np.int64), np.ascontiguousarray(pts), keep)
        good = pts[keep > 0.5]
        out.append(good)
        have += len(good)
    return np.concatenate(out)[:n]


def _segment_bases(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to each axis u (E, 3) and to each other."""
    helper = np.zeros_like(u)
    helper[np.arange(len(u)), np.argmin(np.abs(u), axis=1)] = 1.0
    e1 = helper - (helper * u).sum(axis=1, keepdims=True) * u
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(u, e1)


def _flux_split(graph: NetworkArrays, length: np.ndarray, ra: np.ndarray,
                rb: np.ndarray) -> tuple[np.ndarray, float]:
    """Hagen–Poiseuille flux of every segment relative to the inlet's, signed along its axis
    i → j, and the inlet's squared radius (a²).

    Conductance r̄⁴ / L per segment (r̄ = (r_i + r_j) / 2; the common factor π / (8 μ) cancels);
    a unit flux enters at the first open end, every other open end is held at pressure 0,
    and Kirchhoff's law holds at every other node (a sparse solve of the graph Laplacian).
    """
    import scipy.sparse as sp  # here, not at import: ~0.1 s off every start
    import scipy.sparse.linalg as spla

    edges = graph.edges
    n_nodes = len(graph.nodes)
    opens = graph.open_nodes
    inlet = int(opens[0])
    conductance = (0.5 * (ra + rb)) ** 4 / length
    i, j = edges[:, 0], edges[:, 1]
    lap = sp.coo_matrix((np.concatenate([conductance, conductance, -conductance, -conductance]),
                         (np.concatenate([i, j, i, j]), np.concatenate([i, j, j, i]))),
                        shape=(n_nodes, n_nodes)).tocsr()
    unknown = np.ones(n_nodes, dtype=bool)
    unknown[opens[1:]] = False  # outlets: pressure 0
    free = np.flatnonzero(unknown)
    rhs = np.zeros(free.size)
    rhs[np.searchsorted(free, inlet)] = 1.0
    pressure = np.zeros(n_nodes)
    pressure[free] = spla.spsolve(lap[free][:, free].tocsc(), rhs) if free.size > 1 else \
        rhs / lap[free][:, free].toarray().ravel()
    flux = conductance * (pressure[i] - pressure[j])
    e_in, side = graph.edge_at(inlet)
    into = flux[e_in] if side == 0 else -flux[e_in]  # the inlet edge's flux into the network
    here, there = (ra[e_in], rb[e_in]) if side == 0 else (rb[e_in], ra[e_in])
    r_in = end_radius(float(here), float(there), float(length[e_in]))
    return np.ascontiguousarray(flux / into), r_in * r_in
