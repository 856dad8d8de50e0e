"""tsim query speed: forensic queries over a synthetic 10-million-contact cache, and MCAP -> cache builds."""

import argparse
import dataclasses
import io
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import duckdb
import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from tsim.analyze import query as Q  # noqa: E402

SURFACES = ("walls", "terrain", "seawall", "block_a", "block_b", "block_c", "pier", "container")
KINDS = ("walls", "terrain", "structure", "structure", "structure", "structure", "structure", "body")
FORENSIC = {
    "first_arrival": "SELECT surface, min(t) AS first_t FROM contacts WHERE surface = 'block_a' "
    "GROUP BY surface",
    "peak_in_box": "SELECT frame, sum(j) AS impulse FROM contacts WHERE x BETWEEN 2 AND 3 "
    "AND y BETWEEN 0.5 AND 1.5 AND z < 1 AND t BETWEEN 2 AND 6 "
    "GROUP BY frame ORDER BY impulse DESC LIMIT 1",
    "seawall_faces": "SELECT face, sqrt(sum(jx)^2 + sum(jy)^2 + sum(jz)^2) AS impulse, sum(j) AS sum_j "
    "FROM contacts WHERE surface = 'seawall' GROUP BY face ORDER BY impulse DESC "
    "LIMIT 10",
    "per_frame_surface": "SELECT frame, surface, sqrt(sum(jx)^2 + sum(jy)^2 + sum(jz)^2) AS impulse "
    "FROM contacts GROUP BY frame, surface ORDER BY frame, surface",
    "whole_table": "SELECT count(*) AS n, sum(j) AS sum_j, max(j) AS max_j, min(t), max(t) FROM contacts",
}


