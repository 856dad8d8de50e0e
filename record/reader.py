"""RunReader: a tsim MCAP recording read back as sim.state.Frame objects (never runs the solver).

An intact file is read through its summary: the chunk index takes `frames(start=...)` straight
to the chunk of that frame. A file without a usable summary (its writer was killed) is scanned
once record by record: every complete frame is kept, what could not be read is reported as a
RecordingWarning (and in `.warnings`).
"""

import inspect
import io
import json
import struct
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.well_known import MessageEncoding
from mcap_protobuf.decoder import DecoderFactory

from record import topics as T
from sim.state import (
    BodyStates,
    ColourField,
    ContactLog,
    FluidState,
    Frame,
    FrameStats,
    RigidContactLog,
    SurfaceKind,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"
_NUMPY_TYPES = {1: "u1", 2: "i1", 3: "<u2", 4: "<i2", 5: "<u4", 6: "<i4", 7: "<f4", 8: "<f8"}
_FRAME_TOPICS = frozenset(T.PER_FRAME_TOPICS)
# mcap 1.6 renamed the time bounds (start_time / end_time are deprecated there); older ones lack the new
_NEW_BOUNDS = "starting_at" in inspect.signature(SeekingReader.iter_messages).parameters


class RecordingError(Exception):
    """A file that cannot be read as a tsim recording: `path` and `what` is wrong with it."""

    def __init__(self, path: str | Path, what: str) -> None:
        self.path = Path(path)
        self.what = what
        super().__init__(f"{path}: {what}")


class RecordingWarning(UserWarning):
    """Part of a recording could not be read (a truncated file): what was skipped."""


@dataclass(frozen=True)
class Surface:
    """A named surface of the recorded run (as sim.solver.Surface, without importing the solver)."""

    id: int
    name: str
    kind: SurfaceKind


@dataclass
class _ChunkRef:
    """Where a chunk is, and which per-frame topics it holds at each log time (stream scan)."""

    offset: int  # of the chunk record's opcode
    start: int
    end: int
    topics: dict[int, set[str]] = field(default_factory=dict)


def to_ns(t: float) -> int:
    """Simulated seconds as MCAP log-time nanoseconds (as the writer rounds them)."""
    return int(round(t * 1e9))


def packed_points(cloud) -> np.ndarray:
    """A foxglove.PointCloud's points as a numpy structured array (one field per packed field)."""
    dt = np.dtype({"names": [f.name for f in cloud.fields],
                   "formats": [_NUMPY_TYPES[f.type] for f in cloud.fields],
                   "offsets": [f.offset for f in cloud.fields],
                   "itemsize": cloud.point_stride})
    if cloud.point_stride == 0:
        return np.zeros(0, dtype=dt)
    return np.frombuffer(cloud.data, dtype=dt)


def _col(pts: np.ndarray, *names: str, dtype=np.float64) -> np.ndarray:
    if len(names) == 1:
        return pts[names[0]].astype(dtype)
    return np.stack([pts[n].astype(dtype) for n in names], axis=1).reshape(-1, len(names))


class RunReader:
    """Reads a recording written by record.mcap_writer.RunWriter.

        with RunReader("runs/dambreak.mcap") as run:
            run.metadata         # == Simulation.metadata() of the recorded run
            for frame in run.frames(start=0.1, end=0.2):   # simulated seconds, [start, end)
                ...

    Raises RecordingError for a missing file, a file that is not MCAP, an MCAP file that is not
    a tsim recording (no `tsim` metadata record) or one of another format version.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.warnings: list[str] = []
        try:
            self._file = open(self.path, "rb")  # closed by close()
        except FileNotFoundError:
            raise RecordingError(self.path, "no such file") from None
        except IsADirectoryError:
            raise RecordingError(self.path, "is a directory, expected an .mcap file") from None
        except OSError as e:
            raise RecordingError(self.path, f"cannot open: {e.strerror or e}") from None
        try:
            self._open()
        except BaseException:
            self._file.close()
            raise

    # ------------------------------------------------------------------ opening
    def _open(self) -> None:
        f = self._file
        size = f.seek(0, io.SEEK_END)
        f.seek(0)
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            what = "empty file" if size == 0 else "does not start with the MCAP magic bytes"
            raise RecordingError(self.path, f"not an MCAP file ({what})")
        self._size = size
        self._decoders: dict[int, Any] = {}
        self._factory = DecoderFactory()
        self._mcap: SeekingReader | None = None
        self.summary = None
        records: list[Metadata] = []
        try:
            f.seek(-len(MCAP_MAGIC), io.SEEK_END)
            if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise ValueError("no closing magic")
            f.seek(0)
            reader = SeekingReader(f, decoder_factories=[self._factory])
            summary = reader.get_summary()
            if summary is None:
                raise ValueError("no summary section")
            records = list(reader.iter_metadata())
            self._mcap, self.summary = reader, summary
        except Exception as e:  # noqa: BLE001 - anything wrong with the end of the file: scan it
            self._scan(reason=str(e) or type(e).__name__)
            records = self._scan_metadata
        self._records = {m.name: dict(m.metadata) for m in records}
        if T.META_TSIM not in self._records:
            raise RecordingError(self.path, "an MCAP file, but not a tsim recording: it has no "
                                 f"'{T.META_TSIM}' metadata record")
        self.info = dict(self._records[T.META_TSIM])
        if self.info.get("format") != T.FORMAT:
            raise RecordingError(self.path, f"tsim recording format {self.info.get('format')!r}: "
                                 f"this tsim reads {T.FORMAT!r}")
        try:
            self.metadata = self._decode_metadata()
        except (KeyError, ValueError) as e:
            raise RecordingError(self.path, f"bad tsim metadata: {e}") from None
        self.surfaces = tuple(Surface(s["id"], s["name"], SurfaceKind[s["kind"].upper()])
                              for s in self.metadata["surfaces"])
        # how the run ended (status, message, frames); None when the writer never finished
        self.result = dict(self._records[T.META_RESULT]) if T.META_RESULT in self._records else None
        if self._mcap is None:
            self._warn(self._scan_report(), stacklevel=4)  # at the caller of RunReader()

    @property
    def indexed(self) -> bool:
        """True when the file was read through its summary and index (a finished file)."""
        return self._mcap is not None

    def _warn(self, msg: str, stacklevel: int = 3) -> None:
        self.warnings.append(msg)
        warnings.warn(f"{self.path}: {msg}", RecordingWarning, stacklevel=stacklevel)

    def _decode_metadata(self) -> dict:
        r = self._records
        out: dict[str, Any] = {
            "scene": {k: json.loads(v) for k, v in r[T.META_SCENE].items()},
            "derived": {k: json.loads(v) for k, v in r[T.META_DERIVED].items()},
            "surfaces": [{"id": int(k), **json.loads(v)}
                         for k, v in sorted(r[T.META_SURFACES].items(), key=lambda kv: int(kv[0]))],
        }
        out.update({k: json.loads(v) for k, v in r[T.META_RUN].items()})
        return out

    def _scan(self, reason: str) -> None:
        """No usable summary: read the file record by record, as far as it is whole."""
        f = self._file
        self._scan_reason = reason
        self._chunks: list[_ChunkRef] = []
        self._scan_metadata: list[Metadata] = []
        self._attachment_refs: list[tuple[int, int]] = []
        self._channels: dict[int, Channel] = {}
        self._schemas: dict[int, Schema] = {}
        self._scan_stop: str | None = None
        pos = len(MCAP_MAGIC)
        f.seek(pos)
        while True:
            head = f.read(9)
            if len(head) < 9:
                if head:
                    self._scan_stop = f"{len(head)} bytes of a record header at byte {pos}"
                elif self._scan_stop is None:
                    self._scan_stop = f"the file ends at byte {pos} without a footer"
                break
            opcode, length = struct.unpack("<BQ", head)
            if pos + 9 + length > self._size:
                self._scan_stop = (f"an incomplete record (opcode {opcode:#04x}) at byte {pos}: "
                                   f"{self._size - pos - 9} of its {length} bytes")
                break
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                break  # the data section is whole; only the summary after it was unusable
            if opcode in (Opcode.CHUNK, Opcode.METADATA, Opcode.SCHEMA, Opcode.CHANNEL):
                body = ReadDataStream(io.BytesIO(f.read(length)))
                try:
                    if opcode == Opcode.CHUNK:
                        self._scan_chunk(pos, Chunk.read(body))
                    elif opcode == Opcode.METADATA:
                        self._scan_metadata.append(Metadata.read(body))
                    elif opcode == Opcode.SCHEMA:
                        s = Schema.read(body)
                        self._schemas[s.id] = s
                    else:
                        c = Channel.read(body)
                        self._channels[c.id] = c
                except Exception as e:  # noqa: BLE001 - a damaged record ends what we can trust
                    self._scan_stop = f"a damaged record (opcode {opcode:#04x}) at byte {pos}: {e}"
                    break
            else:
                if opcode == Opcode.ATTACHMENT:
                    self._attachment_refs.append((pos, length))
                f.seek(length, io.SEEK_CUR)
            pos += 9 + length

    def _scan_chunk(self, offset: int, chunk: Chunk) -> None:
        ref = _ChunkRef(offset, chunk.message_start_time, chunk.message_end_time)
        for rec in breakup_chunk(chunk, validate_crc=True):
            if isinstance(rec, Schema):
                self._schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                self._channels[rec.id] = rec
            elif isinstance(rec, Message):
                topic = self._channels[rec.channel_id].topic
                if topic in _FRAME_TOPICS:
                    ref.topics.setdefault(rec.log_time, set()).add(topic)
        self._chunks.append(ref)

    def _scan_report(self) -> str:
        complete = self._complete_times_scanned()
        partial = sorted({t for c in self._chunks for t, tops in c.topics.items()
                          if tops != _FRAME_TOPICS})
        msg = (f"unfinished recording ({self._scan_reason}; was its writer killed?): read with the "
               f"stream reader, {len(complete)} complete frames")
        if complete:
            msg += f" (t = {complete[0] / 1e9:.6g} .. {complete[-1] / 1e9:.6g} s)"
        if self._scan_stop:
            msg += f"; skipped {self._scan_stop}"
        if partial:
            msg += (f"; skipped {len(partial)} incomplete frame(s) at t = "
                    + ", ".join(f"{t / 1e9:.6g}" for t in partial[:5]) + " s")
        return msg

    def _complete_times_scanned(self) -> list[int]:
        return sorted({t for c in self._chunks for t, tops in c.topics.items()
                       if tops == _FRAME_TOPICS})

    # ------------------------------------------------------------------ messages
    def iter_messages(self, topics: Iterable[str] | str | None = None,
                      start_time: int | None = None, end_time: int | None = None,
                      ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """(schema, channel, message) in log-time order, as mcap's iter_messages: start_time
        inclusive, end_time exclusive, integer ns. Works on finished and unfinished files."""
        if isinstance(topics, str):
            topics = [topics]
        wanted = None if topics is None else set(topics)
        if self._mcap is not None:
            bounds = ({"starting_at": start_time, "ending_before": end_time} if _NEW_BOUNDS
                      else {"start_time": start_time, "end_time": end_time})
            yield from self._mcap.iter_messages(wanted, log_time_order=True, **bounds)
            return
        for ref in self._chunks:
            if start_time is not None and ref.end < start_time:
                continue
            if end_time is not None and ref.start >= end_time:
                continue
            self._file.seek(ref.offset + 9)
            chunk = Chunk.read(ReadDataStream(self._file))
            out = []
            for rec in breakup_chunk(chunk):
                if not isinstance(rec, Message):
                    continue
                channel = self._channels[rec.channel_id]
                if wanted is not None and channel.topic not in wanted:
                    continue
                if start_time is not None and rec.log_time < start_time:
                    continue
                if end_time is not None and rec.log_time >= end_time:
                    continue
                out.append((self._schemas.get(channel.schema_id), channel, rec))
            out.sort(key=lambda m: m[2].log_time)  # stable: file order within a time
            yield from out

    def decode(self, schema: Schema | None, channel: Channel, message: Message) -> Any:
        """A message's content: a protobuf object, or a dict for JSON channels."""
        if channel.message_encoding == MessageEncoding.JSON:
            return json.loads(message.data)
        dec = self._decoders.get(channel.id)
        if dec is None:
            dec = self._factory.decoder_for(channel.message_encoding, schema)
            if dec is None:
                raise RecordingError(self.path, f"cannot decode topic {channel.topic} "
                                     f"({channel.message_encoding})")
            self._decoders[channel.id] = dec
        return dec(message.data)

    # ------------------------------------------------------------------ frames
    @property
    def frame_times(self) -> list[float]:
        """Log time of every complete frame in s, to the ns (the /stats messages, which come last
        in a frame; Frame.time has the exact float)."""
        return [ns / 1e9 for ns in self._frame_ns()]

    @property
    def frame_count(self) -> int:
        return len(self._frame_ns())

    def _frame_ns(self) -> list[int]:
        if getattr(self, "_frame_ns_cache", None) is None:
            if self._mcap is None:
                self._frame_ns_cache = self._complete_times_scanned()
            else:
                self._frame_ns_cache = self._indexed_stats_times()
        return self._frame_ns_cache

    def _indexed_stats_times(self) -> list[int]:
        """The /stats log times from the chunks' message indexes (no chunk is decompressed)."""
        s = self.summary
        ids = [c.id for c in s.channels.values() if c.topic == T.STATS]
        out: set[int] = set()
        for ci in s.chunk_indexes:
            for cid in ids:
                off = ci.message_index_offsets.get(cid)
                if off is None:
                    continue
                self._file.seek(off)
                opcode, _ = struct.unpack("<BQ", self._file.read(9))
                if opcode != Opcode.MESSAGE_INDEX:
                    raise RecordingError(self.path, f"bad message index at byte {off}")
                out.update(t for t, _ in MessageIndex.read(ReadDataStream(self._file)).records)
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
        return next(self._frames_ns(t, t + 1))

    def _frames_ns(self, start_ns: int | None, end_ns: int | None) -> Iterator[Frame]:
        group: dict[str, Any] = {}
        t_group = None
        for schema, channel, msg in self.iter_messages(T.PER_FRAME_TOPICS, start_ns, end_ns):
            if msg.log_time != t_group:
                if group:
                    frame = self._assemble(t_group, group)
                    if frame is not None:
                        yield frame
                group, t_group = {}, msg.log_time
            group[channel.topic] = self.decode(schema, channel, msg)
        if group:
            frame = self._assemble(t_group, group)
            if frame is not None:
                yield frame

    def _assemble(self, ns: int, m: dict[str, Any]) -> Frame | None:
        missing = _FRAME_TOPICS - m.keys()
        if missing:
            self._warn(f"frame at t = {ns / 1e9:.6g} s is incomplete (no "
                       f"{', '.join(sorted(missing))}): skipped")
            return None
        fl = packed_points(m[T.FLUID])
        fluid = FluidState(x=_col(fl, "x", "y", "z"), v=_col(fl, "vx", "vy", "vz"),
                           rho=_col(fl, "rho"), p=_col(fl, "p"), ids=_col(fl, "id", dtype=np.int64))
        if fluid.ids.size > 1 and np.any(np.diff(fluid.ids) < 0):
            order = np.argsort(fluid.ids, kind="stable")
            fluid = FluidState(fluid.x[order], fluid.v[order], fluid.rho[order], fluid.p[order],
                               fluid.ids[order])
        c = packed_points(m[T.CONTACTS])
        contacts = ContactLog(
            t=_col(c, "t"), point=_col(c, "x", "y", "z"), normal=_col(c, "nx", "ny", "nz"),
            impulse=_col(c, "jx", "jy", "jz"), surface=_col(c, "surface", dtype=np.int32),
            face=_col(c, "face", dtype=np.int32), count=_col(c, "count", dtype=np.int32))
        r = packed_points(m[T.RIGID_CONTACTS])
        rigid = RigidContactLog(
            t=_col(r, "t"), body_a=_col(r, "body_a", dtype=np.int32),
            body_b=_col(r, "body_b", dtype=np.int32), point=_col(r, "x", "y", "z"),
            normal=_col(r, "nx", "ny", "nz"), impulse=_col(r, "jx", "jy", "jz"))
        stats = m[T.STATS]
        return Frame(
            index=int(stats["frame"]), time=float(stats["t"]), fluid=fluid, contacts=contacts,
            rigid_contacts=rigid, colour=_colour(m[T.COLOUR_FIELD]),
            bodies=_bodies(m[T.BODIES], m[T.BODY_VELOCITIES]),
            stats=FrameStats(t=float(stats["t"]), steps=int(stats["steps"]), dt=float(stats["dt"]),
                             particles=int(stats["particles"]), lost=int(stats["lost"]),
                             kinetic_energy=float(stats["kinetic_energy"]),
                             max_speed=float(stats["max_speed"]),
                             wall_time=float(stats["wall_time"])))

    # ------------------------------------------------------------------ meshes
    def attachments(self) -> Iterator[Attachment]:
        if self._mcap is not None:
            yield from self._mcap.iter_attachments()
            return
        for pos, _ in self._attachment_refs:
            self._file.seek(pos + 9)
            yield Attachment.read(ReadDataStream(self._file))

    def meshes(self) -> dict:
        """Surface name -> trimesh.Trimesh, from the PLY attachments (as Simulation.surface_meshes())."""
        import trimesh

        out = {}
        for a in self.attachments():
            if a.name.startswith(T.MESH_PREFIX) and a.name.endswith(T.MESH_SUFFIX):
                name = a.name[len(T.MESH_PREFIX):-len(T.MESH_SUFFIX)]
                out[name] = trimesh.load(io.BytesIO(a.data), file_type="ply", process=False,
                                         force="mesh")
        return out

    # ------------------------------------------------------------------ closing
    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "RunReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _colour(grid) -> ColourField | None:
    if not grid.data:
        return None
    nx, ny = grid.column_count, grid.row_count
    if grid.cell_stride != 4 or grid.row_stride != 4 * nx or grid.slice_stride != 4 * nx * ny:
        raise ValueError("colour field: expected tightly packed float32 voxels")
    nz = len(grid.data) // grid.slice_stride
    values = np.frombuffer(grid.data, dtype="<f4").reshape(nz, ny, nx).transpose(2, 1, 0)
    p = grid.pose.position
    return ColourField(origin=np.array([p.x, p.y, p.z]), spacing=float(grid.cell_size.x),
                       values=np.ascontiguousarray(values, dtype=np.float32))


def _bodies(transforms, velocities: dict) -> BodyStates:
    names = tuple(tf.child_frame_id.removeprefix(T.BODY_FRAME_PREFIX)
                  for tf in transforms.transforms)
    pos = np.array([[tf.translation.x, tf.translation.y, tf.translation.z]
                    for tf in transforms.transforms], dtype=float).reshape(-1, 3)
    quat = np.array([[tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w]
                     for tf in transforms.transforms], dtype=float).reshape(-1, 4)
    row = {n: i for i, n in enumerate(velocities["names"])}
    v = np.array(velocities["velocity"], dtype=float).reshape(-1, 3)
    w = np.array(velocities["angular_velocity"], dtype=float).reshape(-1, 3)
    idx = [row[n] for n in names]
    return BodyStates(names, pos, quat, v[idx].reshape(-1, 3), w[idx].reshape(-1, 3))
