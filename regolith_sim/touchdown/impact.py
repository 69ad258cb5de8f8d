"""Run a rigid-impactor file (``kind = "impact"``): a rigid body dropped (or pushed) onto a
flat soil block (file layout in :mod:`regolith_sim.config.impact`).

Set-up (:func:`build_impact`):

* the soil block of the whole problem, or its quarter / half with roller symmetry planes
  through the impactor's axis (the axis on the block's corner / the middle of its
  y_min face), lengths rounded up to whole cells of the modelled part; geostatic stress
  under the case's gravity (along -z), then (``initial_stress = "settle"``) the damped
  settling stage of :func:`regolith_sim.touchdown.soil_block.settle_block`; absorbing
  faces get their static reaction;
* the impactor, a rigid body of exact shape (:mod:`regolith_sim.coupling.particle_contact`:
  sphere, cylinder, flat disc, cone apex down, the spherical-segment footpad), axis along
  -gravity, in penalty contact with the particles; the body is an :class:`ImpactBody`, a
  point mass of the modelled share of the mass (1/4 on a quarter) whose soil force is
  projected on the directions the symmetry leaves free (the axis alone on a quarter), so
  that it translates along the axis as the whole body does; a pushed body moves at its
  prescribed speed;
* released with its lowest point ``gap`` above the surface, with the speed that makes it
  reach the surface at the impact speed (free fall over the gap).

Stepping: the CFL step of the soil, re-evaluated every 10 steps, and at most ``cfl h /
|V|`` for the body; the body's state and the soil's force are recorded every step on the
device and read back every :data:`FLUSH_STEPS` steps.

Outputs (``out_dir``): ``timeseries.csv`` (:data:`COLUMNS`; whole-problem forces; the
force of a row is the mean over its interval, so the rows carry the impulse exactly),
``summary.json`` (:func:`impact_metrics` plus inputs and numerics), ``config.resolved.toml``
and the plots ``impact_history.png`` (penetration, velocity, force against time) and
``impact_force_penetration.png``.

Definitions: *penetration* is the depth of the impactor's lowest point below the initial
soil surface along gravity (negative above it); *velocity* is its velocity along gravity
(downwards positive); *soil force* the soil's force on it against gravity (upwards
positive); *contact time* the time the lowest point reaches the surface; the *stopping
time* runs from contact to the first time the speed falls below ``rest_speed_ratio`` of
the impact speed.
"""

from __future__ import annotations

import io
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import warp as wp

from regolith_sim.config.errors import ConfigError
from regolith_sim.config.impact import ImpactCaseConfig, load_impact
from regolith_sim.config.matrix import dumps_toml
from regolith_sim.config.terrain import Terrain
from regolith_sim.coupling.free_pad import FreePad
from regolith_sim.coupling.particle_contact import (PadShape, ParticlePadContact, cone, cylinder, flat_disc, sphere,
                                                    sphere_segment)
from regolith_sim.io.atomic import atomic_open, atomic_write_text
from regolith_sim.io.figures import new_figure, save_png
from regolith_sim.io.filters import filtered_peak
from regolith_sim.io.summary import write_summary
from regolith_sim.mpm import MPMSolver, SolverConfig

from .errors import SimulationError
from .preflight import check_output_dir
from .soil_block import build_soil_block, settle_block, symmetry_axis

__all__ = ["COLUMNS", "FLUSH_STEPS", "SYMMETRY_FACTOR", "ImpactBody", "ImpactSetup", "ImpactRecord",
           "impactor_shape", "build_impact", "step_impact", "impact_metrics", "run_impact"]

log = logging.getLogger(__name__)

COLUMNS = ("time_s", "penetration_m", "velocity_mps", "soil_force_N", "soil_force_x_N", "soil_force_y_N",
           "lowest_point_z_m", "contact_particles", "omega_dt")
