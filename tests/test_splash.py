"""The splash of an impact: water flying apart keeps its volume (the continuity density's floor,
sim.sph.forces.DENSITY_FLOOR).

A 3D dam break (a column 0.5 x 0.5 x 1 m in a tank 2 m long, a block downstream) strikes the far
wall at t ~ 0.6 s and throws a sheet up it and spray back over the tank. Without the floor, the
spray's continuity density fell to 0.1 rho0 and below (0.07 in the same run at 30k particles),
the density diffusion weighted by those particles' inflated volumes m/rho overshot to negative
densities, and the 30k run blew up at t = 0.75 s (a particle at 600 m/s); at 100k particles
(benchmarks/analyze.py) it blew up at t = 0.67 s.
"""

import numpy as np
import pytest

from tsim.sim.scene import parse_scene
from tsim.sim.solver import Simulation
from tsim.sim.sph.eos import EOS
from tsim.sim.sph.forces import DENSITY_FLOOR, SPHConstants, integrate_density


def test_the_continuity_density_stops_at_the_floor_and_its_pressure_is_zero() -> None:
    sph = SPHConstants(
        h=0.1, c_poly6=0.0, c_spiky_grad=0.0, c_visc_lap=0.0, c_wendland_grad=0.0, density_scale=1.0,
        rho0=1000.0, c0=10.0, eos=int(EOS.TAIT), stiffness=1000.0 * 100.0 / 7.0, gamma=7.0,
        rho_min=DENSITY_FLOOR * 1000.0, nu=0.0, diffusion=0.0, eta2=0.0, spacing=0.05,
        shifting=False, shift_clump=0.0, gx=0.0, gy=0.0, gz=-9.81,
    )  # fmt: skip
    rho = np.array([1000.0, 1000.0, 950.0, 1000.0])
    p = np.zeros(4)
    # a step that would take the density below the floor, one to it, one within it, one above rho0
    integrate_density(rho, np.array([-2e5, -1e5, -1e4, 1e4]), 1e-3, sph, p)
    assert rho.tolist() == pytest.approx([900.0, 900.0, 940.0, 1010.0])
    assert p[:3].tolist() == [0.0, 0.0, 0.0]
    assert p[3] == pytest.approx(sph.stiffness * (1.01**7 - 1.0))


@pytest.mark.validation
def test_a_splash_keeps_its_volume_and_the_run_does_not_blow_up() -> None:
    a = 0.5
    particles = 10_000
    spacing = (np.sqrt(2) * 2 * a**3 / particles) ** (1 / 3)
    scene = parse_scene(
        {
            "run": {"name": "splash", "duration": 0.84, "fps": 25.0},
            "fluid": {"spacing": spacing},
            "domain": {"min": [0, 0, 0], "max": [4 * a, a, 3 * a]},
            "water": [{"min": [0, 0, 0], "max": [a, a, 2 * a]}],
            "structure": [{"name": "block", "min": [1.2, 0.15, 0], "max": [1.3, 0.35, 0.3]}],
        }
    )
    with Simulation(scene) as sim:
        rho0 = sim.world.constants.rho0
        volume0 = float((sim.state.m / rho0).sum())
        worst, least = 0.0, np.inf
        for _ in sim.frames(outputs=()):
            st = sim.state
            kept = float((st.m / rho0).sum())  # the water still in the domain (the jet leaves over its top)
            worst = max(worst, float((st.m / st.rho).sum()) / kept)
            least = min(least, float(st.rho.min()) / rho0)
        assert sim.time == pytest.approx(0.84)
        # the water lost over the domain's 1.5 m top by the wall's jet: 1% measured
        assert sim.lost < 0.02 * particles
        assert float((sim.state.m / rho0).sum()) > 0.98 * volume0
    assert least >= DENSITY_FLOOR - 1e-12
    # The particles' volume sum(m / rho) over the water's m / rho0: 1.017 at its most, measured
    # (1.18 without the floor, with 15% of the particles below 0.8 rho0). The floor bounds each
    # particle at 1 / 0.9; 3% allows the spray's share to double.
    assert worst < 1.03
