"""RunWriter: one tsim run as an MCAP file of Foxglove schemas, one chunk per output frame.

Layout of the file (the names are in record/topics.py, the packed point layouts in
record/packing.py):

* header; metadata records `tsim`, `scene`, `derived`, `surfaces`, `run`; one binary-PLY
  attachment per surface mesh. They come first so that a file whose writer was killed still
  says what it holds.
* chunk 1: every schema and channel, and the static `/scene` (foxglove.SceneUpdate) at t = 0.
* one chunk per frame with exactly one message on every topic of PER_FRAME_TOPICS, all at
  log_time = publish_time = to_ns(frame.time) (simulated time, integer ns), /stats last.
* on close: a `result` metadata record (status, message, frames), then the summary (schemas,
  channels, statistics, chunk / attachment / metadata indexes) and the footer.

Chunking: mcap's Writer closes a chunk only when it outgrows `chunk_size`, which would split a
frame across chunks or merge several. We give it an unreachable chunk_size and end the chunk
ourselves after every frame with `Writer.flush()` (finishes the chunk in progress, writes its
message indexes, flushes the Python file object into the OS). So the chunk index finds frame k
directly, and a writer killed by SIGKILL leaves every finished frame in the OS's page cache,
readable by the stream reader (record/reader.py) - only a power loss could lose it (no fsync
unless asked for: it costs a disk round-trip per frame).
"""

import json
import math
import os
import sys
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.TriangleListPrimitive_pb2 import TriangleListPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from foxglove_schemas_protobuf.VoxelGrid_pb2 import VoxelGrid
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import build_file_descriptor_set

from tsim import __version__
from tsim.record import topics as T
from tsim.record.metadata import RunMetadata
from tsim.record.packing import (
    CHECKPOINT_FLUID_FIELDS,
    COLOUR_FIELD,
    CONTACT_FIELDS,
    ENERGY_STATS,
    FLUID_FIELDS,
    NT,
    RIGID_CONTACT_FIELDS,
    STATS_FIELDS,
    packed_dtype,
    to_ns,
)
from tsim.sim.state import Checkpoint, Frame, GaugeKind

STATS_JSON_SCHEMA = {
    "title": T.STATS_SCHEMA,
    "description": "Per-frame run statistics of tsim (sim.state.FrameStats)",
    "type": "object",
    "properties": {f.name: {"type": f.json_type, "description": f.description} for f in STATS_FIELDS},
    "required": [f.name for f in STATS_FIELDS],
}
CHECKPOINT_JSON_SCHEMA = {
    "title": T.CHECKPOINT_SCHEMA,
    "description": "What a run needs, besides /checkpoint/fluid at the same time, to go on after this "
    "frame as if never stopped (tsim record --resume; sim.state.Checkpoint)",
    "type": "object",
    "properties": {
        "frame": {"type": "integer", "description": "the frame whose state this is"},
        "t": {"type": "number", "description": "simulated time, s (exact: a JSON number round-trips)"},
        "steps": {"type": "integer", "description": "time steps taken"},
        "lost": {"type": "integer", "description": "particles removed so far"},
        "particles": {"type": "integer", "description": "rows of /checkpoint/fluid"},
        "surface_impulse": {
            "type": "array",
            "description": "impulse each surface took since t = 0, N s, in surface-table order",
            "items": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
        },
        "bodies": {
            "type": "array",
            "description": "every body's state as Bullet holds it: COM position (3), principal-frame "
            "quaternion x, y, z, w (4), linear and angular velocity (3, 3), world",
            "items": {"type": "array", "items": {"type": "number"}, "minItems": 13, "maxItems": 13},
        },
        "bullet": {
            "type": "string",
            "description": "base64 of Bullet's own snapshot of its world (a .bullet file, the contact "
            "manifolds its solver warm-starts from included); empty without bodies",
        },
        "entered": {"type": "integer", "description": "particles that entered through the inflows so far"},
        "next_id": {"type": "integer", "description": "the id the next particle to enter takes"},
        "inflow": {
            "type": "array",
            "description": "per [[inflow]], in the scene's order: the volume summed and not yet emitted "
            "(m^3) and the layers emitted (sim.inflow)",
            "items": {
                "type": "object",
                "properties": {"volume": {"type": "number"}, "layers": {"type": "integer"}},
                "required": ["volume", "layers"],
            },
        },
        "energy": {
            "type": "object",
            "description": "the energy budget's work on the fluid since t = 0 by mechanism (pairs, solids, "
            "viscosity, diffusion, shifting), J (sim.energy)",
            "additionalProperties": {"type": "number"},
        },
    },
    "required": ["frame", "t", "steps", "lost", "particles", "surface_impulse", "bodies", "bullet"],
}
_VEC3_LIST = {
    "type": "array",
    "items": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
}
BODY_VELOCITIES_JSON_SCHEMA = {
    "title": T.BODY_VELOCITIES_SCHEMA,
    "description": "Velocities of the dynamic bodies (centre of mass), in the order of `names`; "
    "their poses are on /bodies",
    "type": "object",
    "properties": {
        "names": {"type": "array", "items": {"type": "string"}},
        "velocity": {**_VEC3_LIST, "description": "linear velocity, world, m/s"},
        "angular_velocity": {**_VEC3_LIST, "description": "angular velocity, world, rad/s"},
    },
    "required": ["names", "velocity", "angular_velocity"],
}


