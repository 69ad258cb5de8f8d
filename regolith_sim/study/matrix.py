"""Run a folder of cases (``regolith matrix CASES --out DIR``), resumable and in parallel.

Layout of ``out_dir``::

    summary.csv               one row per case (inputs, per-leg maxima, status, wall time)
    fig10_slope.png ...       summary plots (Figs. 10-12 of the reference study)
    <case>/                   what ``run_case_file`` writes (summary.json, timeseries.csv, ...)
    <case>/matrix_case.json   the matrix's record: config hash, status, wall time, error
    <case>/error.txt          traceback of a failed case

Every ``*.toml`` of the case folder is either run or listed: a case file runs (or, when
it does not validate, is ``invalid`` with its one-line reason); a file that does not
parse, has no ``kind`` or an unknown one is ``invalid``; a file of another kind (a lander,
terrain, soil or matrix file) is *skipped* with its reason. ``summary.csv`` has a row for
every case and invalid file with its ``status`` (``ok``, ``failed``, ``invalid``,
``interrupted``, ``pending``: not run yet) and ``error``; :func:`matrix_tally` makes the one-line tally
(``21 cases: 19 ok, 1 failed (case_12: <reason>), 1 invalid (bad.toml: <reason>)``) and
:func:`matrix_exit_status` the exit status of ``regolith matrix`` (1 when any case failed
or was invalid).

A case is *finished* when its folder's completion marker says so (``run.json`` with
``"status": "complete"``, written last, after the plots and frames:
:mod:`regolith_sim.touchdown.run_folder`) and the config hash recorded for it matches the
hash of the case now (the resolved case with all files it refers to, plus the resolution
override). Finished cases are skipped, so a matrix can be restarted after an
interruption; a case interrupted while running is resumed from its checkpoint. A case
that fails is recorded (``error.txt``, status ``failed``) and the others go on.

SIGINT/SIGTERM: the running cases stop at the end of their current step and keep what
they computed (status ``interrupted``), no further case starts, ``summary.csv`` is
written, and the matrix raises :class:`~regolith_sim.touchdown.interrupts.RunInterrupted`
(the same command resumes it).
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import hashlib
import io
import json
import math
import os
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import logging

import warp as wp
from tqdm import tqdm

from regolith_sim.config.base import read_toml
from regolith_sim.config.case import MPMTerrainConfig, load_case
from regolith_sim.config.errors import ConfigError
from regolith_sim.config.loader import file_kind, load_kind
from regolith_sim.config.matrix import dumps_toml, lander_document, load_matrix, render_case
from regolith_sim.io.atomic import atomic_write_json, atomic_write_text
from regolith_sim.io.plots import plot_matrix_summary
from regolith_sim.io.render import report_contact_sheet
from regolith_sim.touchdown import interrupts, run_folder
from regolith_sim.touchdown.preflight import check_output_dir
from regolith_sim.touchdown.setup import resolve_mpm

from .executor import RECORD, Executor, ProcessPoolExecutor, SerialExecutor, Task, read_json
from .ray_backend import RayExecutor, ray_available
from .sweep import write_report

__all__ = ["run_matrix", "assign_devices", "resolve_devices", "find_cases", "case_hash",
           "summary_row", "write_summary_csv", "read_summary_csv", "write_case_files",
           "soil_block_key", "execution_order", "make_executor",
           "SUMMARY_COLUMNS", "expand_matrix_file", "DESIGN_CSV", "scan_cases", "CaseScan", "matrix_tally",
           "matrix_exit_status", "STATUSES"]

log = logging.getLogger(__name__)

#: statuses of the rows of summary.csv
STATUSES = ("ok", "failed", "invalid", "interrupted", "pending")

#: leading columns of summary.csv; per-leg columns follow, then SUMMARY_TAIL
SUMMARY_COLUMNS = ["case", "status", "mode", "vertical_speed_mps", "horizontal_speed_mps", "slope_deg",
                   "soil", "lander", "honeycomb", "resolution"]
#: per-leg columns: the raw sub-step peaks and, named with the filter, the SAE J211 CFC 180
#: peaks of the legs' load record (``regolith_sim.io.force_record.peak_keys``)
LEG_COLUMNS = ["max_axial_compression_N", "max_axial_compression_CFC180_N", "max_abs_bending_moment_Nm",
               "max_abs_bending_moment_CFC180_Nm", "max_pad_force_N", "max_pad_force_CFC180_N",
               "max_penetration_m", "max_sliding_m", "max_stroke_m"]
SUMMARY_TAIL = ["max_body_acceleration_g", "rebound_speed_mps", "stable", "tipped", "settled", "min_stability_margin_m",
                "final_tilt_deg", "final_tilt_rate_deg_s", "final_speed_mps", "record_sample_rate_Hz", "steps",
                "wall_time_s", "error"]


# --------------------------------------------------------------------------- devices

def assign_devices(n_workers: int, devices: Sequence[str]) -> list[str]:
    """Device of each worker: round-robin over ``devices`` (one worker per GPU when equal counts).

    >>> assign_devices(3, ["cuda:0", "cuda:1"])
    ['cuda:0', 'cuda:1', 'cuda:0']
    """
    if int(n_workers) < 1:
        raise ValueError(f"n_workers must be >= 1, got {n_workers}")
    if not devices:
        raise ValueError("no devices to assign")
    return [str(devices[i % len(devices)]) for i in range(int(n_workers))]


def resolve_devices(device: str | None, cuda_count: Callable[[], int] | None = None) -> list[str]:
    """Concrete devices for a ``--device`` value.

    ``None``/``"cpu"`` -> ``["cpu"]``; ``"cuda"`` -> every CUDA device ``cuda:0..n-1``;
    ``"cuda:1"`` -> ``["cuda:1"]``; a comma-separated list -> those devices.
    """
    if device is None or device == "" or device == "cpu":
        return ["cpu"]
    items = [d.strip() for d in str(device).split(",") if d.strip()]
    out: list[str] = []
    for d in items:
        if d == "cpu" or (d.startswith("cuda:") and d[5:].isdigit()):
            out.append(d)
        elif d == "cuda":
            if cuda_count is None:
                cuda_count = _cuda_count
            n = int(cuda_count())
            if n < 1:
                raise ConfigError("no CUDA device found (allowed: cpu, cuda, cuda:<i>)", field="device")
            out.extend(f"cuda:{i}" for i in range(n))
        else:
            raise ConfigError(f"unknown device {d!r} (allowed: cpu, cuda, cuda:<i> or a comma-separated list)",
                              field="device")
    return out


def _cuda_count() -> int:
    wp.init()
    return int(wp.get_cuda_device_count())


# --------------------------------------------------------------------------- cases

@dataclasses.dataclass
class CaseScan:
    """The ``*.toml`` files of a case folder: ``cases`` (``kind = "case"``), ``invalid``
    ((file, one-line reason): no TOML, no or an unknown ``kind``) and ``skipped`` ((file,
    reason): files of another kind)."""

    cases: list[Path]
    invalid: list[tuple[Path, str]]
    skipped: list[tuple[Path, str]]


def scan_cases(cases_dir: str | Path) -> CaseScan:
    """Sort every ``*.toml`` of a folder into cases, invalid files and skipped files
    (:class:`CaseScan`, each list sorted by file name)."""
    d = Path(cases_dir)
    if not d.is_dir():
        raise ConfigError(f"not a folder: {d}", field="cases")
    cases, invalid, skipped = [], [], []
    for p in sorted(d.glob("*.toml")):
        try:
            kind = file_kind(read_toml(p), source=p.name)
        except ConfigError as exc:
            invalid.append((p, str(exc.problem if exc.field is None else f"{exc.field}: {exc.problem}")))
            continue
        if kind == "case":
            cases.append(p)
        elif kind == "lander" and p.name.endswith(".lander.toml") and (p.parent / p.name.replace(".lander", "")).is_file():
            skipped.append((p, "the lander file of a case"))
        else:
            skipped.append((p, f"a {kind} file, not a case"))
    return CaseScan(cases, invalid, skipped)


def find_cases(cases_dir: str | Path) -> list[Path]:
    """The case files of a folder: every ``*.toml`` with ``kind = "case"``, sorted by name
    (:func:`scan_cases` also lists the others)."""
    scan = scan_cases(cases_dir)
    if not scan.cases:
        raise ConfigError(f"no case files (kind = \"case\") in {cases_dir}", field="cases")
    return scan.cases


def _case_name(path: Path) -> str:
    try:
        name = read_toml(path).get("name")
    except ConfigError:
        return path.stem
    if isinstance(name, str) and name and all(c.isalnum() or c in "_.-" for c in name) and name not in (".", ".."):
        return name
    return path.stem


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return obj.as_posix()
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj)
    if hasattr(obj, "tolist"):
        return obj.tolist()
    return obj


def case_hash(case_path: str | Path, resolution: str | None = None) -> str:
    """SHA-256 of the resolved case (with the lander, soil and terrain it refers to).

    Uses ``load_case(path).resolved()`` so that editing a referenced file changes the
    hash; raises :class:`ConfigError` for an invalid case.
    """
    resolved = _resolved_case(Path(case_path))
    text = json.dumps({"case": _jsonable(resolved), "resolution": resolution}, sort_keys=True,
                      separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _resolved_case(path: Path) -> Any:
    """The validated, resolved case (ConfigError when invalid)."""
    kind, model = load_kind(path)
    if kind != "case":
        raise ConfigError(f"expected a case file, got kind = {kind!r} (allowed: \"case\")", field="kind",
                          source=str(path))
    return model.resolved() if hasattr(model, "resolved") else model.model_dump(mode="json")


def soil_block_key(case_path: str | Path, resolution: str | None = None) -> str | None:
    """The settled-block key of an MPM case (:attr:`regolith_sim.touchdown.setup.MPMSetup.block_key`);
    None for a rigid-ground case or one that does not load. Cases with the same key start
    from the same settled block, which the coupled runner keeps in memory for the next
    case: the matrix runs them one after the other (:func:`execution_order`).

    A ``resolution`` that the case's terrain does not declare is a ConfigError naming
    ``resolution`` (the matrix stops before running anything)."""
    try:
        case = load_case(case_path)
        if not isinstance(case.terrain, MPMTerrainConfig):
            return None
        return resolve_mpm(case, resolution).block_key
    except ConfigError as exc:
        if resolution is not None and exc.field == "terrain.resolution":
            raise ConfigError(exc.problem, field="resolution", source=str(case_path)) from None
        return None


def execution_order(keys: Sequence[str | None]) -> list[int]:
    """Indices of the cases in the order they run: grouped by soil block (:func:`soil_block_key`),
    the groups in the order of their first case, the cases of a group in their own order.

    The 21 paper cases use 9 blocks, of which the 5° slope serves 15 cases; in name order a
    cache of 3 blocks settles 12 times, grouped 9 times (docs/scale_out.md). Cases without
    a key (rigid ground) keep their place among the groups as groups of their own.
    """
    groups: dict[Any, list[int]] = {}
    for i, k in enumerate(keys):
        groups.setdefault(k if k is not None else ("__single__", i), []).append(i)
    return [i for g in groups.values() for i in g]


def _is_finished(case_out: Path, digest: str) -> bool:
    """A case whose folder holds its complete run (the completion marker, written last)
    of this configuration, with its summary."""
    if read_json(case_out / "summary.json") is None or not run_folder.is_complete(case_out):
        return False
    record = read_json(case_out / RECORD) or {}
    return record.get("config_hash") == digest and record.get("status", "ok") == "ok"


# --------------------------------------------------------------------------- summary table

def _get(d: Any, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def summary_row(case: str, case_path: Path | None, status: str, summary: dict[str, Any] | None,
                wall_time_s: float | None = None, error: str = "") -> dict[str, Any]:
    """One row of summary.csv from a run's ``summary.json`` (inputs from the case file if absent)."""
    raw: dict[str, Any] = {}
    if case_path is not None:
        try:
            raw = read_toml(case_path)
        except ConfigError:
            raw = {}
    s = summary or {}
    inputs = s.get("inputs") if isinstance(s.get("inputs"), dict) else {}

    def pick(key: str, *raw_keys: str) -> Any:
        v = inputs.get(key)
        return v if v is not None else _get(raw, *raw_keys)

    soil = pick("soil", "terrain", "soil")
    if isinstance(soil, dict):
        soil = soil.get("name", "inline")
    row: dict[str, Any] = {
        "case": case,
        "status": status,
        "mode": s.get("mode", _get(raw, "terrain", "kind")),
        "vertical_speed_mps": pick("vertical_speed", "touchdown", "vertical_speed"),
        "horizontal_speed_mps": pick("horizontal_speed", "touchdown", "horizontal_speed"),
        "slope_deg": pick("slope_deg", "terrain", "slope_deg"),
        "soil": soil,
        "lander": pick("lander", "lander"),
        "honeycomb": pick("honeycomb", "honeycomb"),
        "resolution": pick("resolution", "terrain", "resolution"),
    }
    for leg in s.get("legs") or []:
        k = leg.get("leg")
        if k is None:
            continue
        for col in LEG_COLUMNS:
            row[f"leg{k}_{col}"] = leg.get(col)
    for col in SUMMARY_TAIL:
        row[col] = s.get(col)
    record = s.get("record") if isinstance(s.get("record"), dict) else {}
    row["record_sample_rate_Hz"] = record.get("sample_rate_Hz")
    if wall_time_s is not None:
        row["wall_time_s"] = wall_time_s
    row["error"] = error
    return row


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.9g}"
    return str(v).replace("\n", " ")


