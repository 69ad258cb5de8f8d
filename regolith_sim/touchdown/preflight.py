"""Pre-flight facts of a run, used by ``regolith run`` before anything is built and by
``regolith check`` (so the two never disagree):

* :func:`check_device` — the device exists: ``cpu``, ``cuda`` or ``cuda:<i>`` on a machine
  with that many CUDA devices (a one-line ConfigError naming ``device`` otherwise).
* :func:`check_memory` — an MPM case's soil block at its resolution fits the device's
  memory (:meth:`regolith_sim.config.terrain.Terrain.check_size`; the error names the
  terrain file).
* :func:`check_output_dir` — the output folder can be created and written (a probe file
  is written and removed) and its file system has room for the estimated output
  (:func:`estimate_output_bytes`: VTK frames × particles × bytes per particle, the lander
  frames, the time series, two checkpoints), with a 20 % margin. Either problem is a
  one-line :class:`~regolith_sim.config.errors.ConfigError` naming ``out``; a folder it
  made for the check is removed again when the check fails.
* :func:`validated_range_warnings` — inputs outside the range the models were validated
  for (:data:`VALIDATED_RANGES`); a run and ``regolith check`` log them as warnings.
* :func:`check_case` — device, memory and the range warnings of a case: every refusal of
  ``regolith run`` before it starts except the output folder, so that ``regolith check``
  refuses the same cases with the same line.
* :func:`preflight` — :func:`check_case` and :func:`check_output_dir`.
* :func:`mpm_facts` — the resolved terrain and soil of an MPM case, the grid, the particle
  count and the memory estimate against the device's memory.
"""

from __future__ import annotations

import logging
import math
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable

import warp as wp

from regolith_sim.config.errors import ConfigError
from regolith_sim.config.terrain import available_memory_bytes

from .checkpoint import checkpoint_bytes
from .setup import resolve_mpm
from .soil_domain import memory_estimate

__all__ = ["estimate_output_bytes", "check_output_dir", "preflight", "mpm_facts", "VTU_BYTES_PER_PARTICLE",
           "VTP_BYTES_PER_LEG", "SPACE_MARGIN", "format_bytes", "check_device", "check_memory", "check_case",
           "validated_range_warnings", "VALIDATED_RANGES", "DEVICE_PATTERN"]

log = logging.getLogger(__name__)

#: the device names a run accepts
DEVICE_PATTERN = re.compile(r"^(cpu|cuda|cuda:\d+)$")

#: inputs of a case and the range the models were validated for: (low, high, unit, where
#: the validation is). Outside it a run goes on with a warning: the result is extrapolated.
VALIDATED_RANGES: dict[str, tuple[float, float, str, str]] = {
    "touchdown.vertical_speed": (0.0, 4.0, "m/s", "the reference study's 1-3 m/s and the critical-slope runs at "
                                 "3.5 m/s (docs/validation_lander.md, docs/results)"),
    "touchdown.horizontal_speed": (0.0, 3.0, "m/s", "the study's 0-1 m/s and the stability map up to 2.7 m/s "
                                   "(docs/validation_lander.md)"),
    "terrain.slope_deg": (0.0, 25.0, "deg", "rigid ground: slopes up to 22.5 deg (docs/validation_lander.md)"),
    "terrain.slope_deg@mpm": (0.0, 15.0, "deg", "MPM soil: the study's 0, 5 and 15 deg (docs/results)"),
}

#: bytes of one particle in a soil VTU frame: points, velocity, displacement (3 float64
#: each), stress (9 float64), p, q, plastic strain (float64), material id (int32) and its
#: vertex cell (int64 connectivity and offset, uint8 type)
VTU_BYTES_PER_PARTICLE = 24 * 3 + 72 + 3 * 8 + 4 + 17
#: bytes of one lander VTP frame (body, struts, four footpad shells with contact fields)
VTP_BYTES_PER_LEG = 85_000
#: free-space margin over the estimate
SPACE_MARGIN = 1.2


def format_bytes(n: float) -> str:
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("kiB", 2**10)):
        if abs(n) >= size:
            return f"{n / size:.1f} {unit}"
    return f"{int(n)} B"


def _n_legs(case: Any) -> int:
    try:
        return int(case.lander_config.n_legs_count())
    except Exception:  # noqa: BLE001 - an estimate only
        return 4


