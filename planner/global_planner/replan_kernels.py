"""Compiled kernels of the re-planner among moving cells (:mod:`.replanning`).

Two jobs, both on the vessel-alone lattice (a fixed node set; its block-sparse ids of
:class:`~planner.global_planner.sparse_grid.BlockGrid`); the full search is
:func:`~planner.global_planner.grid_dijkstra.grid_dijkstra` itself, on ids where the blocked
nodes read as none (:mod:`.replanning`).

* **cover counts** — ``cover[v]`` = number of inflated cells (robot-centre collision shape,
  docs/method.md §2) holding node v. :func:`move_cells` takes a moved cell off the nodes its old
  pose covered and puts it on those of its new pose, testing only the nodes of the cell's
  inflated bounding sphere that lie in its slab ``|h| < h_max``; the test is
  :func:`planner.geometry.kernels.rbc_hit`, that of ``kernels.in_cells`` with
  ``inflate=True``, at the grid point coordinates ``lo + h i`` of the lattice build, so
  ``cover > 0`` is exactly the infeasibility of the nodes in ``World.build(vessel, cells)``.
* **windowed search** — :func:`window_search`, A* from the robot's node over the unblocked
  nodes inside a ball about the robot, toward a virtual goal reached from every *exit* (a
  window node in the ball's outer shell, or the target) at the cost ``F(exit)`` of a distance
  field to the target (see :mod:`.replanning` for why the heuristic is consistent).

Lengths in a.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.geometry.kernels import rbc_hit
from planner.geometry.rbc import (HALF_THICKNESS_PER_SCALE, RADIUS_PER_SCALE, ROBOT_CLEARANCE,
                                  THICKNESS_SLOPE)
from planner.global_planner.grid_dijkstra import ARITY, NO_PREDECESSOR, SETTLED, UNSEEN
from planner.global_planner.shortest_path import walk_predecessors
from planner.global_planner.sparse_grid import BLOCK_MASK, BLOCK_SHIFT, PADDED


@njit(cache=True, inline="always")
def node_in_grid(slot_of, ids_flat, i, j, k):
    """Node id at grid index (i, j, k), which must lie in the grid; -1 where no node.

    ``sparse_grid.node_at`` with the flat padded ids and no bounds test: numba indexes the
    4-D ids array an order of magnitude slower (measured 40 ns against 3 ns a lookup over the
    points of the Fig. 4I cells' bounding spheres)."""
    s = slot_of[i >> BLOCK_SHIFT, j >> BLOCK_SHIFT, k >> BLOCK_SHIFT]
    if s < 0:
        return -1
    return ids_flat[((s * PADDED + (i & BLOCK_MASK) + 1) * PADDED + (j & BLOCK_MASK) + 1)
                    * PADDED + (k & BLOCK_MASK) + 1]


@njit(cache=True)
def point_covered(x, y, z, centers, axes, scales, bound_r2):
    """Whether a robot centre at (x, y, z) collides with any of the cells (M of them: centres
    and unit axes (M, 3), scales and squared inflated bounding radii (M,)), a."""
    for c in range(scales.shape[0]):
        if rbc_hit(x - centers[c, 0], y - centers[c, 1], z - centers[c, 2], axes[c, 0],
                   axes[c, 1], axes[c, 2], scales[c], bound_r2[c], True):
            return True
    return False


#: Slack of the index ranges, in grid steps: far above the rounding error of a range's end
#: (~1e-11 steps), so no covered point is ever left out; the exact test rejects the extras.
RANGE_SLACK = 1e-7
#: Slack added to the slab half-width, a (the slab is solved for a column in other
#: arithmetic than the test's ``h``).
SLAB_SLACK = 1e-6


@njit(cache=True)
def _stamp(shape, slot_of, ids, lo, spacing, c, n, s, br2, sign, cover, mark, flips, nflip):
    """Add ``sign`` (±1) to the cover count of every node the cell (centre ``c`` (3,), unit
    axis ``n`` (3,), scale ``s``, squared bounding radius ``br2``) covers; a node whose count
    leaves or reaches 0 is listed once in ``flips`` (``mark`` remembers it). Returns the new
    length of the list and the nodes tested.

    Visits, column by column along z (consecutive node ids: the counts are written in cache
    order), the grid points of the bounding sphere inside the slab ``|h| < h_max`` of the
    cheap reject of the shape test: ~45 % of the sphere's points for the Fig. 4I cells.
    """
    reach = math.sqrt(br2)
    r_max = RADIUS_PER_SCALE * s + ROBOT_CLEARANCE
    h_max = (HALF_THICKNESS_PER_SCALE * s + THICKNESS_SLOPE * r_max + ROBOT_CLEARANCE
             + SLAB_SLACK)
    cx, cy, cz = c[0], c[1], c[2]
    ax, ay, az = n[0], n[1], n[2]
    tested = 0
    i0 = max(int(math.ceil((cx - reach - lo[0]) / spacing - RANGE_SLACK)), 0)
    i1 = min(int(math.floor((cx + reach - lo[0]) / spacing + RANGE_SLACK)), shape[0] - 1)
    j0 = max(int(math.ceil((cy - reach - lo[1]) / spacing - RANGE_SLACK)), 0)
    j1 = min(int(math.floor((cy + reach - lo[1]) / spacing + RANGE_SLACK)), shape[1] - 1)
    for i in range(i0, i1 + 1):
        x = lo[0] + spacing * i
        rx = x - cx
        for j in range(j0, j1 + 1):
            y = lo[1] + spacing * j
            ry = y - cy
            rem = br2 - (rx * rx + ry * ry)
            if rem < 0.0:
                continue  # the test's d2 >= rx² + ry² > br2 at every point of the column
            dz = math.sqrt(rem)
            # The slab along the column: |off + rz n_z| < h_max.
            off = rx * ax + ry * ay
            if az != 0.0:
                t1 = (-h_max - off) / az
                t2 = (h_max - off) / az
                lo_r = max(-dz, min(t1, t2))
                hi_r = min(dz, max(t1, t2))
                if lo_r > hi_r:
                    continue
            elif abs(off) >= h_max:
                continue
            else:
                lo_r = -dz
                hi_r = dz
            k0 = max(int(math.ceil((cz + lo_r - lo[2]) / spacing - RANGE_SLACK)), 0)
            k1 = min(int(math.floor((cz + hi_r - lo[2]) / spacing + RANGE_SLACK)),
                     shape[2] - 1)
            for k in range(k0, k1 + 1):
                node = node_in_grid(slot_of, ids, i, j, k)
                if node < 0:
                    continue
                tested += 1
                if rbc_hit(rx, ry, lo[2] + spacing * k - cz, ax, ay, az, s, br2, True):
                    before = cover[node]
                    cover[node] = before + sign
                    if (before == 0 or before + sign == 0) and mark[node] == 0:
                        mark[node] = 1
                        flips[nflip] = node
                        nflip += 1
    return nflip, tested


@njit(cache=True)
def move_cells(shape, slot_of, ids, lo, spacing, which, old_centers, old_axes, new_centers,
               new_axes, scales, bound_r2, remove, add, cover, blocked, mark, flips, changed):
    """Move the cells ``which`` from their old poses to their new ones in the cover counts.

    Parameters
    ----------
    shape : ndarray of int64, shape (3,)
    slot_of, ids
        The lattice's :class:`~planner.global_planner.sparse_grid.BlockGrid` block table and
        padded ids, flattened (``ids.reshape(-1)``).
    lo : ndarray, shape (3,)
        Grid origin, a.
    spacing : float
        h, a.
    which : ndarray of int64, shape (K,)
        Cells to move.
    old_centers, old_axes, new_centers, new_axes : ndarray, shape (M, 3)
        Poses before and after, a and unit vectors.
    scales, bound_r2 : ndarray, shape (M,)
        Scales s, a, and squared inflated bounding radii, a².
    remove, add : bool
        Take the old poses off / put the new ones on (both for a move).
    cover : ndarray of int32, shape (N,)
        Cover counts, updated.
    blocked : ndarray of bool, shape (N,)
        ``cover > 0``, updated.
    mark : ndarray of uint8, shape (N,)
        Scratch, all 0 on entry and on return.
    flips, changed : ndarray of int64, shape (N,)
        Scratch; ``changed[:count]`` are the nodes whose blocked state changed.

    Returns
    -------
    count : int
        Nodes whose blocked state changed.
    tested : int
        Grid points tested.
    """
    nflip = 0
    tested = 0
    for q in range(which.shape[0]):
        c = which[q]
        if remove:
            nflip, t = _stamp(shape, slot_of, ids, lo, spacing, old_centers[c], old_axes[c],
                              scales[c], bound_r2[c], -1, cover, mark, flips, nflip)
            tested += t
        if add:
            nflip, t = _stamp(shape, slot_of, ids, lo, spacing, new_centers[c], new_axes[c],
                              scales[c], bound_r2[c], 1, cover, mark, flips, nflip)
            tested += t
    count = 0
    for q in range(nflip):
        v = flips[q]
        mark[v] = 0
        now = cover[v] > 0
        if now != blocked[v]:
            blocked[v] = now
            changed[count] = v
            count += 1
    return count, tested


@njit(cache=True)
def shell_offset(shape, slot_of, ids, lo, spacing, centre, inner, outer, blocked, field,
                 lower):
    """``min (field - lower)`` over the unblocked nodes with a finite ``field`` whose squared
    distance from ``centre`` lies in (``inner²``, ``outer²``] (the window's exits), inf when
    none; and the number of such nodes. Only the shell's grid points are visited: per column
    of the ball, the one or two runs of k between the inner and the outer sphere."""
    best = np.inf
    count = 0
    o2 = outer * outer
    i2 = inner * inner
    i0 = max(int(math.floor((centre[0] - outer - lo[0]) / spacing)) - 1, 0)
    i1 = min(int(math.ceil((centre[0] + outer - lo[0]) / spacing)) + 1, shape[0] - 1)
    j0 = max(int(math.floor((centre[1] - outer - lo[1]) / spacing)) - 1, 0)
    j1 = min(int(math.ceil((centre[1] + outer - lo[1]) / spacing)) + 1, shape[1] - 1)
    for i in range(i0, i1 + 1):
        rx = lo[0] + spacing * i - centre[0]
        for j in range(j0, j1 + 1):
            ry = lo[1] + spacing * j - centre[1]
            rxy = rx * rx + ry * ry
            if o2 - rxy < 0.0:
                continue
            dz_o = math.sqrt(o2 - rxy)
            dz_i = math.sqrt(i2 - rxy) if rxy < i2 else 0.0
            lo_a = max(int(math.floor((centre[2] - dz_o - lo[2]) / spacing)) - 1, 0)
            hi_b = min(int(math.ceil((centre[2] + dz_o - lo[2]) / spacing)) + 1, shape[2] - 1)
            # The inner ball's run of k, shrunk by one point: no shell point lies in it.
            hi_a = int(math.ceil((centre[2] - dz_i - lo[2]) / spacing)) + 1
            lo_b = int(math.floor((centre[2] + dz_i - lo[2]) / spacing)) - 1
            if rxy >= i2 or lo_b <= hi_a:
                hi_a = hi_b
                lo_b = hi_b + 1
            for part in range(2):
                k0 = lo_a if part == 0 else max(lo_b, lo_a)
                k1 = min(hi_a, hi_b) if part == 0 else hi_b
                for k in range(k0, k1 + 1):
                    rz = lo[2] + spacing * k - centre[2]
                    d2 = rx * rx + ry * ry + rz * rz  # as window_search computes it
                    if d2 <= i2 or d2 > o2:
                        continue
                    v = node_in_grid(slot_of, ids, i, j, k)
                    if v < 0 or blocked[v]:
                        continue
                    f = field[v]
                    if f < np.inf:
                        count += 1
                        gap = f - lower[v]
                        if gap < best:
                            best = gap
    return best, count


@njit(cache=True)
def window_search(cells, ids_flat, jumps, lengths, blocked, positions, centre, outer, inner,
                  source, target, field, lower, offset, g, pred, hpos, hkey, hg, hid, touched):
    """A* over the unblocked nodes within ``outer`` of ``centre``, toward a virtual goal.

    The goal is reached from every *exit* — a window node farther than ``inner`` from the
    centre with a finite ``field``, or the ``target`` node — at cost ``field[exit]``
    (``field[target]`` = 0). The heuristic ``lower + offset`` must be consistent: ``lower`` a
    shortest-distance field to the target on a supergraph of the same edge lengths, and
    ``lower[b] + offset <= field[b]`` at every exit b (:func:`shell_offset`). Then the best
    exit's ``g + field`` is the least over all exits of (shortest in-window distance from the
    source + field), exactly.

    Parameters
    ----------
    cells, ids_flat, jumps, lengths
        As :func:`planner.global_planner.grid_dijkstra.grid_dijkstra`.
    blocked : ndarray of bool, shape (N,)
    positions : ndarray, shape (N, 3)
        Node positions, a.
    centre : ndarray, shape (3,)
        Centre of the window, a (the source node's position).
    outer, inner : float
        Window radius and the inner radius of its exit shell, a.
    source, target : int
        Robot's node (unblocked) and target node.
    field, lower : ndarray, shape (N,)
        Terminal cost-to-go (inf where none) and the lower bound, a.
    offset : float
        Added to ``lower``, a.
    g, pred, hpos, hkey, hg, hid, touched
        Scratch of N entries: ``g`` all inf, ``pred`` all ``NO_PREDECESSOR``, ``hpos`` all
        ``UNSEEN`` on entry — and again on return (only the touched entries are reset).

    Returns
    -------
    path : ndarray of int64, shape (K,)
        Nodes from the source to the best exit (empty when no exit is reached).
    cost : float
        ``g(exit) + field[exit]``, a (inf when none).
    expanded : int
        Nodes settled.
    reached : int
        Nodes touched (pushed at least once).
    """
    o2 = outer * outer
    i2 = inner * inner
    n_off = jumps.shape[0]
    best = np.inf
    best_node = -1
    g[source] = 0.0
    hkey[0] = lower[source] + offset
    hg[0] = 0.0
    hid[0] = source
    hpos[source] = 0
    touched[0] = source
    ntouched = 1
    size = 1
    expanded = 0
    while size > 0:
        if hkey[0] >= best:
            break  # the virtual goal (key = best) leaves the queue first: it is settled
        v = hid[0]
        size -= 1
        if size > 0:
            _sift_down_ag(hkey, hg, hid, hpos, size, 0, hkey[size], hg[size], hid[size])
        hpos[v] = SETTLED
        expanded += 1
        base = g[v]
        # Exits: the goal edge of weight field[v].
        if v == target:
            if base < best:
                best = base
                best_node = v
        else:
            px = positions[v, 0] - centre[0]
            py = positions[v, 1] - centre[1]
            pz = positions[v, 2] - centre[2]
            if px * px + py * py + pz * pz > i2:
                f = field[v]
                if base + f < best:
                    best = base + f
                    best_node = v
        here = cells[v]
        for o in range(n_off):
            u = ids_flat[here + jumps[o]]
            if u < 0 or blocked[u] or hpos[u] == SETTLED:
                continue
            nv = base + lengths[o]
            if nv >= g[u]:
                continue
            qx = positions[u, 0] - centre[0]
            qy = positions[u, 1] - centre[1]
            qz = positions[u, 2] - centre[2]
            if qx * qx + qy * qy + qz * qz > o2:
                continue
            if hpos[u] == UNSEEN:
                touched[ntouched] = u
                ntouched += 1
                g[u] = nv
                pred[u] = v
                size += 1
                _sift_up_ag(hkey, hg, hid, hpos, size - 1, nv + lower[u] + offset, nv, u)
            else:
                g[u] = nv
                pred[u] = v
                _sift_up_ag(hkey, hg, hid, hpos, hpos[u], nv + lower[u] + offset, nv, u)
    if best_node >= 0:
        path = walk_predecessors(pred, best_node)[::-1].copy()
    else:
        path = np.empty(0, dtype=np.int64)
    for q in range(ntouched):
        u = touched[q]
        g[u] = np.inf
        pred[u] = NO_PREDECESSOR
        hpos[u] = UNSEEN
    return path, best, expanded, ntouched


@njit(cache=True, inline="always")
def _ahead(key_a, g_a, id_a, key_b, g_b, id_b):
    """A* order: smaller f first; at equal f the deeper node (larger g) first, which runs
    along one of a lattice's many equal-length paths instead of widening over all of them;
    then the larger id."""
    return key_a < key_b or (key_a == key_b and (g_a > g_b or (g_a == g_b and id_a > id_b)))


@njit(cache=True, inline="always")
def _place_ag(hkey, hg, hid, pos, at, key, gv, node):
    """Write the entry (``key``, ``gv``, ``node``) at heap slot ``at``."""
    hkey[at] = key
    hg[at] = gv
    hid[at] = node
    pos[node] = at


@njit(cache=True, inline="always")
def _sift_up_ag(hkey, hg, hid, pos, at, key, gv, node):
    """grid_dijkstra's ``sift_up`` for the A* heap: entries (f, g, node) in :func:`_ahead`
    order."""
    while at > 0:
        up = (at - 1) // ARITY
        if not _ahead(key, gv, node, hkey[up], hg[up], hid[up]):
            break
        _place_ag(hkey, hg, hid, pos, at, hkey[up], hg[up], hid[up])
        at = up
    _place_ag(hkey, hg, hid, pos, at, key, gv, node)


@njit(cache=True, inline="always")
def _sift_down_ag(hkey, hg, hid, pos, size, at, key, gv, node):
    """grid_dijkstra's ``sift_down`` for the A* heap."""
    while True:
        first = ARITY * at + 1
        if first >= size:
            break
        best = first
        for c in range(first + 1, min(first + ARITY, size)):
            if _ahead(hkey[c], hg[c], hid[c], hkey[best], hg[best], hid[best]):
                best = c
        if not _ahead(hkey[best], hg[best], hid[best], key, gv, node):
            break
        _place_ag(hkey, hg, hid, pos, at, hkey[best], hg[best], hid[best])
        at = best
    _place_ag(hkey, hg, hid, pos, at, key, gv, node)
