"""Load any input file by its top-level ``kind`` key.

``load_file(path)`` reads the TOML, looks at ``kind`` and hands the file to the loader
of that kind (``load_soil``, ``load_terrain``, ``load_lander``, ``load_case``,
``load_matrix``, ``load_drop_test``, ``load_impact``). A missing or unknown kind is a one-line :class:`ConfigError` listing
the allowed kinds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from .base import read_toml
from .case import load_case
from .drop_test import load_drop_test
from .errors import ConfigError
from .impact import load_impact
from .lander import load_lander
from .matrix import load_matrix
from .soil import load_soil
from .terrain import load_terrain

#: kind -> its loader
LOADERS: dict[str, Callable[..., Any]] = {
    "soil": load_soil,
    "terrain": load_terrain,
    "lander": load_lander,
    "case": load_case,
    "matrix": load_matrix,
    "drop_test": load_drop_test,
    "impact": load_impact,
}

KINDS: tuple[str, ...] = tuple(LOADERS)


def file_kind(data: dict[str, Any], source: str | None = None) -> str:
    """The ``kind`` of a parsed input document; ConfigError when missing or unknown."""
    allowed = ", ".join(f'"{k}"' for k in KINDS)
    if "kind" not in data:
        raise ConfigError(f"required key is missing (allowed: {allowed})", field="kind", source=source)
    kind = data["kind"]
    if not isinstance(kind, str) or kind not in LOADERS:
        raise ConfigError(f"unknown kind {kind!r} (allowed: {allowed})", field="kind", source=source)
    return kind


def loader_for(kind: str) -> Callable[[str | Path], Any]:
    """The ``load_<kind>`` function of a kind."""
    return LOADERS[kind]


def load_kind(path: str | Path) -> tuple[str, Any]:
    """``(kind, validated model)`` of an input file."""
    p = Path(path)
    data = read_toml(p)
    kind = file_kind(data, source=str(p))
    return kind, loader_for(kind)(p)


def load_file(path: str | Path) -> Any:
    """Validate an input file of any kind and return its model."""
    return load_kind(path)[1]
