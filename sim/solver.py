"""One run of tsim: the time step of the paper's section 3.2 and the output frames.

`Simulation(scene)` sets the run up (sim.world: the solids, the domain, the derived parameters,
Bullet; sim.fill: the water at rest), takes the scene's coupling (sim.coupling), then `step()`
advances everything by one time step and `frames()` hands out one Frame every 1/fps, with only
the outputs its consumer asks for.
"""

import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from enum import IntEnum
from typing import TYPE_CHECKING

import numba
import numpy as np
from numba import njit, prange

from tsim.sim import fill
from tsim.sim.bullet_coupling import BulletSpheres
from tsim.sim.contacts import ContactAccumulator
from tsim.sim.coupling import ConstraintCoupling, Coupling
from tsim.sim.energy import EnergyBudget, elastic_rate, fluid_energy, power
from tsim.sim.faces import WALL_FACES
from tsim.sim.force_history import ForceHistory, reference_points
from tsim.sim.gauges import GaugeSampler, solid_face, solid_top
from tsim.sim.particles import ParticleStore
from tsim.sim.scene import Scene, SceneError, check_fits_in_memory, scene_to_dict
from tsim.sim.sph.boundary import (
    empty_slots,
    wall_concentration,
    wall_density_rate,
    wall_normalisation,
    wall_pressure_force,
)
from tsim.sim.sph.colour import colour_field
from tsim.sim.sph.eos import apply_eos
from tsim.sim.sph.forces import (
    SHIFT_FREE,
    SHIFT_STEP_LIMIT,
    SHIFT_VICINITY,
    SHIFT_WALL_BAND,
    Kernel,
    SPHConstants,
    accelerations,
    density_pressure,
    density_rate,
    integrate_density,
    shift_displacement,
    wendland_accelerations,
)
from tsim.sim.sph.grid import LPGrid, wrapped
from tsim.sim.sph.mesh_terms import (
    build_mesh_cells,
    empty_near,
    mesh_concentration,
    mesh_density_rate,
    mesh_normalisation,
    mesh_pressure_force,
    near_solids,
)
from tsim.sim.sph.rows import Rows
from tsim.sim.state import (
    BodyStates,
    Checkpoint,
    ColourField,
    Frame,
    FrameStats,
    SurfaceKind,
    WavemakerStates,
)
from tsim.sim.world import SolidPoses, Surface, build_world

if TYPE_CHECKING:
    import trimesh

__all__ = ["FRAME_OUTPUTS", "Simulation", "SimulationBlowup", "Surface"]

# what a frame can carry besides its statistics (Simulation.frames(outputs=...))
FRAME_OUTPUTS = frozenset({"fluid", "contacts", "colour", "bodies", "gauges", "forces"})


class ParticleFlag(IntEnum):
    """What the end-of-step scan finds a particle to be."""

    OK = 0
    OUTSIDE = 1  # left the domain box (through a face of a non-periodic axis): removed from the run
    NON_FINITE = 2  # NaN or infinite position or velocity: the run has blown up


class SimulationBlowup(RuntimeError):
    """The run became numerically unstable (NaN or runaway speed); frames before it are valid."""


@njit(cache=True, parallel=True)
def _scan(
    x: np.ndarray, v: np.ndarray, lo: np.ndarray, hi: np.ndarray, period: np.ndarray, out_flag: np.ndarray
):
    """Flags every particle (ParticleFlag) and brings those that crossed a periodic face (period
    (3,) > 0 along x, y) back in through the opposite one; returns (max speed^2, particles flagged)."""
    n = x.shape[0]
    v2 = np.zeros(n)
    for i in prange(n):
        s = v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2
        f = ParticleFlag.OK
        if not (np.isfinite(s) and np.isfinite(x[i, 0]) and np.isfinite(x[i, 1]) and np.isfinite(x[i, 2])):
            f = ParticleFlag.NON_FINITE
            s = 0.0
        else:
            for d in range(3):
                if period[d] > 0.0:
                    x[i, d] = wrapped(x[i, d], lo[d], period[d])
                elif x[i, d] < lo[d] or x[i, d] > hi[d]:
                    f = ParticleFlag.OUTSIDE
        out_flag[i] = f
        v2[i] = s
    flagged = 0
    fastest = 0.0  # v2's largest by a plain loop (numba's ndarray.max compiles in half a second)
    for i in range(n):
        if out_flag[i] != ParticleFlag.OK:
            flagged += 1
        fastest = max(fastest, v2[i])
    return fastest, flagged


class _SPHBuffers(Rows):
    """The per-particle arrays the density and force passes write, reused every step (a work
    group of the particle store, which sizes them)."""

    ROWS = (
        "a",
        "drho",
        "drho_wall",
        "wall_norm",
        "corr",
        "flag",
        "grad_conc",
        "lam",
        "shift",
        "a_visc",
        "drho_diffusion",
        "rho_old",
        "p_old",
        "wall_conc",
        "slots",
        "near",
    )

    def __init__(self, n: int) -> None:
        self.a = np.zeros((n, 3))  # accelerations
        self.drho = np.zeros(n)  # continuity density rate
        self.drho_wall = np.zeros(n)  # the walls' share of it
        self.wall_norm = np.zeros((n, 6))  # the walls' and meshes' share of the correction matrix
        self.corr = np.zeros((n, 6))  # the kernel gradient correction matrix L
        self.grad_conc = np.zeros((n, 3))  # the shifting's concentration gradient
        self.lam = np.zeros(n)  # the smallest eigenvalue of the correction's matrix M
        self.shift = np.zeros((n, 3))  # the step's shifting displacement
        self.a_visc = np.zeros((n, 3))  # the viscous share of a (the energy budget)
        self.drho_diffusion = np.zeros(n)  # the density diffusion's share of drho
        self.rho_old = np.zeros(n)  # the density and pressure at the step's start
        self.p_old = np.zeros(n)
        self.wall_conc = np.zeros(n)  # the solids' share of the concentration (the shifting does not read it)
        self.flag = np.zeros(n, dtype=np.int8)  # ParticleFlag
        self.slots = empty_slots(n)  # the step's contact records, per particle
        self.near = empty_near(n)  # the mesh solids near each particle this step (mesh terms)
        # the concentration the solid terms' gate reads (the store's conc, + the meshes' share)
        self.gate_conc = np.zeros(0)


