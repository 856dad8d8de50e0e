"""Martin & Moyce's (1952) dam break (samples/dambreak.toml, a/40): the surge front against the
experiment and Ritter's bound, and where the released energy goes (tsim.cases.dambreak).

    python benchmarks/dambreak.py --threads 2

Prints, at each of the experiment's tabulated times T = t sqrt(g/a), the simulated front Z = x/a,
the measured one and the error (a table), then `error_max`, `error_min` (the largest ahead and
behind), `ritter_margin` (the least of 1 + 2T - Z over the run: >= 0 where the front never
outruns Ritter's ideal dry-bed front), the momentum balance's residual over the weight's impulse,
and the energy budget at the run's end: the potential energy released, what each mechanism took
(J; sim.energy: negative, taken from the fluid) and their share of the release.
"""

import argparse

import numpy as np

from tsim.cases import dambreak


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args()
    run = dambreak.run(threads=a.threads)
    ref = dambreak.martin_moyce()
    z = np.interp(ref[:, 0], run.T, run.Z)
    err = z / ref[:, 1] - 1.0
    print(f"particles={run.particles} lost={run.lost} wall_seconds={run.seconds:.1f}")
    print("     T   Z simulated   Z measured   error")
    for (t, zm), zs, e in zip(ref, z, err, strict=True):
        print(f"{t:6.3f} {zs:12.3f} {zm:12.3f} {e:+7.1%}")
    print(f"error_max={err.max():+.3f} error_min={err.min():+.3f}")
    print(f"ritter_margin={float(np.min(1.0 + 2.0 * run.T - run.Z)):.4f}")
    gravity = np.array([0.0, 0.0, -run.weight * run.t_end])
    residual = np.linalg.norm(run.momentum[-1] - run.momentum[0] - (gravity - run.impulse_log))
    print(f"momentum_residual={residual / (run.weight * run.t_end):.2e}")
    e0, e1 = run.energy[0], run.energy[-1]
    released = e0["potential"] - e1["potential"]
    taken = sum(e1[k] for k in ("pairs", "solids", "viscosity", "diffusion"))
    print(f"energy_at_t={e1['t']:.3f} released={released:.4g} kinetic={e1['kinetic'] - e0['kinetic']:.4g}")
    for k in ("solids", "viscosity", "diffusion", "pairs"):
        print(f"taken_{k}={-e1[k]:.4g}")
    print(f"taken_share={-taken / released:.4f}")
    return 0


if __name__ == "__main__":
    from bench_figures import run as run_figures

    run_figures(main)
