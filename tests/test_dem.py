"""Tests for sim.dem and [terrain] dem: elevation rasters (GeoTIFF, ESRI ASCII grid) as terrain."""

import dataclasses
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.errors import NotGeoreferencedWarning
from rasterio.transform import Affine
from scenes import scene_tables, write_scene

from tsim.sim.dem import dem_mesh
from tsim.sim.scene import SceneError, load_scene, parse_scene, scene_to_dict
from tsim.sim.solver import Simulation

# a UTM-like origin (m): prototype coordinates of real size, where float32 would lose the cells
X0, Y0 = 500000.0, 4100000.0
SLOPE = 19.85  # the plane beach's 1:19.85 (Synolakis 1987)


def from_origin(west: float, north: float, dx: float, dy: float) -> Affine:
    """The geotransform of a north-up raster whose top-left corner is (west, north), cells dx x dy
    (rasterio.transform.from_origin's, without its deprecated Affine product)."""
    return Affine(dx, 0.0, west, 0.0, -dy, north)


def _write(path: Path, z: np.ndarray, transform, *, driver="GTiff", nodata=None, crs=None) -> Path:
    """z (rows from the top, north-up, as a raster stores them) as band 1 of a raster file."""
    kw = {"nodata": nodata} if nodata is not None else {}
    if crs is not None:
        kw["crs"] = crs
    with rasterio.open(
        path, "w", driver=driver, width=z.shape[1], height=z.shape[0], count=1, dtype=z.dtype,
        transform=transform, **kw,
    ) as ds:  # fmt: skip
        ds.write(z, 1)
    return path


def _heights(mesh, xy: np.ndarray) -> np.ndarray:
    """The top surface's z under each (x, y): the first hit of a ray cast straight down."""
    top = mesh.bounds[1, 2] + 1.0
    origins = np.column_stack([xy, np.full(len(xy), top)])
    dirs = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
    loc, ray, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    out = np.full(len(xy), np.nan)
    out[ray] = loc[:, 2]
    return out


def _bumps(ny: int, nx: int) -> np.ndarray:
    """A smooth non-planar elevation field (m), rows from the top."""
    j, i = np.mgrid[0:ny, 0:nx]
    return (3.0 + np.sin(0.7 * i) * np.cos(0.5 * j) + 0.1 * i).astype(np.float32)


def _centres_model(nx, ny, dx, dy, scale=1.0):
    """Model (x, y) of the cell centres of an nx x ny raster of dx x dy cells, origin at its
    lower-left corner, and the file's (row, col) of each, rows from the top."""
    jj, ii = np.mgrid[0:ny, 0:nx]
    x = (ii + 0.5) * dx * scale
    y = (ny - 1 - jj + 0.5) * dy * scale
    return np.column_stack([x.ravel(), y.ravel()]), jj.ravel(), ii.ravel()


# ------------------------------------------------------------------ the mesh


@pytest.mark.parametrize("driver,name", [("GTiff", "coast.tif"), ("AAIGrid", "coast.asc")])
def test_closed_solid_with_the_rasters_heights(tmp_path, driver, name):
    ny, nx, d = 9, 13, 2.0  # ESRI ASCII grids have square cells
    z = _bumps(ny, nx)
    path = _write(tmp_path / name, z, from_origin(X0, Y0 + ny * d, d, d), driver=driver, nodata=-9999.0)
    m = dem_mesh(path)
    assert m.is_watertight and m.is_volume and m.is_winding_consistent
    lo, hi = m.bounds
    base = z.min() - max(0.1 * (z.max() - z.min()), d)  # the default base: one cell below
    # bounds: the cell centres, from the raster's lower-left corner; the ASCII grid writes its
    # corner and elevations with ~12 significant digits, hence 1e-9 m
    np.testing.assert_allclose(lo, [0.5 * d, 0.5 * d, base], atol=1e-9)
    np.testing.assert_allclose(hi, [(nx - 0.5) * d, (ny - 0.5) * d, z.max()], atol=1e-9)
    # the top faces up: its faces' normals have z > 0, and the volume is the grid's over the base
    xy, jj, ii = _centres_model(nx, ny, d, d)
    # a ray through a vertex hits one of the triangles there: the vertex's own z, to the ray
    # test's rounding (1e-9 m on 20 m coordinates)
    np.testing.assert_allclose(_heights(m, xy), z[jj, ii], atol=1e-9)
    # between the centres: on the plane of the cell's triangle, within the cell's corner values
    mid = xy[(ii < nx - 1) & (jj > 0)] + 0.5 * d
    h = _heights(m, mid)
    assert np.all(np.isfinite(h)) and np.all((h >= z.min() - 1e-9) & (h <= z.max() + 1e-9))


