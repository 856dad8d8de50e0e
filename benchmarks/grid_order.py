"""LP-grid cell order: tsim's row-major order with contiguous runs against Morton (Z-order).

    python benchmarks/grid_order.py --particles 100000 --threads 2

Both orders sort the same developed dam-break particles by cell and build the same neighbour
list: row-major reads a particle's 27 neighbour cells as 9 contiguous runs, Morton as 27 cells.
Prints the neighbour-build and density-pass times of each (the density pass shows the memory
locality each order gives the hot loops).
"""

import argparse
import time

import numba
import numpy as np
from numba import njit, prange
from step import dam_break

from tsim.sim.solver import Simulation
from tsim.sim.sph.forces import density_pressure
from tsim.sim.sph.grid import bin_particles, build_neighbours, counting_sort, gather_rows


@njit(cache=True)
def _spread3(v: int) -> int:
    out = 0
    for b in range(21):
        out |= ((v >> b) & 1) << (3 * b)
    return out


@njit(cache=True, parallel=True)
def morton_cells(x, origin, cell, out):
    inv = 1.0 / cell
    for i in prange(x.shape[0]):
        ix = int((x[i, 0] - origin[0]) * inv)
        iy = int((x[i, 1] - origin[1]) * inv)
        iz = int((x[i, 2] - origin[2]) * inv)
        out[i] = _spread3(ix) | (_spread3(iy) << 1) | (_spread3(iz) << 2)


@njit(cache=True, parallel=True, fastmath=True)
def morton_neighbours(x, origin, cell, cell_start, h, nbr, nbr_count):
    h2 = h * h
    inv = 1.0 / cell
    last = nbr.shape[1] - 1
    for i in prange(x.shape[0]):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        ix = int((xi - origin[0]) * inv)
        iy = int((yi - origin[1]) * inv)
        iz = int((zi - origin[2]) * inv)
        cnt = 0
        for dz in range(-1, 2):
            for dy in range(-1, 2):
                for dx in range(-1, 2):
                    c = _spread3(ix + dx) | (_spread3(iy + dy) << 1) | (_spread3(iz + dz) << 2)
                    for j in range(cell_start[c], cell_start[c + 1]):
                        ddx = xi - x[j, 0]
                        ddy = yi - x[j, 1]
                        ddz = zi - x[j, 2]
                        r2 = ddx * ddx + ddy * ddy + ddz * ddz
                        nbr[i, min(cnt, last)] = j
                        cnt += (r2 < h2) & (j != i)
        nbr_count[i] = cnt


def best_of(fn, repeat: int = 5) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=100_000)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--warmup", type=int, default=200)
    args = ap.parse_args()
    sim = Simulation(dam_break(args.particles), threads=args.threads)
    for _ in range(args.warmup):
        sim.step()
    x0 = sim.state.x.copy()
    n = x0.shape[0]
    g, h, k = sim.world.grid, sim.params.h, sim.world.constants
    kcap = sim.lp.capacity
    rho, p = np.zeros(n), np.zeros(n)
    order = np.zeros(n, dtype=np.int64)
    cells = np.zeros(n, dtype=np.int64)
    nbr, cnt = np.zeros((n, kcap), dtype=np.int32), np.zeros(n, dtype=np.int32)
    results = {}
    start = np.zeros(g.ncells + 1, dtype=np.int64)
    bin_particles(x0, g.origin, g.cell, g.dims, cells)
    counting_sort(cells, start, order)
    xr = np.zeros_like(x0)
    gather_rows(x0, order, xr)
    cr = cells[order]
    mr = sim.state.m[order]
    args_nb = (xr, cr, start, g.origin, g.cell, g.dims, h, nbr, cnt)
    args_rho = (xr, mr, nbr, cnt, None, k, rho, p)  # no periodic images
    results["row-major, 9 runs (tsim)"] = (
        best_of(lambda: build_neighbours(*args_nb)),
        best_of(lambda: density_pressure(*args_rho)),
        int(cnt.sum()),
    )
    # --- Morton
    bits = int(np.ceil(np.log2(g.dims.max() + 1)))
    mcells = np.zeros(n, dtype=np.int64)
    morton_cells(x0, g.origin, g.cell, mcells)
    mstart = np.zeros((1 << (3 * bits)) + 1, dtype=np.int64)
    counting_sort(mcells, mstart, order)
    xm = np.zeros_like(x0)
    gather_rows(x0, order, xm)
    mm = sim.state.m[order]
    results["Morton, 27 cells"] = (
        best_of(lambda: morton_neighbours(xm, g.origin, g.cell, mstart, h, nbr, cnt)),
        best_of(lambda: density_pressure(xm, mm, nbr, cnt, None, k, rho, p)),
        int(cnt.sum()),
    )
    print(f"particles={n} threads={numba.get_num_threads()} steps_developed={sim.step_count}")
    print("order                     neighbours_ms  density_ms  pairs")
    for name, (tn, td, pairs) in results.items():
        print(f"  {name:<24} {1e3 * tn:12.2f} {1e3 * td:11.2f}  {pairs}")
    sim.close()
    return 0


if __name__ == "__main__":
    from bench_figures import run

    run(main)
