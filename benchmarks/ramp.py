"""Still water over a 1:3 terrain ramp (cases/ramp.py): the level over the flat and over the
slope, the terrain's vertical load against the water's weight, the mass against rho V, with the
mesh kernel terms ([fluid] mesh_terms) and without, side by side. Prints `on.name=value` /
`off.name=value` lines:

    python benchmarks/ramp.py --spacing 0.02 --threads 2
"""

import argparse
import dataclasses
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from tsim.cases.ramp import measure, scene, write_terrain  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacing", type=float, default=0.02)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--only", choices=("on", "off"), default=None, help="run one of the two")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        terrain = write_terrain(Path(tmp) / "ramp.obj")
        for name, on in (("on", True), ("off", False)):
            if a.only not in (None, name):
                continue
            fig = measure(scene(terrain, spacing=a.spacing, fluid={"mesh_terms": on}), threads=a.threads)
            for k, v in dataclasses.asdict(fig).items():
                print(f"{name}.{k}={v:.4g}" if isinstance(v, float) else f"{name}.{k}={v}", flush=True)


if __name__ == "__main__":
    from bench_figures import run

    run(main)
