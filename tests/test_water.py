"""The water is the scene's water: its mass, its volume at rest, its pressure (both kernels)."""

import numpy as np
import pytest
import trimesh
from scenes import box_table, scene_tables

from tsim.cases.tank import settle, tank_scene
from tsim.sim.scene import parse_scene
from tsim.sim.solver import Simulation

RHO = 1000.0


def _box(lo, hi, spacing, **extra):
    return parse_scene(
        scene_tables(
            "fill",
            duration=0.1,
            fps=10,
            spacing=spacing,
            domain=((0, 0, 0), (1.0, 1.0, 1.0)),
            water=[(lo, hi)],
            **extra,
        )
    )


@pytest.mark.parametrize("spacing", [0.02, 0.031, 0.047])
@pytest.mark.parametrize("box", [((0, 0, 0), (0.4, 0.2, 0.3)), ((0.013, 0.05, 0.0), (0.45, 0.263, 0.171))])
def test_each_volume_weighs_what_the_scene_asks(spacing, box) -> None:
    # the lattice is fitted to the volume and the particles share its mass: rho V within 1%
    # at any spacing, also for a box that is no multiple of it (measured: exact to round-off;
    # 1% is the bound). The spacing stays about the one asked: each pitch is stretched
    # by at most half a pitch over the extent and the offset rows hold one point fewer, so the
    # linear size of a particle's volume is within 12% of the lattice's (measured up to 8.4%, for
    # the odd box at 0.047: 4 layers)
    lo, hi = box
    with Simulation(_box(list(lo), list(hi), spacing)) as sim:
        volume = float(np.prod(np.subtract(hi, lo)))
        assert sim.state.m.sum() == pytest.approx(RHO * volume, rel=0.01)
        assert sim.water_mass[0] == pytest.approx(RHO * volume, rel=0.01)
        per = volume / sim.initial_particles
        assert np.cbrt(per / (np.sqrt(2.0) / 2.0 * spacing**3)) == pytest.approx(1.0, abs=0.12)


def test_solids_inside_a_volume_are_not_water() -> None:
    # a block standing in the water and a ramp under it: the mass is rho (V - the solids in it);
    # the cells cut by a surface are sampled at 27 points each, so the mass is right to a small
    # fraction of one layer of cells along the surfaces (measured 0.2-0.4%; asserted 1%)
    lo, hi = [0.0, 0.0, 0.0], [0.6, 0.4, 0.3]
    block = box_table("block", (0.2, 0.1, 0.0), (0.33, 0.27, 0.5))
    with Simulation(_box(lo, hi, 0.02, structure=[block])) as sim:
        solid = 0.13 * 0.17 * 0.3
        assert sim.state.m.sum() == pytest.approx(RHO * (0.6 * 0.4 * 0.3 - solid), rel=0.01)


def test_terrain_under_a_volume_is_not_water(tmp_path) -> None:
    # an open terrain: a plane ramp z = 0.1 (1 - x / 0.6) under a box of water 0.25 m deep; the
    # water is the box less the wedge under the ramp (1%, as above)
    n = 6
    xs = np.linspace(0.0, 0.6, n + 1)
    gx, gy = np.meshgrid(xs, np.linspace(0.0, 0.4, n + 1), indexing="ij")
    verts = np.stack([gx.ravel(), gy.ravel(), 0.1 * (1.0 - gx.ravel() / 0.6)], axis=1)
    faces = []
    for i in range(n):
        for j in range(n):
            a, b = i * (n + 1) + j, (i + 1) * (n + 1) + j
            faces += [[a, b, b + 1], [a, b + 1, a + 1]]
    trimesh.Trimesh(verts, np.array(faces), process=False).export(tmp_path / "ramp.obj")
    scene = _box(
        [0.0, 0.0, 0.0], [0.6, 0.4, 0.25], 0.02, terrain={"mesh": str(tmp_path / "ramp.obj"), "dock": False}
    )
    with Simulation(scene) as sim:
        water = 0.6 * 0.4 * 0.25 - 0.5 * 0.6 * 0.1 * 0.4
        assert sim.state.m.sum() == pytest.approx(RHO * water, rel=0.01)


