"""Smoothed colour field (1 at the particles, 0 away from them) sampled on the LP grid's nodes,
for reconstructing the free surface as an isosurface (paper section 3.2)."""

import numpy as np
from numba import njit, prange

from tsim.sim.sph.kernels import w_poly6


@njit(cache=True, parallel=True, fastmath=True)
def colour_field(
    x: np.ndarray,
    rho: np.ndarray,
    m: np.ndarray,
    cell_start: np.ndarray,
    dims: np.ndarray,
    origin: np.ndarray,
    cell: float,
    h: float,
    c_poly6: float,
    out: np.ndarray,
) -> None:
    """c(node) = sum_j (m_j / rho_j) W_poly6(node - x_j), eq. (1) with A = 1.

    x, rho, m are the particles in LP-grid order (cell_start of the grid of cell size `cell`).
    Nodes are the corners of the interior cells: node (a, b, c) of `out` (shape
    (nx-1, ny-1, nz-1)) sits at origin + (a+1, b+1, c+1) * cell; the particles within h of it lie
    in the 8 cells sharing that corner, read as 4 contiguous runs.
    """
    h2 = h * h
    nx = dims[0]
    nxy = dims[0] * dims[1]
    ax, ay, az = out.shape
    for a in prange(ax):
        for b in range(ay):
            for c in range(az):
                ix, iy, iz = a + 1, b + 1, c + 1
                px = origin[0] + ix * cell
                py = origin[1] + iy * cell
                pz = origin[2] + iz * cell
                s = 0.0
                for dz in range(-1, 1):
                    for dy in range(-1, 1):
                        base = ix + nx * (iy + dy) + nxy * (iz + dz)
                        for j in range(cell_start[base - 1], cell_start[base + 1]):
                            ddx = px - x[j, 0]
                            ddy = py - x[j, 1]
                            ddz = pz - x[j, 2]
                            s += m[j] * w_poly6(ddx * ddx + ddy * ddy + ddz * ddz, h2, c_poly6) / rho[j]
                out[a, b, c] = s
