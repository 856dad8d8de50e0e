"""tsim query: read-only DuckDB SQL over a recording's contacts, rigid contacts, force history, gauges,
frames and surfaces, via a cache file."""

import contextlib
import csv
import dataclasses
import datetime
import decimal
import hashlib
import hmac
import json
import math
import os
import re
import secrets
import signal
import sys
import tempfile
import threading
import time
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import duckdb
import numpy as np

from tsim import __version__
from tsim.analyze.contacts_table import CONTACTS_SCHEMA, ContactRows
from tsim.analyze.histories import (
    FORCES_SCHEMA,
    GAUGES_SCHEMA,
    RIGID_CONTACTS_SCHEMA,
    TableRows,
    force_columns,
    gauge_columns,
    rigid_columns,
    rigid_contact_log,
    surface_lookups,
)
from tsim.analyze.summary import SurfaceImpulse, SurfaceTotals, frame_interval
from tsim.record import topics as T
from tsim.record.packing import STATS_FIELDS, to_ns
from tsim.record.reader import RecordingError, RecordingWarning, RunReader, printable
from tsim.sim.state import ContactLog, GaugeKind, RigidContactLog, SurfaceKind

# bump when the tables' layout changes: older caches are rebuilt (4: gauges, forces, rigid_contacts;
# 5: frames.entered; 6: the frames' energy budget)
CACHE_VERSION = 6
CACHE_SUFFIX = ".duckdb"
BATCH_ROWS = 1 << 20  # contacts appended to DuckDB per batch while building

# the frames table: /stats's fields (tsim.record.packing.STATS_FIELDS), the frame index first
FRAMES_SCHEMA = tuple((f.name, f.sql_type) for f in sorted(STATS_FIELDS, key=lambda f: f.name != "frame"))
SURFACES_SCHEMA = (("id", "INTEGER"), ("name", "VARCHAR"), ("kind", "VARCHAR"))
# every table of a run's cache, in the order built (a sweep's cache has each with a `run` column);
# gauges, forces, rigid_contacts: analyze/histories.py
RUN_TABLES = (
    ("contacts", CONTACTS_SCHEMA),
    ("frames", FRAMES_SCHEMA),
    ("surfaces", SURFACES_SCHEMA),
    ("rigid_contacts", RIGID_CONTACTS_SCHEMA),
    ("forces", FORCES_SCHEMA),
    ("gauges", GAUGES_SCHEMA),
)
# not in the main schema: key/value, what the cache was built from; and every surface's
# analyze.summary.SurfaceTotals over the run (for tsim compare), one row each in surface order
_INFO = "tsim_cache.info"
TOTALS = "tsim_cache.surface_totals"
TOTALS_SCHEMA = (
    ("surface", "VARCHAR"),
    *((f.name, "BIGINT" if f.type is int else "DOUBLE") for f in dataclasses.fields(SurfaceTotals)),
)

# The query connection: the cache opened read-only, no file system, network or extensions, no
# spilling to a temp directory, no Python variables as tables, and all of it locked.
READ_ONLY_CONFIG = {
    "access_mode": "READ_ONLY",
    "enable_external_access": False,
    "autoinstall_known_extensions": False,
    "autoload_known_extensions": False,
    "allow_community_extensions": False,
    "allow_persistent_secrets": False,
    "python_enable_replacements": False,
    "temp_directory": "",
    "lock_configuration": True,  # last: nothing above can be SET back by a query
}


class QueryError(Exception):
    """A query that cannot run (bad SQL, a forbidden operation, an unreadable recording)."""


class QueryTimeout(QueryError):
    """The query ran past its --timeout and was stopped."""


def _interruptible(con: duckdb.DuckDBPyConnection, fn, deadline: float | None):
    """fn() run in a worker thread while this (main) thread waits in short joins, so that Ctrl-C
    (KeyboardInterrupt) and the deadline (time.monotonic()) reach it: either calls
    con.interrupt(), DuckDB stops the query, and KeyboardInterrupt or QueryTimeout is raised."""
    box: dict[str, Any] = {}

    def work() -> None:
        try:
            box["value"] = fn()
        except BaseException as e:  # noqa: BLE001 - handed to the waiting thread
            box["error"] = e

    t = threading.Thread(target=work, name="tsim-query", daemon=True)
    try:
        t.start()  # inside the try: a Ctrl-C just after it must still stop the thread
        while t.is_alive():
            wait = 0.05 if deadline is None else max(0.0, min(0.05, deadline - time.monotonic()))
            t.join(wait)
            if deadline is not None and t.is_alive() and time.monotonic() >= deadline:
                _stop(con, t)
                raise QueryTimeout("the query ran past its time limit (--timeout) and was stopped")
    except BaseException:  # Ctrl-C, or anything else: DuckDB must not go on in the thread
        _stop(con, t)
        raise
    if "error" in box:
        e = box["error"]
        if isinstance(e, duckdb.Error):
            raise QueryError(_message(e)) from None
        raise e
    return box.get("value")


