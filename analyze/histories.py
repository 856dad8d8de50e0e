"""The force history and the gauges as tables: forces.csv, gauges.csv, their plots, the query cache's
forces, gauges and rigid_contacts tables, and the force-history peaks of summary.json.

A recording carries, between its frames, the loads on every surface at impact resolution
(/forces: sim/force_history.py, a sample per time step or per 1/[run] force_rate) and the gauges'
samples (/gauges/level, /gauges/point: sim/gauges.py); RunReader hands them out with each frame
(Frame.forces, Frame.gauges) or alone (RunReader.sample_frames). The frame-mean force of the
impulse log (summary.json's `peak_force`: a frame's |sum J| over the frame interval) smooths an
impact of a few steps into the frame's 40 ms; the history keeps it. Its samples integrate to the
impulse log: sum_k F_k duration_k is the frame's impulse on the surface, and the contact force
(the dynamic bodies' contacts, debris impact) integrates to the rigid-contact log. ForcePeaks
checks both on every analysed frame.

The tables' columns are defined here once (name, DuckDB type); a log becomes a dict of numpy
columns, a name column as codes into its list of names (the surface table, the gauges), which
CsvRows writes as text and TableRows inserts into DuckDB.
"""

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tsim.analyze import load_filter
from tsim.record import topics as T
from tsim.record.metadata import Instrument
from tsim.record.packing import RIGID_CONTACT_FIELDS, to_seconds
from tsim.record.reader import (
    MALFORMED_ERRORS,
    RecordedSurface,
    RecordingError,
    RunReader,
    check_bounded,
    packed_points,
    printable,
)
from tsim.sim.state import ForceLog, Frame, GaugeKind, GaugeLog, RigidContactLog, SurfaceKind

if TYPE_CHECKING:  # duckdb is imported by the callers, when they open a connection
    import duckdb

# forces.csv / the forces table: one row per force sample and surface, in time then surface order
FORCES_SCHEMA = (
    ("frame", "INTEGER"),  # the frame whose interval holds the sample (not in forces.csv)
    ("t", "DOUBLE"),  # the sample's end, s
    ("duration", "DOUBLE"),  # its length, s: the forces are means over (t - duration, t]
    ("surface", "VARCHAR"),  # the surface's name
    ("kind", "VARCHAR"),  # walls, terrain, structure, body
    ("fx", "DOUBLE"),  # the fluid's force on the surface, N
    ("fy", "DOUBLE"),
    ("fz", "DOUBLE"),
    ("f", "DOUBLE"),  # |F|, N
    ("mx", "DOUBLE"),  # its moment about the surface's reference point, N m (metadata forces.reference)
    ("my", "DOUBLE"),
    ("mz", "DOUBLE"),
    ("contact_fx", "DOUBLE"),  # the dynamic bodies' contact force on the surface (debris impact), N
    ("contact_fy", "DOUBLE"),
    ("contact_fz", "DOUBLE"),
    ("contact_f", "DOUBLE"),  # |contact F|, N
)
# gauges.csv / the gauges table: one row per gauge sample, in time then gauge order. A value a
# gauge does not read (a point gauge's level, a level gauge's pressure) is empty in the CSV, NULL
GAUGES_SCHEMA = (
    ("frame", "INTEGER"),  # the frame whose interval holds the sample (not in gauges.csv)
    ("t", "DOUBLE"),  # sample time, s
    ("gauge", "VARCHAR"),  # the gauge's name
    ("kind", "VARCHAR"),  # level (at = [x, y]) or point (at = [x, y, z])
    ("level", "DOUBLE"),  # free-surface level, m (level gauges)
    ("depth", "DOUBLE"),  # flow depth above the bed, m (level gauges)
    ("pressure", "DOUBLE"),  # gauge pressure, Pa (point gauges)
    ("ux", "DOUBLE"),  # velocity, m/s: depth-averaged horizontal (uz = 0) or at the point
    ("uy", "DOUBLE"),
    ("uz", "DOUBLE"),
    ("speed", "DOUBLE"),  # |u|, m/s
    ("momentum_flux", "DOUBLE"),  # depth speed^2, m^3/s^2 (level gauges)
    ("wet", "BOOLEAN"),  # water at the gauge (a dry one reads depth 0, pressure 0)
)
# the rigid_contacts table: one row per Bullet contact point per time step
RIGID_CONTACTS_SCHEMA = (
    ("frame", "INTEGER"),  # the frame whose interval holds the step
    ("t", "DOUBLE"),  # the step's end, s
    ("body", "VARCHAR"),  # the dynamic body a (its surface name)
    ("other", "VARCHAR"),  # what it touched: b, a structure, the terrain, the walls or a body
    ("x", "DOUBLE"),  # contact point on `other`, world, m
    ("y", "DOUBLE"),
    ("z", "DOUBLE"),
    ("nx", "DOUBLE"),  # unit normal from `other` to `body`
    ("ny", "DOUBLE"),
    ("nz", "DOUBLE"),
    ("jx", "DOUBLE"),  # impulse on `body` from `other`, N s (`other` took -J)
    ("jy", "DOUBLE"),
    ("jz", "DOUBLE"),
    ("j", "DOUBLE"),  # |J|, N s
)
FORCES_CSV_COLUMNS = tuple(n for n, _ in FORCES_SCHEMA if n != "frame")
GAUGES_CSV_COLUMNS = tuple(n for n, _ in GAUGES_SCHEMA if n != "frame")

