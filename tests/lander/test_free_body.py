"""Free bodies of the rigid ground in the lander kernel (lander/free_body.py): a loose
solid sphere dropped on the ground comes to rest on it, one at rest stays at rest, a pad
striking it sideways hands over momentum (and the energy ledger closes), batch landers
each move their own copy, and a free body nobody touches leaves the lander bit for bit;
a free mesh (a cube) lands flat and rests, and takes the pad's momentum."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
import warp as wp

from regolith_sim.config.lander import load_lander
from regolith_sim.contact import make_friction_params, make_ground_params, make_normal_params
from regolith_sim.contact.surface import FreeBodySpec, make_surface_params, sample_mesh_sdf
from regolith_sim.lander.build import build_model
from regolith_sim.lander.dynamics import MAX_LEGS, LanderIntegrator, LanderState

wp.config.quiet = True

K, EXP = 4.74e9, 1.5  # N/m^1.5, the rigid-ground defaults (Hunt-Crossley)
R, M = 0.15, 2700.0 * np.pi * 0.3**3 / 6.0  # m, kg: a 30 cm basalt sphere (38.17 kg)
UP = np.array([0.0, 0.0, 0.0, 1.0])
MODEL = build_model(load_lander("cel_study").resolved())


def ground(mu: float = 0.5, e: float = 0.3):
    return make_ground_params(make_normal_params("hunt_crossley", K, EXP, restitution=e),
                              make_friction_params("coulomb", mu=mu))


def integrator(free, n: int = 1, gravity=(0.0, 0.0, -1.62), mu: float = 0.5, substep: float | None = None):
    sf = make_surface_params(ground="plane", free=[FreeBodySpec(np.asarray(c, float), R, M) for c in free],
                             device="cpu")
    return LanderIntegrator(MODEL, n=n, ground=ground(mu), gravity=gravity, surface=sf, substep=substep,
                            device="cpu")


def closure(state: LanderState, e0: float, i: int = 0) -> float:
    """J: kinetic + potential + elastic + absorbed + dissipated - initial - external work."""
    en = state.energy.numpy()[i].astype(np.float64)
    return float(en[:7].sum() - e0 - en[7])


def momentum(state: LanderState, i: int = 0) -> np.ndarray:
    """kg m/s of lander i's body, knees, pads and its free body 0 (the 38 kg sphere)."""
    return momentum_of(state, M, i)


def momentum_of(state: LanderState, mass: float, i: int = 0) -> np.ndarray:
    """kg m/s of lander i's body, knees, pads and its free body 0 of ``mass`` kg."""
    p = MODEL.body_mass * state.body_v.numpy()[i].astype(np.float64)
    nv = state.node_v.numpy().reshape(state.n, MAX_LEGS, 2, 3)[i].astype(np.float64)
    for k, leg in enumerate(MODEL.legs):
        p = p + leg.pad_mass * nv[k, 1]
        if not leg.knee_at_pad:
            p = p + leg.knee_mass * nv[k, 0]
    return p + mass * state.free_bodies(1)["v"][i, 0]


def far_lander(integ: LanderIntegrator) -> LanderState:
    """The lander falling freely 20 m away, its pads 2.2 m up (no contact within 1.5 s)."""
    return integ.new_state([20.0, 0.0, 3.0], UP, [0.0, 0.0, 0.0])


def test_dropped_sphere_comes_to_rest_on_the_ground():
    """Dropped 0.1 m onto the plane (Hunt-Crossley, e = 0.3): it bounces and comes to rest
    at z = r less the static penetration. The energy ledger's error is taken against the
    same run without the sphere (the lander falling alone, bit for bit the same)."""
    err = []
    for free in ([], [[0.0, 0.0, R + 0.1]]):
        integ = integrator(free)
        st = far_lander(integ)
        en = st.energy.numpy()[0].astype(np.float64)
        e0 = float(en[:3].sum())
        for _ in range(150):
            integ.advance(st, 0.01)
        err.append(closure(st, e0))
    fb = st.free_bodies(1)
    z, speed = fb["x"][0, 0, 2], np.linalg.norm(fb["v"][0, 0])
    static = (M * 1.62 / K) ** (1.0 / EXP)  # m, penetration under its weight: 5.54e-6
    assert abs(z - (R - static)) < 0.02 * static  # measured 4.4e-9 m from it (float32 of 0.15 m: 1.5e-8)
    assert speed < 2.0e-5  # measured 1.5e-6 m/s after 1.5 s
    assert np.allclose(fb["x"][0, 0, :2], 0.0, atol=1e-9)  # straight down (measured 0)
    e_drop = M * 1.62 * 0.1  # J, 6.18
    assert abs(err[1] - err[0]) < 0.01 * e_drop  # measured 0.032 J (0.5 %)


