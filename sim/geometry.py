"""Triangle meshes of solids: loading, validation and a bucket grid for particle contact."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from numba import njit

__all__ = [
    "MESH_SUFFIXES",
    "SolidSurface",
    "box_mesh",
    "closest_point_reference",
    "load_mesh",
    "prepare_surface",
]

# File formats read through trimesh (GLTF is accepted with GLB; its buffers must sit beside it).
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")
# The most faces a mesh may have: the coast sample's terrain has 2,400; a 2-million-face mesh took
# 38 s and 3.8 GB to prepare. Files larger than MAX_MESH_FACES * _BYTES_PER_FACE_MAX are refused
# before reading (ASCII OBJ spends ~60 bytes a face with its vertices, binary STL 50).
MAX_MESH_FACES = 1_000_000
_BYTES_PER_FACE_MAX = 120


def _check_mesh_size(p: Path, where: str) -> None:
    """SceneError for a mesh file too large to be taken (cheap: the size, an STL's face count)."""
    size = p.stat().st_size
    if size > MAX_MESH_FACES * _BYTES_PER_FACE_MAX:
        msg = (
            f"{where} is {size / 1e6:.0f} MB: expected a mesh of at most {MAX_MESH_FACES:,} faces "
            f"(about {MAX_MESH_FACES * _BYTES_PER_FACE_MAX / 1e6:.0f} MB); simplify it"
        )
        raise _scene_error(msg)
    if p.suffix.lower() == ".stl" and size >= 84:
        with open(p, "rb") as f:
            head = f.read(84)
        n = int.from_bytes(head[80:84], "little")
        if not head.lstrip().startswith(b"solid") and n > MAX_MESH_FACES:
            msg = f"{where} has {n:,} faces: expected at most {MAX_MESH_FACES:,}; simplify it"
            raise _scene_error(msg)


def _scene_error(msg: str) -> ValueError:
    # Imported lazily so that sim.scene may import this module without an import cycle.
    from tsim.sim.scene import SceneError

    return SceneError(msg)


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------


def _edge_use_counts(mesh: trimesh.Trimesh) -> tuple[int, int]:
    """(boundary edges used by 1 face, non-manifold edges used by > 2 faces) of a mesh."""
    if len(mesh.faces) == 0:
        return 0, 0
    _, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    return int(np.count_nonzero(counts == 1)), int(np.count_nonzero(counts > 2))


def load_mesh(
    path,
    *,
    key: str,
    scale: float = 1.0,
    offset=(0.0, 0.0, 0.0),
    dock: bool = False,
    require_watertight: bool,
) -> trimesh.Trimesh:
    """Load a triangle mesh (OBJ, STL, PLY, GLB, OFF), clean it and place it in the world.

    Order of operations: uniform ``scale``; if ``dock``, translate so the AABB min corner is at
    the origin (the paper docks its terrain this way); then translate by ``offset``.
    Cleaning: degenerate (zero-area) faces removed, duplicate vertices merged, unreferenced
    vertices dropped. Watertight meshes get consistent outward winding (trimesh.repair.fix_normals)
    and must enclose a positive volume. Open meshes get a consistent winding oriented so the
    area-weighted mean normal points +z (a heightfield terrain seen from above, facing the fluid).
    Every error is a SceneError naming ``key`` (e.g. ``structure[0].mesh``) and the file.
    """
    p = Path(path)
    where = f"{key}: mesh file '{p}'"
    if not p.is_file():
        msg = f"{where} does not exist or is not a file"
        raise _scene_error(msg)
    if p.suffix.lower() not in MESH_SUFFIXES:
        msg = f"{where} has unsupported format '{p.suffix}'; expected one of {', '.join(MESH_SUFFIXES)}"
        raise _scene_error(msg)
    scale = float(scale)
    if not np.isfinite(scale) or scale <= 0.0:
        msg = f"{key}: scale must be a positive finite number, got {scale}"
        raise _scene_error(msg)
    offset = np.asarray(offset, dtype=np.float64)
    if offset.shape != (3,) or not np.all(np.isfinite(offset)):
        msg = f"{key}: offset must be 3 finite numbers, got {offset.tolist()}"
        raise _scene_error(msg)

    _check_mesh_size(p, where)
    try:
        loaded = trimesh.load(p, force="mesh")
    except Exception as exc:  # trimesh raises many exception types for unreadable input
        msg = f"{where} could not be read as a triangle mesh: {exc}"
        raise _scene_error(msg) from exc
    if isinstance(loaded, trimesh.Scene):  # several geometries: concatenate them in world pose
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        loaded = trimesh.util.concatenate(geoms) if geoms else trimesh.Trimesh()
    if not isinstance(loaded, trimesh.Trimesh):
        msg = f"{where} holds no triangle faces (got {type(loaded).__name__})"
        raise _scene_error(msg)
    mesh = trimesh.Trimesh(
        vertices=np.asarray(loaded.vertices, dtype=np.float64),
        faces=np.asarray(loaded.faces, dtype=np.int64).reshape(-1, 3),
        process=False,
    )
    if len(mesh.faces) == 0:
        msg = f"{where} is empty or unreadable: it contains no triangle faces"
        raise _scene_error(msg)
    if len(mesh.faces) > MAX_MESH_FACES:
        msg = f"{where} has {len(mesh.faces):,} faces: expected at most {MAX_MESH_FACES:,}; simplify it"
        raise _scene_error(msg)
    if not np.all(np.isfinite(mesh.vertices)):
        msg = f"{where} has non-finite vertex coordinates"
        raise _scene_error(msg)

    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        msg = f"{where} has only degenerate (zero-area) faces"
        raise _scene_error(msg)

    if mesh.is_watertight:
        trimesh.repair.fix_normals(mesh)  # consistent winding, then outward (positive volume)
        if not mesh.volume > 0.0:
            msg = f"{where} is closed but encloses no positive volume (volume {mesh.volume:g})"
            raise _scene_error(msg)
    elif require_watertight:
        n_open, n_nonmanifold = _edge_use_counts(mesh)
        msg = (
            f"{where} must be watertight (a closed solid) but has {n_open} boundary edges "
            f"and {n_nonmanifold} non-manifold edges; close the holes and remove inner faces "
            f"(e.g. Blender: Select > All by Trait > Non Manifold, then Fill, or "
            f"trimesh.repair.fill_holes / MeshLab 'Close Holes')"
        )
        raise _scene_error(msg)
    else:
        trimesh.repair.fix_winding(mesh)
        area_normal = (mesh.face_normals * mesh.area_faces[:, None]).sum(axis=0)
        if area_normal[2] < 0.0:  # (Trimesh.invert() can leave stale cached normals)
            mesh.faces = np.ascontiguousarray(mesh.faces[:, ::-1])

    mesh.apply_scale(scale)
    if dock:
        mesh.apply_translation(-mesh.bounds[0])
    mesh.apply_translation(offset)
    return mesh


def box_mesh(lo, hi) -> trimesh.Trimesh:
    """Axis-aligned box [lo, hi] as 12 triangles, watertight, normals outward."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    if lo.shape != (3,) or hi.shape != (3,) or not np.all(hi > lo):
        msg = f"box needs lo < hi componentwise, got lo={lo.tolist()} hi={hi.tolist()}"
        raise ValueError(msg)
    mesh = trimesh.creation.box(extents=hi - lo)
    mesh.apply_translation(0.5 * (lo + hi))
    return mesh


# --------------------------------------------------------------------------------------------
# Surface prepared for closest-feature queries
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SolidSurface:
    """A triangle mesh in its own (local) frame, ready for closest-feature queries.

    Inside/outside of a point p with closest point c on feature X (face, edge or vertex) follows
    sign((p - c) . n_X) with n_X the feature's pseudo-normal (Baerentzen & Aanaes 2005, IEEE TVCG
    11(3) 243-253); exact for closed, consistently oriented meshes.

    Bucket grid contract: triangle t is listed in every cell overlapping its AABB inflated by
    ``margin``, and the grid covers the mesh AABB inflated by ``margin``. Hence any point within
    ``margin`` of t finds t in the list of its own cell (``cell_index``), and a point outside the
    grid is farther than ``margin`` from every triangle. Arrays are read-only.
    """

    name: str
    vertices: np.ndarray  # (V,3) float64, local frame, m
    faces: np.ndarray  # (F,3) int32, counter-clockwise seen from outside
    face_normals: np.ndarray  # (F,3) float64, unit, outward
    edge_normals: np.ndarray  # (F,3,3) float64, edge k of face f: v_k -> v_(k+1)%3
    inner_edges: np.ndarray  # (F,3) bool: edge k of face f lies inside a plane of coplanar faces
    # (F,3) bool: edge k of face f joins two faces that turn by less than SMOOTH_EDGE_ANGLE (the
    # inner edges among them): a gently curved surface, as a terrain's
    smooth_edges: np.ndarray
    vertex_normals: np.ndarray  # (V,3) float64, angle-weighted pseudo-normals
    grid_origin: np.ndarray  # (3,) float64, lower corner of the bucket grid, local frame
    grid_cell: float  # bucket cell edge, m
    grid_dims: np.ndarray  # (3,) int64
    cell_start: np.ndarray  # (ncells+1,) int64 CSR offsets, cell = ix + nx*(iy + ny*iz)
    cell_tris: np.ndarray  # (M,) int32 triangle ids, ascending within a cell
    watertight: bool
    bounds: np.ndarray  # (2,3) float64 local AABB of the vertices
    margin: float = 0.0  # m, the inflation the grid was built for

    def cell_index(self, points: np.ndarray) -> np.ndarray:
        """Linear bucket index (P,) int64 of local-frame points; -1 outside the grid."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        ijk = np.floor((pts - self.grid_origin) / self.grid_cell).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < self.grid_dims), axis=1)
        nx, ny, _ = (int(d) for d in self.grid_dims)
        lin = ijk[:, 0] + nx * (ijk[:, 1] + ny * ijk[:, 2])
        return np.where(inside, lin, -1)

    def cell_triangles(self, cell: int) -> np.ndarray:
        """Triangle ids listed in one linear cell (empty for -1)."""
        if cell < 0:
            return self.cell_tris[:0]
        return self.cell_tris[self.cell_start[cell] : self.cell_start[cell + 1]]


