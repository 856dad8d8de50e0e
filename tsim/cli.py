"""The `tsim` command line."""

import _signal  # the C module, loaded with the interpreter: signal.py's enums take ms to build
import sys

# The one Ctrl-C policy of the command, from its first line (the package root imports nothing):
# during start-up a Ctrl-C is noted, not raised (_StartupSigint); after it, it raises
# KeyboardInterrupt and is noted too (_interrupt_and_note), for a recording's guard to act on
# (noted_ctrl_c) if a library dropped the exception. Only the `tsim` command (the console script,
# `python -m tsim`) installs it: importing tsim.cli from Python changes nothing.
_CTRL_C = getattr(_signal.getsignal(_signal.SIGINT), "tsim_ctrl_c", None)  # tsim/__main__.py's
if _CTRL_C is not None:
    pass  # `python -m tsim` has noted Ctrl-C since its first statement, into this table
elif sys.argv and (
    sys.argv[0].rsplit("/", 1)[-1] == "tsim"
    or sys.argv[0] == "-m"
    or sys.argv[0].endswith("tsim/__main__.py")
):

    def _noted(_signum, _frame) -> None:
        _CTRL_C["hit"] = True

    _CTRL_C = {"hit": False, "old": None}
    try:
        _CTRL_C["old"] = _signal.signal(_signal.SIGINT, _noted)
    except ValueError:  # not the main thread
        pass
else:
    _CTRL_C = {"hit": False, "old": None}

import signal  # noqa: E402 - after the start-up handler, on purpose
import threading  # noqa: E402


class _StartupSigint:
    """Ctrl-C during start-up (the imports: trimesh's optional imports catch BaseException and
    would swallow a KeyboardInterrupt raised inside them) is noted, not raised, and acted on
    (exit 130) once the command's modules are loaded. Installed at import of this module, so that
    it covers tsim's own imports too; a signal before Python runs this line gets Python's default."""

    def __init__(self) -> None:
        self.hit = False
        self.active = False
        self.old = signal.default_int_handler

    def install(self) -> None:
        if not self.active and threading.current_thread() is threading.main_thread():
            self.old = signal.signal(signal.SIGINT, self._handler)
            self.active = True
            if self.old is signal.SIG_IGN:  # started with SIGINT ignored (nohup, `&`): keep it so
                signal.signal(signal.SIGINT, signal.SIG_IGN)

    def _handler(self, _signum, _frame) -> None:
        self.hit = True

    def release(self) -> bool:
        """Back to KeyboardInterrupt on SIGINT; True when Ctrl-C came during start-up."""
        if self.active:
            signal.signal(signal.SIGINT, self.old if self.old is not None else signal.SIG_DFL)
            self.active = False
        return self.hit


_STARTUP = _StartupSigint()


def _take_over_early_handler() -> None:
    """The first lines of this module noted Ctrl-C: carry on from there."""
    early = _CTRL_C
    if isinstance(early["old"], int):  # _signal's raw 0 / 1: SIG_DFL / SIG_IGN
        early["old"] = signal.Handlers(early["old"])
    if early["old"] is not None and not _STARTUP.active:
        _STARTUP.install()
        _STARTUP.old = early["old"]
        if early["old"] is signal.SIG_IGN:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        _STARTUP.hit = _STARTUP.hit or early["hit"]
        early["old"] = None


_take_over_early_handler()

import argparse  # noqa: E402 - after the start-up handler, on purpose
import functools  # noqa: E402
import os  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from typing import Literal  # noqa: E402

from tsim import __version__, commands  # noqa: E402

# the exit codes are tsim.cli's API too (tests and scripts import them from here)
from tsim.output import EXIT_BAD_INPUT, EXIT_BLOWUP, error, interrupted  # noqa: E402, F401
from tsim.record.modes import RERUN_MODES, RerunMode  # noqa: E402


