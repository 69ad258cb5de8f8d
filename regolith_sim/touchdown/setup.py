"""What an MPM case runs on, resolved once: the terrain file, the terrain with the case's
slope, the soil, the resolution and its cell size (:func:`resolve_mpm`); and the cache
of settled soil blocks (:class:`SettledBlocks`), so that cases on the same block settle
it once: in memory for the cases of one process (host copies, no second device copy of a
block) and on disk across processes and re-runs (:func:`block_cache_dir`).

Everything downstream (``regolith check``, the pre-flight size estimate, the soil block,
the checkpoint key, the summary, the matrix's execution order) takes the resolution and
cell size from an :class:`MPMSetup`; nothing re-defaults them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import threading
import warnings
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import warp as wp

from regolith_sim._version import __version__
from regolith_sim.config.errors import ConfigError
from regolith_sim.config.soil import Soil, load_soil
from regolith_sim.config.terrain import Terrain, load_terrain, terrain_path
from regolith_sim.io.atomic import atomic_open
from regolith_sim.mpm.geostatic import SettleResult

from .soil_block import settle_block

__all__ = ["MPMSetup", "resolve_mpm", "settled_block_key", "SettledBlocks", "SETTLED_BLOCKS",
           "SETTLED_CACHE_SIZE", "BLOCK_CACHE_ENV", "BLOCK_CACHE_FORMAT", "block_cache_dir"]

log = logging.getLogger(__name__)

#: settled soil blocks kept in memory (host copies) for the next case of a matrix run
#: with the same terrain, soil, slope, resolution and gravity (the 21 paper cases use 9)
SETTLED_CACHE_SIZE = 3
#: environment variable naming the folder of the settled-block files (``off``: none)
BLOCK_CACHE_ENV = "REGOLITH_BLOCK_CACHE"
#: format of a settled-block file; part of its key, so a changed settling never reads an old file
BLOCK_CACHE_FORMAT = 1
#: the fields a settled block differs in from a freshly seeded one (settling ends with
#: velocities, affine matrices, plastic strain and bulk-viscosity stress at zero and the
#: reference positions at the settled ones)
_SETTLED_FIELDS = ("x", "stress", "volume")


def block_cache_dir() -> Path | None:
    """Folder of the settled-block files: ``$REGOLITH_BLOCK_CACHE`` (``off``, ``0`` or
    empty: no disk cache), else ``$XDG_CACHE_HOME/regolith_sim/settled_blocks`` (default
    ``~/.cache/...``)."""
    v = os.environ.get(BLOCK_CACHE_ENV)
    if v is not None:
        if v.strip().lower() in ("", "0", "off", "none", "false", "no"):
            return None
        return Path(v).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "regolith_sim" / "settled_blocks"


@dataclass(frozen=True)
class MPMSetup:
    """The resolved inputs of an MPM case."""

    terrain_file: Path
    """the terrain file the case names (a path, or a built-in terrain)."""
    terrain: Terrain
    """the terrain with the case's slope (cell size as the file declares it)."""
    soil: Soil
    """the case's soil (file units; :meth:`Soil.si` for SI)."""
    resolution: str
    """name of the resolution: the caller's, else the case's ``terrain.resolution``."""
    cell_size_m: float
    """cell size of that resolution (m)."""
    gravity: float
    """magnitude of gravity (m/s²), the case's."""

    @property
    def block_key(self) -> str:
        """What makes two cases start from the same settled soil block: the terrain file,
        the terrain with the case's slope, the soil, the resolution, gravity."""
        return json.dumps([str(self.terrain_file.resolve()), self.terrain.resolved(), self.soil.resolved(),
                           self.resolution, float(self.gravity)], sort_keys=True, default=str)


