"""What the solids took from the fluid: every step's contact records, summed per surface for the
run and aggregated per frame by (surface, face, LP cell) for the frame's ContactLog."""

import numpy as np
from numba import njit

from tsim.sim.rigid import RigidContacts
from tsim.sim.state import ContactLog, RigidContactLog


class ContactAccumulator:
    """Collects the steps' impulse records between two frames.

    Each step hands in its fluid-solid records, keys (M,3) int64 = surface, face, LP cell and
    vec (M,9) = impulse on the solid (N s), contact point, outward normal, and the bodies' own
    contacts (RigidContacts). The run's per-surface totals are always kept; the per-frame records
    only when the step says to keep them (a consumer that reads only the statistics does not pay
    for them). A kept step's records are summed at once into the frame's table, one row per
    (surface, face, cell) (`_accumulate`): a frame holds some 5,000 keys on the coastline sample,
    not the half million records of its 48 steps.
    """

    def __init__(self, surface_names: tuple[str, ...]) -> None:
        self._ids = {name: i for i, name in enumerate(surface_names)}
        self.total = np.zeros((len(surface_names), 3))  # (S,3) impulse since the start, N s
        self._table = _KeyTable(64)
        self._last: tuple[np.ndarray, np.ndarray, float] | None = None
        self._rigid: list[tuple[float, RigidContacts]] = []

    def add(
        self, t: float, keys: np.ndarray, vec: np.ndarray, rigid: RigidContacts | None, *, keep: bool = True
    ) -> None:
        """The records of the step that ended at time t; `keep`: for the next frame too (else the
        totals alone)."""
        if keys.shape[0]:
            if keep:
                self._table.reserve(keys.shape[0])
                tb = self._table
                tb.used = _accumulate(keys, vec, t, self.total, tb.keys, tb.sums, tb.counts, tb.used)
                self._last = (keys, vec, t)
            else:
                _add_totals(keys, vec, self.total)
        if rigid is not None and len(rigid.body_a) and keep:
            self._rigid.append((t, rigid))

    @property
    def last_step(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """The newest kept step's fluid-solid records (keys, vec, t) since the last frame, None if
        none had any."""
        return self._last

    def frame(self) -> ContactLog:
        """The records since the last call, aggregated by (surface, face, cell) in that
        (lexicographic) order: impulses summed, times, points and normals impulse-weighted means
        (normals renormalised)."""
        self._last = None
        tb = self._table
        if tb.used == 0:
            return ContactLog.empty()
        rows = np.flatnonzero(tb.counts > 0)
        k = tb.keys[rows]
        rows = rows[np.lexsort((k[:, 2], k[:, 1], k[:, 0]))]
        key, sums, count = tb.keys[rows], tb.sums[rows], tb.counts[rows]
        tb.clear(rows)
        wsum = sums[:, _W]
        nr = sums[:, _WN : _WN + 3] / wsum[:, None]
        nr /= np.maximum(np.linalg.norm(nr, axis=1, keepdims=True), 1e-300)
        return ContactLog(
            t=sums[:, _WT] / wsum,
            point=sums[:, _WP : _WP + 3] / wsum[:, None],
            normal=nr,
            impulse=np.ascontiguousarray(sums[:, _IMP : _IMP + 3]),
            surface=key[:, 0].astype(np.int32),
            face=key[:, 1].astype(np.int32),
            count=count.astype(np.int32),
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
        self._table.clear(np.flatnonzero(self._table.counts > 0))
        self._last = None
        self._rigid = []


# the columns of a key's sums: the impulse, the weight w = |impulse| (+1e-300, so that a zero
# impulse still weighs), and w times the point, the normal and the step's time
_IMP, _W, _WP, _WN, _WT = 0, 3, 4, 7, 10
_SUMS = 11


class _KeyTable:
    """An open-addressing hash table of the frame's (surface, face, cell) keys and their sums
    (linear probing; a slot is free while its count is 0), kept at most half full."""

    def __init__(self, capacity: int) -> None:
        self.keys, self.sums, self.counts = self._empty(capacity)
        self.used = 0

    @staticmethod
    def _empty(capacity: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (
            np.zeros((capacity, 3), dtype=np.int64),
            np.zeros((capacity, _SUMS)),
            np.zeros(capacity, dtype=np.int64),
        )

    def reserve(self, m: int) -> None:
        """Room for m more keys at most half full (a larger table, the keys re-hashed)."""
        need = 2 * (self.used + m)
        if need <= self.counts.shape[0]:
            return
        capacity = self.counts.shape[0]
        while capacity < need:
            capacity *= 2
        old = (self.keys, self.sums, self.counts)
        self.keys, self.sums, self.counts = self._empty(capacity)
        self.used = _rehash(*old, self.keys, self.sums, self.counts)

    def clear(self, rows: np.ndarray) -> None:
        self.sums[rows] = 0.0
        self.counts[rows] = 0
        self.used = 0


@njit(cache=True, inline="always")
def _slot(keys, counts, s, f, c) -> int:
    """The slot of key (s, f, c): where it is, or the free one where it goes."""
    mask = counts.shape[0] - 1
    h = (s * 1000003 + f) * 999983 + c
    k = (h ^ (h >> 29)) & mask
    while counts[k] != 0 and not (keys[k, 0] == s and keys[k, 1] == f and keys[k, 2] == c):
        k = (k + 1) & mask
    return k


@njit(cache=True)
def _accumulate(keys, vec, t, total, tkeys, sums, counts, used) -> int:
    """One step's records into the run's totals and the frame's table, record by record in their
    order: every key's sums are added in the order np.bincount over the frame's records would
    add them, so the frame's log is that of aggregating the records at the frame, to the bit.
    Returns the keys the table holds."""
    for i in range(keys.shape[0]):
        s, f, c = keys[i, 0], keys[i, 1], keys[i, 2]
        for d in range(3):
            total[s, d] += vec[i, d]
        k = _slot(tkeys, counts, s, f, c)
        if counts[k] == 0:
            tkeys[k, 0] = s
            tkeys[k, 1] = f
            tkeys[k, 2] = c
            used += 1
        w = np.sqrt(vec[i, 0] * vec[i, 0] + vec[i, 1] * vec[i, 1] + vec[i, 2] * vec[i, 2]) + 1e-300
        for d in range(3):
            sums[k, _IMP + d] += vec[i, d]
        sums[k, _W] += w
        for d in range(3):
            sums[k, _WP + d] += w * vec[i, 3 + d]
        for d in range(3):
            sums[k, _WN + d] += w * vec[i, 6 + d]
        sums[k, _WT] += w * t
        counts[k] += 1
    return used


@njit(cache=True)
def _add_totals(keys, vec, total) -> None:
    """The run's per-surface totals alone (a step whose records no frame keeps), in record order."""
    for i in range(keys.shape[0]):
        for d in range(3):
            total[keys[i, 0], d] += vec[i, d]


@njit(cache=True)
def _rehash(keys, sums, counts, new_keys, new_sums, new_counts) -> int:
    used = 0
    for r in range(counts.shape[0]):
        if counts[r] != 0:
            k = _slot(new_keys, new_counts, keys[r, 0], keys[r, 1], keys[r, 2])
            # element by element: a row assignment compiles numba's broadcasting and its error
            # messages' string formatting, 5 s of a newcomer's first run
            for d in range(3):
                new_keys[k, d] = keys[r, d]
            for d in range(sums.shape[1]):
                new_sums[k, d] = sums[r, d]
            new_counts[k] = counts[r]
            used += 1
    return used
