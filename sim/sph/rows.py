"""Per-particle work arrays sized with the particle store's rows (sim.particles): a group of
them (`Rows`), and the growth that leaves room (`grown_rows`)."""

import numpy as np


class Rows:
    """A group of per-particle work arrays that the store sizes (ParticleStore.rows). A subclass
    names its arrays in ROWS (arrays of n rows, or named tuples of them, such as the contact
    slots) and allocates them in __init__(n). An append grows each to the new count with room to
    spare (grown_rows: the new rows zero, so the slots and near lists start empty); a filter
    keeps its leading rows (views, so that a steady outflow costs no reallocation)."""

    ROWS: tuple[str, ...] = ()

    def resize(self, n: int) -> None:
        """The store's: every array of ROWS to n rows."""
        for name in self.ROWS:
            setattr(self, name, _resized(getattr(self, name), n))


def _resized(a, n: int):
    if isinstance(a, tuple):  # a named tuple of per-particle arrays
        return type(a)(*(_resized(f, n) for f in a))
    return grown_rows(a, n) if n > a.shape[0] else a[:n]


def grown_rows(a: np.ndarray, n: int) -> np.ndarray:
    """`a` with n >= len(a) rows, its rows kept and the new ones zero. A view of the leading rows of
    a larger array (what shrink leaves, or an earlier growth's room) grows into that array; else a
    new one is made with room for a quarter more, so that a steady inflow reallocates now and then,
    not every layer."""
    m = a.shape[0]
    base = a.base
    if (
        isinstance(base, np.ndarray)
        and base.shape[0] >= n
        and base.shape[1:] == a.shape[1:]
        and base.dtype == a.dtype
        and base.flags.c_contiguous
        and a.flags.c_contiguous
        and base.ctypes.data == a.ctypes.data
    ):
        out = base[:n]
    else:
        out = np.empty((n + n // 4 + 64, *a.shape[1:]), dtype=a.dtype)[:n]
        out[:m] = a
    out[m:] = 0
    return out
