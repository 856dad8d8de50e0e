"""Hostile inputs, second round (issue 24): values that overflow, sizes not bounded before work
starts, DEM files that break the parser, a corrupt chunk no command reads, and small ones (a
raster without a CRS, a CSV with a byte-order mark). Every recording is forged (tests/forge.py)
from one small real recording; every command is the real `tsim` in a subprocess (exit code,
stderr, peak memory through wait4: tests/test_hostile.py's tsim())."""

import json
from pathlib import Path

import forge
import numba
import pytest
from scenes import block_run
from test_hostile import _flip, assert_clean_error, tsim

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


def _analyze(f: Path, tmp_path: Path, *extra) -> tuple[int, str, str, int]:
    return tsim("analyze", f, "-o", tmp_path / "out", "--no-render", "-q", *extra, cwd=tmp_path)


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


OVERFLOW = {
    # the value, the field named, the limit named
    "force": (_sample("/forces", 3, _force_1e308), ["/forces", "'x'", "1e+308", "1e+30"]),
    "force_time": (_sample("/forces", 3, _time_1e300), ["/forces", "'t'", "1e+300", "log time"]),
    "force_duration": (_sample("/forces", 3, _duration_1e300), ["/forces", "'duration'", "1e+300"]),
    "gauge_high": (_sample("/gauges/level", 2, _level(1e308)), ["/gauges/level", "'level'", "1e+30"]),
    "gauge_low": (_sample("/gauges/level", 2, _level(-1e308)), ["/gauges/level", "'level'", "1e+30"]),
    "gauge_time": (_sample("/gauges/point", 2, _time_1e300), ["/gauges/point", "'t'", "log time"]),
}


@pytest.mark.parametrize("case", sorted(OVERFLOW))
def test_values_that_overflow_are_refused_naming_them(base, tmp_path, case) -> None:
    edit, fragments = OVERFLOW[case]
    rec = forge.load(base)
    edit(rec)
    f = forge.save(rec, tmp_path / "f.mcap")
    before = f.read_bytes()
    rc, out, err, _ = _analyze(f, tmp_path)
    assert_clean_error(rc, err, *fragments)
    if case in ("force_time", "gauge_high"):  # query reads the samples alone (RunReader.sample_frames)
        sql = "SELECT max(t) FROM forces"
        rc, out, err, _ = tsim("query", f, sql, "--cache-dir", tmp_path / "c", cwd=tmp_path)
        assert_clean_error(rc, err, fragments[0])
    assert f.read_bytes() == before  # refused, never changed


def test_summary_is_valid_json_and_a_failed_impulse_check_is_said(base, tmp_path) -> None:
    """A force sample that is large but bounded (1e20 N, under the limit) breaks the history's
    integral against the impulse log: analyze says so on stderr, naming the surface, and
    summary.json stays strict JSON with the check's failure in it."""

    def big(d):
        name = next(iter(d["surfaces"]))
        d["surfaces"][name]["force"]["x"] = 1e20

    rec = forge.load(base)
    _sample("/forces", 3, big)(rec)
    f = forge.save(rec, tmp_path / "f.mcap")
    rc, out, err, _ = _analyze(f, tmp_path)
    assert rc == 0 and "Traceback" not in err, err
    assert "force history of" in err and "impulse log" in err, err
    summary = _json_strict(tmp_path / "out" / "summary.json")
    check = summary["force_history"]["impulse_check"]
    assert check["ok"] is False and check["failed"], check
    assert all(f"force history of {s}" in err for s in check["failed"]), err


# ---------------------------------------------------------------------------- 4. unread chunks
def test_a_corrupt_chunk_no_command_reads_is_reported(base, tmp_path) -> None:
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
        rc, out, err, _ = tsim(*args, cwd=tmp_path)
        assert rc == 0 and "Traceback" not in err, err
        assert "corrupt" in err and "/scene" in err and "CRC mismatch" in err, (args[0], err)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["analysed"]["frames"] == 4  # no frame was in that chunk: all analysed
    assert any("/scene" in w for w in summary["warnings"])
    (tmp_path / "strict").mkdir()
    rc, out, err, _ = _analyze(f, tmp_path / "strict", "--strict")
    assert_clean_error(rc, err, "/scene", "--strict")
    assert f.read_bytes() == before
