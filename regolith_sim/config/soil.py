"""Soil definitions (``kind = "soil"``): Mohr-Coulomb regolith parameters.

File units follow the geotechnical literature and Table 2 of the reference study:
angles in degrees, cohesion ``cohesion`` and Young's modulus ``youngs_modulus`` in
**kPa**, density in kg/m³. Every derived property (``*_pa``, moduli, wave speeds,
``apex_tension``) is SI.

A soil can be given as

* a preset name: ``"soil1"``, ``"soil2"``, ``"soil3"`` (Table 2 of the reference study);
* an inline table, optionally starting from a preset and overriding some keys::

      soil = { preset = "soil3", dilatancy_angle = 10.0 }

* a soil file::

      kind = "soil"

      [soil]
      name = "dense_regolith"
      preset = "soil3"          # optional: start from a preset
      friction_angle = 50.0     # deg, 0 < phi' < 90
      cohesion = 2.0            # kPa, >= 0
      youngs_modulus = 400.0    # kPa, > 0
      poisson_ratio = 0.2       # -, 0 < nu < 0.5
      density = 1800.0          # kg/m^3, > 0
      dilatancy_angle = 0.0     # deg, 0 <= psi <= phi' (default 0)
      K0 = 0.3                  # -, 0 < K0 <= 3 (default 1 - sin phi', Jaky)
      relaxation_time = 0.0     # s, 0 <= tau <= 1: Duvaut-Lions viscoplastic regularisation
                                #   (default 0: rate-independent; docs/convergence.md)

No physics here: :meth:`Soil.si` is the one SI view of a soil (:class:`SoilSI`), from
which the solver's material is built (``regolith_sim.touchdown.soil_block.soil_material``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import ConfigDict, Field, PrivateAttr, ValidationInfo, field_validator, model_validator

from regolith_sim.data import builtin_file, builtin_names

from .base import StrictModel, read_toml
from .errors import ConfigError

__all__ = [
    "K0_MAX",
    "RELAXATION_TIME_MAX",
    "SOIL_PRESETS",
    "PRESET_NAMES",
    "Soil",
    "SoilSI",
    "soil_preset",
    "load_soil",
    "load_soil_file",
]

RELAXATION_TIME_MAX = 1.0
"""s, largest Duvaut–Lions relaxation time accepted in files: a touchdown lasts about
0.1 s, and a τ of that order turns the soil into a viscous fluid over the event."""

K0_MAX = 3.0
"""Upper bound of the at-rest earth pressure coefficient K0 accepted in files. Heavily
over-consolidated soils reach K0 of about 2-3; larger values would put the initial
state at or beyond passive failure (Kp = tan²(45° + φ′/2), 3.0 at φ′ = 30°) for all
but the strongest soils."""

def _load_presets() -> dict[str, dict[str, Any]]:
    presets = {}
    for name in builtin_names("soils"):
        path = builtin_file("soils", name)
        presets[name] = dict(read_toml(path)["soil"])
    return presets


SOIL_PRESETS: dict[str, dict[str, Any]] = _load_presets()
"""Table 2 of the reference study, in file units (deg, kPa, kg/m³): the package's
``data/soils/<name>.toml`` files."""

PRESET_NAMES: tuple[str, ...] = tuple(SOIL_PRESETS)

PresetName = Literal[PRESET_NAMES]  # type: ignore[valid-type]


def _range_error(allowed: str) -> ValueError:
    return ValueError(f"out of range (allowed: {allowed})")


@dataclass(frozen=True)
class SoilSI:
    """The SI view of a :class:`Soil` (:meth:`Soil.si`): what the soil block and the
    solver's material are built from. Angles in deg, moduli and cohesion in Pa."""

    name: str
    friction_angle_deg: float
    """φ′ (deg)."""
    cohesion_pa: float
    """c′ (Pa)."""
    youngs_modulus_pa: float
    """E (Pa)."""
    poisson_ratio: float
    """ν (-)."""
    density: float
    """ρ (kg/m³)."""
    dilatancy_angle_deg: float
    """ψ (deg)."""
    K0: float
    """σ′h/σ′v at rest (-), after the Jaky default."""
    relaxation_time_s: float = 0.0
    """Duvaut–Lions viscoplastic relaxation time τ (s); 0: rate-independent."""

    @property
    def shear_modulus_pa(self) -> float:
        """G = E / (2 (1 + ν)) in Pa."""
        return self.youngs_modulus_pa / (2.0 * (1.0 + self.poisson_ratio))


