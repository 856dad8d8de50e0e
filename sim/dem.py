"""Terrain from an elevation raster (a DEM: GeoTIFF, ESRI ASCII grid, anything GDAL reads).

`dem_mesh(path, ...)` reads band 1 of the raster with rasterio and turns it into a closed solid
for the terrain: the cell centres are the vertices of the top surface (two triangles a cell),
four side walls go down to a flat base, and the base closes it. Coordinates in the model:

    x = (X - xmin) * scale + offset[0],   y = (Y - ymin) * scale + offset[1],
    z = elevation * scale + offset[2]

with X, Y a cell centre in the raster's own coordinates (its CRS units, metres) and (xmin, ymin)
the window's lower corner (the raster's own without a window). The vertical datum is kept:
elevation 0 is z = offset[2], so a DEM relative to mean sea level has its still water at z = 0.
`scale` is a laboratory model's 1/N (Froude similarity scales every length by 1/N).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import rasterio
import trimesh
from rasterio.enums import Resampling
from rasterio.errors import NotGeoreferencedWarning, RasterioError, RasterioIOError
from rasterio.windows import Window
from scipy import ndimage

from tsim.sim.scene import SceneError, SceneWarning

__all__ = ["NODATA_RULES", "dem_mesh"]

NODATA_RULES = ("refuse", "fill")
# a geotransform term this small against the cell size is rounding, not a rotation or shear
_SHEAR_TOL = 1e-12
# a window edge this fraction of a cell outside the raster (or past a cell centre) is rounding
_EDGE_TOL = 1e-6
# cells read at once when scanning a raster for no-data cells (bounds the memory of the scan)
_SCAN_CELLS = 4_000_000
# The most cells a window may hold, checked from the raster's header before any is read: a
# 10,000 x 10,000 window (1 m LiDAR over 10 km x 10 km) is read in well under a minute; a 498-byte
# GeoTIFF declaring 10^6 x 10^6 cells had a resampled read running for hours
MAX_RASTER_CELLS = 100_000_000
# The most cells along either side of the raster (a window may be a small part of it): its cell
# centres are computed per side, 8 bytes a cell, 80 MB at this
MAX_RASTER_SIDE = 10_000_000
# The largest |elevation| taken, in the raster's metres (after its band scale and offset): the
# Earth's relief is within 11 km of sea level, so beyond 100 km a value is a no-data sentinel the
# file does not declare (float32's -3.4e38, 1e30) or damage; such heights made faces degenerate
MAX_ELEVATION = 1e5


def _fail(msg: str) -> SceneError:
    return SceneError(msg)


def _centres(origin: float, step: float, n: int) -> np.ndarray:
    """Cell-centre coordinates origin + step (i + 1/2), i = 0..n-1, in the raster's order."""
    return origin + step * (np.arange(n, dtype=np.float64) + 0.5)


def _invalid(data: np.ma.MaskedArray) -> np.ndarray:
    """No-data cells of a masked read: masked (the raster's nodata value, its mask) or not finite."""
    return np.ma.getmaskarray(data) | ~np.isfinite(np.ma.getdata(data))


