"""Wavemakers: Goring's solitary-wave trajectory, paddle records, the paddle in the solver (its
pose, its impulse as the momentum it gave the water) and in the recording."""

import math
from pathlib import Path

import numpy as np
import pytest
from scenes import scene_tables

from tsim.record.reader import RunReader
from tsim.record.recorder import record
from tsim.sim.scene import SceneError, parse_scene
from tsim.sim.solver import Simulation
from tsim.sim.state import SurfaceKind
from tsim.sim.wavemaker import LAMBDA_FACTOR, MotionError, SolitaryPaddle, TablePaddle

G = 9.81


# ---------------------------------------------------------------------------- the trajectory
@pytest.mark.parametrize("H, d", [(0.03, 0.1), (0.0185, 0.2), (0.3, 1.0)])
def test_solitary_paddle_moves_with_the_waves_depth_averaged_velocity(H, d) -> None:
    # Goring (1978): dX/dt = c eta / (d + eta), eta = H sech^2(chi) the target wave at the
    # paddle. The paddle's speed by a central difference of X(t) (step 1e-6 of the motion's
    # duration: the difference's error ~ (dt)^2 X''' is ~1e-10 of the speed) against the formula
    p = SolitaryPaddle(height=H, depth=d, gravity=G, trajectory="goring1978")
    c, K = math.sqrt(G * (d + H)), math.sqrt(3 * H / (4 * d))
    assert p.celerity == pytest.approx(c, rel=1e-15) and p.K == pytest.approx(K, rel=1e-15)
    assert p.displacement(0.0) == 0.0
    ts = np.linspace(0.01, 1.0, 60) * p.duration
    eps = 1e-6 * p.duration
    for t in ts:
        x = p.displacement(t)
        chi = (K / d) * (c * t - x - p.lam)
        # X solves the implicit equation X = (H/K)[tanh(chi) + tanh(K lambda / d)] to round-off
        assert x == pytest.approx((H / K) * (math.tanh(chi) + math.tanh(K * p.lam / d)), abs=1e-12 * p.stroke)
        eta = H / math.cosh(chi) ** 2
        speed = (p.displacement(t + eps) - p.displacement(t - eps)) / (2 * eps)
        assert speed == pytest.approx(c * eta / (d + eta), rel=1e-6, abs=1e-9 * c)
        assert p.velocity(t) == pytest.approx(c * eta / (d + eta), rel=1e-12)
    # it starts from (nearly) rest, eta = H sech^2(3.8), and stops after its stroke
    assert p.velocity(0.0) == pytest.approx(c * H / math.cosh(LAMBDA_FACTOR) ** 2 / d, rel=0.01)
    assert p.displacement(p.duration) == pytest.approx(p.stroke, rel=1e-3)
    assert p.max_speed == pytest.approx(max(p.velocity(t) for t in ts), rel=0.01)
    # the stroke times the depth is the wave's volume per width, 2 H d / K (to tanh(3.8) = 0.999)
    assert p.stroke * d == pytest.approx(2 * H * d / K, rel=1.1e-3)


def test_paddle_record_is_linear_between_its_rows(tmp_path: Path) -> None:
    f = tmp_path / "paddle.csv"
    f.write_text("# a lab record\nT, X, volts\n0, 0, 1\n0.5, 0.01, 2\n1.0, 0.03, 3\n")
    p = TablePaddle.read(f)
    assert p.displacement(-1.0) == 0.0 and p.displacement(0.25) == pytest.approx(0.005)
    assert p.displacement(0.75) == pytest.approx(0.02) and p.displacement(5.0) == pytest.approx(0.03)
    assert p.velocity(0.25) == pytest.approx(0.02) and p.velocity(0.75) == pytest.approx(0.04)
    assert p.velocity(-0.1) == 0.0 and p.velocity(1.0) == 0.0  # at rest outside the record
    assert p.stroke == pytest.approx(0.03) and p.max_speed == pytest.approx(0.04)


