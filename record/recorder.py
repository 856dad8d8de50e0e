"""record(): run a scene, writing every frame to the MCAP file and (optionally) to Rerun, losing none.

The MCAP file is the source of truth; Rerun is a view of the same frames. However the run ends,
both are finished with every frame completed before the end:

* done: status "complete";
* SIGINT (Ctrl-C) or SIGTERM: status "interrupted", exit code 128 + the signal (130, 143).
  Both signals raise RecordingInterrupted, but never while a frame is being written or the
  files are being finished: a signal arriving then is held and acted on right after. The
  exception is raised wherever the main thread is, and a library may turn it into another
  (numpy reports it from a structured comparison as a TypeError) or swallow it: the guard
  remembers the signal, so such an exception, or the next frame, still ends the run as
  interrupted. Inside a finalizer (__del__), where Python could only print and drop it, it is
  not raised at all: the next frame ends the run;
* SimulationBlowup: status "blowup", the frames before it kept (the CLI exits 3);
* any other exception: the files are finished (status "error" in the MCAP), then it propagates.

With rerun="off" neither record.rerun_log nor rerun is imported.
"""

import hashlib
import json
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from tqdm import tqdm

from tsim.record.mcap_writer import RunWriter
from tsim.record.metadata import RunMetadata
from tsim.record.modes import RERUN_MODES, RerunMode
from tsim.record.packing import to_ns
from tsim.sim.scene import Scene, load_scene
from tsim.sim.solver import Simulation, SimulationBlowup
from tsim.sim.state import Checkpoint, Frame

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
    # wall seconds by phase: the solver's step (Simulation.phase_seconds) and the recorder's own,
    # "checkpoint", "mcap" (encoding and writing the frames), "rerun" (logging them), and "frames",
    # the loop over the run's frames in all (the rest of it: the frames' assembly, the progress)
    phase_seconds: dict[str, float] = field(default_factory=dict)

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

    def __init__(self, noted_interrupt: Callable[[], bool] | None = None) -> None:
        self._noted_interrupt = noted_interrupt
        self._old: dict[int, object] = {}
        self._holding = 0
        self.held: int | None = None
        self.fired: int | None = None  # the first signal raised, whatever became of its exception

    def __enter__(self) -> "_SignalGuard":
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handler)
            self._old_hook = sys.unraisablehook
            sys.unraisablehook = self._unraisable
            # a Ctrl-C before the guard whose KeyboardInterrupt a library dropped (the caller
            # noted it: tsim.cli.noted_ctrl_c): the run stops at its first check()
            if self._noted_interrupt is not None and self._noted_interrupt():
                self.fired = int(signal.SIGINT)
        return self

    def __exit__(self, *exc) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)
        if self._old:
            sys.unraisablehook = self._old_hook
        self._old.clear()

    def _handler(self, signum, frame) -> None:
        if self._holding:
            if self.held is None:
                self.held = signum
            return
        if self.fired is None:
            self.fired = signum
        if _in_finalizer(frame):
            return  # raised there it could only be printed and dropped: check() acts on it
        raise RecordingInterrupted(signum)

    def _unraisable(self, info) -> None:
        # the signal's exception where Python cannot raise it (a finalizer the stack walk did not
        # recognise, a gc callback): fired is set, so the next check() ends the run; say nothing.
        # Once a signal fired, nothing of a finalizer's: an object whose disposal the signal's
        # exception cut short fails again in its __del__ (llvmlite's ObjectRef while numba
        # compiles: "no attribute '_as_parameter_'"), the interrupt's wake, not news
        if isinstance(info.exc_value, RecordingInterrupted | KeyboardInterrupt) or self.fired is not None:
            return
        self._old_hook(info)

    def check(self) -> None:
        """Raise RecordingInterrupted if a signal was raised and its exception did not get here."""
        if self.fired is not None:
            raise RecordingInterrupted(self.fired)

    def hold(self) -> "_Hold":
        return _Hold(self)


