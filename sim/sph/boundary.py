"""Particle-solid constraints: the fluid spheres may not penetrate the domain walls, the terrain,
the structures or the bodies; every correction is logged as an impulse on the surface it hit.

Walls are analytic planes. Meshes are triangle soups in their own frames with a bucket grid
(sim/geometry.py) and closest-feature queries (Ericson 2004, Real-Time Collision Detection,
sec. 5.1.5) signed by angle-weighted pseudo-normals (Baerentzen & Aanaes 2005), so that a
particle that has crossed the surface is pushed back out along the right side.
"""

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from tsim.sim.faces import WallFace
from tsim.sim.sph.grid import wrapped

# Contacts of one particle in one step are accumulated in a few slots keyed by (surface, face);
# a particle touching more distinct faces than this in one step adds the rest to its last slot
# (the impulse is kept, only its face attribution is shared).
MAX_SLOTS = 3

# Two faces whose closest points lie as far from a point within this (relative, of the squared
# distance) share the point's closest feature, an edge or a corner: the query then gives the point
# to the face it stands more in front of (_closer). 1e-9 is far above the distances' round-off
# (1e-13 of a distance of a spacing) and far below any real difference between two faces.
FACE_TIE = 1e-9

# Regions of a triangle returned by the closest-point query.
FACE, VERT_A, VERT_B, VERT_C, EDGE_AB, EDGE_BC, EDGE_CA = range(7)


N_WALL_FACES = len(WallFace)


@njit(cache=True, inline="always")
def _face_axis(face: int) -> int:
    """The axis a wall face is normal to: x for 0, 1; y for 2, 3; z for the floor."""
    return 2 if face == WallFace.FLOOR else face // 2


@njit(cache=True, inline="always")
def _is_lower(face: int) -> bool:
    """Whether a wall face bounds the domain from below on its axis (x-, y-, floor)."""
    return face == WallFace.FLOOR or face % 2 == 0


class Walls(NamedTuple):
    """Domain walls: planes of the box [lo, hi] on the sides and floor, the top open."""

    lo: np.ndarray  # (3,) float64, m
    hi: np.ndarray  # (3,) float64, m
    surface: int  # surface-table id of "walls", -1 when there are none
    closed: np.ndarray  # (5,) bool, per face 0 x-, 1 x+, 2 y-, 3 y+, 4 floor: a wall
    # how far in front of the wall the fluid's SPH volume ends, m: the particles stop at r from a
    # wall (the constraint), their volumes reach half a pitch (< r) beyond their centres
    gap: float = 0.0
    table: np.ndarray = np.zeros((2, 4))  # wall_table(h): the kernel's half-space integrals
    # (3,) the period along each periodic axis (x, y; their faces are no walls), 0 along the
    # others, m: the mesh solids test a particle where it is in the box (project_solids)
    period: np.ndarray = np.zeros(3)


class MeshSolids(NamedTuple):
    """All mesh solids concatenated for the hot loop (S solids, F faces in all)."""

    tri: np.ndarray  # (F,3,3) float64 triangle corners in the solid's own frame, m
    fnormal: np.ndarray  # (F,3) outward unit face normals
    enormal: np.ndarray  # (F,3,3) edge pseudo-normals (ab, bc, ca)
    vnormal: np.ndarray  # (F,3,3) vertex pseudo-normals (a, b, c)
    face_base: np.ndarray  # (S+1,) int64 offset of each solid's faces
    grid_origin: np.ndarray  # (S,3) bucket-grid lower corner, local frame
    grid_cell: np.ndarray  # (S,) bucket cell edge
    grid_dims: np.ndarray  # (S,3) int64
    cell_base: np.ndarray  # (S+1,) int64 offset of each solid's cells in cell_start
    cell_start: np.ndarray  # (sum ncells + S,) int64 CSR into cell_tris (global)
    cell_tris: np.ndarray  # (M,) int64 global face ids
    surface: np.ndarray  # (S,) int32 surface-table id of each solid
    einner: np.ndarray  # (F,3) bool: edge k of face f inside a plane of coplanar faces
    esmooth: np.ndarray  # (F,3) bool: edge k of face f joins a face turned by little (geometry.smooth_edges)
    fsphere: np.ndarray  # (F,4) a sphere around each face: centre (own frame), radius, m


