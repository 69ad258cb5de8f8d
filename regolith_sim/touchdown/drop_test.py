"""Run a drop-test file (``kind = "drop_test"``): ``run_drop_test(case, out_dir)``.

Writes into ``out_dir``: ``timeseries.csv`` (the channels of
:data:`regolith_sim.lander.drop_rig.CHANNELS`, units in the names), ``summary.json``
(peaks, energy split, strut efficiency, energy closure and the comparison with the file's
``[reference]`` values), ``config.resolved.toml`` and two plots, ``drop_test_history.png``
(ground force and displacements against time) and ``drop_test_force_stroke.png`` (strut
force against stroke with its gas, oil and friction parts).

Definitions used in the summary (the compression stroke runs from first tyre contact to
the maximum stroke):

* strut efficiency ``eta = int F ds / (s_max F_max)`` over the compression stroke, ``F``
  the strut's axial force, ``F_max`` its largest value up to ``s_max``;
* energy split of the compression stroke: gas (stored), oil (orifice) and friction (seal +
  bearings) work; ``friction_share`` = friction work / ``int F ds``, and
  ``friction_share_of_impact`` = friction work / impact energy, the impact energy being
  the kinetic energy at release plus the largest gravity energy released;
* energy closure: the largest |energy error| over the run over the impact energy.
"""

from __future__ import annotations

import io
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from regolith_sim.config.drop_test import DropTestConfig, load_drop_test
from regolith_sim.config.errors import ConfigError
from regolith_sim.config.resolved import resolved_drop_test_text
from regolith_sim.io.atomic import atomic_open, atomic_write_bytes, atomic_write_text
from regolith_sim.io.figures import new_figure
from regolith_sim.io.summary import write_summary
from regolith_sim.lander.drop_rig import CHANNELS, DropRig, TyreLaw, run_drop_rigs
from regolith_sim.lander.strut_oleo import gas_spring_np, make_oleo_params
from .errors import SimulationError

#: reference key -> (model metric key, label)
REFERENCE_KEYS = {
    "ground_fz_N": ("max_ground_fz_N", "peak ground vertical force"),
    "stroke_m": ("max_stroke_m", "maximum stroke"),
    "sprung_disp_m": ("max_sprung_disp_m", "maximum sprung-mass displacement"),
    "unsprung_disp_m": ("max_unsprung_disp_m", "maximum unsprung-mass displacement"),
    "friction_share": ("friction_share", "friction share of the strut work"),
    "efficiency": ("efficiency", "strut efficiency"),
}


def drop_rig_for(cfg: DropTestConfig) -> DropRig:
    """The :class:`DropRig` of a drop-test file (``ConfigError`` for inconsistent values)."""
    try:
        strut = make_oleo_params(1.0, **cfg.strut.strut_kwargs())
    except ValueError as exc:
        raise ConfigError(str(exc), field="strut", source=cfg.source) from None
    t = cfg.tyre
    if t.law == "polynomial":
        k1, k2, k3 = t.polynomial()
        tyre = TyreLaw("polynomial", k1=k1, k2=k2, k3=k3, damping=t.damping)
    else:
        tyre = TyreLaw("table", deflection=tuple(t.deflection), force=tuple(t.force), damping=t.damping)
    d = cfg.drop
    return DropRig(strut=strut, tyre=tyre, sprung_mass=d.sprung_mass, unsprung_mass=d.unsprung_mass,
                   velocity=d.velocity, gravity=cfg.gravity, lift=d.lift, gap=d.gap,
                   strut_angle_deg=d.strut_angle_deg, tyre_radius=t.radius, wheel_inertia=t.wheel_inertia,
                   ground_friction=cfg.ground.friction, slip_reg=cfg.ground.slip_speed,
                   forward_speed=cfg.ground.forward_speed)


