"""``timeseries.csv`` writer: one row per output time, columns as in docs/design.md
(true frame; documented with units in docs/outputs.md).

Both modes (rigid ground and coupled MPM) use it::

    ts = TimeseriesWriter(n_legs=4)
    ts.add_row({"time_s": 0.0, "body_x_m": ..., ...})   # missing columns are written empty
    ts.write(out_dir / "timeseries.csv")               # atomic

**Row rate.** With ``rate`` set (rows per simulated second, the case's
``output.timeseries_rate``) the file has its rows at exactly t = k / rate (k = 0, 1, ...)
and a last row at the end of the run, whatever the times of the rows added
(:func:`resample_rows`). The coupled MPM run adds a row at the end of its first step at
or after each output time; where its step is longer than 1 / rate (e.g. 3.6 ms at 0.2 m
cells against 1 ms rows) that is one row per step, and the file is resampled:

* values *at the row time* (positions, attitude, velocities, strokes, sliding paths,
  energies, the stability margin) are interpolated linearly in time between the rows added;
* *interval means* (:func:`column_kind` ``"mean"``: pad velocities, pad forces,
  penetrations, primary-strut axial force and bending moment, strut forces, body
  acceleration) are the time averages over [t_(k-1), t_k] of the added rows' means,
  each taken as constant over its own interval: the impulse (sum of mean force times
  interval) is the same as in the added rows, and where the added intervals are MPM
  steps — over which the pad forces are constant — the means are exact;
* ``body_acc_g`` is the magnitude of the resampled acceleration.

Rows added at the output times already (rigid ground) are written as they are.
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .atomic import atomic_open

STRUTS = ("primary", "secondary1", "secondary2")
BODY_COLUMNS = (
    ["time_s"]
    + [f"body_{a}_m" for a in "xyz"]
    + [f"body_{a}_deg" for a in ("roll", "pitch", "yaw")]
    + [f"body_v{a}_mps" for a in "xyz"]
    + [f"body_a{a}_g" for a in "xyz"]
    + ["body_acc_g"]
)
TAIL_COLUMNS = ["stability_margin_m", "energy_kinetic_J", "energy_potential_J", "energy_absorbed_J",
                "energy_dissipated_J", "energy_error_J"]


def leg_columns(k: int) -> list[str]:
    """Columns of leg ``k`` (numbered from 1)."""
    p = f"leg{k}_"
    cols = [p + f"pad_{a}_m" for a in "xyz"] + [p + f"pad_v{a}_mps" for a in "xyz"]
    cols += [p + f"pad_f{a}_N" for a in "xyz"]
    cols += [p + "penetration_m", p + "sliding_m", p + "axial_compression_N", p + "bending_moment_Nm"]
    for s in STRUTS:
        cols += [p + f"{s}_force_N", p + f"{s}_stroke_m", p + f"{s}_energy_J"]
    return cols


def timeseries_columns(n_legs: int) -> list[str]:
    """All columns, in file order, for a lander of ``n_legs`` legs."""
    cols = list(BODY_COLUMNS)
    for k in range(1, n_legs + 1):
        cols += leg_columns(k)
    return cols + TAIL_COLUMNS


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    f = float(v)
    if math.isnan(f):
        return ""
    return f"{f:.9g}"


_MEAN = re.compile(r"^(body_a[xyz]_g|leg\d+_(pad_v[xyz]_mps|pad_f[xyz]_N|penetration_m|axial_compression_N|"
                   r"bending_moment_Nm|[a-z0-9]+_force_N))$")
_PEAK = re.compile(r"(^|_)(peak|max)(_|$)")


def column_kind(name: str) -> str:
    """How a column is resampled: ``"mean"`` (a mean over the output interval),
    ``"peak"`` (a largest value over the interval: the largest of the intervals that
    overlap), ``"norm"`` (``body_acc_g``: recomputed) or ``"instant"`` (a value at the row
    time: interpolated)."""
    if name == "body_acc_g":
        return "norm"
    if _MEAN.match(name):
        return "mean"
    if _PEAK.search(name):
        return "peak"
    return "instant"


def output_times(t_end: float, rate: float) -> np.ndarray:
    """The row times of a run that reached ``t_end`` at ``rate`` rows per second: k / rate
    for k = 0, 1, ... up to ``t_end``, and ``t_end`` itself when it is not one of them
    (within 1e-6 of a row interval)."""
    dt = 1.0 / float(rate)
    n = int(math.floor(t_end / dt + 1e-6))
    times = np.arange(n + 1, dtype=np.float64) * dt
    if t_end - times[-1] > 1e-6 * dt:
        times = np.append(times, t_end)
    else:
        times[-1] = t_end if n > 0 else 0.0
    return times


def resample_rows(columns: Sequence[str], data: np.ndarray, rate: float) -> np.ndarray:
    """Rows ``data`` (rows, columns; NaN = empty; column ``time_s`` first in time order)
    at the times of :func:`output_times` (rules in the module docstring). The first row
    (t = 0) is kept as it is. Returns ``data`` itself when its rows lie on those times."""
    data = np.asarray(data, dtype=np.float64)
    if data.shape[0] < 2:
        return data
    ti = list(columns).index("time_s")
    t = data[:, ti]
    target = output_times(float(t[-1]), rate)
    if target.size == t.size and np.allclose(t, target, rtol=0.0, atol=1e-9 / float(rate)):
        return data
    out = np.full((target.size, data.shape[1]), np.nan)
    out[0] = data[0]
    tt = target[1:]
    kinds = [column_kind(c) for c in columns]
    dt_seg = np.diff(t)  # interval of added row j (j >= 1) is [t[j-1], t[j]]
    for c, kind in enumerate(kinds):
        y = data[:, c]
        if c == ti:
            out[1:, c] = tt
        elif kind == "instant":
            out[1:, c] = _interp_nan(tt, t, y)
        elif kind == "mean":
            m = y[1:]
            nan = ~np.isfinite(m)
            integral = np.concatenate([[0.0], np.cumsum(np.where(nan, 0.0, m) * dt_seg)])
            bad = np.concatenate([[0.0], np.cumsum(nan * dt_seg)])
            edges = target
            I = np.interp(edges, t, integral)
            B = np.interp(edges, t, bad)
            width = np.diff(edges)
            with np.errstate(invalid="ignore", divide="ignore"):
                v = np.diff(I) / width
            v[np.diff(B) > 1e-12 * np.maximum(width, 1e-300)] = np.nan
            out[1:, c] = v
        elif kind == "peak":
            m = y[1:]
            eps = 1e-12 * max(1.0, float(t[-1]))
            for k in range(tt.size):
                a, b = target[k], target[k + 1]
                seg = m[(t[1:] > a + eps) & (t[:-1] < b - eps)]
                seg = seg[np.isfinite(seg)]
                out[k + 1, c] = seg.max() if seg.size else np.nan
    if "body_acc_g" in columns:
        a = [list(columns).index(f"body_a{x}_g") for x in "xyz" if f"body_a{x}_g" in columns]
        if len(a) == 3:
            out[1:, list(columns).index("body_acc_g")] = np.linalg.norm(out[1:, a], axis=1)
    return out


def _interp_nan(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Linear interpolation; NaN where either bracketing value is NaN."""
    v = np.interp(x, xp, np.where(np.isfinite(fp), fp, 0.0))
    nan = ~np.isfinite(fp)
    if nan.any():
        j = np.clip(np.searchsorted(xp, x, side="left"), 1, xp.size - 1)
        at = np.isclose(x, xp[j], rtol=0.0, atol=1e-15)
        bad = np.where(at, nan[j], nan[j] | nan[j - 1])
        v[bad] = np.nan
    return v