def estimate_output_bytes(case: Any, resolution: str | None = None, frame_rate: float | None = None,
                          particles: int | None = None, checkpoint_interval: float | None = None,
                          grid_cells: int = 0) -> dict[str, int]:
    """Estimated bytes a run writes, by kind: ``vtk`` (soil and lander frames),
    ``timeseries``, ``record`` (``forces.npz``), ``checkpoints`` (two at a time: the new one is written before the
    old one is replaced), ``other`` (summary, config, plots) and ``total``. For an MPM case
    without ``particles`` the terrain's particle count at ``resolution`` is used."""
    n_legs = _n_legs(case)
    cols = 20 + n_legs * 25
    rows = int(case.duration * case.output.timeseries_rate) + 2
    # the legs' load record: forces.npz (float32 loads, float64 times; before compression)
    # and, in every checkpoint, its float64 copy so far
    samples = int(case.duration * float(getattr(case.output, "sample_rate", 0.0))) + 2
    out = {"timeseries": rows * cols * 12, "record": samples * (16 + 28 * n_legs), "other": 600_000, "vtk": 0,
           "checkpoints": 0}
    if getattr(case.terrain, "kind", "rigid") == "mpm":
        if particles is None or grid_cells == 0:
            facts = mpm_facts(case, resolution)
            particles = facts["particles"] if particles is None else particles
            grid_cells = facts["grid_nodes"] if grid_cells == 0 else grid_cells
        fps = float(case.output.frame_rate if frame_rate is None else frame_rate)
        frames = int(math.floor(case.duration * fps + 1e-9)) + 1 if fps > 0 else 0
        out["vtk"] = frames * (int(particles) * VTU_BYTES_PER_PARTICLE + n_legs * VTP_BYTES_PER_LEG + 4096)
        if checkpoint_interval is None or checkpoint_interval > 0:
            out["checkpoints"] = 2 * (checkpoint_bytes(int(particles), grid_cells=grid_cells, rows=rows, columns=cols)
                                      + samples * 8 * (2 + 7 * n_legs))
    out["total"] = sum(out.values())
    return out


def _existing_parent(p: Path) -> Path:
    p = p.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _remove_made(made: list[Path]) -> None:
    """Remove the folders a failed check made (innermost first; only empty ones)."""
    for d in reversed(made):
        try:
            d.rmdir()
        except OSError:
            break


def check_output_dir(out_dir: str | Path, need_bytes: int,
                     disk_usage: Callable[[str], Any] | None = None, create: bool = True) -> Path:
    """Create ``out_dir`` if needed and make sure a file can be written in it and that its
    file system has ``need_bytes`` × 1.2 free. ``disk_usage`` (``shutil.disk_usage``
    by default) returns an object with ``free`` in bytes. With ``create=False`` (what
    ``regolith check --out`` does) nothing is made: the nearest existing folder must be
    writable. Folders made here are removed again when a check fails. Returns the folder."""
    disk_usage = disk_usage or shutil.disk_usage
    out = Path(out_dir)
    made: list[Path] = []
    try:
        if create:
            for d in reversed([out, *out.parents]):
                if not d.exists():
                    d.mkdir()
                    made.append(d)
            probe_dir = out
        else:
            probe_dir = _existing_parent(out)
            if not probe_dir.is_dir():
                raise NotADirectoryError(20, "Not a directory")
        if create or os.access(probe_dir, os.W_OK):
            fd, probe = tempfile.mkstemp(prefix=".regolith_probe_", dir=probe_dir)
            os.write(fd, b"0")
            os.close(fd)
            os.unlink(probe)
        else:
            raise PermissionError(13, "Permission denied")
    except OSError as exc:
        _remove_made(made)
        raise ConfigError(f"cannot write to {out} ({exc.strerror or type(exc).__name__}) "
                          f"(allowed: a folder you can create and write to)", field="out") from None
    if need_bytes > 0:
        try:
            free = int(disk_usage(str(out if create else _existing_parent(out))).free)
        except OSError:
            return out
        need = int(need_bytes * SPACE_MARGIN)
        if free < need:
            _remove_made(made)
            raise ConfigError(f"the run writes about {format_bytes(need_bytes)} (with a 20 % margin "
                              f"{format_bytes(need)}) but only {format_bytes(free)} is free on the disk of {out} "
                              f"(allowed: more free space, fewer VTK frames with --frame-rate, or a coarser "
                              f"--resolution)", field="out")
    return out


def cuda_device_count() -> int:
    """CUDA devices of this machine (0 without a driver or a GPU)."""
    wp.init()
    return int(wp.get_cuda_device_count())


