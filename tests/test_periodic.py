"""[domain] periodic: a slab a few kernel widths wide that repeats along x or y (a 2D flume, an
infinitely long straight coast). The seam must not show: the neighbour list reaches across it,
the lattice tiles across it, the water that leaves through one side comes back through the
other, momentum is exchanged across it exactly, and the still tank, the gauges and the colour
field read there what they read in the middle."""

import numpy as np
import pytest
from scenes import box_table, scene_tables

from tsim.cases.tank import settle, tank_scene
from tsim.sim.particles import ParticleStore
from tsim.sim.scene import SceneError, parse_scene, scene_to_dict
from tsim.sim.solver import Simulation
from tsim.sim.sph.grid import GridSpec, LPGrid, brute_force_neighbours, image_of
from tsim.sim.sph.lattice import hcp_fill
from tsim.sim.state import FluidState

G = 9.81


def _scene(domain: dict, water, *, spacing=0.02, duration=0.1, fps=50, fluid=None, **tables):
    return parse_scene(
        scene_tables("periodic", duration=duration, fps=fps, spacing=spacing, domain=domain, water=water,
                     fluid=fluid, **tables)
    )  # fmt: skip


# ------------------------------------------------------------------ the scene file
def test_a_periodic_axis_has_no_walls() -> None:
    box = {"min": [0, 0, 0], "max": [0.4, 0.2, 0.3]}
    water = [((0, 0, 0), (0.4, 0.2, 0.1))]
    s = _scene({**box, "periodic": ["y"]}, water)
    assert s.domain.periodic == ("y",)
    assert s.domain.walls == ("x-", "x+", "floor")  # `walls = true` (the default): all but y's
    assert _scene({**box, "periodic": ["y"], "walls": True}, water).domain.walls == ("x-", "x+", "floor")
    assert _scene({**box, "periodic": ["x", "y"]}, water).domain.walls == ("floor",)
    assert _scene({**box, "periodic": ["y"], "walls": ["x-", "floor"]}, water).domain.walls == ("x-", "floor")
    assert parse_scene(scene_to_dict(s)).domain == s.domain
    with pytest.raises(SceneError, match=r"domain\.walls = \['x-', 'y\+', 'floor'\]: .*periodic.*'y\+'"):
        _scene({**box, "periodic": ["y"], "walls": ["x-", "y+", "floor"]}, water)
    for bad in (["z"], ["y", "y"], "y", ["q"]):
        with pytest.raises(SceneError, match=r"domain\.periodic = .*expected a list of distinct axes"):
            _scene({**box, "periodic": bad}, water)


def test_bullet_coupling_and_a_short_period_are_refused_clearly() -> None:
    box = {"min": [0, 0, 0], "max": [0.4, 0.2, 0.3], "periodic": ["y"]}
    water = [((0, 0, 0), (0.4, 0.2, 0.1))]
    with pytest.raises(SceneError, match=r"fluid\.coupling = 'bullet'.*periodic.*cannot wrap"):
        _scene(box, water, fluid={"coupling": "bullet"})
    # a period shorter than 2 h would put a particle's own image in its kernel: refused, saying h
    short = _scene({**box, "max": [0.4, 0.07, 0.3]}, [((0, 0, 0), (0.4, 0.07, 0.1))])
    with pytest.raises(
        SceneError, match=r"y extent, 0\.07 m .* less than 2 h = 0\.0796 m, where h = 0\.0398 m"
    ):
        Simulation(short)


def test_the_recording_says_which_axes_are_periodic() -> None:
    s = _scene({"min": [0, 0, 0], "max": [0.3, 0.1, 0.2], "periodic": ["y"]}, [((0, 0, 0), (0.3, 0.1, 0.1))])
    with Simulation(s) as sim:
        md = sim.metadata()
        assert md["domain"]["periodic"] == ["y"]
        assert md["domain"]["wall_faces"] == ["x-", "x+", "floor"]
        assert md["scene"]["domain"]["periodic"] == ["y"]


# ------------------------------------------------------------------ the neighbour list
def _sorted_grid(x: np.ndarray, lo, hi, h: float, periodic, radius=None) -> tuple[LPGrid, ParticleStore]:
    """The LP grid of cells h over x and its list within radius (default h)."""
    n = len(x)
    st = ParticleStore(
        x=x.copy(), v=np.zeros((n, 3)), rho=np.ones(n), p=np.zeros(n), ids=np.arange(n), m=np.ones(n)
    )
    lp = LPGrid(GridSpec.covering(lo, hi, h, periodic=periodic), st, capacity=256)
    lp.sort()
    lp.build(st.x, h if radius is None else radius)
    return lp, st