def resolve_mpm(case: Any, resolution: str | None = None) -> MPMSetup:
    """Resolve the terrain, soil and resolution of an MPM case (``resolution``: a name of
    the terrain's ``resolutions``; default the case's). Bad values are one-line
    ConfigErrors naming the file and the field."""
    tc = case.terrain
    tpath = terrain_path(tc.terrain, case.source)
    terrain = load_terrain(tpath).with_overrides(slope_deg=float(tc.slope_deg))
    soil = load_soil(tc.soil, source=case.source, prefix="terrain.soil")
    res = resolution or tc.resolution
    if res not in terrain.resolutions:
        raise ConfigError(f"unknown resolution {res!r} (allowed: {', '.join(terrain.resolutions)})",
                          field="terrain.resolution", source=case.source)
    terrain.check_grid(res, source=str(tpath))
    return MPMSetup(terrain_file=tpath, terrain=terrain, soil=soil, resolution=res,
                    cell_size_m=terrain.cell_size_for(res), gravity=float(case.gravity))


def settled_block_key(case: Any, resolution: str | None = None) -> str:
    """The settled-block key (:attr:`MPMSetup.block_key`) of an MPM case: the key of the
    block cache, which the matrix runner also uses to run such cases one after the other."""
    return resolve_mpm(case, resolution).block_key


class SettledBlocks:
    """Settled soil blocks, found by their :attr:`MPMSetup.block_key` and device.

    In memory: host copies (pinned for a CUDA device) of the fields settling changes,
    ``size`` blocks at most, the least recently used dropped first. On disk (``cache_dir``,
    default :func:`block_cache_dir`; ``None``: none): one ``.npz`` file per block, named by
    the SHA-256 of its key (block key, device kind, the settling and solver settings, the
    package and Warp versions), written atomically in a background thread; an unreadable
    or mismatched file is ignored with a warning (and replaced)."""

    def __init__(self, size: int = SETTLED_CACHE_SIZE, cache_dir: str | Path | None | bool = True):
        self.size = int(size)
        self._blocks: OrderedDict = OrderedDict()
        self._cache_dir = cache_dir
        self._writers: list[threading.Thread] = []
        self.hits = {"memory": 0, "disk": 0, "settled": 0}

    @property
    def cache_dir(self) -> Path | None:
        d = self._cache_dir
        if d is True:
            return block_cache_dir()
        if d is False or d is None:
            return None
        return Path(d)

    def keys(self) -> list[tuple[str, str]]:
        return list(self._blocks)

    def clear(self) -> None:
        self._blocks.clear()

    def __len__(self) -> int:
        return len(self._blocks)

    def wait(self) -> None:
        """Wait for the background writes of block files."""
        for t in self._writers:
            t.join()
        self._writers = []

    @staticmethod
    def file_key(setup: "MPMSetup", device: str, solver: Any, info: dict[str, Any]) -> str:
        """The text whose hash names a block's file."""
        kind = "cuda" if str(device).startswith("cuda") else "cpu"
        settle = {k: v for k, v in info["settle"].items()}
        faces = sorted((f, repr(bc)) for f, bc in solver.model.boundaries.items())
        return json.dumps([BLOCK_CACHE_FORMAT, setup.block_key, kind, settle, dataclasses.asdict(solver.config),
                           faces, float(solver.model.h), int(info["particles"]), str(__version__), wp.__version__],
                          sort_keys=True, default=str)

    def _path(self, text: str) -> Path | None:
        d = self.cache_dir
        if d is None:
            return None
        return d / (hashlib.sha256(text.encode("utf-8")).hexdigest()[:40] + ".npz")

    def settled(self, setup: MPMSetup, device: str, solver: Any, state: Any, info: dict[str, Any],
                progress: bool = False) -> tuple[Any, Any]:
        """The settled block of ``setup`` in ``state`` (a fresh block of the same size):
        copied from the cache (memory, else disk), else settled (:func:`settle_block`) and
        kept. Absorbing faces then get their static reaction. Returns
        ``(state, SettleResult | None)``."""
        key = (setup.block_key, str(device))
        absorbing = solver.model.has_absorbing
        hit = self._blocks.get(key)
        if hit is not None and hit[0]["x"].shape[0] == state.n:
            _restore(state, hit[0])
            self._blocks.move_to_end(key)
            self.hits["memory"] += 1
            if absorbing:
                solver.capture_boundary_reactions(state)
            return state, hit[1]
        text = self.file_key(setup, device, solver, info)
        path = self._path(text)
        loaded = _read_block(path, text, state.n) if path is not None else None
        if loaded is not None:
            host, st = loaded
            host = _to_host(host, state.device)
            _restore(state, host)
            self._keep(key, host, st)
            self.hits["disk"] += 1
            if absorbing:
                solver.capture_boundary_reactions(state)
            return state, st
        state, st = settle_block(solver, state, info, progress=progress)
        if st is None and absorbing:  # settling disabled: the faces still get their static reaction
            solver.capture_boundary_reactions(state)
        host = _host_copy(state)
        self._keep(key, host, st)
        self.hits["settled"] += 1
        if path is not None and st is not None:
            t = threading.Thread(target=_write_block, args=(path, text, host, st), name="settled-block-writer")
            t.start()
            self._writers.append(t)
        return state, st

    def _keep(self, key, host, st) -> None:
        self._blocks[key] = (host, st)
        self._blocks.move_to_end(key)
        while len(self._blocks) > self.size:
            self._blocks.popitem(last=False)


