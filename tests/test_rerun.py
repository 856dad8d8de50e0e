"""Rerun logging: a tiny run saved to an rrd the rerun CLI verifies and read back; serve stays local."""

import ipaddress
import re
import socket
import struct
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from scenes import box_table, scene_tables

from tsim.record.metadata import RunMetadata
from tsim.record.rerun_log import RerunLogger, open_stream, turbo
from tsim.sim.scene import parse_scene
from tsim.sim.solver import Simulation

RERUN = Path(sys.executable).parent / "rerun"
NFRAMES = 3


def _scene():
    # every entity kind: walls, fluid, a static structure the water reaches and a dynamic body
    return parse_scene(
        scene_tables(
            "rr",
            duration=(NFRAMES - 1) / 50,
            spacing=0.04,
            domain=((0, 0, 0), (0.4, 0.2, 0.3)),
            water=[((0, 0, 0), (0.2, 0.2, 0.15))],
            structure=[box_table("pier", (0.3, 0.05, 0.0), (0.36, 0.11, 0.1))],
            body=[box_table("crate", (0.25, 0.06, 0.0), (0.29, 0.1, 0.04), mass=0.05)],
            gauge=[{"name": "G1", "at": [0.1, 0.1]}, {"name": "P1", "at": [0.1, 0.1, 0.05], "rate": 200}],
        )
    )


@pytest.fixture()
def strict():
    # bad data makes rerun warn and drop it by default; in the tests it must raise
    before = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(before)


@pytest.fixture(scope="module")
def run():
    with Simulation(_scene()) as sim:
        metadata, meshes = RunMetadata.of(sim.metadata()), sim.surface_meshes()
        frames = list(sim.frames())
    assert len(frames) == NFRAMES
    return metadata, meshes, frames


@pytest.fixture()
def rrd(run, strict, tmp_path):
    metadata, meshes, frames = run
    path = tmp_path / "x.rrd"
    logger = RerunLogger(open_stream("save", name="rr", rrd_path=path), metadata=metadata, meshes=meshes)
    for f in frames:
        logger.log_frame(f)
    logger.close()
    return path


