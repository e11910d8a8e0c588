"""Poiseuille flow in a volume vessel (docs/method.md §2, flow in volumes): the steady
Hagen–Poiseuille flow of its centreline graph (:mod:`planner.config.centreline_graph`), with a
parabolic profile about the centreline, sampled once on a grid.

1. **The split.** Each edge of the skeleton (two 26-neighbour voxels) conducts ∝ r̄⁴ / L, r̄
   the mean of its nodes' section radii (step 2). The flow enters at the skeleton node nearest
   the widest cut end and leaves at the nodes nearest every other cut end, all at one common
   pressure (a closed lumen: from the default start's node to the default target's). Other
   skeleton ends (blind ends, the thinning's short spurs) take no flow, and a point of the
   lumen takes its profile from the nearest node that does. One sparse solve gives every
   edge's flux; it is conserved at every node.
2. **The profile.** At a point of the lumen, with n its nearest skeleton node, t̂ the node's
   flow direction (the flux-weighted mean of its edges' directions), Q its flux (the largest of
   its edges') and R its section radius (its distance transform less half a voxel: the
   iso-surface lies half-way between the last voxel in and the first out), ρ the distance from
   the point to the line through n along t̂: ``u = U (1 − ρ² / R²) t̂`` (zero beyond R) with
   ``U = 2 Q / (π R²)``, so a round section carries Q. Fluxes are scaled so that the inlet's
   centreline runs at 1 (× ``max_speed``).
3. **The grid.** u per unit ``max_speed`` at the nodes of a grid over the lumen's box (its
   spacing chosen for about :data:`MAX_NODES` nodes, and no finer than half a voxel), zero
   outside; :func:`planner.sim.flow.flow_at` interpolates it trilinearly. The field is
   continuous (unlike a network's per-segment one) and errs where the interpolation does: at
   most a few per cent of the centreline speed for a vessel a few grid nodes across.

Speeds in a/τ (per unit ``max_speed``), lengths in a.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.errors import SceneError

#: Most nodes of the flow grid (3 float32 each: 48 MiB).
MAX_NODES = 4_000_000


@dataclass(frozen=True)
class FlowGrid:
    """Poiseuille velocity per unit ``max_speed`` at the nodes ``lo + (i, j, k) h``.

    Attributes
    ----------
    lo : np.ndarray, shape (3,)
        Node (0, 0, 0), a.
    spacing : float
        h, a.
    values : np.ndarray, shape (nx, ny, nz, 3) float32
        Velocity per unit centreline speed at the inlet, dimensionless.
    max_speed : float
        The fastest node, per unit ``max_speed`` (above 1 where the lumen narrows).
    """

    lo: np.ndarray
    spacing: float
    values: np.ndarray
    max_speed: float


def edge_fluxes(points: np.ndarray, radius: np.ndarray, edges: np.ndarray, inlet: int,
                outlets: np.ndarray) -> np.ndarray:
    """Hagen–Poiseuille flux of every edge, signed along ``edges[k, 0] → edges[k, 1]``, for a
    unit flux fed at node ``inlet`` and drained at the ``outlets`` (pressure 0).

    Parameters
    ----------
    points : (N, 3) a; radius : (N,) section radius, a; edges : (E, 2) int; inlet : int;
    outlets : (K,) int. Nodes not joined to the inlet carry nothing; outlets among them are
    ignored (none joined: :class:`~planner.errors.SceneError`).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.sparse.linalg import spsolve

    n = len(points)
    i, j = edges[:, 0], edges[:, 1]
    length = np.linalg.norm(points[j] - points[i], axis=1)
    r = 0.5 * (radius[i] + radius[j])
    g = r ** 4 / np.maximum(length, 1e-12)
    lap = coo_matrix((np.concatenate([g, g, -g, -g]),
                      (np.concatenate([i, j, i, j]), np.concatenate([i, j, j, i]))),
                     shape=(n, n)).tocsr()
    # Only the part joined to the inlet carries flow; the rest stays at pressure 0.
    _, label = connected_components(lap, directed=False)
    live = label == label[inlet]
    outlets = np.asarray(outlets)[live[np.asarray(outlets)]]
    if len(outlets) == 0:  # the reduced system would be singular (NaN everywhere)
        raise SceneError("flow.kind: a poiseuille flow in this volume has no outlet joined to "
                         "its inlet (the widest cut end): no other cut end is reached through "
                         "the lumen (component: all?); use a uniform flow")
    fixed = np.zeros(n, dtype=bool)
    fixed[outlets] = True
    free = np.flatnonzero(live & ~fixed)
    pressure = np.zeros(n)
    if len(free):
        rhs = np.zeros(len(free))
        rhs[np.searchsorted(free, inlet)] = 1.0
        pressure[free] = spsolve(lap[free][:, free].tocsc(), rhs)
    return g * (pressure[i] - pressure[j])


