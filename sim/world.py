"""The set-up of a run, before its first step: the world the water moves in.

`build_world(scene)` loads the terrain, structure and body meshes (scaled, docked), fixes the
domain, derives the run's parameters once (sim.params.derive: h, c0, the time step...), builds
the Bullet world (terrain, walls, structures, bodies) and the fluid's view of the same solids:
the mesh table of the constraint queries, the domain walls and the LP grid. The `World` it
returns does not change during the run; what moves (the bodies' poses) is in `SolidPoses`.
"""

import functools
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from tsim.sim.faces import FACES, WALL_FACES, WallFace
from tsim.sim.geometry import box_mesh, load_mesh, prepare_surface
from tsim.sim.inflow import FACE_AXIS, FACE_INWARD, ROW_PITCH, Inflow, InflowSeries, SeriesError
from tsim.sim.params import Derived, derive
from tsim.sim.rigid import RigidWorld
from tsim.sim.scene import Scene, SceneError
from tsim.sim.sph.boundary import MeshSolids, Poses, Walls, wall_table
from tsim.sim.sph.eos import EOS_NAMES
from tsim.sim.sph.forces import DENSITY_FLOOR, KERNEL_NAMES, SHIFT_ANTI_CLUMPING, Kernel, SPHConstants
from tsim.sim.sph.grid import GridSpec
from tsim.sim.sph.kernels import kernel_constants, wendland_constants
from tsim.sim.state import SurfaceKind
from tsim.sim.wavemaker import DEFAULT_TRAJECTORY, MotionError, SolitaryPaddle, TablePaddle, Wavemaker

if TYPE_CHECKING:
    import trimesh

# Auto domain (no [domain]): the bounding box of everything, raised by this factor of its height.
AUTO_DOMAIN_HEADROOM = 0.5
# eta^2 = this h^2 keeps 1/r^2 finite in the viscosity and density-diffusion terms: (0.1 h_s)^2
# with h_s = h/2 the smoothing length (Morris et al. 1997; Molteni & Colagrossi 2009)
ETA2_FRACTION = 0.0025
# the wall kernel terms start this fraction of the spacing in front of a wall: the constraint keeps
# a centre r = 0.5 spacing from it, half the mean pitch of the HCP lattice is 0.445 spacing
WALL_GAP_FRACTION = 0.055


@dataclass(frozen=True)
class Surface:
    """A named surface that water can hit."""

    id: int
    name: str
    kind: SurfaceKind


