"""Single-leg touchdown surrogate for footpad-contact convergence studies (CPU or GPU).

One leg of the reference lander, vertical motion only, on a quarter-symmetric soil block
(docs/convergence.md, "Footpad–soil contact on the particles"): the footpad (5.6 kg),
the primary strut (steel tube Ø 68/50 mm, 0.55 m: EA/L = 6.4e8 N/m, stiffness-
proportional damping 7.5e-6 s), the knee (9.8 kg), the upper tripod (2.6e8 N/m) and the
body's share (62.35 kg), all divided by 4 on the quarter; lunar gravity. The block is
0.6 x 0.6 x 0.6 m as modelled (1.2 m wide in full), rollers on the two symmetry planes,
absorbing far sides and bottom, geostatic stress without settling. The pad starts
``gap`` above the soil surface with the whole leg moving down at the speed that makes it
``--speed`` (2 m/s) 1 cm above the surface; the pad meets the soil through
``ParticlePadContact`` (``--contact particle``, default) or the node-band
``FootpadGridContact`` (``--contact grid``). Printed per cell size: the peak axial force
of the primary strut (raw sub-step maximum and SAE J211 CFC 180), the pad penetration
below the initial surface, the body's rebound speed, the largest pad–soil ω dt, the node
or particle mass in contact at the first step, the body speed when the pad reaches the
surface. Whole-leg forces (4 x the quarter).

    python tools/contact_surrogate.py --h 0.1 0.05 0.025 [--soil soil3] [--contact grid]
        [--gap 0.01 | --gap 2h+0.01] [--cfl 0.15] [--duration 0.1] [--start-pivot] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

Q = 4.0  # quarter symmetry
M_PAD, M_KNEE, M_BODY = 5.6, 9.8, 62.35  # kg (whole leg)
K_PRIMARY = 210e9 * math.pi / 4 * (0.068**2 - 0.050**2) / 0.55  # N/m, EA/L of the primary strut
K_UPPER = 2.6e8  # N/m, upper tripod, vertical
BETA = 7.5e-6  # s, stiffness-proportional strut damping
G = 1.62
PAD = dict(sphere_radius=0.36, diameter=0.30, thickness=0.01)


class LegLander:
    """pad - primary strut - knee - upper tripod - body, vertical only (quarter masses and
    stiffnesses), sub-stepped on the host; the footpad colliders' lander protocol."""

    def __init__(self, z_pivot: float, v0: float, xy, device, substep: float = 4e-6):
        import warp as wp

        self.n = 1
        self.mp, self.mk, self.mb = M_PAD / Q, M_KNEE / Q, M_BODY / Q
        self.kp, self.ku = K_PRIMARY / Q, K_UPPER / Q
        self.sub = substep
        self.xy = np.asarray(xy, dtype=np.float64)
        self.z0 = float(z_pivot)
        self.s = np.array([0.0, 0.0, 0.0, -v0, -v0, -v0])  # u_pad, u_knee, u_body, v_pad, v_knee, v_body
        self.pad_masses = wp.array([self.mp], dtype=float, device=device)
        self.total_mass = self.mp + self.mk + self.mb
        self._px = wp.zeros(1, dtype=wp.vec3, device=device)
        self._pv = wp.zeros(1, dtype=wp.vec3, device=device)
        self._saved = None
        self.t = 0.0
        self.rec: list[tuple[float, float]] = []  # (t, primary strut compression, whole leg N)

    def pad_positions(self):
        self._px.assign(np.array([[self.xy[0], self.xy[1], self.z0 + self.s[0]]], dtype=np.float32))
        return self._px

    def pad_velocities(self):
        self._pv.assign(np.array([[0.0, 0.0, self.s[3]]], dtype=np.float32))
        return self._pv

    def save(self):
        self._saved = (self.s.copy(), self.t, len(self.rec))

    def restore(self):
        self.s, self.t, n = self._saved[0].copy(), self._saved[1], self._saved[2]
        del self.rec[n:]

    def advance(self, dt, pad_forces, added_mass=None, v_ref=None):
        F = float(pad_forces.numpy()[0][2])
        M = float(added_mass.numpy()[0][2, 2]) if added_mass is not None else 0.0
        vr = float(v_ref.numpy()[0][2]) if v_ref is not None else 0.0
        n = max(1, int(math.ceil(dt / self.sub - 1e-9)))
        d = dt / n
        up, uk, ub, vp, vk, vb = self.s
        for _ in range(n):
            fp = self.kp * (up - uk) + BETA * self.kp * (vp - vk)
            fu = self.ku * (uk - ub) + BETA * self.ku * (vk - vb)
            ap = (F + M * (vr - vp) / dt - fp - self.mp * G) / (self.mp + M)
            vp += d * ap
            vk += d * ((fp - fu) / self.mk - G)
            vb += d * (fu / self.mb - G)
            up += d * vp
            uk += d * vk
            ub += d * vb
            self.t += d
            self.rec.append((self.t, Q * fp))
        self.s = np.array([up, uk, ub, vp, vk, vb])


