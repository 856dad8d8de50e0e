"""Equations of state (eqs. 10, 11): zero at rest density, sound speed c0, clamped below."""

import numpy as np
import pytest

from tsim.sim.sph.eos import EOS, apply_eos, eos_stiffness, pressure

RHO0 = 1000.0
C0 = 25.0


@pytest.mark.parametrize("eos", [EOS.IDEAL, EOS.TAIT])
def test_rest_density_gives_zero_pressure(eos: EOS) -> None:
    k = eos_stiffness(eos, RHO0, C0, 7.0)
    assert pressure(RHO0, int(eos), RHO0, k, 7.0) == 0.0


@pytest.mark.parametrize("eos", [EOS.IDEAL, EOS.TAIT])
@pytest.mark.parametrize("gamma", [1.0, 7.0])
def test_sound_speed_at_rest(eos: EOS, gamma: float) -> None:
    # c0^2 = dp/drho at rho0 defines the stiffness of both equations; a central difference with
    # step 1e-6 rho0 is exact to ~1e-6 relative for these smooth functions
    k = eos_stiffness(eos, RHO0, C0, gamma)
    e = 1e-6 * RHO0
    dp = pressure(RHO0 + e, int(eos), RHO0, k, gamma) - pressure(RHO0, int(eos), RHO0, k, gamma)
    assert dp / e == pytest.approx(C0**2, rel=1e-5)


@pytest.mark.parametrize("eos", [EOS.IDEAL, EOS.TAIT])
def test_pressure_clamped_at_zero_below_rest_density(eos: EOS) -> None:
    # the under-sampled free surface must not pull (tensile instability): p >= 0
    k = eos_stiffness(eos, RHO0, C0, 7.0)
    rho = np.linspace(0.5 * RHO0, 1.2 * RHO0, 71)
    p = np.zeros_like(rho)
    apply_eos(rho, p, int(eos), RHO0, k, 7.0)
    assert np.all(p[rho <= RHO0] == 0.0)
    assert np.all(np.diff(p[rho > RHO0]) > 0)


def test_tait_is_stiffer_than_ideal_under_compression() -> None:
    # same c0 at rest, but Tait's gamma = 7 punishes compression harder (paper, section 3.2)
    rho = 1.05 * RHO0
    tait = pressure(rho, int(EOS.TAIT), RHO0, eos_stiffness(EOS.TAIT, RHO0, C0, 7.0), 7.0)
    ideal = pressure(rho, int(EOS.IDEAL), RHO0, eos_stiffness(EOS.IDEAL, RHO0, C0, 7.0), 7.0)
    assert tait > ideal
    # Tait: B ((1.05)^7 - 1) with B = rho0 c0^2 / 7
    assert tait == pytest.approx(RHO0 * C0**2 / 7 * (1.05**7 - 1), rel=1e-12)
