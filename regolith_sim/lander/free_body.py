"""Free bodies of the rigid ground in the lander kernel: loose boulders (solid spheres and
closed meshes) that the footpads push and that rest, slide and roll on the ground under
gravity.

The surface (:class:`~regolith_sim.contact.surface.SurfaceParams`) holds their constants
(``free``: radius, mass, inertia, start centre); every lander of a batch moves its own
copy (``StateArrays.fb_*``, index ``fi = i MAX_FREE + b``), so batch variants do not share
a boulder. The kernel integrates them in the lander's sub-step loop, with the same
symplectic Euler and the same contact laws as the pads (the lander's ``GroundParams``):

* **pad - body** (:func:`free_pad_contact`, per leg): the pad is a ball of radius
  ``pad_reach`` about its pivot. A sphere: the penetration is ``pad_reach + r - |P - X|``
  along ``n = (P - X) / |P - X|``, the body's contact point ``X + r n``. A mesh: the
  signed distance ``d`` of the pivot to it (its distance field in the body frame) and the
  normal ``n`` there, the penetration ``pad_reach - d``, the contact point ``P - d n``. The
  normal law with its own impact latch per pad-body pair; friction on the relative
  velocity of the pad and the body's contact point (the body's spin included) with the
  effective mass ``1 / (1/m_pad + 1/m_b)``, ``m_b`` the body's at that point (a solid
  sphere: ``2 m / 7``; a mesh, conservatively: ``1 / (1/m + |a|^2 / I_min)``, ``a`` the arm,
  ``I_min`` the smallest principal moment). The force acts on the pad and, equal and
  opposite, on the body at that point (its torque ``a x (-F)``).
* **body - ground** (:func:`free_bodies_substep`): a sphere: the normal law on
  ``r - d(X)`` along the surface normal (the ground and the fixed bodies; free bodies do
  not meet each other), friction at the contact point ``X - r n`` with the trial velocity
  of the sub-step and the effective mass ``2 m / 7``, as
  :func:`regolith_sim.contact.surface.advance_spheres`. A mesh: every contact point (the
  vertices of its convex hull: on a plane its deepest point is one of them) below the
  surface is a contact of the normal law with its own impact latch, friction at it with
  the point's effective mass shared among the points in contact; its rotation by the
  exponential map of ``omega = R I^-1 R^T L``, as the lander body's. Gravity.

Energy: the contacts' elastic energy goes to the ledger's elastic column, their damping
and friction work (taken with the end-of-sub-step velocities, as for the pads) to the
contact-damping and friction columns, the bodies' kinetic and potential energy to the
kinetic and gravity columns (:func:`free_write_back`), so the run's energy closure covers
them. The positions are kept as increments within a call (``fb_dx``, ``fb_dv``), as the
lander's, against float32 round-off.
"""

from __future__ import annotations

import warp as wp

from regolith_sim.contact.rigid_ground import GroundParams, ground_friction_force, ground_normal_force
from regolith_sim.contact.surface import FREE_MESH, SurfaceParams, body_distance, surface_distance

from .layout import MAX_FREE, MAX_LEGS, MAX_POINTS, OutputArrays, StateArrays
from .substep import Ledger

__all__ = ["free_clear", "free_forces_start", "free_pad_contact", "free_bodies_substep", "free_write_back"]


@wp.func
def free_clear(sf: SurfaceParams, st: StateArrays, i: int):
    """Zero the call's increments of lander i's free bodies."""
    for b in range(sf.n_free):
        fi = i * MAX_FREE + b
        st.fb_dx[fi] = wp.vec3(0.0, 0.0, 0.0)
        st.fb_dv[fi] = wp.vec3(0.0, 0.0, 0.0)


@wp.func
def free_forces_start(sf: SurfaceParams, st: StateArrays, i: int, g: wp.vec3):
    """Start the sub-step's force (gravity) and torque sums of lander i's free bodies."""
    for b in range(sf.n_free):
        fi = i * MAX_FREE + b
        st.fb_f[fi] = sf.free[b].mass * g
        st.fb_t[fi] = wp.vec3(0.0, 0.0, 0.0)