# The history's integral against the impulse logs: each sample is an impulse divided by its
# duration and multiplied back here, so the two agree to round-off, a few ulps of the summed
# magnitudes per sample; 1e-9 of them leaves room for 10^6 samples and flags any lost impulse.
INTEGRAL_RTOL = 1e-9

_KINDS = tuple(k.name.lower() for k in SurfaceKind)  # kind codes: SurfaceKind's values
_GAUGE_KINDS = tuple(k.value for k in GaugeKind)
_BATCH_VIEW = "tsim_sample_batch"


def rate_text(rate: float | None) -> str:
    """metadata forces.rate as said in summary.json and the plots."""
    return "every step" if rate is None else f"{rate:g} samples/s"


# ---------------------------------------------------------------------------- logs as columns
def surface_lookups(surfaces: Sequence[RecordedSurface]) -> tuple[list[str | None], list[int]]:
    """(name per surface id, kind code per surface id) of the surface table."""
    n = max((s.id for s in surfaces), default=-1) + 1
    names: list[str | None] = [None] * n
    kinds = [0] * n
    for s in surfaces:
        names[s.id], kinds[s.id] = s.name, int(s.kind)
    return names, kinds


def force_columns(frame: int, log: ForceLog, surfaces: Sequence[RecordedSurface]) -> dict[str, np.ndarray]:
    """A frame's ForceLog as FORCES_SCHEMA's columns, one row per sample and surface (`surface`
    and `kind` as codes: the surface id, the SurfaceKind)."""
    k, n = log.n, len(surfaces)
    ids = np.array([s.id for s in surfaces], dtype=np.int32)
    kinds = np.array([int(s.kind) for s in surfaces], dtype=np.int32)
    f, m, c = (a[:, ids].reshape(k * n, 3) for a in (log.force, log.moment, log.contact))
    return {
        "frame": np.full(k * n, frame, dtype=np.int32),
        "t": np.repeat(log.t, n),
        "duration": np.repeat(log.duration, n),
        "surface": np.tile(ids, k),
        "kind": np.tile(kinds, k),
        "fx": f[:, 0],
        "fy": f[:, 1],
        "fz": f[:, 2],
        "f": np.linalg.norm(f, axis=1),
        "mx": m[:, 0],
        "my": m[:, 1],
        "mz": m[:, 2],
        "contact_fx": c[:, 0],
        "contact_fy": c[:, 1],
        "contact_fz": c[:, 2],
        "contact_f": np.linalg.norm(c, axis=1),
    }


def gauge_columns(frame: int, log: GaugeLog, kinds: Sequence[str]) -> dict[str, np.ndarray]:
    """A frame's GaugeLog as GAUGES_SCHEMA's columns (`gauge` as the gauge's index, `kind` as
    its code in ("level", "point")); `kinds`: each gauge's kind, in the scene's order."""
    code = np.array([_GAUGE_KINDS.index(k) for k in kinds], dtype=np.int32)
    speed = np.linalg.norm(log.velocity, axis=1)
    level = code[log.gauge] == 0 if log.n else np.zeros(0, dtype=bool)
    return {
        "frame": np.full(log.n, frame, dtype=np.int32),
        "t": log.t,
        "gauge": log.gauge.astype(np.int32),
        "kind": code[log.gauge] if log.n else np.zeros(0, dtype=np.int32),
        "level": log.level,
        "depth": log.depth,
        "pressure": log.pressure,
        "ux": log.velocity[:, 0],
        "uy": log.velocity[:, 1],
        "uz": log.velocity[:, 2],
        "speed": speed,
        "momentum_flux": np.where(level, log.depth * speed**2, np.nan),
        "wet": log.wet.astype(bool),
    }


def check_rigid_ids(log: RigidContactLog, surface_ids: np.ndarray, where: str, path: str | Path) -> None:
    """RecordingError unless every body_a and body_b of the log is in `surface_ids`, the surface
    table's (the reader leaves them unchecked; a forged one would index another surface, or past
    the end of an array)."""
    for name, ids in (("body_a", log.body_a), ("body_b", log.body_b)):
        bad = ids[~np.isin(ids, surface_ids)] if ids.size else ids
        if bad.size:
            raise RecordingError(
                path,
                f"malformed {where}, topic /rigid_contacts: {name} {int(bad[0])} is not in the surface table",
            )


_RIGID_FIELDS = tuple(name for name, _ in RIGID_CONTACT_FIELDS if name != "j")  # |J| is not read