class Poses(NamedTuple):
    """Where each mesh solid is now: x_world = R @ x_local + t."""

    rot: np.ndarray  # (S,3,3) float64
    pos: np.ndarray  # (S,3) float64
    aabb: np.ndarray  # (S,2,3) world bounds inflated by the contact distance


class ContactSlots(NamedTuple):
    """Per-particle contact accumulators of the current step."""

    count: np.ndarray  # (N,) int32
    key: np.ndarray  # (N,MAX_SLOTS,2) int32: surface id, face id
    impulse: np.ndarray  # (N,MAX_SLOTS,3) float64, N s, exerted ON the surface
    point: np.ndarray  # (N,MAX_SLOTS,3) float64, contact point on the surface, world
    normal: np.ndarray  # (N,MAX_SLOTS,3) float64, outward surface normal, world


def empty_slots(n: int) -> ContactSlots:
    return ContactSlots(
        count=np.zeros(n, dtype=np.int32),
        key=np.zeros((n, MAX_SLOTS, 2), dtype=np.int32),
        impulse=np.zeros((n, MAX_SLOTS, 3)),
        point=np.zeros((n, MAX_SLOTS, 3)),
        normal=np.zeros((n, MAX_SLOTS, 3)),
    )


@njit(cache=True, inline="always")
def _add_slot(count, key, imp, pt, nrm, i, surf, face, j, q, n) -> None:
    """Add impulse j at point q with normal n to particle i's slot for (surf, face)."""
    c = count[i]
    s = -1
    for k in range(c):
        if key[i, k, 0] == surf and key[i, k, 1] == face:
            s = k
            break
    if s < 0:
        if c < MAX_SLOTS:
            s = c
            count[i] = c + 1
            key[i, s, 0] = surf
            key[i, s, 1] = face
            imp[i, s, 0] = 0.0
            imp[i, s, 1] = 0.0
            imp[i, s, 2] = 0.0
        else:
            s = MAX_SLOTS - 1
    for d in range(3):
        imp[i, s, d] += j[d]
        pt[i, s, d] = q[d]
        nrm[i, s, d] = n[d]


@njit(cache=True, inline="always")
def closest_point_face(px, py, pz, tri, f):
    """Closest point of face f of tri (F,3,3) to p and the feature region it lies on (Ericson
    5.1.5). The corners are read in place: a view tri[f] made in a loop costs its reference
    count every time (1.6 times the solids' kernel, measured)."""
    ax, ay, az = tri[f, 0, 0], tri[f, 0, 1], tri[f, 0, 2]
    abx, aby, abz = tri[f, 1, 0] - ax, tri[f, 1, 1] - ay, tri[f, 1, 2] - az
    acx, acy, acz = tri[f, 2, 0] - ax, tri[f, 2, 1] - ay, tri[f, 2, 2] - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, VERT_A
    bpx, bpy, bpz = px - tri[f, 1, 0], py - tri[f, 1, 1], pz - tri[f, 1, 2]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return tri[f, 1, 0], tri[f, 1, 1], tri[f, 1, 2], VERT_B
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        w = d1 / (d1 - d3)
        return ax + w * abx, ay + w * aby, az + w * abz, EDGE_AB
    cpx, cpy, cpz = px - tri[f, 2, 0], py - tri[f, 2, 1], pz - tri[f, 2, 2]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return tri[f, 2, 0], tri[f, 2, 1], tri[f, 2, 2], VERT_C
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz, EDGE_CA
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        bx, by, bz = tri[f, 1, 0], tri[f, 1, 1], tri[f, 1, 2]
        cx, cy, cz = tri[f, 2, 0], tri[f, 2, 1], tri[f, 2, 2]
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz), EDGE_BC
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return (ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w, FACE)


