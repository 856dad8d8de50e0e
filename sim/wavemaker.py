"""Wavemakers: solids moved kinematically (their motion prescribed, not Bullet's) that make waves.

A piston wavemaker is a vertical paddle whose face, normal +x, moves along x by X(t) from its
rest position x0. The fluid sees it as a mesh solid whose pose is a translation (X(t), 0, 0):
the constraints push the water ahead of it, and every push is an impulse on its surface, so
the paddle's impulse log is the momentum it gave the water.

Two motions:

- `SolitaryPaddle`: the trajectory that makes a solitary wave of height H in water of depth d
  by Goring's principle (Goring 1978, Tsunamis: the propagation of long waves onto a shelf,
  Caltech, eq. 2.36; as DualSPHysics's piston_solitary uses it), for one of three solitary waves
  (its docstring; Guizien & Barthelemy's by default). The paddle moves the water under the
  wave's crest with the wave's depth-averaged velocity u = c eta / (d + eta); for Goring's own
  wave, so that

      dX/dt = c eta(chi) / (d + eta(chi)),  eta = H sech^2(chi),  chi = (K/d)(c t - X - lambda)

  with K = sqrt(3 H / (4 d)), c = sqrt(g (d + H)); integrated, X(t) = (H/K)[tanh(chi) +
  tanh(K lambda / d)], implicit in X (solved by Newton's method, f' >= 1). lambda shifts the
  crest so that the paddle starts from rest: lambda = 3.8 d / K puts the start at tanh(3.8) =
  0.999 of the way down the wave's front, where eta = 0.2% of H. The stroke is 2H/K (the wave's
  volume per width 2Hd/K over the depth d).
- `TablePaddle`: a measured paddle record, t and x (the displacement from x0) in a CSV file as
  lab wavemakers write it; linear between rows (the velocity is each interval's slope), at rest
  at the first row's displacement before it and the last's after it.
"""

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tsim.sim.tables import csv_lines

# lambda = LAMBDA_FACTOR d / K: the paddle starts where eta = H sech^2(3.8) = 0.0020 H
LAMBDA_FACTOR = 3.8
_NEWTON_TOL = 1e-13  # relative to the stroke: Newton's method converges to round-off in ~5 steps


class MotionError(ValueError):
    """A paddle record that cannot drive a wavemaker: the message names the file and the row."""


# the solitary-wave theories a piston's trajectory can follow ([[wavemaker]] trajectory)
TRAJECTORIES = ("grimshaw1971", "guizien2002", "goring1978")
# Guizien & Barthelemy's: measured in the default fluid at 10 spacings a depth (benchmarks/wavemaker.py,
# docs/waves.md "Waves that travel"), its wave keeps the height nearest H at every distance (0.97 H at 5
# and 10 depths, 0.89 H at 30) with its celerity within 1%; Grimshaw's, the full wave's volume,
# 2-4% lower at every distance (the fluid's damping is the same with both)
DEFAULT_TRAJECTORY = "guizien2002"
# "grimshaw1971": its trajectory is tabulated on this many points of the wave's phase
_TABLE_POINTS = 20001
# The most rows of a paddle record (a t,x CSV), counted while it is read: a 1 kHz record of
# 16 minutes, 16 MB of arrays; a 3-million-row file once took 1.34 GB to read
MAX_MOTION_ROWS = 1_000_000


def grimshaw_profile(xi: np.ndarray, height: float, depth: float) -> np.ndarray:
    """Grimshaw's (1971) third-order solitary wave, as Fenton (1972) wrote it: eta(xi) / d =
    e s^2 - (3/4) e^2 s^2 t^2 + e^3 ((5/8) s^2 t^2 - (101/80) s^4 t^2), e = H/d, s = sech(a xi/d),
    t = tanh(a xi/d), a = sqrt(3e/4) (1 - 5e/8 + 71e^2/128); its crest is H exactly."""
    e = height / depth
    a = math.sqrt(0.75 * e) * (1.0 - 0.625 * e + 71.0 / 128.0 * e * e)
    s2 = 1.0 / np.cosh(a * xi / depth) ** 2
    t2 = 1.0 - s2
    return depth * (e * s2 - 0.75 * e * e * s2 * t2 + e**3 * (0.625 * s2 * t2 - 101.0 / 80.0 * s2 * s2 * t2))


