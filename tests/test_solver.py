"""Solver bookkeeping: lost particles counted, blow-ups stopped, frames, colour field."""

import numpy as np
import pytest

from tsim.sim.scene import parse_scene
from tsim.sim.solver import Simulation, SimulationBlowup


def _scene(**over):
    tables = {
        "run": {"name": "t", "duration": 0.1, "fps": 50},
        "fluid": {"spacing": 0.04},
        "domain": {"min": [0, 0, 0], "max": [0.4, 0.4, 0.4]},
        "water": [{"min": [0, 0, 0], "max": [0.4, 0.4, 0.2]}],
    }
    tables.update(over)
    return parse_scene(tables)


def test_frames_are_evenly_timed() -> None:
    with Simulation(_scene()) as sim:
        frames = list(sim.frames())
        assert len(frames) == sim.n_frames == 6
        times = np.array([f.time for f in frames])
        # each frame is a whole number of equal steps no longer than the stability limit
        assert np.allclose(times, np.arange(6) / 50, atol=1e-12)
        assert sim.dt <= sim.params.dt * (1 + 1e-12)
        assert [f.stats.steps for f in frames] == [k * sim.steps_per_frame for k in range(6)]


def test_particles_leaving_the_domain_are_removed_and_counted() -> None:
    # a jet shot through the open top leaves the domain: every particle is either alive or lost
    scene = _scene(water=[{"min": [0.1, 0.1, 0.25], "max": [0.3, 0.3, 0.38], "velocity": [0.0, 0.0, 3.0]}])
    with Simulation(scene) as sim:
        n0 = sim.initial_particles
        for f in sim.frames():
            assert f.stats.particles + f.stats.lost == n0
            assert len(np.unique(f.fluid.ids)) == f.stats.particles
        assert sim.lost > 0


def test_non_finite_state_stops_the_run() -> None:
    with Simulation(_scene()) as sim:
        sim.state.v[3] = np.nan
        with pytest.raises(SimulationBlowup, match="non-finite"):
            sim.step()


def test_runaway_speed_stops_the_run() -> None:
    with Simulation(_scene()) as sim:
        sim.state.v[0] = [0.0, 0.0, 10 * sim.params.runaway_speed]
        with pytest.raises(SimulationBlowup, match="m/s"):
            sim.step()


def test_colour_field_is_one_inside_and_zero_outside() -> None:
    # eq. (1) with A = 1: the Shepard sum of the kernel; in the bulk it is 1 up to the density
    # fluctuation (~1%), far from the water 0. 5%: the bulk nodes still see the lattice's layering
    with Simulation(_scene(fluid={"spacing": 0.02})) as sim:
        frame = next(iter(sim.frames()))
        c = frame.colour
        nodes = (
            c.origin
            + np.stack(np.meshgrid(*[np.arange(s) for s in c.values.shape], indexing="ij"), axis=-1)
            * c.spacing
        )
        bulk = np.all((nodes > [0.1, 0.1, 0.05]) & (nodes < [0.3, 0.3, 0.15]), axis=-1)
        air = nodes[..., 2] > 0.2 + c.spacing
        assert bulk.sum() > 10 and air.sum() > 10
        assert np.mean(c.values[bulk]) == pytest.approx(1.0, abs=0.05)
        assert np.all(c.values[air] == 0.0)


def test_rest_lattice_has_rest_density_and_no_pressure() -> None:
    # "paper": the poly6 density sum is calibrated on the HCP lattice: an interior particle of
    # the lattice at rest has rho0 (to round-off), and no pressure
    from scipy.spatial import cKDTree

    from tsim.sim.sph.forces import density_pressure
    from tsim.sim.sph.lattice import hcp_points

    with Simulation(_scene(fluid={"spacing": 0.02, "kernel": "paper"})) as sim:
        x = hcp_points((0, 0, 0), (0.4, 0.4, 0.2), sim.params.r)
        lists = cKDTree(x).query_ball_point(x, sim.params.h * (1 - 1e-12))
        k = max(len(q) for q in lists)
        nbr = np.zeros((x.shape[0], k), dtype=np.int32)
        count = np.zeros(x.shape[0], dtype=np.int32)
        for i, q in enumerate(lists):
            q = [j for j in q if j != i]
            nbr[i, : len(q)] = q
            count[i] = len(q)
        m = np.full(x.shape[0], sim.params.mass)
        rho, p = np.zeros(x.shape[0]), np.zeros(x.shape[0])
        density_pressure(x, m, nbr, count, None, sim.world.constants, rho, p)
        core = np.all((x > [0.1, 0.1, 0.05]) & (x < [0.3, 0.3, 0.15]), axis=1)
        assert core.sum() > 50
        assert np.allclose(rho[core], sim.params.rho0, rtol=1e-9)
        assert np.allclose(p[core], 0.0, atol=1e-6 * sim.params.stiffness)


def test_water_starts_hydrostatic() -> None:
    # "wendland": the density is carried by the continuity equation, so it is set at the start:
    # each particle's pressure by the EOS is rho0 g times its depth below the volume's top (to
    # round-off), so that water at rest starts at rest
    with Simulation(_scene(fluid={"spacing": 0.02})) as sim:
        st, p = sim.state, sim.params
        depth = 0.2 - st.x[:, 2]
        assert np.allclose(st.p, p.rho0 * 9.81 * depth, rtol=1e-9, atol=1e-9 * p.stiffness)


