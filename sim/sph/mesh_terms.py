"""The mesh solids' kernel terms: the terrain, the structures and the bodies carry the water as
the domain walls do (sim.sph.boundary's wall kernel terms).

A particle within h of a mesh misses the neighbours the solid stands in for; as at a wall, its
cut kernel sums would push it onto the surface, and the pressure the surface takes would be a
few percent short (measured before these terms: a column's face 4.8-5.4% and a submerged
block's top 9.1% under hydrostatic). The solid V near particle i is taken as filled with a
mirror of it: its pressure continued hydrostatically, its velocity mirrored about the surface
(relative to the surface's own). Its share of the pressure force and of the continuity equation
is then the kernel's gradient integrated over V, which the divergence theorem turns into the
solid's surface (Ferrand et al. 2013, their unified semi-analytical walls):

    integral over V of grad_y W(|y - x_i|) dV = sum over faces f of n_f integral_f W dS,

exact for any closed solid and, within h of it, any open terrain; the edges and corners of a
building are in it as they are. Each face's integral is done in the face's plane, at distance d
from it, about the particle's foot point: the triangle is the signed sum of the three wedges
(foot, a, b) of its edges, each the integral over its angle of P(r) - P(d), P the kernel's
r W(r) integrated (a polynomial for Wendland C2, `_p_wendland`), r = sqrt(d^2 + rho^2) up to the
edge, the support's circle cutting it (the constant part analytic, the rest Gauss-Legendre).
A tiled plane sums to the wall table's A(d) exactly (tests/test_mesh_terms.py). Coplanar faces
are integrated as their plane: an edge between two of them (sim.geometry's inner_edges) has
twin wedges that cancel, so only the plane's outline is integrated where it cuts the support,
and a face with the foot inside it adds the full disc's 2 pi (P(h) - P(d)) (face_piece): a
building's wall or a flat seabed costs no quadrature away from its edges.

With that vector A_i = sum_f n_f I_f (n_f the outward normals, into the water):
    a_i += (2 p_i / rho_i) A_i - sum_f T_f (g . n_f) n_f,    drho_i += -2 rho_i (v_i - u_s) . A_i
and the face takes the opposite impulse; T_f = T_n(d_f) I_f / A(d_f), the wall table's share of
the kernel normalisation for a plane at d_f scaled to the part of it the face is, stands for the
hydrostatic part and enters the gradient correction's matrix as T_f n_f n_f^T (the faces the
particle is in front of). The concentration's share, which gates the terms as at the walls
(WALL_CONTACT_LOW to WALL_CONTACT_HIGH), is the half-space behind the closest point's tangent
plane (C(d)). The particles' terms are found once a step (near_solids), after the neighbour list
is built: the positions and the poses are those of the density and force passes.
"""

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from tsim.sim.sph.boundary import (
    N_WALL_FACES,
    WALL_CONTACT_HIGH,
    WALL_CONTACT_LOW,
    ContactSlots,
    MeshSolids,
    Poses,
    Walls,
    _add_slot,
    _face_axis,
    _is_lower,
    _pseudo_normal,
    _wall_lookup,
    closest_point_triangle,
)
from tsim.sim.sph.grid import wrapped

# the solids whose terms one particle takes (a particle near more keeps the nearest of them)
MAX_NEAR = 3
# Gauss-Legendre nodes and weights on [-1, 1] for a wedge's smooth part, in pieces of at most
# _GL_PIECE + ell / rho_max radians, ell the edge's distance from the foot and rho_max the support
# circle's radius (measured against brute-force quadrature of single triangles: 6 points on the
# whole wedge were 3% off near the foot; against pieces of 0.002 rad, 3000 random edges are
# within 3e-5 of the full disc's integral, 4.4e-5 with pieces of 0.25 rad alone, in 30% fewer
# evaluations; a tiled plane's sum is within 1e-5 of A(d))
_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_GL_PIECE = 0.25


