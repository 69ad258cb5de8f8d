"""``regolith converge CASE --levels L1,L2,...``: the refinement ladder of one MPM case.

The case runs once per level (a resolution name of its terrain; fixed ppc, the terrain's,
and a fixed CFL factor, :data:`BASE_CFL`) with the run machinery of ``regolith run``
(:func:`regolith_sim.touchdown.coupled.run_coupled_case`), each level into its own
folder ``OUT/<level>/``. At the finest level two checks run the same case again:

* ``gap``: the lowest pad released ``2 h + 1 cm`` above the soil instead of the case's gap
  (h the finest cell size), with the release speed lowered so that the lander reaches
  the case's gap (1 cm) with the case's velocity under the case's gravity, and the run
  longer by the extra fall time (:func:`release_for_gap`): a contact that acts before the
  pad reaches the particles changes the loads;
* ``cfl``: the CFL factor halved (:data:`BASE_CFL` -> :data:`CHECK_CFL`): a peak that is
  one step's impulse divided by the step changes with it.

Resumable: a level (or check) whose folder holds the ``summary.json`` of a run with the
same settings (:data:`RUN_RECORD` with the same key) is reused; an interrupted one
continues from its checkpoint. Outputs in ``OUT/``: ``convergence.csv``,
``convergence.md`` (the table per quantity: value per level, observed order, Richardson
value, GCI, verdict; and the checks), ``convergence.png``, ``convergence.json``
(everything, with each level's status). The command prints one line per quantity with
its verdict and one per check, and returns 3 when a run failed (0 otherwise).
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence, TextIO

import numpy as np
import warp as wp

from regolith_sim.config.case import CaseConfig, MPMTerrainConfig, load_case
from regolith_sim.config.errors import ConfigError
from regolith_sim.io.atomic import atomic_write_json, atomic_write_text
from regolith_sim.io.summary import jsonable
from regolith_sim.touchdown import checkpoint as ckpt
from regolith_sim.touchdown import frames
from regolith_sim.touchdown.coupled import run_coupled_case
from regolith_sim.touchdown.errors import SimulationError
from regolith_sim.touchdown.preflight import check_output_dir, preflight
from regolith_sim.touchdown.setup import resolve_mpm

from .convergence import LadderResult, Quantity, VariantCheck, evaluate_ladder, extract, variant_check

__all__ = ["BASE_CFL", "CHECK_CFL", "BASE_GAP", "CHECK_TOLERANCE", "DEFAULT_QUANTITIES", "CHECKS", "RUN_RECORD",
           "LevelRun", "ConvergeResult", "release_for_gap", "parse_quantities", "run_converge", "converge_command"]

BASE_CFL = 0.3
"""CFL factor of the ladder (the solver's default)."""
CHECK_CFL = 0.15
"""CFL factor of the ``cfl`` check."""
BASE_GAP = 0.01
"""m, the gap at which the ``gap`` check's lander has the case's velocity."""
CHECK_TOLERANCE = 0.02
"""largest relative change of a quantity in a check that counts as passed."""
CHECKS = ("gap", "cfl")
RUN_RECORD = "converge_run.json"
"""per run folder: the settings key, status, wall time and error of the run."""
RATIO = 2.0
"""the ladder's refinement ratio."""

#: the default quantities: short name -> (label, summary path, reduction)
DEFAULT_QUANTITIES: dict[str, tuple[str, str, str | None]] = {
    "axial": ("peak axial force, max over legs (raw)", "legs[*].max_axial_compression_N", "max"),
    "axial_cfc180": ("peak axial force, max over legs (CFC 180)", "legs[*].max_axial_compression_CFC180_N", "max"),
    "axial_leg1": ("peak axial force, Leg 1 (raw)", "legs[0].max_axial_compression_N", None),
    "axial_cfc180_leg1": ("peak axial force, Leg 1 (CFC 180)", "legs[0].max_axial_compression_CFC180_N", None),
    "axial_leg3": ("peak axial force, Leg 3 (raw)", "legs[2].max_axial_compression_N", None),
    "axial_cfc180_leg3": ("peak axial force, Leg 3 (CFC 180)", "legs[2].max_axial_compression_CFC180_N", None),
    "bending": ("peak bending moment magnitude, max over legs (raw)", "legs[*].max_abs_bending_moment_Nm", "max"),
    "bending_cfc180": ("peak bending moment magnitude, max over legs (CFC 180)",
                       "legs[*].max_abs_bending_moment_CFC180_Nm", "max"),
    "penetration": ("max penetration, max over legs", "legs[*].max_penetration_m", "max"),
    "rebound": ("rebound speed", "rebound_speed_mps", None),
}


def parse_quantities(items: Iterable[str] | None) -> list[Quantity]:
    """Quantities of ``--quantities``: short names of :data:`DEFAULT_QUANTITIES`, or summary
    paths with an optional reduction after a colon (``legs[*].max_pad_force_N:max``).
    None or empty: all defaults. An unknown name is a one-line ConfigError."""
    names = [str(x).strip() for x in (items or []) if str(x).strip()]
    if not names:
        names = list(DEFAULT_QUANTITIES)
    out = []
    for name in names:
        if name in DEFAULT_QUANTITIES:
            label, path, red = DEFAULT_QUANTITIES[name]
            out.append(Quantity(path, name=label, reduce=red))
            continue
        path, _, red = name.partition(":")
        if "." not in path and "[" not in path and not path.endswith(("_N", "_Nm", "_m", "_mps", "_g", "_s", "_J")):
            raise ConfigError(f"unknown quantity {name!r} (allowed: {', '.join(DEFAULT_QUANTITIES)}, or a summary "
                              f"path such as legs[*].max_pad_force_N:max)", field="quantities")
        if red and red not in ("max", "min", "mean", "absmax"):
            raise ConfigError(f"unknown reduction {red!r} in {name!r} (allowed: max, min, mean, absmax)",
                              field="quantities")
        out.append(Quantity(path, reduce=red or None))
    return out


def release_for_gap(case: CaseConfig, gap: float, base_gap: float = BASE_GAP) -> tuple[float, float]:
    """``(vertical release speed m/s, extra fall time s)``: the lander released with its
    lowest pad ``gap`` (m) above the ground at that speed (along true gravity) has the
    case's velocity once that pad is ``base_gap`` above it, that much later (gravity: the
    case's; the horizontal speed is unchanged; on a slope the gap is measured along the
    surface normal). One-line ConfigError if the case approaches too slowly to have fallen
    that far."""
    t = case.touchdown
    extra = float(gap) - float(base_gap)
    if extra <= 0.0:
        return float(t.vertical_speed), 0.0
    n = frames.true_to_slope_matrix(case.terrain.slope_deg).T @ np.array([0.0, 0.0, 1.0])  # normal, true frame
    az = math.radians(t.horizontal_azimuth_deg)
    v = np.array([t.horizontal_speed * math.cos(az), t.horizontal_speed * math.sin(az), -t.vertical_speed])
    u = -float(n @ v)  # approach speed along the normal at base_gap
    gn = float(case.gravity) * float(n[2])  # gravity's component along -n
    disc = u * u - 2.0 * gn * extra
    if u <= 0.0 or disc < 0.0:
        raise ConfigError(f"the case approaches the ground at {u:.3g} m/s along its normal: released {gap:g} m above "
                          f"it, no release speed reaches that at {base_gap:g} m (allowed: a faster approach, or "
                          f"leave out the gap check)", field="touchdown.vertical_speed", source=case.source)
    tau = (u - math.sqrt(disc)) / gn if gn > 0.0 else extra / u
    return float(t.vertical_speed) - float(case.gravity) * tau, tau


@dataclass
class LevelRun:
    """One run of the ladder (a level, or a check at the finest level)."""

    name: str
    """folder name under OUT (the level name; ``<finest>_gap``, ``<finest>_cfl0.15``)."""
    level: str
    """the resolution it runs at."""
    cell_size_m: float
    status: str = "pending"
    """``finished``, ``reused`` (an earlier finished run with the same settings) or ``failed``."""
    summary: dict[str, Any] | None = None
    wall_time_s: float | None = None
    error: str = ""
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status in ("finished", "reused") and self.summary is not None

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "level": self.level, "cell_size_m": self.cell_size_m, "status": self.status,
                "wall_time_s": self.wall_time_s, "error": self.error, "settings": self.settings,
                "folder": self.name}


