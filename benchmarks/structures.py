"""Still water around two structures on the floor (cases/structures.py): the force on each
of a column's vertical faces against (1/2) rho g H^2 B, on a submerged block's top against
rho g (H - h) A, the mass against rho V and the level, with the mesh kernel terms ([fluid]
mesh_terms) and without, side by side. Prints `on.name=value` / `off.name=value` lines:

    python benchmarks/structures.py --spacing 0.02 --threads 2
    python benchmarks/structures.py --spacing 0.02 --threads 2 --duration 2.8   # two seiches

The loads are averaged from --settled-after (s) to the run's end, --duration (s). The default
window, 0.6-1.2 s, is about half the tank's first seiche (1.1 s along x, 0.9 s along y); 0.6-2.8 s
holds about two of each (on main at 4daf1e8 it moved no face's reading by more than 0.4%).
"""

import argparse
import dataclasses
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from tsim.cases.structures import measure, scene  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacing", type=float, default=0.02)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--fluid", action="append", default=[], metavar="KEY=VALUE", help="a [fluid] key")
    ap.add_argument("--duration", type=float, default=1.2, help="simulated seconds")
    ap.add_argument("--settled-after", type=float, default=0.6, help="the loads' window starts here, s")
    a = ap.parse_args()
    fluid = {}
    for kv in a.fluid:
        k, v = kv.split("=", 1)
        fluid[k] = float(v) if v.replace(".", "", 1).replace("-", "", 1).isdigit() else v
    for name, on in (("on", True), ("off", False)):
        sc = scene(spacing=a.spacing, duration=a.duration, fluid={**fluid, "mesh_terms": on})
        fig = measure(sc, settled_after=a.settled_after, threads=a.threads)
        for k, v in dataclasses.asdict(fig).items():
            if isinstance(v, tuple):
                v = ",".join(f"{x:.4f}" for x in v)
            print(f"{name}.{k}={v:.4g}" if isinstance(v, float) else f"{name}.{k}={v}", flush=True)


if __name__ == "__main__":
    from bench_figures import run

    run(main)
