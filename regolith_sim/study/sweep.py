"""Design-sweep report: sensitivity indices, response surfaces, tip-over probability and
leg-load distributions from a matrix run (``regolith sweep-report OUT_DIR`` or
``regolith matrix ... --report``).

Inputs of the analysis are the sampled variables and the numeric axes that vary, read
from ``sweep_design.csv`` (written when a matrix file is expanded,
:func:`regolith_sim.study.matrix.expand_matrix_file`); for a plain folder of cases they are
the varying inputs of ``summary.csv`` (vertical and horizontal speed, slope). Responses
(:data:`RESPONSES`) come from ``summary.csv``; only cases with status ``ok`` enter.

* **Sobol' indices** S1 (first order) and ST (total) for a ``saltelli`` design:
  ``SALib.analyze.sobol`` when SALib is installed, otherwise the same estimators in
  NumPy (:func:`sobol_indices`: Saltelli et al. 2010 for S1, Jansen 1999 for ST, on the
  standardised response). For Latin-hypercube and Monte Carlo designs SALib's RBD-FAST
  estimates S1 from the same samples (:func:`rbd_fast_indices`).
* **Standardised regression coefficients** (SRC, always; the fallback without SALib):
  the least-squares slopes of the response on the inputs, both scaled to unit standard
  deviation. For a near-linear response (R² of the linear fit close to 1) SRC² is the
  first-order index of each input and the SRC² sum to R².
* **Response surface**: a full quadratic polynomial in the inputs scaled to [-1, 1] over
  their range (intercept, linear, squares, pairwise products), least squares, with its
  R², adjusted R² and the leave-one-out (PRESS) Q²; it is flagged *not predictive* when
  Q² < :data:`Q2_PREDICTIVE` or when it has at least half as many terms as runs.

Every index comes with its 95 % confidence half-width: SALib's bootstrap for the Sobol'
and RBD-FAST indices (the NumPy Sobol' estimators bootstrap the base samples the same
way), the t-interval of the least-squares slope for the SRC. An index is not computed
where the sample is below its method's minimum (:data:`MINIMUM_RUNS`; the report says
which minimum and why), and where one is missing the report gives the real reason
(too few runs, SALib not installed or not used, a Saltelli design with failed runs).
* **Tip-over probability** with the Wilson 95 % interval; **leg loads**: per leg the
  distribution (mean, std, 5/50/95 % quantiles, max) of the largest primary-strut
  compression, and its pooled 95/99 % quantiles.

Outputs (atomic): ``sweep_report.md``, ``sweep_report.json`` and the plots
``sweep_tipover.png``, ``sweep_leg_loads.png``, ``sweep_sensitivity.png``,
``sweep_response_surface.png`` in the output folder.
"""

from __future__ import annotations

import csv
import importlib.util
import io
import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy.stats import t as student_t

from regolith_sim.config.errors import ConfigError
from regolith_sim.config.matrix import Distribution
from regolith_sim.io.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text

__all__ = ["write_report", "analyse", "sobol_indices", "rbd_fast_indices", "src_indices", "quadratic_fit",
           "wilson_interval", "RESPONSES", "salib_available", "MINIMUM_RUNS", "rbd_harmonics", "Q2_PREDICTIVE",
           "minimum_note"]

#: the smallest samples an index is computed from, and why (measured on the Ishigami
#: function, S1 = 0.314, 0.442, 0; ST = 0.558, 0.442, 0.244; 5 seeds, docs/scale_out.md):
#:
#: * ``rbd_fast``: N >= 10 M runs for M harmonics (M = 6 below 200 runs, 10 from 200):
#:   SALib's bias correction subtracts lambda / (1 - lambda) (1 - S1), lambda = 2 M / N,
#:   from each index; below N = 10 M it multiplies the sampling noise by more than 1.25.
#:   Largest error of an index at M = 6: 0.67 with 16 runs (the indices summed to about 2),
#:   0.36 with 32, 0.09 with 64, 0.05 with 128.
#: * ``sobol``: N >= 64 base samples of a Saltelli design (N (D + 2) runs). Largest error of
#:   an S1 or ST: 0.40 at N = 16, 0.19 at 32, 0.13 at 64, 0.09 at 128.
#: * ``regression`` (SRC, the linear R²) and ``response_surface``: at least 2 runs per term
#:   of the least-squares model (D + 1 terms for the SRC, 1 + 2 D + D (D - 1) / 2 for the
#:   quadratic); with fewer the fit follows the runs, not the response (a 15-term quadratic
#:   fitted to 16 runs had R² = 0.976 and a leave-one-out Q² of -163).
MINIMUM_RUNS: dict[str, str] = {
    "rbd_fast": "10 M runs (M harmonics: 6 below 200 runs, 10 from 200)",
    "sobol": "64 base samples",
    "regression": "2 runs per term of the linear model (D + 1 terms)",
    "response_surface": "2 runs per term of the quadratic (1 + 2 D + D (D - 1) / 2 terms)",
}
RBD_MIN_PER_HARMONIC = 10
SOBOL_MIN_BASE = 64
RUNS_PER_TERM = 2
#: a response surface with a smaller leave-one-out Q² is flagged as not predictive
Q2_PREDICTIVE = 0.5
#: two-sided 95 %
_Z95 = 1.959963984540054