def test_sphere_at_rest_stays_at_rest():
    integ = integrator([[0.3, -0.2, R]])
    st = far_lander(integ)
    x0 = st.free_bodies(1)["x"][0, 0].copy()
    static = (M * 1.62 / K) ** (1.0 / EXP)
    assert abs(x0[2] - (R - static)) < 1e-8  # started at its static penetration
    for _ in range(100):
        integ.advance(st, 0.01)
    fb = st.free_bodies(1)
    assert np.linalg.norm(fb["x"][0, 0] - x0) < 1.0e-8  # measured 0 m over 1 s
    assert fb["max_disp"][0, 0] < 1.0e-8  # measured 0 m
    assert np.linalg.norm(fb["v"][0, 0]) < 4.0e-6  # measured 4.0e-7 m/s


def test_pad_strike_hands_over_the_momentum():
    """No gravity, no ground friction: a pad at 1 m/s strikes the sphere sideways; the
    horizontal momentum of lander and sphere is that of the lander before."""
    integ = integrator([[0.0, 0.0, R]], gravity=(0.0, 0.0, 0.0), mu=0.0)
    probe = integ.new_state([0.0, 0.0, 1.0], UP, [0.0, 0.0, 0.0])
    pad = probe.pad_positions()[0, 0]  # Leg 1's pad, on the +x side
    reach = MODEL.legs[0].pad_reach
    centre = [pad[0] + reach + R + 0.005, pad[1], R]
    integ = integrator([centre], gravity=(0.0, 0.0, 0.0), mu=0.0)
    st = integ.new_state([0.0, 0.0, 1.0 + R - pad[2]], UP, [1.0, 0.0, 0.0])
    p0 = momentum(st)
    en = st.energy.numpy()[0].astype(np.float64)
    e0 = float(en[:3].sum())
    worst = 0.0
    for _ in range(40):
        integ.advance(st, 0.001)
        worst = max(worst, abs(momentum(st)[0] - p0[0]))
    fb = st.free_bodies(1)
    assert abs(p0[0] - MODEL.total_mass) < 1e-3  # 311 kg at 1 m/s
    assert 1.0 < fb["v"][0, 0, 0] < 1.4  # measured 1.186 m/s (a 311 kg lander through a 5.6 kg pad on struts)
    assert abs(fb["v"][0, 0, 1]) < 1e-6 and abs(fb["v"][0, 0, 2]) < 0.05  # along the strike (measured vz 0.014)
    assert worst < 1.0e-6 * p0[0]  # measured 5.2e-5 kg m/s of 311 (1.7e-7, float32 velocities)
    assert abs(closure(st, e0)) < 0.002 * e0  # measured 0.055 J of 155 J (0.035 %)


def test_batch_landers_move_their_own_boulder():
    integ = integrator([[0.0, 0.0, R]], n=2)
    probe = integ.new_state([0.0, 0.0, 1.0], UP, [0.0, 0.0, 0.0])
    pad = probe.pad_positions()[0, 0]
    reach = MODEL.legs[0].pad_reach
    integ = integrator([[pad[0] + 0.1, pad[1], R]], n=2)
    # lander 0 comes down with Leg 1's pad on the boulder's flank; lander 1 20 m away
    com = np.array([[0.0, 0.0, 1.0 + 2 * R + reach + 0.01 - pad[2]], [20.0, 0.0, 3.0]])
    st = integ.new_state(com, UP, [0.0, 0.0, -2.0])
    for _ in range(60):
        integ.advance(st, 0.001)
    fb = st.free_bodies(1)
    assert fb["max_disp"][0, 0] > 0.02  # pushed aside (+x): measured 0.033 m in 60 ms
    assert fb["x"][0, 0, 0] > pad[0] + 0.12  # measured 1.333 m, from 1.300
    assert fb["max_disp"][1, 0] == 0.0  # nobody touches lander 1's copy (measured 0)
    assert fb["max_force"][0, 0] > 1.0e4 and fb["max_force"][1, 0] == 0.0  # measured 161 kN (sub-step peak)


