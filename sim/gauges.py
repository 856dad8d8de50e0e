"""Virtual gauges ([[gauge]]), sampled by the solver at the end of a time step.

A level gauge, at = [x, y], is a flume's wave gauge. It reads the water column standing on the
bed over (x, y): the particles within the run's support radius h of the vertical line, from the
bed up to the first air gap (no particle of the disc over COLUMN_GAP_SPACINGS = 2 spacings of
height), weighted in the horizontal by a 2D Wendland C2 kernel, w_j = V_j W2(|x_j - x_g|_xy),
V_j = m_j / rho_j:

    depth = 2 (sum_j w_j z_j / sum_j w_j - bed),  level = bed + depth,
    velocity = sum_j w_j v_j / sum_j w_j (depth-averaged, horizontal), momentum flux depth |v|^2.

A column of water standing from the bed to its level has its mean height halfway up, whatever
part of the kernel's disc it fills: the weights cancel in the ratio, so neither the few lattice
columns inside the disc nor a wall through it (a gauge at a flume's side, beside a building) bias
the reading, which the plain volume per area sum_j w_j does by several per cent (measured in a
settled 0.3 m tank at spacing 0.02 m: mid-tank +2.2% against -0.1%, at the wall -21% even divided
by the disc's open half, against +0.8%). Water above an air gap (a jet thrown over the gauge,
spray) is not the column and is not counted, as a wave gauge's wire would not be wetted by it; a
jet over a dry bed leaves the gauge dry. Drops within the column's reach still raise it, by twice
their volume share times their height above the column's middle. The bed is the highest static
solid at (x, y) (or the domain's floor); particles below it (the street beside a roof gauge) are
not counted, but place a gauge h or more away from a step it should not see. A gauge is dry when
its column's volume per unit open area, sum_j w_j / f (f the kernel-weighted open fraction of its
disc, found once at the start from the solids' top heights), is below a quarter spacing (less
than a particle layer): a dry gauge reads depth 0, level = bed, velocity 0, wet false.

A point gauge on a solid's face (within half a spacing of a closed domain wall, the terrain or a
structure) is a pressure sensor: a transducer whose diaphragm is a disc of radius R ([[gauge]]
radius, default h) in the face's plane, centred on the gauge projected onto it. It reads the
normal impulse of the step's contact records on the disc (those of its surface whose normal is
within SENSOR_CONE of the face's and whose point lies over the disc, within R of its plane),
divided by dt and by the area of the part of the disc that lies on the face: the disc clipped to
the face, so that a sensor at an edge or a corner reads the face and not the air beyond it
(divided by pi R^2, a disc half over a wall's foot read 44% of hydrostatics, tests/test_sensors.py).
The clipped area is found once, at the start (SolidFaces.disc), on _FACE_RINGS x _FACE_SECTORS
cells of equal area: a cell is on the face where the face's own surface lies under it, along the
normal and within R of the plane (a closed wall's rectangle of the domain box; the terrain's or a
structure's triangles whose normal is in the cone, counted by their area projected on the plane,
as the records' normal impulse is), and no other solid covers the face there (a point just in
front of it inside another static mesh, a structure standing on the floor, or outside the domain
box). A straight edge across the disc is placed within about 0.02% of the disc's area; an edge
or a corner through its centre halves or quarters it exactly. The moving solids (bodies,
wavemakers) do not clip it. A sensor with less than MIN_FACE_FRACTION of its disc on its face
(its centre past the face's edge, or under another solid) is refused at the start, naming it.
The clipped area, its fraction of pi R^2 and its centroid are in the recording's gauge metadata
(describe()); the centroid is where the reading's mean pressure is (the hydrostatic pressure over
the clipped disc is the one at its centroid). The sensor's time integral times the clipped area
is the impulse the log records on that disc. It reads the wall's load, not the particles'
pressure beside it, which is off by several per cent where the load is right (a settled tank:
the near-floor particles' pressure 5% low, its floor load within 0.1% of the weight). The load's
spread over a face follows the particles' layers: a disc of a few spacings reads it within about
5-10% (measured, tests/test_gauges.py, tests/test_sensors.py), a larger one better; a disc
clipped at an edge within about 6%, at a corner within 8% where R is 2h (the load thins where
the particles' layers end: a corner's quarter disc of radius h read -16%). At t = 0, before any
step, a sensor reads the interpolated pressure.

Any other point gauge reads pressure and velocity by SPH interpolation with the 3D Wendland C2
kernel of support R (radius, default h). The pressure is a first-order moving least squares fit
p(x) = a + b.(x - x_g) over the neighbours, weights V_j W: its zeroth moment is the kernel-sum
(Shepard) normalisation, and its first moments take out the bias a one-sided neighbourhood
leaves in a pressure gradient, so a gauge near a wall or under the surface is not biased low
(exact for the hydrostatic field). Where the neighbourhood cannot carry the fit (fewer than 8
neighbours, or a singular moment matrix), the Shepard value. The velocity is the Shepard value.
A gauge whose kernel sum sum_j V_j W is below 0.1 (no water within R worth a tenth of a
neighbourhood) is dry: pressure 0 (gauge pressure: the atmosphere), velocity 0, wet false.

Along a periodic axis ([domain] periodic) every distance is the nearest image's, so a gauge's
disc or ball across the seam takes the water (and a sensor the contact records) on the other
side, and a level gauge's bed and open fraction are read a period back inside the box.
"""

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from tsim.sim.scene import GaugeConfig, SceneError
from tsim.sim.sph.grid import wrap_positions
from tsim.sim.state import GaugeKind, GaugeLog

