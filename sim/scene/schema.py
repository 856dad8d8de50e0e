"""What a scene is: its tables as frozen dataclasses, each key's field with its unit, meaning
and default (keys.py says what each key accepts), the limits of a scene, and its errors."""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from tsim.sim.faces import FACE, SIDE_FACES, WALL_FACES
from tsim.sim.state import GaugeKind

Vec3 = tuple[float, float, float]


_NAME_RE = re.compile(r"[A-Za-z0-9_.-]+")


_RESERVED_NAMES = ("walls", "terrain")


MAX_GRAVITY = 1000.0  # m/s^2, about 100 g: [physics] gravity beyond it is refused


PERIODIC_AXES = ("x", "y")  # the axes a domain may be periodic along (never z: gravity's)


_MAX_PARTICLES = 2**31 - 1  # particle indices are int32


INFLOW_FACES = SIDE_FACES  # the faces an [[inflow]] may enter through


# The most [[gauge]] tables a scene may have: a wave basin's experiments carry tens to a few
# hundred gauges; each one's sample is a pass over every particle, every step (sim/gauges.py),
# and its set-up casts ~1,300 rays for a level gauge's disc: 2,000 gauges took 45 s for 40 steps
MAX_GAUGES = 1000


class SceneError(ValueError):
    """Bad scene input: the message names the file, the dotted key, the value, the expectation."""


class SceneWarning(UserWarning):
    """An input of the scene taken on an assumption, not refused: the message names the file and
    says what was assumed (a raster without a CRS taken as metres). tsim prints it as
    `tsim: warning: ...`."""


def _key(default: Any = dataclasses.MISSING, *, unit: str, doc: str, none: str | None = None) -> Any:
    """A scene key's dataclass field, with what the manual's scene reference says of it: its unit
    ("-" for a dimensionless number, a name, a choice or a path), its meaning, and for a key whose
    default is None what leaving it out means. The reference (docs/, generated from SCHEMA) takes
    these, the default and the limits its check enforces from here, so they cannot drift."""
    metadata = {"unit": unit, "doc": doc}
    if none is not None:
        metadata["none"] = none
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


@dataclass(frozen=True)
class RunConfig:
    """[run]: what to simulate for how long and how often to write a frame."""

    name: str = _key(unit="-", doc="run name, used for output file names (runs/<name>.mcap)")
    duration: float = _key(unit="s", doc="simulated time to run")
    fps: float = _key(
        50.0, unit="1/s", doc="output frames per simulated second (duration * fps must be at least 1)"
    )
    checkpoint_every: int = _key(
        25,
        unit="-",
        doc="a checkpoint (what `tsim record --resume` goes on from) every this many frames; an "
        "interrupted run also checkpoints its last frame",
    )
    force_rate: float | None = _key(
        None,
        unit="1/s",
        doc="force history samples per simulated second. Each sample is the impulse over its "
        "interval divided by the interval (a frame also ends one), so the history integrates exactly "
        "to the impulse log",
        none="every time step",
    )
    model_scale: float | None = _key(
        None,
        unit="-",
        doc="the scene is a laboratory model at 1:model_scale (Froude similarity): tsim analyze adds "
        "the prototype's figures (analyze/froude.py)",
        none="the scene is at full scale",
    )