def _entries(lp: LPGrid, i: int) -> list[tuple[int, float, float]]:
    return [image_of(e, lp.images) for e in lp.nbr[i, : lp.count[i]].tolist()]


@pytest.mark.parametrize(
    ("hi", "periodic", "radius"),
    [
        ((0.31, 0.23, 0.2), (False, True, False), 1.0),  # y periodic, 4.6 h: the last cell is a part one
        ((0.31, 0.23, 0.2), (True, True, False), 1.0),  # both: the corner images too
        ((0.1001, 0.3, 0.2), (True, False, False), 1.0),  # x at just over 2 h, the shortest allowed
        # a Verlet list's radius h + skin, past one cell: up to half the shortest period (2.3 h)
        ((0.31, 0.23, 0.2), (False, True, False), 1.1),
        ((0.31, 0.23, 0.2), (True, True, False), 1.5),
        ((0.31, 0.23, 0.2), (True, True, False), 2.0),
    ],
)
def test_the_neighbour_list_reaches_across_the_seam(hi, periodic, radius) -> None:
    # every particle's list is the brute force's nearest-image set, and each entry's shift puts
    # the neighbour at its nearest image (the distance is the true one, within the radius)
    rng = np.random.default_rng(7)
    h, lo = 0.05, (0.0, 0.0, 0.0)
    x = rng.uniform(lo, hi, size=(1200, 3))
    lp, st = _sorted_grid(x, lo, hi, h, periodic, radius * h)
    h = radius * h
    period = lp.spec.period
    ref = brute_force_neighbours(st.x, h, period)
    for i in range(st.n):
        got = _entries(lp, i)
        assert {j for j, _, _ in got} == ref[i]
        assert len(got) == len(ref[i])  # never twice (one image within h at most)
        for j, ox, oy in got:
            d = st.x[i] - st.x[j] - (ox, oy, 0.0)
            nearest = st.x[i] - st.x[j]
            nearest[:2] -= period[:2] * np.rint(nearest[:2] / np.where(period[:2] > 0, period[:2], 1.0))
            assert np.allclose(d, nearest, atol=1e-12) and np.linalg.norm(d) < h


def test_a_particle_near_the_lower_face_sees_its_neighbour_near_the_upper_one() -> None:
    # y periodic, L = 0.23: a at y = 0.01 and b at y = 0.22 are 0.02 apart across the seam; a sees
    # b's image at y = -0.01 (shift -L), b sees a's at y = 0.24 (shift +L); not each other's
    # plain positions, 0.21 apart
    h, lo, hi = 0.05, (0, 0, 0), (0.31, 0.23, 0.2)
    x = np.array([[0.15, 0.01, 0.1], [0.15, 0.22, 0.1], [0.15, 0.115, 0.1]])
    lp, st = _sorted_grid(x, lo, hi, h, (False, True, False))
    a, b = (int(np.flatnonzero(st.ids == k)[0]) for k in (0, 1))
    (ja, _, oya), (jb, _, oyb) = _entries(lp, a)[0], _entries(lp, b)[0]
    assert (ja, jb) == (b, a) and lp.count[a] == lp.count[b] == 1  # the middle one is 0.105 away
    assert oya == pytest.approx(-0.23) and oyb == pytest.approx(0.23)
    assert st.x[a, 1] - (st.x[b, 1] + oya) == pytest.approx(0.02)
    assert st.x[b, 1] - (st.x[a, 1] + oyb) == pytest.approx(-0.02)


# ------------------------------------------------------------------ the lattice
def _nearest_distances(pts: np.ndarray, period: np.ndarray) -> np.ndarray:
    d = pts[:, None, :] - pts[None, :, :]
    safe = np.where(period > 0, period, 1.0)
    d = np.where(period > 0, d - safe * np.rint(d / safe), d)
    d2 = (d**2).sum(axis=2)
    np.fill_diagonal(d2, np.inf)
    return np.sqrt(d2.min(axis=1))


