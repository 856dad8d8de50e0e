"""Inflow from a shallow-water model ([[inflow]]): water entering through an open face of the domain.

A shallow-water code (GeoClaw, COMCOT...) writes at an offshore gauge the depth h(t) above the bed
and the depth-averaged velocity u(t); an inflow makes that water enter the run through a face of
the domain. The particles enter as layers of the HCP lattice of eq. (5), laid in the plane of the
face: each layer is the face's cross-section, the span times the depth h, fitted with rows and
columns of the lattice (as sim.sph.lattice.hcp_fill fits a volume: the pitches stretched by less
than half a pitch so that the rows fill the cross-section exactly; the rows nearer the bed or a
closed side wall than the particle radius moved to it, as the fill does), every other layer offset
as the lattice's planes alternate. Every particle weighs the fill's nominal mass, rho0 times the
lattice's volume per particle s^3 / sqrt(2). The inflow's volume h u W (W the span's width) is
summed every step (at the step's middle); each time the sum reaches one layer's volume (its
particles times that volume), the layer is emitted and its volume taken off the sum. It is placed
half its thickness inside the face, moved on by what the sum has left over (how far it would have
gone since it was due), so that the layers follow each other at the lattice's pitch and the water
in the buffer zone has the lattice's density. The mass that enters is then the series' flux to
within one layer, whatever the step.

The buffer zone is the slab one support radius h deep inside the face (about two spacings: a
particle leaving it has a whole kernel of buffer particles behind it), over the span, from the bed
up to the bed + h(t). The particles in it, whatever their origin, are the inflow's boundary
condition, as DualSPHysics's inlet buffer is: their velocity is imposed (u normal to the face, 0
across and up; the SPH forces do not accelerate them) and their density is hydrostatic below the
level bed + h(t) (its pressure by the EOS). They still take the constraints' share with the water
next to them: a rigid buffer, its positions imposed too, kicked every layer it released (measured:
the pressure beside it swung by +-200 Pa, and the water, whose pressure is clamped at 0, ratcheted
4.6% faster and 5% shallower than the face set it). A particle is released to the SPH solver when it
leaves the zone (at its inner side, or above the level when h falls). Nothing else is kept per
particle: the zone is where the particles are, so a run goes on from a checkpoint with the inflow's
sums, its layer counts, the next particle id and the count entered.

The series is linear between its rows and held at the first row's values before it and the last's
after it. A depth thinner than half a row of the lattice (0.41 spacing) is not resolved: while h is
below it nothing enters and nothing is summed. u >= 0: the series is an inflow (an ebb's outflow is
not imposed; the water leaves through the open face above the zone, or through another open face).

Why an inflow over-specifies a subcritical flow: the face imposes both h and u, which shallow-water
theory allows only for a supercritical one (u > sqrt(g h)); in a subcritical one the downstream
end's own condition (a free outfall draws the water down to the critical depth) travels up to the
face, and the water downstream of the zone is not at h but where that condition puts it, the flux
h u still entering.
"""

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tsim.sim.faces import FACE, SIDE_FACES
from tsim.sim.tables import csv_lines

# The most rows of an inflow series (a t,h,u CSV), counted while it is read: a tide gauge's
# minutes over two years, or 1 kHz over 16 minutes, 24 MB of arrays
MAX_SERIES_ROWS = 1_000_000

# the inflow faces, the axis each is normal to, and the sign of its inward normal on that axis
FACE_AXIS = {name: FACE[name].axis for name in SIDE_FACES}
FACE_INWARD = {name: FACE[name].inward for name in SIDE_FACES}
# the HCP lattice of eq. (5) for spheres of radius r: the pitch of its columns along the face, of
# its rows up, and of its layers normal to the face (x rows of eq. 5: every other (j, k) a layer)
COLUMN_PITCH = math.sqrt(3.0)  # times r
ROW_PITCH = 2.0 * math.sqrt(6.0) / 3.0  # times r
LAYER_PITCH = 1.0  # times r


class SeriesError(ValueError):
    """A series that cannot drive an inflow: the message names the file and the row."""


