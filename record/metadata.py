"""A recording's metadata, typed: what the run was (its resolved scene, its derived parameters, its
surfaces, its domain, grid and timing, its instruments, where its scene came from), parsed once at
each edge of the recording and shared by the writer, the reader and everything that reads a run
(analyze, query, compare, the Rerun log, resume, sweeps).

* Recording: `RunMetadata.of(sim.metadata(), source=..., resumes=...)` from the solver's plain
  description (trusted: tsim's own), and `to_records()` the metadata records the writer stores
  (topics.META_*: every value JSON-encoded, floats exact).
* Reading: `RunMetadata.from_records(records)` from a file's metadata records (untrusted): every
  field checked for its type and range, a ValueError naming the field otherwise (the reader's
  RecordingError, "bad tsim metadata: ...").

The scene stays the plain tables of sim.scene's scene_to_dict (its own schema: the scene file's);
a gauge, wavemaker or inflow keeps its description as the solver wrote it, beside the name and kind
every reader needs.
"""

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from tsim.record import topics as T
from tsim.record.container import printable
from tsim.sim.faces import WALL_FACES
from tsim.sim.scene import PERIODIC_AXES
from tsim.sim.state import GaugeKind, SurfaceKind

MAX_SURFACES = 1 << 16  # surface ids index arrays: a forged id of 10^12 must not allocate them


@dataclass(frozen=True)
class RecordedSurface:
    """A named surface of the recorded run, as the metadata's surface table gives it (the solver's
    sim.world.Surface, read back without importing the solver)."""

    id: int
    name: str
    kind: SurfaceKind


@dataclass(frozen=True)
class Domain:
    """The box the run is in (m), which of its faces are walls, which axes are periodic."""

    min: tuple[float, float, float]
    max: tuple[float, float, float]
    walls: bool  # whether the domain has a walls surface (any face closed)
    wall_faces: tuple[str, ...]  # the closed faces, sim.faces names
    periodic: tuple[str, ...]  # "x", "y"


@dataclass(frozen=True)
class Grid:
    """The LP grid: its origin (m), its cell (the SPH support radius h, m) and its cells per axis."""

    origin: tuple[float, float, float]
    cell: float
    dims: tuple[int, int, int]


@dataclass(frozen=True)
class Timing:
    """The time step (s), the steps per output frame, the frame interval (s), the frames asked for."""

    dt: float
    steps_per_frame: int
    frame_interval: float
    frames: int


@dataclass(frozen=True)
class Instrument:
    """A gauge or a wavemaker: its name, its kind and its whole description as the solver wrote it
    (a gauge's position, rate and sensor; a paddle's box and motion)."""

    name: str
    kind: str
    description: Mapping[str, Any]


@dataclass(frozen=True)
class ForceHistory:
    """The force history's rate (samples per second; None: every step) and each surface's moment
    reference point (m, or "centre of mass" for a body)."""

    rate: float | None
    reference: Mapping[str, Any]


