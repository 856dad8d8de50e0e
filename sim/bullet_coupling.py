"""The paper's own coupling (section 3.2) as a reference mode: every fluid particle a Bullet sphere."""

import time

import numpy as np
from numba import njit

from tsim.sim.rigid import RigidContacts
from tsim.sim.rigid import p as pb  # pybullet, imported by sim.rigid with its banner silenced
from tsim.sim.scene import WALL_FACES, Scene, SceneError
from tsim.sim.solver import Simulation
from tsim.sim.sph.boundary import MeshSolids, mesh_query

# pybullet costs about 40 us per sphere and step here (a second per step at 27k spheres): above
# this many particles the reference mode is refused rather than left to run for days.
MAX_BULLET_PARTICLES = 20_000

# The spheres are frictionless, as the default mode's solid constraints are (they correct along
# the normal only, a free-slip wall); shear between particles is the SPH viscosity's (eq. 4).
# Bullet multiplies the two coefficients of a contact, so 0 here makes every sphere contact
# frictionless whatever the solid's own coefficient.
SPHERE_FRICTION = 0.0

# createMultiBody(batchPositions=...) in chunks, well inside pybullet's command stream size.
_BATCH = 4096

# RigidWorld.add_walls creates the wall boxes in this order (floor, x-, x+, y-, y+; the open faces
# left out); the default mode numbers the wall faces 0 x-, 1 x+, 2 y-, 3 y+, 4 floor (WALL_FACES).
_WALL_FACE_OF_BOX = (4, 0, 1, 2, 3)


@njit(cache=True)
def _closest_faces(
    ms: MeshSolids, solid: np.ndarray, q: np.ndarray, rot: np.ndarray, pos: np.ndarray, face: np.ndarray
) -> None:
    """face[k]: the face of mesh solid solid[k] closest to the world point q[k] (skipped where
    solid[k] < 0; -1 if no face is within the bucket margin), local numbering of that solid."""
    for k in range(q.shape[0]):
        s = solid[k]
        if s < 0:
            continue
        r = rot[s]
        wx, wy, wz = q[k, 0] - pos[s, 0], q[k, 1] - pos[s, 1], q[k, 2] - pos[s, 2]
        lx = r[0, 0] * wx + r[1, 0] * wy + r[2, 0] * wz
        ly = r[0, 1] * wx + r[1, 1] * wy + r[2, 1] * wz
        lz = r[0, 2] * wx + r[1, 2] * wy + r[2, 2] * wz
        found, _, _, _, _, _, _, _, f, _ = mesh_query(ms, s, lx, ly, lz)
        face[k] = f - ms.face_base[s] if found else -1


