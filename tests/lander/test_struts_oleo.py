"""Oleo-pneumatic strut: gas spring, orifice, Stribeck friction, bearing loads, drop tests."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import warp as wp

from conftest import ROOT

from regolith_sim.config.drop_test import load_drop_test, parse_drop_test
from regolith_sim.config.errors import ConfigError
from regolith_sim.config.loader import load_file
from regolith_sim.lander.drop_rig import run_drop_rigs
from regolith_sim.lander.strut_oleo import (
    bearing_forces_device,
    gas_spring_np,
    make_oleo_params,
    orifice_coefficient,
    stribeck_device,
    stribeck_np,
)
from regolith_sim.lander.strut_params import StrutParams
from regolith_sim.lander.struts import drive_strut, strut_eval
from regolith_sim.touchdown.drop_test import drop_metrics, drop_rig_for, run_drop_test
from regolith_sim.touchdown.rigid import run_rigid_case

wp.config.quiet = True

EX = ROOT / "cases" / "examples"
A, P0, V0, GAMMA, PATM = 1.061e-3, 0.85e6, 129.5e-6, 1.3, 101325.0


def strut(**kw):
    args = dict(orifice_area=2.33e-5, seal_friction=0.06, mu_static=0.306, mu_kinetic=0.204, bearing_spacing=0.1,
                axle_offset=0.1, axle_lever=0.15)
    args.update(kw)
    return make_oleo_params(0.3, A, P0, V0, **args)


def test_slow_push_follows_the_gas_spring_within_one_percent():
    p = strut()
    column = V0 / A
    s = np.linspace(0.0, 0.8 * column, 2001)  # compression ratio up to 5
    r = drive_strut(p, s, np.full_like(s, 1.0e-5))  # 1 % of the friction regularisation speed
    gas = A * (P0 * (V0 / (V0 - A * s)) ** GAMMA - PATM)  # polytropic law, written out
    dev = np.abs(r["force"] / gas - 1.0)
    assert dev.max() < 0.01  # measured 0.67 % (the friction left at 1 % of v0)
    # the stored energy is the integral of the gas force (closed form vs trapezoid)
    work = np.concatenate([[0.0], np.cumsum(0.5 * (gas[1:] + gas[:-1]) * np.diff(s))])
    np.testing.assert_allclose(r["elastic"][1:], work[1:], rtol=5e-4)  # measured 1.8e-4 (float32 law)
    # frictionless and without orifice flow, the same push gives the gas law to float32 precision
    q = strut(seal_friction=0.0, mu_static=0.0, mu_kinetic=0.0)
    r0 = drive_strut(q, s, np.zeros_like(s))
    np.testing.assert_allclose(r0["force"], gas, rtol=1e-5)  # measured 8e-7


def test_gas_spring_continues_linearly_beyond_its_limit():
    p = strut()
    o = p.oleo
    lim = o.gas_limit
    assert lim == pytest.approx(0.95 * V0 / A, rel=1e-6)
    f, e = gas_spring_np(o, np.array([lim - 1e-7, lim, lim + 1e-3]))
    assert np.all(np.isfinite(f)) and f[2] > f[1] > f[0]
    k = (f[2] - f[1]) / 1e-3
    assert k == pytest.approx(GAMMA * P0 * A**2 * V0**GAMMA / (V0 - A * lim) ** (GAMMA + 1), rel=1e-9)


def test_orifice_damping_is_quadratic_with_the_rebound_orifice_on_extension():
    p = strut(seal_friction=0.0, mu_static=0.0, mu_kinetic=0.0, orifice_area_rebound=1.0e-5)
    s = np.full(5, 0.02)
    v = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
    r = drive_strut(p, s, v)
    fa = gas_spring_np(p.oleo, 0.02)[0]
    kc = orifice_coefficient(860.0, A, 2.33e-5, 0.8)
    kr = orifice_coefficient(860.0, A, 1.0e-5, 0.8)
    expect = fa + np.where(v >= 0.0, kc, kr) * v * np.abs(v)
    np.testing.assert_allclose(r["force"], expect, rtol=1e-5)


def test_stribeck_law_continuous_linear_below_v0_tends_to_coulomb():
    fs, fc, vs, v0 = 300.0, 200.0, 0.01, 1.0e-3
    v = np.concatenate([np.linspace(-0.2, 0.2, 40001), [v0, -v0, v0 * (1 - 1e-6), 10.0, -10.0]])
    f = stribeck_device(fs, fc, v, vs, 2.0, v0)
    np.testing.assert_allclose(f, stribeck_np(fs, fc, v, vs, 2.0, v0), rtol=2e-6, atol=1e-4)
    low = np.abs(v) < v0
    np.testing.assert_allclose(f[low], fs * v[low] / v0, rtol=1e-6, atol=1e-9)
    # continuous: no jump larger than the steepest slope (F_S / v0) times the grid step
    grid = f[:40001]
    dv = 0.4 / 40000
    assert np.max(np.abs(np.diff(grid))) <= fs / v0 * dv * 1.0001
    assert stribeck_device(fs, fc, [v0 - 1e-9, v0 + 1e-9], vs, 2.0, v0) == pytest.approx([fs, fs], rel=1e-5)
    # high speed: the Coulomb level, odd in v
    assert f[-2] == pytest.approx(fc, rel=1e-7) and f[-1] == pytest.approx(-fc, rel=1e-7)
    assert stribeck_np(fs, fc, 3 * vs, vs, 2.0, v0) == pytest.approx(fc + 100.0 * math.exp(-((3 * vs - v0) / vs) ** 2))


def test_bearing_normal_forces_balance_the_bending():
    p = strut(axle_offset=0.0)
    lb0, la0 = 0.1, 0.15
    s = np.array([0.0, 0.02, 0.05])
    nu, nl = bearing_forces_device(p, s, 0.0, 1000.0)
    lb, la = lb0 + s, la0 - s
    np.testing.assert_allclose(nu, 1000.0 * la / lb, rtol=1e-6)
    np.testing.assert_allclose(nl - nu, 1000.0, rtol=1e-6)  # lateral equilibrium of the sliding tube
    np.testing.assert_allclose(nu * lb, 1000.0 * la, rtol=1e-6)  # moments about the lower bearing
    # an axle offset e: the couple F_axial e carried by the bearing pair
    q = strut(axle_offset=0.1, axle_lever=0.0)
    nu, nl = bearing_forces_device(q, s, 2000.0, 0.0)
    np.testing.assert_allclose(nu, 2000.0 * 0.1 / (lb0 + s), rtol=1e-6)
    np.testing.assert_allclose(nl, nu, rtol=1e-6)


@wp.kernel
def _eval_kernel(p: wp.array(dtype=StrutParams), f_lat: float, out: wp.array(dtype=float)):
    f1, fs1, a1, b1, w1, e1 = strut_eval(p[0], 0.02, 0.5, 0.0, 0.0, 0.0)
    f2, fs2, a2, b2, w2, e2 = strut_eval(p[0], 0.02, 0.5, 0.0, 0.0, f_lat)
    out[0] = f1
    out[1] = f2
    out[2] = fs2


def test_lateral_force_adds_bearing_friction_in_strut_eval():
    p = strut(axle_offset=0.0)
    out = wp.zeros(3, dtype=float)
    wp.launch(_eval_kernel, dim=1, inputs=[wp.array([p], dtype=StrutParams), 500.0, out])
    f1, f2, fs2 = out.numpy()
    # 500 N across the axis: N_u + N_l = 500 (2 L_a + l_b) / l_b at s = 0.02, kinetic level at 0.5 m/s
    lb, la = 0.12, 0.13
    assert f2 - f1 == pytest.approx(0.204 * 500.0 * (2 * la + lb) / lb, rel=1e-5)
    assert fs2 == pytest.approx(gas_spring_np(p.oleo, 0.02)[0], rel=1e-6)


@pytest.fixture(scope="module")
def drops():
    cfgs = [load_drop_test(EX / f"oleo_drop_{n}.toml") for n in ("lc1", "lc2", "spinup")]
    res = run_drop_rigs([drop_rig_for(c) for c in cfgs], 0.5, dt=1e-6, output_interval=1e-4)
    return cfgs, [drop_metrics(*res.rig(k)) for k in range(3)], res


def test_drop_test_energy_closure(drops):
    _, m, res = drops
    for k in range(3):
        assert m[k]["closure_error_rel"] < 1e-3  # measured 2.3e-4, 2.3e-4, 2.3e-4 (spin-up: 970 J put in)
        s, _ = res.rig(k)
        budget = (s["energy_kinetic_J"] + s["energy_potential_J"] + s["energy_strut_elastic_J"]
                  + s["energy_tyre_elastic_J"] + s["work_oil_J"] + s["work_seal_J"] + s["work_bearing_J"]
                  + s["work_tyre_damping_J"] + s["work_ground_friction_J"] - s["work_external_J"])
        np.testing.assert_allclose(budget - budget[0], s["energy_error_J"], atol=2e-3)


def test_lc1_case_reproduces_its_calibration_targets(drops):
    cfgs, m, _ = drops
    ref = cfgs[0].reference
    # the case file holds the calibration (tools/calibrate_oleo_drop.py) to 4 digits: measured <= 0.01 %
    assert m[0]["max_ground_fz_N"] == pytest.approx(ref.ground_fz_N, rel=1e-3)
    assert m[0]["max_stroke_m"] == pytest.approx(ref.stroke_m, rel=1e-3)
    assert m[0]["max_sprung_disp_m"] == pytest.approx(ref.sprung_disp_m, rel=1e-3)
    assert m[0]["max_unsprung_disp_m"] == pytest.approx(ref.unsprung_disp_m, rel=1e-3)
    assert m[0]["friction_share"] == pytest.approx(ref.friction_share, rel=1e-3)
    assert m[0]["efficiency"] == pytest.approx(0.910, abs=0.001)  # measured 0.9101


def test_lc2_predicted_from_the_lc1_calibration(drops):
    """LC-2 with LC-1's strut and tyre: the errors reported in docs/landers.md."""
    cfgs, m, _ = drops
    ref = cfgs[1].reference
    err = {k: m[1][mk] / getattr(ref, k) - 1.0 for k, mk in (("ground_fz_N", "max_ground_fz_N"),
                                                              ("stroke_m", "max_stroke_m"),
                                                              ("sprung_disp_m", "max_sprung_disp_m"),
                                                              ("unsprung_disp_m", "max_unsprung_disp_m"))}
    assert err["ground_fz_N"] == pytest.approx(0.00285, abs=0.001)  # measured +0.29 %
    assert err["stroke_m"] == pytest.approx(0.02445, abs=0.001)  # +2.45 %
    assert err["sprung_disp_m"] == pytest.approx(0.0778, abs=0.001)  # +7.8 %
    assert err["unsprung_disp_m"] == pytest.approx(0.2942, abs=0.002)  # +29.4 % (tyre stiffens above LC-1's load)
    assert abs(err["ground_fz_N"]) < 0.10 and abs(err["stroke_m"]) < 0.10
    assert m[1]["friction_share"] == pytest.approx(0.3268, abs=0.001)  # published 0.3576
    assert m[1]["efficiency"] == pytest.approx(0.8932, abs=0.001)


