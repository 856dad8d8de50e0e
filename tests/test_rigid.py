"""Tests for sim.rigid: Bullet bodies, impulses and contacts."""

import numpy as np
import pytest
import trimesh

from tsim.sim.geometry import box_mesh
from tsim.sim.rigid import RigidWorld

DT = 1.0 / 240.0
G = 9.81


def _rotated_box(angles=(0.3, 0.5, 0.7), extents=(0.4, 0.8, 1.2), centre=(0.0, 0.0, 5.0)):
    """A box mesh rotated about its centre: its world inertia tensor is not diagonal."""
    m = trimesh.creation.box(extents=extents)
    rot = trimesh.transformations.euler_matrix(*angles)
    m.apply_transform(rot)
    m.apply_translation(centre)
    return m


def _momenta(world):
    v, w = world.velocities()
    masses = np.array([world.body_mass(i) for i in range(len(world.body_names))])
    return masses[:, None] * v, np.einsum("bij,bj->bi", world.inertia_world(), w)


@pytest.mark.parametrize("floor", ["box", "mesh"])
def test_box_comes_to_rest(floor):
    mass, half_h = 12.0, 0.25
    with RigidWorld(dt=DT) as world:
        if floor == "box":
            world.add_static_box("ground", (-5, -5, -1), (5, 5, 0))
        else:
            world.add_static_mesh("ground", box_mesh((-5, -5, -1), (5, 5, 0)))
        world.add_body("crate", box_mesh((-0.5, -0.4, 0.5), (0.5, 0.4, 1.0)), mass=mass, is_box=True)
        for _ in range(360):
            world.step()
        pos, rot = world.poses()
        assert pos[0, 2] == pytest.approx(half_h, abs=1e-3)
        np.testing.assert_allclose(rot[0], np.eye(3), atol=1e-2)
        c = world.contacts()
        assert len(c.body_a) >= 3
        assert set(c.body_a) == {"crate"} and set(c.body_b) == {"ground"}
        np.testing.assert_allclose(c.normal, np.tile([0, 0, 1.0], (len(c.body_a), 1)), atol=1e-6)
        assert c.impulse[:, 2].sum() == pytest.approx(mass * G * DT, rel=0.05)
        assert c.total_impulse("crate")[2] == pytest.approx(mass * G * DT, rel=0.05)


def test_contact_impulse_is_momentum_change_with_friction():
    mass = 8.0
    with RigidWorld(dt=DT) as world:
        world.add_walls((-5, -5, 0), (5, 5, 3), thickness=0.5)
        world.add_body(
            "crate",
            box_mesh((-0.5, -0.5, 0), (0.5, 0.5, 0.5)),
            mass=mass,
            friction=0.4,
            is_box=True,
        )
        for _ in range(60):
            world.step()
        world.apply_impulse(0, (mass * 2.0, 0, 0), (0, 0, 0))  # slide along +x at 2 m/s
        v0 = world.velocities()[0][0].copy()
        world.step()
        v1 = world.velocities()[0][0]
        c = world.contacts()
        assert set(c.body_b) == {"walls"}
        got = c.total_impulse("crate")
        expected = mass * (v1 - v0 - np.array([2.0, 0, 0])) + np.array([0, 0, mass * G * DT])
        np.testing.assert_allclose(got, expected, atol=1e-9 * mass)
        # Coulomb friction with the body's own coefficient (static surfaces have 1.0)
        assert got[0] == pytest.approx(-0.4 * got[2], rel=1e-3)


@pytest.mark.parametrize("rotated", [False, True])
def test_impulse_changes_momentum_exactly(rotated):
    with RigidWorld(gravity=(0, 0, 0), dt=DT) as world:
        if rotated:
            mesh = _rotated_box(centre=(1.0, 2.0, 3.0))
            world.add_body("b", mesh, mass=3.0)
            inertia = mesh.moment_inertia * (3.0 / mesh.mass)
            np.testing.assert_allclose(world.inertia_world()[0], inertia, atol=1e-12)
            assert abs(inertia[0, 1]) > 1e-3  # really non-diagonal
        else:
            world.add_body("b", box_mesh((0, 0, 0), (0.4, 0.8, 1.2)), mass=3.0, is_box=True)
        _, r0 = world.poses()
        np.testing.assert_allclose(r0[0], np.eye(3), atol=1e-12)
        world.add_body("spinning", _rotated_box(centre=(5, 5, 5)), mass=2.0)
        world.apply_impulse(1, (0, 0, 0), (0.2, -0.5, 0.3))
        world.step()
        p0, l0 = _momenta(world)

        j = np.array([0.7, -1.1, 0.4])
        ang = np.array([0.05, -0.02, 0.08])
        for k in (0, 1):
            world.apply_impulse(k, 0.5 * j, 0.5 * ang)  # accumulates
            world.apply_impulse(k, 0.5 * j, 0.5 * ang)
        world.step()
        p1, l1 = _momenta(world)
        for k in (0, 1):
            np.testing.assert_allclose(p1[k] - p0[k], j, rtol=1e-6, atol=1e-12)
            np.testing.assert_allclose(l1[k] - l0[k], ang, rtol=1e-3, atol=1e-3 * np.abs(ang).max())
        world.step()  # impulses are consumed by one step
        p2, l2 = _momenta(world)
        np.testing.assert_allclose(p2, p1, atol=1e-12)
        np.testing.assert_allclose(l2, l1, atol=1e-4 * np.abs(l1).max())


