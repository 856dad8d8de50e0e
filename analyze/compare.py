"""tsim compare: two runs' per-surface impulse side by side, their difference on a shared terrain, and
their hazard maps on one raster (analyze/raster.py, analyze/hazard.py) with the difference."""

import csv
import json
import os
import sys
import warnings
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

from tsim.analyze.hazard_files import MAPS, draw_bed, draw_cells, draw_structures, image, map_axes, map_figure
from tsim.analyze.query import QueryError, connect_read_only, ensure_cache, surface_totals
from tsim.analyze.raster import HazardError, Raster, check_cell
from tsim.analyze.report import REPORT, write_compare_report
from tsim.analyze.summary import AnalysisError, SurfaceTotals
from tsim.record.reader import RecordingError, RecordingWarning, RunReader, printable

if TYPE_CHECKING:
    from tsim.analyze.hazard import HazardMaps, StructureHazard

TERRAIN = "terrain"
MESH_TOLERANCE = 1e-9  # m: the two terrains' bounds must agree to this
METRICS = ("total_impulse", "sum_abs_impulse", "peak_force")


@dataclass(frozen=True)
class SurfaceComparison:
    surface: str
    a: SurfaceTotals | None  # None: not a surface of run A
    b: SurfaceTotals | None

    def reduction(self, metric: str) -> float | None:
        """(A - B) / A in percent; None where a run lacks the surface or A is zero."""
        if self.a is None or self.b is None:
            return None
        va, vb = getattr(self.a, metric), getattr(self.b, metric)
        return (va - vb) / va * 100.0 if va != 0 else None

    @property
    def first_contact_delay(self) -> float | None:
        """B's first contact minus A's, s."""
        if self.a is None or self.b is None or self.a.first_contact is None or self.b.first_contact is None:
            return None
        return self.b.first_contact - self.a.first_contact


def compare_totals(a: dict[str, SurfaceTotals], b: dict[str, SurfaceTotals]) -> list[SurfaceComparison]:
    """A's surfaces in A's order, then those only B has."""
    names = list(a) + [n for n in b if n not in a]
    return [SurfaceComparison(n, a.get(n), b.get(n)) for n in names]


# ---------------------------------------------------------------------------- output
def _num(v: float | None, fmt: str = ".4g") -> str:
    return "-" if v is None else format(v, fmt)


def format_table(rows: list[SurfaceComparison]) -> str:
    head = [
        "surface",
        "|sum J| A",
        "|sum J| B",
        "red %",
        "sum|J| A",
        "sum|J| B",
        "red %",
        "Fmax A",
        "Fmax B",
        "red %",
        "first A",
        "first B",
    ]
    body = []
    for r in rows:
        cells = [printable(r.surface)]
        for m in METRICS:
            cells += [
                _num(getattr(r.a, m) if r.a else None),
                _num(getattr(r.b, m) if r.b else None),
                _num(r.reduction(m), ".1f"),
            ]
        cells += [
            _num(r.a.first_contact if r.a else None, ".4f"),
            _num(r.b.first_contact if r.b else None, ".4f"),
        ]
        body.append(cells)
    widths = [max(len(x[i]) for x in [head, *body]) for i in range(len(head))]
    lines = [
        "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(x, widths, strict=True))
        )
        for x in [head, *body]
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines) + (
        "\nimpulse in N s, peak frame-mean force in N, first contact in s; red % = (A - B) / A"
    )


def _totals_json(t: SurfaceTotals | None) -> dict | None:
    return None if t is None else asdict(t)


def to_json(path_a: Path, path_b: Path, rows: list[SurfaceComparison], difference: dict) -> dict:
    return {
        "a": str(path_a),
        "b": str(path_b),
        "units": {
            "total_impulse": "N s",
            "sum_abs_impulse": "N s",
            "peak_force": "N",
            "peak_force_t": "s",
            "first_contact": "s",
            "first_contact_delay": "s",
        },
        "surfaces": [
            {
                "surface": r.surface,
                "a": _totals_json(r.a),
                "b": _totals_json(r.b),
                "reduction_percent": {m: r.reduction(m) for m in METRICS},
                "first_contact_delay": r.first_contact_delay,
            }
            for r in rows
        ],
        "difference": difference,
    }


CSV_COLUMNS = (
    ["surface"]
    + [f"{run}_{m}" for m in (*METRICS, "first_contact") for run in "ab"]
    + [f"{m}_reduction_percent" for m in METRICS]
    + ["first_contact_delay", "a_records", "b_records"]
)