@pytest.mark.parametrize(
    "text, says",
    [
        ("", "empty paddle record"),
        ("time,pos\n0,0\n1,1\n", "expected columns named 't'"),
        ("t,x\n0,0\n", "expected at least 2"),
        ("t,x\n0,0\n1,abc\n", "row 3"),
        ("t,x\n0,0\n1,nan\n", "finite"),
        ("t,x\n0,0\n1,0.1\n1,0.2\n", "expected t increasing"),
    ],
)
def test_a_bad_paddle_record_names_the_file_and_the_row(tmp_path: Path, text, says) -> None:
    f = tmp_path / "paddle.csv"
    f.write_text(text)
    with pytest.raises(MotionError, match=says) as e:
        TablePaddle.read(f)
    assert str(f) in str(e.value)


# ---------------------------------------------------------------------------- the scene
def flume(tmp_path: Path, *, duration=0.2, spacing=0.01, length=0.6, still=0.06, **wavemaker) -> dict:
    """A walled flume 4 spacings wide, still water `still` deep in front of a paddle at x0 = 0.05."""
    paddle = {"name": "paddle", "x0": 0.05, **wavemaker}
    width = 4 * spacing
    return scene_tables(
        "flume",
        duration=duration,
        spacing=spacing,
        domain=([0, 0, 0], [length, width, 2.5 * still]),
        water=[([0.05, 0, 0], [length, width, still])],
        wavemaker=[paddle],
    )


def ramp(tmp_path: Path) -> Path:
    """A paddle record: still 0.05 s, then 0.1 m/s for 0.2 s (2 cm forward), then still."""
    f = tmp_path / "paddle.csv"
    f.write_text("t,x\n0,0\n0.05,0\n0.25,0.02\n1,0.02\n")
    return f


@pytest.mark.parametrize(
    "change, says",
    [
        ({}, "expected exactly one of wave"),
        ({"wave": "solitary", "height": 0.01}, "wavemaker[0].depth: missing"),
        ({"wave": "solitary", "height": 0.05, "depth": 0.06}, "expected at most 0.6 x depth"),
        ({"wave": "cnoidal", "height": 0.01, "depth": 0.06}, "wavemaker[0].wave"),
        ({"wave": "solitary", "height": 0.01, "depth": 0.06, "kind": "flap"}, "wavemaker[0].kind"),
        ({"wave": "solitary", "height": 0.01, "depth": 0.06, "x0": 0.7}, "wavemaker[0].x0"),
        ({"wave": "solitary", "height": 0.01, "depth": 0.06, "y": [0.01, 0.0]}, "wavemaker[0].y"),
        ({"wave": "solitary", "height": 0.01, "depth": 0.06, "motion": "paddle.csv"}, "exactly one"),
    ],
)
def test_a_bad_wavemaker_is_refused_naming_its_key(tmp_path: Path, change, says) -> None:
    ramp(tmp_path)
    t = flume(tmp_path)
    t["wavemaker"][0].update(change)
    with pytest.raises(SceneError, match=says.replace("[", r"\[").replace("]", r"\]")):
        parse_scene(t, base_dir=tmp_path)


def test_a_wavemaker_needs_the_constraints_and_a_domain(tmp_path: Path) -> None:
    t = flume(tmp_path, wave="solitary", height=0.01, depth=0.06)
    t["fluid"]["coupling"] = "bullet"
    with pytest.raises(SceneError, match="fluid.coupling"):
        parse_scene(t, base_dir=tmp_path)
    t = flume(tmp_path, wave="solitary", height=0.01, depth=0.06)
    t["domain"]["periodic"] = ["x"]
    t["domain"]["walls"] = ["y-", "y+", "floor"]
    with pytest.raises(SceneError, match=r"domain.periodic.*expected x not periodic with a wavemaker"):
        parse_scene(t, base_dir=tmp_path)
    t = flume(tmp_path, wave="solitary", height=0.01, depth=0.06)
    del t["domain"]
    with pytest.raises(SceneError, match=r"wavemaker\[0\]: expected a \[domain\]"):
        parse_scene(t, base_dir=tmp_path)