def synthetic_cache(folder: Path, rows: int, frames: int) -> Path:
    """A valid query cache of `rows` random contacts over `frames` frames (0.01 s apart) in a
    4 x 2 x 2 m box, standing for a small real recording synthetic.mcap (the cache is trusted
    by the recording's content digest, so it needs one); returns the recording's path."""
    from tsim.record.reader import RunReader
    from tsim.record.recorder import record
    from tsim.sim.scene import parse_scene

    mcap = folder / "synthetic.mcap"
    tiny = {
        "run": {"name": "synthetic", "duration": 0.02, "fps": 50},
        "fluid": {"spacing": 0.05},
        "domain": {"min": [0, 0, 0], "max": [0.3, 0.3, 0.3]},
        "water": [{"min": [0, 0, 0], "max": [0.2, 0.2, 0.15]}],
    }
    record(parse_scene(tiny), out=mcap, rerun="off", progress=False)
    with RunReader(mcap) as run:
        key = Q._source_key(run)
    cache = Q.cache_candidates(mcap)[0]
    cache.unlink(missing_ok=True)
    per = max(1, rows // frames)
    n_s = len(SURFACES)
    with duckdb.connect(str(cache)) as con:
        con.execute("SELECT setseed(0.25)")
        con.execute("CREATE SCHEMA tsim_cache")
        # every table a built cache has, with tsim query's own schemas (the synthetic rows fill
        # contacts, frames and surfaces; the others stay empty)
        for table, schema in (*Q.RUN_TABLES, (Q.TOTALS, Q.TOTALS_SCHEMA)):
            con.execute(f"CREATE TABLE {table} ({', '.join(f'{n} {t}' for n, t in schema)})")
        con.executemany(
            "INSERT INTO surfaces VALUES (?, ?, ?)",
            [(i, n, k) for i, (n, k) in enumerate(zip(SURFACES, KINDS, strict=True))],
        )
        con.execute(
            f"""
            INSERT INTO contacts
            SELECT f, f * 0.01 + random() * 0.01, random() * 4, random() * 2, random() * 2,
                   0, 0, 1, jx, jy, jz, sqrt(jx * jx + jy * jy + jz * jz), s,
                   ($names::VARCHAR[])[s + 1], (random() * 2000)::INTEGER, 1 + (random() * 50)::INTEGER
            FROM (SELECT (i // {per})::INTEGER AS f, least(floor(random() * {n_s}), {n_s - 1})::INTEGER AS s,
                         (random() - 0.5) * 1e-3 AS jx, (random() - 0.5) * 1e-3 AS jy,
                         -random() * 1e-3 AS jz
                  FROM range({rows}) r(i))
        """,
            {"names": list(SURFACES)},
        )
        con.execute(f"""
            INSERT INTO frames BY NAME
            SELECT i AS frame, i * 0.01 AS t, i * 40 AS steps, 2.5e-4 AS dt, 1000000 AS particles,
                   0 AS lost, 0 AS entered, 1.0 AS kinetic_energy, 3.0 AS max_speed, i * 1.0 AS wall_time
            FROM range({frames}) r(i)""")
        con.execute(f"CREATE TABLE {Q._INFO} (key VARCHAR, value VARCHAR)")
        info = {**key, "source": "synthetic", "warnings": "[]"}
        con.executemany(f"INSERT INTO {Q._INFO} VALUES (?, ?)", list(info.items()))
        con.execute("CHECKPOINT")
    return mcap


def time_queries(mcap: Path, repeats: int) -> dict[str, float]:
    """Worst wall time of each query through `tsim query`'s own path (cache check, read-only
    connection, query, text table), in process."""
    out = {}
    for name, sql in FORENSIC.items():
        times = []
        for _ in range(repeats):
            buf, err = io.StringIO(), io.StringIO()
            t0 = time.perf_counter()
            rc = Q.run_cli(str(mcap), sql, "csv" if name == "per_frame_surface" else "text", out=buf, err=err)
            times.append(time.perf_counter() - t0)
            if rc != 0:
                raise SystemExit(f"{name}: {err.getvalue()}")
        out[name] = max(times)
        first = buf.getvalue().splitlines()
        print(
            f"{name:18s} max {max(times):.3f} s, median {statistics.median(times):.3f} s "
            f"({len(first) - 1} lines out)  {sql}"
        )
    return out


def scaled_recording(src: Path, out: Path, contacts_per_frame: int, frames: int) -> int:
    """A recording with the frames of `src` (repeated) carrying `contacts_per_frame` contacts each
    (the real records, tiled): the MCAP -> cache path at scale. Returns the contacts written."""
    from tsim.record.mcap_writer import RunWriter
    from tsim.record.reader import RunReader
    from tsim.sim.state import ContactLog

    with RunReader(src) as run:
        md, meshes = run.metadata, run.meshes()
        real = [f for f in run.frames() if f.contacts.n]
    base = real[-1]
    c = base.contacts
    take = np.arange(contacts_per_frame) % c.n
    total = 0
    interval = float(md["time"]["frame_interval"])
    with RunWriter(out, metadata=md, meshes=meshes) as w:
        for k in range(frames):
            t = k * interval
            big = ContactLog(
                t=np.full(contacts_per_frame, t),
                point=c.point[take],
                normal=c.normal[take],
                impulse=c.impulse[take],
                surface=c.surface[take],
                face=c.face[take],
                count=c.count[take],
            )
            stats = dataclasses.replace(base.stats, t=t)
            w.write_frame(dataclasses.replace(base, index=k, time=t, contacts=big, stats=stats))
            total += big.n
    return total


def time_build(mcap: Path, folder: Path) -> Q.BuildStats:
    stats = Q.build_cache(mcap, folder / (mcap.stem + ".duckdb"))
    size = mcap.stat().st_size / 1e6
    print(
        f"build {mcap} ({size:.1f} MB): {stats.contacts} contacts, {stats.frames} frames in "
        f"{stats.seconds:.3f} s = {stats.rows_per_second:,.0f} rows/s"
    )
    return stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rows", type=int, default=10_000_000, help="synthetic contacts (default 10M)")
    ap.add_argument("--frames", type=int, default=1000, help="synthetic frames")
    ap.add_argument("--repeats", type=int, default=5, help="runs of each query (the worst is reported)")
    ap.add_argument(
        "--mcap",
        type=Path,
        default=ROOT / "runs" / "dambreak.mcap",
        help="a real recording to time the cache build on (skipped if missing)",
    )
    ap.add_argument(
        "--scaled-contacts",
        type=int,
        default=100_000,
        help="contacts per frame of the scaled recording made from --mcap (0: none)",
    )
    ap.add_argument("--scaled-frames", type=int, default=20, help="frames of the scaled recording")
    ap.add_argument("--dir", type=Path, default=None, help="work folder (default: a temporary one)")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory(prefix="tsim-query-bench-") as tmp:
        folder = args.dir or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        print(f"duckdb {duckdb.__version__}, work folder {folder}")
        if args.mcap.is_file():
            time_build(args.mcap, folder)
            if args.scaled_contacts > 0:
                big = folder / "scaled.mcap"
                t0 = time.perf_counter()
                n = scaled_recording(args.mcap, big, args.scaled_contacts, args.scaled_frames)
                print(f"wrote {big}: {n} contacts in {time.perf_counter() - t0:.1f} s")
                time_build(big, folder)
        else:
            print(f"no {args.mcap}: build timing skipped (tsim record samples/dambreak.toml makes it)")
        t0 = time.perf_counter()
        mcap = synthetic_cache(folder, args.rows, args.frames)
        cache = Q.cache_candidates(mcap)[0]
        print(
            f"synthetic cache: {args.rows} contacts, {args.frames} frames, "
            f"{cache.stat().st_size / 1e6:.0f} MB, made in {time.perf_counter() - t0:.1f} s"
        )
        worst = time_queries(mcap, args.repeats)
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "tsim.cli", "query", str(mcap), FORENSIC["seawall_faces"]],
            check=True,
            capture_output=True,
            cwd=ROOT,
        )
        print(
            f"cli_seconds={time.perf_counter() - t0:.3f} (a whole `tsim query` process, "
            "seawall_faces, Python start-up included)"
        )
        print(f"query_seconds={max(worst.values()):.3f}")


if __name__ == "__main__":
    from bench_figures import run

    run(main)