def test_spin_up_drag_binds_the_strut_and_the_wheel_ends_rolling(drops):
    cfgs, m, res = drops
    s, pk = res.rig(2)
    R, vf = cfgs[2].tyre.radius, cfgs[2].ground.forward_speed
    assert s["wheel_speed_radps"][-1] == pytest.approx(vf / R, rel=1e-4)
    # the drag never exceeds mu_w times the vertical force
    assert np.all(np.abs(s["ground_fx_N"]) <= cfgs[2].ground.friction * s["ground_fz_N"] * (1 + 1e-5) + 1e-3)
    # energy: a belt at constant speed spinning up a wheel puts in twice the wheel's final kinetic energy
    ke_w = 0.5 * cfgs[2].tyre.wheel_inertia * (vf / R) ** 2
    assert s["work_ground_friction_J"][-1] == pytest.approx(ke_w, rel=0.01)
    assert m[2]["max_abs_ground_fx_N"] > 2000.0  # measured 2612 N
    # the drag loads the bearings: the strut binds (shorter stroke, higher peak force than the plain drop)
    assert m[2]["max_stroke_m"] < 0.8 * m[0]["max_stroke_m"]
    assert m[2]["max_ground_fz_N"] > 1.4 * m[0]["max_ground_fz_N"]  # measured 4353 N vs 2770 N


