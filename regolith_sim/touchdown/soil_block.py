"""Build an MPM soil block (model + particle state) from a terrain and a soil config.

The soil enters through its SI view (:meth:`regolith_sim.config.soil.Soil.si`), from
which the solver's material is built (:func:`soil_material`). The block is axis-aligned in the slope frame, the free surface is the
plane z = 0, x and y are centred on 0, and a slope is modelled by rotated gravity
(docs/design.md, "Frames"; docs/validation.md, "MPM core").

A terrain with a topography or boulders (:mod:`regolith_sim.touchdown.surface`) fills the
block from ``-depth`` up to the surface: the regular seeding reaches the highest ground
point (rounded up to a cell) and keeps the particles below the ground and outside the
boulders; the initial stress follows the local depth below the ground above each
particle.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from regolith_sim.config.errors import ConfigError
from regolith_sim.config.soil import Soil, SoilSI, load_soil
from regolith_sim.config.terrain import Terrain
from regolith_sim.mpm import geostatic
from regolith_sim.mpm.model import FaceBC, Material, MPMModel
from regolith_sim.mpm.state import MPMState

from .surface import TerrainSurface, terrain_surface

__all__ = [
    "soil_material",
    "block_boundaries",
    "build_soil_block",
    "symmetry_axis",
    "settle_defaults",
    "settle_block",
]

_FACE_NAMES = {"x_min": "x-", "x_max": "x+", "y_min": "y-", "y_max": "y+", "z_min": "z-", "z_max": "z+"}


def soil_material(s: SoilSI) -> Material:
    """The solver's Mohr–Coulomb :class:`regolith_sim.mpm.model.Material` of a soil."""
    return Material.mohr_coulomb(s.youngs_modulus_pa, s.poisson_ratio, s.density, s.friction_angle_deg,
                                 cohesion_pa=s.cohesion_pa, dilatancy_angle_deg=s.dilatancy_angle_deg,
                                 relaxation_time_s=s.relaxation_time_s)


def block_boundaries(terrain: Terrain) -> dict[str, Any]:
    """Solver face conditions of a terrain; absorbing sides are backed by rollers, an
    absorbing bottom by a fixed face (used while settling and for the static reaction)."""
    out: dict[str, Any] = {}
    for name, kind in terrain.boundaries.faces().items():
        face = _FACE_NAMES[name]
        if kind == "absorbing":
            out[face] = FaceBC(kind="absorbing", backing="fixed" if face == "z-" else "roller", material=0)
        else:
            out[face] = kind
    return out


def _initial_utilisation(s: SoilSI, slope_deg: float, g: float, depth: float, mode: str,
                         azimuth: float) -> float:
    """Largest Mohr–Coulomb utilisation of the initial stress over the block depth."""
    d = np.linspace(0.0, depth, 65)[1:]
    x = np.zeros((d.size, 3))
    x[:, 2] = -d
    sig = geostatic.geostatic_stress(x, 0.0, s.density, g, slope_deg, azimuth, s.K0, mode)
    return float(np.max(geostatic.mohr_coulomb_utilisation(sig, s.friction_angle_deg, s.cohesion_pa)))