@dataclass(frozen=True)
class InflowSeries:
    """A shallow-water model's record at the face: depth h(t) and velocity u(t), linear between
    rows, held at the first row before it and the last after it."""

    t: np.ndarray  # (R,) strictly increasing, s
    h: np.ndarray  # (R,) depth above the bed, m (>= 0)
    u: np.ndarray  # (R,) depth-averaged velocity normal to the face, into the domain, m/s (>= 0)
    source: str = ""  # the file, "" for a constant

    @classmethod
    def constant(cls, depth: float, velocity: float) -> "InflowSeries":
        return cls(np.zeros(1), np.array([float(depth)]), np.array([float(velocity)]))

    @classmethod
    def read(cls, path: Path) -> "InflowSeries":
        """The CSV at `path`: a header row naming the columns t, h and u (in any order, other
        columns ignored), then one row per sample; '#' starts a comment (a whole line or its end)."""
        name = str(path)
        lines = csv_lines(
            path, max_rows=MAX_SERIES_ROWS, error=SeriesError, what="series", inline_comments=True
        )
        first = next(lines, None)
        if first is None:
            raise SeriesError(f"{name}: empty series; expected a header 't,h,u' and rows")
        header = [c.strip().lower() for c in first[1]]
        missing = [c for c in ("t", "h", "u") if c not in header]
        if missing:
            raise SeriesError(
                f"{name}: line {first[0]}: header {first[1]!r} has no column "
                + ", ".join(repr(c) for c in missing)
                + ": expected columns t (s), h (m, the depth above the bed at the face) and u (m/s, "
                "the depth-averaged velocity normal to the face, into the domain)"
            )
        col = {c: header.index(c) for c in ("t", "h", "u")}
        t, h, u = [], [], []
        for line, row in lines:
            try:
                tv, hv, uv = (float(row[col[c]]) for c in ("t", "h", "u"))
            except (IndexError, ValueError):
                raise SeriesError(
                    f"{name}: line {line} {row!r}: expected numbers in columns t, h and u"
                ) from None
            if not all(math.isfinite(v) for v in (tv, hv, uv)):
                raise SeriesError(f"{name}: line {line} {row!r}: expected finite numbers")
            if t and not tv > t[-1]:
                raise SeriesError(
                    f"{name}: line {line}: t = {tv:g} s: expected t increasing (after {t[-1]:g} s)"
                )
            if hv < 0.0:
                raise SeriesError(f"{name}: line {line}: h = {hv:g} m: expected a depth >= 0")
            if uv < 0.0:
                raise SeriesError(
                    f"{name}: line {line}: u = {uv:g} m/s: expected u >= 0 (an inflow; the outflow of an "
                    "ebb is not imposed: clip the series at 0, and the water leaves through the open face)"
                )
            t.append(tv)
            h.append(hv)
            u.append(uv)
        if not t:
            raise SeriesError(f"{name}: no data rows: expected at least one row after the header")
        return cls(np.array(t), np.array(h), np.array(u), name)

    def at(self, t: float) -> tuple[float, float]:
        """(h, u) at time t."""
        return float(np.interp(t, self.t, self.h)), float(np.interp(t, self.t, self.u))

    @property
    def max_depth(self) -> float:
        return float(self.h.max())

    @property
    def max_speed(self) -> float:
        return float(self.u.max())

    def describe(self) -> dict:
        if not self.source:
            return {"depth": float(self.h[0]), "velocity": float(self.u[0])}
        return {"series": self.source, "rows": int(self.t.size), "t": [float(self.t[0]), float(self.t[-1])]}


@dataclass(frozen=True)
class Layer:
    """A layer of particles to emit: positions in the face's frame and their count."""

    eta: np.ndarray  # (N,) along the face (y for an x face, x for a y face), m
    z: np.ndarray  # (N,) m

    @property
    def n(self) -> int:
        return int(self.eta.shape[0])


