"""The environment misbehaving: a full disk, Ctrl-C at every moment, a killed `--rerun serve`,
ports taken by others, long queries; and the smaller option and scene checks. Real processes,
real signals, a real tmpfs."""

import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from scenes import block_run, edited, write_scene
from test_hostile import TSIM, tsim

ENV = {**os.environ, "NUMBA_NUM_THREADS": "1"}


def scene(tmp_path: Path, duration: float = 1.0) -> Path:
    """The block scene (tests/scenes.py) run for `duration` s, as tmp_path/scene.toml."""
    return write_scene(tmp_path, block_run("faults", duration=duration))


def record_args(tmp_path: Path, duration: float, out: Path, *, rerun: str | None = "off") -> list:
    """`tsim record` of the scene into `out` on one thread, quiet; --rerun given unless None."""
    args = ["record", scene(tmp_path, duration), "-o", out, "--threads", "1", "-q"]
    return args if rerun is None else [*args, "--rerun", rerun]


_STARTED: list[subprocess.Popen] = []  # the tsim processes start() made, reaped after each test


@pytest.fixture(autouse=True)
def _reap_started():
    """A test that fails before its tsim has exited (a Ctrl-C that did not stop it) leaves no
    process running on: each one start() made is killed after the test."""
    yield
    while _STARTED:
        p = _STARTED.pop()
        if p.poll() is None:
            p.kill()
            p.wait(timeout=30)


def start(args, cwd: Path) -> tuple[subprocess.Popen, Path]:
    err = cwd / f"stderr-{time.monotonic_ns()}.txt"
    p = subprocess.Popen(
        [*TSIM, *map(str, args)], cwd=cwd, env=ENV, stdout=subprocess.DEVNULL, stderr=open(err, "w")
    )
    _STARTED.append(p)
    return p, err


