"""Common base for every configuration model and the TOML reader.

All models forbid unknown keys so a misspelt key is an error, not silently ignored, and
refuse NaN and infinite numbers (TOML has ``nan`` and ``inf``): a value that is not a
finite number is an error naming its field.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Mapping, TypeVar

from pydantic import BaseModel, ConfigDict, ValidationError

from .errors import ConfigError, from_pydantic

M = TypeVar("M", bound="StrictModel")


class StrictModel(BaseModel):
    """Pydantic model that rejects unknown keys and non-finite numbers and validates on
    assignment and in :meth:`model_copy` (``case.model_copy(update={"duration": -5})`` is a
    :class:`ConfigError`, as ``case.duration = -5`` is)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, populate_by_name=True,
                              allow_inf_nan=False)

    def model_copy(self: M, *, update: Mapping[str, Any] | None = None, deep: bool = False) -> M:
        """A copy with the fields of ``update`` changed, each validated as an assignment
        (the model's validators run too); a bad value is a :class:`ConfigError` naming the
        field. Private attributes (e.g. a case's source file) are kept."""
        copy = super().model_copy(deep=deep)
        for name, value in (update or {}).items():
            if name not in type(self).model_fields:
                raise ConfigError("unknown key (allowed: " + ", ".join(type(self).model_fields) + ")", field=name)
            try:
                setattr(copy, name, value)
            except ValidationError as exc:
                raise from_pydantic(exc) from None
        return copy

    @classmethod
    def parse(cls: type[M], data: Any, source: str | None = None, prefix: str = "") -> M:
        """Validate ``data``; raise :class:`ConfigError` naming the field on failure."""
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise from_pydantic(exc, source=source, prefix=prefix) from None


#: the byte-order mark some editors put at the start of a UTF-8 file
UTF8_BOM = b"\xef\xbb\xbf"


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file (a leading UTF-8 byte-order mark is skipped); a folder, a missing
    file, a file that is not UTF-8 text and syntax errors become :class:`ConfigError`."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError("is a folder, not a file (allowed: a .toml file)", source=str(p))
    if not p.is_file():
        raise ConfigError("file not found", source=str(p))
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read the file ({exc.strerror or type(exc).__name__})", source=str(p)) from None
    raw = raw.removeprefix(UTF8_BOM)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError("not a UTF-8 text file", source=str(p)) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"TOML syntax error: {exc}", source=str(p)) from None
