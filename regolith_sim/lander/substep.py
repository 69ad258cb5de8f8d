"""The terms of one lander sub-step, one ``wp.func`` per concern, called by
:func:`regolith_sim.lander.dynamics.advance_kernel` in this order for every leg:

1. :func:`leg_nodes` — positions and velocities of the leg's points;
2. :func:`member_forces` — the four members (upper leg, primary strut with bending,
   secondaries) through :func:`regolith_sim.lander.struts.strut_eval`: their forces on the
   knee, the pad and the body, the strut state, the member outputs;
3. :func:`ground_contact` — the rigid-ground normal force along the ground's local normal
   (coupled mode: off, or the rigid bodies of the terrain alone);
4. :func:`pad_trial` — the pad's velocity before friction (carried soil mass, external
   force) and the friction force;
5. :func:`leg_loads` — axial force and knee bending moment of the leg, their extremes;
6. :func:`integrate_nodes` — the pad and knee velocity/position update, the energy
   increments of contact, friction and the soil, the output-interval means and the open
   sample of the load record;

and once per lander :func:`body_substep` (rigid body), after each integrated sub-step
:func:`regolith_sim.lander.samples.sample_close` (the load record), and at the end
:func:`write_back` (state and kinetic/potential energy) and :func:`energy_ledger`.

Local (per-thread) accumulators: :class:`Ledger` (energy increments over the call, J) and
:class:`SubstepSums` (force and torque on the body and the elastic energy at one sub-step).
Every sum is taken in the same order as the terms are listed above (member by member,
leg by leg), so the result does not depend on how the terms are grouped in functions.
"""

from __future__ import annotations

import warp as wp

from regolith_sim.contact.rigid_ground import (
    GroundParams,
    ground_friction_force,
    ground_normal_force,
    pad_penetration,
)
from regolith_sim.contact.surface import SURFACE_PLANE, SurfaceParams, bodies_distance, surface_distance

from .layout import (
    ENERGY_ABSORBED,
    ENERGY_CONTACT_DAMPING,
    ENERGY_ELASTIC,
    ENERGY_EXTERNAL,
    ENERGY_FRICTION,
    ENERGY_GRAVITY,
    ENERGY_KINETIC,
    ENERGY_STRUT_DAMPING,
    MAX_LEGS,
    MEMBER_PRIMARY,
    MEMBER_SECONDARY1,
    MEMBER_UPPER,
    N_MEMBERS,
    BodyParams,
    LanderParams,
    LegParams,
    MeanArrays,
    OutputArrays,
    PadLoads,
    StateArrays,
)
from .samples import sample_accumulate
from .struts import strut_eval


@wp.struct
class Ledger:
    """Energy increments of one call, J (columns 3-7 of the energy ledger)."""

    absorbed: float
    strut_damping: float
    contact_damping: float
    friction: float
    external: float


@wp.struct
class SubstepSums:
    """Sums over the legs at one sub-step."""

    f_body: wp.vec3  # N, force on the body (gravity included)
    t_body: wp.vec3  # N m, torque about its centre of mass
    elastic: float  # J, elastic energy of the members and the ground contact


@wp.struct
class LegNodes:
    """Points of one leg at one sub-step, m and m/s (world frame)."""

    A: wp.vec3  # upper (primary) hard point
    vA: wp.vec3
    B: wp.vec3  # secondary hard points
    vB: wp.vec3
    C: wp.vec3
    vC: wp.vec3
    K: wp.vec3  # knee (= P when the knee is at the pad)
    vK: wp.vec3
    P: wp.vec3  # pad pivot
    vP: wp.vec3


@wp.struct
class LegForces:
    """Member forces of one leg on its nodes (N) and the leg's axis."""

    fK: wp.vec3  # on the knee node
    fP: wp.vec3  # on the pad node
    axis: wp.vec3  # unit vector A -> K
    f_primary: float  # N, axial force of the primary strut (compression +)