def _scan_invalid(ds, win: Window) -> tuple[int, tuple[int, int] | None]:
    """(count, (row, col) of the first in the file's order) of the no-data cells of a window,
    read in row strips so that a large raster is never held whole."""
    rows = max(1, _SCAN_CELLS // max(1, int(win.width)))
    count, first = 0, None
    for r in range(0, int(win.height), rows):
        strip = Window(win.col_off, win.row_off + r, win.width, min(rows, int(win.height) - r))
        bad = _invalid(ds.read(1, window=strip, masked=True))
        n = int(np.count_nonzero(bad))
        if n and first is None:
            j, i = np.unravel_index(int(np.argmax(bad.ravel())), bad.shape)
            first = (int(win.row_off) + r + int(j), int(win.col_off) + int(i))
        count += n
    return count, first


def _base_faces(nx: int, ny: int, bid: np.ndarray) -> np.ndarray:
    """Triangles (counter-clockwise seen from above) of the base rectangle through its boundary
    vertices only: one strip per column of cells between the y- and y+ edges, split by the
    diagonal from its lower-right to its upper-left corner; the first column's lower triangle is
    a fan over the x- edge's vertices, the last column's upper one a fan over the x+ edge's. Every
    triangle is one cell wide (small bounding boxes for the contact grid, unlike one big fan)."""
    i = np.arange(nx - 1)
    b, b1 = bid[0, i], bid[0, i + 1]  # the y- edge: b_i, b_(i+1)
    t, t1 = bid[ny - 1, i], bid[ny - 1, i + 1]  # the y+ edge
    lower = np.stack([b, b1, t], axis=1)[1:]  # column 0's is the x- fan
    upper = np.stack([b1, t1, t], axis=1)[:-1]  # the last column's is the x+ fan
    j = np.arange(ny - 1)
    left, right = bid[j, 0], bid[j + 1, 0]
    fan_left = np.stack([np.full(ny - 1, bid[0, 1]), right, left], axis=1)
    lo_r, hi_r = bid[j, nx - 1], bid[j + 1, nx - 1]
    fan_right = np.stack([np.full(ny - 1, bid[ny - 1, nx - 2]), lo_r, hi_r], axis=1)
    return np.concatenate([fan_left, lower, upper, fan_right])


def _closed_grid(x: np.ndarray, y: np.ndarray, z: np.ndarray, base: float) -> trimesh.Trimesh:
    """The closed solid over a height grid z[j, i] at (x[i], y[j]), x and y ascending: the top
    surface, the side walls and the base at z = base (< every z). Outward normals, watertight."""
    ny, nx = z.shape
    top = np.empty((ny, nx, 3))
    top[..., 0] = x[None, :]
    top[..., 1] = y[:, None]
    top[..., 2] = z
    tid = np.arange(nx * ny).reshape(ny, nx)
    # the top's boundary ring, counter-clockwise seen from above: y- edge, x+, y+ back, x- down
    ring = np.concatenate([tid[0, :], tid[1:, nx - 1], tid[ny - 1, -2::-1], tid[-2:0:-1, 0]])
    bottom = top.reshape(-1, 3)[ring].copy()
    bottom[:, 2] = base
    rid = np.arange(ring.size) + nx * ny  # the base vertex under ring[k]
    bid = np.full((ny, nx), -1, dtype=np.int64)
    bid.reshape(-1)[ring] = rid

    a, b = tid[:-1, :-1].ravel(), tid[:-1, 1:].ravel()  # each cell's corners, counter-clockwise
    c, d = tid[1:, 1:].ravel(), tid[1:, :-1].ravel()
    top_faces = np.concatenate([np.stack([a, b, c], axis=1), np.stack([a, c, d], axis=1)])
    # walls: ring[k] -> ring[k+1] runs counter-clockwise, so outward is to the right of it
    p, q = ring, np.roll(ring, -1)
    pb, qb = rid, np.roll(rid, -1)
    walls = np.concatenate([np.stack([p, pb, qb], axis=1), np.stack([p, qb, q], axis=1)])
    base_faces = _base_faces(nx, ny, bid)[:, ::-1]  # counter-clockwise from below: normals down
    faces = np.concatenate([top_faces, walls, base_faces]).astype(np.int64)
    vertices = np.concatenate([top.reshape(-1, 3), bottom])
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)