@dataclass(frozen=True)
class SolitaryPaddle:
    """A piston trajectory for a solitary wave of height H on depth d (Goring 1978's principle:
    the paddle moves the water under the crest with the wave's depth-averaged velocity,
    dX/dt = c eta / (d + eta), eta taken at the paddle), for one of three solitary waves:

    - "goring1978": Boussinesq's, eta = H sech^2(K xi / d), K = sqrt(3H / 4d), c = sqrt(g (d + H))
      (Goring's own). Its volume 2Hd/K is short of the full (Euler) solitary wave's as H/d grows
      (8% at H/d = 0.3): the pulse it makes settles into a lower wave and a tail;
    - "guizien2002": Rayleigh's, K = sqrt(3H / 4(d + H)) (Guizien & Barthelemy 2002), wider, 6% more
      volume than the full wave at H/d = 0.3; the default (DEFAULT_TRAJECTORY says why);
    - "grimshaw1971": Grimshaw's third-order wave (grimshaw_profile), within a fraction of a per
      cent of the full wave's volume and shape up to H/d = 0.4, with its celerity
      c^2 = g d (1 + e - e^2/20 - 3e^3/70).

    With xi = c t - X - lambda the wave's phase at the paddle, dxi/dt = c d / (d + eta), so
    dX/dxi = eta / d: X(xi) = (1/d) int_-inf^xi eta, the volume the paddle has pushed over the
    depth, and t(xi) = (xi + lambda + X(xi)) / c. For the sech^2 waves X = (H/K)[tanh(K xi / d)
    + tanh(K lambda / d)] in closed form (solved for X by Newton's method, f' >= 1); for
    Grimshaw's, the pair (t, X) is tabulated on _TABLE_POINTS phases and interpolated. lambda
    starts the paddle from rest: K lambda / d = 3.8 puts the start where eta = 0.2% of H."""

    height: float  # H, m
    depth: float  # d, m
    gravity: float = 9.81  # |g|, m/s^2
    trajectory: str = DEFAULT_TRAJECTORY  # one of TRAJECTORIES

    @property
    def K(self) -> float:
        """The wave's dimensionless steepness: the decay rate of its flank, xi / d, in sech^2:
        Boussinesq's sqrt(3H / 4d) (Goring), Rayleigh's sqrt(3H / 4(d + H)) (Guizien &
        Barthelemy), Grimshaw's sqrt(3H / 4d) (1 - 5e/8 + 71e^2/128)."""
        e = self.height / self.depth
        if self.trajectory == "guizien2002":
            return math.sqrt(0.75 * e / (1.0 + e))
        if self.trajectory == "grimshaw1971":
            return math.sqrt(0.75 * e) * (1.0 - 0.625 * e + 71.0 / 128.0 * e * e)
        return math.sqrt(0.75 * e)

    @property
    def celerity(self) -> float:
        """c, m/s: sqrt(g (d + H)), or Grimshaw's sqrt(g d (1 + e - e^2/20 - 3e^3/70))."""
        if self.trajectory == "grimshaw1971":
            e = self.height / self.depth
            return math.sqrt(self.gravity * self.depth * (1.0 + e - e * e / 20.0 - 3.0 * e**3 / 70.0))
        return math.sqrt(self.gravity * (self.depth + self.height))

    @property
    def lam(self) -> float:
        """lambda, m: how far behind the paddle the wave's crest starts."""
        return LAMBDA_FACTOR * self.depth / self.K

    @property
    def stroke(self) -> float:
        """The paddle's whole travel, m: the wave's volume per width over the depth (~2H/K for
        the sech^2 waves)."""
        if self.trajectory == "grimshaw1971":
            return float(self._table[1][-1])
        return (self.height / self.K) * (1.0 + math.tanh(self.K * self.lam / self.depth))

    @property
    def duration(self) -> float:
        """How long the paddle moves, s, give or take: the crest passes it at t = (lambda + X)/c
        with X about half the stroke, and the motion is symmetric about that moment."""
        return 2.0 * (self.lam + self.stroke) / self.celerity

    @property
    def max_speed(self) -> float:
        """The paddle's top speed c H / (d + H), m/s (as the crest passes)."""
        return self.celerity * self.height / (self.depth + self.height)

    @functools.cached_property
    def _table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """grimshaw1971: (t, X, xi) on _TABLE_POINTS phases from -lambda to +lambda."""
        d, lam = self.depth, self.lam
        xi = np.linspace(-lam, lam, _TABLE_POINTS)
        eta = grimshaw_profile(xi, self.height, d)
        x = np.concatenate([[0.0], np.cumsum(0.5 * (eta[1:] + eta[:-1]) * np.diff(xi))]) / d
        t = (xi + lam + x) / self.celerity
        return t, x, xi

    def chi(self, t: float, x: float) -> float:
        return (self.K / self.depth) * (self.celerity * t - x - self.lam)

    def displacement(self, t: float) -> float:
        """X(t), m: the paddle's displacement from its rest position (0 at t = 0)."""
        if t <= 0.0:
            return 0.0
        if self.trajectory == "grimshaw1971":
            tt, xx, _ = self._table
            return float(np.interp(t, tt, xx))
        H, K, d = self.height, self.K, self.depth
        a = math.tanh(K * self.lam / d)
        x = min(max(self.celerity * t - self.lam, 0.0), self.stroke)  # a start inside [0, stroke]
        for _ in range(60):
            th = math.tanh(self.chi(t, x))
            f = x - (H / K) * (th + a)
            fp = 1.0 + (H / d) * (1.0 - th * th)  # d/dX of f: 1 + (H/K)(K/d) sech^2(chi) >= 1
            step = f / fp
            x -= step
            if abs(step) <= _NEWTON_TOL * self.stroke:
                break
        return x

    def elevation(self, t: float) -> float:
        """eta, m: the target wave's elevation at the paddle at time t."""
        if t <= 0.0:
            t = 0.0
        if self.trajectory == "grimshaw1971":
            tt, _, xi = self._table
            return float(grimshaw_profile(np.array([np.interp(t, tt, xi)]), self.height, self.depth)[0])
        return self.height / math.cosh(self.chi(t, self.displacement(t))) ** 2

    def velocity(self, t: float) -> float:
        """dX/dt, m/s: c eta / (d + eta), the target wave's depth-averaged velocity."""
        if t < 0.0:
            return 0.0
        eta = self.elevation(t)
        return self.celerity * eta / (self.depth + eta)

    def describe(self) -> dict:
        return {
            "wave": "solitary",
            "trajectory": self.trajectory,
            "height": self.height,
            "depth": self.depth,
            "celerity": self.celerity,
            "K": self.K,
            "lambda": self.lam,
            "stroke": self.stroke,
        }


