"""Gauges ([[gauge]]) and the force history (sim.gauges, sim.force_history): what they read in a settled
tank, against hydrostatics and against the impulse log, and how the scene file declares them."""

import numpy as np
import pytest
from scenes import block_run, edited, scene_tables

from tsim.sim.scene import SceneError, parse_scene
from tsim.sim.solver import Simulation

RHO, G = 1000.0, 9.81
H = 0.3  # the tank's water depth, m
SETTLED = 0.5  # s: the start's ringing is over (tests/test_water.py settles as long)
DEPTHS = (0.05, 0.15, 0.25)  # m above the floor


def _tank_gauges() -> list[dict]:
    gauges = [
        {"name": "level_mid", "at": [0.2, 0.1]},
        {"name": "level_wall", "at": [0.0, 0.1]},  # on the x- wall: half its disc is in the wall
        {"name": "level_off", "at": [0.13, 0.07], "rate": 200},  # off the lattice's columns
        {"name": "dry", "at": [0.2, 0.1, 0.45]},  # in the air above the water
        {"name": "floor", "at": [0.2, 0.1, 0.0]},  # a sensor on the floor
        # a sensor of 0.08 m radius on the x- wall, its disc well inside the wall
        {"name": "patch", "at": [0.0, 0.1, 0.15], "radius": 0.08},
    ]
    for z in DEPTHS:
        gauges.append({"name": f"mid_{z}", "at": [0.2, 0.1, z]})
        gauges.append({"name": f"wall_{z}", "at": [0.0, 0.1, z]})  # sensors on the x- wall
    return gauges


@pytest.fixture(scope="module")
def tank():
    """0.3 m of water at rest in a 0.4 x 0.2 m tank (~4.2k particles at 0.02 m) for 1.5 s: each
    gauge's samples after SETTLED, the impulse log's x- wall records after it, the gauges' faces."""
    tables = scene_tables(
        "gauges",
        duration=1.5,
        fps=10,
        spacing=0.02,
        domain=((0, 0, 0), (0.4, 0.2, 0.5)),
        water=[((0, 0, 0), (0.4, 0.2, H))],
        gauge=_tank_gauges(),
    )
    scene = parse_scene(tables)
    names = [g.name for g in scene.gauges]
    samples: dict[str, list] = {n: [] for n in names}
    wall_records, window = [], 0.0
    with Simulation(scene) as sim:
        meta = sim.metadata()["gauges"]
        for f in sim.frames():
            g = f.gauges
            if f.time <= SETTLED + 1e-9:
                continue
            window += sim.frame_interval
            for k in range(g.n):
                samples[names[g.gauge[k]]].append((g.t[k], g.level[k], g.pressure[k], g.wet[k]))
            c = f.contacts
            on = (c.surface == 0) & (c.face == 0)  # the walls' x- face
            wall_records.append((c.point[on], c.impulse[on]))
        h = sim.params.h
    return {n: np.array(v) for n, v in samples.items()}, wall_records, window, meta, h


def test_level_gauges_read_the_level(tank) -> None:
    # the mean of the settled samples within 1% of the level asked for (the bound;
    # measured -0.1% mid-tank, +0.8% at the wall, +0.1% off the lattice's columns: the mean
    # height of the column is halfway up whatever part of the disc it fills)
    samples, *_ = tank
    for name in ("level_mid", "level_wall", "level_off"):
        s = samples[name]
        assert s[:, 3].all(), name
        assert s[:, 1].mean() == pytest.approx(H, rel=0.01), name


def test_a_gauge_with_a_rate_samples_at_it(tank) -> None:
    # rate = 200/s: one sample in each 5 ms after the first, over the 1 s window (one per step
    # for the others)
    samples, *_ = tank
    t = samples["level_off"][:, 0]
    assert len(t) == pytest.approx(200, abs=1)
    assert np.diff(np.floor(t * 200 + 1e-9)).min() == 1
    assert len(samples["level_mid"]) > 2 * len(t)


