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


def test_the_filter_is_scipys_first_order_hold_and_lfilter():
    """The hand-written discretisation and recurrence against scipy.signal (which the package does
    not import: a second of start-up): cont2discrete(foh) and lfilter from rest, over two chunks."""
    from scipy.signal import cont2discrete, lfilter, lfilter_zi

    from cableloop.controller.preflight import _elastic_filter, _filter, elastic_accel

    for w, dt in ((576.0, 1e-3), (447.0, 5e-4), (3000.0, 1e-3)):
        num, den, _ = cont2discrete(([w * w], [1.0, 0.0, w * w]), dt, method="foh")
        b, a = _elastic_filter(w, dt)
        np.testing.assert_allclose(b, np.ravel(num), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(a, den, rtol=1e-12, atol=1e-14)
        x = np.random.default_rng(3).normal(0, 5.0, (300, 3))
        want = lfilter(b, a, x, axis=0, zi=lfilter_zi(b, a)[:, None] * x[:1])[0]
        np.testing.assert_allclose(elastic_accel(x, w, dt), want, rtol=1e-9, atol=1e-9)
        state = np.repeat(x[:1], 4, axis=0)
        two = np.concatenate([_filter((b, a), x[:123], state), _filter((b, a), x[123:], state)])
        np.testing.assert_allclose(two, want, rtol=1e-9, atol=1e-9)


def test_a_run_imports_no_scipy_signal():
    import subprocess
    import sys

    code = ("import sys, io, contextlib\nfrom cableloop.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            f"    main(['hil', {str(CONFIGS / 'planar.toml')!r}, '--to', '0.05,0', '--move-time', '0.5', '--json'])\n"
            "print('scipy.signal' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "False"


def test_a_plan_reports_the_cable_force_that_bound_it():
    """`plan --json`: the elastic cable force beside Eq. 10's; it is the one at the margin."""
    from cableloop.controller.planner import GeometricPath, PlanLimits, plan

    rig = _rig("planar")
    mech, ctl = rig.mech, rig.cfg.control
    lim = PlanLimits.from_control(ctl)
    pl = plan(mech, ctl, GeometricPath(np.stack([mech.p_ref, np.array([0.19, 0.19])])), lim)
    d = pl.as_dict()
    assert d["min_cable_force_elastic"] == pytest.approx(preflight(mech, ctl, pl.trajectory()).min_cable_force_elastic)
    assert lim.margin - 0.01 <= d["min_cable_force_elastic"] <= lim.margin + 0.03 < d["min_cable_force"]
