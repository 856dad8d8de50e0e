"""report.html: one self-contained page per analysed run (tsim analyze) and per compared pair (tsim
compare), so that an engineer reads a run on one page instead of a dozen PNGs and CSVs.

Design. The page is rendered from a Jinja2 template shipped with the package
(analyze/templates/report.html.j2 for a run, compare.html.j2 for a pair, sharing _base.html.j2),
with autoescaping on: every name a recording gives (run, surface, gauge names are untrusted, see
analyze.pipeline.safe_name) reaches the page only through the template's escaping, and this module
writes no HTML at all. The context handed to the template is plain data taken from what the
analysis already wrote (summary.json's content, compare.json's, the files' paths): the page shows
the analysis's numbers, it computes none of its own beyond unit-free ratios.

Pictures are embedded as data: URIs (base64 PNG), so the page needs no other file and no network:
it can be mailed, archived, opened offline. A picture is embedded only when its file is there and
starts with the PNG signature; a missing one (--no-render, no OpenGL, a run without structures or
gauges) leaves its place to a sentence saying so, never a broken image. The bulky outputs (VTK
series, Parquet, CSV) are linked relative to the page, so the links work wherever the output
folder is moved, and the command that opens the run in Rerun is printed beside them.
"""

import base64
import math
import os
import shlex
from collections.abc import Mapping
from pathlib import Path

__all__ = ["REPORT", "image_uri", "write_compare_report", "write_run_report"]

REPORT = "report.html"  # the page's name in the output folder
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MAP_TITLES = {  # analyze/hazard.py's maps, in the order the page shows them
    "hazard_depth_png": "maximum depth",
    "hazard_speed_png": "maximum speed",
    "hazard_momentum_flux_png": "maximum momentum flux h u²",
    "hazard_arrival_png": "arrival time",
}
LINKED = (  # (files key, what it is) for the run's downloads, in the page's order
    ("particles_pvd", "particles per frame (VTK series, ParaView)"),
    ("contacts_pvd", "contact impulses per frame (VTK series)"),
    ("colour_pvd", "colour field per frame (VTK image series)"),
    ("surface_pvd", "free surface per frame (VTK series)"),
    ("heatmap_vtp", "cumulative impulse heatmap (VTK polydata)"),
    ("hazard_vti", "hazard maps (VTK image)"),
    ("parquet", "contacts table (Parquet)"),
    ("forces_csv", "force history (CSV)"),
    ("gauges_csv", "gauge samples (CSV)"),
    ("hazard_csv", "hazard maps per cell (CSV)"),
    ("hazard_structures_csv", "hazard at each structure (CSV)"),
    ("runup_csv", "water's edge per frame (CSV)"),
    ("histogram_csv", "impulse histogram (CSV)"),
    ("summary", "every figure of this page (JSON)"),
)


def _environment():
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("tsim.analyze", "templates"),
        autoescape=True,  # every value is escaped unless the template says otherwise (it never does)
        undefined=jinja2.StrictUndefined,  # a misspelt key fails the render instead of vanishing
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["g"] = _number
    return env


def _number(x, fmt: str = ".4g") -> str:
    """A figure as the page prints it; None or a non-finite number (null in summary.json) as '–'."""
    if not _is_number(x):
        return "–"
    return format(x, fmt)


def image_uri(path: str | Path | None) -> str | None:
    """The PNG at `path` as a data: URI, or None when there is no such file or it is not a PNG."""
    if path is None:
        return None
    try:
        data = Path(path).read_bytes()
    except OSError:
        return None
    if not data.startswith(PNG_SIGNATURE):
        return None
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _link(path: str | Path | None, folder: Path) -> str | None:
    """`path` relative to the page's folder (a URL path, '/' separated), None if there is no file."""
    if path is None or not Path(path).exists():
        return None
    return Path(os.path.relpath(Path(path).resolve(), folder.resolve())).as_posix()


def _table(x) -> Mapping:
    return x if isinstance(x, Mapping) else {}


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _scene_sentence(scene: Mapping, summary: Mapping) -> str:
    """The scene in one sentence, from the recording's resolved scene (its metadata's tables)."""
    scene = _table(scene)  # the recording's: any shape a forged file gives its tables
    domain = _table(scene.get("domain"))
    lo, hi = domain.get("min"), domain.get("max")
    spacing = _table(scene.get("fluid")).get("spacing")
    parts = [f"{summary['initial_particles']:,} water particles"]
    if _is_number(spacing):
        parts[0] += f" {spacing:g} m apart"
    if all(isinstance(v, list) and len(v) == 3 and all(map(_is_number, v)) for v in (lo, hi)):
        size = " × ".join(f"{b - a:g}" for a, b in zip(lo, hi, strict=True))
        parts[0] += f" in a {size} m domain"
    things = []
    if scene.get("terrain"):
        things.append("a terrain")
    for key, one, many in (
        ("structure", "structure", "structures"),
        ("body", "floating body", "floating bodies"),
        ("gauge", "gauge", "gauges"),
        ("wavemaker", "wavemaker", "wavemakers"),
        ("inflow", "inflow", "inflows"),
    ):
        n = len(v) if isinstance(v := scene.get(key), list) else 0
        if n:
            things.append(f"{n} {one if n == 1 else many}")
    if things:
        parts.append(
            "with " + (", ".join(things[:-1]) + " and " + things[-1] if len(things) > 1 else things[0])
        )
    run = _table(scene.get("run"))
    duration, fps = run.get("duration"), run.get("fps")
    tail = ""
    if _is_number(duration):
        tail = f", {duration:g} s simulated"
        if _is_number(fps):
            tail += f" at {fps:g} frames per second"
    return " ".join(parts) + tail + "."