def test_a_plane_beach_in_prototype_metres_at_1_to_50(tmp_path):
    # a plane beach z = (X - x0) / 19.85 in prototype metres on a UTM-like grid, meshed at 1:50:
    # the model's heights are the analytic plane's, scaled, and elevation 0 (mean sea level)
    # stays at z = 0, the shoreline at x = (x0 - X0) / 50
    ny, nx, d, x0 = 20, 200, 2.0, X0 + 100.0
    xc = X0 + (np.arange(nx) + 0.5) * d
    z = np.tile((xc - x0) / SLOPE, (ny, 1)).astype(np.float32)
    path = _write(tmp_path / "beach.tif", z, from_origin(X0, Y0 + ny * d, d, d), crs="EPSG:32633")
    scale = 1 / 50
    m = dem_mesh(path, scale=scale)
    assert m.is_watertight and m.is_volume
    rng = np.random.default_rng(7)
    lo, hi = m.bounds
    xy = rng.uniform(lo[:2] + 1e-3, hi[:2] - 1e-3, size=(500, 2))
    plane = ((xy[:, 0] / scale + X0) - x0) / SLOPE * scale
    # float32 elevations up to 15 m round by up to 1e-6 m (half an ulp), 2e-8 m at 1:50; the
    # triangles of a plane are that plane
    np.testing.assert_allclose(_heights(m, xy), plane, atol=5e-8)
    shore = _heights(m, np.array([[(x0 - X0) * scale, 0.2]]))
    assert abs(shore[0]) < 5e-8  # the same rounding


def test_window_selects_cells_and_sets_the_origin(tmp_path):
    ny, nx, d = 30, 40, 1.0
    z = _bumps(ny, nx)
    path = _write(tmp_path / "w.tif", z, from_origin(X0, Y0 + ny * d, d, d))
    window = [X0 + 10.0, Y0 + 4.0, X0 + 30.0, Y0 + 12.0]
    m = dem_mesh(path, window=window, scale=0.5, offset=(1.0, 2.0, 3.0))
    assert m.is_watertight and m.is_volume
    # centres X0 + 10.5 .. X0 + 29.5 (20 columns), Y0 + 4.5 .. Y0 + 11.5 (8 rows): from the
    # window's corner, at 1:2, then offset; exact but for float rounding on 5e5 m coordinates
    lo, hi = m.bounds
    np.testing.assert_allclose(lo[:2], [1.0 + 0.25, 2.0 + 0.25], atol=1e-9)
    np.testing.assert_allclose(hi[:2], [1.0 + 9.75, 2.0 + 3.75], atol=1e-9)
    cols = np.arange(10, 30)
    rows = ny - 1 - np.arange(4, 12)  # file rows of Y0 + 4.5 .. Y0 + 11.5
    sub = z[np.ix_(rows, cols)].astype(np.float64)
    assert hi[2] == pytest.approx(sub.max() * 0.5 + 3.0, abs=1e-9)
    gx = (X0 + cols + 0.5 - window[0]) * 0.5 + 1.0
    gy = (Y0 + (ny - 1 - rows) + 0.5 - window[1]) * 0.5 + 2.0
    xy = np.column_stack([np.repeat(gx[None, :], len(rows), 0).ravel(), np.repeat(gy, len(cols))])
    np.testing.assert_allclose(_heights(m, xy), (sub * 0.5 + 3.0).ravel(), atol=1e-9)  # as above


