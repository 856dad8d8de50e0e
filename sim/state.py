"""What the solver hands out: the fluid state and one output frame (dataclasses of arrays)."""

from dataclasses import dataclass
from enum import IntEnum, StrEnum

import numpy as np

# the energy budget's mechanisms (sim.energy), in the order /stats and the tables list them
WORK_NAMES = ("pairs", "solids", "viscosity", "diffusion", "shifting")


class GaugeKind(StrEnum):
    """What a gauge reads ([[gauge]] at = [x, y] or [x, y, z]); the recording's metadata and the
    query's tables spell it as its value."""

    LEVEL = "level"  # the water's level and depth over a point of the plan, and the depth-mean flow
    POINT = "point"  # the pressure and velocity at a point (a sensor when it sits on a face)


class SurfaceKind(IntEnum):
    """What a named surface is."""

    WALLS = 0  # the domain's walls
    TERRAIN = 1  # the scaled, docked coastline mesh
    STRUCTURE = 2  # a static structure (box or mesh)
    BODY = 3  # a dynamic rigid body
    WAVEMAKER = 4  # a paddle moved kinematically (sim.wavemaker)


@dataclass
class FluidState:
    """The fluid of a frame (a copy, in id order) or of a recording. The run's own particles are
    sim.particles.ParticleStore's, sorted by LP-grid cell (the order changes whenever the
    neighbour list is rebuilt)."""

    x: np.ndarray  # (N,3) float64 positions, m
    v: np.ndarray  # (N,3) float64 velocities, m/s
    rho: np.ndarray  # (N,) float64 density, kg/m^3
    p: np.ndarray  # (N,) float64 pressure, Pa
    ids: np.ndarray  # (N,) int64 particle id, stable over the run
    # (N,) float64 particle mass, kg: rho0 times the volume it filled at the start (None: read from
    # a recording that predates per-particle masses; the nominal derived.mass applies)
    m: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.x.shape[0])


@dataclass(frozen=True)
class ContactLog:
    """Particle-solid impulses of one frame, aggregated per (surface, face, LP cell): no impulse is
    lost, the sum over records is the momentum the solids took from the fluid."""

    t: np.ndarray  # (M,) float64 impulse-weighted mean contact time, s
    point: np.ndarray  # (M,3) float64 impulse-weighted mean contact point, world, m
    normal: np.ndarray  # (M,3) float64 unit outward surface normal, world
    impulse: np.ndarray  # (M,3) float64 impulse exerted on the surface, N s
    surface: np.ndarray  # (M,) int32 surface-table id
    face: np.ndarray  # (M,) int32 face of that surface's mesh (walls: 0 x-, 1 x+, 2 y-, 3 y+, 4 floor)
    count: np.ndarray  # (M,) int32 particle contacts merged into the record

    @property
    def n(self) -> int:
        return int(self.t.shape[0])

    def total_by_surface(self, nsurfaces: int) -> np.ndarray:
        """(S,3) summed impulse on every surface, N s."""
        out = np.zeros((nsurfaces, 3))
        np.add.at(out, self.surface, self.impulse)
        return out

    @staticmethod
    def empty() -> "ContactLog":
        z3 = np.zeros((0, 3))
        zi = np.zeros(0, dtype=np.int32)
        return ContactLog(np.zeros(0), z3, z3, z3, zi, zi, zi)


@dataclass(frozen=True)
class RigidContactLog:
    """Rigid-rigid contact impulses (Bullet) of one frame, on body a from body b."""

    t: np.ndarray  # (K,) float64 step end time, s
    body_a: np.ndarray  # (K,) int32 surface id of a (a dynamic body)
    body_b: np.ndarray  # (K,) int32 surface id of b
    point: np.ndarray  # (K,3) contact point on b, world, m
    normal: np.ndarray  # (K,3) unit normal from b to a
    impulse: np.ndarray  # (K,3) impulse on a, N s

    @staticmethod
    def empty() -> "RigidContactLog":
        z3 = np.zeros((0, 3))
        zi = np.zeros(0, dtype=np.int32)
        return RigidContactLog(np.zeros(0), zi, zi, z3, z3, z3)


