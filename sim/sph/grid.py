"""The LP grid (paper Fig. 1): cells of size h, a locality-preserving cell order, each cell's
particles stored contiguously and re-sorted in place whenever the neighbour list is built on it
(every step, or every few where a Verlet list's skin pays: LPGrid.refresh).

Cell order: plain row-major (x fastest), on a grid padded by one empty cell on every side. With
this order the three cells (ix-1, ix, ix+1) of a row are consecutive, so a particle's 27
neighbouring cells are read as 9 contiguous runs of the particle arrays, with no bounds checks.
Measured in benchmarks/grid_order.py: as fast as Morton order at 100k and 1M particles, and
about 15% faster in the whole step than columns of 16 x 16 cells ordered one after another
(a variant that keeps the sweep's working set small, but splits the runs at column sides).

Periodic axes (x, y; `[domain] periodic`): a particle within h of a periodic face also sees the
particles within h of the opposite face, as images shifted by the period L. The neighbour list
holds such a neighbour as j | code << IMAGE_BITS (code 1..8 the image's shift, `image_shifts`; 0
is no shift), so that every pair loop reads the plain index and the shift with `image_of` and
takes x_ij = x_i - x_j - shift: no particle is copied, and the pair (i, j) and
(j, i) see opposite shifts, so their terms stay antisymmetric. The shift is fixed when the list
is built: the positions may run past a periodic face during the step (the solver wraps them at
its end) and the pair still sees the right image; a wrapped particle has moved by a period, so
a kept list is rebuilt at the next step. The period must be at least 2 h, so that a
pair is within h through one image at most (never a particle's own image).
"""

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange, types
from numba.extending import overload

from tsim.sim.sph.rows import Rows

# a periodic grid's neighbour entry: the particle's index in its low IMAGE_BITS bits, the image
# code (0..8, image_shifts) above them; int32 entries, so a periodic run holds < 2^27 particles.
# (A branch on the entry, j < n or not, halved the pair loops' speed: measured 3.9 -> 8.4 ms for
# the density pass at 19k particles. The masks cost 6%, and nothing where no axis is periodic.)
IMAGE_BITS = 27
IMAGE_MASK = (1 << IMAGE_BITS) - 1


def _no_period() -> np.ndarray:
    return np.zeros(3)


@dataclass(frozen=True)
class GridSpec:
    """Geometry of the LP grid."""

    origin: np.ndarray  # (3,) float64, lower corner of the padded grid, m
    cell: float  # cell edge = h, m
    dims: np.ndarray  # (3,) int64 cell counts including the one-cell padding on each side
    inner: np.ndarray  # (3,) int64 cells covering the domain itself (dims - 2)
    # (3,) float64: the period L along each periodic axis (the domain's extent), 0 along the others, m
    period: np.ndarray = field(default_factory=_no_period)

    @property
    def ncells(self) -> int:
        return int(self.dims[0] * self.dims[1] * self.dims[2])

    @property
    def lo(self) -> np.ndarray:
        """(3,) the lower corner of the domain the grid covers (its first interior cell's), m."""
        return self.origin + self.cell

    @property
    def periodic(self) -> bool:
        """Whether some axis is periodic."""
        return bool(np.any(self.period > 0.0))

    @staticmethod
    def covering(lo, hi, cell: float, periodic=(False, False, False)) -> "GridSpec":
        """The padded grid of cells of edge `cell` that covers the box [lo, hi]; `periodic` (3,)
        says which axes repeat with the box's extent as their period."""
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        inner = np.maximum(np.ceil((hi - lo) / cell - 1e-9).astype(np.int64), 1)
        period = np.where(np.asarray(periodic, dtype=bool), hi - lo, 0.0)
        if period[2] > 0.0:
            raise ValueError("z cannot be periodic")
        return GridSpec(origin=lo - cell, cell=float(cell), dims=inner + 2, inner=inner, period=period)


