"""Checkpoint/restart of a coupled run: a run killed (SIGKILL) after its first checkpoint
and resumed ends with the same outputs, bit for bit on the CPU, as an uninterrupted run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import warp as wp

from regolith_sim.config.case import load_case
from regolith_sim.config.errors import ConfigError
from regolith_sim.touchdown import checkpoint as ckpt
from regolith_sim.touchdown.preflight import estimate_output_bytes
from regolith_sim.touchdown.run import run_case_file
from regolith_sim.mpm.state import MPMState
from regolith_sim import cli

from conftest import coarse_case  # noqa: E402


def _summary(d: Path) -> dict:
    s = json.loads((d / "summary.json").read_text())
    s.pop("wall_time_s"), s.pop("wall_time_parts_s", None)
    return s


def test_killed_run_resumes_to_the_uninterrupted_result(tmp_path):
    case = coarse_case(tmp_path)
    ref, run = tmp_path / "ref", tmp_path / "run"
    interval = 0.04
    run_case_file(case, ref, progress=False, checkpoint_interval=interval)
    assert not (ref / ckpt.CHECKPOINT_FILE).exists()          # a finished run removes its checkpoint
    parts = json.loads((ref / "summary.json").read_text())["wall_time_parts_s"]
    assert 0.0 < parts["checkpoints"] < parts["stepping"]     # three checkpoints, timed inside the loop

    # the same run in a subprocess, killed once its first checkpoint is on disk
    env = dict(os.environ, REGOLITH_VERBOSE="")
    proc = subprocess.Popen([sys.executable, "-m", "regolith_sim.cli", "run", str(case), "--out", str(run),
                             "--no-progress", "--checkpoint-interval", str(interval)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ck_file = run / ckpt.CHECKPOINT_FILE
    t0 = time.monotonic()
    while not ck_file.exists() and proc.poll() is None and time.monotonic() - t0 < 300:
        time.sleep(0.05)
    assert proc.poll() is None, f"the run ended before its first checkpoint: {proc.stderr.read().decode()[-2000:]}"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    assert not (run / "summary.json").exists()
    ck = ckpt.load_checkpoint(ck_file)
    t_ck = ck.meta["t"]
    assert interval - 1e-9 <= t_ck < 0.15 and ck.meta["step"] > 0
    # everything a checkpoint must hold
    assert {f"soil.{k}" for k in MPMState(1, "cpu").field_names} <= set(ck.arrays)
    for k in ("lander.body_x", "lander.node_v", "lander.strut_pc", "lander.energy", "lander.acc_time",
              "lander.__time__", "lander.smp_count", "recorder.rows", "recorder.record.t_end", "grid.reaction"):
        assert k in ck.arrays, k
    assert ck.meta["format"] == ckpt.FORMAT and "resolved configuration" in ck.meta["config"]
    n = ck.arrays["soil.x"].shape[0]
    assert n == 27648 and ck_file.stat().st_size < 5 * 2**20    # ~3.8 MB for the coarse block

    # a changed case refuses the checkpoint (one-line error naming resume), before anything is built
    (tmp_path / "edit").mkdir()
    edited = coarse_case(tmp_path / "edit", vv=2.5)
    (tmp_path / "edit" / "out").mkdir()
    (tmp_path / "edit" / "out" / ckpt.CHECKPOINT_FILE).write_bytes(ck_file.read_bytes())
    (tmp_path / "edit" / "out" / "run.json").write_bytes((run / "run.json").read_bytes())
    with pytest.raises(ConfigError) as info:
        run_case_file(edited, tmp_path / "edit" / "out", progress=False, checkpoint_interval=interval, resume=True)
    assert info.value.field == "resume" and "another configuration" in str(info.value)

    run_case_file(case, run, progress=False, checkpoint_interval=interval, resume=True, keep_checkpoint=True)
    assert (run / "timeseries.csv").read_bytes() == (ref / "timeseries.csv").read_bytes()
    assert _summary(run) == _summary(ref)
    with np.load(run / "forces.npz") as a, np.load(ref / "forces.npz") as b:  # the load record, across the kill
        assert sorted(a.files) == sorted(b.files) and a["t_end_s"].size > 2000
        for k in a.files:
            assert np.array_equal(a[k], b[k]), k
    pvd_ref = (ref / "vtk" / "soil.pvd").read_text()
    assert (run / "vtk" / "soil.pvd").read_text() == pvd_ref and pvd_ref.count("<DataSet") == 4
    assert (run / "vtk" / "lander.pvd").read_text() == (ref / "vtk" / "lander.pvd").read_text()
    for f in sorted((ref / "vtk").glob("*.vt?")):
        assert (run / "vtk" / f.name).read_bytes() == f.read_bytes(), f.name
    assert ck_file.exists()                                    # kept on request
    assert ckpt.load_checkpoint(ck_file).meta["t"] > t_ck

    # the size estimate of the pre-run check against what the run wrote
    est = estimate_output_bytes(load_case(case), particles=n, grid_cells=15300)
    vtk = sum(f.stat().st_size for f in (ref / "vtk").iterdir())
    assert 0.8 < est["vtk"] / vtk < 1.25, (est["vtk"], vtk)
    assert est["checkpoints"] >= 2 * ck_file.stat().st_size * 0.9


def test_checkpoint_file_round_trip(tmp_path):
    arrays = {"soil.x": np.arange(12, dtype=np.float32).reshape(4, 3), "recorder.rows": np.array([[0.0, np.nan]])}
    p = ckpt.save_checkpoint(tmp_path / "c.npz", {"case": "x", "run_key": "k", "t": 0.1 + 0.2}, arrays)
    ck = ckpt.load_checkpoint(p, key="k")
    assert ck.meta["t"] == 0.1 + 0.2                          # floats round-trip exactly
    assert np.array_equal(ck.arrays["soil.x"], arrays["soil.x"]) and ck.arrays["soil.x"].dtype == np.float32
    assert np.isnan(ck.group("recorder")["rows"][0, 1])
    with pytest.raises(ConfigError, match="another configuration"):
        ckpt.load_checkpoint(p, key="other")
    (tmp_path / "bad.npz").write_bytes(b"not a checkpoint")
    with pytest.raises(ConfigError) as info:
        ckpt.load_checkpoint(tmp_path / "bad.npz")
    assert info.value.field == "resume"


def test_cli_help_names_the_default_checkpoint_wall_interval():
    assert cli._DEFAULT_CHECKPOINT_WALL_INTERVAL == ckpt.DEFAULT_WALL_INTERVAL


def test_checkpoints_by_wall_time(tmp_path):
    case = coarse_case(tmp_path, frame_rate=0.0)
    a = run_case_file(case, tmp_path / "a", progress=False)   # default: every 120 s of wall time
    assert a["wall_time_parts_s"]["checkpoints"] == 0.0       # a run shorter than that writes none
    b = run_case_file(case, tmp_path / "b", progress=False, checkpoint_wall_interval=1e-3, keep_checkpoint=True)
    parts = b["wall_time_parts_s"]
    ck = ckpt.load_checkpoint(tmp_path / "b" / ckpt.CHECKPOINT_FILE)
    assert parts["checkpoints"] > 0.0 and 0.0 < ck.meta["t"] < 0.15
    # at least WALL_COST_FACTOR times its own write time between two checkpoints
    assert parts["checkpoints"] < 0.25 * parts["stepping"], parts
    # where the checkpoints fall does not change the result
    assert (tmp_path / "b" / "timeseries.csv").read_bytes() == (tmp_path / "a" / "timeseries.csv").read_bytes()
    with pytest.raises(ConfigError) as info:
        run_case_file(case, tmp_path / "c", progress=False, checkpoint_wall_interval=-1.0)
    assert info.value.field == "checkpoint_wall_interval" and "> 0 s of wall time" in str(info.value)


def test_background_writer_writes_the_arrays_as_they_were_at_save(tmp_path):
    """The writer copies the device arrays before its thread writes: a state changed right
    after ``save`` does not reach the file; the next save waits for the write before."""
    x = wp.array(np.arange(12, dtype=np.float32).reshape(4, 3), dtype=wp.vec3, device="cpu")
    w = ckpt.CheckpointWriter(tmp_path / "c.npz")
    w.save({"case": "x", "run_key": "k", "t": 0.5}, {"soil.x": x}, {"recorder.rows": np.zeros((1, 2))})
    x.assign(np.full((4, 3), -1.0, dtype=np.float32))        # the run goes on at once
    w.save({"case": "x", "run_key": "k", "t": 0.75}, {"soil.x": x})
    w.wait()
    ck = ckpt.load_checkpoint(tmp_path / "c.npz", key="k")
    assert ck.meta["t"] == 0.75 and np.all(ck.arrays["soil.x"] == -1.0) and w.count == 2
    w2 = ckpt.CheckpointWriter(tmp_path / "d.npz")
    w2.save({"run_key": "k", "t": 0.1}, {"soil.x": x})
    x.assign(np.zeros((4, 3), dtype=np.float32))
    w2.close()
    assert np.all(ckpt.load_checkpoint(tmp_path / "d.npz").arrays["soil.x"] == -1.0)


def test_lander_checkpoint_without_free_body_arrays(tmp_path):
    """A lander checkpoint written before the free-body state (no ``fb_*`` arrays) restores
    a state without free bodies (one placeholder element) and is refused with them."""
    from types import SimpleNamespace

    def state(n_fb):
        return SimpleNamespace(body_x=wp.zeros(2, dtype=wp.vec3, device="cpu"),
                               fb_x=wp.zeros(n_fb, dtype=wp.vec3, device="cpu"), time=np.zeros(2))

    old = {"body_x": np.ones((2, 3), np.float32), "__time__": np.array([0.5, 0.5])}
    s = state(1)
    ckpt.restore_lander(s, old)
    assert np.array_equal(s.body_x.numpy(), old["body_x"]) and s.time[0] == 0.5
    with pytest.raises(ConfigError, match="no lander field 'fb_x'"):
        ckpt.restore_lander(state(16), old)  # two landers with free bodies (8 each)
