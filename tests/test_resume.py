"""tsim record --resume: a killed or stopped run goes on from its last checkpoint as if it had
never stopped. The test scene has walls, a fixed block and a floating crate (Bullet's body, in
contact with the floor and the water), so that every part of the state must come back."""

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from same_recording import differences, impulse_totals
from scenes import write_scene

from tsim.cli import EXIT_BAD_INPUT, main
from tsim.record.reader import RecordingError, RecordingWarning, RunReader

TABLES = {
    "run": {"name": "resume", "duration": 0.8, "fps": 50, "checkpoint_every": 4},
    "fluid": {"spacing": 0.04},
    "domain": {"min": [0, 0, 0], "max": [0.8, 0.4, 0.5]},
    "water": [{"min": [0, 0, 0], "max": [0.3, 0.4, 0.3]}],
    "structure": [{"name": "block", "min": [0.55, 0.1, 0], "max": [0.65, 0.3, 0.15]}],
    "body": [{"name": "crate", "min": [0.35, 0.15, 0.0], "max": [0.45, 0.25, 0.1], "density": 500}],
    # gauges every step and at a rate, a sensor on the block, and the force history at a rate: a
    # resumed run samples them as the unbroken one does
    "gauge": [
        {"name": "level", "at": [0.45, 0.2]},
        {"name": "sensor", "at": [0.55, 0.2, 0.05], "rate": 120},
    ],
}
TABLES["run"]["force_rate"] = 300.0
FRAMES = 41  # 0.8 s at 50 fps, frame 0 included
ENV = dict(os.environ, NUMBA_NUM_THREADS="1")


