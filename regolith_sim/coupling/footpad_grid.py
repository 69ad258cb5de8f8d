"""Two-way coupling of rigid footpads with the MPM grid (the ``apply_contacts`` phase).

Each footpad is a rigid body hanging from its pivot, its axis along the local terrain
normal, acting on the background grid as a collider (:class:`FootpadGridContact`):

* geometry ``PadGeom.shape``: ``SHAPE_SPHERE_SEGMENT`` (the reference footpad: a solid
  spherical cap under a plate) or ``SHAPE_FLAT_DISC`` (a flat circular footing), by their
  signed distance ``phi`` to a node;
* normal: hard contact — a node with mass within ``band`` (m) of the pad surface moving
  into it relative to the pad loses that relative normal velocity;
* tangential: Coulomb friction ``delta``, the relative tangential speed reduced by
  ``delta |Δv_n|``, sticking below that;
* the impulse of the nodes, summed per pad, acts back on the pad (momentum of pads + soil
  conserved to round-off); the pad's end-of-step velocity is solved with the collision by
  a fixed-point iteration (``iterations``), the lander advanced over the step with the
  mean soil force and the soil mass carried on the pad, and the contact nodes finally
  shifted to the pad's actual end velocity.

The formulas, the reasons behind the carried mass and the disc rim, and the validation
are in docs/validation_coupled.md ("Footpad–soil contact on the grid"). Limitations: the
boxes of two pads must not overlap; no moment is transmitted (pinned pads).

This module holds the Warp kernels, a small driver class with device arrays and the
contact-traction post-processing (:func:`contact_tractions`, host side, output times
only); it knows nothing of configuration files.
"""

from __future__ import annotations

import math
import time
from typing import Any, Sequence

import numpy as np
import warp as wp

__all__ = [
    "SHAPE_SPHERE_SEGMENT",
    "SHAPE_FLAT_DISC",
    "PadGeom",
    "pad_geom",
    "disc_geom",
    "pad_sdf",
    "FootpadGridContact",
    "frame_from_axis",
    "contact_tractions",
    "vertex_fields",
]

SHAPE_SPHERE_SEGMENT = 0
SHAPE_FLAT_DISC = 1


wp.set_module_options({"enable_backward": False})  # never differentiated: no adjoint code


@wp.struct
class PadGeom:
    """Footpad geometry (m)."""

    shape: int  # SHAPE_SPHERE_SEGMENT | SHAPE_FLAT_DISC
    sphere_radius: float  # sphere segment only
    half_width: float  # D / 2
    cap_height: float  # height of the spherical bottom (0 for the flat disc)
    thickness: float  # plate thickness above the cap (disc: its thickness)
    reach: float  # pivot to the lowest point of the pad along its axis
    edge: float  # disc only: height above the bottom face of the rim zone with the bottom normal


def pad_geom(sphere_radius: float, diameter: float, thickness: float, reach: float | None = None) -> PadGeom:
    """Spherical-segment footpad from the sphere radius, projected diameter and plate
    thickness (m).

    ``reach`` is the distance from the pivot to the lowest point of the pad (default: cap
    height + thickness, i.e. the pivot on the top face of the pad)."""
    if not (sphere_radius > 0 and 0 < diameter <= 2 * sphere_radius and thickness >= 0):
        raise ValueError(f"pad_geom: sphere_radius = {sphere_radius}, diameter = {diameter}, thickness = "
                         f"{thickness} (allowed: sphere_radius > 0, 0 < diameter <= 2 sphere_radius, thickness >= 0)")
    g = PadGeom()
    g.shape = SHAPE_SPHERE_SEGMENT
    g.sphere_radius = float(sphere_radius)
    g.half_width = 0.5 * float(diameter)
    g.cap_height = float(sphere_radius - math.sqrt(sphere_radius**2 - 0.25 * diameter**2))
    g.thickness = float(thickness)
    g.reach = float(g.cap_height + thickness if reach is None else reach)
    g.edge = 0.0
    return g


def disc_geom(diameter: float, thickness: float, reach: float | None = None) -> PadGeom:
    """Flat circular footing (solid disc) of ``diameter`` and ``thickness`` (m); ``reach``
    from the pivot to the bottom face (default: the thickness, pivot on the top face)."""
    if not (diameter > 0 and thickness > 0):
        raise ValueError(f"disc_geom: diameter = {diameter}, thickness = {thickness} "
                         f"(allowed: diameter > 0 m, thickness > 0 m)")
    g = PadGeom()
    g.shape = SHAPE_FLAT_DISC
    g.sphere_radius = 0.0
    g.half_width = 0.5 * float(diameter)
    g.cap_height = 0.0
    g.thickness = float(thickness)
    g.reach = float(thickness if reach is None else reach)
    g.edge = 0.0
    return g


