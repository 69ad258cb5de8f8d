"""The pure helpers of the localisation tables (tools/plot_localisation.py): the shear-wave
speed that sets the viscoplastic band width c_s τ, the variant labels and the merging of
result files (a later line of the same soil, variant and cell size wins)."""

from __future__ import annotations

import importlib.util
import json
import math
import sys

import pytest

from conftest import ROOT  # noqa: E402

_PATH = ROOT / "tools" / "plot_localisation.py"
_spec = importlib.util.spec_from_file_location("plot_localisation", _PATH)
pl = importlib.util.module_from_spec(_spec)
sys.modules["plot_localisation"] = pl
_spec.loader.exec_module(pl)


@pytest.mark.parametrize("soil, E, nu, rho", [("soil1", 180e3, 0.25, 1500.0), ("soil2", 55e3, 0.33, 1300.0)])
def test_shear_wave_speed_is_sqrt_g_over_rho_of_the_preset(soil, E, nu, rho):
    # soil 1: 6.93 m/s, soil 2: 3.99 m/s
    assert pl.shear_wave_speed(soil) == pytest.approx(math.sqrt(E / (2 * (1 + nu)) / rho), rel=1e-12)


def test_shear_wave_speed_takes_the_soil_keys_over_the_preset():
    assert pl.shear_wave_speed("soil2", {"youngs_modulus": 4 * 55.0}) == pytest.approx(
        2 * pl.shear_wave_speed("soil2"), rel=1e-12)


def test_variant_labels_and_relaxation_time():
    base = dict(soil="soil2", h=0.05, cfl=0.3)
    assert pl.variant(base) == pl.RATE_INDEPENDENT
    assert pl.variant(dict(base, block=0.6)) == pl.RATE_INDEPENDENT
    vp = dict(base, soil_keys={"relaxation_time": 0.01}, cfl=0.15)
    assert pl.variant(vp) == "relaxation_time = 0.01, CFL 0.15"
    assert pl.relaxation_time(vp) == 0.01 and pl.relaxation_time(base) == 0.0


def test_load_merges_files_and_the_last_line_wins(tmp_path):
    row = dict(soil="soil1", h=0.025, cfl=0.3, penetration_m=0.1)
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    a.write_text(json.dumps(row) + "\n" + json.dumps(dict(row, h=0.05)) + "\n")
    b.write_text(json.dumps(dict(row, penetration_m=0.2)) + "\n\n")
    g = pl.load([a, b])
    assert list(g) == [("soil1", pl.RATE_INDEPENDENT)]
    assert sorted(g[("soil1", pl.RATE_INDEPENDENT)]) == [0.025, 0.05]
    assert g[("soil1", pl.RATE_INDEPENDENT)][0.025]["penetration_m"] == 0.2
