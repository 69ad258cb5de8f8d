"""The impact case kind against published impact and bearing experiments
(docs/impact_experiments.md; data in ``regolith_sim/data/impact/experiments.toml``).

* **Sphere drops** (SD1–SD6): a 1-inch steel or wooden sphere dropped from rest into loose
  glass beads under earth gravity, compared with the penetration law of Uehara et al.
  (2003), ``d = 0.14/μ (ρ_b/ρ_g)^½ D_b^⅔ H^⅓`` with ``H = h + d`` (solved for d,
  :func:`uehara_depth`), evaluated for the simulated soil's μ = tan φ′ and ρ_g; the
  law's exponents are compared with the fitted ones (:func:`fit_exponents`), the wooden
  spheres' stopping time with the ratio ``t_stop v₀ / d ≈ 3`` of Ambroso et al. (2005b),
  and the steel spheres' force history is fitted to the force law of Katsuragi & Durian
  (2007) (:func:`fit_force_law`).
* **Footpad bearing** (FB1–FB6): a rigid flat disc pushed at the point's speed into soil 1
  (and its bracket, soils 2 and 3) under lunar gravity; the mean pressure ``F/(πD²/4)``
  at 2 and 5 cm penetration is compared with Surveyor 3's static bearing strength,
  20–60 kPa. One push per diameter gives both depths.

:func:`point_case` builds the :class:`~regolith_sim.config.impact.ImpactCaseConfig` of a
test point at a cell size of ``D/n``; :func:`run_point` runs it into its own folder (a
finished folder is read back, so a campaign can be resumed); :func:`sphere_table` and
:func:`bearing_table` compare. ``tools/validate_impact.py`` drives them.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from scipy.optimize import brentq

from regolith_sim.config.impact import ImpactCaseConfig, parse_impact
from regolith_sim.io.timeseries import read_timeseries_csv
from regolith_sim.touchdown.impact import run_impact

__all__ = ["DATA_FILE", "SPHERE_BLOCKS", "BEARING_PUSH_DEPTH", "load_experiments", "interface_friction",
           "uehara_depth", "point_case", "point_label", "run_point", "fit_exponents", "fit_force_law", "fit_linear_drag",
           "SphereRow", "sphere_rows", "bearing_rows", "sphere_table", "bearing_table"]

DATA_FILE = Path(str(files("regolith_sim.data") / "impact" / "experiments.toml"))

SPHERE_BLOCKS: dict[str, tuple[tuple[float, float], float]] = {
    "steel_sphere_1in": ((0.20, 0.20), 0.12),
    "wood_sphere_1in": ((0.12, 0.12), 0.06),
}
"""Block ``((Lx, Ly), depth)`` (m, whole problem) per projectile (docs/impact_experiments.md,
"Running the points in MPM")."""
BEARING_PUSH_DEPTH = 0.06
"""m, depth of each bearing push (both depths of a diameter in one push)."""
BEARING_BLOCK_DIAMETERS = 4.0
"""width and depth of a bearing block in disc diameters (the docs ask for >= 4 D deep)."""


def load_experiments(path: str | Path | None = None) -> dict[str, Any]:
    """The experiments file as a dict."""
    with Path(path or DATA_FILE).open("rb") as fh:
        return tomllib.load(fh)


def interface_friction(friction_angle_deg: float) -> float:
    """Impactor–soil Coulomb coefficient ``tan(2 φ′/3)``: the usual interface friction of a
    smooth steel or wooden face on sand (δ = 2/3 φ′)."""
    return math.tan(math.radians(2.0 * friction_angle_deg / 3.0))


def uehara_depth(h: float, rho_b: float, diameter: float, rho_g: float, mu: float,
                 coefficient: float = 0.14) -> float:
    """Final depth d (m) of the law ``d = c/μ (ρ_b/ρ_g)^½ D^⅔ (h + d)^⅓`` for a free fall
    of ``h`` (m) to the surface (solved for d)."""
    a = coefficient / mu * math.sqrt(rho_b / rho_g) * diameter ** (2.0 / 3.0)
    return brentq(lambda d: d - a * (h + d) ** (1.0 / 3.0), 1e-12, 10.0 + 10.0 * h)


def _soil_table(data: Mapping[str, Any], material: str, overrides: Mapping[str, float] | None) -> Any:
    mat = data["materials"][material]
    soil = mat["soil"]
    if "preset" in soil and len(soil) == 1:
        base: Any = soil["preset"]
        if overrides:
            base = {"preset": soil["preset"], **overrides}
        return base
    out = dict(soil)
    out.pop("description", None)
    if overrides:
        out.update(overrides)
        out["name"] = f"{soil.get('name', material)}+" + ",".join(f"{k}={v:g}" for k, v in sorted(overrides.items()))
    return out


def point_label(point_id: str, n: float, variant: str = "") -> str:
    """Folder name of a run: ``SD2_Dh8`` (+ ``_<variant>``)."""
    tag = f"{n:g}".replace(".", "p")
    return f"{point_id}_Dh{tag}" + (f"_{variant}" if variant else "")


def point_case(point_id: str, n: float, soil_overrides: Mapping[str, float] | None = None,
               soil: str | None = None, data: Mapping[str, Any] | None = None, friction: float | None = None,
               block: Mapping[str, Any] | None = None, integrator: Mapping[str, Any] | None = None,
               name: str | None = None) -> ImpactCaseConfig:
    """The impact case of test point ``point_id`` at cell size ``D/n`` (quarter symmetry).

    ``soil_overrides``: soil keys (file units) replacing the material's (the φ′ / E
    bracket); ``soil``: a preset name replacing the material (the bearing bracket, soils
    2 and 3); ``friction``: impactor–soil δ (default :func:`interface_friction` of φ′ for
    the sphere drops, 0.5 for the discs, as for the footpads); ``block``: keys of the
    ``[block]`` table replacing the defaults; ``integrator``: the ``[integrator]`` table."""
    data = data if data is not None else load_experiments()
    pts = {p["id"]: p for p in data["test_points"]}
    if point_id not in pts:
        raise ValueError(f"point_case.point_id: {point_id!r} (allowed: {', '.join(pts)})")
    p = pts[point_id]
    proj = data["projectiles"][p["projectile"]]
    D = float(proj["diameter_m"])
    soil_spec = soil if soil is not None else _soil_table(data, p["material"], soil_overrides)
    if soil is not None and soil_overrides:
        soil_spec = {"preset": soil, **soil_overrides}
    doc: dict[str, Any] = {"kind": "impact", "name": name or point_label(point_id, n), "gravity": p["gravity_m_s2"],
                           "soil": soil_spec}
    if proj["shape"] == "sphere":
        (lx, ly), dep = SPHERE_BLOCKS[p["projectile"]]
        phi = float((soil_overrides or {}).get("friction_angle", data["materials"][p["material"]]["soil"].get(
            "friction_angle", 24.0)))
        doc["duration"] = 0.5
        doc["impactor"] = {"shape": "sphere", "diameter": D, "density": float(proj["density_kg_m3"]),
                           "drop_height": float(p["drop_height_m"])}
        doc["contact"] = {"friction": interface_friction(phi) if friction is None else float(friction)}
        doc["block"] = {"size": [lx, ly], "depth": dep, "cell_size": D / n, "symmetry": "quarter",
                        "sides": "absorbing", "bottom": "fixed"}
        doc["output"] = {"timeseries_rate": 20000.0}
    elif proj["shape"] == "disc":
        w = BEARING_BLOCK_DIAMETERS * D
        v = float(p["pad_speed_m_s"])
        doc["duration"] = BEARING_PUSH_DEPTH / v * 1.01
        doc["impactor"] = {"shape": "disc", "diameter": D, "thickness": 0.05, "mass": 10.0, "motion": "pushed",
                           "speed": v, "push_depth": BEARING_PUSH_DEPTH}
        doc["contact"] = {"friction": 0.5 if friction is None else float(friction)}
        doc["block"] = {"size": [w, w], "depth": w, "cell_size": D / n, "symmetry": "quarter", "sides": "roller",
                        "bottom": "fixed"}
        doc["output"] = {"timeseries_rate": 500.0}
    else:
        raise ValueError(f"point_case: projectile shape {proj['shape']!r} (allowed: sphere | disc)")
    if block:
        doc["block"].update(block)
    if integrator:
        doc["integrator"] = dict(integrator)
    return parse_impact(doc, source=f"test point {point_id}")


def run_point(point_id: str, n: float, out_root: str | Path, variant: str = "", progress: bool = False,
              device: str | None = None, **kw: Any) -> dict[str, Any]:
    """Run test point ``point_id`` at D/h = ``n`` into ``out_root/<label>/`` (``variant``
    names a bracket run; ``kw`` go to :func:`point_case`); a folder with a summary is read
    back instead; ``device`` e.g. ``"cuda"``. Returns the summary with ``"_dir"`` (the folder)."""
    out = Path(out_root) / point_label(point_id, n, variant)
    s = out / "summary.json"
    if s.is_file():
        d = json.loads(s.read_text(encoding="utf-8"))
    else:
        cfg = point_case(point_id, n, name=point_label(point_id, n, variant), **kw)
        d = run_impact(cfg, out, device=device, progress=progress)
    d["_dir"] = str(out)
    return d


# ---------------------------------------------------------------------------------------
# comparisons
# ---------------------------------------------------------------------------------------
def fit_exponents(d: Sequence[float], rho_b: Sequence[float], H: Sequence[float]) -> dict[str, float]:
    """Least-squares fit ``ln d = c + a ln ρ_b + b ln H``: the density exponent ``a`` and
    the drop exponent ``b`` (law: ½ and ⅓); with one density only, ``b`` alone."""
    y = np.log(np.asarray(d, float))
    X = [np.ones_like(y)]
    dens = len(set(np.round(rho_b, 9))) > 1
    if dens:
        X.append(np.log(np.asarray(rho_b, float)))
    X.append(np.log(np.asarray(H, float)))
    A = np.stack(X, axis=1)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    out = {"drop_exponent": float(coef[-1])}
    if dens:
        out["density_exponent"] = float(coef[1])
    return out


def fit_force_law(ts: Mapping[str, np.ndarray], mass: float, gravity: float) -> dict[str, float] | None:
    """Fit the soil force of a drop to Katsuragi & Durian's law ``F = m v²/d₁ + k z``
    (z depth, v downward speed; from contact to the stop) by linear least squares;
    ``d1_m``, ``k_N_m`` and the fit's relative rms residual."""
    z, v, F = ts["penetration_m"], ts["velocity_mps"], ts["soil_force_N"]
    sel = (z > 0.0) & (v > 0.0)
    if sel.sum() < 5:
        return None
    A = np.stack([v[sel] ** 2, z[sel]], axis=1)
    coef, *_ = np.linalg.lstsq(A, F[sel], rcond=None)
    res = F[sel] - A @ coef
    rms = float(np.sqrt(np.mean(res**2)) / max(np.sqrt(np.mean(F[sel] ** 2)), 1e-30))
    return {"d1_m": float(mass / coef[0]) if coef[0] > 0 else math.inf, "k_N_m": float(coef[1]), "rel_rms": rms}