@njit(cache=True, inline="always")
def _closer(d2, best, dx, dy, dz, bx, by, bz, fnormal, f, bf) -> bool:
    """Whether face f, whose closest point lies d2 (squared) from the point and d = (dx, dy, dz)
    from it, is to replace the best face bf so far (best, b: the same of bf). A face nearer by more
    than round-off (FACE_TIE, relative) replaces it. Where the two are as near (the point's closest
    point is their shared edge or corner), the face the point stands more in front of, d . n_f,
    takes it: so that a contact at a structure's edge goes to the face on its side of the edge's
    bisector, not to the face listed first (which took both edges of a box's face from the face
    opposite it: 1.023 and 0.949 of hydrostatic on a still column's x faces)."""
    if d2 < best * (1.0 - FACE_TIE):
        return True
    if bf < 0 or d2 > best * (1.0 + FACE_TIE):
        return False
    front = dx * fnormal[f, 0] + dy * fnormal[f, 1] + dz * fnormal[f, 2]
    front_best = bx * fnormal[bf, 0] + by * fnormal[bf, 1] + bz * fnormal[bf, 2]
    return front > front_best


@njit(cache=True, inline="always")
def _pseudo_normal(fnormal, enormal, vnormal, f: int, region: int):
    if region == FACE:
        return fnormal[f, 0], fnormal[f, 1], fnormal[f, 2]
    if region == VERT_A or region == VERT_B or region == VERT_C:
        k = region - VERT_A
        return vnormal[f, k, 0], vnormal[f, k, 1], vnormal[f, k, 2]
    k = region - EDGE_AB
    return enormal[f, k, 0], enormal[f, k, 1], enormal[f, k, 2]


@njit(cache=True)
def mesh_query(ms: MeshSolids, s: int, px: float, py: float, pz: float):
    """Closest surface point of solid s to the local point p, among faces within the bucket margin.

    Returns (found, qx, qy, qz, nx, ny, nz, dist, face, outside): the pseudo-normal n of the
    closest feature, and whether p lies on the outer side of it.
    """
    # the mesh table's arrays one by one (numba's parallel backend copies arrays in tuples)
    # fmt: off
    return _mesh_query(
        ms.tri, ms.fnormal, ms.enormal, ms.vnormal, ms.grid_origin, ms.grid_cell, ms.grid_dims,
        ms.cell_base, ms.cell_start, ms.cell_tris, s, px, py, pz
    )
    # fmt: on


@njit(cache=True, inline="always")
def _mesh_query(
    tri,
    fnormal,
    enormal,
    vnormal,
    grid_origin,
    grid_cell,
    grid_dims,
    cell_base,
    cell_start,
    cell_tris,
    s,
    px,
    py,
    pz,
):
    # (the rows read in place, not as views: see closest_point_face)
    cell = grid_cell[s]
    ix = int(np.floor((px - grid_origin[s, 0]) / cell))
    iy = int(np.floor((py - grid_origin[s, 1]) / cell))
    iz = int(np.floor((pz - grid_origin[s, 2]) / cell))
    gx, gy = grid_dims[s, 0], grid_dims[s, 1]
    if ix < 0 or iy < 0 or iz < 0 or ix >= gx or iy >= gy or iz >= grid_dims[s, 2]:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1, True
    c = cell_base[s] + ix + gx * (iy + gy * iz)
    best = np.inf
    bf = -1
    br = 0
    bqx = 0.0
    bqy = 0.0
    bqz = 0.0
    for k in range(cell_start[c], cell_start[c + 1]):
        f = cell_tris[k]
        qx, qy, qz, region = closest_point_face(px, py, pz, tri, f)
        d2 = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
        if _closer(d2, best, px - qx, py - qy, pz - qz, px - bqx, py - bqy, pz - bqz, fnormal, f, bf):
            best = d2
            bf = f
            br = region
            bqx, bqy, bqz = qx, qy, qz
    if bf < 0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1, True
    nx, ny, nz = _pseudo_normal(fnormal, enormal, vnormal, bf, br)
    outside = (px - bqx) * nx + (py - bqy) * ny + (pz - bqz) * nz >= 0.0
    return True, bqx, bqy, bqz, nx, ny, nz, np.sqrt(best), bf, outside


