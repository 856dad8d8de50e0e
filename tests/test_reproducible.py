"""A run is reproducible: the same scene recorded twice, and with 1 and 2 threads, gives the same
recording to the bit (all but the wall-clock seconds); the neighbour list's regrow changes nothing."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from same_recording import differences

from tsim.sim.particles import ParticleStore
from tsim.sim.scene import parse_scene
from tsim.sim.solver import Simulation
from tsim.sim.sph.grid import GridSpec, LPGrid, brute_force_neighbours

# walls, a fixed block and a floating box: every kind of contact record and Bullet's bodies
SCENE = {
    "run": {"name": "repro", "duration": 0.06, "fps": 50},
    "fluid": {"spacing": 0.04},
    "domain": {"min": [0, 0, 0], "max": [0.8, 0.4, 0.5]},
    "water": [{"min": [0, 0, 0], "max": [0.3, 0.4, 0.3]}],
    "structure": [{"name": "block", "min": [0.55, 0.1, 0], "max": [0.65, 0.3, 0.15]}],
    "body": [{"name": "crate", "min": [0.35, 0.15, 0.0], "max": [0.45, 0.25, 0.1], "density": 500}],
}


def _record(tmp_path: Path, name: str, threads: int) -> Path:
    """The scene recorded with `threads` numba threads, in a process of its own (numba's thread
    pool is sized once per process, by NUMBA_NUM_THREADS: the test may run under 1)."""
    out = tmp_path / f"{name}.mcap"
    code = (
        "from tsim.record.recorder import record\nfrom tsim.sim.scene import parse_scene\n"
        f"r = record(parse_scene({SCENE!r}), out={str(out)!r}, rerun='off', threads={threads},\n"
        "           progress=False)\n"
        "assert r.frames == 4, r.frames\n"
    )
    env = dict(os.environ, NUMBA_NUM_THREADS=str(max(threads, 2)))
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return out


def test_the_same_scene_twice_and_on_1_and_2_threads_records_the_same_run(tmp_path: Path) -> None:
    # Every numba loop writes only its own particle's row and sums a particle's neighbours in
    # the LP grid's order, whatever thread runs it: nothing may depend on the thread count.
    # The comparison is exact (tests/same_recording.py): any last-bit change is a difference.
    first = _record(tmp_path, "first", threads=1)
    again = _record(tmp_path, "again", threads=1)
    two = _record(tmp_path, "two", threads=2)
    assert differences(first, again) == []
    assert differences(first, two) == []


def test_the_neighbour_list_regrows_to_the_same_list() -> None:
    # a cloud denser than the columns given: build() must grow the list and find every neighbour
    rng = np.random.default_rng(3)
    n, h = 400, 0.1
    x = rng.uniform(0.0, 0.3, size=(n, 3))
    st = ParticleStore(x=x, v=np.zeros((n, 3)), rho=np.ones(n), p=np.zeros(n), ids=np.arange(n), m=np.ones(n))
    lp = LPGrid(GridSpec.covering([0, 0, 0], [0.3, 0.3, 0.3], h), st, capacity=4)
    lp.sort()
    lp.build(st.x, h)
    assert lp.capacity > int(lp.count.max()) > 4
    got = [set(lp.nbr[i, : lp.count[i]].tolist()) for i in range(n)]
    assert got == brute_force_neighbours(st.x, h)


def test_a_run_whose_neighbour_list_regrows_is_the_same_run() -> None:
    # the same scene, once with the neighbour list cut to 8 columns before the first step: the
    # regrow rebuilds the same list, so the states after the steps are identical to the bit
    scene = parse_scene(SCENE)
    with Simulation(scene, threads=1) as a, Simulation(scene, threads=1) as b:
        b.lp.nbr = np.zeros((b.state.n, 8), dtype=np.int32)
        for _ in range(5):
            a.step()
            b.step()
        assert b.lp.capacity > 8
        for name in ("x", "v", "rho", "p", "ids"):
            assert np.array_equal(getattr(a.state, name), getattr(b.state, name)), name
        assert np.array_equal(a.surface_impulse, b.surface_impulse)


@pytest.mark.parametrize("outputs", [(), ("fluid",), ("contacts", "colour", "bodies")])
def test_what_a_frame_carries_does_not_change_the_run(outputs) -> None:
    # `tsim simulate` asks for the statistics alone, `tsim record` for everything: same numbers
    scene = parse_scene(SCENE)
    with Simulation(scene, threads=1) as full, Simulation(scene, threads=1) as some:
        a = list(full.frames())
        b = list(some.frames(outputs=outputs))
        assert [f.stats.kinetic_energy for f in a] == [f.stats.kinetic_energy for f in b]
        assert np.array_equal(full.surface_impulse, some.surface_impulse)
        for name in ("fluid", "contacts", "colour", "bodies"):
            assert (getattr(b[-1], name) is None) == (name not in outputs), name
