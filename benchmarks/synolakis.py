"""The runup of a plane-beach run (samples/solitary_beach.toml, samples/solitary_steep_beach.toml)
against Synolakis (1987): his runup law for non-breaking solitary waves on a plane beach,
R/d = 2.831 sqrt(cot beta) (H/d)^(5/4), his breaking criterion H/d > 0.818 (cot beta)^(-10/9),
and a picture of the run at its highest. The beach's slope is read from the recording's terrain.

Reads a recording of the sample (it never runs the solver), prints one `name=value` line per
figure and writes the picture:

    tsim record samples/solitary_steep_beach.toml -o runs/solitary_steep_beach.mcap
    python benchmarks/synolakis.py runs/solitary_steep_beach.mcap -o docs/img/solitary_steep_beach_runup.png

The runup two ways: `tsim analyze`'s (the water's edge, the highest hazard cell wetter than half a
spacing), and the swash's tip (the highest beach point a particle touches, within a spacing of
the beach: what an observer marking the shoreline would see, an upper bound on the first).
"""

import argparse
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tsim.analyze.hazard import hazard_maps  # noqa: E402
from tsim.record.reader import RunReader  # noqa: E402


def runup_law(h_over_d: float, cot_beta: float) -> float:
    """Synolakis (1987) eq. 31: R/d of a non-breaking solitary wave on a 1:cot(beta) beach."""
    return 2.831 * math.sqrt(cot_beta) * h_over_d**1.25


def breaking_limit(cot_beta: float) -> float:
    """Synolakis (1987): the H/d above which a solitary wave breaks as it runs up,
    0.818 (cot beta)^(-10/9)."""
    return 0.818 * cot_beta ** (-10.0 / 9.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mcap", type=Path)
    ap.add_argument("-o", "--out", type=Path, default=None, help="the picture (PNG)")
    a = ap.parse_args()
    with RunReader(a.mcap) as r:
        scene = r.metadata.scene
        (wm,) = scene["wavemaker"]
        d, H = float(wm["depth"]), float(wm["height"])
        spacing = float(scene["fluid"]["spacing"])
        still = float(scene["terrain"]["still_water"])
        beach = r.meshes()["terrain"]
        toe = float(beach.vertices[beach.vertices[:, 2] < 1e-9][:, 0].max())  # the flat bottom's end
        top = beach.vertices[np.argmax(beach.vertices[:, 2])]
        cot_beta = float((top[0] - toe) / top[2])  # the plane beach's run over its rise
        maps = hazard_maps(r)
        edge = maps.runup()
        # the swash's tip: per frame the highest beach point a particle touches
        tips, times, best = [], [], None
        for f in r.frames():
            x, z = f.fluid.x[:, 0], f.fluid.x[:, 2]
            ground = np.maximum(x - toe, 0.0) / cot_beta
            touching = (z - ground < spacing) & (x > toe)
            tip = float(ground[touching].max()) if touching.any() else 0.0
            tips.append(tip - still)
            times.append(f.time)
            if best is None or tips[-1] > best[0]:
                best = (tips[-1], f.time, f.fluid.x.copy())
        particles = r.metadata.particles
    law = runup_law(H / d, cot_beta)
    tip_r = max(tips)
    print(f"depth={d:g}")
    print(f"height={H:g}")
    print(f"h_over_d={H / d:.4g}")
    print(f"spacing={spacing:g}")
    print(f"d_over_spacing={d / spacing:.3g}")
    print(f"particles={particles}")
    print(f"cot_beta={cot_beta:.4g}")
    print(f"breaking_h_over_d={breaking_limit(cot_beta):.4g}")
    print(f"breaks={H / d > breaking_limit(cot_beta)}")
    print(f"law_R_over_d={law:.4g}")
    print(f"edge_R_over_d={edge['max_runup'] / d:.4g}")
    print(f"edge_error={edge['max_runup'] / d / law - 1:+.3f}")
    print(f"tip_R_over_d={tip_r / d:.4g}")
    print(f"tip_error={tip_r / d / law - 1:+.3f}")
    print(f"edge_time={edge['time']:.3f}")
    print(f"tip_time={best[1]:.3f}")
    # the still water's own edge reads below the still-water level (the fill keeps particles a
    # radius off the beach, and the edge is where the water is half a spacing deep): the rise of
    # the edge from where it stood at t = 0 takes that offset out
    rise = max(tips) - tips[0]
    print(f"tip_at_rest_over_d={tips[0] / d:.4g}")
    print(f"tip_rise_R_over_d={rise / d:.4g}")
    print(f"tip_rise_error={rise / d / law - 1:+.3f}")
    if a.out is None:
        return
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(9, 6.5), gridspec_kw={"height_ratios": [3, 2]})
    x = best[2]
    near = x[:, 0] > toe + (still - 3 * law * d) * cot_beta  # the beach's upper part
    ax.scatter(x[near, 0], x[near, 2], s=2, c="tab:blue", label=f"particles at t = {best[1]:.2f} s")
    xs = np.linspace(x[near, 0].min(), toe + (still + 2 * law * d) * cot_beta, 50)
    ax.plot(xs, (xs - toe) / cot_beta, "k-", lw=1.5, label=f"beach 1:{cot_beta:.4g}")
    ax.axhline(still, color="0.5", ls=":", label="still water")
    ax.axhline(still + law * d, color="tab:red", ls="--", label=f"Synolakis's law, R/d = {law:.3f}")
    tip_label = f"this run's swash tip, R/d = {tip_r / d:.3f}"
    ax.axhline(still + tip_r, color="tab:green", ls="-.", label=tip_label)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    title = f"Solitary wave H/d = {H / d:g} on a 1:{cot_beta:.4g} beach, d = {d:g} m, spacing {spacing:g} m"
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_ylim(still - 2 * law * d, still + 2.5 * law * d)
    bx.plot(times, np.array(tips) / d, label="swash tip")
    bx.plot([row[0] for row in maps.shoreline], (np.array([row[1] for row in maps.shoreline]) - still) / d,
            label="water's edge (tsim analyze)")  # fmt: skip
    bx.axhline(law, color="tab:red", ls="--", label="Synolakis's law")
    bx.set_xlabel("t (s)")
    bx.set_ylabel("runup / d")
    bx.legend(fontsize=8)
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=110)
    print(f"picture={a.out}", file=sys.stderr)


if __name__ == "__main__":
    from bench_figures import run

    run(main)