@pytest.mark.parametrize("axis", [0, 1])
def test_the_lattice_tiles_across_the_seam(axis: int) -> None:
    # the fitted HCP lattice of a box spanning the period: the points next to the seam have their
    # nearest neighbour (through the seam, by the nearest image) as far as the others do: no gap,
    # no overlap. Along y the rows are an even number, so the rows' alternating x offsets go on
    # across the seam; along x the offset rows hold all their points
    r = 0.01
    lo, hi = np.zeros(3), np.array([0.23, 0.19, 0.1])
    per = np.zeros(3, dtype=bool)
    per[axis] = True
    pts, pitch = hcp_fill(lo, hi, r, periodic=per)
    period = np.where(per, hi - lo, 0.0)
    nn = _nearest_distances(pts, period)
    seam = (pts[:, axis] - lo[axis] < pitch[axis]) | (hi[axis] - pts[:, axis] < pitch[axis])
    other = (pts[:, 1 - axis] - lo[1 - axis] > pitch[1 - axis]) & (
        hi[1 - axis] - pts[:, 1 - axis] > pitch[1 - axis]
    )
    assert seam.any() and (~seam & other).any()
    # the same nearest distance at the seam as away from it (the lattice's own, within round-off)
    assert nn[seam & other].min() == pytest.approx(nn[~seam & other].min(), rel=1e-9)
    assert nn[seam & other].max() == pytest.approx(nn[~seam & other].max(), rel=1e-9)
    # one point per cell of the pitch (along x periodic, the offset rows' last points too)
    cells = int(np.prod(np.rint((hi - lo) / pitch)))
    assert len(pts) == cells if axis == 0 else len(pts) < cells
    assert np.all((pts >= lo) & (pts < hi))


# ------------------------------------------------------------------ the gauges and the colour field
def _cloud(seed: int, lo, hi, n: int) -> FluidState:
    rng = np.random.default_rng(seed)
    x = rng.uniform(lo, hi, size=(n, 3))
    return FluidState(
        x=x,
        v=rng.normal(size=(n, 3)),
        rho=1000.0 + rng.uniform(0, 5, n),
        p=1000.0 * G * (0.15 - x[:, 2]),
        ids=np.arange(n),
        m=np.full(n, 0.003),
    )


def _shifted(st: FluidState, dy: float, lo: float, period: float) -> FluidState:
    x = st.x.copy()
    x[:, 1] = lo + np.mod(x[:, 1] + dy - lo, period)
    return FluidState(x=x, v=st.v.copy(), rho=st.rho.copy(), p=st.p.copy(), ids=st.ids.copy(), m=st.m.copy())


def test_the_gauges_read_across_the_seam() -> None:
    # random water in a box periodic along y (L = 0.2): the gauges at the seam (y = 0: a level
    # gauge, a point gauge, a floor sensor whose disc crosses it) read what the same gauges read
    # at y = 0.1 when the water is moved 0.1 along y: the seam is not seen (to round-off: the
    # sums run in another order). Without the nearest image they would read half a disc
    from tsim.sim.gauges import GaugeSampler
    from tsim.sim.scene import GaugeConfig

    lo, hi, period = (0.0, 0.0, 0.0), (0.3, 0.2, 0.15), 0.2
    st = _cloud(1, lo, hi, 4000)
    moved = _shifted(st, 0.1, 0.0, period)
    h = 0.04

    def readings(y: float, state: FluidState, keys, vec) -> np.ndarray:
        gauges = (
            GaugeConfig("level", (0.15, y)),
            GaugeConfig("point", (0.15, y, 0.07)),
            GaugeConfig("sensor", (0.15, y, 0.0), radius=0.03),
        )
        sampler = GaugeSampler(
            gauges,
            h=h,
            spacing=0.01,
            bed_height=lambda xy: np.zeros(len(np.atleast_2d(xy))),
            faces=lambda xyz: (0, np.array([0.0, 0.0, 1.0])) if xyz[2] == 0.0 else None,
            period=(0.0, period),
        )
        sampler.sample(0.1, state, np.ones(3, dtype=bool), (keys, vec, 1e-3))
        log = sampler.take()
        return np.array(
            [log.depth[0], *log.velocity[0, :2], log.pressure[1], *log.velocity[1], log.pressure[2]]
        )

    # the floor's contact records: a point on the floor under each particle near it, pushed down
    near = st.x[:, 2] < 0.02
    vec = np.zeros((int(near.sum()), 9))
    vec[:, 2] = -st.m[near]  # the impulse on the floor
    vec[:, 3:5] = st.x[near, :2]
    vec[:, 8] = 1.0
    keys = np.zeros((len(vec), 3), dtype=np.int64)
    vec_moved = vec.copy()
    vec_moved[:, 4] = np.mod(vec[:, 4] + 0.1, period)
    at_seam = readings(0.0, st, keys, vec)
    mid = readings(0.1, moved, keys, vec_moved)
    assert np.all(np.isfinite(at_seam)) and at_seam[0] > 0.1 and at_seam[-1] > 0
    assert at_seam == pytest.approx(mid, rel=1e-9, abs=1e-9)