def fit_linear_drag(ts: Mapping[str, np.ndarray]) -> dict[str, float] | None:
    """Fit the soil force of a drop to ``F = Z v + k z`` (a dashpot ``Z`` plus a
    depth-proportional term; from contact to the stop) by linear least squares: ``Z_N_s_m``,
    ``k_N_m`` and the relative rms residual (compare with :func:`fit_force_law`'s)."""
    z, v, F = ts["penetration_m"], ts["velocity_mps"], ts["soil_force_N"]
    sel = (z > 0.0) & (v > 0.0)
    if sel.sum() < 5:
        return None
    A = np.stack([v[sel], z[sel]], axis=1)
    coef, *_ = np.linalg.lstsq(A, F[sel], rcond=None)
    res = F[sel] - A @ coef
    rms = float(np.sqrt(np.mean(res**2)) / max(np.sqrt(np.mean(F[sel] ** 2)), 1e-30))
    return {"Z_N_s_m": float(coef[0]), "k_N_m": float(coef[1]), "rel_rms": rms}


@dataclass
class SphereRow:
    """One sphere-drop run against the law."""

    point: str
    variant: str
    cells_per_diameter: float
    cell_size_m: float
    drop_height_m: float
    impact_speed_mps: float
    density_kg_m3: float
    mu: float
    rho_g: float
    expected_m: float
    """the law at this soil's μ and ρ_g (m)."""
    expected_range_m: tuple[float, float] | None
    """the file's range (φ′ 22–26°, ρ_g 1450–1600), for the chosen soil only."""
    model_final_m: float
    model_max_m: float
    stopping_time_s: float | None
    stopping_time_ratio: float | None
    peak_force_N: float | None
    peak_force_cfc180_N: float | None
    particles: int
    wall_s: float
    run_dir: str

    @property
    def error(self) -> float:
        return self.model_final_m / self.expected_m - 1.0

    @property
    def total_drop_m(self) -> float:
        return self.drop_height_m + self.model_final_m


