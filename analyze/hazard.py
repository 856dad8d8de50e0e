"""Hazard maps: flow depth, speed, momentum flux and arrival time on a horizontal raster, and the
FEMA P-646 drag estimate for each structure (hazard.vti / .csv / _*.png, hazard_structures.csv).

What an engineer reads off a tsunami run is where the water went, how deep, how fast and how
hard it pushed: the inundation map. The conventions, in the order they are applied:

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
* **Depth.** h = the volume m / rho of the particles in the cell's column divided by the cell's
  area: the volume of water per unit area, exact for a full cell and robust to spray (one
  particle adds a fraction of a spacing). Each particle's volume is spread over the cells that its
  footprint, a square of one particle spacing centred on it (at most one cell), overlaps, in
  proportion to the overlap (the footprint clipped to the domain: a particle against a wall
  spreads only over the domain's side of it). Plain
  nearest-cell binning would alias: a cell of 2.05 spacings holds two or three columns of a
  lattice (+-20%); the footprints tile the water's plan area, so that a full cell reads its depth
  within about 2% on the HCP lattice and exactly on a square one. Water anywhere in the column
  counts (on a roof, in the air).
* **Velocity.** The volume-weighted mean horizontal velocity (vx, vy) of the same volumes; speed
  u = its norm; momentum flux h u^2 (m^3/s^2).
* **Wet.** h > WET_THRESHOLD_SPACINGS (0.5) particle spacings: more than half the water of one
  layer of particles (an HCP layer is 0.82 spacing thick) over the whole cell; a lone spray
  particle in a cell of the default size adds 0.17 spacing.
* **Over the run** (the analysed frames, in time order): max_depth over every frame;
  max_speed and max_momentum_flux over the frames in which the cell is wet (0 where it never
  is: the speed of a few spray particles is no flow speed); arrival_time the time of the first
  frame in which it is wet (NaN: never); ever_wet; initially_wet = wet in the first analysed
  frame. Areas (m^2, the cells' areas): ever wet, initially wet, and inundated
  = ever wet but dry at the first frame (the land the water reached).
* **Structures** (surfaces of kind structure, from their meshes): the footprint is the mesh's
  axis-aligned bounding box in x-y (exact for box buildings, larger than the building for other
  shapes). The flow near it is the direction of the sum, over the wet frames and the cells whose
  centres lie outside the footprint within RING_CELLS cells of it, of h u (vx, vy): the
  momentum-flux-weighted mean direction. Its seaward face is the footprint's side facing that
  flow (the side whose outward normal is the axis direction nearest to -flow); the strip is the
  row of cells lying fully outside that side and overlapping its span; B is that side's length.
  max depth and (h u^2)max are the largest run maxima over the strip's cells (the flow beside the
  building, so slowed by it: FEMA means the flow without it). The design drag force is FEMA
  P-646 (2012) eq. 6-5, F_d = 1/2 rho Cd B (h u^2)max, with Cd = 2 (rectangular buildings) and
  rho the run's rest density (derived rho0, the scene's fluid density; FEMA itself takes 1100
  kg/m^3 for water carrying sediment), and the impulsive force of a bore on a flooded site 1.5 F_d
  (eq. 6-7 as issue 12 cites it).

Memory: a few arrays of the raster's size; each frame is a few bincounts over its particles.
"""

import csv
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tsim.analyze.summary import AnalysisError, iter_frames
from tsim.record.reader import RecordedSurface, RunReader, printable
from tsim.sim.state import Frame, SurfaceKind

MAX_CELLS = 1_000_000  # raster cells at most (about 100 bytes each in memory, a CSV row each)
WET_THRESHOLD_SPACINGS = 0.5  # a cell is wet when its depth exceeds this many particle spacings
RING_CELLS = 3  # cells around a structure's footprint whose flow gives its direction
DRAG_COEFFICIENT = 2.0  # FEMA P-646: the drag coefficient Cd of rectangular buildings
BORE_FACTOR = 1.5  # FEMA P-646: the impulsive force of a bore on a flooded site / the drag force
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
UNITS = {
    "cell": "m",
    "bed": "m",
    "max_depth": "m",
    "max_speed": "m/s",
    "max_momentum_flux": "m^3/s^2",
    "arrival_time": "s",
    "area": "m^2",
    "wet_threshold": "m",
    "width": "m",
    "rho": "kg/m^3",
    "drag_force": "N",
    "bore_force": "N",
    "simulated_peak_force": "N",
}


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


def _number(md: Mapping, path: str) -> float | None:
    """The finite number at the dotted `path` of the metadata, or None."""
    node: object = md
    for part in path.split("."):
        node = node.get(part) if isinstance(node, Mapping) else None
    if isinstance(node, bool) or not isinstance(node, (int, float)) or not math.isfinite(node):
        return None
    return float(node)


def _vector(md: Mapping, path: str, n: int) -> np.ndarray:
    node: object = md
    for part in path.split("."):
        node = node.get(part) if isinstance(node, Mapping) else None
    try:
        v = np.asarray(node, dtype=float)
    except (TypeError, ValueError):
        v = np.zeros(0)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise HazardError(f"the recording's {path} is {printable(node)}: expected {n} finite numbers")
    return v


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
    def for_metadata(cls, md: Mapping, cell: float | None = None, option: str = "--hazard-cell") -> "Raster":
        """The raster over a recording's domain: at `cell` (m), or at its LP grid cell."""
        lo, hi = _vector(md, "domain.min", 3), _vector(md, "domain.max", 3)
        if cell is None:
            grid = _number(md, "grid.cell")
            if grid is None or not grid > 0:
                raise HazardError(f"the recording's grid.cell is {printable(md.get('grid'))}: give {option}")
            return cls.for_domain(lo, hi, grid, explicit=False, option=option)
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


STILL_WATER_TOLERANCE = 1e-9  # m: two volumes' tops this close are one level (written as one number)