def test_point_gauges_read_hydrostatic_pressure(tank) -> None:
    # inside the water, the MLS pressure averaged over the settled window within 3% of
    # rho g (H - z) (the issue's bound) at 0.05 and 0.15 m, the particles' pressure field itself,
    # whose bulk slope tests/test_water.py holds to 2%; 5% at 0.25 m, 2.5 spacings under the free
    # surface, whose layer the default fluid packs a little denser (measured +3.9% there; it was
    # +1.2% with the former, more viscous default)
    samples, *_ = tank
    for z in DEPTHS:
        p = samples[f"mid_{z}"][:, 2]
        assert p.mean() == pytest.approx(RHO * G * (H - z), rel=0.05 if z > 0.2 else 0.03), z


def test_sensors_read_the_walls_load(tank) -> None:
    # sensors on the floor and the x- wall read the load the fluid puts there, which this
    # solver spreads unevenly at 15 particles per depth: the whole floor and wall loads are
    # within 1% of hydrostatics (tests/test_water.py, measured 0.9999 and 0.993), but the middle
    # of a wall takes more and its edges and corners less: measured +5.3% on the floor's middle,
    # +7.4%, +8.2%, +4.1% at the wall's three depths, +6.2% over a 0.08 m disc (the particles'
    # own pressure beside the wall, MLS-interpolated, is as high: +1% to +8%). Asserted to 10%
    # (the issue asks 3%: see the closing note of issue 12), so that a change in the load's
    # spread shows
    samples, _, _, meta, _ = tank
    faces = {g["name"]: g.get("sensor") for g in meta}
    assert faces["floor"]["normal"] == [0.0, 0.0, 1.0] and faces["wall_0.15"]["normal"] == [1.0, 0.0, 0.0]
    assert faces["mid_0.15"] is None and faces["dry"] is None
    assert samples["floor"][:, 2].mean() == pytest.approx(RHO * G * H, rel=0.10)
    for z in DEPTHS:
        assert samples[f"wall_{z}"][:, 2].mean() == pytest.approx(RHO * G * (H - z), rel=0.10), z
    assert samples["patch"][:, 2].mean() == pytest.approx(RHO * G * (H - 0.15), rel=0.10)


def test_a_sensors_integral_is_the_impulse_logged_on_its_disc(tank) -> None:
    # the patch sensor's time integral times its area against the impulse log's x- wall records
    # whose (impulse-weighted mean) points fall on its disc. The log aggregates the records per
    # LP cell (0.04 m), so the cells the disc's rim cuts go wholly in or out: a quarter of the
    # disc's area lies in those cells, so the two agree to the load's unevenness over them:
    # measured 0.04% with a stiffer, quieter fluid, -4.4% with the default one (a still tank's
    # particles jitter at a few cm/s: docs/validation.md, "The water"); asserted 6%
    samples, wall_records, _, _, h = tank
    s = samples["patch"]
    dt = np.diff(s[:, 0]).mean()
    integral = s[:, 2].sum() * dt * np.pi * 0.08**2
    logged = 0.0
    for point, impulse in wall_records:
        on = np.hypot(point[:, 1] - 0.1, point[:, 2] - 0.15) < 0.08
        logged += -impulse[on, 0].sum()
    assert integral == pytest.approx(logged, rel=0.06)


def test_a_dry_gauge_reads_dry(tank) -> None:
    samples, *_ = tank
    s = samples["dry"]
    assert not s[:, 3].any() and (s[:, 2] == 0).all()


# ---------------------------------------------------------------------- the force history
def test_the_force_history_integrates_to_the_impulse_log() -> None:
    # a dam break on a block: every surface's sum of force x duration equals the impulse log's
    # total (round-off: the same records, summed in another order), one sample per step
    tables = block_run("forces", duration=0.3)
    for rate in (None, 300.0):
        t = tables if rate is None else edited(tables, {"run.force_rate": rate})
        with Simulation(parse_scene(t)) as sim:
            total = np.zeros((len(sim.surface_names), 3))
            steps = samples = 0
            for f in sim.frames():
                fl = f.forces
                total += (fl.force * fl.duration[:, None, None]).sum(axis=0)
                samples += fl.n
                assert np.all(fl.duration > 0)
                if f.index:
                    steps += sim.steps_per_frame
            np.testing.assert_allclose(total, sim.surface_impulse, rtol=1e-9, atol=1e-12)
            block = sim.surface_names.index("block")
            assert np.abs(sim.surface_impulse[block]).sum() > 0
            if rate is None:
                assert samples == steps
            else:  # 300 samples per second, and the frames cut them: 0.3 s, 15 frames
                assert 90 <= samples <= 90 + 15