def cfc_filter(x: np.ndarray, fs: float, cfc: float) -> np.ndarray:
    """SAE J211 channel-frequency-class filter (phaseless 4-pole Butterworth: a 2-pole
    filter forward and backward), ``fs`` Hz sampling."""
    from scipy import signal

    wd = 2 * np.pi * cfc * 2.0775
    wa = np.tan(wd / (2 * fs))
    den = 1 + np.sqrt(2) * wa + wa**2
    a0 = wa**2 / den
    b1 = -2 * (wa**2 - 1) / den
    b2 = (-1 + np.sqrt(2) * wa - wa**2) / den
    pad = int(0.01 * fs)
    y = signal.lfilter([a0, 2 * a0, a0], [1.0, -b1, -b2], np.r_[np.zeros(pad), x, np.full(pad, x[-1])])
    y = signal.lfilter([a0, 2 * a0, a0], [1.0, -b1, -b2], y[::-1])[::-1]
    return y[pad:-pad]


def run(soil: str = "soil3", h: float = 0.05, contact: str = "particle", speed: float = 2.0, gap: float = 0.01,
        cfl: float = 0.3, duration: float = 0.1, midstep: bool = True, friction: float = 0.5,
        device: str = "cpu", soil_keys: dict | None = None, stiffness_scale: float = 1.0, ppc: int = 2,
        bulk_viscosity: tuple[float, float] | None = None, block: float = 0.6, sides: str = "absorbing",
        bottom: str = "absorbing", g2p: str = "fast", diag: str | None = None) -> dict:
    """One surrogate impact at cell size ``h`` (m). ``soil_keys``: soil keys (file units)
    over the preset ``soil``; ``stiffness_scale``: α of the penalty ``k = α E d_p``;
    ``ppc``: particles per cell and axis; ``bulk_viscosity``: (b1, b2); ``block``: m, the
    modelled block's width and depth; ``sides``/``bottom``: far-face conditions;
    ``g2p``: solver g2p path; ``diag``: an ``.npz`` path for the final particles
    (x0, x, eps_p, volume0) and the histories, plus plastic-strain measures in the result."""
    import warp as wp

    from regolith_sim.config.soil import Soil
    from regolith_sim.coupling import footpad_grid as fg
    from regolith_sim.coupling.particle_contact import ParticlePadContact, sphere_segment
    from regolith_sim.verification.punch import soil_box

    wp.config.quiet = True
    soil_cfg = Soil.parse({"preset": soil, **(soil_keys or {})})
    n_cells = int(round(block / h))
    model, state, solver, info = soil_box(soil_cfg, (n_cells * h, n_cells * h), n_cells * h, h,
                                          void_height=max(0.3, 4 * h), symmetry="quarter", device=device,
                                          settle=False, ppc=ppc, sides=sides, bottom=bottom)
    if bulk_viscosity is not None:
        solver.config.bulk_viscosity_linear, solver.config.bulk_viscosity_quadratic = bulk_viscosity
    solver.g2p_mode = g2p
    solver.capture_boundary_reactions(state)
    solver.config.cfl = cfl
    cx, cy = info["axis_xy"]
    zs = float(info["surface_z"])
    shape = sphere_segment(**PAD)
    v0 = math.sqrt(max(speed**2 - 2.0 * G * (gap - 0.01), 0.0))  # `speed` 1 cm above the surface
    L = LegLander(zs + gap + shape.reach, v0, (cx, cy), model.device)
    if contact == "particle":
        col = ParticlePadContact(L, [shape], [[0.0, 0.0, 1.0]], model, friction=friction, midstep=midstep,
                                 stiffness_scale=stiffness_scale, particle_spacing=h / ppc)
    elif contact == "grid":
        col = fg.FootpadGridContact(L, [fg.pad_geom(**PAD)], [[0.0, 0.0, 1.0]], model, friction=friction,
                                    skip_free_steps=True)
    else:
        raise ValueError(f"contact: {contact!r} (allowed: particle | grid)")
    solver.contacts.append(col)
    rows = []
    t, i, dt = 0.0, 0, 0.0
    t0 = time.perf_counter()
    while t < duration - 1e-12:
        if i % 50 == 0:
            solver.sort_particles(state)
        if i % 10 == 0:
            dt = min(solver.stable_dt(state), cfl * h / max(abs(L.s[3]), 1e-6))
        solver.step(state, state, dt)
        t += dt
        i += 1
        w = float(col.omega_dt.numpy()[0]) if contact == "particle" else float("nan")
        if contact == "particle" and col.overflow():
            raise RuntimeError(f"contact list full at step {i} (h = {h} m): raise max_contacts")
        rows.append((t, Q * float(col.contact_mass.numpy()[0]), L.z0 + L.s[0] - shape.reach - zs, L.s[5], w))
        if i % 200 == 0 and not solver.check_finite(state)[0]:
            raise RuntimeError(f"soil state not finite at step {i} (h = {h} m, {contact} contact)")
    wall = time.perf_counter() - t0
    st = np.asarray(rows)
    rec = np.asarray(L.rec)
    tu = np.arange(0.0, rec[-1, 0], 2e-5)  # 50 kHz for the filter
    f180 = cfc_filter(np.interp(tu, rec[:, 0], rec[:, 1]), 5e4, 180.0)
    touch = int(np.argmax(st[:, 2] <= 0.0)) if np.any(st[:, 2] <= 0.0) else len(st) - 1
    out = dict(soil=soil, h=h, contact=contact, gap=gap, cfl=cfl, midstep=midstep, particles=int(state.n), steps=i,
               wall_s=round(wall, 2), peak_axial_N=float(rec[:, 1].max()), peak_axial_cfc180_N=float(f180.max()),
               penetration_m=float(-st[:, 2].min()), rebound_mps=float(max(st[:, 3].max(), 0.0)),
               omega_dt_max=float(np.nanmax(st[:, 4])) if contact == "particle" else None,
               contact_mass_first_step_kg=float(st[0, 1]), body_speed_at_surface_mps=float(-st[touch, 3]))
    extra = dict(soil_keys=dict(soil_keys or {}), stiffness_scale=stiffness_scale, ppc=ppc,
                 bulk_viscosity=list(bulk_viscosity) if bulk_viscosity else None, block=round(n_cells * h, 9),
                 sides=sides,
                 bottom=bottom, g2p=g2p, duration=duration)
    out.update({k: v for k, v in extra.items() if v != _DEFAULTS.get(k)})
    if diag:
        f = state.numpy()
        out.update(plastic_measures(f["x0"], f["eps_p"], f["volume0"]))
        out.update(rim_band(f["x0"], f["eps_p"], f["volume0"], (cx, cy), zs))
        np.savez_compressed(diag, x0=f["x0"], x=f["x"], eps_p=f["eps_p"], volume0=f["volume0"], axis_xy=(cx, cy),
                            surface_z=zs, t=st[:, 0], pen=-st[:, 2], rec_t=rec[:, 0], rec_f=rec[:, 1], h=h)
    return out


