"""Strut-law dispatch and a host-side driver (for tests and plots).

:func:`strut_eval` evaluates any law for a stroke and rate and returns the force, the
updated crush state, the plastic work of this evaluation and the stored elastic energy.

Adding a law: give it a number in ``STRUT_LAWS`` and its parameters as fields of
``StrutParams`` (strut_params.py, with units, defaults in ``blank_params``); write its
``wp.func`` in a module of its own (``strut_<law>.py``, with a ``make_<law>_params``) that
takes ``(p, s, s_dot, s_pc, s_pt, f_lat)`` — or the subset it needs — and returns
``(F, F_spring, s_pc_new, s_pt_new, plastic_work, elastic_energy)``; dispatch it below.
``s_pc``/``s_pt`` are two state slots per member that persist between sub-steps (and in
checkpoints); ``F - F_spring`` is treated as damping in the energy ledger. ``f_lat`` (N,
>= 0) is the lateral force the member carries at its pad end: the bending force of the
primary strut of a leg with a knee, 0 for every other member (bearing friction of a
telescopic strut depends on it: the oleo law, law 3). The sub-step of the integrator comes from
``LanderIntegrator.stable_substep``, which reads ``stiffness`` (and ``bottom_stiffness`` of
a honeycomb): a law with another stiffest branch adds it there. Lander files reach the law
through ``StrutConfig`` (config/lander.py: its name in ``law``, its fields with units and
ranges) and ``strut_params`` (lander/build.py); :func:`drive_strut` drives it in tests.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .strut_elastic import elastic_force
from .strut_honeycomb import honeycomb_force
from .strut_oleo import oleo_force
from .strut_params import StrutParams
from .strut_rigid import rigid_force


wp.set_module_options({"enable_backward": False})  # never differentiated: no adjoint code


@wp.func
def strut_eval(p: StrutParams, s: float, s_dot: float, s_pc: float, s_pt: float, f_lat: float):
    """Return ``(F, F_spring, s_pc_new, s_pt_new, plastic_work, elastic_energy)`` of a member
    at stroke ``s`` (m, compression +) and rate ``s_dot`` (m/s), with the crush state
    ``s_pc``/``s_pt`` (m) before this evaluation and the lateral force ``f_lat`` (N) on it."""
    if p.active == 0:
        return 0.0, 0.0, s_pc, s_pt, 0.0, 0.0
    if p.law == 3:
        f, fs, e = oleo_force(p, s, s_dot, f_lat)
        return f, fs, s_pc, s_pt, 0.0, e
    if p.law == 2:
        return honeycomb_force(p, s, s_dot, s_pc, s_pt)
    if p.law == 1:
        f, fs, e = elastic_force(p, s, s_dot)
        return f, fs, s_pc, s_pt, 0.0, e
    f, fs, e = rigid_force(p, s, s_dot)
    return f, fs, s_pc, s_pt, 0.0, e


@wp.kernel
def _drive_kernel(p: StrutParams, strokes: wp.array(dtype=float), rates: wp.array(dtype=float),
                  lateral: wp.array(dtype=float), force: wp.array(dtype=float), pc_out: wp.array(dtype=float),
                  pt_out: wp.array(dtype=float), work_out: wp.array(dtype=float), energy_out: wp.array(dtype=float)):
    pc = float(0.0)
    pt = float(0.0)
    work = float(0.0)
    for i in range(strokes.shape[0]):
        f, fs, pc2, pt2, dw, e = strut_eval(p, strokes[i], rates[i], pc, pt, lateral[i])
        pc = pc2
        pt = pt2
        work += dw
        force[i] = f
        pc_out[i] = pc
        pt_out[i] = pt
        work_out[i] = work
        energy_out[i] = e


def drive_strut(params: StrutParams, strokes, rates=None, lateral=None,
                device: str = "cpu") -> dict[str, np.ndarray]:
    """Drive a strut through a stroke history (m), with stroke rates (m/s) and lateral forces
    (N, default 0); return force (N), crushed lengths (m), cumulative absorbed work (J) and
    elastic energy (J), one value per history point."""
    s = np.asarray(strokes, dtype=np.float32)
    r = np.zeros_like(s) if rates is None else np.asarray(rates, dtype=np.float32)
    lat = np.zeros_like(s) if lateral is None else np.broadcast_to(np.asarray(lateral, dtype=np.float32), s.shape)
    n = len(s)
    arrs = {k: wp.zeros(n, dtype=float, device=device) for k in ("force", "s_pc", "s_pt", "work", "elastic")}
    wp.launch(_drive_kernel, dim=1, device=device,
              inputs=[params, wp.array(s, dtype=float, device=device), wp.array(r, dtype=float, device=device),
                      wp.array(np.ascontiguousarray(lat), dtype=float, device=device),
                      arrs["force"], arrs["s_pc"], arrs["s_pt"], arrs["work"], arrs["elastic"]])
    return {k: v.numpy().astype(np.float64) for k, v in arrs.items()}
