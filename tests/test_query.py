"""tsim query and compare: SQL equals numpy on the raw frames; queries are read-only; compare's math."""

# Two ~1k-particle dam breaks (16 frames, one numba thread) run up a beach mesh ("terrain") to a
# box "block": A without, B with a "seawall" in front (about 3 s for both).

import csv
import io
import json
import os
from pathlib import Path

import duckdb
import numba
import numpy as np
import pytest
import trimesh
from scenes import box_table, crate_run, scene_tables

from tsim.analyze import compare as C
from tsim.analyze import query as Q
from tsim.analyze.histories import FORCES_SCHEMA, GAUGES_SCHEMA
from tsim.cli import main
from tsim.record.reader import RunReader
from tsim.record.recorder import record
from tsim.sim.scene import parse_scene

FRAMES = 16


def _beach(path: Path, n: int = 16, length: float = 0.8, width: float = 0.2) -> None:
    """Open heightfield: flat for x < 0.3, then rising at 12% (2 n 4 triangles)."""
    xs, ys = np.linspace(0, length, n + 1), np.linspace(0, width, 5)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    v = np.stack([gx.ravel(), gy.ravel(), (np.clip(gx - 0.3, 0, None) * 0.12).ravel()], axis=1)
    m = len(ys)
    faces = [[i * m + j, (i + 1) * m + j, (i + 1) * m + j + 1] for i in range(n) for j in range(m - 1)]
    faces += [[i * m + j, (i + 1) * m + j + 1, i * m + j + 1] for i in range(n) for j in range(m - 1)]
    trimesh.Trimesh(v, np.array(faces), process=False).export(path)


def _tables(beach: Path, seawall: bool) -> dict:
    structures = [box_table("block", (0.6, 0.06, 0.0), (0.68, 0.14, 0.12))]
    if seawall:
        structures.insert(0, box_table("seawall", (0.38, 0.0, 0.0), (0.42, 0.2, 0.1)))
    return scene_tables(
        "surge",
        duration=0.3,
        spacing=0.025,
        domain=((0, 0, 0), (0.8, 0.2, 0.4)),
        water=[((0, 0, 0), (0.25, 0.2, 0.25))],
        terrain={"mesh": str(beach)},
        structure=structures,
    )


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    n = numba.get_num_threads()
    folder = tmp_path_factory.mktemp("query")
    _beach(folder / "beach.obj")
    out = {}
    try:
        for name, seawall in (("a", False), ("b", True)):
            r = record(
                parse_scene(_tables(folder / "beach.obj", seawall)),
                out=folder / f"{name}.mcap",
                rerun="off",
                frames=FRAMES,
                progress=False,
                threads=1,
            )
            assert r.status == "complete" and r.frames == FRAMES
            out[name] = r.mcap_path
    finally:
        numba.set_num_threads(n)
    return out


@pytest.fixture(scope="module")
def raw(runs) -> dict[str, dict]:
    """Per run, every frame's contacts straight from RunReader (no DuckDB): the reference."""
    out = {}
    for name, path in runs.items():
        with RunReader(path) as run:
            frames = list(run.frames())
            ids = {s.name: s.id for s in run.surfaces}
            interval = float(run.metadata.time.frame_interval)
        cat = {
            k: np.concatenate([getattr(f.contacts, k) for f in frames])
            for k in ("t", "point", "impulse", "surface", "face", "count")
        }
        cat["frame"] = np.concatenate([np.full(f.contacts.n, f.index) for f in frames])
        out[name] = {"frames": frames, "ids": ids, "interval": interval, **cat}
    return out


def _q(path: Path, sql: str) -> list[tuple]:
    return Q.query(path, sql).rows


