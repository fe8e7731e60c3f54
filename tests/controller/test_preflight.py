"""Pre-flight against independent computations (section 5 ω_max, direct Eq. 10/11 evaluation)."""

import dataclasses

import numpy as np
import pytest

from cableloop.config import load_config
from controller.preflight import preflight
from controller.trajectory import Quintic, Sinusoid
from mechanism.dynamics import dynamic_cable_forces
from mechanism.frequency import direction_vector, feasible_frequency
from mechanism.geometry import Mechanism
from tests.conftest import CONFIGS


@pytest.mark.parametrize("name", ["planar", "spatial"])
@pytest.mark.parametrize("direction", ["centre", "diagonal"])
def test_tension_limit_brackets_section5_omega_max(name, direction):
    cfg = load_config(CONFIGS / f"{name}.toml")
    mech = Mechanism.from_config(cfg)
    e = direction_vector(mech, direction)
    amp = 0.1 * mech.size
    lim = feasible_frequency(mech, e, amp, margin=cfg.control.tension_margin)
    ok = preflight(mech, cfg.control, Sinusoid(e, amp, 0.98 * lim.omega_max, periods=2))
    bad = preflight(mech, cfg.control, Sinusoid(e, amp, 1.02 * lim.omega_max, periods=2))
    assert ok.ok, ok.problems
    assert not bad.ok and "omega_max" in bad.problems[0]
    assert bad.omega_max == pytest.approx(lim.omega_max)
    assert ok.min_cable_force >= cfg.control.tension_margin > bad.min_cable_force


def test_min_cable_force_is_eq10_along_the_plan():
    cfg = load_config(CONFIGS / "planar.toml")
    mech = Mechanism.from_config(cfg)
    tr = Sinusoid(np.array([1.0, 0.3]), 0.1, 12.0, periods=1)
    rep = preflight(mech, cfg.control, tr)
    t = np.linspace(0, tr.duration, 20001)
    s = tr.sample(t)
    fa, fb = dynamic_cable_forces(mech, s.p, s.a)
    assert rep.min_cable_force == pytest.approx(min(fa.min(), fb.min()), abs=1e-3)


def test_force_and_stroke_limits_and_workspace():
    cfg = load_config(CONFIGS / "planar.toml")
    mech = Mechanism.from_config(cfg)
    tight = dataclasses.replace(cfg.control, force_limit=1.0, stroke_limit=0.01)
    rep = preflight(mech, tight, Quintic(np.zeros(2), np.array([0.1, 0.0]), 0.5))
    text = " ".join(rep.problems)
    assert "force_limit 1 N" in text and "stroke_limit 0.01 m" in text
    out = preflight(mech, cfg.control, Quintic(np.zeros(2), np.array([0.35, 0.0]), 2.0))
    assert not out.ok and "hull" in out.problems[0]


def test_resonance_is_flagged_not_refused():
    cfg = load_config(CONFIGS / "planar.toml")
    mech = Mechanism.from_config(cfg)
    rep0 = preflight(mech, cfg.control, Sinusoid(np.array([1.0, 0.0]), 0.001, 5.0, periods=2))
    w_nat = rep0.min_natural_omega
    rep = preflight(mech, cfg.control, Sinusoid(np.array([1.0, 0.0]), 0.001, 1.2 * w_nat, periods=4))
    assert rep.warnings and "natural frequency" in rep.warnings[0]
    assert not rep0.warnings
