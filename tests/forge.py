"""A forger of hostile tsim recordings, for tests/test_hostile.py.

`load()` reads a recording written by tsim into plain records (schemas, channels, messages,
attachments, metadata); the test edits them and `save()` writes them back as MCAP by hand, one
chunk per log time as tsim does, so that every byte is under the test's control: compression, CRCs,
declared sizes, a missing summary (an unfinished file). Nothing here knows the point clouds'
fields: `edit_cloud()` decodes a message with the schema the file itself carries, so a new field
(a per-particle mass, say) is carried through unchanged.
"""

from __future__ import annotations

import bisect
import io
import json
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
)
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

MAGIC = b"\x89MCAP0\r\n"


@dataclass
class Zeros:
    """A message body of `n` zero bytes that is never held in memory (streamed to zstd)."""

    n: int


@dataclass
class Recording:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    def channel_id(self, topic: str) -> int:
        return next(c.id for c in self.channels.values() if c.topic == topic)

    def on(self, topic: str) -> list[Message]:
        """The messages of `topic`, in file order."""
        cid = self.channel_id(topic)
        return [m for m in self.messages if m.channel_id == cid]

    def frame_times(self) -> list[int]:
        return sorted({m.log_time for m in self.on("/stats")})


def load(path: str | Path) -> Recording:
    rec = Recording()
    with open(path, "rb") as f:
        for r in StreamReader(f, skip_magic=False).records:
            if isinstance(r, Schema):
                rec.schemas[r.id] = r
            elif isinstance(r, Channel):
                rec.channels[r.id] = r
            elif isinstance(r, Message):
                rec.messages.append(r)
            elif isinstance(r, Attachment):
                rec.attachments.append(r)
            elif isinstance(r, Metadata):
                rec.metadata[r.name] = dict(r.metadata)
    return rec


def edit_cloud(rec: Recording, msg: Message, fn: Callable[[Any], None]) -> None:
    """Decode `msg` with the file's own schema, let `fn` change the object, encode it back."""
    ch = rec.channels[msg.channel_id]
    obj = DecoderFactory().decoder_for(ch.message_encoding, rec.schemas[ch.schema_id])(msg.data)
    fn(obj)
    msg.data = obj.SerializeToString()


def edit_json(msg: Message, fn: Callable[[dict], None]) -> None:
    obj = json.loads(msg.data)
    fn(obj)
    msg.data = json.dumps(obj).encode()


def set_meta(rec: Recording, record: str, key: str, value: Any) -> None:
    """One key of a metadata record (JSON-encoded, as tsim writes them)."""
    rec.metadata[record][key] = json.dumps(value)


def _bytes(record) -> bytes:
    b = RecordBuilder()
    record.write(b)
    return b.end()


def _message_bytes(m: Message) -> list[bytes | Zeros]:
    n = m.data.n if isinstance(m.data, Zeros) else len(m.data)
    head = struct.pack(
        "<BQHIQQ", Opcode.MESSAGE, 22 + n, m.channel_id, m.sequence, m.log_time, m.publish_time
    )
    return [head, m.data]


def _compress(parts: list[bytes | Zeros], compression: str) -> tuple[bytes, int, int]:
    """(compressed data, uncompressed size, CRC32 of the uncompressed data)."""
    crc, size = 0, 0
    zeros = bytes(1 << 24)
    comp = zstandard.ZstdCompressor(level=3).compressobj() if compression == "zstd" else None
    out = io.BytesIO()
    for p in parts:
        pieces = (
            [p]
            if isinstance(p, bytes)
            else [zeros[: min(len(zeros), p.n - i)] for i in range(0, p.n, len(zeros))]
        )
        for piece in pieces:
            crc = zlib.crc32(piece, crc)
            size += len(piece)
            out.write(comp.compress(piece) if comp else piece)
    if comp:
        out.write(comp.flush())
    return out.getvalue(), size, crc


ChunkHook = Callable[[int, dict], None]


