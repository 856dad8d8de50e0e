"""What a checkpoint costs: file size and time per checkpointed frame, against the frame itself.

    python benchmarks/checkpoint.py --particles 100000 --frames 6

The same frames of a dam break (benchmarks/step.py's) are written to two MCAP files, one with a
checkpoint (/checkpoint/fluid and /checkpoint, tsim record --resume's) at every frame and one
without; the difference of their sizes is what the checkpoints take, compressed as a recording
is. Prints the bytes of a frame and of a checkpoint, the seconds to take one (Simulation.
checkpoint) and to write it, and the last line `checkpoint_every_for_10_percent=<n>`: the
smallest run.checkpoint_every that keeps the checkpoints under 10 % of the recording.
"""

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # step.py, when run from elsewhere

from step import dam_break  # noqa: E402

from tsim.record.mcap_writer import RunWriter  # noqa: E402
from tsim.record.metadata import RunMetadata  # noqa: E402
from tsim.sim.solver import Simulation  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=100_000)
    ap.add_argument("--frames", type=int, default=6, help="frames measured (after frame 0)")
    ap.add_argument("--fps", type=float, default=25.0)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    import dataclasses

    scene = dam_break(args.particles)
    scene = dataclasses.replace(scene, run=dataclasses.replace(scene.run, fps=args.fps))
    take = write_cp = write_plain = 0.0
    with tempfile.TemporaryDirectory() as tmp, Simulation(scene, threads=args.threads) as sim:
        meta, meshes = RunMetadata.of(sim.metadata()), sim.surface_meshes()
        with_cp = RunWriter(Path(tmp) / "with.mcap", metadata=meta, meshes=meshes)
        plain = RunWriter(Path(tmp) / "plain.mcap", metadata=meta, meshes=meshes)
        measured = 0
        for frame in sim.frames(max_frames=args.frames + 1):
            if frame.index == 0:
                continue
            t0 = time.perf_counter()
            cp = sim.checkpoint()
            t1 = time.perf_counter()
            with_cp.write_frame(frame, cp)
            t2 = time.perf_counter()
            plain.write_frame(frame)
            t3 = time.perf_counter()
            take += t1 - t0
            write_cp += t2 - t1
            write_plain += t3 - t2
            measured += 1
        with_cp.close()
        plain.close()
        size_cp = (Path(tmp) / "with.mcap").stat().st_size
        size_plain = (Path(tmp) / "plain.mcap").stat().st_size
    n = sim.initial_particles
    frame_bytes = size_plain / measured
    cp_bytes = (size_cp - size_plain) / measured
    print(f"{n} particles, {measured} frames (zstd, as tsim record writes them)")
    print(
        f"frame:      {frame_bytes / 1e6:.2f} MB ({frame_bytes / n:.1f} B/particle), written in "
        f"{write_plain / measured * 1e3:.1f} ms"
    )
    print(
        f"checkpoint: {cp_bytes / 1e6:.2f} MB ({cp_bytes / n:.1f} B/particle, "
        f"{cp_bytes / frame_bytes:.2f} frames' worth), taken in {take / measured * 1e3:.1f} ms, "
        f"written in {(write_cp - write_plain) / measured * 1e3:.1f} ms"
    )
    every = math.ceil(cp_bytes / frame_bytes / 0.10 * (1 - 0.10)) if cp_bytes > 0 else 1
    # checkpoints every k frames take cp / (k frame + cp) of the file: <= 10 % for k >= 9 cp/frame
    print(f"checkpoint_every_for_10_percent={every}")
    return 0


if __name__ == "__main__":
    from bench_figures import run

    run(main)
