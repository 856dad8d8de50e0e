"""Solver throughput on a dam break: per-phase breakdown, memory per particle, particle-steps/s.

    python benchmarks/step.py --particles 100000 --threads 2
    python benchmarks/step.py --particles 20000 --threads 1 --periodic   # the tank's y sides periodic
    python benchmarks/step.py --particles 100000 --threads 2 --reference ../shared/bench/numba_ref_sph.py
    python benchmarks/step.py --particles 100000 --threads 2 --skin 0   # the list rebuilt every step

The flow is first developed for --warmup steps (it must leave its initial lattice: a disordered
flow is slower), then --steps steps are timed; then `particle_steps_per_s=<number>`. The summary
line says how many times the neighbour list was built (it is kept between builds where the flow
is slow enough: sim.sph.grid.LPGrid.refresh).
With `--reference SCRIPT` (a bare numba WCSPH step, such as the project's shared
numba_ref_sph.py, which prints `pst/s=<rate>`), that script runs before and after tsim in the
same sitting, on the same threads, with --reference-args, and the lines after it are its two
rates and `ratio=` tsim's rate over their mean (issue 21's measure: tsim per particle-step
against the bare kernel).
"""

import argparse
import math
import os
import re
import resource
import shlex
import subprocess
import sys
import time

from tsim.sim.scene import parse_scene
from tsim.sim.solver import Simulation


def dam_break(particles: int, kernel: str = "wendland", periodic: bool = False, skin: float | None = None):
    """A 3D dam break (column 1 x 1 x 2 in units of a, tank 4a long) holding ~`particles`; with
    `periodic`, the tank's y sides are periodic instead of walls (the same particles); `skin`:
    [fluid] neighbour_skin (None: the default)."""
    # HCP holds sqrt(2)/spacing^3 particles per m^3; the column is a x a x 2a with a = 0.5 m
    a = 0.5
    volume = 2 * a**3
    spacing = (math.sqrt(2) * volume / particles) ** (1 / 3)
    domain = {"min": [0, 0, 0], "max": [4 * a, a, 3 * a]}
    if periodic:
        domain["periodic"] = ["y"]
    fluid = {"spacing": spacing, "kernel": kernel}
    if skin is not None:
        fluid["neighbour_skin"] = skin
    return parse_scene(
        {
            "run": {"name": "bench", "duration": 10.0, "fps": 1000},
            "fluid": fluid,
            "domain": domain,
            "water": [{"min": [0, 0, 0], "max": [a, a, 2 * a]}],
        }
    )


REFERENCE_ARGS = "50 50 40 --nlist --f32 --steps 40 --warm 200"


def reference_rate(script: str, args: str, threads: int | None) -> float:
    """The bare kernel's particle-steps per second: its last `pst/s=` figure."""
    env = dict(os.environ)
    if threads:
        env["NUMBA_NUM_THREADS"] = str(threads)
    out = subprocess.run(
        [sys.executable, script, *shlex.split(args)], env=env, capture_output=True, text=True, check=True
    ).stdout
    rates = re.findall(r"pst/s=([0-9.eE+-]+)", out)
    if not rates:
        raise SystemExit(f"error: {script} printed no pst/s= figure")
    return float(rates[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=100_000)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--warmup", type=int, default=200, help="steps before timing (>= 200)")
    ap.add_argument("--steps", type=int, default=100, help="timed steps")
    ap.add_argument(
        "--kernel",
        default="wendland",
        choices=("wendland", "paper"),
        help="the SPH formulation ([fluid] kernel)",
    )
    ap.add_argument("--periodic", action="store_true", help="the tank's y sides periodic ([domain] periodic)")
    ap.add_argument("--skin", type=float, default=None, help="[fluid] neighbour_skin (default: the scene's)")
    ap.add_argument("--reference", default=None, help="a bare WCSPH step script, run before and after")
    ap.add_argument("--reference-args", default=REFERENCE_ARGS, help="its arguments")
    args = ap.parse_args()
    before = reference_rate(args.reference, args.reference_args, args.threads) if args.reference else None
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    sim = Simulation(dam_break(args.particles, args.kernel, args.periodic, args.skin), threads=args.threads)
    n = sim.state.n
    print(
        f"particles={n} h={sim.params.h:.4g} dt={sim.dt:.3g} threads={args.threads or 'all'} "
        f"periodic={list(sim.world.periodic_axes)}"
    )
    for _ in range(args.warmup):
        sim.step()
    sim.phase_seconds.clear()
    builds = -sim.lp.rebuilds
    t0 = time.perf_counter()
    for _ in range(args.steps):
        sim.step()
    wall = time.perf_counter() - t0
    builds += sim.lp.rebuilds
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    total = sum(sim.phase_seconds.values())
    print(
        f"simulated t={sim.time:.4f} s after {sim.step_count} steps; front at "
        f"x={sim.state.x[:, 0].max():.3f} m; lost={sim.lost}; "
        f"listed per particle {float(sim.lp.count.mean()):.1f} "
        f"(within h + {sim.lp.listed_skin / sim.params.h:.2f} h); "
        f"{sim.lp.rebuilds} list builds in {sim.step_count} steps, {builds} of them in the timed {args.steps}"
    )
    print("phase          ms/step   share")
    for name, sec in sim.phase_seconds.items():
        print(f"  {name:<12} {1e3 * sec / args.steps:8.2f}  {100 * sec / total:5.1f}%")
    print(f"  {'total':<12} {1e3 * wall / args.steps:8.2f}")
    print(
        f"peak_rss_bytes_per_particle={(rss1 - 0) * 1024 / n:.0f} "
        f"(solver-only estimate {(rss1 - rss0) * 1024 / n:.0f})"
    )
    rate = n * args.steps / wall
    print(f"particle_steps_per_s={rate:.0f}")
    sim.close()
    if before is not None:
        after = reference_rate(args.reference, args.reference_args, args.threads)
        print(f"reference: {args.reference} {args.reference_args}, run before and after")
        print(f"reference_before={before:.4g} reference_after={after:.4g}")
        print(f"ratio={rate / (0.5 * (before + after)):.3f}")
    return 0


if __name__ == "__main__":
    from bench_figures import run

    run(main)
