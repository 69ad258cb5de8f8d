"""The Duvaut–Lions option of the Mohr–Coulomb material in the MPM stress update (CPU, float32).

A uniform, spin-free velocity gradient on the grid (the quadratic B-spline transfer
reproduces a linear field exactly) drives particles on the yield surface; the stress
after ``g2p`` + ``stress_update`` must be the viscoplastic update of the hypoelastic trial
on both the reference and the fast kernels, and a material with τ = 0 the
rate-independent return.
"""

from __future__ import annotations

import numpy as np
import pytest

from regolith_sim.materials.mohr_coulomb import (
    REGION_ELASTIC,
    mohr_coulomb_constants,
    mohr_coulomb_return_np,
    mohr_coulomb_viscoplastic_return_np,
)
from regolith_sim.mpm import Material, MPMModel, MPMSolver, MPMState, SolverConfig

DEVICE = "cpu"
E, NU, RHO, PHI, C = 1.8e5, 0.25, 1500.0, 42.0, 500.0  # soil 1


def _update(tau: float, g2p: str, dt: float, L: np.ndarray, sigma0: np.ndarray):
    mat = Material.mohr_coulomb(E, NU, RHO, PHI, cohesion_pa=C, relaxation_time_s=tau)
    model = MPMModel.for_box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), 0.125, gravity=(0.0, 0.0, 0.0), materials=[mat],
                             device=DEVICE)
    paths = dict(g2p="reference", p2g="reference") if g2p == "reference" else dict(g2p="fast", p2g="atomic")
    solver = MPMSolver(model, SolverConfig(bulk_viscosity_linear=0.0, bulk_viscosity_quadratic=0.0, **paths))
    n = len(sigma0)
    rng = np.random.default_rng(3)
    x = rng.uniform(0.35, 0.65, (n, 3))
    state = MPMState.from_numpy(model, x, 0.0625**3, None, stress=sigma0)
    out = solver.new_state(like=state)
    node = model.origin_np + model.h * np.stack(np.meshgrid(*[np.arange(d) for d in model.dims], indexing="ij"), -1)
    vel = (node @ L.T).astype(np.float32)
    g = solver.grid
    if g.node is not None:
        g.node.assign(np.concatenate([vel, np.ones(vel.shape[:-1] + (1,), np.float32)], axis=-1))
    else:
        g.vel.assign(vel)
        g.mass.fill_(1.0)
    solver.g2p(state, out, dt)
    return out.stress.numpy().astype(np.float64), out.eps_p.numpy().astype(np.float64), out.C.numpy()


def _yield_states(n: int, L: np.ndarray) -> np.ndarray:
    """Stresses on the soil-1 yield surface (main plane, s2 halfway), their major and
    minor principal axes rotated by up to 0.3 rad from those of the rate of deformation
    of ``L``, so that the trial stress of the step lies outside the surface."""
    c = mohr_coulomb_constants(E, NU, PHI, C)
    rng = np.random.default_rng(8)
    w, v = np.linalg.eigh(0.5 * (L + L.T))
    v = v[:, ::-1]  # most extending first
    out = np.empty((n, 3, 3))
    for i in range(n):
        s3 = -rng.uniform(2e3, 2e4)
        s1 = (2.0 * C * c.cos_phi + s3 * (1.0 - c.sin_phi)) / (1.0 + c.sin_phi)
        a = rng.normal(size=3)
        a *= rng.uniform(0.0, 0.3) / np.linalg.norm(a)
        k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        q = v @ _expm(k)
        out[i] = q @ np.diag([s1, 0.5 * (s1 + s3), s3]) @ q.T
    return out


def _expm(k: np.ndarray) -> np.ndarray:
    """Rotation matrix of the skew matrix k (Rodrigues)."""
    th = np.sqrt(0.5 * np.sum(k * k))
    if th == 0.0:
        return np.eye(3)
    return np.eye(3) + np.sin(th) / th * k + (1.0 - np.cos(th)) / th**2 * (k @ k)


@pytest.mark.parametrize("g2p", ["reference", "fast"])
def test_g2p_applies_the_duvaut_lions_update(g2p):
    tau, dt = 2.0e-3, 1.0e-3
    L = np.array([[4.0, 1.0, 0.0], [1.0, -1.0, 0.5], [0.0, 0.5, -6.0]])  # 1/s, symmetric: no spin
    sigma0 = _yield_states(16, L)
    stress, eps, Cp = _update(tau, g2p, dt, L, sigma0)
    np.testing.assert_allclose(Cp, np.broadcast_to(L, Cp.shape), atol=1e-4)  # linear field (measured 2e-5)
    mat = Material.mohr_coulomb(E, NU, RHO, PHI, C)
    K, G = mat.bulk_modulus, mat.shear_modulus
    Lf = Cp.astype(np.float64)
    c = mohr_coulomb_constants(E, NU, PHI, C, relaxation_time=tau)
    for i in range(len(sigma0)):
        D = 0.5 * (Lf[i] + Lf[i].T)
        tr = sigma0[i] + dt * (K * np.trace(D) * np.eye(3) + 2 * G * (D - np.trace(D) / 3 * np.eye(3)))
        s_ref, dg_ref, reg = mohr_coulomb_viscoplastic_return_np(tr, c, dt)
        s_ri, dg_ri, _ = mohr_coulomb_return_np(tr, c)
        assert reg != REGION_ELASTIC
        scale = np.abs(tr).max()
        np.testing.assert_allclose(stress[i], s_ref, atol=2e-6 * scale)  # float32 (measured 1.2e-7)
        # the overstress is eta = tau/(tau + dt) = 2/3 of the trial's distance to the surface
        np.testing.assert_allclose(stress[i] - s_ri, (2.0 / 3.0) * (tr - s_ri), atol=2e-5 * scale)
        assert eps[i] == pytest.approx(dg_ref, rel=1e-5)  # measured 1.1e-6
        assert eps[i] == pytest.approx(dg_ri / 3.0, rel=1e-5)


def test_zero_relaxation_time_is_rate_independent_on_both_paths():
    dt = 1.0e-3
    L = np.array([[4.0, 1.0, 0.0], [1.0, -1.0, 0.5], [0.0, 0.5, -6.0]])
    sigma0 = _yield_states(16, L)
    s_ref, e_ref, _ = _update(0.0, "reference", dt, L, sigma0)
    s_fast, e_fast, _ = _update(0.0, "fast", dt, L, sigma0)
    c = mohr_coulomb_constants(E, NU, PHI, C)
    K, G = c.bulk_modulus, c.shear_modulus
    D = 0.5 * (L + L.T)
    for i in range(len(sigma0)):
        tr = sigma0[i] + dt * (K * np.trace(D) * np.eye(3) + 2 * G * (D - np.trace(D) / 3 * np.eye(3)))
        s_ri, dg_ri, _ = mohr_coulomb_return_np(tr, c)
        scale = np.abs(tr).max()
        np.testing.assert_allclose(s_ref[i], s_ri, atol=2e-5 * scale)
        np.testing.assert_allclose(s_fast[i], s_ri, atol=2e-5 * scale)
        assert e_ref[i] == pytest.approx(dg_ri, rel=1e-3)
