"""The small input errors say what is wrong: a folder given as a file, a list of the wrong
length, NaN/inf, a UTF-8 byte-order mark (read, not refused), model_copy validation,
the memory refusal naming its terrain file."""

from __future__ import annotations

import pytest

from regolith_sim.config.base import read_toml
from regolith_sim.config.case import load_case
from regolith_sim.config.errors import ConfigError
from regolith_sim.config.loader import load_file
from regolith_sim.touchdown.preflight import check_case

from conftest import ROOT, TERRAINS  # noqa: E402

CASE = (ROOT / "cases" / "examples" / "cel_rigid_flat.toml").read_text()


def _write(tmp_path, text: str | bytes, name: str = "c.toml"):
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


def test_a_folder_is_not_a_missing_file(tmp_path):
    with pytest.raises(ConfigError) as info:
        read_toml(tmp_path)
    assert "is a folder, not a file" in str(info.value) and "not found" not in str(info.value)


@pytest.mark.parametrize("values, got", [("[0.0, 0.0]", 2), ("[0.0]", 1), ("[0.0, 0.0, 0.0, 0.0]", 4)])
def test_attitude_of_the_wrong_length(tmp_path, values, got):
    p = _write(tmp_path, CASE.replace("attitude_deg = [0.0, 0.0, 0.0]", f"attitude_deg = {values}"))
    with pytest.raises(ConfigError) as info:
        load_case(p)
    assert str(info.value) == f"{p}: touchdown.attitude_deg: expects 3 values, got {got}"


def test_a_byte_order_mark_is_read(tmp_path):
    p = _write(tmp_path, b"\xef\xbb\xbf" + CASE.encode())
    assert load_case(p).name == "cel_rigid_flat"


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_nan_and_inf_are_not_finite_numbers(tmp_path, value):
    p = _write(tmp_path, CASE.replace("duration = 2.0", f"duration = {value}"))
    with pytest.raises(ConfigError) as info:
        load_case(p)
    assert f"duration: not a finite number (got {value.lstrip('+')})" in str(info.value)
    # fields without a range refuse them too (a NaN angular velocity used to pass)
    q = _write(tmp_path, CASE.replace("gap = 0.01", f"gap = 0.01\nangular_velocity_deg_s = [{value}, 0.0, 0.0]"),
               "w.toml")
    with pytest.raises(ConfigError, match=r"angular_velocity_deg_s\[0\]: not a finite number"):
        load_file(q)


def test_model_copy_validates():
    case = load_case(ROOT / "cases" / "examples" / "cel_rigid_flat.toml")
    with pytest.raises(ConfigError) as info:
        case.model_copy(update={"duration": -5})
    assert info.value.field == "duration" and "greater than 0" in str(info.value)
    with pytest.raises(ConfigError, match="unknown key"):
        case.model_copy(update={"durations": 1.0})
    short = case.model_copy(update={"duration": 0.5})
    assert short.duration == 0.5 and short.source == case.source and case.duration == 2.0


def test_memory_refusal_names_the_terrain_file(tmp_path):
    box = (TERRAINS / "lander_box.toml").read_text().replace("finer = 0.025", "finer = 0.025\ntiny = 0.004")
    (tmp_path / "box.toml").write_text(box)
    p = _write(tmp_path, 'kind = "case"\nname = "big"\nlander = "cel_study"\n[touchdown]\nvertical_speed = 2.0\n'
                         '[terrain]\nkind = "mpm"\nterrain = "box.toml"\nsoil = "soil3"\nresolution = "tiny"\n')
    with pytest.raises(ConfigError) as info:
        check_case(load_case(p))
    msg = str(info.value)
    assert msg.startswith(str(tmp_path / "box.toml")) and "GiB" in msg and "particles" in msg and "\n" not in msg