# a level gauge is dry below this depth, in particle spacings (a particle layer is about 0.7 s
# deep on the HCP lattice: a lone particle's volume spread over the disc is far less)
DRY_DEPTH_SPACINGS = 0.25
# a level gauge's water column ends at the first vertical gap between its particles wider than
# this, in spacings (the column's own layers are 0.82 spacing apart; within the gauge's disc,
# whose particles fill many layers, the gaps are far smaller)
COLUMN_GAP_SPACINGS = 2.0
# a point gauge is dry when its kernel sum is below this (1 inside the water, 1/2 at a wall)
DRY_KERNEL_SUM = 0.1
# the disc of a level gauge is sampled on this many points per side to find its open fraction
# (even: no row of samples on the disc's centre lines, where a wall through the gauge would
# count them as open)
_DISC_SAMPLES = 40
# a sensor reads the contact records of its surface whose normal is within this cosine of its
# face's (about 26 degrees: a mesh's edge between two faces at a right angle, 0.71, is out)
SENSOR_CONE = 0.9
# a sensor's disc is sampled on _FACE_RINGS x _FACE_SECTORS cells of equal area to find the part
# of it on its face (6,144 points: a straight edge across the disc is placed within about 0.1%
# of the disc's area, tests/test_sensors.py; the sectors, a multiple of 4, are centred off the
# disc's axes, so that an edge through the disc's centre along one halves it exactly)
_FACE_RINGS = 48
_FACE_SECTORS = 128
# a point this many gauge tolerances (half spacings) in front of a face is tested for another
# solid covering the face there (a structure standing on the floor)
_COVER_PROBE = 0.02
# a sensor must have at least this share of its disc on its face: a quarter is the least a disc
# centred on a rectangular face (at its corner) keeps; less means a centre past the face's edge
# or an acute corner, where a sliver of the disc would carry the reading on a record or two
MIN_FACE_FRACTION = 0.2
# sample points of the level gauges' discs sent to bed_height at once (~1,250 a disc; bounds the
# rays in flight, a few tens of MB)
_OPEN_BATCH = 200_000


def _w2_constant(h: float) -> float:
    """The 2D Wendland C2 normalisation: W2 = c (1-q)^4 (1+4q), integral over the disc = 1."""
    return 7.0 / (math.pi * h * h)


# The particle loops below are serial: two passes over 100k particles for 4 gauges take about a
# millisecond, and numba's parallel loop measured 20 times slower whenever another process held
# the second core (its threads wait for each other).


@njit(cache=True, inline="always")
def _nearest(d: float, period: float) -> float:
    """A coordinate difference by the nearest image along an axis of this period (0: none)."""
    if period > 0.0:
        return d - period * np.rint(d / period)
    return d


@njit(cache=True)
def _sort_by_height(idx, x) -> None:
    """idx sorted in place by x[idx, 2], ties in their order (a stable sort: np.argsort's
    "mergesort" order). By insertion: a gauge's column holds tens of particles, and numba's
    mergesort took 3 s of a newcomer's first run to compile."""
    for a in range(1, idx.shape[0]):
        i = idx[a]
        z = x[i, 2]
        b = a - 1
        while b >= 0 and x[idx[b], 2] > z:
            idx[b + 1] = idx[b]
            b -= 1
        idx[b + 1] = i