def _finite(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def still_water_level(md: Mapping) -> tuple[float | None, str, str]:
    """The still-water level (m) runup is measured above, where it came from and how sure it is:
    (level, source, basis), basis one of

    - "declared": the scene's [terrain] still_water;
    - "inferred": the one top every [[water]] volume at rest has (a sea, a tank); the hazard maps
      call it a guess after all when the water at the start does not lie level at it (a dam on
      a dry beach: HazardAccumulator._check_level);
    - "guessed": what can only be a guess, said so: the volumes at rest have different tops (a dam
      behind a sea: the lowest, the sea's, is taken) or none is at rest (a tsunami started as a
      moving block: the lowest moving top, which is the wave's, not the sea's);
    - "none": no [[water]] volume (an inflow's scene without one), level None.

    A volume at rest is one of zero initial velocity: a moving block's top is the wave's crest."""
    scene = md.get("scene") or {}
    v = (scene.get("terrain") or {}).get("still_water")
    if _finite(v):
        return float(v), "terrain.still_water", "declared"
    vols = []  # (index, top, at rest)
    for i, w in enumerate(scene.get("water") or []):
        if not isinstance(w, Mapping):
            continue
        top, vel = w.get("max"), w.get("velocity", [0.0, 0.0, 0.0])
        if isinstance(top, list) and len(top) == 3 and _finite(top[2]):
            rest = isinstance(vel, list) and all(_finite(c) and c == 0 for c in vel)
            vols.append((i, float(top[2]), rest))
    if not vols:
        return None, "none", "none"
    resting = [(i, z) for i, z, rest in vols if rest]
    hint = "; declare [terrain] still_water"
    if resting:
        low = min(resting, key=lambda r: r[1])
        high = max(z for _, z in resting)
        names = ", ".join(f"water[{i}]" for i, _ in resting)
        if high - low[1] <= STILL_WATER_TOLERANCE:
            return low[1], f"the top of the [[water]] at rest ({names})", "inferred"
        return (
            low[1],
            f"the lowest top of the [[water]] volumes at rest, water[{low[0]}]'s (their tops "
            f"differ, {low[1]:.4g} to {high:.4g} m: a dam behind a sea?){hint}",
            "guessed",
        )
    low = min(vols, key=lambda r: r[1])
    return (
        low[1],
        f"no [[water]] volume is at rest: the top of water[{low[0]}], which moves (a wave's "
        f"crest, not the sea's level){hint}",
        "guessed",
    )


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


# ---------------------------------------------------------------------------- per structure
@dataclass(frozen=True)
class StructureHazard:
    """One structure's flow, seaward face and FEMA P-646 drag estimate (see the module docstring);
    None where its surroundings never got wet."""

    name: str
    footprint: tuple[float, float, float, float]  # x0, y0, x1, y1 (m), the mesh's x-y bounding box
    flow_direction: tuple[float, float] | None  # unit (x, y), momentum-flux-weighted, around it
    seaward_face: str | None  # "x-", "x+", "y-" or "y+": the footprint side facing the flow
    width: float | None  # B, the seaward face's length, m
    strip_cells: int  # cells in the strip just outside the seaward face
    max_depth: float | None  # m, the largest max_depth in the strip
    max_momentum_flux: float | None  # (h u^2)max, m^3/s^2, the largest in the strip
    rho: float  # kg/m^3
    drag_coefficient: float  # Cd
    drag_force: float | None  # F_d = 1/2 rho Cd B (h u^2)max, N (FEMA P-646 eq. 6-5)
    bore_force: float | None  # 1.5 F_d, N (eq. 6-7)
    simulated_peak_force: float | None = None  # N, the run's own peak force on it, when given

    def as_dict(self) -> dict:
        return {
            "footprint": list(self.footprint),
            "flow_direction": None if self.flow_direction is None else list(self.flow_direction),
            "seaward_face": self.seaward_face,
            "width": self.width,
            "strip_cells": self.strip_cells,
            "max_depth": self.max_depth,
            "max_momentum_flux": self.max_momentum_flux,
            "rho": self.rho,
            "drag_coefficient": self.drag_coefficient,
            "drag_force": self.drag_force,
            "bore_force": self.bore_force,
            "simulated_peak_force": self.simulated_peak_force,
        }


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


def ring_mask(raster: Raster, footprint, cells: int = RING_CELLS) -> np.ndarray:
    """(nx, ny) bool: the cells whose centres lie outside the footprint and within `cells` cells of
    it (Chebyshev distance in x-y)."""
    x0, y0, x1, y1 = footprint
    xc, yc = raster.centres()
    dx = np.maximum(np.maximum(x0 - xc, xc - x1), 0.0)
    dy = np.maximum(np.maximum(y0 - yc, yc - y1), 0.0)
    dist = np.maximum(dx[:, None], dy[None, :])
    return (dist > 0) & (dist <= cells * raster.cell)


def seaward_face(direction) -> str:
    """The footprint side facing a flow going `direction` (x, y): x- for a flow along +x, etc."""
    dx, dy = direction
    if abs(dx) >= abs(dy):
        return "x-" if dx > 0 else "x+"
    return "y-" if dy > 0 else "y+"


# ---------------------------------------------------------------------------- the maps
@dataclass
class HazardMaps:
    """A run's hazard raster (arrays (nx, ny), x first) and what it was made with."""

    raster: Raster
    bed: np.ndarray  # m
    max_depth: np.ndarray  # m, over every analysed frame
    max_speed: np.ndarray  # m/s, over the frames the cell was wet in (0: never wet)
    max_momentum_flux: np.ndarray  # m^3/s^2, likewise
    arrival_time: np.ndarray  # s, the first frame the cell was wet in; NaN never
    ever_wet: np.ndarray  # bool
    initially_wet: np.ndarray  # bool, wet in the first analysed frame
    flow: np.ndarray  # (nx, ny, 2) sum over the wet frames of h u (vx, vy), m^3/s^2
    spacing: float  # particle spacing, m
    wet_threshold: float  # m
    rho: float  # rest density, kg/m^3
    rho_source: str  # where rho came from in the recording
    footprints: dict[str, tuple[float, float, float, float]]  # per structure, x0 y0 x1 y1
    frames: int
    start_time: float | None
    end_time: float | None
    # "grid" (the run's LP cell), "coarsened" (it, made coarser to keep within MAX_CELLS), "option"
    # (the caller's) or "shared" (compare's raster of two runs)
    cell_source: str = "grid"
    # the water's edge on the ground per analysed frame (t, elevation, x, y), empty without a
    # terrain; the still-water level it is measured against and its source
    shoreline: list[tuple[float, float, float, float]] = field(default_factory=list)
    still_water: float | None = None
    still_water_source: str = "none"
    # "declared" | "inferred" | "guessed" | "none": how sure the level is (still_water_level)
    still_water_basis: str = "none"
    highest_ground: float | None = None  # m, the highest open ground of the raster

    def runup(self) -> dict | None:
        """summary.json's hazard.runup: the highest the water's edge reached on the ground above
        still water, when and where (None without a terrain or a still-water level)."""
        if not self.shoreline or self.still_water is None:
            return None
        k = int(np.argmax([row[1] for row in self.shoreline]))
        t, z, x, y = self.shoreline[k]
        return {
            "max_runup": z - self.still_water,
            "elevation": z,
            "time": t,
            "x": x,
            "y": y,
            "still_water": self.still_water,
            "still_water_source": self.still_water_source,
            "still_water_basis": self.still_water_basis,
            # the water's edge at the highest ground there is: the runup is at least this (the
            # flood went over the raster's land), not the height the wave would climb
            "reached_highest_ground": self.highest_ground is not None and z >= self.highest_ground - 1e-9,
            "definition": RUNUP_DEFINITION,
        }

    @property
    def area(self) -> np.ndarray:
        return self.raster.area()

    def areas(self) -> dict[str, float]:
        """m^2: the domain, ever wet, initially wet, inundated (ever wet, dry at the first frame)."""
        a = self.area
        return {
            "domain": float(a.sum()),
            "ever_wet": float(a[self.ever_wet].sum()),
            "initially_wet": float(a[self.initially_wet].sum()),
            "inundated": float(a[self.ever_wet & ~self.initially_wet].sum()),
        }

    def structures(self, peak_forces: Mapping[str, float] | None = None) -> list[StructureHazard]:
        """Per structure, its seaward face and drag estimate; `peak_forces` (name -> N): the run's
        own peak force on each, written beside the estimate."""
        out = []
        peaks = peak_forces or {}
        for name, fp in self.footprints.items():
            ring = ring_mask(self.raster, fp)
            v = self.flow[ring].sum(axis=0) if ring.any() else np.zeros(2)
            norm = float(np.hypot(*v))
            direction = face = width = depth = flux = fd = fb = None
            n = 0
            if norm > 0 and math.isfinite(norm):
                direction = (float(v[0] / norm), float(v[1] / norm))
                face = seaward_face(direction)
                x0, y0, x1, y1 = fp
                width = float(y1 - y0) if face in ("x-", "x+") else float(x1 - x0)
                si, sj = strip_cells(self.raster, fp, face)
                d, f = self.max_depth[si, sj], self.max_momentum_flux[si, sj]
                n = int(d.size)
                if n:
                    depth, flux = float(d.max()), float(f.max())
                    fd = 0.5 * self.rho * DRAG_COEFFICIENT * width * flux
                    fb = BORE_FACTOR * fd
            peak = peaks.get(name)
            out.append(
                StructureHazard(
                    name,
                    fp,
                    direction,
                    face,
                    width,
                    n,
                    depth,
                    flux,
                    self.rho,
                    DRAG_COEFFICIENT,
                    fd,
                    fb,
                    None if peak is None else float(peak),
                )
            )
        return out

    def summary(self, peak_forces: Mapping[str, float] | None = None) -> dict:
        """summary.json's `hazard` entry (no NaN: JSON has none)."""
        r = self.raster
        xc, yc = r.centres()

        def peak(a: np.ndarray) -> dict:
            if not np.any(a > 0):
                return {"value": 0.0, "x": None, "y": None}
            i, j = np.unravel_index(int(np.argmax(a)), a.shape)
            return {"value": float(a[i, j]), "x": float(xc[i]), "y": float(yc[j])}

        new = self.ever_wet & ~self.initially_wet
        arr = self.arrival_time[new]
        return {
            "cell": r.cell,
            "cell_source": self.cell_source,
            "shape": [r.nx, r.ny],
            "origin": list(r.origin),
            "floor": r.floor,
            "spacing": self.spacing,
            "wet_threshold": self.wet_threshold,
            "frames": self.frames,
            "start_time": self.start_time,
            "end_time": self.end_time,
            "area": self.areas(),
            "max_depth": peak(self.max_depth),
            "max_speed": peak(self.max_speed),
            "max_momentum_flux": peak(self.max_momentum_flux),
            "inundation_arrival": {  # of the cells dry at the first frame
                "first": float(arr.min()) if arr.size else None,
                "last": float(arr.max()) if arr.size else None,
            },
            "rho": self.rho,
            "rho_source": self.rho_source,
            "drag_coefficient": DRAG_COEFFICIENT,
            "bore_factor": BORE_FACTOR,
            "structures": {s.name: s.as_dict() for s in self.structures(peak_forces)},
            "runup": self.runup(),
            "units": UNITS,
            "conventions": CONVENTIONS,
        }

    def cell_arrays(self) -> dict[str, np.ndarray]:
        """The per-cell arrays of hazard.vti / hazard.csv, by name."""
        return {
            "bed": self.bed,
            "max_depth": self.max_depth,
            "max_speed": self.max_speed,
            "max_momentum_flux": self.max_momentum_flux,
            "arrival_time": self.arrival_time,
            "ever_wet": self.ever_wet.astype(np.uint8),
            "initially_wet": self.initially_wet.astype(np.uint8),
            "area": self.area,
        }


RUNUP_DEFINITION = (
    "the water's edge in a frame is the wet cell (depth above the wet threshold) of the highest "
    "ground (the terrain's top at the cell centre, no structure on it); runup = its elevation - the "
    "still-water level, and max_runup the largest over the analysed frames (a swash tongue thinner "
    "than the wet threshold is not counted; frames, not steps)"
)

CONVENTIONS = {
    "raster": "square cells from the domain's min corner (x, y); a cell's area is its part inside the domain",
    "bed": "highest of the terrain, the structures (their triangles at the cell centre) and the domain floor",
    "depth": "volume m/rho of the particles in the cell's column / the cell's area; each particle's volume "
    "spread over the cells its footprint (a square of one spacing) overlaps",
    "velocity": "volume-weighted mean (vx, vy) in the cell; speed its norm; momentum flux depth * speed^2",
    "wet": f"depth > {WET_THRESHOLD_SPACINGS} particle spacing",
    "maxima": "max_depth over every analysed frame; max_speed and max_momentum_flux over the frames the "
    "cell was wet in (0: never wet)",
    "arrival_time": "time of the first analysed frame in which the cell was wet (NaN, or null: never)",
    "inundated": "area of the cells ever wet but dry in the first analysed frame",
    "structures": "footprint = the mesh's x-y bounding box (exact for box buildings); flow direction = "
    f"momentum-flux-weighted mean velocity direction in the cells within {RING_CELLS} cells of it; "
    "seaward face = the footprint side facing the flow; strip = the row of cells fully outside that "
    "side; B = that side's length; drag_force = 1/2 rho Cd B (h u^2)max (FEMA P-646 eq. 6-5, Cd = 2), "
    "bore_force = 1.5 drag_force (eq. 6-7, a bore on a flooded site); simulated_peak_force = the run's "
    "own peak, by tsim analyze the force history's largest horizontal force of the water alone "
    "(debris contact not included: the codes take debris impact apart)",
}


class HazardAccumulator:
    """Streams frames into a HazardMaps (memory: a few arrays of the raster's size).

    rho0 (kg/m^3) is the run's rest density, `mass` the nominal particle mass for frames that carry
    none, `spacing` the particle spacing (m): the footprint's side and the wet threshold's unit."""

    def __init__(
        self,
        raster: Raster,
        *,
        spacing: float,
        rho0: float,
        mass: float | None = None,
        bed: np.ndarray | None = None,
        structure_footprints: Mapping[str, tuple[float, float, float, float]] | None = None,
        rho_source: str = "derived.rho0",
        cell_source: str = "grid",
        ground: np.ndarray | None = None,
        still_water: float | None = None,
        still_water_source: str = "none",
        still_water_basis: str = "none",
        paddles: Mapping[str, tuple[float, float, float, float]] | None = None,
    ) -> None:
        for what, x in (("spacing", spacing), ("rho0", rho0)):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not 0 < x < math.inf:
                raise HazardError(f"the recording's {what} is {printable(x)}: expected a positive number")
        self.raster = raster
        self.spacing = float(spacing)
        self.rho0 = float(rho0)
        self.mass = mass
        self.rho_source = rho_source
        self.cell_source = cell_source
        self.wet_threshold = WET_THRESHOLD_SPACINGS * self.spacing
        self.footprint = min(self.spacing, raster.cell)  # the particle's square, at most a cell
        self._area = raster.area().reshape(-1)
        self._edges = raster.edges()
        n = raster.n
        self.bed = np.full(raster.shape, raster.floor) if bed is None else np.asarray(bed, dtype=float)
        self.footprints = dict(structure_footprints or {})
        # runup: the ground where no structure stands on it (its bed is the ground's)
        self.ground = None if ground is None else np.asarray(ground, dtype=float).reshape(-1)
        self._open_ground = None if ground is None else self.bed.reshape(-1) <= self.ground + 1e-9
        self.still_water, self.still_water_source = still_water, still_water_source
        self.still_water_basis = still_water_basis
        self.paddles = dict(paddles or {})  # per wavemaker, its x-y box at rest: it holds water back
        self.shoreline: list[tuple[float, float, float, float]] = []
        xc, yc = raster.centres()
        self._centre = (np.repeat(xc, raster.ny), np.tile(yc, raster.nx))
        self.max_depth = np.zeros(n)
        self.max_speed = np.zeros(n)
        self.max_flux = np.zeros(n)
        self.arrival = np.full(n, np.nan)
        self.ever_wet = np.zeros(n, dtype=bool)
        self.initially_wet: np.ndarray | None = None
        self.flow = np.zeros((n, 2))
        self.frames = 0
        self.start_time: float | None = None
        self.end_time: float | None = None

    @classmethod
    def for_reader(
        cls,
        reader: RunReader,
        meshes: Mapping | None = None,
        *,
        cell: float | None = None,
        raster: Raster | None = None,
        option: str = "--hazard-cell",
    ) -> "HazardAccumulator":
        """The accumulator of a recording: its domain at `cell` (m; default its LP cell) or on
        `raster`, its bed and structures from `meshes` (default the recording's)."""
        md = reader.metadata
        if raster is not None:
            source = "shared"  # two runs' one raster (compare_rasters)
        else:
            raster = Raster.for_metadata(md, cell, option)
            grid = _number(md, "grid.cell")
            source = "option" if cell is not None else "grid" if raster.cell == grid else "coarsened"
        meshes = reader.meshes() if meshes is None else meshes
        r = _number(md, "derived.r")
        spacing = 2 * r if r is not None else _number(md, "scene.fluid.spacing")
        rho0, rho_source = _number(md, "derived.rho0"), "derived.rho0"
        if rho0 is None:
            rho0, rho_source = _number(md, "scene.fluid.density"), "scene.fluid.density"
        still_water, still_water_source, still_water_basis = still_water_level(md)
        return cls(
            raster,
            spacing=spacing,
            rho0=rho0,
            mass=_number(md, "derived.mass"),
            bed=bed_heights(raster, meshes, reader.surfaces),
            structure_footprints=footprints(meshes, reader.surfaces),
            rho_source=rho_source,
            cell_source=source,
            ground=ground_heights(raster, meshes, reader.surfaces),
            still_water=still_water,
            still_water_source=still_water_source,
            still_water_basis=still_water_basis,
            paddles=footprints(meshes, reader.surfaces, SurfaceKind.WAVEMAKER),
        )

    def _deposit(self, x: np.ndarray, y: np.ndarray, weights: list[np.ndarray]) -> list[np.ndarray]:
        """Per cell, the sum of each weight over the particles at (x, y), each spread over the cells its
        square footprint (clipped to the domain) overlaps, in proportion to the overlap."""
        r, w = self.raster, self.footprint
        idx, frac = [], []
        for p, o, n, edges in (
            (x, r.origin[0], r.nx, self._edges[0]),
            (y, r.origin[1], r.ny, self._edges[1]),
        ):
            a = np.clip(p - 0.5 * w, o, edges[-1])  # the footprint, clipped to the domain
            b = np.clip(p + 0.5 * w, o, edges[-1])
            i0 = np.clip(np.floor((a - o) / r.cell), 0, n - 1).astype(np.int64)
            inside = np.minimum(edges[i0 + 1], b) - a  # the footprint's part in cell i0
            f0 = np.divide(
                inside, b - a, out=np.ones_like(a), where=b > a
            )  # a footprint outside: its edge cell
            f0 = np.clip(f0, 0.0, 1.0)
            idx.append((i0, np.minimum(i0 + 1, n - 1)))
            frac.append((f0, 1.0 - f0))
        cells, share = [], []
        for ia, fa in zip(idx[0], frac[0], strict=True):
            for ib, fb in zip(idx[1], frac[1], strict=True):
                cells.append(ia * r.ny + ib)
                share.append(fa * fb)
        k = np.concatenate(cells)
        s = np.concatenate(share)
        return [np.bincount(k, weights=s * np.tile(wt, 4), minlength=r.n) for wt in weights]

    def add(self, frame: Frame) -> None:
        f = frame.fluid
        x = np.asarray(f.x, dtype=float).reshape(-1, 3)
        v = np.asarray(f.v, dtype=float).reshape(-1, 3)
        rho = np.asarray(f.rho, dtype=float)
        m = np.asarray(f.m, dtype=float) if f.m is not None else np.full(len(x), self.mass or np.nan)
        # an untrusted or blown-up frame: particles without a finite place, speed or volume go
        rho = np.where(np.isfinite(rho) & (rho > 0), rho, self.rho0)
        vol = m / rho
        ok = np.isfinite(x[:, :2]).all(axis=1) & np.isfinite(v[:, :2]).all(axis=1) & np.isfinite(vol)
        ok &= vol > 0
        if not ok.all():
            x, v, vol = x[ok], v[ok], vol[ok]
        vsum, px, py = self._deposit(x[:, 0], x[:, 1], [vol, vol * v[:, 0], vol * v[:, 1]])
        h = vsum / self._area
        has = vsum > 0
        ux = np.divide(px, vsum, out=np.zeros_like(px), where=has)
        uy = np.divide(py, vsum, out=np.zeros_like(py), where=has)
        speed = np.hypot(ux, uy)
        flux = h * speed * speed
        wet = h > self.wet_threshold
        np.maximum(self.max_depth, h, out=self.max_depth)
        self.max_speed[wet] = np.maximum(self.max_speed[wet], speed[wet])
        self.max_flux[wet] = np.maximum(self.max_flux[wet], flux[wet])
        new = wet & np.isnan(self.arrival)
        self.arrival[new] = frame.time
        self.ever_wet |= wet
        self.flow[wet, 0] += (h * speed * ux)[wet]
        self.flow[wet, 1] += (h * speed * uy)[wet]
        if self.ground is not None:
            edge = wet & self._open_ground
            if edge.any():
                k = int(np.argmax(np.where(edge, self.ground, -np.inf)))
                row = (
                    float(frame.time),
                    float(self.ground[k]),
                    float(self._centre[0][k]),
                    float(self._centre[1][k]),
                )
                self.shoreline.append(row)
        if self.initially_wet is None:
            self.initially_wet = wet.copy()
            self.start_time = float(frame.time)
            if self.still_water_basis == "inferred" and int(frame.index) == 0:
                self._check_level(wet)
        self.end_time = float(frame.time)
        self.frames += 1

    def _check_level(self, wet: np.ndarray) -> None:
        """At the run's start: an inferred level (the one top of the water at rest) is a guess
        after all when the water does not lie level at it. Water at rest at a level L covers every
        open cell beside it whose ground lies below L by more than the wet threshold and a spacing
        (the fill's stand-off from the ground, and the threshold the edge reads short by); a dry
        one there is beside a dam, or a column, not a sea. A paddle holds the water back: the cells
        within a cell of a wavemaker's box are not looked at (dry behind it)."""
        if self.ground is None or self.still_water is None:
            return
        w = wet.reshape(self.raster.shape)
        beside = np.zeros_like(w)
        beside[1:] |= w[:-1]
        beside[:-1] |= w[1:]
        beside[:, 1:] |= w[:, :-1]
        beside[:, :-1] |= w[:, 1:]
        ground = self.ground.reshape(w.shape)
        low = beside & ~w & self._open_ground.reshape(w.shape)
        low &= ground < self.still_water - self.wet_threshold - self.spacing
        xc, yc = (c.reshape(w.shape) for c in self._centre)
        grow = self.raster.cell
        for x0, y0, x1, y1 in self.paddles.values():
            low &= ~((xc > x0 - grow) & (xc < x1 + grow) & (yc > y0 - grow) & (yc < y1 + grow))
        if low.any():
            self.still_water_basis = "guessed"
            self.still_water_source += (
                f", but the dry ground beside it at the start lies as low as z = {ground[low].min():.4g} m: "
                "not water at rest at one level (a dam?); declare [terrain] still_water"
            )

    def result(self) -> HazardMaps:
        shape = self.raster.shape
        init = self.initially_wet if self.initially_wet is not None else np.zeros(self.raster.n, dtype=bool)
        return HazardMaps(
            raster=self.raster,
            bed=self.bed,
            max_depth=self.max_depth.reshape(shape),
            max_speed=self.max_speed.reshape(shape),
            max_momentum_flux=self.max_flux.reshape(shape),
            arrival_time=self.arrival.reshape(shape),
            ever_wet=self.ever_wet.reshape(shape),
            initially_wet=init.reshape(shape),
            flow=self.flow.reshape(*shape, 2),
            spacing=self.spacing,
            wet_threshold=self.wet_threshold,
            rho=self.rho0,
            rho_source=self.rho_source,
            footprints=self.footprints,
            frames=self.frames,
            start_time=self.start_time,
            end_time=self.end_time,
            cell_source=self.cell_source,
            shoreline=list(self.shoreline),
            highest_ground=(
                float(self.ground[self._open_ground].max())
                if self.ground is not None and self._open_ground.any()
                else None
            ),
            still_water=self.still_water,
            still_water_source=self.still_water_source,
            still_water_basis=self.still_water_basis,
        )


def hazard_maps(
    reader: RunReader,
    *,
    frames: slice | None = None,
    cell: float | None = None,
    raster: Raster | None = None,
    meshes: Mapping | None = None,
) -> HazardMaps:
    """The hazard maps of the selected frames of a recording (one frame in memory at a time), at
    `cell` (m; default the run's LP cell) or on `raster`."""
    acc = HazardAccumulator.for_reader(reader, meshes, cell=cell, raster=raster)
    for f in iter_frames(reader, frames):
        acc.add(f)
    return acc.result()


# ---------------------------------------------------------------------------- files
def image(maps_by_prefix: Mapping[str, HazardMaps], extra: Mapping[str, np.ndarray] | None = None):
    """pyvista ImageData of the raster (one cell thick in the plane z = floor; every cell one cell
    wide, the last column and row too) with every map's cell arrays, each name prefixed (prefix ""
    for a lone run), and `extra` arrays as named."""
    import pyvista as pv

    first = next(iter(maps_by_prefix.values()))
    r = first.raster
    img = pv.ImageData(
        dimensions=(r.nx + 1, r.ny + 1, 1), spacing=(r.cell, r.cell, 1.0), origin=(*r.origin, r.floor)
    )
    arrays: dict[str, np.ndarray] = {}
    for prefix, maps in maps_by_prefix.items():
        for name, a in maps.cell_arrays().items():
            arrays[prefix + name] = a
    arrays.update(extra or {})
    for name, a in arrays.items():  # VTK's cell order has x fastest: Fortran order of (nx, ny)
        img.cell_data[name] = np.ravel(a, order="F")
    return img


def write_csv(maps: HazardMaps, path: str | Path) -> Path:
    """hazard.csv: one row per cell, x fastest: the centre x, y (m) and the maps; arrival_time empty
    where the cell was never wet."""
    path = Path(path)
    xc, yc = maps.raster.centres()
    xx, yy = np.meshgrid(xc, yc, indexing="ij")
    cols = {
        "x": xx,
        "y": yy,
        "bed": maps.bed,
        "max_depth": maps.max_depth,
        "max_speed": maps.max_speed,
        "max_momentum_flux": maps.max_momentum_flux,
        "arrival_time": maps.arrival_time,
    }
    flat = [np.ravel(a, order="F") for a in cols.values()]
    text = [np.char.mod("%.9g", a) for a in flat]
    arrival = text[-1]
    arrival[np.isnan(flat[-1])] = ""
    wet = np.ravel(maps.ever_wet, order="F").astype(np.int64).astype(str)
    init = np.ravel(maps.initially_wet, order="F").astype(np.int64).astype(str)
    with open(path, "w", newline="") as f:
        f.write(",".join([*cols, "ever_wet", "initially_wet"]) + "\n")
        rows = np.stack([*text, wet, init], axis=1)
        f.writelines(",".join(row) + "\n" for row in rows)
    return path


STRUCTURE_COLUMNS = (
    "structure",
    "x0",
    "y0",
    "x1",
    "y1",
    "flow_x",
    "flow_y",
    "seaward_face",
    "width",
    "strip_cells",
    "max_depth",
    "max_momentum_flux",
    "rho",
    "drag_coefficient",
    "drag_force",
    "bore_force",
    "simulated_peak_force",
)


def write_structures_csv(structures: list[StructureHazard], path: str | Path) -> Path:
    """hazard_structures.csv: a row per structure (STRUCTURE_COLUMNS; m, m^3/s^2, kg/m^3, N), an empty
    cell where a value is undefined (never wet around it; no simulated peak force given)."""
    path = Path(path)
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(STRUCTURE_COLUMNS)
        for s in structures:
            d = s.flow_direction or (None, None)
            row = [
                s.name,
                *s.footprint,
                *d,
                s.seaward_face,
                s.width,
                s.strip_cells,
                s.max_depth,
                s.max_momentum_flux,
                s.rho,
                s.drag_coefficient,
                s.drag_force,
                s.bore_force,
                s.simulated_peak_force,
            ]
            w.writerow(["" if v is None else repr(v) if isinstance(v, float) else v for v in row])
    return path


# what each map shows: (field, colour bar label, colour map)
MAPS = {
    "depth": ("max_depth", "max flow depth h (m)", "Blues"),
    "speed": ("max_speed", "max depth-averaged speed u (m/s)", "viridis"),
    "momentum_flux": ("max_momentum_flux", "max momentum flux h u^2 (m^3/s^2)", "inferno_r"),
    "arrival": ("arrival_time", "arrival time (s)", "plasma"),
}


def _extent(r: Raster) -> tuple[float, float, float, float]:
    ex, ey = r.edges()
    return float(ex[0]), float(ex[-1]), float(ey[0]), float(ey[-1])


def _cells(ax, r: Raster, values: np.ndarray, **kw):
    """Per-cell values (nx, ny; masked cells left clear) on `ax` at the cells' true edges."""
    ex, ey = r.edges()
    return ax.pcolormesh(ex, ey, values.T, shading="flat", **kw)


def draw_bed(ax, maps: HazardMaps) -> None:
    """The bed on `ax` as a shaded greyscale relief (light from the north-west), x right, y up."""
    from matplotlib import cm
    from matplotlib.colors import LightSource

    bed = maps.bed.T
    span = float(np.ptp(bed))
    if span > 0:
        rgb = LightSource(azdeg=315, altdeg=45).shade(
            bed, cmap=cm.gray, blend_mode="soft", vert_exag=1.0, dx=maps.raster.cell, dy=maps.raster.cell
        )
    else:
        rgb = np.full((*bed.shape, 3), 0.8)
    ax.imshow(rgb, origin="lower", extent=_extent(maps.raster), interpolation="nearest", alpha=0.9)


def draw_structures(ax, maps: HazardMaps, structures: list[StructureHazard] | None = None) -> None:
    """Each structure's footprint outlined and named; its seaward face (when known) in magenta, a
    colour none of the maps' colour scales uses."""
    from matplotlib.patches import Rectangle

    for name, (x0, y0, x1, y1) in maps.footprints.items():
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="black", linewidth=0.8))
        ax.text(0.5 * (x0 + x1), 0.5 * (y0 + y1), printable(name), fontsize=5, ha="center", va="center")
    for s in structures or ():
        if s.seaward_face is None:
            continue
        x0, y0, x1, y1 = s.footprint
        x = {"x-": (x0, x0), "x+": (x1, x1)}.get(s.seaward_face, (x0, x1))
        y = {"y-": (y0, y0), "y+": (y1, y1)}.get(s.seaward_face, (y0, y1))
        ax.plot(x, y, color="magenta", linewidth=2.0)


