"""Run one case file (the ``regolith run`` command)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from regolith_sim.config.base import read_toml
from regolith_sim.config.case import RigidTerrainConfig, load_case
from regolith_sim.config.errors import ConfigError
from regolith_sim.config.loader import file_kind

from .coupled import run_coupled_case
from .drop_test import run_drop_test
from .impact import run_impact
from .preflight import preflight
from .rigid import run_rigid_case

__all__ = ["run_case_file"]


def run_case_file(path: str | Path, out_dir: str | Path, device: str | None = None, resolution: str | None = None,
                  resume: bool = False, progress: bool = True, frame_rate: float | None = None,
                  checkpoint_interval: float | None = None, keep_checkpoint: bool = False,
                  duration: float | None = None, settle: bool = True,
                  checkpoint_wall_interval: float | None = None) -> dict[str, Any]:
    """Run the case in ``path`` into ``out_dir``; return the summary dict.

    Before anything is built, the output folder is checked (:func:`regolith_sim.touchdown.preflight.preflight`:
    writable, room for the estimated output). Rigid terrains run here
    (:func:`regolith_sim.touchdown.rigid.run_rigid_case`; ``resume`` and the checkpoint options
    are ignored: a rigid-ground run takes seconds and restarts from t = 0); MPM terrains
    go to :func:`regolith_sim.touchdown.coupled.run_coupled_case`, which checkpoints every
    ``checkpoint_interval`` s of simulated time (0: never) or, where neither this nor the
    case sets one, every ``checkpoint_wall_interval`` s of wall time (default 120 s), and
    continues from the last checkpoint with ``resume``; ``keep_checkpoint`` keeps it after
    a finished run.
    ``duration`` (s) replaces the case's simulated time (e.g. only the first impact of a
    large MPM case); ``settle=False`` skips the settling stage of the soil block (the
    analytic initial stress is used as it is; MPM cases only). A drop-test file
    (``kind = "drop_test"``) runs :func:`regolith_sim.touchdown.drop_test.run_drop_test`
    (the MPM-only options are refused); an impact file (``kind = "impact"``) runs
    :func:`regolith_sim.touchdown.impact.run_impact` (``resolution``, ``device``,
    ``duration``, ``settle`` and ``progress`` apply)."""
    kind = file_kind(read_toml(path), source=str(path))
    if kind == "impact":
        for name, given in (("resume", resume), ("frame_rate", frame_rate is not None),
                            ("checkpoint_interval", checkpoint_interval is not None),
                            ("checkpoint_wall_interval", checkpoint_wall_interval is not None)):
            if given:
                raise ConfigError(f"--{name.replace('_', '-')} does not apply to an impact run (allowed: leave it out)",
                                  field=name, source=str(path))
        if duration is not None and not (math.isfinite(duration) and 0.0 < duration <= 600.0):
            raise ConfigError(f"{duration} is out of range (allowed: 0 < duration <= 600 s)", field="duration",
                              source=str(path))
        return run_impact(path, out_dir, resolution=resolution, device=device, duration=duration,
                          settle=None if settle else False, progress=progress)
    if kind == "drop_test":
        for name, given in (("resolution", resolution is not None), ("resume", resume),
                            ("duration", duration is not None), ("settle", not settle),
                            ("frame_rate", frame_rate is not None), ("checkpoint_interval", checkpoint_interval is not None),
                            ("checkpoint_wall_interval", checkpoint_wall_interval is not None)):
            if given:
                raise ConfigError(f"--{name.replace('_', '-')} does not apply to a drop test (allowed: leave it out)",
                                  field=name, source=str(path))
        return run_drop_test(path, out_dir, device=device)
    case = load_case(path)
    if duration is not None:
        if not (math.isfinite(duration) and 0.0 < duration <= 600.0):
            raise ConfigError(f"{duration} is out of range (allowed: 0 < duration <= 600 s)", field="duration",
                              source=str(path))
        case = case.model_copy(update={"duration": float(duration)})
    rigid = isinstance(case.terrain, RigidTerrainConfig)
    if rigid and not settle:
        raise ConfigError("--no-settle applies to MPM cases only (allowed: leave it out for a rigid terrain)",
                          field="settle", source=str(path))
    if rigid and resolution is not None:
        raise ConfigError("--resolution applies to MPM cases only (allowed: leave it out for a rigid terrain)",
                          field="resolution", source=str(path))
    if checkpoint_interval is not None and not (checkpoint_interval >= 0.0):
        raise ConfigError(f"{checkpoint_interval} is out of range (allowed: >= 0 s of simulated time; 0: none)",
                          field="checkpoint_interval")
    if checkpoint_wall_interval is not None and not (math.isfinite(checkpoint_wall_interval)
                                                     and checkpoint_wall_interval > 0.0):
        raise ConfigError(f"{checkpoint_wall_interval} is out of range (allowed: > 0 s of wall time)",
                          field="checkpoint_wall_interval")
    preflight(case, out_dir, resolution=resolution, frame_rate=frame_rate,
              checkpoint_interval=None if rigid else checkpoint_interval)
    if rigid:
        return run_rigid_case(case, out_dir, progress=progress, device=device).summary
    kwargs: dict[str, Any] = {"device": device, "resolution": resolution, "progress": progress,
                              "frame_rate": frame_rate, "checkpoint_interval": checkpoint_interval,
                              "keep_checkpoint": keep_checkpoint, "settle": settle,
                              "checkpoint_wall_interval": checkpoint_wall_interval}
    if resume:
        kwargs["resume"] = True
    return run_coupled_case(case, out_dir, **kwargs)
