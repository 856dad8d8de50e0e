"""Derived parameters of a run (h, dt, c0, particle mass...) computed in one place from the scene."""

import math
from dataclasses import asdict, dataclass

import numpy as np

from tsim.sim.scene import Scene, SceneError
from tsim.sim.sph.eos import EOS_NAMES, eos_stiffness
from tsim.sim.sph.kernels import kernel_constants, w_poly6
from tsim.sim.sph.lattice import HCP_VOLUME_PER_PARTICLE, hcp_points, hcp_shells

# The pair constraint's distance, as a fraction of the lattice spacing 2r: fluid spheres closer
# than this are pushed apart (sim.sph.constraints).
# "wendland": 0.5, a safety net that acts only on the pairs a step brings closer: a settled or
# moving liquid never comes this close (in a settled tank its nearest neighbours sit at 0.8-0.85
# spacing, 5% of them below 0.72; a solitary wave's passage moves no pair below 0.5), so the
# pressure alone carries the water and the constraint takes no energy from a wave (at 0.87, where
# it acted between most nearest neighbours of a settled liquid, each projection an inelastic
# collision, a solitary wave lost a third of its height within 5 depths: docs/waves.md, "Waves that
# travel"). It still stops what the pressure cannot: a jet's particles meeting head-on.
# "paper": 0.8 on every pair closer than it, as the paper's formulation was built with.
PAIR_CONTACT_FRACTION = {"wendland": 0.5, "paper": 0.8}
# Monaghan's alpha of the artificial viscosity by kernel ([fluid] artificial_viscosity's default).
# "wendland": 0.002 (0.004 in the smoothing length's terms, a fifth of what delta-SPH codes
# commonly take): a solitary wave of 3 particles per height keeps 95% of its height at 5 depths
# and 93% at 10, where more viscosity takes a few per cent more (docs/waves.md, "Waves that travel");
# the delta-SPH density diffusion damps the acoustic noise.
# "paper": 0.02, as the paper's formulation was built with.
ARTIFICIAL_VISCOSITY = {"wendland": 0.002, "paper": 0.02}
# The most time steps a frame may take, checked when the run is set up (the step is fixed for
# the run): real scenes take tens to a few thousand (a 1 m dam at spacing 2 mm, 50 fps: ~1,700);
# at 10^5, a frame of even a few hundred particles takes minutes. A paddle record moving 1 cm in
# 1 ns, or an inflow of 1e8 m/s, asked for 1.26e8 steps a frame: a hang in effect
MAX_STEPS_PER_FRAME = 100_000
# the fitted lattice's relaxation before t = 0 (sim.fill.relax) pushes apart its pairs closer than
# this fraction of the spacing, just above the HCP in-layer row distance sqrt(3)/2: the rows
# moved onto a wall's constraint distance, which would start the run with a kick
RELAX_CONTACT_FRACTION = 0.87

# Acoustic Courant number: the step is also bounded by C_ac h / c0 (Monaghan 1992).
ACOUSTIC_COURANT = 0.4
# Viscous diffusion bound: dt <= C_nu h^2 / nu (Morris et al. 1997).
VISCOUS_COURANT = 0.125
# A particle faster than this fraction of h per step has left its neighbour list: numerical blow-up.
RUNAWAY_FRACTION_OF_H = 0.9


@dataclass(frozen=True)
class Derived:
    """Everything the solver derives from the scene; stored in every recording."""

    r: float  # particle radius = spacing/2, m
    h: float  # SPH support radius, m
    mass: float  # nominal particle mass rho0 * 4 sqrt(2) r^3 (HCP volume per particle), kg; each
    # particle's own mass is rho0 times the volume it fills at the start (Simulation.state.m)
    # "paper": the mass the density sum of eq. (1) takes, calibrated so that the rest lattice
    # sums to rho0 (a mass, kg)
    summation_mass: float
    rho0: float  # rest density, kg/m^3
    lattice_neighbours: int  # neighbours within h on the HCP lattice
    v_max: float  # largest speed from the initial potential and kinetic energy, m/s
    c0: float  # numerical speed of sound, m/s
    stiffness: float  # EOS constant: k (ideal, m^2/s^2) or B (Tait, Pa)
    nu: float  # total kinematic viscosity, physical + artificial, m^2/s
    diffusion: float  # delta-SPH density diffusion delta h c0, m^2/s ("wendland"; 0 for "paper")
    dt_cfl: float  # eq. (6): C r / v_max, s
    dt_acoustic: float  # C_ac h / c0, s
    dt_viscous: float  # C_nu h^2 / nu, s
    dt_max: float  # the longest stable step: the smallest of the three, s
    frame_interval: float  # simulated time between output frames, 1 / run.fps, s
    steps_per_frame: int  # equal steps a frame: ceil(frame_interval / dt_max)
    dt: float  # the time step the run takes, fluid and Bullet alike: frame_interval / steps_per_frame, s
    contact_distance: float  # pair constraint distance, m
    contact_approaching: bool  # whether the pair constraint acts only on pairs a step brings closer
    wall_distance: float  # particle centre to solid surface distance, m (= r)
    runaway_speed: float  # speed that stops the run as a blow-up (0.9 h per dt_max), m/s

    def as_dict(self) -> dict:
        return asdict(self)


