"""`tsim sweep`: a study of many runs of one scene, each a Dask task, on a local or a real cluster.

A sweep file names a base scene and what varies, as a grid (every combination) or as a list of
cases; a key is a scene key by its dotted name (`fluid.spacing`, `water[0].velocity`), a
structure or body by its name (`structure.seawall.max`):

    base = "coast_seawall.toml"
    [grid]
    "structure.seawall.max" = [[0.9, 1.0, 0.05], [0.9, 1.0, 0.10]]
    [run]
    analyze = false

Each case is written as DIR/<case>.toml (the base with its values, fully resolved) and one task
records DIR/<case>.mcap (and, with analyze, DIR/<case>/ as `tsim analyze` writes it). A case whose
recording is complete for the same scene (its sha256) is not run again. The results are one row
per case and surface in DIR/sweep.parquet and DIR/sweep.csv. A sweep writes only its own files
(check_layout): a case file a user wrote, or a recording of another scene, is refused before
anything runs.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import os
import re
import stat
import time
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from tsim.sim.scene import SceneError, parse_scene, scene_to_dict, to_toml

# the columns of sweep.parquet / sweep.csv besides the parameters (one column each, JSON text)
RESULT_COLUMNS = (
    ("run", "VARCHAR"),  # the case's name: its recording is DIR/<run>.mcap
    ("status", "VARCHAR"),  # complete | blowup | interrupted | disk_full | failed
    ("message", "VARCHAR"),
    ("ran", "BOOLEAN"),  # recorded by this sweep (false: complete already, for the same scene)
    ("wall_time", "DOUBLE"),  # s, the case's recording (its last frame's wall clock)
    ("frames", "INTEGER"),
    ("surface", "VARCHAR"),
    ("total_impulse", "DOUBLE"),  # |sum J| over the run, N s
    ("sum_abs_impulse", "DOUBLE"),  # sum |J| over the records, N s
    ("peak_force", "DOUBLE"),  # largest frame-mean |F|, N (analyze.summary)
    # the force history's largest |F| (the water's and the bodies' contacts), N: a peak of a few
    # steps, which the frame mean smooths away (NaN for a recording without a force history)
    ("peak_force_history", "DOUBLE"),
    ("first_contact", "DOUBLE"),  # s, NaN if never hit
)
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\[\d+\])?$")
# A sweep file and its base scene are TOML written by hand, a few kB; 1 MiB holds a [[case]] list
# of thousands of cases and keeps a file of gigabytes (or /dev/zero) from being read into memory.
MAX_TOML_BYTES = 1 << 20
# Each case is a recording of minutes to hours, so a thousand is already a large study; past it
# the grid is refused before it is expanded (each case a validated scene in memory: a 10^6-case
# grid took 865 MB and minutes just to parse) unless --max-cases raises the limit.
MAX_CASES = 1000
# A case `c` owns DIR/c.toml, DIR/c.mcap, DIR/c/ (its analysis) and DIR/c.duckdb (its query
# cache); the sweep owns DIR/sweep.parquet, sweep.csv, sweep.duckdb and the reports' .png. So no
# case is named `sweep`, and no name ends in a suffix of these: the folder of a case `a.mcap`
# would be case `a`'s recording, that of `sweep.parquet` the sweep's table.
RESERVED_NAMES = ("sweep",)
RESERVED_SUFFIXES = (".toml", ".mcap", ".duckdb", ".mac", ".parquet", ".csv", ".png", ".rrd", ".json", ".tmp")
# the first line of every case file tsim writes: a DIR/<case>.toml without it is a user's file,
# and is never overwritten
CASE_MARK = "# tsim sweep case: written by `tsim sweep` from its sweep file, rewritten when that changes"


class SweepError(Exception):
    """A sweep file that cannot be run: the message names the file, the key and what was expected."""


@dataclasses.dataclass(frozen=True)
class Case:
    name: str
    params: dict[str, Any]  # dotted key -> value
    tables: dict[str, Any]  # the case's scene tables (resolved)


@dataclasses.dataclass(frozen=True)
class Sweep:
    path: Path
    base: Path
    cases: tuple[Case, ...]
    analyze: bool
    keys: tuple[str, ...]  # the parameters, in the file's order


def _set(tables: dict, key: str, value: Any, where: str) -> None:
    """tables[key] = value for a dotted key: `fluid.spacing`, `water[0].velocity`,
    `structure.<name>.max` (a structure or body by its name)."""
    parts = key.split(".")
    if len(parts) < 2 or not all(_KEY.match(p) for p in parts):
        raise SweepError(
            f"{where}: {key!r} is not a scene key (expected e.g. fluid.spacing, water[0].velocity)"
        )
    node: Any = tables
    if parts[0] in ("structure", "body"):  # a solid by its name, then its own keys
        rows = tables.setdefault(parts[0], [])
        found = [r for r in rows if r.get("name") == parts[1]]
        if len(parts) == 2:  # the solid itself: false takes it away
            if value is not False or not found:
                names = [r.get("name") for r in rows]
                raise SweepError(
                    f"{where}: {key!r} = {value!r}: expected false, to take away a {parts[0]} of the base "
                    f"scene (it has {names})"
                )
            rows.remove(found[0])
            return
        if not found:  # a new one, from the keys that follow (a box: min and max)
            rows.append({"name": parts[1]})
            found = rows[-1:]
        node, parts = found[0], parts[2:]
    for part in parts[:-1]:
        m = re.match(r"^(\w+)\[(\d+)\]$", part)
        if m:
            rows = node.get(m.group(1))
            k = int(m.group(2))
            if not isinstance(rows, list) or k >= len(rows):
                raise SweepError(f"{where}: {key!r}: the base scene has no {part}")
            node = rows[k]
        else:
            if not isinstance(node.get(part), dict):
                node[part] = {}
            node = node[part]
    node[parts[-1]] = value


def _read_toml(path: Path, what: str) -> dict:
    """The tables of the TOML file `path` (`what` names it in errors): a regular file of at most
    MAX_TOML_BYTES, UTF-8, checked before it is read (a FIFO would block, a device never ends)."""
    try:
        # O_NONBLOCK: opening a FIFO without a writer returns at once (and is then refused)
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as e:
        raise SweepError(f"{path}: cannot read the {what}: {e.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise SweepError(f"{path}: the {what} is not a regular file (a folder, a FIFO or a device)")
        if st.st_size > MAX_TOML_BYTES:
            raise SweepError(
                f"{path}: the {what} is {st.st_size} bytes: expected a TOML file of at most "
                f"{MAX_TOML_BYTES} bytes"
            )
        data = os.read(fd, MAX_TOML_BYTES + 1)  # a file that grew meanwhile is still bounded
    except OSError as e:
        raise SweepError(f"{path}: cannot read the {what}: {e.strerror}") from None
    finally:
        os.close(fd)
    if len(data) > MAX_TOML_BYTES:
        raise SweepError(f"{path}: the {what} is over {MAX_TOML_BYTES} bytes: expected a TOML file")
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise SweepError(f"{path}: the {what} is not UTF-8 text ({e.reason} at byte {e.start})") from None
    except tomllib.TOMLDecodeError as e:
        raise SweepError(f"{path}: TOML syntax error in the {what}: {e}") from None


def load_sweep(path: str | Path, *, max_cases: int = MAX_CASES) -> Sweep:
    """The cases of a sweep file, each scene validated (SweepError or SceneError naming what);
    more than `max_cases` cases are refused, counted before any is made."""
    path = Path(path)
    doc = _read_toml(path, "sweep file")
    unknown = set(doc) - {"base", "grid", "case", "run"}
    if unknown:
        raise SweepError(f"{path}: unknown key(s) {sorted(unknown)}: expected base, [grid], [[case]], [run]")
    if not isinstance(doc.get("base"), str):
        raise SweepError(f"{path}: base: expected the base scene file (a string)")
    base = (path.parent / doc["base"]).resolve()
    try:
        base_scene = parse_scene(_read_toml(base, "base scene"), source=base)
    except SweepError as e:
        raise SweepError(f"{path}: base = {doc['base']!r}: {e}") from None
    base_tables = scene_to_dict(base_scene)  # mesh paths resolved: a case's file can live anywhere
    run = doc.get("run", {})
    if not isinstance(run, dict) or set(run) - {"analyze"} or not isinstance(run.get("analyze", False), bool):
        raise SweepError(f"{path}: [run]: expected only analyze = true | false")
    grid, listed = doc.get("grid"), doc.get("case")
    if (grid is None) == (listed is None):
        raise SweepError(f"{path}: expected one of [grid] (every combination) or [[case]] (a list)")
    raw: list[tuple[str | None, dict]] = []
    if grid is not None:
        if (
            not isinstance(grid, dict)
            or not grid
            or not all(isinstance(v, list) and v for v in grid.values())
        ):
            raise SweepError(
                f'{path}: [grid]: expected each key to list its values, e.g. "fluid.spacing" = [0.02, 0.03]'
            )
        keys = tuple(grid)
        n = math.prod(len(v) for v in grid.values())
        if n > max_cases:
            axes = " x ".join(f"{len(v)} ({k})" for k, v in grid.items())
            raise SweepError(
                f"{path}: [grid]: {axes} = {n} cases: expected at most {max_cases} "
                "(raise the limit with --max-cases N)"
            )
        raw = [(None, dict(zip(keys, combo, strict=True))) for combo in itertools.product(*grid.values())]
    else:
        if not isinstance(listed, list) or not all(isinstance(c, dict) for c in listed):
            raise SweepError(f"{path}: [[case]]: expected a list of tables")
        if len(listed) > max_cases:
            raise SweepError(
                f"{path}: [[case]]: {len(listed)} cases: expected at most {max_cases} "
                "(raise the limit with --max-cases N)"
            )
        keys = tuple(dict.fromkeys(k for c in listed for k in c if k != "name"))
        raw = [(c.get("name"), {k: v for k, v in c.items() if k != "name"}) for c in listed]
    cases, seen = [], set()
    for i, (name, params) in enumerate(raw):
        name = name if name is not None else f"case{i:03d}"
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name) or name.startswith("."):
            raise SweepError(f"{path}: case {i}: name {name!r}: expected [A-Za-z0-9_.-]+")
        if name.lower() in seen:  # a.mcap and A.mcap are one file where case is not told apart
            raise SweepError(f"{path}: case name {name!r} repeats (letter case aside)")
        if name.lower() in RESERVED_NAMES or name.lower().endswith(RESERVED_SUFFIXES):
            raise SweepError(
                f"{path}: case {i}: name {name!r}: its files would be the sweep's own or another "
                f"case's: expected a name other than {', '.join(RESERVED_NAMES)} that does not end "
                f"in {', '.join(RESERVED_SUFFIXES)}"
            )
        seen.add(name.lower())
        tables = copy.deepcopy(base_tables)
        for key, value in params.items():
            _set(tables, key, value, f"{path}: case {name}")
        tables["run"]["name"] = name
        try:
            scene = parse_scene(tables, source=path)
        except SceneError as e:
            raise SweepError(f"{path}: case {name} ({params}): {e}") from None
        cases.append(Case(name=name, params=params, tables=scene_to_dict(scene)))
    return Sweep(path=path, base=base, cases=tuple(cases), analyze=bool(run.get("analyze", False)), keys=keys)


def case_text(case: Case) -> str:
    """The text of DIR/<case>.toml: CASE_MARK, then the case's scene."""
    return f"{CASE_MARK}\n{to_toml(case.tables)}"


