"""Oleo-pneumatic strut: gas spring, orifice damping, seal and bearing friction (Stribeck).

Stroke ``s`` (m) is the shortening from full extension (positive in compression), ``s_dot``
(m/s) its rate; every force is positive in compression (N). The axial force is

    F = F_a + F_h + F_f + F_stop

* gas spring (polytropic): ``F_a = A_a [P0 (V0 / (V0 - A_a s))^gamma - P_atm]``, with the
  stored energy ``E_a = P0 V0 / (gamma - 1) [(V0 / (V0 - A_a s))^(gamma - 1) - 1] - P_atm A_a s``;
  beyond ``gas_limit`` (default 0.95 V0 / A_a, a compression ratio of 20) it continues along
  its tangent so the force stays finite;
* orifice damping: ``F_h = rho A_h^3 / (2 C_d^2 A_d^2) s_dot |s_dot|`` (``A_d`` the rebound
  orifice area when ``s_dot < 0``);
* seal friction ``mu_sf |F_a|`` and bearing (journal) friction from the normal forces
  ``N_u``, ``N_l`` at the upper and lower bearings, both with the regularised Stribeck law
  :func:`stribeck_friction` (``F_S = mu_s N``, ``F_C = mu_k N``);
* bearing normal forces (:func:`bearing_normal_forces`) from the bending of the strut: a
  force ``f_lateral`` across the axis at the axle, ``L_a = axle_lever - s`` below the lower
  bearing, and the moment ``f_axial e`` of an axle offset ``e``, carried by the two bearings
  ``l_b = bearing_spacing + s`` apart (the sliding tube carries the upper bearing, so the
  spacing grows with the stroke while the axle approaches the lower bearing);
* stops: an elastic extension stop ``k_stop s`` for ``s < 0`` and a bottoming stop
  ``k_bot (s - s_bot)`` beyond ``bottom_stroke``.

The gas spring and the stops are conservative (:func:`oleo_eval` returns their force as the
spring part and their energy as the elastic energy); the orifice and friction forces only
dissipate (``F s_dot >= 0``).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from .strut_params import STRUT_LAWS, OleoParams, StrutParams, blank_params

P_ATM = 101325.0  # Pa
#: default gas-law limit as a fraction of the gas column V0 / A_a
GAS_LIMIT_FRACTION = 0.95


def orifice_coefficient(oil_density: float, hydraulic_area: float, orifice_area: float, discharge: float) -> float:
    """``rho A_h^3 / (2 C_d^2 A_d^2)`` (N s^2/m^2) of the orifice damping ``F_h = K s_dot |s_dot|``."""
    return oil_density * hydraulic_area**3 / (2.0 * discharge**2 * orifice_area**2)


def make_oleo_params(length: float, gas_area: float, gas_pressure: float, gas_volume: float,
                     orifice_area: float, polytropic: float = 1.3, atmospheric: float = P_ATM,
                     hydraulic_area: float | None = None, orifice_area_rebound: float | None = None,
                     discharge: float = 0.8, oil_density: float = 860.0, seal_friction: float = 0.0,
                     mu_static: float = 0.0, mu_kinetic: float = 0.0, v_stribeck: float = 0.01,
                     stribeck_exponent: float = 2.0, v_reg: float = 1.0e-3, bearing_spacing: float = 0.1,
                     axle_lever: float = 0.0, axle_offset: float = 0.0, stop_stiffness: float = 1.0e7,
                     bottom_stroke: float | None = None, bottom_stiffness: float = 1.0e8,
                     gas_limit: float | None = None) -> StrutParams:
    """Oleo-pneumatic strut from plain numbers (SI; pressures absolute).

    ``hydraulic_area`` defaults to ``gas_area`` (a single-chamber strut: the piston displaces
    the oil through the orifice), ``orifice_area_rebound`` to ``orifice_area``,
    ``bottom_stroke`` to ``gas_limit``. ``length`` is the fully extended length of the
    member (its rest length in a lander). ``ValueError`` for a value out of range.
    """
    if not length > 0.0:
        raise ValueError("strut length must be > 0")
    for name, v in (("gas_area", gas_area), ("gas_pressure", gas_pressure), ("gas_volume", gas_volume),
                    ("orifice_area", orifice_area), ("discharge", discharge), ("oil_density", oil_density),
                    ("v_stribeck", v_stribeck), ("v_reg", v_reg), ("bearing_spacing", bearing_spacing),
                    ("stop_stiffness", stop_stiffness), ("bottom_stiffness", bottom_stiffness)):
        if not (v > 0.0 and math.isfinite(v)):
            raise ValueError(f"{name} must be > 0")
    if not polytropic > 1.0:
        raise ValueError("polytropic exponent must be > 1")
    if not 0.0 <= atmospheric < gas_pressure:
        raise ValueError("atmospheric pressure must be in [0, gas_pressure)")
    for name, v in (("seal_friction", seal_friction), ("mu_static", mu_static), ("mu_kinetic", mu_kinetic),
                    ("axle_lever", axle_lever), ("axle_offset", axle_offset)):
        if not (v >= 0.0 and math.isfinite(v)):
            raise ValueError(f"{name} must be >= 0")
    if mu_kinetic > mu_static:
        raise ValueError("mu_kinetic must be <= mu_static")
    if not stribeck_exponent > 0.0:
        raise ValueError("stribeck_exponent must be > 0")
    column = gas_volume / gas_area
    lim = GAS_LIMIT_FRACTION * column if gas_limit is None else float(gas_limit)
    if not 0.0 < lim < column:
        raise ValueError(f"gas_limit must be in (0, V0 / A_a = {column:.6g} m)")
    bottom = lim if bottom_stroke is None else float(bottom_stroke)
    if not bottom > 0.0:
        raise ValueError("bottom_stroke must be > 0")
    o = OleoParams()
    o.gas_area = float(gas_area)
    o.gas_pressure = float(gas_pressure)
    o.gas_volume = float(gas_volume)
    o.polytropic = float(polytropic)
    o.atmospheric = float(atmospheric)
    o.gas_limit = float(lim)
    o.oil_density = float(oil_density)
    o.hydraulic_area = float(gas_area if hydraulic_area is None else hydraulic_area)
    o.orifice_area = float(orifice_area)
    o.orifice_area_rebound = float(orifice_area if orifice_area_rebound is None else orifice_area_rebound)
    if not (o.hydraulic_area > 0.0 and o.orifice_area_rebound > 0.0):
        raise ValueError("hydraulic_area and orifice_area_rebound must be > 0")
    o.discharge = float(discharge)
    o.seal_friction = float(seal_friction)
    o.mu_static = float(mu_static)
    o.mu_kinetic = float(mu_kinetic)
    o.v_stribeck = float(v_stribeck)
    o.stribeck_exponent = float(stribeck_exponent)
    o.v_reg = float(v_reg)
    o.bearing_spacing = float(bearing_spacing)
    o.axle_lever = float(axle_lever)
    o.axle_offset = float(axle_offset)
    o.stop_stiffness = float(stop_stiffness)
    o.bottom_stroke = bottom
    o.bottom_stiffness = float(bottom_stiffness)
    p = blank_params()
    p.law = STRUT_LAWS["oleo"]
    p.length = float(length)
    # the stiffest branch of the law, for the integrator's sub-step estimate
    p.stiffness = float(max(stop_stiffness, bottom_stiffness, gas_tangent_stiffness(o, lim)))
    p.bottom_stroke = bottom
    p.bottom_stiffness = float(bottom_stiffness)
    p.oleo = o
    p.active = 1
    return p


def make_oleo_params_from_table(length: float, table: dict) -> StrutParams:
    """:func:`make_oleo_params` from an ``[oleo]`` table (keys of regolith_sim/config/oleo.py:
    areas given as areas or diameters, m^2 or m)."""

    def area(name: str):
        if table.get(name + "_area") is not None:
            return float(table[name + "_area"])
        d = table.get(name + "_diameter")
        return None if d is None else math.pi / 4.0 * float(d) ** 2

    gas_area = area("piston")
    orifice = area("orifice")
    if gas_area is None or orifice is None:
        raise ValueError("an oleo strut needs piston_area (or piston_diameter) and orifice_area (or orifice_diameter)")
    keys = ("polytropic", "atmospheric", "hydraulic_area", "discharge", "oil_density", "seal_friction", "mu_static",
            "mu_kinetic", "v_stribeck", "stribeck_exponent", "v_reg", "bearing_spacing", "axle_lever",
            "axle_offset", "stop_stiffness", "bottom_stroke", "bottom_stiffness")
    kw = {k: table[k] for k in keys if table.get(k) is not None}
    return make_oleo_params(length, gas_area, float(table["gas_pressure"]), float(table["gas_volume"]), orifice,
                            orifice_area_rebound=area("orifice_rebound"), **kw)


def gas_tangent_stiffness(o: OleoParams, s: float) -> float:
    """dF_a/ds at stroke ``s`` (N/m), host side."""
    v = o.gas_volume - o.gas_area * s
    return o.polytropic * o.gas_pressure * o.gas_area**2 * o.gas_volume**o.polytropic / v ** (o.polytropic + 1.0)


# ---------------------------------------------------------------------------------- device


wp.set_module_options({"enable_backward": False})  # never differentiated: no adjoint code


@wp.func
def _gas_exact(o: OleoParams, s: float):
    """Polytropic gas force (N) and energy (J) at stroke ``s`` (below the gas limit)."""
    r = o.gas_volume / (o.gas_volume - o.gas_area * s)
    f = o.gas_area * (o.gas_pressure * wp.pow(r, o.polytropic) - o.atmospheric)
    e = (o.gas_pressure * o.gas_volume / (o.polytropic - 1.0) * (wp.pow(r, o.polytropic - 1.0) - 1.0)
         - o.atmospheric * o.gas_area * s)
    return f, e


@wp.func
def gas_spring(o: OleoParams, s: float):
    """``(F_a, E_a)``: gas force (N, compression +) and stored energy (J, 0 at s = 0)."""
    if s <= o.gas_limit:
        return _gas_exact(o, s)
    fl, el = _gas_exact(o, o.gas_limit)
    r = o.gas_volume / (o.gas_volume - o.gas_area * o.gas_limit)
    k = o.polytropic * o.gas_pressure * o.gas_area * o.gas_area / o.gas_volume * wp.pow(r, o.polytropic + 1.0)
    d = s - o.gas_limit
    return fl + k * d, el + fl * d + 0.5 * k * d * d


@wp.func
def orifice_damping(o: OleoParams, s_dot: float):
    """Orifice force ``rho A_h^3 / (2 C_d^2 A_d^2) s_dot |s_dot|`` (N)."""
    ad = o.orifice_area
    if s_dot < 0.0:
        ad = o.orifice_area_rebound
    k = o.oil_density * o.hydraulic_area * o.hydraulic_area * o.hydraulic_area / (2.0 * o.discharge * o.discharge * ad * ad)
    return k * s_dot * wp.abs(s_dot)


@wp.func
def stribeck_friction(f_static: float, f_coulomb: float, v: float, v_s: float, delta: float, v0: float):
    """Regularised Stribeck friction (N, along ``v``): ``F_S v / v0`` for ``|v| < v0``, else
    ``(F_C + (F_S - F_C) exp(-((|v| - v0) / v_s)^delta)) sgn(v)`` — continuous at ``v0``,
    tending to ``F_C`` at high speed."""
    a = wp.abs(v)
    if a < v0:
        return f_static * v / v0
    x = (a - v0) / v_s
    mag = f_coulomb + (f_static - f_coulomb) * wp.exp(-wp.pow(x, delta))
    return wp.sign(v) * mag


@wp.func
def bearing_normal_forces(o: OleoParams, s: float, f_axial: float, f_lateral: float):
    """``(N_u, N_l)``: normal forces (N, >= 0) at the upper and lower bearings of the strut
    at stroke ``s`` under a force ``f_lateral`` (N) across its axis at the axle and the
    moment ``f_axial * axle_offset`` of the axle offset (in the perpendicular plane)."""
    lb = wp.max(o.bearing_spacing + s, 1.0e-4)
    la = wp.max(o.axle_lever - s, 0.0)
    nu1 = f_lateral * la / lb
    nl1 = f_lateral * (la + lb) / lb
    m = f_axial * o.axle_offset / lb
    return wp.sqrt(nu1 * nu1 + m * m), wp.sqrt(nl1 * nl1 + m * m)


@wp.func
def stops(o: OleoParams, s: float):
    """Extension and bottoming stop: (force N, energy J)."""
    if s < 0.0:
        return o.stop_stiffness * s, 0.5 * o.stop_stiffness * s * s
    if s > o.bottom_stroke:
        d = s - o.bottom_stroke
        return o.bottom_stiffness * d, 0.5 * o.bottom_stiffness * d * d
    return 0.0, 0.0


@wp.func
def oleo_components(o: OleoParams, s: float, s_dot: float, n_bearings: float):
    """``(F_spring, F_h, F_seal, F_bearing, E_elastic)`` for the total bearing normal force
    ``n_bearings = N_u + N_l`` (N): gas + stop force, orifice force, seal and bearing
    friction (N, compression +) and the energy of the gas and the stops (J)."""
    fa, ea = gas_spring(o, s)
    fst, est = stops(o, s)
    fh = orifice_damping(o, s_dot)
    fseal_n = o.seal_friction * wp.abs(fa)
    fseal = stribeck_friction(fseal_n, fseal_n, s_dot, o.v_stribeck, o.stribeck_exponent, o.v_reg)
    fb = stribeck_friction(o.mu_static * n_bearings, o.mu_kinetic * n_bearings, s_dot, o.v_stribeck,
                           o.stribeck_exponent, o.v_reg)
    return fa + fst, fh, fseal, fb, ea + est


@wp.func
def oleo_eval(o: OleoParams, s: float, s_dot: float, f_lateral: float):
    """``(F, F_spring, E_elastic)`` of the strut with ``f_lateral`` (N) across its axis at
    the axle; the offset moment uses the strut's own gas + orifice force as the axial load."""
    fa, ea = gas_spring(o, s)
    fh = orifice_damping(o, s_dot)
    nu, nl = bearing_normal_forces(o, s, wp.abs(fa + fh), wp.abs(f_lateral))
    fs, fh2, fseal, fb, e = oleo_components(o, s, s_dot, nu + nl)
    return fs + fh2 + fseal + fb, fs, e