def wait_for(pred, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


# ---------------------------------------------------------------------------- 9. a full disk
@pytest.fixture
def tiny_fs(tmp_path):
    """A 2 MiB tmpfs: a recording of this scene needs ~2.5 MB (MCAP and .rrd), so it fills."""
    d = tmp_path / "tiny"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(d)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {r.stderr.decode().strip()}")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], check=False)


def test_full_disk_stops_the_run_with_both_files_whole(tmp_path, tiny_fs) -> None:
    rc, out, err, _ = tsim(*record_args(tmp_path, 1.0, tiny_fs / "run.mcap", rerun=None), cwd=tmp_path)
    assert rc == 2 and "Traceback" not in err and "nearly full" in err, err
    assert "No space left" not in err  # stopped before the disk filled: nobody met ENOSPC
    rc, out, err2, _ = tsim(
        "analyze", tiny_fs / "run.mcap", "-o", tmp_path / "a", "--no-render", "-q", cwd=tmp_path
    )
    assert rc == 0 and "warning" not in err2, err2  # a finished file, every frame readable
    kept = int(err.split("kept the ")[1].split()[0])
    assert f"{kept} of {kept} frames" in out
    rerun = Path(sys.executable).with_name("rerun")
    v = subprocess.run([str(rerun), "rrd", "verify", str(tiny_fs / "run.rrd")], capture_output=True)
    assert v.returncode == 0, v.stderr


def test_already_full_disk_is_a_clean_error(tmp_path, tiny_fs) -> None:
    with open(tiny_fs / "filler", "wb") as f:
        try:
            f.write(bytes(4 << 20))
        except OSError:
            pass  # ENOSPC: full, as wanted
    for rerun in ("save", "off"):
        rc, out, err, _ = tsim(*record_args(tmp_path, 1.0, tiny_fs / "run.mcap", rerun=rerun), cwd=tmp_path)
        assert rc == 2 and "Traceback" not in err, err


def test_full_disk_while_analysing_is_a_clean_error(tmp_path, tiny_fs) -> None:
    rc, _, err, _ = tsim(*record_args(tmp_path, 0.2, tmp_path / "run.mcap"), cwd=tmp_path)
    assert rc == 0, err
    with open(tiny_fs / "filler", "wb") as f:
        f.write(bytes(2_000_000))  # ~90 kB left: the first frames' VTK files fit, not the rest
    rc, out, err, _ = tsim(
        "analyze", tmp_path / "run.mcap", "-o", tiny_fs / "a", "--no-render", "-q", cwd=tmp_path
    )
    assert rc == 2 and "Traceback" not in err and "cannot write" in err, err


# ---------------------------------------------------------------------------- 7. Ctrl-C
# The moments: in the interpreter's start, during the imports (numba, trimesh, pybullet: ~1 s),
# while the scene is built and numba's cached kernels load, and in the run.
@pytest.mark.parametrize("delay", [0.05, 0.2, 0.4, 0.7, 1.0, 1.5, 3.0])
def test_ctrl_c_at_any_moment_of_record_exits_130(tmp_path, delay) -> None:
    p, err = start(record_args(tmp_path, 5.0, tmp_path / "run.mcap"), tmp_path)
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    try:
        rc = p.wait(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()
        pytest.fail(f"Ctrl-C at {delay} s was lost: still running 60 s later")
    text = err.read_text()
    ours = [ln for ln in text.splitlines() if ln.lstrip().startswith("File ") and _our_file(ln)]
    if delay < 0.1 and "Traceback" in text and not ours:
        # Before the first line of tsim/cli.py runs (the interpreter's site, the editable
        # install's finder, runpy: the first ~50 ms, measured) Python's own handler is all there
        # is: the traceback and the exit code (1 inside site, -2 after) are the interpreter's,
        # and no code of ours can act. It stopped; that is what is left to check there.
        assert rc != 0, text
        return
    assert rc in (130, -signal.SIGINT), text  # -2: before tsim's first line took SIGINT over
    assert "Traceback" not in text, text


def _our_file(line: str) -> bool:
    path = line.split('"')[1] if '"' in line else ""
    return any(f"/{layer}/" in path for layer in ("tsim", "sim", "record", "analyze"))


def test_ctrl_c_that_a_library_drops_before_the_guard_still_interrupts(tmp_path) -> None:
    # Measured: a Ctrl-C 1.65 s into `tsim record` landed in llvmlite's object-cache callback
    # (numba loading the kernels, before the recorder's signal guard is in place), whose
    # exception ctypes prints and drops: the run went on to its end and exited 0 (the test above
    # caught it about once in ten). Here the simulation is built right after a KeyboardInterrupt
    # that is swallowed as that callback swallows it: the command still stops, exit 130, and the
    # recording is finished and says "interrupted".
    out = tmp_path / "run.mcap"
    args = [str(a) for a in record_args(tmp_path, 5.0, out)]
    code = f"""
import os, signal, sys, time
from tsim.sim import solver
build = solver.Simulation.__init__
def dropping(self, *a, **k):
    try:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the handler raises KeyboardInterrupt here
    except BaseException:
        pass  # dropped, as in a ctypes callback
    build(self, *a, **k)
solver.Simulation.__init__ = dropping
from tsim.cli import main
sys.exit(main({args!r}))
"""
    p = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=120
    )
    assert p.returncode == 130 and "Traceback" not in p.stderr, p.stderr
    from tsim.record.reader import RunReader

    with RunReader(out) as r:
        assert r.result is not None and r.result["status"] == "interrupted", r.result


@pytest.mark.parametrize("command", ["analyze", "query", "view"])
def test_ctrl_c_during_start_up_of_the_readers(tmp_path, command) -> None:
    rc, _, err, _ = tsim(*record_args(tmp_path, 0.1, tmp_path / "run.mcap"), cwd=tmp_path)
    args = {
        "analyze": ["analyze", tmp_path / "run.mcap", "-o", tmp_path / "a", "-q"],
        "query": ["query", tmp_path / "run.mcap", "SELECT 1"],
        "view": ["view", tmp_path / "run.mcap", "--save", tmp_path / "v.rrd", "-q"],
    }[command]
    for delay in (0.3, 0.8):
        p, err = start(args, tmp_path)
        time.sleep(delay)
        p.send_signal(signal.SIGINT)
        rc = p.wait(timeout=60)
        text = err.read_text()
        # 0: it had already finished; -2: the signal came as the interpreter was exiting, after
        # tsim's handler was gone (a shell reports 130 all the same)
        assert rc in (0, 130, -signal.SIGINT), text
        assert "Traceback" not in text, text


# 10^11 hashes: minutes on 2 cores (DuckDB optimises a plain count(*) of a join away)
LONG_SQL = "SELECT sum(hash(a.range * b.range)) FROM range(100000000) a, range(1000) b"


@pytest.fixture
def cached(tmp_path) -> Path:
    rc, _, err, _ = tsim(*record_args(tmp_path, 0.1, tmp_path / "run.mcap"), cwd=tmp_path)
    rc, _, err, _ = tsim("query", tmp_path / "run.mcap", "SELECT 1", cwd=tmp_path)  # the cache, built
    assert rc == 0, err
    return tmp_path / "run.mcap"


@pytest.mark.parametrize("fmt", [[], ["--csv"]])
def test_ctrl_c_stops_a_long_query(tmp_path, cached, fmt) -> None:
    sql = LONG_SQL if not fmt else "SELECT range, range * 2 FROM range(1000000000)"  # streams rows
    p, err = start(["query", cached, sql, *fmt], tmp_path)
    time.sleep(2.5)  # python and duckdb are up, the query is running (or streaming)
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    rc = p.wait(timeout=30)
    text = err.read_text()
    assert rc == 130 and "Traceback" not in text and "interrupted" in text, text
    assert time.monotonic() - t0 < 5  # DuckDB stopped at once (interrupt()), not when done


def test_query_timeout(tmp_path, cached) -> None:
    t0 = time.monotonic()
    rc, _, err, _ = tsim("query", cached, LONG_SQL, "--timeout", "1", cwd=tmp_path)
    assert rc == 2 and "time limit" in err and "Traceback" not in err, err
    assert time.monotonic() - t0 < 15  # 1 s of query plus python's and duckdb's start-up
    rc, _, err, _ = tsim("query", cached, "SELECT 1", "--timeout", "0", cwd=tmp_path)
    assert rc == 2 and "--timeout" in err


# ---------------------------------------------------------------------------- 8. serve
def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.fixture
def free_ports():
    if _listening(9090) or _listening(9876):
        pytest.skip("ports 9090 / 9876 are in use on this machine by another program")


def test_killed_serve_leaves_no_listener(tmp_path, free_ports) -> None:
    p, err = start(record_args(tmp_path, 20.0, tmp_path / "run.mcap", rerun="serve"), tmp_path)
    try:
        wait_for(lambda: "rerun: open" in err.read_text() or p.poll() is not None, 90, "the serve URL")
        assert p.poll() is None, err.read_text()
        assert _listening(9090) and _listening(9876)
        p.kill()  # SIGKILL: no handler, no atexit
        p.wait()
        # the web viewer child gets its parent-death signal; the gRPC server died with tsim
        wait_for(lambda: not _listening(9090) and not _listening(9876), 10, "the ports to close")
    finally:
        if p.poll() is None:
            p.kill()


@pytest.mark.parametrize("port", [9090, 9876])
def test_serve_refuses_a_port_taken_by_another_program(tmp_path, free_ports, port) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))
        s.listen()
        rc, _, err, _ = tsim(
            *record_args(tmp_path, 0.1, tmp_path / "run.mcap", rerun="serve"),
            cwd=tmp_path,
            timeout=60,
        )
    assert rc == 2 and f"127.0.0.1:{port}" in err and "Traceback" not in err, err
    assert "rerun: open" not in err  # the user is never sent to the other program
    assert not (tmp_path / "run.mcap").exists()  # refused before anything was written


