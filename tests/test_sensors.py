"""Pressure sensors clipped to their faces (sim.gauges.SolidFaces.disc): the part of a sensor's
disc on its face against geometry, and what sensors on a column's face, at its edge and at the
floor read in still water against hydrostatics."""

import math

import numpy as np
import pytest
from scenes import box_table, scene_tables

from tsim.sim.gauges import MIN_FACE_FRACTION, solid_face
from tsim.sim.scene import SceneError, parse_scene
from tsim.sim.solver import Simulation
from tsim.sim.world import build_world

G = 9.81
H = 0.3  # the still water's depth, m
SPACING = 0.02
SETTLED = 0.5  # s: the start's ringing is over (tests/test_gauges.py settles as long), 0.7 s averaged
# a column standing on the floor through the surface, its x- face 0.2 m wide at x = 0.2 (a disc of
# 2h = 0.08 m fits on it), 0.05 m from the tank's y walls
COLUMN = ((0.2, 0.05, 0.0), (0.3, 0.25, 0.4))
DEPTHS = (0.09, 0.15, 0.21)  # m above the floor, on the column's x- face (the 2h discs in the water)


def _tables(gauges: list | None = None, *, duration: float = 0.1, mesh_terms: bool = True) -> dict:
    """0.3 m of still water in a 0.4 x 0.3 m tank around the column (~5.3k particles at 0.02 m)."""
    tables = scene_tables(
        "sensors",
        duration=duration,
        fps=20,
        spacing=SPACING,
        fluid={"mesh_terms": mesh_terms},
        domain=((0, 0, 0), (0.4, 0.3, 0.45)),
        water=[((0, 0, 0), (0.4, 0.3, H))],
        structure=[box_table("column", *COLUMN)],
    )
    return tables if gauges is None else {**tables, "gauge": gauges}


@pytest.fixture(scope="module")
def faces():
    world, _ = build_world(parse_scene(_tables()))
    return solid_face(world, 0.5 * SPACING)


def _disc(faces, at, radius):
    face = faces(at)
    assert face is not None, at
    return face, faces.disc(face, at, radius)


# the part of a disc past a chord at distance R/2 from its centre: 1 - (t - sin t)/(2 pi), t = 2pi/3
_CHORD_HALF_R = 1.0 - (2.0 * math.pi / 3.0 - math.sin(2.0 * math.pi / 3.0)) / (2.0 * math.pi)


@pytest.mark.parametrize(
    ("at", "surface", "fraction"),
    [
        ((0.2, 0.15, 0.15), "column", 1.0),  # inside the column's x- face
        ((0.2, 0.05, 0.15), "column", 0.5),  # on its vertical edge
        ((0.2, 0.15, 0.4), "column", 0.5),  # on its top edge
        ((0.0, 0.15, 0.15), "walls", 1.0),  # inside the x- wall
        ((0.0, 0.15, 0.0), "walls", 0.5),  # the x- wall's foot, at the floor
        ((0.0, 0.0, 0.0), "walls", 0.25),  # the tank's corner
        ((0.2, 0.07, 0.15), "column", _CHORD_HALF_R),  # R/2 from the column's vertical edge
        ((0.0, 0.15, 0.02), "walls", _CHORD_HALF_R),  # R/2 above the floor
        ((0.18, 0.15, 0.0), "walls", _CHORD_HALF_R),  # the floor R/2 from the column, which covers the rest
    ],
)
def test_the_disc_is_clipped_to_its_face(faces, at, surface, fraction) -> None:
    # R = 0.04 m. Edges and corners through the disc's centre halve and quarter it exactly (the
    # sample cells are symmetric about the disc's axes); an edge at R/2 is placed to the
    # quadrature's accuracy: 6,144 cells of equal area, measured 1.4e-4 of the disc; asserted 1e-3
    r = 0.04
    face, disc = _disc(faces, at, r)
    assert faces.names[face.surface] == surface
    exact = fraction in (1.0, 0.5, 0.25)
    assert disc.fraction == pytest.approx(fraction, abs=1e-12 if exact else 1e-3)
    assert disc.area == pytest.approx(math.pi * r * r * disc.fraction, rel=1e-12)