@dataclass(frozen=True)
class RunMetadata:
    """Everything a recording stores about its run (see the module docstring)."""

    scene: Mapping[str, Any]  # sim.scene.scene_to_dict's tables
    scene_file: str | None
    derived: Mapping[str, float | int]  # sim's parameters: h, r, rho0, mass, c0, v_max, ...
    surfaces: tuple[RecordedSurface, ...]
    domain: Domain
    grid: Grid
    time: Timing
    particles: int  # at t = 0
    gauges: tuple[Instrument, ...]
    wavemakers: tuple[Instrument, ...]
    inflows: tuple[Mapping[str, Any], ...]  # each inflow's description (face, span, bed, series)
    forces: ForceHistory
    source: Mapping[str, str] | None = None  # the recorder's: the scene file's digest and its inputs'
    resumes: tuple[Mapping[str, Any], ...] = field(default=())  # the resumed runs it continues, oldest first

    @property
    def run_name(self) -> str:
        """The run's name (untrusted in a file: see analyze.pipeline.safe_name)."""
        return self.scene["run"]["name"]

    @property
    def model_scale(self) -> float | None:
        """The scene's run.model_scale (1:N), or None."""
        n = self.scene["run"].get("model_scale")
        return float(n) if _is_number(n) and n > 0 else None

    # ------------------------------------------------------------------ the solver's side
    @classmethod
    def of(
        cls, md: Mapping[str, Any], *, source: Mapping[str, str] | None = None, resumes=()
    ) -> "RunMetadata":
        """From Simulation.metadata() (and the recorder's source and resumes). The values are kept
        as the solver gave them, so that to_records() writes what the solver described."""
        dom, grid, t, forces = md["domain"], md["grid"], md["time"], md["forces"]
        return cls(
            scene=md["scene"],
            scene_file=md["scene_file"],
            derived=md["derived"],
            surfaces=tuple(
                RecordedSurface(s["id"], s["name"], SurfaceKind[s["kind"].upper()]) for s in md["surfaces"]
            ),
            domain=Domain(
                tuple(dom["min"]),
                tuple(dom["max"]),
                dom["walls"],
                tuple(dom["wall_faces"]),
                tuple(dom["periodic"]),
            ),
            grid=Grid(tuple(grid["origin"]), grid["cell"], tuple(grid["dims"])),
            time=Timing(t["dt"], t["steps_per_frame"], t["frame_interval"], t["frames"]),
            particles=md["particles"],
            gauges=tuple(Instrument(g["name"], g["kind"], g) for g in md["gauges"]),
            wavemakers=tuple(Instrument(w["name"], w["kind"], w) for w in md["wavemakers"]),
            inflows=tuple(md["inflows"]),
            forces=ForceHistory(forces["rate"], forces["reference"]),
            source=source,
            resumes=tuple(resumes or ()),
        )

    def to_records(self) -> list[tuple[str, dict[str, str]]]:
        """The metadata records the writer stores, in order: (name, map of JSON strings)."""
        dom, grid, t = self.domain, self.grid, self.time
        run = {
            "scene_file": self.scene_file,
            "domain": {
                "min": list(dom.min),
                "max": list(dom.max),
                "walls": dom.walls,
                "wall_faces": list(dom.wall_faces),
                "periodic": list(dom.periodic),
            },
            "grid": {"origin": list(grid.origin), "cell": grid.cell, "dims": list(grid.dims)},
            "time": {
                "dt": t.dt,
                "steps_per_frame": t.steps_per_frame,
                "frame_interval": t.frame_interval,
                "frames": t.frames,
            },
            "particles": self.particles,
            "gauges": [dict(g.description) for g in self.gauges],
            "wavemakers": [dict(w.description) for w in self.wavemakers],
            "inflows": [dict(f) for f in self.inflows],
            "forces": {"rate": self.forces.rate, "reference": dict(self.forces.reference)},
        }
        out = [
            (T.META_SCENE, _json_map(self.scene)),
            (T.META_DERIVED, _json_map(self.derived)),
            (
                T.META_SURFACES,
                {str(s.id): json.dumps({"name": s.name, "kind": s.kind.name.lower()}) for s in self.surfaces},
            ),
            (T.META_RUN, _json_map(run)),
        ]
        if self.source is not None:
            out.append((T.META_SOURCE, {k: str(v) for k, v in self.source.items()}))
        if self.resumes:
            out.append((T.META_RESUMES, {"resumes": json.dumps([dict(r) for r in self.resumes])}))
        return out

    # ------------------------------------------------------------------ a file's side
    @classmethod
    def from_records(cls, records: Mapping[str, Mapping[str, str]]) -> "RunMetadata":
        """From a recording's metadata records (name -> map of JSON strings), every field checked:
        ValueError naming the first that is missing or not what tsim writes."""
        for name in (T.META_SCENE, T.META_DERIVED, T.META_SURFACES, T.META_RUN):
            if name not in records:
                raise ValueError(f"no '{name}' metadata record")
        scene = {k: _loads(v, f"scene.{k}") for k, v in records[T.META_SCENE].items()}
        run_table = scene.get("run")
        if not isinstance(run_table, dict) or not isinstance(run_table.get("name"), str):
            raise ValueError(f"scene.run.name: {printable(run_table)[:80]} is not a table with a name")
        derived = {k: _loads(v, f"derived.{k}") for k, v in records[T.META_DERIVED].items()}
        for k, v in derived.items():
            if not _is_number(v) or not math.isfinite(v):
                raise ValueError(f"derived.{k}: {printable(v)[:80]} is not a finite number")
        run = {k: _loads(v, f"run.{k}") for k, v in records[T.META_RUN].items()}
        dom = _table(run, "domain")
        grid = _table(run, "grid")
        t = _table(run, "time")
        forces = run.get("forces")
        if not isinstance(forces, dict):
            raise ValueError(f"metadata 'forces': {printable(forces)[:80]}: expected {{rate, reference}}")
        rate = forces.get("rate")
        if rate is not None and not (_is_number(rate) and math.isfinite(rate) and rate > 0):
            raise ValueError(f"metadata 'forces': rate {printable(rate)!r}: expected a number > 0 or null")
        scene_file = run.get("scene_file")
        if scene_file is not None and not isinstance(scene_file, str):
            raise ValueError(
                f"run.scene_file = {printable(json.dumps(scene_file))[:80]}: expected the path of the "
                "scene file (a string), or null for a run recorded from tables"
            )
        source = records.get(T.META_SOURCE)
        resumes = _loads(records.get(T.META_RESUMES, {}).get("resumes", "[]"), "resumes")
        if not isinstance(resumes, list) or not all(isinstance(x, dict) for x in resumes):
            raise ValueError(f"resumes: {printable(resumes)[:80]} is not a list of records")
        return cls(
            scene=scene,
            scene_file=scene_file,
            derived=derived,
            surfaces=_surfaces(records[T.META_SURFACES]),
            domain=Domain(
                _vector(dom, "domain.min"),
                _vector(dom, "domain.max"),
                _boolean(dom.get("walls", False), "domain.walls"),
                _names(dom.get("wall_faces", list(WALL_FACES)), WALL_FACES, "domain.wall_faces"),
                _names(dom.get("periodic", []), PERIODIC_AXES, "domain.periodic"),
            ),
            grid=Grid(
                _vector(grid, "grid.origin"),
                _positive(grid.get("cell"), "grid.cell"),
                _counts(grid.get("dims"), "grid.dims"),
            ),
            time=Timing(
                _positive(t.get("dt"), "time.dt"),
                _count(t.get("steps_per_frame"), "time.steps_per_frame"),
                _positive(t.get("frame_interval"), "time.frame_interval"),
                _count(t.get("frames"), "time.frames"),
            ),
            particles=_count(run.get("particles"), "run.particles", least=0),
            gauges=_instruments(run.get("gauges"), "gauges", kinds=tuple(GaugeKind)),
            wavemakers=_instruments(run.get("wavemakers"), "wavemakers"),
            inflows=_inflows(run.get("inflows")),
            forces=ForceHistory(None if rate is None else float(rate), forces.get("reference") or {}),
            source=None if source is None else {k: str(v) for k, v in source.items()},
            resumes=tuple(resumes),
        )


