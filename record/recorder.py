"""record(): run a scene, writing every frame to the MCAP file and (optionally) to Rerun, losing none.

The MCAP file is the source of truth; Rerun is a view of the same frames. However the run ends,
both are finished with every frame completed before the end:

* done: status "complete";
* SIGINT (Ctrl-C) or SIGTERM: status "interrupted", exit code 128 + the signal (130, 143).
  Both signals raise RecordingInterrupted, but never while a frame is being written or the
  files are being finished: a signal arriving then is held and acted on right after;
* SimulationBlowup: status "blowup", the frames before it kept (the CLI exits 3);
* any other exception: the files are finished (status "error" in the MCAP), then it propagates.

With rerun="off" neither record.rerun_log nor rerun is imported.
"""

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from tqdm import tqdm

from tsim.record.mcap_writer import RunWriter
from tsim.sim.scene import Scene, load_scene
from tsim.sim.solver import Simulation, SimulationBlowup
from tsim.sim.state import Frame

RerunMode = Literal["off", "save", "spawn", "serve"]
RERUN_MODES = ("off", "save", "spawn", "serve")
EXIT_BLOWUP = 3  # as tsim.cli.EXIT_BLOWUP


# Free space kept on the output file systems: a run stops (status "disk_full", exit 2) before the
# frame that could fill them, so that the MCAP file and the .rrd are finished whole instead of
# failing half-written (the Rerun writer thread only logs its ENOSPC). At least 1 MiB, and 4 frames'
# worth at the run's own bytes per frame so far (the .rrd is written asynchronously, so it lags).
DISK_RESERVE_MIN = 1 << 20
DISK_RESERVE_FRAMES = 4


class DiskFull(Exception):
    """The disk holding an output file is about to fill up."""


def _free_bytes(path: Path) -> int:
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize


