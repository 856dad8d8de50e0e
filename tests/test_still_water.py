"""The still-water level runup is measured above: declared ([terrain] still_water), inferred (the one
top of the [[water]] at rest) or guessed (and said so), in the scene file, summary.json and the
printout of `tsim analyze`.

Two short recordings (a 1:3 beach of tests/test_hazard.py's shape, ~300 particles at 0.02 m, one
numba thread, 0.12 s): one with the level declared, one of a dam behind a sea, whose level can only
be guessed.
"""

import json
import math
from pathlib import Path

import numba
import numpy as np
import pytest
import trimesh
from scenes import scene_tables, write_scene

from tsim.analyze.hazard import still_water_level
from tsim.cli import EXIT_BAD_INPUT, main
from tsim.sim.scene import SceneError, parse_scene, scene_to_dict, to_toml


@pytest.fixture(scope="module", autouse=True)
def _restore_numba_threads():
    n = numba.get_num_threads()
    yield
    numba.set_num_threads(n)


def _beach(folder: Path) -> Path:
    """An open heightfield: flat at z = 0 for x < 0.6 m, then a 1:3 plane beach to x = 1.5 m."""
    xs, ys = np.linspace(0.0, 1.5, 31), np.array([0.0, 0.1])
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    z = np.maximum(gx - 0.6, 0.0) / 3
    v = np.column_stack([gx.ravel(), gy.ravel(), z.ravel()])
    faces = []
    for i in range(len(xs) - 1):
        a, b, c, d = 2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3
        faces += [[a, c, b], [b, c, d]]
    path = folder / "beach.stl"
    trimesh.Trimesh(v, np.array(faces), process=False).export(path)
    return path


def _tables(folder: Path, water: list, still_water: float | None = None) -> dict:
    terrain = {"mesh": str(_beach(folder)), "dock": False}
    if still_water is not None:
        terrain["still_water"] = still_water
    return scene_tables(
        "swl",
        duration=0.12,
        fps=25,
        spacing=0.02,
        domain=((0, 0, 0), (1.5, 0.1, 0.5)),
        water=water,
        terrain=terrain,
    )


def _md(water: list, **terrain) -> dict:
    """A scene's tables (a recording's metadata.scene) with these [[water]] volumes and [terrain]."""
    return {"water": water, **({"terrain": terrain} if terrain else {})}


SEA = {"min": [0, 0, 0], "max": [1, 1, 0.12], "velocity": [0.0, 0.0, 0.0]}
DAM = {"min": [0, 0, 0], "max": [0.3, 1, 0.3], "velocity": [0.0, 0.0, 0.0]}
WAVE = {"min": [0, 0, 0], "max": [0.5, 1, 0.3], "velocity": [1.5, 0.0, 0.0]}


# ------------------------------------------------------------------ the rule, on recorded scenes' tables
def test_a_declared_level_is_used_and_called_declared() -> None:
    # declared, it wins over any volume: even one below it, even the moving block's
    level, source, basis = still_water_level(_md([SEA, WAVE], still_water=0.1))
    assert (level, source, basis) == (0.1, "terrain.still_water", "declared")


def test_the_one_top_of_the_water_at_rest_is_inferred() -> None:
    # a sea in two pieces at one level; the moving block (a wave) does not count
    other = {**SEA, "min": [1, 0, 0], "max": [2, 1, 0.12]}
    level, source, basis = still_water_level(_md([SEA, WAVE, other]))
    assert (level, basis) == (0.12, "inferred")
    assert "water[0], water[2]" in source and "water[1]" not in source
    # a volume without a velocity (a scene file's, not scene_to_dict's) is at rest
    level, _, basis = still_water_level(_md([{"min": [0, 0, 0], "max": [1, 1, 0.2]}]))
    assert (level, basis) == (0.2, "inferred")


def test_a_dam_behind_a_sea_is_a_guess_the_seas_level() -> None:
    # two volumes at rest with different tops: the sea's (the lowest) taken, and called a guess
    level, source, basis = still_water_level(_md([DAM, SEA]))
    assert (level, basis) == (0.12, "guessed")
    assert "the lowest top" in source and "water[1]" in source and "declare [terrain] still_water" in source


def test_no_water_at_rest_is_a_guess_the_waves_top() -> None:
    # the coastline block: its top is the wave's crest, not the sea's level
    level, source, basis = still_water_level(_md([WAVE]))
    assert (level, basis) == (0.3, "guessed")
    assert "no [[water]] volume is at rest" in source


def test_no_water_no_level() -> None:
    assert still_water_level({}) == (None, "none", "none")
    # a recording's scene is not trusted: a non-number declared level is not used
    assert still_water_level(_md([SEA], still_water="high"))[2] == "inferred"


# ------------------------------------------------------------------ the scene file's key
@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("high", "expected a finite number"),
        (True, "expected a finite number"),
        (math.nan, "expected a finite number"),
        (math.inf, "expected a finite number"),
        (-0.01, r"inside the domain \(0 <= still_water <= 0.5\)"),
        (0.51, r"inside the domain \(0 <= still_water <= 0.5\)"),
    ],
)
def test_a_bad_still_water_is_refused_naming_the_key(tmp_path: Path, value, expected) -> None:
    tables = _tables(tmp_path, [SEA | {"max": [0.5, 0.1, 0.08]}], still_water=value)
    with pytest.raises(SceneError, match=r"terrain\.still_water") as e:
        parse_scene(tables)
    assert e.match(expected), str(e.value)