def write_csv(rows: list[SurfaceComparison], out: TextIO) -> None:
    """One row per surface; an empty cell where a run lacks the surface (or a value is undefined)."""
    w = csv.writer(out, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in rows:
        rec: dict[str, object] = {"surface": r.surface}
        for run, t in (("a", r.a), ("b", r.b)):
            for m in (*METRICS, "first_contact", "records"):
                rec[f"{run}_{m}"] = None if t is None else getattr(t, m)
        for m in METRICS:
            rec[f"{m}_reduction_percent"] = r.reduction(m)
        rec["first_contact_delay"] = r.first_contact_delay
        w.writerow(
            [
                "" if rec[c] is None else repr(rec[c]) if isinstance(rec[c], float) else rec[c]
                for c in CSV_COLUMNS
            ]
        )


# ---------------------------------------------------------------------------- the difference map
def same_mesh(ma, mb, tol: float = MESH_TOLERANCE) -> str | None:
    """None when two meshes are the same terrain (vertex and face counts, bounds within tol), else why not."""
    if len(ma.vertices) != len(mb.vertices):
        return f"vertex counts differ ({len(ma.vertices)} and {len(mb.vertices)})"
    if len(ma.faces) != len(mb.faces):
        return f"face counts differ ({len(ma.faces)} and {len(mb.faces)})"
    dev = float(np.max(np.abs(np.asarray(ma.bounds) - np.asarray(mb.bounds))))
    if not dev <= tol:
        return f"bounds differ by {dev:.3g} m (more than {tol:g})"
    return None


def difference_mesh(mesh, ja: np.ndarray, jb: np.ndarray):
    """pyvista PolyData of `mesh` with per-face cell data: impulse_a, impulse_b (|sum J|, N s),
    difference (B - A), and the summed vectors impulse_vector_a / _b."""
    import pyvista as pv

    faces = np.asarray(mesh.faces, dtype=np.int64)
    cells = np.column_stack([np.full(len(faces), 3, dtype=np.int64), faces]).ravel()
    poly = pv.PolyData(np.asarray(mesh.vertices, dtype=float), cells)
    a, b = np.linalg.norm(ja, axis=1), np.linalg.norm(jb, axis=1)
    poly.cell_data["impulse_a"] = a
    poly.cell_data["impulse_b"] = b
    poly.cell_data["difference"] = b - a
    poly.cell_data["impulse_vector_a"] = ja
    poly.cell_data["impulse_vector_b"] = jb
    return poly


def render_difference(poly, png: Path, title: str) -> None:
    """An off-screen render of the `difference` cell data, diverging colours centred on zero
    (blue: B took less)."""
    import pyvista as pv

    if not os.environ.get("DISPLAY"):  # VTK tries X first and warns before it falls back to EGL
        import vtk

        vtk.vtkLogger.SetStderrVerbosity(vtk.vtkLogger.VERBOSITY_ERROR)
    d = np.asarray(poly.cell_data["difference"])
    m = float(np.max(np.abs(d))) if d.size else 0.0
    m = m if m > 0 else 1.0
    pl = pv.Plotter(off_screen=True, window_size=(1200, 900))
    try:
        pl.set_background("white")
        pl.add_mesh(
            poly,
            scalars="difference",
            cmap="RdBu_r",
            clim=(-m, m),
            show_edges=False,
            scalar_bar_args={"title": "B - A: norm of sum J per face (N s)", "color": "black", "fmt": "%.3g"},
        )
        pl.add_text(title, font_size=10, color="black")
        pl.view_isometric()
        pl.screenshot(str(png))
    finally:
        pl.close()


# ---------------------------------------------------------------------------- the command
class _Warnings:
    """Prints each distinct warning about a file once (compare opens each run several times), and
    carries how the runs are read (RunReader's max_record_size and strict) to every opening."""

    def __init__(self, err: TextIO, **read_options) -> None:
        self.err = err
        self.read_options = read_options
        self.seen: set[tuple[str, str]] = set()

    def __call__(self, path: Path, msg: str) -> None:
        if (str(path), msg) not in self.seen:
            self.seen.add((str(path), msg))
            print(f"tsim: warning: {printable(path)}: {printable(msg)}", file=self.err)


@contextmanager
def _open_run(path: Path, err) -> Iterator[RunReader]:
    """The run, open; every warning it gave (on opening or while read) reported once at the end."""
    report = err if isinstance(err, _Warnings) else _Warnings(err)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning)
        run = RunReader(path, **report.read_options)
    try:
        with run, warnings.catch_warnings():
            warnings.simplefilter("ignore", RecordingWarning)
            yield run
    finally:
        for w in run.warnings:
            report(path, w)


