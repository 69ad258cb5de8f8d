"""Rigid-impactor files (``kind = "impact"``): a rigid body of given shape, mass and speed
dropped (or pushed) vertically onto a flat MPM soil block under any gravity; the soil's
force on it, its penetration and its velocity are the outputs (the run is
``regolith_sim.touchdown.impact``). SI units, except the soil's file units (deg, kPa)::

    kind = "impact"
    name = "steel_sphere_h20"
    description = "1-inch steel sphere dropped 0.2 m into loose glass beads"
    gravity = 9.81               # m/s^2, along -z
    duration = 0.3               # s of simulated time at most (the run stops earlier once the body has stopped)
    soil = "soil1"               # preset name, a *.toml soil file (relative to this file) or an inline table

    [impactor]
    shape = "sphere"             # sphere | cylinder | cone | disc | footpad
    diameter = 0.0254            # m (footpad: its projected diameter)
    # length = 0.05              # m, cylinder: along the axis
    # height = 0.03              # m, cone: apex (down) to base
    # thickness = 0.02           # m, disc: plate thickness; footpad: its plate (default 0.01)
    # sphere_radius = 0.36       # m, footpad: radius of its spherical bottom
    # lander = "cel_study"       # footpad: take its geometry and mass from this lander's leg 1
    density = 7800.0             # kg/m^3 (mass = density x the shape's volume), or
    # mass = 0.0669              # kg
    drop_height = 0.2            # m, free fall from rest to the surface (speed = sqrt(2 g h)), or
    # speed = 1.98               # m/s, downwards, when the lowest point reaches the surface
    # gap = 0.002                # m, lowest point above the surface at release (default: half a cell; pushed: 0)
    # motion = "pushed"          # free (default) | pushed: moved down at `speed`, no gravity on it
    # push_depth = 0.06          # m, pushed: penetration at which the run ends

    [contact]                    # impactor-soil penalty contact on the particles
    friction = 0.29              # Coulomb coefficient delta (-)
    stiffness_scale = 1.0        # alpha in k = alpha E d_p per particle (-)
    damping_ratio = 0.2          # of critical on the particle mass (-)
    omega_dt_max = 1.0           # cap of the body-soil omega dt (-; a body alone on the soil)

    [block]                      # the soil block (the whole problem; quarter symmetry models a quarter of it)
    size = [0.2, 0.2]            # m, horizontal extent [Lx, Ly] (default: 8 impactor diameters)
    depth = 0.12                 # m (default: 5 diameters)
    resolution = "fine"          # a name of `resolutions` (default names: coarse D/4, fine D/8, finer D/16, finest D/32)
    # cell_size = 0.003175       # m, replaces `resolution`
    # resolutions = { a = 0.005 }  # m, own names (replace the defaults)
    ppc = 2                      # particles per cell per direction
    symmetry = "quarter"         # quarter | half | none
    sides = "absorbing"          # outer vertical faces: absorbing | roller | fixed | free
    bottom = "fixed"             # absorbing | roller | fixed | free
    initial_stress = "settle"    # settle (geostatic, then a damped settling stage) | geostatic (as it is)

    [integrator]
    cfl = 0.3                    # CFL factor of the MPM time step (-)
    bulk_viscosity = [0.42, 1.6] # linear and quadratic bulk viscosity of the soil (-; the solver's defaults)

    [stop]                       # free motion only
    at_rest = true               # end the run once the body has stopped (below)
    rest_speed_ratio = 0.01      # stopped: speed below this fraction of the impact speed (-)
    after_rest_ratio = 0.5       # run on for this fraction of the contact-to-stop time (-), at least 2 ms

    [output]
    timeseries_rate = 20000.0    # rows per simulated second (force: mean over each row's interval)
    plots = true

Block lengths are rounded up to whole cells of the modelled part. A bad value is one
:class:`ConfigError` line naming the file, the field and the allowed range.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal, Union

from pydantic import Field, field_validator, model_validator

from .base import StrictModel, read_toml
from .errors import ConfigError
from .lander import load_lander
from .soil import Soil, load_soil

__all__ = ["SHAPES", "DEFAULT_CELLS_PER_DIAMETER", "ImpactorConfig", "ImpactContactConfig", "ImpactBlockConfig",
           "ImpactIntegratorConfig", "ImpactStopConfig", "ImpactOutputConfig", "ImpactCaseConfig",
           "parse_impact", "load_impact", "shape_volume"]

SHAPES = ("sphere", "cylinder", "cone", "disc", "footpad")
DEFAULT_CELLS_PER_DIAMETER: dict[str, int] = {"coarse": 4, "fine": 8, "finer": 16, "finest": 32}
"""Default resolution names: cell size = impactor diameter / this number."""

BoundaryKind = Literal["free", "fixed", "roller", "absorbing"]

#: dimensions each shape needs (m); the others must be left out
_NEEDS = {"sphere": ("diameter",), "cylinder": ("diameter", "length"), "cone": ("diameter", "height"),
          "disc": ("diameter", "thickness"), "footpad": ()}
_DIMS = ("diameter", "length", "height", "thickness", "sphere_radius")


def shape_volume(shape: str, diameter: float, length: float | None = None, height: float | None = None,
                 thickness: float | None = None, sphere_radius: float | None = None) -> float:
    """Volume (m³) of an impactor shape (footpad: the spherical cap inside the cylinder of
    its diameter plus its plate)."""
    a = 0.5 * diameter
    if shape == "sphere":
        return math.pi * diameter**3 / 6.0
    if shape == "cylinder":
        return math.pi * a * a * float(length)
    if shape == "cone":
        return math.pi * a * a * float(height) / 3.0
    if shape == "disc":
        return math.pi * a * a * float(thickness)
    if shape == "footpad":
        R = float(sphere_radius)
        hc = R - math.sqrt(max(R * R - a * a, 0.0))
        return math.pi * hc * hc * (3.0 * R - hc) / 3.0 + math.pi * a * a * float(thickness)
    raise ValueError(f"shape {shape!r} (allowed: {' | '.join(SHAPES)})")


class ImpactorConfig(StrictModel):
    """The rigid impactor: shape, size, mass, speed. Lengths in m."""

    shape: Literal["sphere", "cylinder", "cone", "disc", "footpad"]
    diameter: float | None = Field(None, gt=0.0, le=20.0, description="m (footpad: projected diameter)")
    length: float | None = Field(None, gt=0.0, le=50.0, description="m, cylinder length along the axis")
    height: float | None = Field(None, gt=0.0, le=50.0, description="m, cone height (apex down)")
    thickness: float | None = Field(None, gt=0.0, le=5.0, description="m, disc or footpad plate thickness")
    sphere_radius: float | None = Field(None, gt=0.0, le=50.0, description="m, footpad: radius of its spherical bottom")
    lander: str | None = Field(None, min_length=1, description="footpad: geometry and mass of leg 1's footpad of this lander")
    mass: float | None = Field(None, gt=0.0, le=1.0e6, description="kg")
    density: float | None = Field(None, gt=0.0, le=1.0e5, description="kg/m^3 (mass = density x volume)")
    speed: float | None = Field(None, ge=0.0, le=1000.0,
                                description="m/s downwards when the lowest point reaches the surface (pushed: the push speed)")
    drop_height: float | None = Field(None, ge=0.0, le=1.0e4, description="m, free fall from rest to the surface")
    gap: float | None = Field(None, ge=0.0, le=10.0, description="m, lowest point above the surface at release (default: half a cell; pushed: 0)")
    motion: Literal["free", "pushed"] = Field("free", description="free | pushed (moved down at `speed`, forces ignored)")
    push_depth: float | None = Field(None, gt=0.0, le=50.0, description="m, pushed: penetration at which the run ends")

    @model_validator(mode="after")
    def _check(self) -> "ImpactorConfig":
        s = self.shape
        if s == "footpad":
            if self.lander is None:
                for k in ("diameter", "sphere_radius"):
                    if getattr(self, k) is None:
                        raise ValueError(f"a footpad needs {k} (m), or lander = a lander file whose footpad it takes")
            for k in ("length", "height"):
                if getattr(self, k) is not None:
                    raise ValueError(f"{k} does not apply to shape = 'footpad' (allowed: leave it out)")
            if self.diameter is not None and self.sphere_radius is not None and self.diameter > 2.0 * self.sphere_radius:
                raise ValueError(f"diameter {self.diameter:g} m must be <= 2 sphere_radius = "
                                 f"{2.0 * self.sphere_radius:g} m")
        else:
            if self.lander is not None:
                raise ValueError("lander goes with shape = 'footpad' (allowed: leave it out)")
            for k in _NEEDS[s]:
                if getattr(self, k) is None:
                    raise ValueError(f"shape = {s!r} needs {k} (m)")
            for k in _DIMS:
                if k not in _NEEDS[s] and getattr(self, k) is not None:
                    raise ValueError(f"{k} does not apply to shape = {s!r} (allowed: {', '.join(_NEEDS[s])})")
        if self.mass is not None and self.density is not None:
            raise ValueError("give mass (kg) or density (kg/m^3), not both")
        if self.mass is None and self.density is None and not (s == "footpad" and self.lander is not None):
            raise ValueError("give mass (kg) or density (kg/m^3)")
        if self.motion == "free":
            if self.push_depth is not None:
                raise ValueError("push_depth goes with motion = 'pushed' (allowed: leave it out)")
            if (self.speed is None) == (self.drop_height is None):
                raise ValueError("give speed (m/s at the surface) or drop_height (m), one of them")
        else:
            if self.drop_height is not None:
                raise ValueError("drop_height goes with motion = 'free' (allowed: speed = the push speed)")
            if not (self.speed is not None and self.speed > 0.0):
                raise ValueError("motion = 'pushed' needs speed > 0 (m/s, the push speed)")
            if self.push_depth is None:
                raise ValueError("motion = 'pushed' needs push_depth (m)")
        return self


class ImpactContactConfig(StrictModel):
    """Penalty contact between the impactor and the soil particles
    (``regolith_sim.coupling.particle_contact``)."""

    friction: float = Field(0.3, ge=0.0, le=5.0, description="- Coulomb coefficient delta")
    stiffness_scale: float = Field(1.0, gt=0.0, le=100.0, description="- alpha in k = alpha E d_p")
    damping_ratio: float = Field(0.2, ge=0.0, le=1.0, description="- of critical on the particle mass")
    omega_dt_max: float | None = Field(1.0, gt=0.0, le=2.0, description="- cap of the body-soil omega dt (None: no cap)")


class ImpactBlockConfig(StrictModel):
    """The soil block of the whole problem (lengths in m)."""

    size: tuple[float, float] | None = Field(None, description="m, [Lx, Ly] of the whole problem (default: 8 diameters)")
    depth: float | None = Field(None, gt=0.0, le=1000.0, description="m (default: 5 diameters)")
    resolution: str = Field("fine", min_length=1, description="a name of `resolutions`")
    cell_size: float | None = Field(None, gt=0.0, le=10.0, description="m, replaces `resolution`")
    resolutions: dict[str, float] | None = Field(
        None, description="m per name (default: coarse, fine, finer, finest = diameter / 4, 8, 16, 32)")
    ppc: int = Field(2, ge=1, le=4, description="particles per cell per direction")
    symmetry: Literal["quarter", "half", "none"] = Field("quarter", description="quarter | half | none")
    sides: BoundaryKind = Field("absorbing", description="outer vertical faces")
    bottom: BoundaryKind = Field("fixed", description="bottom face")
    initial_stress: Literal["settle", "geostatic"] = Field(
        "settle", description="settle (geostatic, then damped settling) | geostatic (as it is)")

    @field_validator("size")
    @classmethod
    def _size(cls, v: tuple[float, float] | None) -> tuple[float, float] | None:
        for k, L in enumerate(v or ()):
            if not (0.0 < L <= 1.0e4 and math.isfinite(L)):
                raise ValueError(f"[{k}] = {L} m is out of range (allowed: 0 < L <= 10000 m)")
        return v

    @field_validator("resolutions")
    @classmethod
    def _res(cls, v: dict[str, float] | None) -> dict[str, float] | None:
        if v is not None:
            if not v:
                raise ValueError("empty (allowed: at least one name = cell size in m)")
            for name, h in v.items():
                if not (0.0 < h <= 10.0 and math.isfinite(h)):
                    raise ValueError(f"{name} = {h} m is out of range (allowed: 0 < cell size <= 10 m)")
        return v

    @model_validator(mode="after")
    def _check(self) -> "ImpactBlockConfig":
        if self.resolutions is not None:
            if self.cell_size is None and self.resolution not in self.resolutions:
                raise ValueError(f"resolution {self.resolution!r} is not in resolutions "
                                 f"(allowed: {', '.join(self.resolutions)})")
        elif self.cell_size is None and self.resolution not in DEFAULT_CELLS_PER_DIAMETER:
            raise ValueError(f"resolution {self.resolution!r} (allowed: {', '.join(DEFAULT_CELLS_PER_DIAMETER)}, "
                             "or give resolutions / cell_size)")
        return self


class ImpactIntegratorConfig(StrictModel):
    cfl: float = Field(0.3, gt=0.0, le=1.0, description="- CFL factor of the MPM time step")
    bulk_viscosity: tuple[float, float] = Field(
        (0.42, 1.6), description="- [linear, quadratic] bulk viscosity coefficients of the soil (0: off)")

    @field_validator("bulk_viscosity")
    @classmethod
    def _bv(cls, v: tuple[float, float]) -> tuple[float, float]:
        for k, b in enumerate(v):
            if not (0.0 <= b <= 10.0):
                raise ValueError(f"[{k}] = {b} is out of range (allowed: 0 <= b <= 10)")
        return v


class ImpactStopConfig(StrictModel):
    """When a free drop ends before ``duration``."""

    at_rest: bool = Field(True, description="end the run once the body has stopped")
    rest_speed_ratio: float = Field(0.01, gt=0.0, lt=1.0, description="- stopped: speed below this fraction of the impact speed")
    after_rest_ratio: float = Field(0.5, ge=0.0, le=100.0,
                                    description="- run on for this fraction of the contact-to-stop time (at least 2 ms)")


class ImpactOutputConfig(StrictModel):
    timeseries_rate: float = Field(20000.0, gt=0.0, le=1.0e7, description="rows per simulated second")
    plots: bool = Field(True, description="write the PNG plots")


class ImpactCaseConfig(StrictModel):
    """A rigid-impactor case (layout in the module text)."""

    kind: Literal["impact"]
    name: str = Field(min_length=1, max_length=120)
    description: str = ""
    gravity: float = Field(1.62, gt=0.0, le=100.0, description="m/s^2, along -z")
    duration: float = Field(1.0, gt=0.0, le=600.0, description="s of simulated time at most")
    soil: Union[str, dict[str, Any]] = Field(description="preset name, *.toml soil file or inline soil table")
    impactor: ImpactorConfig
    contact: ImpactContactConfig = ImpactContactConfig()
    block: ImpactBlockConfig = ImpactBlockConfig()
    integrator: ImpactIntegratorConfig = ImpactIntegratorConfig()
    stop: ImpactStopConfig = ImpactStopConfig()
    output: ImpactOutputConfig = ImpactOutputConfig()
    device: str | None = None

    _source: str | None = None
    _soil: Soil | None = None
    _pad: dict[str, float] | None = None

    @property
    def source(self) -> str | None:
        return self._source

    # -- resolved values ----------------------------------------------------------------
    @property
    def soil_config(self) -> Soil:
        """The soil (file units; :meth:`Soil.si` for SI)."""
        if self._soil is None:
            self._soil = load_soil(self.soil, source=self._source, prefix="soil")
        return self._soil

    def _footpad(self) -> dict[str, float]:
        if self._pad is None:
            imp = self.impactor
            pad: dict[str, float] = {}
            if imp.lander is not None:
                try:
                    fp = load_lander(imp.lander, relative_to=self._source).legs[0].footpad
                except ConfigError as exc:
                    raise ConfigError(f"lander {imp.lander!r}: {exc}", field="impactor.lander",
                                      source=self._source) from None
                pad = dict(diameter=fp.diameter, sphere_radius=fp.sphere_radius, thickness=fp.thickness,
                           mass=fp.mass)
            for k in ("diameter", "sphere_radius", "thickness"):
                if getattr(imp, k) is not None:
                    pad[k] = float(getattr(imp, k))
            pad.setdefault("thickness", 0.01)
            if pad["diameter"] > 2.0 * pad["sphere_radius"]:
                raise ConfigError(f"diameter {pad['diameter']:g} m > 2 sphere_radius = {2 * pad['sphere_radius']:g} m "
                                  "(allowed: diameter <= 2 sphere_radius)", field="impactor.diameter",
                                  source=self._source)
            self._pad = pad
        return self._pad

    def dimensions(self) -> dict[str, float]:
        """The shape's dimensions (m) after the footpad's lander defaults."""
        imp = self.impactor
        if imp.shape == "footpad":
            p = self._footpad()
            return {k: p[k] for k in ("diameter", "sphere_radius", "thickness")}
        return {k: float(getattr(imp, k)) for k in _NEEDS[imp.shape]}

    @property
    def diameter(self) -> float:
        """Largest diameter of the impactor (m): the reference length of cell sizes and the block."""
        return float(self.dimensions()["diameter"])

    @property
    def volume(self) -> float:
        """m³."""
        return shape_volume(self.impactor.shape, **self.dimensions())

    @property
    def mass(self) -> float:
        """kg: the given mass, density × volume, or the lander's footpad mass."""
        imp = self.impactor
        if imp.mass is not None:
            return float(imp.mass)
        if imp.density is not None:
            return float(imp.density) * self.volume
        return float(self._footpad()["mass"])

    @property
    def impact_speed(self) -> float:
        """m/s downwards when the lowest point reaches the surface (pushed: the push speed)."""
        imp = self.impactor
        if imp.speed is not None:
            return float(imp.speed)
        return math.sqrt(2.0 * self.gravity * float(imp.drop_height))

    def resolutions(self) -> dict[str, float]:
        """Cell size (m) per resolution name."""
        if self.block.resolutions is not None:
            return {k: float(v) for k, v in self.block.resolutions.items()}
        D = self.diameter
        return {k: D / n for k, n in DEFAULT_CELLS_PER_DIAMETER.items()}

    def cell_size_for(self, resolution: str | None = None) -> float:
        """Cell size (m) of ``resolution`` (a name of :meth:`resolutions`), else the file's."""
        res = self.resolutions()
        if resolution is not None:
            if resolution not in res:
                raise ConfigError(f"unknown resolution {resolution!r} (allowed: {', '.join(res)})",
                                  field="block.resolution", source=self._source)
            return res[resolution]
        if self.block.cell_size is not None:
            return float(self.block.cell_size)
        if self.block.resolution not in res:
            raise ConfigError(f"unknown resolution {self.block.resolution!r} (allowed: {', '.join(res)})",
                              field="block.resolution", source=self._source)
        return res[self.block.resolution]

    def block_size(self) -> tuple[float, float, float]:
        """``(Lx, Ly, depth)`` of the whole problem (m), before rounding to cells."""
        D = self.diameter
        lx, ly = self.block.size if self.block.size is not None else (8.0 * D, 8.0 * D)
        depth = self.block.depth if self.block.depth is not None else 5.0 * D
        return float(lx), float(ly), float(depth)

    def resolved(self) -> dict[str, Any]:
        d = self.model_dump(mode="json")
        d["soil"] = self.soil_config.resolved()
        lx, ly, dep = self.block_size()
        d["derived"] = {"dimensions_m": self.dimensions(), "volume_m3": self.volume, "mass_kg": self.mass,
                        "impact_speed_mps": self.impact_speed, "cell_size_m": self.cell_size_for(),
                        "cells_per_diameter": self.diameter / self.cell_size_for(),
                        "resolutions_m": self.resolutions(), "block_size_m": [lx, ly], "block_depth_m": dep}
        return d


