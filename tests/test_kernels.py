"""The kernels: the paper's (eqs. 7-9) and the default's Wendland C2, normalised, non-negative,
compact, and their derivatives match finite differences."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from tsim.sim.sph.kernels import (
    grad_w_poly6_scalar,
    grad_w_spiky_scalar,
    grad_w_wendland_scalar,
    kernel_constants,
    lap_w_viscosity,
    w_poly6,
    w_spiky,
    w_viscosity,
    w_wendland,
    wendland_constants,
)

H = 0.04


def _w(name: str, r: float, h: float = H) -> float:
    c_poly6, _, _ = kernel_constants(h)
    if name == "wendland":
        return w_wendland(r, h, wendland_constants(h)[0])
    if name == "poly6":
        return w_poly6(r * r, h * h, c_poly6)
    if name == "spiky":
        return w_spiky(r, h)
    return w_viscosity(r, h)


@pytest.mark.parametrize("name", ["poly6", "spiky", "viscosity", "wendland"])
@pytest.mark.parametrize("h", [0.01, 0.04, 1.0])
def test_kernel_integrates_to_one(name: str, h: float) -> None:
    # integral of W over the ball of radius h, 4 pi r^2 dr; quad is accurate to ~1e-10, the
    # viscosity kernel's integrable 1/r singularity included (r^2 * h/(2r) is finite)
    val, _ = quad(lambda r: 4 * math.pi * r * r * _w(name, r, h), 0.0, h, limit=200)
    assert val == pytest.approx(1.0, rel=1e-8)


@pytest.mark.parametrize("name", ["poly6", "spiky", "viscosity", "wendland"])
def test_kernel_non_negative_and_compact(name: str) -> None:
    rs = np.linspace(1e-6, 1.5 * H, 400)
    vals = np.array([_w(name, r) for r in rs])
    assert np.all(vals >= 0.0)
    assert np.all(vals[rs >= H] == 0.0)


@pytest.mark.parametrize("r", [0.1 * H, 0.37 * H, 0.5 * H, 0.81 * H, 0.99 * H])
def test_gradients_match_finite_differences(r: float) -> None:
    # central differences with step 1e-7 h: truncation ~ step^2 * W''' and round-off ~ eps/step;
    # both well below 1e-5 relative for these smooth polynomials
    c_poly6, c_spiky, c_visc = kernel_constants(H)
    e = 1e-7 * H
    fd_spiky = (w_spiky(r + e, H) - w_spiky(r - e, H)) / (2 * e)
    assert grad_w_spiky_scalar(r, H, c_spiky) * r == pytest.approx(fd_spiky, rel=1e-5)
    fd_poly6 = (_w("poly6", r + e) - _w("poly6", r - e)) / (2 * e)
    assert grad_w_poly6_scalar(r * r, H * H, c_poly6) * r == pytest.approx(fd_poly6, rel=1e-5)


@pytest.mark.parametrize("r", [0.0, 0.1 * H, 0.37 * H, 0.5 * H, 0.81 * H, 0.99 * H, H, 1.2 * H])
def test_wendland_gradient_matches_finite_differences(r: float) -> None:
    # grad_w_wendland_scalar is dW/dr / r (grad W = it times x_ij): against central differences
    # as above; at r = 0 it is finite (the kernel's peak is smooth: no force, no 0/0) and beyond
    # the support zero
    c_w, c_g = wendland_constants(H)
    e = 1e-7 * H
    if r == 0.0:
        # W ~ c_w (1 - 10 q^2): dW/dr / r -> -20 c_w / h^2 = c_g
        assert grad_w_wendland_scalar(0.0, H, c_g) == pytest.approx(c_g, rel=1e-12)
        return
    if r >= H:
        assert grad_w_wendland_scalar(r, H, c_g) == 0.0 and w_wendland(r, H, c_w) == 0.0
        return
    fd = (w_wendland(r + e, H, c_w) - w_wendland(r - e, H, c_w)) / (2 * e)
    assert grad_w_wendland_scalar(r, H, c_g) * r == pytest.approx(fd, rel=1e-5)


def test_wendland_is_c2_at_its_support() -> None:
    # C2: W, W' and W'' all vanish at r = h, so a neighbour crossing the support edge adds no jump
    # to the density or the force (the reason it is the default); one-sided differences of step
    # 1e-4 h inside the edge: W ~ (1-q)^4, so W, W', W'' are O(e^4), O(e^3), O(e^2) there
    c_w, _ = wendland_constants(H)
    e = 1e-4 * H
    w = [w_wendland(H - k * e, H, c_w) for k in range(3)]
    peak = w_wendland(0.0, H, c_w)
    assert w[0] == 0.0
    assert abs((w[0] - w[1]) / e) < 1e-6 * peak / H
    assert abs((w[0] - 2 * w[1] + w[2]) / e**2) < 1e-3 * peak / H**2


@pytest.mark.parametrize("r", [0.2 * H, 0.5 * H, 0.9 * H])
def test_viscosity_laplacian_matches_finite_differences(r: float) -> None:
    # radial Laplacian W'' + 2 W'/r from central differences; step 1e-4 h keeps round-off of the
    # second difference (~eps/step^2 * W) below 1e-4 relative
    _, _, c_visc = kernel_constants(H)
    e = 1e-4 * H
    w0, wp, wm = _w("visc", r), _w("visc", r + e), _w("visc", r - e)
    lap = (wp - 2 * w0 + wm) / e**2 + 2.0 / r * (wp - wm) / (2 * e)
    assert lap_w_viscosity(r, H, c_visc) == pytest.approx(lap, rel=1e-4)


def test_spiky_gradient_vanishes_at_origin() -> None:
    # the spiky gradient direction is undefined at r = 0: the pair must exert no force
    _, c_spiky, _ = kernel_constants(H)
    assert grad_w_spiky_scalar(0.0, H, c_spiky) == 0.0


def test_wall_half_space_integrals() -> None:
    # sim.sph.boundary.wall_table, the Wendland C2 kernel's integrals over the half-space behind
    # a wall, checked against what a half of the whole kernel must give at d = 0: W integrates to
    # 1/2 over half the space, its normalisation matrix (the identity over all space) to 1/2 along
    # and across the wall, and the plane integral of W through the centre is 3/(2h) (analytic:
    # 21/h (1 - 3/2 + 4/7)); and all vanish at d = h. Quadrature on 4097 points: 1e-5
    from tsim.sim.sph.boundary import wall_table

    h = 0.7
    t = wall_table(h)
    a, c, tn, tt, j = t[0]
    assert a == pytest.approx(1.5 / h, rel=1e-5)
    assert c == pytest.approx(0.5, rel=1e-5)
    assert tn == pytest.approx(0.5, rel=1e-5)
    assert tt == pytest.approx(0.5, rel=1e-5)
    assert j < 0.0
    assert np.allclose(t[-1], 0.0, atol=1e-12)
    # A(d) = -dC/dd: the concentration share falls off as the plane integral says
    d = np.linspace(0.0, h, t.shape[0])
    assert np.allclose(-np.gradient(t[:, 1], d)[5:-5], t[5:-5, 0], rtol=2e-3, atol=1e-6 / h)
