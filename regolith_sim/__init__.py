"""regolith_sim: lander touchdown on Mohr-Coulomb regolith (MPM in NVIDIA Warp).

The Python interface of one run (:mod:`regolith_sim.api`)::

    import regolith_sim as rs
    res = rs.run_case("cases/paper/case_07.toml", out="runs/case_07", resolution="coarse")
    res.summary, res.timeseries, res.paths

``run_case``, ``load_run``, ``RunResult`` and ``read_timeseries`` are imported on first
use, so that ``import regolith_sim`` (and ``regolith --help``) does not load Warp.
"""

from __future__ import annotations

from typing import Any

from regolith_sim._version import __version__

__all__ = ["__version__", "run_case", "load_run", "RunResult", "read_timeseries"]

_API = ("run_case", "load_run", "RunResult", "read_timeseries")


def __getattr__(name: str) -> Any:
    if name in _API:
        from regolith_sim import api  # here: Warp and the solver load on first use, not on import

        return getattr(api, name)
    raise AttributeError(f"module 'regolith_sim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + list(_API))
