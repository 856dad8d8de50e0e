"""The solids' closest-point queries (numba, bucket grid) on posed bodies against the brute force.

A box and a torus (non-convex, watertight) are prepared and packed into one table as the solver
packs them, then turned and moved as Bullet would pose two bodies (x_world = R x_local + t).
For points near the surface, on both sides, the numba query (mesh_query in the local frame, and
project_solids from world points, its world <-> local transforms included) must give the closest
point, distance and normal of closest_point_reference transformed to the world.
"""

from dataclasses import dataclass

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from tsim.sim.geometry import box_mesh, closest_point_reference, prepare_surface
from tsim.sim.sph.boundary import MeshSolids, Poses, Walls, empty_slots, mesh_query, project_solids

# m: the bucket grid's margin and the contact distance r, one value as in the solver (both are
# params.wall_distance there)
MARGIN = 0.03
# Tolerance. Both sides evaluate the same closest-point formulas (Ericson 2005, sec. 5.1.5) in a
# different order, and the numba side works on R^T (x - t) of a world point |x| < 3 m, then turns
# its answer back: each adds a few ulps of 3 m (measured: closest points and distances within
# 9e-16 m). TOL leaves a factor 1000 above that and is far below anything geometric (the smallest
# feature here is the torus tube, 0.1 m). Pseudo-normals are read from the same tables and turned
# by the same R: exact. The outward direction (x - q) / |x - q| of a point at distance d carries
# the error of x - q divided by d (d >= 1e-4 MARGIN here): TOL / d, and the pushed-out point
# q + r n that times r more.
TOL = 1e-12  # m
# a barycentric weight below this puts the reference's closest point on an edge or vertex
# (the reference computes those points as a + w (b - a): the third weight is round-off, ~1e-16)
ON_FEATURE = 1e-9

SOLIDS = {
    # name: (mesh in its body frame, rotation, translation); the two placed ~4 m apart, so
    # that no point near one lies in the other's world AABB
    "box": (
        box_mesh((-0.2, -0.1, -0.15), (0.25, 0.12, 0.15)),
        Rotation.from_euler("zyx", [37.0, -52.0, 115.0], degrees=True),
        np.array([1.3, -0.7, 0.45]),
    ),
    "torus": (
        trimesh.creation.torus(
            major_radius=0.3, minor_radius=0.1, major_sections=32, minor_sections=16
        ).apply_translation((0.05, -0.02, 0.01)),
        Rotation.from_rotvec([0.9, -1.7, 0.4]),
        np.array([-2.1, 1.6, 0.8]),
    ),
}

# a unit vector turned by a rotation matrix, computed two ways: 1e-16 apart (four units of the last
# place, 4.4e-16, bounds it with room)
NORMAL_ROUNDOFF = 4.0 * np.finfo(np.float64).eps

# their ids in the surface table (in the solver the walls are 0 and the terrain 1 when present)
SURFACE_IDS = [2, 5]


def assert_rows_close(actual: np.ndarray, desired: np.ndarray, tol) -> None:
    """Every row of actual within tol (scalar or per row) of desired, in the max norm."""
    err = np.abs(np.asarray(actual) - np.asarray(desired)).reshape(len(desired), -1).max(axis=1)
    bad = np.flatnonzero(err > tol)
    assert bad.size == 0, f"{bad.size} rows off, e.g. row {bad[:1]}: error {err[bad[:1]]} > tolerance"


def pack_solids(surfaces: list, ids: list[int]) -> MeshSolids:
    """The set-up's packing of prepared surfaces into the boundary hot loop's table."""
    from tsim.sim.world import concat_surfaces

    return concat_surfaces(surfaces, ids)


