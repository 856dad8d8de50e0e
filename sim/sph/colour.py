"""Smoothed colour field (1 at the particles, 0 away from them) sampled on the LP grid's nodes,
for reconstructing the free surface as an isosurface (paper section 3.2)."""

import numpy as np
from numba import njit, prange

from tsim.sim.sph.grid import image_run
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
    period: np.ndarray,
    h: float,
    c_poly6: float,
    out: np.ndarray,
) -> None:
    """c(node) = sum_j (m_j / rho_j) W_poly6(node - x_j), eq. (1) with A = 1.

    x, rho, m are the particles in LP-grid order (cell_start of the grid of cell size `cell`).
    Nodes are the corners of the interior cells: node (a, b, c) of `out` (shape
    (nx-1, ny-1, nz-1)) sits at origin + (a+1, b+1, c+1) * cell; the particles within h of it lie
    in the 8 cells sharing that corner, read as 4 contiguous runs. Along a periodic axis (period
    (3,) > 0; x and y) a node within h of a face also sums the images of the particles within h
    of the opposite face (sim.sph.grid), so the field has no seam there.
    """
    h2 = h * h
    nx = dims[0]
    nxy = dims[0] * dims[1]
    inv = 1.0 / cell
    ax, ay, az = out.shape
    for a in prange(ax):
        for b in range(ay):
            for c in range(az):
                ix, iy, iz = a + 1, b + 1, c + 1
                px = origin[0] + ix * cell
                py = origin[1] + iy * cell
                pz = origin[2] + iz * cell
                ax1, bx1, sx1 = image_run(px, period[0], origin[0] + cell, origin[0], inv, dims[0] - 2, h)
                ay1, by1, sy1 = image_run(py, period[1], origin[1] + cell, origin[1], inv, dims[1] - 2, h)
                s = 0.0
                for dz in range(-1, 1):
                    for ky in range(2):
                        if ky == 0:
                            ya, yb, sy = iy - 1, iy, 0
                        elif sy1 != 0:
                            ya, yb, sy = ay1, by1, sy1
                        else:
                            break
                        qy = py - sy * period[1]
                        for jy in range(ya, yb + 1):
                            row = nx * jy + nxy * (iz + dz)
                            for kx in range(2):
                                if kx == 0:
                                    xa, xb, sx = ix - 1, ix, 0
                                elif sx1 != 0:
                                    xa, xb, sx = ax1, bx1, sx1
                                else:
                                    break
                                qx = px - sx * period[0]
                                for j in range(cell_start[row + xa], cell_start[row + xb + 1]):
                                    ddx = qx - x[j, 0]
                                    ddy = qy - x[j, 1]
                                    ddz = pz - x[j, 2]
                                    r2 = ddx * ddx + ddy * ddy + ddz * ddz
                                    s += m[j] * w_poly6(r2, h2, c_poly6) / rho[j]
                out[a, b, c] = s
