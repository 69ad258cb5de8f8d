"""Run one case file (the ``regolith run`` command).

:func:`run_case_file` is the whole life of one run:

1. the case is loaded and the command's overrides applied to it (duration, resolution,
   frame rate: the resolved configuration then holds what ran);
2. what would refuse the run is checked before anything is made (:mod:`.preflight`:
   device, memory of the soil block, the rules of the output folder of
   :mod:`.run_folder`, then the folder itself: writable, room for the output);
3. the folder's record ``run.json`` says ``running``; the case runs (rigid ground:
   :func:`~regolith_sim.touchdown.rigid.run_rigid_case`; MPM soil:
   :func:`~regolith_sim.touchdown.coupled.run_coupled_case`; a drop test:
   :func:`~regolith_sim.touchdown.drop_test.run_drop_test`) with SIGINT and SIGTERM
   stopping it at the end of the current step (:mod:`.interrupts`);
4. the record says ``complete`` — the last file written — or ``interrupted`` /
   ``failed`` with the simulated time reached.
"""

from __future__ import annotations

import json
import logging
import math
import shlex
import time
from pathlib import Path
from typing import Any

from regolith_sim.config.base import read_toml
from regolith_sim.config.case import CaseConfig, MPMTerrainConfig, RigidTerrainConfig, load_case
from regolith_sim.config.drop_test import load_drop_test
from regolith_sim.config.errors import ConfigError
from regolith_sim.config.impact import load_impact
from regolith_sim.config.matrix import dumps_toml
from regolith_sim.config.loader import file_kind
from regolith_sim.config.resolved import resolved_case_files, resolved_drop_test_text
from regolith_sim.io.atomic import atomic_write_text

from . import interrupts
from . import run_folder as folder
from .checkpoint import CHECKPOINT_FILE
from .coupled import run_coupled_case
from .drop_test import run_drop_test
from .errors import SimulationError
from .impact import run_impact
from .preflight import check_case, check_device, check_output_dir, estimate_output_bytes
from .rigid import run_rigid_case
from .setup import resolve_mpm

__all__ = ["run_case_file", "prepare_case", "headline"]

log = logging.getLogger(__name__)


def prepare_case(path: str | Path, resolution: str | None = None, frame_rate: float | None = None,
                 duration: float | None = None) -> CaseConfig:
    """The case of ``path`` with the command's overrides applied (each checked: a bad value
    is a one-line ConfigError naming the option)."""
    case = load_case(path)
    src = str(path)
    if duration is not None:
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and 0.0 < duration <= 600.0):
            raise ConfigError(f"{duration} is out of range (allowed: 0 < duration <= 600 s)", field="duration",
                              source=src)
        case = case.model_copy(update={"duration": float(duration)})
    rigid = isinstance(case.terrain, RigidTerrainConfig)
    if resolution is not None:
        if rigid:
            raise ConfigError("--resolution applies to MPM cases only (allowed: leave it out for a rigid terrain)",
                              field="resolution", source=src)
        try:
            resolve_mpm(case, resolution)
        except ConfigError as exc:
            if exc.field == "terrain.resolution":
                raise ConfigError(exc.problem, field="resolution", source=src) from None
            raise
        case = case.model_copy(update={"terrain": case.terrain.model_copy(update={"resolution": resolution})})
    if frame_rate is not None:
        if not (isinstance(frame_rate, (int, float)) and math.isfinite(frame_rate) and 0.0 <= frame_rate <= 1e5):
            raise ConfigError(f"{frame_rate} is out of range (allowed: 0 <= frame rate <= 1e5 frames per simulated "
                              f"second; 0: none)", field="frame_rate", source=src)
        if not rigid:  # rigid ground writes no frames (a matrix passes its --frame-rate to every case)
            case = case.model_copy(update={"output": case.output.model_copy(update={"frame_rate": float(frame_rate)})})
    return case