def _stop(con: duckdb.DuckDBPyConnection, t: threading.Thread) -> None:
    """Interrupt the query running on `con` (a cursor of its own) in thread `t`, and wait for
    it: the interpreter must not exit while DuckDB still runs in that thread (at exit Python
    unwinds a daemon thread that still holds DuckDB's frames, and DuckDB aborts the process). A
    second Ctrl-C meanwhile waits until the thread is gone (SIGINT and SIGTERM are blocked)."""
    held = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        while t.is_alive():
            try:
                con.interrupt()
            except duckdb.Error:
                pass  # between two calls of the worker: try again
            t.join(0.1)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _one_statement(con: duckdb.DuckDBPyConnection, sql: str) -> None:
    """QueryError unless `sql` is exactly one statement (DuckDB would answer only the last)."""
    try:
        n = len(con.extract_statements(sql))
    except duckdb.Error as e:
        raise QueryError(_message(e)) from None
    if n > 1:
        raise QueryError(
            f"the query has {n} statements; tsim query answers one at a time "
            "(only the last one's result would be shown): run them one by one"
        )


@dataclass(frozen=True)
class BuildStats:
    """What building a cache took."""

    path: Path
    contacts: int
    frames: int
    seconds: float

    @property
    def rows_per_second(self) -> float:
        return self.contacts / self.seconds if self.seconds > 0 else math.inf


@dataclass
class QueryResult:
    columns: list[str]
    types: list[str]
    rows: list[tuple]


# ---------------------------------------------------------------------------- the cache
# A cache is trusted only if it proves it was built by this user's tsim from this recording's
# content: it stores the recording's content digest (RunReader.content_digest: summary, chunk
# headers with their CRCs, metadata, attachments) and an HMAC of it under a secret key kept in the
# user's cache folder (cache.key, mode 0600). A cache that came with the recording (a tar from
# elsewhere) carries another key's MAC, or none, and is rebuilt; so is one whose recording
# changed. The digest alone would not do: whoever forges a cache can compute the digest too.
# Nor would that MAC alone: it says what the cache was built from, not what it holds now, and
# whoever can write the recording's folder could edit the tables in place (UPDATE contacts SET
# j = j * 100) under the same record. So a cache is also sealed: an HMAC of the file's bytes,
# under the same key, written beside it (<cache>.mac) once the file is complete and checked
# before every use; a cache edited since is rebuilt. Hashing costs ~0.3 s per 100 MB of cache.
KEY_NAME = "cache.key"
SEAL_SUFFIX = ".mac"


def _cache_key() -> bytes | None:
    """This user's secret cache key (made on first use), or None if it cannot be kept."""
    path = default_cache_dir().parent / KEY_NAME
    for _ in range(2):
        try:
            with open(path, "rb") as f:
                key = f.read(64)
            if len(key) >= 32:
                return key
            return None
        except FileNotFoundError:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            except FileExistsError:
                continue
            except OSError:
                return None
            with os.fdopen(fd, "wb") as f:
                f.write(secrets.token_bytes(32))
        except OSError:
            return None
    return None


def _mac(key: bytes, digest: str) -> str:
    return hmac.new(key, f"tsim-cache:{CACHE_VERSION}:{digest}".encode(), hashlib.sha256).hexdigest()


def _file_mac(key: bytes, path: Path) -> str:
    """The seal of a cache file: an HMAC of its bytes (read in blocks)."""
    h = hmac.new(key, f"tsim-cache-file:{CACHE_VERSION}:".encode(), hashlib.sha256)
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
    return h.hexdigest()


def seal_path(cache: Path) -> Path:
    """Where the seal of the cache file `cache` is kept: <cache>.mac beside it."""
    return cache.with_name(cache.name + SEAL_SUFFIX)


def _sealed(cache: Path) -> bool:
    """Whether `cache` holds exactly the bytes this user's tsim sealed (see KEY_NAME)."""
    key = _cache_key()
    if key is None:
        return False
    try:
        with open(seal_path(cache), "rb") as f:
            seal = f.read(65).decode("ascii", "replace").strip()
        return hmac.compare_digest(seal, _file_mac(key, cache))
    except OSError:
        return False


