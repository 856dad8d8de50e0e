"""Hostile inputs, second round (issue 24): values that overflow, sizes not bounded before work
starts, DEM files that break the parser, a corrupt chunk no command reads, and small ones (a
raster without a CRS, a CSV with a byte-order mark). Every recording is forged (tests/forge.py)
from one small real recording; every command is the real command line, tsim.cli.main, run in this
process where a refusal or a warning is checked, and as a `tsim` subprocess where its time or its
peak memory is (wait4: tests/test_hostile.py's tsim())."""

import json
import struct
import time
from pathlib import Path

import forge
import numba
import numpy as np
import pytest
import rasterio
from scenes import block_run, write_scene
from test_hostile import _flip, assert_clean_error, files_under, tsim

from tsim.record.recorder import record
from tsim.sim.scene import parse_scene


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """A 4-frame recording of ~420 particles running at a block: contacts, a force history on
    every step, a level gauge and a point gauge."""
    n = numba.get_num_threads()
    out = tmp_path_factory.mktemp("inputs") / "base.mcap"
    gauges = [{"name": "L1", "at": [0.06, 0.06]}, {"name": "P1", "at": [0.06, 0.06, 0.02]}]
    scene = parse_scene({**block_run("inputs", duration=0.1), "gauge": gauges})
    try:
        r = record(scene, out=out, rerun="off", frames=4, progress=False, threads=1)
    finally:
        numba.set_num_threads(n)
    assert r.status == "complete" and r.frames == 4
    return out


def _main(capsys, *args) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of the real command line, run in this process (the refusals
    and warnings here need no subprocess: the ones about memory use tsim())."""
    from tsim.cli import main

    capsys.readouterr()
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def _analyze(capsys, f: Path, tmp_path: Path, *extra) -> tuple[int, str, str]:
    return _main(capsys, "analyze", f, "-o", tmp_path / "out", "--no-render", "-q", *extra)


def _json_strict(path: Path):
    """A JSON file read as RFC 8259 has it: NaN and Infinity are not JSON."""

    def refuse(name):
        raise ValueError(f"{path.name} holds {name}")

    return json.loads(path.read_text(), parse_constant=refuse)


# ---------------------------------------------------------------------------- 1. overflow
def _sample(topic: str, k: int, edit):
    """Edit the k-th message of `topic` that has a value to edit."""

    def apply(rec):
        msgs = [m for m in rec.on(topic) if json.loads(m.data).get("surfaces", True)]
        forge.edit_json(msgs[k], edit)

    return apply


def _force_1e308(d):
    d["surfaces"][next(iter(d["surfaces"]))]["force"]["x"] = 1e308


def _time_1e300(d):
    d["t"] = 1e300


def _duration_1e300(d):
    d["duration"] = 1e300


def _level(v):
    def edit(d):
        d["gauges"]["L1"]["level"] = v

    return edit


def _contact_1e308(rec):
    def edit(c):
        from tsim.record.reader import packed_points

        pts = packed_points(c).copy()
        assert len(pts)  # the last frame's contacts: the water is on the block
        pts["jx"][0] = 1e308
        c.data = pts.tobytes()

    forge.edit_cloud(rec, rec.on("/contacts")[-1], edit)


OVERFLOW = {
    "contact": (_contact_1e308, ["/contacts", "'jx'", "1e+308", "1e+30"]),
    # the value, the field named, the limit named
    "force": (_sample("/forces", 3, _force_1e308), ["/forces", "'x'", "1e+308", "1e+30"]),
    "force_time": (_sample("/forces", 3, _time_1e300), ["/forces", "'t'", "1e+300", "log time"]),
    "force_duration": (_sample("/forces", 3, _duration_1e300), ["/forces", "'duration'", "1e+300"]),
    "gauge_high": (_sample("/gauges/level", 2, _level(1e308)), ["/gauges/level", "'level'", "1e+30"]),
    "gauge_low": (_sample("/gauges/level", 2, _level(-1e308)), ["/gauges/level", "'level'", "1e+30"]),
    "gauge_time": (_sample("/gauges/point", 2, _time_1e300), ["/gauges/point", "'t'", "log time"]),
}


@pytest.mark.parametrize("case", sorted(OVERFLOW))
def test_values_that_overflow_are_refused_naming_them(base, tmp_path, capsys, case) -> None:
    edit, fragments = OVERFLOW[case]
    rec = forge.load(base)
    edit(rec)
    f = forge.save(rec, tmp_path / "f.mcap")
    before = f.read_bytes()
    rc, out, err = _analyze(capsys, f, tmp_path)
    assert_clean_error(rc, err, *fragments)
    if case in (
        "force_time",
        "gauge_high",
        "contact",
    ):  # query reads the samples alone (RunReader.sample_frames)
        sql = "SELECT max(t) FROM forces"
        rc, out, err = _main(capsys, "query", f, sql, "--cache-dir", tmp_path / "c")
        assert_clean_error(rc, err, fragments[0])
    assert f.read_bytes() == before  # refused, never changed
    written = files_under(tmp_path) - {f}
    assert all({tmp_path / "out", tmp_path / "c"} & set(p.parents) for p in written), written


def test_summary_is_valid_json_and_a_failed_impulse_check_is_said(base, tmp_path, capsys) -> None:
    """A force sample that is large but bounded (1e20 N, under the limit) breaks the history's
    integral against the impulse log: analyze says so on stderr, naming the surface, and
    summary.json stays strict JSON with the check's failure in it."""

    def big(d):
        name = next(iter(d["surfaces"]))
        d["surfaces"][name]["force"]["x"] = 1e20

    rec = forge.load(base)
    _sample("/forces", 3, big)(rec)
    f = forge.save(rec, tmp_path / "f.mcap")
    rc, out, err = _analyze(capsys, f, tmp_path)
    assert rc == 0 and "Traceback" not in err, err
    assert "force history of" in err and "impulse log" in err, err
    summary = _json_strict(tmp_path / "out" / "summary.json")
    check = summary["force_history"]["impulse_check"]
    assert check["ok"] is False and check["failed"], check
    assert all(f"force history of {s}" in err for s in check["failed"]), err


