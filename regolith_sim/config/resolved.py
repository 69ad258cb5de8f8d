"""The resolved configuration of a run as input files that repeat it.

A run writes ``config.resolved.toml`` beside its results: a case file (``kind = "case"``)
with every default filled in, which ``regolith run DIR/config.resolved.toml`` runs again
with the same result (bit for bit on the same device). What the case refers to is
resolved too and written next to it, so the folder repeats the run on its own even when
the built-in files or the files the case named change:

* ``lander.resolved.toml`` — the lander (a lander file, every default filled in, the
  body-frame points of each leg as comments); the case names it as its ``lander``;
* ``terrain.resolved.toml`` — MPM cases: the terrain file the case named (as a terrain
  file); the case names it as its ``terrain.terrain``, and its soil (a preset, a file or a
  table) goes inline as ``terrain.soil``.

:func:`resolved_case_files` returns the texts (file name -> TOML); the run writes them.
:func:`resolved_drop_test_text` is the same for a drop-test file (it refers to no other file).
"""

from __future__ import annotations

from typing import Any

from .case import CaseConfig, MPMTerrainConfig
from .matrix import dumps_toml
from .soil import load_soil
from .terrain import load_terrain, terrain_path

__all__ = ["RESOLVED_CASE", "RESOLVED_LANDER", "RESOLVED_TERRAIN", "RESOLVED_FILES", "resolved_case_files",
           "resolved_drop_test_text"]

RESOLVED_CASE = "config.resolved.toml"
RESOLVED_LANDER = "lander.resolved.toml"
RESOLVED_TERRAIN = "terrain.resolved.toml"
#: every file :func:`resolved_case_files` may write
RESOLVED_FILES = (RESOLVED_CASE, RESOLVED_LANDER, RESOLVED_TERRAIN)


def _lander_text(case: CaseConfig) -> str:
    lander = case.lander_config
    doc = lander.model_dump(mode="json")
    derived = lander.resolved()
    lines = [f"resolved lander of case {case.name} ({lander.name}; from {case.lander!r}): every default filled in",
             "body-frame points of each leg (m), derived from the values below:"]
    for k, leg in enumerate(derived.get("legs", [])):
        pts = ", ".join(f"{n} = [{', '.join(f'{x:.9g}' for x in v)}]" for n, v in leg.get("body_frame", {}).items())
        lines.append(f"  leg {k + 1}: {pts}")
    return dumps_toml(doc, header="\n".join(lines))


def resolved_case_files(case: CaseConfig, notes: str = "") -> dict[str, str]:
    """``{file name: TOML text}`` of the run of ``case`` (overrides already applied to it,
    e.g. a duration or resolution given on the command line): :data:`RESOLVED_CASE`,
    :data:`RESOLVED_LANDER` and, for an MPM case, :data:`RESOLVED_TERRAIN`. ``notes``: more
    header lines (e.g. how the run was started)."""
    doc: dict[str, Any] = case.model_dump(mode="json")
    doc["lander"] = RESOLVED_LANDER
    doc["honeycomb"] = case.honeycomb_active
    files = {RESOLVED_LANDER: _lander_text(case)}
    tc = case.terrain
    if isinstance(tc, MPMTerrainConfig):
        tpath = terrain_path(tc.terrain, case.source)
        terrain = load_terrain(tpath)
        files[RESOLVED_TERRAIN] = dumps_toml(terrain.model_dump(mode="json"),
                                             header=f"resolved terrain of case {case.name} (from {tc.terrain!r})")
        doc["terrain"]["terrain"] = RESOLVED_TERRAIN
        doc["terrain"]["soil"] = load_soil(tc.soil, source=case.source, prefix="terrain.soil").model_dump(mode="json")
    head = (f"resolved configuration of case {case.name}: a case file that repeats the run "
            f"(regolith run {RESOLVED_CASE} --out NEW_DIR)")
    if notes:
        head += "\n" + notes
    files[RESOLVED_CASE] = dumps_toml(doc, header=head)
    return files


def resolved_drop_test_text(cfg: Any) -> str:
    """A drop-test file with every default filled in (runs as the original did)."""
    return dumps_toml(cfg.model_dump(mode="json"),
                      header=f"resolved configuration of drop test {cfg.name}: a drop-test file that repeats the run")