def support_radius(r: float, neighbours: int) -> tuple[float, int]:
    """h for ~`neighbours` neighbours: the continuum ball (3 (N+1) / (4 pi n))^(1/3) for HCP number
    density n, lowered to just inside the next lattice shell if the HCP lattice would give more
    than N. Then both the rest lattice and a disordered flow see about N neighbours."""
    n = 1.0 / (HCP_VOLUME_PER_PARTICLE * r**3)
    h = (3.0 * (neighbours + 1) / (4.0 * math.pi * n)) ** (1.0 / 3.0)
    shells, cum = hcp_shells()
    shells = shells * r
    inside = cum[shells < h]
    count = int(inside[-1]) if inside.size else 0
    if count > neighbours:
        # the last shell inside h overshoots: stop just below it
        k = int(np.searchsorted(shells, h)) - 1
        while k > 0 and cum[k] > neighbours:
            k -= 1
        h = 0.995 * shells[k + 1]
        count = int(cum[k])
    return h, count


def lattice_kernel_sum(r: float, h: float) -> float:
    """sum_j W_poly6(x_i - x_j) over the HCP lattice around an interior particle (self included)."""
    c_poly6, _, _ = kernel_constants(h)
    n = int(math.ceil(h / (2 * r))) + 2
    pts = hcp_points((-2 * n * r,) * 3, (2 * n * r,) * 3, r)
    centre = pts[np.argmin(np.linalg.norm(pts - pts.mean(axis=0), axis=1))]
    r2 = ((pts - centre) ** 2).sum(axis=1)
    return float(sum(w_poly6(float(q), h * h, c_poly6) for q in r2[r2 < h * h]))


def _step_error(scene, steps, dt, v_fall, top, lowest_z, paddle_speeds, inflow) -> SceneError:
    """The SceneError for a time step too short to run: how short, and the input that makes it so
    (the fastest speed the scene sets, or the fall, the sound speed, the viscosity). dt: (CFL,
    acoustic, viscous) bounds, s."""
    f = scene.fluid
    dt_cfl, dt_acoustic, dt_viscous = dt
    dt_max = min(dt)
    if dt_viscous <= dt_max:
        driver = f"the viscosity (fluid.viscosity = {f.viscosity:g} m^2/s with the artificial viscosity)"
    elif f.sound_speed is not None and dt_acoustic < dt_cfl:
        driver = f"fluid.sound_speed = {f.sound_speed:g} m/s"
    else:
        speeds = [
            (v_fall, f"the fall from the water's top, z = {top:g} m, to the lowest point, z = {lowest_z:g} m")
        ]
        speeds += [
            (float(np.linalg.norm(w.velocity)), f"water[{i}].velocity") for i, w in enumerate(scene.water)
        ]
        for i, (c, (_, u)) in enumerate(zip(scene.inflows, inflow, strict=True)):
            speeds.append((u, f"inflow[{i}].series" if c.series is not None else f"inflow[{i}].velocity"))
        for i, (c, u) in enumerate(zip(scene.wavemakers, paddle_speeds, strict=True)):
            what = (
                f"wavemaker[{i}].motion (its fastest interval)" if c.motion is not None else f"wavemaker[{i}]"
            )
            speeds.append((u, what))
        v, what = max(speeds, key=lambda x: x[0])
        why = " (the sound speed is 10 times the fastest water)" if f.sound_speed is None else ""
        driver = f"{what}: {v:.4g} m/s{why}"
    where = f"{scene.source}: " if scene.source is not None else ""
    return SceneError(
        f"{where}the time step would be {dt_max:.3g} s, {steps:.3g} steps per frame of "
        f"{1.0 / scene.run.fps:g} s: expected at most {MAX_STEPS_PER_FRAME:,} (MAX_STEPS_PER_FRAME); "
        f"it is set by {driver}"
    )


