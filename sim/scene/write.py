"""A scene back to plain tables (the recording's metadata keeps it so) and to TOML text, and a
scene with a key overridden (tsim record --duration), validated again."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tsim.sim.scene.parse import parse_scene

if TYPE_CHECKING:
    from tsim.sim.scene.schema import Scene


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
