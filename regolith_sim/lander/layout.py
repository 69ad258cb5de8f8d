"""Device layout of a batch of landers: sizes, flat indexing and the argument structs of
the lander kernel.

Flat indexing (every per-leg / per-node / per-member array of a batch of ``n`` landers):
leg ``li = i * MAX_LEGS + k``, node ``2 * li + {0 knee, 1 pad}``, member
``li * N_MEMBERS + m`` with ``m`` in :data:`MEMBER_UPPER` ... :data:`MEMBER_SECONDARY2`;
free body ``fi = i * MAX_FREE + b`` (the surface's free spheres, each lander its own copy),
pad-body pair ``li * MAX_FREE + b``, contact point ``fi * MAX_POINTS + c``.

The kernel :func:`regolith_sim.lander.dynamics.advance_kernel` takes seven arguments, each a
struct (or an array of one) whose fields are named like the
:class:`~regolith_sim.lander.dynamics.LanderState` attributes they carry:

* :class:`LanderParams` — constants of the batch (body, legs, struts, ground and its surface);
* :class:`StateArrays` — the integrated state (what a continuation needs);
* :class:`OutputArrays` — present values, running extremes and the energy ledger;
* :class:`MeanArrays` — time integrals for the output-interval means;
* :class:`PadLoads` — what the soil puts on the pads (coupled mode);
* ``wp.array(dtype=StepControl)`` of length 1 — sub-step count and length of the call, read
  on the device, so a producer on the device (or the host, between launches) sets them
  without re-packing the launch;
* :class:`~regolith_sim.lander.samples.SampleBuffer` — the closed samples of the high-rate
  load record (held by the integrator, drained by the host).

:func:`pack_struct` fills a struct by field name from an object's attributes; a field the
object lacks is an error, so no field can be left out or shifted.
"""

from __future__ import annotations

from typing import Any

import warp as wp

from regolith_sim.contact.rigid_ground import GroundParams
from regolith_sim.contact.surface import MAX_FREE_BODIES, MAX_FREE_POINTS, SurfaceParams

from .strut_params import StrutParams

MAX_LEGS = 4
N_MEMBERS = 4  # upper, primary, secondary1, secondary2
MAX_FREE = MAX_FREE_BODIES  # free bodies (loose boulders) per lander
MAX_POINTS = MAX_FREE_POINTS  # ground-contact points of a free mesh body
MEMBER_UPPER = 0
MEMBER_PRIMARY = 1
MEMBER_SECONDARY1 = 2
MEMBER_SECONDARY2 = 3

# columns of the energy ledger ``OutputArrays.energy`` (n, N_ENERGY), J
ENERGY_KINETIC = 0  # present kinetic energy of body, nodes and free bodies
ENERGY_GRAVITY = 1  # present gravity potential -m g . x (free bodies included)
ENERGY_ELASTIC = 2  # present elastic energy of the members and the contacts
ENERGY_ABSORBED = 3  # cumulative plastic work of the struts (honeycomb crushing)
ENERGY_STRUT_DAMPING = 4  # cumulative work of the strut and bending damping
ENERGY_CONTACT_DAMPING = 5  # cumulative work of the ground contact damping
ENERGY_FRICTION = 6  # cumulative friction work
ENERGY_EXTERNAL = 7  # cumulative work of the external (soil) forces on the pads
N_ENERGY = 8


# ------------------------------------------------------------------------- parameters
@wp.struct
class BodyParams:
    mass: float  # kg
    inertia_inv: wp.mat33  # 1/(kg m^2), body frame, about the body's centre of mass
    inertia: wp.mat33  # kg m^2
    n_legs: int
    gravity: wp.vec3  # m/s^2, world (simulation) frame


@wp.struct
class LegParams:
    a: wp.vec3  # m, hard points relative to the body's centre of mass, body frame
    b: wp.vec3
    c: wp.vec3
    radial: wp.vec3  # unit outward radial direction of the leg, body frame
    knee_mass: float  # kg
    pad_mass: float  # kg
    knee_at_pad: int  # 1: no knee node, the truss meets at the pad pivot
    bend_stiffness: float  # N/m
    pad_reach: float  # m
    plane_height: float  # m, ground plane height under this pad (slope frame)


@wp.struct
class LanderParams:
    body: wp.array(dtype=BodyParams)  # (n,)
    legs: wp.array(dtype=LegParams)  # (n * MAX_LEGS,)
    struts: wp.array(dtype=StrutParams)  # (n * MAX_LEGS * N_MEMBERS,)
    ground: wp.array(dtype=GroundParams)  # (n,)
    surface: SurfaceParams  # the rigid ground's shape, shared by the batch (plane: per-leg plane_height)


