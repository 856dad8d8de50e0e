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

How a particle's terms are found depends on its bucket cell, sorted once (build_mesh_cells,
MeshCells): where the faces within reach are one plane whose outline is out of reach, the plane's
terms in closed form (_plane_terms: the faces' sum to round-off); where they are a static solid's
gently curved surface, one plane per cell and what the curvature adds, interpolated from a brick
of nodes over the cell that is kept only where it meets the faces within MAP_TOLERANCE (a volume
map, Bender et al. 2019); elsewhere, a building's edges and corners, face by face (_face_terms).
"""

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from tsim.sim.geometry import COPLANAR_DOT
from tsim.sim.sph.boundary import (
    N_WALL_FACES,
    WALL_CONTACT_HIGH,
    WALL_CONTACT_LOW,
    ContactSlots,
    MeshSolids,
    Poses,
    Walls,
    _add_slot,
    _closer,
    _face_axis,
    _is_lower,
    _pseudo_normal,
    _wall_lookup,
    closest_point_face,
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
        qx, qy, qz, region = closest_point_face(px, py, pz, tri, f)
        d2 = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
        if _closer(d2, best, px - qx, py - qy, pz - qz, px - bqx, py - bqy, pz - bqz, fnormal, f, bf):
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


@njit(cache=True, fastmath=True, inline="always")
def _face_terms(
    tri,
    fnormal,
    einner,
    fsphere,
    cell_start,
    cell_tris,
    c,
    rot,
    lx,
    ly,
    lz,
    gap,
    h,
    c_w,
    table,
    gx,
    gy,
    gz,
    behind,
):
    """The terms of the faces of bucket c within h of the local point (lx, ly, lz), the integral
    of W over each (face_piece), in the solid's frame turned into the world's by rot: A (3), the
    hydrostatic part (3) and the normalisation matrix (6, xx yy zz xy xz yz). A face's share of
    the last two is taken where the point is in front of it (behind = 0); a map's nodes take it
    up to `behind` behind it too, continued as at contact, so that the map varies smoothly where
    the particles are (in front)."""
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
        cx, cy, cz, _ = closest_point_face(lx, ly, lz, tri, f)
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
        if df > -behind:  # in front of the face: its share of the plane's T_n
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
    return ax, ay, az, hx, hy, hz, txx, tyy, tzz, txy, txz, tyz


# how a bucket cell's particles find a solid's terms (MeshCells.kind)
CELL_FACES = 0  # face by face (_face_terms): a building's edges and corners within reach
CELL_PLANE = 1  # one plane, its outline out of reach: the plane's terms (_plane_terms), exact
CELL_MAP = 2  # a static solid's gently curved surface (smooth edges only): a plane's terms and the map's
# a mapped cell's nodes along each edge (its edge is h + gap): trilinear between nodes 1/4 of it
# apart (measured on the coastline's curved seabed, against the faces one by one: below 1e-3 of the
# largest A for 99% of the particles; docs/loads.md)
MAP_NODES = 4
MAP_TERMS = 12  # A (3), the hydrostatic part (3), the normalisation matrix (6)
# a cell is mapped when its map is within this of the faces' terms at the centres of its
# sub-cubes, on the scale of a plane's terms at contact (A(0), T_n(0) and T_n(0) |g|)
MAP_TOLERANCE = 3e-3


class MeshCells(NamedTuple):
    """How each bucket cell of the solids' in-reach grid (MeshSolids.cell_start's cells) finds its
    particles' terms, and the map of the cells that interpolate them.

    A static solid's terms depend on a particle's position alone. Where its faces within reach of
    a cell are one plane whose outline lies out of reach, they are the plane's, in closed form.
    Where they are a gently curved surface (a terrain), they are those of one plane (the cell's)
    plus what the curvature adds, which varies slowly: that part is found once at a brick of
    nodes over the cell and interpolated (a volume map, after Bender et al. 2019). Elsewhere (a
    building's edges and corners) each face is integrated, every step."""

    kind: np.ndarray  # (cells,) int8: CELL_FACES, CELL_PLANE or CELL_MAP
    brick: np.ndarray  # (cells,) int32: a CELL_MAP cell's brick in values, -1 for the others
    values: np.ndarray  # (B, (MAP_NODES+1)^3, MAP_TERMS): the terms less the plane's at the nodes
    plane: np.ndarray  # (B, 4): each brick's plane (_fixed_plane_terms): unit normal, offset


def faces_only(ncells: int) -> MeshCells:
    """Every cell integrated face by face (the reference the others are tested against)."""
    return MeshCells(
        kind=np.zeros(ncells, dtype=np.int8),
        brick=np.full(ncells, -1, dtype=np.int32),
        values=np.zeros((0, (MAP_NODES + 1) ** 3, MAP_TERMS)),
        plane=np.zeros((0, 4)),
    )


def build_mesh_cells(
    ms: MeshSolids, walls: Walls, poses: Poses, static: np.ndarray, h: float, gravity
) -> MeshCells:
    """Each cell's kind, and the bricks of the mapped cells of the solids of `static` (S,) bool,
    at their poses now (a static solid never moves; a moving one gets no map)."""
    from tsim.sim.sph.kernels import wendland_constants

    reach = h + walls.gap
    kind = _cell_kinds(
        ms.cell_base,
        ms.grid_origin,
        ms.grid_cell,
        ms.grid_dims,
        ms.cell_start,
        ms.cell_tris,
        ms.tri,
        ms.fnormal,
        ms.fsphere,
        ms.einner,
        ms.esmooth,
        np.asarray(static, dtype=np.bool_),
        reach,
    )
    mapped = np.flatnonzero(kind == CELL_MAP)
    values = np.zeros((mapped.shape[0], (MAP_NODES + 1) ** 3, MAP_TERMS))
    error = np.zeros(mapped.shape[0])
    planes = np.zeros((mapped.shape[0], 4))
    c_w, _ = wendland_constants(h)
    # the scales the map's error is measured on: A, T_n and T_n |g| of a plane touching the water
    a0 = 2.0 * np.pi * (_p_wendland(h, h, c_w) - _p_wendland(0.0, h, c_w))
    t0 = float(walls.table[0, 2])
    scale = np.array([a0, t0 * max(float(np.linalg.norm(gravity)), 1e-300), t0])
    # fmt: off
    _build_bricks(
        mapped, ms.cell_base, ms.grid_origin, ms.grid_cell, ms.grid_dims, ms.tri, ms.fnormal, ms.enormal,
        ms.vnormal, ms.einner, ms.fsphere, ms.cell_start, ms.cell_tris, poses.rot, walls.gap, h, c_w,
        walls.table, float(gravity[0]), float(gravity[1]), float(gravity[2]), scale, values, planes, error,
    )
    # fmt: on
    # a cell whose map misses the faces' terms by more than MAP_TOLERANCE is integrated face by face
    good = error <= MAP_TOLERANCE
    kind[mapped[~good]] = CELL_FACES
    brick = np.full(kind.shape[0], -1, dtype=np.int32)
    brick[mapped[good]] = np.arange(int(good.sum()), dtype=np.int32)
    return MeshCells(
        kind=kind,
        brick=brick,
        values=np.ascontiguousarray(values[good]),
        plane=np.ascontiguousarray(planes[good]),
    )


@njit(cache=True, inline="always")
def _cell_of(cell_base, grid_dims, c):
    """The solid of the global cell c, and the cell's (ix, iy, iz) in its grid."""
    s = 0
    while cell_base[s + 1] <= c:
        s += 1
    k = c - cell_base[s]
    nx, ny = grid_dims[s, 0], grid_dims[s, 1]
    return s, k % nx, (k // nx) % ny, k // (nx * ny)


@njit(cache=True, inline="always")
def _box_gap2(lo, cell, px, py, pz):
    """The squared distance from the point p to the box [lo, lo + cell]^3."""
    g = 0.0
    for ax, v in enumerate((px, py, pz)):
        u = max(lo[ax] - v, 0.0, v - lo[ax] - cell)
        g += u * u
    return g


@njit(cache=True, parallel=True)
def _cell_kinds(
    cell_base,
    grid_origin,
    grid_cell,
    grid_dims,
    cell_start,
    cell_tris,
    tri,
    fnormal,
    fsphere,
    einner,
    esmooth,
    static,
    reach,
):
    n = cell_start.shape[0] - 1
    kind = np.zeros(n, dtype=np.int8)
    for c in prange(n):
        s, ix, iy, iz = _cell_of(cell_base, grid_dims, c)
        cs = grid_cell[s]
        lo = (grid_origin[s, 0] + ix * cs, grid_origin[s, 1] + iy * cs, grid_origin[s, 2] + iz * cs)
        first = -1
        plane = True  # one plane of the faces within reach, no edge of its outline within reach
        smooth = True  # no edge within reach but smooth ones
        for k in range(cell_start[c], cell_start[c + 1]):
            f = cell_tris[k]
            sp = fsphere[f]
            if _box_gap2(lo, cs, sp[0], sp[1], sp[2]) >= (reach + sp[3]) ** 2:
                continue  # no point of the cell is within reach of the face
            if first < 0:
                first = f
            else:
                dot = (
                    fnormal[f, 0] * fnormal[first, 0]
                    + fnormal[f, 1] * fnormal[first, 1]
                    + fnormal[f, 2] * fnormal[first, 2]
                )
                off = (
                    (tri[f, 0, 0] - tri[first, 0, 0]) * fnormal[first, 0]
                    + (tri[f, 0, 1] - tri[first, 0, 1]) * fnormal[first, 1]
                    + (tri[f, 0, 2] - tri[first, 0, 2]) * fnormal[first, 2]
                )
                if dot <= COPLANAR_DOT or abs(off) > 1e-9 * reach:
                    plane = False
            for e in range(3):
                if einner[f, e]:
                    continue
                # the edge within reach of the cell (its bounding sphere's, conservatively)
                a0, a1 = tri[f, e], tri[f, (e + 1) % 3]
                mx, my, mz = 0.5 * (a0[0] + a1[0]), 0.5 * (a0[1] + a1[1]), 0.5 * (a0[2] + a1[2])
                half = 0.5 * np.sqrt((a1[0] - a0[0]) ** 2 + (a1[1] - a0[1]) ** 2 + (a1[2] - a0[2]) ** 2)
                if _box_gap2(lo, cs, mx, my, mz) >= (reach + half) ** 2:
                    continue
                plane = False
                if not esmooth[f, e]:
                    smooth = False
        if first < 0 or plane:
            kind[c] = CELL_PLANE  # (no face within reach: the query finds none, nothing to do)
        elif smooth and static[s]:
            kind[c] = CELL_MAP
    return kind


@njit(cache=True, parallel=True, fastmath=True)
def _build_bricks(
    mapped,
    cell_base,
    grid_origin,
    grid_cell,
    grid_dims,
    tri,
    fnormal,
    enormal,
    vnormal,
    einner,
    fsphere,
    cell_start,
    cell_tris,
    prot,
    gap,
    h,
    c_w,
    table,
    gx,
    gy,
    gz,
    scale,
    values,
    planes,
    error,
):
    m1 = MAP_NODES + 1
    for b in prange(mapped.shape[0]):
        c = mapped[b]
        s, ix, iy, iz = _cell_of(cell_base, grid_dims, c)
        cs = grid_cell[s]
        step = cs / MAP_NODES
        # the cell's plane: that of the face nearest its centre
        mx = grid_origin[s, 0] + (ix + 0.5) * cs
        my = grid_origin[s, 1] + (iy + 0.5) * cs
        mz = grid_origin[s, 2] + (iz + 0.5) * cs
        found, _, _, _, _, _, _, _, f0, _ = _reach_query(
            tri, fnormal, enormal, vnormal, fsphere, cell_start, cell_tris, c, mx, my, mz, h + gap + cs
        )
        pn = planes[b]
        if found:
            pn[0], pn[1], pn[2] = fnormal[f0, 0], fnormal[f0, 1], fnormal[f0, 2]
            pn[3] = pn[0] * tri[f0, 0, 0] + pn[1] * tri[f0, 0, 1] + pn[2] * tri[f0, 0, 2]
        else:  # no face near: a plane out of reach
            pn[2] = 1.0
            pn[3] = mz + 4.0 * (h + gap + cs)
        for node in range(m1 * m1 * m1):
            lx = grid_origin[s, 0] + ix * cs + (node % m1) * step
            ly = grid_origin[s, 1] + iy * cs + ((node // m1) % m1) * step
            lz = grid_origin[s, 2] + iz * cs + (node // (m1 * m1)) * step
            # fmt: off
            rest = _curvature_at(
                tri, fnormal, einner, fsphere, cell_start, cell_tris, c, prot[s], pn, lx, ly, lz, gap, h, c_w,
                table, gx, gy, gz, cs,
            )
            # fmt: on
            for t in range(MAP_TERMS):
                values[b, node, t] = rest[t]
        # the map against the faces at the centres of the brick's MAP_NODES^3 sub-cubes, where
        # trilinear interpolation is farthest from its nodes: the largest error on each group's
        # scale (A, the hydrostatic part, the matrix)
        worst = 0.0
        for sub in range(MAP_NODES**3):
            fx = ((sub % MAP_NODES) + 0.5) / MAP_NODES
            fy = (((sub // MAP_NODES) % MAP_NODES) + 0.5) / MAP_NODES
            fz = ((sub // (MAP_NODES * MAP_NODES)) + 0.5) / MAP_NODES
            lx = grid_origin[s, 0] + (ix + fx) * cs
            ly = grid_origin[s, 1] + (iy + fy) * cs
            lz = grid_origin[s, 2] + (iz + fz) * cs
            found, _, _, _, _, _, _, dist, _, outside = _reach_query(
                tri, fnormal, enormal, vnormal, fsphere, cell_start, cell_tris, c, lx, ly, lz, h + gap
            )
            if not found or not outside or dist - gap >= h:
                continue  # where no particle takes the solid's terms (near_solids)
            # fmt: off
            rest = _curvature_at(
                tri, fnormal, einner, fsphere, cell_start, cell_tris, c, prot[s], pn, lx, ly, lz, gap, h, c_w,
                table, gx, gy, gz, 0.0,
            )
            # fmt: on
            r = _brick_terms(values, b, fx, fy, fz)
            for t in range(MAP_TERMS):
                g = 0 if t < 3 else (1 if t < 6 else 2)
                worst = max(worst, abs(r[t] - rest[t]) / scale[g])
        error[b] = worst


@njit(cache=True, fastmath=True)
def _curvature_at(
    tri,
    fnormal,
    einner,
    fsphere,
    cell_start,
    cell_tris,
    c,
    rot,
    pn,
    lx,
    ly,
    lz,
    gap,
    h,
    c_w,
    table,
    gx,
    gy,
    gz,
    behind,
):
    """What a mapped cell's map holds at the local point (lx, ly, lz): the faces' terms less its
    plane pn's (_face_terms, _fixed_plane_terms, the T-terms taken up to `behind` behind each
    plane). One function for the nodes and the check, so that numba compiles the faces' loop once."""
    # fmt: off
    terms = _face_terms(
        tri, fnormal, einner, fsphere, cell_start, cell_tris, c, rot, lx, ly, lz, gap, h, c_w, table, gx, gy,
        gz, behind,
    )
    # fmt: on
    plane = _fixed_plane_terms(pn, lx, ly, lz, rot, gap, h, c_w, table, gx, gy, gz, behind)
    return (
        terms[0] - plane[0],
        terms[1] - plane[1],
        terms[2] - plane[2],
        terms[3] - plane[3],
        terms[4] - plane[4],
        terms[5] - plane[5],
        terms[6] - plane[6],
        terms[7] - plane[7],
        terms[8] - plane[8],
        terms[9] - plane[9],
        terms[10] - plane[10],
        terms[11] - plane[11],
    )


@njit(cache=True, fastmath=True, inline="always")
def _brick_terms(values, b, fx, fy, fz):
    """A mapped cell's interpolated terms at (fx, fy, fz) in [0, 1]^3 across it, trilinear between
    the nodes of its brick b."""
    m = MAP_NODES
    ux = min(max(fx, 0.0), 1.0) * m
    uy = min(max(fy, 0.0), 1.0) * m
    uz = min(max(fz, 0.0), 1.0) * m
    ix = min(int(ux), m - 1)
    iy = min(int(uy), m - 1)
    iz = min(int(uz), m - 1)
    wx, wy, wz = ux - ix, uy - iy, uz - iz
    m1 = m + 1
    r0 = ix + m1 * (iy + m1 * iz)
    t0 = t1 = t2 = t3 = t4 = t5 = t6 = t7 = t8 = t9 = t10 = t11 = 0.0
    for corner in range(8):
        dx = corner & 1
        dy = (corner >> 1) & 1
        dz = corner >> 2
        w = (wx if dx else 1.0 - wx) * (wy if dy else 1.0 - wy) * (wz if dz else 1.0 - wz)
        v = values[b, r0 + dx + m1 * (dy + m1 * dz)]
        t0 += w * v[0]
        t1 += w * v[1]
        t2 += w * v[2]
        t3 += w * v[3]
        t4 += w * v[4]
        t5 += w * v[5]
        t6 += w * v[6]
        t7 += w * v[7]
        t8 += w * v[8]
        t9 += w * v[9]
        t10 += w * v[10]
        t11 += w * v[11]
    return t0, t1, t2, t3, t4, t5, t6, t7, t8, t9, t10, t11


@njit(cache=True, fastmath=True, inline="always")
def _plane_terms(qx, qy, qz, nx, ny, nz, dist, outside, lx, ly, lz, rot, gap, h, c_w, table, gx, gy, gz):
    """The terms a point (lx, ly, lz) takes from one plane through its closest point q on the
    solid (_reach_query's, at dist, outside or not), facing it: along the direction from q to the
    point (the pseudo-normal n where the point is on the surface). A CELL_PLANE cell's terms: the
    faces' sum there, in closed form."""
    # the signed distance to the plane moved the walls' gap towards the water (_face_terms' df)
    df = dist - gap if outside else -dist - gap
    if dist > 1e-6 * h:
        inv = (1.0 if outside else -1.0) / dist
        nx, ny, nz = (lx - qx) * inv, (ly - qy) * inv, (lz - qz) * inv
    return _plane_at(df, nx, ny, nz, rot, h, c_w, table, gx, gy, gz, 0.0)


@njit(cache=True, fastmath=True, inline="always")
def _fixed_plane_terms(pn, lx, ly, lz, rot, gap, h, c_w, table, gx, gy, gz, behind):
    """The terms of the plane pn (4,: unit normal, local frame, and offset n . a of a point a on it)
    at the local point (lx, ly, lz), as a face of it with the foot inside would give them: a
    mapped cell's base, the same plane at every point of the cell, so that what the map holds
    varies smoothly across it (a closest point's plane would turn abruptly at a concave fold)."""
    df = pn[0] * lx + pn[1] * ly + pn[2] * lz - pn[3] - gap
    return _plane_at(df, pn[0], pn[1], pn[2], rot, h, c_w, table, gx, gy, gz, behind)


@njit(cache=True, fastmath=True, inline="always")
def _plane_at(df, nx, ny, nz, rot, h, c_w, table, gx, gy, gz, behind):
    """A plane's terms at signed distance df (less the walls' gap) from it, its unit normal n in
    the solid's frame turned into the world's by rot: A(|df|) n, and where the point stands in
    front of it (df > -behind) the hydrostatic part and the matrix, T_n n n^T, as _face_terms sums
    them over the plane's faces."""
    ad = abs(df)
    if ad >= h:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    wnx = rot[0, 0] * nx + rot[0, 1] * ny + rot[0, 2] * nz
    wny = rot[1, 0] * nx + rot[1, 1] * ny + rot[1, 2] * nz
    wnz = rot[2, 0] * nx + rot[2, 1] * ny + rot[2, 2] * nz
    a = 2.0 * np.pi * (_p_wendland(h, h, c_w) - _p_wendland(ad, h, c_w))
    ax, ay, az = a * wnx, a * wny, a * wnz
    if df <= -behind:
        return ax, ay, az, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    aw, _, tn, _, _ = _wall_lookup(table, df, h)
    if aw <= 0.0:
        return ax, ay, az, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    t = tn * a / aw
    gn = t * (gx * wnx + gy * wny + gz * wnz)
    # fmt: off
    return (
        ax, ay, az, gn * wnx, gn * wny, gn * wnz, t * wnx * wnx, t * wny * wny, t * wnz * wnz, t * wnx * wny,
        t * wnx * wnz, t * wny * wnz,
    )
    # fmt: on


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
    cells: MeshCells | None = None,
) -> None:
    """Fill `near`: every particle's terms of the active mesh solids (active (S,) bool) within h
    in front of walls.gap: the closest point, the face integrals, the solids' share of its
    concentration and the gate (from its last concentration fluid_conc and the walls' share).
    cells (build_mesh_cells) says how each bucket cell's particles find their terms; None: face by
    face everywhere."""
    from tsim.sim.sph.kernels import wendland_constants

    c_w, _ = wendland_constants(h)
    kc = faces_only(ms.cell_start.shape[0] - 1) if cells is None else cells
    # fmt: off
    _near_solids(
        x, walls.lo, walls.hi, walls.closed, walls.period, walls.table, walls.gap, ms.tri, ms.fnormal,
        ms.enormal, ms.vnormal, ms.face_base, ms.grid_origin, ms.grid_cell, ms.grid_dims, ms.cell_base,
        ms.cell_start, ms.cell_tris, ms.einner, ms.fsphere, poses.rot, poses.pos, poses.aabb, active, h,
        c_w, float(gravity[0]), float(gravity[1]), float(gravity[2]), fluid_conc, kc.kind, kc.brick,
        kc.values, kc.plane, *near,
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
    cell_kind,
    cell_brick,
    cell_values,
    cell_plane,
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
            kind = cell_kind[c]
            if kind == CELL_FACES:
                # fmt: off
                ax, ay, az, hx, hy, hz, txx, tyy, tzz, txy, txz, tyz = _face_terms(
                    tri, fnormal, einner, fsphere, cell_start, cell_tris, c, rot, lx, ly, lz, gap, h, c_w,
                    table, gx, gy, gz, 0.0,
                )
                # fmt: on
            elif kind == CELL_PLANE:
                # one plane, its outline out of reach: its terms through the closest point
                # fmt: off
                ax, ay, az, hx, hy, hz, txx, tyy, tzz, txy, txz, tyz = _plane_terms(
                    qx, qy, qz, nx, ny, nz, dist, outside, lx, ly, lz, rot, gap, h, c_w, table, gx, gy, gz
                )
                # fmt: on
            else:
                # a gently curved surface: the cell's plane's terms, and what the curvature adds
                # interpolated across the cell from its brick
                bk = cell_brick[c]
                # fmt: off
                ax, ay, az, hx, hy, hz, txx, tyy, tzz, txy, txz, tyz = _fixed_plane_terms(
                    cell_plane[bk], lx, ly, lz, rot, gap, h, c_w, table, gx, gy, gz, 0.0
                )
                r = _brick_terms(
                    cell_values, bk, (lx - o[0]) / cell - ix, (ly - o[1]) / cell - iy, (lz - o[2]) / cell - iz
                )
                # fmt: on
                ax, ay, az = ax + r[0], ay + r[1], az + r[2]
                hx, hy, hz = hx + r[3], hy + r[4], hz + r[5]
                txx, tyy, tzz = txx + r[6], tyy + r[7], tzz + r[8]
                txy, txz, tyz = txy + r[9], txz + r[10], tyz + r[11]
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
