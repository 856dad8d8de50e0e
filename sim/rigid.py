"""Bullet (pybullet, DIRECT) world: static terrain, walls and structures, dynamic rigid bodies."""

from __future__ import annotations

import ctypes
import functools
import os
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from functools import wraps

import numpy as np
import trimesh

from tsim.sim.faces import WALL_FACES

_LIBC = ctypes.CDLL(None)


@contextmanager
def _quiet_stdout():
    """pybullet's C side prints its build time when it loads and when a client connects: keep
    tsim's output (which scripts read) clean by pointing file descriptors 1 and 2 at /dev/null
    meanwhile."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        _LIBC.fflush(None)  # C stdio buffers the banner when stdout is not a terminal
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)
        os.close(devnull)


@functools.cache
def pybullet():
    """The pybullet module, imported on first use (by the first RigidWorld) with its start-up
    banner kept off stdout: importing this module changes no file descriptor."""
    with _quiet_stdout():
        import pybullet as module
    return module


__all__ = ["COLLISION_MARGIN", "ContactPoints", "RigidContacts", "RigidWorld", "contact_points", "pybullet"]

# Bullet collision margin (m) for triangle meshes and convex hulls. Bullet pads these shapes by
# the margin (default 1 mm here, which would leave a hull resting ~2 mm above a mesh floor);
# 0.1 mm keeps GJK/EPA robust while the rest offset stays far below a particle spacing.
# GEOM_BOX shapes keep Bullet's default: btBoxShape puts its margin inside the exact box.
COLLISION_MARGIN = 1e-4

# Bullet combines friction coefficients by product (btManifoldResult::calculateCombinedFriction),
# so static surfaces get 1.0: a body's contact with them then uses the body's own coefficient.
STATIC_FRICTION = 1.0

# pybullet's shared-memory command limits for createCollisionShape with vertices/indices
# (B3_MAX_NUM_VERTICES = 131072, B3_MAX_NUM_INDICES = 524288 in SharedMemoryPublic.h);
# larger static meshes are split into several static bodies below these sizes.
_MAX_CHUNK_FACES = 150_000
_MAX_CHUNK_VERTICES = 120_000

SOLVER_ITERATIONS = 50


@dataclass(frozen=True)
class RigidContacts:
    """Contact points of the last step that involve at least one dynamic body.

    Canonical order: ``body_a`` is always a dynamic body (a contact reported by Bullet with a
    static A and dynamic B is swapped, its normal and impulse negated).
    """

    body_a: tuple[str, ...]  # dynamic body names
    body_b: tuple[str, ...]  # dynamic body, or "walls"/terrain/structure names
    position: np.ndarray  # (K,3) float64, contact point on body b, world, m
    normal: np.ndarray  # (K,3) float64, unit, from b to a (pybullet contactNormalOnB)
    impulse: np.ndarray  # (K,3) float64, N s, on body a during the last step (b gets -impulse)

    def total_impulse(self, name: str) -> np.ndarray:
        """Sum of contact impulses (3,) acting on body ``name`` during the last step."""
        on_a = np.array([a == name for a in self.body_a], dtype=bool)
        on_b = np.array([b == name for b in self.body_b], dtype=bool)
        if len(self.body_a) == 0:
            return np.zeros(3)
        return self.impulse[on_a].sum(axis=0) - self.impulse[on_b].sum(axis=0)


@dataclass
class _Body:
    uid: int
    mass: float
    inertia_principal: np.ndarray  # (3,) principal moments about the COM, kg m^2
    principal_axes: np.ndarray  # (3,3) columns = principal axes in the body frame, det +1
    surface: trimesh.Trimesh  # body-frame mesh (vertices relative to the COM)


@dataclass(frozen=True)
class ContactPoints:
    """pybullet's getContactPoints() of the last step, decoded once: one row a contact point, in
    Bullet's own (A, B) order (a query filtered by body swaps A and B and flips the normal but
    not the friction directions, measured with pybullet 3.2.7, so only the unfiltered one is
    decoded)."""

    uid_a: np.ndarray  # (K,) int64 Bullet uid of body A
    uid_b: np.ndarray  # (K,) int64 Bullet uid of body B
    position_a: np.ndarray  # (K,3) contact point on A, world, m
    position_b: np.ndarray  # (K,3) contact point on B, world, m
    normal: np.ndarray  # (K,3) unit contactNormalOnB, from B to A
    impulse: np.ndarray  # (K,3) impulse on A over the step, N s
    active: np.ndarray  # (K,) bool: a normal or friction force acted

    @property
    def n(self) -> int:
        return int(self.uid_a.shape[0])


def contact_points(client: int, dt: float) -> ContactPoints:
    """Decode the contact points of the last step of Bullet client `client` (step dt, s).

    pybullet reports forces = applied impulse / dt: the impulse on A is dt (f_n n + f_1 d_1 +
    f_2 d_2), n = contactNormalOnB, d_1 and d_2 the lateral friction directions (tuple fields
    1, 2 the uids, 5, 6 the points on A and B, 7 n, 9 f_n, 10 f_1, 11 d_1, 12 f_2, 13 d_2)."""
    pb = pybullet()
    cs = pb.getContactPoints(physicsClientId=client)
    k = len(cs)
    if k == 0:
        z = np.zeros((0, 3))
        zi = np.zeros(0, dtype=np.int64)
        return ContactPoints(zi, zi, z, z, z, z, np.zeros(0, dtype=bool))
    uid = np.array([(c[1], c[2]) for c in cs], dtype=np.int64)
    pos_a = np.array([c[5] for c in cs], dtype=np.float64)
    pos_b = np.array([c[6] for c in cs], dtype=np.float64)
    n = np.array([c[7] for c in cs], dtype=np.float64)
    f = np.array([(c[9], c[10], c[12]) for c in cs], dtype=np.float64)
    d1 = np.array([c[11] for c in cs], dtype=np.float64)
    d2 = np.array([c[13] for c in cs], dtype=np.float64)
    j = dt * (f[:, 0:1] * n + f[:, 1:2] * d1 + f[:, 2:3] * d2)
    active = np.any(f != 0.0, axis=1)
    return ContactPoints(uid[:, 0], uid[:, 1], pos_a, pos_b, n, j, active)


def _quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a proper rotation matrix (Shepperd's method)."""
    m = r
    tr = np.trace(m)
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def _principal_frame(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments (3,) and axes (3,3, columns, det +1) of a symmetric inertia tensor."""
    off = np.abs(inertia - np.diag(np.diag(inertia))).max()
    if off <= 1e-12 * np.trace(inertia):  # already diagonal in the body (= world) axes
        return np.diag(inertia).copy(), np.eye(3)
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0.0:
        axes[:, 2] = -axes[:, 2]
    return moments, axes


def _built(method):
    """A RigidWorld method that puts something into Bullet's world: recorded once it succeeds,
    so that rebuild() can build the same world again in a fresh client, call for call."""

    @wraps(method)
    def call(self, *args, **kwargs):
        out = method(self, *args, **kwargs)
        self._recipe.append((method.__name__, args, kwargs))
        return out

    return call


def _split_faces(faces: np.ndarray) -> list[np.ndarray]:
    """Face index chunks small enough for one pybullet createCollisionShape call."""
    if len(faces) <= _MAX_CHUNK_FACES and len(np.unique(faces)) <= _MAX_CHUNK_VERTICES:
        return [faces]
    half = len(faces) // 2
    return _split_faces(faces[:half]) + _split_faces(faces[half:])


class RigidWorld:
    """Bullet world: static terrain, walls and structures, dynamic bodies. One explicit client id,
    never the default.

    Dynamic body frame: origin at the centre of mass, axes = world axes at t = 0. Bullet itself
    runs each body in its principal-axes frame (so the inertia is exactly diagonal there); poses()
    and quaternions() convert back, R_body(t) = R_bullet(t) @ P^T with P the principal axes.
    """

    def __init__(self, *, gravity=(0.0, 0.0, -9.81), dt: float):
        dt = float(dt)
        if not np.isfinite(dt) or dt <= 0.0:
            msg = f"rigid time step must be positive and finite, got {dt}"
            raise ValueError(msg)
        self.dt = dt
        self._gravity = tuple(float(g) for g in gravity)
        pb = pybullet()
        with _quiet_stdout():
            self._cid = pb.connect(pb.DIRECT)
        if self._cid < 0:
            msg = "could not start a pybullet DIRECT client"
            raise RuntimeError(msg)
        pb.setGravity(*self._gravity, physicsClientId=self._cid)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=dt,
            numSubSteps=0,
            numSolverIterations=SOLVER_ITERATIONS,
            physicsClientId=self._cid,
        )
        self._names: dict[int, str] = {}  # Bullet uid -> name, static and dynamic
        self._static_names: set[str] = set()
        self._bodies: list[_Body] = []
        self._body_names: list[str] = []
        self._kinematic: dict[str, tuple[int, np.ndarray]] = {}  # name -> (uid, rest centre)
        self._impulse = np.zeros((0, 3))
        self._angular_impulse = np.zeros((0, 3))
        # every add_* call that built this world, in order (rebuild() replays them)
        self._recipe: list[tuple[str, tuple, dict]] = []

    def set_dt(self, dt: float) -> None:
        """Change the step length (Bullet's fixedTimeStep and the force -> impulse factor of
        contacts()); the owner must step Bullet with exactly the dt it advances its own clock by."""
        pb = pybullet()
        dt = float(dt)
        if not np.isfinite(dt) or dt <= 0.0:
            msg = f"rigid time step must be positive and finite, got {dt}"
            raise ValueError(msg)
        self.dt = dt
        pb.setPhysicsEngineParameter(fixedTimeStep=dt, physicsClientId=self._client())

    # ---------------------------------------------------------------- lifetime

    @property
    def client_id(self) -> int:
        return self._cid

    def close(self) -> None:
        if self._cid is not None and self._cid >= 0:
            try:
                pybullet().disconnect(physicsClientId=self._cid)
            finally:
                self._cid = None

    def __enter__(self) -> RigidWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: pybullet may already be gone
            pass

    def _client(self) -> int:
        if self._cid is None:
            msg = "RigidWorld is closed"
            raise RuntimeError(msg)
        return self._cid

    def _claim_name(self, name: str, *, static: bool) -> None:
        if name in self._static_names or name in self._body_names:
            msg = f"rigid world already has a body or surface named '{name}'"
            raise ValueError(msg)
        if static:
            self._static_names.add(name)

    # ---------------------------------------------------------------- static geometry

    def _add_static(self, name: str, shape: int, position=(0.0, 0.0, 0.0), margin=None) -> int:
        pb = pybullet()
        cid = self._client()
        if shape < 0:
            msg = f"pybullet could not create the collision shape of '{name}'"
            raise RuntimeError(msg)
        uid = pb.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=shape,
            basePosition=[float(x) for x in position],
            physicsClientId=cid,
        )
        kwargs = {} if margin is None else {"collisionMargin": margin}
        pb.changeDynamics(uid, -1, lateralFriction=STATIC_FRICTION, physicsClientId=cid, **kwargs)
        self._names[uid] = name
        return uid

    @_built
    def add_static_mesh(self, name: str, mesh: trimesh.Trimesh) -> None:
        """Static concave triangle mesh (world coordinates), e.g. terrain or a structure."""
        pb = pybullet()
        cid = self._client()
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
        if len(faces) == 0:
            msg = f"static mesh '{name}' has no faces"
            raise ValueError(msg)
        self._claim_name(name, static=True)
        for chunk in _split_faces(faces):
            used, local = np.unique(chunk, return_inverse=True)
            shape = pb.createCollisionShape(
                pb.GEOM_MESH,
                vertices=vertices[used].tolist(),
                indices=local.reshape(-1).astype(np.int32).tolist(),
                flags=pb.GEOM_FORCE_CONCAVE_TRIMESH,
                physicsClientId=cid,
            )
            self._add_static(name, shape, margin=COLLISION_MARGIN)

    @_built
    def add_static_box(self, name: str, lo, hi) -> None:
        """Static axis-aligned box [lo, hi]."""
        self._claim_name(name, static=True)
        self._add_box(name, lo, hi)

    def _add_box(self, name: str, lo, hi) -> int:
        pb = pybullet()
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(hi > lo):
            msg = f"box '{name}' needs lo < hi componentwise, got lo={lo} hi={hi}"
            raise ValueError(msg)
        shape = pb.createCollisionShape(
            pb.GEOM_BOX, halfExtents=(0.5 * (hi - lo)).tolist(), physicsClientId=self._client()
        )
        return self._add_static(name, shape, position=0.5 * (lo + hi))

    @_built
    def add_kinematic_box(self, name: str, lo, hi) -> None:
        """An axis-aligned box [lo, hi] (its pose at rest) that move_kinematic() moves: a
        wavemaker's paddle. Bullet holds it as a static solid (mass 0) that the bodies meet where
        it is put."""
        self._claim_name(name, static=True)
        uid = self._add_box(name, lo, hi)
        self._kinematic[name] = (
            uid,
            0.5 * (np.asarray(lo, dtype=np.float64) + np.asarray(hi, dtype=np.float64)),
        )

    def move_kinematic(self, name: str, translation) -> None:
        """Put the kinematic box `name` at its rest pose translated by `translation`, m."""
        pb = pybullet()
        uid, centre = self._kinematic[name]
        pb.resetBasePositionAndOrientation(
            uid,
            (centre + np.asarray(translation, dtype=np.float64)).tolist(),
            [0.0, 0.0, 0.0, 1.0],
            physicsClientId=self._client(),
        )

    # the order add_walls creates the wall boxes in (the open faces left out)
    WALL_BOX_ORDER = ("floor", "x-", "x+", "y-", "y+")

    @_built
    def add_walls(self, lo, hi, *, thickness: float, faces: tuple[str, ...] = WALL_FACES) -> None:
        """Domain container just outside [lo, hi], "walls": the floor and side walls named in
        `faces` (of WALL_FACES), created in WALL_BOX_ORDER; the top is open."""
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        t = float(thickness)
        if not t > 0.0:
            msg = f"wall thickness must be positive, got {thickness}"
            raise ValueError(msg)
        self._claim_name("walls", static=True)
        (x0, y0, z0), (x1, y1, z1) = lo, hi
        boxes = {  # in WALL_BOX_ORDER
            "floor": ((x0 - t, y0 - t, z0 - t), (x1 + t, y1 + t, z0)),  # under z = lo.z
            "x-": ((x0 - t, y0 - t, z0), (x0, y1 + t, z1)),  # x = lo.x
            "x+": ((x1, y0 - t, z0), (x1 + t, y1 + t, z1)),  # x = hi.x
            "y-": ((x0, y0 - t, z0), (x1, y0, z1)),  # y = lo.y
            "y+": ((x0, y1, z0), (x1, y1 + t, z1)),  # y = hi.y
        }
        unknown = set(faces) - set(boxes)
        if unknown or not faces:
            msg = f"wall faces must be a non-empty selection of {tuple(boxes)}, got {faces}"
            raise ValueError(msg)
        for face in self.WALL_BOX_ORDER:
            if face in faces:
                self._add_box("walls", *boxes[face])

    # ---------------------------------------------------------------- dynamic bodies

    @_built
    def add_body(
        self,
        name: str,
        mesh: trimesh.Trimesh,
        *,
        mass: float,
        friction: float = 0.5,
        is_box: bool = False,
    ) -> int:
        """Dynamic body from a closed mesh (world coordinates at t = 0); returns its index.

        is_box: the mesh must be an axis-aligned box; Bullet gets an exact GEOM_BOX.
        Otherwise collisions use the convex hull of the mesh (a concave body collides as its
        hull) while the inertia comes from the mesh itself (trimesh mass properties, uniform
        density, scaled to ``mass``). A tensor that is not diagonal in the world axes is
        diagonalised: Bullet runs the body in its principal frame, converted back in poses().
        """
        pb = pybullet()
        cid = self._client()
        mass = float(mass)
        if not np.isfinite(mass) or mass <= 0.0:
            msg = f"body '{name}': mass must be positive, got {mass}"
            raise ValueError(msg)
        if not mesh.is_watertight or not mesh.volume > 0.0:
            msg = f"body '{name}': mesh must be closed (watertight) with positive volume"
            raise ValueError(msg)
        self._claim_name(name, static=False)

        if is_box:
            lo, hi = np.asarray(mesh.bounds, dtype=np.float64)
            ext = hi - lo
            if abs(mesh.volume - np.prod(ext)) > 1e-6 * np.prod(ext):
                msg = f"body '{name}': is_box needs an axis-aligned box mesh"
                raise ValueError(msg)
            com = 0.5 * (lo + hi)
            # solid cuboid: I_xx = m (b^2 + c^2) / 12, etc.
            moments = (
                mass
                / 12.0
                * np.array(
                    [
                        ext[1] ** 2 + ext[2] ** 2,
                        ext[0] ** 2 + ext[2] ** 2,
                        ext[0] ** 2 + ext[1] ** 2,
                    ]
                )
            )
            axes = np.eye(3)
            shape = pb.createCollisionShape(
                pb.GEOM_BOX, halfExtents=(0.5 * ext).tolist(), physicsClientId=cid
            )
            margin = None
        else:
            com = np.asarray(mesh.center_mass, dtype=np.float64)
            inertia = np.asarray(mesh.moment_inertia, dtype=np.float64) * (mass / mesh.mass)
            moments, axes = _principal_frame(inertia)
            hull = mesh.convex_hull
            hull_principal = (np.asarray(hull.vertices) - com) @ axes  # v_p = P^T (v - com)
            shape = pb.createCollisionShape(
                pb.GEOM_MESH, vertices=hull_principal.tolist(), physicsClientId=cid
            )
            margin = COLLISION_MARGIN
        if shape < 0:
            msg = f"pybullet could not create the collision shape of body '{name}'"
            raise RuntimeError(msg)
        uid = pb.createMultiBody(
            baseMass=mass,
            baseCollisionShapeIndex=shape,
            basePosition=com.tolist(),
            baseOrientation=_quat_from_matrix(axes).tolist(),
            physicsClientId=cid,
        )
        kwargs = {} if margin is None else {"collisionMargin": margin}
        pb.changeDynamics(
            uid,
            -1,
            localInertiaDiagonal=moments.tolist(),
            linearDamping=0.0,
            angularDamping=0.0,
            lateralFriction=float(friction),
            activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING,
            physicsClientId=cid,
            **kwargs,
        )
        surface = mesh.copy()
        surface.apply_translation(-com)
        self._names[uid] = name
        self._body_names.append(name)
        self._bodies.append(_Body(uid, mass, moments, axes, surface))
        self._impulse = np.vstack([self._impulse, np.zeros(3)])
        self._angular_impulse = np.vstack([self._angular_impulse, np.zeros(3)])
        return len(self._bodies) - 1

    @property
    def body_names(self) -> tuple[str, ...]:
        return tuple(self._body_names)

    @property
    def uid_names(self) -> dict[int, str]:
        """Bullet unique id -> surface name of every static and dynamic body, in creation order
        (several ids share a name: the five walls, a large mesh split in chunks)."""
        return dict(self._names)

    @property
    def body_uids(self) -> tuple[int, ...]:
        """Bullet unique ids of the dynamic bodies, in body-index order."""
        return tuple(b.uid for b in self._bodies)

    def body_index(self, name: str) -> int:
        return self._body_names.index(name)

    def body_mass(self, i: int) -> float:
        return self._bodies[i].mass

    def body_surface_mesh(self, i: int) -> trimesh.Trimesh:
        """The body's mesh in its body frame (vertices relative to the COM), a copy."""
        return self._bodies[i].surface.copy()

    def _bullet_pose(self, b: _Body) -> tuple[np.ndarray, np.ndarray]:
        pb = pybullet()
        pos, quat = pb.getBasePositionAndOrientation(b.uid, physicsClientId=self._client())
        rot = np.asarray(pb.getMatrixFromQuaternion(quat), dtype=np.float64).reshape(3, 3)
        return np.asarray(pos, dtype=np.float64), rot

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """COM positions (B,3) and body->world rotation matrices (B,3,3), float64."""
        pos = np.zeros((len(self._bodies), 3))
        rot = np.zeros((len(self._bodies), 3, 3))
        for i, b in enumerate(self._bodies):
            x, r_bullet = self._bullet_pose(b)
            pos[i] = x
            rot[i] = r_bullet @ b.principal_axes.T
        return pos, rot

    def quaternions(self) -> np.ndarray:
        """Body->world orientations (B,4) as unit quaternions x, y, z, w (w >= 0)."""
        _, rot = self.poses()
        q = np.array([_quat_from_matrix(r) for r in rot]).reshape(-1, 4)
        return np.where(q[:, 3:4] < 0.0, -q, q)

    def velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear velocity of the COM (B,3) and angular velocity (B,3), world frame."""
        pb = pybullet()
        lin = np.zeros((len(self._bodies), 3))
        ang = np.zeros((len(self._bodies), 3))
        for i, b in enumerate(self._bodies):
            v, w = pb.getBaseVelocity(b.uid, physicsClientId=self._client())
            lin[i] = v
            ang[i] = w
        return lin, ang

    def base_states(self) -> np.ndarray:
        """(B,13) every body's state as Bullet holds it: COM position (3), orientation of its
        principal frame as a quaternion x, y, z, w (4), linear and angular velocity (3, 3), world."""
        pb = pybullet()
        out = np.zeros((len(self._bodies), 13))
        for i, b in enumerate(self._bodies):
            pos, quat = pb.getBasePositionAndOrientation(b.uid, physicsClientId=self._client())
            v, w = pb.getBaseVelocity(b.uid, physicsClientId=self._client())
            out[i] = (*pos, *quat, *v, *w)
        return out

    def snapshot(self) -> bytes:
        """Bullet's own serialisation of the world (a .bullet file: poses, velocities and the
        contact manifolds its solver warm-starts from), for restore() and rebuild(); empty
        without bodies (a world of static solids alone never changes)."""
        pb = pybullet()
        if not self._bodies:
            return b""
        with tempfile.TemporaryDirectory() as d:
            f = os.path.join(d, "world.bullet")
            pb.saveBullet(f, physicsClientId=self._client())
            with open(f, "rb") as fh:
                return fh.read()

    def restore(self, snapshot: bytes, states: np.ndarray, *, trusted: bool = False) -> None:
        """Put the bodies back where snapshot() and base_states() found them, in a world built
        the same way: their poses, velocities and contact manifolds (with Bullet's snapshot;
        states alone set poses and velocities only). Not what Bullet keeps outside the snapshot:
        which pairs its broadphase holds and the order its solver visits the manifolds in (the
        order the pairs were met over the run), so the next steps may differ from those of the
        world the snapshot was taken of; rebuild() makes both worlds the same. A snapshot from
        elsewhere is first tried in a forked copy (_restore_fails); `trusted` is for this run's
        own, just taken."""
        pb = pybullet()
        states = np.asarray(states, dtype=np.float64).reshape(-1, 13)
        if states.shape[0] != len(self._bodies):
            msg = f"a state for {states.shape[0]} bodies, the world has {len(self._bodies)}"
            raise ValueError(msg)
        if snapshot:
            with tempfile.TemporaryDirectory() as d:
                f = os.path.join(d, "world.bullet")
                with open(f, "wb") as fh:
                    fh.write(snapshot)
                why = None if trusted else self._restore_fails(f)
                if why:
                    raise ValueError(f"bullet: Bullet's snapshot of its world {why}")
                pb.restoreState(fileName=f, physicsClientId=self._client())
        if not np.array_equal(self.base_states(), states):
            for b, s in zip(self._bodies, states, strict=True):
                cid = self._client()
                pb.resetBasePositionAndOrientation(
                    b.uid, s[0:3].tolist(), s[3:7].tolist(), physicsClientId=cid
                )
                pb.resetBaseVelocity(b.uid, s[7:10].tolist(), s[10:13].tolist(), physicsClientId=cid)

    def _restore_fails(self, path: str) -> str | None:
        """Why Bullet cannot restore the snapshot file `path` into this world, or None. The file
        comes from a recording, which is untrusted, and pybullet's restoreState trusts its input
        (half of a real snapshot made it read past its buffers: SIGSEGV): it is restored first in a
        forked copy of this process, which runs nothing but that call and exits, so that a crash
        or a non-finite pose takes the copy down and never the process holding the recording."""
        pb = pybullet()
        cid = self._client()
        pid = os.fork()
        if pid == 0:  # the copy: pybullet only (DIRECT: in-process, no thread), then _exit
            code = 4
            try:
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, 1)
                os.dup2(devnull, 2)
                try:
                    pb.restoreState(fileName=path, physicsClientId=cid)
                    code = 0 if np.all(np.isfinite(self.base_states())) else 3
                except pb.error:
                    code = 2
            finally:
                os._exit(code)
        try:
            _, status = os.waitpid(pid, 0)
        except BaseException:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            raise
        if os.WIFSIGNALED(status):
            import signal

            name = signal.Signals(os.WTERMSIG(status)).name
            return f"crashes Bullet when restored ({name}): it is damaged or forged"
        return {
            0: None,
            2: "is not one Bullet can restore (pybullet.error): it is damaged or forged",
            3: "puts a body at a non-finite pose or velocity",
        }.get(os.WEXITSTATUS(status), f"could not be tried (exit {os.WEXITSTATUS(status)})")

    def rebuild(self, snapshot: bytes, states: np.ndarray, *, trusted: bool = False) -> None:
        """Go on in a fresh Bullet client: the same world built again (every add_* call of this
        one, replayed in order: the same ids), then restore(snapshot, states) into it, and this
        client closed. A run that rebuilds its world from its checkpoint's snapshot, and a run
        resumed from that checkpoint (a new process: its world built, then rebuilt from the
        snapshot), then hold the same Bullet state, the part outside the snapshot too (restore()),
        and step to the bit alike. Without bodies nothing changes: there is nothing to rebuild."""
        pb = pybullet()
        if not self._bodies:
            self.restore(snapshot, states, trusted=trusted)
            return
        cid = self._client()
        if pb.getNumBodies(physicsClientId=cid) != len(self._names):
            msg = "this Bullet world holds bodies that its add_* calls did not make: it cannot be rebuilt"
            raise RuntimeError(msg)
        fresh = RigidWorld(gravity=self._gravity, dt=self.dt)
        try:
            for name, args, kwargs in self._recipe:
                getattr(fresh, name)(*args, **kwargs)
            if fresh._names != self._names:
                msg = "the rebuilt Bullet world numbers its bodies otherwise"
                raise RuntimeError(msg)
            fresh.restore(snapshot, states, trusted=trusted)
        except BaseException:
            fresh.close()
            raise
        fresh._impulse[:] = self._impulse
        fresh._angular_impulse[:] = self._angular_impulse
        self.close()
        self.__dict__.update(fresh.__dict__)
        fresh._cid = None  # its client is this world's now

    def inertia_world(self) -> np.ndarray:
        """Inertia tensors about the COM in world axes (B,3,3): I_w = R diag(I_p) R^T."""
        out = np.zeros((len(self._bodies), 3, 3))
        for i, b in enumerate(self._bodies):
            _, r = self._bullet_pose(b)
            out[i] = (r * b.inertia_principal) @ r.T
        return out

    def apply_impulse(self, i: int, impulse, angular_impulse) -> None:
        """Accumulate a linear impulse (N s, world) at the COM and an angular impulse about the
        COM (N m s, world), delivered by the next step()."""
        if not 0 <= i < len(self._bodies):
            msg = f"no dynamic body with index {i} (have {len(self._bodies)})"
            raise IndexError(msg)
        self._impulse[i] += np.asarray(impulse, dtype=np.float64).reshape(3)
        self._angular_impulse[i] += np.asarray(angular_impulse, dtype=np.float64).reshape(3)

    def step(self) -> None:
        """One Bullet step of dt, delivering the accumulated impulses first.

        The impulses go straight into the velocities, v += J / M and w += I_w^-1 L with I_w at the
        current pose, before stepSimulation; in Bullet's semi-implicit Euler this equals a force
        J/dt and torque L/dt over the step (contacts and gravity act on top). Measured as I_w w at
        the end of the step, this keeps the angular impulse to < 1e-6 relative, while
        applyExternalTorque(WORLD_FRAME) is off by O(|w| dt) (5e-4 at 0.5 rad/s, dt = 1/240)
        because Bullet adds it with the pre-step inertia outside its implicit gyroscopic update;
        pybullet's LINK_FRAME flags have further known quirks, so neither call is used.
        """
        pb = pybullet()
        cid = self._client()
        active = np.flatnonzero(
            np.any(self._impulse != 0.0, axis=1) | np.any(self._angular_impulse != 0.0, axis=1)
        )
        for i in active:
            b = self._bodies[i]
            v, w = pb.getBaseVelocity(b.uid, physicsClientId=cid)
            _, r = self._bullet_pose(b)
            dv = self._impulse[i] / b.mass
            dw = r @ ((r.T @ self._angular_impulse[i]) / b.inertia_principal)
            pb.resetBaseVelocity(
                b.uid,
                linearVelocity=(np.asarray(v) + dv).tolist(),
                angularVelocity=(np.asarray(w) + dw).tolist(),
                physicsClientId=cid,
            )
        self._impulse[:] = 0.0
        self._angular_impulse[:] = 0.0
        pb.stepSimulation(physicsClientId=cid)

    def contacts(self) -> RigidContacts:
        """Contact points and impulses of the last step involving at least one dynamic body.

        pybullet reports forces = applied impulse / dt; impulse on A = dt (f_n n + f_1 d_1 +
        f_2 d_2) with n = contactNormalOnB and d_1, d_2 the lateral friction directions.
        """
        dynamic = {b.uid for b in self._bodies}
        cp = contact_points(self._client(), self.dt)
        keep = [k for k in range(cp.n) if cp.uid_a[k] in dynamic or cp.uid_b[k] in dynamic]
        names_a, names_b, pos, nrm, imp = [], [], [], [], []
        for k in keep:
            uid_a, uid_b = int(cp.uid_a[k]), int(cp.uid_b[k])
            if uid_a in dynamic:
                names_a.append(self._names[uid_a])
                names_b.append(self._names[uid_b])
                pos.append(cp.position_b[k])
                nrm.append(cp.normal[k])
                imp.append(cp.impulse[k])
            else:  # swap so that body a is the dynamic one
                names_a.append(self._names[uid_b])
                names_b.append(self._names[uid_a])
                pos.append(cp.position_a[k])
                nrm.append(-cp.normal[k])
                imp.append(-cp.impulse[k])
        return RigidContacts(
            body_a=tuple(names_a),
            body_b=tuple(names_b),
            position=np.asarray(pos, dtype=np.float64).reshape(-1, 3),
            normal=np.asarray(nrm, dtype=np.float64).reshape(-1, 3),
            impulse=np.asarray(imp, dtype=np.float64).reshape(-1, 3),
        )