@dataclass(frozen=True)
class World:
    """Everything about a run that its steps do not change."""

    scene: Scene
    params: Derived  # derived once, the time step included
    surfaces: tuple[Surface, ...]  # the surface table: walls, terrain, structures, bodies
    static_meshes: tuple[tuple[str, "trimesh.Trimesh", bool], ...]  # (name, mesh, is a box), world
    body_meshes: tuple["trimesh.Trimesh", ...]  # the bodies at t = 0, world coordinates
    wavemakers: tuple[Wavemaker, ...]  # the kinematic paddles, their motions
    wavemaker_meshes: tuple[tuple[str, "trimesh.Trimesh"], ...]  # (name, paddle at rest), world
    inflows: tuple[Inflow, ...]  # the faces water enters through (sim.inflow)
    lo: np.ndarray  # (3,) the domain box, m
    hi: np.ndarray  # (3,)
    lowest_z: float  # the lowest point the water can fall to, m
    walls: Walls  # the domain walls as the fluid sees them
    no_walls: Walls  # the same box with no wall closed (for what the meshes alone decide)
    # the terrain lies over every point of a closed floor: with the mesh kernel terms the floor's
    # own (its share of the kernel sums, its mirrored pressure) would count the half-space under
    # the ground a second time, so the terrain's alone act there (terms_walls); its constraint stays
    floor_under_terrain: bool
    solids: MeshSolids  # every mesh solid (static first, then bodies) in its own frame
    solids_in_reach: MeshSolids  # the same, bucketed within the mesh terms' reach (solids without them)
    solid_bounds: tuple[np.ndarray, ...]  # (2,3) each solid's bounds in its own frame
    n_static: int  # solids before the first body's: the static ones, then the wavemakers
    grid: GridSpec  # the LP grid over the domain
    kernel: Kernel  # the SPH formulation
    constants: SPHConstants  # the hot loops' constants

    @property
    def source(self) -> str:
        """The scene file, for messages."""
        return str(self.scene.source) if self.scene.source else "<scene>"

    @property
    def meshes(self) -> list["trimesh.Trimesh"]:
        """Every mesh solid at t = 0 in world coordinates, in the solid table's order: static
        ones, wavemakers at rest, bodies."""
        return (
            [m for _, m, _ in self.static_meshes]
            + [m for _, m in self.wavemaker_meshes]
            + list(self.body_meshes)
        )

    @property
    def period(self) -> np.ndarray:
        """(3,) the period along each periodic axis (the domain's extent), 0 along the others, m."""
        return self.grid.period

    @property
    def periodic_axes(self) -> tuple[str, ...]:
        """The periodic axes' names ("x", "y")."""
        return tuple("xyz"[a] for a in range(3) if self.grid.period[a] > 0)

    @functools.cached_property
    def body_surfaces(self) -> np.ndarray:
        """(B,) int64 the bodies' surface ids, in the scene's order of [[body]] (the i-th body's
        impulse records carry body_surfaces[i]); found once, read every step."""
        return np.array([s.id for s in self.surfaces if s.kind == SurfaceKind.BODY], dtype=np.int64)

    @property
    def first_wavemaker(self) -> int:
        """The solid-table index of the first wavemaker."""
        return len(self.static_meshes)

    def terms_walls(self, mesh_terms: bool) -> Walls:
        """The walls whose kernel terms act: the closed walls, but for a floor the terrain covers
        when the mesh solids' terms act too (floor_under_terrain). The constraints keep every
        closed wall (walls)."""
        if not (mesh_terms and self.floor_under_terrain):
            return self.walls
        closed = self.walls.closed.copy()
        closed[WallFace.FLOOR] = False
        return self.walls._replace(closed=closed)

    def closed_faces(self, walls: Walls | None = None) -> Iterator[tuple[int, bool, float]]:
        """(axis, whether it is the lower face, the plane's coordinate) of every closed wall (of
        `walls`, default the domain's: terms_walls' for the faces whose kernel terms act)."""
        closed = (self.walls if walls is None else walls).closed
        for face in FACES:
            if closed[face.number]:
                ax, lower = face.axis, face.lower
                yield ax, lower, float((self.lo if lower else self.hi)[ax])

    def near_closed_wall(self, x: np.ndarray, d: float, walls: Walls | None = None) -> np.ndarray:
        """Mask of the points nearer than d to a closed wall of the domain (of `walls`)."""
        near = np.zeros(x.shape[0], dtype=bool)
        for ax, lower, plane in self.closed_faces(walls):
            near |= (x[:, ax] - plane if lower else plane - x[:, ax]) < d
        return near


def mesh_reach(p, spacing: float, mesh_terms: bool) -> float:
    """How far from a mesh solid the fluid's queries look, m: the contact distance r, and with
    the mesh kernel terms ([fluid] mesh_terms) their h in front of the walls' gap."""
    return max(p.wall_distance, p.h + WALL_GAP_FRACTION * spacing) if mesh_terms else p.wall_distance