def test_a_window_outside_or_empty_is_refused(tmp_path):
    path = _write(tmp_path / "w.tif", _bumps(10, 10), from_origin(X0, Y0 + 10, 1, 1))
    with pytest.raises(SceneError) as info:
        dem_mesh(path, window=[X0 - 5, Y0, X0 + 5, Y0 + 5])
    msg = str(info.value)
    assert "terrain.window" in msg and "inside the raster's bounds" in msg
    assert f"{[X0, Y0, X0 + 10, Y0 + 10]}" in msg, msg
    with pytest.raises(SceneError, match=r"terrain\.window.*at least 2 x 2 cell centres.*1 x 5"):
        dem_mesh(path, window=[X0 + 2.2, Y0 + 1, X0 + 3.2, Y0 + 6])


def test_nodata_refused_naming_the_file_the_count_and_the_first(tmp_path):
    z = _bumps(8, 10)
    z[2, 3] = z[5, 7] = z[5, 8] = -9999.0
    path = _write(tmp_path / "holes.tif", z, from_origin(X0, Y0 + 8, 1, 1), nodata=-9999.0)
    with pytest.raises(SceneError) as info:
        dem_mesh(path)
    msg = str(info.value)
    assert str(path) in msg and "3 no-data cells" in msg, msg
    # the first in the file's order: row 2, column 3, its centre in raster coordinates
    assert f"(x, y) = ({X0 + 3.5:.10g}, {Y0 + 8 - 2.5:.10g}) (row 2, column 3)" in msg, msg
    # NaN is no-data too, declared or not (here no nodata value); the ASCII grid's as well
    z = _bumps(8, 10)
    z[0, 0] = np.nan
    with pytest.raises(SceneError, match="1 no-data cells"):
        dem_mesh(_write(tmp_path / "nan.tif", z, from_origin(X0, Y0 + 8, 1, 1)))
    # a cell masked out by the GeoTIFF's mask band (no nodata value at all)
    mask = np.full((8, 10), 255, dtype=np.uint8)
    mask[6, 2] = 0
    masked = tmp_path / "masked.tif"
    with rasterio.Env(GDAL_TIFF_INTERNAL_MASK=True):
        with rasterio.open(
            masked, "w", driver="GTiff", width=10, height=8, count=1, dtype="float32",
            transform=from_origin(X0, Y0 + 8, 1, 1),
        ) as ds:  # fmt: skip
            ds.write(_bumps(8, 10), 1)
            ds.write_mask(mask)
    with pytest.raises(SceneError, match=r"masked\.tif.*1 no-data cells.*\(row 6, column 2\)"):
        dem_mesh(masked)
    z = _bumps(8, 10)
    z[4, 4] = -9999.0
    asc = _write(tmp_path / "holes.asc", z, from_origin(X0, Y0 + 8, 1, 1), driver="AAIGrid", nodata=-9999.0)
    with pytest.raises(SceneError, match=r"holes\.asc.*1 no-data cells"):
        dem_mesh(asc)


def test_nodata_fill_takes_the_nearest_valid_cell(tmp_path):
    # cells 1 m across x, 3 m along y, the elevation varying along y only: the nearest valid cell
    # of a hole is along x (1 m, 2 m for the middle of a run of three) rather than along y (3 m),
    # and both such neighbours are in the hole's own row, so the fill is that row's elevation.
    # A fill that measured in cells rather than metres would take the row above or below.
    ny, nx = 7, 9
    rows = np.arange(ny, dtype=np.float32)
    z = np.repeat((10.0 + 2.0 * rows)[:, None], nx, axis=1)
    truth = z.copy()
    z[3, 3:6] = -9999.0  # a run of three along x
    z[5, 1] = np.nan
    path = _write(tmp_path / "holes.tif", z, from_origin(X0, Y0 + 3 * ny, 1, 3), nodata=-9999.0)
    m = dem_mesh(path, nodata="fill")
    assert m.is_watertight and m.is_volume
    xy, jj, ii = _centres_model(nx, ny, 1.0, 3.0)
    np.testing.assert_allclose(_heights(m, xy), truth[jj, ii], atol=1e-9)  # vertex hits, as above
    # no valid cell at all: refused, fill or not
    z[:] = -9999.0
    with pytest.raises(SceneError, match="all 63 cells in the window are no-data"):
        none = _write(tmp_path / "none.tif", z, from_origin(X0, Y0 + 21, 1, 3), nodata=-9999.0)
        dem_mesh(none, nodata="fill")


