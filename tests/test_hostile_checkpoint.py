"""Hostile checkpoints, resumes and writers of one recording (issue 24): a checkpoint is read back
into the solver, so every value in it is checked against the scene and the frame it belongs to
before anything is replaced; a recording has one writer at a time; a resume writes only files of
its own and never loses a frame the recording had.

Every forged recording comes from ONE small real recording made once per module (tests/forge.py),
and is run through the real `tsim` command in a subprocess (tests/test_hostile.py's `tsim`: exit
code, output, the process's own peak memory)."""

import base64
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import forge
import numba
import numpy as np
import pytest
from scenes import write_scene
from test_hostile import assert_clean_error, files_under, tsim

from tsim.cli import main
from tsim.record.packing import CHECKPOINT_FLUID_FIELDS, packed_dtype
from tsim.record.reader import RecordingError, RunReader
from tsim.record.recorder import record, writer_alive
from tsim.sim.scene import load_scene

# walls and a floating crate (a Bullet body: its snapshot is in every checkpoint), 810 particles,
# 6 frames, a checkpoint every 2 frames (the last at frame 4, t = 0.08 s)
TABLES = {
    "run": {"name": "hc", "duration": 0.1, "fps": 50, "checkpoint_every": 2},
    "fluid": {"spacing": 0.04},
    "domain": {"min": [0, 0, 0], "max": [0.8, 0.4, 0.5]},
    "water": [{"min": [0, 0, 0], "max": [0.3, 0.4, 0.3]}],
    "body": [{"name": "crate", "min": [0.35, 0.15, 0.0], "max": [0.45, 0.25, 0.1], "density": 500}],
}
FRAMES = 6
PARTICLES = 810
RESUME = ("record", "--resume")
QUIET = ("--rerun", "off", "-q", "--threads", "1")
# The honest resume of this recording peaks at ~400 MB (python, numpy, numba, pybullet loaded); the
# 300,000-particle checkpoint asked numpy for 20.6 GiB and 20,000 particles ran at 2.2 GB: 1 GB
# is well above the first and well below both
PEAK_LIMIT = 1_000_000_000