def test_a_bad_still_water_on_the_command_line_exits_2(tmp_path: Path, capsys) -> None:
    path = write_scene(tmp_path, _tables(tmp_path, [SEA | {"max": [0.5, 0.1, 0.08]}], still_water=2.0))
    assert (
        main(["record", str(path), "--rerun", "off", "-q", "-o", str(tmp_path / "x.mcap")]) == EXIT_BAD_INPUT
    )
    err = capsys.readouterr().err
    assert "terrain.still_water" in err and "inside the domain" in err and "Traceback" not in err


def test_the_declared_level_survives_the_round_trip(tmp_path: Path) -> None:
    import tomllib

    scene = parse_scene(_tables(tmp_path, [SEA | {"max": [0.5, 0.1, 0.08]}], still_water=0.07))
    again = parse_scene(tomllib.loads(to_toml(scene_to_dict(scene))))
    assert again.terrain.still_water == 0.07 and again == scene


@pytest.mark.parametrize(
    "sample",
    [
        "coast",
        "coast_seawall",
        "coast_wavemaker",
        "coast_seawall_wavemaker",
        "solitary_beach",
        "solitary_steep_beach",
    ],
)
def test_every_sample_with_a_sea_declares_its_level(sample: str) -> None:
    # the coastline's sea is z = 0.12 m (the wavemaker samples' still water, 4 cm below the
    # promenade), not the 0.3 m tsunami block's top; the beaches' 0.1 m
    from tsim.sim.scene import load_scene

    root = Path(__file__).resolve().parents[1] / "samples"
    scene = load_scene(root / f"{sample}.toml")
    want = 0.1 if sample.startswith("solitary") else 0.12
    assert scene.terrain.still_water == want
    for w in scene.water:  # and it is the level of the water at rest where there is some
        if w.velocity == (0.0, 0.0, 0.0):
            assert w.max[2] == want


# ------------------------------------------------------------------ what tsim analyze says
def _analyze(tmp_path: Path, tables: dict, capsys) -> tuple[dict, str]:
    path = write_scene(tmp_path, tables)
    mcap = tmp_path / "run.mcap"
    rc = main(["record", str(path), "--rerun", "off", "-q", "-o", str(mcap), "--threads", "1"])
    assert rc == 0
    capsys.readouterr()
    assert main(["analyze", str(mcap), "-o", str(tmp_path / "out"), "--no-render"]) == 0
    out = capsys.readouterr().out
    return json.loads((tmp_path / "out" / "summary.json").read_text())["hazard"]["runup"], out


def test_analyze_reports_a_declared_level_as_declared(tmp_path: Path, capsys) -> None:
    # water at rest 0.08 m deep against the beach, its level declared 0.05 m: the runup is the
    # edge's elevation above 0.05 m, not above the water's top
    tables = _tables(tmp_path, [{"min": [0, 0, 0], "max": [0.6, 0.1, 0.08]}], still_water=0.05)
    runup, out = _analyze(tmp_path, tables, capsys)
    assert runup["still_water"] == 0.05 and runup["still_water_basis"] == "declared"
    assert runup["max_runup"] == pytest.approx(runup["elevation"] - 0.05, abs=1e-12)
    assert "above still water (0.05 m, declared: terrain.still_water)" in out


def test_analyze_says_a_dam_behind_a_sea_is_a_guess(tmp_path: Path, capsys) -> None:
    # a 0.2 m dam behind a 0.06 m sea, both at rest, no level declared
    water = [
        {"min": [0, 0, 0], "max": [0.2, 0.1, 0.2]},
        {"min": [0.2, 0, 0], "max": [0.6, 0.1, 0.06]},
    ]
    runup, out = _analyze(tmp_path, _tables(tmp_path, water), capsys)
    assert runup["still_water"] == 0.06 and runup["still_water_basis"] == "guessed"
    assert "water[1]" in runup["still_water_source"]
    assert "(0.06 m, guessed: the lowest top" in out and "declare [terrain] still_water" in out


def test_analyze_infers_a_sea_at_rest(tmp_path: Path, capsys) -> None:
    # water at rest 0.08 m deep, from the offshore wall onto the beach: it lies level, its top is
    # the level
    runup, out = _analyze(tmp_path, _tables(tmp_path, [{"min": [0, 0, 0], "max": [1.5, 0.1, 0.08]}]), capsys)
    assert runup["still_water"] == 0.08 and runup["still_water_basis"] == "inferred", runup
    assert "(0.08 m, inferred: the top of the [[water]] at rest (water[0]))" in out


def test_analyze_says_a_dam_on_a_dry_floor_is_a_guess(tmp_path: Path, capsys) -> None:
    # one column at rest, 0.2 m high, on the flat floor in front of the beach: its top is the one
    # top at rest, but the dry floor beside it lies 0.2 m below that, which water at rest at
    # 0.2 m would cover: a guess, and said so
    runup, out = _analyze(tmp_path, _tables(tmp_path, [{"min": [0, 0, 0], "max": [0.3, 0.1, 0.2]}]), capsys)
    assert runup["still_water"] == 0.2 and runup["still_water_basis"] == "guessed", runup
    assert "the dry ground beside it at the start lies as low as z = 0 m" in runup["still_water_source"]
    assert "(0.2 m, guessed: the top of the [[water]] at rest (water[0]), but the dry ground" in out
