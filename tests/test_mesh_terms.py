"""The mesh solids' kernel terms (sim/sph/mesh_terms.py): the face integrals against quadrature and
the wall table, and still water around two structures against hydrostatics."""

import numpy as np
import pytest
import trimesh

from tsim.cases.structures import measure, scene
from tsim.sim.geometry import prepare_surface
from tsim.sim.sph.boundary import wall_table
from tsim.sim.sph.kernels import wendland_constants
from tsim.sim.sph.mesh_terms import face_integral, face_piece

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


@pytest.mark.validation
def test_still_water_loads_the_structures_faces_hydrostatically() -> None:
    # 0.8 x 0.6 m tank, H = 0.3 m, spacing 0.03 (6,888 particles): a 0.12 m column through the
    # surface and a 0.15 m block under it. Opposite faces are averaged: the settled window
    # (0.6-1.2 s) is about half the tank's first seiche (1.1 s), which loads one face of a pair
    # as it unloads the other. Measured: the column's pairs 1.001 and 1.012, the block's top
    # 1.026 (at spacing 0.02: 0.989, 0.996, 0.998); without the mesh terms 0.98, 0.995 and
    # 0.876 (0.956, 0.959, 0.888). The column is 4 spacings wide and the block's top 5 below
    # the surface, whose settling ripples the window's means by 1-2%: 3% and 4%, which the
    # top without the terms misses three times over.
    fig = measure(scene(spacing=0.03), threads=None)
    assert abs(fig.mass_error) < 0.005
    assert fig.level == pytest.approx(0.3, rel=0.01)
    x_pair = 0.5 * (fig.column_faces[0] + fig.column_faces[1])
    y_pair = 0.5 * (fig.column_faces[2] + fig.column_faces[3])
    assert x_pair == pytest.approx(1.0, abs=0.03), fig
    assert y_pair == pytest.approx(1.0, abs=0.03), fig
    assert fig.block_top == pytest.approx(1.0, abs=0.04), fig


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