@wp.func
def _disc_sdf(x: wp.vec3, b: wp.vec3, axis: wp.vec3, g: PadGeom):
    """Signed distance of a solid cylinder (bottom face through ``b``) and the normal of
    the contact: the face normal below the bottom (above the top) plane, also beyond the
    rim, and the bottom normal beside the rim up to ``g.edge`` above the bottom face."""
    r = x - b
    zl = wp.dot(r, axis)  # height above the bottom face
    top = zl - g.thickness  # height above the top face
    rp = r - zl * axis
    rr = wp.length(rp)
    dr = rr - g.half_width
    if zl < 0.0:
        d = -zl
        if dr > 0.0:
            d = wp.sqrt(dr * dr + zl * zl)
        return d, -axis
    if top > 0.0:
        d = top
        if dr > 0.0:
            d = wp.sqrt(dr * dr + top * top)
        return d, axis
    if zl < g.edge:
        return wp.max(dr, -zl), -axis
    er = wp.vec3(0.0)
    if rr > 1.0e-9:
        er = rp / rr
    dz = -zl
    nz = -axis
    if top > dz:
        dz = top
        nz = axis
    if dr > dz and rr > 1.0e-9:
        return dr, er
    return dz, nz


@wp.func
def pad_sdf(x: wp.vec3, pivot: wp.vec3, axis: wp.vec3, g: PadGeom):
    """Signed distance (m, negative inside) of point ``x`` to the pad, and the outward
    unit normal of the nearest surface."""
    b = pivot - g.reach * axis
    if g.shape == SHAPE_FLAT_DISC:
        return _disc_sdf(x, b, axis, g)
    c = b + g.sphere_radius * axis
    r = x - c
    lr = wp.length(r)
    d_sph = lr - g.sphere_radius
    d_top = wp.dot(x - b, axis) - (g.cap_height + g.thickness)
    if d_sph >= d_top:
        n = -axis
        if lr > 1.0e-9:
            n = r / lr
        return d_sph, n
    return d_top, axis


@wp.func
def _box_base(pivot: wp.vec3, axis: wp.vec3, g: PadGeom, origin: wp.vec3, inv_h: float, half: wp.vec3i):
    b = pivot - g.reach * axis
    centre = b + (0.5 * (g.cap_height + g.thickness)) * axis
    xl = (centre - origin) * inv_h
    return wp.vec3i(int(wp.floor(xl[0])) - half[0], int(wp.floor(xl[1])) - half[1], int(wp.floor(xl[2])) - half[2])


@wp.kernel
def pad_save_box_kernel(
    grid_vel: wp.array3d(dtype=wp.vec3),
    pad_x: wp.array(dtype=wp.vec3),
    pad_axis: wp.array(dtype=wp.vec3),
    geom: wp.array(dtype=PadGeom),
    origin: wp.vec3,
    inv_h: float,
    dims: wp.vec3i,
    half: wp.vec3i,
    box_v: wp.array4d(dtype=wp.vec3),
    box_base: wp.array(dtype=wp.vec3i),
):
    """Copy the node velocities of each pad's box (after ``grid_update``) so that every
    contact iteration starts from the same grid state; record the box's first node
    (``box_base``, read by the collision and correction passes of the step)."""
    q, a, b, c = wp.tid()
    base = _box_base(pad_x[q], pad_axis[q], geom[q], origin, inv_h, half)
    if a == 0 and b == 0 and c == 0:
        box_base[q] = base
    i = base[0] + a
    j = base[1] + b
    k = base[2] + c
    if i < 0 or j < 0 or k < 0 or i >= dims[0] or j >= dims[1] or k >= dims[2]:
        box_v[q, a, b, c] = wp.vec3(0.0)
        return
    box_v[q, a, b, c] = grid_vel[i, j, k]