# ------------------------------------------------------------------------- state
@wp.struct
class StateArrays:
    body_x: wp.array(dtype=wp.vec3)  # (n,) m, body centre of mass
    body_q: wp.array(dtype=wp.quat)  # (n,) attitude quaternion (x, y, z, w), body -> world
    body_v: wp.array(dtype=wp.vec3)  # (n,) m/s
    body_L: wp.array(dtype=wp.vec3)  # (n,) kg m^2/s, angular momentum about the centre of mass, world
    node_x: wp.array(dtype=wp.vec3)  # (2 n MAX_LEGS,) m, knee and pad pivot positions
    node_v: wp.array(dtype=wp.vec3)  # (2 n MAX_LEGS,) m/s
    node_dx: wp.array(dtype=wp.vec3)  # (2 n MAX_LEGS,) m, increments within a call (scratch)
    node_dv: wp.array(dtype=wp.vec3)  # (2 n MAX_LEGS,) m/s, increments within a call (scratch)
    strut_pc: wp.array(dtype=float)  # (n MAX_LEGS N_MEMBERS,) m, crushed length in compression
    strut_pt: wp.array(dtype=float)  # (n MAX_LEGS N_MEMBERS,) m, crushed length in tension
    pad_contact: wp.array(dtype=int)  # (n MAX_LEGS,) 1 while the pad touches the rigid ground
    pad_vimpact: wp.array(dtype=float)  # (n MAX_LEGS,) m/s, normal speed at the last impact
    # free bodies of the surface (lander.free_body), per lander: fi = i MAX_FREE + b
    fb_x: wp.array(dtype=wp.vec3)  # (n MAX_FREE,) m, centre
    fb_home: wp.array(dtype=wp.vec3)  # (n MAX_FREE,) m, centre at the start (the reference of the displacement)
    fb_v: wp.array(dtype=wp.vec3)  # (n MAX_FREE,) m/s
    fb_w: wp.array(dtype=wp.vec3)  # (n MAX_FREE,) rad/s, angular velocity
    fb_q: wp.array(dtype=wp.quat)  # (n MAX_FREE,) attitude (x, y, z, w), body -> frame (identity at the start)
    fb_L: wp.array(dtype=wp.vec3)  # (n MAX_FREE,) kg m^2/s, angular momentum about the centre of mass (mesh bodies)
    fb_dx: wp.array(dtype=wp.vec3)  # (n MAX_FREE,) m, increments within a call (scratch)
    fb_dv: wp.array(dtype=wp.vec3)  # (n MAX_FREE,) m/s, increments within a call (scratch)
    fb_f: wp.array(dtype=wp.vec3)  # (n MAX_FREE,) N, force at one sub-step (scratch)
    fb_t: wp.array(dtype=wp.vec3)  # (n MAX_FREE,) N m, torque about the centre at one sub-step (scratch)
    fb_contact: wp.array(dtype=int)  # (n MAX_FREE,) 1 while the body touches the ground
    fb_vimpact: wp.array(dtype=float)  # (n MAX_FREE,) m/s, normal speed at its last impact on the ground
    fb_pad_contact: wp.array(dtype=int)  # (n MAX_LEGS MAX_FREE,) 1 while pad and body touch
    fb_pad_vimpact: wp.array(dtype=float)  # (n MAX_LEGS MAX_FREE,) m/s, approach speed at their last impact
    fb_pad_fd: wp.array(dtype=wp.vec3)  # (n MAX_LEGS MAX_FREE,) N, damping part of the force on the pad (scratch)
    fb_pad_ft: wp.array(dtype=wp.vec3)  # (n MAX_LEGS MAX_FREE,) N, friction part of it (scratch)
    fb_pad_arm: wp.array(dtype=wp.vec3)  # (n MAX_LEGS MAX_FREE,) m, body centre -> contact point (scratch)
    fb_npts: wp.array(dtype=int)  # (n MAX_FREE,) contact points of a mesh body on the ground at the last sub-step
    fb_pt_contact: wp.array(dtype=int)  # (n MAX_FREE MAX_POINTS,) 1 while the point touches the ground
    fb_pt_vimpact: wp.array(dtype=float)  # (n MAX_FREE MAX_POINTS,) m/s, its normal speed at the last impact
    fb_pt_fd: wp.array(dtype=wp.vec3)  # (n MAX_FREE MAX_POINTS,) N, damping part of the ground force (scratch)
    fb_pt_ft: wp.array(dtype=wp.vec3)  # (n MAX_FREE MAX_POINTS,) N, friction part of it (scratch)
    fb_pt_arm: wp.array(dtype=wp.vec3)  # (n MAX_FREE MAX_POINTS,) m, centre of mass -> point (scratch)