def _xyz_schema(description: str, axes: str = "xyz") -> dict:
    return {
        "type": "object",
        "description": description,
        "properties": {a: {"type": "number"} for a in axes},
        "required": list(axes),
    }


def _samples_schema(title: str, description: str, item: dict) -> dict:
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": {
            "t": {"type": "number", "description": "sample time (a step's end), s"},
            "gauges": {"type": "object", "additionalProperties": item, "description": "by gauge name"},
        },
        "required": ["t", "gauges"],
    }


LEVEL_GAUGES_JSON_SCHEMA = _samples_schema(
    T.LEVEL_GAUGES_SCHEMA,
    "Level gauges ([[gauge]] at = [x, y]) due at this time (sim.gauges)",
    {
        "type": "object",
        "properties": {
            "level": {"type": "number", "description": "free-surface level, m (the bed when dry)"},
            "depth": {"type": "number", "description": "flow depth, m (0 when dry)"},
            "u": _xyz_schema("depth-averaged horizontal velocity, m/s", "xy"),
            "speed": {"type": "number", "description": "its magnitude, m/s"},
            "momentum_flux": {"type": "number", "description": "depth speed^2, m^3/s^2"},
            "wet": {"type": "boolean"},
        },
        "required": ["level", "depth", "u", "speed", "momentum_flux", "wet"],
    },
)
POINT_GAUGES_JSON_SCHEMA = _samples_schema(
    T.POINT_GAUGES_SCHEMA,
    "Point gauges ([[gauge]] at = [x, y, z]; on a solid's face, pressure sensors) due at this time",
    {
        "type": "object",
        "properties": {
            "pressure": {"type": "number", "description": "gauge pressure, Pa (0 when dry)"},
            "u": _xyz_schema("velocity, m/s"),
            "speed": {"type": "number", "description": "its magnitude, m/s"},
            "wet": {"type": "boolean"},
        },
        "required": ["pressure", "u", "speed", "wet"],
    },
)
FORCES_JSON_SCHEMA = {
    "title": T.FORCES_SCHEMA,
    "description": "The loads on the surfaces over (t - duration, t] (sim.force_history): impulse over the "
    "interval divided by it; a surface absent here took none",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "the sample's end, s"},
        "duration": {"type": "number", "description": "its length, s"},
        "surfaces": {
            "type": "object",
            "description": "by surface name",
            "additionalProperties": {
                "type": "object",
                "properties": {
                    "force": _xyz_schema("the fluid's force on the surface, N"),
                    "moment": _xyz_schema("its moment about the surface's reference point, N m"),
                    "contact": _xyz_schema("the dynamic bodies' contact force on it, N"),
                },
                "required": ["force", "moment", "contact"],
            },
        },
    },
    "required": ["t", "duration", "surfaces"],
}