def _in_finalizer(frame) -> bool:
    """Whether `frame` runs inside an object's finalizer (__del__, a weakref.finalize callback),
    where an exception is printed as "Exception ignored in ..." and dropped (llvmlite's objects
    are disposed of that way while numba compiles)."""
    while frame is not None:
        code = frame.f_code
        if code.co_name == "__del__" or (
            code.co_name == "__call__" and code.co_filename.endswith("weakref.py")
        ):
            return True
        frame = frame.f_back
    return False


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


class ResumeError(Exception):
    """A recording that cannot be continued, or one that must not be overwritten: the message
    names the file and what to do (the CLI exits 2)."""


class RecordingBusy(ResumeError):
    """Another live tsim process is writing the recording (it holds its lock)."""


def _busy(path: Path) -> RecordingBusy:
    return RecordingBusy(
        f"{path}: another tsim process is writing it (it holds the recording's lock): let it end, "
        "or stop it, before recording to or resuming this file"
    )


# A recording has one writer at a time: the writer holds an exclusive flock on the file for its
# whole life (a resume on the old file and on the new one it swaps in), and a second writer or
# resumer that cannot take it is refused. flock, not fcntl's record locks: those are dropped when
# any descriptor of the file in the process is closed (the readers open and close it).
_LOCK_TRIES = 100  # the file replaced between open and flock (a resume's swap) this often: give up


def _lock(path: Path, *, create: bool) -> int:
    """A descriptor of `path` (created when `create`) holding its exclusive flock; RecordingBusy
    if a live process holds it. The lock is on the file that is at `path` once it is held (a
    file swapped in between the open and the lock is opened again)."""
    import fcntl

    flags = (os.O_RDWR | os.O_CREAT if create else os.O_RDONLY) | getattr(os, "O_CLOEXEC", 0)
    for _ in range(_LOCK_TRIES):
        fd = os.open(path, flags, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise _busy(path) from None
        try:
            st, now = os.fstat(fd), os.stat(path)
            if (st.st_dev, st.st_ino) == (now.st_dev, now.st_ino):
                return fd
        except FileNotFoundError:
            pass
        os.close(fd)
        if not create and not path.exists():
            raise ResumeError(f"{path}: no such recording to resume")
    raise _busy(path)


def writer_alive(path: Path) -> bool:
    """Whether a live process holds the recording's writer lock (see _lock)."""
    import fcntl

    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # a lock taken here goes with it
    return False


def check_outputs(out: Path, rerun: str) -> None:
    """OutputError unless every file a recording to `out` would write can be written there (the
    MCAP file, and the .rrd with rerun="save"): checked before any is touched, so that a path that
    cannot be used never costs the file at another."""
    paths = [(out, "the recording")]
    if rerun == RerunMode.SAVE:
        paths.append((out.with_suffix(".rrd"), "the .rrd that --rerun save writes beside it"))
    for path, what in paths:
        if path.is_dir():
            raise OutputError(f"{path}: is a directory, expected a file path ({what})")
        for parent in path.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise OutputError(f"{path}: {parent} is a file, not a folder ({what})")
                if not os.access(parent, os.W_OK | os.X_OK):
                    raise OutputError(f"{path}: the folder {parent} cannot be written ({what})")
                break


class OutputError(ResumeError):
    """An output path that cannot be written (a directory, a folder that is a file): refused
    before any output is touched (the CLI exits 2)."""


def _temporary(path: Path) -> Path:
    """`path`, free for a new file: what is there (a resume's file left by a killed resume, or a
    link planted there) is removed, never followed. Only called with the recording's lock held,
    so that no live process is writing it."""
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
    return path


def _new_file(path: Path) -> None:
    """Create `path` as a new empty file, exclusively (O_EXCL, O_NOFOLLOW)."""
    os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644))