def save(
    rec: Recording,
    path: str | Path,
    *,
    compression: str = "zstd",
    finished: bool = True,
    chunk_hook: ChunkHook | None = None,
) -> Path:
    """Write `rec` as MCAP: one chunk per frame (the messages up to a /stats log time and after
    the previous one: a frame's samples and its per-frame topics, as RunWriter writes them; one
    chunk per log time for messages after the last /stats), each followed by its message indexes.

    `chunk_hook(i, fields)` may change chunk i's fields before it is written: start, end,
    uncompressed_size, crc, compression, data (compressed) and `length` (the record length,
    None: the true one). finished=False leaves out the data end, summary and footer."""
    path = Path(path)
    buf = io.BytesIO()
    buf.write(MAGIC)
    buf.write(_bytes(Header(profile="", library="tsim-forge")))
    for s in rec.schemas.values():
        buf.write(_bytes(s))
    for c in rec.channels.values():
        buf.write(_bytes(c))
    meta_index: list[MetadataIndex] = []
    for name, md in rec.metadata.items():
        off = buf.tell()
        b = _bytes(Metadata(name=name, metadata=md))
        buf.write(b)
        meta_index.append(MetadataIndex(offset=off, length=len(b), name=name))
    att_index: list[AttachmentIndex] = []
    for a in rec.attachments:
        off = buf.tell()
        b = _bytes(a)
        buf.write(b)
        att_index.append(
            AttachmentIndex(
                offset=off,
                length=len(b),
                log_time=a.log_time,
                create_time=a.create_time,
                data_size=len(a.data),
                name=a.name,
                media_type=a.media_type,
            )
        )
    stats = sorted({m.log_time for m in rec.messages if rec.channels[m.channel_id].topic == "/stats"})

    def frame_of(t: int) -> int:
        k = bisect.bisect_left(stats, t)
        return stats[k] if k < len(stats) else t

    times = sorted({frame_of(m.log_time) for m in rec.messages})
    chunk_index: list[ChunkIndex] = []
    for i, t in enumerate(times):
        msgs = [m for m in rec.messages if frame_of(m.log_time) == t]
        start, end = min(m.log_time for m in msgs), max(m.log_time for m in msgs)
        parts: list[bytes | Zeros] = []
        offsets: dict[int, list[tuple[int, int]]] = {}
        pos = 0
        for m in msgs:
            offsets.setdefault(m.channel_id, []).append((m.log_time, pos))
            mp = _message_bytes(m)
            pos += 9 + 22 + (m.data.n if isinstance(m.data, Zeros) else len(m.data))
            parts += mp
        data, size, crc = _compress(parts, compression)
        ch = {
            "start": start,
            "end": end,
            "uncompressed_size": size,
            "crc": crc,
            "compression": "zstd" if compression == "zstd" else "",
            "data": data,
            "length": None,
        }
        if chunk_hook is not None:
            chunk_hook(i, ch)
        comp = ch["compression"].encode()
        body = (
            struct.pack("<QQQI", ch["start"], ch["end"], ch["uncompressed_size"], ch["crc"])
            + struct.pack("<I", len(comp))
            + comp
            + struct.pack("<Q", len(ch["data"]))
            + ch["data"]
        )
        length = len(body) if ch["length"] is None else ch["length"]
        chunk_start = buf.tell()
        buf.write(struct.pack("<BQ", Opcode.CHUNK, length) + body)
        chunk_end = buf.tell()
        mi_offsets = {}
        for cid, recs in offsets.items():
            mi_offsets[cid] = buf.tell()
            buf.write(_bytes(MessageIndex(channel_id=cid, records=recs)))
        chunk_index.append(
            ChunkIndex(
                message_start_time=ch["start"],
                message_end_time=ch["end"],
                chunk_start_offset=chunk_start,
                chunk_length=chunk_end - chunk_start,
                message_index_offsets=mi_offsets,
                message_index_length=buf.tell() - chunk_end,
                compression=ch["compression"],
                compressed_size=len(ch["data"]),
                uncompressed_size=ch["uncompressed_size"],
            )
        )
    if finished:
        buf.write(_bytes(DataEnd(data_section_crc=0)))
        summary_start = buf.tell()
        for s in rec.schemas.values():
            buf.write(_bytes(s))
        for c in rec.channels.values():
            buf.write(_bytes(c))
        for r in (*chunk_index, *att_index, *meta_index):
            buf.write(_bytes(r))
        buf.write(_bytes(Footer(summary_start=summary_start, summary_offset_start=0, summary_crc=0)))
        buf.write(MAGIC)
    path.write_bytes(buf.getvalue())
    return path


def chunk_offsets(path: str | Path) -> list[int]:
    """The byte offset of every chunk record in the file (a scan of the top-level records)."""
    data = Path(path).read_bytes()
    pos, out = len(MAGIC), []
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == Opcode.CHUNK:
            out.append(pos)
        if op == Opcode.FOOTER:
            break
        pos += 9 + length
    return out
