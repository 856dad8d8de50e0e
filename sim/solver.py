"""One run of tsim: set-up as in the paper's section 3.2, then the time step and the output frames."""

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba
import numpy as np
from numba import njit, prange

from tsim.sim.geometry import box_mesh, load_mesh, prepare_surface
from tsim.sim.params import Derived, derive
from tsim.sim.rigid import RigidWorld
from tsim.sim.scene import WALL_FACES, Scene, SceneError
from tsim.sim.sph.boundary import (
    MeshSolids,
    Poses,
    Walls,
    compact_contacts,
    count_contacts,
    empty_slots,
    project_solids,
    wall_concentration,
    wall_density_rate,
    wall_normalisation,
    wall_pressure_force,
    wall_table,
)
from tsim.sim.sph.colour import colour_field
from tsim.sim.sph.constraints import add_rows, project_pairs, velocity_from_positions
from tsim.sim.sph.eos import EOS, EOS_NAMES, apply_eos
from tsim.sim.sph.forces import (
    KERNEL_NAMES,
    Kernel,
    SPHConstants,
    accelerations,
    concentration,
    density_pressure,
    density_rate,
    integrate_density,
    predict,
    shift_particles,
    wendland_accelerations,
)
from tsim.sim.sph.grid import (
    GridSpec,
    bin_particles,
    build_neighbours,
    counting_sort,
    gather,
    gather_rows,
)
from tsim.sim.sph.kernels import kernel_constants, wendland_constants
from tsim.sim.sph.lattice import hcp_fill, hcp_points
from tsim.sim.state import (
    BodyStates,
    ColourField,
    ContactLog,
    FluidState,
    Frame,
    FrameStats,
    RigidContactLog,
    SurfaceKind,
)

if TYPE_CHECKING:
    import trimesh

# Relaxation of the Jacobi pair projection: < 1 so that summed corrections do not overshoot.
PAIR_RELAXATION = 0.5
# Auto domain (no [domain]): the bounding box of everything, raised by this factor of its height.
AUTO_DOMAIN_HEADROOM = 0.5
# eta^2 = this h^2 keeps 1/r^2 finite in the viscosity and density-diffusion terms: (0.1 h_s)^2
# with h_s = h/2 the smoothing length (Morris et al. 1997; Molteni & Colagrossi 2009)
ETA2_FRACTION = 0.0025
# the wall kernel terms start this fraction of the spacing in front of a wall: the constraint keeps
# a centre r = 0.5 spacing from it, half the mean pitch of the HCP lattice is 0.445 spacing
WALL_GAP_FRACTION = 0.055
# the initial relaxation's shifting moves a particle by at most this fraction of the spacing a pass
SHIFT_LIMIT = 0.05
# the initial positions (_relax_initial): this many shifting passes of coefficient INITIAL_SHIFTING,
# then the constraints until none is violated, at most INITIAL_RELAXATION_PASSES passes in all
INITIAL_SHIFT_PASSES = 60
INITIAL_SHIFTING = 0.05
INITIAL_RELAXATION_PASSES = 200
WALL_AXIS = {"x-": 0, "x+": 0, "y-": 1, "y+": 1, "floor": 2}


def hydrostatic_density(depth: np.ndarray, scene: Scene, p: Derived) -> np.ndarray:
    """The density whose pressure by the scene's EOS is rho0 |g| depth (depth >= 0)."""
    g = float(np.linalg.norm(scene.gravity))
    load = p.rho0 * g * np.maximum(depth, 0.0)
    if EOS_NAMES[scene.fluid.eos] == EOS.IDEAL:
        return p.rho0 + load / p.stiffness
    return p.rho0 * (1.0 + load / p.stiffness) ** (1.0 / scene.fluid.gamma)


class SimulationBlowup(RuntimeError):
    """The run became numerically unstable (NaN or runaway speed); frames before it are valid."""


@dataclass(frozen=True)
class Surface:
    """A named surface that water can hit."""

    id: int
    name: str
    kind: SurfaceKind


@njit(cache=True, parallel=True)
def _scan(x: np.ndarray, v: np.ndarray, lo: np.ndarray, hi: np.ndarray, out_flag: np.ndarray):
    """Flags particles outside [lo, hi] (1) or non-finite (2); returns (max speed^2, flagged)."""
    n = x.shape[0]
    v2 = np.zeros(n)
    for i in prange(n):
        s = v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2
        f = 0
        if not (np.isfinite(s) and np.isfinite(x[i, 0]) and np.isfinite(x[i, 1]) and np.isfinite(x[i, 2])):
            f = 2
            s = 0.0
        elif (
            x[i, 0] < lo[0]
            or x[i, 1] < lo[1]
            or x[i, 2] < lo[2]
            or x[i, 0] > hi[0]
            or x[i, 1] > hi[1]
            or x[i, 2] > hi[2]
        ):
            f = 1
        out_flag[i] = f
        v2[i] = s
    flagged = 0
    for i in range(n):
        if out_flag[i] != 0:
            flagged += 1
    return (v2.max() if n else 0.0), flagged