class NearSolids(NamedTuple):
    """Per particle, the mesh solids within h (in front of the walls' gap) of it this step."""

    count: np.ndarray  # (N,) int32
    solid: np.ndarray  # (N,K) int32: the solid's index in the mesh table
    face: np.ndarray  # (N,K) int32: the closest point's face, the solid's own numbering
    dist: np.ndarray  # (N,K) float64: distance to the closest point less the gap, >= 0, m
    point: np.ndarray  # (N,K,3) float64: the closest point q, world
    avec: np.ndarray  # (N,K,3): A = sum_f n_f integral_f W dS, world, 1/m
    hydro: np.ndarray  # (N,K,3): sum_f T_f (g . n_f) n_f, world, m/s^2
    tmat: np.ndarray  # (N,K,6): sum_f T_f n_f n_f^T (xx yy zz xy xz yz)
    share: np.ndarray  # (N,) float64: the solids' share C of the particle's concentration
    gate: np.ndarray  # (N,) float64: 0..1, how far the mirror stands in (fluid + walls + solids)


def empty_near(n: int) -> NearSolids:
    return NearSolids(
        count=np.zeros(n, dtype=np.int32),
        solid=np.zeros((n, MAX_NEAR), dtype=np.int32),
        face=np.zeros((n, MAX_NEAR), dtype=np.int32),
        dist=np.zeros((n, MAX_NEAR)),
        point=np.zeros((n, MAX_NEAR, 3)),
        avec=np.zeros((n, MAX_NEAR, 3)),
        hydro=np.zeros((n, MAX_NEAR, 3)),
        tmat=np.zeros((n, MAX_NEAR, 6)),
        share=np.zeros(n),
        gate=np.zeros(n),
    )


@njit(cache=True, fastmath=True, inline="always")
def _p_wendland(r: float, h: float, c_w: float) -> float:
    """P(r) = integral_0^r W(s) s ds of Wendland C2 (W = c_w (1 - q)^4 (1 + 4 q)), P(h) beyond."""
    q = min(r / h, 1.0)
    q2 = q * q
    return c_w * h * h * q2 * (0.5 + q2 * (-2.5 + q * (4.0 + q * (-2.5 + q * (4.0 / 7.0)))))


@njit(cache=True, fastmath=True)
def _excess(ux, uy, wx, wy, d, h, c_w, ph) -> float:
    """The excess of the edge from foot + u to foot + w (2D, in the face's plane), the particle at
    distance d above the foot: the wedge (foot, foot + u, foot + w)'s integral of W less
    theta (P(h) - P(d)), theta the signed angle the edge subtends at the foot (counter-clockwise
    positive). It is the integral over the angle of P(r(rho_edge)) - P(h) where the edge cuts the
    support's circle (rho_edge < sqrt(h^2 - d^2), r = sqrt(d^2 + rho_edge^2)), zero elsewhere, and
    with the foot on the edge's line (a wedge of no area)."""
    ex, ey = wx - ux, wy - uy
    le = np.sqrt(ex * ex + ey * ey)
    if le < 1e-12 * h:
        return 0.0
    cross = ux * wy - uy * wx
    ell = abs(cross) / le  # the foot's distance to the edge's line
    rr2 = h * h - d * d
    if ell < 1e-9 * h or ell * ell >= rr2:
        return 0.0
    # the direction from the foot to the line's nearest point, and each end's angle from it
    t = -(ux * ex + uy * ey) / (le * le)
    fx, fy = (ux + t * ex) / ell, (uy + t * ey) / ell
    sgn = 1.0 if cross > 0.0 else -1.0
    a0 = np.arctan2(sgn * (fx * uy - fy * ux), fx * ux + fy * uy)
    a1 = np.arctan2(sgn * (fx * wy - fy * wx), fx * wx + fy * wy)
    phi = np.arccos(ell / np.sqrt(rr2))
    lo = max(a0, -phi)
    hi = min(a1, phi)
    if hi <= lo:
        return 0.0
    # in pieces of at most _GL_PIECE radians, longer as the edge lies farther from the foot: near
    # it the distance to the edge turns fast with the angle (rho = ell / cos alpha)
    pieces = int(np.ceil((hi - lo) / (_GL_PIECE + ell / np.sqrt(rr2))))
    half = 0.5 * (hi - lo) / pieces
    acc = 0.0
    for piece in range(pieces):
        mid = lo + (2 * piece + 1) * half
        for k in range(_GL_X.shape[0]):
            al = mid + half * _GL_X[k]
            rho = ell / np.cos(al)
            acc += _GL_W[k] * _p_wendland(np.sqrt(d * d + rho * rho), h, c_w)
    return sgn * (half * acc - (hi - lo) * ph)