def test_the_clipped_discs_centroid(faces) -> None:
    # the half disc at the x- wall's foot has its centroid 4R/(3 pi) above the floor, the quarter
    # at the tank's corner as far from both of its edges (to the quadrature's accuracy: measured
    # 1e-4 R; asserted 3e-3 R)
    r = 0.04
    off = 4.0 * r / (3.0 * math.pi)
    _, half = _disc(faces, (0.0, 0.15, 0.0), r)
    np.testing.assert_allclose(half.centroid, [0.0, 0.15, off], atol=3e-3 * r)
    _, quarter = _disc(faces, (0.0, 0.0, 0.0), r)
    np.testing.assert_allclose(quarter.centroid, [0.0, off, off], atol=3e-3 * r)


def test_a_gauge_off_its_faces_plane_has_its_disc_on_it(faces) -> None:
    # a gauge a third of a spacing in front of the column's face is a sensor on it: its disc is
    # centred on the face (the gauge projected onto its plane) and keeps its whole radius there
    _, disc = _disc(faces, (0.2 - SPACING / 3, 0.15, 0.15), 0.04)
    np.testing.assert_allclose(disc.centre, [0.2, 0.15, 0.15], atol=1e-12)
    assert disc.fraction == 1.0


@pytest.mark.parametrize(
    ("gauge", "share"),
    [
        # on the floor under the column: no water reaches any of its disc
        ({"name": "bad", "at": [0.25, 0.15, 0.0]}, "0%"),
        # 6 mm past the column's top corner (within half a spacing of it): 16% on the x- face
        ({"name": "bad", "at": [0.194, 0.044, 0.4], "radius": 0.02}, "16%"),
    ],
)
def test_a_sensor_mostly_off_its_face_is_refused(gauge, share) -> None:
    # less than MIN_FACE_FRACTION (a fifth) of the disc on its face: the run refuses the sensor,
    # naming it and the share found, rather than read a sliver's few records as the pressure
    assert MIN_FACE_FRACTION == 0.2
    with pytest.raises(
        SceneError, match=rf"gauge\[0\] \('bad'\).* with {share} of its disc.*expected at least 20%"
    ):
        Simulation(parse_scene(_tables([gauge])))


# ---------------------------------------------------------------------- in still water
def _level(x: np.ndarray, m: np.ndarray, rho: np.ndarray) -> float:
    """The free surface over the open water before the column's x- face (x 0.04-0.16 m, y
    0.04-0.26 m): each 2 x 2 spacing column's top particle plus half its size (as
    cases/structures.py measures it)."""
    sel = (x[:, 0] > 0.04) & (x[:, 0] < 0.16) & (x[:, 1] > 0.04) & (x[:, 1] < 0.26)
    top = x[sel, 2] + 0.5 * np.cbrt(m[sel] / rho[sel])
    col = np.floor(x[sel, :2] / (2.0 * SPACING)).astype(np.int64)
    key = col[:, 0] * 100_000 + col[:, 1]
    order = np.lexsort((top, key))
    last = np.r_[key[order][1:] != key[order][:-1], True]
    return float(top[order][last].mean())