def _host_copy(state: Any) -> dict[str, Any]:
    """Host copies (wp arrays on the CPU, pinned for a CUDA state) of the settled fields."""
    pinned = state.device.is_cuda
    out = {}
    for name in _SETTLED_FIELDS:
        src = getattr(state, name)
        dst = wp.empty(src.shape, dtype=src.dtype, device="cpu", pinned=pinned)
        wp.copy(dst, src)
        out[name] = dst
    if pinned:
        wp.synchronize_device(state.device)
    return out


def _to_host(arrays: dict[str, np.ndarray], device: Any) -> dict[str, Any]:
    pinned = wp.get_device(device).is_cuda
    dtypes = {"x": wp.vec3, "stress": wp.mat33, "volume": wp.float32}
    return {k: wp.array(v, dtype=dtypes[k], device="cpu", pinned=pinned) for k, v in arrays.items()}


def _restore(state: Any, host: dict[str, Any]) -> None:
    """The settled block in ``state``: its fields copied in, the reference positions at
    them, velocities, affine matrices, plastic strain and viscous stress at zero."""
    for name in _SETTLED_FIELDS:
        wp.copy(getattr(state, name), host[name])
    wp.copy(state.x0, state.x)
    for name in ("v", "C", "eps_p", "visc_stress"):
        getattr(state, name).zero_()
    state.mark_modified()


def _write_block(path: Path, text: str, host: dict[str, Any], st: SettleResult) -> None:
    try:
        meta = json.dumps({"key": text, "settle": dataclasses.asdict(st)}).encode("utf-8")
        with atomic_open(path, "wb") as fh:
            np.savez(fh, __meta__=np.frombuffer(meta, dtype=np.uint8),
                     **{k: v.numpy() for k, v in host.items()})
    except OSError as exc:
        log.warning("could not write the settled block %s (%s); the run goes on without it", path, exc)


def _read_block(path: Path, text: str, n: int) -> tuple[dict[str, np.ndarray], SettleResult] | None:
    """The arrays and settling facts of a block file, or None (missing; unreadable or of
    another block: with a warning)."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["__meta__"]).decode("utf-8"))
            arrays = {k: np.ascontiguousarray(z[k]) for k in _SETTLED_FIELDS}
        st = SettleResult(**meta["settle"])
        ok = (meta.get("key") == text and arrays["x"].shape == (n, 3) and arrays["stress"].shape == (n, 3, 3)
              and arrays["volume"].shape == (n,) and all(a.dtype == np.float32 for a in arrays.values()))
    except Exception as exc:  # noqa: BLE001 - any damage: settle afresh
        warnings.warn(f"ignoring the settled-block file {path} ({type(exc).__name__}: {exc}); settling the block "
                      f"afresh", RuntimeWarning, stacklevel=3)
        return None
    if not ok:
        warnings.warn(f"ignoring the settled-block file {path}: it holds another block; settling the block afresh",
                      RuntimeWarning, stacklevel=3)
        return None
    return arrays, st


#: the blocks of this process (a matrix worker runs its cases one after the other in it)
SETTLED_BLOCKS = SettledBlocks()