# ---------------------------------------------------------------------------- 4. unread chunks
def test_a_corrupt_chunk_no_command_reads_is_reported(base, tmp_path, capsys) -> None:
    """A byte flipped in the first chunk, which holds the /scene topic alone (no frame reads
    it): analyze, query and view each check every chunk's CRC once, and say which topic is lost."""
    f = tmp_path / "f.mcap"
    f.write_bytes(base.read_bytes())  # tsim's own file: /scene has a chunk of its own
    _flip(f, 0)
    before = f.read_bytes()
    for args in (
        ["analyze", f, "-o", tmp_path / "out", "--no-render", "-q"],
        ["query", f, "SELECT count(*) FROM frames", "--csv", "--cache-dir", tmp_path / "c"],
        ["query", f, "SELECT count(*) FROM frames", "--csv", "--cache-dir", tmp_path / "c"],  # cached
        ["view", f, "--save", tmp_path / "x.rrd", "-q"],
    ):
        rc, out, err = _main(capsys, *args)
        assert rc == 0 and "Traceback" not in err, err
        assert "corrupt" in err and "/scene" in err and "CRC mismatch" in err, (args[0], err)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["analysed"]["frames"] == 4  # no frame was in that chunk: all analysed
    assert any("/scene" in w for w in summary["warnings"])
    (tmp_path / "strict").mkdir()
    rc, out, err = _analyze(capsys, f, tmp_path / "strict", "--strict")
    assert_clean_error(rc, err, "/scene", "--strict")
    assert f.read_bytes() == before


# ---------------------------------------------------------------------------- scenes refused
def _record(tmp_path: Path, scene: Path, capsys) -> tuple[int, str]:
    """`tsim record SCENE -o out/run.mcap` in this process (the refusals come before any step):
    (exit code, stderr). Asserts the refusal wrote nothing: no recording, no folder."""
    out = tmp_path / "out" / "run.mcap"
    rc, _, err = _main(capsys, "record", scene, "-o", out, "--rerun", "off", "--threads", "1", "-q")
    if rc == 2:
        assert not out.exists(), err
    return rc, err


