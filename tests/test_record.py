"""Recording: the MCAP file round-trips every frame, is indexed per frame, and nothing is lost.

A ~1k-particle dam break against a crate and a low wall (one numba thread: on a busy 2-core
machine several threads wait on each other far longer than they compute). The shared run takes
a second; the signal tests start `python -m tsim record` (~5 s each).
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
import weakref
from pathlib import Path

import numba
import numpy as np
import pytest
from mcap.reader import _chunks_matching_topics, make_reader
from mcap_protobuf.decoder import DecoderFactory
from scenes import crate_run, edited, write_scene

from tsim.cli import EXIT_BAD_INPUT, EXIT_BLOWUP, main
from tsim.record import topics as T
from tsim.record.mcap_writer import RunWriter, to_ns
from tsim.record.reader import RecordingError, RecordingWarning, RunReader
from tsim.record.recorder import record
from tsim.sim.scene import parse_scene
from tsim.sim.solver import Simulation, SimulationBlowup

FRAMES = 8
TABLES = crate_run("rec")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module", autouse=True)
def _restore_numba_threads():
    n = numba.get_num_threads()
    yield
    numba.set_num_threads(n)


class _Capture(RunWriter):
    """RunWriter that keeps what it was given, for comparison with what the reader returns."""

    written: list = []
    metadata = None  # the RunMetadata the recorder gave it
    meshes: dict = {}

    def __init__(self, path, *, metadata, meshes, **kw):
        type(self).metadata, type(self).meshes = metadata, meshes
        super().__init__(path, metadata=metadata, meshes=meshes, **kw)

    def write_frame(self, frame, checkpoint=None):
        super().write_frame(frame, checkpoint)
        type(self).written.append(frame)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One recorded run: (result, the frames the simulator produced, its metadata, its meshes)."""
    out = tmp_path_factory.mktemp("rec") / "run.mcap"
    _Capture.written = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("tsim.record.recorder.RunWriter", _Capture)
        result = record(parse_scene(TABLES), out=out, rerun="off", frames=FRAMES, threads=1, progress=False)
    assert result.status == "complete" and result.frames == FRAMES
    return result, list(_Capture.written), _Capture.metadata, _Capture.meshes


def _raw(path: Path):
    """Every message with mcap's own reader: (topic, schema name, log, publish time, decoded)."""
    factory, decoders, out = DecoderFactory(), {}, []
    with open(path, "rb") as f:
        r = make_reader(f)
        for schema, channel, msg in r.iter_messages(log_time_order=True):
            if channel.message_encoding == "json":
                dec = json.loads(msg.data)
            else:
                if channel.id not in decoders:
                    decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                dec = decoders[channel.id](msg.data)
            out.append((channel.topic, schema.name, msg.log_time, msg.publish_time, dec))
        return out, r.get_summary()


# ---------------------------------------------------------------------- the file itself
def test_every_frame_on_every_topic_with_simulated_ns_times(run) -> None:
    result, frames, _, _ = run
    msgs, summary = _raw(result.mcap_path)
    schema = {
        "/scene": "foxglove.SceneUpdate",
        T.FLUID: "foxglove.PointCloud",
        T.CONTACTS: "foxglove.PointCloud",
        T.RIGID_CONTACTS: "foxglove.PointCloud",
        T.COLOUR_FIELD: "foxglove.VoxelGrid",
        T.BODIES: "foxglove.FrameTransforms",
        T.BODY_VELOCITIES: "tsim.BodyVelocities",
        T.STATS: "tsim.FrameStats",
    }
    times = [round(f.time * 1e9) for f in frames]
    for topic in T.PER_FRAME_TOPICS:
        mine = [m for m in msgs if m[0] == topic]
        assert [m[2] for m in mine] == times, topic
        assert all(m[3] == m[2] for m in mine)  # publish time = log time
        assert {m[1] for m in mine} == {schema[topic]}
    scene = [m for m in msgs if m[0] == T.SCENE]
    assert len(scene) == 1 and scene[0][2] == 0 and scene[0][1] == schema[T.SCENE]
    ents = {e.id: e for e in scene[0][4].entities}
    assert set(ents) == {"walls", "wall", "crate"}
    assert ents["crate"].frame_id == "body/crate" and ents["crate"].triangles
    assert len(ents["walls"].lines[0].points) == 24  # the domain box's 12 edges
    # one chunk per frame (+ the scene's): frame k is found through the chunk index; it holds
    # the frame's force samples too, each at its own time after the previous frame's
    assert summary.statistics.chunk_count >= FRAMES + 1
    for k, t in enumerate(times):
        chunks = _chunks_matching_topics(summary, [T.FLUID], t, t + 1)
        assert len(chunks) == 1, k
        assert chunks[0].message_end_time == t
        assert chunks[0].message_start_time == t if k == 0 else times[k - 1] < chunks[0].message_start_time
        forces = [m[2] for m in msgs if m[0] == T.FORCES and (k == 0 or times[k - 1] < m[2] <= t)]
        if k:  # one force sample a step (no [run] force_rate), the last at the frame's time
            assert len(forces) == frames[k].stats.steps - frames[k - 1].stats.steps and forces[-1] == t


