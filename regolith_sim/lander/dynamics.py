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
plane under pad k is ``z = plane_height[k]``, or the batch's surface
(:mod:`regolith_sim.contact.surface`: height field and rigid bodies, contact along the
local normal); gravity is a per-lander vector. The surface's free bodies (loose spheres)
are integrated in the same sub-step loop, each lander moving its own copy
(:mod:`regolith_sim.lander.free_body`).

Layout: the kernel's arguments are the structs of :mod:`regolith_sim.lander.layout`,
packed by name from :class:`LanderState`; its sub-step terms are the functions of
:mod:`regolith_sim.lander.substep`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from regolith_sim.contact.rigid_ground import GroundParams, make_ground_params
from regolith_sim.contact.surface import FREE_MESH, SurfaceParams, plane_surface

from .free_body import free_bodies_substep, free_clear, free_forces_start, free_pad_contact, free_write_back
from .layout import (
    MAX_FREE,
    MAX_LEGS,
    MAX_POINTS,
    N_ENERGY,
    N_MEMBERS,
    BodyParams,
    LanderParams,
    LegParams,
    MeanArrays,
    OutputArrays,
    PadLoads,
    StateArrays,
    StepControl,
    pack_struct,
)
from .model import STRUT_NAMES, LanderModel
from .samples import SampleBuffer, make_sample_buffer, sample_close
from .strut_params import StrutParams
from .substep import (
    body_substep,
    clear_node_increments,
    energy_ledger,
    ground_contact,
    integrate_nodes,
    leg_loads,
    leg_nodes,
    ledger_zero,
    member_forces,
    pad_trial,
    sums_start,
    write_back,
)

wp.set_module_options({"enable_backward": False})  # never differentiated: no adjoint code


@wp.kernel
def advance_kernel(par: LanderParams, st: StateArrays, out: OutputArrays, acc: MeanArrays, loads: PadLoads,
                   control: wp.array(dtype=StepControl), smp: SampleBuffer):
    """Lander i through ``control[0].n_sub`` sub-steps of ``control[0].dt`` (s), then one
    evaluation of the end state (outputs and elastic energy) without integration; the
    load record's closed samples go to ``smp``."""
    i = wp.tid()
    ctl = control[0]
    n_sub = ctl.n_sub
    dt = ctl.dt
    bp = par.body[i]
    gp = par.ground[i]
    g = bp.gravity
    x0 = st.body_x[i]
    v0 = st.body_v[i]
    L0 = st.body_L[i]
    q0 = st.body_q[i]
    dx = wp.vec3(0.0, 0.0, 0.0)
    dv = wp.vec3(0.0, 0.0, 0.0)
    dL = wp.vec3(0.0, 0.0, 0.0)
    dq = wp.quat_identity()
    clear_node_increments(st, i, bp.n_legs)
    sf = par.surface
    n_free = sf.n_free  # free bodies of the surface (lander.free_body), each lander its own
    free_clear(sf, st, i)
    led = ledger_zero()  # energy increments of this call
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
        sums = sums_start(bp.mass * g)
        if n_free > 0:
            free_forces_start(sf, st, i, g)
        for k in range(bp.n_legs):
            li = i * MAX_LEGS + k
            lp = par.legs[li]
            nodes = leg_nodes(st, lp, li, x, v, R, w)
            lf, led, sums = member_forces(par, st, out, acc, lp, li, nodes, x, integrate, last, dt, led, sums)
            delta, nf, nfe, ue, nrm = ground_contact(gp, sf, st, lp, li, nodes.P, nodes.vP)
            sums.elastic = sums.elastic + ue
            fP = lf.fP
            f_free = wp.vec3(0.0, 0.0, 0.0)
            if n_free > 0:  # the free bodies push the pad (and it them)
                f_free, ue_free, pen_free = free_pad_contact(gp, sf, st, lp.pad_reach, lp.pad_mass, li, i,
                                                             nodes.P, nodes.vP, dt)
                sums.elastic = sums.elastic + ue_free
                fP = fP + f_free
                delta = wp.max(delta, pen_free)
            t = pad_trial(gp, st, loads, lp, li, fP, nf, nrm, nodes.vP, g, n_sub, dt)
            out.pad_max_pen[li] = wp.max(out.pad_max_pen[li], delta)
            # leg loads come from the total external force on the pad: rigid ground
            # (rigid-ground mode) plus the soil force (coupled mode) and the free bodies
            f_ext_pad = t.f_ground + t.f_ext
            if n_free > 0:
                f_ext_pad = f_ext_pad + f_free
            bend = leg_loads(par, out, lp, li, R, lf.axis, f_ext_pad, lf.f_primary, delta, last)
            if integrate:
                led = integrate_nodes(st, out, acc, lp, li, nodes, lf, t, nf, nfe, delta, f_ext_pad, bend, g,
                                      dt, led)
        if n_free > 0:
            led, ue_bodies = free_bodies_substep(gp, sf, st, out, i, bp.n_legs, g, integrate, dt, led)
            sums.elastic = sums.elastic + ue_bodies
        if last:
            e_el = sums.elastic
        if integrate:
            dx, dv, dL, dq = body_substep(bp, sums, v0, L0, Iinv_w, dx, dv, dL, dq, dt)
            sample_close(smp, acc, i, bp.n_legs, dt)
    ke, pe = write_back(par, st, i, x0, v0, L0, q0, dx, dv, dL, dq)
    if n_free > 0:
        ke_free, pe_free = free_write_back(sf, st, i, g)
        ke = ke + ke_free
        pe = pe + pe_free
    energy_ledger(out, acc, i, ke, pe, e_el, led, n_sub, dt)