@pytest.fixture(scope="module")
def still():
    """1.2 s of the column scene with the mesh kernel terms: each sensor's mean settled reading,
    its metadata, the mean still level, the run's rho0 and h."""
    world, _ = build_world(parse_scene(_tables()))
    h = float(world.params.h)
    gauges = [{"name": f"face_{z}", "at": [0.2, 0.15, z], "radius": 2 * h} for z in DEPTHS]
    gauges += [
        # on the column's vertical edge (a hair onto its x- face, so the face is that one)
        {"name": "edge", "at": [0.2, 0.0505, 0.15], "radius": 2 * h},
        # at the column's foot (a hair above the floor, so the face is the column's)
        {"name": "foot", "at": [0.2, 0.15, 0.0005], "radius": 2 * h},
        # the tank's x- wall at the floor, radius h, and the tank's corner, radius 2h
        {"name": "wall_foot", "at": [0.0, 0.15, 0.0]},
        {"name": "corner", "at": [0.0, 0.0, 0.0], "radius": 2 * h},
    ]
    scene = parse_scene(_tables(gauges, duration=1.2))
    names = [g.name for g in scene.gauges]
    readings: dict[str, list] = {n: [] for n in names}
    levels = []
    with Simulation(scene) as sim:
        meta = {g["name"]: g for g in sim.metadata()["gauges"]}
        for f in sim.frames():
            if f.time <= SETTLED + 1e-9:
                continue
            g = f.gauges
            for k in range(g.n):
                readings[names[g.gauge[k]]].append(g.pressure[k])
            levels.append(_level(f.fluid.x, f.fluid.m, f.fluid.rho))
        rho0 = float(sim.params.rho0)
    return {n: float(np.mean(v)) for n, v in readings.items()}, meta, float(np.mean(levels)), rho0, h


def _hydrostatic(meta: dict, level: float, rho0: float) -> float:
    """rho g (level - z) at the clipped disc's centroid: the mean hydrostatic pressure over the
    part of the disc on the face (linear in z), what a sensor there should read."""
    return rho0 * G * (level - meta["sensor"]["centroid"][2])


def test_face_sensors_read_hydrostatic_pressure(still) -> None:
    # sensors of radius 2h on the column's x- face at three depths: the mean settled reading
    # within 5% of rho g (level - z) (the issue's bound: the mesh kernel terms carry the faces'
    # load within 1-3% of hydrostatics, tests/test_structures.py, and a disc of 2h averages the
    # load's unevenness between the particles' layers down to a few per cent): measured +0.3%,
    # +0.4%, +0.6% at 0.09, 0.15, 0.21 m against the still level over the open water (0.305 m).
    # Without the mesh terms +3.8%, +4.1%, +0.4% (level 0.293 m): inside 5% too, but by less than
    # a per cent, hence the terms here. Radius h: -1.0%, +1.0%, -3.0% (+3.8%, +2.1%, +2.6%). In a
    # tank 0.05 m shorter averaged over 0.5 s: -1.5%, -1.4%, -2.5% (without the terms +8.2%,
    # +6.2%, +2.4%)
    readings, meta, level, rho0, _ = still
    for z in DEPTHS:
        m = meta[f"face_{z}"]
        assert m["sensor"]["face_fraction"] == 1.0
        assert readings[f"face_{z}"] == pytest.approx(_hydrostatic(m, level, rho0), rel=0.05), z


def test_edge_sensors_read_the_face_not_the_air_beyond(still) -> None:
    # sensors whose discs overhang the face's edge read the part on the face: at the column's
    # vertical edge and at its foot (half the disc on the face), at the tank's wall/floor edge
    # and corner (half and a quarter), within 10% of the hydrostatic pressure at the clipped
    # disc's centroid (the issue's bound: the load thins towards an edge, where the particles'
    # layers end): measured +1.2% at the column's edge, +0.1% at its foot, -6.4% at the wall's
    # foot (radius h), -4.9% in the corner (2h); without the mesh terms +2.8%, +1.0%, -4.3%,
    # -3.5%; in the shorter tank -1.8%, -2.1%, -5.8%, -7.8%. The corner's quarter disc of radius
    # h reads -16% (-21%): not asserted. Divided by pi R^2, as before the clipping, they read
    # 44-51% of it, the corner 21-24%
    readings, meta, level, rho0, _ = still
    for name, share in (("edge", 0.5), ("foot", 0.5), ("wall_foot", 0.5), ("corner", 0.25)):
        m = meta[name]
        assert m["sensor"]["face_fraction"] == pytest.approx(share, abs=0.01), name
        assert readings[name] == pytest.approx(_hydrostatic(m, level, rho0), rel=0.10), name
