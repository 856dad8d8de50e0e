"""Hostile sweeps (issue 24): case names that collide with other files, paths that reach SQL,
sweep tables and query caches forged or broken, grids too large to expand, base scenes that are
not files. Each attack runs through the real `tsim` command (tests/test_hostile.py's `tsim`:
exit code, stderr, peak memory), the sweeps on a LocalCluster of one single-threaded worker."""

import json
import os
from pathlib import Path

import duckdb
import pytest
from scenes import scene_tables, write_scene
from test_hostile import assert_clean_error, files_under, tsim

# ~100 particles for 0.1 s at 20 fps: two frames, a few seconds a case on one thread
BASE = scene_tables(
    "hostile_sweep",
    duration=0.1,
    fps=20,
    spacing=0.04,
    domain=([0, 0, 0], [0.4, 0.2, 0.3]),
    water=[{"min": [0, 0, 0], "max": [0.16, 0.2, 0.16]}],
    structure=[{"name": "block", "min": [0.28, 0.05, 0.0], "max": [0.34, 0.15, 0.08]}],
)
HEIGHTS = [[0.34, 0.15, 0.06], [0.34, 0.15, 0.1]]
SWEEP = ["--workers", "1", "--threads-per-run", "1", "-q"]  # one single-threaded worker
# `tsim sweep` refusing its input peaks at 25 MB (the scene module, numpy), at 140 MB when it
# has opened a table (DuckDB, matplotlib); 400 MB leaves room for other builds of those and is
# far below what reading /dev/zero, expanding a 10^6-case grid or reading a table of 2x10^8 rows
# took (3 GB, 865 MB, 3.1 GB)
REFUSAL_PEAK = 400_000_000


def _sweep_file(folder: Path, body: str, base: str = "base.toml") -> Path:
    if base == "base.toml":
        write_scene(folder, BASE, "base.toml")
    path = folder / "sweep.toml"
    path.write_text(f"base = {json.dumps(base)}\n{body}")
    return path


GRID = '[grid]\n"structure.block.max" = ' + json.dumps(HEIGHTS) + "\n"


# ---------------------------------------------------------------------------- 6. the base scene
@pytest.mark.parametrize(
    "case, expected",
    [
        ("syntax", "TOML syntax error in the base scene"),
        ("latin1", "not UTF-8"),
        ("devzero", "not a regular file"),
        ("fifo", "not a regular file"),
        ("folder", "not a regular file"),
        ("huge", f"expected a TOML file of at most {1 << 20} bytes"),
    ],
)
def test_a_base_that_is_not_a_toml_file_is_refused_before_it_is_read(tmp_path, case, expected) -> None:
    base = tmp_path / "b.toml"
    if case == "syntax":
        base.write_text("[run\nname = 1\n")
    elif case == "latin1":
        base.write_bytes('[run]\nname = "Küste"\n'.encode("latin-1"))
    elif case == "devzero":
        base = Path("/dev/zero")
    elif case == "fifo":
        os.mkfifo(base)  # no writer: a plain open() blocks for ever
    elif case == "folder":
        base.mkdir()
    else:
        base.write_text("# " + "x" * (1 << 20) + "\n")
    sweep = _sweep_file(tmp_path, GRID, base=str(base))
    before = files_under(tmp_path)
    rc, out, err, peak = tsim("sweep", sweep, "-o", tmp_path / "out", *SWEEP, cwd=tmp_path, timeout=60)
    assert_clean_error(rc, err, str(sweep), "base = ", str(base), expected)
    assert peak < REFUSAL_PEAK, peak
    assert files_under(tmp_path) == before and not (tmp_path / "out").exists()


def test_a_sweep_file_that_is_a_fifo_is_refused(tmp_path) -> None:
    sweep = tmp_path / "sweep.toml"
    os.mkfifo(sweep)
    rc, out, err, _ = tsim("sweep", sweep, *SWEEP, cwd=tmp_path, timeout=60)
    assert_clean_error(rc, err, str(sweep), "the sweep file is not a regular file")


