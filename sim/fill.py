"""The water at t = 0 (paper section 3.2): each [[water]] volume filled with the HCP lattice of
eq. (5), each particle weighing rho0 times the volume it fills, relaxed to rest before the first
step, with a hydrostatic density where the water rests on the floor or the ground."""

import math

import numpy as np

from tsim.sim.params import RELAX_CONTACT_FRACTION, Derived
from tsim.sim.particles import ParticleStore
from tsim.sim.scene import Scene, SceneError
from tsim.sim.sph.boundary import Poses, Walls, empty_slots, project_solids, wall_concentration
from tsim.sim.sph.constraints import add_rows, project_pairs
from tsim.sim.sph.eos import EOS, EOS_NAMES, apply_eos
from tsim.sim.sph.forces import Kernel, concentration, shift_particles
from tsim.sim.sph.grid import LPGrid, wrap_positions
from tsim.sim.sph.lattice import hcp_fill, hcp_points
from tsim.sim.sph.mesh_terms import MeshCells, empty_near, mesh_concentration, near_solids
from tsim.sim.world import World

# Relaxation of the Jacobi pair projection: < 1 so that summed corrections do not overshoot.
PAIR_RELAXATION = 0.5
# the initial relaxation's shifting moves a particle by at most this fraction of the spacing a pass
SHIFT_LIMIT = 0.05
# the initial positions (relax): this many shifting passes of coefficient INITIAL_SHIFTING, then
# the constraints until none is violated, at most INITIAL_RELAXATION_PASSES passes in all
INITIAL_SHIFT_PASSES = 60
INITIAL_SHIFTING = 0.05
INITIAL_RELAXATION_PASSES = 200


def hydrostatic_density(depth: np.ndarray, scene: Scene, p: Derived) -> np.ndarray:
    """The density whose pressure by the scene's EOS is rho0 |g| depth (depth >= 0)."""
    g = float(np.linalg.norm(scene.gravity))
    load = p.rho0 * g * np.maximum(depth, 0.0)
    if EOS_NAMES[scene.fluid.eos] == EOS.IDEAL:
        return p.rho0 + load / p.stiffness
    return p.rho0 * (1.0 + load / p.stiffness) ** (1.0 / scene.fluid.gamma)


def fill(
    world: World, poses: Poses, *, touching: bool
) -> tuple[ParticleStore, tuple[float, ...], np.ndarray]:
    """The particles of every [[water]] volume, in id order: (state, kg of water per volume, the
    top of the resting column above each particle, -inf for a volume in the air).

    touching: the paper's lattice of touching spheres (every sphere inside the volume; Bullet's
    spheres must not start overlapping) instead of the lattice fitted to the volume."""
    xs, vs, ms, tops = [], [], [], []
    for i, w in enumerate(world.scene.water):
        pts, mass = _fill_volume(world, poses, i, w, touching=touching)
        xs.append(pts)
        vs.append(np.tile(np.asarray(w.velocity, dtype=np.float64), (pts.shape[0], 1)))
        ms.append(np.full(pts.shape[0], mass))
        # hydrostatic below the volume's top if it rests on the floor or the ground (its bottom
        # within a spacing of the lowest solid); a volume in the air falls freely, without pressure
        rests = w.min[2] <= world.lowest_z + world.scene.fluid.spacing
        tops.append(np.full(pts.shape[0], w.max[2] if rests else -np.inf))
    # no volume (a scene whose water all enters through an [[inflow]]): no particle yet
    x = np.ascontiguousarray(np.concatenate(xs)) if xs else np.zeros((0, 3))
    n = x.shape[0]
    state = ParticleStore(
        x=x,
        v=np.ascontiguousarray(np.concatenate(vs)) if vs else np.zeros((0, 3)),
        rho=np.full(n, world.params.rho0),
        p=np.zeros(n),
        ids=np.arange(n, dtype=np.int64),
        m=np.ascontiguousarray(np.concatenate(ms)) if ms else np.zeros(0),
    )
    return state, tuple(float(a.sum()) for a in ms), np.concatenate(tops) if tops else np.zeros(0)


