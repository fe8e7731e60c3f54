"""Category-1 stops: the run-down respects Eq. 10 along its path, builds its deceleration up
without a step, and an unexpected error inside a cycle ends in a controlled stop, not a
traceback with the nodes enabled."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cableloop.app.hil import run_hil
from cableloop.config import load_config
from cableloop.controller import loop
from cableloop.controller.law import CorrectionShaping, control_law
from cableloop.controller.safety import CONTROLLED, EstopReason, stop_category
from cableloop.controller.trajectory import Sinusoid
from cableloop.mechanism.frequency import direction_vector
from cableloop.mechanism.geometry import Mechanism
from tests.conftest import CONFIGS


def _centre(cfg, omega=10.5, periods=20):
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    return Sinusoid(direction_vector(mech, "centre"), 0.15, omega, periods=periods, ramp_periods=1)


def _with(cfg, **control):
    return dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, **control))


def test_stop_categories_are_the_documented_ones():
    assert {r for r in EstopReason if stop_category(r) == 1} == set(CONTROLLED) == {
        EstopReason.TRACKING, EstopReason.INNOVATION, EstopReason.DEADLINE_MISSES, EstopReason.E2E_ERRORS,
        EstopReason.SESSION}


@pytest.mark.parametrize("cycles", [3900, 4100, 4200])
def test_a_violent_run_down_never_commands_a_cable_below_the_margin(cycles):
    """guard_decel 100/s over 20 ms from 1.6 m/s: the nominal rate would command negative cable
    forces (Eq. 10); the run-down takes the steepest rate that keeps every one at the margin."""
    cfg = _with(load_config(CONFIGS / "planar.toml"), guard_decel=100.0, guard_ramp=0.02)
    res = run_hil(cfg, _centre(cfg), max_cycles=cycles)
    s = res.summary
    assert s["guard"]["stopped"] and s["estop"] is None
    assert s["min_predicted_tension"] >= cfg.control.tension_margin - 1e-6, s["min_predicted_tension"]


def test_the_stopping_law_is_the_control_law_at_the_rate_it_chose(monkeypatch):
    """The interpolated forces equal Eq. 11 / Eq. 10 evaluated directly at the chosen ṡ."""
    cfg = _with(load_config(CONFIGS / "planar.toml"), guard_decel=100.0, guard_ramp=0.02)
    seen = []
    real = loop.Controller._stopping_law

    def spy(self, plan, p_hat, v_hat, fm, fa, fb):
        out = real(self, plan, p_hat, v_hat, fm, fa, fb)
        c = self.control
        sh = self._corr  # the correction's shaping as this cycle's law calls read it (committed after)
        direct = control_law(self.model, p_hat, v_hat, self.fm_applied, self.T, plan[1], plan[2], self.guard.s,
                             out[3], c.kp, c.kd, self.ekf.bias, self._friction,
                             CorrectionShaping(sh.shape, sh.hist.copy(), np.empty_like(sh.out)))
        seen.append((out, direct))
        return out

    monkeypatch.setattr(loop.Controller, "_stopping_law", spy)
    run_hil(cfg, _centre(cfg), max_cycles=3900)
    assert len(seen) > 10
    assert any(o[3] > -cfg.control.guard_decel * 0.99 for o, _ in seen)  # the tension bound acted
    for (fm, fa, fb, _), (dm, da, db) in seen:
        np.testing.assert_allclose(fm, dm, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.concatenate((fa, fb)), np.concatenate((da, db)), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("cycles", [3900, 4100])
def test_a_fast_run_down_has_no_step_and_no_slack(cycles):
    """guard_decel 20/s (a stop in 80 ms at 1.6 m/s): built up over guard_ramp, no cable goes slack."""
    cfg = _with(load_config(CONFIGS / "planar.toml"), guard_decel=20.0)
    s = run_hil(cfg, _centre(cfg), max_cycles=cycles).summary
    assert s["guard"]["stopped"] and s["slack_events"] == 0 and s["min_tension"] > 1.0


def _raise_once_at(monkeypatch, cycle, times=1):
    real = loop.Controller._plan
    state = {"left": times}

    def faulty(self):
        if self.cycles >= cycle and state["left"]:
            state["left"] -= 1
            raise ZeroDivisionError("injected")
        return real(self)

    monkeypatch.setattr(loop.Controller, "_plan", faulty)


def test_an_error_inside_a_cycle_is_a_controlled_stop(monkeypatch):
    cfg = load_config(CONFIGS / "planar.toml")
    _raise_once_at(monkeypatch, 3000)
    s = run_hil(cfg, _centre(cfg, periods=8)).summary
    assert s["estop"]["reason"] == "session" and "ZeroDivisionError: injected" in s["estop"]["detail"]
    assert s["estop"]["category"] == 1 and s["estop"]["controlled"]
    assert s["slack_events"] == 0 and set(s["node_states"].values()) == {"FAULT"}


def test_an_error_that_keeps_happening_is_an_estop_at_once(monkeypatch):
    cfg = load_config(CONFIGS / "planar.toml")
    _raise_once_at(monkeypatch, 3000, times=1000)
    s = run_hil(cfg, _centre(cfg, periods=8)).summary
    assert s["estop"]["reason"] == "session" and s["estop"]["category"] == 0 and not s["estop"]["controlled"]
    assert set(s["node_states"].values()) == {"FAULT"}
