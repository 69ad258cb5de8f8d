"""Checkpoint/restart of a coupled (MPM) run.

A checkpoint is one file, ``OUT/checkpoint.npz`` (NumPy ``.npz``, uncompressed, written
atomically: a reader finds the previous complete checkpoint or the new one, never half a
file). It holds

* ``__meta__``: JSON text (as bytes) with the format number :data:`FORMAT`, the package
  version, the time it was written, the case name, the run key (SHA-256 of the resolved
  case with its lander, the resolution, frame rate, duration and checkpoint policy:
  :func:`run_key`), the resolved configuration as TOML text, and the loop counters: step,
  simulated time t, time step dt, next output row, frame and checkpoint times, the
  lander's host ``time`` and sub-step count, and the scalar state of the
  :class:`~regolith_sim.touchdown.recorder.Recorder` (maxima, tip-over flags, energy references);
* ``soil.<field>``: every :class:`~regolith_sim.mpm.state.MPMState` field
  (``state.numpy()``: x, v, C, stress, volume, eps_p, visc_stress, volume0, mass, x0,
  mat_id), float32/int32 as on the device;
* ``lander.<field>``: every ``wp.array`` field of the
  :class:`~regolith_sim.lander.dynamics.LanderState` (positions, velocities, strut
  strokes and maxima, energies, output-interval integrals);
* ``grid.reaction``: the static reaction of the absorbing faces captured after settling
  (the only grid array that lives longer than a step);
* ``recorder.rows``: the time-series rows written so far (float64, NaN for empty cells),
  ``recorder.last_v`` and ``recorder.record.<channel>``, the legs' load record so far
  (drained from the device first).

With per-footpad soil patches each patch has its own ``soil_leg<k>.<field>`` arrays and
``grid_leg<k>.reaction``.

The footpad colliders hold nothing that outlives a step (their node boxes are rebuilt
in every step). A coarse-resolution block (~28 k particles) gives a ~4 MB checkpoint.

:class:`CheckpointWriter` writes them in the background: the device arrays are copied
into host buffers kept for the run (pinned for a CUDA device; one device synchronisation),
then a thread writes the file while the run goes on; a checkpoint waits for the one
before it, so at most one is being written.
On the CPU a resumed run repeats the uninterrupted one bit for bit (the kernels run
serially, so even the atomic additions of p2g happen in the same order); on a GPU the
order of atomic additions varies and results agree to float32 round-off.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import warp as wp

from regolith_sim._version import __version__
from regolith_sim.config.errors import ConfigError
from regolith_sim.io.atomic import atomic_open, json_default

__all__ = ["FORMAT", "CHECKPOINT_FILE", "DEFAULT_WALL_INTERVAL", "WALL_COST_FACTOR", "Checkpoint", "run_key",
           "save_checkpoint", "load_checkpoint", "checkpoint_path", "soil_arrays", "restore_soil", "lander_arrays",
           "restore_lander", "recorder_state", "restore_recorder", "checkpoint_bytes", "CheckpointWriter",
           "lander_device_arrays"]

FORMAT = 1
CHECKPOINT_FILE = "checkpoint.npz"
#: s of wall time between checkpoints when neither the case nor the CLI sets a simulated
#: interval: a run loses at most this much work when it is killed, and one shorter than
#: this writes none (write times: docs/scale_out.md)
DEFAULT_WALL_INTERVAL = 120.0
#: the wall-time policy waits at least this many times the last checkpoint's own write
#: time, so that writing checkpoints takes at most 1/WALL_COST_FACTOR of the run
WALL_COST_FACTOR = 20.0
_RECORDER_SKIP = ("model", "placement", "writer", "last_v", "record")


def _version() -> str:
    return str(__version__)


def checkpoint_path(out_dir: str | Path) -> Path:
    return Path(out_dir) / CHECKPOINT_FILE


def run_key(resolved_case: dict[str, Any], **settings: Any) -> str:
    """SHA-256 of the resolved case and the run settings that change the result."""
    text = json.dumps({"case": resolved_case, "settings": settings}, sort_keys=True, default=str,
                      separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def checkpoint_bytes(particles: int, lander_bytes: int = 20_000, grid_cells: int = 0,
                     rows: int = 0, columns: int = 0) -> int:
    """Size estimate of one checkpoint (bytes): 132 B per particle (33 float32/int32
    values), the lander, the absorbing-face reactions (12 B per grid node) and the rows."""
    return 132 * int(particles) + int(lander_bytes) + 12 * int(grid_cells) + 8 * int(rows) * int(columns) + 4096


@dataclass
class Checkpoint:
    """A loaded checkpoint: ``meta`` (dict) and ``arrays`` (name -> ndarray)."""

    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]
    path: Path | None = None

    def group(self, prefix: str) -> dict[str, np.ndarray]:
        p = prefix + "."
        return {k[len(p):]: v for k, v in self.arrays.items() if k.startswith(p)}


def save_checkpoint(path: str | Path, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> Path:
    """Write a checkpoint atomically (format and version stamps are added to ``meta``)."""
    meta = dict(meta, format=FORMAT, version=_version(), written=time.strftime("%Y-%m-%dT%H:%M:%S"))
    blob = json.dumps(meta, allow_nan=True, default=json_default).encode("utf-8")
    with atomic_open(path, "wb") as fh:
        np.savez(fh, __meta__=np.frombuffer(blob, dtype=np.uint8), **arrays)
    return Path(path)


def load_checkpoint(path: str | Path, key: str | None = None) -> Checkpoint:
    """Read a checkpoint; with ``key`` refuse one written for another run configuration.
    Problems (unreadable, other format or version, other configuration) are one-line
    :class:`ConfigError` s naming ``resume``."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(bytes(arrays.pop("__meta__")).decode("utf-8"))
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise ConfigError(f"cannot read the checkpoint {p} ({type(exc).__name__}: {exc})".splitlines()[0]
                          + " (allowed: a checkpoint.npz written by regolith run; remove it to start afresh)",
                          field="resume") from None
    if meta.get("format") != FORMAT or meta.get("version") != _version():
        raise ConfigError(f"the checkpoint {p} was written by version {meta.get('version')} (format "
                          f"{meta.get('format')}); this is {_version()} (format {FORMAT}) (allowed: resume with the "
                          f"version that wrote it, or run without --resume)", field="resume")
    if key is not None and meta.get("run_key") != key:
        raise ConfigError(f"the checkpoint {p} belongs to another configuration (case, lander, resolution, frame "
                          f"rate, duration or checkpoint interval changed) (allowed: the same settings as the "
                          f"interrupted run, or run without --resume)", field="resume")
    return Checkpoint(meta=meta, arrays=arrays, path=p)


