"""One run per folder: a run into a folder that holds another run's files is refused in one
line unless --overwrite (the old run files are removed first) or --resume (same
configuration hash only); the completion marker (run.json "complete") is the last file
written; config.resolved.toml repeats the run bit for bit."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import regolith_sim as rs
from regolith_sim.cli import main
from regolith_sim.config.errors import ConfigError
from regolith_sim.touchdown import run_folder
from regolith_sim.touchdown.run import run_case_file

from conftest import ROOT, coarse_case  # noqa: E402

RIGID = ROOT / "cases" / "examples" / "cel_rigid_flat.toml"


def short_rigid(d: Path, name: str = "short", vv: float = 2.0, duration: float = 0.1) -> Path:
    text = RIGID.read_text().replace('name = "cel_rigid_flat"', f'name = "{name}"')
    text = text.replace("duration = 2.0", f"duration = {duration}").replace("vertical_speed = 2.0",
                                                                            f"vertical_speed = {vv}")
    p = d / f"{name}.toml"
    p.write_text(text)
    return p


def _fake_mpm_run(out: Path) -> None:
    """What an MPM run of another case left in a folder: its record, results, plots and frames."""
    (out / "vtk").mkdir(parents=True)
    (out / "vtk" / "soil_0000.vtu").write_text("<VTKFile/>")
    (out / "vtk" / "soil.pvd").write_text("<VTKFile/>")
    for f in ("summary.json", "timeseries.csv", "crater_profile.png", "axial_force.png"):
        (out / f).write_text("{}" if f.endswith(".json") else "x")
    run_folder.write_record(out, {"case": "case_07", "mode": "mpm", "config_hash": "0" * 64, "status": "complete",
                                  "settings": {"duration": 1.0, "resolution": "coarse"}, "time_reached_s": 1.0})
    (out / "notes.txt").write_text("mine")


def test_a_folder_with_another_runs_files_is_refused_unless_overwrite(tmp_path, capsys):
    case = short_rigid(tmp_path)
    out = tmp_path / "out"
    _fake_mpm_run(out)
    before = sorted(p.name for p in out.rglob("*"))
    assert main(["run", str(case), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "holds the files of a run (case_07, mpm, complete)" in err and "--overwrite" in err
    assert sorted(p.name for p in out.rglob("*")) == before          # nothing touched
    # --resume of another configuration is refused too (hash mismatch), naming what differs
    assert main(["run", str(case), "--out", str(out), "--no-progress", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "another configuration" in err and "case 'case_07' -> 'short'" in err
    # --overwrite removes the old run's files (PNGs, vtk/, results) and keeps the user's own
    assert main(["run", str(case), "--out", str(out), "--no-progress", "--overwrite"]) == 0
    printed = capsys.readouterr().out
    assert "crater_profile.png" not in printed and "ParaView" not in printed   # only this run's files are listed
    assert not (out / "vtk").exists() and not list(out.glob("*.png"))
    assert (out / "notes.txt").read_text() == "mine"
    assert json.loads((out / "summary.json").read_text())["case"] == "short"
    rec = run_folder.read_record(out)
    assert rec["status"] == "complete" and rec["case"] == "short" and rec["mode"] == "rigid"
    # the completion marker is the last file written
    newest = max((p for p in out.iterdir() if p.is_file() and p.name != "notes.txt"), key=lambda p: p.stat().st_mtime_ns)
    assert newest.name == "run.json"
    # the same run again: refused (a complete run of the same configuration), --resume: nothing to do
    with pytest.raises(ConfigError, match="a complete run of the same configuration"):
        run_case_file(case, out, progress=False)
    stamp = (out / "summary.json").stat().st_mtime_ns
    assert run_case_file(case, out, progress=False, resume=True)["case"] == "short"
    assert (out / "summary.json").stat().st_mtime_ns == stamp
    with pytest.raises(ConfigError, match="exclude each other"):
        run_case_file(case, out, progress=False, resume=True, overwrite=True)


def test_stale_temporary_files_are_removed(tmp_path):
    case = short_rigid(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / ".summary.json.abc123.tmp").write_text("half")     # an atomic write cut by SIGKILL
    run_case_file(case, out, progress=False, overwrite=True)
    assert not list(out.glob(".*.tmp"))


def test_resolved_config_repeats_a_rigid_run_bit_for_bit(tmp_path):
    case = short_rigid(tmp_path, duration=0.08)
    a, b = tmp_path / "a", tmp_path / "b"
    run_case_file(case, a, progress=False)
    assert (a / "lander.resolved.toml").is_file()
    text = (a / "config.resolved.toml").read_text()
    assert "lander_resolved" not in text and 'lander = "lander.resolved.toml"' in text
    run_case_file(a / "config.resolved.toml", b, progress=False)
    assert (b / "timeseries.csv").read_bytes() == (a / "timeseries.csv").read_bytes()
    assert run_folder.read_record(a)["config_hash"] == run_folder.read_record(b)["config_hash"]


@pytest.mark.slow
def test_resolved_config_repeats_an_mpm_run_bit_for_bit(tmp_path):
    case = coarse_case(tmp_path, duration=0.06, frame_rate=50.0)   # its terrain is a file beside the case
    a, b = tmp_path / "a", tmp_path / "b"
    run_case_file(case, a, progress=False, resolution="coarse", duration=0.05)
    # from another folder, with no option: the overrides are in the resolved case
    env = dict(os.environ)
    r = subprocess.run([sys.executable, "-m", "regolith_sim.cli", "run", str(a / "config.resolved.toml"), "--out",
                        str(b), "--no-progress", "-q"], cwd=ROOT, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (b / "timeseries.csv").read_bytes() == (a / "timeseries.csv").read_bytes()
    for f in sorted((a / "vtk").iterdir()):
        assert (b / "vtk" / f.name).read_bytes() == f.read_bytes(), f.name
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert sa["simulated_s"] == sb["simulated_s"] == pytest.approx(0.05)
    assert sa["legs"] == sb["legs"] and sa["energy"] == sb["energy"]


def test_python_api_runs_a_case_and_reads_it_back(tmp_path):
    case = short_rigid(tmp_path, duration=0.05)
    res = rs.run_case(case, out=tmp_path / "run")
    assert res.status == "complete" and res.summary["case"] == "short" and res.summary["mode"] == "rigid"
    ts = res.timeseries
    assert ts.dtype.names[0] == "time_s" and "leg1_axial_compression_N" in ts.dtype.names
    assert len(ts) == 51 and ts["time_s"][-1] == pytest.approx(0.05)     # 1000 rows/s
    assert res.paths["summary"] == tmp_path / "run" / "summary.json" and res.paths["soil_pvd"] is None
    assert res.paths["config"].name == "config.resolved.toml"
    assert "short (rigid): complete; max axial compression" in res.headline
    again = rs.load_run(tmp_path / "run")
    assert again.summary == res.summary
    for name in ts.dtype.names:
        np.testing.assert_array_equal(again.timeseries[name], ts[name])
    with pytest.raises(ConfigError):
        rs.load_run(tmp_path / "nothing")


def test_import_regolith_sim_does_not_load_warp():
    code = "import sys, regolith_sim; print('warp' in sys.modules, 'run_case' in dir(regolith_sim))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.stdout.split() == ["False", "True"], r.stderr
    assert callable(rs.run_case) and rs.RunResult.__name__ == "RunResult"


def test_a_folder_a_live_run_writes_into_is_refused_even_with_overwrite(tmp_path):
    case = short_rigid(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)", "regolith-stand-in"])
    try:
        run_folder.write_record(out, {"case": "other", "mode": "mpm", "config_hash": "x", "status": "running",
                                      "pid": live.pid, "host": socket.gethostname()})
        with pytest.raises(ConfigError, match=f"still going .*process {live.pid}"):
            run_case_file(case, out, progress=False, overwrite=True)
    finally:
        live.kill()
        live.wait()
    run_case_file(case, out, progress=False, overwrite=True)   # the writer is gone: the folder can be taken
    assert run_folder.read_record(out)["status"] == "complete"
