"""Hazard maps (analyze/hazard.py): a settled tank's depth, a dam break's arrival against Ritter, a
uniform current's momentum flux and FEMA P-646 drag, `--hazard-cell`'s errors and compare's maps.

Two small recorded runs (~2.6k and ~2.8k particles, 0.0125 m, one numba thread: on a busy 2-core
machine several threads wait on each other far longer than they compute; 4-7 s each) and
synthetic recordings written frame by frame with RunWriter: a lattice of water of known depth
moving at a known speed past a box building, whose hazard numbers are known in closed form.
"""

import csv
import json
import math
from pathlib import Path

import numba
import numpy as np
import pytest
import trimesh
from scenes import box_table, scene_tables

from tsim.analyze import compare as C
from tsim.analyze.hazard import DRAG_COEFFICIENT, hazard_maps
from tsim.analyze.pipeline import analyze
from tsim.analyze.raster import HazardError, Raster
from tsim.cli import EXIT_BAD_INPUT, main
from tsim.record.mcap_writer import RunWriter
from tsim.record.metadata import RunMetadata
from tsim.record.reader import RunReader
from tsim.record.recorder import record
from tsim.sim.scene import parse_scene
from tsim.sim.state import BodyStates, ContactLog, FluidState, Frame, FrameStats, RigidContactLog

G = 9.81


@pytest.fixture(scope="module", autouse=True)
def _restore_numba_threads():
    n = numba.get_num_threads()
    yield
    numba.set_num_threads(n)


def _record(tables: dict, out: Path) -> Path:
    result = record(parse_scene(tables), out=out, rerun="off", threads=1, progress=False)
    assert result.status == "complete"
    return out


# ---------------------------------------------------------------------- a settled tank
# 0.1 m of water in a 0.2 m x 0.2 m tank of four box walls (0.025 m thick, 0.15 m high) standing in
# the middle of a 0.4 m x 0.4 m domain: dry floor all round it. The cell, 0.025 m, puts the tank's
# inner faces on cell edges (0.1 and 0.3 m are 4 and 12 cells), so whole cells tile its inside.
TANK_H = 0.1
TANK_LO, TANK_HI, WALL = 0.1, 0.3, 0.025
TANK_CELL = 0.025
# The fill leaves the particles denser in the bulk than along the walls (every particle weighing
# the same), which the depth, the particles' volume per unit area, reads as +6% in the middle
# and -12% along the walls at t = 0; the water evens it out by t = 0.2 s (measured: the middle
# cells' mean within 1% of H from t = 0.2 s on). The hazard map is taken from t = 0.32 s.
TANK_SETTLED_FRAME = 8  # at 25 frames/s


@pytest.fixture(scope="module")
def tank_run(tmp_path_factory) -> Path:
    lo, hi, t = TANK_LO, TANK_HI, WALL
    walls = [
        box_table("tank_xm", (lo - t, lo - t, 0), (lo, hi + t, 0.15)),
        box_table("tank_xp", (hi, lo - t, 0), (hi + t, hi + t, 0.15)),
        box_table("tank_ym", (lo, lo - t, 0), (hi, lo, 0.15)),
        box_table("tank_yp", (lo, hi, 0), (hi, hi + t, 0.15)),
    ]
    tables = scene_tables(
        "tank",
        duration=0.5,
        fps=25,
        spacing=0.0125,
        domain=((0, 0, 0), (0.4, 0.4, 0.3)),
        water=[((lo, lo, 0), (hi, hi, TANK_H))],
        structure=walls,
    )
    return _record(tables, tmp_path_factory.mktemp("tank") / "tank.mcap")