def parse_impact(data: dict[str, Any], source: str | None = None) -> ImpactCaseConfig:
    """Validate an impact document; every error is one ConfigError line."""
    if isinstance(data, dict) and "kind" in data and data["kind"] != "impact":
        raise ConfigError(f"this is a {data['kind']!r} file, expected 'impact' (allowed: kind = \"impact\")",
                          field="kind", source=source)
    cfg = ImpactCaseConfig.parse(data, source=source)
    cfg._source = source
    cfg.soil_config  # validates the soil now (errors name it)
    D = cfg.diameter  # the footpad's lander is read here
    h = cfg.cell_size_for()
    lx, ly, dep = cfg.block_size()
    if h > 0.5 * D:
        raise ConfigError(f"cell size {h:g} m is more than half the impactor diameter {D:g} m "
                          f"(allowed: <= {0.5 * D:g} m)", field="block.cell_size", source=source)
    if min(lx, ly) < D:
        raise ConfigError(f"{min(lx, ly):g} m is narrower than the impactor diameter {D:g} m "
                          f"(allowed: >= {D:g} m)", field="block.size", source=source)
    imp = cfg.impactor
    if imp.motion == "pushed":
        if imp.push_depth >= dep:
            raise ConfigError(f"push_depth {imp.push_depth:g} m reaches the block depth {dep:g} m "
                              f"(allowed: < {dep:g} m)", field="impactor.push_depth", source=source)
        need = (imp.push_depth + (imp.gap or 0.0)) / imp.speed
        if cfg.duration < need:
            raise ConfigError(f"{cfg.duration:g} s is too short to push {imp.push_depth:g} m at {imp.speed:g} m/s "
                              f"(allowed: >= {need:.4g} s)", field="duration", source=source)
    return cfg


def load_impact(path: str | Path) -> ImpactCaseConfig:
    """Load and validate an impact file."""
    p = Path(path)
    return parse_impact(read_toml(p), source=str(p))
