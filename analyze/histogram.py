"""Impulse records grouped by magnitude |J| in log-spaced bins, per surface (histogram.csv / .png)."""

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tsim.sim.state import ContactLog


class ImpulseHistogram:
    """Counts of impulse records per surface and |J| bin, streamed one frame at a time.

    The bins are fixed in advance (`per_decade` per factor of ten, 1e-15 to 1e8 N s), so that no
    frame has to be seen twice to choose them; table() keeps the span that holds records. Below
    the first edge (|J| = 0 included) and above the last there is one open bin each."""

    def __init__(
        self,
        surface_names: Sequence[str],
        surface_ids: Sequence[int] | None = None,
        *,
        per_decade: int = 5,
        lo_exp: int = -15,
        hi_exp: int = 8,
    ) -> None:
        self.names = list(surface_names)
        ids = list(range(len(self.names))) if surface_ids is None else [int(i) for i in surface_ids]
        self._row = np.full(max(ids, default=-1) + 1, -1, dtype=np.int64)
        self._row[ids] = np.arange(len(ids))
        self.edges = 10.0 ** (np.arange(lo_exp * per_decade, hi_exp * per_decade + 1) / per_decade)
        self._nb = self.edges.size + 1  # + the open bins at both ends
        self.counts = np.zeros((len(self.names), self._nb), dtype=np.int64)

    def add(self, contacts: ContactLog) -> None:
        if not contacts.n:
            return
        mag = np.linalg.norm(contacts.impulse, axis=1)
        b = np.searchsorted(self.edges, mag, side="right")  # 0: below edges[0]; nb-1: >= edges[-1]
        rows = self._row[contacts.surface]
        self.counts += np.bincount(rows * self._nb + b, minlength=self.counts.size).reshape(self.counts.shape)

    def table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(bin_lo, bin_hi, counts (bins, surfaces)) over the bins from the first to the last that
        holds a record (one empty bin when there is none)."""
        lo = np.concatenate([[0.0], self.edges])
        hi = np.concatenate([self.edges, [math.inf]])
        used = np.flatnonzero(self.counts.sum(axis=0))
        a, b = (used[0], used[-1] + 1) if used.size else (1, 2)
        return lo[a:b], hi[a:b], self.counts[:, a:b].T

    def write_csv(self, path: str | Path) -> Path:
        """Columns bin_lo, bin_hi (N s) and one count column per surface, one row per bin."""
        path = Path(path)
        lo, hi, counts = self.table()
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["bin_lo", "bin_hi", *self.names])
            for a, b, row in zip(lo, hi, counts, strict=True):
                w.writerow([f"{a:.6g}", f"{b:.6g}", *(int(c) for c in row)])
        return path

    def draw(self, ax, *, title: str = "") -> None:
        """Records per |J| bin on the Axes `ax`: a step line per surface that took any, log axes."""
        lo, hi, counts = self.table()
        finite = (lo > 0) & np.isfinite(hi)  # the open end bins cannot go on a log axis
        edges = np.concatenate([lo[finite], hi[finite][-1:]])
        drawn = False
        for i, name in enumerate(self.names):
            c = counts[finite, i]
            if c.sum():
                ax.stairs(c, edges, label=f"{name} ({int(counts[:, i].sum())} records)", linewidth=1.5)
                drawn = True
        ax.set_xscale("log")
        if drawn:
            ax.set_yscale("log")
            ax.legend(fontsize="small")
        else:
            ax.text(0.5, 0.5, "no impulse records", transform=ax.transAxes, ha="center")
        outside = int(counts[~finite].sum())
        ax.set_xlabel("impulse magnitude |J| of a record (N s)")
        ax.set_ylabel("records")
        ax.set_title(title + (f" ({outside} records outside the axis)" if outside else ""))
        ax.grid(True, which="both", alpha=0.3)

    def plot(self, path: str | Path, *, title: str = "") -> Path:
        """histogram.png: records per |J| bin, one step line per surface that took any, log axes."""
        # a bare Figure (no pyplot): no GUI backend is started and the caller's backend is kept
        from matplotlib.figure import Figure

        path = Path(path)
        fig = Figure(figsize=(8, 5), dpi=120)
        self.draw(fig.add_subplot(), title=title)
        fig.tight_layout()
        fig.savefig(path)
        return path