def test_settled_tank_reads_its_depth_inside_and_nothing_outside(tank_run) -> None:
    with RunReader(tank_run) as r:
        maps = hazard_maps(r, frames=slice(TANK_SETTLED_FRAME, None), cell=TANK_CELL)
    assert maps.raster.shape == (16, 16) and maps.cell_source == "option"
    a, b = round(TANK_LO / TANK_CELL), round(TANK_HI / TANK_CELL)
    inside = np.zeros(maps.raster.shape, dtype=bool)
    inside[a:b, a:b] = True
    depth = maps.max_depth / TANK_H
    # The cells not against a wall: within 4% of H. Measured -1.8% to +2.3%: the residual slosh of
    # the settling (the largest of 13 frames is taken) and the lattice's ripple (HCP rows 0.87
    # spacing apart against cells 2 spacings wide), on top of a fill 2% short of rho V (below).
    core = depth[a + 1 : b - 1, a + 1 : b - 1]
    assert np.all(np.abs(core - 1) < 0.04), core
    # The cells along the walls: within 10% (measured -2% to -9%, the corners lowest): the
    # particles stand off a structure's faces by more than their radius (the mesh solids have no
    # wall kernel terms yet: docs/validation.md, "The water"), a thin gap the volume per unit area counts.
    tank = depth[inside]
    assert np.all(np.abs(tank - 1) < 0.10), depth[a:b, a:b]
    # The tank as a whole holds its water: the mean over its cells within 3% of H. Measured -1.6%:
    # the fill gives the water rho0 times its volume less the solids it touches (its cut cells
    # sampled at 27 points count a sliver of the walls), 1.9% short here; each cell's largest
    # depth over the frames puts back a little.
    mean = float((maps.max_depth * maps.area)[inside].sum() / maps.area[inside].sum())
    assert mean == pytest.approx(TANK_H, rel=0.03)
    # Nothing outside: not one particle's footprint (a square of one spacing, within the tank's
    # walls) reaches the cells under the walls or beyond them.
    assert np.all(maps.max_depth[~inside] == 0) and not maps.ever_wet[~inside].any()
    assert maps.ever_wet[inside].all() and maps.initially_wet[inside].all()
    areas = maps.areas()
    assert areas["initially_wet"] == pytest.approx(0.04, rel=1e-9) and areas["inundated"] == 0
    # the bed: the walls' tops under the walls, the floor elsewhere
    walls = np.zeros_like(inside)
    walls[a - 1 : b + 1, a - 1 : b + 1] = True
    walls &= ~inside
    assert np.all(maps.bed[walls] == pytest.approx(0.15)) and np.all(maps.bed[~walls] == 0)
    # the water is at rest: no speed to speak of (measured 0.015 m/s)
    assert maps.max_speed.max() < 0.05


# ---------------------------------------------------------------------- a dam break
# Ritter (1892): a dam of depth h0 released onto a dry, frictionless bed sends its front at
# 2 sqrt(g h0), the upper bound of any real front (tests/test_validation.py holds the solver's
# front to it). A 0.2 m column, 0.1 m wide (8 particles), in a 1 m flume, for 0.25 s at 100 frames/s.
DAM_X0, DAM_H0 = 0.2, 0.2


@pytest.fixture(scope="module")
def dam_run(tmp_path_factory) -> Path:
    tables = scene_tables(
        "dam",
        duration=0.25,
        fps=100,
        spacing=0.0125,
        domain=((0, 0, 0), (1.0, 0.1, 0.4)),
        water=[((0, 0, 0), (DAM_X0, 0.1, DAM_H0))],
    )
    return _record(tables, tmp_path_factory.mktemp("dam") / "dam.mcap")


def test_dam_break_arrival_runs_downstream_and_never_beats_ritter(dam_run) -> None:
    with RunReader(dam_run) as r:
        maps = hazard_maps(r)  # the run's own cell: 0.024875 m, 4 cells across
    ex, _ = maps.raster.edges()
    c = maps.raster.cell
    speed = 2 * math.sqrt(G * DAM_H0)
    arrival = maps.arrival_time
    reached = np.isfinite(arrival)
    below = ex[:-1] >= DAM_X0  # the cells downstream of the dam (dry at t = 0)
    assert not maps.initially_wet[below].any()
    for j in range(maps.raster.ny):
        t = arrival[below, j][reached[below, j]]
        # the front reaches ten cells or more, and every one is reached after the one before
        # (equal times: one frame, 0.01 s, is 1.1 cells of Ritter's front)
        assert t.size >= 10, t
        assert np.all(reached[below, j][: t.size]) and np.all(np.diff(t) >= 0), t
    # Never ahead of Ritter: a cell can be wet once the front passes its near edge. One cell of
    # slack: a particle's volume is spread over its footprint, which reaches half a spacing
    # (0.25 cell) ahead of it, and a cell is wet with its volume anywhere in it. Frame times need
    # none: a cell's arrival is the first frame at which it is wet, never before the front got there.
    near = np.broadcast_to(ex[:-1, None], arrival.shape)
    lead = near[reached & below[:, None]] - (DAM_X0 + speed * arrival[reached & below[:, None]])
    assert lead.max() <= c, lead.max() / c  # measured: 5.8 cells behind at least
    assert maps.areas()["inundated"] == pytest.approx(
        float(maps.area[maps.ever_wet & ~maps.initially_wet].sum())
    )