def test_point_cloud_fields_and_pose(run) -> None:
    result, frames, _, _ = run
    msgs, _ = _raw(result.mcap_path)
    nt = {1: "UINT8", 5: "UINT32", 6: "INT32", 7: "FLOAT32", 8: "FLOAT64"}
    want = {
        T.FLUID: "x y z vx vy vz rho p id m".split(),
        T.CONTACTS: "x y z nx ny nz jx jy jz j surface face t count".split(),
        T.RIGID_CONTACTS: "x y z nx ny nz jx jy jz j body_a body_b t".split(),
    }
    for topic, names in want.items():
        for _, _, ns, _, cloud in (m for m in msgs if m[0] == topic):
            assert [f.name for f in cloud.fields] == names
            types = {f.name: nt[f.type] for f in cloud.fields}
            assert cloud.frame_id == "world"
            assert cloud.HasField("pose") and cloud.pose.orientation.w == 1.0
            assert (cloud.pose.position.x, cloud.pose.position.y, cloud.pose.position.z) == (0, 0, 0)
            assert cloud.timestamp.seconds * 10**9 + cloud.timestamp.nanos == ns
            assert len(cloud.data) % cloud.point_stride == 0
            if topic == T.FLUID:
                assert set(types[n] for n in names[:8]) == {"FLOAT32"} and types["id"] == "UINT32"
            else:
                for n in ("x", "y", "z", "jx", "jy", "jz", "j", "t"):
                    assert types[n] == "FLOAT64", (topic, n)
    contacts = [m[4] for m in msgs if m[0] == T.CONTACTS]
    assert len(contacts[0].data) == 0  # frame 0 has no contacts but still a message
    assert any(len(c.data) for c in contacts)
    assert any(len(m[4].data) for m in msgs if m[0] == T.RIGID_CONTACTS)  # the crate on the floor
    grid = next(m[4] for m in msgs if m[0] == T.COLOUR_FIELD)
    c = frames[0].colour
    assert (grid.column_count, grid.row_count) == c.values.shape[:2]
    assert (grid.cell_stride, grid.row_stride) == (4, 4 * c.values.shape[0])
    assert grid.pose.position.x == c.origin[0] and grid.cell_size.x == c.spacing


