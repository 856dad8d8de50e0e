"""summary.json: per-surface impulse totals, peak forces (the frame-mean one of the impulse log, and
those of the force history at impact resolution), first contact; the run's frames and losses."""

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from tsim.analyze.histories import ForcePeaks
from tsim.record.packing import to_ns, to_seconds
from tsim.record.reader import RecordedSurface, RunReader
from tsim.sim.state import ContactLog, Frame


class AnalysisError(Exception):
    """The recording cannot be analysed as asked (no complete frame, an empty frame range)."""


def parse_frames(text: str | None) -> slice | None:
    """'A:B', 'A:', ':B', 'A:B:S' or 'A' (that one frame) as a slice of frame positions."""
    if text is None or text.strip() in ("", ":"):
        return None
    parts = text.split(":")
    try:
        if len(parts) == 1:
            i = int(parts[0])
            return slice(i, i + 1 if i != -1 else None)
        if len(parts) > 3:
            raise ValueError
        a, b, *s = (int(p) if p.strip() else None for p in parts)
    except ValueError:
        raise AnalysisError(
            f"--frames {text!r}: expected A:B (python slice of frame numbers, "
            "either side optional, e.g. 10:, :50, 0:100:5)"
        ) from None
    step = s[0] if s else None
    if step is not None and step <= 0:
        raise AnalysisError(f"--frames {text!r}: the step must be a positive integer")
    return slice(a, b, step)


def frame_positions(reader: RunReader, frames: slice | None = None) -> range:
    """Positions (0 = the first complete frame) of the frames `frames` selects, in time order."""
    sel = range(reader.frame_count)[frames if frames is not None else slice(None)]
    return sel if sel.step > 0 else sel[::-1]


def iter_frames(reader: RunReader, frames: slice | None = None) -> Iterator[Frame]:
    """The selected complete frames, one at a time (never more than one in memory).

    Raises AnalysisError when the selection is empty (a file cut before its first frame ends,
    or a range past the last frame)."""
    sel = frame_positions(reader, frames)
    if not sel:
        n = reader.frame_count
        what = "no complete frame" if n == 0 else f"no frame in {_slice_text(frames)} of its {n} frames"
        raise AnalysisError(f"{reader.path}: {what}")
    times = reader.frame_times
    if sel.step == 1:
        # one pass over the chunks from the first to the last selected frame
        keep = {to_ns(times[i]) for i in sel}
        end = to_seconds(to_ns(times[sel[-1]]) + 1)
        for f in reader.frames(start=times[sel[0]], end=end):
            if to_ns(f.time) in keep:
                yield f
    else:
        for i in sel:  # a sparse selection: seek to each one through the index
            yield reader.frame(i)


def _slice_text(s: slice | None) -> str:
    if s is None:
        return ":"
    a = "" if s.start is None else str(s.start)
    b = "" if s.stop is None else str(s.stop)
    return f"{a}:{b}" + (f":{s.step}" if s.step not in (None, 1) else "")


@dataclass(frozen=True)
class SurfaceTotals:
    """One surface's impulse over a run (what tsim compare sets side by side)."""

    records: int  # contact records
    total_impulse: float  # |sum J|, N s
    sum_abs_impulse: float  # sum |J|, N s
    peak_force: float  # max over frames of the frame's |sum J| / the frame interval, N
    peak_force_t: float | None  # the frame time of that peak, s
    first_contact: float | None  # earliest contact time (of a record with count > 0), s


class SurfaceImpulse:
    """Streams frames' contact logs into per-surface impulse totals (O(surfaces) memory): the one
    place they are computed, for summary.json and for tsim compare (through the query cache)."""

    def __init__(self, surfaces: tuple[RecordedSurface, ...], frame_interval: float) -> None:
        self.surfaces = surfaces
        self.frame_interval = float(frame_interval)
        n = max((s.id for s in surfaces), default=-1) + 1
        self._n = n
        self.impulse = np.zeros((n, 3))
        self.abs_impulse = np.zeros(n)
        self.peak_force = np.zeros(n)
        self.peak_time = np.full(n, np.nan)
        self.first_contact = np.full(n, np.inf)
        self.contacts = np.zeros(n, dtype=np.int64)
        self.records = np.zeros(n, dtype=np.int64)

    def add(self, time: float, c: ContactLog) -> None:
        """The contact log of the frame at `time` (s)."""
        n = self._n
        frame_j = c.total_by_surface(n) if c.n else np.zeros((n, 3))
        self.impulse += frame_j
        # the frame's impulse was taken over one frame interval: its mean force
        force = np.linalg.norm(frame_j, axis=1) / self.frame_interval
        up = force > self.peak_force
        self.peak_force[up] = force[up]
        self.peak_time[up] = time
        if c.n:
            self.contacts += np.bincount(c.surface, weights=c.count, minlength=n).astype(np.int64)
            self.records += np.bincount(c.surface, minlength=n)
            self.abs_impulse += np.bincount(c.surface, weights=np.linalg.norm(c.impulse, axis=1), minlength=n)
            hit = c.count > 0
            np.minimum.at(self.first_contact, c.surface[hit], c.t[hit])

    def surfaces_dict(self) -> dict:
        """summary.json's `surfaces`: per surface name, its figures."""
        out = {}
        for s in self.surfaces:
            j = self.impulse[s.id]
            out[s.name] = {
                "id": s.id,
                "kind": s.kind.name.lower(),
                "impulse": [float(x) for x in j],  # N s, sum of every record's J
                "impulse_magnitude": float(np.linalg.norm(j)),  # N s
                "sum_abs_impulse": float(self.abs_impulse[s.id]),  # N s, sum of every record's |J|
                "peak_force": float(self.peak_force[s.id]),  # N, max over frames |frame J| / interval
                "peak_force_time": _num(self.peak_time[s.id]),  # s, the time of that frame
                "first_contact_time": _num(self.first_contact[s.id]),  # s, earliest record's t
                "contacts": int(self.contacts[s.id]),  # particle contacts, sum of `count`
                "records": int(self.records[s.id]),
            }
        return out

    def totals(self) -> dict[str, SurfaceTotals]:
        """Per surface name, in surface order, its SurfaceTotals (the same numbers as surfaces_dict)."""
        return {
            name: SurfaceTotals(
                records=d["records"],
                total_impulse=d["impulse_magnitude"],
                sum_abs_impulse=d["sum_abs_impulse"],
                peak_force=d["peak_force"],
                peak_force_t=d["peak_force_time"],
                first_contact=d["first_contact_time"],
            )
            for name, d in self.surfaces_dict().items()
        }


