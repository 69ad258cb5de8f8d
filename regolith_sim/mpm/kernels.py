"""Warp kernels of the explicit MPM step (device-agnostic: cpu and cuda).

Phases (one kernel each, ``g2p`` and ``stress_update`` fused):

``p2g``            particle mass, APIC momentum and stress-divergence impulse to the grid
``grid_update``    momentum -> velocity, gravity, damping
``grid_boundary``  face conditions (fixed, roller, absorbing dashpots)
``g2p`` + ``stress_update``  grid velocity -> particle velocity, affine matrix,
                   position; objective stress update with the constitutive law, volume,
                   plastic strain, bulk viscosity

Shape functions are quadratic B-splines on a uniform grid of cell size h. The transfer is
APIC with the MLS-MPM force (Hu et al. 2018): with D = h²/4 I the node impulse of a
particle is  w_ip (m_p v_p + (m_p C_p - dt 4/h² V_p σ_p)(x_i - x_p)).
"""

from __future__ import annotations

import warp as wp

from regolith_sim.materials.mohr_coulomb import MohrCoulombParams, mohr_coulomb_return, mohr_coulomb_viscoplastic_return

# boundary kinds (index into model.BOUNDARY_KINDS)
BC_FREE = wp.constant(0)
BC_FIXED = wp.constant(1)
BC_ROLLER = wp.constant(2)
BC_ABSORBING = wp.constant(3)

DASHPOT_BETA = wp.constant(25.0 / 48.0)
"""Mass fraction of a boundary node column (wall node 1/2, ghost node 1/48, in units of
ρ A h) of a half-space filled with material up to the wall plane (quadratic B-splines)."""

DAMP_NONE = wp.constant(0)
DAMP_VISCOUS = wp.constant(1)
DAMP_LOCAL = wp.constant(2)


wp.set_module_options({"enable_backward": False})  # never differentiated: no adjoint code


# --------------------------------------------------------------------------- helpers
@wp.func
def _bspline_row(f: float):
    """Quadratic B-spline weights of the 3 nodes base, base+1, base+2 for the local
    coordinate f = x/h - base in [0.5, 1.5)."""
    a = 1.5 - f
    b = f - 1.0
    c = f - 0.5
    return wp.vec3(0.5 * a * a, 0.75 - b * b, 0.5 * c * c)


@wp.func
def stencil(x: wp.vec3, origin: wp.vec3, inv_h: float, dims: wp.vec3i):
    """Base node, local coordinate (in cells) and weights W[axis][node] of a particle.

    The base index is clamped so that the 3x3x3 stencil stays inside the grid (a particle
    outside the domain box then gets wrong weights but never touches memory outside)."""
    xl = (x - origin) * inv_h
    bx = wp.clamp(int(wp.floor(xl[0] - 0.5)), 0, dims[0] - 3)
    by = wp.clamp(int(wp.floor(xl[1] - 0.5)), 0, dims[1] - 3)
    bz = wp.clamp(int(wp.floor(xl[2] - 0.5)), 0, dims[2] - 3)
    fx = xl - wp.vec3(float(bx), float(by), float(bz))
    wx = _bspline_row(fx[0])
    wy = _bspline_row(fx[1])
    wz = _bspline_row(fx[2])
    W = wp.mat33(wx[0], wx[1], wx[2], wy[0], wy[1], wy[2], wz[0], wz[1], wz[2])
    return wp.vec3i(bx, by, bz), fx, W


@wp.func
def trace3(a: wp.mat33):
    return a[0, 0] + a[1, 1] + a[2, 2]