class _ParagraphFormatter(argparse.HelpFormatter):
    """Wraps the description paragraph by paragraph (blank lines kept), unlike the default."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        return "\n\n".join(
            super(_ParagraphFormatter, self)._fill_text(p, width, indent) for p in text.split("\n\n")
        )


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """warnings.showwarning for tsim's own warnings about its inputs (a SceneWarning: a raster
    taken as metres): `tsim: warning: ...` on stderr, without Python's file and line; any other
    as Python shows it."""
    from tsim.sim.scene import SceneWarning

    if issubclass(category, SceneWarning):
        print(f"tsim: warning: {message}", file=sys.stderr)
    else:
        _PYTHON_SHOWWARNING(message, category, filename, lineno, file, line)


_PYTHON_SHOWWARNING = warnings.showwarning


def _interrupt_and_note(_signum, _frame) -> None:
    """Ctrl-C after start-up: KeyboardInterrupt, as Python's own handler raises it, and noted in
    _CTRL_C["hit"] too. Some libraries run Python inside C callbacks, where an
    exception is printed and dropped (llvmlite's object cache, while numba loads the kernels
    before a recording's signal guard is in place: measured, a Ctrl-C 1.65 s into `tsim record`
    was lost and the run went on to its end); the note outlives it: the recorder's guard acts on
    it when it takes over (noted_ctrl_c), and main exits 130 when the command returns."""
    _CTRL_C["hit"] = True
    sys.unraisablehook = _unraisable_after_ctrl_c
    raise KeyboardInterrupt


def _unraisable_after_ctrl_c(info) -> None:
    """sys.unraisablehook once Ctrl-C was pressed: the exceptions of finalizers are dropped, not
    printed. They are the interrupt's own (raised inside a __del__) or its wake: an object whose
    disposal the KeyboardInterrupt cut short fails again in its __del__ (llvmlite's ObjectRef:
    "no attribute '_as_parameter_'", measured 1.5 s into `tsim record` while numba compiled)."""


def _size(text: str) -> int:
    from tsim.record.container import parse_size

    try:
        return parse_size(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a size in bytes, e.g. 512M, 2G") from None


def _add_read_options(p: argparse.ArgumentParser) -> None:
    """The options shared by the commands that read recordings (untrusted input)."""
    p.add_argument(
        "--max-record-size",
        type=_size,
        metavar="SIZE",
        help="refuse any record of the recording (declared, compressed or uncompressed) "
        "larger than SIZE, e.g. 512M or 2G (default: an eighth of this machine's memory, "
        "at most 1G): a forged file cannot make tsim allocate more",
    )
    p.add_argument(
        "--strict",
        action="store_true",
        help="stop at a corrupt chunk (CRC mismatch) instead of leaving its frame out with a warning",
    )


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """The options shared by the commands that run a scene."""
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="simulated seconds to run instead of the scene's run.duration",
    )
    p.add_argument(
        "--frames", type=int, metavar="N", help="stop after N output frames (frame 0 is the initial state)"
    )
    p.add_argument("--threads", type=int, metavar="N", help="numba threads (default: all cores)")


def _command(
    sub, name: str, func, *, reads: Literal["scene", "run"] | None, help: str, description: str
) -> argparse.ArgumentParser:
    """The subcommand `name`, run by func(args); its first argument is what it `reads`: a scene
    file (`scene`), a recording (`run`) or, with None, what the caller adds."""
    p = sub.add_parser(name, help=help, description=description, formatter_class=_ParagraphFormatter)
    p.set_defaults(func=func)
    if reads == "scene":
        p.add_argument("scene", metavar="SCENE.toml", help="the scene file (TOML, SI units, z up)")
    elif reads == "run":
        p.add_argument("run", metavar="RUN.mcap", help="a recording written by `tsim record`")
    return p


def _add_output(p: argparse.ArgumentParser, metavar: str, help: str) -> None:
    """-o / --output: where the command writes (default None: the command's own choice)."""
    p.add_argument("-o", "--output", metavar=metavar, help=help)


def _add_hazard_cell(p: argparse.ArgumentParser, default: str = "the run's LP grid cell") -> None:
    p.add_argument(
        "--hazard-cell",
        type=float,
        metavar="METRES",
        help=f"the hazard maps' cell size, m (default: {default}); cells from the domain's min corner",
    )


def _add_quiet(p: argparse.ArgumentParser, help: str = "no progress bar") -> None:
    p.add_argument("-q", "--quiet", action="store_true", help=help)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tsim",
        description="Simulate a tsunami striking an urban coastline (SPH with geometric constraints "
        "coupled to Bullet) and report where, when and how hard the water hits.",
    )
    parser.add_argument("--version", action="version", version=f"tsim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = _command(
        sub,
        "simulate",
        commands.simulate,
        reads="scene",
        help="run a scene and print the impulse each surface took",
        description="Run SCENE.toml to the end (or --duration / --frames) with a progress bar and "
        "print the total impulse on every surface. Exit codes: 0 done, 2 bad scene, 3 numerical "
        "blow-up.",
    )
    _add_run_options(p)
    _add_quiet(p)

    p = _command(
        sub,
        "record",
        functools.partial(commands.record_command, noted_interrupt=noted_ctrl_c),
        reads=None,
        help="run a scene and record every frame to MCAP (and Rerun)",
        description="Run SCENE.toml (to the end, or --duration / --frames) and record every output "
        "frame to an MCAP file, the source of truth: fluid particles, contact impulses, rigid "
        "contacts, colour field, body and wavemaker poses and run statistics, and between the "
        "frames the gauges' samples and every surface's force history at their own times (Foxglove "
        "schemas, log times in simulated nanoseconds), with the scene, its meshes and the run's "
        "parameters. The same frames go to Rerun unless --rerun off.\n\n"
        "Nothing is lost: Ctrl-C (SIGINT) or SIGTERM stops the run and finishes the files with "
        "every completed frame; after a numerical blow-up the frames before it are kept; after "
        "SIGKILL every finished frame is still readable.\n\n"
        "A killed or stopped run goes on with --resume RUN.mcap, from its last checkpoint (every "
        "run.checkpoint_every frames), as if it had never stopped; the scene file and the files it "
        "reads (meshes, a DEM, paddle records, inflow series) must be the ones recorded (checked by "
        "their sha256; --force goes on with changed ones, and says so in the recording). An "
        "unfinished recording is never overwritten without --overwrite. A recording has one writer "
        "at a time: a second tsim record or --resume of a file another tsim process is writing is "
        "refused (exit 2).\n\n"
        "Exit codes: 0 done, 2 bad scene or output path, a forged checkpoint or a recording being "
        "written, 3 numerical blow-up, 130 SIGINT, "
        "143 SIGTERM (128 + the signal).",
    )
    p.add_argument(
        "scene",
        metavar="SCENE.toml",
        nargs="?",
        help="the scene file (TOML, SI units, z up); with --resume, the recorded one by default",
    )
    _add_output(p, "OUT.mcap", "the MCAP file to write (default: runs/<run.name>.mcap; folders are created)")
    _add_run_options(p)
    p.add_argument(
        "--resume",
        metavar="RUN.mcap",
        help="go on with the unfinished recording RUN.mcap from its last checkpoint, appending to it",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="with --resume: go on even though the scene file changed since the recording",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="start again over an unfinished recording at OUT.mcap"
    )
    p.add_argument(
        "--rerun",
        choices=RERUN_MODES,
        default=RerunMode.SAVE.value,
        help="also log to Rerun: 'save' (default) writes OUT.rrd beside the .mcap; "
        "'spawn' opens the Rerun viewer; 'serve' serves the run live with a web viewer on "
        "127.0.0.1 and prints its URL; 'off' writes the MCAP file only",
    )
    _add_quiet(p, "no progress bar (frames, simulated time, wall time, ETA) and no banner")

    p = _command(
        sub,
        "view",
        commands.view,
        reads="run",
        help="show a recorded run (MCAP) in Rerun",
        description="Rebuild the Rerun recording of RUN.mcap (written by `tsim record`) from the "
        "MCAP file alone and open it in the Rerun viewer, or save it as an .rrd file. A file whose "
        "writer was killed is read up to its last complete frame. Exit codes: 0 done, 2 not a "
        "tsim recording.",
    )
    p.add_argument(
        "--save",
        metavar="OUT.rrd",
        help="write the Rerun recording to OUT.rrd instead of spawning the viewer",
    )
    _add_quiet(p)
    _add_read_options(p)

    p = _command(
        sub,
        "analyze",
        commands.analyze_command,
        reads="run",
        help="analyse a recorded run (MCAP): VTK, impulse heatmap, overview picture, histogram, force "
        "history, gauges, hazard maps, runup, summary, report.html",
        description="Read RUN.mcap (written by `tsim record`) frame by frame, in bounded memory, "
        "and write to DIR (default runs/<run name>/): vtk/ with every frame's particles, contacts, "
        "colour field and free surface (a .pvd time series each, for ParaView) and heatmap.vtp "
        "(the cumulative impulse on every face of the terrain, the structures, the bodies at "
        "their last pose and the walls, in tiles); heatmap.png; overview.png (the free surface and "
        "one frame's impulse records beside the histogram: see --figure-frame); histogram.png and "
        "histogram.csv (impulse records by |J|, per surface); summary.json; contacts.parquet (the "
        "impulse log)."
        "\n\nThe force history at impact resolution (every time step, or [run] force_rate): "
        "forces.csv, a row per sample and surface (the fluid's force and moment, and the dynamic "
        "bodies' contact force: debris impact), and forces/<surface>.png per structure and body; "
        "the gauges' samples in gauges.csv, gauges/level.png and gauges/pressure.png; per surface "
        "the history's peak force, with and without the contact force, in summary.json; per "
        "structure and body also the peaks of the history low-passed as a load cell's signal "
        "(zero-phase Butterworth at sqrt(g / B) Hz, B its smallest horizontal size), drawn in its "
        "plot; per gauge its peaks in summary.json's `gauges`, a pressure gauge's raw and low-passed "
        "at the kernel's resolution, v_max / (2 h) Hz (an impact's water-hammer spike is the "
        "artificial sound speed's), both drawn in gauges/pressure.png."
        "\n\nHazard maps on a horizontal raster (--hazard-cell): per cell the bed, the max flow "
        "depth (the water's volume per unit area), the max depth-averaged speed and momentum flux "
        "h u^2, the arrival time (hazard.vti, hazard.csv, hazard_depth.png, hazard_speed.png, "
        "hazard_momentum_flux.png, hazard_arrival.png), and per structure the flow at its seaward "
        "face with the FEMA P-646 drag estimate beside the run's peak horizontal water force "
        "(hazard_structures.csv); with a terrain, the runup above still water ([terrain] "
        "still_water, else inferred or guessed from the [[water]] at rest, and said so) per frame "
        "(runup.csv); the inundated area, the runup and the rest in summary.json's `hazard`. "
        "With [run] model_scale = N, summary.json's `prototype` holds the headline figures "
        "scaled to the 1:N model's prototype (Froude)."
        "\n\nAll of it on one page: report.html, self-contained (the pictures embedded, the "
        "VTK series, Parquet and CSV files linked beside it, the command that opens the run in "
        "Rerun), for a browser, offline."
        "\n\nA file whose writer was killed is analysed up to its last complete frame, with a "
        "warning. Exit codes: 0 done, 2 not a tsim recording, no frame to analyse, or a bad "
        "--hazard-cell.",
    )
    _add_output(p, "DIR", "the folder to write (default: runs/<run name>/; created)")
    p.add_argument(
        "--frames",
        dest="frame_range",
        metavar="A:B",
        help="analyse frames A (included) to B (excluded), numbered from 0 as python "
        "slices (either side optional, negative from the end, A:B:S every S-th)",
    )
    p.add_argument(
        "--figure-frame",
        type=int,
        metavar="N",
        help="the frame overview.png shows (default: the one with the largest impulse on "
        "the terrain, structures and bodies)",
    )
    p.add_argument("--no-render", action="store_true", help="do not render heatmap.png and overview.png")
    p.add_argument(
        "--surface",
        choices=("vtk", "skimage"),
        default="vtk",
        help="the free surface's extractor: VTK's flying edges (the default: the faster, "
        "benchmarks/surface.py) or scikit-image's marching cubes (the same triangles; needs "
        'scikit-image: pip install "tsim[skimage]")',
    )
    _add_hazard_cell(p)
    _add_quiet(p)
    _add_read_options(p)

    p = _command(
        sub,
        "query",
        functools.partial(commands.query, ctrl_c_seen=ctrl_c_seen),
        reads="run",
        help="answer an SQL question about a recorded run (DuckDB, read-only)",
        description="Run one DuckDB SQL query over RUN.mcap and print the result. Tables:\n\n"
        "contacts: one row per impulse record: frame, t (s), x y z (m), nx ny nz (unit normal), "
        "jx jy jz (impulse on the surface, N s), j (|J|), surface_id, surface (its name), face "
        "(of the surface's mesh; walls: 0 x-, 1 x+, 2 y-, 3 y+, 4 floor), count (particle "
        "contacts merged into the record).\n\n"
        "rigid_contacts: one row per contact point of a dynamic body per time step (Bullet's): "
        "frame, t (the step's end, s), body (the body's name), other (what it touched: a structure, "
        "the terrain, the walls or another body), x y z (contact point, m), nx ny nz (unit normal "
        "from other to body), jx jy jz (impulse on body from other, N s; other took -J), j (|J|).\n\n"
        "forces: the force history at impact resolution, one row per sample and surface: frame, t "
        "(the sample's end, s), duration (s; the forces are means over it), surface, kind, fx fy fz "
        "(the fluid's force, N), f (|F|), mx my mz (its moment about the surface's reference point, "
        "N m), contact_fx contact_fy contact_fz (the bodies' contact force on it: debris impact, N), "
        "contact_f.\n\n"
        "gauges: one row per gauge sample: frame, t, gauge (its name), kind (level or point), level "
        "and depth (m; level gauges), pressure (Pa; point gauges), ux uy uz (m/s), speed, "
        "momentum_flux (depth speed^2, m^3/s^2; level gauges), wet; NULL where a gauge does not "
        "read the value.\n\n"
        "frames: frame, t, steps, dt, particles, lost, kinetic_energy, max_speed, wall_time.\n\n"
        "surfaces: id, name, kind.\n\n"
        'Debris impacts by body pair: tsim query run.mcap "SELECT body, other, min(t), max(j) FROM '
        "rigid_contacts r JOIN surfaces s ON s.name = r.other WHERE s.kind = 'structure' GROUP BY "
        'body, other"\n\n'
        "RUN.mcap may be a `tsim sweep` folder: then every table has a `run` column (the case's "
        "name) over all its runs, and the table `sweep` is its sweep.parquet.\n\n"
        'Example: tsim query run.mcap "SELECT surface, min(t) FROM contacts GROUP BY surface"\n\n'
        "The first query of a recording decodes it into a cache file, RUN.duckdb beside it (or "
        "under ~/.cache/tsim/query where that folder cannot be written): that takes longer (about "
        "a second per million contacts); later queries answer from the cache, which is not trusted "
        "unless it proves it was built here from this recording's content (a digest of the "
        "recording, signed with a key kept in the user's cache folder): a cache that came with "
        "the recording, or whose recording changed, is rebuilt.\n\n"
        "Queries are read-only: the cache is opened read-only, with no file, network or "
        "extension access, and the settings locked.\n\n"
        "Exit codes: 0 done, 2 bad SQL, a forbidden operation or an unreadable recording.",
    )
    p.add_argument("sql", metavar="SQL", help="the query (DuckDB SQL), quoted")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--csv", action="store_true", help="CSV on stdout (every row)")
    fmt.add_argument("--json", action="store_true", help="a JSON array of objects on stdout (every row)")
    p.add_argument("--rebuild", action="store_true", help="rebuild the cache even if it is up to date")
    p.add_argument("--cache-dir", metavar="DIR", help="keep the cache in DIR instead of beside the recording")
    p.add_argument(
        "--timeout",
        type=float,
        metavar="S",
        help="stop the query after S seconds (exit 2); Ctrl-C stops it at any time (130)",
    )
    _add_read_options(p)

    p = _command(
        sub,
        "compare",
        commands.compare,
        reads=None,
        help="compare two runs' impulse per surface, side-by-side heatmaps, terrain difference, hazard "
        "maps, report.html",
        description="Compare run A with run B (e.g. without and with a seawall): per surface the "
        "total impulse |sum J|, sum |J|, the peak frame-mean force and the first contact, side by "
        "side with the reduction (A - B) / A in percent; a surface only one run has shows '-' for "
        "the other. Writes report.html (all of it on one self-contained page), compare.json, "
        "compare.csv, heatmaps.png (both runs' impulse heatmaps side "
        "by side on one colour scale) and heatmaps_structures.png (the same, the camera on the "
        "structures), and, when both runs have the same "
        "'terrain' mesh, difference.vtp (per-face |sum J| of A, B and B - A) and difference.png "
        "(B - A, blue where B took less). When both runs share the domain, their hazard maps on "
        "one raster (hazard_compare.vti with A's, B's and B - A; hazard_depth.png and "
        "hazard_momentum_flux.png), per structure the depth and h u^2 at its seaward face in "
        "each, and each run's runup. Builds each run's query cache if needed (see tsim query). "
        "Exit codes: 0 done, 2 an unreadable recording or output folder, or a bad --hazard-cell.",
    )
    p.add_argument("a", metavar="A.mcap", help="the reference run")
    p.add_argument("b", metavar="B.mcap", help="the run compared with it")
    _add_output(p, "DIR", "folder for the output files (default: the current folder; created)")
    _add_hazard_cell(p, "the coarser of the two runs' LP grid cells")
    _add_read_options(p)

    p = _command(
        sub,
        "sweep",
        commands.sweep,
        reads=None,
        help="run a study of many cases of a scene on Dask (a local cluster, or a real one)",
        description="Run every case of SWEEP.toml (a base scene and the keys that vary, as a [grid] "
        "or a list of [[case]]) as one Dask task each: DIR/<case>.toml (the case's scene) and "
        "DIR/<case>.mcap (and DIR/<case>/ with [run] analyze = true). Without --scheduler, on a "
        "LocalCluster of worker processes, workers x threads per run at most the cores, numba's and "
        "OpenMP's threads fixed in each before numba loads; with it, on that cluster. A case whose "
        "recording is complete for the same scene (sha256) is not run again; one that blows up or "
        "whose worker dies (twice) is marked failed and the others go on; Ctrl-C stops with every "
        "finished case kept. Results: DIR/sweep.parquet and DIR/sweep.csv, a row per case and "
        "surface. --report DIR plots a figure against a parameter. Exit codes: 0 every case done, "
        "1 some case failed, 2 a bad sweep file, 130 SIGINT.",
    )
    p.add_argument("sweep", metavar="SWEEP.toml", nargs="?", help="the sweep file")
    _add_output(p, "DIR", "folder for the cases and results (default: runs/<sweep file name>/)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a Dask scheduler, e.g. tcp://HOST:8786")
    p.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: cores / T)")
    p.add_argument(
        "--threads-per-run", type=int, default=1, metavar="T", help="numba threads of each run (default 1)"
    )
    p.add_argument(
        "--max-cases",
        type=int,
        metavar="N",
        help="refuse a sweep of more than N cases, counted before they are made (default 1000)",
    )
    p.add_argument("--report", metavar="DIR", help="plot a sweep's results instead of running one")
    p.add_argument("--figure", default="total_impulse", help="with --report: the column to plot")
    p.add_argument("--parameter", help="with --report: the swept key on the x axis (default: the first)")
    p.add_argument("--surface", action="append", help="with --report: only these surfaces (repeatable)")
    _add_quiet(p)
    return parser