def dem_mesh(
    path,
    *,
    window=None,
    scale: float = 1.0,
    offset=(0.0, 0.0, 0.0),
    nodata: str = "refuse",
    base: float | None = None,
    cell: float | None = None,
    key: str = "terrain.dem",
    max_faces: int | None = None,
) -> trimesh.Trimesh:
    """The terrain solid of an elevation raster (band 1), in model coordinates (module docstring).

    window: [xmin, ymin, xmax, ymax] in the raster's coordinates, inside its bounds: the cells
        whose centres lie in it are meshed, and (xmin, ymin) is the model's origin; None: the
        whole raster, its lower-left corner the origin.
    scale: every length's factor (> 0), horizontal and vertical; offset: added after scaling, m.
    nodata: what no-data cells (the raster's nodata value, NaN, a masked cell) get: "refuse"
        raises SceneError naming the file, the count and the first one's raster coordinates;
        "fill" gives each the elevation of the nearest valid cell (Euclidean distance between
        cell centres, scipy.ndimage.distance_transform_edt; ties as it breaks them). A raster
        with no valid cell is refused either way.
    base: the flat bottom of the solid, z in model coordinates (offset included), below every
        elevation; None: the lowest elevation minus max(10 % of the relief, one meshed cell's
        width).
    cell: resample the window to cells of about this size (model metres, > 0; the nearest whole
        number of cells across the window, at least 2) with GDAL's bilinear resampling; None:
        the raster's own cells. "refuse" still looks at the raster's own cells.
    key: the scene key that errors name; max_faces: refuse a mesh of more faces (None: any).

    Band scale/offset metadata (an integer DEM in decimetres) is applied to the elevations.
    Refused: a rotated or sheared geotransform, a raster with none, a geographic CRS (degrees) or
    a projected one not in metres, more cells than MAX_RASTER_SIDE along a side or MAX_RASTER_CELLS
    in the window (from its header, before any cell is read), an elevation beyond MAX_ELEVATION, a
    file GDAL cannot read the cells of (truncated, damaged). Every error is a SceneError naming
    `key` and the file. A raster without a CRS is taken as metres, with a SceneWarning.
    """
    p = Path(path)
    prefix = key.rsplit(".", 1)[0] if "." in key else key
    where = f"{key}: raster file '{p}'"
    if nodata not in NODATA_RULES:
        raise _fail(f"{prefix}.nodata = {nodata!r}: expected one of " + ", ".join(map(repr, NODATA_RULES)))
    scale = float(scale)
    if not np.isfinite(scale) or scale <= 0.0:
        raise _fail(f"{prefix}.scale = {scale!r}: expected a positive finite number")
    offset = np.asarray(offset, dtype=np.float64)
    if offset.shape != (3,) or not np.all(np.isfinite(offset)):
        raise _fail(f"{prefix}.offset = {offset.tolist()!r}: expected 3 finite numbers")
    if cell is not None and not (np.isfinite(cell) and cell > 0.0):
        raise _fail(f"{prefix}.cell = {cell!r}: expected a positive finite number (model metres)")
    if not p.is_file():
        raise _fail(f"{where} does not exist or is not a file")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", NotGeoreferencedWarning)
            ds = rasterio.open(p)
    except RasterioIOError as exc:
        raise _fail(f"{where} could not be read as a raster: {exc}") from None
    with ds:
        if any(issubclass(w.category, NotGeoreferencedWarning) for w in caught):
            raise _fail(
                f"{where} is not georeferenced (no geotransform): its cell size and position are "
                "unknown; expected a GeoTIFF or ESRI ASCII grid with a geotransform"
            )
        try:
            return _mesh_of(ds, where, prefix, window, scale, offset, nodata, base, cell, max_faces)
        except RasterioError as exc:  # GDAL reads the cells only now: a truncated or damaged file
            raise _fail(
                f"{where} could not be read: its cells are truncated or damaged ({type(exc).__name__}: "
                f"{_gdal_message(exc)}); expected a whole GeoTIFF or ESRI ASCII grid"
            ) from None


def _gdal_message(exc: Exception) -> str:
    """The GDAL error under a rasterio one ("Read failed. See previous exception" says nothing)."""
    parts = []
    while exc is not None and len(parts) < 3:
        text = str(exc).strip()
        if text and text not in parts:
            parts.append(text)
        exc = exc.__cause__ or exc.__context__
    return "; ".join(parts) or "no message"


