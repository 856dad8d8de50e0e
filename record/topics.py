"""The names in a tsim MCAP recording: topics, schemas, metadata records, attachments, format."""

FORMAT = "tsim-mcap-1"  # the `format` value of the `tsim` metadata record; bump on breaking changes

# --- per-frame topics: every frame writes exactly one message on each, all at log_time = its time
FLUID = "/fluid/particles"  # foxglove.PointCloud: x y z vx vy vz rho p (float32), id (uint32), m (float32)
CONTACTS = "/contacts"  # foxglove.PointCloud: the frame's ContactLog records
RIGID_CONTACTS = "/rigid_contacts"  # foxglove.PointCloud: the frame's RigidContactLog records
COLOUR_FIELD = "/colour_field"  # foxglove.VoxelGrid: the colour field on the LP grid's nodes
BODIES = "/bodies"  # foxglove.FrameTransforms: world -> body/<name> for every dynamic body
BODY_VELOCITIES = "/bodies/velocity"  # JSON tsim.BodyVelocities: what FrameTransforms cannot hold
STATS = "/stats"  # JSON tsim.FrameStats; written last in a frame
# in runs with wavemakers only (metadata run.wavemakers), every frame: their poses
WAVEMAKERS = "/wavemakers"  # foxglove.FrameTransforms: world -> wavemaker/<name>, the paddle's translation

# --- samples between frames: many messages per frame, each at log_time = its sample time (after
# the previous frame's time, up to and including this frame's), in the frame's chunk, before its
# per-frame topics. JSON, so that Foxglove plots any field over time
# (/gauges/level.gauges.G1.depth, /forces.surfaces.block_a1.force.x)
GAUGES_LEVEL = "/gauges/level"  # JSON tsim.LevelGauges: {t, gauges: {name: {level, depth, u, ...}}}
GAUGES_POINT = "/gauges/point"  # JSON tsim.PointGauges: {t, gauges: {name: {pressure, u, ...}}}
FORCES = "/forces"  # JSON tsim.Forces: {t, duration, surfaces: {name: {force, moment, contact}}}
SAMPLE_TOPICS = (GAUGES_LEVEL, GAUGES_POINT, FORCES)

# --- every run.checkpoint_every frames (and at the last frame of an interrupted run), in that
# frame's log time, before its /stats: what `tsim record --resume` goes on from
CHECKPOINT = "/checkpoint"  # JSON tsim.Checkpoint: time, steps, removed count, totals, bodies
CHECKPOINT_FLUID = "/checkpoint/fluid"  # foxglove.PointCloud, float64: the solver's particle state
CHECKPOINT_TOPICS = (CHECKPOINT_FLUID, CHECKPOINT)

# --- once, at t = 0
SCENE = "/scene"  # foxglove.SceneUpdate: walls, terrain, structures, bodies

PER_FRAME_TOPICS = (FLUID, CONTACTS, RIGID_CONTACTS, COLOUR_FIELD, BODIES, BODY_VELOCITIES, STATS)
ALL_TOPICS = (SCENE, *PER_FRAME_TOPICS, WAVEMAKERS, *SAMPLE_TOPICS, *CHECKPOINT_TOPICS)

# --- schema names (the protobuf ones are the message types' full names)
POINT_CLOUD_SCHEMA = "foxglove.PointCloud"
VOXEL_GRID_SCHEMA = "foxglove.VoxelGrid"
FRAME_TRANSFORMS_SCHEMA = "foxglove.FrameTransforms"
SCENE_UPDATE_SCHEMA = "foxglove.SceneUpdate"
STATS_SCHEMA = "tsim.FrameStats"
BODY_VELOCITIES_SCHEMA = "tsim.BodyVelocities"
CHECKPOINT_SCHEMA = "tsim.Checkpoint"
LEVEL_GAUGES_SCHEMA = "tsim.LevelGauges"
POINT_GAUGES_SCHEMA = "tsim.PointGauges"
FORCES_SCHEMA = "tsim.Forces"

# the schema of each topic: the reader refuses a channel on a tsim topic with another one (the
# protobuf ones are decoded as Foxglove's own message types, the rest as JSON)
TOPIC_SCHEMAS = {
    SCENE: SCENE_UPDATE_SCHEMA,
    FLUID: POINT_CLOUD_SCHEMA,
    CONTACTS: POINT_CLOUD_SCHEMA,
    RIGID_CONTACTS: POINT_CLOUD_SCHEMA,
    COLOUR_FIELD: VOXEL_GRID_SCHEMA,
    BODIES: FRAME_TRANSFORMS_SCHEMA,
    BODY_VELOCITIES: BODY_VELOCITIES_SCHEMA,
    STATS: STATS_SCHEMA,
    WAVEMAKERS: FRAME_TRANSFORMS_SCHEMA,
    GAUGES_LEVEL: LEVEL_GAUGES_SCHEMA,
    GAUGES_POINT: POINT_GAUGES_SCHEMA,
    FORCES: FORCES_SCHEMA,
    CHECKPOINT: CHECKPOINT_SCHEMA,
    CHECKPOINT_FLUID: POINT_CLOUD_SCHEMA,
}

# --- coordinate frames
WORLD_FRAME = "world"
BODY_FRAME_PREFIX = "body/"  # + the body's name: its centre-of-mass frame
WAVEMAKER_FRAME_PREFIX = "wavemaker/"  # + the wavemaker's name: world translated by its displacement

# --- metadata records (mcap metadata is a str -> str map: every value is JSON-encoded)
META_TSIM = "tsim"  # {"version": tsim version, "format": FORMAT} (plain strings)
META_SCENE = "scene"  # the resolved scene: one key per scene table
META_DERIVED = "derived"  # derived parameters: one key each
META_SURFACES = "surfaces"  # surface id -> {"name", "kind"}
META_RUN = "run"  # the rest of Simulation.metadata(): domain, grid, time, scene_file, particles
# {"scene_sha256": of the scene file's bytes ("" for tables), "inputs_sha256": JSON {key: sha256}
# of every file the scene reads (meshes, a DEM, paddle records, inflow series)}
META_SOURCE = "source"
META_RESUMES = "resumes"  # {"resumes": JSON list of {"from_frame", "scene_sha256", "forced"}}
META_RESULT = "result"  # written on close: {"status", "message", "frames"}; absent if the writer was killed

# --- attachments: each surface mesh as binary PLY
MESH_PREFIX = "meshes/"
MESH_SUFFIX = ".ply"
MESH_MEDIA_TYPE = "model/ply"


def mesh_attachment_name(surface: str) -> str:
    """The attachment name of a surface's mesh."""
    return f"{MESH_PREFIX}{surface}{MESH_SUFFIX}"


def wavemaker_frame(name: str) -> str:
    """The coordinate frame of a wavemaker (its mesh is at rest in it)."""
    return f"{WAVEMAKER_FRAME_PREFIX}{name}"


def body_frame(name: str) -> str:
    """The coordinate frame of a dynamic body."""
    return f"{BODY_FRAME_PREFIX}{name}"
