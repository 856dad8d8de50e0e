"""What the `tsim` commands print: errors (`tsim: error: ...`, and the exit codes that go with
them), how a recording ended, the impulse on each surface, an analysis's headline figures."""

import sys

EXIT_BAD_INPUT = 2  # the scene (or another input) is wrong: the message says where


EXIT_BLOWUP = 3  # the run became numerically unstable


def error(what: str, code: int = EXIT_BAD_INPUT) -> int:
    """Say `tsim: error: what` on stderr; the exit code `code`."""
    print(f"tsim: error: {what}", file=sys.stderr)
    return code


def interrupted() -> int:
    """Say so on stderr; the shell's exit code for SIGINT."""
    print("tsim: interrupted", file=sys.stderr)
    return 130


def print_impulses(names, impulse) -> None:
    import numpy as np

    print("impulse on each surface since t = 0 (N s):")
    for name, j in zip(names, impulse, strict=True):
        print(f"  {name:<16} |J| = {np.linalg.norm(j):10.4g}   J = [{j[0]:.4g}, {j[1]:.4g}, {j[2]:.4g}]")


def record_ended(result, name: str) -> int:
    """Say how a recording ended; its exit code."""
    files = f"{result.mcap_path}" + (f", {result.rrd_path}" if result.rrd_path else "")
    if result.status in ("blowup", "disk_full"):
        print(f"tsim: error: {result.message}", file=sys.stderr)
        print(f"tsim: kept the {result.frames} frames before it in {files}", file=sys.stderr)
        return EXIT_BLOWUP if result.status == "blowup" else EXIT_BAD_INPUT
    if result.status == "interrupted":
        print(
            f"tsim: {result.message}: {result.frames} frames (t = {result.sim_time:.4g} s) kept in {files}",
            file=sys.stderr,
        )
        return result.exit_code
    last = result.last_frame
    print(
        f"{name}: {result.frames} frames, t = {result.sim_time:.4g} s, "
        f"{last.stats.steps if last else 0} steps in {result.wall_time:.1f} s wall -> {files}"
    )
    print_impulses(result.surface_names, result.surface_impulse)
    return 0


def number(x, fmt: str = ".4g") -> str:
    """A number of summary.json as printed; None (a value that was not finite) as 'n/a'."""
    if isinstance(x, (int, float)):
        return format(x, fmt)
    return format("n/a", ">" + fmt.split(".")[0])


def print_hazard(h: dict) -> None:
    """The hazard maps' headline numbers (summary.json's `hazard`)."""
    from tsim.record.reader import printable

    a = h["area"]
    print(
        f"hazard maps ({h['shape'][0]} x {h['shape'][1]} cells of {h['cell']:.4g} m, wet above "
        f"{h['wet_threshold']:.3g} m): inundated {a['inundated']:.4g} m^2 (dry at the first frame), "
        f"wet at the first frame {a['initially_wet']:.4g} m^2; max depth {h['max_depth']['value']:.4g} m, "
        f"max speed {h['max_speed']['value']:.4g} m/s, "
        f"max h u^2 {h['max_momentum_flux']['value']:.4g} m^3/s^2"
    )
    r = h.get("runup")
    if r:
        top = (
            " (the highest ground there is: the water went over it all)"
            if r["reached_highest_ground"]
            else ""
        )
        basis = r.get("still_water_basis", "none")
        level = f"{r['still_water']:.4g} m, {basis}: {r['still_water_source']}"
        print(
            f"runup: the water's edge reached {r['max_runup']:+.4g} m above still water "
            f"({level}) at x = {r['x']:.4g} m, y = {r['y']:.4g} m, t = {r['time']:.4g} s{top}"
        )
    rows = [(n, s) for n, s in h["structures"].items() if s["drag_force"] is not None]
    if rows:
        print(
            f"FEMA P-646 drag F_d = 1/2 rho Cd B (h u^2)max at each structure's seaward face "
            f"(rho = {h['rho']:g} kg/m^3, Cd = {h['drag_coefficient']:g}):"
        )
        for name, s in rows:
            print(
                f"  {printable(name):<16} face {s['seaward_face']}  B = {s['width']:.4g} m  "
                f"h = {s['max_depth']:.4g} m  h u^2 = {s['max_momentum_flux']:.4g} m^3/s^2  "
                f"F_d = {s['drag_force']:.4g} N  bore 1.5 F_d = {s['bore_force']:.4g} N"
            )


def print_analysis(result, run) -> None:
    """`tsim analyze`'s report on the terminal: the recording's warnings, the frames analysed,
    each surface's impulse and peaks, the hazard maps' headline figures, the report's path and a
    model's prototype figures (`result` an AnalysisResult, `run` the recording's path)."""
    from tsim.record.reader import printable

    for w in result.warnings:
        print(f"tsim: warning: {printable(run)}: {printable(w)}", file=sys.stderr)
    s = result.summary
    a = s["analysed"]
    print(
        f"{printable(s['name'])}: {a['frames']} of {s['frames']} frames analysed "
        f"(frames {a['first_frame']}.."
        f"{a['last_frame']}, t = {a['start_time']:.4g} .. {a['end_time']:.4g} s) in "
        f"{result.seconds['total']:.1f} s -> {printable(result.out_dir)}"
    )
    fh = s.get("force_history") or {}
    head = "impulse on each surface (N s), peak frame-mean force (N)"
    if fh.get("recorded"):
        head += f"; peak of the force history ({fh['resolution']}): |fluid + contact|, the fluid's alone"
    print(head + ":")
    for name, v in s["surfaces"].items():
        peak = number(v["peak_force"], "10.4g") + (
            f" at t = {v['peak_force_time']:.4g} s" if v["peak_force_time"] is not None else ""
        )
        h = v.get("force_history") or {}
        if h.get("peak_force_time") is not None:
            peak += (
                f"   history {number(h['peak_force'], '10.4g')} at t = {h['peak_force_time']:.4g} s"
                f" (fluid {number(h['peak_fluid_force'])})"
            )
        print(
            f"  {printable(name):<16} |J| = {number(v['impulse_magnitude'], '10.4g')}   peak {peak}   "
            f"{v['records']} records"
        )
    print_hazard(s["hazard"])
    print(f"report: {printable(result.files['report'])}")
    proto = s.get("prototype")
    if proto:
        n = proto["scale"]
        peaks = [
            (name, v["force_history"]["peak_force"])
            for name, v in proto["surfaces"].items()
            if (v.get("force_history") or {}).get("peak_force")
        ]
        name, peak = max(peaks, key=lambda x: x[1]) if peaks else ("-", 0.0)
        print(
            f"prototype (the scene is a 1:{n:g} model; Froude: forces x {n**3:.4g}, impulses x "
            f"{n**3.5:.4g}, times x {n**0.5:.4g}): {proto['duration']:.4g} s, largest peak force "
            f"{peak:.4g} N on {printable(name)}; summary.json's `prototype` has the rest"
        )