def drop_metrics(series: dict[str, np.ndarray], peaks: dict[str, float]) -> dict[str, float]:
    """Peaks, energy split, efficiency and closure of one rig (plain floats, SI)."""
    ws = peaks["strut_work_at_max_stroke_J"]
    smax = peaks["max_stroke_m"]
    fmax = peaks["max_strut_force_N"]
    ke0 = float(series["energy_kinetic_J"][0])
    released = float(max(0.0, -np.nanmin(series["energy_potential_J"])))
    impact = max(ke0 + released, 1e-12)
    fric = peaks["friction_work_at_max_stroke_J"]
    return {
        "max_ground_fz_N": peaks["max_ground_fz_N"],
        "time_of_max_ground_fz_s": peaks["time_of_max_ground_fz_s"],
        "max_abs_ground_fx_N": peaks["max_abs_ground_fx_N"],
        "max_stroke_m": smax,
        "time_of_max_stroke_s": peaks["time_of_max_stroke_s"],
        "max_sprung_disp_m": peaks["max_sprung_disp_m"],
        "max_unsprung_disp_m": peaks["max_unsprung_disp_m"],
        "max_strut_force_N": fmax,
        "strut_work_J": ws,
        "gas_work_J": peaks["gas_work_at_max_stroke_J"],
        "oil_work_J": peaks["oil_work_at_max_stroke_J"],
        "seal_friction_work_J": peaks["seal_work_at_max_stroke_J"],
        "bearing_friction_work_J": peaks["bearing_work_at_max_stroke_J"],
        "friction_work_J": fric,
        "friction_share": fric / ws if ws > 0.0 else math.nan,
        "friction_share_of_impact": fric / impact,
        "efficiency": ws / (smax * fmax) if smax > 0.0 and fmax > 0.0 else math.nan,
        "impact_energy_J": impact,
        "max_abs_energy_error_J": peaks["max_abs_energy_error_J"],
        "closure_error_rel": peaks["max_abs_energy_error_J"] / impact,
    }


def _csv_text(series: dict[str, np.ndarray]) -> str:
    buf = io.StringIO()
    buf.write(",".join(CHANNELS) + "\n")
    cols = np.column_stack([series[c] for c in CHANNELS])
    for row in cols:
        buf.write(",".join(f"{v:.9g}" for v in row) + "\n")
    return buf.getvalue()


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def plot_history(series: dict[str, np.ndarray], title: str, reference: dict[str, float] | None = None,
                 t_contact: float = 0.0) -> bytes:
    """Ground forces, strut force parts and displacements against time from first contact
    ``t_contact`` (s) (PNG bytes)."""
    fig, ax = new_figure(2, 1, (7.0, 6.0))
    t = 1e3 * (series["time_s"] - t_contact)
    a = ax[0, 0]
    a.plot(t, 1e-3 * series["ground_fz_N"], "k", lw=1.6, label="ground vertical force")
    a.plot(t, 1e-3 * series["ground_fx_N"], "k:", lw=1.0, label="ground longitudinal force")
    a.plot(t, 1e-3 * series["gas_force_N"], "tab:blue", lw=1.0, label="gas (and stops)")
    a.plot(t, 1e-3 * series["oil_force_N"], "tab:orange", lw=1.0, label="orifice")
    a.plot(t, 1e-3 * (series["seal_friction_N"] + series["bearing_friction_N"]), "tab:red", lw=1.0,
           label="seal + bearing friction")
    if reference and reference.get("ground_fz_N"):
        a.axhline(1e-3 * reference["ground_fz_N"], color="k", ls="--", lw=0.8, label="measured peak")
    a.set_ylabel("force [kN]")
    a.set_title(title, fontsize="medium")
    a.legend(fontsize="x-small", ncol=2)
    a.grid(alpha=0.3)
    b = ax[1, 0]
    b.plot(t, 1e3 * series["stroke_m"], "tab:green", label="stroke")
    b.plot(t, 1e3 * series["sprung_disp_m"], "tab:purple", label="sprung mass")
    b.plot(t, 1e3 * series["unsprung_disp_m"], "tab:brown", label="unsprung mass")
    if reference:
        for key, c in (("stroke_m", "tab:green"), ("sprung_disp_m", "tab:purple"), ("unsprung_disp_m", "tab:brown")):
            if reference.get(key):
                b.axhline(1e3 * reference[key], color=c, ls="--", lw=0.8)
    b.set_xlabel("time from first tyre contact [ms]")
    b.set_ylabel("displacement (down) [mm]")
    b.legend(fontsize="x-small")
    b.grid(alpha=0.3)
    return _png(fig)