# ---------------------------------------------------------------------- a uniform current
# A steady current, 0.1 m deep (4 layers of a 0.025 m square lattice, each particle its own
# volume), past a box building from (0.5, 0.2) to (0.65, 0.425), in a 1 m x 0.6 m domain. The
# recording's LP cell is 0.06 m, 2.4 spacings: no cell edge is a lattice line, so the cells
# cut the particles' footprints. The footprints tile the plan exactly, so every cell fully
# outside the building holds exactly 0.1 m; three frames at 0.6, 1.2 and 0.9 m/s.
CUR_S, CUR_DEPTH, CUR_CELL = 0.025, 0.1, 0.06
CUR_BOX = ((0.5, 0.2, 0.0), (0.65, 0.425, 0.3))
CUR_SPEEDS = (0.6, 1.2, 0.9)
CUR_RHO = 1010.0  # the particles' density: their volume is m / rho, not m / rho0


def _current(path: Path, speeds=CUR_SPEEDS, name: str = "current") -> Path:
    s, (lo, hi) = CUR_S, CUR_BOX
    ax = (np.arange(round(1.0 / s)) + 0.5) * s
    ay = (np.arange(round(0.6 / s)) + 0.5) * s
    az = (np.arange(round(CUR_DEPTH / s)) + 0.5) * s
    x = np.stack(np.meshgrid(ax, ay, az, indexing="ij"), axis=-1).reshape(-1, 3)
    x = x[~((x[:, 0] > lo[0]) & (x[:, 0] < hi[0]) & (x[:, 1] > lo[1]) & (x[:, 1] < hi[1]))]
    n = len(x)
    metadata = {
        "scene": {"run": {"name": name}, "fluid": {"spacing": s, "density": 1000.0}},
        "derived": {"r": s / 2, "rho0": 1000.0, "mass": 1000.0 * s**3},
        "surfaces": [
            {"id": 0, "name": "walls", "kind": "walls"},
            {"id": 1, "name": "block", "kind": "structure"},
        ],
        "domain": {
            "min": [0.0, 0.0, 0.0],
            "max": [1.0, 0.6, 0.4],
            "walls": True,
            "wall_faces": ["floor"],
            "periodic": [],
        },
        "grid": {"origin": [-CUR_CELL] * 3, "cell": CUR_CELL, "dims": [19, 12, 9]},
        "time": {"dt": 1e-3, "steps_per_frame": 50, "frame_interval": 0.05, "frames": len(speeds)},
        "particles": n,
        "scene_file": None,
        "gauges": [],
        "wavemakers": [],
        "inflows": [],
        "forces": {"rate": None, "reference": {}},
    }
    meshes = {"block": trimesh.creation.box(bounds=np.array([lo, hi]))}
    z3 = np.zeros((0, 3))
    with RunWriter(path, metadata=RunMetadata.of(metadata), meshes=meshes) as w:
        for k, u in enumerate(speeds):
            v = np.zeros((n, 3))
            v[:, 0] = u
            fluid = FluidState(
                x,
                v,
                np.full(n, CUR_RHO),
                np.zeros(n),
                np.arange(n, dtype=np.int64),
                np.full(n, CUR_RHO * s**3),
            )
            w.write_frame(
                Frame(
                    index=k,
                    time=0.05 * k,
                    fluid=fluid,
                    contacts=ContactLog.empty(),
                    rigid_contacts=RigidContactLog.empty(),
                    colour=None,
                    bodies=BodyStates((), z3, np.zeros((0, 4)), z3, z3),
                    stats=FrameStats(0.05 * k, 50 * k, 1e-3, n, 0, 0.0, u, 0.0),
                )
            )
    return path