@njit(cache=True, fastmath=True, inline="always")
def _side(ux, uy, wx, wy, h) -> int:
    """Which side of the edge from u to w the origin (the foot) is on: 1 to its left (inside a
    counter-clockwise triangle), -1 to its right, 0 on its line (within 1e-9 h)."""
    cross = ux * wy - uy * wx
    le = np.sqrt((wx - ux) ** 2 + (wy - uy) ** 2)
    if abs(cross) < 1e-9 * h * le:
        return 0
    return 1 if cross > 0.0 else -1


@njit(cache=True, fastmath=True)
def _subtended(ux, uy, wx, wy, h) -> float:
    """The signed angle the edge from u to w subtends at the origin (the foot), 0 with the foot on
    the edge's line (as _excess takes it)."""
    ex, ey = wx - ux, wy - uy
    le = np.sqrt(ex * ex + ey * ey)
    cross = ux * wy - uy * wx
    if le < 1e-12 * h or abs(cross) < 1e-9 * h * le:
        return 0.0
    return np.arctan2(cross, ux * wx + uy * wy)


@njit(cache=True, fastmath=True)
def face_piece(px, py, pz, t, nx, ny, nz, d, h, c_w, inner) -> float:
    """The triangle t (3,3)'s piece of the integral of W(|y - p|) over its plane of coplanar
    faces, p at signed distance d from the plane (|d| < h), n its unit normal; inner (3,) the
    edges inside the plane (sim.geometry's inner_edges). Summed over the plane's faces within
    reach, the pieces are the plane's integral: the angles the faces subtend at the foot
    (2 pi where the foot is inside the plane) times P(h) - P(d), and the excess of the plane's
    outline where it cuts the support's circle. With no inner edge, the triangle's own integral."""
    # the foot point, and a basis (e1, e2) of the plane with e1 x e2 = n
    fx, fy, fz = px - d * nx, py - d * ny, pz - d * nz
    if abs(nx) < 0.9:
        e1x, e1y, e1z = 0.0, nz, -ny
    else:
        e1x, e1y, e1z = -nz, 0.0, nx
    inv = 1.0 / np.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
    e1x, e1y, e1z = e1x * inv, e1y * inv, e1z * inv
    e2x, e2y, e2z = ny * e1z - nz * e1y, nz * e1x - nx * e1z, nx * e1y - ny * e1x
    ad = abs(d)
    ph = _p_wendland(h, h, c_w)
    # the corners in the plane, about the foot
    ax_, ay_, az_ = t[0, 0] - fx, t[0, 1] - fy, t[0, 2] - fz
    bx_, by_, bz_ = t[1, 0] - fx, t[1, 1] - fy, t[1, 2] - fz
    cx_, cy_, cz_ = t[2, 0] - fx, t[2, 1] - fy, t[2, 2] - fz
    u0 = ax_ * e1x + ay_ * e1y + az_ * e1z
    v0 = ax_ * e2x + ay_ * e2y + az_ * e2z
    u1 = bx_ * e1x + by_ * e1y + bz_ * e1z
    v1 = bx_ * e2x + by_ * e2y + bz_ * e2z
    u2 = cx_ * e1x + cy_ * e1y + cz_ * e1z
    v2 = cx_ * e2x + cy_ * e2y + cz_ * e2z
    # the angle the triangle subtends: 2 pi with the foot inside it (every edge's cross product
    # positive), 0 outside (one negative); with the foot on an edge's line, edge by edge
    s0 = _side(u0, v0, u1, v1, h)
    s1 = _side(u1, v1, u2, v2, h)
    s2 = _side(u2, v2, u0, v0, h)
    if s0 < 0 or s1 < 0 or s2 < 0:
        theta = 0.0
    elif s0 > 0 and s1 > 0 and s2 > 0:
        theta = 2.0 * np.pi
    else:
        theta = _subtended(u0, v0, u1, v1, h) + _subtended(u1, v1, u2, v2, h) + _subtended(u2, v2, u0, v0, h)
    excess = 0.0
    if not inner[0]:
        excess += _excess(u0, v0, u1, v1, ad, h, c_w, ph)
    if not inner[1]:
        excess += _excess(u1, v1, u2, v2, ad, h, c_w, ph)
    if not inner[2]:
        excess += _excess(u2, v2, u0, v0, ad, h, c_w, ph)
    return theta * (ph - _p_wendland(ad, h, c_w)) + excess


