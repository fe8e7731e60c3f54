import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cableloop.firmware_iface.frames import (
    CTRL_CLEAR_FAULT,
    CTRL_DISABLE,
    CTRL_ENABLE,
    make_cmd,
    make_estop,
    make_feedback,
    make_node_ctrl,
    parse,
)
from cableloop.firmware_iface.node import NodeLogic
from cableloop.firmware_iface.states import TRANSITIONS, Event, Fault, Mode, State, next_state, transition_table_md
from tests.conftest import ROOT


def enabled_node(now=0.0):
    n = NodeLogic(node=2, command_timeout=0.020)
    n.boot()
    n.on_frame(make_node_ctrl(1, CTRL_ENABLE, 0), now)
    assert n.state is State.ENABLED
    return n


def cmd(c, f=3.5):
    return make_cmd(c, [Mode.FORCE] * 3, [1.0, f, -1.0])


def test_enable_and_apply_force():
    n = enabled_node()
    assert n.on_frame(cmd(1), 0.001)
    assert n.applies_force and n.force_setpoint == pytest.approx(3.5)


def test_commands_ignored_unless_enabled():
    n = NodeLogic(node=1)
    n.boot()
    assert n.on_frame(cmd(1), 0.0)  # valid: sampled, answered, but not applied
    assert not n.applies_force and n.force_setpoint == 0.0


def test_watchdog_trips_without_valid_commands():
    n = enabled_node()
    n.on_frame(cmd(1), 0.001)
    n.tick(0.020)
    assert n.state is State.ENABLED
    n.tick(0.0215)
    assert n.state is State.FAULT and n.fault is Fault.COMMAND_TIMEOUT
    assert n.in_safe_state and n.force_setpoint == 0.0


@pytest.mark.parametrize("bad", ["crc", "repeat", "ctrl", "other_fb", "error"])
def test_only_valid_commands_feed_the_watchdog(bad):
    n = enabled_node()
    n.on_frame(cmd(1), 0.001)
    t = 0.001
    for k in range(30):
        t += 0.001
        if bad == "crc":
            m = cmd((2 + k) & 0xF)  # fresh counters: only the CRC is wrong
            m.data[0] ^= 0xFF
        elif bad == "repeat":
            m = cmd(1)  # same counter again
        elif bad == "ctrl":
            m = make_node_ctrl(5, CTRL_DISABLE, 3)  # for another node
        elif bad == "other_fb":
            m = make_feedback(1, 3, 0.0, 0.0)
        else:
            m = can.Message(is_error_frame=True)
        n.on_frame(m, t)
        n.tick(t)
    assert n.state is State.FAULT and n.fault is Fault.COMMAND_TIMEOUT
    assert n.force_setpoint == 0.0
    if bad == "crc":
        assert n.rejects["crc"] == 30


def test_fault_needs_explicit_clear():
    n = enabled_node()
    n.tick(1.0)
    assert n.state is State.FAULT
    n.on_frame(make_node_ctrl(2, CTRL_ENABLE), 1.0)
    assert n.state is State.FAULT  # enable does not leave FAULT
    n.on_frame(make_node_ctrl(3, CTRL_CLEAR_FAULT), 1.0)
    assert n.state is State.READY and n.fault is Fault.NONE


@pytest.mark.parametrize("corrupt", [False, True])
def test_estop_obeyed_even_corrupted(corrupt):
    n = enabled_node()
    m = make_estop(1, 0)
    if corrupt:
        m.data[0] ^= 0x55
    n.on_frame(m, 0.001)
    assert n.state is State.FAULT and n.fault is Fault.ESTOP
    assert n.rejects["crc"] == int(corrupt)


def test_status_sent_on_state_change_and_periodically():
    n = NodeLogic(node=1, status_period=0.05)
    assert n.status_due(0.0)
    n.status(0.0, 0.0, 0.0)
    assert not n.status_due(0.01)
    n.boot()
    assert n.status_due(0.011)
    st = parse(n.status(0.011, 1.5, -0.2))
    assert st.state is State.READY and st.force == pytest.approx(1.5)
    assert n.status_due(0.0611)


def test_transition_table_in_protocol_doc():
    doc = (ROOT / "firmware_iface" / "PROTOCOL.md").read_text()
    assert transition_table_md() in doc


def test_unlisted_pairs_keep_state():
    for s in State:
        for e in Event:
            assert next_state(s, e) is TRANSITIONS.get((s, e), s)


@settings(max_examples=400, deadline=None)
@given(frames=st.lists(st.tuples(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8)), max_size=40))
def test_fuzz_nothing_invalid_is_applied(frames):
    """Random frames: nothing crashes; the setpoint changes only on a valid CMD."""
    n = enabled_node()
    n.on_frame(cmd(1, f=7.0), 0.0)
    for i, (aid, data) in enumerate(frames):
        before = (n.force_setpoint, n.mode)
        m = can.Message(arbitration_id=aid, data=data, is_extended_id=False)
        try:
            f = parse(m)
        except ValueError:
            f = None
        applied = n.on_frame(m, 0.0001 * i)
        if (n.force_setpoint, n.mode) != before and n.state is State.ENABLED:
            assert applied and f is not None and type(f).__name__ == "Command"
