"""Compiled tests of a network vessel's segments (docs/method.md §2, vessel networks).

A segment is a round cone (the convex hull of two spheres), cut flat at an open end. In its
axial half-plane, with h the coordinate along the axis from end a and rho the distance from the
axis, the surface is sphere a's arc, the tangent line and sphere b's arc; the point's region
follows from k = cos θ h − sin θ rho (the exact distance of Quilez's "round cone"). Every
function takes any struct with the :class:`~planner.geometry.kernels.SegmentArrays` fields (a
``NetworkWorldArrays``); :mod:`planner.geometry.kernels` dispatches to them for networks and
trees. Lengths in a.
"""

from __future__ import annotations

import math

from numba import njit

from planner.geometry.bins import grid_bin


@njit(cache=True, inline="always")
def segment_bin(vessel, x, y, z):
    """Index of the segment bin holding (x, y, z), or -1 outside the segment grid."""
    return grid_bin(vessel.seg_bin_lo, vessel.seg_inv_bin, vessel.seg_bin_dims, x, y, z)


@njit(cache=True, inline="always")
def segment_coords(vessel, e, x, y, z):
    """(h, rho²) of a point in segment e's frame: h along the axis from end a (a), rho² the
    squared distance from the axis (a²). For an axis along +z from the origin these are z and
    x² + y², to the bit (the one-edge network is the straight vessel)."""
    px = x - vessel.seg_a[e, 0]
    py = y - vessel.seg_a[e, 1]
    pz = z - vessel.seg_a[e, 2]
    ux, uy, uz = vessel.seg_u[e, 0], vessel.seg_u[e, 1], vessel.seg_u[e, 2]
    h = px * ux + py * uy + pz * uz
    qx = px - h * ux
    qy = py - h * uy
    qz = pz - h * uz
    return h, qx * qx + qy * qy + qz * qz


@njit(cache=True, inline="always")
def segment_inside(vessel, e, x, y, z, clearance):
    """True when (x, y, z) lies in segment e (its round cone, cut at its open ends) at least
    ``clearance`` (a) from that segment's surface and end planes."""
    h, rho2 = segment_coords(vessel, e, x, y, z)
    length = vessel.seg_len[e]
    if vessel.seg_open_a[e] and h < clearance:
        return False
    if vessel.seg_open_b[e] and h > length - clearance:
        return False
    slope = vessel.seg_slope[e]
    if slope == 0.0:
        # A cylinder: the side region is 0 <= h <= length, and there the test is the straight
        # vessel's, operation for operation.
        if h < 0.0:
            limit = vessel.seg_ra[e] - clearance
            return limit >= 0.0 and rho2 + h * h <= limit * limit
        if h > length:
            limit = vessel.seg_rb[e] - clearance
            dh = h - length
            return limit >= 0.0 and rho2 + dh * dh <= limit * limit
        limit = vessel.seg_ra[e] - clearance
        if limit < 0.0:
            return False
        return rho2 <= limit * limit
    rho = math.sqrt(rho2)
    cos = vessel.seg_cos[e]
    k = cos * h - slope * rho
    if k < 0.0:
        limit = vessel.seg_ra[e] - clearance
        return limit >= 0.0 and rho2 + h * h <= limit * limit
    if k > cos * length:
        limit = vessel.seg_rb[e] - clearance
        dh = h - length
        return limit >= 0.0 and rho2 + dh * dh <= limit * limit
    return cos * rho + slope * h <= vessel.seg_ra[e] - clearance


@njit(cache=True, inline="always")
def cone_depth(vessel, e, h, rho2):
    """Signed depth inside segment e's uncut round cone of a point at (h, rho²) in its frame
    (:func:`segment_coords`), a: the exact distance to its surface, positive inside."""
    slope, cos = vessel.seg_slope[e], vessel.seg_cos[e]
    rho = math.sqrt(rho2)
    k = cos * h - slope * rho
    if k < 0.0:
        return vessel.seg_ra[e] - math.sqrt(rho2 + h * h)
    if k > cos * vessel.seg_len[e]:
        dh = h - vessel.seg_len[e]
        return vessel.seg_rb[e] - math.sqrt(rho2 + dh * dh)
    return vessel.seg_ra[e] - (cos * rho + slope * h)


@njit(cache=True, inline="always")
def segment_depth(vessel, e, x, y, z):
    """Signed depth of (x, y, z) in segment e, a: the distance to the segment's surface or to
    an open end's plane, whichever is nearer, positive inside (the exact distance inside; a
    lower bound on the distance outside). 1-Lipschitz."""
    h, rho2 = segment_coords(vessel, e, x, y, z)
    length = vessel.seg_len[e]
    depth = cone_depth(vessel, e, h, rho2)
    if vessel.seg_open_a[e]:
        depth = min(depth, h)
    if vessel.seg_open_b[e]:
        depth = min(depth, length - h)
    return depth


@njit(cache=True, inline="always")
def segment_section_radius(vessel, e, h):
    """Radius of segment e's (uncut) round cone in the section at h along its axis, a (0 past
    its end spheres)."""
    ra, rb, length = vessel.seg_ra[e], vessel.seg_rb[e], vessel.seg_len[e]
    slope, cos = vessel.seg_slope[e], vessel.seg_cos[e]
    if h < ra * slope:  # before sphere a's tangent circle
        return math.sqrt(max(ra * ra - h * h, 0.0))
    if h > length + rb * slope:
        dh = h - length
        return math.sqrt(max(rb * rb - dh * dh, 0.0))
    return (ra - slope * h) / cos


@njit(cache=True, inline="always")
def inside_network(vessel, x, y, z, clearance):
    """True when some segment of the point's bin holds (x, y, z) ``clearance`` deep.

    The clearance is taken per segment: at a junction's crease a point can be farther than
    ``clearance`` from the union's surface yet nearer than that to each segment's own surface;
    such points count as outside (conservative, within the crease's few tenths of an a).
    """
    b = segment_bin(vessel, x, y, z)
    if b < 0:
        return False
    start, items = vessel.seg_bin_start, vessel.seg_bin_items
    for q in range(start[b], start[b + 1]):
        if segment_inside(vessel, items[q], x, y, z, clearance):
            return True
    return False


@njit(cache=True)
def deepest_segment(vessel, x, y, z):
    """(e, depth): the segment in which (x, y, z) lies deepest and that depth (a); e = -1 when
    the point lies outside every segment (depth < 0, or -inf where no segment comes near)."""
    best_e = -1
    best = -math.inf
    b = segment_bin(vessel, x, y, z)
    if b < 0:
        return best_e, best
    start, items = vessel.seg_bin_start, vessel.seg_bin_items
    for q in range(start[b], start[b + 1]):
        e = items[q]
        d = segment_depth(vessel, e, x, y, z)
        if d > best:
            best, best_e = d, e
    if best < 0.0:
        return -1, best
    return best_e, best