class BulletSimulation(Simulation):
    """`[fluid] coupling = "bullet"`: the fluid particles are Bullet spheres of radius r and mass m
    (paper section 3.2), pushed each tick by the SPH forces of sim/sph; Bullet's contact solver
    keeps them apart (the geometric constraints) and off the solids, and its contact forces are
    the logged impulses. Same set-up, interface and frames as Simulation; small scenes only."""

    def __init__(self, scene: Scene, *, threads: int | None = None) -> None:
        super().__init__(scene, threads=threads)
        n = self.initial_particles
        if n > MAX_BULLET_PARTICLES:
            self.close()
            msg = (
                f"{self._src}: fluid.coupling = 'bullet': {n} particles, more than the "
                f"{MAX_BULLET_PARTICLES} this reference mode takes (pybullet needs about a "
                "second per step at 27k spheres); use a larger fluid.spacing or "
                "coupling = 'constraints'"
            )
            raise SceneError(msg)
        p, rigid = self.params, self.rigid
        cid = rigid.client_id
        # Bullet steps by the run's dt, the fluid's and the bodies' step alike
        rigid.set_dt(self.dt)
        # Bullet applies gravity to the spheres (its world gravity): the SPH part has none
        self._sph = self.constants._replace(gx=0.0, gy=0.0, gz=0.0)
        # every particle a sphere of radius r and mass m (section 3.2), in id order
        shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=p.r, physicsClientId=cid)
        st = self.state
        uids: list[int] = []
        for a in range(0, n, _BATCH):
            made = pb.createMultiBody(
                baseMass=p.mass,
                baseCollisionShapeIndex=shape,
                batchPositions=st.x[a : a + _BATCH].tolist(),
                useMaximalCoordinates=True,
                physicsClientId=cid,
            )
            uids.extend([made] if isinstance(made, int) else made)
        self._uid = np.asarray(uids, dtype=np.int64)  # particle id -> Bullet uid (-1: removed)
        for u, v, mass in zip(uids, st.v.tolist(), st.m.tolist(), strict=True):
            pb.changeDynamics(
                u,
                -1,
                mass=mass,
                lateralFriction=SPHERE_FRICTION,
                rollingFriction=0.0,
                spinningFriction=0.0,
                restitution=0.0,
                linearDamping=0.0,
                angularDamping=0.0,
                activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING,
                physicsClientId=cid,
            )
            if any(v):
                pb.resetBaseVelocity(u, linearVelocity=v, physicsClientId=cid)
        self._row_of_uid = np.full(int(self._uid.max()) + 1, -1, dtype=np.int64)
        # the solids by Bullet uid: surface id, mesh-solid index (-1: walls), wall face (-1: mesh)
        surf_ids = {s.name: s.id for s in self.surfaces}
        mesh_index = {name: s for s, (name, _, _) in enumerate(self._static_meshes)}
        mesh_index.update({b.name: self._n_static + i for i, b in enumerate(scene.bodies)})
        self._solid_of_uid: dict[int, tuple[int, int, int]] = {}
        walls_seen = 0
        walled = scene.domain.walls if scene.domain is not None else ()
        wall_boxes = [f for f in _WALL_FACE_OF_BOX if WALL_FACES[f] in walled]  # the boxes made
        for uid, name in rigid.uid_names.items():  # in creation order
            if name == "walls":
                self._solid_of_uid[uid] = (surf_ids[name], -1, wall_boxes[walls_seen])
                walls_seen += 1
            else:
                self._solid_of_uid[uid] = (surf_ids[name], mesh_index[name], -1)
        self._body_uids = set(rigid.body_uids)
        self._uid_names = rigid.uid_names

    # ------------------------------------------------------------------ the time step
    def step(self) -> None:
        """One Bullet tick with the SPH forces as its internal tick callback (section 3.2)."""
        st, cid = self.state, self.rigid.client_id
        clock = time.perf_counter
        tm = self.phase_seconds
        t0 = clock()
        if st.n:
            # LP grid and neighbour list over the spheres' positions at the start of the tick
            self._sort()
            self._neighbours()
        t1 = clock()
        if st.n:
            # density and EOS, pressure (eq. 3) and viscosity (without gravity: Bullet's), as in
            # the default mode; the solids are Bullet's, so no wall kernel terms
            self._density(self._sph, self.dt, wall_terms=False)
            self._forces(self._sph, self.dt, wall_terms=False)
        t2 = clock()
        # the SPH force on every sphere over the tick: Bullet integrates v += dt F/m (exactly
        # v += dt a_sph; applied at the centre, so no torque), adds gravity, then its contact
        # solver corrects the velocities (sphere-sphere contacts: the geometric constraints).
        # A force, not resetBaseVelocity: the same velocity, but 0.7 us a sphere against 15-25 us
        # (measured here, pybullet 3.2.7, on spheres that Bullet has just stepped)
        uids = self._uid[st.ids].tolist()
        self._row_of_uid[uids] = np.arange(st.n)
        force = (st.m[:, None] * self._a).tolist()
        for u, f, x in zip(uids, force, st.x.tolist(), strict=True):
            pb.applyExternalForce(u, -1, f, x, pb.WORLD_FRAME, physicsClientId=cid)
        t3 = clock()
        self.rigid.step()
        t4 = clock()
        # the new state, kept in this tick's LP-grid order
        if st.n:
            st.x[:] = [pb.getBasePositionAndOrientation(u, physicsClientId=cid)[0] for u in uids]
            st.v[:] = [pb.getBaseVelocity(u, physicsClientId=cid)[0] for u in uids]
        if self.scene.bodies:
            self._update_poses()  # the bodies' poses for the faces of their contacts
        t5 = clock()
        keys, vec, rigid = self._contacts()
        self.time += self.dt
        self.step_count += 1
        if keys.shape[0]:
            self._frame_contacts.append((keys, vec, self.time))
            np.add.at(self._surface_impulse, keys[:, 0], vec[:, :3])
        if rigid is not None:
            self._frame_rigid.append((self.time, rigid, {s.name: s.id for s in self.surfaces}))
        t6 = clock()
        if st.n:
            self._check_particles()
        t7 = clock()
        for name, a, b in (
            ("neighbours", t0, t1),
            ("sph", t1, t2),
            ("forces_to_bullet", t2, t3),
            ("bullet", t3, t4),
            ("state_from_bullet", t4, t5),
            ("contacts", t5, t6),
            ("checks", t6, t7),
        ):
            tm[name] = tm.get(name, 0.0) + (b - a)

    def _contacts(self) -> tuple[np.ndarray, np.ndarray, RigidContacts | None]:
        """The tick's contacts: sphere-solid ones as impulse records ON the solid, keys (M,3) =
        surface, face, LP cell of the particle and vec (M,9) = impulse, point on the solid,
        outward normal; and the bodies' own contacts as RigidWorld.contacts() gives them.

        The paper reads the impulses back from Bullet's collisions (section 3.2): pybullet reports
        forces = applied impulse / dt, so the impulse on body A is dt (f_n n + f_1 d_1 + f_2 d_2)
        with n = contactNormalOnB (from B to A). The unfiltered query keeps Bullet's own (A, B)
        order: one filtered by body swaps A and B and flips n but not d_1, d_2 (measured with
        pybullet 3.2.7), which would turn the friction impulse around."""
        dt = self.dt
        solids = self._solid_of_uid
        cs = [
            c
            for c in pb.getContactPoints(physicsClientId=self.rigid.client_id)
            if (c[1] in solids or c[2] in solids) and (c[9] or c[10] or c[12])
        ]
        fluid = [c for c in cs if not (c[1] in solids and c[2] in solids)]
        rigid = self._rigid_contacts([c for c in cs if c[1] in solids and c[2] in solids])
        m = len(fluid)
        keys = np.zeros((m, 3), dtype=np.int64)
        vec = np.zeros((m, 9))
        if m == 0:
            return keys, vec, rigid
        solid_is_a = np.array([c[1] in solids for c in fluid])
        n = np.array([c[7] for c in fluid], dtype=np.float64)
        f = np.array([(c[9], c[10], c[12]) for c in fluid], dtype=np.float64)
        d1 = np.array([c[11] for c in fluid], dtype=np.float64)
        d2 = np.array([c[13] for c in fluid], dtype=np.float64)
        j_a = dt * (f[:, :1] * n + f[:, 1:2] * d1 + f[:, 2:3] * d2)
        sgn = np.where(solid_is_a, 1.0, -1.0)[:, None]
        vec[:, :3] = sgn * j_a  # the impulse on the solid
        vec[:, 3:6] = [c[5] if s else c[6] for c, s in zip(fluid, solid_is_a, strict=True)]
        vec[:, 6:9] = -sgn * n  # outward: from the solid towards the sphere
        info = np.array([solids[c[1] if s else c[2]] for c, s in zip(fluid, solid_is_a, strict=True)])
        sphere = np.array([c[2] if s else c[1] for c, s in zip(fluid, solid_is_a, strict=True)])
        keys[:, 0] = info[:, 0]
        face = info[:, 2].copy()
        _closest_faces(
            self.solids,
            info[:, 1].copy(),
            np.ascontiguousarray(vec[:, 3:6]),
            self.poses.rot,
            self.poses.pos,
            face,
        )
        keys[:, 1] = face
        keys[:, 2] = self._cell_sorted[self._row_of_uid[sphere]]
        return keys, vec, rigid

    def _rigid_contacts(self, cs: list) -> RigidContacts | None:
        """Contacts between solids with a dynamic body among them, in RigidWorld.contacts()'s
        canonical order (body a dynamic); None when there are none."""
        dyn = self._body_uids
        names = self._uid_names
        a_n, b_n, pos, nrm, imp = [], [], [], [], []
        for c in cs:
            ua, ub = c[1], c[2]
            if ua not in dyn and ub not in dyn:
                continue
            n = np.asarray(c[7], dtype=np.float64)
            j = self.dt * (c[9] * n + c[10] * np.asarray(c[11]) + c[12] * np.asarray(c[13]))
            swap = ua not in dyn
            a_n.append(names[ub if swap else ua])
            b_n.append(names[ua if swap else ub])
            pos.append(c[5] if swap else c[6])
            nrm.append(-n if swap else n)
            imp.append(-j if swap else j)
        if not a_n:
            return None
        return RigidContacts(
            tuple(a_n),
            tuple(b_n),
            np.asarray(pos, dtype=np.float64).reshape(-1, 3),
            np.asarray(nrm).reshape(-1, 3),
            np.asarray(imp).reshape(-1, 3),
        )

    def _check_particles(self) -> None:
        """As Simulation's; a particle removed from the run is removed from Bullet too."""
        before = self.state.ids
        try:
            super()._check_particles()
        finally:
            if self.state.ids is not before:
                gone = np.setdiff1d(before, self.state.ids)
                for u in self._uid[gone].tolist():
                    pb.removeBody(u, physicsClientId=self.rigid.client_id)
                self._uid[gone] = -1