def plot_force_stroke(series: dict[str, np.ndarray], strut, title: str) -> bytes:
    """Strut force against stroke with the gas-spring curve (PNG bytes)."""
    fig, ax = new_figure(1, 1, (6.0, 4.2))
    a = ax[0, 0]
    s = series["stroke_m"]
    a.plot(1e3 * s, 1e-3 * series["strut_force_N"], "k", lw=1.4, label="strut force")
    a.plot(1e3 * s, 1e-3 * series["ground_fz_N"], color="0.6", lw=1.0, label="ground vertical force")
    grid = np.linspace(0.0, max(float(np.nanmax(s)), 1e-6), 100)
    a.plot(1e3 * grid, 1e-3 * gas_spring_np(strut.oleo, grid)[0], "tab:blue", ls="--", lw=1.0,
           label="gas spring (polytropic)")
    a.set_xlabel("stroke [mm]")
    a.set_ylabel("force [kN]")
    a.set_title(title, fontsize="medium")
    a.legend(fontsize="small")
    a.grid(alpha=0.3)
    return _png(fig)


def _comparison(metrics: dict[str, float], cfg: DropTestConfig) -> dict[str, Any] | None:
    ref = cfg.reference
    if ref is None:
        return None
    out: dict[str, Any] = {"source": ref.source}
    for key, (mkey, label) in REFERENCE_KEYS.items():
        v = getattr(ref, key)
        if v is None:
            continue
        m = metrics[mkey]
        out[key] = {"label": label, "reference": v, "model": m, "error_rel": m / v - 1.0}
    return out


def run_drop_test(case: DropTestConfig | str | Path, out_dir: str | Path | None = None, device: str | None = None,
                  plots: bool = True) -> dict[str, Any]:
    """Run a drop test (a loaded :class:`DropTestConfig` or a file path); with ``out_dir``
    write its outputs there. Returns the summary dict (``summary["series"]`` is not in it;
    the channels are in ``timeseries.csv``)."""
    cfg = case if isinstance(case, DropTestConfig) else load_drop_test(case)
    t_wall = time.perf_counter()
    rig = drop_rig_for(cfg)
    res = run_drop_rigs([rig], cfg.duration, dt=cfg.integrator.dt, output_interval=1.0 / cfg.output.timeseries_rate,
                        device=device or cfg.device)
    series, peaks = res.rig(0)
    if not all(np.all(np.isfinite(series[c])) for c in ("stroke_m", "ground_fz_N", "energy_error_J")):
        bad = int(np.argmin(np.isfinite(series["stroke_m"]) & np.isfinite(series["ground_fz_N"])))
        raise SimulationError("drop-test state is not finite", time=float(series["time_s"][bad]) if bad else None,
                              quantity="stroke / ground force",
                              advice="reduce [integrator] dt or raise [strut] v_reg (friction regularisation)")
    metrics = drop_metrics(series, peaks)
    summary: dict[str, Any] = {
        "case": cfg.name, "mode": "drop_test",
        "inputs": {"sprung_mass_kg": cfg.drop.sprung_mass, "unsprung_mass_kg": cfg.drop.unsprung_mass,
                   "velocity_mps": cfg.drop.velocity, "strut_angle_deg": cfg.drop.strut_angle_deg,
                   "piston_area_m2": cfg.strut.area(), "orifice_area_m2": cfg.strut.orifice(),
                   "forward_speed_mps": cfg.ground.forward_speed},
        **metrics,
        "comparison": _comparison(metrics, cfg),
        "dt_s": cfg.integrator.dt, "steps": res.n_steps, "wall_time_s": time.perf_counter() - t_wall,
    }
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        with atomic_open(out / "timeseries.csv", "w", encoding="utf-8", newline="") as fh:
            fh.write(_csv_text(series))
        atomic_write_text(out / "config.resolved.toml", resolved_drop_test_text(cfg))  # repeats the run
        if plots:
            ref = cfg.reference.model_dump() if cfg.reference else None
            atomic_write_bytes(out / "drop_test_history.png", plot_history(series, cfg.name, ref,
                                                                                 peaks["contact_time_s"]))
            atomic_write_bytes(out / "drop_test_force_stroke.png", plot_force_stroke(series, rig.strut, cfg.name))
        write_summary(out / "summary.json", summary)
    return summary
