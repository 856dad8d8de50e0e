"""Lobovsky et al. (2014) 3D dam break, H = 300 mm: the impact on the far wall's lowest sensor.

Shared by tests/test_validation.py and benchmarks/lobovsky.py. The tank of the experiment (1.61 m
long, 0.15 m wide; the column 0.6 m long and 0.3 m high against the back wall), run to
t sqrt(g/H) = 2.9, every step sampled at sensor 1 (on the far wall, 3 mm above the floor,
mid-width): the SPH pressure interpolated there (Shepard-normalised Wendland sum of the particles
within h) and the wall pressure from the impulse log (the far wall's impulse on a patch of 1.5
spacings around the sensor, per step and per area). The first impact is the first sample above
0.3 rho g H, where the digitised record first rises.
"""

import math
import time
from pathlib import Path

import numpy as np

from tsim.sim.scene import parse_scene
from tsim.sim.solver import Simulation

G = 9.81
H = 0.3
SENSOR = np.array([1.61, 0.075, 0.003])
DATA = Path(__file__).resolve().parent / "data" / "lobovsky2014_H300_pressure_digitised.csv"
IMPACT_LEVEL = 0.3  # P = p / (rho g H) that marks the first impact


def experiment() -> tuple[float, float, float]:
    """(first impact T, peak P, T of the peak) of sensor 1 in the digitised record."""
    rows = [
        r.split(",")
        for r in DATA.read_text().splitlines()
        if r and not r.startswith("#") and r.startswith("sensor1")
    ]
    t = np.array([float(r[1]) for r in rows])
    p = np.array([float(r[2]) for r in rows])
    return float(t[np.argmax(p > IMPACT_LEVEL)]), float(p.max()), float(t[np.argmax(p)])


def scene(spacing: float, kernel: str):
    return parse_scene(
        {
            "run": {"name": "lobovsky", "duration": 2.9 * math.sqrt(H / G), "fps": 100},
            "fluid": {"spacing": spacing, "kernel": kernel},
            "domain": {"min": [0, 0, 0], "max": [1.61, 0.15, 0.6]},
            "water": [{"min": [0, 0, 0], "max": [0.6, 0.15, H]}],
        }
    )


def run(spacing: float, kernel: str = "wendland", threads: int | None = None) -> dict:
    sim = Simulation(scene(spacing, kernel), threads=threads)
    h, rho0 = sim.params.h, sim.params.rho0
    patch = 0.5 * 1.5 * spacing  # half-width of the wall patch around the sensor, m
    walls = sim.surface_names.index("walls")
    t_sph, p_sph, p_wall = [], [], []
    t0 = time.perf_counter()
    end = sim.n_frames * sim.frame_interval - sim.frame_interval
    while sim.time < end - 1e-9:
        sim.step()
        st = sim.state
        d = np.linalg.norm(st.x - SENSOR, axis=1)
        near = d < h
        q = d[near] / h
        w = (1 - q) ** 4 * (1 + 4 * q) * st.m[near] / st.rho[near]
        p_sph.append(float((w * st.p[near]).sum() / w.sum()) if w.sum() > 0 else 0.0)
        jx = 0.0  # this step's impulse records (the solver's per-step log, before aggregation)
        last = sim.last_step_contacts
        if last is not None and last[2] == sim.time:
            keys, vec, _ = last
            on = (
                (keys[:, 0] == walls)
                & (keys[:, 1] == 1)
                & (np.abs(vec[:, 4] - SENSOR[1]) < patch)
                & (vec[:, 5] < 2 * patch)
            )
            jx = float(vec[on, 0].sum())
        p_wall.append(jx / (sim.dt * (2 * patch) ** 2))
        t_sph.append(sim.time)
        if sim.step_count % 64 == 0:
            sim.frame(outputs={"contacts"})  # hands the records over as a frame: they do not pile up
    wall = time.perf_counter() - t0
    sim.close()
    T = np.array(t_sph) * math.sqrt(G / H)
    scale = rho0 * G * H
    out = {"particles": sim.initial_particles, "steps": sim.step_count, "wall_seconds": wall}
    for name, p in (("sph", np.array(p_sph) / scale), ("wall", np.array(p_wall) / scale)):
        hit = np.nonzero(p > IMPACT_LEVEL)[0]
        out[f"{name}_impact_T"] = float(T[hit[0]]) if hit.size else math.nan
        out[f"{name}_peak_P"] = float(p.max())
        out[f"{name}_peak_T"] = float(T[np.argmax(p)])
        # the wall record is per step: a 3 ms mean, as a pressure sensor of a few mm integrates
        k = max(1, int(round(0.003 / sim.dt)))
        out[f"{name}_peak_P_3ms"] = float(np.convolve(p, np.ones(k) / k, mode="same").max())
    return out