def test_cell_resamples_bilinearly(tmp_path):
    # a 60 x 40 plane resampled to cells of 2 m (a whole factor of 2): 30 x 20 vertices whose
    # heights away from the raster's edge are the plane's at the coarse centres. At the edge
    # GDAL's kernel is cut off by the raster's end and leans inward (0.9 m here), so only the
    # interior is compared, to float32 rounding (1e-5 m on 200 m)
    ny, nx = 40, 60
    jj, ii = np.mgrid[0:ny, 0:nx]
    yy = ny - 1 - jj  # rows from the south
    z = (3.0 * yy + ii + 50.0).astype(np.float32)
    path = _write(tmp_path / "p.tif", z, from_origin(X0, Y0 + ny, 1, 1))
    m = dem_mesh(path, cell=2.0)
    assert m.is_watertight and m.is_volume
    top = m.vertices[: 30 * 20].reshape(20, 30, 3)
    np.testing.assert_allclose(top[0, 0, :2], [1.0, 1.0])
    np.testing.assert_allclose(top[-1, -1, :2], [59.0, 39.0])
    inner = top[1:-1, 1:-1]
    plane = 3.0 * (inner[..., 1] - 0.5) + (inner[..., 0] - 0.5) + 50.0
    np.testing.assert_allclose(inner[..., 2], plane, atol=1e-5)
    # resampling does not hide no-data: "refuse" looks at the raster's own cells
    z[10, 10] = -9999.0
    holes = _write(tmp_path / "h.tif", z, from_origin(X0, Y0 + ny, 1, 1), nodata=-9999.0)
    with pytest.raises(SceneError, match="1 no-data cells"):
        dem_mesh(holes, cell=2.0)
    assert dem_mesh(holes, cell=2.0, nodata="fill").is_watertight


def test_base_and_refused_rasters(tmp_path):
    z = _bumps(6, 8)
    path = _write(tmp_path / "b.tif", z, from_origin(X0, Y0 + 6, 1, 1))
    m = dem_mesh(path, base=-4.0)
    assert m.bounds[0, 2] == -4.0 and m.is_volume
    with pytest.raises(SceneError, match=r"terrain\.base = 3\.0: expected a z below the terrain's lowest"):
        dem_mesh(path, base=3.0)
    rotated = _write(tmp_path / "rot.tif", z, Affine(1.0, 0.2, X0, 0.0, -1.0, Y0))
    with pytest.raises(SceneError, match=r"terrain\.dem: raster file '.*rot\.tif' has a rotated or sheared"):
        dem_mesh(rotated)
    degrees = _write(tmp_path / "deg.tif", z, from_origin(10.0, 45.0, 1e-4, 1e-4), crs="EPSG:4326")
    with pytest.raises(SceneError, match=r"deg\.tif' is in a geographic CRS"):
        dem_mesh(degrees)
    bare = tmp_path / "bare.tif"
    with warnings.catch_warnings():  # rasterio warns that it writes no geotransform: the point
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(bare, "w", driver="GTiff", width=8, height=6, count=1, dtype="float32") as ds:
            ds.write(z, 1)
    with pytest.raises(SceneError, match="not georeferenced"):
        dem_mesh(bare)
    junk = tmp_path / "junk.tif"
    junk.write_text("not a raster")
    with pytest.raises(SceneError, match=r"junk\.tif' could not be read as a raster"):
        dem_mesh(junk)


def test_a_million_cells_is_fast_and_the_face_limit_suggests_cell(tmp_path):
    n = 1000
    z = np.random.default_rng(3).random((n, n), dtype=np.float32)
    path = _write(tmp_path / "big.tif", z, from_origin(X0, Y0 + n, 1, 1))
    t = time.perf_counter()
    m = dem_mesh(path)
    # measured 0.6 s on one core (vectorised): 20 s catches a per-cell Python loop (minutes)
    assert time.perf_counter() - t < 20.0
    assert len(m.faces) == 2 * 999 * 999 + 6 * 2000 - 14 and len(m.vertices) == n * n + 4 * n - 4
    with pytest.raises(SceneError, match=r"2,007,988 faces.*set terrain\.cell = 1\.43"):
        dem_mesh(path, max_faces=1_000_000)