@wp.func
def free_pad_contact(gp: GroundParams, sf: SurfaceParams, st: StateArrays, pad_reach: float, pad_mass: float,
                     li: int, i: int, P: wp.vec3, vP: wp.vec3, dt: float):
    """Contact of pad li (pivot ``P``, velocity ``vP``) with lander i's free bodies: adds
    the reaction to each body's force and torque sums and keeps the damping and friction
    parts for the ledger. Returns ``(force on the pad N, elastic energy J, largest
    penetration m)``."""
    f_pad = wp.vec3(0.0, 0.0, 0.0)
    e_el = float(0.0)
    pen = float(-1.0e30)
    for b in range(sf.n_free):
        fs = sf.free[b]
        fi = i * MAX_FREE + b
        pi = li * MAX_FREE + b
        X = st.fb_x[fi] + st.fb_dx[fi]
        V = st.fb_v[fi] + st.fb_dv[fi]
        W = st.fb_w[fi]
        r = P - X
        L = wp.length(r)
        n = wp.vec3(0.0, 0.0, 1.0)
        delta = float(0.0)
        arm = wp.vec3(0.0, 0.0, 0.0)
        inv_mb = float(0.0)  # 1/kg, the body's inverse mass at the contact point
        if fs.kind == FREE_MESH:
            q = st.fb_q[fi]
            db, nb = body_distance(sf, fs.shape, wp.quat_rotate_inv(q, r))
            n = wp.quat_rotate(q, nb)
            delta = pad_reach - db
            arm = r - db * n
            inv_mb = 1.0 / fs.mass + wp.dot(arm, arm) / fs.inertia
        else:
            if L > 0.0:
                n = r / L
            delta = pad_reach + fs.radius - L
            arm = fs.radius * n
            inv_mb = 3.5 / fs.mass
        vrel = vP - (V + wp.cross(W, arm))
        ddot = -wp.dot(vrel, n)
        pen = wp.max(pen, delta)
        fd = wp.vec3(0.0, 0.0, 0.0)
        ft = wp.vec3(0.0, 0.0, 0.0)
        if gp.enabled == 1 and delta > 0.0:
            if st.fb_pad_contact[pi] == 0:
                st.fb_pad_vimpact[pi] = wp.max(ddot, 1.0e-3)
                st.fb_pad_contact[pi] = 1
            nf, nfe, ue = ground_normal_force(gp, delta, ddot, st.fb_pad_vimpact[pi])
            m_eff = 1.0 / (1.0 / pad_mass + inv_mb)
            ft = ground_friction_force(gp, vrel - wp.dot(vrel, n) * n, nf, m_eff, dt)
            fd = (nf - nfe) * n
            f = nf * n + ft
            f_pad = f_pad + f
            e_el = e_el + ue
            st.fb_f[fi] = st.fb_f[fi] - f
            st.fb_t[fi] = st.fb_t[fi] + wp.cross(arm, -f)
        else:
            st.fb_pad_contact[pi] = 0
        st.fb_pad_fd[pi] = fd
        st.fb_pad_ft[pi] = ft
        st.fb_pad_arm[pi] = arm
    return f_pad, e_el, pen


@wp.func
def _rotate(q: wp.quat, w: wp.vec3, dt: float):
    """The attitude ``q`` turned by the angular velocity ``w`` (rad/s) over ``dt`` (s)."""
    wn = wp.length(w)
    qn = q
    if wn > 0.0:
        qn = wp.normalize(wp.quat_from_axis_angle(w / wn, wn * dt) * q)
    return qn