def test_the_colour_field_has_no_seam() -> None:
    # the same random water, periodic along y: the colour field's nodes at the seam (y = 0) are
    # those 2 cells in (y = 0.1) when the water is moved by 0.1, to round-off
    from tsim.sim.sph.colour import colour_field
    from tsim.sim.sph.kernels import kernel_constants

    h, lo, hi = 0.05, (0.0, 0.0, 0.0), (0.3, 0.2, 0.15)
    fields = []
    for water in (_cloud(2, lo, hi, 3000), _shifted(_cloud(2, lo, hi, 3000), 0.1, 0.0, 0.2)):
        st = ParticleStore(water.x, water.v, water.rho, water.p, water.ids, water.m)
        lp = LPGrid(GridSpec.covering(lo, hi, h, periodic=(False, True, False)), st, capacity=64)
        lp.sort()
        g = lp.spec
        out = np.zeros(tuple(g.inner + 1))
        colour_field(st.x, st.rho, st.m, lp.cell_start, g.dims, g.origin, g.cell, g.period, h,
                     kernel_constants(h)[0], out)  # fmt: skip
        fields.append(out)
    a, b = fields
    assert a[:, 0, :].mean() > 0.5  # the seam's nodes are in the water
    assert a[:, 0, :] == pytest.approx(b[:, 2, :], rel=1e-9, abs=1e-12)
    assert a[:, 4, :] == pytest.approx(a[:, 0, :], rel=1e-9, abs=1e-12)  # y = L is y = 0


# ------------------------------------------------------------------ the still tank
SEAM_GAUGES = [
    {"name": "level_seam", "at": [0.3, 0.0]},  # its disc crosses the seam
    {"name": "level_mid", "at": [0.3, 0.3]},
    {"name": "floor_seam", "at": [0.3, 0.0, 0.0], "radius": 0.1},  # a sensor on the floor, across it
    {"name": "floor_mid", "at": [0.3, 0.3, 0.0], "radius": 0.1},
]


@pytest.fixture(scope="module")
def tanks():
    """cases/tank.py's tank (0.6 m x 0.6 m, 0.4 m deep, spacing 0.035) walled on every
    side, and the same tank with its y sides periodic (x walls and floor closed), settled 0.5 s and
    measured over 0.5 s more; in the periodic one, every settled frame's seam and bulk figures."""
    walled = settle(tank_scene(spacing=0.035))
    tables = scene_to_dict(tank_scene(spacing=0.035, periodic=("y",)))
    seam = []

    def on_frame(sim, f) -> None:
        h, x = sim.params.h, sim.state.x
        # away from the x walls, the floor and the surface by h: the seam band (within h of
        # y = 0 or y = 0.6) against the rest
        core = (x[:, 0] > h) & (x[:, 0] < 0.6 - h) & (x[:, 2] > h) & (x[:, 2] < 0.4 - 2 * h)
        band = core & ((x[:, 1] < h) | (x[:, 1] > 0.6 - h))
        bulk = core & ~band
        rho, conc = sim.state.rho, sim.state.conc  # the frame sorted them as the state
        c = f.colour.values  # nodes y = 0, 0.07, ... 0.63 (y = 0.63 is y = 0.03 again)
        g = f.gauges
        depth = [np.mean(g.depth[g.gauge == k]) for k in (0, 1)]
        floor = [np.mean(g.pressure[g.gauge == k]) for k in (2, 3)]
        seam.append(
            (
                rho[band].mean() / rho[bulk].mean() - 1.0,
                conc[band].mean() / conc[bulk].mean() - 1.0,
                c[2:-2, 0, 2:5].mean() / c[2:-2, 3:6, 2:5].mean() - 1.0,
                depth[0] / depth[1] - 1.0,
                floor[0] / floor[1] - 1.0,
            )
        )

    periodic = settle(parse_scene({**tables, "gauge": SEAM_GAUGES}), on_frame=on_frame)
    return walled, periodic, np.array(seam)


