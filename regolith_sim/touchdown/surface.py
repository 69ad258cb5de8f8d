"""The ground's shape of a terrain file, built once per run: height maps and meshes read
and checked, meshes sampled onto a height grid, boulders placed on the ground
(:class:`TerrainSurface`, :func:`terrain_surface`).

Inputs are the ``[topography]`` and ``[[boulders]]`` tables of a terrain file
(:mod:`regolith_sim.config.surface`). Bad files give one-line ConfigErrors naming the
terrain file and the field: unreadable files, NaN heights, non-manifold or open meshes,
sizes that point to wrong units, a map that does not cover the lander's footprint or the
soil block.

A mesh is sampled onto a height grid over its bounding rectangle (node spacing at most
``spacing``) with vertical rays (Warp mesh queries on the CPU):
the topmost surface above each node, so overhangs are filled. A boulder is a sphere or a
closed mesh (a signed-distance grid); it is placed with its lowest point ``embedment``
below the ground at ``position``. A free boulder (``fixed = false``: a sphere or a closed
mesh resting on the ground, rigid-ground cases only) is kept apart
(:attr:`TerrainSurface.free`): the lander kernel moves it
(:mod:`regolith_sim.lander.free_body`); a mesh's mass properties (uniform density) come
from trimesh, its contact points are the vertices of its convex hull (thinned to
:data:`~regolith_sim.contact.surface.MAX_FREE_POINTS` by farthest-point sampling, the
lowest kept). The device form is a
:class:`~regolith_sim.contact.surface.SurfaceParams` (:meth:`TerrainSurface.params`).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
import warp as wp

from regolith_sim.config.errors import ConfigError
from regolith_sim.contact import make_friction_params, make_ground_params, make_normal_params
from regolith_sim.coupling.free_pad import FreePad
from regolith_sim.coupling.particle_contact import ParticlePadContact, mesh_shape, sphere
from regolith_sim.config.surface import Boulder, Topography
from regolith_sim.config.terrain import Terrain, load_terrain, terrain_path
from regolith_sim.contact.surface import (
    BODY_SPHERE,
    MAX_FREE_BODIES,
    MAX_FREE_POINTS,
    BodySpec,
    FreeBodySpec,
    catmull_rom,
    evaluate_surface,
    make_surface_params,
    sample_mesh_heights,
    sample_mesh_sdf,
)
from regolith_sim.touchdown import frames

__all__ = ["TerrainSurface", "terrain_surface", "surface_for_case", "load_height_map", "load_mesh",
           "CoupledTerrain", "coupled_terrain", "MAX_GRID_NODES", "MAX_EXTENT_M", "BOULDER_EXTENT_M",
           "BOULDER_CONTACT"]

#: most nodes of a height grid (64 MB of float32 heights on the device)
MAX_GRID_NODES = 16_000_000
#: largest horizontal extent of a topography (m): larger ones point to wrong units
MAX_EXTENT_M = 1.0e4
#: allowed size of a boulder (m): smaller or larger ones point to wrong units
BOULDER_EXTENT_M = (0.01, 50.0)
#: most samples of a mesh boulder's distance grid
MAX_SDF_SAMPLES = 4_000_000


@dataclass
class TerrainSurface:
    """The ground's shape on the host (simulation frame, m).

    ``heights`` (nx, ny) at ``origin + (i dx, j dy)`` or None (the plane z = 0);
    ``bodies`` the fixed boulders as :class:`~regolith_sim.contact.surface.BodySpec`;
    ``meshes`` their closed meshes (a sphere: None) placed in the frame; ``free`` the free
    boulders (:class:`~regolith_sim.contact.surface.FreeBodySpec`, at their start),
    ``free_index`` their indices in the terrain file's ``[[boulders]]``, ``free_start``
    and ``free_meshes`` the same at their start as fixed bodies and meshes; ``source`` the
    terrain file; ``digest`` a hash of the inputs (files included)."""

    heights: np.ndarray | None
    origin: np.ndarray
    spacing: np.ndarray
    bodies: list[BodySpec]
    meshes: list[trimesh.Trimesh | None]
    source: str
    digest: str
    free: list[FreeBodySpec] = field(default_factory=list)
    free_index: list[int] = field(default_factory=list)
    free_start: list[BodySpec] = field(default_factory=list)  # the free boulders at their start, as fixed bodies
    free_meshes: list[trimesh.Trimesh | None] = field(default_factory=list)  # placed at the start (a sphere: None)
    _params: dict = field(default_factory=dict, repr=False)

    # -- geometry on the host --------------------------------------------------------
    @property
    def has_heights(self) -> bool:
        return self.heights is not None

    def bounds(self) -> tuple[float, float, float, float] | None:
        """(x_min, x_max, y_min, y_max) m of the height map; None for the plane."""
        if self.heights is None:
            return None
        nx, ny = self.heights.shape
        return (float(self.origin[0]), float(self.origin[0] + (nx - 1) * self.spacing[0]),
                float(self.origin[1]), float(self.origin[1] + (ny - 1) * self.spacing[1]))

    def height_at(self, x: Any, y: Any) -> np.ndarray:
        """Ground height (m) at (x, y): the device's bicubic interpolant of the map (the
        border continues beyond it; 0 for the plane), without the boulders; float64."""
        if self.heights is None:
            return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape)
        return catmull_rom(self.heights, self.origin, self.spacing, x, y)

    def params(self, device: Any = "cpu", ground: bool = True, solid: bool = True, frozen: bool = False):
        """The :class:`~regolith_sim.contact.surface.SurfaceParams` on ``device`` (made
        once): the ground (height field, or the plane z = 0), the fixed boulders and the
        free ones (their constants; the lander kernel moves them); with ``ground=False``
        the boulders alone; with ``solid=False`` the ground exerts no force and is only the
        reference of the pads' penetration (the coupled mode, where the soil is the
        ground); with ``frozen=True`` the free boulders are fixed spheres at their start
        (the surface as it is at release, e.g. for placing the lander)."""
        device = str(wp.get_device(device))
        key = (device, bool(ground), bool(solid), bool(frozen))
        sf = self._params.get(key)
        if sf is None:
            bodies, free = list(self.bodies), list(self.free)
            if frozen:
                bodies += list(self.free_start)
                free = []
            if not ground:
                sf = make_surface_params(ground="none", bodies=bodies, device=device, free=free)
            elif self.heights is None:
                sf = make_surface_params(ground="plane", plane_z=0.0, bodies=bodies, solid_ground=solid,
                                         device=device, free=free)
            else:
                sf = make_surface_params(self.heights, self.origin, self.spacing, bodies, solid_ground=solid,
                                         device=device, free=free)
            self._params[key] = sf
        return sf

    def distance(self, points: Any, ground: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (m) and outward normal of ``points`` (k, 3) to the surface at
        release, free boulders at their start included (the lander kernel's function, on
        the CPU; ``ground=False``: to the boulders alone)."""
        return evaluate_surface(self.params("cpu", ground, frozen=True), points)

    def check_covers(self, x: Any, y: Any, margin: float, what: str, field: str, source: str | None) -> None:
        """A one-line ConfigError unless the map covers every point (x, y) with ``margin``
        (m) to its border (nothing to check on the plane)."""
        b = self.bounds()
        if b is None:
            return
        x = np.atleast_1d(np.asarray(x, dtype=np.float64))
        y = np.atleast_1d(np.asarray(y, dtype=np.float64))
        need = (float(x.min() - margin), float(x.max() + margin), float(y.min() - margin), float(y.max() + margin))
        if need[0] < b[0] - 1e-9 or need[1] > b[1] + 1e-9 or need[2] < b[2] - 1e-9 or need[3] > b[3] + 1e-9:
            raise ConfigError(
                f"the map of {Path(self.source).name} covers x {b[0]:g}..{b[1]:g} m, y {b[2]:g}..{b[3]:g} m; "
                f"{what} needs x {need[0]:.3g}..{need[1]:.3g} m, y {need[2]:.3g}..{need[3]:.3g} m "
                f"(allowed: a map that covers it; a larger map or another position)", field=field, source=source)


