"""`tsim analyze`: one streaming pass over a recording writes VTK, heatmap, histogram, hazard maps,
summary, parquet."""

import json
import os
import re
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from tsim.analyze import vtk_export
from tsim.analyze.contacts_table import COLUMNS, ContactRows, create_table
from tsim.analyze.figure import FramePicker, render_overview
from tsim.analyze.froude import prototype_summary
from tsim.analyze.hazard import HazardAccumulator, HazardMaps
from tsim.analyze.hazard_files import write_hazard
from tsim.analyze.heatmap import (
    HeatmapAccumulator,
    HeatmapData,
    body_poses,
    heatmap_mesh,
    render_heatmap,
)
from tsim.analyze.histogram import ImpulseHistogram
from tsim.analyze.histories import ForcePeaks, LoadTables, pressure_cutoff
from tsim.analyze.report import write_run_report
from tsim.analyze.summary import (
    AnalysisError,
    SummaryAccumulator,
    frame_interval,
    frame_positions,
    iter_frames,
    json_safe,
)
from tsim.analyze.surface import SurfaceMethodError, check_method, free_surface
from tsim.record.reader import RunReader, printable
from tsim.sim.state import ContactLog

__all__ = ["AnalysisError", "AnalysisResult", "ContactTable", "analyze", "safe_name"]

DEFAULT_PARENT = Path("runs")  # analyze without -o writes runs/<safe_name(run name)>/
SERIES_MANIFEST = ".tsim-series.json"  # in vtk/: the per-frame files the last analysis wrote

SERIES = ("particles", "contacts", "colour", "surface")  # one .pvd each, in vtk/
_SERIES_EXT = {"particles": ".vtp", "contacts": ".vtp", "colour": ".vti", "surface": ".vtp"}
PARQUET_COLUMNS = COLUMNS  # contacts.parquet: the contacts table (analyze/contacts_table.py)


@dataclass
class AnalysisResult:
    """What analyze() wrote and found."""

    out_dir: Path
    summary: dict  # summary.json's content
    heatmap: dict[str, HeatmapData]  # per surface name
    files: dict[str, Path]  # "summary", "parquet", "histogram_csv", "histogram_png", "heatmap_vtp",
    #                         "heatmap_png" (absent when not rendered), "<series>_pvd", "hazard_vti",
    #                         "hazard_csv", "hazard_structures_csv", "hazard_<map>_png", "forces_csv",
    #                         "gauges_csv", "forces_<surface>_png", "gauges_level_png", "gauges_pressure_png",
    #                         "report" (report.html)
    frames: int  # frames analysed
    warnings: list[str] = field(default_factory=list)  # the reader's, then the analysis's own
    seconds: dict[str, float] = field(default_factory=dict)  # wall time per stage
    hazard: HazardMaps | None = None  # the hazard maps (analyze/hazard.py)


class ContactTable:
    """The impulse log streamed into a DuckDB contacts table on disk (bounded memory), then
    copied to parquet with PARQUET_COLUMNS."""

    def __init__(self, path: str | Path, surface_names: dict[int, str], *, batch_rows: int = 500_000):
        import duckdb

        self.path = Path(path)
        self._db = self.path.with_name(f".{self.path.stem}.tmp.duckdb")
        self._remove_db()
        self.con = duckdb.connect(str(self._db))
        create_table(self.con)
        self._rows = ContactRows(self.con, surface_names, batch_rows=batch_rows)

    @property
    def rows(self) -> int:
        """Rows written to the table so far."""
        return self._rows.rows

    def add(self, frame: int, c: ContactLog) -> None:
        self._rows.add(frame, c)

    def finish(self) -> Path:
        """Write the parquet file and drop the temporary database."""
        self._rows.flush()
        cols = ", ".join(f'"{c}"' for c in PARQUET_COLUMNS)
        # a plain scan keeps the log's row order; the path is a bound parameter, never SQL
        self.con.execute(f"COPY (SELECT {cols} FROM contacts) TO ? (FORMAT parquet)", [str(self.path)])
        self.close()
        return self.path

    def close(self) -> None:
        if self.con is not None:
            self.con.close()
            self.con = None
        self._remove_db()

    def _remove_db(self) -> None:
        for p in (self._db, self._db.with_name(self._db.name + ".wal")):
            p.unlink(missing_ok=True)