_NO_INNER = np.zeros(3, dtype=np.bool_)


@njit(cache=True, fastmath=True)
def face_integral(px, py, pz, t, nx, ny, nz, d, h, c_w) -> float:
    """integral of W(|y - p|) over the triangle t (3,3), of unit normal n, p at signed distance d
    from its plane (|d| < h)."""
    return face_piece(px, py, pz, t, nx, ny, nz, d, h, c_w, _NO_INNER)


@njit(cache=True, fastmath=True, inline="always")
def _reach_query(tri, fnormal, enormal, vnormal, fsphere, cell_start, cell_tris, c, px, py, pz, reach):
    """The closest surface point of a solid to the local point p among the faces of bucket c
    within `reach` of it, as boundary._mesh_query answers: (found, q, n, dist, face, outside).
    A face whose bounding sphere is farther than the best so far is passed over unexamined."""
    best = reach * reach
    bd = reach
    bf = -1
    br = 0
    bqx = bqy = bqz = 0.0
    for k in range(cell_start[c], cell_start[c + 1]):
        f = cell_tris[k]
        sp = fsphere[f]
        dc2 = (px - sp[0]) ** 2 + (py - sp[1]) ** 2 + (pz - sp[2]) ** 2
        if dc2 >= (bd + sp[3]) ** 2:
            continue
        qx, qy, qz, region = closest_point_triangle(px, py, pz, tri[f])
        d2 = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
        if d2 < best:
            best = d2
            bd = np.sqrt(d2)
            bf = f
            br = region
            bqx, bqy, bqz = qx, qy, qz
    if bf < 0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1, True
    nx, ny, nz = _pseudo_normal(fnormal, enormal, vnormal, bf, br)
    outside = (px - bqx) * nx + (py - bqy) * ny + (pz - bqz) * nz >= 0.0
    return True, bqx, bqy, bqz, nx, ny, nz, bd, bf, outside


def near_solids(
    x: np.ndarray,
    walls: Walls,
    ms: MeshSolids,
    poses: Poses,
    active: np.ndarray,
    h: float,
    gravity,
    fluid_conc: np.ndarray,
    near: NearSolids,
) -> None:
    """Fill `near`: every particle's terms of the active mesh solids (active (S,) bool) within h
    in front of walls.gap: the closest point, the face integrals, the solids' share of its
    concentration and the gate (from its last concentration fluid_conc and the walls' share)."""
    from tsim.sim.sph.kernels import wendland_constants

    c_w, _ = wendland_constants(h)
    # fmt: off
    _near_solids(
        x, walls.lo, walls.hi, walls.closed, walls.period, walls.table, walls.gap, ms.tri, ms.fnormal,
        ms.enormal, ms.vnormal, ms.face_base, ms.grid_origin, ms.grid_cell, ms.grid_dims, ms.cell_base,
        ms.cell_start, ms.cell_tris, ms.einner, ms.fsphere, poses.rot, poses.pos, poses.aabb, active, h,
        c_w, float(gravity[0]), float(gravity[1]), float(gravity[2]), fluid_conc, *near,
    )
    # fmt: on