def headline(summary: dict[str, Any]) -> str:
    """One line of the run's result: the largest leg loads, penetration, acceleration and
    the verdict (stable, tipped over, or open while it still tilts fast enough to tip),
    e.g. ``case_07 (mpm, coarse): complete; max axial compression 21.8 kN (leg 1), ...``."""
    legs = summary.get("legs") or []
    status = summary.get("status", "complete")
    if not legs and summary.get("mode") == "impact":
        pen, force = summary.get("max_penetration_m"), summary.get("peak_force_N")
        parts = [f"max penetration {pen * 1e3:.3g} mm" if isinstance(pen, (int, float)) else None,
                 f"peak soil force {force:.4g} N" if isinstance(force, (int, float)) else None]
        tail = "; " + ", ".join(p for p in parts if p) if any(parts) else ""
        return f"{summary.get('case', '?')} (impact): {status}{tail}"
    if not legs:  # a drop test
        return f"{summary.get('case') or summary.get('name') or '?'} ({summary.get('mode', 'drop test')}): {status}"

    def top(key: str) -> tuple[float, int]:
        vals = [(float(l.get(key) or 0.0), int(l.get("leg", 0))) for l in legs]
        return max(vals) if vals else (float("nan"), 0)

    ax, ax_leg = top("max_axial_compression_N")
    bm, bm_leg = top("max_abs_bending_moment_Nm")
    pen, pen_leg = top("max_penetration_m")
    res = (summary.get("inputs") or {}).get("resolution")
    mode = summary.get("mode", "?") + (f", {res}" if res else "")
    t = summary.get("simulated_s")
    tilt = summary.get("final_tilt_deg")
    rate = summary.get("final_tilt_rate_deg_s")
    speed = summary.get("final_speed_mps")
    if summary.get("tipped"):
        verdict = "TIPPED OVER"
    elif summary.get("stable", True):
        verdict = "stable"
        if summary.get("settled") is False and isinstance(speed, (int, float)):
            verdict += f", still moving at {speed:.2g} m/s at the end"
    else:
        verdict = (f"open: still tilting at {rate:.2g} deg/s at the end, enough to tip over (run longer to decide)"
                   if isinstance(rate, (int, float)) else "open")
    parts = [f"max axial compression {ax / 1e3:.3g} kN (leg {ax_leg})",
             f"max |bending moment| {bm / 1e3:.3g} kN m (leg {bm_leg})",
             f"max penetration {pen * 1e3:.3g} mm (leg {pen_leg})",
             f"max body acceleration {float(summary.get('max_body_acceleration_g') or 0.0):.3g} g",
             f"{verdict}" + (f" (final tilt {tilt:.2g} deg)" if isinstance(tilt, (int, float)) else "")]
    when = f" at t = {t:.4g} s" if status != "complete" and isinstance(t, (int, float)) else ""
    return f"{summary.get('case', '?')} ({mode}): {status}{when}; " + ", ".join(parts)


def _command(path: str | Path, out: Path, extra: str) -> str:
    return f"regolith run {shlex.quote(str(path))} --out {shlex.quote(str(out))}{extra}"


def _settings_args(resolution, frame_rate, duration, settle) -> str:
    s = ""
    if resolution is not None:
        s += f" --resolution {resolution}"
    if frame_rate is not None:
        s += f" --frame-rate {frame_rate:g}"
    if duration is not None:
        s += f" --duration {duration:g}"
    if not settle:
        s += " --no-settle"
    return s


def run_case_file(path: str | Path, out_dir: str | Path, device: str | None = None, resolution: str | None = None,
                  resume: bool = False, progress: bool = True, frame_rate: float | None = None,
                  checkpoint_interval: float | None = None, keep_checkpoint: bool = False,
                  duration: float | None = None, settle: bool = True,
                  checkpoint_wall_interval: float | None = None, overwrite: bool = False) -> dict[str, Any]:
    """Run the case in ``path`` into ``out_dir``; return the summary dict (its ``status``
    is ``complete``).

    The output folder (:mod:`regolith_sim.touchdown.run_folder`): a folder that holds
    another run's files is refused unless ``overwrite`` (its run files are removed first)
    or ``resume`` (the same case and settings only — a hash of the resolved
    configuration is compared; an MPM run continues from its checkpoint and without one
    the call says so and stops; a rigid-ground run, which has no checkpoint, starts again
    from t = 0 and says so; a complete run is returned as it is).

    MPM cases checkpoint every ``checkpoint_interval`` s of simulated time (0: never) or,
    where neither this nor the case sets one, every ``checkpoint_wall_interval`` s of
    wall time (default 120 s); ``keep_checkpoint`` keeps the last one after a finished run.
    ``duration`` (s) replaces the case's simulated time; ``settle=False`` skips the
    settling stage of the soil block (MPM cases only). A drop-test file
    (``kind = "drop_test"``) runs :func:`regolith_sim.touchdown.drop_test.run_drop_test`
    (the MPM-only options are refused); an impact file (``kind = "impact"``) runs
    :func:`regolith_sim.touchdown.impact.run_impact` (``resolution``, ``device``,
    ``duration``, ``settle`` and ``progress`` apply).

    SIGINT/SIGTERM stop the run at the end of the current step: the rows so far, a
    partial ``summary.json`` (``"status": "interrupted"``, ``simulated_s`` the time
    reached) and, for an MPM run, a final checkpoint are written, then
    :class:`~regolith_sim.touchdown.interrupts.RunInterrupted` is raised (its
    ``exit_code`` 130 or 143, its ``resume`` the command that continues the run).
    """
    with interrupts.stop_signals():
        kind = file_kind(read_toml(path), source=str(path))
        if kind == "impact":
            return _run_impact(path, out_dir, device, resolution, resume, progress, frame_rate, checkpoint_interval,
                               checkpoint_wall_interval, duration, settle, overwrite)
        if kind == "drop_test":
            return _run_drop_test(path, out_dir, device, resolution, resume, duration, settle, frame_rate,
                                  checkpoint_interval, checkpoint_wall_interval, overwrite)
        return _run_case(path, Path(out_dir), device, resolution, resume, progress, frame_rate, checkpoint_interval,
                         keep_checkpoint, duration, settle, checkpoint_wall_interval, overwrite)


