"""The solitary wave a piston wavemaker makes, read as it travels down a flume.

Goring's principle (the paddle moves with the wave's depth-averaged velocity) for H = 0.03 m on
d = 0.1 m, in a slab 6 spacings wide and periodic across (cases/flume.py): the crest's height
over the target H as it passes each station (depths in front of the paddle), its celerity over
the target wave's, the level gauges' peaks, and the fluid's energy budget (sim.energy) as the crest
passes the last station. Each `--fluid` / `--wavemaker` setting is one run, side by side:

    python benchmarks/wavemaker.py --spacing 0.01 --threads 2
    python benchmarks/wavemaker.py --spacing 0.01 --stations 5,10,20,30 --threads 2
    python benchmarks/wavemaker.py --fluid "" --fluid "contact_fraction=0.87,artificial_viscosity=0.02"
    python benchmarks/wavemaker.py --wavemaker trajectory=goring1978 --wavemaker trajectory=grimshaw1971

Prints one `runK.name=value` line per figure, run K's spacing and settings first (`--markdown`
sets the runs side by side, a column each).
"""

import argparse
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from tsim.cases.flume import flume_scene, generated_wave, solitary_wave_energy  # noqa: E402
from tsim.sim.wavemaker import DEFAULT_TRAJECTORY  # noqa: E402


def _settings(text: str) -> dict:
    """'key=value,key=value' as a dict (values read as JSON where they parse, else strings)."""
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        key, _, value = item.partition("=")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value.strip()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacing", default="0.01", help="comma-separated particle spacings, m")
    ap.add_argument("--stations", default="5,10", help="comma-separated depths in front of the paddle")
    ap.add_argument("--height", type=float, default=0.03)
    ap.add_argument("--fluid", action="append", help="[fluid] keys of one run: key=value,... (repeat: runs)")
    ap.add_argument("--wavemaker", action="append", help="[[wavemaker]] keys of one run (repeat: runs)")
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args()
    stations = tuple(float(s) for s in a.stations.split(","))
    fluids = a.fluid or [""]
    makers = a.wavemaker or [""]
    count = 0
    for spacing in (float(s) for s in a.spacing.split(",")):
        for fluid in fluids:
            for maker in makers:
                scene = flume_scene(
                    spacing=spacing,
                    height=a.height,
                    stations=stations,
                    fluid=_settings(fluid),
                    wavemaker=_settings(maker),
                )
                w = generated_wave(scene, threads=a.threads)
                count += 1
                tag = f"run{count}"
                print(f"{tag}.spacing={spacing:g}")
                print(f"{tag}.fluid={fluid.replace(' ', '') or 'default'}")
                print(f"{tag}.wavemaker={maker.replace(' ', '') or 'default'}")
                print(f"{tag}.particles={w.particles}")
                print(f"{tag}.d_over_spacing={0.1 / spacing:.3g}")
                print(f"{tag}.trajectory={scene.wavemakers[0].trajectory or DEFAULT_TRAJECTORY}")
                for g, h, gh in zip(w.stations, w.height, w.gauge_height, strict=True):
                    print(f"{tag}.height_{g:g}d={h:.4g}")
                    print(f"{tag}.gauge_height_{g:g}d={gh:.4g}")
                print(f"{tag}.celerity={w.celerity:.4g}")
                print(f"{tag}.still_depth={w.still:.4g}")
                width = scene.domain.max[1] - scene.domain.min[1]
                print(f"{tag}.wave_energy_theory={solitary_wave_energy(a.height, 0.1, width):.4g}")
                for key, value in w.energy[-1].items():
                    print(f"{tag}.energy_{key}_at_{w.stations[-1]:g}d={value:.4g}")
                print(f"{tag}.wall_seconds={w.wall_seconds:.1f}", flush=True)


if __name__ == "__main__":
    from bench_figures import run

    run(main)
