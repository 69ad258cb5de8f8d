"""Validation problems of the MPM core (docs/validation.md, "MPM core").

* :func:`run_k0_column` — a narrow soil column at rest under lunar gravity: vertical
  stress against ρ g d and σ_h/σ_v against K0, with and without the settling stage.
* :func:`run_slope_rest` — a thin slab on a slope (rotated gravity) that must stay at
  rest with the default ``equilibrium`` initial stress; the ``normal_only`` state of the
  reference study for comparison.
* :func:`simulate_column_collapse` / :func:`run_column_collapse` — the collapse of a dry
  granular column in plane strain, compared with the run-out scaling of Lube et al.
  (2005), ΔL/L0 ≈ 1.2 a for aspect ratios a = H0/L0 up to about 1.8.

The CLI calls ``run_column_collapse(out_dir, device, aspect)``
(``regolith validate column-collapse --out DIR``).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import warp as wp
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from tqdm import tqdm

from regolith_sim.config.errors import ConfigError
from regolith_sim.config.terrain import Terrain
from regolith_sim.io.atomic import atomic_open, atomic_write_json
from regolith_sim.touchdown.preflight import check_output_dir
from regolith_sim.io.vtk import PVDSeries, write_particles_vtu
from regolith_sim.mpm import Material, MPMModel, MPMSolver, MPMState, SolverConfig
from regolith_sim.mpm.geostatic import geostatic_stress, seed_block
from regolith_sim.mpm.geostatic import settle as settle_fn
from regolith_sim.touchdown.errors import SimulationError
from regolith_sim.touchdown.soil_block import build_soil_block

__all__ = [
    "EARTH_GRAVITY",
    "column_collapse_verdict",
    "lube_runout",
    "deposit_profile",
    "runout_front",
    "ColumnCollapseSetup",
    "build_column_collapse",
    "simulate_column_collapse",
    "run_column_collapse",
    "run_k0_column",
    "run_slope_rest",
    "particle_point_data",
]

EARTH_GRAVITY = 9.81
LUBE_ASPECT_RANGE = (0.2, 1.8)
"""Aspect ratios of the linear regime ΔL/L0 = 1.2 a of Lube et al. (2005)."""


# =======================================================================================
# helpers
# =======================================================================================
def _device_name(device: Any) -> str:
    wp.config.quiet = True
    name = str(device or "cpu")
    if name.startswith("cuda") and wp.get_cuda_device_count() == 0:
        raise ConfigError(f"device {name!r} is not available on this machine (allowed: cpu)", field="device")
    try:
        wp.get_device(name)
    except Exception:  # noqa: BLE001
        raise ConfigError(f"unknown device {name!r} (allowed: cpu, cuda, cuda:N)", field="device") from None
    return name


def _check_state(solver: Any, state: Any, step: int, t: float) -> None:
    ok, idx, qty = solver.check_finite(state)
    if not ok:
        raise SimulationError(f"non-finite {qty} at particle {idx}", step=step, time=t, quantity=qty,
                              advice="reduce the CFL factor or check the material parameters")


def particle_point_data(state: Any, host: dict[str, np.ndarray] | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Points and ParaView point data of the particles: ``velocity`` (m/s),
    ``displacement`` (m), ``stress`` (Pa, tension positive, 3x3), ``mean_stress``
    p = -tr σ/3 (Pa, compression positive), ``deviatoric_stress`` q = sqrt(3 J2) (Pa),
    ``plastic_strain`` (equivalent plastic strain) and ``material_id``."""
    h = host if host is not None else state.numpy()
    x = h["x"].astype(np.float32)
    s = h["stress"].astype(np.float64)
    p = -np.trace(s, axis1=1, axis2=2) / 3.0
    dev = s + p[:, None, None] * np.eye(3)
    q = np.sqrt(1.5 * np.einsum("nij,nij->n", dev, dev))
    data = {
        "velocity": h["v"].astype(np.float32),
        "displacement": (h["x"] - h["x0"]).astype(np.float32),
        "stress": s.astype(np.float32),
        "mean_stress": p.astype(np.float32),
        "deviatoric_stress": q.astype(np.float32),
        "plastic_strain": h["eps_p"].astype(np.float32),
        "material_id": h["mat_id"].astype(np.int32),
    }
    return x, data


