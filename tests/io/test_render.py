"""Off-screen pictures of runs (regolith_sim.io.render, ``regolith render``, the contact sheet).

The pictures need pyvista (extra ``viz``) and an off-screen OpenGL; where either is
missing those tests are skipped with the reason (``-ra`` prints it). The checks of the
command's arguments need neither.
"""

from __future__ import annotations

import colorsys
import json
import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

from regolith_sim.cli import main
from regolith_sim.io import render
from regolith_sim.io.vtk import FrameSeries, lander_polydata
from regolith_sim.lander.footpad_mesh import footpad_mesh

PADS = [(1.2, 0.0), (0.0, 1.2), (-1.2, 0.0), (0.0, -1.2)]


def _write_run(run: Path, times=(0.0, 0.05, 0.1), case: str = "synthetic", inputs: dict | None = None) -> Path:
    """A run folder with soil and lander frames like an MPM run's: a 4 m x 4 m x 0.6 m
    lattice (spacing 0.1 m) whose surface is pushed down under four footpads by up to
    30 mm x t / t_end, and a four-legged lander standing on them."""
    dp = 0.1
    i, j, k = np.meshgrid(np.arange(40), np.arange(40), np.arange(6), indexing="ij")
    x0 = np.column_stack([-2.0 + (i.ravel() + 0.5) * dp, -2.0 + (j.ravel() + 0.5) * dp, -(k.ravel() + 0.5) * dp])
    soil, lander = FrameSeries(run / "vtk", "soil"), FrameSeries(run / "vtk", "lander")
    pad = footpad_mesh()
    for t in times:
        sink = np.zeros(len(x0))
        for px, py in PADS:
            r2 = (x0[:, 0] - px) ** 2 + (x0[:, 1] - py) ** 2
            sink += 0.03 * (t / max(times)) * np.exp(-r2 / 0.04) * np.exp(x0[:, 2] / 0.3)
        u = np.zeros_like(x0)
        u[:, 2] = -sink
        x = x0 + u
        soil.particles(t, x, {"displacement_m": u, "velocity_mps": u / 0.05, "plastic_strain": 10 * sink,
                              "mean_stress_Pa": -1600.0 * 1.62 * x[:, 2] + 1e5 * sink})
        z_pad = -0.03 * t / max(times)
        struts = [[[0.6 * px / 1.2, 0.6 * py / 1.2, 0.8], [px, py, z_pad + 0.05]] for px, py in PADS]
        lander.polydata(t, lander_polydata(body_position=(0.0, 0.0, 0.8 + z_pad), body_radius=0.6,
                                           body_height=0.58, strut_points=struts, strut_radius=0.04,
                                           strut_leg=[1, 2, 3, 4],
                                           pad_positions=[[px, py, z_pad] for px, py in PADS], pad_mesh=pad))
    (run / "summary.json").write_text(json.dumps({"case": case, "mode": "mpm", "inputs": inputs or {
        "cell_size_m": 0.2, "particles": len(x0), "soil": "soil3", "slope_deg": 0.0, "vertical_speed": 2.0,
        "horizontal_speed": 0.0}}))
    return run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return _write_run(tmp_path_factory.mktemp("render") / "run")


@pytest.fixture(scope="module")
def offscreen():
    try:
        return render.offscreen_backend()
    except render.RenderUnavailable as exc:
        pytest.skip(f"off-screen rendering unavailable: {exc}")


def _lander_pixels(img: np.ndarray) -> float:
    """Fraction of pixels of the body's hue (orange, shaded): hue 15..40 deg, saturated."""
    rgb = img.reshape(-1, 3).astype(np.float64) / 255.0
    hsv = np.array([colorsys.rgb_to_hsv(*p) for p in rgb[:: 7]])
    return float(np.mean((hsv[:, 0] * 360 > 15) & (hsv[:, 0] * 360 < 40) & (hsv[:, 1] > 0.6) & (hsv[:, 2] > 0.25)))


def _soil_pixels(img: np.ndarray) -> float:
    """Fraction of pixels of the soil's colour map (viridis: hue 50..300 deg, saturated)."""
    rgb = img.reshape(-1, 3).astype(np.float64) / 255.0
    hsv = np.array([colorsys.rgb_to_hsv(*p) for p in rgb[:: 7]])
    return float(np.mean((hsv[:, 0] * 360 > 50) & (hsv[:, 0] * 360 < 300) & (hsv[:, 1] > 0.4)))


def test_the_body_colour_is_not_in_the_soil_colour_map():
    """The test of the pictures tells the lander from the soil by hue: viridis has no orange."""
    from matplotlib import colormaps

    rgb = colormaps["viridis"](np.linspace(0, 1, 256))[:, :3]
    hues = np.array([colorsys.rgb_to_hsv(*c)[0] * 360 for c in rgb])
    assert hues.min() > 50.0  # measured 53.8 (the yellow end)
    assert 15.0 < colorsys.rgb_to_hsv(*render.LANDER_COLORS["body"])[0] * 360 < 40.0  # 28.3