# ------------------------------------------------------------------ the scene


def _beach_raster(folder: Path, name="beach.tif") -> Path:
    """A plane beach in prototype metres: 14 x 8 cells of 0.5 m, rising 1:4 from X0."""
    ny, nx, d = 8, 14, 0.5
    xc = (np.arange(nx) + 0.5) * d
    z = np.tile(xc / 4.0, (ny, 1)).astype(np.float32)
    return _write(folder / name, z, from_origin(X0, Y0 + ny * d, d, d), crs="EPSG:32633")


def _dem_tables(raster: Path, **terrain) -> dict:
    # at 1:10 the raster's 7 x 4 m is 0.7 x 0.4 m; raised 0.06 m so that its default base (one
    # 0.05 m cell below its lowest point) stays above the floor. The water (~2k particles of
    # 0.02 m) reaches down into the beach: the fill keeps only what lies above it
    t = scene_tables(
        "dem",
        duration=0.02,
        spacing=0.02,
        domain=((0, 0, 0), (0.7, 0.4, 0.4)),
        water=[((0.05, 0.05, 0.03), (0.3, 0.35, 0.2))],
        terrain={"dem": str(raster), "offset": [0.0, 0.0, 0.06], **terrain},
    )
    t["run"]["model_scale"] = 10
    return t


def test_a_dem_scene_parses_round_trips_and_runs(tmp_path):
    dem = _beach_raster(tmp_path)
    path = write_scene(tmp_path, _dem_tables(Path("beach.tif")))
    s = load_scene(path)
    t = s.terrain
    assert t.dem == dem.resolve() and t.mesh is None
    assert t.scale == 0.1 and t.dock is False and t.nodata == "refuse"  # 1 / model_scale, no docking
    assert parse_scene(scene_to_dict(s)) == dataclasses.replace(s, source=None)
    with Simulation(s, threads=1) as sim:
        assert sim.surface_names == ("walls", "terrain")
        terrain = sim.world.static_meshes[0][1]
        assert terrain.is_watertight
        np.testing.assert_allclose(terrain.bounds[:, :2], [[0.025, 0.025], [0.675, 0.375]], atol=1e-9)
        r = sim.params.r
        # the water above the beach (its top 0.06 + x / 4 averages 0.104 m over x = 0.05..0.3) is
        # 0.25 x 0.3 x 0.096 m^3, 1275 particles of 0.02^3 / sqrt(2) m^3; the box's 2254 less the
        # beach. Measured 994: the r-thick skins off the beach and the walls hold none (> 15%)
        assert 0.7 * 1275 < sim.state.n < 1275
        for step in range(11):
            if step:
                sim.step()
            x = sim.state.x
            assert np.all(np.isfinite(x))
            # over the beach's top, away from its edges (where the closest point is an edge, not
            # the plane): every centre at least r from the plane z = 0.06 + x / 4 along its normal,
            # as the constraint projection leaves it, to rounding (1e-6 r)
            on = (x[:, 0] > 0.045) & (x[:, 0] < 0.655) & (x[:, 1] > 0.045) & (x[:, 1] < 0.355)
            dist = (x[on, 2] - (0.06 + x[on, 0] / 4.0)) / np.sqrt(1.0 + 1.0 / 16.0)
            assert on.sum() > 500 and dist.min() >= r * (1 - 1e-6), (step, dist.min())


