"""tsim query: read-only DuckDB SQL over a recording's contacts, frames and surfaces, via a cache file."""

import csv
import datetime
import decimal
import hashlib
import json
import math
import os
import sys
import tempfile
import time
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import duckdb
import numpy as np

from record import topics as T
from record.reader import RecordingError, RecordingWarning, RunReader, packed_points, to_ns
from tsim import __version__

CACHE_VERSION = 1  # bump when the tables' layout changes: older caches are rebuilt
CACHE_SUFFIX = ".duckdb"
BATCH_ROWS = 1 << 20  # contacts appended to DuckDB per batch while building

# (name, DuckDB type) in table order; `surface` is the name from the surface table
CONTACTS_SCHEMA = (
    ("frame", "INTEGER"), ("t", "DOUBLE"), ("x", "DOUBLE"), ("y", "DOUBLE"), ("z", "DOUBLE"),
    ("nx", "FLOAT"), ("ny", "FLOAT"), ("nz", "FLOAT"), ("jx", "DOUBLE"), ("jy", "DOUBLE"),
    ("jz", "DOUBLE"), ("j", "DOUBLE"), ("surface_id", "INTEGER"), ("surface", "VARCHAR"),
    ("face", "INTEGER"), ("count", "INTEGER"),
)
FRAMES_SCHEMA = (
    ("frame", "INTEGER"), ("t", "DOUBLE"), ("steps", "BIGINT"), ("dt", "DOUBLE"),
    ("particles", "INTEGER"), ("lost", "INTEGER"), ("kinetic_energy", "DOUBLE"),
    ("max_speed", "DOUBLE"), ("wall_time", "DOUBLE"),
)
SURFACES_SCHEMA = (("id", "INTEGER"), ("name", "VARCHAR"), ("kind", "VARCHAR"))
_INFO = "tsim_cache.info"  # key/value: what the cache was built from (not in the main schema)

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
def _source_key(mcap: Path) -> dict[str, str]:
    st = mcap.stat()
    return {"cache_version": str(CACHE_VERSION), "size": str(st.st_size),
            "mtime_ns": str(st.st_mtime_ns)}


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


def _insert_contacts(con: duckdb.DuckDBPyConnection, parts: list[tuple[int, np.ndarray]],
                     names: list[str | None]) -> int:
    n = sum(len(p) for _, p in parts)
    if n == 0:
        return 0
    batch = {"frame": np.concatenate([np.full(len(p), f, dtype=np.int32) for f, p in parts])}
    for name in ("t", "x", "y", "z", "nx", "ny", "nz", "jx", "jy", "jz", "j", "surface", "face",
                 "count"):
        batch[name] = np.concatenate([p[name] for _, p in parts])
    con.register("tsim_batch", batch)
    try:
        con.execute("INSERT INTO contacts SELECT frame, t, x, y, z, nx, ny, nz, jx, jy, jz, j, "
                    "surface, ($names::VARCHAR[])[surface + 1], face, count FROM tsim_batch",
                    {"names": names})
    finally:
        con.unregister("tsim_batch")
    return n


def _fill(con: duckdb.DuckDBPyConnection, run: RunReader) -> tuple[int, int]:
    """Every complete frame's /contacts and /stats into the tables; (contacts, frames)."""
    surfaces = run.surfaces
    names: list[str | None] = [None] * (max((s.id for s in surfaces), default=-1) + 1)
    for s in surfaces:
        names[s.id] = s.name
    con.executemany("INSERT INTO surfaces VALUES (?, ?, ?)",
                    [(s.id, s.name, s.kind.name.lower()) for s in surfaces])
    complete = {to_ns(t) for t in run.frame_times}
    stats_rows: list[tuple] = []
    parts: list[tuple[int, np.ndarray]] = []
    pending: list[np.ndarray] = []  # the current log time's contacts, until its /stats names the frame
    t_pending = None
    rows = queued = 0
    for schema, channel, msg in run.iter_messages([T.CONTACTS, T.STATS]):
        if msg.log_time != t_pending:
            pending, t_pending = [], msg.log_time  # a time without /stats: an incomplete frame
        if msg.log_time not in complete:
            continue
        content = run.decode(schema, channel, msg)
        if channel.topic == T.CONTACTS:
            pts = packed_points(content)
            if len(pts):
                pending.append(pts)
            continue
        frame = int(content["frame"])
        stats_rows.append((frame, *(content[k] for k, _ in FRAMES_SCHEMA[1:])))
        for pts in pending:
            parts.append((frame, pts))
            queued += len(pts)
        pending = []
        if queued >= BATCH_ROWS:
            rows += _insert_contacts(con, parts, names)
            parts, queued = [], 0
    rows += _insert_contacts(con, parts, names)
    if stats_rows:
        con.executemany(f"INSERT INTO frames VALUES ({', '.join('?' * len(FRAMES_SCHEMA))})",
                        stats_rows)
    return rows, len(stats_rows)


