"""The plant's dt: time between two SYNCs going out, from the bus's echo time stamps where
there are some (``BusMaster.sync_echo``), else from the controller's clock at each send."""

from __future__ import annotations

import pytest

from cableloop.app import compose
from cableloop.config import load_config
from cableloop.controller.trajectory import Sinusoid
from cableloop.firmware_iface.leanbus import LeanVirtualBus
from cableloop.firmware_iface.master import BusMaster
from cableloop.firmware_iface.states import Mode
from cableloop.mechanism.frequency import direction_vector
from cableloop.mechanism.geometry import Mechanism
from tests.conftest import CONFIGS


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def setup():
    cfg = load_config(CONFIGS / "planar.toml")
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    clock = FakeClock()
    with LeanVirtualBus(channel="sync-timing") as bus:
        m = BusMaster(bus, [1, 2], clock=clock)
        traj = Sinusoid(direction_vector(mech, "centre"), 0.01, 5.0)
        c = compose.controller(compose.build(cfg), m, traj, clock=clock)
        c.mode = Mode.HOLD
        yield c, m, clock


def _cycle(c, m, clock, wake_to_send: float, echo: float | None):
    """One SYNC: the clock moves on by ``wake_to_send`` between the wake and the send, and the
    bus hands back the echo stamped ``echo`` (None: no echo this cycle)."""
    wake = clock.t
    clock.t += wake_to_send
    c.sync(wake)
    if echo is not None:
        m.sync_echo = (m.cycle, echo)
    dt = c._sync_interval()
    clock.t = wake + 1e-3 * (1 + int((clock.t - wake) / 1e-3 + 1e-9))  # the next wake: the next grid point
    return dt


def test_echo_time_stamps_give_the_interval_when_both_syncs_have_one(setup):
    c, m, clock = setup
    assert _cycle(c, m, clock, 0.0, 5000.000000) is None  # the first SYNC: no interval yet
    # the clock says 1 ms (the sends kept their phase); the bus says the frame went out 30 µs late
    assert _cycle(c, m, clock, 0.0, 5000.001030) == pytest.approx(1.030e-3, abs=1e-12)
    assert _cycle(c, m, clock, 0.0, 5000.002000) == pytest.approx(0.970e-3, abs=1e-12)
    assert c.sync_echo_cycles == 2


def test_without_echoes_the_clock_at_each_send_gives_it(setup):
    c, m, clock = setup
    _cycle(c, m, clock, 0.0, None)
    # preempted 1.5 ms between the wake and the send: the plant's interval is 2.5 ms, then 0.5 ms
    assert _cycle(c, m, clock, 1.5e-3, None) == pytest.approx(2.5e-3, abs=1e-12)
    # while the period statistics stay the wake-ups' (what the C baselines measure): on time
    assert c._period == pytest.approx(1e-3, abs=1e-12)
    assert _cycle(c, m, clock, 0.0, None) == pytest.approx(0.5e-3, abs=1e-12)
    assert c._period == pytest.approx(2e-3, abs=1e-12)  # the next wake skipped the slot the send took
    assert c.sync_echo_cycles == 0


def test_a_missing_echo_or_a_clock_step_falls_back_to_the_clock(setup):
    c, m, clock = setup
    _cycle(c, m, clock, 0.0, 5000.000)
    assert _cycle(c, m, clock, 0.2e-3, None) == pytest.approx(1.2e-3, abs=1e-12)  # no echo: the clock
    # an echo again, but the one before is missing: no pair of bus stamps yet
    assert _cycle(c, m, clock, 0.0, 5000.002) == pytest.approx(0.8e-3, abs=1e-12)
    assert _cycle(c, m, clock, 0.0, 5000.003) == pytest.approx(1e-3, abs=1e-9)  # a pair: the bus's
    # the frames' clock (time.time()) stepped by 1 s: not believed
    assert _cycle(c, m, clock, 0.0, 5001.004) == pytest.approx(1e-3, abs=1e-12)
    # an echo of an older cycle (read late) does not time this one
    m.sync_echo = (m.cycle - 1, 5001.005)
    wake = clock.t
    c.sync(wake)
    assert c._sync_interval() == pytest.approx(1e-3, abs=1e-12)
    assert c.sync_echo_cycles == 1
