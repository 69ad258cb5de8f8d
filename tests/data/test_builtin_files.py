"""The built-in input files ship inside the package and the repository's user-facing
example copies stay equal to them."""

from __future__ import annotations

import pytest

from regolith_sim.config.lander import load_lander
from regolith_sim.config.soil import SOIL_PRESETS, load_soil_file
from regolith_sim.config.terrain import load_terrain, terrain_path
from regolith_sim.data import builtin_dir, builtin_file, builtin_names

from conftest import CASES, ROOT, TERRAINS  # noqa: E402


def test_builtin_files_are_package_data():
    pkg = ROOT / "regolith_sim" / "data"
    for kind in ("terrains", "landers", "soils"):
        assert builtin_dir(kind) == pkg / kind
    assert builtin_names("terrains") == ["boulder_30cm", "boulder_30cm_free", "crater_5m", "flat", "lander_box",
                                         "lander_box_x2", "lander_patches", "slope_15", "slope_5", "steps_high_low",
                                         "steps_one_high", "steps_two_high"]
    assert builtin_names("landers") == ["cel_study", "heavy_lander", "lunar_480kg", "microgravity_3leg"]
    assert builtin_names("soils") == ["soil1", "soil2", "soil3"] == sorted(SOIL_PRESETS)
    assert builtin_file("terrains", "nope") is None
    with pytest.raises(ValueError, match="allowed"):
        builtin_dir("cases")


@pytest.mark.parametrize("kind, examples", [("terrains", TERRAINS), ("landers", CASES / "landers")])
def test_examples_equal_the_builtin_files(kind, examples):
    for name in builtin_names(kind):
        assert (examples / f"{name}.toml").read_bytes() == builtin_file(kind, name).read_bytes(), (kind, name)


def test_terrain_data_files_equal_their_examples():
    """The maps the built-in terrains refer to ship with them and equal the example copies."""
    data = sorted(p.name for p in builtin_dir("terrains").iterdir() if p.suffix in (".npy", ".csv"))
    assert data == ["crater_5m.npy", "steps_high_low.csv", "steps_one_high.csv", "steps_two_high.csv"]
    for name in data:
        assert (TERRAINS / name).read_bytes() == (builtin_dir("terrains") / name).read_bytes(), name


def test_builtin_files_load_by_name():
    for name in builtin_names("terrains"):
        assert terrain_path(name) == builtin_file("terrains", name)
        load_terrain(terrain_path(name))
    for name in builtin_names("landers"):
        load_lander(name)
    for name in builtin_names("soils"):
        s = load_soil_file(builtin_file("soils", name))
        assert s.name == name and s.friction_angle == SOIL_PRESETS[name]["friction_angle"]
