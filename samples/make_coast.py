"""Write the laboratory-scale urban coastline of samples/coast*.toml: terrain, seawall, buildings, and
the wavemaker samples' paddle record."""

# Rerun with `python samples/make_coast.py` (or `--out DIR`): the meshes are a pure function of the
# constants below, written without any randomness, so the output is the same byte for byte.
#
# Coordinates in metres, x towards the shore, y along it, z up; the terrain's bounding-box minimum
# corner is the origin (already docked), so the scene files use these coordinates as they are.
# Scale about 1:50: a 4 m x 1.5 m flume holds a 200 m x 75 m stretch of coast.
#
#   x = 0 ......... offshore, flat seabed at z = 0 (the domain floor)
#   x = TOE(y) .... the seabed starts rising (a shallow bay: the toe lies farther out at the sides)
#   x = 2.0 ....... the beach begins, z = 0.08 (seabed slope about 1:15)
#   x = 2.5 ....... crest of the beach, the promenade at z = 0.16 (beach slope 1:6.25); seawall here
#   x = 2.8-3.85 .. three rows of buildings with 0.15 m streets between them
#   x = 4.0 ....... landward end of the flume (left open by the scenes: the water flows out)

from __future__ import annotations

import argparse
import math
import struct
from pathlib import Path

import numpy as np
import trimesh

LENGTH = 4.0  # m, along x (offshore to inland)
WIDTH = 1.5  # m, along y (alongshore)
DX, DY = 0.05, 0.1  # m, terrain grid spacing: 81 x 16 vertices, 2400 triangles
BEACH_X, BEACH_Z = 2.0, 0.08  # m, where the seabed slope turns into the steeper beach
PROMENADE_X, PROMENADE_Z = 2.5, 0.16  # m, front edge and height of the flat promenade
EMBED = 0.01  # m, buildings and seawall are sunk this far into the ground (no gap underneath)

# Seawall: a trapezoidal prism along the whole front of the promenade, wall to wall.
SEAWALL_X = PROMENADE_X  # m, foot of its sea face
SEAWALL_BASE, SEAWALL_TOP = 0.08, 0.04  # m, widths at the foot and at the crest
SEAWALL_HEIGHT = 0.08  # m, crest above the promenade

# Buildings: (name, x0, x1, y0, y1, eaves height above the promenade, roof), m.
# roof: "flat", or "ridge_x" / "ridge_y" for a pitched roof whose ridge runs along x / y,
# rising ROOF_RISE above the eaves.
ROOF_RISE = 0.06  # m
BUILDINGS = (
    ("block_a1", 2.80, 3.05, 0.15, 0.45, 0.20, "flat"),
    ("block_a2", 2.80, 3.05, 0.60, 0.90, 0.16, "ridge_y"),
    ("block_a3", 2.80, 3.05, 1.05, 1.35, 0.24, "flat"),
    ("block_b1", 3.20, 3.45, 0.15, 0.45, 0.18, "ridge_x"),
    ("block_b2", 3.20, 3.45, 0.60, 0.90, 0.34, "flat"),
    ("block_b3", 3.20, 3.45, 1.05, 1.35, 0.18, "ridge_y"),
    ("block_c1", 3.60, 3.85, 0.15, 0.90, 0.22, "flat"),
    ("block_c2", 3.60, 3.85, 1.05, 1.35, 0.20, "ridge_x"),
)


def seabed_toe(y: np.ndarray) -> np.ndarray:
    """x where the flat offshore seabed starts to rise, m: 1.0 mid-bay, 0.6 at the flume sides."""
    u = (y - 0.5 * WIDTH) / (0.5 * WIDTH)
    return 1.0 - 0.4 * u * u


def terrain_height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Ground height z(x, y), m: flat seabed, seabed slope, beach, flat promenade."""
    toe = seabed_toe(y)
    seabed = BEACH_Z * np.clip((x - toe) / (BEACH_X - toe), 0.0, 1.0)
    beach = (PROMENADE_Z - BEACH_Z) * np.clip((x - BEACH_X) / (PROMENADE_X - BEACH_X), 0.0, 1.0)
    return seabed + beach


def terrain() -> tuple[np.ndarray, np.ndarray]:
    """Open heightfield: vertices (V,3) and faces (F,3), counter-clockwise seen from above."""
    nx = round(LENGTH / DX) + 1
    ny = round(WIDTH / DY) + 1
    xs = np.linspace(0.0, LENGTH, nx)
    ys = np.linspace(0.0, WIDTH, ny)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")  # vertex (i, j) has index i * ny + j
    v = np.stack([gx.ravel(), gy.ravel(), terrain_height(gx, gy).ravel()], axis=1)
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
    a = (i * ny + j).ravel()
    b, c, d = a + ny, a + ny + 1, a + 1  # (i+1, j), (i+1, j+1), (i, j+1)
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v, faces


def prism(profile: np.ndarray, y0: float, y1: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed prism: a convex (x, z) polygon, counter-clockwise seen from -y, extruded y0..y1."""
    k = len(profile)
    front = np.column_stack([profile[:, 0], np.full(k, y0), profile[:, 1]])
    back = np.column_stack([profile[:, 0], np.full(k, y1), profile[:, 1]])
    v = np.concatenate([front, back])
    faces = [(0, t, t + 1) for t in range(1, k - 1)]  # cap at y0, outward normal -y
    faces += [(k, k + t + 1, k + t) for t in range(1, k - 1)]  # cap at y1, normal +y
    for t in range(k):
        n = (t + 1) % k
        faces += [(t, k + n, n), (t, k + t, k + n)]
    return v, np.array(faces)


