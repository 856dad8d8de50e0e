"""Froude similarity (analyze/froude.py): the factors, their consistency, the round trip, and
summary.json's `prototype` for a scene declared a 1:N model ([run] model_scale)."""

import math
from pathlib import Path

import pytest
from scenes import block_run, edited

from tsim.analyze.froude import EXPONENTS, factor, to_model, to_prototype
from tsim.analyze.pipeline import analyze
from tsim.record.recorder import record
from tsim.sim.scene import SceneError, parse_scene


def test_a_1_to_50_model_scales_as_froude_says() -> None:
    # the textbook figures for 1:50: times and speeds x 7.07, forces x 125 000, impulses x 884 000
    assert factor("time", 50) == pytest.approx(math.sqrt(50), rel=1e-12)
    assert factor("speed", 50) == pytest.approx(7.0710678, rel=1e-7)
    assert factor("force", 50) == 125_000
    assert factor("impulse", 50) == pytest.approx(883_883.476, rel=1e-9)
    assert factor("pressure", 50) == 50 and factor("length", 50) == 50


def test_the_factors_are_dimensionally_consistent() -> None:
    # each derived quantity's factor is its definition's: force = pressure x area, impulse = force
    # x time, speed = length / time, momentum flux = depth x speed^2, moment = force x length,
    # mass = volume (one density), acceleration = speed / time (gravity is the same: 1)
    n = 37.0
    f = {q: factor(q, n) for q in EXPONENTS}
    assert f["force"] == pytest.approx(f["pressure"] * f["area"], rel=1e-12)
    assert f["impulse"] == pytest.approx(f["force"] * f["time"], rel=1e-12)
    assert f["speed"] == pytest.approx(f["length"] / f["time"], rel=1e-12)
    assert f["momentum_flux"] == pytest.approx(f["length"] * f["speed"] ** 2, rel=1e-12)
    assert f["moment"] == pytest.approx(f["force"] * f["length"], rel=1e-12)
    assert f["mass"] == pytest.approx(f["volume"], rel=1e-12) and f["acceleration"] == 1.0


@pytest.mark.parametrize("quantity", sorted(EXPONENTS))
def test_scaling_round_trips(quantity) -> None:
    # a 1:50 model's figure to the prototype and back is itself (round-off)
    for value in (3.25e-4, 1.0, 417.9):
        assert to_model(to_prototype(value, quantity, 50), quantity, 50) == pytest.approx(value, rel=1e-14)


def test_bad_quantities_and_scales_are_named() -> None:
    with pytest.raises(ValueError, match="unknown quantity 'energy'"):
        factor("energy", 50)
    with pytest.raises(ValueError, match="model scale -2"):
        factor("force", -2)
    with pytest.raises(SceneError, match=r"run\.model_scale"):
        parse_scene(edited(block_run("m", duration=0.1), {"run.model_scale": 0}))


def test_analyze_adds_the_prototypes_figures(tmp_path: Path) -> None:
    # the block dam break declared a 1:50 model: summary.json's prototype holds its figures
    # scaled by Froude's factors, exactly (one multiplication each)
    tables = edited(block_run("model", duration=0.3), {"run.model_scale": 50})
    out = tmp_path / "m.mcap"
    assert record(parse_scene(tables), out=out, rerun="off", threads=1, progress=False).status == "complete"
    summary = analyze(out, out_dir=tmp_path / "a", render=False).summary
    proto = summary["prototype"]
    assert proto["scale"] == 50
    assert proto["duration"] == summary["duration"] * math.sqrt(50)
    block, pblock = summary["surfaces"]["block"], proto["surfaces"]["block"]
    assert block["force_history"]["peak_force"] > 0
    assert pblock["force_history"]["peak_force"] == block["force_history"]["peak_force"] * 50**3
    assert pblock["impulse_magnitude"] == block["impulse_magnitude"] * 50**3.5
    assert pblock["first_contact_time"] == block["first_contact_time"] * math.sqrt(50)
    assert proto["hazard"]["area"]["domain"] == summary["hazard"]["area"]["domain"] * 50**2
    hs, ps = summary["hazard"]["structures"]["block"], proto["hazard"]["structures"]["block"]
    assert ps["max_depth"] == hs["max_depth"] * 50 and ps["drag_force"] == hs["drag_force"] * 50**3