@njit(cache=True)
def _level_sums(x, v, m, rho, xy, z_min, h, c2, gap, period, out):
    """out[g] = the sums of V W2, V W2 vx, V W2 vy, V W2 z of level gauge g over its water column:
    the particles within h of its vertical line, above z_min[g], from the lowest (which must lie
    within `gap` of z_min[g]) up to the first vertical gap wider than `gap` between two of them.
    Along a periodic axis (period (2,) > 0) a particle's distance is its nearest image's."""
    out[:] = 0.0
    h2 = h * h
    n = x.shape[0]
    for g in range(xy.shape[0]):
        count = 0
        for i in range(n):
            dx = _nearest(x[i, 0] - xy[g, 0], period[0])
            dy = _nearest(x[i, 1] - xy[g, 1], period[1])
            if dx * dx + dy * dy < h2 and x[i, 2] >= z_min[g]:
                count += 1
        if count == 0:
            continue
        idx = np.empty(count, dtype=np.int64)
        count = 0
        for i in range(n):
            dx = _nearest(x[i, 0] - xy[g, 0], period[0])
            dy = _nearest(x[i, 1] - xy[g, 1], period[1])
            if dx * dx + dy * dy < h2 and x[i, 2] >= z_min[g]:
                idx[count] = i
                count += 1
        _sort_by_height(idx, x)
        below = z_min[g]
        for k in range(count):
            i = idx[k]
            if x[i, 2] - below > gap:
                break  # air: what lies above is not the column standing on the bed
            below = x[i, 2]
            dx = _nearest(x[i, 0] - xy[g, 0], period[0])
            dy = _nearest(x[i, 1] - xy[g, 1], period[1])
            q = math.sqrt(dx * dx + dy * dy) / h
            d = 1.0 - q
            w = c2 * d * d * d * d * (1.0 + 4.0 * q) * m[i] / rho[i]
            out[g, 0] += w
            out[g, 1] += w * v[i, 0]
            out[g, 2] += w * v[i, 1]
            out[g, 3] += w * x[i, 2]


@njit(cache=True)
def _point_sums(x, v, m, rho, p, xyz, radius, period, out):
    """out[g] = the moment sums of point gauge g: [0] sum w, [1:4] sum w d, [4:10] sum w d d^T
    (xx, xy, xz, yy, yz, zz), [10] sum w p, [11:14] sum w p d, [14:17] sum w v, [17] count;
    w = V_j W(r), d = (x_j - x_g) / h, h = radius[g]; by the nearest image along a periodic axis."""
    out[:] = 0.0
    for i in range(x.shape[0]):
        _point_add(x, v, m, rho, p, xyz, radius, period, i, out)


@njit(cache=True, inline="always")
def _point_add(x, v, m, rho, p, xyz, radius, period, i, out):
    """Particle i's share of every point gauge's sums."""
    for g in range(xyz.shape[0]):
        h = radius[g]
        h2 = h * h
        dx = _nearest(x[i, 0] - xyz[g, 0], period[0])
        dy = _nearest(x[i, 1] - xyz[g, 1], period[1])
        dz = x[i, 2] - xyz[g, 2]
        r2 = dx * dx + dy * dy + dz * dz
        if r2 >= h2:
            continue
        q = math.sqrt(r2) / h
        e = 1.0 - q
        c3 = 21.0 / (2.0 * math.pi * h * h * h)
        w = c3 * e * e * e * e * (1.0 + 4.0 * q) * m[i] / rho[i]
        a, b, c = dx / h, dy / h, dz / h
        o = out[g]
        o[0] += w
        o[1] += w * a
        o[2] += w * b
        o[3] += w * c
        o[4] += w * a * a
        o[5] += w * a * b
        o[6] += w * a * c
        o[7] += w * b * b
        o[8] += w * b * c
        o[9] += w * c * c
        o[10] += w * p[i]
        o[11] += w * p[i] * a
        o[12] += w * p[i] * b
        o[13] += w * p[i] * c
        o[14] += w * v[i, 0]
        o[15] += w * v[i, 1]
        o[16] += w * v[i, 2]
        o[17] += 1.0


@njit(cache=True)
def _sensor_sums(keys, vec, centre, radius, sid, normal, period, out):
    """out[k] = (the normal impulse into sensor k's face of the records on its disc, their count):
    the records of its surface whose normal is within the cone SENSOR_CONE of its face's and
    whose point lies within radius[k] of its disc's centre in the face's plane and within
    radius[k] of the plane (a cylinder over the disc, as SolidFaces.disc clips it); a disc across
    a periodic side takes the records on its other part, by the nearest image."""
    cone = SENSOR_CONE
    for r in range(keys.shape[0]):
        for k in range(centre.shape[0]):
            if keys[r, 0] != sid[k]:
                continue
            n0, n1, n2 = normal[k, 0], normal[k, 1], normal[k, 2]
            if vec[r, 6] * n0 + vec[r, 7] * n1 + vec[r, 8] * n2 <= cone:
                continue
            dx = _nearest(vec[r, 3] - centre[k, 0], period[0])
            dy = _nearest(vec[r, 4] - centre[k, 1], period[1])
            dz = vec[r, 5] - centre[k, 2]
            dn = dx * n0 + dy * n1 + dz * n2
            r2 = radius[k] * radius[k]
            if dn * dn >= r2 or dx * dx + dy * dy + dz * dz - dn * dn >= r2:
                continue
            out[k, 0] -= vec[r, 0] * n0 + vec[r, 1] * n1 + vec[r, 2] * n2
            out[k, 1] += 1.0


