"""numba's first compilation: what a newcomer's first run pays before its first step.

    python benchmarks/compile.py --threads 2
    python benchmarks/compile.py --scene samples/tank.toml --duration 0.05

Runs `tsim record SCENE --duration D --rerun off -q` three times in fresh processes, each with
NUMBA_CACHE_DIR pointing at one new, empty folder: the first compiles every kernel the scene needs
and writes numba's cache there (a fresh install's first run), the next two load it (every run after
it). Prints each run's wall seconds, `compile_seconds` (the first run less the mean of the other
two: the compilation and the cache's writing), the cache's size and how many compiled
specialisations it holds (numba writes one .nbc file per specialisation: a function compiled for
two argument types counts twice).
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_figures import run


def timed(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="samples/coast.toml")
    ap.add_argument("--duration", type=float, default=0.04, help="simulated seconds of each run")
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "numba_cache"
        cache.mkdir()
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
        out = Path(tmp) / "run.mcap"
        cmd = [sys.executable, "-m", "tsim", "record", args.scene, "-o", str(out), "--overwrite"]
        cmd += ["--duration", str(args.duration), "--rerun", "off", "-q"]
        if args.threads is not None:
            cmd += ["--threads", str(args.threads)]
        cold = timed(cmd, env)
        files = [p for p in cache.rglob("*") if p.is_file()]
        size = sum(p.stat().st_size for p in files)
        specialisations = sum(1 for p in files if p.suffix == ".nbc")
        warm = [timed(cmd, env) for _ in range(2)]
    mean_warm = sum(warm) / len(warm)
    print(f"scene={args.scene}")
    print(f"duration={args.duration:g}")
    print(f"cold_seconds={cold:.1f}")
    print(f"warm_seconds={mean_warm:.1f}")
    print(f"warm_runs={', '.join(f'{w:.1f}' for w in warm)}")
    print(f"compile_seconds={cold - mean_warm:.1f}")
    print(f"cache_mb={size / 1e6:.1f}")
    print(f"specialisations={specialisations}")
    return 0


if __name__ == "__main__":
    run(main)
