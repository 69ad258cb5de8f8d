"""Tables and figure of the localisation study (docs/localisation.md).

Reads the JSON lines of ``tools/contact_surrogate.py --json ... --diag ...`` (one or more
files; a later line replaces an earlier one of the same soil, variant and cell size),
groups the runs by soil and variant (soil keys such as ``relaxation_time``, penalty
factor, CFL, ...), and prints per group the penetration, the peak axial force (raw and
CFC 180) and the rim-band measures per cell size, with the grid convergence of the three
finest levels (``regolith_sim.study.convergence.grid_convergence``: observed order,
Richardson limit, GCI, verdict). The figure shows per soil the penetration ladders, the
rim band's peak plastic strain and width against the cell size (with the lengths 3 h and
c_s τ), the penetration against the relaxation time at fixed cell sizes, and, when
``--fields`` names the folder of the ``.npz`` files, the plastic strain in the symmetry
plane at the finest levels.

    python tools/plot_localisation.py docs/img/localisation.jsonl [more.jsonl ...]
        [--fields /tmp/diag] [--out docs/img/localisation.png] [--markdown] [--no-plot]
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

from regolith_sim.config.soil import Soil  # noqa: E402
from regolith_sim.study.convergence import grid_convergence  # noqa: E402

_DEFAULTS = dict(stiffness_scale=1.0, ppc=2, bulk_viscosity=None, block=0.6, sides="absorbing", bottom="absorbing",
                 g2p="fast")
RATE_INDEPENDENT = "rate-independent (default)"


def variant(r: dict) -> str:
    """A short label of what a run changes against the default surrogate."""
    tags = [f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in sorted(r.get("soil_keys", {}).items())]
    for k, d in _DEFAULTS.items():
        v = r.get(k, d)
        if k == "block" and v is not None and abs(v - d) < 1e-9:
            continue
        if v != d:
            tags.append(f"{k} = {v}")
    if abs(r.get("cfl", 0.3) - 0.3) > 1e-9:
        tags.append(f"CFL {r['cfl']:g}")
    return ", ".join(tags) if tags else RATE_INDEPENDENT


def relaxation_time(r: dict) -> float:
    """τ (s) of a run: its soil key ``relaxation_time``, else 0."""
    return float(r.get("soil_keys", {}).get("relaxation_time", 0.0))


def shear_wave_speed(soil: str, soil_keys: dict | None = None) -> float:
    """c_s = sqrt(G / ρ) (m/s) of the preset ``soil`` with ``soil_keys`` (file units) over it."""
    si = Soil.parse({"preset": soil, **(soil_keys or {})}).si()
    return math.sqrt(si.shear_modulus_pa / si.density)


def load(paths) -> dict[tuple[str, str], dict[float, dict]]:
    """Runs grouped by (soil, variant) and cell size; files in order, the last line of a
    (soil, variant, h) wins."""
    groups: dict[tuple[str, str], dict[float, dict]] = defaultdict(dict)
    for path in [paths] if isinstance(paths, (str, Path)) else paths:
        for line in Path(path).read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                groups[(r["soil"], variant(r))][round(r["h"], 6)] = r
    return groups


QUANTITIES = (("penetration_m", "penetration", "cm", 100.0),
              ("peak_axial_N", "peak axial force", "kN", 1e-3),
              ("peak_axial_cfc180_N", "peak axial force CFC 180", "kN", 1e-3))


def convergence_rows(by_h: dict[float, dict]) -> list[dict]:
    """Per quantity: the values per cell size and, with three levels or more, the grid
    convergence of the three finest."""
    hs = sorted(by_h)
    out = []
    for key, name, unit, fac in QUANTITIES:
        vals = [fac * by_h[h][key] for h in hs]
        res = grid_convergence(hs, vals, name=name, unit=unit) if len(hs) >= 3 else None
        out.append(dict(name=name, unit=unit, h=hs, values=vals, res=res))
    return out


def _table(header: list[str], rows: list[list[str]], markdown: bool) -> str:
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)
    w = [max(len(c) for c in col) for col in zip(header, *rows)]
    return "\n".join("  ".join(c.rjust(n) for c, n in zip(r, w)) for r in [header, *rows])


def report(groups, markdown: bool = False) -> None:
    for (soil, var), by_h in sorted(groups.items()):
        hs = sorted(by_h)
        print(f"\n### {soil}, {var}\n")
        rows = []
        for h in hs[::-1]:
            r = by_h[h]
            band = ([f"{r['band_peak_eps_p']:.3f}", f"{100 * r['band_fwhm_m']:.1f}"] if "band_peak_eps_p" in r
                    else ["–", "–"])
            mx = f"{r['eps_p_max']:.3f}" if "eps_p_max" in r else "–"
            rows.append([f"{h:g}", f"{100 * r['penetration_m']:.2f}", f"{r['peak_axial_N'] / 1e3:.3f}",
                         f"{r['peak_axial_cfc180_N'] / 1e3:.3f}", *band, mx, f"{r['rebound_mps']:.3f}",
                         str(r["steps"]), f"{r['wall_s']:.0f}"])
        print(_table(["h (m)", "penetration (cm)", "peak (kN)", "CFC 180 (kN)", "rim band peak ε_p",
                      "band FWHM (cm)", "max ε_p", "rebound (m/s)", "steps", "wall (s)"], rows, markdown))
        conv = [c for c in convergence_rows(by_h) if c["res"] is not None]
        if conv:
            rows = []
            for c in conv:
                g = c["res"]
                lim = f"{g.extrapolated:.3f} {c['unit']}" if g.extrapolated is not None else "–"
                gci = f"{100 * g.gci_fine:.1f} %" if g.gci_fine is not None else "–"
                order = f"{g.order:.2f}" if g.order is not None else "–"
                three = " / ".join(f"{v:.3f}" for v in g.values[2::-1])
                rows.append([c["name"], f"{three} {c['unit']} (h = {g.h[2]:g}/{g.h[1]:g}/{g.h[0]:g})", order, lim,
                             gci, g.verdict])
            print()
            print(_table(["quantity", "finest three", "order", "limit", "GCI", "verdict"], rows, markdown))


def _field(ax, f: Path, vmax: float):
    d = np.load(f)
    x, x0, e, v0 = d["x"], d["x0"], d["eps_p"], d["volume0"]
    cx, cy = d["axis_xy"]
    zs = float(d["surface_z"])
    dp = float(np.cbrt(v0.min()))
    m = (x0[:, 1] - cy) < dp  # the particle layer on the symmetry plane y = cy
    o = np.argsort(e[m])  # the strained particles on top
    sc = ax.scatter((x[m, 0] - cx)[o], (x[m, 2] - zs)[o], c=e[m][o], s=(dp * 330) ** 2, cmap="magma", vmin=0.0,
                    vmax=vmax, marker="s", linewidths=0, rasterized=True)
    ax.set_xlim(0.0, 0.4)
    ax.set_ylim(-0.4, 0.03)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=6)
    return sc


def _axis_h(ax, hs_all, ylabel):
    ax.set_xscale("log")
    ax.set_xticks(hs_all, [f"{h:g}" for h in hs_all])
    ax.minorticks_off()
    ax.set_xlabel("cell size h (m)", fontsize=7)
    ax.set_ylabel(ylabel, fontsize=7)
    ax.tick_params(labelsize=6)
    ax.grid(alpha=0.3)


def plot(groups, out: Path, fields: Path | None, field_sets: list[tuple[str, str]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    soils = sorted({s for s, _ in groups})
    hs_all = sorted({h for by_h in groups.values() for h in by_h})
    field_rows = (len(field_sets) + 3) // 4 if fields else 0
    fig = plt.figure(figsize=(13.0, 3.2 * len(soils) + 2.6 * field_rows))
    gs = fig.add_gridspec(len(soils) + field_rows, 4, hspace=0.5, wspace=0.32,
                          height_ratios=[1.0] * len(soils) + [0.85] * field_rows)
    for row, soil in enumerate(soils):
        a_pen, a_pk, a_w, a_tau = (fig.add_subplot(gs[row, j]) for j in range(4))
        tau_pen: dict[float, list[tuple[float, float]]] = defaultdict(list)
        for (s, var), by_h in sorted(groups.items()):
            if s != soil:
                continue
            hs = sorted(by_h)
            r0 = by_h[hs[0]]
            only_tau = var == RATE_INDEPENDENT or var.startswith("relaxation_time") and "," not in var
            if only_tau:
                for h in hs:
                    tau_pen[h].append((relaxation_time(by_h[h]), 100 * by_h[h]["penetration_m"]))
            if len(hs) < 3 or not only_tau and len(hs) < 4:
                continue
            ln = a_pen.plot(hs, [100 * by_h[h]["penetration_m"] for h in hs], "o-", ms=3, label=var)[0]
            hb = [h for h in hs if "band_peak_eps_p" in by_h[h]]
            if hb:
                a_pk.plot(hb, [by_h[h]["band_peak_eps_p"] for h in hb], "o-", ms=3, color=ln.get_color())
                a_w.plot(hb, [100 * by_h[h]["band_fwhm_m"] for h in hb], "o-", ms=3, color=ln.get_color())
            tau = relaxation_time(r0)
            if tau > 0.0:
                lc = 100 * shear_wave_speed(soil, r0.get("soil_keys")) * tau
                a_w.axhline(lc, color=ln.get_color(), ls="--", lw=0.8)
                a_w.annotate(f"c_s τ = {lc:.1f} cm", (hs_all[-1], lc), fontsize=5.5, color=ln.get_color(),
                             ha="right", va="bottom")
        _axis_h(a_pen, hs_all, f"{soil}: max. penetration (cm)")
        _axis_h(a_pk, hs_all, "rim band: peak ε_p")
        _axis_h(a_w, hs_all, "rim band: FWHM (cm)")
        a_w.plot([hs_all[0], hs_all[-1]], [300 * hs_all[0], 300 * hs_all[-1]], "k:", lw=0.8, label="3 h")
        a_w.set_ylim(0.0, 32.0)
        a_w.legend(fontsize=6, loc="upper left")
        a_pen.legend(fontsize=5.5, loc="lower left")
        for h in sorted(tau_pen):
            pts = sorted(tau_pen[h])
            if len(pts) >= 2:
                a_tau.plot([max(t, 1e-4) for t, _ in pts], [p for _, p in pts], "o-", ms=3, label=f"h = {h:g} m")
        a_tau.set_xscale("log")
        a_tau.set_xlabel("relaxation time τ (s); τ = 0 drawn at 1e-4", fontsize=7)
        a_tau.set_ylabel("max. penetration (cm)", fontsize=7)
        a_tau.tick_params(labelsize=6)
        a_tau.grid(alpha=0.3)
        if a_tau.lines:
            a_tau.legend(fontsize=5.5)
        else:
            a_tau.set_axis_off()
            a_tau.text(0.5, 0.5, "τ = 0 only", ha="center", va="center", fontsize=7, transform=a_tau.transAxes)
    if field_rows:
        sc = None
        axes = []
        for j, (fname, title) in enumerate(field_sets):
            ax = fig.add_subplot(gs[len(soils) + j // 4, j % 4])
            axes.append(ax)
            p = fields / fname
            if p.exists():
                sc = _field(ax, p, 1.0)
            ax.set_title(title, fontsize=7)
        if sc is not None:
            fig.colorbar(sc, ax=axes, shrink=0.8, label="ε_p, symmetry plane (deformed; m from the axis)")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90, bbox_inches="tight")
    print(f"\nwrote {out}")


FIELD_SETS = [
    ("soil2_h0.025.npz", "soil 2, τ = 0, h = 0.025 m"),
    ("soil2_h0.0125.npz", "soil 2, τ = 0, h = 0.0125 m"),
    ("soil2_h0.025_relaxation_time0.01.npz", "soil 2, τ = 10 ms, h = 0.025 m"),
    ("soil2_h0.0125_relaxation_time0.01.npz", "soil 2, τ = 10 ms, h = 0.0125 m"),
    ("soil1_h0.025.npz", "soil 1, τ = 0, h = 0.025 m"),
    ("soil1_h0.0125.npz", "soil 1, τ = 0, h = 0.0125 m"),
    ("soil1_h0.0125_relaxation_time0.003.npz", "soil 1, τ = 3 ms, h = 0.0125 m"),
    ("soil1_h0.0125_relaxation_time0.01.npz", "soil 1, τ = 10 ms, h = 0.0125 m"),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", help="JSON-lines files of tools/contact_surrogate.py --json")
    ap.add_argument("--out", default=str(ROOT / "docs" / "img" / "localisation.png"))
    ap.add_argument("--fields", default=None, help="folder of the --diag .npz files (symmetry-plane panels)")
    ap.add_argument("--markdown", action="store_true", help="print the tables as Markdown")
    ap.add_argument("--no-plot", action="store_true")
    a = ap.parse_args(argv)
    groups = load(a.results)
    report(groups, markdown=a.markdown)
    if not a.no_plot:
        plot(groups, Path(a.out), Path(a.fields) if a.fields else None, FIELD_SETS)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
