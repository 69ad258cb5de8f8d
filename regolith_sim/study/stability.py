"""Stability analysis on rigid ground (the ``regolith stability`` command).

* critical slope: the smallest slope on which the lander tips over, for the case's
  lander and touchdown velocity, found by bisection between 0 and ``slope_max`` until the
  bracket is narrower than ``tol`` (deg);
* stability map: stable/tipped over a grid of slope x horizontal speed (all grid points
  run side by side in one batch), written as ``stability_map.csv`` and ``stability_map.png``.

Tip-over criterion (landing_models.md B): the centre of mass, projected along gravity,
leaves the support polygon of the footpads (it passes over the line through two adjacent
footpads). The case's ``duration`` should leave time for a slow lunar-gravity tip-over
(a few seconds).
"""

from __future__ import annotations

import csv
import io
import math
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from tqdm import tqdm

from regolith_sim.config.case import RigidTerrainConfig, load_case
from regolith_sim.config.errors import ConfigError
from regolith_sim.io.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text
from regolith_sim.touchdown.preflight import check_output_dir
from regolith_sim.touchdown.rigid import run_rigid_batch


def critical_slope(case, slope_max: float = 40.0, tol: float = 0.5, progress: bool = True) -> dict[str, Any]:
    """Bisection on the slope (deg). Returns ``stable_deg`` (largest slope found stable),
    ``tipped_deg`` (smallest found tipping; None if the lander stands at ``slope_max``),
    ``critical_slope_deg`` (bracket middle) and the evaluated points."""
    evals: list[dict[str, Any]] = []

    def tips(s: float) -> bool:
        r = run_rigid_batch(case, [{"slope_deg": s}])[0]
        evals.append({"slope_deg": s, **r})
        return bool(r["tipped"])

    bar = None
    if progress:
        n_it = max(1, math.ceil(math.log2(max(slope_max, tol) / tol))) + 2
        bar = tqdm(total=n_it, desc="critical slope", leave=False)
    try:
        lo, hi = 0.0, float(slope_max)
        lo_tips = tips(lo)
        if bar:
            bar.update(1)
        if lo_tips:
            return {"critical_slope_deg": 0.0, "stable_deg": None, "tipped_deg": 0.0, "bracket_deg": 0.0,
                    "evaluations": evals, "note": "tips over on flat ground"}
        hi_tips = tips(hi)
        if bar:
            bar.update(1)
        if not hi_tips:
            return {"critical_slope_deg": None, "stable_deg": hi, "tipped_deg": None, "bracket_deg": None,
                    "evaluations": evals, "note": f"stable up to slope_max = {hi:g} deg"}
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            if tips(mid):
                hi = mid
            else:
                lo = mid
            if bar:
                bar.update(1)
    finally:
        if bar:
            bar.close()
    return {"critical_slope_deg": 0.5 * (lo + hi), "stable_deg": lo, "tipped_deg": hi, "bracket_deg": hi - lo,
            "evaluations": evals, "note": ""}


def stability_map(case, slopes: Sequence[float], speeds: Sequence[float]) -> list[dict[str, Any]]:
    """Stable/tipped for every (slope, horizontal speed), one batch."""
    variants = [{"slope_deg": float(s), "horizontal_speed": float(v)} for v in speeds for s in slopes]
    res = run_rigid_batch(case, variants)
    return [{**v, **r} for v, r in zip(variants, res)]


def _map_png(rows: list[dict[str, Any]], slopes, speeds, crit, path: Path, title: str) -> None:
    fig = Figure(figsize=(6.4, 4.2))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    st = [(r["slope_deg"], r["horizontal_speed"]) for r in rows if not r["tipped"]]
    tp = [(r["slope_deg"], r["horizontal_speed"]) for r in rows if r["tipped"]]
    if st:
        ax.scatter(*zip(*st), marker="o", c="tab:green", label="stable")
    if tp:
        ax.scatter(*zip(*tp), marker="x", c="tab:red", label="tipped")
    if crit is not None:
        ax.axvline(crit["value"], color="k", ls="--", lw=1,
                   label=f"critical slope {crit['value']:.2f} deg at v_h = {crit['vh']:g} m/s")
    ax.set_xlabel("slope [deg]")
    ax.set_ylabel("horizontal speed (downhill) [m/s]")
    ax.set_title(title, fontsize="medium")
    ax.legend(fontsize="small", loc="upper right")
    ax.grid(alpha=0.3)
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=120)
    atomic_write_bytes(path, buf.getvalue())