@pytest.mark.parametrize("camera", ["iso", pytest.param("top", marks=pytest.mark.slow),
                                    pytest.param("side", marks=pytest.mark.slow),
                                    pytest.param("pad1", marks=pytest.mark.slow)])
def test_picture_shows_soil_and_lander(run_dir, offscreen, camera, tmp_path):
    png = tmp_path / f"{camera}.png"
    img = render.render_frame(run_dir, 2, png, camera=camera)
    assert img.shape == (720 + 96, 1280 + 224, 3)
    assert png.stat().st_size > 20_000
    from matplotlib.image import imread

    back = (imread(png)[:, :, :3] * 255).round().astype(np.uint8)
    np.testing.assert_array_equal(back, img)
    scene = img[56:56 + 720, :1280]
    assert scene.std() > 25.0  # not blank (measured 50 to 80)
    # the lander's body colour and the soil's colours are both there (measured: body 2 to 8 %,
    # soil 30 to 75 % of the scene; the pad close-up shows a leg without the body)
    if camera != "pad1":
        assert _lander_pixels(scene) > 0.01
    assert _soil_pixels(scene) > 0.2


@pytest.mark.slow
def test_fields_and_colour_range(run_dir, offscreen):
    frames = render.run_frames(run_dir)
    lo, hi = render.field_range(frames, [2], "displacement")
    # mm: the largest sink of the synthetic dent, at the top particles (z = -0.05 m) of the
    # columns nearest a pad centre (0.05 m off in x and y)
    assert (lo, hi) == pytest.approx((0.0, 30.0 * np.exp(-0.005 / 0.04) * np.exp(-0.05 / 0.3)), rel=1e-6)
    a = render.render_scene(frames, 2, field="plastic_strain", camera="side").image
    b = render.render_scene(frames, 2, field="plastic_strain", camera="side", clim=(0.0, 100.0)).image
    assert np.abs(a.astype(int) - b.astype(int)).mean() > 1.0  # the colour range is applied
    assert render.render_scene(frames, 2, camera="top").px_per_m == pytest.approx(720 / (2 * 1.55), rel=1e-6)


@pytest.mark.slow
def test_cli_render_writes_the_pictures_and_a_movie(run_dir, offscreen, tmp_path, capsys):
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v2 as imageio

    out = tmp_path / "pics"
    movie = tmp_path / "m.mp4"
    rc = main(["render", str(run_dir), "--times", "0,0.1", "--field", "velocity", "--camera", "side",
               "--out", str(out), "--movie", str(movie), "--fps", "5"])
    assert rc == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(out / "velocity_side_t0.000s.png"), str(out / "velocity_side_t0.100s.png"), str(movie)]
    with imageio.get_reader(movie) as r:
        got = [f for f in r]
    assert len(got) == 3 and got[0].shape == (816, 1504, 3)
    assert not list(tmp_path.glob(".*tmp*"))  # the temporary movie file was renamed


@pytest.mark.slow
def test_contact_sheet_labels_each_case(tmp_path, offscreen, caplog):
    root = tmp_path / "matrix"
    _write_run(root / "case_01", case="case_01")
    _write_run(root / "case_02", times=(0.0, 0.2), case="case_02",
               inputs={"soil": "soil1", "slope_deg": 5.0, "vertical_speed": 3.0, "horizontal_speed": 0.5})
    (root / "case_03").mkdir()  # a rigid-ground case: a summary, no frames
    (root / "case_03" / "summary.json").write_text(json.dumps({"case": "case_03", "inputs": {}}))
    assert render._case_label(root / "case_02") == ("case_02", "soil1, α = 5°, v_v = 3 m/s, v_h = 0.5 m/s")
    png = render.contact_sheet(root)
    assert png == root / "contact_sheet.png"
    from matplotlib.image import imread

    img = imread(png)
    assert img.shape[1] > 600 and img[:, :, :3].std() > 0.1
    assert render.contact_sheet(tmp_path / "matrix" / "case_03") is None  # nothing to show
    with caplog.at_level(logging.WARNING, logger="regolith_sim"):
        assert render.report_contact_sheet(tmp_path / "matrix" / "case_03") is None
    assert [r.getMessage() for r in caplog.records] == ["contact sheet not made: no case has soil frames"]