def build_cache(mcap: str | Path, out: str | Path) -> BuildStats:
    """Decode `mcap` (only its /contacts and /stats messages) into a new DuckDB file `out`,
    written beside it under a temporary name and moved into place when complete."""
    mcap, out = Path(mcap), Path(out)
    t0 = time.perf_counter()
    key = _source_key(mcap)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    tmp.unlink()  # DuckDB creates the file itself; the name is ours
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RecordingWarning)  # reported by the caller from .warnings
            run = RunReader(mcap)
        with run, duckdb.connect(str(tmp), config={"python_enable_replacements": False}) as con:
            for table, schema in (("contacts", CONTACTS_SCHEMA), ("frames", FRAMES_SCHEMA),
                                  ("surfaces", SURFACES_SCHEMA)):
                con.execute(f"CREATE TABLE {table} ({', '.join(f'{n} {t}' for n, t in schema)})")
            contacts, frames = _fill(con, run)
            con.execute("CREATE SCHEMA tsim_cache")
            con.execute(f"CREATE TABLE {_INFO} (key VARCHAR, value VARCHAR)")
            info = {**key, "source": str(mcap.resolve()), "tsim_version": __version__,
                    "warnings": json.dumps(run.warnings)}
            con.executemany(f"INSERT INTO {_INFO} VALUES (?, ?)", list(info.items()))
            con.execute("CHECKPOINT")
        os.replace(tmp, out)
    finally:
        for p in (tmp, tmp.with_name(tmp.name + ".wal")):
            p.unlink(missing_ok=True)
    return BuildStats(out, contacts, frames, time.perf_counter() - t0)


def ensure_cache(mcap: str | Path, *, cache_dir: Path | None = None, rebuild: bool = False,
                 log: TextIO | None = None) -> tuple[Path, list[str]]:
    """The path of an up-to-date cache of `mcap` (built when missing or stale: the recording's
    size or modification time changed) and the recording's read warnings. Raises QueryError."""
    mcap = Path(mcap)
    if not mcap.is_file():
        raise QueryError(f"{mcap}: no such file" if not mcap.exists() else f"{mcap}: not a file")
    key = _source_key(mcap)
    candidates = cache_candidates(mcap, cache_dir)
    if not rebuild:
        for path in candidates:
            info = _cache_info(path)
            if info is not None and all(info.get(k) == v for k, v in key.items()):
                return path, json.loads(info.get("warnings", "[]"))
    errors = []
    for path in candidates:
        if path.exists() and _cache_info(path) is None:
            errors.append(f"{path}: exists and is not a tsim query cache (left alone)")
            continue
        if log is not None:
            print(f"tsim: building the query cache {path} (once per recording)", file=log)
        try:
            stats = build_cache(mcap, path)
        except RecordingError as e:
            raise QueryError(str(e)) from None
        except (OSError, duckdb.IOException, duckdb.PermissionException) as e:
            errors.append(f"{path}: {e}")
            continue
        if log is not None:
            print(f"tsim: {stats.contacts} contacts, {stats.frames} frames in {stats.seconds:.2f} s",
                  file=log)
        info = _cache_info(path) or {}
        return path, json.loads(info.get("warnings", "[]"))
    raise QueryError("cannot write a query cache: " + "; ".join(errors))


def connect_read_only(cache: str | Path) -> duckdb.DuckDBPyConnection:
    """A connection to a cache file that can read its tables and nothing else (READ_ONLY_CONFIG)."""
    return duckdb.connect(str(cache), read_only=True, config=dict(READ_ONLY_CONFIG))


# ---------------------------------------------------------------------------- queries
def _message(e: duckdb.Error) -> str:
    text = str(e).strip()
    if isinstance(e, duckdb.PermissionException):
        return f"not allowed (queries are read-only, without files or network): {text}"
    return text


def execute(con: duckdb.DuckDBPyConnection, sql: str, fetch: int | None = None) -> QueryResult:
    """Run `sql` on `con`; up to `fetch` rows (None: all). Raises QueryError with DuckDB's message."""
    if not sql.strip():
        raise QueryError("empty query: give an SQL statement, e.g. \"SELECT * FROM surfaces\"")
    try:
        cur = con.execute(sql)
        if cur is None or cur.description is None:
            return QueryResult([], [], [])
        columns = [d[0] for d in cur.description]
        types = [str(d[1]) for d in cur.description]
        rows = cur.fetchall() if fetch is None else cur.fetchmany(fetch)
    except duckdb.Error as e:
        raise QueryError(_message(e)) from None
    return QueryResult(columns, types, rows)