def scene_digest(scene: Scene) -> str:
    """sha256 of the scene file's bytes ("" for a scene given as tables, without a file)."""
    if scene.source is None:
        return ""
    return hashlib.sha256(Path(scene.source).read_bytes()).hexdigest()


def input_digests(scene: Scene) -> dict[str, str]:
    """sha256 of every file the scene reads besides itself (meshes, a DEM, paddle records, inflow
    series), by the key that names it ("terrain.mesh", "wavemaker[0].motion", ...): a resumed run
    must read the same inputs as the run it continues."""
    files: list[tuple[str, Path | None]] = []
    if scene.terrain is not None:
        files += [("terrain.mesh", scene.terrain.mesh), ("terrain.dem", scene.terrain.dem)]
    files += [(f"structure[{i}].mesh", s.mesh) for i, s in enumerate(scene.structures)]
    files += [(f"body[{i}].mesh", b.mesh) for i, b in enumerate(scene.bodies)]
    files += [(f"wavemaker[{i}].motion", w.motion) for i, w in enumerate(scene.wavemakers)]
    files += [(f"inflow[{i}].series", f.series) for i, f in enumerate(scene.inflows)]
    out = {}
    for key, path in files:
        if path is not None:
            try:
                out[key] = hashlib.sha256(Path(path).read_bytes()).hexdigest()
            except OSError:
                out[key] = ""  # gone: a resume that needs it says so when it reads the scene
    return out


def _changed_inputs(recorded: str | None, scene: Scene) -> list[str]:
    """The keys whose file differs from the recorded digests ([] when the recording predates
    them, or when nothing changed)."""
    if not recorded:
        return []
    try:
        then = json.loads(recorded)
    except ValueError:
        then = None
    if not isinstance(then, dict):
        return ["(the recorded input digests are unreadable)"]
    now = input_digests(scene)
    return sorted(k for k in then.keys() | now.keys() if then.get(k) != now.get(k))


def _source(scene: Scene, scene_sha256: str) -> dict[str, str]:
    """The recording's `source` metadata: the scene file's digest and its inputs' (JSON)."""
    return {"scene_sha256": scene_sha256, "inputs_sha256": json.dumps(input_digests(scene), sort_keys=True)}


def unfinished(out: Path, *, locked: bool = False) -> str | None:
    """Why the file `out` is an unfinished tsim recording that a new run would overwrite, or
    None (no file, a finished recording, or no tsim recording at all). A file whose writer is
    alive (it holds the lock) is said to be being written, whatever it holds; `locked`: the
    caller holds the lock itself (no other writer is alive)."""
    from tsim.record.reader import RecordingError, RecordingWarning, RunReader

    if not out.is_file():
        return None
    if not locked and writer_alive(out):
        return f"{out} is being written by another tsim process (it holds the recording's lock)"
    try:
        with warnings.catch_warnings():  # a killed writer's file: said below, in one line
            warnings.simplefilter("ignore", RecordingWarning)
            with RunReader(out) as r:
                result, frames, cps = r.result, r.frame_count, r.checkpoint_times()
    except (RecordingError, OSError):
        return None
    if result is not None and result.get("status") == "complete":
        return None
    how = "its writer was killed" if result is None else f"it ended {result.get('status')!r}"
    last = f", the last checkpoint at t = {cps[-1]:.6g} s" if cps else ", no checkpoint yet"
    return f"{out} holds an unfinished recording ({frames} frames, {how}{last})"


