"""What the command line prints besides results: the package's log messages (standard
:mod:`logging`, logger ``regolith_sim``) and Warp's start-up output.

:func:`configure_logging` sets the verbosity of a command: ``-q`` warnings and errors
only, default also the informative lines, ``-v`` also debug lines (and Warp's own
messages, tracebacks of unexpected errors). Messages go to stderr, one line each,
warnings prefixed ``warning:``.

:func:`init_warp` starts Warp's runtime. On a machine without an NVIDIA driver, Warp's
native library prints ``Warp CUDA warning: Could not find or load the NVIDIA CUDA
driver`` when it starts; a command that runs on the CPU does not need a driver, so the
line is dropped there (other output of the start-up is passed on).
"""

from __future__ import annotations

import logging
import os
import sys
import tempfile

__all__ = ["configure_logging", "init_warp", "CUDA_DRIVER_WARNING"]

#: the start-up line of Warp's native library on a machine without an NVIDIA driver
CUDA_DRIVER_WARNING = "Could not find or load the NVIDIA CUDA driver"


class _LineFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage().replace("\n", " ")
        if record.levelno >= logging.ERROR:
            return f"error: {msg}"
        if record.levelno >= logging.WARNING:
            return f"warning: {msg}"
        if record.levelno < logging.INFO:
            return f"debug: {record.name}: {msg}"
        return msg


def configure_logging(verbosity: int = 0) -> logging.Logger:
    """Log level of the ``regolith_sim`` logger for a command: ``verbosity`` < 0 (``-q``)
    WARNING, 0 INFO, > 0 (``-v``) DEBUG; one handler on stderr (replaced on a second call)."""
    logger = logging.getLogger("regolith_sim")
    level = logging.WARNING if verbosity < 0 else logging.INFO if verbosity == 0 else logging.DEBUG
    logger.setLevel(level)
    for h in list(logger.handlers):
        if getattr(h, "_regolith", False):
            logger.removeHandler(h)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_LineFormatter())
    handler._regolith = True  # type: ignore[attr-defined]
    logger.addHandler(handler)
    return logger


def init_warp(verbosity: int = 0, cuda_wanted: bool = False) -> None:
    """Start Warp quietly: its banner, module-load lines and the missing-driver warning
    only with ``verbosity`` > 0 (a command that asks for a CUDA device the machine lacks
    says so itself, in one line). ``cuda_wanted`` is kept for callers that pass it."""
    import warp as wp  # here: `regolith --help` does not pay for Warp (docs/design.md, "Imports")

    if verbosity <= 0:
        wp.config.quiet = True
        if hasattr(wp, "LOG_WARNING"):  # warp >= 1.19: module-load lines are info-level logs
            wp.config.log_level = wp.LOG_WARNING
    if verbosity > 0:
        wp.init()
        return
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read().decode("utf-8", "replace")
    rest = [ln for ln in text.splitlines() if CUDA_DRIVER_WARNING not in ln]
    if any(ln.strip() for ln in rest):
        sys.stderr.write("\n".join(rest) + "\n")
