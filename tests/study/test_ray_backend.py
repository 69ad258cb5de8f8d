"""Ray backend of the matrix runner: the same results as the local backend for three
rigid-ground cases and one coarse MPM case on a local Ray instance (2 CPUs), retries of a
killed worker, a case that keeps failing recorded without losing the others. Skipped
without Ray (``pip install regolith_sim[cluster]``)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

from regolith_sim.config.errors import ConfigError
from regolith_sim.study import matrix as mx
from regolith_sim.study.ray_backend import task_resources

from conftest import coarse_case




def test_task_resources():
    assert task_resources(None, 0) == ({"num_cpus": 1, "num_gpus": 0}, None)
    assert task_resources("cpu", 8) == ({"num_cpus": 1, "num_gpus": 0}, "cpu")
    assert task_resources(None, 2) == ({"num_cpus": 1, "num_gpus": 1}, "cuda")
    assert task_resources("cuda:1", 2) == ({"num_cpus": 1, "num_gpus": 1}, "cuda")
    with pytest.raises(ConfigError, match="no GPU"):
        task_resources("cuda", 0)


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="warning")
    yield
    ray.shutdown()


def _rigid(d: Path, name: str, vv: float, slope: float) -> None:
    (d / f"{name}.toml").write_text(
        f'kind = "case"\nname = "{name}"\nlander = "cel_study"\nduration = 0.3\n'
        f'[touchdown]\nvertical_speed = {vv}\n[terrain]\nkind = "rigid"\nslope_deg = {slope}\n')


def _same_outputs(a: Path, b: Path, name: str) -> None:
    for f in ("timeseries.csv", "config.resolved.toml"):
        assert (a / name / f).read_bytes() == (b / name / f).read_bytes(), (name, f)
    sa, sb = (json.loads((d / name / "summary.json").read_text()) for d in (a, b))
    for s in (sa, sb):
        s.pop("wall_time_s"), s.pop("wall_time_parts_s", None)
    assert sa == sb, name


@pytest.mark.slow  # a local Ray instance: about 6 s to start, 5 s to run
def test_ray_matches_local_backend(tmp_path, local_ray):
    cases = tmp_path / "cases"
    cases.mkdir()
    for i, (vv, slope) in enumerate([(2.0, 0.0), (2.5, 5.0), (1.5, 15.0)]):
        _rigid(cases, f"r_{i}", vv, slope)
    mpm = coarse_case(cases, duration=0.02)            # ~6 steps of the coarse block, no VTK (frame_rate 0)
    mpm.rename(cases / "m_0.toml")
    local, remote = tmp_path / "local", tmp_path / "ray"
    mx.run_matrix(cases, local, progress=False, plots=False, frame_rate=0.0)
    mx.run_matrix(cases, remote, backend="ray", progress=False, plots=False, frame_rate=0.0)
    rows_l, rows_r = (mx.read_summary_csv(d / "summary.csv") for d in (local, remote))
    assert [r["status"] for r in rows_r] == ["ok"] * 4
    strip = ("wall_time_s",)
    assert [{k: v for k, v in r.items() if k not in strip} for r in rows_r] == \
        [{k: v for k, v in r.items() if k not in strip} for r in rows_l]
    for name in ("r_0", "r_1", "r_2", "ck"):
        _same_outputs(local, remote, name)
    assert rows_r[0]["mode"] == "mpm" and rows_r[1]["mode"] == "rigid"
    assert json.loads((remote / "ck" / "matrix_case.json").read_text())["status"] == "ok"


# A runner that kills its own worker process: on the first attempt for "r_1" and always for
# "r_2". Ray ships it to the workers by value (this test module is not importable there).
def crashing_runner(path, out_dir, device=None, resolution=None, resume=False, progress=True, **kw):
    name = Path(path).stem
    marker = Path(out_dir) / "attempts.txt"
    with marker.open("a") as fh:
        fh.write(f"{resume}\n")
    n = len(marker.read_text().splitlines())
    if name == "r_2" or (name == "r_1" and n == 1):
        os._exit(1)                                     # the worker dies without a word
    from regolith_sim.touchdown.run import run_case_file

    return run_case_file(path, out_dir, device=device, resolution=resolution, resume=resume, progress=False)


@pytest.mark.slow
def test_killed_worker_is_retried_and_a_dead_case_recorded(tmp_path, local_ray):
    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    cases = tmp_path / "cases"
    cases.mkdir()
    for i, (vv, slope) in enumerate([(2.0, 0.0), (2.5, 5.0), (1.5, 15.0)]):
        _rigid(cases, f"r_{i}", vv, slope)
    out = tmp_path / "out"
    mx.run_matrix(cases, out, backend="ray", progress=False, plots=False, runner=crashing_runner, retries=1)
    rows = {r["case"]: r for r in mx.read_summary_csv(out / "summary.csv")}
    assert rows["r_0"]["status"] == "ok" and rows["r_1"]["status"] == "ok"
    assert rows["r_2"]["status"] == "failed" and "worker died" in rows["r_2"]["error"]
    # r_1 died once (before its run took the folder: nothing to resume, so the retry starts it afresh) and
    # was run again; r_2 was tried twice, then recorded
    assert (out / "r_1" / "attempts.txt").read_text().split() == ["False", "False"]
    assert len((out / "r_2" / "attempts.txt").read_text().split()) == 2
    rec = json.loads((out / "r_2" / "matrix_case.json").read_text())
    assert rec["status"] == "failed" and rec["attempts"] == 2 and (out / "r_2" / "error.txt").exists()
    assert rows["r_1"]["leg1_max_axial_compression_N"] > 0
    # with retries = 0 nothing is tried twice; the finished cases are not run again
    (out / "r_1" / "attempts.txt").unlink()
    mx.run_matrix(cases, out, backend="ray", progress=False, plots=False, runner=crashing_runner, retries=0)
    assert not (out / "r_1" / "attempts.txt").exists()
    assert len((out / "r_2" / "attempts.txt").read_text().split()) == 3
