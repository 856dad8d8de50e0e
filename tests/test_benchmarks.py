"""The benchmark scripts run and print the figures they promise (their speed is not tested here)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_scaling_script_measures_fits_and_plots(tmp_path: Path) -> None:
    # two tiny sizes of the coast sample, one frame each: the script's plumbing, not its figures
    out = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "scaling.py"),
            "--particles",
            "1500",
            "3000",
            "--frames",
            "1",
            "--threads",
            "1",
            "--plot",
            str(tmp_path / "s.png"),
            "--json",
            str(tmp_path / "s.json"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert lines[-2].startswith("exponent_per_frame=") and lines[-1].startswith("exponent_per_step=")
    data = json.loads((tmp_path / "s.json").read_text())
    rows = data["rows"]
    assert len(rows) == 2
    for row, target in zip(rows, (1500, 3000), strict=True):
        assert abs(row["particles"] - target) < 0.1 * target  # the spacing was chosen for the count
        assert row["frames"] == 1 and row["steps"] > 0 and row["wall_per_frame_s"] > 0
    # finer particles, shorter step: more steps per frame, as in the paper
    assert rows[1]["steps"] > rows[0]["steps"] and rows[1]["dt"] < rows[0]["dt"]
    assert float(lines[-2].split("=")[1]) == round(data["exponent_per_frame"], 3)
    assert (tmp_path / "s.png").stat().st_size > 10_000


def test_scaling_script_bad_input_is_exit_2(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "scaling.py"), "--scene", str(tmp_path / "none.toml")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2 and "none.toml" in out.stderr


def test_synolakis_script_reads_a_beach_run_and_draws_it(tmp_path: Path) -> None:
    # a tiny version of samples/solitary_beach.toml (a coarse slab, 0.5 s): the script's
    # plumbing, not its figures; it reads the recording only
    from scenes import write_scene

    from tsim.record.recorder import record
    from tsim.sim.scene import load_scene

    sys.path.insert(0, str(ROOT / "samples"))
    import make_beach

    width = 3 * 3**0.5 * 0.02  # the period: 3 sqrt(3) spacings, more than 2 h at this spacing
    make_beach.WIDTH = width
    v, f = make_beach.beach()
    make_beach.write_obj(tmp_path / "beach.obj", v, f)
    tables = {
        "run": {"name": "beach", "duration": 0.5, "fps": 10},
        "fluid": {"spacing": 0.02},
        "domain": {"min": [0, 0, 0], "max": [4.0, width, 0.25], "walls": ["x-", "x+", "floor"],
                   "periodic": ["y"]},
        "terrain": {"mesh": "beach.obj", "still_water": 0.1},
        "water": [{"min": [0.05, 0, 0], "max": [3.0, width, 0.1]}],
        "wavemaker": [{"name": "paddle", "x0": 0.05, "wave": "solitary", "height": 0.004, "depth": 0.1}],
    }  # fmt: skip
    scene = write_scene(tmp_path, tables, "beach.toml")
    r = record(load_scene(scene), out=tmp_path / "beach.mcap", rerun="off", threads=1, progress=False)
    assert r.status == "complete"
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "synolakis.py"), str(tmp_path / "beach.mcap"), "-o",
         str(tmp_path / "runup.png")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    figures = dict(line.split("=", 1) for line in out.stdout.strip().splitlines())
    assert float(figures["law_R_over_d"]) == pytest.approx(2.831 * 19.85**0.5 * 0.04**1.25, rel=1e-3)
    assert {"edge_R_over_d", "tip_R_over_d", "tip_rise_R_over_d"} <= figures.keys()
    assert (tmp_path / "runup.png").stat().st_size > 10_000


def test_grid_order_script_builds_the_same_neighbours_in_both_orders() -> None:
    # benchmarks/grid_order.py sorts a developed dam break by row-major cells and by Morton
    # cells and builds the neighbour list from each: the same pairs either way (the orders
    # differ in memory layout only), and both density passes run on the solver's signature
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "grid_order.py"), "--particles", "3000", "--threads", "1",
         "--warmup", "5"],
        capture_output=True, text=True, timeout=600, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    rows = [line.split() for line in out.stdout.splitlines() if line.startswith("  ")]
    assert len(rows) == 2, out.stdout
    pairs = [int(r[-1]) for r in rows]
    assert pairs[0] == pairs[1] > 3000 * 20, out.stdout  # ~50 neighbours a particle in the bulk
    assert all(float(r[-3]) > 0 and float(r[-2]) > 0 for r in rows), out.stdout


def test_phases_script_accounts_for_the_whole_loop() -> None:
    # benchmarks/phases.py: the solver's phases, the recorder's and "other" add up to the loop
    # over the frames (the shares to 100% but for the table's rounding: 0.1% a row)
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "phases.py"), str(ROOT / "samples" / "tank.toml"),
         "--threads", "1", "--duration", "0.1"],
        capture_output=True, text=True, timeout=600, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    tokens = [tok for line in out.stdout.splitlines() for tok in line.split()]
    figures = dict(tok.split("=", 1) for tok in tokens if "=" in tok)
    for name in ("sort", "neighbours", "density", "forces", "checks", "mcap", "other"):
        assert float(figures[f"{name}_ms_per_step"]) >= 0.0, name
    shares = [float(line.split()[-1].rstrip("%")) for line in out.stdout.splitlines() if line.endswith("%")]
    assert sum(shares) == pytest.approx(100.0, abs=0.1 * len(shares))
    assert float(figures["loop_seconds"]) <= float(figures["wall_seconds"])


def _script(name: str, *args: str) -> str:
    """A benchmark script's standard output (it must exit 0)."""
    return subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / name), *args],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    ).stdout