def _tsim(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run(
        [sys.executable, "-m", "tsim", *args], env=ENV, capture_output=True, text=True, timeout=600
    )
    if check:
        assert p.returncode == 0, p.stderr
    return p


def _frames_now(path: Path) -> int:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with RunReader(path) as r:
                return r.frame_count
    except (RecordingError, OSError, ValueError):
        return 0


def _stop_when(args: list[str], out: Path, frames: int, sig: int = signal.SIGKILL) -> None:
    """`tsim *args` stopped by `sig` once `out` holds at least `frames` frames (or once it ended)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "tsim", *args], env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 300
        while _frames_now(out) < frames and proc.poll() is None:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        if proc.poll() is None:
            proc.send_signal(sig)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()


def _record_until(scene: Path, out: Path, frames: int, sig: int = signal.SIGKILL) -> None:
    """`tsim record` killed by `sig` once `out` holds at least `frames` frames."""
    _stop_when(
        ["record", str(scene), "-o", str(out), "--rerun", "off", "-q", "--threads", "1"], out, frames, sig
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with RunReader(out) as r:
            assert r.result is None or r.result["status"] != "complete", "the run ended before it was stopped"


@pytest.fixture(scope="module")
def unbroken(tmp_path_factory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("unbroken")
    scene = write_scene(folder, TABLES, "resume.toml")
    out = folder / "unbroken.mcap"
    _tsim("record", str(scene), "-o", str(out), "--rerun", "off", "-q", "--threads", "1")
    return scene, out


def _only_the_resumes_differ(a: Path, b: Path) -> None:
    # every frame, checkpoint, metadata record and mesh identical to the bit, but the record
    # of the resumes themselves: the default mode goes on exactly, Bullet's bodies included
    # (their state comes back as Bullet's own snapshot, with its contact manifolds, into a world
    # built afresh, as the unbroken run rebuilds its own at each checkpoint: RigidWorld.rebuild)
    diff = differences(a, b)
    assert [d for d in diff if not d.startswith("metadata 'resumes'")] == []
    ta, tb = impulse_totals(a), impulse_totals(b)
    assert ta.keys() == tb.keys() and all(np.array_equal(ta[k], tb[k]) for k in ta)


def test_a_killed_run_resumed_is_the_unbroken_run(unbroken, tmp_path: Path) -> None:
    scene, full = unbroken
    out = tmp_path / "resume.mcap"
    _record_until(scene, out, 14)  # killed between the checkpoints of frames 12 and 16
    with pytest.warns(RecordingWarning, match="unfinished"), RunReader(out) as r:
        assert r.result is None and 14 <= r.frame_count < FRAMES
        assert r.checkpoint_times()[-1] >= 0.24
    p = _tsim("record", "--resume", str(out), "--rerun", "off", "-q", "--threads", "1")
    assert "41 frames" in p.stdout
    _only_the_resumes_differ(full, out)
    with RunReader(out) as r:
        assert r.result["status"] == "complete" and r.frame_count == FRAMES
        (resumed,) = r.metadata.resumes
        # from frame 12 or 16 as a rule; a loaded machine's poll (it reads the whole file) can see
        # the 14th frame late, and the kill land after frame 20: any checkpoint goes on to the bit
        assert resumed["forced"] is False and resumed["from_frame"] in range(12, FRAMES - 1, 4)
    # and the analysis of the resumed run is the unbroken run's
    for run in (full, out):
        _tsim("analyze", str(run), "-o", str(tmp_path / run.stem), "-q", "--no-render")
    a, b = (json.loads((tmp_path / n / "summary.json").read_text()) for n in (full.stem, out.stem))
    assert a.pop("file") != b.pop("file")  # the one thing that may differ: where each file is
    assert a == b


def test_a_run_resumed_twice_and_stopped_by_sigint(unbroken, tmp_path: Path) -> None:
    scene, full = unbroken
    out = tmp_path / "twice.mcap"
    _record_until(scene, out, 6, signal.SIGINT)  # stopped: the file is finished, "interrupted"
    with RunReader(out) as r:
        assert r.result["status"] == "interrupted"
    # the resumed run killed again, then resumed again
    _stop_when(["record", "--resume", str(out), "--rerun", "off", "-q", "--threads", "1"], out, 22)
    _tsim("record", "--resume", str(out), "--rerun", "off", "-q", "--threads", "1")
    _only_the_resumes_differ(full, out)
    with RunReader(out) as r:
        assert len(r.metadata.resumes) in (1, 2)  # 1 if the second run finished before the kill


def test_resuming_a_complete_run_has_nothing_to_do(unbroken, capsys) -> None:
    _, full = unbroken
    before = full.read_bytes()
    assert main(["record", "--resume", str(full), "--rerun", "off", "-q"]) == 0
    assert "nothing to resume" in capsys.readouterr().err
    assert full.read_bytes() == before


def test_resuming_with_another_scene_is_refused_unless_forced(unbroken, tmp_path: Path) -> None:
    scene, _ = unbroken
    changed = write_scene(tmp_path, {**TABLES, "physics": {"gravity": [0, 0, -9.7]}}, "resume.toml")
    out = tmp_path / "other.mcap"
    _record_until(scene, out, 6)
    p = _tsim("record", "--resume", str(out), str(changed), "--rerun", "off", "-q", check=False)
    assert p.returncode == EXIT_BAD_INPUT
    assert "changed since the recording" in p.stderr and "--force" in p.stderr and "Traceback" not in p.stderr
    _tsim("record", "--resume", str(out), str(changed), "--force", "--rerun", "off", "-q", "--threads", "1")
    with RunReader(out) as r:
        assert r.result["status"] == "complete" and r.metadata.resumes[0]["forced"] is True


def test_record_does_not_overwrite_an_unfinished_recording(unbroken, tmp_path: Path) -> None:
    scene, _ = unbroken
    out = tmp_path / "keep.mcap"
    _record_until(scene, out, 3)
    size = out.stat().st_size
    p = _tsim("record", str(scene), "-o", str(out), "--rerun", "off", "-q", check=False)
    assert p.returncode == EXIT_BAD_INPUT
    assert "unfinished recording" in p.stderr and f"--resume {out}" in p.stderr
    assert out.stat().st_size == size
    _tsim("record", str(scene), "-o", str(out), "--rerun", "off", "-q", "--overwrite", "--frames", "2")
    with RunReader(out) as r:
        assert r.result["status"] == "complete" and r.frame_count == 2


# periodic along y: the water runs through the seam (0.4 m/s, the period 0.24 m) past a block
# beside it, under a level gauge across it; a resumed run wraps, meets the block and reads the
# gauge as the unbroken one does
PERIODIC = {
    "run": {"name": "resume_periodic", "duration": 0.6, "fps": 50, "checkpoint_every": 4},
    "fluid": {"spacing": 0.04},
    "domain": {"min": [0, 0, 0], "max": [0.8, 0.24, 0.5], "periodic": ["y"]},
    "water": [{"min": [0, 0, 0], "max": [0.3, 0.24, 0.3], "velocity": [0.0, 0.4, 0.0]}],
    "structure": [{"name": "block", "min": [0.45, 0.02, 0], "max": [0.55, 0.1, 0.15]}],
    "gauge": [{"name": "seam", "at": [0.2, 0.0]}],
}


def test_a_killed_periodic_run_resumed_is_the_unbroken_run(tmp_path: Path) -> None:
    scene = write_scene(tmp_path, PERIODIC, "periodic.toml")
    full, out = tmp_path / "unbroken.mcap", tmp_path / "resumed.mcap"
    _tsim("record", str(scene), "-o", str(full), "--rerun", "off", "-q", "--threads", "1")
    _record_until(scene, out, 10)  # killed between the checkpoints of frames 8 and 12
    _tsim("record", "--resume", str(out), "--rerun", "off", "-q", "--threads", "1")
    _only_the_resumes_differ(full, out)
    with RunReader(out) as r:
        assert r.result["status"] == "complete" and r.frame_count == 31
        assert r.metadata.domain.periodic == ("y",)
        # 8 or 12 as a rule; later where a loaded machine's poll saw the 10th frame late
        assert r.metadata.resumes[0]["from_frame"] in range(8, 30, 4)


def test_the_bullet_coupling_is_refused_clearly(tmp_path: Path) -> None:
    tables = {**TABLES, "fluid": {"spacing": 0.06, "coupling": "bullet"}}
    tables.pop("body")
    scene = write_scene(tmp_path, tables, "bullet.toml")
    out = tmp_path / "bullet.mcap"
    _record_until(scene, out, 2)
    p = _tsim("record", "--resume", str(out), "--rerun", "off", "-q", check=False)
    assert p.returncode == EXIT_BAD_INPUT and "coupling = 'bullet' cannot be resumed" in p.stderr


def test_the_resume_options_are_checked(unbroken, capsys) -> None:
    scene, full = unbroken
    assert main(["record", "--resume", str(full), "--duration", "1"]) == EXIT_BAD_INPUT
    assert "--duration does not go with --resume" in capsys.readouterr().err
    assert main(["record", str(scene), "--force"]) == EXIT_BAD_INPUT
    assert "--force goes with --resume" in capsys.readouterr().err
    assert main(["record"]) == EXIT_BAD_INPUT
    assert "expected SCENE.toml" in capsys.readouterr().err
    assert main(["record", "--resume", str(full.with_name("nothing.mcap"))]) == EXIT_BAD_INPUT
    assert "no such recording" in capsys.readouterr().err


# ------------------------------------------------------------------ a forged checkpoint
def _forged(unbroken, tmp_path: Path, edit) -> Path:
    """The unbroken recording with its last checkpoint's /checkpoint JSON edited by `edit`."""
    import forge

    _, full = unbroken
    rec = forge.load(full)
    forge.edit_json(rec.on("/checkpoint")[-1], edit)
    return forge.save(rec, tmp_path / "forged.mcap")


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda c: c.update(particles=c["particles"] + 1), "particles"),
        (lambda c: c.update(bullet="not base64!"), "bullet"),
        (lambda c: c.update(surface_impulse=c["surface_impulse"][:1]), "surface_impulse"),
        (lambda c: c.update(bodies=[[0.0] * 12]), "bodies"),
        (lambda c: c.update(t=float("nan")), "t"),
        (lambda c: c.update(steps=-3), "steps"),
    ],
)
def test_a_forged_checkpoint_is_refused_by_name(unbroken, tmp_path: Path, edit, field: str) -> None:
    # a recording is untrusted input: a checkpoint is checked field by field before a run
    # would go on from it
    path = _forged(unbroken, tmp_path, edit)
    with RunReader(path) as r:
        with pytest.raises(RecordingError, match=field):
            r.checkpoint(r.checkpoint_times()[-1])