def test_a_paddle_that_would_leave_the_domain_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "paddle.csv"
    f.write_text("t,x\n0,0\n1,0.6\n")  # x0 + 0.6 m is beyond the flume's end at 0.6 m
    scene = parse_scene(flume(tmp_path, motion=str(f)), base_dir=tmp_path)
    with pytest.raises(SceneError, match=r"wavemaker\[0\].*stay inside the domain"):
        Simulation(scene)
    f.write_text("t,x\n0,0\n1,oops\n")
    with pytest.raises(SceneError, match=r"wavemaker\[0\].motion: .*paddle.csv: row 3"):
        Simulation(parse_scene(flume(tmp_path, motion=str(f)), base_dir=tmp_path))


# ---------------------------------------------------------------------------- in the solver
def test_the_paddles_impulse_is_the_momentum_it_gave_the_water(tmp_path: Path) -> None:
    # x-momentum of the water = -(impulse logged on the paddle + on the walls) at every frame:
    # gravity has no x part and the SPH forces and the pair constraints are pairwise
    # antisymmetric, so the balance closes to round-off (1e-9 of the paddle's impulse: measured
    # 1e-13). The paddle pushes the water 2 cm at 0.1 m/s and its pose in every frame is X(t)
    scene = parse_scene(flume(tmp_path, duration=0.4, motion=str(ramp(tmp_path))), base_dir=tmp_path)
    with Simulation(scene, threads=1) as sim:
        paddle = sim.surface_names.index("paddle")
        assert sim.world.surfaces[paddle].kind == SurfaceKind.WAVEMAKER
        wm = sim.world.wavemakers[0]
        pushed = 0.0
        for f in sim.frames():
            st = sim.state
            p = (st.m[:, None] * st.v).sum(axis=0)
            j = sim.surface_impulse
            assert p[0] == pytest.approx(-j[:, 0].sum(), abs=1e-9 * max(abs(j[paddle, 0]), 1e-3))
            assert f.wavemakers.names == ("paddle",)
            x = wm.motion.displacement(f.time)
            assert f.wavemakers.position[0] == pytest.approx([x, 0, 0], abs=1e-15)
            pushed = max(pushed, p[0])
        assert f.wavemakers.position[0, 0] == pytest.approx(0.02)
        # and the push is felt: the water moved shorewards (m v of a 1.5 kg slab at ~0.05 m/s)
        assert pushed > 0.02
        # no particle inside the paddle: every centre at least r in front of its face
        assert sim.state.x[:, 0].min() >= 0.05 + 0.02 + 0.5 * 0.01 * (1 - 1e-6)


def test_the_paddle_is_recorded_with_its_pose_per_frame(tmp_path: Path) -> None:
    scene = parse_scene(flume(tmp_path, duration=0.3, motion=str(ramp(tmp_path))), base_dir=tmp_path)
    result = record(scene, out=tmp_path / "run.mcap", rerun="off", threads=1, progress=False)
    assert result.status == "complete"
    with RunReader(tmp_path / "run.mcap") as r:
        assert r.wavemaker_names == ("paddle",)
        assert {s.name: s.kind for s in r.surfaces}["paddle"] == SurfaceKind.WAVEMAKER
        (wm,) = r.metadata.wavemakers
        md = wm.description
        assert md["motion"].endswith("paddle.csv") and md["x0"] == 0.05
        mesh = r.meshes()["paddle"]  # the paddle at rest, world coordinates
        assert mesh.bounds[1, 0] == pytest.approx(0.05)
        motion = TablePaddle.read(ramp(tmp_path))
        frames = list(r.frames())
        assert len(frames) == 16
        for f in frames:
            assert f.wavemakers.position[0] == pytest.approx([motion.displacement(f.time), 0, 0], abs=1e-12)