def run_stability(case_path: str | Path, out_dir: str | Path, slope_max: float = 40, tol: float = 0.5,
                  map_slopes: Sequence[float] | None = None, map_vh: Sequence[float] | None = None,
                  progress: bool = True) -> dict[str, Any]:
    """Critical slope by bisection and a stable/tipped map; writes ``stability.json``,
    ``stability_map.csv`` and ``stability_map.png`` into ``out_dir``; returns the result dict."""
    if not 0.0 < slope_max <= 60.0:
        raise ConfigError(f"slope_max = {slope_max:g} deg is out of range (allowed: 0 < slope_max <= 60)",
                          field="slope_max")
    if not 0.0 < tol <= slope_max:
        raise ConfigError(f"tol = {tol:g} deg is out of range (allowed: 0 < tol <= slope_max)", field="tol")
    case = load_case(case_path)
    if not isinstance(case.terrain, RigidTerrainConfig):
        raise ConfigError("the stability analysis runs on rigid ground (allowed: terrain.kind = \"rigid\")",
                          field="terrain.kind", source=str(case_path))
    vh0 = case.touchdown.horizontal_speed
    slopes = list(map_slopes) if map_slopes else list(np.linspace(0.0, slope_max, 9))
    speeds = list(map_vh) if map_vh else sorted({0.0, 0.5 * vh0, vh0, 1.5 * vh0} if vh0 > 0 else {0.0, 0.5, 1.0, 1.5})
    for s in slopes:  # checked before the bisection, so that a bad map value is refused at once
        if not 0.0 <= s <= 60.0:
            raise ConfigError(f"map slope {s:g} deg out of range (allowed: 0..60)", field="map_slopes")
    for v in speeds:
        if not 0.0 <= v <= 50.0:
            raise ConfigError(f"map speed {v:g} m/s out of range (allowed: 0..50)", field="map_vh")
    check_output_dir(out_dir, 0, create=False)  # a folder that cannot be written is refused before the work
    t0 = time.perf_counter()
    crit = critical_slope(case, slope_max, tol, progress)
    rows = stability_map(case, slopes, speeds)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["slope_deg", "horizontal_speed_mps", "tipped", "min_stability_margin_m", "final_tilt_deg"])
    for r in rows:
        w.writerow([f"{r['slope_deg']:.6g}", f"{r['horizontal_speed']:.6g}", int(r["tipped"]),
                    f"{r['min_stability_margin_m']:.6g}", f"{r['final_tilt_deg']:.6g}"])
    atomic_write_text(out / "stability_map.csv", buf.getvalue())
    c = crit["critical_slope_deg"]
    _map_png(rows, slopes, speeds, {"value": c, "vh": vh0} if c is not None else None, out / "stability_map.png",
             f"{case.name}: v_v = {case.touchdown.vertical_speed:g} m/s, lander {case.lander}")
    result = {"case": case.name, "lander": case.lander, "vertical_speed": case.touchdown.vertical_speed,
              "horizontal_speed": vh0, "slope_max_deg": slope_max, "tol_deg": tol, **crit,
              "map": rows, "wall_time_s": time.perf_counter() - t0}
    atomic_write_json(out / "stability.json", result)
    if progress:
        msg = (f"critical slope {c:.2f} deg (stable at {crit['stable_deg']:.2f}, tips at {crit['tipped_deg']:.2f})"
               if c is not None else crit["note"])
        print(f"{case.name}: {msg}; map -> {out / 'stability_map.png'}")
    return result