def _snapshot(folder: Path) -> dict:
    return {p: (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")}


# ---------------------------------------------------------------------------- the tables
def test_tables_hold_every_record_stat_and_surface(runs, raw) -> None:
    r = raw["a"]
    n, sj, sx, sy, sz, scount, sframe = _q(
        runs["a"], "SELECT count(*), sum(j), sum(jx), sum(jy), sum(jz), sum(count), sum(frame) FROM contacts"
    )[0]
    assert n == len(r["t"]) > 100
    assert sj == pytest.approx(np.linalg.norm(r["impulse"], axis=1).sum(), rel=1e-12)
    assert [sx, sy, sz] == pytest.approx(r["impulse"].sum(axis=0), rel=1e-12, abs=1e-15)
    assert scount == r["count"].sum() and sframe == r["frame"].sum()
    stats = _q(
        runs["a"],
        "SELECT frame, t, steps, dt, particles, lost, kinetic_energy, max_speed, "
        "wall_time FROM frames ORDER BY frame",
    )
    assert stats == [
        (
            f.index,
            f.stats.t,
            f.stats.steps,
            f.stats.dt,
            f.stats.particles,
            f.stats.lost,
            f.stats.kinetic_energy,
            f.stats.max_speed,
            f.stats.wall_time,
        )
        for f in r["frames"]
    ]
    assert _q(runs["b"], "SELECT id, name, kind FROM surfaces ORDER BY id") == [
        (0, "walls", "walls"),
        (1, "terrain", "terrain"),
        (2, "seawall", "structure"),
        (3, "block", "structure"),
    ]
    # `surface` is the name of `surface_id`, on every row
    assert (
        _q(
            runs["b"],
            "SELECT count(*) FROM contacts c JOIN surfaces s ON s.id = c.surface_id "
            "WHERE s.name <> c.surface",
        )[0][0]
        == 0
    )


def test_first_arrival_at_a_building(runs, raw) -> None:
    r = raw["a"]
    rows = _q(
        runs["a"], "SELECT surface, min(t) AS first_t FROM contacts WHERE surface = 'block' GROUP BY surface"
    )
    hit = r["surface"] == r["ids"]["block"]
    assert hit.any()
    assert rows == [("block", r["t"][hit].min())]


def test_peak_impulse_in_a_box_and_a_time_window(runs, raw) -> None:
    r = raw["a"]
    rows = _q(
        runs["a"],
        "SELECT frame, sum(j) AS impulse FROM contacts WHERE x BETWEEN 0.55 AND 0.7 "
        "AND z < 0.1 AND t BETWEEN 0.2 AND 0.3 GROUP BY frame ORDER BY impulse DESC LIMIT 1",
    )
    x = r["point"]
    sel = (x[:, 0] >= 0.55) & (x[:, 0] <= 0.7) & (x[:, 2] < 0.1) & (r["t"] >= 0.2) & (r["t"] <= 0.3)
    j = np.linalg.norm(r["impulse"], axis=1)
    per = {f: j[sel & (r["frame"] == f)].sum() for f in np.unique(r["frame"][sel])}
    assert len(per) >= 2
    best = max(per, key=per.get)
    assert rows[0][0] == best and rows[0][1] == pytest.approx(per[best], rel=1e-12)


def test_which_faces_of_the_seawall_took_the_most(runs, raw) -> None:
    r = raw["b"]
    rows = _q(
        runs["b"],
        "SELECT face, sqrt(sum(jx)^2 + sum(jy)^2 + sum(jz)^2) AS impulse, sum(j) AS "
        "sum_j FROM contacts WHERE surface = 'seawall' GROUP BY face ORDER BY impulse DESC",
    )
    sel = r["surface"] == r["ids"]["seawall"]
    want = {}
    for f in np.unique(r["face"][sel]):
        jj = r["impulse"][sel & (r["face"] == f)]
        want[int(f)] = (np.linalg.norm(jj.sum(axis=0)), np.linalg.norm(jj, axis=1).sum())
    assert len(want) >= 2 and [row[0] for row in rows] == sorted(want, key=lambda f: -want[f][0])
    for face, imp, sum_j in rows:
        assert (imp, sum_j) == pytest.approx(want[face], rel=1e-12)


def test_impulse_per_frame_per_surface(runs, raw) -> None:
    r = raw["b"]
    rows = _q(
        runs["b"],
        "SELECT frame, surface, sum(jx), sum(jy), sum(jz) FROM contacts "
        "GROUP BY frame, surface ORDER BY frame, surface",
    )
    names = {i: n for n, i in r["ids"].items()}
    want = {}
    for f in r["frames"]:
        tot = f.contacts.total_by_surface(len(names))
        for sid in np.unique(f.contacts.surface):
            want[(f.index, names[int(sid)])] = tot[sid]
    assert [row[:2] for row in rows] == sorted(want)
    for frame, surface, *j in rows:
        assert j == pytest.approx(want[(frame, surface)], rel=1e-12, abs=1e-15)


def test_parquet_and_the_cache_hold_the_same_contacts_table(runs, tmp_path) -> None:
    # contacts.parquet (tsim analyze, from whole frames) and the query cache (from the /contacts
    # and /stats messages alone) are one table: the same columns, types and rows, in log order
    from tsim.analyze.contacts_table import COLUMNS
    from tsim.analyze.pipeline import analyze

    parquet = analyze(runs["b"], out_dir=tmp_path / "b", render=False).files["parquet"]
    cache, _ = Q.ensure_cache(runs["b"])
    with duckdb.connect() as con:
        in_parquet = con.execute(f"DESCRIBE SELECT * FROM '{parquet}'").fetchall()
        parquet_rows = con.execute(f"SELECT * FROM '{parquet}'").fetchall()
    with Q.connect_read_only(cache) as con:
        in_cache = con.execute("DESCRIBE contacts").fetchall()
        cache_rows = con.execute("SELECT * FROM contacts").fetchall()
    assert [c[0] for c in in_parquet] == [c[0] for c in in_cache] == list(COLUMNS)
    assert [c[1] for c in in_parquet] == [c[1] for c in in_cache]
    assert len(cache_rows) > 100 and parquet_rows == cache_rows


# ---------------------------------------------------------------------------- read-only
@pytest.mark.parametrize(
    "sql, says",
    [
        ("COPY contacts TO '{target}'", "Permission Error"),
        ("COPY (SELECT 1) TO '/tmp/x.csv'", "Permission Error"),
        ("EXPORT DATABASE '{dir}'", "Permission Error"),
        ("INSTALL httpfs", "Permission Error"),
        ("LOAD httpfs", "Permission Error"),
        ("ATTACH '{target}' AS other", "Permission Error"),
        ("SELECT * FROM read_csv('/etc/passwd')", "Permission Error"),
        ("SELECT * FROM read_text('/etc/hostname')", "Permission Error"),
        ("SELECT * FROM 'https://example.com/x.parquet'", "Permission Error"),
        ("SET enable_external_access = true", "locked"),
        ("SET temp_directory = '{dir}'", "locked"),
        ("CREATE TABLE x AS SELECT 1", "read-only"),
        ("DELETE FROM contacts", "read-only"),
    ],
)
def test_a_query_cannot_write_or_reach_out(runs, tmp_path, capsys, sql, says) -> None:
    folder = runs["a"].parent
    assert main(["query", str(runs["a"]), "SELECT 1"]) == 0  # the cache exists
    capsys.readouterr()
    before, before_tmp = _snapshot(folder), os.path.exists("/tmp/x.csv")
    target = tmp_path / "x.out"
    assert main(["query", str(runs["a"]), sql.format(target=target, dir=tmp_path / "d")]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    assert cap.err.startswith("tsim: error: query: ") and says in cap.err, cap.err
    assert _snapshot(folder) == before
    assert list(tmp_path.iterdir()) == [] and os.path.exists("/tmp/x.csv") == before_tmp


def test_the_settings_are_locked_off(runs) -> None:
    rows = dict(
        _q(
            runs["a"],
            "SELECT name, value FROM duckdb_settings() WHERE name IN "
            "('enable_external_access', 'lock_configuration', 'access_mode', "
            "'autoinstall_known_extensions', 'python_enable_replacements')",
        )
    )
    assert rows == {
        "enable_external_access": "false",
        "lock_configuration": "true",
        "access_mode": "read_only",
        "autoinstall_known_extensions": "false",
        "python_enable_replacements": "false",
    }


# ---------------------------------------------------------------------------- output and errors
SQL = (
    "SELECT surface, count(*) AS n, min(t) AS first_t, sum(j) AS sum_j FROM contacts "
    "GROUP BY surface ORDER BY n"
)


def test_text_csv_and_json_output(runs, capsys) -> None:
    want = _q(runs["b"], SQL)
    assert main(["query", str(runs["b"]), SQL]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["surface", "n", "first_t", "sum_j"] and set(lines[1]) == {"-", " "}
    assert lines[-1] == f"({len(want)} rows)" and len(lines) == len(want) + 3
    assert len({len(line) for line in lines[1:-1]}) == 1  # aligned: numbers right-justified
    assert [line.split()[0] for line in lines[2:-1]] == [w[0] for w in want]

    assert main(["query", str(runs["b"]), SQL, "--csv"]) == 0
    rows = list(csv.reader(io.StringIO(capsys.readouterr().out)))
    assert rows[0] == ["surface", "n", "first_t", "sum_j"]
    assert [(s, int(n), float(t), float(j)) for s, n, t, j in rows[1:]] == want  # full precision

    assert main(["query", str(runs["b"]), SQL, "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got == [dict(zip(["surface", "n", "first_t", "sum_j"], w, strict=True)) for w in want]

    assert main(["query", str(runs["b"]), "SELECT * FROM contacts WHERE false", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == []


@pytest.mark.parametrize(
    "sql, says",
    [
        ("SELEC 1", "Parser Error"),
        ("SELECT nope FROM contacts", 'column "nope" not found'),
        ("SELECT * FROM particles", "Table with name particles does not exist"),
        ("SELECT 1 / 0::INTEGER + 'x'::INTEGER", "Conversion Error"),
        ("  ", "empty query"),
    ],
)
def test_bad_sql_is_a_clear_error_with_exit_2(runs, capsys, sql, says) -> None:
    assert main(["query", str(runs["a"]), sql]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.startswith("tsim: error: query: ") and says in cap.err, cap.err


def test_not_a_recording_is_exit_2(tmp_path, capsys) -> None:
    assert main(["query", str(tmp_path / "missing.mcap"), "SELECT 1"]) == 2
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "junk.mcap").write_bytes(b"not mcap")
    assert main(["query", str(tmp_path / "junk.mcap"), "SELECT 1"]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    assert not (tmp_path / "junk.duckdb").exists()


def test_the_cache_is_built_once_and_rebuilt_when_stale(runs, tmp_path, capsys, monkeypatch) -> None:
    mcap = tmp_path / "run.mcap"
    mcap.write_bytes(runs["a"].read_bytes())
    assert main(["query", str(mcap), "SELECT count(*) FROM contacts"]) == 0
    first = capsys.readouterr()
    assert "building the query cache" in first.err and (tmp_path / "run.duckdb").is_file()
    assert main(["query", str(mcap), "SELECT count(*) FROM contacts"]) == 0
    again = capsys.readouterr()
    assert again.err == "" and again.out == first.out
    st = mcap.stat()
    os.utime(mcap, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # touched: the same content
    assert main(["query", str(mcap), "SELECT count(*) FROM contacts"]) == 0
    assert capsys.readouterr().err == ""  # the cache is keyed by content, not by timestamps
    mcap.write_bytes(runs["b"].read_bytes())  # another recording under the same name
    assert main(["query", str(mcap), "SELECT count(*) FROM contacts"]) == 0
    assert "building the query cache" in capsys.readouterr().err
    # a file of the user's where the cache would go is left alone: the cache goes elsewhere
    other = tmp_path / "other.mcap"
    other.write_bytes(runs["a"].read_bytes())
    (tmp_path / "other.duckdb").write_text("mine")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert main(["query", str(other), "SELECT count(*) FROM contacts"]) == 0
    assert capsys.readouterr().out == first.out
    assert (tmp_path / "other.duckdb").read_text() == "mine"
    assert len(list((tmp_path / "cache" / "tsim" / "query").glob("other-*.duckdb"))) == 1
    assert not [p for p in tmp_path.rglob("*.tmp")]


def test_an_unfinished_recording_is_read_to_its_last_complete_frame(runs, tmp_path, capsys) -> None:
    cut = tmp_path / "cut.mcap"
    data = runs["a"].read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])  # as if the writer was killed
    with pytest.warns(Warning), RunReader(cut) as run:
        n, frames = run.frame_count, list(run.frames())
    assert 0 < n < FRAMES
    assert main(["query", str(cut), "SELECT count(*), max(frame) FROM frames", "--csv"]) == 0
    cap = capsys.readouterr()
    assert cap.out.splitlines()[1] == f"{n},{frames[-1].index}"
    assert "tsim: warning: " in cap.err and "unfinished recording" in cap.err
    assert _q(cut, "SELECT count(*) FROM contacts")[0][0] == sum(f.contacts.n for f in frames)


# ---------------------------------------------------------------------------- compare
def _totals(r: dict, name: str) -> dict:
    sel = r["surface"] == r["ids"][name]
    j = r["impulse"][sel]
    per_frame = [np.linalg.norm(j[r["frame"][sel] == f.index].sum(axis=0)) for f in r["frames"]]
    hit = sel & (r["count"] > 0)
    return {
        "total_impulse": np.linalg.norm(j.sum(axis=0)),
        "sum_abs_impulse": np.linalg.norm(j, axis=1).sum(),
        "peak_force": max(per_frame) / r["interval"],
        "first_contact": r["t"][hit].min() if hit.any() else None,
    }


def test_compare_totals_and_reductions(runs, raw, tmp_path, capsys) -> None:
    assert main(["compare", str(runs["a"]), str(runs["b"]), "-o", str(tmp_path / "cmp")]) == 0
    out = capsys.readouterr().out
    result = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    by = {s["surface"]: s for s in result["surfaces"]}
    assert list(by) == ["walls", "terrain", "block", "seawall"]
    for name in ("walls", "terrain", "block"):
        a, b = _totals(raw["a"], name), _totals(raw["b"], name)
        for m in C.METRICS:
            assert by[name]["a"][m] == pytest.approx(a[m], rel=1e-9)
            assert by[name]["b"][m] == pytest.approx(b[m], rel=1e-9, abs=1e-12)
            red = by[name]["reduction_percent"][m]
            assert red == pytest.approx(100 * (a[m] - b[m]) / a[m], rel=1e-9)
        assert by[name]["a"]["first_contact"] == a["first_contact"]
        assert by[name]["b"]["first_contact"] == b["first_contact"]
    # the seawall shelters the block entirely in this short run: 100% less
    assert by["block"]["b"]["total_impulse"] == 0
    assert by["block"]["reduction_percent"] == {m: 100 for m in C.METRICS}
    assert by["seawall"]["a"] is None and by["seawall"]["b"]["total_impulse"] > 0
    assert by["seawall"]["reduction_percent"] == {m: None for m in C.METRICS}
    seawall_line = next(line for line in out.splitlines() if line.startswith("seawall"))
    assert seawall_line.split()[1] == "-" and seawall_line.split()[3] == "-"
    rows = {r["surface"]: r for r in csv.DictReader(open(tmp_path / "cmp" / "compare.csv"))}
    assert (
        rows["seawall"]["a_total_impulse"] == ""
        and float(rows["seawall"]["b_total_impulse"]) == by["seawall"]["b"]["total_impulse"]
    )
    assert (
        float(rows["walls"]["sum_abs_impulse_reduction_percent"])
        == by["walls"]["reduction_percent"]["sum_abs_impulse"]
    )


def test_compare_agrees_with_the_summary(runs, tmp_path) -> None:
    # one computation of the totals (analyze.summary.SurfaceImpulse, stored in the query cache for
    # compare): compare's numbers are summary.json's to the last bit
    from tsim.analyze import summary

    rows, _ = C.compare(runs["a"], runs["b"], tmp_path, err=io.StringIO())
    for run, key in ((runs["a"], "a"), (runs["b"], "b")):
        with RunReader(run) as reader:
            s = summary.summarize(reader)["surfaces"]
        for r in rows:
            t = getattr(r, key)
            if t is None:
                continue
            d = s[r.surface]
            assert (t.records, t.total_impulse, t.sum_abs_impulse, t.peak_force) == (
                d["records"],
                d["impulse_magnitude"],
                d["sum_abs_impulse"],
                d["peak_force"],
            )
            assert (t.peak_force_t, t.first_contact) == (d["peak_force_time"], d["first_contact_time"])


def test_difference_heatmap_on_the_shared_terrain(runs, raw, tmp_path) -> None:
    import pyvista as pv

    _, result = C.compare(runs["a"], runs["b"], tmp_path, err=io.StringIO())
    d = result["difference"]
    assert d["written"] and d["faces"] == 128
    poly = pv.read(tmp_path / "difference.vtp")
    assert poly.n_cells == 128
    per_face = {}
    for name, r in raw.items():
        sel = r["surface"] == r["ids"]["terrain"]
        j = np.zeros((128, 3))
        np.add.at(j, r["face"][sel], r["impulse"][sel])
        per_face[name] = np.linalg.norm(j, axis=1)
    a, b = np.asarray(poly.cell_data["impulse_a"]), np.asarray(poly.cell_data["impulse_b"])
    assert a == pytest.approx(per_face["a"], rel=1e-9, abs=1e-15)
    assert b == pytest.approx(per_face["b"], rel=1e-9, abs=1e-15)
    assert np.asarray(poly.cell_data["difference"]) == pytest.approx(b - a, abs=1e-15)
    assert d["sum_difference"] == pytest.approx((b - a).sum(), rel=1e-9)
    # the faces' impulse adds up to the terrain's total in compare.json (its sum |J| is |sum J| here:
    # every terrain record pushes the same way, up the beach)
    assert np.asarray(poly.cell_data["impulse_vector_a"]).sum(axis=0) == pytest.approx(
        raw["a"]["impulse"][raw["a"]["surface"] == raw["a"]["ids"]["terrain"]].sum(axis=0), rel=1e-9
    )
    assert (b - a).min() < 0 < (b - a).max()
    assert (tmp_path / "difference.png").stat().st_size > 10_000
    # both runs' whole heatmaps side by side (the paper's Fig. 3), one image of two equal panels
    import matplotlib.image

    # and again with the camera on the structures (the block; and the seawall of run B)
    assert result["heatmaps"] == {
        "written": True,
        "png": str(tmp_path / "heatmaps.png"),
        "structures_png": str(tmp_path / "heatmaps_structures.png"),
    }
    whole = matplotlib.image.imread(tmp_path / "heatmaps.png")
    for name in ("heatmaps.png", "heatmaps_structures.png"):
        img = matplotlib.image.imread(tmp_path / name)
        assert img.shape[1] == 2 * 1400 and img.shape[0] == 1000
        left, right = img[:, :1400, :3], img[:, 1400:, :3]
        assert left.std() > 0.05 and right.std() > 0.05 and np.abs(left - right).mean() > 1e-3
    assert np.abs(img[..., :3] - whole[..., :3]).mean() > 1e-2  # a different view


def test_compare_a_run_with_itself_and_meshes_that_differ(runs, tmp_path) -> None:
    rows, result = C.compare(runs["a"], runs["a"], tmp_path, err=io.StringIO())
    assert all(r.reduction(m) in (0, None) for r in rows for m in C.METRICS)
    assert result["difference"]["max_abs_difference"] == 0
    box = trimesh.creation.box()
    moved = trimesh.Trimesh(box.vertices + [0, 0, 2e-9], box.faces, process=False)
    nearly = trimesh.Trimesh(box.vertices + [0, 0, 5e-10], box.faces, process=False)
    assert C.same_mesh(box, box.copy()) is None and C.same_mesh(box, nearly) is None
    assert "bounds differ" in C.same_mesh(box, moved)
    assert "vertex counts differ" in C.same_mesh(box, trimesh.creation.icosphere())


def test_compare_bad_input_is_exit_2(runs, tmp_path, capsys) -> None:
    assert main(["compare", str(runs["a"]), str(tmp_path / "missing.mcap"), "-o", str(tmp_path)]) == 2
    assert "tsim: error: compare:" in capsys.readouterr().err


# ---------------------------------------------------------------------------- bodies, forces, gauges
# A floating crate thrown with the water at a low wall (tests/scenes.py crate_run): the crate
# strikes the wall from frame 4 of 8 (debris impact); a level gauge in the tank and a pressure
# sensor on the wall's seaward face. About 1 s.
CRATE_FRAMES = 8


@pytest.fixture(scope="module")
def crate(tmp_path_factory) -> Path:
    n = numba.get_num_threads()
    tables = {
        **crate_run("crate", wall_x=(0.45, 0.5), velocity=(1.5, 0, 0)),
        "gauge": [{"name": "G1", "at": [0.2, 0.1]}, {"name": "P1", "at": [0.45, 0.1, 0.05]}],
    }
    try:
        r = record(
            parse_scene(tables),
            out=tmp_path_factory.mktemp("crate") / "crate.mcap",
            rerun="off",
            frames=CRATE_FRAMES,
            progress=False,
            threads=1,
        )
    finally:
        numba.set_num_threads(n)
    assert r.status == "complete" and r.frames == CRATE_FRAMES
    return r.mcap_path


@pytest.fixture(scope="module")
def crate_frames(crate) -> tuple[dict[int, str], list]:
    with RunReader(crate) as run:
        return {s.id: s.name for s in run.surfaces}, list(run.frames())


def test_rigid_contacts_answer_which_body_hit_which_structure(crate, crate_frames) -> None:
    names, frames = crate_frames
    want = []
    for f in frames:
        rc = f.rigid_contacts
        mag = np.linalg.norm(rc.impulse, axis=1)  # |J| as the table computes it, to the bit
        for k in range(len(rc.t)):
            a, b = names[int(rc.body_a[k])], names[int(rc.body_b[k])]
            j = [*rc.impulse[k].tolist(), float(mag[k])]
            want.append((f.index, float(rc.t[k]), a, b, *rc.point[k].tolist(), *rc.normal[k].tolist(), *j))
    got = _q(crate, "SELECT frame, t, body, other, x, y, z, nx, ny, nz, jx, jy, jz, j FROM rigid_contacts")
    assert got == want  # every contact point, in log order, the names looked up
    # debris impacts by body pair: who hit which structure, first when, and how hard
    rows = _q(
        crate,
        "SELECT body, other, min(t) AS first_t, sum(j) AS sum_j, max(j) AS max_j FROM rigid_contacts r "
        "JOIN surfaces s ON s.name = r.other WHERE s.kind = 'structure' GROUP BY body, other",
    )
    hit = [w for w in want if w[3] == "wall"]
    assert hit, "the crate must touch the wall in this scene"
    first, sum_j, max_j = min(w[1] for w in hit), sum(w[-1] for w in hit), max(w[-1] for w in hit)
    assert rows == [
        ("crate", "wall", first, pytest.approx(sum_j, rel=1e-12), max_j)
    ]  # 1e-12: summation order
    # the pair's impulse per step over the step is the wall's contact force in the force history
    # (every step a sample; the crate is the only body): equal to round-off
    rows = _q(
        crate,
        "SELECT f.t, f.contact_fx, f.contact_fy, f.contact_fz, -sum(r.jx) / any_value(f.duration), "
        "-sum(r.jy) / any_value(f.duration), -sum(r.jz) / any_value(f.duration) FROM forces f "
        "JOIN rigid_contacts r ON r.t = f.t AND r.other = f.surface AND r.body = 'crate' "
        "WHERE f.surface = 'wall' GROUP BY ALL ORDER BY f.t",
    )
    assert len(rows) == len({w[1] for w in hit})
    for row in rows:
        # 1e-9: the same impulses summed in another order, divided by the same duration
        assert row[1:4] == pytest.approx(row[4:7], rel=1e-9, abs=1e-9 * max(1.0, abs(row[1])))


def test_forces_and_gauges_tables_hold_every_sample(crate, crate_frames) -> None:
    names, frames = crate_frames
    cols = [
        r[0]
        for r in _q(crate, "SELECT column_name FROM information_schema.columns WHERE table_name = 'forces'")
    ]
    assert cols == [n for n, _ in FORCES_SCHEMA]
    cols = [
        r[0]
        for r in _q(crate, "SELECT column_name FROM information_schema.columns WHERE table_name = 'gauges'")
    ]
    assert cols == [n for n, _ in GAUGES_SCHEMA]
    samples = sum(f.forces.n for f in frames)
    assert _q(crate, "SELECT count(*), count(DISTINCT t) FROM forces") == [(samples * len(names), samples)]
    rows = _q(
        crate,
        "SELECT surface, kind, sum(fx * duration), sum(fy * duration), sum(fz * duration), max(frame) "
        "FROM forces GROUP BY ALL ORDER BY surface",
    )
    for surface, kind, jx, jy, jz, last in rows:
        sid = next(i for i, n in names.items() if n == surface)
        logged = sum(f.contacts.impulse[f.contacts.surface == sid].sum(axis=0) for f in frames)
        scale = sum(
            (np.linalg.norm(f.forces.force[:, sid], axis=1) * f.forces.duration).sum() for f in frames
        )
        # the history integrates to the impulse log to round-off (see tests/test_analyze.py)
        np.testing.assert_allclose([jx, jy, jz], logged, rtol=0, atol=1e-9 * scale)
        assert last == CRATE_FRAMES - 1 and kind in ("walls", "structure", "body")
    # the gauges: one row per sample, NULL where a gauge does not read the value
    n = sum(f.gauges.n for f in frames)
    assert _q(crate, "SELECT count(*) FROM gauges") == [(n,)]
    assert _q(
        crate,
        "SELECT gauge, kind, count(level), count(pressure), count(momentum_flux), count(*) FROM gauges "
        "GROUP BY ALL ORDER BY gauge",
    ) == [("G1", "level", n // 2, 0, n // 2, n // 2), ("P1", "point", 0, n // 2, 0, n // 2)]
    want = np.concatenate([f.gauges.pressure[f.gauges.gauge == 1] for f in frames])
    got = [r[0] for r in _q(crate, "SELECT pressure FROM gauges WHERE gauge = 'P1' ORDER BY t")]
    assert got == want.tolist() and max(got) > 100.0  # the wall's face is struck


def test_the_sweep_cache_has_the_new_tables_by_run(crate, tmp_path) -> None:
    folder = tmp_path / "sweep"
    folder.mkdir()
    for r in ("c1", "c2"):
        (folder / f"{r}.mcap").write_bytes(crate.read_bytes())
    with duckdb.connect() as con:
        target = str(folder / "sweep.parquet").replace("'", "''")
        con.execute(f"COPY (SELECT * FROM (VALUES ('c1'), ('c2')) v(run)) TO '{target}' (FORMAT parquet)")
    path, _ = Q.ensure_sweep_cache(folder)
    with Q.connect_read_only(path) as con:
        for table in ("rigid_contacts", "forces", "gauges"):
            one = Q.execute(con, f"SELECT count(*) FROM {table} WHERE run = 'c1'").rows[0][0]
            assert one > 0 and Q.execute(con, f"SELECT count(*) FROM {table}").rows == [(2 * one,)], table
        rows = Q.execute(
            con, "SELECT run, body, other FROM rigid_contacts WHERE other = 'wall' GROUP BY ALL ORDER BY ALL"
        )
        assert rows.rows == [("c1", "crate", "wall"), ("c2", "crate", "wall")]


def test_a_forged_body_id_is_refused(crate, tmp_path, capsys) -> None:
    import forge

    from tsim.record.reader import packed_points

    rec = forge.load(crate)
    msg = next(m for m in rec.on("/rigid_contacts")[::-1] if len(m.data) > 100)

    def forged(c) -> None:
        pts = packed_points(c).copy()
        pts["body_b"] = 99
        c.data = pts.tobytes()

    forge.edit_cloud(rec, msg, forged)
    bad = forge.save(rec, tmp_path / "forged.mcap")
    assert main(["query", str(bad), "SELECT count(*) FROM rigid_contacts"]) == 2
    err = capsys.readouterr().err
    assert "/rigid_contacts" in err and "body_b 99 is not in the surface table" in err
    assert main(["analyze", str(bad), "-o", str(tmp_path / "out"), "--no-render", "-q"]) == 2
    assert "body_b 99 is not in the surface table" in capsys.readouterr().err
