"""One run per folder: who owns an output folder, when a run may go into it, and the
record that says whether the run in it is complete.

A run's folder holds its *run files* (:func:`run_files`): the results
(``summary.json``, ``timeseries.csv``, the resolved configuration, every ``*.png``), the
VTK frames (``vtk/``) and pictures (``render/``), the checkpoint, temporary files of
interrupted writes, and its record ``run.json`` (:data:`RUN_RECORD`). Other files (notes,
a matrix's ``matrix_case.json``) are not the run's and are left alone.

``run.json`` holds the case, the mode, a hash of the resolved configuration with the run
settings that change the result (:func:`config_hash`), those settings, the status and
the simulated time reached. It is written when the run starts (``"status": "running"``),
when it stops (``"interrupted"``, ``"failed"``) and — as the very last file, after the
results, plots and frames — when it ends (``"complete"``): a folder whose ``run.json``
does not say ``complete`` holds no finished run (the completion marker the matrix
runner trusts, :func:`is_complete`).

:func:`claim` applies the rules before anything is built:

* a folder without run files (missing, empty, or only other files): the run starts;
* a folder with run files: refused in one line, unless ``overwrite`` (the run files are
  removed first) or ``resume`` (same configuration hash only; an MPM run continues from
  its checkpoint — without one the claim says so and stops; a rigid-ground run, which
  has no checkpoint, starts again from t = 0 and says so; a complete run is left as it
  is).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from regolith_sim._version import __version__
from regolith_sim.config.errors import ConfigError
from regolith_sim.config.resolved import RESOLVED_FILES
from regolith_sim.io.atomic import atomic_write_json

from .checkpoint import CHECKPOINT_FILE

__all__ = ["RUN_RECORD", "RESULT_FILES", "RUN_DIRS", "Claim", "claim", "config_hash", "files_hash", "run_files",
           "clear_run_files", "remove_temporary_files", "read_record", "write_record", "start", "finish", "is_complete",
           "resumable", "describe"]

log = logging.getLogger(__name__)

#: the run's record in its folder (the completion marker once it says "complete")
RUN_RECORD = "run.json"
#: result files of a run (besides every *.png and the folders of RUN_DIRS)
RESULT_FILES = ("summary.json", "timeseries.csv", *RESOLVED_FILES, CHECKPOINT_FILE, RUN_RECORD)
#: folders of a run: VTK frames, pictures of ``regolith render``
RUN_DIRS = ("vtk", "render")
FORMAT = 1


def config_hash(resolved_case: dict[str, Any], **settings: Any) -> str:
    """SHA-256 of the resolved case (with its lander, terrain and soil) and the run
    settings that change the result."""
    text = json.dumps({"case": resolved_case, "settings": settings}, sort_keys=True, default=str,
                      separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def files_hash(texts: dict[str, str], **settings: Any) -> str:
    """:func:`config_hash` of a run's resolved files (``{name: TOML text}``, their comment
    lines left out) and its settings: two runs with the same resolved case, lander,
    terrain and soil have the same hash, whichever files or names they were given by
    (a run of ``config.resolved.toml`` has the hash of the run that wrote it)."""
    body = {name: "\n".join(ln for ln in text.splitlines() if not ln.lstrip().startswith("#"))
            for name, text in sorted(texts.items())}
    return config_hash(body, **settings)


def _is_temporary(p: Path) -> bool:
    """A temporary file of an interrupted atomic write (``.NAME.XXXX.tmp``) or a folder probe."""
    return p.name.startswith(".") and (p.name.endswith(".tmp") or p.name.startswith(".regolith_probe_"))


def run_files(out: str | Path) -> list[Path]:
    """The run files in ``out`` (top level: results, plots, record, checkpoint, temporary
    files; and the folders ``vtk/``, ``render/``), sorted."""
    d = Path(out)
    if not d.is_dir():
        return []
    found = []
    for p in d.iterdir():
        if p.is_dir():
            if p.name in RUN_DIRS:
                found.append(p)
        elif p.name in RESULT_FILES or p.suffix == ".png" or _is_temporary(p):
            found.append(p)
    return sorted(found)


def remove_temporary_files(out: str | Path) -> list[Path]:
    """Remove the temporary files of interrupted writes in ``out`` and its run folders."""
    d = Path(out)
    gone = []
    for folder in [d] + [d / n for n in RUN_DIRS]:
        if not folder.is_dir():
            continue
        for p in folder.iterdir():
            if p.is_file() and _is_temporary(p):
                try:
                    p.unlink()
                    gone.append(p)
                except FileNotFoundError:
                    pass
    return gone


def clear_run_files(out: str | Path) -> list[Path]:
    """Remove every run file of ``out`` (other files stay). Returns what was removed."""
    gone = run_files(out)
    for p in gone:
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    return gone


def read_record(out: str | Path) -> dict[str, Any] | None:
    """The folder's ``run.json`` (None: missing or unreadable)."""
    try:
        data = json.loads((Path(out) / RUN_RECORD).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def write_record(out: str | Path, record: dict[str, Any]) -> Path:
    record = dict(record, format=FORMAT, version=str(__version__), updated=time.strftime("%Y-%m-%dT%H:%M:%S"))
    return atomic_write_json(Path(out) / RUN_RECORD, record)


def is_complete(out: str | Path, digest: str | None = None) -> bool:
    """Whether ``out`` holds a complete run (its ``run.json`` says so), of configuration
    hash ``digest`` if given."""
    rec = read_record(out)
    return rec is not None and rec.get("status") == "complete" and (digest is None or rec.get("config_hash") == digest)


def resumable(out: str | Path) -> bool:
    """Whether ``out`` holds an unfinished run that ``resume`` can continue: an MPM run
    with its checkpoint, or a rigid-ground run (which restarts)."""
    rec = read_record(out)
    if rec is None or rec.get("status") == "complete":
        return False
    return rec.get("mode") != "mpm" or (Path(out) / CHECKPOINT_FILE).is_file()


def describe(rec: dict[str, Any] | None) -> str:
    """A few words on the run a record describes: ``case_07, mpm, interrupted at t = 0.52 s of 1 s``."""
    if rec is None:
        return "no run record"
    status = str(rec.get("status", "?"))
    t, T = rec.get("time_reached_s"), (rec.get("settings") or {}).get("duration")
    when = ""
    if status != "complete" and isinstance(t, (int, float)):
        when = f" at t = {t:.4g} s" + (f" of {T:g} s" if isinstance(T, (int, float)) else "")
    return f"{rec.get('case', '?')}, {rec.get('mode', '?')}, {status}{when}"


def _live_writer(rec: dict[str, Any] | None) -> int | None:
    """The process id of another regolith process of this machine that is still writing
    the run of ``rec`` (status running), else None."""
    if not rec or rec.get("status") != "running" or rec.get("host") != socket.gethostname():
        return None
    pid = rec.get("pid")
    if not isinstance(pid, int) or pid == os.getpid() or pid <= 0:
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:
        return pid
    try:  # a reused process id: only a python process that runs regolith counts
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        if b"regolith" not in cmd:
            return None
    except OSError:
        pass
    return pid


def _differences(a: dict[str, Any], b: dict[str, Any]) -> str:
    keys = sorted(set(a) | set(b))
    diffs = [f"{k} {a.get(k)!r} -> {b.get(k)!r}" for k in keys if a.get(k) != b.get(k)]
    return ", ".join(diffs)


@dataclass
class Claim:
    """What :func:`claim` decided: ``resume`` (continue from the checkpoint), ``complete``
    (a complete run of the same configuration is there: nothing to do), ``restarted``
    (a rigid-ground ``resume`` that starts again), ``created`` (the folder was made now),
    and the record written."""

    out: Path
    resume: bool = False
    complete: bool = False
    restarted: bool = False
    created: bool = False
    record: dict[str, Any] = field(default_factory=dict)
    previous: dict[str, Any] | None = None


def claim(out_dir: str | Path, *, case: str, mode: str, digest: str, settings: dict[str, Any],
          overwrite: bool = False, resume: bool = False, dry_run: bool = False) -> Claim:
    """Decide whether the run of ``case`` (``mode`` rigid | mpm | drop_test | impact, configuration
    hash ``digest``, ``settings`` as recorded) may go into ``out_dir`` (rules in the module
    docstring); refusals are one-line :class:`ConfigError` s naming ``out`` or ``resume``.
    Unless ``dry_run`` (what ``regolith check --out`` does), the folder is then prepared:
    run files removed (``overwrite``, a rigid-ground restart), temporary files of
    interrupted writes removed, and ``run.json`` written with ``"status": "running"``.
    The folder itself is made by the pre-flight check that follows (so that a refused run
    leaves none behind); :attr:`Claim.created` says whether it existed."""
    out = Path(out_dir)
    if overwrite and resume:
        raise ConfigError("--overwrite and --resume exclude each other (allowed: one of them)", field="out")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} is a file (allowed: a folder)", field="out")
    files = run_files(out)
    rec = read_record(out)
    live = _live_writer(rec)
    if live is not None:
        raise ConfigError(f"{out} is being written by a run that is still going ({describe(rec)}, process {live}) "
                          f"(allowed: wait for it, stop it (Ctrl-C, or kill -TERM {live}), or another --out)",
                          field="out")
    result = Claim(out=out, created=not out.exists())
    names = ", ".join(p.name + ("/" if p.is_dir() else "") for p in files[:4]) + (", ..." if len(files) > 4 else "")
    if resume:
        if not files:
            raise ConfigError(f"nothing to resume: {out} holds no run (allowed: run without --resume)",
                              field="resume")
        if rec is None:
            raise ConfigError(f"cannot resume: {out} holds run files ({names}) but no run record ({RUN_RECORD}) "
                              f"(allowed: --overwrite to start afresh)", field="resume")
        if rec.get("config_hash") != digest:
            diff = _differences(rec.get("settings") or {}, settings)
            if rec.get("case") != case:
                diff = f"case {rec.get('case')!r} -> {case!r}" + (f", {diff}" if diff else "")
            raise ConfigError(f"cannot resume: {out} holds a run of another configuration ({describe(rec)}; "
                              f"{diff or 'the resolved case files differ'}) (allowed: the same case and settings as "
                              f"that run, or --overwrite to replace it)", field="resume")
        if rec.get("status") == "complete":
            result.complete = True
            result.record = rec
            return result
        if mode == "mpm":
            if not (out / CHECKPOINT_FILE).is_file():
                raise ConfigError(f"cannot resume: {out} has no checkpoint ({describe(rec)}; a checkpoint is written "
                                  f"when a run is interrupted and every checkpoint interval) (allowed: --overwrite to "
                                  f"start it again from t = 0)", field="resume")
            result.resume = True
        else:
            result.restarted = True
    elif files and not overwrite:
        what = describe(rec) if rec is not None else f"{names}; no run record"
        if rec is not None and rec.get("config_hash") == digest and rec.get("status") == "complete":
            hint = "--overwrite to run it again, or another --out"
            what = f"a complete run of the same configuration: {what}"
        elif rec is not None and rec.get("config_hash") == digest:
            hint = "--resume to continue it, --overwrite to replace it, or another --out"
        else:
            hint = "--overwrite to replace it, or another --out"
        raise ConfigError(f"{out} holds the files of a run ({what}) (allowed: {hint})", field="out")
    if dry_run:
        return result
    if overwrite or result.restarted:
        gone = clear_run_files(out)
        if gone:
            log.info("removed the %d run files of the earlier run in %s", len(gone), out)
    remove_temporary_files(out)
    previous = rec or {}
    record = {"case": case, "mode": mode, "config_hash": digest, "settings": settings, "status": "running",
              "started": time.strftime("%Y-%m-%dT%H:%M:%S"), "pid": os.getpid(), "host": socket.gethostname(),
              "time_reached_s": None,
              "attempts": int(previous.get("attempts", 0)) + 1 if result.resume else 1}
    result.record = record
    result.previous = rec
    return result


def start(c: Claim) -> None:
    """Write the claim's record (``"status": "running"``) into its folder (made by now)."""
    write_record(c.out, c.record)


def finish(out: str | Path, record: dict[str, Any], status: str, time_reached_s: float | None = None,
           **extra: Any) -> dict[str, Any]:
    """Record the end of a run: ``status`` complete | interrupted | failed, the simulated
    time reached; temporary files are removed first, so that ``run.json`` is the last
    file written."""
    remove_temporary_files(out)
    rec = dict(record, status=status, time_reached_s=time_reached_s, finished=time.strftime("%Y-%m-%dT%H:%M:%S"),
               **extra)
    write_record(out, rec)
    return rec
