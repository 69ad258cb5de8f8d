"""Fast-path kernels of the explicit MPM step (device-agnostic: cpu and cuda).

Same physics as :mod:`regolith_sim.mpm.kernels` (the reference path), arranged for GPU
throughput. The grid is one ``vec4`` array per node, ``(p_x, p_y, p_z, m)`` (momentum
or velocity in the first three components, mass in the last), so a node update is one
16-byte access; ``Grid.vel`` and ``Grid.mass`` are strided views of it. The levers
(each one switchable in :class:`regolith_sim.mpm.SolverConfig`, see docs/benchmarks.md):

``p2g`` scatter (phase ``p2g``)
    * ``atomic`` — one thread per particle, ``wp.atomic_add`` of a ``vec4`` per node;
    * ``red4``   — the same with one vector reduction ``red.global.add.v4.f32`` per node
      on sm_90 and newer (four scalar atomics elsewhere, and on the CPU);
    * ``tile``   — particles sorted by cell are taken in chunks (one thread block per
      chunk); every chunk accumulates into a shared-memory tile of 8x8x8 nodes
      (``wp.tile_scatter_add``) and adds the non-empty tile nodes to the grid at the
      end, so a node receives one global update per chunk instead of one per particle.
      A particle whose stencil leaves the tile (unsorted, or moved far since the last
      sort) is scattered with global atomics instead: the result never depends on the
      sort, only the speed does.
    * ``rotate`` (atomic/red4/tile) — each particle visits its 27 nodes starting at node
      ``p mod 27``, so the 8 particles of a cell (consecutive threads after sorting) hit
      8 different nodes in the same instruction instead of one.
``g2p`` (phases ``g2p`` + ``stress_update``)
    * the Hughes–Winget rotation in closed form (Cayley transform of the spin, no
      matrix inverse);
    * the Mohr–Coulomb return is skipped for trial stresses that are clearly inside the
      yield surface (principal stresses in closed form, yield function below
      ``-ELASTIC_MARGIN`` times the stress scale); all other trial stresses go through
      the same return map as the reference path, so the results agree to round-off.
``fused`` (G2P2G)
    g2p + stress update of step n followed, in the same thread, by the p2g scatter of
    the updated particle for step n+1 into a second grid (one read of the particle
    state per step).

Sorting key (``sort_key``): base nodes are grouped in blocks of ``SORT_BLOCK`` =
(4, 4, 2) nodes; blocks are ordered x-major (z fastest), and so are the nodes inside a
block. Particles with the same base node stay contiguous, and a run of 256 particles
(32 cells at 8 per cell) covers one or two blocks, which fit the 8x8x8 tile with a
margin of one node for the motion between sorts.
"""

from __future__ import annotations

import warp as wp

from regolith_sim.materials.mohr_coulomb import MohrCoulombParams, mohr_coulomb_viscoplastic_return
from .kernels import bulk_viscosity_stress, identity3, stencil, trace3

wp.set_module_options({"enable_backward": False})

SORT_BLOCK = (4, 4, 2)
SBX = wp.constant(SORT_BLOCK[0])
SBY = wp.constant(SORT_BLOCK[1])
SBZ = wp.constant(SORT_BLOCK[2])

TILE_N = 8
"""Nodes per axis of the shared-memory tile of the ``tile`` scatter."""
TILE_NODES = TILE_N**3
TN = wp.constant(TILE_N)
TNODES = wp.constant(TILE_NODES)
TILE_MARGIN = wp.constant(1)
"""Nodes of the tile below the first particle's sort block (motion between sorts)."""

ELASTIC_MARGIN = wp.constant(2.0e-2)
"""A Mohr–Coulomb trial stress with f <= -ELASTIC_MARGIN (|s1| + |s3| + 2 c cos φ) from
the closed-form principal stresses is taken as elastic without the return map; the
closed-form eigenvalues are accurate to a few 1e-4 of the deviatoric radius in float32
(near repeated eigenvalues), so the margin keeps the decision identical."""