@wp.func
def identity3():
    return wp.mat33(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


# --------------------------------------------------------------------------- p2g
@wp.kernel
def p2g_kernel(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    C: wp.array(dtype=wp.mat33),
    stress: wp.array(dtype=wp.mat33),
    visc_stress: wp.array(dtype=float),
    volume: wp.array(dtype=float),
    mass: wp.array(dtype=float),
    origin: wp.vec3,
    h: float,
    inv_h: float,
    dims: wp.vec3i,
    dt: float,
    with_momentum: int,
    with_force: int,
    grid_mass: wp.array3d(dtype=float),
    grid_mom: wp.array3d(dtype=wp.vec3),
    grid_force: wp.array3d(dtype=wp.vec3),
):
    """Phase ``p2g``: scatter mass, APIC momentum and the stress impulse
    -dt V σ ∇w (MLS gradient w 4/h² (x_i - x_p)) of each particle to its 27 nodes.

    ``grid_mom`` receives momentum (kg m/s). The stress used is the Cauchy stress plus
    the isotropic bulk-viscosity stress. ``with_momentum = 0`` scatters forces only
    (boundary-reaction capture); ``with_force = 1`` also accumulates the internal force
    (N) into ``grid_force`` (needed by local damping)."""
    p = wp.tid()
    base, fx, W = stencil(x[p], origin, inv_h, dims)
    m = mass[p]
    sig = stress[p] + visc_stress[p] * identity3()
    fterm = (-4.0 * inv_h * inv_h * volume[p]) * sig
    affine = dt * fterm
    mv = wp.vec3(0.0)
    if with_momentum != 0:
        affine = affine + m * C[p]
        mv = m * v[p]
    for i in range(3):
        for j in range(3):
            for k in range(3):
                w = W[0, i] * W[1, j] * W[2, k]
                dpos = (wp.vec3(float(i), float(j), float(k)) - fx) * h
                gi = base[0] + i
                gj = base[1] + j
                gk = base[2] + k
                wp.atomic_add(grid_mass, gi, gj, gk, w * m)
                wp.atomic_add(grid_mom, gi, gj, gk, w * (mv + affine * dpos))
                if with_force != 0:
                    wp.atomic_add(grid_force, gi, gj, gk, w * (fterm * dpos))


# --------------------------------------------------------------------------- grid update
@wp.kernel
def grid_update_kernel(
    grid_mass: wp.array3d(dtype=float),
    grid_vel: wp.array3d(dtype=wp.vec3),
    grid_force: wp.array3d(dtype=wp.vec3),
    gravity: wp.vec3,
    dt: float,
    damping_mode: int,
    damping: float,
):
    """Phase ``grid_update``: node momentum -> velocity (in place), plus gravity and
    damping. Viscous damping: v <- v / (1 + α dt) (α in 1/s). Local (Cundall) damping:
    each force component is reduced by α |F| in the direction opposing the node's
    velocity before the step (0 <= α < 1). Empty nodes get zero velocity."""
    i, j, k = wp.tid()
    m = grid_mass[i, j, k]
    if m <= 0.0:
        grid_vel[i, j, k] = wp.vec3(0.0)
        return
    mom = grid_vel[i, j, k]
    vn = mom / m + dt * gravity
    if damping_mode == DAMP_VISCOUS:
        vn = vn / (1.0 + damping * dt)
    elif damping_mode == DAMP_LOCAL:
        fi = grid_force[i, j, k]
        f = fi + m * gravity
        vold = (mom - dt * fi) / m
        fd = wp.vec3(
            -damping * wp.abs(f[0]) * wp.sign(vold[0]),
            -damping * wp.abs(f[1]) * wp.sign(vold[1]),
            -damping * wp.abs(f[2]) * wp.sign(vold[2]),
        )
        vn = vn + (dt / m) * fd
    grid_vel[i, j, k] = vn


# --------------------------------------------------------------------------- boundaries
@wp.kernel
def grid_boundary_kernel(
    grid_mass: wp.array3d(dtype=float),
    grid_vel: wp.array3d(dtype=wp.vec3),
    grid_reaction: wp.array3d(dtype=wp.vec3),
    dims: wp.vec3i,
    face_kind: wp.array(dtype=wp.int32),
    face_backing: wp.array(dtype=wp.int32),
    face_wave_speed: wp.array(dtype=wp.vec2),
    h: float,
    dt: float,
    absorbing_on: int,
    capture: int,
):
    """Phase ``grid_boundary``: face conditions on the wall and ghost node layers.

    * fixed: v = 0; roller: v·n = 0.
    * absorbing (on): the recorded static reaction R (N) is applied, v += dt R / m, then
      Lysmer–Kuhlemeyer dashpots, implicitly. A node of the wall or ghost layer with mass
      m stands for the face area A = m / (β ρ h) (β = 25/48, the mass of a node column
      of a half-space in units of ρ A h), so the traction -ρ c_p v_n n - ρ c_s v_t gives
      v_n <- v_n / (1 + dt c_p / (β h)), v_t <- v_t / (1 + dt c_s / (β h)); this holds
      on partly covered faces, edges and corners without any area bookkeeping.
    * absorbing (off): acts as its backing (roller or fixed).
    * ``capture = 1``: on absorbing faces the backing constraint is applied to the wall,
      ghost and first inner node layers (every node whose stencil crosses the wall) and
      its impulse is recorded as R = m Δv / dt."""
    i, j, k = wp.tid()
    m = grid_mass[i, j, k]
    if m <= 0.0:
        return
    idx = wp.vec3i(i, j, k)
    v = grid_vel[i, j, k]
    if absorbing_on != 0 and capture == 0:
        v = v + (dt / m) * grid_reaction[i, j, k]
    for f in range(6):
        ax = f // 2
        side = f % 2
        c = idx[ax]
        n_ax = dims[ax]
        # distance in nodes from the wall layer (0 wall, -1 ghost, 1 first inner layer)
        depth = c - 1
        if side == 1:
            depth = n_ax - 2 - c
        kind = face_kind[f]
        if kind == BC_ABSORBING and capture != 0:
            # the static reaction is taken on every node whose stencil crosses the wall
            if depth <= 1:
                cons = BC_ROLLER
                if face_backing[f] == 1:
                    cons = BC_FIXED
                dv = wp.vec3(0.0)
                if cons == BC_FIXED:
                    dv = -v
                else:
                    dv[ax] = -v[ax]
                grid_reaction[i, j, k] = grid_reaction[i, j, k] + (m / dt) * dv
                v = v + dv
        elif depth <= 0 and kind != BC_FREE:
            if kind == BC_ABSORBING and absorbing_on != 0:
                # dashpot rate c / (β h): traction ρ c v on the area m / (β ρ h) of the node
                rate = face_wave_speed[f] * (1.0 / (DASHPOT_BETA * h))
                fac_n = 1.0 / (1.0 + dt * rate[0])
                fac_t = 1.0 / (1.0 + dt * rate[1])
                vn = v[ax]
                vt = wp.vec3(v[0], v[1], v[2])
                vt[ax] = 0.0
                v = vt * fac_t
                v[ax] = vn * fac_n
            else:
                cons = kind
                if kind == BC_ABSORBING:
                    cons = BC_ROLLER
                    if face_backing[f] == 1:
                        cons = BC_FIXED
                if cons == BC_FIXED:
                    v = wp.vec3(0.0)
                else:
                    v[ax] = 0.0
    grid_vel[i, j, k] = v


# --------------------------------------------------------------------------- g2p + stress
@wp.func
def objective_trial_stress(sig: wp.mat33, L: wp.mat33, dt: float, K: float, G: float):
    """Hypoelastic trial stress with the Jaumann rate, integrated with the Hughes–Winget
    rotation Q = (I - dt W/2)^-1 (I + dt W/2):  σ_tr = Q σ Qᵀ + dt (K tr(D) I + 2 G dev D)."""
    I = identity3()
    Lt = wp.transpose(L)
    D = 0.5 * (L + Lt)
    Wm = 0.5 * (L - Lt)
    Q = wp.inverse(I - (0.5 * dt) * Wm) * (I + (0.5 * dt) * Wm)
    rot = Q * sig * wp.transpose(Q)
    trD = trace3(D)
    devD = D - (trD / 3.0) * I
    return rot + dt * ((K * trD) * I + (2.0 * G) * devD)


@wp.func
def bulk_viscosity_stress(rate_vol: float, rho: float, cd: float, le: float, b1: float, b2: float,
                          linear_in_tension: int):
    """Abaqus/Explicit bulk-viscosity stress (tension positive; -p_bv of Abaqus):
    b1 ρ c_d L ε̇_vol + ρ (b2 L)² |ε̇_vol| min(0, ε̇_vol); the linear term is dropped in
    expansion when ``linear_in_tension = 0``."""
    s = float(0.0)
    if rate_vol < 0.0 or linear_in_tension != 0:
        s = b1 * rho * cd * le * rate_vol
    if rate_vol < 0.0:
        bl = b2 * le
        s = s - rho * bl * bl * rate_vol * rate_vol
    return s


@wp.kernel
def g2p_stress_kernel(
    x_in: wp.array(dtype=wp.vec3),
    stress_in: wp.array(dtype=wp.mat33),
    volume_in: wp.array(dtype=float),
    eps_in: wp.array(dtype=float),
    mass: wp.array(dtype=float),
    mat_id: wp.array(dtype=wp.int32),
    grid_vel: wp.array3d(dtype=wp.vec3),
    origin: wp.vec3,
    h: float,
    inv_h: float,
    dims: wp.vec3i,
    dt: float,
    lo: wp.vec3,
    hi: wp.vec3,
    max_speed: float,
    mat_params: wp.array(dtype=MohrCoulombParams),
    mat_model: wp.array(dtype=wp.int32),
    b1: float,
    b2: float,
    linear_in_tension: int,
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
    C_out: wp.array(dtype=wp.mat33),
    stress_out: wp.array(dtype=wp.mat33),
    volume_out: wp.array(dtype=float),
    eps_out: wp.array(dtype=float),
    visc_out: wp.array(dtype=float),
):
    """Phases ``g2p`` and ``stress_update`` (fused; in-place safe: each thread touches
    only its own particle).

    g2p: v_p = Σ w v_i, C_p = 4/h² Σ w v_i ⊗ (x_i - x_p), x_p += dt v_p (the speed is
    capped at ``max_speed``; the position is held inside the domain box).
    stress_update with L = C_p: V <- V det(I + dt L); σ_trial from the Jaumann rate
    (Hughes–Winget); Mohr–Coulomb return for plastic materials (Duvaut–Lions
    viscoplastic where the material's relaxation time is > 0); ε^p accumulation; bulk
    viscosity stress from ε̇_vol = tr L at the new density."""
    p = wp.tid()
    xp = x_in[p]
    base, fx, W = stencil(xp, origin, inv_h, dims)
    vp = wp.vec3(0.0)
    B = wp.mat33(0.0)
    for i in range(3):
        for j in range(3):
            for k in range(3):
                w = W[0, i] * W[1, j] * W[2, k]
                dpos = (wp.vec3(float(i), float(j), float(k)) - fx) * h
                gv = grid_vel[base[0] + i, base[1] + j, base[2] + k]
                vp = vp + w * gv
                B = B + w * wp.outer(gv, dpos)
    L = (4.0 * inv_h * inv_h) * B
    sp = wp.length(vp)
    if sp > max_speed:
        vp = vp * (max_speed / sp)
    xn = xp + dt * vp
    xn = wp.vec3(wp.clamp(xn[0], lo[0], hi[0]), wp.clamp(xn[1], lo[1], hi[1]), wp.clamp(xn[2], lo[2], hi[2]))
    x_out[p] = xn
    v_out[p] = vp
    C_out[p] = L

    # ---- stress_update
    mid = mat_id[p]
    prm = mat_params[mid]
    K = prm.bulk_modulus
    G = prm.shear_modulus
    I = identity3()
    J = wp.determinant(I + dt * L)
    vol = volume_in[p] * J
    sig_tr = objective_trial_stress(stress_in[p], L, dt, K, G)
    sig = sig_tr
    deps = float(0.0)
    if mat_model[mid] == 1:
        res = mohr_coulomb_viscoplastic_return(sig_tr, prm, dt)
        sig = res[0]
        deps = res[1]  # equivalent plastic strain increment sqrt(2/3 dε^p:dε^p)
    stress_out[p] = sig
    volume_out[p] = vol
    eps_out[p] = eps_in[p] + deps
    rho = mass[p] / vol
    cd = wp.sqrt((K + 4.0 / 3.0 * G) / rho)
    visc_out[p] = bulk_viscosity_stress(trace3(L), rho, cd, h, b1, b2, linear_in_tension)


# --------------------------------------------------------------------------- reductions
@wp.kernel
def max_signal_speed_kernel(
    v: wp.array(dtype=wp.vec3),
    volume: wp.array(dtype=float),
    mass: wp.array(dtype=float),
    mat_id: wp.array(dtype=wp.int32),
    mat_params: wp.array(dtype=MohrCoulombParams),
    out: wp.array(dtype=float),
):
    """max over particles of c_p(ρ) + |v| with c_p = sqrt((K + 4G/3) V / m) (m/s)."""
    p = wp.tid()
    prm = mat_params[mat_id[p]]
    M = prm.bulk_modulus + 4.0 / 3.0 * prm.shear_modulus
    c = wp.sqrt(M * volume[p] / mass[p]) + wp.length(v[p])
    wp.atomic_max(out, 0, c)


@wp.kernel
def max_speed_kernel(v: wp.array(dtype=wp.vec3), out: wp.array(dtype=float)):
    p = wp.tid()
    wp.atomic_max(out, 0, wp.length(v[p]))


@wp.func
def _finite_mat(a: wp.mat33):
    ok = True
    for i in range(3):
        for j in range(3):
            if not wp.isfinite(a[i, j]):
                ok = False
    return ok


@wp.kernel
def finite_kernel(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    C: wp.array(dtype=wp.mat33),
    stress: wp.array(dtype=wp.mat33),
    volume: wp.array(dtype=float),
    first_bad: wp.array(dtype=wp.int32),
):
    """Smallest particle index with a non-finite field or a non-positive volume."""
    p = wp.tid()
    ok = wp.isfinite(x[p]) and wp.isfinite(v[p]) and wp.isfinite(volume[p]) and volume[p] > 0.0
    if ok:
        ok = _finite_mat(stress[p]) and _finite_mat(C[p])
    if not ok:
        wp.atomic_min(first_bad, 0, p)


# --------------------------------------------------------------------------- sorting
@wp.kernel
def cell_key_kernel(
    x: wp.array(dtype=wp.vec3),
    origin: wp.vec3,
    inv_h: float,
    dims: wp.vec3i,
    keys: wp.array(dtype=wp.int32),
    values: wp.array(dtype=wp.int32),
):
    """Linear index (x fastest... z slowest order: i*ny*nz + j*nz + k) of the base node."""
    p = wp.tid()
    xl = (x[p] - origin) * inv_h
    bx = wp.clamp(int(wp.floor(xl[0] - 0.5)), 0, dims[0] - 3)
    by = wp.clamp(int(wp.floor(xl[1] - 0.5)), 0, dims[1] - 3)
    bz = wp.clamp(int(wp.floor(xl[2] - 0.5)), 0, dims[2] - 3)
    keys[p] = (bx * dims[1] + by) * dims[2] + bz
    values[p] = p


@wp.kernel
def gather_vec3_kernel(src: wp.array(dtype=wp.vec3), perm: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.vec3)):
    p = wp.tid()
    dst[p] = src[perm[p]]


@wp.kernel
def gather_mat33_kernel(src: wp.array(dtype=wp.mat33), perm: wp.array(dtype=wp.int32),
                        dst: wp.array(dtype=wp.mat33)):
    p = wp.tid()
    dst[p] = src[perm[p]]


@wp.kernel
def gather_float_kernel(src: wp.array(dtype=float), perm: wp.array(dtype=wp.int32), dst: wp.array(dtype=float)):
    p = wp.tid()
    dst[p] = src[perm[p]]


@wp.kernel
def gather_int_kernel(src: wp.array(dtype=wp.int32), perm: wp.array(dtype=wp.int32),
                      dst: wp.array(dtype=wp.int32)):
    p = wp.tid()
    dst[p] = src[perm[p]]
