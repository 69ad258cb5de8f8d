"""Two-mass landing-gear drop-test rig with an oleo-pneumatic strut (Warp, one thread per rig).

Model (plane x-z, z up, ground at z = 0):

* the sprung mass ``m1`` (carriage + strut cylinder) moves vertically only (guide rails);
* the strut axis is fixed to it, inclined ``strut_angle`` from the vertical; the unsprung
  mass ``m2`` (sliding tube, axle, wheel) slides along the axis, the stroke ``s`` being the
  shortening from full extension; the bearings carry the force across the axis;
* the tyre below ``m2`` pushes on the ground with ``G_z = F_t(delta) + c_t delta_dot``
  (``>= 0``), ``F_t`` a polynomial ``k1 delta + k2 delta^2 + k3 delta^3`` or a
  piecewise-linear table through (0, 0); ``delta`` is the tyre deflection;
* longitudinal ground force ``G_x = -mu_w G_z sat(v_slip / v_slip_reg)`` with the slip
  speed ``v_slip = x2_dot + v_forward - omega R`` of a wheel of inertia ``I_w`` spun up by
  it (``I_w = 0``: no wheel spin modelled, ``G_x = 0``); ``v_forward`` is the speed of the
  ground under the rig (a belt or spin-up platform; 0 for a plain drop);
* the strut force (:mod:`regolith_sim.lander.strut_oleo`) with the bearing normal forces of
  its bending: the force across the axis (the bearings' reaction on the sliding tube, from
  the ground force, gravity and the tube's inertia of the previous step) at the axle, and the
  moment of the axle offset under the axial ground load.

Equations (``a = (sin t, -cos t)`` the axis downwards, ``n = (cos t, sin t)``)::

    (m1 + m2 sin^2 t) z1'' = -m1 g + L - m2 g sin^2 t + F cos t + sin t (G . n)
    s'' = -z1'' cos t - (F + G . a + m2 g cos t) / m2
    I_w omega' = -G_x R

integrated by symplectic Euler with the step ``dt``. The energy budget is kept exactly in
the same discretisation: kinetic, gravity (and lift ``L``) potential, gas + stop energy,
tyre elastic energy, the work of the orifice, the seal and bearing friction, the tyre
damping, the ground friction and the work put in by a moving ground.

Sampled outputs (every ``out_every`` steps): :data:`CHANNELS`; per-rig extremes and the
energy split at maximum stroke: :data:`PEAKS`. Displacements are measured downwards from
first tyre contact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .strut_oleo import bearing_normal_forces, gas_spring, gas_spring_np, oleo_components
from .strut_params import OleoParams, StrutParams

CHANNELS = (
    "time_s", "sprung_disp_m", "unsprung_disp_m", "stroke_m", "stroke_rate_mps", "ground_fz_N", "ground_fx_N",
    "strut_force_N", "gas_force_N", "oil_force_N", "seal_friction_N", "bearing_friction_N", "bearing_upper_N",
    "bearing_lower_N", "tyre_deflection_m", "wheel_speed_radps", "energy_kinetic_J", "energy_potential_J",
    "energy_strut_elastic_J", "energy_tyre_elastic_J", "work_oil_J", "work_seal_J", "work_bearing_J",
    "work_tyre_damping_J", "work_ground_friction_J", "work_external_J", "energy_error_J",
)
PEAKS = (
    "max_ground_fz_N", "max_stroke_m", "max_sprung_disp_m", "max_unsprung_disp_m", "max_strut_force_N",
    "strut_work_at_max_stroke_J", "gas_work_at_max_stroke_J", "oil_work_at_max_stroke_J",
    "friction_work_at_max_stroke_J", "time_of_max_stroke_s", "max_abs_ground_fx_N", "max_abs_energy_error_J",
    "time_of_max_ground_fz_s", "seal_work_at_max_stroke_J", "bearing_work_at_max_stroke_J", "contact_time_s",
)
NCH = len(CHANNELS)
NPK = len(PEAKS)
TYRE_LAWS = {"polynomial": 0, "table": 1}


wp.set_module_options({"enable_backward": False})  # never differentiated: no adjoint code


@wp.struct
class DropRigParams:
    sprung_mass: float  # m1, kg
    unsprung_mass: float  # m2, kg
    gravity: float  # m/s^2
    lift: float  # constant upward force on the sprung mass, N
    velocity: float  # downward speed at release, m/s
    gap: float  # tyre above the ground at release, m
    strut_angle: float  # rad from the vertical
    stroke0: float  # stroke at release (extension-stop equilibrium), m
    tyre_law: int  # TYRE_LAWS
    tyre_k1: float  # N/m
    tyre_k2: float  # N/m^2
    tyre_k3: float  # N/m^3
    tyre_damping: float  # N s/m
    tyre_radius: float  # rolling radius, m
    wheel_inertia: float  # kg m^2 (0: no wheel spin)
    ground_friction: float  # mu_w, -
    slip_reg: float  # regularisation speed of the ground friction, m/s
    forward_speed: float  # ground speed under the rig, m/s
    oleo: OleoParams


@wp.func
def tyre_force(p: DropRigParams, td: wp.array2d(dtype=float), tf: wp.array2d(dtype=float), nt: int, i: int,
               delta: float):
    """Tyre elastic force (N) and energy (J) at deflection ``delta`` (> 0)."""
    if p.tyre_law == 0:
        f = delta * (p.tyre_k1 + delta * (p.tyre_k2 + delta * p.tyre_k3))
        e = delta * delta * (0.5 * p.tyre_k1 + delta * (p.tyre_k2 / 3.0 + delta * p.tyre_k3 / 4.0))
        return f, e
    # piecewise linear through (0, 0) and the table points, extrapolated along the last segment
    d0 = float(0.0)
    f0 = float(0.0)
    e = float(0.0)
    for j in range(nt):
        d1 = td[i, j]
        f1 = tf[i, j]
        if delta <= d1 or j == nt - 1:
            k = (f1 - f0) / (d1 - d0)
            x = delta - d0
            return f0 + k * x, e + f0 * x + 0.5 * k * x * x
        e += 0.5 * (f0 + f1) * (d1 - d0)
        d0 = d1
        f0 = f1
    return 0.0, 0.0


@wp.kernel
def drop_rig_kernel(params: wp.array(dtype=DropRigParams), td: wp.array2d(dtype=float),
                    tf: wp.array2d(dtype=float), tn: wp.array(dtype=int), n_steps: int, dt: float, out_every: int,
                    out: wp.array3d(dtype=float), peaks: wp.array2d(dtype=float)):
    i = wp.tid()
    p = params[i]
    o = p.oleo
    nt = tn[i]
    m1 = p.sprung_mass
    m2 = p.unsprung_mass
    g = p.gravity
    ct = wp.cos(p.strut_angle)
    st = wp.sin(p.strut_angle)
    R = p.tyre_radius
    # state (z1: sprung height relative to release)
    z1 = float(0.0)
    v1 = -p.velocity
    s = p.stroke0
    sd = float(0.0)
    # wheel speed in float64: near rolling its increments fall below float32 resolution
    om64 = wp.float64(0.0)
    if R > 0.0:
        om64 = wp.float64(p.forward_speed / R)  # a plain drop: the wheel turns with the ground (no slip)
    if p.wheel_inertia > 0.0:
        om64 = wp.float64(0.0)  # spin-up: the wheel starts at rest
    R64 = wp.float64(R)
    a1 = -g
    # contact bookkeeping
    touched = int(0)
    z1c = float(0.0)
    z2c = float(0.0)
    tc = float(0.0)
    # energy accumulators (float64: many small increments)
    w_oil = wp.float64(0.0)
    w_seal = wp.float64(0.0)
    w_bear = wp.float64(0.0)
    w_tdamp = wp.float64(0.0)
    w_gfric = wp.float64(0.0)
    w_ext = wp.float64(0.0)
    w_strut = wp.float64(0.0)
    e0 = wp.float64(0.0)
    # extremes
    fz_max = float(0.0)
    t_fz = float(0.0)
    s_max = float(-1.0e30)
    z1_max = float(0.0)
    z2_max = float(0.0)
    f_run = float(-1.0e30)
    f_at = float(0.0)
    ws_at = float(0.0)
    wg_at = float(0.0)
    wo_at = float(0.0)
    wsl_at = float(0.0)
    wb_at = float(0.0)
    t_smax = float(0.0)
    fx_max = float(0.0)
    err_max = float(0.0)
    n_out = out.shape[1]
    for step in range(n_steps + 1):
        t = float(step) * dt
        z2 = z1 + (s - p.stroke0) * ct  # axle height relative to release
        v2z = v1 + sd * ct
        v2x = -sd * st
        h = p.gap + z2  # tyre bottom above the ground
        delta = -h
        gz = float(0.0)
        fel = float(0.0)
        et = float(0.0)
        if delta > 0.0:
            fel, et = tyre_force(p, td, tf, nt, i, delta)
            gz = wp.max(fel - p.tyre_damping * v2z, 0.0)
            if touched == 0:
                touched = 1
                z1c = z1
                z2c = z2
                tc = t
        om = float(om64)
        gx = float(0.0)
        slip = float(wp.float64(v2x + p.forward_speed) - om64 * R64)
        if p.wheel_inertia > 0.0 and gz > 0.0:
            gx = -p.ground_friction * gz * wp.clamp(slip / p.slip_reg, -1.0, 1.0)
        gn = gx * ct + gz * st
        ga = gx * st - gz * ct
        r_n = m2 * a1 * st - gn + m2 * g * st  # bearings' reaction across the axis
        f_ax = -ga
        nu, nl = bearing_normal_forces(o, s, wp.abs(f_ax), wp.abs(r_n))
        fs, fh, fseal, fb, e_el = oleo_components(o, s, sd, nu + nl)
        f = fs + fh + fseal + fb
        # energies of the present state
        ke = 0.5 * m1 * v1 * v1 + 0.5 * m2 * (v2x * v2x + v2z * v2z)
        ke_w = wp.float64(0.5 * p.wheel_inertia) * om64 * om64
        pe = (m1 * g - p.lift) * z1 + m2 * g * z2
        e_now = wp.float64(ke) + ke_w + wp.float64(pe) + wp.float64(e_el) + wp.float64(et)
        diss = w_oil + w_seal + w_bear + w_tdamp + w_gfric - w_ext
        if step == 0:
            e0 = e_now
        err = float(e_now + diss - e0)
        err_max = wp.max(err_max, wp.abs(err))
        # extremes (displacements from first contact, downwards)
        d1 = float(0.0)
        d2 = float(0.0)
        if touched == 1:
            d1 = z1c - z1
            d2 = z2c - z2
        if gz > fz_max:
            fz_max = gz
            t_fz = t
        fx_max = wp.max(fx_max, wp.abs(gx))
        z1_max = wp.max(z1_max, d1)
        z2_max = wp.max(z2_max, d2)
        f_run = wp.max(f_run, f)
        if s > s_max:
            s_max = s
            f_at = f_run
            ws_at = float(w_strut)
            wo_at = float(w_oil)
            wsl_at = float(w_seal)
            wb_at = float(w_bear)
            fa_only, ea_only = gas_spring(o, s)
            wg_at = ea_only
            t_smax = t
        if step % out_every == 0:
            k = step // out_every
            if k < n_out:
                out[i, k, 0] = t
                out[i, k, 1] = d1
                out[i, k, 2] = d2
                out[i, k, 3] = s
                out[i, k, 4] = sd
                out[i, k, 5] = gz
                out[i, k, 6] = gx
                out[i, k, 7] = f
                out[i, k, 8] = fs
                out[i, k, 9] = fh
                out[i, k, 10] = fseal
                out[i, k, 11] = fb
                out[i, k, 12] = nu
                out[i, k, 13] = nl
                out[i, k, 14] = wp.max(delta, 0.0)
                out[i, k, 15] = om
                out[i, k, 16] = ke + float(ke_w)
                out[i, k, 17] = pe
                out[i, k, 18] = e_el
                out[i, k, 19] = et
                out[i, k, 20] = float(w_oil)
                out[i, k, 21] = float(w_seal)
                out[i, k, 22] = float(w_bear)
                out[i, k, 23] = float(w_tdamp)
                out[i, k, 24] = float(w_gfric)
                out[i, k, 25] = float(w_ext)
                out[i, k, 26] = err
        if step == n_steps:
            break
        # --- accelerations and the symplectic Euler update ---
        a1 = (-m1 * g + p.lift - m2 * g * st * st + f * ct + st * gn) / (m1 + m2 * st * st)
        sdd = -a1 * ct - (f + ga + m2 * g * ct) / m2
        v1 = v1 + dt * a1
        sd = sd + dt * sdd
        if p.wheel_inertia > 0.0:
            om64 = om64 - wp.float64(dt * gx * R / p.wheel_inertia)
        z1 = z1 + dt * v1
        s = s + dt * sd
        # work of the dissipative forces over the step (new velocities)
        w_oil += wp.float64(fh * sd * dt)
        w_seal += wp.float64(fseal * sd * dt)
        w_bear += wp.float64(fb * sd * dt)
        w_strut += wp.float64(f * sd * dt)
        if delta > 0.0:
            w_tdamp += wp.float64((gz - fel) * (-(v1 + sd * ct)) * dt)
        slip_n = wp.float64(-sd * st + p.forward_speed) - om64 * R64
        w_gfric += wp.float64(-gx * dt) * slip_n
        w_ext += wp.float64(-gx * p.forward_speed * dt)
    peaks[i, 0] = fz_max
    peaks[i, 1] = s_max
    peaks[i, 2] = z1_max
    peaks[i, 3] = z2_max
    peaks[i, 4] = f_at
    peaks[i, 5] = ws_at
    peaks[i, 6] = wg_at
    peaks[i, 7] = wo_at
    peaks[i, 8] = wsl_at + wb_at
    peaks[i, 9] = t_smax - tc
    peaks[i, 10] = fx_max
    peaks[i, 11] = err_max
    peaks[i, 12] = t_fz - tc
    peaks[i, 13] = wsl_at
    peaks[i, 14] = wb_at
    peaks[i, 15] = tc


# ---------------------------------------------------------------------------------- host


@dataclass
class TyreLaw:
    """Tyre elastic law: ``polynomial`` (``k1..k3`` in N/m, N/m^2, N/m^3) or ``table``
    (``deflection`` m and ``force`` N, increasing, through (0, 0) implied)."""

    law: str = "polynomial"
    k1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0
    deflection: tuple[float, ...] = ()
    force: tuple[float, ...] = ()
    damping: float = 0.0  # N s/m


@dataclass
class DropRig:
    """One drop test (SI)."""

    strut: StrutParams
    tyre: TyreLaw
    sprung_mass: float
    unsprung_mass: float
    velocity: float
    gravity: float = 9.80665
    lift: float = 0.0
    gap: float = 0.0
    strut_angle_deg: float = 0.0
    tyre_radius: float = 0.2
    wheel_inertia: float = 0.0
    ground_friction: float = 0.0
    slip_reg: float = 0.05
    forward_speed: float = 0.0


@dataclass
class DropRigResult:
    """Sampled channels ``series[name]`` (n_rig, n_out) and ``peaks[name]`` (n_rig,)."""

    series: dict[str, np.ndarray]
    peaks: dict[str, np.ndarray]
    dt: float
    n_steps: int

    def rig(self, k: int) -> tuple[dict[str, np.ndarray], dict[str, float]]:
        return {c: v[k] for c, v in self.series.items()}, {c: float(v[k]) for c, v in self.peaks.items()}


def release_stroke(strut: StrutParams) -> float:
    """Stroke (m, <= 0) where the gas preload balances the extension stop (free strut)."""
    o = strut.oleo
    s = 0.0
    for _ in range(50):
        fa, _e = gas_spring_np(o, s)
        k_gas = (gas_spring_np(o, s + 1e-7)[0] - fa) / 1e-7
        r = float(fa) + o.stop_stiffness * min(s, 0.0)
        s -= r / (k_gas + o.stop_stiffness)
        if abs(r) < 1e-9 * o.stop_stiffness * 1e-6:
            break
    return min(s, 0.0)


def _rig_params(r: DropRig) -> DropRigParams:
    if r.strut.law != 3:
        raise ValueError("the drop rig needs an oleo strut (law 'oleo')")
    for name, v in (("sprung_mass", r.sprung_mass), ("unsprung_mass", r.unsprung_mass), ("gravity", r.gravity),
                    ("tyre_radius", r.tyre_radius), ("slip_reg", r.slip_reg)):
        if not (v > 0.0 and math.isfinite(v)):
            raise ValueError(f"{name} must be > 0")
    q = DropRigParams()
    q.sprung_mass = float(r.sprung_mass)
    q.unsprung_mass = float(r.unsprung_mass)
    q.gravity = float(r.gravity)
    q.lift = float(r.lift)
    q.velocity = float(r.velocity)
    q.gap = float(r.gap)
    q.strut_angle = math.radians(r.strut_angle_deg)
    q.stroke0 = float(release_stroke(r.strut))
    q.tyre_law = TYRE_LAWS[r.tyre.law]
    q.tyre_k1 = float(r.tyre.k1)
    q.tyre_k2 = float(r.tyre.k2)
    q.tyre_k3 = float(r.tyre.k3)
    q.tyre_damping = float(r.tyre.damping)
    q.tyre_radius = float(r.tyre_radius)
    q.wheel_inertia = float(r.wheel_inertia)
    q.ground_friction = float(r.ground_friction)
    q.slip_reg = float(r.slip_reg)
    q.forward_speed = float(r.forward_speed)
    q.oleo = r.strut.oleo
    return q


def run_drop_rigs(rigs: list[DropRig], duration: float, dt: float = 1.0e-6, output_interval: float = 1.0e-4,
                  device: str | None = None) -> DropRigResult:
    """Run drop tests side by side (one thread each) for ``duration`` s with the step ``dt``;
    sample the channels every ``output_interval`` s (rounded to whole steps)."""
    if not rigs:
        raise ValueError("no rigs")
    if not (dt > 0.0 and duration > dt):
        raise ValueError("need 0 < dt < duration")
    d = wp.get_device(device)
    n = len(rigs)
    n_steps = int(math.ceil(duration / dt - 1e-9))
    every = max(1, int(round(output_interval / dt)))
    n_out = n_steps // every + 1
    nt = max([len(r.tyre.deflection) for r in rigs] + [1])
    td = np.ones((n, nt), dtype=np.float32)
    tf = np.zeros((n, nt), dtype=np.float32)
    tn = np.zeros(n, dtype=np.int32)
    for k, r in enumerate(rigs):
        if r.tyre.law == "table":
            dd = np.asarray(r.tyre.deflection, dtype=np.float64)
            ff = np.asarray(r.tyre.force, dtype=np.float64)
            if len(dd) < 1 or len(dd) != len(ff) or np.any(np.diff(np.concatenate([[0.0], dd])) <= 0.0):
                raise ValueError("tyre table needs increasing deflections > 0 and one force per deflection")
            td[k, : len(dd)] = dd
            tf[k, : len(dd)] = ff
            tn[k] = len(dd)
    params = wp.array([_rig_params(r) for r in rigs], dtype=DropRigParams, device=d)
    out = wp.zeros((n, n_out, NCH), dtype=float, device=d)
    peaks = wp.zeros((n, NPK), dtype=float, device=d)
    wp.launch(drop_rig_kernel, dim=n, device=d,
              inputs=[params, wp.array(td, dtype=float, device=d), wp.array(tf, dtype=float, device=d),
                      wp.array(tn, dtype=int, device=d), n_steps, float(dt), every, out, peaks])
    o = out.numpy().astype(np.float64)
    pk = peaks.numpy().astype(np.float64)
    return DropRigResult(series={c: o[:, :, j] for j, c in enumerate(CHANNELS)},
                         peaks={c: pk[:, j] for j, c in enumerate(PEAKS)}, dt=float(dt), n_steps=n_steps)
