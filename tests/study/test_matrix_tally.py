"""`regolith matrix` hides no failure: every *.toml of the folder is run, invalid or listed
as skipped with its reason; a one-line tally; a row with its status for each case and
invalid file in summary.csv; exit status 1 when any case failed or was invalid."""

from __future__ import annotations

import logging
import signal
from pathlib import Path

import pytest

from regolith_sim.cli import main
from regolith_sim.io.atomic import atomic_write_json
from regolith_sim.study import matrix as mx
from regolith_sim.touchdown import interrupts
from regolith_sim.touchdown.errors import SimulationError

from conftest import ROOT  # noqa: E402

RIGID = (ROOT / "cases" / "examples" / "cel_rigid_flat.toml").read_text()


def _case(d: Path, name: str, vv: float = 2.0) -> Path:
    p = d / f"{name}.toml"
    p.write_text(RIGID.replace('name = "cel_rigid_flat"', f'name = "{name}"').replace("duration = 2.0", "duration = 0.04")
                 .replace("vertical_speed = 2.0", f"vertical_speed = {vv}"))
    return p


def _folder(tmp_path: Path) -> Path:
    cases = tmp_path / "cases"
    cases.mkdir()
    _case(cases, "case_01")
    _case(cases, "case_02", vv=1.5)
    (cases / "bad.toml").write_text('kind = "cas"\nname = "x"\n')                 # unknown kind
    (cases / "broken.toml").write_text('kind = "case"\n[touchdown\n')             # TOML syntax error
    (cases / "nokind.toml").write_text('name = "x"\n')                            # no kind
    _case(cases, "case_03").write_text(_case(cases, "case_03").read_text().replace("duration = 0.04", "duration = -1"))
    (cases / "soil.toml").write_text('kind = "soil"\n[soil]\npreset = "soil1"\n')  # another kind: skipped
    return cases


def test_cli_matrix_lists_everything_and_exits_non_zero(tmp_path, capsys):
    cases = _folder(tmp_path)
    out = tmp_path / "out"
    assert main(["matrix", str(cases), "--out", str(out), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    tally = [ln for ln in err.splitlines() if ln.startswith("warning: 6 cases:")]
    assert len(tally) == 1, err
    line = tally[0]
    assert "2 ok" in line and "4 invalid" in line
    assert "bad.toml: kind: unknown kind 'cas'" in line and "broken.toml: TOML syntax error" in line
    assert "nokind.toml: kind: required key is missing" in line and "case_03" in line
    assert "skipped 1 file (a soil file, not a case): soil.toml" in err
    rows = {r["case"]: r for r in mx.read_summary_csv(out / "summary.csv")}
    assert {n: r["status"] for n, r in rows.items()} == {
        "bad": "invalid", "broken": "invalid", "case_01": "ok", "case_02": "ok", "case_03": "invalid",
        "nokind": "invalid"}
    assert all(r["error"] for n, r in rows.items() if r["status"] != "ok")
    assert mx.matrix_exit_status(out / "summary.csv") == 1
    # all valid: exit 0, the tally at info level
    for f in ("bad", "broken", "nokind", "case_03"):
        (cases / f"{f}.toml").unlink()
    assert main(["matrix", str(cases), "--out", str(tmp_path / "out2"), "--no-progress"]) == 0
    assert "2 cases: 2 ok" in capsys.readouterr().err


def _runner(path, out_dir, device=None, resolution=None, resume=False, progress=True):
    name = Path(path).stem
    if name == "case_02":
        raise SimulationError("NaN in particle velocity", step=3, time=0.002, quantity="particle 9 velocity")
    atomic_write_json(Path(out_dir) / "summary.json", {"case": name, "mode": "rigid", "legs": []})


def test_failed_case_is_in_the_tally(tmp_path, caplog):
    cases = tmp_path / "cases"
    cases.mkdir()
    _case(cases, "case_01")
    _case(cases, "case_02")
    with caplog.at_level(logging.INFO, logger="regolith_sim"):
        summary = mx.run_matrix(cases, tmp_path / "out", runner=_runner, progress=False, plots=False)
    assert mx.matrix_tally(summary) == ("2 cases: 1 ok, 1 failed (case_02: SimulationError: step 3, t = 0.002 s: "
                                        "NaN in particle velocity [quantity: particle 9 velocity])")
    assert any(r.getMessage() == mx.matrix_tally(summary) and r.levelno == logging.WARNING for r in caplog.records)
    assert mx.matrix_exit_status(summary) == 1


def test_an_interrupted_matrix_stops_after_the_running_case_and_says_what_is_left(tmp_path):
    cases = tmp_path / "cases"
    cases.mkdir()
    for i in (1, 2, 3):
        _case(cases, f"case_0{i}")

    def runner(path, out_dir, device=None, resolution=None, resume=False, progress=True):
        name = Path(path).stem
        if name == "case_02":  # SIGINT while case 2 steps: it ends its step, keeps its rows, raises
            interrupts.request_stop(signal.SIGINT)
            atomic_write_json(Path(out_dir) / "summary.json", {"case": name, "status": "interrupted", "legs": []})
            raise interrupts.RunInterrupted(signal.SIGINT, time_s=0.01)
        atomic_write_json(Path(out_dir) / "summary.json", {"case": name, "mode": "rigid", "legs": []})

    with pytest.raises(interrupts.RunInterrupted) as info:
        mx.run_matrix(cases, tmp_path / "out", runner=runner, progress=False, plots=False)
    assert info.value.exit_code == 130 and "run the same regolith matrix command again" in str(info.value)
    rows = {r["case"]: r["status"] for r in mx.read_summary_csv(tmp_path / "out" / "summary.csv")}
    assert rows == {"case_01": "ok", "case_02": "interrupted", "case_03": "pending"}
    assert not (tmp_path / "out" / "case_03").exists()                  # no further case started
    # the same command goes on: case 1 is skipped, case 2 resumed, case 3 run
    calls = []

    def runner2(path, out_dir, device=None, resolution=None, resume=False, progress=True):
        calls.append((Path(path).stem, resume))
        atomic_write_json(Path(out_dir) / "summary.json", {"case": Path(path).stem, "mode": "rigid", "legs": []})

    summary = mx.run_matrix(cases, tmp_path / "out", runner=runner2, progress=False, plots=False)
    assert calls == [("case_02", False), ("case_03", False)]     # a fake run has no run record to resume from
    assert mx.matrix_tally(summary) == "3 cases: 3 ok"