_COLOURS = {  # RGBA of the scene entities
    "walls": (0.55, 0.6, 0.65, 1.0),
    "terrain": (0.76, 0.7, 0.5, 1.0),
    "structure": (0.6, 0.6, 0.62, 1.0),
    "body": (0.9, 0.45, 0.15, 1.0),
    "wavemaker": (0.2, 0.45, 0.8, 1.0),
}
# The domain box's 12 edges as corner index pairs; corner i has x from bit 0, y bit 1, z bit 2.
_BOX_EDGES = ((0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7))


def _packed_fields(fields) -> list[PackedElementField]:
    dt = packed_dtype(fields)
    return [PackedElementField(name=name, offset=dt.fields[name][1], type=kind) for name, kind in fields]


def _timestamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def _identity_pose(position=(0.0, 0.0, 0.0)) -> Pose:
    # always a full pose: a PointCloud without one fails Rerun's MCAP import (`rerun rrd verify`)
    x, y, z = (float(c) for c in position)
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def _color(rgba) -> Color:
    r, g, b, a = rgba
    return Color(r=r, g=g, b=b, a=a)


class RunWriter:
    """Writes one run as an MCAP file; a context manager that always finishes the file.

        with RunWriter(path, metadata=RunMetadata.of(sim.metadata()), meshes=sim.surface_meshes()) as w:
            for frame in sim.frames():
                w.write_frame(frame)

    `metadata` is the run's RunMetadata, `meshes` Simulation.surface_meshes(). Each
    write_frame() ends in a finished chunk flushed to the OS (see the module docstring).
    `exclusive`: create `path` as a new file (FileExistsError if anything is there, a link
    included), as a resume's temporary file beside the recording is made.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        metadata: RunMetadata,
        meshes: dict,
        compression: str = "zstd",
        fsync: bool = False,
        exclusive: bool = False,
    ) -> None:
        self.path = Path(path)
        self.frames_written = 0
        self._gauge_names = [(g.name, g.kind) for g in metadata.gauges]
        self._surface_names = [s.name for s in metadata.surfaces]
        self._fsync = fsync
        self._closed = False
        if exclusive:  # a new file, never one there already nor what a link there points at
            flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
            self._stream = os.fdopen(os.open(self.path, flags, 0o644), "wb")
        else:
            self._stream = open(self.path, "wb")  # closed by close(), or below if set-up fails
        try:
            self._writer = McapWriter(
                self._stream,
                chunk_size=sys.maxsize,  # never closes a chunk by itself: we end one per frame
                compression={
                    "zstd": CompressionType.ZSTD,
                    "lz4": CompressionType.LZ4,
                    "none": CompressionType.NONE,
                }[compression],
            )
            self._writer.start(profile="", library=f"tsim/{__version__}; {LIBRARY_IDENTIFIER}")
            self._write_metadata(metadata)
            for name, mesh in meshes.items():
                self._add_mesh(name, mesh)
            self._channels = self._register_channels()
            self._write_scene(metadata, meshes)
            self._end_chunk()
        except BaseException:
            self._stream.close()
            raise

    # ------------------------------------------------------------------ set-up
    def _write_metadata(self, metadata: RunMetadata) -> None:
        self._writer.add_metadata(T.META_TSIM, {"version": __version__, "format": T.FORMAT})
        for name, record in metadata.to_records():
            self._writer.add_metadata(name, record)

    def _add_mesh(self, name: str, mesh) -> None:
        from trimesh.exchange.ply import export_ply

        self._writer.add_attachment(
            create_time=0,
            log_time=0,
            name=T.mesh_attachment_name(name),
            media_type=T.MESH_MEDIA_TYPE,
            data=export_ply(mesh, encoding="binary"),
        )

    def _register_channels(self) -> dict[str, int]:
        """A channel for every topic of T.TOPIC_SCHEMAS, with the schema it names: each schema
        registered once, Foxglove's protobuf messages by their descriptors, tsim's own as the
        JSON Schemas above."""
        w = self._writer
        foxglove = (PointCloud, SceneUpdate, VoxelGrid, FrameTransforms)
        protobuf = {cls.DESCRIPTOR.full_name: cls for cls in foxglove}
        json_schemas = {
            s["title"]: s
            for s in (
                BODY_VELOCITIES_JSON_SCHEMA,
                STATS_JSON_SCHEMA,
                CHECKPOINT_JSON_SCHEMA,
                LEVEL_GAUGES_JSON_SCHEMA,
                POINT_GAUGES_JSON_SCHEMA,
                FORCES_JSON_SCHEMA,
            )
        }
        schema_ids: dict[str, tuple[int, str]] = {}

        def schema(name: str) -> tuple[int, str]:
            if name not in schema_ids:
                if name in protobuf:
                    data = build_file_descriptor_set(protobuf[name]).SerializeToString()
                    sid = w.register_schema(name=name, encoding=SchemaEncoding.Protobuf, data=data)
                    schema_ids[name] = (sid, MessageEncoding.Protobuf)
                else:
                    data = json.dumps(json_schemas[name]).encode()
                    sid = w.register_schema(name=name, encoding=SchemaEncoding.JSONSchema, data=data)
                    schema_ids[name] = (sid, MessageEncoding.JSON)
            return schema_ids[name]

        channels = {}
        for topic, name in T.TOPIC_SCHEMAS.items():
            sid, enc = schema(name)
            channels[topic] = w.register_channel(topic=topic, message_encoding=enc, schema_id=sid)
        return channels

    def _write_scene(self, metadata: RunMetadata, meshes: dict) -> None:
        stamp = _timestamp(0)
        entities = []
        for s in metadata.surfaces:
            name, kind = s.name, s.kind.name.lower()
            ent = SceneEntity(
                timestamp=stamp,
                frame_id=T.WORLD_FRAME,
                id=name,
                metadata=[
                    KeyValuePair(key="surface", value=str(s.id)),
                    KeyValuePair(key="kind", value=kind),
                ],
            )
            if kind == "walls":
                ent.lines.append(_box_lines(metadata.domain.min, metadata.domain.max))
            elif name in meshes:
                if kind == "body":  # bodies' meshes are in their body frame, which /bodies moves
                    ent.frame_id = T.body_frame(name)
                    ent.frame_locked = True
                elif kind == "wavemaker":  # at rest in its frame, which /wavemakers moves
                    ent.frame_id = T.wavemaker_frame(name)
                    ent.frame_locked = True
                ent.triangles.append(_triangles(meshes[name], _COLOURS.get(kind, _COLOURS["structure"])))
            entities.append(ent)
        self._message(T.SCENE, 0, SceneUpdate(entities=entities).SerializeToString())

    # ------------------------------------------------------------------ frames
    def _message(self, topic: str, ns: int, data: bytes) -> None:
        self._writer.add_message(channel_id=self._channels[topic], log_time=ns, data=data, publish_time=ns)

    def _end_chunk(self) -> None:
        if hasattr(self._writer, "flush"):  # mcap >= 1.3: finishes the chunk and flushes the stream
            self._writer.flush()
        else:
            self._writer._Writer__finalize_chunk()  # older mcap: the same, by hand
            self._stream.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())

    def write_frame(self, frame: Frame, checkpoint: Checkpoint | None = None) -> None:
        """Write one frame as one chunk: every per-frame topic once, /stats last; with
        `checkpoint` (the state after this frame), /checkpoint/fluid and /checkpoint before /stats."""
        if self._closed:
            raise ValueError(f"{self.path}: RunWriter is closed")
        ns = to_ns(frame.time)
        b = frame.bodies
        # serialise everything first: an exception here leaves nothing of the frame in the file
        samples = _gauge_messages(frame.gauges, self._gauge_names) + _force_messages(
            frame.forces, self._surface_names
        )
        msgs = [
            (T.FLUID, _fluid_cloud(frame, ns)),
            (T.CONTACTS, _contact_cloud(frame.contacts, ns)),
            (T.RIGID_CONTACTS, _rigid_cloud(frame.rigid_contacts, ns)),
            (T.COLOUR_FIELD, _voxel_grid(frame.colour, ns)),
            (T.BODIES, _transforms(b.names, T.body_frame, b.position, b.quaternion, ns)),
            (
                T.BODY_VELOCITIES,
                json.dumps(
                    {
                        "names": list(b.names),
                        "velocity": np.asarray(b.velocity, dtype=float).tolist(),
                        "angular_velocity": np.asarray(b.angular_velocity, dtype=float).tolist(),
                    }
                ).encode(),
            ),
        ]
        if (w := frame.wavemakers) is not None:
            msgs.append((T.WAVEMAKERS, _transforms(w.names, T.wavemaker_frame, w.position, None, ns)))
        if checkpoint is not None:
            msgs += _checkpoint_messages(checkpoint, ns)
        msgs.append((T.STATS, json.dumps(_stats_dict(frame)).encode()))
        for topic, t_ns, data in samples:
            self._message(topic, t_ns, data)
        for topic, data in msgs:
            self._message(topic, ns, data)
        self._end_chunk()
        self.frames_written += 1

    # ------------------------------------------------------------------ finish
    def write_checkpoint(self, checkpoint: Checkpoint, frame_time: float) -> None:
        """A checkpoint of a frame already written (at its log time), as a chunk of its own: the
        last frame of an interrupted run, whose checkpoint was not due."""
        if self._closed:
            raise ValueError(f"{self.path}: RunWriter is closed")
        ns = to_ns(frame_time)
        msgs = _checkpoint_messages(checkpoint, ns)
        for topic, data in msgs:
            self._message(topic, ns, data)
        self._end_chunk()

    def close(self, *, status: str = "complete", message: str = "") -> None:
        """Finish the file: a `result` metadata record, the summary, the footer. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.add_metadata(
                T.META_RESULT, {"status": status, "message": message, "frames": str(self.frames_written)}
            )
            self._writer.finish()
        finally:
            self._stream.close()

    def __enter__(self) -> "RunWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.close(status="aborted", message=f"{exc_type.__name__}: {exc}")