def test_a_wavemaker_run_resumed_is_the_unbroken_run(tmp_path: Path) -> None:
    # the paddle's phase is the run's time: the resumed run puts it where its motion says at the
    # checkpoint's time, and goes on to the bit (its pose on /wavemakers included)
    tables = {
        "run": {"name": "paddle", "duration": 0.4, "fps": 50, "checkpoint_every": 4},
        "fluid": {"spacing": 0.02},
        "domain": {"min": [0, 0, 0], "max": [0.6, 0.08, 0.15]},
        "water": [{"min": [0.05, 0, 0], "max": [0.6, 0.08, 0.06]}],
        "wavemaker": [{"name": "paddle", "x0": 0.05, "wave": "solitary", "height": 0.02, "depth": 0.06}],
    }
    scene = write_scene(tmp_path, tables, "paddle.toml")
    full, out = tmp_path / "full.mcap", tmp_path / "resumed.mcap"
    _tsim("record", str(scene), "-o", str(full), "--rerun", "off", "-q", "--threads", "1")
    _record_until(scene, out, 10)
    _tsim("record", "--resume", str(out), "--rerun", "off", "-q", "--threads", "1")
    _only_the_resumes_differ(full, out)
    with RunReader(out) as r:
        assert r.frame_count == 21 and r.metadata.resumes[0]["from_frame"] >= 8
        assert r.frame(20).wavemakers.position[0, 0] > 0.0  # the paddle moved