_DEFAULTS = dict(soil_keys={}, stiffness_scale=1.0, ppc=2, bulk_viscosity=None, block=0.6, sides="absorbing",
                 bottom="absorbing", g2p="fast", duration=None)


def rim_band(x0, eps_p, volume0, axis_xy, surface_z, depth=(0.02, 0.05), r_search=(0.08, 0.3)) -> dict:
    """The shear band under the pad rim: the radial profile of the equivalent plastic
    strain (mean per radial bin of one particle spacing, particles at ``depth`` m below
    the initial surface in the initial configuration; the window is widened to hold the
    top particle layer at coarse cell sizes), its peak value and radius in ``r_search``
    (m) and its full width at half the peak (m)."""
    x0 = np.asarray(x0, dtype=np.float64)
    e = np.asarray(eps_p, dtype=np.float64)
    dp = float(np.cbrt(np.min(volume0)))
    r = np.hypot(x0[:, 0] - axis_xy[0], x0[:, 1] - axis_xy[1])
    z = surface_z - x0[:, 2]
    lo, hi = (depth[0], depth[1]) if 1.01 * dp <= depth[1] else (0.4 * dp, 1.01 * dp)
    m = (z > lo) & (z < hi) & (r < r_search[1] + 0.2)
    edges = np.arange(0.0, r_search[1] + 0.2 + dp, dp)
    idx = np.digitize(r[m], edges) - 1
    n = np.bincount(idx, minlength=len(edges))[: len(edges) - 1]
    prof = (np.bincount(idx, weights=e[m], minlength=len(edges))[: len(edges) - 1] / np.maximum(n, 1))
    rc = 0.5 * (edges[:-1] + edges[1:])
    sel = np.flatnonzero((rc > r_search[0]) & (rc < r_search[1]))
    i = int(sel[np.argmax(prof[sel])])
    half = 0.5 * prof[i]

    def edge(step):
        j = i
        while 0 <= j + step < len(prof) and prof[j + step] > half:
            j += step
        k = j + step
        if not 0 <= k < len(prof):
            return rc[j]
        return rc[j] + step * dp * (prof[j] - half) / (prof[j] - prof[k])

    return dict(band_peak_eps_p=float(prof[i]), band_radius_m=float(rc[i]), band_fwhm_m=float(edge(1) - edge(-1)))


