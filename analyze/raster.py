"""The hazard maps' raster and bed: square cells over a recording's domain, and the height of the
static solids under each. analyze/hazard.py makes the maps on it, and analyze/compare.py puts two
runs on one.

* **Raster.** Square cells of side `cell` over the domain's x-y extent, aligned to the domain's min
  corner (cell (i, j) spans x0 + [i, i + 1] cell, y0 + [j, j + 1] cell), so that a tank whose walls
  lie on multiples of the cell is tiled by whole cells. The last column and row end at the
  domain's max, 0.5 to 1.5 cells wide (LAST_CELL_SLACK: no sliver cells); `area` is each cell's
  own (hazard.vti, an ImageData, draws every cell one cell wide; the PNGs and hazard.csv's
  centres are true). The cell is the run's LP grid cell (metadata grid.cell, the SPH support radius h, about 2
  particle spacings) unless given, coarsened if the domain would need more than MAX_CELLS of it.
* **Bed.** Per cell, the height at the cell's centre of the highest static solid: the terrain's
  and the structures' triangles (those whose x-y projection holds the centre, z interpolated
  barycentrically) and the domain floor (domain min z). Bodies move and are not bed.

The structures' footprints, and the cells around and beside them, are raster geometry too
(footprints, ring_mask, strip_cells).
"""

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from tsim.analyze.summary import AnalysisError
from tsim.record.metadata import RecordedSurface, RunMetadata
from tsim.sim.state import SurfaceKind

MAX_CELLS = 1_000_000  # raster cells at most (about 100 bytes each in memory, a CSV row each)
# triangle x cell-centre tests at most, over every mesh: a honest terrain needs about two per
# cell and face; a forged mesh of huge overlapping triangles is refused instead of ground through
MAX_BED_TESTS = 200_000_000
_BATCH = 2_000_000  # triangle x cell-centre tests per numpy batch
_TOL = 1e-9  # relative tolerance of the cell-edge and barycentric tests
# the domain's remainder past the last whole cell joins that cell when under this fraction of a cell,
# else makes a cell of its own: no sliver cell (4.0 m of 0.0597 m cells is 67.0017 cells: 67 cells,
# the last 0.1 mm wider, not 68 with a 0.1 mm one, whose tiny area would turn one particle's
# footprint into metres of depth), every cell 0.5 to 1.5 cells wide
LAST_CELL_SLACK = 0.5


class HazardError(AnalysisError):
    """The hazard raster cannot be made as asked (a bad cell size, an absurd raster, a recording
    whose domain or fluid parameters are not numbers, two runs on different domains)."""


def check_cell(cell: float, option: str = "--hazard-cell") -> float:
    """`cell` (m) as a float if it is a positive finite number, else HazardError naming `option`."""
    try:
        c = float(cell)
    except (TypeError, ValueError):
        raise HazardError(f"{option} {cell!r}: expected a cell size in metres > 0") from None
    if not 0 < c < math.inf:
        raise HazardError(f"{option} {cell!r}: expected a finite cell size in metres > 0")
    return c


def scene_number(scene: Mapping, path: str) -> float | None:
    """The finite number at the dotted `path` of a recording's scene tables, or None."""
    node: object = scene
    for part in path.split("."):
        node = node.get(part) if isinstance(node, Mapping) else None
    if isinstance(node, bool) or not isinstance(node, (int, float)) or not math.isfinite(node):
        return None
    return float(node)