def _check_disk(paths: list[Path], frames: int) -> None:
    """DiskFull when a file system holding `paths` has less left than the reserve."""
    for p in paths:
        try:
            written = p.stat().st_size if p.exists() else 0
            left = _free_bytes(p.parent)
        except OSError:
            continue
        need = max(DISK_RESERVE_MIN, DISK_RESERVE_FRAMES * written // max(frames, 1))
        if left < need:
            raise DiskFull(
                f"the disk holding {p} is nearly full ({left} bytes left, {need} kept in "
                f"reserve): stopped before frame {frames} so that the files stay whole"
            )


class RecordingInterrupted(BaseException):
    """SIGINT or SIGTERM during a recording. A BaseException, as KeyboardInterrupt, so that no
    `except Exception` on the way swallows it."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(f"interrupted by {signal.Signals(signum).name}")


@dataclass(frozen=True)
class RecordResult:
    """How a recording ended and what it wrote."""

    mcap_path: Path
    rrd_path: Path | None  # the .rrd written (rerun="save"), else None
    frames: int  # frames written to the MCAP file
    sim_time: float  # simulated time of the last frame written, s
    wall_time: float  # seconds from the start of the run to the files finished
    status: Literal["complete", "interrupted", "blowup", "disk_full"]
    message: str  # the blow-up's or the interruption's message; "" when complete
    signal: int | None  # the signal that interrupted the run
    surface_names: tuple[str, ...]
    surface_impulse: np.ndarray  # (S,3) impulse on each surface since t = 0, N s
    last_frame: Frame | None  # the last frame written

    @property
    def exit_code(self) -> int:
        """The process exit status for this ending: 0, 128 + signal, or EXIT_BLOWUP."""
        if self.status == "interrupted":
            return 128 + (self.signal or signal.SIGINT)
        if self.status == "disk_full":
            return 2
        return EXIT_BLOWUP if self.status == "blowup" else 0


class _SignalGuard:
    """While active (main thread only), SIGINT and SIGTERM raise RecordingInterrupted, except
    inside `hold()`, where they are remembered and raised when the outermost hold() ends."""

    def __init__(self) -> None:
        self._old: dict[int, object] = {}
        self._holding = 0
        self.held: int | None = None

    def __enter__(self) -> "_SignalGuard":
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old.clear()

    def _handler(self, signum, _frame) -> None:
        if self._holding:
            if self.held is None:
                self.held = signum
            return
        raise RecordingInterrupted(signum)

    def hold(self) -> "_Hold":
        return _Hold(self)


class _Hold:
    def __init__(self, guard: _SignalGuard) -> None:
        self.guard = guard

    def __enter__(self) -> None:
        self.guard._holding += 1

    def __exit__(self, exc_type, exc, tb) -> None:
        g = self.guard
        g._holding -= 1
        if not g._holding and g.held is not None and exc_type is None:
            signum, g.held = g.held, None
            raise RecordingInterrupted(signum)


def record(
    scene: Scene | str | Path,
    *,
    out: Path,
    rerun: RerunMode,
    frames: int | None = None,
    threads: int | None = None,
    progress: bool = True,
) -> RecordResult:
    """Run `scene` and record every output frame to the MCAP file `out` and, unless rerun is
    "off", to Rerun ("save": `out` with suffix .rrd; "spawn": a viewer; "serve": a gRPC + web
    viewer on 127.0.0.1, URL printed). `frames`: stop after that many frames. Raises SceneError
    for bad input before anything is written; see the module docstring for the endings."""
    if rerun not in RERUN_MODES:
        raise ValueError(f"rerun={rerun!r}: expected one of {', '.join(RERUN_MODES)}")
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    out = Path(out)
    rrd_path = out.with_suffix(".rrd") if rerun == "save" else None
    t0 = time.perf_counter()
    sim = Simulation(scene, threads=threads)
    total = sim.n_frames if frames is None else min(sim.n_frames, frames)
    status, message, signum = "complete", "", None
    writer = logger = bar = last = None
    with sim, _SignalGuard() as guard:
        try:
            with guard.hold():  # a half-made file or stream is worse than a finished empty one
                out.parent.mkdir(parents=True, exist_ok=True)
                metadata, meshes = sim.metadata(), sim.surface_meshes()
                writer = RunWriter(out, metadata=metadata, meshes=meshes)
                if rerun != "off":
                    from tsim.record.rerun_log import RerunLogger, open_stream

                    stream = open_stream(rerun, name=scene.run.name, rrd_path=rrd_path)
                    logger = RerunLogger(stream, metadata=metadata, meshes=meshes)
            bar = tqdm(total=total, unit="frame", disable=not progress, file=sys.stderr)
            outputs = [out] + ([rrd_path] if rrd_path is not None else [])
            for frame in sim.frames(max_frames=total):
                _check_disk(outputs, writer.frames_written)
                with guard.hold():  # a frame is written whole, to both, or not at all
                    writer.write_frame(frame)
                    if logger is not None:
                        logger.log_frame(frame)
                    last = frame
                s = frame.stats
                bar.set_postfix_str(
                    f"t={s.t:.4g}s n={s.particles} lost={s.lost} vmax={s.max_speed:.3g}m/s", refresh=False
                )
                bar.update(1)
        except SimulationBlowup as e:
            status, message = "blowup", str(e)
        except DiskFull as e:
            status, message = "disk_full", str(e)
        except RecordingInterrupted as e:
            status, message, signum = "interrupted", str(e), e.signum
        except KeyboardInterrupt:  # SIGINT outside the guard's reach (not the main thread)
            status, message, signum = "interrupted", "interrupted by SIGINT", int(signal.SIGINT)
        except BaseException as e:
            status, message = "error", f"{type(e).__name__}: {e}"
            raise
        finally:
            guard._holding += 1  # finishing the files is never interrupted (held, acted on below)
            if bar is not None:
                bar.close()
            try:
                if writer is not None:
                    writer.close(status=status, message=message)
            finally:
                if logger is not None and rerun != "serve":
                    logger.close()
        impulse = sim.surface_impulse
    if logger is not None and rerun == "serve":
        # the live stream outlives the run: keep serving the recording until asked to stop
        try:
            if status == "complete":
                print(
                    "tsim: the run is over; still serving it to the web viewer, Ctrl-C to stop",
                    file=sys.stderr,
                )
                while True:
                    time.sleep(0.5)
        except KeyboardInterrupt:
            pass
        finally:
            logger.close()
        if guard.held is not None and status == "complete":
            # a signal while finishing: the files are whole, but the caller asked to stop
            status, signum = "interrupted", guard.held
            message = f"interrupted by {signal.Signals(signum).name}"
    return RecordResult(
        mcap_path=out,
        rrd_path=rrd_path if rrd_path is not None and rrd_path.exists() else None,
        frames=writer.frames_written if writer is not None else 0,
        sim_time=last.time if last is not None else 0.0,
        wall_time=time.perf_counter() - t0,
        status=status,
        message=message,
        signal=signum,
        surface_names=sim.surface_names,
        surface_impulse=impulse,
        last_frame=last,
    )