def _mesh_of(ds, where, prefix, window, scale, offset, nodata, base, cell, max_faces) -> trimesh.Trimesh:
    tr = ds.transform
    a, b, c0, d, e, f0 = tr.a, tr.b, tr.c, tr.d, tr.e, tr.f
    if a == 0.0 or e == 0.0 or abs(b) > _SHEAR_TOL * abs(a) or abs(d) > _SHEAR_TOL * abs(e):
        raise _fail(
            f"{where} has a rotated or sheared geotransform {tuple(tr)[:6]}: expected a north-up "
            "grid (no rotation terms); warp it first (gdalwarp)"
        )
    crs = ds.crs
    if crs is None:  # an ESRI ASCII grid without its .prj, often: taken as metres, and said
        warnings.warn(
            f"{where} has no CRS: its coordinates and elevations are taken as metres of a projected "
            "CRS (unchecked); give it one (gdal_edit -a_srs EPSG:<code>, or a .prj beside the grid)",
            SceneWarning,
            stacklevel=3,
        )
    if crs is not None and crs.is_geographic:
        raise _fail(
            f"{where} is in a geographic CRS ({crs.to_string()}, degrees): expected a projected CRS "
            "in metres; reproject it first (e.g. gdalwarp -t_srs EPSG:326xx, its UTM zone)"
        )
    if crs is not None and crs.is_projected:
        try:
            unit, factor = crs.linear_units_factor
        except Exception:  # an odd CRS without a linear unit: taken as metres
            unit, factor = "metre", 1.0
        if abs(factor - 1.0) > 1e-12:
            raise _fail(f"{where} has its coordinates in {unit}: expected metres; reproject it first")
    if ds.count < 1:
        raise _fail(f"{where} has no raster band")
    width, height = ds.width, ds.height
    if max(width, height) > MAX_RASTER_SIDE:
        raise _fail(
            f"{where} declares {width:,} x {height:,} cells: expected at most {MAX_RASTER_SIDE:,} "
            "along a side (MAX_RASTER_SIDE); cut the part you need first (gdal_translate -projwin)"
        )
    xs, ys = _centres(c0, a, width), _centres(f0, e, height)  # the file's column / row centres
    lo = (min(c0, c0 + a * width), min(f0, f0 + e * height))
    hi = (max(c0, c0 + a * width), max(f0, f0 + e * height))
    bounds = [float(v) for v in (lo[0], lo[1], hi[0], hi[1])]
    if window is None:
        window = bounds
    else:
        window = [float(v) for v in window]
        ok = len(window) == 4 and all(np.isfinite(window)) and window[0] < window[2] and window[1] < window[3]
        if not ok:
            msg = f"{prefix}.window = {window!r}: expected [xmin, ymin, xmax, ymax], xmin < xmax, ymin < ymax"
            raise _fail(msg)
        tx, ty = _EDGE_TOL * abs(a), _EDGE_TOL * abs(e)
        inside = window[0] >= lo[0] - tx and window[2] <= hi[0] + tx
        inside = inside and window[1] >= lo[1] - ty and window[3] <= hi[1] + ty
        if not inside:
            raise _fail(
                f"{prefix}.window = {window}: expected a window inside the raster's bounds "
                f"[xmin, ymin, xmax, ymax] = {bounds} ({where})"
            )
    tx, ty = _EDGE_TOL * abs(a), _EDGE_TOL * abs(e)
    cols = np.flatnonzero((xs >= window[0] - tx) & (xs <= window[2] + tx))
    rows = np.flatnonzero((ys >= window[1] - ty) & (ys <= window[3] + ty))
    if cols.size < 2 or rows.size < 2:
        raise _fail(
            f"{prefix}.window = {window}: expected at least 2 x 2 cell centres in it, but it holds "
            f"{cols.size} x {rows.size} (cells of {abs(a):g} x {abs(e):g}; the raster's bounds "
            f"[xmin, ymin, xmax, ymax] = {bounds}; {where})"
        )
    if cols.size * rows.size > MAX_RASTER_CELLS:
        raise _fail(
            f"{where}: the window holds {cols.size:,} x {rows.size:,} = {cols.size * rows.size:,} of "
            f"its cells: expected at most {MAX_RASTER_CELLS:,} (MAX_RASTER_CELLS), whatever "
            f"{prefix}.cell resamples them to; set {prefix}.window to the part you need, or cut it "
            "first (gdal_translate -projwin)"
        )
    win = Window(int(cols[0]), int(rows[0]), int(cols.size), int(rows.size))
    if cell is None:
        nx, ny = int(cols.size), int(rows.size)
    else:  # the nearest whole number of cells of about `cell` model metres
        nx = max(2, round(cols.size * abs(a) * scale / cell))
        ny = max(2, round(rows.size * abs(e) * scale / cell))
    n_faces = 2 * (nx - 1) * (ny - 1) + 6 * (nx + ny) - 14
    if max_faces is not None and n_faces > max_faces:
        area = cols.size * abs(a) * rows.size * abs(e) * scale**2
        fit = float(np.sqrt(2.0 * area / max_faces)) * 1.01
        raise _fail(
            f"{where} gives a terrain of {n_faces:,} faces ({nx} x {ny} cells): expected at most "
            f"{max_faces:,}; set {prefix}.cell = {fit:.3g} (model metres) or more to resample it coarser"
        )

    # cell (file row, file column) -> raster coordinates, for messages
    def at(rc: tuple[int, int]) -> str:
        r, cc = rc
        return f"(x, y) = ({xs[cc]:.10g}, {ys[r]:.10g}) (row {r}, column {cc})"

    band_scale = float(ds.scales[0]) if ds.scales and ds.scales[0] is not None else 1.0
    band_offset = float(ds.offsets[0]) if ds.offsets and ds.offsets[0] is not None else 0.0
    if cell is None:
        data = ds.read(1, window=win, masked=True)
        bad = _invalid(data)
        count = int(np.count_nonzero(bad))
        first = None
        if count:
            j, i = np.unravel_index(int(np.argmax(bad.ravel())), bad.shape)
            first = (int(win.row_off + j), int(win.col_off + i))
    else:
        count, first = _scan_invalid(ds, win)
    total = int(cols.size * rows.size)
    if count == total:
        raise _fail(f"{where}: all {total:,} cells in the window are no-data: nothing to mesh")
    if count and nodata == "refuse":
        raise _fail(
            f"{where} has {count:,} no-data cells in the window (of {total:,}), the first at "
            f'{at(first)}; set {prefix}.nodata = "fill" to give each the nearest valid cell\'s '
            "elevation, or choose a window without them"
        )
    # the read grid's own geotransform: the window's, its cells resampled to nx x ny
    step_x, step_y = a * cols.size / nx, e * rows.size / ny
    gx = _centres(c0 + a * win.col_off, step_x, nx)
    gy = _centres(f0 + e * win.row_off, step_y, ny)
    if cell is not None:
        data = ds.read(1, window=win, out_shape=(ny, nx), resampling=Resampling.bilinear, masked=True)
        bad = _invalid(data)
        if bad.all():
            raise _fail(f"{where}: all cells in the window are no-data after resampling: nothing to mesh")
    with np.errstate(invalid="ignore"):  # a signalling NaN (a damaged file) is no-data, as any NaN
        z = np.ma.getdata(data).astype(np.float64)
    if bad.any():  # nodata == "fill" (or cells resampling left without data): the nearest valid one's
        idx = ndimage.distance_transform_edt(
            bad, sampling=(abs(step_y), abs(step_x)), return_distances=False, return_indices=True
        )
        z = z[tuple(idx)]
    z = z * band_scale + band_offset
    wild = ~(np.abs(z) <= MAX_ELEVATION)
    if wild.any():
        j, i = np.unravel_index(int(np.argmax(wild.ravel())), wild.shape)
        raise _fail(
            f"{where} has {int(wild.sum()):,} cells with an elevation beyond +-{MAX_ELEVATION:g} m "
            f"(MAX_ELEVATION), the first {float(z[j, i]):g} at (x, y) = ({gx[i]:.10g}, {gy[j]:.10g}): "
            "a no-data value the file does not declare, or a damaged file? Declare it (gdal_edit "
            f'-a_nodata) and set {prefix}.nodata = "fill", or choose a window without them'
        )
    # ascending x and y: a north-up raster's rows run south
    if step_x < 0:
        gx, z = gx[::-1], z[:, ::-1]
    if step_y < 0:
        gy, z = gy[::-1], z[::-1, :]
    x = (gx - window[0]) * scale + offset[0]
    y = (gy - window[1]) * scale + offset[1]
    z = z * scale + offset[2]
    zmin, zmax = float(z.min()), float(z.max())
    if base is None:
        base = zmin - max(0.1 * (zmax - zmin), max(abs(step_x), abs(step_y)) * scale)
    else:
        base = float(base)
        # the solid may reach no deeper under its lowest point than the elevations may range
        deepest = zmin - 2.0 * MAX_ELEVATION * scale
        if not np.isfinite(base) or not deepest <= base < zmin:
            raise _fail(
                f"{prefix}.base = {base!r}: expected a z below the terrain's lowest point, "
                f"{zmin:.6g} m, and at most {2.0 * MAX_ELEVATION * scale:.6g} m below it (twice "
                f"MAX_ELEVATION, scaled; model coordinates; {where})"
            )
    return _closed_grid(x, y, np.ascontiguousarray(z), base)