def sphere_rows(results: Iterable[Mapping[str, Any]], data: Mapping[str, Any] | None = None) -> list[SphereRow]:
    """Rows of sphere-drop summaries (from :func:`run_point`; variant from the folder name)."""
    data = data if data is not None else load_experiments()
    pts = {p["id"]: p for p in data["test_points"]}
    out = []
    for r in results:
        label = Path(r["_dir"]).name
        pid = label.split("_")[0]
        variant = label.split("_", 2)[2] if label.count("_") >= 2 else ""
        p = pts[pid]
        inp = r["inputs"]
        soil = inp["soil_resolved"]
        mu = math.tan(math.radians(soil["friction_angle"]))
        rho_g = float(soil["density"])
        D = float(inp["diameter_m"])
        rho_b = float(inp["mass_kg"]) / (math.pi * D**3 / 6.0)
        exp = uehara_depth(float(inp["drop_height_m"]), rho_b, D, rho_g, mu)
        rng = tuple(p["expected_penetration_range_m"]) if not variant else None
        out.append(SphereRow(pid, variant, float(inp["cells_per_diameter"]), float(inp["cell_size_m"]),
                             float(inp["drop_height_m"]), float(inp["impact_speed_mps"]), rho_b, mu, rho_g, exp, rng,
                             float(r["final_penetration_m"]), float(r["max_penetration_m"]), r.get("stopping_time_s"),
                             r.get("stopping_time_ratio"), r.get("peak_force_N"), r.get("peak_force_CFC180_N"),
                             int(r["particles"]), float(r["wall_time_s"]), r["_dir"]))
    return out