def world_aabbs(surfaces: list, rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """(S,2,3) world bounds of each posed solid inflated by the contact distance (the broad phase)."""
    out = np.zeros((len(surfaces), 2, 3))
    for s, surf in enumerate(surfaces):
        b = surf.bounds
        corners = np.array([[b[i][0], b[j][1], b[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        w = corners @ rot[s].T + pos[s]
        out[s] = w.min(axis=0) - 1.01 * MARGIN, w.max(axis=0) + 1.01 * MARGIN
    return out


@dataclass(frozen=True)
class Posed:
    """The solids as the solver holds them: prepared, packed, posed."""

    surfaces: dict  # name -> SolidSurface, body frame
    ms: MeshSolids  # the packed table, solid s = index[name]
    poses: Poses
    index: dict  # name -> solid index in ms and poses


@pytest.fixture(scope="module")
def posed() -> Posed:
    surfaces = [prepare_surface(name, mesh, margin=MARGIN) for name, (mesh, _, _) in SOLIDS.items()]
    rot = np.stack([r.as_matrix() for _, r, _ in SOLIDS.values()])
    pos = np.stack([t for _, _, t in SOLIDS.values()])
    return Posed(
        surfaces=dict(zip(SOLIDS, surfaces, strict=True)),
        ms=pack_solids(surfaces, SURFACE_IDS),
        poses=Poses(rot=rot, pos=pos, aabb=world_aabbs(surfaces, rot, pos)),
        index={name: s for s, name in enumerate(SOLIDS)},
    )


def near_points(mesh: trimesh.Trimesh, seed: int) -> np.ndarray:
    """Body-frame points within MARGIN of the surface, on both sides: off faces along their
    normal, and off vertices and edge midpoints in any direction (their corner and edge regions)."""
    rng = np.random.default_rng(seed)
    on_face, face = trimesh.sample.sample_surface(mesh, 1200, seed=seed)
    depth = rng.uniform(0.05, 0.95, len(face)) * MARGIN * rng.choice([-1.0, 1.0], len(face))
    off_face = on_face + depth[:, None] * mesh.face_normals[face]
    corners = np.concatenate([mesh.vertices, mesh.vertices[mesh.edges_unique].mean(axis=1)])
    corners = np.repeat(corners, max(1, 1200 // len(corners)), axis=0)  # the box has but 26
    direction = rng.standard_normal(corners.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    off_corner = corners + rng.uniform(0.05, 0.95, (len(corners), 1)) * MARGIN * direction
    return np.concatenate([off_face, off_corner])


@dataclass(frozen=True)
class Closest:
    """Closest surface points of P query points, body frame."""

    found: np.ndarray  # (P,) bool, a triangle within the bucket margin (always, for the reference)
    point: np.ndarray  # (P,3) m
    dist: np.ndarray  # (P,) m
    normal: np.ndarray  # (P,3) pseudo-normal of the closest feature (face, edge or vertex)
    face: np.ndarray  # (P,) int64, face id in the solid's own numbering
    outside: np.ndarray  # (P,) bool, the point on the outer side of that feature


def reference(surface, points: np.ndarray) -> tuple[Closest, np.ndarray]:
    """closest_point_reference, with the pseudo-normal of the feature its closest point lies on
    (from the point's barycentric weights in its face); and whether that is a face's inside (P,)."""
    point, dist, face = closest_point_reference(surface, points)
    weight = trimesh.triangles.points_to_barycentric(surface.vertices[surface.faces[face]], point)
    weight = weight > ON_FEATURE  # (P,3): the corners the point leans on
    normal = surface.face_normals[face].copy()
    for k in range(3):
        on_edge = weight[:, k] & weight[:, (k + 1) % 3] & ~weight[:, (k + 2) % 3]  # edge v_k -> v_k+1
        normal[on_edge] = surface.edge_normals[face[on_edge], k]
        on_vertex = weight[:, k] & ~weight[:, (k + 1) % 3] & ~weight[:, (k + 2) % 3]
        normal[on_vertex] = surface.vertex_normals[surface.faces[face[on_vertex], k]]
    outside = np.einsum("ij,ij->i", points - point, normal) >= 0.0
    found = np.ones(len(points), dtype=bool)
    return Closest(found, point, dist, normal, face, outside), weight.all(axis=1)


def numba_query(ms: MeshSolids, s: int, local: np.ndarray) -> Closest:
    """mesh_query of solid s at every body-frame point."""
    rows = [mesh_query(ms, s, *p) for p in local]
    return Closest(
        found=np.array([r[0] for r in rows]),
        point=np.array([r[1:4] for r in rows]),
        normal=np.array([r[4:7] for r in rows]),
        dist=np.array([r[7] for r in rows]),
        face=np.array([r[8] for r in rows]) - ms.face_base[s],
        outside=np.array([r[9] for r in rows]),
    )


@pytest.mark.parametrize("name", list(SOLIDS))
def test_mesh_query_matches_reference_near_the_surface(posed, name) -> None:
    s, surf = posed.index[name], posed.surfaces[name]
    rot, pos = posed.poses.rot[s], posed.poses.pos[s]
    body = near_points(SOLIDS[name][0], seed=5 + s)
    world = body @ rot.T + pos
    local = (world - pos) @ rot  # R^T (x - t), as project_solids turns a particle into the body frame

    ref, in_face = reference(surf, body)
    assert ref.dist.max() < MARGIN and ref.dist.min() > 1e-4 * MARGIN
    assert 0.3 < ref.outside.mean() < 0.7  # both sides really sampled
    assert (~in_face).sum() > 50  # and edge and corner regions, where the pseudo-normals differ

    got = numba_query(posed.ms, s, local)
    assert got.found.all()  # every point within the margin finds its triangle (the grid's contract)
    assert_rows_close(got.point @ rot.T + pos, ref.point @ rot.T + pos, TOL)
    assert_rows_close(got.dist, ref.dist, TOL)
    assert_rows_close(got.normal @ rot.T, ref.normal @ rot.T, 0.0)  # the same feature's pseudo-normal
    np.testing.assert_array_equal(got.outside, ref.outside)
    # the face, where the closest point lies inside one (on an edge or corner any sharing face will do)
    np.testing.assert_array_equal(got.face[in_face], ref.face[in_face])


@pytest.mark.parametrize("name", list(SOLIDS))
def test_mesh_query_anywhere_in_the_grid_keeps_its_contract(posed, name) -> None:
    # deep inside and farther out than the margin the query may miss the true closest triangle
    # (the grid lists only those within the margin): what it returns is then no closer than it
    s, surf = posed.index[name], posed.surfaces[name]
    rng = np.random.default_rng(17 + s)
    body = rng.uniform(surf.bounds[0] - 2 * MARGIN, surf.bounds[1] + 2 * MARGIN, (1500, 3))
    ref, _ = reference(surf, body)
    got = numba_query(posed.ms, s, body)
    near = ref.dist < MARGIN
    far = got.found & ~near
    assert near.sum() > 100 and (~near).sum() > 100
    assert got.found[near].all()
    assert_rows_close(got.point[near], ref.point[near], TOL)
    assert_rows_close(got.dist[near], ref.dist[near], TOL)
    assert np.all(got.dist[far] >= ref.dist[far] - TOL)
    assert_rows_close(np.linalg.norm(got.point - body, axis=1)[got.found], got.dist[got.found], TOL)


def test_project_solids_pushes_world_points_to_the_posed_reference(posed) -> None:
    # every point within r of a posed solid (or inside it) goes to q + r n of the reference in the
    # world, n the outward direction (x - q) / |x - q| outside and the pseudo-normal inside; the
    # contact slot holds the world point q and that normal, the impulse -dx (jscale = 1)
    world, expect_x, expect_q, expect_n, tol_n, face = [], [], [], [], [], []
    for name, (mesh, _, _) in SOLIDS.items():
        s = posed.index[name]
        rot, pos = posed.poses.rot[s], posed.poses.pos[s]
        body = near_points(mesh, seed=31 + s)
        ref, in_face = reference(posed.surfaces[name], body)
        c, d, outside = ref.point, ref.dist, ref.outside
        n = np.where(outside[:, None], (body - c) / d[:, None], ref.normal)
        world.append(body @ rot.T + pos)
        expect_x.append((c + MARGIN * n) @ rot.T + pos)
        expect_q.append(c @ rot.T + pos)
        expect_n.append(n @ rot.T)
        # outside, the direction to the point carries the point's error over its distance; inside,
        # the pseudo-normal is exact but for its rotation into the world, a few units in the last
        # place of a unit vector (numba's fused multiply-adds against numpy's matmul)
        tol_n.append(np.where(outside, TOL / d, NORMAL_ROUNDOFF))
        face.append(np.where(in_face, ref.face, -1))
    xp = np.ascontiguousarray(np.concatenate(world))
    x0 = xp.copy()
    walls = Walls(lo=np.zeros(3), hi=np.zeros(3), surface=-1, closed=np.zeros(5, dtype=np.bool_))
    slots = empty_slots(len(xp))
    project_solids(xp, walls, posed.ms, posed.poses, MARGIN, np.ones(len(xp)), slots)

    tol_n = np.concatenate(tol_n)
    np.testing.assert_array_equal(slots.count, 1)  # one contact each: the solids are far apart
    assert_rows_close(slots.point[:, 0], np.concatenate(expect_q), TOL)
    assert_rows_close(slots.normal[:, 0], np.concatenate(expect_n), tol_n)
    assert_rows_close(xp, np.concatenate(expect_x), TOL + MARGIN * tol_n)
    assert_rows_close(slots.impulse[:, 0], x0 - xp, TOL)
    solid = np.repeat(np.arange(len(SOLIDS)), [len(w) for w in world])
    np.testing.assert_array_equal(slots.key[:, 0, 0], np.array(SURFACE_IDS)[solid])
    face = np.concatenate(face)
    np.testing.assert_array_equal(slots.key[face >= 0, 0, 1], face[face >= 0])  # solid's own numbering