def _view_commands(recording: Path) -> list[str]:
    """The shell commands that open the run in Rerun (tsim view, see tsim/cli.py)."""
    q = shlex.quote(str(recording))
    return [f"tsim view {q}", f"tsim view {q} --save {shlex.quote(recording.stem + '.rrd')}"]


def _structures(summary: Mapping, files: Mapping[str, Path]) -> list[dict]:
    """Per structure and body with a force plot or a FEMA estimate: its section's data."""
    fema = (summary.get("hazard") or {}).get("structures") or {}
    out = []
    for name, s in (summary.get("surfaces") or {}).items():
        if s.get("kind") not in ("structure", "body"):
            continue
        png = files.get(f"forces_{name}_png")
        out.append(
            {
                "name": name,
                "kind": s["kind"],
                "image": image_uri(png),
                "impulse": s.get("impulse") or [],
                "impulse_magnitude": s.get("impulse_magnitude"),
                "history": s.get("force_history") or {},
                "fema": fema.get(name),  # None: a body, or no hazard maps
            }
        )
    return out


def write_run_report(
    out_dir: str | Path,
    summary: Mapping,
    files: Mapping[str, Path],
    *,
    recording: str | Path,
    scene: Mapping,
    wall_time: float | None = None,
) -> Path:
    """Write out_dir/report.html for one analysed run: `summary` is summary.json's content,
    `files` AnalysisResult.files (what the analysis wrote, by key), `recording` the MCAP file,
    `scene` its resolved scene (RunReader.metadata.scene), `wall_time` the recording's wall-clock
    seconds at the last analysed frame (its /stats; None: not shown). Returns the page's path."""
    out = Path(out_dir)
    hazard = summary.get("hazard") or {}
    hfiles = {k: out / v for k, v in (hazard.get("files") or {}).items()}
    all_files = {**hfiles, **files}
    pictures = {
        "overview": image_uri(files.get("overview_png")),
        "heatmap": image_uri(files.get("heatmap_png")),
    }  # histogram.png is not shown: overview.png has the same histogram beside the frame
    maps = [{"title": t, "image": image_uri(all_files.get(k))} for k, t in MAP_TITLES.items()]
    gauges = [
        {"title": t, "image": image_uri(files.get(k))}
        for k, t in (("gauges_level_png", "free-surface level"), ("gauges_pressure_png", "pressure"))
    ]
    tables = _table(scene)
    context = {
        "title": f"{summary['name']}: tsim run report",
        "summary": summary,
        "scene_sentence": _scene_sentence(scene, summary),
        "wall_time": wall_time,
        "gauge_count": len(g) if isinstance(g := tables.get("gauge"), list) else 0,
        "pictures": pictures,
        "maps": maps,
        "hazard": hazard,
        "structures": _structures(summary, files),
        "gauges": [g for g in gauges if g["image"] is not None],
        "links": [
            {"href": h, "what": w, "name": Path(h).name}
            for k, w in LINKED
            if (h := _link(all_files.get(k), out)) is not None
        ],
        "recording": _link(recording, out),
        "view_commands": _view_commands(Path(recording)),
    }
    page = out / REPORT
    page.write_text(_environment().get_template("report.html.j2").render(context), encoding="utf-8")
    return page


def write_compare_report(
    out_dir: str | Path,
    result: Mapping,
    *,
    path_a: str | Path,
    path_b: str | Path,
) -> Path:
    """Write out_dir/report.html for `tsim compare A B`: `result` is compare.json's content (its
    per-surface rows, difference, heatmaps and hazard entries). Returns the page's path."""
    out = Path(out_dir)
    diff, heat, hazard = result["difference"], result["heatmaps"], result["hazard"]
    heatmaps = [  # two panels each: the page's width
        {
            "title": "cumulative impulse, A left, B right, one colour scale",
            "image": image_uri(heat.get("png")),
            "reason": heat.get("reason"),
        },
        {
            "title": "the same, the camera on the structures",
            "image": image_uri(heat.get("structures_png")),
            "reason": heat.get("reason") or "no structure or body in either run",
        },
    ]
    maps = [
        {
            "title": "terrain: B - A of the impulse per face",
            "image": image_uri(diff.get("png")),
            "reason": diff.get("reason"),
        },
        {
            "title": "maximum depth: A, B and B - A",
            "image": image_uri(hazard.get("depth_png")),
            "reason": hazard.get("reason"),
        },
        {
            "title": "maximum momentum flux h u²: A, B and B - A",
            "image": image_uri(hazard.get("momentum_flux_png")),
            "reason": hazard.get("reason"),
        },
    ]
    linked = [
        (out / "compare.json", "every figure of this page (JSON)"),
        (out / "compare.csv", "the per-surface table (CSV)"),
        (diff.get("vtp"), "terrain difference (VTK polydata)"),
        (hazard.get("vti"), "both runs' hazard maps and B - A (VTK image)"),
    ]
    context = {
        "title": "tsim compare: " + Path(path_a).name + " and " + Path(path_b).name,
        "a": {"name": Path(path_a).name, "href": _link(path_a, out), "view": _view_commands(Path(path_a))[0]},
        "b": {"name": Path(path_b).name, "href": _link(path_b, out), "view": _view_commands(Path(path_b))[0]},
        "table": result["surfaces"],
        "difference": diff,
        "hazard": hazard,
        "heatmaps": heatmaps,
        "maps": maps,
        "links": [
            {"href": h, "what": w, "name": Path(h).name}
            for p, w in linked
            if (h := _link(p, out)) is not None
        ],
    }
    page = out / REPORT
    page.write_text(_environment().get_template("compare.html.j2").render(context), encoding="utf-8")
    return page
