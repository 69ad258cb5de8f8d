"""The project's own validation error.

Every problem with user input (TOML files, CLI arguments, case matrices) is raised as
:class:`ConfigError`. Its message is a single line that names the field (dotted path,
e.g. ``soil.friction_angle``), what is wrong and the allowed range, so the CLI can print
it without a traceback.
"""

from __future__ import annotations

import math
from typing import Any


class ConfigError(ValueError):
    """Invalid user input. ``str(err)`` is one line: ``<source>: <field>: <problem>``."""

    def __init__(self, message: str, field: str | None = None, source: str | None = None):
        self.field = field
        self.source = source
        self.problem = message
        parts = [p for p in (source, field, message) if p]
        super().__init__(": ".join(parts).replace("\n", " "))


def _loc_to_field(loc: tuple[Any, ...], prefix: str = "") -> str:
    items = [prefix] if prefix else []
    for part in loc:
        if isinstance(part, int):
            items.append(f"[{part}]")
        else:
            items.append(str(part))
    field = ".".join(items)
    return field.replace(".[", "[")


def _item_count_problem(errors: list[dict[str, Any]], first: dict[str, Any]) -> tuple[str, int] | None:
    """For a fixed-length list (a tuple field) given too few items pydantic reports each
    missing item (``attitude_deg[2]: missing``); this turns them into one problem:
    ``("expects 3 values, got 2", further errors of the same list)``. None otherwise."""
    loc = tuple(first.get("loc", ()))
    value = first.get("input")
    if first.get("type") != "missing" or not loc or not isinstance(loc[-1], int) or not isinstance(value, (list, tuple)):
        return None
    parent = loc[:-1]
    same = [e for e in errors if e.get("type") == "missing" and tuple(e.get("loc", ()))[:-1] == parent
            and isinstance(tuple(e.get("loc", ()))[-1], int)]
    expected = len(value) + len(same)
    return f"expects {expected} values, got {len(value)}", len(same) - 1


def from_pydantic(exc: Exception, source: str | None = None, prefix: str = "") -> ConfigError:
    """Turn a ``pydantic.ValidationError`` into a one-line :class:`ConfigError`.

    The first error is reported (the most useful one for a person editing a file); the
    count of further errors is appended.
    """
    errors = exc.errors() if hasattr(exc, "errors") else []
    if not errors:
        return ConfigError(str(exc).splitlines()[0], source=source)
    first = errors[0]
    loc = tuple(first.get("loc", ()))
    kind = first.get("type", "")
    msg = first.get("msg", "invalid value")
    value = first.get("input")
    count = _item_count_problem(errors, first)
    skip = 0
    if count is not None:  # a list of fixed length given too few items: one problem, on the list
        msg, skip = count
        loc = loc[:-1]
    elif kind == "extra_forbidden":
        msg = "unknown key (check the spelling; see the README for the allowed keys)"
    elif kind == "missing":
        msg = "required key is missing"
    elif kind == "too_long" and isinstance(first.get("ctx"), dict) and "max_length" in first["ctx"]:
        ctx = first["ctx"]
        msg = f"expects {ctx['max_length']} values, got {ctx.get('actual_length', len(value or ()))}"
    elif kind == "finite_number" or (isinstance(value, float) and not math.isfinite(value)):
        msg = "not a finite number"
    field = _loc_to_field(loc, prefix)
    # pydantic prefixes custom ValueErrors with "Value error, "
    msg = msg.removeprefix("Value error, ")
    if ("input" in first and kind not in ("extra_forbidden", "missing", "too_long") and count is None
            and not isinstance(value, dict)):
        msg = f"{msg} (got {value!r})"
    more = len(errors) - 1 - skip
    if more:
        msg += f" [and {more} more error{'s' if more > 1 else ''}]"
    return ConfigError(msg, field=field or None, source=source)
