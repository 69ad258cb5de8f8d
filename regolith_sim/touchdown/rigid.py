"""Rigid-ground touchdown mode.

``run_rigid_case(case, out_dir=None, progress=True) -> RigidResult`` runs one case and (with
``out_dir``) writes ``timeseries.csv``, ``summary.json`` and ``config.resolved.toml``.
SIGINT/SIGTERM (:mod:`~regolith_sim.touchdown.interrupts`) stop it at the end of the
current output interval: the rows so far and a summary with ``"status": "interrupted"``
are written, then :class:`~regolith_sim.touchdown.interrupts.RunInterrupted` is raised (a
rigid-ground run has no checkpoint; it takes seconds and is run again from t = 0).
``run_rigid_batch`` runs many variants of one case at once (one kernel thread each) and
only reports tip-over (used by the stability analysis). Placement
(:mod:`~regolith_sim.touchdown.placement`) and recording
(:mod:`~regolith_sim.touchdown.recorder`) are shared with the coupled MPM mode.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from regolith_sim.config.case import CaseConfig, RigidTerrainConfig
from regolith_sim.config.errors import ConfigError
from regolith_sim.contact import make_friction_params, make_ground_params, make_normal_params
from regolith_sim.io.summary import make_summary
from regolith_sim.lander.dynamics import LanderIntegrator, LanderState
from regolith_sim.lander.model import LanderModel

from . import interrupts
from .placement import Placement, initial_placement, lander_model_for_case, placement_for_case
from .recorder import ForceRecord, Recorder, write_outputs
from .surface import surface_for_case

__all__ = ["ground_for_terrain", "RigidResult", "run_rigid_case", "run_rigid_batch"]


def ground_for_terrain(terrain: RigidTerrainConfig):
    n = terrain.normal
    f = terrain.friction
    ms, md = f.coefficients()
    normal = make_normal_params(n.law, n.stiffness, n.exponent, n.damping, n.damping_unload, n.damping_depth,
                                n.restitution)
    fric = make_friction_params(f.law, mu_s=ms, mu_d=md, sigma=f.sigma, v0=f.v0, v_stiction=f.v_stiction,
                                v_transition=f.v_transition, v_stribeck=f.v_stribeck,
                                stribeck_exponent=f.stribeck_exponent)
    return make_ground_params(normal, fric)


@dataclass
class RigidResult:
    summary: dict[str, Any]
    recorder: Recorder
    state: LanderState
    integrator: LanderIntegrator
    out_dir: Path | None = None


def _integrator_for(case: CaseConfig, model: LanderModel, placement: Placement, device=None, n: int = 1,
                    gravity=None, v_ref=None) -> LanderIntegrator:
    t = case.touchdown
    v = v_ref if v_ref is not None else math.hypot(t.vertical_speed, t.horizontal_speed) + 1.0
    return LanderIntegrator(model, n=n, ground=ground_for_terrain(case.terrain),
                            gravity=placement.gravity if gravity is None else gravity,
                            plane_heights=placement.plane_heights, substep=case.integrator.substep,
                            safety=case.integrator.safety, v_ref=v, device=device,
                            surface=_surface_params(placement, device))


def _surface_params(placement: Placement, device=None):
    """The shaped ground of a placement on ``device`` (None: the per-leg planes)."""
    return placement.surface.params(device) if placement.surface is not None else None


def run_rigid_case(case: CaseConfig, out_dir: str | Path | None = None, progress: bool = True,
                   device: str | None = None, interval_means: bool = True) -> RigidResult:
    """Run one rigid-ground case; with ``out_dir`` write its outputs. Returns a :class:`RigidResult`.
    ``interval_means=False`` writes instantaneous pad velocities and loads (see :class:`Recorder`)."""
    if not isinstance(case.terrain, RigidTerrainConfig):
        raise ConfigError("run_rigid_case needs a rigid terrain (allowed: terrain.kind = \"rigid\")",
                          field="terrain.kind", source=case.source)
    t_wall = time.perf_counter()
    model = lander_model_for_case(case)
    pl = placement_for_case(case, model)
    integ = _integrator_for(case, model, pl, device=device or case.device)
    state = integ.new_state(pl.com, pl.quat, pl.velocity, pl.angular_velocity)
    dt_out = 1.0 / case.output.timeseries_rate
    n_out = max(1, int(round(case.duration / dt_out)))
    dt_out = case.duration / n_out
    # one lander call per output row: the load record is drained at every row
    record = ForceRecord(integ, state, case.output.sample_rate, dt_out, model.n_legs, R=pl.R_ts.T)
    rec = Recorder(model, pl, interval_means=interval_means, record=record)
    rec.snapshot(state, 0.0)
    n_sub = max(1, int(math.ceil(dt_out / integ.substep - 1e-9)))
    bar = None
    if progress:
        bar = tqdm(total=n_out, desc=case.name, unit="row", leave=False)
    steps = 0
    stopped = False
    interrupts.begin_steps()  # SIGINT/SIGTERM from here on: stop at the end of the output interval
    try:
        for j in range(1, n_out + 1):
            integ.advance(state, dt_out, n_substeps=n_sub)
            steps += n_sub
            rec.snapshot(state, j * dt_out)
            if bar is not None:
                bar.update(1)
            if rec.tipped and case.integrator.stop_on_tip:
                break
            if interrupts.stop_requested() and j < n_out:
                stopped = True
                break
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t_wall
    summary = make_summary(
        case=case.name, mode="rigid",
        inputs={"vertical_speed": case.touchdown.vertical_speed, "horizontal_speed": case.touchdown.horizontal_speed,
                "slope_deg": case.terrain.slope_deg, "soil": None, "lander": model.name, "resolution": None,
                "honeycomb": case.honeycomb_active, "normal_law": case.terrain.normal.law,
                "friction_law": case.terrain.friction.law, **_terrain_inputs(case)},
        legs=rec.leg_summaries(state), max_body_acceleration_g=rec.max_acc_g, energy=rec.energy_budget(state),
        stable=rec.stable, tipped=rec.tipped,
        min_stability_margin_m=rec.min_margin if math.isfinite(rec.min_margin) else None,
        final_tilt_deg=rec.final_tilt, wall_time_s=wall, steps=steps, substep_s=integ.substep,
        simulated_s=state.time[0], status="interrupted" if stopped else "complete", **rec.summary_extra())
    res = RigidResult(summary, rec, state, integ)
    if out_dir is not None:
        res.out_dir = write_outputs(case, out_dir, rec.writer, summary, record=rec.record)
    if stopped:
        raise interrupts.RunInterrupted(interrupts.stop_signal(), time_s=float(state.time[0]), out_dir=res.out_dir)
    return res


def _terrain_inputs(case: CaseConfig) -> dict[str, Any]:
    """The shaped ground of a case for its summary's inputs (nothing on the plane)."""
    name = getattr(case.terrain, "terrain", None)
    if name is None:
        return {}
    return {"terrain": name, "position_m": [case.touchdown.position_x, case.touchdown.position_y]}


