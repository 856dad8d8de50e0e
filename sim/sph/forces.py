"""SPH density, pressure and viscosity (paper section 3.1) over the LP-grid neighbour list, in two
formulations, both with per-particle masses m_j:

- "wendland" (the default): Wendland C2 kernel for everything, density carried by the continuity
  equation with a delta-SPH density diffusion (Molteni & Colagrossi 2009) less its hydrostatic part
  (Fourtakas et al. 2019), the symmetric pressure force of eq. (3) and Morris et al.'s (1997)
  viscosity.
- "paper": the paper's own kernels, density by the summation of eq. (1) with poly6 (eq. 7),
  pressure force with the spiky gradient (eq. 8), viscosity with the viscosity kernel's
  Laplacian (eqs. 4, 9).

Along a periodic axis a neighbour list entry may stand for the image of a particle across the
seam (sim.sph.grid): every pair loop reads it with `image_of` and takes x_ij = x_i - x_j - shift,
so the pair's terms keep their antisymmetry there. Where no axis is periodic the loops are
compiled with images = None and read the entry as the index, at no cost.
"""

from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from tsim.sim.sph.eos import pressure
from tsim.sim.sph.grid import image_of
from tsim.sim.sph.kernels import (
    grad_w_spiky_scalar,
    grad_w_wendland_scalar,
    lap_w_viscosity,
    w_poly6,
    w_wendland,
)

# particle shifting: no shift where the concentration is below SHIFT_FREE (free spray), only the
# part tangent to the surface within SHIFT_SURFACE_BAND of full concentration (the initial
# relaxation, sim.fill.relax)
SHIFT_FREE = 0.55
SHIFT_SURFACE_BAND = 0.02
# the run's shifting ([fluid] shifting = "sun2017", shift_displacement): by the smallest eigenvalue
# lam of the correction's matrix M, none at the free surface (lam < SHIFT_FREE), only the part
# tangent to it in its vicinity (lam < SHIFT_VICINITY; Sun et al. 2017 use 0.55 and ~0.9); at most
# SHIFT_STEP_LIMIT spacings a step; only along a closed wall within SHIFT_WALL_BAND spacings of it
# (the wall's constraint holds the first layer; a shift across it would be undone as a kick)
SHIFT_VICINITY = 0.9
SHIFT_STEP_LIMIT = 0.05
SHIFT_WALL_BAND = 0.75
# Sun et al.'s (2017) anti-clumping weight R of the shifting's gradient (with their n = 4)
SHIFT_ANTI_CLUMPING = 0.2
# the continuity density's floor, a fraction of rho0 (integrate_density). The pressure is 0 below
# rho0 (the EOS's clamp), so a density there sets only the particle's volume m/rho in its
# neighbours' sums. A spray particle flying apart from its few neighbours would otherwise thin
# without bound (0.07 rho0 in a 3D dam break's splash); the density diffusion, weighted by those
# volumes, then overshoots to negative densities and the run blows up. The water's own acoustic
# range (|rho - rho0| ~ (v_max / c0)^2 ~ 1%) stays above the floor: a settled tank never meets it
# (its least density 0.989 rho0), while a floor at rho0 itself moves the tank's pressure slope.
DENSITY_FLOOR = 0.9


class Kernel(IntEnum):
    """The SPH formulation (the scene file's [fluid] kernel, lower case)."""

    PAPER = 0  # poly6 summation density, spiky pressure gradient, viscosity-kernel Laplacian
    WENDLAND = 1  # Wendland C2, continuity density with delta-SPH diffusion, Morris viscosity


KERNEL_NAMES = {"paper": Kernel.PAPER, "wendland": Kernel.WENDLAND}