# ---------------------------------------------------------------------------- checks
def _json_map(values: Mapping[str, Any]) -> dict[str, str]:
    """A dict as an mcap metadata map: every value JSON-encoded (exact for floats)."""
    return {str(k): json.dumps(v) for k, v in values.items()}


def _loads(text: str, key: str) -> Any:
    try:
        return json.loads(text)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{key}: not JSON ({e})") from None


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _table(run: Mapping[str, Any], key: str) -> dict:
    v = run.get(key)
    if not isinstance(v, dict):
        raise ValueError(f"run.{key}: {printable(v)[:80]} is not a table")
    return v


def _vector(table: Mapping[str, Any], key: str) -> tuple[float, float, float]:
    v = table.get(key.rsplit(".", 1)[-1])
    if not (isinstance(v, list) and len(v) == 3 and all(_is_number(c) and math.isfinite(c) for c in v)):
        raise ValueError(f"{key}: {printable(v)[:80]}: expected 3 finite numbers")
    return (float(v[0]), float(v[1]), float(v[2]))


def _positive(v: object, key: str) -> float:
    if not (_is_number(v) and 0 < v < math.inf):
        raise ValueError(f"{key}: {printable(v)[:80]} is not a positive number")
    return float(v)


def _count(v: object, key: str, least: int = 1) -> int:
    if not (isinstance(v, int) and not isinstance(v, bool) and v >= least):
        raise ValueError(f"{key}: {printable(v)[:80]}: expected an integer >= {least}")
    return v