def bearing_rows(results: Iterable[Mapping[str, Any]], data: Mapping[str, Any] | None = None) -> list[dict[str, Any]]:
    """One row per (push, depth): the pressure at 2 and 5 cm against 20–60 kPa."""
    data = data if data is not None else load_experiments()
    pts = [p for p in data["test_points"] if "penetration_m" in p]
    out = []
    for r in results:
        label = Path(r["_dir"]).name
        pid = label.split("_")[0]
        variant = label.split("_", 2)[2] if label.count("_") >= 2 else ""
        proj = next(p["projectile"] for p in pts if p["id"] == pid)
        for p in pts:
            if p["projectile"] != proj:
                continue
            hit = [b for b in r.get("bearing", []) if abs(b["penetration_m"] - p["penetration_m"]) < 1e-9]
            if not hit:
                continue
            lo, hi = p["expected_bearing_pressure_range_kPa"]
            pk = float(hit[0]["pressure_kPa"])
            out.append({"point": p["id"], "variant": variant, "soil": r["inputs"]["soil"],
                        "diameter_m": float(r["inputs"]["diameter_m"]), "penetration_m": p["penetration_m"],
                        "cells_per_diameter": float(r["inputs"]["cells_per_diameter"]),
                        "cell_size_m": float(r["inputs"]["cell_size_m"]), "pressure_kPa": pk, "range_kPa": (lo, hi),
                        "inside": lo <= pk <= hi, "particles": int(r["particles"]), "wall_s": float(r["wall_time_s"])})
    return out


def _f(v: float | None, fmt: str = "{:.3g}") -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v)


def sphere_table(rows: Sequence[SphereRow]) -> str:
    """Markdown: model against the law per run."""
    lines = ["| point | variant | D/h | h (mm) | h_drop (m) | ρ_b (kg/m³) | law d (mm) | model d (mm) | error | "
             "d_max (mm) | t_stop (ms) | t_stop v₀/d | peak F raw / CFC180 (N) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r.point} | {r.variant or 'chosen'} | {r.cells_per_diameter:.3g} | {1e3 * r.cell_size_m:.3g} | "
                     f"{r.drop_height_m:g} | {r.density_kg_m3:.0f} | {1e3 * r.expected_m:.3g} | "
                     f"{1e3 * r.model_final_m:.3g} | {100 * r.error:+.0f} % | {1e3 * r.model_max_m:.3g} | "
                     f"{_f(None if r.stopping_time_s is None else 1e3 * r.stopping_time_s)} | "
                     f"{_f(r.stopping_time_ratio, '{:.2f}')} | {_f(r.peak_force_N)} / {_f(r.peak_force_cfc180_N)} |")
    return "\n".join(lines) + "\n"


def bearing_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """Markdown: mean pad pressure against Surveyor 3's 20–60 kPa."""
    lines = ["| point | soil | D (m) | D/h | h (mm) | δ (cm) | p̄ model (kPa) | Surveyor 3 (kPa) | inside |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lo, hi = r["range_kPa"]
        lines.append(f"| {r['point']} | {r['soil']} | {r['diameter_m']:g} | {r['cells_per_diameter']:.3g} | "
                     f"{1e3 * r['cell_size_m']:.3g} | {100 * r['penetration_m']:g} | {r['pressure_kPa']:.3g} | "
                     f"{lo:g}–{hi:g} | {'yes' if r['inside'] else 'no'} |")
    return "\n".join(lines) + "\n"


def read_series(run_dir: str | Path) -> dict[str, np.ndarray]:
    """The ``timeseries.csv`` of a run folder."""
    return read_timeseries_csv(Path(run_dir) / "timeseries.csv")