def test_time_step_converged():
    cfg = load_drop_test(EX / "oleo_drop_lc2.toml")
    rig = drop_rig_for(cfg)
    a = run_drop_rigs([rig], 0.2, dt=1e-6)
    b = run_drop_rigs([rig], 0.2, dt=5e-7)
    for key in ("max_ground_fz_N", "max_stroke_m", "max_sprung_disp_m"):
        assert b.peaks[key][0] == pytest.approx(a.peaks[key][0], rel=5e-4)  # measured <= 1.8e-4


def test_run_drop_test_writes_outputs(tmp_path):
    s = run_drop_test(EX / "oleo_drop_lc1.toml", tmp_path)
    for f in ("timeseries.csv", "summary.json", "config.resolved.toml", "drop_test_history.png",
              "drop_test_force_stroke.png"):
        assert (tmp_path / f).is_file(), f
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["mode"] == "drop_test" and saved["comparison"]["stroke_m"]["reference"] == 0.03788
    assert saved["max_ground_fz_N"] == pytest.approx(s["max_ground_fz_N"])
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time_s" and "ground_fz_N" in header and "work_bearing_J" in header


@pytest.mark.parametrize("change, field", [
    ({"strut": {"mu_kinetic": 0.5, "mu_static": 0.3}}, "strut"),
    ({"strut": {"piston_area": None}}, "strut"),
    ({"strut": {"polytropic": 0.9}}, "strut.polytropic"),
    ({"tyre": {"coefficients": [-1.0]}}, "tyre"),
    ({"drop": {"velocity": -1.0}}, "drop.velocity"),
    ({"integrator": {"dt": 0.01}}, "integrator.dt"),
])
def test_bad_drop_test_input_is_one_line_naming_the_field(change, field):
    from regolith_sim.config.base import read_toml

    doc = read_toml(EX / "oleo_drop_lc1.toml")
    for table, kv in change.items():
        for k, v in kv.items():
            if v is None:
                doc[table].pop(k)
            else:
                doc[table][k] = v
    with pytest.raises(ConfigError) as info:
        parse_drop_test(doc, source="x.toml")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("x.toml: ")
    assert (info.value.field or "").startswith(field) or msg.startswith(f"x.toml: {field}"), msg