def test_step_script_sets_tsim_beside_the_bare_kernel(tmp_path: Path) -> None:
    # --reference runs the bare kernel before and after tsim and prints tsim's rate over their
    # mean: a stand-in kernel printing 1e6 and 3e6 particle-steps/s must give ratio = rate / 2e6
    fake = tmp_path / "bare.py"
    count = tmp_path / "runs"
    fake.write_text(
        "import pathlib, sys\n"
        f"p = pathlib.Path({str(count)!r}); k = int(p.read_text()) if p.exists() else 0\n"
        "p.write_text(str(k + 1))\n"
        "print('RESULT n=1 pst/s=%.3e cpu_s=1' % (1e6 if k == 0 else 3e6))\n"
    )
    out = _script(
        "step.py",
        "--particles",
        "2000",
        "--threads",
        "1",
        "--steps",
        "5",
        "--reference",
        str(fake),
        "--reference-args=--ignored",
    )
    figures = dict(t.split("=", 1) for line in out.splitlines() for t in line.split() if "=" in t)
    assert figures["reference_before"] == "1e+06" and figures["reference_after"] == "3e+06"
    rate = float(figures["particle_steps_per_s"])
    # the ratio is printed to 3 decimals: equal to that
    assert float(figures["ratio"]) == pytest.approx(rate / 2e6, abs=5.1e-4)


def test_query_script_times_the_forensic_queries_on_a_synthetic_cache(tmp_path: Path) -> None:
    # the synthetic cache is built with tsim query's own table schemas, so that a schema change
    # shows here (it went stale once: the frames table had grown to 17 columns)
    out = _script(
        "query.py",
        "--rows",
        "20000",
        "--frames",
        "20",
        "--repeats",
        "1",
        "--mcap",
        str(tmp_path / "none.mcap"),
        "--dir",
        str(tmp_path / "work"),
    )
    assert "synthetic cache: 20000 contacts, 20 frames" in out
    assert float(out.strip().splitlines()[-1].split("=", 1)[1]) > 0.0  # query_seconds


def test_periodic_script_times_every_pass_both_ways() -> None:
    # the passes are called as the step calls them (it went stale once: the pair constraint had
    # gained its argument for the approaching pairs)
    out = _script(
        "periodic.py",
        "--particles",
        "3000",
        "--threads",
        "1",
        "--warmup",
        "5",
        "--rounds",
        "1",
    )
    assert float(out.strip().splitlines()[-1].split("=", 1)[1]) > 0.0  # per_pair_ratio


def test_mesh_cells_script_counts_every_cell_and_pair(tmp_path: Path) -> None:
    # the steep beach's first steps with the mesh terms: the script's plumbing, not its figures
    out = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "mesh_cells.py"),
            str(ROOT / "samples" / "solitary_steep_beach.toml"),
            "--at",
            "0.002",
            "--threads",
            "1",
            "--repeat",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    fig = dict(kv.split("=", 1) for line in out.stdout.splitlines() for kv in line.split())
    near = int(fig["near"])
    pairs = sum(int(fig[f"pairs_{k}"]) for k in ("faces", "plane", "map"))
    assert near > 0 and near <= pairs <= 3 * near  # a particle takes up to MAX_NEAR solids
    assert sum(int(fig[f"cells_{k}"]) for k in ("faces", "plane", "map")) > 0
    assert float(fig["near_solids_faces_ms"]) > 0 and float(fig["near_solids_cells_ms"]) > 0