def test_a_periodic_tank_keeps_its_level_and_pressure_as_a_walled_one(tanks) -> None:
    # the still tank with periodic y sides against the walled one (tests/test_water.py's figures):
    # the level within 1% (the level of the particles' tops in columns of 2 x 2 spacings moves by
    # a third of a spacing as a top particle changes column), the bulk's pressure slope and its
    # value at the floor within 3% of hydrostatic and 4% of the walled tank's (measured 0.978 and
    # 0.987 against 1.013 and 1.008: the fit over the settled window carries the still water's
    # jitter, a few cm/s, docs/validation.md "The water"), the walls' vertical impulse the water's weight (1%,
    # as test_water), nothing lost, the mass asked, no clumping (as test_water)
    walled, periodic, _ = tanks
    assert periodic.lost == 0 and periodic.particles == walled.particles
    assert periodic.mass == pytest.approx(periodic.mass_asked, rel=1e-9)
    assert periodic.level == pytest.approx(walled.level, rel=0.01)
    assert periodic.level == pytest.approx(0.4, rel=0.01)
    assert periodic.slope == pytest.approx(1.0, abs=0.03) and periodic.slope == pytest.approx(
        walled.slope, abs=0.04
    )
    assert periodic.floor == pytest.approx(1.0, abs=0.03) and periodic.floor == pytest.approx(
        walled.floor, abs=0.04
    )
    assert periodic.floor_load == pytest.approx(1.0, abs=0.01)
    assert (
        periodic.nn_min > 0.5 and periodic.clumped < 0.02 and periodic.neighbours == pytest.approx(50, abs=7)
    )


def test_a_periodic_tank_shows_no_seam(tanks) -> None:
    # every settled frame: the mean density of the particles within h of the seam is the bulk's
    # within 0.5% (measured: within 3e-5, the hydrostatic density varies by 0.5% over the
    # depth), and so is their concentration sum_j V_j W_ij (the kernel sum, which a gap or an
    # overlap in the lattice across the seam would dent: measured within 5e-4). The colour field
    # at the seam's nodes is the middle's within 1% (measured 0.3%: the nodes sit at other places
    # of the lattice); a level gauge whose disc crosses the seam reads the middle's depth, and a
    # floor sensor across it the middle's load, within 0.5% (measured: equal to round-off, the
    # settled tank is the same every 0.3 m along y)
    _, _, seam = tanks
    rho, conc, colour, depth, floor = np.abs(seam).max(axis=0)
    assert rho < 0.005
    assert conc < 0.005
    assert colour < 0.01
    assert depth < 0.005 and floor < 0.005


# ------------------------------------------------------------------ water through the seam
def _slab(velocity, *, periodic=("y",), walls=None, duration=0.5, **tables):
    """A 0.3 x 0.12 m slab of water 0.1 m deep filling a domain periodic along `periodic`,
    moving at `velocity` (spacing 0.02: ~500 particles; h = 0.0398, the period 3 h)."""
    domain = {"min": [0, 0, 0], "max": [0.3, 0.12, 0.3], "periodic": list(periodic)}
    if walls is not None:
        domain["walls"] = walls
    water = [{"min": [0, 0, 0], "max": [0.3, 0.12, 0.1], "velocity": list(velocity)}]
    return _scene(domain, water, duration=duration, fps=50, **tables)


def test_water_leaving_through_a_periodic_side_comes_back_through_the_other() -> None:
    # the slab at 0.5 m/s along y goes through its 0.12 m period twice in 0.5 s: every particle
    # crosses the seam (each one's y falls by nearly a period once or more), none is lost, the
    # ids are the same, every position stays in the box, and the slab keeps its speed (the x
    # walls and the floor are free-slip: nothing takes y momentum)
    with Simulation(_slab((0.0, 0.5, 0.0)), threads=1) as sim:
        n0, ids0 = sim.state.n, np.sort(sim.state.ids)
        crossed = np.zeros(n0, dtype=bool)
        last = None
        for f in sim.frames():
            assert f.stats.particles == n0 and f.stats.lost == 0
            assert np.array_equal(f.fluid.ids, ids0)  # the frame's particles in id order
            assert np.all((f.fluid.x[:, 1] >= 0.0) & (f.fluid.x[:, 1] < 0.12))
            if last is not None:
                crossed |= f.fluid.x[:, 1] - last < -0.06
            last = f.fluid.x[:, 1].copy()
        assert crossed.all()
        assert sim.lost == 0 and sim.state.n == n0
        assert np.mean(f.fluid.v[:, 1]) == pytest.approx(0.5, rel=1e-9)


