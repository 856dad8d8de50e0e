"""Tests for sim.geometry: mesh loading, normals and the triangle bucket grid."""

import numpy as np
import pytest
import trimesh

from tsim.sim.geometry import box_mesh, closest_point_reference, load_mesh, prepare_surface
from tsim.sim.scene import SceneError


def _terrain(n=24, size=4.0, amp=0.4, seed=1):
    """Open heightfield-like terrain: a bumpy sheet of 2 (n-1)^2 triangles, normals up."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(0.0, size, n), np.linspace(0.0, size, n))
    z = amp * np.sin(1.7 * x) * np.cos(1.3 * y) + 0.05 * rng.standard_normal(x.shape)
    v = np.c_[x.ravel(), y.ravel(), z.ravel()]
    idx = np.arange(n * n).reshape(n, n)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    return trimesh.Trimesh(v, f, process=False)


def test_box_mesh():
    m = box_mesh((1.0, -2.0, 0.5), (3.0, 1.0, 1.5))
    assert m.is_watertight
    assert len(m.faces) == 12
    assert m.volume == pytest.approx(2.0 * 3.0 * 1.0, rel=1e-12)
    np.testing.assert_allclose(m.bounds, [[1.0, -2.0, 0.5], [3.0, 1.0, 1.5]])
    # outward: each face normal points away from the centre
    centre = np.array([2.0, -0.5, 1.0])
    assert np.all(np.einsum("ij,ij->i", m.triangles_center - centre, m.face_normals) > 0)


@pytest.mark.parametrize("suffix", ["stl", "obj"])
def test_load_round_trip_scale_dock(tmp_path, suffix):
    src = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    src.apply_translation((5.0, -3.0, 2.0))
    path = tmp_path / f"sphere.{suffix}"
    src.export(path)
    m = load_mesh(path, key="structure[0].mesh", scale=2.0, dock=True, require_watertight=True)
    assert m.is_watertight and m.volume > 0
    np.testing.assert_allclose(m.bounds[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(m.extents, 2.0 * src.extents, rtol=1e-6)
    assert len(m.vertices) == len(src.vertices)  # STL duplicates merged
    m2 = load_mesh(path, key="k", scale=2.0, offset=(1, 2, 3), dock=True, require_watertight=True)
    np.testing.assert_allclose(m2.bounds[0], [1.0, 2.0, 3.0], atol=1e-9)
    m3 = load_mesh(path, key="k", scale=0.5, require_watertight=True)
    np.testing.assert_allclose(m3.bounds, 0.5 * src.bounds, atol=1e-6)


def test_load_fixes_inverted_winding(tmp_path):
    src = box_mesh((0, 0, 0), (1, 2, 3))
    src.faces = src.faces[:, ::-1]
    assert src.volume == pytest.approx(-6.0)
    path = tmp_path / "inside_out.ply"
    src.export(path)
    m = load_mesh(path, key="k", require_watertight=True)
    assert m.volume == pytest.approx(6.0)


def test_load_errors(tmp_path):
    with pytest.raises(SceneError, match=r"terrain\.mesh.*does not exist"):
        load_mesh(tmp_path / "missing.stl", key="terrain.mesh", require_watertight=False)
    garbage = tmp_path / "garbage.stl"
    garbage.write_bytes(b"this is not a mesh" * 20)
    with pytest.raises(ValueError, match=r"structure\[1\]\.mesh.*garbage\.stl"):
        load_mesh(garbage, key="structure[1].mesh", require_watertight=True)
    bad_ply = tmp_path / "garbage.ply"
    bad_ply.write_bytes(b"nonsense" * 20)
    with pytest.raises(ValueError, match=r"body\[0\]\.mesh.*could not be read"):
        load_mesh(bad_ply, key="body[0].mesh", require_watertight=True)
    other = tmp_path / "mesh.xyz"
    other.write_text("1 2 3\n")
    with pytest.raises(ValueError, match=r"k\.mesh.*unsupported format"):
        load_mesh(other, key="k.mesh", require_watertight=False)
    empty = tmp_path / "empty.obj"
    empty.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(ValueError, match=r"terrain\.mesh.*no triangle faces"):
        load_mesh(empty, key="terrain.mesh", require_watertight=False)


def test_load_open_mesh(tmp_path):
    box = box_mesh((0, 0, 0), (1, 1, 1))
    keep = np.ones(12, bool)
    keep[:2] = False  # remove one side: 4 boundary edges
    open_box = trimesh.Trimesh(box.vertices, box.faces[keep], process=False)
    path = tmp_path / "open.obj"
    open_box.export(path)
    with pytest.raises(ValueError, match=r"structure\[0\]\.mesh.*watertight.*4 boundary edges"):
        load_mesh(path, key="structure[0].mesh", require_watertight=True)
    # a terrain may be open; a downward-facing sheet is flipped to face up (+z)
    terrain = _terrain(n=8)
    terrain.faces = terrain.faces[:, ::-1]
    tpath = tmp_path / "terrain.stl"
    terrain.export(tpath)
    m = load_mesh(tpath, key="terrain.mesh", require_watertight=False)
    assert not m.is_watertight
    assert np.all(m.face_normals[:, 2] > 0)


def test_box_normals():
    s = prepare_surface("box", box_mesh((0, 0, 0), (1, 2, 3)), margin=0.1)
    assert s.faces.dtype == np.int32 and s.vertices.dtype == np.float64
    assert s.watertight
    for arr in (s.face_normals, s.edge_normals, s.vertex_normals):
        np.testing.assert_allclose(np.linalg.norm(arr, axis=-1), 1.0, atol=1e-12)
    centre = np.array([0.5, 1.0, 1.5])
    tri = s.vertices[s.faces]
    assert np.all(np.einsum("ij,ij->i", tri.mean(axis=1) - centre, s.face_normals) > 0)
    # vertex pseudo-normal of a box corner: (+-1, +-1, +-1)/sqrt(3) pointing out of the corner
    expect = np.sign(s.vertices - centre) / np.sqrt(3.0)
    np.testing.assert_allclose(s.vertex_normals, expect, atol=1e-12)
    # edge pseudo-normals: a diagonal edge inside a side gets that side's normal, a box edge
    # gets (n1 + n2) / |n1 + n2| of its two sides
    for f in range(len(s.faces)):
        for k in range(3):
            a, b = s.vertices[s.faces[f, k]], s.vertices[s.faces[f, (k + 1) % 3]]
            mid = 0.5 * (a + b) - centre
            on_side = np.isclose(np.abs(mid), [0.5, 1.0, 1.5])
            n = np.where(on_side, np.sign(mid), 0.0)
            np.testing.assert_allclose(s.edge_normals[f, k], n / np.linalg.norm(n), atol=1e-12)
            assert on_side.sum() in (1, 2)
            if on_side.sum() == 2:
                assert abs(s.edge_normals[f, k] @ s.face_normals[f]) == pytest.approx(0.5**0.5)


def test_open_mesh_boundary_edges_use_face_normal():
    s = prepare_surface("t", _terrain(n=5), margin=0.1)
    assert not s.watertight
    # the first face's edge v0->v1 lies on the sheet boundary y = 0
    assert np.allclose(s.vertices[s.faces[0, :2], 1], 0.0)
    np.testing.assert_allclose(s.edge_normals[0, 0], s.face_normals[0])


def test_reference_matches_trimesh():
    sphere = trimesh.creation.icosphere(subdivisions=2)
    s = prepare_surface("sphere", sphere, margin=0.05)
    pts = np.random.default_rng(3).uniform(-1.5, 1.5, (400, 3))
    cp, d, f = closest_point_reference(s, pts)
    cp2, d2, _ = trimesh.proximity.closest_point(sphere, pts)
    np.testing.assert_allclose(d, d2, atol=1e-12)
    np.testing.assert_allclose(cp, cp2, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(cp - pts, axis=1), d, atol=1e-12)


def _check_grid_contract(s, pts):
    tri = s.vertices[s.faces]
    cells = s.cell_index(pts)
    _, dist, nearest = closest_point_reference(s, pts)
    near = dist <= s.margin
    assert near.sum() > 50  # the sample really exercises the contract
    # stronger than the nearest triangle: every triangle whose margin-inflated AABB holds the
    # point (a superset of the triangles within margin) must be listed in the point's cell
    lo = tri.min(axis=1) - s.margin
    hi = tri.max(axis=1) + s.margin
    in_box = np.all((pts[:, None, :] >= lo) & (pts[:, None, :] <= hi), axis=2)  # (P,F)
    for i in np.flatnonzero(near):
        assert cells[i] >= 0
        listed = s.cell_triangles(int(cells[i]))
        assert nearest[i] in listed
        assert np.isin(np.flatnonzero(in_box[i]), listed).all()
    # a point outside the grid is farther than margin from every triangle
    outside = cells < 0
    assert outside.any()
    assert np.all(dist[outside] > s.margin)


def test_grid_contract_sphere():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.8)
    s = prepare_surface("sphere", sphere, margin=0.03)
    assert s.cell_start[-1] == len(s.cell_tris)
    assert np.all(np.diff(s.cell_start) >= 0)
    assert len(s.cell_start) == np.prod(s.grid_dims) + 1
    rng = np.random.default_rng(7)
    direction = rng.standard_normal((1500, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    radius = 0.8 + rng.uniform(-0.05, 0.05, 1500)
    pts = direction * radius[:, None]
    _check_grid_contract(s, pts)


def test_grid_contract_terrain_and_coarse_cells():
    terrain = _terrain()
    rng = np.random.default_rng(11)
    lo, hi = terrain.bounds
    pts = rng.uniform(lo - 0.1, hi + 0.1, (1500, 3))
    s = prepare_surface("terrain", terrain, margin=0.05)
    assert s.grid_cell == pytest.approx(0.1)
    _check_grid_contract(s, pts)
    # a cell budget forces larger cells; the contract still holds
    s2 = prepare_surface("terrain", terrain, margin=0.05, max_cells=500)
    assert np.prod(s2.grid_dims) <= 500 and s2.grid_cell > 0.1
    _check_grid_contract(s2, pts)
    with pytest.raises(ValueError, match="max_cells"):
        prepare_surface("terrain", terrain, margin=0.05, cell=0.01, max_cells=500)


def test_surface_arrays_read_only():
    s = prepare_surface("box", box_mesh((0, 0, 0), (1, 1, 1)), margin=0.1)
    with pytest.raises(ValueError):
        s.vertices[0, 0] = 1.0