@pytest.fixture(scope="module")
def current_run(tmp_path_factory) -> Path:
    return _current(tmp_path_factory.mktemp("current") / "current.mcap")


def test_uniform_current_gives_its_momentum_flux_and_the_fema_drag(current_run, tmp_path) -> None:
    result = analyze(current_run, out_dir=tmp_path / "out", render=False, peak_forces={"block": 41.5})
    maps = result.hazard
    assert maps.raster.shape == (17, 10) and maps.raster.cell == CUR_CELL  # the last column 0.67 wide
    (x0, y0, _), (x1, y1, top) = CUR_BOX
    ex, ey = maps.raster.edges()
    outside = ~((ex[1:, None] > x0) & (ex[:-1, None] < x1) & (ey[None, 1:] > y0) & (ey[None, :-1] < y1))
    u = max(CUR_SPEEDS)
    flux = CUR_DEPTH * u**2
    # 5%, as issue 12 asks; the footprints tile the plan exactly, so the cells outside the building
    # read the depth and speed to float32 rounding (measured 1e-7)
    assert maps.max_depth[outside] == pytest.approx(CUR_DEPTH, rel=0.05)
    assert maps.max_speed[outside] == pytest.approx(u, rel=0.05)
    assert maps.max_momentum_flux[outside] == pytest.approx(flux, rel=0.05)
    assert np.all(maps.arrival_time[outside] == 0) and maps.areas()["inundated"] == 0
    # the bed: the box's top at the cell centres inside it, the floor elsewhere
    xc, yc = maps.raster.centres()
    in_box = ((xc > x0) & (xc < x1))[:, None] & ((yc > y0) & (yc < y1))[None, :]
    assert (
        in_box.sum() == 12
        and np.all(maps.bed[in_box] == pytest.approx(top))
        and np.all(maps.bed[~in_box] == 0)
    )
    # the building: the flow along +x meets its x- face; the strip is the column of cells ending at
    # or before x = 0.5 (x 0.42..0.48) over y 0.18..0.48 (5 cells); B = 0.225 m, its y extent
    (block,) = maps.structures()
    assert block.seaward_face == "x-" and block.flow_direction == pytest.approx((1.0, 0.0), abs=1e-9)
    assert block.strip_cells == 5 and block.width == pytest.approx(y1 - y0, rel=1e-6)
    assert block.max_momentum_flux == pytest.approx(flux, rel=0.05)
    fd = 0.5 * 1000.0 * DRAG_COEFFICIENT * (y1 - y0) * flux  # FEMA P-646 eq. 6-5: 32.4 N
    assert block.drag_force == pytest.approx(fd, rel=0.05) and block.bore_force == pytest.approx(
        1.5 * fd, rel=0.05
    )
    # the same in summary.json and hazard_structures.csv, with rho, Cd and the simulated peak beside it
    h = json.loads(result.files["summary"].read_text())["hazard"]
    s = h["structures"]["block"]
    assert (h["rho"], h["rho_source"], h["drag_coefficient"]) == (1000.0, "derived.rho0", 2.0)
    assert s["drag_force"] == pytest.approx(fd, rel=0.05) and s["simulated_peak_force"] == 41.5
    assert h["area"] == pytest.approx(maps.areas()) and h["area"]["initially_wet"] > maps.area[outside].sum()
    (row,) = csv.DictReader(open(result.files["hazard_structures_csv"]))
    assert row["seaward_face"] == "x-" and float(row["drag_force"]) == pytest.approx(fd, rel=0.05)
    assert float(row["rho"]) == 1000.0 and float(row["drag_coefficient"]) == 2.0
    assert float(row["simulated_peak_force"]) == 41.5
    # hazard.csv: a row per cell, x fastest; hazard.vti: the same arrays
    rows = list(csv.DictReader(open(result.files["hazard_csv"])))
    assert len(rows) == maps.raster.n and float(rows[1]["x"]) == pytest.approx(xc[1])
    assert float(rows[0]["max_momentum_flux"]) == pytest.approx(maps.max_momentum_flux[0, 0])
    import pyvista as pv

    img = pv.read(result.files["hazard_vti"])
    assert img.n_cells == maps.raster.n
    assert np.asarray(img.cell_data["max_depth"]) == pytest.approx(np.ravel(maps.max_depth, order="F"))
    for k in ("depth", "speed", "momentum_flux", "arrival"):
        assert result.files[f"hazard_{k}_png"].stat().st_size > 10_000