# ---------------------------------------------------------------------------- the wave it makes
@pytest.mark.validation
def test_the_solitary_wave_it_makes_travels() -> None:
    # H = 0.03 m on d = 0.1 m (H/d = 0.3) at d/spacing = 10 (H is 3 spacings), the default
    # trajectory (Guizien & Barthelemy's) and fluid, in a periodic slab 6 spacings wide
    # (cases/flume.py; benchmarks/wavemaker.py prints the same for other settings). The
    # issue's bounds, asserted: the crest within 5% of H at 5 depths from the paddle and 8% at 10,
    # the celerity within 2% of the target wave's. Measured in this flume (14 depths long) 0.972 H
    # at both, celerity 0.998; in one 34 depths long 0.974 H and 0.963 H, celerity 0.994 (docs/waves.md,
    # "Waves that travel"): the crest's height is read to ~0.3% of H, but the particles' jitter
    # moves it by about 0.5% from one flume to another, well inside the bounds' margins.
    # It does not grow on its way (by more than the reading's 1%)
    from tsim.cases.flume import flume_scene, generated_wave

    w = generated_wave(flume_scene(spacing=0.01), threads=2)
    assert w.height[0] == pytest.approx(1.0, abs=0.05), w
    assert w.height[1] == pytest.approx(1.0, abs=0.08), w
    assert w.height[1] <= w.height[0] + 0.01, w
    assert w.celerity == pytest.approx(1.0, abs=0.02), w
    assert w.still == pytest.approx(0.1, rel=0.01), w  # the still water's depth by its volume
    # the energy budget: the constraints take nothing (the safety net never acts in a wave),
    # the viscosity and the density diffusion take a fraction of the wave's energy
    e = w.energy[-1]
    assert abs(e["pairs"]) < 1e-3, e
    assert -0.5 * 0.149 < e["viscosity"] + e["diffusion"] < 0.0, e


def test_the_trajectories_push_the_volume_of_their_wave() -> None:
    # each trajectory's stroke times the depth is its wave's volume per width: Boussinesq's
    # 2Hd/K (Goring), Rayleigh's (Guizien & Barthelemy) and Grimshaw's third-order wave (its
    # profile integrated, trapezoid on 20001 points: 1e-6), and Grimshaw's crest is H
    from tsim.sim.wavemaker import grimshaw_profile

    H, d = 0.03, 0.1
    xi = np.linspace(-3.0, 3.0, 200001)
    eta = grimshaw_profile(xi, H, d)
    assert eta.max() == pytest.approx(H, rel=1e-12) and eta.min() > 0.0
    volume = {
        "goring1978": 2 * H * d / math.sqrt(0.75 * H / d),
        "guizien2002": 2 * H * d / math.sqrt(0.75 * H / (d + H)),
        "grimshaw1971": float(np.sum(0.5 * (eta[1:] + eta[:-1]) * np.diff(xi))),
    }
    for name, v in volume.items():
        p = SolitaryPaddle(height=H, depth=d, trajectory=name)
        assert p.stroke * d == pytest.approx(v, rel=2e-3), name
        # it moves with the target wave's depth-averaged velocity: finite differences of X(t)
        ts = np.linspace(0.2, 0.8, 13) * p.duration
        eps = 1e-4 * p.duration
        fd = [(p.displacement(t + eps) - p.displacement(t - eps)) / (2 * eps) for t in ts]
        assert np.allclose(fd, [p.velocity(t) for t in ts], rtol=2e-3, atol=1e-6 * p.celerity), name
    # Grimshaw's celerity, c^2 = g d (1 + e - e^2/20 - 3 e^3/70), a little below sqrt(g (d + H))
    e = H / d
    g = SolitaryPaddle(height=H, depth=d, trajectory="grimshaw1971")
    assert g.celerity == pytest.approx(math.sqrt(G * d * (1 + e - e * e / 20 - 3 * e**3 / 70)), rel=1e-12)
    # Goring's pulse is 7% short of the full wave's volume at H/d = 0.3, Rayleigh's 6% over
    assert volume["goring1978"] / volume["grimshaw1971"] == pytest.approx(0.929, abs=0.005)
    assert volume["guizien2002"] / volume["grimshaw1971"] == pytest.approx(1.059, abs=0.005)