def node_flow(points: np.ndarray, edges: np.ndarray, flux: np.ndarray) -> tuple:
    """Per node: its flux (the largest of its edges', (N,)) and flow direction ((N, 3) unit,
    the flux-weighted mean of its edges' directions; zero where nothing flows)."""
    n = len(points)
    i, j = edges[:, 0], edges[:, 1]
    u = points[j] - points[i]
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
    vec = np.zeros((n, 3))
    np.add.at(vec, i, flux[:, None] * u)
    np.add.at(vec, j, flux[:, None] * u)
    q = np.zeros(n)
    np.maximum.at(q, i, np.abs(flux))
    np.maximum.at(q, j, np.abs(flux))
    norm = np.linalg.norm(vec, axis=1, keepdims=True)
    direction = np.divide(vec, norm, out=np.zeros_like(vec), where=norm > 0)
    return q, direction


def volume_flow_grid(vessel) -> FlowGrid:
    """The :class:`FlowGrid` of a volume vessel (see the module notes).

    Parameters
    ----------
    vessel : planner.geometry.vessel.Vessel
        A ``volume`` vessel.
    """
    from scipy.spatial import cKDTree

    from planner.config.centreline_graph import surface_centreline

    graph = surface_centreline(vessel.spec)
    points, radius, edges = graph.points, graph.radius, graph.edges
    ends = graph.ends()
    if len(ends) < 2:
        raise SceneError("flow.kind: a poiseuille flow in a volume needs a centreline with two "
                         "ends, and this lumen's has fewer; use a uniform flow")
    tree = cKDTree(points)  # every node: for the ends
    caps = [np.asarray(e.center) for e in vessel.mesh.ends]
    if len(caps) >= 2:
        widest = int(np.argmax([e.radius for e in vessel.mesh.ends]))
        _, at_caps = tree.query(np.stack(caps))
        inlet = int(at_caps[widest])
        outlets = np.unique(np.delete(at_caps, widest))
    else:  # a closed lumen: from the default start's end to the default target's
        try:
            start, target = graph.default_endpoints()
        except SceneError as exc:
            raise SceneError(f"flow.kind: a poiseuille flow in a closed volume runs between "
                             f"its centreline's two farthest ends, and {str(exc)[7:]}") from None
        _, pair = tree.query(np.array([start, target]))
        inlet, outlets = int(pair[0]), np.asarray([int(pair[1])])
    outlets = outlets[outlets != inlet]
    if len(outlets) == 0:
        raise SceneError("flow.kind: a poiseuille flow in this volume has nowhere to leave "
                         "(its inlet is its only end); use a uniform flow")
    # The section's radius at a node: its distance to the nearest outside voxel centre, less
    # half a voxel (the iso-surface lies half-way between the last voxel in and the first out).
    voxel = float(np.min(np.linalg.norm(_voxel_axes(vessel), axis=0)))
    section = np.maximum(radius - 0.5 * voxel, 0.5 * voxel)
    flux = edge_fluxes(points, section, edges, inlet, outlets)
    q, direction = node_flow(points, edges, flux)
    # Scale: the inlet's centreline at 1 (U = 2 Q / (π R²)).
    r_in = float(section[inlet])
    q_in = max(float(q[inlet]), 1e-300)
    q = q * (0.5 * np.pi * r_in * r_in) / q_in
    lo, hi = vessel.bounds()
    h = max(float((np.prod(hi - lo) / MAX_NODES) ** (1.0 / 3.0)), 0.5 * voxel)
    dims = np.maximum(np.ceil((hi - lo) / h).astype(int) + 1, 2)
    axes = [lo[a] + np.arange(dims[a]) * h for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    values = np.zeros((len(grid), 3), dtype=np.float32)
    inside = np.flatnonzero(vessel.clearance_field.at(grid) > 0.0)
    flowing = np.flatnonzero(q > 0.0)  # spurs and parts the flow never reaches: no profile
    if len(inside) and len(flowing):
        x = grid[inside]
        _, k = cKDTree(points[flowing]).query(x)
        nearest = flowing[k]
        d = x - points[nearest]
        t = direction[nearest]
        along = (d * t).sum(axis=1, keepdims=True)
        rho = np.linalg.norm(d - along * t, axis=1)
        big_r = section[nearest]
        shape = np.clip(1.0 - (rho / big_r) ** 2, 0.0, None)
        speed = 2.0 * q[nearest] / (np.pi * big_r * big_r) * shape
        values[inside] = (speed[:, None] * t).astype(np.float32)
    values = values.reshape(tuple(dims) + (3,))
    fastest = float(np.sqrt((values.astype(np.float64) ** 2).sum(axis=-1)).max(initial=0.0))
    return FlowGrid(lo=np.asarray(lo, dtype=np.float64), spacing=h, values=values,
                    max_speed=fastest)


def _voxel_axes(vessel) -> np.ndarray:
    from planner.config.volume_file import read_volume

    return read_volume(vessel.spec).affine[:3, :3]
