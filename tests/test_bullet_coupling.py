"""The paper's coupling (every particle a Bullet sphere) against the default constraints mode."""

import math
import re

import numpy as np
import pytest

import tsim.sim.bullet_coupling as bc
from tsim.sim.bullet_coupling import BulletSpheres
from tsim.sim.coupling import ConstraintCoupling
from tsim.sim.scene import SceneError, parse_scene
from tsim.sim.solver import Simulation

G = 9.81
DROP = 0.04  # m: the block's bottom starts this far above the floor


def _drop(coupling: str, *, spacing: float = 0.025, duration: float = 0.4):
    """A 0.2 m water cube released DROP above the floor of a tank with the cube's own footprint."""
    return parse_scene(
        {
            "run": {"name": "drop", "duration": duration, "fps": 50},
            "fluid": {"spacing": spacing, "coupling": coupling},
            "domain": {"min": [0, 0, 0], "max": [0.2, 0.2, 0.5]},
            "water": [{"min": [0, 0, DROP], "max": [0.2, 0.2, DROP + 0.2]}],
        }
    )


def test_the_scene_chooses_the_coupling() -> None:
    with Simulation(_drop("constraints", spacing=0.05, duration=0.02), threads=1) as sim:
        assert type(sim.coupling) is ConstraintCoupling
    with Simulation(_drop("bullet", spacing=0.05, duration=0.02), threads=1) as sim:
        assert isinstance(sim.coupling, BulletSpheres)
        frames = list(sim.frames())
        assert len(frames) == sim.n_frames == 2
        assert np.array_equal(frames[-1].fluid.ids, np.arange(sim.initial_particles))
        assert sim.metadata()["scene"]["fluid"]["coupling"] == "bullet"


def test_refuses_more_particles_than_it_takes(monkeypatch) -> None:
    # the refusal itself, with a lower bound than MAX_BULLET_PARTICLES so that it is quick
    monkeypatch.setattr(bc, "MAX_BULLET_PARTICLES", 100)
    with pytest.raises(SceneError, match="fluid.coupling") as err:
        Simulation(_drop("bullet", spacing=0.04), threads=1)
    # the message says how many particles the scene makes (more than the bound)
    said = re.search(r"(\d+) particles", str(err.value))
    assert said and int(said.group(1)) > 100


def test_logged_impulses_are_the_momentum_the_fluid_lost(monkeypatch) -> None:
    # a block sliding along the floor into a side wall, with friction on: the fluid's momentum
    # changes only by gravity and the contacts with the solids (the SPH forces and sphere-sphere
    # contacts are pairwise equal and opposite), so the logged impulses must balance it to
    # round-off (~1e-15 N s here). Checks the reading of Bullet's contact forces, the friction
    # directions and the sign (impulse on the solid) included.
    monkeypatch.setattr(bc, "SPHERE_FRICTION", 0.5)
    scene = parse_scene(
        {
            "run": {"name": "slide", "duration": 0.1, "fps": 50},
            "fluid": {"spacing": 0.025, "coupling": "bullet"},
            "domain": {"min": [0, 0, 0], "max": [0.4, 0.2, 0.3]},
            "water": [{"min": [0.1, 0, 0], "max": [0.3, 0.2, 0.1], "velocity": [1.0, -0.5, 0.0]}],
        }
    )
    with Simulation(scene, threads=1) as sim:
        g = np.array(scene.gravity)
        frames = list(sim.frames())
    friction = 0.0
    for a, b in zip(frames, frames[1:], strict=False):
        assert b.stats.particles == a.stats.particles
        m = b.fluid.m[:, None]  # the particles' own masses (one volume: all equal)
        dp = (m * b.fluid.v).sum(axis=0) - (m * a.fluid.v).sum(axis=0)
        j = b.contacts.impulse.sum(axis=0)
        expected = m.sum() * g * sim.frame_interval - j
        assert np.all(np.abs(dp - expected) < 1e-9 * (np.abs(j).sum() + 1e-3)), (b.index, dp, expected)
        floor = b.contacts.face == 4
        friction += np.abs(b.contacts.impulse[floor, :2]).sum()
    assert friction > 0.01  # the floor did take tangential impulse: friction was on


def _floor_run(coupling: str) -> tuple[float, float, int, int]:
    """(floor impulse over the run, M g T, index of the first frame with floor contacts, the
    frame in which free fall brings the lowest particle down to r above the floor)."""
    with Simulation(_drop(coupling), threads=1) as sim:
        fall = float(sim.state.x[:, 2].min()) - sim.params.r
        landing = math.ceil(math.sqrt(2.0 * fall / G) / sim.frame_interval)
        walls = sim.surface_names.index("walls")
        total, first = 0.0, None
        for f in sim.frames():
            c = f.contacts
            jz = -c.impulse[(c.surface == walls) & (c.face == 4), 2].sum()  # face 4: the floor
            total += jz
            # the first frame in which the floor carries a real share of the weight (1% of the
            # frame's M g dt; the default mode's wall terms ramp in over the last fraction of a
            # spacing before contact, with ~1e-5 of it)
            if first is None and jz > 0.01 * float(sim.state.m.sum()) * G * sim.frame_interval:
                first = f.index
        weight_time = float(sim.state.m.sum()) * G * sim.time
    return total, weight_time, first, landing


def test_floor_impulse_matches_the_constraints_mode() -> None:
    # ~540 particles dropped 4 cm: free fall, impact, settling, in both modes over 0.4 s.
    # Over a window that starts and ends with the water (nearly) at rest, the floor's impulse is
    # M g T in any momentum-conserving solver, whatever the impact looks like: the two modes'
    # transients differ (hard Bullet spheres keep the HCP lattice; the constraints let pairs
    # overlap to 0.8 spacing, so the water sinks further and rings longer), and what is left is
    # the momentum still moving at T. Measured: bullet 1.0000, constraints 1.0010 of M g T (0.1% apart).
    # Asserted: the two agree within 10% (the bound) and each is within 3% of M g T
    # (the settling residual).
    jb, wt, first_b, landing_b = _floor_run("bullet")
    jc, wt_c, first_c, landing_c = _floor_run("constraints")
    assert wt == pytest.approx(wt_c, rel=1e-12)
    assert jb == pytest.approx(jc, rel=0.10)
    assert jb == pytest.approx(wt, rel=0.03)
    assert jc == pytest.approx(wt, rel=0.03)
    # both hit the floor in the frame where free fall brings their bottom layer down (the bullet
    # mode's lattice keeps every sphere inside the volume, the default's fills it to the faces)
    assert first_b == landing_b
    assert first_c == landing_c