def _check_intervals(checkpoint_interval, checkpoint_wall_interval) -> None:
    if checkpoint_interval is not None and not (isinstance(checkpoint_interval, (int, float))
                                                and math.isfinite(checkpoint_interval) and checkpoint_interval >= 0.0):
        raise ConfigError(f"{checkpoint_interval} is out of range (allowed: >= 0 s of simulated time; 0: none)",
                          field="checkpoint_interval")
    if checkpoint_wall_interval is not None and not (isinstance(checkpoint_wall_interval, (int, float))
                                                     and math.isfinite(checkpoint_wall_interval)
                                                     and checkpoint_wall_interval > 0.0):
        raise ConfigError(f"{checkpoint_wall_interval} is out of range (allowed: > 0 s of wall time)",
                          field="checkpoint_wall_interval")


def _open_folder(out: Path, *, case: str, mode: str, digest: str, settings: dict[str, Any], overwrite: bool,
                 resume: bool, need_bytes: int, resolved: dict[str, str]) -> folder.Claim:
    """Folder rules, then the folder itself (made now), its record and the resolved files."""
    claim = folder.claim(out, case=case, mode=mode, digest=digest, settings=settings, overwrite=overwrite,
                         resume=resume)
    if claim.complete:
        return claim
    check_output_dir(out, need_bytes)
    folder.start(claim)
    for name, text in resolved.items():
        atomic_write_text(out / name, text)
    return claim


def _run_case(path, out: Path, device, resolution, resume, progress, frame_rate, checkpoint_interval,
              keep_checkpoint, duration, settle, checkpoint_wall_interval, overwrite) -> dict[str, Any]:
    t0 = time.perf_counter()
    case = prepare_case(path, resolution=resolution, frame_rate=frame_rate, duration=duration)
    rigid = isinstance(case.terrain, RigidTerrainConfig)
    if rigid and not settle:
        raise ConfigError("--no-settle applies to MPM cases only (allowed: leave it out for a rigid terrain)",
                          field="settle", source=str(path))
    _check_intervals(checkpoint_interval, checkpoint_wall_interval)
    dev = check_case(case, device=device)
    mode = "rigid" if rigid else "mpm"
    settings: dict[str, Any] = {"duration": case.duration}
    if isinstance(case.terrain, MPMTerrainConfig):
        settings.update(resolution=case.terrain.resolution, frame_rate=case.output.frame_rate, settle=bool(settle))
    notes = f"run on {dev}" + ("; started with --no-settle: repeat it with --no-settle" if not settle else "")
    resolved = resolved_case_files(case, notes=notes)
    digest = folder.files_hash(resolved, **settings)
    est = estimate_output_bytes(case, frame_rate=None,
                                checkpoint_interval=None if rigid else checkpoint_interval)
    again = _settings_args(resolution, frame_rate, duration, settle)
    claim = _open_folder(out, case=case.name, mode=mode, digest=digest, settings=settings, overwrite=overwrite,
                         resume=resume, need_bytes=est["total"], resolved=resolved)
    if claim.complete:
        log.info("%s: the run of %s in it is complete already (nothing to resume; --overwrite runs it again)",
                 out, case.name)
        return _read_summary(out)
    if claim.restarted:
        log.warning("%s: a rigid-ground run has no checkpoint; running %s again from t = 0", out, case.name)
    record = claim.record
    try:
        if rigid:
            summary = run_rigid_case(case, out, progress=progress, device=dev).summary
        else:
            summary = run_coupled_case(case, out, device=dev, progress=progress,
                                       checkpoint_interval=checkpoint_interval, keep_checkpoint=keep_checkpoint,
                                       settle=settle, checkpoint_wall_interval=checkpoint_wall_interval,
                                       resume=claim.resume)
    except interrupts.RunInterrupted as exc:
        has_ck = (out / CHECKPOINT_FILE).is_file()
        folder.finish(out, record, "interrupted", exc.time_s, signal=exc.signum, checkpoint=has_ck)
        if rigid:
            exc.resume = ("a rigid-ground run has no checkpoint; run it again from t = 0 with: "
                          + _command(path, out, again + " --resume"))
        elif has_ck:
            exc.resume = "continue with: " + _command(path, out, again + " --resume")
        else:
            exc.resume = ("no checkpoint (stopped before the first step, or checkpoints off); start again with: "
                          + _command(path, out, again + " --overwrite"))
        raise
    except SimulationError as exc:
        folder.finish(out, record, "failed", getattr(exc, "time", None), error=str(exc))
        raise
    except ConfigError as exc:
        if claim.resume and claim.previous:  # e.g. a checkpoint of other settings: the run stays resumable
            folder.write_record(out, claim.previous)
        else:
            folder.finish(out, record, "failed", None, error=str(exc))
        raise
    except BaseException as exc:
        folder.finish(out, record, "failed", None, error=f"{type(exc).__name__}: {exc}".splitlines()[0])
        raise
    folder.finish(out, record, "complete", summary.get("simulated_s"), wall_time_s=time.perf_counter() - t0)
    if interrupts.stop_requested():
        log.warning("%s arrived after the last step: the run of %s is complete",
                    interrupts.signal_name(interrupts.stop_signal()), case.name)
    return summary