# --------------------------------------------------------------------------- state pieces

def soil_arrays(state: Any) -> dict[str, np.ndarray]:
    """``soil.<field>`` arrays of an MPMState (one device-to-host copy per field)."""
    return {f"soil.{k}": v for k, v in state.numpy().items()}


def restore_soil(state: Any, arrays: dict[str, np.ndarray]) -> None:
    """Assign the ``soil`` arrays (without prefix) to an MPMState of the same size."""
    for name in state.field_names:
        if name not in arrays:
            raise ConfigError(f"the checkpoint has no soil field {name!r} (allowed: a complete checkpoint)",
                              field="resume")
        a = arrays[name]
        if a.shape[0] != state.n:
            raise ConfigError(f"the checkpoint has {a.shape[0]} particles, the run {state.n} (allowed: the same "
                              f"terrain and resolution)", field="resume")
        getattr(state, name).assign(a)


def _lander_fields(lstate: Any) -> list[str]:
    return [k for k, v in vars(lstate).items() if isinstance(v, wp.array)]


def lander_arrays(lstate: Any) -> dict[str, np.ndarray]:
    """``lander.<field>`` arrays of every ``wp.array`` field of a LanderState, and its host
    ``time`` as ``lander.__time__``."""
    out = {f"lander.{k}": getattr(lstate, k).numpy() for k in _lander_fields(lstate)}
    out["lander.__time__"] = np.asarray(lstate.time, dtype=np.float64)
    return out


def restore_lander(lstate: Any, arrays: dict[str, np.ndarray]) -> None:
    for k in _lander_fields(lstate):
        if k not in arrays and k.startswith("fb_") and lstate.fb_x.shape[0] == 1:
            continue  # a checkpoint from before free boulders: none here, the placeholder arrays stay
        if k not in arrays:
            raise ConfigError(f"the checkpoint has no lander field {k!r} (allowed: a complete checkpoint)",
                              field="resume")
        getattr(lstate, k).assign(arrays[k])
    lstate.time = np.array(arrays["__time__"], dtype=np.float64)