def test_rerun_imports_the_mcap(run, tmp_path: Path) -> None:
    # Rerun's own MCAP importer reads the file and the result verifies
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if rerun is None:
        pytest.skip("no rerun CLI")
    result = run[0]
    rrd = tmp_path / "imported.rrd"
    subprocess.run(
        [rerun, "mcap", "convert", str(result.mcap_path), "-o", str(rrd)],
        check=True,
        capture_output=True,
        timeout=120,
    )
    v = subprocess.run([rerun, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert v.returncode == 0, v.stdout + v.stderr


# ---------------------------------------------------------------------- the reader
def test_frames_round_trip(run) -> None:
    result, frames, _, _ = run
    with RunReader(result.mcap_path) as r:
        assert r.indexed and r.warnings == []
        assert r.frame_count == FRAMES
        assert [to_ns(t) for t in r.frame_times] == [to_ns(f.time) for f in frames]
        got = list(r.frames())
        assert r.result["status"] == "complete"
    assert [g.index for g in got] == list(range(FRAMES))
    for a, b in zip(frames, got, strict=True):
        assert b.time == a.time and b.stats == a.stats
        assert np.array_equal(b.fluid.ids, a.fluid.ids)
        np.testing.assert_allclose(b.fluid.x, a.fluid.x, rtol=2**-23, atol=0)
        np.testing.assert_allclose(b.fluid.v, a.fluid.v, rtol=2**-23, atol=1e-30)
        np.testing.assert_allclose(b.fluid.rho, a.fluid.rho, rtol=2**-23)
        assert np.array_equal(b.contacts.impulse, a.contacts.impulse)
        assert np.array_equal(b.contacts.point, a.contacts.point)
        assert np.array_equal(b.contacts.t, a.contacts.t)
        for k in ("surface", "face", "count"):
            assert np.array_equal(getattr(b.contacts, k), getattr(a.contacts, k))
        np.testing.assert_allclose(b.contacts.normal, a.contacts.normal, atol=1e-7)
        assert np.array_equal(b.rigid_contacts.impulse, a.rigid_contacts.impulse)
        assert np.array_equal(b.rigid_contacts.body_b, a.rigid_contacts.body_b)
        assert b.bodies.names == a.bodies.names == ("crate",)
        for k in ("position", "quaternion", "velocity", "angular_velocity"):
            assert np.array_equal(getattr(b.bodies, k), getattr(a.bodies, k)), k
        assert np.array_equal(b.colour.values, a.colour.values)
        assert np.array_equal(b.colour.origin, a.colour.origin) and b.colour.spacing == a.colour.spacing


def test_contact_impulses_sum_to_the_simulators(run) -> None:
    result, _, _, _ = run
    with RunReader(result.mcap_path) as r:
        total = sum(f.contacts.total_by_surface(len(r.surfaces)) for f in r.frames())
    sim = result.surface_impulse
    assert np.abs(sim).max() > 0
    assert np.abs(sim[2]).max() > 0  # the water reached the crate
    np.testing.assert_allclose(total, sim, rtol=1e-9, atol=1e-9 * np.abs(sim).max())


def test_metadata_and_meshes_come_back(run) -> None:
    result, _, metadata, meshes = run
    with RunReader(result.mcap_path) as r:
        assert r.metadata == metadata  # every field, read back as it was written
        assert r.info["format"] == T.FORMAT
        assert [(s.id, s.name, s.kind.name) for s in r.surfaces] == [
            (0, "walls", "WALLS"),
            (1, "wall", "STRUCTURE"),
            (2, "crate", "BODY"),
        ]
        back = r.meshes()
    assert set(back) == set(meshes) == {"wall", "crate"}
    for name, mesh in meshes.items():
        assert len(back[name].vertices) == len(mesh.vertices)
        assert np.allclose(back[name].vertices, mesh.vertices)
        assert np.array_equal(back[name].faces, mesh.faces)


def test_reader_seeks_to_frame_k(run) -> None:
    result, frames, _, _ = run
    with RunReader(result.mcap_path) as r:
        k = 5
        t = frames[k].time
        assert [f.index for f in r.frames(start=t, end=frames[k + 1].time)] == [k]
        assert r.frame(k).index == k
        msgs = list(r.iter_messages(T.STATS, start_time=to_ns(t), end_time=to_ns(t) + 1))
        assert [m[2].log_time for m in msgs] == [to_ns(t)]
        assert [f.index for f in r.frames(start=frames[-2].time)] == [FRAMES - 2, FRAMES - 1]


def test_not_mcap_and_not_tsim_are_clear_errors(tmp_path: Path) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("hello, not an mcap file\n")
    with pytest.raises(RecordingError, match="not an MCAP file") as e:
        RunReader(bad)
    assert e.value.path == bad
    with pytest.raises(RecordingError, match="no such file"):
        RunReader(tmp_path / "missing.mcap")
    from mcap.writer import Writer

    other = tmp_path / "other.mcap"
    with open(other, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, 0, b"{}", 0)
        w.finish()
    with pytest.raises(RecordingError, match="not a tsim recording.*'tsim' metadata"):
        RunReader(other)


def test_truncated_file_gives_every_complete_frame(run, tmp_path: Path) -> None:
    result, frames, metadata, _ = run
    data = result.mcap_path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.warns(RecordingWarning, match="unfinished recording.*complete frames.*incomplete record"):
        r = RunReader(cut)
    with r:
        assert not r.indexed and r.warnings
        got = list(r.frames())
        assert r.metadata == metadata  # every field, read back as it was written
        assert r.result is None  # the writer never finished
        assert len(r.meshes()) == 2
    n = len(got)
    assert 1 <= n < FRAMES
    # exactly the frames whose chunks lie wholly in the first half
    with open(result.mcap_path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    whole = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= len(data) // 2]
    assert n == len(whole) - 1  # the first chunk is the scene's
    assert [g.index for g in got] == list(range(n))
    for a, b in zip(frames, got, strict=False):
        assert np.array_equal(b.contacts.impulse, a.contacts.impulse)


def test_frame_without_particles_or_bodies_round_trips(run, tmp_path: Path) -> None:
    # every water particle lost: no colour field, empty clouds; still one message per topic
    from tsim.sim.state import BodyStates, ContactLog, FluidState, Frame, FrameStats, RigidContactLog

    _, _, metadata, meshes = run
    z3 = np.zeros((0, 3))
    frame = Frame(
        index=0,
        time=0.25,
        fluid=FluidState(z3, z3, np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64)),
        contacts=ContactLog.empty(),
        rigid_contacts=RigidContactLog.empty(),
        colour=None,
        bodies=BodyStates((), z3, np.zeros((0, 4)), z3, z3),
        stats=FrameStats(0.25, 10, 0.025, 0, 972, 0.0, 0.0, 1.5),
    )
    with RunWriter(tmp_path / "e.mcap", metadata=metadata, meshes=meshes) as w:
        w.write_frame(frame)
    with RunReader(tmp_path / "e.mcap") as r:
        (back,) = list(r.frames())
    assert back.colour is None and back.fluid.n == 0 and back.contacts.n == 0
    assert back.bodies.names == () and back.stats == frame.stats and back.time == 0.25


# ---------------------------------------------------------------------- nothing lost
def _start(tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    # 1500 frames: still running when signalled
    scene = write_scene(tmp_path, crate_run("rec", duration=30.0), "long.toml")
    out = tmp_path / "out.mcap"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tsim",
            "record",
            str(scene),
            "-o",
            str(out),
            "--rerun",
            "off",
            "-q",
            "--threads",
            "1",
        ],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    return proc, out


def _frames_on_disk(path: Path) -> int:
    if not path.exists() or path.stat().st_size < 1000:
        return 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning)
        try:
            with RunReader(path) as r:
                return r.frame_count
        except RecordingError:  # the metadata are not all out yet
            return 0


def _wait_for_frames(proc: subprocess.Popen, out: Path, n: int, timeout: float = 120.0) -> int:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, proc.communicate()
        seen = _frames_on_disk(out)
        if seen >= n:
            return seen
        time.sleep(0.05)
    proc.kill()
    raise AssertionError(f"no {n} frames in {timeout} s")


@pytest.mark.parametrize(
    ("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"]
)
def test_signal_finishes_the_file_with_every_frame(tmp_path: Path, sig, code) -> None:
    proc, out = _start(tmp_path)
    seen = _wait_for_frames(proc, out, 3)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert "Traceback" not in err and "interrupted by" in err
    with RunReader(out) as r:
        assert r.indexed and r.summary is not None and r.warnings == []
        assert r.result["status"] == "interrupted"
        n = r.frame_count
        assert n >= seen
        assert [f.index for f in r.frames()] == list(range(n))


def test_sigkill_leaves_every_finished_frame_readable(tmp_path: Path) -> None:
    proc, out = _start(tmp_path)
    seen = _wait_for_frames(proc, out, 3)
    proc.kill()
    proc.communicate(timeout=60)
    with pytest.warns(RecordingWarning, match="unfinished"):
        r = RunReader(out)
    with r:
        assert not r.indexed
        n = r.frame_count
        assert n >= seen
        assert [f.index for f in r.frames()] == list(range(n))


def test_signal_during_a_write_is_held_until_the_frame_is_written(tmp_path: Path) -> None:
    # SIGINT arrives while frame 2 is being written: frame 2 is still written whole
    class Interrupting(RunWriter):
        def write_frame(self, frame, checkpoint=None):
            if frame.index == 2:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)  # the handler runs here, inside the write
            super().write_frame(frame, checkpoint)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("tsim.record.recorder.RunWriter", Interrupting)
        result = record(
            parse_scene(TABLES),
            out=tmp_path / "i.mcap",
            rerun="off",
            frames=FRAMES,
            threads=1,
            progress=False,
        )
    assert result.status == "interrupted" and result.exit_code == 130
    assert result.frames == 3
    with RunReader(tmp_path / "i.mcap") as r:
        assert r.indexed and [f.index for f in r.frames()] == [0, 1, 2]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers restored


