#!/usr/bin/env python3
"""Figure of the loose-boulder example (docs/terrains.md): the boulder's track and Leg 1's
footpad in the x-z section; their x positions over time; the boulder's speed and Leg 1's
pad force over time.

    regolith run cases/examples/boulder_free_rigid.toml --out runs/boulder_free
    python3 tools/plot_free_boulder.py runs/boulder_free     # docs/img/boulder_free_track.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from matplotlib.patches import Circle

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from regolith_sim.io.figures import new_figure, save_png  # noqa: E402
from regolith_sim.io.timeseries import read_timeseries_csv  # noqa: E402

REACH = 0.0327  # m, cel_study's pad_reach (the ball about the pad pivot)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="the run folder of boulder_free_rigid")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "boulder_free_track.png")
    a = ap.parse_args()
    ts = read_timeseries_csv(a.run / "timeseries.csv")
    s = json.loads((a.run / "summary.json").read_text())
    r = s["free_boulders"][0]["radius_m"]
    t = ts["time_s"]
    fig, ax = new_figure(1, 3, (15.0, 4.2))
    a0, a1, a3 = ax[0, 0], ax[0, 1], ax[0, 2]
    a0.axhline(0.0, color="0.4", lw=1.0)
    for tt, c in ((0.0, "0.75"), (0.12, "tab:orange"), (t[-1], "tab:brown")):
        j = int(np.argmin(np.abs(t - tt)))
        a0.add_patch(Circle((ts["boulder1_x_m"][j], ts["boulder1_z_m"][j]), r, fill=False, color=c,
                            label=f"boulder at {t[j]:.2f} s"))
        a0.add_patch(Circle((ts["leg1_pad_x_m"][j], ts["leg1_pad_z_m"][j]), REACH, fill=True, alpha=0.5, color=c))
    a0.plot(ts["leg1_pad_x_m"], ts["leg1_pad_z_m"], color="tab:blue", lw=1.0, label="Leg 1 pad pivot")
    a0.plot(ts["boulder1_x_m"], ts["boulder1_z_m"], color="tab:red", lw=1.0, label="boulder centre")
    a0.set_aspect("equal")
    a0.set_xlim(-1.6, -0.95)
    a0.set_ylim(-0.02, 0.38)
    a0.set_xlabel("x (m)")
    a0.set_ylabel("z (m)")
    a0.set_title("section y = 0 (pads: balls of their reach)")
    a0.legend(fontsize=8, loc="upper right")
    a1.plot(t, ts["boulder1_x_m"], color="tab:red", label="boulder centre x")
    a1.plot(t, ts["leg1_pad_x_m"], color="tab:blue", label="Leg 1 pad pivot x")
    a1.set_xlabel("time (s)")
    a1.set_ylabel("x (m)")
    a1.set_title("positions")
    a1.legend(fontsize=8)
    a3.plot(t, ts["boulder1_speed_mps"], color="tab:red", label="boulder speed (m/s)")
    a3.set_xlabel("time (s)")
    a3.set_ylabel("boulder speed (m/s)", color="tab:red")
    a3.set_title("boulder_free_rigid: 2 m/s, rigid ground, µ 0.5")
    a2 = a3.twinx()
    a2.plot(t, np.hypot(ts["leg1_pad_fx_N"], ts["leg1_pad_fz_N"]) / 1e3, color="0.5", lw=0.8)
    a2.set_ylabel("Leg 1 pad force, 1 ms means (kN)", color="0.4")
    save_png(fig, a.out, dpi=90)
    print(a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