@njit(cache=True)
def project_solids(
    xp: np.ndarray,
    walls: Walls,
    ms: MeshSolids,
    poses: Poses,
    r: float,
    jscale: np.ndarray,
    slots: ContactSlots,
) -> None:
    """Push every predicted position xp out of the solids to distance r from their surfaces.

    A correction dx of particle i of mass m_i is the velocity change dx/dt in the position-based
    update, so the surface receives the impulse -m_i dx/dt (jscale[i] = m_i/dt), logged in `slots`.
    Along a periodic axis (walls.period) a position that has run past a face during the step
    (the solver wraps it at the step's end) meets the solids where it is, a period back in the
    box: a structure near the seam acts on the water that has just come through it, and the
    part of a structure beyond a periodic face is never met.
    (The parallel kernel takes the arrays one by one: numba's parallel backend copies arrays
    held in tuples, which would lose the writes to the slots.)
    """
    _project_solids(
        xp,
        walls.lo,
        walls.hi,
        walls.surface,
        walls.closed,
        walls.period,
        ms.tri,
        ms.fnormal,
        ms.enormal,
        ms.vnormal,
        ms.face_base,
        ms.grid_origin,
        ms.grid_cell,
        ms.grid_dims,
        ms.cell_base,
        ms.cell_start,
        ms.cell_tris,
        ms.surface,
        poses.rot,
        poses.pos,
        poses.aabb,
        r,
        jscale,
        slots.count,
        slots.key,
        slots.impulse,
        slots.point,
        slots.normal,
    )