def record(
    scene: Scene | str | Path,
    *,
    out: Path,
    rerun: RerunMode,
    frames: int | None = None,
    threads: int | None = None,
    progress: bool = True,
    overwrite: bool = False,
    noted_interrupt: Callable[[], bool] | None = None,
) -> RecordResult:
    """Run `scene` and record every output frame to the MCAP file `out` and, unless rerun is
    "off", to Rerun ("save": `out` with suffix .rrd; "spawn": a viewer; "serve": a gRPC + web
    viewer on 127.0.0.1, URL printed). `frames`: stop after that many frames. Raises SceneError
    for bad input before anything is written; ResumeError if `out` holds an unfinished
    recording (continue it with resume(), or pass overwrite); see the module docstring for the
    endings. `noted_interrupt`: the caller's record of a Ctrl-C before the run whose
    KeyboardInterrupt a library may have dropped (True: the run stops at its first check; the
    command line passes tsim.cli.noted_ctrl_c)."""
    if rerun not in RERUN_MODES:
        raise ValueError(f"rerun={rerun!r}: expected one of {', '.join(RERUN_MODES)}")
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    out = Path(out)
    check_outputs(out, rerun)
    made = [d for d in (out.parent, *out.parent.parents) if not d.exists()]  # deepest first
    out.parent.mkdir(parents=True, exist_ok=True)
    existed = out.exists()
    lock = _lock(out, create=True)  # held until the run is over: one writer at a time
    try:
        if not overwrite and (why := unfinished(out, locked=True)) is not None:
            raise ResumeError(
                f"{why}: continue it with `tsim record --resume {out}`, or start again with --overwrite"
            )
        t0 = time.perf_counter()
        sim = Simulation(scene, threads=threads)
        source = _source(scene, scene_digest(scene))
        return _run(
            sim,
            scene,
            out,
            rerun,
            frames,
            progress,
            t0,
            source=source,
            resumes=[],
            noted_interrupt=noted_interrupt,
        )
    except BaseException:
        if not existed and out.is_file() and out.stat().st_size == 0:
            out.unlink()  # refused before anything was written: the lock's empty file goes,
            for d in made:  # and the folders made for it, if nothing else came into them
                try:
                    d.rmdir()
                except OSError:
                    break
        raise
    finally:
        os.close(lock)


def resume(
    mcap: Path,
    *,
    rerun: RerunMode,
    scene_file: str | Path | None = None,
    force: bool = False,
    threads: int | None = None,
    progress: bool = True,
    noted_interrupt: Callable[[], bool] | None = None,
) -> RecordResult | None:
    """Continue the unfinished recording `mcap` from its last checkpoint, as if it had never
    stopped: the frames up to the checkpoint are kept, the run goes on from there and the file
    is replaced by the whole run once the kept frames are in the new one (so that a stop at any
    moment leaves a whole recording). The scene is the recorded scene file (or `scene_file`),
    checked against the recorded sha256 (ResumeError if it changed, unless `force`: the run then
    goes on with the changed scene, and the recording says so). Returns None when the recording
    is complete (nothing to do). The recording's lock is held meanwhile (RecordingBusy if
    another process holds it), and every file the resume writes beside it is its own, made
    exclusively: the original is replaced only once the new file has every frame it had."""
    mcap = Path(mcap)
    if rerun not in RERUN_MODES:
        raise ValueError(f"rerun={rerun!r}: expected one of {', '.join(RERUN_MODES)}")
    if not mcap.is_file():
        raise ResumeError(f"{mcap}: no such recording to resume")
    check_outputs(mcap, rerun)
    lock = _lock(mcap, create=False)  # held until the run is over: one writer at a time
    try:
        return _resume(mcap, rerun, scene_file, force, threads, progress, noted_interrupt)
    finally:
        os.close(lock)