"""``timeseries.csv`` columns (whole-problem forces, N; ``contact_particles`` of the modelled part)."""
FLUSH_STEPS = 256
"""steps recorded on the device between two host reads."""
SYMMETRY_FACTOR = {"quarter": 4, "half": 2, "none": 1}
_FREE_DIRS = {"quarter": (0.0, 0.0, 1.0), "half": (1.0, 0.0, 1.0), "none": (1.0, 1.0, 1.0)}


wp.set_module_options({"enable_backward": False})  # never differentiated: no adjoint code


# ---------------------------------------------------------------------------------------
# the body
# ---------------------------------------------------------------------------------------
@wp.kernel
def _mask_kernel(f: wp.array(dtype=wp.vec3), free: wp.vec3, out: wp.array(dtype=wp.vec3)):
    q = wp.tid()
    out[q] = wp.cw_mul(f[q], free)


@wp.kernel
def _record_kernel(k: int, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), f: wp.array(dtype=wp.vec3),
                   count: wp.array(dtype=wp.int32), omega_dt: wp.array(dtype=float), rx: wp.array(dtype=wp.vec3),
                   rv: wp.array(dtype=wp.vec3), rf: wp.array(dtype=wp.vec3), rc: wp.array(dtype=wp.int32),
                   rw: wp.array(dtype=float)):
    rx[k] = x[0]
    rv[k] = v[0]
    rf[k] = f[0]
    rc[k] = count[0]
    rw[k] = omega_dt[0]


class ImpactBody(FreePad):
    """The impactor: one rigid point mass under gravity (a :class:`FreePad`) whose soil
    force is multiplied component-wise by ``free`` (1 along the directions the symmetry
    of the modelled part leaves free, 0 across the symmetry planes: on a quarter the
    lateral forces are those the planes cancel). ``kinematic``: moved at its velocity."""

    def __init__(self, position, mass, gravity, velocity, free=(1.0, 1.0, 1.0), kinematic=False, device=None):
        super().__init__([position], mass, gravity=gravity, velocities=[velocity], kinematic=kinematic, device=device)
        self.free = wp.vec3(*[float(c) for c in free])
        self._masked = wp.zeros(1, dtype=wp.vec3, device=self.device)

    def advance(self, dt: float, pad_forces: wp.array, added_mass: wp.array | None = None,
                v_ref: wp.array | None = None) -> None:
        wp.launch(_mask_kernel, dim=1, device=self.device, inputs=[pad_forces, self.free, self._masked])
        super().advance(dt, self._masked, added_mass, v_ref)


def impactor_shape(cfg: ImpactCaseConfig) -> PadShape:
    """The contact shape of the case's impactor (lowest point at the body-frame origin;
    pivot at the centre of mass, the footpad's on its top face)."""
    imp, d = cfg.impactor, cfg.dimensions()
    if imp.shape == "sphere":
        return sphere(0.5 * d["diameter"])
    if imp.shape == "cylinder":
        return cylinder(d["diameter"], d["length"])
    if imp.shape == "cone":
        return cone(d["diameter"], d["height"])
    if imp.shape == "disc":
        return flat_disc(d["diameter"], d["thickness"])
    return sphere_segment(d["sphere_radius"], d["diameter"], d["thickness"])


# ---------------------------------------------------------------------------------------
# set-up
# ---------------------------------------------------------------------------------------
@dataclass
class ImpactSetup:
    """The built objects of an impact run (SI; MPM frame = true frame, z up, surface z = 0)."""

    cfg: ImpactCaseConfig
    model: Any
    state: Any
    solver: MPMSolver
    body: ImpactBody
    contact: ParticlePadContact
    shape: PadShape
    info: dict[str, Any]
    cell_size: float
    """m."""
    factor: int
    """whole problem / modelled part (4 quarter, 2 half, 1 none)."""
    axis_xy: tuple[float, float]
    """m, the impactor's axis."""
    surface_z: float
    """m, initial soil surface."""
    gap: float
    """m, lowest point above the surface at release."""
    release_speed: float
    """m/s downwards at release."""
    impact_speed: float
    """m/s downwards at the surface."""
    mass: float
    """kg, whole impactor."""
    block: dict[str, Any] = field(default_factory=dict)
    """block of the whole problem as built: ``size_m``, ``depth_m``, ``modelled_size_m``, ``void_m``."""
    wall_setup_s: float = 0.0