def build_soil_block(terrain: Terrain, soil: Soil | None = None, device: Any = "cpu",
                     cell_size: float | None = None, gravity: float | None = None, check_memory: bool = True,
                     source: str | None = None):
    """Soil block of ``terrain`` as MPM objects.

    ``soil`` (a Soil config, default ``terrain.soil``), ``device`` (``"cpu"``/``"cuda"``),
    ``cell_size`` (m; default the terrain's own, :attr:`MPMSetup.cell_size_m` for a case),
    ``gravity`` (m/s², default ``terrain.gravity``).

    Returns ``(model, state, info)``: an :class:`~regolith_sim.mpm.model.MPMModel`, an
    :class:`~regolith_sim.mpm.state.MPMState` with the geostatic stress of
    ``terrain.initial_stress``, and a dict with ``cell_size`` (m), ``particles``,
    ``grid_dims``, ``surface_z`` (m), ``soil_lower``/``soil_upper`` (m), ``gravity``
    (m/s², vector), ``slope_deg``, ``uphill_unit``, ``initial_stress``, ``K0``,
    ``soil`` (:class:`~regolith_sim.config.soil.SoilSI`), ``initial_yield_utilisation`` (largest Mohr–Coulomb
    utilisation of the initial stress; > 1 means the state lies outside the yield
    surface and the block will yield at once), ``surface`` (the terrain's
    :class:`~regolith_sim.touchdown.surface.TerrainSurface`, or None for the plane).
    Raises ConfigError for bad inputs (``source``: the terrain file, named in them).
    """
    soil = soil if soil is not None else terrain.soil
    if soil is None:
        raise ConfigError("no soil given (allowed: a preset name, a soil file or an inline [soil] table)",
                          field="soil")
    s = load_soil(soil).si()
    if cell_size is not None:
        terrain = terrain.with_overrides(cell_size=float(cell_size))
    dev = str(device or "cpu")
    if check_memory:
        terrain.check_size(dev)
    else:
        terrain.check_grid()
    h = terrain.cell_size_for()
    g = float(terrain.gravity if gravity is None else gravity)
    if not (g > 0.0 and math.isfinite(g)):
        raise ConfigError(f"{g} m/s^2 is out of range (allowed: > 0)", field="gravity")
    lx, ly = terrain.size
    nx, ny, nz, nvoid = terrain.cell_counts()
    lower = np.array([-0.5 * nx * h, -0.5 * ny * h, -nz * h])
    upper_soil = np.array([0.5 * nx * h, 0.5 * ny * h, 0.0])
    surface = terrain_surface(terrain, source=source or terrain.source)
    if surface is not None:
        upper_soil[2] = _surface_top(surface, lower, upper_soil, h, source or terrain.source)
    upper_grid = upper_soil + np.array([0.0, 0.0, nvoid * h])
    g_vec = geostatic.slope_gravity(g, terrain.slope_deg, terrain.uphill_azimuth_deg)
    model = MPMModel.for_box(lower, upper_grid, h, gravity=tuple(g_vec.tolist()), materials=[soil_material(s)],
                             boundaries=block_boundaries(terrain), device=dev)
    if surface is None:
        # seeded and stressed on the device (the NumPy seed_block + geostatic_stress, in one kernel)
        state = geostatic.seed_block_state(model, lower, upper_soil, h, terrain.ppc, s.density, g, terrain.slope_deg,
                                           terrain.uphill_azimuth_deg, s.K0, terrain.initial_stress)
        depth = terrain.depth
    else:
        # filled up to the shaped ground, the stress from the local depth below it
        x, vol = geostatic.seed_block(lower, upper_soil, h, terrain.ppc)
        x, vol, surface_z = _below_surface(surface, x, vol)
        stress = geostatic.geostatic_stress(x, surface_z, s.density, g, terrain.slope_deg,
                                            terrain.uphill_azimuth_deg, s.K0, terrain.initial_stress)
        state = MPMState.from_numpy(model, x, vol, None, stress=stress, mat_id=0)
        depth = float(upper_soil[2] - lower[2])
    util = _initial_utilisation(s, terrain.slope_deg, g, depth, terrain.initial_stress, terrain.uphill_azimuth_deg)
    if util > 1.0 + 1e-6:
        warnings.warn(
            f"initial {terrain.initial_stress} stress of soil {s.name or '?'} on a {terrain.slope_deg:g} deg slope "
            f"lies outside the Mohr-Coulomb surface (utilisation {util:.3f}); the block yields at the first step",
            RuntimeWarning, stacklevel=2)
    info = {
        "cell_size": h,
        "particles": int(state.n),
        "grid_dims": tuple(model.dims),
        "surface_z": 0.0,
        "soil_lower": lower,
        "soil_upper": upper_soil,
        "gravity": g_vec,
        "slope_deg": float(terrain.slope_deg),
        "uphill_unit": geostatic.uphill_vector(terrain.uphill_azimuth_deg),
        "initial_stress": terrain.initial_stress,
        "K0": s.K0,
        "soil": s,
        "initial_yield_utilisation": util,
        "settle": settle_defaults(terrain, s),
        "surface": surface,
    }
    return model, state, info


