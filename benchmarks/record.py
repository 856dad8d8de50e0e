"""Cost of recording: the same dam break run with recording off, then with `tsim record`'s recorder.

    cd benchmarks && python record.py --particles 100000 --fps 25 --frames 6

Run "off" iterates Simulation.frames() and drops the frames; run "on" is record.recorder.record()
with the MCAP file and, when record/rerun_log.py is there, a Rerun .rrd (`--rerun save`, the
default of `tsim record`; else the MCAP file only, and it says so). Both include building the
Simulation. Besides the two wall times it prints the seconds spent inside the MCAP writer and the
Rerun logger, measured in the loop. The last line is `recording_overhead_percent=<x>`:
(on - off) / off; the target is <= 15 %.
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # step.py, when run from elsewhere

from step import dam_break  # noqa: E402

import tsim.record.recorder as recorder  # noqa: E402
from tsim.record.mcap_writer import RunWriter  # noqa: E402
from tsim.sim.solver import Simulation  # noqa: E402

_spent = {"mcap": 0.0, "rerun": 0.0}


class _TimedWriter(RunWriter):
    def write_frame(self, frame, checkpoint=None) -> None:
        t = time.perf_counter()
        super().write_frame(frame, checkpoint)
        _spent["mcap"] += time.perf_counter() - t


def _timed_logger(cls):
    class TimedLogger(cls):
        def log_frame(self, frame) -> None:
            t = time.perf_counter()
            super().log_frame(frame)
            _spent["rerun"] += time.perf_counter() - t

    return TimedLogger


def _scene(particles: int, fps: float):
    import dataclasses

    s = dam_break(particles)
    return dataclasses.replace(s, run=dataclasses.replace(s.run, fps=fps))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=100_000)
    ap.add_argument("--fps", type=float, default=25.0, help="output frames per simulated second")
    ap.add_argument("--frames", type=int, default=6, help="frames per run (frame 0: the initial state)")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", type=Path, default=None, help="folder for the files (default: a temp one)")
    args = ap.parse_args()
    try:
        import tsim.record.rerun_log as rerun_log

        rerun = "save"
    except ImportError:
        rerun_log, rerun = None, "off"
        print("record/rerun_log.py not available: recording the MCAP file only (--rerun off)")
    scene = _scene(args.particles, args.fps)
    # load numba's cached kernels first: otherwise the first run (off) pays for it
    with Simulation(_scene(2000, args.fps), threads=args.threads) as warm:
        for _ in warm.frames(max_frames=2):
            pass

    t0 = time.perf_counter()
    with Simulation(scene, threads=args.threads) as sim:
        n, spf = sim.state.n, sim.steps_per_frame
        for _ in sim.frames(max_frames=args.frames):
            pass
    off = time.perf_counter() - t0
    print(
        f"particles={n} fps={args.fps:g} frames={args.frames} steps/frame={spf} "
        f"threads={args.threads or 'all'}"
    )
    print(f"off: {off:.2f} s wall ({off / args.frames:.3f} s/frame)")

    with tempfile.TemporaryDirectory() as tmp:
        folder = args.out or Path(tmp)
        out = folder / "bench.mcap"
        recorder.RunWriter = _TimedWriter  # count the time inside the writer (and logger)
        if rerun_log is not None:
            rerun_log.RerunLogger = _timed_logger(rerun_log.RerunLogger)
        t0 = time.perf_counter()
        result = recorder.record(
            scene, out=out, rerun=rerun, frames=args.frames, threads=args.threads, progress=False
        )
        on = time.perf_counter() - t0
        assert result.status == "complete", result.message
        sizes = f"mcap {out.stat().st_size / 2**20:.1f} MiB"
        if result.rrd_path is not None:
            sizes += f", rrd {result.rrd_path.stat().st_size / 2**20:.1f} MiB"
    what = "MCAP + Rerun .rrd" if rerun == "save" else "MCAP only"
    print(f"on ({what}): {on:.2f} s wall ({on / args.frames:.3f} s/frame); {sizes}")
    print(
        f"inside the loop: MCAP writer {_spent['mcap']:.2f} s "
        f"({1e3 * _spent['mcap'] / args.frames:.0f} ms/frame), Rerun logger {_spent['rerun']:.2f} s "
        f"({1e3 * _spent['rerun'] / args.frames:.0f} ms/frame) = "
        f"{100 * (_spent['mcap'] + _spent['rerun']) / off:.1f} % of the run without recording"
    )
    print(f"recording_overhead_percent={100 * (on - off) / off:.1f}")
    return 0


if __name__ == "__main__":
    from bench_figures import run

    run(main)
