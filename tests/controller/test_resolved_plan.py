"""The pre-flight refuses a plan that moves between its samples in a way they do not show.

The bound (``unresolved_accel``) is checked against the acceleration of the same plans
evaluated densely between the samples, and the refusal end to end: exit 3, nothing run."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cableloop.cli import main
from cableloop.config import load_config
from cableloop.controller.preflight import preflight, unresolved_accel
from cableloop.controller.trajectory import Quintic, Sinusoid, Waypoints
from cableloop.mechanism.geometry import Mechanism
from tests.conftest import CONFIGS

T = 1e-3


def _planar():
    cfg = load_config(CONFIGS / "planar.toml")
    return Mechanism.from_sections(cfg.mechanism, cfg.spring), cfg.control


def _dense_excess(traj, t0: float, t1: float) -> float:
    """m/s²: the largest distance of p̈ on [t0, t1] (20 001 points) outside [min, max] of its two
    end values, per axis, as a norm: what the bound must never exceed."""
    a = traj.sample(np.linspace(t0, t1, 20_001)).a
    lo, hi = np.minimum(a[0], a[-1]), np.maximum(a[0], a[-1])
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(a - hi, lo - a)).max(axis=0)))


def _bound(traj, t0: float, t1: float) -> float:
    s = traj.sample(np.array([t0, t1]))
    return float(unresolved_accel(s.t, s.p, s.v, s.a)[0])


def test_a_move_inside_one_period_is_seen_by_its_displacement():
    """Rest at both samples, so only the displacement speaks: exactly 2|Δp|/h²."""
    move = Quintic(np.zeros(2), np.array([0.03, -0.04]), 0.6 * T)
    s = move.sample(np.array([0.0, T]))
    h = 0.6 * T  # the second sample is clipped to the plan's end
    assert unresolved_accel(s.t, s.p, s.v, s.a)[0] == pytest.approx(2 * 0.05 / h ** 2, rel=1e-12)
    assert _bound(move, 0.0, 0.6 * T) <= _dense_excess(move, 0.0, 0.6 * T)


def test_steps_and_ramps_of_the_acceleration_between_samples_are_resolved():
    """An acceleration that ramps or steps between two samples stays within their range: 0."""
    class Step:  # p̈ = 2 before 0.3 ms, -1 after (m/s²), from rest
        def sample(self, t):
            t = np.asarray(t, dtype=float)
            ts, a0, a1 = 0.3e-3, 2.0, -1.0
            v = np.where(t < ts, a0 * t, a0 * ts + a1 * (t - ts))
            p = np.where(t < ts, 0.5 * a0 * t * t, 0.5 * a0 * ts * ts + a0 * ts * (t - ts) + 0.5 * a1 * (t - ts) ** 2)
            a = np.where(t < ts, a0, a1)
            return type("S", (), {"t": t, "p": p[:, None], "v": v[:, None], "a": a[:, None]})

    assert _bound(Step(), 0.0, T) == pytest.approx(0.0, abs=1e-9)
    ramp = Quintic(np.zeros(2), np.array([0.1, 0.0]), 0.2)  # jerk ~ constant over the first sample
    assert _bound(ramp, 0.0, T) < 1e-3


@settings(max_examples=60, deadline=None)
@given(amp=st.floats(1e-4, 0.2), omega=st.floats(0.5, 2500.0), phase=st.floats(0.0, 1.0))
def test_the_bound_never_exceeds_the_excess_between_the_samples(amp, omega, phase):
    """Lower bound: on sinusoids up to beyond the Nyquist frequency (3142 rad/s at 1 kHz), never
    more than the dense evaluation finds; for smooth ones below a percent of the peak acceleration."""
    tr = Sinusoid(np.array([0.6, 0.8]), amp, omega, periods=max(1, int(omega * 0.01)), ramp_periods=1)
    t0 = phase * (tr.duration - T)
    b, d = _bound(tr, t0, t0 + T), _dense_excess(tr, t0, t0 + T)
    assert b <= d * (1 + 1e-6) + 1e-6 * amp * omega ** 2
    if omega * T < 0.2:
        assert b < 0.01 * amp * omega ** 2 + 1e-9


def test_the_preflight_refuses_an_unresolved_move_whatever_force_says():
    mech, ctl = _planar()
    for dur in (1e-9, 0.4 * T, T, 3 * T):
        rep = preflight(mech, ctl, Quintic(np.zeros(2), np.array([0.1, 0.0]), dur))
        assert any("not resolved at the control period" in p for p in rep.hard_problems), (dur, rep.problems)
        assert rep.unresolved_accel * mech.mp > ctl.tension_margin
    ok = preflight(mech, ctl, Quintic(np.zeros(2), np.array([0.1, 0.0]), 0.2))
    assert ok.ok and ok.unresolved_accel * mech.mp < 0.01 * ctl.tension_margin


def test_the_loops_last_sample_past_the_end_is_checked():
    """A plan shorter than half a period still reaches the loop's next sample (its end): the
    interval up to it is checked, not dropped by rounding the sample count down."""
    mech, ctl = _planar()
    rep = preflight(mech, ctl, Quintic(np.zeros(2), np.array([0.1, 0.0]), 0.3 * T))
    assert rep.samples == 2 and not rep.ok


def test_smooth_plans_pass_the_check_everywhere():
    mech, ctl = _planar()
    way = Waypoints(np.array([0.0, 0.5, 1.0, 1.6]), np.array([[0, 0], [0.05, 0.02], [0.03, -0.04], [0.0, 0.0]]))
    for tr in (way, Sinusoid(np.array([1.0, 0.0]), 0.15, 10.0, periods=3)):
        rep = preflight(mech, ctl, tr)
        assert rep.ok, rep.problems
        assert 0.0 < rep.unresolved_accel < 0.01


def test_hil_refuses_an_unresolved_move_with_exit_3_before_running(capsys):
    rc = main(["hil", str(CONFIGS / "planar.toml"), "--to", "0.1,0", "--move-time", "0.001", "--force", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 3 and "not resolved at the control period" in out["error"], out
    assert "cycles" not in out