def write_summary_csv(path: str | Path, rows: Iterable[dict[str, Any]]) -> Path:
    """Write the matrix table atomically; per-leg columns for as many legs as the rows have."""
    rows = list(rows)
    n_legs = 0
    for r in rows:
        for key in r:
            if key.startswith("leg") and "_" in key and key[3:key.index("_")].isdigit():
                n_legs = max(n_legs, int(key[3:key.index("_")]))
    cols = SUMMARY_COLUMNS + [f"leg{k}_{c}" for k in range(1, n_legs + 1) for c in LEG_COLUMNS] + SUMMARY_TAIL
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in cols])
    return atomic_write_text(path, buf.getvalue())


def _short(text: str, limit: int = 160) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _reason(row: dict[str, Any]) -> str:
    """``case: reason`` of a row (the reason of an invalid file names the file already)."""
    name = str(row.get("case"))
    err = _short(str(row.get("error") or "?").removeprefix("ConfigError: "))
    return err if err.startswith(name) or "/" + name in err.split(":")[0] else f"{name}: {err}"


def matrix_tally(rows: Iterable[dict[str, Any]] | str | Path, limit: int = 5) -> str:
    """One line: ``21 cases: 19 ok, 1 failed (case_12: <reason>), 1 invalid (bad.toml:
    <reason>)`` from the rows of summary.csv (or its path); the reasons of the first
    ``limit`` of each kind."""
    if isinstance(rows, (str, Path)):
        rows = read_summary_csv(rows)
    rows = list(rows)
    parts = []
    for status in STATUSES:
        sel = [r for r in rows if r.get("status") == status]
        if not sel and status != "ok":
            continue
        text = f"{len(sel)} {status}"
        if status != "ok" and sel:
            why = "; ".join(_reason(r) for r in sel[:limit])
            if len(sel) > limit:
                why += f"; and {len(sel) - limit} more"
            text += f" ({why})"
        parts.append(text)
    other = [r for r in rows if r.get("status") not in STATUSES]
    if other:
        parts.append(f"{len(other)} not run")
    return f"{len(rows)} case{'s' if len(rows) != 1 else ''}: " + ", ".join(parts)