def _source_key(run: RunReader) -> dict[str, str]:
    """What a cache must hold to be trusted for `run` (the mac is empty without a key)."""
    digest = run.content_digest()
    key = _cache_key()
    return {
        "cache_version": str(CACHE_VERSION),
        "digest": digest,
        "mac": _mac(key, digest) if key is not None else "",
    }


def _trusted(info: dict[str, str] | None, key: dict[str, str]) -> bool:
    return (
        info is not None
        and bool(key["mac"])
        and info.get("cache_version") == key["cache_version"]
        and info.get("digest") == key["digest"]
        and hmac.compare_digest(info.get("mac", ""), key["mac"])
    )


def default_cache_dir() -> Path:
    """Where caches go when the recording's own folder is not writable."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "tsim" / "query"


def _cache_info(path: Path) -> dict[str, str] | None:
    """The key/value record of a tsim cache file, or None when `path` is not one (or unreadable)."""
    if not path.is_file():
        return None
    try:
        with duckdb.connect(str(path), read_only=True, config={"enable_external_access": False}) as con:
            return dict(con.execute(f"SELECT key, value FROM {_INFO}").fetchall())
    except duckdb.Error:
        return None


def cache_candidates(mcap: Path, cache_dir: Path | None = None) -> list[Path]:
    """The cache files tried for `mcap`, in order: `cache_dir`/<stem>-<hash>.duckdb if given, else
    <stem>.duckdb beside the recording, then the same in the user cache folder."""
    mcap = Path(mcap)
    digest = hashlib.sha1(str(mcap.resolve()).encode()).hexdigest()[:12]
    elsewhere = f"{mcap.stem}-{digest}{CACHE_SUFFIX}"
    if cache_dir is not None:
        return [Path(cache_dir) / elsewhere]
    return [mcap.with_suffix(CACHE_SUFFIX), default_cache_dir() / elsewhere]


def _contact_frames(run: RunReader) -> Iterator[tuple[dict, ContactLog, RigidContactLog]]:
    """(stats, contacts, rigid contacts) of every complete frame in time order, reading only the
    /contacts, /rigid_contacts and /stats messages (RunReader.contact_frames and the bodies'
    contacts)."""
    complete = {to_ns(t) for t in run.frame_times}  # the complete frames
    contacts: list[ContactLog] = []
    rigid: list[RigidContactLog] = []
    t_pending = None
    for schema, channel, msg in run.iter_messages([T.CONTACTS, T.RIGID_CONTACTS, T.STATS]):
        if msg.log_time != t_pending:
            contacts, rigid, t_pending = [], [], msg.log_time  # a time without /stats: incomplete
        if msg.log_time not in complete:
            continue
        content = run.decode(schema, channel, msg)
        if channel.topic == T.CONTACTS:
            contacts.append(run.contact_log(content, msg.log_time))
        elif channel.topic == T.RIGID_CONTACTS:
            rigid.append(rigid_contact_log(run, content, msg.log_time))
        else:
            stats = run.stats_of(content, msg.log_time)
            yield stats, _joined(contacts, ContactLog), _joined(rigid, RigidContactLog)
            contacts, rigid = [], []


def _joined(logs: list, cls: type) -> Any:
    """A frame's logs of one kind (ContactLog, RigidContactLog) as one."""
    if len(logs) == 1:
        return logs[0]
    if not logs:
        return cls.empty()
    return cls(*(np.concatenate([getattr(c, f.name) for c in logs]) for f in dataclasses.fields(cls)))


