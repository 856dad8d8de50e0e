"""Cost of `tsim analyze` against the cost of the recording it analyses (a dam break on a block).

    python benchmarks/analyze.py --particles 100000 --frames 100
    python benchmarks/analyze.py --mcap runs/bench_analyze.mcap      # an existing recording

Records --frames output frames of a ~--particles dam break (a 3D column 1 x 1 x 2 in units of
a = 0.5 m, tank 4a long, a block 2.4a..2.6a downstream) to MCAP only (no Rerun), unless --mcap
gives a recording. The recording's wall time is the /stats wall_time of its last frame (wall
seconds since the start of the run, as the recorder measured it); the analysis' is
analyze.pipeline.analyze() with every output, heatmap.png included. The last line is
`analysis_to_record_ratio=<x>`: analysis / recording wall time; the target is <= 0.25.
"""

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

from tsim.analyze.pipeline import analyze  # noqa: E402
from tsim.record.reader import RunReader  # noqa: E402


def scene(particles: int, fps: float, frames: int):
    from tsim.sim.scene import parse_scene

    # HCP holds sqrt(2)/spacing^3 particles per m^3; the column is a x a x 2a with a = 0.5 m
    a = 0.5
    spacing = (math.sqrt(2) * 2 * a**3 / particles) ** (1 / 3)
    return parse_scene(
        {
            "run": {"name": "bench_analyze", "duration": (frames + 1) / fps, "fps": fps},
            "fluid": {"spacing": spacing},
            "domain": {"min": [0, 0, 0], "max": [4 * a, a, 3 * a]},
            "water": [{"min": [0, 0, 0], "max": [a, a, 2 * a]}],
            "structure": [
                {"name": "block", "min": [2.4 * a, 0.3 * a, 0], "max": [2.6 * a, 0.7 * a, 0.6 * a]}
            ],
        }
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=100_000)
    ap.add_argument("--frames", type=int, default=100, help="frames to record (frame 0: the initial state)")
    ap.add_argument("--fps", type=float, default=25.0, help="output frames per simulated second")
    ap.add_argument("--threads", type=int, default=None, help="numba threads for the recording")
    ap.add_argument("--mcap", type=Path, default=None, help="analyse this recording instead of making one")
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for the recording and the analysis (default: a temporary one)",
    )
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.out or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        mcap = args.mcap
        if mcap is None:
            from tsim.record.recorder import record

            mcap = folder / "bench_analyze.mcap"
            t0 = time.perf_counter()
            result = record(
                scene(args.particles, args.fps, args.frames),
                out=mcap,
                rerun="off",
                frames=args.frames,
                threads=args.threads,
                progress=False,
            )
            assert result.status == "complete", result.message
            print(f"recorded {result.frames} frames in {time.perf_counter() - t0:.1f} s (process wall)")
        with RunReader(mcap) as r:
            frames, n0 = r.frame_count, r.metadata.particles
            last = r.frame(-1).stats
            grid = r.frame(0).colour.values.shape
        record_wall = last.wall_time
        print(
            f"recording: {mcap.name}: {frames} frames, {n0} particles, {last.steps} steps, colour grid "
            f"{'x'.join(map(str, grid))}, {mcap.stat().st_size / 2**20:.1f} MiB; wall {record_wall:.1f} s "
            f"(/stats wall_time of the last frame), {record_wall / frames:.3f} s/frame"
        )

        t0 = time.perf_counter()
        res = analyze(mcap, out_dir=folder / "analysis", render=True)
        wall = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in (folder / "analysis").rglob("*") if p.is_file())
        print(
            f"analysis: {res.frames} frames in {wall:.1f} s wall, {wall / res.frames:.3f} s/frame; "
            f"{size / 2**20:.0f} MiB written"
        )
        print("stages (s): " + json.dumps({k: round(v, 2) for k, v in res.seconds.items()}))
    print(f"analysis_to_record_ratio={wall / record_wall:.3f}")
    return 0


if __name__ == "__main__":
    from bench_figures import run

    run(main)
