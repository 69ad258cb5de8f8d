"""Free bodies of the rigid ground in the lander kernel (lander/free_body.py): a loose
solid sphere dropped on the ground comes to rest on it, one at rest stays at rest, a pad
striking it sideways hands over momentum (and the energy ledger closes), batch landers
each move their own copy, and a free body nobody touches leaves the lander bit for bit."""

from __future__ import annotations

import numpy as np
import warp as wp

from regolith_sim.config.lander import load_lander
from regolith_sim.contact import make_friction_params, make_ground_params, make_normal_params
from regolith_sim.contact.surface import FreeSphereSpec, make_surface_params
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
    sf = make_surface_params(ground="plane", free=[FreeSphereSpec(np.asarray(c, float), R, M) for c in free],
                             device="cpu")
    return LanderIntegrator(MODEL, n=n, ground=ground(mu), gravity=gravity, surface=sf, substep=substep,
                            device="cpu")


def closure(state: LanderState, e0: float, i: int = 0) -> float:
    """J: kinetic + potential + elastic + absorbed + dissipated - initial - external work."""
    en = state.energy.numpy()[i].astype(np.float64)
    return float(en[:7].sum() - e0 - en[7])


def momentum(state: LanderState, i: int = 0) -> np.ndarray:
    """kg m/s of lander i's body, knees, pads and its free body 0."""
    p = MODEL.body_mass * state.body_v.numpy()[i].astype(np.float64)
    nv = state.node_v.numpy().reshape(state.n, MAX_LEGS, 2, 3)[i].astype(np.float64)
    for k, leg in enumerate(MODEL.legs):
        p = p + leg.pad_mass * nv[k, 1]
        if not leg.knee_at_pad:
            p = p + leg.knee_mass * nv[k, 0]
    return p + M * state.free_bodies(1)["v"][i, 0]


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