def _tank(**tables) -> dict:
    """~420 particles in a 0.4 x 0.12 x 0.3 m tank (tests/scenes.block_run), with `tables`."""
    return {**block_run("refused", duration=0.1), **tables}


# ---------------------------------------------------------------------------- 2. sizes
def _huge_tiff(path: Path, n: int = 10**6, cell: float = 0.01) -> Path:
    """A classic TIFF of a few hundred bytes that declares an n x n float32 raster of `cell` m
    (EPSG:32633, one strip of no data): GDAL opens it; its cells are never there."""
    S, L, D = 3, 4, 12
    tags = []

    def add(tag, typ, vals):
        fmt = {S: "H", L: "I", D: "d"}[typ]
        tags.append((tag, typ, len(vals), struct.pack("<" + fmt * len(vals), *vals)))

    add(256, L, [n])  # width
    add(257, L, [n])  # height
    add(258, S, [32])  # bits per sample
    add(259, S, [1])  # no compression
    add(262, S, [1])  # black is zero
    add(273, L, [0])  # the strip's offset: set below
    add(277, S, [1])  # samples per pixel
    add(278, L, [n])  # rows per strip: one strip
    add(279, L, [16])  # its byte count
    add(339, S, [3])  # IEEE float
    add(33550, D, [cell, cell, 0.0])  # ModelPixelScale
    add(33922, D, [0, 0, 0, 500000.0, 4100000.0 + n * cell, 0])  # ModelTiepoint
    add(34735, S, [1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, 32633])  # GeoKeys
    extra_at = 8 + 2 + 12 * len(tags) + 4
    entries, extra = b"", b""
    for tag, typ, count, val in tags:
        if len(val) <= 4:
            entries += struct.pack("<HHI", tag, typ, count) + val.ljust(4, b"\0")
        else:
            entries += struct.pack("<HHII", tag, typ, count, extra_at + len(extra))
            extra += val
    strip = extra_at + len(extra)
    entries = entries.replace(struct.pack("<HHII", 273, L, 1, 0), struct.pack("<HHII", 273, L, 1, strip))
    path.write_bytes(b"II*\0" + struct.pack("<IH", 8, len(tags)) + entries + bytes(4) + extra + bytes(16))
    return path


def test_a_raster_declaring_10_to_the_12_cells_is_refused_before_reading(tmp_path) -> None:
    raster = _huge_tiff(tmp_path / "huge.tif")
    assert raster.stat().st_size < 500
    # 10^6 cells of 1 cm at 1:10 are 1 km of model; cell = 30 resamples it to 33 x 33 cells, few
    # faces: nothing but the window's own cell count stops the read of 10^12 cells
    tables = {**_tank(terrain={"dem": "huge.tif", "cell": 30.0})}
    tables["run"]["model_scale"] = 10
    scene = write_scene(tmp_path, tables)
    t0 = time.perf_counter()
    rc, out, err, _ = tsim(
        "record", scene, "-o", tmp_path / "out" / "run.mcap", "--rerun", "off", cwd=tmp_path, timeout=60
    )
    assert_clean_error(rc, err, "huge.tif", "1,000,000 x 1,000,000", "100,000,000", "MAX_RASTER_CELLS")
    assert time.perf_counter() - t0 < 30  # refused from the header (the unfixed read ran for hours)
    assert not (tmp_path / "out").exists()


def test_the_number_of_gauges_is_bounded(tmp_path, capsys) -> None:
    from tsim.sim.scene import MAX_GAUGES

    gauges = [{"name": f"G{i}", "at": [0.01 + 0.38 * i / MAX_GAUGES, 0.06]} for i in range(MAX_GAUGES + 1)]
    rc, err = _record(tmp_path, write_scene(tmp_path, _tank(gauge=gauges)), capsys)
    assert_clean_error(
        rc, err, "scene.toml", "gauge", f"{MAX_GAUGES + 1:,} [[gauge]] tables", f"{MAX_GAUGES:,}"
    )