def _fill_volume(world: World, poses: Poses, i: int, w, *, touching: bool) -> tuple[np.ndarray, float]:
    """Lattice points of [[water]] i and their particle mass: the HCP lattice fitted to the
    volume (clipped to the domain), points nearer a closed wall than the particle radius moved
    to it (the wall constraint's distance), points inside a solid or nearer its surface than r
    dropped; the mass is rho0 times the volume of water, the volume less the solids in it,
    shared by the points kept (so the water weighs what the scene asks for). Along a periodic
    axis a volume spanning the whole period gets the lattice that tiles across the seam
    (sim.sph.lattice.hcp_fill); one that does not is fitted to itself, as anywhere."""
    p = world.params
    lo = np.maximum(np.asarray(w.min, dtype=np.float64), world.lo)
    hi = np.minimum(np.asarray(w.max, dtype=np.float64), world.hi)
    where = f"{world.source}: water[{i}] (min = {list(w.min)}, max = {list(w.max)})"
    if np.any(hi <= lo):
        raise SceneError(f"{where} lies outside the domain: expected a volume inside it")
    if touching:
        pts = hcp_points(lo, hi, p.r)
        pitch = np.array([2.0, math.sqrt(3.0), 2.0 * math.sqrt(6.0) / 3.0]) * p.r
    else:
        # along a periodic axis a volume spanning the whole period is tiled across the seam
        tiled = (world.period > 0.0) & (lo <= world.lo) & (hi >= world.hi)
        pts, pitch = hcp_fill(lo, hi, p.r, periodic=tiled)
    # the lattice's points kept r off the closed walls; not off a floor under the terrain, which
    # the water never reaches (with the mesh terms the terrain is met as a wall is, below)
    for ax, lower, plane in world.closed_faces(world.terms_walls(world.scene.fluid.mesh_terms)):
        if lower:
            np.maximum(pts[:, ax], plane + p.r, out=pts[:, ax])
        else:
            np.minimum(pts[:, ax], plane - p.r, out=pts[:, ax])
    keep, water, moved = _clear_of_solids(world, poses, pts, pitch)
    if world.scene.fluid.mesh_terms:
        # with the mesh terms a mesh is met as a wall is: the points within r of it whose cell
        # is mostly water are moved to r (as a wall's are), not dropped, so that the first
        # layer is not left up to a pitch off the face (which the terms would hold)
        beside = ~keep & (water >= 0.5)
        pts[beside] = moved[beside]
        keep |= beside
    volume = float(np.prod(hi - lo)) * float(water.sum()) / water.shape[0]
    if not keep.any():
        raise SceneError(f"{where} lies entirely inside a solid: expected a volume with free space for water")
    pts = np.ascontiguousarray(pts[keep])
    return pts, p.rho0 * volume / pts.shape[0]