@wp.kernel
def pad_collide_kernel(
    grid_mass: wp.array3d(dtype=float),
    grid_vel: wp.array3d(dtype=wp.vec3),
    box_v: wp.array4d(dtype=wp.vec3),
    pad_x: wp.array(dtype=wp.vec3),
    pad_axis: wp.array(dtype=wp.vec3),
    pad_vel: wp.array(dtype=wp.vec3),
    geom: wp.array(dtype=PadGeom),
    friction: float,
    band: float,
    origin: wp.vec3,
    h: float,
    dims: wp.vec3i,
    box_base: wp.array(dtype=wp.vec3i),
    impulse: wp.array(dtype=wp.vec3),
    contact_mass: wp.array(dtype=float),
    added_mass: wp.array(dtype=wp.mat33),
    box_imp: wp.array4d(dtype=wp.vec3),
    box_flag: wp.array4d(dtype=wp.int32),
):
    """Phase ``apply_contacts`` for footpads: hard normal contact and Coulomb friction of
    every node in each pad's box against the pad moving with ``pad_vel``; writes the new
    node velocity (or restores the saved one), the node impulse ``box_imp`` (N s, on the
    soil) and its kind ``box_flag`` (0 free, 1 sliding, 2 sticking), and sums per pad the
    impulse on the soil, the contact node mass and the carried mass tensor
    (``m n nᵀ`` for a sliding node, ``m I`` for a sticking one: the derivative of the
    node's impulse with respect to the pad velocity)."""
    q, a, b, c = wp.tid()
    base = box_base[q]
    i = base[0] + a
    j = base[1] + b
    k = base[2] + c
    if i < 0 or j < 0 or k < 0 or i >= dims[0] or j >= dims[1] or k >= dims[2]:
        box_imp[q, a, b, c] = wp.vec3(0.0)
        box_flag[q, a, b, c] = 0
        return
    m = grid_mass[i, j, k]
    v0 = box_v[q, a, b, c]
    dp = wp.vec3(0.0)
    vnew = v0
    flag = int(0)
    if m > 0.0:
        xi = origin + h * wp.vec3(float(i), float(j), float(k))
        phi, n = pad_sdf(xi, pad_x[q], pad_axis[q], geom[q])
        if phi < band:
            V = pad_vel[q]
            vr = v0 - V
            vn = wp.dot(vr, n)
            if vn < 0.0:
                vt = vr - vn * n
                lt = wp.length(vt)
                lim = -friction * vn
                if lt <= lim:
                    vt = wp.vec3(0.0)
                    flag = 2
                    wp.atomic_add(added_mass, q, m * wp.identity(n=3, dtype=float))
                else:
                    vt = vt * (1.0 - lim / lt)
                    flag = 1
                    wp.atomic_add(added_mass, q, m * wp.outer(n, n))
                vnew = V + vt
                dp = m * (vnew - v0)
                wp.atomic_add(impulse, q, dp)
                wp.atomic_add(contact_mass, q, m)
    grid_vel[i, j, k] = vnew
    box_imp[q, a, b, c] = dp
    box_flag[q, a, b, c] = flag


@wp.kernel
def pad_correct_kernel(
    grid_mass: wp.array3d(dtype=float),
    grid_vel: wp.array3d(dtype=wp.vec3),
    pad_x: wp.array(dtype=wp.vec3),
    pad_axis: wp.array(dtype=wp.vec3),
    pad_vel: wp.array(dtype=wp.vec3),
    pad_end: wp.array(dtype=wp.vec3),
    geom: wp.array(dtype=PadGeom),
    origin: wp.vec3,
    h: float,
    box_base: wp.array(dtype=wp.vec3i),
    impulse: wp.array(dtype=wp.vec3),
    box_imp: wp.array4d(dtype=wp.vec3),
    box_flag: wp.array4d(dtype=wp.int32),
):
    """Close the momentum balance of the carried soil mass: the pad ends at ``pad_end``
    instead of the velocity ``pad_vel`` the nodes were given, so each contact node moves
    with it by ``P (pad_end - pad_vel)`` (``P = n nᵀ`` sliding, ``I`` sticking), which is
    exactly the impulse the carried mass gave the pad, with the opposite sign."""
    q, a, b, c = wp.tid()
    flag = box_flag[q, a, b, c]
    if flag == 0:
        return
    base = box_base[q]
    i = base[0] + a
    j = base[1] + b
    k = base[2] + c
    d = pad_end[q] - pad_vel[q]
    if flag == 1:
        xi = origin + h * wp.vec3(float(i), float(j), float(k))
        phi, n = pad_sdf(xi, pad_x[q], pad_axis[q], geom[q])
        d = wp.dot(d, n) * n
    m = grid_mass[i, j, k]
    grid_vel[i, j, k] = grid_vel[i, j, k] + d
    box_imp[q, a, b, c] = box_imp[q, a, b, c] + m * d
    wp.atomic_add(impulse, q, m * d)