# ----------------------------------------------------------------------------- reading
def _err(problem: str, field: str, source: str | None) -> ConfigError:
    return ConfigError(problem, field=field, source=source)


def _sha(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _read_grid(path: Path, field: str, source: str | None) -> tuple[np.ndarray, tuple[float, float] | None]:
    """(rows, cols) float64 heights of a map file and, for a GeoTIFF, its (dx, dy) m."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            a = np.load(path, allow_pickle=False)
            return np.asarray(a, dtype=np.float64), None
        if suffix in (".csv", ".txt"):
            text = path.read_text(encoding="utf-8")
            delim = "," if "," in text else None
            return np.loadtxt(path, delimiter=delim, dtype=np.float64, ndmin=2), None
    except (OSError, ValueError) as exc:
        raise _err(f"cannot read {path.name}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__} "
                   f"(allowed: a 2-D array of numbers)", field, source) from None
    try:
        import rasterio  # optional extra: only GeoTIFF maps need it
    except ImportError:
        raise _err(f"{path.name}: a GeoTIFF needs the optional package rasterio (allowed: pip install \"regolith_sim[geotiff]\", "
                   f"or a .npy/.csv map)", field, source) from None
    try:
        with rasterio.open(path) as ds:
            a = ds.read(1, masked=True).astype(np.float64).filled(np.nan)
            t = ds.transform
            crs = ds.crs
    except Exception as exc:  # noqa: BLE001 - any reader failure is a bad file
        raise _err(f"cannot read {path.name}: {exc} (allowed: a single-band GeoTIFF)", field, source) from None
    if abs(float(t.b)) > 0.0 or abs(float(t.d)) > 0.0:
        raise _err(f"{path.name}: a rotated or sheared grid (allowed: a north-up GeoTIFF; warp it first)",
                   field, source)
    spacing = (abs(float(t.a)), abs(float(t.e)))
    if crs is not None and crs.is_geographic:
        spacing = None  # degrees: the terrain's spacing (m) must be given
    elif crs is not None and crs.linear_units_factor[1] != 1.0:
        f = float(crs.linear_units_factor[1])  # m per unit of the projection (US survey foot: 0.3048006)
        spacing = (spacing[0] * f, spacing[1] * f)
    return a[::-1, :].copy(), spacing  # rows north -> south: flipped


def load_height_map(topo: Topography, source: str | None = None,
                    prefix: str = "topography") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heights (nx, ny) m (x-major), origin (2,) m and spacing (2,) m of a height map."""
    path = Path(topo.file)
    a, tif_spacing = _read_grid(path, f"{prefix}.file", source)
    if a.ndim != 2 or min(a.shape) < 2:
        raise _err(f"{path.name}: shape {a.shape} (allowed: a 2-D grid of at least 2 x 2 heights)",
                   f"{prefix}.file", source)
    bad = ~np.isfinite(a)
    if bad.any():
        r, c = np.argwhere(bad[::-1] if tif_spacing is not None or path.suffix.lower() in (".tif", ".tiff")
                           else bad)[0]  # a GeoTIFF's own row (north first)
        raise _err(f"{path.name}: {int(bad.sum())} NaN or infinite heights, the first at row {r}, column {c} "
                   f"(allowed: finite heights; fill the holes of the map)", f"{prefix}.file", source)
    if a.size > MAX_GRID_NODES:
        raise _err(f"{path.name}: {a.size:,} heights (allowed: at most {MAX_GRID_NODES:,}; resample the map)",
                   f"{prefix}.file", source)
    sp = topo.grid_spacing() or tif_spacing
    if sp is None:
        raise _err(f"{path.name}: a GeoTIFF in geographic coordinates (degrees) (allowed: a projected GeoTIFF, "
                   f"or the node spacing in m as topography.spacing)", f"{prefix}.spacing", source)
    spacing = np.array(sp, dtype=np.float64)
    heights = a.T * topo.length_factor + topo.z_offset  # (cols, rows) = (nx, ny)
    nx, ny = heights.shape
    ext = np.array([(nx - 1) * spacing[0], (ny - 1) * spacing[1]])
    relief = float(heights.max() - heights.min())
    if ext.max() > MAX_EXTENT_M or relief > MAX_EXTENT_M:
        raise _err(f"{path.name}: the map spans {ext[0]:.4g} x {ext[1]:.4g} m with {relief:.4g} m of relief "
                   f"(allowed: <= {MAX_EXTENT_M:g} m; check units = \"{topo.units}\", scale and spacing)",
                   f"{prefix}.units", source)
    origin = np.array(topo.origin, dtype=np.float64) if topo.origin is not None else -0.5 * ext
    return heights, origin, spacing


def _non_manifold_edges(tm: trimesh.Trimesh) -> tuple[int, np.ndarray | None]:
    """Edges shared by more than two faces: their count and the first one (vertex indices)."""
    edges, counts = np.unique(np.sort(tm.edges, axis=1), axis=0, return_counts=True)
    bad = edges[counts > 2]
    return len(bad), (bad[0] if len(bad) else None)


def load_mesh(path: str, factor: float, field: str, source: str | None, closed: bool = False) -> trimesh.Trimesh:
    """A triangle mesh in m (coordinates times ``factor``), merged and checked: finite,
    manifold edges, non-degenerate; ``closed`` meshes also watertight."""
    p = Path(path)
    try:
        tm = trimesh.load(str(p), force="mesh")
    except Exception as exc:  # noqa: BLE001 - trimesh raises many kinds for bad files
        raise _err(f"cannot read {p.name}: {exc} (allowed: a triangle mesh .obj, .stl, .ply)", field, source) \
            from None
    if not isinstance(tm, trimesh.Trimesh) or len(tm.faces) == 0:
        raise _err(f"{p.name}: no triangles (allowed: a triangle mesh)", field, source)
    v = np.asarray(tm.vertices, dtype=np.float64)
    if not np.all(np.isfinite(v)):
        raise _err(f"{p.name}: non-finite vertex coordinates (allowed: finite numbers)", field, source)
    tm = trimesh.Trimesh(vertices=v * factor, faces=np.asarray(tm.faces), process=True)
    n_bad, edge = _non_manifold_edges(tm)
    if n_bad:
        raise _err(f"{p.name}: {n_bad} non-manifold edges (shared by more than two faces), the first between "
                   f"vertices {int(edge[0])} and {int(edge[1])} (allowed: a manifold triangle mesh)", field, source)
    area = np.asarray(tm.area_faces)
    if np.count_nonzero(area > 0.0) == 0:
        raise _err(f"{p.name}: every triangle is degenerate (allowed: triangles of non-zero area)", field, source)
    if closed and not tm.is_watertight:
        edges, counts = np.unique(np.sort(tm.edges, axis=1), axis=0, return_counts=True)
        raise _err(f"{p.name}: not a closed mesh ({int(np.sum(counts == 1))} open edges) (allowed: a closed, "
                   f"manifold triangle mesh)", field, source)
    return tm


def _mesh_heights(topo: Topography, source: str | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    tm = load_mesh(topo.file, topo.length_factor, "topography.file", source)
    v = np.asarray(tm.vertices) + np.asarray(topo.offset)
    lo, hi = v.min(axis=0), v.max(axis=0)
    ext = hi - lo
    if ext[:2].max() > MAX_EXTENT_M or ext[2] > MAX_EXTENT_M:
        raise _err(f"{Path(topo.file).name}: the mesh spans {ext[0]:.4g} x {ext[1]:.4g} x {ext[2]:.4g} m "
                   f"(allowed: <= {MAX_EXTENT_M:g} m; check units = \"{topo.units}\" and scale)",
                   "topography.units", source)
    spacing = np.array(topo.grid_spacing(), dtype=np.float64)
    # nodes a hair inside the outline, so that the border rays hit the border triangles
    inset = 1e-6 * np.maximum(ext[:2], 1.0)
    origin = lo[:2] + inset
    span = ext[:2] - 2.0 * inset
    n = np.ceil(span / spacing - 1e-9).astype(np.int64) + 1  # the whole outline, spacing at most the given
    if n.min() < 2:
        raise _err(f"{Path(topo.file).name}: the mesh spans {ext[0]:.4g} x {ext[1]:.4g} m, less than two nodes "
                   f"of spacing {spacing[0]:g} x {spacing[1]:g} m (allowed: a smaller spacing; check units)",
                   "topography.spacing", source)
    if int(np.prod(n)) > MAX_GRID_NODES:
        raise _err(f"{Path(topo.file).name}: {int(np.prod(n)):,} grid nodes at spacing {spacing[0]:g} m "
                   f"(allowed: at most {MAX_GRID_NODES:,}; a larger spacing, or check units)",
                   "topography.spacing", source)
    spacing = span / (n - 1)
    h = sample_mesh_heights(v, np.asarray(tm.faces), origin, spacing, n)
    miss = ~np.isfinite(h)
    if miss.any():
        i, j = np.argwhere(miss)[0]
        raise _err(f"{Path(topo.file).name}: the mesh leaves {int(miss.sum())} of {h.size} grid nodes uncovered, "
                   f"e.g. at x = {origin[0] + i * spacing[0]:.4g} m, y = {origin[1] + j * spacing[1]:.4g} m "
                   f"(allowed: a mesh without holes covering its bounding rectangle)", "topography.file", source)
    return h, origin, spacing


def _rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    return frames.matrix_zyx(yaw, pitch, roll)


def _boulder(b: Boulder, k: int, ground: TerrainSurface, source: str | None) -> tuple[BodySpec, Any]:
    x, y = b.position
    z_ground = float(ground.height_at(x, y))
    if b.shape == "sphere":
        r = 0.5 * float(b.diameter)
        c = np.array([x, y, z_ground - b.embedment + r])
        return BodySpec(BODY_SPHERE, c, r), None
    field = f"boulders[{k}].file"
    tm = load_mesh(b.file, b.length_factor, field, source, closed=True)
    v = np.asarray(tm.vertices) @ _rotation(*b.rotation_deg).T
    lo, hi = v.min(axis=0), v.max(axis=0)
    ext = float(np.max(hi - lo))
    if not BOULDER_EXTENT_M[0] <= ext <= BOULDER_EXTENT_M[1]:
        raise _err(f"{Path(b.file).name}: the boulder is {ext:.4g} m across (allowed: {BOULDER_EXTENT_M[0]:g} to "
                   f"{BOULDER_EXTENT_M[1]:g} m; check units = \"{b.units}\" and scale)", f"boulders[{k}].units", source)
    if b.embedment >= float(hi[2] - lo[2]):
        raise _err(f"{b.embedment} m buries the boulder of height {hi[2] - lo[2]:.4g} m (allowed: below its height)",
                   f"boulders[{k}].embedment", source)
    shift = np.array([x - 0.5 * (lo[0] + hi[0]), y - 0.5 * (lo[1] + hi[1]), z_ground - b.embedment - lo[2]])
    v = v + shift
    placed = trimesh.Trimesh(vertices=v, faces=np.asarray(tm.faces), process=False)
    if placed.volume < 0.0:
        placed.invert()
    cell = ext / 32.0
    margin = max(0.2, 3.0 * cell)
    n = np.prod(np.ceil((hi - lo) / cell) + 2 * math.ceil(margin / cell) + 1)
    if n > MAX_SDF_SAMPLES:  # pragma: no cover - ext / 32 with a 0.2 m margin stays far below on 50 m
        raise _err(f"{int(n):,} distance samples (allowed: at most {MAX_SDF_SAMPLES:,})", field, source)
    return sample_mesh_sdf(v, np.asarray(placed.faces), cell, margin), placed


def _static_surface(surf: TerrainSurface):
    """The ground and the fixed boulders so far on the CPU (None on the bare plane)."""
    if not surf.bodies and surf.heights is None:
        return None
    if surf.heights is None:
        return make_surface_params(ground="plane", bodies=surf.bodies, device="cpu")
    return make_surface_params(surf.heights, surf.origin, surf.spacing, surf.bodies, device="cpu")


def _lift_to_touch(points: np.ndarray, surf: TerrainSurface, clearance: float = 0.0) -> float:
    """m along z that puts the lowest of ``points`` (k, 3) ``clearance`` m from the ground
    and the fixed boulders so far (a few fixed-point steps; exact on a plane)."""
    sf = _static_surface(surf)
    if sf is None:
        return clearance - float(points[:, 2].min())
    dz = 0.0
    for _ in range(20):
        d, _n = evaluate_surface(sf, points + np.array([0.0, 0.0, dz]))
        gap = float(d.min()) - clearance
        if abs(gap) < 1.0e-7:
            break
        dz -= gap
    return dz


def _free_on_ground(body: BodySpec, mass: float, surf: TerrainSurface) -> tuple[FreeBodySpec, BodySpec]:
    """A free sphere touching the ground (and the fixed boulders so far) from above: its
    centre moved along z until its distance to that surface is its radius; and the same
    as a fixed body."""
    c = np.asarray(body.centre, dtype=np.float64).copy()
    c[2] += _lift_to_touch(c[None, :], surf, clearance=float(body.radius))
    return FreeBodySpec(c, float(body.radius), float(mass)), BodySpec(BODY_SPHERE, c, float(body.radius))


def _thin(points: np.ndarray, k: int) -> np.ndarray:
    """At most ``k`` of ``points`` (n, 3) by farthest-point sampling from the lowest one."""
    if len(points) <= k:
        return points
    chosen = [int(np.argmin(points[:, 2]))]
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    while len(chosen) < k:
        j = int(np.argmax(dist))
        chosen.append(j)
        dist = np.minimum(dist, np.linalg.norm(points - points[j], axis=1))
    return points[np.array(chosen)]


def _free_mesh(b: Boulder, body: BodySpec, placed: trimesh.Trimesh, surf: TerrainSurface
               ) -> tuple[FreeBodySpec, BodySpec, trimesh.Trimesh]:
    """A free mesh boulder of uniform density resting on the ground: its mass, centre of
    mass and inertia (trimesh), its distance field in the body frame (origin at the centre
    of mass, the frame's axes), its contact points (convex-hull vertices); and the same at
    its start as a fixed body and a mesh."""
    volume = float(placed.volume)
    mass = b.free_mass(volume)
    com = np.asarray(placed.center_mass, dtype=np.float64)
    inertia = np.asarray(placed.moment_inertia, dtype=np.float64) * (mass / float(placed.mass))
    v = np.asarray(placed.vertices, dtype=np.float64)
    hull = np.asarray(placed.convex_hull.vertices, dtype=np.float64)
    dz = _lift_to_touch(hull, surf)
    shift = np.array([0.0, 0.0, dz])
    points = _thin(hull - com, MAX_FREE_POINTS)
    ext = float(np.max(v.max(axis=0) - v.min(axis=0)))
    cell = ext / 32.0
    shape = sample_mesh_sdf(v - com, np.asarray(placed.faces), cell, max(0.2, 3.0 * cell))
    radius = float(np.max(np.linalg.norm(v - com, axis=1)))
    spec = FreeBodySpec(com + shift, radius, mass, shape=shape, inertia=inertia, points=points)
    start = BodySpec(body.kind, np.asarray(body.centre) + shift, body.radius, sdf=body.sdf,
                     lo=np.asarray(body.lo) + shift, cell=body.cell)
    moved = trimesh.Trimesh(vertices=v + shift, faces=np.asarray(placed.faces), process=False)
    return spec, start, moved


# ----------------------------------------------------------------------------- building
_CACHE: OrderedDict = OrderedDict()
_CACHE_SIZE = 4


def _digest(terrain: Terrain) -> str:
    doc: dict[str, Any] = {"topography": None if terrain.topography is None else terrain.topography.model_dump(
        mode="json"), "boulders": [b.model_dump(mode="json") for b in terrain.boulders]}
    files = []
    if terrain.topography is not None:
        files.append(terrain.topography.file)
    files += [b.file for b in terrain.boulders if b.file is not None]
    doc["files"] = {f: _sha(f) for f in files}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _refuse_free(terrain: Terrain, source: str | None) -> None:
    """A one-line ConfigError for the first free boulder of ``terrain`` (they move on rigid
    ground only)."""
    for k, b in enumerate(terrain.boulders):
        if not b.fixed:
            raise _err("a free boulder moves on rigid ground only: name this terrain from a case with "
                       "terrain.kind = \"rigid\" (allowed: fixed = true on MPM soil)", f"boulders[{k}].fixed", source)


def terrain_surface(terrain: Terrain, source: str | None = None, allow_free: bool = False) -> TerrainSurface | None:
    """The surface of ``terrain`` (None without topography and boulders), built once per
    process for the same inputs (files included). Free boulders (``fixed = false``) are
    kept only with ``allow_free`` (a rigid-ground case); otherwise they are a ConfigError
    (an MPM soil block holds its boulders in place). ConfigErrors name ``source``."""
    if not terrain.has_surface:
        return None
    if not allow_free:
        _refuse_free(terrain, source)
    key = _digest(terrain)
    hit = _CACHE.get(key)
    if hit is not None:
        _CACHE.move_to_end(key)
        return hit
    topo = terrain.topography
    heights, origin, spacing = None, np.zeros(2), np.ones(2)
    if topo is not None:
        if topo.kind == "height_map":
            heights, origin, spacing = load_height_map(topo, source)
        else:
            heights, origin, spacing = _mesh_heights(topo, source)
    surf = TerrainSurface(heights=heights, origin=origin, spacing=spacing, bodies=[], meshes=[],
                          source=str(source or ""), digest=key)
    for k, b in enumerate(terrain.boulders):
        surf.check_covers(b.position[0], b.position[1], 0.0, f"boulder {k} at ({b.position[0]:g}, "
                          f"{b.position[1]:g}) m", f"boulders[{k}].position", source)
        body, mesh = _boulder(b, k, surf, source)
        if not b.fixed:
            if len(surf.free) >= MAX_FREE_BODIES:
                raise _err(f"{len(surf.free) + 1} free boulders (allowed: at most {MAX_FREE_BODIES}; fixed = true "
                           f"for the others)", f"boulders[{k}].fixed", source)
            if mesh is None:
                spec, start = _free_on_ground(body, b.free_mass(), surf)
            else:
                spec, start, mesh = _free_mesh(b, body, mesh, surf)
            surf.free.append(spec)
            surf.free_start.append(start)
            surf.free_meshes.append(mesh)
            surf.free_index.append(k)
            continue
        surf.bodies.append(body)
        surf.meshes.append(mesh)
    _CACHE[key] = surf
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return surf


def surface_for_case(case: Any) -> tuple[TerrainSurface | None, Terrain | None, Path | None]:
    """The surface of a case: a rigid terrain's ``terrain`` file, or an MPM case's soil
    block terrain. Returns ``(surface or None, terrain or None, terrain file or None)``."""
    tc = case.terrain
    name = getattr(tc, "terrain", None)
    if name is None:
        return None, None, None
    path = terrain_path(name, case.source)
    terrain = load_terrain(path)
    return terrain_surface(terrain, source=str(path), allow_free=getattr(tc, "kind", None) == "rigid"), terrain, path


# ----------------------------------------------------------------------------- coupled mode
#: footpad-boulder contact in the coupled mode (the rigid-ground defaults of a case)
BOULDER_CONTACT = {"normal": dict(law="hunt_crossley", stiffness=4.74e9, exponent=1.5, restitution=0.3),
                   "friction": dict(law="coulomb", mu=0.5)}
#: mass (kg) of a held boulder as the particle contact sees it (its friction share is 1)
HELD_MASS = 1.0e12


@dataclass
class CoupledTerrain:
    """What a shaped terrain adds to a coupled run: the lander's ``ground`` (the boulders'
    contact law; None without boulders) and ``surface`` (the boulders, which push the pads,
    and the soil's initial surface, which does not: the reference of the reported pad
    penetration; None on the plane), the footpad ``pad_axes`` (legs, 3) along the ground
    normal under each pad at release, and :meth:`colliders` (the boulders against the soil
    particles of a soil block, ``GridContact`` objects)."""

    ground: Any
    surface: Any
    pad_axes: np.ndarray
    bodies: list = field(default_factory=list)  # (shape, pivot) of each held boulder
    friction: float = 0.5

    def colliders(self, model: Any, device: Any) -> list:
        """The held boulders as colliders of the soil block of ``model`` (on ``device``):
        each a kinematic body at rest in penalty contact with the particles
        (:class:`~regolith_sim.coupling.particle_contact.ParticlePadContact`); none on the plane."""
        if not self.bodies:
            return []
        h = float(model.h)
        shapes = [make(h) for make, _ in self.bodies]
        pivots = np.array([pivot for _, pivot in self.bodies])
        held = FreePad(pivots, HELD_MASS, gravity=(0.0, 0.0, 0.0), kinematic=True, device=device)
        return [ParticlePadContact(held, shapes, np.tile([0.0, 0.0, 1.0], (len(shapes), 1)), model,
                                   friction=self.friction)]


def coupled_terrain(placement: Any, n_legs: int, lander_device: Any) -> CoupledTerrain:
    """The shaped ground of a coupled run (see :class:`CoupledTerrain`): ``placement`` of
    the lander (its ``surface``), the lander on ``lander_device``. Boulders are held in
    place: rigid ground for the pads (:data:`BOULDER_CONTACT`) and, through
    :meth:`CoupledTerrain.colliders`, kinematic bodies in penalty contact with the soil
    (Coulomb 0.5)."""
    surf = placement.surface
    axes = np.tile([0.0, 0.0, 1.0], (n_legs, 1))
    if surf is None:
        return CoupledTerrain(None, None, axes)
    if placement.pad_normals is not None:
        axes = np.asarray(placement.pad_normals, dtype=np.float64)[:n_legs].copy()
    reference = surf.params(lander_device, ground=True, solid=False)  # the pads' penetration below the soil surface
    if not surf.bodies:
        return CoupledTerrain(None, reference, axes)
    c = BOULDER_CONTACT
    ground = make_ground_params(make_normal_params(**c["normal"]), make_friction_params(**c["friction"]))
    bodies = []
    for body, mesh in zip(surf.bodies, surf.meshes):
        if mesh is None:
            bodies.append((lambda h, r=body.radius: sphere(r), np.asarray(body.centre, dtype=np.float64)))
        else:
            v = np.asarray(mesh.vertices, dtype=np.float64)
            lo, hi = v.min(axis=0), v.max(axis=0)
            base = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]])
            ext = float(np.max(hi - lo))
            faces = np.asarray(mesh.faces)
            bodies.append((lambda h, v=v - base, f=faces, e=ext: mesh_shape((v, f), reach=0.0,
                                                                          margin=max(h, 3.0 * e / 48.0 + 0.1 * e)),
                           base))
    return CoupledTerrain(ground, reference, axes, bodies, float(c["friction"]["mu"]))
