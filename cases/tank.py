"""What a settled tank says about the water: its level, its particles' spacing, its pressure.

Shared by tests/test_water.py and benchmarks/water.py (which prints the same figures for both
kernels, for the manual: docs/validation.md).
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from tsim.sim.scene import Scene, parse_scene
from tsim.sim.solver import Simulation

G = 9.81


def tank_scene(
    *,
    spacing: float,
    size=(0.6, 0.6),
    depth: float = 0.4,
    duration: float = 1.0,
    kernel: str = "wendland",
    fps: float = 50.0,
    periodic: tuple[str, ...] = (),
) -> Scene:
    """Water `depth` deep at rest in a tank of floor `size`, walled on every side (but the faces
    of the `periodic` axes, which the water goes through to the other side)."""
    domain = {"min": [0, 0, 0], "max": [size[0], size[1], 1.5 * depth]}
    if periodic:
        domain["periodic"] = list(periodic)
    return parse_scene(
        {
            "run": {"name": "tank", "duration": duration, "fps": fps},
            "fluid": {"spacing": spacing, "kernel": kernel},
            "domain": domain,
            "water": [{"min": [0, 0, 0], "max": [size[0], size[1], depth]}],
        }
    )


@dataclass
class TankFigures:
    particles: int
    mass: float  # kg, the particles' total
    mass_asked: float  # kg, rho0 times the water volume of the scene
    level: float  # m, mean free-surface height over the settled frames (_level)
    close_bulk: float  # fraction of the bulk particles (>= 6 spacings from every wall) whose
    # nearest neighbour is closer than 0.85 spacing
    close_walls: float  # the same for the particles within 2 spacings of a wall
    slope: float  # -dp/dz over the bulk, in rho0 g (1 is hydrostatic)
    floor: float  # the pressure fit's value at the floor, in rho0 g H (H the depth asked)
    floor_load: float  # the floor's and walls' vertical impulse over the settled window / (M g T)
    lost: int
    neighbours: float  # mean neighbour count in the bulk
    nn_median: float  # the median nearest-neighbour distance, in spacings (all particles)
    nn_min: float  # the smallest, in spacings
    clumped: float  # fraction of all particles closer than 0.6 spacing to a neighbour


def _level(frame, lo, hi, spacing: float) -> float:
    """The free surface over [lo, hi] in x and y: in each column of 2 x 2 spacings there, the top
    particle's height plus half its own size ((m / rho)^(1/3) / 2, the height its volume reaches
    above its centre), averaged over the columns."""
    x = frame.fluid.x
    size = 0.5 * np.cbrt(frame.fluid.m / frame.fluid.rho)
    sel = np.all((x[:, :2] > lo) & (x[:, :2] < hi), axis=1)
    col = np.floor((x[sel, :2] - lo) / (2.0 * spacing)).astype(np.int64)
    key = col[:, 0] * 100_000 + col[:, 1]
    top = {}
    for k, z, r in zip(key.tolist(), x[sel, 2].tolist(), size[sel].tolist(), strict=True):
        if z + r > top.get(k, -np.inf):
            top[k] = z + r
    return float(np.mean(list(top.values())))


def settle(
    scene: Scene,
    *,
    settled_after: float = 0.5,
    threads: int | None = None,
    on_frame: Callable[[Simulation, object], None] | None = None,
) -> TankFigures:
    """Run the tank scene and measure it over the frames after `settled_after` seconds;
    on_frame(sim, frame), if given, is called on each of those frames too (more measurements)."""
    w = scene.water[0]
    size = np.subtract(w.max, w.min)
    depth = float(size[2])
    s = scene.fluid.spacing
    with Simulation(scene, threads=threads) as sim:
        rho0 = sim.params.rho0
        mass = float(sim.state.m.sum())
        walls = sim.surface_names.index("walls")
        slopes, floors, levels, jz, t_window = [], [], [], 0.0, 0.0
        lo, hi = np.array(w.min[:2]) + 0.25 * size[:2], np.array(w.min[:2]) + 0.75 * size[:2]
        for f in sim.frames():
            if f.time <= settled_after + 1e-9:
                continue
            t_window += sim.frame_interval
            jz += float(f.contacts.impulse[f.contacts.surface == walls, 2].sum())
            x, p = f.fluid.x, f.fluid.p
            # the pressure of the tank's middle, 2 h away from the floor and the surface
            core = (
                np.all((x[:, :2] > lo) & (x[:, :2] < hi), axis=1)
                & (x[:, 2] > 2 * sim.params.h)
                & (x[:, 2] < depth - 2 * sim.params.h)
            )
            b, a = np.polyfit(x[core, 2], p[core], 1)
            slopes.append(-b / (rho0 * G))
            floors.append(a / (rho0 * G * depth))
            levels.append(_level(f, lo, hi, s))
            if on_frame is not None:
                on_frame(sim, f)
        x = f.fluid.x
        nn = cKDTree(x).query(x, k=2)[0][:, 1] / s
        to_wall = (
            np.min(np.concatenate([x[:, :2] - w.min[:2], w.max[:2] - x[:, :2], x[:, 2:3]], axis=1), axis=1)
            / s
        )
        bulk = to_wall >= 6.0
        near = to_wall < 2.0
        sim.frame(outputs=())  # a frame sorts the particles by cell; then their neighbour list
        sim.lp.build(sim.state.x, sim.params.h)
        xs = sim.state.x
        to_wall_s = (
            np.min(np.concatenate([xs[:, :2] - w.min[:2], w.max[:2] - xs[:, :2], xs[:, 2:3]], axis=1), axis=1)
            / s
        )
        nb = float(np.mean(sim.lp.count[(to_wall_s >= 6.0) & (xs[:, 2] < depth - 3 * s)]))
        return TankFigures(
            particles=sim.initial_particles,
            mass=mass,
            mass_asked=rho0 * float(np.prod(size)),
            level=float(np.mean(levels)),
            close_bulk=float(np.mean(nn[bulk] < 0.85)),
            close_walls=float(np.mean(nn[near] < 0.85)),
            slope=float(np.mean(slopes)),
            floor=float(np.mean(floors)),
            floor_load=-jz / (mass * G * t_window),
            lost=sim.lost,
            neighbours=nb,
            nn_median=float(np.median(nn)),
            nn_min=float(nn.min()),
            clumped=float(np.mean(nn < 0.6)),
        )