class SolidPoses:
    """The poses of the mesh solids as the fluid's queries read them: static ones fixed, bodies
    from Bullet after every step, with each solid's world AABB for the broad phase."""

    def __init__(self, world: World, rigid: RigidWorld) -> None:
        self._world, self._rigid = world, rigid
        k = len(world.solid_bounds)
        self.poses = Poses(rot=np.tile(np.eye(3), (k, 1, 1)), pos=np.zeros((k, 3)), aabb=np.zeros((k, 2, 3)))
        self.update()

    def update(self) -> None:
        """Body poses from Bullet into the solid table; world AABBs grown by the contact margin."""
        w = self._world
        if w.scene.bodies:
            pos, rot = self._rigid.poses()
            self.poses.rot[w.n_static :] = rot
            self.poses.pos[w.n_static :] = pos
        for s in range(len(w.solid_bounds)):
            self._bound(s)

    def move_wavemakers(self, t: float) -> None:
        """Every wavemaker to its pose at time t (here and in Bullet)."""
        w = self._world
        for k, wm in enumerate(w.wavemakers):
            s = w.first_wavemaker + k
            self.poses.pos[s] = wm.position(t)
            self._bound(s)
            self._rigid.move_kinematic(wm.name, self.poses.pos[s])

    def _bound(self, s: int) -> None:
        b = self._world.solid_bounds[s]
        sc = self._world.scene.fluid
        m = mesh_reach(self._world.params, sc.spacing, sc.mesh_terms) * 1.01
        corners = np.array([[b[i][0], b[j][1], b[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        c = corners @ self.poses.rot[s].T + self.poses.pos[s]
        self.poses.aabb[s, 0] = c.min(axis=0) - m
        self.poses.aabb[s, 1] = c.max(axis=0) + m


def _prepared(scene: Scene, name: str, mesh, margin: float, cell_margins: float):
    """prepare_surface, a solid the bucket grid cannot take (degenerate faces) a scene error."""
    try:
        return prepare_surface(name, mesh, margin=margin, cell_margins=cell_margins)
    except ValueError as e:
        t = scene.terrain
        dem = t.dem if name == "terrain" and t is not None else None
        what = f" (terrain.dem: raster file '{dem}')" if dem else ""
        where = f"{scene.source}: " if scene.source is not None else ""
        raise SceneError(f"{where}{e}{what}") from None


def build_world(scene: Scene) -> tuple[World, RigidWorld]:
    """The world of a scene and its Bullet world (which the caller closes)."""
    try:
        surfaces, static_meshes, body_meshes = _load_solids(scene)
        wavemakers = _wavemakers(scene)
        series = _inflow_series(scene)
    except SceneError as e:  # mesh errors name the key and the mesh file; add the scene file
        if scene.source is None or str(scene.source) in str(e):
            raise
        raise SceneError(f"{scene.source}: {e}") from None
    lo, hi = _domain(scene, static_meshes, body_meshes)
    lows = [lo[2]] + [m.bounds[0, 2] for _, m, _ in static_meshes]
    lowest_z = float(min(min(lows), min((w.min[2] for w in scene.water), default=np.inf)))
    beds = [lo[2] if c.bed is None else c.bed for c in scene.inflows]
    p = derive(
        scene,
        lowest_z=lowest_z,
        paddle_speeds=tuple(wm.motion.max_speed for wm in wavemakers),
        inflow=tuple((b + s.max_depth, s.max_speed) for b, s in zip(beds, series, strict=True)),
    )
    periodic = _periodic(scene, lo, hi, p.h)
    rigid = RigidWorld(gravity=scene.gravity, dt=p.dt)
    try:
        if scene.domain is not None and scene.domain.walls:
            rigid.add_walls(lo, hi, thickness=max(4 * p.h, 0.1), faces=scene.domain.walls)
        for name, mesh, is_box in static_meshes:
            if is_box:
                rigid.add_static_box(name, *mesh.bounds)
            else:
                rigid.add_static_mesh(name, mesh)
        for wm in wavemakers:
            rigid.add_kinematic_box(wm.name, wm.lo, wm.hi)
        for b, mesh in zip(scene.bodies, body_meshes, strict=True):
            mass = b.mass if b.mass is not None else b.density * float(mesh.volume)
            rigid.add_body(b.name, mesh, mass=mass, friction=b.friction, is_box=b.is_box)
        # the fluid's solids: static meshes as placed, bodies in their body frame (Bullet's COM)
        meshes = [(name, mesh) for name, mesh, _ in static_meshes]
        meshes += [(wm.name, box_mesh(wm.lo, wm.hi)) for wm in wavemakers]
        meshes += [(b.name, rigid.body_surface_mesh(i)) for i, b in enumerate(scene.bodies)]
        # the constraints' bucket grids answer within the contact distance r; the mesh kernel
        # terms' own within their reach (h beyond the walls' gap), whose longer lists would slow
        # the constraints' queries (the same closest points, found among more triangles)
        prepared = [_prepared(scene, name, mesh, p.wall_distance, 2.0) for name, mesh in meshes]
        reach = mesh_reach(p, scene.fluid.spacing, scene.fluid.mesh_terms)
        # (cells of one reach: a particle's list holds the triangles within 3 reaches, not 4)
        reaching = (
            [_prepared(scene, name, mesh, reach, 1.0) for name, mesh in meshes]
            if reach > p.wall_distance
            else prepared
        )
    except BaseException:
        rigid.close()
        raise
    ids = {s.name: s.id for s in surfaces}
    walled = scene.domain.walls if scene.domain is not None else ()
    walls = Walls(
        lo=lo.copy(),
        hi=hi.copy(),
        surface=ids.get("walls", -1),
        closed=np.array([f in walled for f in WALL_FACES], dtype=np.bool_),
        gap=WALL_GAP_FRACTION * scene.fluid.spacing,
        table=wall_table(p.h),
        period=np.where(periodic, hi - lo, 0.0),
    )
    kernel = KERNEL_NAMES[scene.fluid.kernel]
    try:
        inflows = _inflows(scene, series, lo, hi, walls.closed, p)
    except BaseException:
        rigid.close()
        raise
    world = World(
        scene=scene,
        params=p,
        surfaces=tuple(surfaces),
        static_meshes=tuple(static_meshes),
        body_meshes=tuple(body_meshes),
        wavemakers=wavemakers,
        wavemaker_meshes=tuple((wm.name, box_mesh(wm.lo, wm.hi)) for wm in wavemakers),
        inflows=inflows,
        lo=lo,
        hi=hi,
        lowest_z=lowest_z,
        walls=walls,
        no_walls=walls._replace(surface=-1, closed=np.zeros(len(WallFace), dtype=np.bool_)),
        floor_under_terrain=scene.fluid.mesh_terms
        and bool(walls.closed[WallFace.FLOOR])
        and _terrain_covers(static_meshes, surfaces, lo, hi, scene.fluid.spacing),
        solids=concat_surfaces(prepared, [ids[s.name] for s in prepared]),
        solids_in_reach=concat_surfaces(reaching, [ids[s.name] for s in reaching]),
        solid_bounds=tuple(s.bounds for s in prepared),
        n_static=len(static_meshes) + len(wavemakers),
        grid=GridSpec.covering(lo, hi, p.h, periodic=periodic),
        kernel=kernel,
        constants=sph_constants(scene, p),
    )
    return world, rigid


def _terrain_covers(static_meshes, surfaces, lo: np.ndarray, hi: np.ndarray, spacing: float) -> bool:
    """Whether the terrain lies over every point of the floor [lo, hi] (x, y): a ray cast down
    from above the domain at the centre of every cell of a spacing's grid hits it."""
    import trimesh

    terrain = {s.name for s in surfaces if s.kind == SurfaceKind.TERRAIN}
    meshes = [m for name, m, _ in static_meshes if name in terrain]
    if not meshes:
        return False
    mesh = meshes[0]
    n = np.maximum(np.ceil((hi[:2] - lo[:2]) / spacing).astype(int), 1)
    gx, gy = (lo[a] + (np.arange(n[a]) + 0.5) * (hi[a] - lo[a]) / n[a] for a in range(2))
    top = max(float(hi[2]), float(mesh.bounds[1, 2])) + 1.0
    xx, yy = np.meshgrid(gx, gy, indexing="ij")
    origins = np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, top)])
    dirs = np.tile([0.0, 0.0, -1.0], (origins.shape[0], 1))
    hit = trimesh.ray.ray_triangle.RayMeshIntersector(mesh).intersects_any(origins, dirs)
    return bool(np.all(hit))


def sph_constants(scene: Scene, p: Derived) -> SPHConstants:
    """The constants the SPH hot loops take (gravity included)."""
    c_poly6, c_spiky, c_visc = kernel_constants(p.h)
    g = scene.gravity
    return SPHConstants(
        h=p.h,
        c_poly6=c_poly6,
        c_spiky_grad=c_spiky,
        c_visc_lap=c_visc,
        c_wendland_grad=wendland_constants(p.h)[1],
        density_scale=p.summation_mass / p.mass,
        rho0=p.rho0,
        c0=p.c0,
        eos=int(EOS_NAMES[scene.fluid.eos]),
        stiffness=p.stiffness,
        gamma=scene.fluid.gamma,
        rho_min=DENSITY_FLOOR * p.rho0,
        nu=p.nu,
        diffusion=p.diffusion,
        eta2=ETA2_FRACTION * p.h**2,
        spacing=scene.fluid.spacing,
        shifting=scene.fluid.shifting != "none" and scene.fluid.kernel == "wendland",
        shift_clump=SHIFT_ANTI_CLUMPING,
        gx=g[0],
        gy=g[1],
        gz=g[2],
    )


def _load_solids(scene: Scene):
    """The surface table and the meshes of terrain, structures and bodies (world coordinates)."""
    surfaces: list[Surface] = []
    static_meshes: list[tuple[str, object, bool]] = []
    if scene.domain is not None and scene.domain.walls:
        surfaces.append(Surface(0, "walls", SurfaceKind.WALLS))
    if scene.terrain is not None:
        t = scene.terrain
        if t.dem is not None:  # rasterio is imported only by the scenes that need it
            from tsim.sim.dem import dem_mesh
            from tsim.sim.geometry import MAX_MESH_FACES

            mesh = dem_mesh(
                t.dem,
                window=t.window,
                scale=t.scale,
                offset=t.offset,
                nodata=t.nodata or "refuse",
                base=t.base,
                cell=t.cell,
                key="terrain.dem",
                max_faces=MAX_MESH_FACES,
            )
        else:
            mesh = load_mesh(
                t.mesh,
                key="terrain.mesh",
                scale=t.scale,
                offset=t.offset,
                dock=t.dock,
                require_watertight=False,
            )
        surfaces.append(Surface(len(surfaces), "terrain", SurfaceKind.TERRAIN))
        static_meshes.append(("terrain", mesh, False))
    body_meshes = []
    for kind, solids, key in (
        (SurfaceKind.STRUCTURE, scene.structures, "structure"),
        (SurfaceKind.WAVEMAKER, scene.wavemakers, "wavemaker"),
        (SurfaceKind.BODY, scene.bodies, "body"),
    ):
        for i, s in enumerate(solids):
            if kind == SurfaceKind.WAVEMAKER:  # meshed by _wavemakers, moved by SolidPoses
                surfaces.append(Surface(len(surfaces), s.name, kind))
                continue
            if s.is_box:
                mesh = box_mesh(s.min, s.max)
            else:
                mesh = load_mesh(
                    s.mesh, key=f"{key}[{i}].mesh", scale=s.scale, offset=s.offset, require_watertight=True
                )
            surfaces.append(Surface(len(surfaces), s.name, kind))
            if kind == SurfaceKind.BODY:
                body_meshes.append(mesh)
            else:
                static_meshes.append((s.name, mesh, s.is_box))
    return surfaces, static_meshes, body_meshes


def _wavemakers(scene: Scene) -> tuple[Wavemaker, ...]:
    """The scene's wavemakers: each paddle's box at rest and its motion."""
    out = []
    g = float(np.linalg.norm(scene.gravity))
    for i, c in enumerate(scene.wavemakers):
        key = f"wavemaker[{i}]"
        thick = c.thickness if c.thickness is not None else 4.0 * scene.fluid.spacing
        d = scene.domain
        y = c.y if c.y is not None else (d.min[1], d.max[1])
        z = c.z if c.z is not None else (d.min[2], d.max[2])
        lo = np.array([c.x0 - thick, y[0], z[0]])
        hi = np.array([c.x0, y[1], z[1]])
        if c.wave == "solitary":
            trajectory = c.trajectory or DEFAULT_TRAJECTORY
            motion = SolitaryPaddle(height=c.height, depth=c.depth, gravity=g, trajectory=trajectory)
        else:
            try:
                motion = TablePaddle.read(c.motion)
            except MotionError as e:
                raise SceneError(f"{key}.motion: {e}") from None
        ahead = c.x0 + max(motion.stroke, 0.0)
        if d is not None and ahead >= d.max[0]:
            raise SceneError(
                f"{key}: the paddle's face goes to x = {ahead:.4g} m (x0 + its stroke "
                f"{motion.stroke:.4g} m): expected it to stay inside the domain (max x = {d.max[0]:g})"
            )
        out.append(Wavemaker(name=c.name, kind=c.kind, lo=lo, hi=hi, motion=motion))
    return tuple(out)


def _inflow_series(scene: Scene) -> tuple[InflowSeries, ...]:
    """Each [[inflow]]'s series (read and checked: SceneError naming the key, the file and the
    line), with water to bring somewhere and its level under the domain's top."""
    out = []
    for i, c in enumerate(scene.inflows):
        key = f"inflow[{i}]"
        if c.series is None:
            out.append(InflowSeries.constant(c.depth, c.velocity))
            continue
        try:
            s = InflowSeries.read(c.series)
        except SeriesError as e:
            raise SceneError(f"{key}.series: {e}") from None
        thin = 0.5 * ROW_PITCH * 0.5 * scene.fluid.spacing  # Inflow.min_depth: half a row
        if not np.any((s.h >= thin) & (s.u > 0.0)):
            raise SceneError(
                f"{key}.series: {c.series}: nothing would enter: h is below {thin:.3g} m (half a row of "
                f"particles at fluid.spacing = {scene.fluid.spacing:g}) or u is 0 in every row "
                f"(largest h {s.max_depth:g} m, largest u {s.max_speed:g} m/s)"
            )
        d = scene.domain
        bed = d.min[2] if c.bed is None else c.bed
        if bed + s.max_depth > d.max[2]:
            k = int(np.argmax(s.h))
            raise SceneError(
                f"{key}.series: {c.series}: h = {s.max_depth:g} m at t = {s.t[k]:g} s puts the water's level "
                f"at {bed + s.max_depth:g} m, above the domain's top ({d.max[2]:g} m): expected it under it"
            )
        out.append(s)
    return tuple(out)


def _inflows(scene: Scene, series, lo, hi, closed: np.ndarray, p: Derived) -> tuple[Inflow, ...]:
    """The scene's inflows on their faces, the buffer zone one support radius deep; zones that
    would overlap (two inflows meeting at a corner) are refused."""
    out = []
    for i, (c, s) in enumerate(zip(scene.inflows, series, strict=True)):
        ax = FACE_AXIS[c.face]
        along = 1 - ax
        span = c.span if c.span is not None else (float(lo[along]), float(hi[along]))
        # the faces at the span's ends: x faces (0, 1) run along y, whose walls are faces 2, 3
        ends = (2, 3) if along == 1 else (0, 1)
        closed_ends = (
            bool(closed[ends[0]]) and span[0] <= lo[along],
            bool(closed[ends[1]]) and span[1] >= hi[along],
        )
        plane = float(lo[ax] if FACE_INWARD[c.face] > 0 else hi[ax])
        bed = float(lo[2]) if c.bed is None else c.bed
        out.append(Inflow(i, c.face, plane, span, bed, s, p.r, p.h, closed_ends))
    for a in out:
        for b in out:
            if a.index < b.index and a.axis != b.axis and _zones_meet(a, b):
                raise SceneError(
                    f"{scene.source or '<scene>'}: inflow[{b.index}]: its buffer zone ({b.depth:.3g} m "
                    f"inside face {b.face!r}) meets inflow[{a.index}]'s at the corner: expected their "
                    "spans apart"
                )
    return tuple(out)


def _zones_meet(a: Inflow, b: Inflow) -> bool:
    """Whether the buffer zones of inflows on perpendicular faces overlap (in plan)."""

    def box(f: Inflow) -> np.ndarray:
        out = np.zeros((2, 2))
        inside = sorted((f.plane, f.plane + FACE_INWARD[f.face] * f.depth))
        out[:, f.axis] = inside
        out[:, f.along] = f.span
        return out

    ba, bb = box(a), box(b)
    return bool(np.all(ba[0] < bb[1]) and np.all(bb[0] < ba[1]))


def _periodic(scene: Scene, lo: np.ndarray, hi: np.ndarray, h: float) -> np.ndarray:
    """(3,) bool: the periodic axes of the domain, each at least 2 h long (a shorter period would
    put a particle's own image inside its kernel)."""
    axes = scene.domain.periodic if scene.domain is not None else ()
    out = np.array([a in axes for a in ("x", "y", "z")], dtype=np.bool_)
    for ax in np.flatnonzero(out):
        extent = float(hi[ax] - lo[ax])
        if not extent >= 2.0 * h:
            name = "xyz"[ax]
            src = str(scene.source) if scene.source else "<scene>"
            raise SceneError(
                f"{src}: domain.periodic = {list(axes)}: the domain's {name} extent, {extent:.6g} m "
                f"(domain.max - domain.min), is less than 2 h = {2.0 * h:.6g} m, where h = {h:.6g} m is "
                f"the SPH support radius (from fluid.spacing = {scene.fluid.spacing:g} m and "
                f"fluid.neighbours = {scene.fluid.neighbours}): a particle's kernel would reach its "
                f"own image across the seam; expected a {name} extent >= {2.0 * h:.6g} m"
            )
    return out


def _domain(scene: Scene, static_meshes, body_meshes) -> tuple[np.ndarray, np.ndarray]:
    """The domain box: given, or the bounding box of everything with headroom."""
    if scene.domain is not None:
        return np.array(scene.domain.min, dtype=np.float64), np.array(scene.domain.max, dtype=np.float64)
    boxes = [np.array([w.min, w.max]) for w in scene.water]
    boxes += [m.bounds for _, m, _ in static_meshes]
    boxes += [m.bounds for m in body_meshes]
    allb = np.concatenate(boxes)
    lo, hi = allb.min(axis=0), allb.max(axis=0).copy()
    hi[2] += AUTO_DOMAIN_HEADROOM * (hi[2] - lo[2])
    return lo, hi


def concat_surfaces(surfaces: list, ids: list[int]) -> MeshSolids:
    """Pack prepared surfaces (sim.geometry.prepare_surface) into the flat arrays of the
    constraint hot loop; ids[k] is surface k's id in the surface table."""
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
            einner=np.zeros((0, 3), dtype=np.bool_),
            esmooth=np.zeros((0, 3), dtype=np.bool_),
            fsphere=np.zeros((0, 4)),
        )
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
    f64 = np.float64
    corners = np.concatenate(tri)
    centre = corners.mean(axis=1)
    radius = np.sqrt(((corners - centre[:, None, :]) ** 2).sum(axis=2)).max(axis=1)
    return MeshSolids(
        tri=np.ascontiguousarray(np.concatenate(tri), dtype=f64),
        fnormal=np.ascontiguousarray(np.concatenate(fn), dtype=f64),
        enormal=np.ascontiguousarray(np.concatenate(en), dtype=f64),
        vnormal=np.ascontiguousarray(np.concatenate(vn), dtype=f64),
        face_base=np.array(fb, dtype=np.int64),
        grid_origin=np.ascontiguousarray(np.stack(go), dtype=f64),
        grid_cell=np.array(gc, dtype=f64),
        grid_dims=np.ascontiguousarray(np.stack(gd), dtype=np.int64),
        cell_base=np.array(cb, dtype=np.int64),
        cell_start=np.ascontiguousarray(np.concatenate(cs), dtype=np.int64),
        cell_tris=np.ascontiguousarray(np.concatenate(ct), dtype=np.int64),
        surface=np.array(ids, dtype=np.int32),
        einner=np.ascontiguousarray(np.concatenate([s.inner_edges for s in surfaces]), dtype=np.bool_),
        esmooth=np.ascontiguousarray(np.concatenate([s.smooth_edges for s in surfaces]), dtype=np.bool_),
        fsphere=np.ascontiguousarray(np.column_stack([centre, radius * (1.0 + 1e-9)]), dtype=f64),
    )