def plastic_measures(x0, eps_p, volume0) -> dict:
    """Plastic-strain measures of the final state (quarter block): the largest and the
    99.9th-percentile equivalent plastic strain, the plastic volume ``V(eps_p > e)`` for
    e = 0.05, 0.2, the participation volume ``(Σ ε V)² / Σ ε² V`` (m³, quarter: how much
    soil carries the plastic strain; it shrinks ∝ h where the strain localises in bands
    of width ∝ h) and ``Σ ε V`` (m³)."""
    e = np.asarray(eps_p, dtype=np.float64)
    v = np.asarray(volume0, dtype=np.float64)
    s1, s2 = float(np.sum(e * v)), float(np.sum(e * e * v))
    return dict(eps_p_max=float(e.max()), eps_p_p999=float(np.quantile(e, 0.999)),
                plastic_volume_005_m3=float(v[e > 0.05].sum()), plastic_volume_02_m3=float(v[e > 0.2].sum()),
                participation_volume_m3=s1 * s1 / s2 if s2 > 0 else 0.0, eps_p_volume_integral_m3=s1)


def _number(v: str):
    try:
        return float(v)
    except ValueError:
        return v


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--h", type=float, nargs="+", default=[0.1, 0.05, 0.025], help="cell sizes (m)")
    ap.add_argument("--soil", default="soil3")
    ap.add_argument("--contact", default="particle", choices=["particle", "grid"])
    ap.add_argument("--speed", type=float, default=2.0, help="m/s, 1 cm above the surface")
    ap.add_argument("--gap", default="0.01", help="m, pad above the surface at release, or '2h+0.01'")
    ap.add_argument("--cfl", type=float, default=0.3)
    ap.add_argument("--duration", type=float, default=0.1, help="s")
    ap.add_argument("--start-pivot", action="store_true", help="particle contact at the start-of-step pivot")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--soil-key", action="append", default=[], metavar="KEY=VALUE",
                    help="soil key over the preset, file units (repeat), e.g. dilatancy_angle=10")
    ap.add_argument("--alpha", type=float, default=1.0, help="penalty stiffness k = alpha E d_p")
    ap.add_argument("--ppc", type=int, default=2, help="particles per cell and axis")
    ap.add_argument("--bulk-viscosity", type=float, nargs=2, default=None, metavar=("B1", "B2"))
    ap.add_argument("--block", type=float, default=0.6, help="m, modelled block width and depth")
    ap.add_argument("--sides", default="absorbing", choices=["absorbing", "roller", "fixed"])
    ap.add_argument("--bottom", default="absorbing", choices=["absorbing", "roller", "fixed"])
    ap.add_argument("--g2p", default="fast", choices=["fast", "reference"])
    ap.add_argument("--diag", default=None, help="folder: write the final particles per h as npz and the "
                    "plastic-strain measures into the results")
    ap.add_argument("--json", default=None, help="append the results (one JSON line each) to this file")
    a = ap.parse_args(argv)
    print(f"{'h m':>7} {'peak kN':>8} {'CFC180':>8} {'pen cm':>7} {'rebound':>8} {'w dt':>6} {'m0 kg':>6} "
          f"{'v touch':>8} {'steps':>6} {'wall s':>7}")
    for h in a.h:
        gap = 2 * h + 0.01 if a.gap.replace(" ", "") == "2h+0.01" else float(a.gap)
        keys = {k: _number(v) for k, v in (kv.split("=", 1) for kv in a.soil_key)}
        diag = None
        if a.diag:
            Path(a.diag).mkdir(parents=True, exist_ok=True)
            opts = dict(a=a.alpha, cfl=a.cfl, ppc=a.ppc, bv=a.bulk_viscosity, block=a.block, sides=a.sides,
                        bottom=a.bottom, g2p=a.g2p, contact=a.contact, gap=a.gap)
            dflt = dict(a=1.0, cfl=0.3, ppc=2, bv=None, block=0.6, sides="absorbing", bottom="absorbing",
                        g2p="fast", contact="particle", gap="0.01")
            tag = "_".join([a.soil, f"h{h:g}"] + [f"{k}{v}" for k, v in keys.items()]
                           + [f"{k}{v}".replace(" ", "") for k, v in opts.items() if v != dflt[k]])
            diag = str(Path(a.diag) / f"{tag}.npz")
        r = run(a.soil, h, a.contact, a.speed, gap, a.cfl, a.duration, not a.start_pivot, device=a.device,
                soil_keys=keys, stiffness_scale=a.alpha, ppc=a.ppc,
                bulk_viscosity=tuple(a.bulk_viscosity) if a.bulk_viscosity else None, block=a.block,
                sides=a.sides, bottom=a.bottom, g2p=a.g2p, diag=diag)
        w = f"{r['omega_dt_max']:6.3f}" if r["omega_dt_max"] is not None else f"{'-':>6}"
        print(f"{h:7.4f} {r['peak_axial_N'] / 1e3:8.3f} {r['peak_axial_cfc180_N'] / 1e3:8.3f} "
              f"{100 * r['penetration_m']:7.3f} {r['rebound_mps']:8.3f} {w} {r['contact_mass_first_step_kg']:6.2f} "
              f"{r['body_speed_at_surface_mps']:8.3f} {r['steps']:6d} {r['wall_s']:7.1f}", flush=True)
        if diag:
            print(f"        eps_p max {r['eps_p_max']:.3f}  p99.9 {r['eps_p_p999']:.3f}  V(>0.05) "
                  f"{1e3 * r['plastic_volume_005_m3']:.3f} L  V(>0.2) {1e3 * r['plastic_volume_02_m3']:.3f} L  "
                  f"participation {1e3 * r['participation_volume_m3']:.3f} L  rim band: peak "
                  f"{r['band_peak_eps_p']:.3f} at r = {r['band_radius_m']:.3f} m, FWHM {100 * r['band_fwhm_m']:.2f} cm",
                  flush=True)
        if a.json:
            with open(a.json, "a") as f:
                f.write(json.dumps(r) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
