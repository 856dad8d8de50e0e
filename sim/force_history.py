"""The loads on every surface at impact resolution: a force and moment history the solver keeps
between frames, so that a peak that lasts a few steps does not vanish into a frame mean.

Each sample is the impulse the surface took over its interval divided by the interval's length:
every time step by default, or bins of 1/[run] force_rate (closed at the first step end past a
multiple of 1/rate, and at every frame). The samples' force times duration then sum exactly to
the impulse log (to round-off), whatever the rate.

Per surface: the fluid's force, its moment about the surface's reference point, and the force
the dynamic bodies' contacts put on it (Bullet's contacts: a floating container driven into a
building is debris impact, which design codes treat apart from the water's load). Reference
points: for the terrain and the structures the centre of the base of their bounding box (the
moment is then the overturning moment about the footing); for the walls the centre of the
domain's floor; for a body its centre of mass at the end of the sample.
"""

import numpy as np
from numba import njit

from tsim.sim.rigid import RigidContacts
from tsim.sim.state import ForceLog, SurfaceKind


def reference_points(world) -> np.ndarray:
    """(S,3) the static reference point of every surface (bodies: their COM at t = 0)."""
    ref = np.zeros((len(world.surfaces), 3))
    meshes = {name: mesh for name, mesh, _ in world.static_meshes}
    meshes.update(dict(world.wavemaker_meshes))  # a paddle's: its base centre at rest
    for s in world.surfaces:
        if s.kind == SurfaceKind.WALLS:
            ref[s.id] = [(world.lo[0] + world.hi[0]) / 2, (world.lo[1] + world.hi[1]) / 2, world.lo[2]]
        elif s.name in meshes:
            b = meshes[s.name].bounds
            ref[s.id] = [(b[0, 0] + b[1, 0]) / 2, (b[0, 1] + b[1, 1]) / 2, b[0, 2]]
    return ref


@njit(cache=True)
def _add_records(keys: np.ndarray, vec: np.ndarray, ref: np.ndarray, out: np.ndarray) -> None:
    """out[0, s] += the records' impulses on surface s, out[1, s] += their angular impulses
    about ref[s] (one pass, in record order)."""
    for k in range(keys.shape[0]):
        s = keys[k, 0]
        jx, jy, jz = vec[k, 0], vec[k, 1], vec[k, 2]
        ax, ay, az = vec[k, 3] - ref[s, 0], vec[k, 4] - ref[s, 1], vec[k, 5] - ref[s, 2]
        out[0, s, 0] += jx
        out[0, s, 1] += jy
        out[0, s, 2] += jz
        out[1, s, 0] += ay * jz - az * jy
        out[1, s, 1] += az * jx - ax * jz
        out[1, s, 2] += ax * jy - ay * jx


class ForceHistory:
    """Sums each step's impulses per surface into the open sample, and closes samples."""

    def __init__(self, surface_names: tuple[str, ...], reference: np.ndarray, body_ids: np.ndarray, rate):
        self._ids = {name: i for i, name in enumerate(surface_names)}
        self.n = len(surface_names)
        self.reference = np.array(reference, dtype=np.float64)  # (S,3); bodies' rows move
        self.body_ids = np.asarray(body_ids, dtype=np.int64)  # the surface ids of the bodies
        self.rate = None if rate is None else float(rate)
        self._open = np.zeros((3, self.n, 3))  # impulse, angular impulse, contact impulse
        self._start: float | None = None  # the open sample's start time
        self._samples: list[tuple[float, float, np.ndarray]] = []

    def start(self, t: float) -> None:
        """Open the first sample at time t (the run's start, or the checkpoint's time)."""
        self._start = float(t)
        self._open[:] = 0.0

    def add(
        self,
        t: float,
        keys: np.ndarray,
        vec: np.ndarray,
        rigid: RigidContacts | None,
        body_com: np.ndarray | None,
    ) -> None:
        """The records of the step that ended at t; body_com (B,3) the bodies' centres of mass at
        t (the reference of their moments)."""
        if body_com is not None and len(self.body_ids):
            self.reference[self.body_ids] = body_com
        if keys.shape[0]:
            _add_records(keys, vec, self.reference, self._open)
        if rigid is not None and len(rigid.body_a):
            for a, b, j in zip(rigid.body_a, rigid.body_b, rigid.impulse, strict=True):
                ia, ib = self._ids.get(a), self._ids.get(b)
                if ia is not None:
                    self._open[2, ia] += j
                if ib is not None:
                    self._open[2, ib] -= j
        if self.rate is None or np.floor(t * self.rate + 1e-9) > np.floor(self._start * self.rate + 1e-9):
            self.close(t)

    def close(self, t: float) -> None:
        """End the open sample at t (nothing if it is empty in time)."""
        duration = t - self._start
        if duration > 0:
            self._samples.append((t, duration, self._open / duration))
        self._open = np.zeros((3, self.n, 3))
        self._start = float(t)

    def take(self, t: float) -> ForceLog:
        """The samples since the last take(), the open one closed at t (a frame's time)."""
        self.close(t)
        rows, self._samples = self._samples, []
        if not rows:
            return ForceLog.empty(self.n)
        values = np.stack([r[2] for r in rows])  # (K, 3, S, 3)
        return ForceLog(
            t=np.array([r[0] for r in rows]),
            duration=np.array([r[1] for r in rows]),
            force=values[:, 0].copy(),
            moment=values[:, 1].copy(),
            contact=values[:, 2].copy(),
        )

    def discard(self, t: float) -> None:
        self.close(t)
        self._samples = []