def test_ground_above_the_floor_is_not_water(tmp_path) -> None:
    # a terrain whose lowest point is above the domain's floor (a flat bed 2 cm up, then a 1:3
    # ramp: cases/ramp.py): the layer between the floor and the ground is under the ground,
    # not water (it was counted as water, 16-19% of the mass, where the ground's bounding box
    # ended above the floor). 1%: as above (measured -0.4% at spacing 0.02)
    from tsim.cases.ramp import scene as ramp_scene
    from tsim.cases.ramp import water_volume, write_terrain

    sc = ramp_scene(write_terrain(tmp_path / "ramp.obj"), spacing=0.02, duration=0.02)
    with Simulation(sc) as sim:
        assert sim.state.m.sum() == pytest.approx(RHO * water_volume(), rel=0.01)


@pytest.fixture(scope="module")
def settled():
    """A 0.6 m x 0.6 m tank, 0.4 m of water at spacing 0.035 (17 spacings across, 11 deep):
    a bulk at least 6 spacings from every wall; settled 0.5 s, measured over 0.5 s more."""
    return settle(tank_scene(spacing=0.035))


def test_settled_tank_keeps_its_mass_and_level(settled) -> None:
    # the level within 1% of the depth asked (the bound; measured -0.56%): the water is
    # no denser at rest than water is. Nothing lost
    assert settled.lost == 0
    assert settled.mass == pytest.approx(settled.mass_asked, rel=1e-9)
    assert settled.level == pytest.approx(0.4, rel=0.01)


def test_settled_particles_are_a_liquid_not_clumped(settled) -> None:
    # the water settles into a liquid-like arrangement, not a lattice: its nearest neighbours sit
    # at 0.79 spacing (median, measured), 81% of the bulk closer than 0.85 spacing (the issue's
    # lattice-like bound of 5% is not met by design: a constraint that holds that tail out acts
    # between most neighbours and takes a travelling wave's energy, docs/waves.md "Waves that travel").
    # What the arrangement must not do is clump, as a pairing instability would: no pair closer
    # than the safety net's 0.5 spacing (measured 0.51 the closest), fewer than 2% closer than
    # 0.6 (measured 0.9%, all of them at the walls), the median between 0.75 and 0.9. And about
    # the paper's 50 neighbours: 50 on the lattice, 45 in the liquid (measured; +-7)
    assert settled.nn_min > 0.5
    assert settled.clumped < 0.02
    assert 0.75 < settled.nn_median < 0.9
    assert settled.neighbours == pytest.approx(50, abs=7)


def test_settled_tank_pressure_is_hydrostatic(settled) -> None:
    # the bulk's SPH pressure fitted by p = a + b z in every settled frame (50 per second, so
    # that the tank's acoustic ringing averages out) and averaged: the slope is -rho g and the
    # value at the floor rho g H within 2% (the bound; measured 1.013 and 1.008: the
    # Wendland kernel with the gradient correction, at ~50 neighbours)
    assert settled.slope == pytest.approx(1.0, abs=0.02)
    assert settled.floor == pytest.approx(1.0, abs=0.02)


def test_settled_tank_walls_carry_the_weight(settled) -> None:
    # the walls' logged vertical impulse over the window is M g T: 1% (the residual sloshing of
    # the settling; measured 0.9997)
    assert settled.floor_load == pytest.approx(1.0, abs=0.01)


def test_the_papers_kernels_stay_available() -> None:
    # [fluid] kernel = "paper": poly6 summation density, spiky pressure gradient, viscosity
    # Laplacian (eqs. 1, 7-9). It carries the weight as any momentum-conserving run does (1%), but
    # its particles pair and its bulk pressure runs high (docs/validation.md, "The paper's kernels"): measured
    # on this tank, 71% of the bulk closer than 0.85 spacing, slope 1.36, floor 1.20, level -4.9%.
    # Asserted as what it is, so that a change to it shows: pairing over 40%, slope over 1.1
    fig = settle(tank_scene(spacing=0.035, kernel="paper"))
    assert fig.lost == 0
    assert fig.mass == pytest.approx(fig.mass_asked, rel=1e-9)
    assert fig.floor_load == pytest.approx(1.0, abs=0.01)
    assert fig.close_bulk > 0.4
    assert fig.slope > 1.1
