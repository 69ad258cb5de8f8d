"""Collect the results of the paper matrix and the convergence runs into docs/results/.

    python tools/make_results.py --paper runs/paper \
        --convergence paper=runs/c07_paper fine=runs/c07_fine finer=runs/c07_finer \
        --domain runs/c07_x2 --out docs/results [--fine runs/fine] [--finer runs/finer] \
        [--honeycomb runs/hc] [--previous-convergence docs/results/convergence_previous_coupling.csv]

Writes (all small, meant for git): ``summary_paper.csv`` (the matrix summary),
``fig10_slope.png``, ``fig11_vertical_speed.png``, ``fig12_horizontal_speed.png``
(maxima of Legs 1 and 3), ``soil3_slopes_*.png`` (Figs. 6, 8, 9 for cases 7–9),
``convergence.csv`` + ``convergence.png`` (case 7 peak leg loads vs cell size),
``domain.csv`` (case 7 on the lander box and on the box doubled horizontally),
``summary_fine.csv`` + ``fine/`` (the matrix at 0.05 m), ``summary_finer.csv`` + ``finer/``
(at 0.025 m), ``matrix_resolution.png`` (the matrix's peaks at every resolution given, by
case) and ``results.json`` with every
number quoted in docs/results/README.md (entries not made again by a call are kept).
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path

import numpy as np


def _leg_peaks(summary: dict) -> dict[str, float]:
    out = {}
    for leg in summary["legs"]:
        k = leg["leg"]
        out[f"leg{k}_max_axial_compression_N"] = float(leg["max_axial_compression_N"])
        out[f"leg{k}_max_abs_bending_moment_Nm"] = float(leg["max_abs_bending_moment_Nm"])
        out[f"leg{k}_max_penetration_m"] = float(leg["max_penetration_m"])
    return out


def _write_csv(path: Path, rows: list[dict]) -> None:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def _plot_matrix_resolution(levels, path: Path, plt) -> None:
    """Peaks of Legs 1 and 3 and Leg 1's penetration for every case, one marker per resolution."""
    fig, ax = plt.subplots(3, 1, figsize=(10, 8.5), sharex=True)
    items = (("leg1_max_axial_compression_N", 1e-3, "Leg 1 max axial [kN]"),
             ("leg3_max_axial_compression_N", 1e-3, "Leg 3 max axial [kN]"),
             ("leg1_max_penetration_m", 1e2, "Leg 1 max penetration [cm]"))
    for j, (label, f) in enumerate(levels):
        with f.open() as fh:
            rows = [r for r in csv.DictReader(fh) if r.get("status", "ok") == "ok"]
        x = np.array([int(r["case"].split("_")[-1]) for r in rows]) + (j - (len(levels) - 1) / 2) * 0.2
        for a_, (col, scale, _) in zip(ax, items):
            a_.plot(x, [float(r[col]) * scale for r in rows], "os^"[j % 3], label=label)
    for a_, (_, _, ylab) in zip(ax, items):
        a_.set_ylabel(ylab)
        a_.grid(True, alpha=0.3)
    ax[0].legend(ncol=len(levels))
    ax[-1].set_xlabel("case (Table 3 No.)")
    ax[-1].set_xticks(range(1, 22))
    fig.suptitle("The 21 paper cases at each resolution (maxima over 1.0 s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paper", type=Path, help="matrix output folder of cases/paper")
    ap.add_argument("--honeycomb", type=Path, help="matrix output folder of cases/paper_honeycomb")
    ap.add_argument("--fine", type=Path, help="matrix output folder of cases/paper at `fine`")
    ap.add_argument("--finer", type=Path, help="matrix output folder of cases/paper at `finer`")
    ap.add_argument("--convergence", nargs="*", default=[], help="label=run_dir of case 7 at each resolution")
    ap.add_argument("--domain", type=Path, help="run folder of case 7 on the doubled domain")
    ap.add_argument("--previous-convergence", type=Path,
                    help="convergence.csv of an earlier code version, drawn as hollow grey markers")
    ap.add_argument("--out", type=Path, default=Path("docs/results"))
    a = ap.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from regolith_sim.io.plots import plot_matrix_summary, plot_run

    out = a.out
    out.mkdir(parents=True, exist_ok=True)
    # entries of an earlier call that this one does not make again are kept
    prev_res = out / "results.json"
    res: dict = json.loads(prev_res.read_text()) if prev_res.is_file() else {}
    if a.paper:
        res["figures"] = []
        shutil.copy(a.paper / "summary.csv", out / "summary_paper.csv")
        for p in plot_matrix_summary(a.paper / "summary.csv", out):
            res.setdefault("figures", []).append(p.name)
        runs = [a.paper / f"case_{i:02d}" for i in (7, 8, 9)]
        if all((r / "timeseries.csv").is_file() for r in runs):
            for p in plot_run(runs, out / "soil3_slopes", labels=["α = 0°", "α = 5°", "α = 15°"]):
                res.setdefault("figures", []).append(str(p.relative_to(out)))
        res["paper"] = {}
        for d in sorted(a.paper.glob("case_*")):
            s = d / "summary.json"
            if s.is_file():
                sj = json.loads(s.read_text())
                res["paper"][d.name] = {**_leg_peaks(sj), "wall_time_s": sj.get("wall_time_s"),
                                        "steps": sj.get("steps"), "tipped": sj.get("tipped"),
                                        "max_body_acceleration_g": sj.get("max_body_acceleration_g")}
    for key, src, csv_name, sub, full in (("honeycomb", a.honeycomb, "summary_paper_honeycomb.csv", "honeycomb", False),
                                          ("fine", a.fine, "summary_fine.csv", "fine", True),
                                          ("finer", a.finer, "summary_finer.csv", "finer", True)):
        if src is None:
            continue
        shutil.copy(src / "summary.csv", out / csv_name)
        (out / sub).mkdir(exist_ok=True)
        plot_matrix_summary(src / "summary.csv", out / sub)
        res[key] = {}
        for d in sorted(src.glob("case_*")):
            s = d / "summary.json"
            if s.is_file():
                sj = json.loads(s.read_text())
                res[key][d.name] = _leg_peaks(sj)
                if full:
                    res[key][d.name].update(wall_time_s=sj.get("wall_time_s"), steps=sj.get("steps"),
                                            tipped=sj.get("tipped"))
    levels = [(lab, out / f) for lab, f in (("paper, 0.1 m", "summary_paper.csv"), ("fine, 0.05 m", "summary_fine.csv"),
                                            ("finer, 0.025 m", "summary_finer.csv")) if (out / f).is_file()]
    if len(levels) > 1:
        _plot_matrix_resolution(levels, out / "matrix_resolution.png", plt)
    if a.convergence:
        rows = []
        for item in a.convergence:
            label, path = item.split("=", 1)
            sj = json.loads((Path(path) / "summary.json").read_text())
            rows.append({"resolution": label, "cell_size_m": sj["inputs"].get("cell_size_m"),
                         "particles": sj["inputs"].get("particles"), "steps": sj.get("steps"),
                         "wall_time_s": sj.get("wall_time_s"), **_leg_peaks(sj)})
        _write_csv(out / "convergence.csv", rows)
        res["convergence"] = rows
        h = np.array([r["cell_size_m"] for r in rows], dtype=float)
        fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
        for k, style in ((1, "o-"), (3, "s--")):
            ax[0].plot(h, [r[f"leg{k}_max_axial_compression_N"] / 1e3 for r in rows], style, label=f"Leg {k}")
            ax[1].plot(h, [r[f"leg{k}_max_abs_bending_moment_Nm"] / 1e3 for r in rows], style, label=f"Leg {k}")
        if a.previous_convergence is not None:
            with a.previous_convergence.open() as fh:
                prev = list(csv.DictReader(fh))
            hp = np.array([float(r["cell_size_m"]) for r in prev])
            for k, mk in ((1, "o"), (3, "s")):
                kw = dict(ls=":", color="0.5", mfc="none", label=f"Leg {k}, previous coupling")
                ax[0].plot(hp, [float(r[f"leg{k}_max_axial_compression_N"]) / 1e3 for r in prev], marker=mk, **kw)
                ax[1].plot(hp, [float(r[f"leg{k}_max_abs_bending_moment_Nm"]) / 1e3 for r in prev], marker=mk, **kw)
        ax[0].set_ylabel("max axial compression [kN]")
        ax[1].set_ylabel("max |bending moment| [kN·m]")
        for x in ax:
            x.set_xlabel("cell size h [m]")
            x.set_xscale("log")
            x.grid(True, alpha=0.3)
            x.legend()
        fig.suptitle("Case 7 (soil 3, 2 m/s, flat): peak primary-strut loads vs cell size")
        fig.tight_layout()
        fig.savefig(out / "convergence.png", dpi=120)
        plt.close(fig)
    if a.domain:
        base = next((r for r in res.get("convergence", []) if r["resolution"] == "paper"), None)
        sj = json.loads((a.domain / "summary.json").read_text())
        big = {"domain": "9.6 m x 9.6 m", **_leg_peaks(sj), "wall_time_s": sj.get("wall_time_s")}
        rows = [big]
        if base is not None:
            small = {"domain": "4.8 m x 4.8 m", **{k: v for k, v in base.items() if k.startswith("leg")}}
            rows = [small, big]
            change = {}
            for k in small:
                if k.startswith("leg") and "penetration" not in k and abs(small[k]) > 0:
                    change[k] = (big[k] - small[k]) / small[k]
            res["domain_change_rel"] = change
        _write_csv(out / "domain.csv", rows)
        res["domain"] = rows
    (out / "results.json").write_text(json.dumps(res, indent=1, default=float) + "\n")
    print(json.dumps({k: v for k, v in res.items() if k in ("domain_change_rel", "convergence")}, indent=1,
                     default=float))


if __name__ == "__main__":
    main()