def test_untouched_free_body_leaves_the_lander_bit_for_bit():
    """The same touchdown on the plane with and without a free body 20 m away: every
    lander array equal (the energies differ by the body's potential energy)."""
    runs = []
    for free in ([], [[20.0, 0.0, R]]):
        integ = integrator(free, substep=1.0e-5)
        st = integ.new_state([0.0, 0.0, 0.9], [0.01, 0.02, 0.0, 1.0] / np.linalg.norm([0.01, 0.02, 0.0, 1.0]),
                             [0.3, 0.1, -2.0])
        for _ in range(50):
            integ.advance(st, 0.002)
        runs.append(st)
    names = ("body_x", "body_q", "body_v", "body_L", "node_x", "node_v", "strut_force", "strut_pc", "pad_force",
             "pad_pen", "pad_slide", "leg_bend", "pad_max_force")
    assert runs[0].pad_max_pen.numpy().max() > 0.0  # the pads touched down
    for name in names:
        assert np.array_equal(getattr(runs[0], name).numpy(), getattr(runs[1], name).numpy()), name


# ----------------------------------------------------------------------------- mesh bodies
def cube_spec(side: float, centre, mass: float) -> FreeBodySpec:
    """A free cube (a closed mesh) of ``side`` m about ``centre``: its distance field in
    the body frame, inertia m s^2 / 6, contact points its 8 corners."""
    tm = trimesh.creation.box(extents=(side, side, side))
    shape = sample_mesh_sdf(tm.vertices, tm.faces, side / 32.0, 0.2)
    return FreeBodySpec(np.asarray(centre, float), float(np.sqrt(3.0) * side / 2.0), mass, shape=shape,
                        inertia=np.eye(3) * mass * side**2 / 6.0, points=np.asarray(tm.convex_hull.vertices))


def mesh_integrator(specs, gravity=(0.0, 0.0, -1.62), mu: float = 0.5):
    sf = make_surface_params(ground="plane", free=specs, device="cpu")
    return LanderIntegrator(MODEL, ground=ground(mu), gravity=gravity, surface=sf, device="cpu")


def test_dropped_cube_lands_flat_and_rests():
    """A 0.25 m cube (2700 kg/m^3, 42.2 kg) dropped 0.05 m onto the plane, tilted 5° about
    x: it lands on an edge, tips onto its face and rests on its four corners at z = s/2
    less the static sink of a quarter of its weight on each, and the ledger closes."""
    side, mass = 0.25, 2700.0 * 0.25**3
    err, fb = [], None
    for free in (False, True):
        specs = [cube_spec(side, [0.0, 0.0, side / 2 + 0.05], mass)] if free else []
        integ = mesh_integrator(specs)
        st = far_lander(integ)
        if free:  # tilt the cube by 5 deg about x: its attitude and its start quaternion
            a = np.radians(5.0)
            st.fb_q.assign(np.tile([np.sin(a / 2), 0.0, 0.0, np.cos(a / 2)], (st.fb_q.shape[0], 1)).astype(np.float32))
        en = st.energy.numpy()[0].astype(np.float64)
        e0 = float(en[:3].sum())
        for _ in range(150):
            integ.advance(st, 0.01)
        err.append(closure(st, e0))
        fb = st.free_bodies(1) if free else fb
    z = fb["x"][0, 0, 2]
    sink = (mass * 1.62 / 4.0 / K) ** (1.0 / EXP)  # m, a quarter of the weight on each corner: 2.2e-6
    assert abs(z - (side / 2 - sink)) < 0.1 * sink  # measured 3.5e-9 m from it (sink 2.35e-6 m)
    q = fb["q"][0, 0]
    tilt = np.degrees(2.0 * np.arccos(min(1.0, abs(q[3]))))
    assert tilt < 0.05  # flat on its face (measured 0: below float32's resolution of q, 0.04 deg)
    assert np.linalg.norm(fb["v"][0, 0]) < 1e-5  # measured 5.3e-7 m/s
    assert 0.01 < fb["x"][0, 0, 1] < 0.04  # tipped over its edge towards +y: measured 0.0249 m
    assert abs(err[1] - err[0]) < 0.01 * mass * 1.62 * 0.05  # of the 3.42 J it fell; measured 0.016 J (0.48 %)