# ---------------------------------------------------------------------------- the raster
@dataclass(frozen=True)
class Raster:
    """The horizontal cells: cell (i, j) spans origin + [i, i + 1] x [j, j + 1] cells, the last
    column and row to the domain's max (edges()); arrays over it are (nx, ny), x first."""

    origin: tuple[float, float]  # the domain's min corner (x, y), m
    top: tuple[float, float]  # the domain's max corner (x, y), m
    cell: float  # m
    nx: int
    ny: int
    floor: float  # the domain floor, min z, m

    @property
    def shape(self) -> tuple[int, int]:
        return self.nx, self.ny

    @property
    def n(self) -> int:
        return self.nx * self.ny

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """(nx + 1,), (ny + 1,): the cells' edges in x and y, one cell apart but the last, which is
        the domain's max (the last cell is 0.5 to 1.5 cells wide)."""
        out = []
        for o, top, n in ((self.origin[0], self.top[0], self.nx), (self.origin[1], self.top[1], self.ny)):
            e = o + self.cell * np.arange(n + 1)
            e[-1] = top
            out.append(e)
        return out[0], out[1]

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(nx,), (ny,): the cells' centres in x and y."""
        ex, ey = self.edges()
        return 0.5 * (ex[:-1] + ex[1:]), 0.5 * (ey[:-1] + ey[1:])

    def area(self) -> np.ndarray:
        """(nx, ny) each cell's area, m^2 (the last column's and row's to the domain's max)."""
        ex, ey = self.edges()
        return np.outer(np.diff(ex), np.diff(ey))

    @classmethod
    def for_domain(cls, lo, hi, cell: float, *, explicit: bool, option: str = "--hazard-cell") -> "Raster":
        """The raster of the box lo..hi (3 numbers each) at `cell`: an explicit cell (the user's)
        that would need more than MAX_CELLS, or is larger than the domain, is refused; the run's
        own (explicit=False) is coarsened to fit MAX_CELLS."""
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        ext = hi[:2] - lo[:2]
        if not np.all(ext > 0) or not hi[2] >= lo[2]:
            raise HazardError(f"the recording's domain {lo.tolist()} .. {hi.tolist()} is not a box")
        cell = check_cell(cell, option)
        if explicit and cell > ext.max():
            raise HazardError(
                f"{option} {cell:g}: expected at most the domain's horizontal extent, {ext.max():g} m"
            )
        dims = np.maximum(1, np.ceil(ext / cell - LAST_CELL_SLACK))
        if dims.prod() > MAX_CELLS:
            if explicit:
                least = math.sqrt(ext.prod() / MAX_CELLS)
                raise HazardError(
                    f"{option} {cell:g}: the {ext[0]:g} m x {ext[1]:g} m domain would need "
                    f"{int(dims[0])} x {int(dims[1])} cells, more than {MAX_CELLS:,}; expected a cell "
                    f"of at least {least:.3g} m"
                )
            while dims.prod() > MAX_CELLS:
                cell *= 1.25
                dims = np.maximum(1, np.ceil(ext / cell - LAST_CELL_SLACK))
        return cls(
            (float(lo[0]), float(lo[1])),
            (float(hi[0]), float(hi[1])),
            float(cell),
            int(dims[0]),
            int(dims[1]),
            float(lo[2]),
        )

    @classmethod
    def for_metadata(
        cls, md: RunMetadata, cell: float | None = None, option: str = "--hazard-cell"
    ) -> "Raster":
        """The raster over a recording's domain: at `cell` (m), or at its LP grid cell."""
        lo, hi = md.domain.min, md.domain.max
        if cell is None:
            return cls.for_domain(lo, hi, md.grid.cell, explicit=False, option=option)
        return cls.for_domain(lo, hi, cell, explicit=True, option=option)

    def same_domain(self, other: "Raster", tol: float = 1e-9) -> str | None:
        """None when the two rasters cover the same domain, else how they differ."""
        a = np.array([*self.origin, *self.top, self.floor])
        b = np.array([*other.origin, *other.top, other.floor])
        if np.max(np.abs(a - b)) <= tol:
            return None
        return (
            f"A's domain is x {a[0]:g}..{a[2]:g}, y {a[1]:g}..{a[3]:g}, floor z {a[4]:g}; "
            f"B's x {b[0]:g}..{b[2]:g}, y {b[1]:g}..{b[3]:g}, floor z {b[4]:g} (m)"
        )


# ---------------------------------------------------------------------------- the bed
def rasterize_top(raster: Raster, vertices: np.ndarray, faces: np.ndarray, out: np.ndarray) -> int:
    """Raise `out` ((nx, ny), m) to the height of the triangles (vertices (V,3), faces (F,3)) at every
    cell centre their x-y projection holds (edges included; triangles seen edge-on skipped).
    Returns the centre tests done. HazardError past MAX_BED_TESTS (a forged mesh)."""
    v = np.asarray(vertices, dtype=float)
    tri = v[np.asarray(faces, dtype=np.int64)]  # (F,3,3)
    if tri.size == 0:
        return 0
    xc, yc = raster.centres()
    a0, e1, e2 = tri[:, 0, :2], tri[:, 1, :2] - tri[:, 0, :2], tri[:, 2, :2] - tri[:, 0, :2]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    lo, hi = tri[:, :, :2].min(axis=1), tri[:, :, :2].max(axis=1)
    # the centres inside [lo, hi] (edges included, within a hair)
    tol = _TOL * raster.cell
    i0 = np.searchsorted(xc, lo[:, 0] - tol, side="left")
    i1 = np.searchsorted(xc, hi[:, 0] + tol, side="right") - 1
    j0 = np.searchsorted(yc, lo[:, 1] - tol, side="left")
    j1 = np.searchsorted(yc, hi[:, 1] + tol, side="right") - 1
    ni, nj = np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)
    flat = np.abs(det) > 1e-12 * np.maximum(np.abs(e1).sum(axis=1) * np.abs(e2).sum(axis=1), 1e-300)
    count = np.where(flat, ni * nj, 0)
    total = int(count.sum())
    if total > MAX_BED_TESTS:
        raise HazardError(
            f"a mesh's triangles cover {total:,} cell centres, more than {MAX_BED_TESTS:,}: "
            "not rasterised (give a larger --hazard-cell)"
        )
    flat_out = out.reshape(-1)
    todo = np.flatnonzero(count)
    start = 0
    ends = np.cumsum(count[todo])
    while start < todo.size:
        base = ends[start - 1] if start else 0
        stop = max(int(np.searchsorted(ends, base + _BATCH, side="right")), start + 1)
        t = todo[start:stop]
        k = count[t]
        rep = np.repeat(t, k)
        local = np.arange(int(k.sum())) - np.repeat(np.cumsum(k) - k, k)
        ii = i0[rep] + local // nj[rep]
        jj = j0[rep] + local % nj[rep]
        px = xc[ii] - a0[rep, 0]
        py = yc[jj] - a0[rep, 1]
        d = det[rep]
        l1 = (px * e2[rep, 1] - py * e2[rep, 0]) / d
        l2 = (e1[rep, 0] * py - e1[rep, 1] * px) / d
        inside = (l1 >= -_TOL) & (l2 >= -_TOL) & (l1 + l2 <= 1 + _TOL)
        z = tri[rep, 0, 2] + l1 * (tri[rep, 1, 2] - tri[rep, 0, 2]) + l2 * (tri[rep, 2, 2] - tri[rep, 0, 2])
        np.maximum.at(flat_out, (ii * raster.ny + jj)[inside], z[inside])
        start = stop
    return total


