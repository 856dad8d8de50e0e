"""The mesh solids' kernel terms (sim/sph/mesh_terms.py): the face integrals against quadrature and
the wall table, and still water around two structures against hydrostatics."""

import numpy as np
import pytest
import trimesh

from tsim.cases.structures import measure, scene
from tsim.sim.geometry import prepare_surface
from tsim.sim.sph.boundary import wall_table
from tsim.sim.sph.kernels import wendland_constants
from tsim.sim.sph.mesh_terms import (
    CELL_FACES,
    CELL_MAP,
    CELL_PLANE,
    MAP_TOLERANCE,
    build_mesh_cells,
    empty_near,
    face_integral,
    face_piece,
    near_solids,
)

H = 0.06  # a support radius, m
C_W, _ = wendland_constants(H)


def _w(r: np.ndarray) -> np.ndarray:
    q = np.minimum(r / H, 1.0)
    return C_W * (1 - q) ** 4 * (1 + 4 * q)


def _brute_triangle(p: np.ndarray, t: np.ndarray, n: int = 3000) -> float:
    """integral of W(|y - p|) over the triangle t by the midpoint rule on n^2 / 2 sub-cells."""
    u = (np.arange(n) + 0.5) / n
    a, b = np.meshgrid(u, u)
    keep = a + b < 1.0
    pts = t[0] + np.outer(a[keep], t[1] - t[0]) + np.outer(b[keep], t[2] - t[0])
    area = 0.5 * np.linalg.norm(np.cross(t[1] - t[0], t[2] - t[0]))
    return float(_w(np.linalg.norm(pts - p, axis=1)).mean() * area)


def test_a_triangles_integral_is_the_quadratures() -> None:
    rng = np.random.default_rng(7)
    for _ in range(8):
        t = rng.uniform(-0.05, 0.05, (3, 3))
        n = np.cross(t[1] - t[0], t[2] - t[0])
        n /= np.linalg.norm(n)
        p = t.mean(axis=0) + rng.uniform(-0.06, 0.06, 3)
        d = float((p - t[0]) @ n)
        if abs(d) >= H:
            continue
        got = face_integral(*p, t, *n, d, H, C_W)
        # the midpoint rule's own error at 3000^2 cells is ~1e-4 of the value (measured)
        assert got == pytest.approx(_brute_triangle(p, t), rel=1e-3, abs=1e-6)


def test_a_tiled_plane_sums_to_the_wall_tables_integral() -> None:
    # a plane cut into triangles is the walls' plane: the faces' integrals sum to A(d)
    table = wall_table(H)
    edges = np.arange(-0.2, 0.2001, 0.05)
    tris = []
    for x0 in edges[:-1]:
        for y0 in edges[:-1]:
            a, b, c, d = (x0, y0, 0), (x0 + 0.05, y0, 0), (x0 + 0.05, y0 + 0.05, 0), (x0, y0 + 0.05, 0)
            tris += [(a, b, c), (a, c, d)]
    tris = np.array(tris, dtype=float)
    for dist in (0.0, 0.005, 0.02, 0.04):
        total = sum(face_integral(0.013, 0.021, dist, t, 0.0, 0.0, 1.0, dist, H, C_W) for t in tris)
        a = np.interp(dist / H * (table.shape[0] - 1), np.arange(table.shape[0]), table[:, 0])
        assert total == pytest.approx(a, rel=1e-4)  # the table's own trapezoid error is ~1e-5


def test_coplanar_faces_integrated_as_their_plane_are_the_faces_one_by_one() -> None:
    # a box subdivided twice (16 triangles a side): only its 12 edges are outlines; inside each
    # side the pieces (the angle under the foot and the outline's excess) must add up to the
    # triangles' own integrals, at points near the sides, the edges and the corners
    box = trimesh.creation.box(extents=[0.4, 0.4, 0.2]).subdivide().subdivide()
    s = prepare_surface("box", box, margin=H)
    inner = s.inner_edges
    # every edge of a side's tiling is inner but those on the box's 12 edges (4 tiles of each)
    assert (~inner).sum() == 12 * 4 * 2
    tri = s.vertices[s.faces]
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(150):
        p = np.concatenate([rng.uniform(-0.23, 0.23, 2), rng.uniform(-0.13, 0.13, 1)])
        one_by_one, as_planes = np.zeros(3), np.zeros(3)
        for f in range(len(tri)):
            n = s.face_normals[f]
            d = float((p - tri[f, 0]) @ n)
            if abs(d) < H:
                one_by_one += face_integral(*p, tri[f], *n, d, H, C_W) * n
                as_planes += face_piece(*p, tri[f], *n, d, H, C_W, inner[f]) * n
        scale = np.abs(one_by_one).max()
        if scale > 0.1:
            checked += 1
            # the same integrals by two sums: the quadrature's own error (3e-5 of a disc) differs
            # only through the pieces' lengths, which the inner edges no longer have
            assert np.abs(as_planes - one_by_one).max() < 1e-4 * scale
    assert checked > 50


