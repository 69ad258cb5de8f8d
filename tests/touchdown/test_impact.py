"""The rigid-impactor case kind (regolith_sim.config.impact, regolith_sim.touchdown.impact):
free fall until contact, momentum of body + soil, a body at rest carrying its weight,
penetration along gravity from the initial surface, the outputs, one-line input errors.
Small soil-3 blocks on the CPU (quarter symmetry, roller symmetry planes)."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
import warp as wp

from regolith_sim.config.errors import ConfigError
from regolith_sim.config.impact import parse_impact, shape_volume
from regolith_sim.config.loader import load_kind
from regolith_sim.config.matrix import dumps_toml
from regolith_sim.io.timeseries import read_timeseries_csv
from regolith_sim.touchdown.impact import COLUMNS, build_impact, impact_metrics, run_impact, step_impact
from regolith_sim.touchdown.run import headline, run_case_file

wp.config.quiet = True
G = 1.62

BASE = {
    "kind": "impact", "name": "t", "gravity": G, "duration": 0.1, "soil": "soil3",
    "impactor": {"shape": "sphere", "diameter": 0.2, "density": 2000.0, "speed": 1.0},
    "contact": {"friction": 0.5},
    "block": {"size": [0.6, 0.6], "depth": 0.3, "cell_size": 0.05, "symmetry": "quarter", "sides": "absorbing",
              "bottom": "fixed", "initial_stress": "geostatic"},
    "output": {"timeseries_rate": 2000.0},
}


def _case(**changes):
    d = copy.deepcopy(BASE)
    for key, value in changes.items():
        node = d
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        if value is None:
            node.pop(parts[-1], None)
        else:
            node[parts[-1]] = value
    return parse_impact(d, source="t.toml")


# --------------------------------------------------------------------------- free fall
def test_impactor_falls_freely_until_its_surface_reaches_the_particles():
    """Released 2h + 1 cm above the soil: no soil force and the exact free-fall path until
    the sphere's lowest point reaches the particles' surface (the initial surface, z = 0,
    with the geostatic start); loaded from that step on."""
    h, gap = 0.05, 0.11
    s = build_impact(_case(**{"impactor.gap": gap}))
    zs = s.surface_z
    x = s.state.x.numpy().astype(np.float64)
    dp = float(np.cbrt(s.state.volume0.numpy()[0]))
    assert float(x[:, 2].max()) + 0.5 * dp == pytest.approx(zs, abs=1e-6)  # the particles' surface
    rec = step_impact(s, duration=0.16)
    t, pen, fz, v = rec.t, rec.penetration, rec.force[:, 2], rec.velocity
    v_rel = s.release_speed
    assert v_rel == pytest.approx(math.sqrt(1.0 - 2.0 * G * gap))  # reaches the surface at 1 m/s
    first = int(np.argmax(fz > 0.0))
    assert first > 10 and np.all(fz[:first] == 0.0) and np.all(rec.force[:first] == 0.0)
    free = -gap + v_rel * t[:first] + 0.5 * G * t[:first] ** 2
    assert np.max(np.abs(pen[:first] - free)) < 2e-6  # measured 2.2e-7 m (float32 positions), 137 free steps
    # the first loaded step is the first whose mid-step sphere overlaps a particle ball
    # (radius dp/2, at its initial position: the soil moves by < 1e-5 m before contact)
    R = 0.5 * s.cfg.diameter
    centre = np.array([s.axis_xy[0], s.axis_xy[1], 0.0])

    def min_gap(k):
        pen_mid = (pen[k - 1] if k else -gap) + 0.5 * rec.dt[k] * (v[k - 1] if k else v_rel)
        c = centre + [0.0, 0.0, zs - pen_mid + R]
        return float(np.min(np.linalg.norm(x - c, axis=1)) - R - 0.5 * dp)

    assert min_gap(first - 1) > -1e-5 and min_gap(first) < 1e-5  # measured +6.3e-4 m and -2.6e-4 m
    # (a ball on the particle balls: the lowest point is then 0.8 mm below the surface plane)
    assert s.impact_speed == pytest.approx(1.0)
    m = impact_metrics(rec, s.impact_speed, s.mass, G)
    # the contact time is when the free fall reaches the surface
    t_free = (-v_rel + math.sqrt(v_rel**2 + 2 * G * gap)) / G
    assert m["contact_time_s"] == pytest.approx(t_free, abs=1e-5)
    assert h == s.cell_size


# --------------------------------------------------------------------------- momentum
def test_momentum_of_body_and_soil_is_conserved_over_the_impact():
    """The vertical momentum of body + soil changes by gravity's impulse and the boundary
    faces' impulse alone (the symmetry planes carry no vertical force) over the impact of
    the sphere at 1 m/s."""
    s = build_impact(_case())
    solver, state, body = s.solver, s.state, s.body
    bnd = np.zeros(3)

    def momentum_grid():
        m = solver.grid.mass.numpy().astype(np.float64)
        vel = solver.grid.vel.numpy().astype(np.float64)
        return np.einsum("ijk,ijkl->l", m, vel)

    plain = solver.grid_boundary

    def probe(dt, capture=False):
        nonlocal bnd
        p0 = momentum_grid()
        plain(dt, capture)
        bnd = bnd + (momentum_grid() - p0)

    solver.grid_boundary = probe

    def total():
        ps = (state.mass.numpy().astype(np.float64)[:, None] * state.v.numpy().astype(np.float64)).sum(axis=0)
        return ps + body.mass_np[0] * body.velocities_np()[0]

    m_soil = float(state.mass.numpy().astype(np.float64).sum())
    p0 = total()
    rec = step_impact(s, duration=0.08)
    T = float(rec.t[-1])
    p1 = total()
    res = p1[2] - p0[2] - (m_soil + body.mass_np[0]) * (-G) * T - bnd[2]
    scale = body.mass_np[0] * s.impact_speed  # the (modelled) impact momentum
    assert rec.force[:, 2].max() > 5.0 * s.mass * G  # an impact took place (measured peak 415 N, weight 13.6 N)
    assert abs(res) < 1e-4 * scale  # measured 2.2e-7 of the impact momentum (float32 round-off)
    assert rec.velocity[-1] < 0.0  # the soil stopped the sphere and threw it back (measured -0.59 m/s)


# --------------------------------------------------------------------------- rest
@pytest.fixture(scope="module")
def resting():
    """A 20 kg flat disc (D 0.3 m) set on soil 3 at rest (no gap, no speed), 0.6 s."""
    cfg = _case(**{"impactor": {"shape": "disc", "diameter": 0.3, "thickness": 0.05, "mass": 20.0, "speed": 0.0},
                   "block.size": [0.9, 0.9], "block.depth": 0.4, "block.initial_stress": "settle", "duration": 0.6})
    s = build_impact(cfg)
    rec = step_impact(s)
    return s, rec


def test_impactor_resting_on_the_soil_carries_its_weight_without_drift(resting):
    s, rec = resting
    W = s.mass * G
    late = rec.t > 0.4
    fz = rec.force[late, 2]
    assert np.sum(fz * rec.dt[late]) / np.sum(rec.dt[late]) == pytest.approx(W, rel=0.02)  # measured -0.05 %
    pen = rec.penetration[late]
    assert abs(pen[-1] - pen[0]) < 3e-5  # no drift over the last 0.2 s (measured 9e-6 m)
    assert np.max(np.abs(rec.velocity[late])) < 2e-3  # at rest (measured 0.74 mm/s)
    assert 0.0 < pen.mean() < 1e-3  # it sank a little into the soil (measured 0.18 mm)


# --------------------------------------------------------------------------- penetration, outputs
def test_pushed_disc_penetration_is_measured_along_gravity_from_the_initial_surface(tmp_path):
    """A disc pushed at 0.2 m/s from 1 cm above the surface: penetration = v t - gap exactly
    (the lowest point below the initial surface), and the outputs are written."""
    cfg = _case(**{"impactor": {"shape": "disc", "diameter": 0.3, "thickness": 0.05, "mass": 1.0, "speed": 0.2,
                                "motion": "pushed", "push_depth": 0.05, "gap": 0.01},
                   "duration": 0.5, "output.timeseries_rate": 200.0})
    summ = run_impact(cfg, tmp_path / "run")
    ts = read_timeseries_csv(tmp_path / "run" / "timeseries.csv")
    assert tuple(ts) == COLUMNS
    t, pen = ts["time_s"], ts["penetration_m"]
    assert np.max(np.abs(pen - (0.2 * t - 0.01))) < 2e-6
    assert np.all(ts["lowest_point_z_m"] == -pen)
    assert summ["max_penetration_m"] == pytest.approx(0.05, abs=1e-6)
    assert summ["simulated_s"] == pytest.approx(0.3, rel=1e-9)
    assert ts["soil_force_N"][t < 0.05].max() == 0.0 and ts["soil_force_N"][-1] > 0.0
    assert [b["penetration_m"] for b in summ["bearing"]] == [0.01, 0.02, 0.03, 0.04, 0.05]
    area = math.pi * 0.3**2 / 4
    assert summ["bearing"][-1]["pressure_kPa"] == pytest.approx(summ["bearing"][-1]["force_N"] / area / 1e3)
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["mode"] == "impact"
    for name in ("config.resolved.toml", "impact_history.png", "impact_force_penetration.png"):
        assert (tmp_path / "run" / name).is_file()
    # the row force is the mean over each row's interval: the rows carry the impulse
    dt_row = np.diff(t)
    assert np.sum(ts["soil_force_N"][1:] * dt_row) == pytest.approx(summ["impulse_Ns"], rel=1e-6)


def test_run_case_file_dispatches_impact_files(tmp_path):
    d = copy.deepcopy(BASE)
    d["duration"] = 0.01
    p = tmp_path / "imp.toml"
    p.write_text(dumps_toml(d), encoding="utf-8")
    assert load_kind(p)[0] == "impact"
    s = run_case_file(p, tmp_path / "out", progress=False)
    assert s["mode"] == "impact" and (tmp_path / "out" / "timeseries.csv").is_file()
    with pytest.raises(ConfigError, match="resume") as e:
        run_case_file(p, tmp_path / "out2", resume=True)
    assert "\n" not in str(e.value)


# --------------------------------------------------------------------------- config
def test_derived_mass_speed_and_cell_sizes():
    c = _case(**{"impactor": {"shape": "sphere", "diameter": 0.0254, "density": 7800.0, "drop_height": 0.2},
                 "gravity": 9.81, "block.cell_size": None, "block.size": None, "block.depth": None})
    assert c.mass == pytest.approx(7800.0 * math.pi * 0.0254**3 / 6.0)
    assert c.impact_speed == pytest.approx(math.sqrt(2 * 9.81 * 0.2))
    assert c.cell_size_for() == pytest.approx(0.0254 / 8) and c.cell_size_for("finest") == pytest.approx(0.0254 / 32)
    assert c.block_size() == pytest.approx((8 * 0.0254, 8 * 0.0254, 5 * 0.0254))
    f = _case(**{"impactor": {"shape": "footpad", "lander": "cel_study", "speed": 2.0}})
    assert f.mass == pytest.approx(5.6) and f.dimensions() == {"diameter": 0.3, "sphere_radius": 0.36, "thickness": 0.01}
    assert shape_volume("cone", 0.1, height=0.3) == pytest.approx(math.pi * 0.05**2 * 0.1)


BAD = [
    ({"impactor.shape": "cube"}, "impactor.shape"),
    ({"impactor.diameter": None}, "diameter"),
    ({"impactor.mass": 1.0}, "mass"),
    ({"impactor.density": None}, "mass"),
    ({"impactor.drop_height": 0.1}, "speed"),
    ({"impactor.height": 0.1}, "height"),
    ({"impactor.speed": -1.0}, "impactor.speed"),
    ({"gravity": -9.81}, "gravity"),
    ({"block.cell_size": 0.15}, "block.cell_size"),
    ({"block.size": [0.1, 0.6]}, "block.size"),
    ({"block.size": [-0.6, 0.6]}, "block.size"),
    ({"block.resolutions": {"a": 0.0}}, "block.resolutions"),
    ({"impactor.motion": "pushed"}, "push_depth"),
    ({"soil": "soil9"}, "soil"),
    ({"soil": {"preset": "soil1", "friction_angle": 95.0}}, "soil.friction_angle"),
    ({"impactor": {"shape": "footpad", "lander": "no_such_lander", "speed": 1.0}}, "lander"),
    ({"block.symmetry": "eighth"}, "block.symmetry"),
    ({"block.resolution": "ultra", "block.cell_size": None}, "resolution"),
    ({"contact.friction": -0.1}, "contact.friction"),
    ({"integrator.bulk_viscosity": [-1.0, 0.0]}, "integrator.bulk_viscosity"),
    ({"impactor.colour": "red"}, "impactor.colour"),
]


@pytest.mark.parametrize("change,word", BAD, ids=[w for _, w in BAD])
def test_bad_inputs_give_one_line_errors(change, word):
    with pytest.raises(ConfigError) as e:
        _case(**change)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("t.toml: ") and word in msg
    # the problem and what is allowed (pydantic's "Input should be ..." lists the allowed values)
    assert any(w in msg for w in ("allowed", "should be", "give", "needs", "unknown key"))


SHAPES = [
    {"shape": "sphere", "diameter": 0.2, "density": 2000.0, "speed": 1.0},
    {"shape": "cylinder", "diameter": 0.2, "length": 0.3, "mass": 5.0, "speed": 1.0},
    {"shape": "cone", "diameter": 0.2, "height": 0.2, "mass": 5.0, "drop_height": 0.1},
    {"shape": "disc", "diameter": 0.2, "thickness": 0.05, "mass": 5.0, "speed": 1.0},
    {"shape": "footpad", "sphere_radius": 0.36, "diameter": 0.2, "thickness": 0.01, "mass": 5.6, "speed": 1.0},
]


@pytest.mark.parametrize("imp", SHAPES, ids=[s["shape"] for s in SHAPES])
def test_every_shape_is_placed_with_its_lowest_point_at_the_gap(imp):
    """Each shape's lowest point starts ``gap`` above the surface and falls freely there."""
    s = build_impact(_case(impactor=dict(imp, gap=0.03)))
    rec = step_impact(s, duration=0.005)
    assert rec.t0_penetration == pytest.approx(-0.03, abs=1e-6)
    assert np.all(rec.force == 0.0)
    t = rec.t
    assert rec.penetration == pytest.approx(-0.03 + s.release_speed * t + 0.5 * G * t**2, abs=2e-6)
    assert s.shape.kind == {"disc": "flat_disc", "footpad": "sphere_segment"}.get(imp["shape"], imp["shape"])


def test_headline_of_an_impact_names_penetration_and_peak_force():
    line = headline({"case": "sd5", "mode": "impact", "status": "complete", "max_penetration_m": 0.0123,
                     "peak_force_N": 4.567})
    assert line == "sd5 (impact): complete; max penetration 12.3 mm, peak soil force 4.567 N"
    assert headline({"case": "sd5", "mode": "impact"}) == "sd5 (impact): complete"