def _chunks(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for ch in rr.chunk.RrdReader(path).stream():
        out.setdefault(ch.entity_path, []).append(ch)
    return out


def test_rrd_verifies(rrd) -> None:
    res = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr


def test_rrd_holds_scene_frames_and_timelines(rrd, run) -> None:
    metadata, _, frames = run
    chunks = _chunks(rrd)
    static = {e for e, cs in chunks.items() if all(c.is_static for c in cs)}
    assert {
        "/world",
        "/world/terrain" if "terrain" in chunks else "/world/structures/pier",
        "/world/walls",
    } <= static
    names = {s.name for s in metadata.surfaces}
    temporal = {
        "/world/fluid",
        "/world/contacts",
        "/world/bodies/crate",
        "/plots/stats/kinetic_energy",
        "/plots/stats/particles",
        "/plots/stats/max_speed",
        *(f"/plots/impulse/{n}" for n in names),
    }
    assert temporal <= set(chunks)
    for e in temporal:
        timed = [c for c in chunks[e] if not c.is_static]
        assert sum(c.num_rows for c in timed) == NFRAMES, e
        assert all({"frame", "sim_time"} <= set(c.timeline_names) for c in timed), e
    # the body's mesh is static in its own frame, its pose moves per frame on the same entity
    assert any(c.is_static for c in chunks["/world/bodies/crate"])

    # density and pressure ride along with the points, one value per particle
    rb = next(c for c in chunks["/world/fluid"] if not c.is_static).to_record_batch()
    assert {"Points3D:positions", "Fluid:density", "Fluid:pressure"} <= set(rb.schema.names)
    n = len(rb.column("Points3D:positions")[0])
    assert n == frames[0].fluid.n
    assert len(rb.column("Fluid:density")[0]) == len(rb.column("Fluid:pressure")[0]) == n

    # the impulse plot is the magnitude of each surface's net impulse of the frame, on both timelines
    walls = [s.id for s in metadata.surfaces if s.name == "walls"][0]
    rb = next(c for c in chunks["/plots/impulse/walls"] if not c.is_static).to_record_batch()
    got = np.array([v[0] for v in rb.column("Scalars:scalars").to_pylist()])
    want = [np.linalg.norm(f.contacts.total_by_surface(len(metadata.surfaces))[walls]) for f in frames]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert rb.column("frame").to_pylist() == [f.index for f in frames]
    sim_ns = rb.column("sim_time").cast("int64").to_pylist()
    np.testing.assert_allclose(np.array(sim_ns) * 1e-9, [f.time for f in frames], atol=1e-9)


def test_save_needs_a_path() -> None:
    with pytest.raises(ValueError, match="rrd_path"):
        open_stream("save", name="x")


def test_turbo_runs_dark_blue_to_dark_red_and_clips() -> None:
    c = turbo(np.array([-1.0, 0.0, 0.5, 1.0, 2.0, np.nan]))
    assert c.dtype == np.uint8 and c.shape == (6, 3)
    assert (c[0] == c[1]).all() and (c[3] == c[4]).all()
    assert c[1, 2] > c[1, 0] and c[3, 0] > c[3, 2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listeners(port: int) -> list[ipaddress._BaseAddress]:
    """Addresses something listens on at `port`, from /proc/net/tcp{,6} (hex, native-endian words)."""
    out = []
    for table, width in (("/proc/net/tcp", 4), ("/proc/net/tcp6", 16)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.split(":")
            if state != "0A" or int(p, 16) != port:  # 0A: LISTEN
                continue
            words = [int(addr[i : i + 8], 16) for i in range(0, len(addr), 8)]
            raw = b"".join(struct.pack("=I", w) for w in words)
            assert len(raw) == width
            out.append(ipaddress.ip_address(raw))
    return out


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="reads listening sockets from /proc")
def test_serve_listens_on_localhost_only(run, strict, capsys) -> None:
    metadata, meshes, frames = run
    grpc_port, web_port = _free_port(), _free_port()
    sink = open_stream("serve", name="rr", grpc_port=grpc_port, web_port=web_port)
    logger = RerunLogger(sink, metadata=metadata, meshes=meshes)
    try:
        url = re.search(r"http://\S+", capsys.readouterr().err).group(0)
        assert url.startswith(
            f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc_port}"
        )
        for port in (grpc_port, web_port):
            addrs = _listeners(port)
            assert addrs and all(a.is_loopback for a in addrs), (port, addrs)
        with urllib.request.urlopen(url, timeout=10) as page:
            assert page.status == 200
        logger.log_frame(frames[-1])
    finally:
        logger.close()
    deadline = time.monotonic() + 10
    while (_listeners(grpc_port) or _listeners(web_port)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _listeners(grpc_port) and not _listeners(web_port)


def test_gauges_and_forces_are_plots_at_their_sample_times(rrd, run) -> None:
    # every gauge sample and force sample is a row on sim_time at its own time (not the frame's)
    metadata, _, frames = run
    chunks = _chunks(rrd)

    def series(entity: str) -> tuple[np.ndarray, np.ndarray]:
        rbs = [c.to_record_batch() for c in chunks[entity] if not c.is_static]
        t = np.concatenate([np.array(rb.column("sim_time").cast("int64").to_pylist()) * 1e-9 for rb in rbs])
        v = np.concatenate([[x[0] for x in rb.column("Scalars:scalars").to_pylist()] for rb in rbs])
        return t, v

    names = [g.name for g in metadata.gauges]
    for name, key, field in (("G1", "depth", "depth"), ("P1", "pressure", "pressure")):
        i = names.index(name)
        want_t = np.concatenate([f.gauges.t[f.gauges.gauge == i] for f in frames])
        want_v = np.concatenate([getattr(f.gauges, field)[f.gauges.gauge == i] for f in frames])
        t, v = series(f"/plots/gauges/{name}/{key}")
        np.testing.assert_allclose(t, want_t, atol=1e-9)
        np.testing.assert_allclose(v, want_v, rtol=1e-12)
    walls = [s.id for s in metadata.surfaces if s.name == "walls"][0]
    t, v = series("/plots/force/walls")
    want = np.concatenate([np.linalg.norm(f.forces.force[:, walls], axis=1) for f in frames])
    assert len(t) == sum(f.forces.n for f in frames) > len(frames)
    np.testing.assert_allclose(v, want, rtol=1e-12)


def _views(path: Path) -> dict[str, tuple[str, str, list[str]]]:
    """The blueprint saved in an rrd, read back: per view's name, its class, origin and contents."""
    reader = rr.chunk.RrdReader(path)
    (store,) = reader.blueprints()
    props: dict[str, dict] = {}
    for ch in reader.stream(store=store):
        rb = ch.to_record_batch()
        for col in rb.schema.names:
            if col.startswith(("ViewBlueprint:", "ViewContents:")):
                props.setdefault(ch.entity_path.removesuffix("/ViewContents"), {})[col] = rb.column(col)[0]
    out = {}
    for p in props.values():
        if "ViewBlueprint:display_name" in p:
            name = p["ViewBlueprint:display_name"].as_py()[0]
            query = p.get("ViewContents:query")
            out[name] = (
                p["ViewBlueprint:class_identifier"].as_py()[0],
                p["ViewBlueprint:space_origin"].as_py()[0],
                query.as_py() if query is not None else [],
            )
    return out


def test_the_layout_shows_the_structures_forces_and_the_gauges(rrd, run) -> None:
    # the scene (a structure, a body, a level gauge and a point gauge): the force history of the
    # structure (the water's and the body's contacts), the level gauge's level, the point gauge's
    # pressure, each a time-series view on the entities _log_samples sends
    views = _views(rrd)
    assert views["scene"][:2] == ("3D", "/world")
    assert views["force on the structures (N)"] == (
        "TimeSeries",
        "/plots",
        ["/plots/force/pier", "/plots/contact_force/pier"],
    )
    assert views["gauges: water level (m)"] == ("TimeSeries", "/plots/gauges", ["/plots/gauges/G1/level"])
    assert views["gauges: pressure (Pa)"] == ("TimeSeries", "/plots/gauges", ["/plots/gauges/P1/pressure"])
    # and those entities hold the samples (a view on a path nothing is logged to would be empty)
    chunks = _chunks(rrd)
    for path in ("/plots/force/pier", "/plots/gauges/G1/level", "/plots/gauges/P1/pressure"):
        assert sum(c.num_rows for c in chunks[path] if not c.is_static) > 0, path
    # the four plots the layout has always had are still there
    assert {
        "impulse per surface (N s per frame)",
        "kinetic energy (J)",
        "max speed (m/s)",
        "particles",
    } <= set(views)


def test_a_scene_without_structures_or_gauges_gets_no_such_views(strict, tmp_path) -> None:
    # a tank: walls and water only (no frame logged: the layout is sent with the static scene)
    tables = scene_tables(
        "bare",
        duration=0.02,
        spacing=0.04,
        domain=((0, 0, 0), (0.4, 0.2, 0.3)),
        water=[((0, 0, 0), (0.2, 0.2, 0.15))],
    )
    with Simulation(parse_scene(tables)) as sim:
        metadata, meshes = RunMetadata.of(sim.metadata()), sim.surface_meshes()
    path = tmp_path / "bare.rrd"
    RerunLogger(open_stream("save", name="bare", rrd_path=path), metadata=metadata, meshes=meshes).close()
    views = _views(path)
    assert "scene" in views and "kinetic energy (J)" in views
    assert not [n for n in views if "structures" in n or "gauges" in n], views
    assert not [q for _, _, qs in views.values() for q in qs if "/force/" in q or "/gauges/" in q]
