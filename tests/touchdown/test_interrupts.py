"""SIGINT and SIGTERM stop a run at the end of its current step: the rows computed so far,
a partial summary ("status": "interrupted", the time reached) and — for an MPM run — a
final checkpoint are written, no temporary file is left, the exit status is 130/143 with
one line saying how to resume, and ``--resume`` ends with the result of an uninterrupted
run (MPM: bit for bit on the CPU; rigid ground: run again from t = 0, which it says)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from regolith_sim.config.case import load_case
from regolith_sim.config.errors import ConfigError
from regolith_sim.config.resolved import resolved_case_files
from regolith_sim.io.timeseries import read_timeseries_csv
from regolith_sim.touchdown import interrupts, run_folder
from regolith_sim.touchdown import rigid as rigid_mod
from regolith_sim.touchdown.run import run_case_file

from conftest import ROOT, coarse_case  # noqa: E402

RIGID = ROOT / "cases" / "examples" / "cel_rigid_flat.toml"


def rigid_case(d: Path, duration: float = 3.0, name: str = "rk") -> Path:
    """The flat rigid-ground case, long enough (about 1 s of stepping on 2 cores) to be stopped mid-run."""
    text = RIGID.read_text().replace('name = "cel_rigid_flat"', f'name = "{name}"')
    text = text.replace("duration = 2.0", f"duration = {duration}").replace("timeseries_rate = 1000.0",
                                                                            "timeseries_rate = 200.0")
    p = d / f"{name}.toml"
    p.write_text(text)
    return p


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "regolith_sim.cli", *args]


def _record(out: Path) -> dict:
    try:
        return json.loads((out / "run.json").read_text())
    except (OSError, ValueError):
        return {}


def stop_when(proc: subprocess.Popen, out: Path, sig: int, ready, delay: float = 0.0, timeout: float = 300.0) -> None:
    """Send ``sig`` ``delay`` s after ``ready(out)`` holds (polled every 20 ms)."""
    t0 = time.monotonic()
    while not ready(out) and proc.poll() is None and time.monotonic() - t0 < timeout:
        time.sleep(0.02)
    time.sleep(delay)
    assert proc.poll() is None, "the run ended before it could be stopped"
    proc.send_signal(sig)


def _temporary(out: Path) -> list[Path]:
    return [p for p in out.rglob(".*") if p.name.endswith(".tmp")]


def _check_interrupted(out: Path, rc: int, err: str, sig: int, mpm: bool) -> float:
    assert rc == 128 + sig, err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("warning:")]
    assert len(lines) == 1 and "interrupted by " + signal.Signals(sig).name in lines[0], err
    assert "--resume" in lines[0] and str(out) in lines[0]
    summary = json.loads((out / "summary.json").read_text())
    rec = _record(out)
    assert summary["status"] == "interrupted" and rec["status"] == "interrupted"
    t = summary["simulated_s"]
    assert 0.0 < t < summary.get("duration", 1e9) and rec["time_reached_s"] == pytest.approx(t)
    ts = read_timeseries_csv(out / "timeseries.csv")
    assert ts["time_s"][-1] == pytest.approx(t, abs=1e-9) and ts["time_s"].size >= 2
    assert not _temporary(out)
    assert (out / "checkpoint.npz").is_file() == mpm
    return t


def test_sigint_in_process_stops_a_rigid_run_at_the_end_of_an_interval(tmp_path, monkeypatch):
    case = rigid_case(tmp_path, duration=1.0)
    out = tmp_path / "out"
    before = signal.getsignal(signal.SIGINT)  # Python's default, or SIG_IGN under nohup / a background job
    advance, calls = rigid_mod.LanderIntegrator.advance, [0]

    def advance_then_signal(self, *args, **kwargs):  # SIGINT inside the 60th output interval (t = 0.3 s)
        calls[0] += 1
        if calls[0] == 60:
            signal.raise_signal(signal.SIGINT)
        return advance(self, *args, **kwargs)

    monkeypatch.setattr(rigid_mod.LanderIntegrator, "advance", advance_then_signal)
    with pytest.raises(interrupts.RunInterrupted) as info:
        run_case_file(case, out, progress=False)
    exc = info.value
    assert exc.exit_code == 130 and exc.time_s is not None and "--resume" in exc.resume
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["simulated_s"] == pytest.approx(exc.time_s)
    rows = read_timeseries_csv(out / "timeseries.csv")["time_s"]
    # every row up to the time reached, at the case's 200 rows/s
    assert exc.time_s == pytest.approx(0.3, abs=1e-9)  # the end of the interval the signal came in
    assert rows.size == round(exc.time_s * 200) + 1 and np.allclose(np.diff(rows), 1 / 200)
    assert signal.getsignal(signal.SIGINT) is before   # the caller's handler is given back


def test_resume_without_a_checkpoint_says_so_and_stops(tmp_path):
    case = coarse_case(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    # the record of an MPM run stopped before its first checkpoint (e.g. killed)
    c = load_case(case)
    digest = run_folder.files_hash(resolved_case_files(c, notes="run on cpu"), duration=c.duration,
                                   resolution="coarse", frame_rate=20.0, settle=True)
    run_folder.write_record(out, {"case": "ck", "mode": "mpm", "config_hash": digest, "status": "interrupted",
                                  "time_reached_s": 0.05, "settings": {"duration": 0.15}})
    (out / "timeseries.csv").write_text("time_s\n0\n")
    with pytest.raises(ConfigError) as info:
        run_case_file(case, out, progress=False, resume=True)
    msg = str(info.value)
    assert info.value.field == "resume" and "no checkpoint" in msg and "--overwrite" in msg and "\n" not in msg
    assert not (out / "summary.json").exists()            # nothing ran
    with pytest.raises(ConfigError, match="nothing to resume"):
        run_case_file(case, tmp_path / "empty", progress=False, resume=True)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signals_on_a_rigid_run(tmp_path, sig):
    case = rigid_case(tmp_path)
    ref, out = tmp_path / "ref", tmp_path / "out"
    subprocess.run(_cli("run", str(case), "--out", str(ref), "--no-progress", "-q"), check=True,
                   stdout=subprocess.DEVNULL)
    proc = subprocess.Popen(_cli("run", str(case), "--out", str(out), "--no-progress"), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    # stopped at 40 % of the reference run's own time (about 2 s of stepping on 2 cores; the rows are in
    # memory until the end)
    wall = json.loads((ref / "summary.json").read_text())["wall_time_s"]
    stop_when(proc, out, sig, lambda o: _record(o).get("status") == "running", delay=0.4 * wall)
    err = proc.communicate(timeout=120)[1]
    _check_interrupted(out, proc.returncode, err, sig, mpm=False)
    r = subprocess.run(_cli("run", str(case), "--out", str(out), "--no-progress", "--resume"), capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    assert "no checkpoint" in r.stderr and "again from t = 0" in r.stderr      # it says it restarts
    assert (out / "timeseries.csv").read_bytes() == (ref / "timeseries.csv").read_bytes()
    assert _record(out)["status"] == "complete"


@pytest.mark.slow
def test_sigint_then_sigterm_on_a_coarse_mpm_run(tmp_path):
    case = coarse_case(tmp_path, duration=0.3, frame_rate=40.0)
    ref, out = tmp_path / "ref", tmp_path / "out"
    run_case_file(case, ref, progress=False)
    times = []
    for k, sig in enumerate((signal.SIGINT, signal.SIGTERM)):
        args = ["run", str(case), "--out", str(out), "--no-progress"] + (["--resume"] if k else [])
        proc = subprocess.Popen(_cli(*args), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        frame = 2 + 6 * k  # stop it later on the second attempt
        stop_when(proc, out, sig, lambda o: _record(o).get("status") == "running"
                  and (o / "vtk" / f"soil_{frame:04d}.vtu").exists())
        err = proc.communicate(timeout=300)[1]
        times.append(_check_interrupted(out, proc.returncode, err, sig, mpm=True))
        # the frames after the checkpoint are the ones a resumed run rewrites; none is half written
        assert all(p.stat().st_size > 1000 for p in (out / "vtk").glob("*.vt?"))
    assert times[1] > times[0]
    r = subprocess.run(_cli("run", str(case), "--out", str(out), "--no-progress", "--resume"), capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    assert (out / "timeseries.csv").read_bytes() == (ref / "timeseries.csv").read_bytes()
    for f in sorted((ref / "vtk").iterdir()):
        assert (out / "vtk" / f.name).read_bytes() == f.read_bytes(), f.name
    s, s_ref = (json.loads((d / "summary.json").read_text()) for d in (out, ref))
    for d in (s, s_ref):
        d.pop("wall_time_s"), d.pop("wall_time_parts_s")
    assert s == s_ref and s["status"] == "complete"
    assert not (out / "checkpoint.npz").exists() and not _temporary(out)
