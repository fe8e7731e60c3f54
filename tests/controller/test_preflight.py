"""Pre-flight against independent computations (section 5 ω_max, direct Eq. 10/11 evaluation)."""

import dataclasses
import math

import numpy as np
import pytest

from cableloop.app.compose import build
from cableloop.config import load_config
from cableloop.controller.preflight import preflight
from cableloop.controller.trajectory import Quintic, Sinusoid
from cableloop.mechanism.dynamics import dynamic_cable_forces
from cableloop.mechanism.frequency import direction_vector, feasible_frequency
from cableloop.mechanism.geometry import Mechanism
from tests.conftest import CONFIGS


@pytest.mark.parametrize("name", ["planar", "spatial"])
@pytest.mark.parametrize("direction", ["centre", "diagonal"])
def test_tension_limit_brackets_section5_omega_max(name, direction):
    cfg = load_config(CONFIGS / f"{name}.toml")
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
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
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    tr = Sinusoid(np.array([1.0, 0.3]), 0.1, 12.0, periods=1)
    rep = preflight(mech, cfg.control, tr)
    t = np.linspace(0, tr.duration, 20001)
    s = tr.sample(t)
    fa, fb = dynamic_cable_forces(mech, s.p, s.a)
    assert rep.min_cable_force == pytest.approx(min(fa.min(), fb.min()), abs=1e-3)


def test_force_and_stroke_limits_and_workspace():
    cfg = load_config(CONFIGS / "planar.toml")
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    tight = dataclasses.replace(cfg.control, force_limit=1.0, stroke_limit=0.01)
    rep = preflight(mech, tight, Quintic(np.zeros(2), np.array([0.1, 0.0]), 0.5))
    text = " ".join(rep.problems)
    assert "force_limit 1 N" in text and "stroke_limit 0.01 m" in text
    out = preflight(mech, cfg.control, Quintic(np.zeros(2), np.array([0.35, 0.0]), 2.0))
    assert not out.ok and "hull" in out.problems[0]


def test_resonance_is_flagged_not_refused():
    cfg = load_config(CONFIGS / "planar.toml")
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    rep0 = preflight(mech, cfg.control, Sinusoid(np.array([1.0, 0.0]), 0.001, 5.0, periods=2))
    w_nat = rep0.min_natural_omega
    rep = preflight(mech, cfg.control, Sinusoid(np.array([1.0, 0.0]), 0.001, 1.2 * w_nat, periods=4))
    assert rep.warnings and "natural frequency" in rep.warnings[0]
    assert not rep0.warnings


def _low_rate(kd: float, rate: float = 50.0):
    cfg = load_config(CONFIGS / "planar.toml")
    return dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, rate=rate, kd=kd),
                               sim=dataclasses.replace(cfg.sim, physics_rate=4000.0))


def test_derivative_gain_is_checked_against_the_rate():
    mech = build(_low_rate(40.0)).mech
    traj = Sinusoid(direction_vector(mech, "centre"), 0.05, 6.0, periods=1, ramp_periods=1)
    rep = preflight(mech, _low_rate(40.0).control, traj)
    assert any("kd·T = 0.8 > 0.5" in p and "kd <= 25 1/s" in p for p in rep.problems), rep.problems
    assert not any("kd" in p for p in preflight(mech, _low_rate(25.0).control, traj).problems)
    assert not any("kd" in p for p in preflight(mech, load_config(CONFIGS / "planar.toml").control, traj).problems)


@pytest.mark.parametrize("kd, grows", [(30.0, True), (25.0, False)])
def test_kd_limit_is_where_the_hil_loop_starts_to_oscillate(kd, grows):
    """The evidence for KD_T_MAX: the lockstep HIL at 50 Hz (the independent plant). Above the
    limit the commanded force alternates cycle to cycle with a growing amplitude (a mode at
    the Nyquist frequency); at the limit it stays bounded."""
    from cableloop.app.hil import run_hil

    cfg = _low_rate(kd)
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    traj = Sinusoid(direction_vector(mech, "centre"), 0.05, 6.0, periods=1, ramp_periods=1)
    res = run_hil(cfg, traj, force=True)
    r = res.controller.rec
    fm = np.array(r.fm)[np.array(r.force)][:, 0]
    alt = np.abs(np.diff(fm))
    third = len(alt) // 3
    growth = alt[-third:].max() / alt[:third].max()
    assert (growth > 5.0) == grows, growth


@pytest.mark.parametrize("T, q, sigma", [(0.02, 5.0, 2e-6), (0.02, 5.0, 5e-5), (0.001, 5.0, 2e-6), (0.005, 1.0, 1e-5)])
def test_estimator_gain_is_kalatas_alpha_beta(T, q, sigma):
    """The Riccati solution against the closed form of the steady-state α-β filter for
    white-noise acceleration (Kalata 1984): tracking index Λ = q T²/σ,
    α = -(Λ² + 8Λ - (Λ+4)√(Λ²+8Λ))/8, β = (Λ² + 4Λ - Λ√(Λ²+8Λ))/4."""
    from cableloop.controller.preflight import estimator_gain, estimator_poles

    lam = q * T * T / sigma
    r = math.sqrt(lam * lam + 8 * lam)
    alpha = -(lam * lam + 8 * lam - (lam + 4) * r) / 8
    beta = (lam * lam + 4 * lam - lam * r) / 4
    L = estimator_gain(T, q, sigma)
    assert L[0] == pytest.approx(alpha, rel=1e-6) and L[1] * T == pytest.approx(beta, rel=1e-6)
    # the poles: roots of z² - (2 - α - β) z + (1 - α)
    ref = np.sort_complex(np.roots([1.0, -(2 - alpha - beta), 1 - alpha]))
    np.testing.assert_allclose(np.sort_complex(estimator_poles(T, q, sigma)), ref, atol=1e-6)


def test_ringing_estimator_is_flagged_at_low_rate_only():
    cfg = _low_rate(20.0)
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    traj = Sinusoid(direction_vector(mech, "centre"), 0.05, 6.0, periods=1, ramp_periods=1)
    rep = preflight(mech, cfg.control, traj)
    assert rep.ok and any("pole at -0.99" in w for w in rep.warnings), rep.warnings
    quiet = dataclasses.replace(cfg.control, sigma_lm=5e-5)
    assert not any("estimator" in w for w in preflight(mech, quiet, traj).warnings)
    assert not any("estimator" in w for w in preflight(mech, load_config(CONFIGS / "planar.toml").control,
                                                        traj).warnings)