@wp.kernel
def _scale_kernel(a: wp.array(dtype=wp.vec3), s: float, out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[i] = s * a[i]


def _thickened(g: PadGeom, min_height: float, edge: float) -> PadGeom:
    """A copy of ``g`` whose total height (cap + plate) is at least ``min_height`` (m),
    with the rim zone ``edge`` (m)."""
    c = PadGeom()
    for name in ("shape", "sphere_radius", "half_width", "cap_height", "thickness", "reach"):
        setattr(c, name, getattr(g, name))
    c.thickness = max(float(g.thickness), float(min_height) - float(g.cap_height))
    c.edge = float(edge)
    return c


def _box_half(geoms: Sequence[PadGeom], axes: np.ndarray, band: float, h: float) -> tuple[int, int, int]:
    """Half box size (nodes) per grid axis that covers every pad (a cylinder of radius
    D/2 and height h_cap + t around its axis) plus the band, for the given axes."""
    half = np.zeros(3, dtype=np.int64)
    for g, a in zip(geoms, axes):
        hh = 0.5 * (g.cap_height + g.thickness)
        r = g.half_width
        ext = hh * np.abs(a) + r * np.sqrt(np.clip(1.0 - a * a, 0.0, 1.0))
        half = np.maximum(half, np.ceil((ext + band) / h).astype(np.int64) + 2)
    return int(half[0]), int(half[1]), int(half[2])


class FootpadGridContact:
    """Footpad colliders on the MPM grid (implements the ``GridContact`` protocol).

    ``lander`` must provide (all device arrays in the MPM frame):
    ``pad_positions() -> wp.array(vec3, n_pads)`` (pivot positions, m),
    ``pad_velocities() -> wp.array(vec3)`` (m/s), ``save()``/``restore()`` of its state,
    ``advance(dt, pad_forces, added_mass=None, v_ref=None)`` over one MPM step with the
    given external pad forces (N, vec3 array, mean force of the soil on each pad) and the
    soil mass carried with each pad (kg, mat33 array) heading for the end velocity
    ``v_ref`` (m/s, vec3 array), and ``pad_masses`` (float array, kg) and ``total_mass`` (kg).
    :class:`regolith_sim.coupling.free_pad.FreePad` is a minimal implementation.

    ``geoms``: one :class:`PadGeom` per pad (:func:`pad_geom`, :func:`disc_geom`);
    ``axes``: (n, 3) pad axes (unit, up, fixed); ``friction``: Coulomb coefficient δ >= 0;
    ``band_cells``: contact band in cells (0 < band <= 2, default 0.5);
    ``iterations``: fixed-point iterations of the pad's end velocity before the final
    pass (default 4; 0 collides once with the free end-of-step velocity);
    ``min_height_cells``: the pad's contact body is at least this many cells tall (its
    top plate is extended upwards, default 2): a quadratic B-spline node carries mass of
    particles up to 1.5 cells away, so a thinner pad would let the soil *under* it act on
    its top face through the nodes above it (the pad is then "pulled" down when it lifts
    off). The output geometry (``geoms``) is unchanged.
    ``skip_free_steps``: read the contact mass to the host after the first pass and end
    the step there when no node touches a freely moving pad (same result to the bit, up to
    five lander advances fewer). It costs one host synchronisation per step, so it is off by
    default (the solver step stays free of them and capturable as a CUDA graph); the coupled
    lander, integrated on the CPU, synchronises every step anyway and turns it on.

    After :meth:`apply` the lander has been advanced over the step with the final contact
    force; ``force`` holds the force of the soil on each pad (N), ``impulse`` the impulse
    of the pads on the soil (N s), ``contact_mass`` the node mass in contact (kg),
    ``box_imp`` the per-node impulses on the soil (N s, shape ``box``, first node of each
    pad's box in ``box_base``) for the contact-traction output (:func:`contact_tractions`).
    """

    def __init__(self, lander, geoms: list[PadGeom], axes: np.ndarray, model, friction: float = 0.5,
                 band_cells: float = 0.5, iterations: int = 4, min_height_cells: float = 2.0,
                 skip_free_steps: bool = False):
        self.lander = lander
        self.device = model.device
        self.n = len(geoms)
        if self.n < 1:
            raise ValueError("FootpadGridContact.geoms: no pads (allowed: at least one PadGeom)")
        if not (math.isfinite(friction) and friction >= 0.0):
            raise ValueError(f"FootpadGridContact.friction: {friction} (allowed: >= 0)")
        if not (0.0 < band_cells <= 2.0):
            raise ValueError(f"FootpadGridContact.band_cells: {band_cells} (allowed: 0 < band_cells <= 2)")
        if int(iterations) < 0:
            raise ValueError(f"FootpadGridContact.iterations: {iterations} (allowed: >= 0)")
        ax = np.asarray(axes, dtype=np.float64).reshape(-1, 3)
        if ax.shape[0] != self.n:
            raise ValueError(f"FootpadGridContact.axes: {ax.shape[0]} axes for {self.n} pads (allowed: one per pad)")
        nrm = np.linalg.norm(ax, axis=1)
        if not np.all(nrm > 0.0):
            raise ValueError("FootpadGridContact.axes: zero axis (allowed: non-zero vectors)")
        ax = ax / nrm[:, None]
        self.friction = float(friction)
        self.iterations = int(iterations)
        self.skip_free_steps = bool(skip_free_steps)
        h = float(model.h)
        self.h = h
        self.origin_np = np.asarray(model.origin_np, dtype=np.float64)
        self.band = float(band_cells) * h
        if not (0.0 <= min_height_cells <= 10.0):
            raise ValueError(f"FootpadGridContact.min_height_cells: {min_height_cells} (allowed: 0..10)")
        self.geoms = list(geoms)
        self.contact_geoms = [_thickened(g, float(min_height_cells) * h, h) for g in geoms]
        self.axes_np = ax
        hx, hy, hz = _box_half(self.contact_geoms, ax, self.band, h)
        self.half = wp.vec3i(hx, hy, hz)
        self.box = (self.n, 2 * hx + 1, 2 * hy + 1, 2 * hz + 1)
        d = self.device
        self.geom = wp.array(self.contact_geoms, dtype=PadGeom, device=d)
        self.axis = wp.array(ax.astype(np.float32), dtype=wp.vec3, device=d)
        self.box_v = wp.zeros(self.box, dtype=wp.vec3, device=d)
        self.box_imp = wp.zeros(self.box, dtype=wp.vec3, device=d)
        self.box_flag = wp.zeros(self.box, dtype=wp.int32, device=d)
        self.box_base = wp.zeros(self.n, dtype=wp.vec3i, device=d)
        self.added_mass = wp.zeros(self.n, dtype=wp.mat33, device=d)
        self.impulse = wp.zeros(self.n, dtype=wp.vec3, device=d)
        self.contact_mass = wp.zeros(self.n, dtype=float, device=d)
        self.pad_vel = wp.zeros(self.n, dtype=wp.vec3, device=d)
        self.v_end = wp.zeros(self.n, dtype=wp.vec3, device=d)
        self.pad_x0 = wp.zeros(self.n, dtype=wp.vec3, device=d)
        self.force = wp.zeros(self.n, dtype=wp.vec3, device=d)
        self.zero_force = wp.zeros(self.n, dtype=wp.vec3, device=d)
        self.last_dt = 0.0
        self._collide_cmd = None
        self.wall_s = 0.0  # host wall time spent in apply (s), waits for the device included

    def _collide(self, solver) -> None:
        m = solver.model
        self.impulse.zero_()
        self.contact_mass.zero_()
        self.added_mass.zero_()
        args = (solver.grid.mass, solver.grid.vel, self.box_v, self.pad_x0, self.axis, self.pad_vel,
                self.geom, self.friction, self.band, m.origin, m.h, m.grid_dims, self.box_base,
                self.impulse, self.contact_mass, self.added_mass, self.box_imp, self.box_flag)
        # the collision pass runs iterations + 1 times a step with the same arguments: replay
        # a recorded launch instead of packing them again
        if self._collide_cmd is None or not all(a is b for a, b in zip(self._collide_cmd[0], args)):
            self._collide_cmd = (args, wp.launch(pad_collide_kernel, dim=self.box, device=self.device,
                                                 inputs=list(args), record_cmd=True))
        self._collide_cmd[1].launch()

    def _set_force(self, dt: float) -> None:
        # force of the soil on the pads = -(impulse on the soil) / dt
        wp.launch(_scale_kernel, dim=self.n, device=self.device, inputs=[self.impulse, -1.0 / dt, self.force])

    def apply(self, solver, dt: float) -> None:
        """Phase ``apply_contacts``: pad–node collision with the pad's end-of-step velocity
        solved by fixed-point iterations, the contact soil mass carried with the pad inside
        the step, the contact nodes moved to the pad's end velocity; the lander ends
        advanced over ``dt`` and ``force`` holds the soil's mean force on each pad (N).
        Device work, except one host read of the contact mass with ``skip_free_steps`` and
        what the lander's own integration needs (copies to a host lander)."""
        t0 = time.perf_counter()
        try:
            self._apply(solver, dt)
        finally:
            self.wall_s += time.perf_counter() - t0

    def _apply(self, solver, dt: float) -> None:
        m = solver.model
        L = self.lander
        self.last_dt = float(dt)
        wp.copy(self.pad_x0, L.pad_positions())
        wp.launch(pad_save_box_kernel, dim=self.box, device=self.device,
                  inputs=[solver.grid.vel, self.pad_x0, self.axis, self.geom, m.origin, m.inv_h, m.grid_dims,
                          self.half, self.box_v, self.box_base])
        # free end-of-step pad velocity
        L.save()
        L.advance(dt, self.zero_force)
        wp.copy(self.pad_vel, L.pad_velocities())
        for k in range(self.iterations + 1):
            self._collide(solver)
            if k == 0 and self.skip_free_steps and not np.any(self.contact_mass.numpy() > 0.0):
                # no node meets a pad moving freely: the free advance is the answer (what the
                # passes below would give to the bit), so the lander stays where it is
                self._set_force(dt)
                return
            self._set_force(dt)
            L.restore()
            L.advance(dt, self.force, self.added_mass, self.pad_vel)
            wp.copy(self.v_end if k == self.iterations else self.pad_vel, L.pad_velocities())
        wp.launch(pad_correct_kernel, dim=self.box, device=self.device,
                  inputs=[solver.grid.mass, solver.grid.vel, self.pad_x0, self.axis, self.pad_vel, self.v_end,
                          self.geom, m.origin, m.h, self.box_base, self.impulse, self.box_imp, self.box_flag])
        self._set_force(dt)

    # ------------------------------------------------------------------ host-side views
    def node_forces(self, dt: float | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per pad ``(x, f)``: positions (m) of the grid nodes in contact during the last
        step and the force of each on the pad (N, ``-box_imp / dt``), float64. Host
        reads; call at output times only."""
        dt = float(dt if dt is not None else self.last_dt)
        if not dt > 0.0:
            raise ValueError(f"node_forces: dt = {dt} (allowed: > 0 s; step the solver first)")
        imp = self.box_imp.numpy().astype(np.float64)
        base = self.box_base.numpy().astype(np.int64)
        _, nx, ny, nz = self.box
        ii, jj, kk = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
        out = []
        for q in range(self.n):
            sel = np.any(imp[q] != 0.0, axis=-1)
            idx = np.stack([ii[sel], jj[sel], kk[sel]], axis=1) + base[q]
            x = self.origin_np + self.h * idx
            out.append((x, -imp[q][sel] / dt))
        return out


# ---------------------------------------------------------------------------------------
# contact tractions on the footpad surface mesh
# ---------------------------------------------------------------------------------------
def frame_from_axis(axis: Sequence[float]) -> np.ndarray:
    """A rotation matrix (3x3, pad-to-world) whose third column is the unit ``axis``
    (the smallest rotation taking e_z to it; identity for e_z)."""
    a = np.asarray(axis, dtype=np.float64).reshape(3)
    a = a / np.linalg.norm(a)
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, a))
    if c > 1.0 - 1e-12:
        return np.eye(3)
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    v = np.cross(z, a)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def contact_tractions(collider: FootpadGridContact, meshes: Any, dt: float | None = None,
                      pad_positions: np.ndarray | None = None, rotations: Sequence[np.ndarray] | None = None,
                      radius_cells: float = 1.5) -> list[dict[str, Any]]:
    """Contact tractions (Pa) of the last step on the vertices of each pad's surface mesh.

    ``meshes``: a :class:`regolith_sim.lander.footpad_mesh.FootpadMesh` (or one per pad),
    in the pad frame (z along the axis, origin ``origin_height`` above the lowest point).
    ``pad_positions`` (n, 3): the pivots of the step (default: the collider's, i.e. the
    pads at the start of the last step); ``rotations``: pad-to-world matrices (default:
    :func:`frame_from_axis` of the collider's axes). All in the MPM frame.

    Each contact node's force on the pad (``-box_imp / dt``) is shared among the
    contact-surface vertices (``mesh.contact``) within ``r = radius_cells · h`` (at least
    1.5 vertex spacings) with weights ``(1 - d/r)²`` normalised per node (the nearest
    vertex takes it when none is that close), so the vertex forces add up to the pad force
    exactly. Traction = vertex force / vertex area.

    Returns per pad a dict: ``vertices`` (V, 3) m world positions; ``normals`` (V, 3);
    ``force`` (V, 3) N per vertex; ``traction`` (V, 3) Pa, the stress vector of the soil
    on the pad; ``pressure`` (V,) Pa, its normal part, positive in compression
    (``-t·n``); ``shear`` (V, 3) Pa, its tangential part; ``shear_magnitude`` (V,) Pa;
    ``total_force`` (3,) N; ``contact_area`` m², area of the vertices that carry load.
    Host work; call at output times only.
    """
    per_pad = collider.node_forces(dt)
    n = collider.n
    mlist = list(meshes) if isinstance(meshes, (list, tuple)) else [meshes] * n
    if len(mlist) != n:
        raise ValueError(f"contact_tractions.meshes: {len(mlist)} meshes for {n} pads (allowed: 1 or {n})")
    piv = collider.pad_x0.numpy().astype(np.float64) if pad_positions is None else \
        np.asarray(pad_positions, dtype=np.float64).reshape(n, 3)
    rots = [frame_from_axis(a) for a in collider.axes_np] if rotations is None else list(rotations)
    out = []
    for q in range(n):
        mesh, R, g = mlist[q], np.asarray(rots[q], dtype=np.float64), collider.geoms[q]
        axis = R[:, 2]
        low = piv[q] - g.reach * axis
        verts = mesh.vertices @ R.T + low + mesh.origin_height * axis
        normals = mesh.normals @ R.T
        nv = len(verts)
        fv = np.zeros((nv, 3))
        xn, fn = per_pad[q]
        cidx = np.flatnonzero(mesh.contact)
        if len(xn) and len(cidx):
            vc = verts[cidx]
            spacing = math.sqrt(float(np.mean(mesh.vertex_areas[cidx])))
            r = max(radius_cells * collider.h, 1.5 * spacing)
            d = np.linalg.norm(xn[:, None, :] - vc[None, :, :], axis=2)
            w = np.clip(1.0 - d / r, 0.0, None) ** 2
            none = w.sum(axis=1) <= 0.0
            if np.any(none):
                w[none, np.argmin(d[none], axis=1)] = 1.0
            w /= w.sum(axis=1, keepdims=True)
            fv[cidx] = w.T @ fn
        area = np.asarray(mesh.vertex_areas, dtype=np.float64)
        t = fv / area[:, None]
        tn = np.einsum("ij,ij->i", t, normals)
        shear = t - tn[:, None] * normals
        loaded = np.linalg.norm(fv, axis=1) > 0.0
        out.append({
            "vertices": verts, "normals": normals, "force": fv, "traction": t, "pressure": -tn,
            "shear": shear, "shear_magnitude": np.linalg.norm(shear, axis=1),
            "total_force": fv.sum(axis=0), "contact_area": float(area[loaded].sum()),
        })
    return out


def vertex_fields(tractions: list[dict[str, Any]], frame: np.ndarray | None = None) -> dict[str, list[np.ndarray]]:
    """Per-vertex point data for ``regolith_sim.io.vtk.lander_polydata(pad_vertex_data=...)``
    from :func:`contact_tractions`: ``contact_pressure_Pa``, ``contact_shear_stress_Pa``
    (magnitude) and ``contact_traction_Pa`` (vector). ``frame`` (3x3) rotates vectors
    from the MPM frame into the output frame (e.g. slope to true frame)."""
    R = np.eye(3) if frame is None else np.asarray(frame, dtype=np.float64)
    return {
        "contact_pressure_Pa": [t["pressure"] for t in tractions],
        "contact_shear_stress_Pa": [t["shear_magnitude"] for t in tractions],
        "contact_traction_Pa": [t["traction"] @ R.T for t in tractions],
    }