def test_explicit_dem_keys_round_trip(tmp_path):
    _beach_raster(tmp_path)
    tables = _dem_tables(Path("beach.tif"), window=[X0 + 1, Y0 + 0.5, X0 + 6, Y0 + 3.5])
    tables["terrain"] |= {"nodata": "fill", "cell": 0.05, "base": 0.01, "scale": 0.1, "dock": False}
    s = load_scene(write_scene(tmp_path, tables))
    assert s.terrain.window == (X0 + 1, Y0 + 0.5, X0 + 6, Y0 + 3.5)
    assert (s.terrain.nodata, s.terrain.cell, s.terrain.base) == ("fill", 0.05, 0.01)
    assert parse_scene(scene_to_dict(s)) == dataclasses.replace(s, source=None)


BAD = {
    "missing raster": (
        {"dem": "nope.tif"},
        ["terrain.dem", "expected an existing raster file", "does not exist"],
    ),
    "mesh and dem": ({"mesh": "beach.tif"}, ["terrain.dem", "not both"]),
    "window of 3": ({"window": [0, 0, 1]}, ["terrain.window", "[xmin, ymin, xmax, ymax]"]),
    "window xmax <= xmin": ({"window": [5, 0, 1, 1]}, ["terrain.window", "xmin < xmax"]),
    "window nan": ({"window": [0, 0, float("nan"), 1]}, ["terrain.window", "finite"]),
    "bad nodata": ({"nodata": "zero"}, ["terrain.nodata", "'refuse', 'fill'"]),
    "cell zero": ({"cell": 0.0}, ["terrain.cell", "> 0"]),
    "base nan": ({"base": float("nan")}, ["terrain.base", "finite"]),
    "dock with dem": ({"dock": True}, ["terrain.dock", "no docking with dem"]),
    "scale against model_scale": ({"scale": 0.5}, ["terrain.scale", "run.model_scale = 10", "0.1"]),
    "unknown key": ({"windw": [0, 0, 1, 1]}, ["terrain.windw", "did you mean 'window'?"]),
}


@pytest.mark.parametrize("terrain,fragments", list(BAD.values()), ids=list(BAD))
def test_bad_dem_keys(tmp_path, terrain, fragments):
    _beach_raster(tmp_path)
    path = write_scene(tmp_path, _dem_tables(Path("beach.tif"), **terrain))
    with pytest.raises(SceneError) as info:
        load_scene(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: "), msg
    for fragment in fragments:
        assert fragment in msg, msg


def test_terrain_needs_mesh_or_dem_and_mesh_keeps_its_words(tmp_path):
    tables = _dem_tables(Path("x"))
    tables["terrain"] = {"scale": 1.0}
    one_of = r"terrain: missing required key; expected exactly one of mesh .* or dem"
    with pytest.raises(SceneError, match=one_of):
        load_scene(write_scene(tmp_path, tables))
    tables["terrain"] = {"mesh": "missing.obj"}
    mesh_words = r"terrain\.mesh = 'missing\.obj': expected an existing mesh file, but"
    with pytest.raises(SceneError, match=mesh_words):
        load_scene(write_scene(tmp_path, tables))
    (tmp_path / "ground.obj").write_text("dummy")
    for k, v in (("window", [0, 0, 1, 1]), ("nodata", "fill"), ("cell", 0.1), ("base", 0.0)):
        tables["terrain"] = {"mesh": "ground.obj", k: v}
        with pytest.raises(SceneError, match=rf"terrain\.{k} = .*: expected no {k} with a mesh"):
            load_scene(write_scene(tmp_path, tables))
    # a mesh terrain keeps its own scale and docking under model_scale
    tables["terrain"] = {"mesh": "ground.obj", "scale": 2.0}
    t = load_scene(write_scene(tmp_path, tables)).terrain
    assert (t.scale, t.dock, t.nodata) == (2.0, True, None)


def test_a_raster_error_at_build_names_the_scene_and_the_key(tmp_path):
    z = _bumps(6, 8)
    z[1, 1] = -9999.0
    _write(tmp_path / "holes.tif", z, from_origin(X0, Y0 + 6, 1, 1), nodata=-9999.0)
    path = write_scene(tmp_path, _dem_tables(Path("holes.tif")))
    with pytest.raises(SceneError) as info:
        Simulation(load_scene(path), threads=1)
    msg = str(info.value)
    assert msg.startswith(f"{path}: terrain.dem: raster file") and "1 no-data cells" in msg, msg