class Simulation:
    """A tsim run: SPH fluid with geometric constraints, solids and bodies in Bullet.

    Construct it from a validated Scene, then iterate `frames()`; `step()` advances one time step.
    """

    def __init__(self, scene: Scene, *, threads: int | None = None) -> None:
        if threads is not None:
            numba.set_num_threads(int(threads))
        self.scene = scene
        self._t_start = time.perf_counter()
        if scene.fluid.coupling != "constraints" and type(self) is Simulation:
            msg = (
                f"{self._src}: fluid.coupling = {scene.fluid.coupling!r} runs in "
                "sim.bullet_coupling.BulletSimulation: build the run with make_simulation()"
            )
            raise SceneError(msg)
        try:
            self._build_solids_geometry()
        except SceneError as e:  # mesh errors name the key and the mesh file; add the scene file
            if scene.source is None or str(scene.source) in str(e):
                raise
            raise SceneError(f"{scene.source}: {e}") from None
        self.params: Derived = derive(scene, lowest_z=self._lowest_z)
        p = self.params
        self._build_bullet_and_solids()
        # --- fluid: water volumes filled with the HCP lattice of eq. (5), fitted to each volume;
        # each particle's mass is rho0 times the volume it fills (the volume less the solids in it)
        xs, vs, ms, tops = [], [], [], []
        kernel = KERNEL_NAMES[scene.fluid.kernel]
        for i, w in enumerate(scene.water):
            pts, mass = self._fill_water(i, w)
            xs.append(pts)
            vs.append(np.tile(np.asarray(w.velocity, dtype=np.float64), (pts.shape[0], 1)))
            ms.append(np.full(pts.shape[0], mass))
            # hydrostatic below the volume's top if it rests on the floor or the ground (its
            # bottom within a spacing of the lowest solid); a volume in the air falls freely,
            # without pressure
            rests = w.min[2] <= self._lowest_z + scene.fluid.spacing
            tops.append(np.full(pts.shape[0], w.max[2] if rests else -np.inf))
        x = np.ascontiguousarray(np.concatenate(xs))
        v = np.ascontiguousarray(np.concatenate(vs))
        n = x.shape[0]
        self.initial_particles = n
        self.state = FluidState(
            x=x,
            v=v,
            rho=np.full(n, p.rho0),
            p=np.zeros(n),
            ids=np.arange(n, dtype=np.int64),
            m=np.ascontiguousarray(np.concatenate(ms)),
        )
        self.water_mass = tuple(float(a.sum()) for a in ms)  # kg per [[water]] volume
        # --- LP grid over the domain
        self.grid = GridSpec.covering(self.domain_lo, self.domain_hi, p.h)
        c_poly6, c_spiky, c_visc = kernel_constants(p.h)
        g = scene.gravity
        self.kernel = kernel
        # the walls' kernel terms (sim.sph.boundary.wall_table) are those of Wendland C2
        self._wall_terms = kernel == Kernel.WENDLAND and bool(self.walls.closed.any())
        self._wall_friction = 0.0  # free-slip walls (no viscosity against the mirror)
        self.constants = SPHConstants(
            h=p.h,
            c_poly6=c_poly6,
            c_spiky_grad=c_spiky,
            c_visc_lap=c_visc,
            c_wendland_grad=wendland_constants(p.h)[1],
            density_scale=p.mass_density / p.mass,
            rho0=p.rho0,
            c0=p.c0,
            eos=int(EOS_NAMES[scene.fluid.eos]),
            stiffness=p.stiffness,
            gamma=scene.fluid.gamma,
            nu=p.nu,
            diffusion=p.diffusion,
            eta2=ETA2_FRACTION * p.h**2,
            gx=g[0],
            gy=g[1],
            gz=g[2],
        )
        self._k_nbr = max(64, int(1.5 * scene.fluid.neighbours) + 16)
        self._alloc(n)
        self._relax_initial()
        if kernel == Kernel.WENDLAND:
            # the continuity density starts hydrostatic (each volume's own column above each
            # particle), so that water at rest starts at rest; the summation density needs none
            top = np.concatenate(tops)[self.state.ids]
            self.state.rho = hydrostatic_density(top - self.state.x[:, 2], scene, p)
            apply_eos(
                self.state.rho,
                self.state.p,
                int(EOS_NAMES[scene.fluid.eos]),
                p.rho0,
                p.stiffness,
                scene.fluid.gamma,
            )
        # --- time: frames every 1/fps, each an integer number of equal steps no longer than dt
        self.frame_interval = 1.0 / scene.run.fps
        self.steps_per_frame = max(1, math.ceil(self.frame_interval / p.dt - 1e-9))
        self.dt = self.frame_interval / self.steps_per_frame
        self.n_frames = int(math.floor(scene.run.duration * scene.run.fps + 1e-9)) + 1
        self.time = 0.0
        self.step_count = 0
        self.frame_index = 0
        self.lost = 0
        self._frame_contacts: list[tuple[np.ndarray, np.ndarray, float]] = []
        self._frame_rigid: list = []
        self._surface_impulse = np.zeros((len(self.surfaces), 3))
        self.phase_seconds: dict[str, float] = {}  # wall seconds spent in each phase of step()
        # set track_energy to sum, in constraint_dissipation (J), the kinetic energy the
        # constraints remove each step (an O(N) pass more per step; off by default)
        self.track_energy = False
        self.constraint_dissipation = 0.0

    # ------------------------------------------------------------------ set-up
    @property
    def _src(self) -> str:
        return str(self.scene.source) if self.scene.source else "<scene>"

    def _build_solids_geometry(self) -> None:
        """Load terrain and structure meshes (scaled, docked) and fix the domain box."""
        sc = self.scene
        self.surfaces: list[Surface] = []
        self._static_meshes: list[tuple[str, object, bool]] = []  # (name, mesh, is_box)
        if sc.domain is not None and sc.domain.walls:
            self.surfaces.append(Surface(0, "walls", SurfaceKind.WALLS))
        if sc.terrain is not None:
            t = sc.terrain
            mesh = load_mesh(
                t.mesh,
                key="terrain.mesh",
                scale=t.scale,
                offset=t.offset,
                dock=t.dock,
                require_watertight=False,
            )
            self.surfaces.append(Surface(len(self.surfaces), "terrain", SurfaceKind.TERRAIN))
            self._static_meshes.append(("terrain", mesh, False))
        for i, s in enumerate(sc.structures):
            if s.is_box:
                mesh = box_mesh(s.min, s.max)
            else:
                mesh = load_mesh(
                    s.mesh,
                    key=f"structure[{i}].mesh",
                    scale=s.scale,
                    offset=s.offset,
                    require_watertight=True,
                )
            self.surfaces.append(Surface(len(self.surfaces), s.name, SurfaceKind.STRUCTURE))
            self._static_meshes.append((s.name, mesh, s.is_box))
        self._body_meshes = []
        for i, b in enumerate(sc.bodies):
            if b.is_box:
                mesh = box_mesh(b.min, b.max)
            else:
                mesh = load_mesh(
                    b.mesh, key=f"body[{i}].mesh", scale=b.scale, offset=b.offset, require_watertight=True
                )
            self.surfaces.append(Surface(len(self.surfaces), b.name, SurfaceKind.BODY))
            self._body_meshes.append(mesh)
        # the domain: given, or the bounding box of everything with headroom
        if sc.domain is not None:
            lo = np.array(sc.domain.min, dtype=np.float64)
            hi = np.array(sc.domain.max, dtype=np.float64)
        else:
            boxes = [np.array([w.min, w.max]) for w in sc.water]
            boxes += [m.bounds for _, m, _ in self._static_meshes]
            boxes += [m.bounds for m in self._body_meshes]
            allb = np.concatenate(boxes)
            lo, hi = allb.min(axis=0), allb.max(axis=0)
            hi = hi.copy()
            hi[2] += AUTO_DOMAIN_HEADROOM * (hi[2] - lo[2])
        self.domain_lo, self.domain_hi = lo, hi
        lows = [lo[2]] + [m.bounds[0, 2] for _, m, _ in self._static_meshes]
        self._lowest_z = float(min(min(lows), min(w.min[2] for w in sc.water)))

    def _build_bullet_and_solids(self) -> None:
        """Bullet owns terrain, walls, structures and bodies; the fluid sees their surfaces."""
        sc, p = self.scene, self.params
        self.rigid = RigidWorld(gravity=sc.gravity, dt=p.dt)
        if sc.domain is not None and sc.domain.walls:
            self.rigid.add_walls(
                self.domain_lo, self.domain_hi, thickness=max(4 * p.h, 0.1), faces=sc.domain.walls
            )
        for name, mesh, is_box in self._static_meshes:
            if is_box:
                lo, hi = mesh.bounds
                self.rigid.add_static_box(name, lo, hi)
            else:
                self.rigid.add_static_mesh(name, mesh)
        for b, mesh in zip(sc.bodies, self._body_meshes, strict=True):
            mass = b.mass if b.mass is not None else b.density * float(mesh.volume)
            self.rigid.add_body(b.name, mesh, mass=mass, friction=b.friction, is_box=b.is_box)
        surf_ids = {s.name: s.id for s in self.surfaces}
        surfaces = []
        for name, mesh, _ in self._static_meshes:
            surfaces.append(prepare_surface(name, mesh, margin=p.wall_distance))
        for i in range(len(sc.bodies)):
            surfaces.append(
                prepare_surface(sc.bodies[i].name, self.rigid.body_surface_mesh(i), margin=p.wall_distance)
            )
        self._n_static = len(self._static_meshes)
        self.solids = _concat_surfaces(surfaces, [surf_ids[s.name] for s in surfaces])
        self._solid_bounds = [s.bounds for s in surfaces]
        walled = sc.domain.walls if sc.domain is not None else ()
        self.walls = Walls(
            lo=self.domain_lo.copy(),
            hi=self.domain_hi.copy(),
            surface=surf_ids.get("walls", -1),
            closed=np.array([f in walled for f in WALL_FACES], dtype=np.bool_),
            gap=WALL_GAP_FRACTION * sc.fluid.spacing,
            table=wall_table(p.h),
        )
        # the same walls with none closed: for what the meshes alone decide
        self._no_walls = self.walls._replace(surface=-1, closed=np.zeros(5, dtype=np.bool_))
        self.poses = Poses(
            rot=np.tile(np.eye(3), (len(surfaces), 1, 1)),
            pos=np.zeros((len(surfaces), 3)),
            aabb=np.zeros((len(surfaces), 2, 3)),
        )
        self._update_poses()
        self._surface_meshes = surfaces

    def _update_poses(self) -> None:
        """Body poses from Bullet into the fluid's solid table; world AABBs for the broad phase."""
        nb = len(self.scene.bodies)
        if nb:
            pos, rot = self.rigid.poses()
            self.poses.rot[self._n_static :] = rot
            self.poses.pos[self._n_static :] = pos
        m = self.params.wall_distance * 1.01
        for s, b in enumerate(self._solid_bounds):
            corners = np.array([[b[i][0], b[j][1], b[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
            w = corners @ self.poses.rot[s].T + self.poses.pos[s]
            self.poses.aabb[s, 0] = w.min(axis=0) - m
            self.poses.aabb[s, 1] = w.max(axis=0) + m

    def _fill_water(self, i: int, w) -> tuple[np.ndarray, float]:
        """Lattice points of [[water]] i and their particle mass: the HCP lattice fitted to the
        volume (clipped to the domain), points nearer a closed wall than the particle radius moved
        to it (the wall constraint's distance), points inside a solid or nearer its surface than r
        dropped; the mass is rho0 times the volume of water, the volume less the solids in it,
        shared by the points kept (so the water weighs what the scene asks for)."""
        p = self.params
        lo = np.maximum(np.asarray(w.min, dtype=np.float64), self.domain_lo)
        hi = np.minimum(np.asarray(w.max, dtype=np.float64), self.domain_hi)
        where = f"{self._src}: water[{i}] (min = {list(w.min)}, max = {list(w.max)})"
        if np.any(hi <= lo):
            raise SceneError(f"{where} lies outside the domain: expected a volume inside it")
        if self.scene.fluid.coupling == "bullet":
            # Bullet's spheres must not start overlapping each other or a wall: the paper's own
            # lattice, every sphere inside the box, as many as fit (the mass still fills it all)
            pts = hcp_points(lo, hi, p.r)
            pitch = np.array([2.0, math.sqrt(3.0), 2.0 * math.sqrt(6.0) / 3.0]) * p.r
        else:
            pts, pitch = hcp_fill(lo, hi, p.r)
        for ax, lower, plane in self._closed_faces():
            if lower:
                np.maximum(pts[:, ax], plane + p.r, out=pts[:, ax])
            else:
                np.minimum(pts[:, ax], plane - p.r, out=pts[:, ax])
        keep, water = self._clear_of_solids(pts, pitch)
        volume = float(np.prod(hi - lo)) * float(water.sum()) / water.shape[0]
        if not keep.any():
            raise SceneError(
                f"{where} lies entirely inside a solid: expected a volume with free space for water"
            )
        pts = np.ascontiguousarray(pts[keep])
        return pts, p.rho0 * volume / pts.shape[0]

    def _clear_of_solids(self, pts: np.ndarray, pitch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For lattice points centring cells of size `pitch`: the mask of those at least r from
        every mesh solid and not inside one, and the fraction of each cell that is water (a cell
        within r of a surface is sampled at 27 points; one farther is all water or all solid)."""
        n = pts.shape[0]
        inside = np.zeros(n, dtype=bool)
        water = np.ones(n)
        if n == 0 or self.solids.surface.shape[0] == 0:
            return ~inside, water
        probe = pts.copy()
        project_solids(
            probe,
            self._no_walls,
            self.solids,
            self.poses,
            self.params.wall_distance,
            np.zeros(n),
            empty_slots(n),
        )
        near = np.any(probe != pts, axis=1)
        meshes = [m for _, m, _ in self._static_meshes] + self._body_meshes
        off = (
            np.stack(np.meshgrid(*[np.array([-1.0, 0.0, 1.0]) / 3.0] * 3, indexing="ij"), axis=-1).reshape(
                -1, 3
            )
            * pitch
        )
        sub = (pts[near][:, None, :] + off[None]).reshape(-1, 3)
        sub_solid = np.zeros(sub.shape[0], dtype=bool)
        for mesh in meshes:
            lo, hi = mesh.bounds
            # points deeper inside a solid than the contact margin: ray test (first hit from behind)
            cand = np.nonzero(~near & ~inside & np.all((pts >= lo) & (pts <= hi), axis=1))[0]
            if cand.size:
                inside[cand[_inside_mesh(mesh, pts[cand])]] = True
            cand = np.nonzero(~sub_solid & np.all((sub >= lo) & (sub <= hi), axis=1))[0]
            if cand.size:
                sub_solid[cand[_inside_mesh(mesh, sub[cand])]] = True
        water[inside] = 0.0
        water[near] = 1.0 - sub_solid.reshape(-1, off.shape[0]).mean(axis=1)
        return ~(near | inside), water

    def _relax_initial(self) -> None:
        """Before t = 0, the positions alone (no velocity, no impulse): the fitted lattice is
        relaxed by particle shifting, walls included, to an even concentration (the lattice's row
        offsets leave cells a third of a pitch from a face, which the SPH sums read as a dent), so
        that the first step finds the water at rest in balance rather than kicks it; then the
        pair and solid constraints are projected until none is violated."""
        st, p = self.state, self.params
        if st.n == 0:
            return
        zeros = np.zeros(st.n)
        relax = self.kernel == Kernel.WENDLAND and self.scene.fluid.coupling != "bullet"
        for it in range(INITIAL_RELAXATION_PASSES):
            if it % 10 == 0:
                self._sort()
                self._neighbours()
            if relax and it < INITIAL_SHIFT_PASSES:
                concentration(
                    st.x,
                    st.m,
                    st.rho,
                    self._nbr,
                    self._nbr_count,
                    self.constants,
                    self._conc,
                    self._grad_conc,
                )
                if self._wall_terms:
                    wall_concentration(st.x, self.walls, p.h, self._conc, self._grad_conc)
                # only the particles within h of a closed wall (the dent is there): the free
                # surfaces stay where the volume put them
                self._grad_conc[~self._near_closed_wall(st.x, p.h)] = 0.0
                shift_particles(
                    st.x, self._conc, self._grad_conc, INITIAL_SHIFTING * p.h * p.h, SHIFT_LIMIT * 2.0 * p.r
                )
            moved = project_pairs(
                st.x, self._nbr, self._nbr_count, p.contact_distance, PAIR_RELAXATION, self._tmp3
            )
            add_rows(st.x, self._tmp3)
            project_solids(st.x, self.walls, self.solids, self.poses, p.wall_distance, zeros, self._slots)
            if moved == 0 and (not relax or it >= INITIAL_SHIFT_PASSES):
                break
        self._slots.count[:] = 0
        if relax:  # the fluid's own concentration, which the first step's wall terms read
            self._sort()
            self._neighbours()
            concentration(
                st.x, st.m, st.rho, self._nbr, self._nbr_count, self.constants, self._conc, self._grad_conc
            )
        # back in id order, as the set-up left them (the Bullet coupling maps ids to spheres)
        order = np.argsort(st.ids, kind="stable")
        for name in ("x", "v", "rho", "p", "m", "ids"):
            setattr(st, name, np.ascontiguousarray(getattr(st, name)[order]))
        self._conc[:] = self._conc[order]

    def _closed_faces(self) -> Iterator[tuple[int, bool, float]]:
        """(axis, whether it is the lower face, the plane's coordinate) of every closed wall."""
        for face, closed in zip(WALL_FACES, self.walls.closed, strict=True):
            if closed:
                ax = WALL_AXIS[face]
                lower = face in ("x-", "y-", "floor")
                yield ax, lower, float((self.domain_lo if lower else self.domain_hi)[ax])

    def _near_closed_wall(self, x: np.ndarray, d: float) -> np.ndarray:
        """Mask of the points nearer than d to a closed wall of the domain."""
        near = np.zeros(x.shape[0], dtype=bool)
        for ax, lower, plane in self._closed_faces():
            near |= (x[:, ax] - plane if lower else plane - x[:, ax]) < d
        return near

    def _alloc(self, n: int) -> None:
        k = self._k_nbr
        self._cell = np.zeros(n, dtype=np.int64)
        self._cell_sorted = np.zeros(n, dtype=np.int64)
        self._order = np.zeros(n, dtype=np.int64)
        self._cell_start = np.zeros(self.grid.ncells + 1, dtype=np.int64)
        self._nbr = np.zeros((n, k), dtype=np.int32)
        self._nbr_count = np.zeros(n, dtype=np.int32)
        self._a = np.zeros((n, 3))
        self._xp = np.zeros((n, 3))
        self._tmp3 = np.zeros((n, 3))
        self._ids_tmp = np.zeros(n, dtype=np.int64)
        self._tmp1 = np.zeros(n)
        self._drho = np.zeros(n)
        self._drho_wall = np.zeros(n)
        self._conc = np.zeros(n)
        self._grad_conc = np.zeros((n, 3))
        self._wall_norm = np.zeros((n, 3))
        self._corr = np.zeros((n, 6))
        self._jscale = np.zeros(n)
        self._flag = np.zeros(n, dtype=np.int8)
        self._slots = empty_slots(n)

    def _shrink(self, n: int) -> None:
        """After particles are removed: the scratch arrays become views of their first n rows
        (leading rows of C-contiguous arrays stay contiguous), so a steady outflow costs no
        reallocation."""
        for name in (
            "_cell",
            "_cell_sorted",
            "_order",
            "_nbr",
            "_nbr_count",
            "_a",
            "_xp",
            "_tmp3",
            "_ids_tmp",
            "_tmp1",
            "_drho",
            "_drho_wall",
            "_conc",
            "_grad_conc",
            "_wall_norm",
            "_corr",
            "_jscale",
            "_flag",
        ):
            setattr(self, name, getattr(self, name)[:n])
        self._slots = type(self._slots)(*(a[:n] for a in self._slots))

    # ------------------------------------------------------------------ the time step
    def _sort(self) -> None:
        """1. LP grid: bin, counting sort, re-store the particles cell by cell."""
        st, g = self.state, self.grid
        bin_particles(st.x, g.origin, g.cell, g.dims, self._cell)
        counting_sort(self._cell, self._cell_start, self._order)
        gather_rows(st.x, self._order, self._tmp3)
        st.x, self._tmp3 = self._tmp3, st.x
        gather_rows(st.v, self._order, self._tmp3)
        st.v, self._tmp3 = self._tmp3, st.v
        gather(st.ids, self._order, self._ids_tmp)
        st.ids, self._ids_tmp = self._ids_tmp, st.ids
        for name in ("rho", "p", "m"):  # carried from step to step
            gather(getattr(st, name), self._order, self._tmp1)
            arr = getattr(st, name)
            setattr(st, name, self._tmp1)
            self._tmp1 = arr
        # the last step's concentration, which the next step's wall terms read first
        gather(self._conc, self._order, self._tmp1)
        self._conc, self._tmp1 = self._tmp1, self._conc
        gather(self._cell, self._order, self._cell_sorted)

    def _neighbours(self) -> None:
        st = self.state
        dims = self.grid.dims
        most = build_neighbours(
            st.x, self._cell_sorted, self._cell_start, dims, self.params.h, self._nbr, self._nbr_count
        )
        if most >= self._nbr.shape[1]:  # the last column is the branch-free scratch slot
            self._k_nbr = int(most * 1.25) + 8
            self._nbr = np.zeros((st.n, self._k_nbr), dtype=np.int32)
            build_neighbours(
                st.x, self._cell_sorted, self._cell_start, dims, self.params.h, self._nbr, self._nbr_count
            )

    def step(self) -> None:
        """Advance the fluid and the bodies by one time step dt."""
        st, p, dt = self.state, self.params, self.dt
        if st.n == 0:
            self._step_rigid(np.zeros((0, 3), dtype=np.int64), np.zeros((0, 9)))
            self.time += dt
            self.step_count += 1
            return
        clock = time.perf_counter
        tm = self.phase_seconds
        t0 = clock()
        # 1. LP grid and neighbour list (shared by the density, force and constraint passes)
        self._sort()
        t1 = clock()
        self._neighbours()
        t2 = clock()
        # 2.-3. density and EOS
        self._density(self.constants, dt, wall_terms=self._wall_terms)
        t3 = clock()
        # 4. forces: pressure (eq. 3), viscosity, gravity
        self._forces(self.constants, dt, wall_terms=self._wall_terms)
        # 5. integrate: predicted velocities and positions
        predict(st.x, st.v, self._a, dt, self._xp)
        t4 = clock()
        if self.track_energy:
            ke_free = 0.5 * float(np.dot(st.m, (st.v * st.v).sum(axis=1)))
        # 6. constraints: sphere non-penetration between particles, then against every solid
        jscale = np.multiply(st.m, 1.0 / dt, out=self._jscale)
        for _ in range(self.scene.fluid.iterations):
            project_pairs(
                self._xp, self._nbr, self._nbr_count, p.contact_distance, PAIR_RELAXATION, self._tmp3
            )
            add_rows(self._xp, self._tmp3)
            project_solids(
                self._xp, self.walls, self.solids, self.poses, p.wall_distance, jscale, self._slots
            )
        velocity_from_positions(st.x, self._xp, 1.0 / dt, st.v)
        st.x, self._xp = self._xp, st.x
        if self.track_energy:
            # the kinetic energy the constraints took (each projection is an inelastic collision)
            self.constraint_dissipation += ke_free - 0.5 * float(np.dot(st.m, (st.v * st.v).sum(axis=1)))
        t5 = clock()
        # impulses of this step
        m = count_contacts(self._slots)
        keys = np.empty((m, 3), dtype=np.int64)
        vec = np.empty((m, 9))
        compact_contacts(self._slots, self._cell_sorted, keys, vec)
        self.time += dt
        self.step_count += 1
        if m:
            self._frame_contacts.append((keys, vec, self.time))
            np.add.at(self._surface_impulse, keys[:, 0], vec[:, :3])
        t6 = clock()
        # 7. rigid bodies: the fluid's impulses to Bullet, Bullet steps, new poses
        self._step_rigid(keys, vec)
        t7 = clock()
        self._check_particles()
        t8 = clock()
        for name, a, b in (
            ("sort", t0, t1),
            ("neighbours", t1, t2),
            ("density", t2, t3),
            ("forces", t3, t4),
            ("constraints", t4, t5),
            ("impulses", t5, t6),
            ("bullet", t6, t7),
            ("checks", t7, t8),
        ):
            tm[name] = tm.get(name, 0.0) + (b - a)

    def _density(self, k: SPHConstants, dt: float, *, wall_terms: bool) -> None:
        """This step's density and pressure, by the scene's formulation; with wall_terms, the
        closed walls' share of the continuity equation too."""
        st, h = self.state, self.params.h
        if self.kernel == Kernel.PAPER:
            # eq. (1) with poly6 (eq. 7), EOS (eq. 10 / 11)
            density_pressure(st.x, st.m, self._nbr, self._nbr_count, k, st.rho, st.p)
            return
        # the continuity equation (with delta-SPH diffusion), EOS; the kernel gradient
        # correction and the concentration in the same pass
        wall_normalisation(st.x, self.walls if wall_terms else self._no_walls, h, self._wall_norm)
        if wall_terms:  # reads the last step's concentration, before the pass overwrites it
            wall_density_rate(st.x, st.v, st.rho, self.walls, h, self._conc, self._drho_wall, self._slots)
        density_rate(
            st.x,
            st.v,
            st.m,
            st.rho,
            self._nbr,
            self._nbr_count,
            k,
            self._wall_norm,
            self._drho,
            self._corr,
            self._conc,
        )
        if wall_terms:
            self._drho += self._drho_wall
        integrate_density(st.rho, self._drho, dt, k, st.p)

    def _forces(self, k: SPHConstants, dt: float, *, wall_terms: bool) -> None:
        """Every particle's acceleration into self._a, by the scene's formulation; with
        wall_terms, the closed walls' pressure too (its impulses go to the contact slots)."""
        st = self.state
        if self.kernel == Kernel.PAPER:
            # symmetric pressure (eq. 3, spiky), viscosity (eqs. 4, 9), gravity
            accelerations(st.x, st.v, st.m, st.rho, st.p, self._nbr, self._nbr_count, k, self._a)
            return
        # symmetric pressure (eq. 3) with the corrected kernel gradient, viscosity, gravity
        wendland_accelerations(
            st.x, st.v, st.m, st.rho, st.p, self._nbr, self._nbr_count, k, self._corr, self._a
        )
        if wall_terms:
            wall_pressure_force(
                st.x,
                st.v,
                st.m,
                st.rho,
                st.p,
                self.walls,
                self.params.h,
                self.scene.gravity,
                k.nu * self._wall_friction,
                dt,
                self._conc,
                self._a,
                self._slots,
            )

    def _step_rigid(self, keys: np.ndarray, vec: np.ndarray) -> None:
        nb = len(self.scene.bodies)
        if nb == 0:
            return
        pos, _ = self.rigid.poses()
        first = self.surfaces[-nb].id
        for b in range(nb):
            sel = keys[:, 0] == first + b
            if np.any(sel):
                j = vec[sel, :3]
                arm = vec[sel, 3:6] - pos[b]
                self.rigid.apply_impulse(b, j.sum(axis=0), np.cross(arm, j).sum(axis=0))
        if self.rigid.dt != self.dt:
            # Bullet was built with the CFL bound params.dt, but the run steps by self.dt (a
            # frame split into equal steps, <= params.dt): with the longer Bullet step the
            # bodies fell by g params.dt per step while the fluid advanced only dt.
            self.rigid.set_dt(self.dt)
        self.rigid.step()
        rc = self.rigid.contacts()
        if len(rc.body_a):
            ids = {s.name: s.id for s in self.surfaces}
            self._frame_rigid.append((self.time, rc, ids))
        self._update_poses()

    def _check_particles(self) -> None:
        """Remove particles that left the domain; stop on NaN or runaway speed."""
        st = self.state
        vmax2, flagged = _scan(st.x, st.v, self.domain_lo, self.domain_hi, self._flag)
        if flagged:
            bad = int(np.count_nonzero(self._flag == 2))
            if bad:
                msg = (
                    f"numerical blow-up at t = {self.time:.6g} s (step {self.step_count}): "
                    f"{bad} particles have non-finite position or velocity; "
                    f"frames up to {self.frame_index} are valid. Try a smaller fluid.courant "
                    "or a larger fluid.sound_speed."
                )
                raise SimulationBlowup(msg)
            keep = self._flag[: st.n] == 0
            self.lost += int(st.n - keep.sum())
            st.x = np.ascontiguousarray(st.x[keep])
            st.v = np.ascontiguousarray(st.v[keep])
            st.rho = st.rho[keep].copy()
            st.p = st.p[keep].copy()
            st.ids = st.ids[keep].copy()
            st.m = st.m[keep].copy()
            conc = self._conc[keep]
            self._shrink(st.n)
            self._conc[:] = conc
        if vmax2 > self.params.runaway_speed**2:
            msg = (
                f"numerical blow-up at t = {self.time:.6g} s (step {self.step_count}): a "
                f"particle reached {math.sqrt(vmax2):.4g} m/s, more than "
                f"{self.params.runaway_speed:.4g} m/s (0.9 h per step); frames up to "
                f"{self.frame_index} are valid. Try a smaller fluid.courant."
            )
            raise SimulationBlowup(msg)

    # ------------------------------------------------------------------ frames
    def _colour(self) -> ColourField | None:
        st, g = self.state, self.grid
        if st.n == 0:
            return None
        # the particles are sorted by the cells of the last step's start; re-sort for the field
        self._sort()
        out = np.zeros(tuple(g.inner + 1), dtype=np.float32)
        colour_field(
            st.x,
            st.rho,
            st.m,
            self._cell_start,
            g.dims,
            g.origin,
            g.cell,
            self.params.h,
            self.constants.c_poly6,
            out,
        )
        return ColourField(origin=g.origin + g.cell, spacing=g.cell, values=out)

    def _collect_contacts(self) -> ContactLog:
        """Aggregate the frame's per-step contact records by (surface, face, cell)."""
        if not self._frame_contacts:
            return ContactLog.empty()
        keys = np.concatenate([k for k, _, _ in self._frame_contacts])
        vec = np.concatenate([v for _, v, _ in self._frame_contacts])
        tt = np.concatenate([np.full(k.shape[0], t) for k, _, t in self._frame_contacts])
        self._frame_contacts = []
        uniq, inv = np.unique(keys, axis=0, return_inverse=True)
        inv = inv.ravel()
        m = uniq.shape[0]
        w = np.linalg.norm(vec[:, :3], axis=1) + 1e-300
        wsum = np.bincount(inv, weights=w, minlength=m)

        def wmean(col: np.ndarray) -> np.ndarray:
            return np.bincount(inv, weights=w * col, minlength=m) / wsum

        imp = np.stack([np.bincount(inv, weights=vec[:, d], minlength=m) for d in range(3)], 1)
        pt = np.stack([wmean(vec[:, 3 + d]) for d in range(3)], 1)
        nr = np.stack([wmean(vec[:, 6 + d]) for d in range(3)], 1)
        nr /= np.maximum(np.linalg.norm(nr, axis=1, keepdims=True), 1e-300)
        return ContactLog(
            t=wmean(tt),
            point=pt,
            normal=nr,
            impulse=imp,
            surface=uniq[:, 0].astype(np.int32),
            face=uniq[:, 1].astype(np.int32),
            count=np.bincount(inv, minlength=m).astype(np.int32),
        )

    def _collect_rigid(self) -> RigidContactLog:
        if not self._frame_rigid:
            return RigidContactLog.empty()
        t, a, b, pt, nr, imp = [], [], [], [], [], []
        for time_, rc, ids in self._frame_rigid:
            k = len(rc.body_a)
            t.append(np.full(k, time_))
            a.append(np.array([ids.get(n, -1) for n in rc.body_a], dtype=np.int32))
            b.append(np.array([ids.get(n, -1) for n in rc.body_b], dtype=np.int32))
            pt.append(rc.position)
            nr.append(rc.normal)
            imp.append(rc.impulse)
        self._frame_rigid = []
        return RigidContactLog(
            np.concatenate(t),
            np.concatenate(a),
            np.concatenate(b),
            np.concatenate(pt),
            np.concatenate(nr),
            np.concatenate(imp),
        )

    def _bodies(self) -> BodyStates:
        names = tuple(b.name for b in self.scene.bodies)
        if not names:
            z = np.zeros((0, 3))
            return BodyStates(names, z, np.zeros((0, 4)), z, z)
        pos, _ = self.rigid.poses()
        lin, ang = self.rigid.velocities()
        return BodyStates(names, pos.copy(), self.rigid.quaternions().copy(), lin.copy(), ang.copy())

    def _frame(self) -> Frame:
        st = self.state
        colour = self._colour()
        order = np.argsort(st.ids, kind="stable")
        fluid = FluidState(
            x=st.x[order], v=st.v[order], rho=st.rho[order], p=st.p[order], ids=st.ids[order], m=st.m[order]
        )
        speed2 = (st.v**2).sum(axis=1) if st.n else np.zeros(1)
        stats = FrameStats(
            t=self.time,
            steps=self.step_count,
            dt=self.dt,
            particles=st.n,
            lost=self.lost,
            kinetic_energy=float(0.5 * (st.m * speed2).sum()) if st.n else 0.0,
            max_speed=float(np.sqrt(speed2.max())),
            wall_time=time.perf_counter() - self._t_start,
        )
        frame = Frame(
            index=self.frame_index,
            time=self.time,
            fluid=fluid,
            contacts=self._collect_contacts(),
            rigid_contacts=self._collect_rigid(),
            colour=colour,
            bodies=self._bodies(),
            stats=stats,
        )
        return frame

    def frames(self, *, max_frames: int | None = None) -> Iterator[Frame]:
        """Frame 0 (the initial state), then one frame every 1/fps of simulated time."""
        total = self.n_frames if max_frames is None else min(self.n_frames, max_frames)
        while self.frame_index < total:
            if self.frame_index > 0:
                for _ in range(self.steps_per_frame):
                    self.step()
            frame = self._frame()
            yield frame
            self.frame_index += 1

    @property
    def surface_impulse(self) -> np.ndarray:
        """(S,3) total impulse each surface has taken from the fluid since the start, N s."""
        return self._surface_impulse.copy()

    @property
    def surface_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.surfaces)

    def surface_meshes(self) -> dict[str, "trimesh.Trimesh"]:
        """Every mesh surface by name: terrain and structures in world coordinates (scaled and
        docked), bodies in their body frame (centre of mass at the origin; the frame's body pose
        places them). The walls are the domain box's sides and floor, not a mesh."""
        out = {name: mesh.copy() for name, mesh, _ in self._static_meshes}
        for i, b in enumerate(self.scene.bodies):
            out[b.name] = self.rigid.body_surface_mesh(i).copy()
        return out

    def metadata(self) -> dict:
        """Everything a recording stores about the run: the fully resolved scene, the derived
        parameters, the surface table, the domain, the frame timing (plain JSON-able types)."""
        from tsim.sim.scene import scene_to_dict

        p = self.params.as_dict()
        return {
            "scene": scene_to_dict(self.scene),
            "scene_file": str(self.scene.source) if self.scene.source else None,
            "derived": {k: float(v) if isinstance(v, (float, np.floating)) else int(v) for k, v in p.items()},
            "surfaces": [{"id": s.id, "name": s.name, "kind": s.kind.name.lower()} for s in self.surfaces],
            "domain": {
                "min": self.domain_lo.tolist(),
                "max": self.domain_hi.tolist(),
                "walls": self.walls.surface >= 0,
                "wall_faces": [f for f, c in zip(WALL_FACES, self.walls.closed, strict=True) if c],
            },
            "grid": {
                "origin": self.grid.origin.tolist(),
                "cell": self.grid.cell,
                "dims": self.grid.dims.tolist(),
            },
            "time": {
                "dt": self.dt,
                "steps_per_frame": self.steps_per_frame,
                "frame_interval": self.frame_interval,
                "frames": self.n_frames,
            },
            "particles": self.initial_particles,
        }

    def close(self) -> None:
        self.rigid.close()

    def __enter__(self) -> "Simulation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_simulation(scene: Scene, *, threads: int | None = None) -> Simulation:
    """The run of a scene in its fluid.coupling mode: "constraints" (Simulation) or "bullet" (the
    paper's every-particle-a-Bullet-sphere reference, sim.bullet_coupling)."""
    if scene.fluid.coupling == "bullet":
        from tsim.sim.bullet_coupling import BulletSimulation

        return BulletSimulation(scene, threads=threads)
    return Simulation(scene, threads=threads)


def _inside_mesh(mesh, pts: np.ndarray) -> np.ndarray:
    """Points behind the surface: the first face hit by a ray going up is seen from its back.
    Works for closed meshes and for open terrain (water below the ground is inside)."""
    import trimesh

    inter = trimesh.ray.ray_triangle.RayMeshIntersector(mesh)
    dirs = np.tile([0.0, 0.0, 1.0], (pts.shape[0], 1))
    tri, ray = inter.intersects_id(pts, dirs, multiple_hits=False)[:2]
    inside = np.zeros(pts.shape[0], dtype=bool)
    if len(tri):
        inside[ray] = mesh.face_normals[tri][:, 2] > 0.0
    return inside


def _concat_surfaces(surfaces: list, ids: list[int]) -> MeshSolids:
    """Pack prepared surfaces into the flat arrays of the boundary hot loop."""
    tri, fn, en, vn, fb = [], [], [], [], [0]
    go, gc, gd, cb, cs, ct = [], [], [], [0], [], []
    tri_off = 0
    ct_off = 0
    for s in surfaces:
        tri.append(s.vertices[s.faces])
        fn.append(s.face_normals)
        en.append(s.edge_normals)
        vn.append(s.vertex_normals[s.faces])
        fb.append(fb[-1] + s.faces.shape[0])
        go.append(s.grid_origin)
        gc.append(s.grid_cell)
        gd.append(s.grid_dims)
        cs.append(s.cell_start[:-1] + ct_off)
        cb.append(cb[-1] + s.cell_start.shape[0] - 1)
        ct.append(s.cell_tris.astype(np.int64) + tri_off)
        tri_off += s.faces.shape[0]
        ct_off += s.cell_tris.shape[0]
    cs.append(np.array([ct_off], dtype=np.int64))
    if not surfaces:
        z = np.zeros((0, 3))
        return MeshSolids(
            tri=np.zeros((0, 3, 3)),
            fnormal=z,
            enormal=np.zeros((0, 3, 3)),
            vnormal=np.zeros((0, 3, 3)),
            face_base=np.zeros(1, dtype=np.int64),
            grid_origin=z,
            grid_cell=np.zeros(0),
            grid_dims=np.zeros((0, 3), dtype=np.int64),
            cell_base=np.zeros(1, dtype=np.int64),
            cell_start=np.zeros(1, dtype=np.int64),
            cell_tris=np.zeros(0, dtype=np.int64),
            surface=np.zeros(0, dtype=np.int32),
        )
    return MeshSolids(
        tri=np.ascontiguousarray(np.concatenate(tri), dtype=np.float64),
        fnormal=np.ascontiguousarray(np.concatenate(fn), dtype=np.float64),
        enormal=np.ascontiguousarray(np.concatenate(en), dtype=np.float64),
        vnormal=np.ascontiguousarray(np.concatenate(vn), dtype=np.float64),
        face_base=np.array(fb, dtype=np.int64),
        grid_origin=np.ascontiguousarray(np.stack(go), dtype=np.float64),
        grid_cell=np.array(gc, dtype=np.float64),
        grid_dims=np.ascontiguousarray(np.stack(gd), dtype=np.int64),
        cell_base=np.array(cb, dtype=np.int64),
        cell_start=np.ascontiguousarray(np.concatenate(cs), dtype=np.int64),
        cell_tris=np.ascontiguousarray(np.concatenate(ct), dtype=np.int64),
        surface=np.array(ids, dtype=np.int32),
    )
