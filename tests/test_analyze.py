"""tsim analyze: free surface, heatmap, histogram, summary, VTK series and parquet against the raw log.

One small recording (~1k particles, a wall and a floating crate, 8 frames, one numba thread:
on a busy 2-core machine several threads wait on each other far longer than they compute) is
analysed once; the raw MCAP messages are decoded here with mcap's own reader, not RunReader.
"""

import csv
import json
import math
import warnings
from pathlib import Path

import duckdb
import numba
import numpy as np
import pytest
import pyvista as pv
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from scenes import crate_run
from scipy.spatial import cKDTree
from skimage import measure

from tsim.analyze.figure import FramePicker
from tsim.analyze.heatmap import accumulate_heatmap, heatmap_range, shown_heatmap
from tsim.analyze.pipeline import PARQUET_COLUMNS, AnalysisError, analyze
from tsim.analyze.summary import parse_frames, summarize
from tsim.analyze.surface import free_surface
from tsim.cli import EXIT_BAD_INPUT, main
from tsim.record import topics as T
from tsim.record.reader import RecordedSurface, RecordingWarning, RunReader
from tsim.record.recorder import record
from tsim.sim.scene import parse_scene
from tsim.sim.state import ColourField, SurfaceKind

FRAMES = 8
# the water thrown at 1.5 m/s, so that the crate and the wall are both hit within the 8 frames
# (the crate strikes the wall from frame 4: debris impact); a level gauge in the tank and a
# pressure sensor on the wall's seaward face
TABLES = {
    **crate_run("ana", wall_x=(0.45, 0.5), velocity=(1.5, 0, 0)),
    "gauge": [{"name": "G1", "at": [0.2, 0.1]}, {"name": "P1", "at": [0.45, 0.1, 0.05]}],
}
_TYPES = {5: "<u4", 6: "<i4", 7: "<f4", 8: "<f8"}


@pytest.fixture(scope="module", autouse=True)
def _restore_numba_threads():
    n = numba.get_num_threads()
    yield
    numba.set_num_threads(n)


