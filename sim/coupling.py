"""How the fluid meets the solids: the part of the time step after the SPH forces.

A coupling takes the fluid with its SPH accelerations and advances it, with the rigid bodies,
by one step; it returns the step's contact records. Two implement the same small interface:

- `ConstraintCoupling` (`[fluid] coupling = "constraints"`, the default): the particles are
  spheres kept apart and off every solid by geometric constraints on their predicted positions
  (sim.sph.constraints, sim.sph.boundary); every correction is an impulse on the solid it hit,
  which Bullet then applies to the bodies before it steps them.
- `BulletSpheres` (`coupling = "bullet"`, sim.bullet_coupling): the paper's section 3.2, every
  particle a Bullet sphere pushed by the SPH forces; Bullet's contact solver keeps them apart.
"""

from typing import NamedTuple, Protocol

import numpy as np

from tsim.sim.energy import EnergyBudget, implied_energy, potential_energy
from tsim.sim.fill import PAIR_RELAXATION
from tsim.sim.particles import ParticleStore
from tsim.sim.rigid import RigidContacts, RigidWorld
from tsim.sim.sph.boundary import ContactSlots, compact_contacts, count_contacts, empty_slots, project_solids
from tsim.sim.sph.constraints import add_rows, project_pairs, velocity_from_positions
from tsim.sim.sph.forces import predict
from tsim.sim.sph.grid import LPGrid
from tsim.sim.sph.rows import Rows
from tsim.sim.world import SolidPoses, World


class StepContacts(NamedTuple):
    """One step's contacts: fluid-solid records keys (M,3) int64 = surface, face, LP cell and
    vec (M,9) = impulse on the solid (N s), contact point, outward normal; and the contacts of
    the bodies among the solids (None: none)."""

    keys: np.ndarray
    vec: np.ndarray
    rigid: RigidContacts | None


class Coupling(Protocol):
    """The interface the solver steps a coupling by."""

    # whether the SPH forces carry gravity (Bullet's spheres get it from Bullet), and whether
    # the closed domain walls' kernel terms act (their impulses go to the contact slots)
    sph_gravity: bool
    wall_terms: bool
    mesh_terms: bool  # the mesh solids' kernel terms (sim.sph.mesh_terms) act
    # the fill: the paper's lattice of touching spheres instead of the one fitted to each volume,
    # and whether the set-up may shift particles (False: spheres must start where they are put)
    touching_lattice: bool
    initial_shifting: bool

    def start(self, st: ParticleStore) -> None:
        """The fluid at t = 0 (in id order) is set: take it over (a work group of the store's, if
        the coupling needs per-particle arrays of its own)."""

    def advance(
        self,
        st: ParticleStore,
        a: np.ndarray,
        lp: LPGrid,
        slots: ContactSlots,
        dt: float,
        lap,
        energy: EnergyBudget,
        shift: np.ndarray | None = None,
    ) -> StepContacts:
        """Advance the fluid (accelerations a, the particles in lp's order) and the bodies by dt;
        lap(name) closes a phase of the step's timing; the work of the constraints (and of the
        shifting) goes to energy (sim.energy), where the coupling measures it; `shift` (N,3),
        the particle shifting's displacement, moves the positions alone after the velocities."""

    def removed(self, gone: np.ndarray) -> None:
        """Particles left the run (the store has dropped their rows): gone, their ids."""