def _steps(solver: Any, state: Any, duration: float, t0: float = 0.0, dt_every: int = 100,
           on_step: Callable[[int, float], None] | None = None, check_every: int = 0) -> tuple[int, float]:
    """Advance ``state`` in place by ``duration`` s with the CFL step (re-evaluated every
    ``dt_every`` steps). ``on_step(n, t)`` after every step. Returns (steps, time)."""
    t, n = t0, 0
    t_end = t0 + duration
    dt = solver.stable_dt(state)
    if not (dt > 0.0):
        raise SimulationError("no stable time step", step=0, time=t0, quantity="time step",
                              advice="the state is not finite")
    while t < t_end - 1e-12 * max(1.0, t_end):
        if n > 0 and n % dt_every == 0:
            dt = solver.stable_dt(state)
            if not (dt > 0.0):
                _check_state(solver, state, n, t)
        h = min(dt, t_end - t)
        solver.step(state, state, h)
        t += h
        n += 1
        if check_every and n % check_every == 0:
            _check_state(solver, state, n, t)
        if on_step is not None:
            on_step(n, t)
    return n, t


# =======================================================================================
# K0 column
# =======================================================================================
def run_k0_column(soil: Any = "soil1", depth: float = 2.0, cell_size: float = 0.1, width_cells: int = 2,
                  ppc: int = 2, settle: bool = True, rest_duration: float = 0.3, device: Any = "cpu",
                  gravity: float = 1.62) -> dict[str, Any]:
    """A narrow column (``width_cells`` x ``width_cells`` cells, roller sides, fixed
    bottom) of ``depth`` m under lunar gravity, initialised with σ_v = ρ g d,
    σ_h = K0 σ_v.

    With ``settle`` the damped settling stage runs first (and the kinematics are reset);
    then ``rest_duration`` s of undamped motion follow. Returns a dict with the layer
    profile ``depth`` (m, particle-layer centres), ``sigma_v`` and ``sigma_h`` (Pa,
    compression positive, layer means), ``sigma_v_ratio`` = σ_v/(ρ g d), ``k_ratio`` =
    σ_h/σ_v, and ``K0``, ``peak_speed`` (m/s, largest particle speed during the rest
    stage), ``settle`` (SettleResult or None), ``particles``.
    """
    dev = _device_name(device)
    w = width_cells * cell_size
    ter = Terrain.parse({"kind": "terrain", "size": [w, w], "depth": depth, "cell_size": cell_size,
                         "void_height": cell_size, "ppc": ppc, "soil": soil, "gravity": gravity,
                         "boundaries": {"sides": "roller", "bottom": "fixed"}})
    model, state, info = build_soil_block(ter, device=dev)
    solver = MPMSolver(model, SolverConfig())
    res = None
    if settle:
        st = info["settle"]
        _, res = settle_fn(solver, state, st["duration"], st["damping"])
    peak = [0.0]

    def watch(n: int, t: float) -> None:
        if n % 5 == 0:
            peak[0] = max(peak[0], solver.max_speed(state))

    if rest_duration > 0.0:
        _steps(solver, state, rest_duration, on_step=watch)
        peak[0] = max(peak[0], solver.max_speed(state))
    h = state.numpy()
    s = info["soil"]
    d = -h["x0"][:, 2].astype(np.float64)  # depth of the particle's reference position
    keys = np.round(d / (cell_size / ppc) - 0.5).astype(np.int64)
    layers = np.unique(keys)
    sig = h["stress"].astype(np.float64)
    sv = np.array([-sig[keys == k, 2, 2].mean() for k in layers])
    sh = np.array([-0.5 * (sig[keys == k, 0, 0] + sig[keys == k, 1, 1]).mean() for k in layers])
    dl = np.array([d[keys == k].mean() for k in layers])
    sv_ref = s.density * gravity * dl
    return {
        "depth": dl, "sigma_v": sv, "sigma_h": sh, "sigma_v_ref": sv_ref,
        "sigma_v_ratio": sv / sv_ref, "k_ratio": sh / sv, "K0": s.K0,
        "peak_speed": peak[0], "settle": res, "particles": state.n, "soil": s, "column_depth": depth,
    }