@wp.struct
class PadTrial:
    """The pad's update before friction, and the friction force."""

    f_ext: wp.vec3  # N, soil force (PadLoads.force)
    f_add: wp.vec3  # N, force of the carried mass heading for PadLoads.vref
    mass: wp.mat33  # kg, carried soil mass
    inv_mass: wp.mat33  # 1/kg, (m_pad I + mass)^-1
    v_trial: wp.vec3  # m/s, pad velocity after one sub-step without friction
    f_fric: wp.vec3  # N, friction force (in the ground plane)
    f_ground: wp.vec3  # N, rigid-ground force (friction + normal)
    normal: wp.vec3  # unit outward ground normal at the pad (+z on the plane)


@wp.func
def ledger_zero():
    led = Ledger()
    led.absorbed = 0.0
    led.strut_damping = 0.0
    led.contact_damping = 0.0
    led.friction = 0.0
    led.external = 0.0
    return led


@wp.func
def sums_start(f_gravity: wp.vec3):
    sums = SubstepSums()
    sums.f_body = f_gravity
    sums.t_body = wp.vec3(0.0, 0.0, 0.0)
    sums.elastic = 0.0
    return sums


@wp.func
def clear_node_increments(st: StateArrays, i: int, n_legs: int):
    for k in range(n_legs):
        st.node_dx[(i * MAX_LEGS + k) * 2] = wp.vec3(0.0, 0.0, 0.0)
        st.node_dx[(i * MAX_LEGS + k) * 2 + 1] = wp.vec3(0.0, 0.0, 0.0)
        st.node_dv[(i * MAX_LEGS + k) * 2] = wp.vec3(0.0, 0.0, 0.0)
        st.node_dv[(i * MAX_LEGS + k) * 2 + 1] = wp.vec3(0.0, 0.0, 0.0)


# ----------------------------------------------------------------------------- 1. nodes
@wp.func
def leg_nodes(st: StateArrays, lp: LegParams, li: int, x: wp.vec3, v: wp.vec3, R: wp.mat33, w: wp.vec3):
    """Hard points on the body (rigid-body motion) and the knee and pad nodes."""
    ik = li * 2
    ip = li * 2 + 1
    n = LegNodes()
    n.A = x + R * lp.a
    n.B = x + R * lp.b
    n.C = x + R * lp.c
    n.vA = v + wp.cross(w, n.A - x)
    n.vB = v + wp.cross(w, n.B - x)
    n.vC = v + wp.cross(w, n.C - x)
    n.P = st.node_x[ip] + st.node_dx[ip]
    n.vP = st.node_v[ip] + st.node_dv[ip]
    n.K = n.P
    n.vK = n.vP
    if lp.knee_at_pad == 0:
        n.K = st.node_x[ik] + st.node_dx[ik]
        n.vK = st.node_v[ik] + st.node_dv[ik]
    return n


# ----------------------------------------------------------------------------- 2. members
@wp.func
def record_member(out: OutputArrays, m: int, f: float, s: float, last: bool):
    """Extremes of member m's stroke (m) and axial force (N, compression positive) over
    the sub-steps; on the last sub-step also its present force and stroke."""
    out.strut_max_stroke[m] = wp.max(out.strut_max_stroke[m], s)
    out.strut_min_stroke[m] = wp.min(out.strut_min_stroke[m], s)
    out.strut_max_force[m] = wp.max(out.strut_max_force[m], f)
    out.strut_min_force[m] = wp.min(out.strut_min_force[m], f)
    if last:
        out.strut_force[m] = f
        out.strut_stroke[m] = s