def test_drop_test_is_a_kind_of_input_file():
    assert type(load_file(EX / "oleo_drop_lc2.toml")).__name__ == "DropTestConfig"


def test_oleo_primary_struts_on_a_four_legged_lander():
    """The law in a lander file: lunar_480kg with oleo primary struts, 3.5 m/s + 1.8 m/s downhill."""
    from regolith_sim.config.base import read_toml
    from regolith_sim.config.case import parse_case
    from regolith_sim.config.lander import parse_lander

    d = read_toml(ROOT / "cases" / "landers" / "lunar_480kg.toml")
    d["leg"]["primary"] = {"law": "oleo", "outer_diameter": 0.06, "wall": 0.003, "youngs_modulus": 70e9,
                           "oleo": {"piston_diameter": 0.06, "gas_pressure": 0.4e6, "gas_volume": 1.2e-3,
                                    "orifice_diameter": 0.008, "seal_friction": 0.06, "mu_static": 0.15,
                                    "mu_kinetic": 0.1, "bearing_spacing": 0.15}}
    lander = parse_lander(d, source="oleo_lander.toml")
    c = read_toml(EX / "lunar_480kg_stability.toml")
    c["duration"] = 0.5
    case = parse_case(c, source=str(EX / "lunar_480kg_stability.toml")).with_lander(lander)
    s = run_rigid_case(case, progress=False).summary
    assert s["energy"]["closure_error_rel"] < 1e-3  # measured 5.0e-4
    strokes = [leg["max_stroke_m"] for leg in s["legs"]]
    assert all(0.02 < x < 0.2 for x in strokes)  # measured 30 / 50 / 92 / 50 mm (downhill leg 3 most)
    assert strokes[2] == max(strokes)
    assert s["energy"]["strut_damping_J"] > 0.5 * s["energy"]["initial_kinetic_J"]  # orifice + friction: measured 0.57
    with pytest.raises(ConfigError):
        bad = dict(d)
        bad["leg"] = dict(d["leg"])
        bad["leg"]["primary"] = {"law": "oleo"}
        parse_lander(bad, source="x.toml")


