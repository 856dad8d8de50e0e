"""tsim.sim: the physics, and nothing else (no MCAP, rerun, pyvista or file writing).

The solver in four parts, each a module, in the order a run uses them:

- `world`: the set-up. From a validated `scene.Scene`, the meshes (`geometry`), the domain, the
  derived parameters (`params.derive`, the time step among them, computed once), the Bullet
  world (`rigid`) and the fluid's view of the solids: an immutable `World`.
- `fill`: the water at t = 0, the HCP lattice of eq. (5) with each particle's mass, relaxed.
- `solver.Simulation`: the time step (LP grid, density, forces: the kernels of `sph/`), handed
  to a coupling for the rest, and the output frames (`state.Frame`), with what is asked for.
- `coupling`: how the fluid meets the solids, behind one small interface: geometric
  constraints (`coupling.ConstraintCoupling`, the default) or every particle a Bullet sphere
  (`bullet_coupling.BulletSpheres`, the paper's reference). `contacts` sums what they log.

`sph/` holds the numba kernels, small functions named after the paper's equations.
"""