def recorder_state(rec: Any) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(JSON-able scalars, arrays) of a Recorder: its maxima and flags, the rows so far."""
    scal = {}
    for f in dataclasses.fields(rec):
        if f.name in _RECORDER_SKIP:
            continue
        v = getattr(rec, f.name)
        scal[f.name] = v.tolist() if hasattr(v, "tolist") else v
    arrays = {"recorder.rows": rec.writer.array()}
    if rec.last_v is not None:
        arrays["recorder.last_v"] = np.asarray(rec.last_v, dtype=np.float64)
    if getattr(rec, "record", None) is not None:  # the load record so far (drained first)
        arrays.update({f"recorder.{k}": v for k, v in rec.record.checkpoint_arrays().items()})
    return scal, arrays


def restore_recorder(rec: Any, scalars: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
    for k, v in scalars.items():
        if k in ("min_margin",) and v is None:
            v = math.inf
        setattr(rec, k, v)
    rows = arrays.get("rows")
    if rows is not None:
        if rows.ndim != 2 or rows.shape[1] != len(rec.writer.columns):
            raise ConfigError(f"the checkpoint's time series has {rows.shape[-1]} columns, the run "
                              f"{len(rec.writer.columns)} (allowed: the same lander)", field="resume")
        rec.writer.rows = [[None if not math.isfinite(x) and math.isnan(x) else float(x) for x in r]
                           for r in rows.tolist()]
    rec.last_v = np.array(arrays["last_v"], dtype=np.float64) if "last_v" in arrays else None
    if getattr(rec, "record", None) is not None:
        rec.record.restore(arrays)



def lander_device_arrays(lstate: Any) -> dict[str, wp.array]:
    """``lander.<field>`` device arrays of every ``wp.array`` field of a LanderState."""
    return {f"lander.{k}": getattr(lstate, k) for k in _lander_fields(lstate)}


class CheckpointWriter:
    """Checkpoints of one run written in the background (see the module text).

    :meth:`save` copies the device arrays into this writer's host buffers and starts a
    thread that writes ``path`` atomically (:func:`save_checkpoint`); it returns the
    seconds the caller spent (waiting for the previous write included). :meth:`wait`
    joins the thread (and raises what it raised); :meth:`close` too. ``background=False``
    writes in the caller's thread."""

    def __init__(self, path: str | Path, background: bool = True):
        self.path = Path(path)
        self.background = bool(background)
        self._buffers: dict[str, Any] = {}
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self.write_s = 0.0  # s the last file write took (in its thread)
        self.count = 0

    def _buffer(self, name: str, src: wp.array) -> Any:
        b = self._buffers.get(name)
        if b is None or b.shape != src.shape or b.dtype != src.dtype:
            b = self._buffers[name] = wp.empty(src.shape, dtype=src.dtype, device="cpu", pinned=src.device.is_cuda)
        return b

    def save(self, meta: dict[str, Any], device_arrays: dict[str, wp.array],
             host_arrays: dict[str, np.ndarray] | None = None) -> float:
        t0 = time.perf_counter()
        self.wait()
        cuda = set()
        arrays: dict[str, np.ndarray] = {}
        for name, src in device_arrays.items():
            dst = self._buffer(name, src)
            wp.copy(dst, src)
            if src.device.is_cuda:
                cuda.add(src.device)
            arrays[name] = dst.numpy()
        for d in cuda:
            wp.synchronize_device(d)
        arrays.update(host_arrays or {})
        if self.background:
            self._thread = threading.Thread(target=self._write, args=(meta, arrays), name="checkpoint-writer")
            self._thread.start()
        else:
            self._write(meta, arrays)
            self.wait()
        self.count += 1
        return time.perf_counter() - t0

    def _write(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        t0 = time.perf_counter()
        try:
            save_checkpoint(self.path, meta, arrays)
        except BaseException as exc:  # noqa: BLE001 - handed to the caller by wait()
            self._error = exc
        self.write_s = time.perf_counter() - t0

    def wait(self) -> float:
        """Join the background write; returns the seconds waited."""
        t0 = time.perf_counter()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._error is not None:
            err, self._error = self._error, None
            raise err
        return time.perf_counter() - t0

    def close(self) -> None:
        self.wait()
