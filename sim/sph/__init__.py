"""tsim.sim.sph: the numba hot loops of the paper's section 3 over the LP grid's neighbour list:
kernels (eqs. 7-9, Wendland C2), equations of state (eqs. 10, 11), density and forces (eqs. 1-4),
the HCP lattice (eq. 5), the LP grid, the geometric constraints and the solid boundaries."""