class SummaryAccumulator:
    """Streams frames into summary.json (O(surfaces) memory). `peaks`: the force history's
    (ForcePeaks.for_reader; None: a run without one, summary.json says so)."""

    def __init__(
        self, surfaces: tuple[RecordedSurface, ...], frame_interval: float, peaks: ForcePeaks | None = None
    ) -> None:
        self.surface_impulse = SurfaceImpulse(surfaces, frame_interval)
        self.frame_interval = self.surface_impulse.frame_interval
        self.peaks = peaks if peaks is not None else ForcePeaks(surfaces, None, recorded=False)
        self.frames = 0
        self.first: Frame | None = None
        self.last: Frame | None = None

    def add(self, frame: Frame) -> None:
        self.surface_impulse.add(frame.time, frame.contacts)
        self.peaks.add(frame)
        self.frames += 1
        if self.first is None:
            self.first = _light(frame)
        self.last = _light(frame)

    def result(
        self, reader: RunReader, frames: slice | None = None, warnings: list[str] | None = None
    ) -> dict:
        """summary.json's content."""
        md = reader.metadata
        times = reader.frame_times
        first, last = self.first, self.last
        surfaces = self.surface_impulse.surfaces_dict()
        for s in self.surface_impulse.surfaces:
            surfaces[s.name]["force_history"] = self.peaks.surface_dict(s)
        return {
            "name": md.run_name,
            "file": str(reader.path),
            "tsim_version": reader.info.get("version"),
            "status": (reader.result or {}).get("status", "unfinished"),
            "frames": reader.frame_count,  # complete frames in the file
            "duration": (times[-1] - times[0]) if times else 0.0,  # s, first to last complete frame
            "frame_interval": self.frame_interval,
            "initial_particles": md.particles,
            "particles_lost": last.stats.lost if last else 0,  # by the last analysed frame
            "particles_entered": last.stats.entered if last else 0,  # through the inflows, by then
            "particles": last.stats.particles if last else 0,  # alive in the last analysed frame
            "analysed": {
                "frames": self.frames,
                "range": _slice_text(frames),
                "first_frame": first.index if first else None,
                "last_frame": last.index if last else None,
                "start_time": first.time if first else None,
                "end_time": last.time if last else None,
            },
            "force_history": self.peaks.run_dict(),
            "surfaces": surfaces,
            "warnings": list(reader.warnings if warnings is None else warnings),
        }


def _light(frame: Frame) -> Frame:
    """A frame without its arrays: only index, time and stats are kept between frames."""
    from dataclasses import replace

    gone = ("fluid", "contacts", "rigid_contacts", "colour", "bodies", "gauges", "forces")
    return replace(frame, **dict.fromkeys(gone))


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None  # JSON has no NaN or infinity


def json_safe(obj, where: str = "") -> tuple[object, list[str]]:
    """(obj with every float that is not finite as None, the dotted keys where one was): what
    json.dumps(..., allow_nan=False) takes. summary.json must be JSON (RFC 8259 has no NaN or
    Infinity, and strict readers refuse them), whatever a recording's numbers did to a sum."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None, [where or "(top)"]
    if isinstance(obj, np.floating):
        return json_safe(float(obj), where)
    if isinstance(obj, dict):
        out, bad = {}, []
        for k, v in obj.items():
            out[k], b = json_safe(v, f"{where}.{k}" if where else str(k))
            bad += b
        return out, bad
    if isinstance(obj, (list, tuple)):
        out, bad = [], []
        for i, v in enumerate(obj):
            c, b = json_safe(v, f"{where}[{i}]")
            out.append(c)
            bad += b
        return out, bad
    return obj, []


def frame_interval(reader: RunReader) -> float:
    """Simulated seconds between output frames (the recorded run's)."""
    return reader.metadata.time.frame_interval


def summarize(reader: RunReader, frames: slice | None = None) -> dict:
    """summary.json's content for the selected frames (streams them; one frame in memory)."""
    acc = SummaryAccumulator(reader.surfaces, frame_interval(reader), ForcePeaks.for_reader(reader))
    for f in iter_frames(reader, frames):
        acc.add(f)
    return acc.result(reader, frames, [*reader.warnings, *acc.peaks.warnings()])
