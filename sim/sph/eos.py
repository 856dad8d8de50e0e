"""Equations of state: pressure from density, paper eqs. (10) and (11)."""

from enum import IntEnum

import numpy as np
from numba import njit, prange


class EOS(IntEnum):
    """Equation of state, named after its source (the scene file uses the lower-case name)."""

    IDEAL = 0  # eq. (10), P = k (rho - rho0)
    TAIT = 1  # eq. (11), Tait; Becker & Teschner 2007


EOS_NAMES = {"ideal": EOS.IDEAL, "tait": EOS.TAIT}


def eos_stiffness(eos: EOS, rho0: float, c0: float, gamma: float) -> float:
    """The EOS constant giving sound speed c0 at rest: k = c0^2 (ideal), B = rho0 c0^2/gamma (Tait)."""
    if eos == EOS.IDEAL:
        return c0 * c0
    return rho0 * c0 * c0 / gamma


@njit(cache=True, fastmath=True, inline="always")
def pressure(rho: float, eos: int, rho0: float, stiffness: float, gamma: float) -> float:
    """Pressure of one particle, clamped at 0.

    eq. (10) ideal gas: P = k (rho - rho0); eq. (11) Tait: P = B ((rho/rho0)^gamma - 1).
    The clamp keeps the under-sampled free surface from pulling (tensile instability); the
    geometric constraints hold the fluid together there instead (paper, section 3.2).
    """
    if eos == EOS.IDEAL:
        return max(stiffness * (rho - rho0), 0.0)
    x = rho / rho0
    if gamma == 7.0:
        x2 = x * x
        xg = x2 * x2 * x2 * x
    else:
        xg = x**gamma
    return max(stiffness * (xg - 1.0), 0.0)


@njit(cache=True, parallel=True)
def apply_eos(rho: np.ndarray, p: np.ndarray, eos: int, rho0: float, stiffness: float, gamma: float) -> None:
    """Fill p (N,) from rho (N,) with the chosen equation of state."""
    for i in prange(rho.shape[0]):
        p[i] = pressure(rho[i], eos, rho0, stiffness, gamma)
