"""A touchdown on a loose boulder (cases/examples/boulder_free_rigid.toml): Leg 1's pad
comes down on the flank of a free 30 cm sphere and pushes it aside; the boulder's track is
in the time series and the summary, the energy closes; the same with a loose block (a
mesh); an MPM case refuses free boulders in one line."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
import warp as wp

from regolith_sim.cli import main as cli_main
from regolith_sim.config.case import load_case
from regolith_sim.io.timeseries import read_timeseries_csv
from regolith_sim.touchdown.rigid import run_rigid_case

from conftest import CASES, TERRAINS  # noqa: E402

wp.config.quiet = True


def short(case, duration: float):
    c = case.model_copy(update={"duration": duration})
    c._source, c._lander = case.source, case._lander
    return c


def test_pad_pushes_a_loose_boulder_aside(tmp_path):
    case = short(load_case(CASES / "examples" / "boulder_free_rigid.toml"), 0.15)
    res = run_rigid_case(case, out_dir=tmp_path, progress=False)
    s = json.loads((tmp_path / "summary.json").read_text())
    (b,) = s["free_boulders"]
    assert b["boulder"] == 0 and b["mass_kg"] == pytest.approx(38.17, abs=0.01)  # 2700 kg/m^3, 30 cm
    x0 = np.array(b["initial_position_m"])
    assert np.allclose(x0, [-1.3, 0.0, 0.15], atol=1e-5)  # resting on the ground (5.5 µm static sink)
    # pushed outward (-x) by Leg 1's pad: measured 0.0583 m (x = -1.358 at 0.12 s, -1.3543 at 0.15 s),
    # at up to 0.698 m/s, by up to 47.4 kN (sub-step peak)
    assert 0.052 < b["max_displacement_m"] < 0.064
    assert -1.36 < b["final_position_m"][0] < -1.35 and abs(b["final_position_m"][1]) < 1e-4
    assert 0.63 < b["max_speed_mps"] < 0.77 and 3e4 < b["max_pad_force_N"] < 6e4
    assert s["energy"]["closure_error_rel"] < 0.01  # measured 1.09e-3 (the whole 2 s run: 1.07e-3)
    ts = read_timeseries_csv(tmp_path / "timeseries.csv")
    bx = np.asarray(ts["boulder1_x_m"], float)
    assert bx[0] == pytest.approx(x0[0], abs=1e-7) and bx.min() == pytest.approx(b["final_position_m"][0], abs=5e-3)
    assert np.asarray(ts["boulder1_speed_mps"], float).max() <= b["max_speed_mps"] + 1e-6
    hits = np.flatnonzero(np.asarray(ts["leg1_penetration_m"], float) > 0.0)
    assert 0.004 < ts["time_s"][hits[0]] < 0.008  # Leg 1 touches the boulder first (measured 6 ms)
    assert res.summary["free_boulders"] == s["free_boulders"]


def test_mpm_case_refuses_a_free_boulder(tmp_path, capsys):
    (tmp_path / "boulder_30cm_free.toml").write_bytes((TERRAINS / "boulder_30cm_free.toml").read_bytes())
    c = tmp_path / "c.toml"
    c.write_text('kind = "case"\nname = "c"\nlander = "cel_study"\n[touchdown]\nvertical_speed = 2.0\n'
                 '[terrain]\nkind = "mpm"\nterrain = "boulder_30cm_free.toml"\nsoil = "soil3"\n')
    assert cli_main(["check", str(c)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "boulders[0].fixed: a free boulder moves on rigid ground only" in err[0] \
        and "allowed: fixed = true on MPM soil" in err[0], err


def test_pad_pushes_a_loose_mesh_boulder(tmp_path):
    """The example with the sphere replaced by a loose 0.30 x 0.30 x 0.20 m block (a
    closed STL, 48.6 kg of basalt) resting on the ground, its inner top edge 2 cm outboard
    of Leg 1's pad, which comes down on that edge: its mass properties from the mesh, its
    start on the ground, pushed aside and tipped, the energy closes."""
    trimesh.creation.box(extents=(0.3, 0.3, 0.2)).export(tmp_path / "block.stl")
    text = (TERRAINS / "boulder_30cm_free.toml").read_text().replace(
        'shape = "sphere"\ndiameter = 0.30            # m', 'shape = "mesh"\nfile = "block.stl"').replace(
        "position = [-1.3, 0.0]", "position = [-1.37, 0.0]")
    (tmp_path / "boulder_30cm_free.toml").write_text(text)
    src = (CASES / "examples" / "boulder_free_rigid.toml").read_text()
    (tmp_path / "c.toml").write_text(src.replace('terrain = "boulder_30cm_free"', 'terrain = "boulder_30cm_free.toml"'))
    case = short(load_case(tmp_path / "c.toml"), 0.15)
    res = run_rigid_case(case, out_dir=tmp_path / "out", progress=False)
    (b,) = res.summary["free_boulders"]
    assert b["mass_kg"] == pytest.approx(2700.0 * 0.3 * 0.3 * 0.2, rel=1e-6)
    assert np.allclose(b["initial_position_m"], [-1.37, 0.0, 0.1], atol=1e-6)  # its centre of mass, on the ground
    # pushed outward: it slides (decelerating at µ g) without tipping: measured 0.104 m by 0.15 s
    # (x = -1.4743), 0.893 m/s at most, 0.805 at 0.15 s, turned 2e-4 deg, by up to 46.2 kN
    assert 0.09 < b["max_displacement_m"] < 0.12 and -1.49 < b["final_position_m"][0] < -1.46
    assert 0.8 < b["max_speed_mps"] < 1.0 and b["final_rotation_deg"] < 0.01
    assert res.summary["energy"]["closure_error_rel"] < 0.01  # measured 8.2e-4
    ts = read_timeseries_csv(tmp_path / "out" / "timeseries.csv")
    assert np.isfinite(ts["boulder1_rotation_deg"]).all()