@wp.func
def _sphere_substep(gp: GroundParams, sf: SurfaceParams, st: StateArrays, out: OutputArrays, fi: int, b: int,
                    integrate: bool, dt: float, led: Ledger):
    """Free sphere fi on the ground at one sub-step (see the module text). Returns
    ``(ledger, elastic energy J)``."""
    fs = sf.free[b]
    m = fs.mass
    e_el = float(0.0)
    X = st.fb_x[fi] + st.fb_dx[fi]
    V = st.fb_v[fi] + st.fb_dv[fi]
    W = st.fb_w[fi]
    f = st.fb_f[fi]
    tq = st.fb_t[fi]
    d, n = surface_distance(sf, X)
    delta = fs.radius - d
    rc = -fs.radius * n
    nf = float(0.0)
    nfe = float(0.0)
    ft = wp.vec3(0.0, 0.0, 0.0)
    if gp.enabled == 1 and delta > 0.0:
        vn = wp.dot(V, n)
        if st.fb_contact[fi] == 0:
            st.fb_vimpact[fi] = wp.max(-vn, 1.0e-3)
            st.fb_contact[fi] = 1
        nf, nfe, ue = ground_normal_force(gp, delta, -vn, st.fb_vimpact[fi])
        e_el = e_el + ue
        v_trial = V + dt * (f + nf * n) / m
        w_trial = W + dt * tq / fs.inertia
        vc = v_trial + wp.cross(w_trial, rc)
        ft = ground_friction_force(gp, vc - wp.dot(vc, n) * n, nf, 2.0 * m / 7.0, dt)
        f = f + nf * n + ft
        tq = tq + wp.cross(rc, ft)
    else:
        st.fb_contact[fi] = 0
    if integrate:
        v_new = V + dt * f / m
        w_new = W + dt * tq / fs.inertia
        st.fb_dv[fi] = v_new - st.fb_v[fi]
        st.fb_dx[fi] = st.fb_dx[fi] + dt * v_new
        st.fb_w[fi] = w_new
        st.fb_q[fi] = _rotate(st.fb_q[fi], w_new, dt)
        led.contact_damping = led.contact_damping + (nf - nfe) * (-wp.dot(v_new, n)) * dt
        led.friction = led.friction - wp.dot(ft, v_new + wp.cross(w_new, rc)) * dt
        out.fb_max_disp[fi] = wp.max(out.fb_max_disp[fi], wp.length(X + dt * v_new - st.fb_home[fi]))
        out.fb_max_speed[fi] = wp.max(out.fb_max_speed[fi], wp.length(v_new))
    return led, e_el


@wp.func
def _mesh_substep(gp: GroundParams, sf: SurfaceParams, st: StateArrays, out: OutputArrays, fi: int, b: int,
                  integrate: bool, dt: float, led: Ledger):
    """Free mesh body fi on the ground at one sub-step: its contact points (see the module
    text). Returns ``(ledger, elastic energy J)``."""
    fs = sf.free[b]
    m = fs.mass
    e_el = float(0.0)
    X = st.fb_x[fi] + st.fb_dx[fi]
    V = st.fb_v[fi] + st.fb_dv[fi]
    q = st.fb_q[fi]
    L = st.fb_L[fi]
    R = wp.quat_to_matrix(q)
    Iinv_w = R * fs.inertia_body_inv * wp.transpose(R)
    W = Iinv_w * L
    f = st.fb_f[fi]
    tq = st.fb_t[fi]
    d0, n0 = surface_distance(sf, X)
    touched = int(0)
    count = int(0)
    if gp.enabled == 1 and d0 < fs.radius:  # the bounding sphere reaches the surface
        touched = 1
        share = 1.0 / float(wp.max(st.fb_npts[fi], 1))  # friction's effective mass, shared by the points
        a_free = st.fb_f[fi] / m  # gravity and the pads' push, for the friction trial
        for c in range(fs.n_pts):
            ci = fi * MAX_POINTS + c
            arm = wp.quat_rotate(q, sf.free_points[fs.pt_offset + c])
            d, n = surface_distance(sf, X + arm)
            fd = wp.vec3(0.0, 0.0, 0.0)
            ft = wp.vec3(0.0, 0.0, 0.0)
            if d < 0.0:
                count = count + 1
                vc = V + wp.cross(W, arm)
                vn = wp.dot(vc, n)
                if st.fb_pt_contact[ci] == 0:
                    st.fb_pt_vimpact[ci] = wp.max(-vn, 1.0e-3)
                    st.fb_pt_contact[ci] = 1
                nf, nfe, ue = ground_normal_force(gp, -d, -vn, st.fb_pt_vimpact[ci])
                e_el = e_el + ue
                m_eff = share / (1.0 / m + wp.dot(arm, arm) / fs.inertia)
                vt = vc + dt * (a_free + (nf / m) * n)
                ft = ground_friction_force(gp, vt - wp.dot(vt, n) * n, nf, m_eff, dt)
                fd = (nf - nfe) * n
                fc = nf * n + ft
                f = f + fc
                tq = tq + wp.cross(arm, fc)
            else:
                st.fb_pt_contact[ci] = 0
            st.fb_pt_fd[ci] = fd
            st.fb_pt_ft[ci] = ft
            st.fb_pt_arm[ci] = arm
    else:
        for c in range(fs.n_pts):
            st.fb_pt_contact[fi * MAX_POINTS + c] = 0
    st.fb_npts[fi] = count
    if integrate:
        v_new = V + dt * f / m
        L_new = L + dt * tq
        w_new = Iinv_w * L_new
        st.fb_dv[fi] = v_new - st.fb_v[fi]
        st.fb_dx[fi] = st.fb_dx[fi] + dt * v_new
        st.fb_L[fi] = L_new
        st.fb_w[fi] = w_new
        st.fb_q[fi] = _rotate(q, w_new, dt)
        if touched == 1:
            for c in range(fs.n_pts):
                ci = fi * MAX_POINTS + c
                vc = v_new + wp.cross(w_new, st.fb_pt_arm[ci])
                led.contact_damping = led.contact_damping - wp.dot(st.fb_pt_fd[ci], vc) * dt
                led.friction = led.friction - wp.dot(st.fb_pt_ft[ci], vc) * dt
        out.fb_max_disp[fi] = wp.max(out.fb_max_disp[fi], wp.length(X + dt * v_new - st.fb_home[fi]))
        out.fb_max_speed[fi] = wp.max(out.fb_max_speed[fi], wp.length(v_new))
    return led, e_el