def _mls_pressure(o: np.ndarray) -> float:
    """The first-order MLS pressure at the gauge from its moment sums, or the Shepard value where
    the fit is not carried by the neighbourhood."""
    shepard = o[10] / o[0]
    if o[17] < 8:
        return shepard
    xx, xy, xz, yy, yz, zz = o[4:10]
    a = np.array(
        [
            [o[0], o[1], o[2], o[3]],
            [o[1], xx, xy, xz],
            [o[2], xy, yy, yz],
            [o[3], xz, yz, zz],
        ]
    )
    rhs = o[10:14]
    # the moment matrix of a neighbourhood squashed onto a plane or a line is singular: its
    # condition number tells (a half-space at a wall is about 10, a full ball about 6)
    if not np.isfinite(a).all() or np.linalg.cond(a) > 1e6:
        return shepard
    return float(np.linalg.solve(a, rhs)[0])


class Face(NamedTuple):
    """The solid face a point gauge sits on: what makes it a pressure sensor."""

    surface: int  # the surface table's id
    normal: np.ndarray  # (3,) the face's outward unit normal (into the water)
    point: np.ndarray  # (3,) the face's point nearest the gauge, m


class SensorDisc(NamedTuple):
    """A sensor's disc as clipped to its face."""

    centre: np.ndarray  # (3,) the gauge projected onto its face's plane, m
    area: float  # the part of the disc on the face, not covered by another solid, m^2
    fraction: float  # that area over pi R^2
    centroid: np.ndarray  # (3,) the centroid of that part, m


def _disc_samples() -> np.ndarray:
    """(n,2) the unit disc's sample points, one per cell of equal area: _FACE_RINGS rings at the
    radii that halve their cells' areas, _FACE_SECTORS sectors centred off the disc's axes."""
    rho = np.sqrt((np.arange(_FACE_RINGS) + 0.5) / _FACE_RINGS)
    theta = (np.arange(_FACE_SECTORS) + 0.5) * (2.0 * math.pi / _FACE_SECTORS)
    r, t = np.meshgrid(rho, theta, indexing="ij")
    return np.stack([(r * np.cos(t)).ravel(), (r * np.sin(t)).ravel()], axis=1)


