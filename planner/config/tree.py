"""The seeded bifurcating vessel tree (docs/method.md §2, ``vessel: {kind: tree}``).

The root segment runs from the origin along +z; each segment splits in two at its far end.
A child has the radius ``r / 2^(1/3)`` of its parent (Murray's law: the cubes of the radii are
conserved at a split), the length ``length_ratio`` × its parent's, and leaves its parent's
direction at ±``angle`` degrees, both children in one plane through the parent's axis turned
about it by a random angle drawn from ``seed``. ``generations`` levels of splits give
``2^(g+1) - 1`` segments and ``2^g`` leaves.

Each segment is a cylinder of its own radius (the edges carry their radii), so the junction
node keeps the parent's radius and the children leave its sphere narrower. Nodes are numbered
level by level: node 0 is the root's open end, node 1 the first junction, the last ``2^g``
nodes the leaves in generation order — so the open ends in node order are the root, then the
leaves, and the default target is the first leaf.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Allowed ``generations`` (16 gives 131 071 segments: a Murray tree from an arteriole down to
#: capillaries; the global layer builds its lattice only along the route, docs/method.md §6).
MAX_GENERATIONS = 16
#: Murray's law: a child's radius is its parent's over 2^(1/3).
MURRAY_RATIO = 2.0 ** (-1.0 / 3.0)


def perpendicular_bases(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For every unit row of ``d`` (M, 3), two unit vectors (e1, e2) with (e1, e2, d)
    right-handed and orthonormal: two (M, 3) arrays.

    e1 is built from the world axis least aligned with d, so the basis is the same on every
    machine (for d = +z: e1 = +x, e2 = +y).
    """
    helper = np.zeros_like(d)
    helper[np.arange(len(d)), np.argmin(np.abs(d), axis=1)] = 1.0
    e1 = helper - (helper * d).sum(axis=1, keepdims=True) * d
    e1 /= np.sqrt((e1 * e1).sum(axis=1, keepdims=True))
    return e1, np.cross(d, e1)


def tree_network(spec: Any) -> tuple[tuple[tuple[float, ...], ...], tuple[tuple, ...]]:
    """The nodes and edges of a tree vessel.

    Parameters
    ----------
    spec
        Anything with the tree fields of :class:`~planner.config.VesselSpec`:
        ``generations``, ``root_radius`` (a), ``root_length`` (a), ``length_ratio``,
        ``angle`` (degrees) and ``seed``.

    Returns
    -------
    nodes : tuple of (x, y, z, radius)
        ``2^(g+1)`` nodes, a; a node's radius is that of the segment that ends there.
    edges : tuple of (i, j, r_i, r_j)
        ``2^(g+1) - 1`` edges, parent before child, each with its own radius at both ends.
    """
    xyz, radius, parent = tree_arrays(spec)
    nodes = tuple(zip(*xyz.T.tolist(), radius.tolist()))
    edges = tuple(zip(parent[1:].tolist(), range(1, len(parent)), radius[1:].tolist(),
                      radius[1:].tolist()))
    return nodes, edges


def tree_arrays(spec: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tree of :func:`tree_network` as arrays, one generation at a time.

    Every tip of a generation splits at once; the random turns are drawn in tip order, so the
    tree is the one a tip-by-tip loop grows, to the last bit (a 16-generation tree has 131 071
    segments: a loop over them took 8 s).

    Returns
    -------
    xyz : ndarray, shape (N, 3)
        Node positions, a (N = ``2^(g+1)``).
    radius : ndarray, shape (N,)
        Radius of the segment that ends at each node, a (node 0: the root's).
    parent : ndarray of int64, shape (N,)
        The node each node's segment starts at (node 0 has none: -1).
    """
    rng = np.random.default_rng(spec.seed)
    tilt = math.radians(spec.angle)
    r, seg_length = float(spec.root_radius), float(spec.root_length)
    total = 2 ** (int(spec.generations) + 1)
    xyz = np.zeros((total, 3))
    xyz[1, 2] = seg_length
    radius = np.full(total, r)
    parent = np.full(total, -1, dtype=np.int64)
    parent[1] = 0
    tips = np.array([1])
    d = np.array([[0.0, 0.0, 1.0]])
    for _ in range(int(spec.generations)):
        n = len(tips)
        e1, e2 = perpendicular_bases(d)
        turn = rng.uniform(0.0, 2.0 * math.pi, n)
        side = np.cos(turn)[:, None] * e1 + np.sin(turn)[:, None] * e2
        r, seg_length = r * MURRAY_RATIO, seg_length * spec.length_ratio
        directions = np.empty((n, 2, 3))
        for s, sign in enumerate((1.0, -1.0)):
            v = math.cos(tilt) * d + sign * math.sin(tilt) * side
            directions[:, s] = v / np.sqrt((v * v).sum(axis=1, keepdims=True))
        # A tip's two children are numbered one after the other: + side first.
        ids = 2 * tips[0] + np.arange(2 * n)
        xyz[ids] = (xyz[tips][:, None] + seg_length * directions).reshape(-1, 3)
        radius[ids] = r
        parent[ids] = np.repeat(tips, 2)
        tips, d = ids, directions.reshape(-1, 3)
    return xyz, radius, parent
