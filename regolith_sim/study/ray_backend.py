"""Ray backend of the matrix runner (``regolith matrix ... --backend ray [--address ADDR]``).

Each case is one Ray task. It asks for one GPU when the cluster has GPUs (the task then
runs on ``cuda:0`` of the GPU Ray gave it: Ray sets ``CUDA_VISIBLE_DEVICES``), otherwise
one CPU. The task runs the same function as the local executors
(:func:`regolith_sim.study.executor.run_one`), so a case's folder holds the same files with
the same content whichever backend ran it.

* **Cluster.** ``address=None`` starts a local Ray instance (``num_cpus`` as given, all
  cores otherwise) and shuts it down at the end; ``address="auto"`` or
  ``"ray://host:10001"`` joins a running cluster. If Ray is already initialised in the
  calling process (e.g. ``ray.init(num_cpus=2)`` in a test), that instance is used and
  left running.
* **Files.** The task writes into the case's output folder as the local backend does
  (a shared file system makes the VTK frames visible to the driver). It also sends the
  small result files back (``summary.json``, ``timeseries.csv``, ``config.resolved.toml``,
  ``matrix_case.json``, ``error.txt``, the PNG plots) and the driver writes any of them that
  it does not see with the same content, so ``summary.csv`` is complete even when the
  workers' disks are not shared. The case file (and its derived lander file) travel
  with the task for the same reason.
* **Retries.** A case whose worker process died (killed, out of memory, node lost: a
  ``RayError`` from ``ray.get``) or that failed with a non-deterministic exception
  (:func:`regolith_sim.study.executor.retryable`) is submitted again, up to ``retries`` more
  times, with ``resume=True`` (it continues from its last checkpoint). A case that still
  fails is recorded as failed (``matrix_case.json``, ``error.txt``, its row of
  ``summary.csv``); the other cases are not affected. Ray's own task retries are off
  (``max_retries=0``) so that every attempt is counted here.

Ray is optional (``pip install regolith_sim[cluster]``): it is imported where a Ray run
starts, never when this module is.
"""

from __future__ import annotations

import importlib.util
import os
import socket
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import warp as wp

from regolith_sim.config.errors import ConfigError
from regolith_sim.io.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text

from .executor import RECORD, Task, retryable, run_one

__all__ = ["ray_available", "run_cases_ray", "task_resources", "RESULT_FILES", "RayExecutor"]

#: files of a case folder sent back to the driver (besides the PNG plots)
RESULT_FILES = ("summary.json", "timeseries.csv", "config.resolved.toml", "lander.resolved.toml",
                "terrain.resolved.toml", "matrix_case.json", "error.txt")
#: the run's record, sent back and written last (the completion marker the matrix trusts)
RECORD_FILE = "run.json"
#: most bytes of result files one task sends back
MAX_RESULT_BYTES = 64 * 2**20


def ray_available() -> bool:
    """Whether the ``ray`` package can be imported (``pip install regolith_sim[cluster]``)."""
    return importlib.util.find_spec("ray") is not None


def task_resources(device: str | None, cluster_gpus: float) -> tuple[dict[str, float], str | None]:
    """Ray resources of one case task and the device the case runs on.

    ``device`` None: one GPU (``cuda:0`` in the task) when the cluster has GPUs, else one
    CPU with the case's own device setting; ``"cpu"``: one CPU; ``"cuda"``/``"cuda:<i>"``:
    one GPU (an error when the cluster has none).

    >>> task_resources(None, 0)
    ({'num_cpus': 1, 'num_gpus': 0}, None)
    >>> task_resources(None, 4)
    ({'num_cpus': 1, 'num_gpus': 1}, 'cuda')
    """
    if device is not None and str(device).startswith("cuda"):
        if cluster_gpus < 1:
            raise ConfigError("the Ray cluster has no GPU (allowed: --device cpu, or a cluster with GPUs)",
                              field="device")
        return {"num_cpus": 1, "num_gpus": 1}, "cuda"
    if device is None and cluster_gpus >= 1:
        return {"num_cpus": 1, "num_gpus": 1}, "cuda"
    if device not in (None, "cpu"):
        raise ConfigError(f"unknown device {device!r} for the ray backend (allowed: cpu, cuda)", field="device")
    return {"num_cpus": 1, "num_gpus": 0}, device


def _collect(case_out: Path) -> dict[str, bytes]:
    files: dict[str, bytes] = {}
    total = 0
    names = list(RESULT_FILES) + sorted(p.name for p in case_out.glob("*.png")) + [RECORD_FILE]
    for name in names:
        p = case_out / name
        if p.is_file():
            data = p.read_bytes()
            total += len(data)
            if total > MAX_RESULT_BYTES:
                break
            files[name] = data
    return files