def _cells(length: float, h: float) -> int:
    return max(1, int(math.ceil(length / h - 1e-9)))


def build_impact(cfg: ImpactCaseConfig, resolution: str | None = None, cell_size: float | None = None,
                 device: str | None = None, settle: bool | None = None) -> ImpactSetup:
    """Build the soil block, the body and the contact of an impact case.

    ``resolution`` (a name of the case's resolutions) or ``cell_size`` (m) replace the
    file's cell size; ``settle`` (default: the file's ``initial_stress == "settle"``)."""
    t0 = time.perf_counter()
    dev = str(device or cfg.device or "cpu")
    h = float(cell_size) if cell_size is not None else cfg.cell_size_for(resolution)
    D = cfg.diameter
    if not (0.0 < h <= 0.5 * D):
        raise ConfigError(f"cell size {h:g} m (allowed: 0 < h <= half the impactor diameter = {0.5 * D:g} m)",
                          field="block.cell_size", source=cfg.source)
    b = cfg.block
    sym = b.symmetry
    fac = SYMMETRY_FACTOR[sym]
    lx, ly, dep = cfg.block_size()
    mx = lx / 2.0 if sym == "quarter" else lx
    my = ly / 2.0 if sym in ("quarter", "half") else ly
    nx, ny, nz = _cells(mx, h), _cells(my, h), _cells(dep, h)
    shape = impactor_shape(cfg)
    imp = cfg.impactor
    g = float(cfg.gravity)
    v0 = cfg.impact_speed
    pushed = imp.motion == "pushed"
    gap = float(imp.gap) if imp.gap is not None else (0.0 if pushed else 0.5 * h)
    if pushed:
        v_rel = v0
    else:
        # free fall over the gap: reach the surface at v0 (a smaller gap if v0 is too low to fall it)
        gap = min(gap, v0 * v0 / (2.0 * g))
        v_rel = math.sqrt(max(v0 * v0 - 2.0 * g * gap, 0.0))
    void = _cells(gap + shape.height + 2.0 * h, h)
    void = max(void, 4)
    bnd: dict[str, str] = {"sides": b.sides, "bottom": b.bottom}
    if sym in ("quarter", "half"):
        bnd["y_min"] = "roller"
    if sym == "quarter":
        bnd["x_min"] = "roller"
    terrain = Terrain.parse(dict(kind="terrain", name=f"impact_{sym}", size=[nx * h, ny * h], depth=nz * h,
                                 void_height=void * h, cell_size=h, ppc=int(b.ppc), boundaries=bnd, gravity=g),
                            source=cfg.source, prefix="block")
    model, state, info = build_soil_block(terrain, cfg.soil_config, dev, check_memory=True)
    b1, b2 = cfg.integrator.bulk_viscosity
    solver = MPMSolver(model, SolverConfig(cfl=float(cfg.integrator.cfl), bulk_viscosity_linear=float(b1),
                                           bulk_viscosity_quadratic=float(b2)))
    do_settle = (b.initial_stress == "settle") if settle is None else bool(settle)
    info["settle_result"] = None
    if do_settle:
        state, info["settle_result"] = settle_block(solver, state, info)
    if model.has_absorbing:
        solver.capture_boundary_reactions(state)
    axis_xy = symmetry_axis(info, sym)
    zs = float(info["surface_z"])
    mass = cfg.mass
    body = ImpactBody([axis_xy[0], axis_xy[1], zs + gap + shape.reach], mass / fac, gravity=model.gravity_np,
                      velocity=[0.0, 0.0, -v_rel], free=_FREE_DIRS[sym], kinematic=pushed, device=model.device)
    c = cfg.contact
    col = ParticlePadContact(body, [shape], [[0.0, 0.0, 1.0]], model, friction=c.friction,
                             stiffness_scale=c.stiffness_scale, damping_ratio=c.damping_ratio,
                             omega_dt_max=c.omega_dt_max, particle_spacing=h / int(b.ppc))
    solver.contacts.append(col)
    blk = {"size_m": [nx * h * (2 if sym == "quarter" else 1), ny * h * (1 if sym == "none" else 2)],
           "depth_m": nz * h, "modelled_size_m": [nx * h, ny * h], "void_m": void * h}
    return ImpactSetup(cfg=cfg, model=model, state=state, solver=solver, body=body, contact=col, shape=shape,
                       info=info, cell_size=h, factor=fac, axis_xy=axis_xy, surface_z=zs, gap=gap,
                       release_speed=v_rel, impact_speed=v0, mass=mass, block=blk,
                       wall_setup_s=time.perf_counter() - t0)


