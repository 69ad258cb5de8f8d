"""`regolith check` refuses, with the line `regolith run` would print, every case that run
refuses before it starts (memory, device, disk); a refused run leaves no folder behind."""

from __future__ import annotations

import re
from types import SimpleNamespace

import pytest

from regolith_sim.cli import main
from regolith_sim.config.errors import ConfigError
from regolith_sim.touchdown import preflight
from regolith_sim.touchdown.run import run_case_file

from conftest import ROOT, TERRAINS, coarse_case  # noqa: E402


def _err(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


@pytest.fixture
def huge(tmp_path):
    """An MPM case whose soil block (3.5e9 particles) fits no machine's memory."""
    box = (TERRAINS / "lander_box.toml").read_text().replace("finer = 0.025", "finer = 0.025\ntiny = 0.004")
    (tmp_path / "box.toml").write_text(box)
    p = tmp_path / "huge.toml"
    p.write_text('kind = "case"\nname = "huge"\nlander = "cel_study"\n[touchdown]\nvertical_speed = 2.0\n'
                 '[terrain]\nkind = "mpm"\nterrain = "box.toml"\nsoil = "soil3"\nresolution = "tiny"\n')
    return p


def test_check_and_run_refuse_a_block_too_big_for_memory(huge, tmp_path, capsys):
    assert main(["check", str(huge)]) == 2
    check_line = _err(capsys)
    assert "box.toml" in check_line and "GiB" in check_line
    out = tmp_path / "out"
    assert main(["run", str(huge), "--out", str(out), "--no-progress"]) == 2
    # the same line (the memory available to the CPU moves between the two calls: numbers masked)
    assert re.sub(r"[\d,.]+", "#", _err(capsys)) == re.sub(r"[\d,.]+", "#", check_line)
    assert not out.exists()                      # and no folder


def test_check_and_run_refuse_a_missing_device(tmp_path, capsys):
    if preflight.cuda_device_count() > 0:
        pytest.skip("this machine has a CUDA device")
    case = coarse_case(tmp_path)
    assert main(["check", str(case), "--device", "cuda"]) == 2
    line = _err(capsys)
    assert "device" in line and "no CUDA device" in line
    assert main(["run", str(case), "--out", str(tmp_path / "o"), "--device", "cuda", "--no-progress"]) == 2
    assert _err(capsys) == line and not (tmp_path / "o").exists()
    # a device the case file names is refused the same way, naming the file
    text = case.read_text().replace('name = "ck"', 'name = "ck"\ndevice = "cuda"')
    case.write_text(text)
    with pytest.raises(ConfigError) as info:
        run_case_file(case, tmp_path / "o2", progress=False)
    assert info.value.source == str(case) and info.value.field == "device"


def test_check_out_and_run_refuse_a_full_disk_and_leave_no_folder(tmp_path, monkeypatch, capsys):
    case = coarse_case(tmp_path)
    monkeypatch.setattr(preflight.shutil, "disk_usage", lambda path: SimpleNamespace(free=2**20))  # 1 MiB free
    out = tmp_path / "deep" / "er" / "out"
    assert main(["check", str(case), "--out", str(out)]) == 2
    line = _err(capsys)
    assert "free on the disk" in line and not (tmp_path / "deep").exists()
    assert main(["run", str(case), "--out", str(out), "--no-progress"]) == 2
    assert _err(capsys) == line
    assert not (tmp_path / "deep").exists()      # the folders made for the check are gone again


def test_check_out_refuses_a_folder_holding_a_run(tmp_path, capsys):
    rigid = ROOT / "cases" / "examples" / "cel_rigid_flat.toml"
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    assert main(["check", str(rigid), "--out", str(out)]) == 2
    assert "holds the files of a run" in _err(capsys)
    assert main(["check", str(rigid), "--out", str(tmp_path / "fresh")]) == 0
    assert not (tmp_path / "fresh").exists()     # check makes nothing
