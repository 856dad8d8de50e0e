"""The LP grid (paper Fig. 1): cells of size h, a locality-preserving cell order, each cell's
particles stored contiguously and re-sorted in place every step, and the neighbour list built on it.

Cell order: plain row-major (x fastest), on a grid padded by one empty cell on every side. With
this order the three cells (ix-1, ix, ix+1) of a row are consecutive, so a particle's 27
neighbouring cells are read as 9 contiguous runs of the particle arrays, with no bounds checks.
Measured in benchmarks/grid_order.py: as fast as Morton order at 100k and 1M particles, and
about 15% faster in the whole step than columns of 16 x 16 cells ordered one after another
(a variant that keeps the sweep's working set small, but splits the runs at column sides).
"""

from dataclasses import dataclass

import numpy as np
from numba import njit, prange


@dataclass(frozen=True)
class GridSpec:
    """Geometry of the LP grid."""

    origin: np.ndarray  # (3,) float64, lower corner of the padded grid, m
    cell: float  # cell edge = h, m
    dims: np.ndarray  # (3,) int64 cell counts including the one-cell padding on each side
    inner: np.ndarray  # (3,) int64 cells covering the domain itself (dims - 2)

    @property
    def ncells(self) -> int:
        return int(self.dims[0] * self.dims[1] * self.dims[2])

    @staticmethod
    def covering(lo, hi, cell: float) -> "GridSpec":
        """The padded grid of cells of edge `cell` that covers the box [lo, hi]."""
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        inner = np.maximum(np.ceil((hi - lo) / cell - 1e-9).astype(np.int64), 1)
        return GridSpec(origin=lo - cell, cell=float(cell), dims=inner + 2, inner=inner)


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


