"""RunReader: a tsim MCAP recording read back as sim.state.Frame objects (never runs the solver).

The file itself is record/container.py's McapFile: an intact file is read through its summary,
whose chunk index takes `frames(start=...)` straight to the chunk of that frame; a file without
a usable summary (its writer was killed) is scanned once record by record. Here its content is
decoded and checked: the metadata, each topic's messages against the schema tsim writes, the
frames (every complete one kept), checkpoints, gauge and force samples, the meshes. What could
not be read is reported as a RecordingWarning (and in `.warnings`), or a RecordingError naming
the frame, the topic and the field.
"""

import bisect
import io
import json
import math
import struct
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.VoxelGrid_pb2 import VoxelGrid
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Message,
    MessageIndex,
    Schema,
)
from mcap.well_known import MessageEncoding

from tsim.record import topics as T
from tsim.record.container import (
    _FRAME_TOPICS,
    McapFile,
    RecordingError,
    RecordingWarning,
    _Corrupt,
    printable,
)
from tsim.record.metadata import RecordedSurface, RunMetadata
from tsim.record.packing import (
    CHECKPOINT_FLUID_FIELDS,
    CONTACT_FIELDS,
    ENERGY_STATS,
    FLUID_FIELDS,
    NUMPY_TYPES,
    OPTIONAL_STATS,
    RIGID_CONTACT_FIELDS,
    STATS_FIELDS,
    to_ns,
    to_seconds,
)
from tsim.sim.state import (
    WORK_NAMES,
    BodyStates,
    Checkpoint,
    ColourField,
    ContactLog,
    FluidState,
    ForceLog,
    Frame,
    FrameStats,
    GaugeKind,
    GaugeLog,
    RigidContactLog,
    WavemakerStates,
)

__all__ = [  # what tsim's other modules import from the reader (the container's errors included)
    "MALFORMED_ERRORS",
    "RecordedSurface",
    "RecordingError",
    "RecordingWarning",
    "RunReader",
    "check_bounded",
    "packed_points",
    "printable",
]

_SAMPLE_TOPICS = frozenset(T.SAMPLE_TOPICS)


class _Malformed(ValueError):
    """A field of a message that is not what tsim wrote: `field` and what is wrong with it."""

    def __init__(self, field: str, what: str) -> None:
        self.field = field
        super().__init__(f"field {field!r}: {what}")


# what decoding a message's content raises when it is not what tsim wrote (a forged field, a
# missing key, an array of the wrong length): reported as RecordingError naming the topic, frame
# and field. Not TypeError, AttributeError or ZeroDivisionError: the channel's schema is checked
# (decode) and every JSON value's type before it is used, so that one of those is a bug in tsim's
# decoding, and a traceback, not a "malformed recording"
MALFORMED_ERRORS = (_Malformed, KeyError, ValueError, IndexError, OverflowError)


# the protobuf messages of a recording, by schema name (the other topics are JSON)
_PROTOBUF_TYPES = {
    T.POINT_CLOUD_SCHEMA: PointCloud,
    T.VOXEL_GRID_SCHEMA: VoxelGrid,
    T.FRAME_TRANSFORMS_SCHEMA: FrameTransforms,
    T.SCENE_UPDATE_SCHEMA: SceneUpdate,
}


def packed_points(cloud, required: Iterable[str] = ()) -> np.ndarray:
    """A foxglove.PointCloud's points as a numpy structured array (one field per packed field).

    Raises _Malformed (a ValueError naming the field) for an unknown field type, a field outside
    the point stride, a stride that does not divide the data or a missing `required` field."""
    names = [f.name for f in cloud.fields]
    stride = int(cloud.point_stride)
    formats = []
    for f in cloud.fields:
        if f.type not in NUMPY_TYPES:
            raise _Malformed(f.name, f"unknown numeric type {f.type} (expected 1..8)")
        formats.append(NUMPY_TYPES[f.type])
        if f.offset + np.dtype(formats[-1]).itemsize > stride:
            raise _Malformed(f.name, f"offset {f.offset} does not fit the point stride {stride}")
    if len(set(names)) != len(names):
        raise _Malformed("fields", f"repeated field names {names}")
    for r in required:
        if r not in names:
            raise _Malformed(r, f"missing (the point cloud has {', '.join(names) or 'no fields'})")
    if stride == 0:
        if cloud.data:
            raise _Malformed("point_stride", f"0 with {len(cloud.data)} bytes of data")
        stride = 1
    dt = np.dtype(
        {"names": names, "formats": formats, "offsets": [f.offset for f in cloud.fields], "itemsize": stride}
    )
    if len(cloud.data) % stride:
        raise _Malformed("point_stride", f"{stride} does not divide the {len(cloud.data)} bytes of data")
    if cloud.point_stride == 0:
        return np.zeros(0, dtype=dt)
    return np.frombuffer(cloud.data, dtype=dt)


def _col(pts: np.ndarray, *names: str, dtype=np.float64) -> np.ndarray:
    if len(names) == 1:
        return pts[names[0]].astype(dtype)
    return np.stack([pts[n].astype(dtype) for n in names], axis=1).reshape(-1, len(names))


