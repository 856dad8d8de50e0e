"""The paper's Fig. 4: mean wall time per output frame against the number of particles.

    python benchmarks/scaling.py --threads 2                      # 10k, 20k, 40k, 80k and 1M
    python benchmarks/scaling.py --particles 10000 20000 40000 80000 --plot scaling.png

The scene (samples/coast.toml by default, the tsunami on the urban coastline) is run at particle
spacings chosen for each requested particle count (within 2%), for the first --frames frames (the
paper timed its first 10). As in the paper, finer particles mean a shorter time step (the CFL
step is proportional to the particle radius), so the number of steps per frame grows as n^(1/3):
a solver that is linear per step is n^(4/3) per frame. The script prints, per size, the wall
time per frame and per step, fits the exponent b of time = a * n^b by least squares in log-log
for both, and plots the per-frame times with the paper's O(n log2 n) curve through the smallest
size. Its last lines are `exponent_per_frame=<b>` and `exponent_per_step=<b>`.
Run it on a quiet machine: two numba processes sharing two cores slow each other many times over.
"""

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from tsim.sim.scene import SceneError, load_scene, parse_scene, scene_to_dict
from tsim.sim.solver import Simulation

ROOT = Path(__file__).resolve().parent.parent


def scene_at(base, spacing: float):
    """The base scene with the fluid spacing replaced (mesh paths stay resolved)."""
    data = scene_to_dict(base)
    data["fluid"]["spacing"] = spacing
    scene = parse_scene(data, source=base.source)
    return dataclasses.replace(scene, source=base.source)


def particle_count(scene) -> int:
    """Particles the scene's set-up places (water volumes less what lies inside solids)."""
    sim = Simulation(scene, threads=1)
    n = sim.state.n
    sim.close()
    return n


def time_frames(scene, frames: int, threads: int | None) -> dict:
    sim = Simulation(scene, threads=threads)
    n0 = sim.state.n
    frame_walls, steps = [], []
    it = sim.frames(max_frames=frames + 1)
    next(it)  # frame 0 is the initial state: no steps
    while True:
        s0, t0 = sim.step_count, time.perf_counter()
        try:
            next(it)
        except StopIteration:
            break
        frame_walls.append(time.perf_counter() - t0)
        steps.append(sim.step_count - s0)
    out = {
        "particles": n0,
        "particles_end": sim.state.n,
        "spacing": scene.fluid.spacing,
        "h": sim.params.h,
        "dt": sim.dt,
        "frames": len(frame_walls),
        "steps": int(sum(steps)),
        "wall_per_frame_s": float(np.mean(frame_walls)),
        "wall_per_step_s": float(sum(frame_walls) / max(sum(steps), 1)),
    }
    out["particle_steps_per_s"] = out["particles"] * out["steps"] / sum(frame_walls)
    sim.close()
    return out


def fit_exponent(n: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    """Least-squares b and a of t = a * n^b (in log-log)."""
    b, loga = np.polyfit(np.log(n), np.log(t), 1)
    return float(b), float(math.exp(loga))


def plot(rows: list[dict], b: float, a: float, path: Path, scene_name: str, threads) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.array([r["particles"] for r in rows], float)
    t = np.array([r["wall_per_frame_s"] for r in rows])
    fine = np.geomspace(n.min(), n.max(), 200)
    nlogn = t[0] * fine * np.log2(fine) / (n[0] * math.log2(n[0]))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, log in zip(axes, (False, True), strict=True):
        ax.plot(n, t, "o", color="tab:blue", label="tsim, measured")
        ax.plot(
            fine,
            nlogn,
            "-",
            color="k",
            lw=1,
            label=r"$O(n \log_2 n)$ through the first point (the paper's curve)",
        )
        ax.plot(fine, a * fine**b, "--", color="tab:orange", lw=1, label=f"fit: $t \\propto n^{{{b:.2f}}}$")
        ax.set_xlabel("particles")
        ax.set_ylabel("mean wall time per output frame (s)")
        if log:
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_title("log-log")
        else:
            small = n <= 80_000 * 1.05
            if small.sum() >= 2:
                ax.set_xlim(0, n[small].max() * 1.08)
                ax.set_ylim(0, t[small].max() * 1.25)
            ax.set_title("10k to 80k particles (as in the paper's Fig. 4)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle(f"{scene_name}: first {rows[0]['frames']} frames, {threads or 'all'} threads", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(ROOT / "samples" / "coast.toml"))
    ap.add_argument("--particles", type=int, nargs="+", default=[10_000, 20_000, 40_000, 80_000, 1_000_000])
    ap.add_argument("--frames", type=int, default=10, help="output frames timed per size (the paper: 10)")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--plot", default="scaling.png", help="where to write the figure (PNG)")
    ap.add_argument("--json", default=None, help="also write the measurements here")
    args = ap.parse_args()
    try:
        base = load_scene(args.scene)
    except SceneError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.frames < 1 or min(args.particles) < 100:
        print("error: --frames must be >= 1 and every --particles >= 100", file=sys.stderr)
        return 2
    # particles scale as spacing^-3 for a fixed scene; one count at the scene's own spacing calibrates
    n_base = particle_count(base)
    # warm-up: load the cached numba kernels (or compile them) outside the timings
    time_frames(scene_at(base, base.fluid.spacing * (n_base / 2000) ** (1 / 3)), 1, args.threads)
    rows = []
    print(f"scene={base.run.name} frames={args.frames} threads={args.threads or 'all'} fps={base.run.fps}")
    print("particles  spacing_m   dt_s       steps  s/frame    ms/step   particle-steps/s")
    for target in sorted(args.particles):
        spacing = base.fluid.spacing * (n_base / target) ** (1 / 3)
        for _ in range(4):  # what the solids cut out of the water varies with spacing: correct for it
            n = particle_count(scene_at(base, spacing))
            if abs(n - target) < 0.02 * target:
                break
            spacing *= (n / target) ** (1 / 3)
        r = time_frames(scene_at(base, spacing), args.frames, args.threads)
        rows.append(r)
        print(
            f"{r['particles']:>9}  {r['spacing']:.5f}  {r['dt']:.3e}  {r['steps']:>6}  "
            f"{r['wall_per_frame_s']:8.3f}  {1e3 * r['wall_per_step_s']:8.2f}  "
            f"{r['particle_steps_per_s']:12.0f}",
            flush=True,
        )
    n = np.array([r["particles"] for r in rows], float)
    b_frame, a_frame = fit_exponent(n, np.array([r["wall_per_frame_s"] for r in rows]))
    b_step, _ = fit_exponent(n, np.array([r["wall_per_step_s"] for r in rows]))
    plot(rows, b_frame, a_frame, Path(args.plot), base.run.name, args.threads)
    if args.json:
        Path(args.json).write_text(
            json.dumps({"rows": rows, "exponent_per_frame": b_frame, "exponent_per_step": b_step}, indent=2)
        )
    print(f"plot={args.plot}")
    print(f"exponent_per_frame={b_frame:.3f}")
    print(f"exponent_per_step={b_step:.3f}")
    return 0


if __name__ == "__main__":
    from bench_figures import run

    run(main)
