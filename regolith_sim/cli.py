"""Command-line interface: argument parsing only; the work is done in ``check``,
``touchdown``, ``study`` and ``verification``.

    regolith check FILE.toml                 validate a soil/terrain/lander/case file
    regolith run CASE.toml --out DIR         run one touchdown case
    regolith matrix CASE_DIR --out DIR       run a folder of cases or a matrix file (resumable)
    regolith sweep-report OUT_DIR            sensitivity/response-surface report of a matrix run
    regolith stability CASE.toml --out DIR   critical slope and stability map
    regolith validate column-collapse --out DIR   granular column collapse check
    regolith render RUN_DIR [--time T | --times T1,T2] [--field F] [--camera C] [--movie M]
                                             off-screen pictures and movies of an MPM run
    regolith converge CASE.toml --levels L1,L2,L3 [--out DIR]
                                             refinement ladder: order, Richardson value, GCI
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import traceback
from typing import Sequence

from regolith_sim._version import __version__
from regolith_sim.config.errors import ConfigError
from regolith_sim.touchdown.errors import SimulationError
from regolith_sim.touchdown.interrupts import RunInterrupted

#: s of wall time between checkpoints by default (regolith_sim.touchdown.checkpoint.DEFAULT_WALL_INTERVAL;
#: not imported here so that ``--help`` stays fast; a test keeps the two equal)
_DEFAULT_CHECKPOINT_WALL_INTERVAL = 120.0

#: exit statuses: bad input, a simulation that stopped, pictures that cannot be drawn,
#: a matrix with failed or invalid cases, a validation check that failed
EXIT_INPUT, EXIT_SIMULATION, EXIT_RENDER, EXIT_FAILURES, EXIT_CHECK_FAILED, EXIT_INTERNAL = 2, 3, 4, 1, 1, 1


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``regolith run: error: ...``, exit 2)
    instead of the usage text and the error."""

    def error(self, message: str):  # noqa: D102 - argparse API
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _number(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def _ranged(lo: float | None, hi: float | None, what: str, lo_open: bool = False, integer: bool = False):
    """An argparse type: a finite number (an integer with ``integer``) in [lo, hi]
    ((lo, hi] with ``lo_open``); the error names the allowed range and ``what`` it is."""
    low = "" if lo is None else (f"{lo:g} < " if lo_open else f"{lo:g} <= ")
    high = "" if hi is None else f" <= {hi:g}"
    allowed = f"{low}value{high}".replace("value", "x") + (f" {what}" if what else "")

    def parse(text: str):
        if integer:
            try:
                v = int(text)
            except ValueError:
                raise argparse.ArgumentTypeError(f"{text!r} is not an integer (allowed: {allowed})") from None
        else:
            try:
                v = _number(text)
            except argparse.ArgumentTypeError as exc:
                raise argparse.ArgumentTypeError(f"{exc} (allowed: {allowed})") from None
        if (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"{text} is out of range (allowed: {allowed})")
        return v

    return parse


def _device(text: str) -> str:
    """cpu, cuda, cuda:<i> or (matrix) a comma-separated list of them."""
    items = [d.strip() for d in text.split(",")]
    if not text.strip() or any(not (d in ("cpu", "cuda") or (d.startswith("cuda:") and d[5:].isdigit()))
                               for d in items):
        raise argparse.ArgumentTypeError(f"unknown device {text!r} (allowed: cpu, cuda, cuda:<i>)")
    return text.strip()


def _single_device(text: str) -> str:
    d = _device(text)
    if "," in d:
        raise argparse.ArgumentTypeError(f"one device only, got {text!r} (allowed: cpu, cuda, cuda:<i>)")
    return d


def _name(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("empty (allowed: a name)")
    return text


def _path(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("empty (allowed: a path)")
    if "\x00" in text:
        raise argparse.ArgumentTypeError("contains a NUL character (allowed: a path)")
    return text


def _floats(text: str) -> list[float]:
    allowed = "(allowed: comma-separated finite numbers, e.g. 0,5,10)"
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a list of numbers {allowed}") from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"{text!r} is not a list of finite numbers {allowed}")
    return vals


_SECONDS = _ranged(0.0, 600.0, "s of simulated time", lo_open=True)
_FRAME_RATE = _ranged(0.0, 1e5, "frames per simulated second; 0: none")
_CK_INTERVAL = _ranged(0.0, 600.0, "s of simulated time; 0: none")
_CK_WALL = _ranged(0.0, 86400.0, "s of wall time", lo_open=True)


def _common() -> argparse.ArgumentParser:
    """-v / -q of every command."""
    c = argparse.ArgumentParser(add_help=False)
    g = c.add_mutually_exclusive_group()
    g.add_argument("-v", "--verbose", action="count", default=0,
                   help="more output: debug lines, Warp's messages, tracebacks of unexpected errors")
    g.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    return c


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="regolith", description="Lander touchdown on granular terrain (MPM).")
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    common = [_common()]

    c = sub.add_parser("check", parents=common,
                       help="validate a soil, terrain, lander or case file and print the resolved values")
    c.add_argument("file", type=_path, help="TOML file")
    c.add_argument("--resolution", type=_name, default=None,
                   help="MPM case: report the particle count and memory at this resolution (default: the case's)")
    c.add_argument("--device", type=_single_device, default=None,
                   help="case: the device it would run on (its memory is compared; default: the case's, else cpu)")
    c.add_argument("--out", type=_path, default=None,
                   help="case: also check this output folder as regolith run would (writable, room, no other run)")

    r = sub.add_parser("run", parents=common, help="run one case")
    r.add_argument("case", type=_path, help="case TOML file")
    r.add_argument("--out", type=_path, required=True, help="output folder")
    r.add_argument("--device", type=_single_device, default=None, help="cpu, cuda or cuda:<i> (default: the "
                                                                        "case's, else cpu)")
    r.add_argument("--resolution", type=_name, default=None, help="coarse | paper | fine | finer (MPM cases)")
    again = r.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="continue the interrupted run in --out from its last checkpoint (same case and settings)")
    again.add_argument("--overwrite", action="store_true",
                       help="remove the run files already in --out (another run's) before running")
    r.add_argument("--checkpoint-interval", type=_CK_INTERVAL, default=None, metavar="SECONDS",
                   help="MPM: checkpoint every SECONDS of simulated time (default: the case's, else by "
                        "wall time, see --checkpoint-wall-interval; 0: none)")
    r.add_argument("--checkpoint-wall-interval", type=_CK_WALL, default=None, metavar="SECONDS",
                   help="MPM, without a simulated interval: checkpoint every SECONDS of wall time (default: "
                        f"the case's, else {_DEFAULT_CHECKPOINT_WALL_INTERVAL:g}; at least 20 times the last "
                        "checkpoint's write time)")
    r.add_argument("--keep-checkpoint", action="store_true", help="keep the last checkpoint after a finished run")
    r.add_argument("--frame-rate", type=_FRAME_RATE, default=None,
                   help="VTK frames per simulated second (default: the case's; 0: none)")
    r.add_argument("--duration", type=_SECONDS, default=None, metavar="SECONDS",
                   help="simulated time instead of the case's (e.g. only the first impact)")
    r.add_argument("--no-settle", action="store_true",
                   help="MPM: skip the settling stage (start from the analytic initial stress)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")

    m = sub.add_parser("matrix", parents=common,
                       help="run every case of a folder, each into its own folder (resumable)")
    m.add_argument("cases", type=_path, help="folder of case TOML files, or a matrix file (expanded into OUT/cases/)")
    m.add_argument("--out", type=_path, required=True, help="output folder")
    m.add_argument("--resolution", type=_name, default=None, help="coarse | paper | fine | finer")
    m.add_argument("--workers", type=_ranged(1, 1024, "worker processes", integer=True), default=1,
                   help="parallel cases (default 1)")
    m.add_argument("--device", type=_device, default=None,
                   help="cpu, cuda (every GPU), cuda:<i> or a comma-separated list")
    m.add_argument("--backend", default="local", choices=["local", "ray"], help="local process pool or Ray")
    m.add_argument("--address", type=_name, default=None,
                   help="Ray cluster address (with --backend ray; default: a local instance)")
    m.add_argument("--retries", type=_ranged(0, 100, "further attempts", integer=True), default=1,
                   help="further attempts for a case whose worker died or failed non-deterministically (default 1)")
    m.add_argument("--report", action="store_true", help="write the sweep report (sweep_report.md) and the "
                                                        "contact sheet (contact_sheet.png, viz extra) at the end")
    m.add_argument("--frame-rate", type=_FRAME_RATE, default=None,
                   help="VTK frames per simulated second (default: the cases'; 0: none)")
    m.add_argument("--no-progress", action="store_true", help="no progress bars")

    w = sub.add_parser("sweep-report", parents=common,
                       help="sensitivity indices, response surfaces, tip-over probability of a matrix run")
    w.add_argument("out_dir", type=_path, help="output folder of regolith matrix (with summary.csv)")
    w.add_argument("--no-salib", action="store_true", help="do not use SALib even if it is installed")

    s = sub.add_parser("stability", parents=common,
                       help="critical slope by bisection and a stable/tipped map (rigid ground)")
    s.add_argument("case", type=_path, help="case TOML file (rigid-ground terrain)")
    s.add_argument("--out", type=_path, required=True, help="output folder")
    s.add_argument("--slope-max", type=_ranged(0.0, 60.0, "deg", lo_open=True), default=40.0,
                   help="upper end of the slope bracket, deg (default 40)")
    s.add_argument("--tol", type=_ranged(0.0, 60.0, "deg", lo_open=True), default=0.5,
                   help="bisection bracket width, deg (default 0.5)")
    s.add_argument("--map-slopes", type=_floats, default=None, help="slopes of the map, deg, comma-separated")
    s.add_argument("--map-vh", type=_floats, default=None, help="horizontal speeds of the map, m/s, comma-separated")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")

    v = sub.add_parser("validate", parents=common, help="run a validation problem")
    v.add_argument("problem", choices=["column-collapse"], help="validation problem")
    v.add_argument("--out", type=_path, required=True, help="output folder")
    v.add_argument("--device", type=_single_device, default="cpu", help="cpu, cuda or cuda:<i>")
    v.add_argument("--aspect", type=_ranged(0.2, 1.8, "(column height / length, the linear regime of the Lube et al. "
                                                  "scaling)"), default=None,
                   help="column aspect ratio H/L, 0.2..1.8 (default 0.8)")

    g = sub.add_parser("render", parents=common,
                       help="pictures (and a movie) of an MPM run from its VTK frames, off-screen (needs the viz extra)")
    g.add_argument("run_dir", type=_path, help="output folder of regolith run (with vtk/soil.pvd)")
    g.add_argument("--time", default=None, metavar="T", help="simulated time, s: the frame nearest to it "
                                                            "(default: the last frame)")
    g.add_argument("--times", default=None, metavar="T1,T2,...", help="several times, s, comma-separated")
    g.add_argument("--field", default="displacement",
                   help="soil colour: displacement | plastic_strain | pressure | velocity (default displacement)")
    g.add_argument("--camera", default="iso", help="iso | top | side | padN (close-up of pad N) (default iso)")
    g.add_argument("--movie", default=None, metavar="FILE.mp4", help="also a movie over all frames (.mp4 or .gif)")
    g.add_argument("--fps", default="10", help="movie frames per second (default 10)")
    g.add_argument("--out", type=_path, default=None, help="folder of the pictures (default RUN_DIR/render)")

    k = sub.add_parser("converge", parents=common,
                       help="run an MPM case's refinement ladder and report the observed order, the "
                            "Richardson value and the GCI of each quantity, with gap and CFL checks")
    k.add_argument("case", type=_path, help="case TOML file (MPM terrain)")
    k.add_argument("--levels", required=True, type=_names, metavar="L1,L2,...",
                   help="resolution names of the case's terrain, comma-separated (ratio 2), e.g. paper,fine,finer")
    k.add_argument("--out", type=_path, default=None, help="output folder (default converge_<case file name>); "
                                                          "one sub-folder per run, finished runs are reused")
    k.add_argument("--device", type=_single_device, default=None,
                   help="cpu, cuda or cuda:<i> (default: the case's, else cpu)")
    k.add_argument("--duration", type=_SECONDS, default=None, metavar="SECONDS",
                   help="simulated time instead of the case's")
    k.add_argument("--terrain", type=_name, default=None, metavar="NAME_OR_FILE",
                   help="terrain instead of the case's (a built-in name or a file), e.g. one with finer levels")
    k.add_argument("--quantities", type=_names, default=None, metavar="Q1,Q2,...",
                   help="short names (axial, axial_cfc180, axial_leg1, axial_cfc180_leg1, axial_leg3, "
                        "axial_cfc180_leg3, bending, bending_cfc180, penetration, rebound; default all) or summary "
                        "paths with a reduction, e.g. legs[*].max_pad_force_N:max")
    k.add_argument("--checks", type=_names, default=["gap", "cfl"], metavar="gap,cfl",
                   help="checks at the finest level: gap (2h + 1 cm release), cfl (CFL 0.15); 'none' for none "
                        "(default gap,cfl)")
    k.add_argument("--frame-rate", type=_FRAME_RATE, default=0.0,
                   help="VTK frames per simulated second (default 0)")
    k.add_argument("--no-settle", action="store_true", help="skip the settling stage of the soil blocks")
    k.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def _names(text: str) -> list[str]:
    names = [v.strip() for v in text.split(",") if v.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"{text!r} names nothing (allowed: comma-separated names, e.g. a,b,c)")
    return names


def _print_outputs(paths: dict) -> None:
    """The files of this run (results, plots, ParaView series), as the run reports them."""
    files = [paths[k].name for k in ("summary", "timeseries", "config") if paths.get(k) is not None]
    print(f"results in {paths['out_dir']}/: {', '.join(files)}")
    if paths.get("plots"):
        print(f"plots: {', '.join(p.name for p in paths['plots'])}")
    pvd = [str(paths[k]) for k in ("soil_pvd", "lander_pvd") if paths.get(k) is not None]
    if pvd:
        print(f"ParaView: {' '.join(pvd)}")


class _Stopped(BaseException):
    """SIGINT/SIGTERM outside a run (while the command starts or ends)."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(signal.Signals(self.signum).name)


#: set once the command has done its work: a signal from then on is let pass (the process is ending)
_DONE = [False]
#: the stop signal that arrived outside a run (None: none); kept because a library may swallow
#: the exception the handler raises (trimesh wraps its optional imports in ``except BaseException``)
_PENDING: list[int | None] = [None]


def _stop_now(signum: int, frame) -> None:
    if not _DONE[0]:
        _PENDING[0] = int(signum)
        raise _Stopped(signum)


def _stopped_while_importing() -> None:
    """Stop the command if a signal arrived while its modules were imported, even where an
    imported library caught the exception that the handler raised."""
    if _PENDING[0] is not None:
        raise _Stopped(_PENDING[0])


def _ignore_stop_signals() -> None:
    """SIGINT/SIGTERM are ignored from here to the process's end (the interpreter's exit,
    which on a loaded machine can take seconds: Python would restore the default action,
    and a signal would kill a command that has finished and written everything)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, signal.SIG_IGN)
        except (ValueError, OSError):
            pass


