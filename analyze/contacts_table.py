"""The contacts table, one row per impulse record: contacts.parquet (tsim analyze) and the query cache.

Its columns and types, and how a frame's ContactLog becomes rows, are defined here once. Rows go
in through DuckDB's own numpy scan (a dict of arrays registered as a view), in batches: neither
pandas nor pyarrow is needed, and memory stays bounded by the batch.
"""

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from tsim.sim.state import ContactLog

if TYPE_CHECKING:  # duckdb is imported by the callers, when they open a connection
    import duckdb

# (name, DuckDB type) in table order. Every float is DOUBLE: the recorded normals are float32,
# exact in a DOUBLE, and SQL over them then computes in double precision as over the rest.
CONTACTS_SCHEMA = (
    ("frame", "INTEGER"),  # frame index
    ("t", "DOUBLE"),  # impulse-weighted mean contact time, s
    ("x", "DOUBLE"),  # impulse-weighted mean contact point, world, m
    ("y", "DOUBLE"),
    ("z", "DOUBLE"),
    ("nx", "DOUBLE"),  # unit outward surface normal
    ("ny", "DOUBLE"),
    ("nz", "DOUBLE"),
    ("jx", "DOUBLE"),  # impulse on the surface, N s
    ("jy", "DOUBLE"),
    ("jz", "DOUBLE"),
    ("j", "DOUBLE"),  # |J|, N s
    ("surface_id", "INTEGER"),  # surface-table id
    ("surface", "VARCHAR"),  # the surface's name
    ("face", "INTEGER"),  # face of the surface's mesh (walls: 0 x-, 1 x+, 2 y-, 3 y+, 4 floor)
    ("count", "INTEGER"),  # particle contacts merged into the record
)
COLUMNS = tuple(name for name, _ in CONTACTS_SCHEMA)
_FROM_LOG = tuple(c for c in COLUMNS if c != "surface")  # `surface` is looked up from surface_id
_BATCH_VIEW = "tsim_batch"


def create_table(con: "duckdb.DuckDBPyConnection", table: str = "contacts") -> None:
    """CREATE TABLE `table` with the contacts table's columns."""
    cols = ", ".join(f'"{name}" {kind}' for name, kind in CONTACTS_SCHEMA)
    con.execute(f"CREATE TABLE {table} ({cols})")


def log_columns(frame: int, c: ContactLog) -> dict[str, np.ndarray]:
    """Frame `frame`'s ContactLog as the table's columns, all but `surface` (one row per record)."""
    return {
        "frame": np.full(c.n, frame, dtype=np.int32),
        "t": c.t,
        "x": c.point[:, 0],
        "y": c.point[:, 1],
        "z": c.point[:, 2],
        "nx": c.normal[:, 0],
        "ny": c.normal[:, 1],
        "nz": c.normal[:, 2],
        "jx": c.impulse[:, 0],
        "jy": c.impulse[:, 1],
        "jz": c.impulse[:, 2],
        "j": np.linalg.norm(c.impulse, axis=1),
        "surface_id": c.surface,
        "face": c.face,
        "count": c.count,
    }


class ContactRows:
    """Appends frames' ContactLogs to a contacts table on `con`, in batches of at least
    `batch_rows` rows (a frame is never split), in the order they are added. `surface_names`:
    surface id -> name, for the `surface` column."""

    def __init__(
        self,
        con: "duckdb.DuckDBPyConnection",
        surface_names: Mapping[int, str],
        *,
        batch_rows: int,
        table: str = "contacts",
    ) -> None:
        self.con = con
        self.batch_rows = batch_rows
        self.table = table
        names: list[str | None] = [None] * (max(surface_names, default=-1) + 1)
        for sid, name in surface_names.items():
            names[sid] = name
        self._names = names
        self._parts: list[dict[str, np.ndarray]] = []
        self._queued = 0
        self.rows = 0  # rows in the table so far

    def add(self, frame: int, c: ContactLog) -> None:
        """Frame `frame`'s records (written with the batch they complete)."""
        if not c.n:
            return
        self._parts.append(log_columns(frame, c))
        self._queued += c.n
        if self._queued >= self.batch_rows:
            self.flush()

    def flush(self) -> None:
        """Write the records added since the last batch."""
        if not self._parts:
            return
        batch = {k: np.ascontiguousarray(np.concatenate([p[k] for p in self._parts])) for k in _FROM_LOG}
        cols = ", ".join(
            f'"{c}"' if c != "surface" else '($names::VARCHAR[])["surface_id" + 1]' for c in COLUMNS
        )
        self.con.register(_BATCH_VIEW, batch)
        try:
            self.con.execute(
                f"INSERT INTO {self.table} SELECT {cols} FROM {_BATCH_VIEW}", {"names": self._names}
            )
        finally:
            self.con.unregister(_BATCH_VIEW)
        self.rows += self._queued
        self._parts, self._queued = [], 0