def iter_rows(con: duckdb.DuckDBPyConnection, sql: str, batch: int = 100_000
              ) -> tuple[list[str], Iterator[tuple]]:
    """The columns and a streaming iterator over the rows of `sql` (for CSV and JSON output)."""
    if not sql.strip():
        raise QueryError("empty query: give an SQL statement, e.g. \"SELECT * FROM surfaces\"")
    try:
        cur = con.execute(sql)
    except duckdb.Error as e:
        raise QueryError(_message(e)) from None
    if cur is None or cur.description is None:
        return [], iter(())
    columns = [d[0] for d in cur.description]

    def rows() -> Iterator[tuple]:
        while True:
            try:
                chunk = cur.fetchmany(batch)
            except duckdb.Error as e:
                raise QueryError(_message(e)) from None
            if not chunk:
                return
            yield from chunk

    return columns, rows()


def query(mcap: str | Path, sql: str, *, cache_dir: Path | None = None) -> QueryResult:
    """Run `sql` over the recording `mcap` (cache built on first use); every row."""
    path, _ = ensure_cache(mcap, cache_dir=cache_dir)
    with connect_read_only(path) as con:
        return execute(con, sql)


# ---------------------------------------------------------------------------- output
def _text(v: Any) -> str:
    if v is None:
        return "NULL"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(_jsonable(v))
    return str(v)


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
    numeric = [bool(rows) and all(isinstance(r[i], (int, float, decimal.Decimal))
                                  and not isinstance(r[i], bool) for r in rows if r[i] is not None)
               for i in range(len(columns))]

    def line(vals: list[str]) -> str:
        return "  ".join(v.rjust(w) if num else v.ljust(w)
                         for v, w, num in zip(vals, widths, numeric, strict=True)).rstrip()

    out = [line(list(columns)), "  ".join("-" * w for w in widths)]
    out += [line(r) for r in cells]
    n = len(rows)
    out.append(f"({n} row{'s' if n != 1 else ''}"
               + (" shown; more not shown: add a LIMIT, or use --csv or --json for every row)"
                  if more else ")"))
    return "\n".join(out)


def write_csv(columns: list[str], rows: Iterable[tuple], out: TextIO) -> int:
    w = csv.writer(out, lineterminator="\n")
    w.writerow(columns)
    n = 0
    for r in rows:
        w.writerow(["" if v is None else repr(v) if isinstance(v, float)
                    else json.dumps(_jsonable(v)) if isinstance(v, (list, dict)) else v for v in r])
        n += 1
    return n


def write_json(columns: list[str], rows: Iterable[tuple], out: TextIO) -> int:
    """A JSON array of objects, streamed row by row."""
    out.write("[")
    n = 0
    for r in rows:
        out.write(",\n " if n else "\n ")
        out.write(json.dumps(dict(zip(columns, (_jsonable(v) for v in r), strict=True)),
                             allow_nan=False))
        n += 1
    out.write("\n]\n" if n else "]\n")
    return n


TEXT_MAX_ROWS = 1000


def run_cli(mcap: str, sql: str, fmt: str = "text", *, cache_dir: Path | None = None,
            rebuild: bool = False, out: TextIO | None = None, err: TextIO | None = None) -> int:
    """`tsim query`: 0, or 2 with the problem on `err`."""
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    try:
        path, warns = ensure_cache(mcap, cache_dir=cache_dir, rebuild=rebuild, log=err)
        for w in warns:
            print(f"tsim: warning: {mcap}: {w}", file=err)
        with connect_read_only(path) as con:
            if fmt == "text":
                res = execute(con, sql, fetch=TEXT_MAX_ROWS + 1)
                if res.columns:
                    more = len(res.rows) > TEXT_MAX_ROWS
                    print(format_table(res.columns, res.rows[:TEXT_MAX_ROWS], more), file=out)
            else:
                columns, rows = iter_rows(con, sql)
                if columns:
                    (write_csv if fmt == "csv" else write_json)(columns, rows, out)
    except QueryError as e:
        print(f"tsim: error: query: {e}", file=err)
        return 2
    except duckdb.Error as e:  # opening the cache
        print(f"tsim: error: query: {_message(e)}", file=err)
        return 2
    return 0