# what each command imports, loaded during start-up while Ctrl-C is only noted (see _StartupSigint)
_PRELOAD = {
    "simulate": ("tqdm", "tsim.sim.scene", "tsim.sim.solver"),
    "record": ("tqdm", "tsim.sim.scene", "tsim.record.recorder"),
    "view": ("tqdm", "trimesh", "tsim.record.reader"),
    "analyze": ("tqdm", "trimesh", "tsim.analyze.pipeline"),
    "query": ("tsim.analyze.query",),
    "compare": ("trimesh", "tsim.analyze.compare", "tsim.analyze.heatmap"),
}


def _preload(args: argparse.Namespace) -> None:
    import importlib

    names = list(_PRELOAD.get(args.command, ()))
    if args.command == "view" or getattr(args, "rerun", RerunMode.OFF) != RerunMode.OFF:
        names.append("tsim.record.rerun_log")  # never with --rerun off: recording without rerun
    for n in names:
        importlib.import_module(n)


def _check_args(args: argparse.Namespace) -> str | None:
    """Why the options are wrong, or None."""
    if getattr(args, "duration", None) is not None and not 0 < args.duration < float("inf"):
        return f"--duration {args.duration}: expected a number of seconds > 0"
    if getattr(args, "frames", None) is not None and args.frames < 1:
        return f"--frames {args.frames}: expected an integer >= 1"
    if getattr(args, "threads", None) is not None:
        import numba

        most = int(numba.config.NUMBA_NUM_THREADS)
        if not 1 <= args.threads <= most:
            return (
                f"--threads {args.threads}: expected an integer in 1..{most} (the threads numba "
                "may use here: the cores, or NUMBA_NUM_THREADS)"
            )
    t = getattr(args, "timeout", None)
    if t is not None and not 0 < t < float("inf"):
        return f"--timeout {t}: expected a number of seconds > 0"
    c = getattr(args, "hazard_cell", None)
    if c is not None and not 0 < c < float("inf"):
        return f"--hazard-cell {c}: expected a finite cell size in metres > 0"
    return None


