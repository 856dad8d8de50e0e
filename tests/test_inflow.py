"""Inflow from a shallow-water model ([[inflow]]): water entering through an open face at the depth
and velocity of a series, the particle count balanced, the recording and the resume, bad input."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scenes import scene_tables, write_scene
from test_resume import _only_the_resumes_differ, _record_until, _tsim

from tsim.record.reader import RecordingError, RecordingWarning, RunReader
from tsim.sim.inflow import ROW_PITCH, Inflow, InflowSeries
from tsim.sim.scene import SceneError, load_scene, parse_scene, scene_to_dict
from tsim.sim.solver import Simulation
from tsim.sim.sph.rows import grown_rows

SPACING = 0.01
OPEN_X = ["y-", "y+", "floor"]  # walls: the x- face (the inflow) and x+ (the outfall) open


def _channel(name: str, inflow: dict, *, length=1.0, width=0.1, duration=0.5, fps=20, **tables) -> dict:
    """A dry flat channel along x: inflow at x-, open at x+, floor and sides walled."""
    return {
        "run": {"name": name, "duration": duration, "fps": fps},
        "fluid": {"spacing": SPACING},
        "domain": {"min": [0, 0, 0], "max": [length, width, 0.15], "walls": OPEN_X},
        "inflow": [{"face": "x-", **inflow}],
        **tables,
    }


def _series(path: Path, rows: list[tuple[float, float, float]], header: str = "t,h,u") -> Path:
    path.write_text("# an offshore gauge\n" + header + "\n" + "".join(f"{t},{h},{u}\n" for t, h, u in rows))
    return path


def _balanced(sim: Simulation, frame) -> None:
    """Every particle created or removed is counted: alive = initial + entered - lost, the ids
    unique, and the entered ones numbered on after the initial ones."""
    s = frame.stats
    assert s.particles == sim.initial_particles + s.entered - s.lost
    assert sim.next_id == sim.initial_particles + s.entered
    if frame.fluid is not None:
        ids = frame.fluid.ids
        assert np.unique(ids).size == ids.size == s.particles
        assert ids.max(initial=-1) < sim.next_id


# ---------------------------------------------------------------------------- steady flow
def test_a_constant_inflow_reaches_its_depth_and_flux_downstream() -> None:
    # h = 0.04 m, u = 1 m/s: Froude 1.6, a supercritical flow, whose depth and velocity the face
    # alone sets (a subcritical one, u < sqrt(g h), takes its depth from the outfall: docs/scene.md). A
    # dry 1 m channel (5 particle rows deep, ~5,000 particles once full): the front has passed the
    # gauges by 1 s; their readings over the last half second, downstream of the buffer zone
    h, u, width = 0.04, 1.0, 0.1
    gauges = [{"name": f"g{x}", "at": [x, width / 2]} for x in (0.25, 0.5)]
    scene = parse_scene(_channel("channel", {"depth": h, "velocity": u}, duration=2.0, gauge=gauges))
    depth, flux = {0: [], 1: []}, {0: [], 1: []}
    with Simulation(scene, threads=1) as sim:
        for frame in sim.frames(outputs=("gauges",)):
            _balanced(sim, frame)
            g = frame.gauges
            for k in np.flatnonzero(g.t >= 1.5):
                depth[int(g.gauge[k])].append(g.depth[k])
                flux[int(g.gauge[k])].append(g.depth[k] * g.velocity[k, 0])
        last = frame.stats
        assert last.entered > 10_000 and last.lost > 4_000  # it flowed through, in and out
        # the water that entered is the flux h u W over the run, to within one layer of particles
        vp = sim.params.mass / sim.params.rho0
        layer = sim.world.inflows[0].layer_count(h, 0)
        volume, _ = sim.checkpoint().inflow[0]
        assert last.entered * vp + volume == pytest.approx(h * u * width * sim.time, rel=1e-9)
        assert volume < layer * vp
    for k in (0, 1):
        # 5%: the brief's. Measured +2.2% to +2.8% depth and flux: a level gauge reads twice the
        # column's mean height, and five rows with the lowest a particle radius off the bed (not
        # half a row) put it 1% high; the velocity is u to 0.3%
        assert np.mean(depth[k]) == pytest.approx(h, rel=0.05)
        assert np.mean(flux[k]) == pytest.approx(h * u, rel=0.05)


# ---------------------------------------------------------------------------- the series
def _entered(tmp_path: Path, rows, name: str, duration: float = 0.2) -> tuple[int, Simulation]:
    csv = _series(tmp_path / f"{name}.csv", rows)
    scene = parse_scene(_channel(name, {"series": str(csv)}, length=0.3, duration=duration))
    with Simulation(scene, threads=1) as sim:
        for frame in sim.frames(outputs=()):
            _balanced(sim, frame)
        return frame.stats.entered, sim


def test_a_series_drives_the_emission_rate(tmp_path: Path) -> None:
    h = 0.04
    slow, sim = _entered(tmp_path, [(0.0, h, 0.25), (10.0, h, 0.25)], "slow")
    fast, _ = _entered(tmp_path, [(0.0, h, 0.5), (10.0, h, 0.5)], "fast")
    layer = sim.world.inflows[0].layer_count(h, 0)
    assert slow > 5 * layer
    # doubling u doubles what enters in the same time, to within one layer: each run holds back
    # less than a layer's volume, the slow run's doubled less than two, and the counts are whole
    # layers (every layer of this face has the same count)
    assert sim.world.inflows[0].layer_count(h, 1) == layer
    assert 0 <= fast - 2 * slow <= layer


def test_the_entered_volume_follows_the_series_integral(tmp_path: Path) -> None:
    # a rising then falling series (h and u linear between its rows): what entered plus what the
    # inflow holds back is the integral of h u W over the run, to round-off (each step's middle
    # value is summed: exact for a product of two linear functions up to dt^3 h'' u'' per step)
    rows = [(0.0, 0.03, 0.1), (0.1, 0.05, 0.6), (0.25, 0.02, 0.2)]
    entered, sim = _entered(tmp_path, rows, "ramp", duration=0.3)
    t = np.linspace(0.0, sim.time, 200_001)
    series = InflowSeries.read(tmp_path / "ramp.csv")
    q = np.array([np.prod(series.at(s)) for s in t]) * 0.1
    integral = float(np.sum(0.5 * (q[1:] + q[:-1]) * np.diff(t)))
    volume, layers = sim.checkpoint().inflow[0]
    vp = sim.params.mass / sim.params.rho0
    # 1e-4: the trapezoid's error on 2e5 intervals (the series' kinks land between its nodes)
    assert entered * vp + volume == pytest.approx(integral, rel=1e-4)
    assert layers >= 20 and volume >= 0.0


@pytest.mark.parametrize("kernel", ["wendland", "paper"])
def test_two_inflows_on_other_faces(kernel: str) -> None:
    # through y- and x+ at once, on parts of the faces, into a dry basin open all round: each
    # brings its own water in along its normal, the ids stay unique and the count balances
    tables = {
        "run": {"name": "two", "duration": 0.3, "fps": 20},
        "fluid": {"spacing": 0.02, "kernel": kernel},
        "domain": {"min": [0, 0, 0], "max": [0.6, 0.6, 0.3], "walls": ["floor"]},
        "inflow": [
            {"face": "y-", "depth": 0.06, "velocity": 0.5, "x": [0.3, 0.5]},
            {"face": "x+", "depth": 0.08, "velocity": 0.4, "y": [0.1, 0.3], "bed": 0.0},
        ],
    }
    with Simulation(parse_scene(tables), threads=1) as sim:
        for frame in sim.frames():
            _balanced(sim, frame)
        f = frame.fluid
        assert frame.stats.entered > 100 and sim.initial_particles == 0
        for inflow, h, u in zip(sim.world.inflows, (0.06, 0.08), (0.5, 0.4), strict=True):
            # the zone's water moves at u along the inward normal, and has gone on beyond it
            zone = inflow.zone(f.x, h)
            assert zone.sum() > 20 and np.array_equal(f.v[zone], np.tile(u * inflow.inward, (zone.sum(), 1)))
            inside = inflow.inward[inflow.axis] * (f.x[:, inflow.axis] - inflow.plane)  # from the face
            assert np.any(inside[~zone] > 5 * inflow.depth)


def test_a_layer_is_the_lattice_fitted_to_the_face() -> None:
    r = 0.5 * SPACING
    series = InflowSeries.constant(0.05, 1.0)
    f = Inflow(0, "y+", 0.5, (0.1, 0.3), 0.02, series, r, 2 * SPACING, closed_ends=(False, True))
    vp = SPACING**3 / math.sqrt(2.0)
    for h in (0.013, 0.05, 0.0731):
        for parity in (0, 1):
            layer = f.layer(h, parity)
            assert layer.n == f.layer_count(h, parity)
            # inside the span (r off its closed end) and between the bed (r off it) and the level
            assert np.all((layer.eta > 0.1) & (layer.eta <= 0.3 - r + 1e-12))
            assert np.all((layer.z >= 0.02 + r - 1e-12) & (layer.z < 0.02 + h))
        # two layers hold the lattice's volume of a slab two layer pitches (a spacing) thick, to
        # within the fit's rounding of the rows and columns (half a pitch over the depth, the span)
        both = f.layer_count(h, 0) + f.layer_count(h, 1)
        assert both * vp == pytest.approx(0.2 * h * SPACING, rel=0.5 * ROW_PITCH * r / h + 0.03)
    # the x = 0.5 face of y+: the layer lies inside it, moving along -y
    x = f.place(f.layer(0.05, 0), 0.003)
    assert np.all(x[:, 1] == 0.5 - 0.003) and f.inward.tolist() == [0.0, -1.0, 0.0]
    assert f.zone(x, 0.05).all() and not f.zone(x + [0, -2 * SPACING, 0], 0.05).any()
    assert not f.zone(x, 0.02).all()  # the particles above bed + h(t) are not the zone's


def test_arrays_grow_keeping_their_rows_and_reusing_their_room() -> None:
    a = np.arange(12.0).reshape(6, 2)
    b = grown_rows(a, 8)  # a new array with room to spare
    assert b.shape == (8, 2) and np.array_equal(b[:6], a) and not b[6:].any()
    assert b.base.shape[0] > 8
    b[:] = 7.0
    c = grown_rows(b[:5], 9)  # a shrunk view grows back into the same memory, the new rows zero
    assert c.base is b.base and np.all(c[:5] == 7.0) and not c[5:].any()


# ---------------------------------------------------------------------------- recording, resume
RESUME = {
    "run": {"name": "inflow", "duration": 0.6, "fps": 50, "checkpoint_every": 4},
    "fluid": {"spacing": 0.02},
    "domain": {"min": [0, 0, 0], "max": [0.6, 0.2, 0.3], "walls": ["x-", "y-", "y+", "floor"]},
    "water": [{"min": [0.3, 0, 0], "max": [0.6, 0.2, 0.06]}],
    "structure": [{"name": "block", "min": [0.45, 0.05, 0], "max": [0.5, 0.15, 0.1]}],
    # enters through x+ over half the width, flows at the block and back out over the zone
    "inflow": [{"face": "x+", "series": "offshore.csv", "y": [0.05, 0.15]}],
    "gauge": [{"name": "level", "at": [0.3, 0.1]}],
}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("inflow")
    _series(folder / "offshore.csv", [(0.0, 0.06, 0.2), (0.3, 0.1, 0.6), (0.6, 0.08, 0.3)])
    scene = write_scene(folder, RESUME, "inflow.toml")
    out = folder / "unbroken.mcap"
    _tsim("record", str(scene), "-o", str(out), "--rerun", "off", "-q", "--threads", "1")
    return scene, out


def test_a_recorded_inflow_counts_what_entered(recorded) -> None:
    _, out = recorded
    with RunReader(out) as r:
        n0 = r.metadata.particles
        (desc,) = r.metadata.inflows
        assert desc["face"] == "x+" and desc["span"] == [0.05, 0.15] and desc["rows"] == 3
        frames = list(r.frames())
        assert frames[-1].stats.entered > 0 and frames[0].stats.entered == 0
        for f in frames:
            s = f.stats
            assert s.particles == n0 + s.entered - s.lost == f.fluid.n
            assert np.unique(f.fluid.ids).size == f.fluid.n and f.fluid.ids.max() < n0 + s.entered
        cp = r.checkpoint(r.checkpoint_times()[-1])
        assert cp.next_id == n0 + cp.entered and len(cp.inflow) == 1


def test_an_inflow_killed_and_resumed_is_the_unbroken_run(recorded, tmp_path: Path) -> None:
    scene, full = recorded
    out = tmp_path / "killed.mcap"
    _record_until(scene, out, 14)  # killed between the checkpoints of frames 12 and 16
    with pytest.warns(RecordingWarning, match="unfinished"), RunReader(out) as r:
        assert r.checkpoint(r.checkpoint_times()[-1]).entered > 0  # the inflow was running
    _tsim("record", "--resume", str(out), "--rerun", "off", "-q", "--threads", "1")
    _only_the_resumes_differ(full, out)


def test_a_recording_without_the_entered_count_reads_as_none_entered(recorded, tmp_path: Path) -> None:
    # recordings from before [[inflow]]: /stats without `entered`, a checkpoint without the
    # inflows' state
    import forge

    _, full = recorded
    rec = forge.load(full)
    for msg in rec.on("/stats"):
        forge.edit_json(msg, lambda d: d.pop("entered"))
    for msg in rec.on("/checkpoint"):
        forge.edit_json(msg, lambda d: [d.pop(k) for k in ("entered", "next_id", "inflow")])
    path = forge.save(rec, tmp_path / "old.mcap")
    with RunReader(path) as r:
        assert all(f.stats.entered == 0 for f in r.frames())
        cp = r.checkpoint(r.checkpoint_times()[-1])
        assert cp.entered == 0 and cp.next_id is None and cp.inflow == ()


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda c: c.update(inflow={"volume": 1.0}), "inflow"),
        (lambda c: c.update(inflow=[{"volume": -1.0, "layers": 2}]), r"inflow\[0\]\.volume"),
        (lambda c: c.update(inflow=[{"volume": 0.0, "layers": 1.5}]), r"inflow\[0\]\.layers"),
        (lambda c: c.update(entered=-1), "entered"),
        (lambda c: c.update(next_id="7"), "next_id"),
    ],
)
def test_a_forged_inflow_checkpoint_is_refused_by_name(recorded, tmp_path: Path, edit, field) -> None:
    import forge

    _, full = recorded
    rec = forge.load(full)
    forge.edit_json(rec.on("/checkpoint")[-1], edit)
    with RunReader(forge.save(rec, tmp_path / "forged.mcap")) as r:
        with pytest.raises(RecordingError, match=field):
            r.checkpoint(r.checkpoint_times()[-1])


def test_a_checkpoint_that_does_not_fit_the_inflows_is_refused(recorded) -> None:
    scene, full = recorded
    with RunReader(full) as r:
        cp = r.checkpoint(r.checkpoint_times()[-1])
    with Simulation(load_scene(scene), threads=1) as sim:
        with pytest.raises(ValueError, match="the checkpoint has 0 inflows, the scene 1"):
            sim.restore(dataclasses.replace(cp, inflow=()))
        with pytest.raises(ValueError, match="next_id"):
            sim.restore(dataclasses.replace(cp, next_id=int(cp.ids.max())))


# ---------------------------------------------------------------------------- bad input
def _bad(tmp_path: Path, inflow: dict, rows=None, text=None, **changes) -> str:
    if rows is not None or text is not None:
        csv = tmp_path / "bad.csv"
        csv.write_text(text) if text is not None else _series(csv, rows)
        inflow = {"series": str(csv), **inflow}
    tables = _channel("bad", inflow)
    for k, v in changes.items():
        tables[k] = {**tables[k], **v}
    with pytest.raises(SceneError) as e:
        Simulation(parse_scene(tables, source=tmp_path / "bad.toml"), threads=1).close()
    return str(e.value)


@pytest.mark.parametrize(
    ("case", "expected"),
    [
        ({"text": "t,h\n0,0.1\n"}, ["bad.csv", "line 1", "no column 'u'"]),
        ({"text": "t,h,u\n0,0.1,1\n0.5,0.1,1\n0.5,0.1,1\n"}, ["bad.csv", "line 4", "t increasing"]),
        ({"text": "t,h,u\n0,0.1,1\n1,nan,1\n"}, ["bad.csv", "line 3", "finite"]),
        ({"text": "t,h,u\n0,0.1,1\n1,0.1,inf\n"}, ["bad.csv", "line 3", "finite"]),
        ({"text": "t,h,u\n0,0.1,1\n1,0.1,x\n"}, ["bad.csv", "line 3", "numbers"]),
        ({"text": "t,h,u\n0,0.1,-1\n"}, ["bad.csv", "line 2", "u >= 0"]),
        ({"text": "t,h,u\n"}, ["bad.csv", "no data rows"]),
        ({"text": "t,h,u\n0,0.1,1\n", "inflow": {"depth": 0.05}}, ["inflow[0]", "exactly one"]),
        ({"rows": [(0, 0.0, 1.0), (1, 0.0, 2.0)]}, ["inflow[0].series", "nothing would enter"]),
        ({"rows": [(0, 0.2, 1.0), (1, 0.1, 2.0)]}, ["inflow[0].series", "above the domain's top"]),
    ],
)
def test_a_bad_series_is_refused_by_file_and_line(tmp_path: Path, case, expected) -> None:
    message = _bad(tmp_path, case.pop("inflow", {}), **case)
    assert "bad.toml" in message and all(e in message for e in expected), message


@pytest.mark.parametrize(
    ("inflow", "changes", "expected"),
    [
        ({"depth": 0.05, "velocity": 1.0}, {"domain": {"walls": True}}, ["inflow[0].face", "open face"]),
        ({"depth": 0.05, "velocity": 1.0, "y": [0.05, 0.2]}, {}, ["inflow[0].y", "span on the face"]),
        ({"depth": 0.05, "velocity": 1.0, "x": [0.0, 0.1]}, {}, ["inflow[0].x", "expected no x"]),
        ({"depth": 0.05}, {}, ["inflow[0].velocity", "missing"]),
        ({"depth": 0.05, "velocity": 0.0}, {}, ["inflow[0].velocity", "> 0"]),
        ({"depth": 0.2, "velocity": 1.0}, {}, ["inflow[0].depth", "under the domain's top"]),
        ({"depth": 0.05, "velocity": 1.0, "bed": -1.0}, {}, ["inflow[0].bed", "inside the domain"]),
        ({"depth": 0.05, "velocity": 1.0, "face": "z+"}, {}, ["inflow[0].face", "'x-'"]),
        ({"depth": 0.05, "velocity": 1.0}, {"fluid": {"coupling": "bullet"}}, ["fluid.coupling", "inflow"]),
    ],
)
def test_a_bad_inflow_is_refused_by_key(tmp_path: Path, inflow, changes, expected) -> None:
    message = _bad(tmp_path, inflow, **changes)
    assert all(e in message for e in expected), message


def test_inflows_meeting_are_refused(tmp_path: Path) -> None:
    tables = _channel("two", {"depth": 0.05, "velocity": 1.0, "y": [0.0, 0.06]})
    tables["domain"]["walls"] = ["floor"]
    tables["inflow"].append({"face": "x-", "depth": 0.05, "velocity": 1.0, "y": [0.05, 0.1]})
    with pytest.raises(SceneError, match=r"inflow\[1\].*overlap inflow\[0\]"):
        parse_scene(tables)
    tables["inflow"][1] = {"face": "y-", "depth": 0.05, "velocity": 1.0, "x": [0.0, 0.2]}
    with pytest.raises(SceneError, match=r"inflow\[1\]: its buffer zone .* meets inflow\[0\]'s"):
        Simulation(parse_scene(tables), threads=1).close()


def test_a_bad_series_on_the_command_line_is_a_message(tmp_path: Path) -> None:
    _series(tmp_path / "offshore.csv", [(0.0, 0.06, 0.2), (0.0, 0.1, 0.6)])
    scene = write_scene(tmp_path, RESUME, "inflow.toml")
    p = _tsim("record", str(scene), "-o", str(tmp_path / "x.mcap"), "--rerun", "off", "-q", check=False)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "inflow[0].series" in p.stderr and "offshore.csv: line 4" in p.stderr


def test_an_inflow_scene_round_trips(tmp_path: Path) -> None:
    tables = scene_tables(
        "rt",
        duration=0.1,
        spacing=0.02,
        domain={"min": [0, 0, 0], "max": [1, 1, 1], "walls": ["x-", "x+", "floor"]},
        water=[],
        inflow=[{"face": "y+", "depth": 0.1, "velocity": 0.5, "x": [0.2, 0.4], "bed": 0.05}],
    )
    scene = parse_scene(tables)
    assert parse_scene(scene_to_dict(scene)) == scene and scene.inflows[0].span == (0.2, 0.4)