@dataclass(frozen=True)
class FluidConfig:
    """[fluid]: SPH discretisation and material parameters."""

    spacing: float = _key(unit="m", doc="particle spacing = HCP nearest-neighbour distance 2r")
    density: float = _key(1000.0, unit="kg/m^3", doc="rest density rho0")
    eos: Literal["tait", "ideal"] = _key(
        "tait",
        unit="-",
        doc='equation of state: "tait" (paper eq. 11, Becker & Teschner 2007) | "ideal" (eq. 10)',
    )
    gamma: float = _key(7.0, unit="-", doc="Tait exponent")
    viscosity: float = _key(1.0e-6, unit="m^2/s", doc="kinematic viscosity nu; water 1e-6")
    artificial_viscosity: float | None = _key(
        None,
        unit="-",
        doc="Monaghan alpha: adds nu_art = alpha*h*c0/10, m^2/s (h the support, twice the smoothing length)",
        none='the kernel\'s default (sim.params.ARTIFICIAL_VISCOSITY: 0.002 "wendland", low so that a '
        'wave keeps its height, the manual\'s "Waves that travel"; 0.02 "paper", as it was built with)',
    )
    neighbours: int = _key(50, unit="-", doc="target neighbour count that fixes h")
    neighbour_skin: float = _key(
        0.1,
        unit="-",
        doc="the neighbour list's skin as a fraction of h: the list holds the pairs within h (1 + "
        "skin) and is kept from step to step until two particles may have come within h unseen "
        "(a Verlet list; sim.sph.grid.LPGrid.refresh). 0 rebuilds it every step within h. The "
        "same pairs either way; only the sums' order differs. With periodic axes at most "
        "half the shortest period less h",
    )
    sound_speed: float | None = _key(None, unit="m/s", doc="numerical speed of sound c0", none="10 * v_max")
    courant: float = _key(0.5, unit="-", doc="Courant number C of eq. (6)")
    iterations: int = _key(2, unit="-", doc="constraint projection iterations per step")
    coupling: Literal["constraints", "bullet"] = _key(
        "constraints",
        unit="-",
        doc='fluid-solid coupling mode: "constraints" (the particles are spheres kept apart and off '
        'the solids by geometric constraints) | "bullet" (the paper\'s: every particle a Bullet sphere)',
    )
    kernel: Literal["wendland", "paper"] = _key(
        "wendland",
        unit="-",
        doc='SPH formulation: "wendland" (Wendland C2 kernel, density by the continuity equation with '
        'delta-SPH diffusion, Morris viscosity) | "paper" (the paper\'s poly6 summation density, spiky '
        "pressure gradient and viscosity-kernel Laplacian, eqs. 1, 7-9)",
    )
    density_diffusion: float = _key(
        0.03,
        unit="-",
        doc='delta-SPH density diffusion coefficient delta ("wendland" only): 0.03, measured against '
        '0.1 (the manual\'s "Waves that travel": the settled tank stands 1% higher, a solitary wave '
        "keeps 2% more of its height)",
    )
    contact_fraction: float | None = _key(
        None,
        unit="-",
        doc="the pair constraint's distance as a fraction of the spacing. An expert key: at 0.87 the "
        "constraint acts between most nearest neighbours of a settled liquid and takes a third of a "
        "solitary wave's height within 5 depths (the manual's \"Waves that travel\")",
        none='the kernel\'s default (sim.params.PAIR_CONTACT_FRACTION: 0.5 "wendland", a safety net on '
        'the pairs a step brings closer; 0.8 "paper", on every pair)',
    )
    shifting: Literal["none", "sun2017"] = _key(
        "none",
        unit="-",
        doc='particle shifting during the run ("wendland" only): "none" | "sun2017" (the delta+-SPH '
        "shifting of Sun et al. 2017: dr = -A h v_max dt sum_j V_j (1 + 0.2 (W_ij/W(spacing))^4) "
        "grad W_ij, none at the free surface, tangential near it and along the walls). An expert key, "
        'measured against the default and not adopted (the manual\'s "Waves that travel")',
    )
    shifting_coefficient: float = _key(2.0, unit="-", doc="A: Sun et al.'s CFL Ma (2 h_s)^2")
    mesh_terms: bool = _key(
        False,
        unit="-",
        doc="the terrain's and the structures' kernel terms (\"wendland\" only; sim.sph.mesh_terms): "
        "their share of the kernel sums, a mirrored pressure, their share of the gradient correction, "
        "as the walls have, and a fill that meets a mesh as a wall. Measured (the manual's \"Loads on "
        "structures at rest\"): a column's faces within 1% of hydrostatic at spacing 0.02 and a "
        "submerged block's top within 0.2% (4% and 11% under without); not yet the default (bodies "
        "and wavemakers keep their constraints alone, the coast figures are measured without it)",
    )