@dataclass
class ConvergeResult:
    """What ``regolith converge`` made: the ladder's table and the runs."""

    ladder: LadderResult
    runs: list[LevelRun]
    out_dir: Path
    files: dict[str, Path]

    @property
    def failed(self) -> list[LevelRun]:
        return [r for r in self.runs if not r.ok]


def _run_key(case: CaseConfig, level: str, settings: Mapping[str, Any]) -> str:
    text = json.dumps({"case": case.resolved(), "level": level, "settings": dict(settings)}, sort_keys=True,
                      default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _finished(folder: Path, key: str) -> dict[str, Any] | None:
    """The summary of a finished run in ``folder`` with this key, else None."""
    try:
        rec = json.loads((folder / RUN_RECORD).read_text(encoding="utf-8"))
        if rec.get("key") != key or rec.get("status") != "finished":
            return None
        return json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _run_one(case: CaseConfig, run: LevelRun, out: Path, *, device: str | None, cfl: float, frame_rate: float,
             settle: bool, progress: bool, log: Callable[[str], None]) -> None:
    folder = out / run.name
    key = _run_key(case, run.level, dict(run.settings, settle=settle, frame_rate=frame_rate))
    hit = _finished(folder, key)
    if hit is not None:
        run.status, run.summary = "reused", hit
        run.wall_time_s = hit.get("wall_time_s")
        log(f"{run.name}: reused {folder / 'summary.json'} (h = {run.cell_size_m:g} m)")
        return
    log(f"{run.name}: running at h = {run.cell_size_m:g} m into {folder}")
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        preflight(case, folder, resolution=run.level, frame_rate=frame_rate)
        resume = ckpt.checkpoint_path(folder).is_file()  # a stopped ladder's run continues from its checkpoint
        run.summary = run_coupled_case(case, folder, device=device, resolution=run.level, progress=progress,
                                       frame_rate=frame_rate, settle=settle, resume=resume, cfl=cfl)
        run.status = "finished"
    except (SimulationError, ConfigError) as exc:
        run.status, run.error = "failed", str(exc)
    except Exception as exc:  # noqa: BLE001 - a run's failure is recorded and the ladder goes on
        run.status, run.error = "failed", f"{type(exc).__name__}: {exc}".splitlines()[0]
        (folder / "error.txt").write_text(traceback.format_exc(), encoding="utf-8")
    run.wall_time_s = time.perf_counter() - t0
    atomic_write_json(folder / RUN_RECORD, jsonable({"key": key, "status": run.status, "level": run.level,
                                                   "settings": run.settings, "wall_time_s": run.wall_time_s,
                                                   "error": run.error}))
    if run.ok:
        log(f"{run.name}: finished in {run.wall_time_s:.1f} s")
    else:
        log(f"{run.name}: FAILED: {run.error}")


def _check_results(label: str, base: LevelRun, variant: LevelRun, quantities: Sequence[Quantity],
                   tolerance: float) -> list[VariantCheck]:
    if base.ok and variant.ok:
        return variant_check(base.summary, variant.summary, quantities, label, tolerance=tolerance)
    out = []
    for q in quantities:
        b = math.nan
        if base.ok:
            try:
                b = extract(base.summary, q)
            except ValueError:
                pass
        out.append(VariantCheck(label, q.label, q.unit_label, b, math.nan, tolerance))
    return out


def run_converge(case_path: str | Path, levels: Sequence[str], out_dir: str | Path | None = None, *,
                 device: str | None = None, duration: float | None = None, terrain: str | None = None,
                 quantities: Iterable[str] | None = None, checks: Iterable[str] | None = CHECKS,
                 frame_rate: float = 0.0, settle: bool = True, progress: bool = True,
                 check_tolerance: float = CHECK_TOLERANCE, log: Callable[[str], None] | None = None
                 ) -> ConvergeResult:
    """Run the ladder of ``case_path`` over ``levels`` (resolution names of its terrain, at
    least two) into ``out_dir`` (default ``converge_<case file stem>``), then the
    ``checks`` at the finest level, and write the table, plot and JSON. ``duration`` (s)
    replaces the case's simulated time, ``terrain`` the case's ``[terrain] terrain`` (a
    built-in terrain's name or a path; e.g. the per-footpad patches with their finer
    levels). Bad input (a rigid case, an unknown terrain or level, two levels of one cell
    size, an unknown check or quantity) is a one-line ConfigError before anything runs."""
    log = log or (lambda line: None)
    path = Path(case_path)
    case = load_case(path)
    if not isinstance(case.terrain, MPMTerrainConfig):
        raise ConfigError("regolith converge needs an MPM case (allowed: terrain.kind = \"mpm\")",
                          field="terrain.kind", source=str(path))
    if duration is not None:
        if not (math.isfinite(duration) and 0.0 < duration <= 600.0):
            raise ConfigError(f"{duration} is out of range (allowed: 0 < duration <= 600 s)", field="duration",
                              source=str(path))
        case = case.model_copy(update={"duration": float(duration)})
    if terrain is not None:
        t = Path(terrain)
        ref = str(t.resolve()) if t.is_file() else str(terrain)  # a path given here: from the working folder
        case = case.model_copy(update={"terrain": case.terrain.model_copy(update={"terrain": ref})})
    levels = [str(x).strip() for x in levels if str(x).strip()]
    if len(levels) < 2 or len(set(levels)) != len(levels):
        raise ConfigError(f"{','.join(levels) or '(none)'}: a ladder needs at least two distinct levels (allowed: "
                          f"resolution names of the case's terrain, e.g. paper,fine,finer,finest)", field="levels")
    h = {lev: resolve_mpm(case, lev).cell_size_m for lev in levels}
    if len(set(h.values())) != len(h):
        raise ConfigError(f"two levels have the same cell size ({', '.join(f'{k} = {v:g} m' for k, v in h.items())}) "
                          f"(allowed: distinct cell sizes)", field="levels")
    checks = [str(c).strip() for c in (checks or []) if str(c).strip() and str(c).strip() != "none"]
    bad = [c for c in checks if c not in CHECKS]
    if bad:
        raise ConfigError(f"unknown check {bad[0]!r} (allowed: {', '.join(CHECKS)}, none)", field="checks")
    if not (math.isfinite(frame_rate) and frame_rate >= 0.0):
        raise ConfigError(f"{frame_rate} is out of range (allowed: >= 0 frames per simulated second)",
                          field="frame_rate")
    qs = parse_quantities(quantities)
    dev = device or case.device or "cpu"
    if str(dev).startswith("cuda") and wp.get_cuda_device_count() == 0:
        raise ConfigError("no CUDA device found (allowed: cpu, or run on a machine with a GPU)", field="device")
    finest = min(levels, key=lambda lev: h[lev])
    hs = sorted(h.values())
    ratios = [b / a for a, b in zip(hs, hs[1:])]
    if any(abs(r - RATIO) > 0.01 * RATIO for r in ratios):
        log(f"note: refinement ratios {', '.join(f'{r:.3g}' for r in ratios)} (the ladder is meant for {RATIO:g}; "
            f"the GCI uses the actual ratios)")
    gap_check = vv_check = tau_check = None
    if "gap" in checks:
        gap_check = 2.0 * h[finest] + BASE_GAP
        vv_check, tau_check = release_for_gap(case, gap_check, case.touchdown.gap)
    out = Path(out_dir) if out_dir is not None else Path(f"converge_{path.stem}")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} is a file (allowed: a folder)", field="out")
    check_output_dir(out, 0)  # writable, before any run

    base = dict(cfl=BASE_CFL, gap=case.touchdown.gap, vertical_speed=case.touchdown.vertical_speed,
                duration=case.duration)
    runs = [LevelRun(lev, lev, h[lev], settings=dict(base)) for lev in levels]
    common = dict(device=device, frame_rate=frame_rate, settle=settle, progress=progress, log=log)
    for r in runs:
        _run_one(case, r, out, cfl=BASE_CFL, **common)
    by_level = {r.level: r for r in runs}
    check_runs: list[tuple[str, LevelRun]] = []
    if gap_check is not None:
        # the same time after reaching the case's gap: the run is longer by the extra fall
        t = case.touchdown.model_copy(update={"gap": gap_check, "vertical_speed": vv_check})
        gcase = case.model_copy(update={"touchdown": t, "duration": case.duration + tau_check})
        r = LevelRun(f"{finest}_gap", finest, h[finest],
                     settings=dict(base, gap=gap_check, vertical_speed=vv_check, duration=gcase.duration))
        _run_one(gcase, r, out, cfl=BASE_CFL, **common)
        check_runs.append((f"gap {gap_check * 100:.3g} cm (2h + 1 cm) vs {case.touchdown.gap * 100:.3g} cm", r))
    if "cfl" in checks:
        r = LevelRun(f"{finest}_cfl{CHECK_CFL:g}", finest, h[finest], settings=dict(base, cfl=CHECK_CFL))
        _run_one(case, r, out, cfl=CHECK_CFL, **common)
        check_runs.append((f"CFL {CHECK_CFL:g} vs {BASE_CFL:g}", r))

    ladder = evaluate_ladder(levels, [h[lev] for lev in levels],
                             {lev: (by_level[lev].summary if by_level[lev].ok else None) for lev in levels}, qs)
    for label, r in check_runs:
        ladder.checks.extend(_check_results(label, by_level[finest], r, qs, check_tolerance))
    files = {"csv": ladder.to_csv(out / "convergence.csv"), "markdown": out / "convergence.md",
             "plot": ladder.plot(out / "convergence.png"), "json": out / "convergence.json"}
    all_runs = runs + [r for _, r in check_runs]
    head = (f"# Convergence of {case.name}\n\ncase file `{path}`; levels {', '.join(levels)} (h = "
            f"{', '.join(f'{h[lev]:g}' for lev in levels)} m), CFL {BASE_CFL:g}, ppc of the terrain, "
            f"simulated {case.duration:g} s; GCI of the finest level with Fs = 1.25, converged when monotone, "
            f"order in [0.7, 2.5] and GCI < 5 %. Checks at {finest}: tolerance ±{100 * check_tolerance:g} %.\n\n")
    failed = [r for r in all_runs if not r.ok]
    if failed:
        head += "Failed runs: " + "; ".join(f"{r.name}: {r.error}" for r in failed) + "\n\n"
    atomic_write_text(files["markdown"], head + ladder.markdown())
    doc = {"case": case.name, "case_file": str(path), "terrain": case.terrain.terrain, "levels": levels, "cell_size_m": [h[lev] for lev in levels],
           "finest": finest, "ratios": ratios, "duration_s": case.duration, "device": device,
           "cfl": BASE_CFL, "check_cfl": CHECK_CFL if "cfl" in checks else None,
           "check_gap_m": gap_check, "check_release_speed_mps": vv_check, "check_extra_fall_s": tau_check, "check_tolerance": check_tolerance,
           "runs": [r.as_dict() for r in all_runs],
           "summaries": {r.name: r.summary for r in all_runs if r.ok},
           **ladder.as_dict()}
    atomic_write_json(files["json"], jsonable(doc))
    return ConvergeResult(ladder=ladder, runs=all_runs, out_dir=out, files=files)