@dataclass(frozen=True)
class GaugeLog:
    """The gauges' samples of one frame (those since the last frame), a row per gauge and
    sample time, in time order then gauge order (sim.gauges says how each is read)."""

    t: np.ndarray  # (K,) float64 sample time (a step's end), s
    gauge: np.ndarray  # (K,) int32 index into the scene's gauges
    level: np.ndarray  # (K,) float64 free-surface level, m (level gauges; NaN for point gauges)
    depth: np.ndarray  # (K,) float64 flow depth, m (level gauges; NaN for point gauges)
    pressure: np.ndarray  # (K,) float64 gauge pressure, Pa (point gauges; NaN for level gauges)
    velocity: np.ndarray  # (K,3) float64 m/s: depth-averaged horizontal (z = 0) or at the point
    wet: np.ndarray  # (K,) bool: water at the gauge (a dry gauge reads 0 depth, 0 pressure)

    @property
    def n(self) -> int:
        return int(self.t.shape[0])

    @staticmethod
    def empty() -> "GaugeLog":
        z = np.zeros(0)
        return GaugeLog(z, np.zeros(0, dtype=np.int32), z, z, z, np.zeros((0, 3)), np.zeros(0, dtype=bool))

    @staticmethod
    def from_rows(rows: list[tuple]) -> "GaugeLog":
        """A log of rows (t, gauge, level, depth, pressure, ux, uy, uz, wet), sorted by time then
        gauge (the solver's samples, or a recording's messages)."""
        if not rows:
            return GaugeLog.empty()
        rows = sorted(rows, key=lambda r: (r[0], r[1]))
        t, g, level, depth, pressure, ux, uy, uz, wet = (np.array(c) for c in zip(*rows, strict=True))
        return GaugeLog(
            t=t.astype(np.float64),
            gauge=g.astype(np.int32),
            level=level.astype(np.float64),
            depth=depth.astype(np.float64),
            pressure=pressure.astype(np.float64),
            velocity=np.stack([ux, uy, uz], axis=1).astype(np.float64),
            wet=wet.astype(bool),
        )


@dataclass(frozen=True)
class ForceLog:
    """The loads on every surface of one frame, at impact resolution (sim.force_history): sample k is the
    mean over (t[k] - duration[k], t[k]], so sum_k force[k] duration[k] is the surfaces' impulse."""

    t: np.ndarray  # (K,) float64 the sample's end, s
    duration: np.ndarray  # (K,) float64 its length, s
    force: np.ndarray  # (K,S,3) float64 the fluid's force on each surface, N
    moment: np.ndarray  # (K,S,3) float64 its moment about the surface's reference point, N m
    contact: np.ndarray  # (K,S,3) float64 the dynamic bodies' contact force on each surface, N

    @property
    def n(self) -> int:
        return int(self.t.shape[0])

    @staticmethod
    def empty(surfaces: int) -> "ForceLog":
        z = np.zeros((0, surfaces, 3))
        return ForceLog(np.zeros(0), np.zeros(0), z, z.copy(), z.copy())


@dataclass(frozen=True)
class BodyStates:
    """Pose and velocity of every dynamic body (centre of mass frame)."""

    names: tuple[str, ...]
    position: np.ndarray  # (B,3) m
    quaternion: np.ndarray  # (B,4) x, y, z, w
    velocity: np.ndarray  # (B,3) m/s
    angular_velocity: np.ndarray  # (B,3) rad/s


@dataclass(frozen=True)
class WavemakerStates:
    """Where every wavemaker is: its translation from its rest pose, and its velocity."""

    names: tuple[str, ...]
    position: np.ndarray  # (K,3) displacement from the rest pose, m (a piston's: X(t), 0, 0)
    velocity: np.ndarray | None  # (K,3) m/s; None read back from a recording (a pose only)


@dataclass(frozen=True)
class ColourField:
    """Smoothed colour field on the LP grid's nodes: values[a, b, c] at origin + (a, b, c) * spacing."""

    origin: np.ndarray  # (3,) m
    spacing: float  # node spacing = h, m
    values: np.ndarray  # (nx, ny, nz) float32, dimensionless (1 inside the fluid)