def _resume(
    mcap: Path, rerun: RerunMode, scene_file, force: bool, threads, progress: bool, noted_interrupt
) -> RecordResult | None:
    """resume(), the recording's lock held."""
    from tsim.record.reader import RecordingError, RecordingWarning, RunReader, printable
    from tsim.sim.scene import SceneError, parse_scene, with_overrides

    try:
        with warnings.catch_warnings():  # a killed writer's file is what a resume expects
            warnings.simplefilter("ignore", RecordingWarning)
            reader = RunReader(mcap)
            reader.frame_count  # noqa: B018 - scans an unfinished file now, its warning held
    except RecordingError as e:
        raise ResumeError(f"{e}: it cannot be resumed") from None
    with reader:
        meta, result = reader.metadata, reader.result
        if result is not None and result.get("status") == "complete":
            return None
        recorded_digest = (meta.source or {}).get("scene_sha256", "")
        file = scene_file if scene_file is not None else meta.scene_file
        if file is not None and not isinstance(file, (str, os.PathLike)):
            raise ResumeError(
                f"{mcap}: its metadata run.scene_file = {printable(json.dumps(file))[:80]}: expected "
                "the path of the scene file (a string): name the scene after --resume"
            )
        earlier = list(meta.resumes)
        recorded = meta.scene
        if recorded.get("fluid", {}).get("coupling") == "bullet":
            raise ResumeError(
                f"{mcap}: fluid.coupling = 'bullet' cannot be resumed (its fluid lives in Bullet's "
                "spheres, which a checkpoint does not hold): record it again"
            )
        try:
            if file is None:  # recorded from tables: the recorded scene is the scene
                scene, digest = parse_scene(recorded), ""
            else:
                if not Path(file).is_file():
                    raise ResumeError(f"{mcap}: its scene file {file} is gone: name it after --resume")
                scene = load_scene(file)
                digest = scene_digest(scene)
                if digest != recorded_digest and not force:
                    raise ResumeError(
                        f"{mcap}: the scene file {file} changed since the recording (sha256 "
                        f"{recorded_digest[:12] or 'none'}... recorded, {digest[:12]}... now): "
                        "resume with --force to go on with the changed scene"
                    )
                # the recorded run's duration (tsim record --duration overrides the file's)
                scene = with_overrides(scene, duration=float(recorded["run"]["duration"]))
            changed = _changed_inputs((meta.source or {}).get("inputs_sha256"), scene)
            if changed and not force:
                files = f"file{'s' if len(changed) > 1 else ''} of {', '.join(changed)}"
                raise ResumeError(
                    f"{mcap}: the {files} changed since the recording: resume with --force to go "
                    "on with the changed inputs"
                )
        except SceneError as e:
            raise ResumeError(f"{mcap}: {e}") from None
        cps = reader.checkpoint_times()
        cp = reader.checkpoint(cps[-1]) if cps else None
        where = f"{mcap}: its last checkpoint (/checkpoint at log time {cps[-1]:.6g} s)" if cps else ""
        if cp is not None and (why := _unlike_its_frame(reader, cps[-1], cp)):
            raise ResumeError(f"{where} is not its frame's: {why}")
        forced = digest != recorded_digest or bool(changed)
        t0 = time.perf_counter()
        sim = Simulation(scene, threads=threads)
        try:
            if cp is not None:
                # a forced resume's scene may have had another time step: its steps only bounded
                sim.restore(cp, steps_exact=not (forced or any(r.get("forced") for r in earlier)))
        except ValueError as e:  # a checkpoint that reads well but is not this scene's run
            sim.close()
            raise ResumeError(f"{where} does not fit the scene: {e}") from None
        except BaseException:
            sim.close()
            raise
        resumes = [
            *earlier,
            {"from_frame": cp.frame if cp is not None else -1, "scene_sha256": digest, "forced": forced},
        ]
        # the frames up to the checkpoint with their checkpoints, read as they are copied (the
        # reader stays open), so that the resumed recording is the unbroken run's
        kept = reader.frames(end=cp.time + 0.5 * sim.frame_interval) if cp is not None else iter(())
        with_cp = {to_ns(t) for t in cps}

        def checkpoint_of(frame: Frame) -> Checkpoint | None:
            return reader.checkpoint(frame.time) if to_ns(frame.time) in with_cp else None

        source = {"scene_sha256": recorded_digest}
        if "inputs_sha256" in (meta.source or {}):
            source["inputs_sha256"] = meta.source["inputs_sha256"]
        return _run(
            sim,
            scene,
            mcap,
            rerun,
            None,
            progress,
            t0,
            source=source,
            resumes=resumes,
            kept=(kept, checkpoint_of, reader.frame_count),
            noted_interrupt=noted_interrupt,
        )