@wp.func
def strut_update(st: StateArrays, out: OutputArrays, acc: MeanArrays, m: int, f: float, s: float, pc: float,
                 pt: float, work: float, damping_work: float, integrate: bool, last: bool, dt: float, led: Ledger):
    """Member m after its law was evaluated: crush state, absorbed work (plastic ``work``
    and, on an integrated sub-step, the damping work of the sub-step ``damping_work``, J),
    force integral, extremes. Returns the ledger."""
    st.strut_pc[m] = pc
    st.strut_pt[m] = pt
    led.absorbed = led.absorbed + work
    out.strut_work[m] = out.strut_work[m] + work
    if integrate:
        ed = damping_work
        led.strut_damping = led.strut_damping + ed
        out.strut_work[m] = out.strut_work[m] + ed
        acc.acc_strut_force[m] = acc.acc_strut_force[m] + f * dt
    record_member(out, m, f, s, last)
    return led


@wp.func
def axial_member(par: LanderParams, st: StateArrays, out: OutputArrays, acc: MeanArrays, m: int, x1: wp.vec3,
                 v1: wp.vec3, x2: wp.vec3, v2: wp.vec3, integrate: bool, last: bool, dt: float, led: Ledger,
                 sums: SubstepSums):
    """Member m from x1 to x2 with an axial law. Returns ``(e, F, s, ledger, sums)``: unit
    vector x1 -> x2, force (N, compression pushes node 2 along +e), stroke (m).

    A pin-jointed two-force member carries no force across its axis, so its law gets
    ``f_lat = 0``: the upper leg, the secondaries and the primary strut A-P of a leg whose
    secondaries meet it at the pad (the pad's force across the primary's axis goes into the
    secondaries at the joint, the primary's bearings carry none of it)."""
    sp = par.struts[m]
    d = x2 - x1
    l = wp.length(d)
    e = d / wp.max(l, 1.0e-9)
    s = sp.length - l
    sdot = -wp.dot(v2 - v1, e)
    f, fs, pc, pt, wk, en = strut_eval(sp, s, sdot, st.strut_pc[m], st.strut_pt[m], 0.0)
    sums.elastic = sums.elastic + en
    led = strut_update(st, out, acc, m, f, s, pc, pt, wk, (f - fs) * sdot * dt, integrate, last, dt, led)
    return e, f, s, led, sums


@wp.func
def truss_load(lf: LegForces, sums: SubstepSums, H: wp.vec3, x: wp.vec3, e: wp.vec3, f: float):
    """Axial member from the body point H to the knee with force f along e: on the knee
    ``+f e``, on the body ``-f e`` (and its moment about x)."""
    lf.fK = lf.fK + f * e
    sums.f_body = sums.f_body - f * e
    sums.t_body = sums.t_body + wp.cross(H - x, -f * e)
    return lf, sums


@wp.func
def primary_member(par: LanderParams, st: StateArrays, out: OutputArrays, acc: MeanArrays, lp: LegParams, m: int,
                   n: LegNodes, x: wp.vec3, e: wp.vec3, l_up: float, integrate: bool, last: bool, dt: float,
                   led: Ledger, sums: SubstepSums, lf: LegForces):
    """Primary strut K-P of a leg with a knee: axial law along the axis e (A -> K, length
    l_up) plus the lateral (bending) spring ``k_b`` and its structural damping. The lateral
    force of the strut on the pad at this sub-step, ``|b|`` (N, elastic and damping part),
    is handed to the strut law as the force across its axis at the axle (the pad pivot):
    the bearing friction of a telescopic strut, part of ``F - F_spring`` and so of the
    damping work. Returns ``(F, ledger, sums, leg forces)``."""
    sp = par.struts[m]
    r = n.P - n.K
    re = wp.dot(r, e)
    dperp = r - re * e
    vAK = n.vK - n.vA
    edot = (vAK - wp.dot(vAK, e) * e) / wp.max(l_up, 1.0e-9)
    s = sp.length - re
    sdot = -(wp.dot(n.vP - n.vK, e) + wp.dot(r, edot))
    kb = lp.bend_stiffness
    # structural damping of the bending: beta k_b on the rate of the lateral deflection
    # (its part across the axis), same lever rule as the elastic force
    cb = sp.structural_damping * kb
    rdot = n.vP - n.vK
    w_perp = rdot - wp.dot(rdot, e) * e - re * edot
    bvec = kb * dperp + cb * w_perp  # N, lateral force of the strut on the pad is -bvec
    f, fs, pc, pt, wk, en = strut_eval(sp, s, sdot, st.strut_pc[m], st.strut_pt[m], wp.length(bvec))
    sums.elastic = sums.elastic + (en + 0.5 * kb * wp.dot(dperp, dperp))
    inv_l = 1.0 / wp.max(l_up, 1.0e-9)
    fP_m = f * e - bvec
    fA_m = -(f * inv_l) * dperp - (re * inv_l) * bvec
    lf.fP = lf.fP + fP_m
    lf.fK = lf.fK - fP_m - fA_m
    sums.f_body = sums.f_body + fA_m
    sums.t_body = sums.t_body + wp.cross(n.A - x, fA_m)
    e_damp = ((f - fs) * sdot + cb * wp.dot(w_perp, w_perp)) * dt  # axial and bending damping
    led = strut_update(st, out, acc, m, f, s, pc, pt, wk, e_damp, integrate, last, dt, led)
    return f, led, sums, lf


