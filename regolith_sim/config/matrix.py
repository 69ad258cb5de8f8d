"""Case matrices (``kind = "matrix"``): a base case, the varied axes and the selected rows,
and design sweeps (ranges, Latin-hypercube, Monte Carlo and Saltelli samples).

A matrix file lists the values each varied quantity may take (``[axes]``) and either the
selected combinations as a table (``[table]``, one row per case, in order) or nothing, in
which case every combination of the axes (full factorial) is a case. Example::

    kind = "matrix"
    name = "paper"
    case_name = "case_{index:02d}"
    case_description = "Table 3 No. {index}: {soil}, v_v = {vertical_speed} m/s"

    [base]                      # everything the cases share (a case file without name)
    lander = "cel_study"
    [base.terrain]
    kind = "mpm"

    [axes]
    vertical_speed = [1.0, 2.0, 3.0]
    soil = ["soil1", "soil2", "soil3"]
    slope_deg = { start = 0.0, stop = 15.0, step = 5.0 }      # 0, 5, 10, 15
    "touchdown.gap" = { start = 0.0, stop = 0.1, num = 3 }     # 0, 0.05, 0.1

    [table]
    columns = ["vertical_speed", "soil"]
    rows = [[2.0, "soil1"], [1.0, "soil3"]]

An axis name is either a short name from :data:`AXIS_FIELDS` or a dotted path into the
case file (``"touchdown.gap"``; ``"touchdown.attitude_deg[1]"`` picks one element of a
list). A path that starts with ``lander.`` changes the lander file the case flies
(``"lander.leg.primary.crush_load"``): the matrix runner writes a derived lander file
next to each generated case. ``extends = "../other/matrix.toml"`` starts from another
matrix file; ``base`` is merged key by key, everything else is replaced.

Sampled designs add a ``[sampling]`` table; every axis combination is crossed with every
sample (no ``[axes]``: the samples alone)::

    [sampling]
    method = "latin_hypercube"    # | "monte_carlo" | "saltelli" (Sobol' indices)
    samples = 64                  # saltelli: base samples N, N (D + 2) cases
    seed = 2024
    [sampling.variables]
    vertical_speed = { distribution = "uniform", low = 1.0, high = 3.0 }
    slope_deg = { distribution = "truncated_normal", mean = 4.0, std = 3.0, low = 0.0, high = 12.0 }
    "lander.leg.primary.crush_load" = { distribution = "normal", mean = 8000.0, std = 400.0 }

``expand()`` gives the case documents; ``tools/make_paper_cases.py`` writes them as
``case_*.toml`` files with ``regolith_sim.study.matrix.write_case_files``; ``regolith
matrix MATRIX.toml`` expands a matrix file into its output folder and runs it.
"""

from __future__ import annotations

import copy
import itertools
import math
import re
import string
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Union

import numpy as np
from pydantic import Field, ValidationError, model_validator

from .base import StrictModel, read_toml
from .case import CaseConfig, parse_case
from .errors import ConfigError, from_pydantic
from .lander import lander_path, parse_lander

__all__ = ["AXIS_FIELDS", "CaseMatrix", "MatrixCase", "MatrixTable", "Distribution", "Sampling", "load_matrix",
           "dumps_toml", "render_case", "axis_path", "expand_range", "lander_document", "MAX_CASES"]

#: short axis names and the case-file key each one sets
AXIS_FIELDS: dict[str, str] = {
    "vertical_speed": "touchdown.vertical_speed",
    "horizontal_speed": "touchdown.horizontal_speed",
    "horizontal_azimuth_deg": "touchdown.horizontal_azimuth_deg",
    "attitude_deg": "touchdown.attitude_deg",
    "yaw_deg": "touchdown.attitude_deg[0]",
    "pitch_deg": "touchdown.attitude_deg[1]",
    "roll_deg": "touchdown.attitude_deg[2]",
    "gap": "touchdown.gap",
    "position_x": "touchdown.position_x",
    "position_y": "touchdown.position_y",
    "slope_deg": "terrain.slope_deg",
    "soil": "terrain.soil",
    "resolution": "terrain.resolution",
    "friction": "terrain.friction",
    "lander": "lander",
    "honeycomb": "honeycomb",
    "duration": "duration",
    "gravity": "gravity",
}

