"""How to size a sweep's workers: the same sweep with W workers x T threads per run.

    python benchmarks/sweep.py --particles 20000 --cases 4 --duration 0.2

Writes a dam-break base scene (benchmarks/step.py's column, ~`--particles`) and a sweep of
`--cases` cases (its water thrown at different speeds), then runs `tsim sweep` on a LocalCluster
as 2 workers x 1 thread and as 1 worker x 2 threads (on this machine's 2 cores), each into a
fresh folder, and prints each one's wall time and the ratio. More workers than cores / T is
refused by tsim sweep (numba's thread pools would fight over the cores).
"""

import argparse
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tsim.sim.scene import to_toml


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=20_000)
    ap.add_argument("--cases", type=int, default=4)
    ap.add_argument("--duration", type=float, default=0.2, help="simulated seconds a case")
    ap.add_argument("--layouts", default="2x1,1x2", help="workers x threads per run, comma separated")
    args = ap.parse_args()
    a = 0.5
    spacing = (math.sqrt(2) * 2 * a**3 / args.particles) ** (1 / 3)
    base = {
        "run": {"name": "bench", "duration": args.duration, "fps": 20},
        "fluid": {"spacing": spacing},
        "domain": {"min": [0, 0, 0], "max": [4 * a, a, 3 * a]},
        "water": [{"min": [0, 0, 0], "max": [a, a, 2 * a]}],
    }
    speeds = [[0.25 * k, 0.0, 0.0] for k in range(args.cases)]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "base.toml").write_text(to_toml(base))
        (folder / "sweep.toml").write_text(f'base = "base.toml"\n[grid]\n"water[0].velocity" = {speeds}\n')
        times = {}
        for layout in args.layouts.split(","):
            w, t = (int(x) for x in layout.split("x"))
            out = folder / f"out_{layout}"
            t0 = time.perf_counter()
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "tsim",
                    "sweep",
                    str(folder / "sweep.toml"),
                    "-o",
                    str(out),
                    "--workers",
                    str(w),
                    "--threads-per-run",
                    str(t),
                    "-q",
                ],
                check=True,
            )
            times[layout] = time.perf_counter() - t0
            print(
                f"{w} workers x {t} threads: {args.cases} cases of ~{args.particles} particles "
                f"in {times[layout]:.1f} s"
            )
    keys = list(times)
    if len(keys) == 2:
        print(f"ratio_{keys[1]}_over_{keys[0]}={times[keys[1]] / times[keys[0]]:.3f}")
    return 0


if __name__ == "__main__":
    from bench_figures import run

    run(main)
