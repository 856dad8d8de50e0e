"""The commands of the `tsim` command line, one function each, run by tsim.cli's main with the
parsed arguments; they return the exit code. What they print is tsim/output.py's."""

import argparse
import sys
import time
import warnings
from collections.abc import Callable

from tsim import __version__
from tsim.output import (
    EXIT_BAD_INPUT,
    EXIT_BLOWUP,
    error,
    interrupted,
    print_analysis,
    print_impulses,
    record_ended,
)
from tsim.record.modes import RerunMode


def simulate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from tsim.sim.scene import SceneError, load_scene, with_overrides
    from tsim.sim.solver import Simulation, SimulationBlowup

    try:
        scene = with_overrides(load_scene(args.scene), duration=args.duration)
        sim = Simulation(scene, threads=args.threads)
    except SceneError as e:
        print(f"tsim: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    p = sim.params
    total = sim.n_frames if args.frames is None else min(sim.n_frames, args.frames)
    print(
        f"tsim {__version__}: {scene.run.name}: {sim.state.n} particles, h = {p.h:.4g} m, "
        f"dt = {sim.dt:.3g} s ({sim.steps_per_frame} steps/frame), c0 = {p.c0:.3g} m/s, "
        f"{total} frames",
        file=sys.stderr,
    )
    t0 = time.perf_counter()
    last = None
    try:
        with sim, tqdm(total=total, unit="frame", disable=args.quiet, file=sys.stderr) as bar:
            # the statistics alone: no fluid copy, colour field or contact records per frame
            for frame in sim.frames(max_frames=total, outputs=()):
                bar.set_postfix_str(frame.stats.progress(), refresh=False)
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
    print(
        f"{scene.run.name}: {total} frames, t = {last.time if last else 0:.4g} s, {steps} steps in "
        f"{wall:.1f} s wall, {last.stats.particles if last else 0} particles "
        f"({last.stats.lost if last else 0} lost"
        + (f", {last.stats.entered} entered)" if last and last.stats.entered else ")")
    )
    print_impulses(sim.surface_names, impulse)
    return 0


def record_command(args: argparse.Namespace, noted_interrupt: Callable[[], bool]) -> int:
    """tsim record SCENE.toml (or --resume RUN.mcap); `noted_interrupt` is the command line's own
    Ctrl-C note (tsim.cli.noted_ctrl_c), which the recorder's signal guard asks when it takes over."""
    from pathlib import Path

    from tsim.record.recorder import ResumeError, record
    from tsim.sim.scene import SceneError, load_scene, with_overrides

    if args.resume is not None:
        for flag, value in (("--duration", args.duration), ("--frames", args.frames), ("-o", args.output)):
            if value is not None:
                return error(f"{flag} does not go with --resume: the recorded run goes on as it was")
    elif args.scene is None:
        return error("expected SCENE.toml (or --resume RUN.mcap)")
    elif args.force:
        return error("--force goes with --resume")
    why = _rerun_unavailable(args.rerun)
    if why:
        return error(f"--rerun {args.rerun}: {why}")
    if args.resume is not None:
        return _resume(args, Path(args.resume), noted_interrupt)
    try:
        scene = with_overrides(load_scene(args.scene), duration=args.duration)
    except SceneError as e:
        return error(str(e))
    out = Path(args.output) if args.output else Path("runs") / f"{scene.run.name}.mcap"
    if out.exists() and out.is_dir():
        return error(f"-o {out}: is a directory, expected an .mcap file path")
    if not args.quiet:
        print(
            f"tsim {__version__}: recording {scene.run.name} to {out}"
            + (f" and {out.with_suffix('.rrd')}" if args.rerun == RerunMode.SAVE else "")
            + (f" (Rerun: {args.rerun})" if RerunMode(args.rerun).streams else ""),
            file=sys.stderr,
        )
    try:
        result = record(
            scene,
            out=out,
            rerun=args.rerun,
            frames=args.frames,
            threads=args.threads,
            progress=not args.quiet,
            overwrite=args.overwrite,
            noted_interrupt=noted_interrupt,
        )
    except (SceneError, ResumeError) as e:
        return error(str(e))
    except KeyboardInterrupt:  # before the recording started: nothing was written
        return interrupted()
    except RuntimeError as e:
        from tsim.record.rerun_log import ServeError

        if not isinstance(e, ServeError):
            raise
        return error(f"--rerun serve: {e}")
    except OSError as e:
        return error(f"cannot write {out}: {e}")
    return record_ended(result, scene.run.name)


def _resume(args: argparse.Namespace, mcap, noted_interrupt: Callable[[], bool]) -> int:
    """tsim record --resume RUN.mcap [SCENE.toml]."""
    from tsim.record.reader import RecordingError
    from tsim.record.recorder import ResumeError, resume
    from tsim.sim.scene import SceneError

    if not args.quiet:
        print(f"tsim {__version__}: resuming {mcap}", file=sys.stderr)
    try:
        result = resume(
            mcap,
            rerun=args.rerun,
            scene_file=args.scene,
            force=args.force,
            threads=args.threads,
            progress=not args.quiet,
            noted_interrupt=noted_interrupt,
        )
    except (SceneError, ResumeError, RecordingError) as e:
        return error(str(e))
    except KeyboardInterrupt:  # before the run went on: the recording is as it was
        return interrupted()
    except OSError as e:
        return error(f"cannot write {mcap}: {e}")
    if result is None:
        print(f"tsim: {mcap} is complete: nothing to resume", file=sys.stderr)
        return 0
    return record_ended(result, mcap.stem)


def _rerun_unavailable(mode: str) -> str | None:
    """Why Rerun cannot be used in `mode` here ('spawn': no display for its viewer; 'serve': one
    of its ports is taken), checked before anything runs; None when it can, and for 'save', 'off'."""
    if not RerunMode(mode).streams:
        return None  # rerun is not imported: a run with --rerun off never loads it
    from tsim.record import rerun_log

    check, unavailable = {
        RerunMode.SPAWN: (rerun_log.check_can_spawn, rerun_log.NoDisplayError),
        RerunMode.SERVE: (rerun_log.check_can_serve, rerun_log.ServeError),
    }[mode]
    try:
        check()
    except unavailable as e:
        return str(e)
    return None


def view(args: argparse.Namespace) -> int:
    from tsim.record.reader import RecordingWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning)  # printed from run.warnings instead
        return _view_run(args)