def _unit_rows(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of v normalised, and their original norms."""
    norm = np.linalg.norm(v, axis=-1)
    safe = np.where(norm > 0.0, norm, 1.0)
    return v / safe[..., None], norm


@njit(cache=True)
def _fill_buckets(ilo, ihi, nx, ny, ncells):  # pragma: no cover - compiled
    """CSR lists of triangles per cell; triangle f covers the cell box ilo[f]..ihi[f] inclusive."""
    nf = ilo.shape[0]
    cell_start = np.zeros(ncells + 1, np.int64)
    for f in range(nf):
        for iz in range(ilo[f, 2], ihi[f, 2] + 1):
            for iy in range(ilo[f, 1], ihi[f, 1] + 1):
                row = nx * (iy + ny * iz)
                for ix in range(ilo[f, 0], ihi[f, 0] + 1):
                    cell_start[row + ix + 1] += 1
    for c in range(ncells):
        cell_start[c + 1] += cell_start[c]
    cursor = cell_start[:-1].copy()
    cell_tris = np.empty(cell_start[ncells], np.int32)
    for f in range(nf):
        for iz in range(ilo[f, 2], ihi[f, 2] + 1):
            for iy in range(ilo[f, 1], ihi[f, 1] + 1):
                row = nx * (iy + ny * iz)
                for ix in range(ilo[f, 0], ihi[f, 0] + 1):
                    c = row + ix
                    cell_tris[cursor[c]] = f
                    cursor[c] += 1
    return cell_start, cell_tris


# two faces sharing an edge are coplanar when their normals' dot product is above this: an angle
# of 1.4e-5 rad, below which the mesh terms' error of joining them (h * angle) is under 1e-6 h
COPLANAR_DOT = 1.0 - 1e-10
# two faces sharing an edge join smoothly when their normals turn by less than this, rad: the
# mesh terms' map holds what such edges add (sim.sph.mesh_terms.build_mesh_cells); sharper
# edges, a building's, are integrated face by face
SMOOTH_EDGE_ANGLE = 0.2


def _inner_edges(
    edges: np.ndarray, inverse: np.ndarray, face_normals: np.ndarray, min_dot: float = COPLANAR_DOT
) -> np.ndarray:
    """(F,3) bool: the edges that join two faces and no other whose normals' dot product is above
    min_dot (by default: coplanar faces), traversed in opposite directions (a consistently
    oriented pair). Inside a plane of such coplanar faces the mesh kernel terms need only the
    plane's outline (sim.sph.mesh_terms.face_piece)."""
    nf = face_normals.shape[0]
    count = np.bincount(inverse, minlength=int(inverse.max()) + 1)
    inner = np.zeros(3 * nf, dtype=bool)
    shared = np.flatnonzero(count[inverse] == 2)  # half-edges of edges with exactly two faces
    order = shared[np.argsort(inverse[shared], kind="stable")]
    a, b = order[0::2], order[1::2]  # the two half-edges of each such edge
    opposite = (edges[a, 0] == edges[b, 1]) & (edges[a, 1] == edges[b, 0])
    dot = np.einsum("ij,ij->i", face_normals[a // 3], face_normals[b // 3])
    ok = opposite & (dot > min_dot)
    inner[a[ok]] = True
    inner[b[ok]] = True
    return inner.reshape(nf, 3)


def _grid_dims(lo: np.ndarray, hi: np.ndarray, margin: float, cell: float) -> np.ndarray:
    # floor + 1 guarantees origin + dims*cell > hi + margin (the inflated AABB is fully covered)
    return np.floor((hi - lo + 2.0 * margin) / cell).astype(np.int64) + 1


def _triangle_cell_ranges(tri_lo, tri_hi, origin, cell, margin, dims):
    # Inflated triangle AABB -> inclusive cell ranges. A slack of 1e-6 cell absorbs rounding so
    # that a point exactly at the inflated boundary still maps into the range (conservative).
    slack = 1e-6
    ilo = np.floor((tri_lo - origin) / cell - margin / cell - slack).astype(np.int64)
    ihi = np.floor((tri_hi - origin) / cell + margin / cell + slack).astype(np.int64)
    ilo = np.clip(ilo, 0, dims - 1)
    ihi = np.clip(ihi, 0, dims - 1)
    return ilo, ihi


def prepare_surface(
    name: str,
    mesh: trimesh.Trimesh,
    *,
    margin: float,
    cell: float | None = None,
    max_cells: int = 4_000_000,
    max_entries: int = 64_000_000,
    cell_margins: float = 2.0,
) -> SolidSurface:
    """Normals, pseudo-normals and the triangle bucket grid of ``mesh`` (taken as its local frame).

    Default cell edge is ``cell_margins * margin``, enlarged until the grid has at most ``max_cells`` cells
    and the bucket lists hold at most ``max_entries`` triangle ids in total. A triangle is listed
    in every cell its inflated AABB overlaps, so a huge triangle (e.g. a 2-face ground plane)
    appears in very many cells; that is correct, only memory grows (bounded by ``max_entries``).
    An explicit ``cell`` that breaks either limit raises ValueError.
    """
    margin = float(margin)
    if not np.isfinite(margin) or margin <= 0.0:
        msg = f"{name}: margin must be a positive finite length, got {margin}"
        raise ValueError(msg)
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int32)
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        msg = f"{name}: mesh has no triangle faces"
        raise ValueError(msg)

    # Face normals from the counter-clockwise winding: n = (v1 - v0) x (v2 - v0) / |.|
    tri = vertices[faces]  # (F,3,3)
    face_normals, twice_area = _unit_rows(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    scale = max(float(np.ptp(vertices, axis=0).max()), 1e-300)
    bad = twice_area <= 1e-14 * scale * scale
    if np.any(bad):
        msg = (
            f"{name}: {int(bad.sum())} degenerate (zero-area) faces, e.g. face "
            f"{int(np.flatnonzero(bad)[0])}; clean the mesh first (load_mesh does)"
        )
        raise ValueError(msg)

    # Edge pseudo-normals: normalised sum of the normals of all faces sharing the edge (two on a
    # manifold edge; one on a boundary edge, i.e. the face's own normal; all of them on a
    # non-manifold edge). Where the sum vanishes (a folded sheet) the face's own normal is used.
    nf = len(faces)
    edges = np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2)  # (3F,2)
    _, inverse = np.unique(np.sort(edges, axis=1), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    edge_sum = np.zeros((int(inverse.max()) + 1, 3))
    np.add.at(edge_sum, inverse, np.repeat(face_normals, 3, axis=0))
    edge_normals, edge_norm = _unit_rows(edge_sum[inverse].reshape(nf, 3, 3))
    own = np.broadcast_to(face_normals[:, None, :], (nf, 3, 3))
    edge_normals = np.where((edge_norm > 1e-12)[..., None], edge_normals, own)
    inner_edges = _inner_edges(edges, inverse, face_normals)
    smooth_edges = _inner_edges(edges, inverse, face_normals, np.cos(SMOOTH_EDGE_ANGLE)) | inner_edges

    # Vertex pseudo-normals weighted by the incident angles (Baerentzen & Aanaes 2005, eq. 4).
    vertex_sum = np.zeros_like(vertices)
    for k in range(3):
        u = tri[:, (k + 1) % 3] - tri[:, k]
        w = tri[:, (k + 2) % 3] - tri[:, k]
        angle = np.arctan2(np.linalg.norm(np.cross(u, w), axis=1), np.einsum("ij,ij->i", u, w))
        np.add.at(vertex_sum, faces[:, k], angle[:, None] * face_normals)
    vertex_normals, vertex_norm = _unit_rows(vertex_sum)
    if np.any(vertex_norm <= 1e-12):  # unreferenced vertex or cancelling fan: any face normal
        fallback = np.zeros_like(vertices)
        fallback[:, 2] = 1.0
        fallback[faces[:, 0]] = face_normals
        vertex_normals = np.where((vertex_norm > 1e-12)[:, None], vertex_normals, fallback)

    # Bucket grid over the mesh AABB inflated by margin.
    used = vertices[np.unique(faces)]
    bounds = np.stack([used.min(axis=0), used.max(axis=0)])
    origin = bounds[0] - margin
    tri_lo = tri.min(axis=1)
    tri_hi = tri.max(axis=1)
    auto = cell is None
    cell = float(cell_margins) * margin if auto else float(cell)
    if not np.isfinite(cell) or cell <= 0.0:
        msg = f"{name}: bucket cell must be a positive finite length, got {cell}"
        raise ValueError(msg)
    while True:
        dims = _grid_dims(bounds[0], bounds[1], margin, cell)
        ncells = int(np.prod(dims))
        if ncells > max_cells:
            if not auto:
                msg = f"{name}: cell {cell:g} m gives {ncells} grid cells > max_cells={max_cells}"
                raise ValueError(msg)
            cell *= 1.01 * (ncells / max_cells) ** (1.0 / 3.0)
            continue
        ilo, ihi = _triangle_cell_ranges(tri_lo, tri_hi, origin, cell, margin, dims)
        entries = int(np.prod(ihi - ilo + 1, axis=1).sum())
        if entries > max_entries:
            if not auto:
                msg = f"{name}: cell {cell:g} m gives {entries} bucket entries > max_entries={max_entries}"
                raise ValueError(msg)
            cell *= 1.25
            continue
        break
    cell_start, cell_tris = _fill_buckets(ilo, ihi, int(dims[0]), int(dims[1]), ncells)

    arrays = dict(
        vertices=vertices.copy(),
        faces=faces.copy(),
        face_normals=face_normals,
        edge_normals=np.ascontiguousarray(edge_normals),
        inner_edges=inner_edges,
        smooth_edges=smooth_edges,
        vertex_normals=vertex_normals,
        grid_origin=origin,
        grid_dims=dims,
        cell_start=cell_start,
        cell_tris=cell_tris,
        bounds=bounds,
    )
    for a in arrays.values():
        a.setflags(write=False)
    return SolidSurface(
        name=name,
        grid_cell=float(cell),
        watertight=bool(mesh.is_watertight),
        margin=margin,
        **arrays,
    )


# --------------------------------------------------------------------------------------------
# Reference closest-point query (brute force, for tests)
# --------------------------------------------------------------------------------------------


def _closest_on_triangles(p, a, b, c):
    """Closest points on triangles abc to points p (broadcast (...,3)); Ericson 2005, sec. 5.1.5."""

    def dot(x, y):
        return np.einsum("...i,...i->...", x, y)

    ab = b - a
    ac = c - a
    ap = p - a
    bp = p - b
    cp = p - c
    d1, d2 = dot(ab, ap), dot(ac, ap)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2

    def ratio(num, den):
        return num / np.where(den != 0.0, den, 1.0)

    # Voronoi regions, assigned from lowest to highest priority (Ericson's test order reversed).
    s = va + vb + vc
    out = a + ab * ratio(vb, s)[..., None] + ac * ratio(vc, s)[..., None]  # face interior
    e_bc = (va <= 0.0) & (d4 - d3 >= 0.0) & (d5 - d6 >= 0.0)
    t = ratio(d4 - d3, (d4 - d3) + (d5 - d6))
    out = np.where(e_bc[..., None], b + (c - b) * t[..., None], out)
    e_ac = (vb <= 0.0) & (d2 >= 0.0) & (d6 <= 0.0)
    out = np.where(e_ac[..., None], a + ac * ratio(d2, d2 - d6)[..., None], out)
    out = np.where(((d6 >= 0.0) & (d5 <= d6))[..., None], c, out)
    e_ab = (vc <= 0.0) & (d1 >= 0.0) & (d3 <= 0.0)
    out = np.where(e_ab[..., None], a + ab * ratio(d1, d1 - d3)[..., None], out)
    out = np.where(((d3 >= 0.0) & (d4 <= d3))[..., None], b, out)
    out = np.where(((d1 <= 0.0) & (d2 <= 0.0))[..., None], a, out)
    return out


def closest_point_reference(
    surface: SolidSurface, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Brute force over all faces: closest points (P,3), distances (P,), face ids (P,) int64.

    Ties (a closest point on a shared edge or vertex) go to the lowest face id. Slow: O(P F).
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tri = surface.vertices[surface.faces]  # (F,3,3)
    a, b, c = tri[None, :, 0], tri[None, :, 1], tri[None, :, 2]
    closest = np.empty_like(pts)
    dist = np.empty(len(pts))
    face = np.empty(len(pts), dtype=np.int64)
    chunk = max(1, 200_000 // len(tri))
    for s in range(0, len(pts), chunk):
        p = pts[s : s + chunk, None, :]
        q = _closest_on_triangles(p, a, b, c)  # (chunk,F,3)
        d2 = np.einsum("pfi,pfi->pf", q - p, q - p)
        best = np.argmin(d2, axis=1)
        rows = np.arange(len(best))
        closest[s : s + chunk] = q[rows, best]
        dist[s : s + chunk] = np.sqrt(d2[rows, best])
        face[s : s + chunk] = best
    return closest, dist, face