@njit(cache=True, parallel=True, fastmath=True)
def _project_solids(
    xp,
    wlo,
    whi,
    wsurf,
    wclosed,
    wperiod,
    tri,
    fnormal,
    enormal,
    vnormal,
    face_base,
    grid_origin,
    grid_cell,
    grid_dims,
    cell_base,
    cell_start,
    cell_tris,
    surface,
    prot,
    ppos,
    paabb,
    r,
    jscale,
    s_count,
    s_key,
    s_imp,
    s_pt,
    s_nrm,
):
    n = xp.shape[0]
    nsol = surface.shape[0]
    has_walls = wsurf >= 0
    for i in prange(n):
        px, py, pz = xp[i, 0], xp[i, 1], xp[i, 2]
        if has_walls:
            # x and y side walls and the floor (those that are closed); the top is open
            for face in range(N_WALL_FACES):
                if not wclosed[face]:
                    continue
                ax = _face_axis(face)
                if _is_lower(face):
                    bound = wlo[ax] + r
                    pen = bound - xp[i, ax]
                    sgn = 1.0
                else:
                    bound = whi[ax] - r
                    pen = xp[i, ax] - bound
                    sgn = -1.0
                if pen > 0.0:
                    xp[i, ax] = bound
                    nrm = (sgn if ax == 0 else 0.0, sgn if ax == 1 else 0.0, sgn if ax == 2 else 0.0)
                    q0 = xp[i, 0] - r * nrm[0]
                    q1 = xp[i, 1] - r * nrm[1]
                    q2 = xp[i, 2] - r * nrm[2]
                    jm = -jscale[i] * pen
                    _add_slot(
                        s_count,
                        s_key,
                        s_imp,
                        s_pt,
                        s_nrm,
                        i,
                        wsurf,
                        face,
                        (jm * nrm[0], jm * nrm[1], jm * nrm[2]),
                        (q0, q1, q2),
                        nrm,
                    )
            px, py, pz = xp[i, 0], xp[i, 1], xp[i, 2]
        # where the particle is in the box along the periodic axes (it wraps at the step's end)
        ox = wrapped(px, wlo[0], wperiod[0]) - px if wperiod[0] > 0.0 else 0.0
        oy = wrapped(py, wlo[1], wperiod[1]) - py if wperiod[1] > 0.0 else 0.0
        px += ox
        py += oy
        for s in range(nsol):
            if (
                px < paabb[s, 0, 0]
                or py < paabb[s, 0, 1]
                or pz < paabb[s, 0, 2]
                or px > paabb[s, 1, 0]
                or py > paabb[s, 1, 1]
                or pz > paabb[s, 1, 2]
            ):
                continue
            # world -> local: R^T (p - t)
            wx, wy, wz = px - ppos[s, 0], py - ppos[s, 1], pz - ppos[s, 2]
            lx = prot[s, 0, 0] * wx + prot[s, 1, 0] * wy + prot[s, 2, 0] * wz
            ly = prot[s, 0, 1] * wx + prot[s, 1, 1] * wy + prot[s, 2, 1] * wz
            lz = prot[s, 0, 2] * wx + prot[s, 1, 2] * wy + prot[s, 2, 2] * wz
            # the mesh table's arrays one by one (numba's parallel backend copies arrays in tuples)
            # fmt: off
            found, qx, qy, qz, nx, ny, nz, dist, face, outside = _mesh_query(
                tri, fnormal, enormal, vnormal, grid_origin, grid_cell, grid_dims, cell_base, cell_start,
                cell_tris, s, lx, ly, lz
            )
            # fmt: on
            if not found:
                continue
            if outside:
                if dist >= r:
                    continue
                if dist > 1e-12 * r:
                    inv = 1.0 / dist
                    nx, ny, nz = (lx - qx) * inv, (ly - qy) * inv, (lz - qz) * inv
                tx, ty, tz = qx + r * nx, qy + r * ny, qz + r * nz
            else:
                # the centre crossed the surface: back out along the feature's pseudo-normal
                tx, ty, tz = qx + r * nx, qy + r * ny, qz + r * nz
            dlx, dly, dlz = tx - lx, ty - ly, tz - lz
            # local -> world
            dx = prot[s, 0, 0] * dlx + prot[s, 0, 1] * dly + prot[s, 0, 2] * dlz
            dy = prot[s, 1, 0] * dlx + prot[s, 1, 1] * dly + prot[s, 1, 2] * dlz
            dz = prot[s, 2, 0] * dlx + prot[s, 2, 1] * dly + prot[s, 2, 2] * dlz
            wnx = prot[s, 0, 0] * nx + prot[s, 0, 1] * ny + prot[s, 0, 2] * nz
            wny = prot[s, 1, 0] * nx + prot[s, 1, 1] * ny + prot[s, 1, 2] * nz
            wnz = prot[s, 2, 0] * nx + prot[s, 2, 1] * ny + prot[s, 2, 2] * nz
            wqx = prot[s, 0, 0] * qx + prot[s, 0, 1] * qy + prot[s, 0, 2] * qz + ppos[s, 0]
            wqy = prot[s, 1, 0] * qx + prot[s, 1, 1] * qy + prot[s, 1, 2] * qz + ppos[s, 1]
            wqz = prot[s, 2, 0] * qx + prot[s, 2, 1] * qy + prot[s, 2, 2] * qz + ppos[s, 2]
            px += dx
            py += dy
            pz += dz
            _add_slot(
                s_count,
                s_key,
                s_imp,
                s_pt,
                s_nrm,
                i,
                surface[s],
                face - face_base[s],
                (-jscale[i] * dx, -jscale[i] * dy, -jscale[i] * dz),
                (wqx, wqy, wqz),
                (wnx, wny, wnz),
            )
        xp[i, 0] = px - ox
        xp[i, 1] = py - oy
        xp[i, 2] = pz


@njit(cache=True)
def count_contacts(slots: ContactSlots) -> int:
    total = 0
    for i in range(slots.count.shape[0]):
        total += slots.count[i]
    return total


@njit(cache=True)
def compact_contacts(slots: ContactSlots, cells: np.ndarray, keys: np.ndarray, vec: np.ndarray) -> None:
    """Flatten the non-empty slots: keys (M,3) int64 = surface, face, LP cell of the particle;
    vec (M,9) = impulse, point, normal. Resets the slots for the next step."""
    m = 0
    for i in range(slots.count.shape[0]):
        for k in range(slots.count[i]):
            keys[m, 0] = slots.key[i, k, 0]
            keys[m, 1] = slots.key[i, k, 1]
            keys[m, 2] = cells[i]
            for d in range(3):
                vec[m, d] = slots.impulse[i, k, d]
                vec[m, 3 + d] = slots.point[i, k, d]
                vec[m, 6 + d] = slots.normal[i, k, d]
            m += 1
        slots.count[i] = 0