def test_resuming_with_a_changed_input_file_is_refused_unless_forced(tmp_path: Path) -> None:
    # the scene file is the same, but the paddle record it reads changed: refused by its key
    # (a run's inputs are the scene and every file it names), exit 2; --force goes on, recorded
    motion = tmp_path / "paddle.csv"
    motion.write_text("t,x\n0,0\n0.1,0\n0.4,0.03\n")
    tables = {
        "run": {"name": "csv", "duration": 0.4, "fps": 50, "checkpoint_every": 4},
        "fluid": {"spacing": 0.02},
        "domain": {"min": [0, 0, 0], "max": [0.6, 0.08, 0.15]},
        "water": [{"min": [0.05, 0, 0], "max": [0.6, 0.08, 0.06]}],
        "wavemaker": [{"name": "paddle", "x0": 0.05, "motion": "paddle.csv"}],
    }
    scene = write_scene(tmp_path, tables, "csv.toml")
    out = tmp_path / "csv.mcap"
    _record_until(scene, out, 10)
    motion.write_text("t,x\n0,0\n0.1,0\n0.4,0.05\n")
    p = _tsim("record", "--resume", str(out), "--rerun", "off", "-q", "--threads", "1", check=False)
    assert p.returncode == EXIT_BAD_INPUT and "Traceback" not in p.stderr, p.stderr
    assert "wavemaker[0].motion changed" in p.stderr and "--force" in p.stderr, p.stderr
    _tsim("record", "--resume", str(out), "--force", "--rerun", "off", "-q", "--threads", "1")
    with RunReader(out) as r:
        assert r.result["status"] == "complete" and r.metadata.resumes[-1]["forced"] is True


# ------------------------------------------------------------------ Bullet's state outside its snapshot
# Two bodies among the water, the walls and a block, that end against the block and each other:
# several contact manifolds at once, met in an order that a world restored from a snapshot does not
# share. Without the rebuild (Simulation.checkpoint, RigidWorld.rebuild), resumed from frame 25 this
# run's bodies part from the unbroken run's at frame 28, by 1.2 cm or cm/s at frame 40 (pybullet
# 3.2.7); from the checkpoints at 5 to 20, by chance, not at all.
TWO_BODIES = {
    "run": {"name": "two_bodies", "duration": 0.8, "fps": 50, "checkpoint_every": 25},
    "fluid": {"spacing": 0.04},
    "domain": {"min": [0, 0, 0], "max": [0.8, 0.4, 0.5]},
    "water": [{"min": [0, 0, 0], "max": [0.3, 0.4, 0.3]}],
    "structure": [{"name": "block", "min": [0.62, 0.1, 0], "max": [0.7, 0.3, 0.15]}],
    "body": [
        {"name": "crate", "min": [0.35, 0.12, 0.0], "max": [0.45, 0.2, 0.1], "density": 500},
        {"name": "box", "min": [0.47, 0.18, 0.0], "max": [0.55, 0.28, 0.08], "density": 800},
    ],
}


