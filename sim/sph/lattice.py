"""Hexagonal close-packed lattice of the paper's eq. (5), for filling water volumes."""

import math

import numpy as np

# HCP number density for spheres of radius r: one particle per 4*sqrt(2)*r^3 (packing 0.7405).
HCP_VOLUME_PER_PARTICLE = 4.0 * math.sqrt(2.0)  # times r^3


def hcp_points(lo, hi, r: float) -> np.ndarray:
    """Centres of radius-r spheres in HCP packing filling the box [lo, hi] (spheres inside the box).

    eq. (5): [x, y, z] = [2i + ((j + k) mod 2), sqrt(3) (j + (k mod 2)/3), 2 sqrt(6)/3 k] r,
    offset by r from the lower corner so that every sphere lies inside the box.
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    ext = hi - lo - 2.0 * r
    if np.any(ext < -1e-12 * max(1.0, float(np.max(np.abs(hi))))):
        return np.zeros((0, 3))
    ext = np.maximum(ext, 0.0)
    dy = math.sqrt(3.0) * r
    dz = 2.0 * math.sqrt(6.0) / 3.0 * r
    ni = int(math.floor(ext[0] / (2.0 * r) + 1e-9)) + 1
    nj = int(math.floor(ext[1] / dy + 1e-9)) + 1
    nk = int(math.floor(ext[2] / dz + 1e-9)) + 1
    i, j, k = np.meshgrid(np.arange(ni), np.arange(nj), np.arange(nk), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    x = (2.0 * i + ((j + k) % 2)) * r
    y = math.sqrt(3.0) * (j + (k % 2) / 3.0) * r
    z = dz * k
    pts = np.stack([x, y, z], axis=1) + lo + r
    tol = 1e-9 * r
    keep = np.all(pts <= hi - r + tol, axis=1)
    return np.ascontiguousarray(pts[keep])


def hcp_shells(max_count: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour shells of the HCP lattice with r = 1: distances and cumulative neighbour counts."""
    n = 9
    pts = hcp_points((-2 * n, -2 * n, -2 * n), (2 * n, 2 * n, 2 * n), 1.0)
    centre = pts[np.argmin(np.linalg.norm(pts - pts.mean(axis=0), axis=1))]
    d = np.linalg.norm(pts - centre, axis=1)
    d = np.sort(d[d > 1e-9])
    shells, counts = np.unique(np.round(d, 6), return_counts=True)
    cum = np.cumsum(counts)
    keep = cum <= max_count
    return shells[keep], cum[keep]


def hcp_fill(lo, hi, r: float, periodic=(False, False, False)) -> tuple[np.ndarray, np.ndarray]:
    """The HCP lattice of eq. (5) fitted to the box [lo, hi]: the points and the pitches (3,) of
    the cells they centre.

    The number of rows, columns and layers is the box's extent over the lattice pitch (2r,
    sqrt(3) r, 2 sqrt(6)/3 r), rounded, and the pitches are stretched (by at most half a pitch over
    the extent) so that each point is the centre of one of n_x n_y n_z equal cells that tile the
    box: the rows start half a pitch from the x faces, the layers half a pitch from the z faces,
    and the rows of a layer a third and two thirds of a pitch from the y faces (the offsets of
    eq. 5, centred, so that the lattice is symmetric in the box). Points closer to a face than the
    particle radius are the caller's to move (a wall) or drop (a solid); the volume each point
    holds is the box's over their number.

    Along an axis of `periodic` (x, y; the box spanning the period) the lattice tiles across the
    seam: along x the odd rows, offset by half a pitch, hold every point (the last one wraps to
    the lower face); along y the row count is rounded to an even number (at most a pitch more
    stretch), so that the rows' alternating x offsets go on across the seam. The image of the
    last row then stands one pitch from the first, as every other row does.
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    per = np.asarray(periodic, dtype=bool)
    if per[2]:
        raise ValueError("z cannot be periodic")
    ext = hi - lo
    pitch = np.array([2.0, math.sqrt(3.0), 2.0 * math.sqrt(6.0) / 3.0]) * r
    n = np.maximum(1, np.rint(ext / pitch)).astype(np.int64)
    if per[1]:
        n[1] = max(2, 2 * int(np.rint(ext[1] / (2.0 * pitch[1]))))
    p = ext / n
    i, j, k = np.meshgrid(np.arange(n[0]), np.arange(n[1]), np.arange(n[2]), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    odd = (j + k) % 2 == 1
    x = (i + 0.5 + 0.5 * odd) * p[0]
    y = (j + (1.0 + (k % 2)) / 3.0) * p[1]
    z = (k + 0.5) * p[2]
    if per[0]:
        x = np.where(x >= ext[0] * (1.0 - 1e-12), np.maximum(x - ext[0], 0.0), x)
        keep = np.ones(i.shape, dtype=bool)
    else:
        # the odd rows, offset by half a pitch, hold one point fewer (their cells end half a cell
        # short of both faces; the caller spreads the points over the gaps)
        keep = (~odd | (i < n[0] - 1)) if n[0] > 1 else np.ones(i.shape, dtype=bool)
    pts = np.stack([x, y, z], axis=1)[keep] + lo
    return np.ascontiguousarray(pts), p