@wp.func
def free_bodies_substep(gp: GroundParams, sf: SurfaceParams, st: StateArrays, out: OutputArrays, i: int,
                        n_legs: int, g: wp.vec3, integrate: bool, dt: float, led: Ledger):
    """Lander i's free bodies at one sub-step, after the legs (their pad forces summed):
    the ground contact, then (``integrate``) the symplectic Euler update and the ledger's
    damping and friction work of the ground and pad contacts (the pads already updated).
    Returns ``(ledger, elastic energy of the ground contacts J)``."""
    e_el = float(0.0)
    for b in range(sf.n_free):
        fi = i * MAX_FREE + b
        out.fb_max_force[fi] = wp.max(out.fb_max_force[fi], wp.length(st.fb_f[fi] - sf.free[b].mass * g))
        e_b = float(0.0)
        if sf.free[b].kind == FREE_MESH:
            led, e_b = _mesh_substep(gp, sf, st, out, fi, b, integrate, dt, led)
        else:
            led, e_b = _sphere_substep(gp, sf, st, out, fi, b, integrate, dt, led)
        e_el = e_el + e_b
    if integrate:
        for k in range(n_legs):
            li = i * MAX_LEGS + k
            ip = li * 2 + 1
            vP = st.node_v[ip] + st.node_dv[ip]
            for b in range(sf.n_free):
                fi = i * MAX_FREE + b
                pi = li * MAX_FREE + b
                vrel = vP - (st.fb_v[fi] + st.fb_dv[fi] + wp.cross(st.fb_w[fi], st.fb_pad_arm[pi]))
                led.contact_damping = led.contact_damping - wp.dot(st.fb_pad_fd[pi], vrel) * dt
                led.friction = led.friction - wp.dot(st.fb_pad_ft[pi], vrel) * dt
    return led, e_el


@wp.func
def free_write_back(sf: SurfaceParams, st: StateArrays, i: int, g: wp.vec3):
    """Lander i's free bodies at the end of the call; returns their ``(kinetic, gravity
    potential)`` energy (J)."""
    ke = float(0.0)
    pe = float(0.0)
    for b in range(sf.n_free):
        fs = sf.free[b]
        fi = i * MAX_FREE + b
        x = st.fb_x[fi] + st.fb_dx[fi]
        v = st.fb_v[fi] + st.fb_dv[fi]
        w = st.fb_w[fi]
        st.fb_x[fi] = x
        st.fb_v[fi] = v
        st.fb_dx[fi] = wp.vec3(0.0, 0.0, 0.0)
        st.fb_dv[fi] = wp.vec3(0.0, 0.0, 0.0)
        if fs.kind == FREE_MESH:
            R = wp.quat_to_matrix(st.fb_q[fi])
            w = R * fs.inertia_body_inv * wp.transpose(R) * st.fb_L[fi]
            st.fb_w[fi] = w
            ke += 0.5 * fs.mass * wp.dot(v, v) + 0.5 * wp.dot(w, st.fb_L[fi])
        else:
            ke += 0.5 * fs.mass * wp.dot(v, v) + 0.5 * fs.inertia * wp.dot(w, w)
        pe -= fs.mass * wp.dot(g, x)
    return ke, pe
