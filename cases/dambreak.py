"""Martin & Moyce's (1952) dam break, samples/dambreak.toml: the surge front and the energy budget.

A square column of water (a = 0.25 m, n^2 = 1) released at t = 0 in a walled tank, spacing a/40.
The front is the water's leading edge, the foremost particle's centre plus a radius, as Z = x / a
against T = t sqrt(g / a); the run's momentum, its impulse log and every frame's energy budget
(sim.energy) come with it. Shared by tests/test_validation.py (its bounds) and
benchmarks/dambreak.py (its figures).
"""

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tsim.sim.scene import Scene, load_scene
from tsim.sim.solver import Simulation

G = 9.81
SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "dambreak.toml"
# the experiment's front, T and Z, with its source header (tests/data, beside the other references)
MARTIN_MOYCE = Path(__file__).resolve().parents[1] / "tests" / "data" / "martin_moyce_1952_front_n2_1.csv"


def martin_moyce() -> np.ndarray:
    """(K,2) Martin & Moyce's measured front: T = t sqrt(g/a) and Z = x/a."""
    rows = [line for line in MARTIN_MOYCE.read_text().splitlines() if line and not line.startswith("#")]
    return np.array([[float(v) for v in row.split(",")] for row in rows[1:]])


@dataclass
class DamBreak:
    a: float  # the column's side, m
    particles: int
    T: np.ndarray  # (F,) t sqrt(g/a) of every frame
    Z: np.ndarray  # (F,) the front, x / a
    momentum: np.ndarray  # (F,3) the fluid's momentum, kg m/s
    impulse_log: np.ndarray  # (3,) the frames' contact impulses summed, N s
    total_impulse: np.ndarray  # (3,) the solver's own per-surface totals summed, N s
    weight: float  # the water's weight, N
    t_end: float  # s
    lost: int
    energy: list = field(default_factory=list)  # (F,) dicts of the frame's /stats energies, J
    seconds: float = 0.0


def run(scene: Scene | None = None, *, threads: int | None = None) -> DamBreak:
    """Run the dam break (by default the bundled sample) and measure its front every frame."""
    scene = load_scene(SAMPLE) if scene is None else scene
    a = scene.water[0].max[0] - scene.water[0].min[0]
    t0 = time.perf_counter()
    with Simulation(scene, threads=threads) as sim:
        T, Z, momentum, energy, log = [], [], [], [], np.zeros(3)
        for frame in sim.frames():
            m = frame.fluid.m[:, None]
            T.append(frame.time * math.sqrt(G / a))
            Z.append((frame.fluid.x[:, 0].max() + sim.params.r) / a)
            momentum.append((m * frame.fluid.v).sum(axis=0))
            log += frame.contacts.impulse.sum(axis=0)
            s = frame.stats
            energy.append(
                {
                    "t": frame.time,
                    "kinetic": s.kinetic_energy,
                    "potential": s.potential_energy,
                    "elastic": s.elastic_energy,
                    "pairs": s.work_pairs,
                    "solids": s.work_solids,
                    "viscosity": s.work_viscosity,
                    "diffusion": s.work_diffusion,
                }
            )
        return DamBreak(
            a=a,
            particles=sim.initial_particles,
            T=np.array(T),
            Z=np.array(Z),
            momentum=np.array(momentum),
            impulse_log=log,
            total_impulse=sim.surface_impulse.sum(axis=0),
            weight=float(m.sum()) * G,
            t_end=sim.time,
            lost=sim.lost,
            energy=energy,
            seconds=time.perf_counter() - t0,
        )
