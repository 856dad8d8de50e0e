"""What the solids took from the fluid: every step's contact records, summed per surface for the
run and aggregated per frame by (surface, face, LP cell) for the frame's ContactLog."""

import numpy as np

from tsim.sim.rigid import RigidContacts
from tsim.sim.state import ContactLog, RigidContactLog


class ContactAccumulator:
    """Collects the steps' impulse records between two frames.

    Each step hands in its fluid-solid records, keys (M,3) int64 = surface, face, LP cell and
    vec (M,9) = impulse on the solid (N s), contact point, outward normal, and the bodies' own
    contacts (RigidContacts). The run's per-surface totals are always kept; the per-frame records
    only when the step says to keep them (a consumer that reads only the statistics does not pay
    for them).
    """

    def __init__(self, surface_names: tuple[str, ...]) -> None:
        self._ids = {name: i for i, name in enumerate(surface_names)}
        self.total = np.zeros((len(surface_names), 3))  # (S,3) impulse since the start, N s
        self._fluid: list[tuple[np.ndarray, np.ndarray, float]] = []
        self._rigid: list[tuple[float, RigidContacts]] = []

    def add(
        self, t: float, keys: np.ndarray, vec: np.ndarray, rigid: RigidContacts | None, *, keep: bool = True
    ) -> None:
        """The records of the step that ended at time t; `keep`: for the next frame too (else the
        totals alone)."""
        if keys.shape[0]:
            np.add.at(self.total, keys[:, 0], vec[:, :3])
            if keep:
                self._fluid.append((keys, vec, t))
        if rigid is not None and len(rigid.body_a) and keep:
            self._rigid.append((t, rigid))

    @property
    def last_step(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """The newest step's fluid-solid records (keys, vec, t), None if it had none."""
        return self._fluid[-1] if self._fluid else None

    def frame(self) -> ContactLog:
        """The records since the last call, aggregated by (surface, face, cell): impulses summed,
        times, points and normals impulse-weighted means (normals renormalised)."""
        if not self._fluid:
            return ContactLog.empty()
        keys = np.concatenate([k for k, _, _ in self._fluid])
        vec = np.concatenate([v for _, v, _ in self._fluid])
        tt = np.concatenate([np.full(k.shape[0], t) for k, _, t in self._fluid])
        self._fluid = []
        uniq, inv = _unique_rows(keys)
        m = uniq.shape[0]
        w = np.linalg.norm(vec[:, :3], axis=1) + 1e-300
        wsum = np.bincount(inv, weights=w, minlength=m)

        def wmean(col: np.ndarray) -> np.ndarray:
            return np.bincount(inv, weights=w * col, minlength=m) / wsum

        imp = np.stack([np.bincount(inv, weights=vec[:, d], minlength=m) for d in range(3)], 1)
        pt = np.stack([wmean(vec[:, 3 + d]) for d in range(3)], 1)
        nr = np.stack([wmean(vec[:, 6 + d]) for d in range(3)], 1)
        nr /= np.maximum(np.linalg.norm(nr, axis=1, keepdims=True), 1e-300)
        return ContactLog(
            t=wmean(tt),
            point=pt,
            normal=nr,
            impulse=imp,
            surface=uniq[:, 0].astype(np.int32),
            face=uniq[:, 1].astype(np.int32),
            count=np.bincount(inv, minlength=m).astype(np.int32),
        )

    def rigid_frame(self) -> RigidContactLog:
        """The bodies' contacts since the last call, names turned into surface ids."""
        if not self._rigid:
            return RigidContactLog.empty()
        t, a, b, pt, nr, imp = [], [], [], [], [], []
        for time_, rc in self._rigid:
            t.append(np.full(len(rc.body_a), time_))
            a.append(np.array([self._ids.get(n, -1) for n in rc.body_a], dtype=np.int32))
            b.append(np.array([self._ids.get(n, -1) for n in rc.body_b], dtype=np.int32))
            pt.append(rc.position)
            nr.append(rc.normal)
            imp.append(rc.impulse)
        self._rigid = []
        return RigidContactLog(
            np.concatenate(t),
            np.concatenate(a),
            np.concatenate(b),
            np.concatenate(pt),
            np.concatenate(nr),
            np.concatenate(imp),
        )

    def discard(self) -> None:
        """Drop the records since the last frame (a frame that does not report them)."""
        self._fluid = []
        self._rigid = []


def _unique_rows(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.unique(keys, axis=0, return_inverse=True) for integer rows (surface, face, cell), the
    same rows in the same (lexicographic) order and the same inverse, by one int64 per row: each
    column less its minimum, in mixed radix, which keeps the rows' order. A frame's records are
    some 10^5-10^6 rows, and sorting them as rows (numpy's void view) took about a second a frame
    on the coastline sample, 40% of its recording; one int64 sorts ten times faster. Rows whose
    radix product would not fit in 63 bits fall back to the rows' sort."""
    if keys.shape[0] == 0:
        return keys[:0], np.zeros(0, dtype=np.int64)
    lo = keys.min(axis=0).astype(np.int64)
    span = keys.max(axis=0).astype(np.int64) - lo + 1
    if float(span[0]) * float(span[1]) * float(span[2]) >= 2.0**62:
        uniq, inv = np.unique(keys, axis=0, return_inverse=True)
        return uniq, inv.ravel()
    k = keys.astype(np.int64) - lo
    packed = (k[:, 0] * span[1] + k[:, 1]) * span[2] + k[:, 2]
    order, inv = np.unique(packed, return_inverse=True)
    uniq = np.empty((order.shape[0], keys.shape[1]), dtype=keys.dtype)
    uniq[:, 2] = order % span[2] + lo[2]
    rest = order // span[2]
    uniq[:, 1] = rest % span[1] + lo[1]
    uniq[:, 0] = rest // span[1] + lo[0]
    return uniq, inv.ravel()
