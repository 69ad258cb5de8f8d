"""The grid-convergence table of several cases from their ``regolith converge`` folders
(docs/convergence.md, "The five cases").

    python3 tools/convergence_table.py RUNS/converge_case_01 RUNS/converge_case_04 ... \
        [--quantities axial,axial_cfc180,bending,bending_cfc180,penetration,rebound] \
        [--png docs/img/convergence_cases.png] [--csv docs/results/convergence_cases.csv]

Prints a Markdown table per case: per quantity the value at every level, the observed
order, the Richardson value, the GCI of the finest level and the verdict, then the gap
and CFL checks at the finest level. ``--png`` draws each quantity against the cell size,
one line per case, normalised by its Richardson value (by the finest level's value where
there is none); the grey band is ±5 %.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from regolith_sim.io.figures import new_figure, save_png  # noqa: E402
from regolith_sim.study.converge import DEFAULT_QUANTITIES  # noqa: E402

DEFAULT = ("axial", "axial_cfc180", "bending", "bending_cfc180", "penetration", "rebound")
SCALE = {"N": (1e-3, "kN"), "N·m": (1e-3, "kN·m"), "Nm": (1e-3, "kN·m"), "m": (1e2, "cm"), "m/s": (1.0, "m/s")}


def _unit(q: dict) -> tuple[float, str]:
    return SCALE.get(q.get("unit") or "", (1.0, q.get("unit") or "-"))


def _fmt(v, k: float = 1.0, digits: int = 4) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v * k:.{digits}g}"


def load(folder: Path) -> dict:
    p = folder / "convergence.json"
    if not p.is_file():
        raise SystemExit(f"error: {p}: no convergence.json (run regolith converge into {folder} first)")
    return json.loads(p.read_text())


def rows(docs: list[dict], quantities) -> list[dict]:
    out = []
    for d in docs:
        for name in quantities:
            label = DEFAULT_QUANTITIES[name][0] if name in DEFAULT_QUANTITIES else name
            q = d["quantities"].get(label)
            if q is None:
                continue
            k, unit = _unit(q)
            checks = {c["label"].split()[0].lower(): c for c in d.get("checks", []) if c["quantity"] == q["name"]}
            out.append({"case": d["case"], "quantity": name, "unit": unit, "h_m": q["h"],
                        "values": [None if v is None else v * k for v in q["values"]],
                        "order": q.get("order"), "richardson": None if q.get("extrapolated") is None
                        else q["extrapolated"] * k, "gci_pct": None if q.get("gci_fine") is None
                        else 100.0 * q["gci_fine"], "verdict": q["verdict"],
                        "gap_pct": None if "gap" not in checks else 100.0 * checks["gap"]["rel_change"],
                        "cfl_pct": None if "cfl" not in checks else 100.0 * checks["cfl"]["rel_change"]})
    return out


def markdown(rs: list[dict]) -> str:
    if not rs:
        return ""
    hs = rs[0]["h_m"][::-1]  # coarse to fine
    head = ("| case | quantity | " + " | ".join(f"h = {h * 1e3:g} mm" for h in hs)
            + " | order p | Richardson | GCI | gap check | CFL check | verdict |")
    lines = [head, "|" + "---|" * (len(hs) + 8)]
    for r in rs:
        vals = " | ".join(_fmt(v) for v in r["values"][::-1])
        gap = "–" if r["gap_pct"] is None else f"{r['gap_pct']:+.2f} %"
        cfl = "–" if r["cfl_pct"] is None else f"{r['cfl_pct']:+.2f} %"
        lines.append(f"| {r['case']} | {r['quantity']} [{r['unit']}] | {vals} | {_fmt(r['order'], digits=3)} | "
                     f"{_fmt(r['richardson'])} | {_fmt(r['gci_pct'], digits=3)} % | {gap} | {cfl} | {r['verdict']} |")
    return "\n".join(lines) + "\n"


def plot(rs: list[dict], quantities, png: Path) -> None:
    qs = [q for q in quantities if any(r["quantity"] == q for r in rs)]
    n = len(qs)
    cols = 3 if n > 4 else 2
    fig, axes = new_figure(math.ceil(n / cols), cols, (4.2 * cols, 3.2 * math.ceil(n / cols)))
    axes = list(getattr(axes, "flat", [axes]))
    for ax, q in zip(axes, qs):
        for r in (r for r in rs if r["quantity"] == q):
            ref = r["richardson"] or r["values"][0]  # no Richardson value: the finest level's
            h = [x * 1e3 for x in r["h_m"]]
            y = [None if v is None or not ref else v / ref for v in r["values"]]
            ax.plot(h, y, "o-", label=r["case"])
        ax.set_xscale("log", base=2)
        ticks = sorted({x * 1e3 for r in rs if r["quantity"] == q for x in r["h_m"]})
        ax.set_xticks(ticks, [f"{x:g}" for x in ticks])
        ax.minorticks_off()
        ax.invert_xaxis()
        ax.set_xlabel("cell size h [mm]")
        ax.set_ylabel("value / Richardson value (or finest)")
        ax.set_title(q, fontsize=9)
        ax.axhspan(0.95, 1.05, color="0.9", zorder=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[n:]:
        ax.set_visible(False)
    save_png(fig, png)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--quantities", default=",".join(DEFAULT))
    ap.add_argument("--png", type=Path, default=None)
    ap.add_argument("--csv", type=Path, default=None)
    a = ap.parse_args(argv)
    qs = [q.strip() for q in a.quantities.split(",") if q.strip()]
    docs = [load(f) for f in a.folders]
    rs = rows(docs, qs)
    for d in docs:  # one table a case: the cases' ladders may have different levels
        print(markdown([r for r in rs if r["case"] == d["case"]]))
    if a.csv:
        a.csv.parent.mkdir(parents=True, exist_ok=True)
        with a.csv.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["case", "quantity", "unit", "cell_sizes_mm", "values", "order", "richardson", "gci_pct",
                        "gap_check_pct", "cfl_check_pct", "verdict"])
            for r in rs:  # cell sizes and values finest first, ';'-separated (the ladders differ in levels)
                w.writerow([r["case"], r["quantity"], r["unit"], ";".join(f"{h * 1e3:g}" for h in r["h_m"]),
                            ";".join("" if v is None else f"{v:.6g}" for v in r["values"]), r["order"],
                            r["richardson"], r["gci_pct"], r["gap_pct"], r["cfl_pct"], r["verdict"]])
    if a.png:
        plot(rs, qs, a.png)
    return 0


if __name__ == "__main__":
    sys.exit(main())
