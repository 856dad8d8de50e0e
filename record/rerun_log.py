"""Native Rerun logging of a run: the static scene once, then every frame on `frame` and `sim_time`."""

from __future__ import annotations

import functools
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import quote

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from tsim.record.metadata import RunMetadata
from tsim.record.modes import RerunMode
from tsim.record.packing import ENERGY_STATS
from tsim.sim.state import GaugeKind, SurfaceKind

if TYPE_CHECKING:
    import trimesh

    from tsim.sim.state import Frame

APPLICATION_ID = "tsim"
LOCALHOST = "127.0.0.1"
GRPC_PORT = 9876  # rerun's own defaults, so `rerun --connect` and bookmarks work unchanged
WEB_PORT = 9090
# the viewer and the in-process gRPC buffer share the machine with the solver, which is the memory hog;
# both drop their oldest temporal data past the limit (static data is never dropped)
MEMORY_LIMIT = "25%"
# the energy budget's work series (plots/energy/<field>): /stats's work_* fields
ENERGY_WORK = tuple(k for k in ENERGY_STATS if k.startswith("work_"))

# Turbo (Google, Apache-2.0) sampled at 17 points; linear interpolation is within 7/255 of the full table.
# Kept here because rerun only ships it in a private module and Points3D takes colours, not a colormap.
_TURBO = np.array(
    [
        [48, 18, 59],
        [64, 64, 161],
        [70, 107, 227],
        [66, 147, 255],
        [41, 187, 236],
        [24, 220, 195],
        [49, 242, 153],
        [107, 253, 100],
        [163, 253, 60],
        [204, 237, 52],
        [237, 208, 58],
        [253, 174, 53],
        [251, 128, 34],
        [236, 82, 15],
        [210, 49, 5],
        [172, 23, 1],
        [122, 4, 3],
    ],
    dtype=np.float64,
)

TERRAIN_COLOUR = (170, 160, 140)
STRUCTURE_COLOUR = (190, 190, 195)
BODY_COLOUR = (200, 140, 80)
WAVEMAKER_COLOUR = (50, 115, 205)
WALL_COLOUR = (120, 120, 130)


@dataclass
class RerunSink:
    """Where one run's Rerun log goes: its recording stream, and for `serve` the web viewer that
    shows it (a `rerun` child process), which close() stops; one still running when tsim exits
    without close() is killed then (weakref.finalize runs at exit), and one tsim leaves by a signal
    gets SIGTERM from Linux (_die_with_parent)."""

    stream: rr.RecordingStream
    viewer: subprocess.Popen | None = None

    def __post_init__(self) -> None:
        self._kill_at_exit = None if self.viewer is None else weakref.finalize(self, self.viewer.kill)

    def stop_viewer(self) -> None:
        """Stop the web viewer, if there is one (at once if it will not go within 5 s)."""
        if self.viewer is None:
            return
        self._kill_at_exit.detach()
        proc, self.viewer = self.viewer, None
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()

    def close(self) -> None:
        """Flush everything logged, close the sink (writing an rrd's footer), stop the web viewer."""
        self.stream.flush(timeout_sec=60.0)
        self.stream.disconnect()
        self.stop_viewer()


def turbo(u: np.ndarray) -> np.ndarray:
    """(N,3) uint8 Turbo colours of u, clipped to 0..1."""
    u = np.clip(np.nan_to_num(np.asarray(u, dtype=np.float64)), 0.0, 1.0)
    xs = np.linspace(0.0, 1.0, len(_TURBO))
    rgb = np.stack([np.interp(u, xs, _TURBO[:, k]) for k in range(3)], axis=-1)
    return np.rint(rgb).astype(np.uint8)


class NoDisplayError(RuntimeError):
    """The Rerun viewer cannot be spawned on this machine (no display)."""