def _unlike_its_frame(reader, t: float, cp: Checkpoint) -> str | None:
    """How the checkpoint `cp` found at log time `t` differs from the frame recorded there (its
    /stats: the frame, time, steps and particle counts the checkpoint must repeat), or None."""
    from tsim.record import topics as T

    ns = to_ns(t)
    stats = [reader.stats_of(reader.decode(*m), ns) for m in reader.iter_messages([T.STATS], ns, ns + 1)]
    if len(stats) != 1:
        return f"expected one /stats message at its log time, found {len(stats)}"
    s = stats[0]
    if to_ns(cp.time) != ns or s["t"] != cp.time:
        return f"t = {cp.time!r}: expected its frame's time, {s['t']!r} s (its log time {ns} ns)"
    for key, value in (
        ("frame", cp.frame),
        ("steps", cp.steps),
        ("particles", int(cp.ids.shape[0])),
        ("lost", cp.lost),
        ("entered", cp.entered),
    ):
        if s.get(key, 0) != value:
            return f"{key} = {value}: expected its frame's, {s.get(key, 0)} (/stats)"
    return None


def _run(
    sim: Simulation,
    scene: Scene,
    out: Path,
    rerun: RerunMode,
    frames: int | None,
    progress: bool,
    t0: float,
    *,
    source: dict,
    resumes: list,
    kept: tuple[Iterator[Frame], Callable[[Frame], Checkpoint | None], int] | None = None,
    noted_interrupt: Callable[[], bool] | None = None,
) -> RecordResult:
    """Record the run `sim` to `out` (and Rerun): the frames of a resumed run's `kept` (frames,
    each one's checkpoint or None, and the frames the recording has) first, into a file of its
    own beside `out` (and beside the .rrd), made exclusively; once it has as many frames as the
    recording had, it replaces it (so that a stop at any moment leaves a recording with every
    frame finished); then the run's own frames, a checkpoint every run.checkpoint_every frames."""
    rrd_path = out.with_suffix(".rrd") if rerun == RerunMode.SAVE else None
    total = sim.n_frames if frames is None else min(sim.n_frames, frames)
    every = scene.run.checkpoint_every if scene.fluid.coupling == "constraints" else 0
    status, message, signum = "complete", "", None
    writer = logger = bar = last = new_lock = None
    spent = dict.fromkeys(("checkpoint", "mcap", "rerun", "frames"), 0.0)  # the recorder's phases, s
    target = out if kept is None else out.with_name(out.name + ".resuming")
    rrd_target = rrd_path
    if kept is not None and rrd_path is not None:
        rrd_target = rrd_path.with_name(rrd_path.name + ".resuming")
    replaces = kept[2] if kept is not None else 0
    swapped = kept is None

    def swap() -> None:
        """The resumed files replace the recording's: the .rrd too (Rerun's writer thread goes
        on writing the file it opened, now under the recording's name)."""
        nonlocal swapped
        os.replace(target, out)
        if rrd_target != rrd_path:
            os.replace(rrd_target, rrd_path)
        swapped = True

    with sim, _SignalGuard(noted_interrupt) as guard:
        try:
            with guard.hold():  # a half-made file or stream is worse than a finished empty one
                out.parent.mkdir(parents=True, exist_ok=True)
                metadata = RunMetadata.of(sim.metadata(), source=source, resumes=resumes)
                meshes = sim.surface_meshes()
                if rerun != RerunMode.OFF:  # first: a stream that cannot be opened costs no recording
                    from tsim.record.rerun_log import RerunLogger, open_stream

                    if rrd_target != rrd_path:
                        _new_file(_temporary(rrd_target))
                    try:
                        sink = open_stream(rerun, name=scene.run.name, rrd_path=rrd_target)
                    except RuntimeError as e:  # Rerun's own error for a file it cannot write
                        if rerun != RerunMode.SAVE:
                            raise
                        raise OutputError(f"{rrd_path}: Rerun cannot write it: {e}") from None
                    logger = RerunLogger(sink, metadata=metadata, meshes=meshes)
                if target != out:
                    _temporary(target)
                writer = RunWriter(target, metadata=metadata, meshes=meshes, exclusive=target != out)
                if target != out:  # the new file is locked before it takes the recording's place
                    new_lock = _lock(target, create=False)
            bar = tqdm(total=total, unit="frame", disable=not progress, file=sys.stderr)
            outputs = [out] + ([rrd_path] if rrd_path is not None else [])
            if kept is not None:
                frames_kept, checkpoint_of, _ = kept
                with guard.hold():  # the kept frames go whole into the new file
                    for frame in frames_kept:
                        writer.write_frame(frame, checkpoint_of(frame))
                        if logger is not None:
                            logger.log_frame(frame)
                        last = frame
                        bar.update(1)
                    if writer.frames_written >= replaces:
                        swap()
            loop_start = time.perf_counter()
            for frame in sim.frames(max_frames=total):
                guard.check()
                _check_disk(outputs, writer.frames_written)
                due = every and frame.index > 0 and frame.index % every == 0
                t1 = time.perf_counter()
                checkpoint = sim.checkpoint() if due else None
                t2 = time.perf_counter()
                with guard.hold():  # a frame is written whole, to both, or not at all
                    writer.write_frame(frame, checkpoint)
                    t3 = time.perf_counter()
                    if logger is not None:
                        logger.log_frame(frame)
                    t4 = time.perf_counter()
                    spent["checkpoint"] += t2 - t1
                    spent["mcap"] += t3 - t2
                    spent["rerun"] += t4 - t3
                    spent["frames"] = t4 - loop_start
                    last = frame
                    if not swapped and writer.frames_written >= replaces:
                        swap()  # every frame the recording had is in the new file
                bar.set_postfix_str(frame.stats.progress(), refresh=False)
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
            if guard.fired is None:
                status, message = "error", f"{type(e).__name__}: {e}"
                raise
            # the signal's exception, turned into another by the code it interrupted
            signum = guard.fired
            status, message = "interrupted", f"interrupted by {signal.Signals(signum).name}"
        finally:
            guard._holding += 1  # finishing the files is never interrupted (held, acted on below)
            if bar is not None:
                bar.close()
            try:
                if writer is not None:
                    writer.close(status=status, message=message)
            finally:
                if logger is not None and rerun != RerunMode.SERVE:
                    logger.close()
                if not swapped and status == "complete" and writer is not None:
                    swap()  # the whole run (fewer frames only where a forced scene has fewer)
                elif not swapped:
                    # stopped before the new file had every frame the recording has: it stands
                    for f in {target, rrd_target} - {out, rrd_path, None}:
                        f.unlink(missing_ok=True)
                if new_lock is not None:
                    os.close(new_lock)
        impulse = sim.surface_impulse
    if logger is not None and rerun == RerunMode.SERVE:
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
    written = writer.frames_written if writer is not None else 0
    if not swapped:  # the recording as it was
        written = replaces
        if status != "interrupted":
            message += f" (before the resumed run had the recording's {replaces} frames: it is as it was)"
    return RecordResult(
        mcap_path=out,
        rrd_path=rrd_path if rrd_path is not None and rrd_path.exists() else None,
        frames=written,
        sim_time=last.time if last is not None else 0.0,
        wall_time=time.perf_counter() - t0,
        status=status,
        message=message,
        signal=signum,
        surface_names=sim.surface_names,
        surface_impulse=impulse,
        last_frame=last,
        phase_seconds={**sim.phase_seconds, **spent},
    )
