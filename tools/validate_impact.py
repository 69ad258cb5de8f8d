"""Run the impact-experiment test points (regolith_sim/data/impact/experiments.toml) and
compare them with the experiments (docs/impact_experiments.md, "Results").

    # runs (one folder per point and cell size under OUT; finished folders are skipped)
    python3 tools/validate_impact.py run --points SD4 SD5 SD6 --n 4 5.657 8 --out OUT
    python3 tools/validate_impact.py run --points SD5 --n 8 --variant phi22 --set friction_angle=22 --out OUT
    python3 tools/validate_impact.py run --points FB1 FB3 FB5 --n 8 --out OUT
    python3 tools/validate_impact.py run --points FB1 --n 8 --soil soil2 --variant soil2 --out OUT
    # tables (Markdown), the convergence of each ladder, the plots
    python3 tools/validate_impact.py report --out OUT [--png docs/img/impact_validation.png] [--json OUT/report.json]

``--n`` is the number of cells per impactor diameter (D/h); ``--device cuda`` runs on a GPU.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from regolith_sim.io.figures import new_figure, save_png  # noqa: E402
from regolith_sim.study.convergence import grid_convergence  # noqa: E402
from regolith_sim.verification import impact_validation as iv  # noqa: E402


def _set(pairs):
    out = {}
    for p in pairs or []:
        k, _, v = p.partition("=")
        out[k.strip()] = float(v)
    return out


def cmd_run(a) -> int:
    kw = {}
    if a.set:
        kw["soil_overrides"] = _set(a.set)
    if a.soil:
        kw["soil"] = a.soil
    if a.ppc:
        kw["block"] = {"ppc": a.ppc}
    if a.bulk_viscosity:
        kw["integrator"] = {"bulk_viscosity": list(a.bulk_viscosity)}
    for pid in a.points:
        for n in a.n:
            r = iv.run_point(pid, n, a.out, variant=a.variant, progress=a.progress, device=a.device, **kw)
            print(json.dumps({"point": pid, "n": n, "variant": a.variant, "final_mm": 1e3 * r["final_penetration_m"],
                              "max_mm": 1e3 * r["max_penetration_m"], "t_stop_ms": None if r.get("stopping_time_s") is None
                              else 1e3 * r["stopping_time_s"], "bearing": r.get("bearing"),
                              "particles": r["particles"], "wall_s": round(r["wall_time_s"], 1)}), flush=True)
    return 0


def _load(out: Path):
    res = []
    for s in sorted(out.glob("*/summary.json")):
        d = json.loads(s.read_text())
        d["_dir"] = str(s.parent)
        res.append(d)
    return res


def cmd_report(a) -> int:
    out = Path(a.out)
    res = _load(out)
    spheres = [r for r in res if r["inputs"]["shape"] == "sphere"]
    discs = [r for r in res if r["inputs"]["shape"] == "disc"]
    report: dict = {}
    srows = iv.sphere_rows(spheres)
    srows.sort(key=lambda r: (r.variant, r.point, r.cells_per_diameter))
    print("## Sphere drops\n")
    print(iv.sphere_table(srows))
    # convergence per point (chosen soil)
    ladders = defaultdict(list)
    for r in srows:
        ladders[(r.point, r.variant)].append(r)
    print("\n## Convergence (sphere drops)\n")
    print("| point | variant | D/h | d (mm) | p | Richardson d (mm) | GCI | verdict |\n|---|---|---|---|---|---|---|---|")
    conv = {}
    for (pid, var), rs in sorted(ladders.items()):
        if len(rs) < 2:
            continue
        rs.sort(key=lambda r: r.cell_size_m)
        g = grid_convergence([r.cell_size_m for r in rs], [r.model_final_m for r in rs], name=f"{pid} d", unit="m")
        conv[(pid, var)] = g
        print(f"| {pid} | {var or 'chosen'} | {' / '.join(f'{r.cells_per_diameter:.3g}' for r in rs)} | "
              f"{' / '.join(f'{1e3 * r.model_final_m:.3g}' for r in rs)} | {iv._f(g.order, '{:.2f}')} | "
              f"{iv._f(None if g.extrapolated is None else 1e3 * g.extrapolated)} | "
              f"{iv._f(None if g.gci_fine is None else 100 * g.gci_fine, '{:.1f} %')} | {g.verdict} |")
        report[f"convergence_{pid}_{var or 'chosen'}"] = g.as_dict()
    # exponents at each D/h where all three heights of a sphere ran
    print("\n## Fitted exponents (chosen soil)\n")
    print("| D/h | steel: b (H) | wood: b (H) | both: a (ρ_b) | both: b (H) |\n|---|---|---|---|---|")
    by_n = defaultdict(list)
    for r in srows:
        if not r.variant:
            by_n[round(r.cells_per_diameter, 3)].append(r)
    for nn, rs in sorted(by_n.items()):
        cells = []
        for dens in (7800.0, 700.0):
            sub = [r for r in rs if abs(r.density_kg_m3 - dens) < 1.0]
            cells.append(iv.fit_exponents([r.model_final_m for r in sub], [r.density_kg_m3 for r in sub],
                                          [r.total_drop_m for r in sub])["drop_exponent"] if len(sub) >= 2 else None)
        both = iv.fit_exponents([r.model_final_m for r in rs], [r.density_kg_m3 for r in rs],
                                [r.total_drop_m for r in rs]) if len({r.density_kg_m3 for r in rs}) > 1 and len(rs) >= 3 \
            else {}
        print(f"| {nn:g} | {iv._f(cells[0], '{:.3f}')} | {iv._f(cells[1], '{:.3f}')} | "
              f"{iv._f(both.get('density_exponent'), '{:.3f}')} | {iv._f(both.get('drop_exponent'), '{:.3f}')} |")
        report[f"exponents_Dh{nn:g}"] = {"steel_drop": cells[0], "wood_drop": cells[1], **both}
    # force-law fit of the steel spheres
    print("\n## Force laws: m v²/d₁ + k z (Katsuragi & Durian) and Z v + k z (a dashpot)\n")
    print("| point | variant | D/h | d₁ (mm) | k (N/m) | rms | Z (N s/m) | k (N/m) | rms | m v₀/Z (mm) |\n"
          "|---|---|---|---|---|---|---|---|---|---|")
    for r in srows:
        ts = iv.read_series(r.run_dir)
        m = r.density_kg_m3 * math.pi * 0.0254**3 / 6.0
        fit = iv.fit_force_law(ts, m, 9.81)
        lin = iv.fit_linear_drag(ts)
        if fit and lin:
            print(f"| {r.point} | {r.variant or 'chosen'} | {r.cells_per_diameter:.3g} | {1e3 * fit['d1_m']:.3g} | "
                  f"{fit['k_N_m']:.4g} | {fit['rel_rms']:.2f} | {lin['Z_N_s_m']:.3g} | {lin['k_N_m']:.4g} | "
                  f"{lin['rel_rms']:.2f} | {1e3 * m * r.impact_speed_mps / lin['Z_N_s_m']:.3g} |")
            report[f"force_law_{r.point}_{r.variant or 'chosen'}_Dh{r.cells_per_diameter:.3g}"] = {"kd": fit,
                                                                                                 "linear": lin}
    brows = iv.bearing_rows(discs)
    brows.sort(key=lambda r: (r["variant"], r["point"], r["cells_per_diameter"]))
    if brows:
        print("\n## Footpad bearing\n")
        print(iv.bearing_table(brows))
    report["spheres"] = [dict(r.__dict__, error=r.error) for r in srows]
    report["bearing"] = brows
    if a.json:
        Path(a.json).write_text(json.dumps(report, indent=1, default=str) + "\n")
    if a.png:
        _plot(srows, brows, Path(a.png), out)
    return 0


def _plot(srows, brows, png: Path, out: Path) -> None:
    fig, ax = new_figure(1, 3, (13.0, 4.0))
    a = ax[0, 0]
    for dens, c, lab in ((7800.0, "k", "steel"), (700.0, "tab:brown", "wood")):
        rs = [r for r in srows if not r.variant and abs(r.density_kg_m3 - dens) < 1.0]
        for nn in sorted({round(r.cells_per_diameter, 3) for r in rs}):
            sub = sorted([r for r in rs if round(r.cells_per_diameter, 3) == nn], key=lambda r: r.drop_height_m)
            a.plot([r.total_drop_m for r in sub], [1e3 * r.model_final_m for r in sub], "o-", color=c,
                   alpha=0.35 + 0.65 * nn / 8.0, label=f"{lab}, model D/h = {nn:g}")
        if rs:
            hh = np.geomspace(0.04, 0.9, 30)
            r0 = rs[0]
            law = [iv.uehara_depth(x, dens, 0.0254, r0.rho_g, r0.mu) for x in hh]
            a.plot(hh + np.asarray(law), 1e3 * np.asarray(law), "--", color=c, label=f"{lab}, Uehara law")
    a.set_xscale("log")
    a.set_yscale("log")
    a.set_xlabel("total drop H = h + d [m]")
    a.set_ylabel("final depth d [mm]")
    a.legend(fontsize=6)
    a.grid(alpha=0.3, which="both")
    a = ax[0, 1]
    for pid, mk in (("SD4", "v"), ("SD5", "o"), ("SD6", "^")):
        rs = sorted([r for r in srows if r.point == pid and not r.variant and r.stopping_time_ratio is not None],
                    key=lambda r: r.cells_per_diameter)
        if rs:
            a.plot([r.cells_per_diameter for r in rs], [r.stopping_time_ratio for r in rs], mk + "-",
                   color="tab:brown", label=f"{pid} (h_drop = {rs[0].drop_height_m:g} m)")
    a.axhspan(2.0, 4.0, color="tab:green", alpha=0.15, label="2-4 (acceptance)")
    a.axhline(3.0, color="tab:green", ls="--", lw=1, label="Ambroso 2005b: 3")
    a.set_xlabel("cells per diameter D/h")
    a.set_ylabel("t_stop v0 / d (wooden spheres)")
    a.legend(fontsize=7)
    a.grid(alpha=0.3)
    a = ax[0, 2]
    for var, mk in (("", "o"), ("soil2", "s"), ("soil3", "^")):
        rs = [r for r in brows if r["variant"] == var]
        for dd, c in ((0.02, "tab:blue"), (0.05, "tab:red")):
            sub = sorted([r for r in rs if abs(r["penetration_m"] - dd) < 1e-9 and round(r["cells_per_diameter"]) == 8],
                         key=lambda r: r["diameter_m"])
            if sub:
                a.plot([r["diameter_m"] for r in sub], [r["pressure_kPa"] for r in sub], mk + "-", color=c,
                       label=f"{var or 'soil1'}, δ = {100 * dd:g} cm")
    dd_ = np.linspace(0.2, 0.3, 11)
    E, nu = 180e3, 0.25  # soil 1: the rigid disc on an elastic half-space, p = 4 E delta / (pi D (1 - nu^2))
    for dd, c in ((0.02, "tab:blue"), (0.05, "tab:red")):
        a.plot(dd_, 4 * E * dd / (np.pi * dd_ * (1 - nu**2)) / 1e3, ":", color=c, lw=1,
               label=f"soil1 elastic half-space, {100 * dd:g} cm")
    a.axhspan(20.0, 60.0, color="0.85", label="Surveyor 3: 20-60 kPa")
    a.set_yscale("log")
    a.set_xlabel("disc diameter D [m]")
    a.set_ylabel("mean pressure [kPa] (D/h = 8)")
    a.legend(fontsize=6)
    a.grid(alpha=0.3, which="both")
    save_png(fig, png, dpi=100)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--points", nargs="+", required=True)
    r.add_argument("--n", type=float, nargs="+", default=[8.0], help="cells per impactor diameter")
    r.add_argument("--out", required=True)
    r.add_argument("--variant", default="")
    r.add_argument("--set", nargs="*", help="soil overrides, e.g. friction_angle=22 youngs_modulus=3000 (file units)")
    r.add_argument("--soil", default=None, help="a soil preset replacing the material (bearing bracket)")
    r.add_argument("--bulk-viscosity", type=float, nargs=2, default=None, help="linear and quadratic coefficients")
    r.add_argument("--ppc", type=int, default=None, help="particles per cell per direction (default 2)")
    r.add_argument("--device", default=None)
    r.add_argument("--progress", action="store_true")
    p = sub.add_parser("report")
    p.add_argument("--out", required=True)
    p.add_argument("--png", default=None)
    p.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    return cmd_run(a) if a.cmd == "run" else cmd_report(a)


if __name__ == "__main__":
    raise SystemExit(main())