def check_device(device: str | None, case: Any = None) -> str:
    """The device of a run: ``device``, else the case's ``device``, else ``cpu``. A name
    other than ``cpu``, ``cuda``, ``cuda:<i>``, or a CUDA device this machine does not have,
    is a one-line ConfigError naming ``device``."""
    dev = str(device if device is not None else (getattr(case, "device", None) or "cpu")).strip()
    source = getattr(case, "source", None) if device is None else None
    field = "device"
    if not DEVICE_PATTERN.match(dev):
        raise ConfigError(f"unknown device {dev!r} (allowed: cpu, cuda, cuda:<i>)", field=field, source=source)
    if dev.startswith("cuda"):
        n = cuda_device_count()
        if n == 0:
            raise ConfigError(f"{dev!r} requested but this machine has no CUDA device (allowed: cpu, or run on a "
                              f"machine with an NVIDIA GPU and driver)", field=field, source=source)
        if ":" in dev and int(dev.split(":")[1]) >= n:
            raise ConfigError(f"{dev!r} requested but this machine has {n} CUDA device{'s' if n > 1 else ''} "
                              f"(allowed: cpu, cuda, cuda:0..cuda:{n - 1})", field=field, source=source)
    return dev


def check_memory(case: Any, resolution: str | None = None, device: str = "cpu") -> int:
    """An MPM case's soil block at ``resolution`` must fit ``device``'s memory: returns the
    particle count or raises the one-line ConfigError of
    :meth:`~regolith_sim.config.terrain.Terrain.check_size`, which names the terrain file."""
    setup = resolve_mpm(case, resolution)
    return setup.terrain.check_size(device, setup.resolution, source=str(setup.terrain_file))


def validated_range_warnings(case: Any) -> list[str]:
    """One line per input of ``case`` outside :data:`VALIDATED_RANGES`, with the range and
    where it was validated."""
    mpm = getattr(case.terrain, "kind", "rigid") == "mpm"
    values = {"touchdown.vertical_speed": case.touchdown.vertical_speed,
              "touchdown.horizontal_speed": case.touchdown.horizontal_speed,
              "terrain.slope_deg@mpm" if mpm else "terrain.slope_deg": case.terrain.slope_deg}
    out = []
    for key, v in values.items():
        lo, hi, unit, where = VALIDATED_RANGES[key]
        if not lo <= float(v) <= hi:
            name = key.split("@")[0]
            out.append(f"{case.source or case.name}: {name} = {v:g} {unit} is outside the range the models were "
                       f"validated for ({lo:g}-{hi:g} {unit}: {where}); the result is an extrapolation")
    return out


def check_case(case: Any, resolution: str | None = None, device: str | None = None, warn: bool = True) -> str:
    """The refusals of a run that concern the case itself (device, memory) and, with
    ``warn``, the range warnings (logged). Returns the device."""
    dev = check_device(device, case)
    if getattr(case.terrain, "kind", "rigid") == "mpm":
        check_memory(case, resolution, dev)
    if warn:
        for line in validated_range_warnings(case):
            log.warning(line)
    return dev


def preflight(case: Any, out_dir: str | Path, resolution: str | None = None, frame_rate: float | None = None,
              checkpoint_interval: float | None = None, disk_usage: Callable[[str], Any] | None = None,
              device: str | None = None, create: bool = True, warn: bool = True) -> dict[str, int]:
    """The checks before a run: :func:`check_case` (device, memory, range warnings), then
    the output folder and the space the run needs (:func:`check_output_dir`; nothing is
    made with ``create=False``). Returns the size estimate."""
    check_case(case, resolution, device, warn=warn)
    est = estimate_output_bytes(case, resolution, frame_rate, checkpoint_interval=checkpoint_interval)
    check_output_dir(out_dir, est["total"], disk_usage=disk_usage, create=create)
    return est


def mpm_facts(case: Any, resolution: str | None = None, device: str | None = None) -> dict[str, Any]:
    """Resolve the terrain and soil of an MPM case at ``resolution`` (default the case's;
    :func:`~regolith_sim.touchdown.setup.resolve_mpm`) without building it: ``terrain``
    and ``soil`` (resolved dicts), ``terrain_file``, ``resolution``, ``cell_size_m``,
    ``cells`` (nx, ny, nz soil, nz void, of one block), ``blocks`` (1, or one soil patch
    per footpad), ``grid_nodes`` (all blocks), ``particles`` (all blocks),
    ``memory_bytes`` (the run's device memory by the solver's accounting,
    :func:`~regolith_sim.touchdown.soil_domain.memory_estimate`), ``available_bytes`` on
    ``device`` (0: unknown), ``device``. Bad values are one-line ConfigErrors."""
    setup = resolve_mpm(case, resolution)
    terrain, res = setup.terrain, setup.resolution
    est = memory_estimate(terrain, res, _n_legs(case))
    dev = str(device or case.device or "cpu")
    return {"terrain": terrain.resolved(), "soil": setup.soil.resolved(), "terrain_file": str(setup.terrain_file),
            "resolution": res, "cell_size_m": setup.cell_size_m, "cells": terrain.block_terrain().cell_counts(res),
            "blocks": est["blocks"], "grid_nodes": est["grid_nodes"], "particles": est["particles"],
            "memory_bytes": est["bytes"], "available_bytes": available_memory_bytes(dev), "device": dev}