# the fields a reader needs of each layout: |J| is not read (ContactLog holds the vector), and the
# mass `m` is passed on only where the file has it
_FLUID_FIELDS = tuple(name for name, _ in FLUID_FIELDS if name != "m")
_CONTACT_FIELDS = tuple(name for name, _ in CONTACT_FIELDS if name != "j")
_RIGID_FIELDS = tuple(name for name, _ in RIGID_CONTACT_FIELDS if name != "j")
_STATS_FIELDS = {f.name: f.kind for f in STATS_FIELDS}
# The largest magnitude a force history or gauge sample may hold (a force in N, a moment in N m,
# a pressure in Pa, a level in m, a speed in m/s): far beyond any run (a tsunami's load on a
# whole pier is ~1e9 N), and far enough below float64's 1.8e308 that the sums of 10^6 samples
# and their squares (a norm) stay finite. A finite 1e308 made the peaks inf and summary.json NaN.
MAX_SAMPLE_MAGNITUDE = 1e30
# A sample's `t` against its message's log time (integer ns, to_ns(t)): the rounding to the ns
SAMPLE_TIME_TOL = 1e-9


def frame_stats(stats: Any) -> dict[str, int | float]:
    """A /stats message's fields checked and converted (frame, t, steps, ...); raises _Malformed."""
    if not isinstance(stats, dict):
        raise _Malformed("(message)", f"expected a JSON object, found {type(stats).__name__}")
    out: dict[str, int | float] = {}
    for k, kind in _STATS_FIELDS.items():
        if k not in stats:
            if k in OPTIONAL_STATS:  # a recording from before the field
                out[k] = OPTIONAL_STATS[k]
                continue
            raise _Malformed(k, "missing")
        v = stats[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (kind is int and v != int(v)):
            raise _Malformed(k, f"{v!r} is not {'an integer' if kind is int else 'a number'}")
        out[k] = kind(v)
    return out


def _number(obj: Any, key: str, limit: float | None = None) -> float:
    """obj[key] as a float: a JSON number (not a bool), finite, and |v| <= limit when one is
    given; raises _Malformed."""
    if not isinstance(obj, dict):
        raise _Malformed(key, f"expected in an object, found {type(obj).__name__}")
    v = obj[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _Malformed(key, f"{printable(v)!r} is not a finite number")
    if limit is not None and not abs(v) <= limit:
        raise _Malformed(key, f"{float(v):g} is beyond the limit of +-{limit:g} for a sample")
    return float(v)


def check_bounded(cols: dict[str, np.ndarray], limit: float = MAX_SAMPLE_MAGNITUDE) -> None:
    """_Malformed naming the first column (a record's time, point, normal or impulse) holding a
    value that is not finite or beyond +-limit: the sums over a run's records must stay finite."""
    for name, a in cols.items():
        bad = ~(np.abs(a) <= limit)
        if bad.any():
            k = int(np.flatnonzero(bad.reshape(len(a), -1).any(axis=1))[0])
            raise _Malformed(name, f"record {k}: {a[k].tolist()} is not within +-{limit:g} (or not finite)")


def _sample_time(obj: Any, ns: int) -> float:
    """A sample's `t`, which must be its message's log time (to the ns): a sample lies in the
    frame whose messages it is among, never elsewhere in time; raises _Malformed."""
    t = _number(obj, "t")
    at = to_seconds(ns)
    if not abs(t - at) <= SAMPLE_TIME_TOL + 1e-15 * abs(at):
        raise _Malformed("t", f"{t:g} s is not its message's log time, {at:.9g} s (in its frame)")
    return t


class RunReader(McapFile):
    """Reads a recording written by record.mcap_writer.RunWriter.

        with RunReader("runs/dambreak.mcap") as run:
            run.metadata         # RunMetadata (record/metadata.py): what the run was
            for frame in run.frames(start=0.1, end=0.2):   # simulated seconds, [start, end)
                ...

    Raises RecordingError for a missing file, a file that is not MCAP, an MCAP file that is not
    a tsim recording (no `tsim` metadata record) or one of another format version.

    A recording is untrusted input. Every record's declared size, and every chunk's compressed
    and uncompressed size, is checked against `max_record_size` (default
    default_max_record_size()) before it is read or decompressed, and decompression never
    produces more than the declared size. Every chunk's CRC is checked when it is read: a corrupt
    chunk is reported (RecordingWarning naming its frame and topics) and its frame left out, or,
    with strict=True, is a RecordingError. A malformed message (a field that is missing or of the
    wrong type, a stride that does not divide the data) is a RecordingError naming the topic, the
    frame and the field. Parsing only ever reads from bytes whose size was checked.
    """

    # ------------------------------------------------------------------ opening
    def _open(self) -> None:
        """The container (McapFile._open_container), then the tsim recording in it: its metadata
        records decoded and checked (RecordingError), then an unfinished file's scan reported."""
        self._open_container()
        self._checked_channels: set[int] = set()
        if T.META_TSIM not in self._records:
            raise RecordingError(
                self.path,
                f"an MCAP file, but not a tsim recording: it has no '{T.META_TSIM}' metadata record",
            )
        self.info = dict(self._records[T.META_TSIM])
        if self.info.get("format") != T.FORMAT:
            raise RecordingError(
                self.path,
                f"tsim recording format {printable(self.info.get('format'))!r}: this tsim reads {T.FORMAT!r}",
            )
        try:
            self.metadata = RunMetadata.from_records(self._records)
        except ValueError as e:
            raise RecordingError(self.path, f"bad tsim metadata: {printable(e)}") from None
        self.surfaces = self.metadata.surfaces
        self._surface_ids = np.array(sorted(s.id for s in self.surfaces), dtype=np.int64)
        # how the run ended (status, message, frames); None when the writer never finished
        self.result = dict(self._records[T.META_RESULT]) if T.META_RESULT in self._records else None
        self._report_scan()

    @property
    def run_name(self) -> str:
        """The recorded run's name as the file gives it (untrusted: see analyze.pipeline.safe_name)."""
        return self.metadata.run_name

    # ------------------------------------------------------------------ messages

    def decode(self, schema: Schema | None, channel: Channel, message: Message) -> Any:
        """A message's content: a Foxglove protobuf message, or a dict (or whatever JSON holds) for
        the JSON topics. RecordingError (naming the topic and the frame) when the channel's schema
        or encoding is not its topic's (T.TOPIC_SCHEMAS), or the message cannot be decoded. The
        protobuf topics are decoded as Foxglove's own types, never by the file's descriptors: a
        forged descriptor cannot hand the reader a message without the fields it reads."""
        if channel.id not in self._checked_channels:
            self._check_channel(schema, channel, message.log_time)
            self._checked_channels.add(channel.id)
        try:
            if channel.message_encoding == MessageEncoding.JSON:
                return json.loads(message.data)
            return _PROTOBUF_TYPES[schema.name].FromString(message.data)
        except Exception as e:  # noqa: BLE001 - protobuf's and JSON's errors alike
            raise RecordingError(
                self.path,
                f"{self._frame_label(message.log_time)}, topic "
                f"{printable(channel.topic)}: the message cannot be decoded "
                f"({type(e).__name__}: {printable(e)})",
            ) from None

    def _check_channel(self, schema: Schema | None, channel: Channel, ns: int) -> None:
        want = T.TOPIC_SCHEMAS.get(channel.topic)
        got = None if schema is None else schema.name
        encoding = MessageEncoding.Protobuf if want in _PROTOBUF_TYPES else MessageEncoding.JSON
        if want is None or got != want or channel.message_encoding != encoding:
            raise RecordingError(
                self.path,
                f"{self._frame_label(ns)}, topic {printable(channel.topic)}: schema "
                f"{printable(got)!r} in {printable(channel.message_encoding)!r}, expected "
                + (f"{want!r} in {encoding!r}" if want is not None else "a tsim topic"),
            )

    def malformed(self, ns: int, topic: str, e: Exception) -> RecordingError:
        """The error for a message whose content is not what tsim writes."""
        what = (
            str(e)
            if isinstance(e, _Malformed)
            else (
                f"field {e.args[0]!r}: missing"
                if isinstance(e, KeyError) and e.args
                else f"{type(e).__name__}: {e}"
            )
        )
        return RecordingError(
            self.path, f"malformed {self._frame_label(ns)}, topic {topic}: {printable(what)}"
        )

    def contact_log(self, content, ns: int) -> ContactLog:
        """A /contacts message as the frame's ContactLog, every field checked (RecordingError
        naming it)."""
        try:
            c = packed_points(content, _CONTACT_FIELDS)
            self._check_surface_ids(c["surface"])
            log = ContactLog(
                t=_col(c, "t"),
                point=_col(c, "x", "y", "z"),
                normal=_col(c, "nx", "ny", "nz"),
                impulse=_col(c, "jx", "jy", "jz"),
                surface=_col(c, "surface", dtype=np.int32),
                face=_col(c, "face", dtype=np.int32),
                count=_col(c, "count", dtype=np.int32),
            )
            check_bounded({"t": log.t, "x": log.point, "nx": log.normal, "jx": log.impulse})
            return log
        except MALFORMED_ERRORS as e:
            raise self.malformed(ns, T.CONTACTS, e) from None

    def stats_of(self, content, ns: int) -> dict:
        """A /stats message's fields, checked (RecordingError naming the field)."""
        try:
            return frame_stats(content)
        except _Malformed as e:
            raise self.malformed(ns, T.STATS, e) from None

    def _check_surface_ids(self, ids: np.ndarray) -> None:
        if ids.size and not np.all(np.isin(ids, self._surface_ids)):
            bad = np.setdiff1d(ids, self._surface_ids)[:5]
            raise _Malformed("surface", f"ids {bad.tolist()} are not in the surface table")

    # ------------------------------------------------------------------ frames
    @property
    def frame_times(self) -> list[float]:
        """Log time of every complete frame in s, to the ns (the /stats messages, which come last
        in a frame; Frame.time has the exact float)."""
        return [to_seconds(ns) for ns in self._frame_ns()]

    @property
    def frame_count(self) -> int:
        return len(self._frame_ns())

    def _frame_ns(self) -> list[int]:
        if getattr(self, "_frame_ns_cache", None) is None:
            if not self._indexed:
                self._frame_ns_cache = self._complete_times_scanned()
            else:
                self._frame_ns_cache = self._indexed_stats_times()
        return self._frame_ns_cache

    def _indexed_stats_times(self) -> list[int]:
        """The /stats log times from the chunks' message indexes (no chunk is decompressed)."""
        ids = {c.id for c in self._channels.values() if c.topic == T.STATS}
        out: set[int] = set()
        for ref in self._chunks:
            for cid in ids & ref.channel_ids:
                off = ref.index_offsets[cid]
                try:
                    body = self._record_or_corrupt(off, Opcode.MESSAGE_INDEX, "a message index")
                    times = [t for t, _ in MessageIndex.read(ReadDataStream(io.BytesIO(body))).records]
                except (_Corrupt, ValueError, struct.error) as e:
                    self._frame_ns_cache = sorted(out)
                    self._corrupt(ref, f"its /stats message index is damaged ({e})")
                    self._frame_ns_cache = None
                    continue
                out.update(t for t in times if ref.start <= t <= ref.end)
        return sorted(out)

    def frames(self, start: float | None = None, end: float | None = None) -> Iterator[Frame]:
        """Every complete frame with start <= time < end (simulated seconds; None: no bound),
        rebuilt as sim.state.Frame. Incomplete frames are skipped with a RecordingWarning."""
        start_ns = None if start is None else to_ns(start)
        end_ns = None if end is None else to_ns(end)
        yield from self._frames_ns(start_ns, end_ns)

    def frame(self, index: int) -> Frame:
        """Frame number `index` of the complete frames (found through the index)."""
        times = self._frame_ns()
        if not -len(times) <= index < len(times):
            raise IndexError(f"{self.path}: frame {index} of {len(times)}")
        t = times[index]
        frame = next(self._frames_ns(t, t + 1), None)
        if frame is None:
            raise RecordingError(
                self.path,
                f"frame {index % len(times)} cannot be read: "
                + (self.warnings[-1] if self.warnings else "it is incomplete"),
            )
        return frame

    # ------------------------------------------------------------------ checkpoints
    def checkpoint_times(self) -> list[float]:
        """Times (s) of the complete frames that carry a whole checkpoint (/checkpoint/fluid
        and /checkpoint), oldest first."""
        complete = set(self._frame_ns())
        seen: dict[int, set[str]] = {}
        for _, channel, msg in self.iter_messages(T.CHECKPOINT_TOPICS):
            seen.setdefault(msg.log_time, set()).add(channel.topic)
        whole = set(T.CHECKPOINT_TOPICS)
        return [to_seconds(ns) for ns in sorted(seen) if ns in complete and seen[ns] == whole]

    def checkpoint(self, t: float) -> Checkpoint:
        """The checkpoint of the frame at time t (one of checkpoint_times()), checked: the file
        is untrusted, so every field's type and size is verified (RecordingError naming it)."""
        import base64
        import binascii

        ns = to_ns(t)
        msgs = {
            channel.topic: (schema, channel, msg)
            for schema, channel, msg in self.iter_messages(T.CHECKPOINT_TOPICS, ns, ns + 1)
        }
        if set(msgs) != set(T.CHECKPOINT_TOPICS):
            raise RecordingError(self.path, f"{self._frame_label(ns)} has no whole checkpoint")
        meta = self.decode(*msgs[T.CHECKPOINT])
        cloud = self.decode(*msgs[T.CHECKPOINT_FLUID])
        topic = T.CHECKPOINT
        try:
            if not isinstance(meta, dict):
                raise _Malformed("checkpoint", "is not a JSON object")
            for key in ("frame", "steps", "lost", "particles"):
                v = meta.get(key)
                if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                    raise _Malformed(key, f"{printable(v)} is not a count")
            tm = meta.get("t")
            if isinstance(tm, bool) or not isinstance(tm, (int, float)) or not np.isfinite(tm):
                raise _Malformed("t", f"{printable(tm)} is not a time")
            surf = _float_rows(meta.get("surface_impulse"), 3, "surface_impulse")
            if surf.shape[0] != len(self.surfaces):
                raise _Malformed("surface_impulse", f"{surf.shape[0]} rows for {len(self.surfaces)} surfaces")
            bodies = _float_rows(meta.get("bodies"), 13, "bodies")
            blob = meta.get("bullet")
            if not isinstance(blob, str):
                raise _Malformed("bullet", "is not a base64 string")
            try:
                bullet = base64.b64decode(blob, validate=True)
            except (binascii.Error, ValueError):
                raise _Malformed("bullet", "is not valid base64") from None
            # the inflows' state (absent from recordings before them: none entered)
            for key in ("entered", "next_id"):
                v = meta.get(key, 0)
                if isinstance(v, bool) or not isinstance(v, int) or v < 0 or v >= 2**31:
                    raise _Malformed(key, f"{printable(v)} is not a count")
            inflow = meta.get("inflow", [])
            if not isinstance(inflow, list):
                raise _Malformed("inflow", "is not a list")
            inflow_state = []
            for k, item in enumerate(inflow):
                if not isinstance(item, dict):
                    raise _Malformed(f"inflow[{k}]", "is not an object")
                vol, layers = item.get("volume"), item.get("layers")
                if (
                    isinstance(vol, bool)
                    or not isinstance(vol, (int, float))
                    or not math.isfinite(vol)
                    or vol < 0
                ):
                    raise _Malformed(f"inflow[{k}].volume", f"{printable(vol)} is not a volume")
                if isinstance(layers, bool) or not isinstance(layers, int) or layers < 0:
                    raise _Malformed(f"inflow[{k}].layers", f"{printable(layers)} is not a count")
                inflow_state.append((float(vol), layers))
            # the energy budget (absent from recordings before it: the resumed run's starts at zero)
            energy = meta.get("energy", {})
            if not isinstance(energy, dict) or set(energy) - set(WORK_NAMES):
                raise _Malformed("energy", f"expected an object of the work by {', '.join(WORK_NAMES)}")
            for k, v in energy.items():
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise _Malformed(f"energy.{k}", f"{printable(v)} is not a finite energy")
            topic = T.CHECKPOINT_FLUID
            pts = packed_points(cloud, [n for n, _ in CHECKPOINT_FLUID_FIELDS])
            if pts.shape[0] != meta["particles"]:
                raise _Malformed("particles", f"{meta['particles']} against {pts.shape[0]} points")
            for name, kind in CHECKPOINT_FLUID_FIELDS:
                if pts.dtype[name] != np.dtype(NUMPY_TYPES[kind]):
                    raise _Malformed(name, f"type {pts.dtype[name]}, expected {np.dtype(NUMPY_TYPES[kind])}")
            ids = pts["id"].astype(np.int64)
            if ids.size and (ids.max() >= 2**31 or np.unique(ids).size != ids.size):
                raise _Malformed("id", "particle ids repeat or exceed the particle limit")
        except _Malformed as e:
            raise self.malformed(ns, topic, e) from None
        return Checkpoint(
            frame=meta["frame"],
            time=float(tm),
            steps=meta["steps"],
            lost=meta["lost"],
            x=_col(pts, "x", "y", "z"),
            v=_col(pts, "vx", "vy", "vz"),
            rho=_col(pts, "rho"),
            p=_col(pts, "p"),
            m=_col(pts, "m"),
            ids=ids,
            conc=_col(pts, "conc"),
            surface_impulse=surf,
            bodies=bodies,
            bullet=bullet,
            entered=meta.get("entered", 0),
            next_id=meta.get("next_id"),
            inflow=tuple(inflow_state),
            energy=tuple((k, float(v)) for k, v in energy.items()),
        )

    def contact_frames(self) -> Iterator[tuple[dict, ContactLog]]:
        """(stats, contacts) of every complete frame in time order: its /stats fields (frame, t,
        steps, ...; see frame_stats) and its ContactLog. Reads only the /contacts and /stats
        messages (the fluid, colour field and bodies are not decoded)."""
        complete = set(self._frame_ns())
        pending: list[ContactLog] = []  # the current log time's contacts, until its /stats comes
        t_pending = None
        for schema, channel, msg in self.iter_messages([T.CONTACTS, T.STATS]):
            if msg.log_time != t_pending:
                pending, t_pending = [], msg.log_time  # a time without /stats: an incomplete frame
            if msg.log_time not in complete:
                continue
            content = self.decode(schema, channel, msg)
            if channel.topic == T.CONTACTS:
                pending.append(self.contact_log(content, msg.log_time))
                continue
            yield self.stats_of(content, msg.log_time), _joined(pending)
            pending = []

    def _frames_ns(self, start_ns: int | None, end_ns: int | None) -> Iterator[Frame]:
        times = self._frame_ns()  # frame numbers for the messages
        # a frame's samples (gauges, forces) lie after the previous frame's time
        k = 0 if start_ns is None else bisect.bisect_left(times, start_ns)
        from_ns = start_ns if start_ns is None or k == 0 else times[k - 1] + 1
        group: dict[str, Any] = {}
        t_group = None
        samples: list[tuple[str, int, Any]] = []

        def finish() -> Frame | None:
            nonlocal samples
            mine = [x for x in samples if x[1] <= t_group]
            samples = [x for x in samples if x[1] > t_group]
            if start_ns is not None and t_group < start_ns:
                return None
            return self._assemble(t_group, group, mine)

        topics = (*T.PER_FRAME_TOPICS, T.WAVEMAKERS, *T.SAMPLE_TOPICS)
        for schema, channel, msg in self.iter_messages(topics, from_ns, end_ns):
            if channel.topic in _SAMPLE_TOPICS:
                if group and msg.log_time > t_group:
                    frame = finish()
                    group, t_group = {}, None
                    if frame is not None:
                        yield frame
                samples.append((channel.topic, msg.log_time, self.decode(schema, channel, msg)))
                continue
            if msg.log_time != t_group:
                if group:
                    frame = finish()
                    if frame is not None:
                        yield frame
                group, t_group = {}, msg.log_time
            group[channel.topic] = self.decode(schema, channel, msg)
        if group:
            frame = finish()
            if frame is not None:
                yield frame

    # ------------------------------------------------------------------ gauges and forces
    @property
    def gauge_names(self) -> tuple[str, ...]:
        """The scene's gauges in order (GaugeLog.gauge indexes them)."""
        return tuple(g.name for g in self.metadata.gauges)

    def _gauge_log(self, samples: list[tuple[str, int, Any]]) -> GaugeLog:
        """The /gauges/level and /gauges/point messages of a frame as its GaugeLog."""
        index = {(g.name, g.kind): i for i, g in enumerate(self.metadata.gauges)}
        rows = []
        for topic, ns, content in samples:
            if topic not in (T.GAUGES_LEVEL, T.GAUGES_POINT):
                continue
            kind = GaugeKind.LEVEL if topic == T.GAUGES_LEVEL else GaugeKind.POINT
            try:
                t = _sample_time(content, ns)
                gauges = content["gauges"]
                if not isinstance(gauges, dict):
                    raise _Malformed("gauges", f"expected an object, found {type(gauges).__name__}")
                for name, v in gauges.items():
                    g = index.get((name, kind))
                    if g is None:
                        raise _Malformed("gauges", f"{printable(name)!r} is not a {kind} gauge of the run")
                    if not isinstance(v, dict):
                        raise _Malformed(f"gauges.{name}", f"expected an object, found {type(v).__name__}")
                    wet = v["wet"]
                    if not isinstance(wet, bool):
                        raise _Malformed(f"gauges.{name}.wet", f"{wet!r} is not true or false")
                    u = v["u"]
                    lim = MAX_SAMPLE_MAGNITUDE
                    if kind == GaugeKind.LEVEL:
                        vel = (_number(u, "x", lim), _number(u, "y", lim), 0.0)
                        level, depth = _number(v, "level", lim), _number(v, "depth", lim)
                        rows.append((t, g, level, depth, math.nan, *vel, wet))
                    else:
                        vel = (_number(u, "x", lim), _number(u, "y", lim), _number(u, "z", lim))
                        rows.append((t, g, math.nan, math.nan, _number(v, "pressure", lim), *vel, wet))
            except MALFORMED_ERRORS as e:
                raise self.malformed(ns, topic, e) from None
        return GaugeLog.from_rows(rows)

    def _force_log(self, samples: list[tuple[str, int, Any]]) -> ForceLog:
        """The /forces messages of a frame as its ForceLog (a surface absent from a message: 0)."""
        ids = {s.name: s.id for s in self.surfaces}
        n = len(self.surfaces)
        msgs = [(ns, c) for topic, ns, c in samples if topic == T.FORCES]
        if not msgs:
            return ForceLog.empty(n)
        t = np.zeros(len(msgs))
        duration = np.zeros(len(msgs))
        values = np.zeros((3, len(msgs), n, 3))
        for k, (ns, content) in enumerate(msgs):
            try:
                t[k] = _sample_time(content, ns)
                duration[k] = _number(content, "duration")
                # the mean over (t - duration, t]: an interval of the run, after its start
                if not 0 < duration[k] <= t[k] + SAMPLE_TIME_TOL:
                    raise _Malformed(
                        "duration", f"{duration[k]:g} s: expected > 0 and at most the sample's t, {t[k]:g} s"
                    )
                surfaces = content["surfaces"]
                if not isinstance(surfaces, dict):
                    raise _Malformed("surfaces", f"expected an object, found {type(surfaces).__name__}")
                for name, v in surfaces.items():
                    if name not in ids:
                        raise _Malformed("surfaces", f"{printable(name)!r} is not in the surface table")
                    if not isinstance(v, dict):
                        raise _Malformed(f"surfaces.{name}", f"expected an object, found {type(v).__name__}")
                    for q, key in enumerate(("force", "moment", "contact")):
                        values[q, k, ids[name]] = [_number(v[key], a, MAX_SAMPLE_MAGNITUDE) for a in "xyz"]
            except MALFORMED_ERRORS as e:
                raise self.malformed(ns, T.FORCES, e) from None
        order = np.argsort(t, kind="stable")
        return ForceLog(
            t=t[order],
            duration=duration[order],
            force=values[0, order],
            moment=values[1, order],
            contact=values[2, order],
        )

    def sample_frames(self) -> Iterator[tuple[int, float, GaugeLog, ForceLog]]:
        """(frame index, frame time, its GaugeLog, its ForceLog) of every complete frame, reading
        only the sample topics and /stats (the fluid is not decoded)."""
        pending: list[tuple[str, int, Any]] = []
        complete = set(self._frame_ns())
        for schema, channel, msg in self.iter_messages([*T.SAMPLE_TOPICS, T.STATS]):
            if channel.topic != T.STATS:
                pending.append((channel.topic, msg.log_time, self.decode(schema, channel, msg)))
                continue
            mine = [x for x in pending if x[1] <= msg.log_time]
            pending = [x for x in pending if x[1] > msg.log_time]
            if msg.log_time not in complete:
                continue
            stats = self.stats_of(self.decode(schema, channel, msg), msg.log_time)
            yield int(stats["frame"]), float(stats["t"]), self._gauge_log(mine), self._force_log(mine)

    def _assemble(self, ns: int, m: dict[str, Any], samples=()) -> Frame | None:
        missing = _FRAME_TOPICS - m.keys()
        if self.wavemaker_names and T.WAVEMAKERS not in m:
            missing = missing | {T.WAVEMAKERS}
        if missing:
            self._warn(
                f"frame at t = {to_seconds(ns):.6g} s is incomplete "
                f"(no {', '.join(sorted(missing))}): skipped"
            )
            return None
        stats = self.stats_of(m[T.STATS], ns)
        topic = T.FLUID
        try:
            fl = packed_points(m[T.FLUID], _FLUID_FIELDS)
            extra = {n: _col(fl, n) for n in fl.dtype.names if n not in _FLUID_FIELDS}
            fluid = _fluid_state(
                x=_col(fl, "x", "y", "z"),
                v=_col(fl, "vx", "vy", "vz"),
                rho=_col(fl, "rho"),
                p=_col(fl, "p"),
                ids=_col(fl, "id", dtype=np.int64),
                extra=extra,
            )
            if fluid.ids.size > 1 and np.any(np.diff(fluid.ids) < 0):
                order = np.argsort(fluid.ids, kind="stable")
                fluid = _reordered(fluid, order)
            contacts = self.contact_log(m[T.CONTACTS], ns)  # raises its own RecordingError
            topic = T.RIGID_CONTACTS
            r = packed_points(m[T.RIGID_CONTACTS], _RIGID_FIELDS)
            rigid = RigidContactLog(
                t=_col(r, "t"),
                body_a=_col(r, "body_a", dtype=np.int32),
                body_b=_col(r, "body_b", dtype=np.int32),
                point=_col(r, "x", "y", "z"),
                normal=_col(r, "nx", "ny", "nz"),
                impulse=_col(r, "jx", "jy", "jz"),
            )
            check_bounded({"t": rigid.t, "x": rigid.point, "nx": rigid.normal, "jx": rigid.impulse})
            topic = T.COLOUR_FIELD
            colour = _colour(m[T.COLOUR_FIELD])
            topic = T.BODIES
            bodies = _bodies(m[T.BODIES], m[T.BODY_VELOCITIES])
            topic = T.WAVEMAKERS
            wavemakers = self._wavemakers(m.get(T.WAVEMAKERS), ns)
        except MALFORMED_ERRORS as e:
            raise self.malformed(ns, topic, e) from None
        gauges, forces = self._gauge_log(list(samples)), self._force_log(list(samples))
        return Frame(
            index=int(stats["frame"]),
            time=float(stats["t"]),
            fluid=fluid,
            contacts=contacts,
            rigid_contacts=rigid,
            colour=colour,
            bodies=bodies,
            stats=FrameStats(
                t=float(stats["t"]),
                steps=int(stats["steps"]),
                dt=float(stats["dt"]),
                particles=int(stats["particles"]),
                lost=int(stats["lost"]),
                kinetic_energy=float(stats["kinetic_energy"]),
                max_speed=float(stats["max_speed"]),
                wall_time=float(stats["wall_time"]),
                entered=int(stats["entered"]),
                **{k: float(stats[k]) for k in ENERGY_STATS},
            ),
            gauges=gauges,
            forces=forces,
            wavemakers=wavemakers,
        )

    @property
    def wavemaker_names(self) -> tuple[str, ...]:
        """The run's wavemakers in order (metadata run.wavemakers; () for none, or a recording
        older than them)."""
        return tuple(w.name for w in self.metadata.wavemakers)

    def _wavemakers(self, transforms, ns: int) -> WavemakerStates | None:
        """A frame's /wavemakers message as the paddles' displacements, in the run's order (a
        pose holds no velocity: velocity is None; the motion itself is in the metadata)."""
        names = self.wavemaker_names
        if not names:
            return None
        pos = {}
        for tf in transforms.transforms:
            name = tf.child_frame_id.removeprefix(T.WAVEMAKER_FRAME_PREFIX)
            xyz = (tf.translation.x, tf.translation.y, tf.translation.z)
            if not all(math.isfinite(c) for c in xyz):
                raise _Malformed(tf.child_frame_id, f"translation {list(xyz)} is not finite")
            pos[name] = xyz
        absent = [n for n in names if n not in pos]
        if absent:
            raise _Malformed("transforms", f"no pose of wavemaker {printable(absent[0])!r}")
        position = np.array([pos[n] for n in names], dtype=float).reshape(-1, 3)
        return WavemakerStates(names=names, position=position, velocity=None)

    # ------------------------------------------------------------------ meshes

    def meshes(self) -> dict:
        """Surface name -> trimesh.Trimesh, from the PLY attachments (as Simulation.surface_meshes()).
        RecordingError naming the attachment for one that is not a sound PLY mesh."""
        import trimesh

        out = {}
        for a in self.attachments():
            if a.name.startswith(T.MESH_PREFIX) and a.name.endswith(T.MESH_SUFFIX):
                name = a.name[len(T.MESH_PREFIX) : -len(T.MESH_SUFFIX)]
                what = f"mesh attachment {printable(a.name)!r}"
                try:
                    _check_ply(a.data)
                    mesh = trimesh.load(io.BytesIO(a.data), file_type="ply", process=False, force="mesh")
                    faces = np.asarray(mesh.faces)
                    if faces.size and (faces.min() < 0 or faces.max() >= len(mesh.vertices)):
                        raise ValueError("a face refers to a vertex it does not have")
                    if not np.all(np.isfinite(np.asarray(mesh.vertices))):
                        raise ValueError("non-finite vertex coordinates")
                except RecordingError:
                    raise
                except Exception as e:  # noqa: BLE001 - whatever trimesh makes of a bad file
                    raise RecordingError(
                        self.path, f"{what}: not a readable PLY mesh ({type(e).__name__}: {printable(e)})"
                    ) from None
                out[name] = mesh
        return out

    # ------------------------------------------------------------------ closing


def _float_rows(value: Any, width: int, field: str) -> np.ndarray:
    """A JSON list of rows of `width` finite numbers as a (K, width) array; _Malformed if not."""
    if not isinstance(value, list) or not all(
        isinstance(r, list)
        and len(r) == width
        and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in r)
        for r in value
    ):
        raise _Malformed(field, f"is not a list of rows of {width} numbers")
    out = np.array(value, dtype=np.float64).reshape(-1, width)
    if not np.all(np.isfinite(out)):
        raise _Malformed(field, "holds a non-finite number")
    return out


_PLY_SIZES = {
    "char": 1,
    "uchar": 1,
    "int8": 1,
    "uint8": 1,
    "short": 2,
    "ushort": 2,
    "int16": 2,
    "uint16": 2,
    "int": 4,
    "uint": 4,
    "int32": 4,
    "uint32": 4,
    "float": 4,
    "float32": 4,
    "double": 8,
    "float64": 8,
}


def _check_ply(data: bytes) -> None:
    """A PLY header whose element counts the data can hold (a header claiming 10^11 vertices
    must not make a reader allocate for them); ValueError otherwise."""
    if not data.startswith(b"ply"):
        raise ValueError("no PLY magic ('ply') at its start")
    end = data.find(b"end_header", 0, 1 << 16)
    if end < 0:
        raise ValueError("no end_header in its first 64 KiB")
    lines = data[:end].decode("ascii", errors="replace").splitlines()
    binary = any(ln.startswith("format binary") for ln in lines)
    need = 0
    elements: list[list] = []
    for ln in lines:
        words = ln.split()
        if words[:1] == ["element"] and len(words) == 3:
            count = int(words[2])
            if count < 0:
                raise ValueError(f"element {words[1]}: negative count {count}")
            elements.append([words[1], count, 0])
        elif words[:1] == ["property"] and elements:
            if len(words) >= 2 and words[1] == "list" and len(words) >= 5:
                size = _PLY_SIZES.get(words[2])  # the list's count; its items may be none
            else:
                size = _PLY_SIZES.get(words[1]) if len(words) >= 3 else None
            if size is None:
                raise ValueError(f"property line {ln!r}: unknown type")
            elements[-1][2] += size
    for _name, count, size in elements:
        need += count * (size if binary else 2)  # ascii: at least a digit and a separator
    if need > len(data) - end:
        raise ValueError(
            f"its header declares {', '.join(f'{c} {n}' for n, c, _ in elements)}: "
            f"at least {need} bytes, the attachment has {len(data) - end}"
        )


def _joined(logs: list[ContactLog]) -> ContactLog:
    """One ContactLog of a frame's /contacts messages (tsim writes one; a forged file may have more)."""
    if len(logs) == 1:
        return logs[0]
    if not logs:
        return ContactLog.empty()
    import dataclasses

    return ContactLog(
        **{f.name: np.concatenate([getattr(c, f.name) for c in logs]) for f in dataclasses.fields(ContactLog)}
    )


def _fluid_state(*, x, v, rho, p, ids, extra):
    """A FluidState of the recorded fields; extra fields (e.g. a per-particle mass `m`) are passed
    on where FluidState has them."""
    import dataclasses

    names = {f.name for f in dataclasses.fields(FluidState)}
    kw = {k: a for k, a in extra.items() if k in names}
    return FluidState(x=x, v=v, rho=rho, p=p, ids=ids, **kw)


def _reordered(fluid, order):
    import dataclasses

    if dataclasses.is_dataclass(fluid):
        kw = {}
        for f in dataclasses.fields(fluid):
            a = getattr(fluid, f.name)
            kw[f.name] = a[order] if isinstance(a, np.ndarray) and a.shape[:1] == order.shape else a
        return type(fluid)(**kw)
    return FluidState(fluid.x[order], fluid.v[order], fluid.rho[order], fluid.p[order], fluid.ids[order])


def _colour(grid) -> ColourField | None:
    if not grid.data:
        return None
    nx, ny = grid.column_count, grid.row_count
    if nx == 0 or ny == 0:
        raise _Malformed("column_count", f"{nx} x {ny} voxels a slice, with {len(grid.data)} bytes of data")
    if grid.cell_stride != 4 or grid.row_stride != 4 * nx or grid.slice_stride != 4 * nx * ny:
        raise _Malformed("cell_stride", "expected tightly packed float32 voxels")
    nz = len(grid.data) // grid.slice_stride
    values = np.frombuffer(grid.data, dtype="<f4").reshape(nz, ny, nx).transpose(2, 1, 0)
    p = grid.pose.position
    return ColourField(
        origin=np.array([p.x, p.y, p.z]),
        spacing=float(grid.cell_size.x),
        values=np.ascontiguousarray(values, dtype=np.float32),
    )


def _bodies(transforms, velocities: dict) -> BodyStates:
    names = tuple(tf.child_frame_id.removeprefix(T.BODY_FRAME_PREFIX) for tf in transforms.transforms)
    pos = np.array(
        [[tf.translation.x, tf.translation.y, tf.translation.z] for tf in transforms.transforms], dtype=float
    ).reshape(-1, 3)
    quat = np.array(
        [[tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w] for tf in transforms.transforms],
        dtype=float,
    ).reshape(-1, 4)
    if not isinstance(velocities, dict):
        raise _Malformed("(message)", f"expected a JSON object, found {type(velocities).__name__}")
    names_v = velocities["names"]
    if not isinstance(names_v, list) or not all(isinstance(n, str) for n in names_v):
        raise _Malformed("names", "expected an array of body names")
    row = {n: i for i, n in enumerate(names_v)}
    v = _float_rows(velocities["velocity"], 3, "velocity")
    w = _float_rows(velocities["angular_velocity"], 3, "angular_velocity")
    if not len(v) == len(w) == len(names_v):
        raise _Malformed("velocity", f"{len(v)} and {len(w)} vectors for {len(names_v)} bodies")
    idx = [row[n] for n in names]
    return BodyStates(names, pos, quat, v[idx].reshape(-1, 3), w[idx].reshape(-1, 3))