def rigid_contact_log(reader: RunReader, content, ns: int) -> RigidContactLog:
    """A /rigid_contacts message (at log time `ns`) as its RigidContactLog, every field and both
    body ids checked (RecordingError naming them): what RunReader's frames hold, without
    decoding the rest of the frame."""
    try:
        r = packed_points(content, _RIGID_FIELDS)

        def col(*names: str, dtype=np.float64) -> np.ndarray:
            return np.stack([r[n].astype(dtype) for n in names], axis=1).reshape(-1, len(names))

        log = RigidContactLog(
            t=r["t"].astype(np.float64),
            body_a=r["body_a"].astype(np.int32),
            body_b=r["body_b"].astype(np.int32),
            point=col("x", "y", "z"),
            normal=col("nx", "ny", "nz"),
            impulse=col("jx", "jy", "jz"),
        )
        check_bounded({"t": log.t, "x": log.point, "nx": log.normal, "jx": log.impulse})
    except MALFORMED_ERRORS as e:
        raise reader.malformed(ns, T.RIGID_CONTACTS, e) from None
    ids = np.array([s.id for s in reader.surfaces], dtype=np.int64)
    check_rigid_ids(log, ids, f"frame at t = {to_seconds(ns):.6g} s", reader.path)
    return log


def rigid_columns(frame: int, log: RigidContactLog) -> dict[str, np.ndarray]:
    """A frame's RigidContactLog as RIGID_CONTACTS_SCHEMA's columns (`body`, `other` as surface
    ids; check_rigid_ids first)."""
    return {
        "frame": np.full(log.t.shape[0], frame, dtype=np.int32),
        "t": log.t,
        "body": log.body_a.astype(np.int32),
        "other": log.body_b.astype(np.int32),
        "x": log.point[:, 0],
        "y": log.point[:, 1],
        "z": log.point[:, 2],
        "nx": log.normal[:, 0],
        "ny": log.normal[:, 1],
        "nz": log.normal[:, 2],
        "jx": log.impulse[:, 0],
        "jy": log.impulse[:, 1],
        "jz": log.impulse[:, 2],
        "j": np.linalg.norm(log.impulse, axis=1),
    }


class TableRows:
    """Appends column dicts (force_columns, gauge_columns, rigid_columns) to the DuckDB table
    `table` of `schema`, in batches of at least `batch_rows` rows, in the order added. A VARCHAR
    column comes as codes into its list in `lookups`; a DOUBLE NaN goes in as NULL (a value the
    gauge does not read: SQL's aggregates then skip it)."""

    def __init__(
        self,
        con: "duckdb.DuckDBPyConnection",
        table: str,
        schema: Sequence[tuple[str, str]],
        lookups: Mapping[str, Sequence[str | None]],
        *,
        batch_rows: int,
    ) -> None:
        self.con, self.table, self.schema = con, table, tuple(schema)
        self.lookups = {k: list(v) for k, v in lookups.items()}
        self.batch_rows = batch_rows
        self._parts: list[dict[str, np.ndarray]] = []
        self._queued = 0
        self.rows = 0

    def create(self) -> "TableRows":
        """CREATE TABLE with the schema's columns."""
        cols = ", ".join(f'"{n}" {t}' for n, t in self.schema)
        self.con.execute(f"CREATE TABLE {self.table} ({cols})")
        return self

    def add(self, cols: dict[str, np.ndarray]) -> None:
        n = len(cols["frame"])
        if n:
            self._parts.append(cols)
            self._queued += n
            if self._queued >= self.batch_rows:
                self.flush()

    def flush(self) -> None:
        if not self._parts:
            return
        names = [n for n, _ in self.schema]
        batch = {k: np.ascontiguousarray(np.concatenate([p[k] for p in self._parts])) for k in names}
        select = []
        for n, ty in self.schema:
            if n in self.lookups:
                select.append(f'($lookup_{n}::VARCHAR[])["{n}" + 1]')
            elif ty == "DOUBLE":
                select.append(f'CASE WHEN isnan("{n}") THEN NULL ELSE "{n}" END')
            else:
                select.append(f'"{n}"')
        self.con.register(_BATCH_VIEW, batch)
        try:
            self.con.execute(
                f"INSERT INTO {self.table} SELECT {', '.join(select)} FROM {_BATCH_VIEW}",
                {f"lookup_{k}": v for k, v in self.lookups.items()},
            )
        finally:
            self.con.unregister(_BATCH_VIEW)
        self.rows += self._queued
        self._parts, self._queued = [], 0


class CsvRows:
    """Writes column dicts as CSV rows to `path`, the `columns` given (a header first). Floats
    as Python's repr (they read back to the bit), NaN as an empty cell, booleans as true/false,
    a coded column through its list in `lookups`."""

    def __init__(self, path: str | Path, columns: Sequence[str], lookups: Mapping[str, Sequence[str | None]]):
        self.path = Path(path)
        self.columns = tuple(columns)
        self.lookups = {k: list(v) for k, v in lookups.items()}
        self._file = open(self.path, "w", newline="")  # noqa: SIM115 - closed by close()
        self._csv = csv.writer(self._file, lineterminator="\n")
        self._csv.writerow(self.columns)
        self.rows = 0

    def add(self, cols: dict[str, np.ndarray]) -> None:
        out = []
        for c in self.columns:
            v = cols[c]
            if c in self.lookups:
                names = self.lookups[c]
                out.append([names[i] for i in v.tolist()])
            elif v.dtype == bool:
                out.append(["true" if b else "false" for b in v.tolist()])
            elif v.dtype.kind == "f":
                out.append([repr(x) if x == x else "" for x in v.tolist()])
            else:
                out.append(v.tolist())
        self._csv.writerows(zip(*out, strict=True))
        self.rows += len(cols["t"])

    def close(self) -> Path:
        if not self._file.closed:
            self._file.close()
        return self.path