# ---------------------------------------------------------------------- message builders
def _checkpoint_messages(cp: Checkpoint, ns: int) -> list[tuple[str, bytes]]:
    """/checkpoint/fluid and /checkpoint of a checkpoint (sim.state.Checkpoint)."""
    import base64

    arr = np.empty(cp.ids.shape[0], dtype=packed_dtype(CHECKPOINT_FLUID_FIELDS))
    for d, c in enumerate("xyz"):
        arr[c] = cp.x[:, d]
        arr["v" + c] = cp.v[:, d]
    for name in ("rho", "p", "m", "conc"):
        arr[name] = getattr(cp, name)
    arr["id"] = cp.ids
    meta = {
        "frame": int(cp.frame),
        "t": float(cp.time),
        "steps": int(cp.steps),
        "lost": int(cp.lost),
        "particles": int(cp.ids.shape[0]),
        "surface_impulse": np.asarray(cp.surface_impulse, dtype=float).tolist(),
        "bodies": np.asarray(cp.bodies, dtype=float).tolist(),
        "bullet": base64.b64encode(cp.bullet).decode("ascii"),
        "entered": int(cp.entered),
        "next_id": int(cp.next_id if cp.next_id is not None else cp.ids.max(initial=-1) + 1),
        "inflow": [{"volume": float(v), "layers": int(k)} for v, k in cp.inflow],
        "energy": {k: float(v) for k, v in cp.energy},
    }
    return [
        (T.CHECKPOINT_FLUID, _cloud(arr, CHECKPOINT_FLUID_FIELDS, ns)),
        (T.CHECKPOINT, json.dumps(meta).encode()),
    ]


