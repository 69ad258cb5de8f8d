"""Off-screen pictures of an MPM run from its VTK frames: stills, movies, a contact sheet.

Needs the optional extra ``viz`` (``pip install "regolith_sim[viz]"``: pyvista, which
brings VTK, and imageio with imageio-ffmpeg for movies) and an OpenGL that VTK can use
without a display. VTK's PyPI wheels (>= 9.4) pick the render window at run time: X
where a display is, else EGL (Mesa's llvmpipe renders on the CPU: Debian/Ubuntu
packages ``libegl1``, ``libegl-mesa0``, ``libgl1-mesa-dri``), else OSMesa
(``libosmesa6``). :func:`offscreen_backend` finds one that works in a child process (a
VTK without any OpenGL can crash the process that tries) and selects it with
``VTK_DEFAULT_OPENGL_WINDOW``; without one it raises :class:`RenderUnavailable`, whose
message is one line saying how to get it.

What a picture shows (:func:`render_frame`)
-------------------------------------------
* The soil particles as spheres of 1.2 particle spacings diameter (VTK's point-Gaussian
  sphere impostors, sized in metres; a little more than touching, so that no gap shows
  between the rows of the lattice), coloured by one field (:data:`FIELDS`) with a labelled
  colour bar in the field's unit. Particles rather than a reconstructed surface: they are
  the simulation's own state, with no smoothing or threshold that could hide or invent a
  crater rim, and the sections (side and pad views) show the field inside the soil,
  where it failed. The crater depth is read off :mod:`regolith_sim.io.crater`.
* The lander from the lander frame: body, struts as tubes of their outer radius, footpads.
* Around the 3-D picture (matplotlib): the colour bar, a scale bar in metres, the case,
  the simulated time, the cell size, the particle count and the view.

Only the outer two layers of particles of the block are drawn (:func:`_outer`): the
interior cannot be seen and would only cost render time.

Cameras (:data:`CAMERAS`), all parallel projections so that the scale bar holds for
horizontal lengths across the picture: ``iso`` (default; from the -y side, 30 deg above
the horizon, turned 30 deg towards +x, all footpads and the body in view), ``top`` (from
80 deg above), ``side`` (looking along +y at a section through the lander's centre: the
soil on the camera's side of the vertical plane through the centre is left out, and the
legs whose pads are there), ``pad<N>`` (close-up of pad N in the section through its
leg's plane: the vertical plane through the lander's centre and the pad).
"""

from __future__ import annotations

import io
import json
import logging
import math
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from regolith_sim.config.errors import ConfigError

from .atomic import atomic_write_bytes
from .figures import new_figure, save_png
from .crater import RunFrames, pad_meshes, particle_spacing, read_vtk_xml, run_frames

log = logging.getLogger(__name__)

__all__ = ["FIELDS", "FieldSpec", "CAMERAS", "RenderUnavailable", "offscreen_backend", "parse_field", "parse_camera",
           "parse_times", "Scene", "render_scene", "render_frame", "field_range", "write_png", "render_run",
           "render_command", "write_movie", "contact_sheet", "report_contact_sheet", "LANDER_COLORS"]


@dataclass(frozen=True)
class FieldSpec:
    """A soil field that a picture can show: point-data ``array`` of the soil frames,
    colour-bar ``label``, ``unit`` and ``scale`` (shown value = SI value × scale; vectors
    are shown as their magnitude)."""

    array: str
    label: str
    unit: str
    scale: float
    cmap: str = "viridis"


FIELDS: dict[str, FieldSpec] = {
    "displacement": FieldSpec("displacement_m", "displacement magnitude", "mm", 1e3),
    "plastic_strain": FieldSpec("plastic_strain", "equivalent plastic strain", "-", 1.0),
    "pressure": FieldSpec("mean_stress_Pa", "mean stress p, compression +", "kPa", 1e-3),
    "velocity": FieldSpec("velocity_mps", "velocity magnitude", "m/s", 1.0),
}

CAMERAS = ("iso", "top", "side", "pad<N>")

#: colours of the lander's parts (RGB 0..1): body (gold foil), struts, footpads; none of
#: them occurs in the soil's colour map (viridis)
LANDER_COLORS = {"body": (0.85, 0.47, 0.13), "struts": (0.72, 0.72, 0.74), "pads": (0.30, 0.30, 0.32)}

#: sphere radius / particle spacing (0.5: touching spheres; a little more closes the gaps
#: between the spheres of a lattice seen along its rows)
_SPHERE = 0.6

_INSTALL = ("pip install 'regolith_sim[viz]'")
_NO_GL = ("no OpenGL for off-screen rendering (VTK tried {tried}): install Mesa's EGL "
          "(Debian/Ubuntu: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) or OSMesa (libosmesa6), "
          "or run where a display is")