def _verbosity(args: argparse.Namespace) -> int:
    return -1 if getattr(args, "quiet", False) else int(getattr(args, "verbose", 0) or 0)


def _wants_cuda(args: argparse.Namespace) -> bool:
    return "cuda" in str(getattr(args, "device", None) or "")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a bad option (one line printed) or --help: the status, for in-process callers too
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_INPUT
    if args.version:
        print(__version__)
        return 0
    if not args.command:
        parser.print_help()
        return EXIT_INPUT
    verbosity = _verbosity(args)
    if os.environ.get("REGOLITH_VERBOSE", ""):
        verbosity = max(verbosity, 1)
    # until a run installs its own handlers (stop at the end of the step), SIGINT and
    # SIGTERM stop the command at once with one line and the shell's exit status
    previous = {}
    _DONE[0] = False
    _PENDING[0] = None
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[sig] = signal.signal(sig, _stop_now)
        except (ValueError, OSError):  # not the main thread
            pass
    try:
        return _main(args, verbosity)
    finally:
        if argv is None:  # the program exits now: a late signal would only turn a finished command's 0 into -15
            _ignore_stop_signals()
        else:  # called in-process (tests, scripts): the caller's handlers come back
            for sig, handler in previous.items():
                signal.signal(sig, handler)


def _main(args: argparse.Namespace, verbosity: int) -> int:

    # The commands' modules (Warp, matplotlib, pydantic, ...) are imported here, once a
    # command runs, and not at the top: with them at the top `regolith --help` took about
    # 3 s instead of 0.25 s (docs/design.md, "Imports").
    try:
        from regolith_sim.console import configure_logging, init_warp

        configure_logging(verbosity)
        init_warp(verbosity, cuda_wanted=_wants_cuda(args))
        _stopped_while_importing()
        code = _command(args) or 0
        _DONE[0] = True
        return code
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except SimulationError as exc:
        print(f"simulation stopped: {exc}", file=sys.stderr)
        return EXIT_SIMULATION
    except RunInterrupted as exc:
        print(f"{exc}", file=sys.stderr)
        return exc.exit_code
    except _Stopped as exc:
        print(f"interrupted by {exc}: regolith {args.command} stopped outside a run (nothing of a run was "
              f"being written)", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print("interrupted by SIGINT", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into a program that stopped reading (e.g. head)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:  # noqa: BLE001 - a defect: one line, the traceback with -v
        if verbosity > 0:
            traceback.print_exc()
        line = f"{type(exc).__name__}: {exc}".splitlines()[0] if str(exc) else type(exc).__name__
        print(f"error: internal error in regolith {args.command}: {line} (run with -v for the traceback; please "
              f"report it)", file=sys.stderr)
        return EXIT_INTERNAL


def _command(args: argparse.Namespace) -> int:
    """Run the parsed command; returns its exit status."""
    if args.command == "check":
        from regolith_sim.check import check_text
        _stopped_while_importing()

        print(check_text(args.file, resolution=args.resolution, device=args.device, out=args.out))
    elif args.command == "run":
        from regolith_sim.api import run_case
        _stopped_while_importing()

        res = run_case(args.case, args.out, device=args.device, resolution=args.resolution,
                       resume=args.resume, overwrite=args.overwrite, progress=not args.no_progress,
                       frame_rate=args.frame_rate, checkpoint_interval=args.checkpoint_interval,
                       keep_checkpoint=args.keep_checkpoint, duration=args.duration, settle=not args.no_settle,
                       checkpoint_wall_interval=args.checkpoint_wall_interval)
        _print_outputs(res.paths)
        print(res.headline)
    elif args.command == "matrix":
        from regolith_sim.study.matrix import matrix_exit_status, run_matrix
        _stopped_while_importing()

        summary = run_matrix(args.cases, args.out, resolution=args.resolution, workers=args.workers,
                             device=args.device, backend=args.backend, address=args.address,
                             progress=not args.no_progress, frame_rate=args.frame_rate, retries=args.retries,
                             report=args.report)
        if args.report:
            print(f"report: {args.out}/sweep_report.md")
        return EXIT_FAILURES if matrix_exit_status(summary) else 0
    elif args.command == "sweep-report":
        from regolith_sim.study.sweep import write_report
        _stopped_while_importing()

        print(f"report: {write_report(args.out_dir, use_salib=False if args.no_salib else None)}")
    elif args.command == "stability":
        from regolith_sim.study.stability import run_stability
        _stopped_while_importing()

        res = run_stability(args.case, args.out, slope_max=args.slope_max, tol=args.tol,
                            map_slopes=args.map_slopes, map_vh=args.map_vh, progress=not args.no_progress)
        crit = res.get("critical_slope_deg")
        crit_txt = f"{crit:.4g} deg" if isinstance(crit, (int, float)) else str(crit)
        print(f"critical slope: {crit_txt}; results in {args.out}/")
    elif args.command == "validate":
        from regolith_sim.touchdown.preflight import check_device
        from regolith_sim.verification.mpm_core import column_collapse_verdict, run_column_collapse
        _stopped_while_importing()

        summary = run_column_collapse(args.out, device=check_device(args.device), aspect=args.aspect)
        ok, line = column_collapse_verdict(summary)
        print(line)
        return 0 if ok else EXIT_CHECK_FAILED
    elif args.command == "converge":
        from regolith_sim.study.converge import converge_command
        _stopped_while_importing()

        return converge_command(args.case, args.levels, args.out, device=args.device, duration=args.duration,
                                terrain=args.terrain, quantities=args.quantities, checks=args.checks,
                                frame_rate=args.frame_rate, settle=not args.no_settle, progress=not args.no_progress)
    elif args.command == "render":
        from regolith_sim.io.render import RenderUnavailable, render_command
        _stopped_while_importing()

        try:
            for path in render_command(args.run_dir, time=args.time, times=args.times, field=args.field,
                                       camera=args.camera, movie=args.movie, fps=args.fps, out_dir=args.out):
                print(path)
        except RenderUnavailable as exc:
            print(f"error: cannot render: {exc}", file=sys.stderr)
            return EXIT_RENDER
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