def _surface_top(surface: TerrainSurface, lower: np.ndarray, upper: np.ndarray, h: float,
                 source: str | None) -> float:
    """Top of the seeded box (m): the highest ground point over the block rounded up to a
    cell; the map must cover the block and the ground stay a cell above its bottom."""
    surface.check_covers([lower[0], upper[0]], [lower[1], upper[1]], 0.0,
                         f"the soil block ({upper[0] - lower[0]:g} x {upper[1] - lower[1]:g} m)", "size", source)
    n = 8 * max(2, int(math.ceil(max(upper[0] - lower[0], upper[1] - lower[1]) / h)))
    gx, gy = np.meshgrid(np.linspace(lower[0], upper[0], n), np.linspace(lower[1], upper[1], n), indexing="ij")
    z = surface.height_at(gx, gy)
    if surface.heights is not None:  # the map's own nodes inside the block
        b = surface.bounds()
        xs = b[0] + surface.spacing[0] * np.arange(surface.heights.shape[0])
        ys = b[2] + surface.spacing[1] * np.arange(surface.heights.shape[1])
        ix = (xs >= lower[0]) & (xs <= upper[0])
        iy = (ys >= lower[1]) & (ys <= upper[1])
        if ix.any() and iy.any():
            z = np.concatenate([z.ravel(), surface.heights[np.ix_(ix, iy)].ravel()])
    z_min, z_max = float(np.min(z)), float(np.max(z))
    if z_min < lower[2] + h:
        raise ConfigError(f"the ground reaches down to {z_min:.4g} m, within a cell ({h:g} m) of the block's bottom "
                          f"at {lower[2]:g} m (allowed: depth > {-z_min + h:.4g} m)", field="depth", source=source)
    return h * math.ceil(z_max / h - 1e-9)


def _below_surface(surface: TerrainSurface, x: np.ndarray, vol: np.ndarray):
    """The seeded particles below the ground and outside the boulders, and the ground
    height above each (m)."""
    zs = surface.height_at(x[:, 0], x[:, 1])
    keep = x[:, 2] < zs
    if surface.bodies:
        d, _ = surface.distance(x[keep], ground=False)
        inside = np.zeros(len(x), dtype=bool)
        inside[np.flatnonzero(keep)] = d <= 0.0
        keep &= ~inside
    return x[keep], vol[keep], zs[keep]
#: the settling schedule: CFL factor of the settling steps (bulk viscosity off: the mass-
#: proportional damping dissipates instead) and the duration in units of 1/ω₁ (docs/benchmarks.md,
#: "Settling")
SETTLE_CFL = 0.6
SETTLE_OMEGA_T = 6.0


def settle_defaults(terrain: Terrain, s: SoilSI) -> dict[str, float | bool]:
    """Duration (s), damping rate (1/s) and CFL factor of the settling stage.

    The slowest mode of the block is its first shear mode across the depth H (fixed
    bottom, free top): ω₁ = π c_s / (2 H), c_s = sqrt(G/ρ). A mass-proportional damping
    rate ``c = 2 ω₁`` damps that mode critically and every faster mode at the rate ω₁;
    the default duration :data:`SETTLE_OMEGA_T`/ω₁ leaves (1 + ω₁t) e^{-ω₁t} ≈ 2 % of an
    initial residual of the slowest mode (less of every faster one), which moves the
    touchdown loads by less than 0.1 % against two full periods (docs/benchmarks.md).
    The settling steps run at the CFL factor :data:`SETTLE_CFL` without bulk viscosity.
    """
    cs = math.sqrt(s.shear_modulus_pa / s.density)
    omega = math.pi * cs / (2.0 * terrain.depth)
    st = terrain.settle
    damping = st.damping if st.damping is not None else 2.0 * omega
    duration = st.duration if st.duration is not None else SETTLE_OMEGA_T / omega
    return {"enabled": bool(st.enabled), "duration": float(duration), "damping": float(damping),
            "omega1": float(omega), "cfl": SETTLE_CFL, "bulk_viscosity": False}


def settle_block(solver: Any, state: Any, info: dict[str, Any], dt: float | None = None,
                 progress: bool = False):
    """Run the terrain's settling stage on a block built by :func:`build_soil_block`
    (no-op when disabled). Returns ``(state, SettleResult | None)``."""
    st = info["settle"]
    if not st["enabled"]:
        return state, None
    return geostatic.settle(solver, state, st["duration"], st["damping"], dt=dt, progress=progress,
                            cfl=st.get("cfl"), bulk_viscosity=bool(st.get("bulk_viscosity", True)))


def symmetry_axis(info: dict[str, Any], symmetry: str) -> tuple[float, float]:
    """The (x, y) of the vertical axis a block modelled with ``symmetry`` ("quarter": the
    block's lower corner; "half": the middle of its lower y face; else its centre) is
    centred on, m, from the ``soil_lower``/``soil_upper`` of :func:`build_soil_block`'s info."""
    lo, hi = info["soil_lower"], info["soil_upper"]
    if symmetry == "quarter":
        return float(lo[0]), float(lo[1])
    if symmetry == "half":
        return 0.5 * float(lo[0] + hi[0]), float(lo[1])
    return 0.5 * float(lo[0] + hi[0]), 0.5 * float(lo[1] + hi[1])
