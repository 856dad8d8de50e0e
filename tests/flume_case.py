"""A piston wavemaker's solitary wave in a narrow flume: the wave it makes, at two gauges.

Shared by tests/test_wavemaker.py (the validation run) and benchmarks/wavemaker.py (the same
figures for other spacings and contact fractions, for the README). Still water `depth` deep from
the paddle's face at x0 = 0.1 m to the flume's end; level gauges 5 and 10 depths in front of the
paddle's rest position. The flume ends 4 depths beyond the far gauge, so that the wave's front
(sech^2 < 5% beyond 2.1 d/K of the crest) reflected from the end wall has not come back to the
far gauge when the crest passes it.
"""

import math
import time
from dataclasses import dataclass

import numpy as np

from tsim.sim.scene import Scene, parse_scene
from tsim.sim.solver import Simulation
from tsim.sim.wavemaker import SolitaryPaddle

X0 = 0.1  # the paddle's rest position, m
GAUGES = (5.0, 10.0)  # depths in front of the paddle


def flume_scene(
    *,
    spacing: float,
    depth: float = 0.1,
    height: float = 0.03,
    width_spacings: int = 4,
    fluid: dict | None = None,
) -> Scene:
    paddle = SolitaryPaddle(height=height, depth=depth)
    length = X0 + (GAUGES[-1] + 4.0) * depth
    width = width_spacings * spacing
    # until the crest has passed the far gauge: it reaches the paddle at about (lambda + S/2)/c
    duration = (paddle.lam + 0.5 * paddle.stroke + GAUGES[-1] * depth) / paddle.celerity + 0.25
    return parse_scene(
        {
            "run": {"name": "flume", "duration": round(duration, 2), "fps": 50},
            "fluid": {"spacing": spacing, **(fluid or {})},
            "domain": {"min": [0, 0, 0], "max": [length, width, 2.5 * depth]},
            "water": [{"min": [X0, 0, 0], "max": [length, width, depth]}],
            "wavemaker": [{"name": "paddle", "x0": X0, "wave": "solitary", "height": height, "depth": depth}],
            "gauge": [{"name": f"g{g:g}", "at": [X0 + g * depth, 0.5 * width]} for g in GAUGES],
        }
    )


@dataclass
class WaveFigures:
    particles: int
    height: tuple[float, ...]  # the wave's height at each gauge over the target's
    celerity: float  # between the two gauges, over sqrt(g (d + H))
    still: float  # the still-water depth the gauges read before the wave, m
    wall_seconds: float


def generated_wave(scene: Scene, threads: int | None = None) -> WaveFigures:
    """Run the flume; the wave's height at each gauge (the depth's peak, smoothed over 20 ms to
    take out the particles' jitter, less the still depth before the wave) and its celerity
    between them (the time shift that best aligns the two gauges' records)."""
    wm = scene.wavemakers[0]
    start = time.perf_counter()
    with Simulation(scene, threads=threads) as sim:
        logs = [f.gauges for f in sim.frames(outputs=("gauges",))]
        particles = sim.initial_particles
    wall = time.perf_counter() - start
    t = np.concatenate([g.t for g in logs])
    k = np.concatenate([g.gauge for g in logs])
    depth = np.concatenate([g.depth for g in logs])
    dt = float(np.median(np.diff(np.unique(t))))
    window = max(1, int(round(0.02 / dt)))
    series, heights, still = [], [], []
    for i in range(len(GAUGES)):
        sel = k == i
        ti, di = t[sel], depth[sel]
        smooth = np.convolve(di, np.ones(window) / window, mode="same")
        before = float(np.median(di[ti < 0.2 * ti[-1]]))
        heights.append((smooth[window:-window].max() - before) / wm.height)
        still.append(before)
        series.append((ti, smooth - before))
    # celerity: the shift maximising the overlap of the far record with the near one
    (t0, s0), (t1, s1) = series
    shifts = np.arange(0.0, 2.0 * (GAUGES[1] - GAUGES[0]) * wm.depth / math.sqrt(9.81 * wm.depth), dt / 4)
    score = [np.dot(s0, np.interp(t0 + sh, t1, s1, left=0.0, right=0.0)) for sh in shifts]
    best = shifts[int(np.argmax(score))]
    c = math.sqrt(9.81 * (wm.depth + wm.height))
    return WaveFigures(
        particles=particles,
        height=tuple(heights),
        celerity=(GAUGES[1] - GAUGES[0]) * wm.depth / best / c,
        still=float(np.mean(still)),
        wall_seconds=wall,
    )