@pytest.mark.parametrize("fate", ["converted", "swallowed", "finalizer", "weakref_callback"])
def test_signal_whose_exception_a_library_mangles_still_interrupts(tmp_path: Path, fate) -> None:
    # CI caught numpy's np.unique(axis=0) reporting the SIGINT raised inside its structured
    # comparison as "TypeError: Cannot compare structured arrays": the run then ended as an
    # error. Here a step is interrupted inside code that turns the exception into a TypeError,
    # or swallows it; either way the run ends as interrupted with the frames it finished.
    # CI caught it a second time inside llvmlite's ObjectRef.__del__ (numba compiling): an
    # exception there is printed as "Exception ignored ... Traceback" and dropped; "finalizer"
    # lands the signal in a __del__, which must print nothing and still end the run;
    # "weakref_callback" in a callback the guard cannot recognise as a finalizer (the exception
    # is raised, and Python hands it to sys.unraisablehook, which the guard keeps quiet).
    step = Simulation._step
    calls = {"n": 0}

    class Target:
        pass

    class Disposed:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler runs here, inside the finalizer

    def mangling_step(self, outputs):
        calls["n"] += 1
        if calls["n"] == 2 * self.steps_per_frame + 3 and fate == "finalizer":
            Disposed()  # made and dropped: its __del__ runs now
        elif calls["n"] == 2 * self.steps_per_frame + 3 and fate == "weakref_callback":
            obj = Target()
            ref = weakref.ref(obj, lambda _r: (os.kill(os.getpid(), signal.SIGINT), time.sleep(0.05)))
            del obj  # the callback runs now
            assert ref() is None
        elif calls["n"] == 2 * self.steps_per_frame + 3:  # during frame 3
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)  # the handler raises here
            except BaseException as e:
                if fate == "converted":
                    raise TypeError("Cannot compare structured arrays") from e
        step(self, outputs)

    printed = []  # what Python would print as "Exception ignored in ..."
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Simulation, "_step", mangling_step)
        mp.setattr(sys, "unraisablehook", printed.append)
        result = record(
            parse_scene(TABLES),
            out=tmp_path / "m.mcap",
            rerun="off",
            frames=FRAMES,
            threads=1,
            progress=False,
        )
    assert result.status == "interrupted" and result.exit_code == 130, result.message
    assert not printed, [str(u.exc_value) for u in printed]
    # converted: frame 2 is the last finished; swallowed, finalizer: frame 3 is computed, but the check
    # before it is written stops the run, so it is not written (the signal came before it ended)
    with RunReader(tmp_path / "m.mcap") as r:
        assert r.indexed and [f.index for f in r.frames()] == [0, 1, 2]
        assert r.result["status"] == "interrupted"