def ctrl_c_seen() -> bool:
    """Whether a Ctrl-C was noted since the last noted_ctrl_c() (the note stays): tsim query asks,
    to tell a DuckDB call stopped by Ctrl-C from one that failed."""
    return _CTRL_C["hit"]


def noted_ctrl_c() -> bool:
    """Whether a Ctrl-C was noted since the last call (and forget it): the recorder's signal guard
    asks when it takes over, so that a Ctrl-C whose KeyboardInterrupt a library dropped stops the run."""
    hit, _CTRL_C["hit"] = _CTRL_C["hit"], False
    return hit


def main(argv: Sequence[str] | None = None) -> int:
    _take_over_early_handler()
    _STARTUP.install()
    warnings.showwarning = _show_warning
    try:
        args = build_parser().parse_args(argv)
        _preload(args)
    except KeyboardInterrupt:
        _STARTUP.hit = True
    finally:
        hit_at_start = _STARTUP.release() or _CTRL_C["hit"]
        _CTRL_C["hit"] = False
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, _interrupt_and_note)
    try:
        if hit_at_start:
            return interrupted()
        why = _check_args(args)
        if why:
            return error(why)
        rc = args.func(args)
        # a Ctrl-C that a library dropped and nothing acted on since: the command was interrupted
        return interrupted() if _CTRL_C["hit"] else rc
    except KeyboardInterrupt:  # wherever it lands: no traceback, the shell's code for SIGINT
        return interrupted()
    except BrokenPipeError:
        # the reader of our output went away (`tsim query ... | head`): stop quietly, as Unix
        # tools do, and keep Python from complaining while it flushes stdout at exit
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 128 + 13  # SIGPIPE
    except Exception as e:
        from tsim.record.reader import RecordingError, printable

        if isinstance(e, RecordingError):  # a bad recording wherever it is found: exit 2
            return error(printable(e))
        raise
    finally:  # main called from Python (a test, a notebook): leave SIGINT as Python's own
        if signal.getsignal(signal.SIGINT) is _interrupt_and_note:
            signal.signal(signal.SIGINT, signal.default_int_handler)
        if sys.unraisablehook is _unraisable_after_ctrl_c:
            sys.unraisablehook = sys.__unraisablehook__


if __name__ == "__main__":
    sys.exit(main())