@dataclass(frozen=True)
class DomainConfig:
    """[domain]: the axis-aligned simulation box."""

    min: Vec3 = _key(unit="m", doc="lower corner")
    max: Vec3 = _key(unit="m", doc="upper corner (each component > min)")
    walls: tuple[str, ...] = _key(
        WALL_FACES,
        unit="-",
        doc="the faces of the box that are solid walls, of WALL_FACES; the top is always open. TOML: "
        'true (all five, the default), false (none) or a list of names, e.g. ["x-", "y-", "y+", '
        '"floor"] leaves the x+ side open: water that crosses it leaves the domain and is counted. '
        "With periodic axes, true means every face but theirs, and a list may not name theirs",
    )
    periodic: tuple[str, ...] = _key(
        (),
        unit="-",
        doc="the axes along which the box repeats, of PERIODIC_AXES: water leaving through one of "
        "the axis's faces comes back through the other, and the SPH sums reach across (a slab a few "
        'kernel widths wide stands for a 2D flume). TOML: a list, e.g. ["y"]; default none',
    )


@dataclass(frozen=True)
class TerrainConfig:
    """[terrain]: the ground / coastline, a static triangle mesh or an elevation raster (a DEM).

    Exactly one of mesh and dem (absolute, resolved paths; relative ones are relative to the
    scene file's folder). A dem is meshed by sim/dem.py: x = (X - window xmin) * scale,
    y = (Y - window ymin) * scale, z = elevation * scale (its datum kept), then + offset."""

    mesh: Path | None = _key(
        None, unit="-", doc="a triangle mesh file (OBJ, STL, PLY, GLB, OFF)", none="no mesh (then dem)"
    )
    dem: Path | None = _key(
        None,
        unit="-",
        doc="an elevation raster (GeoTIFF, ESRI ASCII grid .asc, what GDAL reads): band 1, north-up "
        "geotransform, projected coordinates in metres",
        none="no raster (then mesh)",
    )
    scale: float = _key(
        1.0, unit="-", doc="uniform scale factor; a dem's default: 1 / [run] model_scale if given"
    )
    dock: bool = _key(
        True, unit="-", doc="move the scaled mesh's bounding-box min corner to the origin (never a dem)"
    )
    offset: Vec3 = _key((0.0, 0.0, 0.0), unit="m", doc="translation applied after docking")
    still_water: float | None = _key(
        None,
        unit="m",
        doc="the still-water level (z, the scene's coordinates, inside the domain): the sea's surface "
        "at rest, what runup is measured above (tsim analyze)",
        none="inferred from the [[water]] volumes at rest when their tops agree, else guessed (and said so)",
    )
    window: tuple[float, float, float, float] | None = _key(
        None,
        unit="m",
        doc="dem only: the part meshed, [xmin, ymin, xmax, ymax] in the raster's coordinates (its CRS "
        "units), inside its bounds",
        none="the whole raster",
    )
    nodata: Literal["refuse", "fill"] | None = _key(
        None,
        unit="-",
        doc='dem only: its no-data cells: "refuse" | "fill" (each the elevation of the nearest valid cell)',
        none='"refuse" (a dem\'s default)',
    )
    cell: float | None = _key(
        None, unit="m", doc="dem only: resample to cells of about this, model m", none="its own cells"
    )
    base: float | None = _key(
        None,
        unit="m",
        doc="dem only: the z of the solid's flat bottom (model coordinates)",
        none="the lowest elevation minus max(10% of the relief, one cell)",
    )


@dataclass(frozen=True)
class WaterConfig:
    """[[water]]: one axis-aligned box filled with fluid particles at t = 0."""

    min: Vec3 = _key(unit="m", doc="lower corner of the volume")
    max: Vec3 = _key(unit="m", doc="upper corner (each component > min)")
    velocity: Vec3 = _key((0.0, 0.0, 0.0), unit="m/s", doc="initial velocity")


