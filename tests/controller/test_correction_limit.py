"""The law's correction, shaped between cycles: notched at the cable mode and its change limited
to ``correction_slew``. Checked against the reference model (mechanism.dynamics) and scipy's
filter, and in HIL where it matters: a stall of the loop, a sensor that reports late."""

import argparse
import dataclasses

import numpy as np
import pytest

from cableloop.app import compose
from cableloop.app.control import build_trajectory, trajectory_defaults
from cableloop.app.hil import run_hil
from cableloop.config import load_config
from cableloop.controller.law import CorrectionShaping, control_law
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
        lim = CorrectionShaping.make(mech.d, step)
        lim.hist[:4] = c  # the notch off: its history does not matter, only that there is one
        lim.hist[4] = c0
        before = lim.hist.copy()
        fm, fa, fb = control_law(pm, p_hat, v_hat, fm_now, T, ref, mid, s, sdot, kp, kd, shaping=lim)
        np.testing.assert_allclose(lim.out[4], c_lim, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fm, actuator_force(mech, mid[0], mid[1] * s, m_a + c_lim), rtol=1e-8, atol=1e-8)
        fa_ref, fb_ref = dynamic_cable_forces(mech, p1, ref[2] * s * s + c_lim)
        np.testing.assert_allclose(fa, fa_ref, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fb, fb_ref, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(lim.hist, before)  # read, never written: the caller commits once a cycle
        this = lim.out.copy()
        lim.commit()
        np.testing.assert_array_equal(lim.hist, this)
    assert 3 <= limited <= 11


def _stalled(name: str, slew: float | None, stall: float = 0.045, width: float | None = None):
    cfg = load_config(CONFIGS / f"{name}.toml")
    if slew is not None:
        cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, correction_slew=slew))
    if width is not None:
        cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, cable_notch_width=width))
    rig = compose.build(cfg)
    traj = build_trajectory(rig, argparse.Namespace(**trajectory_defaults()))
    return run_hil(rig, traj, stalls=((1.0, stall),) if stall else ()).summary


@pytest.mark.parametrize("name", ["planar", "spatial"])
def test_after_a_stall_below_the_watchdog_the_run_recovers_with_taut_cables(name):
    """45 ms without a SYNC (the nodes hold their forces; their watchdog is 50 ms): the plant
    drifts 1-2 mm. Corrected in one step, the force jump (~20 N) rings the cable mode: a cable
    goes slack or the innovation gate stops the run. Shaped (the step limit, the notch at the
    cable mode, or both as shipped) the run completes."""
    s = _stalled(name, None)
    assert s["completed"] and s["estop"] is None, s["estop"]
    assert s["slack_events"] == 0 and s["min_tension"] > 1.0, s["min_tension"]
    assert s["tracking_rms"]["truth"] < 5e-4
    for slew, width in ((0.0, None), (None, 0.0)):  # either the step limit or the notch alone keeps them taut
        one = _stalled(name, slew, width=width)
        assert one["completed"] and one["slack_events"] == 0, (slew, width, one["estop"])
    off = _stalled(name, 0.0, width=0.0)
    assert off["slack_events"] > 0 or off["estop"] is not None or off["min_tension"] < 0.5 * s["min_tension"]


def test_the_limit_leaves_a_nominal_run_alone():
    """The shipped default run on the planar robot: the same tracking with and without it."""
    on, off = _stalled("planar", None, 0.0), _stalled("planar", 0.0, 0.0)
    assert on["tracking_rms"]["truth"] == pytest.approx(off["tracking_rms"]["truth"], rel=1e-6)
    assert on["min_tension"] == pytest.approx(off["min_tension"], rel=1e-6)


@pytest.mark.parametrize("line, key", [
    ("correction_slew = -1.0", "correction_slew"),
    ("correction_slew = 1e-9", "correction_slew"),  # the feedback frozen
    ("cable_notch_width = -0.5", "cable_notch_width"),
    ("cable_notch_width = 10.0", "cable_notch_width"),  # its band over Nyquist: an unstable biquad
    ("rate = 250.0\nkd = 40.0\ndisturbance_bandwidth = 10.0\ncable_notch_width = 2.0", "cable_notch_width"),
])
def test_bad_shaping_settings_are_refused_naming_the_key(tmp_path, line, key):
    text = (CONFIGS / "planar.toml").read_text().replace("rate = 1000.0", "", 1)
    if "rate =" not in line:
        line += "\nrate = 1000.0"
    p = tmp_path / "bad.toml"
    p.write_text(text.replace("[control]", "[control]\n" + line, 1))
    with pytest.raises(ConfigError, match=key):
        compose.load(p)