# ---------------------------------------------------------------------------------------
# stepping
# ---------------------------------------------------------------------------------------
@dataclass
class ImpactRecord:
    """Per-step record of a run (host arrays, SI, whole-problem forces). ``t``: step end
    times (s); ``dt`` (s); ``penetration`` (m) and ``velocity`` (m/s, along gravity) at
    the step ends; ``force`` (N, (n, 3)) the soil's force on the body held over each
    step; ``count`` particles in contact (modelled part); ``omega_dt``."""

    t: np.ndarray
    dt: np.ndarray
    penetration: np.ndarray
    velocity: np.ndarray
    force: np.ndarray
    count: np.ndarray
    omega_dt: np.ndarray
    t0_penetration: float
    """penetration at t = 0 (m)."""
    steps: int
    stopped_early: bool
    wall_s: float


def step_impact(setup: ImpactSetup, duration: float | None = None, progress: bool = False) -> ImpactRecord:
    """Step the impact of ``setup`` until ``duration`` (s, default the case's), the end of
    a push, or (free drop with ``stop.at_rest``) once the body has stopped and the
    run-on time has passed. Raises :class:`SimulationError` for a non-finite state."""
    cfg, solver, state, body, col = setup.cfg, setup.solver, setup.state, setup.body, setup.contact
    dev = setup.model.device
    T = float(cfg.duration if duration is None else duration)
    pushed = cfg.impactor.motion == "pushed"
    if pushed:
        T = min(T, (setup.gap + float(cfg.impactor.push_depth)) / setup.impact_speed)
    h = setup.cell_size
    cfl = float(cfg.integrator.cfl)
    reach, zs, fac = setup.shape.reach, setup.surface_z, setup.factor
    v0 = setup.impact_speed
    st = cfg.stop
    watch = (not pushed) and st.at_rest and v0 > 0.0
    n = FLUSH_STEPS
    rx = wp.zeros(n, dtype=wp.vec3, device=dev)
    rv = wp.zeros(n, dtype=wp.vec3, device=dev)
    rf = wp.zeros(n, dtype=wp.vec3, device=dev)
    rc = wp.zeros(n, dtype=wp.int32, device=dev)
    rw = wp.zeros(n, dtype=float, device=dev)
    ts: list[float] = []
    dts: list[float] = []
    xs, vs, fs, cs, ws = [], [], [], [], []
    pen0 = zs - (float(body.positions_np()[0][2]) - reach)
    t, i, k, dt = 0.0, 0, 0, 0.0
    t_contact = t_stop = None
    end = T
    t_wall = time.perf_counter()

    def flush() -> None:
        nonlocal k
        if k == 0:
            return
        xs.append(rx.numpy()[:k].astype(np.float64))
        vs.append(rv.numpy()[:k].astype(np.float64))
        fs.append(rf.numpy()[:k].astype(np.float64))
        cs.append(rc.numpy()[:k].astype(np.int64))
        ws.append(rw.numpy()[:k].astype(np.float64))
        k = 0

    while t < end * (1.0 - 1e-12):
        if i % 50 == 0:
            solver.sort_particles(state)
        if i % 10 == 0:
            vb = float(np.linalg.norm(body.velocities_np()[0]))
            dt = solver.stable_dt(state)
            if vb > 0.0:
                dt = min(dt, cfl * h / vb)
            if not (dt > 0.0 and math.isfinite(dt)):
                raise SimulationError("no stable time step", step=i + 1, time=t, quantity="CFL time step",
                                      advice="lower [integrator] cfl or the impact speed, or use a larger cell size")
        d = min(dt, end - t)
        solver.step(state, state, d)
        wp.launch(_record_kernel, dim=1, device=dev,
                  inputs=[k, body.x, body.v, col.force, col.contact_count, col.omega_dt, rx, rv, rf, rc, rw])
        t += d
        i += 1
        k += 1
        ts.append(t)
        dts.append(d)
        if k == n:
            flush()
            if watch:
                z = np.concatenate([a[:, 2] for a in xs[-1:]])
                vz = vs[-1][:, 2]
                tt = np.asarray(ts[-len(z):])
                pen = zs - (z - reach)
                if t_contact is None and np.any(pen >= 0.0):
                    t_contact = float(tt[np.argmax(pen >= 0.0)])
                if t_contact is not None and t_stop is None:
                    after = tt >= t_contact
                    slow = after & (np.abs(vz) < st.rest_speed_ratio * v0) & (pen > 0.0)
                    if np.any(slow):
                        t_stop = float(tt[np.argmax(slow)])
                        end = min(T, t_stop + max(st.after_rest_ratio * (t_stop - t_contact), 2e-3))
            if progress:
                print(f"impact {cfg.name}: step {i} t = {t:.5f} s pen = {1e3 * (zs - (xs[-1][-1, 2] - reach)):.3f} mm "
                      f"v = {-vs[-1][-1, 2]:.4f} m/s", flush=True)
        if i % 200 == 0:
            ok, idx, qty = solver.check_finite(state)
            if not ok:
                raise SimulationError(f"non-finite soil {qty} at particle {idx}", step=i, time=t, quantity=qty,
                                      advice="lower [integrator] cfl or [contact] stiffness_scale, or refine the cells")
    flush()
    x = np.concatenate(xs) if xs else np.zeros((0, 3))
    v = np.concatenate(vs) if vs else np.zeros((0, 3))
    f = (np.concatenate(fs) if fs else np.zeros((0, 3))) * fac
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(f))):
        bad = int(np.argmin(np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(f), axis=1)))
        raise SimulationError("non-finite impactor state", step=bad + 1, time=ts[bad], quantity="impactor position/force",
                              advice="lower [integrator] cfl or [contact] stiffness_scale")
    rec = ImpactRecord(t=np.asarray(ts), dt=np.asarray(dts), penetration=zs - (x[:, 2] - reach), velocity=-v[:, 2],
                       force=f, count=np.concatenate(cs) if cs else np.zeros(0, np.int64),
                       omega_dt=np.concatenate(ws) if ws else np.zeros(0), t0_penetration=pen0, steps=i,
                       stopped_early=end < T * (1.0 - 1e-12), wall_s=time.perf_counter() - t_wall)
    return rec


