"""Explicit Material Point Method for Mohr–Coulomb regolith, in NVIDIA Warp.

Public names (stable):

``MPMModel(origin, cell_size, dims, gravity=(0, 0, -1.62), materials=..., boundaries=None, device=None)``
    Static data: grid (node (i, j, k) at origin + h (i, j, k), dims = node counts), gravity
    vector (m/s², any direction), materials, face boundary conditions.
    ``MPMModel.for_box(lower, upper, cell_size, **kw)`` builds the grid around a domain box;
    ``model.domain_lo`` / ``model.domain_hi`` give the box in which particles live;
    ``model.grid_dims`` is dims as a ``wp.vec3i`` kernel argument.
``Material(density, youngs_modulus_pa, poisson_ratio, model="elastic"|"mohr_coulomb", friction_angle_deg, cohesion_pa, dilatancy_angle_deg, relaxation_time_s)``
    SI units (Pa, kg/m³, deg for angles, s); ``Material.elastic(E, nu, rho)``,
    ``Material.mohr_coulomb(E, nu, rho, phi_deg, c, psi_deg, tau_s)`` (τ > 0: Duvaut–Lions viscoplastic).
``FaceBC(kind="roller", backing="roller", material=0)``
    Face condition; ``boundaries`` maps ``"x-" "x+" "y-" "y+" "z-" "z+"`` to a FaceBC or a
    kind string: ``free | fixed | roller | absorbing`` (default: roller, ``z+`` free).
``MPMState(n, device)``, ``MPMState.from_numpy(model, x, volume, mass, stress=None, mat_id=None, v=None)``
    Particle arrays (float32): x, v, C, stress (Cauchy, tension positive), volume, eps_p,
    visc_stress; static volume0, mass, x0, mat_id; ``version`` counter and
    ``mark_modified()``.
``SolverConfig(cfl=0.3, bulk_viscosity_linear=0.42, bulk_viscosity_quadratic=1.6, bulk_viscosity_linear_in_tension=True, damping="none", damping_coefficient=0.0, dt_max=1e-2, max_speed=None, p2g="auto", p2g_rotate=None, g2p="fast", elastic_skip=True, grid_layout="auto", sort_order="auto", fuse_steps=False, tile_chunk=256)``
    The last eight fields choose the execution path (same physics, see
    docs/benchmarks.md): ``p2g = "reference" | "atomic" | "red4" | "tile"`` (``auto``:
    red4 on CUDA, atomic on the CPU), ``g2p = "fast" | "reference"``, ``fuse_steps``
    (g2p of a step and p2g of the next in one kernel; a state changed outside the
    solver between steps must then be announced with ``state.mark_modified()`` or
    ``solver.invalidate()``).
``MPMSolver(model, config)``
    ``step(state_in, state_out, dt)`` (phases p2g, grid_update, apply_contacts,
    grid_boundary, g2p + stress_update; in place when state_out is state_in),
    ``stable_dt(state)``, ``max_speed(state)``, ``check_finite(state) -> (ok, index, quantity)``,
    ``sort_particles(state)``, ``capture_boundary_reactions(state)``, ``set_absorbing(bool)``,
    ``new_state(n=None, like=None)``, ``invalidate()``, ``memory_bytes(state=None)``,
    ``contacts`` (list of ``GridContact``), ``grid`` (``Grid``: mass, vel, force, reaction
    arrays of shape dims; on the fast path ``mass`` and ``vel`` are strided views of the
    vec4 array ``grid.node``), ``timer`` (optional per-phase timer hook).
``GridContact``
    Protocol ``apply(solver, dt)`` of grid colliders (footpads).
See docs/mpm_solver.md for the algorithm and formulas.
"""

from regolith_sim.materials.mohr_coulomb import MohrCoulombParams

from .model import BOUNDARY_KINDS, FACES, FaceBC, Material, MPMModel
from .solver import DAMPING_MODES, G2P_MODES, P2G_MODES, Grid, GridContact, MPMSolver, SolverConfig
from .state import MPMState

__all__ = [
    "BOUNDARY_KINDS",
    "DAMPING_MODES",
    "FACES",
    "G2P_MODES",
    "P2G_MODES",
    "FaceBC",
    "Grid",
    "GridContact",
    "MPMModel",
    "MPMSolver",
    "MPMState",
    "Material",
    "MohrCoulombParams",
    "SolverConfig",
]