#: most cases one matrix may expand to
MAX_CASES = 10000

Value = Union[bool, int, float, str, list]
_SEG = r"[A-Za-z_][A-Za-z0-9_]*(\[\d{1,3}\])?"
_FIELD_RE = re.compile(rf"^{_SEG}(\.{_SEG})*$")
_INDEX_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\[(\d+)\]$")


class _FieldError(ValueError):
    """A whole-matrix check that names its field: ``_FieldError(field, problem)``."""

    def __init__(self, field: str, problem: str):
        self.field, self.problem = field, problem
        super().__init__(f"{field}: {problem}")


def axis_path(name: str) -> str:
    """Dotted case-file key of an axis name."""
    if name in AXIS_FIELDS:
        return AXIS_FIELDS[name]
    if "." in name and _FIELD_RE.match(name) and name != "lander." and not name.endswith("."):
        return name
    raise ValueError(f"unknown axis {name!r} (allowed: {', '.join(AXIS_FIELDS)} or a dotted case key such as "
                     f"'touchdown.gap', 'touchdown.attitude_deg[1]' or 'lander.leg.primary.crush_load')")


def _is_lander_path(path: str) -> bool:
    return path.startswith("lander.")


def _same(a: Any, b: Any) -> bool:
    """Equality that keeps booleans apart from numbers and compares floats exactly."""
    if isinstance(a, bool) or isinstance(b, bool):
        return isinstance(a, bool) and isinstance(b, bool) and a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return float(a) == float(b)
    return type(a) is type(b) and a == b


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v))


def expand_range(spec: Any, where: str) -> list[float]:
    """Values of a range axis: ``{start, stop, step}`` (stop included when it is a whole
    number of steps from start) or ``{start, stop, num}`` (``num`` values, both ends
    included). Values are rounded to 12 significant digits (0.1 steps give 0.3, not
    0.30000000000000004). Raises :class:`_FieldError` naming ``where``."""
    if not isinstance(spec, dict):
        raise _FieldError(where, "must be a list of values or a table {start, stop, step} / {start, stop, num}")
    keys = set(spec)
    allowed = ({"start", "stop", "step"}, {"start", "stop", "num"})
    if keys not in allowed:
        raise _FieldError(where, f"range keys {sorted(keys)} (allowed: start, stop and step, or start, stop and num)")
    start, stop = spec["start"], spec["stop"]
    for k in ("start", "stop"):
        if not _num(spec[k]):
            raise _FieldError(f"{where}.{k}", f"must be a finite number (got {spec[k]!r})")
    start, stop = float(start), float(stop)
    if "num" in spec:
        n = spec["num"]
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_CASES:
            raise _FieldError(f"{where}.num", f"must be an integer in 1..{MAX_CASES} (got {n!r})")
        if n == 1:
            vals = [start]
        else:
            vals = [start + (stop - start) * i / (n - 1) for i in range(n)]
    else:
        step = spec["step"]
        if not _num(step) or float(step) == 0.0:
            raise _FieldError(f"{where}.step", f"must be a non-zero finite number (got {step!r})")
        step = float(step)
        if (stop - start) * step < 0.0:
            raise _FieldError(f"{where}.step", f"{step:g} does not lead from {start:g} to {stop:g} "
                                               f"(allowed: a step with the sign of stop - start)")
        n_f = (stop - start) / step
        if n_f + 1 > MAX_CASES:
            raise _FieldError(f"{where}.step", f"gives {int(n_f) + 1} values (allowed: at most {MAX_CASES})")
        n = int(math.floor(n_f + 1e-9)) + 1
        vals = [start + i * step for i in range(n)]
    out = []
    for v in vals:
        r = float(f"{v:.12g}")
        out.append(0.0 if r == 0.0 else r)
    return out


# --------------------------------------------------------------------------- sampling