class SPHConstants(NamedTuple):
    """Constants of the hot loops, computed once per run (numba takes a NamedTuple as one argument)."""

    h: float  # support radius, m
    c_poly6: float  # eq. (7) normalisation
    c_spiky_grad: float  # eq. (8) gradient normalisation
    c_visc_lap: float  # eq. (9) Laplacian normalisation
    c_wendland_grad: float  # Wendland C2 gradient constant, grad W = c (1-q)^3 (x_i - x_j)
    density_scale: float  # "paper": rho_i = density_scale sum_j m_j W_poly6 (rest lattice -> rho0)
    rho0: float  # rest density, kg/m^3
    c0: float  # numerical speed of sound, m/s
    eos: int  # the equation of state, an EOS (sim.sph.eos) as int
    stiffness: float  # k (ideal, m^2/s^2) or B (Tait, Pa)
    gamma: float  # Tait exponent
    rho_min: float  # the continuity density's floor, kg/m^3 (DENSITY_FLOOR rho0; "wendland")
    nu: float  # kinematic viscosity (physical + artificial), m^2/s
    diffusion: float  # delta-SPH coefficient delta * h * c0, m^2/s (h the support = 2 x smoothing length)
    eta2: float  # regularisation of 1/r^2 in the viscosity and diffusion terms, m^2
    spacing: float  # the particle spacing, m
    shifting: bool  # whether the density pass finds the shifting's gradient and surface indicator
    shift_clump: float  # the shifting's anti-clumping weight R (Sun et al. 2017), dimensionless
    gx: float  # gravity, m/s^2
    gy: float
    gz: float


@njit(cache=True, fastmath=True, inline="always")
def smallest_eigenvalue(a: float, b: float, c: float, d: float, e: float, f: float) -> float:
    """The smallest eigenvalue of the symmetric 3x3 [[a, d, e], [d, b, f], [e, f, c]]
    (trigonometric solution of the characteristic cubic, Smith 1961)."""
    p1 = d * d + e * e + f * f
    q = (a + b + c) / 3.0
    p2 = (a - q) ** 2 + (b - q) ** 2 + (c - q) ** 2 + 2.0 * p1
    if p2 <= 1e-30:
        return q
    p = np.sqrt(p2 / 6.0)
    ip = 1.0 / p
    ba, bb, bc = (a - q) * ip, (b - q) * ip, (c - q) * ip
    bd, be, bf = d * ip, e * ip, f * ip
    det = ba * (bb * bc - bf * bf) - bd * (bd * bc - bf * be) + be * (bd * bf - bb * be)
    r = min(max(0.5 * det, -1.0), 1.0)
    phi = np.arccos(r) / 3.0
    return q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)


@njit(cache=True, parallel=True, fastmath=True)
def density_pressure(
    x: np.ndarray,
    m: np.ndarray,
    nbr: np.ndarray,
    nbr_count: np.ndarray,
    images: np.ndarray | None,
    sph: SPHConstants,
    rho: np.ndarray,
    p: np.ndarray,
) -> None:
    """ "paper": density by eq. (1) with the poly6 kernel (eq. 7) into rho (N,), then pressure by
    eq. (10) or (11) into p (N,). (Arrays are passed one by one: numba's parallel backend copies
    arrays packed in a tuple, so writes through a tuple would be lost.)"""
    h2 = sph.h * sph.h
    w0 = w_poly6(0.0, h2, sph.c_poly6)
    for i in prange(x.shape[0]):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        s = m[i] * w0
        for kk in range(min(nbr_count[i], nbr.shape[1])):
            j, ox, oy = image_of(nbr[i, kk], images)
            dx = xi - x[j, 0] - ox
            dy = yi - x[j, 1] - oy
            dz = zi - x[j, 2]
            s += m[j] * w_poly6(dx * dx + dy * dy + dz * dz, h2, sph.c_poly6)
        r = sph.density_scale * s
        rho[i] = r
        p[i] = pressure(r, sph.eos, sph.rho0, sph.stiffness, sph.gamma)