def test_blowup_keeps_the_frames_before_it_and_exits_3(tmp_path: Path, monkeypatch, capsys) -> None:
    step = Simulation._step  # the one time step, whether frames() or step() takes it
    calls = {"n": 0}

    def failing_step(self, outputs):
        calls["n"] += 1
        if calls["n"] > 2 * self.steps_per_frame + 3:  # during frame 3
            raise SimulationBlowup(f"numerical blow-up at t = {self.time:.6g} s (injected)")
        step(self, outputs)

    monkeypatch.setattr(Simulation, "_step", failing_step)
    result = record(
        parse_scene(TABLES), out=tmp_path / "b.mcap", rerun="off", frames=FRAMES, threads=1, progress=False
    )
    assert result.status == "blowup" and "injected" in result.message and result.exit_code == 3
    with RunReader(tmp_path / "b.mcap") as r:
        assert r.indexed and [f.index for f in r.frames()] == [0, 1, 2]
        assert r.result["status"] == "blowup"

    calls["n"] = 0
    scene = write_scene(tmp_path, TABLES, "s.toml")
    code = main(
        ["record", str(scene), "-o", str(tmp_path / "c.mcap"), "--rerun", "off", "-q", "--threads", "1"]
    )
    assert code == EXIT_BLOWUP
    err = capsys.readouterr().err
    assert "injected" in err and "kept the 3 frames" in err
    with RunReader(tmp_path / "c.mcap") as r:
        assert r.frame_count == 3