@pytest.fixture(scope="module")
def mcap(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ana") / "ana.mcap"
    result = record(parse_scene(TABLES), out=out, rerun="off", frames=FRAMES, threads=1, progress=False)
    assert result.status == "complete" and result.frames == FRAMES
    return out


@pytest.fixture(scope="module")
def analysed(mcap, tmp_path_factory):
    out = tmp_path_factory.mktemp("out") / "ana"
    return analyze(mcap, out_dir=out, render=True)


def _raw(path: Path):
    """Per frame from mcap's own reader: (t from /stats, the /contacts records as a structured array)."""
    factory, decoders, contacts, stats = DecoderFactory(), {}, {}, {}
    with open(path, "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages(topics=[T.CONTACTS, T.STATS]):
            if channel.topic == T.STATS:
                stats[msg.log_time] = json.loads(msg.data)
                continue
            if channel.id not in decoders:
                decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
            cloud = decoders[channel.id](msg.data)
            dt = np.dtype(
                {
                    "names": [fl.name for fl in cloud.fields],
                    "formats": [_TYPES[fl.type] for fl in cloud.fields],
                    "offsets": [fl.offset for fl in cloud.fields],
                    "itemsize": max(cloud.point_stride, 1),
                }
            )
            contacts[msg.log_time] = np.frombuffer(cloud.data, dtype=dt)
    return [(stats[k]["t"], stats[k], contacts[k]) for k in sorted(stats)]


def _surfaces(path: Path) -> dict[str, int]:
    with RunReader(path) as r:
        return {s.name: s.id for s in r.surfaces}


# ---------------------------------------------------------------------- free surface
# The oracle: scikit-image's marching cubes (Lewiner et al. 2003), another implementation of the
# same iso-surface. Both put one vertex on every grid edge the field crosses, by linear
# interpolation of the same float32 values, so the vertex sets coincide but for float32 rounding
# of the positions (< 1 m: 6e-8 m a ulp; measured up to 6e-7 h). The triangles of a cell may
# split its polygon along another diagonal: areas and volumes then differ by the fold of those
# quads (measured up to 4e-5 of the area over the recorded frames; none on the sphere).
ORACLE_VERTEX = 1e-5  # of the node spacing
ORACLE_MEASURE = 1e-3  # relative, of the area and the enclosed volume


def _assert_same_surface_as_skimage(colour: ColourField, surf: pv.PolyData, iso: float = 0.5) -> pv.PolyData:
    """surf is marching_cubes' iso-surface of the colour field: same vertices and triangle count,
    and the same area. Returns scikit-image's surface, in world coordinates."""
    verts, faces, _, _ = measure.marching_cubes(colour.values, level=iso, spacing=(colour.spacing,) * 3)
    verts = verts + colour.origin
    oracle = pv.PolyData(verts, np.c_[np.full(len(faces), 3), faces].ravel())
    assert (surf.n_points, surf.n_cells) == (oracle.n_points, oracle.n_cells)
    pts = np.asarray(surf.points)
    for a, b in ((pts, verts), (verts, pts)):
        gap, _ = cKDTree(b).query(a)
        assert gap.max() < ORACLE_VERTEX * colour.spacing, gap.max() / colour.spacing
    assert surf.area == pytest.approx(measure.mesh_surface_area(verts, faces), rel=ORACLE_MEASURE)
    return oracle


def test_free_surface_of_a_sphere_has_its_area() -> None:
    # a smooth indicator (tanh over a few nodes) of a sphere of radius R: it crosses 0.5 on r = R
    R, h = 0.3, 0.02
    centre = np.array([0.41, 0.52, 0.47])
    origin = np.array([0.0, 0.0, 0.0])
    n = 48
    g = origin[0] + h * np.arange(n)
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    r = np.sqrt((x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2)
    values = (0.5 * (1 - np.tanh((r - R) / (1.5 * h)))).astype(np.float32)
    surf = free_surface(ColourField(origin=origin, spacing=h, values=values))
    assert surf.n_cells > 1000
    assert surf.area == pytest.approx(4 * math.pi * R**2, rel=0.05)
    # in world coordinates: every vertex on the sphere (to a fraction of a node)
    d = np.linalg.norm(np.asarray(surf.points) - centre, axis=1)
    assert np.abs(d - R).max() < 0.1 * h
    # the iso value is honoured: at 0.2 the sphere is larger
    assert free_surface(ColourField(origin, h, values), iso=0.2).area > surf.area
    # scikit-image's marching cubes on the same field, at both iso values: the same closed
    # surface, enclosing the same volume (the sphere's, to its faceting)
    field = ColourField(origin, h, values)
    oracle = _assert_same_surface_as_skimage(field, surf)
    assert surf.n_open_edges == 0 and oracle.n_open_edges == 0
    assert surf.volume == pytest.approx(oracle.volume, rel=ORACLE_MEASURE)
    assert surf.volume == pytest.approx(4 / 3 * math.pi * R**3, rel=0.01)
    _assert_same_surface_as_skimage(field, free_surface(field, iso=0.2), iso=0.2)
    assert free_surface(None).n_points == 0
    assert free_surface(ColourField(origin, h, np.zeros((4, 4, 4), np.float32))).n_points == 0


def test_free_surface_of_a_recorded_frame(mcap) -> None:
    with RunReader(mcap) as r:
        f = r.frame(0)
        lo, hi = np.array(r.metadata.domain.min), np.array(r.metadata.domain.max)
    s = free_surface(f.colour)
    assert s.n_cells > 0
    b = np.asarray(s.bounds).reshape(3, 2)
    assert np.all(b[:, 0] >= lo - 2 * f.colour.spacing) and np.all(b[:, 1] <= hi + 2 * f.colour.spacing)
    # the initial water column's top (z = 0.25) is in it
    assert b[2, 1] == pytest.approx(0.25, abs=2 * f.colour.spacing)


def test_free_surface_by_skimage_is_vtks_and_faces_the_air() -> None:
    # --surface skimage: scikit-image's marching cubes through analyze/surface.py gives the same
    # triangles as the default's flying edges (vertices to round-off: both interpolate the same
    # edges linearly, in float32: measured 2.2e-6 of a node, asserted 1e-5), and its normals point
    # out of the water as VTK's do
    R, h = 0.3, 0.02
    centre = np.array([0.41, 0.52, 0.47])
    g = h * np.arange(48)
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    r = np.sqrt((x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2)
    field = ColourField(origin=np.zeros(3), spacing=h, values=(0.5 * (1 - np.tanh((r - R) / (1.5 * h)))))
    a, b = free_surface(field), free_surface(field, method="skimage")
    assert (a.n_points, a.n_cells) == (b.n_points, b.n_cells) > (1000, 1000)
    gap, _ = cKDTree(np.asarray(a.points)).query(np.asarray(b.points))
    assert gap.max() < 1e-5 * h
    assert b.area == pytest.approx(a.area, rel=1e-6)
    out = np.asarray(b.points) - centre
    out /= np.linalg.norm(out, axis=1)[:, None]
    assert (b.point_data["Normals"] * out).sum(axis=1).min() > 0.9
    with pytest.raises(ValueError, match="expected one of vtk, skimage"):
        free_surface(field, method="marching")


def test_analyze_with_skimages_surface_and_a_bad_method(mcap, tmp_path: Path) -> None:
    res = analyze(mcap, out_dir=tmp_path / "sk", frames=slice(-1, None), render=False, surface="skimage")
    surf = pv.read(next((tmp_path / "sk" / "vtk").glob("surface_*.vtp")))
    assert surf.n_cells > 0 and res.summary["analysed"]["frames"] == 1
    with pytest.raises(AnalysisError, match="surface method 'nope'"):
        analyze(mcap, out_dir=tmp_path / "bad", surface="nope")
    assert not (tmp_path / "bad").exists()  # refused before anything is written


def test_free_surface_of_every_recorded_frame_is_skimages(mcap) -> None:
    # the recorded fields (a box of nodes longer in x than in y, the surface open at the floor and walls)
    # through VTK's axis order, origin and spacing, against scikit-image's marching cubes
    with RunReader(mcap) as r:
        colours = [f.colour for f in r.frames()]
    assert len(colours) == FRAMES
    for colour in colours:
        surf = free_surface(colour, normals=False)
        assert surf.n_cells > 0
        _assert_same_surface_as_skimage(colour, surf)


# ---------------------------------------------------------------------- heatmap
def test_heatmap_sums_equal_the_logged_totals(mcap, analysed) -> None:
    raw = _raw(mcap)
    ids = _surfaces(mcap)
    recs = np.concatenate([c for _, _, c in raw])
    with RunReader(mcap) as r:
        heat = accumulate_heatmap(r)
        meshes = r.meshes()
    assert set(heat) == {"walls", "wall", "crate"}
    for name, d in heat.items():
        m = recs["surface"] == ids[name]
        assert m.sum() > 0, name  # every surface was hit: the test means something
        want = np.stack([recs["jx"][m], recs["jy"][m], recs["jz"][m]], axis=1).sum(axis=0)
        np.testing.assert_allclose(d.total, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())
        assert d.records.sum() == m.sum()
        assert d.count.sum() == recs["count"][m].sum()
        assert d.abs_impulse.sum() == pytest.approx(recs["j"][m].sum(), rel=1e-9)
        assert np.all(d.peak <= d.abs_impulse * (1 + 1e-12))
        assert np.all(d.cum_impulse <= d.abs_impulse * (1 + 1e-12))
        if name != "walls":
            assert d.n_faces == len(meshes[name].faces)
    # heatmap.vtp carries the same sums per surface, as cell data on the placed meshes
    vtp = pv.read(analysed.files["heatmap_vtp"])
    for name, d in heat.items():
        m = vtp.cell_data["surface_id"] == ids[name]
        np.testing.assert_allclose(vtp.cell_data["impulse"][m].sum(axis=0), d.total, rtol=1e-9)
        np.testing.assert_allclose(vtp.cell_data["cum_impulse"][m], d.cum_impulse, rtol=1e-12)
    # the crate sits at its last pose: its faces enclose the last frame's body position
    with RunReader(mcap) as r:
        pos = r.frame(-1).bodies.position[0]
    crate = vtp.extract_cells(np.flatnonzero(vtp.cell_data["surface_id"] == ids["crate"]))
    assert np.allclose(np.asarray(crate.points).mean(axis=0), pos, atol=0.01)


def test_heatmap_per_area_is_the_impulse_over_the_face_area(analysed) -> None:
    # impulse_per_area is what the pictures show: |sum J| of a face over its area, so that the
    # terrain's large triangles and a building's small ones compare as pressure impulse
    vtp = pv.read(analysed.files["heatmap_vtp"])
    area = np.asarray(vtp.compute_cell_sizes(length=False, area=True, volume=False).cell_data["Area"])
    assert np.all(area > 0)
    np.testing.assert_allclose(
        np.asarray(vtp.cell_data["impulse_per_area"]) * area,
        np.asarray(vtp.cell_data["cum_impulse"]),
        rtol=1e-9,
        atol=1e-15,
    )
    lo, hi = heatmap_range([vtp])
    assert hi == pytest.approx(
        np.percentile(vtp.cell_data["impulse_per_area"][vtp.cell_data["impulse_per_area"] > 0], 99.9)
    )
    assert lo >= hi * 1e-3 * (1 - 1e-12)


def test_an_open_wall_face_has_no_tiles() -> None:
    from tsim.analyze.heatmap import WallTiles

    full = WallTiles((0, 0, 0), (1, 0.5, 0.5), 0.1)
    open_x = WallTiles((0, 0, 0), (1, 0.5, 0.5), 0.1, faces=("x-", "y-", "y+", "floor"))
    assert full.shape[1] == (5, 5) and open_x.shape[1] == (0, 0)
    assert open_x.n_tiles == full.n_tiles - 25
    v, quads = open_x.mesh()
    assert len(quads) == open_x.n_tiles
    assert not np.any(np.all(v[quads][:, :, 0] == 1.0, axis=1))  # no quad on the plane x = 1
    # a record on the floor goes to the same tile whatever the open faces
    pt = np.array([[0.55, 0.25, 0.0]])
    assert open_x.face[open_x.tile(np.array([4]), pt)[0]] == 4


def test_a_seabed_on_the_floor_shows_whichever_took_the_load() -> None:
    # a terrain square lying on the floor (z = 0), of which one triangle took impulse, over a
    # floor tile that took some too: the untouched terrain triangle is left out, the touched one
    # stays, the floor tile stays but is drawn below the terrain; the near walls are left out
    walls, terrain = (
        RecordedSurface(0, "walls", SurfaceKind.WALLS),
        RecordedSurface(1, "terrain", SurfaceKind.TERRAIN),
    )
    pts = np.array(
        [
            [0, 0, 0],
            [1, 0, 0],
            [1, 1, 0],
            [0, 1, 0],  # terrain
            [0, 0, 0],
            [1, 0, 0],
            [1, 1, 0],
            [0, 1, 0],  # floor tile
            [0, 0, 0],
            [0, 1, 0],
            [0, 1, 1],
            [0, 0, 1],
        ],
        dtype=float,
    )  # the x- wall
    faces = np.array([3, 0, 1, 2, 3, 0, 2, 3, 4, 4, 5, 6, 7, 4, 8, 9, 10, 11])
    mesh = pv.PolyData(pts, faces)
    mesh.cell_data["surface_id"] = np.array([1, 1, 0, 0], dtype=np.int32)
    mesh.cell_data["face"] = np.array([0, 1, 4, 0], dtype=np.int32)
    mesh.cell_data["cum_impulse"] = np.array([2.0, 0.0, 1.0, 1.0])
    shown = shown_heatmap(mesh, (walls, terrain))
    kept = sorted(zip(shown.cell_data["surface_id"].tolist(), shown.cell_data["face"].tolist(), strict=True))
    assert kept == [(0, 4), (1, 0)]
    floor = shown.extract_cells(np.flatnonzero(shown.cell_data["surface_id"] == 0))
    ground = shown.extract_cells(np.flatnonzero(shown.cell_data["surface_id"] == 1))
    assert floor.bounds[5] < ground.bounds[4] == 0.0
    # without a terrain the floor is drawn where it is
    only_walls = shown_heatmap(mesh, (walls,))
    assert only_walls.n_cells == 3 and only_walls.bounds[4] == 0.0


def test_overview_shows_the_frame_the_solids_took_the_most(mcap, analysed) -> None:
    # overview.png (the paper's Fig. 2) shows, by default, the frame in which the structures and
    # bodies (here the wall and the crate) took the largest impulse, sum of |sum J| per surface
    with RunReader(mcap) as r:
        surfaces, frames = r.surfaces, list(r.frames())
    ids = {s.name: s.id for s in surfaces}

    def solids(f) -> float:
        c = f.contacts
        return sum(
            float(np.linalg.norm(c.impulse[c.surface == ids[n]].sum(axis=0))) for n in ("wall", "crate")
        )

    picker = FramePicker(surfaces)
    for f in frames:
        picker.add(f, None)
    want = max(frames, key=solids)
    assert solids(want) > 0
    assert picker.best[1] == want.index
    chosen = FramePicker(surfaces, index=2)
    for f in frames:
        chosen.add(f, None)
    assert chosen.best[1] == 2
    png = analysed.files["overview_png"]
    img = matplotlib_image().imread(png)
    assert img.shape[1] > img.shape[0] > 300  # the 3D view beside the histogram
    assert img[..., :3].std() > 0.05  # not a blank canvas


def matplotlib_image():
    import matplotlib.image

    return matplotlib.image


def test_figure_frame_option_and_a_frame_not_analysed(mcap, tmp_path: Path, capsys) -> None:
    assert main(["analyze", str(mcap), "-o", str(tmp_path / "a"), "-q", "--figure-frame", "3"]) == 0
    assert (tmp_path / "a" / "overview.png").stat().st_size > 10_000
    capsys.readouterr()
    assert (
        main(
            ["analyze", str(mcap), "-o", str(tmp_path / "b"), "-q", "--frames", "0:2", "--figure-frame", "5"]
        )
        == 0
    )
    assert "overview.png not rendered: frame 5 is not among the analysed frames" in capsys.readouterr().err
    assert not (tmp_path / "b" / "overview.png").exists()


# ---------------------------------------------------------------------- VTK series
def test_every_pvd_reads_back_with_the_frame_times(mcap, analysed) -> None:
    raw = _raw(mcap)
    times = [t for t, _, _ in raw]
    vtk_dir = analysed.out_dir / "vtk"
    for series in ("particles", "contacts", "colour", "surface"):
        reader = pv.get_reader(vtk_dir / f"{series}.pvd")
        assert reader.time_values == times, series
        reader.set_active_time_value(times[-1])
        mesh = reader.read()
        block = mesh[0] if isinstance(mesh, pv.MultiBlock) else mesh
        assert block.n_points > 0, series
    last_t, last_stats, last_contacts = raw[-1]
    p = pv.read(vtk_dir / f"particles_{FRAMES - 1:05d}.vtp")
    assert p.n_points == last_stats["particles"] and p.n_cells == p.n_points  # vertex cells
    assert set(p.point_data.keys()) >= {"velocity", "speed", "rho", "p", "id"}
    c = pv.read(vtk_dir / f"contacts_{FRAMES - 1:05d}.vtp")
    assert c.n_points == last_contacts.size
    np.testing.assert_allclose(c.point_data["impulse"][:, 0], last_contacts["jx"])
    assert set(c.point_data.keys()) >= {
        "impulse",
        "impulse_magnitude",
        "normal",
        "surface_id",
        "face",
        "t",
        "count",
    }
    # appended binary, no base64, LZ4 blocks (what write_vtk chose; the reads above decoded them)
    head = (vtk_dir / f"colour_{FRAMES - 1:05d}.vti").read_bytes()[:2000]
    assert b'format="appended"' in head and b'encoding="raw"' in head
    assert b'compressor="vtkLZ4DataCompressor"' in head


# ---------------------------------------------------------------------- summary, histogram, parquet
def test_summary_agrees_with_the_raw_messages(mcap, analysed) -> None:
    raw = _raw(mcap)
    ids = _surfaces(mcap)
    summary = json.loads(analysed.files["summary"].read_text())
    assert summary == json.loads(json.dumps(analysed.summary))
    with RunReader(mcap) as r:
        interval = r.metadata.time.frame_interval
        initial = r.metadata.particles
    assert summary["name"] == "ana" and summary["frames"] == FRAMES
    assert summary["analysed"]["frames"] == FRAMES and summary["analysed"]["range"] == ":"
    assert summary["duration"] == pytest.approx(raw[-1][0] - raw[0][0], abs=1e-9)
    assert summary["initial_particles"] == initial
    assert summary["particles_lost"] == raw[-1][1]["lost"]
    assert summary["warnings"] == []
    for name, sid in ids.items():
        s = summary["surfaces"][name]
        per_frame = []
        for t, _, c in raw:
            m = c["surface"] == sid
            per_frame.append((t, np.array([c["jx"][m].sum(), c["jy"][m].sum(), c["jz"][m].sum()]), c[m]))
        total = sum(j for _, j, _ in per_frame)
        np.testing.assert_allclose(s["impulse"], total, rtol=1e-9, atol=1e-15)
        assert s["impulse_magnitude"] == pytest.approx(np.linalg.norm(total), rel=1e-9)
        forces = [np.linalg.norm(j) / interval for _, j, _ in per_frame]
        k = int(np.argmax(forces))
        assert s["peak_force"] == pytest.approx(forces[k], rel=1e-9)
        assert s["peak_force_time"] == pytest.approx(per_frame[k][0], abs=1e-9)
        recs = np.concatenate([c for _, _, c in per_frame])
        assert s["records"] == recs.size > 0
        assert s["contacts"] == int(recs["count"].sum())
        assert s["sum_abs_impulse"] == pytest.approx(recs["j"].sum(), rel=1e-9)
        assert s["first_contact_time"] == pytest.approx(recs["t"][recs["count"] > 0].min(), abs=1e-12)
    # summarize() alone gives the same figures
    with RunReader(mcap) as r:
        alone = summarize(r)
    assert alone["surfaces"] == summary["surfaces"]


def test_histogram_counts_every_record_per_surface(mcap, analysed) -> None:
    raw = _raw(mcap)
    ids = _surfaces(mcap)
    recs = np.concatenate([c for _, _, c in raw])
    lines = analysed.files["histogram_csv"].read_text().splitlines()
    header = lines[0].split(",")
    assert header == ["bin_lo", "bin_hi", *ids]
    rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    lo, hi = rows[:, 0], rows[:, 1]
    assert np.all(lo < hi) and np.allclose(lo[1:], hi[:-1], rtol=1e-5)
    inner = (lo > 0) & np.isfinite(hi)
    assert np.allclose(np.log10(hi[inner] / lo[inner]), 0.2, atol=1e-4)  # log-spaced, 5 per decade
    for i, (name, sid) in enumerate(ids.items()):
        m = recs["surface"] == sid
        assert rows[:, 2 + i].sum() == m.sum(), name
        # and each record is in the bin that holds its |J|
        j = np.linalg.norm(np.stack([recs["jx"][m], recs["jy"][m], recs["jz"][m]], axis=1), axis=1)
        big = j >= lo[inner][0]
        b = np.searchsorted(hi, j[big], side="right")
        assert np.array_equal(np.bincount(b, minlength=len(rows))[inner], rows[inner, 2 + i])
    assert analysed.files["histogram_png"].stat().st_size > 10_000
    assert analysed.files["heatmap_png"].stat().st_size > 10_000


def test_parquet_holds_the_whole_log(mcap, analysed) -> None:
    raw = _raw(mcap)
    recs = np.concatenate([c for _, _, c in raw])
    con = duckdb.connect()
    path = str(analysed.files["parquet"])
    cols = [r[0] for r in con.execute(f"DESCRIBE SELECT * FROM '{path}'").fetchall()]
    assert cols == list(PARQUET_COLUMNS)
    n, jx, cnt = con.execute(f"SELECT count(*), sum(jx), sum(count) FROM '{path}'").fetchone()
    assert n == recs.size and cnt == recs["count"].sum()
    assert jx == pytest.approx(recs["jx"].sum(), rel=1e-9)
    names = dict(con.execute(f"SELECT DISTINCT surface_id, surface FROM '{path}'").fetchall())
    assert {v: k for k, v in names.items()} == {k: v for k, v in _surfaces(mcap).items() if v in names}
    frames = [r[0] for r in con.execute(f"SELECT frame FROM '{path}'").fetchall()]
    assert frames == sorted(frames)  # in log order
    assert not list(analysed.out_dir.glob("*.duckdb*"))  # the temporary database is gone


# ---------------------------------------------------------------------- force history, gauges
def _csv_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _floats(rows: list[dict[str, str]], *keys: str) -> np.ndarray:
    """The columns as floats, an empty cell as NaN."""
    return np.array([[float(r[k]) if r[k] != "" else math.nan for k in keys] for r in rows]).reshape(
        -1, len(keys)
    )


def _rigid_totals(mcap: Path) -> dict[str, np.ndarray]:
    """Per surface name, the impulse the rigid-contact log puts on it: +J on body a, -J on b."""
    with RunReader(mcap) as r:
        names = {s.id: s.name for s in r.surfaces}
        out = {n: np.zeros(3) for n in names.values()}
        for f in r.frames():
            rc = f.rigid_contacts
            for a, b, j in zip(rc.body_a, rc.body_b, rc.impulse, strict=True):
                out[names[int(a)]] += j
                out[names[int(b)]] -= j
    return out


def test_forces_csv_integrates_to_the_impulse_logs(mcap, analysed) -> None:
    rows = _csv_rows(analysed.files["forces_csv"])
    assert list(rows[0]) == [
        "t", "duration", "surface", "kind", "fx", "fy", "fz", "f", "mx", "my", "mz",
        "contact_fx", "contact_fy", "contact_fz", "contact_f",
    ]  # fmt: skip
    ids = _surfaces(mcap)
    raw = _raw(mcap)
    rigid = _rigid_totals(mcap)
    with RunReader(mcap) as r:
        samples = sum(f.forces.n for f in r.frames())
    assert len(rows) == samples * len(ids) and samples > FRAMES  # every step, every surface
    assert {(r["surface"], r["kind"]) for r in rows} == {
        ("walls", "walls"),
        ("wall", "structure"),
        ("crate", "body"),
    }
    for name, sid in ids.items():
        mine = [r for r in rows if r["surface"] == name]
        d = _floats(mine, "duration")
        f = _floats(mine, "fx", "fy", "fz")
        c = _floats(mine, "contact_fx", "contact_fy", "contact_fz")
        logged = sum(
            np.array([cc["jx"][m].sum(), cc["jy"][m].sum(), cc["jz"][m].sum()])
            for _, _, cc in raw
            for m in [cc["surface"] == sid]
        )
        # sum F dt is the impulse log's total to round-off: each sample is an impulse over its
        # duration (float64, written in full by repr), multiplied back here; 1e-9 of the sum of
        # |F| dt is many orders above the round-off of a few hundred samples and below any
        # lost step (one step's impulse is ~1e-2 of the total)
        scale = (np.linalg.norm(f, axis=1) * d[:, 0]).sum()
        assert scale > 0, name
        np.testing.assert_allclose((f * d).sum(axis=0), logged, rtol=0, atol=1e-9 * scale)
        # and the contact force integrates to the rigid-contact log (the same round-off)
        cscale = (np.linalg.norm(c, axis=1) * d[:, 0]).sum()
        np.testing.assert_allclose((c * d).sum(axis=0), rigid[name], rtol=0, atol=1e-9 * cscale + 1e-15)
        assert np.allclose(_floats(mine, "f")[:, 0], np.linalg.norm(f, axis=1), rtol=1e-12)
    # the crate strikes the wall: the wall takes a contact force towards +x, the crate its opposite
    wall = _floats([r for r in rows if r["surface"] == "wall"], "contact_fx")[:, 0]
    assert wall.max() > 10.0 and rigid["wall"][0] > 0 > rigid["crate"][0]
    check = analysed.summary["force_history"]["impulse_check"]
    assert check["ok"] and check["max_fluid_error"] < 1e-12 and check["max_contact_error"] < 1e-12


def test_summary_peak_is_the_force_history_max_and_above_the_frame_mean(mcap, analysed) -> None:
    rows = _csv_rows(analysed.files["forces_csv"])
    summary = analysed.summary
    hist = summary["force_history"]
    assert hist["recorded"] and hist["rate"] is None and hist["resolution"] == "every step"
    assert "every step" in hist["note"]
    for name, s in summary["surfaces"].items():
        mine = [r for r in rows if r["surface"] == name]
        t = _floats(mine, "t")[:, 0]
        f = _floats(mine, "fx", "fy", "fz")
        c = _floats(mine, "contact_fx", "contact_fy", "contact_fz")
        h = s["force_history"]
        for key, v in (
            ("peak_force", np.linalg.norm(f + c, axis=1)),
            ("peak_fluid_force", np.linalg.norm(f, axis=1)),
            ("peak_contact_force", np.linalg.norm(c, axis=1)),
            ("peak_horizontal_force", np.linalg.norm((f + c)[:, :2], axis=1)),
            ("peak_horizontal_fluid_force", np.linalg.norm(f[:, :2], axis=1)),
        ):
            k = int(np.argmax(v))
            # the same float64 arithmetic on the same numbers (the CSV's repr reads back to the bit)
            assert h[key] == pytest.approx(v[k], rel=1e-12), (name, key)
            assert h[f"{key}_time"] == pytest.approx(t[k], abs=1e-12), (name, key)
        # a frame's mean force is the duration-weighted mean of its samples: never above their
        # peak (1e-12: the two sums' round-off)
        assert h["peak_fluid_force"] >= s["peak_force"] * (1 - 1e-12) > 0, name
    wall = summary["surfaces"]["wall"]["force_history"]
    # the crate's impact: the wall's peak with the contact force is well above the water's alone
    assert wall["peak_contact_force"] > 10.0
    assert wall["peak_force"] > wall["peak_fluid_force"] * 1.05
    assert wall["peak_force"] > summary["surfaces"]["wall"]["peak_force"] * 1.5  # the frame mean smooths it
    # beside the FEMA drag estimate of the hazard maps: the water's own peak horizontal force
    fema = summary["hazard"]["structures"]["wall"]
    assert fema["simulated_peak_force"] == wall["peak_horizontal_fluid_force"] > 0


def test_gauges_csv_and_the_plots(mcap, analysed) -> None:
    rows = _csv_rows(analysed.files["gauges_csv"])
    assert list(rows[0]) == [
        "t", "gauge", "kind", "level", "depth", "pressure", "ux", "uy", "uz", "speed", "momentum_flux", "wet",
    ]  # fmt: skip
    with RunReader(mcap) as r:
        logs = [f.gauges for f in r.frames()]
    assert len(rows) == sum(g.n for g in logs) > 2 * FRAMES
    level = [r for r in rows if r["gauge"] == "G1"]
    point = [r for r in rows if r["gauge"] == "P1"]
    assert {r["kind"] for r in level} == {"level"} and {r["kind"] for r in point} == {"point"}
    assert len(level) == len(point) == len(rows) // 2
    lv = _floats(level, "level", "depth", "pressure", "ux", "uy", "uz", "speed", "momentum_flux")
    assert np.all(np.isfinite(lv[:, [0, 1, 3, 4, 5, 6, 7]])) and np.all(np.isnan(lv[:, 2]))
    np.testing.assert_allclose(lv[:, 6], np.linalg.norm(lv[:, 3:6], axis=1), rtol=1e-12)
    np.testing.assert_allclose(lv[:, 7], lv[:, 1] * lv[:, 6] ** 2, rtol=1e-12)  # h u^2
    pv_ = _floats(point, "level", "depth", "pressure", "momentum_flux")
    assert np.all(np.isnan(pv_[:, [0, 1, 3]])) and np.nanmax(pv_[:, 2]) > 100.0  # the wall is struck
    assert {r["wet"] for r in rows} <= {"true", "false"}
    want = np.concatenate([g.level for g in logs])
    got = np.array([float(r["level"]) if r["level"] else math.nan for r in rows])
    np.testing.assert_array_equal(got, want)  # to the bit, NaN where the gauge does not read it
    for key in ("forces_wall_png", "forces_crate_png", "gauges_level_png", "gauges_pressure_png"):
        assert analysed.files[key].stat().st_size > 10_000, key
    assert analysed.files["forces_wall_png"] == analysed.out_dir / "forces" / "wall.png"
    assert "forces_walls_png" not in analysed.files  # plots: structures and bodies


def test_the_gauges_peaks_raw_and_filtered(mcap, analysed) -> None:
    rows = _csv_rows(analysed.files["gauges_csv"])
    with RunReader(mcap) as r:
        derived = r.metadata.derived
        sensor = r.metadata.gauges[1].description["sensor"]
    assert sensor is not None  # P1 is on the wall's face: a pressure sensor
    g = analysed.summary["gauges"]
    level = _floats([r for r in rows if r["gauge"] == "G1"], "t", "level")
    point = _floats([r for r in rows if r["gauge"] == "P1"], "t", "pressure")
    k = int(np.argmax(level[:, 1]))
    assert g["G1"] == {"kind": "level", "peak_level": level[k, 1], "peak_level_time": level[k, 0]}
    p1 = g["P1"]
    k = int(np.argmax(point[:, 1]))
    assert p1["kind"] == "point" and p1["sensor"] is True
    # the CSV's repr reads back to the bit: the same numbers
    assert p1["peak_pressure"] == point[k, 1] > 100.0 and p1["peak_pressure_time"] == point[k, 0]
    assert p1["pressure_impulse"] == pytest.approx(np.trapezoid(point[:, 1], point[:, 0]), rel=1e-12)
    f = p1["filtered"]
    assert f["cutoff_hz"] == pytest.approx(derived["v_max"] / (2 * derived["h"]), rel=1e-6)
    # the low-pass takes the record's spikes: its peak below the raw one, after the first impact
    assert 0.0 < f["peak_pressure"] < p1["peak_pressure"]
    assert point[0, 0] <= f["peak_pressure_time"] <= point[-1, 0]


# ---------------------------------------------------------------------- frames, errors
def test_frame_range_selects_frames(mcap, tmp_path: Path) -> None:
    res = analyze(mcap, out_dir=tmp_path / "r", frames=slice(2, 5), render=False)
    assert res.summary["analysed"] == {
        "frames": 3,
        "range": "2:5",
        "first_frame": 2,
        "last_frame": 4,
        "start_time": pytest.approx(0.04),
        "end_time": pytest.approx(0.08),
    }
    assert pv.get_reader(tmp_path / "r" / "vtk" / "particles.pvd").time_values == pytest.approx(
        [0.04, 0.06, 0.08]
    )
    assert "heatmap_png" not in res.files
    # an earlier analysis's frame files do not linger
    analyze(mcap, out_dir=tmp_path / "r", frames=slice(-1, None), render=False)
    assert sorted(p.name for p in (tmp_path / "r" / "vtk").glob("particles_*")) == [
        f"particles_{FRAMES - 1:05d}.vtp"
    ]
    assert parse_frames("3") == slice(3, 4) and parse_frames(":") is None
    assert parse_frames("::2") == slice(None, None, 2)
    with pytest.raises(AnalysisError, match="expected A:B"):
        parse_frames("a:b")
    with pytest.raises(AnalysisError, match="no frame in 20: of its 8 frames"):
        analyze(mcap, out_dir=tmp_path / "none", frames=slice(20, None))


def test_truncated_file_is_analysed_up_to_its_last_complete_frame(mcap, tmp_path: Path, capsys) -> None:
    data = mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.warns(RecordingWarning, match="unfinished recording"):
        res = analyze(cut, out_dir=tmp_path / "cut", render=False)
    n = res.summary["analysed"]["frames"]
    assert 1 <= n < FRAMES and res.summary["frames"] == n
    assert res.summary["status"] == "unfinished"
    assert any("unfinished recording" in w for w in res.summary["warnings"])
    # the figures are those of the complete frames
    raw = _raw(mcap)[:n]
    ids = _surfaces(mcap)
    recs = np.concatenate([c for _, _, c in raw])
    assert res.summary["surfaces"]["wall"]["records"] == (recs["surface"] == ids["wall"]).sum()
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the CLI prints the warning, it does not raise it
        assert main(["analyze", str(cut), "-o", str(tmp_path / "cli"), "--no-render", "-q"]) == 0
    err = capsys.readouterr().err
    assert "tsim: warning:" in err and "unfinished recording" in err


def test_not_a_recording_exits_2_with_a_clear_message(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("hello, not an mcap file\n")
    assert main(["analyze", str(bad), "-o", str(tmp_path / "o")]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "tsim: error:" in err and "notes.mcap" in err and "not an MCAP file" in err
    assert main(["analyze", str(tmp_path / "missing.mcap")]) == EXIT_BAD_INPUT
    assert "no such file" in capsys.readouterr().err
    from mcap.writer import Writer

    other = tmp_path / "other.mcap"
    with open(other, "wb") as f:
        w = Writer(f)
        w.start()
        w.finish()
    assert main(["analyze", str(other)]) == EXIT_BAD_INPUT
    assert "not a tsim recording" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_the_filtered_peaks_are_the_low_passed_history_at_the_stated_cutoff(mcap, analysed) -> None:
    from tsim.analyze import load_filter

    rows = _csv_rows(analysed.files["forces_csv"])
    summary = analysed.summary
    assert summary["force_history"]["filter"]["order"] == load_filter.ORDER
    with RunReader(mcap) as r:
        meshes = r.meshes()
        kinds = {s.name: s.kind for s in r.surfaces}
    filtered = 0
    for name, s in summary["surfaces"].items():
        h = s["force_history"]
        if kinds[name] not in (SurfaceKind.STRUCTURE, SurfaceKind.BODY):
            assert "filtered" not in h, name  # the walls and the terrain: no structure's size
            continue
        b = np.ptp(meshes[name].bounds, axis=0)[:2].min()
        f = h["filtered"]
        assert f["cutoff_hz"] == pytest.approx(math.sqrt(9.81 / b), rel=1e-12)
        assert summary["force_history"]["filter"]["cutoff_hz"][name] == pytest.approx(
            f["cutoff_hz"], rel=1e-5
        )
        mine = [r for r in rows if r["surface"] == name]
        t = _floats(mine, "t")[:, 0]
        fc = _floats(mine, "fx", "fy", "fz") + _floats(mine, "contact_fx", "contact_fy", "contact_fz")
        tu, y = load_filter.lowpass(t, fc, f["cutoff_hz"])
        mag = np.linalg.norm(y, axis=1)
        k = int(np.argmax(mag))
        # the same filter on the same samples (the CSV's repr reads back to the bit)
        assert f["peak_force"] == pytest.approx(mag[k], rel=1e-9), name
        assert f["peak_force_time"] == pytest.approx(tu[k], abs=1e-12), name
        # the filter takes the swings: its peak is not above the raw record's
        assert f["peak_force"] <= h["peak_force"] * (1 + 1e-9), name
        filtered += 1
    assert filtered == 2  # the wall (a structure) and the crate (a body)
    # and the plots draw it beside the raw history
    assert analysed.files["forces_wall_png"].stat().st_size > 10_000
