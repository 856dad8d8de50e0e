"""Still water around two structures on the floor: what their faces carry against hydrostatics.

A tank 0.8 m x 0.6 m with water H = 0.3 m deep at rest; a column 0.12 m square through the
surface and a block 0.15 m high under the water stand on the floor. Over the settled frames the
impulse the water gave each face (the contact records of the structure, read by their face's
normal) is averaged to a force and compared with hydrostatics: (1/2) rho g H^2 B on each of the
column's vertical faces (B its width, H the still level there), rho g (H - h) A on the block's
top (A its area, h its height). Shared by tests/test_structures.py and benchmarks/structures.py.
"""

from dataclasses import dataclass

import numpy as np

from tsim.sim.scene import Scene, parse_scene
from tsim.sim.solver import Simulation

G = 9.81
SIZE = (0.8, 0.6)
DEPTH = 0.3
COLUMN = ((0.16, 0.24, 0.0), (0.28, 0.36, 0.45))
BLOCK = ((0.48, 0.22, 0.0), (0.64, 0.38, 0.15))


def scene(*, spacing: float, duration: float = 1.2, fluid: dict | None = None) -> Scene:
    return parse_scene(
        {
            "run": {"name": "structures", "duration": duration, "fps": 50},
            "fluid": {"spacing": spacing, "mesh_terms": True, **(fluid or {})},
            "domain": {"min": [0, 0, 0], "max": [SIZE[0], SIZE[1], 0.5]},
            "water": [{"min": [0, 0, 0], "max": [SIZE[0], SIZE[1], DEPTH]}],
            "structure": [
                {"name": "column", "min": list(COLUMN[0]), "max": list(COLUMN[1])},
                {"name": "block", "min": list(BLOCK[0]), "max": list(BLOCK[1])},
            ],
        }
    )


@dataclass
class StructureFigures:
    particles: int
    mass_error: float  # the particles' mass against rho0 times the scene's water volume, less 1
    level: float  # m, the still level over the tank's open water (mean of the settled frames)
    column_faces: tuple[float, ...]  # the column's four vertical faces' force / (1/2 rho g H^2 B)
    block_top: float  # the block's top's downward force / (rho g (H - h) A)
    block_sides: tuple[float, ...]  # the block's vertical faces / the pressure's integral over them
    seconds: float  # wall-clock seconds of the run


def _level(x: np.ndarray, m: np.ndarray, rho: np.ndarray, spacing: float) -> float:
    """The free surface over the open water between the structures and the walls (x in 0.3-0.45,
    beside no structure): each 2 x 2 spacing column's top particle plus half its size."""
    sel = (x[:, 0] > 0.33) & (x[:, 0] < 0.44) & (x[:, 1] > 0.1) & (x[:, 1] < 0.5)
    size = 0.5 * np.cbrt(m[sel] / rho[sel])
    col = np.floor(x[sel, :2] / (2.0 * spacing)).astype(np.int64)
    key = col[:, 0] * 100_000 + col[:, 1]
    top: dict[int, float] = {}
    for k, z in zip(key.tolist(), (x[sel, 2] + size).tolist(), strict=True):
        top[k] = max(top.get(k, -np.inf), z)
    return float(np.mean(list(top.values())))


def measure(sc: Scene, *, settled_after: float = 0.6, threads: int | None = None) -> StructureFigures:
    import time

    t0 = time.perf_counter()
    with Simulation(sc, threads=threads) as sim:
        rho0 = sim.params.rho0
        names = sim.surface_names
        col_id, blk_id = names.index("column"), names.index("block")
        meshes = sim.surface_meshes()
        fn = {col_id: meshes["column"].face_normals, blk_id: meshes["block"].face_normals}
        mass = float(sim.state.m.sum())
        water = SIZE[0] * SIZE[1] * DEPTH
        for lo, hi in (COLUMN, BLOCK):
            water -= (hi[0] - lo[0]) * (hi[1] - lo[1]) * min(hi[2], DEPTH)
        # impulse on each structure, by its face's outward normal: (surface, axis, side)
        imp: dict[tuple[int, int, int], np.ndarray] = {}
        window, levels = 0.0, []
        for f in sim.frames():
            if f.time <= settled_after + 1e-9:
                continue
            window += sim.frame_interval
            c = f.contacts
            for sid in (col_id, blk_id):
                sel = c.surface == sid
                n = fn[sid][c.face[sel]]
                ax = np.argmax(np.abs(n), axis=1)
                side = (n[np.arange(n.shape[0]), ax] > 0).astype(int)
                for a in range(3):
                    for s in (0, 1):
                        k = (sid, a, s)
                        pick = (ax == a) & (side == s)
                        imp[k] = imp.get(k, np.zeros(3)) + c.impulse[sel][pick].sum(axis=0)
            levels.append(_level(f.fluid.x, f.fluid.m, f.fluid.rho, sc.fluid.spacing))
        level = float(np.mean(levels))
        col_w = COLUMN[1][0] - COLUMN[0][0]
        faces = []
        for a in (0, 1):
            for s in (0, 1):
                # the water pushes each face inwards, against its outward normal
                push = -(1.0 if s else -1.0) * imp[(col_id, a, s)][a] / window
                faces.append(push / (0.5 * rho0 * G * level**2 * col_w))
        hb = BLOCK[1][2]
        area = (BLOCK[1][0] - BLOCK[0][0]) * (BLOCK[1][1] - BLOCK[0][1])
        top = -imp[(blk_id, 2, 1)][2] / window / (rho0 * G * (level - hb) * area)
        sides = []
        for a in (0, 1):
            b = BLOCK[1][1 - a] - BLOCK[0][1 - a]
            # the hydrostatic pressure's integral over a face from the floor to hb
            expect = rho0 * G * b * (level * hb - 0.5 * hb * hb)
            for s in (0, 1):
                push = -(1.0 if s else -1.0) * imp[(blk_id, a, s)][a] / window
                sides.append(push / expect)
        return StructureFigures(
            particles=sim.initial_particles,
            mass_error=mass / (rho0 * water) - 1.0,
            level=level,
            column_faces=tuple(faces),
            block_top=float(top),
            block_sides=tuple(sides),
            seconds=time.perf_counter() - t0,
        )