# ---------------------------------------------------------------------------- 10. smaller
@pytest.mark.parametrize("threads", ["0", "-1", "9999"])
def test_threads_out_of_range(tmp_path, threads) -> None:
    rc, _, err, _ = tsim("simulate", scene(tmp_path), "--threads", threads, cwd=tmp_path)
    assert rc == 2 and f"--threads {threads}" in err and "Traceback" not in err, err


@pytest.mark.parametrize(
    "changes, fragment",
    [
        ({"physics.gravity": [0, 0, -1e300]}, "physics.gravity"),
        ({"run.fps": 1e-9}, "run.fps"),
        ({"run.name": ".."}, "run.name"),
    ],
)
def test_scene_values_that_used_to_pass(tmp_path, changes, fragment) -> None:
    path = write_scene(tmp_path, edited(block_run("faults", duration=1.0), changes), "s.toml")
    rc, _, err, _ = tsim("simulate", path, "--threads", "1", cwd=tmp_path)
    assert rc == 2 and fragment in err and "Traceback" not in err, err


def test_view_save_onto_a_file_as_folder_or_a_directory(tmp_path) -> None:
    rc, _, err, _ = tsim(*record_args(tmp_path, 0.1, tmp_path / "run.mcap"), cwd=tmp_path)
    (tmp_path / "afile").write_text("x")
    for target, fragment in ((tmp_path / "afile" / "v.rrd", "is a file"), (tmp_path, "is a directory")):
        rc, _, err, _ = tsim("view", tmp_path / "run.mcap", "--save", target, "-q", cwd=tmp_path)
        assert rc == 2 and fragment in err and "Traceback" not in err, err


def test_huge_mesh_is_refused_before_it_is_read(tmp_path) -> None:
    # a binary STL of 2 million faces (100 MB), as big as the one that took 38 s and 3.8 GB
    stl = tmp_path / "big.stl"
    n = 2_000_000
    with open(stl, "wb") as f:
        f.write(bytes(80) + struct.pack("<I", n))
        f.write(bytes(50 * n))
    path = write_scene(
        tmp_path, edited(block_run("faults", duration=1.0), {"terrain.mesh": str(stl)}), "s.toml"
    )
    t0 = time.monotonic()
    rc, _, err, _ = tsim("simulate", path, "--threads", "1", cwd=tmp_path)
    assert rc == 2 and "2,000,000 faces" in err and "terrain.mesh" in err, err
    assert time.monotonic() - t0 < 30  # start-up only: the faces are never read


def test_query_of_several_statements_is_refused(tmp_path, cached) -> None:
    rc, out, err, _ = tsim("query", cached, "SELECT 1; SELECT 2", cwd=tmp_path)
    assert rc == 2 and "2 statements" in err, err


def test_compare_prints_each_warning_once(tmp_path) -> None:
    rc, _, err, _ = tsim(*record_args(tmp_path, 0.2, tmp_path / "run.mcap"), cwd=tmp_path)
    data = (tmp_path / "run.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    rc, out, err, _ = tsim("compare", cut, cut, "-o", tmp_path / "cmp", cwd=tmp_path)
    assert rc == 0, err
    assert err.count("unfinished recording") == 1, err
