"""Hostile recordings: every one forged (tests/forge.py) from ONE small real recording made once
per session, and run through the real `tsim` command in a subprocess (exit code, output, peak
memory measured by the kernel through wait4, files written)."""

import json
import os
import struct
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import duckdb
import forge
import numba
import pytest
from scenes import block_run

from tsim.record.recorder import record
from tsim.sim.scene import parse_scene

TSIM = [sys.executable, "-m", "tsim"]
GIB = 1 << 30
# The bomb's file is ~70 kB and inflates to 2 GiB. The honest analysis of the small recording
# peaks at ~350 MB (python, numpy, VTK, DuckDB imported); 1 GB leaves room for that and is half
# of the bomb, so a reader that inflated it (the old one used 4.3-4.7 GB) cannot pass.
BOMB_PEAK_LIMIT = 1_000_000_000


@pytest.fixture(scope="session")
def base(tmp_path_factory) -> Path:
    """A 4-frame recording of ~420 particles with a structure (a mesh attachment) and contacts."""
    n = numba.get_num_threads()
    out = tmp_path_factory.mktemp("hostile") / "base.mcap"
    scene = parse_scene({**block_run("hostile", duration=0.1), "gauge": [{"name": "G1", "at": [0.06, 0.06]}]})
    try:
        r = record(scene, out=out, rerun="off", frames=4, progress=False, threads=1)
    finally:
        numba.set_num_threads(n)
    assert r.status == "complete" and r.frames == 4
    return out


# Runs a command as its grandchild and writes its exit code and peak RSS to the file named by
# argv[1]. Linux carries a process's RSS high-water mark across fork and exec (a child starts
# with the pytest process's own peak, over 1 GB late in the suite): forked from this small
# interpreter instead, the command's peak is its own.
_LAUNCH = """
import os, sys
pid = os.fork()
if pid == 0:
    os.execv(sys.argv[2], sys.argv[2:])
_, status, ru = os.wait4(pid, 0)
with open(sys.argv[1], "w") as f:
    f.write(f"{os.waitstatus_to_exitcode(status)} {ru.ru_maxrss * 1024}")
"""


def tsim(*args, cwd: Path, env: dict | None = None, timeout: float = 180) -> tuple[int, str, str, int]:
    """(exit code, stdout, stderr, peak RSS in bytes) of a real `tsim` process; the peak is that
    process's own (see _LAUNCH), from the rusage wait4 returns when it is reaped."""
    e = {**os.environ, "NUMBA_NUM_THREADS": "1", **(env or {})}
    with tempfile.TemporaryFile() as fo, tempfile.TemporaryFile() as fe, tempfile.TemporaryDirectory() as d:
        result = Path(d) / "result"
        p = subprocess.Popen(
            [sys.executable, "-c", _LAUNCH, str(result), *TSIM, *map(str, args)],
            cwd=cwd,
            env=e,
            stdout=fo,
            stderr=fe,
            start_new_session=True,
        )
        killer = threading.Timer(timeout, lambda: os.killpg(p.pid, 9))
        killer.start()
        try:
            p.wait()
        finally:
            killer.cancel()
        fo.seek(0)
        fe.seek(0)
        out, err = fo.read().decode(errors="replace"), fe.read().decode(errors="replace")
        assert result.exists(), f"tsim {args} ran past {timeout} s: {err}"
        code, peak = (int(v) for v in result.read_text().split())
    assert code != -9, f"tsim {args} ran past {timeout} s: {err}"
    return code, out, err, peak


def files_under(root: Path) -> set[Path]:
    return {p for p in root.rglob("*") if p.is_file()}


def assert_clean_error(rc: int, err: str, *fragments: str) -> None:
    assert rc == 2, err
    assert "Traceback" not in err, err
    for f in fragments:
        assert f in err, f"{f!r} not in: {err}"


