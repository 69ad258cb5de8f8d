"""Static data of an MPM problem: background grid, gravity, materials, boundaries.

Grid convention
---------------
Grid node ``(i, j, k)`` sits at ``origin + h * (i, j, k)``, ``0 <= i < nx`` etc. The
quadratic B-spline stencil of a particle reaches one node beyond its cell, so the outer
node layer on every side is a *ghost layer*: the **domain box** in which particles may
live is ``[origin + h, origin + (dims - 2) h]`` (:attr:`MPMModel.domain_lo`,
:attr:`MPMModel.domain_hi`). The boundary planes of the six faces are these box faces;
face conditions act on the wall node layer (index 1 or ``n - 2``) and the ghost layer
behind it. :meth:`MPMModel.for_box` builds a grid around a given domain box.

Boundary kinds per face (``"x-"``, ``"x+"``, ``"y-"``, ``"y+"``, ``"z-"``, ``"z+"``)
------------------------------------------------------------------------------------
``free``       no condition (particles that reach the plane are held on it).
``fixed``      no-slip: grid velocity zero.
``roller``     normal grid velocity zero, tangential free (bilateral).
``absorbing``  Lysmer–Kuhlemeyer viscous dashpots, normal traction ρ c_p v_n and shear
               traction ρ c_s v_t, plus the static reaction of the face recorded by
               :meth:`MPMSolver.capture_boundary_reactions`; while absorbing faces are
               switched off (:meth:`MPMSolver.set_absorbing`) and while the reaction is
               captured the face acts as its ``backing`` (``roller`` or ``fixed``).

Plane-strain slabs are thin roller-bounded slabs along y (no periodic grid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import warp as wp

from regolith_sim.materials.elastic import bulk_shear_from_young, constrained_modulus
from regolith_sim.materials.mohr_coulomb import MohrCoulombParams, mohr_coulomb_params

__all__ = [
    "FACES",
    "BOUNDARY_KINDS",
    "Material",
    "FaceBC",
    "MPMModel",
]

FACES = ("x-", "x+", "y-", "y+", "z-", "z+")
"""Face names in the order of the boundary arrays (face f: axis f // 2, side f % 2)."""

BOUNDARY_KINDS = ("free", "fixed", "roller", "absorbing")
_KIND_ID = {k: i for i, k in enumerate(BOUNDARY_KINDS)}
_BACKINGS = ("roller", "fixed")

MODEL_ELASTIC = 0
MODEL_MOHR_COULOMB = 1


def _check(cond: bool, where: str, value: Any, allowed: str) -> None:
    if not cond:
        raise ValueError(f"{where}: {value!r} is out of range (allowed: {allowed})")


def _elastic_params(bulk_modulus: float, shear_modulus: float) -> MohrCoulombParams:
    """Parameter struct of a purely elastic material (the plastic fields are unused)."""
    p = MohrCoulombParams()
    p.bulk_modulus = float(bulk_modulus)
    p.shear_modulus = float(shear_modulus)
    p.sin_phi = 0.0
    p.cos_phi = 1.0
    p.sin_psi = 0.0
    p.cohesion = 0.0
    p.apex = 0.0
    p.relaxation_time = 0.0
    return p


@dataclass(frozen=True)
class Material:
    """A soil or solid material in SI units.

    ``model`` is ``"elastic"`` (linear isotropic, hypoelastic update) or
    ``"mohr_coulomb"`` (linear elastic, ideally plastic, Mohr–Coulomb yield surface with
    dilatancy angle ψ, non-associated when ψ < φ; Duvaut–Lions viscoplastic with the
    relaxation time τ when ``relaxation_time_s`` > 0). A soil's material is built from its
    SI view (``regolith_sim.touchdown.soil_block.soil_material``).
    """

    density: float
    """kg/m³, initial density."""
    youngs_modulus_pa: float
    """Pa."""
    poisson_ratio: float
    """-, in (-1, 0.5)."""
    model: str = "elastic"
    friction_angle_deg: float = 0.0
    """deg, φ (Mohr–Coulomb only)."""
    cohesion_pa: float = 0.0
    """Pa, c (Mohr–Coulomb only)."""
    dilatancy_angle_deg: float = 0.0
    """deg, ψ (Mohr–Coulomb only), 0 <= ψ <= φ."""
    relaxation_time_s: float = 0.0
    """s, Duvaut–Lions relaxation time τ (Mohr–Coulomb only), 0 <= τ <= 1e3; 0: rate-independent."""

    @staticmethod
    def elastic(youngs_modulus_pa: float, poisson_ratio: float, density: float) -> "Material":
        return Material(density=density, youngs_modulus_pa=youngs_modulus_pa, poisson_ratio=poisson_ratio)

    @staticmethod
    def mohr_coulomb(youngs_modulus_pa: float, poisson_ratio: float, density: float, friction_angle_deg: float,
                     cohesion_pa: float = 0.0, dilatancy_angle_deg: float = 0.0,
                     relaxation_time_s: float = 0.0) -> "Material":
        return Material(density=density, youngs_modulus_pa=youngs_modulus_pa, poisson_ratio=poisson_ratio,
                        model="mohr_coulomb", friction_angle_deg=friction_angle_deg, cohesion_pa=cohesion_pa,
                        dilatancy_angle_deg=dilatancy_angle_deg, relaxation_time_s=relaxation_time_s)

    def validate(self, where: str = "material") -> None:
        _check(self.model in ("elastic", "mohr_coulomb"), f"{where}.model", self.model, "elastic | mohr_coulomb")
        _check(math.isfinite(self.density) and self.density > 0.0, f"{where}.density", self.density, "> 0 kg/m^3")
        _check(math.isfinite(self.youngs_modulus_pa) and self.youngs_modulus_pa > 0.0, f"{where}.youngs_modulus_pa",
               self.youngs_modulus_pa, "> 0 Pa")
        _check(-1.0 < self.poisson_ratio < 0.5, f"{where}.poisson_ratio", self.poisson_ratio, "-1 < nu < 0.5")
        if self.model == "mohr_coulomb":
            _check(0.0 <= self.friction_angle_deg < 90.0, f"{where}.friction_angle_deg", self.friction_angle_deg,
                   "0 <= phi < 90 deg")
            _check(math.isfinite(self.cohesion_pa) and self.cohesion_pa >= 0.0, f"{where}.cohesion_pa",
                   self.cohesion_pa, ">= 0 Pa")
            _check(self.friction_angle_deg > 0.0 or self.cohesion_pa > 0.0, f"{where}.cohesion_pa", self.cohesion_pa,
                   "> 0 Pa when friction_angle_deg = 0")
            _check(0.0 <= self.dilatancy_angle_deg <= self.friction_angle_deg, f"{where}.dilatancy_angle_deg",
                   self.dilatancy_angle_deg, f"0 <= psi <= phi = {self.friction_angle_deg} deg")
            _check(math.isfinite(self.relaxation_time_s) and 0.0 <= self.relaxation_time_s <= 1.0e3,
                   f"{where}.relaxation_time_s", self.relaxation_time_s, "0 <= tau <= 1e3 s")

    @property
    def bulk_modulus(self) -> float:
        """Pa, K = E / (3 (1 - 2ν))."""
        return bulk_shear_from_young(self.youngs_modulus_pa, self.poisson_ratio)[0]

    @property
    def shear_modulus(self) -> float:
        """Pa, G = E / (2 (1 + ν))."""
        return bulk_shear_from_young(self.youngs_modulus_pa, self.poisson_ratio)[1]

    @property
    def constrained_modulus(self) -> float:
        """Pa, M = K + 4G/3 (P-wave / oedometric modulus)."""
        return constrained_modulus(self.youngs_modulus_pa, self.poisson_ratio)

    @property
    def p_wave_speed(self) -> float:
        """m/s, c_p = sqrt(M / ρ)."""
        return math.sqrt(self.constrained_modulus / self.density)

    @property
    def s_wave_speed(self) -> float:
        """m/s, c_s = sqrt(G / ρ)."""
        return math.sqrt(self.shear_modulus / self.density)

    def params(self):
        """The ``MohrCoulombParams`` struct of this material."""
        if self.model == "mohr_coulomb":
            return mohr_coulomb_params(float(self.youngs_modulus_pa), float(self.poisson_ratio),
                                       float(self.friction_angle_deg), float(self.cohesion_pa),
                                       float(self.dilatancy_angle_deg), float(self.relaxation_time_s))
        return _elastic_params(self.bulk_modulus, self.shear_modulus)


@dataclass(frozen=True)
class FaceBC:
    """Boundary condition of one face of the domain box."""

    kind: str = "roller"
    """free | fixed | roller | absorbing."""
    backing: str = "roller"
    """absorbing only: the constraint used while the face is switched off or while its
    static reaction is captured (roller | fixed)."""
    material: int = 0
    """absorbing only: material id whose wave speeds c_p, c_s the dashpots use."""

    @staticmethod
    def of(value: "FaceBC | str | Mapping[str, Any]") -> "FaceBC":
        if isinstance(value, FaceBC):
            return value
        if isinstance(value, str):
            return FaceBC(kind=value)
        return FaceBC(**dict(value))


DEFAULT_BOUNDARIES = {"x-": "roller", "x+": "roller", "y-": "roller", "y+": "roller", "z-": "roller", "z+": "free"}


class MPMModel:
    """Static data of an MPM problem (lives on ``device``).

    Attributes (all SI):

    * ``device`` — Warp device the arrays live on.
    * ``origin`` — ``wp.vec3``, m, position of grid node (0, 0, 0).
    * ``h`` — float, m, cell size (uniform, cubic cells); ``inv_h`` = 1/h.
    * ``dims`` — ``(nx, ny, nz)`` number of grid nodes per axis; ``grid_dims`` the same
      as a ``wp.vec3i`` kernel argument.
    * ``gravity`` — ``wp.vec3``, m/s², arbitrary direction (slopes rotate gravity).
    * ``materials`` — tuple of :class:`Material` (host copy), indexed by material id.
    * ``material_params`` — ``wp.array(dtype=MohrCoulombParams)``, shape (n_materials,).
    * ``material_model`` — ``wp.array(int32)``, 0 elastic, 1 Mohr–Coulomb, shape (n_materials,).
    * ``boundaries`` — dict face name -> :class:`FaceBC`.
    * ``face_kind`` — ``wp.array(int32)`` shape (6,), index into ``BOUNDARY_KINDS``.
    * ``face_backing`` — ``wp.array(int32)`` shape (6,), 0 roller, 1 fixed.
    * ``face_wave_speed`` — ``wp.array(vec2)`` shape (6,), (c_p, c_s) in m/s of the face material (absorbing faces).
    """

    def __init__(
        self,
        origin: Sequence[float],
        cell_size: float,
        dims: Sequence[int],
        gravity: Sequence[float] = (0.0, 0.0, -1.62),
        materials: Sequence[Material] | Material = (),
        boundaries: Mapping[str, FaceBC | str | Mapping[str, Any]] | None = None,
        device: Any = None,
    ):
        self.device = wp.get_device(device)
        origin = np.asarray(origin, dtype=np.float64).reshape(3)
        _check(bool(np.all(np.isfinite(origin))), "MPMModel.origin", origin.tolist(), "finite numbers, m")
        _check(math.isfinite(cell_size) and cell_size > 0.0, "MPMModel.cell_size", cell_size, "> 0 m")
        dims = tuple(int(d) for d in dims)
        _check(len(dims) == 3 and all(d >= 4 for d in dims), "MPMModel.dims", dims, "3 node counts, each >= 4")
        _check(int(np.prod(dims, dtype=np.int64)) < 2**31, "MPMModel.dims", dims, "nx*ny*nz < 2^31")
        g = np.asarray(gravity, dtype=np.float64).reshape(3)
        _check(bool(np.all(np.isfinite(g))), "MPMModel.gravity", g.tolist(), "finite vector, m/s^2")
        if isinstance(materials, Material):
            materials = (materials,)
        materials = tuple(materials)
        _check(len(materials) >= 1, "MPMModel.materials", len(materials), "at least one material")
        for i, m in enumerate(materials):
            m.validate(f"MPMModel.materials[{i}]")

        self.origin_np = origin
        self.origin = wp.vec3(*origin.tolist())
        self.h = float(cell_size)
        self.inv_h = 1.0 / self.h
        self.dims = dims
        self.grid_dims = wp.vec3i(*dims)
        self.gravity_np = g
        self.gravity = wp.vec3(*g.tolist())
        self.materials = materials

        d = self.device
        params = [m.params() for m in materials]
        self.material_params = wp.array(params, dtype=MohrCoulombParams, device=d)
        self.material_model = wp.array(
            [MODEL_MOHR_COULOMB if m.model == "mohr_coulomb" else MODEL_ELASTIC for m in materials],
            dtype=wp.int32, device=d)

        bnd = dict(DEFAULT_BOUNDARIES)
        if boundaries is not None:
            for key in boundaries:
                _check(key in FACES, "MPMModel.boundaries", key, " | ".join(FACES))
            bnd.update(boundaries)
        self.boundaries = {f: FaceBC.of(bnd[f]) for f in FACES}
        kinds, backs, imps = [], [], []
        for f in FACES:
            bc = self.boundaries[f]
            _check(bc.kind in BOUNDARY_KINDS, f"MPMModel.boundaries.{f}.kind", bc.kind, " | ".join(BOUNDARY_KINDS))
            _check(bc.backing in _BACKINGS, f"MPMModel.boundaries.{f}.backing", bc.backing, " | ".join(_BACKINGS))
            _check(0 <= bc.material < len(materials), f"MPMModel.boundaries.{f}.material", bc.material,
                   f"0..{len(materials) - 1}")
            mat = materials[bc.material]
            kinds.append(_KIND_ID[bc.kind])
            backs.append(_BACKINGS.index(bc.backing))
            imps.append((mat.p_wave_speed, mat.s_wave_speed))
        self.face_kind = wp.array(kinds, dtype=wp.int32, device=d)
        self.face_backing = wp.array(backs, dtype=wp.int32, device=d)
        self.face_wave_speed = wp.array(imps, dtype=wp.vec2, device=d)
        self.has_absorbing = any(k == _KIND_ID["absorbing"] for k in kinds)

    # ------------------------------------------------------------------ helpers
    @classmethod
    def for_box(cls, lower: Sequence[float], upper: Sequence[float], cell_size: float, **kwargs) -> "MPMModel":
        """A model whose domain box covers ``lower..upper`` (m).

        The box is extended upwards to a whole number of cells; the grid gets one ghost
        node layer on every side (see the module text). Keyword arguments go to
        :class:`MPMModel` (gravity, materials, boundaries, device).
        """
        lo = np.asarray(lower, dtype=np.float64).reshape(3)
        hi = np.asarray(upper, dtype=np.float64).reshape(3)
        _check(bool(np.all(hi > lo)), "MPMModel.for_box.upper", hi.tolist(), f"> lower = {lo.tolist()}")
        cells = np.maximum(1, np.ceil((hi - lo) / cell_size - 1e-9).astype(np.int64))
        dims = tuple(int(c) + 3 for c in cells)
        return cls(origin=lo - cell_size, cell_size=cell_size, dims=dims, **kwargs)

    @property
    def domain_lo(self) -> np.ndarray:
        """m, lower corner of the domain box (the wall node layer 1), shape (3,)."""
        return self.origin_np + self.h

    @property
    def domain_hi(self) -> np.ndarray:
        """m, upper corner of the domain box (the wall node layer n - 2), shape (3,)."""
        return self.origin_np + self.h * (np.asarray(self.dims) - 2)

    @property
    def num_nodes(self) -> int:
        return int(np.prod(self.dims))

    def __repr__(self) -> str:
        return (f"MPMModel(origin={self.origin_np.tolist()}, h={self.h}, dims={self.dims}, "
                f"gravity={self.gravity_np.tolist()}, materials={len(self.materials)}, device={self.device})")