def _fill(con: duckdb.DuckDBPyConnection, run: RunReader) -> tuple[int, int]:
    """Every complete frame's /contacts, /rigid_contacts, /stats, /forces and gauge samples into
    the tables, and the surfaces' totals; (contacts, frames)."""
    surfaces = run.surfaces
    con.executemany(
        "INSERT INTO surfaces VALUES (?, ?, ?)", [(s.id, s.name, s.kind.name.lower()) for s in surfaces]
    )
    rows = ContactRows(con, {s.id: s.name for s in surfaces}, batch_rows=BATCH_ROWS)
    names, _ = surface_lookups(surfaces)
    kinds = [k.name.lower() for k in SurfaceKind]
    rigid_rows = TableRows(
        con, "rigid_contacts", RIGID_CONTACTS_SCHEMA, {"body": names, "other": names}, batch_rows=BATCH_ROWS
    )
    totals = SurfaceImpulse(surfaces, frame_interval(run))
    stats_rows: list[tuple] = []
    for stats, contacts, rigid in _contact_frames(run):
        frame = int(stats["frame"])
        stats_rows.append(tuple(stats[k] for k, _ in FRAMES_SCHEMA))
        rows.add(frame, contacts)
        rigid_rows.add(rigid_columns(frame, rigid))
        totals.add(stats["t"], contacts)
    rows.flush()
    rigid_rows.flush()
    # the samples between frames: a second pass, over their topics alone
    gauge_kinds = [g.kind for g in run.metadata.gauges]
    lookups = {"surface": names, "kind": kinds}
    force_rows = TableRows(con, "forces", FORCES_SCHEMA, lookups, batch_rows=BATCH_ROWS)
    gauge_rows = TableRows(
        con,
        "gauges",
        GAUGES_SCHEMA,
        {"gauge": list(run.gauge_names), "kind": [k.value for k in GaugeKind]},
        batch_rows=BATCH_ROWS,
    )
    for frame, _, gauges, forces in run.sample_frames():
        if forces.n:
            force_rows.add(force_columns(frame, forces, surfaces))
        if gauges.n:
            gauge_rows.add(gauge_columns(frame, gauges, gauge_kinds))
    force_rows.flush()
    gauge_rows.flush()
    if stats_rows:
        con.executemany(f"INSERT INTO frames VALUES ({', '.join('?' * len(FRAMES_SCHEMA))})", stats_rows)
    con.executemany(
        f"INSERT INTO {TOTALS} VALUES ({', '.join('?' * len(TOTALS_SCHEMA))})",
        [(name, *dataclasses.astuple(t)) for name, t in totals.totals().items()],
    )
    return rows.rows, len(stats_rows)


def surface_totals(con: duckdb.DuckDBPyConnection) -> dict[str, SurfaceTotals]:
    """Every surface of a query cache with its totals over the run (zeros for a surface never
    hit), in surface order: as summary.json has them (analyze.summary.SurfaceImpulse)."""
    cols = ", ".join(n for n, _ in TOTALS_SCHEMA)
    return {
        name: SurfaceTotals(*values)
        for name, *values in con.execute(f"SELECT {cols} FROM {TOTALS} ORDER BY rowid").fetchall()
    }


def build_cache(
    mcap: str | Path, out: str | Path, *, max_record_size: int | None = None, strict: bool = False
) -> BuildStats:
    """Decode `mcap` (only its /contacts and /stats messages) into a new DuckDB file `out`,
    written beside it under a temporary name and moved into place when complete."""
    mcap, out = Path(mcap), Path(out)
    t0 = time.perf_counter()
    with _new_cache(out) as tmp:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RecordingWarning)  # reported by the caller from .warnings
            run = RunReader(mcap, max_record_size=max_record_size, strict=strict)
        with run, duckdb.connect(str(tmp), config={"python_enable_replacements": False}) as con:
            con.execute("CREATE SCHEMA tsim_cache")
            for table, schema in (*RUN_TABLES, (TOTALS, TOTALS_SCHEMA)):
                con.execute(f"CREATE TABLE {table} ({', '.join(f'{n} {t}' for n, t in schema)})")
            key = _source_key(run)
            contacts, frames = _fill(con, run)
            run.check_chunks()  # the chunks the tables did not need (/scene): reported in the info
            con.execute(f"CREATE TABLE {_INFO} (key VARCHAR, value VARCHAR)")
            info = {
                **key,
                "source": str(mcap.resolve()),
                "tsim_version": __version__,
                "warnings": json.dumps(run.warnings),
                "corrupt_chunks": str(run.corrupt_chunks),
            }
            _write_info(con, info)
    return BuildStats(out, contacts, frames, time.perf_counter() - t0)


@contextlib.contextmanager
def _new_cache(out: Path):
    """A temporary path beside `out` for a new cache file, moved into place when the block ends
    without an error (a reader never sees a half-built cache); removed otherwise."""
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    tmp.unlink()  # DuckDB creates the file itself; the name is ours
    seal = tmp.with_name(tmp.name + SEAL_SUFFIX)
    try:
        yield tmp
        # sealed once DuckDB has closed the file (nothing writes it after this); a reader that
        # finds the new file beside the old seal, or the reverse, rebuilds
        key = _cache_key()
        if key is not None:
            seal.write_text(_file_mac(key, tmp))
        os.replace(tmp, out)
        if key is not None:
            os.replace(seal, seal_path(out))
        else:
            seal_path(out).unlink(missing_ok=True)
    finally:
        for p in (tmp, tmp.with_name(tmp.name + ".wal"), seal):
            p.unlink(missing_ok=True)