@wp.func
def member_forces(par: LanderParams, st: StateArrays, out: OutputArrays, acc: MeanArrays, lp: LegParams, li: int,
                  n: LegNodes, x: wp.vec3, integrate: bool, last: bool, dt: float, led: Ledger, sums: SubstepSums):
    """All members of leg li: upper leg A-K (or the primary A-P when the knee is at the
    pad), primary strut K-P, secondaries B-K and C-K. Returns ``(leg forces, ledger, sums)``."""
    mi = li * N_MEMBERS
    lf = LegForces()
    lf.fK = wp.vec3(0.0, 0.0, 0.0)
    lf.fP = wp.vec3(0.0, 0.0, 0.0)
    lf.f_primary = 0.0
    # --- upper leg A-K (or primary A-P when the knee is at the pad) ---
    m_first = mi + MEMBER_UPPER
    if lp.knee_at_pad == 1:
        m_first = mi + MEMBER_PRIMARY
    e, f, s, led, sums = axial_member(par, st, out, acc, m_first, n.A, n.vA, n.K, n.vK, integrate, last, dt, led,
                                      sums)
    lf.axis = e
    l_up = par.struts[m_first].length - s
    lf, sums = truss_load(lf, sums, n.A, x, e, f)
    if lp.knee_at_pad == 1:
        lf.f_primary = f
    # --- primary strut K-P: axial along the axis A->K plus bending ---
    if lp.knee_at_pad == 0:
        f1, led, sums, lf = primary_member(par, st, out, acc, lp, mi + MEMBER_PRIMARY, n, x, e, l_up, integrate,
                                           last, dt, led, sums, lf)
        lf.f_primary = f1
    # --- secondaries B-K, C-K ---
    for j in range(2):
        H = n.B
        vH = n.vB
        if j == 1:
            H = n.C
            vH = n.vC
        ej, fj, sj, led, sums = axial_member(par, st, out, acc, mi + MEMBER_SECONDARY1 + j, H, vH, n.K, n.vK,
                                             integrate, last, dt, led, sums)
        lf, sums = truss_load(lf, sums, H, x, ej, fj)
    # --- knee at pad: the truss forces act on the pad ---
    if lp.knee_at_pad == 1:
        lf.fP = lf.fP + lf.fK
        lf.fK = wp.vec3(0.0, 0.0, 0.0)
    return lf, led, sums