@njit(cache=True, parallel=True, fastmath=True)
def accelerations(
    x: np.ndarray,
    v: np.ndarray,
    m: np.ndarray,
    rho: np.ndarray,
    p: np.ndarray,
    nbr: np.ndarray,
    nbr_count: np.ndarray,
    images: np.ndarray | None,
    sph: SPHConstants,
    a: np.ndarray,
    a_visc: np.ndarray,
) -> None:
    """ "paper": acceleration of every particle, symmetric pressure force, viscosity and gravity.

    Pressure, eq. (3) with the spiky gradient (eq. 8):
        a_i = -sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2) grad W_spiky(x_i - x_j)
    Viscosity, eqs. (4), (9), with the mean density of the pair so that the pair forces are equal
    and opposite (Mueller et al. 2003 symmetrise by the velocity difference):
        a_i += nu sum_j m_j (v_j - v_i) / ((rho_i + rho_j)/2) lap W_visc(|x_i - x_j|)
    Every term is antisymmetric in (i, j) once multiplied by m_i, so total momentum is conserved.
    """
    h = sph.h
    for i in prange(x.shape[0]):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        vxi, vyi, vzi = v[i, 0], v[i, 1], v[i, 2]
        pi_term = p[i] / (rho[i] * rho[i])
        rhoi = rho[i]
        ax = 0.0
        ay = 0.0
        az = 0.0
        vx = 0.0
        vy = 0.0
        vz = 0.0
        for kk in range(min(nbr_count[i], nbr.shape[1])):
            j, ox, oy = image_of(nbr[i, kk], images)
            dx = xi - x[j, 0] - ox
            dy = yi - x[j, 1] - oy
            dz = zi - x[j, 2]
            r = np.sqrt(dx * dx + dy * dy + dz * dz)
            # eq. (3): symmetric pressure term; grad W = g * (x_i - x_j)
            g = grad_w_spiky_scalar(r, h, sph.c_spiky_grad)
            fp = -m[j] * (pi_term + p[j] / (rho[j] * rho[j])) * g
            # eq. (4): viscosity with the pair's mean density
            fv = sph.nu * m[j] * lap_w_viscosity(r, h, sph.c_visc_lap) * 2.0 / (rhoi + rho[j])
            ax += fp * dx
            ay += fp * dy
            az += fp * dz
            vx += fv * (v[j, 0] - vxi)
            vy += fv * (v[j, 1] - vyi)
            vz += fv * (v[j, 2] - vzi)
        a[i, 0] = ax + vx + sph.gx
        a[i, 1] = ay + vy + sph.gy
        a[i, 2] = az + vz + sph.gz
        a_visc[i, 0] = vx
        a_visc[i, 1] = vy
        a_visc[i, 2] = vz


