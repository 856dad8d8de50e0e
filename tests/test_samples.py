"""Every sample scene builds with the expected surfaces and particles; the coast meshes regenerate."""

import importlib.util
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tsim.sim.scene import load_scene
from tsim.sim.solver import Simulation

SAMPLES = Path(__file__).resolve().parents[1] / "samples"
# the scene files; a sweep file (`base = ...`, tsim sweep's) is checked by its own test below
SWEEPS = sorted(p for p in SAMPLES.glob("*.toml") if "base" in tomllib.loads(p.read_text()))
SCENES = sorted(set(SAMPLES.glob("*.toml")) - set(SWEEPS))
BUILDINGS = {f"block_{row}{col}" for row, col in ("a1", "a2", "a3", "b1", "b2", "b3", "c1", "c2")}
# The coast's particle count: 38 866 at spacing 0.03 m (HCP fill of the water box less what lies
# in the seabed); the range says "about 20-40 thousand, affordable in a few minutes on 2 cores".
COAST_PARTICLES = (30_000, 40_000)
# Per sample: the surfaces it must have and must not have, and its particle count range (the
# counts of the HCP fill at the time of writing, give or take a little).
EXPECTED = {
    "dambreak": dict(has={"walls"}, lacks={"terrain"}, n=(16_000, 19_000)),
    "tank": dict(has={"walls"}, lacks={"terrain"}, n=(3_900, 4_500)),
    "coast": dict(has={"walls", "terrain", *BUILDINGS}, lacks={"seawall"}, n=COAST_PARTICLES),
    "coast_seawall": dict(has={"walls", "terrain", "seawall", *BUILDINGS}, lacks=set(), n=COAST_PARTICLES),
    # the same coasts with a still sea from the paddle's face (x = 0.1 m) and a wavemaker
    "coast_wavemaker": dict(
        has={"walls", "terrain", "paddle", *BUILDINGS}, lacks={"seawall"}, n=(21_000, 25_000)
    ),
    "coast_seawall_wavemaker": dict(
        has={"walls", "terrain", "paddle", "seawall", *BUILDINGS}, lacks=set(), n=(21_000, 25_000)
    ),
}
SUBSAMPLE = 2000  # particles checked by exact signed distance, on top of those near a solid


def _make_coast():
    spec = importlib.util.spec_from_file_location("make_coast", SAMPLES / "make_coast.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_paper_samples_exist():
    assert {"coast", "coast_seawall"} <= {p.stem for p in SCENES}


@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_sample_builds(path):
    scene = load_scene(path)
    with Simulation(scene, threads=1) as sim:
        names = set(sim.surface_names)
        # every declared solid is a surface, and nothing else is
        declared = {s.name for s in scene.structures} | {b.name for b in scene.bodies}
        declared |= {w.name for w in scene.wavemakers}
        declared |= {"walls"} if scene.domain is not None and scene.domain.walls else set()
        declared |= {"terrain"} if scene.terrain is not None else set()
        assert names == declared
        n = sim.state.n
        assert n > 0 and n == sim.initial_particles
        assert sim.dt > 0 and sim.steps_per_frame >= 1 and sim.n_frames >= 2
        if path.stem in EXPECTED:
            want = EXPECTED[path.stem]
            assert want["has"] <= names, want["has"] - names
            assert not (want["lacks"] & names), want["lacks"] & names
            lo, hi = want["n"]
            assert lo <= n <= hi, n

        # no particle inside or within r of a structure: exact signed distance (trimesh: > 0
        # inside) for the particles in the inflated bounding box and for a fixed subsample
        x = sim.state.x
        r = sim.params.r
        meshes = sim.surface_meshes()
        rng = np.random.default_rng(0)
        sample = rng.choice(n, size=min(n, SUBSAMPLE), replace=False)
        for s in scene.structures:
            mesh = meshes[s.name]
            lo, hi = mesh.bounds
            near = np.nonzero(np.all((x > lo - 2 * r) & (x < hi + 2 * r), axis=1))[0]
            idx = np.union1d(near, sample)
            distance = -trimesh.proximity.signed_distance(mesh, x[idx])
            assert distance.min() >= r * (1 - 1e-6), (s.name, distance.min(), r)


@pytest.mark.parametrize("name", ["coast", "coast_seawall"])
def test_coast_water_is_above_the_ground_and_headed_ashore(name):
    coast = _make_coast()
    scene = load_scene(SAMPLES / f"{name}.toml")
    with Simulation(scene, threads=1) as sim:
        x, v = sim.state.x, sim.state.v
        ground = coast.terrain_height(x[:, 0], x[:, 1])
        # the heightfield is piecewise linear on its grid, the formula is exact at the vertices
        # and within a fraction of a millimetre between them: r (15 mm) is ample slack
        assert np.all(x[:, 2] - ground > 0.5 * sim.params.r)
        assert np.all(x[:, 0] < coast.PROMENADE_X)  # the tsunami starts over the sea
        assert np.all(v[:, 0] > 0) and np.allclose(v[:, 1:], 0.0)
        assert np.allclose(sim.surface_meshes()["terrain"].bounds[0], 0.0)  # docked at the origin


def test_make_coast_reproduces_the_committed_meshes(tmp_path):
    committed = sorted((SAMPLES / "coast").iterdir())
    subprocess.run(
        [sys.executable, str(SAMPLES / "make_coast.py"), "--out", str(tmp_path)],
        check=True,
        capture_output=True,
    )
    made = sorted(tmp_path.iterdir())
    assert [p.name for p in made] == [p.name for p in committed]
    names = {p.name for p in committed}
    assert {"terrain.obj", "seawall.stl"} <= names
    assert 6 <= sum(n.startswith("building_") for n in names) <= 9
    for new, old in zip(made, committed, strict=True):
        if new.read_bytes() != old.read_bytes():  # then at least the same faces, vertices to 1e-9
            a = trimesh.load(new, force="mesh", process=False)
            b = trimesh.load(old, force="mesh", process=False)
            assert np.array_equal(a.faces, b.faces), new.name
            assert np.allclose(a.vertices, b.vertices, rtol=0.0, atol=1e-9), new.name
    sizes = [p.stat().st_size for p in committed]
    assert max(sizes) < 200_000 and sum(sizes) < 1_000_000, sizes


def test_coast_meshes_are_what_the_scenes_need():
    folder = SAMPLES / "coast"
    terrain = trimesh.load(folder / "terrain.obj", force="mesh")
    assert not terrain.is_watertight and 1000 <= len(terrain.faces) <= 5000
    assert np.all(terrain.face_normals[:, 2] > 0)  # a heightfield facing up
    assert np.allclose(terrain.bounds[0], 0.0)  # already docked
    for path in sorted(folder.glob("*.stl")):
        mesh = trimesh.load(path, force="mesh")
        assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0, path.name
        # inside the terrain's footprint, at most 1 m tall
        assert np.all(mesh.bounds[0] >= terrain.bounds[0]), path.name
        assert np.all(mesh.bounds[1] <= terrain.bounds[1] + [0.0, 0.0, 1.0]), path.name


@pytest.mark.parametrize("path", SWEEPS, ids=[p.stem for p in SWEEPS])
def test_sample_sweep_loads(path):
    # every case of a bundled sweep is a valid scene (tsim sweep refuses the file otherwise)
    from tsim.sweep import load_sweep

    sweep = load_sweep(path)
    assert len(sweep.cases) >= 2 and len({c.name for c in sweep.cases}) == len(sweep.cases)