# ---------------------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------------------
def _crossing(t: np.ndarray, y: np.ndarray, level: float, t0: float = 0.0, y0: float | None = None,
              tol: float = 1e-6) -> float | None:
    """First time the record ``(t, y)`` (with ``(t0, y0)`` before it) reaches ``level``
    (to ``tol``, the float32 positions' round-off) from below."""
    tt = np.r_[t0, t] if y0 is not None else t
    yy = np.r_[y0, y] if y0 is not None else y
    idx = np.nonzero(yy >= level - tol)[0]
    if idx.size == 0:
        return None
    j = int(idx[0])
    if j == 0:
        return float(tt[0])
    a, b = yy[j - 1], yy[j]
    if b <= level:
        return float(tt[j])
    return float(tt[j - 1] + (level - a) / (b - a) * (tt[j] - tt[j - 1]))


def impact_metrics(rec: ImpactRecord, impact_speed: float, mass: float, gravity: float,
                   rest_speed_ratio: float = 0.01, diameter: float | None = None,
                   pressure_depths: tuple[float, ...] = ()) -> dict[str, Any]:
    """Impact quantities of a record (SI): contact time, largest and final penetration,
    stopping time and its ratio ``t_stop v0 / d_max``, raw and CFC 180 / CFC 1000 peak
    soil force, rebound speed; with ``diameter`` and ``pressure_depths`` (m) the mean
    pressure ``F / (π D²/4)`` when the penetration first reaches each depth (a push)."""
    t, pen, vel, fz = rec.t, rec.penetration, rec.velocity, rec.force[:, 2]
    out: dict[str, Any] = {}
    tc = _crossing(t, pen, 0.0, 0.0, rec.t0_penetration)
    out["contact_time_s"] = tc
    j = int(np.argmax(pen)) if pen.size else 0
    out["max_penetration_m"] = float(pen[j]) if pen.size else math.nan
    out["time_of_max_penetration_s"] = float(t[j]) if pen.size else math.nan
    out["final_penetration_m"] = float(pen[-1]) if pen.size else math.nan
    t_stop = None
    if tc is not None and impact_speed > 0.0:
        after = t >= tc
        slow = after & (np.abs(vel) < rest_speed_ratio * impact_speed) & (pen > 0.0)
        if np.any(slow):
            t_stop = float(t[int(np.argmax(slow))])
    out["stopped"] = t_stop is not None
    out["stopping_time_s"] = (t_stop - tc) if t_stop is not None else None
    dmax = out["max_penetration_m"]
    out["stopping_time_ratio"] = ((t_stop - tc) * impact_speed / dmax) if (t_stop is not None and dmax > 0) else None
    if fz.size >= 2:
        jf = int(np.argmax(fz))
        out["peak_force_N"] = float(fz[jf])
        out["time_of_peak_force_s"] = float(t[jf] - 0.5 * rec.dt[jf])
        # the step record is piecewise constant: sample it at step mid-times for the filters
        tm = t - 0.5 * rec.dt
        for cfc in (180, 1000):
            try:
                pk = filtered_peak(tm, fz, cfc)
                out[f"peak_force_CFC{cfc}_N"] = float(pk.value)
            except ValueError:
                out[f"peak_force_CFC{cfc}_N"] = None
        out["impulse_Ns"] = float(np.sum(fz * rec.dt))
    up = vel[t >= tc] if tc is not None else vel
    out["rebound_speed_mps"] = float(max(0.0, -up.min())) if up.size else 0.0
    out["omega_dt_max"] = float(rec.omega_dt.max()) if rec.omega_dt.size else 0.0
    out["max_contact_particles"] = int(rec.count.max()) if rec.count.size else 0
    if diameter is not None and pressure_depths:
        area = math.pi * diameter**2 / 4.0
        tbl = []
        for dd in pressure_depths:
            tt = _crossing(t, pen, dd)
            if tt is None:
                continue
            # mean force over the last millimetre of penetration before the depth (the per-step force rings)
            tt0 = _crossing(t, pen, dd - min(1e-3, 0.1 * dd)) or tt
            sel = (t >= tt0) & (t <= tt)
            fm = float(np.sum(fz[sel] * rec.dt[sel]) / np.sum(rec.dt[sel])) if np.any(sel) else float(np.interp(tt, t, fz))
            tbl.append({"penetration_m": dd, "force_N": fm, "pressure_kPa": fm / area / 1e3})
        out["bearing"] = tbl
    out["impact_energy_J"] = 0.5 * mass * impact_speed**2
    out["weight_N"] = mass * gravity
    return out