def matrix_exit_status(summary_csv: str | Path) -> int:
    """The exit status of ``regolith matrix``: 0 when every row of ``summary_csv`` is ok,
    1 when a case failed, was invalid or did not run."""
    rows = read_summary_csv(summary_csv)
    return 0 if rows and all(r.get("status") == "ok" for r in rows) else 1


def read_summary_csv(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a summary.csv with numbers as floats and true/false as booleans."""
    out = []
    with Path(path).open("r", encoding="utf-8", newline="") as fh:
        for r in csv.DictReader(fh):
            row: dict[str, Any] = {}
            for k, v in r.items():
                if v == "":
                    row[k] = None
                elif v in ("true", "false"):
                    row[k] = v == "true"
                else:
                    try:
                        row[k] = float(v) if k not in ("case", "soil", "lander", "status", "mode",
                                                        "resolution", "error") else v
                    except ValueError:
                        row[k] = v
            out.append(row)
    return out


# --------------------------------------------------------------------------- the matrix

def _validate_options(workers: Any, backend: str, retries: Any = 0) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"must be an integer >= 1 (got {workers!r})", field="workers")
    if isinstance(retries, bool) or not isinstance(retries, int) or not 0 <= retries <= 100:
        raise ConfigError(f"must be an integer in 0..100 (got {retries!r})", field="retries")
    if backend == "ray":
        if not ray_available():
            raise ConfigError("ray backend not installed (allowed: local; install regolith_sim[cluster] for ray)",
                              field="backend")
    elif backend != "local":
        raise ConfigError(f"unknown backend {backend!r} (allowed: local, ray)", field="backend")
    return int(workers)


def make_executor(backend: str, n_workers: int, n_cases: int, device: str | None = None,
                  resolution: str | None = None, runner: Any = None, options: dict[str, Any] | None = None,
                  retries: int = 1, address: str | None = None, progress: bool = False) -> Executor:
    """The executor of a matrix run: Ray (``backend = "ray"``), the serial runner (one
    worker or one case) or a process pool of ``min(n_workers, n_cases)`` workers, each
    pinned to one device of ``device``."""
    if backend == "ray":
        return RayExecutor(device=device, resolution=resolution, runner=runner, options=options,
                           address=address, retries=retries, num_cpus=n_workers if n_workers > 1 else None)
    if n_workers == 1 or n_cases <= 1:
        dev = None if device is None else assign_devices(1, resolve_devices(device))[0]
        return SerialExecutor(device=dev, resolution=resolution, runner=runner, options=options, retries=retries,
                              progress=progress)
    k = min(n_workers, n_cases)
    devs: list[str | None] = [None] * k if device is None else list(assign_devices(k, resolve_devices(device)))
    return ProcessPoolExecutor(devs, resolution=resolution, runner=runner, options=options)


def run_matrix(cases_dir: str | Path, out_dir: str | Path, resolution: str | None = None, workers: int = 1,
               device: str | None = None, backend: str = "local", address: str | None = None,
               progress: bool = True, *, runner: str | Callable[..., Any] | None = None,
               plots: bool = True, frame_rate: float | None = None, retries: int = 1,
               report: bool = False) -> Path:
    """Run every case of ``cases_dir`` into ``out_dir/<case>/``; return the path of summary.csv.

    ``cases_dir`` is a folder of case files or a matrix file (``kind = "matrix"``), which is
    expanded into ``out_dir/cases/`` first (with ``sweep_design.csv``, see
    :func:`expand_matrix_file`). ``workers`` cases run at once in spawned processes (each
    pinned to one device of ``device``: for ``cuda`` with several GPUs one worker per GPU,
    ``cuda:<i>``). ``backend = "ray"`` runs each case as a Ray task instead
    (:mod:`regolith_sim.study.ray_backend`; ``address``: the cluster, default a local
    instance). ``retries``: further attempts for a case whose worker died or that failed
    with a non-deterministic error (:func:`regolith_sim.study.executor.retryable`), resumed
    from its checkpoint (ray backend and the serial local runner). ``runner``
    (``"module:function"`` or a callable; default ``run_case_file``) runs one case.
    ``resolution``: a name of the MPM cases' terrains' ``resolutions`` (default each
    case's). ``frame_rate`` (VTK frames per simulated second, 0 for none) overrides the
    cases' output setting. ``report``: write the sweep report
    (:func:`regolith_sim.study.sweep.write_report`) and the contact sheet of the end-of-run
    pictures (:func:`regolith_sim.io.render.report_contact_sheet`) after the cases.
    """
    with interrupts.stop_signals():
        interrupts.begin_steps()  # a signal between cases: no further case starts
        summary_csv = _run_matrix(cases_dir, out_dir, resolution, workers, device, backend, address, progress,
                                  runner, plots, frame_rate, retries, report)
        if interrupts.stop_requested():
            raise interrupts.RunInterrupted(interrupts.stop_signal(), out_dir=out_dir, phase="matrix",
                                            resume="run the same regolith matrix command again: finished cases are "
                                                   "skipped, interrupted ones resume from their checkpoints")
    return summary_csv


def _run_matrix(cases_dir, out_dir, resolution, workers, device, backend, address, progress, runner, plots,
                frame_rate, retries, report) -> Path:
    options = {} if frame_rate is None else {"frame_rate": float(frame_rate)}
    n_workers = _validate_options(workers, backend, retries)
    if device is not None and backend == "local":
        resolve_devices(device)  # an unknown or missing device stops the matrix before anything is made
    out = Path(out_dir)
    src = Path(cases_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} is a file (allowed: a folder)", field="out")
    check_output_dir(out, 0, create=False)  # writable (or can be made), before anything is made
    if src.is_file():
        check_output_dir(out, 0)
        src = expand_matrix_file(src, out)
    scan = scan_cases(src)
    if not scan.cases and not scan.invalid:
        raise ConfigError(f"no case files (kind = \"case\") in {src}", field="cases")
    cases = scan.cases
    names = [_case_name(p) for p in cases]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"two case files share the name {dup[0]!r}; names must be unique", field="name",
                          source=str(cases_dir))
    # the settled-block keys, and the check of the resolution against every MPM case's terrain
    keys = {path: soil_block_key(path, resolution) for path in cases}
    out.mkdir(parents=True, exist_ok=True)
    for reason in sorted({r for _, r in scan.skipped}):
        files = [p.name for p, r in scan.skipped if r == reason]
        log.info("skipped %d file%s (%s): %s", len(files), "s" if len(files) > 1 else "", reason,
                 ", ".join(files[:5]) + (f", and {len(files) - 5} more" if len(files) > 5 else ""))

    rows: dict[str, dict[str, Any]] = {}
    todo: list[Task] = []

    def invalid(name: str, path: Path, reason: str) -> None:
        case_out = out / name
        case_out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(case_out / "error.txt", f"ConfigError: {reason}\n")
        atomic_write_json(case_out / RECORD, {"case_file": str(path), "config_hash": None, "status": "invalid",
                                              "error": reason})
        rows[name] = summary_row(name, path, "invalid", None, error=f"ConfigError: {reason}")

    entries = list(zip(cases, names))
    for path, reason in scan.invalid:
        name = path.stem if path.stem not in names else path.name
        entries.append((path, name))
        invalid(name, path, f"{path.name}: {reason}")
    entries.sort(key=lambda e: e[0].name)
    for name, path in zip(list(names), cases):
        case_out = out / name
        try:
            digest = case_hash(path, resolution)
        except ConfigError as exc:
            invalid(name, path, str(exc).replace(str(path), path.name))
            continue
        if _is_finished(case_out, digest):
            rec = read_json(case_out / RECORD) or {}
            rows[name] = summary_row(name, path, "ok", read_json(case_out / "summary.json"),
                                     wall_time_s=rec.get("wall_time_s"))
            continue
        rec = read_json(case_out / RECORD) or {}
        resume = rec.get("status") in ("running", "interrupted") and rec.get("config_hash") == digest
        todo.append(Task(name, path, digest, resume))

    # cases that share a settled soil block run one after the other (the block cache)
    order = execution_order([keys[t.path] for t in todo])
    todo = [todo[i] for i in order]

    summary_csv = out / "summary.csv"

    def flush() -> None:
        write_summary_csv(summary_csv, [rows[n] for n in names if n in rows])

    names = [n for _, n in entries]  # the rows of summary.csv: every case and invalid file, in file order
    bar = tqdm(total=len(cases), initial=len(cases) - len(todo), desc="matrix", unit="case",
               disable=not progress, position=0, leave=True, dynamic_ncols=True)

    def done(name: str, path: Path, result: dict[str, Any]) -> None:
        summary = read_json(out / name / "summary.json") if result["status"] == "ok" else None
        rows[name] = summary_row(name, path, result["status"], summary, wall_time_s=result["wall_time_s"],
                                 error=result["error"])
        flush()
        bar.update(1)

    for task in todo:  # until it has run: listed, so that a stopped matrix shows what is left
        rows[task.name] = summary_row(task.name, task.path, "pending", None, error="not run yet")
    flush()
    executor = make_executor(backend, n_workers, len(todo), device=device, resolution=resolution, runner=runner,
                             options=options, retries=retries, address=address, progress=progress)
    try:
        executor.run(todo, out, done, started=bar.set_postfix_str)
    finally:
        bar.close()
        flush()
    table = [rows[n] for n in names if n in rows]
    log.log(logging.INFO if all(r.get("status") == "ok" for r in table) else logging.WARNING, "%s",
            matrix_tally(table))
    if interrupts.stop_requested():
        return summary_csv

    if plots:
        try:
            plot_matrix_summary(summary_csv, out)
        except Exception as exc:  # the table is the result; a plot problem must not lose it
            log.warning("matrix plots not made: %s: %s", type(exc).__name__, exc)
    if report:
        write_report(out)
        report_contact_sheet(out)  # one end-of-run picture per case, or a warning
    return summary_csv


# --------------------------------------------------------------------------- case generation

def _rebase(value: Any, matrix_dir: Path, dest: Path) -> Any:
    """A path-like string relative to the matrix file, made relative to ``dest``."""
    if not isinstance(value, str) or not (value.endswith(".toml") or "/" in value):
        return value
    p = Path(value)
    if p.is_absolute() or not (matrix_dir / p).is_file():
        return value
    return Path(os.path.relpath((matrix_dir / p).resolve(), dest.resolve())).as_posix()


def _case_for_dest(case: Any, matrix_dir: Path, dest: Path) -> Any:
    """The expanded case with its file references valid from ``dest`` and, with
    ``lander.*`` overrides, pointing at its derived lander file ``<name>.lander.toml``."""
    data = copy.deepcopy(case.data)
    if matrix_dir.resolve() != dest.resolve():
        if "lander" in data:
            data["lander"] = _rebase(data["lander"], matrix_dir, dest)
        terrain = data.get("terrain")
        if isinstance(terrain, dict):
            for key in ("terrain", "soil"):
                if key in terrain:
                    terrain[key] = _rebase(terrain[key], matrix_dir, dest)
    if case.lander_overrides:
        data["lander"] = f"{case.name}.lander.toml"
    return dataclasses.replace(case, data=data)


def write_case_files(matrix_path: str | Path, out_dir: str | Path | None = None, generator: str = "",
                     check: bool = False) -> tuple[list[Path], list[Path]]:
    """Write ``<case name>.toml`` for every case of a matrix file (default: next to it).

    A case with ``lander.*`` overrides also gets ``<case name>.lander.toml``, the lander
    file with the overrides applied, and names it as its lander. Paths in the matrix
    (``lander``, ``terrain.terrain``, ``terrain.soil``) are rewritten relative to
    ``out_dir``. Generated files of an earlier expansion that no longer belong to the
    matrix (same name prefix, generated header) are removed. Returns ``(case files of the
    matrix, files written, changed or removed)``; with ``check=True`` nothing is touched
    and the second list names what would change.
    """
    mp = Path(matrix_path)
    matrix = load_matrix(mp)
    dest = Path(out_dir) if out_dir is not None else mp.parent
    rel = mp.name if mp.parent.resolve() == dest.resolve() else mp.as_posix()
    wanted: dict[Path, str] = {}
    cases: list[Path] = []
    head = f"generated from {rel}" + (f" by {generator}" if generator else "") + "; do not edit by hand"
    for c in matrix.expand():
        doc = lander_document(c, mp)
        if doc is not None:
            wanted[dest / f"{c.name}.lander.toml"] = dumps_toml(
                doc, header=head + f"\nlander of case {c.name}: " +
                ", ".join(f"{k} = {v}" for k, v in c.lander_overrides.items()))
        cases.append(dest / f"{c.name}.toml")
        wanted[dest / f"{c.name}.toml"] = render_case(_case_for_dest(c, mp.parent, dest), matrix_file=rel,
                                                      generator=generator)
    changed: list[Path] = []
    for p, text in wanted.items():
        if not p.is_file() or p.read_text(encoding="utf-8") != text:
            changed.append(p)
            if not check:
                atomic_write_text(p, text)
    prefix = matrix.case_name.split("{", 1)[0]
    if prefix and dest.is_dir():
        for p in sorted(dest.glob(f"{prefix}*.toml")):
            if p not in wanted and p.read_text(encoding="utf-8").startswith("# generated from"):
                changed.append(p)
                if not check:
                    p.unlink()
    return cases, changed


#: the expanded cases of a matrix file run by ``regolith matrix MATRIX.toml``
EXPANDED_DIR = "cases"
DESIGN_CSV = "sweep_design.csv"
DESIGN_JSON = "sweep.json"


def expand_matrix_file(matrix_path: str | Path, out_dir: str | Path) -> Path:
    """Expand a matrix file into ``out_dir/cases/`` (case files and derived lander files)
    and write the design: ``sweep_design.csv`` (one row per case: ``case``, ``index``,
    ``sample`` and the value of every axis and sampled variable) and ``sweep.json`` (the
    matrix name, sampling method, seed and each variable's distribution, the axes).
    Returns the folder of the cases."""
    mp = Path(matrix_path)
    out = Path(out_dir)
    matrix = load_matrix(mp)
    dest = out / EXPANDED_DIR
    dest.mkdir(parents=True, exist_ok=True)
    write_case_files(mp, dest)
    cases = matrix.expand()
    cols = list(cases[0].values) if cases else []
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["case", "index", "sample"] + cols)
    for c in cases:
        w.writerow([c.name, c.index, c.sample] + [_cell(c.values.get(k)) for k in cols])
    atomic_write_text(out / DESIGN_CSV, buf.getvalue())
    sampling = matrix.sampling
    atomic_write_json(out / DESIGN_JSON, {
        "matrix": matrix.name, "matrix_file": str(mp), "cases": len(cases),
        "axes": {k: _jsonable(v) for k, v in matrix.axes.items()},
        "sampling": None if sampling is None else {
            "method": sampling.method, "samples": sampling.samples, "seed": sampling.seed,
            "variables": {k: v.model_dump(exclude_none=True) for k, v in sampling.variables.items()},
        },
    })
    return dest
