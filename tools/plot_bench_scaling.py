"""Particle-steps/s against the particle count from the benchmark table (CSV) and, if given,
bench_gpu.py JSON files.

    python tools/plot_bench_scaling.py docs/img/bench_h100_scaling.csv [bench.json ...] \
        --out docs/img/bench_h100_scaling.png

The CSV has the columns variant, particles, particle_steps_per_s (one row per measurement,
as in docs/benchmarks.md); a JSON file adds its ``runs``.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path


def load(paths: list[Path]) -> list[dict]:
    rows: list[dict] = []
    for p in paths:
        if p.suffix == ".csv":
            with p.open() as fh:
                rows += [{"variant": r["variant"], "particles": int(r["particles"]),
                          "particle_steps_per_s": float(r["particle_steps_per_s"])} for r in csv.DictReader(fh)]
        else:
            doc = json.loads(p.read_text())
            rows += [{"variant": r["variant"], "particles": int(r["particles"]),
                      "particle_steps_per_s": float(r["particle_steps_per_s"])}
                     for r in doc.get("runs", []) if "error" not in r]
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("inputs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--title", default="NVIDIA H100 80GB HBM3, warp 1.19.0, full Mohr–Coulomb step with footpad")
    ap.add_argument("--target", type=float, default=2.0e9, help="drawn as a dashed line (particle-steps/s)")
    a = ap.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = load(a.inputs)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for k, v in enumerate(dict.fromkeys(r["variant"] for r in rows)):
        pts = sorted((r["particles"], r["particle_steps_per_s"]) for r in rows if r["variant"] == v)
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "os^dv"[k % 5] + "-", label=v)
    ax.axhline(a.target, ls="--", color="0.4", lw=1, label=f"target {a.target:.1e}")
    ax.set_xscale("log")
    ax.set_ylim(0, None)
    ax.set_xlabel("particles")
    ax.set_ylabel("particle-steps / s")
    ax.set_title(a.title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=110)
    print(a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