def _paddle(tmp_path: Path, csv_text: str | None = None, rows: int | None = None) -> Path:
    """A flume with a [[wavemaker]] driven by motion.csv: `csv_text`, or `rows` rows of a slow
    stroke (written in pieces: the file is large, the test's memory is not)."""
    path = tmp_path / "motion.csv"
    if csv_text is not None:
        path.write_text(csv_text)
    else:
        with open(path, "w") as f:
            f.write("t,x\n")
            step = 1000
            for a in range(0, rows, step):
                f.write("".join(f"{k * 1e-6:.6f},{k * 1e-9:.9f}\n" for k in range(a, min(a + step, rows))))
    tables = {
        "run": {"name": "paddle", "duration": 0.1, "fps": 40},
        "fluid": {"spacing": 0.02},
        "domain": {"min": [0, 0, 0], "max": [0.4, 0.08, 0.15]},
        "water": [{"min": [0.05, 0, 0], "max": [0.4, 0.08, 0.06]}],
        "wavemaker": [{"name": "paddle", "x0": 0.05, "motion": "motion.csv"}],
    }
    return write_scene(tmp_path, tables)


# the peak of `tsim record` refusing the record at its 10^6-th row: 255 MB measured (298 MB running
# a record of 999,000 rows), the interpreter with numpy, numba, trimesh and pybullet, and the rows
# as floats; the unfixed reader held the file's lines and rows at once (1.34 GB for 3 million)
CSV_PEAK_LIMIT = 600_000_000


def test_a_paddle_record_of_3_million_rows_is_refused_while_read(tmp_path) -> None:
    from tsim.sim.wavemaker import MAX_MOTION_ROWS

    scene = _paddle(tmp_path, rows=3 * MAX_MOTION_ROWS)
    rc, out, err, peak = tsim(
        "record", scene, "-o", tmp_path / "out" / "run.mcap", "--rerun", "off", cwd=tmp_path
    )
    assert_clean_error(rc, err, "motion.csv", f"more than {MAX_MOTION_ROWS:,} data rows")
    assert 0 < peak < CSV_PEAK_LIMIT, peak
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "case",
    ["paddle", "inflow"],
)
def test_a_time_step_too_short_to_run_names_its_input(tmp_path, capsys, case) -> None:
    from tsim.sim.params import MAX_STEPS_PER_FRAME

    if case == "paddle":  # 1 cm in 1 ns: 1e7 m/s
        scene, key = _paddle(tmp_path, "t,x\n0,0\n1e-9,0.01\n"), "wavemaker[0].motion"
    else:
        tables = {
            "run": {"name": "inflow", "duration": 0.1, "fps": 20},
            "fluid": {"spacing": 0.02},
            "domain": {"min": [0, 0, 0], "max": [0.6, 0.1, 0.15], "walls": ["y-", "y+", "floor"]},
            "inflow": [{"face": "x-", "depth": 0.04, "velocity": 1e8}],
        }
        scene, key = write_scene(tmp_path, tables), "inflow[0].velocity"
    rc, err = _record(tmp_path, scene, capsys)
    assert_clean_error(rc, err, "scene.toml", key, f"{MAX_STEPS_PER_FRAME:,}", "MAX_STEPS_PER_FRAME")


# ---------------------------------------------------------------------------- 3. DEM files
def _dem_scene(tmp_path: Path, raster: str, **terrain) -> Path:
    """A 0.7 x 0.4 m tank with the terrain of `raster` at 1:10 (tests/test_dem.py's beach scene)."""
    from test_dem import _dem_tables

    return write_scene(tmp_path, _dem_tables(Path(raster), **terrain))


def _beach(tmp_path: Path, name: str = "beach.tif", z=None, **kw) -> Path:
    """tests/test_dem.py's plane beach (14 x 8 cells of 0.5 m, EPSG:32633), heights `z` if given."""
    from test_dem import X0, Y0, _write, from_origin

    ny, nx, d = 8, 14, 0.5
    if z is None:
        z = np.tile((np.arange(nx) + 0.5) * d / 4.0, (ny, 1)).astype(np.float32)
    kw.setdefault("crs", "EPSG:32633")
    return _write(tmp_path / name, z, from_origin(X0, Y0 + ny * d, d, d), **kw)


