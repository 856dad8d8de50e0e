"""McapFile: an MCAP file read as untrusted input, record by record: its summary and indexes for a
finished file, or, without a usable summary (its writer was killed), a scan of it as far as it
is whole; every record's size checked against a limit before it is read, every chunk's CRC when
it is read, and the messages in log-time order (iter_messages). tsim's recordings end a chunk
per frame, so the scan also notes which frames are whole. RunReader (record/reader.py) decodes
a tsim recording on top of it.
"""

import bisect
import io
import os
import struct
import unicodedata
import warnings
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import _read_summary_from_stream_reader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader

from tsim.record import topics as T
from tsim.record.packing import (
    to_seconds,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"


_FRAME_TOPICS = frozenset(T.PER_FRAME_TOPICS)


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


@dataclass
class _ChunkRef:
    """Where a chunk is, and which per-frame topics it holds at each log time (stream scan)."""

    offset: int  # of the chunk record's opcode
    start: int
    end: int
    topics: dict[int, set[str]] = field(default_factory=dict)
    channel_ids: set[int] = field(default_factory=set)  # the channels with messages in it
    index_offsets: dict[int, int] = field(default_factory=dict)  # channel id -> message index (indexed)


class _Corrupt(Exception):
    """A chunk that cannot be trusted (CRC, compression, framing): skipped, or fatal with strict."""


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


def _index_of(times: list[int], ns: int) -> int | None:

    i = bisect.bisect_left(times, ns)
    return i if i < len(times) and times[i] == ns else None


class McapFile:
    """An MCAP file open for reading (a context manager): see the module docstring. A subclass
    reads the file's records in _open, after _open_container; RecordingError for a missing file,
    one that is not MCAP, or a record over `max_record_size` (default default_max_record_size())."""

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

    def _open(self) -> None:
        """Read the container; a subclass reads its records after _open_container."""
        self._open_container()
        self._report_scan()

    def _open_container(self) -> None:
        """The magic, then the summary and its indexes, or without a usable one the scan: the
        chunks, channels, schemas, attachments and metadata records (in self._records, by name)."""
        f = self._file
        size = f.seek(0, io.SEEK_END)
        f.seek(0)
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            what = "empty file" if size == 0 else "does not start with the MCAP magic bytes"
            raise RecordingError(self.path, f"not an MCAP file ({what})")
        self._size = size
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

    def _report_scan(self) -> None:
        """An unfinished file's scan reported: a RecordingWarning at the caller of the reader
        (RecordingError for its first corrupt chunk when strict); nothing for a finished file."""
        if not self._indexed:
            if self.strict and self._scan_corrupt:
                raise RecordingError(self.path, self._scan_corrupt[0])
            self._warn(self._scan_report(), stacklevel=5)  # at the caller of RunReader()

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

    def _warn(self, msg: str, stacklevel: int = 3) -> None:
        self.warnings.append(msg)
        warnings.warn(f"{self.path}: {msg}", RecordingWarning, stacklevel=stacklevel)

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
            self._warn(msg, stacklevel=6)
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

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "McapFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