# =======================================================================================
# slopes at rest
# =======================================================================================
def run_slope_rest(soil: Any, slope_deg: float, initial_stress: str = "equilibrium", settle: bool = True,
                   duration: float = 0.3, length: float = 1.6, depth: float = 0.4, cell_size: float = 0.1,
                   ppc: int = 2, device: Any = "cpu", gravity: float = 1.62,
                   sides: str = "roller") -> dict[str, Any]:
    """A thin plane-strain slab (``length`` m downhill, one cell across, ``depth`` m) on
    a slope of ``slope_deg`` (rotated gravity, uphill -x), roller sides and a fixed
    bottom, with the given initial stress; optionally settled first. Then ``duration`` s
    of undamped motion.

    Returns ``peak_speed`` (m/s, all particles, sampled every 5 steps),
    ``peak_speed_interior`` (particles in the middle half of the length),
    ``final_speed`` (m/s, at the end), ``max_displacement`` (m, at the end, relative to
    the state after settling), ``max_plastic_strain``, ``settle`` (SettleResult or None),
    ``initial_yield_utilisation``, ``shear_ratio`` (mean σ_xz/(ρ g sin α d) of the
    interior particles below the first layer at the end; nan on flat ground),
    ``steps``, ``particles``, ``history`` (rows t, max speed, max interior speed).
    """
    dev = _device_name(device)
    ter = Terrain.parse({"kind": "terrain", "surface": "slope" if slope_deg > 0.0 else "flat",
                         "slope_deg": float(slope_deg), "size": [length, cell_size], "depth": depth,
                         "cell_size": cell_size, "void_height": 2 * cell_size, "ppc": ppc, "soil": soil,
                         "gravity": gravity, "initial_stress": initial_stress,
                         "boundaries": {"sides": sides, "bottom": "fixed"}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        model, state, info = build_soil_block(ter, device=dev)
    solver = MPMSolver(model, SolverConfig())
    res = None
    if settle:
        st = info["settle"]
        _, res = settle_fn(solver, state, st["duration"], st["damping"])
    x_ref = state.x.numpy().astype(np.float64)  # copy
    interior = np.abs(x_ref[:, 0]) < 0.25 * length
    peak = [0.0, 0.0]
    history: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0)]

    def watch(n: int, t: float) -> None:
        if n % 5 == 0:
            v = np.linalg.norm(state.v.numpy(), axis=1)
            peak[0] = max(peak[0], float(v.max()))
            peak[1] = max(peak[1], float(v[interior].max()))
            history.append((t, float(v.max()), float(v[interior].max())))

    n, _ = _steps(solver, state, duration, on_step=watch, check_every=200)
    h = state.numpy()
    v = np.linalg.norm(h["v"], axis=1)
    peak[0] = max(peak[0], float(v.max()))
    peak[1] = max(peak[1], float(v[interior].max()))
    u = np.linalg.norm(h["x"].astype(np.float64) - x_ref, axis=1)
    s = info["soil"]
    a = math.radians(slope_deg)
    d = -x_ref[:, 2]
    sel = interior & (d > cell_size / ppc)
    if slope_deg > 0.0:
        ref = s.density * gravity * math.sin(a) * d[sel]
        shear_ratio = float(np.mean(h["stress"][sel, 0, 2] / ref))
    else:
        shear_ratio = float("nan")
    return {
        "soil": s.name, "slope_deg": float(slope_deg), "initial_stress": initial_stress, "settled": settle,
        "peak_speed": peak[0], "peak_speed_interior": peak[1], "final_speed": float(v.max()),
        "max_displacement": float(u.max()), "max_plastic_strain": float(h["eps_p"].max()),
        "settle": res, "initial_yield_utilisation": info["initial_yield_utilisation"],
        "shear_ratio": shear_ratio, "steps": n, "particles": state.n,
        "history": np.array(history),
    }


# =======================================================================================
# granular column collapse
# =======================================================================================
def lube_runout(aspect: float) -> float:
    """Normalised run-out ΔL/L0 of a two-dimensional granular column collapse after
    Lube et al. (2005): 1.2 a in the linear regime (a up to about 1.8)."""
    return 1.2 * float(aspect)