@wp.func
def oleo_force(p: StrutParams, s: float, s_dot: float, f_lateral: float):
    """(total force N, spring force N, elastic energy J) of an oleo strut (``strut_eval`` form)."""
    return oleo_eval(p.oleo, s, s_dot, f_lateral)


# ------------------------------------------------------------------------ NumPy twin (tests)


def gas_spring_np(o: OleoParams, s):
    """Host twin of :func:`gas_spring` (float64): ``(F_a, E_a)`` arrays."""
    s = np.asarray(s, dtype=np.float64)

    def exact(x):
        r = o.gas_volume / (o.gas_volume - o.gas_area * x)
        f = o.gas_area * (o.gas_pressure * r**o.polytropic - o.atmospheric)
        e = o.gas_pressure * o.gas_volume / (o.polytropic - 1.0) * (r ** (o.polytropic - 1.0) - 1.0) \
            - o.atmospheric * o.gas_area * x
        return f, e

    lim = o.gas_limit
    f, e = exact(np.minimum(s, lim))
    fl, el = exact(lim)
    k = gas_tangent_stiffness(o, lim)
    d = np.maximum(s - lim, 0.0)
    return np.where(s > lim, fl + k * d, f), np.where(s > lim, el + fl * d + 0.5 * k * d * d, e)


