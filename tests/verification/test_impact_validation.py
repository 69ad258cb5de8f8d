"""The impact-experiment comparison (regolith_sim.verification.impact_validation): the law
and the fits it uses, the cases of the test points, and (slow) one sphere drop and one
bearing push on the CPU at D/h = 4 against the numbers docs/impact_experiments.md reports."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from regolith_sim.verification import impact_validation as iv

P_FB1_COARSE = (20.55, 41.44)  # kPa at 2 and 5 cm, FB1 at D/h = 4 (measured)


@pytest.fixture(scope="module")
def data():
    return iv.load_experiments()


def test_the_law_gives_the_files_expectations(data):
    mat = data["materials"]["glass_beads_loose"]
    mu = math.tan(math.radians(mat["repose_angle_deg"]))
    for p in data["test_points"]:
        if "drop_height_m" not in p:
            continue
        proj = data["projectiles"][p["projectile"]]
        d = iv.uehara_depth(p["drop_height_m"], proj["density_kg_m3"], proj["diameter_m"], mat["bulk_density_kg_m3"], mu)
        assert d == pytest.approx(p["expected_penetration_m"], rel=2e-3), p["id"]  # file values: 4 digits
        # d = c/mu (rho_b/rho_g)^1/2 D^2/3 (h + d)^1/3 holds
        a = 0.14 / mu * math.sqrt(proj["density_kg_m3"] / mat["bulk_density_kg_m3"]) * proj["diameter_m"] ** (2 / 3)
        assert d == pytest.approx(a * (p["drop_height_m"] + d) ** (1 / 3), rel=1e-9)


def test_point_cases(data):
    c = iv.point_case("SD2", 8, data=data)
    assert c.impactor.shape == "sphere" and c.mass == pytest.approx(0.06693, rel=1e-3)
    assert c.impact_speed == pytest.approx(1.9809, rel=1e-4) and c.gravity == 9.81
    assert c.cell_size_for() == pytest.approx(0.0254 / 8) and c.block.symmetry == "quarter"
    assert c.block_size() == pytest.approx((0.2, 0.2, 0.12))
    assert c.contact.friction == pytest.approx(math.tan(math.radians(16.0)))
    assert c.soil_config.friction_angle == 24.0 and c.soil_config.cohesion == 0.0
    b = iv.point_case("SD5", 4, soil_overrides={"friction_angle": 22.0}, data=data)
    assert b.soil_config.friction_angle == 22.0 and b.contact.friction == pytest.approx(math.tan(math.radians(44 / 3)))
    assert b.block_size() == pytest.approx((0.12, 0.12, 0.06)) and b.mass == pytest.approx(0.006006, rel=1e-3)
    f = iv.point_case("FB3", 8, data=data)
    assert f.impactor.motion == "pushed" and f.diameter == 0.25 and f.impact_speed == 0.05
    assert f.impactor.push_depth == iv.BEARING_PUSH_DEPTH and f.block_size() == pytest.approx((1.0, 1.0, 1.0))
    assert f.soil_config.name == "soil1" and f.gravity == 1.62
    assert iv.point_case("FB3", 8, soil="soil2", data=data).soil_config.name == "soil2"
    assert iv.point_label("SD2", 5.657, "phi22") == "SD2_Dh5p657_phi22"
    with pytest.raises(ValueError, match="allowed"):
        iv.point_case("SD9", 8, data=data)


def test_fit_exponents_recovers_the_laws_exponents():
    d, rho, H = [], [], []
    for rb in (7800.0, 700.0):
        for h in (0.05, 0.2, 0.8):
            dd = iv.uehara_depth(h, rb, 0.0254, 1500.0, 0.45)
            d.append(dd)
            rho.append(rb)
            H.append(h + dd)
    f = iv.fit_exponents(d, rho, H)
    assert f["density_exponent"] == pytest.approx(0.5, abs=1e-9)
    assert f["drop_exponent"] == pytest.approx(1.0 / 3.0, abs=1e-9)
    assert iv.fit_exponents(d[:3], rho[:3], H[:3]) == pytest.approx({"drop_exponent": 1.0 / 3.0}, abs=1e-9)


def test_fit_force_law_recovers_d1_and_k():
    m, g, d1, k = 0.0669, 9.81, 0.02, 60.0

    def rhs(t, y):
        z, v = y
        return [v, g - v * v / d1 - k * z / m]

    stop = lambda t, y: y[1]  # noqa: E731
    stop.terminal = True
    sol = solve_ivp(rhs, (0.0, 1.0), [0.0, 2.0], events=stop, max_step=1e-4, rtol=1e-10, atol=1e-12)
    z, v = sol.y
    F = m * v * v / d1 + k * z
    fit = iv.fit_force_law({"penetration_m": z, "velocity_mps": v, "soil_force_N": F}, m, g)
    assert fit["d1_m"] == pytest.approx(d1, rel=1e-6) and fit["k_N_m"] == pytest.approx(k, rel=1e-6)
    assert fit["rel_rms"] < 1e-9


def _fake(pid, n, final, dirname, shape="sphere", **kw):
    d = {"inputs": {"shape": shape, "diameter_m": 0.0254, "mass_kg": 7800 * math.pi * 0.0254**3 / 6,
                    "drop_height_m": 0.2, "impact_speed_mps": 1.98, "cells_per_diameter": n, "cell_size_m": 0.0254 / n,
                    "soil": "glass_beads_loose",
                    "soil_resolved": {"friction_angle": 24.0, "density": 1500.0}},
         "final_penetration_m": final, "max_penetration_m": final, "stopping_time_s": 0.03,
         "stopping_time_ratio": 3.1, "peak_force_N": 10.0, "peak_force_CFC180_N": 8.0, "particles": 1,
         "wall_time_s": 1.0, "_dir": f"/x/{dirname}"}
    d.update(kw)
    return d


def test_rows_and_tables(data):
    rows = iv.sphere_rows([_fake("SD2", 8, 0.0192, "SD2_Dh8"), _fake("SD2", 8, 0.02, "SD2_Dh8_phi22")], data)
    assert rows[0].variant == "" and rows[1].variant == "phi22"
    assert rows[0].expected_m == pytest.approx(0.03842, rel=1e-3) and rows[0].error == pytest.approx(0.0192 / 0.03842 - 1,
                                                                                                     rel=1e-3)
    assert rows[0].expected_range_m == (0.03373, 0.04336) and rows[1].expected_range_m is None
    assert "| SD2 | chosen | 8 |" in iv.sphere_table(rows)
    b = _fake("FB1", 8, 0.06, "FB1_Dh8", shape="disc",
              bearing=[{"penetration_m": 0.02, "force_N": 700.0, "pressure_kPa": 22.3},
                       {"penetration_m": 0.05, "force_N": 1900.0, "pressure_kPa": 60.5}])
    b["inputs"].update(diameter_m=0.2, soil="soil1")
    br = iv.bearing_rows([b], data)
    assert [(r["point"], r["inside"]) for r in br] == [("FB1", True), ("FB2", False)]
    assert "| FB1 | soil1 | 0.2 | 8 |" in iv.bearing_table(br)


@pytest.mark.slow
def test_wood_sphere_drop_at_coarse_cells(tmp_path):
    """SD5 (wood sphere, 0.2 m) at D/h = 4: the model stops the sphere at 1.1 mm, a tenth of
    the law's 11.1 mm (docs/impact_experiments.md, "Results": the elastic stiffness of the
    loose surface layer), with a stopping-time ratio near Ambroso's 3."""
    r = iv.run_point("SD5", 4, tmp_path)
    assert r["final_penetration_m"] == pytest.approx(1.107e-3, rel=0.05)  # measured 1.107 mm
    assert r["stopping_time_s"] == pytest.approx(4.13e-3, rel=0.1)  # measured 4.13 ms
    assert r["contact_overflow"] == 0 and r["stopped"]


@pytest.mark.slow
def test_disc_bearing_push_at_coarse_cells(tmp_path):
    """FB1/FB2 (disc 0.20 m pushed into soil 1) at D/h = 4: the mean pressure at 2 and 5 cm,
    inside Surveyor 3's 20-60 kPa (docs/impact_experiments.md, "Results")."""
    r = iv.run_point("FB1", 4, tmp_path)
    p = {b["penetration_m"]: b["pressure_kPa"] for b in r["bearing"]}
    assert p[0.02] == pytest.approx(P_FB1_COARSE[0], rel=0.05)
    assert p[0.05] == pytest.approx(P_FB1_COARSE[1], rel=0.05)

