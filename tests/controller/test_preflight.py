"""Pre-flight against independent computations (section 5 ω_max, direct Eq. 10/11 evaluation)."""

import dataclasses
import math

import numpy as np
import pytest

from cableloop.app.compose import build
from cableloop.config import load_config
from cableloop.controller.preflight import preflight
from cableloop.controller.trajectory import Quintic, Sinusoid
from cableloop.mechanism.closed_forms import natural_frequency_reference_paper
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


def _gains(kp: float, kd: float):
    cfg = load_config(CONFIGS / "planar.toml")
    return Mechanism.from_sections(cfg.mechanism, cfg.spring), dataclasses.replace(cfg.control, kp=kp, kd=kd)


def test_resonance_is_judged_on_the_closed_loop():
    """A lightly damped loop (kp = 2500 1/s², kd = 10 1/s: ζ = 0.1 near 50 rad/s) is flagged for a
    sinusoid near its mode, not refused; the default gains (ζ = 1) flag nothing there, nor on the
    README demo's default path (above the open-loop modes, which the feedback holds)."""
    mech, light = _gains(2500.0, 10.0)
    traj = Sinusoid(np.array([1.0, 0.0]), 0.001, 45.0, periods=4)
    rep = preflight(mech, light, traj)
    assert rep.ok and len(rep.warnings) == 1, rep.warnings
    w = rep.warnings[0]
    assert "expect resonance" in w and "damping 0.0" in w and "50.12 rad/s" in w, w
    assert not preflight(mech, light, Sinusoid(np.array([1.0, 0.0]), 0.001, 5.0, periods=4)).warnings
    _, nominal = _gains(400.0, 40.0)
    assert not preflight(mech, nominal, traj).warnings
    demo = preflight(mech, nominal, Sinusoid(direction_vector(mech, "centre"), 0.15, 10.1, periods=5, ramp_periods=2))
    assert demo.ok and not demo.warnings, demo.warnings


def test_a_sinusoid_between_force_mode_and_section6_gets_a_note():
    """At the reference the force-mode frequency is the paper's closed form √(fo/(2√2 mp r))
    (section 6) times √(mp/(mp + mm)) (Jlᵀ Jl = E there); a small sinusoid between the two
    is noted with both numbers, one below both is not."""
    mech, ctl = _gains(400.0, 40.0)
    w6 = math.sqrt(natural_frequency_reference_paper(mech))  # printed as ω² (docs/paper.md)
    wf = w6 * math.sqrt(mech.mp / (mech.mp + mech.mm))
    e = direction_vector(mech, "centre")
    between = preflight(mech, ctl, Sinusoid(e, 1e-4, 0.5 * (wf + w6), periods=4))
    assert between.min_force_omega == pytest.approx(wf, rel=1e-3)
    assert between.min_natural_omega == pytest.approx(w6, rel=1e-3)
    assert len(between.notes) == 1 and f"{wf:.4g} rad/s in force mode" in between.notes[0], between.notes
    assert f"{w6:.4g} rad/s in section 6" in between.notes[0] and not between.warnings
    assert not preflight(mech, ctl, Sinusoid(e, 1e-4, 0.8 * wf, periods=4)).notes


@pytest.mark.parametrize(("kp", "kd", "rate"), [(2500.0, 10.0, 1000.0), (100.0, 10.0, 50.0), (400.0, 12.0, 200.0)])
def test_loop_modes_match_a_sampled_loop_run(kp, kd, rate):
    """The modes from the recurrence's eigenvalues against a time run of the same loop: a
    double integrator under a zero-order-held command computed from the state predicted one
    period ahead, integrated exactly over 100 substeps a period; frequency and damping read off
    the run's successive peaks. And at T → 0 the continuous roots of s² + kd s + kp."""
    from cableloop.controller.resonance import loop_modes

    T = 1.0 / rate
    (m,) = loop_modes(kp, kd, T)
    x, v, u, h = 1.0, 0.0, 0.0, T / 100
    ts, xs = [], []
    for k in range(int(6.0 / T)):
        p1, v1 = x + v * T + 0.5 * u * T * T, v + u * T
        u_next = -kp * p1 - kd * v1
        for j in range(100):
            ts.append(k * T + j * h)
            xs.append(x)
            x, v = x + v * h + 0.5 * u * h * h, v + u * h
        u = u_next
    xs_a = np.array(xs)
    peaks = [i for i in range(1, len(xs_a) - 1) if xs_a[i] > xs_a[i - 1] and xs_a[i] >= xs_a[i + 1]
             and xs_a[i] > 1e-9]
    assert len(peaks) >= 3
    period = (ts[peaks[2]] - ts[peaks[0]]) / 2
    decrement = math.log(xs_a[peaks[0]] / xs_a[peaks[1]])
    zeta = decrement / math.sqrt(4 * math.pi ** 2 + decrement ** 2)
    wd = 2 * math.pi / period
    assert m.zeta == pytest.approx(zeta, abs=0.01)
    assert m.omega * math.sqrt(1 - m.zeta ** 2) == pytest.approx(wd, rel=0.01)
    (c,) = loop_modes(kp, kd, 1e-6)
    r = np.roots([1.0, kd, kp])[0]
    assert c.omega == pytest.approx(abs(r), rel=1e-3) and c.zeta == pytest.approx(-r.real / abs(r), abs=1e-3)


def _low_rate(kd: float, rate: float = 50.0):
    cfg = load_config(CONFIGS / "planar.toml")
    return dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, rate=rate, kp=400.0, kd=kd,
                                                                disturbance_bandwidth=0.0),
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


@pytest.mark.parametrize("T, q, sigma", [(0.02, 5.0, 2e-6), (0.02, 5.0, 5e-5), (0.001, 5.0, 2e-6), (0.005, 1.0, 1e-5),
                                         (0.001, 50.0, 1e-7), (0.01, 0.1, 1e-3)])
def test_estimator_gain_solves_the_riccati_equation(T, q, sigma):
    """The closed-form α-β gain against scipy's discrete Riccati solver on the same model
    (constant velocity, white-noise acceleration, position measured), and its poles against
    eig((I - L H) A) of that solution."""
    from scipy.linalg import solve_discrete_are

    from cableloop.controller.preflight import estimator_gain, estimator_poles

    A = np.array([[1.0, T], [0.0, 1.0]])
    H = np.array([[1.0, 0.0]])
    Q = q * q * np.array([[T ** 4 / 4, T ** 3 / 2], [T ** 3 / 2, T ** 2]])
    P = solve_discrete_are(A.T, H.T, Q, np.array([[sigma ** 2]]))
    ref = (P @ H.T / (H @ P @ H.T + sigma ** 2)).ravel()
    L = estimator_gain(T, q, sigma)
    np.testing.assert_allclose(L, ref, rtol=1e-6)
    poles = np.linalg.eigvals((np.eye(2) - ref[:, None] @ H) @ A)
    np.testing.assert_allclose(np.sort_complex(estimator_poles(T, q, sigma)), np.sort_complex(poles), atol=1e-6)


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
