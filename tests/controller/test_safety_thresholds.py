"""Each safety threshold acts at its value, not later: the pre-flight's Eq. 10 margin (every
kind of plan), the feedback timeout, the heartbeat and the E2E limit, each measured at the
cycle it trips."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from cableloop.app.hil import run_hil
from cableloop.config import load_config
from cableloop.controller.preflight import preflight
from cableloop.controller.trajectory import Quintic, Sinusoid, Waypoints
from cableloop.firmware_iface.node import NodeLogic
from cableloop.mechanism.geometry import Mechanism
from tests.conftest import CONFIGS
from tests.controller.test_supervision import _paper_sinusoid

PLANS = [
    Sinusoid(np.array([1.0, 0.0]), 0.1, 12.0, periods=2),
    Quintic(np.zeros(2), np.array([0.1, -0.05]), 0.3),
    Waypoints(np.array([0.0, 0.2, 0.4, 0.6]), np.array([[0, 0], [0.05, 0.02], [0.08, -0.03], [0.0, 0.0]])),
]


@pytest.mark.parametrize("traj", PLANS, ids=["sinusoid", "quintic", "csv"])
def test_the_preflight_margin_is_the_configured_one(traj):
    cfg = load_config(CONFIGS / "planar.toml")
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    rep = preflight(mech, cfg.control, traj)
    fmin = min(rep.min_cable_force, rep.min_cable_force_elastic)  # the binding one: rigid or elastic cables
    assert 0.1 < fmin < 4.9
    above = dataclasses.replace(cfg.control, tension_margin=fmin + 0.01)
    below = dataclasses.replace(cfg.control, tension_margin=fmin - 0.01)
    assert any("tension_margin" in p for p in preflight(mech, above, traj).problems)
    assert not any("tension_margin" in p for p in preflight(mech, below, traj).problems)


def _estop_at(cfg, faults=(), patch=None, monkeypatch=None):
    box: dict = {}

    def on_event(kind, info):
        if kind in ("estop", "controlled_stop") and "t" not in box:
            box["t"] = box["c"].clock()

    res = run_hil(cfg, _paper_sinusoid(cfg, periods=4), faults=faults, on_event=on_event,
                  on_cycle=lambda c, tr: box.setdefault("c", c))
    return res.summary, box.get("t")


def test_the_feedback_timeout_trips_at_its_cycle_count():
    cfg = load_config(CONFIGS / "planar.toml")
    s, t = _estop_at(cfg, ("silent:node=2,at=2.0",))
    n = cfg.control.feedback_timeout_cycles
    assert s["estop"]["reason"] == "feedback_timeout" and f"for {n} cycles" in s["estop"]["detail"]
    assert n * cfg.control.period - 2e-3 <= t - 2.0 <= n * cfg.control.period + 2e-3


def test_the_heartbeat_trips_at_heartbeat_timeout(monkeypatch):
    """STATUS frames stop (feedback goes on): the heartbeat is the only check that can see it."""
    real = NodeLogic.status_due
    monkeypatch.setattr(NodeLogic, "status_due", lambda self, now: False if self.node == 2 and now >= 2.0
                        else real(self, now))
    cfg = load_config(CONFIGS / "planar.toml")
    s, t = _estop_at(cfg)
    hb, sp = cfg.can.heartbeat_timeout, cfg.can.status_period
    assert s["estop"]["reason"] == "heartbeat" and "node(s) [2]" in s["estop"]["detail"]
    assert hb - sp <= t - 2.0 <= hb + 3e-3, t - 2.0


def test_the_e2e_limit_trips_on_the_first_frame_over_it():
    cfg = load_config(CONFIGS / "planar.toml")
    cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, e2e_error_limit=8))
    s, _ = _estop_at(cfg, ("corrupt:rate=0.01,dir=from_nodes",))
    assert s["estop"]["reason"] == "e2e_errors", s["estop"]
    count = int(re.match(r"(\d+) frames failed E2E", s["estop"]["detail"]).group(1))
    assert count in (9, 10), s["estop"]["detail"]  # limit + 1 (two may arrive in one cycle)