@dataclass(frozen=True)
class TablePaddle:
    """A recorded paddle motion: displacement x(t), linear between the table's rows."""

    t: np.ndarray  # (R,) strictly increasing, s
    x: np.ndarray  # (R,) displacement from the rest position, m
    source: str = ""

    @classmethod
    def read(cls, path: Path) -> "TablePaddle":
        """The CSV at `path`: a header row naming the columns t and x (in any order, other columns
        ignored), then one row per sample; '#' lines are comments."""
        name = str(path)
        lines = csv_lines(
            path, max_rows=MAX_MOTION_ROWS, error=MotionError, what="paddle record", inline_comments=False
        )
        first = next(lines, None)
        if first is None:
            raise MotionError(f"{name}: empty paddle record; expected a header 't,x' and rows")
        header = [c.strip().lower() for c in first[1]]
        if "t" not in header or "x" not in header:
            raise MotionError(
                f"{name}: header {first[1]!r}: expected columns named 't' (s) and 'x' (m, the "
                "paddle's displacement from x0)"
            )
        it, ix = header.index("t"), header.index("x")
        t, x = [], []
        for k, (_, row) in enumerate(lines, start=2):
            try:
                tv, xv = float(row[it]), float(row[ix])
            except (IndexError, ValueError):
                raise MotionError(f"{name}: row {k} {row!r}: expected numbers in columns t and x") from None
            if not (math.isfinite(tv) and math.isfinite(xv)):
                raise MotionError(f"{name}: row {k} {row!r}: expected finite numbers")
            if t and not tv > t[-1]:
                raise MotionError(f"{name}: row {k}: t = {tv:g} s: expected t increasing (after {t[-1]:g} s)")
            t.append(tv)
            x.append(xv)
        if len(t) < 2:
            raise MotionError(f"{name}: {len(t)} data rows: expected at least 2")
        return cls(np.array(t), np.array(x), name)

    @property
    def stroke(self) -> float:
        """The furthest the paddle goes forward of its rest position, m."""
        return float(max(self.x.max(), 0.0))

    @property
    def reach(self) -> float:
        """The furthest it goes back, m (<= 0)."""
        return float(min(self.x.min(), 0.0))

    @property
    def max_speed(self) -> float:
        """The fastest interval's speed, m/s."""
        return float(np.abs(np.diff(self.x) / np.diff(self.t)).max())

    def displacement(self, t: float) -> float:
        return float(np.interp(t, self.t, self.x))

    def velocity(self, t: float) -> float:
        if t < self.t[0] or t >= self.t[-1]:
            return 0.0
        k = int(np.searchsorted(self.t, t, side="right")) - 1
        return float((self.x[k + 1] - self.x[k]) / (self.t[k + 1] - self.t[k]))

    def describe(self) -> dict:
        return {"motion": self.source, "rows": int(self.t.size), "stroke": self.stroke, "reach": self.reach}


@dataclass(frozen=True)
class Wavemaker:
    """One wavemaker as the solver moves it: a box paddle [lo, hi] at rest, face at x = hi[0]."""

    name: str
    kind: str  # "piston"
    lo: np.ndarray  # (3,) the paddle's box at rest, m
    hi: np.ndarray  # (3,)
    motion: SolitaryPaddle | TablePaddle

    def position(self, t: float) -> np.ndarray:
        """(3,) the paddle's translation from its rest pose at time t, m."""
        return np.array([self.motion.displacement(t), 0.0, 0.0])

    def velocity(self, t: float) -> np.ndarray:
        return np.array([self.motion.velocity(t), 0.0, 0.0])

    def describe(self) -> dict:
        return {
            "name": self.name,
            "kind": self.kind,
            "x0": float(self.hi[0]),
            "min": self.lo.tolist(),
            "max": self.hi.tolist(),
            **self.motion.describe(),
        }