def _write_info(con: duckdb.DuckDBPyConnection, info: dict[str, str]) -> None:
    """The cache's key/value record (what it was built from, its key), then a checkpoint."""
    con.executemany(f"INSERT INTO {_INFO} VALUES (?, ?)", list(info.items()))
    con.execute("CHECKPOINT")


def ensure_cache(
    mcap: str | Path,
    *,
    cache_dir: Path | None = None,
    rebuild: bool = False,
    log: TextIO | None = None,
    max_record_size: int | None = None,
    strict: bool = False,
) -> tuple[Path, list[str]]:
    """The path of a cache of `mcap` that proves it was built here from this recording's content
    (see _source_key; built when missing, stale or foreign) and the recording's read warnings.
    Raises QueryError."""
    mcap = Path(mcap)
    if not mcap.is_file():
        raise QueryError(f"{mcap}: no such file" if not mcap.exists() else f"{mcap}: not a file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RecordingWarning)
            with RunReader(mcap, max_record_size=max_record_size, strict=strict) as run:
                key = _source_key(run)
    except RecordingError as e:
        raise QueryError(str(e)) from None
    candidates = cache_candidates(mcap, cache_dir)
    if not rebuild:
        for path in candidates:
            info = _cache_info(path)
            if _trusted(info, key) and _sealed(path):
                if strict and info.get("corrupt_chunks", "0") != "0":
                    raise QueryError(f"{mcap}: {info['corrupt_chunks']} corrupt chunk(s) (stopped: --strict)")
                return path, json.loads(info.get("warnings", "[]"))
    errors = []
    for path in candidates:
        if path.exists() and _cache_info(path) is None:
            errors.append(f"{path}: exists and is not a tsim query cache (left alone)")
            continue
        if log is not None:
            print(f"tsim: building the query cache {path} (once per recording)", file=log)
        try:
            stats = build_cache(mcap, path, max_record_size=max_record_size, strict=strict)
        except RecordingError as e:
            raise QueryError(str(e)) from None
        except (OSError, duckdb.IOException, duckdb.PermissionException) as e:
            errors.append(f"{path}: {e}")
            continue
        if log is not None:
            print(
                f"tsim: {stats.contacts} contacts, {stats.frames} frames in {stats.seconds:.2f} s", file=log
            )
        info = _cache_info(path) or {}
        return path, json.loads(info.get("warnings", "[]"))
    raise QueryError("cannot write a query cache: " + "; ".join(errors))


# A sweep's table has a row per case and surface: the usual limit of cases (tsim.sweep.MAX_CASES,
# 1000) with dozens of surfaces each is 10^4-10^5 rows, and 10^6 leaves room for --max-cases; a
# million rows are what `tsim sweep --report` fetches to plot and a sweep's query cache copies
# in about a second and ~100 MB. A 4 MB parquet file of 2x10^8 rows (as a forged one declares)
# took 3.1 GB, and 164 s and a 157 MB cache in `tsim query DIR`.
MAX_SWEEP_ROWS = 1_000_000


def check_sweep_table(con: duckdb.DuckDBPyConnection, table: Path) -> int:
    """The rows of a sweep's table `table` by its parquet metadata, read before any of its
    data; QueryError naming the file unless it is a readable parquet file of at most
    MAX_SWEEP_ROWS rows (those of its row groups too: a reader goes by them)."""
    if table.is_symlink() or not table.is_file():
        raise QueryError(f"{table}: not a regular file: expected a sweep's table (sweep.parquet)")
    try:
        (declared,) = con.execute(
            "SELECT sum(num_rows) FROM parquet_file_metadata(?)", [str(table)]
        ).fetchone()
        (grouped,) = con.execute(
            "SELECT sum(n) FROM (SELECT DISTINCT row_group_id, row_group_num_rows AS n "
            "FROM parquet_metadata(?))",
            [str(table)],
        ).fetchone()
    except duckdb.Error as e:
        raise QueryError(f"{table}: not a readable parquet file: {_message(e)}") from None
    rows = max(int(declared or 0), int(grouped or 0))
    if rows > MAX_SWEEP_ROWS:
        raise QueryError(
            f"{table}: {rows} rows: expected a sweep's table of at most {MAX_SWEEP_ROWS} rows "
            "(one per case and surface)"
        )
    return rows


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
    return h.hexdigest()


def ensure_sweep_cache(
    folder: str | Path, *, cache_dir: Path | None = None, rebuild: bool = False, **options
) -> tuple[Path, list[str]]:
    """The cache of a `tsim sweep` folder: its runs' tables (RUN_TABLES) in one table each with a
    `run` column (the case's name), and the sweep's own table as `sweep`. Built from
    each run's own cache (ensure_cache), trusted as they are: by the digests of all of them and
    of sweep.parquet, under this user's key. `options`: ensure_cache's (log, max_record_size,
    strict). Raises QueryError."""
    folder = Path(folder)
    table = folder / "sweep.parquet"
    if not table.exists():
        raise QueryError(f"{folder}: a folder, but not a tsim sweep's (no sweep.parquet)")
    try:
        with duckdb.connect(config={"python_enable_replacements": False}) as con:
            check_sweep_table(con, table)
            runs = [
                r[0]
                for r in con.execute(
                    f"SELECT DISTINCT run FROM (FROM read_parquet(?) LIMIT {MAX_SWEEP_ROWS}) ORDER BY run",
                    [str(table)],
                ).fetchall()
            ]
    except duckdb.Error as e:
        raise QueryError(f"{table}: cannot read it: {_message(e)}") from None
    runs = [
        r
        for r in runs
        if isinstance(r, str) and re.fullmatch(r"[A-Za-z0-9_.-]+", r) and (folder / f"{r}.mcap").is_file()
    ]
    # a run `sweep` (tsim sweep refuses the name; a table from elsewhere may list it) would have
    # its cache where the sweep's is, each rebuilding over the other at every query
    warns = [f"run {r!r} left out: its cache would be the sweep's own" for r in runs if r.lower() == "sweep"]
    runs = [r for r in runs if r.lower() != "sweep"]
    parts, digests = [], []
    for r in runs:
        mcap = folder / f"{r}.mcap"
        path, w = ensure_cache(mcap, cache_dir=cache_dir, rebuild=rebuild, **options)
        parts.append((r, path))
        warns += [f"{r}: {x}" for x in w]
        digests.append((r, _cache_info(path)["digest"]))
    try:
        digest = hashlib.sha256(json.dumps([digests, _file_sha256(table)]).encode()).hexdigest()
    except OSError as e:
        raise QueryError(f"{table}: cannot read it: {e.strerror}") from None
    k = _cache_key()
    key = {
        "cache_version": str(CACHE_VERSION),
        "digest": digest,
        "mac": _mac(k, digest) if k is not None else "",
    }
    # as a run's cache: beside the sweep, else (a folder this user cannot write) in the user's
    # cache folder; only in `cache_dir` when given
    elsewhere = f"sweep-{hashlib.sha1(str(folder.resolve()).encode()).hexdigest()[:12]}{CACHE_SUFFIX}"
    candidates = (
        [Path(cache_dir) / elsewhere]
        if cache_dir is not None
        else [folder / f"sweep{CACHE_SUFFIX}", default_cache_dir() / elsewhere]
    )
    if not rebuild:
        for out in candidates:
            if _trusted(_cache_info(out), key) and _sealed(out):
                return out, warns
    errors = []
    for out in candidates:
        if out.exists() and _cache_info(out) is None:
            errors.append(f"{out}: exists and is not a tsim query cache (left alone)")
            continue
        try:
            _build_sweep_cache(out, parts, table, key, folder, warns, options.get("log"))
        except (OSError, duckdb.IOException, duckdb.PermissionException) as e:
            errors.append(f"{out}: {e}")
            continue
        except duckdb.Error as e:
            raise QueryError(f"cannot write the sweep's query cache {out}: {_message(e)}") from None
        return out, warns
    raise QueryError("cannot write the sweep's query cache: " + "; ".join(errors))


def _build_sweep_cache(
    out: Path,
    parts: list[tuple[str, Path]],
    table: Path,
    key: dict[str, str],
    folder: Path,
    warns: list[str],
    log: TextIO | None,
) -> None:
    """The sweep's cache `out` from its runs' caches `parts` ((run, cache)) and its table."""
    if log is not None:
        print(f"tsim: building the sweep's query cache {out} ({len(parts)} runs)", file=log)
    with (
        _new_cache(out) as tmp,
        duckdb.connect(str(tmp), config={"python_enable_replacements": False}) as con,
    ):
        for i, (_, path) in enumerate(parts):
            con.execute(f"ATTACH ? AS run{i} (READ_ONLY)", [str(path)])  # a path is never SQL
        for name, schema in RUN_TABLES:
            cols = ", ".join(f"{n} {ty}" for n, ty in schema)
            con.execute(f"CREATE TABLE {name} (run VARCHAR, {cols})")
            for i, (r, _) in enumerate(parts):
                con.execute(f"INSERT INTO {name} SELECT ?, * FROM run{i}.{name}", [r])
        # bounded as check_sweep_table found it (a file changed since cannot make it more)
        con.execute(f"CREATE TABLE sweep AS FROM read_parquet(?) LIMIT {MAX_SWEEP_ROWS}", [str(table)])
        for i in range(len(parts)):
            con.execute(f"DETACH run{i}")
        con.execute("CREATE SCHEMA tsim_cache")
        con.execute(f"CREATE TABLE {_INFO} (key VARCHAR, value VARCHAR)")
        info = {
            **key,
            "source": str(folder.resolve()),
            "tsim_version": __version__,
            "warnings": json.dumps(warns),
        }
        _write_info(con, info)


def connect_read_only(cache: str | Path) -> duckdb.DuckDBPyConnection:
    """A connection to a cache file that can read its tables and nothing else (READ_ONLY_CONFIG)."""
    return duckdb.connect(str(cache), read_only=True, config=dict(READ_ONLY_CONFIG))


# ---------------------------------------------------------------------------- queries
def _message(e: duckdb.Error) -> str:
    text = str(e).strip()
    if isinstance(e, duckdb.PermissionException):
        return f"not allowed (queries are read-only, without files or network): {text}"
    return text


def execute(
    con: duckdb.DuckDBPyConnection, sql: str, fetch: int | None = None, timeout: float | None = None
) -> QueryResult:
    """Run `sql` on `con`; up to `fetch` rows (None: all), within `timeout` seconds (None: no
    limit). Raises QueryError with DuckDB's message, QueryTimeout; Ctrl-C stops DuckDB too."""
    if not sql.strip():
        raise QueryError('empty query: give an SQL statement, e.g. "SELECT * FROM surfaces"')
    deadline = None if timeout is None else time.monotonic() + timeout
    _one_statement(con, sql)

    q = con.cursor()  # its own cursor: interrupt() reaches the running query through it

    def run() -> QueryResult:
        cur = q.execute(sql)
        if cur is None or cur.description is None:
            return QueryResult([], [], [])
        columns = [d[0] for d in cur.description]
        types = [str(d[1]) for d in cur.description]
        rows = cur.fetchall() if fetch is None else cur.fetchmany(fetch)
        return QueryResult(columns, types, rows)

    return _interruptible(q, run, deadline)


def iter_rows(
    con: duckdb.DuckDBPyConnection, sql: str, batch: int = 100_000, timeout: float | None = None
) -> tuple[list[str], Iterator[tuple]]:
    """The columns and a streaming iterator over the rows of `sql` (for CSV and JSON output);
    the whole of it within `timeout` seconds, interruptible as execute()."""
    if not sql.strip():
        raise QueryError('empty query: give an SQL statement, e.g. "SELECT * FROM surfaces"')
    deadline = None if timeout is None else time.monotonic() + timeout
    _one_statement(con, sql)
    q = con.cursor()
    cur = _interruptible(q, lambda: q.execute(sql), deadline)
    if cur is None or cur.description is None:
        return [], iter(())
    columns = [d[0] for d in cur.description]

    def rows() -> Iterator[tuple]:
        while True:
            chunk = _interruptible(q, lambda: cur.fetchmany(batch), deadline)
            if not chunk:
                return
            yield from chunk

    return columns, rows()


def query(
    mcap: str | Path, sql: str, *, cache_dir: Path | None = None, timeout: float | None = None
) -> QueryResult:
    """Run `sql` over the recording `mcap` (cache built on first use); every row."""
    path, _ = ensure_cache(mcap, cache_dir=cache_dir)
    with connect_read_only(path) as con:
        return execute(con, sql, timeout=timeout)


# ---------------------------------------------------------------------------- output
def _text(v: Any) -> str:
    """A value as a table cell, control characters escaped (a name from a recording cannot drive
    the terminal)."""
    if v is None:
        return "NULL"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(_jsonable(v))
    return printable(v)


def _jsonable(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, decimal.Decimal):
        return float(v)
    if isinstance(v, (datetime.date, datetime.time, datetime.datetime)):
        return v.isoformat()
    if isinstance(v, datetime.timedelta):
        return v.total_seconds()
    if isinstance(v, (bytes, bytearray, memoryview)):
        return bytes(v).hex()
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (int, str, bool)) or v is None:
        return v
    return str(v)