class Distribution(StrictModel):
    """Distribution of one sampled variable (units of the case key it sets).

    ``uniform``: ``low`` .. ``high``; ``normal``: ``mean``, ``std``; ``truncated_normal``:
    ``mean``, ``std`` and at least one of ``low``/``high`` (the normal restricted to them).
    """

    distribution: Literal["uniform", "normal", "truncated_normal"] = Field(description="uniform | normal | "
                                                                                      "truncated_normal")
    low: float | None = Field(None, allow_inf_nan=False, description="lower bound (uniform, truncated_normal)")
    high: float | None = Field(None, allow_inf_nan=False, description="upper bound (uniform, truncated_normal)")
    mean: float | None = Field(None, allow_inf_nan=False, description="mean (normal, truncated_normal)")
    std: float | None = Field(None, gt=0.0, allow_inf_nan=False,
                              description="standard deviation (normal, truncated_normal)")

    @model_validator(mode="after")
    def _need(self) -> "Distribution":
        d = self.distribution
        if d == "uniform":
            if self.low is None or self.high is None:
                raise ValueError("uniform needs low and high")
            if not self.low < self.high:
                raise ValueError(f"uniform needs low < high (got {self.low:g}, {self.high:g})")
            if self.mean is not None or self.std is not None:
                raise ValueError("uniform takes low and high only (remove mean/std)")
        else:
            if self.mean is None or self.std is None:
                raise ValueError(f"{d} needs mean and std")
            if d == "normal" and (self.low is not None or self.high is not None):
                raise ValueError("normal takes mean and std only (use truncated_normal for bounds)")
            if d == "truncated_normal":
                if self.low is None and self.high is None:
                    raise ValueError("truncated_normal needs low and/or high")
                lo, hi = self._cdf_bounds()
                if not hi - lo > 1e-9 or (self.low is not None and self.high is not None and not self.low < self.high):
                    raise ValueError("truncated_normal: (almost) no probability between low and high "
                                     "(allowed: low < high within a few std of the mean)")
        return self

    def _z_bounds(self) -> tuple[float, float]:
        z_lo = -math.inf if self.low is None else (self.low - self.mean) / self.std
        z_hi = math.inf if self.high is None else (self.high - self.mean) / self.std
        return z_lo, z_hi

    def _cdf_bounds(self) -> tuple[float, float]:
        z_lo, z_hi = self._z_bounds()
        phi = lambda z: 0.5 * math.erfc(-z / math.sqrt(2.0))  # noqa: E731 - the standard normal CDF
        return (phi(z_lo) if math.isfinite(z_lo) else 0.0), (phi(z_hi) if math.isfinite(z_hi) else 1.0)

    def frozen(self) -> Any:
        """The distribution as a frozen ``scipy.stats`` distribution (``uniform``, ``norm``, ``truncnorm``)."""
        # scipy.stats here, not at the top: it takes longer to import (1.3 s) than the whole
        # config layer, which `regolith check` and the tools load alone (docs/design.md, "Imports")
        from scipy import stats

        if self.distribution == "uniform":
            return stats.uniform(loc=self.low, scale=self.high - self.low)
        if self.distribution == "normal":
            return stats.norm(loc=self.mean, scale=self.std)
        a, b = self._z_bounds()
        return stats.truncnorm(a, b, loc=self.mean, scale=self.std)

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """Values at the probabilities ``u`` in (0, 1) (inverse CDF of :meth:`frozen`)."""
        u = np.clip(np.asarray(u, dtype=np.float64), 1e-12, 1.0 - 1e-12)
        if self.distribution == "uniform":
            return self.low + u * (self.high - self.low)
        x = np.asarray(self.frozen().ppf(u), dtype=np.float64)
        if self.distribution == "truncated_normal":
            x = np.clip(x, -np.inf if self.low is None else self.low, np.inf if self.high is None else self.high)
        return x

    def support(self) -> tuple[float, float]:
        """Range used to scale the variable in reports: the bounds, or mean +- 3 std."""
        if self.distribution == "uniform":
            return float(self.low), float(self.high)
        lo = self.mean - 3.0 * self.std if self.low is None else self.low
        hi = self.mean + 3.0 * self.std if self.high is None else self.high
        return float(lo), float(hi)