def _map_axes(ax, maps: HazardMaps, title: str) -> None:
    ax.set_xlim(*_extent(maps.raster)[:2])
    ax.set_ylim(*_extent(maps.raster)[2:])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=9)


def _figure(maps: HazardMaps, panels: int):
    """A bare Figure (no pyplot: no GUI backend started) for `panels` maps stacked, 9 inches wide."""
    from matplotlib.figure import Figure

    x0, x1, y0, y1 = _extent(maps.raster)
    aspect = min(max((y1 - y0) / (x1 - x0), 0.1), 2.0)
    panel = 7.0 * aspect + 1.0  # inches: the map (7 wide beside its colour bar) and its labels
    return Figure(figsize=(9.0, min(panels * panel, 18.0)), dpi=130)


def plot_map(
    maps: HazardMaps,
    kind: str,
    path: str | Path,
    *,
    title: str = "",
    structures: list[StructureHazard] | None = None,
) -> Path:
    """One of MAPS over the shaded bed: dry cells (never wet) left clear, structures outlined and
    (but on the arrival map) their seaward faces marked (`structures`, default maps.structures())."""
    name, label, cmap = MAPS[kind]
    path = Path(path)
    values = np.ma.masked_where(~maps.ever_wet | np.isnan(getattr(maps, name)), getattr(maps, name))
    fig = _figure(maps, 1)
    ax = fig.add_subplot()
    draw_bed(ax, maps)
    if values.count():
        im = _cells(ax, maps.raster, values, cmap=cmap)
        fig.colorbar(im, ax=ax, label=label, shrink=0.8)
    else:
        ax.text(0.5, 0.5, "never wet", transform=ax.transAxes, ha="center")
    if kind != "arrival":
        structures = maps.structures() if structures is None else structures
    draw_structures(ax, maps, structures if kind != "arrival" else None)
    _map_axes(ax, maps, title or label)
    fig.tight_layout()
    fig.savefig(path)
    return path