def check_layout(sweep: Sweep, out: Path) -> None:
    """SweepError naming the case and the file unless every case's files in `out` are absent or
    this sweep's own: DIR/<case>.toml a case file (CASE_MARK), DIR/<case>.mcap a recording of
    that file. Nothing is written: a refused sweep leaves every file as it was."""
    import warnings

    from tsim.record.reader import RecordingError, RecordingWarning, RunReader, printable

    protected = {sweep.path.resolve(), sweep.base}
    for c in sweep.cases:
        toml, mcap = out / f"{c.name}.toml", out / f"{c.name}.mcap"
        where = f"{sweep.path}: case {c.name!r}"
        if toml.exists() or toml.is_symlink():
            if toml.is_symlink() or not toml.is_file() or toml.resolve() in protected:
                raise SweepError(f"{where}: {toml} is not a case file of tsim sweep's (left alone)")
            with open(toml, "rb") as f:
                head = f.read(len(CASE_MARK.encode()))
            if head != CASE_MARK.encode():
                raise SweepError(
                    f"{where}: {toml} exists and was not written by tsim sweep (left alone): "
                    "rename the case, or choose another output folder (-o)"
                )
        # the digests of the case's scene files: the one about to be written, and the one there
        ours = {hashlib.sha256(case_text(c).encode()).hexdigest()}
        if toml.is_file():
            h = hashlib.sha256()
            with open(toml, "rb") as f:  # in blocks: a case file grown large is not read whole
                while block := f.read(1 << 20):
                    h.update(block)
            ours.add(h.hexdigest())
        if mcap.exists() or mcap.is_symlink():
            if mcap.is_symlink() or not mcap.is_file():
                raise SweepError(f"{where}: {mcap} is not a regular file (left alone)")
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RecordingWarning)
                    with RunReader(mcap) as r:
                        scene_file = r.metadata.scene_file
                        digest = (r.metadata.source or {}).get("scene_sha256")
            except (RecordingError, OSError, ValueError, KeyError, TypeError, AttributeError):
                raise SweepError(
                    f"{where}: {mcap} exists and is not a readable tsim recording (left alone)"
                ) from None
            # the case's own recording, of its case file (an earlier version of it, or the same
            # bytes in a folder moved since) is replaced or kept; one of any other scene is
            # someone's result and is never touched
            same_file = isinstance(scene_file, str) and os.path.abspath(scene_file) == os.path.abspath(toml)
            if not same_file and digest not in ours:
                raise SweepError(
                    f"{where}: {mcap} is a recording of another scene ({printable(scene_file)}), not "
                    f"of the case file {toml} (left alone): rename the case, or choose another -o"
                )


