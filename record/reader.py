"""RunReader: a tsim MCAP recording read back as sim.state.Frame objects (never runs the solver).

An intact file is read through its summary: the chunk index takes `frames(start=...)` straight
to the chunk of that frame. A file without a usable summary (its writer was killed) is scanned
once record by record: every complete frame is kept, what could not be read is reported as a
RecordingWarning (and in `.warnings`).
"""

import bisect
import io
import json
import math
import os
import struct
import unicodedata
import warnings
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.VoxelGrid_pb2 import VoxelGrid
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import _read_summary_from_stream_reader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Message,
    MessageIndex,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding

from tsim.record import topics as T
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
    SurfaceKind,
    WavemakerStates,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"
_FRAME_TOPICS = frozenset(T.PER_FRAME_TOPICS)
_SAMPLE_TOPICS = frozenset(T.SAMPLE_TOPICS)
_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, summary_crc
_GIB = 1 << 30


def default_max_record_size() -> int:
    """The largest record (declared, compressed or uncompressed) read by default: an eighth of
    the machine's memory, between 64 MiB and 1 GiB. tsim's own largest record is one frame's
    chunk: 40 bytes a particle (FLUID_FIELDS) plus the colour field, some 50 MB at a million
    particles."""
    try:
        ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        ram = 8 * _GIB
    return int(max(64 << 20, min(_GIB, ram // 8)))


def parse_size(text: str) -> int:
    """'512M', '2G', '1000000', '64k' as bytes (binary units); ValueError otherwise."""
    t = str(text).strip().upper().removesuffix("B").removesuffix("I")
    mult = 1
    for suffix, m in (("K", 1 << 10), ("M", 1 << 20), ("G", 1 << 30), ("T", 1 << 40)):
        if t.endswith(suffix):
            t, mult = t[:-1], m
            break
    n = int(float(t) * mult)
    if n < 1:
        raise ValueError(text)
    return n


def printable(text: object) -> str:
    """`text` with control and other non-printing characters escaped (\\x1b, \\u200e): names
    read from a recording are printed through this, so a file cannot drive the terminal."""
    out = []
    for ch in str(text):
        if unicodedata.category(ch) in ("Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"):
            o = ord(ch)
            out.append(f"\\x{o:02x}" if o < 0x100 else f"\\u{o:04x}" if o < 0x10000 else f"\\U{o:08x}")
        else:
            out.append(ch)
    return "".join(out)


class RecordingError(Exception):
    """A file that cannot be read as a tsim recording: `path` and `what` is wrong with it."""

    def __init__(self, path: str | Path, what: str) -> None:
        self.path = Path(path)
        self.what = what
        super().__init__(f"{path}: {what}")


class RecordingWarning(UserWarning):
    """Part of a recording could not be read (a truncated file): what was skipped."""


@dataclass(frozen=True)
class RecordedSurface:
    """A named surface of the recorded run, as the metadata's surface table gives it (the solver's
    sim.world.Surface, read back without importing the solver)."""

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
    channel_ids: set[int] = field(default_factory=set)  # the channels with messages in it
    index_offsets: dict[int, int] = field(default_factory=dict)  # channel id -> message index (indexed)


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


class _Corrupt(Exception):
    """A chunk that cannot be trusted (CRC, compression, framing): skipped, or fatal with strict."""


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
MAX_SURFACES = 1 << 16  # surface ids index arrays: a forged id of 10^12 must not allocate them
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


def _decompress(chunk: Chunk) -> bytes:
    """The chunk's records, decompressed without ever producing more than the declared size."""
    size = chunk.uncompressed_size
    if chunk.compression == "zstd":
        import zstandard

        try:
            reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data))
            parts, n = [], 0
            while n <= size:
                piece = reader.read(min(size + 1 - n, 1 << 24))
                if not piece:
                    break
                parts.append(piece)
                n += len(piece)
            data = b"".join(parts)
        except zstandard.ZstdError as e:
            raise _Corrupt(f"its zstd data cannot be decompressed ({e})") from None
    elif chunk.compression == "lz4":
        import lz4.frame

        try:
            data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
        except RuntimeError as e:
            raise _Corrupt(f"its lz4 data cannot be decompressed ({e})") from None
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise _Corrupt(f"unknown compression {printable(chunk.compression)!r}")
    if len(data) != size:
        more = "more" if len(data) > size else "less"
        raise _Corrupt(f"decompresses to {more} than its declared {size} bytes")
    return data


def _chunk_contents(data: bytes) -> list:
    """Schema, Channel and Message records of a chunk's uncompressed data; _Corrupt when a record
    runs past the data (every read stays inside `data`)."""
    out: list = []
    pos, n = 0, len(data)
    view = memoryview(data)
    while pos < n:
        if n - pos < 9:
            raise _Corrupt(f"{n - pos} stray bytes at the end of its data")
        opcode, length = struct.unpack_from("<BQ", data, pos)
        pos += 9
        if length > n - pos:
            raise _Corrupt(f"a record (opcode {opcode:#04x}) claims {length} bytes, {n - pos} are left")
        body = ReadDataStream(io.BytesIO(view[pos : pos + length]))
        try:
            if opcode == Opcode.MESSAGE:
                if length < 22:
                    raise ValueError(f"a message record of {length} bytes")
                out.append(Message.read(body, length))
            elif opcode == Opcode.CHANNEL:
                out.append(Channel.read(body))
            elif opcode == Opcode.SCHEMA:
                out.append(Schema.read(body))
        except (ValueError, struct.error, UnicodeDecodeError) as e:
            raise _Corrupt(f"a damaged record (opcode {opcode:#04x}) in it: {e}") from None
        pos += length
    return out


class RunReader:
    """Reads a recording written by record.mcap_writer.RunWriter.

        with RunReader("runs/dambreak.mcap") as run:
            run.metadata         # == Simulation.metadata() of the recorded run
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

    def __init__(self, path: str | Path, *, max_record_size: int | None = None, strict: bool = False) -> None:
        self.path = Path(path)
        self.warnings: list[str] = []
        self.max_record_size = int(max_record_size or default_max_record_size())
        self.strict = bool(strict)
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
        self._checked_channels: set[int] = set()
        self._indexed = False
        self.summary = None
        self._chunks: list[_ChunkRef] = []
        self._channels: dict[int, Channel] = {}
        self._schemas: dict[int, Schema] = {}
        self._attachment_refs: list[tuple[int, int]] = []
        self._reported: set[int] = set()  # offsets of the corrupt chunks already reported
        self._checked: set[int] = set()  # offsets of the chunks whose CRC passed (check_chunks)
        records: list[Metadata] = []
        try:
            summary = self._read_summary()
        except _Corrupt as e:
            self._scan(reason=str(e))
            records = self._scan_metadata
        else:
            self.summary, self._indexed = summary, True
            self._channels, self._schemas = dict(summary.channels), dict(summary.schemas)
            order = sorted(summary.chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset))
            for ci in order:
                ref = _ChunkRef(ci.chunk_start_offset, ci.message_start_time, ci.message_end_time)
                ref.channel_ids = set(ci.message_index_offsets)
                ref.index_offsets = dict(ci.message_index_offsets)
                self._chunks.append(ref)
            self._attachment_refs = [(a.offset, a.length) for a in summary.attachment_indexes]
            for mi in summary.metadata_indexes:
                body = self._record(mi.offset, Opcode.METADATA, f"metadata record {printable(mi.name)!r}")
                records.append(self._parse(Metadata.read, body, f"metadata record {printable(mi.name)!r}"))
        self._records = {m.name: dict(m.metadata) for m in records}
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
            self.metadata = self._decode_metadata()
            self.surfaces = self._decode_surfaces()
        except (KeyError, ValueError, TypeError, AttributeError) as e:
            raise RecordingError(self.path, f"bad tsim metadata: {printable(e)}") from None
        self._surface_ids = np.array(sorted(s.id for s in self.surfaces), dtype=np.int64)
        # how the run ended (status, message, frames); None when the writer never finished
        self.result = dict(self._records[T.META_RESULT]) if T.META_RESULT in self._records else None
        if not self._indexed:
            if self.strict and self._scan_corrupt:
                raise RecordingError(self.path, self._scan_corrupt[0])
            self._warn(self._scan_report(), stacklevel=4)  # at the caller of RunReader()

    def _read_summary(self):
        """The summary section, through the footer; _Corrupt when there is none usable (a killed
        writer, a damaged end): the file is then scanned. RecordingError when it is over the limit."""
        f, size = self._file, self._size
        footer_pos = size - len(MCAP_MAGIC) - _FOOTER_SIZE
        if footer_pos < len(MCAP_MAGIC):
            raise _Corrupt("too short for a footer")
        f.seek(size - len(MCAP_MAGIC))
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise _Corrupt("no closing magic")
        f.seek(footer_pos)
        footer = f.read(_FOOTER_SIZE)
        opcode, length, summary_start, _, summary_crc = struct.unpack("<BQQQI", footer)
        if opcode != Opcode.FOOTER or length != _FOOTER_SIZE - 9:
            raise _Corrupt("no footer record before the closing magic")
        if summary_start == 0:
            raise _Corrupt("no summary section")
        if not len(MCAP_MAGIC) <= summary_start <= footer_pos:
            raise _Corrupt(f"the footer's summary start {summary_start} is outside the file")
        self._check_size(footer_pos - summary_start, "the summary section", summary_start)
        f.seek(summary_start)
        body = f.read(footer_pos - summary_start)
        if summary_crc and zlib.crc32(body + footer[:-4]) != summary_crc:
            raise _Corrupt("the summary section fails its CRC")
        try:
            summary = _read_summary_from_stream_reader(
                StreamReader(
                    io.BytesIO(body + footer),
                    skip_magic=True,
                    emit_chunks=True,
                    record_size_limit=self.max_record_size,
                )
            )
        except Exception as e:  # noqa: BLE001 - an unreadable summary: scan the file instead
            raise _Corrupt(f"unreadable summary section ({type(e).__name__}: {e})") from None
        if summary is None:
            raise _Corrupt("no summary section")
        for ci in summary.chunk_indexes:
            if ci.chunk_length > self.max_record_size:
                self._check_size(
                    ci.chunk_length,
                    f"the chunk of t = {to_seconds(ci.message_start_time):.6g} s",
                    ci.chunk_start_offset,
                )
            self._check_size(
                ci.uncompressed_size,
                f"the chunk of t = {to_seconds(ci.message_start_time):.6g} s (uncompressed)",
                ci.chunk_start_offset,
            )
        return summary

    def _check_size(self, n: int, what: str, pos: int) -> None:
        if n > self.max_record_size:
            raise RecordingError(
                self.path,
                f"{what} at byte {pos} is {n} bytes, more than the "
                f"record size limit of {self.max_record_size} bytes (--max-record-size; "
                "a damaged or forged file?)",
            )

    def _record(self, pos: int, opcode: int, what: str) -> bytes:
        """The body of the record at `pos`, once its opcode, its length against the file's size
        and against max_record_size are checked (RecordingError)."""
        try:
            return self._record_or_corrupt(pos, opcode, what)
        except _Corrupt as e:
            raise RecordingError(self.path, str(e)) from None

    def _record_or_corrupt(self, pos: int, opcode: int, what: str) -> bytes:
        if not len(MCAP_MAGIC) <= pos <= self._size - 9:
            raise _Corrupt(f"{what}: byte {pos} is outside the file")
        self._file.seek(pos)
        op, length = struct.unpack("<BQ", self._file.read(9))
        if op != opcode:
            raise _Corrupt(
                f"{what} at byte {pos}: expected a record of opcode {opcode:#04x}, found {op:#04x}"
            )
        self._check_size(length, what, pos)
        if pos + 9 + length > self._size:
            raise _Corrupt(f"{what} at byte {pos}: its {length} bytes run past the end of the file")
        return self._file.read(length)

    def _parse(self, read, body: bytes, what: str):
        try:
            return read(ReadDataStream(io.BytesIO(body)))
        except (ValueError, struct.error, UnicodeDecodeError) as e:
            raise RecordingError(self.path, f"{what}: damaged ({e})") from None

    @property
    def indexed(self) -> bool:
        """True when the file was read through its summary and index (a finished file)."""
        return self._indexed

    @property
    def corrupt_chunks(self) -> int:
        """How many corrupt chunks (frames left out) were met so far."""
        return len(self._reported) + len(getattr(self, "_scan_corrupt", []))

    def content_digest(self) -> str:
        """SHA-256 (hex) that changes with any byte a reader of this file would use: for a
        finished file, its size, the summary section, every metadata and attachment record, and
        every chunk's header (times, uncompressed size and CRC, compression, compressed size),
        with the chunk's whole body where it has no CRC. Chunk CRCs are checked on every read,
        so a chunk whose content changed either fails its check or changed its header. An
        unfinished file (no summary) is hashed whole. Cheap: no chunk is decompressed."""
        import hashlib

        h = hashlib.sha256(b"tsim-recording-digest-1\0")
        h.update(struct.pack("<Q", self._size))
        f = self._file
        if not self._indexed:
            f.seek(0)
            while piece := f.read(1 << 24):
                h.update(piece)
            return h.hexdigest()
        f.seek(self._size - len(MCAP_MAGIC) - _FOOTER_SIZE)
        summary_start = struct.unpack("<BQQQI", f.read(_FOOTER_SIZE))[2]
        f.seek(summary_start)
        h.update(f.read(self._size - summary_start))
        for pos, _ in self._attachment_refs:
            h.update(self._record(pos, Opcode.ATTACHMENT, "an attachment"))
        for mi in self.summary.metadata_indexes:
            h.update(self._record(mi.offset, Opcode.METADATA, "a metadata record"))
        for ref in self._chunks:
            f.seek(ref.offset)
            head = f.read(9 + 28)
            h.update(head)
            if len(head) == 37 and struct.unpack_from("<I", head, 9 + 24)[0] == 0:
                try:
                    h.update(self._record_or_corrupt(ref.offset, Opcode.CHUNK, "a chunk"))
                except _Corrupt as e:
                    h.update(str(e).encode())
            else:  # compression name and compressed size
                f.seek(ref.offset + 9 + 24 + 4)
                n = struct.unpack("<I", f.read(4))[0]
                h.update(f.read(min(n, 64) + 8))
        return h.hexdigest()

    @property
    def run_name(self) -> str:
        """The recorded run's name as the file gives it (untrusted: see analyze.pipeline.safe_name)."""
        return self.metadata["scene"]["run"]["name"]

    def _warn(self, msg: str, stacklevel: int = 3) -> None:
        self.warnings.append(msg)
        warnings.warn(f"{self.path}: {msg}", RecordingWarning, stacklevel=stacklevel)

    def _decode_metadata(self) -> dict:
        r = self._records
        out: dict[str, Any] = {
            "scene": {k: json.loads(v) for k, v in r[T.META_SCENE].items()},
            "derived": {k: json.loads(v) for k, v in r[T.META_DERIVED].items()},
            "surfaces": [
                {"id": int(k), **json.loads(v)}
                for k, v in sorted(r[T.META_SURFACES].items(), key=lambda kv: int(kv[0]))
            ],
        }
        out.update({k: json.loads(v) for k, v in r[T.META_RUN].items()})
        if T.META_SOURCE in r:
            out["source"] = {k: str(v) for k, v in r[T.META_SOURCE].items()}
        resumes = json.loads(r.get(T.META_RESUMES, {}).get("resumes", "[]"))
        if not isinstance(resumes, list) or not all(isinstance(x, dict) for x in resumes):
            raise ValueError(f"resumes: {printable(resumes)} is not a list of records")
        out["resumes"] = resumes  # the resumed runs this recording continues, oldest first
        name = out["scene"]["run"]["name"]
        if not isinstance(name, str):
            raise ValueError(f"scene.run.name: {name!r} is not a string")
        fi = out["time"]["frame_interval"]
        if isinstance(fi, bool) or not isinstance(fi, (int, float)) or not 0 < fi < float("inf"):
            raise ValueError(f"time.frame_interval: {fi!r} is not a positive number of seconds")
        return out

    def _decode_surfaces(self) -> tuple[RecordedSurface, ...]:
        out = []
        kinds = ", ".join(k.name.lower() for k in SurfaceKind)
        for s in self.metadata["surfaces"]:
            sid, name, kind = s["id"], s["name"], s["kind"]
            if not 0 <= sid < MAX_SURFACES:
                raise ValueError(f"surface id {sid}: expected 0 .. {MAX_SURFACES - 1}")
            if not isinstance(name, str) or not isinstance(kind, str):
                raise ValueError(f"surface {sid}: name and kind must be strings")
            try:
                k = SurfaceKind[kind.upper()]
            except KeyError:
                raise ValueError(
                    f"surface {sid} ({name!r}): unknown kind {kind!r} (expected one of {kinds})"
                ) from None
            out.append(RecordedSurface(sid, name, k))
        return tuple(out)

    def _scan(self, reason: str) -> None:
        """No usable summary: read the file record by record, as far as it is whole."""
        f = self._file
        self._scan_reason = reason
        self._scan_metadata: list[Metadata] = []
        self._scan_corrupt: list[str] = []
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
                self._scan_stop = (
                    f"an incomplete record (opcode {opcode:#04x}) at byte {pos}: "
                    f"{self._size - pos - 9} of its {length} bytes"
                )
                break
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                break  # the data section is whole; only the summary after it was unusable
            if opcode in (Opcode.CHUNK, Opcode.METADATA, Opcode.SCHEMA, Opcode.CHANNEL):
                self._check_size(length, f"a record (opcode {opcode:#04x})", pos)
                data = f.read(length)
                body = ReadDataStream(io.BytesIO(data))
                try:
                    if opcode == Opcode.CHUNK:
                        self._scan_chunk(pos, data)
                    elif opcode == Opcode.METADATA:
                        self._scan_metadata.append(Metadata.read(body))
                    elif opcode == Opcode.SCHEMA:
                        s = Schema.read(body)
                        self._schemas[s.id] = s
                    else:
                        c = Channel.read(body)
                        self._channels[c.id] = c
                except (ValueError, struct.error, UnicodeDecodeError) as e:
                    # a damaged record ends what we can trust
                    self._scan_stop = f"a damaged record (opcode {opcode:#04x}) at byte {pos}: {e}"
                    break
                f.seek(pos + 9 + length)
            else:
                if opcode == Opcode.ATTACHMENT:
                    self._attachment_refs.append((pos, length))
                f.seek(length, io.SEEK_CUR)
            pos += 9 + length

    def _scan_chunk(self, offset: int, body: bytes) -> None:
        ref = _ChunkRef(offset, 0, 0)
        try:
            chunk, records = self._chunk_body(body, offset)
        except _Corrupt as e:
            # a frame's chunk ends at the frame's time (its samples come before)
            start = struct.unpack_from("<Q", body, 8)[0] if len(body) >= 16 else None
            when = f"the frame at t = {to_seconds(start):.6g} s" if start is not None else "a frame"
            msg = f"{when} (all its topics) is left out: its chunk at byte {offset} is corrupt: {e}"
            self._scan_corrupt.append(msg)
            self._warn(msg, stacklevel=5)
            return
        ref.start, ref.end = chunk.message_start_time, chunk.message_end_time
        for rec in records:
            if isinstance(rec, Schema):
                self._schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                self._channels[rec.id] = rec
            elif isinstance(rec, Message):
                ref.channel_ids.add(rec.channel_id)
                channel = self._channels.get(rec.channel_id)
                if channel is not None and channel.topic in _FRAME_TOPICS:
                    ref.topics.setdefault(rec.log_time, set()).add(channel.topic)
        self._chunks.append(ref)

    def _chunk_body(self, body: bytes, offset: int) -> tuple[Chunk, list]:
        """A chunk record's header and records: sizes checked against the limit (RecordingError),
        CRC and framing checked (_Corrupt)."""
        try:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
        except (ValueError, struct.error, UnicodeDecodeError) as e:
            raise _Corrupt(f"unreadable chunk header ({e})") from None
        if len(body) < 8 + 8 + 8 + 4 + 4 + 8 or chunk.data is None:
            raise _Corrupt("a truncated chunk header")
        declared = struct.unpack_from("<Q", body, 32 + len(chunk.compression.encode()))[0]
        if declared != len(chunk.data):
            raise _Corrupt(f"its data claims {declared} bytes, the record holds {len(chunk.data)}")
        self._check_size(
            chunk.uncompressed_size,
            f"the chunk of t = {to_seconds(chunk.message_start_time):.6g} s (uncompressed)",
            offset,
        )
        data = _decompress(chunk)
        if chunk.uncompressed_crc != 0:
            crc = zlib.crc32(data)
            if crc != chunk.uncompressed_crc:
                raise _Corrupt(
                    f"CRC mismatch (recorded {chunk.uncompressed_crc:#010x}, the data's {crc:#010x})"
                )
        return chunk, _chunk_contents(data)

    def _scan_report(self) -> str:
        complete = self._complete_times_scanned()
        partial = sorted({t for c in self._chunks for t, tops in c.topics.items() if tops != _FRAME_TOPICS})
        msg = (
            f"unfinished recording ({self._scan_reason}; was its writer killed?): read with the "
            f"stream reader, {len(complete)} complete frames"
        )
        if complete:
            msg += f" (t = {to_seconds(complete[0]):.6g} .. {to_seconds(complete[-1]):.6g} s)"
        if self._scan_stop:
            msg += f"; skipped {self._scan_stop}"
        if partial:
            msg += (
                f"; skipped {len(partial)} incomplete frame(s) at t = "
                + ", ".join(f"{to_seconds(t):.6g}" for t in partial[:5])
                + " s"
            )
        if self._scan_corrupt:
            msg += f"; left out {len(self._scan_corrupt)} corrupt chunk(s)"
        return msg

    def _complete_times_scanned(self) -> list[int]:
        return sorted({t for c in self._chunks for t, tops in c.topics.items() if _FRAME_TOPICS <= tops})

    # ------------------------------------------------------------------ messages
    def _frame_label(self, ns: int) -> str:
        times = self._frame_ns_cache if getattr(self, "_frame_ns_cache", None) is not None else []
        i = _index_of(times, ns)
        return (
            f"frame {i} (t = {to_seconds(ns):.6g} s)"
            if i is not None
            else f"the frame at t = {to_seconds(ns):.6g} s"
        )

    def _corrupt(self, ref: _ChunkRef, reason: str) -> None:
        topics = sorted({self._channels[c].topic for c in ref.channel_ids if c in self._channels})
        if self._indexed and not _FRAME_TOPICS & set(topics):  # no frame's: /scene, say
            msg = (
                f"the chunk at byte {ref.offset} (topics {', '.join(topics) or 'unknown'}; no frame "
                f"is in it) is corrupt: {reason}; those topics cannot be read (a viewer of the file, "
                "Foxglove, gets none of them)"
            )
        else:
            msg = (
                f"{self._frame_label(ref.end)} is left out: its chunk at byte {ref.offset} "
                f"(topics {', '.join(topics) or 'unknown'}) is corrupt: {reason}"
            )
        if self.strict:
            raise RecordingError(self.path, msg + " (stopped: --strict)")
        if ref.offset not in self._reported:
            self._reported.add(ref.offset)
            self._warn(msg, stacklevel=4)

    def _read_chunk(self, ref: _ChunkRef) -> list | None:
        try:
            body = self._record_or_corrupt(
                ref.offset, Opcode.CHUNK, f"the chunk of {self._frame_label(ref.end)}"
            )
            records = self._chunk_body(body, ref.offset)[1]
        except _Corrupt as e:
            self._corrupt(ref, str(e))
            return None
        self._checked.add(ref.offset)
        return records

    def check_chunks(self) -> int:
        """Check every chunk not read so far (decompressed and its CRC compared, one at a time,
        its records dropped): a corrupt one is reported as a read reports it (a RecordingWarning
        naming its topics, in .warnings; RecordingError with strict), so a damaged chunk that the
        command had no need to read (the /scene topic's, say) is not passed over in silence. A
        chunk is checked once; the count of corrupt chunks met is returned. Costs one decompression
        of the chunks a command skipped."""
        if self._indexed:  # an unfinished file's chunks were all checked by the scan at open
            for ref in self._chunks:
                if ref.offset not in self._checked and ref.offset not in self._reported:
                    self._read_chunk(ref)
        return self.corrupt_chunks

    def iter_messages(
        self,
        topics: Iterable[str] | str | None = None,
        start_time: int | None = None,
        end_time: int | None = None,
    ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """(schema, channel, message) in log-time order, as mcap's iter_messages: start_time
        inclusive, end_time exclusive, integer ns. Works on finished and unfinished files; a
        corrupt chunk is left out with a RecordingWarning (RecordingError when strict)."""
        if isinstance(topics, str):
            topics = [topics]
        wanted = None if topics is None else set(topics)
        wanted_ids = None if wanted is None else {c.id for c in self._channels.values() if c.topic in wanted}
        for ref in self._chunks:
            if start_time is not None and ref.end < start_time:
                continue
            if end_time is not None and ref.start >= end_time:
                continue
            if wanted_ids is not None and self._indexed and not (ref.channel_ids & wanted_ids):
                continue
            records = self._read_chunk(ref)
            if records is None:
                continue
            out = []
            for rec in records:
                if isinstance(rec, Schema):
                    self._schemas.setdefault(rec.id, rec)
                elif isinstance(rec, Channel):
                    self._channels.setdefault(rec.id, rec)
                if not isinstance(rec, Message):
                    continue
                channel = self._channels.get(rec.channel_id)
                if channel is None:
                    raise RecordingError(
                        self.path,
                        f"{self._frame_label(rec.log_time)}: a message on "
                        f"channel {rec.channel_id}, which the file never declares",
                    )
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
        return tuple(g["name"] for g in self._gauge_meta())

    def _gauge_meta(self) -> list[dict]:
        gauges = self.metadata.get("gauges") or []
        if not isinstance(gauges, list) or not all(
            isinstance(g, dict) and isinstance(g.get("name"), str) and g.get("kind") in tuple(GaugeKind)
            for g in gauges
        ):
            raise RecordingError(self.path, "metadata 'gauges': expected a list of {name, kind, ...}")
        return gauges

    def _gauge_log(self, samples: list[tuple[str, int, Any]]) -> GaugeLog:
        """The /gauges/level and /gauges/point messages of a frame as its GaugeLog."""
        index = {(g["name"], g["kind"]): i for i, g in enumerate(self._gauge_meta())}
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
        wms = self.metadata.get("wavemakers") or []
        if not isinstance(wms, list) or not all(
            isinstance(w, dict) and isinstance(w.get("name"), str) for w in wms
        ):
            raise RecordingError(self.path, "metadata 'wavemakers': expected a list of {name, kind, ...}")
        return tuple(w["name"] for w in wms)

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
    def attachments(self) -> Iterator[Attachment]:
        """Every attachment, its size checked against the limit and its CRC checked."""
        for pos, _ in self._attachment_refs:
            body = self._record(pos, Opcode.ATTACHMENT, "an attachment")
            a = self._parse(Attachment.read, body, f"the attachment at byte {pos}")
            crc = struct.unpack_from("<I", body, len(body) - 4)[0] if len(body) >= 4 else 0
            if crc and zlib.crc32(body[:-4]) != crc:
                raise RecordingError(
                    self.path,
                    f"attachment {printable(a.name)!r} at byte {pos} fails its CRC: the file is corrupt",
                )
            yield a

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
    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "RunReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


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


def _index_of(times: list[int], ns: int) -> int | None:
    import bisect

    i = bisect.bisect_left(times, ns)
    return i if i < len(times) and times[i] == ns else None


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