@pytest.mark.parametrize("args, message", [
    (["--field", "stress"], "error: --field: 'stress' is not a field (allowed: displacement, plastic_strain, "
                            "pressure, velocity)"),
    (["--camera", "front"], "error: --camera: 'front' is not a camera"),
    (["--camera", "pad7"], "error: --camera: 'pad7': no such pad (allowed: pad1 .. pad4)"),
    (["--time", "0.5"], "error: --time: 0.5 s is outside the frames of the run (allowed: 0 .. 0.1 s)"),
    (["--time", "soon"], "error: --time: 'soon': expected one time in seconds"),
    (["--times", "0,x"], "error: --times: '0,x': expected seconds, comma-separated"),
    (["--time", "0", "--times", "0.1"], "error: --time: give either --time or --times, not both"),
    (["--movie", "m.avi"], "error: --movie: m.avi: unknown movie format (allowed: .mp4, .gif)"),
    (["--fps", "-1"], "error: --fps: -1 frames/s out of range (allowed: 0 < fps <= 120)"),
])
def test_cli_bad_values_are_one_line_errors(run_dir, args, message, capsys):
    assert main(["render", str(run_dir), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1


def test_cli_without_frames_or_folder(tmp_path, capsys):
    assert main(["render", str(tmp_path / "none")]) == 2
    assert capsys.readouterr().err == f"error: {tmp_path / 'none'}: no such run folder\n"
    assert main(["render", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {tmp_path / 'vtk' / 'soil.pvd'}: no soil frames") and err.count("\n") == 1


def test_cli_without_pyvista_says_how_to_get_it(run_dir, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "pyvista", None)  # import pyvista raises ImportError
    monkeypatch.setattr(render, "_backend", None)
    assert main(["render", str(run_dir)]) == 4
    err = capsys.readouterr().err
    assert err == ("error: cannot render: pyvista is not installed; pictures of runs need the viz extra: "
                   "pip install 'regolith_sim[viz]'\n")


def test_without_opengl_the_error_is_one_line(run_dir, monkeypatch, capsys):
    """Where no render window can be made, VTK's attempt can crash the process (OSMesa
    without libOSMesa: a segmentation fault): the probe runs in a child process, here one
    that aborts, and the command ends in one line naming what was tried."""
    pytest.importorskip("pyvista")
    monkeypatch.setattr(render, "_backend", None)
    monkeypatch.setattr(render, "_PROBE", "import os; os.abort()")
    monkeypatch.delenv("VTK_DEFAULT_OPENGL_WINDOW", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["render", str(run_dir), "--out", "/nonexistent/never"]) == 4
    err = capsys.readouterr().err
    assert err.startswith("error: cannot render: no OpenGL for off-screen rendering (VTK tried vtkEGLRenderWindow, "
                          "vtkOSOpenGLRenderWindow): install Mesa's EGL") and err.count("\n") == 1
    monkeypatch.setattr(render, "_backend", None)


@pytest.mark.slow
def test_a_coarse_run_renders(tmp_path, offscreen):
    """End to end: ``regolith run`` of case 7 at the coarse resolution for 0.1 s writes
    the crater profile beside the other plots, and ``regolith render`` draws its last
    frame with the lander in view."""
    out = tmp_path / "r7"
    subprocess.run([sys.executable, "-m", "regolith_sim.cli", "run", str(ROOT / "cases/paper/case_07.toml"),
                    "--resolution", "coarse", "--duration", "0.1", "--frame-rate", "20", "--out", str(out),
                    "--no-progress"], check=True, cwd=ROOT, capture_output=True)
    assert (out / "crater_profile.png").stat().st_size > 20_000
    res = subprocess.run([sys.executable, "-m", "regolith_sim.cli", "render", str(out)], cwd=ROOT,
                         capture_output=True, text=True, check=True)
    png = Path(res.stdout.split()[-1])
    assert png == out / "render" / "displacement_iso_t0.100s.png"
    from matplotlib.image import imread

    scene = (imread(png)[56:56 + 720, :1280, :3] * 255).astype(np.uint8)
    assert scene.std() > 25.0 and _lander_pixels(scene) > 0.01 and _soil_pixels(scene) > 0.2


@pytest.mark.slow
def test_matrix_report_adds_the_contact_sheet(tmp_path, offscreen, capsys):
    """``regolith matrix --report`` of two coarse MPM cases (0.06 s each) writes
    contact_sheet.png beside the report."""
    p = tmp_path / "mini.toml"
    p.write_text(
        'kind = "matrix"\nname = "mini"\ncase_name = "m_{index:02d}"\n'
        '[base]\nlander = "cel_study"\nduration = 0.06\n[base.touchdown]\ngap = 0.01\n'
        f'[base.terrain]\nkind = "mpm"\nterrain = "{ROOT / "terrains" / "lander_box.toml"}"\nresolution = "coarse"\n'
        'soil = "soil3"\nslope_deg = 0.0\n[axes]\nvertical_speed = [1.0, 2.0]\n')
    out = tmp_path / "out"
    assert main(["matrix", str(p), "--out", str(out), "--no-progress", "--report", "--frame-rate", "50"]) == 0
    printed = capsys.readouterr().out
    assert f"contact sheet: {out / 'contact_sheet.png'}" in printed
    from matplotlib.image import imread

    img = imread(out / "contact_sheet.png")[:, :, :3]
    assert img.std() > 0.1 and img.shape[1] > 600