def compare(
    path_a: str | Path,
    path_b: str | Path,
    out_dir: str | Path,
    *,
    err: TextIO | None = None,
    max_record_size: int | None = None,
    strict: bool = False,
    hazard_cell: float | None = None,
) -> tuple[list[SurfaceComparison], dict]:
    """Compare two recordings; writes report.html (all of it on one self-contained page:
    analyze/report.py), compare.json, compare.csv, heatmaps.png (both runs'
    heatmaps side by side on one colour scale), for a shared terrain difference.vtp and
    difference.png, and for a shared domain the hazard maps of both on one raster (cells of
    `hazard_cell` m, default the coarser of the runs' LP cells) with B - A: hazard_compare.vti,
    hazard_depth.png, hazard_momentum_flux.png, into out_dir. Returns the rows and the
    compare.json content (its `hazard`: each run's areas and, per structure, the depth and
    momentum flux at its seaward face; or why there are no hazard maps).
    Raises QueryError / RecordingError for unreadable input, HazardError for a bad hazard_cell."""
    if hazard_cell is not None:
        hazard_cell = check_cell(hazard_cell)
    err = sys.stderr if err is None else err
    report = _Warnings(err, max_record_size=max_record_size, strict=strict)
    err_stream = err
    err = report
    path_a, path_b, out_dir = Path(path_a), Path(path_b), Path(out_dir)
    raster = _hazard_raster(path_a, path_b, err, hazard_cell)  # a bad hazard_cell: before any file
    totals = []
    for p in (path_a, path_b):
        cache, warns = ensure_cache(p, log=err_stream, max_record_size=max_record_size, strict=strict)
        for w in warns:
            report(p, w)
        with connect_read_only(cache) as con:
            totals.append(surface_totals(con))
    rows = compare_totals(*totals)
    out_dir.mkdir(parents=True, exist_ok=True)
    difference = _difference(path_a, path_b, out_dir, err)
    heatmaps = _heatmaps(path_a, path_b, out_dir, err)
    hazard = _hazard(path_a, path_b, out_dir, err, raster)
    result = to_json(path_a, path_b, rows, difference)
    result["heatmaps"] = heatmaps
    result["hazard"] = hazard
    (out_dir / "compare.json").write_text(json.dumps(result, indent=1, allow_nan=False) + "\n")
    with open(out_dir / "compare.csv", "w", newline="") as f:
        write_csv(rows, f)
    write_compare_report(out_dir, result, path_a=path_a, path_b=path_b)
    return rows, result


def _terrain_mesh(run: RunReader):
    """The run's terrain mesh, or why it has none."""
    if TERRAIN not in {s.name for s in run.surfaces}:
        return f"{run.path.name} has no surface named {TERRAIN!r}"
    mesh = run.meshes().get(TERRAIN)
    return mesh if mesh is not None else f"{run.path.name} has no {TERRAIN!r} mesh attachment"


def face_impulse(run: RunReader, surface: str = TERRAIN) -> np.ndarray:
    """(F,3) per-face sum over the run's records of the impulse vector, N s (analyze.heatmap)."""
    from tsim.analyze.heatmap import accumulate_heatmap

    return np.asarray(accumulate_heatmap(run)[surface].impulse, dtype=float)


def _difference(path_a: Path, path_b: Path, out_dir: Path, err: TextIO) -> dict:
    with ExitStack() as stack:
        runs = [stack.enter_context(_open_run(p, err)) for p in (path_a, path_b)]
        meshes = [_terrain_mesh(r) for r in runs]
        for m in meshes:
            if isinstance(m, str):
                return {"written": False, "reason": m}
        why = same_mesh(*meshes)
        if why is not None:
            return {"written": False, "reason": f"the terrain meshes differ: {why}"}
        ja, jb = (face_impulse(r) for r in runs)
    poly = difference_mesh(meshes[0], ja, jb)
    vtp, png = out_dir / "difference.vtp", out_dir / "difference.png"
    poly.save(str(vtp))
    render_difference(poly, png, f"terrain: B - A\nA: {path_a.name}   B: {path_b.name}")
    a, b = np.linalg.norm(ja, axis=1), np.linalg.norm(jb, axis=1)
    return {
        "written": True,
        "vtp": str(vtp),
        "png": str(png),
        "faces": len(ja),
        "sum_impulse_a": float(a.sum()),
        "sum_impulse_b": float(b.sum()),
        "sum_difference": float((b - a).sum()),
        "max_abs_difference": float(np.abs(b - a).max()),
    }


