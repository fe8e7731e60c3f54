"""In-process lockstep HIL: the controller against the independent plant."""

from __future__ import annotations

import numpy as np
import pytest

from cableloop.app.hil import run_hil
from cableloop.config import load_config
from cableloop.controller.trajectory import Quintic, Sinusoid
from cableloop.errors import InfeasibleError
from cableloop.mechanism.frequency import default_amplitude, direction_vector, feasible_frequency
from cableloop.mechanism.geometry import Mechanism
from tests.conftest import CONFIGS, frictionless, frictionless_text


def _sinusoid(cfg, direction: str, factor: float, periods: int = 3, margin: float | None = None):
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    e = direction_vector(mech, direction)
    amp = 0.5 * default_amplitude(mech, "centre")
    lim = feasible_frequency(mech, e, amp, margin=cfg.control.tension_margin if margin is None else margin)
    return Sinusoid(e, amp, factor * lim.omega_max, periods=periods, ramp_periods=2), lim


TIGHT = {"planar": 4e-5, "spatial": 6e-5}
"""tracking RMS bounds, fractions of A, without carriage friction: about three times what the loop
achieves with the configs' sensor noise and the shipped gains (lockstep, deterministic; estimate vs
plan planar 0.0012-0.0013 %, spatial 0.0018-0.0022 %; truth 0.0007-0.0014 %), far below what a wrong
model term costs (a spring stiffness the controller ignores: 0.05 %; Eq. 11's ``Kl ṗ`` with its sign
flipped: ~1 %)"""

TIGHT_SHIPPED = {"planar": 4e-4, "spatial": 6.5e-4}
"""the same with the shipped configs' carriage friction (compensated, its Stribeck breakaway not):
about three times the achieved truth vs plan RMS (planar 0.011-0.015 %, spatial 0.013-0.024 %)"""


@pytest.mark.parametrize("name", ["planar", "spatial"])
@pytest.mark.parametrize("direction", ["centre", "diagonal"])
def test_papers_sinusoid_at_half_omega_max_tracks_tightly(name, direction):
    cfg = frictionless(load_config(CONFIGS / f"{name}.toml"))
    assert cfg.sim.noise_lm > 0 and cfg.sim.noise_delta > 0  # sensor noise on
    traj, _ = _sinusoid(cfg, direction, 0.5)
    s = run_hil(cfg, traj).summary
    assert s["estop"] is None and s["completed"]
    assert s["slack_events"] == 0 and s["min_tension"] > 0
    assert s["tracking_rms"]["truth"] < TIGHT[name] * traj.amplitude, s["tracking_rms_rel"]
    assert s["tracking_rms"]["estimate"] < TIGHT[name] * traj.amplitude, s["tracking_rms_rel"]
    # The EKF must beat plain forward kinematics of the same readings (truth from the plant).
    assert s["estimator_rms"] < s["fk_rms"]
    assert s["frames_rejected"] == 0 and s["deadline_misses"] == 0
    assert set(s["node_states"].values()) == {"READY"}  # disabled at the end: safe state
    # bus load of the run vs the DBC worst-case figure (busload.py: ≤ 48.8 % for 3 nodes)
    assert 0.2 < s["bus_load"] < 0.5


@pytest.mark.parametrize("name", ["planar", "spatial"])
def test_the_shipped_configs_track_through_their_friction(name):
    cfg = load_config(CONFIGS / f"{name}.toml")
    assert cfg.sim.carriage_friction > 0 and cfg.sim.carriage_breakaway > cfg.sim.carriage_friction
    traj, _ = _sinusoid(cfg, "centre", 0.5)
    s = run_hil(cfg, traj).summary
    assert s["completed"] and s["slack_events"] == 0, s["estop"]
    assert TIGHT[name] * traj.amplitude < s["tracking_rms"]["truth"] < TIGHT_SHIPPED[name] * traj.amplitude, \
        s["tracking_rms_rel"]
    assert s["estimator_rms"] < 0.5 * s["fk_rms"]  # the model's friction reaches the sensor model too


def test_above_omega_max_is_refused_without_force():
    cfg = load_config(CONFIGS / "planar.toml")
    traj, lim = _sinusoid(cfg, "centre", 1.3)
    with pytest.raises(InfeasibleError, match=f"omega_max = {lim.omega_max:.4g} rad/s"):
        run_hil(cfg, traj)


def test_above_omega_max_with_force_goes_slack_and_the_guard_stops_it():
    cfg = load_config(CONFIGS / "planar.toml")
    traj, _ = _sinusoid(cfg, "centre", 1.3, margin=0.0)
    s = run_hil(cfg, traj, force=True).summary
    assert s["slack_events"] > 0 and s["min_tension"] == 0.0  # the plant's cables went slack
    assert s["guard"]["tripped_at"] is not None
    assert s["min_predicted_tension"] < cfg.control.tension_margin
    # slack cables are what the model cannot explain: the innovation gate names it (every node
    # failing it: an ESTOP at once), then the nodes' safe state
    assert not s["completed"] and s["estop"]["reason"] == "innovation"
    assert set(s["node_states"].values()) == {"FAULT"}


def test_point_to_point_from_the_reference():
    cfg = load_config(CONFIGS / "spatial.toml")
    traj = Quintic(np.zeros(3), np.array([0.05, -0.03, 0.02]), 1.0)
    res = run_hil(cfg, traj)
    assert res.summary["completed"]
    np.testing.assert_allclose(res.truth_p[-1], traj.end, atol=2e-4)


@pytest.mark.parametrize("name", ["planar", "spatial"])
def test_spring_stiffness_runs_in_closed_loop(name, tmp_path):
    """Eq. 4 with k ≠ 0 (the shipped configs have constant-force springs, k = 0): a controller that
    knows k = 50 N/m tracks as tightly as with k = 0; one that assumes k = 0 on that plant does not."""
    text = frictionless_text((CONFIGS / f"{name}.toml").read_text())
    assert "stiffness = 0.0" in text
    springy = tmp_path / "k.toml"
    # the model's own k term, with the disturbance estimate (which would absorb a wrong k) off
    model_only = "[control]\ndisturbance_bandwidth = 0.0"
    springy.write_text(text.replace("stiffness = 0.0", "stiffness = 50.0").replace("[control]", model_only))
    plain = tmp_path / "plain.toml"
    plain.write_text(text.replace("[control]", model_only))
    truth = tmp_path / "truth.toml"
    truth.write_text("[spring]\nstiffness = 50.0\n")
    cfg = load_config(springy)
    traj, _ = _sinusoid(cfg, "centre", 0.5)
    s = run_hil(cfg, traj).summary
    assert s["completed"] and s["tracking_rms"]["truth"] < TIGHT[name] * traj.amplitude, s["tracking_rms_rel"]
    from cableloop.app import compose

    unaware = run_hil(compose.load(plain, truth), traj).summary
    assert unaware["tracking_rms"]["truth"] > 5 * s["tracking_rms"]["truth"]
    assert unaware["tracking_rms"]["truth"] > TIGHT[name] * traj.amplitude