def _plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors u, v spanning the plane normal to the unit vector n."""
    e = np.zeros(3)
    e[int(np.argmin(np.abs(n)))] = 1.0
    u = np.cross(n, e)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


class SolidFaces:
    """The static solids' faces for the point gauges of a World: which face a gauge sits on
    (__call__) and how much of a sensor's disc lies on it (disc)."""

    def __init__(self, world, tolerance: float) -> None:
        from tsim.sim.state import SurfaceKind

        self.source = world.source
        self.tolerance = float(tolerance)
        self._world = world
        self._ids = {s.name: s.id for s in world.surfaces}
        self.names = {s.id: s.name for s in world.surfaces}
        self._walls = next((s.id for s in world.surfaces if s.kind == SurfaceKind.WALLS), None)
        self._meshes = {self._ids[name]: (mesh, box) for name, mesh, box in world.static_meshes}
        self._lo, self._hi = np.asarray(world.lo, dtype=np.float64), np.asarray(world.hi, dtype=np.float64)
        self._period = np.asarray(world.grid.period, dtype=np.float64)

    def __call__(self, xyz) -> Face | None:
        """The static surface whose face the point lies on (within the tolerance), or None.
        Closed domain walls first, then the terrain's and the structures' meshes."""
        xyz = np.asarray(xyz, dtype=np.float64)
        best = None
        if self._walls is not None:
            for ax, lower, plane in self._world.closed_faces():
                d = abs(xyz[ax] - plane)
                if d <= self.tolerance and (best is None or d < best[0]):
                    n = np.zeros(3)
                    n[ax] = 1.0 if lower else -1.0
                    point = xyz.copy()
                    point[ax] = plane
                    best = (d, Face(self._walls, n, point))
        for sid, (mesh, _) in self._meshes.items():
            closest, dist, tri = mesh.nearest.on_surface(xyz[None])
            if dist[0] <= self.tolerance and (best is None or dist[0] < best[0]):
                n = np.array(mesh.face_normals[tri[0]], dtype=np.float64)
                best = (float(dist[0]), Face(sid, n, np.array(closest[0], dtype=np.float64)))
        return None if best is None else best[1]

    def disc(self, face: Face, xyz, radius: float) -> SensorDisc:
        """The sensor's disc clipped to its face: centred on the gauge projected onto the face's
        plane, radius `radius` in that plane. A sample point of the disc is on the face where the
        face's surface lies under it along the normal within `radius` of the plane, by a face
        whose normal is within the sensor's cone of it (the records it reads: a closed wall's
        rectangle, a mesh's triangles), and no other solid covers it there (a point just in
        front of the face inside another static mesh or outside the domain box)."""
        n = np.asarray(face.normal, dtype=np.float64)
        xyz = np.asarray(xyz, dtype=np.float64)
        centre = xyz - float(np.dot(xyz - face.point, n)) * n
        u, v = _plane_basis(n)
        uv = radius * _disc_samples()
        pts = centre + uv[:, :1] * u + uv[:, 1:] * v  # (P,3) the disc's samples, in its plane
        inside = self._in_box(pts)  # along a periodic axis every sample is in, a period back
        box = self._wrapped(pts)
        if face.surface == self._walls:  # a closed wall's face is the box's side
            on = inside.copy()
            lift = np.zeros(len(pts))
        else:
            on, lift = self._on_mesh(face.surface, n, box, radius)
            on &= inside
        front = box + lift[:, None] * n + (_COVER_PROBE * self.tolerance) * n
        on[on] &= ~self._covered(front[on], face.surface)
        count = int(on.sum())
        if not count:
            return SensorDisc(centre, 0.0, 0.0, centre.copy())
        centroid = (pts[on] + lift[on, None] * n).mean(axis=0)
        fraction = count / len(pts)
        return SensorDisc(centre, math.pi * radius * radius * fraction, fraction, centroid)

    def _wrapped(self, pts: np.ndarray) -> np.ndarray:
        """The points along each periodic axis a period back inside the box."""
        out = np.array(pts, dtype=np.float64)  # a copy, C-contiguous
        wrap_positions(out, self._lo, self._period)
        return out

    def _in_box(self, pts: np.ndarray) -> np.ndarray:
        """Mask of the points inside the domain box (along a periodic axis: all)."""
        eps = 1e-9 * (1.0 + float(np.abs(np.concatenate([self._lo, self._hi])).max()))
        ok = np.ones(len(pts), dtype=bool)
        for ax in range(3):
            if self._period[ax] == 0:
                ok &= (pts[:, ax] >= self._lo[ax] - eps) & (pts[:, ax] <= self._hi[ax] + eps)
        return ok

    def _on_mesh(self, sid: int, n: np.ndarray, pts: np.ndarray, radius: float):
        """(mask of the points (P,3) over a triangle of mesh `sid` whose normal is in the
        sensor's cone and which lies within `radius` of the point along n, the signed distance
        along n from the point to that triangle)."""
        mesh, _ = self._meshes[sid]
        tri = np.asarray(mesh.triangles, dtype=np.float64)  # (F,3,3)
        cone = np.asarray(mesh.face_normals, dtype=np.float64) @ n > SENSOR_CONE
        reach = radius * math.sqrt(2.0) + self.tolerance
        lo, hi = pts.min(axis=0) - reach, pts.max(axis=0) + reach
        near = cone & np.all(tri.max(axis=1) >= lo, axis=1) & np.all(tri.min(axis=1) <= hi, axis=1)
        tri = tri[near]
        on = np.zeros(len(pts), dtype=bool)
        lift = np.zeros(len(pts))
        if not len(tri):
            return on, lift
        u, v = _plane_basis(n)
        # the triangles and the points in the plane's coordinates (a, b along u, v; w along n)
        ta, tb, tw = tri @ u, tri @ v, tri @ n  # (T,3)
        pa, pb, pw = pts @ u, pts @ v, pts @ n  # (P,)
        best = np.full(len(pts), np.inf)
        for k in range(len(tri)):
            (a0, a1, a2), (b0, b1, b2) = ta[k], tb[k]
            det = (b1 - b2) * (a0 - a2) + (a2 - a1) * (b0 - b2)
            if abs(det) < 1e-300:
                continue
            l0 = ((b1 - b2) * (pa - a2) + (a2 - a1) * (pb - b2)) / det
            l1 = ((b2 - b0) * (pa - a2) + (a0 - a2) * (pb - b2)) / det
            l2 = 1.0 - l0 - l1
            eps = -1e-12
            over = (l0 >= eps) & (l1 >= eps) & (l2 >= eps)
            dw = l0 * tw[k, 0] + l1 * tw[k, 1] + l2 * tw[k, 2] - pw
            take = over & (np.abs(dw) < radius) & (np.abs(dw) < best)
            best[take] = np.abs(dw[take])
            lift[take] = dw[take]
            on |= take
        return on, lift

    def _covered(self, pts: np.ndarray, sid: int) -> np.ndarray:
        """Mask of the points (just in front of a face of surface `sid`) that water cannot reach:
        outside the domain box, or inside another static mesh (a box by its bounds)."""
        out = ~self._in_box(pts)
        for other, (mesh, is_box) in self._meshes.items():
            if other == sid:
                continue
            lo_m, hi_m = mesh.bounds
            cand = np.flatnonzero(~out & np.all((pts > lo_m) & (pts < hi_m), axis=1))
            if not cand.size:
                continue
            if is_box:
                out[cand] = True
            else:
                out[cand] = mesh.contains(pts[cand])
        return out


