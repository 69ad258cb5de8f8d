"""Single-point tests of the Duvaut–Lions viscoplastic Mohr–Coulomb update (float32 wp.func on the CPU).

sigma = sigma_ret + eta (sigma_trial - sigma_ret), eta = tau / (tau + dt), on the faces and
edges of the Mohr–Coulomb pyramid; sigma_ret the rate-independent return of the trial.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

from regolith_sim.materials.elastic import elastic_strain_from_stress
from regolith_sim.materials.mohr_coulomb import (
    REGION_APEX,
    REGION_ELASTIC,
    MohrCoulombParams,
    mohr_coulomb_constants,
    mohr_coulomb_return,
    mohr_coulomb_return_np,
    mohr_coulomb_viscoplastic_return,
    mohr_coulomb_viscoplastic_return_np,
)

wp.config.quiet = True
DEV = "cpu"

SOIL1 = dict(youngs_modulus=180.0e3, poisson_ratio=0.25, friction_angle_deg=42.0, cohesion=500.0)


@wp.kernel
def _vp_kernel(trial: wp.array(dtype=wp.mat33), p: MohrCoulombParams, dt: wp.array(dtype=float),
               sigma: wp.array(dtype=wp.mat33), dgamma: wp.array(dtype=float), region: wp.array(dtype=int),
               sigma_ri: wp.array(dtype=wp.mat33), dgamma_ri: wp.array(dtype=float),
               dissipation: wp.array(dtype=float)):
    i = wp.tid()
    s, dg, reg = mohr_coulomb_viscoplastic_return(trial[i], p, dt[i])
    sigma[i] = s
    dgamma[i] = dg
    region[i] = reg
    r, dgr, regr = mohr_coulomb_return(trial[i], p)
    sigma_ri[i] = r
    dgamma_ri[i] = dgr
    # sigma : d_eps_vp with d_eps_vp = C : (sigma_trial - sigma)
    de = elastic_strain_from_stress(trial[i] - s, p.bulk_modulus, p.shear_modulus)
    dissipation[i] = wp.ddot(s, de)


@wp.kernel
def _shear_path_kernel(p: MohrCoulombParams, p0: float, d_eps: float, dt: float, n_load: int, n_hold: int,
                       q13: wp.array(dtype=float), eps_p: wp.array(dtype=float)):
    """Deviatoric strain path d_eps diag(1, 0, -1) per step for n_load steps, then held
    for n_hold steps, from -p0 I; records s1 - s3 and the accumulated eps_p."""
    sig = -p0 * wp.identity(n=3, dtype=float)
    e = float(0.0)
    G = p.shear_modulus
    for n in range(n_load + n_hold):
        de = float(0.0)
        if n < n_load:
            de = d_eps
        trial = sig + wp.mat33(2.0 * G * de, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -2.0 * G * de)
        s, dg, reg = mohr_coulomb_viscoplastic_return(trial, p, dt)
        sig = s
        e = e + dg
        q13[n] = sig[0, 0] - sig[2, 2]
        eps_p[n] = e


def _run(trials, p, dt):
    n = len(trials)
    arr = lambda dtype: wp.zeros(n, dtype=dtype, device=DEV)  # noqa: E731
    out = [arr(wp.mat33), arr(float), arr(int), arr(wp.mat33), arr(float), arr(float)]
    wp.launch(_vp_kernel, dim=n, device=DEV,
              inputs=[wp.array(np.asarray(trials, np.float32), dtype=wp.mat33, device=DEV), p,
                      wp.array(np.broadcast_to(np.asarray(dt, np.float32), (n,)).copy(), dtype=float, device=DEV)],
              outputs=out)
    return [a.numpy() for a in out]


def _rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


def _random_trials(c, n: int, seed: int) -> np.ndarray:
    """Trials from deep compression to beyond the apex, deviators up to 1.5 times the
    local strength, random Lode angle and orientation."""
    rng = np.random.default_rng(seed)
    apex, scale = c.apex, 3.0 * c.apex + 5.0e3
    out = np.empty((n, 3, 3))
    for i in range(n):
        pm = apex - rng.uniform(-0.3, 3.0) * scale
        r = rng.uniform(0.0, 1.5) * (apex - pm + 0.3 * scale)
        th = rng.uniform(0.0, 2.0 * math.pi)
        s = pm + r * np.array([math.cos(th), math.cos(th - 2 * math.pi / 3), math.cos(th + 2 * math.pi / 3)])
        q = _rotation(rng)
        out[i] = q @ np.diag(s) @ q.T
    return out


def _shear_path(c, p0, rate, dt, n_load, n_hold):
    q13 = wp.zeros(n_load + n_hold, dtype=float, device=DEV)
    ep = wp.zeros(n_load + n_hold, dtype=float, device=DEV)
    wp.launch(_shear_path_kernel, dim=1, device=DEV, inputs=[c.to_params(), p0, rate * dt, dt, n_load, n_hold],
              outputs=[q13, ep])
    return q13.numpy().astype(np.float64), ep.numpy().astype(np.float64)


def test_shear_path_follows_the_analytic_duvaut_lions_response():
    """Constant mean stress, principal strain rate (r, 0, -r), psi = 0: a one-dimensional
    overstress problem, dq/dt = 4 G r - (q - q_y)/tau above q_y = 2 p0 sin(phi) + 2 c cos(phi),
    so q(t) = q_y + 4 G r tau (1 - exp(-(t - t_y)/tau)); held after t1, q - q_y decays as
    exp(-(t - t1)/tau)."""
    tau, rate, p0 = 5.0e-3, 2.0, 5.0e3
    c = mohr_coulomb_constants(**SOIL1, relaxation_time=tau)
    G = c.shear_modulus
    q_y = 2.0 * p0 * c.sin_phi + 2.0 * c.cohesion * c.cos_phi
    t_y = q_y / (4.0 * G * rate)
    for dt, tol in ((tau / 100.0, 4e-3), (tau / 400.0, 1e-3)):
        n_load = int(round(6.0 * t_y / dt))
        n_hold = int(round(5.0 * tau / dt))
        q13, ep = _shear_path(c, p0, rate, dt, n_load, n_hold)
        t = dt * np.arange(1, n_load + n_hold + 1)
        t1 = n_load * dt
        over = np.where(t <= t1, 4.0 * G * rate * tau * (1.0 - np.exp(-np.clip(t - t_y, 0.0, None) / tau)), 0.0)
        q_load_end = q_y + over[n_load - 1]
        over = np.where(t <= t1, over, (q_load_end - q_y) * np.exp(-(t - t1) / tau))
        q_exact = np.where(t < t_y, 4.0 * G * rate * t, q_y + over)
        # backward Euler error: first order in dt/tau (measured 1.9e-3 of the steady
        # overstress 4 G r tau at dt = tau/100, 5.1e-4 at tau/400)
        err = np.max(np.abs(q13 - q_exact)) / (4.0 * G * rate * tau)
        assert err < tol, (dt, err)
        # the overstress approaches 4 G r tau, held it decays to q_y
        assert q13[n_load - 1] - q_y == pytest.approx(4.0 * G * rate * tau * (1 - math.exp(-(t1 - t_y) / tau)),
                                                      rel=tol)
        assert abs(q13[-1] - q_y) < 1e-2 * 4.0 * G * rate * tau  # exp(-5) = 6.7e-3 (measured 7.0e-3)
        # equivalent plastic strain = the viscoplastic part of the imposed shear:
        # d(eps_p) = (2/sqrt(3)) (r dt - dq/(4G)) while loading
        ep_exact = (2.0 / math.sqrt(3.0)) * (rate * t1 - q13[-1] / (4.0 * G))
        assert ep[-1] == pytest.approx(ep_exact, rel=2e-4)  # measured 1e-5, 8e-5
    # the discrete recursion exactly: s_{n+1} = eta (s_n + 4 G r dt) above yield
    dt = tau / 20.0
    q13, _ = _shear_path(c, p0, rate, dt, 200, 0)
    eta = tau / (tau + dt)
    q = 0.0
    ref = []
    for _ in range(200):
        trial = q + 4.0 * G * rate * dt
        q = trial if trial <= q_y else q_y + eta * (trial - q_y)
        ref.append(q)
    np.testing.assert_allclose(q13, ref, rtol=0, atol=5e-6 * q_y)  # measured 7e-7 q_y


@pytest.mark.parametrize("psi", [0.0, 20.0, 42.0])
def test_zero_relaxation_time_is_the_rate_independent_return(psi):
    c0 = mohr_coulomb_constants(**SOIL1, dilatancy_angle_deg=psi)
    trials = _random_trials(c0, 400, seed=int(psi) + 3)
    sig, dg, reg, sig_ri, dg_ri, _ = _run(trials, c0.to_params(), 1.0e-3)
    assert np.all(np.bincount(reg, minlength=5) > 0)
    assert np.array_equal(sig, sig_ri) and np.array_equal(dg, dg_ri)  # tau = 0: bit for bit
    # tau -> 0: tau = 1e-9 dt differs by eta = 1e-9 of the trial-to-return distance
    c1 = mohr_coulomb_constants(**SOIL1, dilatancy_angle_deg=psi, relaxation_time=1.0e-12)
    sig1, dg1, reg1, *_ = _run(trials, c1.to_params(), 1.0e-3)
    scale = np.abs(trials).max(axis=(1, 2)) + c0.cohesion
    assert np.all(reg1 == reg)
    assert np.max(np.abs(sig1 - sig_ri).max(axis=(1, 2)) / scale) < 1e-6  # measured 0 to float32
    assert np.max(np.abs(dg1 - dg_ri)) < 1e-6 * max(dg_ri.max(), 1e-30)


@pytest.mark.parametrize("psi", [0.0, 42.0])
def test_viscoplastic_update_against_the_float64_reference(psi):
    c = mohr_coulomb_constants(**SOIL1, dilatancy_angle_deg=psi, relaxation_time=2.0e-3)
    c32 = type(c)(**{k: float(np.float32(v)) for k, v in c.__dict__.items()})
    trials = _random_trials(c, 400, seed=11 + int(psi))
    rng = np.random.default_rng(5)
    dts = 10.0 ** rng.uniform(-5.0, -1.0, len(trials))  # dt / tau from 5e-3 to 50
    sig, dg, reg, sig_ri, dg_ri, _ = _run(trials, c.to_params(), dts)
    for i, tr in enumerate(trials):
        s64, dg64, reg64 = mohr_coulomb_viscoplastic_return_np(tr, c32, dts[i])
        scale = np.abs(np.linalg.eigvalsh(tr)).max() + c.cohesion
        assert reg[i] == reg64
        assert np.max(np.abs(sig[i] - s64)) < 1e-5 * scale  # measured <= 1.7e-6
        eta = 2.0e-3 / (2.0e-3 + dts[i]) if reg[i] not in (REGION_ELASTIC, REGION_APEX) else 0.0
        # the viscoplastic strain is (1 - eta) of the rate-independent one
        assert dg[i] == pytest.approx((1.0 - eta) * dg_ri[i], rel=1e-5, abs=1e-12)
        if reg[i] not in (REGION_ELASTIC, REGION_APEX):
            np.testing.assert_allclose(sig[i], sig_ri[i] + eta * (0.5 * (tr + tr.T) - sig_ri[i]), atol=2e-6 * scale)
        else:
            np.testing.assert_array_equal(sig[i], sig_ri[i])


@pytest.mark.parametrize("psi", [0.0, 10.0, 42.0])
def test_viscoplastic_dissipation_is_non_negative(psi):
    """sigma : C : (sigma_trial - sigma) >= 0 for every trial, every dt / tau."""
    c = mohr_coulomb_constants(**SOIL1, dilatancy_angle_deg=psi, relaxation_time=1.0e-3)
    trials = _random_trials(c, 600, seed=21 + int(psi))
    rng = np.random.default_rng(9)
    dts = 10.0 ** rng.uniform(-6.0, 0.0, len(trials))
    sig, dg, reg, _, _, diss = _run(trials, c.to_params(), dts)
    scale = (np.abs(trials).max(axis=(1, 2)) + c.cohesion) ** 2 / c.shear_modulus
    plastic = reg != REGION_ELASTIC
    assert plastic.sum() > 300
    assert np.min(diss / scale) > -1e-6, np.min(diss / scale)  # measured >= 0 (elastic: exactly 0)
    # and a strictly positive dissipation where the trial is well outside (faces and edges)
    far = plastic & (reg != REGION_APEX) & (dg > 1e-5)
    assert far.sum() > 100 and np.all(diss[far] > 0.0)
    # float64 check of the same inequality
    for i in np.flatnonzero(plastic)[:100]:
        s64, _, _ = mohr_coulomb_viscoplastic_return_np(trials[i], c, dts[i])
        de = trials[i] - s64
        K, G = c.bulk_modulus, c.shear_modulus
        m = np.trace(de) / 3.0
        eps = (de - m * np.eye(3)) / (2.0 * G) + m / (3.0 * K) * np.eye(3)
        assert np.sum(s64 * eps) >= -1e-12 * scale[i]


def test_relaxation_time_out_of_range_raises():
    for bad in (-1.0e-3, float("nan"), 2.0e3):
        with pytest.raises(ValueError, match="relaxation_time"):
            mohr_coulomb_constants(**SOIL1, relaxation_time=bad)


def test_float64_reference_overstress():
    c = mohr_coulomb_constants(**SOIL1)
    tr = np.diag([-1.0e3, -2.0e3, -3.0e4])
    s_vp, dg_vp, reg_vp = mohr_coulomb_viscoplastic_return_np(tr, c, 1e-3)
    s_ri, dg_ri, reg_ri = mohr_coulomb_return_np(tr, c)
    assert reg_ri != REGION_ELASTIC
    np.testing.assert_array_equal(s_vp, s_ri)
    # and with tau given explicitly: the overstress eta (trial - return)
    s_t, _, _ = mohr_coulomb_viscoplastic_return_np(tr, c, 1e-3, relaxation_time=1e-3)
    np.testing.assert_allclose(s_t, s_ri + 0.5 * (tr - s_ri), rtol=1e-12)
