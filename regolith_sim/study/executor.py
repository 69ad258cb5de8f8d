"""Running the cases of a matrix: one case into its folder (:func:`run_one`) and the
executors that run many of them.

An executor has one method, ``run(todo, out, done, started=None)``: it runs every
:class:`Task` of ``todo`` into ``out/<name>/`` with :func:`run_one` and calls
``done(name, case_path, result)`` in the calling process as each case finishes (after its
last attempt) and ``started(name)`` (if given) as a case starts, where the executor knows
it. ``result`` has ``status`` (``ok``, ``failed`` or ``interrupted``), ``error``,
``error_type`` and ``wall_time_s``. Implementations: :class:`SerialExecutor` and
:class:`ProcessPoolExecutor` here, :class:`regolith_sim.study.ray_backend.RayExecutor` on a
Ray cluster.

Interruptions (SIGINT/SIGTERM, :mod:`regolith_sim.touchdown.interrupts`): the running
cases stop at the end of their current step (their rows, partial summaries and
checkpoints are kept; status ``interrupted``), no further case starts, and the executor
returns; the matrix then stops with the signal's exit status. The serial executor runs
the cases in this process; the process pool's workers run in their own process group
(a Ctrl-C in the terminal reaches the main process only) and the main process passes
the signal on to each of them once.

A case's folder is prepared by :func:`run_one`: without ``resume`` (or where nothing can
be resumed) the run files of an earlier attempt are removed
(:func:`regolith_sim.touchdown.run_folder.clear_run_files`); a run that returns without
writing the completion marker (a custom runner) gets it written after its
``summary.json`` (:func:`regolith_sim.touchdown.run_folder.is_complete`).
"""

from __future__ import annotations

import concurrent.futures
import importlib
import json
import multiprocessing
import os
import queue as queue_mod
import signal
import time
import traceback
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, Callable, NamedTuple, Protocol, Sequence

from regolith_sim.console import configure_logging, init_warp
from regolith_sim.io.atomic import atomic_write_json, atomic_write_text
from regolith_sim.touchdown import interrupts
from regolith_sim.touchdown import run_folder

__all__ = ["RECORD", "DEFAULT_RUNNER", "DETERMINISTIC_ERRORS", "Task", "Executor", "run_one", "retryable", "load_runner",
           "read_json", "SerialExecutor", "ProcessPoolExecutor"]

DEFAULT_RUNNER = "regolith_sim.touchdown.run:run_case_file"
#: the matrix's record of a case in its folder: config hash, status, wall time, error
RECORD = "matrix_case.json"
#: exceptions of a case that another attempt would only repeat (bad input, unstable numerics)
DETERMINISTIC_ERRORS = ("ConfigError", "SimulationError", "ValidationError")

Done = Callable[[str, Path, dict[str, Any]], None]


class Task(NamedTuple):
    """One case to run: its name (output folder), case file, config hash and whether to
    resume it from its checkpoint."""

    name: str
    path: Path
    digest: str
    resume: bool


class Executor(Protocol):
    def run(self, todo: Sequence[Task], out: Path, done: Done,
            started: Callable[[str], None] | None = None) -> None: ...


def read_json(path: Path) -> dict[str, Any] | None:
    """A JSON object from ``path``; None when it is missing, unreadable or not an object."""
    try:
        with path.open("r", encoding="utf-8") as fh:
            data = json.load(fh)
        return data if isinstance(data, dict) else None
    except (OSError, ValueError):
        return None


def load_runner(runner: str | Callable[..., Any] | None) -> Callable[..., Any]:
    """The function that runs one case: a callable, ``"module:function"``, or the default
    :func:`regolith_sim.touchdown.run.run_case_file`."""
    if callable(runner):
        return runner
    module, _, name = (runner or DEFAULT_RUNNER).partition(":")
    return getattr(importlib.import_module(module), name)


