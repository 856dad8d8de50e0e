"""Lobovsky et al. (2014) 3D dam break, H = 300 mm: the first impact on the far wall's lowest sensor
and its peak pressure, against the experiment (cases/lobovsky.py says how they are measured).
Prints `name=value` lines:

    python benchmarks/lobovsky.py --spacing 0.0125 --threads 2
"""

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from tsim.cases.lobovsky import experiment, pulse  # noqa: E402
from tsim.cases.lobovsky import run as run_case  # noqa: E402  (bench_figures.run is the script runner)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacing", type=float, default=0.0125)
    ap.add_argument("--kernel", default="wendland", choices=("wendland", "paper"))
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args()
    t_imp, p_peak, t_peak = experiment()
    out = run_case(a.spacing, a.kernel, a.threads)
    print(f"experiment_impact_T={t_imp:.3f}")
    print(f"experiment_peak_P={p_peak:.3f}")
    print(f"experiment_peak_T={t_peak:.3f}")
    duration, impulse = pulse()
    print(f"experiment_pulse_duration_T={duration:.3f}")
    print(f"experiment_pulse_impulse={impulse:.4f}")
    for k, v in out.items():
        print(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}")
    for name in ("sph", "wall"):
        print(f"{name}_impact_error={out[f'{name}_impact_T'] / t_imp - 1:+.3f}")
        print(f"{name}_peak_error={out[f'{name}_peak_P'] / p_peak - 1:+.3f}")
        print(f"{name}_filtered_peak_error={out[f'{name}_filtered_peak_P'] / p_peak - 1:+.3f}")
        print(f"{name}_filtered_peak_T_error={out[f'{name}_filtered_peak_T'] / t_peak - 1:+.3f}")
        print(f"{name}_pulse_impulse_error={out[f'{name}_pulse_impulse'] / impulse - 1:+.3f}")


if __name__ == "__main__":
    from bench_figures import run

    run(main)
