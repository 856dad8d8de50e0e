"""The free surface's extraction: VTK's flying edges against scikit-image's marching cubes on the
same colour field (analyze/surface.py), best of a few runs each. The field is a developed dam
break's colour field (a sphere of water falling onto a layer, smoothed over a few nodes) on a
grid of --nodes nodes. Prints `name=value` lines:

    python benchmarks/surface.py --nodes 3300000
"""

import argparse
import time

import numpy as np

from tsim.analyze.surface import free_surface
from tsim.sim.state import ColourField


def field(nodes: int) -> ColourField:
    """A colour field of about `nodes` nodes (a 2:1:1 box): a layer of water a quarter deep and
    a ball above it, each a tanh over 1.5 nodes of its distance (what the SPH colour field is:
    1 in the water, 0 in the air, a smooth step of a kernel's width between)."""
    n = max(8, int(round((nodes / 2) ** (1 / 3))))
    h = 1.0 / n
    x = h * np.arange(2 * n)
    y = z = h * np.arange(n)
    gx, gy, gz = np.meshgrid(x, y, z, indexing="ij")
    layer = 0.25 - gz
    ball = 0.2 - np.sqrt((gx - 0.7) ** 2 + (gy - 0.5) ** 2 + (gz - 0.6) ** 2)
    d = np.maximum(layer, ball)
    values = (0.5 * (1 + np.tanh(d / (1.5 * h)))).astype(np.float32)
    return ColourField(origin=np.zeros(3), spacing=h, values=values)


def best_of(fn, repeat: int) -> float:
    fn()
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nodes", type=int, default=3_300_000)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    cf = field(a.nodes)
    print(f"nodes={cf.values.size}")
    times = {}
    for method in ("vtk", "skimage"):
        surf = free_surface(cf, method=method)
        times[method] = best_of(lambda m=method: free_surface(cf, method=m), a.repeat)
        ms = 1e3 * times[method]
        print(f"{method}_ms={ms:.1f} {method}_triangles={surf.n_cells} {method}_area={surf.area:.6g}")
    print(f"skimage_over_vtk={times['skimage'] / times['vtk']:.2f}")
    print(f"faster={min(times, key=times.get)}")


if __name__ == "__main__":
    from bench_figures import run

    run(main)