class Soil(StrictModel):
    """A linear-elastic, perfectly plastic Mohr-Coulomb soil (file units, see module doc).

    Immutable (the K0 default depends on φ′): use :meth:`with_changes` for a variant.
    """

    model_config = ConfigDict(frozen=True)
    _input: dict = PrivateAttr(default_factory=dict)

    preset: PresetName | None = None
    """preset the values start from (``soil1``, ``soil2``, ``soil3``); the other keys
    override it."""
    name: str | None = None
    """label of the soil; default: the preset name, else ``"custom"``."""
    description: str = ""
    """free text."""
    friction_angle: float = Field(strict=True, allow_inf_nan=False)
    """effective friction angle φ′ (deg), 0 < φ′ < 90."""
    cohesion: float = Field(strict=True, allow_inf_nan=False)
    """effective cohesion c′ (kPa), >= 0."""
    youngs_modulus: float = Field(strict=True, allow_inf_nan=False)
    """Young's modulus E (kPa), > 0."""
    poisson_ratio: float = Field(strict=True, allow_inf_nan=False)
    """Poisson's ratio ν (-), 0 < ν < 0.5."""
    density: float = Field(strict=True, allow_inf_nan=False)
    """bulk density ρ (kg/m³), > 0."""
    dilatancy_angle: float = Field(0.0, strict=True, allow_inf_nan=False)
    """dilatancy angle ψ (deg), 0 <= ψ <= φ′; ψ < φ′ is non-associated flow (default 0)."""
    K0: float | None = Field(None, strict=True, allow_inf_nan=False, validate_default=True)
    """at-rest earth pressure coefficient σ′h/σ′v (-), 0 < K0 <= 3; default 1 - sin φ′ (Jaky)."""
    relaxation_time: float = Field(0.0, strict=True, allow_inf_nan=False)
    """Duvaut–Lions viscoplastic relaxation time τ (s), 0 <= τ <= 1: the stress relaxes
    towards the Mohr–Coulomb surface with τ instead of returning at once, which gives the
    plastic flow a rate and its shear bands a width (docs/convergence.md); default 0:
    rate-independent."""

    # -- presets ---------------------------------------------------------------------
    @model_validator(mode="before")
    @classmethod
    def _apply_preset(cls, data: Any) -> Any:
        """Fill missing keys from ``preset``; an unknown preset is left to the field check."""
        if isinstance(data, dict) and isinstance(data.get("preset"), str) and data["preset"] in SOIL_PRESETS:
            base = dict(SOIL_PRESETS[data["preset"]])
            overrides = [k for k in data if k not in ("preset", "name", "description")]
            if overrides and "name" not in data:
                base["name"] = f"{data['preset']}+" + ",".join(sorted(overrides))
            if overrides and "description" not in data:
                base["description"] = base["description"] + " (modified: " + ", ".join(sorted(overrides)) + ")"
            base.update(data)
            return base
        return data

    @model_validator(mode="wrap")
    @classmethod
    def _keep_input(cls, data: Any, handler: Any) -> "Soil":
        soil = handler(data)
        if isinstance(data, dict):
            soil._input = dict(data)
        return soil

    # -- field checks ------------------------------------------------------------------
    @field_validator("friction_angle")
    @classmethod
    def _check_phi(cls, v: float) -> float:
        if not (0.0 < v < 90.0):
            raise _range_error("0 < friction_angle < 90 deg")
        return v

    @field_validator("cohesion")
    @classmethod
    def _check_c(cls, v: float) -> float:
        if not (v >= 0.0):
            raise _range_error("cohesion >= 0 kPa")
        return v

    @field_validator("youngs_modulus")
    @classmethod
    def _check_e(cls, v: float) -> float:
        if not (v > 0.0):
            raise _range_error("youngs_modulus > 0 kPa")
        return v

    @field_validator("poisson_ratio")
    @classmethod
    def _check_nu(cls, v: float) -> float:
        if not (0.0 < v < 0.5):
            raise _range_error("0 < poisson_ratio < 0.5")
        return v

    @field_validator("density")
    @classmethod
    def _check_rho(cls, v: float) -> float:
        if not (v > 0.0):
            raise _range_error("density > 0 kg/m^3")
        return v

    @field_validator("dilatancy_angle")
    @classmethod
    def _check_psi(cls, v: float, info: ValidationInfo) -> float:
        phi = info.data.get("friction_angle")
        if phi is None:  # friction_angle itself is invalid and reported
            if not (v >= 0.0):
                raise _range_error("0 <= dilatancy_angle <= friction_angle")
            return v
        if not (0.0 <= v <= phi):
            raise _range_error(f"0 <= dilatancy_angle <= friction_angle = {phi:g} deg")
        return v

    @field_validator("relaxation_time")
    @classmethod
    def _check_tau(cls, v: float) -> float:
        if not (0.0 <= v <= RELAXATION_TIME_MAX):
            raise _range_error(f"0 <= relaxation_time <= {RELAXATION_TIME_MAX:g} s")
        return v

    @field_validator("K0")
    @classmethod
    def _check_k0(cls, v: float | None, info: ValidationInfo) -> float | None:
        if v is None:
            phi = info.data.get("friction_angle")
            return None if phi is None else 1.0 - math.sin(math.radians(phi))
        if not (0.0 < v <= K0_MAX):
            raise _range_error(f"0 < K0 <= {K0_MAX:g}")
        return v

    @model_validator(mode="after")
    def _default_name(self) -> "Soil":
        if self.name is None:
            object.__setattr__(self, "name", self.preset or "custom")
        return self

    # -- parsing -------------------------------------------------------------------------
    @classmethod
    def parse(cls, data: Any, source: str | None = None, prefix: str = "soil") -> "Soil":
        """Validate an inline table (``prefix`` names it in errors, default ``soil``)."""
        if not isinstance(data, dict):
            raise ConfigError(f"expected a table of soil keys, got {type(data).__name__} "
                              f"(allowed: a table, or one of {', '.join(PRESET_NAMES)})",
                              field=prefix or None, source=source)
        if "preset" in data and not (isinstance(data["preset"], str) and data["preset"] in SOIL_PRESETS):
            raise ConfigError(f"unknown preset {data['preset']!r} (allowed: {', '.join(PRESET_NAMES)})",
                              field=f"{prefix}.preset" if prefix else "preset", source=source)
        return super().parse(data, source=source, prefix=prefix)

    def with_changes(self, source: str | None = None, prefix: str = "soil", **changes: Any) -> "Soil":
        """A validated copy with some keys changed (file units); a defaulted K0 follows φ′."""
        data = dict(self._input)
        data.update(changes)
        return Soil.parse(data, source=source, prefix=prefix)

    # -- SI values ---------------------------------------------------------------------
    @property
    def cohesion_pa(self) -> float:
        """c′ in Pa."""
        return self.cohesion * 1.0e3

    @property
    def youngs_modulus_pa(self) -> float:
        """E in Pa."""
        return self.youngs_modulus * 1.0e3

    @property
    def friction_angle_rad(self) -> float:
        """φ′ in rad."""
        return math.radians(self.friction_angle)

    @property
    def k0(self) -> float:
        """K0 after defaults (-)."""
        return float(self.K0) if self.K0 is not None else 1.0 - math.sin(self.friction_angle_rad)

    @property
    def bulk_modulus(self) -> float:
        """K = E / (3 (1 - 2ν)) in Pa."""
        return self.youngs_modulus_pa / (3.0 * (1.0 - 2.0 * self.poisson_ratio))

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + ν)) in Pa."""
        return self.youngs_modulus_pa / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def lame_lambda(self) -> float:
        """λ = E ν / ((1 + ν)(1 - 2ν)) in Pa."""
        nu = self.poisson_ratio
        return self.youngs_modulus_pa * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))

    @property
    def constrained_modulus(self) -> float:
        """M = E (1 - ν) / ((1 + ν)(1 - 2ν)) = K + 4G/3 in Pa (oedometric, P-wave)."""
        nu = self.poisson_ratio
        return self.youngs_modulus_pa * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu))

    @property
    def p_wave_speed(self) -> float:
        """√(M/ρ) in m/s."""
        return math.sqrt(self.constrained_modulus / self.density)

    @property
    def s_wave_speed(self) -> float:
        """√(G/ρ) in m/s."""
        return math.sqrt(self.shear_modulus / self.density)

    @property
    def apex_tension(self) -> float:
        """c′ cot φ′ in Pa: the isotropic tension (tension-positive mean stress) at the
        apex of the Mohr-Coulomb pyramid."""
        return self.cohesion_pa / math.tan(self.friction_angle_rad)

    @property
    def active_earth_pressure_coefficient(self) -> float:
        """Ka = (1 - sin φ′)/(1 + sin φ′) (-), the smallest admissible K0 of a cohesionless soil."""
        s = math.sin(self.friction_angle_rad)
        return (1.0 - s) / (1.0 + s)

    @property
    def passive_earth_pressure_coefficient(self) -> float:
        """Kp = (1 + sin φ′)/(1 - sin φ′) (-), the largest admissible K0 of a cohesionless soil."""
        s = math.sin(self.friction_angle_rad)
        return (1.0 + s) / (1.0 - s)

    def si(self) -> SoilSI:
        """The SI view of this soil (Pa, kg/m³, deg)."""
        return SoilSI(name=str(self.name or ""), friction_angle_deg=float(self.friction_angle),
                      cohesion_pa=1e3 * float(self.cohesion), youngs_modulus_pa=1e3 * float(self.youngs_modulus),
                      poisson_ratio=float(self.poisson_ratio), density=float(self.density),
                      dilatancy_angle_deg=float(self.dilatancy_angle), K0=float(self.K0),
                      relaxation_time_s=float(self.relaxation_time))

    def resolved(self) -> dict[str, Any]:
        """Every value after defaults: the file keys (file units) and the SI derived values."""
        return {
            "preset": self.preset,
            "name": self.name,
            "description": self.description,
            "friction_angle": float(self.friction_angle),
            "cohesion": float(self.cohesion),
            "youngs_modulus": float(self.youngs_modulus),
            "poisson_ratio": float(self.poisson_ratio),
            "density": float(self.density),
            "dilatancy_angle": float(self.dilatancy_angle),
            "K0": self.k0,
            "relaxation_time": float(self.relaxation_time),
            "derived_si": {
                "cohesion_pa": self.cohesion_pa,
                "youngs_modulus_pa": self.youngs_modulus_pa,
                "bulk_modulus_pa": self.bulk_modulus,
                "shear_modulus_pa": self.shear_modulus,
                "constrained_modulus_pa": self.constrained_modulus,
                "p_wave_speed_mps": self.p_wave_speed,
                "s_wave_speed_mps": self.s_wave_speed,
                "apex_tension_pa": self.apex_tension,
                "active_earth_pressure_coefficient": self.active_earth_pressure_coefficient,
                "passive_earth_pressure_coefficient": self.passive_earth_pressure_coefficient,
            },
        }


def soil_preset(name: str) -> Soil:
    """The preset soil ``name`` (``soil1``, ``soil2``, ``soil3``); ConfigError otherwise."""
    if not isinstance(name, str) or name not in SOIL_PRESETS:
        raise ConfigError(f"unknown preset {name!r} (allowed: {', '.join(PRESET_NAMES)})", field="soil")
    return Soil.parse({"preset": name})


def load_soil_file(path: str | Path) -> Soil:
    """Read a soil file: top-level ``kind = "soil"`` and a ``[soil]`` table."""
    p = Path(path)
    data = read_toml(p)
    src = str(p)
    kind = data.get("kind")
    if kind != "soil":
        raise ConfigError(f"expected kind = \"soil\", got {kind!r} (allowed: \"soil\")", field="kind", source=src)
    extra = [k for k in data if k not in ("kind", "soil")]
    if extra:
        raise ConfigError("unknown key (allowed at the top level: kind, soil)", field=extra[0], source=src)
    if "soil" not in data:
        raise ConfigError("required table [soil] is missing", field="soil", source=src)
    return Soil.parse(data["soil"], source=src, prefix="soil")


def load_soil(spec: Any, source: str | None = None, prefix: str = "soil",
              base_dir: str | Path | None = None) -> Soil:
    """A :class:`Soil` from a preset name, an inline table (dict), a soil file or a Soil.

    ``spec`` may be a preset name (``"soil1"``..), a dict (optionally with
    ``preset = "soil3"`` plus overrides), a :class:`pathlib.Path` or a ``*.toml`` string
    naming a soil file (relative paths are taken from ``base_dir``, else from the folder
    of ``source``), or an existing :class:`Soil` (returned as is). ``source`` and
    ``prefix`` name the place in error messages.
    """
    if isinstance(spec, Soil):
        return spec
    if isinstance(spec, Path):
        return load_soil_file(_relative(spec, source, base_dir))
    if isinstance(spec, str):
        if spec in SOIL_PRESETS:
            return soil_preset(spec)
        if spec.endswith(".toml"):
            return load_soil_file(_relative(Path(spec), source, base_dir))
        raise ConfigError(f"unknown soil {spec!r} (allowed: {', '.join(PRESET_NAMES)}, a table, or a *.toml soil file)",
                          field=prefix or None, source=source)
    if isinstance(spec, dict):
        return Soil.parse(spec, source=source, prefix=prefix)
    raise ConfigError(f"expected a preset name, a table or a soil file, got {type(spec).__name__} "
                      f"(allowed: {', '.join(PRESET_NAMES)}, a table, or a *.toml soil file)",
                      field=prefix or None, source=source)


def _relative(p: Path, source: str | None, base_dir: str | Path | None) -> Path:
    if p.is_absolute():
        return p
    if base_dir is not None:
        return Path(base_dir) / p
    if source is not None and Path(source).suffix == ".toml":
        return Path(source).parent / p
    return p