def test_the_notch_is_the_biquad_over_the_cycles(mech):
    """Twenty cycles of the law with the notch on (no step limit): its output is scipy's filter of
    the reference corrections, started at rest at the first; Eq. 11 is taken at that output."""
    from scipy.signal import lfilter, lfilter_zi

    pm = PointModel(mech)
    rng = np.random.default_rng(8)
    T, kp, kd = 1e-3, 1600.0, 80.0
    sh = CorrectionShaping.from_control(mech.d, T, 0.0, 560.0, 1.0)
    b, a = sh.shape[:3], np.r_[1.0, sh.shape[3:5]]
    raw, got, fms, refs = [], [], [], []
    p0 = workspace_points(mech, rng, 1)[0]
    for _ in range(20):
        p_hat, v_hat = p0 + rng.normal(0, 1e-3, mech.d), rng.normal(0, 0.2, mech.d)
        fm_now = actuator_force(mech, p_hat, v_hat, np.zeros(mech.d))
        ref = (p0 + rng.normal(0, 1e-3, mech.d), rng.normal(0, 0.2, mech.d), rng.normal(0, 2.0, mech.d))
        a_now = forward_dynamics(mech, p_hat, v_hat, fm_now)
        p1, v1 = p_hat + v_hat * T + 0.5 * a_now * T * T, v_hat + a_now * T
        raw.append(kp * (ref[0] - p1) + kd * (ref[1] - v1))
        fm, _, _ = control_law(pm, p_hat, v_hat, fm_now, T, ref, ref, 1.0, 0.0, kp, kd, shaping=sh)
        got.append(sh.out[4].copy())
        fms.append(fm)
        refs.append(ref)
        sh.commit()
    raw = np.array(raw)
    want = lfilter(b, a, raw, axis=0, zi=lfilter_zi(b, a)[:, None] * raw[:1])[0]
    np.testing.assert_allclose(np.array(got), want, rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(want - raw)) > 1.0  # the notch did something to these corrections
    for fm, ref, c in zip(fms, refs, want):
        np.testing.assert_allclose(fm, actuator_force(mech, ref[0], ref[1], ref[2] + c), rtol=1e-8, atol=1e-8)


def _late(name: str, latency: int, width: float | None, tmp_path):
    plant = tmp_path / "late.toml"
    plant.write_text(f"[sim]\nlatency_cycles = {latency}\n")
    rig = compose.load(CONFIGS / f"{name}.toml", plant)
    if width is not None:
        rig = compose.build(dataclasses.replace(rig.cfg, control=dataclasses.replace(rig.cfg.control,
                                                                                     cable_notch_width=width)), plant)
    traj = build_trajectory(rig, argparse.Namespace(**trajectory_defaults()))
    return run_hil(rig, traj).summary


@pytest.mark.parametrize("name, latency", [("planar", 2), ("spatial", 3)])
def test_a_sensor_that_reports_late_does_not_drive_the_cable_mode(name, latency, tmp_path):
    """Readings 2 (planar) or 3 (spatial) SYNCs old, the least that does it: without the notch the
    feedback drives the cable mode (cables slack again and again; on the spatial robot until an
    innovation stop); with it the run completes taut, up to 4 SYNCs late, with the tracking error
    the latency itself leaves (the estimate lags the plant by the latency's worth of motion)."""
    for late in (latency, 4):
        on = _late(name, late, None, tmp_path)
        assert on["completed"] and on["estop"] is None and on["slack_events"] == 0, on["estop"]
        assert on["min_tension"] > 2.0
    off = _late(name, latency, 0.0, tmp_path)
    assert off["slack_events"] > 10, off["slack_events"]


@pytest.mark.parametrize("name", ["planar", "spatial"])
def test_the_notch_leaves_a_nominal_run_tracking(name):
    """The shipped default run: tracking within a few µm of the run without the notch."""
    on, off = _stalled(name, None, 0.0), _stalled(name, None, 0.0, width=0.0)
    assert on["completed"] and on["slack_events"] == 0
    assert abs(on["tracking_rms"]["truth"] - off["tracking_rms"]["truth"]) < 5e-6, (on["tracking_rms"],
                                                                                   off["tracking_rms"])


def test_the_notch_coefficients_are_scipys_iirnotch():
    from scipy.signal import iirnotch

    for w, T, width in ((560.0, 1e-3, 1.0), (447.0, 5e-4, 0.5), (2000.0, 1e-3, 0.2)):
        sh = CorrectionShaping.from_control(2, T, 0.0, w, width)
        b, a = iirnotch(w / (2 * np.pi), 1.0 / width, fs=1.0 / T)
        np.testing.assert_allclose(sh.shape[:3], b, rtol=1e-12)
        np.testing.assert_allclose(sh.shape[3:5], a[1:], rtol=1e-12)
    assert CorrectionShaping.from_control(2, 1e-2, 0.0, 560.0, 1.0).shape[:5].tolist() == [1, 0, 0, 0, 0]  # > Nyquist