class ConstraintCoupling:
    """The default coupling: symplectic Euler prediction, then `iterations` Jacobi passes of the
    pair constraint (spheres of contact_distance) and the solid constraints (walls and meshes,
    each correction logged as an impulse m_i dx / dt on the solid), velocities from the
    corrected positions; the solids' impulses go to Bullet's bodies, Bullet steps them."""

    sph_gravity = True
    touching_lattice = False
    initial_shifting = True

    def __init__(self, world: World, rigid: RigidWorld, poses: SolidPoses) -> None:
        self.world, self.rigid, self.poses = world, rigid, poses
        self.wall_terms = bool(world.walls.closed.any())  # whether any wall is closed
        self.mesh_terms = True  # the mesh solids' kernel terms act too (sim.sph.mesh_terms)
        self._rows: _ConstraintRows | None = None

    def start(self, st: ParticleStore) -> None:
        self._rows = st.rows(_ConstraintRows)

    def advance(
        self,
        st: ParticleStore,
        a: np.ndarray,
        lp: LPGrid,
        slots: ContactSlots,
        dt: float,
        lap,
        energy: EnergyBudget,
        shift: np.ndarray | None = None,
    ) -> StepContacts:
        w, p, r = self.world, self.world.params, self._rows
        predict(st.x, st.v, a, dt, r.xp)
        lap("forces")
        # sphere non-penetration between particles, then against every solid; the energy of the
        # predicted motion before and after each (sim.energy: what the projections did to it)
        g = w.scene.gravity
        inv_dt = 1.0 / dt
        e0 = implied_energy(st.x, r.xp, st.m, inv_dt, g[0], g[1], g[2])
        jscale = np.multiply(st.m, 1.0 / dt, out=r.jscale)
        # the safety net acts on the pairs the step brings closer ("wendland"), or on every pair
        # closer than its distance (the paper's)
        x0 = st.x if p.contact_approaching else st.x[:0]
        for _ in range(w.scene.fluid.iterations):
            project_pairs(r.xp, lp.nbr, lp.count, lp.images, p.contact_distance, PAIR_RELAXATION, r.corr, x0)
            add_rows(r.xp, r.corr)
            e1 = implied_energy(st.x, r.xp, st.m, inv_dt, g[0], g[1], g[2])
            project_solids(r.xp, w.walls, w.solids, self.poses.poses, p.wall_distance, jscale, slots)
            e2 = implied_energy(st.x, r.xp, st.m, inv_dt, g[0], g[1], g[2])
            energy.pairs += e1 - e0
            energy.solids += e2 - e1
            e0 = e2
        velocity_from_positions(st.x, r.xp, 1.0 / dt, st.v)
        st.x, r.xp = r.xp, st.x
        if shift is not None:
            # particle shifting: the positions alone, after the velocities are set, and kept off
            # the solids without an impulse (no momentum is exchanged)
            pe0 = potential_energy(st.x, st.m, g[0], g[1], g[2])
            add_rows(st.x, shift)
            r.scratch.count[:] = 0
            project_solids(st.x, w.walls, w.solids, self.poses.poses, p.wall_distance, r.zeros, r.scratch)
            r.scratch.count[:] = 0
            energy.shifting += potential_energy(st.x, st.m, g[0], g[1], g[2]) - pe0
        lap("constraints")
        m = count_contacts(slots)
        keys = np.empty((m, 3), dtype=np.int64)
        vec = np.empty((m, 9))
        compact_contacts(slots, lp.cell_sorted, keys, vec)
        lap("impulses")
        rigid = self._step_bodies(keys, vec)
        lap("bullet")
        return StepContacts(keys, vec, rigid)

    def _step_bodies(self, keys: np.ndarray, vec: np.ndarray) -> RigidContacts | None:
        """The fluid's impulses to Bullet's bodies (force and torque about the COM), Bullet's
        step, the bodies' contacts and new poses."""
        bodies = self.world.scene.bodies
        if not bodies:
            return None
        pos, _ = self.rigid.poses()
        ids = self.world.body_surfaces
        for b in range(len(bodies)):
            sel = keys[:, 0] == ids[b]
            if np.any(sel):
                j = vec[sel, :3]
                arm = vec[sel, 3:6] - pos[b]
                self.rigid.apply_impulse(b, j.sum(axis=0), np.cross(arm, j).sum(axis=0))
        self.rigid.step()
        rc = self.rigid.contacts()
        self.poses.update()
        return rc

    def removed(self, gone: np.ndarray) -> None:
        pass  # its arrays are the store's work group: the store cut them


class _ConstraintRows(Rows):
    """The constraint coupling's per-particle arrays (a work group of the particle store)."""

    ROWS = ("xp", "corr", "jscale", "zeros", "scratch")

    def __init__(self, n: int) -> None:
        # written before they are read each step: the predicted positions (which trade places
        # with the store's x), the pair corrections, the impulse scales m / dt
        self.xp = np.zeros((n, 3))
        self.corr = np.zeros((n, 3))
        self.jscale = np.zeros(n)
        self.zeros = np.zeros(n)  # no impulse scale: the shifting's projection moves, logs nothing
        self.scratch = empty_slots(n)  # the slots of that projection, emptied before and after