# ---------------------------------------------------------------------------- peaks and the check
class ForcePeaks:
    """Streams frames' force histories into per-surface peaks, and checks on every frame that
    the history integrates to the frame's impulse log (the fluid force to /contacts, the contact
    force to /rigid_contacts: +J on body a, -J on b). The structures and bodies of `cutoffs`
    (surface id -> Hz, analyze/load_filter.py) also get the peaks of their filtered history
    (their series are kept: 5 numbers a sample each; the rest is O(surfaces) memory).

    `rate`: metadata forces.rate (samples per second, None: every step); `recorded`: whether
    the recording has a force history at all (a recording from before it has no /forces: its
    peaks are None, nothing is checked); `path`: the recording, for errors."""

    def __init__(
        self,
        surfaces: Sequence[RecordedSurface],
        rate: float | None,
        recorded: bool,
        path: str | Path = "<run>",
        cutoffs: Mapping[int, float] | None = None,
    ) -> None:
        self.surfaces = tuple(surfaces)
        n = max((s.id for s in surfaces), default=-1) + 1
        self._n = n
        self._ids = np.array([s.id for s in surfaces], dtype=np.int64)
        self.rate = rate
        self.recorded = recorded
        self.path = path
        self.samples = 0
        # peaks: |fluid + contact|, |fluid|, |contact|, horizontal |fluid + contact|, |moment|,
        # horizontal |fluid| (the water's horizontal load, what a design code's drag estimates)
        self.peak = np.zeros((6, n))
        self.peak_time = np.full((6, n), np.nan)
        self.history = np.zeros((2, n, 3))  # sum F dt, sum C dt, N s
        self.scale = np.zeros((2, n))  # sum |F| dt, sum |C| dt: the check's scale
        self.logged = np.zeros((2, n, 3))  # the impulse logs: /contacts, /rigid_contacts
        self.logged_abs = np.zeros((2, n))
        self.cutoffs = dict(cutoffs or {})
        self._filter_ids = np.array(sorted(self.cutoffs), dtype=np.int64)
        # per sample: t, then (fluid + contact) x y z and the fluid's x y, for each filtered surface
        self._series: list[tuple[np.ndarray, np.ndarray]] = []
        self._filtered: dict[int, tuple[float, float, float, float]] | None = None

    @classmethod
    def for_reader(cls, reader: RunReader, meshes: Mapping | None = None) -> "ForcePeaks":
        rate = reader.metadata.forces.rate  # checked by the reader (RunMetadata)
        return cls(reader.surfaces, rate, True, reader.path, cutoffs=load_cutoffs(reader, meshes))

    def add(self, frame: Frame) -> None:
        """One frame's force history and its impulse logs."""
        n = self._n
        if not self.recorded:
            return
        forces, contacts, rigid = frame.forces, frame.contacts, frame.rigid_contacts
        check_rigid_ids(rigid, self._ids, f"frame {frame.index} (t = {frame.time:.6g} s)", self.path)
        if forces is not None and forces.force.shape[1] != n:
            forces = _padded(forces, n)
        if contacts.n:
            self.logged[0] += contacts.total_by_surface(n)
            self.logged_abs[0] += np.bincount(
                contacts.surface, weights=np.linalg.norm(contacts.impulse, axis=1), minlength=n
            )
        if rigid.t.shape[0]:
            mag = np.linalg.norm(rigid.impulse, axis=1)
            np.add.at(self.logged[1], rigid.body_a, rigid.impulse)
            np.add.at(self.logged[1], rigid.body_b, -rigid.impulse)
            self.logged_abs[1] += np.bincount(rigid.body_a, weights=mag, minlength=n)
            self.logged_abs[1] += np.bincount(rigid.body_b, weights=mag, minlength=n)
        if forces is None or not forces.n:
            return
        self.samples += forces.n
        d = forces.duration[:, None]
        total = forces.force + forces.contact  # (K,S,3)
        values = (
            np.linalg.norm(total, axis=2),
            np.linalg.norm(forces.force, axis=2),
            np.linalg.norm(forces.contact, axis=2),
            np.linalg.norm(total[:, :, :2], axis=2),
            np.linalg.norm(forces.moment, axis=2),
            np.linalg.norm(forces.force[:, :, :2], axis=2),
        )
        for q, v in enumerate(values):
            k = np.argmax(v, axis=0)  # the first sample of the frame's maximum, per surface
            best = v[k, np.arange(n)]
            up = best > self.peak[q]
            self.peak[q, up] = best[up]
            self.peak_time[q, up] = forces.t[k[up]]
        if self._filter_ids.size:
            cols = self._filter_ids
            self._series.append(
                (forces.t.copy(), np.concatenate([total[:, cols], forces.force[:, cols, :2]], axis=2))
            )
            self._filtered = None
        self.history[0] += (forces.force * d[:, :, None]).sum(axis=0)
        self.history[1] += (forces.contact * d[:, :, None]).sum(axis=0)
        self.scale[0] += (values[1] * d).sum(axis=0)
        self.scale[1] += (values[2] * d).sum(axis=0)

    def filtered_peaks(self) -> dict[int, tuple[float, float, float, float]]:
        """RecordedSurface id -> (peak |fluid + contact|, its time, peak horizontal |fluid|, its time) of
        the filtered history (analyze/load_filter.py), for the surfaces of `cutoffs`."""
        if self._filtered is None:
            self._filtered = {}
            if self._series:
                t = np.concatenate([s[0] for s in self._series])
                y = np.concatenate([s[1] for s in self._series])
                for p, sid in enumerate(self._filter_ids.tolist()):
                    tu, yf = load_filter.lowpass(t, y[:, p], self.cutoffs[sid])
                    total = load_filter.peak(tu, np.linalg.norm(yf[:, :3], axis=1))
                    fluid = load_filter.peak(tu, np.linalg.norm(yf[:, 3:], axis=1))
                    self._filtered[sid] = (*total, *fluid)
        return self._filtered

    def errors(self) -> np.ndarray:
        """(2,S) |history - log| over the tolerance scale (> 1: the check fails), fluid, contact."""
        err = np.linalg.norm(self.history - self.logged, axis=2)
        tol = INTEGRAL_RTOL * np.maximum(self.scale, self.logged_abs) + 1e-300
        return err / tol

    def failed(self) -> np.ndarray:
        """(2,S) where the check fails: an error over its tolerance, or one that is not a number
        (a sum that overflowed must not pass as NaN > 1 is False)."""
        return ~(self.errors() <= 1.0)

    def failed_surfaces(self) -> list[str]:
        """The names of the surfaces whose history does not integrate to their impulse log."""
        if not self.recorded:
            return []
        bad = self.failed().any(axis=0)
        return [s.name for s in self.surfaces if bad[s.id]]

    def warnings(self) -> list[str]:
        """What the check found wrong, per surface (nothing when the history is whole)."""
        if not self.recorded:
            return []
        out = []
        bad = self.failed()
        for s in self.surfaces:
            for q, what, log in ((0, "fluid force", "/contacts"), (1, "contact force", "/rigid_contacts")):
                if bad[q, s.id]:
                    a, b = self.history[q, s.id], self.logged[q, s.id]
                    out.append(
                        f"force history of {s.name}: the {what} integrates to {np.linalg.norm(a):.6g} N s, "
                        f"the impulse log ({log}) holds {np.linalg.norm(b):.6g} N s "
                        f"(differ by {np.linalg.norm(a - b):.3g} N s)"
                    )
        return out

    def surface_dict(self, s: RecordedSurface) -> dict:
        """summary.json's surfaces.<name>.force_history."""
        i = s.id
        if not self.recorded:
            return {"recorded": False}
        out: dict = {}
        for q, key in enumerate(
            (
                "peak_force",
                "peak_fluid_force",
                "peak_contact_force",
                "peak_horizontal_force",
                "peak_moment",
                "peak_horizontal_fluid_force",
            )
        ):
            out[key] = float(self.peak[q, i]) if self.samples else None
            out[f"{key}_time"] = _num(self.peak_time[q, i])
        if i in self.cutoffs and self.samples:
            pf, tf, ph, th = self.filtered_peaks()[i]
            out["filtered"] = {
                "cutoff_hz": self.cutoffs[i],
                "peak_force": pf,
                "peak_force_time": _num(tf),
                "peak_horizontal_fluid_force": ph,
                "peak_horizontal_fluid_force_time": _num(th),
            }
        out["impulse"] = [float(x) for x in self.history[0, i]]  # N s, sum F dt
        out["contact_impulse"] = [float(x) for x in self.history[1, i]]  # N s, sum C dt
        return out

    def horizontal_fluid_peaks(self) -> dict[str, float] | None:
        """Each surface's peak horizontal force of the water alone, N (None: no force history):
        what tsim analyze sets beside the FEMA drag estimate of the hazard maps."""
        if not self.recorded or not self.samples:
            return None
        return {s.name: float(self.peak[5, s.id]) for s in self.surfaces}

    def run_dict(self) -> dict:
        """summary.json's force_history: where the peaks come from, and the check."""
        if not self.recorded:
            return {
                "recorded": False,
                "note": "the recording has no force history (/forces): peaks are the frame-mean ones only",
            }
        err = self.errors()
        failed = self.failed_surfaces()
        return {
            "recorded": True,
            "rate": self.rate,
            "resolution": rate_text(self.rate),
            "samples": self.samples,
            "note": (
                "surfaces.<name>.force_history: maxima over the force history's samples (each the mean "
                f"force over its interval, {rate_text(self.rate)}); peak_force is |fluid + contact force| "
                "(contact: the dynamic bodies' contacts, debris impact), peak_fluid_force the fluid's "
                "alone, peak_horizontal_force the horizontal part of |fluid + contact|, peak_moment the "
                "fluid's moment about the surface's reference point; times are the samples' ends. "
                "surfaces.<name>.peak_force is the frame-mean peak of the impulse log (|frame J| / frame "
                "interval), at most the history's peak_fluid_force. force_history.filtered: the peaks of "
                "the history low-passed as a load cell's signal is (the filter below), the structures' "
                "and bodies'"
            ),
            "filter": load_filter.describe(
                {s.name: self.cutoffs[s.id] for s in self.surfaces if s.id in self.cutoffs}
            ),
            "impulse_check": {
                "rtol": INTEGRAL_RTOL,
                "max_fluid_error": _num(float(err[0].max()) * INTEGRAL_RTOL) if err.size else 0.0,
                "max_contact_error": _num(float(err[1].max()) * INTEGRAL_RTOL) if err.size else 0.0,
                "ok": not failed,
                "failed": failed,  # the surfaces whose check fails (a warning names each)
                "what": "per surface, |sum F dt - the /contacts impulse| and |sum C dt - the "
                "/rigid_contacts impulse| over max(sum |F| dt, sum |J|), over the analysed frames",
            },
        }