@njit(cache=True, parallel=True, fastmath=True)
def _near_solids(
    x,
    wlo,
    whi,
    wclosed,
    wperiod,
    table,
    gap,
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
    einner,
    fsphere,
    prot,
    ppos,
    paabb,
    active,
    h,
    c_w,
    gx,
    gy,
    gz,
    fluid_conc,
    n_count,
    n_solid,
    n_face,
    n_dist,
    n_point,
    n_avec,
    n_hydro,
    n_tmat,
    n_share,
    n_gate,
):
    nsol = active.shape[0]
    for i in prange(x.shape[0]):
        n_count[i] = 0
        n_share[i] = 0.0
        n_gate[i] = 0.0
        # where the particle is in the box along the periodic axes (as project_solids meets it)
        px = wrapped(x[i, 0], wlo[0], wperiod[0]) if wperiod[0] > 0.0 else x[i, 0]
        py = wrapped(x[i, 1], wlo[1], wperiod[1]) if wperiod[1] > 0.0 else x[i, 1]
        pz = x[i, 2]
        share = 0.0
        for s in range(nsol):
            if not active[s]:
                continue
            bb = paabb[s]
            if (
                px < bb[0, 0]
                or py < bb[0, 1]
                or pz < bb[0, 2]
                or px > bb[1, 0]
                or py > bb[1, 1]
                or pz > bb[1, 2]
            ):
                continue
            rot = prot[s]
            t = ppos[s]
            wx, wy, wz = px - t[0], py - t[1], pz - t[2]
            lx = rot[0, 0] * wx + rot[1, 0] * wy + rot[2, 0] * wz
            ly = rot[0, 1] * wx + rot[1, 1] * wy + rot[2, 1] * wz
            lz = rot[0, 2] * wx + rot[1, 2] * wy + rot[2, 2] * wz
            # the bucket (the broad phase keeps p in the solid's grid)
            o = grid_origin[s]
            cell = grid_cell[s]
            dims = grid_dims[s]
            ix = int(np.floor((lx - o[0]) / cell))
            iy = int(np.floor((ly - o[1]) / cell))
            iz = int(np.floor((lz - o[2]) / cell))
            if ix < 0 or iy < 0 or iz < 0 or ix >= dims[0] or iy >= dims[1] or iz >= dims[2]:
                continue
            c = cell_base[s] + ix + dims[0] * (iy + dims[1] * iz)
            found, qx, qy, qz, nx, ny, nz, dist, face, outside = _reach_query(
                tri, fnormal, enormal, vnormal, fsphere, cell_start, cell_tris, c, lx, ly, lz, h + gap
            )
            if not found or (outside and dist - gap >= h):
                continue
            d = max(dist - gap, 0.0) if outside else 0.0
            # the slot: a new one while there is room, else the farthest is replaced if farther
            k = n_count[i]
            if k == n_solid.shape[1]:
                far = 0
                for kk in range(1, k):
                    if n_dist[i, kk] > n_dist[i, far]:
                        far = kk
                if n_dist[i, far] <= d:
                    continue
                share -= _wall_lookup(table, n_dist[i, far], h)[1]
                k = far
            else:
                n_count[i] = k + 1
            share += _wall_lookup(table, d, h)[1]
            n_solid[i, k] = s
            n_face[i, k] = face - face_base[s]
            n_dist[i, k] = d
            # on the solid where the particle meets it (in the box, as project_solids logs it)
            n_point[i, k, 0] = rot[0, 0] * qx + rot[0, 1] * qy + rot[0, 2] * qz + t[0]
            n_point[i, k, 1] = rot[1, 0] * qx + rot[1, 1] * qy + rot[1, 2] * qz + t[1]
            n_point[i, k, 2] = rot[2, 0] * qx + rot[2, 1] * qy + rot[2, 2] * qz + t[2]
            # the faces within h: the integral of W over each, in the solid's frame
            ax = ay = az = 0.0
            hx = hy = hz = 0.0
            txx = tyy = tzz = txy = txz = tyz = 0.0
            for kk in range(cell_start[c], cell_start[c + 1]):
                f = cell_tris[kk]
                sp = fsphere[f]
                if (lx - sp[0]) ** 2 + (ly - sp[1]) ** 2 + (lz - sp[2]) ** 2 >= (h + gap + sp[3]) ** 2:
                    continue
                tf = tri[f]
                fnx, fny, fnz = fnormal[f, 0], fnormal[f, 1], fnormal[f, 2]
                # the face's plane moved the walls' gap towards the water
                df = (lx - tf[0, 0]) * fnx + (ly - tf[0, 1]) * fny + (lz - tf[0, 2]) * fnz - gap
                if abs(df) >= h:
                    continue
                cx, cy, cz, _ = closest_point_triangle(lx, ly, lz, tf)
                if (lx - cx) ** 2 + (ly - cy) ** 2 + (lz - cz) ** 2 >= (h + gap) ** 2:
                    continue
                # the particle moved back by the gap: at df from the face's own plane; the face's
                # piece of its plane's integral (the faces of one plane sum to it)
                integral = face_piece(
                    lx - gap * fnx, ly - gap * fny, lz - gap * fnz, tf, fnx, fny, fnz, df, h, c_w, einner[f]
                )
                if integral == 0.0:
                    continue
                # world normal
                wnx = rot[0, 0] * fnx + rot[0, 1] * fny + rot[0, 2] * fnz
                wny = rot[1, 0] * fnx + rot[1, 1] * fny + rot[1, 2] * fnz
                wnz = rot[2, 0] * fnx + rot[2, 1] * fny + rot[2, 2] * fnz
                ax += integral * wnx
                ay += integral * wny
                az += integral * wnz
                if df > 0.0:  # in front of the face: its share of the plane's T_n
                    aw, _, tn, _, _ = _wall_lookup(table, df, h)
                    if aw > 0.0:
                        tf_ = tn * integral / aw
                        gn = gx * wnx + gy * wny + gz * wnz
                        hx += tf_ * gn * wnx
                        hy += tf_ * gn * wny
                        hz += tf_ * gn * wnz
                        txx += tf_ * wnx * wnx
                        tyy += tf_ * wny * wny
                        tzz += tf_ * wnz * wnz
                        txy += tf_ * wnx * wny
                        txz += tf_ * wnx * wnz
                        tyz += tf_ * wny * wnz
            n_avec[i, k, 0] = ax
            n_avec[i, k, 1] = ay
            n_avec[i, k, 2] = az
            n_hydro[i, k, 0] = hx
            n_hydro[i, k, 1] = hy
            n_hydro[i, k, 2] = hz
            n_tmat[i, k, 0] = txx
            n_tmat[i, k, 1] = tyy
            n_tmat[i, k, 2] = tzz
            n_tmat[i, k, 3] = txy
            n_tmat[i, k, 4] = txz
            n_tmat[i, k, 5] = tyz
        if n_count[i] == 0:
            continue
        n_share[i] = share
        if fluid_conc.shape[0]:
            cc = fluid_conc[i] + share
            for wf in range(N_WALL_FACES):
                if wclosed[wf]:
                    wa = _face_axis(wf)
                    dw = x[i, wa] - wlo[wa] if _is_lower(wf) else whi[wa] - x[i, wa]
                    cc += _wall_lookup(table, dw - gap, h)[1]
            n_gate[i] = min(max((cc - WALL_CONTACT_LOW) / (WALL_CONTACT_HIGH - WALL_CONTACT_LOW), 0.0), 1.0)
        else:
            n_gate[i] = 1.0


