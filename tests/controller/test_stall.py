"""A stalled controller (no SYNC for a while, the nodes holding their command): the plan
must follow the clock, so the run picks up where the plant is instead of lagging it."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from cableloop.app.control import parse_stalls
from cableloop.app.hil import run_hil
from cableloop.config import load_config
from cableloop.controller.trajectory import Sinusoid
from cableloop.errors import ConfigError
from cableloop.mechanism.frequency import default_amplitude, direction_vector, feasible_frequency
from cableloop.mechanism.geometry import Mechanism
from tests.conftest import CONFIGS, frictionless


def _run(stall: float, late_sync: float = 0.0):
    cfg = frictionless(load_config(CONFIGS / "planar.toml"))  # its error bounds are below friction's floor
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    e = direction_vector(mech, "centre")
    amp = 0.5 * default_amplitude(mech, "centre")
    w = 0.5 * feasible_frequency(mech, e, amp, cfg.control.tension_margin).omega_max
    traj = Sinusoid(e, amp, w, periods=2, ramp_periods=1)
    res = run_hil(cfg, traj, stalls=((1.0, stall),) if stall else (),
                  late_syncs=((1.0, late_sync),) if late_sync else ())
    return cfg, traj, res


def test_after_a_stall_the_plan_time_jumps_with_the_clock_and_tracking_holds():
    delta = 0.010  # s: 10 periods, well inside the 50 ms node watchdog
    cfg, traj, res = _run(delta)
    s, rec = res.summary, res.controller.rec
    T = 1.0 / cfg.control.rate
    assert s["estop"] is None and s["completed"] and s["guard"]["tripped_at"] is None
    t, tau = np.asarray(rec.t), np.asarray(rec.tau)
    k = int(np.argmax(np.diff(t))) + 1  # the first SYNC after the stall
    assert t[k] - t[k - 1] == pytest.approx(T + delta, abs=1e-9)
    assert rec.force[k - 1] and rec.force[k]
    assert tau[k] - tau[k - 1] == pytest.approx(T + delta, abs=1e-9)  # guard idle: s = 1
    # A plan that kept counting periods would lag the plant by δ: |ṗ|·δ of error, then the
    # feedback's transient on top (measured without the correction: 14.5 mm max, 1.6 mm RMS).
    lag_error = float(np.linalg.norm(traj.sample(tau[k]).v)) * delta
    assert lag_error > 1e-3  # the stall falls where the plan moves fast: a meaningful case
    truth, plan = res.truth_p[k:], np.asarray(rec.p_plan)[k:]
    after = np.linalg.norm(truth - plan, axis=1)[np.asarray(rec.force)[k:]]
    # What is left is the held force's drift over the stall (ZOH of a changing force: 0.17 mm).
    assert after.max() < 0.05 * lag_error
    assert s["tracking_rms"]["truth"] < 0.01 * traj.amplitude


def test_without_a_stall_no_correction_is_made():
    cfg, traj, res = _run(1e-12)  # below the 1e-3·T threshold: lockstep periods are exact
    tau = np.asarray(res.controller.rec.tau)
    force = np.asarray(res.controller.rec.force)
    steps = np.diff(tau[force])
    assert np.allclose(steps[steps > 0], 1.0 / cfg.control.rate, rtol=0, atol=1e-12)


@pytest.mark.parametrize("delay", [0.0015, 0.004])
def test_a_sync_sent_late_after_an_on_time_wake_is_timed_by_its_send(delay):
    """The process loses the CPU between the pacer's wake-up and the send (over udp_multicast
    a 1.47 ms send has been seen). The nodes sample when the SYNC arrives, so the plant's
    interval is send to send; timed from the wake-ups the estimator and the plan would be
    wrong by ``delay`` twice over (1.76 mm max error and 2.2 N true minimum tension at
    1.5 ms; at 4 ms 4.7 mm and 8 slack events)."""
    cfg, traj, res = _run(0.0, late_sync=delay)
    s, rec = res.summary, res.controller.rec
    T = 1.0 / cfg.control.rate
    t, tau, force = np.asarray(rec.t), np.asarray(rec.tau), np.asarray(rec.force)
    k = int(np.argmax(np.diff(t))) + 1  # the late SYNC
    assert t[k] - t[k - 1] == pytest.approx(T + delay, abs=1e-9)  # stamped when it went out
    assert t[k + 1] - t[k] == pytest.approx(T, abs=1e-9)  # the next wake kept the grid
    assert force[k - 1] and force[k] and force[k + 1]
    assert tau[k] - tau[k - 1] == pytest.approx(T + delay, abs=1e-9)  # the plan follows the SYNCs
    assert tau[k + 1] - tau[k] == pytest.approx(T, abs=1e-9)
    # the period statistics stay the wake-ups' (what the C baselines measure): the late send
    # shows as the next wake's long period, never as a deadline miss of its own
    periods = np.asarray(res.controller.stats.periods)
    assert periods.max() == pytest.approx(T + delay, abs=1e-9)
    # ... and the cycle it happened in as its wake-to-compute time (lockstep: the delay, then
    # the simulator's period of physics before the feedback)
    assert s["timing"]["wake_to_compute_max_us"] == pytest.approx(1e6 * (delay + T), abs=1e-3)
    lag_error = float(np.linalg.norm(traj.sample(tau[k]).v)) * delay
    assert lag_error > 1e-3  # a fast part of the plan: the old timing's error would show
    err = np.linalg.norm(res.truth_p - np.asarray(rec.p_plan), axis=1)[force]
    assert err.max() < 0.05 * lag_error
    assert s["slack_events"] == 0 and s["estop"] is None and s["guard"]["tripped_at"] is None
    assert s["min_tension"] > cfg.control.tension_margin


def test_cli_late_sync_option_runs_and_is_checked(tmp_path):
    base = [sys.executable, "-m", "cableloop", "hil", str(CONFIGS / "planar.toml"), "--periods", "1",
            "--ramp-periods", "1", "--json"]
    out = subprocess.run(base + ["--late-sync", "0.8:0.002"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    import json

    s = json.loads(out.stdout)
    assert s["estop"] is None and s["completed"] and s["period_max_us"] == pytest.approx(3000, abs=1)
    bad = subprocess.run(base + ["--late-sync", "0.8"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--late-sync '0.8'" in bad.stderr


@pytest.mark.parametrize("bad", ["1", "x:0.01", "1:0", "-1:0.01", "1:nan", "1:inf"])
def test_bad_stall_spec_is_refused_naming_it(bad):
    with pytest.raises(ConfigError, match=rf"--stall '{bad}'"):
        parse_stalls([bad])


def test_cli_stall_option_runs_and_reports(tmp_path):
    out = subprocess.run([sys.executable, "-m", "cableloop", "hil", str(CONFIGS / "planar.toml"), "--periods", "1",
                          "--ramp-periods", "1", "--stall", "0.8:0.005", "--json"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    import json

    s = json.loads(out.stdout)
    assert s["estop"] is None and s["completed"] and s["period_max_us"] > 5000


def test_a_stall_inside_the_compute_that_ends_the_run_shows_in_its_timing(monkeypatch):
    """The process stopped 0.3 s (6× the node watchdog, beyond the heartbeat timeout) after the
    cycle's compute began: on resuming, the same cycle finds the heartbeats stale, reads the
    nodes' watchdog FAULT and e-stops, so no later wake-up times the stall. Only the stopped
    cycle's wake-to-end time can show it: the wake, the simulator's period of physics, then the
    stall (lockstep: exact)."""
    stall = 0.3
    from cableloop.app import compose
    from cableloop.controller.loop import Controller

    held: dict = {}
    make_sim = compose.simulator
    monkeypatch.setattr(compose, "simulator", lambda *a, **k: held.setdefault("sim", make_sim(*a, **k)))
    measure = Controller._measure

    def stalled_measure(self):
        if self.cycles == 1500 and not held.get("stalled"):
            held["stalled"] = True
            held["sim"].idle_step(stall)
        return measure(self)

    monkeypatch.setattr(Controller, "_measure", stalled_measure)
    cfg, _, res = _run(0.0)
    s, T = res.summary, 1.0 / cfg.control.rate
    assert held.get("stalled") and stall > cfg.can.heartbeat_timeout > 4 * cfg.can.command_timeout
    assert s["estop"]["reason"] == "node_fault" and "COMMAND_TIMEOUT" in s["estop"]["detail"], s["estop"]
    t = s["timing"]
    assert t["wake_to_end_max_us"] == pytest.approx(1e6 * (stall + T), abs=1e-3)
    assert max(t["period_max_us"], t["wake_to_compute_max_us"]) < 1e6 * 2 * T  # seen by nothing else