def _oleo_lander_run(mu_kinetic, horizontal_speed, knee_to_pad=0.0, vertical_primary=False, duration=0.3):
    """lunar_480kg_oleo (3.5 m/s down, ``horizontal_speed`` downhill on flat rigid ground,
    friction 0.4) with the bearings' ``mu_kinetic`` (``mu_static = 1.5 mu_kinetic``); with
    ``knee_to_pad`` > 0 the secondaries meet the primary at a knee above the pad (the
    cylinder's lower bearing at the knee: ``axle_lever = knee_to_pad``); ``vertical_primary``
    puts the upper hard point above the pad (a vertical primary axis)."""
    from regolith_sim.config.base import read_toml
    from regolith_sim.config.case import parse_case
    from regolith_sim.config.lander import parse_lander

    d = read_toml(ROOT / "cases" / "landers" / "lunar_480kg_oleo.toml")
    d["leg"]["primary"]["oleo"].update(mu_static=1.5 * mu_kinetic, mu_kinetic=mu_kinetic)
    if knee_to_pad > 0.0:
        d["leg"].update(knee_to_pad=knee_to_pad, knee_mass=3.0)
        d["leg"]["upper"] = {"law": "elastic", "outer_diameter": 0.06, "wall": 0.003, "youngs_modulus": 70e9}
        d["leg"]["primary"]["oleo"]["axle_lever"] = knee_to_pad
    if vertical_primary:
        d["leg"]["hard_primary"] = [d["leg"]["pad_pivot"][0], 0.0, d["leg"]["hard_primary"][2]]
    c = read_toml(EX / "lunar_480kg_stability.toml")
    c["duration"] = duration
    c["touchdown"]["horizontal_speed"] = horizontal_speed
    case = parse_case(c, source=str(EX / "lunar_480kg_stability.toml")).with_lander(
        parse_lander(d, source="oleo_lander.toml"))
    s = run_rigid_case(case, progress=False).summary
    e = s["energy"]
    assert e["closure_error_rel"] < 1e-3  # measured 2.2e-4 to 5.0e-4
    primary = [next(m for m in leg["struts"] if m["name"] == "primary") for leg in s["legs"]]
    return (np.array([m["max_stroke_m"] for m in primary]), np.array([m["absorbed_energy_J"] for m in primary]),
            e["strut_damping_J"], e)