def check_can_spawn() -> None:
    """Raise NoDisplayError where a native viewer cannot open a window: without this check it
    fails in its own process and the stream waits for it in vain."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        msg = (
            "cannot spawn the Rerun viewer: no display (DISPLAY and WAYLAND_DISPLAY are unset); "
            "save a recording instead (tsim record --rerun save, tsim view RUN.mcap --save "
            "OUT.rrd) or serve it to a browser (tsim record --rerun serve)"
        )
        raise NoDisplayError(msg)


def open_stream(
    mode: RerunMode,
    *,
    name: str,
    rrd_path: Path | None = None,
    grpc_port: int = GRPC_PORT,
    web_port: int = WEB_PORT,
) -> RerunSink:
    """A fresh recording stream (never rerun's global one) with its sink attached.

    save: write to rrd_path. spawn: start a native viewer (or reuse the one on grpc_port) and stream to it.
    serve: host the gRPC stream in this process and a web viewer, both bound to 127.0.0.1 only; the URL to
    open goes to stderr. The web viewer runs as a `rerun` child process until the sink's close()."""
    if mode == RerunMode.SAVE and rrd_path is None:
        raise ValueError("open_stream('save') needs rrd_path")
    if mode not in (RerunMode.SAVE, RerunMode.SPAWN, RerunMode.SERVE):
        raise ValueError(f"unknown rerun mode {mode!r}; expected save, spawn or serve")
    # a random id per run: two runs of one scene must not merge into one recording in the viewer.
    # SIGINT and SIGTERM are held while it is made (and delivered right after): interrupted in its
    # constructor, the half-made stream's __del__ prints a traceback (rerun 0.41)
    held = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        stream = rr.RecordingStream(application_id=APPLICATION_ID, recording_id=uuid.uuid4())
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
    viewer = None
    if mode == RerunMode.SAVE:
        Path(rrd_path).parent.mkdir(parents=True, exist_ok=True)
        stream.save(rrd_path)
    elif mode == RerunMode.SPAWN:
        check_can_spawn()
        stream.spawn(port=grpc_port, memory_limit=MEMORY_LIMIT)
    else:
        viewer = _serve(stream, grpc_port, web_port)
    stream.send_recording_name(name)
    return RerunSink(stream, viewer)


class ServeError(RuntimeError):
    """--rerun serve cannot serve: a port is taken, or the listener on it is not tsim's own."""


def check_can_serve(grpc_port: int = GRPC_PORT, web_port: int = WEB_PORT) -> None:
    """ServeError unless both ports are free on 127.0.0.1 (checked by binding them), so that a
    run is never started that would send the user to another program's server."""
    for port, what in ((grpc_port, "gRPC stream"), (web_port, "web viewer")):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((LOCALHOST, port))
            except OSError as e:
                raise ServeError(
                    f"cannot serve the {what} on {LOCALHOST}:{port}: {e.strerror or e} "
                    "(another program listens there; stop it, or record with --rerun "
                    "save and open the .rrd)"
                ) from None


def _listener_inodes(port: int) -> set[str]:
    """Socket inodes listening on 127.0.0.1:`port` (or on any address), from /proc/net/tcp."""
    out = set()
    want = {f"0100007F:{port:04X}", f"00000000:{port:04X}"}
    try:
        with open("/proc/net/tcp") as f:
            next(f)
            for line in f:
                cols = line.split()
                if len(cols) > 9 and cols[1] in want and cols[3] == "0A":  # 0A: LISTEN
                    out.add(cols[9])
    except OSError:
        pass
    return out


def _owns_listener(pid: int, port: int) -> bool | None:
    """Whether process `pid` holds the socket listening on `port` (None: cannot tell here)."""
    inodes = _listener_inodes(port)
    if not os.path.isdir(f"/proc/{pid}/fd"):
        return None
    if not inodes:
        return False
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return None
    for fd in fds:
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:[") and link[8:-1] in inodes:
            return True
    return False


def _die_with_parent(parent: int) -> None:  # pragma: no cover - runs in the child between fork and exec
    """The web viewer gets SIGTERM when tsim (process `parent`) goes, however it goes (SIGKILL
    included): Linux's parent-death signal. If tsim is already gone, the child goes at once."""
    import ctypes
    import signal

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:
        os._exit(0)


def _serve(stream: rr.RecordingStream, grpc_port: int, web_port: int) -> subprocess.Popen:
    """Serve `stream` on 127.0.0.1: its gRPC sink in this process, and a web viewer for it, the
    `rerun` child process returned."""
    check_can_serve(grpc_port, web_port)
    # rr.serve_grpc() and rr.serve_web_viewer() bind 0.0.0.0 with no way to narrow it: the gRPC sink
    # takes an explicit bind_ip, and the web viewer comes from the CLI, which takes --bind
    sink = rr.GrpcServerSink(bind_ip=LOCALHOST, port=grpc_port, server_memory_limit=MEMORY_LIMIT)
    stream.set_sinks(sink)
    deadline = time.monotonic() + 10.0
    while _owns_listener(os.getpid(), grpc_port) is False:  # the sink binds in its own thread
        if time.monotonic() > deadline:
            stream.disconnect()
            raise ServeError(
                f"the gRPC stream did not start on {LOCALHOST}:{grpc_port} (is the port "
                "taken by another program?)"
            )
        time.sleep(0.05)
    grpc_url = f"rerun+http://{LOCALHOST}:{grpc_port}/proxy"
    log = tempfile.TemporaryFile()
    linux = sys.platform.startswith("linux")
    # the grpc url as argument: the CLI then serves only the viewer's files, no second gRPC server
    proc = subprocess.Popen(
        [_rerun_binary(), "--serve-web", "--bind", LOCALHOST, "--web-viewer-port", str(web_port), grpc_url],
        stdin=subprocess.DEVNULL,
        stdout=log,
        stderr=subprocess.STDOUT,
        preexec_fn=functools.partial(_die_with_parent, os.getpid()) if linux else None,
    )
    deadline = time.monotonic() + 20.0
    while not (_listening(web_port) and _owns_listener(proc.pid, web_port) is not False):
        if proc.poll() is not None or time.monotonic() > deadline:
            RerunSink(stream, proc).stop_viewer()
            log.seek(0)
            tail = log.read()[-2000:].decode(errors="replace")
            stream.disconnect()
            raise ServeError(
                f"rerun web viewer did not start on {LOCALHOST}:{web_port} (is the port "
                f"taken by another program?):\n{tail}"
            )
        time.sleep(0.05)
    log.close()
    url = f"http://{LOCALHOST}:{web_port}/?url={quote(grpc_url, safe='')}"
    print(f"rerun: open {url}", file=sys.stderr, flush=True)
    return proc


def _rerun_binary() -> str:
    # the native binary itself, not the `rerun` Python shim: terminating the shim would orphan it
    if "RERUN_CLI_PATH" in os.environ:
        return os.environ["RERUN_CLI_PATH"]
    import rerun_cli

    exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
    if exe.exists():
        return str(exe)
    found = shutil.which("rerun")
    if found is None:
        raise RuntimeError("the rerun CLI (rerun-sdk's rerun_cli) is not installed")
    return found


def _listening(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex((LOCALHOST, port)) == 0


def _path(*parts: str) -> str:
    return "/".join(rr.escape_entity_path_part(p) for p in parts)


# each gauge kind's series under plots/gauges/<name>/ (RerunLogger._log_samples), with their units
GAUGE_SERIES = {
    GaugeKind.LEVEL: (("level", "m"), ("depth", "m"), ("speed", "m/s")),
    GaugeKind.POINT: (("pressure", "Pa"), ("speed", "m/s")),
}


def _structures(metadata: RunMetadata) -> list[str]:
    """The names of the run's static structures (surfaces of kind "structure"), in surface order."""
    return [s.name for s in metadata.surfaces if s.kind == SurfaceKind.STRUCTURE]


def _has_bodies(metadata: RunMetadata) -> bool:
    """Whether the run has dynamic bodies, whose contacts load the surfaces (plots/contact_force)."""
    return any(s.kind == SurfaceKind.BODY for s in metadata.surfaces)


def blueprint(metadata: RunMetadata) -> rrb.Blueprint:
    """The layout a recording opens with: the scene beside the run's plots (impulse per surface,
    kinetic energy, the energy budget, max speed, particles) and, where the scene has them, what it
    measured: the force history of each structure (the water's, and the bodies' contacts: debris
    impact) and the gauges, their levels and their pressures in views of their own (one unit a view)."""
    plots = [
        rrb.TimeSeriesView(origin="/plots/impulse", name="impulse per surface (N s per frame)"),
        rrb.TimeSeriesView(origin="/plots/stats/kinetic_energy", name="kinetic energy (J)"),
        rrb.TimeSeriesView(origin="/plots/energy", name="work on the fluid since t = 0 (J)"),
        rrb.TimeSeriesView(origin="/plots/stats/max_speed", name="max speed (m/s)"),
        rrb.TimeSeriesView(
            origin="/plots/stats",
            contents=["/plots/stats/particles", "/plots/stats/lost"],
            name="particles",
        ),
    ]
    measured = []
    structures = _structures(metadata)
    if structures:
        kinds = ("force", "contact_force") if _has_bodies(metadata) else ("force",)
        forces = [f"/{_path('plots', kind, n)}" for kind in kinds for n in structures]
        measured.append(
            rrb.TimeSeriesView(origin="/plots", contents=forces, name="force on the structures (N)")
        )
    gauges = [(g.name, g.kind) for g in metadata.gauges]
    for kind, key, title in (
        (GaugeKind.LEVEL, "level", "gauges: water level (m)"),
        (GaugeKind.POINT, "pressure", "gauges: pressure (Pa)"),
    ):
        paths = [
            f"/{_path('plots', 'gauges', n, key)}"
            for n, k in gauges
            if (k == GaugeKind.LEVEL) == (kind == GaugeKind.LEVEL)
        ]
        if paths:
            measured.append(rrb.TimeSeriesView(origin="/plots/gauges", contents=paths, name=title))
    columns = [rrb.Spatial3DView(origin="/world", name="scene"), rrb.Vertical(*plots)]
    if measured:
        columns.append(rrb.Vertical(*measured))
    return rrb.Blueprint(
        rrb.Horizontal(*columns, column_shares=[3, 2, 2] if measured else [3, 2]),
        rrb.TimePanel(timeline="sim_time"),
    )


def _mesh3d(mesh: trimesh.Trimesh, colour: tuple[int, int, int]) -> rr.Mesh3D:
    # split vertices at sharp edges: shared corner vertices would give boxes blurred, rounded shading,
    # while a fine terrain keeps its smooth normals
    shaded = mesh.smooth_shaded
    return rr.Mesh3D(
        vertex_positions=shaded.vertices,
        triangle_indices=shaded.faces,
        vertex_normals=shaded.vertex_normals,
        albedo_factor=colour,
    )


def _box_edges(lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    bottom = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0], [x0, y0, z0]])
    top = bottom.copy()
    top[:, 2] = z1
    verticals = [np.array([bottom[k], top[k]]) for k in range(4)]
    return [bottom, top, *verticals]


class RerunLogger:
    """Logs one run to a stream: the static scene on construction, then log_frame() per frame."""

    def __init__(self, sink: RerunSink, *, metadata: RunMetadata, meshes: dict[str, trimesh.Trimesh]) -> None:
        self.sink = sink
        self.stream = sink.stream
        d = metadata.derived
        self.r = float(d["r"])
        self.v_max = float(d["v_max"])
        # contact arrows on one fixed scale for the whole run: a full-speed impact (dynamic pressure
        # rho0 v_max^2) on one h x h cell for one frame interval is drawn h long
        interval = float(metadata.time.frame_interval)
        self.h = float(d["h"])
        self.j_ref = max(float(d["rho0"]) * self.v_max**2 * self.h**2 * interval, 1e-30)
        self.surfaces = {s.id: s.name for s in metadata.surfaces}
        self._impulse_paths = {i: _path("plots", "impulse", n) for i, n in self.surfaces.items()}
        self._body_paths: dict[str, str] = {}
        self._gauges = [(g.name, g.kind) for g in metadata.gauges]
        self._log_static(metadata, meshes)

    def _log_static(self, metadata: RunMetadata, meshes: dict[str, trimesh.Trimesh]) -> None:
        s = self.stream
        s.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        kinds = {x.name: x.kind.name.lower() for x in metadata.surfaces}
        for name, mesh in meshes.items():
            kind = kinds.get(name, "structure")
            if kind == "terrain":
                s.log("world/terrain", _mesh3d(mesh, TERRAIN_COLOUR), static=True)
            elif kind == "body":
                # the mesh is in the body frame; the per-frame Transform3D on the same entity places it
                path = _path("world", "bodies", name)
                self._body_paths[name] = path
                s.log(path, _mesh3d(mesh, BODY_COLOUR), static=True)
            elif kind == "wavemaker":
                # the paddle at rest; the per-frame Transform3D on the same entity moves it
                s.log(_path("world", "wavemakers", name), _mesh3d(mesh, WAVEMAKER_COLOUR), static=True)
            else:
                s.log(_path("world", "structures", name), _mesh3d(mesh, STRUCTURE_COLOUR), static=True)
        dom = metadata.domain
        lo, hi = np.asarray(dom.min, float), np.asarray(dom.max, float)
        # the domain is drawn either way; "walls" only when it is closed (sides and floor reflect)
        path = "world/walls" if dom.walls else "world/domain"
        s.log(path, rr.LineStrips3D(_box_edges(lo, hi), colors=WALL_COLOUR, radii=0.5 * self.r), static=True)
        # contact class id = surface id: the selection panel names the surface of every arrow
        s.log(
            "world/contacts",
            rr.AnnotationContext([rr.AnnotationInfo(id=i, label=n) for i, n in self.surfaces.items()]),
            static=True,
        )
        for i, n in self.surfaces.items():
            s.log(self._impulse_paths[i], rr.SeriesLines(names=f"{n} |J| (N s)"), static=True)
        for key, label in (
            ("kinetic_energy", "kinetic energy (J)"),
            ("particles", "particles"),
            ("lost", "particles lost"),
            ("entered", "particles entered"),
            ("max_speed", "max speed (m/s)"),
        ):
            s.log(f"plots/stats/{key}", rr.SeriesLines(names=label), static=True)
        # the energy budget (sim.energy): the work each mechanism did on the fluid since t = 0
        for key in ENERGY_WORK:
            s.log(f"plots/energy/{key}", rr.SeriesLines(names=f"{key[5:]} (J)"), static=True)
        # the measured series' legends: a force history per structure, a gauge's readings
        bodies = _has_bodies(metadata)
        for name in _structures(metadata):
            s.log(_path("plots", "force", name), rr.SeriesLines(names=f"{name} |F| (N)"), static=True)
            if bodies:
                contact = f"{name} |F| of the bodies' contacts (N)"
                s.log(_path("plots", "contact_force", name), rr.SeriesLines(names=contact), static=True)
        for name, kind in self._gauges:
            for key, unit in GAUGE_SERIES[GaugeKind.LEVEL if kind == GaugeKind.LEVEL else GaugeKind.POINT]:
                s.log(
                    _path("plots", "gauges", name, key),
                    rr.SeriesLines(names=f"{name} {key} ({unit})"),
                    static=True,
                )
        s.send_blueprint(blueprint(metadata))

    def log_frame(self, frame: Frame) -> None:
        s = self.stream
        s.set_time("frame", sequence=int(frame.index))
        s.set_time("sim_time", duration=float(frame.time))

        f = frame.fluid
        speed = np.linalg.norm(f.v, axis=1) if f.n else np.zeros(0)
        # density, pressure, speed and id ride along as per-instance components of the same entity,
        # so clicking a particle shows them in the selection panel
        s.log(
            "world/fluid",
            rr.Points3D(f.x, radii=self.r, colors=turbo(speed / self.v_max)),
            rr.DynamicArchetype(
                "Fluid",
                components={
                    "density": rr.components.ScalarBatch(f.rho),
                    "pressure": rr.components.ScalarBatch(f.p),
                    "speed": rr.components.ScalarBatch(speed),
                    "id": f.ids.astype(np.int64),
                },
            ),
        )

        c = frame.contacts
        mag = np.linalg.norm(c.impulse, axis=1) if c.n else np.zeros(0)
        vec = c.impulse * (self.h / self.j_ref)
        # the arrow ends at the contact point and points the way the fluid pushed: starting at the point
        # it would run inside the solid, hidden by the mesh.
        # logged even when empty, else the viewer would keep showing the last frame's arrows
        s.log(
            "world/contacts",
            rr.Arrows3D(
                origins=c.point - vec,
                vectors=vec,
                colors=turbo(mag / self.j_ref),
                radii=0.25 * self.r,
                class_ids=c.surface.astype(np.uint16),
                show_labels=False,
            ),
            rr.DynamicArchetype(
                "Contact",
                components={
                    "impulse": rr.components.ScalarBatch(mag),
                    "contacts": c.count.astype(np.int64),
                    "face": c.face.astype(np.int64),
                },
            ),
        )

        b = frame.bodies
        for k, name in enumerate(b.names):
            path = self._body_paths.get(name) or _path("world", "bodies", name)
            pose = rr.Transform3D(translation=b.position[k], quaternion=rr.Quaternion(xyzw=b.quaternion[k]))
            s.log(path, pose)

        if frame.wavemakers is not None:
            for k, name in enumerate(frame.wavemakers.names):
                s.log(
                    _path("world", "wavemakers", name),
                    rr.Transform3D(translation=frame.wavemakers.position[k]),
                )
                s.log(_path("plots", "wavemakers", name), rr.Scalars(float(frame.wavemakers.position[k, 0])))

        # the magnitude of the net impulse each surface took this frame: force times the frame interval
        nsurf = max(self.surfaces, default=-1) + 1
        totals = np.linalg.norm(c.total_by_surface(nsurf), axis=1)
        for i, path in self._impulse_paths.items():
            s.log(path, rr.Scalars(totals[i]))
        self._log_samples(frame)
        st = frame.stats
        s.log("plots/stats/kinetic_energy", rr.Scalars(st.kinetic_energy))
        s.log("plots/stats/particles", rr.Scalars(st.particles))
        s.log("plots/stats/lost", rr.Scalars(st.lost))
        s.log("plots/stats/entered", rr.Scalars(st.entered))
        s.log("plots/stats/max_speed", rr.Scalars(st.max_speed))
        for key in ENERGY_WORK:
            value = float(getattr(st, key))
            if math.isfinite(value):  # NaN: a recording from before the budget
                s.log(f"plots/energy/{key}", rr.Scalars(value))

    def _log_samples(self, frame: Frame) -> None:
        """The frame's gauge samples and force history as plots at their own times (columns: one
        call per series, not one per sample): plots/gauges/<name>/{level, depth, speed} or
        {pressure, speed}, plots/force/<surface> (|fluid force|, N) and plots/contact_force/<surface>
        (|the bodies' contact force|, N, for the surfaces some body touched)."""
        s = self.stream
        g = frame.gauges
        if g is not None and g.n:
            speed = np.linalg.norm(g.velocity, axis=1)
            for i, (name, kind) in enumerate(self._gauges):
                rows = g.gauge == i
                if not rows.any():
                    continue
                index = [rr.TimeColumn("sim_time", duration=g.t[rows])]
                series = (
                    {"level": g.level, "depth": g.depth}
                    if kind == GaugeKind.LEVEL
                    else {"pressure": g.pressure}
                )
                series["speed"] = speed
                for key, values in series.items():
                    s.send_columns(
                        _path("plots", "gauges", name, key),
                        indexes=index,
                        columns=rr.Scalars.columns(scalars=values[rows]),
                    )
        fl = frame.forces
        if fl is not None and fl.n:
            index = [rr.TimeColumn("sim_time", duration=fl.t)]
            force = np.linalg.norm(fl.force, axis=2)
            contact = np.linalg.norm(fl.contact, axis=2)
            for i, name in self.surfaces.items():
                if i >= force.shape[1]:
                    continue
                s.send_columns(
                    _path("plots", "force", name),
                    indexes=index,
                    columns=rr.Scalars.columns(scalars=force[:, i]),
                )
                if contact[:, i].any():
                    s.send_columns(
                        _path("plots", "contact_force", name),
                        indexes=index,
                        columns=rr.Scalars.columns(scalars=contact[:, i]),
                    )

    def close(self) -> None:
        """Flush everything logged, close the sink (writing an rrd's footer) and stop a web viewer."""
        self.sink.close()
