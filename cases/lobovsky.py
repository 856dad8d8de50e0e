"""Lobovsky et al. (2014) 3D dam break, H = 300 mm: the impact on the far wall's lowest sensor.

Shared by tests/test_validation.py and benchmarks/lobovsky.py. The tank of the experiment (1.61 m
long, 0.15 m wide; the column 0.6 m long and 0.3 m high against the back wall), run to
t sqrt(g/H) = 2.9, every step sampled at sensor 1 (on the far wall, 3 mm above the floor,
mid-width): the SPH pressure interpolated there (Shepard-normalised Wendland sum of the particles
within h) and the wall pressure from the impulse log (the far wall's impulse on a patch of 1.5
spacings around the sensor, per step and per area). The first impact is the first sample above
0.3 rho g H, where the digitised record first rises.

The peak a sensor reports is its record's low-passed at the kernel's resolution, v_max / (2 h)
(analyze/load_filter.py, as tsim analyze reports a pressure gauge's peak): the raw record's
spike is a water hammer, rho c0 u, the artificial sound speed's. The pulse's impulse is the
pressure's integral over the pulse, from the first impact for as long as the experiment's
pulse lasts (from its first impact until it falls to half its peak, T = 2.725).
"""

import math
import time
from pathlib import Path

import numpy as np

from tsim.analyze import load_filter
from tsim.sim.scene import parse_scene
from tsim.sim.solver import Simulation

G = 9.81
H = 0.3
SENSOR = np.array([1.61, 0.075, 0.003])
DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "lobovsky2014_H300_pressure_digitised.csv"
IMPACT_LEVEL = 0.3  # P = p / (rho g H) that marks the first impact


def measured() -> tuple[np.ndarray, np.ndarray]:
    """(T, P) of sensor 1 in the digitised record, in its order."""
    rows = [
        r.split(",")
        for r in DATA.read_text().splitlines()
        if r and not r.startswith("#") and r.startswith("sensor1")
    ]
    return np.array([float(r[1]) for r in rows]), np.array([float(r[2]) for r in rows])


def experiment() -> tuple[float, float, float]:
    """(first impact T, peak P, T of the peak) of sensor 1 in the digitised record."""
    t, p = measured()
    return float(t[np.argmax(p > IMPACT_LEVEL)]), float(p.max()), float(t[np.argmax(p)])


def pulse() -> tuple[float, float]:
    """(the pulse's duration in T, its impulse: the integral of P dT over it) of sensor 1 in the
    digitised record: from the first impact until, after the peak, P falls to half the peak."""
    t, p = measured()
    i0, k = int(np.argmax(p > IMPACT_LEVEL)), int(np.argmax(p))
    after = np.nonzero(p[k:] < 0.5 * p[k])[0][0] + k
    # linear between the samples either side of half the peak
    t_end = t[after - 1] + (p[after - 1] - 0.5 * p[k]) / (p[after - 1] - p[after]) * (t[after] - t[after - 1])
    return float(t_end - t[i0]), impulse(t, p, i0, float(t_end - t[i0]))


def impulse(t: np.ndarray, p: np.ndarray, start: int, duration: float) -> float:
    """The integral of p dt from sample `start` for `duration`, by trapezoids along the record
    (t non-decreasing: the digitised record's vertical strokes, samples at one time, add
    nothing), the last one cut where the duration ends."""
    end = t[start] + duration
    j = start + int(np.searchsorted(t[start:], end, side="right"))  # the first sample past the end
    if j >= t.shape[0]:
        return float(np.trapezoid(p[start:], t[start:]))
    p_end = p[j - 1] + (p[j] - p[j - 1]) * (end - t[j - 1]) / (t[j] - t[j - 1])
    return float(np.trapezoid(np.append(p[start:j], p_end), np.append(t[start:j], end)))


def scene(spacing: float, kernel: str, until_T: float = 2.9):
    return parse_scene(
        {
            "run": {"name": "lobovsky", "duration": until_T * math.sqrt(H / G), "fps": 100},
            "fluid": {"spacing": spacing, "kernel": kernel},
            "domain": {"min": [0, 0, 0], "max": [1.61, 0.15, 0.6]},
            "water": [{"min": [0, 0, 0], "max": [0.6, 0.15, H]}],
        }
    )


