"""Kinematic punch: a rigid flat circular footing pushed slowly into an MPM soil block.

``run_punch(soil, depth, speed, cell_size, device) -> dict`` gives the load–penetration
curve of a flat disc footing (diameter 0.30 m, the footpad's projected diameter) pushed
at constant speed into a soil under lunar gravity, for comparison with the classical
bearing capacity of a circular footing (:func:`bearing_capacity`; docs/validation_coupled.md,
"Kinematic punch").

The block is a quarter of the problem (the footing axis on the corner of the block,
roller faces = symmetry planes at x_min and y_min); roller outer sides on a rigid base
(as in the reference study) by default. Forces reported are for the whole footing (4 × the quarter).

:func:`soil_box` builds such small symmetric blocks (also used by the footpad tests).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import warp as wp

from regolith_sim.config.soil import load_soil
from regolith_sim.config.terrain import Terrain
from regolith_sim.coupling.footpad_grid import FootpadGridContact, disc_geom
from regolith_sim.coupling.free_pad import FreePad
from regolith_sim.mpm import MPMSolver, SolverConfig
from regolith_sim.touchdown.errors import SimulationError
from regolith_sim.touchdown.soil_block import build_soil_block, settle_block, symmetry_axis

__all__ = ["soil_box", "bearing_capacity", "BearingCapacity", "run_punch", "PUNCH_DIAMETER"]

PUNCH_DIAMETER = 0.30
"""m, diameter of the flat footing (the projected diameter of the reference footpad)."""

_SYMMETRY = {"none": 1, "half": 2, "quarter": 4}


def soil_box(soil: Any, size: tuple[float, float], depth: float, cell_size: float, void_height: float = 0.3,
             symmetry: str = "quarter", device: Any = "cpu", settle: bool = True, gravity: float = 1.62,
             sides: str = "absorbing", bottom: str = "absorbing", ppc: int = 2,
             settle_duration: float | None = None):
    """A small flat soil block for contact studies, settled under gravity.

    ``soil``: a preset name (``"soil1"``..) or a Soil config; ``size`` (Lx, Ly) m of the
    block *as modelled*; ``depth`` m; ``cell_size`` m (size and depth whole multiples of
    it); ``symmetry``: ``"quarter"`` (symmetry planes x = x_min and y = y_min, roller
    faces: the axis of the problem is the corner of the block), ``"half"`` (y = y_min
    symmetry plane) or ``"none"``; the remaining sides get ``sides`` and the bottom
    ``bottom`` (``absorbing`` | ``roller`` | ``fixed``).

    Returns ``(model, state, solver, info)``; ``info`` is that of
    :func:`regolith_sim.touchdown.soil_block.build_soil_block` plus ``axis_xy`` (the (x, y) of
    the problem's axis: the block corner, the middle of the y_min face, or the centre)
    and ``symmetry_factor`` (4, 2, 1: whole-problem forces = factor × modelled forces).
    """
    if symmetry not in _SYMMETRY:
        raise ValueError(f"soil_box.symmetry: {symmetry!r} (allowed: {' | '.join(_SYMMETRY)})")
    soil_cfg = load_soil(soil) if isinstance(soil, str) else soil
    bnd: dict[str, str] = {"sides": sides, "bottom": bottom}
    if symmetry in ("quarter", "half"):
        bnd["y_min"] = "roller"
    if symmetry == "quarter":
        bnd["x_min"] = "roller"
    data: dict[str, Any] = dict(kind="terrain", name=f"box_{symmetry}", size=[float(size[0]), float(size[1])],
                                depth=float(depth), void_height=float(void_height), cell_size=float(cell_size),
                                ppc=int(ppc), boundaries=bnd, gravity=float(gravity))
    if settle_duration is not None:
        data["settle"] = {"duration": float(settle_duration)}
    terrain = Terrain.parse(data)
    model, state, info = build_soil_block(terrain, soil_cfg, device, check_memory=False)
    solver = MPMSolver(model, SolverConfig())
    info["settle_result"] = None
    if settle:
        state, info["settle_result"] = settle_block(solver, state, info)
    axis_xy = symmetry_axis(info, symmetry)
    info["axis_xy"] = axis_xy
    info["symmetry_factor"] = _SYMMETRY[symmetry]
    info["terrain"] = terrain
    return model, state, solver, info


# ---------------------------------------------------------------------------------------
# classical bearing capacity
# ---------------------------------------------------------------------------------------
class BearingCapacity(dict):
    """Result of :func:`bearing_capacity` (a dict; keys documented there)."""


def bearing_capacity(friction_angle_deg: float, cohesion: float, unit_weight: float, diameter: float,
                     embedment: float = 0.0, shear_modulus: float | None = None,
                     failure: str = "general", dilatancy_angle_deg: float = 0.0) -> BearingCapacity:
    """Ultimate bearing pressure (Pa) of a rigid rough circular footing, Vesić's general
    bearing-capacity equation

        q_ult = c N_c s_c d_c ζ_c + γ D N_q s_q d_q ζ_q + ½ γ B N_γ s_γ d_γ ζ_γ

    with N_q = e^{π tan φ} tan²(45° + φ/2), N_c = (N_q - 1) cot φ, N_γ = 2 (N_q + 1) tan φ;
    circular shape factors s_c = 1 + N_q/N_c, s_q = 1 + tan φ, s_γ = 0.6; Hansen's depth
    factors (D/B <= 1) d_q = 1 + 2 tan φ (1 - sin φ)² D/B, d_c = d_q - (1 - d_q)/(N_c tan φ),
    d_γ = 1; B the diameter, D the embedment, γ the unit weight (N/m³ = ρ g).

    ``failure``: ``"general"`` (ζ = 1); ``"local"``: Terzaghi's reduced strength
    c* = 2c/3, tan φ* = 2 tan φ / 3 in the same equation; ``"vesic"``: Vesić's
    compressibility factors from the rigidity index I_r = G / (c + q̄ tan φ) (q̄ the
    overburden at D + B/2) when I_r < I_r,crit = ½ exp((3.3 - 0.45) cot(45° - φ/2)):
    ζ_q = ζ_γ = exp(-3.8 tan φ + 3.07 sin φ log10(2 I_r) / (1 + sin φ)),
    ζ_c = ζ_q - (1 - ζ_q)/(N_c tan φ) (needs ``shear_modulus``, Pa); ``"davis"``: general
    shear with Davis' strength for non-associated flow (dilatancy angle ψ,
    ``dilatancy_angle_deg``), tan φ* = sin φ cos ψ / (1 - sin φ sin ψ),
    c* = c cos φ cos ψ / (1 - sin φ sin ψ) (ψ = φ gives back the associated values).

    Returns a dict with ``q_ult`` (Pa), ``force`` (N, q_ult × πB²/4), the factors, the
    three terms (``term_c``, ``term_q``, ``term_gamma``, Pa) and, when G is given,
    ``rigidity_index`` and ``rigidity_index_critical``.
    """
    if failure not in ("general", "local", "vesic", "davis"):
        raise ValueError(f"bearing_capacity.failure: {failure!r} (allowed: general | local | vesic | davis)")
    phi = math.radians(friction_angle_deg)
    c = float(cohesion)
    if failure == "local":
        phi = math.atan(2.0 / 3.0 * math.tan(phi))
        c = 2.0 / 3.0 * c
    elif failure == "davis":
        psi = math.radians(dilatancy_angle_deg)
        if not (0.0 <= psi <= phi):
            raise ValueError(f"bearing_capacity.dilatancy_angle_deg: {dilatancy_angle_deg} (allowed: 0 .. phi)")
        f = math.cos(psi) / (1.0 - math.sin(phi) * math.sin(psi))
        c = c * math.cos(phi) * f
        phi = math.atan(math.sin(phi) * f)
    B, D, gam = float(diameter), float(embedment), float(unit_weight)
    t = math.tan(phi)
    if phi > 1e-9:
        Nq = math.exp(math.pi * t) * math.tan(math.pi / 4 + phi / 2) ** 2
        Nc = (Nq - 1.0) / t
    else:
        Nq, Nc = 1.0, math.pi + 2.0
    Ng = 2.0 * (Nq + 1.0) * t
    sc, sq, sg = 1.0 + Nq / Nc, 1.0 + t, 0.6
    k = min(D / B, 1.0) if D / B <= 1.0 else math.atan(D / B)
    dq = 1.0 + 2.0 * t * (1.0 - math.sin(phi)) ** 2 * k
    dc = dq - (1.0 - dq) / (Nc * t) if phi > 1e-9 else 1.0 + 0.4 * k
    dg = 1.0
    zq = zc = zg = 1.0
    out = BearingCapacity()
    if shear_modulus is not None:
        qbar = gam * (D + 0.5 * B)
        ir = float(shear_modulus) / (c + qbar * t)
        ir_crit = 0.5 * math.exp((3.3 - 0.45) / math.tan(math.pi / 4 - phi / 2))
        out["rigidity_index"] = ir
        out["rigidity_index_critical"] = ir_crit
        if failure == "vesic" and ir < ir_crit:
            sphi = math.sin(phi)
            zq = math.exp(-3.8 * t + 3.07 * sphi * math.log10(2.0 * ir) / (1.0 + sphi))
            zg = zq
            zc = zq - (1.0 - zq) / (Nc * t)
    elif failure == "vesic":
        raise ValueError("bearing_capacity: failure = 'vesic' needs shear_modulus (allowed: > 0 Pa)")
    term_c = c * Nc * sc * dc * zc
    term_q = gam * D * Nq * sq * dq * zq
    term_g = 0.5 * gam * B * Ng * sg * dg * zg
    q = term_c + term_q + term_g
    out.update(q_ult=q, force=q * math.pi * B * B / 4.0, N_c=Nc, N_q=Nq, N_gamma=Ng, s_c=sc, s_q=sq,
               s_gamma=sg, d_c=dc, d_q=dq, d_gamma=dg, zeta_c=zc, zeta_q=zq, zeta_gamma=zg, term_c=term_c,
               term_q=term_q, term_gamma=term_g, phi_used_deg=math.degrees(phi), c_used=c, failure=failure,
               diameter=B, embedment=D, unit_weight=gam)
    return out


wp.set_module_options({"enable_backward": False})  # never differentiated: no adjoint code


# ---------------------------------------------------------------------------------------
# the punch
# ---------------------------------------------------------------------------------------
@wp.kernel
def _accumulate_kernel(src: wp.array(dtype=wp.vec3), dt: float, acc: wp.array(dtype=wp.vec3)):
    acc[0] = acc[0] + dt * src[0]


def run_punch(soil: Any = "soil2", depth: float = 0.1, speed: float = 0.1, cell_size: float = 0.05,
              device: Any = "cpu", diameter: float = PUNCH_DIAMETER, domain: tuple[float, float] | None = None,
              friction: float = 0.5, gravity: float = 1.62, rows: int = 200, sides: str = "roller",
              bottom: str = "fixed", progress: bool = False) -> dict:
    """Push a rigid flat circular footing into a soil block at constant speed.

    ``soil``: preset name or Soil config; ``depth``: final penetration (m) of the footing's
    bottom below the original surface; ``speed``: m/s (quasi-static: small against the
    soil's wave speed); ``cell_size``: m; ``diameter``: m; ``domain``: (half-width,
    depth) of the block in m (default: 2.5 diameters wide from the axis, 1.7 diameters
    deep, rounded to cells); ``friction``: footing–soil Coulomb coefficient; ``sides`` and
    ``bottom``: conditions of the outer faces (default roller sides on a rigid base: an
    absorbing face carries no added static load, so under a growing footing load the
    whole block would sink through it at ΔF / (ρ c_p A)).

    The footing starts with its bottom on the surface and moves down with the prescribed
    velocity (a kinematic :class:`~regolith_sim.coupling.free_pad.FreePad`); quarter
    symmetry, settled geostatic initial state.

    Returns a dict: ``penetration`` (m), ``force`` (N, vertical force of the soil on the
    whole footing), ``pressure`` (Pa, force / (π B²/4)), ``time`` (s) — arrays of about
    ``rows`` samples (each the mean over its interval of the per-step forces) — and
    ``soil`` (name), ``speed``, ``cell_size``, ``diameter``, ``domain``, ``friction``,
    ``particles``, ``steps``, ``dt``, ``wall_time_s``, ``unit_weight`` (N/m³),
    ``soil_si`` (friction_angle_deg, cohesion Pa, shear_modulus Pa, density).
    """
    if not (depth > 0.0 and speed > 0.0 and cell_size > 0.0 and diameter > 0.0):
        raise ValueError(f"run_punch: depth = {depth}, speed = {speed}, cell_size = {cell_size}, diameter = "
                         f"{diameter} (allowed: all > 0)")
    h = float(cell_size)
    if domain is None:
        domain = (2.5 * diameter, 1.7 * diameter)
    half_w = max(2, int(round(domain[0] / h))) * h
    dep = max(2, int(round(domain[1] / h))) * h
    void = max(2, int(math.ceil((depth + 2.0 * h) / h))) * h
    t_wall = time.perf_counter()
    model, state, solver, info = soil_box(soil, (half_w, half_w), dep, h, void_height=void, symmetry="quarter",
                                          device=device, gravity=gravity, sides=sides, bottom=bottom)
    s = info["soil"]
    thick = max(2.0 * h, 0.05)
    geom = disc_geom(diameter, thick)
    cx, cy = info["axis_xy"]
    pad = FreePad([[cx, cy, geom.reach]], 1.0, gravity=model.gravity_np, velocities=[[0.0, 0.0, -speed]],
                  kinematic=True, device=model.device)
    col = FootpadGridContact(pad, [geom], [[0.0, 0.0, 1.0]], model, friction=friction)
    solver.contacts.append(col)
    duration = depth / speed
    fac = float(info["symmetry_factor"])
    dt_row = duration / max(1, rows)
    acc = wp.zeros(1, dtype=wp.vec3, device=model.device)
    samples_t, samples_f = [], []
    t, t_row, i, dt = 0.0, 0.0, 0, 0.0
    # the CFL step is taken again every 20 steps: the soil under and beside the footing is
    # compressed and stretched (c_p depends on the current density), a fixed first step
    # went unstable after the footing had sunk about five cells
    while t < duration * (1.0 - 1e-9):
        if i % 20 == 0:
            dt = solver.stable_dt(state)
            if not (dt > 0.0 and math.isfinite(dt)):
                raise SimulationError(f"punch: no stable time step in step {i + 1} (t = {t:.4f} s); "
                                      "reduce the speed or the cell size")
        h_step = min(dt, duration - t)
        solver.step(state, state, h_step)
        wp.launch(_accumulate_kernel, dim=1, device=model.device, inputs=[col.force, h_step, acc])
        t += h_step
        i += 1
        if t >= t_row + dt_row * (1.0 - 1e-9) or t >= duration * (1.0 - 1e-9):
            f = acc.numpy()[0].astype(np.float64) / (t - t_row)
            acc.zero_()
            samples_t.append(0.5 * (t_row + t))
            samples_f.append(fac * f[2])
            t_row = t
            if progress:
                print(f"punch {s.name}: step {i} s = {speed * t:.4f} m F = {samples_f[-1]:.1f} N", flush=True)
        if i % 200 == 0:
            ok, idx, qty = solver.check_finite(state)
            if not ok:
                raise SimulationError(f"punch: non-finite {qty} at particle {idx} in step {i} "
                                      f"(t = {t:.4f} s); reduce the speed or the cell size")
    n_steps = i
    t = np.asarray(samples_t)
    force = np.asarray(samples_f)
    area = math.pi * diameter**2 / 4.0
    return {
        "time": t, "penetration": speed * t, "force": force, "pressure": force / area,
        "soil": s.name, "speed": float(speed), "cell_size": h, "diameter": float(diameter),
        "domain": (half_w, dep), "friction": float(friction), "particles": int(state.n), "steps": n_steps,
        "dt": dt, "wall_time_s": time.perf_counter() - t_wall, "unit_weight": s.density * gravity,
        "soil_si": {"friction_angle_deg": s.friction_angle_deg, "cohesion": s.cohesion_pa,
                    "shear_modulus": s.shear_modulus_pa, "density": s.density, "youngs_modulus": s.youngs_modulus_pa,
                    "poisson_ratio": s.poisson_ratio},
    }