def _truncated(tmp_path):
    b = _beach(tmp_path, "beach.tif").read_bytes()
    (tmp_path / "beach.tif").write_bytes(b[: len(b) // 2])
    return "beach.tif", {}, ["beach.tif", "could not be read", "truncated or damaged"]


def _short_grid(tmp_path):
    _beach(tmp_path, "beach.asc", driver="AAIGrid", crs=None)
    lines = (tmp_path / "beach.asc").read_text().splitlines()
    (tmp_path / "beach.asc").write_text("\n".join(lines[:-3]) + "\n")
    return "beach.asc", {}, ["beach.asc", "could not be read", "can't read line"]


def _height(value):
    def make(tmp_path):
        z = np.tile((np.arange(14) + 0.5) * 0.5 / 4.0, (8, 1)).astype(np.float32)
        z[3, 4] = value
        _beach(tmp_path, z=z)
        return "beach.tif", {}, ["beach.tif", f"the first {value:g}", "+-100000 m", "MAX_ELEVATION"]

    return make


def _flipped(tmp_path):
    """One bit flipped in the exponent of every height of the first row (0x40 in its high byte):
    heights of 1e37 or so, as a damaged copy gives them."""
    path = _beach(tmp_path)
    with rasterio.open(path) as ds:
        row = ds.read(1)[0].tobytes()
    b = bytearray(path.read_bytes())
    at = b.find(row)
    assert at > 0  # uncompressed: the first row's floats as they are
    for k in range(at + 3, at + len(row), 4):
        b[k] ^= 0x40
    path.write_bytes(bytes(b))
    # some became NaN (no-data, filled); the rest are heights of 1e37 or so
    return "beach.tif", {"nodata": "fill"}, ["beach.tif", "MAX_ELEVATION"]


def _deep_base(tmp_path):
    _beach(tmp_path)
    return "beach.tif", {"base": -1e308}, ["terrain.base = -1e+308", "beach.tif", "20000 m below"]


DEM_FILES = {
    "truncated": _truncated,
    "short_grid": _short_grid,
    "height_3e38": _height(3e38),
    "height_-3e38": _height(-3e38),
    "height_1e30": _height(1e30),
    "flipped": _flipped,
    "base_-1e308": _deep_base,
}


@pytest.mark.parametrize("case", sorted(DEM_FILES))
def test_a_broken_dem_is_exit_2_naming_the_file(tmp_path, capsys, case) -> None:
    raster, terrain, fragments = DEM_FILES[case](tmp_path)
    rc, err = _record(tmp_path, _dem_scene(tmp_path, raster, **terrain), capsys)
    assert_clean_error(rc, err, "scene.toml", "terrain", *fragments)


# ---------------------------------------------------------------------------- 5. small ones
def test_a_raster_without_a_crs_is_said_to_be_taken_as_metres(tmp_path, capsys) -> None:
    _beach(tmp_path, crs=None)
    scene = _dem_scene(tmp_path, "beach.tif")
    rc, _, err = _main(capsys, "simulate", scene, "--frames", "1", "--threads", "1", "-q")
    assert rc == 0 and "Traceback" not in err, err
    assert "tsim: warning:" in err and "beach.tif" in err and "no CRS" in err and "metres" in err, err


def test_csv_files_with_a_byte_order_mark_are_read(tmp_path) -> None:
    from tsim.sim.inflow import InflowSeries
    from tsim.sim.wavemaker import TablePaddle

    (tmp_path / "m.csv").write_text("\ufefft,x\n0,0\n1,0.01\n", encoding="utf-8")
    assert TablePaddle.read(tmp_path / "m.csv").stroke == 0.01
    (tmp_path / "s.csv").write_text("\ufefft,h,u\n0,0.04,0.5\n1,0.04,0.5\n", encoding="utf-8")
    assert InflowSeries.read(tmp_path / "s.csv").max_speed == 0.5


def test_a_missing_motion_csv_is_called_a_csv_file(tmp_path, capsys) -> None:
    scene = _paddle(tmp_path, "t,x\n0,0\n1,0.01\n")
    (tmp_path / "motion.csv").unlink()
    rc, err = _record(tmp_path, scene, capsys)
    assert_clean_error(rc, err, "wavemaker[0].motion", "expected an existing CSV file (columns t, x)")
    assert "mesh file" not in err
