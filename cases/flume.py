"""A piston wavemaker's solitary wave in a flume: the wave it makes, measured as it travels.

Shared by tests/test_wavemaker.py (the validation run) and benchmarks/wavemaker.py (the same
figures for other spacings and settings, for the manual, docs/waves.md). Still water `depth` deep from the
paddle's face at x0 = 0.1 m to the flume's end. The flume is a slab 6 spacings wide, periodic
across (a 2D flume: no side wall that a flume 4 spacings wide would make of every particle), and
ends 4 depths beyond the farthest station, so that the wave's front reflected from the end wall
(sech^2 < 5% beyond 2.1 d/K of the crest) has not come back to it when the crest passes.

The wave is read from the particles of every frame (every 1/200 s), as a wave gauge reads the
surface: the water's depth along the flume, sum_j V_j w(x - x_j) / B (V_j = m_j / rho_j, w a 1D
Wendland C2 weight of half-width 4 spacings, B the slab's width), on points 1/4 spacing apart.
Its crest is that depth's largest value (refined by a parabola through the three points about
it) less the still depth; the wave's height at a station g is the crest's mean while it passes
from g - 1 to g + 1 depths (its frame-to-frame jitter, a per cent or two, averaged), and the
celerity is the crest's speed between the stations (a straight line through its positions from
the first to the last). Also the level gauges' (sim.gauges) reading at the two stations of the
table in docs/waves.md.
"""

import math
import time
from dataclasses import dataclass, field

import numpy as np

from tsim.sim.scene import Scene, parse_scene
from tsim.sim.solver import Simulation
from tsim.sim.wavemaker import DEFAULT_TRAJECTORY, SolitaryPaddle

X0 = 0.1  # the paddle's rest position, m
STATIONS = (5.0, 10.0)  # depths in front of the paddle: where the wave's height is read
FPS = 200  # frames a second: the crest moves 0.06 d between two
WINDOW_SPACINGS = 4.0  # the depth's weight's half-width along the flume, spacings
STATION_HALF_WIDTH = 1.0  # depths: a station's height is the crest's mean over g +- this


def flume_scene(
    *,
    spacing: float,
    depth: float = 0.1,
    height: float = 0.03,
    stations: tuple[float, ...] = STATIONS,
    width_spacings: int = 6,
    fluid: dict | None = None,
    wavemaker: dict | None = None,
) -> Scene:
    """The flume: `stations` (depths in front of the paddle) where the wave is read, the last
    4 depths before the end wall; level gauges at them. `fluid` and `wavemaker` add keys to
    [fluid] and the [[wavemaker]] (its trajectory, say)."""
    wm = {
        "name": "paddle",
        "x0": X0,
        "wave": "solitary",
        "height": height,
        "depth": depth,
        **(wavemaker or {}),
    }
    paddle = SolitaryPaddle(height=height, depth=depth, trajectory=wm.get("trajectory", DEFAULT_TRAJECTORY))
    length = X0 + (stations[-1] + 4.0) * depth
    width = width_spacings * spacing
    # until the crest has passed the far station: it reaches the paddle at about (lambda + S/2)/c
    duration = (paddle.lam + 0.5 * paddle.stroke + stations[-1] * depth) / paddle.celerity + 0.25
    return parse_scene(
        {
            "run": {"name": "flume", "duration": round(duration, 2), "fps": FPS},
            "fluid": {"spacing": spacing, **(fluid or {})},
            "domain": {"min": [0, 0, 0], "max": [length, width, 2.5 * depth], "periodic": ["y"]},
            "water": [{"min": [X0, 0, 0], "max": [length, width, depth]}],
            "wavemaker": [wm],
            "gauge": [{"name": f"g{g:g}", "at": [X0 + g * depth, 0.5 * width]} for g in stations],
        }
    )


@dataclass
class WaveFigures:
    particles: int
    stations: tuple[float, ...]  # depths in front of the paddle
    height: tuple[float, ...]  # the crest's height at each station over the target's
    gauge_height: tuple[float, ...]  # the level gauges' peak there over the target's
    celerity: float  # the crest's speed over the target wave's celerity
    still: float  # the still depth before the wave, m
    wall_seconds: float
    # the fluid's energy and the work of each mechanism (sim.energy) when the crest passes each
    # station, J: {"kinetic", "potential", "elastic", "pairs", ..., "rest"} per station
    energy: tuple[dict, ...] = field(default_factory=tuple)
    crest: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (t, x_crest / d from x0, H / H0)


def _w1(u: np.ndarray) -> np.ndarray:
    """The 1D Wendland C2 weight of half-width 1: (5/4)(1 - |u|)^3 (1 + 3|u|), integral 1."""
    a = np.abs(u)
    return np.where(a < 1.0, 1.25 * (1.0 - a) ** 3 * (1.0 + 3.0 * a), 0.0)


def water_depth(
    x: np.ndarray, volume: np.ndarray, at: np.ndarray, half_width: float, width: float
) -> np.ndarray:
    """The water's depth at the points `at` along x: sum_j V_j w((at - x_j) / L) / (L B)."""
    order = np.argsort(x)
    xs, vs = x[order], volume[order]
    lo = np.searchsorted(xs, at - half_width)
    hi = np.searchsorted(xs, at + half_width)
    out = np.empty(at.shape[0])
    for k in range(at.shape[0]):
        out[k] = (_w1((xs[lo[k] : hi[k]] - at[k]) / half_width) * vs[lo[k] : hi[k]]).sum()
    return out / (half_width * width)


