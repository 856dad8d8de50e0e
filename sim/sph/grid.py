"""The LP grid (paper Fig. 1): cells of size h, a locality-preserving cell order, each cell's
particles stored contiguously and re-sorted in place every step, and the neighbour list built on it.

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
its end) and the pair still sees the right image. The period must be at least 2 h, so that a
pair is within h through one image at most (never a particle's own image).
"""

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


# a neighbour cell is scanned when its box may hold a point within h: its gap to the particle
# squared below h^2 (1 + REACH_SLACK), a margin far above the gaps' round-off (a few ulps of a
# cell) and far below any pair it could add (a candidate that far is never within h)
REACH_SLACK = 1e-9


@njit(cache=True, parallel=True, fastmath=True)
def build_neighbours(
    x: np.ndarray,
    cell: np.ndarray,
    cell_start: np.ndarray,
    origin: np.ndarray,
    cell_size: float,
    dims: np.ndarray,
    h: float,
    nbr: np.ndarray,
    nbr_count: np.ndarray,
) -> int:
    """Neighbour list of every particle (all j != i with |x_i - x_j| < h) from the sorted arrays.

    nbr is (N, K): a particle with K or more neighbours still has its count recorded in
    nbr_count but only the first K-1 are reliable (column K-1 is the branch-free loop's
    scratch slot); returns the largest count, so the caller grows K while it is >= K.
    The candidate loop is branch-free (the index is always written, the count advances only
    for a neighbour): the distance test is unpredictable, about one candidate in six passes.
    Of the 27 cells around a particle's, those whose box lies h or more from it are not
    scanned (a particle in the middle of its cell reaches 21 of them on average: a quarter of
    the candidates fewer); the run of three cells along x is cut at its ends, so the list is the
    same, in the same order, as the whole scan's.
    """
    h2 = h * h
    reach = h2 * (1.0 + REACH_SLACK)
    nx = dims[0]
    nxy = dims[0] * dims[1]
    last = nbr.shape[1] - 1
    n = x.shape[0]
    most = np.zeros(n, dtype=np.int32)
    for i in prange(n):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        c = cell[i]
        # the particle's gaps to its cell's faces, below (-) and above (+), along each axis
        # (0 where it lies beyond the face: a particle clamped into an interior cell)
        fx = origin[0] + (c % nx) * cell_size
        fy = origin[1] + ((c // nx) % dims[1]) * cell_size
        fz = origin[2] + (c // nxy) * cell_size
        gx_lo, gx_hi = max(xi - fx, 0.0) ** 2, max(fx + cell_size - xi, 0.0) ** 2
        gy_lo, gy_hi = max(yi - fy, 0.0) ** 2, max(fy + cell_size - yi, 0.0) ** 2
        gz_lo, gz_hi = max(zi - fz, 0.0) ** 2, max(fz + cell_size - zi, 0.0) ** 2
        cnt = 0
        for dz in range(-1, 2):
            gz = gz_lo if dz < 0 else (gz_hi if dz > 0 else 0.0)
            for dy in range(-1, 2):
                gyz = gz + (gy_lo if dy < 0 else (gy_hi if dy > 0 else 0.0))
                if gyz >= reach:
                    continue
                base = c + dy * nx + dz * nxy
                first = cell_start[base - 1] if gyz + gx_lo < reach else cell_start[base]
                end = cell_start[base + 2] if gyz + gx_hi < reach else cell_start[base + 1]
                for j in range(first, end):
                    ddx = xi - x[j, 0]
                    ddy = yi - x[j, 1]
                    ddz = zi - x[j, 2]
                    r2 = ddx * ddx + ddy * ddy + ddz * ddz
                    nbr[i, min(cnt, last)] = j
                    cnt += (r2 < h2) & (j != i)
        nbr_count[i] = cnt
        most[i] = cnt
    return most.max() if n > 0 else 0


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
    h: float,
    nbr: np.ndarray,
    nbr_count: np.ndarray,
) -> int:
    """build_neighbours on a grid with periodic axes (period (3,), 0 along the others): the 9
    runs of the particle's own cells, and along a periodic axis, for a particle within h of a
    face, the runs of the cells within h of the opposite face, their particles seen as images
    (entries j | code << IMAGE_BITS, image_shifts). Positions in [lo, hi] along the periodic axes."""
    h2 = h * h
    nx, ny = dims[0], dims[1]
    nxy = nx * ny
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
        ax1, bx1, sx1 = image_run(xi, lx, origin[0] + cell_size, origin[0], inv, nx - 2, h)
        ay1, by1, sy1 = image_run(yi, ly, origin[1] + cell_size, origin[1], inv, ny - 2, h)
        cnt = 0
        # the particle's own 27 cells (build_neighbours' 9 runs), then the images' cells
        for dz in range(-1, 2):
            for dy in range(-1, 2):
                base = c + dy * nx + dz * nxy
                a, b = cell_start[base - 1], cell_start[base + 2]
                cnt = _scan_run(i, xi, yi, zi, x, a, b, 0.0, 0.0, 0, h2, nbr, cnt, last)
        if sy1 != 0:  # across the y seam: the rows ay1..by1, x runs as the particle's
            oy, ey = sy1 * ly, image_code(0, sy1) << IMAGE_BITS
            for dz in range(-1, 2):
                for iy in range(ay1, by1 + 1):
                    row = nx * (iy + ny * (cz + dz))
                    a, b = cell_start[row + cx - 1], cell_start[row + cx + 2]
                    cnt = _scan_run(i, xi, yi, zi, x, a, b, 0.0, oy, ey, h2, nbr, cnt, last)
        if sx1 != 0:  # across the x seam: the cells ax1..bx1 of the particle's rows
            ox, ex = sx1 * lx, image_code(sx1, 0) << IMAGE_BITS
            for dz in range(-1, 2):
                for dy in range(-1, 2):
                    row = nx * (cy + dy + ny * (cz + dz))
                    a, b = cell_start[row + ax1], cell_start[row + bx1 + 1]
                    cnt = _scan_run(i, xi, yi, zi, x, a, b, ox, 0.0, ex, h2, nbr, cnt, last)
        if sx1 != 0 and sy1 != 0:  # across both: the corner's cells
            ox, oy, exy = sx1 * lx, sy1 * ly, image_code(sx1, sy1) << IMAGE_BITS
            for dz in range(-1, 2):
                for iy in range(ay1, by1 + 1):
                    row = nx * (iy + ny * (cz + dz))
                    a, b = cell_start[row + ax1], cell_start[row + bx1 + 1]
                    cnt = _scan_run(i, xi, yi, zi, x, a, b, ox, oy, exy, h2, nbr, cnt, last)
        nbr_count[i] = cnt
        most[i] = cnt
    return most.max() if n > 0 else 0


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
    particle rows (cell_start) and the neighbour list within h (nbr, count). One instance a run;
    its per-particle arrays are a work group of the particle store (sim.particles), which sizes
    them, and are reused from step to step."""

    def __init__(self, spec: GridSpec, store, capacity: int) -> None:
        self.spec = spec
        self.store = store
        self._rows = store.rows(_GridRows, capacity)
        self.cell_start = np.zeros(spec.ncells + 1, dtype=np.int64)
        # the shift of each image code of the neighbour list (image_shifts); None: no periodic axis
        self.images = image_shifts(spec.period) if spec.periodic else None
        if spec.periodic and store.n > IMAGE_MASK:
            raise ValueError(f"{store.n} particles: a periodic run holds at most {IMAGE_MASK} (IMAGE_BITS)")

    def sort(self) -> None:
        """1. Bin the particles and counting-sort them by cell: the store re-stores its rows cell
        by cell (sim.particles.ParticleStore.reorder)."""
        g, r, st = self.spec, self._rows, self.store
        bin_particles(st.x, g.origin, g.cell, g.dims, r.cell)
        counting_sort(r.cell, self.cell_start, r.order)
        st.reorder(r.order)
        gather(r.cell, r.order, r.cell_sorted)

    def build(self, x: np.ndarray, h: float) -> None:
        """The neighbour list of the sorted particles; grown (and rebuilt) when a particle has
        as many neighbours as it has columns."""
        most = self._build(x, h)
        if most >= self.nbr.shape[1]:
            self._rows.nbr = np.zeros((x.shape[0], int(most * 1.25) + 8), dtype=np.int32)
            self._build(x, h)

    def _build(self, x: np.ndarray, h: float) -> int:
        g = self.spec
        if not g.periodic:
            # fmt: off
            return build_neighbours(
                x, self.cell_sorted, self.cell_start, g.origin, g.cell, g.dims, h, self.nbr, self.count
            )
            # fmt: on
        # fmt: off
        return build_neighbours_periodic(
            x, self.cell_sorted, self.cell_start, g.dims, g.origin, g.cell, g.period, h, self.nbr, self.count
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

    ROWS = ("cell", "cell_sorted", "order", "nbr", "count")

    def __init__(self, n: int, capacity: int) -> None:
        self.cell = np.zeros(n, dtype=np.int64)  # before the sort, by particle
        self.cell_sorted = np.zeros(n, dtype=np.int64)  # after it: the cell of row i
        self.order = np.zeros(n, dtype=np.int64)
        self.nbr = np.zeros((n, capacity), dtype=np.int32)  # the last column is build_neighbours' scratch
        self.count = np.zeros(n, dtype=np.int32)