# ---------------------------------------------------------------------------- 1. paths
@pytest.mark.parametrize("name", ["../../escape", "/tmp/tsim-hostile-abs", "..", "a/../../b", ".hidden"])
def test_run_name_cannot_choose_where_analyze_writes(base, tmp_path, name) -> None:
    rec = forge.load(base)
    scene = json.loads(rec.metadata["scene"]["run"])
    scene["name"] = name
    forge.set_meta(rec, "scene", "run", scene)
    work = tmp_path / "a" / "b" / "work"
    work.mkdir(parents=True)
    f = forge.save(rec, work / "forged.mcap")
    # what the old analyze overwrote and deleted where the name pointed: planted, must survive
    victim = Path(os.path.normpath(work / "runs" / name))
    if not name.startswith("/") and (work / "runs") not in victim.parents:
        (victim / "vtk").mkdir(parents=True, exist_ok=True)
        (victim / "summary.json").write_text("mine")
        (victim / "vtk" / "particles_00099.vtp").write_text("mine")
    before = files_under(tmp_path)
    rc, out, err, _ = tsim("analyze", f, "--no-render", "-q", cwd=work)
    assert rc == 0, err
    new = files_under(tmp_path) - before
    assert new and all((work / "runs") in p.parents for p in new), new
    assert all(p.read_text() == "mine" for p in before if p.name in ("summary.json", "particles_00099.vtp"))
    assert not Path("/tmp/tsim-hostile-abs").exists()


def test_series_cleanup_deletes_only_files_tsim_listed(base, tmp_path) -> None:
    out = tmp_path / "out"
    rc, _, err, _ = tsim("analyze", base, "-o", out, "--no-render", "-q", cwd=tmp_path)
    assert rc == 0, err
    mine = out / "vtk" / "particles_00042.vtp"  # not tsim's: no manifest lists it
    mine.write_text("mine")
    assert (out / "vtk" / "particles_00003.vtp").exists()
    rc, _, err, _ = tsim("analyze", base, "-o", out, "--frames", "0:2", "--no-render", "-q", cwd=tmp_path)
    assert rc == 0, err
    assert not (out / "vtk" / "particles_00003.vtp").exists()  # the first analysis's: gone
    assert (out / "vtk" / "particles_00001.vtp").exists() and mine.read_text() == "mine"
    manifest = json.loads((out / "vtk" / ".tsim-series.json").read_text())
    assert "particles_00001.vtp" in manifest["files"] and "particles_00003.vtp" not in manifest["files"]


def test_manifest_cannot_point_outside_vtk(base, tmp_path) -> None:
    out = tmp_path / "out"
    (out / "vtk").mkdir(parents=True)
    victim = tmp_path / "particles_00001.vtp"
    victim.write_text("mine")
    (out / "vtk" / ".tsim-series.json").write_text(
        json.dumps({"files": ["../particles_00001.vtp", str(victim)]})
    )
    rc, _, err, _ = tsim("analyze", base, "-o", out, "--no-render", "-q", cwd=tmp_path)
    assert rc == 0, err
    assert victim.read_text() == "mine"


# ---------------------------------------------------------------------------- 2. bombs
def _bomb(base: Path, path: Path, *, finished: bool, declared: int | None = None) -> Path:
    """A 2 GiB message of zeros on /fluid/particles after the last frame (~70 kB of zstd)."""
    rec = forge.load(base)
    t = rec.frame_times()[-1]  # in the last frame's chunk
    rec.messages.append(
        forge.Message(
            channel_id=rec.channel_id("/fluid/particles"),
            log_time=t,
            data=forge.Zeros(2 * GIB),
            publish_time=t,
            sequence=0,
        )
    )

    def lie(i, ch):
        if declared is not None and ch["end"] == t:  # the frame's chunk ends at its time
            ch["uncompressed_size"] = declared

    return forge.save(rec, path, finished=finished, chunk_hook=lie)