def _cloud(arr: np.ndarray, fields, ns: int) -> bytes:
    return PointCloud(
        timestamp=_timestamp(ns),
        frame_id=T.WORLD_FRAME,
        pose=_identity_pose(),
        point_stride=arr.dtype.itemsize,
        fields=_packed_fields(fields),
        data=arr.tobytes(),
    ).SerializeToString()


def _fluid_cloud(frame: Frame, ns: int) -> bytes:
    f = frame.fluid
    arr = np.empty(f.n, dtype=packed_dtype(FLUID_FIELDS))
    for d, c in enumerate("xyz"):
        arr[c] = f.x[:, d]
        arr["v" + c] = f.v[:, d]
    arr["rho"] = f.rho
    arr["p"] = f.p
    arr["m"] = f.m
    arr["id"] = f.ids
    return _cloud(arr, FLUID_FIELDS, ns)


def _contact_head(arr: np.ndarray, point, normal, impulse) -> None:
    for d, c in enumerate("xyz"):
        arr[c] = point[:, d]
        arr["n" + c] = normal[:, d]
        arr["j" + c] = impulse[:, d]
    arr["j"] = np.linalg.norm(impulse, axis=1)


def _contact_cloud(c, ns: int) -> bytes:
    arr = np.empty(c.n, dtype=packed_dtype(CONTACT_FIELDS))
    _contact_head(arr, c.point, c.normal, c.impulse)
    arr["surface"] = c.surface
    arr["face"] = c.face
    arr["t"] = c.t
    arr["count"] = c.count
    return _cloud(arr, CONTACT_FIELDS, ns)


