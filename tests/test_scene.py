"""Tests for sim.scene: loading, defaults, path resolution, round trip and validation errors."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest
from scenes import write_scene

from tsim.sim.faces import WALL_FACES
from tsim.sim.scene import (
    DomainConfig,
    FluidConfig,
    RunConfig,
    SceneError,
    SolidConfig,
    WaterConfig,
    load_scene,
    parse_scene,
    scene_to_dict,
    with_overrides,
)
from tsim.sim.scene import memory as scene_memory

MINIMAL = """
[run]
name = "dambreak"
duration = 1.0

[fluid]
spacing = 0.02

[[water]]
min = [0, 0, 0]
max = [0.6, 1, 0.6]
"""

FULL = """
[run]
name = "dambreak"
duration = 1.0
fps = 50

[fluid]
spacing = 0.02
density = 1000.0
eos = "tait"
viscosity = 1.0e-6
neighbours = 50

[domain]
min = [0, 0, 0]
max = [3.22, 1, 1]

[physics]
gravity = [0, 0, -9.81]

[[water]]
min = [0, 0, 0]
max = [1.2, 1, 0.6]
velocity = [3.0, 0, 0]

[[structure]]
name = "seawall"
min = [2.0, 0.0, 0.0]
max = [2.1, 1.0, 0.3]

[[structure]]
name = "wall-mesh"
mesh = "wall.stl"
scale = 0.5
offset = [1, 0, 0]

[[body]]
name = "container"
min = [1.5, 0.4, 0.0]
max = [1.7, 0.6, 0.2]
mass = 500.0