def test_pad_strike_on_a_cube_hands_over_the_momentum():
    side, mass = 0.25, 2700.0 * 0.25**3
    probe = mesh_integrator([], gravity=(0.0, 0.0, 0.0), mu=0.0).new_state([0.0, 0.0, 1.0], UP, [0.0, 0.0, 0.0])
    pad = probe.pad_positions()[0, 0]
    reach = MODEL.legs[0].pad_reach
    integ = mesh_integrator([cube_spec(side, [pad[0] + reach + side / 2 + 0.005, pad[1] + 0.03, side / 2], mass)],
                            gravity=(0.0, 0.0, 0.0), mu=0.0)
    st = integ.new_state([0.0, 0.0, 1.0 + side / 2 - pad[2]], UP, [1.0, 0.0, 0.0])
    p0 = momentum_of(st, mass)
    en = st.energy.numpy()[0].astype(np.float64)
    e0 = float(en[:3].sum())
    worst = 0.0
    for _ in range(40):
        integ.advance(st, 0.001)
        worst = max(worst, float(np.abs(momentum_of(st, mass)[:2] - p0[:2]).max()))
    fb = st.free_bodies(1)
    assert 1.0 < fb["v"][0, 0, 0] < 1.3  # measured 1.102 m/s (1.166 struck through its centre)
    # struck 3 cm off its centre: it spins about z with the impulse's moment, m v dy / I (the
    # contact slides along the face as it turns): measured 3.06 rad/s, 0.964 of 3.17
    w_z = fb["w"][0, 0, 2] / (0.03 * mass * fb["v"][0, 0, 0] / (mass * side**2 / 6.0))
    assert 0.92 < w_z < 1.0
    assert worst < 1.0e-6 * p0[0]  # measured 3.9e-5 kg m/s of 311 (1.2e-7)
    assert abs(closure(st, e0)) < 0.002 * e0  # measured 0.057 J of 155 J (0.037 %)


def test_sliding_block_decelerates_at_mu_g():
    """A 0.30 x 0.30 x 0.20 m block (48.6 kg) sliding at 0.8 m/s on its four bottom
    corners (Coulomb µ = 0.5): its speed falls at µ g = 0.81 m/s^2, it does not turn."""
    tm = trimesh.creation.box(extents=(0.3, 0.3, 0.2))
    mass = 2700.0 * 0.018
    spec = FreeBodySpec(np.array([0.0, 0.0, 0.1]), float(np.linalg.norm([0.15, 0.15, 0.1])), mass,
                        shape=sample_mesh_sdf(tm.vertices, tm.faces, 0.3 / 32.0, 0.2),
                        inertia=np.asarray(tm.moment_inertia) * mass / tm.mass,
                        points=np.asarray(tm.convex_hull.vertices))
    integ = mesh_integrator([spec])
    st = far_lander(integ)
    st.fb_v.assign(np.tile([0.8, 0.0, 0.0], (st.fb_v.shape[0], 1)).astype(np.float32))
    integ.advance(st, 0.1)
    v1 = st.free_bodies(1)["v"][0, 0, 0]
    integ.advance(st, 0.5)
    fb = st.free_bodies(1)
    decel = (v1 - fb["v"][0, 0, 0]) / 0.5
    assert decel == pytest.approx(0.5 * 1.62, rel=2e-3)  # measured 0.81027 (0.03 %)
    assert st.fb_npts.numpy()[0] == 4  # on its four bottom corners
    assert np.abs(fb["w"][0, 0]).max() < 1e-4 and abs(fb["v"][0, 0, 1]) < 1e-6  # measured 4.5e-6 rad/s, 0