def record_sensors(
    spacing: float,
    kernel: str = "wendland",
    threads: int | None = None,
    *,
    until_T: float = 2.9,
    heights: tuple[float, ...] = (SENSOR[2],),
) -> dict:
    """Every step's pressure at sensors on the far wall (mid-width, at `heights` m above the
    floor), P = p / (rho g H) against T = t sqrt(g / H): "sph", the SPH pressure interpolated at
    the sensor (Shepard-normalised Wendland sum over h), and "wall", the wall's logged impulse on
    a square patch of 1.5 spacings around it (cut at the floor), per step and per area. Also
    the run's h, v_max, particles, steps and wall-clock seconds."""
    sim = Simulation(scene(spacing, kernel, until_T), threads=threads)
    h, rho0 = sim.params.h, sim.params.rho0
    patch = 0.5 * 1.5 * spacing  # half-width of the wall patch around the sensor, m
    walls = sim.surface_names.index("walls")
    points = [np.array([SENSOR[0], SENSOR[1], z]) for z in heights]
    # the patch's z range: centred on the sensor, cut at the floor (sensor 1 is 3 mm up)
    zr = [(max(z - patch, 0.0), max(z - patch, 0.0) + 2 * patch) for z in heights]
    t_sph, p_sph, p_wall = [], [[] for _ in heights], [[] for _ in heights]
    t0 = time.perf_counter()
    end = sim.n_frames * sim.frame_interval - sim.frame_interval
    while sim.time < end - 1e-9:
        sim.step()
        st = sim.state
        last = sim.last_step_contacts
        fresh = last is not None and last[2] == sim.time  # this step's records, before aggregation
        for k, at in enumerate(points):
            d = np.linalg.norm(st.x - at, axis=1)
            near = d < h
            q = d[near] / h
            w = (1 - q) ** 4 * (1 + 4 * q) * st.m[near] / st.rho[near]
            p_sph[k].append(float((w * st.p[near]).sum() / w.sum()) if w.sum() > 0 else 0.0)
            jx = 0.0
            if fresh:
                keys, vec, _ = last
                on = (
                    (keys[:, 0] == walls)
                    & (keys[:, 1] == 1)
                    & (np.abs(vec[:, 4] - at[1]) < patch)
                    & (vec[:, 5] >= zr[k][0])
                    & (vec[:, 5] < zr[k][1])
                )
                jx = float(vec[on, 0].sum())
            p_wall[k].append(jx / (sim.dt * (2 * patch) ** 2))
        t_sph.append(sim.time)
        if sim.step_count % 64 == 0:
            sim.frame(outputs={"contacts"})  # hands the records over as a frame: they do not pile up
    wall = time.perf_counter() - t0
    sim.close()
    scale = rho0 * G * H
    return {
        "t": np.array(t_sph),
        "T": np.array(t_sph) * math.sqrt(G / H),
        "sph": [np.array(p) / scale for p in p_sph],
        "wall": [np.array(p) / scale for p in p_wall],
        "h": h,
        "v_max": sim.params.v_max,
        "dt": sim.dt,
        "particles": sim.initial_particles,
        "steps": sim.step_count,
        "wall_seconds": wall,
    }


def run(spacing: float, kernel: str = "wendland", threads: int | None = None) -> dict:
    rec = record_sensors(spacing, kernel, threads)
    t, T = rec["t"], rec["T"]
    out = {k: rec[k] for k in ("particles", "steps", "wall_seconds")}
    fc = load_filter.pressure_cutoff_hz(rec["h"], rec["v_max"])
    out["cutoff_hz"] = fc
    duration, _ = pulse()
    for name in ("sph", "wall"):
        p = rec[name][0]
        hit = np.nonzero(p > IMPACT_LEVEL)[0]
        out[f"{name}_impact_T"] = float(T[hit[0]]) if hit.size else math.nan
        out[f"{name}_peak_P"] = float(p.max())
        out[f"{name}_peak_T"] = float(T[np.argmax(p)])
        # the wall record is per step: a 3 ms mean, as a pressure sensor of a few mm integrates
        k = max(1, int(round(0.003 / rec["dt"])))
        out[f"{name}_peak_P_3ms"] = float(np.convolve(p, np.ones(k) / k, mode="same").max())
        tu, pf = load_filter.lowpass(t, p, fc)
        pk, tk = load_filter.peak(tu, pf)
        out[f"{name}_filtered_peak_P"] = pk
        out[f"{name}_filtered_peak_T"] = tk * math.sqrt(G / H)
        out[f"{name}_pulse_impulse"] = impulse(T, p, int(hit[0]), duration) if hit.size else math.nan
    return out
