"""The benchmark scripts run and print the figures they promise (their speed is not tested here)."""

import json
import subprocess
import sys
from pathlib import Path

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