def solid_face(world, tolerance: float) -> SolidFaces:
    """The faces of a World's static solids, for the point gauges: faces(xyz) is the face a
    point lies on (within `tolerance`) as a Face (surface id, outward unit normal, nearest
    point), or None; faces.disc(...) a sensor's disc clipped to it."""
    return SolidFaces(world, tolerance)


def solid_top(world):
    """bed_height(xy) for a World: the height of the highest static solid surface (terrain,
    structures) at each point (M,2), or the domain's floor where none is higher; +inf outside
    the domain box (no water stands there). Along a periodic axis a point beyond a face is the
    point a period back inside (a gauge's disc across the seam reads the bed on the other side)."""
    lo, hi = world.lo, world.hi
    period = world.grid.period[:2]
    meshes = [m for _, m, _ in world.static_meshes]
    top = max([float(hi[2])] + [float(m.bounds[1, 2]) for m in meshes]) + 1.0

    def bed_height(xy: np.ndarray) -> np.ndarray:
        xy = np.array(xy, dtype=np.float64).reshape(-1, 2)
        for ax in range(2):
            if period[ax] > 0:
                xy[:, ax] = lo[ax] + np.mod(xy[:, ax] - lo[ax], period[ax])
        out = np.full(len(xy), float(lo[2]))
        origins = np.column_stack([xy, np.full(len(xy), top)])
        down = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
        for mesh in meshes:
            if not len(xy):
                break
            # only the points over the mesh's footprint can hit it (a gauge's disc away from a
            # structure casts no ray at it: the set-up's cost was these rays, ~50 us each)
            lo_m, hi_m = mesh.bounds[0, :2], mesh.bounds[1, :2]
            eps = 1e-9 * (1.0 + float(np.abs(mesh.bounds).max()))
            over = np.flatnonzero(np.all((xy >= lo_m - eps) & (xy <= hi_m + eps), axis=1))
            if not over.size:
                continue
            hits, ray, _ = mesh.ray.intersects_location(origins[over], down[over], multiple_hits=False)
            if len(ray):
                np.maximum.at(out, over[ray], hits[:, 2])
        outside = (xy[:, 0] < lo[0]) | (xy[:, 0] > hi[0]) | (xy[:, 1] < lo[1]) | (xy[:, 1] > hi[1])
        out[outside] = np.inf
        return out

    return bed_height