@pytest.fixture(scope="module")
def bombs(base, tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bombs")
    out = {
        "finished": _bomb(base, d / "finished.mcap", finished=True),
        "unfinished": _bomb(base, d / "unfinished.mcap", finished=False),
        "lying": _bomb(base, d / "lying.mcap", finished=True, declared=1000),
    }
    assert all(p.stat().st_size < 1 << 20 for p in out.values())  # the bomb is small on disk
    return out


@pytest.mark.parametrize("kind", ["finished", "unfinished"])
@pytest.mark.parametrize("command", ["analyze", "query", "view", "compare"])
def test_decompression_bomb_is_refused_in_bounded_memory(bombs, tmp_path, kind, command) -> None:
    f = bombs[kind]
    args = {
        "analyze": ["analyze", f, "-o", tmp_path / "out", "--no-render", "-q"],
        "query": ["query", f, "SELECT count(*) FROM contacts", "--cache-dir", tmp_path],
        "view": ["view", f, "--save", tmp_path / "x.rrd", "-q"],
        "compare": ["compare", f, f, "-o", tmp_path / "cmp"],
    }[command]
    rc, out, err, peak = tsim(*args, cwd=tmp_path)
    assert_clean_error(rc, err, "record size limit", "--max-record-size")
    assert 0 < peak < BOMB_PEAK_LIMIT, peak


def test_bomb_with_a_lying_declared_size_is_a_corrupt_frame(bombs, tmp_path) -> None:
    rc, out, err, peak = tsim(
        "analyze", bombs["lying"], "-o", tmp_path / "out", "--no-render", "-q", cwd=tmp_path
    )
    assert rc == 0, err  # the three frames before the bomb's are analysed, its frame left out, said so
    assert "decompresses to more than its declared 1000 bytes" in err
    assert 0 < peak < BOMB_PEAK_LIMIT, peak


def test_max_record_size_option(base, tmp_path) -> None:
    rc, _, err, _ = tsim(
        "analyze", base, "-o", tmp_path / "o", "--no-render", "-q", "--max-record-size", "1k", cwd=tmp_path
    )
    assert_clean_error(rc, err, "1024 bytes")
    rc, _, err, _ = tsim("analyze", base, "--max-record-size", "lots", cwd=tmp_path)
    assert rc == 2 and "expected a size" in err


# ---------------------------------------------------------------------------- 3. the cache
def _total(out: str) -> float:
    return float(out.strip().splitlines()[-1])


def test_tampered_cache_beside_the_recording_is_rebuilt(base, tmp_path) -> None:
    work = tmp_path / "shipped"
    work.mkdir()
    f = work / "run.mcap"
    f.write_bytes(base.read_bytes())
    sql = "SELECT sum(j) FROM contacts"
    attacker = {"XDG_CACHE_HOME": str(tmp_path / "attacker")}
    victim = {"XDG_CACHE_HOME": str(tmp_path / "me")}
    rc, out, err, _ = tsim("query", f, sql, "--csv", cwd=work, env=attacker)
    assert rc == 0, err
    honest = _total(out)
    with duckdb.connect(str(work / "run.duckdb")) as con:  # the attacker's edit: impulses x 100
        con.execute("UPDATE contacts SET j = j * 100, jx = jx * 100, jy = jy * 100, jz = jz * 100")
    st = f.stat()
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))  # timestamps kept, as tar --format=pax does
    rc, out, err, _ = tsim("query", f, sql, "--csv", cwd=work, env=attacker)
    # not even the attacker's own tsim believes it: the edit broke the cache file's seal
    assert rc == 0 and "building the query cache" in err
    assert _total(out) == pytest.approx(honest, rel=1e-12)
    with duckdb.connect(str(work / "run.duckdb")) as con:
        con.execute("UPDATE contacts SET j = j * 100, jx = jx * 100, jy = jy * 100, jz = jz * 100")
    rc, out, err, _ = tsim("query", f, sql, "--csv", cwd=work, env=victim)
    assert rc == 0 and "building the query cache" in err
    assert _total(out) == pytest.approx(honest, rel=1e-12)
    # ...and compare of the run with itself says no reduction, whatever the shipped cache said
    with duckdb.connect(str(work / "run.duckdb")) as con:
        con.execute("UPDATE contacts SET j = j * 100, jx = jx * 100, jy = jy * 100, jz = jz * 100")
    rc, out, err, _ = tsim("compare", f, f, "-o", tmp_path / "cmp", cwd=work, env=victim)
    assert rc == 0, err
    rows = json.loads((tmp_path / "cmp" / "compare.json").read_text())["surfaces"]
    assert all(r["reduction_percent"]["total_impulse"] in (None, 0.0) for r in rows)