def _read_summary(out: Path) -> dict[str, Any]:
    try:
        return json.loads((out / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        raise ConfigError(f"{out}: run.json says complete but summary.json is unreadable (allowed: --overwrite to "
                          f"run it again)", field="out") from None


def _run_impact(path, out_dir, device, resolution, resume, progress, frame_rate, checkpoint_interval,
                checkpoint_wall_interval, duration, settle, overwrite) -> dict[str, Any]:
    for name, given in (("resume", resume), ("frame_rate", frame_rate is not None),
                        ("checkpoint_interval", checkpoint_interval is not None),
                        ("checkpoint_wall_interval", checkpoint_wall_interval is not None)):
        if given:
            raise ConfigError(f"--{name.replace('_', '-')} does not apply to an impact run (allowed: leave it out)",
                              field=name, source=str(path))
    if duration is not None and not (math.isfinite(duration) and 0.0 < duration <= 600.0):
        raise ConfigError(f"{duration} is out of range (allowed: 0 < duration <= 600 s)", field="duration",
                          source=str(path))
    cfg = load_impact(path)
    dev = check_device(device)
    out = Path(out_dir)
    resolved = {"config.resolved.toml": dumps_toml(cfg.resolved(), header="resolved configuration")}
    settings = {"resolution": resolution, "duration": duration, "settle": settle}
    claim = _open_folder(out, case=cfg.name, mode="impact", digest=folder.files_hash(resolved, **settings),
                         settings=settings, overwrite=overwrite, resume=False, need_bytes=64 * 2**20,
                         resolved=resolved)
    try:
        summary = run_impact(cfg, out, resolution=resolution, device=dev, duration=duration,
                             settle=None if settle else False, progress=progress)
    except BaseException as exc:
        folder.finish(out, claim.record, "failed", None, error=f"{type(exc).__name__}: {exc}".splitlines()[0])
        raise
    folder.finish(out, claim.record, "complete", summary.get("simulated_s"))
    return summary


def _run_drop_test(path, out_dir, device, resolution, resume, duration, settle, frame_rate, checkpoint_interval,
                   checkpoint_wall_interval, overwrite) -> dict[str, Any]:
    for name, given in (("resolution", resolution is not None), ("resume", resume),
                        ("duration", duration is not None), ("settle", not settle),
                        ("frame_rate", frame_rate is not None), ("checkpoint_interval", checkpoint_interval is not None),
                        ("checkpoint_wall_interval", checkpoint_wall_interval is not None)):
        if given:
            raise ConfigError(f"--{name.replace('_', '-')} does not apply to a drop test (allowed: leave it out)",
                              field=name, source=str(path))
    cfg = load_drop_test(path)
    dev = check_device(device)
    out = Path(out_dir)
    resolved = {"config.resolved.toml": resolved_drop_test_text(cfg)}
    claim = _open_folder(out, case=cfg.name, mode="drop_test", digest=folder.files_hash(resolved),
                         settings={"duration": cfg.duration}, overwrite=overwrite, resume=False, need_bytes=0,
                         resolved=resolved)
    try:
        summary = run_drop_test(path, out, device=dev)
    except BaseException as exc:
        folder.finish(out, claim.record, "failed", None, error=f"{type(exc).__name__}: {exc}".splitlines()[0])
        raise
    folder.finish(out, claim.record, "complete", cfg.duration)
    return summary
