"""The recorder of a run: time-series rows (true frame), maxima, tip-over and the energy
budget of the lander (:class:`Recorder`), the legs' high-rate load record
(:class:`ForceRecord`), and the run's output files (:func:`write_outputs`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from regolith_sim.config.case import CaseConfig
from regolith_sim.config.errors import ConfigError
from regolith_sim.config.resolved import resolved_case_files
from regolith_sim.io.atomic import atomic_write_text
from regolith_sim.io.filters import cfc_label
from regolith_sim.io.force_record import CFC_PEAK, FORCE_RECORD_FILE, record_peaks, write_force_record
from regolith_sim.io.summary import leg_summary, strut_summary, write_summary
from regolith_sim.io.timeseries import TimeseriesWriter
from regolith_sim.lander.dynamics import MAX_LEGS, N_MEMBERS, LanderIntegrator, LanderState, quat_to_matrix
from regolith_sim.lander.model import REPORTED_STRUTS, STRUT_NAMES, LanderModel
from regolith_sim.lander.samples import host_views, read_samples
from regolith_sim.lander.support import polygon_margin

from . import frames
from .errors import SimulationError
from .placement import Placement

__all__ = ["G0", "SAMPLE_RATE_RANGE", "Recorder", "ForceRecord", "record_capacity", "write_outputs",
           "boulder_columns"]

G0 = 9.80665  # m/s^2, for accelerations in g
#: allowed sample rates of the load record, Hz (at least 10 kHz: CFC 180 needs 3 kHz, and
#: a sample must span several lander sub-steps for its mean to stand for the interval)
SAMPLE_RATE_RANGE = (1.0e4, 2.0e5)
#: s, the end of a run over which the tilt rate is measured, and the rate (deg/s) under which
#: a lander that has not tipped counts as stable (faster: see Recorder.tilt_energy_ratio)
SETTLE_WINDOW_S = 0.1
SETTLED_TILT_RATE_DEG_S = 2.0
SETTLED_SPEED_MPS = 0.05  # m/s, the body's speed under which a stable lander is at rest (settled)
_CHANNELS = ("t_end", "duration", "axial", "bend", "pad_f")


def boulder_columns(n_free: int) -> list[str]:
    """Time-series columns of ``n_free`` free boulders (true frame): centre of mass (m),
    speed (m/s) and the angle it has turned through from its start (deg)."""
    return [f"boulder{j}_{c}" for j in range(1, n_free + 1)
            for c in ("x_m", "y_m", "z_m", "speed_mps", "rotation_deg")]


def _turned_deg(q: np.ndarray) -> float:
    """deg, the rotation angle of the unit quaternion ``q`` (x, y, z, w)."""
    return float(np.degrees(2.0 * math.atan2(float(np.linalg.norm(q[:3])), abs(float(q[3])))))


def record_capacity(sample_rate: float, window: float) -> int:
    """Samples per lander the record's device buffer holds: every sample that can close
    within ``window`` s between two drains, ``ceil(rate * window) + 2`` (a bin closes at
    the first sub-step end at or past its edge, so a window holds at most
    ``rate * window + 1`` closed bins)."""
    return int(math.ceil(float(sample_rate) * float(window))) + 2


class ForceRecord:
    """The legs' loads of a one-lander state at ``sample_rate`` (Hz) on the device
    (:mod:`regolith_sim.lander.samples`), drained to the host by :meth:`drain` (the
    recorder calls it at every output row).

    ``window`` (s): the longest simulated time between two drains; the device buffer holds
    :func:`record_capacity` samples, so it cannot overflow while the drains come at least
    that often (a run whose drains come later stops with a one-line SimulationError).
    ``R`` rotates the pad force from the kernel's frame into the reported one (true frame).
    Bad rates or windows are one-line ConfigErrors naming ``output.sample_rate``."""

    def __init__(self, integrator: LanderIntegrator, state: LanderState, sample_rate: float, window: float,
                 n_legs: int, R: np.ndarray | None = None):
        lo, hi = SAMPLE_RATE_RANGE
        rate = float(sample_rate)
        if not (math.isfinite(rate) and lo <= rate <= hi):
            raise ConfigError(f"{sample_rate!r} is out of range (allowed: {lo:g} <= sample_rate <= {hi:g} Hz)",
                              field="output.sample_rate")
        if not (math.isfinite(window) and window > 0.0):
            raise ConfigError(f"drain interval {window!r} s is out of range (allowed: > 0 s, the output row "
                              f"interval)", field="output.timeseries_rate")
        if state.n != 1:
            raise ValueError(f"ForceRecord records one lander, the state holds {state.n}")
        self.integrator, self.state = integrator, state
        self.sample_rate, self.window, self.n_legs = rate, float(window), int(n_legs)
        self.capacity = record_capacity(rate, window)
        self.R = np.eye(3) if R is None else np.asarray(R, dtype=np.float64)
        integrator.set_sample_record(rate, self.capacity)
        self._chunks: list[dict[str, np.ndarray]] = []
        # a host (CPU) lander: read the counters through numpy views of the device arrays
        self._views = None
        self._buf = (integrator.samples, host_views(integrator.samples))
        if integrator.device.is_cpu:
            self._views = (state.smp_count, state.smp_lost, state.smp_count.numpy(), state.smp_lost.numpy())

    def drain(self, t: float | None = None) -> int:
        """Moves the closed samples from the device to the host; returns how many. Raises
        a SimulationError if any found the buffer full since the last drain."""
        st, buf = self.state, self.integrator.samples
        v = self._views
        if v is not None and v[0] is st.smp_count and v[1] is st.smp_lost:
            count, lost_a = v[2], v[3]
        else:
            count, lost_a = st.smp_count.numpy(), st.smp_lost.numpy()
        if int(count[0]) == 0:
            return 0
        lost = int(lost_a[0])
        if lost:
            raise SimulationError(
                f"load record: {int(count[0])} samples closed since the last drain, {lost} more than its buffer of "
                f"{self.capacity} ({self.sample_rate:g} Hz x {self.window:g} s)", time=t,
                quantity="legs' load record", advice="write output rows more often ([output] timeseries_rate) or "
                                                     "lower [output] sample_rate")
        m = int(count[0])
        if self._buf[0] is not buf:
            self._buf = (buf, host_views(buf))
        chunk = read_samples(buf, count, self.n_legs, views=self._buf[1])
        chunk["pad_f"] = chunk["pad_f"] @ self.R.T
        self._chunks.append(chunk)
        if v is not None and v[0] is st.smp_count:
            count[0] = 0
        else:
            st.smp_count.zero_()
        return m

    def _open_bin(self) -> dict[str, np.ndarray] | None:
        """The open bin as a last, shorter sample (None if empty); leaves it open."""
        st = self.state
        span = float(st.smp_time.numpy()[0])
        if not span > 0.0:
            return None
        nl = self.n_legs
        return {"t_end": np.array([float(st.smp_clock.numpy()[0])]), "duration": np.array([span]),
                "axial": st.smp_axial.numpy()[None, :nl].astype(np.float64) / span,
                "bend": st.smp_bend.numpy()[None, :nl].astype(np.float64) / span,
                "pad_f": (st.smp_pad_f.numpy()[None, :nl].astype(np.float64) / span) @ self.R.T}

    def record(self) -> dict[str, np.ndarray]:
        """The whole record so far (drained now, the open bin appended as a shorter last
        sample): ``t_end``, ``duration`` (m,) s; ``axial`` (m, legs) N; ``bend`` (m, legs, 3)
        N m; ``pad_f`` (m, legs, 3) N, reported frame."""
        self.drain()
        if len(self._chunks) > 1:  # consolidate once; later calls reuse it
            self._chunks = [{k: np.concatenate([p[k] for p in self._chunks]) for k in _CHANNELS}]
        parts = list(self._chunks)
        tail = self._open_bin()
        if tail is not None:
            parts.append(tail)
        return {k: np.concatenate([p[k] for p in parts]) for k in _CHANNELS} if parts else self._empty()

    def _empty(self) -> dict[str, np.ndarray]:
        nl = self.n_legs
        return {"t_end": np.zeros(0), "duration": np.zeros(0), "axial": np.zeros((0, nl)),
                "bend": np.zeros((0, nl, 3)), "pad_f": np.zeros((0, nl, 3))}

    def peaks(self, cfc: float = CFC_PEAK) -> list[dict[str, Any]]:
        """Per leg the CFC-filtered peaks of the record (:func:`regolith_sim.io.force_record.record_peaks`)."""
        return record_peaks(self.record(), self.sample_rate, cfc)

    def info(self, cfc: float = CFC_PEAK) -> dict[str, Any]:
        """The summary's ``record`` block."""
        rec = self.record()
        return {"sample_rate_Hz": self.sample_rate, "samples": int(rec["t_end"].size), "filter": cfc_label(cfc),
                "filter_standard": "SAE J211-1 / ISO 6487", "file": FORCE_RECORD_FILE}

    # -- checkpoints ---------------------------------------------------------------------
    def checkpoint_arrays(self) -> dict[str, np.ndarray]:
        """The drained samples (after draining the device buffer) as ``record.<channel>`` arrays."""
        self.drain()
        if self._chunks:
            whole = {k: np.concatenate([p[k] for p in self._chunks]) for k in _CHANNELS}
        else:
            whole = self._empty()
        self._chunks = [whole]
        return {f"record.{k}": v for k, v in whole.items()}

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        """The drained samples of a checkpoint (``arrays`` without the ``recorder.`` prefix)."""
        if "record.t_end" in arrays:
            self._chunks = [{k: np.asarray(arrays[f"record.{k}"], dtype=np.float64) for k in _CHANNELS}]
        else:
            self._chunks = []