MODE_ATOMIC = 0
MODE_RED4 = 1


# --------------------------------------------------------------------------- helpers
_RED4_SNIPPET = r"""
#if defined(__CUDA_ARCH__) && (__CUDA_ARCH__ >= 900)
    float* _p = reinterpret_cast<float*>(wp::address(grid, i, j, k));
    asm volatile("red.global.add.v4.f32 [%0], {%1, %2, %3, %4};"
                 :: "l"(_p), "f"(value.c[0]), "f"(value.c[1]), "f"(value.c[2]), "f"(value.c[3]) : "memory");
#else
    wp::atomic_add(grid, i, j, k, value);
#endif
"""


@wp.func_native(_RED4_SNIPPET)
def red_add4(grid: wp.array3d(dtype=wp.vec4), i: int, j: int, k: int, value: wp.vec4):
    """grid[i, j, k] += value as one vector reduction (sm_90+), else four atomics."""
    ...


@wp.func
def add4(grid: wp.array3d(dtype=wp.vec4), i: int, j: int, k: int, value: wp.vec4, mode: int):
    if mode == MODE_RED4:
        red_add4(grid, i, j, k, value)
    else:
        wp.atomic_add(grid, i, j, k, value)


@wp.func
def base_node(x: wp.vec3, origin: wp.vec3, inv_h: float, dims: wp.vec3i):
    """Base node of the quadratic stencil (clamped as in :func:`kernels.stencil`)."""
    xl = (x - origin) * inv_h
    bx = wp.clamp(int(wp.floor(xl[0] - 0.5)), 0, dims[0] - 3)
    by = wp.clamp(int(wp.floor(xl[1] - 0.5)), 0, dims[1] - 3)
    bz = wp.clamp(int(wp.floor(xl[2] - 0.5)), 0, dims[2] - 3)
    return wp.vec3i(bx, by, bz)