def _crest(at: np.ndarray, depth: np.ndarray) -> tuple[float, float]:
    """(position, value) of the largest depth, refined by the parabola through it and its neighbours."""
    i = min(max(int(np.argmax(depth)), 1), depth.shape[0] - 2)
    y0, y1, y2 = depth[i - 1 : i + 2]
    den = y0 - 2.0 * y1 + y2
    if den >= 0.0:
        return float(at[i]), float(y1)
    s = 0.5 * (y0 - y2) / den
    return float(at[i] + s * (at[1] - at[0])), float(y1 - 0.25 * (y0 - y2) * s)


def generated_wave(scene: Scene, threads: int | None = None) -> WaveFigures:
    """Run the flume and read the wave (the module's docstring)."""
    wm, sp = scene.wavemakers[0], scene.fluid.spacing
    d, H = wm.depth, wm.height
    width = scene.domain.max[1] - scene.domain.min[1]
    stations = tuple(float(g.at[0] - X0) / d for g in scene.gauges)
    # the crest is looked for from 2 depths in front of the paddle's face (its stroke is ~1.4 d)
    at = np.arange(X0 + 2.0 * d, scene.domain.max[0] - WINDOW_SPACINGS * sp, 0.25 * sp)
    start = time.perf_counter()
    rows, energy, logs, still = [], [], [], None
    with Simulation(scene, threads=threads) as sim:
        for f in sim.frames(outputs=("fluid", "gauges")):
            logs.append(f.gauges)
            depth = water_depth(f.fluid.x[:, 0], f.fluid.m / f.fluid.rho, at, WINDOW_SPACINGS * sp, width)
            if still is None:
                still = float(np.median(depth))
            xc, top = _crest(at, depth)
            s = f.stats
            rows.append((f.time, (xc - X0) / d, (top - still) / H))
            energy.append(
                {
                    "kinetic": s.kinetic_energy,
                    "potential": s.potential_energy,
                    "elastic": s.elastic_energy,
                    **{
                        k: getattr(s, f"work_{k}")
                        for k in ("pairs", "solids", "viscosity", "diffusion", "shifting")
                    },
                }
            )
        particles = sim.initial_particles
    wall = time.perf_counter() - start
    crest = np.array(rows)
    e0 = energy[0]
    total0 = e0["kinetic"] + e0["potential"] + e0["elastic"]
    for e in energy:
        work = sum(e[k] for k in ("pairs", "solids", "viscosity", "diffusion", "shifting"))
        e["rest"] = e["kinetic"] + e["potential"] + e["elastic"] - total0 - work
    # the crest's passage at each station: the first frame it is beyond it (the wave, not the
    # paddle's bulge, which stays behind 2 d), interpolated with the frame before
    wave = crest[:, 2] > 0.5  # frames whose crest is the wave's (before it, the surface's ripples)
    heights, at_station = [], []
    for g in stations:
        # the crest's mean height while it passes from g - 1 to g + 1 depths (its frame-to-frame
        # jitter, a per cent or two, averaged over ~35 frames), the energy as it passes g
        near = wave & (np.abs(crest[:, 1] - g) <= STATION_HALF_WIDTH)
        heights.append(float(crest[near, 2].mean()))
        k = int(np.argmax(wave & (crest[:, 1] >= g)))
        a, b = crest[k - 1], crest[k]
        u = (g - a[1]) / (b[1] - a[1]) if b[1] > a[1] else 1.0
        at_station.append({key: e_a + u * (energy[k][key] - e_a) for key, e_a in energy[k - 1].items()})
    # celerity: a straight line through the crest's positions between the first and the last station
    sel = wave & (crest[:, 1] >= stations[0]) & (crest[:, 1] <= stations[-1])
    c = np.polyfit(crest[sel, 0], crest[sel, 1] * d, 1)[0]
    paddle = SolitaryPaddle(height=H, depth=d, trajectory=wm.trajectory or DEFAULT_TRAJECTORY)
    # the level gauges' peaks, smoothed over 20 ms as before
    t = np.concatenate([g.t for g in logs])
    k = np.concatenate([g.gauge for g in logs])
    dep = np.concatenate([g.depth for g in logs])
    dt = float(np.median(np.diff(np.unique(t))))
    window = max(1, int(round(0.02 / dt)))
    gauge = []
    for i in range(len(stations)):
        ti, di = t[k == i], dep[k == i]
        smooth = np.convolve(di, np.ones(window) / window, mode="same")
        before = float(np.median(di[ti < 0.2 * ti[-1]]))
        gauge.append(float((smooth[window:-window].max() - before) / H))
    return WaveFigures(
        particles=particles,
        stations=stations,
        height=tuple(heights),
        gauge_height=tuple(gauge),
        celerity=float(c / paddle.celerity),
        still=float(still),
        wall_seconds=wall,
        energy=tuple(at_station),
        crest=crest,
    )


def solitary_wave_energy(
    height: float, depth: float, width: float, rho: float = 1000.0, g: float = 9.81
) -> float:
    """A solitary wave's energy (kinetic and potential, Boussinesq's to first order):
    (8 / 3 sqrt(3)) rho g (H d)^(3/2) per width, J."""
    return 8.0 / (3.0 * math.sqrt(3.0)) * rho * g * (height * depth) ** 1.5 * width
