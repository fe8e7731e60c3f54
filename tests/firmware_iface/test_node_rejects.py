"""STATUS ``Rejects``: the controller's frames a node refused for E2E, modulo 256, summed by the master.

The node side is checked against frames built to fail each way; the master side against
the true number of rejects of a scripted node whose STATUS frames wrap, get lost, or
restart after a reboot (PROTOCOL.md *Rejects*)."""

import itertools

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from cableloop.firmware_iface.frames import (
    CTRL_ENABLE,
    Status,
    make_cmd,
    make_estop,
    make_feedback,
    make_node_ctrl,
    make_status,
    parse,
)
from cableloop.firmware_iface.master import BusMaster
from cableloop.firmware_iface.node import NodeLogic
from cableloop.firmware_iface.states import Fault, Mode, State

_channels = itertools.count()


def _corrupt(msg: can.Message) -> can.Message:
    msg.data = bytearray(msg.data)
    msg.data[0] ^= 0x5A
    return msg


def _status_rejects(node: NodeLogic) -> int:
    st_ = parse(node.status(0.0, 0.0, 0.0))
    assert isinstance(st_, Status)
    return st_.rejects


def test_only_e2e_failures_of_the_controllers_frames_count():
    n = NodeLogic(node=1)
    n.boot()
    n.on_frame(make_cmd(1, [Mode.FORCE], [1.0]), 0.0)
    n.on_frame(_corrupt(make_cmd(2, [Mode.FORCE], [1.0])), 0.001)  # CRC: counts
    n.on_frame(make_cmd(1, [Mode.FORCE], [1.0]), 0.002)  # repeated counter: counts
    n.on_frame(_corrupt(make_node_ctrl(1, CTRL_ENABLE, 1)), 0.003)  # CRC: counts
    n.on_frame(_corrupt(make_estop(1, 1)), 0.004)  # counts, and is obeyed
    n.on_frame(_corrupt(make_feedback(2, 3, 0.1, 0.0)), 0.005)  # another node's FB: not ours
    n.on_frame(can.Message(arbitration_id=0x555, data=b"\x00" * 8, is_extended_id=False), 0.006)  # foreign id
    n.on_frame(can.Message(is_error_frame=True), 0.007)
    assert n.e2e_rejects == 4 and _status_rejects(n) == 4
    assert sum(n.rejects.values()) == 7  # every reject is still counted locally, by reason
    assert n.state is State.FAULT and n.fault is Fault.ESTOP


def test_the_field_wraps_modulo_256():
    n = NodeLogic(node=1)
    n.boot()
    for k in range(300):
        n.on_frame(_corrupt(make_cmd(k, [Mode.FORCE], [1.0])), k * 1e-3)
    assert n.e2e_rejects == 300 and _status_rejects(n) == 300 - 256


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 120), st.booleans()), min_size=1, max_size=40),
       st.integers(0, 255), st.integers(0, 39), st.integers(0, 39))
def test_master_sums_the_differences_across_wraps_and_lost_frames(steps, start, enable_at, reboot_at):
    """Each step: the node refuses ``k`` more frames, then sends a STATUS that the master
    receives or loses. The node is READY, ENABLED from ``enable_at``, and reboots at
    ``reboot_at`` (BOOT, count from 0, then READY). The master must count exactly the
    rejects between two received STATUS frames that both say ENABLED, given fewer than 256
    between them (the protocol's bound), and nothing else: no spurious jump at a reboot."""
    ch = f"rejects-{next(_channels)}"
    with can.Bus(interface="virtual", channel=ch) as mb, can.Bus(interface="virtual", channel=ch) as nb:
        m = BusMaster(mb, [1])
        count, counter, since, lost, prev = start, 0, 0, 0, None
        for i, (k, received) in enumerate(steps):
            if i == reboot_at:
                state, count, since = State.BOOT, 0, 0  # rebooted: counts from 0 and says BOOT
            elif i > reboot_at:
                state = State.READY  # not enabled again
            else:
                state = State.ENABLED if i >= enable_at else State.READY
            if state is not State.BOOT:
                k = min(k, 255 - since)  # the protocol's bound: < 256 rejects between two received STATUS
                count, since = count + k, since + k
            received = received or lost == 6  # and its counter's: at most 6 STATUS lost in a row
            counter = (counter + 1) & 0xF
            if not received:
                lost += 1
                continue
            lost = 0
            nb.send(make_status(1, counter, state, Fault.NONE, 0.0, 0.0, count))
            before = m.nodes[1].node_rejects
            m.drain()
            expected = since if prev is State.ENABLED and state is State.ENABLED else 0
            assert m.nodes[1].node_rejects - before == expected
            prev, since = state, 0
        assert m.nodes[1].node_rejects == m.node_e2e
