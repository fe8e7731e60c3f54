"""Supervision of what the robot really does: a node that leaves ENABLED on its own, a plant
that no longer follows the plan, and Ctrl-C/SIGTERM on `cableloop hil` (a smooth stop)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from cableloop.app.hil import run_hil
from cableloop.config import load_config
from cableloop.controller.trajectory import Sinusoid
from cableloop.mechanism.frequency import direction_vector, feasible_frequency
from cableloop.mechanism.geometry import Mechanism
from tests.conftest import CONFIGS, ROOT

FAULT_AT = 2.5


def _paper_sinusoid(cfg, periods: int = 6):
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    e = direction_vector(mech, "centre")
    amp = 0.5 * mech.size if mech.kind == "planar" else 0.5 * mech.size / 3 ** 0.5
    om = 0.5 * feasible_frequency(mech, e, amp, margin=cfg.control.tension_margin).omega_max
    return Sinusoid(e, amp, om, periods=periods, ramp_periods=1)


def _estop_time(events):
    return next(t for k, t in events if k == "estop")


@pytest.mark.parametrize("config", ["planar.toml", "spatial.toml"])
def test_a_node_that_reboots_mid_run_is_named_and_stops_the_run(config):
    cfg = load_config(CONFIGS / config)
    events: list[tuple[str, float]] = []
    box: dict = {}

    def on_event(kind, info):
        events.append((kind, box["ctrl"].clock() if "ctrl" in box else 0.0))

    def on_cycle(ctrl, tr):
        box["ctrl"] = ctrl

    res = run_hil(cfg, _paper_sinusoid(cfg), faults=(f"reboot:node=2,at={FAULT_AT}",), on_event=on_event,
                  on_cycle=on_cycle)
    s = res.summary
    assert s["estop"] is not None and s["estop"]["reason"] == "node_state", s["estop"]
    assert "node 2" in s["estop"]["detail"] and "READY" in s["estop"]["detail"]
    detected = _estop_time(events) - FAULT_AT
    assert 0 <= detected <= 0.020, detected  # within 20 cycles at 1 kHz


def test_without_the_check_a_reboot_goes_unnamed(monkeypatch):
    """The check is what names it: with the session never expecting ENABLED the same fault
    is not a node_state stop (the mutation this test guards against)."""
    import cableloop.controller.session as session

    cfg = load_config(CONFIGS / "planar.toml")
    real = session.run_session

    def no_expect(ctrl, *a, **k):
        type(ctrl).expect_enabled = property(lambda self: False, lambda self, v: None)
        try:
            return real(ctrl, *a, **k)
        finally:
            del type(ctrl).expect_enabled

    monkeypatch.setattr("cableloop.app.hil.run_session", no_expect)
    s = run_hil(cfg, _paper_sinusoid(cfg, periods=2), faults=(f"reboot:node=2,at={FAULT_AT}",)).summary
    assert s["estop"] is None or s["estop"]["reason"] != "node_state"


@pytest.mark.parametrize("config", ["planar.toml", "spatial.toml"])
def test_a_broken_cable_ends_in_a_named_stop_not_completed(config):
    cfg = load_config(CONFIGS / config)
    s = run_hil(cfg, _paper_sinusoid(cfg), faults=(f"break:cable=a1,at={FAULT_AT}",)).summary
    assert not s["completed"]
    assert s["estop"] is not None, s
    assert s["estop"]["reason"] in ("innovation", "tracking", "estimate", "stroke", "node_fault"), s["estop"]


def test_nominal_runs_stay_well_inside_the_tracking_limit():
    cfg = load_config(CONFIGS / "planar.toml")
    s = run_hil(cfg, _paper_sinusoid(cfg, periods=2)).summary
    assert s["completed"] and s["estop"] is None
    assert s["tracking_max"]["estimate"] < 0.01 * cfg.control.tracking_limit


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_or_sigterm_on_hil_is_a_smooth_stop(tmp_path, sig):
    log = tmp_path / "run.log"
    p = subprocess.Popen([sys.executable, "-m", "cableloop", "hil", str(CONFIGS / "planar.toml"), "--periods", "200",
                          "--can-log", str(log), "--json"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end and (not log.exists() or log.stat().st_size < 400_000):
            time.sleep(0.05)  # until the run is well under way (its own log growing)
        assert log.exists() and log.stat().st_size >= 400_000, "the run did not start"
        os.kill(p.pid, sig)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 6, (p.returncode, err[-2000:])
    assert "Traceback" not in err
    s = json.loads(out)
    assert s["interrupted"] and s["estop"] is None and s["guard"]["stopped"]
    assert s["slack_events"] == 0 and s["min_tension"] > 0
    assert set(s["node_states"].values()) == {"READY"}


def test_the_end_of_duration_is_a_controlled_stop_without_slack():
    """`--duration` ending a run mid-motion at half the feasible frequency (the paper's planar
    centre line, A = 0.15 m, ω = 10.5 rad/s): the plan runs down to a stop, the cables stay taut."""
    cfg = load_config(CONFIGS / "planar.toml")
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    traj = Sinusoid(direction_vector(mech, "centre"), 0.15, 10.5, periods=20, ramp_periods=1)
    s = run_hil(cfg, traj, max_cycles=4000).summary
    assert s["estop"] is None and not s["completed"] and s["guard"]["stopped"]
    assert s["slack_events"] == 0 and s["min_tension"] >= cfg.control.tension_margin - 0.5, s["min_tension"]
    assert set(s["node_states"].values()) == {"READY"}
    assert s["tracking_max"]["truth"] < 0.001  # the run-down is tracked like the plan


def _lose_enables(monkeypatch, lost: int) -> list[int]:
    """The first ``lost`` NODE_CTRL enables never reach the bus."""
    from cableloop.firmware_iface.master import BusMaster

    real, calls = BusMaster.enable, []

    def lossy(self, node=0):
        calls.append(node)
        if len(calls) > lost:
            real(self, node)

    monkeypatch.setattr(BusMaster, "enable", lossy)
    return calls


def test_a_lost_enable_is_sent_again(monkeypatch):
    calls = _lose_enables(monkeypatch, 1)
    cfg = load_config(CONFIGS / "planar.toml")
    s = run_hil(cfg, _paper_sinusoid(cfg, periods=1)).summary
    assert s["completed"] and s["estop"] is None
    assert calls[0] == 0 and set(calls[1:]) == {1, 2}  # to all, then to each node still READY


def test_nodes_that_never_enable_are_exit_4_with_nothing_moved(monkeypatch, capsys):
    from cableloop.cli import main

    _lose_enables(monkeypatch, 10**9)
    rc = main(["hil", str(CONFIGS / "planar.toml"), "--periods", "1"])
    err = capsys.readouterr().err
    assert rc == 4 and "not ENABLED" in err and "enable sent" in err and "Traceback" not in err


def test_a_valid_disable_from_another_sender_is_named(monkeypatch):
    """Another sender's NODE_CTRL disable (valid CRC, its own counter) mid-run: the node goes
    READY; the controller names it within 20 ms and stops."""
    from cableloop.firmware_iface.master import BusMaster

    cfg = load_config(CONFIGS / "planar.toml")
    box: dict = {}

    def on_cycle(ctrl, tr):
        if ctrl.clock() >= FAULT_AT and "sent" not in box:
            box["sent"] = ctrl.clock()
            foreign = BusMaster(ctrl.master.bus, [1, 2])
            foreign._ctrl_counter = 5  # a fresh counter for the node: one valid frame
            foreign.disable(2)

    events: list[tuple[str, float]] = []
    res = run_hil(cfg, _paper_sinusoid(cfg), on_cycle=lambda c, tr: (box.setdefault("c", c), on_cycle(c, tr)),
                  on_event=lambda k, i: events.append((k, box["c"].clock() if "c" in box else 0.0)))
    s = res.summary
    assert s["estop"]["reason"] == "node_state" and "node 2" in s["estop"]["detail"]
    assert 0 <= _estop_time(events) - box["sent"] <= 0.020
    assert s["slack_events"] == 0


def test_the_in_flight_stroke_limit_stops_a_carriage_beyond_it():
    """A carriage reported beyond the controller's own stroke_limit (here 0.2 m, inside the nodes'
    0.45 m; the plan keeps within 0.11 m) e-stops at once, before the node's end stop would. A
    broken cable does not drive a carriage there: the loop keeps what it measures, the encoders,
    on plan (the innovation gate names the cable); the reading is what the check judges."""
    import dataclasses

    cfg = load_config(CONFIGS / "planar.toml")
    cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, stroke_limit=0.2))
    s = run_hil(cfg, _paper_sinusoid(cfg), faults=(f"jump:node=1,at={FAULT_AT},size=0.15,duration=0.1",)).summary
    assert s["estop"]["reason"] == "stroke" and "beyond stroke_limit 0.2 m" in s["estop"]["detail"], s["estop"]