def write_cases(sweep: Sweep, out: Path) -> dict[str, Path]:
    """DIR/<case>.toml for every case (check_layout first); their paths by case name."""
    check_layout(sweep, out)
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    for c in sweep.cases:
        f = out / f"{c.name}.toml"
        text = case_text(c)
        if not f.is_file() or f.read_text() != text:  # unchanged: its hash, and so the skip, stays
            f.write_text(text)
        files[c.name] = f
    return files


def run_case(scene_file: str, mcap: str, analyze: bool, threads: int) -> dict:
    """One case, in a worker: record it (unless its recording is complete for this scene), analyse
    it if asked; its figures. Never raises for a run that ends badly: that is its status."""
    from tsim.record.recorder import record, scene_digest, unfinished
    from tsim.sim.scene import load_scene

    scene = load_scene(scene_file)
    out = Path(mcap)
    status, message = "complete", ""
    done = out.is_file() and unfinished(out) is None and _recorded_digest(out) == scene_digest(scene)
    if not done:
        result = record(scene, out=out, rerun="off", threads=threads, progress=False, overwrite=True)
        status, message = result.status, result.message
    if analyze and status == "complete":
        from tsim.analyze.pipeline import analyze as analyse

        summary = out.with_suffix("") / "summary.json"
        if not (done and summary.is_file() and summary.stat().st_mtime >= out.stat().st_mtime):
            analyse(out, out_dir=out.with_suffix(""), render=False)
    return {"status": status, "message": message, "ran": not done, **_figures(out)}


