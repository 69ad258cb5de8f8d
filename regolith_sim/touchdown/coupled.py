"""Coupled touchdown: the lander on MPM regolith (the product's main mode).

``run_coupled_case(case, out_dir, device=None, resolution=None, progress=True)``

1. Soil: the case's terrain, soil, resolution and cell size, resolved once
   (:func:`regolith_sim.touchdown.setup.resolve_mpm`), in the slope frame (gravity
   rotated); the box, or one patch per footpad with the terrain's ``[patches]``
   (:mod:`regolith_sim.touchdown.soil_domain`); geostatic initial stress and the
   terrain's settling stage (or the settled block of an earlier case or process,
   :class:`~regolith_sim.touchdown.setup.SettledBlocks`); absorbing faces then get their
   static reaction.
2. Lander: the case's lander, placed as in the rigid-ground mode (lowest pad ``gap`` above
   the surface, touchdown velocity along true gravity plus the horizontal component
   downhill, Leg 1 uphill), without rigid ground, integrated on the soil's device; its
   footpads meet the soil particles (:mod:`regolith_sim.coupling.particle_contact`; with
   ``terrain.contact = "grid"`` they are the node-band colliders of
   :mod:`regolith_sim.coupling.footpad_grid`), and the lander is advanced once per MPM
   step, sub-stepped, with the pad forces of that step.
3. Loop: adaptive CFL step (soil wave speed + particle and pad speeds, rounded down to the
   time-step ladder of :mod:`regolith_sim.touchdown.step_graph`; on CUDA each step is a
   replayed graph), time series rows at ``output.timeseries_rate`` (gathered on the device,
   :mod:`regolith_sim.touchdown.lander_rows`), VTK frames at ``output.frame_rate``, a
   finite check of the soil and lander state every few steps, a guard against a collapsing
   time step and, with patches, one against a pad sliding out of its patch (each stops the
   run with step, quantity and place), checkpoints every ``checkpoint_interval`` s of
   simulated time or, by default, every couple of minutes of wall time, written in the
   background (``resume`` continues from the last one).
4. Outputs (all written atomically): ``timeseries.csv``, ``summary.json``,
   ``config.resolved.toml``, ``vtk/soil.pvd`` + ``vtk/lander.pvd``, case plots.

Host reads happen only at the CFL updates (every 10 steps: the blocks' largest signal
speeds and the pad velocities), the checks (every 20 steps), row flushes, frames and
checkpoints. All results are reported in the true frame.
"""

from __future__ import annotations

import math
import time
from contextlib import nullcontext
from pathlib import Path
from typing import Any, Callable

import numpy as np
import warp as wp
from tqdm import tqdm

from regolith_sim.config.errors import ConfigError
from regolith_sim.config.matrix import dumps_toml
from regolith_sim.io.plots import plot_run
from regolith_sim.io.summary import make_summary
from regolith_sim.io.vtk import FrameSeries
from regolith_sim.lander.dynamics import MAX_LEGS, LanderIntegrator
from regolith_sim.lander.footpad_mesh import footpad_mesh

from . import checkpoint as ckpt
from . import interrupts
from .coupled_lander import CoupledLander
from .guards import DtGuard, check_lander
from .lander_rows import LanderRows
from .output_frames import lander_frame
from .placement import lander_model_for_case, placement_for_case
from .recorder import ForceRecord, Recorder, write_outputs
from .setup import SETTLED_BLOCKS, MPMSetup, SettledBlocks, resolve_mpm
from .soil_domain import build_soil_domain
from .step_graph import DEFAULT_LADDER, CoupledStepper, ladder_dt
from .surface import coupled_terrain

__all__ = ["run_coupled_case", "build_coupled", "SORT_EVERY", "CFL_EVERY", "CHECK_EVERY", "SOLVER_PHASES"]

