"""Penalty contact between the soil particles and rigid bodies of exact geometry.

A rigid body (a footpad, or an impactor) acts on the MPM soil in the ``apply_contacts``
phase through the particles, not through a band of grid nodes (docs/convergence.md,
"Footpad–soil contact on the particles"):

* **Geometry.** Each body is a :class:`ContactShape`: a solid of revolution about its
  axis given by its meridian profile in the ``(r, z)`` half-plane (``z`` along the axis
  from the body's lowest point ``b = pivot - reach · axis``), or a closed triangle mesh
  through a signed-distance field sampled on a small grid in the body frame (trilinear).
  Shapes: the footpad :func:`sphere_segment` (the lens of the sphere of radius R inside
  the cylinder ``r <= D/2``, under a plate of thickness t: sphere ∩ cylinder ∩ top
  plane, with its rim), :func:`flat_disc`, :func:`sphere`, :func:`cylinder`,
  :func:`cone` (apex down) and :func:`mesh_shape`. The signed distance of the
  axisymmetric shapes is exact (distance to the nearest profile piece: arc or segment),
  negative inside; the normal is the outward direction from the nearest surface point.
  The axis of each body is fixed (pinned pads: along the local terrain normal).
* **Detection.** A particle of spacing ``d_p = V0_p^(1/3)`` (``V0`` its initial volume;
  ``h/ppc`` for the regular seeding) is a ball of radius ``d_p/2``: its gap is
  ``g = sdf(x_p) - d_p/2``; it is in contact when ``g < 0``. No node band, no
  thickening: a body meets the soil when its surface reaches the particles' surface.
* **Normal force.** A penalty spring ``k_p = α E d_p`` (E the Young's modulus of the
  particle's material, ``α = stiffness_scale``, default 1) with a dashpot of ``ζ``
  (default 0.2) of critical on the particle mass, ``c_p = 2 ζ sqrt(k_p m_p)``:
  ``f_n = max(0, -k_p g - c_p v_r·n)`` with ``v_r`` the relative velocity (below; no adhesion).
* **Velocities.** The relative velocity of a particle is its *trial* velocity
  ``Σ_i w_ip v_i`` (the grid velocities after ``grid_update``: this step's stress and
  gravity included) minus the pad's velocity, so that damping and friction act on the
  motion the step would make.
* **Friction.** Coulomb, ``|f_t| <= δ f_n`` against the relative tangential velocity
  ``v_t``, regularised so that one step never reverses ``v_t``: the tangential impulse of
  a particle is at most ``β m_p |v_t|`` with ``β = M/(M + m_c)`` (M the pad mass, m_c the
  particle mass in contact with it this step): the impulse that would just stop the
  relative sliding of all contact particles against a pad of mass M.
* **Transfer.** The particle impulse ``J_p = f_p dt`` is an external nodal impulse: it
  is spread to the particle's 27 nodes with its quadratic B-spline weights as velocity
  increments ``Δv_i += w_ip J_p / m_i`` (node velocities are never overwritten). The
  grid gains exactly ``Σ_i m_i Δv_i = Σ_p J_p``; the pad receives ``-Σ_p J_p``, so the
  momentum of pads + soil is conserved to round-off.
* **Coupling with the lander** (explicit staggered): the forces of a step are computed
  from the particle and pad states at its start, the soil takes its impulses, and the
  lander is advanced over the step (with its own sub-steps) with the pad forces held
  constant. The pad enters the gap at its predicted mid-step pivot
  ``x + (dt/2) V`` (``midstep=True``, default): with the force held over the step and
  the pad integrated exactly, this is position Verlet for the pad — the pad–soil spring
  neither gains nor loses energy from the time stepping (with the start-of-step pivot the
  held force lags the pad and the oscillation grows by a factor ``1 + (ωdt)²/2`` in
  energy per step), stable for ``ω dt < 2`` with ``ω = sqrt(λ_max(Σ k n nᵀ)/M)`` (M the
  pad mass alone: an upper bound of the frequency of a pad on struts). The frequency is
  computed every step (``ParticlePadContact.omega_dt``); with ``omega_dt_max`` set, the
  stiffness of a pad is scaled down for a step where ``ω dt`` would exceed it (for free
  bodies alone on the soil: on a pad on struts, whose real frequency is lower, the
  step-to-step changes of the factor disturb it; see docs/convergence.md).
* **Passes.** A detection pass over all particles puts each particle in contact into its
  pad's contact list (fixed capacity, ``max_contacts``; its index, normal, gap, trial
  velocity and nearest pad-surface point) and sums per pad the contact mass and
  stiffness; a small per-pad pass sets β and the stiffness factor; a force pass over the
  contact lists applies the impulses. A particle beyond a full list exerts no force and
  is counted (:meth:`ParticlePadContact.overflow`).

Particle state: the collider reads the particles from ``solver.current_state`` (the state
:meth:`MPMSolver.step` is stepping, recorded by the solver before p2g) and takes its
arrays at ``apply`` time: it needs no reference of its own to a state (whose arrays
:meth:`MPMSolver.sort_particles` swaps) and follows a solver that steps several states.
``apply`` is device work only (no host reads, no allocations; capturable in a CUDA
graph), apart from what the lander's own integration needs.

This module knows nothing of configuration files.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import warp as wp

from regolith_sim.mpm.kernels import stencil

__all__ = [
    "SHAPE_SPHERE_SEGMENT",
    "SHAPE_FLAT_DISC",
    "SHAPE_SPHERE",
    "SHAPE_CYLINDER",
    "SHAPE_CONE",
    "SHAPE_MESH",
    "SHAPE_NAMES",
    "ContactShape",
    "PadShape",
    "sphere_segment",
    "flat_disc",
    "sphere",
    "cylinder",
    "cone",
    "mesh_shape",
    "as_shape",
    "shape_sdf",
    "evaluate_sdf",
    "axis_frame",
    "ParticlePadContact",
]

log = logging.getLogger(__name__)

SHAPE_SPHERE_SEGMENT = 0
SHAPE_FLAT_DISC = 1
SHAPE_SPHERE = 2
SHAPE_CYLINDER = 3
SHAPE_CONE = 4
SHAPE_MESH = 5
SHAPE_NAMES = ("sphere_segment", "flat_disc", "sphere", "cylinder", "cone", "mesh")


wp.set_module_options({"enable_backward": False})  # never differentiated: no adjoint code


@wp.struct
class ContactShape:
    """A rigid body's geometry in its body frame (m): origin at the lowest point ``b``,
    z along the (unit, up) axis.

    Axisymmetric kinds: the meridian profile, a convex polygon ``v0 .. v[n_vert-1]`` in
    the ``(r, z)`` half-plane, counter-clockwise from ``v0`` on the axis to the last
    vertex on the axis (the closing segment along the axis is no surface); with
    ``arc = 1`` its first piece is the arc of the circle of centre ``(0, radius)`` and
    radius ``radius`` from ``v0`` to ``v1`` instead of a segment.
    ``SHAPE_MESH``: signed distances sampled at the nodes ``sdf_lo + sdf_cell (i, j, k)``,
    ``sdf_dims`` nodes per axis, stored from ``sdf_offset`` in the collider's flat array
    (index ``((i ny) + j) nz + k``).
    """

    kind: int
    n_vert: int
    arc: int
    radius: float
    v0: wp.vec2
    v1: wp.vec2
    v2: wp.vec2
    v3: wp.vec2
    reach: float  # pivot to the lowest point along the axis
    centre: wp.vec3  # bounding sphere (body frame)
    bound: float
    sdf_offset: int
    sdf_dims: wp.vec3i
    sdf_lo: wp.vec3
    sdf_cell: float


@dataclass
class PadShape:
    """A :class:`ContactShape` with its host-side description.

    ``kind``: one of :data:`SHAPE_NAMES`; ``struct``: the device struct; ``reach`` m,
    pivot to the lowest point; ``height`` m, extent along the axis; ``half_width`` m,
    largest radius about the axis; ``area`` m², surface area; ``params``: the
    constructor's arguments (m); ``sdf``: sampled signed distances (mesh only, m,
    float32, shape ``sdf_dims``)."""

    kind: str
    struct: Any
    reach: float
    height: float
    half_width: float
    area: float
    params: dict = field(default_factory=dict)
    sdf: np.ndarray | None = None


def _bad(where: str, value: Any, allowed: str) -> ValueError:
    return ValueError(f"{where}: {value!r} is out of range (allowed: {allowed})")


def _finite_pos(where: str, **kw: float) -> None:
    for k, v in kw.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
            raise _bad(f"{where}.{k}", v, "> 0 m")


def _profile_shape(kind: int, verts: Sequence[Sequence[float]], arc: bool, radius: float, reach: float,
                   height: float, half_width: float) -> Any:
    s = ContactShape()
    s.kind = int(kind)
    s.n_vert = len(verts)
    s.arc = int(bool(arc))
    s.radius = float(radius)
    vv = list(verts) + [(0.0, 0.0)] * (4 - len(verts))
    s.v0, s.v1, s.v2, s.v3 = (wp.vec2(float(a), float(b)) for a, b in vv)
    s.reach = float(reach)
    s.centre = wp.vec3(0.0, 0.0, 0.5 * float(height))
    s.bound = float(math.hypot(half_width, 0.5 * height))
    s.sdf_offset = 0
    s.sdf_dims = wp.vec3i(0, 0, 0)
    s.sdf_lo = wp.vec3(0.0, 0.0, 0.0)
    s.sdf_cell = 1.0
    return s


def _copy_shape(s: Any) -> Any:
    c = ContactShape()
    for name in ContactShape.vars:
        setattr(c, name, getattr(s, name))
    return c


def _reach(where: str, reach: float | None, default: float) -> float:
    if reach is None:
        return float(default)
    if not (math.isfinite(reach) and reach >= 0.0):
        raise _bad(f"{where}.reach", reach, ">= 0 m")
    return float(reach)


def sphere_segment(sphere_radius: float, diameter: float, thickness: float, reach: float | None = None) -> PadShape:
    """The spherical-segment footpad: the lens of the sphere of radius ``sphere_radius``
    inside the cylinder of ``diameter`` (its spherical bottom of height
    ``h = R - sqrt(R² - D²/4)``), under a plate of ``thickness`` t and the same diameter.
    ``reach``: pivot to the lowest point (default ``h + t``: the pivot on the top face)."""
    _finite_pos("sphere_segment", sphere_radius=sphere_radius, diameter=diameter)
    if not diameter <= 2.0 * sphere_radius:
        raise _bad("sphere_segment.diameter", diameter, f"<= 2 sphere_radius = {2 * sphere_radius} m")
    if not (math.isfinite(thickness) and thickness >= 0.0):
        raise _bad("sphere_segment.thickness", thickness, ">= 0 m")
    R, a, t = float(sphere_radius), 0.5 * float(diameter), float(thickness)
    hc = R - math.sqrt(max(R * R - a * a, 0.0))
    H = hc + t
    s = _profile_shape(SHAPE_SPHERE_SEGMENT, [(0.0, 0.0), (a, hc), (a, H), (0.0, H)], True, R,
                       _reach("sphere_segment", reach, H), H, a)
    area = 2.0 * math.pi * R * hc + 2.0 * math.pi * a * t + math.pi * a * a
    return PadShape("sphere_segment", s, s.reach, H, a, area,
                    dict(sphere_radius=R, diameter=2 * a, thickness=t, cap_height=hc))


def flat_disc(diameter: float, thickness: float, reach: float | None = None) -> PadShape:
    """A flat circular footing: solid cylinder of ``diameter`` and ``thickness``, bottom
    face at the lowest point; ``reach`` default: the thickness (pivot on the top face)."""
    _finite_pos("flat_disc", diameter=diameter, thickness=thickness)
    a, t = 0.5 * float(diameter), float(thickness)
    s = _profile_shape(SHAPE_FLAT_DISC, [(0.0, 0.0), (a, 0.0), (a, t), (0.0, t)], False, 0.0,
                       _reach("flat_disc", reach, t), t, a)
    return PadShape("flat_disc", s, s.reach, t, a, 2.0 * math.pi * a * (a + t), dict(diameter=2 * a, thickness=t))


def cylinder(diameter: float, length: float, reach: float | None = None) -> PadShape:
    """A solid cylinder (flat end down) of ``diameter`` and ``length`` along the axis;
    ``reach`` default: half the length (pivot at the centre of mass)."""
    _finite_pos("cylinder", diameter=diameter, length=length)
    a, L = 0.5 * float(diameter), float(length)
    s = _profile_shape(SHAPE_CYLINDER, [(0.0, 0.0), (a, 0.0), (a, L), (0.0, L)], False, 0.0,
                       _reach("cylinder", reach, 0.5 * L), L, a)
    return PadShape("cylinder", s, s.reach, L, a, 2.0 * math.pi * a * (a + L), dict(diameter=2 * a, length=L))


def sphere(radius: float, reach: float | None = None) -> PadShape:
    """A solid sphere; ``reach`` default: the radius (pivot at the centre)."""
    _finite_pos("sphere", radius=radius)
    R = float(radius)
    s = _profile_shape(SHAPE_SPHERE, [(0.0, 0.0), (0.0, 2.0 * R)], True, R, _reach("sphere", reach, R), 2.0 * R, R)
    s.bound = R
    return PadShape("sphere", s, s.reach, 2.0 * R, R, 4.0 * math.pi * R * R, dict(radius=R))


def cone(diameter: float, height: float, reach: float | None = None) -> PadShape:
    """A solid right circular cone, apex down (a penetrometer tip), base of ``diameter``
    on top, ``height`` along the axis; ``reach`` default: 3/4 of the height (the centre
    of mass above the apex)."""
    _finite_pos("cone", diameter=diameter, height=height)
    a, H = 0.5 * float(diameter), float(height)
    s = _profile_shape(SHAPE_CONE, [(0.0, 0.0), (a, H), (0.0, H)], False, 0.0, _reach("cone", reach, 0.75 * H), H, a)
    area = math.pi * a * math.hypot(a, H) + math.pi * a * a
    return PadShape("cone", s, s.reach, H, a, area, dict(diameter=2 * a, height=H))


@wp.kernel
def _mesh_sdf_sample_kernel(mesh: wp.uint64, lo: wp.vec3, cell: float, dims: wp.vec3i, max_dist: float,
                            out: wp.array(dtype=float)):
    i, j, k = wp.tid()
    p = lo + cell * wp.vec3(float(i), float(j), float(k))
    q = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist)
    d = max_dist
    if q.result:
        cp = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
        d = q.sign * wp.length(p - cp)
    out[(i * dims[1] + j) * dims[2] + k] = d


def mesh_shape(mesh: Any, cell: float | None = None, reach: float | None = None, margin: float | None = None) -> PadShape:
    """A closed triangle mesh (a ``trimesh.Trimesh``, a file name trimesh can load, or a
    ``(vertices, faces)`` pair), given in the body frame with z along the body's axis
    (the axis is the line x = y = 0), m. The mesh is moved along z so that its lowest
    point is the body's lowest point. Its signed distance is sampled on a grid of
    spacing ``cell`` (default: largest extent / 48) reaching ``margin`` beyond the mesh
    (m, default: 3 cells + a tenth of the largest extent; a collider needs at least the
    largest particle radius) and interpolated trilinearly (Warp's winding-number sign:
    robust to small defects); beyond the sampled box the distance to the box is added
    (an upper bound). ``reach`` default: the centre of mass height (pivot at the centre
    of mass).
    """
    import trimesh

    if isinstance(mesh, (str, bytes)) or hasattr(mesh, "__fspath__"):
        tm = trimesh.load(mesh, force="mesh")
    elif isinstance(mesh, trimesh.Trimesh):
        tm = mesh.copy()
    else:
        v, f = mesh
        tm = trimesh.Trimesh(vertices=np.asarray(v, dtype=np.float64), faces=np.asarray(f, dtype=np.int64))
    if len(tm.faces) < 4 or not tm.is_watertight:
        raise ValueError(f"mesh_shape.mesh: {len(tm.faces)} faces, watertight = {tm.is_watertight} "
                         "(allowed: a closed triangle mesh)")
    v = np.asarray(tm.vertices, dtype=np.float64).copy()
    v[:, 2] -= v[:, 2].min()
    tm = trimesh.Trimesh(vertices=v, faces=np.asarray(tm.faces), process=False)
    if tm.volume < 0.0:
        tm.invert()
    lo, hi = v.min(axis=0), v.max(axis=0)
    ext = float(np.max(hi - lo))
    if cell is None:
        cell = ext / 48.0
    if not (math.isfinite(cell) and 0.0 < cell <= ext):
        raise _bad("mesh_shape.cell", cell, f"0 < cell <= {ext:.4g} m (the mesh's largest extent)")
    if margin is None:
        margin = 3.0 * cell + 0.1 * ext
    if not (math.isfinite(margin) and cell <= margin <= 10.0 * ext):
        raise _bad("mesh_shape.margin", margin, f"{cell:.4g} <= margin <= {10 * ext:.4g} m")
    m = int(math.ceil(margin / cell))
    glo = lo - m * cell
    dims = np.ceil((hi - lo) / cell - 1e-9).astype(np.int64) + 2 * m + 1
    if int(np.prod(dims)) > 64**3 * 8:
        raise _bad("mesh_shape.cell", cell, f">= {ext / 120:.4g} m (at most ~2 M samples)")
    wm = wp.Mesh(points=wp.array(v.astype(np.float32), dtype=wp.vec3, device="cpu"),
                 indices=wp.array(np.asarray(tm.faces, dtype=np.int32).ravel(), dtype=wp.int32, device="cpu"),
                 support_winding_number=True)
    out = wp.zeros(int(np.prod(dims)), dtype=float, device="cpu")
    max_dist = float(np.linalg.norm(dims * cell)) + ext
    wp.launch(_mesh_sdf_sample_kernel, dim=tuple(int(d) for d in dims), device="cpu",
              inputs=[wm.id, wp.vec3(*glo.tolist()), float(cell), wp.vec3i(*dims.tolist()), max_dist, out])
    sdf = out.numpy().reshape(tuple(int(d) for d in dims))
    s = ContactShape()
    s.kind = SHAPE_MESH
    s.n_vert = 0
    s.arc = 0
    s.radius = 0.0
    s.v0 = s.v1 = s.v2 = s.v3 = wp.vec2(0.0, 0.0)
    com = np.asarray(tm.center_mass, dtype=np.float64)
    s.reach = _reach("mesh_shape", reach, float(com[2]))
    c = 0.5 * (lo + hi)
    s.centre = wp.vec3(*c.tolist())
    s.bound = float(0.5 * np.linalg.norm(hi - lo))
    s.sdf_offset = 0
    s.sdf_dims = wp.vec3i(*dims.tolist())
    s.sdf_lo = wp.vec3(*glo.tolist())
    s.sdf_cell = float(cell)
    half_width = float(np.max(np.hypot(v[:, 0], v[:, 1])))
    return PadShape("mesh", s, s.reach, float(hi[2]), half_width, float(tm.area),
                    dict(cell=float(cell), margin=float(m * cell), faces=int(len(tm.faces))), sdf)


def as_shape(g: Any) -> PadShape:
    """A :class:`PadShape` from a PadShape or from a footpad geometry record with the
    fields ``shape`` (0 sphere segment, 1 flat disc), ``sphere_radius``, ``half_width``,
    ``thickness`` and ``reach`` (the grid collider's ``PadGeom``)."""
    if isinstance(g, PadShape):
        return g
    try:
        kind, R, a, t, reach = int(g.shape), float(g.sphere_radius), float(g.half_width), float(g.thickness), \
            float(g.reach)
    except AttributeError as e:
        raise ValueError(f"as_shape: {type(g).__name__} (allowed: a PadShape or a footpad geometry record)") from e
    if kind == SHAPE_SPHERE_SEGMENT:
        return sphere_segment(R, 2.0 * a, t, reach)
    if kind == SHAPE_FLAT_DISC:
        return flat_disc(2.0 * a, t, reach)
    raise _bad("as_shape.shape", kind, "0 (sphere segment) | 1 (flat disc)")


def axis_frame(axis: Sequence[float]) -> np.ndarray:
    """Body-to-world rotation (3x3) whose third column is the unit ``axis``: the smallest
    rotation taking e_z to it (identity for e_z)."""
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


# ---------------------------------------------------------------------------------------
# signed distance (device functions)
# ---------------------------------------------------------------------------------------
@wp.func
def _vert(s: ContactShape, k: int):
    if k == 0:
        return s.v0
    if k == 1:
        return s.v1
    if k == 2:
        return s.v2
    return s.v3


@wp.func
def _cross2(a: wp.vec2, b: wp.vec2):
    return a[0] * b[1] - a[1] * b[0]


@wp.func
def _profile_sdf(p: wp.vec2, s: ContactShape):
    """Signed distance (m) of ``p = (r, z)``, r >= 0, to the meridian profile, and the
    outward unit normal in the (r, z) plane."""
    inside = int(1)
    best = float(3.0e38)
    q_best = p
    n_best = wp.vec2(0.0, -1.0)
    k0 = int(0)
    if s.arc == 1:
        c = wp.vec2(0.0, s.radius)
        u = p - c
        lu = wp.length(u)
        if lu > s.radius:
            inside = 0
        e = s.v1 - c
        th = wp.atan2(u[0], -u[1])
        th1 = wp.atan2(e[0], -e[1])
        q = s.v1
        nq = e / s.radius
        if th <= th1 and lu > 1.0e-12:
            nq = u / lu
            q = c + s.radius * nq
        d = wp.length(p - q)
        if d < best:
            best = d
            q_best = q
            n_best = nq
        k0 = 1
    for k in range(k0, s.n_vert - 1):
        a = _vert(s, k)
        b = _vert(s, k + 1)
        ab = b - a
        l2 = wp.dot(ab, ab)
        t = float(0.0)
        if l2 > 0.0:
            t = wp.clamp(wp.dot(p - a, ab) / l2, 0.0, 1.0)
        q = a + t * ab
        if _cross2(ab, p - a) < 0.0:
            inside = 0
        nq = wp.vec2(1.0, 0.0)
        if l2 > 0.0:
            nq = wp.vec2(ab[1], -ab[0]) / wp.sqrt(l2)
        d = wp.length(p - q)
        if d < best:
            best = d
            q_best = q
            n_best = nq
    n = n_best
    if best > 1.0e-9:
        if inside == 1:
            n = (q_best - p) / best
        else:
            n = (p - q_best) / best
    if inside == 1:
        return -best, n
    return best, n


@wp.func
def _sdf_at(vals: wp.array(dtype=float), s: ContactShape, i: int, j: int, k: int):
    return vals[s.sdf_offset + (i * s.sdf_dims[1] + j) * s.sdf_dims[2] + k]


@wp.func
def _mesh_sdf(pl: wp.vec3, s: ContactShape, vals: wp.array(dtype=float)):
    """Trilinear signed distance of the sampled field and the normalised gradient of the
    interpolant; outside the sampled box the distance to the box is added."""
    u = (pl - s.sdf_lo) / s.sdf_cell
    nx = s.sdf_dims[0]
    ny = s.sdf_dims[1]
    nz = s.sdf_dims[2]
    uc = wp.vec3(wp.clamp(u[0], 0.0, float(nx - 1)), wp.clamp(u[1], 0.0, float(ny - 1)),
                 wp.clamp(u[2], 0.0, float(nz - 1)))
    out = wp.length(u - uc) * s.sdf_cell
    i = wp.min(int(wp.floor(uc[0])), nx - 2)
    j = wp.min(int(wp.floor(uc[1])), ny - 2)
    k = wp.min(int(wp.floor(uc[2])), nz - 2)
    fx = uc[0] - float(i)
    fy = uc[1] - float(j)
    fz = uc[2] - float(k)
    c000 = _sdf_at(vals, s, i, j, k)
    c100 = _sdf_at(vals, s, i + 1, j, k)
    c010 = _sdf_at(vals, s, i, j + 1, k)
    c110 = _sdf_at(vals, s, i + 1, j + 1, k)
    c001 = _sdf_at(vals, s, i, j, k + 1)
    c101 = _sdf_at(vals, s, i + 1, j, k + 1)
    c011 = _sdf_at(vals, s, i, j + 1, k + 1)
    c111 = _sdf_at(vals, s, i + 1, j + 1, k + 1)
    c00 = c000 + fx * (c100 - c000)
    c10 = c010 + fx * (c110 - c010)
    c01 = c001 + fx * (c101 - c001)
    c11 = c011 + fx * (c111 - c011)
    c0 = c00 + fy * (c10 - c00)
    c1 = c01 + fy * (c11 - c01)
    d = c0 + fz * (c1 - c0)
    gx = (1.0 - fy) * (1.0 - fz) * (c100 - c000) + fy * (1.0 - fz) * (c110 - c010) \
        + (1.0 - fy) * fz * (c101 - c001) + fy * fz * (c111 - c011)
    gy = (1.0 - fz) * (c10 - c00) + fz * (c11 - c01)
    gz = c1 - c0
    g = wp.vec3(gx, gy, gz)
    lg = wp.length(g)
    n = wp.vec3(0.0, 0.0, -1.0)
    if lg > 0.0:
        n = g / lg
    if out > 0.0:
        n = wp.normalize(u - uc)
    return d + out, n


@wp.func
def shape_sdf(pl: wp.vec3, s: ContactShape, vals: wp.array(dtype=float)):
    """Signed distance (m, negative inside) of the body-frame point ``pl`` to the shape
    and the outward unit normal (body frame) of the nearest surface."""
    if s.kind == SHAPE_MESH:
        return _mesh_sdf(pl, s, vals)
    r = wp.sqrt(pl[0] * pl[0] + pl[1] * pl[1])
    er = wp.vec3(1.0, 0.0, 0.0)
    if r > 1.0e-12:
        er = wp.vec3(pl[0] / r, pl[1] / r, 0.0)
    d, n2 = _profile_sdf(wp.vec2(r, pl[2]), s)
    return d, n2[0] * er + wp.vec3(0.0, 0.0, n2[1])


@wp.func
def _body_point(x: wp.vec3, pivot: wp.vec3, R: wp.mat33, s: ContactShape):
    """World point -> body frame (origin at the lowest point, z along the axis)."""
    axis = wp.vec3(R[0, 2], R[1, 2], R[2, 2])
    b = pivot - s.reach * axis
    return wp.transpose(R) * (x - b)


@wp.kernel
def _sdf_eval_kernel(x: wp.array(dtype=wp.vec3), pivot: wp.vec3, R: wp.mat33, shapes: wp.array(dtype=ContactShape),
                     vals: wp.array(dtype=float), d: wp.array(dtype=float), n: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    s = shapes[0]
    phi, nl = shape_sdf(_body_point(x[i], pivot, R, s), s, vals)
    d[i] = phi
    n[i] = R * nl


def evaluate_sdf(shape: PadShape, points: Any, pivot: Sequence[float] = (0.0, 0.0, 0.0),
                 axis: Sequence[float] = (0.0, 0.0, 1.0), device: Any = "cpu") -> tuple[np.ndarray, np.ndarray]:
    """Signed distances (m) and outward normals of world ``points`` (N, 3) to ``shape``
    with its pivot at ``pivot`` and its axis ``axis``; host helper (one kernel launch)."""
    shape = as_shape(shape)
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    x = wp.array(pts, dtype=wp.vec3, device=device)
    d = wp.zeros(len(pts), dtype=float, device=device)
    n = wp.zeros(len(pts), dtype=wp.vec3, device=device)
    vals = wp.array(shape.sdf.ravel() if shape.sdf is not None else np.zeros(1, np.float32), dtype=float,
                    device=device)
    R = axis_frame(axis)
    wp.launch(_sdf_eval_kernel, dim=len(pts), device=device,
              inputs=[x, wp.vec3(*np.asarray(pivot, dtype=np.float64).tolist()), wp.mat33(*R.ravel().tolist()),
                      wp.array([shape.struct], dtype=ContactShape, device=device), vals, d, n])
    return d.numpy().astype(np.float64), n.numpy().astype(np.float64)


# ---------------------------------------------------------------------------------------
# contact kernels
# ---------------------------------------------------------------------------------------
@wp.func
def _gap(x: wp.vec3, r_p: float, pivot: wp.vec3, R: wp.mat33, s: ContactShape, vals: wp.array(dtype=float)):
    """Gap (m) of a particle ball of radius ``r_p`` at ``x``, the world normal and the
    signed distance of its centre (a large gap outside the bounding sphere)."""
    pl = _body_point(x, pivot, R, s)
    if wp.length(pl - s.centre) > s.bound + r_p:
        return float(1.0e30), wp.vec3(0.0, 0.0, 1.0), float(1.0e30)
    phi, nl = shape_sdf(pl, s, vals)
    return phi - r_p, R * nl, phi


@wp.kernel
def _pads_begin_kernel(pad_x: wp.array(dtype=wp.vec3), pad_v: wp.array(dtype=wp.vec3), half_dt: float,
                       pivot: wp.array(dtype=wp.vec3), impulse: wp.array(dtype=wp.vec3),
                       contact_mass: wp.array(dtype=float), stiffness: wp.array(dtype=wp.mat33),
                       count: wp.array(dtype=wp.int32)):
    q = wp.tid()
    pivot[q] = pad_x[q] + half_dt * pad_v[q]
    impulse[q] = wp.vec3(0.0)
    contact_mass[q] = 0.0
    stiffness[q] = wp.mat33(0.0)
    count[q] = 0


@wp.kernel
def _detect_kernel(x: wp.array(dtype=wp.vec3), mass: wp.array(dtype=float), volume0: wp.array(dtype=float),
                   mat_id: wp.array(dtype=wp.int32), k_per_m: wp.array(dtype=float), n_pads: int,
                   pivot: wp.array(dtype=wp.vec3), frame: wp.array(dtype=wp.mat33),
                   shapes: wp.array(dtype=ContactShape), vals: wp.array(dtype=float), origin: wp.vec3,
                   inv_h: float, dims: wp.vec3i, grid_vel: wp.array3d(dtype=wp.vec3), capacity: int,
                   contact_mass: wp.array(dtype=float), stiffness: wp.array(dtype=wp.mat33),
                   count: wp.array(dtype=wp.int32), c_index: wp.array(dtype=wp.int32),
                   c_normal: wp.array(dtype=wp.vec3), c_gap: wp.array(dtype=float), c_vel: wp.array(dtype=wp.vec3),
                   c_point: wp.array(dtype=wp.vec3)):
    """Pass 1: every particle against every pad. A particle in contact gets a slot in
    the pad's contact list (particle index, normal, gap, its trial velocity
    ``Σ_i w_ip v_i`` from the grid after ``grid_update``, the nearest pad-surface point);
    per pad the particle mass in contact and the stiffness ``Σ k n nᵀ``."""
    p = wp.tid()
    xp = x[p]
    dp = wp.pow(volume0[p], 1.0 / 3.0)
    for q in range(n_pads):
        g, n, phi = _gap(xp, 0.5 * dp, pivot[q], frame[q], shapes[q], vals)
        if g < 0.0:
            k = k_per_m[mat_id[p]] * dp
            wp.atomic_add(contact_mass, q, mass[p])
            wp.atomic_add(stiffness, q, k * wp.outer(n, n))
            slot = wp.atomic_add(count, q, 1)
            if slot < capacity:
                base, fx, W = stencil(xp, origin, inv_h, dims)
                vt = wp.vec3(0.0)
                for i in range(3):
                    for j in range(3):
                        for kk in range(3):
                            vt += (W[0, i] * W[1, j] * W[2, kk]) * grid_vel[base[0] + i, base[1] + j, base[2] + kk]
                c = q * capacity + slot
                c_index[c] = p
                c_normal[c] = n
                c_gap[c] = g
                c_vel[c] = vt
                c_point[c] = xp - phi * n


@wp.kernel
def _pads_scale_kernel(stiffness: wp.array(dtype=wp.mat33), contact_mass: wp.array(dtype=float),
                       pad_mass: wp.array(dtype=float), dt: float, omega_dt_max: float,
                       friction_share: wp.array(dtype=float), k_scale: wp.array(dtype=float),
                       omega_dt: wp.array(dtype=float), omega_dt_run_max: wp.array(dtype=float)):
    """Per pad: the friction regularisation ``β = M/(M + m_c)``, the pad–soil frequency
    ``ω dt = sqrt(λ_max(Σ k n nᵀ)/M) dt`` and the stiffness factor that keeps it below
    ``omega_dt_max`` (when > 0)."""
    q = wp.tid()
    M = pad_mass[q]
    friction_share[q] = M / (M + contact_mass[q])
    K = stiffness[q]
    Q, ev = wp.eig3(K)
    lam = wp.max(wp.max(ev[0], ev[1]), wp.max(ev[2], 0.0))
    w = wp.sqrt(lam / M) * dt
    s = float(1.0)
    if omega_dt_max > 0.0 and w > omega_dt_max:
        s = (omega_dt_max / w) * (omega_dt_max / w)
    k_scale[q] = s
    omega_dt[q] = w
    omega_dt_run_max[q] = wp.max(omega_dt_run_max[q], w)


@wp.kernel
def _contact_kernel(x: wp.array(dtype=wp.vec3), mass: wp.array(dtype=float), volume0: wp.array(dtype=float),
                    mat_id: wp.array(dtype=wp.int32), k_per_m: wp.array(dtype=float), pad_v: wp.array(dtype=wp.vec3),
                    zeta: float, mu: float, dt: float, friction_share: wp.array(dtype=float),
                    k_scale: wp.array(dtype=float), origin: wp.vec3, inv_h: float, dims: wp.vec3i,
                    grid_mass: wp.array3d(dtype=float), grid_vel: wp.array3d(dtype=wp.vec3), capacity: int,
                    count: wp.array(dtype=wp.int32), c_index: wp.array(dtype=wp.int32),
                    c_normal: wp.array(dtype=wp.vec3), c_gap: wp.array(dtype=float), c_vel: wp.array(dtype=wp.vec3),
                    impulse: wp.array(dtype=wp.vec3), c_impulse: wp.array(dtype=wp.vec3)):
    """Pass 2 (phase ``apply_contacts``), one thread per contact slot: the penalty force
    of the particle, its impulse spread to its nodes as velocity increments
    ``w J / m_i`` and summed per pad (impulse on the soil)."""
    q, slot = wp.tid()
    c = q * capacity + slot
    if slot >= wp.min(count[q], capacity):
        c_impulse[c] = wp.vec3(0.0)
        return
    p = c_index[c]
    n = c_normal[c]
    g = c_gap[c]
    m = mass[p]
    dp = wp.pow(volume0[p], 1.0 / 3.0)
    k = k_per_m[mat_id[p]] * dp * k_scale[q]
    vr = c_vel[c] - pad_v[q]
    vn = wp.dot(vr, n)
    fn = -k * g - 2.0 * zeta * wp.sqrt(k * m) * vn
    if fn <= 0.0:
        c_impulse[c] = wp.vec3(0.0)
        return
    f = fn * n
    vt = vr - vn * n
    lt = wp.length(vt)
    if lt > 0.0 and mu > 0.0:
        ft = wp.min(mu * fn, friction_share[q] * m * lt / dt)
        f = f - (ft / lt) * vt
    J = dt * f
    c_impulse[c] = J
    wp.atomic_add(impulse, q, J)
    base, fx, W = stencil(x[p], origin, inv_h, dims)
    for i in range(3):
        for j in range(3):
            for kk in range(3):
                w = W[0, i] * W[1, j] * W[2, kk]
                ii = base[0] + i
                jj = base[1] + j
                ll = base[2] + kk
                mi = grid_mass[ii, jj, ll]
                if w > 0.0 and mi > 0.0:
                    wp.atomic_add(grid_vel, ii, jj, ll, (w / mi) * J)


@wp.kernel
def _pads_end_kernel(impulse: wp.array(dtype=wp.vec3), inv_dt: float, force: wp.array(dtype=wp.vec3)):
    q = wp.tid()
    force[q] = -inv_dt * impulse[q]


class ParticlePadContact:
    """Rigid bodies (footpads) in penalty contact with the soil particles (implements the
    ``GridContact`` protocol; see the module text for the method).

    ``lander``: provides (device arrays, MPM frame) ``pad_positions()`` (pivots, vec3 of
    n pads, m), ``pad_velocities()`` (m/s), ``advance(dt, pad_forces)`` over one MPM
    step with the soil's forces on the pads held constant (N, vec3 array) and
    ``pad_masses`` (float array, kg) — :class:`regolith_sim.coupling.free_pad.FreePad` and
    the coupled lander adapter do (their ``save``/``restore`` are not used).
    ``shapes``: one :class:`PadShape` per pad (or a grid-collider ``PadGeom``, see
    :func:`as_shape`); ``axes`` (n, 3): pad axes (unit, up, fixed); ``model``: the
    :class:`~regolith_sim.mpm.MPMModel` (its materials give E per particle);
    ``friction``: Coulomb coefficient δ >= 0; ``stiffness_scale`` α > 0 (k = α E d_p per
    particle); ``damping_ratio`` ζ in [0, 1] (of critical on the particle mass);
    ``midstep``: the pad enters the gap at its predicted mid-step pivot (default True;
    False: at its start-of-step pivot); ``omega_dt_max``: cap of the pad–soil ``ω dt``
    (None, the default: no cap; a value in (0, 2]: the pad's stiffness is scaled down for
    a step where ``ω dt`` would exceed it); ``particle_spacing``: m, the smallest
    particle spacing expected (default h/2), sizes the contact lists; ``max_contacts``:
    their size per pad (default ``8 A / spacing² + 256``, A the shape's surface area);
    ``advance_lander``: advance the lander at the end of :meth:`apply` (default True;
    False: only compute ``force``, for a caller that advances the lander itself, e.g.
    once for the pads of several soil blocks).

    After :meth:`apply` (device arrays of n pads): ``force`` (vec3, N) the soil's force on
    each pad, held over the step; ``impulse`` (vec3, N s) the impulse of each pad on the
    soil (``-force · dt``); ``contact_mass`` (kg) particle mass in contact;
    ``stiffness`` (mat33, N/m) ``Σ k n nᵀ`` of the contact; ``contact_count`` (int32)
    particles in contact (gap < 0); ``omega_dt`` the pad–soil ``sqrt(λ_max/M) dt`` of the
    step (before the cap) and
    ``omega_dt_max_seen`` its running maximum; ``k_scale`` the stiffness factor applied
    (1 unless capped); ``pad_x0`` (vec3, m) the pivots the contact used. Host values:
    ``last_dt`` (s), ``wall_s`` (s of wall time spent in :meth:`apply`), ``n``, ``h``,
    ``geoms`` (the shapes), ``axes_np``.
    """

    def __init__(self, lander, shapes: Sequence[Any], axes: Any, model, friction: float = 0.5,
                 stiffness_scale: float = 1.0, damping_ratio: float = 0.2, midstep: bool = True,
                 omega_dt_max: float | None = None, particle_spacing: float | None = None,
                 max_contacts: int | None = None, advance_lander: bool = True):
        self.lander = lander
        self.advance_lander = bool(advance_lander)
        self.model = model
        self.device = model.device
        shapes = [as_shape(s) for s in shapes]
        self.n = len(shapes)
        if self.n < 1:
            raise ValueError("ParticlePadContact.shapes: no pads (allowed: at least one shape)")
        ax = np.asarray(axes, dtype=np.float64).reshape(-1, 3)
        if ax.shape[0] != self.n:
            raise ValueError(f"ParticlePadContact.axes: {ax.shape[0]} axes for {self.n} pads (allowed: one per pad)")
        nrm = np.linalg.norm(ax, axis=1)
        if not np.all(np.isfinite(nrm) & (nrm > 0.0)):
            raise ValueError("ParticlePadContact.axes: zero or non-finite axis (allowed: non-zero vectors)")
        ax = ax / nrm[:, None]
        if not (math.isfinite(friction) and friction >= 0.0):
            raise _bad("ParticlePadContact.friction", friction, ">= 0")
        if not (math.isfinite(stiffness_scale) and stiffness_scale > 0.0):
            raise _bad("ParticlePadContact.stiffness_scale", stiffness_scale, "> 0")
        if not (math.isfinite(damping_ratio) and 0.0 <= damping_ratio <= 1.0):
            raise _bad("ParticlePadContact.damping_ratio", damping_ratio, "0 <= zeta <= 1")
        if omega_dt_max is not None and not (math.isfinite(omega_dt_max) and 0.0 < omega_dt_max <= 2.0):
            raise _bad("ParticlePadContact.omega_dt_max", omega_dt_max, "None or 0 < omega_dt_max <= 2")
        h = float(model.h)
        dp = 0.5 * h if particle_spacing is None else float(particle_spacing)
        if not (math.isfinite(dp) and 0.0 < dp <= 2.0 * h):
            raise _bad("ParticlePadContact.particle_spacing", particle_spacing, f"0 < spacing <= 2 h = {2 * h} m")
        if max_contacts is None:
            cap = int(math.ceil(max(8.0 * s.area / dp**2 for s in shapes))) + 256
        else:
            cap = int(max_contacts)
            if cap < 1:
                raise _bad("ParticlePadContact.max_contacts", max_contacts, ">= 1")
        for i, s in enumerate(shapes):
            if s.sdf is not None and s.params["margin"] < 0.5 * h:
                raise _bad(f"ParticlePadContact.shapes[{i}].margin", s.params["margin"],
                           f">= h/2 = {0.5 * h} m, the largest particle radius (mesh_shape(..., margin=...))")
        self.h = h
        self.friction = float(friction)
        self.stiffness_scale = float(stiffness_scale)
        self.damping_ratio = float(damping_ratio)
        self.midstep = bool(midstep)
        self.omega_dt_limit = 0.0 if omega_dt_max is None else float(omega_dt_max)
        self.capacity = cap
        self.geoms = shapes
        self.axes_np = ax
        self.frames_np = [axis_frame(a) for a in ax]
        d = self.device
        # mesh fields in one flat array, each shape at its offset
        parts, off, structs = [], 0, []
        for s in shapes:
            st = _copy_shape(s.struct)
            if s.sdf is not None:
                st.sdf_offset = off
                parts.append(np.asarray(s.sdf, dtype=np.float32).ravel())
                off += parts[-1].size
            structs.append(st)
        self.sdf_values = wp.array(np.concatenate(parts) if parts else np.zeros(1, np.float32), dtype=float, device=d)
        self.shapes = wp.array(structs, dtype=ContactShape, device=d)
        self.frame = wp.array(np.stack(self.frames_np).astype(np.float32), dtype=wp.mat33, device=d)
        self.k_per_m = wp.array([self.stiffness_scale * float(m.youngs_modulus_pa) for m in model.materials],
                                dtype=float, device=d)
        n = self.n
        self.pad_x0 = wp.zeros(n, dtype=wp.vec3, device=d)
        self.impulse = wp.zeros(n, dtype=wp.vec3, device=d)
        self.force = wp.zeros(n, dtype=wp.vec3, device=d)
        self.contact_mass = wp.zeros(n, dtype=float, device=d)
        self.stiffness = wp.zeros(n, dtype=wp.mat33, device=d)
        self.contact_count = wp.zeros(n, dtype=wp.int32, device=d)
        self.friction_share = wp.zeros(n, dtype=float, device=d)
        self.k_scale = wp.ones(n, dtype=float, device=d)
        self.omega_dt = wp.zeros(n, dtype=float, device=d)
        self.omega_dt_max_seen = wp.zeros(n, dtype=float, device=d)
        self.c_index = wp.zeros(n * cap, dtype=wp.int32, device=d)
        self.c_normal = wp.zeros(n * cap, dtype=wp.vec3, device=d)
        self.c_gap = wp.zeros(n * cap, dtype=float, device=d)
        self.c_vel = wp.zeros(n * cap, dtype=wp.vec3, device=d)
        self.c_point = wp.zeros(n * cap, dtype=wp.vec3, device=d)
        self.c_impulse = wp.zeros(n * cap, dtype=wp.vec3, device=d)
        self.last_dt = 0.0
        self.wall_s = 0.0

    # ------------------------------------------------------------------ the step
    def apply(self, solver, dt: float) -> None:
        """Phase ``apply_contacts``: penalty forces of the particles of
        ``solver.current_state`` against every pad, their impulses added to the node
        velocities, then (``advance_lander``) the lander advanced over ``dt`` with
        ``force`` held. Device work only, apart from what the lander's own integration
        needs."""
        t0 = time.perf_counter()
        try:
            self._apply(solver, float(dt))
        finally:
            self.wall_s += time.perf_counter() - t0

    def _apply(self, solver, dt: float) -> None:
        st = solver.current_state
        if st is None:
            raise RuntimeError("ParticlePadContact.apply: the solver has no current_state (call it from MPMSolver.step)")
        m, L, d, n = solver.model, self.lander, self.device, self.n
        self.last_dt = dt
        px, pv = L.pad_positions(), L.pad_velocities()
        half = 0.5 * dt if self.midstep else 0.0
        wp.launch(_pads_begin_kernel, dim=n, device=d,
                  inputs=[px, pv, half, self.pad_x0, self.impulse, self.contact_mass, self.stiffness,
                          self.contact_count])
        g = solver.grid
        cap = self.capacity
        wp.launch(_detect_kernel, dim=st.n, device=d,
                  inputs=[st.x, st.mass, st.volume0, st.mat_id, self.k_per_m, n, self.pad_x0, self.frame,
                          self.shapes, self.sdf_values, m.origin, m.inv_h, m.grid_dims, g.vel, cap,
                          self.contact_mass, self.stiffness, self.contact_count, self.c_index, self.c_normal,
                          self.c_gap, self.c_vel, self.c_point])
        wp.launch(_pads_scale_kernel, dim=n, device=d,
                  inputs=[self.stiffness, self.contact_mass, L.pad_masses, dt, self.omega_dt_limit,
                          self.friction_share, self.k_scale, self.omega_dt, self.omega_dt_max_seen])
        wp.launch(_contact_kernel, dim=(n, cap), device=d,
                  inputs=[st.x, st.mass, st.volume0, st.mat_id, self.k_per_m, pv, self.damping_ratio, self.friction,
                          dt, self.friction_share, self.k_scale, m.origin, m.inv_h, m.grid_dims, g.mass, g.vel, cap,
                          self.contact_count, self.c_index, self.c_normal, self.c_gap, self.c_vel, self.impulse,
                          self.c_impulse])
        wp.launch(_pads_end_kernel, dim=n, device=d, inputs=[self.impulse, 1.0 / dt, self.force])
        if self.advance_lander:
            L.advance(dt, self.force)

    # ------------------------------------------------------------------ host-side views
    def node_forces(self, dt: float | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per pad ``(x, f)``: the contact points of the last step on the pad surface
        (m, (k, 3), nearest surface point of each particle in contact) and the force of
        each on the pad (N, (k, 3)), float64; they add up to ``force``. Host reads; call
        at output times only."""
        dt = float(dt if dt is not None else self.last_dt)
        if not dt > 0.0:
            raise ValueError(f"node_forces: dt = {dt} (allowed: > 0 s; step the solver first)")
        cnt = self.contact_count.numpy().astype(np.int64)
        bx = self.c_point.numpy().astype(np.float64).reshape(self.n, self.capacity, 3)
        bj = self.c_impulse.numpy().astype(np.float64).reshape(self.n, self.capacity, 3)
        out = []
        for q in range(self.n):
            k = int(min(cnt[q], self.capacity))
            if cnt[q] > self.capacity:
                log.warning("ParticlePadContact: %d particles in contact with pad %d, %d taken (raise max_contacts)",
                            cnt[q], q, self.capacity)
            sel = np.any(bj[q, :k] != 0.0, axis=1)
            out.append((bx[q, :k][sel], -bj[q, :k][sel] / dt))
        return out

    def overflow(self) -> int:
        """Particles in contact beyond the contact list's capacity in the last step (they
        exerted no force; 0 when all fitted). Host read."""
        return int(np.maximum(self.contact_count.numpy().astype(np.int64) - self.capacity, 0).sum())

    def omega_dt_np(self) -> np.ndarray:
        """The pad–soil ``ω dt`` of the last step per pad (host read)."""
        return self.omega_dt.numpy().astype(np.float64)