def _recorded_digest(mcap: Path) -> str | None:
    from tsim.record.reader import RecordingError, RunReader

    try:
        with RunReader(mcap) as r:
            return (r.metadata.source or {}).get("scene_sha256")
    except (RecordingError, OSError):
        return None


def _figures(mcap: Path) -> dict:
    """frames and per-surface figures of a recording (analyze.summary), {} if it has no frame."""
    import warnings

    from tsim.analyze.summary import summarize
    from tsim.record.reader import RecordingError, RunReader

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with RunReader(mcap) as r:
                s = summarize(r)
                wall = r.frame(-1).stats.wall_time if r.frame_count else 0.0
    except (RecordingError, OSError, ValueError):
        return {"frames": 0, "wall_time": 0.0, "surfaces": {}}
    return {"frames": s["frames"], "wall_time": wall, "surfaces": s["surfaces"]}


def rows(
    sweep: Sweep, results: Mapping[str, dict], folder: Path | None = None, since: float = 0.0
) -> list[dict]:
    """One row per case and surface (a case without any surface figure: one row, surface None).
    A case without a result (the sweep was stopped) is what `folder` holds of it (_on_disk)."""
    out = []
    for c in sweep.cases:
        r = results.get(c.name)
        if r is None:
            r = (
                _on_disk(c, folder, since)
                if folder is not None
                else _failed("not run (the sweep was stopped)")
            )
        params = {k: json.dumps(c.params.get(k)) for k in sweep.keys}
        base = {
            "run": c.name,
            **params,
            "status": r["status"],
            "message": r.get("message", ""),
            "ran": bool(r.get("ran", False)),
            "wall_time": float(r.get("wall_time", 0.0)),
            "frames": int(r.get("frames", 0)),
        }
        surfaces = r.get("surfaces") or {None: {}}
        for name, f in surfaces.items():
            out.append(
                {
                    **base,
                    "surface": name,
                    "total_impulse": _num(f.get("impulse_magnitude")),
                    "sum_abs_impulse": _num(f.get("sum_abs_impulse")),
                    "peak_force": _num(f.get("peak_force")),
                    "peak_force_history": _num((f.get("force_history") or {}).get("peak_force")),
                    "first_contact": _num(f.get("first_contact_time")),
                }
            )
    return out