def _clear_of_solids(
    world: World, poses: Poses, pts: np.ndarray, pitch: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For lattice points centring cells of size `pitch`: the mask of those at least r from
    every mesh solid and not inside one, the fraction of each cell that is water (a cell within
    r of a surface is sampled at 27 points; one farther is all water or all solid), and every
    point pushed out of the solids to r (as the constraint would)."""
    n = pts.shape[0]
    inside = np.zeros(n, dtype=bool)
    water = np.ones(n)
    if n == 0 or world.solids.surface.shape[0] == 0:
        return ~inside, water, pts.copy()
    probe = pts.copy()
    project_solids(
        probe, world.no_walls, world.solids, poses, world.params.wall_distance, np.zeros(n), empty_slots(n)
    )
    near = np.any(probe != pts, axis=1)
    off = (
        np.stack(np.meshgrid(*[np.array([-1.0, 0.0, 1.0]) / 3.0] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
        * pitch
    )
    sub = (pts[near][:, None, :] + off[None]).reshape(-1, 3)
    sub_solid = np.zeros(sub.shape[0], dtype=bool)
    for mesh in world.meshes:
        lo, hi = mesh.bounds
        # a point below the mesh's box can still be under it (an open terrain's ground whose
        # lowest point is above the floor): the ray goes up, so only the box's top bounds it
        lo = np.array([lo[0], lo[1], -np.inf])
        # points deeper inside a solid than the contact margin: ray test (first hit from behind)
        cand = np.nonzero(~near & ~inside & np.all((pts >= lo) & (pts <= hi), axis=1))[0]
        if cand.size:
            inside[cand[_inside_mesh(mesh, pts[cand])]] = True
        cand = np.nonzero(~sub_solid & np.all((sub >= lo) & (sub <= hi), axis=1))[0]
        if cand.size:
            sub_solid[cand[_inside_mesh(mesh, sub[cand])]] = True
    water[inside] = 0.0
    water[near] = 1.0 - sub_solid.reshape(-1, off.shape[0]).mean(axis=1)
    return ~(near | inside), water, probe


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


def relax(
    world: World,
    poses: Poses,
    st: ParticleStore,
    lp: LPGrid,
    *,
    shifting: bool,
    wall_terms: bool,
    mesh_active: np.ndarray | None = None,
    terms_walls: Walls | None = None,
    mesh_cells: MeshCells | None = None,
) -> None:
    """Before t = 0, the positions alone (no velocity, no impulse): with `shifting`, the fitted
    lattice is relaxed by particle shifting, walls included, to an even concentration (the
    lattice's row offsets leave cells a third of a pitch from a face, which the SPH sums read as
    a dent), so that the first step finds the water at rest in balance rather than kicks it;
    then the pair and solid constraints are projected until none is violated. Leaves the store
    in id order with each particle's concentration in st.conc (zeros without shifting), which
    the first step's wall terms read. Along a periodic axis the sums reach across the seam (the
    neighbour list's images) and the particles pushed across it are wrapped at each rebuild.
    mesh_active (S,) bool: the mesh solids whose kernel terms act (sim.sph.mesh_terms): their
    share of the concentration is in the shifting too, and the particles within h of them shift
    as those near a wall do (the fill drops the lattice's points nearer a mesh than r, which
    leaves a gap of up to a pitch that the mesh terms would otherwise hold). terms_walls: the
    walls whose kernel terms act (World.terms_walls; default every closed wall); mesh_cells: how
    the mesh terms are found cell by cell (sim.sph.mesh_terms.build_mesh_cells; None: face by
    face)."""
    p, sph = world.params, world.constants
    kw = world.walls if terms_walls is None else terms_walls
    n = st.n
    if n == 0:
        return
    grad_conc = np.zeros((n, 3))
    corr = np.zeros((n, 3))
    slots = empty_slots(n)
    zeros = np.zeros(n)
    periodic = world.grid.periodic
    near = empty_near(0)
    # "wendland": the lattice's own rows kept apart (RELAX_CONTACT_FRACTION), whatever the run's
    # safety net; the paper's: its constraint, as its spheres will have it
    relax_d = (
        max(p.contact_distance, RELAX_CONTACT_FRACTION * world.scene.fluid.spacing)
        if shifting
        else p.contact_distance
    )
    for it in range(INITIAL_RELAXATION_PASSES):
        if it % 10 == 0:
            if periodic:  # those pushed across a periodic face come back in (the list's images are fixed)
                wrap_positions(st.x, world.lo, world.period)
            lp.sort()
            lp.build(st.x, p.h)
        if shifting and it < INITIAL_SHIFT_PASSES:
            concentration(st.x, st.m, st.rho, lp.nbr, lp.count, lp.images, sph, st.conc, grad_conc)
            if wall_terms:
                wall_concentration(st.x, kw, p.h, st.conc, grad_conc)
            near_wall = world.near_closed_wall(st.x, p.h, kw)
            if mesh_active is not None:
                if near.count.shape[0] != st.n:
                    near = empty_near(st.n)
                g = world.scene.gravity
                ms = world.solids_in_reach
                near_solids(st.x, kw, ms, poses, mesh_active, p.h, g, zeros[:0], near, mesh_cells)
                mesh_concentration(near, world.walls.table, p.h, st.conc, grad_conc)
                near_wall |= near.count > 0
            # only the particles within h of a closed wall or a mesh (the dent is there): the free
            # surfaces stay where the volume put them
            grad_conc[~near_wall] = 0.0
            shift_particles(st.x, st.conc, grad_conc, INITIAL_SHIFTING * p.h * p.h, SHIFT_LIMIT * 2.0 * p.r)
        moved = project_pairs(st.x, lp.nbr, lp.count, lp.images, relax_d, PAIR_RELAXATION, corr, st.x[:0])
        add_rows(st.x, corr)
        project_solids(st.x, world.walls, world.solids, poses, p.wall_distance, zeros, slots)
        if moved == 0 and (not shifting or it >= INITIAL_SHIFT_PASSES):
            break
    if periodic:
        wrap_positions(st.x, world.lo, world.period)
    if shifting:  # the fluid's own concentration, which the first step's wall terms read
        lp.sort()
        lp.build(st.x, p.h)
        concentration(st.x, st.m, st.rho, lp.nbr, lp.count, lp.images, sph, st.conc, grad_conc)
    # back in id order, as the set-up left them (the Bullet coupling maps ids to spheres)
    st.in_id_order()


def initial_density(world: World, st: ParticleStore, tops: np.ndarray) -> None:
    """ "wendland": the continuity density starts hydrostatic (each volume's own column above each
    particle, tops by particle id), so that water at rest starts at rest; the summation density
    of "paper" needs none."""
    if world.kernel != Kernel.WENDLAND:
        return
    p, sc = world.params, world.scene
    st.rho = hydrostatic_density(tops[st.ids] - st.x[:, 2], sc, p)
    c = world.constants
    apply_eos(st.rho, st.p, c.eos, c.rho0, c.stiffness, c.gamma)