def format_table(columns: list[str], rows: list[tuple], more: bool = False) -> str:
    """An aligned text table: numbers right-aligned, the rest left-aligned."""
    cells = [[_text(v) for v in r] for r in rows]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    numeric = [
        bool(rows)
        and all(
            isinstance(r[i], (int, float, decimal.Decimal)) and not isinstance(r[i], bool)
            for r in rows
            if r[i] is not None
        )
        for i in range(len(columns))
    ]

    def line(vals: list[str]) -> str:
        return "  ".join(
            v.rjust(w) if num else v.ljust(w) for v, w, num in zip(vals, widths, numeric, strict=True)
        ).rstrip()

    out = [line([printable(c) for c in columns]), "  ".join("-" * w for w in widths)]
    out += [line(r) for r in cells]
    n = len(rows)
    out.append(
        f"({n} row{'s' if n != 1 else ''}"
        + (" shown; more not shown: add a LIMIT, or use --csv or --json for every row)" if more else ")")
    )
    return "\n".join(out)


def write_csv(columns: list[str], rows: Iterable[tuple], out: TextIO) -> int:
    w = csv.writer(out, lineterminator="\n")
    w.writerow(columns)
    n = 0
    for r in rows:
        w.writerow(
            [
                ""
                if v is None
                else repr(v)
                if isinstance(v, float)
                else json.dumps(_jsonable(v))
                if isinstance(v, (list, dict))
                else v
                for v in r
            ]
        )
        n += 1
    return n