def mesh_normalisation(near: NearSolids, out: np.ndarray) -> None:
    """out (N,6) += the solids' share of the kernel normalisation matrix, sum_f T_f n_f n_f^T
    (xx yy zz xy xz yz), as the walls' along their normals (sim.sph.boundary.wall_normalisation)."""
    _mesh_normalisation(near.count, near.tmat, out)


@njit(cache=True, parallel=True, fastmath=True)
def _mesh_normalisation(n_count, n_tmat, out):
    for i in prange(n_count.shape[0]):
        for k in range(n_count[i]):
            for c in range(6):
                out[i, c] += n_tmat[i, k, c]


def mesh_density_rate(
    v: np.ndarray,
    rho: np.ndarray,
    near: NearSolids,
    solid_v: np.ndarray,
    solid_w: np.ndarray,
    solid_c: np.ndarray,
    drho: np.ndarray,
) -> None:
    """drho += the continuity equation's share of the near solids, -2 rho (v - u) . A: the
    velocity mirrored about each one's surface, relative to the surface's own u there (solid_v,
    solid_w (S,3): each solid's linear velocity at solid_c (S,3) and its angular velocity, world;
    zero for the static ones): approaching the surface compresses, as at a wall."""
    # fmt: off
    _mesh_density_rate(
        v, rho, near.count, near.solid, near.point, near.avec, near.gate, solid_v, solid_w, solid_c, drho
    )
    # fmt: on


@njit(cache=True, inline="always")
def _surface_velocity(solid_v, solid_w, solid_c, s, qx, qy, qz):
    """A solid's velocity at the world point q: v + w x (q - c)."""
    rx, ry, rz = qx - solid_c[s, 0], qy - solid_c[s, 1], qz - solid_c[s, 2]
    wx, wy, wz = solid_w[s, 0], solid_w[s, 1], solid_w[s, 2]
    return (
        solid_v[s, 0] + wy * rz - wz * ry,
        solid_v[s, 1] + wz * rx - wx * rz,
        solid_v[s, 2] + wx * ry - wy * rx,
    )