# --------------------------------------------------------------------------- wall kernel terms
# A particle within h of a wall misses the neighbours the wall stands in for: its kernel sums are
# cut, and the symmetric pressure force (eq. 3) of its one-sided neighbourhood pushes it into the
# wall (with p uniform, -2 p/rho grad(sum_j V_j W_ij) points at the wall: 15 g at the floor of a
# 0.3 m tank), while the pressure gradient along the wall is felt only by the uncut part of the
# kernel (so the water along a side wall sinks, and drives a convection cell in a tank at rest).
# The wall's share is added as the integral over the half-space behind the wall, as if it held
# fluid mirroring the particle with the pressure continued hydrostatically (Kulasegaram et al.
# 2004; Ferrand et al. 2013): for a particle at distance d from the plane, with s = y - x_i,
#     A(d) = |integral of grad W over the half-space| (= the integral of W over the plane)
#     C(d) = integral of W over the half-space (the wall's share of the concentration)
#     T_n(d), T_t(d) = -integral of F s_n^2, -integral of F s_t^2 over it (F = W'(r)/r), the
#                      half-space's share of the kernel's normalisation, normal and along the wall
# give a_i += ((2 p_i / rho_i) A - T_n g.n) n, n the wall's normal into the fluid, and the wall
# takes the opposite impulse; T_n also enters the kernel gradient correction's matrix (along the
# wall, the correction restores the cut kernel itself). Tabulated for the Wendland C2 kernel.
WALL_TABLE_SIZE = 513
# the wall terms ramp in as a particle's concentration with the walls' share (1 in water touching
# a wall) goes from WALL_CONTACT_LOW to WALL_CONTACT_HIGH
WALL_CONTACT_LOW = 0.8
WALL_CONTACT_HIGH = 0.95


def wall_table(h: float) -> np.ndarray:
    """(WALL_TABLE_SIZE, 5): A, C, T_n, T_t, J of the Wendland C2 kernel of support h at d = k h /
    (WALL_TABLE_SIZE - 1); by quadrature of the plane integrals (half-space = planes z >= d)."""
    from tsim.sim.sph.kernels import wendland_constants

    c_w, _ = wendland_constants(h)
    r = np.linspace(0.0, h, 4097)
    q = r / h
    w = c_w * (1 - q) ** 4 * (1 + 4 * q)
    dw = -20.0 * c_w * q * (1 - q) ** 3 / h  # W'(r)

    def tail(f):  # integral_z^h f dr for every grid z (trapezoid, from the top)
        seg = 0.5 * (f[1:] + f[:-1]) * np.diff(r)
        return np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])

    plane_w = 2.0 * np.pi * tail(w * r)  # integral of W over the plane at z: A(z)
    plane_k = 2.0 * np.pi * tail(-dw * r * r)  # integral of -r W' over the plane at z
    a_ = plane_w
    c_ = tail(plane_w)
    tn = 2.0 * np.pi * tail(r * r * w)  # -int F z^2 = 2 pi int_d^h z^2 W(z) dz
    k_ = tail(plane_k)
    tt = 0.5 * (k_ - tn)
    j_ = -2.0 * np.pi * tail(w)  # integral of F = W'/r over the half-space
    d = np.linspace(0.0, h, WALL_TABLE_SIZE)
    return np.ascontiguousarray(np.stack([np.interp(d, r, f) for f in (a_, c_, tn, tt, j_)], axis=1))