class TimeseriesWriter:
    """Collects rows (mappings column -> value) and writes the CSV atomically; with
    ``rate`` (rows per simulated second) the file's rows are at k / rate
    (:func:`resample_rows`)."""

    def __init__(self, n_legs: int, extra_columns: Iterable[str] = (), rate: float | None = None):
        if not 1 <= n_legs <= 8:
            raise ValueError("n_legs must be in 1..8")
        self.columns = timeseries_columns(n_legs) + [c for c in extra_columns]
        self._index = {c: i for i, c in enumerate(self.columns)}
        self.rows: list[list[Any]] = []
        self.rate = rate

    def add_row(self, values: Mapping[str, Any]) -> None:
        row: list[Any] = [None] * len(self.columns)
        for k, v in values.items():
            i = self._index.get(k)
            if i is None:
                raise KeyError(f"unknown timeseries column {k!r}")
            row[i] = v
        self.rows.append(row)

    def array(self) -> np.ndarray:
        """(rows, columns) float64 array (missing values NaN)."""
        out = np.full((len(self.rows), len(self.columns)), np.nan)
        for r, row in enumerate(self.rows):
            for c, v in enumerate(row):
                if v is not None:
                    out[r, c] = float(v)
        return out

    def column(self, name: str) -> np.ndarray:
        i = self._index[name]
        return np.array([np.nan if r[i] is None else float(r[i]) for r in self.rows])

    def output_rows(self) -> list[list[Any]]:
        """The rows of the file: those added, or resampled to the row rate."""
        if self.rate is None or len(self.rows) < 2:
            return self.rows
        data = self.array()
        out = resample_rows(self.columns, data, float(self.rate))
        if out is data:
            return self.rows
        return [[None if not math.isfinite(v) else float(v) for v in row] for row in out.tolist()]

    def write(self, path: str | Path) -> Path:
        rows = self.output_rows()
        with atomic_open(path, "w", encoding="utf-8", newline="") as fh:
            fh.write(",".join(self.columns) + "\n")
            for row in rows:
                fh.write(",".join(_fmt(v) for v in row) + "\n")
        return Path(path)


def read_timeseries_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a ``timeseries.csv`` as float64 arrays (empty or non-numeric cells NaN)."""
    with Path(path).open("r", encoding="utf-8", newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise ValueError(f"{path}: empty time series") from None
        rows = [r for r in reader if r]
    data = np.full((len(rows), len(header)), np.nan)
    for i, r in enumerate(rows):
        for j, v in enumerate(r[: len(header)]):
            try:
                data[i, j] = float(v)
            except ValueError:
                pass
    return {name.strip(): data[:, j] for j, name in enumerate(header)}