def derive(
    scene: Scene,
    *,
    lowest_z: float,
    paddle_speeds: tuple[float, ...] = (),
    inflow: tuple[tuple[float, float], ...] = (),
) -> Derived:
    """Derived parameters; lowest_z is the lowest point the water can fall to (m), paddle_speeds
    the wavemakers' top speeds (m/s), inflow each inflow's highest level (m) and top speed (m/s)."""
    f = scene.fluid
    r = 0.5 * f.spacing
    h, count = support_radius(r, f.neighbours)
    rho0 = f.density
    mass = rho0 * HCP_VOLUME_PER_PARTICLE * r**3
    summation_mass = rho0 / lattice_kernel_sum(r, h)
    g = float(np.linalg.norm(scene.gravity))
    # the highest water and the fastest: the volumes', and the inflows' (their level and speed)
    top = max([w.max[2] for w in scene.water] + [level for level, _ in inflow])
    speed0 = max([float(np.linalg.norm(w.velocity)) for w in scene.water] + [u for _, u in inflow])
    speed0 = max([speed0, *paddle_speeds])  # a wavemaker's water moves at its paddle's speed
    # eq. (6): v_max from the largest potential energy and the initial speed (a forged speed of
    # 1e200 m/s, whose square overflows, must reach the step's check below as an infinite speed)
    v_fall = math.sqrt(2.0 * g * max(top - lowest_z, 0.0))
    try:
        v_max = math.sqrt(2.0 * g * max(top - lowest_z, 0.0) + speed0**2)
    except OverflowError:
        v_max = math.inf
    v_max = max(v_max, 1e-6)
    c0 = f.sound_speed if f.sound_speed is not None else 10.0 * v_max
    # artificial viscosity as a Laplacian viscosity: nu = alpha h c0 / (2 (d + 2)), d = 3
    # (Monaghan 2005, sec. 4.5)
    alpha = f.artificial_viscosity if f.artificial_viscosity is not None else ARTIFICIAL_VISCOSITY[f.kernel]
    nu = f.viscosity + alpha * h * c0 / 10.0
    dt_cfl = f.courant * r / v_max
    dt_acoustic = ACOUSTIC_COURANT * h / c0
    dt_viscous = VISCOUS_COURANT * h * h / nu if nu > 0 else math.inf
    dt_max = min(dt_cfl, dt_acoustic, dt_viscous)
    # frames every 1/fps, each an integer number of equal steps no longer than dt_max
    frame_interval = 1.0 / scene.run.fps
    steps = frame_interval / dt_max if dt_max > 0 else math.inf
    if not steps <= MAX_STEPS_PER_FRAME:
        dts = (dt_cfl, dt_acoustic, dt_viscous)
        raise _step_error(scene, steps, dts, v_fall, top, lowest_z, paddle_speeds, inflow)
    steps_per_frame = max(1, math.ceil(steps - 1e-9))
    stiffness = eos_stiffness(EOS_NAMES[f.eos], rho0, c0, f.gamma)
    # delta-SPH: 2 delta h_s c0 with h_s = h/2 the Wendland smoothing length (Molteni & Colagrossi)
    diffusion = f.density_diffusion * h * c0 if f.kernel == "wendland" else 0.0
    return Derived(
        r=r,
        h=h,
        mass=mass,
        summation_mass=summation_mass,
        rho0=rho0,
        lattice_neighbours=count,
        v_max=v_max,
        c0=c0,
        stiffness=stiffness,
        nu=nu,
        diffusion=diffusion,
        dt_cfl=dt_cfl,
        dt_acoustic=dt_acoustic,
        dt_viscous=dt_viscous,
        dt_max=dt_max,
        frame_interval=frame_interval,
        steps_per_frame=steps_per_frame,
        dt=frame_interval / steps_per_frame,
        contact_distance=(f.contact_fraction or PAIR_CONTACT_FRACTION[f.kernel]) * f.spacing,
        contact_approaching=f.kernel == "wendland",
        wall_distance=r,
        runaway_speed=RUNAWAY_FRACTION_OF_H * h / dt_max,
    )
