"""Free rigid pads: a stand-in "lander" for the footpad–grid collider.

:class:`FreePad` is one or more independent rigid pads, each a point mass carrying the
pad geometry, under gravity. It implements the small protocol that
:class:`regolith_sim.coupling.footpad_grid.FootpadGridContact` talks to (``pad_positions``,
``pad_velocities``, ``save``, ``restore``, ``advance``, ``pad_masses``, ``total_mass``),
for tests and for the kinematic punch. All state lives in float32 device arrays; no host
reads in :meth:`FreePad.advance`.

Dynamics over one interval ``dt`` with the constant pad force ``F`` (N, force of the
soil on the pad) and the carried soil mass ``M`` heading for ``v_ref`` are integrated
exactly: ``(m + M) a = F + m g + M (v_ref - V)/dt``, ``x += V dt + a dt²/2``,
``V += a dt`` (``M = 0``: ``a = F/m + g``). A *kinematic* pad ignores forces and gravity
and moves with its prescribed velocity (``x += V dt``), e.g. a footing pushed at constant
speed.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import warp as wp

__all__ = ["FreePad"]


wp.set_module_options({"enable_backward": False})  # never differentiated: no adjoint code


@wp.kernel
def _advance_kernel(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    mass: wp.array(dtype=float),
    kinematic: wp.array(dtype=wp.int32),
    force: wp.array(dtype=wp.vec3),
    added_mass: wp.array(dtype=wp.mat33),
    v_ref: wp.array(dtype=wp.vec3),
    gravity: wp.vec3,
    dt: float,
):
    q = wp.tid()
    V = v[q]
    if kinematic[q] != 0:
        x[q] = x[q] + dt * V
        return
    # (m + M) a = F + m g + M (v_ref - V)/dt: the carried mass M follows the mean acceleration
    m = mass[q]
    M = added_mass[q]
    a = wp.inverse(m * wp.identity(n=3, dtype=float) + M) * (force[q] + m * gravity + M * ((v_ref[q] - V) / dt))
    x[q] = x[q] + dt * V + (0.5 * dt * dt) * a
    v[q] = V + dt * a


class FreePad:
    """Independent rigid pads under gravity (the collider's lander protocol).

    ``positions`` (n, 3) m: the pad pivots (the collider places each pad's lowest point
    ``reach`` below its pivot along the pad axis); ``masses`` (n,) kg, > 0;
    ``gravity`` (3,) m/s²; ``velocities`` (n, 3) m/s initial (kinematic pads: the
    prescribed) velocities; ``kinematic`` bool or (n,) bools. All in the MPM frame.

    Attributes: ``x``, ``v`` (vec3 device arrays), ``pad_masses`` (float device array),
    ``total_mass`` (kg, sum of the masses), ``mass_np`` (host copy).
    """

    def __init__(self, positions: Any, masses: Any, gravity: Sequence[float] = (0.0, 0.0, -1.62),
                 velocities: Any = None, kinematic: Any = False, device: Any = None):
        x = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        n = x.shape[0]
        if n < 1 or not np.all(np.isfinite(x)):
            raise ValueError(f"FreePad.positions: shape {np.shape(positions)} (allowed: (n, 3) finite m, n >= 1)")
        m = np.broadcast_to(np.asarray(masses, dtype=np.float64), (n,)).copy()
        if not np.all(np.isfinite(m) & (m > 0.0)):
            raise ValueError(f"FreePad.masses: {m.tolist()} (allowed: > 0 kg)")
        v = np.zeros((n, 3)) if velocities is None else np.broadcast_to(
            np.asarray(velocities, dtype=np.float64), (n, 3)).copy()
        if not np.all(np.isfinite(v)):
            raise ValueError("FreePad.velocities: non-finite (allowed: finite m/s)")
        g = np.asarray(gravity, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(g)):
            raise ValueError(f"FreePad.gravity: {g.tolist()} (allowed: finite m/s^2)")
        kin = np.broadcast_to(np.asarray(kinematic, dtype=bool), (n,)).astype(np.int32)
        d = wp.get_device(device)
        self.device = d
        self.n = n
        self.mass_np = m
        self.gravity = wp.vec3(*g.tolist())
        self.gravity_np = g
        self.kinematic_np = kin.astype(bool)
        self.x = wp.array(x.astype(np.float32), dtype=wp.vec3, device=d)
        self.v = wp.array(v.astype(np.float32), dtype=wp.vec3, device=d)
        self.pad_masses = wp.array(m.astype(np.float32), dtype=float, device=d)
        self.kinematic = wp.array(kin, dtype=wp.int32, device=d)
        self._zero_mass = wp.zeros(n, dtype=wp.mat33, device=d)
        self._x_save = wp.zeros_like(self.x)
        self._v_save = wp.zeros_like(self.v)
        self.total_mass = float(m.sum())

    # ------------------------------------------------------------------ protocol
    def pad_positions(self) -> wp.array:
        return self.x

    def pad_velocities(self) -> wp.array:
        return self.v

    def save(self) -> None:
        wp.copy(self._x_save, self.x)
        wp.copy(self._v_save, self.v)

    def restore(self) -> None:
        wp.copy(self.x, self._x_save)
        wp.copy(self.v, self._v_save)

    def advance(self, dt: float, pad_forces: wp.array, added_mass: wp.array | None = None,
                v_ref: wp.array | None = None) -> None:
        """Advance every pad over ``dt`` (s) with the constant forces ``pad_forces``
        (N, vec3 array of length n); ``added_mass`` (kg, mat33 array) is soil mass carried
        with each pad, heading for the end velocity ``v_ref`` (m/s, vec3 array); a rigid
        pad's motion over the step is then exactly that of a pad of mass m under
        ``pad_forces`` that ends at ``v_ref`` when it does."""
        if added_mass is None:
            added_mass, v_ref = self._zero_mass, self.v
        wp.launch(_advance_kernel, dim=self.n, device=self.device,
                  inputs=[self.x, self.v, self.pad_masses, self.kinematic, pad_forces, added_mass, v_ref,
                          self.gravity, float(dt)])

    # ------------------------------------------------------------------ host helpers
    def positions_np(self) -> np.ndarray:
        return self.x.numpy().astype(np.float64)

    def velocities_np(self) -> np.ndarray:
        return self.v.numpy().astype(np.float64)

    def momentum(self) -> np.ndarray:
        """Total momentum of the free (non-kinematic) pads, kg m/s, (3,) float64."""
        v = self.velocities_np()
        free = ~self.kinematic_np
        return (self.mass_np[free, None] * v[free]).sum(axis=0)
