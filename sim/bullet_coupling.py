"""The paper's own coupling (section 3.2) as a reference mode: every fluid particle a Bullet sphere."""

import numpy as np
from numba import njit

from tsim.sim.coupling import StepContacts
from tsim.sim.faces import WALL_FACES
from tsim.sim.particles import ParticleStore
from tsim.sim.rigid import RigidContacts, RigidWorld, contact_points, pybullet
from tsim.sim.scene import SceneError
from tsim.sim.sph.boundary import ContactSlots, MeshSolids, mesh_query
from tsim.sim.sph.grid import LPGrid
from tsim.sim.world import SolidPoses, World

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

# the wall face (sim.faces' number) of each box RigidWorld.add_walls creates, in its order
_WALL_FACE_OF_BOX = tuple(WALL_FACES.index(name) for name in RigidWorld.WALL_BOX_ORDER)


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


class BulletSpheres:
    """`[fluid] coupling = "bullet"`: the fluid particles are Bullet spheres of radius r and mass m
    (paper section 3.2), pushed each tick by the SPH forces of sim/sph; Bullet's contact solver
    keeps them apart (the geometric constraints) and off the solids, and its contact forces are
    the logged impulses. The solver's interface (sim.coupling.Coupling); small scenes only."""

    sph_gravity = False  # Bullet applies gravity to the spheres (its world gravity)
    wall_terms = False  # the solids are Bullet's: no wall kernel terms
    mesh_terms = False
    touching_lattice = True  # the spheres must not start overlapping each other or a wall
    initial_shifting = False

    def __init__(self, world: World, rigid: RigidWorld, poses: SolidPoses) -> None:
        self.world, self.rigid, self.poses = world, rigid, poses

    def start(self, st: ParticleStore) -> None:
        """Every particle a sphere of radius r and mass m (section 3.2), in id order."""
        n, w, pb = st.n, self.world, pybullet()
        if n > MAX_BULLET_PARTICLES:
            msg = (
                f"{w.source}: fluid.coupling = 'bullet': {n} particles, more than the "
                f"{MAX_BULLET_PARTICLES} this reference mode takes (pybullet needs about a "
                "second per step at 27k spheres); use a larger fluid.spacing or "
                "coupling = 'constraints'"
            )
            raise SceneError(msg)
        p, cid = w.params, self.rigid.client_id
        shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=p.r, physicsClientId=cid)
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
        surf_ids = {s.name: s.id for s in w.surfaces}
        mesh_index = {name: s for s, (name, _, _) in enumerate(w.static_meshes)}
        mesh_index.update({b.name: w.n_static + i for i, b in enumerate(w.scene.bodies)})
        self._solid_of_uid: dict[int, tuple[int, int, int]] = {}
        walls_seen = 0
        walled = w.scene.domain.walls if w.scene.domain is not None else ()
        wall_boxes = [f for f in _WALL_FACE_OF_BOX if WALL_FACES[f] in walled]  # the boxes made
        for uid, name in self.rigid.uid_names.items():  # in creation order
            if name == "walls":
                self._solid_of_uid[uid] = (surf_ids[name], -1, wall_boxes[walls_seen])
                walls_seen += 1
            else:
                self._solid_of_uid[uid] = (surf_ids[name], mesh_index[name], -1)
        self._body_uids = set(self.rigid.body_uids)
        self._uid_names = self.rigid.uid_names

    # ------------------------------------------------------------------ the time step
    def advance(
        self,
        st: ParticleStore,
        a: np.ndarray,
        lp: LPGrid,
        slots: ContactSlots,
        dt: float,
        lap,
        energy=None,
        shift: np.ndarray | None = None,
    ) -> StepContacts:
        """One Bullet tick with the SPH forces as its internal tick callback (section 3.2): the SPH
        force on every sphere over the tick, Bullet integrates v += dt F/m (exactly v += dt a_sph;
        applied at the centre, so no torque), adds gravity, then its contact solver corrects the
        velocities (sphere-sphere contacts: the geometric constraints). A force, not
        resetBaseVelocity: the same velocity, but 0.7 us a sphere against 15-25 us (measured
        here, pybullet 3.2.7, on spheres that Bullet has just stepped)."""
        pb, cid = pybullet(), self.rigid.client_id
        uids = self._uid[st.ids].tolist()
        self._row_of_uid[uids] = np.arange(st.n)
        force = (st.m[:, None] * a).tolist()
        for u, f, x in zip(uids, force, st.x.tolist(), strict=True):
            pb.applyExternalForce(u, -1, f, x, pb.WORLD_FRAME, physicsClientId=cid)
        lap("forces_to_bullet")
        self.rigid.step()
        lap("bullet")
        # the new state, kept in this tick's LP-grid order
        if st.n:
            st.x[:] = [pb.getBasePositionAndOrientation(u, physicsClientId=cid)[0] for u in uids]
            st.v[:] = [pb.getBaseVelocity(u, physicsClientId=cid)[0] for u in uids]
        if self.world.scene.bodies:
            self.poses.update()  # the bodies' poses for the faces of their contacts
        lap("state_from_bullet")
        out = self._contacts(lp, dt)
        lap("contacts")
        return out

    def _contacts(self, lp: LPGrid, dt: float) -> StepContacts:
        """The tick's contacts: sphere-solid ones as impulse records ON the solid (keys: surface,
        face, LP cell of the particle; vec: impulse, point on the solid, outward normal), and the
        bodies' own contacts as RigidWorld.contacts() gives them. The paper reads the impulses
        back from Bullet's collisions (section 3.2), decoded by sim.rigid.contact_points."""
        solids = self._solid_of_uid
        cp = contact_points(self.rigid.client_id, dt)
        a_solid = np.array([u in solids for u in cp.uid_a.tolist()], dtype=bool)
        b_solid = np.array([u in solids for u in cp.uid_b.tolist()], dtype=bool)
        touch = (a_solid | b_solid) & cp.active
        fluid = np.flatnonzero(touch & ~(a_solid & b_solid))
        rigid = self._rigid_contacts(cp, np.flatnonzero(touch & a_solid & b_solid))
        m = fluid.shape[0]
        keys = np.zeros((m, 3), dtype=np.int64)
        vec = np.zeros((m, 9))
        if m == 0:
            return StepContacts(keys, vec, rigid)
        solid_is_a = a_solid[fluid]
        sgn = np.where(solid_is_a, 1.0, -1.0)[:, None]
        vec[:, :3] = sgn * cp.impulse[fluid]  # the impulse on the solid
        vec[:, 3:6] = np.where(solid_is_a[:, None], cp.position_a[fluid], cp.position_b[fluid])
        vec[:, 6:9] = -sgn * cp.normal[fluid]  # outward: from the solid towards the sphere
        solid_uid = np.where(solid_is_a, cp.uid_a[fluid], cp.uid_b[fluid])
        sphere = np.where(solid_is_a, cp.uid_b[fluid], cp.uid_a[fluid])
        info = np.array([solids[u] for u in solid_uid.tolist()])
        keys[:, 0] = info[:, 0]
        face = info[:, 2].copy()
        _closest_faces(
            self.world.solids,
            info[:, 1].copy(),
            np.ascontiguousarray(vec[:, 3:6]),
            self.poses.poses.rot,
            self.poses.poses.pos,
            face,
        )
        keys[:, 1] = face
        keys[:, 2] = lp.cell_sorted[self._row_of_uid[sphere]]
        return StepContacts(keys, vec, rigid)

    def _rigid_contacts(self, cp, rows: np.ndarray) -> RigidContacts | None:
        """Contacts between solids with a dynamic body among them, in RigidWorld.contacts()'s
        canonical order (body a dynamic); None when there are none."""
        dyn = self._body_uids
        names = self._uid_names
        a_n, b_n, pos, nrm, imp = [], [], [], [], []
        for k in rows.tolist():
            ua, ub = int(cp.uid_a[k]), int(cp.uid_b[k])
            if ua not in dyn and ub not in dyn:
                continue
            swap = ua not in dyn
            a_n.append(names[ub if swap else ua])
            b_n.append(names[ua if swap else ub])
            pos.append(cp.position_a[k] if swap else cp.position_b[k])
            nrm.append(-cp.normal[k] if swap else cp.normal[k])
            imp.append(-cp.impulse[k] if swap else cp.impulse[k])
        if not a_n:
            return None
        return RigidContacts(
            tuple(a_n),
            tuple(b_n),
            np.asarray(pos, dtype=np.float64).reshape(-1, 3),
            np.asarray(nrm).reshape(-1, 3),
            np.asarray(imp).reshape(-1, 3),
        )

    def removed(self, gone: np.ndarray) -> None:
        """A particle removed from the run is removed from Bullet too."""
        pb = pybullet()
        for u in self._uid[gone].tolist():
            pb.removeBody(u, physicsClientId=self.rigid.client_id)
        self._uid[gone] = -1