# ---------------------------------------------------------------------------- 5. the grid's size
def test_a_grid_of_a_million_cases_is_counted_and_refused_before_it_is_expanded(tmp_path) -> None:
    # 100 x 100 x 100 values: 10^6 cases; expanded, it was still parsing after 90 s at 865 MB
    axis = json.dumps([0.001 * i for i in range(100)])
    body = f'[grid]\n"fluid.courant" = {axis}\n"fluid.spacing" = {axis}\n"run.fps" = {axis}\n'
    sweep = _sweep_file(tmp_path, body)
    rc, out, err, peak = tsim("sweep", sweep, "-o", tmp_path / "out", *SWEEP, cwd=tmp_path, timeout=60)
    assert_clean_error(rc, err, str(sweep), "1000000 cases", "at most 1000", "--max-cases")
    assert peak < REFUSAL_PEAK, peak
    assert not (tmp_path / "out").exists()
    # --max-cases sets the limit: the message names the one given
    rc, out, err, _ = tsim("sweep", sweep, "--max-cases", "2", *SWEEP, cwd=tmp_path, timeout=60)
    assert_clean_error(rc, err, "1000000 cases", "at most 2")


def test_max_cases_raises_the_limit_and_bounds_a_case_list(tmp_path) -> None:
    cases = "".join(f'[[case]]\nname = "c{i}"\n"run.fps" = {10 + i}\n' for i in range(3))
    sweep = _sweep_file(tmp_path, cases)
    rc, out, err, _ = tsim("sweep", sweep, "--max-cases", "2", *SWEEP, cwd=tmp_path, timeout=60)
    assert_clean_error(rc, err, str(sweep), "[[case]]: 3 cases", "at most 2")
    rc, out, err, _ = tsim("sweep", sweep, "--max-cases", "0", *SWEEP, cwd=tmp_path, timeout=60)
    assert_clean_error(rc, err, "--max-cases 0")


@pytest.fixture(scope="module")
def swept(tmp_path_factory) -> Path:
    """A finished two-case sweep (c0, c1: the block at two heights) in its folder DIR/out."""
    folder = tmp_path_factory.mktemp("swept")
    cases = "".join(f'[[case]]\nname = "c{i}"\n"structure.block.max" = {h}\n' for i, h in enumerate(HEIGHTS))
    sweep = _sweep_file(folder, cases)
    rc, out, err, _ = tsim("sweep", sweep, "-o", folder / "out", *SWEEP, cwd=folder)
    assert rc == 0, err
    return folder / "out"


# ---------------------------------------------------------------------------- 1. case names
@pytest.mark.parametrize("name", ["sweep", "Sweep", "x.mcap", "sweep.parquet", "r.duckdb"])
def test_a_case_named_as_the_sweeps_own_files_is_refused(tmp_path, name) -> None:
    # `sweep`: DIR/sweep.toml is often the sweep file itself, and DIR/sweep.duckdb is both the
    # sweep's query cache and the case's; `x.mcap`: the case's folder DIR/x.mcap/ is case x's
    # recording; `sweep.parquet`: its folder is the sweep's table
    sweep = _sweep_file(tmp_path, f'[[case]]\nname = "{name}"\n"run.fps" = 10\n')
    before = sweep.read_bytes()
    rc, out, err, _ = tsim("sweep", sweep, "-o", tmp_path, *SWEEP, cwd=tmp_path, timeout=60)
    assert_clean_error(rc, err, str(sweep), repr(name), "expected a name other than sweep")
    assert sweep.read_bytes() == before and not (tmp_path / f"{name}.mcap").exists()


def test_a_case_never_overwrites_a_users_file_or_another_scenes_recording(swept, tmp_path) -> None:
    sweep = _sweep_file(tmp_path, '[[case]]\nname = "keep"\n"run.fps" = 10\n')
    keep = tmp_path / "keep.toml"  # the user's own scene, beside the sweep
    keep.write_text("# my scene\n[run]\nname = 'mine'\n")
    before = files_under(tmp_path)
    rc, out, err, _ = tsim("sweep", sweep, "-o", tmp_path, *SWEEP, cwd=tmp_path, timeout=60)
    assert_clean_error(rc, err, str(sweep), "case 'keep'", str(keep), "not written by tsim sweep")
    assert keep.read_text() == "# my scene\n[run]\nname = 'mine'\n" and files_under(tmp_path) == before
    # a complete recording of another scene (the finished sweep's c0), where `other` would record
    out = tmp_path / "out"
    out.mkdir()
    (out / "other.mcap").write_bytes((swept / "c0.mcap").read_bytes())
    recording = (out / "other.mcap").read_bytes()
    sweep = _sweep_file(tmp_path, '[[case]]\nname = "other"\n"run.fps" = 10\n')
    rc, _, err, _ = tsim("sweep", sweep, "-o", out, *SWEEP, cwd=tmp_path, timeout=60)
    assert_clean_error(rc, err, "case 'other'", str(out / "other.mcap"), "a recording of another scene")
    assert (out / "other.mcap").read_bytes() == recording
    assert {p.name for p in out.iterdir()} == {"other.mcap"}