def _heatmaps(path_a: Path, path_b: Path, out_dir: Path, err: TextIO) -> dict:
    """heatmaps.png: both runs' cumulative impulse heatmaps (every surface) side by side on one
    colour scale, A left, B right; heatmaps_structures.png the same, the camera on the structures
    and bodies of both (when there are any)."""
    from tsim.analyze.heatmap import (
        accumulate_heatmap,
        body_poses,
        heatmap_mesh,
        render_heatmaps,
        structure_bounds,
    )

    panels = []
    for label, p in (("A", path_a), ("B", path_b)):
        with _open_run(p, err) as run:
            poses = body_poses(run.frame(-1).bodies) if run.frame_count else None
            mesh, _ = heatmap_mesh(run.meshes(), accumulate_heatmap(run), surfaces=run.surfaces, poses=poses)
            panels.append((mesh, run.surfaces, f"{label}: {p.name}"))
    png, zoomed = out_dir / "heatmaps.png", out_dir / "heatmaps_structures.png"
    boxes = [b for b in (structure_bounds(m, s) for m, s, _ in panels) if b is not None]
    try:
        render_heatmaps(panels, png)
        if boxes:
            b = np.array(boxes).reshape(len(boxes), 3, 2)
            union = np.stack([b[:, :, 0].min(axis=0), b[:, :, 1].max(axis=0)], axis=1).ravel()
            render_heatmaps(panels, zoomed, bounds=union)
    except Exception as e:  # noqa: BLE001 - no OpenGL here must not cost the tables
        return {"written": False, "reason": f"{type(e).__name__}: {e}"}
    out = {"written": True, "png": str(png)}
    if boxes:
        out["structures_png"] = str(zoomed)
    return out


# ---------------------------------------------------------------------------- the hazard maps of two runs
@dataclass
class HazardComparison:
    """Two runs' hazard maps on one raster; B - A."""

    a: "HazardMaps"
    b: "HazardMaps"
    structures_a: list["StructureHazard"] = field(default_factory=list)
    structures_b: list["StructureHazard"] = field(default_factory=list)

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
        from tsim.analyze.hazard import UNITS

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
    fig = map_figure(cmp.a, 3)
    panels = [
        (cmp.a, np.ma.masked_where(~cmp.a.ever_wet, a), cmap, Normalize(0, top), f"A: {labels[0]}"),
        (cmp.b, np.ma.masked_where(~cmp.b.ever_wet, b), cmap, Normalize(0, top), f"B: {labels[1]}"),
        (cmp.b, np.ma.masked_where(~either, diff), "RdBu_r", Normalize(-m, m), "B - A"),
    ]
    for k, (maps, values, cm, norm, title) in enumerate(panels):
        ax = fig.add_subplot(3, 1, k + 1)
        draw_bed(ax, maps)
        im = draw_cells(ax, maps.raster, values, cmap=cm, norm=norm)
        fig.colorbar(im, ax=ax, label=("B - A: " if k == 2 else "") + label, shrink=0.8)
        draw_structures(ax, maps, cmp.structures_b if k else cmp.structures_a)
        map_axes(ax, maps, title)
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


def _hazard_raster(path_a: Path, path_b: Path, err, cell: float | None):
    """The raster both runs' hazard maps are made on (compare_rasters), or why there
    is none (a string: the domains differ, a recording without a readable domain). HazardError for
    a `cell` the shared domain cannot take (the caller's option)."""
    with ExitStack() as stack:
        runs = [stack.enter_context(_open_run(p, err)) for p in (path_a, path_b)]
        try:
            rasters = [Raster.for_metadata(r.metadata) for r in runs]
        except HazardError as e:
            return str(e)
    why = rasters[0].same_domain(rasters[1])
    if why is not None:
        return f"the two runs' domains differ: {why}"
    return compare_rasters(*rasters, cell)