@njit(cache=True, parallel=True, fastmath=True)
def density_rate(
    x: np.ndarray,
    v: np.ndarray,
    m: np.ndarray,
    rho: np.ndarray,
    nbr: np.ndarray,
    nbr_count: np.ndarray,
    images: np.ndarray | None,
    sph: SPHConstants,
    wall_part: np.ndarray,
    drho: np.ndarray,
    corr: np.ndarray,
    conc: np.ndarray,
    grad_conc: np.ndarray,
    lam: np.ndarray,
    drho_diffusion: np.ndarray,
) -> None:
    """ "wendland", one pass: the density rate drho (N,) and its diffusion part drho_diffusion
    (N,), the kernel gradient correction corr (N,6) and the particle concentration conc (N,) of
    every particle; with sph.shifting, the shifting's concentration gradient grad_conc (N,3), with
    Sun et al.'s (2017) anti-clumping weight, and the smallest eigenvalue lam (N,) of M_i (below),
    which is ~1 in the water and ~1/2 or less at its free surface (its surface indicator).

    With grad_i W_ij = F(r) x_ij (Wendland C2, F <= 0), x_ij = x_i - x_j, v_ij = v_i - v_j:
      continuity:          drho_i = sum_j m_j v_ij . F x_ij
      density diffusion (delta-SPH, Molteni & Colagrossi 2009), less the hydrostatic density
      difference so that a fluid at rest is left as it is (Fourtakas et al. 2019):
                           drho_i += delta h c0 sum_j (m_j/rho_j) psi_ij (-F r^2) / (r^2 + eta^2),
                           psi_ij = (rho_j - rho_i) + (rho0 / c0^2) g . x_ij
    Taken with the velocities that moved the particles to x (the last step's), before the forces:
    the density then lags the velocity by half a step, as the positions do (symplectic Euler;
    with the velocities of the start of the previous step it would be explicit Euler, unstable).

    Kernel gradient correction (Bonet & Lok 1999): corr[i] (the 6 components xx yy zz xy xz yz)
    = L_i = M_i^-1, M_i = sum_j (m_j/rho_j) (x_j - x_i) (x) grad_i W_ij plus the solids' share
    wall_part[i] (6 components as corr's: the same integral over the half-space behind each wall
    and each mesh within h, along its normal), so that sum_j V_j (f_j - f_i) L_i grad W_ij is
    exact for a linear f. With ~50 neighbours the uncorrected Wendland gradient of a particle
    glass is a few percent off (a settled tank's pressure slope 0.96 rho g). Where M_i is far
    from the identity (the free surface: det < 0.5, or a diagonal term below 0.4) L_i = I: no
    correction where the estimate is not to be trusted. The concentration C_i = sum_j
    (m_j/rho_j) W_ij, self included.
    """
    h = sph.h
    cw = sph.c_wendland_grad
    c_w = -cw * h * h / 20.0
    hydro = sph.rho0 / (sph.c0 * sph.c0)
    w_dx = 1.0 / w_wendland(sph.spacing, h, c_w)
    shifting = sph.shifting
    for i in prange(x.shape[0]):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        vxi, vyi, vzi = v[i, 0], v[i, 1], v[i, 2]
        rhoi = rho[i]
        dr = 0.0
        dd = 0.0
        c = m[i] / rhoi * c_w
        gcx = 0.0
        gcy = 0.0
        gcz = 0.0
        mxx = wall_part[i, 0]
        myy = wall_part[i, 1]
        mzz = wall_part[i, 2]
        mxy = wall_part[i, 3]
        mxz = wall_part[i, 4]
        myz = wall_part[i, 5]
        for kk in range(min(nbr_count[i], nbr.shape[1])):
            j, ox, oy = image_of(nbr[i, kk], images)
            dx = xi - x[j, 0] - ox
            dy = yi - x[j, 1] - oy
            dz = zi - x[j, 2]
            r2 = dx * dx + dy * dy + dz * dz
            r = np.sqrt(r2)
            f = grad_w_wendland_scalar(r, h, cw)
            mj = m[j]
            rhoj = rho[j]
            div = (vxi - v[j, 0]) * dx + (vyi - v[j, 1]) * dy + (vzi - v[j, 2]) * dz
            psi = (rhoj - rhoi) + hydro * (sph.gx * dx + sph.gy * dy + sph.gz * dz)
            dr += mj * f * div
            dd -= mj * f * sph.diffusion / rhoj * psi * r2 / (r2 + sph.eta2)
            vj = mj / rhoj
            wij = w_wendland(r, h, c_w)
            c += vj * wij
            if shifting:
                # the shifting's concentration gradient with Sun et al.'s (2017) anti-clumping
                # term: sum_j V_j (1 + R (W_ij / W(spacing))^4) grad W_ij
                q4 = wij * w_dx
                q4 = q4 * q4
                gs = vj * f * (1.0 + sph.shift_clump * q4 * q4)
                gcx += gs * dx
                gcy += gs * dy
                gcz += gs * dz
            fv = -vj * f
            mxx += fv * dx * dx
            myy += fv * dy * dy
            mzz += fv * dz * dz
            mxy += fv * dx * dy
            mxz += fv * dx * dz
            myz += fv * dy * dz
        drho[i] = dr + dd
        drho_diffusion[i] = dd
        conc[i] = c
        if shifting:
            grad_conc[i, 0] = gcx
            grad_conc[i, 1] = gcy
            grad_conc[i, 2] = gcz
            lam[i] = smallest_eigenvalue(mxx, myy, mzz, mxy, mxz, myz)
        # inverse of the symmetric 3x3 by cofactors
        c00 = myy * mzz - myz * myz
        c01 = mxz * myz - mxy * mzz
        c02 = mxy * myz - mxz * myy
        det = mxx * c00 + mxy * c01 + mxz * c02
        if det > 0.5 and min(mxx, min(myy, mzz)) > 0.4:
            inv = 1.0 / det
            corr[i, 0] = c00 * inv
            corr[i, 1] = (mxx * mzz - mxz * mxz) * inv
            corr[i, 2] = (mxx * myy - mxy * mxy) * inv
            corr[i, 3] = c01 * inv
            corr[i, 4] = c02 * inv
            corr[i, 5] = (mxy * mxz - mxx * myz) * inv
        else:
            corr[i, 0] = 1.0
            corr[i, 1] = 1.0
            corr[i, 2] = 1.0
            corr[i, 3] = 0.0
            corr[i, 4] = 0.0
            corr[i, 5] = 0.0


