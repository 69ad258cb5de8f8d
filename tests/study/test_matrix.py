"""Paper cases = Table 3; matrix runner: resumable, failures recorded, summary.csv, device placement."""

from __future__ import annotations

import json
import shutil
import tomllib
from pathlib import Path
from collections import OrderedDict
import importlib.util

import pytest

from regolith_sim.config.errors import ConfigError
from regolith_sim.config.matrix import load_matrix
from regolith_sim.io.atomic import atomic_write_json
from regolith_sim.study import matrix as mx
from regolith_sim.touchdown.errors import SimulationError
from regolith_sim.touchdown.setup import SETTLED_CACHE_SIZE
from regolith_sim.io.plots import plot_run

from conftest import ROOT  # noqa: E402

# Table 3 of the reference study: No., v_v [m/s], v_h [m/s], soil no., alpha [deg]
TABLE3 = [
    (1, 2, 0, 1, 0), (2, 2, 0, 1, 5), (3, 2, 0, 1, 15), (4, 2, 0, 2, 0), (5, 2, 0, 2, 5), (6, 2, 0, 2, 15),
    (7, 2, 0, 3, 0), (8, 2, 0, 3, 5), (9, 2, 0, 3, 15), (10, 1, 0, 1, 5), (11, 1, 0, 2, 5), (12, 1, 0, 3, 5),
    (13, 3, 0, 1, 5), (14, 3, 0, 2, 5), (15, 3, 0, 3, 5), (16, 2, 0.5, 1, 5), (17, 2, 0.5, 2, 5),
    (18, 2, 0.5, 3, 5), (19, 2, 1.0, 1, 5), (20, 2, 1.0, 2, 5), (21, 2, 1.0, 3, 5),
]


@pytest.mark.parametrize("folder, honeycomb", [("paper", False), ("paper_honeycomb", True)])
def test_paper_cases_are_table_3(folder, honeycomb):
    d = ROOT / "cases" / folder
    files = sorted(d.glob("case_*.toml"))
    assert [f.name for f in files] == [f"case_{i:02d}.toml" for i in range(1, 22)]
    for (no, vv, vh, soil, alpha), f in zip(TABLE3, files):
        c = tomllib.loads(f.read_text())
        assert c["kind"] == "case" and c["name"] == f"case_{no:02d}"
        assert c["touchdown"]["vertical_speed"] == vv
        assert c["touchdown"]["horizontal_speed"] == vh
        assert c["terrain"]["soil"] == f"soil{soil}"
        assert c["terrain"]["slope_deg"] == alpha
        # the study's common settings
        assert c["terrain"]["kind"] == "mpm" and c["terrain"]["terrain"] == "lander_box"
        assert c["terrain"]["resolution"] == "coarse" and c["terrain"]["friction"] == 0.5
        assert c["lander"] == "cel_study" and c["honeycomb"] is honeycomb
        assert c["duration"] == 1.0 and c["touchdown"]["gap"] == 0.01 and c["gravity"] == 1.62
    # the matrix file lists exactly these rows
    m = load_matrix(d / "matrix.toml")
    assert [(v["vertical_speed"], v["horizontal_speed"], v["soil"], v["slope_deg"]) for v in m.combinations()] \
        == [(vv, vh, f"soil{s}", a) for _, vv, vh, s, a in TABLE3]
    assert m.axes == {"vertical_speed": [1.0, 2.0, 3.0], "horizontal_speed": [0.0, 0.5, 1.0],
                      "soil": ["soil1", "soil2", "soil3"], "slope_deg": [0.0, 5.0, 15.0]}