def _rigid_cloud(rc, ns: int) -> bytes:
    arr = np.empty(len(rc.t), dtype=packed_dtype(RIGID_CONTACT_FIELDS))
    _contact_head(
        arr,
        np.asarray(rc.point).reshape(-1, 3),
        np.asarray(rc.normal).reshape(-1, 3),
        np.asarray(rc.impulse).reshape(-1, 3),
    )
    arr["body_a"] = rc.body_a
    arr["body_b"] = rc.body_b
    arr["t"] = rc.t
    return _cloud(arr, RIGID_CONTACT_FIELDS, ns)


def _voxel_grid(colour, ns: int) -> bytes:
    """The colour field as a VoxelGrid: voxel (a, b, c) has its lower corner at the node
    origin + (a, b, c) * spacing and holds that node's value. No field (a frame without
    particles): an empty grid, so that every frame still has every topic."""
    fields = [PackedElementField(name=COLOUR_FIELD, offset=0, type=NT.FLOAT32)]
    if colour is None:
        return VoxelGrid(
            timestamp=_timestamp(ns),
            frame_id=T.WORLD_FRAME,
            pose=_identity_pose(),
            cell_size=Vector3(x=0.0, y=0.0, z=0.0),
            cell_stride=4,
            fields=fields,
        ).SerializeToString()
    v = np.asarray(colour.values, dtype="<f4")
    nx, ny, _ = v.shape
    s = float(colour.spacing)
    return VoxelGrid(
        timestamp=_timestamp(ns),
        frame_id=T.WORLD_FRAME,
        pose=_identity_pose(colour.origin),
        row_count=ny,
        column_count=nx,
        cell_size=Vector3(x=s, y=s, z=s),
        # data in z-y-x order (slices along z, rows along y, cells along x)
        slice_stride=4 * nx * ny,
        row_stride=4 * nx,
        cell_stride=4,
        fields=fields,
        data=np.ascontiguousarray(v.transpose(2, 1, 0)).tobytes(),
    ).SerializeToString()


def _transforms(names, frame_of, position, quaternion, ns: int) -> bytes:
    """FrameTransforms world -> frame_of(name) for each name, at its position (and quaternion x,
    y, z, w; None: unrotated)."""
    stamp = _timestamp(ns)
    out = FrameTransforms()
    for i, name in enumerate(names):
        p = [float(c) for c in position[i]]
        q = [0.0, 0.0, 0.0, 1.0] if quaternion is None else [float(c) for c in quaternion[i]]
        out.transforms.append(
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=T.WORLD_FRAME,
                child_frame_id=frame_of(name),
                translation=Vector3(x=p[0], y=p[1], z=p[2]),
                rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            )
        )
    return out.SerializeToString()