@njit(cache=True, parallel=True, fastmath=True)
def wendland_accelerations(
    x: np.ndarray,
    v: np.ndarray,
    m: np.ndarray,
    rho: np.ndarray,
    p: np.ndarray,
    nbr: np.ndarray,
    nbr_count: np.ndarray,
    images: np.ndarray | None,
    sph: SPHConstants,
    corr: np.ndarray,
    a: np.ndarray,
    a_visc: np.ndarray,
) -> None:
    """ "wendland": acceleration a (N,3) of every particle, with grad_i W_ij = F(r) x_ij:
    pressure, eq. (3):   a_i = -sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2) F x_ij
    viscosity (Morris et al. 1997, the Laplacian of eq. 4 without a second kernel derivative):
                         a_i += sum_j m_j 4 nu / (rho_i + rho_j) F r^2 / (r^2 + eta^2) v_ij
    and gravity. The pressure term's gradient is corrected by (L_i + L_j)/2 (density_rate):
    symmetric in (i, j), so the pair terms stay antisymmetric once multiplied by m_i and total
    momentum is conserved to round-off.
    """
    h = sph.h
    cw = sph.c_wendland_grad
    for i in prange(x.shape[0]):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        vxi, vyi, vzi = v[i, 0], v[i, 1], v[i, 2]
        rhoi = rho[i]
        pi_term = p[i] / (rhoi * rhoi)
        ax = 0.0
        ay = 0.0
        az = 0.0
        vx = 0.0
        vy = 0.0
        vz = 0.0
        for kk in range(min(nbr_count[i], nbr.shape[1])):
            j, ox, oy = image_of(nbr[i, kk], images)
            dx = xi - x[j, 0] - ox
            dy = yi - x[j, 1] - oy
            dz = zi - x[j, 2]
            r2 = dx * dx + dy * dy + dz * dz
            f = grad_w_wendland_scalar(np.sqrt(r2), h, cw)
            mj = m[j]
            rhoj = rho[j]
            fp = -0.5 * mj * (pi_term + p[j] / (rhoj * rhoj)) * f
            lxx = corr[i, 0] + corr[j, 0]
            lyy = corr[i, 1] + corr[j, 1]
            lzz = corr[i, 2] + corr[j, 2]
            lxy = corr[i, 3] + corr[j, 3]
            lxz = corr[i, 4] + corr[j, 4]
            lyz = corr[i, 5] + corr[j, 5]
            fv = mj * 4.0 * sph.nu / (rhoi + rhoj) * f * r2 / (r2 + sph.eta2)
            ax += fp * (lxx * dx + lxy * dy + lxz * dz)
            ay += fp * (lxy * dx + lyy * dy + lyz * dz)
            az += fp * (lxz * dx + lyz * dy + lzz * dz)
            vx += fv * (vxi - v[j, 0])
            vy += fv * (vyi - v[j, 1])
            vz += fv * (vzi - v[j, 2])
        a[i, 0] = ax + vx + sph.gx
        a[i, 1] = ay + vy + sph.gy
        a[i, 2] = az + vz + sph.gz
        a_visc[i, 0] = vx
        a_visc[i, 1] = vy
        a_visc[i, 2] = vz


@njit(cache=True, parallel=True, fastmath=True)
def concentration(
    x: np.ndarray,
    m: np.ndarray,
    rho: np.ndarray,
    nbr: np.ndarray,
    nbr_count: np.ndarray,
    images: np.ndarray | None,
    sph: SPHConstants,
    conc: np.ndarray,
    grad_conc: np.ndarray,
) -> None:
    """The particle concentration C_i and its gradient alone (as wendland_accelerations has them)."""
    h = sph.h
    cw = sph.c_wendland_grad
    c_w = -cw * h * h / 20.0
    for i in prange(x.shape[0]):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        c = m[i] / rho[i] * c_w
        cx = 0.0
        cy = 0.0
        cz = 0.0
        for kk in range(min(nbr_count[i], nbr.shape[1])):
            j, ox, oy = image_of(nbr[i, kk], images)
            dx = xi - x[j, 0] - ox
            dy = yi - x[j, 1] - oy
            dz = zi - x[j, 2]
            r = np.sqrt(dx * dx + dy * dy + dz * dz)
            vj = m[j] / rho[j]
            f = vj * grad_w_wendland_scalar(r, h, cw)
            c += vj * w_wendland(r, h, c_w)
            cx += f * dx
            cy += f * dy
            cz += f * dz
        conc[i] = c
        grad_conc[i, 0] = cx
        grad_conc[i, 1] = cy
        grad_conc[i, 2] = cz