@njit(cache=True, fastmath=True, inline="always")
def _wall_lookup(table, d: float, h: float):
    """A, C, T_n, T_t, J at distance d (linear interpolation; zero beyond h)."""
    u = max(d, 0.0) / h * (table.shape[0] - 1)
    k = int(u)
    if k >= table.shape[0] - 1:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    f = u - k
    g = 1.0 - f
    return (
        g * table[k, 0] + f * table[k + 1, 0],
        g * table[k, 1] + f * table[k + 1, 1],
        g * table[k, 2] + f * table[k + 1, 2],
        g * table[k, 3] + f * table[k + 1, 3],
        g * table[k, 4] + f * table[k + 1, 4],
    )


def _walls(walls: Walls, h: float) -> tuple:
    """The walls' arguments of _wall_terms, in its order (numba's parallel backend copies arrays
    held in tuples, so the kernel takes them one by one)."""
    return walls.lo, walls.hi, walls.surface, walls.closed, walls.table, h, walls.gap


@njit(cache=True, parallel=True, fastmath=True)
def _wall_terms(
    x,
    v,
    m,
    rho,
    p,
    wlo,
    whi,
    wsurf,
    wclosed,
    table,
    h,
    gap,
    gx,
    gy,
    gz,
    nu,
    dt,
    drho,
    a,
    conc,
    grad_conc,
    fluid_conc,
    s_count,
    s_key,
    s_imp,
    s_pt,
    s_nrm,
):
    gated = fluid_conc.shape[0] > 0
    for i in prange(x.shape[0]):
        # the mirror stands in for water only where the water reaches the wall: the particle's own
        # concentration and the walls' share then make up a whole kernel; a parcel still a gap
        # away (falling onto the floor, running at a wall) sees no wall yet
        gate = 1.0
        if gated:
            c = fluid_conc[i]
            for face in range(N_WALL_FACES):
                if wclosed[face]:
                    ax = _face_axis(face)
                    d = x[i, ax] - wlo[ax] if _is_lower(face) else whi[ax] - x[i, ax]
                    c += _wall_lookup(table, d - gap, h)[1]
            gate = min(max((c - WALL_CONTACT_LOW) / (WALL_CONTACT_HIGH - WALL_CONTACT_LOW), 0.0), 1.0)
            if gate == 0.0:
                continue
        for face in range(N_WALL_FACES):
            if not wclosed[face]:
                continue
            ax = _face_axis(face)
            if _is_lower(face):
                d = x[i, ax] - wlo[ax]
                sgn = 1.0
            else:
                d = whi[ax] - x[i, ax]
                sgn = -1.0
            if d - gap >= h:
                continue
            aw, cw, tn, _, jw = _wall_lookup(table, d - gap, h)
            if drho.shape[0]:
                # continuity with the mirrored velocity: approaching the wall compresses
                drho[i] += -2.0 * gate * rho[i] * sgn * v[i, ax] * aw
            if conc.shape[0]:
                # the wall's share of the concentration and of its gradient (towards the wall)
                conc[i] += cw
                grad_conc[i, ax] -= sgn * aw
            if a.shape[0]:
                # (p_i + p_mirror) / rho_i over the half-space, p_mirror = p_i + rho g.(y - x_i)
                gn = sgn * (gx if ax == 0 else (gy if ax == 1 else gz))  # g . n
                an = gate * (2.0 * p[i] / rho[i] * aw - tn * gn)
                # no-slip (nu > 0): the mirror moves against the particle along the wall, so the
                # viscosity (Morris) of the half-space brakes the tangential velocity,
                # 4 nu J v_t (J < 0); the walls are free-slip by default (nu = 0). The mirror's
                # pressure gradient along the wall (T_t g) is not applied: the gradient
                # correction restores it from the fluid's own neighbours (wall_normalisation)
                fr = 4.0 * gate * nu * jw
                fx = fr * v[i, 0] if ax != 0 else 0.0
                fy = fr * v[i, 1] if ax != 1 else 0.0
                fz = fr * v[i, 2] if ax != 2 else 0.0
                if ax == 0:
                    fx = sgn * an
                elif ax == 1:
                    fy = sgn * an
                else:
                    fz = sgn * an
                a[i, 0] += fx
                a[i, 1] += fy
                a[i, 2] += fz
                jm = -m[i] * dt  # the wall takes the opposite impulse
                nrm = (sgn if ax == 0 else 0.0, sgn if ax == 1 else 0.0, sgn if ax == 2 else 0.0)
                q = (x[i, 0] - d * nrm[0], x[i, 1] - d * nrm[1], x[i, 2] - d * nrm[2])
                _add_slot(
                    s_count, s_key, s_imp, s_pt, s_nrm, i, wsurf, face, (jm * fx, jm * fy, jm * fz), q, nrm
                )


