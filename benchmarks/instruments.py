"""What gauges and the force history cost: the dam break of benchmarks/step.py run twice side by side,
bare and instrumented (8 gauges sampled every step: 4 level gauges, 2 point gauges in the water,
2 pressure sensors on the walls; every surface's force and moment every step).

    python benchmarks/instruments.py --particles 100000 --threads 2

The two runs take their frames in turn (one frame of one, then one of the other), so that the
shared machine's noise falls on both alike; after --warmup frames each frame's wall time is
summed. The bare run asks its frames for nothing (Simulation.frames(outputs=())); the
instrumented one for the gauges and forces only. The last line is `overhead=<fraction>`.
"""

import argparse
import dataclasses
import time

from step import dam_break

from tsim.sim.scene import GaugeConfig
from tsim.sim.solver import Simulation


def instrumented(scene):
    """The dam break with gauges along the tank and on its walls."""
    lo, hi = scene.domain.min, scene.domain.max
    a = hi[1] - lo[1]
    gauges = [GaugeConfig(f"L{k}", (x, 0.5 * a)) for k, x in enumerate((0.25, 0.75, 1.25, 1.75))]
    gauges += [GaugeConfig("P0", (0.25, 0.5 * a, 0.2)), GaugeConfig("P1", (1.0, 0.5 * a, 0.05))]
    gauges += [GaugeConfig("S_floor", (0.8, 0.5 * a, 0.0)), GaugeConfig("S_end", (hi[0], 0.5 * a, 0.1))]
    return dataclasses.replace(scene, gauges=tuple(gauges))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=100_000)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--warmup", type=int, default=3, help="frames of each run before timing")
    ap.add_argument("--frames", type=int, default=10, help="timed frames of each run")
    args = ap.parse_args()
    scene = dam_break(args.particles)
    bare = Simulation(scene, threads=args.threads)
    inst = Simulation(instrumented(scene), threads=args.threads)
    print(
        f"particles={bare.state.n} dt={bare.dt:.3g} steps_per_frame={bare.steps_per_frame} "
        f"gauges={len(inst.scene.gauges)} threads={args.threads or 'all'}"
    )
    runs = {
        "bare": bare.frames(outputs=()),
        "instrumented": inst.frames(outputs=("gauges", "forces")),
    }
    seconds = dict.fromkeys(runs, 0.0)
    samples = 0
    for k in range(args.warmup + args.frames):
        if k == args.warmup:
            inst.phase_seconds.clear()
            bare.phase_seconds.clear()
        for name, frames in runs.items():
            t0 = time.perf_counter()
            frame = next(frames)
            if k >= args.warmup:
                seconds[name] += time.perf_counter() - t0
                if name == "instrumented":
                    samples += frame.gauges.n
    steps = args.frames * bare.steps_per_frame
    for name, s in seconds.items():
        print(f"{name}: {s:.3f} s for {steps} steps, {1e3 * s / steps:.2f} ms/step")
    phases = inst.phase_seconds
    print(
        f"gauge samples={samples}; instrumented run's gauge phase {phases.get('gauges', 0):.3f} s, "
        f"checks and force history {phases.get('checks', 0):.3f} s"
    )
    for name, sim in (("bare", bare), ("instrumented", inst)):
        print(f"{name} phases: " + " ".join(f"{p}={s:.3f}" for p, s in sim.phase_seconds.items()))
    overhead = seconds["instrumented"] / seconds["bare"] - 1.0
    print(f"overhead={overhead:.4f}")
    bare.close()
    inst.close()
    return 0


if __name__ == "__main__":
    from bench_figures import run

    run(main)
