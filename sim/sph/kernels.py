"""SPH smoothing kernels: the paper's eqs. (7)-(9) (Mueller, Charypar & Gross 2003) and Wendland's
C2 (Wendland 1995), each inlined into the hot loops of tsim.sim.sph.forces and .colour."""

import math

from numba import njit

# Each kernel takes the distance r (or its square) and the support radius h; all vanish for r > h.
# The normalisation constants are passed in precomputed (one per kernel, see `kernel_constants`)
# so that the hot loops do no divisions by h**9.


def kernel_constants(h: float) -> tuple[float, float, float]:
    """Normalisation constants (poly6, spiky gradient, viscosity Laplacian) for support radius h."""
    poly6 = 315.0 / (64.0 * math.pi * h**9)  # eq. (7)
    spiky_grad = -45.0 / (math.pi * h**6)  # gradient of eq. (8)
    visc_lap = 45.0 / (math.pi * h**6)  # Laplacian of eq. (9)
    return poly6, spiky_grad, visc_lap


@njit(cache=True, fastmath=True, inline="always")
def w_poly6(r2: float, h2: float, c_poly6: float) -> float:
    """eq. (7): W_poly6 = 315/(64 pi h^9) (h^2 - r^2)^3, from the squared distance r2."""
    if r2 >= h2:
        return 0.0
    d = h2 - r2
    return c_poly6 * d * d * d


@njit(cache=True, fastmath=True, inline="always")
def grad_w_poly6_scalar(r2: float, h2: float, c_poly6: float) -> float:
    """dW_poly6/dr divided by r: grad W = this * (x_i - x_j)."""
    if r2 >= h2:
        return 0.0
    d = h2 - r2
    return -6.0 * c_poly6 * d * d


@njit(cache=True, fastmath=True, inline="always")
def w_spiky(r: float, h: float) -> float:
    """eq. (8): W_spiky = 15/(pi h^6) (h - r)^3."""
    if r >= h:
        return 0.0
    d = h - r
    return 15.0 / (math.pi * h**6) * d * d * d


@njit(cache=True, fastmath=True, inline="always")
def grad_w_spiky_scalar(r: float, h: float, c_spiky_grad: float) -> float:
    """eq. (8) gradient magnitude, -45/(pi h^6) (h - r)^2, divided by r: grad W = this * (x_i - x_j).

    Returns 0 at r = 0 (the gradient direction is undefined there; the pair exerts no force).
    """
    if r >= h or r <= 0.0:
        return 0.0
    d = h - r
    return c_spiky_grad * d * d / r


@njit(cache=True, fastmath=True, inline="always")
def w_viscosity(r: float, h: float) -> float:
    """eq. (9): W_viscosity = 15/(2 pi h^3) (-r^3/(2h^3) + r^2/h^2 + h/(2r) - 1)."""
    if r >= h or r <= 0.0:
        return 0.0
    q = r / h
    return 15.0 / (2.0 * math.pi * h**3) * (-0.5 * q * q * q + q * q + 0.5 / q - 1.0)


@njit(cache=True, fastmath=True, inline="always")
def lap_w_viscosity(r: float, h: float, c_visc_lap: float) -> float:
    """Laplacian of eq. (9): 45/(pi h^6) (h - r)."""
    if r >= h:
        return 0.0
    return c_visc_lap * (h - r)


# --- Wendland C2 (Wendland 1995; Dehnen & Aly 2012), the default kernel: its Fourier transform is
# positive, so it has no pairing instability at any neighbour count, which the paper's flat-topped
# poly6 density has at ~50 neighbours. Support radius h (the same h as the paper's kernels), q = r/h:
#     W(r, h) = 21 / (2 pi h^3) (1 - q)^4 (1 + 4 q),   q <= 1


def wendland_constants(h: float) -> tuple[float, float]:
    """Normalisation constants (W, gradient) of the Wendland C2 kernel for support radius h:
    W = c_w (1-q)^4 (1+4q) and grad_i W = c_g (1-q)^3 (x_i - x_j), c_g = -20 c_w / h^2."""
    c_w = 21.0 / (2.0 * math.pi * h**3)
    return c_w, -20.0 * c_w / (h * h)


@njit(cache=True, fastmath=True, inline="always")
def w_wendland(r: float, h: float, c_w: float) -> float:
    """Wendland C2: c_w (1 - q)^4 (1 + 4 q), q = r/h."""
    if r >= h:
        return 0.0
    q = r / h
    d = 1.0 - q
    d2 = d * d
    return c_w * d2 * d2 * (1.0 + 4.0 * q)


@njit(cache=True, fastmath=True, inline="always")
def grad_w_wendland_scalar(r: float, h: float, c_g: float) -> float:
    """dW/dr divided by r for Wendland C2, c_g (1 - q)^3 (c_g < 0): grad W = this * (x_i - x_j).
    Smooth at r = 0 (no division by r)."""
    if r >= h:
        return 0.0
    d = 1.0 - r / h
    return c_g * d * d * d
