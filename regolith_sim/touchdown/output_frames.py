"""VTK frames of a coupled run, in the true frame: the soil particles (:func:`soil_frame`)
and the lander surface with the footpad contact fields (:func:`lander_frame`)."""

from __future__ import annotations

import numpy as np

from regolith_sim.coupling.footpad_grid import contact_tractions, frame_from_axis, vertex_fields
from regolith_sim.io.vtk import lander_polydata
from regolith_sim.lander.dynamics import MAX_LEGS, N_MEMBERS, quat_to_matrix
from regolith_sim.lander.model import STRUT_NAMES

__all__ = ["soil_frame", "lander_frame"]


def soil_frame(state, R_st: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Particle points and fields in the true frame for a VTU frame."""
    x = state.x.numpy().astype(np.float64)
    x0 = state.x0.numpy().astype(np.float64)
    v = state.v.numpy().astype(np.float64)
    sig = state.stress.numpy().astype(np.float64)
    sig = np.einsum("ij,njk,lk->nil", R_st, sig, R_st)
    p = -np.trace(sig, axis1=1, axis2=2) / 3.0
    dev = sig + p[:, None, None] * np.eye(3)
    q = np.sqrt(1.5 * np.einsum("nij,nij->n", dev, dev))
    data = {
        "velocity_mps": v @ R_st.T,
        "displacement_m": (x - x0) @ R_st.T,
        "stress_Pa": sig,
        "mean_stress_Pa": p,
        "deviatoric_stress_Pa": q,
        "plastic_strain": state.eps_p.numpy().astype(np.float64),
        "material_id": state.mat_id.numpy().astype(np.int32),
    }
    return x @ R_st.T, data


def lander_frame(lm, lstate, R_st: np.ndarray, meshes, collider=None):
    """Lander surface (true frame) for a VTP frame: the struts carry ``force_N``
    (compression positive) and ``stroke_m`` (shortening, positive; the upper member of a
    leg is rigid: 0); with ``collider`` the footpad surfaces carry the contact pressure,
    shear stress magnitude and traction vector of the last step."""
    q = lstate.body_q.numpy()[0].astype(np.float64)
    xb = lstate.body_x.numpy()[0].astype(np.float64)
    R = R_st @ quat_to_matrix(q)
    origin = R_st @ xb - R @ lm.body_com
    nodes = lstate.node_x.numpy().reshape(lstate.n, MAX_LEGS, 2, 3)[0].astype(np.float64) @ R_st.T
    force = lstate.strut_force.numpy().reshape(lstate.n, MAX_LEGS, N_MEMBERS)[0]
    stroke = lstate.strut_stroke.numpy().reshape(lstate.n, MAX_LEGS, N_MEMBERS)[0]
    pts, legs, radii, f, st = [], [], [], [], []
    for k, leg in enumerate(lm.legs):
        A = origin + R @ leg.hard_primary
        B = origin + R @ leg.hard_secondary1
        C = origin + R @ leg.hard_secondary2
        K, P = nodes[k, 0], nodes[k, 1]
        if leg.knee_at_pad:
            K = P
        for name, a, b in (("upper", A, K), ("primary", K, P), ("secondary1", B, K), ("secondary2", C, K)):
            pts.append([a, b])
            legs.append(k + 1)
            p = leg.struts[name]
            radii.append(0.5 * float(getattr(p, "outer_diameter", 0.05) or 0.05))
            f.append(float(force[k, STRUT_NAMES.index(name)]))
            st.append(float(stroke[k, STRUT_NAMES.index(name)]))
    axis_t = R_st @ np.array([0.0, 0.0, 1.0])
    Rpad = frame_from_axis(axis_t)
    pads = [nodes[k, 1] - leg.pad_reach * axis_t for k, leg in enumerate(lm.legs)]
    vdata = None
    if collider is not None and collider.last_dt > 0.0:
        vdata = vertex_fields(contact_tractions(collider, meshes), frame=R_st)
    body_r = float(getattr(lm, "body_radius", 0.6) or 0.6)
    body_h = float(getattr(lm, "body_height", 0.58) or 0.58)
    return lander_polydata(body_position=origin, body_rotation=R, body_radius=body_r, body_height=body_h,
                           strut_points=np.asarray(pts), strut_radius=np.asarray(radii),
                           strut_data={"force_N": np.asarray(f), "stroke_m": np.asarray(st)}, strut_leg=np.asarray(legs),
                           pad_positions=np.asarray(pads), pad_rotations=[Rpad] * len(pads), pad_mesh=list(meshes),
                           pad_vertex_data=vdata)