def write_runup_csv(maps: HazardMaps, path: str | Path) -> Path:
    """runup.csv: the water's edge on the ground per analysed frame (t s, elevation m, runup m
    above still water, x and y m of its cell); runup empty without a still-water level."""
    path = Path(path)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "elevation", "runup", "x", "y"])
        for t, z, x, y in maps.shoreline:
            runup = repr(z - maps.still_water) if maps.still_water is not None else ""
            w.writerow([repr(t), repr(z), runup, repr(x), repr(y)])
    return path


def write_hazard(
    maps: HazardMaps,
    out_dir: str | Path,
    *,
    title: str = "",
    peak_forces: Mapping[str, float] | None = None,
) -> dict[str, Path]:
    """hazard.vti, hazard.csv, hazard_structures.csv and hazard_<map>.png for each of MAPS, in out_dir.
    Returns the paths by key: "hazard_vti", "hazard_csv", "hazard_structures_csv", "hazard_<map>_png"."""
    from tsim.analyze.vtk_export import write_vtk

    out = Path(out_dir)
    structures = maps.structures(peak_forces)
    files = {
        "hazard_vti": write_vtk(image({"": maps}), out / "hazard.vti"),
        "hazard_csv": write_csv(maps, out / "hazard.csv"),
        "hazard_structures_csv": write_structures_csv(structures, out / "hazard_structures.csv"),
    }
    if maps.shoreline:
        files["runup_csv"] = write_runup_csv(maps, out / "runup.csv")
    span = f"t = {maps.start_time:.4g} .. {maps.end_time:.4g} s" if maps.frames else ""
    for kind, (_, label, _) in MAPS.items():
        files[f"hazard_{kind}_png"] = plot_map(
            maps,
            kind,
            out / f"hazard_{kind}.png",
            title=f"{title}: {label}, {span}".strip(": ,"),
            structures=structures,
        )
    return files


