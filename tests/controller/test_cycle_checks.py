"""The cycle's last checks before forces go out: non-finite law output and a non-credible
estimate e-stop (ESTIMATE); forces beyond force_limit are clipped and counted."""

from __future__ import annotations

import numpy as np
import pytest

from cableloop.app import compose
from cableloop.config import load_config
from cableloop.controller.safety import EstopReason, SafetyStop
from cableloop.controller.trajectory import Sinusoid
from cableloop.firmware_iface.leanbus import LeanVirtualBus
from cableloop.firmware_iface.master import BusMaster
from cableloop.firmware_iface.states import Mode
from cableloop.mechanism.frequency import direction_vector
from cableloop.mechanism.geometry import Mechanism
from tests.conftest import CONFIGS


@pytest.fixture
def ctrl():
    cfg = load_config(CONFIGS / "planar.toml")
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    with LeanVirtualBus(channel="cycle-checks") as bus:
        traj = Sinusoid(direction_vector(mech, "centre"), 0.01, 5.0)
        c = compose.controller(compose.build(cfg), BusMaster(bus, [1, 2]), traj)
        c.mode = Mode.FORCE
        yield c


def _apply(c, fm, fa, fb):
    z = np.zeros(c.mech.d)
    plan = (z, (z, z, z), (z, z, z))
    c._apply_law(0.0, plan, z, z, np.asarray(fm, float), np.asarray(fa, float), np.asarray(fb, float))


@pytest.mark.parametrize("fm, fa, fb", [
    ([np.nan, 1.0], [5.0, 5.0], [5.0, 5.0]),
    ([1.0, 1.0], [np.inf, 5.0], [5.0, 5.0]),
    ([-np.inf, 1.0], [5.0, 5.0], [np.inf, 5.0]),  # opposite infinities: their sum is NaN, still caught
    ([1.0, 1.0], [5.0, 5.0], [5.0, -np.inf]),
])
def test_non_finite_law_output_estops_before_anything_is_sent(ctrl, fm, fa, fb):
    before = ctrl.fm_next.copy()
    with pytest.raises(SafetyStop) as e:
        _apply(ctrl, fm, fa, fb)
    assert e.value.reason is EstopReason.ESTIMATE and "non-finite" in e.value.detail
    np.testing.assert_array_equal(ctrl.fm_next, before)  # nothing of it reached the next SYNC


def test_forces_beyond_the_limit_are_clipped_and_counted(ctrl):
    lim = ctrl.control.force_limit
    _apply(ctrl, [2 * lim, -3 * lim], [5.0, 5.0], [5.0, 5.0])
    np.testing.assert_array_equal(ctrl.fm_next, [lim, -lim])
    assert ctrl.saturated == 1
    _apply(ctrl, [0.0, -2 * lim], [5.0, 5.0], [5.0, 5.0])  # one side only
    np.testing.assert_array_equal(ctrl.fm_next, [0.0, -lim])
    assert ctrl.saturated == 2
    _apply(ctrl, [0.5 * lim, -0.5 * lim], [5.0, 5.0], [5.0, 5.0])
    np.testing.assert_array_equal(ctrl.fm_next, [0.5 * lim, -0.5 * lim])
    assert ctrl.saturated == 2
    np.testing.assert_array_equal(ctrl.rec.tension_pred[-1], [5.0, 5.0, 5.0, 5.0])


@pytest.mark.parametrize("p", [[10.0, 0.0], [np.nan, 0.0]])
def test_estimate_outside_the_pulleys_ball_estops(ctrl, p):
    with pytest.raises(SafetyStop) as e:
        ctrl._credible(np.array(p))
    assert e.value.reason is EstopReason.ESTIMATE and "not credible" in e.value.detail
    ctrl._credible(np.zeros(2))  # the reference pose is credible


def test_a_stale_heartbeat_is_judged_on_the_status_frames_still_queued(ctrl):
    """After a stall of the controller process the nodes' FAULT STATUS (their watchdog) may
    still sit unread in the socket while the last STATUS read is older than the heartbeat
    timeout: the e-stop must name the node's fault, not a lost heartbeat (a CI run of the
    0.2 s SIGSTOP test e-stopped `heartbeat`: the reason was in the queue)."""
    from cableloop.firmware_iface.frames import make_status
    from cableloop.firmware_iface.states import Fault, State

    m = ctrl.master
    with LeanVirtualBus(channel="cycle-checks") as node_bus:
        for i in (1, 2):
            m.nodes[i].last_status = m.clock() - 10 * m.heartbeat_timeout  # long ago: stale
            node_bus.send(make_status(i, 1, State.FAULT, Fault.COMMAND_TIMEOUT, 0.0, 0.0, 0))
        with pytest.raises(SafetyStop) as e:
            ctrl._health()
    assert e.value.reason is EstopReason.NODE_FAULT and "COMMAND_TIMEOUT" in e.value.detail
