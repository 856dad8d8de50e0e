"""HCP lattice of eq. (5), support radius for ~50 neighbours, and the LP grid's neighbour search."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from tsim.sim.params import support_radius
from tsim.sim.sph.grid import (
    GridSpec,
    bin_particles,
    brute_force_neighbours,
    build_neighbours,
    counting_sort,
    gather_rows,
)
from tsim.sim.sph.lattice import hcp_points


def test_hcp_nearest_neighbour_distance_is_2r() -> None:
    r = 0.01
    pts = hcp_points((0, 0, 0), (0.3, 0.3, 0.3), r)
    d, _ = cKDTree(pts).query(pts, k=2)
    # every particle's nearest neighbour touches it: exactly 2r up to float round-off
    assert np.allclose(d[:, 1], 2 * r, rtol=1e-9)
    # all spheres inside the box
    assert pts.min() >= r - 1e-12 and pts.max() <= 0.3 - r + 1e-12


def test_hcp_number_density() -> None:
    # HCP packs one sphere per 4 sqrt(2) r^3 (packing fraction pi/(3 sqrt 2) = 0.7405); count in
    # an interior box far from the edges, where the only error is the box-boundary granularity
    # (a few particles in ~10^4, hence 1%)
    r = 0.01
    pts = hcp_points((0, 0, 0), (0.6, 0.6, 0.6), r)
    lo, hi = np.array([0.1] * 3), np.array([0.5] * 3)
    inside = np.all((pts >= lo) & (pts < hi), axis=1).sum()
    expected = np.prod(hi - lo) / (4 * math.sqrt(2) * r**3)
    assert inside == pytest.approx(expected, rel=0.01)
    packing = inside * 4 / 3 * math.pi * r**3 / np.prod(hi - lo)
    assert packing == pytest.approx(math.pi / (3 * math.sqrt(2)), rel=0.01)


def test_support_radius_gives_fifty_neighbours_on_lattice() -> None:
    r = 0.01
    h, count = support_radius(r, 50)
    pts = hcp_points((0, 0, 0), (0.4, 0.4, 0.4), r)
    centre = np.all(np.abs(pts - 0.2) < 0.1, axis=1)
    n = np.array([len(x) - 1 for x in cKDTree(pts).query_ball_point(pts[centre], h)])
    assert count == 50
    assert np.all(n == 50)
    # a disordered fluid at the same number density sees n 4/3 pi h^3 - 1 on average
    cont = 4 / 3 * math.pi * h**3 / (4 * math.sqrt(2) * r**3) - 1
    assert 45 <= cont <= 55


def _neighbours(x: np.ndarray, spec: GridSpec, h: float, columns: int):
    """x binned, counting-sorted and gathered as the LP grid does it, and its neighbour list
    within h (a radius of up to two cells): (sorted positions, their cells, the cells' starts,
    nbr, count, the largest count)."""
    cell = np.zeros(len(x), dtype=np.int64)
    bin_particles(x, spec.origin, spec.cell, spec.dims, cell)
    start = np.zeros(spec.ncells + 1, dtype=np.int64)
    order = np.zeros(len(x), dtype=np.int64)
    counting_sort(cell, start, order)
    xs = np.zeros_like(x)
    gather_rows(x, order, xs)
    nbr = np.zeros((len(x), columns), dtype=np.int32)
    cnt = np.zeros(len(x), dtype=np.int32)
    most = build_neighbours(xs, cell[order], start, spec.origin, spec.cell, spec.dims, h, nbr, cnt)
    return xs, cell[order], start, nbr, cnt, most


@pytest.mark.parametrize(("seed", "radius"), [(0, 1.0), (1, 1.0), (2, 1.1), (3, 1.5), (4, 2.0)])
def test_neighbour_list_equals_brute_force(seed: int, radius: float) -> None:
    # radius (in cells of h): h, or h plus a Verlet list's skin, up to two cells
    rng = np.random.default_rng(seed)
    h = 0.05
    x = rng.uniform(0.0, 0.4, size=(1500, 3))
    x[:100] = x[100:200] + rng.normal(scale=1e-3, size=(100, 3))  # clustered pairs
    spec = GridSpec.covering((0, 0, 0), (0.4, 0.4, 0.4), h)
    xs, cs, _, nbr, cnt, most = _neighbours(x, spec, radius * h, 512)
    assert np.all(np.diff(cs) >= 0)  # sorted by cell, each cell contiguous
    assert most < 512
    ref = brute_force_neighbours(xs, radius * h)
    for i in range(len(x)):
        assert set(nbr[i, : cnt[i]].tolist()) == ref[i]
        # in ascending order: the cells' runs come in memory order, as a scan of all 27 cells
        # gives them (the cells out of reach are skipped, the order is not touched)
        assert np.all(np.diff(nbr[i, : cnt[i]]) > 0)


@pytest.mark.parametrize("radius", [1.0, 1.1, 2.0])
def test_the_cells_out_of_reach_hide_no_neighbour(radius: float) -> None:
    # the scan skips the neighbour cells whose box is the radius or more away: particles on the
    # cells' faces and corners (their gaps 0 or a whole cell, up to round-off) and particles
    # outside the grid, clamped into its interior cells, must still find every neighbour
    rng = np.random.default_rng(5)
    h = 0.05
    spec = GridSpec.covering((0, 0, 0), (0.3, 0.3, 0.3), h)
    # random points with one or two coordinates snapped onto a cell face (to round-off); their
    # distances stay generic, so no pair sits at h where the two scans' round-off could differ
    on_faces = rng.uniform(0.0, 0.3, size=(600, 3))
    snap = rng.random(on_faces.shape) < 0.5
    faces = spec.origin + h * rng.integers(1, 8, size=on_faces.shape)
    faces += rng.choice([0.0, 1e-15, -1e-15, 1e-12], size=on_faces.shape)
    on_faces[snap] = faces[snap]
    outside = rng.uniform(-0.1, 0.4, size=(600, 3))  # some beyond the box on every side
    x = np.concatenate([on_faces, outside, rng.uniform(0.0, 0.3, size=(600, 3))])
    xs, cs, start, nbr, cnt, _ = _neighbours(x, spec, radius * h, 1024)
    # the grid's clamping makes a particle outside it a neighbour only of those its cell's runs
    # reach (as before the skipping): compare with the full scan of the same 27 (125) cells
    full = _full_scan(xs, cs, start, spec.dims, radius * h, 1 if radius <= 1.0 else 2)
    for i in range(len(x)):
        assert nbr[i, : cnt[i]].tolist() == full[i]


def _full_scan(x, cell, start, dims, r, k=1) -> list[list[int]]:
    """Every j != i within r in the (2k+1)^3 cells around i's, in the scan's order (no cell
    skipped; the cells past the padded grid left out)."""
    nx, ny, nz = (int(d) for d in dims)
    out = []
    for i in range(len(x)):
        c, row = cell[i], []
        cx, cy, cz = c % nx, (c // nx) % ny, c // (nx * ny)
        for iz in range(max(cz - k, 0), min(cz + k, nz - 1) + 1):
            for iy in range(max(cy - k, 0), min(cy + k, ny - 1) + 1):
                base = nx * (iy + ny * iz)
                for j in range(start[base + max(cx - k, 0)], start[base + min(cx + k, nx - 1) + 1]):
                    if j != i and ((x[i] - x[j]) ** 2).sum() < r * r:
                        row.append(j)
        out.append(row)
    return out


def test_neighbour_overflow_is_reported() -> None:
    x = np.random.default_rng(3).uniform(0, 0.01, size=(200, 3))
    spec = GridSpec.covering((0, 0, 0), (0.1, 0.1, 0.1), 0.05)
    assert _neighbours(x, spec, 0.05, 16)[5] == 199