# ---------------------------------------------------------------------------- two runs
@dataclass
class HazardComparison:
    """Two runs' hazard maps on one raster; B - A."""

    a: HazardMaps
    b: HazardMaps
    structures_a: list[StructureHazard] = field(default_factory=list)
    structures_b: list[StructureHazard] = field(default_factory=list)

    def difference(self) -> dict[str, np.ndarray]:
        """B - A per cell: depth, speed, momentum flux, arrival (NaN where a run never got wet)."""
        return {
            "difference_max_depth": self.b.max_depth - self.a.max_depth,
            "difference_max_speed": self.b.max_speed - self.a.max_speed,
            "difference_max_momentum_flux": self.b.max_momentum_flux - self.a.max_momentum_flux,
            "difference_arrival_time": self.b.arrival_time - self.a.arrival_time,
        }

    def summary(self) -> dict:
        """compare.json's `hazard`: each run's areas and maxima, per structure A, B and the change."""
        sa = {s.name: s for s in self.structures_a}
        sb = {s.name: s for s in self.structures_b}
        per = {}
        for name in list(sa) + [n for n in sb if n not in sa]:
            entry: dict[str, object] = {}
            for key in ("max_depth", "max_momentum_flux", "drag_force"):
                va = getattr(sa[name], key) if name in sa else None
                vb = getattr(sb[name], key) if name in sb else None
                change = vb - va if va is not None and vb is not None else None
                entry[key] = {
                    "a": va,
                    "b": vb,
                    "change": change,
                    "change_percent": 100.0 * change / va if change is not None and va else None,
                }
            entry["seaward_face"] = {
                "a": sa[name].seaward_face if name in sa else None,
                "b": sb[name].seaward_face if name in sb else None,
            }
            per[name] = entry
        area_a, area_b = self.a.areas(), self.b.areas()
        return {
            "written": True,
            "cell": self.a.raster.cell,
            "shape": [self.a.raster.nx, self.a.raster.ny],
            "wet_threshold": {"a": self.a.wet_threshold, "b": self.b.wet_threshold},
            "area": {k: {"a": area_a[k], "b": area_b[k], "change": area_b[k] - area_a[k]} for k in area_a},
            "runup": {"a": self.a.runup(), "b": self.b.runup()},
            "max_depth": {"a": float(self.a.max_depth.max()), "b": float(self.b.max_depth.max())},
            "max_momentum_flux": {
                "a": float(self.a.max_momentum_flux.max()),
                "b": float(self.b.max_momentum_flux.max()),
            },
            "structures": per,
            "units": UNITS,
        }