def timeseries_rows(rec: ImpactRecord, rate: float) -> dict[str, np.ndarray]:
    """Rows at ``rate`` (Hz) from t = 0: penetration and velocity interpolated, forces the
    mean over each row's interval ``(t_k - 1/rate, t_k]`` (impulse-preserving)."""
    T = float(rec.t[-1]) if rec.t.size else 0.0
    n = int(math.floor(T * rate * (1.0 + 1e-12)))
    tr = np.arange(0, n + 1) / rate
    if tr[-1] < T:
        tr = np.r_[tr, T]
    t0 = np.r_[0.0, rec.t]
    cum = np.vstack([np.zeros(3), np.cumsum(rec.force * rec.dt[:, None], axis=0)])
    ci = np.stack([np.interp(tr, t0, cum[:, a]) for a in range(3)], axis=1)
    fm = np.zeros((tr.size, 3))
    dtr = np.diff(tr)
    fm[1:] = np.diff(ci, axis=0) / dtr[:, None]
    pen = np.interp(tr, t0, np.r_[rec.t0_penetration, rec.penetration])
    vel = np.interp(tr, t0, np.r_[rec.velocity[0] if rec.velocity.size else 0.0, rec.velocity])
    idx = np.clip(np.searchsorted(rec.t, tr), 0, max(rec.t.size - 1, 0))
    return {"time_s": tr, "penetration_m": pen, "velocity_mps": vel, "soil_force_N": fm[:, 2],
            "soil_force_x_N": fm[:, 0], "soil_force_y_N": fm[:, 1], "lowest_point_z_m": -pen,
            "contact_particles": rec.count[idx].astype(float) if rec.count.size else np.zeros(tr.size),
            "omega_dt": rec.omega_dt[idx] if rec.omega_dt.size else np.zeros(tr.size)}


