"""The sweep report does not trust tiny samples: every index has its confidence interval,
no index is given below its method's minimum (the report names the minimum and why), a
response surface shows Q² beside R² and is flagged not predictive when Q² < 0.5 or its
terms are at least half the runs, and a missing index gives the real reason."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from regolith_sim.study import sweep

pytest.importorskip("SALib")


def _matrix_out(d: Path, X: np.ndarray, y: np.ndarray, names: list[str], method: str = "latin_hypercube",
                lows=None, highs=None) -> Path:
    """A matrix output folder (summary.csv, sweep_design.csv, sweep.json) of samples X -> response y
    (the largest primary-strut compression of leg 1)."""
    n, d_in = X.shape
    with (d / "summary.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "status", "leg1_max_axial_compression_N", "tipped"])
        for i in range(n):
            w.writerow([f"s_{i:03d}", "ok", f"{y[i]:.12g}", "false"])
    with (d / "sweep_design.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "index", "sample"] + names)
        for i in range(n):
            w.writerow([f"s_{i:03d}", i + 1, i + 1] + [f"{v:.12g}" for v in X[i]])
    lows = lows or [0.0] * d_in
    highs = highs or [1.0] * d_in
    variables = {c: {"distribution": "uniform", "low": lo, "high": hi} for c, lo, hi in zip(names, lows, highs)}
    (d / "sweep.json").write_text(json.dumps({"matrix": "t", "cases": n, "axes": {},
                                              "sampling": {"method": method, "samples": n, "seed": 1,
                                                           "variables": variables}}))
    return d


def _ishigami(X):
    return np.sin(X[:, 0]) + 7 * np.sin(X[:, 1]) ** 2 + 0.1 * X[:, 2] ** 4 * np.sin(X[:, 0])


def test_sixteen_runs_give_no_rbd_fast_indices_and_say_why(tmp_path):
    rng = np.random.default_rng(3)
    X = rng.uniform(-math.pi, math.pi, (16, 4))
    y = _ishigami(X) + 0.2 * X[:, 3]
    out = _matrix_out(tmp_path, X, y, ["a", "b", "c", "d"], lows=[-math.pi] * 4, highs=[math.pi] * 4)
    res = sweep.analyse(out)
    e = res["responses"]["max_leg_axial_compression_N"]
    assert "sobol" not in e and "at least 60 runs" in e["sobol_note"] and "RBD-FAST" in e["sobol_note"]
    assert "SALib not installed" not in json.dumps(res)
    # the 15-term quadratic on 16 runs: shown with Q², flagged not predictive
    q = e["response_surface"]
    assert q["p"] == 15 and q["n"] == 16 and q["predictive"] is False
    assert "15 terms >= 16 runs / 2" in q["not_predictive_because"]
    md = sweep._markdown(json.loads(json.dumps(res, default=float)), [])
    assert "at least 60 runs" in md and "**no**" in md


def test_two_runs_say_the_real_reason(tmp_path):
    X = np.array([[0.2, 0.3], [0.7, 0.9]])
    out = _matrix_out(tmp_path, X, np.array([1.0, 2.0]), ["a", "b"])
    e = sweep.analyse(out)["responses"]["max_leg_axial_compression_N"]
    assert "SALib not installed" not in json.dumps(e)
    assert "at least 60 runs" in e["sobol_note"]
    assert "needs at least 6 runs" in e["src_note"]                    # 3 terms, 2 runs each
    assert sweep.analyse(out, use_salib=False)["responses"]["max_leg_axial_compression_N"]["sobol_note"] == \
        "SALib not used (--no-salib)"


def test_indices_come_with_confidence_intervals(tmp_path):
    rng = np.random.default_rng(5)
    X = rng.uniform(-math.pi, math.pi, (400, 3))
    out = _matrix_out(tmp_path, X, _ishigami(X), ["x1", "x2", "x3"], lows=[-math.pi] * 3, highs=[math.pi] * 3)
    e = sweep.analyse(out)["responses"]["max_leg_axial_compression_N"]
    s1, conf = e["sobol"]["S1"], e["sobol"]["S1_conf"]
    # Ishigami S1 = 0.314, 0.442, 0; RBD-FAST (M = 10) at 400 runs, measured errors below 0.05
    assert s1["x1"] == pytest.approx(0.314, abs=0.08) and s1["x2"] == pytest.approx(0.442, abs=0.08)
    assert all(0.0 < conf[c] < 0.3 for c in conf)                        # measured 0.09-0.12
    assert all(np.isfinite(e["src_conf"][c]) and e["src_conf"][c] > 0 for c in e["src_conf"])


def test_sobol_minimum_and_bootstrap_without_salib():
    n, d = 32, 3
    rng = np.random.default_rng(0)
    y = rng.normal(size=n * (d + 2))
    res = sweep.sobol_indices(y, d, use_salib=False)
    assert len(res["S1_conf"]) == d and all(c > 0 for c in res["S1_conf"] + res["ST_conf"])
    assert "64 base samples" in sweep.minimum_note("sobol", n * (d + 2), d, base=n)
    assert sweep.minimum_note("sobol", 64 * 5, d, base=64) is None