@dataclass(frozen=True)
class SolidConfig:
    """[[structure]] (static) or [[body]] (dynamic rigid body): a box or a mesh."""

    name: str = _key(unit="-", doc='unique among all structures and bodies; not "walls"/"terrain"')
    min: Vec3 | None = _key(None, unit="m", doc="box lower corner (box form)", none="mesh form")
    max: Vec3 | None = _key(None, unit="m", doc="box upper corner (box form)", none="mesh form")
    mesh: Path | None = _key(
        None, unit="-", doc="mesh form (a triangle mesh file), exclusive with min/max", none="box form"
    )
    scale: float = _key(1.0, unit="-", doc="mesh scale factor, mesh form only")
    offset: Vec3 = _key((0.0, 0.0, 0.0), unit="m", doc="mesh translation after scaling, mesh form only")
    mass: float | None = _key(None, unit="kg", doc="bodies only: the body's mass", none="density gives it")
    density: float | None = _key(
        None,
        unit="kg/m^3",
        doc="bodies only; exactly one of mass/density for a body, neither for a structure",
        none="mass gives it",
    )
    friction: float = _key(0.5, unit="-", doc="Bullet lateral friction coefficient")

    @property
    def is_box(self) -> bool:
        """True for the box form (min/max), False for the mesh form."""
        return self.mesh is None


@dataclass(frozen=True)
class GaugeConfig:
    """[[gauge]]: a virtual instrument sampled by the solver.

    at = [x, y]: a level gauge (a flume's wave gauge): free-surface level, flow depth and
    depth-averaged horizontal velocity of the water column over (x, y).
    at = [x, y, z]: a point gauge: pressure and velocity at the point; placed on a solid's face,
    a pressure sensor."""

    name: str = _key(unit="-", doc="unique among the gauges")
    at: tuple[float, ...] = _key(
        unit="m", doc="(x, y): a level gauge; (x, y, z): a point gauge, on a solid's face a pressure sensor"
    )
    rate: float | None = _key(None, unit="1/s", doc="samples per simulated second", none="every time step")
    radius: float | None = _key(
        None,
        unit="m",
        doc="point gauges only: the radius they read over. A sensor's disc on its face (a transducer's "
        "diaphragm), else the interpolation's support",
        none="the run's support radius h",
    )

    @property
    def kind(self) -> GaugeKind:
        """LEVEL for at = [x, y], POINT for at = [x, y, z]."""
        return GaugeKind.LEVEL if len(self.at) == 2 else GaugeKind.POINT


@dataclass(frozen=True)
class WavemakerConfig:
    """[[wavemaker]]: a piston paddle driven kinematically (its motion prescribed), its face
    normal +x at x = x0 at rest, spanning y and z; a box `thickness` deep behind its face.
    Driven by `wave` (with height and depth) or by `motion` (a CSV of t, x), exactly one."""

    name: str = _key(unit="-", doc="unique among structures, bodies and wavemakers")
    x0: float = _key(unit="m", doc="the paddle face's rest position")
    kind: Literal["piston"] = _key("piston", unit="-", doc="the paddle's kind")
    wave: Literal["solitary"] | None = _key(
        None,
        unit="-",
        doc="\"solitary\": a piston's trajectory (Goring's 1978 principle) for a solitary wave of "
        "`height` H on `depth` d, after the solitary-wave theory `trajectory` names",
        none="motion drives the paddle",
    )
    height: float | None = _key(
        None, unit="m", doc="the target wave height H (H/d <= 0.6), with wave", none="no wave"
    )
    depth: float | None = _key(
        None, unit="m", doc="the still-water depth d in front of the paddle, with wave", none="no wave"
    )
    trajectory: Literal["grimshaw1971", "guizien2002", "goring1978"] | None = _key(
        None,
        unit="-",
        doc='wave = "solitary": the solitary wave the paddle follows (sim.wavemaker.SolitaryPaddle): '
        '"guizien2002" (Rayleigh\'s, Guizien & Barthelemy 2002: the default, its wave the nearest H '
        "as it travels) | \"grimshaw1971\" (Grimshaw's third-order wave: the full wave's volume and "
        "celerity) | \"goring1978\" (Boussinesq's, Goring's own: 7% short of the full wave's volume "
        "at H/d = 0.3)",
        none='"guizien2002"',
    )
    motion: Path | None = _key(
        None,
        unit="-",
        doc="a paddle record: a CSV with columns t (s) and x (m, the displacement from x0), as lab "
        "wavemakers write it",
        none="wave drives the paddle",
    )
    y: tuple[float, float] | None = _key(
        None, unit="m", doc="the paddle's extent across, [low, high]", none="the domain's"
    )
    z: tuple[float, float] | None = _key(
        None, unit="m", doc="its extent up, [low, high]", none="the domain's"
    )
    thickness: float | None = _key(
        None, unit="m", doc="the paddle's depth behind its face", none="4 particle spacings"
    )


