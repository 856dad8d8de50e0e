"""The water's invariants in a settled tank, for both SPH formulations side by side.

A 0.6 m x 0.6 m tank with 0.4 m of water at rest, settled for 0.5 s and measured over the next
0.5 s (cases/tank.py): the mass the particles carry against the scene's, the free-surface
level against the depth asked, the share of particles closer than 0.85 spacing to a neighbour in
the bulk and at the walls, the bulk pressure's slope and floor value against hydrostatic, the
walls' load against the weight. Prints one `kernel.name=value` line per figure:

    python benchmarks/water.py --spacing 0.035 --threads 2
"""

import argparse
import dataclasses
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from tsim.cases.tank import settle, tank_scene  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacing", type=float, default=0.035)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--kernels", default="wendland,paper")
    a = ap.parse_args()
    for kernel in a.kernels.split(","):
        t0 = time.perf_counter()
        fig = settle(tank_scene(spacing=a.spacing, kernel=kernel), threads=a.threads)
        d = dataclasses.asdict(fig)
        d["mass_error"] = fig.mass / fig.mass_asked - 1.0
        d["level_error"] = fig.level / 0.4 - 1.0
        d["wall_seconds"] = time.perf_counter() - t0
        for k, v in d.items():
            print(f"{kernel}.{k}={v:.4g}" if isinstance(v, float) else f"{kernel}.{k}={v}")


if __name__ == "__main__":
    from bench_figures import run

    run(main)