def bed_heights(raster: Raster, meshes: Mapping, surfaces: Iterable[RecordedSurface]) -> np.ndarray:
    """(nx, ny) the bed (m): the highest of the domain floor, the terrain and the structures at each
    cell centre (see the module docstring)."""
    bed = np.full(raster.shape, raster.floor)
    tests = 0
    for s in surfaces:
        m = meshes.get(s.name)
        if m is None or s.kind not in (SurfaceKind.TERRAIN, SurfaceKind.STRUCTURE):
            continue
        tests += rasterize_top(raster, m.vertices, m.faces, bed)
        if tests > MAX_BED_TESTS:
            raise HazardError(
                f"the meshes' triangles cover more than {MAX_BED_TESTS:,} cell centres: not rasterised "
                "(give a larger --hazard-cell)"
            )
    return bed


def ground_heights(raster: Raster, meshes: Mapping, surfaces: Iterable[RecordedSurface]) -> np.ndarray | None:
    """(nx, ny) the ground (m): the terrain's top at each cell centre, the domain floor where the
    terrain has none; None without a terrain mesh (no ground to run up)."""
    terrain = [s for s in surfaces if s.kind == SurfaceKind.TERRAIN and meshes.get(s.name) is not None]
    if not terrain:
        return None
    ground = np.full(raster.shape, raster.floor)
    for s in terrain:
        m = meshes[s.name]
        rasterize_top(raster, m.vertices, m.faces, ground)
    return ground


def footprints(
    meshes: Mapping, surfaces: Iterable[RecordedSurface], kind: SurfaceKind = SurfaceKind.STRUCTURE
) -> dict[str, tuple[float, float, float, float]]:
    """Per structure (or surface of `kind`) with a mesh: its x-y bounding box (x0, y0, x1, y1), m."""
    out = {}
    for s in surfaces:
        m = meshes.get(s.name)
        if s.kind == kind and m is not None and len(m.vertices):
            b = np.asarray(m.bounds, dtype=float)
            out[s.name] = (float(b[0, 0]), float(b[0, 1]), float(b[1, 0]), float(b[1, 1]))
    return out


def _span(lo: float, hi: float, edges: np.ndarray, tol: float) -> slice:
    """The cells whose extent overlaps (lo, hi) by more than `tol`."""
    a = max(int(np.searchsorted(edges, lo + tol, side="right")) - 1, 0)
    b = min(int(np.searchsorted(edges, hi - tol, side="left")), edges.size - 1)
    return slice(a, max(a, b))


def strip_cells(raster: Raster, footprint, face: str) -> tuple[slice, slice]:
    """(x slice, y slice) of the row of cells lying fully outside the footprint's side `face` and
    overlapping its span (empty slices where the side is at the raster's edge)."""
    x0, y0, x1, y1 = footprint
    ex, ey = raster.edges()
    tol = _TOL * raster.cell
    normal, along = (ex, ey) if face in ("x-", "x+") else (ey, ex)
    lo, hi, a, b = (x0, x1, y0, y1) if face in ("x-", "x+") else (y0, y1, x0, x1)
    if face.endswith("-"):
        k = int(np.searchsorted(normal, lo + tol, side="right")) - 2  # the last cell ending at or before lo
    else:
        k = int(np.searchsorted(normal, hi - tol, side="left"))  # the first cell starting at or after hi
    row = slice(k, k + 1) if 0 <= k < normal.size - 1 else slice(0, 0)
    span = _span(a, b, along, tol)
    return (row, span) if face in ("x-", "x+") else (span, row)


def ring_mask(raster: Raster, footprint, cells: int) -> np.ndarray:
    """(nx, ny) bool: the cells whose centres lie outside the footprint and within `cells` cells of
    it (Chebyshev distance in x-y)."""
    x0, y0, x1, y1 = footprint
    xc, yc = raster.centres()
    dx = np.maximum(np.maximum(x0 - xc, xc - x1), 0.0)
    dy = np.maximum(np.maximum(y0 - yc, yc - y1), 0.0)
    dist = np.maximum(dx[:, None], dy[None, :])
    return (dist > 0) & (dist <= cells * raster.cell)