_PROBE = ("import vtkmodules.vtkRenderingOpenGL2\n"  # registers the OpenGL render windows
          "from vtkmodules.vtkRenderingCore import vtkRenderer, vtkRenderWindow\n"
          "w = vtkRenderWindow()\n"
          "w.SetOffScreenRendering(1)\n"
          "w.SetSize(8, 8)\n"
          "w.AddRenderer(vtkRenderer())\n"
          "w.Render()\n"
          "print('ok', w.GetClassName())\n")


class RenderUnavailable(RuntimeError):
    """Pictures cannot be made here (pyvista missing or no off-screen OpenGL); the message
    is one line that says how to get them."""


_backend: str | None = None


def offscreen_backend() -> str:
    """The VTK render window class that renders off-screen here (e.g. ``vtkEGLRenderWindow``).

    Tries, each in a child process: the window named by ``VTK_DEFAULT_OPENGL_WINDOW`` if
    set (then only that one); else VTK's own choice where ``DISPLAY`` or
    ``WAYLAND_DISPLAY`` is set, then ``vtkEGLRenderWindow``, then ``vtkOSOpenGLRenderWindow``.
    The first that renders is set in ``VTK_DEFAULT_OPENGL_WINDOW`` for this process. The
    result is cached. Raises :class:`RenderUnavailable`.
    """
    global _backend
    if _backend is not None:
        return _backend
    try:
        import pyvista  # noqa: F401
    except ImportError:
        raise RenderUnavailable(f"pyvista is not installed; pictures of runs need the viz extra: {_INSTALL}") from None
    user = os.environ.get("VTK_DEFAULT_OPENGL_WINDOW")
    if user:
        candidates: list[str | None] = [user]
    else:
        candidates = [None] if (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) else []
        candidates += ["vtkEGLRenderWindow", "vtkOSOpenGLRenderWindow"]
    for cand in candidates:
        env = dict(os.environ)
        env.pop("VTK_DEFAULT_OPENGL_WINDOW", None)
        if cand:
            env["VTK_DEFAULT_OPENGL_WINDOW"] = cand
        try:
            res = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=120)
        except (OSError, subprocess.TimeoutExpired):
            continue
        words = res.stdout.split()
        if res.returncode == 0 and len(words) >= 2 and words[-2] == "ok":
            if cand:
                os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = cand
            _backend = words[-1]
            return _backend
    tried = ", ".join("the default window" if c is None else c for c in candidates)
    raise RenderUnavailable(_NO_GL.format(tried=tried))


def _pyvista():
    offscreen_backend()
    import pyvista as pv
    from vtkmodules.vtkCommonCore import vtkLogger, vtkObject

    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_ERROR)
    vtkObject.GlobalWarningDisplayOff()
    pv.OFF_SCREEN = True
    return pv


# --------------------------------------------------------------------------- argument checks

def parse_field(name: str) -> FieldSpec:
    if name not in FIELDS:
        raise ConfigError(f"{name!r} is not a field (allowed: {', '.join(FIELDS)})", field="--field")
    return FIELDS[name]


def parse_camera(name: str, n_pads: int | None = None) -> tuple[str, int]:
    """``("iso"|"top"|"side", 0)`` or ``("pad", N)`` from a camera name; N in 1..n_pads."""
    text = str(name).strip().lower()
    if text in ("iso", "top", "side"):
        return text, 0
    if text.startswith("pad") and text[3:].isdigit():
        k = int(text[3:])
        if k >= 1 and (n_pads is None or k <= n_pads):
            return "pad", k
        hi = "N" if n_pads is None else str(n_pads)
        raise ConfigError(f"{name!r}: no such pad (allowed: pad1 .. pad{hi})", field="--camera")
    raise ConfigError(f"{name!r} is not a camera (allowed: iso, top, side, padN with N a pad number)",
                      field="--camera")