def write_json(columns: list[str], rows: Iterable[tuple], out: TextIO) -> int:
    """A JSON array of objects, streamed row by row."""
    out.write("[")
    n = 0
    for r in rows:
        out.write(",\n " if n else "\n ")
        out.write(json.dumps(dict(zip(columns, (_jsonable(v) for v in r), strict=True)), allow_nan=False))
        n += 1
    out.write("\n]\n" if n else "]\n")
    return n


TEXT_MAX_ROWS = 1000


def run_cli(
    mcap: str,
    sql: str,
    fmt: str = "text",
    *,
    cache_dir: Path | None = None,
    rebuild: bool = False,
    out: TextIO | None = None,
    err: TextIO | None = None,
    timeout: float | None = None,
    max_record_size: int | None = None,
    strict: bool = False,
    interrupted: Callable[[], bool] = lambda: False,
) -> int:
    """`tsim query`: 0, 2 with the problem on `err`, 130 on Ctrl-C (DuckDB stopped too).
    `interrupted`: whether a Ctrl-C has come, asked of the command line's own Ctrl-C policy
    (tsim.cli), which notes every SIGINT: a Ctrl-C inside a DuckDB call of the binding's own
    surfaces as a DuckDB error, not a KeyboardInterrupt, and is told from one by it."""
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    cache = dict(cache_dir=cache_dir, rebuild=rebuild, max_record_size=max_record_size, strict=strict)
    try:
        return _run_cli(
            mcap, sql, fmt, out=out, err=err, timeout=timeout, cache=cache, interrupted=interrupted
        )
    except (QueryError, duckdb.Error, RuntimeError):
        if not interrupted():
            raise
    # Ctrl-C inside a DuckDB call of the binding's own (opening the cache, say) surfaces as
    # a DuckDB error ("interrupted", "connection is busy"), or, in executemany() while the
    # cache is built, as a plain RuntimeError ("Query interrupted"): the interrupt all the same
    print("tsim: interrupted", file=err)
    return 130