def _write_timeseries(path: Path, rows: dict[str, np.ndarray]) -> None:
    with atomic_open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(COLUMNS) + "\n")
        cols = np.column_stack([rows[c] for c in COLUMNS])
        buf = io.StringIO()
        np.savetxt(buf, cols, delimiter=",", fmt="%.9g")
        fh.write(buf.getvalue())


def _plots(out: Path, rec: ImpactRecord, rows: dict[str, np.ndarray], m: dict[str, Any], title: str) -> None:
    tc = m.get("contact_time_s") or 0.0
    fig, ax = new_figure(3, 1, (7.0, 7.5))
    tr = 1e3 * (rows["time_s"] - tc)
    a = ax[0, 0]
    a.plot(tr, 1e3 * rows["penetration_m"], "k")
    a.axhline(0.0, color="0.6", lw=0.8)
    a.set_ylabel("penetration [mm]")
    a.set_title(title, fontsize="medium")
    a.grid(alpha=0.3)
    a = ax[1, 0]
    a.plot(tr, rows["velocity_mps"], "tab:blue")
    a.axhline(0.0, color="0.6", lw=0.8)
    a.set_ylabel("velocity (down) [m/s]")
    a.grid(alpha=0.3)
    a = ax[2, 0]
    a.plot(1e3 * (rec.t - 0.5 * rec.dt - tc), rec.force[:, 2], color="0.75", lw=0.6, label="per step")
    a.plot(tr, rows["soil_force_N"], "k", lw=1.0, label="row mean")
    a.axhline(m.get("weight_N", 0.0), color="tab:red", ls="--", lw=0.8, label="weight")
    a.set_ylabel("soil force [N]")
    a.set_xlabel("time from contact [ms]")
    a.legend(fontsize="x-small")
    a.grid(alpha=0.3)
    save_png(fig, out / "impact_history.png", dpi=110)
    fig, ax = new_figure(1, 1, (6.0, 4.2))
    a = ax[0, 0]
    a.plot(1e3 * rows["penetration_m"], rows["soil_force_N"], "k", lw=1.0)
    a.set_xlabel("penetration [mm]")
    a.set_ylabel("soil force [N]")
    a.set_title(title, fontsize="medium")
    a.grid(alpha=0.3)
    save_png(fig, out / "impact_force_penetration.png", dpi=110)


