"""Scene file (TOML, SI units, z up) read into frozen dataclasses and fully validated."""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import numbers
import os
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NoReturn

from tsim.sim.faces import FACE, SIDE_FACES, WALL_FACES
from tsim.sim.state import GaugeKind

__all__ = [
    "DomainConfig",
    "FluidConfig",
    "GaugeConfig",
    "InflowConfig",
    "RunConfig",
    "Scene",
    "SceneError",
    "SolidConfig",
    "TerrainConfig",
    "WaterConfig",
    "WavemakerConfig",
    "check_fits_in_memory",
    "load_scene",
    "parse_scene",
    "scene_to_dict",
    "with_overrides",
]

Vec3 = tuple[float, float, float]

_NAME_RE = re.compile(r"[A-Za-z0-9_.-]+")
_RESERVED_NAMES = ("walls", "terrain")
MAX_GRAVITY = 1000.0  # m/s^2, about 100 g: [physics] gravity beyond it is refused
PERIODIC_AXES = ("x", "y")  # the axes a domain may be periodic along (never z: gravity's)
# memory of one fluid particle over a run, bytes: peak RSS per particle measured by
# benchmarks/step.py at 1M particles was 1588 (solver arrays, neighbour list, contact slots)
_BYTES_PER_PARTICLE = 1600
_MAX_PARTICLES = 2**31 - 1  # particle indices are int32
_REQUIRED_HINTS = {
    "name": "a name of letters, digits, '_', '.', '-'",
    "duration": "the simulated time to run, s (> 0)",
    "spacing": "the particle spacing, m (> 0)",
    "min": "the lower corner [x, y, z], m",
    "max": "the upper corner [x, y, z], m",
    "mesh": "a mesh file path (relative to the scene file)",
    "dem": "an elevation raster path, GeoTIFF or ESRI ASCII grid (relative to the scene file)",
}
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


# --------------------------------------------------------------------------- parsing helpers

Converter = Callable[[Any, str], Any]


def _vec_repr(value: Any) -> Any:
    """Show vectors as lists in messages, as the user wrote them."""
    return list(value) if isinstance(value, tuple) else value


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