def _view_run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tqdm import tqdm

    from tsim.record.reader import RecordingError, RunReader, printable

    rrd = Path(args.save) if args.save else None
    if rrd is not None:
        why = _unwritable_file(rrd)
        if why:
            return error(f"--save {printable(rrd)}: {why}")
    try:
        run = RunReader(args.run, max_record_size=args.max_record_size, strict=args.strict)
    except RecordingError as e:
        return error(printable(e))
    for w in run.warnings:
        print(f"tsim: warning: {printable(run.path)}: {printable(w)}", file=sys.stderr)
    seen = len(run.warnings)
    with run:
        from tsim.record.rerun_log import RerunLogger, open_stream

        why = None if rrd is not None else _rerun_unavailable(RerunMode.SPAWN)
        if why:
            return error(why)
        try:
            meshes = run.meshes()
            if rrd is not None:
                rrd.parent.mkdir(parents=True, exist_ok=True)
        except RecordingError as e:
            return error(printable(e))
        except OSError as e:
            return error(f"--save {printable(rrd)}: {e.strerror or e}")
        sink = open_stream(
            RerunMode.SAVE if rrd is not None else RerunMode.SPAWN, name=run.run_name, rrd_path=rrd
        )
        logger = RerunLogger(sink, metadata=run.metadata, meshes=meshes)
        try:
            with tqdm(total=run.frame_count, unit="frame", disable=args.quiet, file=sys.stderr) as bar:
                for frame in run.frames():
                    logger.log_frame(frame)
                    bar.update(1)
            run.check_chunks()  # the chunks no frame needed (/scene): their CRC, once
        except KeyboardInterrupt:
            return interrupted()
        except RecordingError as e:
            return error(printable(e))
        finally:
            logger.close()
            for w in run.warnings[seen:]:
                print(f"tsim: warning: {printable(run.path)}: {printable(w)}", file=sys.stderr)
    if rrd is not None:
        print(f"{printable(run.path)}: {run.frame_count} frames -> {printable(rrd)}")
    return 0


def _unwritable_file(path) -> str | None:
    """Why a file cannot be written at `path` (without writing it), or None."""
    if path.is_dir():
        return "is a directory, expected a file path"
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                return f"{parent} is a file, not a folder"
            return None
    return None


