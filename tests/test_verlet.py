"""The neighbour list kept from step to step (a Verlet list, sim.sph.grid.LPGrid.refresh): it holds
every pair within h at every step, is rebuilt when the rows change or two particles may have
come within h unseen, and gives the run of a list rebuilt every step up to the sums' order."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from tsim.sim.params import support_radius
from tsim.sim.particles import ParticleStore
from tsim.sim.scene import parse_scene
from tsim.sim.solver import Simulation
from tsim.sim.sph.grid import (
    VERLET_MIN_STEPS,
    GridSpec,
    LPGrid,
    brute_force_neighbours,
    image_of,
    two_fastest,
)

# a dam break in a small tank: a column that falls and runs along the floor, fast enough that
# the list is rebuilt every few steps
DAM_BREAK = {
    "run": {"name": "verlet", "duration": 1.0, "fps": 50},
    "fluid": {"spacing": 0.02},
    "domain": {"min": [0, 0, 0], "max": [0.5, 0.12, 0.3]},
    "water": [{"min": [0, 0, 0], "max": [0.15, 0.12, 0.2]}],
    "structure": [{"name": "block", "min": [0.35, 0.0, 0.0], "max": [0.42, 0.12, 0.05]}],
}


def _scene(skin: float | None = None) -> dict:
    s = {k: dict(v) if isinstance(v, dict) else v for k, v in DAM_BREAK.items()}
    if skin is not None:
        s["fluid"]["neighbour_skin"] = skin
    return parse_scene(s)


def _listed_pairs(lp: LPGrid) -> set[tuple[int, int]]:
    return {(i, int(j)) for i in range(lp.count.shape[0]) for j in lp.nbr[i, : lp.count[i]]}


def test_the_kept_list_holds_every_pair_within_h_at_every_step() -> None:
    # at each step's start (refresh), every pair within h of the present positions is in the
    # list, whether it was just built or kept; the list is kept for most steps and rebuilt
    # several times as the column falls
    with Simulation(_scene(), threads=1) as sim:
        h, lp = sim.params.h, sim.lp
        assert lp.skin == pytest.approx(0.1 * h)
        kept = 0
        for _ in range(60):
            sim.step()
            kept += not lp.refresh(h, sim.dt)  # what the next step's start does, done here to look at it
            x = sim.state.x
            within = cKDTree(x).query_pairs(h, output_type="ndarray")
            listed = _listed_pairs(lp)
            missing = [(i, j) for i, j in within.tolist() if (i, j) not in listed or (j, i) not in listed]
            assert missing == [], f"step {sim.step_count}: {len(missing)} pairs within h not listed"
            # and nothing else: each listed pair was within h + skin at the build
            built = lp._rows.x_listed if lp.listed_skin > 0.0 else x
            pairs = np.array(sorted(listed))
            d = np.linalg.norm(built[pairs[:, 0]] - built[pairs[:, 1]], axis=1)
            assert d.max() < h + lp.listed_skin
        # measured: kept at 42 of the 60 steps, the skin's builds every 5-10 steps while the column
        # falls, then (faster than the skin pays for) one at every step
        assert 30 <= kept <= 55 and lp.rebuilds >= 5, (kept, lp.rebuilds)
        assert np.linalg.norm(sim.state.v, axis=1).max() > 0.5  # the column fell: a moving flow


def test_a_kept_list_gives_the_run_of_a_list_rebuilt_every_step() -> None:
    # The two runs sum the same pairs (the kept list's pairs beyond h add exact zeros: the kernel
    # vanishes there), in different orders: the kept list in its build's order, the other in each
    # step's, and the compiled loops' partial sums split where the zeros fall. So they part by
    # round-off alone: measured 1.4e-17 m after the first step (an ulp of a position near 0.1 m),
    # 3e-15 m and 2e-11 kg/m^3 after 60; the bounds give the flow's amplification 30x room and stay
    # a million times below what a missing pair moves (the pair constraint's corrections, 1e-4 m).
    with Simulation(_scene(0.0), threads=1) as a, Simulation(_scene(0.1), threads=1) as b:
        for _ in range(60):
            a.step()
            b.step()
            if a.step_count == 1:
                ia, ib = np.argsort(a.state.ids), np.argsort(b.state.ids)
                assert np.abs(a.state.x[ia] - b.state.x[ib]).max() < 1e-15
        ia, ib = np.argsort(a.state.ids), np.argsort(b.state.ids)
        assert a.lp.rebuilds == 60 and 2 <= b.lp.rebuilds < 40
        assert np.abs(a.state.x[ia] - b.state.x[ib]).max() < 1e-13
        assert np.abs(a.state.rho[ia] - b.state.rho[ib]).max() < 1e-9  # kg/m^3, of 1000
        # once the column runs along the floor its two fastest particles would close a skin of
        # 0.1 h within VERLET_MIN_STEPS steps: the builds take none, and it is rebuilt every step
        for _ in range(60):
            b.step()
        built = b.lp.rebuilds
        b.step()
        assert b.lp.listed_skin == 0.0 and b.lp.rebuilds == built + 1
        assert VERLET_MIN_STEPS * b.dt * two_fastest(b.state.v) > b.lp.skin


def _store(x: np.ndarray) -> ParticleStore:
    n = len(x)
    z = np.zeros(n)
    return ParticleStore(x=x.copy(), v=np.zeros((n, 3)), rho=z + 1.0, p=z, ids=np.arange(n), m=z + 1.0)


def test_the_list_is_rebuilt_when_the_rows_change_or_two_particles_may_meet() -> None:
    rng = np.random.default_rng(2)
    h, skin = 0.05, 0.01
    st = _store(rng.uniform(0.0, 0.3, size=(500, 3)))
    lp = LPGrid(GridSpec.covering((0, 0, 0), (0.3, 0.3, 0.3), h), st, capacity=128, skin=skin)
    assert lp.refresh(h, 1e-3)  # the first: built
    assert not lp.refresh(h, 1e-3)  # nothing moved
    st.x += rng.uniform(-1, 1, size=st.x.shape) * 0.2 * skin / np.sqrt(3)  # all by < 0.2 skin
    st.x[:] = np.clip(st.x, 0.0, 0.3)
    assert not lp.refresh(h, 1e-3)
    # two particles by 0.45 skin each: 0.9 skin together, no pair can have closed the skin
    st.x[:] = lp._rows.x_listed
    st.x[3, 0] += 0.45 * skin
    st.x[7, 1] += 0.45 * skin
    assert not lp.refresh(h, 1e-3)
    st.x[7, 1] += 0.1 * skin  # 0.45 + 0.55: it may have
    assert lp.refresh(h, 1e-3)
    # every change of the rows rebuilds it: a filter, an append, a reorder (the frame's sort)
    assert not lp.refresh(h, 1e-3)
    st.keep(np.arange(st.n) != 5)
    assert lp.refresh(h, 1e-3)
    st.append(st.x[:2] + 0.001, np.zeros((2, 3)), np.ones(2), np.zeros(2), np.array([900, 901]), np.ones(2))
    assert lp.refresh(h, 1e-3)
    lp.sort()
    assert lp.refresh(h, 1e-3)
    assert not lp.refresh(h, 1e-3)
    # between builds each row's cell is its present one (the contacts' key), its rows unmoved
    i = 11
    c = lp.spec
    st.x[i] = st.x[i] + [0.3 * skin, 0.0, 0.0]
    ids = st.ids.copy()
    assert not lp.refresh(h, 1e-3)
    assert np.array_equal(st.ids, ids)
    ix = ((st.x[i] - c.origin) / c.cell).astype(int)
    assert lp.cell_sorted[i] == ix[0] + c.dims[0] * (ix[1] + c.dims[1] * ix[2])


def test_a_periodic_run_keeps_its_skin_below_half_the_period() -> None:
    # a slab 2.3 h across its periodic y: its skin is cut to half the period less h (0.15 h), so
    # that a pair within h + skin is so through one image at most; 4 h across, the scene's 0.5 h
    h, _ = support_radius(0.01, 50)  # the support of spacing 0.02, as the solver finds it
    for width, skin in ((2.3 * h, 0.15 * h), (4.0 * h, 0.5 * h)):
        scene = parse_scene(
            {
                **DAM_BREAK,
                "fluid": {"spacing": 0.02, "neighbour_skin": 0.5},
                "domain": {"min": [0, 0, 0], "max": [0.5, width, 0.3], "periodic": ["y"]},
                "water": [{"min": [0, 0, 0], "max": [0.15, width, 0.2]}],
                "structure": [],
            }
        )
        with Simulation(scene, threads=1) as sim:
            assert sim.params.h == pytest.approx(h)
            assert sim.lp.skin == pytest.approx(skin)
            for _ in range(3):
                sim.step()
            # the list is still every pair within h, through the seam's images too
            period = sim.world.grid.period
            x = sim.state.x
            want = brute_force_neighbours(x, h, period)
            for i in range(sim.state.n):
                got = {image_of(e, sim.lp.images)[0] for e in sim.lp.nbr[i, : sim.lp.count[i]].tolist()}
                assert want[i] <= got
