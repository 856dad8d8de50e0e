"""The CSV records a scene names (a paddle's motion, an inflow's series), read as untrusted input:
streamed a line at a time and bounded while they are read, so that no file's size decides how
much memory or time tsim spends on it before it is refused.

A line is read up to MAX_LINE_CHARS (a longer one is refused without reading the rest), and the
rows are counted as they come (more than the caller's limit are refused at the first one over).
The text is UTF-8; a byte-order mark at its start (spreadsheets write one) is skipped.
"""

import csv
from collections.abc import Iterator
from pathlib import Path

# the longest line of a record: a few numbers and a comment are far shorter; without a bound a
# file of one 1 GB line would be read whole before anything could be said about it
MAX_LINE_CHARS = 4096


def csv_lines(
    path: Path, *, max_rows: int, error: type[Exception], what: str, inline_comments: bool
) -> Iterator[tuple[int, list[str]]]:
    """(line number, fields) of every row of the CSV at `path` that is not blank or a comment
    ('#' at a line's start; anywhere with inline_comments), the header first. Raises `error`
    (naming the file, the line and the limit) for a file that cannot be read, a line over
    MAX_LINE_CHARS, or more than `max_rows` rows after the header."""
    name = str(path)
    rows = 0
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            k = 0
            while True:
                line = f.readline(MAX_LINE_CHARS + 1)
                if not line:
                    break
                k += 1
                if len(line) > MAX_LINE_CHARS and not line.endswith("\n"):
                    raise error(
                        f"{name}: line {k} is longer than {MAX_LINE_CHARS} characters "
                        f"(MAX_LINE_CHARS): expected a {what} of short CSV lines"
                    )
                text = line.split("#", 1)[0] if inline_comments else line
                if not text.strip() or text.lstrip().startswith("#"):
                    continue
                if rows > max_rows:
                    raise error(
                        f"{name}: more than {max_rows:,} data rows: expected at most {max_rows:,} in a "
                        f"{what} (resample it: rows closer than the run's time step are not used)"
                    )
                rows += 1
                yield k, next(csv.reader([text]))
    except (OSError, UnicodeDecodeError) as e:
        raise error(f"{name}: cannot read the {what}: {e}") from None