# ---------------------------------------------------------------------- the scene file
@pytest.mark.parametrize(
    ("gauge", "needle"),
    [
        ({"name": "g", "at": [0.1]}, "gauge[0].at"),
        ({"name": "g", "at": [0.1, 0.2, 0.3, 0.4]}, "gauge[0].at"),
        ({"name": "g", "at": [0.1, "x"]}, "gauge[0].at"),
        ({"name": "g", "at": [5.0, 0.1]}, "inside the domain"),
        ({"name": "g", "at": [0.1, 0.1], "radius": 0.1}, "no radius on a level gauge"),
        ({"name": "g", "at": [0.1, 0.1, 0.1], "rate": 0}, "gauge[0].rate"),
        ({"name": "g", "at": [0.1, 0.1], "depth": 1}, "gauge[0].depth"),
        ({"at": [0.1, 0.1]}, "gauge[0].name"),
    ],
)
def test_bad_gauges_are_named(gauge, needle) -> None:
    tables = block_run("bad", duration=0.1)
    with pytest.raises(SceneError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        parse_scene({**tables, "gauge": [gauge]})


def test_duplicate_gauge_names_and_a_bad_force_rate_are_named() -> None:
    tables = block_run("bad", duration=0.1)
    twice = [{"name": "g", "at": [0.1, 0.1]}, {"name": "g", "at": [0.2, 0.1]}]
    with pytest.raises(SceneError, match=r"gauge\[1\]\.name.*unique"):
        parse_scene({**tables, "gauge": twice})
    with pytest.raises(SceneError, match=r"run\.force_rate"):
        parse_scene(edited(tables, {"run.force_rate": -1}))


# ---------------------------------------------------------------------- the column, by itself
def _lattice(lo, hi, s: float) -> np.ndarray:
    axes = [np.arange(a + s / 2, b, s) for a, b in zip(lo, hi, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _column_reading(x: np.ndarray, s: float) -> tuple[float, bool]:
    from tsim.sim.gauges import GaugeSampler
    from tsim.sim.scene import GaugeConfig
    from tsim.sim.state import FluidState

    n = len(x)
    state = FluidState(
        x=x,
        v=np.zeros((n, 3)),
        rho=np.full(n, RHO),
        p=np.zeros(n),
        ids=np.arange(n),
        m=np.full(n, RHO * s**3),
    )
    sampler = GaugeSampler(
        (GaugeConfig("g", (0.5, 0.5)),), h=2.5 * s, spacing=s, bed_height=lambda xy: np.zeros(len(xy))
    )
    sampler.sample(0.0, state, np.ones(1, dtype=bool))
    log = sampler.take()
    return float(log.depth[0]), bool(log.wet[0])


def test_water_above_an_air_gap_is_not_the_column() -> None:
    # a cubic lattice 0.2 m deep reads its depth (the mean height of its layers is halfway up:
    # exact to round-off); a blob thrown over it, 0.1 m above its surface, is not counted, and
    # the blob over a dry floor leaves the gauge dry (a wave gauge's wire is not wetted by a jet)
    s = 0.02
    column = _lattice((0, 0, 0), (1, 1, 0.2), s)
    blob = _lattice((0.4, 0.4, 0.3), (0.6, 0.6, 0.4), s)
    depth, wet = _column_reading(column, s)
    assert wet and depth == pytest.approx(0.2, rel=1e-9)
    depth, wet = _column_reading(np.concatenate([column, blob]), s)
    assert wet and depth == pytest.approx(0.2, rel=1e-9)
    depth, wet = _column_reading(blob, s)
    assert not wet and depth == 0.0


def test_a_level_gauge_outside_an_unbounded_scenes_contents_is_named() -> None:
    # without [domain] the domain is the contents' box: a gauge beyond it has no bed (its
    # readings would be infinite), so the run refuses it, naming it
    tables = block_run("nodomain", duration=0.1)
    tables.pop("domain")
    tables["gauge"] = [{"name": "far", "at": [5.0, 0.05]}]
    with pytest.raises(
        SceneError, match=r"gauge\[0\]\.at = \[5\.0, 0\.05\]: expected a point inside the domain"
    ):
        Simulation(parse_scene(tables))
