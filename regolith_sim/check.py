"""``regolith check FILE.toml``: validate an input file without running it.

:func:`check_file` loads the file with the loader of its ``kind`` (full validation,
including the files it refers to) and returns the resolved values as TOML text, each
value annotated with the unit/description of its model field. :func:`check_text` adds,
for an MPM case, the pre-flight facts that ``regolith run`` checks
(:mod:`regolith_sim.touchdown.preflight`).
"""

from __future__ import annotations

import ast
import functools
import inspect
import textwrap
from pathlib import Path
from typing import Any

from regolith_sim.config.errors import ConfigError
from regolith_sim.config.loader import load_kind
from regolith_sim.config.matrix import dumps_toml
from regolith_sim.touchdown import run_folder
from regolith_sim.touchdown.preflight import (check_case, check_device, check_output_dir, estimate_output_bytes,
                                              format_bytes, mpm_facts)
from regolith_sim.touchdown.terrain_facts import shaped_ground_text

__all__ = ["check_file", "check_text", "resolved_dict", "field_comments"]

#: significant digits of the floats that ``regolith check`` prints
DISPLAY_DIGITS = 7


def resolved_dict(model: Any) -> dict[str, Any]:
    """The model's ``resolved()`` dict (every value after defaults), else its JSON dump."""
    if hasattr(model, "resolved"):
        data = model.resolved()
    elif hasattr(model, "model_dump"):
        data = model.model_dump(mode="json")
    else:  # pragma: no cover - loaders return pydantic models
        data = dict(model)
    if not isinstance(data, dict):
        raise TypeError(f"resolved() of {type(model).__name__} must return a dict")
    return data


def _short(text: str, limit: int = 90) -> str:
    line = " ".join(text.replace("``", "").split())
    return line if len(line) <= limit else line[: limit - 3].rstrip() + "..."


@functools.lru_cache(maxsize=None)
def _attribute_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings (a string literal right after an annotated field) of a class and its bases."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if klass is object or not hasattr(klass, "model_fields"):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        if not tree.body or not isinstance(tree.body[0], ast.ClassDef):
            continue
        body = tree.body[0].body
        for a, b in zip(body, body[1:]):
            if (isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name) and isinstance(b, ast.Expr)
                    and isinstance(b.value, ast.Constant) and isinstance(b.value.value, str)):
                out[a.target.id] = b.value.value
    return out


def field_comments(model: Any, prefix: str = "") -> dict[str, str]:
    """Dotted key -> field description of a pydantic model, its sub-models and lists of them.

    The description is the field's ``description`` or, failing that, its attribute
    docstring (the units are written there by convention).
    """
    out: dict[str, str] = {}
    fields = getattr(type(model), "model_fields", None)
    if not fields:
        return out
    docs = _attribute_docs(type(model))
    for name, info in fields.items():
        key = info.alias or name
        dotted = f"{prefix}{key}"
        text = info.description or docs.get(name)
        if text:
            out[dotted] = _short(text)
        value = getattr(model, name, None)
        if hasattr(type(value), "model_fields"):
            out.update(field_comments(value, dotted + "."))
        elif isinstance(value, (list, tuple)) and value and hasattr(type(value[0]), "model_fields"):
            out.update(field_comments(value[0], dotted + "."))
        elif isinstance(value, dict):
            for k, v in value.items():
                if hasattr(type(v), "model_fields"):
                    out.update(field_comments(v, f"{dotted}.{k}."))
    return out


def check_file(path: str | Path) -> str:
    """Validate ``path`` fully and return its resolved values as annotated TOML text.

    Raises :class:`ConfigError` (one line, naming the field) when the file is invalid.
    """
    p = Path(path)
    kind, model = load_kind(p)
    data = resolved_dict(model)
    comments = field_comments(model)
    header = f"{p}: valid {kind} file; resolved values (units as the comments say)"
    if "kind" not in data:
        data = dict({"kind": kind}, **data)
    body = dumps_toml(data, comments=comments, header=header, digits=DISPLAY_DIGITS)
    if kind == "matrix":
        body += _matrix_table(model)
    return body