def _fmt(v: float | None) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:.4g}"


def converge_command(case_path: str | Path, levels: Sequence[str], out_dir: str | Path | None = None, *,
                     stream: TextIO | None = None, **kwargs: Any) -> int:
    """``regolith converge``: :func:`run_converge`, then one line per quantity (values per
    level, order, Richardson value, GCI, verdict) and per check; returns 3 if a run failed,
    else 0."""
    stream = stream or sys.stdout

    def log(line: str) -> None:
        print(line, file=stream, flush=True)

    res = run_converge(case_path, levels, out_dir, log=log, **kwargs)
    lad = res.ladder
    for label, r in lad.results.items():
        vals = " / ".join(_fmt(lad.value(label, lev)) for lev in lad.levels)
        gci = "–" if r.gci_fine is None else f"{100 * r.gci_fine:.2f} %"
        order = "–" if r.order is None else f"{r.order:.2f}"
        log(f"{label} [{r.unit or '-'}]: {vals} | p = {order}, Richardson {_fmt(r.extrapolated)}, "
            f"GCI {gci}: {r.verdict}")
    for c in lad.checks:
        change = f"{100 * c.rel_change:+.2f} %" if math.isfinite(c.rel_change) else "–"
        verdict = "within" if c.within else ("run failed" if not math.isfinite(c.variant) else "outside")
        log(f"check {c.label}: {c.name}: {_fmt(c.base)} -> {_fmt(c.variant)} ({change}, {verdict} "
            f"±{100 * c.tolerance:g} %)")
    log(f"results in {res.out_dir}/: convergence.csv, convergence.md, convergence.png, convergence.json")
    if res.failed:
        log(f"{len(res.failed)} run(s) failed: {', '.join(r.name for r in res.failed)}")
        return 3
    return 0
