"""The node's E2E rules in Python alone (no C compiler needed): stale and out-of-order
counters refused, and a fuzz that starts from valid CMD frames so that it reaches the
paths past the CRC (random bytes almost never do)."""

from __future__ import annotations

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cableloop.firmware_iface.codec import ESTOP_ID
from cableloop.firmware_iface.e2e import frame_crc
from cableloop.firmware_iface.frames import CTRL_ENABLE, make_cmd, make_node_ctrl
from cableloop.firmware_iface.master import BusMaster
from cableloop.firmware_iface.node import NodeLogic
from cableloop.firmware_iface.states import Mode, State


def _enabled() -> NodeLogic:
    n = NodeLogic(node=1, command_timeout=1.0)
    n.boot()
    n.on_frame(make_node_ctrl(1, CTRL_ENABLE, 0), 0.0)
    assert n.state is State.ENABLED
    return n


def _cmd(counter: int, force: float) -> can.Message:
    return make_cmd(counter & 0xF, [Mode.FORCE, Mode.FORCE, Mode.FORCE], [force, 0.0, 0.0])


@pytest.mark.parametrize("gap, verdict", [(0, "repeated"), (15, "out_of_order"), (8, "out_of_order"),
                                          (9, "out_of_order"), (1, None), (7, None)])
def test_a_stale_or_out_of_order_cmd_is_refused_and_never_applied(gap, verdict):
    n = _enabled()
    assert n.on_frame(_cmd(5, 1.0), 0.001) and n.force_setpoint == pytest.approx(1.0)
    accepted = n.on_frame(_cmd(5 + gap, 2.0), 0.002)
    if verdict is None:
        assert accepted and n.force_setpoint == pytest.approx(2.0)
    else:
        assert not accepted and n.force_setpoint == pytest.approx(1.0) and n.rejects[verdict] == 1
        assert n.last_valid_cmd == pytest.approx(0.001)  # nor does it feed the watchdog


def _crc_ok(msg: can.Message) -> bool:
    return len(msg.data) == 8 and msg.data[0] == frame_crc(msg.arbitration_id, msg.data)


@settings(max_examples=400, deadline=None)
@given(force=st.floats(-150, 150), byte=st.integers(0, 7), mask=st.integers(1, 255),
       dlc=st.sampled_from([8, 8, 8, 7, 3]), fix_crc=st.booleans())
def test_fuzz_from_valid_frames(force, byte, mask, dlc, fix_crc):
    """A valid CMD, one byte mutated (and its CRC repaired or not), maybe truncated: the node
    applies it only if it is a valid frame (CRC, DLC, ranges, a fresh counter), and applies
    exactly what it says."""
    n = _enabled()
    assert n.on_frame(_cmd(1, 0.5), 0.001)
    msg = _cmd(2, force)
    data = bytearray(msg.data)
    data[byte] ^= mask
    data = data[:dlc]
    if fix_crc and dlc == 8:
        data[0] = frame_crc(msg.arbitration_id, data)
    m = can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False)
    before = n.force_setpoint
    accepted = n.on_frame(m, 0.002)
    if not _crc_ok(m):
        assert not accepted and n.force_setpoint == before
        return
    counter_fresh = 1 <= ((data[1] & 0xF) - 1) % 16 <= 7
    if accepted:
        assert counter_fresh
        assert n.force_setpoint != before or force == pytest.approx(0.5, abs=0.01) or n.mode is not Mode.FORCE
        assert abs(n.force_setpoint) <= 160.0
    else:
        assert n.force_setpoint == before


def test_the_fuzz_reaches_frames_past_the_crc():
    """The mutations above are not all rejects: with the CRC repaired, most mutated frames are
    valid and applied (the counter, range and mode checks are what is exercised)."""
    import random

    rng = random.Random(7)
    applied = 0
    for _ in range(300):
        n = _enabled()
        n.on_frame(_cmd(1, 0.5), 0.001)
        m = _cmd(2, rng.uniform(-150, 150))
        data = bytearray(m.data)
        data[rng.randrange(2, 8)] ^= 1 << rng.randrange(8)
        data[0] = frame_crc(m.arbitration_id, data)
        applied += n.on_frame(can.Message(arbitration_id=m.arbitration_id, data=data, is_extended_id=False), 0.002)
    assert applied >= 100, applied


def test_the_estop_goes_out_three_times():
    with can.Bus(interface="virtual", channel="estop3") as a, can.Bus(interface="virtual", channel="estop3") as b:
        BusMaster(a, [1]).estop(7)
        frames = [b.recv(0.5) for _ in range(3)]
        assert all(f is not None and f.arbitration_id == ESTOP_ID for f in frames)
        assert len({f.data[1] & 0xF for f in frames}) == 3  # three counters: never taken for repeats
        assert b.recv(0.05) is None