class _Parser:
    """Validating readers that raise SceneError with the file label and dotted key."""

    def __init__(self, label: str, base_dir: Path) -> None:
        self.label = label  # file name (or "<scene>") that starts every message
        self.base_dir = base_dir  # folder relative mesh paths are resolved against

    # ---- errors
    def fail(self, key: str, value: Any, expected: str) -> NoReturn:
        msg = f"{self.label}: {key} = {_vec_repr(value)!r}: {expected}"
        raise SceneError(msg)

    def fail_key(self, key: str, text: str) -> NoReturn:
        msg = f"{self.label}: {key}: {text}"
        raise SceneError(msg)

    # ---- scalar converters: (value, key) -> converted value
    def number(
        self,
        value: Any,
        key: str,
        *,
        gt: float | None = None,
        ge: float | None = None,
        le: float | None = None,
    ) -> float:
        parts = [f"> {gt:g}" if gt is not None else "", f">= {ge:g}" if ge is not None else ""]
        parts.append(f"<= {le:g}" if le is not None else "")
        bound = " and ".join(p for p in parts if p)
        expected = f"expected a number {bound}" if bound else "expected a finite number"
        if not _is_number(value) or not math.isfinite(value):
            self.fail(key, value, expected)
        x = float(value)
        if (gt is not None and not x > gt) or (ge is not None and not x >= ge):
            self.fail(key, value, expected)
        if le is not None and not x <= le:
            self.fail(key, value, expected)
        return x

    def positive(self, value: Any, key: str) -> float:
        return self.number(value, key, gt=0.0)

    def non_negative(self, value: Any, key: str) -> float:
        return self.number(value, key, ge=0.0)

    def finite(self, value: Any, key: str) -> float:
        return self.number(value, key)

    def integer_in(self, lo: int, hi: int) -> Converter:
        def convert(value: Any, key: str) -> int:
            is_int = isinstance(value, numbers.Integral) and not isinstance(value, bool)
            if not is_int or not lo <= int(value) <= hi:
                self.fail(key, value, f"expected an integer in {lo}..{hi}")
            return int(value)

        return convert

    def boolean(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            self.fail(key, value, "expected a boolean (true or false)")
        return value

    def name(self, value: Any, key: str) -> str:
        if not isinstance(value, str) or not _NAME_RE.fullmatch(value):
            self.fail(key, value, "expected a non-empty string of letters, digits, '_', '.', '-'")
        if not value.strip("."):  # "." and ".." name folders: runs/.. is not a run's own
            self.fail(key, value, "expected a name that is not only dots ('.' and '..' are folders)")
        return value

    def choice(self, *allowed: str) -> Converter:
        def convert(value: Any, key: str) -> str:
            if not isinstance(value, str) or value not in allowed:
                self.fail(key, value, "expected one of " + ", ".join(map(repr, allowed)))
            return value

        return convert

    def vector(self, value: Any, key: str) -> Vec3:
        ok = isinstance(value, list | tuple) and len(value) == 3
        if not ok or not all(_is_number(c) and math.isfinite(c) for c in value):
            self.fail(key, value, "expected a list of exactly 3 finite numbers [x, y, z]")
        return (float(value[0]), float(value[1]), float(value[2]))

    def path(self, value: Any, key: str, *, what: str = "mesh file") -> Path:
        if isinstance(value, str) and value:
            raw = Path(value)
        elif isinstance(value, Path):
            raw = value
        else:
            self.fail(key, value, "expected a file path string")
        raw = raw.expanduser()
        resolved = (raw if raw.is_absolute() else self.base_dir / raw).resolve()
        if not resolved.is_file():
            state = "is not a file" if resolved.exists() else "does not exist"
            self.fail(key, str(value), f"expected an existing {what}, but {resolved} {state}")
        return resolved

    # ---- tables
    def check_keys(self, table: Mapping[str, Any], key: str, allowed: tuple[str, ...]) -> None:
        for k in table:
            if k in allowed:
                continue
            where = f"{key}.{k}" if key else str(k)
            kind = "key" if key else "table"
            text = f"unknown {kind}; allowed {kind}s: " + ", ".join(allowed)
            close = difflib.get_close_matches(str(k), allowed, n=1, cutoff=0.6)
            if close:
                text += f"; did you mean {close[0]!r}?"
            self.fail_key(where, text)

    def section(
        self,
        value: Any,
        key: str,
        spec: Mapping[str, Check],
        required: tuple[str, ...] = (),
    ) -> dict[str, Any]:
        """Validate one table: type, unknown keys, required keys, each value (spec: its keys'
        checks, in the order a message lists them)."""
        if not isinstance(value, Mapping):
            self.fail(key, value, "expected a table")
        self.check_keys(value, key, tuple(spec))
        for k in required:
            if k not in value:
                hint = _REQUIRED_HINTS.get(k, "a value")
                self.fail_key(f"{key}.{k}", f"missing required key; expected {hint}")
        return {k: spec[k](self, v, f"{key}.{k}") for k, v in value.items()}

    def array_of_tables(self, value: Any, key: str) -> list[Mapping[str, Any]]:
        if not isinstance(value, list | tuple) or not all(isinstance(t, Mapping) for t in value):
            self.fail(key, value, f"expected an array of tables ([[{key}]])")
        return list(value)

    def box_order(self, key: str, lo: Vec3, hi: Vec3) -> None:
        if not all(h > low for low, h in zip(lo, hi, strict=True)):
            self.fail(f"{key}.max", hi, f"expected each component > {key}.min = {list(lo)}")


# --------------------------------------------------------------------------- the keys' checks
#
# Each key of a table is read by one Check: a callable (parser, value, dotted key) -> the value
# converted, which raises SceneError through the parser, and which says in `limits` what it
# accepts. The tables of checks (SCHEMA, below) are the parser's accepted keys and the manual's
# scene reference at once (docs/_ext/tsim_docs.py renders them with the dataclass fields' units,
# meanings and defaults).


class Check:
    """What one key accepts: called as check(p, value, key); `limits` states it for the manual."""

    limits = ""

    def __call__(self, p: _Parser, value: Any, key: str) -> Any:
        raise NotImplementedError


@dataclass(frozen=True)
class Number(Check):
    """A finite number, within the bounds given (gt: >, ge: >=, le: <=)."""

    gt: float | None = None
    ge: float | None = None
    le: float | None = None

    def __call__(self, p: _Parser, value: Any, key: str) -> float:
        return p.number(value, key, gt=self.gt, ge=self.ge, le=self.le)

    @property
    def limits(self) -> str:  # type: ignore[override]
        parts = [
            f"> {self.gt:g}" if self.gt is not None else "",
            f">= {self.ge:g}" if self.ge is not None else "",
        ]
        parts.append(f"<= {self.le:g}" if self.le is not None else "")
        bound = " and ".join(q for q in parts if q)
        return f"a number {bound}" if bound else "a finite number"


@dataclass(frozen=True)
class Integer(Check):
    """An integer in lo..hi."""

    lo: int
    hi: int

    def __call__(self, p: _Parser, value: Any, key: str) -> int:
        return p.integer_in(self.lo, self.hi)(value, key)

    @property
    def limits(self) -> str:  # type: ignore[override]
        return f"an integer in {self.lo}..{self.hi}"


@dataclass(frozen=True)
class Boolean(Check):
    limits = "true or false"

    def __call__(self, p: _Parser, value: Any, key: str) -> bool:
        return p.boolean(value, key)


@dataclass(frozen=True)
class Name(Check):
    limits = "letters, digits, '_', '.', '-', not only dots"

    def __call__(self, p: _Parser, value: Any, key: str) -> str:
        return p.name(value, key)


@dataclass(frozen=True)
class Choice(Check):
    """One of the strings given."""

    allowed: tuple[str, ...]

    def __call__(self, p: _Parser, value: Any, key: str) -> str:
        return p.choice(*self.allowed)(value, key)

    @property
    def limits(self) -> str:  # type: ignore[override]
        return "one of " + ", ".join(f'"{a}"' for a in self.allowed)


@dataclass(frozen=True)
class Vector(Check):
    limits = "[x, y, z], 3 finite numbers"

    def __call__(self, p: _Parser, value: Any, key: str) -> Vec3:
        return p.vector(value, key)


@dataclass(frozen=True)
class File(Check):
    """An existing file, relative to the scene file's folder; `what` names it in the error."""

    what: str = "mesh file"

    def __call__(self, p: _Parser, value: Any, key: str) -> Path:
        return p.path(value, key, what=self.what)

    @property
    def limits(self) -> str:  # type: ignore[override]
        return f"a path to an existing {self.what}, relative to the scene file"


@dataclass(frozen=True)
class Custom(Check):
    """A key's own reader, fn(p, value, key), and what it accepts."""

    fn: Callable[[_Parser, Any, str], Any]
    text: str

    def __call__(self, p: _Parser, value: Any, key: str) -> Any:
        return self.fn(p, value, key)

    @property
    def limits(self) -> str:  # type: ignore[override]
        return self.text


# --------------------------------------------------------------------------- sections


def _parse_run(p: _Parser, value: Any) -> RunConfig:
    run = RunConfig(**p.section(value, "run", SCHEMA["run"].keys, SCHEMA["run"].required))
    if run.duration * run.fps < 1:  # else the run ends before its first output frame after t = 0
        p.fail(
            "run.fps",
            run.fps,
            f"expected at least one output frame after t = 0: duration * fps "
            f"= {run.duration:g} s * {run.fps:g}/s = {run.duration * run.fps:.3g} (< 1)",
        )
    return run


def _parse_fluid(p: _Parser, value: Any) -> FluidConfig:
    return FluidConfig(**p.section(value, "fluid", SCHEMA["fluid"].keys, SCHEMA["fluid"].required))


def _distinct_of(value: Any, allowed: tuple[str, ...]) -> bool:
    """Whether value is a list of distinct names from `allowed`."""
    return (
        isinstance(value, list | tuple)
        and all(isinstance(v, str) and v in allowed for v in value)
        and len(set(value)) == len(value)
    )


def _wall_faces(p: _Parser, value: Any, key: str) -> tuple[str, ...]:
    if isinstance(value, bool):
        return WALL_FACES if value else ()
    if not _distinct_of(value, WALL_FACES):
        p.fail(
            key,
            value,
            "expected true, false or a list of distinct wall faces from " + ", ".join(map(repr, WALL_FACES)),
        )
    return tuple(f for f in WALL_FACES if f in value)  # in the solver's order


def _periodic_axes(p: _Parser, value: Any, key: str) -> tuple[str, ...]:
    if not _distinct_of(value, PERIODIC_AXES):
        p.fail(
            key,
            value,
            "expected a list of distinct axes from "
            + ", ".join(map(repr, PERIODIC_AXES))
            + " (z cannot be periodic: gravity is along it)",
        )
    return tuple(a for a in PERIODIC_AXES if a in value)


def _parse_domain(p: _Parser, value: Any) -> DomainConfig:
    fields = p.section(value, "domain", SCHEMA["domain"].keys, SCHEMA["domain"].required)
    periodic = fields.get("periodic", ())
    # a periodic axis's faces are no walls: `walls = true` (the default) is every other face, and
    # a list naming one of them is refused
    seam = tuple(f"{a}{s}" for a in periodic for s in "-+")
    walls_given = value.get("walls", True)
    if walls_given is True:
        fields["walls"] = tuple(f for f in WALL_FACES if f not in seam)
    elif any(f in seam for f in fields.get("walls", ())):
        named = [f for f in fields["walls"] if f in seam]
        p.fail(
            "domain.walls",
            list(walls_given),
            f"expected no face of a periodic axis (domain.periodic = {list(periodic)}): "
            f"{', '.join(map(repr, named))} cannot be a wall, the water goes through it to the other side",
        )
    domain = DomainConfig(**fields)
    p.box_order("domain", domain.min, domain.max)
    return domain


_DEM_ONLY = ("window", "nodata", "cell", "base")  # [terrain] keys of a dem only


def _dem_window(p: _Parser, value: Any, key: str) -> tuple[float, float, float, float]:
    ok = isinstance(value, list | tuple) and len(value) == 4
    ok = ok and all(_is_number(c) and math.isfinite(c) for c in value)
    if not ok or not (value[0] < value[2] and value[1] < value[3]):
        p.fail(
            key,
            value,
            "expected [xmin, ymin, xmax, ymax], 4 finite numbers with xmin < xmax and ymin < ymax "
            "(the raster's coordinates)",
        )
    return (float(value[0]), float(value[1]), float(value[2]), float(value[3]))


def _parse_terrain(p: _Parser, value: Any, model_scale: float | None = None) -> TerrainConfig:
    kw = p.section(value, "terrain", SCHEMA["terrain"].keys, SCHEMA["terrain"].required)
    if "mesh" in kw and "dem" in kw:
        p.fail("terrain.dem", value["dem"], "expected either mesh or dem, not both")
    if "mesh" not in kw and "dem" not in kw:
        hints = f"mesh ({_REQUIRED_HINTS['mesh']}) or dem ({_REQUIRED_HINTS['dem']})"
        p.fail_key("terrain", f"missing required key; expected exactly one of {hints}")
    if "mesh" in kw:
        for k in _DEM_ONLY:
            if k in kw:
                p.fail(f"terrain.{k}", value[k], f"expected no {k} with a mesh (a dem's key)")
        return TerrainConfig(**kw)
    if kw.get("dock"):
        p.fail(
            "terrain.dock",
            value["dock"],
            "expected no docking with dem (a dem keeps its own coordinates, relative to its "
            "window's lower corner); leave dock out",
        )
    kw["dock"] = False
    kw.setdefault("nodata", "refuse")
    if model_scale is not None:
        want = 1.0 / model_scale
        if "scale" not in kw:
            kw["scale"] = want
        elif abs(kw["scale"] - want) > 1e-9 * want:
            p.fail(
                "terrain.scale",
                value["scale"],
                f"expected 1 / run.model_scale = {want:.10g} (run.model_scale = {model_scale:g}: a 1:N "
                "model is scaled by 1/N), or no terrain.scale",
            )
    return TerrainConfig(**kw)


def _parse_water(p: _Parser, value: Any, *, inflow: bool = False) -> tuple[WaterConfig, ...]:
    tables = p.array_of_tables(value, "water")
    if not tables and not inflow:
        p.fail("water", value, "expected at least one [[water]] volume (or an [[inflow]])")
    out = []
    for i, table in enumerate(tables):
        key = f"water[{i}]"
        water = WaterConfig(**p.section(table, key, SCHEMA["water"].keys, SCHEMA["water"].required))
        p.box_order(key, water.min, water.max)
        out.append(water)
    return tuple(out)


def _parse_solid(p: _Parser, table: Any, key: str, *, body: bool) -> SolidConfig:
    schema = SCHEMA["body" if body else "structure"]
    kw = p.section(table, key, schema.keys, schema.required)
    has_box = "min" in kw or "max" in kw
    if has_box and "mesh" in kw:
        p.fail(f"{key}.mesh", table["mesh"], "expected either a box (min and max) or a mesh, not both")
    if not has_box and "mesh" not in kw:
        p.fail_key(key, "missing geometry; expected either min and max (box form) or mesh")
    if has_box:
        for k in ("min", "max"):
            if k not in kw:
                p.fail_key(f"{key}.{k}", "missing required key (box form needs min and max)")
        p.box_order(key, kw["min"], kw["max"])
        for k in ("scale", "offset"):
            if k in kw:
                p.fail(f"{key}.{k}", table[k], "expected no scale/offset on a box (mesh form only)")
    if body:
        if "mass" in kw and "density" in kw:
            p.fail(f"{key}.density", table["density"], "expected exactly one of mass or density")
        if "mass" not in kw and "density" not in kw:
            p.fail_key(key, "missing mass; expected exactly one of mass (kg) or density (kg/m^3)")
    else:
        for k in ("mass", "density"):
            if k in kw:
                p.fail(
                    f"{key}.{k}",
                    table[k],
                    "expected no mass or density on a static structure (use [[body]])",
                )
    return SolidConfig(**kw)


def _parse_solids(p: _Parser, value: Any, kind: str) -> tuple[SolidConfig, ...]:
    tables = p.array_of_tables(value, kind)
    body = kind == "body"
    return tuple(_parse_solid(p, t, f"{kind}[{i}]", body=body) for i, t in enumerate(tables))


def _parse_gauges(p: _Parser, value: Any) -> tuple[GaugeConfig, ...]:
    out = []
    seen: dict[str, str] = {}
    tables = p.array_of_tables(value, "gauge")
    if len(tables) > MAX_GAUGES:
        p.fail_key(
            "gauge",
            f"{len(tables):,} [[gauge]] tables: expected at most {MAX_GAUGES:,} (MAX_GAUGES): each "
            "gauge's sample is a pass over every particle, every step",
        )
    for i, table in enumerate(tables):
        key = f"gauge[{i}]"
        kw = p.section(table, key, SCHEMA["gauge"].keys, SCHEMA["gauge"].required)
        if "radius" in kw and len(kw["at"]) == 2:
            p.fail(f"{key}.radius", kw["radius"], "expected no radius on a level gauge (at = [x, y])")
        if kw["name"] in seen:
            p.fail(
                f"{key}.name",
                kw["name"],
                f"expected a unique gauge name (already used by {seen[kw['name']]})",
            )
        seen[kw["name"]] = key
        out.append(GaugeConfig(**kw))
    return tuple(out)


# the largest H/d a wavemaker's solitary wave may have: Goring's first-order trajectory makes
# a clean wave up to about this (beyond, the wave sheds a tail; it breaks near 0.78)
MAX_SOLITARY_RATIO = 0.6


def _interval(p: _Parser, value: Any, key: str) -> tuple[float, float]:
    ok = isinstance(value, list | tuple) and len(value) == 2
    if not ok or not all(_is_number(c) and math.isfinite(c) for c in value) or not value[1] > value[0]:
        p.fail(key, value, "expected [low, high], two finite numbers with high > low, m")
    return (float(value[0]), float(value[1]))


def _parse_wavemakers(p: _Parser, value: Any) -> tuple[WavemakerConfig, ...]:
    out = []
    for i, table in enumerate(p.array_of_tables(value, "wavemaker")):
        key = f"wavemaker[{i}]"
        kw = p.section(table, key, SCHEMA["wavemaker"].keys, SCHEMA["wavemaker"].required)
        if ("wave" in kw) == ("motion" in kw):
            p.fail_key(key, "expected exactly one of wave (with height and depth) or motion (a CSV of t, x)")
        if "wave" in kw:
            for k in ("height", "depth"):
                if k not in kw:
                    p.fail_key(
                        f"{key}.{k}", f"missing required key; wave = {kw['wave']!r} needs height and depth, m"
                    )
            if kw["height"] > MAX_SOLITARY_RATIO * kw["depth"]:
                p.fail(
                    f"{key}.height",
                    kw["height"],
                    f"expected at most {MAX_SOLITARY_RATIO:g} x depth = "
                    f"{MAX_SOLITARY_RATIO * kw['depth']:g} m (a steeper solitary wave is not made "
                    "cleanly by Goring's trajectory, and breaks near 0.78)",
                )
        else:
            for k in ("height", "depth", "trajectory"):
                if k in kw:
                    p.fail(
                        f"{key}.{k}",
                        table[k],
                        "expected no height, depth or trajectory with motion (the CSV is the motion)",
                    )
        out.append(WavemakerConfig(**kw))
    return tuple(out)


def _parse_inflows(p: _Parser, value: Any) -> tuple[InflowConfig, ...]:
    out = []
    for i, table in enumerate(p.array_of_tables(value, "inflow")):
        key = f"inflow[{i}]"
        kw = p.section(table, key, SCHEMA["inflow"].keys, SCHEMA["inflow"].required)
        constant = "depth" in kw or "velocity" in kw
        if ("series" in kw) == constant:
            p.fail_key(
                key,
                "expected exactly one of series (a CSV of t, h, u) or a constant depth (m) and "
                "velocity (m/s)",
            )
        for k in ("depth", "velocity"):
            if constant and k not in kw:
                p.fail_key(
                    f"{key}.{k}", "missing required key; a constant inflow needs depth (m) and velocity (m/s)"
                )
        across = "y" if kw["face"].startswith("x") else "x"
        other = "x" if across == "y" else "y"
        if other in kw:
            p.fail(
                f"{key}.{other}",
                table[other],
                f"expected no {other} on face {kw['face']!r}: its span along the face is "
                f"{across} = [low, high]",
            )
        out.append(InflowConfig(**kw))
    return tuple(out)


def _gauge_at(p: _Parser, value: Any, key: str) -> tuple[float, ...]:
    ok = isinstance(value, list | tuple) and len(value) in (2, 3)
    if not ok or not all(_is_number(c) and math.isfinite(c) for c in value):
        p.fail(
            key,
            value,
            "expected [x, y] (a level gauge) or [x, y, z] (a point gauge) of finite numbers, m",
        )
    return tuple(float(c) for c in value)


# --------------------------------------------------------------------------- the schema


@dataclass(frozen=True)
class TableSchema:
    """One table of a scene file: its keys' checks (the parser's accepted keys, in the order its
    messages list them), the dataclass whose fields of the same names hold their values (with
    their units, meanings and defaults, see _key), the keys it requires, and whether it is an
    array of tables ([[...]])."""

    cls: type
    keys: Mapping[str, Check]
    required: tuple[str, ...] = ()
    array: bool = False
    doc: str = ""  # what the manual adds to the dataclass's docstring: the rules across keys


_POSITIVE = Number(gt=0.0)
_SPAN = Custom(_interval, "[low, high], two finite numbers with high > low")
_SOLID_KEYS: dict[str, Check] = {
    "name": Name(),
    "min": Vector(),
    "max": Vector(),
    "mesh": File(),
    "scale": _POSITIVE,
    "offset": Vector(),
    "mass": _POSITIVE,
    "density": _POSITIVE,
    "friction": Number(ge=0.0),
}

# every table a scene file may have, in the order the parser's messages list them
SCHEMA: dict[str, TableSchema] = {
    "run": TableSchema(
        RunConfig,
        {
            "name": Name(),
            "duration": _POSITIVE,
            "fps": _POSITIVE,
            "checkpoint_every": Integer(1, 1_000_000),
            "force_rate": _POSITIVE,
            "model_scale": _POSITIVE,
        },
        required=("name", "duration"),
    ),
    "fluid": TableSchema(
        FluidConfig,
        {
            "spacing": _POSITIVE,
            "density": _POSITIVE,
            "eos": Choice(("tait", "ideal")),
            "gamma": Number(ge=1.0),
            "viscosity": Number(ge=0.0),
            "artificial_viscosity": Number(ge=0.0),
            "neighbours": Integer(10, 200),
            "sound_speed": _POSITIVE,
            "courant": Number(gt=0.0, le=1.0),
            "iterations": Integer(1, 50),
            "coupling": Choice(("constraints", "bullet")),
            "kernel": Choice(("wendland", "paper")),
            "density_diffusion": Number(ge=0.0, le=1.0),
            "contact_fraction": Number(ge=0.3, le=1.0),
            "shifting": Choice(("none", "sun2017")),
            "shifting_coefficient": Number(gt=0.0, le=20.0),
            "mesh_terms": Boolean(),
        },
        required=("spacing",),
    ),
    "domain": TableSchema(
        DomainConfig,
        {
            "min": Vector(),
            "max": Vector(),
            "walls": Custom(
                _wall_faces,
                "true, false or a list of distinct faces from " + ", ".join(f'"{f}"' for f in WALL_FACES),
            ),
            "periodic": Custom(
                _periodic_axes,
                "a list of distinct axes from " + ", ".join(f'"{a}"' for a in PERIODIC_AXES) + " (never z)",
            ),
        },
        required=("min", "max"),
        doc="Optional: without it the run is unbounded. Every water volume, box solid, wavemaker and "
        "gauge must lie inside it.",
    ),
    "terrain": TableSchema(
        TerrainConfig,
        {
            "mesh": File(),
            "dem": File("raster file"),
            "scale": _POSITIVE,
            "dock": Boolean(),
            "offset": Vector(),
            "still_water": Number(),
            "window": Custom(
                _dem_window, "[xmin, ymin, xmax, ymax], 4 finite numbers, xmin < xmax and ymin < ymax"
            ),
            "nodata": Choice(("refuse", "fill")),
            "cell": _POSITIVE,
            "base": Number(),
        },
        doc="The dem-only keys (window, nodata, cell, base) are refused with a mesh, dock with a dem; "
        "with [run] model_scale = N a dem's scale is 1/N.",
    ),
    "physics": TableSchema(Scene, {"gravity": Vector()}, doc="Its magnitude at most MAX_GRAVITY m/s^2."),
    "water": TableSchema(
        WaterConfig,
        {"min": Vector(), "max": Vector(), "velocity": Vector()},
        required=("min", "max"),
        array=True,
        doc="At least one, unless an [[inflow]] brings the water; each at least one spacing thick "
        "along every axis.",
    ),
    "structure": TableSchema(
        SolidConfig,
        _SOLID_KEYS,
        required=("name",),
        array=True,
        doc="A box (min and max) or a mesh (mesh, with scale and offset), not both; no mass or "
        "density (a [[body]]'s).",
    ),
    "body": TableSchema(
        SolidConfig,
        _SOLID_KEYS,
        required=("name",),
        array=True,
        doc="A box (min and max) or a mesh (mesh, with scale and offset), not both; exactly one of "
        "mass and density.",
    ),
    "gauge": TableSchema(
        GaugeConfig,
        {
            "name": Name(),
            "at": Custom(_gauge_at, "[x, y] (a level gauge) or [x, y, z] (a point gauge), finite"),
            "rate": _POSITIVE,
            "radius": _POSITIVE,
        },
        required=("name", "at"),
        array=True,
        doc="At most MAX_GAUGES; no radius on a level gauge.",
    ),
    "wavemaker": TableSchema(
        WavemakerConfig,
        {
            "name": Name(),
            "x0": Number(),
            "kind": Choice(("piston",)),
            "wave": Choice(("solitary",)),
            "height": _POSITIVE,
            "depth": _POSITIVE,
            "trajectory": Choice(("grimshaw1971", "guizien2002", "goring1978")),
            "motion": File("CSV file (columns t, x)"),
            "y": _SPAN,
            "z": _SPAN,
            "thickness": _POSITIVE,
        },
        required=("name", "x0"),
        array=True,
        doc="Exactly one of wave (with height and depth, height at most MAX_SOLITARY_RATIO x depth) "
        "and motion; needs a [domain], x not periodic, and the constraints coupling.",
    ),
    "inflow": TableSchema(
        InflowConfig,
        {
            "face": Choice(INFLOW_FACES),
            "series": File("CSV file (columns t, h, u)"),
            "depth": _POSITIVE,
            "velocity": _POSITIVE,
            "bed": Number(),
            "y": _SPAN,
            "x": _SPAN,
        },
        required=("face",),
        array=True,
        doc="Exactly one of series and a constant depth and velocity; on an open face of a [domain]; "
        "y on an x face, x on a y face; no two overlapping on a face; the constraints coupling.",
    ),
}
_TABLES = tuple(SCHEMA)


# --------------------------------------------------------------------------- cross checks


def _available_memory() -> int | None:
    """Available physical memory in bytes (falls back to total); None if unknown."""
    try:
        page = os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None
    for name in ("SC_AVPHYS_PAGES", "SC_PHYS_PAGES"):
        try:
            pages = os.sysconf(name)
        except (ValueError, OSError):
            continue
        if page > 0 and pages > 0:
            return page * pages
    return None


def _round_up_2sig(x: float) -> float:
    """Round x > 0 up to two significant digits."""
    step = 10.0 ** (math.floor(math.log10(x)) - 1)
    return math.ceil(x / step * (1 - 1e-12)) * step


def _check_inside(p: _Parser, key: str, lo: Vec3, hi: Vec3, domain: DomainConfig) -> None:
    bounds = f"domain.min = {list(domain.min)}, domain.max = {list(domain.max)}"
    if any(a < b for a, b in zip(lo, domain.min, strict=True)):
        p.fail(f"{key}.min", lo, f"expected inside the domain ({bounds})")
    if any(a > b for a, b in zip(hi, domain.max, strict=True)):
        p.fail(f"{key}.max", hi, f"expected inside the domain ({bounds})")


def _check_inflows(p: _Parser, scene: Scene) -> None:
    """Each [[inflow]] on an open face of the domain, its bed and span on the face, no two on the
    same stretch of a face; not with Bullet's spheres. The series' own checks (its rows, a depth
    somewhere, the level under the domain's top) are sim.inflow's, when the world is built."""
    spans: dict[str, list[tuple[int, tuple[float, float]]]] = {}
    for i, f in enumerate(scene.inflows):
        key = f"inflow[{i}]"
        if scene.fluid.coupling == "bullet":
            p.fail(
                "fluid.coupling",
                "bullet",
                f"expected 'constraints' with an inflow ({key}): Bullet's spheres would have to be "
                "created as the water enters",
            )
        if scene.domain is None:
            p.fail_key(
                key, "expected a [domain] in a scene with an inflow (the water enters through its face)"
            )
        d = scene.domain
        if f.face in d.walls:
            walls = [w for w in d.walls if w != f.face]
            p.fail(
                f"{key}.face",
                f.face,
                f"expected an open face, but domain.walls closes it; leave it out of domain.walls "
                f"(e.g. walls = {walls})",
            )
        if f.bed is not None and not d.min[2] <= f.bed < d.max[2]:
            p.fail(
                f"{key}.bed",
                f.bed,
                f"expected the bed's z inside the domain ({d.min[2]:g} <= bed < {d.max[2]:g})",
            )
        bed = d.min[2] if f.bed is None else f.bed
        if f.depth is not None and bed + f.depth > d.max[2]:
            p.fail(
                f"{key}.depth",
                f.depth,
                f"expected the water's level bed + depth = {bed + f.depth:g} m under the domain's top "
                f"({d.max[2]:g} m)",
            )
        ax = FACE[f.face].in_plane[0]  # the horizontal axis along the face
        lo, hi = d.min[ax], d.max[ax]
        span = f.span if f.span is not None else (lo, hi)
        if f.span is not None and (span[0] < lo or span[1] > hi):
            name = "xy"[ax]
            p.fail(
                f"{key}.{name}",
                list(span),
                f"expected a span on the face {f.face!r}, inside the domain ({lo:g} <= {name} <= {hi:g})",
            )
        for j, other in spans.get(f.face, []):
            if span[0] < other[1] and other[0] < span[1]:
                p.fail_key(key, f"expected its span on face {f.face!r} not to overlap inflow[{j}]'s")
        spans.setdefault(f.face, []).append((i, span))


def _check_scene(p: _Parser, scene: Scene) -> None:
    solids = [("structure", i, s) for i, s in enumerate(scene.structures)]
    solids += [("body", i, s) for i, s in enumerate(scene.bodies)]
    solids += [("wavemaker", i, s) for i, s in enumerate(scene.wavemakers)]
    seen: dict[str, str] = {}
    for kind, i, solid in solids:
        key = f"{kind}[{i}].name"
        if solid.name in _RESERVED_NAMES:
            reserved = ", ".join(map(repr, _RESERVED_NAMES))
            p.fail(key, solid.name, f"expected a name other than the reserved {reserved}")
        if solid.name in seen:
            p.fail(key, solid.name, f"expected a unique name (already used by {seen[solid.name]})")
        seen[solid.name] = f"{kind}[{i}]"

    if scene.domain is not None:
        for i, w in enumerate(scene.water):
            _check_inside(p, f"water[{i}]", w.min, w.max, scene.domain)
        for kind, i, solid in solids:
            if getattr(solid, "min", None) is not None and solid.max is not None:
                _check_inside(p, f"{kind}[{i}]", solid.min, solid.max, scene.domain)
        for i, wm in enumerate(scene.wavemakers):
            lo, hi = scene.domain.min, scene.domain.max
            if not lo[0] < wm.x0 < hi[0]:
                p.fail(
                    f"wavemaker[{i}].x0", wm.x0, f"expected inside the domain ({lo[0]:g} < x0 < {hi[0]:g})"
                )
            for k, ax in (("y", 1), ("z", 2)):
                r = getattr(wm, k)
                if r is not None and (r[0] < lo[ax] or r[1] > hi[ax]):
                    p.fail(
                        f"wavemaker[{i}].{k}",
                        list(r),
                        f"expected inside the domain ({lo[ax]:g} .. {hi[ax]:g})",
                    )
        t = scene.terrain
        if t is not None and t.still_water is not None:
            lo, hi = scene.domain.min[2], scene.domain.max[2]
            if not lo <= t.still_water <= hi:
                p.fail(
                    "terrain.still_water",
                    t.still_water,
                    f"expected a level (z, m) inside the domain ({lo:g} <= still_water <= {hi:g})",
                )
    if scene.domain is not None and scene.domain.periodic and scene.fluid.coupling == "bullet":
        p.fail(
            "fluid.coupling",
            "bullet",
            f"expected 'constraints' with a periodic domain (domain.periodic = "
            f"{list(scene.domain.periodic)}): Bullet's spheres cannot wrap around to the other side",
        )
    for i in range(len(scene.wavemakers)):
        if scene.domain is None:
            p.fail_key(
                f"wavemaker[{i}]",
                "expected a [domain] in a scene with a wavemaker (a flume: the paddle moves within it)",
            )
        if "x" in scene.domain.periodic:
            p.fail(
                "domain.periodic",
                list(scene.domain.periodic),
                f"expected x not periodic with a wavemaker (wavemaker[{i}] pushes along x: the water "
                "it pushed would come back behind it); y may be",
            )
        if scene.fluid.coupling == "bullet":
            p.fail(
                "fluid.coupling",
                "bullet",
                f"expected 'constraints' with a wavemaker (wavemaker[{i}]): Bullet's spheres are not pushed "
                "by a kinematic paddle",
            )

    if scene.domain is not None:
        lo, hi = scene.domain.min, scene.domain.max
        for i, g in enumerate(scene.gauges):
            n = len(g.at)
            if any(not lo[a] <= g.at[a] <= hi[a] for a in range(n)):
                box = f"domain.min = {list(lo[:n])}, domain.max = {list(hi[:n])}"
                p.fail(f"gauge[{i}].at", list(g.at), f"expected a point inside the domain ({box})")

    _check_inflows(p, scene)

    s = scene.fluid.spacing
    for i, w in enumerate(scene.water):
        extent = [h - lo for lo, h in zip(w.min, w.max, strict=True)]
        if min(extent) < s:
            p.fail(
                f"water[{i}].max",
                w.max,
                f"expected an extent >= fluid.spacing = {s:g} along every axis "
                f"(extent {[round(e, 12) for e in extent]} from water[{i}].min = {list(w.min)}); "
                "a thinner volume holds no particle",
            )

    volume, count = _water_particles(scene)
    if count > _MAX_PARTICLES:
        fit = _round_up_2sig((volume * math.sqrt(2.0) / _MAX_PARTICLES) ** (1 / 3))
        p.fail(
            "fluid.spacing",
            s,
            f"expected at most {_MAX_PARTICLES} particles, but {volume:.3g} m^3 of water gives "
            f"about {count:.3g} particles; use a spacing >= {fit:.2g} m",
        )


def _water_particles(scene: Scene) -> tuple[float, float]:
    """(the scene's water volume, m^3, and about how many particles fill it on the HCP lattice)."""
    s = scene.fluid.spacing
    volume = sum(math.prod(h - lo for lo, h in zip(w.min, w.max, strict=True)) for w in scene.water)
    cell = s**3 / math.sqrt(2.0)  # volume per particle of an HCP lattice, m^3
    return volume, volume / cell if cell > 0 else math.inf


# --------------------------------------------------------------------------- public API


def check_fits_in_memory(scene: Scene) -> None:
    """SceneError (naming fluid.spacing and the spacing that would fit) if the scene's water holds
    more particles than this machine's available memory takes. Not part of parsing: a scene is
    valid or not whatever machine reads it (a sweep's scenes are checked where they are written,
    and run where the workers are); the solver asks this before it allocates anything."""
    label = str(scene.source) if scene.source is not None else "<scene>"
    s = scene.fluid.spacing
    volume, count = _water_particles(scene)
    available = _available_memory()
    needed = count * _BYTES_PER_PARTICLE
    if available is not None and needed > available:
        fit = _round_up_2sig((volume * math.sqrt(2.0) * _BYTES_PER_PARTICLE / available) ** (1 / 3))
        raise SceneError(
            f"{label}: fluid.spacing = {s!r}: expected a spacing whose particles fit in memory: "
            f"{volume:.3g} m^3 of water gives about {count:.3g} particles needing "
            f"~{needed / 2**30:.3g} GiB, but only {available / 2**30:.3g} GiB is available; use a "
            f"spacing >= {fit:.2g} m"
        )


def parse_scene(
    data: Mapping[str, Any],
    *,
    source: Path | None = None,
    base_dir: Path | None = None,
) -> Scene:
    """Validate a scene dict (as read from TOML) into a Scene.

    Relative mesh paths resolve against base_dir, else the source file's folder, else the
    current directory. Raises SceneError on any problem.
    """
    label = str(source) if source is not None else "<scene>"
    if base_dir is None:
        base_dir = Path(source).parent if source is not None else Path.cwd()
    p = _Parser(label, Path(base_dir).expanduser().resolve())
    if not isinstance(data, Mapping):
        p.fail("<top level>", data, "expected a table of tables")
    p.check_keys(data, "", _TABLES)
    for k in ("run", "fluid"):
        if k not in data:
            p.fail_key(k, f"missing required table [{k}]")
    if "water" not in data and "inflow" not in data:
        p.fail_key(
            "water", "missing required array of tables; expected at least one [[water]] (or an [[inflow]])"
        )

    kwargs: dict[str, Any] = {
        "run": _parse_run(p, data["run"]),
        "fluid": _parse_fluid(p, data["fluid"]),
        "water": _parse_water(p, data.get("water", []), inflow="inflow" in data),
    }
    if "domain" in data:
        kwargs["domain"] = _parse_domain(p, data["domain"])
    if "terrain" in data:
        kwargs["terrain"] = _parse_terrain(p, data["terrain"], kwargs["run"].model_scale)
    if "structure" in data:
        kwargs["structures"] = _parse_solids(p, data["structure"], "structure")
    if "body" in data:
        kwargs["bodies"] = _parse_solids(p, data["body"], "body")
    if "gauge" in data:
        kwargs["gauges"] = _parse_gauges(p, data["gauge"])
    if "wavemaker" in data:
        kwargs["wavemakers"] = _parse_wavemakers(p, data["wavemaker"])
    if "inflow" in data:
        kwargs["inflows"] = _parse_inflows(p, data["inflow"])
    if "physics" in data:
        physics = p.section(data["physics"], "physics", SCHEMA["physics"].keys)
        if "gravity" in physics:
            g = math.hypot(*physics["gravity"])
            if not g <= MAX_GRAVITY:
                p.fail(
                    "physics.gravity",
                    list(physics["gravity"]),
                    f"expected a magnitude of at most "
                    f"{MAX_GRAVITY:g} m/s^2 (this one's is {g:.3g}): beyond it the time step "
                    "vanishes and Bullet's solver overflows",
                )
            kwargs["gravity"] = physics["gravity"]
    if source is not None:
        kwargs["source"] = Path(source).expanduser().resolve()
    scene = Scene(**kwargs)
    _check_scene(p, scene)
    return scene


def load_scene(path: str | Path) -> Scene:
    """Read and validate a TOML scene file."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        msg = f"{path}: scene file not found ({path.expanduser().resolve()})"
        raise SceneError(msg) from None
    except tomllib.TOMLDecodeError as exc:
        msg = f"{path}: TOML syntax error: {exc}"
        raise SceneError(msg) from None
    except (OSError, UnicodeDecodeError) as exc:
        msg = f"{path}: cannot read scene file: {exc}"
        raise SceneError(msg) from None
    return parse_scene(data, source=path)


def _plain(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def _fields_dict(obj: Any, skip: tuple[str, ...] = ()) -> dict[str, Any]:
    """A dataclass as a dict of plain values, None fields and skipped names omitted."""
    out = {}
    for field in dataclasses.fields(obj):
        value = getattr(obj, field.name)
        if value is not None and field.name not in skip:
            out[field.name] = _plain(value)
    return out


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """The fully resolved scene as plain TOML/JSON-able types (source not included).

    parse_scene(scene_to_dict(s)) == dataclasses.replace(s, source=None).
    """
    out: dict[str, Any] = {
        "run": _fields_dict(scene.run),
        "fluid": _fields_dict(scene.fluid),
    }
    if scene.domain is not None:
        out["domain"] = _fields_dict(scene.domain)
    if scene.terrain is not None:
        out["terrain"] = _fields_dict(scene.terrain)
    out["physics"] = {"gravity": _plain(scene.gravity)}
    out["water"] = [_fields_dict(w) for w in scene.water]
    for key, solids in (("structure", scene.structures), ("body", scene.bodies)):
        if solids:
            out[key] = [_fields_dict(s, () if not s.is_box else ("scale", "offset")) for s in solids]
    if scene.gauges:
        out["gauge"] = [_fields_dict(g) for g in scene.gauges]
    if scene.wavemakers:
        out["wavemaker"] = [_fields_dict(w) for w in scene.wavemakers]
    if scene.inflows:
        out["inflow"] = [_fields_dict(f) for f in scene.inflows]
    return out


def with_overrides(scene: Scene, *, duration: float | None = None) -> Scene:
    """A copy of scene with the given values replaced (None: keep), re-validated."""
    if duration is None:
        return scene
    changed = dataclasses.replace(scene, run=dataclasses.replace(scene.run, duration=duration))
    result = parse_scene(scene_to_dict(changed), source=scene.source)
    return dataclasses.replace(result, source=scene.source)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value) if math.isfinite(value) else str(value)  # inf, -inf, nan as TOML has them
    if isinstance(value, str | Path):
        return json.dumps(str(value))  # a TOML basic string: JSON's escapes are TOML's
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} ({type(value).__name__}) as a TOML value")


def to_toml(tables: Mapping[str, Any]) -> str:
    """Scene tables (scene_to_dict's, or a scene file's) as TOML text: a [table] for a dict, an
    [[array of tables]] for a list of dicts; None values are left out (TOML has no null)."""
    lines = []
    for key, value in tables.items():
        rows = [value] if isinstance(value, Mapping) else value
        if not isinstance(rows, list) or not all(isinstance(r, Mapping) for r in rows):
            raise TypeError(f"[{key}] must be a table or a list of tables, got {value!r}")
        for row in rows:
            lines.append(f"[{key}]" if isinstance(value, Mapping) else f"[[{key}]]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in row.items() if v is not None]
    return "\n".join(lines) + "\n"
