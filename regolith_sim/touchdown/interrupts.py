"""SIGINT and SIGTERM during a run: stop at the end of the current step.

A run installs the handlers with :func:`stop_signals` (a context manager; the previous
handlers come back when it ends). Outside the stepping loop a signal stops the run at
once (:class:`RunInterrupted` is raised where the program is, e.g. while the soil block
settles: nothing of the run is computed yet). Inside the loop — from
:func:`begin_steps` on — the first signal only sets a flag that the loop reads once per
step with :func:`stop_requested`; the loop then ends the step, the run writes what it has
(time-series rows, a partial ``summary.json`` with ``"status": "interrupted"``, a final
checkpoint of an MPM run) and raises :class:`RunInterrupted`. A second signal while it
does so stops it at once (the files being written are atomic: each is complete or absent).

``RunInterrupted.exit_code`` is the shell's convention, 128 + signal number: 130 for
SIGINT (Ctrl-C), 143 for SIGTERM. It derives from ``BaseException`` (like
``KeyboardInterrupt``), so that ``except Exception`` blocks that record a failed case do
not take an interruption for a failure.

Signal handlers can only be installed in the main thread; elsewhere :func:`stop_signals`
does nothing and the default behaviour stays.
"""

from __future__ import annotations

import logging
import signal
import threading
from contextlib import contextmanager
from typing import Any, Iterator

__all__ = ["RunInterrupted", "stop_signals", "begin_steps", "stop_requested", "stop_signal", "signal_name", "request_stop",
           "reset", "SIGNALS", "exit_code_for"]

log = logging.getLogger(__name__)

#: the signals that stop a run at the end of its current step
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def exit_code_for(signum: int) -> int:
    """The shell's exit status of a process stopped by ``signum``: 128 + its number
    (130 for SIGINT, 143 for SIGTERM)."""
    return 128 + int(signum)


def signal_name(signum: int | None) -> str:
    try:
        return signal.Signals(int(signum)).name
    except (TypeError, ValueError):
        return "signal"


class RunInterrupted(BaseException):
    """A run stopped by SIGINT or SIGTERM. ``signum``: the signal; ``time_s``: simulated
    time reached (None before the first step); ``checkpoint``: the checkpoint written
    (None: none); ``out_dir``: the run's folder; ``resume``: one line saying how to go on
    (set by the runner, which knows the command)."""

    def __init__(self, signum: int, time_s: float | None = None, checkpoint: Any = None, out_dir: Any = None,
                 resume: str = "", phase: str = "setup"):
        self.signum = int(signum)
        self.time_s = time_s
        self.phase = phase  # "setup" (before the first step), "again" (a second signal), "matrix"
        self.checkpoint = checkpoint
        self.out_dir = out_dir
        self.resume = resume
        super().__init__(self.message())

    @property
    def exit_code(self) -> int:
        return exit_code_for(self.signum)

    def message(self) -> str:
        if self.time_s is not None:
            where = f" at t = {self.time_s:.6g} s"
        elif self.phase == "again":
            where = " a second time: stopped at once (each file written is complete or absent)"
        elif self.phase == "setup":
            where = " before the first step"
        else:
            where = ""
        text = f"interrupted by {signal_name(self.signum)}{where}"
        if self.resume:
            text += f"; {self.resume}"
        return text

    def __str__(self) -> str:
        return self.message()


class _State:
    def __init__(self) -> None:
        self.signum: int | None = None
        self.deferring = False
        self.depth = 0


_STATE = _State()


def stop_requested() -> bool:
    """Whether a stop signal arrived (read once per step by the loops)."""
    return _STATE.signum is not None


def stop_signal() -> int | None:
    """The signal that asked the run to stop (None: none)."""
    return _STATE.signum


def begin_steps() -> None:
    """From now on (until :func:`stop_signals` ends) a first signal only sets the flag
    that :func:`stop_requested` reads: the loop stops at the end of its step."""
    _STATE.deferring = True


def request_stop(signum: int = signal.SIGINT) -> None:
    """Ask the run to stop as a signal would (tests and the matrix's workers use it)."""
    _handler(signum, None)


def reset() -> None:
    """Forget a stop request (a new run begins)."""
    _STATE.signum = None
    _STATE.deferring = False


def _handler(signum: int, frame: Any) -> None:
    first = _STATE.signum is None
    _STATE.signum = int(signum)
    if _STATE.deferring and first:
        log.warning("%s: stopping at the end of the current step (send it again to stop at once)",
                    signal_name(signum))
        return
    raise RunInterrupted(signum, phase="again" if _STATE.deferring else "setup")


@contextmanager
def stop_signals() -> Iterator[None]:
    """Install the SIGINT/SIGTERM handlers for one run (main thread only). Nested uses
    (a matrix around its cases) share the outermost one's handlers and stop flag; each
    starts outside the stepping loop (a signal stops it at once) and gives the outer one
    back its own state when it ends."""
    outer = _STATE.depth > 0
    deferring = _STATE.deferring
    previous: dict[int, Any] = {}
    if not outer:
        reset()
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                try:
                    previous[s] = signal.signal(s, _handler)
                except (ValueError, OSError):  # not allowed here (e.g. an embedded interpreter)
                    pass
    _STATE.depth += 1
    _STATE.deferring = False
    try:
        yield
    finally:
        _STATE.depth -= 1
        _STATE.deferring = deferring if outer else False
        for s, h in previous.items():
            signal.signal(s, h)
