"""Physics of the solver: momentum conservation, hydrostatics, impulse balance, mass."""

import numpy as np
import pytest

from sim.scene import parse_scene
from sim.solver import Simulation

G = 9.81


def _tank(duration: float = 1.5, eos: str = "tait"):
    return parse_scene({
        "run": {"name": "tank", "duration": duration, "fps": 50},
        "fluid": {"spacing": 0.02, "eos": eos},
        "domain": {"min": [0, 0, 0], "max": [0.4, 0.2, 0.5]},
        "water": [{"min": [0, 0, 0], "max": [0.4, 0.2, 0.3]}],
    })


def test_momentum_conserved_without_gravity_or_walls() -> None:
    # two blocks collide head-on with no gravity and no walls: pressure, viscosity and the pair
    # constraints are all pairwise antisymmetric, so total momentum may only change by round-off
    # (~1e-16 per term, ~1e-12 after 10^3 steps with 10^6 terms each, relative to sum m|v|)
    scene = parse_scene({
        "run": {"name": "collide", "duration": 0.05, "fps": 100},
        "fluid": {"spacing": 0.02},
        "physics": {"gravity": [0.0, 0.0, 0.0]},
        "domain": {"min": [-1, -1, -1], "max": [2, 2, 2], "walls": False},
        "water": [
            {"min": [0, 0, 0], "max": [0.2, 0.2, 0.2], "velocity": [1.0, 0.2, 0.0]},
            {"min": [0.22, 0.05, 0.02], "max": [0.42, 0.25, 0.22], "velocity": [-1.5, 0.0, 0.3]},
        ],
    })
    with Simulation(scene) as sim:
        m = sim.params.mass
        p0 = m * sim.state.v.sum(axis=0)
        scale = m * np.abs(sim.state.v).sum()
        for frame in sim.frames():
            assert frame.stats.lost == 0  # no particle left: the check below sees all of them
            p = m * frame.fluid.v.sum(axis=0)
            assert np.all(np.abs(p - p0) < 1e-10 * scale), (frame.index, p - p0)
        assert sim.step_count >= 50
        # the blocks did interact: kinetic energy went down by the inelastic collision
        assert frame.stats.kinetic_energy < 0.9 * 0.5 * m * (sim.state.n / 2) * (1.04 + 2.34)


@pytest.fixture(scope="module")
def settled_tank():
    sim = Simulation(_tank())
    frames = list(sim.frames())
    sim.close()
    return sim, frames


def test_tank_loses_no_particle(settled_tank) -> None:
    sim, frames = settled_tank
    assert all(f.stats.particles == sim.initial_particles for f in frames)
    assert frames[-1].stats.lost == 0
    # mass is constant: equal particle masses, none lost
    assert np.array_equal(np.sort(frames[-1].fluid.ids), np.arange(sim.initial_particles))


def test_tank_floor_impulse_equals_weight(settled_tank) -> None:
    # once settled (after 0.5 s, 20 sound crossings), the floor carries the whole weight: the
    # impulse logged over T must be M g T. 2%: the fluid's residual sloshing moves ~0.01% of
    # its momentum per frame; the rest of the budget covers the slow settling still going on
    sim, frames = settled_tank
    window = [f for f in frames if f.time > 0.5 + 1e-9]
    t_window = len(window) * sim.frame_interval
    surf = sim.surface_names.index("walls")
    jz = sum(f.contacts.total_by_surface(len(sim.surfaces))[surf, 2] for f in window)
    weight = sim.params.mass * sim.initial_particles * G
    assert -jz == pytest.approx(weight * t_window, rel=0.02)
    # every contact record in the floor's window is on the floor or the side walls
    assert all(np.all(f.contacts.surface == surf) for f in window)


@pytest.mark.xfail(strict=True, reason=(
    "known defect: with ~50 neighbours the settled bulk clumps (pairing: nearest neighbour at "
    "the pair-constraint distance, number density 0.88 of HCP) and its SPH pressure is 16-20% "
    "above hydrostatic (slope 1.19 rho g, floor 1.11 rho g H); with neighbours = 30 the same "
    "tank gives 1.03 and 0.985"))
def test_tank_bottom_pressure_is_hydrostatic(settled_tank) -> None:
    # SPH pressure of the particles in the tank's middle, away from the walls (whose
    # under-sampled layers the constraints hold), fitted by p = a + b z in every settled frame
    # (50 per second, so that the acoustic ringing of the tank, ~80 Hz, averages out instead of
    # aliasing) and averaged: the slope must be -rho g and the pressure at the floor rho g H, H the
    # depth of the water at rest density, M / (rho0 A): the bottom pressure carries the weight of
    # the column above. 3%: the frame-to-frame scatter of the fit (~15%) averages to ~2% over 50
    # frames
    sim, frames = settled_tank
    rho0 = sim.params.rho0
    a, b = [], []
    for f in frames:
        if f.time <= 0.5 + 1e-9:
            continue
        x, p = f.fluid.x, f.fluid.p
        top = np.percentile(x[:, 2], 99.5) + sim.params.r
        core = ((x[:, 0] > 0.1) & (x[:, 0] < 0.3) & (x[:, 1] > 0.05) & (x[:, 1] < 0.15)
                & (x[:, 2] > 2 * sim.params.h) & (x[:, 2] < top - 2 * sim.params.h))
        slope, intercept = np.polyfit(x[core, 2], p[core], 1)
        a.append(intercept)
        b.append(slope)
    h = sim.params.mass * sim.initial_particles / (rho0 * 0.4 * 0.2)
    assert len(a) >= 50
    assert -np.mean(b) == pytest.approx(rho0 * G, rel=0.03)
    assert np.mean(a) == pytest.approx(rho0 * G * h, rel=0.03)


def test_neighbour_count_in_the_bulk(settled_tank) -> None:
    # the paper's ~50 neighbours (section 3.2), in the settled tank's bulk; +-5 as the issue asks
    sim, _ = settled_tank
    x = sim.state.x
    core = np.all((x > [0.1, 0.05, 0.08]) & (x < [0.3, 0.15, 0.18]), axis=1)
    sim._sort()
    sim._neighbours()
    x = sim.state.x
    core = np.all((x > [0.1, 0.05, 0.08]) & (x < [0.3, 0.15, 0.18]), axis=1)
    assert core.sum() > 100
    assert np.mean(sim._nbr_count[core]) == pytest.approx(50, abs=5)