# ----------------------------------------------------------------------------- 3.-4. pad
@wp.func
def ground_contact(gp: GroundParams, sf: SurfaceParams, st: StateArrays, lp: LegParams, li: int, P: wp.vec3,
                   vP: wp.vec3):
    """Rigid-ground contact of pad li: latches the impact speed on first contact; returns
    ``(penetration m, normal force N, its elastic part N, elastic energy J, unit normal)``.
    The ground is the plane ``z = plane_height`` of the leg or, for a ``SURFACE_FIELD``
    surface, the surface ``sf`` with its local normal (the pad a ball of radius
    ``pad_reach`` about its pivot, :mod:`regolith_sim.contact.surface`); on a surface whose
    ground is not solid (coupled mode) only its bodies push, and the penetration is
    measured from the whole surface."""
    n = wp.vec3(0.0, 0.0, 1.0)
    delta = float(0.0)  # reported penetration, m
    delta_f = float(0.0)  # penetration the force acts on, m
    ddot = float(0.0)
    if sf.kind == SURFACE_PLANE:
        delta = pad_penetration(lp.plane_height, lp.pad_reach, P[2])
        delta_f = delta
        ddot = -vP[2]
    else:
        d, nd = surface_distance(sf, P)
        n = nd
        delta = lp.pad_reach - d
        delta_f = delta
        if sf.ground_solid == 0:
            db, nb = bodies_distance(sf, P)
            n = nb
            delta_f = lp.pad_reach - db
        ddot = -wp.dot(vP, n)
    if gp.enabled == 1 and delta_f > 0.0:
        if st.pad_contact[li] == 0:
            st.pad_vimpact[li] = wp.max(ddot, 1.0e-3)
            st.pad_contact[li] = 1
    else:
        st.pad_contact[li] = 0
    nf, nfe, ue = ground_normal_force(gp, delta_f, ddot, st.pad_vimpact[li])
    return delta, nf, nfe, ue, n


@wp.func
def pad_trial(gp: GroundParams, st: StateArrays, loads: PadLoads, lp: LegParams, li: int, fP: wp.vec3, nf: float,
              n: wp.vec3, vP: wp.vec3, g: wp.vec3, n_sub: int, dt: float):
    """Pad li over one sub-step before friction, then the friction force (normal force
    ``nf`` along the ground normal ``n``, friction in the tangent plane).

    Soil mass carried with the pad inside the call (coupled mode, see
    contact/footpad_grid.py): it follows the mean acceleration a_bar that takes the pad
    from its start velocity to ``loads.vref``, so only the within-call deviation from that
    mean is loaded by it; its force on the pad averages to zero when the pad ends at
    ``loads.vref``."""
    ip = li * 2 + 1
    t = PadTrial()
    t.f_ext = loads.force[li]
    m_p = lp.pad_mass
    t.mass = loads.mass[li]
    t.f_add = wp.vec3(0.0, 0.0, 0.0)
    if n_sub > 0:
        t.f_add = t.mass * ((loads.vref[li] - st.node_v[ip]) / (float(n_sub) * dt))
    t.inv_mass = wp.inverse(m_p * wp.identity(n=3, dtype=float) + t.mass)
    t.normal = n
    f_pad_nofric = fP + nf * n + t.f_ext + t.f_add + m_p * g
    t.v_trial = vP + dt * (t.inv_mass * f_pad_nofric)
    t.f_fric = ground_friction_force(gp, t.v_trial - wp.dot(t.v_trial, n) * n, nf, m_p, dt)
    t.f_ground = t.f_fric + nf * n
    return t