def compare_rasters(ra: Raster, rb: Raster, cell: float | None = None) -> Raster:
    """The one raster two runs are compared on: their shared domain at `cell` (m), by default the
    coarser of their own cells. HazardError when the domains differ."""
    why = ra.same_domain(rb)
    if why is not None:
        raise HazardError(f"hazard maps need the same domain: {why}")
    if cell is not None:
        lo, hi = (*ra.origin, ra.floor), (*ra.top, ra.floor)
        return Raster.for_domain(lo, hi, cell, explicit=True)
    return ra if ra.cell >= rb.cell else rb


def plot_comparison(cmp: HazardComparison, kind: str, path: str | Path, *, labels=("A", "B")) -> Path:
    """Three panels, top to bottom: A's and B's map of `kind` ("depth" or "momentum_flux") on one
    colour scale, and B - A in diverging colours centred on zero (red: B more), over A's bed."""
    from matplotlib.colors import Normalize

    name, label, cmap = MAPS[kind]
    path = Path(path)
    a, b = getattr(cmp.a, name), getattr(cmp.b, name)
    top = max(float(np.max(a, initial=0.0)), float(np.max(b, initial=0.0))) or 1.0
    diff = b - a
    either = cmp.a.ever_wet | cmp.b.ever_wet
    m = float(np.max(np.abs(diff[either]), initial=0.0)) or 1.0
    fig = _figure(cmp.a, 3)
    panels = [
        (cmp.a, np.ma.masked_where(~cmp.a.ever_wet, a), cmap, Normalize(0, top), f"A: {labels[0]}"),
        (cmp.b, np.ma.masked_where(~cmp.b.ever_wet, b), cmap, Normalize(0, top), f"B: {labels[1]}"),
        (cmp.b, np.ma.masked_where(~either, diff), "RdBu_r", Normalize(-m, m), "B - A"),
    ]
    for k, (maps, values, cm, norm, title) in enumerate(panels):
        ax = fig.add_subplot(3, 1, k + 1)
        draw_bed(ax, maps)
        im = _cells(ax, maps.raster, values, cmap=cm, norm=norm)
        fig.colorbar(im, ax=ax, label=("B - A: " if k == 2 else "") + label, shrink=0.8)
        draw_structures(ax, maps, cmp.structures_b if k else cmp.structures_a)
        _map_axes(ax, maps, title)
    fig.tight_layout()
    fig.savefig(path)
    return path


def write_comparison(cmp: HazardComparison, out_dir: str | Path, *, labels=("A", "B")) -> dict[str, Path]:
    """hazard_compare.vti (a_*, b_* and difference_* cell arrays), hazard_depth.png and
    hazard_momentum_flux.png (A, B and B - A) in out_dir; the paths by key."""
    from tsim.analyze.vtk_export import write_vtk

    out = Path(out_dir)
    img = image({"a_": cmp.a, "b_": cmp.b}, cmp.difference())
    files = {"vti": write_vtk(img, out / "hazard_compare.vti")}
    for kind in ("depth", "momentum_flux"):
        files[f"{kind}_png"] = plot_comparison(cmp, kind, out / f"hazard_{kind}.png", labels=labels)
    return files