class Sampling(StrictModel):
    """Sampled design: ``method``, ``samples``, ``seed`` and the sampled ``variables``."""

    method: Literal["latin_hypercube", "monte_carlo", "saltelli"] = Field(
        "latin_hypercube", description="latin_hypercube | monte_carlo | saltelli (Sobol' indices)")
    samples: int = Field(gt=0, le=MAX_CASES, description="number of samples (saltelli: base samples N)")
    seed: int = Field(0, ge=0, le=2**32 - 1, description="seed of the random generator")
    variables: dict[str, Distribution] = Field(min_length=1, description="sampled case keys and their distributions")

    def unit_samples(self) -> np.ndarray:
        """(n, D) probabilities in (0, 1), seeded by ``seed``: a Latin hypercube
        (``scipy.stats.qmc.LatinHypercube``: one point in each of ``samples``
        equal-probability strata per variable), independent uniforms (NumPy's generator),
        or the Saltelli scheme: for each of N base points the rows A, AB_1 .. AB_D, B
        (AB_i = A with column i from B; A and B the two halves of a scrambled 2D-dimensional
        Sobol' sequence, ``scipy.stats.qmc.Sobol``, as ``SALib.sample.sobol`` makes them),
        the order ``SALib.analyze.sobol`` reads without second-order terms."""
        from scipy.stats import qmc  # here, not at the top: see Distribution.frozen

        d = len(self.variables)
        n = int(self.samples)
        if self.method == "monte_carlo":
            return np.random.default_rng(self.seed).random((n, d))
        if self.method == "latin_hypercube":
            return qmc.LatinHypercube(d=d, seed=self.seed).random(n)
        with warnings.catch_warnings():  # N not a power of 2: the sequence is still valid, less balanced
            warnings.simplefilter("ignore", UserWarning)
            m = qmc.Sobol(d=2 * d, scramble=True, seed=self.seed).random(n)
        m = np.clip(m, 1e-12, 1.0 - 1e-12)
        a, b = m[:, :d], m[:, d:]
        rows = []
        for j in range(n):
            rows.append(a[j])
            for i in range(d):
                ab = a[j].copy()
                ab[i] = b[j, i]
                rows.append(ab)
            rows.append(b[j])
        return np.array(rows)

    def case_count(self) -> int:
        return self.samples * (len(self.variables) + 2) if self.method == "saltelli" else self.samples

    def values(self) -> list[dict[str, float]]:
        """The sampled values (6 significant digits), one dict (variable -> float) per sample."""
        u = self.unit_samples()
        cols = [dist.ppf(u[:, i]) for i, dist in enumerate(self.variables.values())]
        names = list(self.variables)
        return [{names[i]: float(f"{cols[i][j]:.6g}") for i in range(len(names))} for j in range(u.shape[0])]


# --------------------------------------------------------------------------- the matrix

class MatrixTable(StrictModel):
    """The selected combinations: ``columns`` (axis names) and one row of values per case."""

    columns: list[str] = Field(min_length=1, description="axis names, one per row entry")
    rows: list[list[Value]] = Field(min_length=1, description="one list of values per case, in case order")


@dataclass(frozen=True)
class MatrixCase:
    """One expanded case: 1-based ``index``, ``name``, axis and sample ``values``, the case
    document, the ``lander.*`` overrides (dotted path in the lander file -> value) and the
    1-based ``sample`` number (0 without sampling)."""

    index: int
    name: str
    description: str
    values: dict[str, Any]
    data: dict[str, Any]
    lander_overrides: dict[str, Any] = field(default_factory=dict)
    sample: int = 0


def _split(path: str) -> list[tuple[str, int | None]]:
    out = []
    for part in path.split("."):
        m = _INDEX_RE.match(part)
        out.append((m.group(1), int(m.group(2))) if m else (part, None))
    return out


