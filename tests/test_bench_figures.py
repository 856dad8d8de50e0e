"""benchmarks/bench_figures.py: a benchmark's printed name=value figures become the manual's table."""

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("bench_figures", ROOT / "benchmarks" / "bench_figures.py")
bf = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bf)


def test_the_option_is_taken_out_of_the_arguments() -> None:
    assert bf.split_option(["--steps", "3", "--markdown", "f.md", "-q"]) == (["--steps", "3", "-q"], "f.md")
    assert bf.split_option(["--markdown=f.md"]) == ([], "f.md")
    assert bf.split_option(["--steps", "3"]) == (["--steps", "3"], None)


def test_figures_are_the_lines_of_name_value_tokens_only() -> None:
    lines = ["constraints: 1254 particles, 1.2 ms/step", "speed_ratio=71.3", "a=1 b.c=2.5e-3", "x = 3", ""]
    pairs, rest = bf.figures(lines)
    assert pairs == [("speed_ratio", "71.3"), ("a", "1"), ("b.c", "2.5e-3")]
    assert rest == ["constraints: 1254 particles, 1.2 ms/step", "x = 3"]


def test_run_writes_the_table_with_its_command(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "figures" / "fake.md"
    script = str(ROOT / "benchmarks" / "fake.py")
    monkeypatch.setattr(sys, "argv", [script, "--steps", "3", "--markdown", str(out)])
    monkeypatch.setenv("NUMBA_NUM_THREADS", "1")
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)  # the suite's workers run with it set
    seen = {}

    def main() -> int:
        seen["argv"] = list(sys.argv[1:])
        print("warm-up done")
        print(f"work folder {ROOT / 'runs'}")
        print("speed_ratio=71.3")
        return 0

    with pytest.raises(SystemExit) as done:
        bf.run(main)
    assert done.value.code == 0
    assert seen["argv"] == ["--steps", "3"]  # the script's own parser never sees --markdown
    text = out.read_text()
    assert "`NUMBA_NUM_THREADS=1 python benchmarks/fake.py --steps 3`" in text
    assert "| `speed_ratio` | 71.3 |" in text and "warm-up done" in text
    assert str(ROOT) not in text and "work folder ./runs" in text  # no path of this machine in it


def test_a_failed_run_writes_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "fail.md"
    monkeypatch.setattr(sys, "argv", ["fake.py", "--markdown", str(out)])

    def main() -> int:
        print("speed_ratio=1.0")
        return 2

    with pytest.raises(SystemExit) as done:
        bf.run(main)
    assert done.value.code == 2 and not out.exists()


def test_several_runs_stand_side_by_side() -> None:
    pairs = [("run1.spacing", "0.01"), ("run1.height_5d", "0.97")]
    pairs += [("run2.spacing", "0.02"), ("run2.extra", "1")]
    runs, rows = bf.side_by_side(pairs)
    assert runs == ["run1", "run2"]
    assert rows == [("spacing", ["0.01", "0.02"]), ("height_5d", ["0.97", ""]), ("extra", ["", "1"])]
    text = bf.markdown("python benchmarks/fake.py", [f"{n}={v}" for n, v in pairs], today="d", commit="c")
    assert "| figure | `run1` | `run2` |" in text and "| `height_5d` | 0.97 |  |" in text
    # one run's figures, or names without a run, stay a plain list
    assert bf.side_by_side([("run1.a", "1"), ("run1.b", "2")]) is None
    assert bf.side_by_side([("a", "1"), ("run2.b", "2")]) is None
