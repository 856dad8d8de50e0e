"""tsim sweep: cases of a scene as Dask tasks, on a LocalCluster and on a real scheduler with two
workers started here on 127.0.0.1; nothing redone, a failure reported, a worker's death survived."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import duckdb
import pytest
from same_recording import differences
from scenes import scene_tables, write_scene

from tsim.cli import EXIT_BAD_INPUT, main
from tsim.record.reader import RunReader

ENV = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
# a block in the water's way at three heights: three small dam breaks (~1.4k particles, 0.3 s)
BASE = scene_tables(
    "sweepbase",
    duration=0.3,
    fps=20,
    spacing=0.04,
    domain=([0, 0, 0], [0.8, 0.4, 0.5]),
    water=[{"min": [0, 0, 0], "max": [0.3, 0.4, 0.3]}],
    structure=[{"name": "block", "min": [0.55, 0.1, 0.0], "max": [0.65, 0.3, 0.15]}],
)
HEIGHTS = [[0.65, 0.3, 0.1], [0.65, 0.3, 0.2], [0.65, 0.3, 0.3]]


def _tsim(*args: str, code: int = 0) -> subprocess.CompletedProcess:
    """`tsim *args` in a process of its own, with one numba thread; its exit code checked."""
    p = subprocess.run(
        [sys.executable, "-m", "tsim", *args], env=ENV, capture_output=True, text=True, timeout=600
    )
    assert p.returncode == code, p.stderr
    return p


def _sweep_file(folder: Path, grid: dict | None = None, cases: list | None = None) -> Path:
    write_scene(folder, BASE, "base.toml")
    lines = ['base = "base.toml"']
    if grid is not None:
        lines.append("[grid]")
        lines += [f"{json.dumps(k)} = {json.dumps(v)}" for k, v in grid.items()]
    for c in cases or []:
        lines.append("[[case]]")
        lines += [f"{json.dumps(k)} = {json.dumps(v)}" for k, v in c.items()]
    path = folder / "sweep.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _table(out: Path) -> list[tuple]:
    return duckdb.sql(
        'SELECT run, "structure.block.max", status, ran, surface, total_impulse, sum_abs_impulse, '
        f"peak_force, peak_force_history FROM '{out / 'sweep.parquet'}' ORDER BY run, surface"
    ).fetchall()


@pytest.fixture(scope="module")
def local(tmp_path_factory) -> tuple[Path, Path]:
    """The three-case sweep on a LocalCluster of two single-threaded workers."""
    folder = tmp_path_factory.mktemp("sweep")
    sweep = _sweep_file(folder, grid={"structure.block.max": HEIGHTS})
    out = folder / "local"
    # with its progress line, kept for test_the_progress_line_names_the_running_cases
    p = _tsim("sweep", str(sweep), "-o", str(out), "--workers", "2")
    (folder / "progress.txt").write_text(p.stderr)
    return sweep, out


def test_a_sweep_is_its_cases_recorded_one_by_one(local, tmp_path: Path) -> None:
    sweep, out = local
    rows = _table(out)
    assert {r[0] for r in rows} == {"case000", "case001", "case002"}
    assert all(r[2] == "complete" and r[3] is True for r in rows)
    # each case's scene is beside its recording: `tsim record` of it gives the same run, message
    # for message (only the path of the scene file, in the metadata, differs)
    for case in ("case000", "case002"):
        alone = tmp_path / f"{case}.mcap"
        _tsim("record", str(out / f"{case}.toml"), "-o", str(alone), "--rerun", "off", "-q", "--threads", "1")
        assert [d for d in differences(out / f"{case}.mcap", alone) if "scene_file" not in d] == []
    # the block's height is what the case says, and a taller block takes more of the water
    block = {r[0]: r[5] for r in rows if r[4] == "block"}
    assert block["case000"] < block["case002"]
    # the force history's peak is never below the frame mean's (a frame's mean of its samples)
    assert all(r[8] >= r[7] * (1 - 1e-12) for r in rows if r[7] is not None and r[7] == r[7])
    with RunReader(out / "case002.mcap") as r:
        (b,) = [s for s in r.metadata.scene["structure"] if s["name"] == "block"]
        assert b["max"] == HEIGHTS[2]


def test_running_it_again_redoes_nothing(local) -> None:
    sweep, out = local
    before = {f: f.stat().st_mtime_ns for f in out.glob("*.mcap")}
    assert main(["sweep", str(sweep), "-o", str(out), "--workers", "2", "-q"]) == 0
    rows = _table(out)
    assert rows and all(r[2] == "complete" and r[3] is False for r in rows)
    assert {f: f.stat().st_mtime_ns for f in out.glob("*.mcap")} == before


def _dask_cluster(folder: Path, workers: int = 2) -> tuple[str, list[subprocess.Popen]]:
    """A `dask scheduler` and `dask worker`s on 127.0.0.1, as a user would start them."""
    bin_dir = Path(sys.executable).parent
    sched_file = folder / "scheduler.json"
    procs = [
        subprocess.Popen(
            [
                str(bin_dir / "dask"),
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(sched_file),
            ],
            env=ENV,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    deadline = time.monotonic() + 60
    while not sched_file.is_file() or not sched_file.read_text().strip():
        assert time.monotonic() < deadline, "the scheduler did not start"
        time.sleep(0.1)
    address = json.loads(sched_file.read_text())["address"]
    for _ in range(workers):
        procs.append(
            subprocess.Popen(
                [
                    str(bin_dir / "dask"),
                    "worker",
                    address,
                    "--nthreads",
                    "1",
                    "--nworkers",
                    "1",
                    "--no-dashboard",
                    "--host",
                    "127.0.0.1",
                ],
                env=ENV,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
    from distributed import Client

    with Client(address, timeout=60) as c:
        c.wait_for_workers(workers, timeout=60)
    return address, procs


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in reversed(procs):
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()


def test_the_same_sweep_on_a_real_scheduler_gives_the_same_table(local, tmp_path: Path) -> None:
    sweep, out = local
    address, procs = _dask_cluster(tmp_path)
    try:
        there = tmp_path / "cluster"
        p = _tsim("sweep", str(sweep), "-o", str(there), "--scheduler", address)
    finally:
        _stop(procs)
    # the figures to the bit: each run is the same run whichever process records it
    assert [r[:3] + r[4:] for r in _table(there)] == [r[:3] + r[4:] for r in _table(out)]
    # and the progress line named the cases running there too (the scheduler's own process
    # answers which its workers execute)
    assert re.search(r"running [12]: case00\d", p.stderr), p.stderr


def test_a_case_that_blows_up_is_reported_and_the_others_finish(tmp_path: Path) -> None:
    # an acoustic speed far below the flow's and a Tait exponent of 50: the slightest compression
    # is an enormous pressure, and the fluid runs away within 20 steps (a slow sound speed alone
    # no longer does: the pressure is then near nothing, and the water falls as a dust that the
    # constraints hold)
    sweep = _sweep_file(
        tmp_path,
        cases=[
            {"name": "fine", "structure.block.max": HEIGHTS[0]},
            {"name": "broken", "fluid.sound_speed": 0.5, "fluid.gamma": 50.0, "fluid.courant": 1.0},
            {"name": "also_fine", "structure.block.max": HEIGHTS[1]},
        ],
    )
    out = tmp_path / "out"
    p = _tsim("sweep", str(sweep), "-o", str(out), "--workers", "2", "-q", code=1)
    status = {
        r[0]: (r[1], r[2])
        for r in duckdb.sql(f"SELECT run, status, message FROM '{out / 'sweep.parquet'}'").fetchall()
    }
    assert status["fine"][0] == status["also_fine"][0] == "complete"
    assert status["broken"][0] == "blowup" and "blow-up" in status["broken"][1]
    assert "broken: blowup" in p.stdout


def test_a_worker_killed_mid_case_is_never_silently_dropped(tmp_path: Path) -> None:
    # longer cases, so that the kill lands inside one; the scheduler reruns the killed worker's
    # task on the other (retries), or reports it failed with the reason: every case has its row
    tables = {**BASE, "run": {**BASE["run"], "duration": 1.0}}
    write_scene(tmp_path, tables, "base.toml")
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('base = "base.toml"\n[grid]\n"structure.block.max" = ' + json.dumps(HEIGHTS[:2]) + "\n")
    address, procs = _dask_cluster(tmp_path)
    out = tmp_path / "out"
    try:
        run = subprocess.Popen(
            [sys.executable, "-m", "tsim", "sweep", str(sweep), "-o", str(out), "--scheduler", address, "-q"],
            env=ENV,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.monotonic() + 120
        while not any(out.glob("*.mcap")):
            assert time.monotonic() < deadline and run.poll() is None
            time.sleep(0.05)
        time.sleep(1.0)
        # a worker process dies (its nanny's child: SIGKILL the whole worker's process group)
        for child in _children(procs[1].pid) + [procs[1].pid]:
            try:
                os.kill(child, signal.SIGKILL)
            except ProcessLookupError:
                pass
        stdout, stderr = run.communicate(timeout=600)
    finally:
        _stop(procs)
    rows = duckdb.sql(f"SELECT run, status, message FROM '{out / 'sweep.parquet'}'").fetchall()
    assert {r[0] for r in rows} == {"case000", "case001"}, stderr
    for name, status, message in rows:
        assert status == "complete" or (status == "failed" and message), (name, status, message)
    assert run.returncode in (0, 1)


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(stat[1]) == pid:
                out += [int(d.name), *_children(int(d.name))]
    return out


def test_a_bad_sweep_file_is_refused_by_name(tmp_path: Path, capsys) -> None:
    sweep = _sweep_file(tmp_path, grid={"fluid.spacing": [0.04]})
    sweep.write_text('base = "base.toml"\n[grid]\n"fluid.spacing" = [-1.0]\n')
    assert main(["sweep", str(sweep), "-o", str(tmp_path / "o"), "-q"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "case000" in err and "fluid.spacing" in err and "Traceback" not in err
    sweep.write_text('base = "base.toml"\n[grid]\n"structure.block" = [true]\n')
    assert main(["sweep", str(sweep), "-o", str(tmp_path / "o"), "-q"]) == EXIT_BAD_INPUT
    assert "expected false" in capsys.readouterr().err
    sweep.write_text('base = "base.toml"\n[grid]\n"fluid.spacing" = [0.04]\n')
    assert main(["sweep", str(sweep), "--workers", "3", "--threads-per-run", "2", "-q"]) == EXIT_BAD_INPUT
    assert "numba's thread pools would fight" in capsys.readouterr().err


def test_the_report_plots_a_figure_against_a_parameter(local) -> None:
    _, out = local
    assert (
        main(
            ["sweep", "--report", str(out), "--figure", "total_impulse", "--parameter", "structure.block.max"]
        )
        == 0
    )
    png = out / "total_impulse_vs_structure.block.max.png"
    assert png.is_file() and png.stat().st_size > 5000


def test_tsim_query_answers_across_the_runs_of_a_sweep(local, capsys) -> None:
    _, out = local
    sql = "SELECT run, sum(j) AS s, count(*) AS n FROM contacts GROUP BY run ORDER BY run"
    assert main(["query", str(out), sql, "--json"]) == 0
    across = json.loads(capsys.readouterr().out)
    assert [r["run"] for r in across] == ["case000", "case001", "case002"]
    for r in across:  # each run's share is that run's own query
        assert (
            main(
                [
                    "query",
                    str(out / f"{r['run']}.mcap"),
                    "SELECT sum(j) AS s, count(*) AS n FROM contacts",
                    "--json",
                ]
            )
            == 0
        )
        (alone,) = json.loads(capsys.readouterr().out)
        assert (alone["s"], alone["n"]) == (r["s"], r["n"])
    assert main(["query", str(out), "SELECT count(DISTINCT run) AS runs FROM sweep", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == [{"runs": 3}]


def test_the_progress_line_names_the_running_cases(local) -> None:
    # the three cases on two workers: the line said which ran (each case's recording takes seconds,
    # the workers' heartbeats name what they execute about every second), and at the end that all
    # three were done, none failed, none running
    sweep, _ = local
    text = (sweep.parent / "progress.txt").read_text()
    lines = re.findall(r"running (\d+)(?:: ([\w, +]+))?", text)
    assert any(int(n) > 0 for n, _ in lines), text
    for n, names in lines:
        named = [x for x in names.split(", ") if x] if names else []
        assert int(n) <= 2 and len(named) == int(n), text  # two workers: at most two at once
        assert set(named) <= {"case000", "case001", "case002"}, text
    assert re.search(r"done 3, failed 0, running 0\b", text), text


def _hold(event: str) -> str:
    """A task that runs until the `event` is set."""
    from distributed import Event

    Event(event).wait()
    return event


def test_running_cases_are_those_the_workers_execute() -> None:
    # a real cluster (a scheduler and two single-threaded workers, in this process): three held
    # tasks, two execute and one waits; the running cases are the two executing, then none
    from distributed import Client, Event, LocalCluster

    from tsim.sweep import progress_text, running_cases

    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster,
        Client(cluster) as client,
    ):
        futures = {client.submit(_hold, "go", key=f"tsim-case-{n}", pure=False): n for n in ("a", "b", "c")}
        keys = {f.key: n for f, n in futures.items()}
        running: list[str] | None = []
        deadline = time.monotonic() + 60  # the heartbeats say it within a second or two
        while len(running or []) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
            running = running_cases(client, keys)
        assert running is not None and len(running) == 2 and set(running) < {"a", "b", "c"}, running
        assert progress_text(0, 0, running) == f"done 0, failed 0, running 2: {', '.join(running)}"
        Event("go", client=client).set()
        client.gather(list(futures))
        # a case that finished is not running, even before a heartbeat says so
        assert running_cases(client, keys, finished={n: {} for n in futures.values()}) == []


def test_the_progress_text_counts_what_it_does_not_name() -> None:
    from tsim.sweep import progress_text

    assert progress_text(4, 1, ["a", "b", "c", "d", "e"]) == "done 4, failed 1, running 5: a, b, c +2"
    assert progress_text(4, 1, []) == "done 4, failed 1, running 0"
    assert progress_text(4, 1, None) == "done 4, failed 1"  # the scheduler would not say