def image_shifts(period) -> np.ndarray:
    """(9, 2) the shift of each image code along x and y, m: code c stands for the shift
    (sx Lx, sy Ly) with k = (c + 4) % 9, sx = k % 3 - 1, sy = k // 3 - 1 (code 0: none)."""
    out = np.zeros((9, 2))
    for c in range(9):
        k = (c + 4) % 9
        out[c, 0] = (k % 3 - 1) * float(period[0])
        out[c, 1] = (k // 3 - 1) * float(period[1])
    return out


@njit(cache=True, inline="always")
def image_code(sx: int, sy: int) -> int:
    """The code of the image shifted by (sx Lx, sy Ly), sx, sy in -1, 0, 1 (image_shifts)."""
    return (sx + 1 + 3 * (sy + 1) + 5) % 9


def image_of(entry, images):
    """A neighbour list entry as (particle index, shift x, shift y): the neighbour is at
    x_j + shift. In the pair loops (numba) with images None (no periodic axis) the entry is the
    index and the shift is zero at no cost; with the (9, 2) table, j is the entry's low
    IMAGE_BITS bits and its image code the bits above (image_shifts)."""
    if images is None:
        return int(entry), 0.0, 0.0
    c = int(entry) >> IMAGE_BITS
    return int(entry) & IMAGE_MASK, float(images[c, 0]), float(images[c, 1])


@overload(image_of, inline="always")
def _image_of(entry, images):
    if isinstance(images, types.NoneType):
        return lambda entry, images: (entry, 0.0, 0.0)

    def decode(entry, images):
        c = entry >> IMAGE_BITS
        return entry & IMAGE_MASK, images[c, 0], images[c, 1]

    return decode


@njit(cache=True, inline="always")
def image_run(coord: float, period: float, lo: float, origin: float, inv: float, inner: int, h: float):
    """Along one axis, the cells (first, last) whose particles have an image within h of a
    particle at `coord`, and the image's shift sign (0: none): +1 for the particles near the
    lower face seen above the upper one (coord within h of the upper face), -1 the other way."""
    if period <= 0.0:
        return 0, -1, 0
    up = coord + h - period  # the particles below this, at x_j + L, are within h
    if up > lo:
        return 1, min(int((up - origin) * inv), inner), 1
    dn = coord - h + period  # those above this, at x_j - L, are within h
    if dn < lo + period:
        return max(int((dn - origin) * inv), 1), inner, -1
    return 0, -1, 0


@njit(cache=True, parallel=True)
def bin_particles(
    x: np.ndarray, origin: np.ndarray, cell: float, dims: np.ndarray, out_cell: np.ndarray
) -> None:
    """Linear cell index of every particle (x fastest); clamped into the interior cells."""
    inv = 1.0 / cell
    nx, ny, nz = dims[0], dims[1], dims[2]
    for i in prange(x.shape[0]):
        ix = min(max(int((x[i, 0] - origin[0]) * inv), 1), nx - 2)
        iy = min(max(int((x[i, 1] - origin[1]) * inv), 1), ny - 2)
        iz = min(max(int((x[i, 2] - origin[2]) * inv), 1), nz - 2)
        out_cell[i] = ix + nx * (iy + ny * iz)


@njit(cache=True)
def counting_sort(cell: np.ndarray, cell_start: np.ndarray, order: np.ndarray) -> None:
    """Stable counting sort by cell: order[k] is the particle that goes to slot k;
    cell_start[c]..cell_start[c+1] is cell c's slice of the sorted arrays."""
    ncells = cell_start.shape[0] - 1
    cell_start[:] = 0
    for i in range(cell.shape[0]):
        cell_start[cell[i] + 1] += 1
    for c in range(ncells):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    for i in range(cell.shape[0]):
        c = cell[i]
        order[fill[c]] = i
        fill[c] += 1


@njit(cache=True, parallel=True)
def gather_rows(src: np.ndarray, order: np.ndarray, dst: np.ndarray) -> None:
    """dst[k] = src[order[k]] for (N, 3) arrays (the in-place re-sort of the LP grid)."""
    for k in prange(order.shape[0]):
        i = order[k]
        dst[k, 0] = src[i, 0]
        dst[k, 1] = src[i, 1]
        dst[k, 2] = src[i, 2]


@njit(cache=True, parallel=True)
def gather(src: np.ndarray, order: np.ndarray, dst: np.ndarray) -> None:
    """dst[k] = src[order[k]] for (N,) arrays."""
    for k in prange(order.shape[0]):
        dst[k] = src[order[k]]


# a Verlet list's build takes its skin only if the two fastest particles would need this many
# steps or more to close it (else the list is rebuilt every step, within h). The pairs between h
# and h + skin cost the density, force and constraint passes almost what a pair within h does (a
# branch to skip them measured twice as slow: the kernels' own cut-off compiles branch-free), so
# a skin kept for fewer steps costs more in those passes than the builds it saves. Measured on
# benchmarks/step.py's dam break (rebuilt every 5-7 steps with a skin of 0.1 h: the step 1.2-1.3
# times faster) and on the coastline sample (its bulk moves 0.05 h a step: a skin of 0.1 h was
# rebuilt at 95% of the steps, and the recording took 1.08-1.19 times longer).
VERLET_MIN_STEPS = 4

# a neighbour cell is scanned when its box may hold a point within h: its gap to the particle
# squared below h^2 (1 + REACH_SLACK), a margin far above the gaps' round-off (a few ulps of a
# cell) and far below any pair it could add (a candidate that far is never within h)
REACH_SLACK = 1e-9


@njit(cache=True, inline="always")
def _largest(counts: np.ndarray) -> int:
    """The largest of the builds' counts (0 for none), by a plain loop: numba's ndarray.max
    compiles in half a second for each type it meets."""
    largest = 0
    for i in range(counts.shape[0]):
        largest = max(largest, counts[i])
    return largest


@njit(cache=True, inline="always")
def _axis_gaps(xi: float, f: float, cell_size: float):
    """A particle's gaps at coordinate xi to the lower and upper faces of its cell [f, f + cell)
    along one axis (0 where it lies beyond the face: a particle clamped into an interior cell)."""
    return max(xi - f, 0.0), max(f + cell_size - xi, 0.0)


@njit(cache=True, inline="always")
def _gap2(d: int, lo: float, hi: float, cell_size: float) -> float:
    """The squared gap along one axis from a particle to the cell d cells away from its own
    (lo, hi: its gaps to its own cell's faces; 0 for d = 0)."""
    if d < 0:
        g = lo + (-d - 1) * cell_size
    elif d > 0:
        g = hi + (d - 1) * cell_size
    else:
        return 0.0
    return g * g


@njit(cache=True, parallel=True, fastmath=True)
def build_neighbours(
    x: np.ndarray,
    cell: np.ndarray,
    cell_start: np.ndarray,
    origin: np.ndarray,
    cell_size: float,
    dims: np.ndarray,
    radius: float,
    nbr: np.ndarray,
    nbr_count: np.ndarray,
) -> int:
    """Neighbour list of every particle (all j != i with |x_i - x_j| < radius) from the sorted
    arrays: radius = h, or h plus a Verlet list's skin (LPGrid.refresh), at most two cells.

    nbr is (N, K): a particle with K or more neighbours still has its count recorded in
    nbr_count but only the first K-1 are reliable (column K-1 is the branch-free loop's
    scratch slot); returns the largest count, so the caller grows K while it is >= K.
    The candidate loop is branch-free (the index is always written, the count advances only
    for a neighbour): the distance test is unpredictable, about one candidate in six passes.
    Of the cells around a particle's (27 for radius <= cell_size, 125 up to two cells), those
    whose box lies radius or more from it are not scanned (for radius = cell_size a particle in
    the middle of its cell reaches 21 of 27 on average: a quarter of the candidates fewer); the
    run of cells along x is cut at its ends, and clipped to the padded grid (the cells past it
    hold nobody). The list runs cell by cell in the cells' order (z, then y, then x), each cell's
    particles in their rows' order.
    """
    r2max = radius * radius
    reach = r2max * (1.0 + REACH_SLACK)
    nx, ny, nz = dims[0], dims[1], dims[2]
    nxy = nx * ny
    k = 1 if radius <= cell_size else 2
    last = nbr.shape[1] - 1
    n = x.shape[0]
    most = np.zeros(n, dtype=np.int32)
    for i in prange(n):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        c = cell[i]
        cx, cy, cz = c % nx, (c // nx) % ny, c // nxy
        gx_lo, gx_hi = _axis_gaps(xi, origin[0] + cx * cell_size, cell_size)
        gy_lo, gy_hi = _axis_gaps(yi, origin[1] + cy * cell_size, cell_size)
        gz_lo, gz_hi = _axis_gaps(zi, origin[2] + cz * cell_size, cell_size)
        # the run along x: from the lowest to the highest cell within reach of the particle's row
        x_lo, x_hi = 0, 0
        for d in range(1, k + 1):
            if cx - d >= 0 and _gap2(-d, gx_lo, gx_hi, cell_size) < reach:
                x_lo = -d
            if cx + d < nx and _gap2(d, gx_lo, gx_hi, cell_size) < reach:
                x_hi = d
        cnt = 0
        for dz in range(max(-k, -cz), min(k, nz - 1 - cz) + 1):
            gz = _gap2(dz, gz_lo, gz_hi, cell_size)
            if gz >= reach:
                continue
            for dy in range(max(-k, -cy), min(k, ny - 1 - cy) + 1):
                gyz = gz + _gap2(dy, gy_lo, gy_hi, cell_size)
                if gyz >= reach:
                    continue
                base = c + dy * nx + dz * nxy
                lo, hi = x_lo, x_hi
                while lo < 0 and gyz + _gap2(lo, gx_lo, gx_hi, cell_size) >= reach:
                    lo += 1
                while hi > 0 and gyz + _gap2(hi, gx_lo, gx_hi, cell_size) >= reach:
                    hi -= 1
                for j in range(cell_start[base + lo], cell_start[base + hi + 1]):
                    ddx = xi - x[j, 0]
                    ddy = yi - x[j, 1]
                    ddz = zi - x[j, 2]
                    r2 = ddx * ddx + ddy * ddy + ddz * ddz
                    nbr[i, min(cnt, last)] = j
                    cnt += (r2 < r2max) & (j != i)
        nbr_count[i] = cnt
        most[i] = cnt
    return _largest(most)


@njit(cache=True, inline="always", fastmath=True)
def _scan_run(i, xi, yi, zi, x, start, end, ox, oy, enc, h2, nbr, cnt, last):
    """The candidates start..end-1 of particle i seen at x_j + (ox, oy) (entry j | enc), into
    its list (branch-free, as build_neighbours); returns the new count."""
    for j in range(start, end):
        ddx = xi - x[j, 0] - ox
        ddy = yi - x[j, 1] - oy
        ddz = zi - x[j, 2]
        r2 = ddx * ddx + ddy * ddy + ddz * ddz
        nbr[i, min(cnt, last)] = j | enc
        cnt += (r2 < h2) & ((j != i) | (enc != 0))
    return cnt


@njit(cache=True, parallel=True, fastmath=True)
def build_neighbours_periodic(
    x: np.ndarray,
    cell: np.ndarray,
    cell_start: np.ndarray,
    dims: np.ndarray,
    origin: np.ndarray,
    cell_size: float,
    period: np.ndarray,
    radius: float,
    nbr: np.ndarray,
    nbr_count: np.ndarray,
) -> int:
    """build_neighbours on a grid with periodic axes (period (3,), 0 along the others): the runs
    of the particle's own cells (27 of them for radius <= cell_size, up to 125 within two
    cells, clipped to the grid), and along a periodic axis, for a particle within radius of a
    face, the runs of the cells within radius of the opposite face, their particles seen as
    images (entries j | code << IMAGE_BITS, image_shifts). Positions in [lo, hi] along the
    periodic axes when the list is built; radius at most half the shortest period."""
    r2max = radius * radius
    nx, ny, nz = dims[0], dims[1], dims[2]
    nxy = nx * ny
    k = 1 if radius <= cell_size else 2
    last = nbr.shape[1] - 1
    n = x.shape[0]
    inv = 1.0 / cell_size
    lx, ly = period[0], period[1]
    most = np.zeros(n, dtype=np.int32)
    for i in prange(n):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        c = cell[i]
        cx = c % nx
        cy = (c // nx) % ny
        cz = c // nxy
        z0, z1 = max(cz - k, 0), min(cz + k, nz - 1)
        y0, y1 = max(cy - k, 0), min(cy + k, ny - 1)
        x0, x1 = max(cx - k, 0), min(cx + k, nx - 1)
        ax1, bx1, sx1 = image_run(xi, lx, origin[0] + cell_size, origin[0], inv, nx - 2, radius)
        ay1, by1, sy1 = image_run(yi, ly, origin[1] + cell_size, origin[1], inv, ny - 2, radius)
        cnt = 0
        # the particle's own cells (build_neighbours' runs, uncut), then the images' cells
        for iz in range(z0, z1 + 1):
            for iy in range(y0, y1 + 1):
                row = nx * (iy + ny * iz)
                a, b = cell_start[row + x0], cell_start[row + x1 + 1]
                cnt = _scan_run(i, xi, yi, zi, x, a, b, 0.0, 0.0, 0, r2max, nbr, cnt, last)
        if sy1 != 0:  # across the y seam: the rows ay1..by1, x runs as the particle's
            oy, ey = sy1 * ly, image_code(0, sy1) << IMAGE_BITS
            for iz in range(z0, z1 + 1):
                for iy in range(ay1, by1 + 1):
                    row = nx * (iy + ny * iz)
                    a, b = cell_start[row + x0], cell_start[row + x1 + 1]
                    cnt = _scan_run(i, xi, yi, zi, x, a, b, 0.0, oy, ey, r2max, nbr, cnt, last)
        if sx1 != 0:  # across the x seam: the cells ax1..bx1 of the particle's rows
            ox, ex = sx1 * lx, image_code(sx1, 0) << IMAGE_BITS
            for iz in range(z0, z1 + 1):
                for iy in range(y0, y1 + 1):
                    row = nx * (iy + ny * iz)
                    a, b = cell_start[row + ax1], cell_start[row + bx1 + 1]
                    cnt = _scan_run(i, xi, yi, zi, x, a, b, ox, 0.0, ex, r2max, nbr, cnt, last)
        if sx1 != 0 and sy1 != 0:  # across both: the corner's cells
            ox, oy, exy = sx1 * lx, sy1 * ly, image_code(sx1, sy1) << IMAGE_BITS
            for iz in range(z0, z1 + 1):
                for iy in range(ay1, by1 + 1):
                    row = nx * (iy + ny * iz)
                    a, b = cell_start[row + ax1], cell_start[row + bx1 + 1]
                    cnt = _scan_run(i, xi, yi, zi, x, a, b, ox, oy, exy, r2max, nbr, cnt, last)
        nbr_count[i] = cnt
        most[i] = cnt
    return _largest(most)


@njit(cache=True, parallel=True)
def wrap_positions(x: np.ndarray, lo: np.ndarray, period: np.ndarray) -> None:
    """Every position back into [lo, lo + L) along the periodic axes (period > 0)."""
    for i in prange(x.shape[0]):
        for d in range(2):
            p = period[d]
            if p > 0.0:
                x[i, d] = wrapped(x[i, d], lo[d], p)


@njit(cache=True, inline="always")
def wrapped(v: float, lo: float, period: float) -> float:
    """v brought into [lo, lo + period) by whole periods (finite v)."""
    if lo <= v < lo + period:
        return v
    w = v - period * np.floor((v - lo) / period)
    if w >= lo + period:  # round-off at the upper face
        w -= period
    return max(w, lo)


@njit(cache=True, inline="always")
def _top_two(s: float, s1: float, s2: float):
    """The two largest (s1 >= s2) of s1, s2 and s."""
    if s > s1:
        return s, s1
    if s > s2:
        return s1, s
    return s1, s2


@njit(cache=True)
def two_fastest(v: np.ndarray) -> float:
    """The sum of the two largest speeds of v (N,3) (0 for none)."""
    s1 = 0.0
    s2 = 0.0
    for i in range(v.shape[0]):
        s1, s2 = _top_two(v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2], s1, s2)
    return np.sqrt(s1) + np.sqrt(s2)


@njit(cache=True)
def moved_past(x: np.ndarray, x_listed: np.ndarray, skin: float) -> bool:
    """Whether the two largest displacements from x_listed to x sum to skin or more: then a pair
    more than h + skin apart at the list's build may be within h now (its distance shrank by at
    most the sum of its two displacements)."""
    d1 = 0.0
    d2 = 0.0
    for i in range(x.shape[0]):
        dx = x[i, 0] - x_listed[i, 0]
        dy = x[i, 1] - x_listed[i, 1]
        dz = x[i, 2] - x_listed[i, 2]
        d1, d2 = _top_two(dx * dx + dy * dy + dz * dz, d1, d2)
    return np.sqrt(d1) + np.sqrt(d2) >= skin


def brute_force_neighbours(x: np.ndarray, h: float, period=None) -> list[set[int]]:
    """Reference O(N^2) neighbour sets (tests only); with period (3,), by the nearest image along
    the axes whose period is > 0."""
    d = x[:, None, :] - x[None, :, :]
    if period is not None:
        per = np.asarray(period, dtype=np.float64)
        safe = np.where(per > 0, per, 1.0)
        d = np.where(per > 0, d - safe * np.rint(d / safe), d)
    d2 = (d**2).sum(axis=2)
    np.fill_diagonal(d2, np.inf)
    return [set(np.nonzero(row < h * h)[0].tolist()) for row in d2]


class LPGrid:
    """The LP grid's state in a run: every particle's cell, the cells' slices of the sorted
    particle rows (cell_start) and the neighbour list (nbr, count). One instance a run; its
    per-particle arrays are a work group of the particle store (sim.particles), which sizes
    them, and are reused from step to step.

    The step's list may be a Verlet list (`refresh`): built within h + skin, it is kept from
    step to step while no two particles can have come within h of each other unseen, that is
    while the two largest displacements since the build sum to less than the skin; then the
    rows are re-sorted and the list rebuilt. Every pair within h is in it (with others, up to h
    + skin apart, whose kernel terms are zero), so the sums are the same pairs' as a list rebuilt
    every step, in the order of the last build. A skin pays only where the list is kept for a few
    steps: each build takes the skin (up to `skin`) only if the two fastest particles would take
    VERLET_MIN_STEPS steps or more to close it, and none otherwise (the list rebuilt every step
    within h, as with skin = 0).
    """

    def __init__(self, spec: GridSpec, store, capacity: int, skin: float = 0.0) -> None:
        self.spec = spec
        self.store = store
        self.skin = float(skin)  # the largest skin a build may take, m
        if not 0.0 <= self.skin <= spec.cell:
            raise ValueError(f"LP grid: a skin of {self.skin:.6g} m, expected 0 to {spec.cell:.6g} m")
        self._rows = store.rows(_GridRows, capacity)
        self.cell_start = np.zeros(spec.ncells + 1, dtype=np.int64)
        # the shift of each image code of the neighbour list (image_shifts); None: no periodic axis
        self.images = image_shifts(spec.period) if spec.periodic else None
        if spec.periodic and store.n > IMAGE_MASK:
            raise ValueError(f"{store.n} particles: a periodic run holds at most {IMAGE_MASK} (IMAGE_BITS)")
        # the store's generation (ParticleStore.generation) the step's list was built for; -1:
        # none (the rows were re-sorted, or nothing was built yet)
        self._listed = -1
        self.listed_skin = 0.0  # the skin of the list in hand, m
        self.rebuilds = 0  # the step's lists built in the run (refresh)

    def sort(self) -> None:
        """1. Bin the particles and counting-sort them by cell: the store re-stores its rows cell
        by cell (sim.particles.ParticleStore.reorder). The step's list is then the rows' no longer."""
        g, r, st = self.spec, self._rows, self.store
        bin_particles(st.x, g.origin, g.cell, g.dims, r.cell)
        counting_sort(r.cell, self.cell_start, r.order)
        st.reorder(r.order)
        gather(r.cell, r.order, r.cell_sorted)
        self._listed = -1

    def build(self, x: np.ndarray, radius: float) -> None:
        """The neighbour list of the sorted particles within radius (h, or h + skin); grown (and
        rebuilt) when a particle has as many neighbours as it has columns. It is not the step's
        list (refresh's) until refresh says so: a list built here is rebuilt at the next step."""
        self._listed = -1
        most = self._build(x, radius)
        if most >= self.nbr.shape[1]:
            self._rows.nbr = np.zeros((x.shape[0], int(most * 1.25) + 8), dtype=np.int32)
            self._build(x, radius)

    def refresh(self, h: float, dt: float, lap=None) -> bool:
        """The step's neighbour list (of every pair within h) for the store's present positions:
        the last one if it still holds them all, else the rows re-sorted and a list built within
        h + skin (the skin VERLET_MIN_STEPS steps of the two fastest particles at dt need, if
        `skin` allows it, else none). Between builds the rows keep the last build's order and
        cell_sorted is each row's present cell (the contacts' key). Returns whether it rebuilt;
        lap (a phase clock's, or None) is called with "sort" after the sort."""
        st, r, g = self.store, self._rows, self.spec
        skin = self.listed_skin
        if skin > 0.0 and self._listed == st.generation and not moved_past(st.x, r.x_listed, skin):
            bin_particles(st.x, g.origin, g.cell, g.dims, r.cell_sorted)
            return False
        self.sort()
        if lap is not None:
            lap("sort")
        need = VERLET_MIN_STEPS * dt * two_fastest(st.v) if self.skin > 0.0 else math.inf
        skin = self.skin if need <= self.skin else 0.0
        self.build(st.x, h + skin)
        if skin > 0.0:
            r.x_listed[:] = st.x
        self.listed_skin = skin
        self._listed = st.generation
        self.rebuilds += 1
        return True

    def _build(self, x: np.ndarray, radius: float) -> int:
        g = self.spec
        if not g.periodic:
            # fmt: off
            return build_neighbours(
                x, self.cell_sorted, self.cell_start, g.origin, g.cell, g.dims, radius, self.nbr, self.count
            )
            # fmt: on
        # fmt: off
        return build_neighbours_periodic(
            x, self.cell_sorted, self.cell_start, g.dims, g.origin, g.cell, g.period, radius, self.nbr,
            self.count,
        )
        # fmt: on

    @property
    def capacity(self) -> int:
        """Neighbour columns a particle has (one of them build_neighbours' scratch)."""
        return int(self.nbr.shape[1])

    @property
    def nbr(self) -> np.ndarray:
        """(N, capacity) int32: row i's neighbours (with their image codes on a periodic grid)."""
        return self._rows.nbr

    @nbr.setter
    def nbr(self, nbr: np.ndarray) -> None:
        self._rows.nbr = nbr

    @property
    def count(self) -> np.ndarray:
        """(N,) int32: how many of nbr's columns are row i's."""
        return self._rows.count

    @property
    def cell_sorted(self) -> np.ndarray:
        """(N,) int64: the cell of row i after the sort."""
        return self._rows.cell_sorted


class _GridRows(Rows):
    """The LP grid's per-particle arrays."""

    ROWS = ("cell", "cell_sorted", "order", "nbr", "count", "x_listed")

    def __init__(self, n: int, capacity: int) -> None:
        self.cell = np.zeros(n, dtype=np.int64)  # before the sort, by particle
        self.cell_sorted = np.zeros(n, dtype=np.int64)  # after it: the cell of row i
        self.order = np.zeros(n, dtype=np.int64)
        self.nbr = np.zeros((n, capacity), dtype=np.int32)  # the last column is build_neighbours' scratch
        self.count = np.zeros(n, dtype=np.int32)
        self.x_listed = np.zeros((n, 3))  # the positions at the Verlet list's build (LPGrid.refresh)
