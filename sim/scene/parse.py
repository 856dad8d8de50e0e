"""A scene file (TOML, SI units, z up) read into the dataclasses of schema.py and fully validated:
each table by its keys' checks (keys.py), then the checks across tables (inside the domain, the inflows'
faces, names, the particle count)."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tsim.sim.faces import FACE, WALL_FACES
from tsim.sim.scene.keys import _REQUIRED_HINTS, _TABLES, SCHEMA, _Parser
from tsim.sim.scene.schema import (
    _DEM_ONLY,
    _MAX_PARTICLES,
    _RESERVED_NAMES,
    MAX_GAUGES,
    MAX_GRAVITY,
    MAX_SOLITARY_RATIO,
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
    water_particles,
)

if TYPE_CHECKING:
    from tsim.sim.scene.schema import Vec3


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

    volume, count = water_particles(scene)
    if count > _MAX_PARTICLES:
        fit = _round_up_2sig((volume * math.sqrt(2.0) / _MAX_PARTICLES) ** (1 / 3))
        p.fail(
            "fluid.spacing",
            s,
            f"expected at most {_MAX_PARTICLES} particles, but {volume:.3g} m^3 of water gives "
            f"about {count:.3g} particles; use a spacing >= {fit:.2g} m",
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
