"""Compiled kernels of the cells' own motion (:mod:`planner.sim.cell_motion`, whose docstring
states the model): the vorticity of the flow, the distance to the wall that the cells keep,
the periodic re-entry and the substep loop over all cells. Lengths in a, times in τ.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numba.extending import overload

from planner.geometry.kernels import (KIND_FREE, KIND_STRAIGHT, field_clearance, section,
                                      struct_family)
from planner.geometry.network_kernels import (cone_depth, deepest_segment, segment_bin,
                                              segment_coords)
from planner.sim.flow import FLOW_POISEUILLE, FlowParams, flow_at
from planner.sim.network_flow import segment_velocity

#: Step of the central differences that give the vorticity, a: the parabolic profiles make
#: them exact up to rounding, ~1e-16 |u| / step ≈ 1e-11 /τ for |u| ~ 100 a/τ.
VORTICITY_STEP = 1e-3

#: How a vessel's cells come back in (:class:`~planner.sim.cell_motion.CellMotion`): not at
#: all, through z = 0 / z = L, or through a network's open ends.
REENTRY_NONE = 0
REENTRY_Z = 1
REENTRY_ENDS = 2


def poiseuille_vorticity(max_speed, vessel, x, y, z):
    """ω = ∇ × u (1/τ) of the Poiseuille flow at one point, by central differences of step
    :data:`VORTICITY_STEP`: compiled code only, chosen per vessel family (a network's from the
    profile of the segment the point lies deepest in; zero in a mesh, which has none)."""
    raise TypeError("poiseuille_vorticity runs in compiled code")


@overload(poiseuille_vorticity)
def _poiseuille_vorticity_family(max_speed, vessel, x, y, z):
    family = struct_family(vessel)
    if family == "mesh":
        def mesh(max_speed, vessel, x, y, z):
            return 0.0, 0.0, 0.0
        return mesh
    if family == "network":
        def network(max_speed, vessel, x, y, z):
            e, _ = deepest_segment(vessel, x, y, z)
            if e < 0:
                return 0.0, 0.0, 0.0
            h = VORTICITY_STEP
            # Only the five partial derivatives the curl needs (∂u_a/∂x_a never enters).
            _, py, pz = segment_velocity(max_speed, vessel, e, x + h, y, z)
            _, my, mz = segment_velocity(max_speed, vessel, e, x - h, y, z)
            dvy_dx, dvz_dx = py - my, pz - mz
            px, _, pz = segment_velocity(max_speed, vessel, e, x, y + h, z)
            mx, _, mz = segment_velocity(max_speed, vessel, e, x, y - h, z)
            dvx_dy, dvz_dy = px - mx, pz - mz
            px, py, _ = segment_velocity(max_speed, vessel, e, x, y, z + h)
            mx, my, _ = segment_velocity(max_speed, vessel, e, x, y, z - h)
            dvx_dz, dvy_dz = px - mx, py - my
            k = 0.5 / h
            return k * (dvz_dy - dvy_dz), k * (dvx_dz - dvz_dx), k * (dvy_dx - dvx_dy)
        return network

    def axis(max_speed, vessel, x, y, z):
        if vessel.kind == KIND_STRAIGHT:
            # u = U (1 − (x² + y²)/R²) ẑ: ω = (∂u_z/∂y, −∂u_z/∂x, 0), in closed form (what the
            # differences give up to rounding, at a seventh of the cost: this runs for every
            # cell at every substep).
            k = 2.0 * max_speed / (vessel.radius * vessel.radius)
            if x * x + y * y >= vessel.radius * vessel.radius:
                return 0.0, 0.0, 0.0
            return -k * y, k * x, 0.0
        # flow_at of this flow is poiseuille_at(max_speed, ...), value for value.
        return central_curl(FlowParams(FLOW_POISEUILLE, 0.0, 0.0, 0.0, max_speed), vessel,
                            x, y, z)
    return axis


@njit(cache=True, inline="always")
def central_curl(flow, vessel, x, y, z):
    """∇ × u of ``flow`` (any flow struct :func:`~planner.sim.flow.flow_at` takes) at one
    point, 1/τ, by central differences of step :data:`VORTICITY_STEP`: only the six partial
    derivatives the curl needs."""
    h = VORTICITY_STEP
    _, py, pz = flow_at(flow, vessel, x + h, y, z)
    _, my, mz = flow_at(flow, vessel, x - h, y, z)
    dvy_dx, dvz_dx = py - my, pz - mz
    px, _, pz = flow_at(flow, vessel, x, y + h, z)
    mx, _, mz = flow_at(flow, vessel, x, y - h, z)
    dvx_dy, dvz_dy = px - mx, pz - mz
    px, py, _ = flow_at(flow, vessel, x, y, z + h)
    mx, my, _ = flow_at(flow, vessel, x, y, z - h)
    dvx_dz, dvy_dz = px - mx, py - my
    k = 0.5 / h
    return k * (dvz_dy - dvy_dz), k * (dvx_dz - dvz_dx), k * (dvy_dx - dvx_dy)


def flow_vorticity(flow, vessel, x, y, z):
    """ω = ∇ × u at one point, 1/τ: zero unless the flow is Poiseuille (uniform and none are
    curl-free); a sampled flow's (a volume's) by central differences of its grid. Compiled
    code only."""
    raise TypeError("flow_vorticity runs in compiled code")


@overload(flow_vorticity, inline="always")
def _flow_vorticity_struct(flow, vessel, x, y, z):
    if "grid_values" in getattr(flow, "fields", ()):
        def sampled(flow, vessel, x, y, z):
            return central_curl(flow, vessel, x, y, z)
        return sampled

    def params(flow, vessel, x, y, z):
        if flow.kind == FLOW_POISEUILLE:
            return poiseuille_vorticity(flow.max_speed, vessel, x, y, z)
        return 0.0, 0.0, 0.0
    return params


def wall_depth(vessel, x, y, z):
    """Distance of (x, y, z) from the vessel's wall, a, positive inside — the ends that cells
    cross do not count: straight and curved, ``R_c(z) − d`` in the z-slice; network, the
    deepest (uncut) round cone among the segments whose open end planes the point lies
    inside (−inf where none); mesh, the clearance field (its capped ends are wall); free
    space +inf. Compiled code only, chosen per vessel family."""
    raise TypeError("wall_depth runs in compiled code")


@overload(wall_depth)
def _wall_depth_family(vessel, x, y, z):
    family = struct_family(vessel)
    if family == "mesh":
        def mesh(vessel, x, y, z):
            return field_clearance(vessel, x, y, z)
        return mesh
    if family == "network":
        def network(vessel, x, y, z):
            best = -math.inf
            b = segment_bin(vessel, x, y, z)
            if b < 0:
                return best
            start, items = vessel.seg_bin_start, vessel.seg_bin_items
            for q in range(start[b], start[b + 1]):
                e = items[q]
                h, rho2 = segment_coords(vessel, e, x, y, z)
                length = vessel.seg_len[e]
                if (vessel.seg_open_a[e] and h < 0.0) or (vessel.seg_open_b[e] and h > length):
                    continue  # beyond this segment's open end: crossed, not inside
                best = max(best, cone_depth(vessel, e, h, rho2))
            return best
        return network

    def axis(vessel, x, y, z):
        if vessel.kind == KIND_FREE:
            return math.inf
        yc, radius = section(vessel, z)
        dy = y - yc
        return radius - math.sqrt(x * x + dy * dy)
    return axis


@njit(cache=True, inline="always")
def _wrap_z(vessel, x, y, z):
    """A centre past z = 0 or z = L of a straight or curved vessel, brought in at the other end
    with its z-slice offset from the axis scaled by the ratio of the section radii: (x, y, z)
    there and that ratio (entry / exit)."""
    length = vessel.length
    z_in = z
    while z_in > length:
        z_in -= length
    while z_in < 0.0:
        z_in += length
    if vessel.kind == KIND_STRAIGHT:  # one radius: the same offset, to the bit
        return x, y, z_in, 1.0
    yc_out, r_out = section(vessel, z)
    yc_in, r_in = section(vessel, z_in)
    ratio = r_in / r_out
    return x * ratio, yc_in + (y - yc_out) * ratio, z_in, ratio


@njit(cache=True, inline="always")
def _exit_end(ends_p, ends_n, ends_r, x, y, z, ox, oy, oz):
    """The open end whose disc the step (ox, oy, oz) → (x, y, z) went out through, or -1."""
    for k in range(ends_r.shape[0]):
        nx, ny, nz = ends_n[k, 0], ends_n[k, 1], ends_n[k, 2]
        rx, ry, rz = x - ends_p[k, 0], y - ends_p[k, 1], z - ends_p[k, 2]
        s = rx * nx + ry * ny + rz * nz
        if s >= 0.0:
            continue
        s_old = (ox - ends_p[k, 0]) * nx + (oy - ends_p[k, 1]) * ny + (oz - ends_p[k, 2]) * nz
        if s_old < 0.0:
            continue
        lateral2 = rx * rx + ry * ry + rz * rz - s * s
        if lateral2 <= ends_r[k] * ends_r[k]:
            return k
    return -1


@njit(cache=True, inline="always")
def _rotate(rot, k, x, y, z):
    return (rot[k, 0, 0] * x + rot[k, 0, 1] * y + rot[k, 0, 2] * z,
            rot[k, 1, 0] * x + rot[k, 1, 1] * y + rot[k, 1, 2] * z,
            rot[k, 2, 0] * x + rot[k, 2, 1] * y + rot[k, 2, 2] * z)


@njit(cache=True, inline="always")
def cell_substep(vessel, fp, advect, reentry, x, y, z, ax, ay, az, depth, need, noise, i, s,
                 xi_at, eta_at, dt, st, sr, ends_p, ends_n, ends_r, entry_p, entry_n,
                 entry_ratio, rot):
    """One substep of cell i at centre (x, y, z), axis (ax, ay, az), wall depth ``depth`` (a),
    keeping ``need`` (a) from the wall (see the module docstring); noise row ``noise[i, s]``.

    Returns the new centre, axis and depth, whether the centre moved (False: it waited; the
    axis still turned) and whether it came back in through an end.
    """
    ux = uy = uz = 0.0
    wx = wy = wz = 0.0
    if advect:
        ux, uy, uz = flow_at(fp, vessel, x, y, z)
        wx, wy, wz = flow_vorticity(fp, vessel, x, y, z)
    nx, ny, nz = x + ux * dt, y + uy * dt, z + uz * dt
    if st > 0.0:
        nx += st * noise[i, s, xi_at]
        ny += st * noise[i, s, xi_at + 1]
        nz += st * noise[i, s, xi_at + 2]
    # The axis: half the vorticity turns it, noise in the plane perpendicular to it.
    if sr > 0.0 or wx != 0.0 or wy != 0.0 or wz != 0.0:
        qx = ax + 0.5 * dt * (wy * az - wz * ay)
        qy = ay + 0.5 * dt * (wz * ax - wx * az)
        qz = az + 0.5 * dt * (wx * ay - wy * ax)
        if sr > 0.0:
            ex, ey, ez = noise[i, s, eta_at], noise[i, s, eta_at + 1], noise[i, s, eta_at + 2]
            dot = ex * ax + ey * ay + ez * az
            qx += sr * (ex - dot * ax)
            qy += sr * (ey - dot * ay)
            qz += sr * (ez - dot * az)
        inv = 1.0 / math.sqrt(qx * qx + qy * qy + qz * qz)
        ax, ay, az = qx * inv, qy * inv, qz * inv
    # The centre: through an end, or along the lumen, or it waits.
    wrapped = False
    turn = -1
    ratio = 1.0
    if reentry == REENTRY_Z and (nz < 0.0 or nz > vessel.length):
        nx, ny, nz, ratio = _wrap_z(vessel, nx, ny, nz)
        wrapped = True
    new_depth = wall_depth(vessel, nx, ny, nz)
    ok = new_depth >= need or new_depth >= depth
    if not ok and reentry == REENTRY_ENDS and new_depth < 0.0:
        turn = _exit_end(ends_p, ends_n, ends_r, nx, ny, nz, x, y, z)
        if turn >= 0:
            nk = ends_n[turn]
            s_in = -((nx - ends_p[turn, 0]) * nk[0] + (ny - ends_p[turn, 1]) * nk[1]
                     + (nz - ends_p[turn, 2]) * nk[2])  # depth past the plane, > 0
            lx = nx - ends_p[turn, 0] + s_in * nk[0]
            ly = ny - ends_p[turn, 1] + s_in * nk[1]
            lz = nz - ends_p[turn, 2] + s_in * nk[2]
            lx, ly, lz = _rotate(rot, turn, lx, ly, lz)
            ratio = entry_ratio[turn]
            nx = entry_p[turn, 0] + ratio * lx + s_in * entry_n[turn, 0]
            ny = entry_p[turn, 1] + ratio * ly + s_in * entry_n[turn, 1]
            nz = entry_p[turn, 2] + ratio * lz + s_in * entry_n[turn, 2]
            new_depth = wall_depth(vessel, nx, ny, nz)
            wrapped = True
    if wrapped:
        # The offset was scaled by the ratio of the radii, and so, nearly, the depth: hold
        # the image to the wall rule scaled alike, so that a cell bound for a narrower end is
        # not stopped there for good.
        ok = new_depth >= 0.0 and new_depth >= min(need, depth) * min(ratio, 1.0)
    if not ok:
        return x, y, z, ax, ay, az, depth, False, False
    if wrapped and turn >= 0:
        ax, ay, az = _rotate(rot, turn, ax, ay, az)
    return nx, ny, nz, ax, ay, az, new_depth, True, wrapped


@njit(cache=True, parallel=True)
def advance_cells(vessel, fp, advect, reentry, centers, axes, clearance, n_sub, noise, xi_at,
                   eta_at, dt, st, sr, ends_p, ends_n, ends_r, entry_p, entry_n, entry_ratio,
                   rot, waits, reentries):
    """``n_sub`` substeps of every cell, in place (see the module docstring).

    noise (M, n_sub, W) holds the standard normals, ξ at columns ``xi_at`` … + 3 (read only
    when st > 0) and η at ``eta_at`` … + 3 (read only when sr > 0). Cells are independent and
    their noise is drawn beforehand, so any split over threads gives the same result.
    """
    for i in prange(centers.shape[0]):
        x, y, z = centers[i, 0], centers[i, 1], centers[i, 2]
        ax, ay, az = axes[i, 0], axes[i, 1], axes[i, 2]
        depth = wall_depth(vessel, x, y, z)
        need = clearance[i]
        stayed = 0
        came_in = 0
        for s in range(n_sub):
            x, y, z, ax, ay, az, depth, moved, wrapped = cell_substep(
                vessel, fp, advect, reentry, x, y, z, ax, ay, az, depth, need, noise, i, s,
                xi_at, eta_at, dt, st, sr, ends_p, ends_n, ends_r, entry_p, entry_n,
                entry_ratio, rot)
            stayed += not moved
            came_in += wrapped
        centers[i, 0], centers[i, 1], centers[i, 2] = x, y, z
        axes[i, 0], axes[i, 1], axes[i, 2] = ax, ay, az
        reentries[i] = came_in
        waits[i] = stayed


@njit(cache=True)
def vorticity_points(fp, vessel, points):
    """:func:`flow_vorticity` at many points, (P, 3) -> (P, 3), 1/τ."""
    out = np.empty_like(points)
    for p in range(points.shape[0]):
        out[p, 0], out[p, 1], out[p, 2] = flow_vorticity(fp, vessel, points[p, 0], points[p, 1],
                                                         points[p, 2])
    return out


@njit(cache=True)
def wall_depth_points_kernel(vessel, points):
    """:func:`wall_depth` at many points, (P, 3) -> (P,), a."""
    out = np.empty(points.shape[0])
    for p in range(points.shape[0]):
        out[p] = wall_depth(vessel, points[p, 0], points[p, 1], points[p, 2])
    return out