# ---------------------------------------------------------------------------- 2. paths in SQL
INJECTION = "x.parquet' LIMIT 0; COPY (SELECT 42 AS pwned) TO 'pwned.csv'; SELECT * FROM 'y"


def test_a_folder_name_is_never_sql(swept, tmp_path) -> None:
    # the report of a sweep folder whose name closes the string the path was pasted into: with
    # x.parquet and y/sweep.parquet there, each statement it adds would run, and COPY wrote
    # pwned.csv
    table = (swept / "sweep.parquet").read_bytes()
    (tmp_path / "x.parquet").write_bytes(table)
    (tmp_path / "y").mkdir()
    (tmp_path / "y" / "sweep.parquet").write_bytes(table)
    evil = tmp_path / INJECTION
    evil.mkdir()
    (evil / "sweep.parquet").write_bytes(table)
    before = files_under(tmp_path)
    rc, out, err, _ = tsim("sweep", "--report", INJECTION, cwd=tmp_path, timeout=120)
    assert rc == 0 and "Traceback" not in err, err
    png = evil / "total_impulse_vs_structure.block.max.png"
    assert files_under(tmp_path) == before | {png}  # no pwned.csv, here or anywhere else
    assert not list(tmp_path.rglob("pwned*"))


def test_a_quote_in_the_output_folder_is_a_plain_character(swept, tmp_path) -> None:
    # the finished sweep, copied to a folder named o'q, runs again there, and its table is
    # written: with the quote pasted into the SQL, the cases ran and sweep.parquet was never
    # written. c0 is complete for the same scene (its case file's bytes: not run again, though
    # recorded in another folder); c1's height changed, and its own recording is replaced.
    out = tmp_path / "o'q"
    out.mkdir()
    for f in swept.glob("c?.*"):
        (out / f.name).write_bytes(f.read_bytes())
    cases = "".join(f'[[case]]\nname = "c{i}"\n"structure.block.max" = {h}\n' for i, h in enumerate(HEIGHTS))
    sweep = _sweep_file(tmp_path, cases.replace(str(HEIGHTS[1]), "[0.34, 0.15, 0.12]"))
    rc, _, err, _ = tsim("sweep", sweep, "-o", "o'q", *SWEEP, cwd=tmp_path)
    assert rc == 0 and "Traceback" not in err, err
    got = duckdb.execute("SELECT run, ran FROM read_parquet(?) ORDER BY run", [str(out / "sweep.parquet")])
    assert got.fetchall() == [("c0", False), ("c0", False), ("c1", True), ("c1", True)]
    assert (out / "c1.toml").read_text().startswith("# tsim sweep case")
    assert (out / "sweep.csv").is_file()
    rc, _, err, _ = tsim("sweep", "--report", "o'q", cwd=tmp_path, timeout=120)
    assert rc == 0 and "Traceback" not in err, err
    assert {p.name for p in tmp_path.iterdir()} == {"o'q", "sweep.toml", "base.toml"}


# ---------------------------------------------------------------------------- 3. bad tables
def _forged_table(swept: Path, folder: Path, select: str) -> Path:
    """folder/sweep.parquet: the finished sweep's table through `select` (FROM t)."""
    folder.mkdir(exist_ok=True)
    pq = folder / "sweep.parquet"
    with duckdb.connect() as con:
        con.execute("CREATE TABLE t AS FROM read_parquet(?)", [str(swept / "sweep.parquet")])
        con.execute(f"COPY ({select}) TO ? (FORMAT parquet)", [str(pq)])
    return pq


def _query(folder: Path, sql: str, cwd: Path, cache: Path):
    return tsim("query", folder, sql, "--csv", cwd=cwd, env={"XDG_CACHE_HOME": str(cache)}, timeout=120)