def _total_com(model: LanderModel, x_body, node_x) -> np.ndarray:
    m = model.body_mass * x_body
    for k, leg in enumerate(model.legs):
        m = m + leg.pad_mass * node_x[k, 1]
        if not leg.knee_at_pad:
            m = m + leg.knee_mass * node_x[k, 0]
    return m / model.total_mass


@dataclass
class Recorder:
    """Turns lander state snapshots into ``timeseries.csv`` rows (true frame) and keeps the
    run's maxima, tip-over flag and energy budget for ``summary.json``.

    A row holds the positions, attitude, velocities of the body, strokes and energies at the
    row time, and the **means over the output interval** ending at it of the footpad
    velocities, pad forces, penetrations, primary-strut loads (axial force, knee bending
    moment) and strut forces (time integrals kept by the integrator, reset at every written
    row), so the kHz vibration of the pads is not aliased into the rows. The first row
    (t = 0) has the instantaneous values. Rows are written for one lander of a batch at a
    time (the means are reset for the whole batch)."""

    model: LanderModel
    placement: Placement
    index: int = 0  # lander index in the batch
    writer: TimeseriesWriter | None = None
    tipped: bool = False
    touched: bool = False
    min_margin: float = math.inf
    max_acc_g: float = 0.0
    max_abs_error: float = 0.0
    max_pe_drop: float = 0.0
    e0: float | None = None
    pe0: float = 0.0
    ke0: float = 0.0
    last_v: np.ndarray | None = None
    last_t: float | None = None
    final_tilt: float = 0.0
    tilt_history: list = field(default_factory=list)  # (t s, tilt deg) of the last SETTLE_WINDOW_S
    final_margin: float = math.nan  # m, centre of mass to the edge of the pads' polygon at the last row
    final_com_height: float = math.nan  # m, centre of mass above the pads' mean height at the last row
    final_speed: float = 0.0  # m/s, the body's speed at the last row
    rows: int = 0
    interval_means: bool = True  # False: instantaneous values at the row time (aliased vibration)
    record: ForceRecord | None = None  # the legs' load record, drained at every row
    rebound_speed: float = 0.0  # m/s, largest upward body speed at a row after the first touchdown
    _cols: list[str] = field(default_factory=list)

    def __post_init__(self):
        surf = self.placement.surface
        self._free = len(surf.free) if surf is not None else 0  # free boulders: their columns and summary
        self._last_state = None  # the state of the last snapshot (not a field: no checkpoint scalar)
        if self.writer is None:
            self.writer = TimeseriesWriter(self.model.n_legs, extra_columns=boulder_columns(self._free))

    def snapshot(self, state: LanderState, t: float, write_row: bool = True) -> dict[str, Any]:
        self._last_state = state
        i, nl = self.index, self.model.n_legs
        R_st = self.placement.R_ts.T  # slope -> true
        x = state.body_x.numpy()[i].astype(np.float64)
        v = state.body_v.numpy()[i].astype(np.float64)
        q = state.body_q.numpy()[i].astype(np.float64)
        nodes_x = state.node_x.numpy().reshape(state.n, MAX_LEGS, 2, 3)[i].astype(np.float64)
        nodes_v = state.node_v.numpy().reshape(state.n, MAX_LEGS, 2, 3)[i].astype(np.float64)
        pen = state.pad_pen.numpy().reshape(state.n, MAX_LEGS)[i].astype(np.float64)
        en = state.energy.numpy()[i].astype(np.float64)
        R_true = R_st @ quat_to_matrix(q)
        att = frames.euler_zyx(R_true @ self.placement.R_base.T)
        self.final_tilt = frames.tilt_deg(R_true)
        self.tilt_history.append((float(t), self.final_tilt))
        self.final_speed = float(np.linalg.norm(v))
        while self.tilt_history and self.tilt_history[0][0] < t - SETTLE_WINDOW_S:
            self.tilt_history.pop(0)
        g_true = R_st @ self.placement.gravity
        # body acceleration without gravity: mean over the last output interval
        acc = np.full(3, np.nan)
        if self.last_v is not None and t > self.last_t:
            acc = R_st @ ((v - self.last_v) / (t - self.last_t)) - g_true
            self.max_acc_g = max(self.max_acc_g, float(np.linalg.norm(acc)) / G0)
        self.last_v, self.last_t = v, t
        # stability: projected centre of mass and footpads along true gravity
        com_t = R_st @ _total_com(self.model, x, nodes_x)
        pads_t = nodes_x[:nl, 1] @ R_st.T
        contact = pen[:nl] > 0.0
        if contact.any():
            self.touched = True
        margin_contact = polygon_margin(com_t[:2], pads_t[contact][:, :2]) if contact.sum() >= 3 else math.nan
        if self.touched:
            self.rebound_speed = max(self.rebound_speed, float((R_st @ v)[2]))
            m_all = polygon_margin(com_t[:2], pads_t[:, :2])
            self.final_margin, self.final_com_height = float(m_all), float(com_t[2] - pads_t[:, 2].mean())
            self.min_margin = min(self.min_margin, m_all)
            if m_all < 0.0:
                self.tipped = True
        # energies
        ke, pe_g, el = en[0], en[1], en[2]
        absorbed = en[3] + en[4]
        dissipated = en[5] + en[6]
        if self.e0 is None:
            self.e0, self.pe0, self.ke0 = ke + pe_g + el, pe_g, ke
        self.max_pe_drop = max(self.max_pe_drop, self.pe0 - pe_g)
        err = ke + pe_g + el + absorbed + dissipated - self.e0 - en[7]
        self.max_abs_error = max(self.max_abs_error, abs(err))
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(en))):
            raise SimulationError("lander state is not finite", time=t, quantity="body position / energy",
                                  advice="reduce [integrator] substep or check strut and contact stiffnesses")
        if not write_row:
            return {}
        if self.record is not None:
            self.record.drain(t)
        row: dict[str, Any] = {"time_s": t}
        for a, val in zip("xyz", R_st @ x):
            row[f"body_{a}_m"] = val
        row["body_roll_deg"], row["body_pitch_deg"], row["body_yaw_deg"] = att[2], att[1], att[0]
        for a, val in zip("xyz", R_st @ v):
            row[f"body_v{a}_mps"] = val
        for a, val in zip("xyz", acc / G0):
            row[f"body_a{a}_g"] = val
        row["body_acc_g"] = float(np.linalg.norm(acc)) / G0
        pf = state.pad_force.numpy().reshape(state.n, MAX_LEGS, 3)[i].astype(np.float64)
        slide = state.pad_slide.numpy().reshape(state.n, MAX_LEGS)[i]
        axial = state.leg_axial.numpy().reshape(state.n, MAX_LEGS)[i]
        bend = state.leg_bend.numpy().reshape(state.n, MAX_LEGS)[i]
        sf = state.strut_force.numpy().reshape(state.n, MAX_LEGS, N_MEMBERS)[i]
        pv = nodes_v[:, 1]
        pen_row = pen
        means = state.mean_outputs(reset=True) if state.acc_time is not None else None
        if not self.interval_means:
            means = None
        if means is not None:
            pv, pf, pen_row = means["pad_v"][i], means["pad_f"][i], means["pad_pen"][i]
            axial, bend, sf = means["leg_axial"][i], means["leg_bend"][i], means["strut_force"][i]
        ss = state.strut_stroke.numpy().reshape(state.n, MAX_LEGS, N_MEMBERS)[i]
        sw = state.strut_work.numpy().reshape(state.n, MAX_LEGS, N_MEMBERS)[i]
        for k in range(nl):
            p = f"leg{k + 1}_"
            for a, val in zip("xyz", pads_t[k]):
                row[p + f"pad_{a}_m"] = val
            for a, val in zip("xyz", R_st @ pv[k]):
                row[p + f"pad_v{a}_mps"] = val
            for a, val in zip("xyz", R_st @ pf[k]):
                row[p + f"pad_f{a}_N"] = val
            row[p + "penetration_m"] = max(pen_row[k], 0.0)
            row[p + "sliding_m"] = slide[k]
            row[p + "axial_compression_N"] = axial[k]
            row[p + "bending_moment_Nm"] = bend[k]
            for s in REPORTED_STRUTS:
                j = STRUT_NAMES.index(s)
                row[p + f"{s}_force_N"] = sf[k, j]
                row[p + f"{s}_stroke_m"] = ss[k, j]
                row[p + f"{s}_energy_J"] = sw[k, j]
        if self._free:
            fb = state.free_bodies(self._free)
            for j in range(self._free):
                p = f"boulder{j + 1}_"
                for a, val in zip("xyz", R_st @ fb["x"][i, j]):
                    row[p + f"{a}_m"] = val
                row[p + "speed_mps"] = float(np.linalg.norm(fb["v"][i, j]))
                row[p + "rotation_deg"] = _turned_deg(fb["q"][i, j])
        row["stability_margin_m"] = margin_contact
        row["energy_kinetic_J"] = ke
        row["energy_potential_J"] = pe_g - self.pe0 + el
        row["energy_absorbed_J"] = absorbed
        row["energy_dissipated_J"] = dissipated
        row["energy_error_J"] = err
        self.writer.add_row(row)
        self.rows += 1
        return row

    def free_boulder_summary(self, state: LanderState) -> list[dict[str, Any]]:
        """Per free boulder (true frame): its ``[[boulders]]`` index, mass, start and final
        centre of mass (m), final speed (m/s), the angle it has turned through (deg),
        largest displacement from the start (m), largest speed (m/s) and largest pad force
        on it (N)."""
        surf = self.placement.surface
        R_st = self.placement.R_ts.T
        fb = state.free_bodies(self._free)
        i = self.index
        out = []
        for j, spec in enumerate(surf.free):
            out.append({"boulder": int(surf.free_index[j]), "mass_kg": float(spec.mass),
                        "radius_m": float(spec.radius),
                        "initial_position_m": (R_st @ fb["home"][i, j]).tolist(),
                        "final_position_m": (R_st @ fb["x"][i, j]).tolist(),
                        "final_speed_mps": float(np.linalg.norm(fb["v"][i, j])),
                        "final_rotation_deg": _turned_deg(fb["q"][i, j]),
                        "max_displacement_m": float(fb["max_disp"][i, j]),
                        "max_speed_mps": float(fb["max_speed"][i, j]),
                        "max_pad_force_N": float(fb["max_force"][i, j])})
        return out

    def energy_scale(self) -> float:
        """Initial kinetic energy plus the largest potential energy released, J."""
        return max(self.ke0 + self.max_pe_drop, 1e-12)

    def energy_budget(self, state: LanderState) -> dict[str, float]:
        en = state.energy.numpy()[self.index].astype(np.float64)
        return {
            "initial_kinetic_J": self.ke0,
            "potential_released_max_J": self.max_pe_drop,
            "final_kinetic_J": en[0],
            "final_potential_change_J": en[1] - self.pe0,
            "final_elastic_J": en[2],
            "absorbed_struts_J": en[3],
            "strut_damping_J": en[4],
            "contact_damping_J": en[5],
            "friction_J": en[6],
            "external_work_J": en[7],
            "max_abs_error_J": self.max_abs_error,
            "closure_error_rel": self.max_abs_error / self.energy_scale(),
        }

    def leg_summaries(self, state: LanderState) -> list[dict[str, Any]]:
        i, nl = self.index, self.model.n_legs

        def r(a, shape):
            return a.numpy().reshape((state.n,) + shape)[i].astype(np.float64)

        smax = r(state.strut_max_stroke, (MAX_LEGS, N_MEMBERS))
        smin = r(state.strut_min_stroke, (MAX_LEGS, N_MEMBERS))
        pc = r(state.strut_pc, (MAX_LEGS, N_MEMBERS))
        pt = r(state.strut_pt, (MAX_LEGS, N_MEMBERS))
        work = r(state.strut_work, (MAX_LEGS, N_MEMBERS))
        fmax = r(state.strut_max_force, (MAX_LEGS, N_MEMBERS))
        fmin = r(state.strut_min_force, (MAX_LEGS, N_MEMBERS))
        axial = r(state.leg_max_axial, (MAX_LEGS,))
        bend = r(state.leg_max_bend, (MAX_LEGS,))
        pad = r(state.pad_max_force, (MAX_LEGS,))
        pen = r(state.pad_max_pen, (MAX_LEGS,))
        slide = r(state.pad_slide, (MAX_LEGS,))
        peaks = self.record.peaks() if self.record is not None else [{} for _ in range(nl)]
        out = []
        for k in range(nl):
            leg = self.model.legs[k]
            struts = []
            for s in REPORTED_STRUTS:
                j = STRUT_NAMES.index(s)
                sp = leg.struts[s]
                stroke = max(abs(smax[k, j]), abs(smin[k, j]))
                margin = None
                if leg.bottom_strokes.get(s) is not None:
                    margin = leg.bottom_strokes[s] - pc[k, j]
                    if sp.tension_mode == 1:
                        margin = min(margin, sp.tension_bottom_stroke - pt[k, j])
                struts.append(strut_summary(s, stroke, margin, work[k, j], max(fmax[k, j], 0.0),
                                            max(-fmin[k, j], 0.0)))
            out.append(leg_summary(k + 1, max(axial[k], 0.0), bend[k], max(pen[k], 0.0), slide[k], struts,
                                   max_pad_force_N=pad[k], filtered=peaks[k]))
        return out

    def final_tilt_rate(self) -> float:
        """deg/s: the slope of the least-squares line through the tilt of the last
        ``SETTLE_WINDOW_S`` of rows (> 0: tilting further); 0 with fewer than 3 rows."""
        if len(self.tilt_history) < 3:
            return 0.0
        tt, a = np.array(self.tilt_history).T
        if tt[-1] - tt[0] <= 0.0:
            return 0.0
        return float(np.polyfit(tt - tt[-1], a, 1)[0])

    def tilt_energy_ratio(self) -> float:
        """The kinetic energy of the final tilting over the energy that tips the lander over
        the nearest edge of its pads' polygon: ``½ (I + M R²) ω² / (M g (R − H))``, ``ω`` the
        final tilt rate (rad/s), ``H`` the centre of mass's height above the pads, ``R =
        sqrt(H² + m²)`` its distance to the edge at margin ``m`` (the rise it needs to pass
        over the edge), ``I`` the largest principal body inertia (kg m²). Under 1 the lander
        cannot tip over from its present motion alone; inf before touchdown or without margin."""
        w = math.radians(max(self.final_tilt_rate(), 0.0))
        m, h = self.final_margin, self.final_com_height
        if not (math.isfinite(m) and math.isfinite(h)) or m <= 0.0:
            return math.inf
        g = float(np.linalg.norm(self.placement.gravity))
        mass = self.model.total_mass
        r = math.hypot(h, m)
        inertia = float(np.linalg.eigvalsh(np.asarray(self.model.body_inertia, dtype=np.float64)).max())
        barrier = mass * g * (r - h)
        return 0.5 * (inertia + mass * r * r) * w * w / barrier if barrier > 0.0 else math.inf

    @property
    def stable(self) -> bool:
        """Not tipped, and either not tilting further (``final_tilt_rate() <
        SETTLED_TILT_RATE_DEG_S``; a lander righting itself counts) or tilting with too little
        energy to pass over the edge of its pads (:meth:`tilt_energy_ratio` < 1)."""
        if self.tipped:
            return False
        return self.final_tilt_rate() < SETTLED_TILT_RATE_DEG_S or self.tilt_energy_ratio() < 1.0

    @property
    def settled(self) -> bool:
        """:attr:`stable` and at rest: the body slower than ``SETTLED_SPEED_MPS`` at the end."""
        return self.stable and self.final_speed < SETTLED_SPEED_MPS

    def summary_extra(self) -> dict[str, Any]:
        """Keys the recorder adds to ``summary.json``: ``rebound_speed_mps``,
        ``final_tilt_rate_deg_s``, ``final_tilt_energy_ratio`` (:meth:`tilt_energy_ratio`; inf
        is written as null), ``final_speed_mps`` and ``settled`` (:attr:`settled`), with free
        boulders ``free_boulders`` (:meth:`free_boulder_summary`) and, with a load record, the
        ``record`` block."""
        out: dict[str, Any] = {"rebound_speed_mps": self.rebound_speed if self.touched else None,
                               "final_tilt_rate_deg_s": self.final_tilt_rate(),
                               "final_tilt_energy_ratio": self.tilt_energy_ratio() if not self.tipped else None,
                               "final_speed_mps": self.final_speed, "settled": self.settled}
        if self._free and self._last_state is not None:
            out["free_boulders"] = self.free_boulder_summary(self._last_state)
        if self.record is not None:
            out["record"] = self.record.info()
        return out


def write_outputs(case: CaseConfig, out_dir: str | Path, writer: TimeseriesWriter, summary: dict[str, Any],
                  record: ForceRecord | None = None) -> Path:
    """``timeseries.csv``, ``summary.json``, ``config.resolved.toml`` (with the lander and
    terrain files it names: :func:`regolith_sim.config.resolved.resolved_case_files`) and,
    with a ``record``, ``forces.npz`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    writer.write(out / "timeseries.csv")
    if record is not None:
        write_force_record(out / FORCE_RECORD_FILE, record.record(), record.sample_rate)
    for name, text in resolved_case_files(case).items():  # config.resolved.toml repeats the run
        atomic_write_text(out / name, text)
    write_summary(out / "summary.json", summary)
    return out