def test_a_boxs_faces_give_the_gradient_integrated_over_its_volume() -> None:
    # the divergence theorem at a building's corner: the faces' sum n_f I_f is the kernel's
    # gradient integrated over the box, edges and corners included
    box = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    p = np.array([0.06, 0.055, 0.02])  # 1 cm off one face, 5 mm off the next: at their edge
    surface = np.zeros(3)
    for t, n in zip(box.triangles, box.face_normals, strict=True):
        d = float((p - t[0]) @ n)
        if abs(d) < H:
            surface += face_integral(*p, t, *n, d, H, C_W) * n
    g = (np.arange(400) + 0.5) / 400 * 0.1 - 0.05  # midpoint cells of 0.25 mm
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    s = np.stack([x - p[0], y - p[1], z - p[2]], axis=-1)
    r = np.linalg.norm(s, axis=-1)
    q = np.minimum(r / H, 1.0)
    dw = -20.0 * C_W * q * (1 - q) ** 3 / H
    volume = (dw / np.maximum(r, 1e-12))[..., None] * s
    volume = volume.sum(axis=(0, 1, 2)) * (0.1 / 400) ** 3
    assert surface == pytest.approx(volume, rel=1e-3)  # the grid's error, measured ~1e-5


def _solids(meshes, h: float = H, gap: float = 0.001):
    """The mesh solids of `meshes` at rest where they are, bucketed as the terms' reach asks
    (sim.world's solids_in_reach), and the walls' gap and table (no wall closed)."""
    from tsim.sim.sph.boundary import Poses, Walls
    from tsim.sim.world import concat_surfaces

    prepared = [prepare_surface(f"s{k}", m, margin=h + gap, cell_margins=1.0) for k, m in enumerate(meshes)]
    ms = concat_surfaces(prepared, list(range(len(meshes))))
    k = len(meshes)
    lo = np.min([m.bounds[0] for m in meshes], axis=0) - 1.0
    hi = np.max([m.bounds[1] for m in meshes], axis=0) + 1.0
    aabb = np.stack([np.stack([m.bounds[0] - h - gap, m.bounds[1] + h + gap]) for m in meshes])
    poses = Poses(rot=np.repeat(np.eye(3)[None], k, axis=0), pos=np.zeros((k, 3)), aabb=aabb)
    walls = Walls(lo=lo, hi=hi, surface=-1, closed=np.zeros(5, dtype=np.bool_), gap=gap, table=wall_table(h))
    return ms, poses, walls


def _terms(points, ms, poses, walls, cells, h: float = H):
    near = empty_near(points.shape[0])
    active = np.ones(ms.surface.shape[0], dtype=np.bool_)
    near_solids(points, walls, ms, poses, active, h, np.array([0.0, 0.0, -9.81]), np.zeros(0), near, cells)
    return near


def _heightfield(n: int = 40, size: float = 1.0, bump: float = 0.03, crease: float = 0.8) -> trimesh.Trimesh:
    """A gently curved open terrain facing up, z = 0.1 + bump sin(pi x / size) cos(pi y / size),
    on an n x n grid (neighbouring faces turn by ~0.01 rad), with a 1:3 slope from x = crease
    (a crease turning by 0.32 rad)."""
    g = np.linspace(0.0, size, n + 1)
    x, y = np.meshgrid(g, g, indexing="ij")
    verts = np.column_stack([x.ravel(), y.ravel(), _height(x.ravel(), y.ravel(), size, bump, crease)])
    faces = []
    for i in range(n):
        for j in range(n):
            a, b = i * (n + 1) + j, (i + 1) * (n + 1) + j
            faces += [(a, b, b + 1), (a, b + 1, a + 1)]
    return trimesh.Trimesh(verts, np.array(faces), process=False)


def _height(x, y, size: float = 1.0, bump: float = 0.03, crease: float = 0.8):
    bumps = bump * np.sin(np.pi * x / size) * np.cos(np.pi * y / size)
    return 0.1 + bumps + np.maximum(x - crease, 0.0) / 3.0


def _cell_kinds_at(points, ms, cells):
    """The kind of the bucket cell each point (in the first solid's grid) is in."""
    o, cs, d = ms.grid_origin[0], ms.grid_cell[0], ms.grid_dims[0]
    ix, iy, iz = np.floor((points - o) / cs).astype(np.int64).T
    return cells.kind[ix + d[0] * (iy + d[1] * iz)]


