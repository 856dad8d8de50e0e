"""The hazard maps' files: hazard.vti (the raster as VTK ImageData), hazard.csv,
hazard_structures.csv, runup.csv and hazard_<map>.png, each map drawn over the shaded bed with the
structures outlined; analyze/compare.py draws two runs' maps with the same pieces. Bare
matplotlib Figures: no pyplot, no GUI backend started."""

from __future__ import annotations

import csv
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tsim.analyze.raster import Raster
from tsim.record.reader import printable

if TYPE_CHECKING:
    from tsim.analyze.hazard import HazardMaps, StructureHazard

# what each map shows: (field, colour bar label, colour map)
MAPS = {
    "depth": ("max_depth", "max flow depth h (m)", "Blues"),
    "speed": ("max_speed", "max depth-averaged speed u (m/s)", "viridis"),
    "momentum_flux": ("max_momentum_flux", "max momentum flux h u^2 (m^3/s^2)", "inferno_r"),
    "arrival": ("arrival_time", "arrival time (s)", "plasma"),
}


def extent(r: Raster) -> tuple[float, float, float, float]:
    ex, ey = r.edges()
    return float(ex[0]), float(ex[-1]), float(ey[0]), float(ey[-1])


def draw_cells(ax, r: Raster, values: np.ndarray, **kw):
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
    ax.imshow(rgb, origin="lower", extent=extent(maps.raster), interpolation="nearest", alpha=0.9)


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


def map_axes(ax, maps: HazardMaps, title: str) -> None:
    ax.set_xlim(*extent(maps.raster)[:2])
    ax.set_ylim(*extent(maps.raster)[2:])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=9)


def map_figure(maps: HazardMaps, panels: int):
    """A bare Figure (no pyplot: no GUI backend started) for `panels` maps stacked, 9 inches wide."""
    from matplotlib.figure import Figure

    x0, x1, y0, y1 = extent(maps.raster)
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
    fig = map_figure(maps, 1)
    ax = fig.add_subplot()
    draw_bed(ax, maps)
    if values.count():
        im = draw_cells(ax, maps.raster, values, cmap=cmap)
        fig.colorbar(im, ax=ax, label=label, shrink=0.8)
    else:
        ax.text(0.5, 0.5, "never wet", transform=ax.transAxes, ha="center")
    if kind != "arrival":
        structures = maps.structures() if structures is None else structures
    draw_structures(ax, maps, structures if kind != "arrival" else None)
    map_axes(ax, maps, title or label)
    fig.tight_layout()
    fig.savefig(path)
    return path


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
