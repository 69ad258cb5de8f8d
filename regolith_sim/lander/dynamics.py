"""Rigid-body + footpad dynamics of a batch of landers, sub-stepped in one Warp kernel.

Model (see docs/lander_geometry.md): one rigid body (centre of mass ``x``, attitude
quaternion ``q`` body -> world, velocity ``v``, angular momentum ``L`` in the world frame)
and, per leg, two point masses: the knee node ``K`` (lumped strut mass) and the footpad
``P`` (pinned, freely rotating pad: a point mass at the pivot with a spherical bottom).
Members: upper leg ``A-K``, secondaries ``B-K``, ``C-K`` (axial laws) and the primary
strut ``K-P`` (axial law along the axis ``A->K`` plus lateral bending stiffness); the
forces derive from the members' energies, so momentum and angular momentum are conserved
and the elastic part conserves energy.

Time integration: symplectic (semi-implicit) Euler with a sub-step ``dt`` far below the
period of the stiffest steel member; the rotation uses the exponential map of
``omega = R I^-1 R^T L``; friction is solved at velocity level (exact stiction). One kernel
thread advances one lander through all the sub-steps of a call (no host synchronisation
inside), so a call of ``advance`` is one launch for the whole batch. Within one call the
state is integrated as increments from its value at the start of the call, which keeps
float32 round-off of the small per-sub-step increments negligible.

World frame here = the simulation frame (the slope frame in rigid-ground mode): the ground
plane under pad k is ``z = plane_height[k]``; gravity is a per-lander vector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from regolith_sim.contact.rigid_ground import (
    GroundParams,
    ground_friction_force,
    ground_normal_force,
    make_ground_params,
    pad_penetration,
)

from .model import STRUT_NAMES, LanderModel
from .strut_params import StrutParams
from .struts import strut_eval

MAX_LEGS = 4
N_MEMBERS = 4  # upper, primary, secondary1, secondary2
N_ENERGY = 8  # kinetic, gravity potential, elastic, absorbed, strut damping, contact damping, friction, external work


@wp.struct
class BodyParams:
    mass: float
    inertia_inv: wp.mat33  # body frame, about the body's centre of mass
    inertia: wp.mat33
    n_legs: int
    gravity: wp.vec3  # m/s^2, world (simulation) frame


@wp.struct
class LegParams:
    a: wp.vec3  # hard points relative to the body's centre of mass, body frame
    b: wp.vec3
    c: wp.vec3
    radial: wp.vec3  # unit outward radial direction of the leg, body frame
    knee_mass: float
    pad_mass: float
    knee_at_pad: int
    bend_stiffness: float  # N/m
    pad_reach: float  # m
    plane_height: float  # m, ground plane height under this pad (slope frame)


@wp.func
def _axial(p: StrutParams, x1: wp.vec3, v1: wp.vec3, x2: wp.vec3, v2: wp.vec3, pc: float, pt: float):
    """Member from x1 to x2: returns (unit vector e, F, F_spring, s, s_dot, pc, pt, work, energy).
    A compressive force F > 0 pushes node 2 along +e and node 1 along -e."""
    d = x2 - x1
    l = wp.length(d)
    e = d / wp.max(l, 1.0e-9)
    s = p.length - l
    sdot = -wp.dot(v2 - v1, e)
    f, fs, pc2, pt2, w, en = strut_eval(p, s, sdot, pc, pt)
    return e, f, fs, s, sdot, pc2, pt2, w, en


@wp.func
def _record_member(m: int, f: float, s: float, last: bool, max_stroke: wp.array(dtype=float),
                   min_stroke: wp.array(dtype=float), max_force: wp.array(dtype=float),
                   min_force: wp.array(dtype=float), force: wp.array(dtype=float), stroke: wp.array(dtype=float)):
    """Extremes of member m's stroke (m) and axial force (N, compression positive) over
    the sub-steps; on the last sub-step also its present force and stroke."""
    max_stroke[m] = wp.max(max_stroke[m], s)
    min_stroke[m] = wp.min(min_stroke[m], s)
    max_force[m] = wp.max(max_force[m], f)
    min_force[m] = wp.min(min_force[m], f)
    if last:
        force[m] = f
        stroke[m] = s


@wp.kernel
def advance_kernel(
    body: wp.array(dtype=BodyParams),
    legs: wp.array(dtype=LegParams),
    struts: wp.array(dtype=StrutParams),
    ground: wp.array(dtype=GroundParams),
    body_x: wp.array(dtype=wp.vec3),
    body_q: wp.array(dtype=wp.quat),
    body_v: wp.array(dtype=wp.vec3),
    body_L: wp.array(dtype=wp.vec3),
    node_x: wp.array(dtype=wp.vec3),
    node_v: wp.array(dtype=wp.vec3),
    node_dx: wp.array(dtype=wp.vec3),
    node_dv: wp.array(dtype=wp.vec3),
    strut_pc: wp.array(dtype=float),
    strut_pt: wp.array(dtype=float),
    strut_force: wp.array(dtype=float),
    strut_stroke: wp.array(dtype=float),
    strut_work: wp.array(dtype=float),
    strut_max_stroke: wp.array(dtype=float),
    strut_min_stroke: wp.array(dtype=float),
    strut_max_force: wp.array(dtype=float),
    strut_min_force: wp.array(dtype=float),
    pad_contact: wp.array(dtype=int),
    pad_vimpact: wp.array(dtype=float),
    pad_force: wp.array(dtype=wp.vec3),
    pad_pen: wp.array(dtype=float),
    pad_max_pen: wp.array(dtype=float),
    pad_slide: wp.array(dtype=float),
    leg_axial: wp.array(dtype=float),
    leg_bend: wp.array(dtype=float),
    leg_max_axial: wp.array(dtype=float),
    leg_max_bend: wp.array(dtype=float),
    ext_force: wp.array(dtype=wp.vec3),
    ext_mass: wp.array(dtype=wp.mat33),
    ext_vref: wp.array(dtype=wp.vec3),
    energy: wp.array2d(dtype=float),
    acc_time: wp.array(dtype=float),
    acc_pad_v: wp.array(dtype=wp.vec3),
    acc_pad_f: wp.array(dtype=wp.vec3),
    acc_pen: wp.array(dtype=float),
    acc_axial: wp.array(dtype=float),
    acc_bend: wp.array(dtype=float),
    acc_strut_force: wp.array(dtype=float),
    n_sub: int,
    dt: float,
):
    i = wp.tid()
    bp = body[i]
    gp = ground[i]
    g = bp.gravity
    x0 = body_x[i]
    v0 = body_v[i]
    L0 = body_L[i]
    q0 = body_q[i]
    dx = wp.vec3(0.0, 0.0, 0.0)
    dv = wp.vec3(0.0, 0.0, 0.0)
    dL = wp.vec3(0.0, 0.0, 0.0)
    dq = wp.quat_identity()
    for k in range(bp.n_legs):
        node_dx[(i * MAX_LEGS + k) * 2] = wp.vec3(0.0, 0.0, 0.0)
        node_dx[(i * MAX_LEGS + k) * 2 + 1] = wp.vec3(0.0, 0.0, 0.0)
        node_dv[(i * MAX_LEGS + k) * 2] = wp.vec3(0.0, 0.0, 0.0)
        node_dv[(i * MAX_LEGS + k) * 2 + 1] = wp.vec3(0.0, 0.0, 0.0)
    # energy increments of this call
    e_abs = float(0.0)
    e_sdamp = float(0.0)
    e_cdamp = float(0.0)
    e_fric = float(0.0)
    e_ext = float(0.0)
    e_el = float(0.0)
    for step in range(n_sub + 1):
        integrate = step < n_sub
        last = step == n_sub
        q = dq * q0
        R = wp.quat_to_matrix(q)
        x = x0 + dx
        v = v0 + dv
        L = L0 + dL
        Iinv_w = R * bp.inertia_inv * wp.transpose(R)
        w = Iinv_w * L
        f_body = bp.mass * g
        t_body = wp.vec3(0.0, 0.0, 0.0)
        e_el_step = float(0.0)
        for k in range(bp.n_legs):
            lp = legs[i * MAX_LEGS + k]
            li = i * MAX_LEGS + k
            ik = li * 2
            ip = li * 2 + 1
            mi = li * N_MEMBERS
            A = x + R * lp.a
            B = x + R * lp.b
            C = x + R * lp.c
            vA = v + wp.cross(w, A - x)
            vB = v + wp.cross(w, B - x)
            vC = v + wp.cross(w, C - x)
            P = node_x[ip] + node_dx[ip]
            vP = node_v[ip] + node_dv[ip]
            K = P
            vK = vP
            if lp.knee_at_pad == 0:
                K = node_x[ik] + node_dx[ik]
                vK = node_v[ik] + node_dv[ik]
            fK = wp.vec3(0.0, 0.0, 0.0)
            fP = wp.vec3(0.0, 0.0, 0.0)
            axis = wp.vec3(0.0, 0.0, 0.0)
            f_primary = float(0.0)
            # --- upper leg A-K (or primary A-P when the knee is at the pad) ---
            m_first = mi
            if lp.knee_at_pad == 1:
                m_first = mi + 1
            sp = struts[m_first]
            e, f, fs, s, sdot, pc, pt, wk, en = _axial(sp, A, vA, K, vK, strut_pc[m_first], strut_pt[m_first])
            strut_pc[m_first] = pc
            strut_pt[m_first] = pt
            e_abs += wk
            e_el_step += en
            strut_work[m_first] = strut_work[m_first] + wk
            axis = e
            l_up = sp.length - s
            fK = fK + f * e
            f_body = f_body - f * e
            t_body = t_body + wp.cross(A - x, -f * e)
            if integrate:
                e_sdamp += (f - fs) * sdot * dt
                strut_work[m_first] = strut_work[m_first] + (f - fs) * sdot * dt
                acc_strut_force[m_first] = acc_strut_force[m_first] + f * dt
            _record_member(m_first, f, s, last, strut_max_stroke, strut_min_stroke, strut_max_force,
                           strut_min_force, strut_force, strut_stroke)
            if lp.knee_at_pad == 1:
                f_primary = f
            # --- primary strut K-P: axial along the axis A->K plus bending ---
            if lp.knee_at_pad == 0:
                m1 = mi + 1
                sp1 = struts[m1]
                r = P - K
                re = wp.dot(r, e)
                dperp = r - re * e
                vAK = vK - vA
                edot = (vAK - wp.dot(vAK, e) * e) / wp.max(l_up, 1.0e-9)
                s1 = sp1.length - re
                s1dot = -(wp.dot(vP - vK, e) + wp.dot(r, edot))
                f1, fs1, pc1, pt1, wk1, en1 = strut_eval(sp1, s1, s1dot, strut_pc[m1], strut_pt[m1])
                strut_pc[m1] = pc1
                strut_pt[m1] = pt1
                e_abs += wk1
                strut_work[m1] = strut_work[m1] + wk1
                kb = lp.bend_stiffness
                e_el_step += en1 + 0.5 * kb * wp.dot(dperp, dperp)
                # structural damping of the bending: beta k_b on the rate of the lateral
                # deflection (its part across the axis), same lever rule as the elastic force
                cb = sp1.structural_damping * kb
                rdot = vP - vK
                w_perp = rdot - wp.dot(rdot, e) * e - re * edot
                bvec = kb * dperp + cb * w_perp
                inv_l = 1.0 / wp.max(l_up, 1.0e-9)
                fP_m = f1 * e - bvec
                fA_m = -(f1 * inv_l) * dperp - (re * inv_l) * bvec
                fP = fP + fP_m
                fK = fK - fP_m - fA_m
                f_body = f_body + fA_m
                t_body = t_body + wp.cross(A - x, fA_m)
                if integrate:
                    e_bd = ((f1 - fs1) * s1dot + cb * wp.dot(w_perp, w_perp)) * dt
                    e_sdamp += e_bd
                    strut_work[m1] = strut_work[m1] + e_bd
                    acc_strut_force[m1] = acc_strut_force[m1] + f1 * dt
                _record_member(m1, f1, s1, last, strut_max_stroke, strut_min_stroke, strut_max_force,
                               strut_min_force, strut_force, strut_stroke)
                f_primary = f1
            # --- secondaries B-K, C-K ---
            for j in range(2):
                mj = mi + 2 + j
                H = B
                vH = vB
                if j == 1:
                    H = C
                    vH = vC
                spj = struts[mj]
                ej, fj, fsj, sj, sjdot, pcj, ptj, wkj, enj = _axial(spj, H, vH, K, vK, strut_pc[mj], strut_pt[mj])
                strut_pc[mj] = pcj
                strut_pt[mj] = ptj
                e_abs += wkj
                e_el_step += enj
                strut_work[mj] = strut_work[mj] + wkj
                fK = fK + fj * ej
                f_body = f_body - fj * ej
                t_body = t_body + wp.cross(H - x, -fj * ej)
                if integrate:
                    e_sdamp += (fj - fsj) * sjdot * dt
                    strut_work[mj] = strut_work[mj] + (fj - fsj) * sjdot * dt
                    acc_strut_force[mj] = acc_strut_force[mj] + fj * dt
                _record_member(mj, fj, sj, last, strut_max_stroke, strut_min_stroke, strut_max_force,
                               strut_min_force, strut_force, strut_stroke)
            # --- knee at pad: the truss forces act on the pad ---
            if lp.knee_at_pad == 1:
                fP = fP + fK
                fK = wp.vec3(0.0, 0.0, 0.0)
            # --- ground contact on the pad ---
            delta = pad_penetration(lp.plane_height, lp.pad_reach, P[2])
            ddot = -vP[2]
            if gp.enabled == 1 and delta > 0.0:
                if pad_contact[li] == 0:
                    pad_vimpact[li] = wp.max(ddot, 1.0e-3)
                    pad_contact[li] = 1
            else:
                pad_contact[li] = 0
            nf, nfe, ue = ground_normal_force(gp, delta, ddot, pad_vimpact[li])
            e_el_step += ue
            fext = ext_force[li]
            m_p = lp.pad_mass
            # soil mass carried with the pad inside the call (coupled mode, see
            # contact/footpad_grid.py): it follows the mean acceleration a_bar that takes the
            # pad from its start velocity to ext_vref, so only the within-call deviation
            # from that mean is loaded by it; its force on the pad averages to zero when the
            # pad ends at ext_vref
            Ma = ext_mass[li]
            f_add = wp.vec3(0.0, 0.0, 0.0)
            if n_sub > 0:
                f_add = Ma * ((ext_vref[li] - node_v[ip]) / (float(n_sub) * dt))
            Ainv = wp.inverse(m_p * wp.identity(n=3, dtype=float) + Ma)
            f_pad_nofric = fP + wp.vec3(0.0, 0.0, nf) + fext + f_add + m_p * g
            v_trial = vP + dt * (Ainv * f_pad_nofric)
            ft = ground_friction_force(gp, wp.vec3(v_trial[0], v_trial[1], 0.0), nf, m_p, dt)
            f_ground = wp.vec3(ft[0], ft[1], nf)
            pad_max_pen[li] = wp.max(pad_max_pen[li], delta)
            # leg loads: axial compression of the primary strut, bending at the knee from the pad force
            u_out = R * lp.radial
            u_perp = u_out - wp.dot(u_out, axis) * axis
            u_perp = u_perp / wp.max(wp.length(u_perp), 1.0e-9)
            lever = float(0.0)
            if lp.knee_at_pad == 0:
                lever = struts[mi + 1].length
            # leg loads come from the total external force on the pad: rigid ground
            # (rigid-ground mode) plus the soil force (coupled mode)
            f_ext_pad = f_ground + fext
            fg_perp = f_ext_pad - wp.dot(f_ext_pad, axis) * axis
            m_signed = lever * wp.dot(fg_perp, u_perp)
            leg_max_axial[li] = wp.max(leg_max_axial[li], f_primary)
            leg_max_bend[li] = wp.max(leg_max_bend[li], lever * wp.length(fg_perp))
            if last:
                pad_force[li] = f_ext_pad
                pad_pen[li] = delta
                leg_axial[li] = f_primary
                leg_bend[li] = m_signed
            if integrate:
                vP_new = v_trial + dt * (Ainv * ft)
                node_dv[ip] = vP_new - node_v[ip]
                node_dx[ip] = node_dx[ip] + dt * vP_new
                e_fric -= wp.dot(ft, vP_new) * dt
                e_cdamp += (nf - nfe) * (-vP_new[2]) * dt
                # work of the soil: its mean force plus the carried mass's inertia force
                f_soil = fext + f_add - Ma * ((vP_new - vP) / dt)
                e_ext += wp.dot(f_soil, vP_new) * dt
                # output-interval means (the recorder divides by acc_time and resets)
                acc_pad_v[li] = acc_pad_v[li] + dt * vP_new
                acc_pad_f[li] = acc_pad_f[li] + dt * f_ext_pad
                acc_pen[li] = acc_pen[li] + dt * wp.max(delta, 0.0)
                acc_axial[li] = acc_axial[li] + dt * f_primary
                acc_bend[li] = acc_bend[li] + dt * m_signed
                if delta > 0.0:
                    pad_slide[li] = pad_slide[li] + wp.length(wp.vec3(vP_new[0], vP_new[1], 0.0)) * dt
                if lp.knee_at_pad == 0:
                    vK_new = vK + dt * (fK / lp.knee_mass + g)
                    node_dv[ik] = vK_new - node_v[ik]
                    node_dx[ik] = node_dx[ik] + dt * vK_new
        if last:
            e_el = e_el_step
        if integrate:
            dv = dv + dt * (f_body / bp.mass)
            dL = dL + dt * t_body
            v_new = v0 + dv
            dx = dx + dt * v_new
            w_new = Iinv_w * (L0 + dL)
            wn = wp.length(w_new)
            if wn > 0.0:
                dq = wp.normalize(wp.quat_from_axis_angle(w_new / wn, wn * dt) * dq)
    # --- write back the state ---
    body_x[i] = x0 + dx
    body_v[i] = v0 + dv
    body_L[i] = L0 + dL
    qn = wp.normalize(dq * q0)
    body_q[i] = qn
    R = wp.quat_to_matrix(qn)
    w = R * bp.inertia_inv * wp.transpose(R) * (L0 + dL)
    vb = v0 + dv
    xb = x0 + dx
    ke = 0.5 * bp.mass * wp.dot(vb, vb) + 0.5 * wp.dot(w, L0 + dL)
    pe = -bp.mass * wp.dot(g, xb)
    for k in range(bp.n_legs):
        lp = legs[i * MAX_LEGS + k]
        for n in range(2):
            j = (i * MAX_LEGS + k) * 2 + n
            if n == 1 or lp.knee_at_pad == 0:
                m = lp.pad_mass
                if n == 0:
                    m = lp.knee_mass
                xn = node_x[j] + node_dx[j]
                vn = node_v[j] + node_dv[j]
                node_x[j] = xn
                node_v[j] = vn
                ke += 0.5 * m * wp.dot(vn, vn)
                pe -= m * wp.dot(g, xn)
    energy[i, 0] = ke
    energy[i, 1] = pe
    energy[i, 2] = e_el
    energy[i, 3] = energy[i, 3] + e_abs
    energy[i, 4] = energy[i, 4] + e_sdamp
    energy[i, 5] = energy[i, 5] + e_cdamp
    energy[i, 6] = energy[i, 6] + e_fric
    energy[i, 7] = energy[i, 7] + e_ext
    acc_time[i] = acc_time[i] + float(n_sub) * dt


# ----------------------------------------------------------------------------------------
# host side


def _mat33(a) -> wp.mat33:
    a = np.asarray(a, dtype=np.float64)
    return wp.mat33(*[float(v) for v in a.reshape(-1)])


def _vec3(a) -> wp.vec3:
    a = np.asarray(a, dtype=np.float64)
    return wp.vec3(float(a[0]), float(a[1]), float(a[2]))


@dataclass
class LanderState:
    """Device arrays of a batch of ``n`` landers (flat per-leg / per-member indexing:
    leg ``i * MAX_LEGS + k``, node ``2 * leg + {0 knee, 1 pad}``, member ``4 * leg + m``
    with m in (upper, primary, secondary1, secondary2))."""

    n: int
    time: np.ndarray  # s, host copy per lander
    body_x: wp.array
    body_q: wp.array
    body_v: wp.array
    body_L: wp.array
    node_x: wp.array
    node_v: wp.array
    node_dx: wp.array
    node_dv: wp.array
    strut_pc: wp.array
    strut_pt: wp.array
    strut_force: wp.array
    strut_stroke: wp.array
    strut_work: wp.array
    strut_max_stroke: wp.array
    strut_min_stroke: wp.array
    strut_max_force: wp.array
    strut_min_force: wp.array
    pad_contact: wp.array
    pad_vimpact: wp.array
    pad_force: wp.array
    pad_pen: wp.array
    pad_max_pen: wp.array
    pad_slide: wp.array
    leg_axial: wp.array
    leg_bend: wp.array
    leg_max_axial: wp.array
    leg_max_bend: wp.array
    energy: wp.array
    # time integrals since the last reset (output-interval means, see mean_outputs)
    acc_time: wp.array = None
    acc_pad_v: wp.array = None
    acc_pad_f: wp.array = None
    acc_pen: wp.array = None
    acc_axial: wp.array = None
    acc_bend: wp.array = None
    acc_strut_force: wp.array = None

    def pad_positions(self) -> np.ndarray:
        """(n, MAX_LEGS, 3) footpad pivot positions, m (world frame)."""
        return self.node_x.numpy().reshape(self.n, MAX_LEGS, 2, 3)[:, :, 1, :].astype(np.float64)

    def pad_velocities(self) -> np.ndarray:
        return self.node_v.numpy().reshape(self.n, MAX_LEGS, 2, 3)[:, :, 1, :].astype(np.float64)

    def mean_outputs(self, reset: bool = True) -> dict[str, np.ndarray] | None:
        """Means over the time integrated since the last reset (``None`` if none): ``time``
        (n,) s; ``pad_v``, ``pad_f`` (n, MAX_LEGS, 3) m/s, N; ``pad_pen``, ``leg_axial``,
        ``leg_bend`` (n, MAX_LEGS) m, N, N m; ``strut_force`` (n, MAX_LEGS, N_MEMBERS) N.
        The mean pad velocity times the interval is the pad displacement over it."""
        T = self.acc_time.numpy().astype(np.float64)
        out = None
        if np.all(T > 0.0):
            n = self.n
            out = {
                "time": T,
                "pad_v": self.acc_pad_v.numpy().reshape(n, MAX_LEGS, 3) / T[:, None, None],
                "pad_f": self.acc_pad_f.numpy().reshape(n, MAX_LEGS, 3) / T[:, None, None],
                "pad_pen": self.acc_pen.numpy().reshape(n, MAX_LEGS) / T[:, None],
                "leg_axial": self.acc_axial.numpy().reshape(n, MAX_LEGS) / T[:, None],
                "leg_bend": self.acc_bend.numpy().reshape(n, MAX_LEGS) / T[:, None],
                "strut_force": self.acc_strut_force.numpy().reshape(n, MAX_LEGS, N_MEMBERS) / T[:, None, None],
            }
        if reset:
            self.reset_means()
        return out

    def reset_means(self) -> None:
        for a in (self.acc_time, self.acc_pad_v, self.acc_pad_f, self.acc_pen, self.acc_axial, self.acc_bend,
                  self.acc_strut_force):
            a.zero_()


class LanderIntegrator:
    """Sub-stepped dynamics of ``n`` landers (one model each, or one model for all).

    ``ground``: one :class:`GroundParams` (or a list, one per lander); ``None`` switches the
    rigid-ground contact off (coupled mode, forces come in through ``external_pad_forces``).
    ``gravity``: (3,) or (n, 3) m/s^2 in the simulation frame. ``plane_heights``: (n, legs)
    ground plane height under each pad, m. ``substep``: s, default from the stiffest member
    (``safety * 2 / omega_max``).
    """

    def __init__(self, models: LanderModel | list[LanderModel], n: int = 1, ground=None,
                 gravity=(0.0, 0.0, -1.62), plane_heights=None, substep: float | None = None,
                 safety: float = 0.1, v_ref: float = 5.0, device: str | None = None):
        self.device = wp.get_device(device)
        if isinstance(models, LanderModel):
            models = [models] * n
        self.models = list(models)
        self.n = len(self.models)
        for m in self.models:
            if not 3 <= m.n_legs <= MAX_LEGS:
                raise ValueError(f"a lander needs 3 or 4 legs, got {m.n_legs}")
        grav = np.broadcast_to(np.asarray(gravity, dtype=np.float64), (self.n, 3))
        ph = np.zeros((self.n, MAX_LEGS)) if plane_heights is None else np.asarray(plane_heights, dtype=np.float64)
        if ph.ndim == 1:
            ph = np.broadcast_to(ph, (self.n, ph.shape[0]))
        if isinstance(ground, (list, tuple)):
            grounds = list(ground)
        else:
            grounds = [ground] * self.n
        self.ground_on = [gd is not None and gd.enabled == 1 for gd in grounds]
        grounds = [gd if gd is not None else make_ground_params(enabled=False) for gd in grounds]
        self.gravity = np.array(grav)
        self.plane_heights = np.zeros((self.n, MAX_LEGS))
        bodies, legs, struts = [], [], []
        for i, m in enumerate(self.models):
            bp = BodyParams()
            bp.mass = float(m.body_mass)
            bp.inertia = _mat33(m.body_inertia)
            bp.inertia_inv = _mat33(np.linalg.inv(m.body_inertia))
            bp.n_legs = m.n_legs
            bp.gravity = _vec3(grav[i])
            bodies.append(bp)
            for k in range(MAX_LEGS):
                lp = LegParams()
                if k < m.n_legs:
                    leg = m.legs[k]
                    lp.a = _vec3(leg.hard_primary - m.body_com)
                    lp.b = _vec3(leg.hard_secondary1 - m.body_com)
                    lp.c = _vec3(leg.hard_secondary2 - m.body_com)
                    lp.radial = _vec3(leg.radial)
                    lp.knee_mass = float(leg.knee_mass)
                    lp.pad_mass = float(leg.pad_mass)
                    lp.knee_at_pad = 1 if leg.knee_at_pad else 0
                    lp.bend_stiffness = float(leg.bending_stiffness)
                    lp.pad_reach = float(leg.pad_reach)
                    lp.plane_height = float(ph[i, k]) if k < ph.shape[1] else 0.0
                    self.plane_heights[i, k] = lp.plane_height
                    for name in STRUT_NAMES:
                        struts.append(leg.struts[name])
                else:
                    lp.pad_mass = 1.0
                    lp.knee_mass = 1.0
                    for name in STRUT_NAMES:
                        struts.append(StrutParams())
                legs.append(lp)
        d = self.device
        self.body_params = wp.array(bodies, dtype=BodyParams, device=d)
        self.leg_params = wp.array(legs, dtype=LegParams, device=d)
        self.strut_params = wp.array(struts, dtype=StrutParams, device=d)
        self.ground_params = wp.array(grounds, dtype=GroundParams, device=d)
        self._grounds = grounds
        self.substep = float(substep) if substep else self.stable_substep(safety=safety, v_ref=v_ref)
        self._zero_ext = wp.zeros(self.n * MAX_LEGS, dtype=wp.vec3, device=d)
        self._zero_mass = wp.zeros(self.n * MAX_LEGS, dtype=wp.mat33, device=d)
        self._cmds: dict = {}  # recorded advance launches, see _launch

    # -- time step ---------------------------------------------------------------------
    def stable_substep(self, safety: float = 0.1, v_ref: float = 5.0) -> float:
        """Sub-step from the highest node frequency: ``safety * 2 / omega_max`` (s), reduced
        by ``sqrt(1 + zeta^2) - zeta`` for the structural damping of that frequency
        (``zeta = beta_max omega_max / 2``, the explicit limit of a damped oscillator)."""
        omega2 = 0.0
        beta = 0.0
        for i, m in enumerate(self.models):
            for leg in m.legs:
                for name in STRUT_NAMES:
                    beta = max(beta, float(leg.struts[name].structural_damping))
            gd = self._grounds[i]
            k_contact = 0.0
            if self.ground_on[i]:
                nrm = gd.normal
                energy = 0.5 * m.total_mass * v_ref**2
                delta = ((nrm.exponent + 1.0) * energy / nrm.stiffness) ** (1.0 / (nrm.exponent + 1.0))
                k_contact = nrm.exponent * nrm.stiffness * delta ** (nrm.exponent - 1.0)
            k_body = 0.0
            for leg in m.legs:
                ks = {}
                for name in STRUT_NAMES:
                    p = leg.struts[name]
                    ks[name] = max(p.stiffness, p.bottom_stiffness if p.law == 2 else 0.0) if p.active else 0.0
                kb = leg.bending_stiffness
                if leg.knee_at_pad:
                    k_pad = ks["primary"] + ks["secondary1"] + ks["secondary2"] + k_contact
                    omega2 = max(omega2, k_pad / leg.pad_mass)
                else:
                    k_knee = ks["upper"] + ks["primary"] + ks["secondary1"] + ks["secondary2"] + 2.0 * kb
                    k_pad = ks["primary"] + kb + k_contact
                    omega2 = max(omega2, k_knee / leg.knee_mass, k_pad / leg.pad_mass,
                                 (ks["primary"] + kb) * (1.0 / leg.knee_mass + 1.0 / leg.pad_mass))
                k_body += ks["upper"] + ks["secondary1"] + ks["secondary2"] + (ks["primary"] if leg.knee_at_pad else 0.0)
            omega2 = max(omega2, k_body / m.body_mass)
        omega = math.sqrt(max(omega2, 1.0))
        zeta = 0.5 * beta * omega
        return safety * 2.0 / omega * (math.sqrt(1.0 + zeta * zeta) - zeta)

    # -- state -------------------------------------------------------------------------
    def new_state(self, com_position, attitude, velocity, angular_velocity=None) -> LanderState:
        """Undeformed landers: body centre of mass at ``com_position`` ((n,3) or (3,), m),
        attitude quaternions ``(x, y, z, w)`` body -> world ((n,4) or (4,)), every node moving
        with the rigid-body velocity ``velocity`` (m/s) and ``angular_velocity`` (rad/s)."""
        n = self.n
        X = np.broadcast_to(np.asarray(com_position, dtype=np.float64), (n, 3))
        Q = np.broadcast_to(np.asarray(attitude, dtype=np.float64), (n, 4))
        V = np.broadcast_to(np.asarray(velocity, dtype=np.float64), (n, 3))
        W = np.zeros((n, 3)) if angular_velocity is None else np.broadcast_to(np.asarray(angular_velocity, dtype=np.float64), (n, 3))
        nodes_x = np.zeros((n, MAX_LEGS, 2, 3))
        nodes_v = np.zeros((n, MAX_LEGS, 2, 3))
        Ls = np.zeros((n, 3))
        for i, m in enumerate(self.models):
            R = quat_to_matrix(Q[i])
            Ls[i] = R @ m.body_inertia @ R.T @ W[i]
            for k, leg in enumerate(m.legs):
                for j, pt in enumerate((leg.knee, leg.pad_pivot)):
                    r = R @ (pt - m.body_com)
                    nodes_x[i, k, j] = X[i] + r
                    nodes_v[i, k, j] = V[i] + np.cross(W[i], r)
            for k in range(m.n_legs, MAX_LEGS):
                nodes_x[i, k] = X[i]
        d = self.device
        nl = n * MAX_LEGS
        nm = nl * N_MEMBERS

        def f32(a, dtype):
            return wp.array(np.ascontiguousarray(a, dtype=np.float32), dtype=dtype, device=d)

        big = np.float32(3.0e38)
        state = LanderState(
            n=n, time=np.zeros(n),
            body_x=f32(X, wp.vec3), body_q=f32(Q, wp.quat), body_v=f32(V, wp.vec3), body_L=f32(Ls, wp.vec3),
            node_x=f32(nodes_x.reshape(-1, 3), wp.vec3), node_v=f32(nodes_v.reshape(-1, 3), wp.vec3),
            node_dx=wp.zeros(nl * 2, dtype=wp.vec3, device=d), node_dv=wp.zeros(nl * 2, dtype=wp.vec3, device=d),
            strut_pc=wp.zeros(nm, dtype=float, device=d), strut_pt=wp.zeros(nm, dtype=float, device=d),
            strut_force=wp.zeros(nm, dtype=float, device=d), strut_stroke=wp.zeros(nm, dtype=float, device=d),
            strut_work=wp.zeros(nm, dtype=float, device=d),
            strut_max_stroke=f32(np.full(nm, -big), float), strut_min_stroke=f32(np.full(nm, big), float),
            strut_max_force=f32(np.full(nm, -big), float),
            strut_min_force=f32(np.full(nm, big), float),
            pad_contact=wp.zeros(nl, dtype=int, device=d), pad_vimpact=wp.zeros(nl, dtype=float, device=d),
            pad_force=wp.zeros(nl, dtype=wp.vec3, device=d), pad_pen=f32(np.full(nl, -1.0), float),
            pad_max_pen=f32(np.full(nl, -big), float), pad_slide=wp.zeros(nl, dtype=float, device=d),
            leg_axial=wp.zeros(nl, dtype=float, device=d), leg_bend=wp.zeros(nl, dtype=float, device=d),
            leg_max_axial=f32(np.full(nl, -big), float), leg_max_bend=wp.zeros(nl, dtype=float, device=d),
            energy=wp.zeros((n, N_ENERGY), dtype=float, device=d),
            acc_time=wp.zeros(n, dtype=float, device=d),
            acc_pad_v=wp.zeros(nl, dtype=wp.vec3, device=d), acc_pad_f=wp.zeros(nl, dtype=wp.vec3, device=d),
            acc_pen=wp.zeros(nl, dtype=float, device=d), acc_axial=wp.zeros(nl, dtype=float, device=d),
            acc_bend=wp.zeros(nl, dtype=float, device=d), acc_strut_force=wp.zeros(nm, dtype=float, device=d),
        )
        self._launch(state, self._zero_ext, 0, self.substep)  # diagnostics and energies of the initial state
        return state

    # -- stepping ----------------------------------------------------------------------
    def advance(self, state: LanderState, duration: float, n_substeps: int | None = None,
                external_pad_forces=None, external_pad_masses=None, external_pad_vref=None) -> LanderState:
        """Advance every lander by ``duration`` (s) in ``n_substeps`` sub-steps (default:
        ``ceil(duration / substep)``), with ``external_pad_forces`` (N, world frame, shape
        (n * MAX_LEGS, 3) or a ``wp.array(dtype=wp.vec3)``) held constant on the footpads.

        Coupled mode: ``external_pad_masses`` (kg, ``wp.array(dtype=wp.mat33)`` of
        n * MAX_LEGS, symmetric positive semi-definite) is soil mass carried with each pad
        over the call and ``external_pad_vref`` (m/s, vec3 array) the end velocity it heads
        for: the pad is integrated with mass ``m_pad + M`` under the extra force
        ``M (vref - v_start) / duration``, i.e. the carried mass resists only the pad's
        deviation from the mean acceleration over the call (a pad that ends at ``vref``
        receives the impulse ``external_pad_forces * duration`` exactly). Default: none.
        One kernel launch; no host synchronisation."""
        if duration <= 0.0:
            return state
        if n_substeps is None:
            n_substeps = max(1, int(math.ceil(duration / self.substep - 1e-9)))
        dt = duration / n_substeps
        if external_pad_forces is None:
            ext = self._zero_ext
        elif isinstance(external_pad_forces, wp.array):
            ext = external_pad_forces
        else:
            a = np.asarray(external_pad_forces, dtype=np.float32).reshape(self.n * MAX_LEGS, 3)
            ext = wp.array(a, dtype=wp.vec3, device=self.device)
        if (external_pad_masses is None) != (external_pad_vref is None):
            raise ValueError("LanderIntegrator.advance: external_pad_masses and external_pad_vref go together "
                             "(allowed: both or neither)")
        mass = self._zero_mass if external_pad_masses is None else external_pad_masses
        vref = self._zero_ext if external_pad_vref is None else external_pad_vref
        self._launch(state, ext, int(n_substeps), float(dt), mass, vref)
        state.time = state.time + duration
        return state

    def _launch(self, state: LanderState, ext, n_substeps: int, dt: float, mass=None, vref=None) -> None:
        a = self._state_arrays(state)
        args = (self.body_params, self.leg_params, self.strut_params, self.ground_params, *a[:27], ext,
                self._zero_mass if mass is None else mass, self._zero_ext if vref is None else vref, *a[27:])
        # a recorded launch per argument set: replaying it costs a fraction of packing the
        # 44 arguments again (the coupled mode advances the lander several times per MPM step)
        key = tuple(id(x) for x in args)
        hit = self._cmds.get(key)
        if hit is None or not all(x is y for x, y in zip(hit[0], args)):
            cmd = wp.launch(advance_kernel, dim=self.n, device=self.device, record_cmd=True,
                            inputs=[*args, int(n_substeps), float(dt)])
            if len(self._cmds) >= 16:
                self._cmds.clear()
            hit = self._cmds[key] = (args, cmd)
        cmd = hit[1]
        cmd.set_param_at_index(_ARG_N_SUB, int(n_substeps))
        cmd.set_param_at_index(_ARG_DT, float(dt))
        cmd.launch()

    @staticmethod
    def _state_arrays(state: LanderState) -> tuple:
        return (state.body_x, state.body_q, state.body_v, state.body_L,
                state.node_x, state.node_v, state.node_dx, state.node_dv,
                state.strut_pc, state.strut_pt, state.strut_force, state.strut_stroke, state.strut_work,
                state.strut_max_stroke, state.strut_min_stroke, state.strut_max_force, state.strut_min_force,
                state.pad_contact, state.pad_vimpact, state.pad_force, state.pad_pen, state.pad_max_pen,
                state.pad_slide, state.leg_axial, state.leg_bend, state.leg_max_axial, state.leg_max_bend,
                state.energy, state.acc_time, state.acc_pad_v, state.acc_pad_f, state.acc_pen, state.acc_axial,
                state.acc_bend, state.acc_strut_force)


_ARG_N_SUB = [a.label for a in advance_kernel.adj.args].index("n_sub")  # for Launch.set_param_at_index
_ARG_DT = [a.label for a in advance_kernel.adj.args].index("dt")


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` of a rotation matrix."""
    R = np.asarray(R, dtype=np.float64)
    t = np.trace(R)
    if t > 0:
        s = 0.5 / math.sqrt(t + 1.0)
        w, x, y, z = 0.25 / s, (R[2, 1] - R[1, 2]) * s, (R[0, 2] - R[2, 0]) * s, (R[1, 0] - R[0, 1]) * s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)