@njit(cache=True, parallel=True, fastmath=True)
def build_neighbours(
    x: np.ndarray,
    cell: np.ndarray,
    cell_start: np.ndarray,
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
    """
    h2 = h * h
    nx = dims[0]
    nxy = dims[0] * dims[1]
    last = nbr.shape[1] - 1
    n = x.shape[0]
    most = np.zeros(n, dtype=np.int32)
    for i in prange(n):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        c = cell[i]
        cnt = 0
        for dz in range(-1, 2):
            for dy in range(-1, 2):
                base = c + dy * nx + dz * nxy
                for j in range(cell_start[base - 1], cell_start[base + 2]):
                    ddx = xi - x[j, 0]
                    ddy = yi - x[j, 1]
                    ddz = zi - x[j, 2]
                    r2 = ddx * ddx + ddy * ddy + ddz * ddz
                    nbr[i, min(cnt, last)] = j
                    cnt += (r2 < h2) & (j != i)
        nbr_count[i] = cnt
        most[i] = cnt
    return most.max() if n > 0 else 0


def grown_rows(a: np.ndarray, n: int) -> np.ndarray:
    """`a` with n >= len(a) rows, its rows kept and the new ones zero. A view of the leading rows of
    a larger array (what shrink leaves, or an earlier growth's room) grows into that array; else a
    new one is made with room for a quarter more, so that a steady inflow reallocates now and then,
    not every layer."""
    m = a.shape[0]
    base = a.base
    if (
        isinstance(base, np.ndarray)
        and base.shape[0] >= n
        and base.shape[1:] == a.shape[1:]
        and base.dtype == a.dtype
        and base.flags.c_contiguous
        and a.flags.c_contiguous
        and base.ctypes.data == a.ctypes.data
    ):
        out = base[:n]
    else:
        out = np.empty((n + n // 4 + 64, *a.shape[1:]), dtype=a.dtype)[:n]
        out[:m] = a
    out[m:] = 0
    return out


def brute_force_neighbours(x: np.ndarray, h: float) -> list[set[int]]:
    """Reference O(N^2) neighbour sets (tests only)."""
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(axis=2)
    np.fill_diagonal(d2, np.inf)
    return [set(np.nonzero(row < h * h)[0].tolist()) for row in d2]


class LPGrid:
    """The LP grid's state in a run: every particle's cell, the cells' slices of the sorted
    particle arrays (cell_start), the neighbour list within h (nbr, count), and the buffers the
    re-sort gathers into. One instance a run; the arrays are reused from step to step."""

    def __init__(self, spec: GridSpec, n: int, capacity: int) -> None:
        self.spec = spec
        self.cell = np.zeros(n, dtype=np.int64)  # before the sort, by particle
        self.cell_sorted = np.zeros(n, dtype=np.int64)  # after it: the cell of row i
        self.order = np.zeros(n, dtype=np.int64)
        self.cell_start = np.zeros(spec.ncells + 1, dtype=np.int64)
        self.nbr = np.zeros((n, capacity), dtype=np.int32)  # the last column is build_neighbours' scratch
        self.count = np.zeros(n, dtype=np.int32)
        self._rows = np.zeros((n, 3))
        self._ids = np.zeros(n, dtype=np.int64)
        self._values = np.zeros(n)
        self._carry = np.zeros(n)

    def sort(self, st, carried: np.ndarray) -> np.ndarray:
        """1. Bin the particles, counting-sort them by cell and re-store the fluid state `st`
        (x, v, ids, rho, p, m) cell by cell; `carried` (N,), a per-particle value the caller keeps
        from step to step, is re-stored the same way and returned."""
        g = self.spec
        bin_particles(st.x, g.origin, g.cell, g.dims, self.cell)
        counting_sort(self.cell, self.cell_start, self.order)
        for name in ("x", "v"):
            gather_rows(getattr(st, name), self.order, self._rows)
            self._rows, sorted_rows = getattr(st, name), self._rows
            setattr(st, name, sorted_rows)
        gather(st.ids, self.order, self._ids)
        st.ids, self._ids = self._ids, st.ids
        for name in ("rho", "p", "m"):
            gather(getattr(st, name), self.order, self._values)
            self._values, sorted_values = getattr(st, name), self._values
            setattr(st, name, sorted_values)
        gather(carried, self.order, self._carry)
        self._carry, out = carried, self._carry
        gather(self.cell, self.order, self.cell_sorted)
        return out

    def build(self, x: np.ndarray, h: float) -> None:
        """The neighbour list of the sorted particles; grown (and rebuilt) when a particle has
        as many neighbours as it has columns."""
        dims = self.spec.dims
        most = build_neighbours(x, self.cell_sorted, self.cell_start, dims, h, self.nbr, self.count)
        if most >= self.nbr.shape[1]:
            self.nbr = np.zeros((x.shape[0], int(most * 1.25) + 8), dtype=np.int32)
            build_neighbours(x, self.cell_sorted, self.cell_start, dims, h, self.nbr, self.count)

    @property
    def capacity(self) -> int:
        """Neighbour columns a particle has (one of them build_neighbours' scratch)."""
        return int(self.nbr.shape[1])

    def grow(self, n: int) -> None:
        """After particles are added: arrays of n rows (their contents are the next sort's and
        build's to write); those only the grid holds with room to grow (grown_rows)."""
        for name in ("cell", "cell_sorted", "order", "nbr", "count"):
            setattr(self, name, grown_rows(getattr(self, name), n))
        # these trade places with the state's arrays every sort: exactly n rows, as those are
        for name in ("_rows", "_ids", "_values", "_carry"):
            a = getattr(self, name)
            setattr(self, name, np.zeros((n, *a.shape[1:]), dtype=a.dtype))

    def shrink(self, n: int) -> None:
        """After particles are removed: the arrays become views of their first n rows (leading
        rows of C-contiguous arrays stay contiguous), so a steady outflow costs no reallocation."""
        for name in ("cell", "cell_sorted", "order", "nbr", "count", "_rows", "_ids", "_values", "_carry"):
            setattr(self, name, getattr(self, name)[:n])