def run_rigid_batch(case: CaseConfig, variants: list[dict[str, float]], duration: float | None = None,
                    check_interval: float = 0.01, device: str | None = None) -> list[dict[str, Any]]:
    """Run variants of one rigid-ground case side by side (one kernel thread each).

    Each variant may override ``slope_deg``, ``horizontal_speed``, ``vertical_speed``,
    ``horizontal_azimuth_deg``, ``position_x``, ``position_y`` (m, over the case's shaped
    ground). Returns per variant ``tipped``, ``min_stability_margin_m``,
    ``final_tilt_deg``. Tip-over is checked every ``check_interval`` s of simulated time."""
    model = lander_model_for_case(case)
    t = case.touchdown
    offsets = getattr(case.terrain, "ground_offsets", None)
    surface, _, _ = surface_for_case(case)
    pls = [initial_placement(model, v.get("slope_deg", case.terrain.slope_deg), case.gravity,
                             v.get("vertical_speed", t.vertical_speed), v.get("horizontal_speed", t.horizontal_speed),
                             v.get("horizontal_azimuth_deg", t.horizontal_azimuth_deg), t.attitude_deg, t.gap, offsets,
                             t.angular_velocity_deg_s, position=(v.get("position_x", t.position_x),
                                                                 v.get("position_y", t.position_y)),
                             surface=surface, source=case.source) for v in variants]
    vmax = max(math.hypot(v.get("vertical_speed", t.vertical_speed), v.get("horizontal_speed", t.horizontal_speed))
               for v in variants)
    integ = LanderIntegrator(model, n=len(pls), ground=ground_for_terrain(case.terrain),
                             gravity=np.array([p.gravity for p in pls]),
                             plane_heights=np.array([p.plane_heights for p in pls]),
                             substep=case.integrator.substep, safety=case.integrator.safety, v_ref=vmax + 1.0,
                             device=device, surface=_surface_params(pls[0], device))
    state = integ.new_state(np.array([p.com for p in pls]), np.array([p.quat for p in pls]),
                            np.array([p.velocity for p in pls]), np.array([p.angular_velocity for p in pls]))
    recs = [Recorder(model, p, index=i) for i, p in enumerate(pls)]
    total = case.duration if duration is None else duration
    n = max(1, int(round(total / check_interval)))
    dt = total / n
    n_sub = max(1, int(math.ceil(dt / integ.substep - 1e-9)))
    for r in recs:
        r.snapshot(state, 0.0, write_row=False)
    for j in range(1, n + 1):
        integ.advance(state, dt, n_substeps=n_sub)
        for r in recs:
            r.snapshot(state, j * dt, write_row=False)
    return [{"tipped": r.tipped, "min_stability_margin_m": r.min_margin, "final_tilt_deg": r.final_tilt}
            for r in recs]