def safe_name(name: str) -> str:
    """A run name read from a recording (untrusted) as one harmless path component: every
    character but ASCII letters, digits, '_', '.', '-' becomes '_', leading dots go (no '..', no
    hidden folder), at most 100 characters; 'run' if nothing is left."""
    s = re.sub(r"[^A-Za-z0-9_.-]", "_", str(name)).lstrip(".")[:100]
    return s or "run"


def default_out_dir(name: str) -> Path:
    """runs/<safe_name(name)>, checked to be inside runs/ (it always is; the check is the proof)."""
    out = DEFAULT_PARENT / safe_name(name)
    parent = DEFAULT_PARENT.resolve()
    if out.resolve().parent != parent:
        raise AnalysisError(
            f"run name {name!r}: the output folder {out} would leave {DEFAULT_PARENT}/; give one with -o"
        )
    return out


def _series_file(vtk_dir: Path, name: str) -> Path | None:
    """`name` from a manifest if it is a per-frame file name tsim writes (series_NNNNN.ext, no
    folder part) and a regular file (not a link) in vtk/; else None."""
    for s in SERIES:
        stem = name[len(s) + 1 : -len(_SERIES_EXT[s])] if name.endswith(_SERIES_EXT[s]) else ""
        if name.startswith(f"{s}_") and re.fullmatch(r"-?[0-9]+", stem):
            p = vtk_dir / name
            return p if p.is_file() and not p.is_symlink() else None
    return None


