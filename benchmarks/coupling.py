"""Wall time per step of the bullet coupling (every particle a Bullet sphere) against constraints."""

import argparse
import time

from tsim.sim.scene import Scene, parse_scene
from tsim.sim.solver import Simulation


def tank(coupling: str, spacing: float) -> Scene:
    """A 0.2 m water cube resting in a tank of its own footprint (the tests' drop, no drop)."""
    return parse_scene(
        {
            "run": {"name": "coupling", "duration": 10.0, "fps": 50},
            "fluid": {"spacing": spacing, "coupling": coupling},
            "domain": {"min": [0, 0, 0], "max": [0.2, 0.2, 0.5]},
            "water": [{"min": [0, 0, 0], "max": [0.2, 0.2, 0.2]}],
        }
    )


def seconds_per_step(
    coupling: str, spacing: float, warmup: int, steps: int, threads: int
) -> tuple[int, float, dict[str, float]]:
    """(particles, wall seconds per step, seconds per step by phase) after `warmup` steps."""
    with Simulation(tank(coupling, spacing), threads=threads) as sim:
        for _ in range(warmup):  # numba loads its cached kernels; Bullet builds its contacts
            sim.step()
        sim.phase_seconds.clear()
        t0 = time.perf_counter()
        for _ in range(steps):
            sim.step()
        wall = (time.perf_counter() - t0) / steps
        return sim.state.n, wall, {k: v / steps for k, v in sim.phase_seconds.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--spacing", type=float, default=0.02, help="m (0.02: 1254 particles)")
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--threads", type=int, default=1, help="numba threads")
    args = ap.parse_args()
    per_step = {}
    for coupling in ("constraints", "bullet"):
        n, wall, phases = seconds_per_step(coupling, args.spacing, args.warmup, args.steps, args.threads)
        per_step[coupling] = wall
        top = ", ".join(f"{k} {1e3 * v:.2f}" for k, v in sorted(phases.items(), key=lambda kv: -kv[1]))
        print(
            f"{coupling}: {n} particles, {1e3 * wall:.2f} ms/step ({1e6 * wall / n:.2f} us per "
            f"particle-step); ms/step by phase: {top}"
        )
    print(f"speed_ratio={per_step['bullet'] / per_step['constraints']:.1f}")


if __name__ == "__main__":
    from bench_figures import run

    run(main)