def deposit_profile(x: np.ndarray, volume: np.ndarray, slab_width: float, bin_width: float,
                    x_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Deposit thickness (m) of a plane-strain slab: particle volume per x-bin divided
    by bin width x slab width. Returns ``(bin edges (M+1,), thickness (M,))``."""
    edges = np.arange(0.0, x_max + 0.5 * bin_width, bin_width)
    vol = np.histogram(np.asarray(x)[:, 0], bins=edges, weights=np.asarray(volume, dtype=np.float64))[0]
    return edges, vol / (bin_width * slab_width)


def runout_front(edges: np.ndarray, thickness: np.ndarray, threshold: float, x: np.ndarray | None = None,
                 half_spacing: float = 0.0) -> float:
    """Front of the deposit (m).

    The deposit is the contiguous run of bins, starting at the back wall, whose
    thickness is at least ``threshold`` (grains that left the deposit ahead of it are not
    counted). Without particle positions the front is the right edge of its last bin;
    with ``x`` it is the largest particle x inside that last bin plus ``half_spacing``
    (half the particle spacing: the edge of that particle's volume), which removes the
    quantisation by the bin width.
    """
    ok = thickness >= threshold
    i = 0
    while i < len(ok) and ok[i]:
        i += 1
    if x is None or i == 0:
        return float(edges[i])
    xs = np.asarray(x)[:, 0]
    inside = (xs >= edges[i - 1]) & (xs < edges[i])
    return float(xs[inside].max() + half_spacing) if np.any(inside) else float(edges[i])


@dataclass
class ColumnCollapseSetup:
    """The plane-strain column-collapse problem (SI units).

    A column of width ``width`` (L0) and height ``aspect * width`` (H0) stands against a
    roller back wall at x = 0 on a fixed (no-slip, rough) floor; the slab is one cell
    thick between roller faces (plane strain). It starts at rest with σ_v = ρ g d,
    σ_h = K0 σ_v (K0 = 1 - sin φ) and is released at t = 0 (the front face is free).
    """

    aspect: float = 0.8
    width: float = 0.2
    """m, L0."""
    cells_across: int = 20
    """L0 / cell size."""
    ppc: int = 2
    friction_angle_deg: float = 30.0
    cohesion: float = 0.0
    dilatancy_angle_deg: float = 0.0
    youngs_modulus: float = 2.5e5
    """Pa; ρ g H0 / E ≈ 1 % at a = 0.8: elastic strains are small, the time step is
    2x that of E = 1 MPa."""
    poisson_ratio: float = 0.3
    density: float = 1500.0
    gravity: float = EARTH_GRAVITY
    duration: float | None = None
    """s; default 8 sqrt(H0/g) (the deposit is at rest after about 5)."""
    frame_rate: float = 25.0
    """VTK frames per simulated second (0: none)."""
    cfl: float = 0.3
    threshold_layers: float = 1.0
    """run-out thickness threshold in particle layers (spacing h/ppc): the deposit is
    where it is at least one complete particle layer thick."""

    @property
    def height(self) -> float:
        return self.aspect * self.width

    @property
    def cell_size(self) -> float:
        return self.width / self.cells_across

    @property
    def end_time(self) -> float:
        return self.duration if self.duration is not None else 8.0 * math.sqrt(self.height / self.gravity)

    @property
    def threshold(self) -> float:
        """m, deposit thickness that counts as deposit for the run-out front."""
        return self.threshold_layers * self.cell_size / self.ppc

    def validate(self) -> None:
        lo, hi = LUBE_ASPECT_RANGE
        if not (lo <= self.aspect <= hi):
            raise ConfigError(f"{self.aspect} is out of range (allowed: {lo} <= aspect <= {hi}, the linear "
                              f"regime of the Lube et al. scaling)", field="aspect")
        if not (4 <= self.cells_across <= 400):
            raise ConfigError(f"{self.cells_across} is out of range (allowed: 4..400)", field="cells_across")
        if not (1 <= self.ppc <= 4):
            raise ConfigError(f"{self.ppc} is out of range (allowed: 1..4)", field="ppc")


def build_column_collapse(setup: ColumnCollapseSetup, device: Any = "cpu"):
    """``(model, state, info)`` of the column-collapse problem."""
    setup.validate()
    h = setup.cell_size
    L0, H0 = setup.width, setup.height
    nx = int(math.ceil(L0 * (1.0 + 2.0 * lube_runout(setup.aspect)) / h)) + 4
    nz = int(math.ceil(H0 / h - 1e-9)) + 2
    lower = np.zeros(3)
    upper = np.array([nx * h, h, nz * h])
    mat = Material.mohr_coulomb(setup.youngs_modulus, setup.poisson_ratio, setup.density, setup.friction_angle_deg,
                                cohesion_pa=setup.cohesion, dilatancy_angle_deg=setup.dilatancy_angle_deg)
    model = MPMModel.for_box(lower, upper, h, gravity=(0.0, 0.0, -setup.gravity), materials=[mat],
                             boundaries={"x-": "roller", "x+": "free", "y-": "roller", "y+": "roller",
                                         "z-": "fixed", "z+": "free"}, device=device)
    x, vol = seed_block([0.0, 0.0, 0.0], [L0, h, H0], h, setup.ppc)
    K0 = 1.0 - math.sin(math.radians(setup.friction_angle_deg))
    stress = geostatic_stress(x, H0, setup.density, setup.gravity, 0.0, 180.0, K0, "normal_only")
    state = MPMState.from_numpy(model, x, vol, None, stress=stress, mat_id=0)
    info = {"K0": K0, "x_max": float(upper[0]), "slab_width": h, "volume": vol, "x_initial": x}
    return model, state, info


def simulate_column_collapse(setup: ColumnCollapseSetup | None = None, device: Any = "cpu",
                             progress: bool = False,
                             frame_callback: Callable[[float, Any], None] | None = None) -> dict[str, Any]:
    """Run the column collapse; returns the measured numbers (no files written).

    Keys: ``aspect``, ``L0``, ``H0`` (m), ``front`` (m), ``runout`` ΔL (m),
    ``runout_ratio`` ΔL/L0, ``prediction`` (1.2 a), ``relative_error``,
    ``final_height`` (m, deposit thickness at the back wall), ``max_speed_end`` (m/s),
    ``peak_speed`` (m/s), ``stopped`` (max speed at the end below 2 % of sqrt(g H0)),
    ``threshold`` (m), ``steps``, ``time`` (s simulated), ``wall_time_s``, ``particles``,
    ``cell_size``, ``setup`` (dict), and the arrays ``x_initial``, ``x_final``,
    ``volume``, ``profile_edges``, ``profile_initial``, ``profile_final``,
    ``history`` (rows t, max speed, front). ``frame_callback(t, state)`` is called at
    t = 0 and at every frame time.
    """
    setup = setup or ColumnCollapseSetup()
    dev = _device_name(device)
    model, state, info = build_column_collapse(setup, dev)
    solver = MPMSolver(model, SolverConfig(cfl=setup.cfl))
    t_end = setup.end_time
    L0, H0 = setup.width, setup.height
    frame_dt = 1.0 / setup.frame_rate if setup.frame_rate > 0 else math.inf
    next_frame = [frame_dt]
    history: list[tuple[float, float, float]] = []
    peak = [0.0]
    hist_dt = t_end / 100.0
    next_hist = [0.0]
    bar = None
    if progress:
        bar = tqdm(total=round(t_end, 6), desc=f"column collapse a={setup.aspect:g}", unit="s",
                   bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s [{elapsed}<{remaining}]")
    last_bar = [0.0]

    def on_step(n: int, t: float) -> None:
        if t >= next_hist[0] - 1e-12:
            vmax = solver.max_speed(state)
            peak[0] = max(peak[0], vmax)
            history.append((t, vmax, float(state.x.numpy()[:, 0].max())))
            next_hist[0] += hist_dt
        if frame_callback is not None and t >= next_frame[0] - 1e-9:
            _check_state(solver, state, n, t)
            frame_callback(t, state)
            next_frame[0] += frame_dt
        if bar is not None and n % 50 == 0:
            tt = min(t, bar.total)
            bar.update(tt - last_bar[0])
            last_bar[0] = tt

    t_wall = time.perf_counter()
    if frame_callback is not None:
        frame_callback(0.0, state)
    n, t = _steps(solver, state, t_end, on_step=on_step, check_every=500)
    if bar is not None:
        bar.update(max(0.0, bar.total - last_bar[0]))
        bar.close()
    _check_state(solver, state, n, t)
    wall = time.perf_counter() - t_wall
    xf = state.x.numpy().astype(np.float64)
    vend = solver.max_speed(state)
    vol = info["volume"]
    bw = setup.cell_size
    edges, prof0 = deposit_profile(info["x_initial"], vol, info["slab_width"], bw, info["x_max"])
    _, prof1 = deposit_profile(xf, vol, info["slab_width"], bw, info["x_max"])
    front = runout_front(edges, prof1, setup.threshold, x=xf, half_spacing=0.5 * setup.cell_size / setup.ppc)
    ratio = (front - L0) / L0
    pred = lube_runout(setup.aspect)
    return {
        "aspect": setup.aspect, "L0": L0, "H0": H0, "front": front, "runout": front - L0,
        "runout_ratio": ratio, "prediction": pred, "relative_error": (ratio - pred) / pred,
        "final_height": float(prof1[0]), "max_speed_end": vend, "peak_speed": peak[0],
        "stopped": bool(vend < 0.02 * math.sqrt(setup.gravity * H0)), "threshold": setup.threshold,
        "steps": n, "time": t, "wall_time_s": wall, "particles": state.n, "cell_size": setup.cell_size,
        "device": dev, "setup": asdict(setup),
        "x_initial": info["x_initial"], "x_final": xf, "volume": vol, "profile_edges": edges,
        "profile_initial": prof0, "profile_final": prof1, "history": np.array(history),
    }


def _plot_collapse(path: Path, r: dict[str, Any]) -> None:
    L0, H0 = r["L0"], r["H0"]
    edges = r["profile_edges"]
    xc = 0.5 * (edges[:-1] + edges[1:])
    fig = Figure(figsize=(7.5, 6.0))
    FigureCanvasAgg(fig)
    ax, ax2 = fig.subplots(2, 1, gridspec_kw={"height_ratios": [2.2, 1.0]})
    ax.scatter(r["x_initial"][:, 0] / L0, r["x_initial"][:, 2] / L0, s=1.0, c="0.75", label="initial particles")
    ax.scatter(r["x_final"][:, 0] / L0, r["x_final"][:, 2] / L0, s=1.0, c="tab:brown", label="final particles")
    ax.step(xc / L0, r["profile_initial"] / L0, where="mid", color="0.4", lw=1.0, label="initial profile")
    ax.step(xc / L0, r["profile_final"] / L0, where="mid", color="k", lw=1.2, label="final profile")
    pred_front = 1.0 + r["prediction"]
    ax.axvspan(1.0 + 0.8 * r["prediction"], 1.0 + 1.2 * r["prediction"], color="tab:green", alpha=0.12,
               label="Lube et al. (2005) ±20 %")
    ax.axvline(pred_front, color="tab:green", ls="--", lw=1.2, label=f"Lube: ΔL/L0 = 1.2a = {r['prediction']:.2f}")
    ax.axvline(r["front"] / L0, color="tab:red", lw=1.2, label=f"MPM front: ΔL/L0 = {r['runout_ratio']:.2f}")
    ax.set_xlim(0.0, max(pred_front, r["front"] / L0) * 1.15)
    ax.set_ylim(0.0, H0 / L0 * 1.15)
    ax.set_aspect("equal")
    ax.set_xlabel("x / L0")
    ax.set_ylabel("z / L0")
    ax.set_title(f"granular column collapse, a = H0/L0 = {r['aspect']:g}, φ = "
                 f"{r['setup']['friction_angle_deg']:g}°, L0/h = {r['setup']['cells_across']}")
    ax.legend(fontsize=7, loc="upper right")
    hist = r["history"]
    if len(hist):
        t_ref = math.sqrt(H0 / r["setup"]["gravity"])
        ax2.plot(hist[:, 0] / t_ref, (hist[:, 2] - L0) / L0, color="tab:red", label="front of the particles ΔL/L0")
        ax2.axhline(r["prediction"], color="tab:green", ls="--", lw=1.0)
        ax2b = ax2.twinx()
        ax2b.semilogy(hist[:, 0] / t_ref, np.maximum(hist[:, 1], 1e-6), color="tab:blue", label="max speed")
        ax2b.set_ylabel("max speed (m/s)", color="tab:blue")
        ax2.set_xlabel("t / sqrt(H0/g)")
        ax2.set_ylabel("ΔL/L0", color="tab:red")
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=120)


def run_column_collapse(out_dir: str | Path, device: str = "cpu", aspect: float | None = None,
                        progress: bool = True, setup: ColumnCollapseSetup | None = None) -> dict[str, Any]:
    """Run the column collapse (default a = 0.8, L0/h = 20, about a minute on one CPU
    core) and write into ``out_dir`` (atomically): ``summary.json``,
    ``collapse_profile.png`` and ``vtk/particles.pvd`` with one ``.vtu`` frame per
    1/``frame_rate`` s (velocity, displacement, stress, mean and deviatoric stress,
    plastic strain, material id). Returns the summary dict."""
    setup = setup or ColumnCollapseSetup()
    if aspect is not None:
        if not (isinstance(aspect, (int, float)) and math.isfinite(aspect)):
            raise ConfigError(f"{aspect!r} is not a number (allowed: {LUBE_ASPECT_RANGE[0]}..{LUBE_ASPECT_RANGE[1]})",
                              field="aspect")
        setup = replace(setup, aspect=float(aspect))
    setup.validate()
    out = check_output_dir(out_dir, 0)
    vtk_dir = out / "vtk"
    vtk_dir.mkdir(parents=True, exist_ok=True)
    series = PVDSeries(vtk_dir / "particles.pvd", load_existing=False)
    frame_no = [0]

    def frame(t: float, state: Any) -> None:
        pts, data = particle_point_data(state)
        name = vtk_dir / f"particles_{frame_no[0]:04d}.vtu"
        write_particles_vtu(name, pts, data)
        series.add(t, name)
        frame_no[0] += 1

    r = simulate_column_collapse(setup, device=device, progress=progress,
                                 frame_callback=frame if setup.frame_rate > 0 else None)
    _plot_collapse(out / "collapse_profile.png", r)
    summary = {
        "problem": "granular column collapse (plane strain)",
        "reference": "Lube, Huppert, Sparks, Freundt (2005) Phys. Rev. E 72, 041301: dL/L0 = 1.2 a",
        "aspect": r["aspect"], "L0_m": r["L0"], "H0_m": r["H0"],
        "runout_m": r["runout"], "front_m": r["front"],
        "runout_ratio": r["runout_ratio"], "prediction": r["prediction"],
        "relative_error": r["relative_error"], "within_20_percent": bool(abs(r["relative_error"]) <= 0.2),
        "final_height_m": r["final_height"], "final_height_ratio": r["final_height"] / r["H0"],
        "max_speed_end_mps": r["max_speed_end"], "peak_speed_mps": r["peak_speed"], "stopped": r["stopped"],
        "runout_definition": (f"deposit = contiguous x-bins (width h = {setup.cell_size:g} m) from the back wall "
                              f"whose thickness (particle volume / bin area) is >= {r['threshold']:g} m "
                              f"({setup.threshold_layers:g} particle layer); front = largest particle x in the last "
                              f"deposit bin + half a particle spacing; runout = front - L0"),
        "stop_criterion": "max particle speed at the end < 0.02 sqrt(g H0)",
        "cell_size_m": r["cell_size"], "particles": r["particles"], "steps": r["steps"],
        "simulated_time_s": r["time"], "wall_time_s": r["wall_time_s"], "device": r["device"],
        "frames": frame_no[0], "setup": r["setup"],
    }
    atomic_write_json(out / "summary.json", summary)
    return summary


def column_collapse_verdict(summary: dict[str, Any]) -> tuple[bool, str]:
    """``(passed, one line)`` of a column-collapse summary: the run-out ratio against the
    Lube et al. (2005) scaling, passed within 20 % and with the column at rest at the end."""
    err = float(summary["relative_error"])
    ok = bool(summary.get("within_20_percent")) and bool(summary.get("stopped", True))
    rest = "" if summary.get("stopped", True) else ", not at rest at the end"
    line = (f"column collapse a = {summary['aspect']:g}: run-out ratio {summary['runout_ratio']:.3g} against "
            f"{summary['prediction']:.3g} of Lube et al. (2005), {err:+.1%}{rest}: "
            + ("PASS (within 20 %)" if ok else "FAIL (allowed: within 20 %, at rest)"))
    return ok, line