def _clear_series(vtk_dir: Path) -> None:
    """Remove the per-frame files of an earlier analysis, so vtk/ holds exactly this one's.

    Only files tsim itself wrote are removed: those listed in vtk/.tsim-series.json, the manifest
    the earlier analysis wrote after its files, and only names of the form tsim gives them. A file
    a recording names, or one in vtk/ that no analysis listed, is never touched (files left by an
    analysis older than the manifest stay; the .pvd series list only the new ones)."""
    manifest = vtk_dir / SERIES_MANIFEST
    try:
        names = json.loads(manifest.read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return
    for n in names if isinstance(names, list) else []:
        p = _series_file(vtk_dir, n) if isinstance(n, str) else None
        if p is not None:
            p.unlink(missing_ok=True)
    manifest.unlink(missing_ok=True)


def _write_manifest(vtk_dir: Path, pvd: dict[str, list[tuple[float, str]]]) -> None:
    names = [f for entries in pvd.values() for _, f in entries]
    tmp = vtk_dir / (SERIES_MANIFEST + ".tmp")
    tmp.write_text(json.dumps({"files": names}) + "\n")
    os.replace(tmp, vtk_dir / SERIES_MANIFEST)


def analyze(
    path: str | Path,
    *,
    out_dir: str | Path | None = None,
    frames: slice | None = None,
    render: bool = True,
    progress: bool = False,
    figure_frame: int | None = None,
    max_record_size: int | None = None,
    strict: bool = False,
    hazard_cell: float | None = None,
    peak_forces: Mapping[str, float] | None = None,
    surface: str = "vtk",
) -> AnalysisResult:
    """Analyse the recording `path` in one pass, one frame in memory at a time, into `out_dir`
    (default runs/<run name>/): vtk/ (per frame particles, contacts, colour field, free surface;
    a .pvd per series; heatmap.vtp), heatmap.png (unless render=False), histogram.csv/.png,
    the hazard maps (hazard.vti, hazard.csv, hazard_structures.csv, hazard_<map>.png: see
    analyze/hazard.py; cells of `hazard_cell` m, default the run's LP cell), the force history
    and the gauges (forces.csv, gauges.csv, forces/<surface>.png per structure and body,
    gauges/level.png, gauges/pressure.png: see analyze/histories.py), summary.json,
    report.html (all of it on one self-contained page: analyze/report.py), contacts.parquet and
    overview.png (unless render=False: the paper's Fig. 2, of frame number
    `figure_frame`, default the frame with the largest impulse on the solids). `frames` selects
    frame positions (a slice; None: all). `peak_forces` (structure name -> N): each structure's
    simulated peak force, written beside its FEMA drag estimate (None: the force history's peak
    horizontal force of the water alone; left empty for a recording without one). `surface`: the
    free surface's extractor, "vtk" (flying edges) or "skimage" (marching cubes; analyze/surface.py).

    Raises RecordingError (not a tsim recording) and AnalysisError (no frame to analyse; a bad
    hazard_cell, HazardError, before any file is written). The reader's RecordingWarnings (a
    truncated file) are left to the caller's warning filters and are in the result's `warnings`
    and in summary.json."""
    t_start = time.perf_counter()
    seconds: dict[str, float] = {}
    try:
        check_method(surface)  # before anything is read or written
    except SurfaceMethodError as e:
        raise AnalysisError(str(e)) from None
    reader = RunReader(path, max_record_size=max_record_size, strict=strict)
    with reader:
        name = reader.run_name  # from the file: only ever printed (escaped) or passed through safe_name
        out = Path(out_dir) if out_dir is not None else default_out_dir(name)
        label = printable(name)
        vtk_dir = out / "vtk"
        surfaces = reader.surfaces
        names = {s.id: s.name for s in surfaces}
        meshes = reader.meshes()
        t0 = time.perf_counter()
        hazard = HazardAccumulator.for_reader(reader, meshes, cell=hazard_cell)  # HazardError: no file yet
        peaks = ForcePeaks.for_reader(reader, meshes)  # RecordingError (bad metadata): no file yet
        gauges = reader.metadata.gauges
        seconds["hazard_bed"] = time.perf_counter() - t0
        frame_iter = iter_frames(reader, frames)
        t0 = time.perf_counter()
        try:
            first = next(frame_iter)  # AnalysisError now, before any file is written
        except StopIteration:
            raise AnalysisError(f"{reader.path}: no complete frame in the selection") from None
        vtk_dir.mkdir(parents=True, exist_ok=True)
        _clear_series(vtk_dir)

        heat = HeatmapAccumulator.for_reader(reader, meshes)
        hist = ImpulseHistogram([s.name for s in surfaces], [s.id for s in surfaces])
        summ = SummaryAccumulator(surfaces, frame_interval(reader), peaks)
        loads = LoadTables(out, surfaces, gauges, peaks.rate, peaks.cutoffs, pressure_cutoff(reader))
        table = ContactTable(out / "contacts.parquet", names)
        picker = FramePicker(surfaces, figure_frame)
        pvd: dict[str, list[tuple[float, str]]] = {s: [] for s in SERIES}
        stage = dict.fromkeys(("read", "vtk", "surface", "accumulate"), 0.0)
        last_bodies = first.bodies
        written: list[str] = []  # the per-frame files, for the manifest even if the run stops
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(frame_positions(reader, frames)), unit="frame", file=sys.stderr)
        try:
            frame = first
            while frame is not None:
                t1 = time.perf_counter()
                stage["read"] += t1 - t0
                tag = f"{frame.index:05d}"
                files = {
                    "particles": vtk_export.particles_polydata(frame.fluid),
                    "contacts": vtk_export.contacts_polydata(frame.contacts, names),
                }
                if frame.colour is not None:
                    files["colour"] = vtk_export.colour_image(frame.colour)
                t2 = time.perf_counter()
                files["surface"] = free_surface(frame.colour, method=surface)
                t3 = time.perf_counter()
                for s, data in files.items():
                    fname = f"{s}_{tag}{_SERIES_EXT[s]}"
                    vtk_export.write_vtk(data, vtk_dir / fname)
                    pvd[s].append((frame.time, fname))
                    written.append(fname)
                t4 = time.perf_counter()
                heat.add(frame.contacts)
                hist.add(frame.contacts)
                summ.add(frame)
                hazard.add(frame)
                table.add(frame.index, frame.contacts)
                loads.add(frame.index, frame.forces, frame.gauges)
                picker.add(frame, files["surface"])
                last_bodies = frame.bodies
                t5 = time.perf_counter()
                stage["vtk"] += (t2 - t1) + (t4 - t3)
                stage["surface"] += t3 - t2
                stage["accumulate"] += t5 - t4
                if bar is not None:
                    bar.update(1)
                t0 = time.perf_counter()
                frame = next(frame_iter, None)
            reader.check_chunks()  # the chunks no frame needed (/scene): their CRC, once
            t0 = time.perf_counter()
            parquet = table.finish()
            stage["parquet"] = time.perf_counter() - t0
        finally:
            table.close()
            loads.close()
            if bar is not None:
                bar.close()
            try:
                _write_manifest(vtk_dir, {"all": [(0.0, f) for f in written]})
            except OSError:
                pass  # a full disk: the files stay until removed by hand, never another's
        seconds.update(stage)

        t0 = time.perf_counter()
        files_out: dict[str, Path] = {"parquet": parquet}
        files_out.update(loads.finish(title=label))  # forces.csv, gauges.csv, forces/*.png, gauges/*.png
        seconds["loads"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        for s in SERIES:
            files_out[f"{s}_pvd"] = vtk_export.write_pvd(vtk_dir / f"{s}.pvd", pvd[s])
        heatmap = heat.result()
        warnings = list(reader.warnings) + peaks.warnings()
        for surf, n in heat.unplaced.items():
            warnings.append(f"{n} impulse records on {surf} give a face its mesh lacks: not in the heatmap")
        hmesh, skipped = heatmap_mesh(meshes, heatmap, surfaces=surfaces, poses=body_poses(last_bodies))
        warnings += [f"heatmap: left out {s}" for s in skipped]
        files_out["heatmap_vtp"] = vtk_export.write_vtk(hmesh, vtk_dir / "heatmap.vtp")
        hist.write_csv(out / "histogram.csv")
        files_out["histogram_csv"] = out / "histogram.csv"
        files_out["histogram_png"] = hist.plot(
            out / "histogram.png", title=f"{label}: impulse records by |J|"
        )
        seconds["heatmap_histogram"] = time.perf_counter() - t0
        if render:
            t0 = time.perf_counter()
            try:
                files_out["heatmap_png"] = render_heatmap(
                    hmesh,
                    out / "heatmap.png",
                    surfaces=surfaces,
                    title=f"{label}: cumulative impulse, t = {summ.first.time:.4g} .. {summ.last.time:.4g} s",
                )
            except Exception as e:  # noqa: BLE001 - no OpenGL here must not cost the other outputs
                warnings.append(f"heatmap.png not rendered: {type(e).__name__}: {e}")
            try:
                domain = (reader.metadata.domain.min, reader.metadata.domain.max)
                png = render_overview(
                    out / "overview.png",
                    picker=picker,
                    meshes=meshes,
                    surfaces=surfaces,
                    histogram=hist,
                    domain=domain,
                    title=label,
                )
                if png is None:
                    warnings.append(
                        f"overview.png not rendered: frame {figure_frame} is not among the analysed frames"
                    )
                else:
                    files_out["overview_png"] = png
            except Exception as e:  # noqa: BLE001 - as above
                warnings.append(f"overview.png not rendered: {type(e).__name__}: {e}")
            seconds["render"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        maps = hazard.result()
        if peak_forces is None:  # the force history's: the water's peak horizontal force
            peak_forces = peaks.horizontal_fluid_peaks()
        hazard_files = write_hazard(maps, out, title=label, peak_forces=peak_forces)
        files_out.update(hazard_files)
        seconds["hazard"] = time.perf_counter() - t0
        summary = summ.result(reader, frames, warnings)
        if gauges:
            summary["gauges"] = loads.gauge_summary()
        summary["hazard"] = {
            **maps.summary(peak_forces),
            "files": {k: p.name for k, p in hazard_files.items()},
        }
        scale = reader.metadata.model_scale
        if scale is not None:
            summary["prototype"] = prototype_summary(summary, scale)
        summary, not_finite = json_safe(summary)
        if not_finite:
            what = f"summary.json: {len(not_finite)} values are not finite numbers, written as null: "
            warnings.append(what + ", ".join(printable(k) for k in not_finite[:5]))
            summary["warnings"] = [*summary["warnings"], warnings[-1]]
        files_out["summary"] = out / "summary.json"
        files_out["summary"].write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
        files_out["report"] = write_run_report(
            out,
            summary,
            files_out,
            recording=reader.path,
            scene=reader.metadata.scene,
            # not in summary.json, which a resumed run's analysis must reproduce to the bit
            wall_time=summ.last.stats.wall_time,
        )
    seconds["total"] = time.perf_counter() - t_start
    return AnalysisResult(
        out_dir=out,
        summary=summary,
        heatmap=heatmap,
        files=files_out,
        frames=summ.frames,
        warnings=warnings,
        seconds=seconds,
        hazard=maps,
    )
