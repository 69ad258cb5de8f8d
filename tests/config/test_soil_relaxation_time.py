"""The optional Duvaut–Lions relaxation time of a soil: default, units, range, SI view, material."""

from __future__ import annotations

import pytest

from regolith_sim.config.errors import ConfigError
from regolith_sim.config.soil import RELAXATION_TIME_MAX, load_soil
from regolith_sim.touchdown.soil_block import soil_material


def test_default_is_rate_independent():
    s = load_soil("soil1")
    assert s.relaxation_time == 0.0
    assert s.si().relaxation_time_s == 0.0
    assert soil_material(s.si()).params().relaxation_time == 0.0
    assert s.resolved()["relaxation_time"] == 0.0


def test_relaxation_time_reaches_the_solver_material_in_seconds():
    s = load_soil({"preset": "soil2", "relaxation_time": 0.004}, source="s.toml")
    assert s.name == "soil2+relaxation_time"
    assert s.si().relaxation_time_s == 0.004
    mat = soil_material(s.si())
    assert mat.relaxation_time_s == 0.004
    assert mat.params().relaxation_time == pytest.approx(0.004, rel=1e-7)  # float32 struct


@pytest.mark.parametrize("bad", [-1.0e-3, 1.5, 10.0])
def test_out_of_range_is_one_line_naming_the_field(bad):
    with pytest.raises(ConfigError) as err:
        load_soil({"preset": "soil1", "relaxation_time": bad}, source="s.toml")
    msg = str(err.value)
    assert "\n" not in msg
    assert "soil.relaxation_time" in msg and f"relaxation_time <= {RELAXATION_TIME_MAX:g} s" in msg


def test_quoted_number_is_refused():
    with pytest.raises(ConfigError, match="relaxation_time"):
        load_soil({"preset": "soil1", "relaxation_time": "0.001"}, source="s.toml")
