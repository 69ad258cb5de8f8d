"""The ground's shape in a terrain file: ``[topography]`` (a height map or a triangle
mesh) and ``[[boulders]]`` (rigid spheres or closed meshes on or in the ground).

Keys (lengths in m unless ``units`` says otherwise for the numbers *inside* a file)::

    [topography]
    kind = "height_map"        # | "mesh"
    file = "crater_5m.npy"     # relative to the terrain file: .npy, .csv/.txt (comma or
                               # whitespace separated), .tif/.tiff (GeoTIFF, needs rasterio);
                               # mesh: .obj, .stl, .ply (read by trimesh)
    units = "m"                # of the heights in a map / the vertex coordinates of a mesh:
                               # m | cm | mm | km
    scale = 1.0                # extra factor on them (-)
    spacing = 0.1              # m, node spacing of a map (one value, or [dx, dy]); a mesh is
                               # sampled onto a height grid of this spacing (default 0.05 m)
    origin = [-6.0, -6.0]      # m, x and y of the map's first sample (row 0, column 0);
                               # default: the map centred on x = y = 0
    z_offset = 0.0             # m, added to the map's heights
    offset = [0.0, 0.0, 0.0]   # m, added to a mesh's vertices (after units and scale)

    [[boulders]]
    shape = "sphere"           # | "mesh"
    diameter = 0.30            # m (sphere)
    # file = "rock.stl"; units = "m"; scale = 1.0; rotation_deg = [0, 0, 0]   (mesh)
    position = [0.9, 0.0]      # m, x and y of its centre (a mesh: of its bounding box)
    embedment = 0.05           # m, its lowest point this far below the ground at position
    fixed = true               # false: a free sphere on rigid ground (below)
    # density = 2700.0         # kg/m^3 of a free boulder (default 2700, basalt); or
    # mass = 38.2              # kg (not both)

A free boulder (``fixed = false``, rigid-ground cases only) is a solid sphere or a closed
mesh of uniform density resting on the ground (``embedment = 0``) that the footpads push
and that rolls, tips and slides on the ground under gravity; its mass is ``mass`` or
``density`` times its volume.

A map's rows run along +y, its columns along +x: ``heights[row, col]`` is the ground
height at ``x = origin[0] + col dx``, ``y = origin[1] + row dy`` (a GeoTIFF's rows run
north to south and are flipped). The heights are in the simulation frame: along z of the
slope frame on a sloped terrain, up elsewhere. No physics here; the surface is built by
``regolith_sim.touchdown.surface``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator

from .base import StrictModel

__all__ = ["UNIT_FACTORS", "Topography", "Boulder", "resolve_file", "DEFAULT_BOULDER_DENSITY", "DENSITY_RANGE",
           "MASS_RANGE"]

#: file units and their length in m
UNIT_FACTORS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "km": 1000.0}

#: kg/m^3, density of a free boulder without ``density`` or ``mass``: basalt (2700-3000;
#: lunar mare basalt rock ~3000, vesicular pieces less), rounded down to the common 2700
DEFAULT_BOULDER_DENSITY = 2700.0
#: kg/m^3, allowed density of a free boulder (pumice to iron-rich rock, with margin)
DENSITY_RANGE = (100.0, 20000.0)
#: kg, allowed mass of a free boulder
MASS_RANGE = (1.0e-3, 1.0e8)

MAP_SUFFIXES = (".npy", ".csv", ".txt", ".tif", ".tiff")
MESH_SUFFIXES = (".obj", ".stl", ".ply")

Units = Literal["m", "cm", "mm", "km"]


def _finite(v: float, name: str) -> float:
    if not math.isfinite(v):
        raise ValueError(f"{name} = {v} is not finite (allowed: a finite number)")
    return v


class Topography(StrictModel):
    """The ground surface as a height map or a triangle mesh (see the module text)."""

    kind: Literal["height_map", "mesh"] = Field(description="height_map | mesh")
    file: str = Field(min_length=1, description="relative to the terrain file")
    units: Units = Field("m", description="of the heights (map) or vertex coordinates (mesh) in the file")
    scale: float = Field(1.0, gt=0.0, le=1.0e6, description="- extra factor on the file's numbers")
    spacing: float | tuple[float, float] | None = Field(
        None, description="m, node spacing of a map ([dx, dy] or one value); mesh: of its height grid (0.05)")
    origin: tuple[float, float] | None = Field(None, description="m, x, y of the map's first sample (default: "
                                                                 "centred on 0)")
    z_offset: float = Field(0.0, ge=-1.0e4, le=1.0e4, description="m, added to a map's heights")
    offset: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="m, added to a mesh's vertices")

    @field_validator("spacing")
    @classmethod
    def _spacing(cls, v):
        if v is None:
            return v
        vals = (v, v) if isinstance(v, (int, float)) else tuple(v)
        for s in vals:
            if not (math.isfinite(s) and 1.0e-4 <= s <= 100.0):
                raise ValueError(f"{s} m is out of range (allowed: 1e-4 <= spacing <= 100 m)")
        return (float(vals[0]), float(vals[1]))

    @field_validator("origin", "offset")
    @classmethod
    def _finite_xyz(cls, v):
        if v is not None:
            for c in v:
                _finite(c, "coordinate")
                if abs(c) > 1.0e5:
                    raise ValueError(f"{c} m is out of range (allowed: |value| <= 1e5 m)")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> "Topography":
        suffix = Path(self.file).suffix.lower()
        if self.kind == "height_map":
            if suffix not in MAP_SUFFIXES:
                raise ValueError(f"file: {suffix or 'no suffix'} is no height-map format "
                                 f"(allowed: {', '.join(MAP_SUFFIXES)})")
            if self.spacing is None and suffix not in (".tif", ".tiff"):
                raise ValueError("spacing: a height map needs its node spacing (allowed: m, e.g. spacing = 0.1)")
            if self.offset != (0.0, 0.0, 0.0):
                raise ValueError("offset: applies to a mesh (allowed: origin and z_offset for a height map)")
        else:
            if suffix not in MESH_SUFFIXES:
                raise ValueError(f"file: {suffix or 'no suffix'} is no mesh format (allowed: {', '.join(MESH_SUFFIXES)})")
            if self.origin is not None or self.z_offset != 0.0:
                raise ValueError("origin/z_offset: apply to a height map (allowed: offset for a mesh)")
        return self

    @property
    def length_factor(self) -> float:
        """m per number in the file (``units`` times ``scale``)."""
        return UNIT_FACTORS[self.units] * self.scale

    def grid_spacing(self) -> tuple[float, float] | None:
        """(dx, dy) m: the map's spacing, a mesh's height grid (default 0.05 m)."""
        if self.spacing is None:
            return (0.05, 0.05) if self.kind == "mesh" else None
        return tuple(self.spacing)  # type: ignore[return-value]


class Boulder(StrictModel):
    """A rigid boulder: a sphere or a closed mesh, on or partly in the ground."""

    shape: Literal["sphere", "mesh"] = Field(description="sphere | mesh")
    diameter: float | None = Field(None, gt=0.0, le=50.0, description="m (sphere)")
    file: str | None = Field(None, min_length=1, description="mesh file relative to the terrain file (mesh)")
    units: Units = Field("m", description="of the mesh's vertex coordinates")
    scale: float = Field(1.0, gt=0.0, le=1.0e6, description="- extra factor on the mesh's coordinates")
    rotation_deg: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="deg, yaw, pitch, roll of a "
                                                                                  "mesh (z, y, x axes)")
    position: tuple[float, float] = Field(description="m, x, y of its centre (a mesh: its bounding box's)")
    embedment: float = Field(0.0, ge=0.0, le=50.0, description="m, depth of its lowest point below the ground")
    fixed: bool = Field(True, description="held in place; false: a free boulder on rigid ground")
    density: float | None = Field(None, description="kg/m^3, of a free boulder (default 2700)")
    mass: float | None = Field(None, description="kg, of a free boulder (instead of density)")

    @field_validator("position")
    @classmethod
    def _pos(cls, v):
        for c in v:
            _finite(c, "position")
            if abs(c) > 1.0e5:
                raise ValueError(f"{c} m is out of range (allowed: |x|, |y| <= 1e5 m)")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> "Boulder":
        self._check_free()
        if self.shape == "sphere":
            if self.diameter is None:
                raise ValueError("diameter: a sphere needs its diameter (allowed: 0 < diameter <= 50 m)")
            if self.file is not None:
                raise ValueError("file: a sphere takes a diameter, no file (allowed: shape = \"mesh\" for a file)")
            if self.embedment >= self.diameter:
                raise ValueError(f"embedment: {self.embedment} m buries the sphere of {self.diameter} m "
                                 f"(allowed: 0 <= embedment < diameter)")
        else:
            if self.file is None:
                raise ValueError("file: a mesh boulder needs its file (allowed: .obj, .stl, .ply)")
            if Path(self.file).suffix.lower() not in MESH_SUFFIXES:
                raise ValueError(f"file: {Path(self.file).suffix or 'no suffix'} is no mesh format "
                                 f"(allowed: {', '.join(MESH_SUFFIXES)})")
            if self.diameter is not None:
                raise ValueError("diameter: applies to a sphere (allowed: units/scale for a mesh)")
        return self

    def _check_free(self) -> None:
        if self.fixed:
            for name in ("density", "mass"):
                if getattr(self, name) is not None:
                    raise ValueError(f"{name}: applies to a free boulder (allowed: fixed = false with {name}, "
                                     f"or no {name})")
            return
        if self.embedment != 0.0:
            raise ValueError(f"embedment: {self.embedment} m; a free boulder rests on the ground (allowed: "
                             f"embedment = 0 with fixed = false)")
        if self.density is not None and self.mass is not None:
            raise ValueError("mass: a free boulder takes density or mass, not both (allowed: one of them)")
        if self.density is not None:
            lo, hi = DENSITY_RANGE
            if not (math.isfinite(self.density) and lo <= self.density <= hi):
                raise ValueError(f"density: {self.density} kg/m^3 is out of range (allowed: {lo:g} <= density "
                                 f"<= {hi:g} kg/m^3)")
        if self.mass is not None:
            lo, hi = MASS_RANGE
            if not (math.isfinite(self.mass) and lo <= self.mass <= hi):
                raise ValueError(f"mass: {self.mass} kg is out of range (allowed: {lo:g} <= mass <= {hi:g} kg)")

    @property
    def length_factor(self) -> float:
        return UNIT_FACTORS[self.units] * self.scale

    def free_mass(self, volume: float | None = None) -> float:
        """kg, mass of a free boulder: ``mass``, or ``density`` (default
        :data:`DEFAULT_BOULDER_DENSITY`) times its volume (m^3; a sphere's from its
        diameter, a mesh's given)."""
        if self.mass is not None:
            return float(self.mass)
        rho = DEFAULT_BOULDER_DENSITY if self.density is None else float(self.density)
        if volume is None:
            volume = math.pi * float(self.diameter) ** 3 / 6.0
        return rho * float(volume)


def resolve_file(name: str, base_dir: str | Path | None) -> str:
    """``name`` relative to ``base_dir`` (the terrain file's folder) as an absolute path;
    an absolute ``name`` stays."""
    p = Path(name)
    if not p.is_absolute() and base_dir is not None:
        p = Path(base_dir) / p
    return str(p.resolve())
