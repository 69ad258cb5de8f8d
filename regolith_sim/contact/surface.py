"""Rigid ground of any shape for the footpad contact: a height field and rigid bodies
(boulders) on the device, their signed distance and local outward normal.

The ground lives in the simulation (slope) frame. :class:`SurfaceParams` is one of

* ``kind = SURFACE_PLANE`` (0): the per-leg plane ``z = plane_height`` of
  :mod:`regolith_sim.contact.rigid_ground` (the lander kernel keeps its plane arithmetic);
* ``kind = SURFACE_FIELD`` (1): the union of a ground (``ground``: none, the plane
  ``z = plane_z``, or a height field) and ``n_bodies`` rigid bodies.

**Height field.** Heights ``h[i, j]`` (m) at the nodes ``x = origin_x + i dx``,
``y = origin_y + j dy`` (``i < nx`` along x, ``j < ny`` along y; flat index ``i ny + j``).
Between nodes the surface is the bicubic Catmull-Rom interpolant (it passes through the
nodes, reproduces planes, and is C1: its normal, taken from its own gradient, is
continuous and consistent with the heights, so the contact force stays the gradient of
the contact energy even over a kink of the map, which it rounds over one cell). Beyond
the map the border nodes continue. The signed distance of a point ``p`` is that to the
tangent plane at the surface point found by two projections: the surface point below
``p`` gives the normal ``n0`` and the foot ``q = p - d0 n0``; the surface point ``s`` below
``q`` and its normal ``n`` give ``d = (p - s) · n``. It is exact on planes (a flat or
uniformly sloped map) and second-order in the curvature elsewhere.

**Bodies** (:class:`SurfaceBody`): spheres (exact distance) and closed meshes through a
signed-distance field sampled on a grid in the frame (trilinear; the normal is the
normalised gradient of the interpolant; beyond the sampled box the distance to the box is
added, an upper bound).

**Free bodies** (:class:`FreeBody`, ``n_free`` of them, at most
:data:`MAX_FREE_BODIES`): loose boulders that the lander kernel moves, solid spheres or
closed meshes. The surface holds only their constants (mass, inertia, start centre of
mass; a mesh's signed-distance field in its body frame, in ``sdf`` like the fixed bodies',
and its contact points, the vertices of its convex hull, in ``free_points``); their
positions, attitudes and velocities are per-lander state of the kernel
(:mod:`regolith_sim.lander.free_body`), so they are no part of :func:`surface_distance` —
they rest on the surface like the pads do.

**Union.** The distance of the surface is the smallest of the ground's and the bodies';
the normal is the one of the nearest part. With ``ground_solid = 0`` (the coupled mode)
the ground exerts no force: the bodies alone push, and the union is only the reference
the pads' penetration is reported from (the soil's initial surface).

The footpad is a ball of radius ``pad_reach`` about its pivot (a pinned pad turns its
lowest point to the ground), so its penetration is ``pad_reach - d(pivot)``; on the plane
this is the plane law of :mod:`regolith_sim.contact.rigid_ground`.

Host side: :func:`make_surface_params` (arrays to the device), :func:`plane_surface`,
:func:`catmull_rom` (the interpolant on the host), :func:`sample_mesh_heights` and :func:`sample_mesh_sdf` (Warp mesh
ray and winding-number queries on the CPU), :func:`evaluate_surface` (distance and normal
of points, the kernel's own function) and :func:`advance_spheres` (free spheres on the
surface: the contact law with rolling friction, for loose rocks).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import warp as wp

from .friction import FrictionParams, friction_force
from .normal import NormalParams, normal_force

__all__ = [
    "SURFACE_PLANE", "SURFACE_FIELD", "GROUND_NONE", "GROUND_PLANE", "GROUND_HEIGHTS",
    "BODY_SPHERE", "BODY_SDF", "MAX_FREE_BODIES", "MAX_FREE_POINTS", "FREE_SPHERE", "FREE_MESH",
    "SurfaceBody", "FreeBody", "SurfaceParams", "BodySpec", "FreeBodySpec",
    "surface_distance", "heightfield_distance", "body_distance", "bodies_distance",
    "make_surface_params", "plane_surface", "catmull_rom", "sample_mesh_heights", "sample_mesh_sdf",
    "evaluate_surface", "advance_spheres",
]

SURFACE_PLANE = 0
SURFACE_FIELD = 1
GROUND_NONE = 0
GROUND_PLANE = 1
GROUND_HEIGHTS = 2
BODY_SPHERE = 0
BODY_SDF = 1

FAR = 1.0e30  # m, the distance of no surface
MAX_FREE_BODIES = 8  # free bodies of a surface (per lander of a batch, each its own state)
MAX_FREE_POINTS = 64  # contact points of a free mesh body (its convex hull's vertices, thinned)
FREE_SPHERE = 0
FREE_MESH = 1


wp.set_module_options({"enable_backward": False})  # never differentiated: no adjoint code


@wp.struct
class SurfaceBody:
    """A rigid body of the surface (m): a sphere of ``radius`` about ``centre``, or a
    signed-distance field at the nodes ``sdf_lo + sdf_cell (i, j, k)`` (``sdf_dims`` per
    axis, stored from ``sdf_offset`` of :attr:`SurfaceParams.sdf`, index ``(i ny + j) nz +
    k``) inside the bounding sphere ``centre``, ``radius``."""

    kind: int
    centre: wp.vec3
    radius: float
    sdf_offset: int
    sdf_dims: wp.vec3i
    sdf_lo: wp.vec3
    sdf_cell: float


@wp.struct
class FreeBody:
    """Constants of a free rigid body: ``kind`` (:data:`FREE_SPHERE` | :data:`FREE_MESH`),
    ``radius`` m (a sphere's; a mesh's bounding radius about its centre of mass), ``mass``
    kg, ``inertia`` kg m^2 (a sphere's ``2 m r^2 / 5``; a mesh's smallest principal
    moment), ``centre`` m its start centre of mass (touching the surface). A mesh also:
    ``inertia_body`` and its inverse (kg m^2 about the centre of mass, body axes = the
    frame's axes at the start), ``shape`` its signed-distance field in the body frame
    (kind ``BODY_SDF``, in :attr:`SurfaceParams.sdf`), ``pt_offset`` and ``n_pts`` its
    contact points (body frame, in :attr:`SurfaceParams.free_points`)."""

    kind: int
    radius: float
    mass: float
    inertia: float
    centre: wp.vec3
    inertia_body: wp.mat33
    inertia_body_inv: wp.mat33
    shape: SurfaceBody
    pt_offset: int
    n_pts: int


@wp.struct
class SurfaceParams:
    """The rigid ground of the lander kernel (see the module text)."""

    kind: int  # SURFACE_PLANE | SURFACE_FIELD
    ground: int  # GROUND_NONE | GROUND_PLANE | GROUND_HEIGHTS
    ground_solid: int  # 1: the ground pushes; 0: the bodies alone push, the ground is the reference of the penetration
    plane_z: float  # m, height of the ground plane (GROUND_PLANE)
    origin: wp.vec2  # m, x, y of node (0, 0)
    spacing: wp.vec2  # m, node spacing along x, y
    nx: int
    ny: int
    heights: wp.array(dtype=float)  # (nx ny,) m
    n_bodies: int
    bodies: wp.array(dtype=SurfaceBody)  # (max(n_bodies, 1),)
    sdf: wp.array(dtype=float)  # m, sampled distances of the SDF bodies, flat
    n_free: int  # free bodies (0..MAX_FREE_BODIES), not part of the distance
    free: wp.array(dtype=FreeBody)  # (max(n_free, 1),)
    free_points: wp.array(dtype=wp.vec3)  # m, contact points of the free meshes in their body frames, flat


# ----------------------------------------------------------------------------- device
@wp.func
def _cr_weights(t: float):
    """Catmull-Rom weights of the nodes -1, 0, 1, 2 at ``t`` in [0, 1] and their derivatives."""
    t2 = t * t
    t3 = t2 * t
    w = wp.vec4(0.5 * (-t3 + 2.0 * t2 - t), 0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
                0.5 * (-3.0 * t3 + 4.0 * t2 + t), 0.5 * (t3 - t2))
    dw = wp.vec4(0.5 * (-3.0 * t2 + 4.0 * t - 1.0), 0.5 * (9.0 * t2 - 10.0 * t),
                 0.5 * (-9.0 * t2 + 8.0 * t + 1.0), 0.5 * (3.0 * t2 - 2.0 * t))
    return w, dw


@wp.func
def _hf_sample(sf: SurfaceParams, x: float, y: float):
    """Bicubic (Catmull-Rom) height (m) at (x, y), clamped to the map, and the unit normal
    of that C1 surface."""
    u = wp.clamp((x - sf.origin[0]) / sf.spacing[0], 0.0, float(sf.nx - 1))
    v = wp.clamp((y - sf.origin[1]) / sf.spacing[1], 0.0, float(sf.ny - 1))
    i = wp.min(int(wp.floor(u)), sf.nx - 2)
    j = wp.min(int(wp.floor(v)), sf.ny - 2)
    wx, dwx = _cr_weights(u - float(i))
    wy, dwy = _cr_weights(v - float(j))
    h = float(0.0)
    hx = float(0.0)
    hy = float(0.0)
    for a in range(4):
        ia = wp.clamp(i - 1 + a, 0, sf.nx - 1)
        for b in range(4):
            jb = wp.clamp(j - 1 + b, 0, sf.ny - 1)
            z = sf.heights[ia * sf.ny + jb]
            h += wx[a] * wy[b] * z
            hx += dwx[a] * wy[b] * z
            hy += wx[a] * dwy[b] * z
    n = wp.normalize(wp.vec3(-hx / sf.spacing[0], -hy / sf.spacing[1], 1.0))
    return h, n


@wp.func
def heightfield_distance(sf: SurfaceParams, p: wp.vec3):
    """Signed distance (m, > 0 above) of ``p`` to the height field and the outward normal."""
    h, n = _hf_sample(sf, p[0], p[1])
    d = (p[2] - h) * n[2]
    q = p - d * n
    h, n = _hf_sample(sf, q[0], q[1])
    return wp.dot(p - wp.vec3(q[0], q[1], h), n), n


@wp.func
def _sdf_at(sf: SurfaceParams, b: SurfaceBody, i: int, j: int, k: int):
    return sf.sdf[b.sdf_offset + (i * b.sdf_dims[1] + j) * b.sdf_dims[2] + k]


@wp.func
def _sdf_distance(sf: SurfaceParams, b: SurfaceBody, p: wp.vec3):
    """Trilinear distance of a sampled field and the normalised gradient of the interpolant."""
    u = (p - b.sdf_lo) / b.sdf_cell
    nx = b.sdf_dims[0]
    ny = b.sdf_dims[1]
    nz = b.sdf_dims[2]
    uc = wp.vec3(wp.clamp(u[0], 0.0, float(nx - 1)), wp.clamp(u[1], 0.0, float(ny - 1)),
                 wp.clamp(u[2], 0.0, float(nz - 1)))
    outside = wp.length(u - uc) * b.sdf_cell
    i = wp.min(int(wp.floor(uc[0])), nx - 2)
    j = wp.min(int(wp.floor(uc[1])), ny - 2)
    k = wp.min(int(wp.floor(uc[2])), nz - 2)
    fx = uc[0] - float(i)
    fy = uc[1] - float(j)
    fz = uc[2] - float(k)
    c000 = _sdf_at(sf, b, i, j, k)
    c100 = _sdf_at(sf, b, i + 1, j, k)
    c010 = _sdf_at(sf, b, i, j + 1, k)
    c110 = _sdf_at(sf, b, i + 1, j + 1, k)
    c001 = _sdf_at(sf, b, i, j, k + 1)
    c101 = _sdf_at(sf, b, i + 1, j, k + 1)
    c011 = _sdf_at(sf, b, i, j + 1, k + 1)
    c111 = _sdf_at(sf, b, i + 1, j + 1, k + 1)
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
    n = wp.vec3(0.0, 0.0, 1.0)
    if wp.length(g) > 0.0:
        n = wp.normalize(g)
    if outside > 0.0:
        n = wp.normalize(u - uc)
    return d + outside, n


@wp.func
def body_distance(sf: SurfaceParams, b: SurfaceBody, p: wp.vec3):
    """Signed distance (m, > 0 outside) of ``p`` to body ``b`` and the outward normal."""
    r = p - b.centre
    L = wp.length(r)
    if b.kind == BODY_SPHERE:
        n = wp.vec3(0.0, 0.0, 1.0)
        if L > 0.0:
            n = r / L
        return L - b.radius, n
    if L > b.radius + 1.0:
        return L - b.radius, r / L  # over 1 m from the body: its bounding sphere (a lower bound)
    return _sdf_distance(sf, b, p)


@wp.func
def bodies_distance(sf: SurfaceParams, p: wp.vec3):
    """Signed distance (m) of ``p`` to the nearest body and its outward normal (far: none)."""
    d = float(FAR)
    n = wp.vec3(0.0, 0.0, 1.0)
    for k in range(sf.n_bodies):
        db, nb = body_distance(sf, sf.bodies[k], p)
        if db < d:
            d = db
            n = nb
    return d, n


@wp.func
def surface_distance(sf: SurfaceParams, p: wp.vec3):
    """Signed distance (m, > 0 above or outside) of ``p`` to the surface (``kind =
    SURFACE_FIELD``) and the outward unit normal of its nearest part."""
    d = float(FAR)
    n = wp.vec3(0.0, 0.0, 1.0)
    if sf.ground == GROUND_PLANE:
        d = p[2] - sf.plane_z
    elif sf.ground == GROUND_HEIGHTS:
        d, n = heightfield_distance(sf, p)
    db, nb = bodies_distance(sf, p)
    if db < d:
        d = db
        n = nb
    return d, n


@wp.kernel
def _evaluate_kernel(sf: SurfaceParams, x: wp.array(dtype=wp.vec3), d: wp.array(dtype=float),
                     n: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    di, ni = surface_distance(sf, x[i])
    d[i] = di
    n[i] = ni


# ----------------------------------------------------------------------------- host
@dataclass
class BodySpec:
    """A body on the host: ``kind`` (:data:`BODY_SPHERE` | :data:`BODY_SDF`), ``centre``
    (3,) m and ``radius`` m (the sphere, or the SDF's bounding sphere); SDF bodies also
    ``sdf`` (nx, ny, nz) float32 m at the nodes ``lo + cell (i, j, k)``."""

    kind: int
    centre: np.ndarray
    radius: float
    sdf: np.ndarray | None = None
    lo: np.ndarray | None = None
    cell: float = 0.0


@dataclass
class FreeBodySpec:
    """A free rigid body on the host: start ``centre`` (3,) m (of mass), ``radius`` m,
    ``mass`` kg; a solid sphere, or with ``shape`` a closed mesh: ``shape`` its
    :class:`BodySpec` (``BODY_SDF``) in the body frame (origin at the centre of mass, axes
    those of the frame at the start), ``inertia`` (3, 3) kg m^2 about the centre of mass,
    ``points`` (k, 3) m its contact points in the body frame (k <= :data:`MAX_FREE_POINTS`)."""

    centre: np.ndarray
    radius: float
    mass: float
    shape: BodySpec | None = None
    inertia: np.ndarray | None = None
    points: np.ndarray | None = None

    @property
    def is_mesh(self) -> bool:
        return self.shape is not None


def catmull_rom(heights: np.ndarray, origin: Sequence[float], spacing: Sequence[float], x: Any,
                y: Any) -> np.ndarray:
    """The device's bicubic height (m) of the grid ``heights`` (nx, ny) at (x, y) on the
    host (float64; clamped to the map)."""
    h = np.asarray(heights, dtype=np.float64)
    nx, ny = h.shape
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    u = np.clip((x - origin[0]) / spacing[0], 0.0, nx - 1)
    v = np.clip((y - origin[1]) / spacing[1], 0.0, ny - 1)
    i = np.minimum(np.floor(u).astype(np.int64), nx - 2)
    j = np.minimum(np.floor(v).astype(np.int64), ny - 2)

    def weights(t):
        t2, t3 = t * t, t * t * t
        return [0.5 * (-t3 + 2 * t2 - t), 0.5 * (3 * t3 - 5 * t2 + 2), 0.5 * (-3 * t3 + 4 * t2 + t), 0.5 * (t3 - t2)]

    wx, wy = weights(u - i), weights(v - j)
    out = np.zeros(np.broadcast(u, v).shape)
    for a in range(4):
        ia = np.clip(i - 1 + a, 0, nx - 1)
        for b in range(4):
            out = out + wx[a] * wy[b] * h[ia, np.clip(j - 1 + b, 0, ny - 1)]
    return out


def _body_struct(b: BodySpec, offset: int) -> SurfaceBody:
    s = SurfaceBody()
    s.kind = int(b.kind)
    s.centre = wp.vec3(*[float(v) for v in b.centre])
    s.radius = float(b.radius)
    s.sdf_offset = int(offset)
    if b.kind == BODY_SDF:
        s.sdf_dims = wp.vec3i(*[int(v) for v in b.sdf.shape])
        s.sdf_lo = wp.vec3(*[float(v) for v in b.lo])
        s.sdf_cell = float(b.cell)
    else:
        s.sdf_dims = wp.vec3i(0, 0, 0)
        s.sdf_lo = wp.vec3(0.0, 0.0, 0.0)
        s.sdf_cell = 1.0
    return s


def make_surface_params(heights: np.ndarray | None = None, origin: Sequence[float] = (0.0, 0.0),
                        spacing: Sequence[float] = (1.0, 1.0), bodies: Sequence[BodySpec] = (),
                        ground: str = "heights", plane_z: float = 0.0, solid_ground: bool = True,
                        device: Any = None, free: Sequence[FreeBodySpec] = ()) -> SurfaceParams:
    """A ``SURFACE_FIELD`` surface on ``device``: ``ground`` ``"heights"`` (the grid
    ``heights`` (nx, ny) m, nx, ny >= 2, node (0, 0) at ``origin`` (m), spacing (m)),
    ``"plane"`` (``z = plane_z``) or ``"none"``; plus ``bodies``. ``solid_ground=False``:
    only the bodies push, the ground is where the lander kernel measures the pads'
    penetration from (the coupled mode, where the soil carries the pads). ``free``: at
    most :data:`MAX_FREE_BODIES` free bodies (their constants; the lander kernel moves
    them). ``ValueError`` for bad values."""
    d = wp.get_device(device)
    sf = SurfaceParams()
    sf.kind = SURFACE_FIELD
    sf.ground_solid = 1 if solid_ground else 0
    sf.plane_z = float(plane_z)
    if ground == "heights":
        h = np.asarray(heights, dtype=np.float64)
        if h.ndim != 2 or min(h.shape) < 2:
            raise ValueError(f"make_surface_params.heights: shape {h.shape} (allowed: (nx, ny) with nx, ny >= 2)")
        if not np.all(np.isfinite(h)):
            raise ValueError("make_surface_params.heights: non-finite heights (allowed: finite m)")
        sp = [float(v) for v in spacing]
        if not all(math.isfinite(v) and v > 0.0 for v in sp):
            raise ValueError(f"make_surface_params.spacing: {sp} (allowed: > 0 m)")
        sf.ground = GROUND_HEIGHTS
        sf.nx, sf.ny = int(h.shape[0]), int(h.shape[1])
        sf.origin = wp.vec2(float(origin[0]), float(origin[1]))
        sf.spacing = wp.vec2(sp[0], sp[1])
        sf.heights = wp.array(h.astype(np.float32).ravel(), dtype=float, device=d)
    elif ground in ("plane", "none"):
        sf.ground = GROUND_PLANE if ground == "plane" else GROUND_NONE
        sf.nx = sf.ny = 2
        sf.origin = wp.vec2(0.0, 0.0)
        sf.spacing = wp.vec2(1.0, 1.0)
        sf.heights = wp.zeros(4, dtype=float, device=d)
    else:
        raise ValueError(f"make_surface_params.ground: {ground!r} (allowed: heights, plane, none)")
    structs, parts, off = [], [], 0
    for b in bodies:
        structs.append(_body_struct(b, off))
        if b.kind == BODY_SDF:
            parts.append(np.asarray(b.sdf, dtype=np.float32).ravel())
            off += parts[-1].size
    sf.n_bodies = len(structs)
    if not structs:
        structs = [_body_struct(BodySpec(BODY_SPHERE, np.zeros(3), 0.0), 0)]
    sf.bodies = wp.array(structs, dtype=SurfaceBody, device=d)
    if len(free) > MAX_FREE_BODIES:
        raise ValueError(f"make_surface_params.free: {len(free)} free bodies (allowed: at most {MAX_FREE_BODIES})")
    fs, pts = [], []
    # without free bodies the kernel still gets one (unread) entry: a unit sphere
    for b in free or [FreeBodySpec(np.zeros(3), 1.0, 1.0)]:
        r, m = float(b.radius), float(b.mass)
        if not (r > 0.0 and m > 0.0 and math.isfinite(r) and math.isfinite(m)):
            raise ValueError(f"make_surface_params.free: radius {r} m, mass {m} kg (allowed: > 0)")
        f = FreeBody()
        f.radius, f.mass = r, m
        f.centre = wp.vec3(*[float(c) for c in b.centre])
        f.pt_offset, f.n_pts = len(pts), 0
        if b.is_mesh:
            inertia = np.asarray(b.inertia, dtype=np.float64).reshape(3, 3)
            p = np.asarray(b.points, dtype=np.float64).reshape(-1, 3)
            if not 1 <= len(p) <= MAX_FREE_POINTS or b.shape.kind != BODY_SDF:
                raise ValueError(f"make_surface_params.free: a mesh body with {len(p)} contact points (allowed: "
                                 f"1 .. {MAX_FREE_POINTS}, and a BODY_SDF shape)")
            f.kind = FREE_MESH
            f.inertia = float(np.linalg.eigvalsh(inertia).min())
            f.inertia_body = wp.mat33(*inertia.ravel().tolist())
            f.inertia_body_inv = wp.mat33(*np.linalg.inv(inertia).ravel().tolist())
            f.shape = _body_struct(b.shape, off)
            parts.append(np.asarray(b.shape.sdf, dtype=np.float32).ravel())
            off += parts[-1].size
            f.n_pts = len(p)
            pts += [wp.vec3(*row.tolist()) for row in p]
        else:
            f.kind = FREE_SPHERE
            f.inertia = 0.4 * m * r * r
            f.inertia_body = wp.mat33(*(np.eye(3) * f.inertia).ravel().tolist())
            f.inertia_body_inv = wp.mat33(*(np.eye(3) / f.inertia).ravel().tolist())
            f.shape = _body_struct(BodySpec(BODY_SPHERE, np.zeros(3), r), 0)
        fs.append(f)
    sf.n_free = len(free)
    sf.free = wp.array(fs, dtype=FreeBody, device=d)
    sf.free_points = wp.array(pts if pts else [wp.vec3(0.0, 0.0, 0.0)], dtype=wp.vec3, device=d)
    sf.sdf = wp.array(np.concatenate(parts) if parts else np.zeros(1, np.float32), dtype=float, device=d)
    return sf


def plane_surface(device: Any = None) -> SurfaceParams:
    """The ``SURFACE_PLANE`` surface: the lander kernel's per-leg plane ``z = plane_height``."""
    sf = make_surface_params(ground="plane", device=device)
    sf.kind = SURFACE_PLANE
    return sf


def evaluate_surface(sf: SurfaceParams, points: Any, device: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (m) and outward unit normal of ``points`` (k, 3) m to a
    ``SURFACE_FIELD`` surface (on its device), with the lander kernel's function; float64."""
    x = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    d = wp.get_device(device) if device is not None else sf.heights.device
    xa = wp.array(x, dtype=wp.vec3, device=d)
    da = wp.zeros(len(x), dtype=float, device=d)
    na = wp.zeros(len(x), dtype=wp.vec3, device=d)
    if len(x):
        wp.launch(_evaluate_kernel, dim=len(x), device=d, inputs=[sf, xa, da, na])
    return da.numpy().astype(np.float64), na.numpy().astype(np.float64)


# ----------------------------------------------------------------------------- mesh sampling
@wp.kernel
def _ray_heights_kernel(mesh: wp.uint64, origin: wp.vec2, spacing: wp.vec2, ny: int, z_top: float, max_t: float,
                        out: wp.array(dtype=float)):
    i, j = wp.tid()
    start = wp.vec3(origin[0] + float(i) * spacing[0], origin[1] + float(j) * spacing[1], z_top)
    q = wp.mesh_query_ray(mesh, start, wp.vec3(0.0, 0.0, -1.0), max_t)
    h = wp.nan
    if q.result:
        h = wp.mesh_eval_position(mesh, q.face, q.u, q.v)[2]  # from the vertices: a flat mesh is exact
    out[i * ny + j] = h


def _wp_mesh(vertices: np.ndarray, faces: np.ndarray, winding: bool = False) -> wp.Mesh:
    return wp.Mesh(points=wp.array(np.asarray(vertices, dtype=np.float32), dtype=wp.vec3, device="cpu"),
                   indices=wp.array(np.asarray(faces, dtype=np.int32).ravel(), dtype=wp.int32, device="cpu"),
                   support_winding_number=winding)


def sample_mesh_heights(vertices: np.ndarray, faces: np.ndarray, origin: Sequence[float], spacing: Sequence[float],
                        shape: Sequence[int]) -> np.ndarray:
    """Heights (nx, ny) m of the topmost mesh surface above the grid nodes ``origin +
    (i dx, j dy)`` (a vertical ray cast down from above the mesh, on the CPU); NaN where
    the ray misses the mesh."""
    v = np.asarray(vertices, dtype=np.float64)
    nx, ny = int(shape[0]), int(shape[1])
    z_top = float(v[:, 2].max()) + 1.0
    max_t = z_top - float(v[:, 2].min()) + 1.0
    mesh = _wp_mesh(v, faces)
    out = wp.zeros(nx * ny, dtype=float, device="cpu")
    wp.launch(_ray_heights_kernel, dim=(nx, ny), device="cpu",
              inputs=[mesh.id, wp.vec2(float(origin[0]), float(origin[1])),
                      wp.vec2(float(spacing[0]), float(spacing[1])), ny, z_top, max_t, out])
    return out.numpy().astype(np.float64).reshape(nx, ny)


@wp.kernel
def _mesh_sdf_kernel(mesh: wp.uint64, lo: wp.vec3, cell: float, dims: wp.vec3i, max_dist: float,
                     out: wp.array(dtype=float)):
    i, j, k = wp.tid()
    p = lo + cell * wp.vec3(float(i), float(j), float(k))
    q = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist)
    d = max_dist
    if q.result:
        d = q.sign * wp.length(p - wp.mesh_eval_position(mesh, q.face, q.u, q.v))
    out[(i * dims[1] + j) * dims[2] + k] = d


def sample_mesh_sdf(vertices: np.ndarray, faces: np.ndarray, cell: float, margin: float) -> BodySpec:
    """An SDF body of a closed mesh (m): signed distances (negative inside, winding-number
    sign) on a grid of spacing ``cell`` reaching ``margin`` beyond the mesh's box."""
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    m = int(math.ceil(margin / cell))
    glo = lo - m * cell
    dims = np.ceil((hi - lo) / cell - 1e-9).astype(np.int64) + 2 * m + 1
    mesh = _wp_mesh(v, faces, winding=True)
    out = wp.zeros(int(np.prod(dims)), dtype=float, device="cpu")
    max_dist = float(np.linalg.norm(dims * cell)) + float(np.max(hi - lo))
    wp.launch(_mesh_sdf_kernel, dim=tuple(int(x) for x in dims), device="cpu",
              inputs=[mesh.id, wp.vec3(*glo.tolist()), float(cell), wp.vec3i(*[int(x) for x in dims]), max_dist, out])
    sdf = out.numpy().reshape(tuple(int(x) for x in dims)).astype(np.float32)
    centre = 0.5 * (lo + hi)
    radius = float(np.max(np.linalg.norm(v - centre, axis=1)))
    return BodySpec(BODY_SDF, centre, radius, sdf=sdf, lo=glo, cell=float(cell))


# ----------------------------------------------------------------------------- free spheres
@wp.kernel
def _spheres_kernel(sf: SurfaceParams, normal: NormalParams, fric: FrictionParams, x: wp.array(dtype=wp.vec3),
                    v: wp.array(dtype=wp.vec3), w: wp.array(dtype=wp.vec3), radius: wp.array(dtype=float),
                    mass: wp.array(dtype=float), in_contact: wp.array(dtype=int), v_impact: wp.array(dtype=float),
                    g: wp.vec3, dt: float, n_sub: int):
    """Sphere i over ``n_sub`` sub-steps: the normal law on ``radius - d(centre)`` along the
    surface normal, friction at the contact point on the effective mass ``2 m / 7`` (solid
    sphere), symplectic Euler for the centre and the spin (inertia ``2 m r² / 5``)."""
    i = wp.tid()
    r = radius[i]
    m = mass[i]
    inertia = 0.4 * m * r * r
    xi = x[i]
    vi = v[i]
    wi = w[i]
    for s in range(n_sub):
        d, n = surface_distance(sf, xi)
        delta = r - d
        vn = wp.dot(vi, n)
        f = m * g
        tq = wp.vec3(0.0, 0.0, 0.0)
        if delta > 0.0:
            if in_contact[i] == 0:
                v_impact[i] = wp.max(-vn, 1.0e-3)
                in_contact[i] = 1
            fn, fe = normal_force(normal, delta, -vn, v_impact[i])
            rc = -r * n
            vt_trial = vi + dt * (f + fn * n) / m
            vc = vt_trial + wp.cross(wi, rc)
            vct = vc - wp.dot(vc, n) * n
            ft = friction_force(fric, vct, fn, 2.0 * m / 7.0, dt)
            f = f + fn * n + ft
            tq = wp.cross(rc, ft)
        else:
            in_contact[i] = 0
        vi = vi + dt * f / m
        xi = xi + dt * vi
        wi = wi + dt * tq / inertia
    x[i] = xi
    v[i] = vi
    w[i] = wi


def advance_spheres(sf: SurfaceParams, normal: NormalParams, friction: FrictionParams, x: np.ndarray,
                    v: np.ndarray, radius: Sequence[float], mass: Sequence[float], gravity: Sequence[float],
                    duration: float, dt: float, w: np.ndarray | None = None,
                    device: Any = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Free solid spheres (centres ``x`` (k, 3) m, velocities ``v`` m/s, spins ``w`` rad/s,
    ``radius`` m, ``mass`` kg) on the surface under ``gravity`` (m/s², frame of the
    surface) for ``duration`` s in sub-steps of at most ``dt`` s. Returns ``(x, v, w)``
    (float64)."""
    d = wp.get_device(device) if device is not None else sf.heights.device
    k = len(np.asarray(radius, dtype=np.float64).reshape(-1))
    xa = wp.array(np.asarray(x, np.float32).reshape(k, 3), dtype=wp.vec3, device=d)
    va = wp.array(np.asarray(v, np.float32).reshape(k, 3), dtype=wp.vec3, device=d)
    wa = wp.array(np.zeros((k, 3), np.float32) if w is None else np.asarray(w, np.float32).reshape(k, 3),
                  dtype=wp.vec3, device=d)
    ra = wp.array(np.asarray(radius, np.float32).reshape(k), dtype=float, device=d)
    ma = wp.array(np.asarray(mass, np.float32).reshape(k), dtype=float, device=d)
    cont = wp.zeros(k, dtype=int, device=d)
    vimp = wp.zeros(k, dtype=float, device=d)
    n = max(1, int(math.ceil(duration / dt - 1e-9)))
    h = duration / n
    chunk = 1000
    g = wp.vec3(*[float(c) for c in gravity])
    done = 0
    while done < n:
        m = min(chunk, n - done)
        wp.launch(_spheres_kernel, dim=k, device=d, inputs=[sf, normal, friction, xa, va, wa, ra, ma, cont, vimp,
                                                             g, float(h), int(m)])
        done += m
    return (xa.numpy().astype(np.float64), va.numpy().astype(np.float64), wa.numpy().astype(np.float64))
