"""Still water over a terrain ramp: its level over the flat and over the slope, the terrain's
vertical load against the water's weight, the mass against rho V.

A flume 0.9 m x 0.2 m; the terrain a flat bed at z = 0.02 m for x < 0.3 m, then a 1:3 ramp up
to z = 0.22 m at the far wall; the floor open (the terrain is the whole bed). Water to z = 0.2 m
at rest (0.18 m deep over the flat; the ramp's shoreline at x = 0.84 m). Over the settled frames
(1-2 s: the first second holds the fill's seiche): the level (the bed plus the water's volume
over the strip's area) over the flat (x 0.05-0.25) and over the slope (x 0.4-0.7, depth
0.147-0.047 m); the terrain's load from its contact records, the mean vertical force over the
window, against the weight of the water above it (all of it: the terrain is the whole bed, and
the flume's vertical walls carry no weight of water at rest). Shared by tests/test_mesh_terms.py
and benchmarks/ramp.py.
"""

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from tsim.sim.scene import Scene, parse_scene
from tsim.sim.solver import Simulation

G = 9.81
LENGTH, WIDTH, LEVEL = 0.9, 0.2, 0.2
BED, TOE, SLOPE = 0.02, 0.3, 1.0 / 3.0
FLAT = (0.05, 0.25)  # x of the level's windows
ON_SLOPE = (0.4, 0.7)


def bed(x: np.ndarray) -> np.ndarray:
    """The terrain's height at x, m."""
    return BED + SLOPE * np.clip(np.asarray(x) - TOE, 0.0, None)


def write_terrain(path: Path) -> Path:
    """The terrain as an open OBJ surface: the flat and the ramp, each two triangles (the
    flume's width), their shared edge at the toe."""
    xs = np.array([0.0, TOE, LENGTH])
    verts = np.array([(x, y, float(bed(x))) for x in xs for y in (0.0, WIDTH)])
    faces = np.array([[0, 2, 3], [0, 3, 1], [2, 4, 5], [2, 5, 3]])
    trimesh.Trimesh(verts, faces, process=False).export(path)
    return path


def water_volume() -> float:
    """The flume's water at rest: the box up to LEVEL less the terrain under it, m^3."""
    shore = TOE + (LEVEL - BED) / SLOPE
    under = BED * LENGTH + 0.5 * (shore - TOE) * (LEVEL - BED) + (LENGTH - shore) * (LEVEL - BED)
    return (LEVEL * LENGTH - under) * WIDTH


def scene(
    terrain: Path, *, spacing: float, duration: float = 2.0, fluid: dict | None = None, floor: bool = False
) -> Scene:
    """The ramp's scene; `floor`: the domain's floor closed under the terrain as well (the terrain
    covers it, so with the mesh terms its wall terms leave the water to the terrain's:
    sim.world.World.terms_walls; by default the floor is open, the terrain the whole bed)."""
    walls = ["x-", "x+", "y-", "y+"] + (["floor"] if floor else [])
    return parse_scene(
        {
            "run": {"name": "ramp", "duration": duration, "fps": 50},
            "fluid": {"spacing": spacing, "mesh_terms": True, **(fluid or {})},
            "domain": {"min": [0, 0, 0], "max": [LENGTH, WIDTH, 0.35], "walls": walls},
            "terrain": {"mesh": str(terrain), "dock": False},
            "water": [{"min": [0, 0, 0], "max": [LENGTH, WIDTH, LEVEL]}],
        }
    )


@dataclass
class RampFigures:
    particles: int
    mass_error: float  # the particles' mass against rho0 times the water's volume at rest, less 1
    level_flat: float  # m, the mean level over the flat (settled frames)
    level_slope: float  # m, over the slope
    terrain_load: float  # the terrain's mean vertical load / the water's weight (m g)
    seconds: float


def _level(x: np.ndarray, m: np.ndarray, rho: np.ndarray, xr: tuple[float, float]) -> float:
    """The level over x in xr: the bed's mean height there plus the water's volume (sum m / rho)
    over the strip's area (a top particle's height would read the particles' jitter as a rise)."""
    sel = (x[:, 0] >= xr[0]) & (x[:, 0] < xr[1])
    bed_mean = BED + SLOPE * np.mean(np.clip(np.linspace(xr[0], xr[1], 1001) - TOE, 0.0, None))
    return float(bed_mean + (m[sel] / rho[sel]).sum() / ((xr[1] - xr[0]) * WIDTH))


def measure(sc: Scene, *, settled_after: float = 1.0, threads: int | None = None) -> RampFigures:
    t0 = time.perf_counter()
    with Simulation(sc, threads=threads) as sim:
        rho0 = sim.params.rho0
        terrain = sim.surface_names.index("terrain")
        mass = float(sim.state.m.sum())
        window, fz, flat, slope = 0.0, 0.0, [], []
        for f in sim.frames():
            if f.time <= settled_after + 1e-9:
                continue
            window += sim.frame_interval
            c = f.contacts
            fz += float(c.impulse[c.surface == terrain, 2].sum())
            x, m, rho = f.fluid.x, f.fluid.m, f.fluid.rho
            flat.append(_level(x, m, rho, FLAT))
            slope.append(_level(x, m, rho, ON_SLOPE))
        return RampFigures(
            particles=sim.initial_particles,
            mass_error=mass / (rho0 * water_volume()) - 1.0,
            level_flat=float(np.mean(flat)),
            level_slope=float(np.mean(slope)),
            # the records are the water's impulse on the terrain: downward, the weight
            terrain_load=-fz / window / (mass * G),
            seconds=time.perf_counter() - t0,
        )