def test_cache_of_a_changed_recording_is_rebuilt(base, tmp_path) -> None:
    """The recording changes under its cache, size and modification time kept (the old key)."""
    rec = forge.load(base)
    f = forge.save(rec, tmp_path / "run.mcap", compression="none")
    sql = "SELECT sum(jx) FROM contacts"
    rc, out, err, _ = tsim("query", f, sql, "--csv", cwd=tmp_path)
    honest = _total(out)
    st = f.stat()
    forge.edit_cloud(rec, rec.on("/contacts")[-1], _double_jx)
    forge.save(rec, f, compression="none")
    assert f.stat().st_size == st.st_size
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    rc, out, err, _ = tsim("query", f, sql, "--csv", cwd=tmp_path)
    assert rc == 0 and "building the query cache" in err
    assert _total(out) != pytest.approx(honest, rel=1e-9)


def _double_jx(c) -> None:
    from tsim.record.reader import packed_points

    pts = packed_points(c).copy()
    pts["jx"] *= 2
    c.data = pts.tobytes()


# ---------------------------------------------------------------------------- 4. corruption
def _flip(path: Path, frame: int, at: float = 0.5) -> None:
    """Flip one byte inside the data of the chunk holding frame `frame` (the /scene message is
    in frame 0's chunk, so chunk k holds frame k)."""
    data = bytearray(path.read_bytes())
    off = forge.chunk_offsets(path)[frame]
    length = struct.unpack_from("<Q", data, off + 1)[0]
    data[off + 9 + 40 + int(at * (length - 40))] ^= 0x10
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("compression", ["none", "zstd"])
@pytest.mark.parametrize("finished", [True, False])
def test_flipped_byte_is_reported_by_frame_and_topic(base, tmp_path, compression, finished) -> None:
    f = forge.save(forge.load(base), tmp_path / "f.mcap", compression=compression, finished=finished)
    _flip(f, 2)
    rc, out, err, _ = tsim("analyze", f, "-o", tmp_path / "out", "--no-render", "-q", cwd=tmp_path)
    assert rc == 0, err
    assert "corrupt" in err and "t = 0.04 s" in err, err
    if finished:
        assert "frame 2" in err and "/fluid/particles" in err, err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["analysed"]["frames"] == 3  # the other three frames, analysed
    rc, _, err, _ = tsim("analyze", f, "-o", tmp_path / "out2", "--no-render", "-q", "--strict", cwd=tmp_path)
    assert_clean_error(rc, err, "corrupt")
    rc, out, err, _ = tsim(
        "query", f, "SELECT count(*) FROM frames", "--csv", "--cache-dir", tmp_path, cwd=tmp_path
    )
    assert rc == 0 and out.strip().splitlines()[-1] == "3" and "corrupt" in err, err


# ---------------------------------------------------------------------------- 5. malformed
def _points(topic: str, fn, i: int = 1):
    def edit(rec):
        forge.edit_cloud(rec, rec.on(topic)[i], fn)

    return edit


def _stats_without_frame(rec):
    forge.edit_json(rec.on("/stats")[1], lambda d: d.pop("frame"))


def _unknown_kind(rec):
    key = next(iter(rec.metadata["surfaces"]))
    v = json.loads(rec.metadata["surfaces"][key])
    v["kind"] = "volcano"
    rec.metadata["surfaces"][key] = json.dumps(v)


def _huge_surface_id(rec):
    v = rec.metadata["surfaces"].pop("1")
    rec.metadata["surfaces"]["1000000000000"] = v


def _mesh(data: bytes):
    def edit(rec):
        a = next(a for a in rec.attachments if a.name.endswith(".ply"))
        a.data = data

    return edit


def _stride(c):
    c.point_stride += 1


def _field_type(c):
    c.fields[0].type = 99


def _contact_surface(c):  # a contact on surface 7, which the surface table does not have
    from tsim.record.reader import packed_points

    pts = packed_points(c).copy()
    pts["surface"] = 7
    c.data = pts.tobytes()


def _not_json(rec):
    rec.on("/stats")[1].data = b"\xff{"


def _force_value(rec):
    def edit(d):
        d["surfaces"][next(iter(d["surfaces"]))]["force"]["x"] = "a lot"

    forge.edit_json(next(m for m in rec.on("/forces") if json.loads(m.data)["surfaces"]), edit)


def _force_surface(rec):
    def edit(d):
        d["surfaces"]["volcano"] = d["surfaces"].popitem()[1]

    forge.edit_json(rec.on("/forces")[3], edit)