#: responses of the report: name -> (label, unit)
RESPONSES: dict[str, tuple[str, str]] = {
    "max_leg_axial_compression_N": ("largest primary-strut compression (any leg)", "N"),
    "max_leg_bending_moment_Nm": ("largest knee bending moment (any leg)", "N m"),
    "max_body_acceleration_g": ("largest body acceleration", "g"),
    "max_stroke_m": ("largest primary-strut stroke (any leg)", "m"),
    "min_stability_margin_m": ("smallest stability margin", "m"),
    "final_tilt_deg": ("final tilt", "deg"),
    "tipped": ("tipped over (0/1)", "-"),
}

_INPUT_COLUMNS = {"vertical_speed_mps": "vertical_speed", "horizontal_speed_mps": "horizontal_speed",
                  "slope_deg": "slope_deg"}


def salib_available() -> bool:
    return importlib.util.find_spec("SALib") is not None


# --------------------------------------------------------------------------- statistics

def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a proportion k/n (95 % by default)."""
    if n <= 0:
        return (0.0, 1.0)
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def rbd_harmonics(n: int) -> int:
    """Harmonics M of RBD-FAST for ``n`` runs: 6 below 200 runs, 10 (SALib's default) from 200."""
    return 6 if n < 200 else 10


def minimum_note(method: str, n: int, d: int, base: int | None = None) -> str | None:
    """Why ``method`` (a key of :data:`MINIMUM_RUNS`) gives no index for ``n`` runs of ``d``
    inputs (``base``: Saltelli base samples); None when the sample is large enough."""
    if method == "rbd_fast":
        m = rbd_harmonics(n)
        if n < RBD_MIN_PER_HARMONIC * m:
            return (f"RBD-FAST needs at least {RBD_MIN_PER_HARMONIC * m} runs (10 per harmonic, M = {m}): its bias "
                    f"correction grows as 2M/N and turns the sampling noise of {n} runs into indices of either sign")
    elif method == "sobol":
        if base is not None and base < SOBOL_MIN_BASE:
            return (f"Sobol' indices need at least {SOBOL_MIN_BASE} base samples of the Saltelli design (this one has "
                    f"{base}): below that an index is off by 0.13 to 0.4")
    elif method == "regression":
        need = RUNS_PER_TERM * (d + 1)
        if n < need:
            return f"a linear fit of {d + 1} terms needs at least {need} runs (2 per term), this sample has {n}"
    elif method == "response_surface":
        p = 1 + 2 * d + d * (d - 1) // 2
        if n <= p:
            return f"a quadratic in {d} inputs has {p} terms and needs more runs than terms (this sample has {n})"
    return None


def src_indices(X: np.ndarray, y: np.ndarray) -> dict[str, Any]:
    """Standardised regression coefficients of ``y`` on the columns of ``X``, their 95 %
    confidence half-widths (``src_conf``, t-interval of the least-squares slopes) and the
    R² of the linear fit. Constant columns get SRC 0."""
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    sx = X.std(axis=0)
    sy = y.std()
    n, d = X.shape
    if sy == 0.0 or n <= d + 1:
        return {"src": [0.0] * d, "src_conf": [float("nan")] * d, "r2": float("nan")}
    keep = sx > 0
    Z = np.zeros_like(X)
    Z[:, keep] = (X[:, keep] - X[:, keep].mean(axis=0)) / sx[keep]
    A = np.column_stack([np.ones(n), Z[:, keep]])
    coef, *_ = np.linalg.lstsq(A, (y - y.mean()) / sy, rcond=None)
    src = np.zeros(d)
    src[keep] = coef[1:]
    resid = (y - y.mean()) / sy - A @ coef
    r2 = 1.0 - float(resid @ resid) / n
    dof = n - A.shape[1]
    conf = np.full(d, float("nan"))
    if dof > 0:
        sigma2 = float(resid @ resid) / dof
        cov = sigma2 * np.linalg.pinv(A.T @ A)
        conf[keep] = float(student_t.ppf(0.975, dof)) * np.sqrt(np.maximum(np.diag(cov)[1:], 0.0))
    return {"src": src.tolist(), "src_conf": conf.tolist(), "r2": r2}


def sobol_indices(y: np.ndarray, d: int, use_salib: bool | None = None) -> dict[str, Any]:
    """First-order S1 and total ST Sobol' indices from a Saltelli design (rows per base
    sample: A, AB_1 .. AB_d, B; :meth:`regolith_sim.config.matrix.Sampling.unit_samples`).

    With SALib (``use_salib`` None: when installed) ``SALib.analyze.sobol`` (without
    second-order terms) gives the indices and their 95 % confidence half-widths;
    otherwise the same estimators in NumPy: on the standardised response,
    S1_i = mean(f_B (f_ABi - f_A)) / V and ST_i = mean((f_A - f_ABi)^2) / (2 V), V the
    variance of f_A and f_B together."""
    y = np.asarray(y, dtype=np.float64).ravel()
    step = d + 2
    if y.size % step or y.size == 0:
        raise ValueError(f"a Saltelli design of {d} variables has a multiple of {step} runs, got {y.size}")
    if use_salib is None:
        use_salib = salib_available()
    if use_salib:
        from SALib.analyze import sobol  # optional (the sweep extra)

        problem = {"num_vars": d, "names": [f"x{i}" for i in range(d)], "bounds": [[0.0, 1.0]] * d}
        res = sobol.analyze(problem, y, calc_second_order=False, print_to_console=False, seed=1)
        return {"S1": np.asarray(res["S1"]).tolist(), "ST": np.asarray(res["ST"]).tolist(),
                "S1_conf": np.asarray(res["S1_conf"]).tolist(), "ST_conf": np.asarray(res["ST_conf"]).tolist(),
                "method": "SALib.analyze.sobol"}
    z = (y - y.mean()) / (y.std() if y.std() > 0 else 1.0)
    blocks = z.reshape(-1, step)

    def estimate(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        fa, fb = b[:, 0], b[:, -1]
        V = np.var(np.concatenate([fa, fb]))
        if V <= 0:
            return np.zeros(d), np.zeros(d)
        fab = b[:, 1:d + 1]
        s1 = np.mean(fb[:, None] * (fab - fa[:, None]), axis=0) / V
        st = 0.5 * np.mean((fa[:, None] - fab) ** 2, axis=0) / V
        return s1, st

    S1, ST = estimate(blocks)
    rng = np.random.default_rng(1)
    boot = [estimate(blocks[rng.integers(0, blocks.shape[0], blocks.shape[0])]) for _ in range(100)]
    s1_conf = _Z95 * np.std([b[0] for b in boot], axis=0, ddof=1)
    st_conf = _Z95 * np.std([b[1] for b in boot], axis=0, ddof=1)
    return {"S1": S1.tolist(), "ST": ST.tolist(), "S1_conf": s1_conf.tolist(), "ST_conf": st_conf.tolist(),
            "method": "numpy (Saltelli 2010 / Jansen), bootstrap of the base samples"}


def rbd_fast_indices(X: np.ndarray, y: np.ndarray, bounds: Sequence[tuple[float, float]]) -> dict[str, Any] | None:
    """First-order Sobol' indices from any sample (Latin hypercube, Monte Carlo) by
    SALib's RBD-FAST with :func:`rbd_harmonics` harmonics, and their bootstrap 95 %
    half-widths (``S1_conf``); ``None`` without SALib or below the minimum sample
    (:func:`minimum_note`)."""
    if not salib_available():
        return None
    X = np.asarray(X, dtype=np.float64)
    n, d = X.shape
    if minimum_note("rbd_fast", n, d) is not None:
        return None
    M = rbd_harmonics(n)
    from SALib.analyze import rbd_fast  # optional (the sweep extra)

    problem = {"num_vars": d, "names": [f"x{i}" for i in range(d)],
               "bounds": [[float(a), float(b) if b > a else float(a) + 1.0] for a, b in bounds]}
    try:
        with np.errstate(all="ignore"):
            res = rbd_fast.analyze(problem, X, np.asarray(y, dtype=np.float64), M=M, print_to_console=False, seed=1)
    except (ZeroDivisionError, ValueError, IndexError, FloatingPointError):  # too few samples for the harmonics
        return None
    return {"S1": np.asarray(res["S1"]).tolist(), "S1_conf": np.asarray(res["S1_conf"]).tolist(),
            "method": f"SALib.analyze.rbd_fast (M = {M}, bootstrap 95 %)"}


def _scale(X: np.ndarray, bounds: Sequence[tuple[float, float]]) -> np.ndarray:
    lo = np.array([b[0] for b in bounds], dtype=np.float64)
    hi = np.array([b[1] for b in bounds], dtype=np.float64)
    span = np.where(hi > lo, hi - lo, 1.0)
    return 2.0 * (X - lo) / span - 1.0


def _quad_terms(U: np.ndarray, names: Sequence[str]) -> tuple[np.ndarray, list[str]]:
    n, d = U.shape
    cols, labels = [np.ones(n)], ["1"]
    for i in range(d):
        cols.append(U[:, i])
        labels.append(names[i])
    for i in range(d):
        cols.append(U[:, i] ** 2)
        labels.append(f"{names[i]}^2")
    for i in range(d):
        for j in range(i + 1, d):
            cols.append(U[:, i] * U[:, j])
            labels.append(f"{names[i]}*{names[j]}")
    return np.column_stack(cols), labels


def quadratic_fit(X: np.ndarray, y: np.ndarray, bounds: Sequence[tuple[float, float]],
                  names: Sequence[str]) -> dict[str, Any] | None:
    """Full quadratic response surface in the inputs scaled to [-1, 1] over ``bounds``:
    coefficients (by term), fitted values, R², adjusted R², leave-one-out Q². ``None``
    when there are not more runs than terms."""
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    A, labels = _quad_terms(_scale(X, bounds), names)
    n, p = A.shape
    if n <= p:
        return None
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    fit = A @ coef
    resid = y - fit
    ss_res = float(resid @ resid)
    ss_tot = float(((y - y.mean()) ** 2).sum())
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan")
    adj = 1.0 - (1.0 - r2) * (n - 1) / (n - p) if ss_tot > 0 else float("nan")
    # leave-one-out residuals e_i / (1 - h_ii) from the hat matrix
    pinv = np.linalg.pinv(A)
    hdiag = np.einsum("ij,ji->i", A, pinv)
    if np.any(1.0 - hdiag <= 1e-10) or ss_tot <= 0:
        q2 = float("nan")  # a run that alone fixes a coefficient: its left-out residual is unbounded
    else:
        loo = resid / (1.0 - hdiag)
        q2 = 1.0 - float(loo @ loo) / ss_tot
    predictive = math.isfinite(q2) and q2 >= Q2_PREDICTIVE and p < n / 2
    why = []
    if not math.isfinite(q2):
        why.append("Q² undefined (a run fixes a coefficient by itself)")
    elif q2 < Q2_PREDICTIVE:
        why.append(f"Q² = {q2:.3g} < {Q2_PREDICTIVE:g}")
    if p >= n / 2:
        why.append(f"{p} terms >= {n} runs / 2")
    return {"terms": labels, "coefficients": coef.tolist(), "fitted": fit.tolist(), "r2": r2, "r2_adjusted": adj,
            "q2_loo": q2, "n": n, "p": p, "predictive": predictive,
            "not_predictive_because": "; ".join(why) if why else None}


# --------------------------------------------------------------------------- data

def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open("r", encoding="utf-8", newline="") as fh:
        return list(csv.DictReader(fh))


def _float(v: Any) -> float:
    if v is None or v == "":
        return float("nan")
    if isinstance(v, bool):
        return 1.0 if v else 0.0
    if v in ("true", "false"):
        return 1.0 if v == "true" else 0.0
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _responses(row: dict[str, Any], n_legs: int) -> dict[str, float]:
    def legmax(col: str) -> float:
        vals = [_float(row.get(f"leg{k}_{col}")) for k in range(1, n_legs + 1)]
        vals = [v for v in vals if math.isfinite(v)]
        return max(vals) if vals else float("nan")

    return {
        "max_leg_axial_compression_N": legmax("max_axial_compression_N"),
        "max_leg_bending_moment_Nm": legmax("max_abs_bending_moment_Nm"),
        "max_body_acceleration_g": _float(row.get("max_body_acceleration_g")),
        "max_stroke_m": legmax("max_stroke_m"),
        "min_stability_margin_m": _float(row.get("min_stability_margin_m")),
        "final_tilt_deg": _float(row.get("final_tilt_deg")),
        "tipped": _float(row.get("tipped")),
    }


def _load(out: Path) -> dict[str, Any]:
    summary = out / "summary.csv"
    if not summary.is_file():
        raise ConfigError(f"no summary.csv in {out} (allowed: the output folder of regolith matrix)",
                          field="out_dir")
    rows = _read_csv(summary)
    n_legs = 0
    for key in (rows[0] if rows else {}):
        if key.startswith("leg") and key[3:key.index("_")].isdigit():
            n_legs = max(n_legs, int(key[3:key.index("_")]))
    design_path = out / "sweep_design.csv"
    meta_path = out / "sweep.json"
    meta = json.loads(meta_path.read_text(encoding="utf-8")) if meta_path.is_file() else {}
    design = {r["case"]: r for r in _read_csv(design_path)} if design_path.is_file() else {}
    sampling = meta.get("sampling") or {}
    variables = sampling.get("variables") or {}
    if design:
        cols = [c for c in next(iter(design.values())) if c not in ("case", "index", "sample")]
        inputs = [c for c in cols if all(math.isfinite(_float(r.get(c))) for r in design.values())]
        order = {name: int(r["index"]) for name, r in design.items()}
    else:
        inputs = list(_INPUT_COLUMNS.values())
        order = {r["case"]: i for i, r in enumerate(rows)}
    data = []
    for r in rows:
        name = r["case"]
        if design:
            if name not in design:
                continue
            x = {c: _float(design[name].get(c)) for c in inputs}
        else:
            x = {v: _float(r.get(k)) for k, v in _INPUT_COLUMNS.items()}
        data.append({"case": name, "status": r.get("status", ""), "x": x, "y": _responses(r, n_legs), "row": r,
                     "order": order.get(name, 0)})
    data.sort(key=lambda d: d["order"])
    # inputs that vary among the finished cases
    ok = [d for d in data if d["status"] == "ok"]
    varying = [c for c in inputs if len({d["x"][c] for d in ok if math.isfinite(d["x"][c])}) > 1]
    bounds = []
    for c in varying:
        if c in variables:
            bounds.append(Distribution.model_validate(variables[c]).support())
        else:
            vals = [d["x"][c] for d in ok]
            bounds.append((min(vals), max(vals)))
    return {"data": data, "ok": ok, "inputs": varying, "bounds": bounds, "n_legs": n_legs, "meta": meta}


# --------------------------------------------------------------------------- analysis

def analyse(out_dir: str | Path, use_salib: bool | None = None) -> dict[str, Any]:
    """The report's numbers (see the module docstring) as a dict."""
    out = Path(out_dir)
    ld = _load(out)
    ok, inputs, bounds = ld["ok"], ld["inputs"], ld["bounds"]
    meta = ld["meta"]
    method = (meta.get("sampling") or {}).get("method")
    n_all, n_ok = len(ld["data"]), len(ok)
    res: dict[str, Any] = {"cases": n_all, "ok": n_ok, "failed": n_all - n_ok, "inputs": inputs,
                           "bounds": [list(b) for b in bounds], "design": meta, "responses": {},
                           "salib": salib_available() if use_salib is None else bool(use_salib)}
    if n_ok == 0:
        return res
    X = np.array([[d["x"][c] for c in inputs] for d in ok], dtype=np.float64).reshape(n_ok, len(inputs))
    k = int(sum(1 for d in ok if d["y"]["tipped"] == 1.0))
    lo, hi = wilson_interval(k, n_ok)
    res["tipover"] = {"tipped": k, "runs": n_ok, "probability": k / n_ok, "wilson95": [lo, hi]}
    if k and k < n_ok:
        tipped = np.array([d["y"]["tipped"] == 1.0 for d in ok])
        res["tipover"]["mean_inputs_tipped"] = dict(zip(inputs, X[tipped].mean(axis=0).tolist()))
        res["tipover"]["mean_inputs_stable"] = dict(zip(inputs, X[~tipped].mean(axis=0).tolist()))
    legs = {}
    pooled = []
    for leg in range(1, ld["n_legs"] + 1):
        v = np.array([_float(d["row"].get(f"leg{leg}_max_axial_compression_N")) for d in ok])
        v = v[np.isfinite(v)]
        if v.size == 0:
            continue
        pooled.append(v)
        legs[str(leg)] = {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else 0.0,
                          "p05": float(np.quantile(v, 0.05)), "p50": float(np.quantile(v, 0.5)),
                          "p95": float(np.quantile(v, 0.95)), "max": float(v.max())}
    if pooled:
        allv = np.concatenate(pooled)
        res["leg_loads"] = {"per_leg": legs, "pooled_p95": float(np.quantile(allv, 0.95)),
                            "pooled_p99": float(np.quantile(allv, 0.99)), "pooled_max": float(allv.max())}
    saltelli_ok = method == "saltelli" and n_ok == n_all and inputs
    for name in RESPONSES:
        y = np.array([d["y"][name] for d in ok], dtype=np.float64)
        good = np.isfinite(y)
        entry: dict[str, Any] = {"mean": float(np.nanmean(y)) if good.any() else None,
                                 "std": float(np.nanstd(y)) if good.any() else None}
        if not inputs or not good.any() or np.nanstd(y) == 0.0:
            entry["note"] = ("no input varies among the runs" if not inputs else
                             "no run has a value" if not good.any() else "the response is the same in every run")
            res["responses"][name] = entry
            continue
        n_good, d_in = int(good.sum()), len(inputs)
        note = minimum_note("regression", n_good, d_in)
        if note is None:
            sr = src_indices(X[good], y[good])
            entry.update(src=dict(zip(inputs, sr["src"])), src_conf=dict(zip(inputs, sr["src_conf"])),
                         r2_linear=sr["r2"])
        else:
            entry["src_note"] = note
        if method == "saltelli":
            base = (meta.get("sampling") or {}).get("samples")
            d = len((meta.get("sampling") or {}).get("variables") or inputs)
            why = minimum_note("sobol", n_good, d, base=int(base) if base else None)
            if not (saltelli_ok and good.all()):
                why = (f"a Saltelli design needs every run: {n_all - int(good.sum())} of {n_all} failed or have no "
                       f"value")
            elif d != len(inputs):
                why = "the sampled variables are not the inputs that vary"
            if why is None:
                s = sobol_indices(y, d, use_salib=res["salib"])
                entry["sobol"] = {"S1": dict(zip(inputs, s["S1"])), "ST": dict(zip(inputs, s["ST"])),
                                  "S1_conf": dict(zip(inputs, s["S1_conf"])), "ST_conf": dict(zip(inputs, s["ST_conf"])),
                                  "method": s["method"]}
            else:
                entry["sobol_note"] = why
        else:
            why = minimum_note("rbd_fast", n_good, d_in)
            if not res["salib"]:
                why = ("SALib not installed (pip install regolith_sim[sweep])" if not salib_available()
                       else "SALib not used (--no-salib)")
            if why is None:
                rb = rbd_fast_indices(X[good], y[good], bounds)
                if rb is not None:
                    entry["sobol"] = {"S1": dict(zip(inputs, rb["S1"])), "S1_conf": dict(zip(inputs, rb["S1_conf"])),
                                      "ST": None, "ST_conf": None, "method": rb["method"]}
                else:
                    why = "SALib's RBD-FAST could not analyse this sample"
            if why is not None:
                entry["sobol_note"] = why
        if name != "tipped":
            why = minimum_note("response_surface", n_good, d_in)
            q = quadratic_fit(X[good], y[good], bounds, inputs) if why is None else None
            if q is not None:
                entry["response_surface"] = {k2: q[k2] for k2 in ("terms", "coefficients", "r2", "r2_adjusted",
                                                                  "q2_loo", "n", "p", "predictive",
                                                                  "not_predictive_because")}
                entry["_fitted"] = q["fitted"]
                entry["_observed"] = y[good].tolist()
            else:
                entry["response_surface_note"] = why or "not fitted"
        res["responses"][name] = entry
    return res


# --------------------------------------------------------------------------- plots

def _figure(nrows: int, ncols: int, size: tuple[float, float]):
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, squeeze=False)


def _grid(n: int, ncols: int, cell: tuple[float, float]):
    """A figure of ``n`` panels in rows of ``ncols``; returns (figure, the n axes), unused axes hidden."""
    ncols = max(1, min(ncols, n))
    nrows = int(math.ceil(n / ncols))
    fig, axes = _figure(nrows, ncols, (cell[0] * ncols, cell[1] * nrows))
    flat = [ax for row in axes for ax in row]
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def _save(fig: Any, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return atomic_write_bytes(path, buf.getvalue())


def _plots(out: Path, ld: dict[str, Any], res: dict[str, Any]) -> list[Path]:
    made: list[Path] = []
    ok, inputs = ld["ok"], ld["inputs"]
    if not ok:
        return made
    X = np.array([[d["x"][c] for c in inputs] for d in ok], dtype=np.float64).reshape(len(ok), len(inputs))
    tipped = np.array([d["y"]["tipped"] == 1.0 for d in ok])
    # tip-over: scatter of the input pairs
    if len(inputs) >= 2:
        pairs = [(i, j) for i in range(len(inputs)) for j in range(i + 1, len(inputs))][:6]
        fig, axes = _grid(len(pairs), 3, (3.6, 3.2))
        for ax, (i, j) in zip(axes, pairs):
            ax.scatter(X[~tipped, i], X[~tipped, j], s=14, c="tab:blue", label="stable")
            ax.scatter(X[tipped, i], X[tipped, j], s=22, c="tab:red", marker="x", label="tipped")
            ax.set_xlabel(inputs[i])
            ax.set_ylabel(inputs[j])
        axes[0].legend(fontsize=8)
        t = res.get("tipover", {})
        fig.suptitle(f"tip-over: {t.get('tipped', 0)} of {t.get('runs', 0)} runs "
                     f"(P = {t.get('probability', 0):.3f}, 95 % [{t.get('wilson95', [0, 0])[0]:.3f}, "
                     f"{t.get('wilson95', [0, 0])[1]:.3f}])", fontsize=10)
        made.append(_save(fig, out / "sweep_tipover.png"))
    # leg loads
    if "leg_loads" in res:
        fig, axes = _figure(1, 2, (10, 3.6))
        ax, ax2 = axes[0]
        for leg in range(1, ld["n_legs"] + 1):
            v = np.array([_float(d["row"].get(f"leg{leg}_max_axial_compression_N")) for d in ok]) / 1e3
            v = np.sort(v[np.isfinite(v)])
            if v.size:
                ax.hist(v, bins=min(20, max(5, v.size // 3)), histtype="step", label=f"leg {leg}")
                ax2.plot(v, (np.arange(v.size) + 0.5) / v.size, label=f"leg {leg}")
        ax.set_xlabel("max primary-strut compression [kN]")
        ax.set_ylabel("runs")
        ax.legend(fontsize=8)
        ax2.axhline(0.95, color="0.5", lw=0.8, ls=":")
        ax2.set_xlabel("max primary-strut compression [kN]")
        ax2.set_ylabel("empirical CDF")
        made.append(_save(fig, out / "sweep_leg_loads.png"))
    # sensitivity bars
    names = [n for n in RESPONSES if "src" in res["responses"].get(n, {})]
    if names and inputs:
        fig, axes = _grid(len(names), 4, (3.2, 3.0))
        for ax, n in zip(axes, names):
            e = res["responses"][n]
            pos = np.arange(len(inputs))
            src = np.array([e["src"][c] for c in inputs])
            ax.bar(pos - 0.2, src ** 2, width=0.4, label="SRC²")
            if e.get("sobol"):
                conf = e["sobol"].get("S1_conf") or {}
                err = [conf.get(c) if conf.get(c) is not None else 0.0 for c in inputs]
                ax.bar(pos + 0.2, [e["sobol"]["S1"][c] for c in inputs], width=0.4, label="Sobol' S1 (95 %)",
                       yerr=err, capsize=2)
            ax.set_xticks(pos)
            ax.set_xticklabels(inputs, rotation=45, ha="right", fontsize=7)
            ax.set_title(n, fontsize=8)
            ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))
        axes[0].legend(fontsize=7)
        made.append(_save(fig, out / "sweep_sensitivity.png"))
    # response surfaces: fitted vs simulated
    names = [n for n in RESPONSES if "_fitted" in res["responses"].get(n, {})]
    if names:
        fig, axes = _grid(len(names), 3, (3.2, 3.0))
        for ax, n in zip(axes, names):
            e = res["responses"][n]
            obs, fit = np.array(e["_observed"]), np.array(e["_fitted"])
            ax.scatter(obs, fit, s=10)
            lo, hi = float(min(obs.min(), fit.min())), float(max(obs.max(), fit.max()))
            ax.plot([lo, hi], [lo, hi], color="0.4", lw=0.8)
            rs = e["response_surface"]
            ax.set_title(f"{n}\nR² = {rs['r2']:.3f}, Q² = {_g(rs['q2_loo'], '.3f')}"
                         + ("" if rs.get("predictive") else " (not predictive)"), fontsize=8)
            ax.set_xlabel("simulated", fontsize=8)
            ax.set_ylabel("quadratic fit", fontsize=8)
        made.append(_save(fig, out / "sweep_response_surface.png"))
    return made


# --------------------------------------------------------------------------- report

def _g(v: Any, fmt: str = ".4g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return format(v, fmt)


def _markdown(res: dict[str, Any], plots: list[Path]) -> str:
    lines = ["# Sweep report", ""]
    meta = res.get("design") or {}
    smp = meta.get("sampling") or {}
    if meta:
        lines.append(f"Matrix `{meta.get('matrix')}` ({meta.get('cases')} cases).")
    if smp:
        lines += [f"Sampling: **{smp.get('method')}**, {smp.get('samples')} samples, seed {smp.get('seed')}.", "",
                  "| variable | distribution |", "|---|---|"]
        for k, v in (smp.get("variables") or {}).items():
            lines.append(f"| `{k}` | " + ", ".join(f"{a} = {b}" for a, b in v.items()) + " |")
    if meta.get("axes"):
        lines += ["", "Axes: " + "; ".join(f"`{k}` = {v}" for k, v in meta["axes"].items())]
    lines += ["", f"Runs: {res['ok']} ok, {res['failed']} failed. Inputs of the analysis: "
              + (", ".join(f"`{c}`" for c in res["inputs"]) or "none") + ".", ""]
    t = res.get("tipover")
    if t:
        lines += ["## Tip-over", "",
                  f"{t['tipped']} of {t['runs']} runs tipped: P(tip-over) = **{t['probability']:.3f}** "
                  f"(Wilson 95 % interval {t['wilson95'][0]:.3f} – {t['wilson95'][1]:.3f}).", ""]
        if "mean_inputs_tipped" in t:
            lines += ["| input | mean (tipped) | mean (stable) |", "|---|---|---|"]
            for c in res["inputs"]:
                lines.append(f"| `{c}` | {_g(t['mean_inputs_tipped'][c])} | {_g(t['mean_inputs_stable'][c])} |")
            lines.append("")
    L = res.get("leg_loads")
    if L:
        lines += ["## Leg loads (largest primary-strut compression per run)", "",
                  "| leg | mean [kN] | std [kN] | 5 % [kN] | median [kN] | 95 % [kN] | max [kN] |",
                  "|---|---|---|---|---|---|---|"]
        for leg, s in L["per_leg"].items():
            lines.append(f"| {leg} | " + " | ".join(_g(s[k] / 1e3) for k in ("mean", "std", "p05", "p50", "p95",
                                                                               "max")) + " |")
        lines += ["", f"All legs pooled: 95 % quantile {L['pooled_p95'] / 1e3:.4g} kN, 99 % quantile "
                      f"{L['pooled_p99'] / 1e3:.4g} kN, largest {L['pooled_max'] / 1e3:.4g} kN.", ""]
    methods = sorted({e["sobol"]["method"] for e in res["responses"].values() if e.get("sobol")})
    notes = sorted({e[k] for e in res["responses"].values() for k in ("sobol_note", "src_note") if e.get(k)})
    how = f" ({', '.join(methods)})" if methods else ""
    lines += ["## Sensitivity", "",
              "SRC: standardised regression coefficient (sign = direction of the effect) ± its 95 % confidence "
              "half-width; R²_lin: share of the variance the linear model explains (for uncorrelated inputs the "
              "SRC² add up to it). S1 / ST: Sobol' first-order / total indices" + how + " ± their bootstrap 95 % "
              "half-widths; an index whose interval holds 0 is not distinguished from no effect.", ""]
    if notes:
        lines += ["Not computed:"] + [f"* {n}" for n in notes] + [""]
    head = "| response | R²_lin | " + " | ".join(f"SRC `{c}`" for c in res["inputs"]) + " | S1 / ST |"
    lines += [head, "|" + "---|" * (3 + len(res["inputs"]))]

    def pm(v: Any, c: Any, fmt: str) -> str:
        return _g(v, fmt) + (f" ± {_g(c, '.2f')}" if c is not None and _g(c) != "–" else "")

    for name, e in res["responses"].items():
        sob = e.get("sobol")
        stxt = "–"
        if sob:
            stxt = "; ".join(f"{c}: {pm(sob['S1'][c], (sob.get('S1_conf') or {}).get(c), '.2f')}"
                             + (f" / {pm(sob['ST'][c], (sob.get('ST_conf') or {}).get(c), '.2f')}" if sob.get("ST")
                                else "") for c in res["inputs"])
        if "src" not in e:
            lines.append(f"| `{name}` | – | " + " | ".join("–" for _ in res["inputs"])
                         + f" | {stxt if sob else e.get('note', '–')} |")
            continue
        lines.append(f"| `{name}` | {_g(e['r2_linear'], '.3f')} | "
                     + " | ".join(pm(e["src"][c], (e.get("src_conf") or {}).get(c), "+.3f") for c in res["inputs"])
                     + f" | {stxt} |")
    lines += ["", "## Response surfaces (quadratic least squares, inputs scaled to [-1, 1])", "",
              f"A surface is *predictive* when its leave-one-out Q² is at least {Q2_PREDICTIVE:g} and it has fewer "
              "terms than half the runs; R² alone says how well it passes through the runs it was fitted to.", "",
              "| response | R² | adjusted R² | LOO Q² | runs / terms | predictive |", "|---|---|---|---|---|---|"]
    for name, e in res["responses"].items():
        q = e.get("response_surface")
        if q:
            verdict = "yes" if q.get("predictive") else f"**no** ({q.get('not_predictive_because')})"
            lines.append(f"| `{name}` | {q['r2']:.4f} | {q['r2_adjusted']:.4f} | {_g(q['q2_loo'], '.4f')} | "
                         f"{q['n']} / {q['p']} | {verdict} |")
        elif e.get("response_surface_note"):
            lines.append(f"| `{name}` | – | – | – | – | not fitted: {e['response_surface_note']} |")
    if plots:
        lines += ["", "## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots]
    return "\n".join(lines) + "\n"


def write_report(out_dir: str | Path, use_salib: bool | None = None) -> Path:
    """Analyse a matrix output folder and write ``sweep_report.md``/``.json`` and the
    ``sweep_*.png`` plots into it; returns the markdown path."""
    out = Path(out_dir)
    res = analyse(out, use_salib=use_salib)
    ld = _load(out)
    plots = _plots(out, ld, res)
    clean = json.loads(json.dumps(res, default=float))
    for e in clean.get("responses", {}).values():
        e.pop("_fitted", None)
        e.pop("_observed", None)
    atomic_write_json(out / "sweep_report.json", clean)
    return atomic_write_text(out / "sweep_report.md", _markdown(clean, plots))
