"""Plots of runs and matrices (matplotlib Agg; PNGs written atomically).

From one or several runs' ``timeseries.csv`` (one line per run, e.g. one per slope):

* :func:`plot_pad_velocities` -- footpad vertical and horizontal velocity of Legs 1 and 3
  vs time (Fig. 6 of the reference study),
* :func:`plot_axial_forces` -- axial force of the primary struts of Legs 1 and 3 (Fig. 8),
* :func:`plot_bending_moments` -- bending moment of those struts (Fig. 9).

For one MPM run, :func:`plot_run` adds the crater profiles (:mod:`regolith_sim.io.crater`).

From a matrix ``summary.csv``, :func:`plot_matrix_summary` draws the maximum axial
compression and maximum |bending moment| of Legs 1 and 3, one line per soil and leg:

* Fig. 10: vs slope (v_v = 2 m/s, v_h = 0),
* Fig. 11: vs v_v (v_h = 0, slope 5 deg -- the study's caption; its text says 0 deg but
  Table 3 runs v_v = 1 and 3 m/s only at 5 deg),
* Fig. 12: vs v_h (v_v = 2 m/s, slope 5 deg).

Velocities are in the true frame (z up: a descending pad has v_z < 0); the horizontal
velocity is the x component, which points downhill (Leg 3's side) on a slope.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
from pathlib import Path
from typing import Any, Iterable, Sequence


import numpy as np

from .crater import plot_crater_profile
from .figures import new_figure as _figure
from .figures import save_png as _save
from .timeseries import read_timeseries_csv as read_timeseries

__all__ = ["read_timeseries", "plot_pad_velocities", "plot_axial_forces", "plot_bending_moments",
           "plot_run", "plot_matrix_summary", "MATRIX_FIGURES", "select_rows"]

# (file stem, x column, x label, fixed values) -- the case selection of Figs. 10-12
MATRIX_FIGURES: list[tuple[str, str, str, dict[str, float]]] = [
    ("fig10_slope", "slope_deg", "slope α [°]", {"vertical_speed_mps": 2.0, "horizontal_speed_mps": 0.0}),
    ("fig11_vertical_speed", "vertical_speed_mps", "vertical touchdown speed v_v [m/s]",
     {"horizontal_speed_mps": 0.0, "slope_deg": 5.0}),
    ("fig12_horizontal_speed", "horizontal_speed_mps", "horizontal touchdown speed v_h [m/s]",
     {"vertical_speed_mps": 2.0, "slope_deg": 5.0}),
]

_LEG_STYLE = {1: "-", 2: ":", 3: "--", 4: "-."}

log = logging.getLogger(__name__)


def _run_inputs(ts_path: Path) -> dict[str, Any]:
    s = ts_path.parent / "summary.json"
    try:
        d = json.loads(s.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    out = dict(d.get("inputs") or {})
    out["case"] = d.get("case")
    return out


def _labels(paths: Sequence[Path], labels: Sequence[str] | None) -> list[str]:
    if labels is not None:
        if len(labels) != len(paths):
            raise ValueError(f"labels: expected {len(paths)} labels, got {len(labels)}")
        return [str(x) for x in labels]
    infos = [_run_inputs(p) for p in paths]
    fmt = {"slope_deg": "α = {:g}°", "vertical_speed": "v_v = {:g} m/s", "horizontal_speed": "v_h = {:g} m/s",
           "soil": "{}"}
    varying = [k for k in fmt if len({str(i.get(k)) for i in infos}) > 1 and all(k in i for i in infos)]
    out = []
    for p, info in zip(paths, infos):
        if varying:
            out.append(", ".join(fmt[k].format(info[k]) for k in varying))
        else:
            out.append(str(info.get("case") or p.parent.name or p.stem))
    return out


def _column(ts: dict[str, np.ndarray], name: str, path: Path) -> np.ndarray:
    if name not in ts:
        raise ValueError(f"{path}: column {name!r} missing")
    return ts[name]


def _summary_peak(ts_path: Path, leg: int, key: str) -> float | None:
    """The sub-step peak ``legs[leg].<key>`` of the run's ``summary.json`` (None: not there)."""
    try:
        d = json.loads((ts_path.parent / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    for entry in d.get("legs") or []:
        if entry.get("leg") == leg and isinstance(entry.get(key), (int, float)):
            return float(entry[key])
    return None


def _time_plot(files: Iterable[str | Path], out_png: str | Path, panels: list[tuple[int, int, str, str]],
               nrows: int, ncols: int, labels: Sequence[str] | None, title: str,
               scale: dict[str, float] | None = None,
               peaks: dict[str, tuple[int, str, float]] | None = None) -> Path:
    """Time plots; ``peaks`` (column -> (leg, summary key, sign)) draws each run's sub-step
    peak of ``summary.json`` as a dashed line (sign -1: the peak of the negative side)."""
    paths = [Path(f) for f in files]
    if not paths:
        raise ValueError("no time series given")
    names = _labels(paths, labels)
    series = [read_timeseries(p) for p in paths]
    fig, axes = _figure(nrows, ncols, (5.0 * ncols, 3.2 * nrows))
    scale = scale or {}
    for (r, c, column, ylabel) in panels:
        ax = axes[r][c]
        for i, (ts, p, name) in enumerate(zip(series, paths, names)):
            t = _column(ts, "time_s", p)
            y = _column(ts, column, p) * scale.get(column, 1.0)
            ax.plot(t, y, label=f"{name}: interval mean" if peaks else name, lw=1.2, color=f"C{i}")
            if peaks and column in peaks:
                leg, key, sign = peaks[column]
                peak = _summary_peak(p, leg, key)
                if peak is not None:
                    v = sign * peak * scale.get(column, 1.0)
                    ax.axhline(v, color=f"C{i}", lw=0.9, ls="--",
                               label=f"{name}: sub-step peak {abs(v):.3g} (summary.json)")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.axhline(0.0, color="k", lw=0.5)
    if peaks:
        for row in axes:
            for ax in row:
                ax.legend(fontsize="x-small")
    else:
        axes[0][0].legend(fontsize="small")
    fig.suptitle(title)
    return _save(fig, out_png)


def plot_pad_velocities(files: Iterable[str | Path], out_png: str | Path, labels: Sequence[str] | None = None,
                        legs: tuple[int, int] = (1, 3)) -> Path:
    """Fig. 6: footpad velocities of two legs (columns) -- vertical (top) and horizontal (bottom)."""
    panels = []
    for c, k in enumerate(legs):
        panels.append((0, c, f"leg{k}_pad_vz_mps", f"footpad {k}: vertical v_z [m/s]"))
        panels.append((1, c, f"leg{k}_pad_vx_mps", f"footpad {k}: horizontal v_x [m/s]"))
    return _time_plot(files, out_png, panels, 2, len(legs), labels, "Footpad velocities (z up, x downhill)")


def plot_axial_forces(files: Iterable[str | Path], out_png: str | Path, labels: Sequence[str] | None = None,
                      legs: tuple[int, ...] = (1, 3)) -> Path:
    """Fig. 8: axial force of the primary struts (compression positive), one panel per leg."""
    cols = [f"leg{k}_axial_compression_N" for k in legs]
    panels = [(r, 0, col, f"Leg {k}: axial compression [kN]") for r, (k, col) in enumerate(zip(legs, cols))]
    return _time_plot(files, out_png, panels, len(legs), 1, labels,
                      "Primary strut axial force: timeseries.csv interval means (solid), summary.json sub-step "
                      "peak (dashed)", scale={c: 1e-3 for c in cols},
                      peaks={c: (k, "max_axial_compression_N", 1.0) for k, c in zip(legs, cols)})


def plot_bending_moments(files: Iterable[str | Path], out_png: str | Path, labels: Sequence[str] | None = None,
                         legs: tuple[int, ...] = (1, 3)) -> Path:
    """Fig. 9: bending moment of the primary struts at the knee (positive: leg spreads)."""
    cols = [f"leg{k}_bending_moment_Nm" for k in legs]
    panels = [(r, 0, col, f"Leg {k}: bending moment [kN·m]") for r, (k, col) in enumerate(zip(legs, cols))]
    return _time_plot(files, out_png, panels, len(legs), 1, labels,
                      "Primary strut bending moment: interval means (solid), sub-step peak of |M| (dashed)",
                      scale={c: 1e-3 for c in cols},
                      peaks={c: (k, "max_abs_bending_moment_Nm", 1.0) for k, c in zip(legs, cols)})


def plot_run(run_dirs: Sequence[str | Path] | str | Path, out_dir: str | Path,
             labels: Sequence[str] | None = None) -> list[Path]:
    """Figs. 6, 8 and 9 for one run folder or several overlaid; for one run with soil
    frames (MPM) also ``crater_profile.png`` (:func:`regolith_sim.io.crater.plot_crater_profile`).
    Returns the PNG paths."""
    dirs = [run_dirs] if isinstance(run_dirs, (str, Path)) else list(run_dirs)
    files = [Path(d) / "timeseries.csv" for d in dirs]
    out = Path(out_dir)
    made = [plot_pad_velocities(files, out / "pad_velocities.png", labels),
            plot_axial_forces(files, out / "axial_force.png", labels),
            plot_bending_moments(files, out / "bending_moment.png", labels)]
    if len(dirs) == 1 and (Path(dirs[0]) / "vtk" / "soil.pvd").is_file():
        try:
            made.append(plot_crater_profile(dirs[0], out / "crater_profile.png"))
        except (OSError, ValueError) as exc:  # e.g. a run without lander frames: the other plots stand
            log.warning("crater profile not made: %s", exc)
    return made


# --------------------------------------------------------------------------- matrix plots

def _read_summary(path: str | Path) -> list[dict[str, Any]]:
    rows = []
    with Path(path).open("r", encoding="utf-8", newline="") as fh:
        for r in csv.DictReader(fh):
            rows.append({k: v for k, v in r.items()})
    return rows


def _num(v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return math.nan
    return x


def select_rows(rows: Sequence[dict[str, Any]], fixed: dict[str, float], tol: float = 1e-9) -> list[dict[str, Any]]:
    """Rows with status ok whose columns equal ``fixed`` (numbers within ``tol``)."""
    out = []
    for r in rows:
        if str(r.get("status", "ok")) not in ("ok", ""):
            continue
        if all(abs(_num(r.get(k)) - v) <= tol for k, v in fixed.items()):
            out.append(r)
    return out


def plot_matrix_summary(summary_csv: str | Path, out_dir: str | Path, legs: tuple[int, ...] = (1, 3)) -> list[Path]:
    """Figs. 10-12 from a matrix summary; a figure with fewer than two x values is skipped."""
    rows = _read_summary(summary_csv)
    out = Path(out_dir)
    made: list[Path] = []
    def group(r: dict[str, Any]) -> str:  # one line per soil; rigid ground (no soil) is a group of its own
        return str(r.get("soil") or (f"{r.get('mode')} ground" if r.get("mode") == "rigid" else "no soil"))

    soils = sorted({group(r) for r in rows})
    colors = {s: f"C{i}" for i, s in enumerate(soils)}
    for stem, xcol, xlabel, fixed in MATRIX_FIGURES:
        sel = select_rows(rows, fixed)
        if len({_num(r.get(xcol)) for r in sel}) < 2:  # a curve needs two x values
            continue
        fig, axes = _figure(2, 1, (6.0, 6.5))
        drawn = False
        for q, (col, ylabel) in enumerate((("max_axial_compression_N", "max. axial compression [kN]"),
                                           ("max_abs_bending_moment_Nm", "max. |bending moment| [kN·m]"))):
            ax = axes[q][0]
            for soil in soils:
                for k in legs:
                    pts = sorted((_num(r.get(xcol)), _num(r.get(f"leg{k}_{col}")) * 1e-3)
                                 for r in sel if group(r) == soil)
                    pts = [(x, y) for x, y in pts if math.isfinite(x) and math.isfinite(y)]
                    if not pts:
                        continue
                    xs, ys = zip(*pts)
                    ax.plot(xs, ys, _LEG_STYLE.get(k, "-"), marker="o", color=colors[soil],
                            label=f"{soil}, Leg {k}")
                    drawn = True
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)
            ax.grid(True, alpha=0.3)
        if not drawn:
            continue
        axes[0][0].legend(fontsize="small", ncols=2)
        names = {"vertical_speed_mps": "v_v = {:g} m/s", "horizontal_speed_mps": "v_h = {:g} m/s",
                 "slope_deg": "α = {:g}°"}
        fixed_txt = ", ".join(names.get(k, k + " = {:g}").format(v) for k, v in fixed.items())
        fig.suptitle(f"Primary struts of Legs {', '.join(map(str, legs))} ({fixed_txt})")
        made.append(_save(fig, out / f"{stem}.png"))
    return made
