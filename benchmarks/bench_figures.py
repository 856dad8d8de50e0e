"""`--markdown FILE` for every benchmark script: the figures it prints written as a MyST fragment.

A benchmark prints its figures as `name=value` lines (several may share a line). Run with
`--markdown docs/figures/NAME.md`, a script also writes them to that file as a table, with the
command that measured them (without the option; NUMBA_NUM_THREADS and OMP_WAIT_POLICY when set),
the day, the machine's cores, numba's version and the commit, and the rest of what it printed.
The manual's pages include those files ({include}), so that a figure on a page is the one the
script wrote, not a copy made by hand: rerun the command and rebuild the manual to update it.

Each script ends with `from bench_figures import run; run(main)`: run() takes the option out of
sys.argv before the script's own parser reads it, runs main() with its stdout copied, and writes
the file only when main() succeeded (exit status 0).
"""

from __future__ import annotations

import datetime
import os
import platform
import re
import shlex
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_FIGURE = re.compile(r"[A-Za-z_][A-Za-z0-9_.]*=\S+")
OPTION_HELP = (
    "  --markdown FILE       also write the printed figures (name=value) as a MyST table to FILE, "
    "with the command that measured them (docs/figures/<script>.md: the manual includes it)"
)


class _Tee:
    """stdout, copied into a list of lines as it is written."""

    def __init__(self, stream) -> None:
        self.stream = stream
        self.text: list[str] = []

    def write(self, s: str) -> int:
        self.text.append(s)
        return self.stream.write(s)

    def flush(self) -> None:
        self.stream.flush()

    def __getattr__(self, name: str):
        return getattr(self.stream, name)


def split_option(argv: list[str]) -> tuple[list[str], str | None]:
    """argv without `--markdown FILE` (or `--markdown=FILE`), and FILE (None if absent)."""
    out, path, it = [], None, iter(argv)
    for arg in it:
        if arg == "--markdown":
            path = next(it, None)
            if path is None:
                sys.exit("error: --markdown needs a FILE")
        elif arg.startswith("--markdown="):
            path = arg.split("=", 1)[1]
        else:
            out.append(arg)
    return out, path


def figures(lines: list[str]) -> tuple[list[tuple[str, str]], list[str]]:
    """The (name, value) pairs of the lines made only of name=value tokens, and the other lines."""
    pairs, rest = [], []
    for line in lines:
        tokens = line.split()
        if tokens and all(_FIGURE.fullmatch(t) for t in tokens):
            pairs += [tuple(t.split("=", 1)) for t in tokens]
        elif line.strip():
            rest.append(line.rstrip())
    return pairs, rest


def side_by_side(pairs: list[tuple[str, str]]) -> tuple[list[str], list[tuple[str, list[str]]]] | None:
    """The figures of several runs as a matrix, when every name is `RUN.figure` and there are two
    runs or more (wavemaker.py's `run1.height_5d`, structures.py's `on.level`): the runs (columns,
    in the order printed) and, per figure, its value in each run ('' where a run lacks it).
    None when the figures are one run's."""
    split = [(name.split(".", 1), value) for name, value in pairs]
    if any(len(parts) != 2 for parts, _ in split):
        return None
    runs = list(dict.fromkeys(parts[0] for parts, _ in split))
    if len(runs) < 2:
        return None
    rows: dict[str, dict[str, str]] = {}
    for (run_name, figure), value in split:
        if run_name in rows.setdefault(figure, {}):
            return None  # a figure printed twice for one run: keep the plain list
        rows[figure][run_name] = value
    return runs, [(figure, [values.get(r, "") for r in runs]) for figure, values in rows.items()]


def _table(pairs: list[tuple[str, str]]) -> list[str]:
    """The figures as Markdown table lines: one column per run where there are several."""
    matrix = side_by_side(pairs)
    if matrix is None:
        return ["| figure | value |", "| --- | --- |", *(f"| `{name}` | {value} |" for name, value in pairs)]
    runs, rows = matrix
    return [
        "| figure | " + " | ".join(f"`{r}`" for r in runs) + " |",
        "| --- | " + " | ".join("---" for _ in runs) + " |",
        *(f"| `{figure}` | " + " | ".join(values) + " |" for figure, values in rows),
    ]


def _relative(arg: str) -> str:
    """An argument that is a path inside the repository, relative to it (no machine's path in docs)."""
    path = Path(arg)
    if path.is_absolute():
        try:
            return str(path.resolve().relative_to(ROOT))
        except ValueError:
            return path.name
    return arg


def command(script: str, argv: list[str]) -> str:
    """The command line that reproduces the run, from the repository root."""
    env = [f"{k}={os.environ[k]}" for k in ("NUMBA_NUM_THREADS", "OMP_WAIT_POLICY") if k in os.environ]
    where = Path(script).resolve()
    try:
        script = str(where.relative_to(ROOT))
    except ValueError:
        script = where.name
    return " ".join([*env, "python", script, *(shlex.quote(_relative(a)) for a in argv)])


def _commit() -> str:
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "an unknown commit"
    if not head:
        return "an unknown commit"
    return f"commit {head}" + (" with local changes" if dirty else "")


def _anonymous(line: str) -> str:
    """A line of output without this machine's paths: the repository as `.`, the temporary folder
    as `$TMPDIR`, the home folder as `~`."""
    for path, name in ((ROOT, "."), (Path(tempfile.gettempdir()), "$TMPDIR"), (Path.home(), "~")):
        line = line.replace(str(path), name)
    return line


def markdown(cmd: str, lines: list[str], *, today: str | None = None, commit: str | None = None) -> str:
    """The MyST fragment of one run's output."""
    import numba

    pairs, rest = figures([_anonymous(line) for line in lines])
    today = today or datetime.datetime.now(datetime.UTC).date().isoformat()
    commit = commit or _commit()
    out = [
        f"<!-- written by benchmarks/bench_figures.py (--markdown): rerun `{cmd}` to update -->",
        "",
        f"Measured by `{cmd}` on {today}, {os.cpu_count()} CPU cores ({platform.machine()}), "
        f"numba {numba.__version__}, {commit}:",
        "",
        *_table(pairs),
        "",
    ]
    if rest:
        out += ["```text", *rest, "```", ""]
    return "\n".join(out)


def run(main: Callable[[], int | None]) -> None:
    """Run a benchmark's main() with --markdown FILE handled; exit with main()'s status."""
    script = sys.argv[0]
    argv, path = split_option(sys.argv[1:])
    sys.argv[1:] = argv
    commit = _commit() if path else None  # the code as it was when the run started
    tee = _Tee(sys.stdout) if path else None
    if tee is not None:
        sys.stdout = tee
    try:
        status = main()
    except SystemExit as exc:
        if exc.code in (0, None) and any(a in ("-h", "--help") for a in argv):
            print(OPTION_HELP)
        raise
    finally:
        if tee is not None:
            sys.stdout = tee.stream
    if tee is not None and status in (0, None):
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(markdown(command(script, argv), "".join(tee.text).splitlines(), commit=commit))
        print(f"markdown={out}", file=sys.stderr)
    sys.exit(status or 0)
