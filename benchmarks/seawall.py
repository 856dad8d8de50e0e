"""The seawall experiment (the paper's Fig. 3): one coast without and with a defence, per building.

Reads two recordings of the same coast (it never runs the solver), runs `tsim analyze` on each and
`tsim compare` on the pair, and prints what the manual's seawall tables hold, from their outputs:

    tsim record samples/coast.toml && tsim record samples/coast_seawall.toml
    python benchmarks/seawall.py runs/coast.mcap runs/coast_seawall.mcap

Per surface (figures `METRIC.surface`, a column a metric with --markdown): the net impulse |sum J|
(N s) without and with the defence and its change, the sum of the records' magnitudes sum |J|
and its change, the first contact (s) and the peak frame-mean force (N). Then, per structure
(as text): the flow at its seaward face, FEMA P-646's drag estimate from it, and the peak
horizontal force of the water in its force history (every step, N), raw and low-passed at the
structure's own frequency (analyze/load_filter.py); the hazard maps' lines (inundated area,
runup) and the gauges' peaks.
`-o DIR` (default runs/compare) is where `tsim compare` writes; each run's `tsim analyze` output
goes to its default folder, runs/<run name>/.
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

BUILDINGS = "the buildings"


def _analyze(mcap: Path) -> dict:
    """Run `tsim analyze` on one recording (rendering off) and read its summary.json."""
    out = mcap.with_suffix("")
    subprocess.run(
        [sys.executable, "-m", "tsim", "analyze", str(mcap), "-o", str(out), "-q", "--no-render"],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return json.loads((out / "summary.json").read_text())


def _change(a: float | None, b: float | None) -> str:
    if a is None or b is None or a == 0:
        return "-"
    return f"{(b - a) / abs(a) * 100:+.0f}%"


def _num(v: float | None, fmt: str = ".4g") -> str:
    return "-" if v is None else format(v, fmt)


def _kpa(pa: float | None) -> str:
    return "-" if pa is None else f"{pa / 1e3:.1f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("without", type=Path, help="the run without the defence (A)")
    ap.add_argument("with_", metavar="with", type=Path, help="the run with it (B)")
    ap.add_argument("-o", "--output", type=Path, default=Path("runs/compare"), help="tsim compare's folder")
    a = ap.parse_args()
    for path in (a.without, a.with_):
        if not path.is_file():
            print(f"error: {path}: no such recording (record it first, see --help)", file=sys.stderr)
            return 2
    summaries = [_analyze(a.without), _analyze(a.with_)]
    subprocess.run(
        [sys.executable, "-m", "tsim", "compare", str(a.without), str(a.with_), "-o", str(a.output)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    result = json.loads((a.output / "compare.json").read_text())
    print(f"without (A): {a.without.name}; with (B): {a.with_.name}")

    rows = {r["surface"]: r for r in result["surfaces"]}
    structures = [n for n, s in summaries[0]["surfaces"].items() if s["kind"] == "structure"]
    totals = {k: [0.0, 0.0] for k in ("total_impulse", "sum_abs_impulse")}
    for name in structures:
        r = rows[name]
        for k in totals:
            for i, side in enumerate("ab"):
                totals[k][i] += r[side][k] if r.get(side) else 0.0
    names = [*rows, BUILDINGS]
    for metric, label in (("total_impulse", "net_J"), ("sum_abs_impulse", "sum_abs_J")):
        for name in names:
            if name == BUILDINGS:
                va, vb = totals[metric]
            else:
                r = rows[name]
                va = r["a"][metric] if r.get("a") else None
                vb = r["b"][metric] if r.get("b") else None
            key = name.replace(" ", "_")
            print(
                f"{label}_without.{key}={_num(va)} {label}_with.{key}={_num(vb)} "
                f"{label}_change.{key}={_change(va, vb)}"
            )
    for metric, label, fmt in (("first_contact", "first", ".3f"), ("peak_force", "peak_frame_force", ".4g")):
        for name in rows:
            r = rows[name]
            va = r["a"][metric] if r.get("a") else None
            vb = r["b"][metric] if r.get("b") else None
            print(f"{label}_without.{name}={_num(va, fmt)} {label}_with.{name}={_num(vb, fmt)}")

    hazard = result["hazard"]
    print("in front of each structure (its seaward face's strip of cells), without -> with:")
    print(
        f"{'structure':<10} {'max depth m':>17} {'(h u^2)max m3/s2':>17} {'FEMA F_d N':>15} "
        f"{'peak water force N':>19} {'filtered N':>15}"
    )
    for name in structures:
        hs = hazard.get("structures", {}).get(name) if hazard.get("written") else None
        peaks = []
        for s in summaries:
            fh = s["surfaces"].get(name, {}).get("force_history", {})
            peaks.append(
                (
                    fh.get("peak_horizontal_fluid_force"),
                    fh.get("filtered", {}).get("peak_horizontal_fluid_force"),
                )
            )

        def pair(block: dict | None, fmt: str) -> str:
            return "-" if not block else f"{_num(block['a'], fmt)} -> {_num(block['b'], fmt)}"

        print(
            f"{name:<10} {pair(hs and hs['max_depth'], '.3f'):>17} "
            f"{pair(hs and hs['max_momentum_flux'], '.3g'):>17} "
            f"{pair(hs and hs['drag_force'], '.3g'):>15} "
            f"{_num(peaks[0][0], '.3g') + ' -> ' + _num(peaks[1][0], '.3g'):>19} "
            f"{_num(peaks[0][1], '.3g') + ' -> ' + _num(peaks[1][1], '.3g'):>15}"
        )
    if hazard.get("written"):
        area = hazard["area"]["inundated"]
        print(f"inundated area (dry at t = 0, wet at some frame): {area['a']:.2f} m^2 -> {area['b']:.2f} m^2")
        print(f"largest depth: {hazard['max_depth']['a']:.3f} m -> {hazard['max_depth']['b']:.3f} m")
        print(
            f"largest h u^2: {hazard['max_momentum_flux']['a']:.3f} -> "
            f"{hazard['max_momentum_flux']['b']:.3f} m^3/s^2"
        )
        ra, rb = hazard["runup"]["a"], hazard["runup"]["b"]
        print(
            f"runup above still water ({ra['still_water']:g} m, {ra['still_water_basis']}): "
            f"{ra['max_runup']:.3f} m at {ra['time']:.2f} s -> {rb['max_runup']:.3f} m at {rb['time']:.2f} s"
            + (" (the water reached the highest ground)" if ra["reached_highest_ground"] else "")
        )
    for name in summaries[0].get("gauges", {}):
        ga, gb = summaries[0]["gauges"][name], summaries[1].get("gauges", {}).get(name)
        if not gb:
            continue
        if "peak_pressure" in ga:
            fa, fb = ga.get("filtered", {}), gb.get("filtered", {})
            print(
                f"gauge {name} (pressure sensor): peak {_kpa(ga['peak_pressure'])} kPa "
                f"at {_num(ga['peak_pressure_time'], '.2f')} s "
                f"-> {_kpa(gb['peak_pressure'])} kPa at {_num(gb['peak_pressure_time'], '.2f')} s; "
                f"filtered at {_num(fa.get('cutoff_hz'), '.3g')} Hz: {_kpa(fa.get('peak_pressure'))} -> "
                f"{_kpa(fb.get('peak_pressure'))} kPa; "
                f"pressure impulse {_num(ga.get('pressure_impulse'), '.4g')} -> "
                f"{_num(gb.get('pressure_impulse'), '.4g')} Pa s"
            )
        elif "peak_level" in ga:
            print(
                f"gauge {name} (level): peak {_num(ga['peak_level'], '.3f')} m "
                f"at {_num(ga['peak_level_time'], '.2f')} s "
                f"-> {_num(gb.get('peak_level'), '.3f')} m at {_num(gb.get('peak_level_time'), '.2f')} s"
            )
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_figures import run

    run(main)