def _run_cli(mcap, sql, fmt, *, out, err, timeout, cache: dict, interrupted: Callable[[], bool]) -> int:
    """run_cli's work; `cache`: ensure_cache's options."""
    try:
        # a recording, or a `tsim sweep` folder: every run's tables with a `run` column
        ensure = ensure_sweep_cache if Path(mcap).is_dir() else ensure_cache
        path, warns = ensure(mcap, log=err, **cache)
        for w in warns:
            print(f"tsim: warning: {printable(mcap)}: {printable(w)}", file=err)
        with connect_read_only(path) as con:
            if fmt == "text":
                res = execute(con, sql, fetch=TEXT_MAX_ROWS + 1, timeout=timeout)
                if res.columns:
                    more = len(res.rows) > TEXT_MAX_ROWS
                    print(format_table(res.columns, res.rows[:TEXT_MAX_ROWS], more), file=out)
            else:
                columns, rows = iter_rows(con, sql, timeout=timeout)
                if columns:
                    (write_csv if fmt == "csv" else write_json)(columns, rows, out)
    except QueryError as e:
        if interrupted():
            raise
        print(f"tsim: error: query: {printable(e)}", file=err)
        return 2
    except duckdb.Error as e:  # opening the cache
        if interrupted():
            raise
        print(f"tsim: error: query: {printable(_message(e))}", file=err)
        return 2
    except KeyboardInterrupt:
        print("tsim: interrupted", file=err)
        return 130
    return 0
