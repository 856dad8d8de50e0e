"""The LP grid (paper Fig. 1): cells of size h, a locality-preserving mapping of the cells to a
linear order, each cell's particles stored contiguously and re-sorted in place every step, and
the neighbour list built on it.

The mapping: the grid (padded by one empty cell on every side) is cut into columns of
TILE x TILE cells in x and y that run the full height; columns follow each other, and inside a
column cells go x fastest, then y, then z. Inside a column the three cells (ix-1, ix, ix+1) of a
row are consecutive, so a particle's 27 neighbouring cells are read as 9 contiguous runs (split
in two at a column's side). A column's z-layers are small, so the cells a particle's
neighbours come from stay in cache as the sweep moves on, at a million particles as at ten
thousand; a plain row-major order (TILE = the whole grid) spills the cache once a z-layer of
the grid is larger than it. Measured in benchmarks/grid_order.py, also against Morton order.
"""

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

# Cells per column side of the locality-preserving cell order (see the module docstring).
TILE = 16


@dataclass(frozen=True)
class GridSpec:
    """Geometry of the LP grid."""

    origin: np.ndarray  # (3,) float64, lower corner of the padded grid, m
    cell: float  # cell edge = h, m
    dims: np.ndarray  # (3,) int64 cell counts with the padding; x and y multiples of tile
    inner: np.ndarray  # (3,) int64 cells covering the domain itself
    tile: int = TILE  # cells per column side in x and y

    @property
    def ncells(self) -> int:
        return int(self.dims[0] * self.dims[1] * self.dims[2])

    @staticmethod
    def covering(lo, hi, cell: float, *, tile: int = TILE) -> "GridSpec":
        """The padded grid of cells of edge `cell` that covers the box [lo, hi]."""
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        inner = np.maximum(np.ceil((hi - lo) / cell - 1e-9).astype(np.int64), 1)
        dims = inner + 2
        if tile < 2:
            msg = f"tile = {tile}: expected at least 2 cells per column side"
            raise ValueError(msg)
        dims[:2] = -(-dims[:2] // tile) * tile  # round x and y up to whole columns
        return GridSpec(origin=lo - cell, cell=float(cell), dims=dims, inner=inner, tile=tile)


@njit(cache=True, inline="always")
def cell_id(ix: int, iy: int, iz: int, dims: np.ndarray, tile: int) -> int:
    """Linear index of cell (ix, iy, iz): column (tx, ty), then z, then y, then x in the column."""
    tx = ix // tile
    ty = iy // tile
    col = ty * (dims[0] // tile) + tx
    return ((col * dims[2] + iz) * tile + (iy - ty * tile)) * tile + (ix - tx * tile)


@njit(cache=True, parallel=True)
def bin_particles(x: np.ndarray, origin: np.ndarray, cell: float, dims: np.ndarray,
                  out_cell: np.ndarray, tile: int = TILE) -> None:
    """Linear cell index of every particle; positions are clamped into the interior cells."""
    inv = 1.0 / cell
    nx, ny, nz = dims[0], dims[1], dims[2]
    for i in prange(x.shape[0]):
        ix = min(max(int((x[i, 0] - origin[0]) * inv), 1), nx - 2)
        iy = min(max(int((x[i, 1] - origin[1]) * inv), 1), ny - 2)
        iz = min(max(int((x[i, 2] - origin[2]) * inv), 1), nz - 2)
        out_cell[i] = cell_id(ix, iy, iz, dims, tile)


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


@njit(cache=True, inline="always")
def _scan_run(x, i, xi, yi, zi, s, e, h2, nbr, last, cnt):
    """Test the sorted particles s..e-1 against particle i; branch-free: the index is always
    written, the count advances only for a neighbour (about one candidate in six passes, an
    unpredictable branch)."""
    for j in range(s, e):
        ddx = xi - x[j, 0]
        ddy = yi - x[j, 1]
        ddz = zi - x[j, 2]
        r2 = ddx * ddx + ddy * ddy + ddz * ddz
        nbr[i, min(cnt, last)] = j
        cnt += (r2 < h2) & (j != i)
    return cnt


@njit(cache=True, parallel=True, fastmath=True)
def build_neighbours(x: np.ndarray, origin: np.ndarray, cell_start: np.ndarray, dims: np.ndarray,
                     h: float, nbr: np.ndarray, nbr_count: np.ndarray, tile: int = TILE) -> int:
    """Neighbour list of every particle (all j != i with |x_i - x_j| < h) from the sorted arrays.

    nbr is (N, K): a particle with K or more neighbours still has its count recorded in
    nbr_count but only the first K-1 are reliable (column K-1 is the branch-free loop's
    scratch slot); returns the largest count, so the caller grows K while it is >= K.
    """
    h2 = h * h
    inv = 1.0 / h
    nx, ny, nz = dims[0], dims[1], dims[2]
    last = nbr.shape[1] - 1
    n = x.shape[0]
    most = np.zeros(n, dtype=np.int32)
    for i in prange(n):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        ix = min(max(int((xi - origin[0]) * inv), 1), nx - 2)
        iy = min(max(int((yi - origin[1]) * inv), 1), ny - 2)
        iz = min(max(int((zi - origin[2]) * inv), 1), nz - 2)
        cnt = 0
        for dz in range(-1, 2):
            for dy in range(-1, 2):
                a = cell_id(ix - 1, iy + dy, iz + dz, dims, tile)
                c = cell_id(ix + 1, iy + dy, iz + dz, dims, tile)
                if c == a + 2:  # the row's three cells are consecutive: one run
                    cnt = _scan_run(x, i, xi, yi, zi, cell_start[a], cell_start[c + 1], h2, nbr,
                                    last, cnt)
                else:  # the row crosses a column side: two runs
                    b = cell_id(ix, iy + dy, iz + dz, dims, tile)
                    if b == a + 1:
                        cnt = _scan_run(x, i, xi, yi, zi, cell_start[a], cell_start[b + 1], h2,
                                        nbr, last, cnt)
                        cnt = _scan_run(x, i, xi, yi, zi, cell_start[c], cell_start[c + 1], h2,
                                        nbr, last, cnt)
                    else:
                        cnt = _scan_run(x, i, xi, yi, zi, cell_start[a], cell_start[a + 1], h2,
                                        nbr, last, cnt)
                        cnt = _scan_run(x, i, xi, yi, zi, cell_start[b], cell_start[c + 1], h2,
                                        nbr, last, cnt)
        nbr_count[i] = cnt
        most[i] = cnt
    return most.max() if n > 0 else 0


def brute_force_neighbours(x: np.ndarray, h: float) -> list[set[int]]:
    """Reference O(N^2) neighbour sets (tests only)."""
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(axis=2)
    np.fill_diagonal(d2, np.inf)
    return [set(np.nonzero(row < h * h)[0].tolist()) for row in d2]