def test_structures_csv_leaves_the_peak_empty_without_one(current_run, tmp_path) -> None:
    from tsim.analyze.hazard_files import write_structures_csv

    with RunReader(current_run) as r:
        maps = hazard_maps(r)
    (row,) = csv.DictReader(open(write_structures_csv(maps.structures(), tmp_path / "s.csv")))
    assert row["simulated_peak_force"] == "" and float(row["drag_force"]) > 0


# ---------------------------------------------------------------------- the command line
@pytest.mark.parametrize(
    "value, says",
    [
        ("0", "expected a finite cell size in metres > 0"),
        ("-0.05", "expected a finite cell size in metres > 0"),
        ("nan", "expected a finite cell size in metres > 0"),
        ("inf", "expected a finite cell size in metres > 0"),
        ("1e-5", "more than 1,000,000"),  # 100,000 x 60,000 cells
        ("2", "at most the domain's horizontal extent"),
    ],
)
def test_bad_hazard_cell_is_exit_2_naming_the_option(current_run, tmp_path, capsys, value, says) -> None:
    out = tmp_path / "out"
    assert main(["analyze", str(current_run), "-o", str(out), "--hazard-cell", value, "-q"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "--hazard-cell" in err and says in err, err
    assert not out.exists()  # refused before anything is written


def test_hazard_cell_that_is_not_a_number_is_argparses_exit_2(current_run, tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as e:
        main(["analyze", str(current_run), "-o", str(tmp_path / "o"), "--hazard-cell", "wide"])
    assert e.value.code == EXIT_BAD_INPUT and "--hazard-cell" in capsys.readouterr().err


def test_cli_hazard_cell_sets_the_raster(current_run, tmp_path, capsys) -> None:
    out = tmp_path / "out"
    assert (
        main(["analyze", str(current_run), "-o", str(out), "--hazard-cell", "0.05", "--no-render", "-q"]) == 0
    )
    h = json.loads((out / "summary.json").read_text())["hazard"]
    assert (h["cell"], h["cell_source"], h["shape"]) == (0.05, "option", [20, 12])
    text = capsys.readouterr().out
    assert "hazard maps (20 x 12 cells of 0.05 m" in text and "F_d = " in text


def test_raster_refuses_what_it_cannot_be() -> None:
    with pytest.raises(HazardError, match="--hazard-cell"):
        Raster.for_domain((0, 0, 0), (1, 1, 1), 1e-4, explicit=True)
    # the run's own cell is coarsened instead: the raster stays within MAX_CELLS
    r = Raster.for_domain((0, 0, 0), (1, 1, 1), 1e-4, explicit=False)
    assert r.n <= 1_000_000 and r.cell > 1e-3
    with pytest.raises(HazardError, match="not a box"):
        Raster.for_domain((0, 0, 0), (0, 1, 1), 0.1, explicit=True)


def test_bed_is_the_highest_solid_at_each_cell_centre() -> None:
    from tsim.analyze.raster import bed_heights
    from tsim.record.reader import RecordedSurface
    from tsim.sim.state import SurfaceKind

    # a tilted plane (two triangles) over part of a 1 m x 1 m domain, a box standing on it, and a
    # body (it moves: not bed); the floor at z = -0.1
    plane = trimesh.Trimesh(
        vertices=[[0.2, 0.1, 0.0], [0.8, 0.1, 0.0], [0.8, 0.9, 0.0], [0.2, 0.9, 0.0]],
        faces=[[0, 1, 2], [0, 2, 3]],
    )
    plane.vertices[:, 2] = 0.1 + 0.2 * plane.vertices[:, 0] + 0.05 * plane.vertices[:, 1]
    box = trimesh.creation.box(bounds=[[0.5, 0.5, 0.0], [0.7, 0.6, 0.4]])
    body = trimesh.creation.box(bounds=[[0.0, 0.0, 0.0], [1.0, 1.0, 2.0]])
    surfaces = (
        RecordedSurface(0, "terrain", SurfaceKind.TERRAIN),
        RecordedSurface(1, "box", SurfaceKind.STRUCTURE),
        RecordedSurface(2, "crate", SurfaceKind.BODY),
    )
    r = Raster.for_domain((0, 0, -0.1), (1, 1, 1), 0.03, explicit=True)
    bed = bed_heights(r, {"terrain": plane, "box": box, "crate": body}, surfaces)
    xc, yc = np.meshgrid(*r.centres(), indexing="ij")
    on_plane = (xc >= 0.2) & (xc <= 0.8) & (yc >= 0.1) & (yc <= 0.9)
    in_box = (xc >= 0.5) & (xc <= 0.7) & (yc >= 0.5) & (yc <= 0.6)
    want = np.where(on_plane, 0.1 + 0.2 * xc + 0.05 * yc, -0.1)
    want = np.where(in_box, 0.4, want)
    # the barycentric interpolation of a plane is the plane, to round-off
    assert bed == pytest.approx(want, abs=1e-12)


# ---------------------------------------------------------------------- compare
def test_compare_writes_hazard_difference_maps(current_run, tmp_path, capsys) -> None:
    # B: the same current at half the speed: the same depth, a quarter of the momentum flux
    slow = _current(tmp_path / "slow.mcap", speeds=tuple(u / 2 for u in CUR_SPEEDS), name="slow")
    out = tmp_path / "cmp"
    assert main(["compare", str(current_run), str(slow), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    h = json.loads((out / "compare.json").read_text())["hazard"]
    assert h["written"] and h["cell"] == CUR_CELL
    flux = CUR_DEPTH * max(CUR_SPEEDS) ** 2
    s = h["structures"]["block"]
    assert s["max_momentum_flux"]["a"] == pytest.approx(flux, rel=0.05)
    assert s["max_momentum_flux"]["b"] == pytest.approx(flux / 4, rel=0.05)
    assert s["max_momentum_flux"]["change_percent"] == pytest.approx(-75, abs=0.1)
    assert s["max_depth"]["change"] == pytest.approx(0, abs=1e-6)
    assert h["area"]["inundated"] == {"a": 0.0, "b": 0.0, "change": 0.0}
    assert "hazard maps on 17 x 10 cells" in text and "block" in text
    import pyvista as pv

    img = pv.read(out / "hazard_compare.vti")
    d = np.asarray(img.cell_data["difference_max_momentum_flux"])
    a = np.asarray(img.cell_data["a_max_momentum_flux"])
    assert d == pytest.approx(np.asarray(img.cell_data["b_max_momentum_flux"]) - a)
    assert d.min() == pytest.approx(-0.75 * flux, rel=0.05) and d.max() <= 1e-9
    assert np.asarray(img.cell_data["difference_max_depth"]) == pytest.approx(0, abs=1e-6)
    for png in ("hazard_depth.png", "hazard_momentum_flux.png"):
        assert (out / png).stat().st_size > 10_000


def test_compare_of_runs_on_different_domains_says_why(current_run, dam_run, tmp_path) -> None:
    import io

    _, result = C.compare(current_run, dam_run, tmp_path, err=io.StringIO())
    h = result["hazard"]
    assert not h["written"] and "domains differ" in h["reason"], h
    assert "A's domain is x 0..1, y 0..0.6" in h["reason"] and "B's x 0..1, y 0..0.1" in h["reason"]
    assert not (tmp_path / "hazard_compare.vti").exists()
    assert result["surfaces"]  # the impulse comparison is still made


def test_compare_with_a_bad_hazard_cell_is_exit_2_before_writing(current_run, tmp_path, capsys) -> None:
    out = tmp_path / "cmp"
    for value in ("0", "1e-5"):  # not a size; too fine for the shared 1 m x 0.6 m domain
        rc = main(["compare", str(current_run), str(current_run), "-o", str(out), "--hazard-cell", value])
        assert rc == EXIT_BAD_INPUT and "--hazard-cell" in capsys.readouterr().err
        assert not out.exists()


# ---------------------------------------------------------------------- runup
SLOPE = 1 / 3  # the beach: z = (x - 0.6) / 3 from x = 0.6 m to 1.5 m


def _beach(tmp_path: Path) -> Path:
    """An open heightfield: flat at z = 0 for x < 0.6 m, then a 1:3 plane beach to x = 1.5 m."""
    xs, ys = np.linspace(0.0, 1.5, 31), np.array([0.0, 0.1])
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    z = np.maximum(gx - 0.6, 0.0) * SLOPE
    v = np.column_stack([gx.ravel(), gy.ravel(), z.ravel()])
    faces = []
    for i in range(len(xs) - 1):
        a, b, c, d = 2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3
        faces += [[a, c, b], [b, c, d]]
    path = tmp_path / "beach.stl"
    trimesh.Trimesh(v, np.array(faces), process=False).export(path)
    return path


def _beach_run(
    tmp_path: Path, name: str, velocity: float, terrain: dict | None = None, run: dict | None = None
) -> tuple[Path, float]:
    """Water 0.08 m deep at `velocity` towards the beach (the mesh beach, or `terrain`; `run`:
    more [run] keys), recorded."""
    depth = 0.08  # m of water, its top the still-water level
    tables = scene_tables(
        name,
        duration=0.8,
        fps=25,
        spacing=0.02,
        domain=((0, 0, 0), (1.5, 0.1, 0.5)),
        water=[{"min": [0, 0, 0], "max": [0.6, 0.1, depth], "velocity": [velocity, 0, 0]}],
        terrain=terrain or {"mesh": str(_beach(tmp_path)), "dock": False},
    )
    tables["run"].update(run or {})
    return _record(tables, tmp_path / f"{name}.mcap"), depth


def test_still_water_on_a_beach_runs_up_nothing(tmp_path: Path) -> None:
    # water at rest against the beach: its edge stays at the still-water level. The edge cell
    # is the highest wet one: wet means more than half a spacing deep (0.01 m), so the edge
    # reads up to that, plus one cell's rise on the slope (0.0398 m / 3), below the level
    # (measured -0.0213 m, the bound -0.0233 m)
    path, depth = _beach_run(tmp_path, "still", 0.0)
    with RunReader(path) as r:
        maps = hazard_maps(r)
    run = maps.runup()
    assert run["still_water"] == depth and run["still_water_source"].startswith("the top")
    # the one volume at rest, but it stops at the beach's toe: the beach up to its top (x = 0.6 to
    # 0.84 m) starts dry, water at rest at 0.08 m would cover it, so 0.08 m is a guess (the water
    # spills up the wedge, about 1/5 of its volume, and settles lower) and said so
    assert (
        run["still_water_basis"] == "guessed"
        and "not water at rest at one level" in run["still_water_source"]
    )
    slack = maps.wet_threshold + maps.raster.cell * SLOPE
    assert -slack - 1e-9 <= run["max_runup"] <= 0.007  # the settling's ripples: measured 5.2 mm
    assert not run["reached_highest_ground"]
    assert len(maps.shoreline) == maps.frames


def test_a_current_runs_up_the_beach_within_its_energy(tmp_path: Path, capsys) -> None:
    # the same water thrown at the beach at 0.5 m/s climbs it, and not over its top. No higher
    # than the shallow-water bound: the edge of water of depth d and speed u advances at most at
    # u + 2 sqrt(g d) (Ritter's front of a release onto a dry bed), whose kinetic energy lifts it
    # (u + 2 sqrt(g d))^2 / (2 g) = 0.26 m; higher than the water's own kinetic energy alone,
    # u^2 / (2 g) = 0.013 m, the rest of the column pushing its front (measured 0.032 m)
    u = 0.5
    path, depth = _beach_run(tmp_path, "current", u)
    with RunReader(path) as r:
        maps = hazard_maps(r)
    run = maps.runup()
    assert not run["reached_highest_ground"], run
    tip = u + 2 * math.sqrt(G * depth)
    assert u**2 / (2 * G) < run["max_runup"] <= tip**2 / (2 * G), run
    # the edge's elevation is the ground's at its cell, on the beach (the STL's float32 vertices)
    assert run["elevation"] == pytest.approx((run["x"] - 0.6) * SLOPE, abs=1e-6)
    out = tmp_path / "out"
    assert main(["analyze", str(path), "-o", str(out), "--no-render", "-q"]) == 0
    rows = list(csv.DictReader((out / "runup.csv").open()))
    assert len(rows) == maps.frames and max(float(x["runup"]) for x in rows) == run["max_runup"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["hazard"]["runup"]["max_runup"] == run["max_runup"]
    # the one volume moves: its top is a guess at the level, and the printout says so
    assert summary["hazard"]["runup"]["still_water_basis"] == "guessed"
    printed = capsys.readouterr().out
    assert "runup: the water's edge reached" in printed and "m, guessed: no [[water]] volume" in printed


def test_a_dem_of_the_beach_runs_up_as_the_mesh_beach(tmp_path: Path) -> None:
    # the same beach as a GeoTIFF in prototype metres on a UTM-like grid at 1:50 ([run]
    # model_scale = 50, so the raster is scaled by 1/50), its cell centres the mesh's vertices
    # (a window from the first centre to the last): the terrain is the same plane (to the
    # float32 elevations' rounding), and the same current runs up it to the same height. Equal
    # to 2 mm: the DEM's solid is closed (sides and a base below the floor) where the mesh is an
    # open sheet, which moves the wall-adjacent particles' neighbours slightly; the run is
    # otherwise the same (measured: both 0.0318 m, the edge in the same cell)
    import rasterio
    from rasterio.transform import Affine

    n, cell = 50, 0.05  # the model's vertex pitch along x, m (the mesh's 31 vertices over 1.5 m)
    X0, Y0 = 500000.0, 4100000.0
    xs = np.linspace(0.0, 1.5, 31)
    z = (np.maximum(xs - 0.6, 0.0) * SLOPE * n).astype(np.float32)
    grid = np.tile(z, (2, 1))  # two rows, y = 0 and 0.1 m in the model
    dx, dy = cell * n, 0.1 * n
    transform = Affine(dx, 0.0, X0 - dx / 2, 0.0, -dy, Y0 + 2 * dy - dy / 2)
    tif = tmp_path / "beach.tif"
    with rasterio.open(
        tif, "w", driver="GTiff", width=31, height=2, count=1, dtype="float32", transform=transform,
        crs="EPSG:32633",
    ) as ds:  # fmt: skip
        ds.write(grid, 1)
    u = 0.5
    runs = {}
    for name, terrain, run in (
        ("mesh", None, None),
        ("dem", {"dem": str(tif), "window": [X0, Y0, X0 + 1.5 * n, Y0 + 0.1 * n]}, {"model_scale": n}),
    ):
        path, _ = _beach_run(tmp_path, name, u, terrain, run)
        with RunReader(path) as r:
            mesh = r.meshes()["terrain"]
            runs[name] = (hazard_maps(r).runup(), mesh)
    xy = np.column_stack([np.linspace(0.01, 1.49, 60), np.full(60, 0.05)])
    heights = {}
    for name, (_, mesh) in runs.items():
        loc, ray, _ = mesh.ray.intersects_location(
            np.column_stack([xy, np.full(60, 1.0)]), np.tile([0.0, 0.0, -1.0], (60, 1)), multiple_hits=False
        )
        h = np.full(60, np.nan)
        h[ray] = loc[:, 2]
        heights[name] = h
    # the same plane: float32 elevations (up to 22.5 m) round by 1e-6 m, 2e-8 m at 1:50
    np.testing.assert_allclose(heights["dem"], heights["mesh"], atol=1e-6)
    a, b = runs["mesh"][0], runs["dem"][0]
    # the same run up to the flow's chaos: the two grounds differ by round-off, and at 4 particles
    # of depth the swash's tip is a particle or two, so its highest wet cell moves by up to about a
    # spacing between such runs (measured 45.0 and 58.3 mm; within the 2 mm this asserted before
    # the continuity density's floor, when the tip's thinned particles counted up to five times
    # their volume, so that the tip read deeper, and wet, more evenly)
    assert b["max_runup"] == pytest.approx(a["max_runup"], abs=0.02), (a, b)
    assert b["max_runup"] > u**2 / (2 * G)  # and it did climb (as the mesh's, above)