@pytest.mark.slow
def test_bearing_friction_of_the_primary_strut_in_the_lander():
    """The primary's bearings load from the strut's bending (a knee above the pad) and not
    in a two-force primary (secondaries at the pad) or along a vertical axis."""
    # knee 0.5 m above the pad, 3.5 m/s + 1.8 m/s: the pad's force across the inclined axis
    # loads the bearings; the friction stiffens the strut (shorter strokes, higher mean force)
    s0, w0, d0, _ = _oleo_lander_run(0.0, 1.8, knee_to_pad=0.5)
    s1, w1, d1, _ = _oleo_lander_run(0.1, 1.8, knee_to_pad=0.5)
    assert np.all(s1 < 0.9 * s0)  # measured 22.8/35.9/64.0/35.9 mm against 29.4/43.3/76.7/43.3 mm
    assert d1 > d0  # measured 3141.0 J against 3120.5 J (+0.7 %): the struts take most of the energy either way
    assert w1.sum() / s1.sum() > 1.15 * (w0.sum() / s0.sum())  # primaries' J per m of stroke: measured +22 %
    # vertical, symmetric touchdown with the same inclined primaries (16 deg from the vertical):
    # the normal force has a component across the axis, so the bearings still act
    v0, _, dv0, _ = _oleo_lander_run(0.0, 0.0, knee_to_pad=0.5)
    v1, _, dv1, _ = _oleo_lander_run(0.1, 0.0, knee_to_pad=0.5)
    assert np.all(v1 < 0.95 * v0)  # measured 41.5 mm against 45.3 mm, all legs alike
    assert np.ptp(v1) < 1e-4
    assert dv1 == pytest.approx(dv0, rel=2e-3)  # measured 2946.4 J against 2947.2 J (energy ends in the struts)
    # vertical primaries, vertical touchdown: the force across the axis is only the pads'
    # ground friction (peak 135 N against 14 kN with the inclined axis; knee bending moment
    # 55 N m against 5970 N m), and the bearing friction's effect shrinks in proportion
    z0, _, dz0, _ = _oleo_lander_run(0.0, 0.0, knee_to_pad=0.5, vertical_primary=True)
    z1, _, dz1, _ = _oleo_lander_run(0.1, 0.0, knee_to_pad=0.5, vertical_primary=True)
    assert np.all(1.0 - z1 / z0 < 0.03 * (1.0 - v1 / v0))  # measured 0.12 % against 8.4 % shorter
    assert dz1 == pytest.approx(dz0, rel=1e-3)
    # secondaries at the pad (lunar_480kg_oleo as it is): a two-force primary, the bearing
    # coefficients have no effect at all
    p0, _, dp0, _ = _oleo_lander_run(0.0, 1.8)
    p1, _, dp1, _ = _oleo_lander_run(0.1, 1.8)
    np.testing.assert_array_equal(p1, p0)  # measured 30.3/50.3/92.2/50.3 mm, 2068.3 J both
    assert dp1 == dp0


def test_oleo_lander_on_mpm_soil_at_coarse_cells(tmp_path):
    """cases/examples/oleo_lander_mpm.toml at 0.2 m cells (not converged), its first 0.1 s."""
    from regolith_sim.touchdown.run import run_case_file

    s = run_case_file(EX / "oleo_lander_mpm.toml", tmp_path / "run", resolution="coarse", progress=False,
                      frame_rate=0.0, duration=0.1)
    assert s["status"] == "complete" and s["inputs"]["cell_size_m"] == pytest.approx(0.2)
    e = s["energy"]
    assert e["closure_error_rel"] < 0.01  # measured 1.4e-4
    strokes = [leg["max_stroke_m"] for leg in s["legs"]]
    assert all(0.04 < x < 0.12 for x in strokes)  # measured 69.9 / 78.1 / 84.7 / 78.1 mm (soil 3, still compressing)
    assert e["strut_damping_J"] > 0.4 * e["initial_kinetic_J"]  # measured 1563 J of 3180 J
