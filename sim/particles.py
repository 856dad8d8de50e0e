"""The particle store: every per-particle array of a run, and the one place where rows are
appended, filtered and reordered.

A run's particles are rows. What a particle carries from step to step is the store's own
columns (`CARRIED`): its position, velocity, density, pressure, id, mass, and the concentration
that the next step's wall terms read. Three things change the rows, and only the store does them:

- `reorder(order)`: the LP grid re-stores them cell by cell at a step's start when it builds
  its neighbour list, and at every frame (sim.sph.grid.LPGrid.sort); the columns are gathered
  into spare buffers that then trade places with them, so a step allocates nothing;
- `append(...)`: an inflow's new layer (sim.inflow), rows at the end;
- `keep(mask)`: the particles that left through an open face, filtered out.

The parts of the step that work in per-particle arrays of their own (the SPH passes' buffers,
the LP grid's cells and neighbour list, the constraint coupling's predicted positions) hold them
in a `Rows` group that the store made (`rows(cls)`) and sizes with its own rows. Those arrays
are written before they are read in each step, so they follow the row count and not the
particles: an append adds zero rows and a filter keeps the leading ones.
"""

from typing import TypeVar

import numpy as np

from tsim.sim.sph.grid import gather, gather_rows
from tsim.sim.sph.rows import Rows
from tsim.sim.state import FluidState

# the columns a particle carries, in the order a frame and a checkpoint list them
CARRIED = ("x", "v", "rho", "p", "ids", "m", "conc")


R = TypeVar("R", bound=Rows)


class ParticleStore:
    """The fluid particles of a run: the carried columns (x, v, rho, p, ids, m, conc) as plain
    attributes, which the solver's kernels read and write in place, and the work groups sized
    with them. It reads as a FluidState (x, v, rho, p, ids, m, n) where one is expected."""

    def __init__(
        self,
        x: np.ndarray,
        v: np.ndarray,
        rho: np.ndarray,
        p: np.ndarray,
        ids: np.ndarray,
        m: np.ndarray,
        conc: np.ndarray | None = None,
    ) -> None:
        f64 = np.float64
        self.x = np.ascontiguousarray(x, dtype=f64)  # (N,3) positions, m
        self.v = np.ascontiguousarray(v, dtype=f64)  # (N,3) velocities, m/s
        self.rho = np.ascontiguousarray(rho, dtype=f64)  # (N,) density, kg/m^3
        self.p = np.ascontiguousarray(p, dtype=f64)  # (N,) pressure, Pa
        self.ids = np.ascontiguousarray(ids, dtype=np.int64)  # (N,) id, stable over the run
        self.m = np.ascontiguousarray(m, dtype=f64)  # (N,) mass, kg (the fill's, never changed)
        # (N,) the kernel sum of the last density pass (the concentration), which the next
        # step's wall terms read before the pass finds it again; zero before the first
        n = self.x.shape[0]
        self.conc = np.zeros(n) if conc is None else np.ascontiguousarray(conc, dtype=f64)
        for name in CARRIED:
            a = getattr(self, name)
            if a.shape[0] != n:
                raise ValueError(f"particle store: {name} has {a.shape[0]} rows, x has {n}")
        self._groups: list[Rows] = []
        self._spares(n)
        # counts the changes of the rows (reorder, append, keep): a row index is the same
        # particle's only while it stands (the LP grid's Verlet list, LPGrid.refresh)
        self.generation = 0

    def _spares(self, n: int) -> None:
        # the reorder's buffers, one per kind of column: each gather fills one, which then trades
        # places with the column it sorted (x and v share the rows', rho, p, m and conc the values')
        self._spare_rows = np.zeros((n, 3))
        self._spare_ids = np.zeros(n, dtype=np.int64)
        self._spare_values = np.zeros(n)

    @property
    def n(self) -> int:
        return int(self.x.shape[0])

    def rows(self, cls: type[R], *args) -> R:
        """A new work group cls(n, *args), sized by the store from now on."""
        group = cls(self.n, *args)
        self._groups.append(group)
        return group

    # ------------------------------------------------------------------ the three changes
    def reorder(self, order: np.ndarray) -> None:
        """Row i becomes the particle of row order[i] (a permutation), in every carried column."""
        self.generation += 1
        for name in ("x", "v"):
            gather_rows(getattr(self, name), order, self._spare_rows)
            self._spare_rows, sorted_rows = getattr(self, name), self._spare_rows
            setattr(self, name, sorted_rows)
        gather(self.ids, order, self._spare_ids)
        self.ids, self._spare_ids = self._spare_ids, self.ids
        for name in ("rho", "p", "m", "conc"):
            gather(getattr(self, name), order, self._spare_values)
            self._spare_values, sorted_values = getattr(self, name), self._spare_values
            setattr(self, name, sorted_values)

    def in_id_order(self) -> None:
        """The rows sorted by id (as the fill made them: the Bullet coupling maps ids to spheres)."""
        self.reorder(np.argsort(self.ids, kind="stable"))

    def append(
        self, x: np.ndarray, v: np.ndarray, rho: np.ndarray, p: np.ndarray, ids: np.ndarray, m: np.ndarray
    ) -> None:
        """New particles at the end (an inflow's layer), with a concentration of 1 (a particle in
        water: what the next step's wall terms read before its density pass finds its own); every
        work group grows with them."""
        k = x.shape[0]
        self.generation += 1
        self.x = np.concatenate([self.x, x])
        self.v = np.concatenate([self.v, v])
        self.rho = np.concatenate([self.rho, rho])
        self.p = np.concatenate([self.p, p])
        self.ids = np.concatenate([self.ids, ids.astype(np.int64)])
        self.m = np.concatenate([self.m, m])
        self.conc = np.concatenate([self.conc, np.ones(k)])
        n = self.n
        # the spares trade places with the columns at every reorder: exactly n rows, as those are
        self._spares(n)
        for group in self._groups:
            group.resize(n)

    def keep(self, keep: np.ndarray) -> np.ndarray:
        """Only the rows of the mask `keep`; returns the ids of the others, sorted."""
        gone = np.sort(self.ids[~keep])
        self.generation += 1
        for name in CARRIED:  # a boolean mask's rows are a new C-contiguous array already
            setattr(self, name, getattr(self, name)[keep])
        n = self.n
        self._spare_rows, self._spare_ids = self._spare_rows[:n], self._spare_ids[:n]
        self._spare_values = self._spare_values[:n]
        for group in self._groups:
            group.resize(n)
        return gone

    # ------------------------------------------------------------------ what is handed out
    def fluid(self) -> FluidState:
        """A frame's copy of the fluid, in id order."""
        order = np.argsort(self.ids, kind="stable")
        return FluidState(
            x=self.x[order],
            v=self.v[order],
            rho=self.rho[order],
            p=self.p[order],
            ids=self.ids[order],
            m=self.m[order],
        )