def run_one(case_path: str, case_out: str, digest: str, device: str | None, resolution: str | None,
            progress: bool, resume: bool, runner: str | Callable[..., Any] | None,
            options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run one case into ``case_out`` and record it there (:data:`RECORD`, ``error.txt`` of
    a failed case); never raises for a failing or interrupted case (status ``failed`` /
    ``interrupted``). ``resume`` continues the case's unfinished run where
    :func:`~regolith_sim.touchdown.run_folder.resumable`; otherwise the run files of an
    earlier attempt are removed first."""
    out = Path(case_out)
    out.mkdir(parents=True, exist_ok=True)
    dev = device if device is not None else _WORKER_DEVICE
    (out / "error.txt").unlink(missing_ok=True)
    resume = bool(resume) and run_folder.resumable(out)
    if not resume:
        run_folder.clear_run_files(out)
    record = {"case_file": case_path, "config_hash": digest, "status": "running", "device": dev,
              "resolution": resolution, "started": time.strftime("%Y-%m-%dT%H:%M:%S"), "resumed": resume}
    atomic_write_json(out / RECORD, record)
    t0 = time.perf_counter()
    try:
        fn = load_runner(runner)
        fn(case_path, str(out), device=dev, resolution=resolution, resume=resume, progress=progress,
           **(options or {}))
        status, error, etype = "ok", "", ""
        summary = read_json(out / "summary.json")
        if summary is None:
            status, error = "failed", "the run finished without writing summary.json"
            atomic_write_text(out / "error.txt", error + "\n")
        elif not run_folder.is_complete(out):  # a runner that does not keep the run record
            run_folder.write_record(out, {"case": summary.get("case"), "mode": summary.get("mode"),
                                          "config_hash": digest, "status": "complete",
                                          "time_reached_s": summary.get("simulated_s")})
    except interrupts.RunInterrupted as exc:  # the run kept its rows and checkpoint; the matrix stops
        status, etype = "interrupted", "RunInterrupted"
        error = str(exc).split("; ")[0]
    except Exception as exc:  # a failing case is recorded; the matrix goes on
        status, etype = "failed", type(exc).__name__
        error = f"{type(exc).__name__}: {exc}".splitlines()[0] if str(exc) else type(exc).__name__
        atomic_write_text(out / "error.txt", "".join(traceback.format_exception(exc)))
    wall = time.perf_counter() - t0
    record.update(status=status, error=error, wall_time_s=wall, finished=time.strftime("%Y-%m-%dT%H:%M:%S"))
    atomic_write_json(out / RECORD, record)
    return {"case_out": str(out), "status": status, "error": error, "error_type": etype, "wall_time_s": wall}


def retryable(result: dict[str, Any]) -> bool:
    """Whether a failed case is worth another attempt: its worker died, or it raised
    something other than :data:`DETERMINISTIC_ERRORS` (e.g. out of device memory). An
    interrupted case is not retried (the matrix stops)."""
    return (result.get("status") not in ("ok", "interrupted")
            and result.get("error_type", "") not in DETERMINISTIC_ERRORS)


class SerialExecutor:
    """The cases one after the other in this process on ``device`` (None: each case's own),
    each tried up to ``retries`` more times while :func:`retryable` (resumed)."""

    def __init__(self, device: str | None = None, resolution: str | None = None, runner: Any = None,
                 options: dict[str, Any] | None = None, retries: int = 1, progress: bool = False):
        self.device, self.resolution, self.runner = device, resolution, runner
        self.options, self.retries, self.progress = dict(options or {}), int(retries), bool(progress)

    def run(self, todo: Sequence[Task], out: Path, done: Done, started: Callable[[str], None] | None = None) -> None:
        for task in todo:
            if interrupts.stop_requested():
                return
            if started is not None:
                started(task.name)
            for attempt in range(self.retries + 1):
                result = run_one(str(task.path), str(out / task.name), task.digest, self.device, self.resolution,
                                 self.progress, task.resume or attempt > 0, self.runner, self.options)
                if not retryable(result) or interrupts.stop_requested():
                    break
            done(task.name, task.path, result)


_WORKER_DEVICE: str | None = None


def _init_worker(device_queue: Any, pid_queue: Any = None) -> None:
    """A pool worker: its device; its own process group (a Ctrl-C in the terminal reaches
    the main process, which passes it on once); quiet Warp and the package's log lines."""
    global _WORKER_DEVICE
    _WORKER_DEVICE = device_queue.get()
    try:
        os.setpgid(0, 0)
    except OSError:
        pass
    if pid_queue is not None:
        pid_queue.put(os.getpid())
    configure_logging(0)
    init_warp(0)


class ProcessPoolExecutor:
    """The cases in spawned worker processes, one per entry of ``devices`` (each worker
    pinned to its device; None: the cases' own). A worker that dies fails its case."""

    def __init__(self, devices: Sequence[str | None], resolution: str | None = None, runner: Any = None,
                 options: dict[str, Any] | None = None):
        if not devices:
            raise ValueError("ProcessPoolExecutor.devices: none (allowed: one or more)")
        self.devices = list(devices)
        self.resolution, self.options = resolution, dict(options or {})
        # a spawned worker finds the runner by name
        self.runner = f"{runner.__module__}:{runner.__qualname__}" if callable(runner) else runner

    def run(self, todo: Sequence[Task], out: Path, done: Done, started: Callable[[str], None] | None = None) -> None:
        ctx = multiprocessing.get_context("spawn")
        queue = ctx.Queue()
        pids = ctx.Queue()
        for d in self.devices:
            queue.put(d)
        workers: set[int] = set()
        forwarded = False
        with concurrent.futures.ProcessPoolExecutor(max_workers=len(self.devices), mp_context=ctx,
                                                    initializer=_init_worker, initargs=(queue, pids)) as pool:
            futures = {pool.submit(run_one, str(t.path), str(out / t.name), t.digest, None, self.resolution, False,
                                   t.resume, self.runner, self.options): t for t in todo}
            pending = set(futures)
            try:
                while pending:
                    finished, pending = concurrent.futures.wait(pending, timeout=0.25,
                                                                return_when=concurrent.futures.FIRST_COMPLETED)
                    for fut in finished:
                        task = futures[fut]
                        if fut.cancelled():
                            continue
                        try:
                            result = fut.result()
                        except BrokenProcessPool as exc:
                            result = {"status": "failed", "error": f"worker process died: {exc}",
                                      "wall_time_s": None}
                        done(task.name, task.path, result)
                    if interrupts.stop_requested() and not forwarded:
                        forwarded = True
                        pending = {f for f in pending if not f.cancel()}  # those not started stay unrun
                        workers |= _drain(pids)
                        for pid in workers:  # the running cases stop at the end of their step
                            try:
                                os.kill(pid, interrupts.stop_signal() or signal.SIGINT)
                            except OSError:
                                pass
            except BaseException:
                for f in futures:
                    f.cancel()
                raise


def _drain(q: Any) -> set[int]:
    out: set[int] = set()
    while True:
        try:
            out.add(int(q.get_nowait()))
        except (queue_mod.Empty, OSError, ValueError):
            return out
