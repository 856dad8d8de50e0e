"""The `tsim` command line."""

import argparse
import sys
import time
from collections.abc import Sequence

import numpy as np

from tsim import __version__

EXIT_BAD_INPUT = 2  # the scene (or another input) is wrong: the message says where
EXIT_BLOWUP = 3  # the run became numerically unstable


def _simulate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from sim.scene import SceneError, load_scene, with_overrides
    from sim.solver import Simulation, SimulationBlowup

    try:
        scene = with_overrides(load_scene(args.scene), duration=args.duration)
        sim = Simulation(scene, threads=args.threads)
    except SceneError as e:
        print(f"tsim: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    p = sim.params
    total = sim.n_frames if args.frames is None else min(sim.n_frames, args.frames)
    print(f"tsim {__version__}: {scene.run.name}: {sim.state.n} particles, h = {p.h:.4g} m, "
          f"dt = {sim.dt:.3g} s ({sim.steps_per_frame} steps/frame), c0 = {p.c0:.3g} m/s, "
          f"{total} frames", file=sys.stderr)
    t0 = time.perf_counter()
    last = None
    try:
        with sim, tqdm(total=total, unit="frame", disable=args.quiet, file=sys.stderr) as bar:
            for frame in sim.frames(max_frames=total):
                s = frame.stats
                bar.set_postfix_str(f"t={s.t:.3f}s n={s.particles} lost={s.lost} "
                                    f"dt={s.dt:.2e}s vmax={s.max_speed:.3g}m/s", refresh=False)
                bar.update(1)
                last = frame
            impulse = sim.surface_impulse
    except SimulationBlowup as e:
        print(f"tsim: error: {e}", file=sys.stderr)
        return EXIT_BLOWUP
    except KeyboardInterrupt:
        print("tsim: interrupted", file=sys.stderr)
        return 130
    wall = time.perf_counter() - t0
    steps = last.stats.steps if last else 0
    print(f"{scene.run.name}: {total} frames, t = {last.time if last else 0:.4g} s, {steps} steps in "
          f"{wall:.1f} s wall, {last.stats.particles if last else 0} particles "
          f"({last.stats.lost if last else 0} lost)")
    print("impulse on each surface since t = 0 (N s):")
    for s, j in zip(sim.surfaces, impulse, strict=True):
        print(f"  {s.name:<16} |J| = {np.linalg.norm(j):10.4g}   J = [{j[0]:.4g}, {j[1]:.4g}, {j[2]:.4g}]")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tsim",
        description="Simulate a tsunami striking an urban coastline (SPH with geometric constraints "
        "coupled to Bullet) and report where, when and how hard the water hits.",
    )
    parser.add_argument("--version", action="version", version=f"tsim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser(
        "simulate",
        help="run a scene and print the impulse each surface took",
        description="Run SCENE.toml to the end (or --duration / --frames) with a progress bar and "
        "print the total impulse on every surface. Exit codes: 0 done, 2 bad scene, 3 numerical "
        "blow-up.",
    )
    p.add_argument("scene", metavar="SCENE.toml", help="the scene file (TOML, SI units, z up)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="simulated seconds to run instead of the scene's run.duration")
    p.add_argument("--frames", type=int, default=None, metavar="N",
                   help="stop after N output frames (frame 0 is the initial state)")
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help="numba threads (default: all cores)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_simulate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        print(f"tsim: error: --duration {args.duration}: expected a number of seconds > 0",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.frames is not None and args.frames < 1:
        print(f"tsim: error: --frames {args.frames}: expected an integer >= 1", file=sys.stderr)
        return EXIT_BAD_INPUT
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