def run_impact(case: ImpactCaseConfig | str | Path, out_dir: str | Path | None = None, resolution: str | None = None,
               cell_size: float | None = None, device: str | None = None, duration: float | None = None,
               settle: bool | None = None, progress: bool = False, plots: bool | None = None,
               keep_record: bool = False) -> dict[str, Any]:
    """Run an impact case (a loaded :class:`ImpactCaseConfig` or a file path); with
    ``out_dir`` write its outputs there. ``resolution`` / ``cell_size`` (m) replace the
    file's cell size, ``duration`` (s) its duration. Returns the summary dict (with
    ``keep_record``, the :class:`ImpactRecord` under ``"_record"``, not written)."""
    cfg = case if isinstance(case, ImpactCaseConfig) else load_impact(case)
    t_wall = time.perf_counter()
    out = None
    if out_dir is not None:
        out = check_output_dir(out_dir, 64 * 2**20)
    s = build_impact(cfg, resolution=resolution, cell_size=cell_size, device=device, settle=settle)
    rec = step_impact(s, duration=duration, progress=progress)
    if rec.steps and (ov := s.contact.overflow()):
        log.warning("impact %s: %d particles beyond the contact list in the last step", cfg.name, ov)
    imp = cfg.impactor
    depths: tuple[float, ...] = ()
    if imp.motion == "pushed":
        dmax = float(imp.push_depth)
        depths = tuple(sorted(set([round(0.01 * k, 6) for k in range(1, int(dmax / 0.01 + 1e-9) + 1)] + [dmax])))
    m = impact_metrics(rec, s.impact_speed, s.mass, cfg.gravity, cfg.stop.rest_speed_ratio, diameter=cfg.diameter,
                       pressure_depths=depths)
    h = s.cell_size
    soil = cfg.soil_config
    summary: dict[str, Any] = {
        "case": cfg.name, "mode": "impact",
        "inputs": {"shape": imp.shape, "dimensions_m": cfg.dimensions(), "diameter_m": cfg.diameter,
                   "mass_kg": s.mass, "motion": imp.motion, "impact_speed_mps": s.impact_speed,
                   "drop_height_m": imp.drop_height, "release_speed_mps": s.release_speed, "gap_m": s.gap,
                   "gravity_mps2": cfg.gravity, "soil": soil.name, "soil_resolved": soil.resolved(),
                   "friction": cfg.contact.friction, "cell_size_m": h, "cells_per_diameter": cfg.diameter / h,
                   "resolution": resolution if cell_size is None else None, "ppc": cfg.block.ppc,
                   "symmetry": cfg.block.symmetry, "block": s.block,
                   "initial_stress": cfg.block.initial_stress if settle is None else ("settle" if settle else "geostatic")},
        **m,
        "simulated_s": float(rec.t[-1]) if rec.t.size else 0.0, "stopped_early": rec.stopped_early,
        "steps": rec.steps, "dt_min_s": float(rec.dt.min()) if rec.dt.size else None,
        "dt_max_s": float(rec.dt.max()) if rec.dt.size else None, "particles": int(s.state.n),
        "contact_overflow": int(s.contact.overflow()) if rec.steps else 0,
        "wall_time_s": time.perf_counter() - t_wall,
        "wall_time_parts_s": {"setup": s.wall_setup_s, "stepping": rec.wall_s},
    }
    if out is not None:
        rows = timeseries_rows(rec, cfg.output.timeseries_rate)
        _write_timeseries(out / "timeseries.csv", rows)
        atomic_write_text(out / "config.resolved.toml", dumps_toml(cfg.resolved(), header="resolved configuration"))
        if cfg.output.plots if plots is None else plots:
            _plots(out, rec, rows, m, f"{cfg.name}: {imp.shape}, h = {1e3 * h:.3g} mm (D/h = {cfg.diameter / h:.3g})")
        write_summary(out / "summary.json", summary)
    if keep_record:
        summary["_record"] = rec
    return summary