def _matrix_table(matrix: Any) -> str:
    """A plain table of the expanded cases of a matrix, as TOML comments."""
    cases = matrix.expand()
    cols = list(cases[0].values) if cases else []
    rows = [["name"] + cols] + [[c.name] + [str(c.values[k]) for k in cols] for c in cases]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["", f"# {len(cases)} cases:"]
    for r in rows:
        lines.append("#   " + "  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip())
    return "\n".join(lines) + "\n"


def _check_out(out: str | Path, need_bytes: int) -> None:
    """What ``regolith run`` checks of its output folder, without making or changing
    anything: the folder rules (another run's files), writable, room for the output."""
    files = run_folder.run_files(out)
    if files:
        rec = run_folder.read_record(out)
        raise ConfigError(f"{out} holds the files of a run ({run_folder.describe(rec)}) (allowed: regolith run "
                          f"--overwrite to replace it, --resume to continue it, or another --out)", field="out")
    check_output_dir(out, need_bytes, create=False)


def check_text(path: str | Path, resolution: str | None = None, device: str | None = None,
               out: str | Path | None = None) -> str:
    """``regolith check`` output: :func:`check_file` and, for a case on MPM soil, the
    resolved terrain and soil, the particle count, the memory and output size estimates
    (:mod:`regolith_sim.touchdown.preflight`, which ``regolith run`` checks too) as TOML
    comments (the text stays valid TOML). ``resolution`` and ``device`` default to the
    case's.

    A case that ``regolith run`` would refuse before it starts is refused here with the
    same one-line :class:`ConfigError`: an unknown or missing device, a soil block that
    does not fit the device's memory, and — with ``out`` — an output folder that is not
    writable, lacks the room or holds another run. Inputs outside the validated range
    are logged as warnings, as the run does."""
    text = check_file(path)
    kind, model = load_kind(path)
    text += shaped_ground_text(kind, model, path)  # builds and checks a shaped ground as a run does
    if kind != "case":
        if resolution is not None:
            raise ConfigError("--resolution applies to case files only", field="resolution")
        if device is not None:
            check_device(device)
        if out is not None:
            if kind != "drop_test":
                raise ConfigError("--out applies to case and drop-test files only", field="out")
            _check_out(out, 0)
        return text
    if getattr(model.terrain, "kind", "rigid") != "mpm":
        if resolution is not None:
            raise ConfigError("--resolution applies to MPM cases only (allowed: leave it out for a rigid terrain)",
                              field="resolution", source=str(path))
        check_case(model, device=device)
        est = estimate_output_bytes(model)
        if out is not None:
            _check_out(out, est["total"])
        return text + f"\n# rigid ground: output about {format_bytes(est['total'])}\n"
    dev = check_case(model, resolution, device)
    f = mpm_facts(model, resolution, dev)
    est = estimate_output_bytes(model, f["resolution"], particles=f["particles"], grid_cells=f["grid_nodes"])
    if out is not None:
        _check_out(out, est["total"])
    nx, ny, nz, nv = f["cells"]
    blocks = f"{f['blocks']} soil patches (one per footpad), each " if f.get("blocks", 1) > 1 else ""
    lines = ["", f"# soil block at resolution {f['resolution']!r} (terrain file {f['terrain_file']}):",
             f"#   cell size {f['cell_size_m']:g} m, {blocks}{nx} x {ny} x {nz} soil cells + {nv} void cells, "
             f"{f['grid_nodes']:,} grid nodes",
             f"#   particles {f['particles']:,}, memory estimate {format_bytes(f['memory_bytes'])} "
             f"({f['memory_bytes'] / max(f['particles'], 1):.0f} B per particle)"
             + (f" of {format_bytes(f['available_bytes'])} available on {f['device']}" if f["available_bytes"]
                else f" (memory of {f['device']} unknown)"),
             f"#   output about {format_bytes(est['total'])} (VTK {format_bytes(est['vtk'])}, checkpoints "
             f"{format_bytes(est['checkpoints'])}, time series {format_bytes(est['timeseries'])})",
             "# resolved terrain (slope of the case):"]
    terrain = {k: v for k, v in f["terrain"].items() if k != "soil"}  # the case's soil replaces the terrain's
    lines += ["#   " + ln if ln else "#" for ln in dumps_toml(terrain, digits=7).splitlines()]
    lines.append("# resolved soil:")
    lines += ["#   " + ln if ln else "#" for ln in dumps_toml(f["soil"], digits=7).splitlines()]
    return text + "\n".join(lines) + "\n"