# ----------------------------------------------------------------------------- 5. leg loads
@wp.func
def leg_loads(par: LanderParams, out: OutputArrays, lp: LegParams, li: int, R: wp.mat33, axis: wp.vec3,
              f_ext_pad: wp.vec3, f_primary: float, delta: float, last: bool):
    """Leg loads from the total external force on the pad ``f_ext_pad`` (rigid ground plus
    soil): the axial compression of the primary strut and the knee bending moment (lever
    the knee-to-pad length). Updates their extremes and that of the pad force's magnitude
    and, on the last sub-step, the present values; returns the moment (N m) as
    ``(in-plane, signed outward +; lateral, about the in-plane direction; magnitude)``."""
    u_out = R * lp.radial
    u_perp = u_out - wp.dot(u_out, axis) * axis
    u_perp = u_perp / wp.max(wp.length(u_perp), 1.0e-9)
    lever = float(0.0)
    if lp.knee_at_pad == 0:
        lever = par.struts[li * N_MEMBERS + MEMBER_PRIMARY].length
    fg_perp = f_ext_pad - wp.dot(f_ext_pad, axis) * axis
    m_signed = lever * wp.dot(fg_perp, u_perp)
    m_abs = lever * wp.length(fg_perp)
    bend = wp.vec3(m_signed, lever * wp.dot(fg_perp, wp.cross(axis, u_perp)), m_abs)
    out.leg_max_axial[li] = wp.max(out.leg_max_axial[li], f_primary)
    out.leg_max_bend[li] = wp.max(out.leg_max_bend[li], m_abs)
    out.pad_max_force[li] = wp.max(out.pad_max_force[li], wp.length(f_ext_pad))
    if last:
        out.pad_force[li] = f_ext_pad
        out.pad_pen[li] = delta
        out.leg_axial[li] = f_primary
        out.leg_bend[li] = m_signed
    return bend


# ----------------------------------------------------------------------------- 6. nodes
@wp.func
def integrate_nodes(st: StateArrays, out: OutputArrays, acc: MeanArrays, lp: LegParams, li: int, n: LegNodes,
                    lf: LegForces, t: PadTrial, nf: float, nfe: float, delta: float, f_ext_pad: wp.vec3,
                    bend: wp.vec3, g: wp.vec3, dt: float, led: Ledger):
    """Symplectic Euler update of the pad (friction applied) and the knee; the energy
    increments of friction, contact damping and the soil's work; the output-interval
    means, the open sample of the load record and the sliding distance (``bend``: the
    moment of :func:`leg_loads`). Returns the ledger."""
    ik = li * 2
    ip = li * 2 + 1
    vP_new = t.v_trial + dt * (t.inv_mass * t.f_fric)
    st.node_dv[ip] = vP_new - st.node_v[ip]
    st.node_dx[ip] = st.node_dx[ip] + dt * vP_new
    led.friction = led.friction - wp.dot(t.f_fric, vP_new) * dt
    led.contact_damping = led.contact_damping + (nf - nfe) * (-wp.dot(vP_new, t.normal)) * dt
    # work of the soil: its mean force plus the carried mass's inertia force
    f_soil = t.f_ext + t.f_add - t.mass * ((vP_new - n.vP) / dt)
    led.external = led.external + wp.dot(f_soil, vP_new) * dt
    accumulate_means(acc, li, dt, vP_new, f_ext_pad, delta, lf.f_primary, bend[0])
    sample_accumulate(acc, li, dt, lf.f_primary, bend, f_ext_pad)
    if delta > 0.0:
        out.pad_slide[li] = out.pad_slide[li] + wp.length(vP_new - wp.dot(vP_new, t.normal) * t.normal) * dt
    if lp.knee_at_pad == 0:
        vK_new = n.vK + dt * (lf.fK / lp.knee_mass + g)
        st.node_dv[ik] = vK_new - st.node_v[ik]
        st.node_dx[ik] = st.node_dx[ik] + dt * vK_new
    return led


@wp.func
def accumulate_means(acc: MeanArrays, li: int, dt: float, vP: wp.vec3, f_ext_pad: wp.vec3, delta: float,
                     f_primary: float, m_signed: float):
    """Output-interval means of leg li (the recorder divides by ``acc_time`` and resets)."""
    acc.acc_pad_v[li] = acc.acc_pad_v[li] + dt * vP
    acc.acc_pad_f[li] = acc.acc_pad_f[li] + dt * f_ext_pad
    acc.acc_pen[li] = acc.acc_pen[li] + dt * wp.max(delta, 0.0)
    acc.acc_axial[li] = acc.acc_axial[li] + dt * f_primary
    acc.acc_bend[li] = acc.acc_bend[li] + dt * m_signed