@wp.kernel
def set_step_control(control: wp.array(dtype=StepControl), n_sub: int, dt: float):
    """Write the sub-step count and sub-step (s) of the next advance into ``control[0]``."""
    c = StepControl()
    c.n_sub = n_sub
    c.dt = dt
    control[0] = c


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
    with m in (upper, primary, secondary1, secondary2)); units and shapes are given where
    the kernel sees them, in :class:`~regolith_sim.lander.layout.StateArrays`,
    :class:`~regolith_sim.lander.layout.OutputArrays` and
    :class:`~regolith_sim.lander.layout.MeanArrays`, whose fields carry the names of the
    attributes here (every ``wp.array`` attribute belongs to exactly one of them).

    A new array: an attribute here, a field of the same name in one of those structs,
    its allocation in :meth:`LanderIntegrator.new_state`; the kernel reads it as
    ``st.<name>``, ``out.<name>`` or ``acc.<name>``, and checkpoints and lander snapshots
    pick it up by itself."""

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
    pad_max_force: wp.array = None
    # the open bin of the load record (see regolith_sim.lander.samples)
    smp_clock: wp.array = None
    smp_time: wp.array = None
    smp_index: wp.array = None
    smp_count: wp.array = None
    smp_lost: wp.array = None
    smp_axial: wp.array = None
    smp_bend: wp.array = None
    smp_pad_f: wp.array = None
    # free bodies of the surface (see regolith_sim.lander.free_body), n MAX_FREE each
    fb_x: wp.array = None
    fb_home: wp.array = None
    fb_v: wp.array = None
    fb_w: wp.array = None
    fb_q: wp.array = None
    fb_L: wp.array = None
    fb_dx: wp.array = None
    fb_dv: wp.array = None
    fb_f: wp.array = None
    fb_t: wp.array = None
    fb_contact: wp.array = None
    fb_vimpact: wp.array = None
    fb_pad_contact: wp.array = None
    fb_pad_vimpact: wp.array = None
    fb_pad_fd: wp.array = None
    fb_pad_ft: wp.array = None
    fb_pad_arm: wp.array = None
    fb_npts: wp.array = None
    fb_pt_contact: wp.array = None
    fb_pt_vimpact: wp.array = None
    fb_pt_fd: wp.array = None
    fb_pt_ft: wp.array = None
    fb_pt_arm: wp.array = None
    fb_max_disp: wp.array = None
    fb_max_speed: wp.array = None
    fb_max_force: wp.array = None

    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)
        if name not in ("n", "time"):
            self.__dict__.pop("_packed", None)  # an array was replaced: pack the structs again

    def device_structs(self) -> tuple:
        """``(StateArrays, OutputArrays, MeanArrays)`` instances holding this state's arrays
        (packed by name once; packed again after an array attribute is replaced)."""
        packed = self.__dict__.get("_packed")
        if packed is None:
            packed = (pack_struct(StateArrays, self), pack_struct(OutputArrays, self), pack_struct(MeanArrays, self))
            object.__setattr__(self, "_packed", packed)
        return packed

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

    def free_bodies(self, n_free: int) -> dict[str, np.ndarray]:
        """The first ``n_free`` free bodies of every lander: ``x``, ``v``, ``w``, ``home``
        (the start centre) (n, n_free, 3) m, m/s, rad/s, m; ``q`` (n, n_free, 4) attitude
        (x, y, z, w) from the start; ``max_disp`` (m), ``max_speed`` (m/s), ``max_force``
        (N) (n, n_free)."""
        n = self.n

        def r(a, shape):
            return a.numpy().reshape((n, MAX_FREE) + shape)[:, :n_free].astype(np.float64)

        return {"x": r(self.fb_x, (3,)), "v": r(self.fb_v, (3,)), "w": r(self.fb_w, (3,)),
                "home": r(self.fb_home, (3,)), "q": r(self.fb_q, (4,)),
                "max_disp": r(self.fb_max_disp, ()), "max_speed": r(self.fb_max_speed, ()),
                "max_force": r(self.fb_max_force, ())}

    def reset_means(self) -> None:
        for a in (self.acc_time, self.acc_pad_v, self.acc_pad_f, self.acc_pen, self.acc_axial, self.acc_bend,
                  self.acc_strut_force):
            a.zero_()


class LanderIntegrator:
    """Sub-stepped dynamics of ``n`` landers (one model each, or one model for all).

    ``ground``: one :class:`GroundParams` (or a list, one per lander); ``None`` switches the
    rigid-ground contact off (coupled mode, forces come in through ``external_pad_forces``).
    ``gravity``: (3,) or (n, 3) m/s^2 in the simulation frame. ``plane_heights``: (n, legs)
    ground plane height under each pad, m. ``surface``: a
    :class:`~regolith_sim.contact.surface.SurfaceParams` on this device shared by the batch
    (default the plane of ``plane_heights``); its free bodies start at rest on it in every
    lander's state (``LanderState.fb_*``, read with :meth:`LanderState.free_bodies`). ``substep``: s, default from the stiffest
    member (``safety * 2 / omega_max``).
    """

    def __init__(self, models: LanderModel | list[LanderModel], n: int = 1, ground=None,
                 gravity=(0.0, 0.0, -1.62), plane_heights=None, substep: float | None = None,
                 safety: float = 0.1, v_ref: float = 5.0, device: str | None = None,
                 surface: SurfaceParams | None = None):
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
        self.surface = surface if surface is not None else plane_surface(d)
        n_free = int(self.surface.n_free)
        free = self.surface.free.numpy()[:n_free]
        self._free_masses = free["mass"].astype(np.float64)
        self._free_mesh = free["kind"] == FREE_MESH
        # kg, the smallest mass a contact point of each body moves with (a mesh's point at
        # its bounding radius about its smallest principal axis; a sphere: its mass)
        self._free_contact_masses = np.where(
            self._free_mesh, 1.0 / (1.0 / self._free_masses + free["radius"].astype(np.float64) ** 2
                                    / free["inertia"].astype(np.float64)), self._free_masses)
        self.substep = float(substep) if substep else self.stable_substep(safety=safety, v_ref=v_ref)
        self._zero_ext = wp.zeros(self.n * MAX_LEGS, dtype=wp.vec3, device=d)
        self._zero_mass = wp.zeros(self.n * MAX_LEGS, dtype=wp.mat33, device=d)
        self.params = pack_struct(LanderParams, body=self.body_params, legs=self.leg_params,
                                  struts=self.strut_params, ground=self.ground_params, surface=self.surface)
        # sub-step count and length of the next launch, read by the kernel on the device
        self.control = wp.zeros(1, dtype=StepControl, device=d)
        self._control_n = self._control_dt = None
        if d.is_cpu:
            view = self.control.numpy()  # shares the array's memory on the CPU
            self._control_n, self._control_dt = view["n_sub"], view["dt"]
        else:
            self._set_control_cmd = wp.launch(set_step_control, dim=1, device=d, record_cmd=True,
                                              inputs=[self.control, 0, 0.0])
        self._loads: dict = {}  # PadLoads per array triple, see pad_loads
        self._zero_loads = self.pad_loads(self._zero_ext)
        self._cmds: dict = {}  # recorded advance launches, see launch
        self.samples = make_sample_buffer(self.n, 0.0, 0, d)  # the load record: off until set_sample_record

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
            if self._free_masses.size and self.ground_on[i]:
                # pad against the lightest free body (reduced mass), that body on the ground
                nrm = gd.normal
                m_f = float(self._free_contact_masses.min())
                m_pad = min(leg.pad_mass for leg in m.legs)
                for m_red, m_e in ((1.0 / (1.0 / m_pad + 1.0 / m_f), m.total_mass), (m_f, m_f)):
                    e_imp = 0.5 * m_e * v_ref**2
                    delta = ((nrm.exponent + 1.0) * e_imp / nrm.stiffness) ** (1.0 / (nrm.exponent + 1.0))
                    omega2 = max(omega2, nrm.exponent * nrm.stiffness * delta ** (nrm.exponent - 1.0) / m_red)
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
            pad_max_force=wp.zeros(nl, dtype=float, device=d),
            smp_clock=wp.zeros(n, dtype=wp.float64, device=d), smp_time=wp.zeros(n, dtype=wp.float64, device=d),
            smp_index=wp.zeros(n, dtype=int, device=d), smp_count=wp.zeros(n, dtype=int, device=d),
            smp_lost=wp.zeros(n, dtype=int, device=d), smp_axial=wp.zeros(nl, dtype=wp.float64, device=d),
            smp_bend=wp.zeros(nl, dtype=wp.vec3d, device=d), smp_pad_f=wp.zeros(nl, dtype=wp.vec3d, device=d),
            **self._free_body_arrays(),
        )
        self.set_control(0, self.substep)
        self.launch(state)  # diagnostics and energies of the initial state
        return state

    def _free_body_arrays(self) -> dict[str, wp.array]:
        """The ``fb_*`` arrays of a new state: every lander's free bodies at rest at their
        start centres (the surface's ``free``, which touch the ground), lowered along
        gravity by the static penetration of their weight under the lander's normal law,
        ``(m |g| / K)^(1/n)``. Without free bodies (or without a mesh among them, for the
        contact-point arrays) the arrays hold one element, which the kernel never reads."""
        d = self.device
        n = self.n
        k = int(self.surface.n_free)
        nf, npf = (n * MAX_FREE, n * MAX_LEGS * MAX_FREE) if k else (1, 1)
        npt = n * MAX_FREE * MAX_POINTS if bool(self._free_mesh.any()) else 1
        x = np.zeros((n, MAX_FREE, 3) if k else (1, 1, 3), np.float64)
        if k:
            x[:, :k] = self.surface.free.numpy()["centre"][:k].astype(np.float64)
            for i in range(n):
                g = self.gravity[i]
                gn = float(np.linalg.norm(g))
                if self.ground_on[i] and gn > 0.0:
                    nrm = self._grounds[i].normal
                    sink = (self._free_masses * gn / nrm.stiffness) ** (1.0 / nrm.exponent)
                    sink[self._free_mesh] = 0.0  # a mesh rests on several points: starts touching
                    x[i, :k] += sink[:, None] * (g / gn)[None, :]

        def z(size, dtype):
            return wp.zeros(size, dtype=dtype, device=d)

        x = x.reshape(-1, 3).astype(np.float32)
        return dict(fb_x=wp.array(x, dtype=wp.vec3, device=d), fb_home=wp.array(x, dtype=wp.vec3, device=d),
                    fb_v=z(nf, wp.vec3), fb_w=z(nf, wp.vec3), fb_dx=z(nf, wp.vec3), fb_dv=z(nf, wp.vec3),
                    fb_f=z(nf, wp.vec3), fb_t=z(nf, wp.vec3), fb_contact=z(nf, int), fb_vimpact=z(nf, float),
                    fb_pad_contact=z(npf, int), fb_pad_vimpact=z(npf, float), fb_pad_fd=z(npf, wp.vec3),
                    fb_pad_ft=z(npf, wp.vec3), fb_pad_arm=z(npf, wp.vec3), fb_max_disp=z(nf, float),
                    fb_max_speed=z(nf, float), fb_max_force=z(nf, float),
                    fb_q=wp.array(np.tile([0.0, 0.0, 0.0, 1.0], (nf, 1)).astype(np.float32), dtype=wp.quat, device=d),
                    fb_L=z(nf, wp.vec3), fb_npts=z(nf, int), fb_pt_contact=z(npt, int), fb_pt_vimpact=z(npt, float),
                    fb_pt_fd=z(npt, wp.vec3), fb_pt_ft=z(npt, wp.vec3), fb_pt_arm=z(npt, wp.vec3))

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
        One kernel launch (on CUDA after a one-thread launch that sets :attr:`control`); no
        host synchronisation."""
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
        self.set_control(int(n_substeps), float(dt))
        self.launch(state, self.pad_loads(ext, external_pad_masses, external_pad_vref))
        state.time = state.time + duration
        return state

    def pad_loads(self, force, mass=None, vref=None) -> PadLoads:
        """The kernel's :class:`~regolith_sim.lander.layout.PadLoads` for these arrays (N, kg,
        m/s; ``wp.array`` of n * MAX_LEGS on this integrator's device; ``mass``/``vref``
        default: none), made once per array triple."""
        mass = self._zero_mass if mass is None else mass
        vref = self._zero_ext if vref is None else vref
        key = (id(force), id(mass), id(vref))
        hit = self._loads.get(key)
        if hit is None or hit[0] is not force or hit[1] is not mass or hit[2] is not vref:
            if len(self._loads) >= 16:
                self._loads.clear()
            hit = self._loads[key] = (force, mass, vref, pack_struct(PadLoads, force=force, mass=mass, vref=vref))
        return hit[3]

    def set_control(self, n_substeps: int, dt: float) -> None:
        """Sub-step count and length (s) of the next :meth:`launch`, written into
        :attr:`control` (on the CPU through a view of it; on CUDA by a one-thread kernel, in
        stream order)."""
        if self._control_n is not None:
            self._control_n[0] = n_substeps
            self._control_dt[0] = dt
        else:
            cmd = self._set_control_cmd
            cmd.set_param_by_name("n_sub", int(n_substeps))
            cmd.set_param_by_name("dt", float(dt))
            cmd.launch()

    def set_sample_record(self, rate: float, capacity: int) -> SampleBuffer:
        """Record the legs' loads at ``rate`` samples per simulated second (Hz; 0: off) into
        a new :attr:`samples` buffer of ``capacity`` samples per lander (see
        :mod:`regolith_sim.lander.samples`); the host drains it between calls. Set it before
        stepping (it replaces the buffer the recorded launches hold)."""
        self.samples = make_sample_buffer(self.n, rate, capacity, self.device)
        self._cmds.clear()
        return self.samples

    def launch(self, state: LanderState, loads: PadLoads | None = None) -> None:
        """One launch of :func:`advance_kernel` for the whole batch with the sub-steps in
        :attr:`control` (see :meth:`set_control`) and the pad loads ``loads`` (default none);
        reads nothing back and leaves ``state.time`` as it is (:meth:`advance` is the whole
        step). The launch is recorded once per (state, loads) and replayed."""
        loads = self._zero_loads if loads is None else loads
        dev = state.device_structs()
        key = (id(dev), id(loads))
        hit = self._cmds.get(key)
        if hit is None or hit[0] is not dev or hit[1] is not loads:
            cmd = wp.launch(advance_kernel, dim=self.n, device=self.device, record_cmd=True,
                            inputs=[self.params, *dev, loads, self.control, self.samples])
            if len(self._cmds) >= 16:
                self._cmds.clear()
            hit = self._cmds[key] = (dev, loads, cmd)
        hit[2].launch()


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