#: steps between re-sorting the soil particles by grid block (cheap; keeps p2g fast)
SORT_EVERY = 50
#: output rows kept on the lander's device before they are turned into rows on the host
ROW_BATCH = 128
#: steps between updates of the CFL time step (a host read)
CFL_EVERY = 10
#: steps between the finite checks of the soil and the lander (host reads)
CHECK_EVERY = 20
#: the solver's phase names -> the phases a timer sees
SOLVER_PHASES = {"p2g": "p2g", "grid_update": "grid", "apply_contacts": "contact", "grid_boundary": "grid",
                 "g2p": "g2p", "g2p+p2g": "g2p"}


def build_coupled(case, device: str = "cpu", resolution: str | None = None, progress: bool = False,
                  settle: bool = True, lander_device: str | None = None, setup: MPMSetup | None = None,
                  blocks: SettledBlocks | None = None, lander_path: str | None = None,
                  contact: str | None = None) -> dict[str, Any]:
    """Soil blocks, solvers, lander and colliders of an MPM case, ready to step.

    The soil lives on ``device``; the lander is integrated on ``lander_device`` (default:
    the same device; on another one the collider drives it across devices, the former
    arrangement, kept for comparison). ``lander_path``: ``host`` | ``device``
    (:class:`CoupledLander`; default device on CUDA, host on the CPU). ``contact``:
    ``particle`` | ``grid`` (default the case's ``terrain.contact``).

    Returns a dict with ``domain`` (:class:`~regolith_sim.touchdown.soil_domain.SoilDomain`),
    ``terrain``, ``soil``, ``lander_model``, ``placement``, ``integrator``,
    ``lander_state``, ``lander`` (:class:`CoupledLander`), ``resolution``, ``setup``
    (:class:`MPMSetup`) and, of the first soil block (the box), ``model``, ``state``
    (particles), ``solver``, ``info`` (soil block facts), ``collider``, ``settle``
    (settling result or None).

    ``setup``: the resolved case (default :func:`resolve_mpm` of ``case`` and
    ``resolution``); ``blocks``: the settled-block cache (default the process's,
    :data:`SETTLED_BLOCKS`).
    """
    if setup is None:
        setup = resolve_mpm(case, resolution)
    tc = case.terrain
    lm = lander_model_for_case(case)
    pl = placement_for_case(case, lm)
    surface_z = 0.0  # the soil blocks' free surface (slope frame)
    ldev = lander_device or device
    rocks = coupled_terrain(pl, lm.n_legs, ldev)  # shaped ground: boulders, pad axes
    integ = LanderIntegrator(lm, n=1, ground=rocks.ground, gravity=pl.gravity, plane_heights=pl.plane_heights * 0.0
                             + surface_z, substep=case.integrator.substep, safety=case.integrator.safety,
                             device=ldev, surface=rocks.surface)
    lstate = integ.new_state(pl.com, pl.quat, pl.velocity, pl.angular_velocity)
    lander = CoupledLander(integ, lstate, lm, device=device, path=lander_path)
    domain = build_soil_domain(setup, lander, lm, device, contact=contact or tc.contact, friction=float(tc.friction),
                               settle=settle, blocks=blocks if blocks is not None else SETTLED_BLOCKS,
                               progress=progress, pad_axes=rocks.pad_axes,
                               extra_colliders=rocks.colliders if rocks.bodies else None)
    b0 = domain.blocks[0]
    return dict(domain=domain, terrain=setup.terrain, soil=setup.soil, model=b0.model, state=b0.state,
                solver=b0.solver, info=b0.info, lander_model=lm, placement=pl, integrator=integ, lander_state=lstate,
                lander=lander, collider=b0.collider, settle=b0.settle, resolution=setup.resolution, setup=setup)