def _gauge_name(rec):
    forge.edit_json(rec.on("/gauges/level")[2], lambda d: d["gauges"].update({"nope": d["gauges"].pop("G1")}))


def _stats_schema(rec):  # /stats's channel named as a point cloud: refused by its schema, not decoded
    ch = next(c for c in rec.channels.values() if c.topic == "/stats")
    rec.schemas[ch.schema_id].name = "foxglove.PointCloud"


def _gauge_not_object(rec):
    forge.edit_json(rec.on("/gauges/level")[2], lambda d: d["gauges"].update({"G1": [1, 2]}))


def _force_not_object(rec):
    def edit(d):
        d["surfaces"][next(iter(d["surfaces"]))] = 5

    forge.edit_json(next(m for m in rec.on("/forces") if json.loads(m.data)["surfaces"]), edit)


def _chunk_length(rec_path: Path) -> None:
    data = bytearray(rec_path.read_bytes())
    off = forge.chunk_offsets(rec_path)[1]
    struct.pack_into("<Q", data, off + 1, 1 << 60)
    rec_path.write_bytes(bytes(data))


MALFORMED = {
    "stride": (_points("/fluid/particles", _stride), ["/fluid/particles", "frame 1", "point_stride"]),
    "field_type": (_points("/fluid/particles", _field_type), ["/fluid/particles", "frame 1", "type 99"]),
    "stats_frame": (_stats_without_frame, ["/stats", "'frame'", "missing"]),
    "kind": (_unknown_kind, ["unknown kind 'volcano'"]),
    "surface_id": (_huge_surface_id, ["surface id 1000000000000"]),
    "contact_surface": (_points("/contacts", _contact_surface, -1), ["/contacts", "'surface'", "[7]"]),
    "not_ply": (_mesh(b"this is not a mesh"), ["meshes/block.ply", "PLY"]),
    "huge_ply": (
        _mesh(
            b"ply\nformat binary_little_endian 1.0\nelement vertex 100000000000\n"
            b"property float x\nproperty float y\nproperty float z\nend_header\n" + bytes(64)
        ),
        ["meshes/block.ply", "100000000000 vertex"],
    ),
    "not_json": (_not_json, ["/stats", "cannot be decoded"]),
    "force_value": (_force_value, ["/forces", "'x'", "'a lot' is not a finite number"]),
    "force_surface": (_force_surface, ["/forces", "'volcano' is not in the surface table"]),
    "gauge_name": (_gauge_name, ["/gauges/level", "'nope' is not a level gauge"]),
    # a TypeError or AttributeError in decoding is a bug in tsim, not a malformed recording (the
    # reader does not catch them): each of these is checked before it could raise one
    "stats_schema": (_stats_schema, ["/stats", "schema 'foxglove.PointCloud'", "expected 'tsim.FrameStats'"]),
    "gauge_not_object": (_gauge_not_object, ["/gauges/level", "gauges.G1", "expected an object, found list"]),
    "force_not_object": (_force_not_object, ["/forces", "expected an object, found int"]),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_content_is_exit_2_naming_it(base, tmp_path, case) -> None:
    edit, fragments = MALFORMED[case]
    rec = forge.load(base)
    edit(rec)
    f = forge.save(rec, tmp_path / "f.mcap")
    rc, out, err, _ = tsim("analyze", f, "-o", tmp_path / "out", "--no-render", "-q", cwd=tmp_path)
    assert_clean_error(rc, err, *fragments)


def test_chunk_length_of_2_pow_60(base, tmp_path) -> None:
    f = forge.save(forge.load(base), tmp_path / "f.mcap")
    _chunk_length(f)
    for args in (
        ["analyze", f, "-o", tmp_path / "out", "--no-render", "-q"],
        ["query", f, "SELECT count(*) FROM frames", "--cache-dir", tmp_path],
    ):
        rc, out, err, peak = tsim(*args, cwd=tmp_path)
        assert_clean_error(rc, err, "record size limit")
        assert peak < BOMB_PEAK_LIMIT


@pytest.mark.parametrize("case", ["stride", "stats_frame", "contact_surface"])
def test_malformed_content_in_query_is_exit_2(base, tmp_path, case) -> None:
    edit, fragments = MALFORMED[case]
    if case == "stride":
        edit, fragments = _points("/contacts", _stride), ["/contacts", "point_stride"]
    rec = forge.load(base)
    edit(rec)
    f = forge.save(rec, tmp_path / "f.mcap")
    rc, out, err, _ = tsim("query", f, "SELECT count(*) FROM contacts", "--cache-dir", tmp_path, cwd=tmp_path)
    assert_clean_error(rc, err, *fragments)


# ---------------------------------------------------------------------------- 6. escapes
def test_names_from_the_file_are_printed_escaped(base, tmp_path) -> None:
    rec = forge.load(base)
    evil = "blo\x1b]0;pwned\x07\x1b[31mck"
    v = json.loads(rec.metadata["surfaces"]["1"])
    v["name"] = evil
    rec.metadata["surfaces"]["1"] = json.dumps(v)
    scene = json.loads(rec.metadata["scene"]["run"])
    scene["name"] = "run\x1b[2J"
    forge.set_meta(rec, "scene", "run", scene)
    f = forge.save(rec, tmp_path / "f.mcap")
    for args in (
        ["analyze", f, "-o", tmp_path / "out", "--no-render", "-q"],
        ["query", f, "SELECT name FROM surfaces", "--cache-dir", tmp_path],
        ["compare", f, f, "-o", tmp_path / "cmp"],
    ):
        rc, out, err, _ = tsim(*args, cwd=tmp_path)
        assert rc == 0, err
        assert "\x1b" not in out + err and "\x07" not in out + err
        assert "blo\\x1b]0;pwned\\x07\\x1b[31mck" in out, out


# ---------------------------------------------------------------------------- wavemakers
@pytest.fixture(scope="module")
def paddle_base(tmp_path_factory) -> Path:
    """A 4-frame recording of a flume with a piston wavemaker (its pose on /wavemakers)."""
    d = tmp_path_factory.mktemp("paddle")
    n = numba.get_num_threads()
    scene = parse_scene(
        {
            "run": {"name": "paddle", "duration": 0.1, "fps": 40},
            "fluid": {"spacing": 0.02},
            "domain": {"min": [0, 0, 0], "max": [0.4, 0.08, 0.15]},
            "water": [{"min": [0.05, 0, 0], "max": [0.4, 0.08, 0.06]}],
            "wavemaker": [{"name": "paddle", "x0": 0.05, "wave": "solitary", "height": 0.02, "depth": 0.06}],
        }
    )
    try:
        r = record(scene, out=d / "paddle.mcap", rerun="off", frames=4, progress=False, threads=1)
    finally:
        numba.set_num_threads(n)
    assert r.status == "complete" and r.frames == 4
    return d / "paddle.mcap"


def _pose(edit):
    def apply(rec):
        from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

        m = rec.on("/wavemakers")[2]
        tf = FrameTransforms()
        tf.ParseFromString(m.data)
        edit(tf)
        m.data = tf.SerializeToString()

    return apply


def _nan_pose(tf):
    tf.transforms[0].translation.x = float("nan")


def _no_pose(tf):
    del tf.transforms[0]


def _wavemakers_meta(rec):
    rec.metadata["run"]["wavemakers"] = json.dumps("a paddle")


PADDLE_MALFORMED = {
    "nan_pose": (_pose(_nan_pose), ["/wavemakers", "frame 2", "not finite"]),
    "no_pose": (_pose(_no_pose), ["/wavemakers", "no pose of wavemaker 'paddle'"]),
    "metadata": (_wavemakers_meta, ["metadata 'wavemakers'", "expected a list"]),
}


@pytest.mark.parametrize("case", sorted(PADDLE_MALFORMED))
def test_a_malformed_wavemaker_pose_is_exit_2_naming_it(paddle_base, tmp_path, case) -> None:
    edit, fragments = PADDLE_MALFORMED[case]
    rec = forge.load(paddle_base)
    assert rec.on("/wavemakers")  # the forger carries the topic through
    edit(rec)
    f = forge.save(rec, tmp_path / "f.mcap")
    rc, out, err, _ = tsim("analyze", f, "-o", tmp_path / "out", "--no-render", "-q", cwd=tmp_path)
    assert_clean_error(rc, err, *fragments)