def test_two_bodies_restored_in_a_fresh_simulation_go_on_to_the_bit() -> None:
    # the smallest reproduction, in one process: a run checkpointed at frame 25, and a fresh
    # Simulation restored from that checkpoint, compared frame by frame with no tolerance
    from tsim.sim.scene import parse_scene
    from tsim.sim.solver import Simulation

    scene = parse_scene(TWO_BODIES)
    with Simulation(scene, threads=1) as full:
        frames, cp = {}, None
        for f in full.frames():
            frames[f.index] = f
            if f.index == 25:
                cp = full.checkpoint()
    with Simulation(scene, threads=1) as resumed:
        resumed.restore(cp)
        done = 0
        for f in resumed.frames():
            g = frames[f.index]
            for a, b in (
                (f.bodies.position, g.bodies.position),
                (f.bodies.velocity, g.bodies.velocity),
                (f.bodies.quaternion, g.bodies.quaternion),
                (f.fluid.x, g.fluid.x),
                (f.fluid.v, g.fluid.v),
            ):
                np.testing.assert_array_equal(a, b, err_msg=f"frame {f.index}")
            done += 1
    assert done == FRAMES - 26
    assert np.abs(frames[40].bodies.position - frames[25].bodies.position).max() < 0.05  # at rest


def test_two_bodies_killed_and_resumed_are_the_unbroken_run(tmp_path: Path) -> None:
    # the same through the command line, with a real SIGKILL: one checkpoint (frame 25), so the
    # resume goes on from it wherever after frame 26 the kill lands
    scene = write_scene(tmp_path, TWO_BODIES, "two.toml")
    full, out = tmp_path / "unbroken.mcap", tmp_path / "resumed.mcap"
    _tsim("record", str(scene), "-o", str(full), "--rerun", "off", "-q", "--threads", "1")
    _record_until(scene, out, 27)
    _tsim("record", "--resume", str(out), "--rerun", "off", "-q", "--threads", "1")
    _only_the_resumes_differ(full, out)
    with RunReader(out) as r:
        assert r.frame_count == FRAMES and r.metadata.resumes[0]["from_frame"] == 25


def test_a_rebuilt_bullet_world_is_the_same_whatever_came_before() -> None:
    # RigidWorld alone (no fluid): boxes pushed about among posts. restore() into a fresh world
    # brings back the poses, velocities and contact manifolds, not the order Bullet's solver visits
    # the manifolds in (the order the pairs were met over the run): here the runs part within 600
    # steps (pybullet 3.2.7). rebuild() gives the checkpointing world and a fresh one, stepped
    # otherwise before, the same state: the same steps after, to the bit.
    from tsim.sim.geometry import box_mesh
    from tsim.sim.rigid import RigidWorld

    def world() -> RigidWorld:
        rng = np.random.default_rng(4)  # a layout where restore() alone is not enough
        w = RigidWorld(dt=1 / 240)
        w.add_walls((-0.6, -0.6, 0), (0.6, 0.6, 0.5), thickness=0.1)
        for k in range(6):
            c = rng.uniform(-0.5, 0.5, 2)
            w.add_static_box(f"post{k}", (c[0] - 0.05, c[1] - 0.05, 0), (c[0] + 0.05, c[1] + 0.05, 0.2))
        for k in range(2):
            c = rng.uniform(-0.4, 0.4, 2)
            lo, hi = (c[0] - 0.05, c[1] - 0.05, 0.0), (c[0] + 0.05, c[1] + 0.05, 0.1)
            w.add_body(f"box{k}", box_mesh(lo, hi), mass=1.0, is_box=True)
        return w

    def push(w: RigidWorld, steps: range) -> None:
        for i in steps:
            for j in range(2):
                w.apply_impulse(
                    j, [0.02 * np.cos(0.01 * i + j), 0.02 * np.sin(0.013 * i + 2 * j), 0], [0, 0, 0]
                )
            w.step()

    with world() as plain, world() as a, world() as restored, world() as rebuilt:
        push(plain, range(400))  # what a run did before the rebuild: it went on in its own world
        push(a, range(400))
        snapshot, states = a.snapshot(), a.base_states()
        restored.restore(snapshot, states)  # what a resume did
        a.rebuild(snapshot, states)
        push(rebuilt, range(7))  # another history before: the rebuild leaves none of it
        rebuilt.rebuild(snapshot, states)
        for w in (plain, a, restored, rebuilt):
            push(w, range(400, 1000))
        assert np.abs(restored.base_states() - plain.base_states()).max() > 1e-4
        np.testing.assert_array_equal(rebuilt.base_states(), a.base_states())
