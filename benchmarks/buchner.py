"""Buchner's (2002) dam break: the pressure history on the downstream wall at 0.2 H, against his
measurement, and Lobovsky et al.'s (2014) sensor 1 (3 mm up) in the same run, plotted.

Buchner's column is H x 2H in a tank 5.366 H long, his probe on the far wall at 0.2 H: the
geometry of Lobovsky's tank (cases/lobovsky.py: H = 0.3 m, 1.61 m long, 0.15 m wide, free-
slip side walls, so the flow is the 2D one across the width). Each step's wall load on a patch
of 1.5 spacings around each sensor (the impulse log), raw and low-passed at the kernel's
resolution v_max / (2h) (analyze/load_filter.py, as tsim analyze reads a pressure gauge), to
T = t sqrt(g / H) = 7: the first impact, the run-up's plateau and the plunging return's second
peak (T = 5.8 in the experiment). Prints `name=value` lines; --plot writes the figure:

    python benchmarks/buchner.py --spacing 0.0125 --threads 2 --plot docs/img/buchner.png
"""

import argparse
import math
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from tsim.analyze import load_filter  # noqa: E402
from tsim.cases.lobovsky import H, measured, record_sensors  # noqa: E402

DATA = ROOT / "tests" / "data" / "buchner2002_dambreak_wall_pressure.csv"
PLATEAU = (3.0, 5.0)  # T: the run-up's quasi-steady load, between the impact and the return
RETURN = (5.3, 6.5)  # T: the plunging return's second peak
RISE = 0.3  # P that marks the first impact


def buchner() -> tuple[np.ndarray, np.ndarray]:
    """(T, P) of the digitised record, sorted by T (the digitiser's strokes go back and forth)."""
    rows = [r.split(",") for r in DATA.read_text().splitlines() if r and not r.startswith(("#", "T_"))]
    t = np.array([float(r[0]) for r in rows])
    p = np.array([float(r[1]) for r in rows])
    order = np.argsort(t, kind="stable")
    return t[order], p[order]


def figures(T: np.ndarray, P: np.ndarray) -> dict[str, float]:
    """First impact T, the plateau's mean P, the return's peak P and its T."""
    plateau = (T >= PLATEAU[0]) & (T <= PLATEAU[1])
    back = np.nonzero((T >= RETURN[0]) & (T <= RETURN[1]))[0]
    k = back[np.argmax(P[back])]
    return {
        "impact_T": float(T[np.argmax(P > RISE)]),
        "plateau_P": float(np.mean(P[plateau])),
        "return_peak_P": float(P[k]),
        "return_peak_T": float(T[k]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacing", type=float, default=0.0125)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--until", type=float, default=7.0, help="T = t sqrt(g/H) to run to")
    ap.add_argument("--plot", type=Path, default=None, help="write the figure (PNG) here")
    a = ap.parse_args()
    rec = record_sensors(a.spacing, threads=a.threads, until_T=a.until, heights=(0.003, 0.2 * H))
    t, T = rec["t"], rec["T"]
    fc = load_filter.pressure_cutoff_hz(rec["h"], rec["v_max"])
    print(f"particles={rec['particles']}")
    print(f"steps={rec['steps']}")
    print(f"wall_seconds={rec['wall_seconds']:.1f}")
    print(f"cutoff_hz={fc:.4g}")
    te, pe = buchner()
    exp = figures(te, pe)
    tu, pf = load_filter.lowpass(t, rec["wall"][1], fc)
    Tu = tu * math.sqrt(9.81 / H)
    sim = figures(Tu, pf)
    for k, v in exp.items():
        print(f"experiment_{k}={v:.4g}")
    for k, v in sim.items():
        print(f"filtered_{k}={v:.4g}")
        print(f"filtered_{k}_error={v / exp[k] - 1:+.3f}")
    print(f"raw_peak_P={rec['wall'][1].max():.4g}")
    # the histories' mean difference from the first impact on: the experiment's record is
    # linear between its samples
    m = (Tu >= exp["impact_T"]) & (Tu <= min(te[-1], Tu[-1]))
    print(f"filtered_mean_abs_difference_P={np.mean(np.abs(pf[m] - np.interp(Tu[m], te, pe))):.4g}")
    if a.plot is not None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(9, 7), dpi=100)
        axes = fig.subplots(2, 1, sharex=True)
        for ax, k, title, (tx, px), name in (
            (axes[0], 0, "Lobovsky et al. 2014, sensor 1 (3 mm up)", measured(), "Lobovsky"),
            (axes[1], 1, "Buchner 2002, probe at 0.2 H", (te, pe), "Buchner"),
        ):
            tu_k, pf_k = load_filter.lowpass(t, rec["wall"][k], fc)
            ax.plot(T, rec["wall"][k], lw=0.5, color="0.7", label="tsim, the wall's load per step (raw)")
            label = f"tsim, low-passed at {fc:.3g} Hz"
            ax.plot(tu_k * math.sqrt(9.81 / H), pf_k, lw=1.6, color="C0", label=label)
            ax.plot(tx, px, "o-", ms=2.5, lw=0.8, color="C3", label=f"{name} (digitised)")
            ax.set_ylim(-0.2, 4.0 if k == 0 else 2.0)
            ax.set_ylabel("p / (rho g H)")
            ax.set_title(title, fontsize="medium")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize="small", loc="upper left")
        axes[1].set_xlabel("T = t sqrt(g / H)")
        fig.suptitle(f"Dam break H = 0.3 m, spacing {a.spacing:g} m ({rec['particles']} particles)")
        fig.tight_layout()
        a.plot.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(a.plot)
        print(f"plot={a.plot}")


if __name__ == "__main__":
    from bench_figures import run

    run(main)
