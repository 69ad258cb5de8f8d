"""Linear-elastic, perfectly plastic Mohr-Coulomb soil with a closed-form return map.

Conventions
-----------
* Stress is **tension-positive** (continuum sign) in every interface of this module.
  Principal stresses are ordered ``s1 >= s2 >= s3``; ``s3`` is therefore the most
  compressive one. Pressure-like quantities named ``apex`` are tension-positive mean
  stresses.
* Yield function (true Mohr-Coulomb, the hexagonal pyramid in principal-stress space)::

      f(sigma) = (s1 - s3) + (s1 + s3) sin(phi) - 2 c cos(phi)      [Pa], f <= 0 admissible

  i.e. ``tau_max = c cos(phi) - sigma_mean13 sin(phi)`` with the Mohr circle of ``s1, s3``.
* Plastic potential (non-associated, dilatancy angle ``psi <= phi``)::

      g(sigma) = (s1 - s3) + (s1 + s3) sin(psi)

* Return map: elastic predictor, then the closed-form perfect-plasticity return of
  de Souza Neto, Peric & Owen (Computational Methods for Plasticity, 2008, ch. 8,
  boxes 8.4/8.5 with zero hardening), written in principal stresses:

  ``region 1`` main plane (one active face), ``region 2`` edge where ``s1 = s2``
  (triaxial compression meridian), ``region 3`` edge where ``s2 = s3`` (triaxial
  extension meridian), ``region 4`` apex ``sigma = apex I`` with
  ``apex = c cot(phi)`` (tension cut-off, purely volumetric plastic strain). See
  ``docs/mohr_coulomb.md`` for the formulas.
* Optional Duvaut–Lions viscoplastic regularisation (``relaxation_time`` τ > 0, s;
  :func:`mohr_coulomb_viscoplastic_return`): the stress relaxes towards the
  rate-independent return with the relaxation time τ, backward Euler over the step Δt,
  ``sigma = sigma_ret + tau/(tau + dt) (sigma_trial - sigma_ret)`` on the faces and edges
  (regions 1-3); the apex (tension cut-off) stays rate-independent. τ = 0 is the
  rate-independent law, bit for bit.
* ``dgamma`` returned by the return map is the **equivalent plastic strain increment**
  ``sqrt(2/3 d_eps_p : d_eps_p)`` of the full plastic strain increment
  ``d_eps_p = C : (sigma_trial - sigma)`` (C the elastic compliance). It is >= 0, zero
  for elastic steps, equal to ``2/sqrt(3) * multiplier`` on a face with ``psi = 0``, and
  it includes the volumetric plastic strain of apex returns.

The spectral decomposition uses ``wp.eig3`` (Jacobi with a fixed number of sweeps; no
ordering of the eigenvalues). One call leaves off-diagonal residuals of up to ~3e-3 of
the norm in float32, so the decomposition is refined by a second ``wp.eig3`` of the
nearly diagonal matrix ``Q1^T sigma Q1`` (residual ~1e-7). Eigenvalues are then sorted
together with their eigenvectors. The return is continuous across the edges (the
returned principal values on an edge are equal), so the arbitrary eigenvector basis of a
repeated eigenvalue does not matter for the reconstruction ``sigma = Q diag(s_i) Q^T``.

A float64 NumPy reference of the same algorithm (``mohr_coulomb_return_np``) is provided
for tests and analysis scripts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .elastic import bulk_shear_from_young, elastic_stress_increment, elastic_strain_from_stress

__all__ = [
    "REGION_ELASTIC",
    "REGION_PLANE",
    "REGION_EDGE_COMPRESSION",
    "REGION_EDGE_EXTENSION",
    "REGION_APEX",
    "REGION_NAMES",
    "YIELD_TOL",
    "APEX_INFINITE",
    "MohrCoulombParams",
    "MohrCoulombConstants",
    "mohr_coulomb_constants",
    "mohr_coulomb_params",
    "mohr_coulomb_return",
    "mohr_coulomb_viscoplastic_return",
    "mohr_coulomb_yield",
    "mohr_coulomb_update",
    "mohr_coulomb_plastic_strain",
    "principal_stresses_sorted",
    "mohr_coulomb_return_np",
    "mohr_coulomb_viscoplastic_return_np",
    "mohr_coulomb_yield_np",
    "mohr_coulomb_return_principal_np",
]

REGION_ELASTIC = 0
REGION_PLANE = 1
REGION_EDGE_COMPRESSION = 2
REGION_EDGE_EXTENSION = 3
REGION_APEX = 4
REGION_NAMES = {
    REGION_ELASTIC: "elastic",
    REGION_PLANE: "main plane",
    REGION_EDGE_COMPRESSION: "edge (triaxial compression, s1 = s2)",
    REGION_EDGE_EXTENSION: "edge (triaxial extension, s2 = s3)",
    REGION_APEX: "apex",
}

#: A trial stress is treated as elastic while f <= YIELD_TOL * (|s1| + |s3| + 2 c cos(phi)).
#: The value sits above float32 round-off of the refined eigen-decomposition (~1e-7).
YIELD_TOL = wp.constant(1.0e-6)

#: Apex of a Tresca material (phi = 0): "infinitely" far on the tension side (float32 safe).
APEX_INFINITE = 3.0e38


@wp.struct
class MohrCoulombParams:
    """Device parameters of the Mohr-Coulomb law (all SI).

    Build with :func:`mohr_coulomb_params`; do not fill by hand unless the fields are
    consistent (``cos_phi = sqrt(1 - sin_phi^2)``, ``apex = cohesion cos_phi / sin_phi``).
    """

    bulk_modulus: float  # K [Pa]
    shear_modulus: float  # G [Pa]
    sin_phi: float  # sin of the friction angle [-], 0 < sin_phi < 1
    cos_phi: float  # cos of the friction angle [-]
    sin_psi: float  # sin of the dilatancy angle [-], 0 <= sin_psi <= sin_phi
    cohesion: float  # c [Pa], >= 0
    apex: float  # tension cut-off mean stress c cot(phi) [Pa] (tension positive)
    relaxation_time: float  # Duvaut-Lions relaxation time tau [s], >= 0; 0: rate-independent


@dataclass(frozen=True)
class MohrCoulombConstants:
    """Float64 host copy of :class:`MohrCoulombParams` (same field names, SI)."""

    bulk_modulus: float
    shear_modulus: float
    sin_phi: float
    cos_phi: float
    sin_psi: float
    cohesion: float
    apex: float
    relaxation_time: float = 0.0

    def to_params(self) -> MohrCoulombParams:
        """The device struct (float32) with the same values."""
        p = MohrCoulombParams()
        p.bulk_modulus = self.bulk_modulus
        p.shear_modulus = self.shear_modulus
        p.sin_phi = self.sin_phi
        p.cos_phi = self.cos_phi
        p.sin_psi = self.sin_psi
        p.cohesion = self.cohesion
        p.apex = self.apex
        p.relaxation_time = self.relaxation_time
        return p


def mohr_coulomb_constants(
    youngs_modulus: float,
    poisson_ratio: float,
    friction_angle_deg: float,
    cohesion: float,
    dilatancy_angle_deg: float = 0.0,
    relaxation_time: float = 0.0,
) -> MohrCoulombConstants:
    """Float64 constants from E [Pa], nu [-], phi [deg], c [Pa], psi [deg], tau [s].

    ``phi = 0`` (Tresca, needs ``c > 0``) is accepted; its apex lies at infinity and is
    stored as ``APEX_INFINITE``. ``relaxation_time`` τ > 0 selects the Duvaut–Lions
    viscoplastic law (:func:`mohr_coulomb_viscoplastic_return`), 0 the rate-independent
    one. Raises ``ValueError`` (one line, naming the argument and the allowed range) for
    E <= 0, nu outside (0, 0.5), phi outside [0, 90) deg, c < 0, phi = c = 0, psi outside
    [0, phi], tau outside [0, 1e3] s.
    """
    k, g = bulk_shear_from_young(youngs_modulus, poisson_ratio)
    phi = float(friction_angle_deg)
    psi = float(dilatancy_angle_deg)
    c = float(cohesion)
    if not (math.isfinite(phi) and 0.0 <= phi < 90.0):
        raise ValueError(f"friction_angle_deg must lie in [0, 90) deg (got {friction_angle_deg!r})")
    if not (math.isfinite(psi) and 0.0 <= psi <= phi):
        raise ValueError(f"dilatancy_angle_deg must lie in [0, friction angle = {phi:g}] deg (got {dilatancy_angle_deg!r})")
    if not (math.isfinite(c) and c >= 0.0):
        raise ValueError(f"cohesion must be a finite number >= 0 Pa (got {cohesion!r})")
    if phi == 0.0 and c == 0.0:
        raise ValueError("cohesion must be > 0 Pa when friction_angle_deg = 0 (got 0)")
    tau = float(relaxation_time)
    if not (math.isfinite(tau) and 0.0 <= tau <= 1.0e3):
        raise ValueError(f"relaxation_time must lie in [0, 1e3] s (got {relaxation_time!r})")
    sp, cp = math.sin(math.radians(phi)), math.cos(math.radians(phi))
    return MohrCoulombConstants(
        bulk_modulus=k,
        shear_modulus=g,
        sin_phi=sp,
        cos_phi=cp,
        sin_psi=math.sin(math.radians(psi)),
        cohesion=c,
        apex=min(c * cp / sp, APEX_INFINITE) if sp > 0.0 else APEX_INFINITE,
        relaxation_time=tau,
    )


def mohr_coulomb_params(
    youngs_modulus: float,
    poisson_ratio: float,
    friction_angle_deg: float,
    cohesion: float,
    dilatancy_angle_deg: float = 0.0,
    relaxation_time: float = 0.0,
) -> MohrCoulombParams:
    """Device struct from E [Pa], nu [-], phi [deg], c [Pa], psi [deg], tau [s] (see :func:`mohr_coulomb_constants`)."""
    return mohr_coulomb_constants(
        youngs_modulus, poisson_ratio, friction_angle_deg, cohesion, dilatancy_angle_deg, relaxation_time
    ).to_params()


# ----------------------------------------------------------------------------------------
# device functions
# ----------------------------------------------------------------------------------------


@wp.func
def principal_stresses_sorted(sigma: wp.mat33):
    """Refined spectral decomposition of a symmetric matrix, sorted descending.

    Returns ``(s, n1, n2, n3)``: ``s = (s1, s2, s3)`` with ``s1 >= s2 >= s3`` and the
    unit eigenvectors ``n_i`` (right-handed basis not guaranteed after sorting).
    """
    q1, d1 = wp.eig3(sigma)
    b = wp.transpose(q1) * sigma * q1
    b = 0.5 * (b + wp.transpose(b))
    q2, d = wp.eig3(b)
    q = q1 * q2
    v0 = wp.vec3(q[0, 0], q[1, 0], q[2, 0])
    v1 = wp.vec3(q[0, 1], q[1, 1], q[2, 1])
    v2 = wp.vec3(q[0, 2], q[1, 2], q[2, 2])
    a0 = d[0]
    a1 = d[1]
    a2 = d[2]
    if a0 < a1:
        t = a0
        a0 = a1
        a1 = t
        tv = v0
        v0 = v1
        v1 = tv
    if a1 < a2:
        t = a1
        a1 = a2
        a2 = t
        tv = v1
        v1 = v2
        v2 = tv
    if a0 < a1:
        t = a0
        a0 = a1
        a1 = t
        tv = v0
        v0 = v1
        v1 = tv
    return wp.vec3(a0, a1, a2), v0, v1, v2


@wp.func
def mohr_coulomb_yield(sigma: wp.mat33, p: MohrCoulombParams) -> float:
    """Mohr-Coulomb yield function [Pa]: ``(s1 - s3) + (s1 + s3) sin(phi) - 2 c cos(phi)``.

    Tension-positive ``sigma``; ``f <= 0`` inside the elastic domain.
    """
    s, n1, n2, n3 = principal_stresses_sorted(0.5 * (sigma + wp.transpose(sigma)))
    return (s[0] - s[2]) + (s[0] + s[2]) * p.sin_phi - 2.0 * p.cohesion * p.cos_phi


@wp.func
def _return_principal(s1: float, s2: float, s3: float, p: MohrCoulombParams):
    """Closed-form perfect-plasticity return of sorted principal trial stresses.

    Returns ``(r, region)`` with ``r`` the returned principal stresses (same order).
    Assumes the trial is outside the yield surface.
    """
    sp = p.sin_phi
    sq = p.sin_psi
    kk = p.bulk_modulus
    gg = p.shear_modulus
    two_c_cos = 2.0 * p.cohesion * p.cos_phi
    fa = (s1 - s3) + (s1 + s3) * sp - two_c_cos
    # D : N for the main plane, N = (1 + sin psi, 0, -(1 - sin psi))
    A1 = 2.0 * gg * (1.0 + sq / 3.0) + 2.0 * kk * sq
    A2 = (2.0 * kk - 4.0 * gg / 3.0) * sq
    A3 = -2.0 * gg * (1.0 - sq / 3.0) + 2.0 * kk * sq
    a = 4.0 * gg * (1.0 + sp * sq / 3.0) + 4.0 * kk * sp * sq
    # main plane
    dg = fa / a
    r1 = s1 - dg * A1
    r2 = s2 - dg * A2
    r3 = s3 - dg * A3
    region = int(1)
    if r1 < r2 or r2 < r3:
        if (1.0 - sq) * s1 - 2.0 * s2 + (1.0 + sq) * s3 > 0.0:
            # edge s2 = s3 (triaxial extension): faces (s1, s3) and (s1, s2).
            # Sum of the two multipliers (f_a + f_b)/(a + b); their difference is
            # (s2 - s3) / (2 G (1 - sin psi)) (only needed for the cone check).
            fb = (s1 - s2) + (s1 + s2) * sp - two_c_cos
            b = 2.0 * gg * (1.0 + sp + sq - sp * sq / 3.0) + 4.0 * kk * sp * sq
            gsum = (fa + fb) / (a + b)
            r1 = s1 - gsum * A1
            r2 = 0.5 * (s2 + s3) - 0.5 * gsum * (A2 + A3)
            r3 = r2
            region = int(3)
        else:
            # edge s1 = s2 (triaxial compression): faces (s1, s3) and (s2, s3).
            # Multiplier sum (f_a + f_b)/(a + b), difference (s1 - s2) / (2 G (1 + sin psi)).
            fb = (s2 - s3) + (s2 + s3) * sp - two_c_cos
            b = 2.0 * gg * (1.0 - sp - sq - sp * sq / 3.0) + 4.0 * kk * sp * sq
            gsum = (fa + fb) / (a + b)
            r1 = 0.5 * (s1 + s2) - 0.5 * gsum * (A1 + A2)
            r2 = r1
            r3 = s3 - gsum * A3
            region = int(2)
        if r1 < r3:
            # the edge point lies beyond the apex: tension cut-off
            r1 = p.apex
            r2 = p.apex
            r3 = p.apex
            region = int(4)
    return wp.vec3(r1, r2, r3), region


@wp.func
def mohr_coulomb_return(sigma_trial: wp.mat33, p: MohrCoulombParams):
    """Return map of a trial stress onto the Mohr-Coulomb surface (perfect plasticity).

    Args:
        sigma_trial: elastic trial stress [Pa], tension positive (symmetrised here).
        p: material parameters.

    Returns:
        ``(sigma, dgamma, region)``: the admissible stress [Pa]; the equivalent plastic
        strain increment ``sqrt(2/3 d_eps_p : d_eps_p)`` [-] (>= 0); the region
        (0 elastic, 1 main plane, 2 edge triaxial compression, 3 edge triaxial
        extension, 4 apex). An elastic trial is returned unchanged.
    """
    st = 0.5 * (sigma_trial + wp.transpose(sigma_trial))
    s, n1, n2, n3 = principal_stresses_sorted(st)
    s1 = s[0]
    s2 = s[1]
    s3 = s[2]
    two_c_cos = 2.0 * p.cohesion * p.cos_phi
    f = (s1 - s3) + (s1 + s3) * p.sin_phi - two_c_cos
    scale = wp.abs(s1) + wp.abs(s3) + two_c_cos
    if f <= YIELD_TOL * scale:
        return sigma_trial, 0.0, int(0)
    r, region = _return_principal(s1, s2, s3, p)
    # plastic strain increment in the principal frame: C : (s - r)
    ds = s - r
    m = (ds[0] + ds[1] + ds[2]) / 3.0
    inv2g = 1.0 / (2.0 * p.shear_modulus)
    ev = m / (3.0 * p.bulk_modulus)
    e1 = (ds[0] - m) * inv2g + ev
    e2 = (ds[1] - m) * inv2g + ev
    e3 = (ds[2] - m) * inv2g + ev
    dgamma = wp.sqrt((2.0 / 3.0) * (e1 * e1 + e2 * e2 + e3 * e3))
    if region == 4:
        sig = p.apex * wp.identity(n=3, dtype=float)
    else:
        sig = r[0] * wp.outer(n1, n1) + r[1] * wp.outer(n2, n2) + r[2] * wp.outer(n3, n3)
    return sig, dgamma, region


@wp.func
def mohr_coulomb_viscoplastic_return(sigma_trial: wp.mat33, p: MohrCoulombParams, dt: float):
    """Duvaut–Lions viscoplastic Mohr–Coulomb stress update over a step ``dt`` [s].

    With τ = ``p.relaxation_time`` and the rate-independent return ``sigma_ret`` of the
    trial (:func:`mohr_coulomb_return`), the stress relaxes towards ``sigma_ret``::

        dsigma/dt = D : deps/dt - (sigma - sigma_ret) / tau

    integrated by backward Euler: ``sigma = sigma_ret + eta (sigma_trial - sigma_ret)``,
    ``eta = tau / (tau + dt)``; the plastic (viscoplastic) strain increment
    ``C : (sigma_trial - sigma)`` is ``(1 - eta)`` times that of the return, and so is
    ``dgamma``. Applied on the faces and edges (regions 1-3); an apex return (tension
    cut-off) and τ = 0 give the rate-independent result unchanged (bit for bit).

    Returns ``(sigma, dgamma, region)`` as :func:`mohr_coulomb_return` (``region`` that
    of the return of the trial).
    """
    res = mohr_coulomb_return(sigma_trial, p)
    sig = res[0]
    dgamma = res[1]
    region = res[2]
    tau = p.relaxation_time
    if tau > 0.0 and region != 0 and region != 4:
        eta = tau / (tau + dt)
        st = 0.5 * (sigma_trial + wp.transpose(sigma_trial))
        sig = sig + eta * (st - sig)
        dgamma = (dt / (tau + dt)) * dgamma
    return sig, dgamma, region


@wp.func
def mohr_coulomb_update(sigma: wp.mat33, d_eps: wp.mat33, p: MohrCoulombParams):
    """Hypoelastic predictor ``sigma + D : d_eps`` followed by :func:`mohr_coulomb_return`.

    ``d_eps`` is the (symmetric) strain increment of the step [-]; objective-rate
    rotation of ``sigma`` is the caller's business. Returns ``(sigma, dgamma, region)``.
    """
    trial = sigma + elastic_stress_increment(d_eps, p.bulk_modulus, p.shear_modulus)
    return mohr_coulomb_return(trial, p)


@wp.func
def mohr_coulomb_plastic_strain(sigma_trial: wp.mat33, sigma: wp.mat33, p: MohrCoulombParams) -> wp.mat33:
    """Plastic strain increment ``C : (sigma_trial - sigma)`` [-] of a return."""
    return elastic_strain_from_stress(sigma_trial - sigma, p.bulk_modulus, p.shear_modulus)


# ----------------------------------------------------------------------------------------
# float64 NumPy reference (same algorithm)
# ----------------------------------------------------------------------------------------


def _consts(p) -> tuple[float, ...]:
    return tuple(
        float(getattr(p, name))
        for name in ("bulk_modulus", "shear_modulus", "sin_phi", "cos_phi", "sin_psi", "cohesion", "apex")
    )


def mohr_coulomb_yield_np(sigma, p) -> float:
    """Float64 yield function [Pa] of a 3x3 tension-positive stress (``p``: params or constants)."""
    _, _, sp, cp, _, c, _ = _consts(p)
    s = np.linalg.eigvalsh(0.5 * (np.asarray(sigma, float) + np.asarray(sigma, float).T))
    s1, s3 = s[2], s[0]
    return float((s1 - s3) + (s1 + s3) * sp - 2.0 * c * cp)


def mohr_coulomb_return_principal_np(s1: float, s2: float, s3: float, p) -> dict:
    """Float64 return of sorted principal trial stresses ``s1 >= s2 >= s3`` [Pa].

    Returns a dict: ``stress`` (returned principal stresses, same order), ``region``,
    ``multipliers`` (plastic multipliers of the active faces: main plane, second face;
    zeros where not active; apex: ``(nan, nan)``), ``plastic_strain`` (principal
    plastic strain increments ``C : (s - r)``), ``dgamma`` (equivalent plastic strain
    increment), ``f_trial``.
    """
    kk, gg, sp, cp, sq, c, apex = _consts(p)
    two_c_cos = 2.0 * c * cp
    fa = (s1 - s3) + (s1 + s3) * sp - two_c_cos
    scale = abs(s1) + abs(s3) + two_c_cos
    s = np.array([s1, s2, s3], float)
    if fa <= YIELD_TOL * scale:
        return dict(stress=s.copy(), region=REGION_ELASTIC, multipliers=(0.0, 0.0),
                    plastic_strain=np.zeros(3), dgamma=0.0, f_trial=fa)
    A1 = 2.0 * gg * (1.0 + sq / 3.0) + 2.0 * kk * sq
    A2 = (2.0 * kk - 4.0 * gg / 3.0) * sq
    A3 = -2.0 * gg * (1.0 - sq / 3.0) + 2.0 * kk * sq
    a = 4.0 * gg * (1.0 + sp * sq / 3.0) + 4.0 * kk * sp * sq
    dg = fa / a
    r = s - dg * np.array([A1, A2, A3])
    region = REGION_PLANE
    mult = (dg, 0.0)
    if r[0] < r[1] or r[1] < r[2]:
        if (1.0 - sq) * s1 - 2.0 * s2 + (1.0 + sq) * s3 > 0.0:
            fb = (s1 - s2) + (s1 + s2) * sp - two_c_cos
            b = 2.0 * gg * (1.0 + sp + sq - sp * sq / 3.0) + 4.0 * kk * sp * sq
            gsum = (fa + fb) / (a + b)
            gdiff = (s2 - s3) / (2.0 * gg * (1.0 - sq))
            r23 = 0.5 * (s2 + s3) - 0.5 * gsum * (A2 + A3)
            r = np.array([s1 - gsum * A1, r23, r23])
            region = REGION_EDGE_EXTENSION
        else:
            fb = (s2 - s3) + (s2 + s3) * sp - two_c_cos
            b = 2.0 * gg * (1.0 - sp - sq - sp * sq / 3.0) + 4.0 * kk * sp * sq
            gsum = (fa + fb) / (a + b)
            gdiff = (s1 - s2) / (2.0 * gg * (1.0 + sq))
            r12 = 0.5 * (s1 + s2) - 0.5 * gsum * (A1 + A2)
            r = np.array([r12, r12, s3 - gsum * A3])
            region = REGION_EDGE_COMPRESSION
        ga, gb = 0.5 * (gsum + gdiff), 0.5 * (gsum - gdiff)
        mult = (ga, gb)
        if r[0] < r[2]:
            r = np.full(3, apex)
            region = REGION_APEX
            mult = (float("nan"), float("nan"))
    ds = s - r
    m = ds.mean()
    eps_p = (ds - m) / (2.0 * gg) + m / (3.0 * kk)
    return dict(stress=r, region=region, multipliers=mult, plastic_strain=eps_p,
                dgamma=float(np.sqrt(2.0 / 3.0 * np.dot(eps_p, eps_p))), f_trial=fa)


def mohr_coulomb_viscoplastic_return_np(sigma_trial, p, dt: float, relaxation_time: float | None = None):
    """Float64 reference of :func:`mohr_coulomb_viscoplastic_return` for one 3x3 stress [Pa]
    over a step ``dt`` [s]; ``relaxation_time`` [s] overrides ``p.relaxation_time``.

    Returns ``(sigma, dgamma, region)``."""
    tau = float(getattr(p, "relaxation_time", 0.0) if relaxation_time is None else relaxation_time)
    sig, dg, region = mohr_coulomb_return_np(sigma_trial, p)
    if tau > 0.0 and region not in (REGION_ELASTIC, REGION_APEX):
        eta = tau / (tau + float(dt))
        st = np.asarray(sigma_trial, float)
        st = 0.5 * (st + st.T)
        sig = sig + eta * (st - sig)
        dg = float(dt) / (tau + float(dt)) * dg
    return sig, dg, region


def mohr_coulomb_return_np(sigma_trial, p, details: bool = False):
    """Float64 reference of :func:`mohr_coulomb_return` for one 3x3 stress [Pa].

    Returns ``(sigma, dgamma, region)``; with ``details=True`` a fourth item, the dict of
    :func:`mohr_coulomb_return_principal_np` plus ``eigenvectors`` (columns, sorted
    descending with the principal stresses).
    """
    st = np.asarray(sigma_trial, float)
    st = 0.5 * (st + st.T)
    w, v = np.linalg.eigh(st)  # ascending
    w, v = w[::-1], v[:, ::-1]
    info = mohr_coulomb_return_principal_np(w[0], w[1], w[2], p)
    if info["region"] == REGION_ELASTIC:
        sig = st.copy()
    elif info["region"] == REGION_APEX:
        sig = info["stress"][0] * np.eye(3)
    else:
        sig = (v * info["stress"]) @ v.T
    if details:
        info["eigenvectors"] = v
        return sig, info["dgamma"], info["region"], info
    return sig, info["dgamma"], info["region"]