def stribeck_np(f_static, f_coulomb, v, v_s, delta, v0):
    """Host twin of :func:`stribeck_friction`."""
    v = np.asarray(v, dtype=np.float64)
    a = np.abs(v)
    x = np.maximum(a - v0, 0.0) / v_s
    high = np.sign(v) * (f_coulomb + (f_static - f_coulomb) * np.exp(-(x**delta)))
    return np.where(a < v0, f_static * v / v0, high)


@wp.kernel
def _stribeck_kernel(fs: float, fc: float, v_s: float, delta: float, v0: float, v: wp.array(dtype=float),
                     out: wp.array(dtype=float)):
    i = wp.tid()
    out[i] = stribeck_friction(fs, fc, v[i], v_s, delta, v0)


def stribeck_device(f_static: float, f_coulomb: float, v, v_s: float, delta: float, v0: float,
                    device: str = "cpu") -> np.ndarray:
    """Evaluate the device :func:`stribeck_friction` at speeds ``v`` (m/s); N."""
    va = wp.array(np.asarray(v, dtype=np.float32), dtype=float, device=device)
    out = wp.zeros(len(va), dtype=float, device=device)
    wp.launch(_stribeck_kernel, dim=len(va), inputs=[float(f_static), float(f_coulomb), float(v_s), float(delta),
                                                    float(v0), va, out], device=device)
    return out.numpy().astype(np.float64)


