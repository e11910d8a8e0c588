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

#: Allowed ``generations`` (10 gives 2047 segments; the lattice limits the size anyway).
MAX_GENERATIONS = 10
#: Murray's law: a child's radius is its parent's over 2^(1/3).
MURRAY_RATIO = 2.0 ** (-1.0 / 3.0)


def perpendicular_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (e1, e2) with (e1, e2, d) right-handed and orthonormal; d unit (3,).

    e1 is built from the world axis least aligned with d, so the basis is the same on every
    machine (for d = +z: e1 = +x, e2 = +y).
    """
    helper = np.zeros(3)
    helper[int(np.argmin(np.abs(d)))] = 1.0
    e1 = helper - (helper @ d) * d
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    return e1, e2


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
    rng = np.random.default_rng(spec.seed)
    tilt = math.radians(spec.angle)
    radius, length = float(spec.root_radius), float(spec.root_length)
    nodes: list[tuple[float, ...]] = [(0.0, 0.0, 0.0, radius), (0.0, 0.0, length, radius)]
    edges: list[tuple] = [(0, 1, radius, radius)]
    # Each open tip: (node, unit direction of its segment, radius, length).
    tips = [(1, np.array([0.0, 0.0, 1.0]), radius, length)]
    for _ in range(int(spec.generations)):
        grown = []
        for node, d, r, seg_length in tips:
            e1, e2 = perpendicular_basis(d)
            turn = rng.uniform(0.0, 2.0 * math.pi)
            side = math.cos(turn) * e1 + math.sin(turn) * e2
            r_child, l_child = r * MURRAY_RATIO, seg_length * spec.length_ratio
            start = np.array(nodes[node][:3])
            for sign in (1.0, -1.0):
                direction = math.cos(tilt) * d + sign * math.sin(tilt) * side
                direction /= np.linalg.norm(direction)
                end = start + l_child * direction
                nodes.append((float(end[0]), float(end[1]), float(end[2]), r_child))
                edges.append((node, len(nodes) - 1, r_child, r_child))
                grown.append((len(nodes) - 1, direction, r_child, l_child))
        tips = grown
    return tuple(nodes), tuple(edges)