[[body]]
name = "crate"
mesh = "meshes/crate.obj"
density = 300.0
friction = 0.8
"""


@pytest.fixture
def full_scene_path(tmp_path: Path) -> Path:
    (tmp_path / "wall.stl").write_text("dummy")
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "crate.obj").write_text("dummy")
    (tmp_path / "coast.obj").write_text("dummy")
    text = FULL + '\n[terrain]\nmesh = "coast.obj"\nscale = 2.0\ndock = false\n'
    return write_scene(tmp_path, text)


def test_minimal_scene_defaults(tmp_path: Path) -> None:
    path = write_scene(tmp_path, MINIMAL)
    s = load_scene(path)
    assert s.run == RunConfig(name="dambreak", duration=1.0, fps=50.0)
    assert s.fluid == FluidConfig(spacing=0.02)
    assert s.fluid.eos == "tait" and s.fluid.gamma == 7.0 and s.fluid.neighbours == 50
    assert s.fluid.sound_speed is None and s.fluid.coupling == "constraints"
    assert s.water == (WaterConfig(min=(0.0, 0.0, 0.0), max=(0.6, 1.0, 0.6)),)
    assert s.water[0].velocity == (0.0, 0.0, 0.0)
    assert s.domain is None and s.terrain is None
    assert s.structures == () and s.bodies == ()
    assert s.gravity == (0.0, 0.0, -9.81)
    assert s.source == path.resolve()
    assert all(isinstance(c, float) for c in s.water[0].max)


def test_full_scene_and_mesh_paths(full_scene_path: Path) -> None:
    s = load_scene(full_scene_path)
    folder = full_scene_path.parent.resolve()
    assert s.domain == DomainConfig(min=(0.0, 0.0, 0.0), max=(3.22, 1.0, 1.0), walls=WALL_FACES)
    assert s.terrain is not None
    assert s.terrain.mesh == folder / "coast.obj" and s.terrain.mesh.is_absolute()
    assert s.terrain.scale == 2.0 and s.terrain.dock is False
    assert s.water[0].velocity == (3.0, 0.0, 0.0)
    seawall, wall = s.structures
    assert seawall.is_box and seawall.mass is None and seawall.friction == 0.5
    assert not wall.is_box and wall.mesh == folder / "wall.stl"
    assert wall.scale == 0.5 and wall.offset == (1.0, 0.0, 0.0)
    container, crate = s.bodies
    assert container == SolidConfig(name="container", min=(1.5, 0.4, 0.0), max=(1.7, 0.6, 0.2), mass=500.0)
    assert crate.mesh == folder / "meshes" / "crate.obj"
    assert crate.density == 300.0 and crate.mass is None and crate.friction == 0.8


def test_load_from_other_cwd(full_scene_path: Path, tmp_path: Path, monkeypatch) -> None:
    other = tmp_path / "elsewhere"
    other.mkdir()
    monkeypatch.chdir(other)
    s = load_scene(full_scene_path)
    assert s.structures[1].mesh == full_scene_path.parent.resolve() / "wall.stl"


def test_base_dir_override(tmp_path: Path) -> None:
    (tmp_path / "coast.obj").write_text("dummy")
    data = {
        "run": {"name": "a", "duration": 1.0},
        "fluid": {"spacing": 0.1},
        "water": [{"min": [0, 0, 0], "max": [1, 1, 1]}],
        "terrain": {"mesh": "coast.obj"},
    }
    s = parse_scene(data, base_dir=tmp_path)
    assert s.terrain is not None and s.terrain.mesh == (tmp_path / "coast.obj").resolve()
    assert s.source is None


def test_round_trip(full_scene_path: Path) -> None:
    s = load_scene(full_scene_path)
    d = scene_to_dict(s)
    json.dumps(d)  # plain types only
    assert parse_scene(d) == dataclasses.replace(s, source=None)
    assert parse_scene(json.loads(json.dumps(d))) == dataclasses.replace(s, source=None)
    assert "sound_speed" not in d["fluid"]
    assert d["fluid"]["gamma"] == 7.0  # defaults are written out
    assert "mass" not in d["structure"][0] and "scale" not in d["structure"][0]


def test_walls_as_a_list_of_faces(tmp_path: Path) -> None:
    # a list names the walled faces (kept in the solver's order); true / false: all / none
    text = MINIMAL + DOMAIN.replace("max = [1, 1, 1]", 'max = [1, 1, 1]\nwalls = ["floor", "y+", "x-"]')
    s = load_scene(write_scene(tmp_path, text))
    assert s.domain.walls == ("x-", "y+", "floor")
    assert parse_scene(scene_to_dict(s)) == dataclasses.replace(s, source=None)
    text = MINIMAL + DOMAIN.replace("max = [1, 1, 1]", "max = [1, 1, 1]\nwalls = false")
    none = load_scene(write_scene(tmp_path, text))
    assert none.domain.walls == ()
    assert load_scene(write_scene(tmp_path, MINIMAL + DOMAIN)).domain.walls == WALL_FACES


def test_round_trip_minimal(tmp_path: Path) -> None:
    s = load_scene(write_scene(tmp_path, MINIMAL))
    assert parse_scene(scene_to_dict(s)) == dataclasses.replace(s, source=None)


def test_with_overrides(tmp_path: Path) -> None:
    s = load_scene(write_scene(tmp_path, MINIMAL))
    assert with_overrides(s) is s
    t = with_overrides(s, duration=0.25)
    assert t.run.duration == 0.25 and t.source == s.source
    assert dataclasses.replace(t, run=s.run) == s
    with pytest.raises(SceneError, match=r"run\.duration = -1.0: expected a number > 0"):
        with_overrides(s, duration=-1.0)


def test_frozen(tmp_path: Path) -> None:
    s = load_scene(write_scene(tmp_path, MINIMAL))
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.run.duration = 2.0  # type: ignore[misc]


def test_error_message_format(tmp_path: Path) -> None:
    path = write_scene(tmp_path, MINIMAL.replace("spacing = 0.02", "spacing = -0.01"))
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(info.value) == f"{path}: fluid.spacing = -0.01: expected a number > 0"
    assert isinstance(info.value, ValueError)


def test_no_source_label() -> None:
    with pytest.raises(SceneError, match=r"^<scene>: run: missing required table"):
        parse_scene({})


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="not found"):
        load_scene(tmp_path / "nope.toml")


def test_memory_check(tmp_path: Path, monkeypatch, capsys) -> None:
    # a scene is valid whatever machine reads it; the run is refused where it would not fit
    from tsim.cli import EXIT_BAD_INPUT, main
    from tsim.sim.solver import Simulation

    monkeypatch.setattr(scene_memory, "_available_memory", lambda: 10**6)
    path = write_scene(tmp_path, MINIMAL)
    scene = load_scene(path)
    want = rf"^{re.escape(str(path.resolve()))}: fluid\.spacing = 0\.02: .*memory.*spacing >= "
    with pytest.raises(SceneError, match=want):
        Simulation(scene)
    out = tmp_path / "run.mcap"
    assert main(["record", str(path), "-o", str(out), "--rerun", "off", "-q"]) == EXIT_BAD_INPUT
    assert "fit in memory" in capsys.readouterr().err and not out.exists()


def _sub(old: str, new: str, base: str = MINIMAL) -> str:
    assert old in base, old
    return base.replace(old, new)


DOMAIN = "\n[domain]\nmin = [0, 0, 0]\nmax = [1, 1, 1]\n"
BOX = '\n[[structure]]\nname = "s"\nmin = [0.7, 0, 0]\nmax = [0.8, 0.1, 0.1]\n'

BAD = {
    "unknown key": (_sub("spacing", "spacng"), ["fluid.spacng", "did you mean 'spacing'?"]),
    "unknown key allowed list": (
        _sub("duration = 1.0", "duration = 1.0\nfsp = 50"),
        ["run.fsp", "allowed keys: name, duration, fps", "did you mean 'fps'?"],
    ),
    "unknown table": (MINIMAL + "\n[fluids]\nx = 1\n", ["fluids", "unknown table", "'fluid'"]),
    "missing key": (_sub('name = "dambreak"', ""), ["run.name", "missing required key"]),
    "missing water": (MINIMAL.split("[[water]]")[0], ["water", "at least one"]),
    "water not array": (_sub("[[water]]", "[water]"), ["water", "array of tables"]),
    "string spacing": (_sub("spacing = 0.02", 'spacing = "0.02"'), ["fluid.spacing", "number"]),
    "bool duration": (_sub("duration = 1.0", "duration = true"), ["run.duration", "number"]),
    "2-vector": (_sub("max = [0.6, 1, 0.6]", "max = [0.6, 1]"), ["water[0].max", "3"]),
    "spacing zero": (_sub("spacing = 0.02", "spacing = 0.0"), ["fluid.spacing", "> 0"]),
    "spacing nan": (_sub("spacing = 0.02", "spacing = nan"), ["fluid.spacing", "> 0"]),
    "bad eos": (_sub("spacing = 0.02", 'spacing = 0.02\neos = "van"'), ["fluid.eos", "'tait'"]),
    "bad coupling": (
        _sub("spacing = 0.02", 'spacing = 0.02\ncoupling = "x"'),
        ["fluid.coupling", "'bullet'"],
    ),
    "float neighbours": (
        _sub("spacing = 0.02", "spacing = 0.02\nneighbours = 50.0"),
        ["fluid.neighbours", "integer in 10..200"],
    ),
    "courant > 1": (
        _sub("spacing = 0.02", "spacing = 0.02\ncourant = 1.5"),
        ["fluid.courant", "<= 1"],
    ),
    "neighbour_skin > 1": (
        _sub("spacing = 0.02", "spacing = 0.02\nneighbour_skin = 1.5"),
        ["fluid.neighbour_skin", "<= 1"],
    ),
    "neighbour_skin negative": (
        _sub("spacing = 0.02", "spacing = 0.02\nneighbour_skin = -0.1"),
        ["fluid.neighbour_skin", ">= 0"],
    ),
    "mesh_terms not bool": (
        _sub("spacing = 0.02", 'spacing = 0.02\nmesh_terms = "yes"'),
        ["fluid.mesh_terms", "boolean"],
    ),
    "bad run name": (_sub('"dambreak"', '"dam break"'), ["run.name", "letters"]),
    "walls not bool": (
        MINIMAL + DOMAIN.replace("max = [1, 1, 1]", "max = [1, 1, 1]\nwalls = 1"),
        ["domain.walls", "true, false or a list of distinct wall faces", "'floor'"],
    ),
    "walls unknown face": (
        MINIMAL + DOMAIN.replace("max = [1, 1, 1]", 'max = [1, 1, 1]\nwalls = ["x-", "top"]'),
        ["domain.walls", "['x-', 'top']", "'x+'"],
    ),
    "walls face twice": (
        MINIMAL + DOMAIN.replace("max = [1, 1, 1]", 'max = [1, 1, 1]\nwalls = ["floor", "floor"]'),
        ["domain.walls", "distinct"],
    ),
    "water outside domain": (
        _sub("max = [0.6, 1, 0.6]", "max = [0.6, 1, 1.5]") + DOMAIN,
        ["water[0].max", "inside the domain", "domain.max = [1.0, 1.0, 1.0]"],
    ),
    "max <= min": (
        _sub("max = [0.6, 1, 0.6]", "max = [0.6, 0, 0.6]"),
        ["water[0].max", "water[0].min = [0.0, 0.0, 0.0]"],
    ),
    "missing mesh file": (
        MINIMAL + '\n[[structure]]\nname = "w"\nmesh = "missing.stl"\n',
        ["structure[0].mesh", "missing.stl", "does not exist"],
    ),
    "box and mesh": (
        MINIMAL + BOX + 'mesh = "wall.stl"\n',
        ["structure[0].mesh", "not both"],
    ),
    "neither box nor mesh": (
        MINIMAL + '\n[[body]]\nname = "b"\nmass = 1.0\n',
        ["body[0]", "min and max", "mesh"],
    ),
    "duplicate name": (
        MINIMAL + BOX + BOX.replace("structure", "body") + "mass = 1.0\n",
        ["body[0].name", "unique", "structure[0]"],
    ),
    "reserved name": (MINIMAL + BOX.replace('"s"', '"walls"'), ["structure[0].name", "reserved"]),
    "mass on structure": (MINIMAL + BOX + "mass = 5.0\n", ["structure[0].mass", "static"]),
    "body without mass": (
        MINIMAL + BOX.replace("structure", "body"),
        ["body[0]", "mass", "density"],
    ),
    "body mass and density": (
        MINIMAL + BOX.replace("structure", "body") + "mass = 1.0\ndensity = 2.0\n",
        ["body[0].density", "exactly one"],
    ),
    "scale on box": (MINIMAL + BOX + "scale = 2.0\n", ["structure[0].scale", "mesh form only"]),
    "box outside domain": (
        MINIMAL + DOMAIN + BOX.replace("max = [0.8, 0.1, 0.1]", "max = [1.8, 0.1, 0.1]"),
        ["structure[0].max", "inside the domain"],
    ),
    "tiny water": (
        _sub("max = [0.6, 1, 0.6]", "max = [0.6, 1, 0.01]"),
        ["water[0].max", "fluid.spacing = 0.02", "no particle"],
    ),
    "toml syntax": (_sub("duration = 1.0", "duration = = 1.0"), ["TOML syntax error", "line"]),
    "tiny spacing": (_sub("spacing = 0.02", "spacing = 1e-5"), ["fluid.spacing", "particles"]),
    "gravity 2-vector": (MINIMAL + "\n[physics]\ngravity = [0, -9.81]\n", ["physics.gravity"]),
    "physics unknown key": (MINIMAL + "\n[physics]\ng = [0, 0, -9.81]\n", ["physics.g"]),
}


@pytest.mark.parametrize("text,fragments", list(BAD.values()), ids=list(BAD))
def test_bad_input(tmp_path: Path, text: str, fragments: list[str]) -> None:
    (tmp_path / "wall.stl").write_text("dummy")
    path = write_scene(tmp_path, text)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: "), msg
    for fragment in fragments:
        assert fragment in msg, msg