def _ramp_obj(path, *, n: int = 12, size: float = 0.6, drop: float = 0.15) -> None:
    """An open terrain: a heightfield ramp z = drop * (1 - x/size), n x n quads, as OBJ."""
    import trimesh

    xs = np.linspace(0.0, size, n + 1)
    gx, gy = np.meshgrid(xs, xs * 0.5, indexing="ij")
    gz = drop * (1.0 - gx / size)
    verts = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
    faces = []
    for i in range(n):
        for j in range(n):
            a, b = i * (n + 1) + j, (i + 1) * (n + 1) + j
            faces += [[a, b, b + 1], [a, b + 1, a + 1]]
    trimesh.Trimesh(verts, np.array(faces), process=False).export(path)


def test_water_runs_down_a_terrain_mesh_without_penetrating(tmp_path) -> None:
    # an open heightfield terrain (no walls): the water slides down the ramp; no particle centre
    # may end closer than r to the surface from above, nor below it, and every terrain impulse
    # names a real face
    _ramp_obj(tmp_path / "ramp.obj")
    scene = parse_scene(
        {
            "run": {"name": "ramp", "duration": 0.2, "fps": 25},
            "fluid": {"spacing": 0.02},
            "terrain": {"mesh": str(tmp_path / "ramp.obj"), "dock": True},
            "water": [{"min": [0.02, 0.02, 0.16], "max": [0.2, 0.28, 0.26]}],
        }
    )
    with Simulation(scene) as sim:
        assert sim.surface_names == ("terrain",)
        r = sim.params.r
        total = np.zeros(3)
        for f in sim.frames():
            x = f.fluid.x
            # away from the ramp's edges, where the closest point is an edge, not the plane
            on = (x[:, 0] > 0.02) & (x[:, 0] < 0.58) & (x[:, 1] > 0.02) & (x[:, 1] < 0.28)
            ground = 0.15 * (1.0 - x[on, 0] / 0.6)
            # distance to the plane z = ground along its normal (the ramp is a single plane)
            dist = (x[on, 2] - ground) / np.sqrt(1.0 + (0.15 / 0.6) ** 2)
            assert dist.min() >= r * (1 - 1e-6), (f.index, dist.min())
            c = f.contacts
            assert np.all((c.face >= 0) & (c.face < 2 * 12 * 12))
            total += c.impulse.sum(axis=0)
        # the water pressed on the ramp, and a free-slip contact pushes along the normal only:
        # the impulse is parallel to the ramp's normal (0.25, 0, 1), but for the few contacts on the
        # mesh's open edges (pushed along the edge pseudo-normal): measured 0.14%, asserted 0.3%
        assert total[2] < 0
        assert total[0] / total[2] == pytest.approx(0.25, rel=3e-3)
        assert abs(total[1]) < 1e-3 * abs(total[2])
        # and it moved downhill
        assert f.fluid.v[:, 0].mean() > 0.1


def test_an_open_wall_face_lets_the_water_out_and_counts_it() -> None:
    # the x+ side left open: a block thrown at it leaves through it (removed and counted, the
    # particle count falls by exactly the lost count), no record is ever logged on that face, and
    # the closed faces still hold the water (the floor carries it; nothing leaves through y or x-)
    scene = parse_scene(
        {
            "run": {"name": "outflow", "duration": 0.3, "fps": 20},
            "fluid": {"spacing": 0.02},
            "domain": {"min": [0, 0, 0], "max": [0.4, 0.2, 0.4], "walls": ["x-", "y-", "y+", "floor"]},
            "water": [{"min": [0.2, 0, 0], "max": [0.36, 0.2, 0.1], "velocity": [2.0, 0, 0]}],
        }
    )
    with Simulation(scene, threads=1) as sim:
        assert sim.metadata()["domain"]["wall_faces"] == ["x-", "y-", "y+", "floor"]
        frames = list(sim.frames())
        n0 = sim.initial_particles
        faces = np.concatenate([f.contacts.face for f in frames])
        surf = np.concatenate([f.contacts.surface for f in frames])
        walls = sim.surface_names.index("walls")
        on_walls = faces[surf == walls]
        assert 1 not in on_walls.tolist()  # x+ is open
        assert 4 in on_walls.tolist()  # the floor took the weight
        last = frames[-1].stats
        assert last.lost > n0 // 4  # most of the block went out through x+
        assert last.particles == n0 - last.lost
        assert np.all(sim.state.x[:, 0] <= 0.4) and np.all(sim.state.x[:, 1] >= 0)


def test_body_resting_on_the_floor_logs_rigid_contacts() -> None:
    # a dry box on the floor, water elsewhere: Bullet's contact impulses on the box over a frame
    # balance its weight (2%: Bullet's solver converges to ~1e-3 at 50 iterations)
    scene = parse_scene(
        {
            "run": {"name": "crate", "duration": 0.2, "fps": 10},
            "fluid": {"spacing": 0.04},
            "domain": {"min": [0, 0, 0], "max": [0.8, 0.4, 0.4]},
            "water": [{"min": [0, 0, 0], "max": [0.2, 0.4, 0.1]}],
            "body": [{"name": "crate", "min": [0.5, 0.1, 0.0], "max": [0.7, 0.3, 0.1], "mass": 20.0}],
        }
    )
    with Simulation(scene) as sim:
        crate = sim.surface_names.index("crate")
        walls = sim.surface_names.index("walls")
        frames = list(sim.frames())
        rc = frames[-1].rigid_contacts
        assert len(rc.t) > 0
        assert set(rc.body_a.tolist()) == {crate}
        assert set(rc.body_b.tolist()) == {walls}
        assert rc.impulse[:, 2].sum() == pytest.approx(20.0 * 9.81 * sim.frame_interval, rel=0.02)
        assert frames[-1].bodies.position[0, 2] == pytest.approx(0.05, abs=1e-3)