def test_generator_is_idempotent(tmp_path):
    for folder in ("paper", "paper_honeycomb"):
        # the files in the tree are exactly what a fresh generation gives
        cases, changed = mx.write_case_files(ROOT / "cases" / folder / "matrix.toml",
                                             generator="tools/make_paper_cases.py", check=True)
        assert len(cases) == 21 and changed == []
    # generating into an empty folder twice: the second pass changes nothing
    work = tmp_path / "cases"
    shutil.copytree(ROOT / "cases" / "paper", work / "paper")
    shutil.copytree(ROOT / "cases" / "paper_honeycomb", work / "paper_honeycomb")
    for f in (work / "paper_honeycomb").glob("case_*.toml"):
        f.unlink()
    (work / "paper_honeycomb" / "case_99.toml").write_text("# generated from matrix.toml\nkind = \"case\"\n")
    _, changed = mx.write_case_files(work / "paper_honeycomb" / "matrix.toml", generator="tools/make_paper_cases.py")
    assert len(changed) == 22                      # 21 written, the stale case_99 removed
    assert not (work / "paper_honeycomb" / "case_99.toml").exists()
    for f in (ROOT / "cases" / "paper_honeycomb").glob("case_*.toml"):
        assert (work / "paper_honeycomb" / f.name).read_text() == f.read_text()
    _, changed = mx.write_case_files(work / "paper_honeycomb" / "matrix.toml", generator="tools/make_paper_cases.py")
    assert changed == []