def _interval(value: float | None, output: Any, field: str, *, zero_ok: bool, allowed: str) -> float | None:
    """A checkpoint interval of the run: ``value`` (the caller's), else the case's
    ``output.<field>``; None where neither sets it. Out of range: a ConfigError naming ``field``."""
    v = getattr(output, field, None) if value is None else value
    if v is None:
        return None
    v = float(v)
    if not (math.isfinite(v) and (v >= 0.0 if zero_ok else v > 0.0)):
        raise ConfigError(f"{v} is out of range (allowed: {allowed})", field=field)
    return v


def run_coupled_case(case, out_dir: str | Path | None, device: str | None = None, resolution: str | None = None,
                     progress: bool = True, max_steps: int | None = None, duration: float | None = None,
                     frame_rate: float | None = None, write_plots: bool = True, settle: bool = True,
                     resume: bool = False, checkpoint_interval: float | None = None,
                     keep_checkpoint: bool = False, on_step=None, dt_collapse_factor: float = 1e-3,
                     checkpoint_wall_interval: float | None = None, graph: bool | None = None,
                     dt_ladder: int = DEFAULT_LADDER, lander_device: str | None = None,
                     lander_path: str | None = None, contact: str | None = None, terrain: str | None = None,
                     defer_rows: bool = True, timer: Callable[[str], Any] | None = None,
                     blocks: SettledBlocks | None = None, background_checkpoints: bool = True,
                     overlap_lander: bool = False, info: dict[str, Any] | None = None,
                     cfl: float | None = None) -> dict[str, Any]:
    """Run one coupled lander–soil case; return its summary (see docs/outputs.md).

    ``cfl``: the MPM time step's CFL factor (default: the solver's, 0.3).

    ``frame_rate``: VTK frames per simulated second (default: the case's
    ``output.frame_rate``; 0 writes no VTK). ``settle=False`` skips the geostatic settling
    stage (for smoke tests). ``max_steps``/``duration`` cut the run short.

    Checkpoints (:mod:`regolith_sim.touchdown.checkpoint`, with ``out_dir`` only): the whole
    state goes to ``out_dir/checkpoint.npz``, after the soil and lander passed the finite
    checks, every ``checkpoint_interval`` s of simulated time (default: the case's
    ``output.checkpoint_interval``; 0: none) or, where neither sets one, by wall time:
    once ``checkpoint_wall_interval`` s (default: the case's
    ``output.checkpoint_wall_interval``, else
    :data:`~regolith_sim.touchdown.checkpoint.DEFAULT_WALL_INTERVAL`) and at least
    :data:`~regolith_sim.touchdown.checkpoint.WALL_COST_FACTOR` times the last checkpoint's
    cost to the run have passed since the stepping began or the last checkpoint. They
    are written in the background (``background_checkpoints``). Where a checkpoint falls
    does not change the results.
    ``resume``: continue from that checkpoint (a missing one, or one of another
    configuration, is a ConfigError); the VTK series drop the frames after it. A
    finished run deletes its checkpoint unless ``keep_checkpoint``; a run stopped by a
    :class:`SimulationError` or an interruption keeps the last good one.
    SIGINT/SIGTERM (:mod:`regolith_sim.touchdown.interrupts`, from the first step on):
    the loop ends the current step, the rows and a summary with ``"status":
    "interrupted"`` are written with a final checkpoint, then ``RunInterrupted`` is raised.

    Guards (:mod:`regolith_sim.touchdown.guards`): the soil and lander state are checked for
    NaN/Inf every :data:`CHECK_EVERY` steps, the CFL step every :data:`CFL_EVERY` steps
    against ``dt_collapse_factor`` times its first value, and (patches) the pads against
    their patches' sides. ``on_step(step, t, state, lander_state)``, if given, is called
    after every step (tests use it to inject faults; ``state`` is the first soil block's).

    Execution (the results are the same to float round-off; see docs/benchmarks.md):
    ``graph``: each step a replayed captured graph (default: on CUDA with the particle
    contact); ``dt_ladder``: rungs per octave of the time-step ladder (0: the CFL step
    as it is); ``lander_device``/``lander_path``/``contact``: see :func:`build_coupled`;
    ``terrain``: another terrain file or built-in name for the case (e.g.
    ``lander_patches``); ``defer_rows``: gather the time-series rows on the device
    (:class:`LanderRows`); ``timer``: ``timer(phase)`` -> context manager around the
    phases (``sort``, ``cfl``, ``p2g``, ``grid``, ``contact``,
    ``lander``, ``g2p``, ``step`` (a replayed graph), ``outputs``, ``checkpoints``)
    of the stepping, for benchmarks (the summary's ``wall_time_parts_s`` has ``setup``
    and, of it, ``settle``); ``blocks``: the settled-block cache (default the process's);
    ``info``: a dict that receives facts of the run (the domain, the stepper).
    """
    t_wall = time.perf_counter()
    dev = device or case.device or "cpu"
    if dev.startswith("cuda") and wp.get_cuda_device_count() == 0:
        raise ConfigError("no CUDA device found (allowed: cpu, or run on a machine with a GPU)", field="device")
    if terrain is not None:
        case = case.model_copy(update={"terrain": case.terrain.model_copy(update={"terrain": str(terrain)})})
    out = Path(out_dir) if out_dir is not None else None
    T = float(case.duration if duration is None else duration)
    fps = float(case.output.frame_rate if frame_rate is None else frame_rate)
    if not (fps >= 0.0 and math.isfinite(fps)):
        raise ConfigError(f"{fps} is out of range (allowed: >= 0 frames per simulated second)",
                          field="frame_rate")
    ck_dt = _interval(checkpoint_interval, case.output, "checkpoint_interval", zero_ok=True,
                      allowed=">= 0 s of simulated time; 0: no checkpoints")
    ck_wall_dt = _interval(checkpoint_wall_interval, case.output, "checkpoint_wall_interval", zero_ok=False,
                           allowed="> 0 s of wall time")
    if ck_wall_dt is None:
        ck_wall_dt = ckpt.DEFAULT_WALL_INTERVAL
    if cfl is not None and not (math.isfinite(cfl) and 0.0 < cfl <= 1.0):
        raise ConfigError(f"{cfl} is out of range (allowed: 0 < cfl <= 1)", field="cfl")
    ck_file = ckpt.checkpoint_path(out) if (out is not None and ck_dt != 0.0) else None
    setup = resolve_mpm(case, resolution)
    key = ckpt.run_key(case.resolved(), resolution=setup.resolution, frame_rate=fps, duration=T,
                       checkpoint_interval=ck_dt if ck_dt is not None else "wall", settle=bool(settle),
                       **({"dt_ladder": int(dt_ladder)} if dt_ladder != DEFAULT_LADDER else {}),
                       **({} if cfl is None else {"cfl": float(cfl)}))
    restart = None
    if out is not None and resume and ckpt.checkpoint_path(out).is_file():
        restart = ckpt.load_checkpoint(ckpt.checkpoint_path(out), key=key)
    elif out is not None and resume:
        raise ConfigError(f"cannot resume: no checkpoint in {out} (allowed: run without resume)", field="resume")
    elif out is not None:
        ckpt.checkpoint_path(out).unlink(missing_ok=True)  # a stale checkpoint of an earlier run

    def phase(name: str):
        return timer(name) if timer is not None else nullcontext()

    cache = blocks if blocks is not None else SETTLED_BLOCKS
    # a resumed run takes its soil from the checkpoint; patches that follow their pads still
    # need the settled block (the soil they move onto), from the cache or settled again
    following = setup.terrain.patches.enabled and setup.terrain.patches.follow
    with wp.ScopedDevice(dev):
        b = build_coupled(case, device=dev, progress=progress, settle=settle and (restart is None or following),
                          setup=setup, blocks=cache, lander_device=lander_device, lander_path=lander_path,
                          contact=contact)
        t_setup = time.perf_counter() - t_wall  # soil blocks, settling (unless cached), lander
        domain, lm, pl = b["domain"], b["lander_model"], b["placement"]
        lstate, lander = b["lander_state"], b["lander"]
        t_settle = domain.settle_s  # of t_setup: settling or copying the settled blocks
        if cfl is not None:
            for blk in domain.blocks:
                blk.solver.config.cfl = float(cfl)
            domain.cfl = float(cfl)
        R_st = pl.R_ts.T
        dt_row = 1.0 / case.output.timeseries_rate
        # the legs' load record (on the lander's device), drained when the rows are turned
        # into rows: at most ROW_BATCH rows apart, a row at most one MPM step (<= dt_max)
        # after the last, and one row per step where a step is longer than dt_row; made
        # before the step is captured, which then writes into its buffer
        dt_max = max(blk.solver.config.dt_max for blk in domain.blocks)
        batch = ROW_BATCH if defer_rows else 1
        window = batch * max(dt_row, dt_max) + dt_max
        rec = Recorder(lm, pl, record=ForceRecord(b["integrator"], lstate, case.output.sample_rate, window,
                                                  lm.n_legs, R=R_st))
        rec.writer.rate = case.output.timeseries_rate  # the file's rows at k / rate (io/timeseries.py)
        use_graph = (wp.get_device(dev).is_cuda and domain.split) if graph is None else bool(graph)
        if use_graph and not (domain.split and lander.path == "device"):
            raise ConfigError("a captured step needs the particle contact and the lander on the soil's device "
                              "(allowed: graph=False)", field="graph")
        for blk in domain.blocks:
            blk.collider.wall_s = 0.0
            if timer is not None and not use_graph:
                blk.solver.timer = lambda name, _t=timer: _t(SOLVER_PHASES.get(name, name))
        if overlap_lander:
            domain.enable_overlap()
        stepper = CoupledStepper(domain, graph=use_graph, timer=timer)
        if info is not None:
            info.update(domain=domain, stepper=stepper, build=b)
        dt_frame = 1.0 / fps if fps > 0.0 else math.inf
        dt_guard = DtGuard(dt_collapse_factor)
        t, step = 0.0, 0
        next_row, next_frame, next_ck = dt_row, dt_frame, (ck_dt if ck_dt is not None else math.inf)
        dt = 0.0
        if restart is not None:
            m = restart.meta
            domain.restore(restart.arrays, int(m["absorbing_on"]))
            domain.set_offsets(m.get("block_offsets", {}))
            ckpt.restore_lander(lstate, restart.group("lander"))
            ckpt.restore_recorder(rec, m["recorder"], restart.group("recorder"))
            t, step, dt = float(m["t"]), int(m["step"]), float(m["dt"])
            next_row, next_frame, next_ck = float(m["next_row"]), float(m["next_frame"]), float(m["next_checkpoint"])
            lander.substeps = int(m["lander_substeps"])
            dt_guard.reference = m.get("dt_reference")
        else:
            rec.snapshot(lstate, 0.0)

        def take_row(view, t_row: float, step_row: int) -> None:
            check_lander(view, lm, step_row, t_row)  # before the recorder reads it: names the place
            rec.snapshot(view, t_row)

        rows = LanderRows(lstate, take_row, capacity=ROW_BATCH, defer=defer_rows, reset_means=rec.interval_means)
        frames_soil = frames_lander = None
        if out is not None and fps > 0.0:
            frames_soil = FrameSeries(out / "vtk", "soil")
            frames_lander = FrameSeries(out / "vtk", "lander")
            # a fresh run drops every old frame; a resumed one those after its checkpoint
            t_keep = t + 1e-9 if restart is not None else -1.0
            frames_soil.resume_at(t_keep)
            frames_lander.resume_at(t_keep)

        meshes = None
        if frames_soil is not None:
            meshes = [footpad_mesh(l.pad_sphere_radius, l.pad_diameter, l.pad_thickness) for l in lm.legs]

        def write_frame(t: float) -> None:
            if frames_soil is None:
                return
            pts, data = domain.frame(R_st)
            frames_soil.particles(t, pts, data)
            frames_lander.polydata(t, lander_frame(lm, lstate, R_st, meshes, domain.contacts))

        writer = ckpt.CheckpointWriter(ck_file, background=background_checkpoints) if ck_file is not None else None
        ck_wall = [0.0, 0.0]  # s of wall time the checkpoints cost the run: all, the last one

        def save(t: float) -> None:
            t0 = time.perf_counter()
            domain.check_finite(step, t)
            check_lander(lstate, lm, step, t)
            rows.flush()
            scal, rec_arrays = ckpt.recorder_state(rec)
            dev_arrays = domain.checkpoint_arrays()
            dev_arrays.update(ckpt.lander_device_arrays(lstate))
            host = dict(rec_arrays)
            host["lander.__time__"] = np.asarray(lstate.time, dtype=np.float64)
            meta = {"case": case.name, "run_key": key, "config": dumps_toml(case.resolved(),
                                                                            header="resolved configuration"),
                    "resolution": b["resolution"], "device": dev, "particles": domain.n_particles, "step": step,
                    "t": t, "dt": dt, "dt_reference": dt_guard.reference, "next_row": next_row,
                    "next_frame": next_frame, "next_checkpoint": next_ck, "lander_substeps": lander.substeps,
                    "absorbing_on": domain.absorbing_on, "recorder": scal, "block_offsets": domain.offsets}
            writer.save(meta, dev_arrays, host)
            ck_wall[1] = time.perf_counter() - t0
            ck_wall[0] += ck_wall[1]

        if restart is None:
            write_frame(0.0)
        bar = None
        if progress:
            bar = tqdm(total=T, initial=t, desc=case.name, unit="s", leave=False,
                       bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s [{elapsed}<{remaining}]")
        h = domain.h
        cfl = domain.cfl
        t_out = [0.0]  # s of wall time in rows and frames
        dt_run = ladder_dt(dt, dt_ladder) if dt > 0.0 else 0.0

        t_loop = time.perf_counter()
        t_last_ck = t_loop  # wall clock of the stepping's start or the last checkpoint
        stopped = False
        interrupts.begin_steps()  # SIGINT/SIGTERM from here on: stop at the end of the step
        try:
            while t < T * (1.0 - 1e-9):
                if step % SORT_EVERY == 0:
                    with phase("sort"):
                        domain.sort()  # neighbouring particles scatter to neighbouring nodes
                if step % CFL_EVERY == 0:
                    with phase("cfl"):
                        dt_soil = domain.stable_dt()
                        nodes = lstate.node_v.numpy()
                        v_pad = float(np.max(np.linalg.norm(nodes, axis=1)))
                        if not math.isfinite(v_pad):
                            check_lander(lstate, lm, step, t)  # names the leg and node
                        if domain.patches:
                            px = lstate.node_x.numpy().reshape(lstate.n, MAX_LEGS, 2, 3)[0, :, 1].astype(np.float64)
                            domain.follow_pads(px)  # patches move with sliding pads
                            domain.check_pads(px, step, t)
                        dt = min(dt_soil, cfl * h / max(v_pad, 1e-6))
                        dt_guard.observe(dt, step, t, domain.culprit)
                        dt_run = ladder_dt(dt, dt_ladder)
                h_step = min(dt_run, T - t)
                stepper.step(h_step, on_ladder=h_step == dt_run)
                t += h_step
                step += 1
                if bar is not None:
                    bar.update(h_step)
                if step % CHECK_EVERY == 0:
                    with phase("cfl"):
                        domain.check_finite(step, t)
                        check_lander(lstate, lm, step, t)
                if t >= next_row - 1e-12 or t >= T * (1.0 - 1e-9):
                    t0 = time.perf_counter()
                    with phase("outputs"):
                        rows.take(t, step)
                    t_out[0] += time.perf_counter() - t0
                    while next_row <= t + 1e-12:
                        next_row += dt_row
                if t >= next_frame - 1e-12:
                    t0 = time.perf_counter()
                    with phase("outputs"):
                        write_frame(t)
                    t_out[0] += time.perf_counter() - t0
                    while next_frame <= t + 1e-12:
                        next_frame += dt_frame
                if ck_file is not None and t < T * (1.0 - 1e-9):
                    if ck_dt is not None:  # by simulated time
                        due = t >= next_ck - 1e-12
                        while next_ck <= t + 1e-12:
                            next_ck += ck_dt
                    else:  # by wall time
                        due = (time.perf_counter() - t_last_ck
                               >= max(ck_wall_dt, ckpt.WALL_COST_FACTOR * ck_wall[1]))
                    if due:
                        with phase("checkpoints"):
                            save(t)
                        t_last_ck = time.perf_counter()
                if on_step is not None:
                    on_step(step, t, domain.blocks[0].state, lstate)
                if max_steps is not None and step >= max_steps:
                    break
                if interrupts.stop_requested() and t < T * (1.0 - 1e-9):
                    stopped = True
                    if ck_file is not None:
                        with phase("checkpoints"):
                            save(t)  # the final checkpoint: a resumed run continues from this step
                    break
            t0 = time.perf_counter()
            with phase("outputs"):
                rows.flush()
            t_out[0] += time.perf_counter() - t0
        finally:
            if bar is not None:
                bar.close()
            if writer is not None and writer.count:
                t0 = time.perf_counter()
                with phase("checkpoints"):
                    try:
                        writer.close()  # the last checkpoint is on disk before the run ends or stops
                    finally:
                        ck_wall[0] += time.perf_counter() - t0
        domain.check_finite(step, t)
        check_lander(lstate, lm, step, t)
        t_stepping = time.perf_counter() - t_loop
        wall = time.perf_counter() - t_wall
        tc = case.terrain
        summary = make_summary(
            case=case.name, mode="mpm",
            inputs={"vertical_speed": case.touchdown.vertical_speed,
                    "horizontal_speed": case.touchdown.horizontal_speed, "slope_deg": tc.slope_deg,
                    "soil": tc.soil if isinstance(tc.soil, str) else "inline", "lander": lm.name,
                    "resolution": b["resolution"], "honeycomb": case.honeycomb_active, "friction": tc.friction,
                    "cell_size_m": float(domain.h), "particles": domain.n_particles, "device": dev,
                    "soil_blocks": len(domain.blocks), "cfl": float(domain.cfl)},
            legs=rec.leg_summaries(lstate), max_body_acceleration_g=rec.max_acc_g,
            energy=rec.energy_budget(lstate), stable=rec.stable, tipped=rec.tipped,
            min_stability_margin_m=rec.min_margin if math.isfinite(rec.min_margin) else None,
            final_tilt_deg=rec.final_tilt, wall_time_s=wall, steps=step, simulated_s=t,
            lander_substeps=lander.substeps,
            wall_time_parts_s={"setup": t_setup, "settle": t_settle, "stepping": t_stepping,
                               "contacts": sum(blk.collider.wall_s for blk in domain.blocks),
                               "checkpoints": ck_wall[0], "outputs": t_out[0]},
            status="interrupted" if stopped else "complete", **rec.summary_extra())
        if info is not None:
            info.update(graphs=stepper.captures, replays=stepper.replays, plain_steps=stepper.plain)
        if out is not None:
            write_outputs(case, out, rec.writer, summary, record=rec.record)
        if stopped:
            raise interrupts.RunInterrupted(interrupts.stop_signal(), time_s=t, checkpoint=ck_file, out_dir=out)
        if out is not None:
            if write_plots:
                plot_run(out, out)
            if ck_file is not None and not keep_checkpoint:
                ck_file.unlink(missing_ok=True)
        return summary
