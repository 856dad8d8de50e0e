"""Where a recording's time goes, phase by phase: `tsim record` of a scene (by default the
coastline sample), the solver's step by its phases (Simulation.phase_seconds: sort, neighbours,
density, forces, the coupling's constraints and bodies, checks, gauges) and the recorder's own
(the checkpoints, the MCAP frames' encoding and writing, Rerun's logging; "other" is the rest of
the loop over the frames: their assembly, the progress bar). Prints `name=value` lines and a
table, ms per step and share of the loop:

    python benchmarks/phases.py samples/coast.toml --threads 2
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

from tsim.record.reader import RunReader
from tsim.record.recorder import record
from tsim.sim.scene import load_scene, with_overrides

RECORDER = ("checkpoint", "mcap", "rerun")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", nargs="?", default="samples/coast.toml")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scene's)")
    ap.add_argument("--rerun", choices=("off", "save"), default="off")
    a = ap.parse_args()
    scene = load_scene(a.scene)
    if a.duration is not None:
        scene = with_overrides(scene, duration=a.duration)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.mcap"
        t0 = time.perf_counter()
        res = record(scene, out=out, rerun=a.rerun, threads=a.threads, progress=False)
        wall = time.perf_counter() - t0
        with RunReader(out) as r:
            steps = res.frames * r.metadata.time.steps_per_frame
            particles = r.metadata.particles
    if res.status != "complete":
        print(f"the run ended {res.status}: {res.message}", file=sys.stderr)
        return 1
    ph = dict(res.phase_seconds)
    loop = ph.pop("frames")
    solver = {k: v for k, v in ph.items() if k not in RECORDER}
    rows = [*solver.items(), *((k, ph[k]) for k in RECORDER)]
    rows.append(("other", loop - sum(v for _, v in rows)))
    print(f"scene={a.scene} particles={particles} steps={steps} frames={res.frames}")
    print(
        f"wall_seconds={wall:.1f} loop_seconds={loop:.1f} particle_steps_per_s={particles * steps / loop:.0f}"
    )
    print("phase          ms/step   share")
    for name, sec in rows:
        print(f"  {name:<12} {1e3 * sec / steps:8.2f}  {100 * sec / loop:5.1f}%")
    for name, sec in rows:
        print(f"{name}_ms_per_step={1e3 * sec / steps:.3f}")
    return 0


if __name__ == "__main__":
    from bench_figures import run

    run(main)
