"""The command line: every bad value of every option of every command is one line naming
the option and the allowed values (no traceback), -v/-q on every command, no Warp
CUDA-driver line on CPU commands, a one-line result of `run`, a verdict of `validate`,
a warning for inputs outside the validated range, labelled interval means and peaks on
the plots."""

from __future__ import annotations

import argparse
import contextlib
import io
import importlib.util
import json
import signal
import subprocess
import sys
import time
import types

import pytest

from regolith_sim import console
from regolith_sim.cli import build_parser, main
from regolith_sim.console import CUDA_DRIVER_WARNING
from regolith_sim.io import plots
from regolith_sim.verification.mpm_core import column_collapse_verdict

from conftest import ROOT  # noqa: E402

_PATH = ROOT / "tools" / "reliability_trials.py"
_spec = importlib.util.spec_from_file_location("reliability_trials", _PATH)
trials = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(trials)

RIGID = ROOT / "cases" / "examples" / "cel_rigid_flat.toml"


def _run(args: list[str], cwd=ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "regolith_sim.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _parses(argv: list[str]) -> bool:
    try:
        build_parser().parse_args(argv)
    except SystemExit:
        return False
    return True


def test_run_prints_its_result_in_one_line(tmp_path, capsys):
    case = tmp_path / "c.toml"
    case.write_text(trials.rigid_case_text(name="c", duration=0.05))
    assert main(["run", str(case), "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("c (rigid): complete; max axial compression ") and last.endswith("deg)")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_that_a_library_swallows_while_the_command_starts_still_stops_it(tmp_path, monkeypatch,
                                                                                      capsys, sig):
    """trimesh wraps its optional imports in ``except BaseException``: a signal that comes
    while it is imported has its exception caught there. The command stops all the same,
    before the run takes its folder (before: the run went on to the end and exited 0)."""
    real = console.init_warp

    def init_then_swallow(*args, **kwargs):
        real(*args, **kwargs)
        try:  # what trimesh does around `from scipy.spatial import cKDTree`
            signal.raise_signal(sig)
            time.sleep(0.01)
        except BaseException:  # noqa: BLE001
            pass

    monkeypatch.setattr(console, "init_warp", init_then_swallow)
    case = tmp_path / "c.toml"
    case.write_text(trials.rigid_case_text(name="c", duration=0.05))
    out = tmp_path / "o"
    code = main(["run", str(case), "--out", str(out), "--no-progress", "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 128 + sig
    assert len(err) == 1 and "stopped outside a run" in err[0]
    assert not out.exists()


@pytest.fixture(scope="module")
def fx(tmp_path_factory):
    """The trial fixtures without their runs (the folders the trials name)."""
    d = tmp_path_factory.mktemp("cli")
    fxd = d / "fixtures"
    fxd.mkdir()
    (fxd / "rigid.toml").write_text(trials.rigid_case_text(duration=0.05))
    (fxd / "afile.txt").write_text("x")
    (fxd / "empty").mkdir()
    return {"rigid": fxd / "rigid.toml", "mpm": fxd / "mpm.toml", "soil": fxd / "soil.toml", "file": fxd / "afile.txt",
            "empty": fxd / "empty", "fx": fxd, "done": fxd / "done", "frames": fxd / "frames", "nofile": fxd / "x.toml"}


def test_the_trials_cover_every_option_of_every_command():
    covered: dict[str, set[str]] = {}
    for _, argv in trials.CLI_TRIALS:
        covered.setdefault(argv[0], set()).update(a for a in argv if a.startswith("-"))
    for name, parser in _subcommands().items():
        for action in parser._actions:
            if action.option_strings and action.nargs != 0 and action.dest != "help":
                assert set(action.option_strings) & covered.get(name, set()), f"regolith {name} {action.option_strings}"
        assert name in covered, name


def test_bad_values_fail_in_one_line_without_traceback(fx, tmp_path):
    """One value per command that is refused while the arguments are parsed (fast: no
    Warp); every trial is run by the slow test below and by tools/reliability_trials.py."""
    n, seen = 0, set()
    for label, argv in trials.CLI_TRIALS:
        args = trials.cli_argv(argv, fx, tmp_path / f"new{n}")
        if _parses(args) or args[0] in seen:
            continue
        seen.add(args[0])
        r = _run(args)
        n += 1
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, (label, r.stderr)
        assert "allowed" in lines[0] or "choose from" in lines[0] or "not allowed with" in lines[0], (label, lines[0])
        assert lines[0].startswith(f"regolith {args[0]}: error: argument "), (label, lines[0])
    assert seen == {"run", "check", "matrix", "stability", "validate", "converge"}  # render's and sweep-report's come later


@pytest.mark.slow
def test_every_trial_of_bad_cli_values(tmp_path):
    """Every bad option value of tools/reliability_trials.py, in this process (the tool runs each
    in a new interpreter: 3 s of start-up a trial); ``cli.main`` returns the exit status."""
    fxd = trials.make_fixtures(tmp_path)

    def in_process(argv):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(argv)
        return types.SimpleNamespace(returncode=rc, stdout=out.getvalue(), stderr=err.getvalue())

    res = trials.run_cli_trials(tmp_path, fxd, call=in_process)
    bad = [r for r in res if not r["ok"]]
    assert not bad, bad
    assert len(res) == len(trials.CLI_TRIALS) >= 60


def test_every_command_has_verbose_and_quiet():
    for name, parser in _subcommands().items():
        opts = {o for a in parser._actions for o in a.option_strings}
        assert {"-v", "--verbose", "-q", "--quiet"} <= opts, name


@pytest.mark.slow
def test_cpu_commands_print_no_cuda_driver_warning_and_run_ends_with_its_result(tmp_path):
    r = _run(["check", str(RIGID)])
    assert r.returncode == 0 and CUDA_DRIVER_WARNING not in r.stderr and r.stderr == ""
    case = tmp_path / "c.toml"
    case.write_text(trials.rigid_case_text(name="c", duration=0.05))
    r = _run(["run", str(case), "--out", str(tmp_path / "o"), "--no-progress"])
    assert r.returncode == 0 and CUDA_DRIVER_WARNING not in r.stderr, r.stderr
    last = r.stdout.strip().splitlines()[-1]
    assert last.startswith("c (rigid): complete; max axial compression ") and "stable" in last
    # -q: no informative lines on stderr; -v: Warp's own start-up lines are back
    r = _run(["run", str(case), "--out", str(tmp_path / "o"), "--no-progress", "--resume", "-q"])
    assert r.returncode == 0 and r.stderr == ""
    r = _run(["check", str(RIGID), "-v"])
    assert r.returncode == 0 and "Warp" in r.stdout + r.stderr


def test_a_case_outside_the_validated_range_warns(tmp_path, capsys):
    case = tmp_path / "fast.toml"
    case.write_text(trials.rigid_case_text(name="fast", duration=0.05).replace("vertical_speed = 2.0",
                                                                                "vertical_speed = 50.0"))
    assert main(["check", str(case)]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "vertical_speed = 50 m/s is outside the range the models were validated for" in err


def test_validate_prints_a_verdict():
    base = {"aspect": 0.8, "runout_ratio": 0.95, "prediction": 0.96, "relative_error": -0.0104,
            "within_20_percent": True, "stopped": True}
    ok, line = column_collapse_verdict(base)
    assert ok and line.endswith("PASS (within 20 %)") and "-1.0%" in line
    ok, line = column_collapse_verdict(dict(base, relative_error=0.31, within_20_percent=False))
    assert not ok and "FAIL" in line


def test_axial_force_plot_labels_interval_means_and_the_sub_step_peak(tmp_path, monkeypatch):
    run = tmp_path / "run"
    run.mkdir()
    (run / "timeseries.csv").write_text("time_s,leg1_axial_compression_N,leg3_axial_compression_N\n"
                                        "0,0,0\n0.001,12000,9000\n0.002,5000,4000\n")
    (run / "summary.json").write_text(json.dumps({"case": "p", "legs": [
        {"leg": 1, "max_axial_compression_N": 21800.0}, {"leg": 3, "max_axial_compression_N": 15000.0}]}))
    seen = {}

    def keep(fig, path):
        seen["fig"] = fig
        return path

    monkeypatch.setattr(plots, "_save", keep)
    plots.plot_axial_forces([run / "timeseries.csv"], tmp_path / "a.png")
    fig = seen["fig"]
    labels = [t for ax in fig.axes for t in ax.get_legend_handles_labels()[1]]
    assert any("interval mean" in t for t in labels)
    assert any("sub-step peak 21.8 (summary.json)" in t for t in labels)
    assert "interval means" in fig._suptitle.get_text() and "sub-step" in fig._suptitle.get_text()