@njit(cache=True, parallel=True, fastmath=True)
def shift_particles(
    x: np.ndarray, conc: np.ndarray, grad_conc: np.ndarray, coefficient: float, limit: float
) -> None:
    """Particle shifting (Lind et al. 2012; the delta+-SPH of Sun et al. 2017): each particle moves
    down its concentration gradient, dx = -coefficient grad C (coefficient = beta h^2), at most
    `limit`, so that the particles keep an even spacing instead of pairing into a glass. Near the
    free surface (C < 1 - SHIFT_SURFACE_BAND) only the part tangent to it (normal grad C) is kept,
    and none above it (C < SHIFT_FREE): the surface stays where the flow puts it. Moves positions
    only, after the velocities are set: no momentum is exchanged."""
    for i in prange(x.shape[0]):
        c = conc[i]
        if c < SHIFT_FREE:
            continue
        gx, gy, gz = grad_conc[i, 0], grad_conc[i, 1], grad_conc[i, 2]
        dx = -coefficient * gx
        dy = -coefficient * gy
        dz = -coefficient * gz
        if c < 1.0 - SHIFT_SURFACE_BAND:
            g2 = gx * gx + gy * gy + gz * gz
            if g2 > 0.0:
                s = (dx * gx + dy * gy + dz * gz) / g2
                dx -= s * gx
                dy -= s * gy
                dz -= s * gz
        d = np.sqrt(dx * dx + dy * dy + dz * dz)
        if d > limit:
            f = limit / d
            dx *= f
            dy *= f
            dz *= f
        x[i, 0] += dx
        x[i, 1] += dy
        x[i, 2] += dz


@njit(cache=True, parallel=True, fastmath=True)
def integrate_density(rho: np.ndarray, drho: np.ndarray, dt: float, sph: SPHConstants, p: np.ndarray) -> None:
    """ "wendland": rho += dt drho, no lower than sph.rho_min (DENSITY_FLOOR), then the pressure
    by eq. (10) or (11)."""
    rho_min = sph.rho_min
    for i in prange(rho.shape[0]):
        r = max(rho[i] + dt * drho[i], rho_min)
        rho[i] = r
        p[i] = pressure(r, sph.eos, sph.rho0, sph.stiffness, sph.gamma)


@njit(cache=True, parallel=True, fastmath=True)
def predict(x: np.ndarray, v: np.ndarray, a: np.ndarray, dt: float, x_pred: np.ndarray) -> None:
    """Symplectic Euler prediction: v += dt a (in place), x_pred = x + dt v."""
    for i in prange(x.shape[0]):
        for d in range(3):
            vi = v[i, d] + dt * a[i, d]
            v[i, d] = vi
            x_pred[i, d] = x[i, d] + dt * vi


@njit(cache=True, parallel=True, fastmath=True)
def shift_displacement(
    grad_conc: np.ndarray,
    lam: np.ndarray,
    coefficient: float,
    limit: float,
    free: float,
    vicinity: float,
    dr: np.ndarray,
) -> None:
    """dr (N,3): particle shifting during the run (Sun et al. 2017), -coefficient grad C capped at
    `limit`; none where lam < free (the free surface), only the part tangent to it (normal grad C)
    where lam < vicinity."""
    for i in prange(grad_conc.shape[0]):
        li = lam[i]
        if li < free:
            dr[i, 0] = 0.0
            dr[i, 1] = 0.0
            dr[i, 2] = 0.0
            continue
        gx, gy, gz = grad_conc[i, 0], grad_conc[i, 1], grad_conc[i, 2]
        dx = -coefficient * gx
        dy = -coefficient * gy
        dz = -coefficient * gz
        if li < vicinity:
            g2 = gx * gx + gy * gy + gz * gz
            if g2 > 0.0:
                s = (dx * gx + dy * gy + dz * gz) / g2
                dx -= s * gx
                dy -= s * gy
                dz -= s * gz
        d = np.sqrt(dx * dx + dy * dy + dz * dz)
        if d > limit:
            f = limit / d
            dx *= f
            dy *= f
            dz *= f
        dr[i, 0] = dx
        dr[i, 1] = dy
        dr[i, 2] = dz
