"""SPH density, pressure and viscosity forces (paper section 3.1), over the LP-grid neighbour list."""

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from sim.sph.eos import pressure
from sim.sph.kernels import grad_w_spiky_scalar, lap_w_viscosity, w_poly6


class SPHConstants(NamedTuple):
    """Constants of the hot loops, computed once per run (numba takes a NamedTuple as one argument)."""

    h: float  # support radius, m
    c_poly6: float  # eq. (7) normalisation
    c_spiky_grad: float  # eq. (8) gradient normalisation
    c_visc_lap: float  # eq. (9) Laplacian normalisation
    mass: float  # particle mass, kg
    mass_density: float  # mass used in the density sum, kg: calibrated so the rest lattice has rho0
    rho0: float  # rest density, kg/m^3
    eos: int  # EOS enum value
    stiffness: float  # k (ideal, m^2/s^2) or B (Tait, Pa)
    gamma: float  # Tait exponent
    nu: float  # kinematic viscosity (physical + artificial), m^2/s
    gx: float  # gravity, m/s^2
    gy: float
    gz: float


@njit(cache=True, parallel=True, fastmath=True)
def density_pressure(x: np.ndarray, nbr: np.ndarray, nbr_count: np.ndarray, k: SPHConstants,
                     rho: np.ndarray, p: np.ndarray) -> None:
    """Density by eq. (1) with the poly6 kernel (eq. 7) into rho (N,), then pressure by eq. (10)
    or (11) into p (N,). (Arrays are passed one by one: numba's parallel backend copies arrays
    packed in a tuple, so writes through a tuple would be lost.)"""
    h2 = k.h * k.h
    w0 = w_poly6(0.0, h2, k.c_poly6)
    for i in prange(x.shape[0]):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        s = w0
        for kk in range(min(nbr_count[i], nbr.shape[1])):
            j = nbr[i, kk]
            dx = xi - x[j, 0]
            dy = yi - x[j, 1]
            dz = zi - x[j, 2]
            s += w_poly6(dx * dx + dy * dy + dz * dz, h2, k.c_poly6)
        r = k.mass_density * s
        rho[i] = r
        p[i] = pressure(r, k.eos, k.rho0, k.stiffness, k.gamma)


@njit(cache=True, parallel=True, fastmath=True)
def accelerations(x: np.ndarray, v: np.ndarray, rho: np.ndarray, p: np.ndarray,
                  nbr: np.ndarray, nbr_count: np.ndarray, k: SPHConstants,
                  a: np.ndarray) -> None:
    """Acceleration of every particle: symmetric pressure force, viscosity and gravity.

    Pressure, eq. (3) with the spiky gradient (eq. 8):
        a_i = -sum_j m (p_i/rho_i^2 + p_j/rho_j^2) grad W_spiky(x_i - x_j)
    Viscosity, eqs. (4), (9), with the mean density of the pair so that the pair forces are equal
    and opposite (Mueller et al. 2003 symmetrise by the velocity difference):
        a_i += nu sum_j m (v_j - v_i) / ((rho_i + rho_j)/2) lap W_visc(|x_i - x_j|)
    Every term is antisymmetric in (i, j), so total momentum is conserved to round-off.
    """
    h = k.h
    for i in prange(x.shape[0]):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        vxi, vyi, vzi = v[i, 0], v[i, 1], v[i, 2]
        pi_term = p[i] / (rho[i] * rho[i])
        rhoi = rho[i]
        ax = 0.0
        ay = 0.0
        az = 0.0
        for kk in range(min(nbr_count[i], nbr.shape[1])):
            j = nbr[i, kk]
            dx = xi - x[j, 0]
            dy = yi - x[j, 1]
            dz = zi - x[j, 2]
            r = np.sqrt(dx * dx + dy * dy + dz * dz)
            # eq. (3): symmetric pressure term; grad W = g * (x_i - x_j)
            g = grad_w_spiky_scalar(r, h, k.c_spiky_grad)
            fp = -k.mass * (pi_term + p[j] / (rho[j] * rho[j])) * g
            # eq. (4): viscosity with the pair's mean density
            fv = k.nu * k.mass * lap_w_viscosity(r, h, k.c_visc_lap) * 2.0 / (rhoi + rho[j])
            ax += fp * dx + fv * (v[j, 0] - vxi)
            ay += fp * dy + fv * (v[j, 1] - vyi)
            az += fp * dz + fv * (v[j, 2] - vzi)
        a[i, 0] = ax + k.gx
        a[i, 1] = ay + k.gy
        a[i, 2] = az + k.gz


@njit(cache=True, parallel=True, fastmath=True)
def predict(x: np.ndarray, v: np.ndarray, a: np.ndarray, dt: float, x_pred: np.ndarray) -> None:
    """Symplectic Euler prediction: v += dt a (in place), x_pred = x + dt v."""
    for i in prange(x.shape[0]):
        for d in range(3):
            vi = v[i, d] + dt * a[i, d]
            v[i, d] = vi
            x_pred[i, d] = x[i, d] + dt * vi
