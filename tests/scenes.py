"""Small scenes the tests share, as the tables of a scene file: for parse_scene, as TOML text, as a file.

A scene here is a dict of TOML tables, what tomllib reads from a scene file. `scene_tables` builds
the usual one (a run, the fluid, a box domain, blocks of water, then any other tables),
`edited` changes dotted keys of a copy, `toml_text` writes the tables as TOML and `write_scene`
puts them in a folder for the command line. The scenes several test files run are named below.
"""

import copy
from collections.abc import Mapping, Sequence
from pathlib import Path

from tsim.sim.scene import to_toml

Box = tuple[Sequence[float], Sequence[float]]  # (min corner, max corner), m


def box_table(name: str, lo: Sequence[float], hi: Sequence[float], **keys) -> dict:
    """A [[structure]] or [[body]] table of a box from lo to hi (m), with its other keys."""
    return {"name": name, "min": list(lo), "max": list(hi), **keys}


def scene_tables(
    name: str,
    *,
    duration: float,
    spacing: float,
    domain: Box | Mapping,
    water: Sequence[Box | Mapping],
    fps: float = 50,
    fluid: Mapping | None = None,
    **tables,
) -> dict:
    """[run] (name, duration in s, fps), [fluid] (spacing in m, and the keys of `fluid`), [domain]
    (a box (min, max), or its table), [[water]] (boxes, or their tables), then `tables` as given
    (structure=[box_table(...)], body=[...], physics={...}, terrain={...})."""

    def table(b: Box | Mapping) -> dict:
        return dict(b) if isinstance(b, Mapping) else {"min": list(b[0]), "max": list(b[1])}

    return {
        "run": {"name": name, "duration": duration, "fps": fps},
        "fluid": {"spacing": spacing, **(fluid or {})},
        "domain": table(domain),
        "water": [table(w) for w in water],
        **tables,
    }


def edited(tables: Mapping, changes: Mapping[str, object]) -> dict:
    """A copy of the tables with each dotted key set ("run.fps", "water.0.max"; "structure" for
    a whole table)."""
    out = copy.deepcopy(dict(tables))
    for dotted, value in changes.items():
        *path, last = dotted.split(".")
        node = out
        for part in path:
            node = node[int(part)] if isinstance(node, list) else node.setdefault(part, {})
        node[int(last) if isinstance(node, list) else last] = value
    return out


def toml_text(tables: Mapping) -> str:
    """The tables as TOML (tsim.sim.scene.to_toml)."""
    return to_toml(tables)


def write_scene(folder: Path, scene: Mapping | str, name: str = "scene.toml") -> Path:
    """folder/name holding the scene: its tables written as TOML, or the text as it is."""
    path = Path(folder) / name
    path.write_text(scene if isinstance(scene, str) else toml_text(scene))
    return path


# ------------------------------------------------------------------ scenes several files run
def crate_run(name: str, *, duration: float = 0.5, wall_x=(0.6, 0.65), velocity=None) -> dict:
    """A dam break of ~1k particles (0.025 m) in a 0.8 x 0.2 x 0.4 m tank against a low wall
    (0.1 m high, across x = wall_x, m) and a floating crate of density 500 kg/m^3;
    the water thrown at `velocity` (m/s) when given. tests/test_record.py, tests/test_analyze.py."""
    water = {"min": [0, 0, 0], "max": [0.25, 0.2, 0.25]}
    if velocity is not None:
        water["velocity"] = list(velocity)
    return scene_tables(
        name,
        duration=duration,
        spacing=0.025,
        domain=((0, 0, 0), (0.8, 0.2, 0.4)),
        water=[water],
        structure=[box_table("wall", (wall_x[0], 0.0, 0.0), (wall_x[1], 0.2, 0.1))],
        body=[box_table("crate", (0.3, 0.06, 0.0), (0.38, 0.14, 0.06), density=500.0)],
    )


def block_run(name: str, *, duration: float) -> dict:
    """~420 particles (0.02 m) in a 0.4 x 0.12 x 0.3 m tank running at a block: a mesh attachment
    and contacts within a few frames. tests/test_faults.py, tests/test_hostile.py."""
    return scene_tables(
        name,
        duration=duration,
        spacing=0.02,
        domain=((0, 0, 0), (0.4, 0.12, 0.3)),
        water=[((0, 0, 0), (0.12, 0.12, 0.16))],
        structure=[box_table("block", (0.25, 0.03, 0.0), (0.3, 0.09, 0.08))],
    )