def parse_times(text: str | None, frames: RunFrames, option: str = "--times") -> list[int]:
    """Frame indices nearest to the comma-separated times ``text`` (s); None: the last frame.

    A time more than half a frame interval outside the series is an error naming the range.
    """
    if text is None:
        return [len(frames) - 1]
    try:
        values = [float(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"{text!r}: expected seconds, comma-separated (e.g. 0.1,0.5)", field=option) from None
    if not values:
        raise ConfigError("no time given (expected seconds, comma-separated)", field=option)
    t = frames.times
    dt = float(np.min(np.diff(t))) if len(t) > 1 else 0.0
    out = []
    for v in values:
        if not (math.isfinite(v) and t[0] - 0.5 * dt - 1e-9 <= v <= t[-1] + 0.5 * dt + 1e-9):
            raise ConfigError(f"{v:g} s is outside the frames of the run (allowed: {t[0]:g} .. {t[-1]:g} s)",
                              field=option)
        out.append(frames.nearest(v))
    return out


def _frames(run_dir: str | Path) -> RunFrames:
    d = Path(run_dir)
    if not d.is_dir():
        raise ConfigError("no such run folder", source=str(d))
    try:
        return run_frames(d)
    except FileNotFoundError as exc:
        raise ConfigError(str(exc)) from None
    except (ValueError, OSError) as exc:
        raise ConfigError(f"unreadable VTK frames: {exc}", source=str(d)) from None


def _n_pads(frames: RunFrames) -> int | None:
    """Number of footpads in the run's last lander frame (None without one)."""
    lf = frames.lander[-1]
    if lf is None or not lf.is_file():
        return None
    try:
        return len(pad_meshes(read_vtk_xml(lf))) or None
    except (ValueError, OSError, KeyError):
        return None


# --------------------------------------------------------------------------- scene

@dataclass
class _Frame:
    time: float
    points: np.ndarray           # (N, 3) soil particles, m
    values: np.ndarray           # (N,) the field, shown unit
    lander: Any                  # pyvista PolyData or None
    pad_centres: np.ndarray      # (P, 3) m
    pad_radius: float            # m


def _load(frames: RunFrames, i: int, spec: FieldSpec, pv) -> _Frame:
    soil = read_vtk_xml(frames.soil[i], point_arrays=[spec.array])
    if spec.array not in soil.point_data:
        raise ConfigError(f"{frames.soil[i]}: no point data {spec.array!r}", field="--field")
    v = np.asarray(soil.point_data[spec.array], dtype=np.float64)
    v = (np.linalg.norm(v, axis=1) if v.ndim == 2 else v) * spec.scale
    lander, centres, radius = None, np.zeros((0, 3)), 0.15
    lf = frames.lander[i]
    if lf is not None and lf.is_file():
        lander = pv.read(lf)
        part = np.asarray(lander.cell_data["part"])
        leg = np.asarray(lander.cell_data["leg"])
        c, r = [], []
        for k in sorted(set(leg[part == 2].tolist())):
            pts = lander.extract_cells((part == 2) & (leg == k)).points
            c.append(pts.mean(axis=0))
            r.append(0.5 * float(np.ptp(pts[:, 0]) if np.ptp(pts[:, 0]) > 0 else 0.3))
        if c:
            centres, radius = np.asarray(c), float(max(r))
    return _Frame(float(frames.times[i]), soil.points.astype(np.float64), v, lander, centres, radius)


def _add_lander(pl, lander, pv, hide_legs: Sequence[int] = ()) -> None:
    """Body, struts (tubes of their outer radius) and footpads; the struts and pads of the
    legs ``hide_legs`` are left out (those in front of a section)."""
    if lander is None:
        return
    part = np.asarray(lander.cell_data["part"]).copy()
    if len(hide_legs):
        part[np.isin(np.asarray(lander.cell_data["leg"]), list(hide_legs)) & (part > 0)] = -1
    kw = dict(smooth_shading=True, specular=0.35, specular_power=20)
    body = lander.extract_cells(part == 0).extract_surface(algorithm="dataset_surface")
    if body.n_points:
        pl.add_mesh(body, color=LANDER_COLORS["body"], split_sharp_edges=True, **kw)
    struts = lander.extract_cells(part == 1).extract_surface(algorithm="dataset_surface")
    if struts.n_points:
        if "radius_m" in struts.point_data and np.any(struts.point_data["radius_m"] > 0):
            struts = struts.tube(scalars="radius_m", absolute=True, n_sides=16)
        else:
            struts = struts.tube(radius=0.02, n_sides=16)
        pl.add_mesh(struts, color=LANDER_COLORS["struts"], **kw)
    pads = lander.extract_cells(part == 2).extract_surface(algorithm="dataset_surface")
    if pads.n_points:
        pl.add_mesh(pads, color=LANDER_COLORS["pads"], **kw)


def _view(camera: tuple[str, int], fr: _Frame, surface_z: float, block: np.ndarray):
    """(keep-mask of the particles, camera dict) of a camera preset; every preset is a
    parallel projection (``scale``: half the picture's height, m)."""
    pts = fr.points
    if len(fr.pad_centres):
        c = fr.pad_centres.mean(axis=0)
        reach = float(np.max(np.linalg.norm(fr.pad_centres[:, :2] - c[:2], axis=1))) + fr.pad_radius
    else:
        c = np.array([0.5 * (block[0] + block[1]), 0.5 * (block[2] + block[3]), surface_z])
        reach = 0.35 * max(block[1] - block[0], block[3] - block[2])
    keep = np.ones(len(pts), dtype=bool)
    name, k = camera

    def tilt(d: np.ndarray, up_deg: float, side_deg: float = 0.0) -> np.ndarray:
        """The horizontal direction ``d`` raised by ``up_deg`` and turned by ``side_deg``."""
        a = math.radians(side_deg)
        h = np.array([d[0] * math.cos(a) - d[1] * math.sin(a), d[0] * math.sin(a) + d[1] * math.cos(a)])
        e = math.radians(up_deg)
        return np.array([h[0] * math.cos(e), h[1] * math.cos(e), math.sin(e)])

    if name == "iso":  # from the -y side, 30 deg above the horizon, turned 30 deg towards +x
        fp = np.array([c[0], c[1], surface_z + 0.5])
        cam = dict(direction=tilt(np.array([0.0, -1.0]), 30.0, 30.0), focal_point=fp, up=(0.0, 0.0, 1.0),
                   scale=0.6 * reach + 0.5)
    elif name == "top":  # nearly straight down (80 deg), +y up in the picture
        fp = np.array([c[0], c[1], surface_z])
        cam = dict(direction=tilt(np.array([0.0, -1.0]), 80.0), focal_point=fp, up=(0.0, 1.0, 0.0),
                   scale=reach + 0.2)
    elif name == "side":  # section y >= centre, seen from -y (10 deg above, 6 deg turned)
        keep = pts[:, 1] >= c[1]
        depth = surface_z - block[4]
        fp = np.array([c[0], c[1], surface_z + 0.5 * (1.6 - depth)])
        cam = dict(direction=tilt(np.array([0.0, -1.0]), 10.0, 6.0), focal_point=fp, up=(0.0, 0.0, 1.0),
                   scale=0.5 * (depth + 1.6) + 0.1)
        cam["hide_legs"] = [j + 1 for j, q in enumerate(fr.pad_centres) if q[1] < c[1] - fr.pad_radius]
    else:  # pad k: section through the leg's vertical plane, seen across it
        p = fr.pad_centres[k - 1]
        radial = p[:2] - c[:2]
        radial = radial / np.linalg.norm(radial) if np.linalg.norm(radial) > 1e-9 else np.array([1.0, 0.0])
        normal = np.array([-radial[1], radial[0]])  # horizontal, across the leg plane
        if normal[1] < -1e-9 or (abs(normal[1]) <= 1e-9 and normal[0] < 0):
            normal = -normal  # the camera (at -normal) on the -y side where possible, as in the side view
        keep = (pts[:, :2] - p[:2]) @ normal >= 0.0
        scale = max(0.5, 3.0 * fr.pad_radius)
        fp = np.array([p[0], p[1], surface_z + 0.2 * scale])
        cam = dict(direction=tilt(-normal, 6.0, 6.0), focal_point=fp, up=(0.0, 0.0, 1.0), scale=scale)
        cam["hide_legs"] = [j + 1 for j, q in enumerate(fr.pad_centres)
                            if (q[:2] - p[:2]) @ normal < -fr.pad_radius]
    return keep, cam


def _surface_height(fr: _Frame, spacing: float) -> float:
    """Soil surface height (m) under the middle of the footpads (the block's centre
    without pads): highest particle within 2 spacings of that vertical, + half a spacing."""
    p = fr.points
    c = fr.pad_centres.mean(axis=0)[:2] if len(fr.pad_centres) else 0.5 * (p[:, :2].min(axis=0) + p[:, :2].max(axis=0))
    near = np.linalg.norm(p[:, :2] - c, axis=1) <= 2.0 * spacing
    z = p[near, 2] if np.any(near) else p[:, 2]
    return float(z.max()) + 0.5 * spacing


def _outer(points: np.ndarray, keep: np.ndarray, spacing: float) -> np.ndarray:
    """Mask of the kept particles that can be seen: those whose voxel (of one particle
    spacing) has an empty face neighbour; the hidden interior is not drawn."""
    p = points[keep]
    out = np.zeros(len(points), dtype=bool)
    if not len(p):
        return out
    idx = np.floor((p - p.min(axis=0)) / spacing + 0.5).astype(np.int64) + 1
    occ = np.zeros(tuple(idx.max(axis=0) + 2), dtype=bool)
    occ[tuple(idx.T)] = True
    inner = (occ[:-2, 1:-1, 1:-1] & occ[2:, 1:-1, 1:-1] & occ[1:-1, :-2, 1:-1] & occ[1:-1, 2:, 1:-1]
             & occ[1:-1, 1:-1, :-2] & occ[1:-1, 1:-1, 2:])
    # the outer layer and the layer under it, which shows through the gaps between spheres
    skin = np.zeros_like(occ)
    skin[1:-1, 1:-1, 1:-1] = occ[1:-1, 1:-1, 1:-1] & ~inner
    grown = skin.copy()
    grown[1:-1, 1:-1, 1:-1] |= (skin[:-2, 1:-1, 1:-1] | skin[2:, 1:-1, 1:-1] | skin[1:-1, :-2, 1:-1]
                                | skin[1:-1, 2:, 1:-1] | skin[1:-1, 1:-1, :-2] | skin[1:-1, 1:-1, 2:])
    out[np.nonzero(keep)[0]] = grown[tuple(idx.T)]
    return out


def _caption(run_dir: Path) -> tuple[str, str]:
    try:
        s = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        s = {}
    inp = s.get("inputs") or {}
    name = str(s.get("case") or run_dir.name)
    bits = []
    if inp.get("cell_size_m"):
        bits.append(f"cell {inp['cell_size_m']:g} m")
    if inp.get("particles"):
        bits.append(f"{int(inp['particles']):,} particles".replace(",", " "))
    return name, ", ".join(bits)


@dataclass
class Scene:
    """A rendered 3-D scene: ``image`` (H, W, 3) uint8, ``px_per_m`` (pixels per metre in
    the picture plane: parallel projection), ``time`` (s), ``camera`` (name)."""

    image: np.ndarray
    px_per_m: float
    time: float
    camera: str


def render_scene(frames: RunFrames | str | Path, index: int, *, field: str = "displacement", camera: str = "iso",
                 clim: tuple[float, float] | None = None, window_size: tuple[int, int] = (1280, 720),
                 spacing: float | None = None) -> Scene:
    """The 3-D picture of frame ``index`` without labels (see :func:`render_frame`)."""
    if not isinstance(frames, RunFrames):
        frames = _frames(frames)
    spec = parse_field(field)
    parse_camera(camera)
    pv = _pyvista()
    fr = _load(frames, index, spec, pv)
    cam_sel = parse_camera(camera, len(fr.pad_centres) or None)
    if cam_sel[0] == "pad" and not len(fr.pad_centres):
        raise ConfigError(f"{frames.lander[index]}: no footpads in the lander frame", field="--camera")
    dp = particle_spacing(fr.points) if spacing is None else float(spacing)
    block = np.array([fr.points[:, 0].min(), fr.points[:, 0].max(), fr.points[:, 1].min(), fr.points[:, 1].max(),
                      fr.points[:, 2].min() - 0.5 * dp, fr.points[:, 2].max() + 0.5 * dp])
    surface_z = _surface_height(fr, dp)
    keep, cam = _view(cam_sel, fr, surface_z, block)
    lo, hi = clim if clim is not None else (0.0, float(np.max(fr.values)) if len(fr.values) else 1.0)
    if not hi > lo:
        hi = lo + (1.0 if lo == 0.0 else abs(lo))
    keep &= _outer(fr.points, keep, dp)
    pl = pv.Plotter(off_screen=True, window_size=list(window_size))
    try:
        pl.set_background("white")
        cloud = pv.PolyData(fr.points[keep])
        cloud.point_data["value"] = fr.values[keep]
        if cloud.n_points:
            actor = pl.add_mesh(cloud, scalars="value", style="points_gaussian", render_points_as_spheres=True,
                                emissive=False, cmap=spec.cmap, clim=(lo, hi), show_scalar_bar=False)
            actor.mapper.scale_factor = _SPHERE * dp
        _add_lander(pl, fr.lander, pv, cam.get("hide_legs", ()))
        fp = np.asarray(cam["focal_point"], dtype=np.float64)
        pl.camera.focal_point = tuple(fp)
        pl.camera.position = tuple(fp + 20.0 * np.asarray(cam["direction"]))
        pl.camera.up = cam["up"]
        pl.enable_parallel_projection()
        pl.camera.parallel_scale = cam["scale"]
        pl.camera.clipping_range = (0.1, 60.0)
        img = np.asarray(pl.screenshot(return_img=True))[:, :, :3].copy()
    finally:
        pl.close()
    name = cam_sel[0] if cam_sel[0] != "pad" else f"pad {cam_sel[1]} close-up"
    return Scene(img, img.shape[0] / (2.0 * cam["scale"]), float(frames.times[index]), name)


def _nice_length(m: float) -> float:
    """The largest of 1, 2, 2.5, 5 × 10^k not above ``m``."""
    e = 10.0 ** math.floor(math.log10(m))
    return max(f * e for f in (1.0, 2.0, 2.5, 5.0) if f * e <= m + 1e-12)


def _scale_bar(ax, px_per_m: float, width_px: int, fontsize: float = 10.0) -> None:
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    length = _nice_length(0.2 * width_px / px_per_m)
    label = f"{length:g} m"
    bar = AnchoredSizeBar(ax.transData, length * px_per_m, label, "lower left", pad=0.4, borderpad=0.6,
                          sep=4, frameon=True, size_vertical=max(2.0, 0.006 * width_px),
                          fontproperties={"size": fontsize})
    bar.patch.set_alpha(0.85)
    ax.add_artist(bar)


def render_frame(frames: RunFrames | str | Path, index: int, png: str | Path | None = None, *,
                 field: str = "displacement", camera: str = "iso", clim: tuple[float, float] | None = None,
                 window_size: tuple[int, int] = (1280, 720), spacing: float | None = None) -> np.ndarray:
    """Picture of frame ``index`` of a run: the 3-D scene (:func:`render_scene`) with a
    colour bar of the field (label and unit), a scale bar in metres (horizontal lengths in
    the picture plane), the case, the simulated time, the cell size and the view.

    Returns the image ``(H, W, 3)`` uint8 (``H`` = ``window_size[1]`` + 96, ``W`` =
    ``window_size[0]`` + 224: multiples of 16 for the movie encoder at the default size)
    and, with ``png``, writes it (atomically). ``field``: a key of :data:`FIELDS`;
    ``camera``: ``iso``, ``top``, ``side`` or ``padN``; ``clim``: colour range in the
    field's shown unit (default 0 .. the frame's maximum); ``spacing``: particle spacing,
    m (default from the frame). Raises :class:`RenderUnavailable` or ``ConfigError``.
    """
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    if not isinstance(frames, RunFrames):
        frames = _frames(frames)
    spec = parse_field(field)
    sc = render_scene(frames, index, field=field, camera=camera, clim=clim, window_size=window_size,
                      spacing=spacing)
    if clim is None:
        clim = field_range(frames, [index], field)
    lo, hi = clim
    if not hi > lo:
        hi = lo + (1.0 if lo == 0.0 else abs(lo))
    w, h = window_size
    top, bottom, right = 56, 40, 224
    W, H = w + right, h + top + bottom
    dpi = 100.0
    fig = Figure(figsize=(W / dpi, H / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, bottom / H, w / W, h / H))
    ax.imshow(sc.image, interpolation="nearest")
    ax.set_axis_off()
    _scale_bar(ax, sc.px_per_m, w)
    cax = fig.add_axes(((w + 40) / W, (bottom + 0.15 * h) / H, 22 / W, 0.7 * h / H))
    cb = fig.colorbar(ScalarMappable(norm=Normalize(lo, hi), cmap=colormaps[spec.cmap]), cax=cax)
    cb.set_label(f"{spec.label} [{spec.unit}]", fontsize=12)
    cb.ax.tick_params(labelsize=11)
    name, info = _caption(frames.run_dir)
    fig.text(12 / W, 1.0 - 14 / H, f"{name}    t = {sc.time:.3f} s", fontsize=17, va="top", ha="left")
    fig.text(12 / W, 12 / H, ", ".join(x for x in (info, f"view: {sc.camera} (parallel projection)") if x),
             fontsize=10.5, va="bottom", ha="left", color="0.25")
    canvas.draw()
    img = np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
    if png is not None:
        write_png(png, img)
    return img


def write_png(path: str | Path, img: np.ndarray) -> Path:
    """Write an ``(H, W, 3)`` uint8 image as PNG, atomically."""
    from matplotlib.image import imsave

    buf = io.BytesIO()
    imsave(buf, img, format="png")
    return atomic_write_bytes(path, buf.getvalue())


def field_range(frames: RunFrames, indices: Sequence[int], field: str) -> tuple[float, float]:
    """Colour range shared by the frames ``indices``: 0 (or the smallest value, if
    negative) .. the largest value, in the field's shown unit."""
    spec = parse_field(field)
    lo, hi = 0.0, 0.0
    for i in indices:
        v = np.asarray(read_vtk_xml(frames.soil[i], point_arrays=[spec.array]).point_data.get(spec.array,
                                                                                               np.zeros(1)))
        v = (np.linalg.norm(v, axis=1) if v.ndim == 2 else v) * spec.scale
        if v.size:
            lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
    return lo, hi


def write_movie(frames: RunFrames, path: str | Path, *, field: str = "displacement", camera: str = "iso",
                fps: float = 10.0, window_size: tuple[int, int] = (1280, 720), progress: bool = False) -> Path:
    """A movie over every frame of the run (``.mp4`` through imageio-ffmpeg, H.264; or
    ``.gif``), one colour range for all frames; written to a temporary file next to
    ``path`` and renamed when complete."""
    path = Path(path)
    if path.suffix.lower() not in (".mp4", ".gif"):
        raise ConfigError(f"{path.name}: unknown movie format (allowed: .mp4, .gif)", field="--movie")
    if not (math.isfinite(fps) and 0.0 < fps <= 120.0):
        raise ConfigError(f"{fps:g} frames/s out of range (allowed: 0 < fps <= 120)", field="--fps")
    try:
        import imageio.v2 as imageio
    except ImportError:
        raise RenderUnavailable(f"imageio is not installed; movies need the viz extra: {_INSTALL}") from None
    if path.suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise RenderUnavailable(f"imageio-ffmpeg is not installed; .mp4 movies need the viz extra: {_INSTALL}") \
                from None
    clim = field_range(frames, range(len(frames)), field)
    spacing = particle_spacing(read_vtk_xml(frames.soil[0], point_arrays=()).points)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        if path.suffix.lower() == ".mp4":
            writer = imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, pixelformat="yuv420p",
                                        macro_block_size=8, ffmpeg_log_level="error")
        else:
            writer = imageio.get_writer(tmp, mode="I", duration=1000.0 / fps, loop=0)
        with writer:
            for i in range(len(frames)):
                writer.append_data(render_frame(frames, i, field=field, camera=camera, clim=clim,
                                                window_size=window_size, spacing=spacing))
                if progress:
                    log.info("movie: frame %d/%d", i + 1, len(frames))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def render_run(run_dir: str | Path, times: str | None = None, *, field: str = "displacement",
               camera: str = "iso", out_dir: str | Path | None = None, movie: str | Path | None = None,
               fps: float = 10.0, window_size: tuple[int, int] = (1280, 720)) -> list[Path]:
    """``regolith render``: stills of the frames nearest ``times`` (comma-separated s; None:
    the last frame) into ``out_dir`` (default ``run_dir/render``) as
    ``<field>_<camera>_t<time>s.png``, one colour range for all of them, and with
    ``movie`` a movie over all frames. Returns the written paths.

    Every argument is checked before anything is rendered (``ConfigError``, one line);
    without pyvista or off-screen OpenGL, :class:`RenderUnavailable`.
    """
    frames = _frames(run_dir)
    parse_field(field)
    parse_camera(camera, _n_pads(frames))
    indices = parse_times(times, frames)
    if movie is not None:
        m = Path(movie)
        if m.suffix.lower() not in (".mp4", ".gif"):
            raise ConfigError(f"{m.name}: unknown movie format (allowed: .mp4, .gif)", field="--movie")
    if not (math.isfinite(fps) and 0.0 < fps <= 120.0):
        raise ConfigError(f"{fps:g} frames/s out of range (allowed: 0 < fps <= 120)", field="--fps")
    out = Path(run_dir) / "render" if out_dir is None else Path(out_dir)
    blocked = next((p for p in (out, *out.parents) if p.exists() and not p.is_dir()), None)
    if blocked is not None:
        raise ConfigError(f"{blocked} is a file (allowed: a folder for the pictures)", field="--out")
    offscreen_backend()
    clim = field_range(frames, indices, field)
    spacing = particle_spacing(read_vtk_xml(frames.soil[0], point_arrays=()).points)
    written = []
    for i in dict.fromkeys(indices):
        png = out / f"{field}_{camera.lower()}_t{frames.times[i]:.3f}s.png"
        render_frame(frames, i, png, field=field, camera=camera, clim=clim, window_size=window_size,
                     spacing=spacing)
        written.append(png)
    if movie is not None:
        written.append(write_movie(frames, movie, field=field, camera=camera, fps=fps, window_size=window_size))
    return written