def _on_disk(case: Case, folder: Path, since: float) -> dict:
    """The result of a case whose task never reported (the sweep was stopped): its recording in
    `folder` as it is, complete or not, if it is of the case's scene; else not run. `ran`: the
    recording was written after `since` (time.time()), by this sweep."""
    import warnings

    from tsim.record.reader import RecordingError, RecordingWarning, RunReader

    mcap = folder / f"{case.name}.mcap"
    stopped = "the sweep was stopped before the case reported"
    if not mcap.is_file():
        return _failed(f"not run ({stopped})")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RecordingWarning)
            with RunReader(mcap) as r:
                digest = (r.metadata.source or {}).get("scene_sha256")
                result = r.result
    except (RecordingError, OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        return _failed(f"not run ({stopped}; {mcap} is unreadable: {e})")
    if digest != hashlib.sha256(case_text(case).encode()).hexdigest():
        return _failed(f"not run ({stopped}; {mcap} is of an earlier version of the case)")
    status = result.get("status", "failed") if result is not None else "interrupted"
    how = "complete" if status == "complete" else f"{status}, every frame it finished kept"
    return {
        "status": status,
        "message": f"{stopped}: its recording is {how}",
        "ran": mcap.stat().st_mtime >= since,
        **_figures(mcap),
    }


def _failed(message: str) -> dict:
    return {
        "status": "failed",
        "message": message,
        "ran": False,
        "wall_time": 0.0,
        "frames": 0,
        "surfaces": {},
    }


def _num(x) -> float:
    return float("nan") if x is None else float(x)


def write_table(sweep: Sweep, table: list[dict], out: Path) -> tuple[Path, Path]:
    """DIR/sweep.parquet and DIR/sweep.csv (through DuckDB), each written under a temporary name
    and moved into place (a reader never sees half a table). SweepError naming the file when
    it cannot be written."""
    import duckdb

    cols = [RESULT_COLUMNS[0], *((k, "VARCHAR") for k in sweep.keys), *RESULT_COLUMNS[1:]]
    pq, csv = out / "sweep.parquet", out / "sweep.csv"
    con = duckdb.connect()
    try:
        con.execute(f"CREATE TABLE sweep ({', '.join(f'{_q(n)} {t}' for n, t in cols)})")
        if table:
            con.executemany(
                f"INSERT INTO sweep VALUES ({', '.join('?' * len(cols))})",
                [tuple(r[n] for n, _ in cols) for r in table],
            )
        for path, options in ((pq, "(FORMAT parquet)"), (csv, "(HEADER, DELIMITER ',')")):
            tmp = path.with_name(f".{path.name}.tmp")
            try:
                # the path is a bound parameter: a folder's name is never SQL
                con.execute(f"COPY sweep TO ? {options}", [str(tmp)])
                os.replace(tmp, path)
            except (OSError, duckdb.Error) as e:
                raise SweepError(f"{path}: cannot write the sweep's table: {e}") from None
            finally:
                tmp.unlink(missing_ok=True)
    finally:
        con.close()
    return pq, csv


def _q(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


def worker_env(threads: int) -> dict[str, str]:
    """The environment of a worker process: numba's and OpenMP's threads fixed before numba loads
    (two runs' spinning thread pools on one core slow each other many times over)."""
    t = str(threads)
    return {"NUMBA_NUM_THREADS": t, "OMP_NUM_THREADS": t, "OMP_WAIT_POLICY": "PASSIVE"}


# s between two looks at which cases run (a question to the scheduler) while none finishes
PROGRESS_POLL = 0.5
PROGRESS_NAMES = 3  # the running cases named on the progress line, the rest counted


def running_cases(
    client, keys: Mapping[str, str], finished: Mapping[str, Any] | None = None
) -> list[str] | None:
    """The names of the cases (`keys`: task key -> case) a worker is executing now, sorted, less
    those `finished` (a heartbeat may still list a task that just ended); None when the scheduler
    will not say (a cluster that refuses to run a function on its scheduler)."""

    def executing(dask_scheduler) -> list[str]:
        # on the scheduler: the keys of the tasks its workers say they execute (each worker's
        # heartbeat lists them, about every second), not those queued behind them. A nested
        # function travels by value (cloudpickle): a scheduler without tsim installed runs it
        return [str(ts.key) for ws in dask_scheduler.workers.values() for ts in ws.executing]

    try:
        keys_now = client.run_on_scheduler(executing)
    except Exception:  # noqa: BLE001 - the progress line does without: the sweep goes on
        return None
    return sorted({keys[k] for k in keys_now if k in keys and keys[k] not in (finished or {})})


def progress_text(done: int, failed: int, running: list[str] | None) -> str:
    """The sweep's progress line after the bar: the cases done (failed ones among them) and the
    cases running, the first PROGRESS_NAMES of them by name."""
    text = f"done {done}, failed {failed}"
    if running is None:
        return text
    names = ", ".join(running[:PROGRESS_NAMES])
    more = f" +{len(running) - PROGRESS_NAMES}" if len(running) > PROGRESS_NAMES else ""
    return f"{text}, running {len(running)}" + (f": {names}{more}" if running else "")


def run_sweep(
    sweep: Sweep,
    out: Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    threads_per_run: int = 1,
    progress: bool = True,
) -> tuple[list[dict], dict[str, dict]]:
    """Every case as a task on a LocalCluster (workers x threads_per_run <= the cores) or on the
    cluster at `scheduler`; the table rows and each case's result. A case whose task fails (its
    worker died twice, say) is marked failed with the reason; Ctrl-C cancels what is left and
    keeps what finished and says what is on disk of the rest (SweepInterrupted is raised once
    the table is written, Ctrl-C held while it is)."""
    from distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm

    cores = os.cpu_count() or 1
    n = workers or max(1, cores // threads_per_run)
    if scheduler is None and n * threads_per_run > cores:
        raise SweepError(
            f"--workers {n} x --threads-per-run {threads_per_run} = {n * threads_per_run} threads on "
            f"{cores} cores: numba's thread pools would fight over them; expected at most {cores}"
        )
    files = write_cases(sweep, out)
    since = time.time() - 1.0  # a file system's mtime may lag the clock by its granularity
    cluster = client = None
    futures: dict = {}
    results: dict[str, dict] = {}
    interrupted = False
    try:
        if scheduler is None:
            cluster = LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",  # a free port: another cluster on this machine keeps 8787
                env=worker_env(threads_per_run),
            )
        client = Client(cluster if cluster is not None else scheduler)
        futures = {
            client.submit(
                run_case,
                str(files[c.name]),
                str(out / f"{c.name}.mcap"),
                sweep.analyze,
                threads_per_run,
                key=f"tsim-case-{c.name}-{time.time_ns()}",
                retries=1,
                pure=False,
            ): c.name
            for c in sweep.cases
        }
        bar = tqdm(total=len(futures), unit="case", disable=not progress)
        keys = {fut.key: name for fut, name in futures.items()}
        failed, running = 0, []
        try:
            pending = as_completed(futures)
            while not pending.is_empty():
                batch = pending.next_batch(block=False)
                for fut in batch:
                    name = futures[fut]
                    try:
                        results[name] = fut.result()
                    except Exception as e:  # noqa: BLE001 - a worker's death, a bug: the case failed
                        results[name] = _failed(f"{type(e).__name__}: {e}")
                    failed += results[name]["status"] != "complete"
                now = running_cases(client, keys, results) if progress else running
                if batch or now != running:
                    running = now
                    bar.set_postfix_str(progress_text(len(results), failed, running), refresh=not batch)
                    bar.update(len(batch))
                if not pending.has_ready():
                    time.sleep(PROGRESS_POLL)
        finally:
            bar.close()
    except KeyboardInterrupt:
        interrupted = True
        try:
            for fut in futures:  # what is left: the scheduler (a real cluster's) drops it
                fut.cancel()
        except KeyboardInterrupt:
            pass
    finally:
        # a Ctrl-C while the cluster closes (after the last case, say) must not skip the table
        for part in (client, cluster):
            try:
                if part is not None:
                    part.close()
            except KeyboardInterrupt:
                interrupted = True
    # the table is written whatever happens meanwhile: a Ctrl-C is held until it is
    with _SigintHeld() as held:
        table = rows(sweep, results, out, since)
        write_table(sweep, table, out)
    if interrupted or held.seen:
        raise SweepInterrupted(out / "sweep.parquet")
    return table, results


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped the sweep; its table, as far as it went, is `table`."""

    def __init__(self, table: Path) -> None:
        super().__init__(str(table))
        self.table = table


class _SigintHeld:
    """SIGINT blocked in the block (the main thread only); `seen`: one came meanwhile (it is
    then taken, not raised)."""

    def __enter__(self) -> _SigintHeld:
        import signal
        import threading

        self.seen = False
        self._old = None
        if threading.current_thread() is threading.main_thread():
            self._old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        return self

    def __exit__(self, *exc) -> None:
        import signal

        if self._old is None:
            return
        if signal.SIGINT in signal.sigpending():
            signal.sigwait({signal.SIGINT})  # taken while still blocked: never raised
            self.seen = True
        signal.pthread_sigmask(signal.SIG_SETMASK, self._old)


def report(out: Path, figure: str, parameter: str | None = None, surfaces: list[str] | None = None) -> Path:
    """DIR/<figure>_vs_<parameter>.png: `figure` (a column of sweep.parquet) against `parameter`
    (a swept key, None: the first; of a vector value, the component that varies), a line per
    surface. SweepError naming the file, the run and the value for a table that is not one tsim
    wrote (unreadable, too many rows: tsim.analyze.query.MAX_SWEEP_ROWS, values that are not
    numbers) or a plot that cannot be written."""
    import duckdb
    import matplotlib

    from tsim.analyze.query import MAX_SWEEP_ROWS, QueryError, check_sweep_table
    from tsim.record.reader import printable

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    pq = out / "sweep.parquet"
    if not pq.exists():
        raise SweepError(f"{out}: no sweep.parquet (run the sweep first)")
    con = duckdb.connect(config={"python_enable_replacements": False})
    try:
        check_sweep_table(con, pq)  # its rows counted from its metadata, before any is read
        names = [d[0] for d in con.execute("SELECT * FROM read_parquet(?) LIMIT 0", [str(pq)]).description]
        fixed = {n for n, _ in RESULT_COLUMNS}
        missing = [n for n in ("run", "surface", "status") if n not in names]
        if missing:
            raise SweepError(f"{pq}: no column {', '.join(missing)}: expected a table of tsim sweep's")
        params = [n for n in names if n not in fixed]
        if parameter is None and params:
            parameter = params[0]
        if parameter not in params:
            raise SweepError(f"--parameter {parameter!r}: expected one of {params}")
        figures = (
            "total_impulse",
            "sum_abs_impulse",
            "peak_force",
            "peak_force_history",
            "first_contact",
            "wall_time",
        )
        if figure not in figures:
            raise SweepError(f"--figure {figure!r}: expected one of {', '.join(figures)}")
        if figure not in names:
            raise SweepError(f"{pq}: no column {figure}: expected a table of tsim sweep's")
        got = con.execute(
            f"SELECT surface, {_q(parameter)}, {_q(figure)}, run FROM read_parquet(?) "
            f"WHERE status = 'complete' LIMIT {MAX_SWEEP_ROWS}",
            [str(pq)],
        ).fetchall()
    except QueryError as e:
        raise SweepError(str(e)) from None
    except duckdb.Error as e:
        raise SweepError(f"{pq}: cannot read it: {e}") from None
    finally:
        con.close()
    arr = []
    for surface, v, y, run in got:
        where = f"{pq}: run {printable(run)}"
        if not isinstance(surface, str | None) or (y is not None and not isinstance(y, int | float)):
            raise SweepError(
                f"{where}: surface {printable(surface)}, {figure} {printable(y)}: "
                "expected a name and a number"
            )
        try:
            a = None if v is None else np.atleast_1d(np.asarray(json.loads(v), dtype=float))
        except (ValueError, TypeError):  # not JSON (a JSONDecodeError is a ValueError), not numbers
            raise SweepError(
                f"{where}: {parameter} = {printable(v)}: expected a number or a list of numbers, as JSON"
            ) from None
        if a is not None and a.ndim != 1:
            raise SweepError(f"{where}: {parameter} = {printable(v)}: expected a number or a list of numbers")
        arr.append(a)
    got = [(s, v, float("nan") if y is None else float(y), run) for s, v, y, run in got]
    sized = [a for a in arr if a is not None]
    comp = 0
    vector = bool(sized) and sized[0].size > 1
    if vector and all(a.shape == sized[0].shape for a in sized):
        comp = int(np.argmax(np.ptp(np.stack(sized), axis=0)))  # the component that varies
    comp_of = [None if a is None else a[min(comp, a.size - 1)] for a in arr]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    without = False
    for s in sorted({r[0] for r in got if r[0] is not None}):
        if surfaces and s not in surfaces:
            continue
        pts = sorted((x, r[2]) for x, r in zip(comp_of, got, strict=True) if r[0] == s and x is not None)
        (line,) = ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=printable(s))
        # a case without the parameter (no seawall, say): a dotted level in the surface's colour
        for x, r in zip(comp_of, got, strict=True):
            if r[0] == s and x is None:
                ax.axhline(r[2], color=line.get_color(), linestyle=":", linewidth=1.0)
                without = True
    ax.set_xlabel(parameter + (f"[{comp}]" if vector else ""))
    ax.set_ylabel(figure)
    if without:
        ax.set_title(f"dotted: the cases without {parameter}", fontsize=8)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    png = out / f"{figure}_vs_{re.sub(r'[^A-Za-z0-9_.-]', '_', parameter)}.png"
    fig.tight_layout()
    try:
        fig.savefig(png, dpi=120)
    except OSError as e:
        raise SweepError(f"{png}: cannot write the plot: {e.strerror or e}") from None
    finally:
        plt.close(fig)
    return png