def set_path(doc: dict[str, Any], path: str, value: Any, where: str = "base") -> None:
    """Set a dotted key (``a.b[2].c`` style indices allowed) in a nested document,
    creating tables on the way (a missing list becomes zeros, at least 3 long)."""
    node: Any = doc
    parts = _split(path)
    for i, (key, idx) in enumerate(parts):
        last = i == len(parts) - 1
        if not isinstance(node, dict):
            raise _FieldError(f"{where}.{'.'.join(p for p, _ in parts[:i])}", f"must be a table to hold {path}")
        if idx is None:
            if last:
                node[key] = copy.deepcopy(value)
            else:
                node = node.setdefault(key, {})
            continue
        seq = node.get(key)
        if seq is None:
            seq = [0.0] * max(3, idx + 1)
        elif not isinstance(seq, list):
            seq = list(seq) if isinstance(seq, tuple) else None
        if seq is None or idx >= len(seq):
            raise _FieldError(f"{where}.{key}", f"has no element [{idx}] to hold {path}")
        node[key] = seq
        if last:
            seq[idx] = copy.deepcopy(value)
        else:
            if not isinstance(seq[idx], dict):
                raise _FieldError(f"{where}.{key}[{idx}]", f"must be a table to hold {path}")
            node = seq[idx]