class _PhaseClock:
    """Wall seconds spent in each phase of step(), summed over the run."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self._last = 0.0

    def start(self):
        self._last = time.perf_counter()
        return self.lap

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.seconds[name] = self.seconds.get(name, 0.0) + (now - self._last)
        self._last = now


# A checkpoint's limits (Simulation.check_checkpoint). Steps: 2^53, the largest count a float64
# holds exactly (the frames' statistics and the query tables take it as a number); a real run is
# billions of steps short of it.
CHECKPOINT_MAX_STEPS = 2**53
# A mass is copied from step to step, never computed: a checkpoint's equals the fill's to the bit;
# 1e-9 only leaves room for a fill computed in another order (threads), far below any effect.
CHECKPOINT_MASS_RTOL = 1e-9
# Bullet keeps its quaternions normalised to round-off (1e-15): 1e-6 is any honest one's, and a
# zero or a scaled quaternion (which Bullet turns into NaN poses) is far outside it.
CHECKPOINT_QUATERNION_TOLERANCE = 1e-6


class Simulation:
    """A tsim run: SPH fluid with geometric constraints (or Bullet spheres), solids and bodies in
    Bullet. Construct it from a validated Scene, then iterate `frames()`; `step()` advances one
    time step. `threads` sets numba's threads for this run's own calls only."""

    def __init__(self, scene: Scene, *, threads: int | None = None) -> None:
        check_fits_in_memory(scene)  # SceneError before anything is allocated
        self.scene = scene
        self.threads = None if threads is None else int(threads)
        self._t_start = time.perf_counter()
        self.world, self.rigid = build_world(scene)
        try:
            with self._numba_threads():
                self._start()
        except BaseException:
            self.rigid.close()
            raise

    def _start(self) -> None:
        w = self.world
        self._solid_poses = SolidPoses(w, self.rigid)
        cls = BulletSpheres if self.scene.fluid.coupling == "bullet" else ConstraintCoupling
        self.coupling: Coupling = cls(w, self.rigid, self._solid_poses)
        # the water: the lattice of eq. (5), every particle rho0 times the volume it fills
        self.state, self.water_mass, tops = fill.fill(
            w, self._solid_poses.poses, touching=self.coupling.touching_lattice
        )
        self.initial_particles = self.state.n
        # every particle's mass by its id, as the fill made it (a run never changes a mass; the
        # inflows' particles weigh the nominal mass): what a checkpoint's masses are checked against
        self._fill_mass = np.zeros(self.state.n)
        self._fill_mass[self.state.ids] = self.state.m
        columns = max(64, int(1.5 * self.scene.fluid.neighbours) + 16)
        self.lp = LPGrid(w.grid, self.state, columns, self._skin())
        self._buf = self.state.rows(_SPHBuffers)
        # the walls' kernel terms (sim.sph.boundary.wall_table) are those of Wendland C2
        self._wall_terms = w.kernel == Kernel.WENDLAND and self.coupling.wall_terms
        shifting = w.kernel == Kernel.WENDLAND and self.coupling.initial_shifting
        # the mesh solids' kernel terms (sim.sph.mesh_terms): the terrain and the structures; the
        # wavemakers' paddles and the bodies are held by their constraints alone (measured with
        # the terms on a body: a half-density box sank from 0.15 m to 0.06 m, its fluid impulse
        # 0.957 of its weight; not understood yet)
        self._mesh_active = np.zeros(len(w.solid_bounds), dtype=np.bool_)
        self._mesh_active[: w.first_wavemaker] = True
        self._mesh_terms = (
            self.scene.fluid.mesh_terms
            and w.kernel == Kernel.WENDLAND
            and self.coupling.mesh_terms
            and bool(self._mesh_active.any())
        )
        # the walls whose kernel terms act: a floor under the terrain leaves them to its mesh's
        self._terms_walls = w.terms_walls(self._mesh_terms)
        # how each bucket cell finds its particles' mesh terms: one plane's in closed form, a
        # static solid's gentle curvature from its map, face by face elsewhere
        self._mesh_cells = (
            build_mesh_cells(
                w.solids_in_reach,
                self._terms_walls,
                self._solid_poses.poses,
                self._mesh_active,
                w.params.h,
                self.scene.gravity,
            )
            if self._mesh_terms
            else None
        )
        self._solid_motion = tuple(np.zeros((len(w.solid_bounds), 3)) for _ in range(3))  # v, omega, centre
        fill.relax(
            w,
            self._solid_poses.poses,
            self.state,
            self.lp,
            shifting=shifting,
            wall_terms=self._wall_terms,
            mesh_active=self._mesh_active if self._mesh_terms else None,
            terms_walls=self._terms_walls,
            mesh_cells=self._mesh_cells,
        )
        fill.initial_density(w, self.state, tops)
        self.coupling.start(self.state)
        # SPH without gravity where Bullet applies it (to its spheres)
        self._sph = w.constants if self.coupling.sph_gravity else w.constants._replace(gx=0.0, gy=0.0, gz=0.0)
        self.n_frames = int(math.floor(self.scene.run.duration * self.scene.run.fps + 1e-9)) + 1
        self.time = 0.0
        self.step_count = 0
        self.frame_index = 0
        self.lost = 0
        # the inflows (sim.inflow): particles entered, the next one's id, and per inflow the volume
        # summed and not yet emitted (m^3) and the layers emitted
        self.entered = 0
        self.next_id = self.initial_particles
        self._inflow_volume = [0.0] * len(w.inflows)
        self._inflow_layers = [0] * len(w.inflows)
        self._contacts = ContactAccumulator(tuple(s.name for s in w.surfaces))
        self._energy = EnergyBudget()  # the work of each mechanism on the fluid (sim.energy)
        self._clock = _PhaseClock()
        self._gauges = GaugeSampler(
            self.scene.gauges,
            h=w.params.h,
            spacing=self.scene.fluid.spacing,
            bed_height=solid_top(w) if self.scene.gauges else None,
            faces=solid_face(w, 0.5 * self.scene.fluid.spacing) if self.scene.gauges else None,
            period=w.period[:2],
        )
        for k, i in enumerate(self._gauges.level_indices):
            if not np.isfinite(self._gauges.bed[k]):  # an unbounded scene's domain is its contents'
                g = self.scene.gauges[i]
                raise SceneError(
                    f"{w.source}: gauge[{i}].at = {list(g.at)}: expected a point inside the domain "
                    f"(min = {w.lo.tolist()}, max = {w.hi.tolist()})"
                )
        self._loads = self._force_history(0.0)

    def _force_history(self, t: float) -> ForceHistory:
        w = self.world
        forces = ForceHistory(
            self.surface_names, reference_points(w), w.body_surfaces, self.scene.run.force_rate
        )
        forces.start(t)
        return forces

    # ------------------------------------------------------------------ the time step
    def step(self, outputs=FRAME_OUTPUTS) -> None:
        """Advance the fluid and the bodies by one time step dt. `outputs`: what the next frame
        will carry (frames()'s): the step samples the gauges and the force history, and keeps its
        contact records for the frame, only where they are asked for."""
        with self._numba_threads():
            self._step(frozenset(outputs))

    def _step(self, outputs: frozenset) -> None:
        st, h, dt, lap = self.state, self.world.params.h, self.dt, self._clock.start()
        zone = None
        if st.n:
            # 1. LP grid and neighbour list (shared by the density, force and constraint passes):
            # the last step's if it still holds every pair within h (a Verlet list), else the
            # rows re-sorted and the list rebuilt within h + skin
            self.lp.refresh(h, dt, lap)
            lap("neighbours")
            # 2.-3. density and EOS; the inflows' buffer zones hydrostatic
            self._density(self._sph, dt, wall_terms=self._wall_terms)
            if self.world.inflows:
                zone = self._buffer_zones(self.time + 0.5 * dt)
            lap("density")
            # 4. forces: pressure (eq. 3), viscosity, gravity
            self._forces(self._sph, dt, wall_terms=self._wall_terms)
            lap("forces")
        # the bodies' centres of mass the fluid's impulses are applied about
        forces = "forces" in outputs
        com = (
            self._solid_poses.poses.pos[self.world.n_static :].copy()
            if forces and self.scene.bodies
            else None
        )
        # the wavemakers where they will be at the step's end: the constraints push the predicted
        # positions out of them there
        if self.world.wavemakers:
            self._solid_poses.move_wavemakers(self.time + dt)
        # 5.-7. integrate, the constraints or Bullet's spheres, the bodies: the coupling's part
        if zone is not None:
            # the buffer's particles go on at the imposed velocity: no acceleration, and through
            # the constraints as the rest (a rigid buffer would kick the water it releases)
            rows, u = zone
            st.v[rows], self._buf.a[rows] = u, 0.0
        shift = self._buf.shift if (self._sph.shifting and st.n) else None
        keys, vec, rigid = self.coupling.advance(
            st, self._buf.a, self.lp, self._buf.slots, dt, lap, self._energy, shift
        )
        if zone is not None:
            st.v[rows] = u
        t_prev = self.time
        self.time += dt
        self.step_count += 1
        # 8. the impulse log (the frame's contacts) and the force history, from the step's records
        self._contacts.add(self.time, keys, vec, rigid, keep="contacts" in outputs)
        if forces:
            self._loads.add(self.time, keys, vec, rigid, com)
        # 9. the checks: particles out of the domain removed, a NaN or a runaway particle stops the run
        if st.n:
            self._check_particles()
        lap("checks")
        # 10. the inflows' new particles, in layers at their faces
        if self.world.inflows:
            self._enter(t_prev, dt)
            lap("inflow")
        # 11. the gauges due in this step, sampled at its end
        if len(self._gauges) and "gauges" in outputs:
            due = self._gauges.due(t_prev, self.time)
            if due.any():
                self._gauges.sample(self.time, self.state, due, (keys, vec, dt))
            lap("gauges")

    def _density(self, sph: SPHConstants, dt: float, *, wall_terms: bool) -> None:
        """This step's density and pressure, by the scene's formulation; with wall_terms, the
        closed walls' share of the continuity equation too."""
        st, b, w = self.state, self._buf, self.world
        if w.kernel == Kernel.PAPER:
            # eq. (1) with poly6 (eq. 7), EOS (eq. 10 / 11)
            density_pressure(st.x, st.m, self.lp.nbr, self.lp.count, self.lp.images, sph, st.rho, st.p)
            return
        # the continuity equation (with delta-SPH diffusion), EOS; the kernel gradient
        # correction and the concentration in the same pass
        h = w.params.h
        kw = self._terms_walls
        wall_normalisation(st.x, kw if wall_terms else w.no_walls, h, b.wall_norm)
        b.gate_conc = st.conc  # the last step's concentration, before the pass overwrites it
        if self._mesh_terms:
            near_solids(
                st.x,
                kw,
                w.solids_in_reach,
                self._solid_poses.poses,
                self._mesh_active,
                h,
                self.scene.gravity,
                st.conc,
                b.near,
                self._mesh_cells,
            )
            mesh_normalisation(b.near, b.wall_norm)
            b.gate_conc = st.conc + b.near.share
        if wall_terms:
            wall_density_rate(st.x, st.v, st.rho, kw, h, b.gate_conc, b.drho_wall, b.slots)
        elif self._mesh_terms:
            b.drho_wall[:] = 0.0
        if self._mesh_terms:
            mesh_density_rate(st.v, st.rho, b.near, *self._motion(), b.drho_wall)
        lp = self.lp
        # fmt: off
        density_rate(
            st.x, st.v, st.m, st.rho, lp.nbr, lp.count, lp.images, sph, b.wall_norm, b.drho, b.corr, st.conc,
            b.grad_conc, b.lam, b.drho_diffusion,
        )
        # fmt: on
        if wall_terms or self._mesh_terms:
            b.drho += b.drho_wall
        b.rho_old[:] = st.rho
        b.p_old[:] = st.p
        integrate_density(st.rho, b.drho, dt, sph, st.p)
        self._energy.diffusion += dt * elastic_rate(st.m, b.rho_old, b.p_old, st.rho, st.p, b.drho_diffusion)
        if sph.shifting:
            self._shift_displacement(dt)

    def _shift_displacement(self, dt: float) -> None:
        """[fluid] shifting = "sun2017": this step's shifting displacement (Sun et al. 2017),
        dr = -A h v_max dt grad C (the closed walls' share of grad C included), none at the free
        surface, tangential near it, and only along a closed wall within SHIFT_WALL_BAND
        spacings of it; applied after the constraints (sim.coupling)."""
        st, b, w = self.state, self._buf, self.world
        h, spacing = w.params.h, self.scene.fluid.spacing
        if self._wall_terms:
            wall_concentration(st.x, self._terms_walls, h, b.wall_conc, b.grad_conc)
        if self._mesh_terms:
            mesh_concentration(b.near, w.walls.table, h, b.wall_conc, b.grad_conc)
        coefficient = self.scene.fluid.shifting_coefficient * h * w.params.v_max * dt
        # fmt: off
        shift_displacement(
            b.grad_conc, b.lam, coefficient, SHIFT_STEP_LIMIT * spacing, SHIFT_FREE, SHIFT_VICINITY, b.shift
        )
        # fmt: on
        for ax, lower, plane in w.closed_faces():
            near = (st.x[:, ax] - plane if lower else plane - st.x[:, ax]) < SHIFT_WALL_BAND * spacing
            b.shift[near, ax] = 0.0

    def _skin(self) -> float:
        """The neighbour list's skin, m: [fluid] neighbour_skin h, and with periodic axes no more
        than half the shortest period less h (a pair is then within h + skin through one image
        at most)."""
        h, period = self.world.params.h, self.world.grid.period
        skin = self.scene.fluid.neighbour_skin * h
        if (period > 0.0).any():
            skin = min(skin, max(0.5 * float(period[period > 0.0].min()) - h, 0.0))
        return skin

    def _motion(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every mesh solid's linear velocity, angular velocity and the point the first is of
        (S,3) each, world: the bodies' from Bullet (at their centres of mass), zero for the
        static solids (the wavemakers take no mesh terms)."""
        v, omega, centre = self._solid_motion
        k = self.world.n_static
        if self.scene.bodies and self._mesh_active[k:].any():
            v[k:], omega[k:] = self.rigid.velocities()
            centre[k:] = self._solid_poses.poses.pos[k:]
        return v, omega, centre

    def _forces(self, sph: SPHConstants, dt: float, *, wall_terms: bool) -> None:
        """Every particle's acceleration, by the scene's formulation; with wall_terms, the closed
        walls' pressure too (its impulses go to the contact slots)."""
        st, b, w = self.state, self._buf, self.world
        if w.kernel == Kernel.PAPER:
            # symmetric pressure (eq. 3, spiky), viscosity (eqs. 4, 9), gravity
            lp = self.lp
            accelerations(st.x, st.v, st.m, st.rho, st.p, lp.nbr, lp.count, lp.images, sph, b.a, b.a_visc)
            self._energy.viscosity += dt * power(st.m, st.v, b.a, b.a_visc, dt)
            return
        # symmetric pressure (eq. 3) with the corrected kernel gradient, viscosity, gravity
        lp = self.lp
        # fmt: off
        wendland_accelerations(
            st.x, st.v, st.m, st.rho, st.p, lp.nbr, lp.count, lp.images, sph, b.corr, b.a, b.a_visc
        )
        # fmt: on
        if wall_terms:
            wall_pressure_force(
                st.x,
                st.v,
                st.m,
                st.rho,
                st.p,
                self._terms_walls,
                w.params.h,
                self.scene.gravity,
                0.0,  # free-slip walls: no viscosity against the mirror (no-slip, tried: docs/validation.md)
                dt,
                b.gate_conc,
                b.a,
                b.slots,
            )
        if self._mesh_terms:
            # fmt: off
            mesh_pressure_force(st.m, st.rho, st.p, b.near, w.solids.surface, dt, b.a, b.slots)
            # fmt: on
        self._energy.viscosity += dt * power(st.m, st.v, b.a, b.a_visc, dt)

    def _buffer_zones(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The particles in the inflows' buffer zones at time t (the step's middle): their density
        set hydrostatic below the level bed + h(t), and pressure by the EOS, for this step's
        forces; returns (their rows, imposed velocities (K,3)), None if none."""
        st = self.state
        rows, depth, vel = [], [], []
        for f in self.world.inflows:
            h, u = f.series.at(t)
            k = np.flatnonzero(f.zone(st.x, h))
            if k.size:
                rows.append(k)
                depth.append(f.bed + h - st.x[k, 2])
                vel.append(np.tile(u * f.inward, (k.size, 1)))
        if not rows:
            return None
        k = np.concatenate(rows)
        st.rho[k], st.p[k] = self._hydrostatic(np.concatenate(depth))
        return k, np.concatenate(vel)

    def _hydrostatic(self, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The density and pressure (by the scene's EOS) of water `depth` (m) under its level."""
        w, sc = self.world, self.scene
        rho = fill.hydrostatic_density(depth, sc, w.params)
        p = np.zeros_like(rho)
        c = w.constants
        apply_eos(rho, p, c.eos, c.rho0, c.stiffness, c.gamma)
        return rho, p

    def _enter(self, t: float, dt: float) -> None:
        """The step (t, t + dt) of every inflow: its volume summed, the layers it completes added
        to the run (appended to the state, every per-particle array grown), with new ids, the
        nominal mass, the imposed velocity and the hydrostatic density."""
        w = self.world
        vp = w.params.mass / w.params.rho0  # the lattice's volume per particle, s^3 / sqrt(2)
        xs, vs, depth = [], [], []
        for i, f in enumerate(w.inflows):
            x, self._inflow_volume[i], self._inflow_layers[i] = f.emit(
                self._inflow_volume[i], self._inflow_layers[i], t, dt, vp
            )
            if x.shape[0]:
                h, u = f.series.at(t + 0.5 * dt)
                xs.append(x)
                vs.append(np.tile(u * f.inward, (x.shape[0], 1)))
                depth.append(f.bed + h - x[:, 2])
        if not xs:
            return
        x, v = np.concatenate(xs), np.concatenate(vs)
        k = x.shape[0]
        rho, p = self._hydrostatic(np.concatenate(depth))
        ids = np.arange(self.next_id, self.next_id + k, dtype=np.int64)
        self.state.append(x, v, rho, p, ids, np.full(k, w.params.mass))
        self.next_id += k
        self.entered += k

    def _check_particles(self) -> None:
        """Wrap the particles that crossed a periodic face, remove those that left the domain
        through another; stop on NaN or runaway speed."""
        st, b, p = self.state, self._buf, self.world.params
        vmax2, flagged = _scan(st.x, st.v, self.world.lo, self.world.hi, self.world.period, b.flag)
        if flagged:
            bad = int(np.count_nonzero(b.flag == ParticleFlag.NON_FINITE))
            if bad:
                msg = (
                    f"numerical blow-up at t = {self.time:.6g} s (step {self.step_count}): "
                    f"{bad} particles have non-finite position or velocity; "
                    f"frames up to {self.frame_index} are valid. Try a smaller fluid.courant "
                    "or a larger fluid.sound_speed."
                )
                raise SimulationBlowup(msg)
            keep = b.flag[: st.n] == ParticleFlag.OK
            self.lost += int(st.n - keep.sum())
            self.coupling.removed(st.keep(keep))
        if vmax2 > p.runaway_speed**2:
            msg = (
                f"numerical blow-up at t = {self.time:.6g} s (step {self.step_count}): a "
                f"particle reached {math.sqrt(vmax2):.4g} m/s, more than "
                f"{p.runaway_speed:.4g} m/s (0.9 h per step); frames up to "
                f"{self.frame_index} are valid. Try a smaller fluid.courant."
            )
            raise SimulationBlowup(msg)

    @contextmanager
    def _numba_threads(self):
        """numba's thread count for this run's calls, restored afterwards (numba keeps it per
        calling thread: another run or library in the process keeps its own)."""
        if self.threads is None:
            yield
            return
        old = numba.get_num_threads()
        numba.set_num_threads(self.threads)
        try:
            yield
        finally:
            numba.set_num_threads(old)

    # ------------------------------------------------------------------ frames
    def frames(self, *, max_frames: int | None = None, outputs=FRAME_OUTPUTS) -> Iterator[Frame]:
        """Frame 0 (the initial state), then one frame every 1/fps of simulated time. `outputs`
        names what the frames carry besides their statistics (FRAME_OUTPUTS: "fluid",
        "contacts", "colour", "bodies"); what is not asked for is None and is not computed."""
        outputs = frozenset(outputs)
        if outputs - FRAME_OUTPUTS:
            raise ValueError(
                f"unknown frame outputs {sorted(outputs - FRAME_OUTPUTS)}: "
                f"expected some of {sorted(FRAME_OUTPUTS)}"
            )
        total = self.n_frames if max_frames is None else min(self.n_frames, max_frames)
        while self.frame_index < total:
            with self._numba_threads():
                if self.frame_index > 0:
                    for _ in range(self.steps_per_frame):
                        self._step(outputs)
                frame = self._frame(outputs)
            yield frame
            self.frame_index += 1

    def frame(self, outputs=FRAME_OUTPUTS) -> Frame:
        """The frame of the present state: the statistics, and of `outputs` what is asked for
        (the contacts are those since the last frame)."""
        with self._numba_threads():
            return self._frame(outputs)

    def _frame(self, outputs) -> Frame:
        st = self.state
        if st.n:
            # the particles are sorted by the cells of the last step's start: a frame sorts them
            # for its present positions (the colour field needs it, and the statistics' sums
            # then run in one order whatever is asked for; the next step's sort finds them in
            # order, so the run does not depend on it either)
            self.lp.sort()
        speed2 = (st.v**2).sum(axis=1) if st.n else np.zeros(1)
        _, potential, elastic = self.fluid_energy()
        work = self._energy
        stats = FrameStats(
            t=self.time,
            steps=self.step_count,
            dt=self.dt,
            particles=st.n,
            lost=self.lost,
            kinetic_energy=float(0.5 * (st.m * speed2).sum()) if st.n else 0.0,
            max_speed=float(np.sqrt(speed2.max())),
            wall_time=time.perf_counter() - self._t_start,
            entered=self.entered,
            potential_energy=potential,
            elastic_energy=elastic,
            work_pairs=work.pairs,
            work_solids=work.solids,
            work_viscosity=work.viscosity,
            work_diffusion=work.diffusion,
            work_shifting=work.shifting,
        )
        if "contacts" in outputs:
            contacts, rigid = self._contacts.frame(), self._contacts.rigid_frame()
        else:
            contacts = rigid = None
            self._contacts.discard()
        gauges = None
        if "gauges" in outputs:
            if self.frame_index == 0 and self.step_count == 0 and len(self._gauges):
                self._gauges.sample(self.time, st, self._gauges.due(-1.0, self.time))
            gauges = self._gauges.take()
        else:
            self._gauges.discard()
        forces = None
        if "forces" in outputs:
            forces = self._loads.take(self.time)
        else:
            self._loads.discard(self.time)
        return Frame(
            index=self.frame_index,
            time=self.time,
            fluid=self.state.fluid() if "fluid" in outputs else None,
            contacts=contacts,
            rigid_contacts=rigid,
            colour=self._colour() if "colour" in outputs else None,
            bodies=self._bodies() if "bodies" in outputs else None,
            stats=stats,
            gauges=gauges,
            forces=forces,
            wavemakers=self._wavemakers() if "bodies" in outputs and self.world.wavemakers else None,
        )

    def _colour(self) -> ColourField | None:
        st, g = self.state, self.world.grid
        if st.n == 0:
            return None
        # the particles are in the LP order of their present positions (frame() sorted them)
        out = np.zeros(tuple(g.inner + 1), dtype=np.float32)
        colour_field(
            st.x,
            st.rho,
            st.m,
            self.lp.cell_start,
            g.dims,
            g.origin,
            g.cell,
            g.period,
            self.world.params.h,
            self.world.constants.c_poly6,
            out,
        )
        return ColourField(origin=g.origin + g.cell, spacing=g.cell, values=out)

    def _bodies(self) -> BodyStates:
        names = tuple(b.name for b in self.scene.bodies)
        if not names:
            z = np.zeros((0, 3))
            return BodyStates(names, z, np.zeros((0, 4)), z, z)
        pos, _ = self.rigid.poses()
        lin, ang = self.rigid.velocities()
        return BodyStates(names, pos.copy(), self.rigid.quaternions().copy(), lin.copy(), ang.copy())

    def _wavemakers(self) -> WavemakerStates:
        wms = self.world.wavemakers
        return WavemakerStates(
            names=tuple(wm.name for wm in wms),
            position=np.array([wm.position(self.time) for wm in wms]).reshape(-1, 3),
            velocity=np.array([wm.velocity(self.time) for wm in wms]).reshape(-1, 3),
        )

    # ------------------------------------------------------------------ checkpoints
    def checkpoint(self) -> Checkpoint:
        """The state after the frame just handed out (call it between two frames). The run then
        goes on in Bullet's world rebuilt from the checkpoint, as a run resumed from it does
        (RigidWorld.rebuild): what Bullet keeps outside its snapshot (which pairs its broadphase
        holds, the order its solver visits the contacts in) would otherwise make the resumed
        run's bodies part from the unbroken run's within a step."""
        if not isinstance(self.coupling, ConstraintCoupling):
            raise SceneError(
                f"{self.world.source}: fluid.coupling = 'bullet' keeps its fluid in Bullet's spheres: "
                "no checkpoint"
            )
        st = self.state
        cp = Checkpoint(
            frame=self.frame_index,
            time=self.time,
            steps=self.step_count,
            lost=self.lost,
            x=st.x.copy(),
            v=st.v.copy(),
            rho=st.rho.copy(),
            p=st.p.copy(),
            m=st.m.copy(),
            ids=st.ids.copy(),
            conc=st.conc.copy(),
            surface_impulse=self._contacts.total.copy(),
            bodies=self.rigid.base_states(),
            bullet=self.rigid.snapshot(),
            entered=self.entered,
            next_id=self.next_id,
            inflow=tuple(zip(self._inflow_volume, self._inflow_layers, strict=True)),
            energy=tuple(self._energy.as_dict().items()),
        )
        self._bullet_from(cp, trusted=True)  # this run's own snapshot, just taken
        return cp

    def _bullet_from(self, cp: Checkpoint, *, trusted: bool = False) -> None:
        """Bullet's world rebuilt from the checkpoint's snapshot and the solids' poses read from
        it: the one way both a checkpointing run and a resumed one go on from a checkpoint."""
        self.rigid.rebuild(cp.bullet, cp.bodies, trusted=trusted)
        self._solid_poses.update()
        # a wavemaker's pose is its motion's at the checkpoint's time (its phase is the time)
        self._solid_poses.move_wavemakers(float(cp.time))

    def check_checkpoint(self, cp: Checkpoint, *, steps_exact: bool = True) -> None:
        """ValueError, naming the field, the value and what was expected, unless `cp` could be a
        checkpoint of this scene's run: its frame, time and step count those of one of its frames,
        its particles the scene's fill and what its inflows could have let in, each with its own
        mass, finite, inside the domain and slower than a blow-up, its bodies at finite poses
        with unit quaternions. A checkpoint comes from a recording, which is untrusted: every
        value the run would go on from is checked before any is believed. `steps_exact`: the
        step count is frame x steps per frame (False after a forced resume, whose scene may have
        had another time step: then it is only bounded)."""
        p = self.world.params
        n = int(cp.ids.shape[0])
        if not 0 <= cp.frame < self.n_frames:
            raise ValueError(f"frame = {cp.frame}: expected a frame of the run, 0..{self.n_frames - 1}")
        # the frames are 1/fps apart: the run's time is frame x frame_interval to the steps' round-off
        # (1e-13 s over a run), so that half a step is a bound no honest checkpoint comes near
        due = cp.frame * p.frame_interval
        if not abs(cp.time - due) <= 0.5 * p.dt:
            raise ValueError(
                f"t = {cp.time!r}: expected frame {cp.frame}'s time {due:.6g} s (frame x 1/fps, "
                f"to half a step, {0.5 * p.dt:.3g} s)"
            )
        if steps_exact and cp.steps != cp.frame * p.steps_per_frame:
            raise ValueError(
                f"steps = {cp.steps}: expected frame {cp.frame} x {p.steps_per_frame} steps per frame "
                f"= {cp.frame * p.steps_per_frame}"
            )
        if not cp.steps <= CHECKPOINT_MAX_STEPS:
            raise ValueError(f"steps = {cp.steps}: expected at most {CHECKPOINT_MAX_STEPS} (2^53)")
        # what the inflows can have let in by then: their volume flux at their series' largest
        # depth and speed, in particles of the lattice's volume (a layer is emitted only once the
        # volume summed holds it, so the particles entered never exceed the volume that entered)
        vp = p.mass / p.rho0
        most = sum(
            math.ceil(f.series.max_depth * f.series.max_speed * f.width * max(cp.time, 0.0) / vp) + 1
            for f in self.world.inflows
        )
        if not 0 <= cp.entered <= most:
            raise ValueError(
                f"entered = {cp.entered}: expected at most {most} (the particles the scene's "
                f"{len(self.world.inflows)} inflows let in by t = {cp.time:.6g} s at their largest flux)"
            )
        if cp.next_id is not None and cp.next_id != self.initial_particles + cp.entered:
            raise ValueError(
                f"next_id = {cp.next_id}: expected the {self.initial_particles} particles of the fill "
                f"+ the {cp.entered} entered = {self.initial_particles + cp.entered}"
            )
        if n + cp.lost != self.initial_particles + cp.entered:
            raise ValueError(
                f"particles = {n} (and lost = {cp.lost}): expected the scene's {self.initial_particles} "
                f"particles + {cp.entered} entered - those lost, at most "
                f"{self.initial_particles + cp.entered}"
            )
        ids = np.asarray(cp.ids, dtype=np.int64)
        if n and (ids.min() < 0 or ids.max() >= self.initial_particles + cp.entered):
            raise ValueError(
                f"id: particle ids {int(ids.min())}..{int(ids.max())}: expected ids below "
                f"{self.initial_particles + cp.entered} (the fill's and the entered particles')"
            )
        fill_ids = ids < self.initial_particles
        mass = np.where(fill_ids, self._fill_mass[np.where(fill_ids, ids, 0)], p.mass)
        bad = ~(np.abs(np.asarray(cp.m) - mass) <= CHECKPOINT_MASS_RTOL * mass)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"m = {float(cp.m[k])!r} for particle {int(ids[k])}: expected its mass in the "
                f"scene's fill, {mass[k]:.6g} kg (a mass never changes during a run)"
            )
        lo, hi = self.world.lo, self.world.hi
        for name, arr in (("x", cp.x), ("v", cp.v), ("rho", cp.rho), ("p", cp.p), ("conc", cp.conc)):
            if not np.all(np.isfinite(arr)):
                bad = np.count_nonzero(~np.isfinite(arr))
                raise ValueError(f"{name}: expected finite values, found {bad} not")
        outside = np.any((cp.x < lo) | (cp.x > hi), axis=1)
        if outside.any():
            k = int(np.flatnonzero(outside)[0])
            raise ValueError(
                f"x = {cp.x[k].tolist()} for particle {int(ids[k])}: expected a position inside the "
                f"domain (min = {lo.tolist()}, max = {hi.tolist()}; a run removes those that leave it)"
            )
        if n and float(np.sqrt((cp.v**2).sum(axis=1).max())) > p.runaway_speed:
            raise ValueError(
                f"v: a particle at {float(np.sqrt((cp.v**2).sum(axis=1).max())):.4g} m/s: expected at "
                f"most {p.runaway_speed:.4g} m/s (faster stops a run as a blow-up)"
            )
        if n and not np.all(np.asarray(cp.rho) > 0):
            raise ValueError("rho: expected densities > 0")
        self._check_body_states(np.asarray(cp.bodies, dtype=np.float64).reshape(-1, 13))

    def _check_body_states(self, states: np.ndarray) -> None:
        """ValueError unless every body's state (sim.rigid.RigidWorld.base_states) is one a run
        can be in: finite, near the domain, a unit quaternion, slower than a blow-up."""
        p = self.world.params
        names = [b.name for b in self.scene.bodies]
        if states.shape[0] != len(names):
            raise ValueError(f"bodies: a state for {states.shape[0]} bodies, the scene has {len(names)}")
        lo, hi = self.world.lo, self.world.hi
        reach = float(np.max(hi - lo))  # a body that left through an open face is still tracked
        # an angular speed whose surface a spacing from the centre outruns a runaway particle
        spin = p.runaway_speed / self.scene.fluid.spacing
        for name, s in zip(names, states, strict=True):
            what = f"bodies: {name}'s state {s.tolist()}"
            if not np.all(np.isfinite(s)):
                raise ValueError(f"{what}: expected finite numbers")
            if np.any(s[0:3] < lo - reach) or np.any(s[0:3] > hi + reach):
                raise ValueError(
                    f"{what}: expected a position within a domain's size ({reach:.4g} m) of the domain "
                    f"(min = {lo.tolist()}, max = {hi.tolist()})"
                )
            if not abs(float(np.linalg.norm(s[3:7])) - 1.0) <= CHECKPOINT_QUATERNION_TOLERANCE:
                raise ValueError(
                    f"{what}: expected a unit quaternion x, y, z, w (|q| = 1 to "
                    f"{CHECKPOINT_QUATERNION_TOLERANCE:g}), found |q| = {float(np.linalg.norm(s[3:7])):.6g}"
                )
            if np.linalg.norm(s[7:10]) > p.runaway_speed or np.linalg.norm(s[10:13]) > spin:
                raise ValueError(
                    f"{what}: expected a speed of at most {p.runaway_speed:.4g} m/s and a spin of at "
                    f"most {spin:.4g} rad/s (a blow-up's)"
                )

    def restore(self, cp: Checkpoint, *, steps_exact: bool = True) -> None:
        """Go on from a checkpoint of this scene's run: the next frame frames() hands out is
        cp.frame + 1, and every frame from there is the unbroken run's. The checkpoint is checked
        first (check_checkpoint; ValueError): nothing is replaced unless it fits the scene."""
        n = int(cp.ids.shape[0])
        if not isinstance(self.coupling, ConstraintCoupling):
            raise SceneError(f"{self.world.source}: fluid.coupling = 'bullet' cannot go on from a checkpoint")
        self.check_checkpoint(cp, steps_exact=steps_exact)
        if cp.surface_impulse.shape != self._contacts.total.shape:
            raise ValueError(
                f"the checkpoint has {cp.surface_impulse.shape[0]} surfaces, "
                f"the scene {self._contacts.total.shape[0]}"
            )
        if len(cp.inflow) != len(self.world.inflows):
            raise ValueError(
                f"the checkpoint has {len(cp.inflow)} inflows, the scene {len(self.world.inflows)}"
            )
        next_id = int(cp.next_id) if cp.next_id is not None else self.initial_particles + int(cp.entered)
        if n and next_id <= int(np.max(cp.ids)):
            raise ValueError(
                f"its next particle id {next_id} is not above its particles' ({int(np.max(cp.ids))})"
            )
        # a new store: every work group made again at the checkpoint's rows
        self.state = ParticleStore(
            x=cp.x,
            v=cp.v,
            rho=np.array(cp.rho),
            p=np.array(cp.p),
            ids=np.array(cp.ids),
            m=np.array(cp.m),
            conc=np.array(cp.conc),
        )
        self.lp = LPGrid(self.world.grid, self.state, self.lp.capacity, self.lp.skin)
        self._buf = self.state.rows(_SPHBuffers)
        self.coupling.start(self.state)
        self._bullet_from(cp)
        self._contacts = ContactAccumulator(self.surface_names)
        self._contacts.total[:] = cp.surface_impulse
        self.time, self.step_count, self.lost = float(cp.time), int(cp.steps), int(cp.lost)
        self.entered, self.next_id = int(cp.entered), next_id
        self._inflow_volume = [float(v) for v, _ in cp.inflow]
        self._inflow_layers = [int(k) for _, k in cp.inflow]
        self._energy = EnergyBudget(**{k: float(v) for k, v in cp.energy})
        self._gauges.discard()
        self._loads = self._force_history(self.time)
        self.frame_index = int(cp.frame) + 1

    # ------------------------------------------------------------------ what the run is
    @property
    def params(self):
        """The derived parameters (sim.params.Derived)."""
        return self.world.params

    @property
    def dt(self) -> float:
        """The time step, s: params.dt (a frame split into equal steps no longer than dt_max)."""
        return self.world.params.dt

    @property
    def steps_per_frame(self) -> int:
        return self.world.params.steps_per_frame

    @property
    def frame_interval(self) -> float:
        return self.world.params.frame_interval

    @property
    def phase_seconds(self) -> dict[str, float]:
        """Wall seconds spent in each phase of step() since the start."""
        return self._clock.seconds

    @property
    def energy(self) -> EnergyBudget:
        """The work each mechanism did on the fluid since t = 0 (sim.energy), J."""
        return EnergyBudget(**self._energy.as_dict())

    def fluid_energy(self) -> tuple[float, float, float]:
        """The fluid's kinetic, potential and elastic energy now, J (sim.energy)."""
        st = self.state
        if st.n == 0:
            return 0.0, 0.0, 0.0
        g = np.asarray(self.scene.gravity, dtype=np.float64)
        c = self.world.constants
        return fluid_energy(st.x, st.v, st.m, st.rho, g, c.eos, c.rho0, c.stiffness, c.gamma)

    @property
    def surface_impulse(self) -> np.ndarray:
        """(S,3) total impulse each surface has taken from the fluid since the start, N s."""
        return self._contacts.total.copy()

    @property
    def last_step_contacts(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """The newest step's fluid-solid records (keys, vec, t) not yet in a frame, or None."""
        return self._contacts.last_step

    @property
    def surface_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.world.surfaces)

    def surface_meshes(self) -> dict[str, "trimesh.Trimesh"]:
        """Every mesh surface by name: terrain and structures in world coordinates (scaled and
        docked), bodies in their body frame (centre of mass at the origin; the frame's body pose
        places them). The walls are the domain box's sides and floor, not a mesh."""
        out = {name: mesh.copy() for name, mesh, _ in self.world.static_meshes}
        out.update({name: mesh.copy() for name, mesh in self.world.wavemaker_meshes})
        for i, b in enumerate(self.scene.bodies):
            out[b.name] = self.rigid.body_surface_mesh(i).copy()
        return out

    def metadata(self) -> dict:
        """Everything a recording stores about the run: the fully resolved scene, the derived
        parameters, the surface table, the domain, the frame timing (plain JSON-able types)."""
        w = self.world
        return {
            "scene": scene_to_dict(self.scene),
            "scene_file": str(self.scene.source) if self.scene.source else None,
            "derived": {
                k: float(v) if isinstance(v, (float, np.floating)) else int(v)
                for k, v in w.params.as_dict().items()
            },
            "surfaces": [{"id": s.id, "name": s.name, "kind": s.kind.name.lower()} for s in w.surfaces],
            "domain": {
                "min": w.lo.tolist(),
                "max": w.hi.tolist(),
                "walls": w.walls.surface >= 0,
                "wall_faces": [f for f, c in zip(WALL_FACES, w.walls.closed, strict=True) if c],
                "periodic": list(w.periodic_axes),
            },
            "grid": {"origin": w.grid.origin.tolist(), "cell": w.grid.cell, "dims": w.grid.dims.tolist()},
            "time": {
                "dt": self.dt,
                "steps_per_frame": self.steps_per_frame,
                "frame_interval": self.frame_interval,
                "frames": self.n_frames,
            },
            "particles": self.initial_particles,
            "gauges": self._gauges.describe(),
            "wavemakers": [wm.describe() for wm in w.wavemakers],
            "inflows": [f.describe() for f in w.inflows],
            "forces": {
                "rate": self.scene.run.force_rate,
                "reference": {
                    s.name: "centre of mass" if s.kind == SurfaceKind.BODY else ref.tolist()
                    for s, ref in zip(w.surfaces, reference_points(w), strict=True)
                },
            },
        }

    def close(self) -> None:
        self.rigid.close()

    def __enter__(self) -> "Simulation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
