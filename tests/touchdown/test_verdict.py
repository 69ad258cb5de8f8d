"""The verdict at the end of a run: tipped over, stable (not tilting further, or tilting with
less energy than it takes to pass over the edge of the pads), open; settled when also at rest."""

from __future__ import annotations

import math

import numpy as np
import pytest

from regolith_sim.config.base import read_toml
from regolith_sim.config.case import parse_case
from regolith_sim.touchdown.placement import lander_model_for_case, placement_for_case
from regolith_sim.touchdown.recorder import SETTLE_WINDOW_S, Recorder
from regolith_sim.touchdown.run import headline

from conftest import CASES  # noqa: E402


@pytest.fixture(scope="module")
def recorder_parts():
    path = CASES / "examples" / "lunar_480kg_stability.toml"
    case = parse_case(read_toml(path), source=str(path))
    model = lander_model_for_case(case)
    return model, placement_for_case(case, model)


def recorder(parts, rate_deg_s: float, margin: float, height: float, speed: float = 0.0) -> Recorder:
    rec = Recorder(*parts)
    rec.tilt_history = [(t, 10.0 + rate_deg_s * t) for t in np.linspace(-SETTLE_WINDOW_S, 0.0, 11)]
    rec.final_margin, rec.final_com_height, rec.final_speed = margin, height, speed
    return rec


def test_tilt_energy_ratio_by_hand(recorder_parts):
    model, placement = recorder_parts
    rec = recorder(recorder_parts, 15.0, margin=0.5, height=1.9)
    assert rec.final_tilt_rate() == pytest.approx(15.0, rel=1e-9)
    # by hand: 1/2 (I_max + M R^2) w^2 over M g (R - H), R = hypot(1.9, 0.5)
    M, g = model.total_mass, 1.6
    R = math.hypot(1.9, 0.5)
    I = float(np.linalg.eigvalsh(model.body_inertia).max())
    w = math.radians(15.0)
    assert rec.tilt_energy_ratio() == pytest.approx(0.5 * (I + M * R * R) * w * w / (M * g * (R - 1.9)), rel=1e-9)
    assert 1.3 < rec.tilt_energy_ratio() < 1.5  # 1.38: 15 deg/s with 0.5 m of margin tips it
    assert not rec.stable and not rec.settled
    slow = recorder(recorder_parts, 10.0, margin=0.5, height=1.9)
    assert 0.55 < slow.tilt_energy_ratio() < 0.7 and slow.stable  # 0.62: 10 deg/s does not
    assert 0.35 < recorder(recorder_parts, 15.0, margin=1.0, height=1.9).tilt_energy_ratio() < 0.5  # 0.43


def test_stable_settled_and_open_verdicts(recorder_parts):
    righting = recorder(recorder_parts, -40.0, margin=0.1, height=1.9)
    assert righting.stable and righting.tilt_energy_ratio() == 0.0  # tilting back: no tilting energy counts
    sliding = recorder(recorder_parts, 0.5, margin=0.8, height=1.9, speed=0.3)
    assert sliding.stable and not sliding.settled
    leg = {"leg": 1, "max_axial_compression_N": 1.0e3, "max_abs_bending_moment_Nm": 0.0, "max_penetration_m": 0.01}
    base = {"case": "c", "mode": "rigid", "legs": [leg], "final_tilt_deg": 12.0}
    assert headline({**base, "stable": True, "settled": True}).endswith("stable (final tilt 12 deg)")
    assert "stable, still moving at 0.3 m/s at the end" in headline(
        {**base, "stable": True, "settled": False, "final_speed_mps": 0.3})
    assert "open: still tilting at 30 deg/s at the end, enough to tip over" in headline(
        {**base, "stable": False, "tipped": False, "final_tilt_rate_deg_s": 30.0})
    assert "TIPPED OVER" in headline({**base, "stable": False, "tipped": True})
