"""Lobovsky et al. (2014) 3D dam break, H = 300 mm: the impact on the far wall's lowest sensor.

The tank of the experiment (1.61 m long, 0.15 m wide; the column 0.6 m long and 0.3 m high against
the back wall), run to t sqrt(g/H) = 2.9, every step sampled at sensor 1 (on the far wall, 3 mm above
the floor, mid-width): the SPH pressure interpolated there (Shepard-normalised kernel sum of the
particles within h) and the wall pressure from the impulse log (the far wall's impulse on a patch
around the sensor, per step and per area). Prints the first impact time (the first sample above
0.3 rho g H, where the digitised record first rises) and the peak, against the experiment's, as
`name=value` lines:

    python benchmarks/lobovsky.py --spacing 0.0125 --threads 2
"""

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim.scene import parse_scene  # noqa: E402
from sim.solver import Simulation  # noqa: E402

G = 9.81
H = 0.3
SENSOR = np.array([1.61, 0.075, 0.003])
DATA = ROOT / "tests" / "data" / "lobovsky2014_H300_pressure_digitised.csv"
IMPACT_LEVEL = 0.3  # P = p / (rho g H) that marks the first impact


def experiment() -> tuple[float, float, float]:
    """(first impact T, peak P, T of the peak) of sensor 1 in the digitised record."""
    rows = [r.split(",") for r in DATA.read_text().splitlines()
            if r and not r.startswith("#") and r.startswith("sensor1")]
    t = np.array([float(r[1]) for r in rows])
    p = np.array([float(r[2]) for r in rows])
    return float(t[np.argmax(p > IMPACT_LEVEL)]), float(p.max()), float(t[np.argmax(p)])


def scene(spacing: float, kernel: str):
    return parse_scene({
        "run": {"name": "lobovsky", "duration": 2.9 * math.sqrt(H / G), "fps": 100},
        "fluid": {"spacing": spacing, "kernel": kernel},
        "domain": {"min": [0, 0, 0], "max": [1.61, 0.15, 0.6]},
        "water": [{"min": [0, 0, 0], "max": [0.6, 0.15, H]}],
    })


def run(spacing: float, kernel: str = "wendland", threads: int | None = None) -> dict:
    sim = Simulation(scene(spacing, kernel), threads=threads)
    h, rho0 = sim.params.h, sim.params.rho0
    patch = 0.5 * 1.5 * spacing  # half-width of the wall patch around the sensor, m
    walls = sim.surface_names.index("walls")
    t_sph, p_sph, p_wall = [], [], []
    t0 = time.perf_counter()
    for _ in sim.frames():
        pass_steps = sim.steps_per_frame
        break
    while sim.time < scene(spacing, kernel).run.duration - 1e-9:
        sim.step()
        st = sim.state
        d = np.linalg.norm(st.x - SENSOR, axis=1)
        near = d < h
        q = d[near] / h
        w = (1 - q) ** 4 * (1 + 4 * q) * st.m[near] / st.rho[near]
        p_sph.append(float((w * st.p[near]).sum() / w.sum()) if w.sum() > 0 else 0.0)
        jx = 0.0
        if sim._frame_contacts and sim._frame_contacts[-1][2] == sim.time:
            keys, vec, _ = sim._frame_contacts[-1]
            on = ((keys[:, 0] == walls) & (keys[:, 1] == 1) & (np.abs(vec[:, 4] - SENSOR[1]) < patch)
                  & (vec[:, 5] < 2 * patch))
            jx = float(vec[on, 0].sum())
        p_wall.append(jx / (sim.dt * (2 * patch) ** 2))
        t_sph.append(sim.time)
        if len(sim._frame_contacts) > 64:
            sim._frame_contacts.clear()
    wall = time.perf_counter() - t0
    sim.close()
    T = np.array(t_sph) * math.sqrt(G / H)
    scale = rho0 * G * H
    out = {"particles": sim.initial_particles, "steps": sim.step_count, "wall_seconds": wall,
           "steps_per_frame": pass_steps}
    for name, p in (("sph", np.array(p_sph) / scale), ("wall", np.array(p_wall) / scale)):
        hit = np.nonzero(p > IMPACT_LEVEL)[0]
        out[f"{name}_impact_T"] = float(T[hit[0]]) if hit.size else math.nan
        out[f"{name}_peak_P"] = float(p.max())
        out[f"{name}_peak_T"] = float(T[np.argmax(p)])
        # the wall record is per step: a 3 ms mean, as a pressure sensor of a few mm integrates
        k = max(1, int(round(0.003 / sim.dt)))
        out[f"{name}_peak_P_3ms"] = float(np.convolve(p, np.ones(k) / k, mode="same").max())
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacing", type=float, default=0.0125)
    ap.add_argument("--kernel", default="wendland", choices=("wendland", "paper"))
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args()
    t_imp, p_peak, t_peak = experiment()
    out = run(a.spacing, a.kernel, a.threads)
    print(f"experiment_impact_T={t_imp:.3f}")
    print(f"experiment_peak_P={p_peak:.3f}")
    print(f"experiment_peak_T={t_peak:.3f}")
    for k, v in out.items():
        print(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}")
    for name in ("sph", "wall"):
        print(f"{name}_impact_error={out[f'{name}_impact_T'] / t_imp - 1:+.3f}")
        print(f"{name}_peak_error={out[f'{name}_peak_P'] / p_peak - 1:+.3f}")


if __name__ == "__main__":
    main()