def _gauge_messages(log, names: list[tuple[str, str]]) -> list[tuple[str, int, bytes]]:
    """A frame's gauge samples as one /gauges/level and one /gauges/point message per sample
    time (those of the gauges due then)."""
    if log is None or not log.n:
        return []
    out = []
    t_ns = np.array([to_ns(float(t)) for t in log.t], dtype=np.int64)
    for k0 in np.flatnonzero(np.r_[True, t_ns[1:] != t_ns[:-1]]):
        k1 = k0
        while k1 < log.n and t_ns[k1] == t_ns[k0]:
            k1 += 1
        level, point = {}, {}
        for k in range(k0, k1):
            name, kind = names[int(log.gauge[k])]
            u = [float(c) for c in log.velocity[k]]
            wet = bool(log.wet[k])
            if kind == GaugeKind.LEVEL:
                speed = math.hypot(u[0], u[1])
                depth = float(log.depth[k])
                level[name] = {
                    "level": float(log.level[k]),
                    "depth": depth,
                    "u": {"x": u[0], "y": u[1]},
                    "speed": speed,
                    "momentum_flux": depth * speed * speed,
                    "wet": wet,
                }
            else:
                point[name] = {
                    "pressure": float(log.pressure[k]),
                    "u": {"x": u[0], "y": u[1], "z": u[2]},
                    "speed": math.hypot(*u),
                    "wet": wet,
                }
        t = float(log.t[k0])
        for topic, gauges in ((T.GAUGES_LEVEL, level), (T.GAUGES_POINT, point)):
            if gauges:
                out.append((topic, int(t_ns[k0]), json.dumps({"t": t, "gauges": gauges}).encode()))
    return out


def _force_messages(log, names: list[str]) -> list[tuple[str, int, bytes]]:
    """A frame's force history as one /forces message per sample (the surfaces that took a load)."""
    if log is None or not log.n:
        return []
    out = []
    t_ns = np.array([to_ns(float(t)) for t in log.t], dtype=np.int64)
    for k in range(log.n):
        surfaces = {}
        for s in np.flatnonzero(
            np.any(log.force[k] != 0, axis=1)
            | np.any(log.moment[k] != 0, axis=1)
            | np.any(log.contact[k] != 0, axis=1)
        ):
            surfaces[names[s]] = {
                key: dict(zip("xyz", (float(c) for c in getattr(log, key)[k, s]), strict=True))
                for key in ("force", "moment", "contact")
            }
        msg = {"t": float(log.t[k]), "duration": float(log.duration[k]), "surfaces": surfaces}
        out.append((T.FORCES, int(t_ns[k]), json.dumps(msg).encode()))
    return out


def _stats_dict(frame: Frame) -> dict:
    s = frame.stats
    return {
        "t": float(s.t),
        "frame": int(frame.index),
        "steps": int(s.steps),
        "dt": float(s.dt),
        "particles": int(s.particles),
        "lost": int(s.lost),
        "entered": int(s.entered),
        "kinetic_energy": float(s.kinetic_energy),
        "max_speed": float(s.max_speed),
        "wall_time": float(s.wall_time),
        **{k: float(getattr(s, k)) for k in ENERGY_STATS},
    }


def _triangles(mesh, rgba) -> TriangleListPrimitive:
    prim = TriangleListPrimitive(pose=_identity_pose(), color=_color(rgba))
    for x, y, z in np.asarray(mesh.vertices, dtype=float).tolist():
        prim.points.add(x=x, y=y, z=z)
    prim.indices.extend(np.asarray(mesh.faces, dtype=np.int64).ravel().tolist())
    return prim


def _box_lines(lo, hi) -> LinePrimitive:
    corners = [
        (hi[0] if i & 1 else lo[0], hi[1] if i & 2 else lo[1], hi[2] if i & 4 else lo[2]) for i in range(8)
    ]
    prim = LinePrimitive(
        type=LinePrimitive.Type.LINE_LIST,
        pose=_identity_pose(),
        thickness=max(1e-3, 0.002 * math.dist(lo, hi)),
        scale_invariant=False,
        color=_color(_COLOURS["walls"]),
    )
    for a, b in _BOX_EDGES:
        for i in (a, b):
            x, y, z = corners[i]
            prim.points.add(x=float(x), y=float(y), z=float(z))
    return prim
