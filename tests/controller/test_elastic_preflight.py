"""The pre-flight on elastic cables: the cable mode against the plant's, the predicted cable
forces against the HIL plant's true tensions, and the shortest move it allows run in HIL."""

import numpy as np
import pytest

from cableloop.app import compose
from cableloop.app.checks import checked_preflight
from cableloop.app.hil import run_hil
from cableloop.controller.preflight import preflight
from cableloop.controller.trajectory import Quintic, Sinusoid
from cableloop.hil_sim.plant import Plant, PlantParams
from cableloop.mechanism.cable_mode import cable_mode
from cableloop.mechanism.frequency import default_amplitude, direction_vector, feasible_frequency
from tests.conftest import CONFIGS


def _rig(name: str):
    return compose.load(CONFIGS / f"{name}.toml")


@pytest.mark.parametrize("name", ["planar", "spatial"])
def test_the_cable_mode_is_the_plants(name):
    """The linear model against the plant's own (the eigenvalues of its full ODE's numerical
    Jacobian, with pulley mass and preload), at the plant's cable stiffness; and √kc scaling."""
    rig = _rig(name)
    plant = Plant(rig.mech, PlantParams(cable_ea=rig.plant_cfg.sim.cable_ea))
    kc = float(np.mean(plant.kc))
    assert cable_mode(rig.mech, kc) == pytest.approx(plant.cable_mode(), rel=0.01)
    assert cable_mode(rig.mech, 4 * kc) == pytest.approx(2 * cable_mode(rig.mech, kc), rel=1e-9)
    assert cable_mode(rig.mech, 0.0) == np.inf


@pytest.mark.parametrize("name", ["planar", "spatial"])
def test_the_elastic_cable_force_bounds_the_plants_true_tension(name):
    """Quintic moves 1.2x and 1.5x the rigid model's shortest: the HIL plant's lowest true
    tension lies at or above the pre-flight's elastic prediction (undamped: a bound; the plant's
    cables are damped, ζ 3 %) and within 0.7 N of it, where the rigid Eq. 10 is too optimistic."""
    rig = _rig(name)
    mech, ctl = rig.mech, rig.cfg.control
    end = mech.p_ref + 0.25 * mech.size * direction_vector(mech, "centre")
    for T in (0.111, 0.139):
        move = Quintic(mech.p_ref, end, T)
        rep = preflight(mech, ctl, move)
        true = run_hil(rig, move).summary["min_tension"]
        assert rep.min_cable_force_elastic - 0.02 <= true <= rep.min_cable_force_elastic + 0.7, (T, rep, true)
        assert rep.min_cable_force > true  # Eq. 10 alone promises more than the cables give


@pytest.mark.parametrize("name", ["planar", "spatial"])
def test_the_shortest_move_offered_keeps_the_cables_taut(name):
    """The shortest --move-time the pre-flight offers, run in HIL: every cable above the margin.
    The rigid model's shortest (the elastic check off) slackens a cable."""
    rig = _rig(name)
    mech, ctl = rig.mech, rig.cfg.control
    end = mech.p_ref + 0.25 * mech.size * direction_vector(mech, "centre")
    rep = checked_preflight(mech, ctl, Quintic(mech.p_ref, end, 0.01))
    s = run_hil(rig, Quintic(mech.p_ref, end, rep.min_move_time * 1.001)).summary
    assert s["slack_events"] == 0 and s["min_tension"] >= ctl.tension_margin, s["min_tension"]
    import dataclasses

    rigid = dataclasses.replace(ctl, cable_stiffness=0.0)
    short = checked_preflight(mech, rigid, Quintic(mech.p_ref, end, 0.01)).min_move_time
    assert short < 0.95 * rep.min_move_time
    assert run_hil(rig, Quintic(mech.p_ref, end, short * 1.001), force=True).summary["min_tension"] < 0.1


def test_a_sinusoid_is_judged_as_before():
    """No jerk steps (its ramp is smooth): the elastic forces within 2 % of Eq. 10's."""
    rig = _rig("planar")
    mech, ctl = rig.mech, rig.cfg.control
    e = direction_vector(mech, "centre")
    amp = 0.5 * default_amplitude(mech, "centre")
    w = feasible_frequency(mech, e, amp, ctl.tension_margin).omega_max
    rep = preflight(mech, ctl, Sinusoid(e, amp, 0.9 * w, periods=2, ramp_periods=1))
    assert rep.ok
    assert rep.min_cable_force_elastic == pytest.approx(rep.min_cable_force, rel=0.02)