def query(args: argparse.Namespace, ctrl_c_seen: Callable[[], bool]) -> int:
    """tsim query; `ctrl_c_seen`: whether the command line has noted a Ctrl-C (tsim.cli.ctrl_c_seen)."""
    from pathlib import Path

    from tsim.analyze.query import run_cli

    fmt = "csv" if args.csv else "json" if args.json else "text"
    return run_cli(
        args.run,
        args.sql,
        fmt,
        rebuild=args.rebuild,
        cache_dir=Path(args.cache_dir) if args.cache_dir else None,
        timeout=args.timeout,
        max_record_size=args.max_record_size,
        strict=args.strict,
        interrupted=ctrl_c_seen,
    )


def compare(args: argparse.Namespace) -> int:
    from tsim.analyze.compare import run_cli

    return run_cli(
        args.a,
        args.b,
        args.output,
        max_record_size=args.max_record_size,
        strict=args.strict,
        hazard_cell=args.hazard_cell,
    )


def analyze_command(args: argparse.Namespace) -> int:
    from tsim.analyze.pipeline import AnalysisError, analyze
    from tsim.analyze.summary import parse_frames
    from tsim.record.reader import RecordingError, RecordingWarning, printable

    try:
        frames = parse_frames(args.frame_range)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RecordingWarning)  # printed from result.warnings instead
            result = analyze(
                args.run,
                out_dir=args.output,
                frames=frames,
                render=not args.no_render,
                progress=not args.quiet,
                figure_frame=args.figure_frame,
                max_record_size=args.max_record_size,
                strict=args.strict,
                hazard_cell=args.hazard_cell,
                surface=args.surface,
            )
    except (RecordingError, AnalysisError) as e:
        return error(printable(e))
    except KeyboardInterrupt:
        return interrupted()
    except OSError as e:
        return error(f"cannot write the analysis: {e}")
    print_analysis(result, args.run)
    return 0


def sweep(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tsim.sim.scene import SceneError
    from tsim.sweep import SweepError, load_sweep, report, run_sweep

    if args.report is not None:
        out = Path(args.report)
        try:
            png = report(out, args.figure, args.parameter, args.surface)
        except SweepError as e:
            return error(str(e))
        print(png)
        return 0
    if args.sweep is None:
        return error("expected SWEEP.toml (or --report DIR)")
    if args.threads_per_run < 1 or (args.workers is not None and args.workers < 1):
        return error("--workers and --threads-per-run: expected integers >= 1")
    if args.scheduler is not None and args.workers is not None:
        return error("--workers sizes the local cluster: it does not go with --scheduler")
    if args.max_cases is not None and args.max_cases < 1:
        return error(f"--max-cases {args.max_cases}: expected an integer >= 1")
    try:
        sweep = load_sweep(args.sweep, **({"max_cases": args.max_cases} if args.max_cases else {}))
    except (SweepError, SceneError) as e:
        return error(str(e))
    out = Path(args.output) if args.output else Path("runs") / Path(args.sweep).stem
    if not args.quiet:
        where = args.scheduler or f"a local cluster ({args.workers or 'cores / T'} workers)"
        print(
            f"tsim {__version__}: sweep {args.sweep}: {len(sweep.cases)} cases on {where} -> {out}",
            file=sys.stderr,
        )
    try:
        table, results = run_sweep(
            sweep,
            out,
            scheduler=args.scheduler,
            workers=args.workers,
            threads_per_run=args.threads_per_run,
            progress=not args.quiet,
        )
    except SweepError as e:
        return error(str(e))
    except KeyboardInterrupt as e:
        table = getattr(e, "table", None)  # tsim.sweep.SweepInterrupted: the table was written
        where = f"their table in {table}" if table is not None else f"no table written to {out}"
        print(f"tsim: interrupted: the finished cases are kept, {where}", file=sys.stderr)
        return 130
    except OSError as e:
        return error(f"cannot reach the scheduler or write {out}: {e}")
    bad = {n: r for n, r in results.items() if r["status"] != "complete"}
    for c in sweep.cases:
        r = results.get(c.name, {})
        how = r.get("status", "not run") + ("" if r.get("ran", True) else " (recorded before: not run again)")
        print(f"{c.name}: {how}" + (f" ({r['message']})" if r.get("message") else ""))
    print(
        f"{len(sweep.cases) - len(bad)} of {len(sweep.cases)} cases done -> "
        f"{out}/sweep.parquet, {out}/sweep.csv"
    )
    return 1 if bad else 0