@wp.func
def sort_key(b: wp.vec3i, dims: wp.vec3i):
    """Block-major key of base node ``b`` (see the module text)."""
    nby = (dims[1] - 2 + SBY - 1) // SBY
    nbz = (dims[2] - 2 + SBZ - 1) // SBZ
    blk = ((b[0] // SBX) * nby + b[1] // SBY) * nbz + b[2] // SBZ
    loc = ((b[0] % SBX) * SBY + b[1] % SBY) * SBZ + b[2] % SBZ
    return blk * (SBX * SBY * SBZ) + loc


@wp.func
def tile_origin(blk: int, b0: wp.vec3i, block_origin: int, dims: wp.vec3i):
    """First node of the shared tile of range ``blk``: for ranges that are sort blocks
    (``block_origin = 1``) the block's first base node less (1, 1, 2); otherwise the sort
    block of ``b0`` (the range's first particle) less one node."""
    if block_origin != 0:
        nby = (dims[1] - 2 + SBY - 1) // SBY
        nbz = (dims[2] - 2 + SBZ - 1) // SBZ
        bx = blk // (nby * nbz)
        r = blk - bx * (nby * nbz)
        by = r // nbz
        bz = r - by * nbz
        return wp.vec3i(bx * SBX - 1, by * SBY - 1, bz * SBZ - 2)
    return wp.vec3i(b0[0] - b0[0] % SBX - TILE_MARGIN, b0[1] - b0[1] % SBY - TILE_MARGIN,
                    b0[2] - b0[2] % SBZ - TILE_MARGIN)


@wp.func
def in_tile(base: wp.vec3i, to: wp.vec3i):
    lb = base - to
    return lb[0] >= 0 and lb[1] >= 0 and lb[2] >= 0 and lb[0] <= TN - 3 and lb[1] <= TN - 3 and lb[2] <= TN - 3


@wp.func
def _pick(w: wp.vec3, i: int):
    return wp.where(i == 0, w[0], wp.where(i == 1, w[1], w[2]))


@wp.func
def p2g_prepare(xp: wp.vec3, vp: wp.vec3, Cp: wp.mat33, sig: wp.mat33, visc: float, vol: float, m: float,
                origin: wp.vec3, h: float, inv_h: float, dims: wp.vec3i, dt: float):
    """Per-particle terms of the scatter: base node, weights W[axis][node], and the
    momentum of node offset (i, j, k) before weighting, ``a0 + ah (i, j, k)`` with
    ``ah = h (m C - dt 4/h² V (σ + q I))`` and ``a0 = m v - ah fx`` (equal to
    ``m v + (m C - dt 4/h² V σ)(x_i - x_p)`` of the reference kernel)."""
    base, fx, W = stencil(xp, origin, inv_h, dims)
    s = sig + visc * identity3()
    ah = h * (m * Cp - (dt * 4.0 * inv_h * inv_h * vol) * s)
    a0 = m * vp - ah * fx
    return base, W, a0, ah


@wp.func
def node_value(W: wp.mat33, i: int, j: int, k: int, a0: wp.vec3, ah: wp.mat33, m: float):
    w = W[0, i] * W[1, j] * W[2, k]
    mom = w * (a0 + ah * wp.vec3(float(i), float(j), float(k)))
    return wp.vec4(mom[0], mom[1], mom[2], w * m)


@wp.func
def node_value_dyn(W: wp.mat33, i: int, j: int, k: int, a0: wp.vec3, ah: wp.mat33, m: float):
    """:func:`node_value` for run-time offsets (no dynamic matrix indexing)."""
    wx = wp.vec3(W[0, 0], W[0, 1], W[0, 2])
    wy = wp.vec3(W[1, 0], W[1, 1], W[1, 2])
    wz = wp.vec3(W[2, 0], W[2, 1], W[2, 2])
    w = _pick(wx, i) * _pick(wy, j) * _pick(wz, k)
    mom = w * (a0 + ah * wp.vec3(float(i), float(j), float(k)))
    return wp.vec4(mom[0], mom[1], mom[2], w * m)


@wp.func
def scatter_global(grid4: wp.array3d(dtype=wp.vec4), base: wp.vec3i, W: wp.mat33, a0: wp.vec3, ah: wp.mat33,
                   m: float, mode: int):
    for i in range(3):
        for j in range(3):
            for k in range(3):
                add4(grid4, base[0] + i, base[1] + j, base[2] + k, node_value(W, i, j, k, a0, ah, m), mode)


@wp.func
def scatter_global_rot(grid4: wp.array3d(dtype=wp.vec4), base: wp.vec3i, W: wp.mat33, a0: wp.vec3, ah: wp.mat33,
                       m: float, mode: int, r: int):
    for it in range(27):
        q = (it + r) % 27
        i = q // 9
        j = (q // 3) % 3
        k = q % 3
        add4(grid4, base[0] + i, base[1] + j, base[2] + k, node_value_dyn(W, i, j, k, a0, ah, m), mode)


# --------------------------------------------------------------------------- g2p + stress
@wp.func
def cayley_rotation(L: wp.mat33, dt: float):
    """Q = (I - dt W/2)^-1 (I + dt W/2) for the spin W = skw L, in closed form:
    with S = dt W/2 and s its axial vector, Q = I + 2 (S + S²) / (1 + |s|²)."""
    S = (0.25 * dt) * (L - wp.transpose(L))
    s2 = S[2, 1] * S[2, 1] + S[0, 2] * S[0, 2] + S[1, 0] * S[1, 0]
    return identity3() + (2.0 / (1.0 + s2)) * (S + S * S)


@wp.func
def principal_extremes(s: wp.mat33):
    """Largest and smallest eigenvalue of the symmetric matrix ``s`` in closed form
    (trigonometric solution of the characteristic cubic)."""
    q = trace3(s) / 3.0
    b00 = s[0, 0] - q
    b11 = s[1, 1] - q
    b22 = s[2, 2] - q
    b01 = s[0, 1]
    b02 = s[0, 2]
    b12 = s[1, 2]
    p2 = (b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * (b01 * b01 + b02 * b02 + b12 * b12)) / 6.0
    if p2 <= 0.0:
        return q, q
    p = wp.sqrt(p2)
    det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
    r = wp.clamp(0.5 * det / (p2 * p), -1.0, 1.0)
    phi = wp.acos(r) / 3.0
    s1 = q + 2.0 * p * wp.cos(phi)
    s3 = q + 2.0 * p * wp.cos(phi + 2.0943951023931953)
    return s1, s3


@wp.func
def clearly_elastic(sig: wp.mat33, prm: MohrCoulombParams):
    s1, s3 = principal_extremes(sig)
    two_c_cos = 2.0 * prm.cohesion * prm.cos_phi
    f = (s1 - s3) + (s1 + s3) * prm.sin_phi - two_c_cos
    scale = wp.abs(s1) + wp.abs(s3) + two_c_cos
    return f <= -ELASTIC_MARGIN * scale


@wp.func
def g2p_stress_particle(
    xp: wp.vec3,
    sig_in: wp.mat33,
    vol_in: float,
    m: float,
    mid: int,
    grid4: wp.array3d(dtype=wp.vec4),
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
    elastic_skip: int,
):
    """g2p + stress_update of one particle (see :func:`kernels.g2p_stress_kernel`).

    Returns ``(x_new, v, L, sigma, volume, d_eps_p, q_visc)``."""
    base, fx, W = stencil(xp, origin, inv_h, dims)
    vp = wp.vec3(0.0)
    sx = wp.vec3(0.0)
    sy = wp.vec3(0.0)
    sz = wp.vec3(0.0)
    for i in range(3):
        for j in range(3):
            for k in range(3):
                w = W[0, i] * W[1, j] * W[2, k]
                g4 = grid4[base[0] + i, base[1] + j, base[2] + k]
                wv = w * wp.vec3(g4[0], g4[1], g4[2])
                vp = vp + wv
                sx = sx + float(i) * wv
                sy = sy + float(j) * wv
                sz = sz + float(k) * wv
    # B = sum w v (x) (x_i - x_p) = h (sum w v (x) (i, j, k) - v_p (x) fx)
    B = wp.matrix_from_cols(sx, sy, sz) - wp.outer(vp, fx)
    L = (4.0 * inv_h) * B
    sp = wp.length(vp)
    if sp > max_speed:
        vp = vp * (max_speed / sp)
    xn = xp + dt * vp
    xn = wp.vec3(wp.clamp(xn[0], lo[0], hi[0]), wp.clamp(xn[1], lo[1], hi[1]), wp.clamp(xn[2], lo[2], hi[2]))

    prm = mat_params[mid]
    K = prm.bulk_modulus
    G = prm.shear_modulus
    I = identity3()
    J = wp.determinant(I + dt * L)
    vol = vol_in * J
    Q = cayley_rotation(L, dt)
    D = 0.5 * (L + wp.transpose(L))
    trD = trace3(D)
    sig = Q * sig_in * wp.transpose(Q) + dt * ((K * trD) * I + (2.0 * G) * (D - (trD / 3.0) * I))
    deps = float(0.0)
    if mat_model[mid] == 1:
        skip = False
        if elastic_skip != 0:
            skip = clearly_elastic(sig, prm)
        if not skip:
            res = mohr_coulomb_viscoplastic_return(sig, prm, dt)
            sig = res[0]
            deps = res[1]
    rho = m / vol
    cd = wp.sqrt((K + 4.0 / 3.0 * G) / rho)
    qv = bulk_viscosity_stress(trD, rho, cd, h, b1, b2, linear_in_tension)
    return xn, vp, L, sig, vol, deps, qv


@wp.func
def flush_tile(acc: wp.tile(dtype=wp.vec4, shape=(TILE_NODES,)), to: wp.vec3i, lane: int, bd: int, dims: wp.vec3i,
               mode: int, grid4: wp.array3d(dtype=wp.vec4)):
    """Add the non-empty nodes of the shared tile to the grid (threads stride the tile)."""
    n_flush = (TNODES + bd - 1) // bd
    for s in range(n_flush):
        t = s * bd + lane
        val = acc[wp.min(t, TNODES - 1)]
        gi = to[0] + t // (TN * TN)
        gj = to[1] + (t // TN) % TN
        gk = to[2] + t % TN
        ok = t < TNODES and gi >= 0 and gj >= 0 and gk >= 0 and gi < dims[0] and gj < dims[1] and gk < dims[2]
        if ok and (val[3] != 0.0 or val[0] != 0.0 or val[1] != 0.0 or val[2] != 0.0):
            add4(grid4, gi, gj, gk, val, mode)


# --------------------------------------------------------------------------- kernel factories
def _make_p2g_global(rotate: bool):
    @wp.kernel
    def p2g_global_kernel(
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
        mode: int,
        grid4: wp.array3d(dtype=wp.vec4),
    ):
        """Phase ``p2g`` (fast path, global atomics): mass and APIC momentum with the
        stress impulse into ``grid4`` = (momentum, mass) per node."""
        p = wp.tid()
        m = mass[p]
        base, W, a0, ah = p2g_prepare(x[p], v[p], C[p], stress[p], visc_stress[p], volume[p], m, origin, h, inv_h,
                                      dims, dt)
        if wp.static(rotate):
            scatter_global_rot(grid4, base, W, a0, ah, m, mode, p % 27)
        else:
            scatter_global(grid4, base, W, a0, ah, m, mode)

    return p2g_global_kernel


def _make_p2g_tile(rotate: bool):
    @wp.kernel
    def p2g_tile_kernel(
        x: wp.array(dtype=wp.vec3),
        v: wp.array(dtype=wp.vec3),
        C: wp.array(dtype=wp.mat33),
        stress: wp.array(dtype=wp.mat33),
        visc_stress: wp.array(dtype=float),
        volume: wp.array(dtype=float),
        mass: wp.array(dtype=float),
        starts: wp.array(dtype=wp.int32),
        block_origin: int,
        origin: wp.vec3,
        h: float,
        inv_h: float,
        dims: wp.vec3i,
        dt: float,
        mode: int,
        grid4: wp.array3d(dtype=wp.vec4),
        outside_count: wp.array(dtype=wp.int32),
    ):
        """Phase ``p2g`` (fast path, shared-memory tile per particle range
        ``starts[r] .. starts[r + 1]``; launch with ``wp.launch_tiled``, one block per
        range). Particles whose stencil leaves the tile are scattered with global
        atomics and counted in ``outside_count[0]``."""
        blk, lane = wp.tid()
        start = starts[blk]
        stop = starts[blk + 1]
        if stop <= start:
            return
        bd = wp.block_dim()
        to = tile_origin(blk, base_node(x[start], origin, inv_h, dims), block_origin, dims)
        acc = wp.tile_zeros(shape=TNODES, dtype=wp.vec4, storage="shared")
        n_iter = (stop - start + bd - 1) // bd
        for s in range(n_iter):
            p = start + s * bd + lane
            valid = p < stop
            pp = wp.min(p, stop - 1)
            m = mass[pp]
            base, W, a0, ah = p2g_prepare(x[pp], v[pp], C[pp], stress[pp], visc_stress[pp], volume[pp], m, origin,
                                          h, inv_h, dims, dt)
            inside = valid and in_tile(base, to)
            lb = base - to
            li = wp.where(inside, (lb[0] * TN + lb[1]) * TN + lb[2], 0)
            outside = valid and not inside
            if outside:
                wp.atomic_add(outside_count, 0, 1)
            if wp.static(rotate):
                r = p % 27
                for it in range(27):
                    q = (it + r) % 27
                    i = q // 9
                    j = (q // 3) % 3
                    k = q % 3
                    val = node_value_dyn(W, i, j, k, a0, ah, m)
                    wp.tile_scatter_add(acc, li + (i * TN + j) * TN + k, val, inside)
                    if outside:
                        add4(grid4, base[0] + i, base[1] + j, base[2] + k, val, mode)
            else:
                for i in range(3):
                    for j in range(3):
                        for k in range(3):
                            val = node_value(W, i, j, k, a0, ah, m)
                            wp.tile_scatter_add(acc, li + (i * TN + j) * TN + k, val, inside)
                            if outside:
                                add4(grid4, base[0] + i, base[1] + j, base[2] + k, val, mode)
        flush_tile(acc, to, lane, bd, dims, mode, grid4)

    return p2g_tile_kernel


p2g_global_kernel = _make_p2g_global(False)
p2g_global_rot_kernel = _make_p2g_global(True)
p2g_tile_kernel = _make_p2g_tile(False)
p2g_tile_rot_kernel = _make_p2g_tile(True)


def _make_g2p(fused: bool, rotate: bool):
    @wp.kernel
    def g2p_fast_kernel(
        x_in: wp.array(dtype=wp.vec3),
        stress_in: wp.array(dtype=wp.mat33),
        volume_in: wp.array(dtype=float),
        eps_in: wp.array(dtype=float),
        mass: wp.array(dtype=float),
        mat_id: wp.array(dtype=wp.int32),
        grid4: wp.array3d(dtype=wp.vec4),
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
        elastic_skip: int,
        dt_next: float,
        mode: int,
        grid_next: wp.array3d(dtype=wp.vec4),
        x_out: wp.array(dtype=wp.vec3),
        v_out: wp.array(dtype=wp.vec3),
        C_out: wp.array(dtype=wp.mat33),
        stress_out: wp.array(dtype=wp.mat33),
        volume_out: wp.array(dtype=float),
        eps_out: wp.array(dtype=float),
        visc_out: wp.array(dtype=float),
    ):
        """Phases ``g2p`` + ``stress_update`` (fast path; in-place safe). The fused
        variant continues with phase ``p2g`` of the next step (time step ``dt_next``)
        into ``grid_next`` (global atomics)."""
        p = wp.tid()
        m = mass[p]
        xn, vp, L, sig, vol, deps, qv = g2p_stress_particle(
            x_in[p], stress_in[p], volume_in[p], m, mat_id[p], grid4, origin, h, inv_h, dims, dt, lo, hi,
            max_speed, mat_params, mat_model, b1, b2, linear_in_tension, elastic_skip)
        x_out[p] = xn
        v_out[p] = vp
        C_out[p] = L
        stress_out[p] = sig
        volume_out[p] = vol
        eps_out[p] = eps_in[p] + deps
        visc_out[p] = qv
        if wp.static(fused):
            base, W, a0, ah = p2g_prepare(xn, vp, L, sig, qv, vol, m, origin, h, inv_h, dims, dt_next)
            if wp.static(rotate):
                scatter_global_rot(grid_next, base, W, a0, ah, m, mode, p % 27)
            else:
                scatter_global(grid_next, base, W, a0, ah, m, mode)

    return g2p_fast_kernel


def _make_g2p_fused_tile(rotate: bool):
    @wp.kernel
    def g2p_fused_tile_kernel(
        x_in: wp.array(dtype=wp.vec3),
        stress_in: wp.array(dtype=wp.mat33),
        volume_in: wp.array(dtype=float),
        eps_in: wp.array(dtype=float),
        mass: wp.array(dtype=float),
        mat_id: wp.array(dtype=wp.int32),
        grid4: wp.array3d(dtype=wp.vec4),
        starts: wp.array(dtype=wp.int32),
        block_origin: int,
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
        elastic_skip: int,
        dt_next: float,
        mode: int,
        grid_next: wp.array3d(dtype=wp.vec4),
        outside_count: wp.array(dtype=wp.int32),
        x_out: wp.array(dtype=wp.vec3),
        v_out: wp.array(dtype=wp.vec3),
        C_out: wp.array(dtype=wp.mat33),
        stress_out: wp.array(dtype=wp.mat33),
        volume_out: wp.array(dtype=float),
        eps_out: wp.array(dtype=float),
        visc_out: wp.array(dtype=float),
    ):
        """Fused g2p + stress_update + next-step p2g with the shared-memory tile scatter
        (launch with ``wp.launch_tiled``, one block per particle range)."""
        blk, lane = wp.tid()
        start = starts[blk]
        stop = starts[blk + 1]
        if stop <= start:
            return
        bd = wp.block_dim()
        # the range's first particle before anyone writes it (in place): broadcast
        ot = wp.tile_from_thread(shape=1, value=base_node(x_in[start], origin, inv_h, dims), thread_idx=0)
        to = tile_origin(blk, ot[0], block_origin, dims)
        acc = wp.tile_zeros(shape=TNODES, dtype=wp.vec4, storage="shared")
        n_iter = (stop - start + bd - 1) // bd
        for s in range(n_iter):
            p = start + s * bd + lane
            valid = p < stop
            pp = wp.min(p, stop - 1)
            m = mass[pp]
            xn, vp, L, sig, vol, deps, qv = g2p_stress_particle(
                x_in[pp], stress_in[pp], volume_in[pp], m, mat_id[pp], grid4, origin, h, inv_h, dims, dt, lo, hi,
                max_speed, mat_params, mat_model, b1, b2, linear_in_tension, elastic_skip)
            if valid:
                x_out[p] = xn
                v_out[p] = vp
                C_out[p] = L
                stress_out[p] = sig
                volume_out[p] = vol
                eps_out[p] = eps_in[p] + deps
                visc_out[p] = qv
            base, W, a0, ah = p2g_prepare(xn, vp, L, sig, qv, vol, m, origin, h, inv_h, dims, dt_next)
            inside = valid and in_tile(base, to)
            lb = base - to
            li = wp.where(inside, (lb[0] * TN + lb[1]) * TN + lb[2], 0)
            outside = valid and not inside
            if outside:
                wp.atomic_add(outside_count, 0, 1)
            if wp.static(rotate):
                r = p % 27
                for it in range(27):
                    q = (it + r) % 27
                    i = q // 9
                    j = (q // 3) % 3
                    k = q % 3
                    val = node_value_dyn(W, i, j, k, a0, ah, m)
                    wp.tile_scatter_add(acc, li + (i * TN + j) * TN + k, val, inside)
                    if outside:
                        add4(grid_next, base[0] + i, base[1] + j, base[2] + k, val, mode)
            else:
                for i in range(3):
                    for j in range(3):
                        for k in range(3):
                            val = node_value(W, i, j, k, a0, ah, m)
                            wp.tile_scatter_add(acc, li + (i * TN + j) * TN + k, val, inside)
                            if outside:
                                add4(grid_next, base[0] + i, base[1] + j, base[2] + k, val, mode)
        flush_tile(acc, to, lane, bd, dims, mode, grid_next)

    return g2p_fused_tile_kernel


g2p_fast_kernel = _make_g2p(False, False)
g2p_fused_kernel = _make_g2p(True, False)
g2p_fused_rot_kernel = _make_g2p(True, True)
g2p_fused_tile_kernel = _make_g2p_fused_tile(False)
g2p_fused_tile_rot_kernel = _make_g2p_fused_tile(True)


# --------------------------------------------------------------------------- sorting
@wp.kernel
def block_count_kernel(keys: wp.array(dtype=wp.int32), counts: wp.array(dtype=wp.int32)):
    """Particles per sort block (key // block volume) of the sorted keys."""
    p = wp.tid()
    wp.atomic_add(counts, keys[p] // (SBX * SBY * SBZ), 1)


@wp.kernel
def block_key_kernel(
    x: wp.array(dtype=wp.vec3),
    origin: wp.vec3,
    inv_h: float,
    dims: wp.vec3i,
    keys: wp.array(dtype=wp.int32),
    values: wp.array(dtype=wp.int32),
):
    """Block-major sort key (:func:`sort_key`) of each particle's base node."""
    p = wp.tid()
    keys[p] = sort_key(base_node(x[p], origin, inv_h, dims), dims)
    values[p] = p