def render_command(run_dir: str | Path, *, time: str | None = None, times: str | None = None,
                   field: str = "displacement", camera: str = "iso", movie: str | None = None,
                   fps: str | float = 10.0, out_dir: str | Path | None = None) -> list[Path]:
    """``regolith render`` with its options as given on the command line (strings):
    checks them (one-line ``ConfigError`` naming the option) and calls :func:`render_run`."""
    if time is not None and times is not None:
        raise ConfigError("give either --time or --times, not both", field="--time")
    try:
        rate = float(fps)
    except (TypeError, ValueError):
        raise ConfigError(f"{fps!r}: expected frames per second (allowed: 0 < fps <= 120)", field="--fps") from None
    if time is not None:
        try:
            float(time)
        except ValueError:
            raise ConfigError(f"{time!r}: expected one time in seconds (several: --times)", field="--time") from None
    frames = _frames(run_dir)
    if time is not None:
        parse_times(time, frames, "--time")
    return render_run(run_dir, times if time is None else time, field=field, camera=camera, out_dir=out_dir,
                      movie=movie, fps=rate)


# --------------------------------------------------------------------------- contact sheet

def _case_label(case_dir: Path) -> tuple[str, str]:
    try:
        s = json.loads((case_dir / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        s = {}
    inp = s.get("inputs") or {}
    parts = []
    if inp.get("soil") is not None:
        parts.append(str(inp["soil"]))
    for key, fmt in (("slope_deg", "α = {:g}°"), ("vertical_speed", "v_v = {:g} m/s"),
                     ("horizontal_speed", "v_h = {:g} m/s")):
        if isinstance(inp.get(key), (int, float)):
            parts.append(fmt.format(inp[key]))
    if inp.get("honeycomb"):
        parts.append("honeycomb")
    if isinstance(inp.get("cell_size_m"), (int, float)):
        parts.append(f"cell {inp['cell_size_m']:g} m")
    return str(s.get("case") or case_dir.name), ", ".join(parts)


def contact_sheet(matrix_dir: str | Path, png: str | Path | None = None, *, field: str = "displacement",
                  camera: str = "iso", ncols: int | None = None,
                  tile_size: tuple[int, int] = (640, 400)) -> Path | None:
    """One end-of-run picture per case of a matrix output folder, labelled with the case's
    inputs (soil, slope, speeds), one shared colour range and colour bar, in one PNG
    (default ``matrix_dir/contact_sheet.png``). Cases without soil frames (rigid ground,
    no frames, failed) are listed under the sheet. Returns None when no case has frames.
    """
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize


    root = Path(matrix_dir)
    spec = parse_field(field)
    parse_camera(camera)
    cases, missing = [], []
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        if not (d / "summary.json").is_file():
            continue
        try:
            cases.append((d, run_frames(d)))
        except (FileNotFoundError, ValueError, OSError):
            missing.append(d.name)
    if not cases:
        return None
    offscreen_backend()
    lo, hi = 0.0, 0.0
    for _, fr in cases:
        a, b = field_range(fr, [len(fr) - 1], field)
        lo, hi = min(lo, a), max(hi, b)
    if not hi > lo:
        hi = lo + 1.0
    n = len(cases)
    ncols = ncols or min(n, 5 if n > 12 else 4 if n > 6 else 3 if n > 2 else n)
    nrows = math.ceil(n / ncols)
    w_in = 3.3
    h_in = w_in * tile_size[1] / tile_size[0]
    fig, axes = new_figure(nrows, ncols, (w_in * ncols, (h_in + 0.45) * nrows + 1.1))
    for j, (d, fr) in enumerate(cases):
        ax = axes[j // ncols][j % ncols]
        sc = render_scene(fr, len(fr) - 1, field=field, camera=camera, clim=(lo, hi), window_size=tile_size)
        name, label = _case_label(d)
        ax.imshow(sc.image, interpolation="antialiased")
        _scale_bar(ax, sc.px_per_m, tile_size[0], fontsize=6.5)
        ax.set_title(f"{name}, t = {fr.times[-1]:.2f} s\n{label}", fontsize=7.5)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
        for sp in ax.spines.values():
            sp.set_visible(False)
    sm = ScalarMappable(norm=Normalize(lo, hi), cmap=colormaps[spec.cmap])
    fig.colorbar(sm, ax=axes, orientation="horizontal", fraction=0.04, shrink=0.5, aspect=40,
                 label=f"soil: {spec.label} [{spec.unit}], end of each run")
    note = f"end of run, view {camera}"
    if missing:
        note += f"; without soil frames: {', '.join(missing)}"
    fig.suptitle(f"{root.name}: {note}", fontsize=9)
    return save_png(fig, root / "contact_sheet.png" if png is None else Path(png), dpi=150)


def report_contact_sheet(matrix_dir: str | Path) -> Path | None:
    """The contact sheet of ``regolith matrix --report``: writes it and prints its path, or
    prints one warning line (no pyvista or OpenGL, no case with frames); the report and
    the table are the results, a missing picture must not fail the matrix."""
    try:
        png = contact_sheet(matrix_dir)
    except (RenderUnavailable, ConfigError, OSError, ValueError) as exc:
        log.warning("contact sheet not made: %s", exc)
        return None
    if png is None:
        log.warning("contact sheet not made: no case has soil frames")
    else:
        print(f"contact sheet: {png}")
    return png