@dataclass(frozen=True)
class Inflow:
    """One [[inflow]] as the solver runs it: the face, the span, the bed, the series, the zone."""

    index: int  # in the scene's [[inflow]]s
    face: str  # "x-", "x+", "y-", "y+"
    plane: float  # the face's coordinate on its axis, m
    span: tuple[float, float]  # along the face, m
    bed: float  # the bed's z, m
    series: InflowSeries
    r: float  # the particle radius, m
    depth: float  # the buffer zone's depth inside the face, m (the support radius h)
    # whether the span's low and high ends lie on a closed wall (its rows kept r from it)
    closed_ends: tuple[bool, bool] = (False, False)

    @property
    def axis(self) -> int:
        return FACE_AXIS[self.face]

    @property
    def along(self) -> int:
        """The axis along the face (y for an x face, x for a y face)."""
        return 1 - self.axis

    @property
    def inward(self) -> np.ndarray:
        """(3,) the unit normal into the domain."""
        n = np.zeros(3)
        n[self.axis] = FACE_INWARD[self.face]
        return n

    @property
    def width(self) -> float:
        return self.span[1] - self.span[0]

    @property
    def min_depth(self) -> float:
        """The thinnest depth a layer resolves, m: half a row of the lattice."""
        return 0.5 * ROW_PITCH * self.r

    def _grid(self, h: float) -> tuple[int, int]:
        """The lattice's columns along the span and rows up to depth h (0 rows: too thin)."""
        rows = int(math.floor(h / (ROW_PITCH * self.r) + 0.5))  # h >= min_depth: a row at least
        cols = max(1, int(math.floor(self.width / (COLUMN_PITCH * self.r) + 0.5)))
        return cols, rows

    def layer_count(self, h: float, parity: int) -> int:
        """The particles of the layer of parity 0 or 1 for depth h (layer(h, parity).n)."""
        cols, rows = self._grid(h)
        n = cols * rows
        return (n + (1 if parity == 0 else -1) * (cols % 2) * (rows % 2)) // 2

    def layer(self, h: float, parity: int) -> Layer:
        """The layer of parity 0 or 1 for depth h: the lattice's columns and rows fitted to the
        span and to [bed, bed + h], every other (column, row) of them (an HCP plane)."""
        cols, rows = self._grid(h)
        if rows < 1:
            return Layer(np.zeros(0), np.zeros(0))
        pc, pr = self.width / cols, h / rows
        j, k = np.meshgrid(np.arange(cols), np.arange(rows), indexing="ij")
        j, k = j.ravel(), k.ravel()
        keep = (j + k) % 2 == parity
        j, k = j[keep], k[keep]
        eta = self.span[0] + (j + (1.0 + (k % 2)) / 3.0) * pc
        z = self.bed + (k + 0.5) * pr
        # the particle radius off the bed and off a closed side wall (the constraints' distance)
        np.maximum(z, self.bed + self.r, out=z)
        if self.closed_ends[0]:
            np.maximum(eta, self.span[0] + self.r, out=eta)
        if self.closed_ends[1]:
            np.minimum(eta, self.span[1] - self.r, out=eta)
        return Layer(np.ascontiguousarray(eta), np.ascontiguousarray(z))

    def place(self, layer: Layer, xi: float) -> np.ndarray:
        """(N,3) the layer's world positions at distance xi inside the face."""
        x = np.empty((layer.n, 3))
        x[:, self.axis] = self.plane + FACE_INWARD[self.face] * xi
        x[:, self.along] = layer.eta
        x[:, 2] = layer.z
        return x

    def zone(self, x: np.ndarray, h: float) -> np.ndarray:
        """Mask of the particles x (N,3) in the buffer zone when the depth is h."""
        xi = FACE_INWARD[self.face] * (x[:, self.axis] - self.plane)
        eta = x[:, self.along]
        return (
            (xi < self.depth)
            & (eta >= self.span[0])
            & (eta <= self.span[1])
            & (x[:, 2] >= self.bed)
            & (x[:, 2] <= self.bed + h)
        )

    def emit(
        self, volume: float, layers: int, t: float, dt: float, particle_volume: float
    ) -> tuple[np.ndarray, float, int]:
        """The step (t, t + dt): the inflow's volume summed (at the step's middle) onto `volume`
        (m^3 not yet emitted) and the layers it completes emitted. Returns (positions (K,3), the
        volume left, the layers emitted in all)."""
        h, u = self.series.at(t + 0.5 * dt)
        if h < self.min_depth or u <= 0.0:
            return np.zeros((0, 3)), (0.0 if h < self.min_depth else volume), layers
        volume += h * u * self.width * dt
        out = []
        while True:
            full = self.layer_count(h, layers % 2) * particle_volume
            if full <= 0.0 or volume < full:
                break
            volume -= full
            # half its thickness inside the face, and on by the distance it went since it was due
            xi = 0.5 * full / (h * self.width) + volume / (h * self.width)
            out.append(self.place(self.layer(h, layers % 2), xi))
            layers += 1
        x = np.concatenate(out) if out else np.zeros((0, 3))
        return x, volume, layers

    def describe(self) -> dict:
        return {
            "face": self.face,
            "span": list(self.span),
            "bed": self.bed,
            "zone_depth": self.depth,
            **self.series.describe(),
        }
