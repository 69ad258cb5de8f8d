"""The Python interface of one run, for scripts and notebooks::

    import regolith_sim as rs

    res = rs.run_case("cases/paper/case_07.toml", out="runs/case_07", resolution="coarse")
    res.status                                  # "complete"
    res.summary["legs"][0]["max_axial_compression_N"]
    ts = res.timeseries                         # NumPy structured array, one field per column
    ts["time_s"], ts["leg1_axial_compression_N"]
    res.paths["soil_pvd"]                       # the ParaView series (MPM runs)
    rs.load_run("runs/case_07")                 # the same object for a finished run folder

:func:`run_case` is ``regolith run`` (:func:`regolith_sim.touchdown.run.run_case_file`:
the same folder rules, checks and outputs); :func:`load_run` reads a run folder back.
Both return a :class:`RunResult`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from regolith_sim.config.errors import ConfigError
from regolith_sim.config.resolved import RESOLVED_CASE
from regolith_sim.touchdown import run_folder
from regolith_sim.touchdown.run import headline, run_case_file

__all__ = ["RunResult", "run_case", "load_run", "read_timeseries"]


def read_timeseries(path: str | Path) -> np.ndarray:
    """A ``timeseries.csv`` as a NumPy structured array: one float64 field per column
    (named as the column), one record per row; empty cells are NaN."""
    p = Path(path)
    with p.open("r", encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    if not header or header == [""]:
        raise ConfigError("empty time series (allowed: a timeseries.csv written by a run)", source=str(p))
    data = np.genfromtxt(p, delimiter=",", skip_header=1, dtype=np.float64, ndmin=2, filling_values=np.nan)
    if data.size == 0:
        data = np.zeros((0, len(header)))
    out = np.empty(data.shape[0], dtype=[(name, np.float64) for name in header])
    for j, name in enumerate(header):
        out[name] = data[:, j]
    return out


@dataclass
class RunResult:
    """One run: ``summary`` (``summary.json`` as a dict), ``timeseries`` (a structured
    array, :func:`read_timeseries`), ``status`` (``complete``; a folder read back with
    :func:`load_run` may also hold an ``interrupted`` or ``failed`` run), ``out_dir`` and
    ``paths``: ``summary``, ``timeseries``, ``config`` (``config.resolved.toml``, a case
    file that repeats the run), ``record`` (``run.json``), ``plots`` (list of PNGs),
    ``soil_pvd``/``lander_pvd`` (MPM runs; None otherwise), ``checkpoint`` (None
    unless kept)."""

    out_dir: Path
    summary: dict[str, Any]
    timeseries: np.ndarray
    status: str
    paths: dict[str, Any] = field(default_factory=dict)

    @property
    def headline(self) -> str:
        """One line: the largest leg loads, penetration, acceleration and the verdict."""
        return headline(dict(self.summary, status=self.status))

    def __repr__(self) -> str:
        return f"RunResult({self.out_dir}, {self.status}, {len(self.timeseries)} rows)"


def _paths(out: Path) -> dict[str, Any]:
    def opt(p: Path) -> Path | None:
        return p if p.exists() else None

    return {"out_dir": out, "summary": opt(out / "summary.json"), "timeseries": opt(out / "timeseries.csv"),
            "config": opt(out / RESOLVED_CASE), "record": opt(out / run_folder.RUN_RECORD),
            "plots": sorted(out.glob("*.png")), "soil_pvd": opt(out / "vtk" / "soil.pvd"),
            "lander_pvd": opt(out / "vtk" / "lander.pvd"), "checkpoint": opt(out / "checkpoint.npz")}


def load_run(out_dir: str | Path) -> RunResult:
    """The run in ``out_dir`` (written by ``regolith run`` or :func:`run_case`). A folder
    without a summary is a one-line :class:`ConfigError`."""
    out = Path(out_dir)
    try:
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        raise ConfigError(f"no readable summary.json in {out} (allowed: the folder of a run)", field="out") from None
    rec = run_folder.read_record(out) or {}
    status = str(rec.get("status") or summary.get("status") or "complete")
    ts_path = out / "timeseries.csv"
    ts = read_timeseries(ts_path) if ts_path.is_file() else np.empty(0, dtype=[("time_s", np.float64)])
    return RunResult(out_dir=out, summary=summary, timeseries=ts, status=status, paths=_paths(out))


def run_case(case: str | Path, out: str | Path, *, resolution: str | None = None, device: str | None = None,
             duration: float | None = None, frame_rate: float | None = None, overwrite: bool = False,
             resume: bool = False, progress: bool = False, **options: Any) -> RunResult:
    """Run the case file ``case`` into the folder ``out`` and return its :class:`RunResult`.

    The options are those of ``regolith run``: ``resolution`` (MPM: ``coarse``,
    ``paper``, ...), ``device`` (``cpu``, ``cuda``), ``duration`` (s), ``frame_rate``
    (VTK frames per simulated second), ``overwrite`` (replace another run's files in
    ``out``), ``resume`` (continue the interrupted run in ``out``), ``progress`` (a
    progress bar); ``options`` passes ``checkpoint_interval``, ``checkpoint_wall_interval``,
    ``keep_checkpoint``, ``settle``. Bad input is a :class:`ConfigError`, a run that went
    unstable a :class:`regolith_sim.touchdown.errors.SimulationError`, an interrupted one
    (Ctrl-C, SIGTERM) :class:`regolith_sim.touchdown.interrupts.RunInterrupted` — its
    rows and partial summary are in ``out`` (:func:`load_run`)."""
    run_case_file(case, out, device=device, resolution=resolution, resume=resume, overwrite=overwrite,
                  progress=progress, frame_rate=frame_rate, duration=duration, **options)
    return load_run(out)