def building(x0, x1, y0, y1, eaves, roof) -> tuple[np.ndarray, np.ndarray]:
    """A box, or a box with a gable roof, standing on the promenade (sunk EMBED into it)."""
    z0, z1 = PROMENADE_Z - EMBED, PROMENADE_Z + eaves
    if roof == "ridge_x":  # the gable ends face x: extrude the (y, z) profile along x
        v, f = building(y0, y1, x0, x1, eaves, "ridge_y")
        return v[:, [1, 0, 2]], f[:, ::-1]  # swapping x and y mirrors: reverse the winding
    profile = [(x0, z0), (x1, z0), (x1, z1)]
    if roof == "ridge_y":
        profile.append((0.5 * (x0 + x1), z1 + ROOF_RISE))
    elif roof != "flat":
        raise ValueError(roof)
    profile.append((x0, z1))
    return prism(np.array(profile), y0, y1)


def seawall() -> tuple[np.ndarray, np.ndarray]:
    """Trapezoidal seawall, sea face battered, land face vertical, along the whole width."""
    x0, x1 = SEAWALL_X, SEAWALL_X + SEAWALL_BASE
    z0, z1 = PROMENADE_Z - EMBED, PROMENADE_Z + SEAWALL_HEIGHT
    profile = np.array([(x0, z0), (x1, z0), (x1, z1), (x1 - SEAWALL_TOP, z1)])
    return prism(profile, 0.0, WIDTH)


def write_obj(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    lines = ["# tsim sample coastline terrain (samples/make_coast.py), metres, z up"]
    lines += [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in v]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n", encoding="ascii", newline="\n")


def write_stl(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    """Binary STL (float32), normals from the winding."""
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    rec = np.zeros(len(f), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["n"] = n
    rec["v"] = tri
    header = b"tsim sample coastline (samples/make_coast.py), metres, z up".ljust(80, b" ")
    path.write_bytes(header + struct.pack("<I", len(f)) + rec.tobytes())


def check_solid(name: str, v: np.ndarray, f: np.ndarray) -> None:
    mesh = trimesh.Trimesh(v, f, process=True)
    if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
        raise RuntimeError(f"{name}: not a closed, outward-facing solid")


# The wavemaker samples' paddle record (coast_wavemaker.toml): a piston's long-wave stroke, up to
# PADDLE_SPEED over PADDLE_RAMP (a cosine ramp), held until PADDLE_HOLD, stopped over PADDLE_RAMP.
PADDLE_SPEED, PADDLE_RAMP, PADDLE_HOLD, PADDLE_DT = 0.45, 0.3, 1.6, 0.01  # m/s, s, s, s


def paddle_speed(t: float) -> float:
    u, ramp, hold = PADDLE_SPEED, PADDLE_RAMP, PADDLE_HOLD
    if t <= 0.0 or t >= hold + ramp:
        return 0.0
    if t < ramp:
        return u * 0.5 * (1.0 - math.cos(math.pi * t / ramp))
    if t <= hold:
        return u
    return u * 0.5 * (1.0 + math.cos(math.pi * (t - hold) / ramp))


def paddle_record() -> str:
    """The paddle record as CSV: t and the displacement x, the speed integrated by Simpson's rule
    over each PADDLE_DT."""
    n = int(round((PADDLE_HOLD + PADDLE_RAMP) / PADDLE_DT))
    xs = [0.0]
    for k in range(n):
        t0, t1 = k * PADDLE_DT, (k + 1) * PADDLE_DT
        xs.append(
            xs[-1] + PADDLE_DT / 6 * (paddle_speed(t0) + 4 * paddle_speed(0.5 * (t0 + t1)) + paddle_speed(t1))
        )
    lines = [
        "# A piston's long-wave stroke, as a lab tsunami generator plays it: the paddle speeds up to",
        f"# {PADDLE_SPEED} m/s over {PADDLE_RAMP} s (a cosine ramp), holds it until t = {PADDLE_HOLD} s, "
        f"stops over {PADDLE_RAMP} s.",
        "# Written by samples/make_coast.py from that rule; t in s, x the displacement from the rest "
        "position in m.",
        "t,x",
    ]
    lines += [f"{k * PADDLE_DT:.2f},{v:.6f}" for k, v in enumerate(xs)]
    return "\n".join(lines) + "\n"


def make(out: Path) -> list[Path]:
    """Write terrain.obj, seawall.stl, building_<k>.stl and paddle_long_wave.csv into out;
    returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "terrain.obj"]
    write_obj(written[0], *terrain())
    written.append(out / "paddle_long_wave.csv")
    written[-1].write_text(paddle_record())
    solids = [("seawall", seawall())]
    solids += [(f"building_{k}", building(*b[1:])) for k, b in enumerate(BUILDINGS, start=1)]
    for name, (v, f) in solids:
        check_solid(name, v, f)
        written.append(out / f"{name}.stl")
        write_stl(written[-1], v, f)
    return written


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parent / "coast",
        help="output folder (default: samples/coast beside this script)",
    )
    args = ap.parse_args(argv)
    for p in make(args.out):
        print(f"{p}  {p.stat().st_size} bytes")


if __name__ == "__main__":
    main()