def _hazard(path_a: Path, path_b: Path, out_dir: Path, err: TextIO, raster) -> dict:
    """Both runs' hazard maps on `raster` and B - A (hazard_compare.vti, hazard_depth.png,
    hazard_momentum_flux.png); compare.json's `hazard`, or why there is none (`raster` is the
    reason, a run has no frame or no readable fluid parameters)."""
    from tsim.analyze.hazard import HazardAccumulator
    from tsim.analyze.summary import iter_frames

    if isinstance(raster, str):
        return {"written": False, "reason": raster}
    maps = []
    try:
        for p in (path_a, path_b):
            with _open_run(p, err) as run:
                acc = HazardAccumulator.for_reader(run, raster=raster)
                for f in iter_frames(run):
                    acc.add(f)
                maps.append(acc.result())
    except AnalysisError as e:  # HazardError included
        return {"written": False, "reason": str(e)}
    cmp = HazardComparison(maps[0], maps[1], maps[0].structures(), maps[1].structures())
    files = write_comparison(cmp, out_dir, labels=(path_a.name, path_b.name))
    return {**cmp.summary(), **{k: str(p) for k, p in files.items()}}


def _format_hazard(h: dict) -> list[str]:
    """compare's text lines for the hazard maps."""
    if not h["written"]:
        return [f"no hazard maps compared: {printable(h['reason'])}"]
    a = h["area"]["inundated"]
    lines = [
        f"hazard maps on {h['shape'][0]} x {h['shape'][1]} cells of {h['cell']:.4g} m: inundated area "
        f"(dry at the first frame) A {a['a']:.4g} m^2, B {a['b']:.4g} m^2 (B - A {a['change']:+.4g}); "
        f"max depth A {h['max_depth']['a']:.4g} m, B {h['max_depth']['b']:.4g} m; max h u^2 "
        f"A {h['max_momentum_flux']['a']:.4g}, B {h['max_momentum_flux']['b']:.4g} m^3/s^2"
    ]
    if h["structures"]:
        lines.append("at each structure's seaward face (A, B, B - A): max depth (m), max h u^2 (m^3/s^2):")
    for name, s in h["structures"].items():
        d, f = s["max_depth"], s["max_momentum_flux"]
        face = s["seaward_face"]
        lines.append(
            f"  {printable(name):<16} face {face['a'] or '-'}/{face['b'] or '-'}  "
            f"h {_num(d['a'])} {_num(d['b'])} {_num(d['change'], '+.4g')}  "
            f"h u^2 {_num(f['a'])} {_num(f['b'])} {_num(f['change'], '+.4g')}"
            + (f" ({f['change_percent']:+.1f}%)" if f["change_percent"] is not None else "")
        )
    return lines


def run_cli(
    path_a: str,
    path_b: str,
    out_dir: str | None = None,
    *,
    out: TextIO | None = None,
    err: TextIO | None = None,
    **read,
) -> int:
    """`tsim compare`: 0, or 2 with the problem on `err`. `read`: compare()'s options (for reading
    the recordings: max_record_size, strict; hazard_cell)."""
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    target = Path(out_dir) if out_dir else Path(".")
    try:
        rows, result = compare(path_a, path_b, target, err=err, **read)
    except (QueryError, RecordingError, AnalysisError, ValueError) as e:
        print(f"tsim: error: compare: {printable(e)}", file=err)
        return 2
    except OSError as e:
        print(f"tsim: error: compare: cannot write {target}: {e}", file=err)
        return 2
    print(f"A: {path_a}\nB: {path_b}", file=out)
    print(format_table(rows), file=out)
    d = result["difference"]
    files = [target / REPORT, target / "compare.json", target / "compare.csv"]
    if d["written"]:
        files += [Path(d["vtp"]), Path(d["png"])]
        print(
            f"terrain difference (B - A, |sum J| per face, N s): sum {d['sum_difference']:.4g}, "
            f"largest {d['max_abs_difference']:.4g} over {d['faces']} faces",
            file=out,
        )
    else:
        print(f"no difference heatmap: {printable(d['reason'])}", file=out)
    h = result["heatmaps"]
    if h["written"]:
        files += [Path(h[k]) for k in ("png", "structures_png") if k in h]
    else:
        print(f"no side-by-side heatmaps: {h['reason']}", file=out)
    hz = result["hazard"]
    for line in _format_hazard(hz):
        print(line, file=out)
    if hz["written"]:
        files += [Path(hz[k]) for k in ("vti", "depth_png", "momentum_flux_png")]
    print("wrote " + ", ".join(str(f) for f in files), file=out)
    return 0
