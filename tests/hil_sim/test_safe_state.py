"""The nodes' safe state keeps the cables taut: a controller killed at speed (no ESTOP, no
disable; the node watchdogs take over) at ten phases of the paper's sinusoid at half the
feasible frequency. Goal: no slack event in any, peak cable tension ≤ 1.3× (planar; 1.35×
spatial) the run's normal peak, the end-effector at rest inside the static workspace."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cableloop.app import compose
from cableloop.app.lockstep import LockstepDriver
from cableloop.config import load_config
from cableloop.controller.session import run_session
from cableloop.firmware_iface.leanbus import LeanVirtualBus
from cableloop.firmware_iface.master import BusMaster
from cableloop.firmware_iface.states import Fault, State
from cableloop.mechanism.statics import in_workspace
from tests.conftest import CONFIGS
from tests.controller.test_supervision import _paper_sinusoid

KILLS = tuple(range(1500, 2600, 110))  # control cycles: 10 phases over 1.7 periods
PEAK_RATIO = {"planar.toml": 1.3, "spatial.toml": 1.35}


class _Killed(BaseException):
    """The controller process dying."""


def _run(cfg, kill_at: int | None, channel: str) -> dict:
    """A run killed after ``kill_at`` cycles (None: the whole run); then 0.6 s of the nodes alone."""
    with LeanVirtualBus(channel=channel) as sb, LeanVirtualBus(channel=channel) as cb:
        rig = compose.build(cfg)
        sim = compose.simulator(rig, sb)
        master = BusMaster(cb, list(rig.node_ids), cfg.can.heartbeat_timeout, clock=lambda: sim.plant.t)
        ctrl = compose.controller(rig, master, _paper_sinusoid(cfg, periods=4), clock=lambda: sim.now)
        driver = LockstepDriver(sim)
        exchange = driver.exchange
        peak = [0.0]

        def cycle(c):
            exchange(c)
            ta, tb = sim.plant.tensions()
            peak[0] = max(peak[0], float(ta.max()), float(tb.max()))
            if kill_at is not None and c.cycles >= kill_at:
                raise _Killed

        driver.exchange = cycle
        if kill_at is None:
            run_session(ctrl, driver)
            return {"peak": peak[0], "slack": sim.plant.slack_events}
        with pytest.raises(_Killed):
            run_session(ctrl, driver)
        slack0, after = sim.plant.slack_events, 0.0
        for _ in range(6000):  # 0.6 s in 0.1 ms steps: watchdog, braking, rest
            sim.idle_step(1e-4)
            ta, tb = sim.plant.tensions()
            after = max(after, float(ta.max()), float(tb.max()))
        return {"peak": after, "slack": sim.plant.slack_events - slack0, "p": sim.plant.p.copy(),
                "v": float(np.linalg.norm(sim.plant.v)), "states": {n.state for n in sim.nodes},
                "faults": {n.fault for n in sim.nodes}, "mech": rig.mech}


@pytest.mark.usefixtures("node_impl")
@pytest.mark.parametrize("config", ["planar.toml", "spatial.toml"])
def test_killed_at_speed_the_nodes_stop_without_slack(config):
    cfg = load_config(CONFIGS / config)
    normal = _run(cfg, None, f"ss-normal-{config}")
    assert normal["slack"] == 0
    for k in KILLS:
        r = _run(cfg, k, f"ss-{k}-{config}")
        assert r["states"] == {State.FAULT} and r["faults"] == {Fault.COMMAND_TIMEOUT}
        assert r["slack"] == 0, (k, r)
        assert r["peak"] <= PEAK_RATIO[config] * normal["peak"], (k, r["peak"], normal["peak"])
        assert in_workspace(r["mech"], r["p"]) and r["v"] < 1e-6, (k, r)


def test_an_instant_brake_is_what_slackens_the_cables():
    """The same kill with the braking made abrupt (safe_decel huge, no ramp): cables go slack,
    so the test above measures the safe state, not a kill that would have been harmless."""
    cfg = load_config(CONFIGS / "planar.toml")
    cfg = dataclasses.replace(cfg, can=dataclasses.replace(cfg.can, safe_decel=1e6, safe_ramp=1e-6))
    slack = [_run(cfg, k, f"ss-abrupt-{k}")["slack"] for k in KILLS[:4]]
    assert sum(s > 0 for s in slack) >= 3, slack


@pytest.mark.usefixtures("node_impl")
@pytest.mark.parametrize("config", ["planar.toml", "spatial.toml"])
@pytest.mark.parametrize("fault, reason", [("silent:node=2,at=2.5", "feedback_timeout"),
                                           ("reboot:node=2,at=2.5", "node_state")])
def test_an_immediate_estop_at_speed_leaves_the_cables_taut(config, fault, reason):
    """Category 0 (ESTOP at once) at half the feasible frequency: the nodes' braking keeps every
    cable taut (with an instant brake the same stops slacken them 4-18 times); the end-effector
    comes to rest inside the workspace."""
    from cableloop.app.hil import run_hil

    cfg = load_config(CONFIGS / config)
    res = run_hil(cfg, _paper_sinusoid(cfg), faults=(fault,))
    s = res.summary
    assert s["estop"]["reason"] == reason and s["estop"]["category"] == 0
    assert s["slack_events"] == 0 and s["min_tension"] > 1.0
    assert in_workspace(res.controller.mech, res.simulator.truth().p)