# ------------------------------------------------------------------------- outputs
@wp.struct
class OutputArrays:
    strut_force: wp.array(dtype=float)  # (n MAX_LEGS N_MEMBERS,) N, compression +, at the end of the call
    strut_stroke: wp.array(dtype=float)  # m, shortening, at the end of the call
    strut_work: wp.array(dtype=float)  # J, cumulative absorbed work (crushing and damping)
    strut_max_stroke: wp.array(dtype=float)  # m, running extremes
    strut_min_stroke: wp.array(dtype=float)  # m
    strut_max_force: wp.array(dtype=float)  # N
    strut_min_force: wp.array(dtype=float)  # N
    pad_force: wp.array(dtype=wp.vec3)  # (n MAX_LEGS,) N, external force on the pad (ground + soil)
    pad_pen: wp.array(dtype=float)  # m, penetration into the rigid ground (< 0: clear)
    pad_max_pen: wp.array(dtype=float)  # m
    pad_slide: wp.array(dtype=float)  # m, cumulative sliding distance while in contact
    leg_axial: wp.array(dtype=float)  # N, axial compression of the primary strut
    leg_bend: wp.array(dtype=float)  # N m, signed knee bending moment (outward +)
    leg_max_axial: wp.array(dtype=float)  # N
    leg_max_bend: wp.array(dtype=float)  # N m, largest magnitude
    pad_max_force: wp.array(dtype=float)  # (n MAX_LEGS,) N, largest magnitude of pad_force
    energy: wp.array2d(dtype=float)  # (n, N_ENERGY) J, columns ENERGY_*
    fb_max_disp: wp.array(dtype=float)  # (n MAX_FREE,) m, largest distance of a free body from fb_home
    fb_max_speed: wp.array(dtype=float)  # (n MAX_FREE,) m/s, largest speed of a free body
    fb_max_force: wp.array(dtype=float)  # (n MAX_FREE,) N, largest total pad force on a free body


@wp.struct
class MeanArrays:
    acc_time: wp.array(dtype=float)  # (n,) s, time integrated since the last reset
    acc_pad_v: wp.array(dtype=wp.vec3)  # (n MAX_LEGS,) m, integral of the pad velocity
    acc_pad_f: wp.array(dtype=wp.vec3)  # N s, of the external pad force
    acc_pen: wp.array(dtype=float)  # m s, of the penetration (>= 0)
    acc_axial: wp.array(dtype=float)  # N s, of the primary strut's axial force
    acc_bend: wp.array(dtype=float)  # N m s, of the knee bending moment
    acc_strut_force: wp.array(dtype=float)  # (n MAX_LEGS N_MEMBERS,) N s, of every member force
    # the open bin of the high-rate load record (regolith_sim.lander.samples; not reset with the means)
    smp_clock: wp.array(dtype=wp.float64)  # (n,) s, time integrated on the device since the start
    smp_time: wp.array(dtype=wp.float64)  # (n,) s, length of the open bin
    smp_index: wp.array(dtype=int)  # (n,) index j of the open bin, which ends at (j + 1) / rate
    smp_count: wp.array(dtype=int)  # (n,) samples closed since the last drain
    smp_lost: wp.array(dtype=int)  # (n,) of those, samples that found the buffer full
    smp_axial: wp.array(dtype=wp.float64)  # (n MAX_LEGS,) N s, of the primary strut's axial force
    smp_bend: wp.array(dtype=wp.vec3d)  # N m s, of the bending moment (in-plane, lateral, magnitude)
    smp_pad_f: wp.array(dtype=wp.vec3d)  # N s, of the external pad force


# ------------------------------------------------------------------------- inputs
@wp.struct
class PadLoads:
    force: wp.array(dtype=wp.vec3)  # (n MAX_LEGS,) N, world frame, held constant over the call
    mass: wp.array(dtype=wp.mat33)  # (n MAX_LEGS,) kg, soil mass carried with the pad (symmetric PSD)
    vref: wp.array(dtype=wp.vec3)  # (n MAX_LEGS,) m/s, end velocity the carried mass heads for


@wp.struct
class StepControl:
    n_sub: int  # sub-steps of the call (0: evaluate the present state only)
    dt: float  # s, sub-step length


def struct_field_names(struct_type) -> list[str]:
    """Field names of a Warp struct type, in declaration order (the attributes of an instance)."""
    return [k for k in vars(struct_type()) if not k.startswith("_")]


def pack_struct(struct_type, source: Any = None, **fields: Any):
    """A ``struct_type`` instance with every field taken by name from ``fields`` or, failing
    that, from the attribute of ``source`` of the same name. A field found in neither, or
    ``None`` (an unallocated array), and a keyword that is no field raise ``ValueError``."""
    inst = struct_type()
    names = struct_field_names(struct_type)
    unknown = sorted(set(fields) - set(names))
    if unknown:
        raise ValueError(f"{unknown} are no fields of this struct (allowed: {', '.join(names)})")
    for name in names:
        value = fields[name] if name in fields else getattr(source, name, None)
        if value is None:
            raise ValueError(f"struct field {name!r}: no value to pack (allowed: an attribute or a keyword of "
                             f"that name)")
        setattr(inst, name, value)
    return inst