def _counts(v: object, key: str) -> tuple[int, int, int]:
    if not (isinstance(v, list) and len(v) == 3):
        raise ValueError(f"{key}: {printable(v)[:80]}: expected 3 integers >= 1")
    return tuple(_count(c, key) for c in v)


def _boolean(v: object, key: str) -> bool:
    if not isinstance(v, bool):
        raise ValueError(f"{key}: {printable(v)[:80]} is not true or false")
    return v


def _names(v: object, allowed: tuple[str, ...], key: str) -> tuple[str, ...]:
    if not (isinstance(v, list) and all(isinstance(x, str) and x in allowed for x in v)):
        raise ValueError(f"{key}: {printable(v)[:80]}: expected a list of {', '.join(allowed)}")
    return tuple(v)


def _surfaces(table: Mapping[str, str]) -> tuple[RecordedSurface, ...]:
    out = []
    kinds = ", ".join(k.name.lower() for k in SurfaceKind)
    for key, text in sorted(table.items(), key=lambda kv: _surface_id(kv[0])):
        sid = _surface_id(key)
        s = _loads(text, f"surface {sid}")
        if not isinstance(s, dict):
            raise ValueError(f"surface {sid}: {printable(s)[:80]} is not a table")
        name, kind = s.get("name"), s.get("kind")
        if not isinstance(name, str) or not isinstance(kind, str):
            raise ValueError(f"surface {sid}: name and kind must be strings")
        try:
            k = SurfaceKind[kind.upper()]
        except KeyError:
            raise ValueError(
                f"surface {sid} ({name!r}): unknown kind {kind!r} (expected one of {kinds})"
            ) from None
        out.append(RecordedSurface(sid, name, k))
    return tuple(out)


def _surface_id(key: str) -> int:
    try:
        sid = int(key)
    except ValueError:
        raise ValueError(f"surface id {printable(key)!r} is not an integer") from None
    if not 0 <= sid < MAX_SURFACES:
        raise ValueError(f"surface id {sid}: expected 0 .. {MAX_SURFACES - 1}")
    return sid


def _instruments(v: object, key: str, *, kinds: tuple[str, ...] | None = None) -> tuple[Instrument, ...]:
    """The gauges' or wavemakers' list: each a table with a name and a kind (one of `kinds`)."""
    v = [] if v is None else v
    ok = isinstance(v, list) and all(
        isinstance(x, dict)
        and isinstance(x.get("name"), str)
        and isinstance(x.get("kind"), str)
        and (kinds is None or x["kind"] in kinds)
        for x in v
    )
    if not ok:
        raise ValueError(f"metadata '{key}': expected a list of {{name, kind, ...}}")
    return tuple(Instrument(x["name"], x["kind"], x) for x in v)


def _inflows(v: object) -> tuple[dict, ...]:
    v = [] if v is None else v
    if not (isinstance(v, list) and all(isinstance(x, dict) for x in v)):
        raise ValueError("metadata 'inflows': expected a list of {face, span, ...}")
    return tuple(v)
