"""The law's correction changes by at most ``correction_slew`` a second: checked against the
reference model (mechanism.dynamics), and in HIL where it matters, a stall of the loop."""

import argparse
import dataclasses

import numpy as np
import pytest

from cableloop.app import compose
from cableloop.app.control import build_trajectory, trajectory_defaults
from cableloop.app.hil import run_hil
from cableloop.config import load_config
from cableloop.controller.law import CorrectionLimit, control_law
from cableloop.errors import ConfigError
from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces, forward_dynamics
from cableloop.mechanism.fast import PointModel
from tests.conftest import CONFIGS
from tests.mechanism.helpers import workspace_points


def test_the_limited_correction_is_the_reference_law_at_the_scaled_correction(mech):
    """Unlimited: the reference correction c. Limited to ``step``: c' = c₀ + f (c - c₀) with f the
    largest ≤ 1 keeping every actuator's |Bm (c' - c₀)| ≤ step (Bm c = fm(p̈ + c) - fm(p̈), Eq. 11
    being affine in p̈), and Eq. 10 predicted at c'."""
    pm = PointModel(mech)
    rng = np.random.default_rng(5)
    T, kp, kd = 1e-3, 1600.0, 80.0
    limited = 0
    for p_hat in workspace_points(mech, rng, 12):
        v_hat = rng.normal(0, 0.3, mech.d)
        fm_now = actuator_force(mech, p_hat, v_hat, np.zeros(mech.d)) + rng.normal(0, 1.0, mech.n)
        ref = (p_hat + rng.normal(0, 2e-3, mech.d), rng.normal(0, 0.3, mech.d), rng.normal(0, 3.0, mech.d))
        mid = (p_hat + rng.normal(0, 1e-4, mech.d), rng.normal(0, 0.3, mech.d), rng.normal(0, 3.0, mech.d))
        s, sdot = 1.0, 0.0
        a_now = forward_dynamics(mech, p_hat, v_hat, fm_now)
        p1, v1 = p_hat + v_hat * T + 0.5 * a_now * T * T, v_hat + a_now * T
        c = kp * (ref[0] - p1) + kd * (ref[1] * s - v1)
        c0 = c + rng.normal(0, 3.0, mech.d)  # last cycle's correction
        m_a = mid[2] * s * s + mid[1] * sdot
        ff = actuator_force(mech, mid[0], mid[1] * s, m_a)
        dF = actuator_force(mech, mid[0], mid[1] * s, m_a + (c - c0)) - ff
        step = 0.5 * float(np.max(np.abs(dF))) if rng.random() < 0.7 else 2.0 * float(np.max(np.abs(dF)))
        f = min(1.0, step / float(np.max(np.abs(dF))))
        limited += f < 1.0
        c_lim = c0 + f * (c - c0)
        lim = CorrectionLimit(step, c0.copy(), np.zeros(mech.d))
        fm, fa, fb = control_law(pm, p_hat, v_hat, fm_now, T, ref, mid, s, sdot, kp, kd, limit=lim)
        np.testing.assert_allclose(lim.out, c_lim, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fm, actuator_force(mech, mid[0], mid[1] * s, m_a + c_lim), rtol=1e-8, atol=1e-8)
        fa_ref, fb_ref = dynamic_cable_forces(mech, p1, ref[2] * s * s + c_lim)
        np.testing.assert_allclose(fa, fa_ref, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fb, fb_ref, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(lim.prev, c0)  # read, never written: the caller commits once a cycle
        this = lim.out.copy()
        lim.commit()
        np.testing.assert_array_equal(lim.prev, this)
    assert 3 <= limited <= 11


def _stalled(name: str, slew: float | None, stall: float = 0.045):
    cfg = load_config(CONFIGS / f"{name}.toml")
    if slew is not None:
        cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, correction_slew=slew))
    rig = compose.build(cfg)
    traj = build_trajectory(rig, argparse.Namespace(**trajectory_defaults()))
    return run_hil(rig, traj, stalls=((1.0, stall),) if stall else ()).summary


@pytest.mark.parametrize("name", ["planar", "spatial"])
def test_after_a_stall_below_the_watchdog_the_run_recovers_with_taut_cables(name):
    """45 ms without a SYNC (the nodes hold their forces; their watchdog is 50 ms): the plant
    drifts 1-2 mm. Corrected in one step, the force jump (~20 N) rings the cable mode: a cable
    goes slack or the innovation gate stops the run. At the shipped limit the run completes."""
    s = _stalled(name, None)
    assert s["completed"] and s["estop"] is None, s["estop"]
    assert s["slack_events"] == 0 and s["min_tension"] > 1.0, s["min_tension"]
    assert s["tracking_rms"]["truth"] < 5e-4
    off = _stalled(name, 0.0)
    assert off["slack_events"] > 0 or off["estop"] is not None or off["min_tension"] < 0.5 * s["min_tension"]


def test_the_limit_leaves_a_nominal_run_alone():
    """The shipped default run on the planar robot: the same tracking with and without it."""
    on, off = _stalled("planar", None, 0.0), _stalled("planar", 0.0, 0.0)
    assert on["tracking_rms"]["truth"] == pytest.approx(off["tracking_rms"]["truth"], rel=1e-6)
    assert on["min_tension"] == pytest.approx(off["min_tension"], rel=1e-6)


def test_a_negative_slew_is_refused_naming_the_key(tmp_path):
    text = (CONFIGS / "planar.toml").read_text().replace("[control]", "[control]\ncorrection_slew = -1.0", 1)
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match="correction_slew"):
        load_config(p)