def load_cutoffs(reader: RunReader, meshes: Mapping | None = None) -> dict[int, float]:
    """RecordedSurface id -> the load filter's cut-off (Hz) for every structure and body of the
    recording with a mesh: sqrt(g / B), B its mesh's smallest horizontal extent."""
    meshes = reader.meshes() if meshes is None else meshes
    out = {}
    for s in reader.surfaces:
        mesh = meshes.get(s.name)
        bounds = getattr(mesh, "bounds", None)
        if s.kind not in (SurfaceKind.STRUCTURE, SurfaceKind.BODY) or bounds is None:
            continue
        ext = np.ptp(np.asarray(bounds, dtype=np.float64), axis=0)[:2]
        size = float(ext.min())
        if math.isfinite(size) and size > 0.0:
            out[s.id] = load_filter.cutoff_hz(size)
    return out


def pressure_cutoff(reader: RunReader) -> float | None:
    """The pressure gauges' filter cut-off (Hz, analyze/load_filter.py): v_max / (2 h) from the
    recording's derived parameters; None when they are missing or not finite positive numbers
    (the gauges' peaks are then reported raw only)."""
    derived = reader.metadata.derived  # finite numbers (RunMetadata), if there
    h, v = derived.get("h"), derived.get("v_max")
    if h is None or v is None or not (h > 0 and v > 0):
        return None
    fc = load_filter.pressure_cutoff_hz(float(h), float(v))
    return fc if math.isfinite(fc) else None


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None  # JSON has no NaN or infinity


