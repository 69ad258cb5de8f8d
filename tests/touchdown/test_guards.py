"""Guards: NaN/Inf in the soil or lander state and a collapsing CFL step stop a coupled run
with the step, the quantity and the place named (the last checkpoint kept); the
``--duration`` and ``--no-settle`` options of ``regolith run``."""

from __future__ import annotations

import math
import json

import numpy as np
import pytest

from regolith_sim.config.case import load_case
from regolith_sim.touchdown import checkpoint as ckpt
from regolith_sim.touchdown import guards
from regolith_sim.touchdown.coupled import build_coupled, run_coupled_case
from regolith_sim.touchdown.errors import SimulationError
from regolith_sim.cli import main

from conftest import coarse_case

from conftest import ROOT  # noqa: E402


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    d = tmp_path_factory.mktemp("guards")
    return load_case(coarse_case(d, duration=0.2, frame_rate=10.0))


@pytest.fixture(scope="module")
def built(coarse):
    return build_coupled(coarse, device="cpu", settle=False)


# ------------------------------------------------------------------------- state checks, no stepping

def test_check_soil_names_the_particle_and_quantity(built):
    state, solver = built["state"], built["solver"]
    guards.check_soil(solver, state, 7, 0.01)              # a good state passes
    s = state.stress.numpy()
    keep = s[1234].copy()
    s[1234, 0, 1] = np.nan
    state.stress.assign(s)
    with pytest.raises(SimulationError) as info:
        guards.check_soil(solver, state, 7, 0.01)
    msg = str(info.value)
    assert "soil particle 1234" in msg and "stress is not finite" in msg and "step 7" in msg
    assert info.value.quantity == "stress" and info.value.step == 7
    s[1234] = keep
    state.stress.assign(s)


def test_check_lander_names_leg_and_node(built):
    lst, lm = built["lander_state"], built["lander_model"]
    guards.check_lander(lst, lm, 3, 0.0)
    v = lst.node_v.numpy()
    keep = v.copy()
    v[2 * 2 + 1, 2] = np.inf                               # leg 3, footpad node
    lst.node_v.assign(v)
    with pytest.raises(SimulationError) as info:
        guards.check_lander(lst, lm, 3, 0.0)
    assert str(info.value).endswith("lander state is not finite: leg 3 footpad velocity [quantity: footpad velocity] "
                                    "-- reduce [integrator] substep or the strut/contact stiffnesses; the last "
                                    "checkpoint is kept")
    lst.node_v.assign(keep)
    f = lst.strut_force.numpy()
    f[4 * 1 + 2] = np.nan                                  # leg 2, secondary1
    lst.strut_force.assign(f)
    with pytest.raises(SimulationError, match="leg 2 strut force secondary1"):
        guards.check_lander(lst, lm, 3, 0.0)
    f[4 * 1 + 2] = 0.0
    lst.strut_force.assign(f)


def test_dt_guard():
    g = guards.DtGuard(1e-3)
    g.observe(3e-3, 0, 0.0)
    g.observe(4e-6, 10, 0.01)                              # 750x smaller: still allowed
    with pytest.raises(SimulationError) as info:
        g.observe(2e-6, 20, 0.02, lambda: "soil particle 5")
    assert "collapsed" in str(info.value) and "soil particle 5" in str(info.value)
    assert info.value.quantity == "time step"
    with pytest.raises(SimulationError, match="not a positive finite"):
        guards.DtGuard().observe(math.nan, 0, 0.0)


# ------------------------------------------------------------------------- guards inside a run

def _inject(at_step, fn):
    def hook(step, t, state, lstate):
        if step == at_step:
            fn(state, lstate)
    return hook


def test_nan_in_soil_stops_the_run_and_keeps_the_checkpoint(coarse, tmp_path):
    def nan_velocity(state, lstate):
        v = state.v.numpy()
        v[20000] = np.nan
        state.v.assign(v)

    out = tmp_path / "nan"
    with pytest.raises(SimulationError) as info:
        run_coupled_case(coarse, out, progress=False, settle=False, checkpoint_interval=0.02, frame_rate=0.0,
                         on_step=_inject(25, nan_velocity))
    e = info.value
    # stopped at the next check: the 20-step check (step 40) or the one before a checkpoint
    assert 25 < e.step <= 40 and "soil particle" in str(e) and "is not finite" in str(e)
    assert e.quantity in ("velocity", "position", "velocity_gradient", "stress", "volume")
    ck = ckpt.load_checkpoint(out / ckpt.CHECKPOINT_FILE)     # the last good one is kept
    assert ck.meta["step"] <= 25 and np.all(np.isfinite(ck.arrays["soil.v"]))
    assert not (out / "summary.json").exists()


def test_nan_in_lander_stops_the_run(coarse, tmp_path):
    def nan_pad(state, lstate):
        v = lstate.node_v.numpy()
        v[2 * 3 + 1] = np.nan                                   # leg 4 footpad
        lstate.node_v.assign(v)

    with pytest.raises(SimulationError) as info:
        run_coupled_case(coarse, None, progress=False, settle=False, frame_rate=0.0, on_step=_inject(5, nan_pad))
    # the next check (before the next time-series row or CFL update) names the parts: by then the
    # NaN has reached the body through the struts
    msg = str(info.value)
    assert 5 < info.value.step <= 10 and "lander state is not finite" in msg and "leg 4 " in msg


def test_collapsing_time_step_stops_the_run(coarse, tmp_path):
    def kick(state, lstate):
        v = state.v.numpy()
        v[777] = (0.0, 0.0, 2.0e5)                               # finite, but 4 orders above the wave speed
        state.v.assign(v)

    with pytest.raises(SimulationError) as info:
        run_coupled_case(coarse, None, progress=False, settle=False, frame_rate=0.0, on_step=_inject(10, kick))
    msg = str(info.value)
    assert info.value.step == 10 and "collapsed" in msg and "soil particle 777" in msg
    assert info.value.quantity == "time step"


RIGID = ROOT / "cases" / "examples" / "cel_rigid_flat.toml"


def test_run_duration_and_no_settle_options(tmp_path, capsys):
    """``regolith run --duration S --no-settle``: the MPM run stops at S s of simulated
    time without settling the block; a duration out of range and --no-settle on a rigid
    terrain are one-line errors naming the field."""

    mpm = ROOT / "cases" / "paper" / "case_07.toml"
    out = tmp_path / "c07"
    assert main(["run", str(mpm), "--out", str(out), "--resolution", "coarse", "--duration", "0.02",
                 "--no-settle", "--frame-rate", "0", "--no-progress"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["simulated_s"] == pytest.approx(0.02, rel=1e-6)
    assert 0 < s["steps"] < 20
    capsys.readouterr()
    assert main(["run", str(mpm), "--out", str(tmp_path / "x"), "--duration", "-1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("regolith run: error: argument --duration:") and "0 < x <= 600 s" in err and "\n" not in err
    assert main(["run", str(RIGID), "--out", str(tmp_path / "r"), "--no-settle", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "settle" in err and "MPM cases only" in err and "\n" not in err