def test_mesh_body_mass_com_and_frame():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    sphere.apply_translation((1.0, 2.0, 3.0))
    ell = _l_shape()  # concave: COM away from its AABB centre, non-diagonal inertia
    with RigidWorld(gravity=(0, 0, 0), dt=DT) as world:
        i = world.add_body("ball", sphere, mass=7.0)
        k = world.add_body("ell", ell, mass=3.0)
        assert (i, k) == (0, 1) and world.body_names == ("ball", "ell")
        assert world.body_mass(0) == 7.0
        pos, rot = world.poses()
        np.testing.assert_allclose(pos[0], (1.0, 2.0, 3.0), atol=1e-9)
        np.testing.assert_allclose(pos[1], ell.center_mass, atol=1e-12)
        np.testing.assert_allclose(rot, np.tile(np.eye(3), (2, 1, 1)), atol=1e-12)
        np.testing.assert_allclose(world.quaternions(), [[0, 0, 0, 1.0]] * 2, atol=1e-12)
        surf = world.body_surface_mesh(1)
        np.testing.assert_allclose(surf.center_mass, 0.0, atol=1e-12)
        np.testing.assert_allclose(surf.vertices + pos[1], ell.vertices, atol=1e-12)
        # pose conversion consistent with the surface mesh while the body tumbles
        world.apply_impulse(1, (0.3, 0, 0), (0.4, -0.3, 0.2))
        for _ in range(50):
            world.step()
        pos, rot = world.poses()
        q = world.quaternions()
        assert np.allclose(np.linalg.det(rot), 1.0) and not np.allclose(rot[1], np.eye(3))
        np.testing.assert_allclose(
            trimesh.transformations.quaternion_matrix(np.r_[q[1, 3], q[1, :3]])[:3, :3],
            rot[1],
            atol=1e-12,
        )
        np.testing.assert_allclose(pos[1], ell.center_mass + np.array([0.1, 0, 0]) * 50 * DT, atol=1e-9)


def _l_shape():
    """Watertight L-shaped prism, concave, with a non-diagonal inertia tensor."""
    poly = np.array([(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)], dtype=float)
    n = len(poly)
    v = np.r_[np.c_[poly, np.zeros(n)], np.c_[poly, np.ones(n)]]
    cap = [(3, 4, 5), (3, 5, 0), (3, 0, 1), (3, 1, 2)]  # fan from the reflex corner (1, 1)
    faces = [tuple(reversed(f)) for f in cap] + [tuple(i + n for i in f) for f in cap]
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, j, j + n), (i, j + n, i + n)]
    m = trimesh.Trimesh(v, faces, process=False)
    assert m.is_watertight and m.volume == pytest.approx(3.0)
    return m


def test_concave_body_rests_flat():
    """The hull Bullet collides with sits where body_surface_mesh says (principal-frame check)."""
    ell = _l_shape()
    ell.apply_translation((0, 0, 0.02))
    with RigidWorld(dt=DT) as world:
        world.add_static_mesh("terrain", box_mesh((-3, -3, -1), (3, 3, 0)))
        world.add_body("ell", ell, mass=3.0)
        for _ in range(240):
            world.step()
        pos, rot = world.poses()
        np.testing.assert_allclose(rot[0], np.eye(3), atol=1e-3)
        np.testing.assert_allclose(pos[0, :2], ell.center_mass[:2], atol=1e-3)
        surface_world = world.body_surface_mesh(0).vertices @ rot[0].T + pos[0]
        assert surface_world[:, 2].min() == pytest.approx(0.0, abs=1e-3)
        assert world.contacts().total_impulse("ell")[2] == pytest.approx(3.0 * G * DT, rel=0.05)


def test_worlds_are_independent():
    with RigidWorld(dt=DT) as a, RigidWorld(gravity=(0, 0, 0), dt=DT) as b:
        assert a.client_id != b.client_id
        a.add_body("x", box_mesh((0, 0, 0), (1, 1, 1)), mass=1.0, is_box=True)
        b.add_body("x", box_mesh((0, 0, 0), (1, 1, 1)), mass=1.0, is_box=True)
        for _ in range(24):
            a.step()
        assert b.velocities()[0][0, 2] == 0.0
        b.step()
        assert b.velocities()[0][0, 2] == 0.0
        assert a.velocities()[0][0, 2] == pytest.approx(-G * 24 * DT, rel=1e-9)
    with pytest.raises(RuntimeError, match="closed"):
        a.poses()


def test_errors():
    with RigidWorld(dt=DT) as world:
        world.add_body("x", box_mesh((0, 0, 0), (1, 1, 1)), mass=1.0)
        with pytest.raises(ValueError, match="already"):
            world.add_static_box("x", (0, 0, 0), (1, 1, 1))
        with pytest.raises(ValueError, match="mass"):
            world.add_body("y", box_mesh((0, 0, 0), (1, 1, 1)), mass=0.0)
        with pytest.raises(ValueError, match="watertight"):
            world.add_body("y", trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]), mass=1.0)
        with pytest.raises(IndexError):
            world.apply_impulse(3, (1, 0, 0), (0, 0, 0))
    with pytest.raises(ValueError, match="time step"):
        RigidWorld(dt=0.0)