@njit(cache=True, parallel=True, fastmath=True)
def _mesh_density_rate(v, rho, n_count, n_solid, n_point, n_avec, n_gate, solid_v, solid_w, solid_c, drho):
    for i in prange(n_count.shape[0]):
        g = n_gate[i]
        if g == 0.0:
            continue
        acc = 0.0
        for k in range(n_count[i]):
            s = n_solid[i, k]
            ux, uy, uz = _surface_velocity(
                solid_v, solid_w, solid_c, s, n_point[i, k, 0], n_point[i, k, 1], n_point[i, k, 2]
            )
            vn = (
                (v[i, 0] - ux) * n_avec[i, k, 0]
                + (v[i, 1] - uy) * n_avec[i, k, 1]
                + (v[i, 2] - uz) * n_avec[i, k, 2]
            )
            acc += -2.0 * g * rho[i] * vn
        drho[i] += acc


def mesh_concentration(
    near: NearSolids, table: np.ndarray, h: float, conc: np.ndarray, grad_conc: np.ndarray
) -> None:
    """conc, grad_conc += the near solids' share of the concentration (the tangent half-space's)
    and of its gradient (-A, towards the surfaces): the shifting's."""
    _mesh_concentration(near.count, near.dist, near.avec, table, h, conc, grad_conc)


@njit(cache=True, parallel=True, fastmath=True)
def _mesh_concentration(n_count, n_dist, n_avec, table, h, conc, grad_conc):
    for i in prange(n_count.shape[0]):
        for k in range(n_count[i]):
            conc[i] += _wall_lookup(table, n_dist[i, k], h)[1]
            grad_conc[i, 0] -= n_avec[i, k, 0]
            grad_conc[i, 1] -= n_avec[i, k, 1]
            grad_conc[i, 2] -= n_avec[i, k, 2]


def mesh_pressure_force(
    m: np.ndarray,
    rho: np.ndarray,
    p: np.ndarray,
    near: NearSolids,
    surface: np.ndarray,
    dt: float,
    a: np.ndarray,
    slots: ContactSlots,
) -> None:
    """a += the mirrored pressure of the near solids, (2 p_i / rho_i) A - sum_f T_f (g . n_f) n_f
    (the pressure continued hydrostatically into the solid); the face of the closest point takes
    the opposite impulse over the step, -m_i a dt, logged in slots there (surface (S,) the
    solids' surface-table ids)."""
    # fmt: off
    _mesh_pressure_force(
        m, rho, p, near.count, near.solid, near.face, near.point, near.avec, near.hydro, near.gate, surface,
        dt, a, *slots
    )
    # fmt: on


@njit(cache=True, parallel=True, fastmath=True)
def _mesh_pressure_force(
    m,
    rho,
    p,
    n_count,
    n_solid,
    n_face,
    n_point,
    n_avec,
    n_hydro,
    n_gate,
    surface,
    dt,
    a,
    s_count,
    s_key,
    s_imp,
    s_pt,
    s_nrm,
):
    for i in prange(n_count.shape[0]):
        g = n_gate[i]
        if g == 0.0:
            continue
        pr = 2.0 * p[i] / rho[i]
        for k in range(n_count[i]):
            fx = g * (pr * n_avec[i, k, 0] - n_hydro[i, k, 0])
            fy = g * (pr * n_avec[i, k, 1] - n_hydro[i, k, 1])
            fz = g * (pr * n_avec[i, k, 2] - n_hydro[i, k, 2])
            a[i, 0] += fx
            a[i, 1] += fy
            a[i, 2] += fz
            al = np.sqrt(n_avec[i, k, 0] ** 2 + n_avec[i, k, 1] ** 2 + n_avec[i, k, 2] ** 2)
            if al == 0.0:
                continue
            jm = -m[i] * dt  # the face takes the opposite impulse
            # fmt: off
            _add_slot(
                s_count, s_key, s_imp, s_pt, s_nrm, i, surface[n_solid[i, k]], n_face[i, k],
                (jm * fx, jm * fy, jm * fz), (n_point[i, k, 0], n_point[i, k, 1], n_point[i, k, 2]),
                (n_avec[i, k, 0] / al, n_avec[i, k, 1] / al, n_avec[i, k, 2] / al),
            )
            # fmt: on
