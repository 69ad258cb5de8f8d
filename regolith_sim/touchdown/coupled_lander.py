"""The lander integrator as the footpad colliders see it (:class:`CoupledLander`), and the
pads of one soil block (:class:`PadGroup`).

Two ways to drive the lander inside a coupled step:

* **device path** (``path="device"``; the default where the lander is integrated on the
  soil's CUDA device): the pad pivots are gathered by a kernel, the soil forces reach the
  lander's batch slots by device-to-device copies, the sub-step count and length are
  written into the integrator's control array by a one-thread kernel and the advance is a
  replayed launch. A step is device work only (capturable in a CUDA graph); the host keeps
  the lander's clock (:meth:`CoupledLander.commit`).
* **host path** (``path="host"``; the default on the CPU, and where the lander lives on
  another device than the soil): snapshots and pad gathers through NumPy views of the
  lander's CPU arrays (or copies across devices), the advance through
  :meth:`~regolith_sim.lander.dynamics.LanderIntegrator.advance`.

Both run the same lander kernel with the same numbers; on the CPU they give the same
results to the bit.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import warp as wp

from regolith_sim.lander.dynamics import MAX_LEGS, set_step_control

__all__ = ["CoupledLander", "PadGroup", "LANDER_PATHS"]

LANDER_PATHS = ("host", "device")

wp.set_module_options({"enable_backward": False})


@wp.kernel
def _gather_pads_kernel(node: wp.array(dtype=wp.vec3), base: int, out: wp.array(dtype=wp.vec3)):
    k = wp.tid()
    out[k] = node[2 * (base + k) + 1]


@wp.kernel
def _gather_group_kernel(node: wp.array(dtype=wp.vec3), legs: wp.array(dtype=wp.int32), base: int, offset: wp.vec3,
                         out: wp.array(dtype=wp.vec3)):
    """Pad node of leg ``legs[k]`` minus ``offset`` (the block frame's origin)."""
    k = wp.tid()
    out[k] = node[2 * (base + legs[k]) + 1] - offset


def substeps_for(dt: float, substep: float) -> int:
    """Lander sub-steps of an MPM step of ``dt`` s: ``ceil(dt / substep)``, at least 1."""
    return max(1, int(math.ceil(dt / substep - 1e-9)))


class CoupledLander:
    """The lander integrator seen by the footpad colliders (one lander of a batch).

    ``pad_positions()``/``pad_velocities()``: device arrays (n_legs, vec3) of the pad
    pivots (m, m/s, slope frame); ``save()``/``restore()``: snapshot of the whole lander
    state on the device; ``advance(dt, pad_forces, added_mass, v_ref)``: sub-stepped
    integration over ``dt`` with the soil forces on the pads (N, vec3 array of n_legs)
    held constant and, optionally, the soil mass carried with each pad (kg, mat33 array)
    heading for the end velocity ``v_ref`` (m/s, vec3 array); see
    :meth:`regolith_sim.lander.dynamics.LanderIntegrator.advance`.

    Split step (the coupled loop with one lander advance per MPM step for all soil
    blocks): :meth:`group` gives the pads of a block, :meth:`put_forces` writes a block's
    pad forces into the lander's input slots, :meth:`enqueue_advance` advances the lander
    over the step with them (device work only on the device path) and :meth:`commit` keeps
    the host's clock and sub-step count (once per step, also for a replayed graph).

    ``path``: ``"device"`` or ``"host"`` (module text); default device where the lander
    and the soil share a CUDA device, else host. The device path needs the lander on the
    soil's device.
    """

    def __init__(self, integrator, state, model, index: int = 0, device=None, path: str | None = None):
        self.integrator, self.state, self.model = integrator, state, model
        self.n = model.n_legs
        self.base = index * MAX_LEGS
        ld = integrator.device
        d = wp.get_device(device) if device is not None else ld
        self.device = d  # device of the arrays handed to the colliders (the MPM device)
        self.lander_device = ld  # device the lander is integrated on
        self._cross = str(d) != str(ld)
        if path is None:
            path = "device" if (not self._cross and ld.is_cuda) else "host"
        if path not in LANDER_PATHS:
            raise ValueError(f"CoupledLander.path: {path!r} (allowed: {' | '.join(LANDER_PATHS)})")
        if path == "device" and self._cross:
            raise ValueError(f"CoupledLander.path: 'device' needs the lander on the soil's device ({d}), "
                             f"it is on {ld} (allowed: path='host')")
        self.path = path
        self._host = path == "host" and ld.is_cpu  # host lander: snapshots and pad gathers through numpy views
        self.pad_masses = wp.array([float(l.pad_mass) for l in model.legs], dtype=float, device=d)
        self.total_mass = float(model.total_mass)
        self._px = wp.zeros(self.n, dtype=wp.vec3, device=ld)
        self._pv = wp.zeros(self.n, dtype=wp.vec3, device=ld)
        self._px_out = wp.zeros(self.n, dtype=wp.vec3, device=d) if self._cross else self._px
        self._pv_out = wp.zeros(self.n, dtype=wp.vec3, device=d) if self._cross else self._pv
        self._ext = wp.zeros(state.n * MAX_LEGS, dtype=wp.vec3, device=ld)
        self._ext_m = wp.zeros(state.n * MAX_LEGS, dtype=wp.mat33, device=ld)
        self._ext_v = wp.zeros(state.n * MAX_LEGS, dtype=wp.vec3, device=ld)
        self._loads = integrator.pad_loads(self._ext)
        self._fields = [k for k, v in vars(state).items() if isinstance(v, wp.array)]
        self._snap = {k: wp.empty_like(getattr(state, k)) for k in self._fields}
        self._snap_time = state.time.copy()
        self._views: tuple = ((), [])  # (state arrays, [(state view, snapshot view)]) of a host lander
        self.substeps = 0

    # ------------------------------------------------------------------ collider protocol
    def _host_views(self) -> list:
        arrays = tuple(getattr(self.state, k) for k in self._fields)
        if not all(a is b for a, b in zip(self._views[0], arrays)) or len(self._views[0]) != len(arrays):
            self._views = (arrays, [(a.numpy(), self._snap[k].numpy()) for k, a in zip(self._fields, arrays)])
        return self._views[1]

    def _gather(self, node, out, out_dev):
        if self._host:
            np.copyto(out.numpy(), node.numpy()[2 * self.base + 1:2 * (self.base + self.n):2])
        else:
            wp.launch(_gather_pads_kernel, dim=self.n, device=self.lander_device, inputs=[node, self.base, out])
        if self._cross:
            wp.copy(out_dev, out)
        return out_dev

    def pad_positions(self):
        return self._gather(self.state.node_x, self._px, self._px_out)

    def pad_velocities(self):
        return self._gather(self.state.node_v, self._pv, self._pv_out)

    def save(self) -> None:
        if self._host:
            for a, snap in self._host_views():
                np.copyto(snap, a)
        else:
            for k in self._fields:
                wp.copy(self._snap[k], getattr(self.state, k))
        self._snap_time = self.state.time.copy()

    def restore(self) -> None:
        if self._host:
            for a, snap in self._host_views():
                np.copyto(a, snap)
        else:
            for k in self._fields:
                wp.copy(getattr(self.state, k), self._snap[k])
        self.state.time = self._snap_time.copy()

    def advance(self, dt: float, pad_forces, added_mass=None, v_ref=None) -> None:
        # the inputs go straight into this lander's slots of the batch arrays (across
        # devices too: one copy each)
        wp.copy(self._ext, pad_forces, dest_offset=self.base, count=self.n)
        masses = vref = None
        if added_mass is not None:
            wp.copy(self._ext_m, added_mass, dest_offset=self.base, count=self.n)
            wp.copy(self._ext_v, v_ref, dest_offset=self.base, count=self.n)
            masses, vref = self._ext_m, self._ext_v
        n_sub = substeps_for(dt, self.integrator.substep)
        self.integrator.advance(self.state, dt, n_substeps=n_sub, external_pad_forces=self._ext,
                                external_pad_masses=masses, external_pad_vref=vref)
        self.substeps += n_sub

    # ------------------------------------------------------------------ split step
    def group(self, legs: Sequence[int], offset=(0.0, 0.0, 0.0)) -> "PadGroup":
        """The pads of ``legs`` (0-based) in a block frame whose origin sits at ``offset``
        (m, slope frame), as a collider's lander (:class:`PadGroup`)."""
        return PadGroup(self, legs, offset)

    def put_forces(self, legs: Sequence[int], forces) -> None:
        """Copy the soil forces on the pads of ``legs`` (N, vec3 array of len(legs), on the
        soil's device) into the lander's input slots (device copies, one per run of
        consecutive legs)."""
        legs = [int(k) for k in legs]
        i = 0
        while i < len(legs):
            j = i
            while j + 1 < len(legs) and legs[j + 1] == legs[j] + 1:
                j += 1
            src = forces if (i == 0 and j == len(forces) - 1) else forces[i:j + 1]
            wp.copy(self._ext, src, dest_offset=self.base + legs[i], count=j - i + 1)
            i = j + 1

    def enqueue_advance(self, dt: float) -> int:
        """Advance the lander over ``dt`` s with the forces in its input slots; returns the
        sub-step count. Device path: two launches, no host work on the lander's state (a
        graph may hold them; :meth:`commit` keeps the host's clock). Host path: the
        integrator's :meth:`advance` (its clock included)."""
        n_sub = substeps_for(dt, self.integrator.substep)
        if self.path == "device":
            wp.launch(set_step_control, dim=1, device=self.lander_device,
                      inputs=[self.integrator.control, int(n_sub), float(dt / n_sub)])
            self.integrator.launch(self.state, self._loads)
        else:
            self.integrator.advance(self.state, dt, n_substeps=n_sub, external_pad_forces=self._ext)
        return n_sub

    def commit(self, dt: float, n_sub: int) -> None:
        """Host bookkeeping of one advance: the lander's clock (device path) and the
        sub-step count."""
        if self.path == "device":
            self.state.time = self.state.time + dt
        self.substeps += int(n_sub)


class PadGroup:
    """The pads of some legs in a soil block's frame (the collider's lander protocol):
    ``pad_positions()``/``pad_velocities()`` (vec3 arrays of ``n`` on the soil's device,
    m and m/s, block frame: pivot minus ``offset``), ``pad_masses`` (kg), ``total_mass``;
    ``legs`` (0-based), ``offset`` (m, slope frame). The lander is advanced by the coupled
    loop (:meth:`CoupledLander.enqueue_advance`), not by the collider."""

    def __init__(self, lander: CoupledLander, legs: Sequence[int], offset=(0.0, 0.0, 0.0)):
        self.lander = lander
        self.legs = tuple(int(k) for k in legs)
        if not self.legs or any(not 0 <= k < lander.n for k in self.legs):
            raise ValueError(f"PadGroup.legs: {self.legs} (allowed: 0..{lander.n - 1})")
        self.n = len(self.legs)
        d = lander.device
        self.device = d
        self.set_offset(offset)
        self._zero = wp.vec3(0.0, 0.0, 0.0)
        self._legs = wp.array(np.asarray(self.legs, dtype=np.int32), dtype=wp.int32, device=d)
        masses = [float(lander.model.legs[k].pad_mass) for k in self.legs]
        self.pad_masses = wp.array(masses, dtype=float, device=d)
        self.total_mass = lander.total_mass
        self._x = wp.zeros(self.n, dtype=wp.vec3, device=d)
        self._v = wp.zeros(self.n, dtype=wp.vec3, device=d)
        self._sel = np.array([2 * (lander.base + k) + 1 for k in self.legs])

    def set_offset(self, offset) -> None:
        """Move the block frame's origin (m, slope frame); a captured step holding the
        former offset must be captured again."""
        self.offset = np.asarray(offset, dtype=np.float64).reshape(3).copy()
        self._offset32 = self.offset.astype(np.float32)
        self._offset_wp = wp.vec3(*[float(v) for v in self._offset32])

    def _gather(self, node, out, offset_wp, offset_np):
        L = self.lander
        if L._host:
            np.subtract(node.numpy()[self._sel], offset_np, out=out.numpy())
            return out
        if L._cross:
            raise RuntimeError("PadGroup: the lander lives on another device than the soil (allowed: one device)")
        wp.launch(_gather_group_kernel, dim=self.n, device=self.device, inputs=[node, self._legs, L.base, offset_wp, out])
        return out

    def pad_positions(self):
        return self._gather(self.lander.state.node_x, self._x, self._offset_wp, self._offset32)

    def pad_velocities(self):
        return self._gather(self.lander.state.node_v, self._v, self._zero, np.float32(0.0))

    def advance(self, dt: float, pad_forces, added_mass=None, v_ref=None) -> None:
        raise RuntimeError("PadGroup.advance: the coupled loop advances the lander once per step "
                           "(build the collider with advance_lander=False)")