@wp.kernel
def _bearing_kernel(o: OleoParams, s: wp.array(dtype=float), fa: wp.array(dtype=float), fl: wp.array(dtype=float),
                    nu: wp.array(dtype=float), nl: wp.array(dtype=float)):
    i = wp.tid()
    a, b = bearing_normal_forces(o, s[i], fa[i], fl[i])
    nu[i] = a
    nl[i] = b


def bearing_forces_device(p: StrutParams, s, f_axial, f_lateral, device: str = "cpu") -> tuple[np.ndarray, np.ndarray]:
    """Evaluate :func:`bearing_normal_forces` on arrays (m, N, N); returns ``(N_u, N_l)`` in N."""
    s = np.atleast_1d(np.asarray(s, dtype=np.float32))
    fa = np.broadcast_to(np.asarray(f_axial, dtype=np.float32), s.shape).copy()
    fl = np.broadcast_to(np.asarray(f_lateral, dtype=np.float32), s.shape).copy()
    arrs = [wp.array(x, dtype=float, device=device) for x in (s, fa, fl)]
    nu = wp.zeros(len(s), dtype=float, device=device)
    nl = wp.zeros(len(s), dtype=float, device=device)
    wp.launch(_bearing_kernel, dim=len(s), inputs=[p.oleo, *arrs, nu, nl], device=device)
    return nu.numpy().astype(np.float64), nl.numpy().astype(np.float64)