@dataclass(frozen=True)
class FrameStats:
    """Per-frame run statistics."""

    t: float  # simulated time, s
    steps: int  # time steps taken since the start
    dt: float  # time step, s
    particles: int  # fluid particles alive: the initial ones + entered - lost
    lost: int  # particles removed so far (left the domain)
    kinetic_energy: float  # fluid kinetic energy, J
    max_speed: float  # fastest particle, m/s
    wall_time: float  # wall-clock seconds since the start of the run
    entered: int = 0  # particles that entered so far through the [[inflow]]s
    # the energy budget (sim.energy), J: the fluid's potential energy in gravity (from z = 0) and
    # elastic energy, and the work each mechanism did on it since t = 0 (negative: it took it).
    # Read as NaN from a recording from before them
    potential_energy: float = 0.0
    elastic_energy: float = 0.0
    work_pairs: float = 0.0  # the pair constraint
    work_solids: float = 0.0  # the solid constraints (a moving paddle or body gives energy)
    work_viscosity: float = 0.0
    work_diffusion: float = 0.0  # delta-SPH density diffusion
    work_shifting: float = 0.0  # particle shifting (its change of the potential energy)

    def progress(self) -> str:
        """The statistics a progress bar shows beside a frame (tsim record, tsim simulate)."""
        return (
            f"t={self.t:.4g}s n={self.particles} lost={self.lost}"
            + (f" entered={self.entered}" if self.entered else "")
            + f" dt={self.dt:.2e}s vmax={self.max_speed:.3g}m/s"
        )


@dataclass(frozen=True)
class Frame:
    """One output frame: a copy of the fluid, and everything that happened since the last frame."""

    index: int
    time: float  # simulated time, s
    fluid: FluidState  # copy, sorted by particle id
    contacts: ContactLog
    rigid_contacts: RigidContactLog
    colour: ColourField | None
    bodies: BodyStates
    stats: FrameStats
    gauges: GaugeLog | None = None  # the gauges' samples since the last frame
    forces: ForceLog | None = None  # the surfaces' force history since the last frame
    wavemakers: WavemakerStates | None = None  # the paddles' poses (None: the run has none)


@dataclass(frozen=True)
class Checkpoint:
    """Everything a run needs to go on after frame `frame` as if it had never stopped: the solver's
    state in double precision, the fluid's arrays in the solver's own order (the LP grid's stable
    sort then orders the next step exactly as in the unbroken run)."""

    frame: int  # the frame whose state this is
    time: float  # simulated time, s
    steps: int  # time steps taken
    lost: int  # particles removed so far
    x: np.ndarray  # (N,3) float64 positions, m
    v: np.ndarray  # (N,3) float64 velocities, m/s
    rho: np.ndarray  # (N,) float64 density (carried by the continuity equation), kg/m^3
    p: np.ndarray  # (N,) float64 pressure, Pa
    m: np.ndarray  # (N,) float64 mass, kg
    ids: np.ndarray  # (N,) int64 particle id
    conc: np.ndarray  # (N,) float64 the last step's concentration (the wall terms read it)
    surface_impulse: np.ndarray  # (S,3) impulse each surface took since t = 0, N s
    bodies: np.ndarray  # (B,13) Bullet's base states (sim.rigid.RigidWorld.base_states)
    bullet: bytes  # Bullet's own snapshot of its world (RigidWorld.snapshot; empty: no bodies)
    entered: int = 0  # particles that entered through the inflows so far
    next_id: int | None = None  # the id the next particle to enter takes (None: initial + entered)
    # per [[inflow]]: (the volume summed and not yet emitted, m^3; the layers emitted)
    inflow: tuple[tuple[float, int], ...] = ()
    # the energy budget's work since t = 0 (sim.energy.EnergyBudget's fields by name), J; empty in
    # a checkpoint from before it (the resumed run's budget then starts from zero)
    energy: tuple[tuple[str, float], ...] = ()