def _case_task(case_path: str, inputs: dict[str, str], case_out: str, digest: str, device: str | None,
               resolution: str | None, resume: bool, runner: Any, options: dict[str, Any]) -> dict[str, Any]:
    """Body of one Ray task: run the case with the local backend's function, return its
    result with the small result files."""
    wp.config.quiet = os.environ.get("REGOLITH_VERBOSE", "") == ""
    path = Path(case_path)
    if not path.is_file():  # the driver's disk is not shared: materialise the inputs here
        tmp = Path(tempfile.mkdtemp(prefix="regolith_case_"))
        for name, text in inputs.items():
            atomic_write_text(tmp / name, text)
        path = tmp / path.name
    dev = "cuda:0" if device == "cuda" else device
    result = run_one(str(path), case_out, digest, dev, resolution, False, resume, runner, options)
    result["files"] = _collect(Path(case_out))
    result["host"] = socket.gethostname()
    return result


def _inputs(case_path: Path) -> dict[str, str]:
    out = {case_path.name: case_path.read_text(encoding="utf-8")}
    derived = case_path.with_name(case_path.stem + ".lander.toml")
    if derived.is_file():
        out[derived.name] = derived.read_text(encoding="utf-8")
    return out


def _write_back(case_out: Path, files: dict[str, bytes]) -> None:
    case_out.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        p = case_out / name
        try:
            if p.is_file() and p.read_bytes() == data:
                continue
        except OSError:
            pass
        atomic_write_bytes(p, data)


def _record_crash(case_out: Path, case_path: Path, digest: str, error: str, attempts: int) -> None:
    case_out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(case_out / "error.txt", error + "\n")
    atomic_write_json(case_out / RECORD, {
        "case_file": str(case_path), "config_hash": digest, "status": "failed", "error": error,
        "attempts": attempts, "finished": time.strftime("%Y-%m-%dT%H:%M:%S")})


def run_cases_ray(todo: Sequence[tuple[str, Path, str, bool]], out: Path,
                  done: Callable[[str, Path, dict[str, Any]], None], device: str | None = None,
                  resolution: str | None = None, runner: Any = None, options: dict[str, Any] | None = None,
                  address: str | None = None, retries: int = 1, num_cpus: int | None = None) -> None:
    """Run the cases ``todo`` (name, case file, config hash, resume) as Ray tasks.

    ``done(name, case_path, result)`` is called in the driver as each case finishes (after
    its last attempt); ``result`` has ``status``, ``error``, ``wall_time_s``,
    ``attempts`` and ``host``."""
    import ray  # optional (the cluster extra)

    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                  "logging_level": "warning", "configure_logging": True}
        if address is None:
            if num_cpus is not None:
                kwargs["num_cpus"] = int(num_cpus)
        else:
            kwargs["address"] = address
        try:
            ray.init(**kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ConfigError(f"cannot connect to the Ray cluster {address!r}: {exc}".splitlines()[0]
                              + " (allowed: auto, host:port or ray://host:port of a running cluster)",
                              field="address") from None
        started = True
    try:
        gpus = float(ray.cluster_resources().get("GPU", 0.0))
        resources, task_device = task_resources(device, gpus)
        remote = ray.remote(_case_task).options(max_retries=0, **resources)
        opts = dict(options or {})
        pending: dict[Any, tuple[str, Path, str, int]] = {}

        def submit(name: str, path: Path, digest: str, resume: bool, attempt: int) -> None:
            ref = remote.remote(str(path.resolve()), _inputs(path), str((out / name).resolve()), digest,
                                task_device, resolution, resume, runner, opts)
            pending[ref] = (name, path, digest, attempt)

        for name, path, digest, resume in todo:
            submit(name, path, digest, resume, 0)
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                ref = ready[0]
                name, path, digest, attempt = pending.pop(ref)
                crashed = False
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    crashed = True
                    first = (str(exc).strip().splitlines() or [""])[0]
                    result = {"status": "failed", "error": f"worker died ({type(exc).__name__}): {first}"[:500],
                              "error_type": type(exc).__name__, "wall_time_s": None}
                files = result.pop("files", None)
                if files:
                    _write_back(out / name, files)
                result["attempts"] = attempt + 1
                if retryable(result) and attempt < retries:
                    submit(name, path, digest, True, attempt + 1)
                    continue
                if crashed:
                    _record_crash(out / name, path, digest, result["error"], attempt + 1)
                done(name, path, result)
        except KeyboardInterrupt:
            for ref in list(pending):
                ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()



class RayExecutor:
    """The executor (:class:`regolith_sim.study.executor.Executor`) of
    :func:`run_cases_ray`: each case a Ray task on the cluster at ``address`` (None: a
    local instance of ``num_cpus`` CPUs)."""

    def __init__(self, device: str | None = None, resolution: str | None = None, runner: Any = None,
                 options: dict[str, Any] | None = None, address: str | None = None, retries: int = 1,
                 num_cpus: int | None = None):
        self.device, self.resolution, self.runner, self.options = device, resolution, runner, dict(options or {})
        self.address, self.retries, self.num_cpus = address, int(retries), num_cpus

    def run(self, todo: Sequence[Task], out: Path, done: Callable[[str, Path, dict[str, Any]], None],
            started: Callable[[str], None] | None = None) -> None:
        run_cases_ray([tuple(t) for t in todo], out, done, device=self.device, resolution=self.resolution,
                      runner=self.runner, options=self.options, address=self.address, retries=self.retries,
                      num_cpus=self.num_cpus)