class GaugeSampler:
    """The scene's gauges: where they are, when each is due, and their samples since the last
    take(). `bed_height(xy)` gives the highest static solid at each (x, y), m."""

    def __init__(
        self,
        gauges: tuple[GaugeConfig, ...],
        *,
        h: float,
        spacing: float,
        bed_height,
        faces=None,
        period=(0.0, 0.0),
    ) -> None:
        self.gauges = gauges
        self.h, self.spacing = float(h), float(spacing)
        # (2,) the period along x and y (0: not periodic): the kernel sums take the nearest image
        self.period = np.ascontiguousarray(np.asarray(period, dtype=np.float64)[:2])
        self._level = np.array([i for i, g in enumerate(gauges) if g.kind == GaugeKind.LEVEL], dtype=np.int64)
        self._point = np.array([i for i, g in enumerate(gauges) if g.kind == GaugeKind.POINT], dtype=np.int64)
        self._xy = np.array([gauges[i].at for i in self._level], dtype=np.float64).reshape(-1, 2)
        self._xyz = np.array([gauges[i].at for i in self._point], dtype=np.float64).reshape(-1, 3)
        self.bed = bed_height(self._xy) if len(self._xy) else np.zeros(0)
        self.open_fraction = self._open_fractions(bed_height)
        # a particle in the column sits above the bed: those below it (a street beside a roof
        # gauge) are not the gauge's water
        self._z_min = self.bed - 0.5 * self.spacing
        self._rates = np.array([np.inf if g.rate is None else g.rate for g in gauges])
        self._rows: list[tuple] = []
        # the point gauges on a solid's face (a Face: surface id, outward unit normal, nearest
        # point) or None, and each sensor's disc clipped to its face (SensorDisc) or None
        self.faces = [faces(xyz) if faces is not None else None for xyz in self._xyz]
        self._radius = np.array([gauges[i].radius or self.h for i in self._point], dtype=np.float64)
        # (a plain faces(xyz) -> (surface id, normal) callable, as a test gives, has no disc: the
        # whole disc about the gauge is taken as on the face)
        clip = getattr(faces, "disc", None) or (lambda f, xyz, r: SensorDisc(xyz, math.pi * r * r, 1.0, xyz))
        self.discs = [
            None if face is None else clip(face, xyz, r)
            for face, xyz, r in zip(self.faces, self._xyz, self._radius, strict=True)
        ]
        for k, disc in enumerate(self.discs):
            if disc is not None and disc.fraction < MIN_FACE_FRACTION:
                i = int(self._point[k])
                g, face = gauges[i], self.faces[k]
                raise SceneError(
                    f"{faces.source}: gauge[{i}] ({g.name!r}) at = {list(g.at)}: a pressure sensor on "
                    f"{faces.names.get(face.surface, face.surface)!r}'s face of normal "
                    f"{np.round(face.normal, 3).tolist()} with {disc.fraction:.0%} of its disc (radius "
                    f"{self._radius[k]:.4g} m) on the face; expected at least {MIN_FACE_FRACTION:.0%}: "
                    "move it onto the face (its centre is past the face's edge or where another solid "
                    "covers it), shrink its radius, or move it more than half a spacing off the face "
                    "(a point gauge in the water)"
                )
        # the sensors' discs' centres (the gauges on their faces' planes) and clipped areas, m^2
        self._centre = np.array(
            [xyz if d is None else d.centre for d, xyz in zip(self.discs, self._xyz, strict=True)],
            dtype=np.float64,
        ).reshape(-1, 3)
        self._area = np.array([math.nan if d is None else d.area for d in self.discs], dtype=np.float64)

    def _open_fractions(self, bed_height) -> np.ndarray:
        """Each level gauge's kernel-weighted fraction of its disc that water can fill: the sample
        points of the disc where the solids rise no more than h above the gauge's bed. The discs'
        points go to bed_height together, _OPEN_BATCH points a call (one call's overhead, not one
        a gauge)."""
        n = _DISC_SAMPLES
        u = (np.arange(n) + 0.5) / n * 2.0 - 1.0
        gx, gy = np.meshgrid(u, u, indexing="ij")
        q = np.hypot(gx, gy).ravel()
        inside = q < 1.0
        disc = self.h * np.stack([gx.ravel(), gy.ravel()], axis=1)[inside]
        q = q[inside]
        w = (1.0 - q) ** 4 * (1.0 + 4.0 * q)
        out = np.zeros(len(self._xy))
        per = max(1, _OPEN_BATCH // len(disc))
        for a in range(0, len(self._xy), per):
            pts = (self._xy[a : a + per, None, :] + disc[None, :, :]).reshape(-1, 2)
            heights = bed_height(pts).reshape(-1, len(disc))
            for k, row in enumerate(heights, start=a):
                open_ = row <= self.bed[k] + self.h
                out[k] = float((w * open_).sum() / w.sum())
        return out

    @property
    def level_indices(self) -> np.ndarray:
        """The level gauges' indices into the scene's gauges (bed and open_fraction follow it)."""
        return self._level

    def describe(self) -> list[dict]:
        """Each gauge as the recording's metadata keeps it: name, kind, at, rate (None: every
        step); a level gauge's bed (m) and its disc's open fraction too, a point gauge's sensor
        (the surface id and the outward normal of the face it is on, its disc's radius (m), the
        area of the disc on the face (m^2), that area's fraction of pi R^2 and its centroid (m),
        or None)."""
        out = []
        for i, g in enumerate(self.gauges):
            d = {"name": g.name, "kind": g.kind.value, "at": list(g.at), "rate": g.rate}
            if g.kind == GaugeKind.LEVEL:
                k = int(np.searchsorted(self._level, i))
                d["bed"] = float(self.bed[k])
                d["open_fraction"] = float(self.open_fraction[k])
            else:
                k = int(np.searchsorted(self._point, i))
                face, disc = self.faces[k], self.discs[k]
                d["sensor"] = (
                    None
                    if face is None
                    else {
                        "surface": int(face[0]),
                        "normal": np.asarray(face[1], dtype=np.float64).tolist(),
                        "radius": float(self._radius[k]),
                        "area": float(disc.area),
                        "face_fraction": float(disc.fraction),
                        "centroid": np.asarray(disc.centroid, dtype=np.float64).tolist(),
                    }
                )
            out.append(d)
        return out

    def __len__(self) -> int:
        return len(self.gauges)

    def due(self, t_prev: float, t: float) -> np.ndarray:
        """Mask of the gauges due at the end of the step (t_prev, t]: every step for a gauge with
        no rate, else the step in which a multiple of 1/rate falls (at t = 0: all)."""
        if t_prev < 0:
            return np.ones(len(self.gauges), dtype=bool)
        eps = 1e-9
        rates = np.where(np.isinf(self._rates), 1.0, self._rates)
        return np.isinf(self._rates) | (np.floor(t * rates + eps) > np.floor(t_prev * rates + eps))

    def sample(self, t: float, state, due: np.ndarray, contacts=None) -> None:
        """Sample the gauges of mask `due` on the fluid state at time t; contacts = (keys, vec, dt)
        the step's contact records, which the sensors read (None at t = 0, before any step:
        the sensors read the interpolated pressure then)."""
        lv = self._level[due[self._level]] if len(self._level) else self._level
        pt = self._point[due[self._point]] if len(self._point) else self._point
        x, v, m, rho, p = state.x, state.v, state.m, state.rho, state.p
        if len(lv):
            sel = np.searchsorted(self._level, lv)
            sums = np.zeros((len(lv), 4))
            gap = COLUMN_GAP_SPACINGS * self.spacing
            # fmt: off
            _level_sums(
                x, v, m, rho, self._xy[sel], self._z_min[sel], self.h, _w2_constant(self.h), gap, self.period,
                sums,
            )
            # fmt: on
            dry_depth = DRY_DEPTH_SPACINGS * self.spacing
            for k, g in enumerate(lv):
                s0, bed, f = sums[k, 0], self.bed[sel[k]], self.open_fraction[sel[k]]
                if (s0 / f if f > 0 else 0.0) < dry_depth:
                    self._rows.append((t, g, bed, 0.0, math.nan, 0.0, 0.0, 0.0, False))
                else:
                    # a uniform column from the bed to the level has its mean height halfway
                    depth = max(2.0 * (sums[k, 3] / s0 - bed), 0.0)
                    ux, uy = sums[k, 1] / s0, sums[k, 2] / s0
                    self._rows.append((t, g, bed + depth, depth, math.nan, ux, uy, 0.0, True))
        if len(pt):
            sel = np.searchsorted(self._point, pt)
            sums = np.zeros((len(pt), 18))
            _point_sums(x, v, m, rho, p, self._xyz[sel], self._radius[sel], self.period, sums)
            readings = {}  # point gauge -> (pressure, wet), for the sensors (once a step is taken)
            sensors = np.array([k for k in sel if self.faces[k] is not None], dtype=np.int64)
            if contacts is not None and len(sensors):
                pressure, wet = self._sensor_pressures(sensors, *contacts)
                readings = {int(k): (float(pressure[j]), bool(wet[j])) for j, k in enumerate(sensors)}
            for k, g in enumerate(pt):
                o = sums[k]
                if int(sel[k]) in readings:
                    pressure, wet = readings[int(sel[k])]
                    u = o[14:17] / o[0] if o[0] >= DRY_KERNEL_SUM else np.zeros(3)
                    self._rows.append(
                        (t, g, math.nan, math.nan, float(pressure), u[0], u[1], u[2], bool(wet))
                    )
                    continue
                if o[0] < DRY_KERNEL_SUM:
                    self._rows.append((t, g, math.nan, math.nan, 0.0, 0.0, 0.0, 0.0, False))
                    continue
                u = o[14:17] / o[0]
                self._rows.append((t, g, math.nan, math.nan, _mls_pressure(o), u[0], u[1], u[2], True))

    def _sensor_pressures(self, sensors: np.ndarray, keys: np.ndarray, vec: np.ndarray, dt: float):
        """The readings of the sensors (indices into the point gauges): the normal load of the
        step's contact records on each one's disc, over the part of the disc on its face and the
        step (a transducer's diaphragm: the mean pressure over it); wet where some record fell
        on the disc."""
        sid = np.array([self.faces[k][0] for k in sensors], dtype=np.int64)
        normal = np.array([self.faces[k][1] for k in sensors], dtype=np.float64).reshape(-1, 3)
        out = np.zeros((len(sensors), 2))
        _sensor_sums(keys, vec, self._centre[sensors], self._radius[sensors], sid, normal, self.period, out)
        return out[:, 0] / (self._area[sensors] * dt), out[:, 1] > 0

    def take(self) -> GaugeLog:
        """The samples since the last take(), in time order then gauge order."""
        rows, self._rows = self._rows, []
        return GaugeLog.from_rows(rows)

    def discard(self) -> None:
        self._rows = []