class CaseMatrix(StrictModel):
    """A case matrix file (see the module docstring)."""

    kind: Literal["matrix"] = Field(description='"matrix"')
    name: str = Field(min_length=1, description="name of the matrix")
    description: str = Field(default="", description="free text")
    case_name: str = Field(default="case_{index:02d}",
                           description="template of the case names; {index}, {sample} and the axis names")
    case_description: str = Field(default="{matrix} No. {index}",
                                  description="template of the case descriptions; {index}, {matrix}, axis names")
    base: dict[str, Any] = Field(default_factory=dict, description="keys every case shares (a case file body)")
    axes: dict[str, list[Value]] = Field(default_factory=dict,
                                         description="varied quantities and their values (lists or ranges)")
    table: MatrixTable | None = Field(default=None, description="selected combinations (full factorial when absent)")
    sampling: Sampling | None = Field(default=None, description="sampled variables crossed with the axis combinations")

    @model_validator(mode="before")
    @classmethod
    def _ranges(cls, data: Any) -> Any:
        if isinstance(data, dict) and isinstance(data.get("axes"), dict):
            axes = {}
            for name, v in data["axes"].items():
                axes[name] = expand_range(v, f"axes.{name}") if isinstance(v, dict) else v
            data = dict(data, axes=axes)
        return data

    @model_validator(mode="after")
    def _check(self) -> "CaseMatrix":
        if not self.axes and self.sampling is None:
            raise _FieldError("axes", "needs at least one axis or a [sampling] table")
        for name, values in self.axes.items():
            try:
                axis_path(name)
            except ValueError as exc:
                raise _FieldError(f"axes.{name}", f"{exc}") from None
            if not values:
                raise _FieldError(f"axes.{name}", "needs at least one value")
            for i, v in enumerate(values):
                if any(_same(v, w) for w in values[:i]):
                    raise _FieldError(f"axes.{name}", f"value {v!r} is listed twice")
                if isinstance(v, float) and not math.isfinite(v):
                    raise _FieldError(f"axes.{name}", f"value {v!r} is not finite")
        sampled = list(self.sampling.variables) if self.sampling is not None else []
        for name in sampled:
            try:
                axis_path(name)
            except ValueError as exc:
                raise _FieldError(f"sampling.variables.{name}", f"{exc}") from None
        varied = list(self.axes) + sampled
        paths = [axis_path(n) for n in varied]
        for i, p in enumerate(paths):
            if p in paths[:i]:
                where = f"axes.{varied[i]}" if i < len(self.axes) else f"sampling.variables.{varied[i]}"
                raise _FieldError(where, f"sets {p}, which another axis or variable sets too")
        if self.sampling is not None and self.sampling.method == "saltelli" and self.axes:
            raise _FieldError("sampling.method", "saltelli designs take the sampled variables alone "
                                                 "(allowed: no [axes], or method latin_hypercube/monte_carlo)")
        for key in ("kind", "name", "description"):
            if key in self.base and not (key == "kind" and self.base[key] == "case"):
                raise _FieldError(f"base.{key}", "set by the matrix, remove it from base")
        for name in varied:
            path = axis_path(name)
            if _is_lander_path(path) or "[" in path:
                continue
            node: Any = self.base
            for part in path.split("."):
                if not isinstance(node, dict) or part not in node:
                    break
                node = node[part]
            else:
                where = f"axes.{name}" if name in self.axes else f"sampling.variables.{name}"
                raise _FieldError(f"base.{path}", f"also varied by {where}; remove it from base")
        if self.table is not None:
            cols = self.table.columns
            if len(set(cols)) != len(cols):
                raise _FieldError("table.columns", "a column is listed twice")
            missing = [c for c in cols if c not in self.axes]
            if missing:
                raise _FieldError("table.columns", f"{missing[0]!r} is not an axis (allowed: {', '.join(self.axes)})")
            unused = [a for a in self.axes if a not in cols]
            if unused:
                raise _FieldError(f"axes.{unused[0]}", f"not a column of the table (columns: {', '.join(cols)})")
            seen: list[list[Any]] = []
            for r, row in enumerate(self.table.rows):
                if len(row) != len(cols):
                    raise _FieldError(f"table.rows[{r}]", f"{len(row)} values for {len(cols)} columns")
                for c, v in zip(cols, row):
                    if not any(_same(v, w) for w in self.axes[c]):
                        raise _FieldError(f"table.rows[{r}]", f"{c} = {v!r} is not a value of axes.{c} "
                                                              f"(allowed: {self.axes[c]})")
                if any(all(_same(a, b) for a, b in zip(row, s)) for s in seen):
                    raise _FieldError(f"table.rows[{r}]", "the same combination is listed twice")
                seen.append(row)
        n_cases = self._n_axis_combinations() * (self.sampling.case_count() if self.sampling is not None else 1)
        if n_cases > MAX_CASES:
            where = "sampling.samples" if self.sampling is not None else "axes"
            raise _FieldError(where, f"gives {n_cases} cases (allowed: at most {MAX_CASES})")
        fields = set(self.axes) | set(sampled) | {"index", "matrix", "sample"}
        for tname in ("case_name", "case_description"):
            template = getattr(self, tname)
            try:
                used = {f for _, f, _, _ in string.Formatter().parse(template) if f}
            except ValueError as exc:
                raise _FieldError(f"{tname}", f"bad template ({exc})") from None
            bad = sorted(used - fields)
            if bad:
                raise _FieldError(f"{tname}", f"unknown placeholder {{{bad[0]}}} (allowed: {', '.join(sorted(fields))})")
        names = [c.name for c in self.expand()]
        counts: dict[str, int] = {}
        for n in names:
            counts[n] = counts.get(n, 0) + 1
        dup = sorted(n for n, c in counts.items() if c > 1)
        if dup:
            raise _FieldError("case_name", f"gives the name {dup[0]!r} to several cases; add {{index}}")
        for n in names:
            if not re.match(r"^[A-Za-z0-9_.-]+$", n) or n in (".", ".."):
                raise _FieldError("case_name", f"{n!r} is not a valid file name (letters, digits, _ . -)")
        return self

    def _n_axis_combinations(self) -> int:
        if self.table is not None:
            return len(self.table.rows)
        return math.prod(len(v) for v in self.axes.values()) if self.axes else 1

    def axis_combinations(self) -> list[dict[str, Any]]:
        """Axis values of every combination (without the samples), in order."""
        if self.table is not None:
            return [dict(zip(self.table.columns, row)) for row in self.table.rows]
        if not self.axes:
            return [{}]
        names = list(self.axes)
        return [dict(zip(names, combo)) for combo in itertools.product(*(self.axes[n] for n in names))]

    def combinations(self) -> list[dict[str, Any]]:
        """Axis (and sampled) values of every case, in case order: each axis combination
        crossed with every sample."""
        combos = self.axis_combinations()
        if self.sampling is None:
            return combos
        samples = self.sampling.values()
        return [dict(c, **s) for c in combos for s in samples]

    def expand(self) -> list[MatrixCase]:
        """The case documents (``kind = "case"``), one per combination."""
        out = []
        n_samples = self.sampling.case_count() if self.sampling is not None else 0
        for i, values in enumerate(self.combinations(), start=1):
            sample = (i - 1) % n_samples + 1 if n_samples else 0
            fmt = dict(values, index=i, matrix=self.name, sample=sample)
            try:
                name = self.case_name.format(**fmt)
            except (ValueError, TypeError, KeyError, IndexError, AttributeError) as exc:
                raise _FieldError("case_name", f"cannot fill the template for case {i} ({exc})") from None
            try:
                desc = self.case_description.format(**fmt)
            except (ValueError, TypeError, KeyError, IndexError, AttributeError) as exc:
                raise _FieldError("case_description", f"cannot fill the template for case {i} ({exc})") from None
            data: dict[str, Any] = {"kind": "case", "name": name, "description": desc}
            for k, v in copy.deepcopy(self.base).items():
                if k != "kind":
                    data[k] = v
            overrides: dict[str, Any] = {}
            for axis, v in values.items():
                path = axis_path(axis)
                if _is_lander_path(path):
                    overrides[path[len("lander."):]] = copy.deepcopy(v)
                    continue
                set_path(data, path, v)
            out.append(MatrixCase(index=i, name=name, description=desc, values=values, data=data,
                                  lander_overrides=overrides, sample=sample))
        return out

    def resolved(self) -> dict[str, Any]:
        """Every value after defaults (the expanded cases come from :meth:`expand`)."""
        return self.model_dump(mode="json", exclude_none=True)