# ---------------------------------------------------------------------- the command line
def test_record_cli_default_path_and_bad_input(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    good = write_scene(tmp_path, TABLES, "s.toml")
    assert main(["record", str(good), "--frames", "2", "--rerun", "off", "-q", "--threads", "1"]) == 0
    with RunReader(tmp_path / "runs" / "rec.mcap") as r:
        assert r.frame_count == 2
    assert "impulse on each surface" in capsys.readouterr().out
    bad = write_scene(tmp_path, edited(TABLES, {"run.fsp": 3}), "bad.toml")
    assert main(["record", str(bad), "-o", str(tmp_path / "bad.mcap"), "--rerun", "off"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "run.fsp" in err and str(bad) in err and "Traceback" not in err
    assert not (tmp_path / "bad.mcap").exists()


def test_recording_without_rerun_never_imports_it(tmp_path: Path) -> None:
    code = (
        "import sys\nfrom tsim.record.recorder import record\nfrom tsim.sim.scene import parse_scene\n"
        f"r = record(parse_scene({TABLES!r}), out={str(tmp_path / 'o.mcap')!r}, rerun='off', "
        "frames=2, threads=1, progress=False)\n"
        "assert r.frames == 2\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rerun', 'rerun_bindings') "
        "or m == 'tsim.record.rerun_log'))\n"
    )
    p = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1] == "[]"


# ---------------------------------------------------------------------- with Rerun
def test_record_save_and_view_rebuild_the_rrd(tmp_path: Path, capsys) -> None:
    scene = write_scene(tmp_path, TABLES, "s.toml")
    out = tmp_path / "r.mcap"
    assert main(["record", str(scene), "-o", str(out), "--frames", "3", "-q", "--threads", "1"]) == 0
    assert out.with_suffix(".rrd").stat().st_size > 0  # --rerun save is the default
    rebuilt = tmp_path / "view.rrd"
    assert main(["view", str(out), "--save", str(rebuilt), "-q"]) == 0
    assert rebuilt.stat().st_size > 0
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if rerun is not None:
        for rrd in (out.with_suffix(".rrd"), rebuilt):
            v = subprocess.run(
                [rerun, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120
            )
            assert v.returncode == 0, v.stdout + v.stderr


def test_view_rejects_a_non_recording(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"\0" * 100)
    assert main(["view", str(bad), "--save", str(tmp_path / "x.rrd")]) == EXIT_BAD_INPUT
    assert "not an MCAP file" in capsys.readouterr().err