# ----------------------------------------------------------------------------- body
@wp.func
def body_substep(bp: BodyParams, sums: SubstepSums, v0: wp.vec3, L0: wp.vec3, Iinv_w: wp.mat33, dx: wp.vec3,
                 dv: wp.vec3, dL: wp.vec3, dq: wp.quat, dt: float):
    """Rigid body over one sub-step (increments from the start of the call); the rotation
    by the exponential map of ``omega = R I^-1 R^T L``. Returns ``(dx, dv, dL, dq)``."""
    dv_n = dv + dt * (sums.f_body / bp.mass)
    dL_n = dL + dt * sums.t_body
    v_new = v0 + dv_n
    dx_n = dx + dt * v_new
    w_new = Iinv_w * (L0 + dL_n)
    wn = wp.length(w_new)
    dq_n = dq
    if wn > 0.0:
        dq_n = wp.normalize(wp.quat_from_axis_angle(w_new / wn, wn * dt) * dq)
    return dx_n, dv_n, dL_n, dq_n


@wp.func
def write_back(par: LanderParams, st: StateArrays, i: int, x0: wp.vec3, v0: wp.vec3, L0: wp.vec3, q0: wp.quat,
               dx: wp.vec3, dv: wp.vec3, dL: wp.vec3, dq: wp.quat):
    """Body and node state at the end of the call; returns its ``(kinetic, gravity
    potential)`` energy (J)."""
    bp = par.body[i]
    g = bp.gravity
    st.body_x[i] = x0 + dx
    st.body_v[i] = v0 + dv
    st.body_L[i] = L0 + dL
    qn = wp.normalize(dq * q0)
    st.body_q[i] = qn
    R = wp.quat_to_matrix(qn)
    w = R * bp.inertia_inv * wp.transpose(R) * (L0 + dL)
    vb = v0 + dv
    xb = x0 + dx
    ke = 0.5 * bp.mass * wp.dot(vb, vb) + 0.5 * wp.dot(w, L0 + dL)
    pe = -bp.mass * wp.dot(g, xb)
    for k in range(bp.n_legs):
        lp = par.legs[i * MAX_LEGS + k]
        for nn in range(2):
            j = (i * MAX_LEGS + k) * 2 + nn
            if nn == 1 or lp.knee_at_pad == 0:
                m = lp.pad_mass
                if nn == 0:
                    m = lp.knee_mass
                xn = st.node_x[j] + st.node_dx[j]
                vn = st.node_v[j] + st.node_dv[j]
                st.node_x[j] = xn
                st.node_v[j] = vn
                ke += 0.5 * m * wp.dot(vn, vn)
                pe -= m * wp.dot(g, xn)
    return ke, pe


@wp.func
def energy_ledger(out: OutputArrays, acc: MeanArrays, i: int, ke: float, pe: float, e_el: float, led: Ledger,
                  n_sub: int, dt: float):
    """Energy row of lander i: present kinetic, potential and elastic energy; cumulative
    absorbed, damping, friction and external work; and the integrated time."""
    out.energy[i, ENERGY_KINETIC] = ke
    out.energy[i, ENERGY_GRAVITY] = pe
    out.energy[i, ENERGY_ELASTIC] = e_el
    out.energy[i, ENERGY_ABSORBED] = out.energy[i, ENERGY_ABSORBED] + led.absorbed
    out.energy[i, ENERGY_STRUT_DAMPING] = out.energy[i, ENERGY_STRUT_DAMPING] + led.strut_damping
    out.energy[i, ENERGY_CONTACT_DAMPING] = out.energy[i, ENERGY_CONTACT_DAMPING] + led.contact_damping
    out.energy[i, ENERGY_FRICTION] = out.energy[i, ENERGY_FRICTION] + led.friction
    out.energy[i, ENERGY_EXTERNAL] = out.energy[i, ENERGY_EXTERNAL] + led.external
    acc.acc_time[i] = acc.acc_time[i] + float(n_sub) * dt