def _padded(log: ForceLog, n: int) -> ForceLog:
    """The log with its surface axis cut or padded with zeros to n (a surface table whose ids
    are not 0 .. S-1: the reader's force arrays are as long as the table)."""
    m = min(n, log.force.shape[1])

    def fit(a: np.ndarray) -> np.ndarray:
        out = np.zeros((a.shape[0], n, 3))
        out[:, :m] = a[:, :m]
        return out

    return ForceLog(log.t, log.duration, fit(log.force), fit(log.moment), fit(log.contact))


# ---------------------------------------------------------------------------- analyze's outputs
class LoadTables:
    """tsim analyze's forces.csv, gauges.csv, and the plots: forces/<surface>.png per structure
    and body, gauges/level.png and gauges/pressure.png. The CSVs are written as the frames come;
    the plotted series (a few numbers per sample and plotted surface or gauge) are kept."""

    def __init__(
        self,
        out: str | Path,
        surfaces: Sequence[RecordedSurface],
        gauges: Sequence[Instrument],
        rate: float | None,
        cutoffs: Mapping[int, float] | None = None,
        pressure_cutoff: float | None = None,
    ) -> None:
        self.out = Path(out)
        self.cutoffs = dict(cutoffs or {})  # surface id -> the load filter's cut-off, Hz
        self.pressure_cutoff = pressure_cutoff  # the pressure gauges' cut-off, Hz (None: raw only)
        self.gauge_sensors = [g.kind == GaugeKind.POINT and bool(g.description.get("sensor")) for g in gauges]
        self.surfaces = tuple(surfaces)
        self.gauge_names = [g.name for g in gauges]
        self.gauge_kinds = [g.kind for g in gauges]
        self.rate = rate
        names, _ = surface_lookups(surfaces)
        self.forces = CsvRows(
            self.out / "forces.csv", FORCES_CSV_COLUMNS, {"surface": names, "kind": list(_KINDS)}
        )
        self.gauges = CsvRows(
            self.out / "gauges.csv",
            GAUGES_CSV_COLUMNS,
            {"gauge": self.gauge_names, "kind": list(_GAUGE_KINDS)},
        )
        self.plotted = [s for s in surfaces if s.kind in (SurfaceKind.STRUCTURE, SurfaceKind.BODY)]
        self._cols = np.array([s.id for s in self.plotted], dtype=np.int64)
        self._force_series: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # t, F, C (K,P,3)
        self._gauge_series: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._gauge_cache: tuple[np.ndarray, ...] | None = None  # the series concatenated
        self._filtered_gauges: dict[int, tuple[np.ndarray, np.ndarray] | None] = {}

    def add(self, frame: int, forces: ForceLog | None, gauges: GaugeLog | None) -> None:
        if forces is not None and forces.n:
            self.forces.add(force_columns(frame, forces, self.surfaces))
            if self._cols.size:
                self._force_series.append(
                    (forces.t, forces.force[:, self._cols].copy(), forces.contact[:, self._cols].copy())
                )
        if gauges is not None and gauges.n:
            self.gauges.add(gauge_columns(frame, gauges, self.gauge_kinds))
            self._gauge_series.append((gauges.t, gauges.gauge, gauges.level, gauges.pressure))
            self._gauge_cache, self._filtered_gauges = None, {}

    def close(self) -> None:
        self.forces.close()
        self.gauges.close()

    def finish(self, *, title: str = "") -> dict[str, Path]:
        """Close the CSVs and draw the plots; the files written, by key ("forces_csv",
        "gauges_csv", "forces_<surface>_png", "gauges_level_png", "gauges_pressure_png")."""
        self.close()
        files = {"forces_csv": self.forces.path, "gauges_csv": self.gauges.path}
        files.update(self._plot_forces(title))
        files.update(self._plot_gauges(title))
        return files

    def _gauge_arrays(self) -> tuple[np.ndarray, ...]:
        """The kept gauge samples, concatenated: t, gauge index, level, pressure (once: the
        summary and the plots read the same arrays after the last frame)."""
        if self._gauge_cache is None:
            self._gauge_cache = tuple(np.concatenate([s[k] for s in self._gauge_series]) for k in range(4))
        return self._gauge_cache

    def _point_record(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Point gauge i's pressure record, its finite samples in time order: (t, p)."""
        t, g, _, pressure = self._gauge_arrays()
        m = (g == i) & np.isfinite(pressure)
        order = np.argsort(t[m], kind="stable")
        return t[m][order], pressure[m][order]

    def _filtered_pressure(self, i: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Point gauge i's pressure record low-passed at the pressure cut-off, filtered once for
        the summary and the plot (None: no cut-off, or fewer than 2 samples)."""
        if i not in self._filtered_gauges:
            t, p = self._point_record(i)
            ok = self.pressure_cutoff is not None and t.shape[0] >= 2
            self._filtered_gauges[i] = load_filter.lowpass(t, p, self.pressure_cutoff) if ok else None
        return self._filtered_gauges[i]

    def gauge_summary(self) -> dict[str, dict]:
        """summary.json's `gauges`: per gauge (by name) its peaks. A level gauge: the highest
        level it read, with its time. A point gauge (a
        pressure sensor on a face, or an interpolating one in the water): the peak of its raw
        pressure record and of the record low-passed at the pressure cut-off (`filtered`, with
        the cut-off: analyze/load_filter.py), and the record's impulse per unit area
        (integral of p dt, Pa s), which the filter keeps. A gauge with no sample: nulls."""
        out: dict[str, dict] = {}
        if self._gauge_series:
            t, g, level, pressure = self._gauge_arrays()
        else:
            t = g = level = pressure = np.zeros(0)
        for i, (name, kind) in enumerate(zip(self.gauge_names, self.gauge_kinds, strict=True)):
            m = g == i
            ti = t[m]
            d: dict = {"kind": kind}
            if kind == GaugeKind.LEVEL:
                lv = level[m]
                ok = np.isfinite(lv)
                k = int(np.argmax(np.where(ok, lv, -np.inf))) if ok.any() else -1
                d["peak_level"] = _num(lv[k]) if k >= 0 else None
                d["peak_level_time"] = _num(ti[k]) if k >= 0 else None
            else:
                ti, p = self._point_record(i) if self._gauge_series else (ti, pressure[m])
                d["sensor"] = self.gauge_sensors[i]
                if p.size:
                    k = int(np.argmax(p))
                    d["peak_pressure"], d["peak_pressure_time"] = _num(p[k]), _num(ti[k])
                    impulse = float(np.trapezoid(p, ti)) if p.size > 1 else 0.0
                    d["pressure_impulse"] = _num(impulse)
                else:
                    d["peak_pressure"] = d["peak_pressure_time"] = d["pressure_impulse"] = None
                filtered = self._filtered_pressure(i) if p.size else None
                if filtered is not None:
                    pk, tk = load_filter.peak(*filtered)
                    d["filtered"] = {
                        "peak_pressure": _num(pk),
                        "peak_pressure_time": _num(tk),
                        "cutoff_hz": round(self.pressure_cutoff, 6),
                    }
            out[str(name)] = d
        return out

    def _plot_forces(self, title: str) -> dict[str, Path]:
        from matplotlib.figure import Figure  # a bare Figure: no GUI backend is started

        if not self._force_series or not self.plotted:
            return {}
        t = np.concatenate([s[0] for s in self._force_series])
        f = np.concatenate([s[1] for s in self._force_series])
        c = np.concatenate([s[2] for s in self._force_series])
        folder = self.out / "forces"
        folder.mkdir(exist_ok=True)
        files, used = {}, set()
        for p, s in enumerate(self.plotted):
            name = _file_stem(s.name)
            if name in used:
                name = f"{name}-{s.id}"
            used.add(name)
            fig = Figure(figsize=(9, 6.5), dpi=110)
            axes = fig.subplots(2, 1, sharex=True)
            contact = bool(np.any(c[:, p]))
            for ax, part, what in ((axes[0], slice(0, 3), "|F|"), (axes[1], slice(0, 2), "horizontal |F|")):
                fluid = np.linalg.norm(f[:, p, part], axis=1)
                total = np.linalg.norm(f[:, p, part] + c[:, p, part], axis=1)
                ax.plot(t, fluid, lw=1.0, label="fluid")
                if contact:
                    debris = np.linalg.norm(c[:, p, part], axis=1)
                    ax.plot(t, debris, lw=1.0, label="contact (bodies, debris)")
                    ax.plot(t, total, lw=0.8, ls="--", color="0.3", label="fluid + contact")
                k = int(np.argmax(total))
                ax.plot(t[k], total[k], "v", color="C3", ms=8)
                ax.annotate(
                    f"peak {total[k]:.4g} N at t = {t[k]:.4g} s",
                    (t[k], total[k]),
                    textcoords="offset points",
                    xytext=(8, -4),
                    fontsize="small",
                    color="C3",
                )
                fc = self.cutoffs.get(s.id)
                if fc is not None:
                    tu, yf = load_filter.lowpass(t, f[:, p, part] + c[:, p, part], fc)
                    smooth = np.linalg.norm(yf, axis=1)
                    ax.plot(tu, smooth, lw=1.4, color="C2", label=f"filtered ({fc:.3g} Hz low-pass)")
                    pk, tk = load_filter.peak(tu, smooth)
                    ax.plot(tk, pk, "^", color="C2", ms=8)
                    ax.annotate(
                        f"filtered peak {pk:.4g} N at t = {tk:.4g} s",
                        (tk, pk),
                        textcoords="offset points",
                        xytext=(8, 6),
                        fontsize="small",
                        color="C2",
                    )
                ax.set_ylabel(f"{what} (N)")
                ax.grid(True, alpha=0.3)
                ax.legend(fontsize="small", loc="upper left")
            axes[1].set_xlabel("t (s)")
            axes[0].set_title(
                f"{_label(title)}: force on {_label(s.name)} ({s.kind.name.lower()}), "
                f"force history {rate_text(self.rate)}"
            )
            fig.tight_layout()
            path = folder / f"{name}.png"
            fig.savefig(path)
            files[f"forces_{s.name}_png"] = path
        return files

    def _plot_gauges(self, title: str) -> dict[str, Path]:
        from matplotlib.figure import Figure

        if not self._gauge_series:
            return {}
        t, g, level, pressure = self._gauge_arrays()
        folder = self.out / "gauges"
        folder.mkdir(exist_ok=True)
        files = {}
        for kind, key, values, label in (
            (GaugeKind.LEVEL, "level", level, "free-surface level (m)"),
            (GaugeKind.POINT, "pressure", pressure, "gauge pressure (Pa)"),
        ):
            which = [i for i, k in enumerate(self.gauge_kinds) if k == kind]
            if not which:
                continue
            fig = Figure(figsize=(9, 4.5), dpi=110)
            ax = fig.add_subplot()
            for j, i in enumerate(which):
                m = g == i
                colour = f"C{j % 10}"
                raw = kind == GaugeKind.POINT and self.pressure_cutoff is not None
                ax.plot(
                    t[m], values[m], lw=0.6 if raw else 1.0, alpha=0.5 if raw else 1.0, color=colour,
                    label=_label(self.gauge_names[i]) + (" (raw)" if raw else ""),
                )  # fmt: skip
                filtered = self._filtered_pressure(i) if raw else None
                if filtered is not None:
                    name = _label(self.gauge_names[i])
                    ax.plot(*filtered, lw=1.5, color=colour, label=f"{name} (filtered)")
            if kind == GaugeKind.POINT and self.pressure_cutoff is not None:
                ax.set_title(
                    f"{_label(title)}: point gauges, raw and low-passed at {self.pressure_cutoff:.3g} Hz "
                    "(v_max / 2h)"
                )
            else:
                ax.set_title(f"{_label(title)}: {kind} gauges")
            ax.set_xlabel("t (s)")
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize="small")
            fig.tight_layout()
            path = folder / f"{key}.png"
            fig.savefig(path)
            files[f"gauges_{key}_png"] = path
        return files


def _label(name: str) -> str:
    """A name from a recording as plot text: control characters escaped (printable), and no
    matplotlib mathtext ($...$ would be parsed, and a stray $ fail)."""
    return printable(name).replace("$", r"\$")


def _file_stem(name: str) -> str:
    """A surface name from a recording (untrusted) as a harmless file name stem."""
    s = "".join(ch if ch.isascii() and (ch.isalnum() or ch in "_.-") else "_" for ch in str(name))
    return s.lstrip(".")[:100] or "surface"
