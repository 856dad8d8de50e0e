"""The command line: a run to completion, and bad input as a clear error with exit code 2."""

from pathlib import Path

import numpy as np
import pytest
import trimesh
from scenes import box_table, edited, scene_tables, write_scene

from tsim.cli import EXIT_BAD_INPUT, main

GOOD = scene_tables(
    "tiny",
    duration=0.02,
    fps=100,
    spacing=0.04,
    domain=((0, 0, 0), (0.4, 0.2, 0.4)),
    water=[((0, 0, 0), (0.2, 0.2, 0.2))],
)


def test_simulate_runs_and_reports_impulses(tmp_path: Path, capsys) -> None:
    assert main(["simulate", str(write_scene(tmp_path, GOOD)), "-q"]) == 0
    out = capsys.readouterr().out
    assert "tiny: 3 frames" in out
    assert "walls" in out


def _open_mesh(path: Path) -> None:
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    trimesh.Trimesh(box.vertices, box.faces[:-2]).export(path)  # two faces missing: open


@pytest.mark.parametrize(
    ("changes", "fragments"),
    [
        ({"run.fsp": 3}, ["run.fsp", "unknown"]),
        ({"fluid.spacing": "fine"}, ["fluid.spacing", "number"]),
        ({"fluid.spacing": 0}, ["fluid.spacing", "> 0"]),
        ({"water.0.max": [0.2, 0.2, 0.6]}, ["water[0]", "domain"]),
        ({"structure": [{"name": "wall", "mesh": "nothere.stl"}]}, ["structure[0].mesh", "nothere.stl"]),
        ({"structure": [{"name": "wall", "mesh": "open.stl"}]}, ["structure[0].mesh", "watertight"]),
        ({"structure": [{"name": "wall", "mesh": "empty.obj"}]}, ["structure[0].mesh"]),
        ({"structure": [box_table("block", (0, 0, 0), (0.3, 0.2, 0.3))]}, ["water[0]", "inside a solid"]),
        ({"fluid.spacing": 1e-6}, ["fluid.spacing"]),
        ({"fluid.spacing": 0.007, "fluid.coupling": "bullet"}, ["fluid.coupling", "particles"]),
    ],
    ids=[
        "unknown-key",
        "wrong-type",
        "spacing-zero",
        "water-outside-domain",
        "missing-mesh",
        "non-watertight-mesh",
        "empty-mesh",
        "water-inside-solid",
        "too-many-particles",
        "bullet-coupling-too-big",
    ],
)
def test_bad_input_exits_2_naming_the_key(tmp_path: Path, capsys, changes, fragments) -> None:
    _open_mesh(tmp_path / "open.stl")
    (tmp_path / "empty.obj").write_text("# no geometry\n")
    path = write_scene(tmp_path, edited(GOOD, changes))
    assert main(["simulate", str(path), "-q"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert str(path) in err or "nothere.stl" in err
    for fragment in fragments:
        assert fragment in err, err


def test_bad_option_values(tmp_path: Path, capsys) -> None:
    path = write_scene(tmp_path, GOOD)
    assert main(["simulate", str(path), "--duration", "-1"]) == EXIT_BAD_INPUT
    assert "--duration" in capsys.readouterr().err
    assert main(["simulate", str(path), "--frames", "0"]) == EXIT_BAD_INPUT


def test_water_partly_inside_a_solid_is_cut_away(tmp_path: Path) -> None:
    # a structure standing in the water: no particle may start inside it or within r of it
    from tsim.sim.scene import load_scene
    from tsim.sim.solver import Simulation

    pier = {"structure": [box_table("pier", (0.05, 0.05, 0.0), (0.15, 0.15, 0.3))]}
    with Simulation(load_scene(write_scene(tmp_path, edited(GOOD, pier)))) as sim:
        x, r = sim.state.x, sim.params.r
        lo, hi = np.array([0.05, 0.05, 0.0]), np.array([0.15, 0.15, 0.3])
        dist = np.linalg.norm(np.maximum(np.maximum(lo - x, x - hi), 0.0), axis=1)
        assert dist.min() >= r * (1 - 1e-9)
        assert sim.state.n > 0


def test_spawn_without_a_display_is_a_clear_error(tmp_path: Path, capsys, monkeypatch) -> None:
    # a native viewer cannot open a window here: say so and exit 2 instead of waiting for it
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = write_scene(tmp_path, GOOD)
    assert main(["record", str(path), "--rerun", "spawn", "-o", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert "no display" in err and "--rerun serve" in err
    assert not (tmp_path / "x.mcap").exists()
