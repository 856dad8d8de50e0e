"""The mesh kernel terms cell by cell (sim/sph/mesh_terms.py, build_mesh_cells) on a scene with
`[fluid] mesh_terms = true`: run it to --at seconds, then, on that state, how many bucket cells
take each kind (face by face, one plane in closed form, mapped), the bricks' memory and build time,
how far the plane and the mapped particles' A lies from the faces one by one (on the state's
largest A), and near_solids' time both ways (the best of --repeat calls). Prints name=value lines:

    python benchmarks/mesh_cells.py samples/coast.toml --at 0.8 --threads 2
"""

import argparse
import dataclasses
import time

import numpy as np

from tsim.sim.scene import load_scene
from tsim.sim.solver import Simulation
from tsim.sim.sph.mesh_terms import (
    CELL_FACES,
    CELL_MAP,
    CELL_PLANE,
    build_mesh_cells,
    empty_near,
    near_solids,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", nargs="?", default="samples/coast.toml")
    ap.add_argument("--at", type=float, default=0.8, help="simulated seconds to run before measuring")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    scene = load_scene(a.scene)
    scene = dataclasses.replace(scene, fluid=dataclasses.replace(scene.fluid, mesh_terms=True))
    with Simulation(scene, threads=a.threads) as sim:
        while sim.time < a.at:
            sim.step()
        # the arguments of the step's own call (Simulation._density)
        w, st = sim.world, sim.state
        walls, ms, poses = sim._terms_walls, w.solids_in_reach, sim._solid_poses.poses
        static = sim._mesh_active
        args = (st.x, walls, ms, poses, static)
        h, g = w.params.h, scene.gravity
        t0 = time.perf_counter()
        cells = build_mesh_cells(ms, walls, poses, static, h, g)
        build = time.perf_counter() - t0

        def terms(c):
            near = empty_near(st.n)
            best = np.inf
            for _ in range(a.repeat):
                t = time.perf_counter()
                near_solids(*args, h, g, st.conc, near, c)
                best = min(best, time.perf_counter() - t)
            return near, best

        exact, t_faces = terms(None)
        fast, t_cells = terms(cells)
    pairs = np.arange(exact.solid.shape[1])[None, :] < exact.count[:, None]  # (particle, slot) in use
    rows, slots = np.nonzero(pairs)
    s = exact.solid[rows, slots]
    local = st.x[rows] - poses.pos[s]  # the static solids: no rotation
    ijk = np.floor((local - ms.grid_origin[s]) / ms.grid_cell[s][:, None]).astype(np.int64)
    dims = ms.grid_dims[s]
    kind = cells.kind[ms.cell_base[s] + ijk[:, 0] + dims[:, 0] * (ijk[:, 1] + dims[:, 1] * ijk[:, 2])]
    a_exact = exact.avec[rows, slots]
    err = np.linalg.norm(fast.avec[rows, slots] - a_exact, axis=1) / np.linalg.norm(a_exact, axis=1).max()
    print(f"scene={a.scene} t={sim.time:.3f} particles={st.n} near={int((exact.count > 0).sum())}")
    for name, k in (("faces", CELL_FACES), ("plane", CELL_PLANE), ("map", CELL_MAP)):
        sel = kind == k
        print(f"cells_{name}={int((cells.kind == k).sum())} pairs_{name}={int(sel.sum())}")
        if sel.any() and k != CELL_FACES:
            e = err[sel]
            print(f"err_{name}_median={np.median(e):.2e} err_{name}_p99={np.quantile(e, 0.99):.2e}")
            print(f"err_{name}_max={e.max():.2e}")
    print(f"bricks_mb={cells.values.nbytes / 1e6:.1f} build_seconds={build:.2f}")
    print(f"near_solids_faces_ms={1e3 * t_faces:.1f} near_solids_cells_ms={1e3 * t_cells:.1f}")


if __name__ == "__main__":
    from bench_figures import run

    run(main)