def test_matrix_full_factorial_and_errors(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text('kind = "matrix"\nname = "m"\ncase_name = "c_{soil}_{index}"\n[base.terrain]\nkind = "rigid"\n'
                 '[axes]\nsoil = ["a", "b"]\n"touchdown.gap" = [0.01, 0.02, 0.03]\n')
    cases = load_matrix(p, validate_cases=False).expand()
    assert [c.name for c in cases] == ["c_a_1", "c_a_2", "c_a_3", "c_b_4", "c_b_5", "c_b_6"]
    assert cases[4].data["touchdown"]["gap"] == 0.02 and cases[4].data["terrain"] == {"kind": "rigid", "soil": "b"}
    head = 'kind = "matrix"\nname = "m"\n'
    axes = '[axes]\nsoil = ["a", "b"]\n"touchdown.gap" = [0.01, 0.02, 0.03]\n'
    bad = {
        head + 'case_name = "same"\n' + axes: "case_name",
        head + 'case_description = "{nope}"\n' + axes: "case_description",
        head + axes + '[table]\ncolumns = ["soil"]\nrows = [["a"]]\n': "axes.touchdown.gap",
        head + axes + '[table]\ncolumns = ["soil", "touchdown.gap"]\nrows = [["a", 0.05]]\n': "table.rows[0]",
        head + '[base.touchdown]\ngap = 0.5\n' + axes: "base.touchdown.gap",
        head + '[axes]\nsoil = ["a", "a"]\n': "axes.soil",
    }
    for text, field in bad.items():
        q = tmp_path / "bad.toml"
        q.write_text(text)
        with pytest.raises(ConfigError) as info:
            load_matrix(q, validate_cases=False)
        assert info.value.field == field, str(info.value)
    # the expanded cases are validated as case files: an out-of-range value names its case
    load_matrix(ROOT / "cases" / "paper" / "matrix.toml")  # the shipped matrix gives valid cases
    q = tmp_path / "neg.toml"
    q.write_text((ROOT / "cases" / "paper" / "matrix.toml").read_text()
                 .replace("vertical_speed = [1.0, 2.0, 3.0]", "vertical_speed = [1.0, 2.0, -3.0]")
                 .replace("[ 3.0,", "[ -3.0,"))
    with pytest.raises(ConfigError) as info:
        load_matrix(q)
    assert info.value.field == "case_13.touchdown.vertical_speed", str(info.value)


def test_assign_and_resolve_devices():
    assert mx.assign_devices(4, ["cuda:0", "cuda:1", "cuda:2", "cuda:3"]) == ["cuda:0", "cuda:1", "cuda:2", "cuda:3"]
    assert mx.assign_devices(3, ["cuda:0", "cuda:1"]) == ["cuda:0", "cuda:1", "cuda:0"]
    assert mx.assign_devices(2, ["cpu"]) == ["cpu", "cpu"]
    with pytest.raises(ValueError):
        mx.assign_devices(0, ["cpu"])
    with pytest.raises(ValueError):
        mx.assign_devices(1, [])
    assert mx.resolve_devices(None) == ["cpu"]
    assert mx.resolve_devices("cuda", cuda_count=lambda: 3) == ["cuda:0", "cuda:1", "cuda:2"]
    assert mx.resolve_devices("cuda:1,cuda:3") == ["cuda:1", "cuda:3"]
    with pytest.raises(ConfigError, match="no CUDA device"):
        mx.resolve_devices("cuda", cuda_count=lambda: 0)
    with pytest.raises(ConfigError) as info:
        mx.resolve_devices("gpu")
    assert info.value.field == "device"


# --------------------------------------------------------------------------- runner with a fake run


def fake_run(path, out_dir, device=None, resolution=None, resume=False, progress=True):
    """Stand-in for run_case_file: records the call, fails on request, writes a summary.json."""
    doc = tomllib.loads(Path(path).read_text())
    out = Path(out_dir)
    with (out / "calls.txt").open("a") as fh:
        fh.write(json.dumps({"device": device, "resolution": resolution, "resume": resume}) + "\n")
    if doc.get("description") == "fail":
        raise SimulationError("NaN in particle velocity", step=12, time=0.01, quantity="particle 7 velocity")
    vv = doc["touchdown"]["vertical_speed"]
    summary = {
        "case": doc["name"], "mode": "rigid",
        "inputs": {"vertical_speed": vv, "horizontal_speed": doc["touchdown"]["horizontal_speed"],
                   "slope_deg": doc["terrain"]["slope_deg"], "soil": None, "lander": "cel_study",
                   "resolution": resolution},
        "legs": [{"leg": k, "max_axial_compression_N": 1000.0 * vv * k, "max_abs_bending_moment_Nm": 10.0 * k,
                  "max_penetration_m": 0.0, "max_sliding_m": 0.001 * k, "max_stroke_m": 0.01 * vv,
                  "struts": []} for k in range(1, 5)],
        "max_body_acceleration_g": 0.5 * vv, "stable": vv < 3, "tipped": vv >= 3, "min_stability_margin_m": 0.4,
        "final_tilt_deg": 1.0, "wall_time_s": 0.01, "steps": 100,
    }
    atomic_write_json(out / "summary.json", summary)
    return summary


def _case(d: Path, name: str, vv: float, description: str = "", slope: float = 0.0) -> Path:
    p = d / f"{name}.toml"
    p.write_text(f'kind = "case"\nname = "{name}"\ndescription = "{description}"\nlander = "cel_study"\n'
                 f'duration = 0.5\n[touchdown]\nvertical_speed = {vv}\nhorizontal_speed = 0.0\n'
                 f'[terrain]\nkind = "rigid"\nslope_deg = {slope}\n')
    return p


@pytest.fixture
def raw_hash(monkeypatch):
    """Hash the raw case documents (the fake cases need not satisfy the full case schema)."""
    monkeypatch.setattr(mx, "_resolved_case", lambda p: tomllib.loads(Path(p).read_text()))


def _calls(out: Path, case: str) -> list[dict]:
    f = out / case / "calls.txt"
    return [json.loads(x) for x in f.read_text().splitlines()] if f.exists() else []


def test_run_matrix_resumes_and_records_failures(tmp_path, raw_hash):
    cases = tmp_path / "cases"
    cases.mkdir()
    _case(cases, "case_01", 1.0)
    _case(cases, "case_02", 2.0, slope=5.0)
    _case(cases, "case_03", 3.0, description="fail")
    (cases / "notes.toml").write_text('kind = "soil"\n[soil]\npreset = "soil1"\n')  # not a case: ignored
    out = tmp_path / "out"
    summary = mx.run_matrix(cases, out, runner=fake_run, progress=False)
    assert summary == out / "summary.csv"
    rows = mx.read_summary_csv(summary)
    assert [r["case"] for r in rows] == ["case_01", "case_02", "case_03"]
    assert [r["status"] for r in rows] == ["ok", "ok", "failed"]
    r2 = rows[1]
    assert r2["vertical_speed_mps"] == 2.0 and r2["slope_deg"] == 5.0 and r2["mode"] == "rigid"
    assert r2["leg1_max_axial_compression_N"] == 2000.0 and r2["leg4_max_axial_compression_N"] == 8000.0
    assert r2["leg3_max_abs_bending_moment_Nm"] == 30.0 and r2["leg2_max_stroke_m"] == 0.02
    assert r2["stable"] is True and r2["tipped"] is False and r2["wall_time_s"] >= 0
    failed = rows[2]
    assert "SimulationError" in failed["error"] and "step 12" in failed["error"]
    assert failed["vertical_speed_mps"] == 3.0          # inputs of a failed case come from its file
    assert "Traceback" in (out / "case_03" / "error.txt").read_text()
    assert json.loads((out / "case_03" / "matrix_case.json").read_text())["status"] == "failed"
    # second call: finished cases are skipped, the failed one is tried again
    mx.run_matrix(cases, out, runner=fake_run, progress=False)
    assert [len(_calls(out, c)) for c in ("case_01", "case_02", "case_03")] == [1, 1, 2]
    # a changed case (new config hash) runs again; a changed resolution reruns all
    _case(cases, "case_01", 1.5)
    mx.run_matrix(cases, out, runner=fake_run, progress=False)
    assert [len(_calls(out, c)) for c in ("case_01", "case_02")] == [2, 1]
    assert mx.read_summary_csv(summary)[0]["vertical_speed_mps"] == 1.5
    mx.run_matrix(cases, out, resolution="fine", runner=fake_run, progress=False)
    assert _calls(out, "case_02")[-1]["resolution"] == "fine"
    # a case interrupted while running is resumed (its run record says interrupted, not complete)
    rec = json.loads((out / "case_02" / "matrix_case.json").read_text())
    (out / "case_02" / "summary.json").unlink()
    atomic_write_json(out / "case_02" / "matrix_case.json", dict(rec, status="running"))
    run_rec = json.loads((out / "case_02" / "run.json").read_text())
    atomic_write_json(out / "case_02" / "run.json", dict(run_rec, status="interrupted"))
    mx.run_matrix(cases, out, resolution="fine", runner=fake_run, progress=False)
    assert _calls(out, "case_02")[-1]["resume"] is True
    assert (out / "case_02" / "summary.json").exists()
    # a summary.json without the completion marker (a run killed after its summary, before its
    # plots and frames) is not a finished case: it runs again
    (out / "case_01" / "run.json").unlink()
    n = len(_calls(out, "case_01"))
    mx.run_matrix(cases, out, resolution="fine", runner=fake_run, progress=False)
    assert len(_calls(out, "case_01")) == n + 1


def _settlings(keys, cache_size):
    """Settlings of a least-recently-used block cache of ``cache_size`` for cases run in this order."""
    cache, n = OrderedDict(), 0
    for k in keys:
        if k in cache:
            cache.move_to_end(k)
            continue
        n += 1
        cache[k] = True
        while len(cache) > cache_size:
            cache.popitem(last=False)
    return n


def test_paper_cases_run_grouped_by_soil_block():
    paths = mx.find_cases(ROOT / "cases" / "paper")
    keys = [mx.soil_block_key(p, "finer") for p in paths]
    assert len(set(keys)) == 9 and None not in keys          # 3 soils x 3 slopes
    order = mx.execution_order(keys)
    assert sorted(order) == list(range(21))
    names = [paths[i].stem for i in order]
    assert names[:7] == ["case_01", "case_02", "case_10", "case_13", "case_16", "case_19", "case_03"]
    assert _settlings(keys, SETTLED_CACHE_SIZE) == 12                        # in name order
    assert _settlings([keys[i] for i in order], SETTLED_CACHE_SIZE) == 9     # once per block
    assert _settlings([keys[i] for i in order], 1) == 9
    # the resolution is part of the block; a rigid-ground case has none and keeps its place
    assert mx.soil_block_key(paths[0], "fine") != mx.soil_block_key(paths[0], "finer")
    assert mx.execution_order([None, "a", None, "a"]) == [0, 1, 3, 2]


def test_run_matrix_runs_block_groups_together(tmp_path, raw_hash):
    cases = tmp_path / "cases"
    cases.mkdir()
    for i, (soil, slope) in enumerate([("soil1", 0), ("soil1", 5), ("soil2", 0), ("soil1", 5), ("soil1", 0)]):
        (cases / f"case_{i + 1:02d}.toml").write_text(
            f'kind = "case"\nname = "case_{i + 1:02d}"\nlander = "cel_study"\n[touchdown]\nvertical_speed = 2.0\n'
            f'horizontal_speed = 0.0\n[terrain]\nkind = "mpm"\nterrain = "lander_box"\nsoil = "{soil}"\n'
            f'slope_deg = {slope}\n')
    out = tmp_path / "out"
    ran = []

    def runner(path, out_dir, **kw):
        ran.append(Path(path).stem)
        return fake_run(path, out_dir, **kw)

    mx.run_matrix(cases, out, runner=runner, progress=False, plots=False)
    assert ran == ["case_01", "case_05", "case_02", "case_04", "case_03"]
    assert [r["case"] for r in mx.read_summary_csv(out / "summary.csv")] == [f"case_{i:02d}" for i in range(1, 6)]


def test_invalid_case_is_recorded_not_raised(tmp_path):
    cases = tmp_path / "cases"
    cases.mkdir()
    (cases / "case_01.toml").write_text('kind = "case"\n[touchdown\n')     # broken syntax
    out = tmp_path / "out"
    mx.run_matrix(cases, out, runner=fake_run, progress=False, plots=False)
    row = mx.read_summary_csv(out / "summary.csv")[0]
    assert row["status"] == "invalid" and "TOML syntax error" in row["error"]
    assert (out / "case_01" / "error.txt").exists()


def test_run_matrix_process_pool(tmp_path, raw_hash):
    cases = tmp_path / "cases"
    cases.mkdir()
    for i in range(3):
        _case(cases, f"case_{i + 1:02d}", 1.0 + i, description="fail" if i == 2 else "")
    out = tmp_path / "out"
    mx.run_matrix(cases, out, workers=2, device="cpu,cpu", runner=fake_run, progress=False, plots=False)
    rows = mx.read_summary_csv(out / "summary.csv")
    assert [r["status"] for r in rows] == ["ok", "ok", "failed"]
    assert {_calls(out, f"case_{i:02d}")[0]["device"] for i in (1, 2, 3)} == {"cpu"}


def test_run_matrix_option_errors(tmp_path):
    cases = tmp_path / "cases"
    cases.mkdir()
    have_ray = importlib.util.find_spec("ray") is not None
    bad = [({"workers": 0}, "workers"), ({"backend": "slurm"}, "backend")]
    if not have_ray:
        bad.insert(0, ({"backend": "ray"}, "backend"))
    for kwargs, field in bad:
        with pytest.raises(ConfigError) as info:
            mx.run_matrix(cases, tmp_path / "out", runner=fake_run, progress=False, **kwargs)
        assert info.value.field == field
    if not have_ray:  # with Ray installed the backend works (tests/study/test_ray_backend.py)
        with pytest.raises(ConfigError, match="ray backend not installed"):
            mx.run_matrix(cases, tmp_path / "out", backend="ray", progress=False)
    with pytest.raises(ConfigError, match="no case files"):
        mx.run_matrix(cases, tmp_path / "out", runner=fake_run, progress=False)
    # a resolution the MPM cases' terrain does not declare stops the matrix before any case runs
    (cases / "case_07.toml").write_text((ROOT / "cases" / "paper" / "case_07.toml").read_text())
    with pytest.raises(ConfigError) as info:
        mx.run_matrix(cases, tmp_path / "out", resolution="ultra", runner=fake_run, progress=False)
    assert info.value.field == "resolution" and "coarse, paper, fine, finer" in str(info.value)
    assert not (tmp_path / "out" / "case_07").exists()


# --------------------------------------------------------------------------- real rigid-ground runs


def _rigid_case(d: Path, name: str, vv: float, slope: float, lander: str = "cel_study") -> Path:
    p = d / f"{name}.toml"
    p.write_text(f'kind = "case"\nname = "{name}"\nlander = "{lander}"\nduration = 0.4\n'
                 f'[touchdown]\nvertical_speed = {vv}\nhorizontal_speed = 0.0\ngap = 0.01\n'
                 f'[terrain]\nkind = "rigid"\nslope_deg = {slope}\n'
                 'normal = { law = "hunt_crossley", stiffness = 4.74e9, exponent = 1.5, restitution = 0.3 }\n'
                 'friction = { law = "coulomb", mu = 0.5 }\n[output]\ntimeseries_rate = 200.0\n')
    return p


def test_real_rigid_ground_matrix(tmp_path):
    cases = tmp_path / "cases"
    cases.mkdir()
    _rigid_case(cases, "case_01", 1.0, 0.0)
    _rigid_case(cases, "case_02", 2.0, 0.0)
    _rigid_case(cases, "case_03", 2.0, 5.0, lander="no_such_lander")
    out = tmp_path / "out"
    mx.run_matrix(cases, out, progress=False)
    rows = {r["case"]: r for r in mx.read_summary_csv(out / "summary.csv")}
    assert [rows[c]["status"] for c in ("case_01", "case_02", "case_03")] == ["ok", "ok", "invalid"]
    assert "no_such_lander" in rows["case_03"]["error"] and (out / "case_03" / "error.txt").exists()
    for c in ("case_01", "case_02"):
        summary = json.loads((out / c / "summary.json").read_text())
        for leg in summary["legs"]:
            k = leg["leg"]
            assert rows[c][f"leg{k}_max_axial_compression_N"] == pytest.approx(leg["max_axial_compression_N"],
                                                                                rel=1e-8)
            assert rows[c][f"leg{k}_max_abs_bending_moment_Nm"] == pytest.approx(
                leg["max_abs_bending_moment_Nm"], rel=1e-8)
        assert rows[c]["mode"] == "rigid" and rows[c]["lander"] == "cel_study"
    # a faster touchdown loads the struts more (flat ground, all legs alike)
    assert rows["case_02"]["leg1_max_axial_compression_N"] > rows["case_01"]["leg1_max_axial_compression_N"] > 0
    assert rows["case_01"]["vertical_speed_mps"] == 1.0 and rows["case_02"]["slope_deg"] == 0.0
    # second call: nothing runs again (summaries untouched), the failed case is retried
    stamp = {c: (out / c / "summary.json").stat().st_mtime_ns for c in ("case_01", "case_02")}
    mx.run_matrix(cases, out, progress=False)
    assert {c: (out / c / "summary.json").stat().st_mtime_ns for c in stamp} == stamp
    assert [r["status"] for r in mx.read_summary_csv(out / "summary.csv")] == ["ok", "ok", "invalid"]
    # the time-series plots read the runner's real columns
    pngs = plot_run([out / "case_01", out / "case_02"], tmp_path / "plots")
    assert all(p.stat().st_size > 1000 for p in pngs)