@pytest.mark.parametrize(
    "value, expected",
    [
        ("{0.1,", "expected a number or a list of numbers, as JSON"),  # not JSON
        ('"tall"', "expected a number or a list of numbers, as JSON"),  # JSON, not a number
        ("[0.1, [0.2]]", "expected a number or a list of numbers"),  # ragged
    ],
)
def test_a_report_of_a_table_with_values_that_are_not_numbers_is_refused(
    swept, tmp_path, value, expected
) -> None:
    forged = tmp_path / "forged"
    quoted = value.replace("'", "''")
    pq = _forged_table(swept, forged, f"""SELECT * REPLACE ('{quoted}' AS "structure.block.max") FROM t""")
    rc, _, err, _ = tsim("sweep", "--report", forged, cwd=tmp_path, timeout=120)
    assert_clean_error(rc, err, str(pq), "run c0", "structure.block.max", value, expected)
    assert {p.name for p in forged.iterdir()} == {"sweep.parquet"}


def test_a_corrupt_table_is_refused_by_report_and_query(swept, tmp_path) -> None:
    forged = tmp_path / "forged"
    forged.mkdir()
    data = bytearray((swept / "sweep.parquet").read_bytes())
    data[len(data) // 2 : len(data) // 2 + 64] = b"\xff" * 64  # the middle: pages and footer garbled
    (forged / "sweep.parquet").write_bytes(bytes(data[: len(data) - 20]))  # and the footer cut short
    rc, _, err, _ = tsim("sweep", "--report", forged, cwd=tmp_path, timeout=120)
    assert_clean_error(rc, err, str(forged / "sweep.parquet"), "not a readable parquet file")
    rc, _, err, _ = _query(forged, "SELECT count(*) FROM sweep", tmp_path, tmp_path / "cache")
    assert_clean_error(rc, err, str(forged / "sweep.parquet"), "not a readable parquet file")
    assert {p.name for p in forged.iterdir()} == {"sweep.parquet"}


def test_a_table_of_too_many_rows_is_refused_from_its_metadata(swept, tmp_path) -> None:
    # 4x10^6 rows repeating the table's 4 are a parquet file of a few MB (dictionary encoded):
    # 2x10^8 of them, 4 MB, took 3.1 GB in --report and 164 s and a 157 MB cache in `tsim query
    # DIR`; four times the limit is refused the same way, from the footer, before a row is read
    forged = tmp_path / "forged"
    n = 4_000_000
    pq = _forged_table(
        swept,
        forged,
        "SELECT t.* FROM t, range(" + str(n // 4) + ")",  # the 4 rows of t, 5x10^6 times
    )
    assert pq.stat().st_size < 8_000_000
    cache = tmp_path / "cache"
    rc, _, err, peak = tsim("sweep", "--report", forged, cwd=tmp_path, timeout=120)
    assert_clean_error(rc, err, str(pq), f"{n} rows", "at most 1000000 rows")
    assert peak < REFUSAL_PEAK, peak
    for f in swept.glob("c?.mcap"):  # the runs too: the table is refused before any is read
        (forged / f.name).write_bytes(f.read_bytes())
    rc, _, err, peak = _query(forged, "SELECT count(*) FROM sweep", tmp_path, cache)
    assert_clean_error(rc, err, str(pq), f"{n} rows", "at most 1000000 rows")
    assert peak < REFUSAL_PEAK, peak
    assert not (forged / "sweep.duckdb").exists() and not list(cache.rglob("*.duckdb"))


def _read_only_copy(swept: Path, folder: Path) -> Path:
    folder.mkdir()
    for f in [swept / "sweep.parquet", *swept.glob("c?.mcap")]:
        (folder / f.name).write_bytes(f.read_bytes())
    folder.chmod(0o555)
    return folder


FRAMES_SQL = "SELECT run, count(*) FROM frames GROUP BY run ORDER BY run"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes a read-only folder all the same")
def test_a_read_only_sweep_folder_is_queried_through_the_users_cache(swept, tmp_path) -> None:
    folder = _read_only_copy(swept, tmp_path / "ro")
    cache = tmp_path / "cache"
    try:
        rc, out, err, _ = _query(folder, FRAMES_SQL, tmp_path, cache)
        assert rc == 0 and "Traceback" not in err, err
        assert out.splitlines()[1:] == ["c0,3", "c1,3"]
        assert len(list(cache.rglob("sweep-*.duckdb"))) == 1 and len(list(cache.rglob("c?-*.duckdb"))) == 2
        rc, _, err, _ = tsim("sweep", "--report", folder, cwd=tmp_path, timeout=120)
        assert_clean_error(rc, err, "total_impulse_vs_structure.block.max.png", "cannot write the plot")
        assert sorted(p.name for p in folder.iterdir()) == ["c0.mcap", "c1.mcap", "sweep.parquet"]
    finally:
        folder.chmod(0o755)


def test_a_sweep_cache_that_cannot_be_written_beside_falls_back_to_the_users(
    swept, tmp_path, monkeypatch, capsys
) -> None:
    # the same fallback where the test runs as root (whom a read-only folder does not stop):
    # writing a cache in the sweep's folder fails as it does there, EACCES
    import tsim.analyze.query as q
    from tsim.cli import main

    folder = tmp_path / "ro"
    folder.mkdir()
    for f in [swept / "sweep.parquet", *swept.glob("c?.mcap")]:
        (folder / f.name).write_bytes(f.read_bytes())
    real = q._new_cache

    def refused(out: Path):
        if out.parent == folder:
            raise PermissionError(13, "Permission denied", str(out))
        return real(out)

    monkeypatch.setattr(q, "_new_cache", refused)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert main(["query", str(folder), FRAMES_SQL, "--csv"]) == 0
    out, err = capsys.readouterr()
    assert out.splitlines()[1:] == ["c0,3", "c1,3"] and "Traceback" not in err
    assert len(list((tmp_path / "cache").rglob("sweep-*.duckdb"))) == 1
    assert sorted(p.name for p in folder.iterdir()) == ["c0.mcap", "c1.mcap", "sweep.parquet"]
    # the report's plot cannot be written where a folder has its name: said, by file
    png = folder / "total_impulse_vs_structure.block.max.png"
    png.mkdir()
    assert main(["sweep", "--report", str(folder)]) == 2
    err = capsys.readouterr().err
    assert f"{png}: cannot write the plot" in err and "Traceback" not in err


# ---------------------------------------------------------------------------- 4. caches edited
SUM_SQL = "SELECT round(sum(j), 9), count(*) FROM contacts"


EDITS = (
    "UPDATE contacts SET j = j * 100, jx = jx * 100, jy = jy * 100, jz = jz * 100",
    "DELETE FROM contacts WHERE frame > 0",
)


def test_a_cache_edited_in_place_is_rebuilt(swept, tmp_path) -> None:
    # the cache's record (the recording's digest and its MAC) is left as it was: only the
    # tables change, as anyone who can write the recording's folder can do
    folder = tmp_path / "sweep"
    folder.mkdir()
    for f in [swept / "sweep.parquet", *swept.glob("c?.mcap")]:
        (folder / f.name).write_bytes(f.read_bytes())
    recordings = {f: f.read_bytes() for f in folder.glob("c?.mcap")}
    cache = tmp_path / "cache"
    run = folder / "c1.mcap"
    rc, honest, err, _ = _query(run, SUM_SQL, tmp_path, cache)
    assert rc == 0 and "building the query cache" in err, err
    rc, honest_all, err, _ = _query(folder, SUM_SQL, tmp_path, cache)
    assert rc == 0 and "building the sweep's query cache" in err, err
    for edit in EDITS:
        for db in (folder / "c1.duckdb", folder / "sweep.duckdb"):
            with duckdb.connect(str(db)) as con:
                con.execute(edit)
                assert con.execute("SELECT count(*) FROM tsim_cache.info").fetchone()[0] > 0
        rc, out, err, _ = _query(run, SUM_SQL, tmp_path, cache)
        assert rc == 0 and "building the query cache" in err and out == honest, (edit, err)
        rc, out, err, _ = _query(folder, SUM_SQL, tmp_path, cache)
        assert rc == 0 and "building the sweep's query cache" in err and out == honest_all, (edit, err)
    # no seal is no seal either
    with duckdb.connect(str(folder / "sweep.duckdb")) as con:
        con.execute(EDITS[0])
    (folder / "sweep.duckdb.mac").unlink()
    rc, out, err, _ = _query(folder, SUM_SQL, tmp_path, cache)
    assert rc == 0 and "building the sweep's query cache" in err and out == honest_all, err
    # untouched, the caches answer without a rebuild
    rc, out, err, _ = _query(folder, SUM_SQL, tmp_path, cache)
    assert rc == 0 and "building" not in err and out == honest_all, err
    assert {f: f.read_bytes() for f in folder.glob("c?.mcap")} == recordings


# ---------------------------------------------------------------------------- 7. Ctrl-C
# Ctrl-C lands at a moment of the main process's choosing: here KeyboardInterrupt is raised at
# that moment (in place of the signal, whose timing would race the cases), the cases recorded
# by a real LocalCluster of one single-threaded worker.
def _complete(mcap: Path) -> bool:
    from tsim.record.recorder import unfinished

    return mcap.is_file() and unfinished(mcap) is None


def _stopped_sweep(tmp_path: Path, monkeypatch, capsys, where: str) -> tuple[int, str, dict]:
    import distributed

    from tsim.cli import main

    cases = "".join(f'[[case]]\nname = "c{i}"\n"structure.block.max" = {h}\n' for i, h in enumerate(HEIGHTS))
    sweep = _sweep_file(tmp_path, cases)
    out = tmp_path / "out"
    if where == "closing":  # every case reported, then Ctrl-C while the client closes
        real = distributed.Client.close

        def close(self, *a, **k):
            real(self, *a, **k)
            raise KeyboardInterrupt

        monkeypatch.setattr(distributed.Client, "close", close)
    else:  # mid-sweep: c0's recording complete on disk, its result not yet collected

        def stop():
            import time

            deadline = time.monotonic() + 300
            while not _complete(out / "c0.mcap"):
                assert time.monotonic() < deadline
                time.sleep(0.05)
            raise KeyboardInterrupt

        class as_completed:  # noqa: N801 - stands in for distributed's
            def __init__(self, futures, *a, **k) -> None:
                pass

            def __getattr__(self, name):  # whatever the sweep's loop asks it first (is_empty, ...)
                stop()

            def __iter__(self):
                stop()

        monkeypatch.setattr(distributed, "as_completed", as_completed)
    monkeypatch.setenv("NUMBA_NUM_THREADS", "1")
    rc = main(["sweep", str(sweep), "-o", str(out), *SWEEP])
    err = capsys.readouterr().err
    pq = out / "sweep.parquet"
    table = {}
    if pq.is_file():
        got = duckdb.execute("SELECT run, status, ran, frames, message FROM read_parquet(?)", [str(pq)])
        table = {r[0]: r[1:] for r in got.fetchall()}
    return rc, err, table


def test_ctrl_c_after_the_cases_still_writes_the_table_it_names(tmp_path, monkeypatch, capsys) -> None:
    rc, err, table = _stopped_sweep(tmp_path, monkeypatch, capsys, "closing")
    assert rc == 130 and "Traceback" not in err, err
    assert f"their table in {tmp_path / 'out' / 'sweep.parquet'}" in err
    assert {k: v[:2] for k, v in table.items()} == {"c0": ("complete", True), "c1": ("complete", True)}


def test_ctrl_c_mid_sweep_puts_what_is_on_disk_in_the_table(tmp_path, monkeypatch, capsys) -> None:
    from tsim.record.reader import RunReader

    rc, err, table = _stopped_sweep(tmp_path, monkeypatch, capsys, "mid")
    assert rc == 130 and "Traceback" not in err, err
    out = tmp_path / "out"
    # c0 finished (its recording complete, its result never collected): complete, with its frames
    with RunReader(out / "c0.mcap") as r:
        assert table["c0"][:3] == ("complete", True, r.frame_count) and r.frame_count == 3
    assert "its recording is complete" in table["c0"][3]
    # c1: whatever its worker left when the cluster closed: nothing, or the frames it finished
    if (out / "c1.mcap").is_file():
        with RunReader(out / "c1.mcap") as r:
            assert table["c1"][2] == r.frame_count
            assert table["c1"][0] == ("complete" if _complete(out / "c1.mcap") else "interrupted")
    else:
        assert table["c1"][0] == "failed" and "not run" in table["c1"][3]


def test_a_run_named_sweep_in_a_table_from_elsewhere_is_left_out_of_the_query(swept, tmp_path) -> None:
    # its cache would be sweep.duckdb, the sweep's own: each rebuilt over the other every query
    folder = tmp_path / "shipped"
    renamed = "SELECT * REPLACE (CASE run WHEN 'c1' THEN 'sweep' ELSE run END AS run) FROM t"
    _forged_table(swept, folder, renamed)
    (folder / "c0.mcap").write_bytes((swept / "c0.mcap").read_bytes())
    (folder / "sweep.mcap").write_bytes((swept / "c1.mcap").read_bytes())
    cache = tmp_path / "cache"
    for _ in range(2):
        rc, out, err, _ = _query(folder, "SELECT DISTINCT run FROM frames", tmp_path, cache)
        assert rc == 0 and "run 'sweep' left out" in err and out.splitlines()[1:] == ["c0"], err
    assert "building" not in err  # the second query answered from the caches of the first
