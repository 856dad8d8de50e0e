"""What periodic sides cost: the same dam break with its y sides walls and periodic, every pass of
the step timed alternately in one process (the two runs share the machine's load), best of many.

    python benchmarks/periodic.py --particles 20000 --threads 1
    python benchmarks/periodic.py --particles 20000 --threads 1 --width 4   # a slab 4 h wide

The periodic sides are images in the neighbour list (sim/sph/grid.py): no particle is copied, a
particle within h of a periodic face takes its neighbours' images from the cells within h of the
opposite one, and every pair loop reads the image's shift from the list's entry. The last lines
are `periodic/walled ...`, the ratio of each pass's time, and `per_pair_ratio=<number>`, the
step's ratio per neighbour pair (a wall cuts its neighbours' kernels: the periodic run has more
pairs).
"""

import argparse
import math
import time

import numpy as np

from tsim.sim.params import support_radius
from tsim.sim.scene import parse_scene
from tsim.sim.solver import Simulation
from tsim.sim.sph.constraints import project_pairs


def scene(particles: int, width: float | None, periodic: bool):
    """A dam break (column a x w x 2a, tank 4a long), ~`particles`; w = a, or `width` h."""
    a = 0.5
    spacing = (math.sqrt(2) * 2 * a**3 / particles) ** (1 / 3)
    w = a
    if width is not None:  # as many particles in a column `width` h wide: h = k spacing
        k = support_radius(0.5, 50)[0]
        spacing = math.sqrt(math.sqrt(2) * 2 * a * a * width * k / particles)
        w = width * k * spacing
    domain = {"min": [0, 0, 0], "max": [4 * a, w, 3 * a]}
    if periodic:
        domain["periodic"] = ["y"]
    return parse_scene(
        {
            "run": {"name": "periodic", "duration": 10.0, "fps": 1000},
            "fluid": {"spacing": spacing},
            "domain": domain,
            "water": [{"min": [0, 0, 0], "max": [a, w, 2 * a]}],
        }
    )


def passes(sim: Simulation) -> dict:
    st, lp, sph = sim.state, sim.lp, sim._sph
    xp, corr = st.x.copy(), np.zeros_like(st.x)
    d = sim.params.contact_distance
    # the pairs the step brings closer (the default), or every pair closer than d (the paper's)
    x0 = st.x if sim.params.contact_approaching else st.x[:0]
    return {
        "neighbours": lambda: lp.build(st.x, sim.params.h),
        "density": lambda: sim._density(sph, sim.dt, wall_terms=sim._wall_terms),
        "forces": lambda: sim._forces(sph, sim.dt, wall_terms=sim._wall_terms),
        "pairs": lambda: project_pairs(xp, lp.nbr, lp.count, lp.images, d, 0.5, corr, x0),
        "step": sim.step,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=20_000)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--width", type=float, default=None, help="the tank's width in h (default: a = 0.5 m)")
    ap.add_argument("--warmup", type=int, default=200, help="steps before timing")
    ap.add_argument("--rounds", type=int, default=30, help="timed rounds of every pass")
    args = ap.parse_args()
    sims = {}
    for name, periodic in (("walled", False), ("periodic", True)):
        sim = Simulation(scene(args.particles, args.width, periodic), threads=args.threads)
        for _ in range(args.warmup):
            sim.step()
        sims[name] = sim
    timed = {k: passes(s) for k, s in sims.items()}
    best = {k: dict.fromkeys(timed[k], math.inf) for k in timed}
    for _ in range(args.rounds):
        for k, fs in timed.items():
            with sims[k]._numba_threads():
                for p, f in fs.items():
                    t0 = time.perf_counter()
                    f()
                    best[k][p] = min(best[k][p], time.perf_counter() - t0)
    pairs = {}
    for k, sim in sims.items():
        sim.lp.build(sim.state.x, sim.params.h)
        pairs[k] = float(sim.lp.count.mean())
        width = sim.world.hi[1] - sim.world.lo[1]
        print(
            f"{k:<9} particles={sim.state.n} width={width / sim.params.h:.2f} h "
            f"neighbours_per_particle={pairs[k]:.1f} ms: "
            + " ".join(f"{p}={1e3 * t:.3f}" for p, t in best[k].items())
        )
    w, q = best["walled"], best["periodic"]
    print("periodic/walled " + " ".join(f"{p}={q[p] / w[p]:.3f}" for p in w))
    print(f"per_pair_ratio={q['step'] / w['step'] * pairs['walled'] / pairs['periodic']:.3f}")
    for sim in sims.values():
        sim.close()
    return 0


if __name__ == "__main__":
    from bench_figures import run

    run(main)
