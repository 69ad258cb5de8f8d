"""Every output file kind of a run opens with the reader docs/io.md names, holds the fields
it lists, and timeseries.csv has its rows at the documented rate (k / timeseries_rate)
also when the MPM step is longer than the row interval."""

from __future__ import annotations

import json
import tomllib

import matplotlib.image
import meshio
import numpy as np
import pytest

import regolith_sim as rs
from regolith_sim.io.timeseries import TimeseriesWriter, column_kind, output_times, resample_rows
from regolith_sim.touchdown.run import run_case_file

from conftest import coarse_case  # noqa: E402

pv = pytest.importorskip("pyvista")

SOIL_FIELDS = {"velocity_mps", "displacement_m", "stress_Pa", "mean_stress_Pa", "deviatoric_stress_Pa",
               "plastic_strain", "material_id"}


def test_resampling_keeps_impulses_and_the_rows_land_on_the_rate():
    rate = 1000.0
    t = np.concatenate([[0.0], np.cumsum(np.full(8, 0.0036))])    # MPM steps of 3.6 ms, 1 ms rows
    w = TimeseriesWriter(4, rate=rate)
    force = np.array([0.0, 100.0, 900.0, 2500.0, 1800.0, 700.0, 200.0, 50.0, 0.0])
    for ti, f in zip(t, force):
        w.add_row({"time_s": ti, "body_z_m": 1.0 - 0.5 * ti, "leg1_pad_fz_N": f, "leg1_axial_compression_N": f / 2})
    rows = np.array(w.output_rows(), dtype=float)
    times = rows[:, 0]
    assert np.allclose(times[:-1], np.arange(times.size - 1) / rate) and times[-1] == pytest.approx(t[-1])
    assert times.size == 30                                          # 0 .. 28 ms, then 28.8 ms
    col = w.columns.index("leg1_pad_fz_N")
    impulse_in = float(np.sum(force[1:] * np.diff(t)))
    impulse_out = float(np.sum(rows[1:, col] * np.diff(times)))
    assert impulse_out == pytest.approx(impulse_in, rel=1e-12)       # measured: equal to round-off
    # a row inside one step has that step's mean; positions are interpolated
    assert rows[2, col] == pytest.approx(100.0, rel=1e-12) and rows[5, col] == pytest.approx(900.0, rel=1e-12)
    z = w.columns.index("body_z_m")
    assert np.allclose(rows[:, z], 1.0 - 0.5 * times)
    assert column_kind("leg3_secondary2_force_N") == "mean" and column_kind("leg2_primary_stroke_m") == "instant"
    # rows already on the grid (rigid ground) are written as they are
    grid = np.column_stack([output_times(0.01, rate), np.arange(11.0)])
    assert resample_rows(["time_s", "body_x_m"], grid, rate) is grid


@pytest.mark.slow
def test_every_output_file_opens_with_the_documented_reader(tmp_path):
    case = coarse_case(tmp_path, duration=0.05, frame_rate=100.0)      # 500 rows/s, MPM steps of ~3.6 ms
    out = tmp_path / "run"
    run_case_file(case, out, progress=False)
    # timeseries.csv: any CSV reader; rows at exactly k / 500
    ts = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    assert np.allclose(ts["time_s"], np.arange(26) / 500.0, atol=1e-12)
    steps = json.loads((out / "summary.json").read_text())["steps"]
    assert steps < 20                                                  # fewer steps than rows: resampled
    api = rs.read_timeseries(out / "timeseries.csv")
    assert api.dtype.names == ts.dtype.names and np.array_equal(api["time_s"], ts["time_s"])
    # summary.json, run.json: json; the resolved files: tomllib
    assert json.loads((out / "run.json").read_text())["status"] == "complete"
    for f in ("config.resolved.toml", "lander.resolved.toml", "terrain.resolved.toml"):
        doc = tomllib.loads((out / f).read_text())
        assert doc["kind"] in ("case", "lander", "terrain")
    # soil frames: meshio and VTK
    vtus = sorted((out / "vtk").glob("soil_*.vtu"))
    m = meshio.read(vtus[-1])
    assert set(m.point_data) == SOIL_FIELDS and m.points.shape == (27648, 3)
    assert set(pv.read(vtus[-1]).point_data) == SOIL_FIELDS
    # lander frames: VTK's PolyData reader (meshio reads no PolyData: the docs say so)
    vtp = pv.read(sorted((out / "vtk").glob("lander_*.vtp"))[-1])
    assert {"force_N", "stroke_m", "part", "leg"} <= set(vtp.cell_data)
    assert {"radius_m", "contact_pressure_Pa", "contact_shear_stress_Pa", "contact_traction_Pa"} <= set(vtp.point_data)
    strut = np.asarray(vtp.cell_data["part"]) == 1
    assert np.any(np.abs(np.asarray(vtp.cell_data["stroke_m"])[strut]) > 0)   # the struts have stroked
    with pytest.raises(meshio.ReadError):
        meshio.read(sorted((out / "vtk").glob("lander_*.vtp"))[-1])
    # the series: VTK's PVD reader
    for name in ("soil", "lander"):
        reader = pv.get_reader(out / "vtk" / f"{name}.pvd")
        assert len(reader.time_values) == len(vtus) and reader.time_values[0] == 0.0
    # plots: an image reader
    for png in ("pad_velocities.png", "axial_force.png", "bending_moment.png", "crater_profile.png"):
        img = matplotlib.image.imread(out / png)
        assert img.ndim == 3 and img.shape[0] > 200