@pytest.fixture(scope="module")
def full(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("checkpoint")
    scene = write_scene(folder, TABLES, "hc.toml")
    n = numba.get_num_threads()
    try:
        r = record(load_scene(scene), out=folder / "full.mcap", rerun="off", progress=False, threads=1)
    finally:
        numba.set_num_threads(n)
    assert r.status == "complete" and r.frames == FRAMES
    return folder / "full.mcap"


def _unfinished(full: Path) -> forge.Recording:
    """The recording, as one stopped by Ctrl-C (status interrupted): one a resume goes on from."""
    rec = forge.load(full)
    rec.metadata["result"] = {"status": "interrupted", "message": "interrupted by SIGINT", "frames": "6"}
    return rec


def _fluid(rec: forge.Recording, fn) -> None:
    """Let fn change the last checkpoint's fluid (a structured array of CHECKPOINT_FLUID_FIELDS),
    and the checkpoint's particle count with it."""
    dtype = packed_dtype(CHECKPOINT_FLUID_FIELDS)
    out = {}

    def edit(cloud) -> None:
        a = fn(np.frombuffer(cloud.data, dtype=dtype).copy())
        cloud.data = a.tobytes()
        out["n"] = a.shape[0]

    forge.edit_cloud(rec, rec.on("/checkpoint/fluid")[-1], edit)
    forge.edit_json(rec.on("/checkpoint")[-1], lambda c: c.update(particles=out["n"]))


def _snapshot_half(c: dict) -> None:
    blob = base64.b64decode(c["bullet"])
    c["bullet"] = base64.b64encode(blob[: len(blob) // 2]).decode()


def _resume_refused(path: Path, *fragments: str, peak_limit: int | None = None, capsys=None) -> str:
    """`tsim record --resume path` exits 2 naming the fragments, with no traceback, leaves the
    recording as it was (the same bytes) and writes nothing else in its folder. With `capsys`,
    in this process (tsim.cli.main: an exception it does not turn into exit 2 fails the test),
    else in a subprocess (a crash, and the peak memory, are its own)."""
    before, files = path.read_bytes(), files_under(path.parent)
    if capsys is None:
        rc, _, err, peak = tsim(*RESUME, path, *QUIET, cwd=path.parent)
    else:
        capsys.readouterr()
        rc, err = main([*RESUME, str(path), *QUIET]), capsys.readouterr().err
    assert_clean_error(rc, err, str(path), *fragments)
    assert path.read_bytes() == before
    assert files_under(path.parent) == files
    if peak_limit is not None:
        assert peak < peak_limit, f"peak {peak / 1e6:.0f} MB"
    return err


# ------------------------------------------------------------------ 1. the Bullet snapshot
@pytest.mark.parametrize(
    ("edit", "said"),
    [
        # half of a real snapshot: pybullet's restoreState read past it, SIGSEGV (exit 139)
        (_snapshot_half, "crashes Bullet when restored (SIGSEGV)"),
        # not a .bullet file at all: a pybullet.error traceback
        (lambda c: c.update(bullet=base64.b64encode(b"garbage" * 16).decode()), "pybullet.error"),
    ],
    ids=["half", "garbage"],
)
def test_a_forged_bullet_snapshot_is_refused_not_restored(full, tmp_path, edit, said, capsys) -> None:
    rec = _unfinished(full)
    forge.edit_json(rec.on("/checkpoint")[-1], edit)
    path = forge.save(rec, tmp_path / "run.mcap")
    # the crash in a subprocess of its own: in this one it would take pytest down
    crash = "SIGSEGV" in said
    _resume_refused(path, "bullet", said, "damaged or forged", capsys=None if crash else capsys)


# ------------------------------------------------------------------ 2.-4. forged values
@pytest.mark.parametrize(
    ("edit", "fragments"),
    [
        # 2. wiped the recording: a 0-frame error file and a struct.error traceback
        (lambda c: c.update(t=-5.0), ("t = -5.0", "expected its frame's time")),
        # OverflowError traceback
        (lambda c: c.update(t=1e12), ("t = 1000000000000.0", "expected its frame's time")),
        # marked complete with 5 of 11 frames / ran past the duration
        (lambda c: c.update(frame=10**12), ("frame = 1000000000000", "expected its frame's, 4")),
        (lambda c: c.update(frame=0), ("frame = 0", "expected its frame's, 4")),
        # every later query failed
        (lambda c: c.update(steps=2**70), (f"steps = {2**70}", "expected its frame's, 64")),
        # the body's pose NaN in every later frame, status complete
        (lambda c: c.update(bodies=[[1e300] * 13]), ("bodies: crate's state", "within a domain's size")),
        (
            lambda c: c.update(bodies=[c["bodies"][0][:3] + [0.0] * 4 + c["bodies"][0][7:]]),
            ("bodies: crate's state", "expected a unit quaternion", "|q| = 0"),
        ),
    ],
    ids=["t_negative", "t_1e12", "frame_1e12", "frame_0", "steps_2_70", "body_1e300", "zero_quaternion"],
)
def test_a_forged_checkpoint_value_is_refused(full, tmp_path, edit, fragments, capsys) -> None:
    rec = _unfinished(full)
    forge.edit_json(rec.on("/checkpoint")[-1], edit)
    path = forge.save(rec, tmp_path / "run.mcap")
    _resume_refused(path, *fragments, capsys=capsys)


def _stats_too(rec: forge.Recording, **values) -> None:
    """The same values in the checkpoint's frame's /stats: a forger who edits both is held by
    the scene's own limits."""
    t = rec.on("/checkpoint")[-1].log_time
    (stats,) = [m for m in rec.on("/stats") if m.log_time == t]
    forge.edit_json(stats, lambda s: s.update(values))
    forge.edit_json(rec.on("/checkpoint")[-1], lambda c: c.update(values))


@pytest.mark.parametrize(
    ("values", "fragments"),
    [
        ({"frame": 10**12}, ("frame = 1000000000000", "expected a frame of the run, 0..5")),
        ({"steps": 2**70}, (f"steps = {2**70}", "expected frame 4 x 16 steps per frame = 64")),
        ({"frame": 0}, ("t = 0.08", "expected frame 0's time 0 s")),
    ],
    ids=["frame", "steps", "frame_0"],
)
def test_a_checkpoint_forged_with_its_frame_fits_no_scene(full, tmp_path, values, fragments, capsys) -> None:
    rec = _unfinished(full)
    _stats_too(rec, **values)
    path = forge.save(rec, tmp_path / "run.mcap")
    _resume_refused(path, *fragments, capsys=capsys)


def _set(field: str, value, rows=slice(None)):
    def fn(a):
        a[field][rows] = value
        return a

    return fn


@pytest.mark.parametrize(
    ("fn", "fragments"),
    [
        # status complete with the walls' |J| at 1.189 instead of 3.429
        (_set("m", 0.0), ("m = 0.0 for particle", "expected its mass in the scene's fill")),
        # exit 3 "numerical blow-up", a frame lost
        (_set("x", np.nan, 3), ("x: expected finite values",)),
        (_set("x", 5.0, 3), ("expected a position inside the domain", "max = [0.8, 0.4, 0.5]")),
        (_set("vz", 1e6, 3), ("v: a particle at 1e+06 m/s", "expected at most")),
        # a second particle with another's id: not the scene's run
        (lambda a: np.concatenate([a, a[:1]]), ("particle ids repeat",)),
    ],
    ids=["mass_0", "nan_position", "outside", "speed", "repeated_id"],
)
def test_forged_particles_are_refused(full, tmp_path, fn, fragments, capsys) -> None:
    rec = _unfinished(full)
    _fluid(rec, fn)
    path = forge.save(rec, tmp_path / "run.mcap")
    _resume_refused(path, *fragments, capsys=capsys)


def test_a_checkpoint_particle_count_is_not_believed(full, tmp_path) -> None:
    # 300,000 particles in this 810-particle scene (an 8 MB file) asked numpy for 20.6 GiB (20,000
    # particles at one point ran 150 s at 2.2 GB: the same check). Refused by the scene's count,
    # in bounded memory
    n = 300_000

    def many(a):
        b = np.repeat(a[:1], n)
        b["id"] = np.arange(n, dtype=np.uint32)
        return b

    rec = _unfinished(full)
    _fluid(rec, many)
    _stats_too(rec, particles=n)
    path = forge.save(rec, tmp_path / "run.mcap")
    _resume_refused(
        path, f"particles = {n}", f"expected the scene's {PARTICLES} particles", peak_limit=PEAK_LIMIT
    )


@pytest.mark.parametrize("value", [7, ["a", "b"], None])
def test_a_forged_scene_file_is_refused(full, tmp_path, value, capsys) -> None:
    # an int or a list gave a TypeError traceback; null is a recording made from tables
    rec = _unfinished(full)
    forge.set_meta(rec, "run", "scene_file", value)
    path = forge.save(rec, tmp_path / "run.mcap")
    if value is None:
        assert main([*RESUME, str(path), *QUIET]) == 0
        return
    _resume_refused(path, "run.scene_file", "expected the path of the scene file", capsys=capsys)


def test_an_honest_checkpoint_still_resumes(full, tmp_path) -> None:
    # the checks hold no honest checkpoint back: the run goes on from frame 4 to its end
    path = forge.save(_unfinished(full), tmp_path / "run.mcap")
    assert main([*RESUME, str(path), *QUIET]) == 0
    with RunReader(path) as r:
        assert r.result["status"] == "complete" and r.frame_count == FRAMES
        assert r.metadata.resumes[0]["from_frame"] == 4


# ------------------------------------------------------------------ 5. one writer at a time
LONG = {**TABLES, "run": {**TABLES["run"], "name": "long", "duration": 20.0}}  # outlives the test


def _wait(what, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not what():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


def test_a_second_writer_is_refused_while_the_first_lives(tmp_path, capsys) -> None:
    # two `tsim record -o same.mcap` at once both exited 0 (the file left with no footer, or
    # unreadable), --resume was accepted beside the live writer, and the refusal said "its writer
    # was killed" of a live one
    scene = write_scene(tmp_path, LONG, "long.toml")
    other = write_scene(tmp_path, TABLES, "other.toml")
    out = tmp_path / "same.mcap"
    first = subprocess.Popen(
        [sys.executable, "-m", "tsim", "record", str(scene), "-o", str(out), *QUIET],
        env={**os.environ, "NUMBA_NUM_THREADS": "1"},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        _wait(lambda: (writer_alive(out) and _frames(out) >= 1) or first.poll() is not None)
        assert first.poll() is None
        for args in (
            ("record", other, "-o", out, *QUIET),
            ("record", other, "-o", out, "--overwrite", *QUIET),
            (*RESUME, out, *QUIET),
        ):
            capsys.readouterr()
            rc, err = main([str(a) for a in args]), capsys.readouterr().err
            assert_clean_error(rc, err, str(out), "another tsim process is writing it")
            assert "killed" not in err
        assert first.poll() is None  # the live writer goes on, its file its own
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=60)
    finally:
        if first.poll() is None:
            first.kill()
    # killed: now the file is said to be unfinished, its writer killed, and a resume may take it
    assert not writer_alive(out)
    capsys.readouterr()
    rc = main(["record", str(other), "-o", str(out), *QUIET])
    assert_clean_error(rc, capsys.readouterr().err, "unfinished recording", "its writer was killed")


def test_a_resume_keeps_the_recording_locked_past_its_swap(full, tmp_path, capsys) -> None:
    # the resume's new file takes the recording's place: it is locked before, so that a second
    # writer finds it held all the way
    rec = _unfinished(full)
    run = json.loads(rec.metadata["scene"]["run"])
    forge.set_meta(rec, "scene", "run", {**run, "duration": 20.0})  # the resume outlives the test
    path = forge.save(rec, tmp_path / "run.mcap")
    other = write_scene(tmp_path, TABLES, "other.toml")
    proc = subprocess.Popen(
        [sys.executable, "-m", "tsim", *RESUME, str(path), *QUIET],
        env={**os.environ, "NUMBA_NUM_THREADS": "1"},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        # swapped: the new file, with more frames than the recording's 6, is in its place
        _wait(lambda: proc.poll() is not None or _frames(path) > FRAMES)
        assert proc.poll() is None and not (tmp_path / "run.mcap.resuming").exists()
        for args in (("record", other, "-o", path, "--overwrite", *QUIET), (*RESUME, path, *QUIET)):
            capsys.readouterr()
            rc, err = main([str(a) for a in args]), capsys.readouterr().err
            assert_clean_error(rc, err, "another tsim process is writing it")
        assert proc.poll() is None
    finally:
        proc.kill()
        proc.wait(timeout=60)


def _frames(path: Path) -> int:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with RunReader(path) as r:
                return r.frame_count
    except (RecordingError, OSError, ValueError):
        return 0


# ------------------------------------------------------------------ 6. a planted link
def test_a_planted_resuming_link_is_not_followed(full, tmp_path, capsys) -> None:
    # RUN.mcap.resuming planted as a link to a file of the user's: the resume followed it and
    # wrote the recording over the victim, and RUN.mcap became a link
    victim = tmp_path / "victim.txt"
    victim.write_text("mine")
    folder = tmp_path / "runs"
    folder.mkdir()
    path = forge.save(_unfinished(full), folder / "run.mcap")
    (folder / "run.mcap.resuming").symlink_to(victim)
    (folder / "run.rrd.resuming").symlink_to(victim)
    assert main([*RESUME, str(path), *QUIET]) == 0, capsys.readouterr().err
    assert victim.read_text() == "mine"
    assert not path.is_symlink() and path.is_file()
    assert sorted(p.name for p in folder.iterdir()) == ["run.mcap", "run.rrd.resuming"]  # not ours
    with RunReader(path) as r:
        assert r.result["status"] == "complete" and r.frame_count == FRAMES


# ------------------------------------------------------------------ 7. every output checked first
@pytest.mark.parametrize("resume", [False, True], ids=["record", "resume"])
def test_an_unusable_rrd_path_costs_no_recording(full, tmp_path, capsys, resume) -> None:
    # `tsim record -o over.mcap --rerun save` with over.rrd a directory: a RuntimeError traceback,
    # and the complete over.mcap replaced with a 0-frame error file
    scene = write_scene(tmp_path, TABLES, "hc.toml")
    over = tmp_path / "over.mcap"
    if resume:
        forge.save(_unfinished(full), over)
    else:
        over.write_bytes(full.read_bytes())
    (tmp_path / "over.rrd").mkdir()
    before, files = over.read_bytes(), files_under(tmp_path)
    args = [*RESUME, str(over)] if resume else ["record", str(scene), "-o", str(over)]
    capsys.readouterr()
    rc = main([*args, "--rerun", "save", "-q", "--threads", "1"])
    assert_clean_error(rc, capsys.readouterr().err, str(tmp_path / "over.rrd"), "is a directory")
    assert over.read_bytes() == before and files_under(tmp_path) == files


# ------------------------------------------------------------------ 8. a resume stopped anywhere
def test_a_resume_replaces_the_recording_only_with_every_frame_it_had(full, tmp_path, monkeypatch) -> None:
    # the recording had 6 frames, its last checkpoint at frame 4: the new file took its place
    # with the 5 kept frames, so that a kill just then lost a frame (27 of 28 in the issue)
    path = forge.save(_unfinished(full), tmp_path / "run.mcap")
    replace, seen = os.replace, []

    def spy(src, dst):
        replace(src, dst)
        if Path(dst) == path:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                with RunReader(path) as r:
                    seen.append(r.frame_count)

    monkeypatch.setattr(os, "replace", spy)
    assert main([*RESUME, str(path), *QUIET]) == 0
    assert seen and min(seen) >= FRAMES, seen


def test_a_resume_killed_at_its_start_leaves_the_old_rrd(full, tmp_path) -> None:
    # SIGKILL during a resume with --rerun save truncated the old .rrd at once (988 KB to 1.2 KB):
    # the resume's .rrd is a file of its own until it replaces the old one with the recording
    path = forge.save(_unfinished(full), tmp_path / "run.mcap")
    rrd = tmp_path / "run.rrd"
    rrd.write_bytes(b"the old run's rrd " * 4096)  # its bytes, not its format, are the point
    before = (path.read_bytes(), rrd.read_bytes())
    proc = subprocess.Popen(
        [sys.executable, "-m", "tsim", *RESUME, str(path), "--rerun", "save", "-q", "--threads", "1"],
        env={**os.environ, "NUMBA_NUM_THREADS": "1"},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        _wait(lambda: (tmp_path / "run.rrd.resuming").exists() or proc.poll() is not None)
        proc.kill()
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert (path.read_bytes(), rrd.read_bytes()) == before
    # and the resume goes on from there, the .rrd replaced with the recording
    rc, _, err, _ = tsim(*RESUME, path, "--rerun", "save", "-q", "--threads", "1", cwd=tmp_path)
    assert rc == 0, err
    assert rrd.read_bytes() != before[1] and not (tmp_path / "run.rrd.resuming").exists()
    with RunReader(path) as r:
        assert r.result["status"] == "complete" and r.frame_count == FRAMES