def lander_document(case: MatrixCase, relative_to: str | Path | None) -> dict[str, Any] | None:
    """The lander file document of a case with its ``lander.*`` overrides applied (``None``
    without overrides). ``relative_to``: the matrix file (lander paths are relative to it)."""
    if not case.lander_overrides:
        return None
    name = case.data.get("lander")
    if not isinstance(name, str) or not name:
        raise _FieldError(f"{case.name}.lander", "lander.* overrides need the case's lander (a name or path)")
    try:
        doc = read_toml(lander_path(name, relative_to))
    except ConfigError as exc:
        raise _FieldError(f"{case.name}.lander", exc.problem) from None
    for path, v in case.lander_overrides.items():
        set_path(doc, path, v, where=f"{case.name}.lander")
    return doc


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _read_with_extends(path: Path, depth: int = 0) -> dict[str, Any]:
    data = read_toml(path)
    ext = data.pop("extends", None)
    if ext is None:
        return data
    if not isinstance(ext, str) or not ext:
        raise ConfigError("must be a path to a matrix file (relative to this file)", field="extends",
                          source=str(path))
    if depth >= 8:
        raise ConfigError("too many nested extends (allowed: 8)", field="extends", source=str(path))
    parent_path = (path.parent / ext)
    if not parent_path.is_file():
        raise ConfigError(f"file {ext!r} not found (relative to {path.parent})", field="extends", source=str(path))
    parent = _read_with_extends(parent_path, depth + 1)
    if parent.get("kind") != "matrix":
        raise ConfigError(f"{ext!r} is not a matrix file (allowed: a file with kind = \"matrix\")",
                          field="extends", source=str(path))
    merged = copy.deepcopy(parent)
    for k, v in data.items():
        merged[k] = _merge(parent[k], v) if k == "base" and isinstance(parent.get(k), dict) and isinstance(v, dict) \
            else copy.deepcopy(v)
    return merged


def load_matrix(path: str | Path, validate_cases: bool = True) -> CaseMatrix:
    """Read and validate a matrix file (``kind = "matrix"``).

    With ``validate_cases`` every expanded case is validated as a case file placed next
    to the matrix file (lander and all, with its ``lander.*`` overrides); an error names
    the case, e.g. ``case_07.touchdown.vertical_speed``.
    """
    p = Path(path)
    data = _read_with_extends(p)
    try:
        matrix = CaseMatrix.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        err = errors[0].get("ctx", {}).get("error") if errors else None
        if isinstance(err, _FieldError):  # whole-matrix check: it knows its field
            more = f" [and {len(errors) - 1} more errors]" if len(errors) > 1 else ""
            raise ConfigError(err.problem + more, field=err.field, source=str(p)) from None
        raise from_pydantic(exc, source=str(p)) from None
    if validate_cases:
        for case in matrix.expand():
            where = case.name
            try:
                doc = lander_document(case, p)
                lander = None
                if doc is not None:
                    where = f"{case.name}.lander"
                    lander = parse_lander(doc, source=str(p.parent / f"{case.name}.lander.toml"))
                    where = case.name
                src = str(p.parent / f"{case.name}.toml")
                if lander is None:
                    parse_case(case.data, source=src)
                else:
                    _parse_case_with_lander(case.data, lander, src)
            except _FieldError as exc:
                raise ConfigError(f"{exc.problem} (case {case.index} of the matrix)", field=exc.field,
                                  source=str(p)) from None
            except ConfigError as exc:
                field_name = f"{where}.{exc.field}" if exc.field else where
                raise ConfigError(f"{exc.problem} (case {case.index} of the matrix)", field=field_name,
                                  source=str(p)) from None
    return matrix


