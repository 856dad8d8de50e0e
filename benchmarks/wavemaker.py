"""The solitary wave a piston wavemaker makes, at gauges 5 and 10 depths from the paddle.

Goring's trajectory for H = 0.03 m on d = 0.1 m in a flume 4 spacings wide (tests/flume_case.py):
the wave's height at each gauge over the target H, its celerity between them over
sqrt(g (d + H)), for each spacing and pair-constraint distance ([fluid] contact_fraction) asked.
Prints one `spacing/contact_fraction.name=value` line per figure:

    python benchmarks/wavemaker.py --spacing 0.01,0.00667 --contact-fraction 0.87,0.7 --threads 2
"""

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the shared case set-ups (tests/*_case.py)

from flume_case import flume_scene, generated_wave  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacing", default="0.01", help="comma-separated particle spacings, m")
    ap.add_argument("--contact-fraction", default="0.87,0.7", help="comma-separated [fluid] contact_fraction")
    ap.add_argument("--height", type=float, default=0.03)
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args()
    for spacing in (float(s) for s in a.spacing.split(",")):
        for cf in (float(c) for c in a.contact_fraction.split(",")):
            scene = flume_scene(spacing=spacing, height=a.height, fluid={"contact_fraction": cf})
            w = generated_wave(scene, threads=a.threads)
            tag = f"{spacing:g}/{cf:g}"
            print(f"{tag}.particles={w.particles}")
            print(f"{tag}.d_over_spacing={0.1 / spacing:.3g}")
            for g, h in zip(("5d", "10d"), w.height, strict=True):
                print(f"{tag}.height_{g}={h:.4g}")
            print(f"{tag}.celerity={w.celerity:.4g}")
            print(f"{tag}.still_depth={w.still:.4g}")
            print(f"{tag}.wall_seconds={w.wall_seconds:.1f}", flush=True)


if __name__ == "__main__":
    main()