@dataclass(frozen=True)
class InflowConfig:
    """[[inflow]]: water entering through an open face of the domain from a shallow-water model's
    record at the face (sim/inflow.py): a CSV series of depth h(t) and velocity u(t), or a constant
    depth and velocity, exactly one."""

    face: Literal["x-", "x+", "y-", "y+"] = _key(unit="-", doc="the face, open (not in [domain] walls)")
    series: Path | None = _key(
        None,
        unit="-",
        doc="a CSV with columns t (s), h (m, the depth above the bed at the face) and u (m/s, normal to "
        "the face, into the domain, >= 0); '#' comments",
        none="a constant depth and velocity",
    )
    depth: float | None = _key(None, unit="m", doc="a constant h, with velocity", none="series")
    velocity: float | None = _key(None, unit="m/s", doc="a constant u, with depth", none="series")
    bed: float | None = _key(None, unit="m", doc="the bed's z at the face", none="the domain's floor")
    y: tuple[float, float] | None = _key(
        None, unit="m", doc="the span along an x face, [low, high]", none="the whole face"
    )
    x: tuple[float, float] | None = _key(
        None, unit="m", doc="the span along a y face, [low, high]", none="the whole face"
    )

    @property
    def span(self) -> tuple[float, float] | None:
        return self.y if FACE[self.face].axis == 0 else self.x


@dataclass(frozen=True)
class Scene:
    """A whole validated scene."""

    run: RunConfig  # [run]
    fluid: FluidConfig  # [fluid]
    water: tuple[WaterConfig, ...]  # [[water]] volumes, at least one
    domain: DomainConfig | None = None  # [domain], None: unbounded
    terrain: TerrainConfig | None = None  # [terrain], None: no terrain mesh
    structures: tuple[SolidConfig, ...] = ()  # [[structure]] static solids
    bodies: tuple[SolidConfig, ...] = ()  # [[body]] dynamic rigid bodies
    gauges: tuple[GaugeConfig, ...] = ()  # [[gauge]] level and point gauges
    wavemakers: tuple[WavemakerConfig, ...] = ()  # [[wavemaker]] kinematic paddles
    inflows: tuple[InflowConfig, ...] = ()  # [[inflow]] water entering through open faces
    gravity: Vec3 = _key(
        (0.0, 0.0, -9.81), unit="m/s^2", doc="gravitational acceleration ([physics] gravity)"
    )
    source: Path | None = None  # the scene file (absolute), if loaded from one


_DEM_ONLY = ("window", "nodata", "cell", "base")  # [terrain] keys of a dem only


# the largest H/d a wavemaker's solitary wave may have: Goring's first-order trajectory makes
# a clean wave up to about this (beyond, the wave sheds a tail; it breaks near 0.78)
MAX_SOLITARY_RATIO = 0.6


def water_particles(scene: Scene) -> tuple[float, float]:
    """(the scene's water volume, m^3, and about how many particles fill it on the HCP lattice)."""
    s = scene.fluid.spacing
    volume = sum(math.prod(h - lo for lo, h in zip(w.min, w.max, strict=True)) for w in scene.water)
    cell = s**3 / math.sqrt(2.0)  # volume per particle of an HCP lattice, m^3
    return volume, volume / cell if cell > 0 else math.inf
