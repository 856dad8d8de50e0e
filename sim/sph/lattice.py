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