def _parse_case_with_lander(data: dict[str, Any], lander: Any, source: str) -> Any:
    """Validate a case document that flies ``lander`` (a validated lander config)."""
    case = CaseConfig.parse(dict(data, lander=f"{data.get('name', 'case')}.lander.toml"), source=source)
    case._source = source
    case._lander = lander
    return case


# --------------------------------------------------------------------------- TOML writing

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _string(s: str) -> str:
    """TOML basic string: quotes, backslashes and every control character escaped."""
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _key(k: str) -> str:
    return k if _BARE.match(k) else _string(k)


def _scalar(v: Any, digits: int | None = None) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        r = repr(float(f"{v:.{digits}g}")) if digits else repr(v)
        return r if any(c in r for c in ".en") else r + ".0"
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, Path):
        return _string(v.as_posix())
    if hasattr(v, "item") and not hasattr(v, "__len__"):  # numpy scalar
        return _scalar(v.item(), digits)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(str(k))} = {_scalar(x, digits)}" for k, x in v.items()
                                if x is not None) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_scalar(x, digits) for x in v) + "]"
    if hasattr(v, "tolist"):
        return _scalar(v.tolist(), digits)
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def _is_table_list(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def dumps_toml(data: dict[str, Any], comments: dict[str, str] | None = None, header: str = "",
               digits: int | None = None) -> str:
    """Write a nested dict as TOML text.

    ``comments`` maps dotted keys (``"touchdown.gap"``; list items share their list's key)
    to a trailing comment, e.g. the unit. ``None`` values are written as comments.
    ``digits`` rounds floats to that many significant digits (for display; default exact).
    """
    comments = comments or {}
    lines: list[str] = [f"# {h}" if h else "#" for h in header.splitlines()] if header else []

    def emit(table: dict[str, Any], path: list[str], header_line: str | None) -> None:
        scalars = [(k, v) for k, v in table.items() if not isinstance(v, dict) and not _is_table_list(v)]
        subs = [(k, v) for k, v in table.items() if isinstance(v, dict)]
        arrays = [(k, v) for k, v in table.items() if _is_table_list(v)]
        if header_line is not None:
            if lines and lines[-1] != "":
                lines.append("")
            dotted = ".".join(path)
            lines.append(header_line + (f"  # {comments[dotted]}" if dotted in comments else ""))
        for k, v in scalars:
            dotted = ".".join(path + [str(k)])
            note = comments.get(dotted)
            if v is None:
                lines.append(f"# {_key(str(k))} = (not set)" + (f"  # {note}" if note else ""))
                continue
            line = f"{_key(str(k))} = {_scalar(v, digits)}"
            lines.append(line + (f"  # {note}" if note else ""))
        for k, v in subs:
            p = path + [str(k)]
            emit(v, p, "[" + ".".join(_key(x) for x in p) + "]")
        for k, v in arrays:
            p = path + [str(k)]
            for item in v:
                emit(item, p, "[[" + ".".join(_key(x) for x in p) + "]]")

    emit(data, [], None)
    return "\n".join(lines).rstrip("\n") + "\n"


def render_case(case: MatrixCase, matrix_file: str = "matrix.toml", generator: str = "") -> str:
    """TOML text of one expanded case, with a header naming its source."""
    head = f"generated from {matrix_file}" + (f" by {generator}" if generator else "") + "; do not edit by hand"
    head += f"\ncase {case.index}: " + ", ".join(f"{k} = {v}" for k, v in case.values.items())
    return dumps_toml(case.data, header=head)
