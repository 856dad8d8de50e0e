"""Every table and key a scene file may have (SCHEMA), each with the Check that reads it: the
validating readers (_Parser) raise SceneError naming the file, the dotted key, the value and what
was expected. The parser (parse.py) reads a file's tables by it, and the manual's scene reference
is generated from it, with the units, meanings and defaults of schema.py's fields."""

from __future__ import annotations

import difflib
import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from tsim.sim.faces import WALL_FACES
from tsim.sim.scene.schema import (
    _NAME_RE,
    INFLOW_FACES,
    PERIODIC_AXES,
    DomainConfig,
    FluidConfig,
    GaugeConfig,
    InflowConfig,
    RunConfig,
    Scene,
    SceneError,
    SolidConfig,
    TerrainConfig,
    WaterConfig,
    WavemakerConfig,
)

if TYPE_CHECKING:
    from tsim.sim.scene.schema import Vec3


_REQUIRED_HINTS = {
    "name": "a name of letters, digits, '_', '.', '-'",
    "duration": "the simulated time to run, s (> 0)",
    "spacing": "the particle spacing, m (> 0)",
    "min": "the lower corner [x, y, z], m",
    "max": "the upper corner [x, y, z], m",
    "mesh": "a mesh file path (relative to the scene file)",
    "dem": "an elevation raster path, GeoTIFF or ESRI ASCII grid (relative to the scene file)",
}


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


def _interval(p: _Parser, value: Any, key: str) -> tuple[float, float]:
    ok = isinstance(value, list | tuple) and len(value) == 2
    if not ok or not all(_is_number(c) and math.isfinite(c) for c in value) or not value[1] > value[0]:
        p.fail(key, value, "expected [low, high], two finite numbers with high > low, m")
    return (float(value[0]), float(value[1]))


def _gauge_at(p: _Parser, value: Any, key: str) -> tuple[float, ...]:
    ok = isinstance(value, list | tuple) and len(value) in (2, 3)
    if not ok or not all(_is_number(c) and math.isfinite(c) for c in value):
        p.fail(
            key,
            value,
            "expected [x, y] (a level gauge) or [x, y, z] (a point gauge) of finite numbers, m",
        )
    return tuple(float(c) for c in value)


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
            "neighbour_skin": Number(ge=0.0, le=1.0),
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