def test_momentum_is_exchanged_across_the_seam_exactly() -> None:
    # periodic along x and y (the corner's images too), the floor the only wall: the water given
    # (0.4, 0.6) m/s keeps its horizontal momentum over 400 steps to round-off (the pair terms
    # across the seam are antisymmetric as any others; the floor takes z only, gravity is along
    # z): measured 4e-14 of M |v|, asserted 1e-11
    with Simulation(_slab((0.4, 0.6, 0.0), periodic=("x", "y")), threads=1) as sim:
        assert sim.metadata()["domain"]["wall_faces"] == ["floor"]
        m = sim.state.m
        p0 = (m[:, None] * sim.state.v).sum(axis=0)
        scale = float(m.sum()) * 0.6
        worst = 0.0
        for _ in range(400):
            sim.step()
            p = (sim.state.m[:, None] * sim.state.v).sum(axis=0)
            worst = max(worst, float(np.abs(p[:2] - p0[:2]).max()))
        assert sim.lost == 0
        assert worst < 1e-11 * scale
        # and the water did flow across both seams (the pair forces are not just idle)
        assert sim.surface_impulse[0, 2] < 0


def test_a_structure_at_the_seam_meets_the_water_that_comes_through_it() -> None:
    # a block standing 0.01 m (one radius) inside the y- face, the slab running at it along +y:
    # what leaves through y+ comes in through y- and meets the block where it now is, in the
    # step it crosses (the solids test the position a period back in the box): no particle ends
    # a step within r of the block (measured: none; 4 to 7 did when the crossing particle met
    # the solids where it had run to, beyond the face), and the block takes the water's push
    block = box_table("block", (0.1, 0.01, 0.0), (0.2, 0.05, 0.2))
    with Simulation(_slab((0.0, 0.5, 0.0), structure=[block]), threads=1) as sim:
        r, k = sim.params.r, sim.surface_names.index("block")
        lo, hi = np.array(block["min"]), np.array(block["max"])
        push = np.zeros(3)
        for f in sim.frames():
            x = f.fluid.x
            dist = np.linalg.norm(np.maximum(np.maximum(lo - x, x - hi), 0.0), axis=1)
            assert dist.min() >= r * (1 - 1e-6), (f.index, dist.min())
            push += f.contacts.impulse[f.contacts.surface == k].sum(axis=0)
        assert sim.lost == 0
        assert push[1] > 0.5  # N s along +y: the slab (~4 kg at 0.5 m/s) runs into it


# ------------------------------------------------------------------ a 2D flume
def _dam_break(width: float, periodic: bool):
    """A dam break 0.1 m long and 0.2 m high across a tank 0.6 m long (spacing 0.01)."""
    domain = {"min": [0, 0, 0], "max": [0.6, width, 0.3]}
    if periodic:
        domain["periodic"] = ["y"]
    return _scene(domain, [((0, 0, 0), (0.1, width, 0.2))], spacing=0.01, duration=0.3, fps=50)


def test_a_periodic_slab_breaks_as_a_wide_tank_does() -> None:
    # the same dam break in a periodic slab 0.1 m (5 h) wide and in a walled tank 0.25 m wide: the
    # front (the foremost particle's front; in the wide tank of its middle third, away from
    # the side walls) within 3% from t = 0.1 s on, when it has run 0.75 column lengths
    # (measured -1.6% to +1.5%; the front is known to a particle radius, 1-5% of it)
    fronts = {}
    for name, width, periodic in (("slab", 0.1, True), ("wide", 0.25, False)):
        with Simulation(_dam_break(width, periodic), threads=1) as sim:
            out = []
            for f in sim.frames():
                x = f.fluid.x
                mid = (x[:, 1] > width / 3) & (x[:, 1] < 2 * width / 3) if not periodic else slice(None)
                out.append((f.time, x[mid, 0].max() + sim.params.r))
            assert sim.lost == 0
            fronts[name] = np.array(out)
    slab, wide = fronts["slab"], fronts["wide"]
    late = slab[:, 0] >= 0.1 - 1e-9
    ratio = slab[late, 1] / wide[late, 1]
    assert np.all(np.abs(ratio - 1.0) < 0.03), ratio.round(4)
    assert slab[-1, 1] > 0.5  # it ran: 5 column lengths in 0.3 s