def wall_density_rate(
    x: np.ndarray,
    v: np.ndarray,
    rho: np.ndarray,
    walls: Walls,
    h: float,
    fluid_conc: np.ndarray,
    drho: np.ndarray,
    slots: ContactSlots,
) -> None:
    """drho = the continuity equation's share of the closed walls within h (mirrored velocity)."""
    drho[:] = 0.0
    z = np.zeros((0, 3))
    _wall_terms(
        x,
        v,
        rho,
        rho,
        rho,
        *_walls(walls, h),
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        drho,
        z,
        z[:, 0],
        z,
        fluid_conc,
        *slots,
    )


@njit(cache=True, parallel=True, fastmath=True)
def _wall_normalisation(x, wlo, whi, wclosed, table, h, gap, out):
    for i in prange(x.shape[0]):
        for k in range(out.shape[1]):
            out[i, k] = 0.0
        for face in range(N_WALL_FACES):
            if not wclosed[face]:
                continue
            ax = _face_axis(face)
            d = x[i, ax] - wlo[ax] if _is_lower(face) else whi[ax] - x[i, ax]
            if d - gap >= h:
                continue
            _, _, tn, _, _ = _wall_lookup(table, d - gap, h)
            out[i, ax] += tn


def wall_normalisation(x: np.ndarray, walls: Walls, h: float, out: np.ndarray) -> None:
    """out (N,6), xx yy zz xy xz yz: the closed walls' share of the kernel normalisation matrix
    along their normals (T_n; diagonal, the walls are the domain's axis-aligned faces); zero
    without walls (the mesh solids' share, sim.sph.mesh_terms, is added after). Along a
    wall the share is left out: the gradient correction then makes up the cut kernel from the
    particles' own neighbours, so that the water along a side wall is carried by the water below
    it (pair forces, momentum exchanged within the fluid, down to the floor), not by the wall."""
    if walls.surface < 0 or not walls.closed.any():
        out[:] = 0.0
        return
    _wall_normalisation(x, walls.lo, walls.hi, walls.closed, walls.table, h, walls.gap, out)


def wall_concentration(
    x: np.ndarray, walls: Walls, h: float, conc: np.ndarray, grad_conc: np.ndarray
) -> None:
    """conc, grad_conc += the closed walls' share of the particle concentration and its gradient."""
    z = np.zeros((0, 3))
    e = empty_slots(0)
    _wall_terms(
        x,
        x,
        z[:, 0],
        z[:, 0],
        z[:, 0],
        *_walls(walls, h),
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        z[:, 0],
        z,
        conc,
        grad_conc,
        z[:, 0],
        *e,
    )


def wall_pressure_force(
    x: np.ndarray,
    v: np.ndarray,
    m: np.ndarray,
    rho: np.ndarray,
    p: np.ndarray,
    walls: Walls,
    h: float,
    gravity,
    nu: float,
    dt: float,
    fluid_conc: np.ndarray,
    a: np.ndarray,
    slots: ContactSlots,
) -> None:
    """a += the force of the closed walls within h on every particle: the pressure of the
    half-space behind them (the integrals above) and its viscosity against the particle's
    velocity along the wall (no-slip); the wall's opposite impulse over the step, -m a_wall dt,
    is logged in slots."""
    z = np.zeros((0, 3))
    _wall_terms(
        x,
        v,
        m,
        rho,
        p,
        *_walls(walls, h),
        gravity[0],
        gravity[1],
        gravity[2],
        nu,
        dt,
        z[:, 0],
        a,
        z[:, 0],
        z,
        fluid_conc,
        *slots,
    )
