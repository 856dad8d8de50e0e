"""Hazard maps: flow depth, speed, momentum flux and arrival time on a horizontal raster, and the
FEMA P-646 drag estimate for each structure (hazard.vti / .csv / _*.png, hazard_structures.csv).

What an engineer reads off a tsunami run is where the water went, how deep, how fast and how
hard it pushed: the inundation map. The conventions, in the order they are applied (the raster
and the bed first: analyze/raster.py):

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

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from tsim.analyze.raster import (
    HazardError,
    Raster,
    bed_heights,
    footprints,
    ground_heights,
    ring_mask,
    scene_number,
    strip_cells,
)
from tsim.analyze.summary import iter_frames
from tsim.record.reader import RunReader, printable
from tsim.sim.state import Frame, SurfaceKind

WET_THRESHOLD_SPACINGS = 0.5  # a cell is wet when its depth exceeds this many particle spacings
RING_CELLS = 3  # cells around a structure's footprint whose flow gives its direction
DRAG_COEFFICIENT = 2.0  # FEMA P-646: the drag coefficient Cd of rectangular buildings
BORE_FACTOR = 1.5  # FEMA P-646: the impulsive force of a bore on a flooded site / the drag force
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


STILL_WATER_TOLERANCE = 1e-9  # m: two volumes' tops this close are one level (written as one number)


def _finite(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def still_water_level(scene: Mapping) -> tuple[float | None, str, str]:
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

    A volume at rest is one of zero initial velocity: a moving block's top is the wave's crest.
    `scene`: the recording's scene tables (metadata.scene), untrusted in their shape."""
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
            ring = ring_mask(self.raster, fp, RING_CELLS)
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
            source = "option" if cell is not None else "grid" if raster.cell == md.grid.cell else "coarsened"
        meshes = reader.meshes() if meshes is None else meshes
        r = md.derived.get("r")  # the derived parameters are finite numbers (RunMetadata), if there
        spacing = 2 * r if r is not None else scene_number(md.scene, "fluid.spacing")
        rho0, rho_source = md.derived.get("rho0"), "derived.rho0"
        if rho0 is None:
            rho0, rho_source = scene_number(md.scene, "fluid.density"), "scene.fluid.density"
        still_water, still_water_source, still_water_basis = still_water_level(md.scene)
        return cls(
            raster,
            spacing=spacing,
            rho0=rho0,
            mass=md.derived.get("mass"),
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