def test_a_planes_cells_give_its_terms_in_closed_form_as_its_faces_do() -> None:
    # A box subdivided twice: the cells in front of a side, away from its edges, see one plane
    # whose outline is out of reach; there the closed form must be the faces' sum to round-off,
    # and the cells at the edges and corners stay face by face.
    box = trimesh.creation.box(extents=[0.4, 0.4, 0.3]).subdivide().subdivide()
    ms, poses, walls = _solids([box])
    cells = build_mesh_cells(ms, walls, poses, np.ones(1, dtype=np.bool_), H, (0.0, 0.0, -9.81))
    kinds = np.bincount(cells.kind, minlength=3)
    assert kinds[CELL_PLANE] > 0 and kinds[CELL_FACES] > 0
    assert kinds[CELL_MAP] == 0  # a box's edges are sharp: nothing to map
    rng = np.random.default_rng(11)
    p = np.concatenate([rng.uniform(-0.25, 0.25, (4000, 2)), rng.uniform(-0.2, 0.2, (4000, 1))], axis=1)
    exact = _terms(p, ms, poses, walls, None)
    fast = _terms(p, ms, poses, walls, cells)
    assert np.array_equal(exact.count, fast.count) and exact.count.sum() > 1000
    on = exact.count > 0
    # the same integrals in another order: round-off of the largest term, ~1e-15 of it
    for name in ("avec", "hydro", "tmat"):
        a, b = getattr(exact, name)[on, 0], getattr(fast, name)[on, 0]
        assert np.abs(a - b).max() < 1e-12 * np.abs(a).max(), name
    assert np.array_equal(exact.face, fast.face) and np.array_equal(exact.share, fast.share)


def test_a_curved_terrains_map_is_within_its_tolerance_of_the_faces() -> None:
    # A gently curved terrain and a 1:3 slope joining it along a crease: the curved cells are
    # mapped (a plane per cell and what the curvature adds, interpolated), the crease's and the
    # open edges' are not (sharp). At random points in front of the ground the map must be within
    # its tolerance of the faces one by one: checked at build time at the sub-cubes' centres,
    # here anywhere, so twice it, on the scale of A(0). Measured on 57% of the points in mapped
    # cells: 2.7e-3 at most, 1.4e-4 median; without what the map adds to the plane (a mutant)
    # 1.7e-2 and 8.2e-4, with another cell's plane 0.96 and 3.9e-2.
    from tsim.sim.sph.mesh_terms import _p_wendland

    ms, poses, walls = _solids([_heightfield()])
    cells = build_mesh_cells(ms, walls, poses, np.ones(1, dtype=np.bool_), H, (0.0, 0.0, -9.81))
    rng = np.random.default_rng(5)
    xy = rng.uniform(0.1, 0.9, (8000, 2))
    p = np.column_stack([xy, _height(xy[:, 0], xy[:, 1]) + rng.uniform(0.005, H, 8000)])
    exact = _terms(p, ms, poses, walls, None)
    fast = _terms(p, ms, poses, walls, cells)
    assert np.array_equal(exact.count, fast.count) and exact.count.all()
    kind = _cell_kinds_at(p, ms, cells)
    mapped = kind == CELL_MAP
    assert mapped.mean() > 0.4 and (kind == CELL_FACES).any()  # the crease's cells
    assert not mapped[np.abs(p[:, 0] - 0.8) < H].any()
    a0 = 2.0 * np.pi * (_p_wendland(H, H, C_W) - _p_wendland(0.0, H, C_W))
    err = np.linalg.norm(exact.avec[:, 0] - fast.avec[:, 0], axis=1) / a0
    assert err[mapped].max() < 2.0 * MAP_TOLERANCE, err[mapped].max()
    assert np.median(err[mapped]) < 0.2 * MAP_TOLERANCE
    assert err[~mapped].max() < 1e-12  # face by face, or one plane's closed form
    t0 = float(walls.table[0, 2])
    assert np.abs(exact.tmat[:, 0] - fast.tmat[:, 0]).max() < 2.0 * MAP_TOLERANCE * t0


@pytest.mark.validation
def test_still_water_loads_the_structures_faces_hydrostatically() -> None:
    # 0.8 x 0.6 m tank, H = 0.3 m, spacing 0.03 (6,888 particles): a 0.12 m column through the
    # surface and a 0.15 m block under it, averaged over 0.6-1.2 s. Each face on its own: a
    # contact at a structure's edge goes to the face the particle stands more in front of
    # (boundary._closer); when it went to the face listed first, one face of each pair took both
    # its edges and read 1.02-1.03 against the other's 0.95 at any spacing, in any window (0.6-2.8
    # s, two seiches, gave the same). Measured: the column's faces 1.020, 1.016, 1.026 and 1.024,
    # the block's top 1.042 (at spacing 0.02, the benchmark: 1.000, 0.993, 1.003, 1.006
    # and 1.017); without the mesh terms the faces read 0.96 and the top 0.89 at 0.02. The column
    # is 4 spacings wide and the top 5 below the surface: the readings come down with the spacing,
    # and 3% and 5% hold them at this one with room for the run's chaos (0.5%), which the top
    # without the terms misses twice over.
    fig = measure(scene(spacing=0.03), threads=None)
    assert abs(fig.mass_error) < 0.005
    assert fig.level == pytest.approx(0.3, rel=0.01)
    for face in fig.column_faces:
        assert face == pytest.approx(1.0, abs=0.03), fig
    assert fig.block_top == pytest.approx(1.0, abs=0.05), fig


@pytest.mark.validation
def test_still_water_over_a_terrain_ramp_lies_level_and_weighs_on_the_ground(tmp_path) -> None:
    # A 0.9 m flume, a flat bed 2 cm up then a 1:3 ramp (cases/ramp.py), water to 0.2 m,
    # spacing 0.02 (3,696 particles), averaged over 1-2 s (the fill's seiche, ~1.3 s, is in the
    # first second). The bounds, 1% each: the level over the flat and over the slope
    # (measured +0.55% and -0.55% with the mesh terms; +2.9% and -1.75% without them, the cut
    # kernel beside the ground pushing the water off the slope onto the flat), the ground's
    # vertical load against the water's weight (measured 0.9999: at rest it carries all of it,
    # the flume's vertical walls none) and the mass against rho V (-0.42%, the cut cells' sampling).
    from tsim.cases.ramp import measure, write_terrain
    from tsim.cases.ramp import scene as ramp_scene

    fig = measure(ramp_scene(write_terrain(tmp_path / "ramp.obj"), spacing=0.02), threads=None)
    assert abs(fig.mass_error) < 0.01, fig
    assert fig.level_flat == pytest.approx(0.2, rel=0.01), fig
    assert fig.level_slope == pytest.approx(0.2, rel=0.01), fig
    assert fig.terrain_load == pytest.approx(1.0, abs=0.01), fig


def test_a_floor_under_the_terrain_leaves_its_kernel_terms_to_the_terrain(tmp_path) -> None:
    # The ramp's flume with its floor closed as well, 2 cm under the flat bed: the floor's own
    # kernel terms (its share of the sums, its mirrored pressure) would count the half-space under
    # the ground a second time, within h = 0.04 m of the water over the flat. With the terrain
    # over every point of the floor they are off (its constraint stays, and the water never
    # reaches it), so the run is the open floor's to the bit; a terrain over part of the floor
    # keeps them. Exact equality: the same arithmetic in the same order, nothing to tolerate.
    from tsim.cases.ramp import scene as ramp_scene
    from tsim.cases.ramp import write_terrain
    from tsim.sim.solver import Simulation
    from tsim.sim.world import build_world

    terrain = write_terrain(tmp_path / "ramp.obj")
    walled = ramp_scene(terrain, spacing=0.04, duration=0.1, floor=True)
    world, rigid = build_world(walled)
    rigid.close()
    assert world.floor_under_terrain
    assert not world.terms_walls(True).closed[-1] and world.terms_walls(False).closed[-1]
    assert world.walls.closed[-1]  # the constraint keeps the floor
    runs = []
    for sc in (walled, ramp_scene(terrain, spacing=0.04, duration=0.1)):
        with Simulation(sc, threads=1) as sim:
            frames = [(f.fluid.x.copy(), f.fluid.rho.copy()) for f in sim.frames()]
        runs.append(frames)
    for (xa, ra), (xb, rb) in zip(*runs, strict=True):
        assert np.array_equal(xa, xb) and np.array_equal(ra, rb)

    half = tmp_path / "half.obj"  # the same bed over x < 0.45 m only: the floor's terms stay
    trimesh.Trimesh(
        [[0, 0, 0.02], [0.45, 0, 0.02], [0.45, 0.2, 0.02], [0, 0.2, 0.02]],
        [[0, 1, 2], [0, 2, 3]],
        process=False,
    ).export(half)
    world, rigid = build_world(ramp_scene(half, spacing=0.04, duration=0.1, floor=True))
    rigid.close()
    assert not world.floor_under_terrain and world.terms_walls(True).closed[-1]
